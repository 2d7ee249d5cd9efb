// Rendering particles into camera frames: the
// particles of a snapshot (the DEM's, or LIGGGHTS dumps) seen through the same Camera models the
// analysis uses, so that `ejecta analyse` of the frames can be compared with the particle-based
// theta_c of the same snapshots (particles.hpp).
//
// World frame (docs/method.md 1): origin at the impact point on the target surface, z up, mm. A
// snapshot (SI metres) maps as world = (p - (x_i, y_i, z_0)) * 1000, the axis of particles.hpp.
//
// Splatting. Each grain of radius a (mm) at world point p lands at project_to_image(camera, p)
// with a projected radius a_px = a / mm_per_px (orthographic) or a focal_px / depth (perspective,
// depth along the viewing axis). It adds optical depth Q * pi a_px^2 (its projected area over the
// pixel area, extinction efficiency Q = 1 by default: a grain much larger than the wavelength
// removes the light falling on its cross-section; diffraction is ignored) spread over a Gaussian
// footprint of sigma = max(a_px / 2, min_sigma_px): a / 2 is the RMS extent of the disc along each
// axis, so the footprint keeps the disc's area and second moments; the floor keeps sub-pixel grains
// from aliasing (the footprint is integrated over each pixel's area with erf, so the centroid is
// the projected centre and, with the footprint inside the image, the optical depths sum exactly to
// the projected area / pixel area, renormalised after truncating at 4 sigma). Grains behind a
// perspective camera, or whose footprint misses the image, add nothing (the lost optical depth is
// counted in the result).
//
// Brightness: I = background + level * exposure * phase * (1 - exp(-tau)): the light a grain
// cloud of optical depth tau scatters toward the camera, saturating once it is opaque. `phase` is
// 1 unless a light direction is given, then the Lambertian-sphere phase function
// (sin a + (pi - a) cos a) / pi of the phase angle a between the direction toward the light and the
// direction toward the camera (one number per frame: a distant light, grains far from the camera).
// Then optional Gaussian sensor noise (sigma in counts, seed + frame index), rounding and clipping
// to 8 or 16 bit (bits_used codes).
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "ejecta/analysis/analysis.hpp"
#include "ejecta/analysis/particles.hpp"
#include "ejecta/stages/geometry.hpp"

