// Synthetic shots with a known answer: an analytic ejecta curtain rendered through the cameras of
// the analysis, so that render -> analyse measures the pipeline's own error.
//
// The curtain is the cone of docs/method.md section 1 about the vertical axis through the impact
// point, opening upward with half-angle alpha, whose base follows the crater rim:
//
//   rho(z, t) = r_rim(t) + z tan(alpha),   r_rim(t) = (D_c / 2) min(1, (t / t_end)^p)
//
// (growth law ours: p = 0.4 and t_end = tau = sqrt(D_c / g) by default). It is visible from the
// target surface z = 0 up to a top height. Rays are radial, so the curtain's brightness depends on
// the azimuth phi = atan2(x, -y) only (phi = 0 faces the camera): g(phi), a sum of cosines with a
// Gaussian power spectrum. Two pattern modes:
//
// - "exact" (default): per frame, the pattern is a sum of harmonics aligned with the DFT bins of
//   the scene's FIRST line: g(phi) = sum_{n=1..N/2} a_n cos(2 pi n (s(phi) - s_a) / L + psi_n),
//   s(phi) the arc length along the 3-D curve where that line's pixel rays meet the front sheet
//   (for the orthographic camera s = R phi, R the cone's radius on the line's row), s_a, s_b the
//   arc positions of the line's first and last samples, ds = (s_b - s_a) / (N - 1), L = N ds
//   (docs/method.md section 5), a_n = exp(-B k_n^2 / 2), k_n = n / L, B = lambda_c^2,
//   lambda_c = theta_c r with r the mean distance of the line's arc from the impact point, and
//   psi_n phases drawn from the seed. Every frame's profile resampled evenly in s then has exactly
//   the power spectrum exp(-B k_n^2) on that line, so any deviation of the recovered theta_c is
//   the pipeline's error. The pattern is rebuilt per frame: as R grows, the rays shift slightly
//   between frames (a real curtain's would not). Other lines see the same g(phi) but are not
//   exact.
// - "random": a stationary ray pattern fixed in azimuth for all times (rays expanding
//   geometrically): harmonics m = 1..M of the full circle with power exp(-B k^2) in
//   k = m / (2 pi R): a_m = exp(-B_phi m^2 / 2), B_phi = (w / 2 pi)^2, w = theta_c r_ref / R_ref
//   the pattern's angular width (lambda_c / R at the reference time), random phases. A
//   realisation's recovered theta_c scatters (each DFT bin's power is about exponentially
//   distributed); truth.json gives the ensemble value per window, theta = w R / r (lambda_c = w R),
//   which drifts slowly as R / r changes.
//
// Brightness of a curtain point: m(phi) = max(0, 1 + contrast g(phi) / g_rms) with g_rms the RMS of
// the harmonic sum (sqrt(sum a_n^2 / 2)), so `contrast` is the relative RMS modulation; then
//   "linear" (default):  I = background + level m f
//   "optical_depth":     I = background + level (1 - exp(-tau0 m f)) / (1 - exp(-tau0))
// where f = 1 / max(|cos i|, 0.05) when obliquity brightening is on (i the angle between the
// line of sight and the cone's normal: an optically thin sheet seen obliquely is brighter), else
// 1. Only the linear law keeps the spectrum exact. Off the curtain: background. The back sheet is
// not rendered.
//
// Each pixel is the mean over ss x ss sub-pixel rays (pixel_ray + intersect_front_sheet, so both
// cameras share one code path with the analysis). ss > 1 integrates over the pixel's area like a
// sensor does: that box is a blur of variance (1 - 1/ss^2) / 12 px^2 which shot.toml's
// psf_sigma_px accounts for (see write_shot). Then an optional Gaussian blur (sigma_px), Gaussian
// sensor noise (sigma in counts, seeded per frame), rounding and clipping to the output range.
//
// The scene file's keys, with their types, defaults and ranges: docs/scene-toml.md.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "ejecta/analysis/analysis.hpp"
#include "ejecta/stages/geometry.hpp"

