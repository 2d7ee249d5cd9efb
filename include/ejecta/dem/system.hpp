// The DEM engine: soft spheres in a box of planar walls, velocity Verlet, Verlet lists.
//
// Build a System from materials and a box, add particles, call start() (derives the contact
// parameters and the time step, builds the lists, reports what it chose), then step()/run().
// More particles may be added later (a projectile after the bed settled): call start() again.
//
// What the engine simulates is what `effects` names: without friction there is no angular
// velocity, torque or tangential history at all (has_tangential_history() says so), without
// gravity no body force, without walls no wall contacts, without cohesion no attraction. The
// optional sleeping of grains at rest (SystemOptions::sleep_speed) is another instantiation of
// the same loop; off, it costs nothing and allocates nothing.
//
// Edge cases, each pinned by dem_hard_cases_test: an empty system starts (limited_by "empty")
// and runs nothing; a particle faster than max_speed, or initial overlaps whose stored elastic
// energy would release faster, raise the speed the step is set for (and say so in warnings);
// a given step too long for the speeds is refused. Repulsion is never capped.
//
// Storage is a structure of arrays, grouped by access: the pair loop reads one 64-byte record per
// neighbour (position, radius, velocity, inverse mass); the integrator's half-step velocities,
// the forces and the reference positions for the rebuild test are separate arrays. Particles are
// reordered by cell every few rebuilds for locality; ids stay with them. The pair loop finds the
// touching pairs row by row and evaluates their forces in batches of 64, one vectorised loop per
// batch (pair_forces.cpp evaluate_batch).
//
// Parallel and deterministic: the particles are split into one contiguous (spatially sorted)
// range per thread, of equal estimated pair-loop cost as counted at each list rebuild; a thread
// writes forces only into its own range and queues the few reactions on other ranges, which
// their owners add in a fixed order after a barrier. run() keeps the threads in one parallel
// region across steps (two barriers a step). No atomics; the result is bitwise reproducible for
// a fixed thread count, and run(n) equals n step() calls.
//
// Velocities seen by the dashpot are predicted full-step velocities v(t) ~ v(t - dt/2) + a dt/2
// (not the half-step ones) and a contact's first, partial step gets the dashpot's exact impulse
// (contact.hpp): together they keep the restitution within 1% at 30 steps per contact. (An
// extrapolated acceleration in the prediction was tried: it destabilises e = 0.1 at 10 steps.)
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "ejecta/dem/material.hpp"

