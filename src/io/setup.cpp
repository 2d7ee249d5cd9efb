// `ejecta setup` (include/ejecta/io/setup.hpp): the geometry of a shot from its frames.
#include "ejecta/io/setup.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>

#include <nlohmann/json.hpp>

#include <opencv2/imgproc.hpp>

#include "ejecta/core/error.hpp"
#include "ejecta/core/stats.hpp"
#include "ejecta/core/text.hpp"
#include "ejecta/io/io.hpp"
#include "ejecta/stages/frames.hpp"
#include "ejecta/stages/geometry.hpp"
#include "ejecta/stages/png_file.hpp"
#include "setup_page_js.hpp"  // kSetupPageJs: src/io/setup_page.js, embedded at build time

namespace ejecta {

namespace fs = std::filesystem;

namespace {

constexpr double kRad = M_PI / 180.0;

// The q-quantile of `v` (nearest rank).
double quantile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  const auto k = static_cast<std::size_t>(std::clamp(q, 0.0, 1.0) * double(v.size() - 1) + 0.5);
  return v[std::min(k, v.size() - 1)];
}

// Percentiles of a float frame (sampled on at most ~65 000 pixels: the frame's brightness range
// does not need every one).
std::pair<double, double> brightness_range(const cv::Mat& grey) {
  std::vector<float> s;
  const std::size_t n = grey.total(), step = std::max<std::size_t>(1, n / 65536);
  const float* p = grey.ptr<float>();  // to_grey's result is continuous
  for (std::size_t k = 0; k < n; k += step) s.push_back(p[k]);
  std::sort(s.begin(), s.end());
  const auto at = [&](double q) { return double(s[std::size_t(q * double(s.size() - 1))]); };
  return {at(0.10), at(0.995)};
}

double saturated_share(const cv::Mat& grey, double full_scale) {
  const int hits = cv::countNonZero(grey >= float(full_scale));
  return double(hits) / double(grey.total());
}

struct LineFit {
  double a = 0.0, b = 0.0;  // x = a + b y
};

LineFit fit_line(const std::vector<double>& y, const std::vector<double>& x) {
  const double n = double(y.size());
  double my = 0.0, mx = 0.0;
  for (std::size_t k = 0; k < y.size(); ++k) {
    my += y[k];
    mx += x[k];
  }
  my /= n;
  mx /= n;
  double syy = 0.0, sxy = 0.0;
  for (std::size_t k = 0; k < y.size(); ++k) {
    syy += (y[k] - my) * (y[k] - my);
    sxy += (y[k] - my) * (x[k] - mx);
  }
  LineFit f;
  f.b = syy > 0.0 ? sxy / syy : 0.0;
  f.a = mx - f.b * my;
  return f;
}

// The silhouette's lower end below `bottom_row`: where the brightness down the curtain's middle
// columns crosses halfway between the curtain and what lies below (sub-pixel, the same
// convention as the side edges: a pixel half covered reads halfway).
std::optional<double> lower_end(const cv::Mat& grey, int bottom_row, double x_lo, double x_hi) {
  const int x0 = std::clamp(int(std::ceil(x_lo)), 0, grey.cols - 1);
  const int x1 = std::clamp(int(std::floor(x_hi)), x0, grey.cols - 1);
  const auto row_mean = [&](int y) {
    const float* p = grey.ptr<float>(y);
    double s = 0.0;
    for (int x = x0; x <= x1; ++x) s += p[x];
    return s / double(x1 - x0 + 1);
  };
  const int inside_from = bottom_row - 6, inside_to = bottom_row - 3;
  const int below_from = bottom_row + 3, below_to = std::min(grey.rows - 1, bottom_row + 6);
  if (inside_from < 0 || below_from > below_to) return std::nullopt;
  double level = 0.0, under = 0.0;
  for (int y = inside_from; y <= inside_to; ++y) level += row_mean(y) / 4.0;
  for (int y = below_from; y <= below_to; ++y)
    under += row_mean(y) / double(below_to - below_from + 1);
  const double threshold = 0.5 * (level + under);
  for (int y = inside_to + 1; y <= below_to; ++y) {
    const double a = row_mean(y - 1), b = row_mean(y);
    if (a >= threshold && b < threshold) return (y - 1) + (a - threshold) / (a - b);
  }
  return std::nullopt;
}

SetupFrame examine_frame(const cv::Mat& grey, std::size_t index, double full_scale,
                         const SetupOptions& o) {
  const bool perspective = o.focal_px.has_value();
  SetupFrame f;
  f.index = index;
  const auto [background, bright] = brightness_range(grey);
  const double range = bright - background;
  if (const double share = saturated_share(grey, full_scale); share > o.max_saturated) {
    std::ostringstream m;
    m << "saturated (" << std::lround(100.0 * share) << " % of its pixels at full scale)";
    f.problem = m.str();
    return f;
  }
  if (range < o.min_contrast * full_scale) {
    std::ostringstream m;
    m << "too dark (brightness range " << std::lround(range) << " of full scale "
      << std::lround(full_scale) << ")";
    f.problem = m.str();
    return f;
  }
  // Rows where the curtain stands out; the longest run of them is the silhouette.
  std::vector<Silhouette> rows(std::size_t(grey.rows));
  std::vector<bool> on(std::size_t(grey.rows), false);
  for (int y = 0; y < grey.rows; ++y) {
    rows[y] = measure_silhouette(grey, y);
    on[y] = rows[y].found && rows[y].level - rows[y].background >= o.row_contrast * range &&
            rows[y].half_width_px() >= o.min_half_width_px;
  }
  int best_top = 0, best_len = 0;
  for (int y = 0; y < grey.rows;) {
    if (!on[y]) {
      ++y;
      continue;
    }
    int e = y;
    while (e < grey.rows && on[e]) ++e;
    if (e - y > best_len) {
      best_len = e - y;
      best_top = y;
    }
    y = e;
  }
  if (best_len < o.min_rows) {
    f.problem = "no silhouette (" + std::to_string(best_len) + " rows stand out, " +
                std::to_string(o.min_rows) + " needed)";
    return f;
  }
  f.top_row = best_top;
  f.bottom_row = best_top + best_len - 1;
  // The edges, fitted away from the silhouette's ends: partly covered rows, and in perspective
  // the images of the top and base circles (ellipses whose sides curve into the generators').
  std::vector<double> ys, ls, rs;
  const int trim_top = perspective ? std::max(2, int(0.3 * best_len)) : 2;
  const int trim_bottom = perspective ? std::max(2, int(0.15 * best_len)) : 2;
  f.fit_top = f.top_row + trim_top;
  f.fit_bottom = f.bottom_row - trim_bottom;
  for (int y = f.fit_top; y <= f.fit_bottom; ++y) {
    ys.push_back(y);
    ls.push_back(rows[y].left_px);
    rs.push_back(rows[y].right_px);
  }
  const LineFit left = fit_line(ys, ls), right = fit_line(ys, rs);
  f.left0 = left.a;
  f.left1 = left.b;
  f.right0 = right.a;
  f.right1 = right.b;
  const double opening = std::atan(0.5 * (left.b - right.b)) / kRad;
  if (!(opening >= o.min_half_angle_deg && opening <= o.max_half_angle_deg)) {
    std::ostringstream m;
    m.precision(3);
    m << "no cone (the silhouette opens at " << opening << " deg, outside " << o.min_half_angle_deg
      << " .. " << o.max_half_angle_deg << ")";
    f.problem = m.str();
    return f;
  }
  if (f.bottom_row >= grey.rows - 4) {
    f.problem = "no surface (the silhouette reaches the image's bottom row)";
    return f;
  }
  const double xl = left.a + left.b * f.bottom_row, xr = right.a + right.b * f.bottom_row;
  const double mid = 0.5 * (xl + xr), quarter = 0.25 * (xr - xl);
  const auto end = lower_end(grey, f.bottom_row, mid - quarter, mid + quarter);
  if (!end) {
    f.problem = "no surface (no lower end of the silhouette is found below row " +
                std::to_string(f.bottom_row) + ")";
    return f;
  }
  f.surface_row = *end;
  const double sl = left.a + left.b * f.surface_row, sr = right.a + right.b * f.surface_row;
  f.axis_px = 0.5 * (sl + sr);
  f.base_radius_px = 0.5 * (sr - sl);
  // Going up (y decreasing) each edge moves out by tan(alpha) per pixel.
  f.half_angle_deg = opening;
  f.curtain = true;
  return f;
}

// "frames 3-7, 9: too dark (...); frame 12: no silhouette (...)": runs of examined frames that
// failed for the same kind of reason (the text before its details in parentheses).
std::string frames_by_reason(const std::vector<SetupFrame>& frames) {
  const auto kind = [](const std::string& p) { return p.substr(0, p.find(" (")); };
  struct Group {
    std::string reason;
    std::vector<std::pair<std::size_t, std::size_t>> runs;
    std::size_t count = 0;
  };
  std::vector<Group> groups;
  for (std::size_t k = 0; k < frames.size(); ++k) {
    if (frames[k].curtain) continue;
    auto g = std::find_if(groups.begin(), groups.end(), [&](const Group& x) {
      return kind(x.reason) == kind(frames[k].problem);
    });
    if (g == groups.end()) g = groups.insert(groups.end(), Group{frames[k].problem, {}, 0});
    const bool continues =
        k > 0 && !frames[k - 1].curtain && kind(frames[k - 1].problem) == kind(frames[k].problem);
    if (continues)
      g->runs.back().second = frames[k].index;
    else
      g->runs.push_back({frames[k].index, frames[k].index});
    ++g->count;
  }
  std::string out;
  for (const Group& g : groups) {
    if (!out.empty()) out += "; ";
    out += g.count == 1 ? "frame " : "frames ";
    for (std::size_t k = 0; k < g.runs.size(); ++k) {
      if (k) out += ", ";
      out += std::to_string(g.runs[k].first);
      if (g.runs[k].second > g.runs[k].first) {
        out += '-';
        out += std::to_string(g.runs[k].second);
      }
    }
    out += ": ";
    out += g.reason;
  }
  return out;
}

std::string num(double v, int digits = 6) {
  std::string t = format_significant(v, digits);
  if (t.find_first_of(".e") == std::string::npos) t += ".0";
  return t;
}

std::string toml_string(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') out += '\\';
    out += c;
  }
  return out + "\"";
}

