// Particles into camera frames (particle_render.hpp).
#include "ejecta/render/particle_render.hpp"

#include <fnmatch.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <random>
#include <sstream>
#include <system_error>

#include <nlohmann/json.hpp>

#include "ejecta/analysis/enum_names.hpp"
#include "ejecta/core/atomic_file.hpp"
#include "ejecta/core/config.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/core/json_values.hpp"
#include "ejecta/core/stats.hpp"
#include "ejecta/core/text.hpp"
#include "ejecta/stages/frames.hpp"
#include "ejecta/stages/png_file.hpp"

namespace ejecta {

namespace fs = std::filesystem;

namespace {

std::string fmt(double v) {
  return format_significant(v, 10);
}

// Image pixels per mm of the curtain at height z on the axis: 1 / mm_per_px (orthographic), the
// focal length over the depth along the viewing axis (perspective); 0 behind the camera.
double px_per_mm_at(const Camera& cam, double z_mm) {
  if (cam.projection == Projection::Orthographic) return 1.0 / cam.mm_per_px;
  const double depth = (Vec3(0.0, 0.0, z_mm) - cam.position_mm).dot(viewing_direction(cam));
  return depth > 0.0 ? cam.focal_px / depth : 0.0;
}

// Windows of F > 1 frames need regular frame times and a whole number of windows (the image
// analysis cuts windows of F intervals from the first frame). Returns the interval (ms).
double window_interval(const std::vector<double>& times, int per_window, const std::string& file) {
  const std::string key = file + ": [analysis].frames_per_window = " + std::to_string(per_window);
  if (times.empty() || times.size() % static_cast<std::size_t>(per_window) != 0)
    throw InputError(key + ": " + std::to_string(times.size()) +
                     " snapshots are not a whole number of windows");
  const double step = (times.back() - times.front()) / static_cast<double>(times.size() - 1);
  for (std::size_t i = 1; i < times.size(); ++i) {
    const double expected = times.front() + static_cast<double>(i) * step;
    if (std::abs(times[i] - expected) > 1e-6 * step)
      throw InputError(key + ": snapshot times are not evenly spaced (" + fmt(times[i - 1]) +
                       " then " + fmt(times[i]) + " ms, the mean interval is " + fmt(step) +
                       " ms)");
  }
  return step;
}

}  // namespace

void validate(const ParticleRenderOptions& o, const std::string& what) {
  auto fail = [&](const std::string& m) { throw InputError(what + ": " + m); };
  if (o.width < 8 || o.height < 8 || o.width > 20000 || o.height > 20000)
    fail("image size must be 8 .. 20000 px, got " + std::to_string(o.width) + " x " +
         std::to_string(o.height));
  if (o.bits != 8 && o.bits != 16) fail("bits must be 8 or 16, got " + std::to_string(o.bits));
  if (o.bits == 16 && (o.bits_used < 1 || o.bits_used > 16))
    fail("bits_used must be 1 .. 16, got " + std::to_string(o.bits_used));
  if (!(o.extinction > 0.0) || !std::isfinite(o.extinction)) fail("extinction must be > 0");
  if (!(o.min_sigma_px > 0.0) || !std::isfinite(o.min_sigma_px)) fail("min_sigma_px must be > 0");
  if (!std::isfinite(o.background) || !std::isfinite(o.level)) fail("background/level not finite");
  if (!(o.exposure >= 0.0) || !std::isfinite(o.exposure)) fail("exposure must be >= 0");
  if (!(o.noise_sigma >= 0.0) || !std::isfinite(o.noise_sigma)) fail("noise_sigma must be >= 0");
  const Camera& c = o.camera;
  if (c.projection == Projection::Orthographic) {
    if (!(c.mm_per_px > 0.0) || !std::isfinite(c.mm_per_px)) fail("mm_per_px must be > 0");
  } else if (!(c.focal_px > 0.0) || !std::isfinite(c.focal_px)) {
    fail("focal_px must be > 0");
  }
  if (o.light_dir && !(cv::norm(*o.light_dir) > 0.0)) fail("light direction must not be zero");
}

OpticalDepth splat_optical_depth(const std::vector<Vec3>& points, const std::vector<double>& radii,
                                 const ParticleRenderOptions& o) {
  OpticalDepth out;
  out.tau = cv::Mat::zeros(o.height, o.width, CV_64F);
  const Camera& cam = o.camera;
  const bool ortho = cam.projection == Projection::Orthographic;
  const Vec3 forward = viewing_direction(cam);
  std::vector<double> wx, wy;
  const std::size_t n = std::min(points.size(), radii.size());
  for (std::size_t k = 0; k < n; ++k) {
    const auto c = project_to_image(cam, points[k]);
    if (!c) {
      ++out.behind;
      continue;
    }
    double a_px = 0.0;
    if (ortho) {
      a_px = radii[k] / cam.mm_per_px;
    } else {
      const double depth = (points[k] - cam.position_mm).dot(forward);
      if (!(depth > 0.0)) {
        ++out.behind;
        continue;
      }
      a_px = radii[k] * cam.focal_px / depth;
    }
    if (!(a_px > 0.0) || !std::isfinite(a_px) || !std::isfinite(c->x) || !std::isfinite(c->y))
      continue;
    const double area = o.extinction * M_PI * a_px * a_px;
    out.total_area_px += area;
    const double sigma = std::max(0.5 * a_px, o.min_sigma_px);
    const int half = static_cast<int>(std::ceil(4.0 * sigma + 0.5));
    const int x0 = static_cast<int>(std::floor(c->x)) - half;
    const int y0 = static_cast<int>(std::floor(c->y)) - half;
    const int span = 2 * half + 2;
    if (x0 + span <= 0 || y0 + span <= 0 || x0 >= o.width || y0 >= o.height) {
      out.lost_area_px += area;
      continue;
    }
    pixel_integrated_gaussian(c->x, sigma, x0, span, wx);
    pixel_integrated_gaussian(c->y, sigma, y0, span, wy);
    const int ia = std::max(0, -x0), ib = std::min(span, o.width - x0);
    const int ja = std::max(0, -y0), jb = std::min(span, o.height - y0);
    double inside_x = 0.0, inside_y = 0.0;
    for (int i = ia; i < ib; ++i) inside_x += wx[i];
    for (int j = ja; j < jb; ++j) inside_y += wy[j];
    for (int j = ja; j < jb; ++j) {
      double* row = out.tau.ptr<double>(y0 + j) + x0;
      const double ay = area * wy[j];
      for (int i = ia; i < ib; ++i) row[i] += ay * wx[i];
    }
    if (ia > 0 || ib < span || ja > 0 || jb < span)
      out.lost_area_px += area * std::max(0.0, 1.0 - inside_x * inside_y);
    ++out.splatted;
  }
  return out;
}

void snapshot_to_world(const Snapshot& s, const ImpactAxis& axis, std::vector<Vec3>& points,
                       std::vector<double>& radii_mm) {
  points.resize(s.size());
  radii_mm.resize(s.size());
  for (std::size_t i = 0; i < s.size(); ++i) {
    points[i] =
        Vec3((s.x[i] - axis.x) * 1000.0, (s.y[i] - axis.y) * 1000.0, (s.z[i] - axis.z0) * 1000.0);
    radii_mm[i] = s.radius[i] * 1000.0;
  }
}

double phase_factor(const ParticleRenderOptions& o) {
  if (!o.light_dir) return 1.0;
  const Vec3 l = *o.light_dir / cv::norm(*o.light_dir);
  Vec3 to_camera(0.0, -1.0, 0.0);  // orthographic: toward -y
  if (o.camera.projection == Projection::Perspective) {
    to_camera = -viewing_direction(o.camera);
  }
  const double a = std::acos(std::clamp(l.dot(to_camera), -1.0, 1.0));  // phase angle
  return (std::sin(a) + (M_PI - a) * std::cos(a)) / M_PI;
}

double opaque_gain(const ParticleRenderOptions& o) {
  return o.level * o.exposure * phase_factor(o);
}

cv::Mat brightness_from_tau(const cv::Mat& tau, const ParticleRenderOptions& o) {
  cv::Mat out(tau.rows, tau.cols, CV_32F);
  const double gain = opaque_gain(o);
  for (int y = 0; y < tau.rows; ++y) {
    const double* t = tau.ptr<double>(y);
    float* r = out.ptr<float>(y);
    for (int x = 0; x < tau.cols; ++x)
      r[x] = static_cast<float>(o.background - gain * std::expm1(-std::max(0.0, t[x])));
  }
  return out;
}

cv::Mat quantise_frame(const cv::Mat& counts, const ParticleRenderOptions& o,
                       std::uint64_t frame_index) {
  const double top = o.full_scale();
  cv::Mat out(counts.rows, counts.cols, o.bits == 8 ? CV_8U : CV_16U);
  std::mt19937_64 rng(o.seed + frame_index);
  std::normal_distribution<double> noise(0.0, 1.0);
  for (int y = 0; y < counts.rows; ++y) {
    const float* c = counts.ptr<float>(y);
    for (int x = 0; x < counts.cols; ++x) {
      double v = c[x];
      if (o.noise_sigma > 0.0) v += o.noise_sigma * noise(rng);
      v = std::clamp(std::round(v), 0.0, top);
      if (o.bits == 8)
        out.at<std::uint8_t>(y, x) = static_cast<std::uint8_t>(v);
      else
        out.at<std::uint16_t>(y, x) = static_cast<std::uint16_t>(v);
    }
  }
  return out;
}

cv::Mat render_particles(const Snapshot& snapshot, const ImpactAxis& axis,
                         const ParticleRenderOptions& options, std::uint64_t frame_index) {
  std::vector<Vec3> points;
  std::vector<double> radii;
  snapshot_to_world(snapshot, axis, points, radii);
  const OpticalDepth od = splat_optical_depth(points, radii, options);
  return quantise_frame(brightness_from_tau(od.tau, options), options, frame_index);
}

// ------------------------------------------------------------------------------------------------
// Scene files

namespace {

using config::Range;

const config::Schema& particle_scene_schema() {
  static const config::Schema schema = {
      {"", {"name"}},
      {"[particles]",
       {"sources", "glob", "dt_s", "axis_mm", "bed_height_mm", "band_mm", "bins",
        "default_radius_mm", "draw"}},
      {"[camera]",
       {"projection", "mm_per_px", "impact_px", "focal_px", "principal_px", "position_mm",
        "pitch_deg"}},
      {"[image]", {"width", "height", "bits", "bits_used"}},
      {"[light]", {"background", "level", "exposure", "extinction", "min_sigma_px", "direction"}},
      {"[sensor]", {"noise_sigma", "seed"}},
      {"[target]", {"crater_diameter_mm", "gravity_m_s2"}},
      {"[line]", {"height_mm", "fraction", "samples", "radius", "band"}},
      {"[analysis]", {"frames_per_window", "fit", "optical_depth", "significance_gate"}},
  };
  return schema;
}

// [particles] draw: every grain, or only the band's (a diagnostic: the frames then hold what the
// particle analysis counts and nothing else).
constexpr config::Name<bool> kDrawBandOnlyNames[] = {{"all", false}, {"band", true}};

std::vector<fs::path> expand_glob(const fs::path& pattern, const config::Table& particles) {
  const fs::path dir = pattern.parent_path().empty() ? fs::path(".") : pattern.parent_path();
  const std::string name = pattern.filename().string();
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) particles.fail("glob", "no directory " + dir.string());
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    const std::string n = e.path().filename().string();
    if (e.is_regular_file() && fnmatch(name.c_str(), n.c_str(), 0) == 0) names.push_back(n);
  }
  std::sort(names.begin(), names.end(), natural_less);
  std::vector<fs::path> out;
  for (const auto& n : names) out.push_back(dir / n);
  return out;
}

