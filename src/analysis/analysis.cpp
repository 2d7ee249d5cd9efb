// The analysis driver: frames -> per-line profiles -> window spectra -> fits -> theta_c.
// About 800 lines on purpose: the one pipeline, from a frame's line to a window's status, reads
// top to bottom in the order it runs; the noise models and the status ladder have files of their
// own (psf_noise_shape.cpp, window_status.cpp).
#include "ejecta/analysis/analysis.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>

#include "ejecta/analysis/enum_names.hpp"
#include "ejecta/analysis/window_status.hpp"
#include "ejecta/core/config.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/core/stats.hpp"
#include "ejecta/core/text.hpp"
#include "frame_reading.hpp"
#include "psf_noise_shape.hpp"

namespace ejecta {
namespace {

// What one frame contributed to one line's window.
enum class FrameUse { Used, Limb, NoSilhouette, BadPixels, Degenerate };

// Running state of one line over the current window.
struct LineWindow {
  SpectrumAverager spectra;
  SpectrumAverager noise;  // a band's noise from its rows (BandNoise::Rows)
  double r_sum = 0.0, radius_sum = 0.0, ds_sum = 0.0, blur_gain_sum = 0.0;
  int frames = 0, used = 0, flat = 0;
  int limb = 0, no_silhouette = 0, bad_pixels = 0, degenerate = 0;
  std::string last_reason;
  std::vector<double> times;
  std::vector<std::vector<double>> frame_power;  // each frame's P_n (Whittle's nu only)
  WindowDiagnostics diagnostics;
  // BandNoise::Psf: the noise's shape through the PSF (psf_noise_shape). A ring's is made at the
  // line's first frame and kept across windows (it depends on the ring's geometry only), or why
  // it cannot be used (then every frame of the line is degenerate, without making it again).
  // A straight line's shape is made again in each window (psf_stale: not yet made in this one).
  std::vector<double> psf_shape;
  std::string psf_unusable;
  bool psf_stale = true;