namespace ejecta {

struct ParticleRenderOptions {
  int width = 400, height = 300;
  Camera camera;                  // principal_px must be set for perspective
  double extinction = 1.0;        // Q
  double min_sigma_px = 0.5;      // footprint floor (px)
  double background = 300.0;      // counts
  double level = 2000.0;          // counts of an opaque curtain above background
  double exposure = 1.0;          // multiplies level
  std::optional<Vec3> light_dir;  // direction toward the light (world); nullopt: phase 1
  double noise_sigma = 0.0;       // Gaussian sensor noise (counts)
  std::uint64_t seed = 7;         // noise of frame i uses seed + i
  int bits = 16;                  // 8 or 16
  int bits_used = 16;             // 16-bit: codes 0 .. 2^bits_used - 1
  double full_scale() const { return bits == 8 ? 255.0 : std::ldexp(1.0, bits_used) - 1.0; }
};

// Throws InputError ("<what>: ...") for an invalid option (size, bits, negative sigma, ...).
void validate(const ParticleRenderOptions& options, const std::string& what = "particle render");

// Optical depth image (CV_64F, height x width) of grains at world points (mm) with radii (mm).
struct OpticalDepth {
  cv::Mat tau;
  double total_area_px = 0.0;  // sum of Q pi a_px^2 over every grain projected in front
  double lost_area_px = 0.0;   // of that, what fell outside the image
  int splatted = 0;            // grains that added something
  int behind = 0;              // grains behind a perspective camera
};
OpticalDepth splat_optical_depth(const std::vector<Vec3>& points_mm,
                                 const std::vector<double>& radii_mm,
                                 const ParticleRenderOptions& options);

// A snapshot in the world frame (mm), about `axis`.
void snapshot_to_world(const Snapshot& snapshot, const ImpactAxis& axis, std::vector<Vec3>& points,
                       std::vector<double>& radii_mm);

// Lambertian-sphere phase factor (1 when no light direction is given).
double phase_factor(const ParticleRenderOptions& options);
// The counts an opaque curtain adds above the background: level * exposure * phase.
double opaque_gain(const ParticleRenderOptions& options);

// Brightness from optical depth, before noise (CV_32F counts), and the stored frame (8U / 16U).
cv::Mat brightness_from_tau(const cv::Mat& tau, const ParticleRenderOptions& options);
cv::Mat quantise_frame(const cv::Mat& counts, const ParticleRenderOptions& options,
                       std::uint64_t frame_index);
// Both steps for one snapshot.
cv::Mat render_particles(const Snapshot& snapshot, const ImpactAxis& axis,
                         const ParticleRenderOptions& options, std::uint64_t frame_index = 0);

// ------------------------------------------------------------------------------------------------
// Scene files (scenes/particles/*.toml): every key, with its type, default and range, is in
// docs/scene-toml.md.
//
// Optical depth. Brightness saturates as 1 - exp(-tau), so where the curtain is thick its
// fluctuations are damped and the image's spectrum is not the grains'. Seen from above the ring's
// annulus holds every grain over the band's heights and is nearly opaque at extinction 1; the
// shot.toml then gives the analysis the law's two levels (profiles of optical depth, profile.hpp
// optical_depth_image) and band_noise = "psf" (analysis.hpp, "Noise through the PSF"). Measured on
// paper_scaled, seeds 1-6, 18 snapshots (tools/paper_fig7 --above [--optical-depth false]):
// brightness and the noise band 14 agreeing (image / particles median 1.25), optical depth and the
// noise band 16 (1.04) but its pattern-free control "ok" at 9 of 18, brightness and "psf" 12
// (1.27), optical depth and "psf" 17 (1.06), control 0 of 18. From the side it is off by default:
// on the drift curtain the side view's band agreed at 6 of 8 snapshots ok on both sides with
// brightness and at 3 of 10 with optical depth (tools/paper_fig7 --drift --images 1
// [--optical-depth true]; the cluster curtain 9 of 13 and 10 of 15): there the line of sight
// crosses both sheets and the rows' noise estimate was built for brightness.
//
// Frame times: t = step * dt_s (or the snapshot's own time). The frames directory always holds a
// times.csv (`file,t_ms`), so uneven snapshot spacing (LIGGGHTS: 0, 10, 20, 30, 40, 60, 80 ms) is
// exact. With frames_per_window = 1, shot.toml's [analysis] window_ms is the smallest gap between
// snapshot times and start_ms half a gap before the first, so every window holds exactly one
// frame, centred in it. With F = frames_per_window > 1 (docs/method.md 5: the paper averages the
// spectra of five 2 ms frames per 10 ms window) the snapshot times must be evenly spaced, at
// interval dt, and come in whole windows (a count divisible by F), else InputError before anything
// is written; window_ms = F dt and start_ms half an interval before the first frame, so window k
// holds frames k F .. k F + F - 1 and is centred on its median frame, the time `ejecta analyse`
// reports it at. truth.json then also holds "windows": per window the particle analysis like for
// like with the image's (analyse_particle_window: the band's P_n averaged over the window's
// snapshots, one fit, as the image's spectra are averaged over its frames), with "snapshots",
// "first_ms", "last_ms" and "median_snapshot" (that snapshot's own analysis, as in "times").
struct ParticleScene {
  std::string name;
  std::vector<std::filesystem::path> sources;
  ParticleAnalysisOptions analysis;  // axis, bed height, band, bins, dt, crater diameter
  double default_radius_mm = 0.7;
  ParticleRenderOptions render;
  std::optional<cv::Point2d> principal_px;  // as given
  double crater_diameter_mm = kSimulationCraterMm;
  double gravity_m_s2 = 9.81;
  std::optional<double> line_height_mm;
  double line_fraction = 0.8;
  int line_samples = 128;
  std::optional<double> shot_radius_mm;  // nullopt: "auto"
  std::optional<int> line_band_px;       // nullopt: "particles" (the band's height in rows)
  int frames_per_window = 1;             // [analysis]; odd
  bool draw_band_only = false;           // [particles] draw = "band"
  std::optional<bool> optical_depth;     // [analysis]; nullopt: true from above, else false
  std::filesystem::path scene_path;
};

// True when the TOML text has a [particles] table (then `ejecta render` renders particles).
bool is_particle_scene(const std::filesystem::path& scene_toml);

// Reads and validates a particle scene: a missing, mistyped or unknown key is an InputError
// naming the file and the key (config.hpp).
ParticleScene load_particle_scene(const std::filesystem::path& scene_toml);
ParticleScene parse_particle_scene(const std::string& toml_text,
                                   const std::filesystem::path& origin);

// The keys parse_particle_scene accepts, dotted as config::Schema::keys() writes them.
std::vector<std::string> particle_scene_keys();

// The analysis line: height above the target surface, its image row, and its pixel ends.
struct ParticleLine {
  double height_mm = 0.0;
  double radius_mm = 0.0;  // R the line's width was chosen from
  LineSpec spec;           // spec.band_px: rows averaged (the [line] band key)
};
ParticleLine choose_line(const ParticleScene& scene, const std::vector<Snapshot>& snapshots,
                         const ImpactAxis& axis);

// The view from above (analysis.hpp "Rings"): a perspective camera with pitch_deg = 90. The
// shot.toml then holds, instead of the one line, one ring per analysis window (one snapshot, or
// the window's frames_per_window), at that window's particle band: seen from above, the band's
// heights are an annulus whose radius grows with the curtain, so each ring sees only its window
// (during_ms = [first, last] frame time). Its annulus comes from the band's grains in the window's
// median snapshot projected into the image: the median image radius r_lo of those in the band's
// lowest tenth of height and r_hi of its highest tenth; the ring is at (r_lo + r_hi) / 2 about
// the impact pixel, band_px the band's full height in rings, |r_hi - r_lo| / 0.9 (the two tenths'
// middles are 0.9 of the band apart), to the nearest odd number ([line] band overrides it);
// height_mm the [line] height (default the band's middle); samples = the particle analysis'
// bins, so both sides have the same harmonics. The noise: band_noise = "psf" (the grains' shot
// noise through their footprints, whitened; its level from the ring's noise band, n = 192 .. 256;
// "Optical depth" above), not the rings' scatter (band_noise = "rows"): the band's azimuthal
// pattern changes over its height (the drift curtain, 40-80 ms: over n = 10 .. 80 the grain
// counts of the band's thirds each hold 0.9-2.1 Poisson floors of pattern, but their coherence
// with each other is -0.24 .. +0.32, 1 for one pattern), so groups of rings differ by pattern and
// their scatter removed it (the rings gave "no_signal" or "unresolved" at all three snapshots of
// seed 1).
bool is_view_from_above(const Camera& camera);

// The grains of a snapshot in the particle analysis' band (band_lo_mm <= z - z_f < band_hi_mm,
// every type), for [particles] draw = "band".
Snapshot band_grains(const Snapshot& snapshot, const ParticleAnalysisOptions& options);

struct ParticleRing {
  double first_ms = 0.0, last_ms = 0.0;  // the frames it sees
  double inner_px = 0.0, outer_px = 0.0;  // r_lo, r_hi
  int grains_inner = 0, grains_outer = 0;  // band grains in the two tenths
  LineSpec spec;                           // ring_px, center_px, ring_height_mm, band_px, ...
};
// InputError naming the scene's key when a window's median snapshot has fewer than 16 band
// grains in either tenth, or its ring leaves the image.
std::vector<ParticleRing> choose_rings(const ParticleScene& scene,
                                       const std::vector<Snapshot>& snapshots,
                                       const std::vector<double>& times_ms, const ImpactAxis& axis);

struct ParticleRenderSummary {
  int frames = 0;
  std::filesystem::path shot_toml, truth_json;
  std::vector<double> times_ms;
  ParticleLine line;                // a side view's line
  std::vector<ParticleRing> rings;  // the view from above
  double seconds_per_frame = 0.0;
};

// Reads the sources, resolves the axis (resolve_axis), renders DIR/frames/f0000.png... with
// DIR/frames/times.csv, writes DIR/shot.toml, then DIR/truth.json (the particle-based analysis of
// every snapshot, curtain_to_json's fields, plus the line; with frames_per_window > 1 also each
// window's). InputError for bad input (a snapshot without time, an unreadable dump, uneven times
// or a partial window with frames_per_window > 1), before anything is written.
// `progress` gets (frames written, frames in all) after each frame.
ParticleRenderSummary render_particle_shot(const ParticleScene& scene,
                                           const std::filesystem::path& dir,
                                           const ProgressCallback& progress = {});

}  // namespace ejecta
