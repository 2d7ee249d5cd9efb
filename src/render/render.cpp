// Synthetic shots: the analytic curtain of render.hpp, rendered through the analysis' cameras.
#include "ejecta/render/render.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <random>
#include <set>
#include <sstream>
#include <system_error>

#include <opencv2/imgproc.hpp>

#include "ejecta/analysis/enum_names.hpp"
#include "ejecta/core/config.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/core/stats.hpp"
#include "ejecta/io/io.hpp"
#include "ejecta/stages/png_file.hpp"

namespace ejecta {
namespace {

namespace fs = std::filesystem;

// Shortest text that reads back as the same double, always a TOML float ("30.0", not "30").
std::string toml_number(double v) {
  char buffer[64];
  auto [end, ec] = std::to_chars(buffer, buffer + sizeof buffer, v);
  std::string s = ec == std::errc() ? std::string(buffer, end) : std::to_string(v);
  if (s.find_first_of(".eEn") == std::string::npos) s += ".0";  // TOML: a float, not an integer
  return s;
}

std::string toml_point(cv::Point2d p) {
  std::ostringstream o;
  o << '[' << toml_number(p.x) << ", " << toml_number(p.y) << ']';
  return o.str();
}

// ---------------------------------------------------------------------------------------------
// Scene parsing (config.hpp): every key of the file is checked against the schema, so a typo in
// a scene cannot silently change the known answer.

using config::Range;

const config::Schema& render_scene_schema() {
  static const config::Schema schema = {
      {"", {"name"}},
      {"[camera]",
       {"projection", "mm_per_px", "impact_px", "focal_px", "principal_px", "position_mm",
        "pitch_deg"}},
      {"[image]", {"width", "height", "bits", "bits_used"}},
      {"[frames]", {"first_ms", "interval_ms", "count"}},
      {"[target]", {"crater_diameter_mm", "gravity_m_s2"}},
      {"[[lines]]", {"name", "from_px", "to_px", "samples"}},
      {"[curtain]",
       {"half_angle_deg", "growth_exponent", "growth_end_ms", "top_mm", "background", "level",
        "brightness", "optical_depth", "obliquity"}},
      {"[pattern]", {"mode", "theta_c_rad", "contrast", "seed", "harmonics", "reference_ms"}},
      {"[sensor]", {"noise_sigma", "seed", "blur_sigma_px", "supersample"}},
      {"[analysis]", {"start_ms", "window_ms", "noise_band", "fit_band"}},
      {"[shot]", {"radius", "psf"}},
      {"[validate]", {"tolerance"}},
  };
  return schema;
}

constexpr config::Name<BrightnessLaw> kBrightnessNames[] = {
    {"linear", BrightnessLaw::Linear}, {"optical_depth", BrightnessLaw::OpticalDepth}};

constexpr config::Name<PatternMode> kPatternModeNames[] = {{"exact", PatternMode::Exact},
                                                           {"random", PatternMode::Random}};

cv::Point2d to_point(const std::array<double, 2>& p) {
  return {p[0], p[1]};
}

std::optional<Band> band(const config::Table& s, std::string_view key) {
  if (auto b = s.index_band(key)) return Band{(*b)[0], (*b)[1]};
  return std::nullopt;
}

void read_image(const config::Table& s, RenderScene& sc) {
  sc.width = static_cast<int>(s.required_integer("width", Range::closed(16, 8192), "px"));
  sc.height = static_cast<int>(s.required_integer("height", Range::closed(16, 8192), "px"));
  sc.bits = static_cast<int>(s.integer_or("bits", 16));
  if (sc.bits != 8 && sc.bits != 16)
    s.fail("bits", "must be 8 or 16, got " + std::to_string(sc.bits));
  sc.bits_used = static_cast<int>(s.integer_or("bits_used", sc.bits));
  if (sc.bits == 8 && sc.bits_used != 8) s.fail("bits_used", "must be 8 for 8-bit output");
  if (sc.bits_used < 8 || sc.bits_used > 16)
    s.fail("bits_used", "must be in [8, 16], got " + std::to_string(sc.bits_used));
}

// The camera as shot.toml's [camera] has it (the orthographic camera's scale and impact pixel,
// or the perspective camera's focal length and position); the principal point defaults to the
// image centre, so [image] comes first.
void read_camera(const config::Table& s, RenderScene& sc) {
  Camera& c = sc.camera;
  c.projection = s.choice_or("projection", Projection::Orthographic, kProjectionNames);
  if (c.projection == Projection::Orthographic) {
    c.mm_per_px = s.required_number("mm_per_px", Range::positive(), "mm/px");
    if (!s.has("impact_px")) s.missing("impact_px");
    c.impact_px = to_point(*s.array<2>("impact_px", "px"));
  } else {
    c.focal_px = s.required_number("focal_px", Range::positive(), "px");
    const auto pos = s.array<3>("position_mm", "mm");
    if (!pos) s.missing("position_mm");
    if (!((*pos)[1] < 0.0)) s.fail("position_mm", "y must be < 0 (the camera is on the -y side)");
    c.position_mm = Vec3((*pos)[0], (*pos)[1], (*pos)[2]);
    c.pitch_deg = s.number_or("pitch_deg", 0.0, Range::open(-90.0, 90.0), "deg");
    if (auto p = s.array<2>("principal_px", "px")) sc.principal_px = to_point(*p);
    if (auto p = s.array<2>("impact_px", "px")) c.impact_px = to_point(*p);
    c.mm_per_px = s.number_or("mm_per_px", c.mm_per_px, Range::positive(), "mm/px");
  }
  c.principal_px =
      sc.principal_px.value_or(cv::Point2d((sc.width - 1) / 2.0, (sc.height - 1) / 2.0));
}

void read_frames(const config::Table& s, RenderScene& sc) {
  sc.first_ms = s.required_number("first_ms", {}, "ms");
  sc.interval_ms = s.required_number("interval_ms", Range::positive(), "ms");
  sc.frame_count = static_cast<int>(s.required_integer("count", Range::closed(1, 100000)));
}

void read_target(const config::Table& s, RenderScene& sc) {
  sc.crater_diameter_mm = s.required_number("crater_diameter_mm", Range::positive(), "mm");
  sc.gravity_m_s2 = s.number_or("gravity_m_s2", 9.81, Range::positive(), "m/s^2");
}

LineSpec read_line(const config::Table& s, std::size_t index, const RenderScene& sc) {
  LineSpec line;
  line.name = s.string_or("name", "line" + std::to_string(index + 1));
  if (!s.has("from_px")) s.missing("from_px");
  if (!s.has("to_px")) s.missing("to_px");
  line.from_px = to_point(*s.array<2>("from_px", "px"));
  line.to_px = to_point(*s.array<2>("to_px", "px"));
  if (line.from_px == line.to_px) s.fail("to_px", "equals from_px");
  line.samples = static_cast<int>(s.integer_or("samples", 128, Range::closed(8, 100000)));
  for (cv::Point2d p : {line.from_px, line.to_px}) {
    if (p.x < 0 || p.y < 0 || p.x > sc.width - 1 || p.y > sc.height - 1)
      s.fail(p == line.from_px ? "from_px" : "to_px", "outside the image");
  }
  return line;
}

// After the lines: the curtain's top defaults to 1.5 x the highest line's height.
void read_curtain(const config::Table& s, RenderScene& sc) {
  double highest_line_mm = 0.0;
  for (const LineSpec& line : sc.lines) {
    const cv::Point2d mid = 0.5 * (line.from_px + line.to_px);
    highest_line_mm = std::max(highest_line_mm, line_reference_height_mm(sc.camera, mid));
  }
  CurtainModel& c = sc.curtain;
  c.half_angle_deg = s.number_or("half_angle_deg", 45.0, Range::open(0.0, 90.0), "deg");
  c.growth_exponent = s.number_or("growth_exponent", 0.4, Range::non_negative());
  c.growth_end_ms = s.number("growth_end_ms", Range::positive(), "ms");
  c.top_mm = s.number_or("top_mm", 1.5 * std::max(highest_line_mm, 1.0), Range::positive(), "mm");
  c.background = s.number_or("background", 0.1 * sc.full_scale(), Range::non_negative(), "counts");
  c.level = s.number_or("level", 0.5 * sc.full_scale(), Range::positive(), "counts");
  c.brightness = s.choice_or("brightness", BrightnessLaw::Linear, kBrightnessNames);
  c.optical_depth = s.number_or("optical_depth", 1.0, Range::positive());
  c.obliquity = s.boolean_or("obliquity", false);
}

void read_pattern(const config::Table& s, RenderScene& sc) {
  PatternSpec& p = sc.pattern;
  p.mode = s.choice_or("mode", PatternMode::Exact, kPatternModeNames);
  p.theta_c_rad = s.required_number("theta_c_rad", Range::open_closed(0.0, 1.0), "rad");
  p.contrast = s.number_or("contrast", 0.2, Range::non_negative());
  if (auto v = s.integer("seed", Range::non_negative())) p.seed = static_cast<std::uint64_t>(*v);
  if (auto v = s.integer("harmonics", Range::closed(0, 100000))) p.harmonics = static_cast<int>(*v);
  p.reference_ms = s.number("reference_ms", {}, "ms");
}

void read_sensor(const config::Table& s, RenderScene& sc) {
  SensorSpec& p = sc.sensor;
  p.noise_sigma = s.number_or("noise_sigma", 0.0, Range::non_negative(), "counts");
  if (auto v = s.integer("seed", Range::non_negative())) p.seed = static_cast<std::uint64_t>(*v);
  p.blur_sigma_px = s.number_or("blur_sigma_px", 0.0, Range::closed(0.0, 50.0), "px");
  p.supersample = static_cast<int>(s.integer_or("supersample", 3, Range::closed(1, 16)));
}

// ---------------------------------------------------------------------------------------------

double azimuth(const Vec3& p) {
  return std::atan2(p[0], -p[1]);
}  // 0 toward the camera

double mean_of(const std::vector<double>& v) {
  if (v.empty()) return 0.0;
  double s = 0.0;
  for (double x : v) s += x;
  return s / static_cast<double>(v.size());
}

// The phase table spans the front half of the circle with a margin (the front sheet is seen at
// |phi| < pi / 2); outside it the pattern is clamped (never seen).
constexpr double kTableHalfSpan = 0.5 * M_PI + 0.05;
constexpr int kTableSize = 32769;

// Frames that form each analysis window (AnalysisOptions' rule: floor((t - start) / window)).
std::vector<std::vector<int>> analysis_windows(const RenderScene& scene) {
  std::vector<std::vector<int>> windows;
  long current = -1;
  const double start = scene.analysis_start_ms();
  const double width = scene.analysis_window_ms();
  for (int i = 0; i < scene.frame_count; ++i) {
    const double rel = (scene.frame_time_ms(i) - start) / width;
    if (rel < -1e-9) continue;
    const long w = static_cast<long>(std::floor(rel + 1e-9));
    if (w != current) {
      windows.emplace_back();
      current = w;
    }
    windows.back().push_back(i);
  }
  return windows;
}

double median_time(const RenderScene& scene, const std::vector<int>& frames) {
  std::vector<double> t;
  for (int i : frames) t.push_back(scene.frame_time_ms(i));
  return median(std::move(t));
}

// The angular width (rad of azimuth) of the random pattern, lambda_c / R = theta_c r_ref / R_ref:
// its features keep their azimuth, so at another time lambda_c = width R and theta = width R / r.
double random_angular_width(const RenderScene& scene) {
  const double t_ref = scene.pattern.reference_ms.value_or(
      scene.frame_time_ms(std::max(0, scene.frame_count - 1) / 2));
  const LineGeometry g = line_geometry(scene, scene.lines.front(), t_ref);
  if (!g.ok || !(g.R_mm > 0.0))
    throw InputError(scene.scene_path.string() + ": [pattern].reference_ms: the first line does " +
                     "not meet the curtain at " + toml_number(t_ref) + " ms");
  return scene.pattern.theta_c_rad * g.r_mm / g.R_mm;
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Scene

double RenderScene::tau_ms() const {
  return crater_time_ms(crater_diameter_mm, gravity_m_s2);
}

std::vector<std::string> render_scene_keys() {
  return render_scene_schema().keys();
}

RenderScene load_render_scene(const fs::path& scene_toml) {
  return parse_render_scene(config::read_text(scene_toml), scene_toml);
}

RenderScene parse_render_scene(const std::string& toml_text, const fs::path& origin) {
  const config::Document doc(toml_text, origin.string(), render_scene_schema());
  const config::Table top = doc.root();
  RenderScene sc;
  sc.scene_path = origin;
  sc.name = top.string_or("name", origin.stem().string());
  if (sc.name.empty() || sc.name.find('/') != std::string::npos)
    top.fail("name", "must be a plain name");
  read_image(top.table("image"), sc);
  read_camera(top.table("camera"), sc);
  read_frames(top.table("frames"), sc);
  read_target(top.table("target"), sc);
  const std::vector<config::Table> lines = top.tables("lines");
  if (lines.empty()) top.fail("[[lines]]", "missing (one or more lines)");
  for (std::size_t i = 0; i < lines.size(); ++i) sc.lines.push_back(read_line(lines[i], i, sc));
  read_curtain(top.table("curtain"), sc);
  read_pattern(top.table("pattern"), sc);
  read_sensor(top.table("sensor"), sc);
  {
    const config::Table s = top.table("analysis");
    sc.start_ms = s.number("start_ms", {}, "ms");
    sc.window_ms = s.number("window_ms", Range::positive(), "ms");
    sc.noise_band = band(s, "noise_band");
    sc.fit_band = band(s, "fit_band");
  }
  {
    const config::Table s = top.table("shot");
    sc.shot_radius_mm = s.number_or_word("radius", "auto", Range::positive(), "mm");
    sc.shot_psf = s.boolean_or("psf", true);
  }
  sc.tolerance = top.table("validate").number_or("tolerance", 0.03, Range::positive());
  return sc;
}

double rim_radius_mm(const RenderScene& scene, double t_ms) {
  if (!(t_ms > 0.0)) return 0.0;
  const double t_end = scene.curtain.growth_end_ms.value_or(scene.tau_ms());
  const double f =
      t_end > 0.0 ? std::min(1.0, std::pow(t_ms / t_end, scene.curtain.growth_exponent)) : 1.0;
  return 0.5 * scene.crater_diameter_mm * f;
}

Cone curtain_cone(const RenderScene& scene, double t_ms) {
  Cone cone;
  cone.radius_mm = rim_radius_mm(scene, t_ms);
  cone.ref_height_mm = 0.0;
  cone.half_angle_rad = scene.curtain.half_angle_deg * M_PI / 180.0;
  return cone;
}

// ---------------------------------------------------------------------------------------------
// Line geometry

double LineGeometry::arc_at(double phi) const {
  if (phi_table.size() < 2) return R_mm * phi;
  if (phi <= phi_table.front()) return s_table.front() + R_mm * (phi - phi_table.front());
  if (phi >= phi_table.back()) return s_table.back() + R_mm * (phi - phi_table.back());
  const auto it = std::upper_bound(phi_table.begin(), phi_table.end(), phi);
  const std::size_t j = static_cast<std::size_t>(it - phi_table.begin());
  const double f = (phi - phi_table[j - 1]) / (phi_table[j] - phi_table[j - 1]);
  return s_table[j - 1] + f * (s_table[j] - s_table[j - 1]);
}

LineGeometry line_geometry(const RenderScene& scene, const LineSpec& line, double t_ms) {
  LineGeometry g;
  const Cone cone = curtain_cone(scene, t_ms);
  const Camera& cam = scene.camera;
  const cv::Point2d mid = 0.5 * (line.from_px + line.to_px);
  g.ref_height_mm = line_reference_height_mm(cam, mid);
  g.R_mm = cone.radius_at(g.ref_height_mm);

  // The line's samples on the front sheet: r and the limb.
  const std::vector<cv::Point2d> px = line_samples(line.from_px, line.to_px, line.samples);
  std::vector<double> r, phi;
  g.ok = true;
  for (const cv::Point2d& p : px) {
    const Ray ray = pixel_ray(cam, p);
    auto hit = intersect_front_sheet(ray, cone);
    if (!hit) {
      g.ok = false;
      continue;
    }
    g.max_limb_fraction = std::max(g.max_limb_fraction, limb_fraction(*hit, ray.direction));
    r.push_back(cv::norm(*hit));
    phi.push_back(azimuth(*hit));
  }
  g.r_mm = mean_of(r);
  if (!g.ok) return g;

  // s(phi): cumulative 3-D chord length along the curve where the (extended) image line meets the
  // front sheet, densely sampled (1/8 px); chords of < 1e-3 rad differ from the arc by < 1e-7.
  const cv::Point2d dir = line.to_px - line.from_px;
  const double len = std::hypot(dir.x, dir.y);
  const cv::Point2d unit = dir / len;
  const double reach = std::hypot(scene.width, scene.height) + len;
  std::vector<std::pair<double, Vec3>> curve;
  for (double u = -reach; u <= len + reach; u += 0.125) {
    const Ray ray = pixel_ray(cam, line.from_px + unit * u);
    auto hit = intersect_front_sheet(ray, cone);
    if (!hit || limb_fraction(*hit, ray.direction) >= 0.999999) continue;
    curve.emplace_back(azimuth(*hit), *hit);
  }
  std::sort(curve.begin(), curve.end(),
            [](const auto& a, const auto& b) { return a.first < b.first; });
  for (std::size_t i = 0; i < curve.size(); ++i) {
    if (!g.phi_table.empty() && !(curve[i].first > g.phi_table.back())) continue;
    const double step = g.phi_table.empty() ? 0.0 : cv::norm(curve[i].second - curve[i - 1].second);
    g.phi_table.push_back(curve[i].first);
    g.s_table.push_back(g.s_table.empty() ? 0.0 : g.s_table.back() + step);
  }
  const double s0 = g.arc_at(0.0);  // s = 0 facing the camera
  for (double& s : g.s_table) s -= s0;
  g.s_a = g.arc_at(phi.front());
  g.s_b = g.arc_at(phi.back());
  g.ds = (g.s_b - g.s_a) / (line.samples - 1);
  g.L = line.samples * g.ds;
  if (!(std::abs(g.L) > 0.0)) g.ok = false;
  return g;
}

// ---------------------------------------------------------------------------------------------
// Pattern

std::vector<double> pattern_phases(std::uint64_t seed, int count) {
  std::mt19937_64 rng(seed);  // its output sequence is fixed by the standard
  std::vector<double> out(std::max(0, count));
  for (double& p : out) p = 2.0 * M_PI * static_cast<double>(rng() >> 11) * 0x1.0p-53;
  return out;
}

RayPattern RayPattern::build(const RenderScene& scene, double t_ms) {
  RayPattern pat;
  pat.mode_ = scene.pattern.mode;
  const LineSpec& first = scene.lines.front();
  pat.line_ = line_geometry(scene, first, t_ms);
  if (pat.mode_ == PatternMode::Exact) {
    if (!pat.line_.ok)
      throw InputError(scene.scene_path.string() + ": [[lines]] #1: does not meet the curtain at " +
                       toml_number(t_ms) + " ms (exact mode aligns the pattern with it)");
    const double lambda = scene.pattern.theta_c_rad * pat.line_.r_mm;
    const double B = lambda * lambda;
    const int n_max = first.samples / 2;
    const std::vector<double> phases = pattern_phases(scene.pattern.seed, n_max);
    for (int n = 1; n <= n_max; ++n) {
      const double k = n / std::abs(pat.line_.L);
      pat.harmonics_.push_back({std::exp(-0.5 * B * k * k), phases[n - 1], std::cos(phases[n - 1]),
                                std::sin(phases[n - 1])});
    }
  } else {
    // lambda_c = width R on the arc: B k^2 = (width R)^2 (m / (2 pi R))^2 = (width / 2 pi)^2 m^2.
    const double width = random_angular_width(scene);
    const double b_phi = std::pow(width / (2.0 * M_PI), 2);
    int m_max = scene.pattern.harmonics;
    if (m_max == 0) m_max = static_cast<int>(std::ceil(std::sqrt(2.0 * std::log(1e9) / b_phi)));
    m_max = std::clamp(m_max, 1, 100000);
    const std::vector<double> phases = pattern_phases(scene.pattern.seed, m_max);
    for (int m = 1; m <= m_max; ++m)
      pat.harmonics_.push_back({std::exp(-0.5 * b_phi * m * m), phases[m - 1],
                                std::cos(phases[m - 1]), std::sin(phases[m - 1])});
  }
  double power = 0.0;
  for (const Harmonic& h : pat.harmonics_) power += 0.5 * h.amplitude * h.amplitude;
  pat.rms_ = power > 0.0 ? std::sqrt(power) : 1.0;
  pat.table_.resize(kTableSize);
  for (int i = 0; i < kTableSize; ++i) {
    const double phi = -kTableHalfSpan + 2.0 * kTableHalfSpan * i / (kTableSize - 1);
    pat.table_[i] = static_cast<float>(pat.exact(phi));
  }
  return pat;
}

double RayPattern::exact(double phi) const {
  // sum a_n cos(n x + psi_n) = Re sum a_n e^{i psi_n} (e^{i x})^n: the powers by multiplication
  // (rounding grows like n eps, < 1e-12 for 1e4 harmonics) instead of one cosine per harmonic.
  const double x =
      mode_ == PatternMode::Exact ? 2.0 * M_PI * (line_.arc_at(phi) - line_.s_a) / line_.L : phi;
  const double wc = std::cos(x), ws = std::sin(x);
  double zc = wc, zs = ws, sum = 0.0;
  for (const Harmonic& h : harmonics_) {
    sum += h.amplitude * (zc * h.cos_phase - zs * h.sin_phase);
    const double c = zc * wc - zs * ws;
    zs = zc * ws + zs * wc;
    zc = c;
  }
  return sum / rms_;
}

double RayPattern::operator()(double phi) const {
  const double u = (phi + kTableHalfSpan) / (2.0 * kTableHalfSpan) * (kTableSize - 1);
  if (!(u > 0.0)) return table_.front();
  if (u >= kTableSize - 1) return table_.back();
  const int j = static_cast<int>(u);
  const double f = u - j;
  return table_[j] + f * (table_[j + 1] - table_[j]);
}

// ---------------------------------------------------------------------------------------------
// Rendering

double curtain_brightness(const RenderScene& scene, const RayPattern& pattern, const Vec3& p,
                          const Vec3& direction, const Cone& cone) {
  const CurtainModel& c = scene.curtain;
  const double m = std::max(0.0, 1.0 + scene.pattern.contrast * pattern(azimuth(p)));
  double f = 1.0;
  if (c.obliquity) {
    const double rho = std::hypot(p[0], p[1]);
    if (rho > 0.0) {
      Vec3 normal(p[0] / rho, p[1] / rho, -std::tan(cone.half_angle_rad));
      normal /= cv::norm(normal);
      f = 1.0 / std::max(std::abs(direction.dot(normal)), 0.05);
    }
  }
  if (c.brightness == BrightnessLaw::OpticalDepth) {
    const double t0 = c.optical_depth;
    return c.background + c.level * (1.0 - std::exp(-t0 * m * f)) / (1.0 - std::exp(-t0));
  }
  return c.background + c.level * m * f;
}

cv::Mat render_frame_float(const RenderScene& scene, int i) {
  const double t = scene.frame_time_ms(i);
  const Cone cone = curtain_cone(scene, t);
  const RayPattern pattern = RayPattern::build(scene, t);
  const int ss = scene.sensor.supersample;
  const double top = scene.curtain.top_mm;
  cv::Mat img(scene.height, scene.width, CV_32FC1);
#pragma omp parallel for schedule(static)
  for (int y = 0; y < scene.height; ++y) {
    float* row = img.ptr<float>(y);
    for (int x = 0; x < scene.width; ++x) {
      double sum = 0.0;
      for (int a = 0; a < ss; ++a) {
        for (int b = 0; b < ss; ++b) {
          const cv::Point2d px(x + (b + 0.5) / ss - 0.5, y + (a + 0.5) / ss - 0.5);
          const Ray ray = pixel_ray(scene.camera, px);
          auto hit = intersect_front_sheet(ray, cone);
          if (hit && (*hit)[2] >= 0.0 && (*hit)[2] <= top)
            sum += curtain_brightness(scene, pattern, *hit, ray.direction, cone);
          else
            sum += scene.curtain.background;
        }
      }
      row[x] = static_cast<float>(sum / (ss * ss));
    }
  }
  if (scene.sensor.blur_sigma_px > 0.0) {
    cv::GaussianBlur(img, img, cv::Size(0, 0), scene.sensor.blur_sigma_px,
                     scene.sensor.blur_sigma_px, cv::BORDER_REPLICATE);
  }
  return img;
}

cv::Mat render_frame(const RenderScene& scene, int i) {
  cv::Mat img = render_frame_float(scene, i);
  if (scene.sensor.noise_sigma > 0.0) {
    cv::Mat noise(img.size(), CV_32FC1);
    cv::RNG rng(scene.sensor.seed + static_cast<std::uint64_t>(i));
    rng.fill(noise, cv::RNG::NORMAL, 0.0, scene.sensor.noise_sigma);
    img += noise;
  }
  img = cv::min(cv::max(img, 0.0), scene.full_scale());
  cv::Mat out;
  img.convertTo(out, scene.bits == 8 ? CV_8U : CV_16U);  // rounds to nearest
  return out;
}

// ---------------------------------------------------------------------------------------------
// Truth and the shot

nlohmann::json scene_truth(const RenderScene& scene) {
  using nlohmann::json;
  json truth;
  truth["scene"] = scene.name;
  truth["mode"] = scene.pattern.mode == PatternMode::Exact ? "exact" : "random";
  truth["theta_c_rad"] = scene.pattern.theta_c_rad;
  truth["tau_ms"] = finite_or_null(scene.tau_ms());
  truth["tolerance"] = scene.tolerance;
  truth["psf_sigma_px"] = shot_psf_sigma_px(scene);
  const bool random = scene.pattern.mode == PatternMode::Random;
  const double width = random ? random_angular_width(scene) : 0.0;
  if (random) truth["angular_width_rad"] = width;

  json frames = json::array();
  for (int i = 0; i < scene.frame_count; ++i) {
    const double t = scene.frame_time_ms(i);
    frames.push_back({{"index", i}, {"t_ms", t}, {"rim_radius_mm", rim_radius_mm(scene, t)}});
  }
  truth["frames"] = frames;

  const auto windows = analysis_windows(scene);
  json lines = json::array();
  for (const LineSpec& line : scene.lines) {
    std::vector<LineGeometry> geo;
    json per_frame = json::array();
    for (int i = 0; i < scene.frame_count; ++i) {
      const double t = scene.frame_time_ms(i);
      geo.push_back(line_geometry(scene, line, t));
      const LineGeometry& g = geo.back();
      const double theta = random ? width * g.R_mm / g.r_mm : scene.pattern.theta_c_rad;
      json f = {{"index", i}, {"t_ms", t}, {"on_curtain", g.ok}};
      f["R_mm"] = finite_or_null(g.R_mm);
      f["r_mm"] = g.ok ? finite_or_null(g.r_mm) : json(nullptr);
      f["theta_rad"] = g.ok ? finite_or_null(theta) : json(nullptr);
      f["lambda_mm"] = g.ok ? finite_or_null(theta * g.r_mm) : json(nullptr);
      f["max_limb_fraction"] = g.ok ? finite_or_null(g.max_limb_fraction) : json(nullptr);
      per_frame.push_back(f);
    }
    json per_window = json::array();
    for (const auto& w : windows) {
      std::vector<double> R, r, lambda;
      for (int i : w) {
        if (!geo[i].ok) continue;
        R.push_back(geo[i].R_mm);
        r.push_back(geo[i].r_mm);
        lambda.push_back(random ? width * geo[i].R_mm : scene.pattern.theta_c_rad * geo[i].r_mm);
      }
      json entry = {{"t_ms", median_time(scene, w)}, {"frames", w.size()}};
      const double tau = scene.tau_ms();
      entry["t_over_tau"] = tau > 0.0 ? finite_or_null(median_time(scene, w) / tau) : json(nullptr);
      if (r.empty()) {
        entry["r_mm"] = entry["R_mm"] = entry["lambda_mm"] = entry["theta_rad"] = nullptr;
      } else {
        entry["r_mm"] = finite_or_null(mean_of(r));
        entry["R_mm"] = finite_or_null(mean_of(R));
        entry["lambda_mm"] = finite_or_null(mean_of(lambda));
        // theta = lambda / r with r averaged over the window (docs/method.md section 7).
        entry["theta_rad"] =
            random ? finite_or_null(mean_of(lambda) / mean_of(r)) : json(scene.pattern.theta_c_rad);
      }
      per_window.push_back(entry);
    }
    lines.push_back({{"name", line.name}, {"windows", per_window}, {"frames", per_frame}});
  }
  truth["lines"] = lines;
  return truth;
}

double shot_psf_sigma_px(const RenderScene& scene) {
  if (!scene.shot_psf) return 0.0;
  const double ss = scene.sensor.supersample;
  const double box = (1.0 - 1.0 / (ss * ss)) / 12.0;  // variance of the ss x ss grid in a pixel
  return std::sqrt(scene.sensor.blur_sigma_px * scene.sensor.blur_sigma_px + box);
}

std::string shot_toml_text(const RenderScene& scene) {
  std::ostringstream o;
  o << "# Written by `ejecta render " << scene.scene_path.filename().string()
    << "`: the synthetic shot's frames; truth.json holds the known answer.\n";
  o << "name = \"" << scene.name << "\"\n\n";
  o << "[frames]\nsource = \"frames\"\n";
  o << "interval_ms = " << toml_number(scene.interval_ms) << "\n";
  o << "first_ms = " << toml_number(scene.first_ms) << "\n\n";
  o << "[target]\ncrater_diameter_mm = " << toml_number(scene.crater_diameter_mm) << "\n";
  o << "gravity_m_s2 = " << toml_number(scene.gravity_m_s2) << "\n\n";
  const Camera& c = scene.camera;
  o << "[camera]\n";
  if (c.projection == Projection::Orthographic) {
    o << "projection = \"orthographic\"\n";
    o << "mm_per_px = " << toml_number(c.mm_per_px) << "\n";
    o << "impact_px = " << toml_point(c.impact_px) << "\n\n";
  } else {
    o << "projection = \"perspective\"\n";
    o << "focal_px = " << toml_number(c.focal_px) << "\n";
    if (scene.principal_px) o << "principal_px = " << toml_point(*scene.principal_px) << "\n";
    o << "position_mm = [" << toml_number(c.position_mm[0]) << ", " << toml_number(c.position_mm[1])
      << ", " << toml_number(c.position_mm[2]) << "]\n";
    o << "pitch_deg = " << toml_number(c.pitch_deg) << "\n\n";
  }
  o << "[curtain]\n";
  if (scene.shot_radius_mm)
    o << "radius = " << toml_number(*scene.shot_radius_mm) << "\n";
  else
    o << "radius = \"auto\"\n";
  o << "half_angle_deg = " << toml_number(scene.curtain.half_angle_deg) << "\n\n";
  for (const LineSpec& line : scene.lines) {
    o << "[[lines]]\nname = \"" << line.name << "\"\n";
    o << "from_px = " << toml_point(line.from_px) << "\n";
    o << "to_px = " << toml_point(line.to_px) << "\n";
    o << "samples = " << line.samples << "\n\n";
  }
  o << "[analysis]\n";
  if (scene.start_ms) o << "start_ms = " << toml_number(*scene.start_ms) << "\n";
  if (scene.window_ms) o << "window_ms = " << toml_number(*scene.window_ms) << "\n";
  if (scene.noise_band)
    o << "noise_band = [" << scene.noise_band->lo << ", " << scene.noise_band->hi << "]\n";
  if (scene.fit_band)
    o << "fit_band = [" << scene.fit_band->lo << ", " << scene.fit_band->hi << "]\n";
  const double psf = shot_psf_sigma_px(scene);
  if (psf > 0.0) {
    o << "# the rendering's known blur: Gaussian sigma_px and the ss x ss pixel footprint\n";
    o << "psf_sigma_px = " << toml_number(psf) << "\n";
  }
  return o.str();
}

RenderSummary render_shot(const RenderScene& scene, const fs::path& dir,
                          const ProgressCallback& progress) {
  RenderSummary summary;
  std::error_code ec;
  fs::create_directories(dir / "frames", ec);
  if (ec) throw InputError(dir.string() + ": cannot create (" + ec.message() + ")");
  // truth.json goes first and comes back last: its presence means the render completed.
  fs::remove(dir / "truth.json", ec);
  for (const auto& entry : fs::directory_iterator(dir / "frames")) {
    if (entry.path().extension() == ".png") fs::remove(entry.path(), ec);
  }
  const int digits = std::max(4, static_cast<int>(std::to_string(scene.frame_count - 1).size()));
  for (int i = 0; i < scene.frame_count; ++i) {
    std::string number = std::to_string(i);
    number.insert(
        0, static_cast<std::size_t>(std::max(0, digits - static_cast<int>(number.size()))), '0');
    const fs::path path = dir / "frames" / ("f" + number + ".png");
    write_png(path, render_frame(scene, i), 9);
    summary.bytes += fs::file_size(path);
    ++summary.frames;
    if (progress)
      progress(static_cast<std::size_t>(summary.frames), static_cast<std::size_t>(scene.frame_count));
  }
  summary.shot_toml = dir / "shot.toml";
  write_file_atomic(summary.shot_toml, shot_toml_text(scene));
  summary.truth_json = dir / "truth.json";
  write_file_atomic(summary.truth_json, scene_truth(scene).dump(2) + "\n");
  return summary;
}

// ---------------------------------------------------------------------------------------------
// Validation

ValidationReport compare_with_truth(const AnalysisResult& result, const nlohmann::json& truth,
                                    double tolerance) {
  ValidationReport report;
  report.tolerance = tolerance;
  for (const LineResult& line : result.lines) {
    const nlohmann::json* truth_line = nullptr;
    for (const auto& l : truth.at("lines"))
      if (l.at("name") == line.name) truth_line = &l;
    if (!truth_line) continue;
    for (const WindowResult& w : line.windows) {
      ValidationRow row;
      row.line = line.name;
      row.t_ms = w.t_ms;
      row.status = w.status;
      row.theta_rad = w.theta_rad;
      row.theta_err_rad = w.theta_err_rad;
      for (const auto& tw : truth_line->at("windows")) {
        if (std::abs(tw.at("t_ms").get<double>() - w.t_ms) < 1e-6 && tw.at("theta_rad").is_number())
          row.truth_rad = tw.at("theta_rad").get<double>();
      }
      if (w.status == "ok" && w.theta_rad && row.truth_rad > 0.0) {
        row.deviation = *w.theta_rad / row.truth_rad - 1.0;
        ++report.ok_windows;
        report.max_abs_deviation = std::max(report.max_abs_deviation, std::abs(*row.deviation));
      }
      report.rows.push_back(row);
    }
  }
  return report;
}

std::string ValidationReport::table() const {
  std::ostringstream o;
  char buf[256];
  std::snprintf(buf, sizeof buf, "%-10s %8s %10s %10s %10s %10s %9s  %s\n", "line", "t_ms", "theta",
                "err", "truth", "theta-tru", "rel_dev", "status");
  o << buf;
  for (const ValidationRow& r : rows) {
    auto num = [](const std::optional<double>& v, const char* f) {
      char b[32];
      if (!v) return std::string("-");
      std::snprintf(b, sizeof b, f, *v);
      return std::string(b);
    };
    std::optional<double> diff;
    if (r.theta_rad && r.truth_rad > 0.0) diff = *r.theta_rad - r.truth_rad;
    std::snprintf(
        buf, sizeof buf, "%-10s %8.2f %10s %10s %10.5f %10s %9s  %s\n", r.line.c_str(), r.t_ms,
        num(r.theta_rad, "%.5f").c_str(), num(r.theta_err_rad, "%.5f").c_str(), r.truth_rad,
        num(diff, "%+.5f").c_str(),
        num(r.deviation ? std::optional<double>(100.0 * *r.deviation) : std::nullopt, "%+.2f%%")
            .c_str(),
        r.status.c_str());
    o << buf;
  }
  std::snprintf(buf, sizeof buf,
                "%d ok windows, largest |deviation| %.2f%% (tolerance %.2f%%): %s\n", ok_windows,
                100.0 * max_abs_deviation, 100.0 * tolerance, passed() ? "PASS" : "FAIL");
  o << buf;
  return o.str();
}

ValidationReport validate_scene(const RenderScene& scene, const fs::path& dir, double tolerance,
                                const std::function<void(Shot&)>& adjust_shot) {
  const RenderSummary summary = render_shot(scene, dir);
  Shot shot = load_shot(summary.shot_toml);
  if (adjust_shot) adjust_shot(shot);
  const AnalysisResult result = analyse_shot(shot);
  return compare_with_truth(result, scene_truth(scene), tolerance);
}

}  // namespace ejecta