  void reset() {
    std::vector<double> shape = std::move(psf_shape);
    std::string unusable = std::move(psf_unusable);
    *this = LineWindow{};
    psf_shape = std::move(shape);
    psf_unusable = std::move(unusable);
  }
};

constexpr double kMinPsfTransfer = 1e-3;
// The weighted fit whitens a line by white pixel noise's shape where it is at least this over the
// fit and noise bands (of its value at n = 1).
constexpr double kMinWhiteTransfer = 0.05;

// Whitening divides by the shape: where it passes almost nothing over the fit and noise bands,
// noise and pattern are gone, and the line's frames are refused with the reason (empty when
// usable). Outside those bands (the figures' spectrum only) the shape is floored at 1e-3.
std::string check_psf_shape(std::vector<double>& shape, Band fit, Band noise, double psf_sigma) {
  const int lo = std::max(1, std::min(fit.lo, noise.lo));
  const int hi = std::min(static_cast<int>(shape.size()) - 1, std::max(fit.hi, noise.hi));
  for (int i = lo; i <= hi; ++i) {
    if (!(shape[i] >= kMinPsfTransfer))
      return "band_noise = \"psf\": the PSF of " + format_significant(psf_sigma) + " px passes " +
             format_significant(shape[i]) + " of the noise power at n = " + std::to_string(i) +
             " (needs >= " + format_significant(kMinPsfTransfer) + " over the fit and noise bands)";
  }
  for (double& v : shape) v = std::max(v, kMinPsfTransfer);
  return {};
}

// Whether finish_window takes the PSF's blur off B: a PSF is given and the spectrum was not
// whitened through it (which divides the blur out already).
bool corrects_blur(const AnalysisOptions& opt, const LineSpec& line) {
  return opt.psf_sigma_px > 0.0 && line.band_noise != BandNoise::Psf;
}

// A ring and its band of rings must lie in the image (io checks the rest of a ring's keys).
void check_ring_inside(const Shot& shot, const LineSpec& line, int w, int h) {
  const double outer = *line.ring_px + (line.band_px - 1) / 2.0;
  const cv::Point2d c = line.center_px;
  if (!(c.x - outer >= 0.0 && c.x + outer <= w - 1.0 && c.y - outer >= 0.0 &&
        c.y + outer <= h - 1.0))
    throw InputError(shot.config_path.string() + ": [[lines]] '" + line.name +
                     "' ring_px: the ring" + (line.band_px > 1 ? " band" : "") + " of " +
                     format_significant(outer) + " px about (" + format_significant(c.x) + ", " +
                     format_significant(c.y) + ") leaves the " + std::to_string(w) + "x" +
                     std::to_string(h) + " image");
}

void check_line_inside(const Shot& shot, const LineSpec& line, int w, int h) {
  if (line.is_ring()) return check_ring_inside(shot, line, w, h);
  for (const auto& [label, p] :
       {std::pair{"from_px", line.from_px}, std::pair{"to_px", line.to_px}}) {
    if (!(p.x >= 0.0 && p.x <= w - 1.0 && p.y >= 0.0 && p.y <= h - 1.0)) {
      throw InputError(shot.config_path.string() + ": [[lines]] '" + line.name + "' " + label +
                       " (" + format_significant(p.x) + ", " + format_significant(p.y) +
                       ") is outside the " + std::to_string(w) + "x" + std::to_string(h) +
                       " image");
    }
  }
  if (line.samples < 2)
    throw InputError(shot.config_path.string() + ": [[lines]] '" + line.name +
                     "' samples: need at least 2");
  if (line.from_px == line.to_px)
    throw InputError(shot.config_path.string() + ": [[lines]] '" + line.name +
                     "': from_px equals to_px");
  // A band's rows must lie in the image (its columns depend on the frame: checked per frame).
  const double half = (line.band_px - 1) / 2.0;
  const double top = std::min(line.from_px.y, line.to_px.y) - half;
  const double bottom = std::max(line.from_px.y, line.to_px.y) + half;
  if (line.band_px > 1 && (top < 0.0 || bottom > h - 1.0))
    throw InputError(shot.config_path.string() + ": [[lines]] '" + line.name +
                     "' band_px: " + std::to_string(line.band_px) + " rows span y " +
                     format_significant(top) + " .. " + format_significant(bottom) +
                     ", outside the " + std::to_string(w) + "x" + std::to_string(h) + " image");
}

// The noise power of a band's mean profile from its rows' scatter (analysis.hpp, "Noise from the
// rows"): G = K / 5 contiguous groups, N_n = sum_g m_g P_n(X_g - X) / ((G - 1) K).
std::vector<double> rows_noise_power(const std::vector<std::vector<double>>& rows,
                                     const std::vector<double>& mean,
                                     const SpectrumOptions& spectrum) {
  const int K = static_cast<int>(rows.size()), G = std::max(2, K / 5);
  const std::size_t n = mean.size();
  std::vector<double> noise;
  for (int g = 0; g < G; ++g) {
    const int first = g * K / G, last = (g + 1) * K / G;  // rows [first, last)
    const int m = last - first;
    std::vector<double> dev(n, 0.0);
    for (int r = first; r < last; ++r)
      for (std::size_t j = 0; j < n; ++j) dev[j] += rows[r][j];
    for (std::size_t j = 0; j < n; ++j) dev[j] = dev[j] / m - mean[j];
    const std::vector<double> p = power_spectrum(dev, spectrum);
    if (noise.empty()) noise.assign(p.size(), 0.0);
    for (std::size_t i = 0; i < p.size(); ++i) noise[i] += m * p[i] / ((G - 1.0) * K);
  }
  return noise;
}

// A band's other rows (analysis.hpp): each row's cone (its own silhouette for "auto", from the
// band's straight-line edge fit `band_sil`, else the centre's cone), sampled where it meets the
// centre row's azimuths at the centre's even arc samples, added to the centre's profile, then all K
// averaged. `centre` is the centre row's cone.
FrameUse add_band_rows(const Shot& shot, const Camera& camera, const LineSpec& line,
                       const cv::Mat& signal, const Cone& centre, std::optional<double> centre_axis,
                       const std::vector<Silhouette>& band_sil, const ArcMapping& arc,
                       std::vector<double>& profile, std::vector<double>& noise_power,
                       std::vector<ShapeRow>* shape_rows, std::string& reason) {
  const AnalysisOptions& opt = shot.analysis;
  const int n = static_cast<int>(profile.size());
  std::vector<double> phi(arc.points.size());
  for (std::size_t i = 0; i < phi.size(); ++i) phi[i] = azimuth_rad(arc.points[i]);
  // phi at the centre's evenly spaced arc samples (exact for a horizontal orthographic row, where
  // s = R phi; linear between the dense samples otherwise).
  const std::vector<double> target = resample_even(arc.s, phi, n, Interpolation::Linear);
  const cv::Point2d middle = 0.5 * (line.from_px + line.to_px);
  std::vector<double> sum = profile;
  const int half = line.band_px / 2;
  std::vector<std::vector<double>> rows;  // each row's profile, top to bottom (rows noise only)
  if (line.band_noise == BandNoise::Rows) rows.resize(line.band_px);
  if (line.band_noise == BandNoise::Rows) rows[half] = profile;
  for (int k = -half; k <= half; ++k) {
    if (k == 0) continue;
    const cv::Point2d off(0.0, static_cast<double>(k));
    const std::string row = "band row " + format_significant(middle.y + k);
    Cone cone = centre;
    std::optional<double> axis_px = centre_axis;
    Silhouette sil;
    if (!shot.radius_mm) {
      cone.ref_height_mm = line_reference_height_mm(camera, middle + off);
      sil = band_sil.at(k + half);
      cone.radius_mm = radius_from_silhouette(camera, sil, middle.y + k, cone.ref_height_mm,
                                              cone.half_angle_rad);
      if (!(cone.radius_mm > 0.0)) {
        reason = row + ": silhouette radius is not positive";
        return FrameUse::NoSilhouette;
      }
      axis_px = camera.projection == Projection::Orthographic ? std::optional<double>(sil.axis_px())
                                                              : std::nullopt;
    }
    const AzimuthPositions at = positions_at_azimuths(
        camera, cone, line.from_px + off, line.to_px + off, target, 4 * n, opt.arc, axis_px);
    if (!at.ok()) {
      reason = row + ": " + at.message;
      return at.status == AzimuthPositions::Status::Degenerate ? FrameUse::Degenerate
                                                               : FrameUse::Limb;
    }
    for (const cv::Point2d& p : at.positions) {
      if (!(p.x >= 0.0 && p.x <= signal.cols - 1.0)) {
        reason = row + ": the line's azimuths need x = " + format_significant(p.x) +
                 " px, outside the image";
        return FrameUse::Limb;
      }
      if (!shot.radius_mm && (p.x < sil.left_px || p.x > sil.right_px)) {
        reason = row + ": the line's azimuths reach beyond the silhouette (" +
                 format_significant(sil.left_px) + " .. " + format_significant(sil.right_px) +
                 " px)";
        return FrameUse::Limb;
      }
    }
    if (shape_rows) shape_rows->push_back({at.positions, {}});
    const std::vector<double> values = sample_image(signal, at.positions, opt.profile.sampling);
    for (int j = 0; j < n; ++j) {
      if (!std::isfinite(values[j])) {
        reason = row + ": non-finite pixel values";
        return FrameUse::BadPixels;
      }
      sum[j] += values[j];
    }
    if (line.band_noise == BandNoise::Rows) rows[k + half] = values;
  }
  for (int j = 0; j < n; ++j) profile[j] = sum[j] / line.band_px;
  if (line.band_noise == BandNoise::Rows)
    noise_power = rows_noise_power(rows, profile, opt.spectrum);
  return FrameUse::Used;
}

// Adds one frame's profile (and a band's noise from its rows, if any) to the line's window: its
// spectrum over `period` (n ds: mm for a line, 2 pi rad for a ring), ds, r, R and blur gain.
// With a PSF noise shape (BandNoise::Psf) each P_n is divided by it (whitened) first.
void add_frame(const AnalysisOptions& opt, const std::vector<double>& profile,
               const std::vector<double>& noise_power, double period, double ds, double r_mm,
               double radius_mm, double blur_gain, double t_ms, LineWindow& lw) {
  const int n = static_cast<int>(profile.size());
  double mean = 0.0, var = 0.0;
  for (double v : profile) mean += v;
  mean /= n;
  for (double v : profile) var += (v - mean) * (v - mean);
  var /= n;
  if (var <= 1e-12 * mean * mean) ++lw.flat;

  std::vector<double> power = power_spectrum(profile, opt.spectrum);
  if (!lw.psf_shape.empty())
    for (std::size_t i = 1; i < power.size() && i < lw.psf_shape.size(); ++i)
      power[i] /= lw.psf_shape[i];
  if (opt.fit.method == FitMethod::Whittle) lw.frame_power.push_back(power);
  lw.spectra.add(power, period);
  if (!noise_power.empty()) lw.noise.add(noise_power, period);
  lw.r_sum += r_mm;
  lw.radius_sum += radius_mm;
  lw.ds_sum += ds;
  lw.blur_gain_sum += blur_gain;
  if (opt.keep_diagnostics) {
    lw.diagnostics.profiles.push_back(profile);
    lw.diagnostics.frame_times_ms.push_back(t_ms);
  }
}

// One frame of a ring (analysis.hpp, "Rings"): the centre ring at even azimuths on the cone
// through its rays at the ring's height, a band's other rings at the same azimuths, averaged.
FrameUse process_ring_frame(const Shot& shot, const Camera& camera, const LineSpec& line,
                            const cv::Mat& signal, double t_ms, LineWindow& lw,
                            std::string& reason) {
  const AnalysisOptions& opt = shot.analysis;
  const int n = line.samples;
  const double radius_px = *line.ring_px;
  if (!lw.psf_unusable.empty()) {
    reason = lw.psf_unusable;
    return FrameUse::Degenerate;
  }
  const auto cone = ring_cone(camera, line.center_px, radius_px, line.ring_height_mm,
                              opt.half_angle_deg * M_PI / 180.0);
  if (!cone) {
    reason = "the ring's rays do not reach the height " + format_significant(line.ring_height_mm) +
             " mm";
    return FrameUse::Degenerate;
  }
  const RingMapping centre = map_ring(camera, *cone, line.center_px, radius_px, {}, n, 4 * n);
  if (!centre.ok()) {
    reason = centre.message;
    return centre.status == RingMapping::Status::Missed ? FrameUse::Limb : FrameUse::Degenerate;
  }
  const int half = line.band_px / 2;
  std::vector<std::vector<double>> rows;  // each ring's samples, inner to outer (rows noise only)
  std::vector<ShapeRow> positions;        // each ring's (PSF noise shape only)
  const bool psf_noise = line.band_noise == BandNoise::Psf && lw.psf_shape.empty();
  std::vector<double> sum(n, 0.0);
  for (int k = -half; k <= half; ++k) {
    const RingMapping ring =
        k == 0 ? centre
               : map_ring(camera, *cone, line.center_px, radius_px + k, centre.azimuths, n, 4 * n);
    if (!ring.ok()) {
      reason = "band ring " + format_significant(radius_px + k) + " px: " + ring.message;
      return ring.status == RingMapping::Status::Missed ? FrameUse::Limb : FrameUse::Degenerate;
    }
    if (psf_noise) positions.push_back({ring.positions, {}});
    const std::vector<double> values = sample_image(signal, ring.positions, opt.profile.sampling);
    for (int j = 0; j < n; ++j) {
      if (!std::isfinite(values[j])) {
        reason = "non-finite pixel values on the ring";
        return FrameUse::BadPixels;
      }
      sum[j] += values[j];
    }
    if (line.band_noise == BandNoise::Rows) rows.push_back(values);
  }
  std::vector<double> profile(n);
  for (int j = 0; j < n; ++j) profile[j] = sum[j] / line.band_px;
  std::vector<double> noise_power;
  if (line.band_noise == BandNoise::Rows)
    noise_power = rows_noise_power(rows, profile, opt.spectrum);
  if (psf_noise) {
    std::vector<double> shape =
        ring_psf_noise_shape(positions, line.center_px, opt.psf_sigma_px, opt);
    lw.psf_unusable =
        check_psf_shape(shape, line.fit_band.value_or(kRingFitBand),
                        line.noise_band.value_or(ring_noise_band(n)), opt.psf_sigma_px);
    if (!lw.psf_unusable.empty()) {
      reason = lw.psf_unusable;
      return FrameUse::Degenerate;
    }
    lw.psf_shape = std::move(shape);
  }
  const double blur =
      corrects_blur(opt, line) ? ring_blur_gain(camera, *cone, centre.positions) : 0.0;
  add_frame(opt, profile, noise_power, 2.0 * M_PI, 2.0 * M_PI / n, centre.mean_r_mm,
            centre.mean_radius_mm, blur, t_ms, lw);
  return FrameUse::Used;
}

// Processes one frame for one line; returns how it was used. Silhouettes come from `grey`, the
// profiles from `signal` (grey itself, or its optical depth: AnalysisOptions::optical_depth).
FrameUse process_frame(const Shot& shot, const Camera& camera, const LineSpec& line,
                       const cv::Mat& grey, const cv::Mat& signal, double t_ms, LineWindow& lw,
                       std::string& reason) {
  if (line.is_ring()) return process_ring_frame(shot, camera, line, signal, t_ms, lw, reason);
  const AnalysisOptions& opt = shot.analysis;
  const double alpha = opt.half_angle_deg * M_PI / 180.0;
  const auto samples = line_samples(line.from_px, line.to_px, line.samples);
  const cv::Point2d middle = 0.5 * (line.from_px + line.to_px);
  const double h_ref = line_reference_height_mm(camera, middle);

  Cone cone;
  cone.half_angle_rad = alpha;
  cone.ref_height_mm = h_ref;
  std::optional<double> axis_px;
  Silhouette sil;
  std::vector<Silhouette> band_sil;  // a band's rows, top to bottom (auto radius)
  if (shot.radius_mm) {
    cone.radius_mm = *shot.radius_mm;
  } else {
    if (line.band_px > 1) {
      // A band: every row's silhouette, the edges fitted as straight lines over the band.
      std::vector<double> rows;
      for (int k = -line.band_px / 2; k <= line.band_px / 2; ++k) rows.push_back(middle.y + k);
      band_sil = measure_band_silhouettes(grey, rows, opt.silhouette);
      sil = band_sil[line.band_px / 2];
    } else {
      sil = measure_silhouette(grey, middle.y, opt.silhouette);
    }
    if (!sil.found) {
      reason = sil.message;
      return FrameUse::NoSilhouette;
    }
    cone.radius_mm = radius_from_silhouette(camera, sil, middle.y, h_ref, alpha);
    if (camera.projection == Projection::Orthographic) axis_px = sil.axis_px();
    if (!(cone.radius_mm > 0.0)) {
      reason = "silhouette radius is not positive";
      return FrameUse::NoSilhouette;
    }
  }

  ArcMapping arc = map_to_arc(camera, cone, samples, opt.arc, axis_px);
  if (!arc.ok()) {
    reason = arc.message;
    return arc.status == ArcMapping::Status::Limb ? FrameUse::Limb : FrameUse::Degenerate;
  }
  // Outside the silhouette is beyond the curtain (docs/method.md 3).
  if (!shot.radius_mm) {
    const double lo = std::min(line.from_px.x, line.to_px.x),
                 hi = std::max(line.from_px.x, line.to_px.x);
    if (lo < sil.left_px || hi > sil.right_px) {
      reason = "the line reaches beyond the silhouette (" + format_significant(sil.left_px) +
               " .. " + format_significant(sil.right_px) + " px)";
      return FrameUse::Limb;
    }
  }

  std::vector<double> values = sample_image(signal, samples, opt.profile.sampling);
  for (double v : values) {
    if (!std::isfinite(v)) {
      reason = "non-finite pixel values on the line";
      return FrameUse::BadPixels;
    }
  }
  std::vector<double> s = arc.s;
  if (!opt.arc_correction) {
    // Pixels taken as evenly spaced: the projected length of the line, not the arc.
    const double chord = cv::norm(arc.points.back() - arc.points.front());
    for (std::size_t j = 0; j < s.size(); ++j) s[j] = chord * j / (s.size() - 1);
  }
  const int n = line.samples;
  std::vector<double> noise_power;  // a band's noise from its rows, when asked
  std::vector<double> profile = resample_even(s, values, n, opt.profile.resampling);
  const double ds = (s.back() - s.front()) / (n - 1);
  // The PSF noise shape of a straight line: once per window, from its first usable frame (the
  // arc mapping, hence the resampling, follows the curtain's radius). The weighted fit on the
  // noise band's level whitens by white pixel noise's shape (sigma 0; analysis.hpp "The fit").
  const bool psf_noise = line.band_noise == BandNoise::Psf && lw.psf_stale;
  const bool white_noise = line.band_noise == BandNoise::NoiseBand &&
                           opt.fit.method == FitMethod::Weighted && lw.psf_stale;
  std::vector<ShapeRow> shape_rows;
  if (psf_noise || white_noise) shape_rows.push_back({samples, s});
  if (line.band_px > 1) {
    const FrameUse band =
        add_band_rows(shot, camera, line, signal, cone, axis_px, band_sil, arc, profile,
                      noise_power, psf_noise || white_noise ? &shape_rows : nullptr, reason);
    if (band != FrameUse::Used) return band;
  }
  if (white_noise) {
    // Only where the sampling passes the pixels' noise over both bands: a line sampled more
    // densely than its pixels holds nothing but interpolation above their Nyquist, and its
    // spectrum is left as it is (the noise band's flat level, as the paper takes it).
    std::vector<double> shape = line_psf_noise_shape(shape_rows, n, 0.0, opt);
    const Band fb = opt.fit_band, nb = opt.noise_band;
    bool passes = shape.size() > 1;
    for (int i = std::max(1, std::min(fb.lo, nb.lo));
         i <= std::min(static_cast<int>(shape.size()) - 1, std::max(fb.hi, nb.hi)); ++i)
      passes = passes && shape[i] >= kMinWhiteTransfer;
    if (passes)
      lw.psf_shape = std::move(shape);
    else
      lw.psf_shape.clear();
    lw.psf_stale = false;
  }
  if (psf_noise) {
    std::vector<double> shape = line_psf_noise_shape(shape_rows, n, opt.psf_sigma_px, opt);
    const std::string unusable =
        check_psf_shape(shape, opt.fit_band, opt.noise_band, opt.psf_sigma_px);
    if (!unusable.empty()) {
      reason = unusable;
      return FrameUse::Degenerate;
    }
    lw.psf_shape = std::move(shape);
    lw.psf_stale = false;
  }

  add_frame(opt, profile, noise_power, n * ds, ds, arc.mean_r_mm, cone.radius_mm,
            corrects_blur(opt, line) ? arc_blur_gain(camera, cone, samples, axis_px) : 0.0, t_ms,
            lw);
  if (opt.keep_diagnostics) {
    if (!shot.radius_mm) {
      lw.diagnostics.silhouette_left_px.push_back(sil.left_px);
      lw.diagnostics.silhouette_right_px.push_back(sil.right_px);
    }
  }
  return FrameUse::Used;
}

// Replaces the noise band's flat level by the rows' noise spectrum, smoothed over +-4 harmonics.
void subtract_row_noise(const std::vector<double>& power, const std::vector<double>& noise,
                        Band noise_band, NoiseSubtracted& out) {
  const int m = static_cast<int>(std::min(power.size(), noise.size()));
  constexpr int kHalf = 4;
  std::vector<double> smooth(m, 0.0);
  for (int i = 0; i < m; ++i) {
    double sum = 0.0;
    int count = 0;
    for (int j = std::max(1, i - kHalf); j <= std::min(m - 1, i + kHalf);
         ++j) {  // n = 0 is the mean
      sum += noise[j];
      ++count;
    }
    smooth[i] = count ? sum / count : noise[i];
  }
  for (int i = 0; i < m; ++i) out.power[i] = power[i] - smooth[i];
  const int lo = std::max(0, noise_band.lo), hi = std::min(m - 1, noise_band.hi);
  double level = 0.0, mean = 0.0, var = 0.0;
  int count = 0;
  for (int i = lo; i <= hi; ++i, ++count) {
    level += smooth[i];
    mean += out.power[i];
  }
  if (count > 0) {
    level /= count;
    mean /= count;
    for (int i = lo; i <= hi; ++i) var += (out.power[i] - mean) * (out.power[i] - mean);
    out.noise_level = level;
    out.noise_sigma = count > 1 ? std::sqrt(var / (count - 1)) : 0.0;
  }
}

// The Whittle fit of a window (analysis.hpp): raw mean power, N_n = what the noise subtraction
// removed, nu_n from the frames' spectra about the nu = 1 fit. `no_signal` receives why when the
// window shows no pattern (empty otherwise); the fit's status says the rest; `noise_averages`
// receives F_N.
constexpr double kWhittleSigma = 5.0;  // docs/method.md 5's 5 sigma, as sqrt(LR)

GaussianFit whittle_window_fit(const LineWindow& lw, const NoiseSubtracted& spectrum,
                               const AnalysisOptions& opt, std::string& no_signal,
                               double& noise_averages) {
  const std::vector<double> raw = lw.spectra.mean_power();
  std::vector<double> noise(raw.size(), 0.0);
  for (std::size_t i = 0; i < raw.size() && i < spectrum.power.size(); ++i)
    noise[i] = std::max(0.0, raw[i] - spectrum.power[i]);
  const BandData band = band_data(spectrum.k, raw, opt.fit_band);
  const BandData band_noise = band_data(spectrum.k, noise, opt.fit_band);
  GaussianFit fit = fit_gaussian_whittle(band.k, band.power, band_noise.power, 1.0, opt.fit);
  if (fit.status == FitStatus::TooFewPoints) {
    no_signal = "fewer than two fit-band harmonics above the noise (" + fit.message + ")";
    return fit;
  }
  if (fit.status != FitStatus::Ok && fit.status != FitStatus::RankDeficient) return fit;
  // nu_n: the frames share one realization of the pattern (analysis.hpp); the noise's effective
  // number of draws F_N from the frames' spectra about the model over the noise band.
  const BandData noise_raw = band_data(spectrum.k, raw, opt.noise_band);
  const BandData noise_noise = band_data(spectrum.k, noise, opt.noise_band);
  const int noise_lo = std::max(opt.noise_band.lo, 0);
  std::vector<double> model(noise_raw.k.size());
  for (std::size_t i = 0; i < model.size(); ++i)
    model[i] = noise_noise.power[i] + fit.A * std::exp(-fit.B * noise_raw.k[i] * noise_raw.k[i]);
  std::vector<std::vector<double>> frames;
  for (const auto& p : lw.frame_power) {
    std::vector<double> b;
    for (std::size_t i = 0; i < model.size() && noise_lo + i < p.size(); ++i)
      b.push_back(p[noise_lo + i]);
    frames.push_back(std::move(b));
  }
  noise_averages = effective_averages(frames, model);
  fit = refit_whittle_shared_pattern(band.k, band.power, band_noise.power, fit, noise_averages,
                                     opt.fit);
  const double mean_nu = fit.averages;
  if (!fit.likelihood_ratio) {
    no_signal = "the noise level is 0 at some fit-band harmonic: no test against the noise";
  } else if (!(std::sqrt(*fit.likelihood_ratio) >= kWhittleSigma)) {
    no_signal = "the Whittle likelihood ratio against the noise alone is " +
                format_significant(std::sqrt(*fit.likelihood_ratio)) + " sigma (needs " +
                format_significant(kWhittleSigma) + ", mean averages " +
                format_significant(mean_nu) + ")";
  }
  return fit;
}

// The status of a window with too few usable frames: what refused them, when that was one thing
// only (bad pixels, or a geometry without a usable mapping); "limb" otherwise.
std::string unusable_status(const LineWindow& lw) {
  const bool limb = lw.limb > 0 || lw.no_silhouette > 0;
  if (lw.bad_pixels > 0 && !limb) return "bad_pixels";
  if (lw.degenerate > 0 && !limb && lw.bad_pixels == 0) return "degenerate";
  return "limb";
}

// The fit of a window's spectrum by a method other than Whittle's: the weighted fit on the raw
// power and what the noise subtraction removed (fit.hpp, fit_gaussian_weighted), or least
// squares (and its robust and log-linear variants) on the noise-subtracted power.
GaussianFit line_window_fit(const LineWindow& lw, const NoiseSubtracted& spectrum,
                            const AnalysisOptions& opt) {
  if (opt.fit.method != FitMethod::Weighted) {
    const BandData band = band_data(spectrum.k, spectrum.power, opt.fit_band);
    return fit_gaussian(band.k, band.power, opt.fit);
  }
  const std::vector<double> raw = lw.spectra.mean_power();
  std::vector<double> noise(raw.size(), 0.0);
  for (std::size_t i = 0; i < raw.size() && i < spectrum.power.size(); ++i)
    noise[i] = std::max(0.0, raw[i] - spectrum.power[i]);
  BandData band_raw = band_data(spectrum.k, raw, opt.fit_band);
  BandData band_noise = band_data(spectrum.k, noise, opt.fit_band);
  if (opt.fit.fit_noise_level) {
    // The noise band's harmonics fix the noise level's factor with the fit band's.
    const BandData extra_raw = band_data(spectrum.k, raw, opt.noise_band);
    const BandData extra_noise = band_data(spectrum.k, noise, opt.noise_band);
    band_raw.k.insert(band_raw.k.end(), extra_raw.k.begin(), extra_raw.k.end());
    band_raw.power.insert(band_raw.power.end(), extra_raw.power.begin(), extra_raw.power.end());
    band_noise.power.insert(band_noise.power.end(), extra_noise.power.begin(),
                            extra_noise.power.end());
  }
  return fit_gaussian_weighted(band_raw.k, band_raw.power, band_noise.power, opt.fit);
}

// The analysis options of one line: a ring fits and subtracts noise over its own bands.
AnalysisOptions options_for(const AnalysisOptions& analysis, const LineSpec& line) {
  AnalysisOptions opt = analysis;
  if (line.is_ring()) {
    opt.fit_band = line.fit_band.value_or(kRingFitBand);
    opt.noise_band = line.noise_band.value_or(ring_noise_band(line.samples));
  }
  return opt;
}

WindowResult finish_window(const Shot& shot, const LineSpec& line, LineWindow& lw, double tau_ms) {
  const AnalysisOptions opt = options_for(shot.analysis, line);
  const bool ring = line.is_ring();
  const char* unit = ring ? " rad" : " mm";
  WindowResult w;
  w.frames = lw.frames;
  w.frames_used = lw.used;
  w.t_ms = median(lw.times);
  w.t_over_tau = tau_ms > 0.0 ? w.t_ms / tau_ms : 0.0;
  StatusLadder ladder;
  auto finish = [&] {
    w.status = ladder.status();
    w.message = ladder.message();
    return w;
  };
  if (!ladder.data(lw.used > 0 && 2 * lw.used >= lw.frames, unusable_status(lw),
                   std::to_string(lw.frames - lw.used) + " of " + std::to_string(lw.frames) +
                       " frames unusable: " + lw.last_reason))
    return finish();
  const double r = lw.r_sum / lw.used;
  const double ds = lw.ds_sum / lw.used;
  w.r_mm = r;
  w.radius_mm = lw.radius_sum / lw.used;

  NoiseSubtracted spectrum =
      subtract_noise(lw.spectra.mean_power(), lw.spectra.mean_period(), opt.noise_band);
  if (!lw.noise.empty())
    subtract_row_noise(lw.spectra.mean_power(), lw.noise.mean_power(), opt.noise_band, spectrum);
  if (opt.keep_diagnostics) {
    lw.diagnostics.spectrum = spectrum;
    lw.diagnostics.ds_mm = ds;
    w.diagnostics = std::move(lw.diagnostics);
  }
  if (!ladder.varies(lw.flat != lw.used, "the profile has no variation")) return finish();
  GaussianFit fit;
  if (opt.fit.method == FitMethod::Whittle) {
    std::string why;
    double noise_averages = 0.0;
    fit = whittle_window_fit(lw, spectrum, opt, why, noise_averages);
    if (fit.likelihood_ratio) w.significance = std::sqrt(*fit.likelihood_ratio);
    if (fit.averages > 0.0) w.averages = fit.averages;
    if (noise_averages > 0.0) w.noise_averages = noise_averages;
    if (!ladder.significant(why.empty(), why)) return finish();
  } else {
    if (!ladder.significant(fit_band_significant(spectrum, opt.fit_band),
                            "the fit band's power is not significant above the noise band"))
      return finish();
    fit = line_window_fit(lw, spectrum, opt);
  }
  if (!ladder.fit(fit)) return finish();
  w.A = fit.A;
  w.B_mm2 = fit.B;
  w.B_err_mm2 = fit.sigma_B;

  // Blur adds 4 pi^2 sigma_psf^2 to B (docs/method.md 5), sigma_psf in mm of arc on the curtain:
  // the image-plane PSF mapped through the local geometry in both image directions (arc_blur_gain).
  double b = fit.B;
  if (corrects_blur(opt, line)) {
    const double sigma2_mm = opt.psf_sigma_px * opt.psf_sigma_px * lw.blur_gain_sum / lw.used;
    b -= 4.0 * M_PI * M_PI * sigma2_mm;
  }
  if (!ladder.resolved(b > 0.0, "the blur correction exceeds the fitted B")) return finish();
  const double lambda = std::sqrt(b);
  if (!ladder.resolved(lambda, {.min = 2.0 * ds,
                                .max = spectrum.period,
                                .unit = unit,
                                .max_name = ring ? "the circle" : "the line"}))
    return finish();
  w.status = ladder.status();
  const double sigma_lambda = fit.sigma_B / (2.0 * lambda);
  if (ring) {
    // k in rad^-1: sqrt(B) is the azimuthal angle itself; lengths on the circle of radius R.
    const double R = *w.radius_mm;
    w.theta_rad = lambda;
    w.theta_err_rad = sigma_lambda;
    w.lambda_mm = lambda * R;
    w.lambda_err_mm = sigma_lambda * R;
    w.B_rad2 = fit.B;
    w.B_err_rad2 = fit.sigma_B;
    w.B_mm2 = fit.B * R * R;
    w.B_err_mm2 = fit.sigma_B * R * R;
    return w;
  }
  w.lambda_mm = lambda;
  w.lambda_err_mm = sigma_lambda;
  if (r > 0.0) {
    w.theta_rad = lambda / r;
    w.theta_err_rad = sigma_lambda / r;
  }
  return w;
}

}  // namespace

// The name table is a literal, so data() ends with the name.
const char* to_string(BandNoise b) {
  return config::name_of(kBandNoiseNames, b).data();
}

double crater_time_ms(double crater_diameter_mm, double gravity_m_s2) {
  if (!(crater_diameter_mm > 0.0) || !(gravity_m_s2 > 0.0)) return 0.0;
  return 1000.0 * std::sqrt(crater_diameter_mm * 1e-3 / gravity_m_s2);
}

AnalysisResult analyse_shot(const Shot& shot, FrameSource& frames, const ProgressCallback& progress,
                            const ReadOptions& reading) {
  const FrameInfo& info = frames.info();
  const std::string src = shot.source.string();
  if (info.frames == 0) throw InputError(src + ": no frames");
  const std::size_t first = shot.range.first_index;
  const std::size_t last =
      std::min(shot.range.last_index.value_or(info.frames - 1), info.frames - 1);
  const std::size_t stride = std::max<std::size_t>(1, shot.range.stride);
  if (first >= info.frames)
    throw InputError(shot.config_path.string() +
                     ": [frames] first_index: " + std::to_string(first) +
                     " is past the last frame (" + std::to_string(info.frames - 1) + ")");
  if (last < first)
    throw InputError(shot.config_path.string() + ": [frames] last_index: before first_index");
  for (const auto& line : shot.lines) check_line_inside(shot, line, info.width, info.height);

  Camera camera = shot.camera;
  if (camera.projection == Projection::Perspective)
    camera.principal_px =
        shot.principal_px.value_or(cv::Point2d((info.width - 1) / 2.0, (info.height - 1) / 2.0));

  // Frame times: a times.csv beside directory frames; else first_ms + i interval_ms (shot.toml,
  // or the camera's own records for .cine).
  const bool per_frame_times = info.format != "cine" && frames.frame_time_ms(0).has_value();
  double interval = 0.0, first_ms = 0.0;
  if (!per_frame_times) {
    if (shot.interval_ms)
      interval = *shot.interval_ms;
    else if (info.frame_rate_hz && *info.frame_rate_hz > 0.0)
      interval = 1000.0 / *info.frame_rate_hz;
    else
      throw InputError(shot.config_path.string() + ": [frames] interval_ms: missing, and " + src +
                       " does not record a frame rate");
    if (shot.first_ms)
      first_ms = *shot.first_ms;
    else if (auto t0 = frames.frame_time_ms(0))
      first_ms = *t0;
    else if (info.trigger_ms)
      first_ms = *info.trigger_ms;
    else
      throw InputError(shot.config_path.string() + ": [frames] first_ms: missing, and " + src +
                       " does not record frame times");
  }
  auto time_of = [&](std::size_t i) {
    if (per_frame_times) {
      auto t = frames.frame_time_ms(i);
      if (!t) throw InputError(frames.frame_name(i) + ": no time for this frame");
      return *t;
    }
    return first_ms + static_cast<double>(i) * interval;
  };

  AnalysisResult result;
  result.shot = shot.name;
  result.tau_ms = crater_time_ms(shot.crater_diameter_mm, shot.gravity_m_s2);
  result.interval_ms = interval;
  result.first_ms = per_frame_times ? time_of(first) : first_ms + first * interval;
  for (const auto& line : shot.lines) result.lines.push_back({line.name, line, {}});

  const double window_ms = shot.analysis.window_ms;
  const double start = shot.analysis.start_ms.value_or(time_of(first));
  std::vector<LineWindow> state(shot.lines.size());
  long current_window = -1;
  auto flush = [&]() {
    if (current_window < 0) return;
    for (std::size_t l = 0; l < shot.lines.size(); ++l) {
      if (state[l].frames > 0)
        result.lines[l].windows.push_back(
            finish_window(shot, shot.lines[l], state[l], result.tau_ms));
      state[l].reset();
    }
  };

  const std::size_t total = (last - first) / stride + 1;
  // Each frame's time, and the frames read: those from the start of the first window on.
  auto before_start = [&](double t) { return (t - start) / window_ms < -1e-9; };
  std::vector<double> times;
  std::vector<std::size_t> wanted;
  for (std::size_t i = first; i <= last; i += stride) {
    times.push_back(time_of(i));
    if (!before_start(times.back())) wanted.push_back(i);
  }
  const int rows = rows_the_lines_reach(shot, info.height);
  const RowsDecoded rows_decoded(frames, rows);
  FramesAhead ahead(frames, wanted, reading.threads, [rows](const cv::Mat& frame) {
    cv::Mat grey = to_grey(frame);
    if (rows < grey.rows) {
      if (grey.data == frame.data) grey = grey.clone();
      grey.rowRange(rows, grey.rows).setTo(std::nanf(""));
    }
    return grey;
  });
  std::size_t done = 0;
  for (std::size_t i = first; i <= last; i += stride) {
    const double t = times[done++];
    if (before_start(t)) {
      if (progress) progress(done, total);
      continue;
    }
    const long window = static_cast<long>(std::floor((t - start) / window_ms + 1e-9));
    if (window != current_window) {
      if (window < current_window)
        throw InputError(frames.frame_name(i) + ": frame times go backwards (" +
                         format_significant(t) + " ms)");
      flush();
      current_window = window;
    }
    const cv::Mat grey = ahead.next();
    const cv::Mat signal = shot.analysis.optical_depth
                               ? optical_depth_image(grey, shot.analysis.optical_depth->background,
                                                     shot.analysis.optical_depth->opaque)
                               : grey;
    for (std::size_t l = 0; l < shot.lines.size(); ++l) {
      if (!shot.lines[l].sees(t)) continue;
      LineWindow& lw = state[l];
      ++lw.frames;
      lw.times.push_back(t);
      std::string reason;
      switch (process_frame(shot, camera, shot.lines[l], grey, signal, t, lw, reason)) {
        case FrameUse::Used:
          ++lw.used;
          break;
        case FrameUse::Limb:
          ++lw.limb;
          break;
        case FrameUse::NoSilhouette:
          ++lw.no_silhouette;
          break;
        case FrameUse::BadPixels:
          ++lw.bad_pixels;
          break;
        case FrameUse::Degenerate:
          ++lw.degenerate;
          break;
      }
      if (!reason.empty()) lw.last_reason = frames.frame_name(i) + ": " + reason;
    }
    ++result.frames_read;
    if (progress) progress(done, total);
  }
  flush();
  return result;
}

AnalysisResult analyse_shot(const Shot& shot, const ProgressCallback& progress,
                            const ReadOptions& reading) {
  auto frames = open_frames(shot.source);
  return analyse_shot(shot, *frames, progress, reading);
}

}  // namespace ejecta
