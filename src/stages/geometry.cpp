// Cameras, the curtain cone, and the mapping of image samples to arc length on the front sheet.
#include "ejecta/stages/geometry.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "ejecta/core/stats.hpp"

namespace ejecta {
namespace {

constexpr double kOrthoStart = -1e6;  // y of the plane orthographic rays start from (mm)

Vec3 normalised(const Vec3& v) {
  double n = cv::norm(v);
  return n > 0.0 ? v / n : v;
}

// Camera axes in the world frame: right = +x; forward pitched down by `pitch`; image-down.
struct CameraAxes {
  Vec3 right, down, forward;
};

CameraAxes axes(const Camera& c) {
  const double p = c.pitch_deg * M_PI / 180.0;
  // Straight down (the view from above) exactly: cos(pi / 2) is 6e-17, not 0.
  const double cp = c.pitch_deg == 90.0 ? 0.0 : std::cos(p);
  const double sp = c.pitch_deg == 90.0 ? 1.0 : std::sin(p);
  return {Vec3(1, 0, 0), Vec3(0, -sp, -cp), Vec3(0, cp, -sp)};
}

double azimuth(const Vec3& p) { return std::atan2(p[0], -p[1]); }  // 0 toward the camera (-y)

}  // namespace

Vec3 viewing_direction(const Camera& camera) { return axes(camera).forward; }

double azimuth_rad(const Vec3& point) {
  return azimuth(point);
}

AzimuthPositions positions_at_azimuths(const Camera& camera, const Cone& cone, cv::Point2d from,
                                       cv::Point2d to, std::span<const double> azimuths, int dense,
                                       const ArcOptions& options, std::optional<double> axis_px_x) {
  AzimuthPositions out;
  if (azimuths.empty()) return out;
  dense = std::max(dense, 8);
  const double want_lo = *std::min_element(azimuths.begin(), azimuths.end());
  const double want_hi = *std::max_element(azimuths.begin(), azimuths.end());
  const cv::Point2d dir = to - from;
  double t_lo = 0.0, t_hi = 1.0;
  std::vector<cv::Point2d> pts(dense);
  std::vector<double> t(dense), phi(dense);
  for (int attempt = 0; attempt < 5; ++attempt) {
    for (int i = 0; i < dense; ++i) {
      t[i] = t_lo + (t_hi - t_lo) * i / (dense - 1);
      pts[i] = from + dir * t[i];
    }
    const ArcMapping arc = map_to_arc(camera, cone, pts, options, axis_px_x);
    if (!arc.ok()) {
      out.status = arc.status == ArcMapping::Status::Limb ? AzimuthPositions::Status::Limb
                                                          : AzimuthPositions::Status::Degenerate;
      out.message = arc.message;
      return out;
    }
    for (int i = 0; i < dense; ++i) phi[i] = azimuth(arc.points[i]);
    const double sign = phi.back() > phi.front() ? 1.0 : -1.0;  // lines may run right to left
    for (int i = 1; i < dense; ++i) {
      if (!(sign * (phi[i] - phi[i - 1]) > 0.0)) {
        out.status = AzimuthPositions::Status::Degenerate;
        out.message = "the azimuth is not monotonic along the line";
        return out;
      }
    }
    // Ends of the covered range in t order: phi(t_lo) and phi(t_hi).
    const double need_start = sign > 0 ? want_lo : want_hi, need_end = sign > 0 ? want_hi : want_lo;
    const double gap_start = sign * (phi.front() - need_start);  // > 0: t must go lower
    const double gap_end = sign * (need_end - phi.back());       // > 0: t must go higher
    if (gap_start <= 0.0 && gap_end <= 0.0) {
      out.positions.reserve(azimuths.size());
      for (double a : azimuths) {
        // First node at or past a (in the direction of increasing t), then linear in between.
        auto it = std::lower_bound(phi.begin(), phi.end(), a,
                                   [sign](double p, double v) { return sign * p < sign * v; });
        std::size_t j =
            static_cast<std::size_t>(std::clamp<std::ptrdiff_t>(it - phi.begin(), 1, dense - 1));
        const double f = (a - phi[j - 1]) / (phi[j] - phi[j - 1]);
        out.positions.push_back(from + dir * (t[j - 1] + f * (t[j] - t[j - 1])));
      }
      return out;
    }
    // Extend by the local slope's estimate of the missing t, with a margin.
    const double h = (t_hi - t_lo) / (dense - 1);
    const double slope_start = std::abs(phi[1] - phi[0]) / h;
    const double slope_end = std::abs(phi[dense - 1] - phi[dense - 2]) / h;
    if (gap_start > 0.0) t_lo -= 1.25 * gap_start / std::max(slope_start, 1e-300) + 2.0 * h;
    if (gap_end > 0.0) t_hi += 1.25 * gap_end / std::max(slope_end, 1e-300) + 2.0 * h;
    if (!std::isfinite(t_lo) || !std::isfinite(t_hi) || t_hi - t_lo > 100.0) break;
  }
  out.status = AzimuthPositions::Status::Uncovered;
  out.message = "the line does not reach the azimuths " + std::to_string(want_lo) + " .. " +
                std::to_string(want_hi) + " rad";
  return out;
}

Ray pixel_ray(const Camera& camera, cv::Point2d px) {
  if (camera.projection == Projection::Orthographic) {
    const double x = (px.x - camera.impact_px.x) * camera.mm_per_px;
    const double z = (camera.impact_px.y - px.y) * camera.mm_per_px;
    return {Vec3(x, kOrthoStart, z), Vec3(0, 1, 0)};
  }
  const CameraAxes a = axes(camera);
  Vec3 d = a.forward + a.right * ((px.x - camera.principal_px.x) / camera.focal_px) +
           a.down * ((px.y - camera.principal_px.y) / camera.focal_px);
  return {camera.position_mm, normalised(d)};
}

std::optional<cv::Point2d> project_to_image(const Camera& camera, const Vec3& p) {
  if (camera.projection == Projection::Orthographic) {
    return cv::Point2d(camera.impact_px.x + p[0] / camera.mm_per_px,
                       camera.impact_px.y - p[2] / camera.mm_per_px);
  }
  const CameraAxes a = axes(camera);
  const Vec3 v = p - camera.position_mm;
  const double depth = v.dot(a.forward);
  if (!(depth > 0.0)) return std::nullopt;
  return cv::Point2d(camera.principal_px.x + camera.focal_px * v.dot(a.right) / depth,
                     camera.principal_px.y + camera.focal_px * v.dot(a.down) / depth);
}

std::optional<Vec3> intersect_front_sheet(const Ray& ray, const Cone& cone) {
  const double b = std::tan(cone.half_angle_rad);
  const double a0 = cone.radius_mm - cone.ref_height_mm * b;  // rho(z) = a0 + b z
  const Vec3& o = ray.origin;
  const Vec3& d = ray.direction;
  if (ray.direction == Vec3(0, 1, 0)) {
    // Orthographic side view: exact and free of the cancellation of a far-away origin.
    const double rho = a0 + b * o[2];
    if (!(rho > 0.0) || std::abs(o[0]) > rho) return std::nullopt;
    return Vec3(o[0], -std::sqrt(std::max(0.0, rho * rho - o[0] * o[0])), o[2]);
  }
  // |p_xy(t)|^2 = (a0 + b p_z(t))^2, a quadratic A t^2 + 2 B t + C = 0.
  const double w = a0 + b * o[2];
  const double qa = d[0] * d[0] + d[1] * d[1] - b * b * d[2] * d[2];
  const double qb = o[0] * d[0] + o[1] * d[1] - b * d[2] * w;
  const double qc = o[0] * o[0] + o[1] * o[1] - w * w;
  std::vector<double> roots;
  if (std::abs(qa) < 1e-14) {
    if (std::abs(qb) > 0.0) roots.push_back(-qc / (2.0 * qb));
  } else {
    const double disc = qb * qb - qa * qc;
    if (disc < 0.0) return std::nullopt;
    // Stable pair of roots (no cancellation of nearly equal terms).
    const double q = -(qb + std::copysign(std::sqrt(disc), qb));
    roots.push_back(q / qa);
    if (q != 0.0) roots.push_back(qc / q);
  }
  std::sort(roots.begin(), roots.end());
  for (double t : roots) {
    if (!(t > 0.0)) continue;
    Vec3 p = o + d * t;
    if (a0 + b * p[2] >= 0.0) return p;  // upper nappe only
  }
  return std::nullopt;
}

double limb_fraction(const Vec3& point, const Vec3& direction) {
  const double rho = std::hypot(point[0], point[1]);
  const double dh = std::hypot(direction[0], direction[1]);
  if (!(rho > 0.0) || !(dh > 0.0)) return 1.0;
  // |sin| of the angle between the horizontal line of sight and the horizontal normal.
  const double cross = (direction[0] * point[1] - direction[1] * point[0]) / (rho * dh);
  return std::min(1.0, std::abs(cross));
}

std::vector<cv::Point2d> line_samples(cv::Point2d from, cv::Point2d to, int n) {
  std::vector<cv::Point2d> out;
  if (n < 2) return out;
  out.reserve(n);
  for (int i = 0; i < n; ++i) {
    const double f = static_cast<double>(i) / (n - 1);
    out.emplace_back(from.x + (to.x - from.x) * f, from.y + (to.y - from.y) * f);
  }
  return out;
}

std::vector<cv::Point2d> circle_samples(cv::Point2d center, double radius_px,
                                        std::span<const double> angles_rad) {
  std::vector<cv::Point2d> out;
  out.reserve(angles_rad.size());
  for (double a : angles_rad)
    out.emplace_back(center.x + radius_px * std::sin(a), center.y - radius_px * std::cos(a));
  return out;
}

std::vector<cv::Point2d> circle_samples(cv::Point2d center, double radius_px, int n) {
  std::vector<double> angles(std::max(n, 0));
  for (int j = 0; j < n; ++j) angles[j] = 2.0 * M_PI * j / n;
  return circle_samples(center, radius_px, angles);
}

std::optional<Cone> ring_cone(const Camera& camera, cv::Point2d center, double radius_px,
                              double height_mm, double half_angle_rad, int dense) {
  const auto px = circle_samples(center, radius_px, std::max(dense, 8));
  double sum = 0.0;
  for (const cv::Point2d& p : px) {
    const Ray ray = pixel_ray(camera, p);
    // Where the ray crosses the height: forward along it only.
    if (!(std::abs(ray.direction[2]) > 1e-12)) return std::nullopt;
    const double t = (height_mm - ray.origin[2]) / ray.direction[2];
    if (!(t > 0.0)) return std::nullopt;
    const Vec3 q = ray.origin + ray.direction * t;
    sum += std::hypot(q[0], q[1]);
  }
  Cone cone;
  cone.radius_mm = sum / px.size();
  cone.ref_height_mm = height_mm;
  cone.half_angle_rad = half_angle_rad;
  if (!(cone.radius_mm > 0.0)) return std::nullopt;
  return cone;
}

RingMapping map_ring(const Camera& camera, const Cone& cone, cv::Point2d center, double radius_px,
                     std::span<const double> azimuths, int n, int dense) {
  RingMapping m;
  dense = std::max(dense, 16);
  // The circle's azimuths at `dense` image angles, unwrapped, closed by the first point + 2 pi.
  std::vector<double> a(dense + 1), phi(dense + 1);
  for (int i = 0; i <= dense; ++i) a[i] = 2.0 * M_PI * i / dense;
  const auto px = circle_samples(center, radius_px, std::span<const double>(a).first(dense));
  for (int i = 0; i < dense; ++i) {
    const auto hit = intersect_front_sheet(pixel_ray(camera, px[i]), cone);
    if (!hit) {
      m.status = RingMapping::Status::Missed;
      m.message = "the ring's ray at (" + std::to_string(px[i].x) + ", " + std::to_string(px[i].y) +
                  ") px misses the curtain";
      return m;
    }
    phi[i] = azimuth(*hit);
    if (i > 0) {
      double d = phi[i] - phi[i - 1];
      d -= 2.0 * M_PI * std::round(d / (2.0 * M_PI));  // the nearest turn: |d| <= pi
      phi[i] = phi[i - 1] + d;
    }
  }
  const double turn = phi[dense - 1] - phi[0];
  const double sign = turn > 0.0 ? 1.0 : -1.0;
  phi[dense] = phi[0] + sign * 2.0 * M_PI;
  for (int i = 1; i <= dense; ++i) {
    if (!(sign * (phi[i] - phi[i - 1]) > 0.0)) {
      m.status = RingMapping::Status::Degenerate;
      m.message = "the azimuth does not turn once, monotonically, around the ring (does the ring "
                  "enclose the axis?)";
      return m;
    }
  }
  if (azimuths.empty()) {
    m.azimuths.resize(std::max(n, 1));
    for (std::size_t k = 0; k < m.azimuths.size(); ++k)
      m.azimuths[k] = phi[0] + 2.0 * M_PI * k / m.azimuths.size();
  } else {
    m.azimuths.assign(azimuths.begin(), azimuths.end());
  }
  // Invert phi(a): each azimuth's offset from phi[0] in the direction of travel, in [0, 2 pi).
  std::vector<double> at(m.azimuths.size());
  for (std::size_t k = 0; k < at.size(); ++k) {
    double d = sign * (m.azimuths[k] - phi[0]);
    d -= 2.0 * M_PI * std::floor(d / (2.0 * M_PI));
    auto it = std::upper_bound(phi.begin(), phi.end(), d,
                               [&](double v, double p) { return v < sign * (p - phi[0]); });
    const std::size_t j = static_cast<std::size_t>(
        std::clamp<std::ptrdiff_t>(it - phi.begin(), 1, dense));
    const double p0 = sign * (phi[j - 1] - phi[0]), p1 = sign * (phi[j] - phi[0]);
    at[k] = a[j - 1] + (d - p0) / (p1 - p0) * (a[j] - a[j - 1]);
  }
  m.positions = circle_samples(center, radius_px, at);
  m.points.resize(m.positions.size());
  double r_sum = 0.0, rho_sum = 0.0;
  for (std::size_t k = 0; k < m.positions.size(); ++k) {
    const auto hit = intersect_front_sheet(pixel_ray(camera, m.positions[k]), cone);
    if (!hit) {
      m.status = RingMapping::Status::Missed;
      m.message = "a ring position's ray misses the curtain";
      return m;
    }
    m.points[k] = *hit;
    r_sum += cv::norm(*hit);
    rho_sum += std::hypot((*hit)[0], (*hit)[1]);
  }
  if (!m.points.empty()) {
    m.mean_r_mm = r_sum / m.points.size();
    m.mean_radius_mm = rho_sum / m.points.size();
  }
  return m;
}

double ring_blur_gain(const Camera& camera, const Cone& cone, std::span<const cv::Point2d> positions) {
  // Central differences of the azimuth over one pixel in each image direction.
  auto phi_at = [&](cv::Point2d p) -> std::optional<double> {
    const auto hit = intersect_front_sheet(pixel_ray(camera, p), cone);
    return hit ? std::optional<double>(azimuth(*hit)) : std::nullopt;
  };
  auto wrapped = [](double d) { return d - 2.0 * M_PI * std::round(d / (2.0 * M_PI)); };
  double sum = 0.0;
  int used = 0;
  for (const cv::Point2d& p : positions) {
    const auto xm = phi_at(p - cv::Point2d(0.5, 0.0)), xp = phi_at(p + cv::Point2d(0.5, 0.0));
    const auto ym = phi_at(p - cv::Point2d(0.0, 0.5)), yp = phi_at(p + cv::Point2d(0.0, 0.5));
    if (!xm || !xp || !ym || !yp) continue;
    const double du = wrapped(*xp - *xm), dv = wrapped(*yp - *ym);
    sum += du * du + dv * dv;
    ++used;
  }
  return used > 0 ? sum / used : 0.0;
}

double row_height_mm(const Camera& camera, double y) { return (camera.impact_px.y - y) * camera.mm_per_px; }

ArcMapping map_to_arc(const Camera& camera, const Cone& cone, std::span<const cv::Point2d> samples,
                      const ArcOptions& options, std::optional<double> axis_px_x) {
  ArcMapping m;
  const std::size_t n = samples.size();
  if (n < 2) {
    m.status = ArcMapping::Status::Degenerate;
    m.message = "a line needs at least 2 samples";
    return m;
  }
  Camera cam = camera;
  if (axis_px_x && cam.projection == Projection::Orthographic) cam.impact_px.x = *axis_px_x;
  m.points.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    const Ray ray = pixel_ray(cam, samples[i]);
    auto hit = intersect_front_sheet(ray, cone);
    double f = 1.0;
    if (hit) {
      m.points[i] = *hit;
      f = limb_fraction(*hit, ray.direction);
    }
    m.max_limb_fraction = std::max(m.max_limb_fraction, f);
    if (!hit || f >= options.limb_threshold) ++m.limb_samples;
  }
  if (m.limb_samples > 0) {
    m.status = ArcMapping::Status::Limb;
    m.message = std::to_string(m.limb_samples) + " samples at or beyond the limb (|x|/R >= " +
                std::to_string(options.limb_threshold) + ")";
    return m;
  }
  // ds^2 = (dz / cos alpha)^2 + (rho dphi)^2 along the cone; exact for a horizontal circle.
  const double cos_a = std::cos(cone.half_angle_rad);
  m.s.assign(n, 0.0);
  m.r.assign(n, 0.0);
  double r_sum = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    m.r[i] = cv::norm(m.points[i]);
    r_sum += m.r[i];
    if (i == 0) continue;
    const Vec3& p0 = m.points[i - 1];
    const Vec3& p1 = m.points[i];
    const double rho = 0.5 * (std::hypot(p0[0], p0[1]) + std::hypot(p1[0], p1[1]));
    double dphi = azimuth(p1) - azimuth(p0);
    if (dphi > M_PI) dphi -= 2 * M_PI;
    if (dphi < -M_PI) dphi += 2 * M_PI;
    const double dz = (p1[2] - p0[2]) / (cos_a > 1e-12 ? cos_a : 1e-12);
    m.s[i] = m.s[i - 1] + std::hypot(dz, rho * dphi);
  }
  m.mean_r_mm = r_sum / static_cast<double>(n);
  for (std::size_t i = 1; i < n; ++i) {
    if (!(m.s[i] > m.s[i - 1])) {
      m.status = ArcMapping::Status::Degenerate;
      m.message = "consecutive samples map to the same point on the curtain";
      return m;
    }
  }
  return m;
}

