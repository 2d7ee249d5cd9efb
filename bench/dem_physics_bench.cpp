// DEM bed preparation and sleeping, side by side in one run (prints a table).
//
//   build-*/dem_physics_bench [--side M] [--height M] [--threads T] [--sleep V] [--impact-ms T]
//
// scenes/dem/small_impact.toml's physics (1 mm grains of the paper's material, friction 0.5,
// restitution 0.1, an 8-grain 4 mm clump at 100 m/s) in a wider box (default 6 x 6 cm, 1 cm bed)
// so that the far bed stays at rest during the impact.
//   1. Bed preparation: pour and settle (scene.hpp prepare_bed) vs deposit_bed + relax_bed
//      (packing.hpp): wall time, simulated time, steps, bulk packing, coordination, sigma_zz.
//   2. The impact from the poured bed, sleeping off vs sleep_speed = --sleep: wall time in step(),
//      particle-steps asleep, and what the accuracy costs (ejecta, crater, bed kinetic energy),
//      next to the chaotic spread (the same run with the clump moved by 1 um).
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <string>
#include <vector>

#include "ejecta/dem/packing.hpp"
#include "ejecta/dem/scene.hpp"

using namespace ejecta::dem;

namespace {

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

struct Impact {
  long ejecta = 0, displaced = 0;
  double bed_energy = 0, wall_s = 0, asleep = 0;
};

Impact impact(const Scene& base, const std::filesystem::path& bed, double sleep, double offset,
              double t_ms) {
  Scene sc = base;
  sc.system.sleep_speed = sleep;
  sc.system.sleep_steps = 50;
  sc.projectile.impact_x += offset;
  System s = make_system(sc);
  s.load(bed);
  std::vector<Vec3> x0(s.size());
  for (std::size_t i = 0; i < s.size(); ++i) x0[s.id(i)] = s.position(i);
  const double top = add_projectile(sc, s);
  s.set_max_speed(100.0);
  s.start();
  const double t_end = s.time() + 1e-3 * t_ms;
  while (s.time() < t_end - 0.5 * s.dt()) s.run(50);
  Impact o;
  const double r = sc.bed.radius;
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (s.type(i) != 1) continue;
    const Vec3 p = s.position(i), v = s.velocity(i), q = x0[s.id(i)];
    o.bed_energy += 0.5 * s.mass(i) * (v.x * v.x + v.y * v.y + v.z * v.z);
    if (p.z > top + 2 * r) ++o.ejecta;
    const double dx = p.x - q.x, dy = p.y - q.y, dz = p.z - q.z;
    if (dx * dx + dy * dy + dz * dz > r * r) ++o.displaced;
  }
  const Diagnostics& d = s.diagnostics();
  o.wall_s = d.wall_s;
  o.asleep = static_cast<double>(d.asleep_particle_steps) /
             std::max(1.0, static_cast<double>(d.steps) * static_cast<double>(s.size()));
  return o;
}

void print_profile(const char* name, const StressProfile& p) {
  std::printf("  %-9s packing %.4f  coordination %.2f  sigma_zz by depth:", name, p.bulk_packing,
              p.coordination);
  for (const StressBin& b : p.bins)
    std::printf("  %.1f mm %.0f Pa (rho phi g h %.0f)", 1e3 * b.depth, b.sigma_zz, b.hydrostatic);
  std::printf("\n");
}

}  // namespace