// The shot's name: the shot.toml's folder, else the source's (a folder "frames" gives its
// parent's name), made a plain name.
std::string shot_name(const fs::path& shot_toml, const fs::path& source) {
  std::string name = fs::absolute(shot_toml).lexically_normal().parent_path().filename().string();
  if (name.empty()) {
    fs::path s = fs::absolute(source).lexically_normal();
    if (s.filename().empty()) s = s.parent_path();
    name = s.stem().string();
  }
  for (char& c : name)
    if (c == '/' || c == '\\' || c == '"') c = '_';
  if (name.empty() || name == "." || name == "..") name = "shot";
  return name;
}

// Millimetres on the curtain's front sheet, of radius R, per pixel across the image: the scale
// on the axis plane for the orthographic camera; the sheet's depth over the focal length for the
// perspective camera looking horizontally.
double sheet_mm_per_px(const Camera& camera, double radius_mm) {
  if (camera.projection == Projection::Orthographic) return camera.mm_per_px;
  return (-camera.position_mm[1] - radius_mm) / camera.focal_px;
}

// The edge fraction |x| / R of a line's ends in frame f (R the curtain's radius at the line).
double edge_fraction(const SetupLine& line, const SetupFrame& f, double half_angle_deg,
                     const Camera& camera) {
  const double r_mm = f.base_radius_mm + line.height_mm * std::tan(half_angle_deg * kRad);
  const double half_span_mm =
      0.5 * std::abs(line.to_px.x - line.from_px.x) * sheet_mm_per_px(camera, r_mm);
  return r_mm > 0.0 ? half_span_mm / r_mm : INFINITY;
}