double arc_blur_gain(const Camera& camera, const Cone& cone, std::span<const cv::Point2d> samples,
                     std::optional<double> axis_px_x) {
  Camera cam = camera;
  if (axis_px_x && cam.projection == Projection::Orthographic) cam.impact_px.x = *axis_px_x;
  constexpr double h = 0.5;  // px: central differences over one pixel
  auto phi_at = [&](cv::Point2d px) -> std::optional<double> {
    auto p = intersect_front_sheet(pixel_ray(cam, px), cone);
    if (!p) return std::nullopt;
    return azimuth(*p);
  };
  auto wrap = [](double d) { return d > M_PI ? d - 2 * M_PI : d < -M_PI ? d + 2 * M_PI : d; };
  double sum = 0.0;
  int count = 0;
  for (const auto& px : samples) {
    auto centre = intersect_front_sheet(pixel_ray(cam, px), cone);
    auto ul = phi_at({px.x - h, px.y}), ur = phi_at({px.x + h, px.y});
    auto vu = phi_at({px.x, px.y - h}), vd = phi_at({px.x, px.y + h});
    if (!centre || !ul || !ur || !vu || !vd) continue;
    const double rho = std::hypot((*centre)[0], (*centre)[1]);
    const double du = wrap(*ur - *ul) / (2 * h), dv = wrap(*vd - *vu) / (2 * h);
    sum += rho * rho * (du * du + dv * dv);
    ++count;
  }
  return count > 0 ? sum / count : 0.0;
}

