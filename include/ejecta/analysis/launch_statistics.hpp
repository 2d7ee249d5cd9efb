// Launch statistics of a DEM run: the kinematic curtain's launch law (dem/kinematic.hpp) fitted to
// the bed grains of particle snapshots (particles.hpp). It needs both the DEM's law and the
// particle analysis' snapshots, so it sits above the two: the DEM does not depend on the analysis.
//
// fit_launch_statistics: every bed grain that is found above z_s + min_height with speed >=
// min_speed in some snapshot is an ejected grain; its first such snapshot (time t_k, position p_k,
// velocity v_k) is traced back ballistically to the surface:
//   t_L = t_k - tau, tau the positive root of z_k - z_s + v_kz tau - g tau^2 / 2 = 0 (backwards:
//   z(t_k - tau) = z_k - v_kz tau - g tau^2 / 2 = z_s), v_L = v_k + g tau e_z, p_L = p_k - v_kh
//   tau.
// Then least squares of straight lines: log v_L against log(x_L / R) gives C and mu; log t_L
// against log(x_L / R) gives T and q; alpha is the median of atan2(v_Lz, v_Lh); f =
// mean |v_La| / mean |v_L| (v_La = v_L . phi_hat at the launch point); m from the median launch
// radius: N(<x) ∝ x^m - r_in^m has its median at x_50 = ((R^m + r_in^m) / 2)^(1/m), solved for m by
// bisection; the correlation of u = v_La / |v_L| between grains launched d apart (pair means in
// distance bins) estimates l and a^2. Only launch radii in [r_in, R] enter the fits.
#pragma once

#include <span>
#include <string>
#include <vector>

#include "ejecta/analysis/particles.hpp"
#include "ejecta/dem/kinematic.hpp"

namespace ejecta::dem {

struct LaunchFitOptions {
  double crater_radius = 0.0775;  // R (m)
  double inner_radius = 0.013;    // r_in (m)
  double min_height = 0.005;      // above z_s (m): a grain this high is in flight
  double min_speed = 0.3;         // m/s
  double gravity = 9.81;
  int bed_type = 1;
  std::vector<double> correlation_bins = {0.0, 0.006, 0.012, 0.024, 0.048};  // pair distance (m)
};

struct LaunchStatistics {
  std::string status = "ok";  // "ok", or "too_few" (fewer than 20 ejected grains in [r_in, R])
  LaunchLaw law;
  double fluctuation_ratio = 0.0;
  long ejected = 0;           // ejected grains found (all launch radii)
  long fitted = 0;            // of those, launched in [r_in, R]
  double grain_radius = 0.0;  // median radius of the fitted grains (m)
  double surface_z = 0.0;
  double speed_fit_rms = 0.0;  // rms residual of log v (natural log)
  double time_fit_rms = 0.0;   // rms residual of log t_L
  double angle_iqr_deg = 0.0;  // interquartile range of alpha
  // Correlation of u = v_a / |v| between pairs of fitted grains, per distance bin
  // [bins[j], bins[j+1]); pairs per bin.
  std::vector<double> correlation;
  std::vector<long> pairs;
  double correlation_length = 0.0;   // l from the first bins (0 when not resolved)
  double correlated_fraction = 0.0;  // a^2: the first bin's correlation (clamped to [0, 1])
};

// `snapshots` with times (time_s, or step * dt_s when dt_s > 0), one at t = 0 or not; `surface_z`
// the bed surface and (axis_x, axis_y) the impact point. Throws InputError when a snapshot has
// no time.
LaunchStatistics fit_launch_statistics(std::span<const Snapshot> snapshots, double axis_x,
                                       double axis_y, double surface_z, double dt_s,
                                       const LaunchFitOptions& options = {});

}  // namespace ejecta::dem
