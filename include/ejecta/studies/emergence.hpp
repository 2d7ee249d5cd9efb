// Emergence: does mutual collision make the azimuthal pattern? A patch of the kinematic curtain
// (dem/kinematic.hpp) in which nothing is put in: the grains launched from one ring of launch
// radii by the excavation-flow law, at the law's own number per area (or a multiple of it), each
// with its own independent fluctuation velocity (no clusters, no correlated field), colliding in
// one dem::System while the patch is dense, then flying on ballistically. The patch is a full ring
// about the impact axis, so its azimuth is periodic by construction. The particle analysis
// (particles.hpp: the one spectrum and the one fit) measures theta_c, <v_a>/<v_r> and the band's
// significance above the Poisson floor at each time.
//
// Times are counted from the launch of the patch's median radius x_m, in units of the expansion
// time t_e = x_m / (v(x_m) cos alpha): the time the ring takes to grow by its own radius, over
// which two neighbours' azimuthal separation is stretched by a factor two.
//
// Controls in the same scene (same seed, same launches): collisions off (the closed-form flight:
// every grain's azimuth is a function of its own draws alone, so the counts are exactly Poisson)
// and elastic collisions (restitution 1). With clusters (cluster_angle > 0, the kinematic mode's
// Thomas process) the pattern is put in, for checking that the measurement recovers it.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "ejecta/analysis/particles.hpp"
#include "ejecta/dem/kinematic.hpp"
#include "ejecta/dem/material.hpp"

namespace ejecta {

struct EmergenceOptions {
  // The law: scenes/paper_scaled.toml's excavation flow of the paper's crater (D = 15.5 cm).
  dem::LaunchLaw law{0.0775, 0.013, 0.55, 0.41, 54.0, 0.0470, 3.439, 3.0};
  long law_grains = 56859;  // grains the law launches over [r_in, R] at density 1
  double density = 1.0;     // launch density: a multiple of the law's number per area
  double patch_lo = 0.030;  // launch radii of the patch (m)
  double patch_hi = 0.035;
  double fluctuation_ratio = 0.02;  // f = <|v_a|> / <|v|> at launch (kinematic.hpp)
  double grain_radius = 0.7e-3;     // m
  double surface_z = 0.07;          // z_s (m)
  // The grains' material: the paper's (restitution 0.1, friction 0.5, soft grains).
  dem::Material material{"grain", 2700.0, 9.4e6, 0.17, 0.1, 0.5, 0.0, 0.0};
  bool collisions = true;
  bool friction = true;         // Coulomb friction in the collisions
  double collisions_end = 4.0;  // in t_e: the System stops, the grains fly on ballistically
  double batch_s = 0.25e-3;     // grains join the System this often (kinematic.hpp)
  // Snapshot times in t_e after the median launch (increasing, > 0).
  std::vector<double> times{0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0};
  // The analysis: every grain in flight (centre above z_s + one radius), about the impact axis.
  int bins = 512;
  Band fit_band{10, 80};
  double significance_sigma = 5.0;
  // Clusters put in (kinematic.hpp: theta_k and the mean members); 0: none.
  double cluster_angle = 0.0;
  double cluster_grains = 0.0;
  std::uint64_t seed = 1;
};

// Throws InputError ("emergence: ...") naming the option that is out of range.
void validate(const EmergenceOptions& options);

struct EmergenceTime {
  double t_s = 0.0;        // after the impact
  double t_over_te = 0.0;  // after the median launch, in expansion times
  bool colliding = false;  // taken while the System ran
  ParticleAnalysis analysis;
  // theta_c / (<v_a>/<v_r>) when both exist, its error propagated from the two.
  std::optional<double> ratio, ratio_err;
};

struct EmergenceResult {
  std::string status = "ok";  // "ok", or the System's failure ("refused", "nonfinite")
  std::string message;
  long grains = 0;                // launched in the patch
  double median_radius = 0.0;     // x_m (m)
  double expansion_time_s = 0.0;  // t_e
  double launch_coverage = 0.0;   // grains per launch area x pi r^2 (layers of grains launched)
  long joined = 0;                // grains that entered the System (the others never got clear)
  double dt_s = 0.0;              // the System's step (0 without collisions)
  std::vector<EmergenceTime> times;
  // When theta_c stops changing: the first snapshot time (t_e) from which theta_c stays within
  // max(10 %, twice the two errors combined) of the last snapshot's; none unless every snapshot
  // from there on is "ok".
  std::optional<double> freeze_t_over_te;
};

// The patch's launches: the law's draw over [r_in, R] (density x law_grains grains) kept where
// the launch radius lies in [patch_lo, patch_hi), sorted by launch time.
std::vector<dem::Launch> patch_launches(const EmergenceOptions& options);

EmergenceResult run_emergence(const EmergenceOptions& options);

}  // namespace ejecta