// [particles]: the dump files (sources and / or glob, relative to the scene) and the particle
// analysis' options.
void read_particles(const config::Table& r, const fs::path& base, ParticleScene& s) {
  if (!r.present()) r.fail_table("missing");
  if (auto v = r.strings("sources"))
    for (const auto& p : *v) s.sources.push_back(base / p);
  if (auto g = r.string("glob")) {
    auto found = expand_glob(base / *g, r);
    if (found.empty()) r.fail("glob", "\"" + *g + "\" matches no file");
    s.sources.insert(s.sources.end(), found.begin(), found.end());
  }
  if (s.sources.empty()) r.fail_table("needs sources or glob");
  s.analysis.dt_s = r.number("dt_s", Range::positive(), "s");
  if (auto v = r.array<2>("axis_mm", "mm")) s.analysis.axis_mm = {(*v)[0], (*v)[1]};
  s.analysis.bed_height_mm = r.number("bed_height_mm", {}, "mm");
  if (auto v = r.array<2>("band_mm", "mm")) {
    s.analysis.band_lo_mm = (*v)[0];
    s.analysis.band_hi_mm = (*v)[1];
  }
  s.analysis.bins = static_cast<int>(r.integer_or("bins", s.analysis.bins));
  s.default_radius_mm =
      r.number_or("default_radius_mm", s.default_radius_mm, Range::positive(), "mm");
  s.draw_band_only = r.choice_or("draw", s.draw_band_only, kDrawBandOnlyNames);
}

