// The particle-based theta_c of snapshots (docs/method.md section 12), the crater in the bed and
// curtain.json; see particles.hpp. The dump reader is particle_dump.cpp.
#include "ejecta/analysis/particles.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numbers>
#include <numeric>
#include <sstream>

#include <nlohmann/json.hpp>

#include "ejecta/analysis/analysis.hpp"
#include "ejecta/analysis/window_status.hpp"
#include "ejecta/core/atomic_file.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/core/json_values.hpp"
#include "ejecta/core/stats.hpp"
#include "ejecta/core/text.hpp"

namespace ejecta {

namespace fs = std::filesystem;

// ---------------------------------------------------------------------------------------------
// The analysis.

namespace {

constexpr double kPi = std::numbers::pi;
// Band edges are decided to 1 nm (in mm): dumps print 10 um at best, so this only absorbs the
// binary rounding of (z - z_f) * 1000 for a grain printed exactly on an edge.
constexpr double kEdgeMm = 1e-6;

// tau = sqrt(D_c / g), through the image analysis's own formula (analysis.hpp).
double tau_ms(const ParticleAnalysisOptions& o) {
  return crater_time_ms(o.crater_diameter_mm.value_or(kSimulationCraterMm), o.gravity_m_s2);
}

// sinc^2 of half a box at harmonic n: the boxes' own smoothing of the density (transfer
// function of a box of width 2 pi / bins is sin(pi n / bins) / (pi n / bins)).
double box_transfer2(int n, int bins) {
  const double u = kPi * n / bins;
  if (u == 0.0) return 1.0;
  const double s = std::sin(u) / u;
  return s * s;
}

struct MeanError {
  std::optional<double> mean, error;
};

// Mean and its standard error (sample standard deviation / sqrt(n); none for n < 2).
MeanError mean_error(const std::vector<double>& v) {
  MeanError out;
  if (v.empty()) return out;
  const double n = static_cast<double>(v.size());
  const double mean = std::accumulate(v.begin(), v.end(), 0.0) / n;
  out.mean = mean;
  if (v.size() >= 2) {
    double ss = 0.0;
    for (double x : v) ss += (x - mean) * (x - mean);
    out.error = std::sqrt(ss / (n - 1.0) / n);
  }
  return out;
}

bool finite(double v) {
  return std::isfinite(v);
}

}  // namespace

void validate(const ParticleAnalysisOptions& o, const std::string& what) {
  auto bad = [&](const std::string& m) { throw InputError(what + ": " + m); };
  if (o.bins < 4 || o.bins % 2)
    bad("bins must be an even number >= 4, got " + std::to_string(o.bins));
  if (!finite(o.band_lo_mm) || !finite(o.band_hi_mm) || !(o.band_lo_mm < o.band_hi_mm)) {
    bad("the band must be LO,HI (mm above the box floor) with LO < HI");
  }
  if (o.fit_band.lo < 1 || o.fit_band.hi >= o.bins / 2 || o.fit_band.count() < 3) {
    bad("the fit band must hold at least 3 indices within 1 .. bins/2 - 1 = " +
        std::to_string(o.bins / 2 - 1) + ", got " + std::to_string(o.fit_band.lo) + ".." +
        std::to_string(o.fit_band.hi));
  }
  if (o.axis_mm && (!finite((*o.axis_mm)[0]) || !finite((*o.axis_mm)[1])))
    bad("the axis must be finite");
  if (o.bed_height_mm && !finite(*o.bed_height_mm)) bad("the bed height must be finite");
  if (!(o.projectile_radius_mm > 0.0) || !finite(o.projectile_radius_mm)) {
    bad("the projectile radius must be > 0");
  }
  if (!(o.significance_sigma >= 0.0) || !finite(o.significance_sigma)) {
    bad("the significance threshold must be >= 0");
  }
  if (o.fit.method == FitMethod::Whittle && o.subtract_poisson_floor)
    bad("the Whittle fit models the Poisson floor itself: do not also subtract it");
  if (o.dt_s && (!(*o.dt_s > 0.0) || !finite(*o.dt_s))) bad("dt must be > 0 s");
  if (o.crater_diameter_mm && (!(*o.crater_diameter_mm > 0.0) || !finite(*o.crater_diameter_mm))) {
    bad("the crater diameter must be > 0 mm");
  }
  if (!(o.gravity_m_s2 > 0.0) || !finite(o.gravity_m_s2)) bad("gravity must be > 0");
  if (o.poisson_null_trials < 0)
    bad("Poisson trials must be >= 0, got " + std::to_string(o.poisson_null_trials));
}

std::optional<double> bed_surface_z(const Snapshot& s, double x_i, double y_i,
                                    const ParticleAnalysisOptions& o) {
  const double r = o.projectile_radius_mm * 1e-3;
  std::optional<double> top;
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (s.type[i] != o.bed_type) continue;
    const double dx = s.x[i] - x_i, dy = s.y[i] - y_i;
    if (dx * dx + dy * dy > r * r) continue;
    if (!top || s.z[i] > *top) top = s.z[i];
  }
  return top;
}

