#include "ejecta/dem/scene.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <numbers>
#include <random>
#include <set>
#include <sstream>
#include <unordered_map>

#include <nlohmann/json.hpp>

#include "ejecta/core/atomic_file.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/core/text.hpp"
#include "ejecta/dem/packing.hpp"

namespace ejecta::dem {

namespace {

// A hash grid for non-overlap tests during random sequential addition.
struct PlacementGrid {
  double cell;
  std::unordered_map<long long, std::vector<int>> cells;
  std::vector<Vec3> pos;
  std::vector<double> rad;
  long long key(long x, long y, long z) const {
    return (static_cast<long long>(x) * 73856093LL) ^ (static_cast<long long>(y) * 19349663LL) ^
           (static_cast<long long>(z) * 83492791LL);
  }
  long idx(double v) const { return static_cast<long>(std::floor(v / cell)); }
  bool free(const Vec3& p, double r) const {
    const long cx = idx(p.x), cy = idx(p.y), cz = idx(p.z);
    for (long x = cx - 1; x <= cx + 1; ++x)
      for (long y = cy - 1; y <= cy + 1; ++y)
        for (long z = cz - 1; z <= cz + 1; ++z) {
          auto it = cells.find(key(x, y, z));
          if (it == cells.end()) continue;
          for (int j : it->second) {
            const double dx = p.x - pos[j].x, dy = p.y - pos[j].y, dz = p.z - pos[j].z;
            const double rs = r + rad[j];
            if (dx * dx + dy * dy + dz * dz < rs * rs) return false;
          }
        }
    return true;
  }
  void add(const Vec3& p, double r) {
    cells[key(idx(p.x), idx(p.y), idx(p.z))].push_back(static_cast<int>(pos.size()));
    pos.push_back(p);
    rad.push_back(r);
  }
};

}  // namespace

std::vector<Vec3> random_loose_column(const Box& box, const std::vector<double>& radii,
                                      double packing, std::uint64_t seed) {
  if (radii.empty()) return {};
  const double rmax = *std::max_element(radii.begin(), radii.end());
  double volume = 0.0;
  for (double r : radii) volume += 4.0 / 3.0 * std::numbers::pi * r * r * r;
  const double area = (box.hi.x - box.lo.x - 2 * rmax) * (box.hi.y - box.lo.y - 2 * rmax);
  if (!(area > 0.0)) throw InputError("box narrower than a grain");
  double height = volume / (packing * area) + 2 * rmax;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  PlacementGrid g{2.0 * rmax, {}, {}, {}};
  for (double r : radii) {
    for (long attempt = 0;; ++attempt) {
      if (attempt > 0 && attempt % 2000 == 0) height *= 1.05;  // crowded: grow the column
      const Vec3 p{box.lo.x + r + u(rng) * (box.hi.x - box.lo.x - 2 * r),
                   box.lo.y + r + u(rng) * (box.hi.y - box.lo.y - 2 * r),
                   box.lo.z + r + u(rng) * (height - 2 * r)};
      if (g.free(p, r)) {
        g.add(p, r);
        break;
      }
    }
  }
  return g.pos;
}

std::vector<Vec3> random_clump(double radius, double grain_radius, long grains,
                               std::uint64_t seed) {
  const double R = radius - grain_radius;
  if (grains == 1) return {{0, 0, 0}};
  const double fill = grains * std::pow(grain_radius / radius, 3);
  if (fill > 0.35)
    throw InputError("projectile: " + std::to_string(grains) +
                     " grains cannot be placed at random in the clump (packing " +
                     std::to_string(fill) + " > 0.35)");
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  PlacementGrid g{2.0 * grain_radius, {}, {}, {}};
  for (long k = 0; k < grains; ++k) {
    for (long attempt = 0;; ++attempt) {
      if (attempt > 1000000) throw InputError("projectile: cannot place the clump's grains");
      const Vec3 p{R * u(rng), R * u(rng), R * u(rng)};
      if (p.x * p.x + p.y * p.y + p.z * p.z > R * R) continue;
      if (g.free(p, grain_radius)) {
        g.add(p, grain_radius);
        break;
      }
    }
  }
  return g.pos;
}

double packing_fraction(const System& s, double z_lo, double z_hi, double inset) {
  const Box& b = s.box();
  const double x0 = b.lo.x + inset, x1 = b.hi.x - inset, y0 = b.lo.y + inset, y1 = b.hi.y - inset;
  if (!(x1 > x0 && y1 > y0 && z_hi > z_lo) || s.size() == 0) return 0.0;
  double rmax = 0.0;
  for (std::size_t i = 0; i < s.size(); ++i) rmax = std::max(rmax, s.radius(i));
  PlacementGrid g{2.0 * rmax, {}, {}, {}};
  for (std::size_t i = 0; i < s.size(); ++i) {
    const Vec3 p = s.position(i);
    if (p.z > z_lo - 2 * rmax && p.z < z_hi + 2 * rmax) g.add(p, s.radius(i));
  }
  const double vol = (x1 - x0) * (y1 - y0) * (z_hi - z_lo);
  const double h = std::max(rmax / 8.0, std::cbrt(vol / 2e6));
  long inside = 0, total = 0;
  for (double z = z_lo + h / 2; z < z_hi; z += h)
    for (double y = y0 + h / 2; y < y1; y += h)
      for (double x = x0 + h / 2; x < x1; x += h) {
        ++total;
        if (!g.free({x, y, z}, 0.0)) ++inside;
      }
  return total ? static_cast<double>(inside) / total : 0.0;
}

// ---------------------------------------------------------------------------------------------

namespace {

double max_speed(const System& s) {
  double v2 = 0.0;
  for (std::size_t i = 0; i < s.size(); ++i) {
    const Vec3 v = s.velocity(i);
    v2 = std::max(v2, v.x * v.x + v.y * v.y + v.z * v.z);
  }
  return std::sqrt(v2);
}

struct Clock {
  std::chrono::steady_clock::time_point t0 = std::chrono::steady_clock::now();
  double seconds() const {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }
};

// A phase run in segments (checkpoint slices, snapshots) reports its progress as a whole: the
// time from `origin` towards `goal`, the steps after `steps_before`.
struct ProgressFrame {
  double origin = 0.0, goal = 0.0;
  long steps_before = 0;
  bool until_at_rest = false;
};

PhaseReport run_phase(System& s, const std::string& name, const TimeStepReport& rep, double until,
                      const RunOptions& ro, const std::function<bool()>& done,
                      const ProgressFrame& frame) {
  PhaseReport ph;
  ph.name = name;
  ph.time_step = rep;
  ph.particles = static_cast<long>(s.size());
  const double t_start = s.time();
  const long steps0 = s.steps();
  Clock clock;
  double last_report = 0.0;
  while (s.time() < until - 0.5 * s.dt()) {
    // An adaptive step may grow within a chunk: then at most half the steps left at this one.
    const double left = (until - s.time()) / s.dt();
    const double chunk = s.options().adaptive_dt ? 0.5 * left : left;
    s.run(std::min<long>(200, std::max<long>(1, std::lround(chunk))));
    if (s.diagnostics().nonfinite > 0) break;
    // Progress before the stop test: a slice that ends on its first chunk (a slow machine, a
    // short checkpoint interval) still reports where it got to.
    if (ro.on_progress && clock.seconds() - last_report >= ro.progress_every_s) {
      last_report = clock.seconds();
      const double asleep = s.options().sleep_speed > 0.0 && s.size() > 0
                                ? static_cast<double>(s.diagnostics().asleep) / s.size()
                                : -1.0;
      ro.on_progress({name, s.time() - frame.origin, frame.goal - frame.origin,
                      frame.until_at_rest, frame.steps_before + s.steps() - steps0,
                      (s.steps() - steps0) * static_cast<double>(s.size()) / clock.seconds(),
                      asleep});
    }
    if (done && done()) break;
  }
  ph.steps = s.steps() - steps0;
  ph.wall_s = clock.seconds();
  ph.simulated_s = s.time() - t_start;
  ph.particle_steps_per_s = ph.wall_s > 0 ? ph.steps * static_cast<double>(s.size()) / ph.wall_s : 0;
  return ph;
}

// The magnitude of the scene's gravity (0 without the effect).
double gravity_of(const Scene& sc) {
  if (!sc.system.effects.gravity) return 0.0;
  const Vec3& g = sc.system.gravity;
  return std::sqrt(g.x * g.x + g.y * g.y + g.z * g.z);
}

}  // namespace

System make_system(const Scene& sc) { return System(sc.system, sc.materials, sc.box); }

PhaseReport prepare_bed(const Scene& sc, System& s, const RunOptions& ro,
                        std::vector<std::string>* warnings) {
  PhaseReport ph;
  ph.name = "settle";
  if (sc.bed.count < 0) return ph;
  const BedSpec& b = sc.bed;
  const double g = gravity_of(sc);
  // The bed's own steps per contact, the System's again for what follows (the impact).
  struct RestoreStepsPerContact {
    System* s = nullptr;
    double value = 0.0;
    ~RestoreStepsPerContact() {
      if (s) s->set_steps_per_contact(value);
    }
  } restore;
  if (b.steps_per_contact > 0.0) {
    restore = {&s, s.options().steps_per_contact};
    s.set_steps_per_contact(b.steps_per_contact);
  }
  auto check = [&](const TimeStepReport& rep) {
    if (warnings)
      for (const std::string& w : rep.warnings) warnings->push_back(w);
    if (rep.refused) throw InputError(sc.path.string() + ": [bed]: " + rep.warnings.back());
  };
  if (b.method == "file") {
    s.load(b.file);
    for (std::size_t i = 0; i < s.size(); ++i)
      if (s.material(i) >= static_cast<int>(sc.materials.size()))
        throw InputError(b.file.string() + ": material index beyond the scene's materials");
    s.set_max_speed(std::max(0.5, max_speed(s)));
    ph.time_step = s.start();
    check(ph.time_step);
  } else {
    const double area = (sc.box.hi.x - sc.box.lo.x) * (sc.box.hi.y - sc.box.lo.y);
    const double vg = 4.0 / 3.0 * std::numbers::pi * std::pow(b.radius, 3);
    const long n =
        b.count > 0 ? b.count : std::max(1L, std::lround(b.settled_packing * area * b.height / vg));
    std::mt19937_64 rng(sc.seed);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    std::vector<double> radii(n);
    for (double& r : radii) r = b.radius * (1.0 + b.radius_spread * u(rng));
    if (b.method == "deposit") {
      // Placed geometrically (ballistic deposition with rolling), then loaded under gravity:
      // packing and stress profile as a poured bed's, ~17x cheaper (packing.hpp, dem_bed_test).
      const auto t0 = std::chrono::steady_clock::now();
      Deposit dep = deposit_bed(sc.box, radii, {.seed = sc.seed + 1});
      double rmean = 0.0;
      for (double r : radii) rmean += r / static_cast<double>(n);
      precompress_deposit(dep.positions, sc.box, rmean, sc.materials[b.material],
                          {.scale = b.precompress, .gravity = g});
      for (long i = 0; i < n; ++i) s.add_particle(dep.positions[i], {}, radii[i], b.material, 1);
      s.set_max_speed(0.5);
      const TimeStepReport rep = s.start();
      check(rep);
      RelaxOptions relax;
      relax.max_time = b.settle_time;
      relax.settle_speed = b.settle_speed;
      if (ro.on_progress)
        relax.on_progress = [&ro](double t, double end, long steps, double rate) {
          ro.on_progress({"bed", t, end, true, steps, rate});
        };
      const RelaxReport rr = relax_bed(s, relax);
      ph.time_step = rep;
      ph.steps = rr.steps;
      ph.particles = n;
      ph.simulated_s = rr.simulated_s;
      ph.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      ph.particle_steps_per_s = rr.wall_s > 0.0 ? static_cast<double>(rr.steps) * n / rr.wall_s : 0.0;
      if (!rr.settled && warnings)
        warnings->push_back("[bed] deposit: not at rest after settle_time (fastest grain " +
                            std::to_string(rr.max_speed) + " m/s)");
      if (!b.save.empty()) s.save(b.save);
      return ph;
    }
    const std::vector<Vec3> pos = random_loose_column(sc.box, radii, b.pour_packing, sc.seed + 1);
    double htop = 0.0;
    for (long i = 0; i < n; ++i) {
      s.add_particle(pos[i], {}, radii[i], b.material, 1);
      htop = std::max(htop, pos[i].z - sc.box.lo.z);
    }
    // The fastest grain lands at sqrt(2 g h) (margin for the bed's rebound).
    s.set_max_speed(std::max(0.5, 1.5 * std::sqrt(2.0 * g * htop)));
    const TimeStepReport rep = s.start();
    check(rep);
    long checks = 0;
    const double t0 = s.time();
    ph = run_phase(
        s, "settle", rep, t0 + b.settle_time, ro,
        [&] {
          // Settled: the fastest grain slower than settle_speed (checked every 1000 steps).
          return (++checks % 5 == 0) && s.time() > 0.05 && max_speed(s) < b.settle_speed;
        },
        {t0, t0 + b.settle_time, 0, true});
  }
  if (!b.save.empty()) s.save(b.save);
  return ph;
}

double add_projectile(const Scene& sc, System& s) {
  const ProjectileSpec& p = sc.projectile;
  double bed_top = sc.box.lo.z;
  for (std::size_t i = 0; i < s.size(); ++i) {
    const Vec3 x = s.position(i);
    const double dx = x.x - p.impact_x, dy = x.y - p.impact_y;
    if (s.type(i) == 1 && dx * dx + dy * dy <= p.radius * p.radius) bed_top = std::max(bed_top, x.z);
  }
  if (!p.enabled) return bed_top;
  const double rg = p.grains == 1 ? p.radius : p.grain_radius;
  const double zc = bed_top + (s.size() ? sc.bed.radius : 0.0) + p.gap + p.radius;
  for (const Vec3& q : random_clump(p.radius, rg, p.grains, sc.seed + 2))
    s.add_particle({p.impact_x + q.x, p.impact_y + q.y, zc + q.z}, p.velocity, rg, p.material, 2);
  return bed_top;
}

// The checkpoint record's (de)serialisation (nlohmann's field-by-field macros; here, beside the
// types, so that argument-dependent lookup finds them).
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE(TimeStepReport, dt, limited_by, contact_time,
                                   hertz_elastic_time, rayleigh_time, steps_per_contact,
                                   max_step_over_radius, bar_wave_speed, max_overlap_estimate,
                                   skin, max_speed, release_speed, initial_overlap, warnings,
                                   adaptive, rest_dt)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE(PhaseReport, name, time_step, steps, particles, wall_s,
                                   particle_steps_per_s, simulated_s)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE(SnapshotInfo, t_s, step, file, axis_x, axis_y, bed_top_z,
                                   band_particles)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE(Diagnostics, steps, rebuilds, reorders, overlap_events,
                                   worst_overlap, supersonic_events, fastest_approach, fast_moves,
                                   nonfinite, asleep, wakeups, asleep_particle_steps, wall_s,
                                   rebuild_s, dt_min, dt_median, dt_max, dt_updates, over_bound,
                                   worst_over_bound)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE(StepChange, step, time, dt, speed)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(StressBin, depth, grains, coordination, sigma_zz,
                                                mean_force, hydrostatic)
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(StressProfile, surface, bulk_packing,
                                                coordination, bins)

namespace {

// ---------------------------------------------------------------------------------------------
// Checkpoints (RunOptions::checkpoint): the System's state file and, beside it, a JSON of what
// run_scene needs to go on. The JSON is written after the state and records the state's time, so
// a run stopped between the two writes is caught (the checkpoint is then ignored, with a
// warning, and the run starts over).

struct Checkpoint {
  std::string scene;  // scene_key of the scene it belongs to
  double state_time = 0.0;
  long state_steps = 0;  // of the state file written with it
  std::string phase;  // "bed": prepared, projectile not added; "impact": under way
  double t_release = 0.0;
  long step_release = 0;
  double bed_top = 0.0;
  double settled_packing = 0.0;
  double impact_max_speed = 0.0;
  PhaseReport settle;
  bool has_settle = false;
  PhaseReport impact;  // accumulated so far
  std::vector<SnapshotInfo> snapshots;
  // The impact's diagnostics and step history so far (System clock), so that a resumed run
  // reports the whole impact's. Absent from older records: read as none.
  Diagnostics impact_diagnostics;
  std::vector<StepChange> impact_dt_history;
  StressProfile bed_profile;  // absent from older records: none
};
NLOHMANN_DEFINE_TYPE_NON_INTRUSIVE_WITH_DEFAULT(Checkpoint, scene, state_time, state_steps, phase,
                                                t_release, step_release, bed_top, settled_packing,
                                                impact_max_speed, settle, has_settle, impact,
                                                snapshots, impact_diagnostics, impact_dt_history,
                                                bed_profile)

// The impact's diagnostics and step history so far: `before` (saved with the checkpoint the run
// resumed from; none otherwise), then what `s` counted since `at_start`, its diagnostics just
// after the impact's start(): a System's steps, rebuilds and wall time add up over its life, its
// per-contact counts, their extremes and its step history restart at start() (Diagnostics).
Diagnostics impact_diagnostics(const Diagnostics& before,
                               const std::vector<StepChange>& before_history,
                               const Diagnostics& at_start, const System& s,
                               std::vector<StepChange>& history) {
  const Diagnostics& now = s.diagnostics();
  Diagnostics d = now;
  d.steps = before.steps + now.steps - at_start.steps;
  d.rebuilds = before.rebuilds + now.rebuilds - at_start.rebuilds;
  d.reorders = before.reorders + now.reorders - at_start.reorders;
  d.wall_s = before.wall_s + now.wall_s - at_start.wall_s;
  d.rebuild_s = before.rebuild_s + now.rebuild_s - at_start.rebuild_s;
  d.overlap_events += before.overlap_events;
  d.worst_overlap = std::max(d.worst_overlap, before.worst_overlap);
  d.supersonic_events += before.supersonic_events;
  d.fastest_approach = std::max(d.fastest_approach, before.fastest_approach);
  d.fast_moves += before.fast_moves;
  d.nonfinite += before.nonfinite;
  d.wakeups += before.wakeups;
  d.asleep_particle_steps += before.asleep_particle_steps;
  d.dt_updates += before.dt_updates;
  d.over_bound += before.over_bound;
  d.worst_over_bound = std::max(d.worst_over_bound, before.worst_over_bound);
  history = before_history;
  const std::vector<StepChange>& since = s.dt_history();
  for (std::size_t k = 0; k < since.size(); ++k)  // the resumed start() repeats the step it had
    if (k > 0 || history.empty() || since[k].dt != history.back().dt) history.push_back(since[k]);
  const StepLengths l = step_lengths(history, s.steps(), s.dt());
  d.dt_min = l.min;
  d.dt_median = l.median;
  d.dt_max = l.max;
  return d;
}

// Identifies the scene a checkpoint belongs to: its file's text (or name and path).
std::string scene_key(const Scene& sc) {
  std::string text = sc.name + "|" + sc.path.string();
  std::ifstream in(sc.path, std::ios::binary);
  if (in) text.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  return std::to_string(std::hash<std::string>{}(text));
}

std::filesystem::path checkpoint_meta(const std::filesystem::path& state) {
  return state.string() + ".json";
}

void save_checkpoint(const Scene& sc, const System& s, Checkpoint c,
                     const std::filesystem::path& state) {
  if (state.has_parent_path()) std::filesystem::create_directories(state.parent_path());
  s.save(state);
  c.scene = scene_key(sc);
  c.state_time = s.time();
  c.state_steps = s.steps();
  write_file_atomic(checkpoint_meta(state), nlohmann::json(c).dump(1) + "\n");
}

// Loads a checkpoint of this scene into `s`; nullopt (with a warning when one was found but does
// not fit) when there is none to resume from.
std::optional<Checkpoint> load_checkpoint(const Scene& sc, System& s,
                                          const std::filesystem::path& state,
                                          std::vector<std::string>& warnings) {
  std::error_code ec;
  if (!std::filesystem::exists(state, ec) || !std::filesystem::exists(checkpoint_meta(state), ec))
    return std::nullopt;
  try {
    std::ifstream in(checkpoint_meta(state));
    const Checkpoint c = nlohmann::json::parse(in).get<Checkpoint>();
    if (c.scene != scene_key(sc)) {
      warnings.push_back(state.string() + ": a checkpoint of another scene (or an edited one): "
                         "not resumed, the run starts over");
      return std::nullopt;
    }
    s.load(state);
    if (s.time() != c.state_time || s.steps() != c.state_steps) {
      warnings.push_back(state.string() + ": state and checkpoint record disagree (stopped while "
                         "writing?): not resumed, the run starts over");
      s = make_system(sc);
      return std::nullopt;
    }
    return c;
  } catch (const std::exception& e) {
    warnings.push_back(state.string() + ": checkpoint unreadable (" + one_line(e.what()) +
                       "): not resumed, the run starts over");
    s = make_system(sc);
    return std::nullopt;
  }
}

void remove_checkpoint(const std::filesystem::path& state) {
  std::error_code ec;
  std::filesystem::remove(state, ec);
  std::filesystem::remove(checkpoint_meta(state), ec);
}

}  // namespace

SnapshotInfo write_snapshot(const Scene& sc, const System& s, double t_s, long step,
                            double bed_top_z, const RunOptions& ro) {
  SnapshotInfo info;
  info.t_s = t_s;
  info.step = step;
  info.axis_x = sc.projectile.impact_x;
  info.axis_y = sc.projectile.impact_y;
  info.bed_top_z = bed_top_z;
  for (std::size_t i = 0; i < s.size(); ++i) {
    const double h = s.position(i).z - sc.box.lo.z;
    if (h >= 0.083 && h < 0.120) ++info.band_particles;
  }
  if (ro.write_snapshots && !ro.out_dir.empty()) {
    char name[64];
    std::snprintf(name, sizeof name, "dump.%08ld.txt%s", info.step, sc.gzip ? ".gz" : "");
    info.file = ro.out_dir / name;
    write_dump(s, info.step, info.file, sc.gzip);
  }
  return info;
}

SceneResult run_scene(const Scene& sc, const RunOptions& ro) {
  if (sc.kinematic.enabled) return run_kinematic_scene(sc, ro);
  SceneResult res;
  System s = make_system(sc);
  const ProjectileSpec& p = sc.projectile;
  const bool checkpointing = !ro.checkpoint.empty();
  std::optional<Checkpoint> resume;
  if (checkpointing) resume = load_checkpoint(sc, s, ro.checkpoint, res.warnings);
  Checkpoint cp;
  if (resume) {
    cp = *resume;
    res.resumed = true;
    if (cp.has_settle) res.phases.push_back(cp.settle);
    res.settled_packing = cp.settled_packing;
    res.bed_profile = cp.bed_profile;
  } else {
    try {
      const PhaseReport settle = prepare_bed(sc, s, ro, &res.warnings);
      if (sc.bed.count >= 0) {
        res.phases.push_back(settle);
        cp.settle = settle;
        cp.has_settle = true;
      }
    } catch (const InputError& e) {
      if (std::string(e.what()).find("tunnel") == std::string::npos) throw;
      res.status = "refused";
      res.message = e.what();
      return res;
    }
    if (sc.bed.count >= 0) {
      // Bulk packing of the settled bed: away from floor, walls and surface by 3 diameters.
      double top = sc.box.lo.z;
      for (std::size_t i = 0; i < s.size(); ++i) top = std::max(top, s.position(i).z);
      const double d = 2.0 * sc.bed.radius;
      res.settled_packing = packing_fraction(s, sc.box.lo.z + 3 * d, top - 3 * d, 3 * d);
      res.bed_profile = stress_profile(s, 4, 3 * d, 2 * d, gravity_of(sc));
    }
    cp.phase = "bed";
    cp.settled_packing = res.settled_packing;
    cp.bed_profile = res.bed_profile;
    cp.t_release = s.time();
    cp.step_release = s.steps();
    if (checkpointing) save_checkpoint(sc, s, cp, ro.checkpoint);
  }
  const double t_release = cp.t_release;
  const long step_release = cp.step_release;
  if (cp.phase == "bed") {
    cp.bed_top = add_projectile(sc, s);
    const double vimp = p.enabled ? std::sqrt(p.velocity.x * p.velocity.x +
                                              p.velocity.y * p.velocity.y +
                                              p.velocity.z * p.velocity.z)
                                  : 0.0;
    cp.impact_max_speed = std::max({vimp, 0.5, max_speed(s)});
  }
  const double bed_top = cp.bed_top;
  res.bed_top_z = bed_top;
  // The same speed bound on resume: the same time step, so the run continues the same trajectory.
  s.set_max_speed(cp.impact_max_speed);
  const TimeStepReport rep = s.start();
  const Diagnostics at_start = s.diagnostics();
  const Diagnostics before = cp.impact_diagnostics;
  const std::vector<StepChange> before_history = cp.impact_dt_history;
  auto checkpoint = [&] {
    cp.impact_diagnostics = impact_diagnostics(before, before_history, at_start, s,
                                               cp.impact_dt_history);
    save_checkpoint(sc, s, cp, ro.checkpoint);
  };
  for (const std::string& w : rep.warnings) res.warnings.push_back(w);
  if (rep.refused) {
    if (checkpointing) remove_checkpoint(ro.checkpoint);  // a refused run leaves nothing behind
    res.status = "refused";
    res.message = rep.warnings.back();
    return res;
  }
  res.particles = static_cast<long>(s.size());

  // Impact: run to each snapshot time, write, call the hook.
  PhaseReport& impact = cp.impact;
  impact.name = "impact";
  impact.time_step = rep;
  impact.particles = res.particles;
  cp.phase = "impact";
  if (ro.write_snapshots && !ro.out_dir.empty()) std::filesystem::create_directories(ro.out_dir);
  // Snapshots written before a resume: handed to the hook again, from their files.
  for (const SnapshotInfo& info : cp.snapshots) {
    if (ro.on_snapshot) ro.on_snapshot(info, s);
    res.snapshots.push_back(info);
  }
  std::vector<double> times = sc.times_ms;
  if (times.empty()) times.push_back(0.0);
  for (std::size_t k = cp.snapshots.size(); k < times.size(); ++k) {
    const double until = t_release + times[k] * 1e-3;
    // In slices of checkpoint_every_s of wall time, the state saved after each.
    while (s.time() < until - 0.5 * s.dt() && s.diagnostics().nonfinite == 0) {
      Clock slice;
      const PhaseReport part = run_phase(
          s, "impact", rep, until, ro,
          [&] { return checkpointing && slice.seconds() > ro.checkpoint_every_s; },
          {t_release, t_release + times.back() * 1e-3, impact.steps});
      impact.steps += part.steps;
      impact.wall_s += part.wall_s;
      impact.simulated_s += part.simulated_s;
      if (checkpointing && s.time() < until - 0.5 * s.dt() && s.diagnostics().nonfinite == 0)
        checkpoint();
    }
    if (s.diagnostics().nonfinite > 0) {
      res.status = "nonfinite";
      res.message = "a particle position became non-finite";
      break;
    }
    const SnapshotInfo info =
        write_snapshot(sc, s, s.time() - t_release, s.steps() - step_release, bed_top, ro);
    if (ro.on_snapshot) ro.on_snapshot(info, s);
    res.snapshots.push_back(info);
    cp.snapshots.push_back(info);
    if (checkpointing && k + 1 < times.size()) checkpoint();
  }
  if (checkpointing) remove_checkpoint(ro.checkpoint);
  impact.particle_steps_per_s =
      impact.wall_s > 0 ? impact.steps * static_cast<double>(s.size()) / impact.wall_s : 0.0;
  res.phases.push_back(impact);
  res.diagnostics = impact_diagnostics(before, before_history, at_start, s, res.dt_history);
  for (StepChange& c : res.dt_history) c.time -= t_release, c.step -= step_release;
  res.bytes_per_particle = s.bytes_per_particle();
  return res;
}

}  // namespace ejecta::dem
