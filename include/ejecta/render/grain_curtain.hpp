// Curtains made of grains whose ensemble pattern is known, seen from the side by the paper's
// camera and rendered into frames in memory: the material of the error-bar coverage study
// (tools/coverage_study.cpp, docs/validation.md "Error bars on grainy curtains").
//
// Two models share one camera and one truth:
// - The Cox curtain (CoxCurtain): grains on a thin cone, azimuth phi and height z, placed as a Cox
//   process of intensity proportional to max(0, 1 + c g(phi)), g a stationary Gaussian random
//   field on the circle of unit variance whose spectrum is exp(-theta^2 k^2) in k = m / 2 pi
//   (rad^-1, the particle analysis' convention; m the harmonic of the circle): the rays are
//   radial and the same at every height. Each window is a fresh realisation (g and the grains);
//   its frames show the same rays, and its grains rise along the cone while the cone grows, so a
//   row of the image sees the same pattern and partly new grains from frame to frame.
// - The cluster curtain (cluster_curtain_frames): the kinematic curtain (dem/kinematic.hpp) with
//   clusters and without the correlated launch field, so its pattern is the clusters' alone, a
//   Thomas process whose azimuthal spectrum is N + Q exp(-theta_k^2 k^2) (kinematic.hpp).
// Clipping the Cox intensity at 0 adds to the pattern's power the Hermite terms of order >= 2 of
// max(0, 1 + c g), a_2^2 / 2 = (c phi(1 / c))^2 / 2 against a_1^2 = (c Phi(1 / c))^2 for the
// Gaussian part (phi, Phi the standard normal density and distribution), with spectra of width
// theta sqrt(k) at order k: clip_power_fraction gives their share (1.2e-3 at c = 0.4).
//
// Camera: orthographic from the side (the paper's), a strip of `rows` image rows about the line
// (every row the analysis reads: the line, its cubic kernel, the silhouette's rows), the line
// horizontal and centred on the axis, `samples` pixels long. Frames: particle_render.hpp's
// splatting of every grain (splat_optical_depth), its brightness law and its sensor
// (brightness_from_tau, quantise_frame): both sheets, as the line of sight crosses them.
//
// Truth: both patterns are Gaussian in azimuth with B = theta^2, so the arc the analysis measures
// on the line's circle has lambda_c = theta rho for grains at horizontal radius rho (a cluster, or
// a ray, of angular width theta about the axis is theta rho wide). Per window the truth is
// lambda_true = theta sqrt(<rho^2>) over the grains whose centres lie within half a pixel of the
// line's height in the window's frames, and the theta_c an estimate is compared with is
// lambda_true / r with r the analysis' own distance of the line from the impact point.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "ejecta/analysis/analysis.hpp"
#include "ejecta/dem/scene.hpp"
#include "ejecta/render/particle_render.hpp"

namespace ejecta {

// The paper's side view, shared by both models.
struct SideView {
  double mm_per_px = 0.8;        // orthographic scale; 0.8: the 128-px line spans |x| / R <= ~0.6
  int width = 400;               // px: the curtain and a background margin on both sides
  int rows = 33;                 // px: the strip about the line (odd; the line is its middle row)
  double line_height_mm = 31.5;  // above the target surface: the particle band's middle
  int samples = 128;             // the line's pixels (and samples): the paper's 128
  int frames_per_window = 5;     // the paper's five 2 ms frames
  double interval_ms = 2.0;
  double background = 200.0;  // counts off the curtain
  double level = 3000.0;      // counts of an opaque curtain above background
  double noise_sigma = 2.0;   // camera noise (counts)
  int bits_used = 12;         // 16-bit frames, 12 bits used
  double min_sigma_px = 0.5;  // particle_render's footprint floor
};

// The camera and frame options of the strip (impact_px below the strip: the surface is out of it).
ParticleRenderOptions side_view_render_options(const SideView& view);

// One line's shot in memory: its frames and times, and the shot.toml the renderer writes for it.
struct GrainShot {
  std::vector<cv::Mat> frames;
  std::vector<double> times_ms;
  double psf_sigma_px = 0.0;  // the grains' footprint, as shot.toml gets it
  std::string shot_toml;
  Shot shot;                              // shot_toml, parsed
  std::vector<double> window_lambda_mm;   // per window: the truth's lambda_c
  std::vector<double> window_rho_mm;      // per window: sqrt(<rho^2>) of the line's grains
  std::vector<double> window_row_grains;  // per window: mean grains in the line's row per frame
};

// What the renderer writes in [[lines]] for grains: their shot noise through the PSF
// (band_noise = "psf", analysis.hpp), as particle_render does for a side view's single line.
inline constexpr const char* kGrainLineKeys = "band_noise = \"psf\"\n";

// The shot.toml the renderer writes for a side view's single line: orthographic camera, radius
// "auto", the paper's line, windows of frames_per_window frames from the first frame, psf_sigma_px
// the grains' footprint (max(a / 2, min_sigma) in px, particle_render's), `extra_analysis` lines
// appended to [analysis] and `line_keys` to [[lines]].
std::string side_view_shot_toml(const SideView& view, double first_ms, double psf_sigma_px,
                                const std::string& extra_analysis = "",
                                const std::string& line_keys = kGrainLineKeys);

struct CoxCurtain {
  double theta_rad = 0.0693;      // the pattern's angular width (B = theta^2, k = m / 2 pi)
  double contrast = 0.4;          // c: the relative RMS modulation of the grains' intensity
  double grains_per_mm = 2200.0;  // mean grains per mm of height over the whole circle
  double grain_radius_mm = 0.3;
  double half_angle_deg = 45.0;   // the cone's
  double radius_mm = 85.0;        // the cone's radius at the line's height, mid-window
  double growth_mm_per_ms = 0.5;  // dR / dt of the cone
  double rise_mm_per_ms = 0.5;    // the grains' rise along the cone (height per ms)
  double half_height_mm = 14.0;   // grains within this height of the line, mid-window
};

// g(phi) of one realisation: unit variance, spectrum exp(-theta^2 k^2), tabulated on `points`
// azimuths over [0, 2 pi) (harmonics m >= 1 with independent normal cosine and sine amplitudes).
std::vector<double> gaussian_ring_field(double theta_rad, std::uint64_t seed, int points = 8192);

// The share of max(0, 1 + c g)'s fluctuation power outside its Gaussian (first-order) term.
double clip_power_fraction(double contrast);

// One window of the Cox curtain centred on t_mid_ms (frames_per_window frames), a realisation of
// its own for `seed`; world points in mm about the impact point.
GrainShot cox_curtain_window(const CoxCurtain& curtain, const SideView& view, double t_mid_ms,
                             std::uint64_t seed);

// The kinematic scene's cluster curtain over `windows` windows whose middle frames are at
// first_mid_ms, first_mid_ms + frames_per_window * interval_ms, ...: the scene as given (its
// clusters; the caller sets correlated_fraction = 0 for the closed-form spectrum) with `seed`.
// Throws InputError when the scene has no clusters.
GrainShot cluster_curtain_frames(const dem::Scene& scene, const SideView& view, double first_mid_ms,
                                 int windows, std::uint64_t seed);

}  // namespace ejecta
