// The adaptive time step against the fixed one on a whole impact: wall time, steps, rebuilds, the
// step's history and the outcome (ejected mass, crater depth, theta_c and grains per box of the
// docs/method.md 12 analysis at the scene's snapshot times), side by side from one prepared bed.
//
//   build-dem/bench/dem_adaptive_bench [--scene FILE] [--ms T] [--threads K] [--bed deposit|scene]
//                                      [--cases fixed,adaptive,shifted] [--window MS] [--skin M]
//                                      [--bed-file FILE (kept; reused when it exists)]
//                                      [--settle S (s simulated at most for the bed)]
//
// Defaults: scenes/bench/bed_50k_2mm.toml (50,000 grains of 2 mm in the paper's box, 100 m/s), its
// bed deposited geometrically (cheaper than its pour; the same bed for every case), to 80 ms on
// 2 threads. "shifted" is the fixed step with the projectile 1 um to the side: the chaotic spread
// the adaptive run is to be compared with. Per window (--window ms) each case also prints its
// steps, rebuilds per 1000 steps, step, fastest grain and grains above the box top: where the
// rebuilds and the step go.
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "ejecta/analysis/particles.hpp"
#include "ejecta/dem/scene.hpp"

using namespace ejecta::dem;

namespace {

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

double norm(const Vec3& v) { return std::sqrt(v.x * v.x + v.y * v.y + v.z * v.z); }

struct Snap {
  double t_ms = 0;
  double ejected_mass = 0;  // bed grains more than a diameter above the bed top (kg)
  double crater_depth = 0;  // bed top - highest resting bed grain within the projectile radius (m)
  std::optional<double> theta;  // none when the analysis fitted none (sparse, or a failed fit)
  double grains_per_box = 0;
  int band = 0;
  std::string status;
};

struct Window {
  double t_ms = 0, wall = 0;  // wall: stepping this window (s)
  long steps = 0, rebuilds = 0;
  double dt = 0, fastest = 0;
  long above_top = 0;
};

struct CaseResult {
  std::string name;
  double wall = 0;
  long steps = 0, particles = 0;
  Diagnostics diag;
  std::vector<Snap> snaps;
  std::vector<Window> windows;
  std::vector<StepChange> history;
};

CaseResult run_case(const Scene& base, const std::string& name, const std::filesystem::path& bed,
                    double t_end_ms, double window_ms, const std::filesystem::path& tmp) {
  Scene sc = base;
  sc.system.adaptive_dt = name.rfind("adaptive", 0) == 0;
  if (name == "shifted") sc.projectile.impact_x += 1e-6;
  System s = make_system(sc);
  s.load(bed);
  const double top = add_projectile(sc, s);
  double vmax = 0.5;
  for (std::size_t i = 0; i < s.size(); ++i) vmax = std::max(vmax, norm(s.velocity(i)));
  s.set_max_speed(vmax);
  const TimeStepReport rep = s.start();
  CaseResult r;
  r.name = name;
  r.particles = static_cast<long>(s.size());
  if (rep.refused) {
    std::printf("%s: refused\n", name.c_str());
    return r;
  }
  const double t0 = s.time();
  std::vector<double> snaps;
  for (double t : sc.times_ms)
    if (t <= t_end_ms) snaps.push_back(t);
  if (snaps.empty() || snaps.back() < t_end_ms) snaps.push_back(t_end_ms);
  std::size_t next_snap = 0;
  const auto c0 = std::chrono::steady_clock::now();
  double wall_in_analysis = 0;
  for (double tw = window_ms; next_snap < snaps.size(); tw += window_ms) {
    const double until = std::min(tw, snaps[next_snap]);
    const long st0 = s.steps(), rb0 = s.diagnostics().rebuilds;
    const auto w0 = std::chrono::steady_clock::now();
    while (s.time() - t0 < until * 1e-3 - 0.5 * s.dt()) s.step();
    Window w;
    w.wall = seconds_since(w0);
    w.t_ms = (s.time() - t0) * 1e3;
    w.steps = s.steps() - st0;
    w.rebuilds = s.diagnostics().rebuilds - rb0;
    w.dt = s.dt();
    for (std::size_t i = 0; i < s.size(); ++i) {
      w.fastest = std::max(w.fastest, norm(s.velocity(i)));
      w.above_top += s.position(i).z > sc.box.hi.z;
    }
    r.windows.push_back(w);
    std::fprintf(stderr, "%s %.2f ms: %ld steps, %ld rebuilds, dt %.3g s, %.1f s wall\n",
                 name.c_str(), w.t_ms, w.steps, w.rebuilds, w.dt, w.wall);
    if (until < tw) tw = until;  // a snapshot inside the window: the window restarts there
    if (until != snaps[next_snap]) continue;
    const auto a0 = std::chrono::steady_clock::now();
    Snap sn;
    sn.t_ms = (s.time() - t0) * 1e3;
    double surface = sc.box.lo.z;
    for (std::size_t i = 0; i < s.size(); ++i) {
      if (s.type(i) != 1) continue;
      const Vec3 p = s.position(i);
      if (p.z > top + 2 * sc.bed.radius) sn.ejected_mass += s.mass(i);
      const double dx = p.x - sc.projectile.impact_x, dy = p.y - sc.projectile.impact_y;
      if (dx * dx + dy * dy < sc.projectile.radius * sc.projectile.radius &&
          norm(s.velocity(i)) < 0.5 && p.z < top + 2 * sc.bed.radius)
        surface = std::max(surface, p.z);
    }
    sn.crater_depth = top - surface;
    const std::filesystem::path dump = tmp / (name + ".dump");
    write_dump(s, s.steps(), dump, false);
    const auto snapshot = ejecta::read_dump(dump).front();
    const ejecta::ParticleAnalysis a = ejecta::analyse_particles(
        snapshot, {sc.projectile.impact_x, sc.projectile.impact_y, top}, {});
    sn.theta = a.theta_rad;
    sn.grains_per_box = a.grains_per_box;
    sn.band = a.particles;
    sn.status = a.status;
    r.snaps.push_back(sn);
    wall_in_analysis += seconds_since(a0);
    ++next_snap;
  }
  r.wall = seconds_since(c0) - wall_in_analysis;
  r.steps = s.diagnostics().steps;
  r.diag = s.diagnostics();
  r.history = s.dt_history();
  return r;
}

}  // namespace