// Height above the surface (mm) at which the curtain is seen on image row y, on the axis' column.
double height_of_row(const Camera& camera, double axis_px, double y) {
  if (camera.projection == Projection::Orthographic) return row_height_mm(camera, y);
  return line_reference_height_mm(camera, {axis_px, y});
}

// The perspective camera from what the frames show: the distance from the scale, the impact
// point's pixel (the silhouette's lower end is the front of the base circle, nearer the camera
// than the axis, so it lies below the impact point's image by the ratio of their depths) placing
// the camera sideways and in height; then in each frame the half-angle and base radius solved
// through the camera (each edge's ray tangent to the cone, radius_from_silhouette) at two rows.
void place_perspective(SetupResult& r, std::vector<SetupFrame*>& with, double focal_px,
                       cv::Point2d principal) {
  const double d = focal_px * r.mm_per_px;
  std::vector<double> us, vs;
  for (const SetupFrame* f : with) {
    const double w = f->base_radius_px;
    const double r0 = d * w / std::sqrt(focal_px * focal_px + w * w);
    us.push_back(f->axis_px);
    vs.push_back(principal.y + (f->surface_row - principal.y) * (d - r0) / d);
  }
  const double u = median(us), v = median(vs);
  Camera& c = r.camera;
  c.projection = Projection::Perspective;
  c.focal_px = focal_px;
  c.principal_px = principal;
  c.pitch_deg = 0.0;
  c.position_mm = Vec3((principal.x - u) * d / focal_px, -d, (v - principal.y) * d / focal_px);
  r.impact_px = {u, v};
  r.surface_row_px = v;
  for (SetupFrame* f : with) {
    const double y1 = f->fit_top, y2 = f->fit_bottom;
    const auto silhouette = [&](double y) {
      Silhouette s;
      s.found = true;
      s.left_px = f->left0 + f->left1 * y;
      s.right_px = f->right0 + f->right1 * y;
      return s;
    };
    const double h1 = height_of_row(c, u, y1), h2 = height_of_row(c, u, y2);
    double alpha = f->half_angle_deg * kRad, r2 = 0.0;
    for (int k = 0; k < 20; ++k) {
      const double r1 = radius_from_silhouette(c, silhouette(y1), y1, h1, alpha);
      r2 = radius_from_silhouette(c, silhouette(y2), y2, h2, alpha);
      alpha = std::atan((r1 - r2) / (h1 - h2));
    }
    f->half_angle_deg = alpha / kRad;
    f->base_radius_mm = r2 - h2 * std::tan(alpha);
  }
}

