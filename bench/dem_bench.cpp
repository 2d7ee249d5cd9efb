// DEM throughput: particle-steps per second on scenes/paper_scaled_dem.toml's physics, settled bed
// and during the 100 m/s impact, 1 and 2 threads, memory per particle, and the cost of each effect.
//
//   build-dem/bench/dem_bench [--grains N] [--radius R] [--settle S] [--steps K] [--bed FILE]
//                             [--cases 0,2,...]
//
// Defaults match the LIGGGHTS runs of bench/dem_compare.sh: 50,000 grains of 2 mm in the
// 20 x 20 cm box (the paper's material), so the rows compare side by side with its table. The bed
// is poured and settled once (S simulated seconds), saved, and every row starts from that saved
// state.
// --bed FILE keeps that state: a later run (another build, for an A/B comparison) loads it instead
// of pouring again. --cases picks rows of the table by index (0-based).
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <iterator>
#include <string>
#include <vector>

#include "ejecta/dem/scene.hpp"

using namespace ejecta::dem;

namespace {

struct Row {
  double rate = 0;  // particle-steps/s
  long steps = 0;
  long particles = 0;
  double dt = 0;
  long rebuilds = 0;
  double rebuild_share = 0;  // of the steps' time, in neighbour-list rebuilds and reorders
  std::size_t bytes = 0;
  double list = 0;
  double asleep = 0;  // of the timed particle-steps, not integrated (sleeping rows)
};

Row measure(const Scene& sc, const std::filesystem::path& bed, bool impact, int threads, long steps,
            Effects effects, double sleep_speed) {
  Scene s2 = sc;
  s2.system.threads = threads;
  s2.system.effects = effects;
  s2.system.sleep_speed = sleep_speed;
  System s = make_system(s2);
  s.load(bed);
  double vmax = 0.5;
  if (impact) {
    add_projectile(s2, s);
    vmax = 100.0;
  }
  s.set_max_speed(vmax);
  s.start();
  if (impact) s.run(steps / 4);  // into the bed: the crater phase, not the approach
  const long r0 = s.diagnostics().rebuilds;
  const double rebuild0 = s.diagnostics().rebuild_s, step0 = s.diagnostics().wall_s;
  const long slept0 = s.diagnostics().asleep_particle_steps;
  const auto t0 = std::chrono::steady_clock::now();
  s.run(steps);
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  Row r;
  r.steps = steps;
  r.particles = static_cast<long>(s.size());
  r.rate = steps * static_cast<double>(s.size()) / wall;
  r.dt = s.dt();
  r.rebuilds = s.diagnostics().rebuilds - r0;
  const double stepping = s.diagnostics().wall_s - step0;
  if (stepping > 0) r.rebuild_share = (s.diagnostics().rebuild_s - rebuild0) / stepping;
  r.bytes = s.bytes_per_particle();
  r.list = s.mean_list_length();
  r.asleep = (s.diagnostics().asleep_particle_steps - slept0) /
             (steps * static_cast<double>(s.size()));
  return r;
}

}  // namespace

int main(int argc, char** argv) {
  long grains = 50000, steps = 2000;
  double radius = 2e-3, settle = 0.25;
  std::filesystem::path bed;
  std::vector<long> only;  // --cases: the rows to run (empty: all)
  for (int i = 1; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--grains")) grains = std::atol(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--radius")) radius = std::atof(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--settle")) settle = std::atof(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--steps")) steps = std::atol(argv[i + 1]);
    else if (!std::strcmp(argv[i], "--bed")) bed = argv[i + 1];
    else if (!std::strcmp(argv[i], "--cases"))
      for (char* p = argv[i + 1]; *p;) {
        only.push_back(std::strtol(p, &p, 10));
        if (*p == ',') ++p;
        else if (*p) break;
      }
  }
  Scene sc =
      load_scene(std::filesystem::path(EJECTA_SOURCE_DIR) / "scenes" / "paper_scaled_dem.toml");
  sc.bed.radius = radius;
  sc.bed.count = grains;
  sc.bed.settle_time = settle;
  sc.projectile.grain_radius = radius;
  sc.projectile.grains = std::max(1L, std::lround(1000 * std::pow(0.7e-3 / radius, 3)));
  sc.system.threads = 2;
  const bool keep_bed = !bed.empty();
  if (!keep_bed)
    bed = std::filesystem::temp_directory_path() /
          ("dem_bench_bed_" + std::to_string(grains) + ".bin");
  if (keep_bed && std::filesystem::exists(bed)) {
    std::printf("bed: loaded from %s\n", bed.c_str());
  } else {
    System s = make_system(sc);
    const auto t0 = std::chrono::steady_clock::now();
    const PhaseReport ph = prepare_bed(sc, s, {}, nullptr);
    s.save(bed);
    std::printf("bed: %zu grains of %.2g mm, poured and settled %.3f s simulated in %ld steps "
                "(dt %.3g s), %.1f s wall\n",
                s.size(), radius * 1e3, ph.simulated_s, ph.steps, ph.time_step.dt,
                std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  }
  const Effects all{.gravity = true, .friction = true, .rolling = true, .walls = true};
  const Effects scene = sc.system.effects;
  const Effects no_friction{.gravity = true, .friction = false, .rolling = false, .walls = true};
  struct Case {
    const char* name;
    bool impact;
    int threads;
    Effects effects;
    double sleep_speed = 0.0;
  } cases[] = {
      {"settled bed, scene effects", false, 1, scene},
      {"settled bed, scene effects", false, 2, scene},
      {"100 m/s impact, scene effects", true, 1, scene},
      {"100 m/s impact, scene effects", true, 2, scene},
      {"settled bed, all effects (+rolling)", false, 2, all},
      {"settled bed, no friction", false, 2, no_friction},
      // What sleeping costs where nothing can sleep (a threshold no grain is below), and what it
      // gains at 1 cm/s.
      {"settled bed, sleeping at 1e-9 m/s", false, 2, scene, 1e-9},
      {"settled bed, sleeping at 1 cm/s", false, 2, scene, 0.01},
      {"100 m/s impact, sleeping at 1 cm/s", true, 2, scene, 0.01},
  };
  std::printf("\n| case | threads | particle-steps/s | dt (s) | rebuilds | of the time | "
              "list/particle | bytes/particle | asleep |\n");
  std::printf("|---|---|---|---|---|---|---|---|---|\n");
  for (std::size_t k = 0; k < std::size(cases); ++k) {
    const Case& c = cases[k];
    if (!only.empty() && std::find(only.begin(), only.end(), static_cast<long>(k)) == only.end())
      continue;
    const Row r = measure(sc, bed, c.impact, c.threads, steps, c.effects, c.sleep_speed);
    std::printf("| %s | %d | %.3g | %.3g | %ld | %.0f %% | %.2f | %zu | %.0f %% |\n", c.name,
                c.threads, r.rate, r.dt, r.rebuilds, 100.0 * r.rebuild_share, r.list, r.bytes,
                100.0 * r.asleep);
    std::fflush(stdout);
  }
  if (!keep_bed) std::filesystem::remove(bed);
  return 0;
}