int main(int argc, char** argv) {
  double side = 0.06, height = 0.01, sleep = 0.01, t_ms = 2.0;
  int threads = 1;
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string k = argv[i];
    const double v = std::atof(argv[i + 1]);
    if (k == "--side")
      side = v;
    else if (k == "--height")
      height = v;
    else if (k == "--threads")
      threads = static_cast<int>(v);
    else if (k == "--sleep")
      sleep = v;
    else if (k == "--impact-ms")
      t_ms = v;
    else {
      std::fprintf(stderr, "unknown option %s\n", argv[i]);
      return 2;
    }
  }
  Scene sc =
      load_scene(std::filesystem::path(EJECTA_SOURCE_DIR) / "scenes" / "dem" / "small_impact.toml");
  sc.system.threads = threads;
  sc.box.lo = {-side / 2, -side / 2, 0.0};
  sc.box.hi = {side / 2, side / 2, 0.06};
  sc.bed.height = height;
  sc.bed.settle_speed = 0.01;
  sc.bed.settle_time = 0.5;
  const double g = 9.81, d = 2 * sc.bed.radius;

  // 1. Bed preparation.
  System poured = make_system(sc);
  auto t0 = std::chrono::steady_clock::now();
  const PhaseReport settle = prepare_bed(sc, poured, {}, nullptr);
  const double pour_s = seconds_since(t0);
  const std::vector<double> radii(poured.size(), sc.bed.radius);
  t0 = std::chrono::steady_clock::now();
  const Deposit dep = deposit_bed(sc.box, radii, {.seed = sc.seed + 1});
  const double deposit_s = seconds_since(t0);
  System deposited = make_system(sc);
  for (const Vec3& p : dep.positions) deposited.add_particle(p, {}, sc.bed.radius, 0, 1);
  deposited.set_max_speed(0.5);
  deposited.start();
  const RelaxReport relax =
      relax_bed(deposited, {.max_time = 0.5, .settle_speed = sc.bed.settle_speed});
  std::printf("DEM physics bench: %zu grains of %.1f mm, box %.0f x %.0f mm, %d thread(s)\n\n",
              poured.size(), 1e3 * sc.bed.radius, 1e3 * side, 1e3 * side, threads);
  std::printf("bed preparation            wall s   simulated s   steps\n");
  std::printf("  pour + settle          %8.2f   %11.3f   %6ld\n", pour_s, settle.simulated_s,
              settle.steps);
  std::printf(
      "  deposit + relax        %8.2f   %11.3f   %6ld   (deposit %.2f s, relax %.2f s, "
      "settled %s)\n",
      deposit_s + relax.wall_s, relax.simulated_s, relax.steps, deposit_s, relax.wall_s,
      relax.settled ? "yes" : "no");
  std::printf("  ratio                  %8.2f\n", pour_s / (deposit_s + relax.wall_s));
  print_profile("poured", stress_profile(poured, 4, 3 * d, 2 * d, g));
  print_profile("deposited", stress_profile(deposited, 4, 3 * d, 2 * d, g));

  // 2. Sleeping, from the poured bed.
  const std::filesystem::path bed = std::filesystem::temp_directory_path() / "dem_physics_bed.bin";
  poured.save(bed);
  const Impact ref = impact(sc, bed, 0.0, 0.0, t_ms);
  const Impact shifted = impact(sc, bed, 0.0, 1e-6, t_ms);
  const Impact sl = impact(sc, bed, sleep, 0.0, t_ms);
  std::filesystem::remove(bed);
  std::printf(
      "\nimpact, 100 m/s, %.1f ms          wall s   asleep   ejecta   crater   "
      "bed KE (J)\n",
      t_ms);
  std::printf("  no sleeping                   %7.2f   %5.1f%%   %6ld   %6ld   %.4g\n", ref.wall_s,
              100 * ref.asleep, ref.ejecta, ref.displaced, ref.bed_energy);
  std::printf("  no sleeping, clump +1 um      %7.2f   %5.1f%%   %6ld   %6ld   %.4g\n",
              shifted.wall_s, 100 * shifted.asleep, shifted.ejecta, shifted.displaced,
              shifted.bed_energy);
  std::printf("  sleep_speed %.3g m/s         %7.2f   %5.1f%%   %6ld   %6ld   %.4g\n", sleep,
              sl.wall_s, 100 * sl.asleep, sl.ejecta, sl.displaced, sl.bed_energy);
  std::printf("  ratio (no sleeping / sleeping) %6.2f\n", ref.wall_s / sl.wall_s);
  return 0;
}