std::vector<std::uint8_t> overlay_png(const cv::Mat& grey, const SetupResult& r,
                                      const SetupFrame& f) {
  double lo = 0.0, hi = 0.0;
  cv::minMaxLoc(grey, &lo, &hi);
  cv::Mat g8;
  grey.convertTo(g8, CV_8U, hi > lo ? 255.0 / (hi - lo) : 1.0,
                 hi > lo ? -lo * 255.0 / (hi - lo) : 0.0);
  cv::Mat img;
  cv::cvtColor(g8, img, cv::COLOR_GRAY2BGR);
  const auto pt = [](double x, double y) {
    return cv::Point(int(std::lround(x)), int(std::lround(y)));
  };
  const cv::Scalar green(0, 200, 0), blue(255, 128, 0), red(0, 0, 255), yellow(0, 220, 255);
  cv::line(img, pt(f.left0 + f.left1 * f.top_row, f.top_row),
           pt(f.left0 + f.left1 * f.surface_row, f.surface_row), green, 1);
  cv::line(img, pt(f.right0 + f.right1 * f.top_row, f.top_row),
           pt(f.right0 + f.right1 * f.surface_row, f.surface_row), green, 1);
  cv::line(img, pt(0, r.surface_row_px), pt(r.width - 1, r.surface_row_px), blue, 1);
  cv::drawMarker(img, pt(r.impact_px.x, r.impact_px.y), red, cv::MARKER_CROSS, 9, 1);
  for (const SetupLine& l : r.lines)
    cv::line(img, pt(l.from_px.x, l.from_px.y), pt(l.to_px.x, l.to_px.y), yellow, 1);
  return encode_png(img);
}