ImpactAxis resolve_axis(std::span<const Snapshot> snapshots, const ParticleAnalysisOptions& o,
                        std::string* how) {
  if (snapshots.empty()) throw InputError("particles: no snapshot given");
  // The reference: the snapshot with the smallest step (the first such in input order).
  const Snapshot* ref = &snapshots[0];
  for (const auto& s : snapshots) {
    if (s.step < ref->step) ref = &s;
  }
  ImpactAxis axis;
  std::ostringstream note;
  if (o.axis_mm) {
    axis.x = (*o.axis_mm)[0] * 1e-3;
    axis.y = (*o.axis_mm)[1] * 1e-3;
    note << "axis given";
  } else {
    axis.x = 0.5 * (ref->box_lo[0] + ref->box_hi[0]);
    axis.y = 0.5 * (ref->box_lo[1] + ref->box_hi[1]);
    note << "axis: box centre of " << ref->source << " (step " << ref->step << ")";
  }
  if (o.bed_height_mm) {
    axis.z0 = *o.bed_height_mm * 1e-3;
    note << "; bed height given";
  } else {
    if (ref->step != 0) {
      throw InputError(ref->source + ": no step-0 snapshot among the inputs (earliest step " +
                       std::to_string(ref->step) +
                       "): give the bed height at the impact point (--bed-height-mm)");
    }
    const auto top = bed_surface_z(*ref, axis.x, axis.y, o);
    if (!top) {
      throw InputError(ref->source + ": no bed grain (type " + std::to_string(o.bed_type) +
                       ") within " + std::to_string(o.projectile_radius_mm) +
                       " mm of the axis at step 0: give --bed-height-mm");
    }
    axis.z0 = *top;
    note << "; bed height: highest type-" << o.bed_type << " centre within "
         << o.projectile_radius_mm << " mm of the axis in " << ref->source << " (step 0)";
  }
  if (how) *how = note.str();
  return axis;
}

namespace {

// The band's grains (header comment): their boxes' counts and their velocities.
struct BandSample {
  std::vector<int> counts;
  std::vector<double> va_abs, va, vr;
  int grains() const { return static_cast<int>(vr.size()); }
  // Pools `other` into this sample (a window's snapshots): counts added, velocities appended.
  void pool(const BandSample& other) {
    if (counts.empty()) counts.assign(other.counts.size(), 0);
    for (std::size_t j = 0; j < other.counts.size(); ++j) counts[j] += other.counts[j];
    va_abs.insert(va_abs.end(), other.va_abs.begin(), other.va_abs.end());
    va.insert(va.end(), other.va.begin(), other.va.end());
    vr.insert(vr.end(), other.vr.begin(), other.vr.end());
  }
};

// The band's grains of one snapshot.
BandSample band_sample(const Snapshot& s, const ImpactAxis& axis,
                       const ParticleAnalysisOptions& o) {
  const int bins = o.bins;
  BandSample b;
  b.counts.assign(static_cast<std::size_t>(bins), 0);
  const double box_width = 2.0 * kPi / bins;
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (!in_band(height_above_floor_mm(s, i), o)) continue;
    const double dx = s.x[i] - axis.x, dy = s.y[i] - axis.y, dz = s.z[i] - axis.z0;
    const double phi = std::atan2(dy, dx);  // in [-pi, pi]; 0 on the axis itself
    int box = static_cast<int>(std::floor((phi + kPi) / box_width));
    if (box >= bins) box -= bins;  // phi = pi is the direction of -pi: box 0
    if (box < 0) box = 0;
    ++b.counts[static_cast<std::size_t>(box)];
    // Spherical radial velocity away from c = (x_i, y_i, z_0); azimuthal along phi_hat.
    const double dist = std::sqrt(dx * dx + dy * dy + dz * dz);
    const double v_r = dist > 0.0 ? (s.vx[i] * dx + s.vy[i] * dy + s.vz[i] * dz) / dist : 0.0;
    const double v_a = -std::sin(phi) * s.vx[i] + std::cos(phi) * s.vy[i];
    b.vr.push_back(v_r);
    b.va.push_back(v_a);
    b.va_abs.push_back(std::fabs(v_a));
  }
  return b;
}

