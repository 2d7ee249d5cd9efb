// Stage 6 — analysis: theta_c per time window for every line of a shot (METHOD.md 2-4).
//
// For each frame and line: sample the image along the line, map the samples to arc length on the
// curtain (radius from the silhouette or given), resample to N points evenly spaced in s, take the
// power spectrum. Spectra are averaged over windows of window_ms; the noise band's mean is
// subtracted, A exp(-B k^2) is fitted over the fit band, lambda_c = sqrt(B) (minus the blur term
// when psf_sigma_px is given), theta_c = lambda_c / r with r averaged over the window's frames.
//
// A band (LineSpec::band_px = K > 1, shot.toml [[lines]] band_px): K image rows centred on the
// line (each a parallel line shifted by a whole number of pixels, K odd) are averaged into one
// profile, in azimuth, not pixel by pixel: the curtain is a cone, so its radius changes across
// the band (about +-18 mm over 37 mm at 45 deg) and one column is a different azimuth on each
// row. Each row gets its own cone: with radius "auto" its own silhouette (radius at its own
// reference height; orthographic: its own axis column); with a numeric radius, that radius holds
// at the centre row's reference height and the other rows follow the cone of half_angle_deg.
// Each row is sampled where its rays meet the centre row's azimuths at the centre's evenly spaced
// arc samples (positions_at_azimuths, geometry.hpp), then the K profiles are averaged. The centre
// row is processed exactly as a single line (K = 1 is today's analysis, bitwise); its r, R and
// ds give theta_c; the psf correction uses the centre row's blur gain. A row the curtain does not
// cover (limb, beyond its silhouette, outside the image) makes the frame unusable, as for a line.
// Requires arc_correction (io refuses band_px > 1 without it).
//
// Noise from the rows (BandNoise::Rows, shot.toml [[lines]] band_noise = "rows"): the noise band
// assumes white noise, but the grains' shot noise in an image is coloured by the grains' own
// footprint, the pixels, the image interpolation and (in a band) the rows' azimuth mapping, so it
// holds more power in the fit band than in the noise band and the paper's subtraction leaves a
// residual that a Gaussian fits (measured on a rendered curtain without a pattern: 3.5-4.5x the
// noise band's level left in the fit band). A band's rows carry the same azimuthal pattern and
// independent grains, so the noise of the band's mean is measured where it is: the rows are split
// into G = band_px / 5 contiguous groups (G >= 2, groups of >= 5 rows so that a grain's footprint
// seldom reaches two groups), and N_n = sum_g m_g P_n(X_g - X) / ((G - 1) K), X_g a group's mean
// profile of m_g rows, X the band's (the variance of the mean of K rows, from the groups' scatter),
// averaged over the window's frames and over +-4 harmonics (noise spectra are smooth), is
// subtracted at each n instead of the noise band's mean. noise_level reports N's mean over the
// noise band; the significance test uses the standard deviation of P_n - N_n over it. The rows'
// scatter measures the noise only: the rows see the same rays, so it cannot see the pattern's own
// scatter (one realisation), which the fit's errors must carry ("The fit").
//
// The fit (shot.toml [analysis] fit): "weighted" by default, "least_squares" the paper's
// (unweighted least squares on P_n - N, errors from the residual variance, as if every harmonic
// were equally noisy), "whittle" (below), "robust", "log_linear". The weighted fit (fit.hpp,
// fit_gaussian_weighted) fits S_n = A exp(-B k_n^2) + noise to the window's RAW mean power over
// the fit band and the noise band together, each harmonic weighted by its expected scatter
// 1 / S_n^2 (a periodogram harmonic of one realisation scatters like an exponential, spread =
// mean), the noise's level fitted with the pattern (AnalysisOptions::fit.fit_noise_level), so
// that its own uncertainty enters sigma_B, and the errors scaled by the scatter the residuals
// show (the Pearson dispersion): the window's frames, and the windows of one shot, see the same
// rays, and the errors of one window carry the exponential scatter of that one realisation.
// The noise is what the noise subtraction would remove (the noise band's level, a band's rows'
// N_n, for band_noise = "psf" the whitened spectra's flat level) times the fitted factor. On a
// straight line with band_noise = "noise_band" the weighted fit takes the noise for white pixel
// noise (a camera's) seen through the line's own sampling: the spectra are whitened by that
// shape, psf_noise_shape at sigma 0 ("Noise through the PSF"), whose division also undoes the
// sampling's damping of the pattern, and psf_sigma_px's blur correction applies as before (the
// weights give the fit band's top, where that damping is, a say the unweighted fit's absolute
// residuals do not). The
// errors take each harmonic's variance as one realisation of the pattern plus the noise as the
// noise-dominated harmonics' scatter shows it (fit.hpp). The significance test is METHOD.md 4's,
// as for least squares. Measured (docs/validation.md "Error bars on grainy
// curtains", tools/coverage_study.cpp): on curtains of grains seen from the side with
// band_noise = "psf", +-1 sigma holds the truth in 0.62-0.66 of the ok windows and +-2 sigma in
// 0.91-0.97, where least squares on the noise band's level covers 0.16 and 0.36-0.41.
//
// Whittle (shot.toml [analysis] fit = "whittle"): the window's RAW mean power P_n is fitted with
// S_n = N_n + A exp(-B k_n^2) by the Whittle likelihood (fit.hpp), N_n what the noise subtraction
// would remove (the noise band's mean, or a band's rows' smoothed N_n). nu_n: the window's frames
// show largely the same grains, so the pattern is one realization seen F times (its part of P_n
// scatters like one periodogram), while the noise may refresh between frames (grains shift against
// the pixels as the curtain expands): F_N = Kish's effective number of the frames' noise
// (effective_averages over the noise band, about the nu = 1 fit) and nu_n = pattern_averages(G_n,
// N_n, F_N), 1 where the pattern dominates, F_N where the noise does; then the fit again with nu_n.
// F_N comes from the frames' scatter, which sees the noise only: the frames show the same rays, so
// the pattern's own scatter is in nu = 1, not in anything measured between frames. Significance
// replaces the noise band's sigma test: "no_signal" unless the likelihood ratio against S = N
// reaches 5^2 (sqrt(LR) >= 5, METHOD.md 4's 5 sigma), or when fewer than two fit-band harmonics
// exceed N_n. results.json then also gives each window's "significance" (sqrt(LR)), "averages" (the
// mean nu_n over the fit band) and "noise_averages" (F_N).
//
// Rings (LineSpec::ring_px, shot.toml [[lines]] ring_px; a perspective camera on the axis looking
// straight down, pitch_deg = 90): seen from above the curtain is an annulus and an image circle
// about the impact pixel is one height circle, the whole 360 deg, no front and back sheets, so
// the image sees what the particle analysis counts (METHOD.md 6). The ring's cone is the one
// through its rays at ring_height_mm (ring_cone, geometry.hpp); `samples` positions (default
// 512, the particle analysis' boxes) are placed where the rays meet the curtain at even azimuths
// (map_ring: pixel_ray and the cone, exact under perspective) and sampled; no resampling is
// needed. The spectrum is periodic (no window), k_n = n / 2 pi in rad^-1 as the particles', so
// sqrt(B) is the azimuthal angle theta_c itself (not divided by r), lambda_mm = theta_c R (arc on
// the horizontal circle of radius R = radius_mm), B_mm2 = B R^2, r_mm the points' distance from
// the impact point; "unresolved" below two azimuth steps or beyond 2 pi. Bands: the ring's own
// fit_band / noise_band (default n = 10 .. 80, the particles', and 3N/8 .. N/2), not [analysis]'s,
// whose n count a 128-sample line's L. band_px > 1: rings of ring_px + k (k = -K/2 .. K/2), each
// sampled at the centre ring's azimuths on the same cone and averaged (band_noise = "rows" as
// for a line). psf_sigma_px: B loses 4 pi^2 sigma^2 times ring_blur_gain (rad^2 per px^2).
//
// Noise through the PSF (BandNoise::Psf, shot.toml [[lines]] band_noise = "psf"): the grains are
// point sources imaged through the optics' PSF (psf_sigma_px, a Gaussian) onto square pixels, so
// their shot noise reaches the spectrum coloured by what a point source gives and by the line's
// own sampling (the cubic kernel at sub-pixel positions, on a straight line the resampling to
// even arc length, whose stretch is uneven): E P_n = N w_n + pattern. w_n (psf_noise_shape) is
// computed from the line's own sampling: the mean power of the line's profile of one point
// source, the spot integrated over the pixels and sampled with the frames' interpolation at the
// line's positions (and resampled as the frames are), over 2048 sources spread evenly over where
// they reach the samples (a ring's annulus; a straight line's rectangle of rows), a fixed
// sequence (the same w every run), normalised to w_1 = 1. A ring's is made once per line; a
// straight line's once per window at its first usable frame (its arc mapping follows the
// curtain's radius). Each frame's P_n is divided by w_n: the noise is then white, so the noise
// band's mean is its level at every n and the paper's subtraction and significance test hold as
// they assume; the pattern, blurred by the same PSF, comes out deblurred (so psf_sigma_px's B
// correction is not applied again). Where w_n < 1e-3 over the fit and noise bands the division
// would only amplify rounding: such a frame is "degenerate", saying so. Measured (README "Seen
// from above"): on rendered curtains without a pattern the noise band alone took the footprints'
// noise for one (theta_c 0.03-0.09 rad at 9 of 18 snapshots, with optical_depth), w_n leaves none
// (0 of 18); from the side (docs/validation.md) the noise band's level under-subtracts the fit
// band several times over and every estimator "finds" theta_c ~0.4 of the truth in pattern-free
// windows, while with w_n none of 20 is ok. psf_sigma_px = 0 is white pixel noise (a camera's).
// For a straight line the whitening does not undo one blur the pattern has and the noise has
// not: a ray is the same at every height, and the cone's slope maps the sampling's vertical reach
// into arc (arc_blur_gain's tan^2 term), ~+3 % in theta_c at the paper's settings.
//
// Optical depth (AnalysisOptions::optical_depth, shot.toml [analysis] optical_depth = [background,
// opaque]): profiles are sampled from -ln(1 - (I - background) / (opaque - background)) instead of
// the brightness I (profile.hpp optical_depth_image), linear in the grains' number where the
// curtain is thick; silhouettes still come from the brightness.
//
// Frames are streamed: one frame is in memory at a time, and per-window state is bounded.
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
  cv::Point2d center_px{0.0, 0.0};         // default (io): the camera's impact_px
  double ring_height_mm = 0.0;              // the curtain's height on the ring (required)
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
// (METHOD.md 6: n = 10 .. 80 of 512 boxes over the full circle, the same angular harmonics), and
// the noise band the top quarter of the spectrum, n = 3N/8 .. N/2 (the straight line's 49 .. 64
// of 64; rays.hpp's 192 .. 256 for N = 512).
inline constexpr Band kRingFitBand{10, 80};
inline Band ring_noise_band(int samples) { return {3 * samples / 8, samples / 2}; }