// [camera] (shot.toml's keys) and [image]; validate() checks the values.
void read_camera_and_image(const config::Table& r, const config::Table& image, ParticleScene& s) {
  Camera& cam = s.render.camera;
  cam.projection = r.choice_or("projection", Projection::Orthographic, kProjectionNames);
  cam.mm_per_px = r.number_or("mm_per_px", cam.mm_per_px, {}, "mm/px");
  if (auto v = r.array<2>("impact_px", "px"))
    cam.impact_px = {(*v)[0], (*v)[1]};
  else if (cam.projection == Projection::Orthographic)
    r.missing("impact_px");
  cam.focal_px = r.number_or("focal_px", cam.focal_px, {}, "px");
  if (auto v = r.array<2>("principal_px", "px")) s.principal_px = cv::Point2d((*v)[0], (*v)[1]);
  if (auto v = r.array<3>("position_mm", "mm")) cam.position_mm = Vec3((*v)[0], (*v)[1], (*v)[2]);
  cam.pitch_deg = r.number_or("pitch_deg", cam.pitch_deg, {}, "deg");

  s.render.width = static_cast<int>(image.integer_or("width", s.render.width, {}, "px"));
  s.render.height = static_cast<int>(image.integer_or("height", s.render.height, {}, "px"));
  s.render.bits = static_cast<int>(image.integer_or("bits", s.render.bits));
  s.render.bits_used = static_cast<int>(image.integer_or("bits_used", s.render.bits_used));
  if (s.render.bits == 8) s.render.bits_used = 8;
  cam.principal_px =
      s.principal_px.value_or(cv::Point2d((s.render.width - 1) / 2.0, (s.render.height - 1) / 2.0));
}

// [light] and [sensor]; the levels' defaults are fractions of the full scale.
void read_light_and_sensor(const config::Table& light, const config::Table& sensor,
                           ParticleScene& s) {
  ParticleRenderOptions& o = s.render;
  const double full = (o.bits == 8 || o.bits == 16) ? o.full_scale() : 255.0;
  o.background = light.number_or("background", 0.1 * full, {}, "counts");
  o.level = light.number_or("level", 0.5 * full, {}, "counts");
  o.exposure = light.number_or("exposure", o.exposure);
  o.extinction = light.number_or("extinction", o.extinction);
  o.min_sigma_px = light.number_or("min_sigma_px", o.min_sigma_px, {}, "px");
  if (auto v = light.array<3>("direction")) o.light_dir = Vec3((*v)[0], (*v)[1], (*v)[2]);
  o.noise_sigma = sensor.number_or("noise_sigma", o.noise_sigma, {}, "counts");
  if (auto v = sensor.integer("seed")) o.seed = static_cast<std::uint64_t>(*v);
}