// The spectrum of the counts as they are (spectrum.hpp: one mechanism for the whole project).
std::vector<double> count_power(const std::vector<int>& counts) {
  return power_spectrum(std::vector<double>(counts.begin(), counts.end()));
}

// Mean |v_a|, v_a, v_r of the sample and <v_a>/<v_r> with its error (header comment).
void set_velocities(ParticleAnalysis& r, const BandSample& b) {
  const MeanError m_abs = mean_error(b.va_abs), m_va = mean_error(b.va), m_vr = mean_error(b.vr);
  r.mean_va_abs = m_abs.mean;
  r.mean_va_abs_err = m_abs.error;
  r.mean_va = m_va.mean;
  r.mean_vr = m_vr.mean;
  r.mean_vr_err = m_vr.error;
  if (m_abs.mean && m_vr.mean && *m_vr.mean > 0.0) {
    const double ratio = *m_abs.mean / *m_vr.mean;
    if (finite(ratio)) {
      r.va_over_vr = ratio;
      if (m_abs.error && m_vr.error) {
        const double rel_a = *m_abs.mean > 0.0 ? *m_abs.error / *m_abs.mean : 0.0;
        const double rel_r = *m_vr.error / *m_vr.mean;
        const double err = ratio * std::sqrt(rel_a * rel_a + rel_r * rel_r);
        if (finite(err)) r.va_over_vr_err = err;
      }
    }
  }
}

// The status ladder of the particle analysis (window_status.hpp): "sparse" for no pattern above
// the Poisson floor, "below_poisson_floor" for a fit made without the significance gate.
StatusLadder particle_ladder(const ParticleAnalysisOptions& o) {
  return StatusLadder({.no_signal = "sparse",
                       .significance_gate = o.significance_gate,
                       .below_noise = "below_poisson_floor",
                       .max_lambda_k_lo = std::nullopt});
}

// The ladder's verdict into `r`; without the gate, also what the gate says.
void set_status(ParticleAnalysis& r, const StatusLadder& ladder) {
  r.status = ladder.status();
  r.message = ladder.message();
  if (!ladder.options().significance_gate) r.gate_status = ladder.gate_status();
}

// Rung 1: the band holds at least as many grains (floor) as boxes, else no spectrum to fit.
bool enough_particles(StatusLadder& ladder, double floor, int bins, const std::string& count) {
  return ladder.data(
      floor >= bins, "sparse",
      count + " particles in the band, fewer than the " + std::to_string(bins) + " boxes");
}

// The fit's rungs into `r`: no_fit, unresolved (theta_c outside [2 boxes, 2 pi]), or the ladder's
// final status.
void set_fit_result(ParticleAnalysis& r, StatusLadder& ladder, const GaussianFit& fit,
                    double box_width) {
  r.fit_status = to_string(fit.status);
  if (ladder.fit(fit)) {
    r.A = fit.A;
    r.B_rad2 = fit.B;
    r.B_err_rad2 = fit.sigma_B;
    if (ladder.resolved(fit.lambda, {.min = 2.0 * box_width,
                                     .max = 2.0 * kPi,
                                     .quantity = "theta_c",
                                     .unit = " rad",
                                     .min_name = "two boxes",
                                     .max_name = "the circle"})) {
      r.theta_rad = fit.lambda;
      r.theta_err_rad = fit.sigma_lambda;
    }
  }
  set_status(r, ladder);
}