// The analysis' default fit: the weighted fit with the noise levels fitted (header, "The fit").
inline GaussianFitOptions default_analysis_fit() {
  GaussianFitOptions f;
  f.method = FitMethod::Weighted;
  f.fit_noise_level = true;
  return f;
}

struct AnalysisOptions {
  std::optional<double> start_ms;    // default: the first frame's time
  double window_ms = 10.0;           // the paper's 10 ms = five 2 ms frames
  Band noise_band{49, 64};           // the paper's noise band (n of k_n = n / L)
  Band fit_band{10, 48};             // the paper's fit band
  double psf_sigma_px = 0.0;         // Gaussian blur of the optics; 0 = no correction
  // Profiles of optical depth instead of brightness (optical_depth_image, profile.hpp): the
  // counts of no curtain and of an opaque curtain; nullopt: brightness as it is (the paper's).
  struct Levels {
    double background = 0.0, opaque = 0.0;
  };
  std::optional<Levels> optical_depth;
  double half_angle_deg = 45.0;      // the curtain's opening half-angle (METHOD.md 1)
  bool arc_correction = true;        // false: treat pixels as evenly spaced in s (for comparison)
  ProfileOptions profile;
  SpectrumOptions spectrum;
  // The fit (header, "The fit"): by default the weighted fit with the noise levels fitted; the
  // paper's unweighted least squares is shot.toml's fit = "least_squares".
  GaussianFitOptions fit = default_analysis_fit();
  ArcOptions arc;
  SilhouetteOptions silhouette;
  bool keep_diagnostics = false;     // keep per-window profiles and spectra (figures, reports)
};

