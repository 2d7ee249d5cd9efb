// The DEM trade-off measurements (include/ejecta/dem/tradeoffs.hpp): the physics trends every
// knob must show. No timing is asserted here (bench/dem_tradeoffs measures the cost).
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>

#include <unistd.h>

#include "ejecta/dem/scene.hpp"
#include "ejecta/dem/tradeoffs.hpp"

using namespace ejecta::dem;

namespace {

const std::filesystem::path kSource = EJECTA_SOURCE_DIR;

CollisionResult collision(NormalModel model, double e, double spc, double dt = 0.0) {
  CollisionOptions o;
  o.model = model;
  o.restitution = e;
  o.steps_per_contact = spc;
  o.dt = dt;
  o.repeats = 1;
  return binary_collision(o);
}

}  // namespace

class TimeStep : public ::testing::TestWithParam<std::tuple<NormalModel, double>> {};

TEST_P(TimeStep, RestitutionErrorShrinksAtSecondOrderAndIsBelowOnePercentAtTheDefault) {
  const auto [model, e] = GetParam();
  const CollisionResult c10 = collision(model, e, 10), c30 = collision(model, e, 30),
                        c100 = collision(model, e, 100);
  for (const CollisionResult* c : {&c10, &c30, &c100}) ASSERT_FALSE(c->refused);
  EXPECT_GT(c10.restitution_error_max, c30.restitution_error_max);
  EXPECT_GT(c30.restitution_error_max, c100.restitution_error_max);
  EXPECT_LT(c30.restitution_error_max, 0.01) << model_name(model) << " e " << e;
  // Ten times the steps: the error falls by far more than ten (second order: ~100; measured
  // 77-106), so the dashpot's first-step impulse keeps Verlet's order.
  EXPECT_GT(c10.restitution_error_max / c100.restitution_error_max, 25.0);
  // The contact time against the calibrated clamped contact, to a fraction of a step.
  EXPECT_LT(c30.duration_error_max, 0.015);
  EXPECT_LT(c100.duration_error_max, 0.002);
  EXPECT_GT(c10.duration_error_max, c100.duration_error_max);
  EXPECT_NEAR(c30.steps_per_contact, 30.0, 1e-6);
}

INSTANTIATE_TEST_SUITE_P(HookeAndHertz, TimeStep,
                         ::testing::Combine(::testing::Values(NormalModel::kHooke,
                                                              NormalModel::kHertz),
                                            ::testing::Values(0.1, 0.9)));

TEST(TimeStep, FiveStepsPerContactIsNotAccurateAtLowRestitution) {
  // What the default guards against: at 5 steps the e = 0.1 dashpot is badly under-resolved.
  EXPECT_GT(collision(NormalModel::kHertz, 0.1, 5).restitution_error_max, 0.5);
}

TEST(TimeStep, HookeAndHertzAtTheSameStep) {
  // One dt for both laws (the Hertz default for the paper's grains): each law's own contact
  // time sets how many steps that is, and the error follows the steps, not the law.
  const CollisionResult hertz = collision(NormalModel::kHertz, 0.1, 30);
  const CollisionResult hooke = collision(NormalModel::kHooke, 0.1, 30, hertz.dt);
  EXPECT_EQ(hooke.dt, hertz.dt);
  EXPECT_GT(hooke.steps_per_contact, 20.0);
  EXPECT_LT(hooke.restitution_error_max, 0.02);
  const CollisionResult hooke_own = collision(NormalModel::kHooke, 0.1, hooke.steps_per_contact);
  EXPECT_NEAR(hooke_own.restitution_error_max, hooke.restitution_error_max,
              0.05 * hooke.restitution_error_max);
}

TEST(Energy, ElasticGasErrorShrinksWithTheStep) {
  for (NormalModel model : {NormalModel::kHertz, NormalModel::kHooke}) {
    GasResult r[3];
    const double spc[3] = {10, 30, 100};
    for (int k = 0; k < 3; ++k) {
      GasOptions o;
      o.model = model;
      o.steps_per_contact = spc[k];
      o.repeats = 1;
      r[k] = elastic_gas(o);
      EXPECT_GT(r[k].collisions, 100) << model_name(model);
    }
    EXPECT_GT(r[0].energy_error, r[1].energy_error) << model_name(model);
    EXPECT_GT(r[1].energy_error, r[2].energy_error) << model_name(model);
    EXPECT_GT(r[0].energy_error / r[2].energy_error, 25.0) << model_name(model);
    EXPECT_LT(r[1].energy_error, 1e-3) << model_name(model);
  }
}