// The Whittle side (particles.hpp, "Whittle"): S_n = N + A exp(-B k_n^2) on the raw power, nu from
// the snapshots' own spectra (a window), significance sqrt(LR) against S = N.
void whittle_band_power(ParticleAnalysis& r, std::vector<double> power, double floor,
                        const std::string& sparse_count, const ParticleAnalysisOptions& o,
                        std::span<const std::vector<double>> snapshot_powers) {
  const int bins = o.bins;
  const double box_width = 2.0 * kPi / bins;
  const Band band = o.fit_band;
  r.k.resize(power.size());
  for (std::size_t n = 0; n < power.size(); ++n) r.k[n] = static_cast<double>(n) / (2.0 * kPi);
  double sum = 0.0;
  for (int n = band.lo; n <= band.hi; ++n) sum += power[static_cast<std::size_t>(n)];
  r.poisson_floor = floor;
  r.fit_band_mean_power = sum / band.count();
  // The floor at each n, with the power through the box-size option (both divided by T_n).
  std::vector<double> noise(power.size(), floor);
  for (std::size_t n = 1; n < power.size(); ++n) {
    if (!o.box_size_correction) continue;
    const double t = box_transfer2(static_cast<int>(n), bins);
    power[n] /= t;
    noise[n] /= t;
  }
  r.power = power;
  StatusLadder ladder = particle_ladder(o);
  if (!enough_particles(ladder, floor, bins, sparse_count)) return set_status(r, ladder);
  const BandData data = band_data(r.k, power, band);
  const BandData data_noise = band_data(r.k, noise, band);
  GaussianFit fit = fit_gaussian_whittle(data.k, data.power, data_noise.power, 1.0, o.fit);
  if (fit.status == FitStatus::TooFewPoints &&
      !ladder.significant(false, "fewer than two fit-band harmonics above the Poisson floor (" +
                                     fit.message + ")")) {
    r.fit_status = to_string(fit.status);
    return set_status(r, ladder);
  }
  if (fit.ok() || fit.status == FitStatus::RankDeficient) {
    // nu_n (particles.hpp): the noise's effective number F_N of the snapshots from their spectra
    // above the fit band, about the nu = 1 model; one realization of the pattern.
    const auto transfer = [&](std::size_t n) {
      return o.box_size_correction ? box_transfer2(static_cast<int>(n), bins) : 1.0;
    };
    const std::size_t hi_lo = static_cast<std::size_t>(band.hi) + 1;
    const std::size_t hi_hi = static_cast<std::size_t>(bins / 2 - 1);
    std::vector<double> model;
    for (std::size_t n = hi_lo; n <= hi_hi && n < noise.size(); ++n)
      model.push_back(noise[n] + fit.A * std::exp(-fit.B * r.k[n] * r.k[n]));
    std::vector<std::vector<double>> frames;
    for (const auto& p : snapshot_powers) {
      std::vector<double> b;
      for (std::size_t i = 0; i < model.size(); ++i)
        b.push_back(p[hi_lo + i] / transfer(hi_lo + i));
      frames.push_back(std::move(b));
    }
    const double noise_nu = effective_averages(frames, model);
    fit = refit_whittle_shared_pattern(data.k, data.power, data_noise.power, fit, noise_nu, o.fit);
    const double nu = fit.averages;
    r.noise_averages = noise_nu;
    r.averages = fit.averages;
    if (fit.likelihood_ratio) r.significance = std::sqrt(*fit.likelihood_ratio);
    char buf[200];
    std::snprintf(buf, sizeof buf,
                  "Whittle likelihood ratio against the Poisson floor %.3g sigma (needs %.3g, "
                  "mean averages %.3g)",
                  r.significance.value_or(0.0), o.significance_sigma, nu);
    if (!ladder.significant(r.significance && *r.significance >= o.significance_sigma, buf)) {
      r.fit_status = to_string(fit.status);
      return set_status(r, ladder);
    }
  }
  set_fit_result(r, ladder, fit, box_width);
}

// The spectrum side of the analysis, from the raw power P_n (n = 0 .. bins/2) and the Poisson
// floor N (the band's grain count; a window's mean count): significance, the options, the fit and
// the status. `sparse_count` says the count in the "sparse" message.
void fit_band_power(ParticleAnalysis& r, std::vector<double> power, double floor,
                    const std::string& sparse_count, const ParticleAnalysisOptions& o,
                    std::span<const std::vector<double>> snapshot_powers = {}) {
  if (o.fit.method == FitMethod::Whittle) {
    whittle_band_power(r, std::move(power), floor, sparse_count, o, snapshot_powers);
    return;
  }
  const int bins = o.bins;
  const double box_width = 2.0 * kPi / bins;
  r.k.resize(power.size());
  for (std::size_t n = 0; n < power.size(); ++n) r.k[n] = static_cast<double>(n) / (2.0 * kPi);

  // Significance against the Poisson floor N (before any option touches the power).
  const Band band = o.fit_band;
  double sum = 0.0;
  for (int n = band.lo; n <= band.hi; ++n) sum += power[static_cast<std::size_t>(n)];
  r.poisson_floor = floor;
  r.fit_band_mean_power = sum / band.count();
  if (floor > 0.0) {
    const double standard_error = floor / std::sqrt(static_cast<double>(band.count()));
    r.significance = (r.fit_band_mean_power - floor) / standard_error;
  }

  for (std::size_t n = 1; n < power.size(); ++n) {
    if (o.subtract_poisson_floor) power[n] -= floor;
    if (o.box_size_correction) power[n] /= box_transfer2(static_cast<int>(n), bins);
  }
  r.power = power;

  StatusLadder ladder = particle_ladder(o);
  if (!enough_particles(ladder, floor, bins, sparse_count)) return set_status(r, ladder);
  char buf[160];
  std::snprintf(buf, sizeof buf,
                "fit-band power %.3g standard errors above the Poisson floor (needs %.3g)",
                r.significance.value_or(0.0), o.significance_sigma);
  if (!ladder.significant(r.significance && *r.significance >= o.significance_sigma, buf))
    return set_status(r, ladder);

  const BandData data = band_data(r.k, power, band);
  const GaussianFit fit = fit_gaussian(data.k, data.power, o.fit);
  set_fit_result(r, ladder, fit, box_width);
}