// Everything a shot.toml says (CONTRACT.md), resolved: paths absolute, defaults applied.
struct Shot {
  std::string name;
  std::filesystem::path source;          // directory, video, TIFF stack or .cine
  std::optional<double> interval_ms;     // may come from the source (.cine)
  std::optional<double> first_ms;
  FrameRange range;
  double crater_diameter_mm = 0.0;
  double gravity_m_s2 = 9.81;
  Camera camera;
  // Perspective: the principal point when shot.toml gives it; nullopt means the image centre
  // ((w-1)/2, (h-1)/2), which only the analysis knows (it fills camera.principal_px).
  std::optional<cv::Point2d> principal_px;
  std::optional<double> radius_mm;       // nullopt: "auto" (from the silhouette)
  std::vector<LineSpec> lines;
  AnalysisOptions analysis;
  std::map<std::string, std::string> metadata;  // free keys kept for batch summaries
  std::filesystem::path config_path;     // the shot.toml itself, for messages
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
  double t_ms = 0.0;          // median of the window's frame times
  double t_over_tau = 0.0;
  int frames = 0;             // frames in the window
  int frames_used = 0;        // of those, usable (not at the limb)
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

// Analyses a shot's frames. Throws InputError for inconsistent input (a frame that cannot be read,
// a line outside the image, no frame times); numerical trouble becomes window statuses.
AnalysisResult analyse_shot(const Shot& shot, FrameSource& frames,
                            const ProgressCallback& progress = {});

// Opens the shot's frame source and analyses it.
AnalysisResult analyse_shot(const Shot& shot, const ProgressCallback& progress = {});

}  // namespace ejecta