namespace ejecta::dem {

struct Vec3 {
  double x = 0.0, y = 0.0, z = 0.0;
};

struct Effects {
  bool gravity = false;
  bool friction = false;  // Coulomb friction with a Mindlin history spring; adds rotation
  bool rolling = false;   // rolling resistance (needs friction)
  bool walls = false;     // the box's floor and four side walls (the top is open)
  bool cohesion = false;  // SJKR cohesion: k A attraction while touching (Material below)
};

// The box: floor at lo.z, side walls at lo.x, hi.x, lo.y, hi.y (infinite planes); hi.z is only
// the nominal height (used for the bed and the grid), nothing stops a grain above it.
struct Box {
  Vec3 lo{-0.1, -0.1, 0.0};
  Vec3 hi{0.1, 0.1, 0.15};
  int wall_material = 0;
};

struct SystemOptions {
  NormalModel model = NormalModel::kHertz;
  Effects effects;
  Vec3 gravity{0.0, 0.0, -9.81};
  // Time step: dt = 0 picks min(contact time / steps_per_contact, rayleigh_fraction * Rayleigh
  // time, max_step_fraction * r_min / max_speed). The contact time is the calibrated clamped
  // contact at max_speed for the softest-and-lightest pair (the shortest).
  double dt = 0.0;
  double steps_per_contact = 30.0;  // restitution within ~0.6% (dem_collision_test)
  double rayleigh_fraction = 0.35;
  double max_speed = 1.0;          // m/s: the largest relative speed the scene will see
  double max_step_fraction = 0.3;  // of the smallest radius: no grain moves more per step
  // Hooke only: the speed at which the linear spring gives Hertz's maximum overlap (0 = max_speed).
  double hooke_characteristic_speed = 0.0;
  double skin = 0.0;               // Verlet skin (m); 0 = 0.3 * the largest radius
  // Wider skins for fast grains: at each rebuild a grain moving at v gets the skin
  // 2 skin_steps v dt (at least skin, at most skin_cap x skin), so that the few fast grains of an
  // impact (ejecta in flight, the projectile) no longer trigger a rebuild of every list every
  // few steps. A pair is listed when its gap is below the mean of its two skins; the lists are
  // rebuilt when the two largest |d_i| - skin_i / 2 add up to zero (exact: no pair left out can
  // have closed). 0 = one skin for all.
  double skin_steps = 100.0;
  double skin_cap = 12.0;
  int reorder_every = 10;          // rebuilds between spatial reorderings (0 = never)
  int threads = 0;                 // 0 = omp_get_max_threads()
  double overlap_warning = 0.1;    // report contacts whose overlap exceeds this fraction of R
  // Sleeping (off by default: sleep_speed = 0). A grain slower than sleep_speed (m/s; spin
  // counted as |w| R) for sleep_steps consecutive steps, and touching nothing faster, is frozen
  // at rest: not integrated, its contacts with other sleepers and walls not evaluated. It wakes
  // when a touching grain moves faster than sleep_speed, or when the force of its awake
  // neighbours changes by more than m sleep_speed / (sleep_steps dt). Approximation: a sleeper
  // is a fixed obstacle for grains slower than sleep_speed (dem_hard_cases_test measures the
  // cost on an impact). A restart or start() wakes everything.
  double sleep_speed = 0.0;
  int sleep_steps = 100;
  // Adaptive time step (off by default; dt = 0 only). The step is re-chosen by start()'s rules
  // (contact time / Rayleigh / displacement, the same code) every adapt_every steps and after
  // every list rebuild, for the speeds present instead of max_speed: the contact rules at
  // adapt_margin x the fastest relative approach possible among the Verlet-list pairs
  // (|v_i - v_j|, raised by the speed a touching pair's stored elastic energy can release) and,
  // for a grain's contact with a wall (longer: m* = m, R* = R), at adapt_margin x the fastest
  // speed along a wall's normal among the grains listed at it; the displacement rule at
  // adapt_margin x the fastest grain. Pairs not in a list cannot touch before the next rebuild,
  // which re-checks. The margin is capped at max(max_speed, measured): while the measured
  // speeds stay below max_speed the step is never shorter than the fixed one. The step grows by at
  // most adapt_growth per update, shrinks at once, and never exceeds the at-rest step (the rules at
  // adapt_min_speed). Contacts that still approach faster than the speed the step was set for are
  // counted (Diagnostics::over_bound).
  bool adaptive_dt = false;
  int adapt_every = 10;
  double adapt_margin = 2.0;
  double adapt_growth = 1.1;
  double adapt_min_speed = 0.5;  // m/s
};

// What start() derived and why; warnings are the conditions the run should not hide.
struct TimeStepReport {
  double dt = 0.0;
  std::string limited_by;  // "contact", "rayleigh", "displacement", "given"; "empty": no particles
  double contact_time = 0.0;       // calibrated clamped contact at max_speed (shortest pair)
  double hertz_elastic_time = 0.0; // textbook Hertz time at max_speed (shortest pair)
  double rayleigh_time = 0.0;      // smallest grain
  double steps_per_contact = 0.0;  // contact_time / dt
  double max_step_over_radius = 0.0;  // max_speed * dt / r_min
  double bar_wave_speed = 0.0;     // slowest material
  double max_overlap_estimate = 0.0;  // predicted peak overlap / R at max_speed (shortest pair)
  double skin = 0.0;
  // The speed the step is set for: max_speed, raised to the fastest particle and to the speed
  // the initial overlaps' stored elastic energy releases at (release_speed; worst overlap / R).
  double max_speed = 0.0;
  double release_speed = 0.0;
  double initial_overlap = 0.0;
  std::vector<std::string> warnings;
  bool refused = false;            // the given dt would let grains tunnel: the run must not go on
  bool adaptive = false;           // SystemOptions::adaptive_dt: dt is only the first step
  double rest_dt = 0.0;            // adaptive: the at-rest step, the most it grows to
};

// steps, rebuilds, reorders, wall_s and rebuild_s add up over a System's life; the rest counts
// from the last start(), the phase: the per-contact and per-particle-step counts and their
// extremes (overlap_events .. nonfinite, wakeups, asleep_particle_steps, over_bound,
// worst_over_bound), the step lengths and dt_updates.
struct Diagnostics {
  long steps = 0;
  long rebuilds = 0;
  long reorders = 0;
  long overlap_events = 0;        // contact-steps with overlap > overlap_warning * R
  double worst_overlap = 0.0;     // largest overlap / smaller radius seen
  long supersonic_events = 0;     // contact-steps approaching faster than the bar-wave speed
  double fastest_approach = 0.0;  // m/s, among those
  long fast_moves = 0;            // particle-steps moving more than max_step_fraction * R
  long nonfinite = 0;             // particles found with a non-finite position (run aborted)
  long asleep = 0;                // sleeping particles now (sleep_speed > 0 only)
  long wakeups = 0;               // sleepers woken so far
  long asleep_particle_steps = 0; // particle-steps not integrated
  double wall_s = 0.0;            // time spent in step()
  double rebuild_s = 0.0;         // of which in list rebuilds (and reorders)
  // The steps taken since start() (weighted by steps; fixed step: all three equal dt).
  double dt_min = 0.0, dt_median = 0.0, dt_max = 0.0;
  long dt_updates = 0;            // adaptive: step re-choices (changed or not)
  long over_bound = 0;            // adaptive: contact-steps approaching faster than the bound
  double worst_over_bound = 0.0;  // their largest approach speed / the bound
};

// One entry per time-step change: from `step` (System::steps()) and `time` on, the step is dt.
struct StepChange {
  long step = 0;
  double time = 0.0;
  double dt = 0.0;
  double speed = 0.0;  // adaptive: the relative speed the step was set for (bound incl. margin)
};

// The step lengths of a step history (entries as System::dt_history, the last running to
// end_step): shortest, steps-weighted median and longest step taken; all `current` when no step
// was taken.
struct StepLengths {
  double min = 0.0, median = 0.0, max = 0.0;
};
StepLengths step_lengths(const std::vector<StepChange>& history, long end_step, double current);

// One touching contact now (System::contact_samples), for stress and coordination measurements.
struct ContactSample {
  std::size_t i = 0;  // particle index
  long j = 0;         // the other particle's index, or -1 - w for wall w (0 floor, 1-4 sides)
  Vec3 point;         // contact point (the middle of the overlap)
  Vec3 normal;        // unit, from j (or the wall) towards i
  double branch = 0;  // centre distance (pairs) or the centre's distance to the wall
  double fn = 0;      // elastic normal force (N): the spring alone (at rest the dashpot is idle)
};

struct Energy {
  double kinetic = 0.0;       // translational + rotational
  double gravitational = 0.0; // m g . x relative to z = 0
  double elastic = 0.0;       // normal springs of touching pairs and walls
  double total() const { return kinetic + gravitational + elastic; }
};

class System {
 public:
  System(SystemOptions options, std::vector<Material> materials, Box box);
  ~System();
  System(System&&) noexcept;
  System& operator=(System&&) noexcept;