// Source, step, box floor and time of snapshot `s` into `r`.
void set_identity(ParticleAnalysis& r, const Snapshot& s, const ImpactAxis& axis,
                  const ParticleAnalysisOptions& o) {
  r.source = s.source;
  r.step = s.step;
  r.axis = axis;
  r.floor_z = s.box_lo[2];
  if (o.dt_s) {
    r.t_ms = static_cast<double>(s.step) * *o.dt_s * 1e3;
  } else if (s.time_s) {
    r.t_ms = *s.time_s * 1e3;
  }
  if (r.t_ms) {
    const double tau = tau_ms(o);
    if (tau > 0.0 && finite(tau)) r.t_over_tau = *r.t_ms / tau;
  }
}

}  // namespace

double height_above_floor_mm(const Snapshot& s, std::size_t i) {
  return (s.z[i] - s.box_lo[2]) * 1e3;
}

bool in_band(double h_mm, const ParticleAnalysisOptions& o) {
  return h_mm >= o.band_lo_mm - kEdgeMm && h_mm < o.band_hi_mm - kEdgeMm;
}

ParticleAnalysis analyse_particles(const Snapshot& s, const ImpactAxis& axis,
                                   const ParticleAnalysisOptions& o) {
  validate(o);
  ParticleAnalysis r;
  set_identity(r, s, axis, o);
  BandSample b = band_sample(s, axis, o);
  const int n_band = b.grains();
  r.particles = n_band;
  r.grains_per_box = static_cast<double>(n_band) / o.bins;
  set_velocities(r, b);
  fit_band_power(r, count_power(b.counts), static_cast<double>(n_band), std::to_string(n_band), o);
  r.counts = std::move(b.counts);
  return r;
}

ParticleAnalysis analyse_particle_window(std::span<const Snapshot> snapshots,
                                         const ImpactAxis& axis, const ParticleAnalysisOptions& o) {
  validate(o);
  if (snapshots.empty()) throw InputError("particles: a window needs at least one snapshot");
  if (snapshots.size() % 2 == 0)
    throw InputError(
        "particles: a window needs an odd number of snapshots (its median is its "
        "time), got " +
        std::to_string(snapshots.size()));
  for (std::size_t i = 1; i < snapshots.size(); ++i)
    if (!(snapshots[i].step > snapshots[i - 1].step))
      throw InputError(snapshots[i].source + ": a window's snapshots must be in increasing step");
  ParticleAnalysis r;
  set_identity(r, snapshots[snapshots.size() / 2], axis, o);  // the median snapshot's time
  r.snapshots = static_cast<int>(snapshots.size());
  BandSample b;
  std::vector<double> mean_power;
  std::vector<std::vector<double>> powers;  // each snapshot's P_n (Whittle's nu only)
  for (const Snapshot& s : snapshots) {
    const BandSample one = band_sample(s, axis, o);
    const std::vector<double> p = count_power(one.counts);
    if (mean_power.empty()) mean_power.assign(p.size(), 0.0);
    for (std::size_t n = 0; n < p.size(); ++n) mean_power[n] += p[n];
    if (o.fit.method == FitMethod::Whittle) powers.push_back(p);
    b.pool(one);
  }
  const double f = static_cast<double>(snapshots.size());
  for (double& p : mean_power) p /= f;
  const double mean_count = static_cast<double>(b.grains()) / f;
  r.particles = static_cast<int>(std::lround(mean_count));
  r.grains_per_box = mean_count / o.bins;
  r.counts = std::move(b.counts);
  set_velocities(r, b);
  char count[64];
  std::snprintf(count, sizeof count, "%.1f (mean of %zu snapshots)", mean_count, snapshots.size());
  fit_band_power(r, std::move(mean_power), mean_count, count, o, powers);
  return r;
}