Silhouette measure_silhouette(const cv::Mat& grey, double row, const SilhouetteOptions& options) {
  Silhouette s;
  if (grey.empty() || grey.type() != CV_32FC1) {
    s.message = "silhouette needs a single-channel float image";
    return s;
  }
  const int w = grey.cols;
  const int y_mid = static_cast<int>(std::lround(row));
  const int half = std::max(0, options.rows_averaged / 2);
  std::vector<double> profile(w, 0.0);
  int rows = 0;
  for (int y = y_mid - half; y <= y_mid + half; ++y) {
    if (y < 0 || y >= grey.rows) continue;
    const float* p = grey.ptr<float>(y);
    for (int x = 0; x < w; ++x) profile[x] += p[x];
    ++rows;
  }
  if (rows == 0 || w < 8) {
    s.message = "row " + std::to_string(y_mid) + " is outside the image";
    return s;
  }
  for (auto& v : profile) v /= rows;
  // Background: the median of the outermost columns on both sides.
  const int edge = std::max(2, static_cast<int>(std::lround(options.edge_fraction * w)));
  std::vector<double> outer;
  for (int x = 0; x < edge; ++x) {
    outer.push_back(profile[x]);
    outer.push_back(profile[w - 1 - x]);
  }
  s.background = upper_median(outer);
  // Curtain level: the median of what rises above a first threshold halfway to the maximum.
  const double peak = *std::max_element(profile.begin(), profile.end());
  std::vector<double> inner;
  for (double v : profile)
    if (v > 0.5 * (s.background + peak)) inner.push_back(v);
  if (inner.empty() || !(peak > s.background)) {
    s.message = "no curtain on row " + std::to_string(y_mid);
    return s;
  }
  s.level = upper_median(inner);
  s.threshold = 0.5 * (s.background + s.level);
  int left = -1, right = -1;
  for (int x = 1; x < w; ++x)
    if (profile[x] >= s.threshold && profile[x - 1] < s.threshold) { left = x; break; }
  for (int x = w - 2; x >= 0; --x)
    if (profile[x] >= s.threshold && profile[x + 1] < s.threshold) { right = x; break; }
  if (left < 0 || right < 0 || right <= left) {
    s.message = "the curtain's edges on row " + std::to_string(y_mid) + " are not inside the image";
    return s;
  }
  // Sub-pixel: linear interpolation of the threshold crossing.
  auto cross = [&](int inside, int outside) {
    const double a = profile[outside], b = profile[inside];
    const double f = b != a ? (s.threshold - a) / (b - a) : 0.5;
    return outside + (inside - outside) * f;
  };
  s.left_px = cross(left, left - 1);
  s.right_px = cross(right, right + 1);
  s.found = true;
  return s;
}