// [line]: the one analysis line of the shot.toml written.
void read_line(const config::Table& r, ParticleScene& s) {
  s.line_height_mm = r.number("height_mm", {}, "mm");
  s.line_fraction = r.number_or("fraction", s.line_fraction, Range::open(0.0, 1.0));
  s.line_samples = static_cast<int>(r.integer_or("samples", s.line_samples, Range::at_least(8)));
  s.shot_radius_mm = r.number_or_word("radius", "auto", Range::positive(), "mm");
  if (r.has("band")) {
    s.line_band_px = r.integer_or_word("band", "particles", Range::closed(1, 100001), "rows");
    if (s.line_band_px && *s.line_band_px % 2 == 0)
      r.fail("band", "must be \"particles\" or an odd number of rows, got " +
                         std::to_string(*s.line_band_px));
  }
}

// [analysis]: the frames per window, the fit of both sides, and the optical-depth profiles.
void read_analysis(const config::Table& r, ParticleScene& s) {
  if (auto v = r.integer("frames_per_window", Range::closed(1, 999))) {
    if (*v % 2 == 0)
      r.fail("frames_per_window",
             "must be an odd number of frames (a window is reported at its median frame), got " +
                 std::to_string(*v));
    s.frames_per_window = static_cast<int>(*v);
  }
  // The fit of both sides: "least_squares" (default, the paper's) or "whittle" (fit.hpp): the
  // particle analysis uses it and the shot.toml written says it, so the image analysis does too.
  if (auto name = r.string("fit")) {
    const std::string_view both[] = {config::name_of(kFitMethodNames, FitMethod::LeastSquares),
                                     config::name_of(kFitMethodNames, FitMethod::Whittle)};
    if (*name != both[0] && *name != both[1])
      r.fail("fit", "expected \"" + std::string(both[0]) + "\" or \"" + std::string(both[1]) +
                        "\" (the fits both analyses have), got \"" + *name + "\"");
    s.analysis.fit.method = *r.choice("fit", kFitMethodNames);
  }
  s.optical_depth = r.boolean("optical_depth");
  if (auto gate = r.boolean("significance_gate")) s.analysis.significance_gate = *gate;
}

}  // namespace

std::vector<std::string> particle_scene_keys() {
  return particle_scene_schema().keys();
}

bool is_particle_scene(const fs::path& scene_toml) {
  try {
    return config::parse_toml(config::read_text(scene_toml), scene_toml.string())
        .contains("particles");
  } catch (const InputError&) {
    return false;  // the scene loader reports the error
  }
}

ParticleScene load_particle_scene(const fs::path& scene_toml) {
  return parse_particle_scene(config::read_text(scene_toml), scene_toml);
}

ParticleScene parse_particle_scene(const std::string& toml_text, const fs::path& origin) {
  const std::string file = origin.string();
  const config::Document doc(toml_text, file, particle_scene_schema());
  const config::Table top = doc.root();
  ParticleScene s;
  s.scene_path = origin;
  s.name = top.string_or("name", origin.stem().string());
  read_particles(top.table("particles"), origin.parent_path(), s);
  read_camera_and_image(top.table("camera"), top.table("image"), s);
  read_light_and_sensor(top.table("light"), top.table("sensor"), s);
  // [target]
  const config::Table target = top.table("target");
  s.crater_diameter_mm =
      target.number_or("crater_diameter_mm", s.crater_diameter_mm, Range::positive(), "mm");
  s.gravity_m_s2 = target.number_or("gravity_m_s2", s.gravity_m_s2, Range::positive(), "m/s^2");
  s.analysis.crater_diameter_mm = s.crater_diameter_mm;
  s.analysis.gravity_m_s2 = s.gravity_m_s2;
  read_line(top.table("line"), s);
  read_analysis(top.table("analysis"), s);

  validate(s.render, file);
  validate(s.analysis, file);
  return s;
}