CraterMeasurement measure_crater(const Snapshot& s, const ImpactAxis& axis,
                                 const CraterOptions& o) {
  const bool ring_ok = o.ring_mm == 0.0 || (o.ring_mm > 0.0 && finite(o.ring_mm));
  const bool relief_ok =
      o.min_relief_mm == 0.0 || (o.min_relief_mm > 0.0 && finite(o.min_relief_mm));
  if (!ring_ok || !relief_ok || !(o.rest_speed > 0.0) || !finite(o.rest_speed) || o.sectors < 4) {
    throw InputError(
        "crater: ring and relief must be >= 0 mm, the rest speed > 0 m/s and the "
        "sectors >= 4");
  }
  CraterMeasurement m;
  m.source = s.source;
  m.step = s.step;
  std::vector<std::size_t> rest;
  std::vector<double> radii;
  const double v2 = o.rest_speed * o.rest_speed;
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (o.bed_type != 0 && s.type[i] != o.bed_type) continue;
    const double sp2 = s.vx[i] * s.vx[i] + s.vy[i] * s.vy[i] + s.vz[i] * s.vz[i];
    if (!(sp2 < v2) || !finite(s.x[i] + s.y[i] + s.z[i])) continue;
    rest.push_back(i);
    radii.push_back(s.radius[i]);
  }
  if (rest.empty()) {
    m.message = "no grain slower than " + std::to_string(o.rest_speed) + " m/s";
    return m;
  }
  const double grain_mm = upper_median(radii) * 1e3;
  m.ring_mm = o.ring_mm > 0.0 ? o.ring_mm : 4.0 * grain_mm;
  const double relief = o.min_relief_mm > 0.0 ? o.min_relief_mm : grain_mm;
  if (!(m.ring_mm > 0.0)) {
    m.message = "grains without a radius: give the ring width";
    return m;
  }
  // Rings up to the nearest side wall, less two rings.
  const double wall_mm = 1e3 * std::min({axis.x - s.box_lo[0], s.box_hi[0] - axis.x,
                                         axis.y - s.box_lo[1], s.box_hi[1] - axis.y});
  const int rings = static_cast<int>(std::floor(wall_mm / m.ring_mm)) - 2;
  if (rings < 3) {
    m.message = "the box is narrower than five rings of " + std::to_string(m.ring_mm) + " mm";
    return m;
  }
  const double lowest = -std::numeric_limits<double>::infinity();
  std::vector<double> top(static_cast<std::size_t>(rings) * o.sectors, lowest);
  for (std::size_t i : rest) {
    const double dx = (s.x[i] - axis.x) * 1e3, dy = (s.y[i] - axis.y) * 1e3;
    const int ring = static_cast<int>(std::hypot(dx, dy) / m.ring_mm);
    if (ring >= rings) continue;
    int sector = static_cast<int>((std::atan2(dy, dx) + kPi) / (2.0 * kPi) * o.sectors);
    sector = std::clamp(sector, 0, o.sectors - 1);
    double& t = top[static_cast<std::size_t>(ring) * o.sectors + sector];
    t = std::max(t, (s.z[i] - axis.z0) * 1e3);
  }
  std::vector<double> in_ring;
  for (int ring = 0; ring < rings; ++ring) {
    in_ring.clear();
    for (int k = 0; k < o.sectors; ++k) {
      const double t = top[static_cast<std::size_t>(ring) * o.sectors + k];
      if (t > lowest) in_ring.push_back(t);
    }
    if (2 * in_ring.size() < static_cast<std::size_t>(o.sectors)) continue;
    m.ring_centre_mm.push_back((ring + 0.5) * m.ring_mm);
    m.surface_mm.push_back(median(in_ring));
  }
  if (m.surface_mm.size() < 3) {
    m.message = "fewer than three rings hold a surface";
    return m;
  }
  const std::size_t rim = static_cast<std::size_t>(
      std::max_element(m.surface_mm.begin(), m.surface_mm.end()) - m.surface_mm.begin());
  const double floor = *std::min_element(m.surface_mm.begin(), m.surface_mm.begin() + rim + 1);
  if (m.surface_mm[rim] < relief || floor > -relief || rim == 0) {
    m.status = "no_crater";
    m.message = "no rim " + std::to_string(relief) +
                " mm above the bed height with a floor as far "
                "below it inside";
    return m;
  }
  double rho = m.ring_centre_mm[rim];
  // Sub-ring rim: the vertex of the parabola through the rim ring and its neighbours (evenly
  // spaced when both are present), kept within half a ring.
  if (rim + 1 < m.surface_mm.size() &&
      std::abs(m.ring_centre_mm[rim + 1] - m.ring_centre_mm[rim - 1] - 2.0 * m.ring_mm) <
          1e-9 * m.ring_mm) {
    const double a = m.surface_mm[rim - 1], b = m.surface_mm[rim], c = m.surface_mm[rim + 1];
    const double curvature = a - 2.0 * b + c;
    if (curvature < 0.0) rho += std::clamp(0.5 * (a - c) / curvature, -0.5, 0.5) * m.ring_mm;
  }
  m.status = "ok";
  m.diameter_mm = 2.0 * rho;
  m.rim_height_mm = m.surface_mm[rim];
  m.depth_mm = -floor;
  return m;
}