std::vector<Silhouette> measure_band_silhouettes(const cv::Mat& grey, std::span<const double> rows,
                                                 const SilhouetteOptions& options) {
  std::vector<Silhouette> out;
  out.reserve(rows.size());
  for (double row : rows) {
    out.push_back(measure_silhouette(grey, row, options));
    if (!out.back().found) {
      Silhouette failed = out.back();
      return std::vector<Silhouette>(rows.size(), failed);
    }
  }
  if (rows.size() < 3) return out;
  // Least squares of edge = a + b (row - mean row), for each edge.
  double mean = 0.0;
  for (double r : rows) mean += r;
  mean /= static_cast<double>(rows.size());
  double syy = 0.0, sl = 0.0, sr = 0.0, sly = 0.0, sry = 0.0;
  for (std::size_t i = 0; i < rows.size(); ++i) {
    const double d = rows[i] - mean;
    syy += d * d;
    sl += out[i].left_px;
    sr += out[i].right_px;
    sly += out[i].left_px * d;
    sry += out[i].right_px * d;
  }
  const double n = static_cast<double>(rows.size());
  const double bl = syy > 0.0 ? sly / syy : 0.0, br = syy > 0.0 ? sry / syy : 0.0;
  for (std::size_t i = 0; i < rows.size(); ++i) {
    const double d = rows[i] - mean;
    out[i].left_px = sl / n + bl * d;
    out[i].right_px = sr / n + br * d;
  }
  return out;
}