std::string make_toml(const SetupResult& r, const SetupOptions& o, const fs::path& source,
                      const std::string& scale_note, bool times_from_source, double interval,
                      double first_time) {
  const std::vector<const SetupFrame*> with = [&] {
    std::vector<const SetupFrame*> v;
    for (const SetupFrame& f : r.frames)
      if (f.curtain) v.push_back(&f);
    return v;
  }();
  std::ostringstream t;
  fs::path folder = fs::absolute(o.shot_toml).lexically_normal().parent_path();
  fs::path rel = fs::absolute(source).lexically_normal().lexically_relative(folder);
  if (rel.empty()) rel = fs::absolute(source).lexically_normal();
  t << "# Written by `ejecta setup`: the geometry found in the frames themselves";
  if (!o.overlay_name.empty()) t << " (drawn in " << o.overlay_name << ")";
  t << ".\n# Check it before `ejecta analyse`; every value may be edited.\n";
  t << "name = " << toml_string(shot_name(o.shot_toml, source)) << "\n\n[frames]\n";
  t << "source = " << toml_string(rel.generic_string()) << "\n";
  t << "# " << with.size() << " of the " << r.frames.size()
    << " frames examined show the curtain; the first with ejecta is frame " << r.first_frame
    << ", the last " << r.last_frame << "\n";
  const std::string rejected = frames_by_reason(r.frames);
  if (!rejected.empty()) t << "# not used: " << rejected << "\n";
  t << "first_index = " << r.first_frame << "\nlast_index = " << r.last_frame << "\n";
  if (times_from_source) {
    t << "# frame times from the source: " << num(interval) << " ms apart, frame " << r.first_frame
      << " at " << num(first_time) << " ms (times after the camera's trigger)\n";
  }
  if (r.interval_ms) t << "interval_ms = " << num(*r.interval_ms, 12) << "\n";
  if (r.first_ms) t << "first_ms = " << num(*r.first_ms, 12) << "\n";
  t << "\n[target]\n";
  if (r.crater_estimated)
    t << "# ESTIMATED as twice the largest base radius seen: give the measured crater here\n";
  t << "crater_diameter_mm = " << num(r.crater_diameter_mm) << "\n\n[camera]\n";
  std::vector<double> xs, ss;
  for (const SetupFrame* f : with) {
    xs.push_back(f->axis_px);
    ss.push_back(f->surface_row);
  }
  const std::string lower_end = "the silhouette's lower end is row " + num(median(ss), 5) + " (" +
                                num(quantile(ss, 0.0), 5) + " .. " + num(quantile(ss, 1.0), 5) +
                                " over the frames), the curtain's axis column " +
                                num(r.impact_px.x, 6) + " (" + num(quantile(xs, 0.0), 5) + " .. " +
                                num(quantile(xs, 1.0), 5) + ")";
  const Camera& c = r.camera;
  if (c.projection == Projection::Orthographic) {
    t << "projection = \"orthographic\"\n# " << scale_note << "\n";
    t << "mm_per_px = " << num(r.mm_per_px, 10) << "\n";
    t << "# " << lower_end << ": the impact point is the axis on the surface\n";
    t << "impact_px = [" << num(r.impact_px.x, 7) << ", " << num(r.impact_px.y, 7) << "]\n\n";
  } else {
    t << "projection = \"perspective\"\nfocal_px = " << num(c.focal_px, 10) << "\n";
    t << "principal_px = [" << num(c.principal_px.x, 8) << ", " << num(c.principal_px.y, 8)
      << "]\n";
    t << "# " << scale_note << " on the axis plane: the camera is " << num(-c.position_mm[1], 6)
      << " mm from the axis; " << lower_end << ", the front of the base circle, so the impact\n"
      << "# point's image is [" << num(r.impact_px.x, 6) << ", " << num(r.impact_px.y, 6)
      << "]\nposition_mm = [" << num(c.position_mm[0], 8) << ", " << num(c.position_mm[1], 8)
      << ", " << num(c.position_mm[2], 8) << "]\npitch_deg = 0.0\n\n";
  }
  std::vector<double> angles;
  for (const SetupFrame* f : with) angles.push_back(f->half_angle_deg);
  t << "[curtain]\nradius = \"auto\"\n# the silhouette's opening, median of " << with.size()
    << " frames (" << num(quantile(angles, 0.0), 4) << " .. " << num(quantile(angles, 1.0), 4)
    << " deg); the base radius grows from " << num(with.front()->base_radius_mm, 4) << " mm (frame "
    << with.front()->index << ") to " << num(with.back()->base_radius_mm, 4) << " mm (frame "
    << with.back()->index << ")\nhalf_angle_deg = " << num(r.half_angle_deg, 6) << "\n";
  for (const SetupLine& l : r.lines) {
    t << "\n[[lines]]\nname = " << toml_string(l.name) << "\n# " << num(l.height_mm, 5)
      << " mm above the surface; |x| / R at its ends " << num(l.edge_fraction_first, 3)
      << " (frame " << r.first_frame << ") .. " << num(l.edge_fraction_last, 3) << " (frame "
      << r.last_frame << "); inside the silhouette in " << l.frames_inside << " of " << with.size()
      << " frames\n";
    t << "from_px = [" << num(l.from_px.x, 8) << ", " << num(l.from_px.y, 8) << "]\n";
    t << "to_px = [" << num(l.to_px.x, 8) << ", " << num(l.to_px.y, 8) << "]\n";
    t << "samples = " << l.samples << "\n";
  }
  t << "\n[analysis]\n# five frames a window, the first centred on frame " << r.first_frame
    << "'s time\nstart_ms = " << num(first_time - 0.5 * interval, 12)
    << "\nwindow_ms = " << num(5.0 * interval, 12) << "\n";
  return t.str();
}