namespace {

// small_impact.toml's box and materials with a lattice bed (no settling: cheap), saved.
struct LatticeBed {
  Scene scene = load_scene(kSource / "scenes" / "dem" / "small_impact.toml");
  std::filesystem::path file =
      std::filesystem::temp_directory_path() / ("dem_tradeoffs_bed_" + std::to_string(::getpid()));
  LatticeBed() {
    scene.system.threads = 1;
    System s = make_system(scene);
    for (const Vec3& x : lattice_bed(scene.box, scene.bed.radius, 15 * 15 * 5, 5))
      s.add_particle(x, {}, scene.bed.radius, 0, 1);
    s.set_max_speed(0.5);
    s.start();
    s.run(100);
    s.save(file);
  }
  ~LatticeBed() { std::filesystem::remove(file); }
};

}  // namespace

TEST(Skin, SameAnswerFewerRebuildsSettledAndDuringAnImpact) {
  LatticeBed bed;
  for (bool impact : {false, true}) {
    SkinOptions o;
    o.skins_over_radius = {0.05, 0.2, 1.0};
    o.steps = 600;  // enough for several rebuilds at the widest skin during the impact
    o.repeats = 1;
    o.reorder_every = 0;
    const std::vector<SkinResult> r = skin_sweep(bed.scene, bed.file, impact, o);
    ASSERT_EQ(r.size(), 3u);
    if (impact) {
      // At 100 m/s a grain moves ~0.3 R per step: a skin under twice that is refused.
      EXPECT_TRUE(r[0].refused);
      EXPECT_TRUE(r[1].refused);
      ASSERT_FALSE(r[2].refused);
      EXPECT_GT(r[2].rebuilds, 5);
    } else {
      for (const SkinResult& x : r) ASSERT_FALSE(x.refused);
      EXPECT_GT(r[0].rebuilds, r[2].rebuilds);
      EXPECT_LT(r[0].mean_list_length, r[2].mean_list_length);
      EXPECT_LT(r[0].bytes_per_particle, r[2].bytes_per_particle);
    }
    // The lists hold the same touching pairs whatever the skin; only the order of the force
    // sums (by gap when the list was built) differs: round-off, the same bound as reordering's
    // (measured 2e-15 .. 3e-14 R here).
    for (const SkinResult& x : r) {
      if (!x.refused) {
        EXPECT_LT(x.max_position_difference, 1e-9) << x.skin_over_radius;
      }
    }
  }
}

TEST(Skin, FastGrainsWiderSkinsSameAnswerFewerRebuilds) {
  // SystemOptions::skin_steps: the projectile's grains get skins up to skin_cap x the base one,
  // so they no longer rebuild every list every few steps. Their rows also list lower indices
  // (and, on two threads, grains of the other thread's range), and their histories are carried
  // under the pair's other sense: a lost or mis-signed history or a missed contact would move
  // grains by far more than round-off.
  LatticeBed bed;
  for (int threads : {1, 2}) {
    auto run = [&](double skin_steps, long* rebuilds) {
      Scene sc = bed.scene;
      sc.system.threads = threads;
      sc.system.reorder_every = 0;
      sc.system.skin_steps = skin_steps;
      System s = make_system(sc);
      s.load(bed.file);
      add_projectile(sc, s);
      s.set_max_speed(100.0);
      EXPECT_FALSE(s.start().refused);
      const long r0 = s.diagnostics().rebuilds;
      s.run(400);
      *rebuilds = s.diagnostics().rebuilds - r0;
      EXPECT_GT(s.contacts(), 100u);
      std::vector<Vec3> p(s.size());
      for (std::size_t i = 0; i < s.size(); ++i) p[s.id(i)] = s.position(i);
      return p;
    };
    long one = 0, wide = 0;
    const std::vector<Vec3> a = run(0.0, &one), b = run(SystemOptions{}.skin_steps, &wide);
    ASSERT_EQ(a.size(), b.size());
    double d = 0.0;
    for (std::size_t i = 0; i < a.size(); ++i)
      d = std::max(d, std::hypot(a[i].x - b[i].x, a[i].y - b[i].y, a[i].z - b[i].z));
    EXPECT_LT(d / bed.scene.bed.radius, 1e-9) << threads << " threads";
    EXPECT_LT(2 * wide, one) << threads << " threads";
    std::printf(
        "%d threads: %ld rebuilds with one skin, %ld with wider skins for fast grains; "
        "positions differ by %.2g R\n",
        threads, one, wide, d / bed.scene.bed.radius);
  }
}

TEST(Skin, WithReorderingTheAnswerAgreesToRoundOff) {
  LatticeBed bed;
  SkinOptions o;
  o.skins_over_radius = {0.05, 1.0};
  o.steps = 600;
  o.repeats = 1;
  o.reorder_every = 1;
  for (const SkinResult& x : skin_sweep(bed.scene, bed.file, true, o)) {
    if (x.refused) continue;
    EXPECT_GT(x.rebuilds, 5);
    EXPECT_LT(x.max_position_difference, 1e-9);
  }
}