double line_reference_height_mm(const Camera& camera, cv::Point2d middle_px) {
  if (camera.projection == Projection::Orthographic) return row_height_mm(camera, middle_px.y);
  const Ray ray = pixel_ray(camera, middle_px);
  // Point of the ray closest to the z axis (minimise the horizontal distance).
  const double dh2 = ray.direction[0] * ray.direction[0] + ray.direction[1] * ray.direction[1];
  const double t = dh2 > 0 ? -(ray.origin[0] * ray.direction[0] + ray.origin[1] * ray.direction[1]) / dh2 : 0.0;
  return ray.origin[2] + ray.direction[2] * t;
}

double radius_from_silhouette(const Camera& camera, const Silhouette& silhouette, double row,
                              double ref_height_mm, double half_angle_rad) {
  if (camera.projection == Projection::Orthographic) return silhouette.half_width_px() * camera.mm_per_px;
  // Tangent ray: R = min_t [rho_xy(p(t)) - (p_z(t) - h_ref) tan(alpha)], a convex function of t.
  const double b = std::tan(half_angle_rad);
  auto edge_radius = [&](double x_px) {
    const Ray ray = pixel_ray(camera, cv::Point2d(x_px, row));
    auto f = [&](double t) {
      const Vec3 p = ray.origin + ray.direction * t;
      return std::hypot(p[0], p[1]) - (p[2] - ref_height_mm) * b;
    };
    double lo = 0.0, hi = 4.0 * cv::norm(ray.origin) + 1.0;
    for (int it = 0; it < 200; ++it) {  // golden-section search
      const double m1 = lo + (hi - lo) * 0.381966011250105, m2 = hi - (hi - lo) * 0.381966011250105;
      if (f(m1) < f(m2)) hi = m2; else lo = m1;
    }
    return f(0.5 * (lo + hi));
  };
  return 0.5 * (edge_radius(silhouette.left_px) + edge_radius(silhouette.right_px));
}

}  // namespace ejecta