// A frame as an 8-bit PNG data URI, stretched from its darkest to its brightest value.
std::string png_data_uri(const cv::Mat& grey) {
  double lo = 0.0, hi = 0.0;
  cv::minMaxLoc(grey, &lo, &hi);
  cv::Mat g8;
  grey.convertTo(g8, CV_8U, hi > lo ? 255.0 / (hi - lo) : 1.0,
                 hi > lo ? -lo * 255.0 / (hi - lo) : 0.0);
  const std::vector<std::uint8_t> png = encode_png(g8);
  return "data:image/png;base64," + base64_encode(std::string(png.begin(), png.end()));
}

// The check page: the frames and the geometry as JSON (closing tags escaped so that no string
// ends the <script> early), the shot.toml, and the page's script.
std::string check_page(const SetupResult& r,
                       const std::vector<std::pair<std::size_t, std::string>>& pngs) {
  nlohmann::json d;
  d["width"] = r.width;
  d["height"] = r.height;
  d["projection"] =
      r.camera.projection == Projection::Orthographic ? "orthographic" : "perspective";
  d["impact"] = {r.impact_px.x, r.impact_px.y};
  d["surface_row"] = r.surface_row_px;
  d["toml"] = r.shot_toml;
  d["lines"] = nlohmann::json::array();
  for (const SetupLine& l : r.lines)
    d["lines"].push_back(
        {{"name", l.name}, {"from", {l.from_px.x, l.from_px.y}}, {"to", {l.to_px.x, l.to_px.y}}});
  d["frames"] = nlohmann::json::array();
  for (const auto& [k, uri] : pngs) {
    const SetupFrame& f = r.frames[k];
    nlohmann::json jf = {{"index", f.index}, {"png", uri}, {"problem", f.problem}};
    if (f.curtain)
      jf["edges"] = {{"top", f.top_row}, {"bottom", f.surface_row}, {"l0", f.left0},
                     {"l1", f.left1},    {"r0", f.right0},          {"r1", f.right1}};
    else
      jf["edges"] = nullptr;
    d["frames"].push_back(jf);
  }
  std::string json = d.dump();
  for (std::size_t at = 0; (at = json.find("</", at)) != std::string::npos; at += 3)
    json.replace(at, 2, "<\\/");
  std::ostringstream h;
  h << "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
    << "<title>ejecta setup: check the geometry</title><style>"
    << "body{font-family:sans-serif;margin:1em;background:#fafafa;color:#222}"
    << "canvas{border:1px solid #888;cursor:crosshair;touch-action:none;max-width:100%}"
    << "textarea{width:100%;height:28em;font-family:monospace;font-size:12px}"
    << "</style></head><body>\n<h1>Check the geometry</h1>\n"
    << "<p>Green: the silhouette's edges; blue: the surface row; red: the impact point; yellow: "
    << "the lines. Drag the impact point or a line; the shot.toml below follows.</p>\n"
    << "<p><input type=\"range\" id=\"slider\" min=\"0\" max=\"0\" value=\"0\"> "
    << "<span id=\"frame-label\"></span></p>\n<canvas id=\"frame\"></canvas>\n"
    << "<p><button id=\"copy\">Copy</button> <button id=\"download\">Download shot.toml"
    << "</button></p>\n<textarea id=\"toml\" spellcheck=\"false\"></textarea>\n"
    << "<script type=\"application/json\" id=\"setup-data\">" << json << "</script>\n"
    << "<script>\n"
    << kSetupPageJs << "</script>\n</body></html>\n";
  return h.str();
}

SetupResult refused(SetupResult r, std::string status, std::string message) {
  r.status = std::move(status);
  r.message = std::move(message);
  r.shot_toml.clear();
  return r;
}

}  // namespace