ParticleLine choose_line(const ParticleScene& scene, const std::vector<Snapshot>& snapshots,
                         const ImpactAxis& axis) {
  const std::string file = scene.scene_path.string();
  if (snapshots.empty()) throw InputError(file + ": [particles]: no snapshot");
  const double floor_mm = snapshots.front().box_lo[2] * 1000.0;
  const double surface_above_floor = axis.z0 * 1000.0 - floor_mm;
  ParticleLine line;
  line.height_mm = scene.line_height_mm.value_or(
      0.5 * (scene.analysis.band_lo_mm + scene.analysis.band_hi_mm) - surface_above_floor);
  // R: the median horizontal radius of the band's grains outside the projectile's radius (at t = 0
  // the band may hold the projectile itself), in the earliest snapshot with at least 16 of them,
  // so that the line stays inside the (growing) curtain in every later frame.
  double R = 0.0;
  for (const Snapshot& s : snapshots) {
    std::vector<double> rho;
    for (std::size_t i = 0; i < s.size(); ++i) {
      const double r = std::hypot(s.x[i] - axis.x, s.y[i] - axis.y) * 1000.0;
      if (in_band(height_above_floor_mm(s, i), scene.analysis) &&
          r > scene.analysis.projectile_radius_mm)
        rho.push_back(r);
    }
    if (rho.size() < 16) continue;
    R = upper_median(rho);
    break;
  }
  if (!(R > 0.0))
    throw InputError(file + ": [line]: no snapshot has 16 grains in the band " +
                     fmt(scene.analysis.band_lo_mm) + "-" + fmt(scene.analysis.band_hi_mm) +
                     " mm to set the line's width");
  line.radius_mm = R;
  const Camera& cam = scene.render.camera;
  const double half = scene.line_fraction * R;
  const auto mid = project_to_image(cam, Vec3(0.0, 0.0, line.height_mm));
  const auto left = project_to_image(cam, Vec3(-half, 0.0, line.height_mm));
  const auto right = project_to_image(cam, Vec3(half, 0.0, line.height_mm));
  if (!mid || !left || !right) throw InputError(file + ": [line]: behind the camera");
  const double w = scene.render.width, h = scene.render.height;
  if (left->x < 0.0 || right->x > w - 1 || mid->y < 0.0 || mid->y > h - 1)
    throw InputError(file + ": [line]: the line at height " + fmt(line.height_mm) + " mm, x " +
                     fmt(left->x) + " .. " + fmt(right->x) + " px, row " + fmt(mid->y) +
                     " lies outside the " + std::to_string(scene.render.width) + " x " +
                     std::to_string(scene.render.height) + " image");
  line.spec.name = "band_mid";
  line.spec.from_px = cv::Point2d(left->x, mid->y);
  line.spec.to_px = cv::Point2d(right->x, mid->y);
  line.spec.samples = scene.line_samples;
  // The band: the particle band's height in rows at the line's scale, to the nearest odd count.
  int band = 1;
  if (scene.line_band_px) {
    band = *scene.line_band_px;
  } else {
    const double rows =
        (scene.analysis.band_hi_mm - scene.analysis.band_lo_mm) * px_per_mm_at(cam, line.height_mm);
    band = std::isfinite(rows) && rows > 1.0
               ? 2 * static_cast<int>(std::lround((rows - 1.0) / 2.0)) + 1
               : 1;
  }
  const double half_band = (band - 1) / 2.0;
  if (mid->y - half_band < 0.0 || mid->y + half_band > h - 1)
    throw InputError(file + ": [line].band: " + std::to_string(band) + " rows about row " +
                     fmt(mid->y) + " leave the " + std::to_string(scene.render.width) + " x " +
                     std::to_string(scene.render.height) + " image");
  line.spec.band_px = band;
  // The footprints colour the grains' shot noise: a band tall enough for two groups of 5 rows
  // measures its noise from its rows (analysis.hpp, "Noise from the rows"), a narrower one gets
  // its shape through the PSF (analysis.hpp, "Noise through the PSF").
  line.spec.band_noise = band >= 11 ? BandNoise::Rows : BandNoise::Psf;
  return line;
}

Snapshot band_grains(const Snapshot& s, const ParticleAnalysisOptions& options) {
  Snapshot out;
  out.step = s.step;
  out.time_s = s.time_s;
  out.box_lo = s.box_lo;
  out.box_hi = s.box_hi;
  out.source = s.source;
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (in_band(height_above_floor_mm(s, i), options))
      out.add(i < s.id.size() ? s.id[i] : 0, i < s.type.size() ? s.type[i] : 1, s.x[i], s.y[i],
              s.z[i], i < s.vx.size() ? s.vx[i] : 0.0, i < s.vy.size() ? s.vy[i] : 0.0,
              i < s.vz.size() ? s.vz[i] : 0.0, i < s.radius.size() ? s.radius[i] : 0.0);
  }
  return out;
}

bool is_view_from_above(const Camera& camera) {
  return camera.projection == Projection::Perspective && camera.pitch_deg == 90.0;
}