namespace ejecta {

enum class PatternMode { Exact, Random };
enum class BrightnessLaw { Linear, OpticalDepth };

struct CurtainModel {
  double half_angle_deg = 45.0;
  double growth_exponent = 0.4;
  std::optional<double> growth_end_ms;  // default tau
  double top_mm = 0.0;                  // resolved by the loader (1.5 x the highest line)
  double background = 0.0;
  double level = 0.0;
  BrightnessLaw brightness = BrightnessLaw::Linear;
  double optical_depth = 1.0;
  bool obliquity = false;
};

struct PatternSpec {
  PatternMode mode = PatternMode::Exact;
  double theta_c_rad = 0.06;
  double contrast = 0.2;
  std::uint64_t seed = 1;
  int harmonics = 0;                   // random mode; 0 = automatic
  std::optional<double> reference_ms;  // random mode; default the middle frame
};

struct SensorSpec {
  double noise_sigma = 0.0;
  std::uint64_t seed = 7;
  double blur_sigma_px = 0.0;
  int supersample = 3;
};

struct RenderScene {
  std::string name;
  Camera camera;  // principal_px filled (the image centre when the scene leaves it out)
  std::optional<cv::Point2d> principal_px;  // as the scene gives it
  int width = 0, height = 0;
  int bits = 16;
  int bits_used = 16;
  double first_ms = 30.0, interval_ms = 2.0;
  int frame_count = 0;
  double crater_diameter_mm = 0.0;
  double gravity_m_s2 = 9.81;
  CurtainModel curtain;
  PatternSpec pattern;
  SensorSpec sensor;
  std::vector<LineSpec> lines;
  // [analysis] as the scene gives it (written to shot.toml only when given).
  std::optional<double> start_ms, window_ms;
  std::optional<Band> noise_band, fit_band;
  std::optional<double> shot_radius_mm;  // nullopt: "auto"
  bool shot_psf = true;
  double tolerance = 0.03;
  std::filesystem::path scene_path;

  double full_scale() const { return bits == 8 ? 255.0 : std::ldexp(1.0, bits_used) - 1.0; }
  double frame_time_ms(int i) const { return first_ms + i * interval_ms; }
  double tau_ms() const;
  // The analysis' window rule: windows of window_ms from start_ms (AnalysisOptions defaults).
  double analysis_start_ms() const { return start_ms.value_or(first_ms); }
  double analysis_window_ms() const { return window_ms.value_or(AnalysisOptions{}.window_ms); }
};

// Reads and validates a scene; InputError naming the file and key for a missing, mistyped or
// unknown key (config.hpp).
RenderScene load_render_scene(const std::filesystem::path& scene_toml);
RenderScene parse_render_scene(const std::string& toml_text, const std::filesystem::path& origin);

// The keys parse_render_scene accepts, dotted as config::Schema::keys() writes them.
std::vector<std::string> render_scene_keys();

// r_rim(t) = (D_c / 2) min(1, (t / t_end)^p); 0 for t <= 0.
double rim_radius_mm(const RenderScene& scene, double t_ms);

// The curtain at time t as a Cone (radius r_rim at height 0).
Cone curtain_cone(const RenderScene& scene, double t_ms);

// Where a line of the scene meets the curtain at one time: the truth per frame.
struct LineGeometry {
  bool ok = false;              // every sample meets the front sheet
  double ref_height_mm = 0.0;   // the analysis' reference height of the line
  double R_mm = 0.0;            // the cone's radius at that height
  double r_mm = 0.0;            // mean distance of the samples' points from the impact point
  double s_a = 0.0, s_b = 0.0;  // arc positions of the first and last sample (s(phi) below)
  double ds = 0.0, L = 0.0;     // docs/method.md section 4
  double max_limb_fraction = 0.0;
  // s(phi) along the curve where the line's image line (extended) meets the front sheet:
  // increasing tables, s = 0 at phi = 0 (or the curve's point nearest to it).
  std::vector<double> phi_table, s_table;
  double arc_at(double phi) const;  // s(phi), linear in the tables, extrapolated with slope R
};

LineGeometry line_geometry(const RenderScene& scene, const LineSpec& line, double t_ms);

// The ray pattern g(phi) of one frame (normalised: RMS 1 for a long sum), tabulated on the circle.
class RayPattern {
 public:
  struct Harmonic {
    double amplitude;  // a_n before normalisation
    double phase;      // psi_n
    double cos_phase, sin_phase;
  };
  // Exact mode: the harmonics of the first line's bins; random mode: of the circle.
  static RayPattern build(const RenderScene& scene, double t_ms);
  double operator()(double phi) const;  // table lookup (linear), normalised
  double exact(double phi) const;       // the harmonic sum itself, normalised
  const std::vector<Harmonic>& harmonics() const { return harmonics_; }
  double rms() const { return rms_; }
  PatternMode mode() const { return mode_; }
  const LineGeometry& line() const { return line_; }  // exact mode: the first line's geometry