CurtainSeries analyse_series(std::span<const Snapshot> snapshots,
                             const ParticleAnalysisOptions& options) {
  validate(options);
  CurtainSeries series;
  series.options = options;
  series.axis = resolve_axis(snapshots, options, &series.axis_note);
  std::vector<std::size_t> order(snapshots.size());
  std::iota(order.begin(), order.end(), std::size_t{0});
  std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
    return snapshots[a].step < snapshots[b].step;
  });
  if (options.crater_diameter_mm) {
    series.crater_note = "given";
  } else if (options.crater_from_bed) {
    series.crater = measure_crater(snapshots[order.back()], series.axis);
    if (series.crater->status == "ok") {
      series.options.crater_diameter_mm = series.crater->diameter_mm;
      series.crater_note = "measured from the bed surface of " + series.crater->source;
    } else {
      series.crater_note =
          "not measured (" + series.crater->status + ": " + series.crater->message +
          "); default: docs/method.md 12, the paper's simulated crater D_c ~ 15.5 cm";
    }
  } else {
    series.crater_note = "default: docs/method.md 12, the paper's simulated crater D_c ~ 15.5 cm";
  }
  series.times.reserve(order.size());
  for (std::size_t i : order) {
    ParticleAnalysis t = analyse_particles(snapshots[i], series.axis, series.options);
    if (options.poisson_null_trials > 0) {
      t.poisson_null = poisson_null_spread(t, series.options, options.poisson_null_trials,
                                           options.poisson_null_seed);
    }
    series.times.push_back(std::move(t));
  }
  return series;
}

// ---------------------------------------------------------------------------------------------
// Output.

namespace {

template <typename T>
nlohmann::json value_or_null(const T& v) {
  return finite_or_null(v);
}

}  // namespace

nlohmann::json crater_to_json(const CraterMeasurement& c) {
  return {{"source", c.source},
          {"step", c.step},
          {"status", c.status},
          {"message", c.message},
          {"diameter_mm", value_or_null(c.diameter_mm)},
          {"depth_mm", value_or_null(c.depth_mm)},
          {"rim_height_mm", value_or_null(c.rim_height_mm)},
          {"ring_mm", value_or_null(c.ring_mm)},
          {"ring_centre_mm", c.ring_centre_mm},
          {"surface_mm", c.surface_mm}};
}

nlohmann::json poisson_null_to_json(const PoissonNull& p) {
  nlohmann::json statuses = nlohmann::json::object();
  for (const auto& [status, count] : p.statuses) statuses[status] = count;
  return {{"particles", p.particles},
          {"trials", p.trials},
          {"seed", p.seed},
          {"fitted", p.fitted},
          {"statuses", std::move(statuses)},
          {"theta_p05_rad", value_or_null(p.theta_p05_rad)},
          {"theta_median_rad", value_or_null(p.theta_median_rad)},
          {"theta_p95_rad", value_or_null(p.theta_p95_rad)},
          {"significance_p95", value_or_null(p.significance_p95)},
          {"significance_p_value", value_or_null(p.significance_p_value)}};
}

nlohmann::json particle_analysis_to_json(const ParticleAnalysis& t) {
  nlohmann::json e;
  e["source"] = t.source;
  e["step"] = t.step;
  e["t_ms"] = value_or_null(t.t_ms);
  e["t_over_tau"] = value_or_null(t.t_over_tau);
  e["theta_rad"] = value_or_null(t.theta_rad);
  e["theta_err_rad"] = value_or_null(t.theta_err_rad);
  e["va_over_vr"] = value_or_null(t.va_over_vr);
  e["va_over_vr_err"] = value_or_null(t.va_over_vr_err);
  e["particles"] = t.particles;
  e["grains_per_box"] = value_or_null(t.grains_per_box);
  e["status"] = t.status;
  e["message"] = t.message;
  if (t.gate_status) e["gate_status"] = *t.gate_status;  // without the significance gate only
  e["A"] = value_or_null(t.A);
  e["B_rad2"] = value_or_null(t.B_rad2);
  e["B_err_rad2"] = value_or_null(t.B_err_rad2);
  e["fit_status"] = t.fit_status.empty() ? nlohmann::json(nullptr) : nlohmann::json(t.fit_status);
  e["fit_band_mean_power"] = value_or_null(t.fit_band_mean_power);
  e["poisson_floor"] = value_or_null(t.poisson_floor);
  e["significance"] = value_or_null(t.significance);
  if (t.averages) e["averages"] = value_or_null(t.averages);  // Whittle only
  if (t.noise_averages) e["noise_averages"] = value_or_null(t.noise_averages);
  e["mean_va_abs_m_s"] = value_or_null(t.mean_va_abs);
  e["mean_va_abs_err_m_s"] = value_or_null(t.mean_va_abs_err);
  e["mean_va_m_s"] = value_or_null(t.mean_va);
  e["mean_vr_m_s"] = value_or_null(t.mean_vr);
  e["mean_vr_err_m_s"] = value_or_null(t.mean_vr_err);
  e["box_floor_mm"] = value_or_null(t.floor_z * 1e3);
  nlohmann::json power = nlohmann::json::array();  // P_n, n = 0 .. bins / 2 (k_n = n / 2 pi)
  for (double p : t.power) power.push_back(value_or_null(p));
  e["power"] = std::move(power);
  if (t.poisson_null) e["poisson_null"] = poisson_null_to_json(*t.poisson_null);
  return e;
}