TEST(Sleeping, OffIsTheReferenceAndAThresholdFreezesGrainsAtASmallCost) {
  LatticeBed bed;
  SleepOptions o;
  o.sleep_speeds = {0.0, 0.03};
  o.steps = 1000;
  o.repeats = 1;
  const std::vector<SleepResult> r = sleep_sweep(bed.scene, bed.file, o);
  ASSERT_EQ(r.size(), 2u);
  EXPECT_EQ(r[0].asleep_fraction, 0.0);
  EXPECT_EQ(r[0].max_position_difference, 0.0);  // deterministic: the same run twice
  EXPECT_GT(r[1].asleep_fraction, 0.02);
  EXPECT_GT(r[1].wakeups, 0);
  EXPECT_GT(r[1].max_position_difference, 0.0);
  // 30 mm/s in a bed shaken by a 100 m/s impact: measured 0.03 R (clump) and 0.016 R (mean).
  EXPECT_LT(r[1].projectile_difference, 0.2);
  EXPECT_LT(r[1].mean_position_difference, 0.1);
}

TEST(Scaling, MemoryAndListsPerParticleDoNotGrowWithN) {
  ScalingOptions o;
  o.steps = 10;
  o.repeats = 1;
  const DemScalingResult small = scaling_point(2000, o), large = scaling_point(32000, o);
  EXPECT_EQ(small.particles, 2000);
  EXPECT_NEAR(static_cast<double>(large.bytes_per_particle) / small.bytes_per_particle, 1.0, 0.05);
  EXPECT_NEAR(large.mean_list_length / small.mean_list_length, 1.0, 0.1);
  // A bed: three lattice pairs per grain, touching where the 0.004 R overlap beats the jitter
  // (the difference of two +-0.005 R uniforms along the axis: P(touch) = 1 - 0.6^2 / 2 = 0.82),
  // so ~2.46 pairs per grain at start, fewer at the walls and the surface.
  EXPECT_GT(large.contacts_per_particle, 2.2);
  EXPECT_LT(large.contacts_per_particle, 3.0);
  // The engine's own count is the heap it holds (within the allocator's overhead).
  for (const DemScalingResult* r : {&small, &large})
    EXPECT_NEAR(r->heap_bytes_per_particle / r->bytes_per_particle, 1.0, 0.1);
}

TEST(LatticeBed, FillsTheFloorInsideTheBoxWithTinyOverlaps) {
  Box box;
  box.lo = {-0.01, -0.01, 0.0};
  box.hi = {0.01, 0.01, 0.05};
  const double r = 1e-3;
  const std::vector<Vec3> p = lattice_bed(box, r, 250, 1);
  ASSERT_EQ(p.size(), 250u);
  double worst = 0.0;
  for (std::size_t i = 0; i < p.size(); ++i) {
    EXPECT_GT(p[i].x - r, box.lo.x - 0.01 * r);
    EXPECT_LT(p[i].x + r, box.hi.x + 0.01 * r);
    EXPECT_GT(p[i].z - r, box.lo.z - 0.01 * r);
    for (std::size_t j = i + 1; j < p.size(); ++j) {
      const double dx = p[i].x - p[j].x, dy = p[i].y - p[j].y, dz = p[i].z - p[j].z;
      worst = std::max(worst, 2 * r - std::sqrt(dx * dx + dy * dy + dz * dz));
    }
  }
  EXPECT_GT(worst, 0.0);             // grains touch: a bed, not a gas
  EXPECT_LT(worst, 0.03 * r);        // 0.4% of R plus jitter
  EXPECT_LT(p.back().z, 4 * 2 * r);  // 250 = 2.5 layers of 10 x 10
}

TEST(GrainSize, CoarseRunOfThePaperScaledImpact) {
  // The grain-size sweep's machinery on its coarsest grains (the sweep itself is the bench's):
  // the clump keeps paper_scaled_dem's mass, enters the bed and stops, grains are thrown up.
  const Scene ps = load_scene(kSource / "scenes" / "paper_scaled_dem.toml");
  ResolutionOptions o;
  o.radii = {3e-3};
  o.settle_time = 0.15;
  const std::vector<ResolutionResult> r = resolution_sweep(ps, o);
  ASSERT_EQ(r.size(), 1u);
  ASSERT_EQ(r[0].status, "ok");
  EXPECT_EQ(r[0].projectile_grains, 13);  // 343 x (1 / 3)^3
  EXPECT_GT(r[0].bed_grains, 400);
  EXPECT_GT(r[0].penetration, 0.0);
  EXPECT_LT(r[0].projectile_speed, 10.0);  // from 100 m/s
  EXPECT_GT(r[0].ejected_mass_fraction, 0.0);
}