std::vector<ParticleRing> choose_rings(const ParticleScene& scene,
                                       const std::vector<Snapshot>& snapshots,
                                       const std::vector<double>& times_ms,
                                       const ImpactAxis& axis) {
  const std::string file = scene.scene_path.string();
  if (snapshots.empty()) throw InputError(file + ": [particles]: no snapshot");
  const Camera& cam = scene.render.camera;
  const auto centre = project_to_image(cam, Vec3(0.0, 0.0, 0.0));
  if (!centre) throw InputError(file + ": [camera]: the impact point is behind the camera");
  const double lo = scene.analysis.band_lo_mm, hi = scene.analysis.band_hi_mm;
  const double tenth = 0.1 * (hi - lo);
  const double surface_above_floor = axis.z0 * 1000.0 - snapshots.front().box_lo[2] * 1000.0;
  const double height = scene.line_height_mm.value_or(0.5 * (lo + hi) - surface_above_floor);
  const int per_window = scene.frames_per_window;
  std::vector<ParticleRing> rings;
  for (std::size_t w = 0; w < snapshots.size(); w += per_window) {
    const std::size_t last = std::min(snapshots.size(), w + per_window) - 1;
    const Snapshot& s = snapshots[w + (last - w) / 2];
    std::vector<double> inner, outer;  // image radii of the band's lowest and highest tenths
    for (std::size_t i = 0; i < s.size(); ++i) {
      const double h = height_above_floor_mm(s, i);
      const Vec3 p((s.x[i] - axis.x) * 1000.0, (s.y[i] - axis.y) * 1000.0,
                   (s.z[i] - axis.z0) * 1000.0);
      if (!in_band(h, scene.analysis) ||
          !(std::hypot(p[0], p[1]) > scene.analysis.projectile_radius_mm))
        continue;
      const auto px = project_to_image(cam, p);
      if (!px) continue;
      const double r = cv::norm(*px - *centre);
      if (h < lo + tenth) inner.push_back(r);
      if (h >= hi - tenth) outer.push_back(r);
    }
    ParticleRing ring;
    ring.first_ms = times_ms[w];
    ring.last_ms = times_ms[last];
    ring.grains_inner = static_cast<int>(inner.size());
    ring.grains_outer = static_cast<int>(outer.size());
    if (inner.size() < 16 || outer.size() < 16)
      throw InputError(file + ": [camera].pitch_deg = 90: the snapshot at " + fmt(times_ms[w]) +
                       " ms has " + std::to_string(inner.size()) + " and " +
                       std::to_string(outer.size()) +
                       " grains in the band's lowest and highest tenths (16 each are needed to "
                       "place its ring)");
    ring.inner_px = upper_median(inner);
    ring.outer_px = upper_median(outer);
    int band = 1;
    if (scene.line_band_px) {
      band = *scene.line_band_px;
    } else {
      const double rows = std::abs(ring.outer_px - ring.inner_px) / 0.9;
      band = rows > 1.0 ? 2 * static_cast<int>(std::lround((rows - 1.0) / 2.0)) + 1 : 1;
    }
    LineSpec& l = ring.spec;
    l.name = "ring_" + fmt(times_ms[w]) + "ms";
    l.ring_px = 0.5 * (ring.inner_px + ring.outer_px);
    l.center_px = *centre;
    l.ring_height_mm = height;
    l.samples = scene.analysis.bins;
    l.band_px = band;
    l.band_noise = BandNoise::Psf;  // the header: the noise through the footprints (not the rows)
    l.during_ms = std::pair(ring.first_ms, ring.last_ms);
    const double half = (band - 1) / 2.0, outer_edge = *l.ring_px + half;
    if (!(*l.ring_px - half > 0.0) || centre->x - outer_edge < 0.0 ||
        centre->x + outer_edge > scene.render.width - 1.0 || centre->y - outer_edge < 0.0 ||
        centre->y + outer_edge > scene.render.height - 1.0)
      throw InputError(file + ": [camera]: the ring of the band at " + fmt(times_ms[w]) + " ms (" +
                       fmt(*l.ring_px) + " +- " + fmt(half) + " px about (" + fmt(centre->x) +
                       ", " + fmt(centre->y) + ")) leaves the " +
                       std::to_string(scene.render.width) + " x " +
                       std::to_string(scene.render.height) + " image");
    rings.push_back(std::move(ring));
  }
  return rings;
}