nlohmann::json curtain_to_json(const CurtainSeries& series) {
  const auto& o = series.options;
  nlohmann::json j;
  j["analysis"] = "particles (docs/method.md 12)";
  j["axis_mm"] = {value_or_null(series.axis.x * 1e3), value_or_null(series.axis.y * 1e3)};
  j["bed_height_mm"] = value_or_null(series.axis.z0 * 1e3);
  j["axis_note"] = series.axis_note;
  j["band_mm"] = {o.band_lo_mm, o.band_hi_mm};
  j["band_relative_to"] = "box floor (lower z bound of each snapshot's box)";
  j["bins"] = o.bins;
  j["fit_band"] = {o.fit_band.lo, o.fit_band.hi};
  j["k_unit"] = "rad^-1 (k_n = n / 2 pi)";
  j["bed_type"] = o.bed_type;
  j["projectile_radius_mm"] = o.projectile_radius_mm;
  j["crater_diameter_mm"] = o.crater_diameter_mm.value_or(kSimulationCraterMm);
  j["crater_diameter_note"] =
      !series.crater_note.empty()
          ? series.crater_note
          : (o.crater_diameter_mm
                 ? "given"
                 : "default: docs/method.md 12, the paper's simulated crater D_c ~ 15.5 cm");
  if (series.crater) j["crater"] = crater_to_json(*series.crater);
  j["gravity_m_s2"] = o.gravity_m_s2;
  j["tau_ms"] = value_or_null(tau_ms(o));
  j["dt_s"] = value_or_null(o.dt_s);
  j["poisson_floor_subtracted"] = o.subtract_poisson_floor;
  j["significance_gate"] = o.significance_gate;
  j["box_size_corrected"] = o.box_size_correction;
  j["significance_sigma"] = o.significance_sigma;
  if (o.fit.method == FitMethod::Whittle) j["fit"] = "whittle";  // absent: least squares
  nlohmann::json times = nlohmann::json::array();
  for (const auto& t : series.times) times.push_back(particle_analysis_to_json(t));
  j["times"] = std::move(times);
  return j;
}

std::string curtain_to_csv(const CurtainSeries& series) {
  std::ostringstream out;
  out << "step,t_ms,t_over_tau,particles,grains_per_box,theta_rad,theta_err_rad,va_over_vr,"
         "va_over_vr_err,A,B_rad2,B_err_rad2,significance,status,source\n";
  for (const auto& t : series.times) {
    out << t.step << ',' << csv_number(t.t_ms) << ',' << csv_number(t.t_over_tau) << ','
        << t.particles << ',' << csv_number(t.grains_per_box) << ',' << csv_number(t.theta_rad)
        << ',' << csv_number(t.theta_err_rad) << ',' << csv_number(t.va_over_vr) << ','
        << csv_number(t.va_over_vr_err) << ',' << csv_number(t.A) << ',' << csv_number(t.B_rad2)
        << ',' << csv_number(t.B_err_rad2) << ',' << csv_number(t.significance) << ','
        << csv_field(t.status) << ',' << csv_field(t.source) << '\n';
  }
  return out.str();
}

nlohmann::json write_curtain(const CurtainSeries& series, const fs::path& dir,
                             const Provenance& provenance, const nlohmann::json& extra) {
  nlohmann::json j = curtain_to_json(series);
  if (extra.is_object()) {
    for (const auto& [key, value] : extra.items()) j[key] = value;
  }
  j["tool"] = {{"name", "ejecta"}, {"version", EJECTA_VERSION}};
  j["made_from"] = nlohmann::json(provenance_to_json(provenance));
  const std::string json_text = j.dump(2) + "\n";
  const std::string csv = curtain_to_csv(series);
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw InputError(dir.string() + ": cannot create the output folder: " + ec.message());
  write_file_atomic(dir / "curtain.csv", csv);
  write_file_atomic(dir / "curtain.json", json_text);
  return j;
}

}  // namespace ejecta