 private:
  PatternMode mode_ = PatternMode::Exact;
  std::vector<Harmonic> harmonics_;
  double rms_ = 1.0;
  LineGeometry line_;
  std::vector<float> table_;
};

// The phases psi_1 .. psi_count in [0, 2 pi) from a seed (mt19937_64, whose output sequence the
// standard fixes, so they are the same with every standard library).
std::vector<double> pattern_phases(std::uint64_t seed, int count);

// Brightness of the curtain point p seen along `direction` (before blur, noise and rounding).
double curtain_brightness(const RenderScene& scene, const RayPattern& pattern, const Vec3& p,
                          const Vec3& direction, const Cone& cone);

// Frame i as CV_32F counts before noise and rounding (blur applied), and as stored (CV_8U/16U).
cv::Mat render_frame_float(const RenderScene& scene, int i);
cv::Mat render_frame(const RenderScene& scene, int i);

// truth.json: the scene's theta_c; per line and analysis window the true lambda_mm, theta_rad,
// r_mm, R_mm (means over the window's frames, t at the median frame time); per frame R and r.
nlohmann::json scene_truth(const RenderScene& scene);

// The shot.toml that `ejecta analyse` reads (frames in "frames").
std::string shot_toml_text(const RenderScene& scene);

// The psf_sigma_px written to shot.toml: sqrt(blur^2 + (1 - 1/ss^2) / 12), or 0 when psf = false.
double shot_psf_sigma_px(const RenderScene& scene);

struct RenderSummary {
  int frames = 0;
  std::uintmax_t bytes = 0;  // of the frames
  std::filesystem::path shot_toml, truth_json;
};

// Renders DIR/frames/f0000.png..., DIR/shot.toml, then DIR/truth.json (last, atomically: a failed
// render leaves no truth.json). Old frames in DIR/frames are removed first. `progress` gets
// (frames written, frames in all) after each frame.
RenderSummary render_shot(const RenderScene& scene, const std::filesystem::path& dir,
                          const ProgressCallback& progress = {});

// render -> analyse -> compare, per line and window.
struct ValidationRow {
  std::string line;
  double t_ms = 0.0;
  std::string status;
  std::optional<double> theta_rad, theta_err_rad;
  double truth_rad = 0.0;
  std::optional<double> deviation;  // theta / truth - 1
};

struct ValidationReport {
  std::vector<ValidationRow> rows;
  double tolerance = 0.03;
  int ok_windows = 0;
  double max_abs_deviation = 0.0;  // over ok windows
  bool passed() const { return ok_windows > 0 && max_abs_deviation <= tolerance; }
  std::string table() const;
};

// Compares an analysis with the truth of the scene (windows matched by time).
ValidationReport compare_with_truth(const AnalysisResult& result, const nlohmann::json& truth,
                                    double tolerance);

// Renders into `dir`, loads DIR/shot.toml, lets `adjust_shot` change it (tests: e.g. switch the
// arc correction off), analyses and compares.
ValidationReport validate_scene(const RenderScene& scene, const std::filesystem::path& dir,
                                double tolerance,
                                const std::function<void(Shot&)>& adjust_shot = {});

}  // namespace ejecta
