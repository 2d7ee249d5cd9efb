// What DEM accuracy costs in time: each knob of the engine varied alone on a setting with a known
// answer, the error against that answer and the wall time side by side (medians over repeats),
// and how the cost grows with the particle count. bench/dem_tradeoffs prints the tables (and
// turns the results into the trade-off page's rows for the Pareto front and its figure).
//
// The known answers:
//   - a head-on binary collision must come out with the restitution the material sets and last
//     the calibrated clamped contact time (material.hpp), whatever the time step;
//   - an e = 1 frictionless gas in a walled box must keep its total energy (KE + elastic);
//   - the Verlet skin must not change the answer beyond round-off (the lists hold every touching
//     pair for any skin; only the order of the force sums, set when a list is built, differs),
//     only the number of rebuilds and the cost;
//   - the grain size has no closed-form answer: a quantity of the impact (projectile
//     penetration, ejected mass) is compared with the finest resolution run, a convergence study.
//
// Everything runs through the public engine (system.hpp, scene.hpp); nothing here changes it.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "ejecta/dem/scene.hpp"
#include "ejecta/dem/system.hpp"

namespace ejecta::dem {

// The paper's soft grain (docs/dem.md: 2700 kg/m^3, 9.4 MPa, nu 0.17) with restitution e.
Material paper_grain(double e);

// --- time step -------------------------------------------------------------------------------

struct CollisionOptions {
  NormalModel model = NormalModel::kHertz;
  double restitution = 0.1;
  double steps_per_contact = 30.0;
  double dt = 0.0;     // > 0: this step instead of steps_per_contact (Hooke vs Hertz at one dt)
  double speed = 1.0;  // m/s, relative
  double radius = 0.7e-3;
  // Where in a step the grains first touch, in steps (0 .. 1): the error depends on it at
  // coarse steps, so the sweep takes several.
  std::vector<double> offsets{0.0, 0.25, 0.5, 0.75};
  int repeats = 3;  // timing repeats (median)
};

struct CollisionResult {
  double restitution_error_mean = 0.0;  // mean over offsets of |e_measured / e - 1|
  double restitution_error_max = 0.0;
  double duration_error_max = 0.0;  // |force-active time / calibrated contact time - 1|, worst
  double dt = 0.0;
  double steps_per_contact = 0.0;  // calibrated contact time / dt
  long steps = 0;                  // steps of one collision (the last offset)
  double wall_ms = 0.0;            // one collision (all offsets / their count)
  bool refused = false;            // the engine refused the step (would tunnel)
};

// Two grains of `radius` head-on at `speed`, once per offset.
CollisionResult binary_collision(const CollisionOptions& options);

struct GasOptions {
  NormalModel model = NormalModel::kHertz;
  double steps_per_contact = 30.0;
  double contact_times = 130.0;  // simulated time in calibrated contact times (~ collisions)
  double dt = 0.0;               // > 0: this step instead of steps_per_contact
  int side = 4;                  // side^3 grains of 0.7 mm in a walled 1 cm box
  std::uint64_t seed = 7;
  int repeats = 3;  // timing repeats (median)
};

struct GasResult {
  double energy_error = 0.0;  // max |E / E0 - 1| over the run, sampled every step
  long collisions = 0;        // grain-grain contact-steps / steps per contact (~ pair contacts)
  long steps = 0;
  double wall_ms = 0.0;
};

// N grains with random velocities (|v| < 0.87 m/s) in a walled box, no gravity, no friction,
// e = 1: nothing should change the total energy but the integrator's error.
GasResult elastic_gas(const GasOptions& options);

// --- Verlet skin -----------------------------------------------------------------------------

struct SkinResult {
  double skin_over_radius = 0.0;       // as asked (0: the engine's automatic skin)
  double skin_used_over_radius = 0.0;  // what start() chose
  long rebuilds = 0;
  long steps = 0;
  double mean_list_length = 0.0;  // neighbours per particle (j > i)
  std::size_t bytes_per_particle = 0;
  double wall_ms = 0.0;                  // the whole run
  double max_position_difference = 0.0;  // vs the reference skin's run, / radius
  bool refused = false;
};

struct SkinOptions {
  // In bed radii; 0 = the engine's automatic skin: max(0.3 R, 2.5 max_speed dt).
  std::vector<double> skins_over_radius{0.0, 0.05, 0.1, 0.2, 0.3, 0.5, 1.0};
  double reference_over_radius = 0.0;
  long steps = 400;
  int threads = 1;
  // Reordering permutes particles at rebuilds, which changes the order of the force sums:
  // with it the answer agrees only to round-off (and round-off grows in a granular flow).
  int reorder_every = 0;
  int repeats = 3;  // timing repeats (median); the positions are compared on the first
};

// Runs `steps` steps from `start_state` (System::save of a scene's system) once per skin and
// compares the final positions (by id) with the reference skin's run. When `impact` is set the
// scene's projectile is added first and the max speed set to its speed.
std::vector<SkinResult> skin_sweep(const Scene& scene, const std::filesystem::path& start_state,
                                   bool impact, const SkinOptions& options);

// --- grain size ------------------------------------------------------------------------------

struct ResolutionOptions {
  std::vector<double> radii{3e-3, 2e-3, 1.5e-3};  // the last is the reference unless finer given
  double box_xy = 0.06;                           // m: a small bed
  double bed_height = 0.03;                       // m
  double projectile_radius = 0.013;
  double settle_time = 0.25;    // s (the most)
  double impact_time = 10e-3;   // s after release when the quantities are measured
  double ejecta_height = 5e-3;  // m above the highest grain top before the impact: ejected
  int threads = 1;
  std::uint64_t seed = 1;
};

struct ResolutionResult {
  double radius = 0.0;
  long bed_grains = 0;
  long projectile_grains = 0;
  // m: bed top - the clump's centre of mass at impact_time (its grains are not bonded: the
  // clump spreads in the crater, some of its grains bounce out)
  double penetration = 0.0;
  double projectile_speed = 0.0;            // m/s: |v| of the projectile's centre of mass then
  double ejected_mass_fraction = 0.0;       // bed mass above the bed + ejecta_height / projectile
  double settle_ms = 0.0, impact_ms = 0.0;  // wall time of each phase
  long settle_steps = 0, impact_steps = 0;
  std::string status = "ok";
};

// A DEM scene's physics (scenes/paper_scaled_dem.toml: materials, effects, clump, impact speed)
// in a small box, one run per radius (the clump's grains scale with the bed's, its mass kept).
std::vector<ResolutionResult> resolution_sweep(const Scene& scene,
                                               const ResolutionOptions& options);

// --- sleeping --------------------------------------------------------------------------------

struct SleepOptions {
  std::vector<double> sleep_speeds{0.0, 1e-3, 3e-3, 1e-2, 3e-2};  // m/s; 0 = off (the reference)
  int sleep_steps = 100;
  long steps = 2000;
  int threads = 1;
  int repeats = 3;  // timing repeats (median); the answer is compared on the first
};

struct SleepResult {
  double sleep_speed = 0.0;
  double asleep_fraction = 0.0;  // particle-steps not integrated / all
  long wakeups = 0;
  double wall_ms = 0.0;  // the whole run (median)
  // Against the run without sleeping: the projectile's centre of mass (its depth is what the
  // impact is about) and every grain, / bed radius.
  double projectile_difference = 0.0;
  double mean_position_difference = 0.0;
  double max_position_difference = 0.0;
};

// The scene's projectile into `start_state` (a settled bed), `steps` steps, once per threshold.
std::vector<SleepResult> sleep_sweep(const Scene& scene, const std::filesystem::path& start_state,
                                     const SleepOptions& options);

// --- scaling ---------------------------------------------------------------------------------

struct ScalingOptions {
  NormalModel model = NormalModel::kHertz;
  double radius = 1e-3;
  int layers = 20;  // bed height in grains (the area grows with N)
  long steps = 100;
  int threads = 1;
  std::uint64_t seed = 3;
  int repeats = 3;  // timing repeats (median), each on a fresh system
};

struct DemScalingResult {
  long particles = 0;
  double ns_per_particle_step = 0.0;
  std::size_t bytes_per_particle = 0;  // the engine's own count (System::bytes_per_particle)
  double heap_bytes_per_particle = 0;  // heap in use after start() minus before, / N (mallinfo2)
  double mean_list_length = 0.0;
  double contacts_per_particle = 0.0;
  long rebuilds = 0;
};

// `count` grains of `radius` on a cubic lattice of spacing 1.996 R filling the box's floor layer
// by layer (centred in x and y), each jittered by up to +-0.005 R: a settled-like packing
// (packing 0.53, six touching neighbours in the bulk, overlaps ~0.2% of R) without settling.
std::vector<Vec3> lattice_bed(const Box& box, double radius, long count, std::uint64_t seed);

// A settled-like bed: a cubic lattice of spacing 1.996 R (0.2% overlaps, six touching
// neighbours like a settled bed's coordination of ~5-6) with +-0.005 R jitter, `layers` grains
// high, gravity, friction and walls (paper_scaled's effects), `steps` steps after start().
DemScalingResult scaling_point(long particles, const ScalingOptions& options);

}  // namespace ejecta::dem