int main(int argc, char** argv) {
  std::filesystem::path scene_file =
      std::filesystem::path(EJECTA_SOURCE_DIR) / "scenes" / "bench" / "bed_50k_2mm.toml";
  double t_end_ms = 80.0, window_ms = 5.0;
  int threads = 2;
  std::string bed_method = "deposit", cases = "fixed,adaptive,shifted";
  double skin = 0.0;  // the impact's Verlet skin (m); 0 = the engine's choice
  std::filesystem::path bed_file;  // keep the prepared bed here (and reuse it when it exists)
  double settle = 0.0;  // > 0: at most this long (s simulated) to settle or relax the bed
  for (int i = 1; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--scene")) scene_file = argv[i + 1];
    else if (!std::strcmp(argv[i], "--ms")) t_end_ms = std::atof(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--threads")) threads = std::atoi(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--bed")) bed_method = argv[i + 1];
    else if (!std::strcmp(argv[i], "--cases")) cases = argv[i + 1];
    else if (!std::strcmp(argv[i], "--window")) window_ms = std::atof(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--skin")) skin = std::atof(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--bed-file")) bed_file = argv[i + 1];
    else if (!std::strcmp(argv[i], "--settle")) settle = std::atof(argv[i + 1]);
  }
  Scene sc = load_scene(scene_file);
  sc.system.threads = threads;
  if (bed_method == "deposit") sc.bed.method = "deposit";
  if (settle > 0.0) sc.bed.settle_time = settle;
  const std::filesystem::path tmp =
      std::filesystem::temp_directory_path() / ("dem_adaptive_bench_" + std::to_string(::getpid()));
  std::filesystem::create_directories(tmp);
  const std::filesystem::path bed = bed_file.empty() ? tmp / "bed.state" : bed_file;
  Scene impact_scene = sc;
  impact_scene.system.skin = skin;
  if (!bed_file.empty() && std::filesystem::exists(bed_file)) {
    std::printf("scene %s, %d threads; bed from %s\n", sc.name.c_str(), threads,
                bed_file.string().c_str());
  } else {
    System s = make_system(sc);
    const auto t0 = std::chrono::steady_clock::now();
    const PhaseReport ph = prepare_bed(sc, s, {}, nullptr);
    s.save(bed);
    std::printf("scene %s, %d threads; bed: %zu grains of %.2g mm (%s), %.3f s simulated in %ld "
                "steps (dt %.3g s, %.3g particle-steps/s), %.1f s wall\n",
                sc.name.c_str(), threads, s.size(), sc.bed.radius * 1e3, sc.bed.method.c_str(),
                ph.simulated_s, ph.steps, ph.time_step.dt, ph.particle_steps_per_s,
                seconds_since(t0));
    std::fflush(stdout);
  }
  std::vector<CaseResult> results;
  std::stringstream list(cases);
  for (std::string c; std::getline(list, c, ',');) {
    results.push_back(run_case(impact_scene, c, bed, t_end_ms, window_ms, tmp));
    const CaseResult& r = results.back();
    std::printf("%s done: %.1f s wall\n", c.c_str(), r.wall);
    std::fflush(stdout);
  }
  std::printf("\nImpact to %.0f ms (wall: the stepping alone, analysis excluded)\n\n", t_end_ms);
  std::printf("| case | wall (s) | in rebuilds (s) | steps | rebuilds | particle-steps/s | dt min "
              "/ median / max (us) | over bound (worst) | fast moves |\n"
              "|---|---|---|---|---|---|---|---|---|\n");
  for (const CaseResult& r : results)
    std::printf("| %s | %.1f | %.1f | %ld | %ld | %.3g | %.3g / %.3g / %.3g | %ld (%.2f) | %ld |\n",
                r.name.c_str(), r.wall, r.diag.rebuild_s, r.steps, r.diag.rebuilds,
                r.wall > 0 ? r.steps * static_cast<double>(r.particles) / r.wall : 0.0,
                r.diag.dt_min * 1e6, r.diag.dt_median * 1e6, r.diag.dt_max * 1e6,
                r.diag.over_bound, r.diag.worst_over_bound, r.diag.fast_moves);
  std::printf("\n| case | t (ms) | ejected mass (g) | crater depth (mm) | theta_c (rad) | grains "
              "per box | band grains | status |\n|---|---|---|---|---|---|---|---|\n");
  for (const CaseResult& r : results)
    for (const Snap& s : r.snaps) {
      char theta[32] = "-";
      if (s.theta) std::snprintf(theta, sizeof theta, "%.4g", *s.theta);
      std::printf("| %s | %.1f | %.4g | %.2f | %s | %.3g | %d | %s |\n", r.name.c_str(), s.t_ms,
                  s.ejected_mass * 1e3, s.crater_depth * 1e3, theta, s.grains_per_box, s.band,
                  s.status.c_str());
    }
  for (const CaseResult& r : results) {
    std::printf("\n%s, per window:\n| t (ms) | wall (s) | steps | rebuilds / 1000 steps | dt "
                "(us) | fastest grain (m/s) | above the box top |\n|---|---|---|---|---|---|---|\n",
                r.name.c_str());
    for (const Window& w : r.windows)
      std::printf("| %.2f | %.1f | %ld | %.1f | %.3g | %.3g | %ld |\n", w.t_ms, w.wall, w.steps,
                  w.steps ? 1000.0 * w.rebuilds / w.steps : 0.0, w.dt * 1e6, w.fastest,
                  w.above_top);
  }
  std::filesystem::remove_all(tmp);
  return 0;
}
