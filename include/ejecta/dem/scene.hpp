// DEM scenes: a TOML file that names the materials, the box, the bed, the projectile, the
// effects to simulate and the snapshot times (scenes/paper_scaled.toml is the annotated example).
//
// Every key, with its type, default, unit and range, is in docs/scene-toml.md ("DEM scene").
//
// load_scene validates everything (config.hpp) and throws InputError naming the file and the key,
// an unknown key among them.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "ejecta/dem/kinematic.hpp"
#include "ejecta/dem/packing.hpp"
#include "ejecta/dem/system.hpp"

namespace ejecta::dem {

struct BedSpec {
  int material = 0;
  double radius = 0.7e-3;
  double radius_spread = 0.0;
  double height = 0.07;      // settled bed height (m), used when count == 0
  long count = 0;
  std::string method = "pour";
  std::filesystem::path file;  // method = "file"
  std::filesystem::path save;  // optional: write the settled bed here
  double pour_packing = 0.3;   // packing fraction of the random loose column before settling
  double settled_packing = 0.6;  // assumed to turn `height` into a grain count
  double settle_time = 0.5;
  double settle_speed = 0.01;
  // method = "deposit": the settlement given before relaxing, in units of the Hertz mean-field
  // elastic one (packing.hpp precompress_deposit; 0: none).
  double precompress = 1.5;
  // Steps per contact while the bed settles (0: [simulation]'s). A deep bed of soft grains has
  // a stability limit of its own: its static contacts are stiffer than the collision the step is
  // chosen for, and a grain's whole contact network damps a mode faster than one contact; past
  // the limit the bottom of the bed comes to rest carrying less of its weight (README, DEM).
  double steps_per_contact = 0.0;
};

struct ProjectileSpec {
  bool enabled = true;
  int material = 0;
  double radius = 0.013;
  double grain_radius = 0.7e-3;
  long grains = 1000;
  Vec3 velocity{0, 0, -100};
  double impact_x = 0.0, impact_y = 0.0;
  double gap = 0.002;
};

struct Scene {
  std::filesystem::path path;
  std::string name;
  SystemOptions system;
  std::vector<Material> materials;
  Box box;
  BedSpec bed;
  ProjectileSpec projectile;
  KinematicSpec kinematic;  // enabled: the kinematic curtain mode
  std::vector<double> times_ms;
  bool gzip = false;
  std::uint64_t seed = 1;
};

Scene load_scene(const std::filesystem::path& file);
Scene parse_scene(const std::string& text, const std::filesystem::path& origin);

// The keys parse_scene accepts, dotted as config::Schema::keys() writes them.
std::vector<std::string> scene_keys();

// Grains of a random loose column: non-overlapping, inside the box walls, z from the floor up,
// placed by random sequential addition at `packing` (<= 0.35).
std::vector<Vec3> random_loose_column(const Box& box, const std::vector<double>& radii,
                                      double packing, std::uint64_t seed);
// Non-overlapping grain centres inside a sphere of `radius` (centre at the origin).
std::vector<Vec3> random_clump(double radius, double grain_radius, long grains,
                               std::uint64_t seed);

// Packing fraction of the grains whose centres lie in [z_lo, z_hi] x the box inset by `inset`
// (sampled on a grid of points: the fraction of points inside a grain).
double packing_fraction(const System& s, double z_lo, double z_hi, double inset);

struct SnapshotInfo {
  double t_s = 0.0;       // after release
  long step = 0;          // steps since release
  std::filesystem::path file;
  double axis_x = 0.0, axis_y = 0.0;  // impact point
  double bed_top_z = 0.0;             // highest bed-grain centre within the projectile radius
  long band_particles = 0;            // grains with 83 mm <= z - z_floor < 120 mm
};

// Where a running phase stands, for a progress line.
struct Progress {
  std::string phase;               // "bed" (deposit relaxing), "settle" (pour), "impact"
  double t = 0.0;                  // simulated time into the phase (s)
  double end = 0.0;                // the phase's end from the same origin (s)
  bool until_at_rest = false;      // the phase stops when the bed is at rest: `end` is at most
  long steps = 0;                  // steps into the phase (a resumed impact: since the release)
  double particle_steps_per_s = 0.0;  // since the last checkpoint or snapshot
  double asleep_fraction = -1.0;      // grains asleep now; -1 when sleeping is off
};

struct RunOptions {
  std::filesystem::path out_dir;        // snapshots go here (empty: none written)
  bool write_snapshots = true;
  // Called after each snapshot is written (the particle analysis hooks in here).
  std::function<void(const SnapshotInfo&, const System&)> on_snapshot;
  // Called every progress_every_s of wall time (at most every 200 steps; the bed's relaxation:
  // at each of its 2 ms checks).
  std::function<void(const Progress&)> on_progress;
  double progress_every_s = 0.5;
  // Checkpoint and restart (empty: none). The state goes to `checkpoint` (System::save) and what
  // the run needs to go on to `checkpoint` + ".json": once the bed is prepared, every
  // checkpoint_every_s of wall time during the impact and after each snapshot. A run that finds
  // a checkpoint of the same scene resumes from it: the bed is not prepared again, the snapshots
  // already written are handed to on_snapshot again (from their files), the impact goes on from
  // the saved state. Both files are removed when the run ends. Diagnostics count from the resume.
  std::filesystem::path checkpoint;
  double checkpoint_every_s = 300.0;
};

struct PhaseReport {
  std::string name;  // "settle", "impact"
  TimeStepReport time_step;
  long steps = 0;
  long particles = 0;
  double wall_s = 0.0;
  double particle_steps_per_s = 0.0;
  double simulated_s = 0.0;
};

struct SceneResult {
  std::string status = "ok";  // "ok", "refused" (tunnelling), "nonfinite"
  std::string message;
  bool resumed = false;       // went on from RunOptions::checkpoint
  std::vector<PhaseReport> phases;
  std::vector<SnapshotInfo> snapshots;
  // The impact's, from its start to the last snapshot, across resumes: a resumed run reports
  // what an uninterrupted one would (its rebuild count may differ by the restart's rebuild).
  Diagnostics diagnostics;
  // The impact's time steps (System::dt_history; time and step counted from the release).
  std::vector<StepChange> dt_history;
  std::vector<std::string> warnings;
  long particles = 0;
  // The System's per-particle and per-neighbour storage over its particles at the end (bytes).
  std::size_t bytes_per_particle = 0;
  double bed_top_z = 0.0;
  double settled_packing = 0.0;  // bulk packing fraction of the bed after settling
  // The prepared bed's packing, coordination and vertical stress by depth quarter (packing.hpp
  // stress_profile: 3 diameters in from the side walls, 2 above the floor).
  StressProfile bed_profile;
};

// Runs the scene: the DEM (bed, projectile, impact), or the kinematic curtain mode when
// scene.kinematic.enabled (run_kinematic_scene: the same snapshots and SnapshotInfo; its "impact"
// phase reports a 1 us clock as dt, the dumps' TIMESTEP being the time in us; with collisions a
// "collisions" phase reports the System's own time step and throughput).
SceneResult run_scene(const Scene& scene, const RunOptions& options);
SceneResult run_kinematic_scene(const Scene& scene, const RunOptions& options);
// The kinematic flight of given launches (sorted by time) instead of the scene's own draw: the
// same collisions, snapshots and report. `friction`: the collisions with Coulomb friction (the
// scene's own kinematic mode collides without it).
SceneResult run_kinematic_launches(const Scene& scene, const std::vector<Launch>& launches,
                                   const RunOptions& options, bool friction = false);

// The steps of run_scene, for tests and tools: the empty system of a scene; the bed poured and
// settled (or loaded) into it, returning the settle phase (steps 0 when loaded); the projectile
// placed above the bed (returns the bed-top height used, the highest bed-grain centre within
// the projectile radius of the impact point).
System make_system(const Scene& scene);
PhaseReport prepare_bed(const Scene& scene, System& s, const RunOptions& options,
                        std::vector<std::string>* warnings);
double add_projectile(const Scene& scene, System& s);

// One snapshot of a run: counts the band's grains (83 mm <= z - z_floor < 120 mm) and, when
// `ro` writes snapshots, writes dump.<step>.txt[.gz] into ro.out_dir (write_dump). The DEM and
// the kinematic curtain share it, so their snapshots are alike.
SnapshotInfo write_snapshot(const Scene& scene, const System& s, double t_s, long step,
                            double bed_top_z, const RunOptions& ro);

// Writes `s` as a LIGGGHTS `dump custom` file (ITEM: TIMESTEP / NUMBER OF ATOMS / BOX BOUNDS ff
// ff mm / ATOMS id type x y z vx vy vz radius, SI, sorted by id, ids 1-based), gzip when asked.
// Written to a temporary name and renamed: never half-written.
void write_dump(const System& s, long step, const std::filesystem::path& file, bool gzip);

}  // namespace ejecta::dem
