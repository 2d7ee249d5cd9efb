// Stage 6 — analysis: theta_c per time window for every line of a shot (docs/method.md 3-8).
//
// analyse_shot(shot, frames) samples every line of every frame, maps the samples to arc length on
// the curtain, takes their power spectra, averages them over windows of window_ms, subtracts the
// noise, fits A exp(-B k^2) and gives lambda_c = sqrt(B) and theta_c = lambda_c / r per window,
// with a status where a window gives no number. Bands of rows, rings seen from above, the noise
// models (noise band, rows, PSF), optical depth and the fits are documented in docs/method.md
// (sections 5-12). Frames are streamed: one frame is in memory at a time, per-window state is
// bounded.
#pragma once

#include <filesystem>
#include <functional>
#include <map>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "ejecta/stages/fit.hpp"
#include "ejecta/stages/frames.hpp"
#include "ejecta/stages/geometry.hpp"
#include "ejecta/stages/profile.hpp"
#include "ejecta/stages/spectrum.hpp"

namespace ejecta {

enum class BandNoise { NoiseBand, Rows, Psf };
const char* to_string(BandNoise b);

struct LineSpec {
  std::string name;
  cv::Point2d from_px;
  cv::Point2d to_px;
  int samples = 128;
  int band_px = 1;  // rows averaged in azimuth about the line (odd); 1 = the paper's single line
  // The noise estimate (shot.toml [[lines]] band_noise): the paper's noise band (white noise
  // assumed), a band's own rows (header: "Noise from the rows"), or the grains' noise coloured by
  // the PSF and the line's sampling (header: "Noise through the PSF").
  BandNoise band_noise = BandNoise::NoiseBand;
  // A ring (shot.toml [[lines]] ring_px, header "Rings"): the image circle of ring_px about
  // center_px, seen from above; from_px / to_px are unused. nullopt: a straight line.
  std::optional<double> ring_px = std::nullopt;
  cv::Point2d center_px{0.0, 0.0};                // default (io): the camera's impact_px
  double ring_height_mm = 0.0;                    // the curtain's height on the ring (required)
  std::optional<Band> fit_band = std::nullopt;    // a ring's own (default kRingFitBand)
  std::optional<Band> noise_band = std::nullopt;  // a ring's own (default ring_noise_band)
  // Frames analysed on this line: those with lo <= t_ms <= hi (shot.toml [[lines]] during_ms;
  // e.g. a ring placed for one snapshot's curtain); nullopt: every frame.
  std::optional<std::pair<double, double>> during_ms = std::nullopt;
  bool is_ring() const { return ring_px.has_value(); }
  bool sees(double t_ms) const {
    return !during_ms || (t_ms >= during_ms->first - 1e-9 && t_ms <= during_ms->second + 1e-9);
  }
};

// A ring's default bands, in n of k_n = n / 2 pi (rad^-1): the fit band of the particle analysis
// (docs/method.md 12: n = 10 .. 80 of 512 boxes over the full circle, the same angular harmonics),
// and the noise band the top quarter of the spectrum, n = 3N/8 .. N/2 (the straight line's 49 .. 64
// of 64; rays.hpp's 192 .. 256 for N = 512).
inline constexpr Band kRingFitBand{10, 80};
inline Band ring_noise_band(int samples) {
  return {3 * samples / 8, samples / 2};
}

// The analysis' default fit: the weighted fit with the noise levels fitted (header, "The fit").
inline GaussianFitOptions default_analysis_fit() {
  GaussianFitOptions f;
  f.method = FitMethod::Weighted;
  f.fit_noise_level = true;
  return f;
}

struct AnalysisOptions {
  std::optional<double> start_ms;  // default: the first frame's time
  double window_ms = 10.0;         // the paper's 10 ms = five 2 ms frames
  Band noise_band{49, 64};         // the paper's noise band (n of k_n = n / L)
  Band fit_band{10, 48};           // the paper's fit band
  double psf_sigma_px = 0.0;       // Gaussian blur of the optics; 0 = no correction
  // Profiles of optical depth instead of brightness (optical_depth_image, profile.hpp): the
  // counts of no curtain and of an opaque curtain; nullopt: brightness as it is (the paper's).
  struct Levels {
    double background = 0.0, opaque = 0.0;
  };
  std::optional<Levels> optical_depth;
  double half_angle_deg = 45.0;  // the curtain's opening half-angle (docs/method.md 1)
  bool arc_correction = true;    // false: treat pixels as evenly spaced in s (for comparison)
  ProfileOptions profile;
  SpectrumOptions spectrum;
  // The fit (header, "The fit"): by default the weighted fit with the noise levels fitted; the
  // paper's unweighted least squares is shot.toml's fit = "least_squares".
  GaussianFitOptions fit = default_analysis_fit();
  ArcOptions arc;
  SilhouetteOptions silhouette;
  bool keep_diagnostics = false;  // keep per-window profiles and spectra (figures, reports)
};

// Everything a shot.toml says (docs/shot-toml.md), resolved: paths absolute, defaults applied.
struct Shot {
  std::string name;
  std::filesystem::path source;       // directory, video, TIFF stack or .cine
  std::optional<double> interval_ms;  // may come from the source (.cine)
  std::optional<double> first_ms;
  FrameRange range;
  double crater_diameter_mm = 0.0;
  double gravity_m_s2 = 9.81;
  Camera camera;
  // Perspective: the principal point when shot.toml gives it; nullopt means the image centre
  // ((w-1)/2, (h-1)/2), which only the analysis knows (it fills camera.principal_px).
  std::optional<cv::Point2d> principal_px;
  std::optional<double> radius_mm;  // nullopt: "auto" (from the silhouette)
  std::vector<LineSpec> lines;
  AnalysisOptions analysis;
  std::map<std::string, std::string> metadata;  // free keys kept for batch summaries
  std::filesystem::path config_path;            // the shot.toml itself, for messages
};

// tau = sqrt(D_c / g) in ms.
double crater_time_ms(double crater_diameter_mm, double gravity_m_s2);

// Per-window diagnostics for figures (kept when AnalysisOptions::keep_diagnostics).
struct WindowDiagnostics {
  std::vector<std::vector<double>> profiles;  // resampled profiles, one per usable frame
  std::vector<double> frame_times_ms;
  double ds_mm = 0.0;
  NoiseSubtracted spectrum;
  std::vector<double> silhouette_left_px, silhouette_right_px;  // per frame (auto radius)
};

struct WindowResult {
  double t_ms = 0.0;  // median of the window's frame times
  double t_over_tau = 0.0;
  int frames = 0;       // frames in the window
  int frames_used = 0;  // of those, usable (not at the limb)
  std::optional<double> r_mm, radius_mm, lambda_mm, lambda_err_mm, theta_rad, theta_err_rad;
  std::optional<double> A, B_mm2, B_err_mm2;
  std::optional<double> B_rad2, B_err_rad2;  // rings only: B in rad^2 (k in rad^-1)
  // Whittle only (header): sqrt(LR), the fit band's mean nu_n, F_N.
  std::optional<double> significance, averages, noise_averages;
  std::string status = "ok";  // "ok", "no_signal", "unresolved", "no_fit", "limb"
  std::string message;        // why, in a sentence, when not ok
  std::optional<WindowDiagnostics> diagnostics;
};

struct LineResult {
  std::string name;
  LineSpec spec;
  std::vector<WindowResult> windows;
};

struct AnalysisResult {
  std::string shot;
  double tau_ms = 0.0;
  std::vector<LineResult> lines;
  int frames_read = 0;
  double interval_ms = 0.0;
  double first_ms = 0.0;
};

// Called after each frame with (frames done, frames in all); for progress bars.
using ProgressCallback = std::function<void(std::size_t, std::size_t)>;

// How analyse_shot reads the frames. The results do not depend on it.
struct ReadOptions {
  // Threads decoding frames ahead of the analysis, where the source allows reads in parallel (a
  // folder of images); 1 reads each frame in turn on the calling thread, 0 means one per core.
  int threads = 1;
};

// Analyses a shot's frames. Throws InputError for inconsistent input (a frame that cannot be read,
// a line outside the image, no frame times); numerical trouble becomes window statuses. Only the
// rows the lines reach are decoded where the format allows (PNG, TIFF strips).
AnalysisResult analyse_shot(const Shot& shot, FrameSource& frames,
                            const ProgressCallback& progress = {}, const ReadOptions& reading = {});

// Opens the shot's frame source and analyses it.
AnalysisResult analyse_shot(const Shot& shot, const ProgressCallback& progress = {},
                            const ReadOptions& reading = {});

}  // namespace ejecta