ParticleRenderSummary render_particle_shot(const ParticleScene& scene, const fs::path& dir,
                                           const ProgressCallback& progress) {
  const std::string file = scene.scene_path.string();
  // Read everything and check the times before anything is written.
  std::vector<Snapshot> snaps;
  DumpReadOptions ro;
  ro.default_radius_m = scene.default_radius_mm / 1000.0;
  for (const auto& p : scene.sources) {
    auto v = read_dump(p, ro);
    for (auto& s : v) snaps.push_back(std::move(s));
  }
  std::stable_sort(snaps.begin(), snaps.end(),
                   [](const Snapshot& a, const Snapshot& b) { return a.step < b.step; });
  std::vector<double> times;
  for (const Snapshot& s : snaps) {
    if (scene.analysis.dt_s)
      times.push_back(static_cast<double>(s.step) * *scene.analysis.dt_s * 1e3);
    else if (s.time_s)
      times.push_back(*s.time_s * 1e3);
    else
      throw InputError(file + ": [particles].dt_s: needed, " + s.source + " has no time");
  }
  for (std::size_t i = 1; i < times.size(); ++i)
    if (!(times[i] > times[i - 1]))
      throw InputError(file + ": [particles]: two snapshots at the same time " + fmt(times[i]) +
                       " ms (" + snaps[i].source + ")");
  const int per_window = scene.frames_per_window;
  const double interval = per_window > 1 ? window_interval(times, per_window, file) : 0.0;
  const CurtainSeries series = analyse_series(snaps, scene.analysis);
  const ImpactAxis axis = series.axis;
  ParticleRenderSummary sum;
  const bool above = is_view_from_above(scene.render.camera);
  if (above)
    sum.rings = choose_rings(scene, snaps, times, axis);
  else
    sum.line = choose_line(scene, snaps, axis);
  sum.times_ms = times;

  // The frame interval: the smallest gap (one frame per window), or the regular interval.
  double min_gap = 10.0;
  if (times.size() > 1) {
    min_gap = times[1] - times[0];
    for (std::size_t i = 2; i < times.size(); ++i)
      min_gap = std::min(min_gap, times[i] - times[i - 1]);
  }
  if (per_window > 1) min_gap = interval;
  // Windows of per_window frames: the particle analysis of each, spectra averaged over its
  // snapshots like the image analysis' (analyse_particle_window), and its median snapshot's.
  std::vector<ParticleAnalysis> windows;
  if (per_window > 1) {
    for (std::size_t w = 0; w < snaps.size(); w += per_window)
      windows.push_back(analyse_particle_window(
          std::span<const Snapshot>(snaps).subspan(w, per_window), axis, series.options));
  }

  // The footprint's sigma of the median grain at the axis, at the line's height: the blur the
  // analysis removes (psf_sigma_px).
  std::vector<double> radii;
  for (const Snapshot& s : snaps)
    for (double r : s.radius) radii.push_back(r * 1000.0);
  const double median_r = upper_median(radii);
  const Camera& cam = scene.render.camera;
  const double px_per_mm =
      px_per_mm_at(cam, above ? sum.rings.front().spec.ring_height_mm : sum.line.height_mm);
  const double psf_px = std::max(0.5 * median_r * px_per_mm, scene.render.min_sigma_px);

  // Frames.
  const fs::path frames_dir = dir / "frames";
  std::error_code ec;
  fs::create_directories(frames_dir, ec);
  if (ec) throw InputError(frames_dir.string() + ": cannot be created: " + ec.message());
  for (const auto& e : fs::directory_iterator(frames_dir, ec))
    if (e.path().extension() == ".png" || e.path().filename() == "times.csv")
      fs::remove(e.path(), ec);
  std::ostringstream csv;
  csv << "file,t_ms\n";
  const auto t0 = std::chrono::steady_clock::now();
  for (std::size_t i = 0; i < snaps.size(); ++i) {
    char name[32];
    std::snprintf(name, sizeof name, "f%04zu.png", i);
    const cv::Mat frame =
        render_particles(scene.draw_band_only ? band_grains(snaps[i], scene.analysis) : snaps[i],
                         axis, scene.render, i);
    write_png(frames_dir / name, frame);
    csv << name << "," << fmt(times[i]) << "\n";
    if (progress) progress(i + 1, snaps.size());
  }
  sum.frames = static_cast<int>(snaps.size());
  sum.seconds_per_frame =
      snaps.empty() ? 0.0
                    : std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() /
                          static_cast<double>(snaps.size());
  write_file_atomic(frames_dir / "times.csv", csv.str());

  // shot.toml
  std::ostringstream t;
  t << "# Rendered from particles by `ejecta render` (particle_render.hpp); frame times in\n"
    << "# frames/times.csv, "
    << (per_window > 1 ? std::to_string(per_window) + " frames" : std::string("one frame"))
    << " per analysis window.\n";
  t << "name = \"" << scene.name
    << "\"\n\n[frames]\nsource = \"frames\"\ninterval_ms = " << fmt(min_gap)
    << "\nfirst_ms = " << fmt(times.empty() ? 0.0 : times[0]) << "\n\n";
  t << "[target]\ncrater_diameter_mm = " << fmt(scene.crater_diameter_mm)
    << "\ngravity_m_s2 = " << fmt(scene.gravity_m_s2) << "\n\n[camera]\n";
  if (cam.projection == Projection::Orthographic) {
    t << "projection = \"orthographic\"\nmm_per_px = " << fmt(cam.mm_per_px) << "\n";
  } else {
    t << "projection = \"perspective\"\nfocal_px = " << fmt(cam.focal_px) << "\nposition_mm = ["
      << fmt(cam.position_mm[0]) << ", " << fmt(cam.position_mm[1]) << ", "
      << fmt(cam.position_mm[2]) << "]\npitch_deg = " << fmt(cam.pitch_deg) << "\n";
    if (scene.principal_px)
      t << "principal_px = [" << fmt(scene.principal_px->x) << ", " << fmt(scene.principal_px->y)
        << "]\n";
  }
  const auto impact = project_to_image(cam, Vec3(0.0, 0.0, 0.0));
  const cv::Point2d ip = impact.value_or(cam.impact_px);
  t << "impact_px = [" << fmt(ip.x) << ", " << fmt(ip.y) << "]\n\n[curtain]\nradius = ";
  if (scene.shot_radius_mm)
    t << fmt(*scene.shot_radius_mm) << "\n\n";
  else
    t << "\"auto\"\n\n";
  const LineSpec& l = sum.line.spec;
  if (above) {
    // One ring per window, at its band (particle_render.hpp, "The view from above").
    for (const ParticleRing& ring : sum.rings) {
      const LineSpec& r = ring.spec;
      t << "[[lines]]\nname = \"" << r.name << "\"\nring_px = " << fmt(*r.ring_px)
        << "\ncenter_px = [" << fmt(r.center_px.x) << ", " << fmt(r.center_px.y)
        << "]\nheight_mm = " << fmt(r.ring_height_mm) << "\nsamples = " << r.samples
        << "\nband_px = " << r.band_px << "\n";
      if (r.band_noise != BandNoise::NoiseBand)
        t << "band_noise = \"" << to_string(r.band_noise) << "\"\n";
      t << "during_ms = [" << fmt(ring.first_ms) << ", " << fmt(ring.last_ms) << "]\n\n";
    }
  } else {
    t << "[[lines]]\nname = \"" << l.name << "\"\nfrom_px = [" << fmt(l.from_px.x) << ", "
      << fmt(l.from_px.y) << "]\nto_px = [" << fmt(l.to_px.x) << ", " << fmt(l.to_px.y)
      << "]\nsamples = " << l.samples << "\nband_px = " << l.band_px << "\n";
    // The grains' shot noise is coloured by their footprints: a band measures it from its rows.
    if (l.band_noise != BandNoise::NoiseBand)
      t << "band_noise = \"" << to_string(l.band_noise) << "\"\n";
    t << "\n";
  }
  // Window k holds frames k F .. k F + F - 1 and is centred on its median frame: it starts half
  // an interval before its first frame (F = 1: one frame per window, centred in it).
  t << "[analysis]\nstart_ms = " << fmt((times.empty() ? 0.0 : times[0]) - 0.5 * min_gap)
    << "\nwindow_ms = " << fmt(per_window * min_gap) << "\npsf_sigma_px = " << fmt(psf_px) << "\n";
  // The brightness law's two levels (header, "Optical depth"): the analysis inverts
  // 1 - exp(-tau), so its profiles count grains where the curtain is thick too.
  if (scene.optical_depth.value_or(above)) {
    const ParticleRenderOptions& light = scene.render;
    t << "optical_depth = [" << fmt(light.background) << ", "
      << fmt(light.background + opaque_gain(light)) << "]\n";
  }
  if (scene.analysis.fit.method == FitMethod::Whittle) t << "fit = \"whittle\"\n";
  sum.shot_toml = dir / "shot.toml";
  write_file_atomic(sum.shot_toml, t.str());

  // truth.json: the particle-based analysis, last.
  nlohmann::json truth = curtain_to_json(series);
  truth["source"] = "particles";
  if (scene.draw_band_only) truth["draw"] = "band";
  if (above) {
    truth["view"] = "above";
    nlohmann::json rj = nlohmann::json::array();
    for (const ParticleRing& ring : sum.rings) {
      const LineSpec& r = ring.spec;
      rj.push_back({{"name", r.name},
                    {"first_ms", finite_or_null(ring.first_ms)},
                    {"last_ms", finite_or_null(ring.last_ms)},
                    {"ring_px", finite_or_null(*r.ring_px)},
                    {"center_px", {finite_or_null(r.center_px.x), finite_or_null(r.center_px.y)}},
                    {"inner_px", finite_or_null(ring.inner_px)},
                    {"outer_px", finite_or_null(ring.outer_px)},
                    {"grains_inner", ring.grains_inner},
                    {"grains_outer", ring.grains_outer},
                    {"height_mm", finite_or_null(r.ring_height_mm)},
                    {"samples", r.samples},
                    {"band_px", r.band_px},
                    {"band_noise", to_string(r.band_noise)}});
    }
    truth["rings"] = rj;
  } else {
    truth["line"] = {{"name", l.name},
                     {"height_mm", finite_or_null(sum.line.height_mm)},
                     {"width_radius_mm", finite_or_null(sum.line.radius_mm)},
                     {"fraction", finite_or_null(scene.line_fraction)},
                     {"from_px", {l.from_px.x, l.from_px.y}},
                     {"to_px", {l.to_px.x, l.to_px.y}},
                     {"band_px", l.band_px},
                     {"band_noise", to_string(l.band_noise)}};
  }
  truth["psf_sigma_px"] = finite_or_null(psf_px);
  nlohmann::json frames = nlohmann::json::array();
  for (std::size_t i = 0; i < times.size(); ++i) {
    char name[32];
    std::snprintf(name, sizeof name, "f%04zu.png", i);
    frames.push_back(
        {{"file", name}, {"t_ms", finite_or_null(times[i])}, {"source", snaps[i].source}});
  }
  truth["frames"] = frames;
  if (per_window > 1) {
    // Per window: the averaged analysis (compare with `ejecta analyse`'s window) and the median
    // snapshot's own (the entry of "times" at the window's time).
    truth["frames_per_window"] = per_window;
    truth["window_spectra"] =
        "P_n of the band's counts averaged over the window's snapshots, one fit "
        "(analyse_particle_window)";
    nlohmann::json wj = nlohmann::json::array();
    for (std::size_t w = 0; w < windows.size(); ++w) {
      nlohmann::json e = particle_analysis_to_json(windows[w]);
      e["snapshots"] = windows[w].snapshots;
      const std::size_t first = w * per_window, median = first + per_window / 2;
      e["first_ms"] = finite_or_null(times[first]);
      e["last_ms"] = finite_or_null(times[first + per_window - 1]);
      e["median_snapshot"] = particle_analysis_to_json(series.times[median]);
      wj.push_back(std::move(e));
    }
    truth["windows"] = wj;
  }
  sum.truth_json = dir / "truth.json";
  write_file_atomic(sum.truth_json, truth.dump(2) + "\n");
  return sum;
}

}  // namespace ejecta