  // Returns the new particle's index at this moment (indices change when particles are
  // reordered; ids never do: id = order of addition, 0-based).
  std::size_t add_particle(Vec3 position, Vec3 velocity, double radius, int material, int type);

  // Derives parameters and the time step, (re)builds lists, computes forces. Throws
  // InputError when the scene is invalid; sets report.refused when it would tunnel.
  TimeStepReport start();
  // Changes the time step keeping positions and full-step velocities (e.g. settle -> impact).
  void set_time_step(double dt);
  void set_max_speed(double max_speed);  // for the next start()
  // For the next start() and the adaptive step's updates after it (a scene's bed may need more
  // steps per contact than its impact: scene.hpp BedSpec::steps_per_contact).
  void set_steps_per_contact(double steps_per_contact);

  void step();
  void run(long steps);
  // Sets every velocity (and spin) to zero, keeping positions, forces and histories: kinetic
  // energy quenching, for bed preparation only (relax_bed in packing.hpp).
  void quench();

  std::size_t size() const;
  double time() const;
  double dt() const;
  long steps() const;
  const SystemOptions& options() const;
  const std::vector<Material>& materials() const;
  const Box& box() const;
  const Diagnostics& diagnostics() const;
  // The time steps since start(): the first entry is start()'s step (System::dt_history).
  const std::vector<StepChange>& dt_history() const;

  Vec3 position(std::size_t i) const;
  Vec3 velocity(std::size_t i) const;  // full-step velocity at time()
  Vec3 angular_velocity(std::size_t i) const;  // zero without friction
  double radius(std::size_t i) const;
  double mass(std::size_t i) const;
  std::uint32_t id(std::size_t i) const;
  int type(std::size_t i) const;
  int material(std::size_t i) const;

  Energy energy() const;
  std::size_t contacts() const;  // touching pairs now (walls excluded)
  std::vector<ContactSample> contact_samples() const;  // touching pairs and walls (after start)
  bool has_tangential_history() const;
  std::size_t bytes_per_particle() const;  // all per-particle and per-neighbour storage / N
  double mean_list_length() const;

  // Exact state (positions, velocities, history) for restart; load() needs the same materials,
  // box and options. Throws InputError naming the file on a bad or mismatched file.
  void save(const std::filesystem::path& file) const;
  void load(const std::filesystem::path& file);

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

}  // namespace ejecta::dem