SetupResult setup_shot(const fs::path& source, const SetupOptions& o) {
  SetupResult r;
  std::unique_ptr<FrameSource> src = open_frames(source);
  const FrameInfo& info = src->info();
  r.width = info.width;
  r.height = info.height;

  // Scale.
  std::string scale_note;
  if (o.mm_per_px) {
    r.mm_per_px = *o.mm_per_px;
    scale_note = "scale as given (--mm-per-px)";
  } else if (o.known_length) {
    const double px = cv::norm(o.known_length->to_px - o.known_length->from_px);
    if (!(px > 0.0) || !(o.known_length->mm > 0.0))
      return refused(r, "no_scale", "the known length needs two distinct points and mm > 0");
    r.mm_per_px = o.known_length->mm / px;
    scale_note =
        "scale from a known length: " + num(o.known_length->mm) + " mm over " + num(px, 6) + " px";
  } else {
    return refused(r, "no_scale", "no scale: give mm per pixel or a known length in the image");
  }
  if (!(r.mm_per_px > 0.0) || !std::isfinite(r.mm_per_px))
    return refused(r, "no_scale", "the scale must be a positive number of mm per pixel");

  // Frames.
  const double full_scale = std::ldexp(1.0, info.bits_used) - 1.0;
  const std::size_t n = info.frames;
  const std::size_t step = std::max<std::size_t>(1, (n + o.max_frames - 1) / o.max_frames);
  const std::size_t examined = (n + step - 1) / step;
  const std::size_t page_step = std::max<std::size_t>(
      1, (examined + o.page_frames - 1) / std::max<std::size_t>(1, o.page_frames));
  std::vector<std::pair<std::size_t, std::string>> pngs;  // (examined frame, data URI)
  for (std::size_t i = 0; i < n; i += step) {
    const cv::Mat grey = to_grey(src->read(i));
    if (o.check_page && r.frames.size() % page_step == 0)
      pngs.emplace_back(r.frames.size(), png_data_uri(grey));
    r.frames.push_back(examine_frame(grey, i, info.channels == 1 ? full_scale : 255.0, o));
  }
  std::vector<SetupFrame*> with;
  for (SetupFrame& f : r.frames)
    if (f.curtain) with.push_back(&f);
  if (with.empty()) {
    const bool surface = std::any_of(r.frames.begin(), r.frames.end(), [](const SetupFrame& f) {
      return f.problem.rfind("no surface", 0) == 0;
    });
    return refused(r, surface ? "no_surface" : "no_curtain",
                   std::string(surface ? "no surface found" : "no curtain found") + " in the " +
                       std::to_string(r.frames.size()) +
                       " frames examined: " + frames_by_reason(r.frames));
  }
  r.first_frame = with.front()->index;
  r.last_frame = with.back()->index;
  std::vector<double> xs, ss;
  for (const SetupFrame* f : with) {
    xs.push_back(f->axis_px);
    ss.push_back(f->surface_row);
  }
  if (o.focal_px) {
    place_perspective(
        r, with, *o.focal_px,
        o.principal_px.value_or(cv::Point2d(0.5 * (r.width - 1), 0.5 * (r.height - 1))));
  } else {
    r.surface_row_px = median(ss);
    r.impact_px = {median(xs), r.surface_row_px};
    r.camera.projection = Projection::Orthographic;
    r.camera.mm_per_px = r.mm_per_px;
    r.camera.impact_px = r.impact_px;
    for (SetupFrame* f : with) f->base_radius_mm = f->base_radius_px * r.mm_per_px;
  }
  std::vector<double> angles;
  double largest_base = 0.0;
  for (const SetupFrame* f : with) {
    angles.push_back(f->half_angle_deg);
    largest_base = std::max(largest_base, f->base_radius_mm);
  }
  r.half_angle_deg = median(angles);
  if (!(r.half_angle_deg > 0.0 && r.half_angle_deg < 90.0))
    return refused(
        r, "no_curtain",
        "the silhouette does not open upwards (half-angle " + num(r.half_angle_deg, 4) + " deg)");
  if (o.crater_diameter_mm) {
    r.crater_diameter_mm = *o.crater_diameter_mm;
  } else {
    r.crater_diameter_mm = 2.0 * largest_base;
    r.crater_estimated = true;
  }

  // Times.
  double interval = 0.0, first_time = 0.0;
  const bool camera_file = info.format == "cine" || info.format == "mraw";
  bool times_from_source = false;
  if (o.interval_ms) {
    interval = *o.interval_ms;
  } else if (info.frame_rate_hz && *info.frame_rate_hz > 0.0 && camera_file) {
    interval = 1000.0 / *info.frame_rate_hz;
    times_from_source = true;
  } else if (src->frame_time_ms(0) && n > 1 && src->frame_time_ms(1)) {
    interval = (*src->frame_time_ms(n - 1) - *src->frame_time_ms(0)) / double(n - 1);
    r.interval_ms = interval;
  } else {
    return refused(r, "no_times",
                   "the source records no frame times: give the interval between frames");
  }
  if (o.interval_ms) r.interval_ms = interval;
  if (o.first_ms) {
    r.first_ms = *o.first_ms;
    first_time = *o.first_ms + double(r.first_frame) * interval;
  } else if (const auto t = src->frame_time_ms(r.first_frame)) {
    first_time = *t;
    if (!camera_file) r.first_ms = *src->frame_time_ms(0);
    times_from_source = camera_file;
  } else if (camera_file && info.trigger_ms) {
    first_time = *info.trigger_ms + double(r.first_frame) * interval;
  } else {
    return refused(r, "no_times", "the source records no time of its first frame: give it");
  }
  if (camera_file && !o.interval_ms && !o.first_ms) times_from_source = true;

  // Lines.
  const double tan_a = std::tan(r.half_angle_deg * kRad);
  const double half_span_px = 0.5 * double(o.samples - 1);
  std::vector<double> heights = o.heights_mm;
  const double margin_px = 3.0;
  const Camera& cam = r.camera;
  std::vector<double> tops;
  for (const SetupFrame* f : with)
    tops.push_back(height_of_row(cam, r.impact_px.x, f->top_row + margin_px));
  const double top_mm = median(tops);
  if (heights.empty()) {
    // The radius at which the line's ends sit at |x| / R = max_edge_fraction.
    const double q = o.max_edge_fraction;
    const double need_mm =
        cam.projection == Projection::Orthographic
            ? half_span_px * cam.mm_per_px / q
            : half_span_px * -cam.position_mm[1] / (cam.focal_px * q + half_span_px);
    std::vector<double> h_need;
    for (const SetupFrame* f : with) h_need.push_back((need_mm - f->base_radius_mm) / tan_a);
    const double lowest = std::max(margin_px * r.mm_per_px, quantile(h_need, o.default_quantile));
    const double h = std::ceil(lowest);
    if (h > top_mm)
      return refused(r, "no_line",
                     "no height fits a " + std::to_string(o.samples) + "-pixel line: it needs " +
                         num(h, 4) + " mm above the surface, the curtain is seen up to " +
                         num(top_mm, 4) + " mm");
    heights.push_back(h);
  }
  for (double h : heights) {
    SetupLine l;
    l.height_mm = h;
    l.samples = o.samples;
    l.name = "h" + num(h, 6);
    if (l.name.size() > 2 && l.name.substr(l.name.size() - 2) == ".0")
      l.name.resize(l.name.size() - 2);
    const auto at = project_to_image(cam, Vec3(0.0, 0.0, h));
    const double y = at ? at->y : -1.0;
    l.from_px = {r.impact_px.x - half_span_px, y};
    l.to_px = {r.impact_px.x + half_span_px, y};
    if (!(h > 0.0) || y < 0.0 || l.from_px.x < 0.0 || l.to_px.x > r.width - 1.0)
      return refused(r, "no_line",
                     "the line " + num(h, 5) + " mm above the surface (row " + num(y, 5) +
                         ", columns " + num(l.from_px.x, 5) + " .. " + num(l.to_px.x, 5) +
                         ") is not inside the " + std::to_string(r.width) + " x " +
                         std::to_string(r.height) + " image");
    for (const SetupFrame* f : with) {
      const double fl = f->left0 + f->left1 * y, fr = f->right0 + f->right1 * y;
      if (y >= f->top_row && fl < l.from_px.x && fr > l.to_px.x) ++l.frames_inside;
    }
    if (l.frames_inside == 0)
      return refused(r, "no_line",
                     "the line " + num(h, 5) + " mm above the surface (row " + num(y, 5) +
                         ") lies outside the curtain's silhouette in "
                         "every frame");
    l.edge_fraction_first = edge_fraction(l, *with.front(), r.half_angle_deg, cam);
    l.edge_fraction_last = edge_fraction(l, *with.back(), r.half_angle_deg, cam);
    r.lines.push_back(l);
  }

  r.shot_toml = make_toml(r, o, source, scale_note, times_from_source, interval, first_time);
  // What analyse would say of it, before anyone reads it.
  (void)parse_shot(r.shot_toml, o.shot_toml);

  const SetupFrame& shown = *with[with.size() / 2];
  r.overlay_png = overlay_png(to_grey(src->read(shown.index)), r, shown);
  if (o.check_page) r.check_page_html = check_page(r, pngs);
  return r;
}

}  // namespace ejecta
