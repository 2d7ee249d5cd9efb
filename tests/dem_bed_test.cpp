// Many-grain behaviour: friction and rolling, a settled bed, an impact, determinism, what is
// allocated for which effect, and tangential history across rebuilds.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <numbers>

#include "ejecta/core/error.hpp"
#include "ejecta/dem/packing.hpp"
#include "ejecta/dem/scene.hpp"
#include "ejecta/dem/system.hpp"
#include "test_support.hpp"

using namespace ejecta::dem;

namespace {

const std::filesystem::path kScenes = std::filesystem::path(EJECTA_SOURCE_DIR) / "scenes" / "dem";

Box small_box() {
  Box b;
  b.lo = {-0.01, -0.01, 0.0};
  b.hi = {0.01, 0.01, 0.02};
  return b;
}

// small_impact.toml with a 400-grain bed settled for 10 ms and its projectile, started.
System small_impact_started(int threads, bool adaptive, double sleep_speed = 0.0) {
  Scene sc = load_scene(kScenes / "small_impact.toml");
  sc.system.threads = threads;
  sc.system.adaptive_dt = adaptive;
  sc.system.sleep_speed = sleep_speed;
  sc.bed.count = 400;
  sc.bed.settle_time = 0.01;
  System s = make_system(sc);
  prepare_bed(sc, s, {}, nullptr);
  add_projectile(sc, s);
  s.set_max_speed(100.0);
  s.start();
  return s;
}

}  // namespace

TEST(Friction, SlidingSphereRollsAtFiveSevenths) {
  // A sphere put on the floor sliding at v0 without spin: kinetic friction slows it and spins it
  // up until it rolls, at 5/7 v0 for a solid sphere (I = 2/5 m r^2), whatever mu is.
  SystemOptions o;
  o.effects = {.gravity = true, .friction = true, .rolling = false, .walls = true};
  o.max_speed = 1.0;
  o.threads = 1;
  Material m;
  m.restitution = 0.5;
  System s(o, {m}, small_box());
  const double r = 0.7e-3, v0 = 0.2;
  s.add_particle({-0.008, 0, r}, {v0, 0, 0}, r, 0, 1);
  s.start();
  // Sliding lasts 2 v0 / (7 mu g) = 12 ms; run 40 ms.
  while (s.time() < 0.04) s.step();
  const Vec3 v = s.velocity(0), w = s.angular_velocity(0);
  EXPECT_NEAR(v.x / v0, 5.0 / 7.0, 0.01);
  EXPECT_NEAR(w.y * r / v.x, 1.0, 0.01);  // rolling without slipping
  EXPECT_TRUE(s.has_tangential_history());
}

TEST(Effects, NoTangentialHistoryWithoutFriction) {
  SystemOptions o;
  o.effects = {.gravity = true, .friction = false, .rolling = false, .walls = true};
  o.threads = 1;
  System plain(o, {Material{}}, small_box());
  o.effects.friction = true;
  System frictional(o, {Material{}}, small_box());
  for (System* s : {&plain, &frictional})
    for (int i = 0; i < 5; ++i)
      for (int j = 0; j < 5; ++j)
        s->add_particle({-0.004 + 0.0015 * i, -0.004 + 0.0015 * j, 0.0007}, {}, 0.0007, 0, 1);
  plain.start();
  frictional.start();
  plain.run(100);
  frictional.run(100);
  EXPECT_FALSE(plain.has_tangential_history());
  EXPECT_TRUE(frictional.has_tangential_history());
  EXPECT_LT(plain.bytes_per_particle() + 60, frictional.bytes_per_particle());
  EXPECT_EQ(plain.angular_velocity(0).x, 0.0);
}

TEST(History, SurvivesRebuildsAndReorders) {
  // A grain held on the floor by static friction under tilted gravity (tan 11 deg < mu) with
  // strong rolling resistance. A second grain falling far away forces a rebuild and reorder
  // almost every step (tiny skin). If the tangential spring were lost at a rebuild the held
  // grain would slip; it must not move differently from a run without the falling grain.
  auto run = [](bool with_faller) {
    SystemOptions o;
    o.effects = {.gravity = true, .friction = true, .rolling = true, .walls = true};
    o.gravity = {9.81 * std::sin(0.2), 0.0, -9.81 * std::cos(0.2)};
    o.max_speed = 0.6;  // the faller lands at 0.54 m/s
    o.skin = 0.6e-5;  // one grain moving: a rebuild each time it has moved a skin
    o.skin_steps = 0.0;  // one skin for all (the faller's own wider one would spare the rebuilds)
    o.reorder_every = 1;
    o.threads = 1;
    Material m;
    m.rolling_friction = 1.0;
    System s(o, {m}, small_box());
    s.add_particle({0.0, 0.0, 0.0007}, {}, 0.0007, 0, 1);
    if (with_faller) s.add_particle({-0.008, 0.008, 0.015}, {}, 0.0007, 0, 1);
    s.start();
    s.run(3000);
    std::size_t k = 0;
    while (s.id(k) != 0) ++k;
    return std::pair{s.position(k), s.diagnostics().rebuilds};
  };
  const auto [alone, rebuilds_alone] = run(false);
  const auto [beside, rebuilds_beside] = run(true);
  EXPECT_GT(rebuilds_beside, 100);
  EXPECT_GT(rebuilds_beside, 10 * std::max(1L, rebuilds_alone));
  EXPECT_EQ(alone.x, beside.x);
  EXPECT_EQ(alone.z, beside.z);
  // Held: sub-micron creep (the spring's stretch is ~0.05 um; the constant-torque rolling
  // resistance lets the grain creep while it engages). Sliding would go ~ 1 m/s^2 t^2 / 2 = 1 mm.
  EXPECT_LT(std::abs(alone.x), 1e-6);
}

class SettledBed : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    scene_ = new Scene(load_scene(kScenes / "settling_column.toml"));
    scene_->system.threads = 1;
    system_ = new System(make_system(*scene_));
    settle_ = new PhaseReport(prepare_bed(*scene_, *system_, {}, nullptr));
  }
  static void TearDownTestSuite() {
    delete settle_;
    delete system_;
    delete scene_;
  }
  static Scene* scene_;
  static System* system_;
  static PhaseReport* settle_;
};
Scene* SettledBed::scene_ = nullptr;
System* SettledBed::system_ = nullptr;
PhaseReport* SettledBed::settle_ = nullptr;

TEST_F(SettledBed, IsAtRestWithARandomPackingFraction) {
  const System& s = *system_;
  double vmax = 0, top = 0, ke = 0, m = 0;
  for (std::size_t i = 0; i < s.size(); ++i) {
    const Vec3 v = s.velocity(i);
    vmax = std::max(vmax, std::sqrt(v.x * v.x + v.y * v.y + v.z * v.z));
    top = std::max(top, s.position(i).z);
    ke += 0.5 * s.mass(i) * (v.x * v.x + v.y * v.y + v.z * v.z);
    m += s.mass(i);
  }
  EXPECT_LT(vmax, scene_->bed.settle_speed);
  EXPECT_LT(ke / m, 1e-6);  // mean square speed below (1 mm/s)^2
  EXPECT_LT(settle_->simulated_s, scene_->bed.settle_time);
  const double d = 2 * scene_->bed.radius;
  const double phi = packing_fraction(s, 2 * d, top - 2 * d, 2 * d);
  EXPECT_GT(phi, 0.55);
  EXPECT_LT(phi, 0.64);
  EXPECT_NEAR(top, scene_->bed.height, 0.25 * scene_->bed.height);
  for (std::size_t i = 0; i < s.size(); ++i) {  // inside the walls
    const Vec3 p = s.position(i);
    ASSERT_GT(p.x, s.box().lo.x);
    ASSERT_LT(p.x, s.box().hi.x);
    ASSERT_GT(p.z, s.box().lo.z);
  }
}

TEST_F(SettledBed, DepositedBedMatchesThePouredOne) {
  // The same grains deposited geometrically (packing.hpp), pre-compressed by the scene's
  // default (precompress_deposit) and relaxed briefly under gravity, against the poured-and-
  // settled bed of the fixture; and the same deposits relaxed without the pre-compression. A
  // quarter of this 2578-grain bed holds ~600 grains and its stress varies from one realization
  // to the next by up to ~10 % (seed, or only the rounding of the force sums), so each is made
  // with three seeds and their means compared. Measured (1 thread, seeds 5 / 6 / 7): packing
  // 0.586 vs 0.592; coordination 5.4 vs 4.9 (the deposit's three-point supports close more
  // contacts under load); relaxed in 0.008-0.014 s of simulated time (0.016-0.022 s without the
  // pre-compression) vs 0.25 s for the pour. Vertical stress against the poured bed's (174 /
  // 250 Pa in the lower two quarters): the third quarter 0.95 of it (0.85 without), the bottom
  // one 0.87 (0.76 without); the upper middle quarter matches either way. The rest of the lower
  // half's weight is on the side walls' friction (Janssen arching depends on the history);
  // without quenching (RelaxOptions::quench_every = 0) the bottom quarter is within 6 %, but the
  // relaxation then waits ~0.12 s for the rattlers.
  const System& poured = *system_;
  const Scene& sc = *scene_;
  const std::vector<double> radii(poured.size(), sc.bed.radius);
  const double g = 9.81, inset = 3 * 2 * sc.bed.radius, floor_gap = 2 * 2 * sc.bed.radius;
  const StressProfile a = stress_profile(poured, 4, inset, floor_gap, g);
  ASSERT_EQ(a.bins.size(), 4u);
  for (std::size_t k = 1; k < 4; ++k) {  // the top quarter holds the (rough) surface
    EXPECT_NEAR(a.bins[k].sigma_zz / a.bins[k].hydrostatic, 1.0, 0.1) << "quarter " << k;
    EXPECT_GT(a.bins[k].mean_force, a.bins[k - 1].mean_force);  // load grows with depth
  }
  ASSERT_GT(sc.bed.precompress, 0.0);
  const std::uint64_t seeds[] = {5, 6, 7};
  std::vector<double> mean_sigma(4, 0.0), plain_sigma(4, 0.0);
  double relax_time = 0.0, plain_time = 0.0;
  for (const std::uint64_t seed : seeds) {
    const auto t0 = std::chrono::steady_clock::now();
    const Deposit dep = deposit_bed(sc.box, radii, {.seed = seed});
    const double deposit_s =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    EXPECT_LT(dep.unrested, static_cast<long>(radii.size() / 100));
    EXPECT_LT(dep.worst_overlap, 1e-6);
    for (const double scale : {0.0, sc.bed.precompress}) {
      std::vector<Vec3> pos = dep.positions;
      const double drop = precompress_deposit(pos, sc.box, sc.bed.radius,
                                              sc.materials[sc.bed.material],
                                              {.scale = scale, .gravity = g});
      EXPECT_EQ(drop > 0.0, scale > 0.0);
      System s = make_system(sc);
      for (const Vec3& p : pos) s.add_particle(p, {}, sc.bed.radius, sc.bed.material, 1);
      s.set_max_speed(0.5);
      ASSERT_FALSE(s.start().refused);
      const RelaxReport relax =
          relax_bed(s, {.max_time = 0.3, .settle_speed = sc.bed.settle_speed});
      EXPECT_TRUE(relax.settled);
      EXPECT_LT(relax.simulated_s, 0.75 * settle_->simulated_s);
      const StressProfile b = stress_profile(s, 4, inset, floor_gap, g);
      ASSERT_EQ(b.bins.size(), 4u);
      if (scale == 0.0) {
        for (std::size_t k = 0; k < 4; ++k) plain_sigma[k] += b.bins[k].sigma_zz / std::size(seeds);
        plain_time += relax.simulated_s;
        continue;
      }
      relax_time += relax.simulated_s;
      EXPECT_NEAR(b.bulk_packing, a.bulk_packing, 0.015);
      EXPECT_GT(b.bulk_packing, 0.57);
      EXPECT_LT(b.bulk_packing, 0.61);
      EXPECT_NEAR(b.coordination / a.coordination, 1.0, 0.15);
      EXPECT_NEAR(b.surface, a.surface, 2 * sc.bed.radius);
      for (std::size_t k = 1; k < 4; ++k)
        EXPECT_GT(b.bins[k].mean_force, b.bins[k - 1].mean_force) << "seed " << seed;
      EXPECT_NEAR(b.bins[1].sigma_zz / b.bins[1].hydrostatic, 1.0, 0.1) << "seed " << seed;
      for (std::size_t k = 0; k < 4; ++k) mean_sigma[k] += b.bins[k].sigma_zz / std::size(seeds);
      std::printf(
          "deposit seed %d, %zu grains, 1 thread: deposit %.2f s + relax %.2f s (%.3f s "
          "simulated, %ld steps) vs pour and settle %.2f s (%.3f s simulated, %ld steps)\n",
          static_cast<int>(seed), radii.size(), deposit_s, relax.wall_s, relax.simulated_s,
          relax.steps, settle_->wall_s, settle_->simulated_s, settle_->steps);
      for (std::size_t k = 0; k < 4; ++k)
        std::printf("  depth %.1f mm: sigma_zz %.1f poured / %.1f deposited Pa (rho phi g h "
                    "%.1f), Z %.2f / %.2f\n",
                    1e3 * a.bins[k].depth, a.bins[k].sigma_zz, b.bins[k].sigma_zz,
                    a.bins[k].hydrostatic, a.bins[k].coordination, b.bins[k].coordination);
    }
  }
  for (std::size_t k = 0; k < 4; ++k)
    std::printf("  quarter %zu: deposited / poured stress %.3f pre-compressed, %.3f plain\n", k,
                mean_sigma[k] / a.bins[k].sigma_zz, plain_sigma[k] / a.bins[k].sigma_zz);
  // The pre-compressed deposit relaxes sooner and carries more of the lower half's load than the
  // plain one: the upper middle and third quarters within 10 % of the poured bed, the bottom
  // within -20 % / +10 % (the arching above can leave it short). The one poured bed's own bottom
  // quarter moves with round-off: 250.1 Pa (1.06 rho phi g h) with the pair loop of one pair at
  // a time, 228.3 Pa (0.96) with the batched one, the deposits' 211-230 Pa alike in both; so no
  // bound sits between the two.
  EXPECT_LT(relax_time, 0.8 * plain_time);
  EXPECT_NEAR(mean_sigma[1] / a.bins[1].sigma_zz, 1.0, 0.1);
  EXPECT_NEAR(mean_sigma[2] / a.bins[2].sigma_zz, 1.0, 0.1);
  EXPECT_GT(mean_sigma[3] / a.bins[3].sigma_zz, 0.8);
  EXPECT_LT(mean_sigma[3] / a.bins[3].sigma_zz, 1.1);
  for (std::size_t k = 2; k < 4; ++k)
    EXPECT_GT(mean_sigma[k], 1.05 * plain_sigma[k]) << "quarter " << k;
}

TEST(Precompress, SettlesEachGrainByTheHertzOverburdenStrain) {
  // A column of grains 1 mm apart: each moves down by scale * 3c/5 (H^(5/3) - (H - z)^(5/3)),
  // c from the Hertz law (packing.hpp); the floor's grain hardly, the top one the most; the
  // settlement scales as E^(-2/3) and with `scale`; scale 0 leaves the deposit as it is.
  const Box box{{-0.01, -0.01, 0.0}, {0.01, 0.01, 0.2}};
  const double r = 0.5e-3;
  std::vector<Vec3> col;
  for (int k = 0; k < 50; ++k) col.push_back({0.0, 0.0, r + 1e-3 * k});
  Material m;  // the paper's grain: 2700 kg/m^3, 9.4 MPa, nu 0.17
  auto settle = [&](const Material& mat, double scale) {
    std::vector<Vec3> p = col;
    const double top = precompress_deposit(p, box, r, mat, {.scale = scale, .gravity = 9.81});
    std::vector<double> u(p.size());
    for (std::size_t i = 0; i < p.size(); ++i) u[i] = col[i].z - p[i].z;
    EXPECT_NEAR(top, u.back(), 1e-12 * top);
    return u;
  };
  const std::vector<double> u = settle(m, 1.0);
  const double h = col.back().z;
  const double k = 4.0 / 3.0 * m.youngs_modulus / (2 * (1 - m.poisson_ratio * m.poisson_ratio)) *
                   std::sqrt(r / 2);
  const double c =
      std::pow(8 * std::numbers::pi * r * r * m.density * 9.81 / (5.4 * k), 2.0 / 3.0) / (2 * r);
  for (std::size_t i = 0; i < u.size(); ++i) {
    const double z = col[i].z;
    EXPECT_NEAR(u[i], 0.6 * c * (std::pow(h, 5.0 / 3) - std::pow(h - z, 5.0 / 3)), 1e-15);
    if (i > 0) {
      EXPECT_GT(u[i], u[i - 1]);  // the column shortens: every gap closes
    }
  }
  EXPECT_LT(u.front(), 0.02 * u.back());
  // Order of magnitude: ~1 % strain at the bottom of this 5 cm column of soft grains.
  EXPECT_GT(u.back() / h, 1e-3);
  EXPECT_LT(u.back() / h, 1e-2);
  Material stiff = m;
  stiff.youngs_modulus *= 8.0;
  EXPECT_NEAR(settle(stiff, 1.0).back() / u.back(), 0.25, 1e-12);
  EXPECT_NEAR(settle(m, 1.5).back() / u.back(), 1.5, 1e-12);
  for (double v : settle(m, 0.0)) EXPECT_EQ(v, 0.0);
}

TEST(BedStepsPerContact, TheBedSettlesAtItsOwnAndTheImpactGetsTheScenes) {
  // A small deposited bed with [bed] steps_per_contact = 40 under [simulation]'s 30: the bed's
  // step is the 40-step one (3/4 of the other, the contact time being the same), and after
  // prepare_bed the System chooses its steps at 30 per contact again.
  Scene sc = load_scene(kScenes / "settling_column.toml");
  sc.system.threads = 1;
  sc.bed.method = "deposit";
  sc.bed.count = 300;
  sc.bed.settle_time = 0.02;
  ASSERT_EQ(sc.system.steps_per_contact, 30.0);
  System plain = make_system(sc);
  const PhaseReport a = prepare_bed(sc, plain, {}, nullptr);
  sc.bed.steps_per_contact = 40.0;
  System own = make_system(sc);
  const PhaseReport b = prepare_bed(sc, own, {}, nullptr);
  EXPECT_EQ(a.time_step.steps_per_contact, 30.0);
  EXPECT_EQ(b.time_step.steps_per_contact, 40.0);
  ASSERT_EQ(a.time_step.limited_by, "contact");
  EXPECT_NEAR(b.time_step.dt / a.time_step.dt, 0.75, 1e-9);
  EXPECT_EQ(own.options().steps_per_contact, 30.0);
  EXPECT_EQ(own.start().steps_per_contact, 30.0);
}

TEST(Precompress, SceneKeyOutOfRangeIsRefusedNamingIt) {
  const ejecta::test::TempDir dir;
  std::ifstream src(kScenes / "settling_column.toml");
  std::stringstream text;
  text << src.rdbuf();
  std::string scene = text.str();
  scene.insert(scene.find("[bed]\n") + 6, "precompress = -1\n");
  std::ofstream(dir / "scene.toml") << scene;
  try {
    load_scene(dir / "scene.toml");
    ADD_FAILURE() << "accepted precompress = -1";
  } catch (const ejecta::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("[bed].precompress"), std::string::npos) << e.what();
  }
}

TEST(Impact, NoNanNothingEscapesEnergyNeverGrows) {
  Scene sc = load_scene(kScenes / "small_impact.toml");
  sc.system.threads = 1;
  System s = make_system(sc);
  prepare_bed(sc, s, {}, nullptr);
  add_projectile(sc, s);
  s.set_max_speed(100.0);
  const TimeStepReport rep = s.start();
  ASSERT_FALSE(rep.refused);
  EXPECT_FALSE(rep.warnings.empty());  // 100 m/s > 59 m/s bar-wave speed
  const double e0 = s.energy().total();
  double prev = e0;
  double worst_rise = 0;
  for (int k = 0; k < 40; ++k) {
    s.run(50);
    const double e = s.energy().total();
    worst_rise = std::max(worst_rise, (e - prev) / e0);
    prev = e;
  }
  EXPECT_LT(prev, 0.9 * e0);  // the impact dissipated
  // Verlet's bounded energy error (~1e-3 of the elastic energy in contacts) is the only rise.
  EXPECT_LT(worst_rise, 1e-4);
  const Box& b = s.box();
  for (std::size_t i = 0; i < s.size(); ++i) {
    const Vec3 p = s.position(i), v = s.velocity(i);
    ASSERT_TRUE(std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z));
    ASSERT_TRUE(std::isfinite(v.x) && std::isfinite(v.y) && std::isfinite(v.z));
    ASSERT_GT(p.x, b.lo.x);
    ASSERT_LT(p.x, b.hi.x);
    ASSERT_GT(p.y, b.lo.y);
    ASSERT_LT(p.y, b.hi.y);
    ASSERT_GT(p.z, b.lo.z);
  }
  EXPECT_EQ(s.diagnostics().nonfinite, 0);
  EXPECT_GT(s.diagnostics().supersonic_events, 0);
}

TEST(Determinism, SameSeedSameResultBitwise) {
  for (int threads : {1, 2}) {
   for (bool adaptive : {false, true}) {
    auto run = [threads, adaptive] {
      System s = small_impact_started(threads, adaptive);
      s.run(300);
      std::vector<double> out;
      for (std::size_t i = 0; i < s.size(); ++i) {
        const Vec3 p = s.position(i);
        out.insert(out.end(), {static_cast<double>(s.id(i)), p.x, p.y, p.z});
      }
      return out;
    };
    EXPECT_EQ(run(), run()) << threads << " threads, adaptive " << adaptive;
   }
  }
}

// run() fuses steps into one parallel region (two barriers a step); step() does each in its own
// regions. The same operations in the same order: bitwise the same state, over list rebuilds,
// adaptive updates, sleeping and the non-finite checks every 256 steps.
TEST(Determinism, RunAndStepAreBitwiseTheSame) {
  struct Case {
    int threads;
    bool adaptive, sleeping;
  };
  for (const Case c : {Case{1, false, false}, Case{2, false, false}, Case{2, true, false},
                       Case{2, false, true}, Case{2, true, true}}) {
    auto state = [c](bool fused) {
      System s = small_impact_started(c.threads, c.adaptive, c.sleeping ? 0.02 : 0.0);
      const long steps = 520;  // past two of run()'s 256-step region ends
      if (fused) {
        s.run(150);
        s.run(steps - 150);
      } else {
        for (long k = 0; k < steps; ++k) s.step();
      }
      const Diagnostics d = s.diagnostics();
      std::vector<double> out = {s.time(), s.dt(), static_cast<double>(d.steps),
                                 static_cast<double>(d.rebuilds),
                                 static_cast<double>(d.dt_updates)};
      for (std::size_t i = 0; i < s.size(); ++i) {
        const Vec3 p = s.position(i), v = s.velocity(i);
        out.insert(out.end(), {static_cast<double>(s.id(i)), p.x, p.y, p.z, v.x, v.y, v.z});
      }
      return out;
    };
    const std::vector<double> fused = state(true), stepped = state(false);
    EXPECT_EQ(fused, stepped) << c.threads << " threads, adaptive " << c.adaptive
                              << ", sleeping " << c.sleeping;
    EXPECT_GT(fused[3], 2.0) << "the lists were rebuilt during the run";
  }
}

TEST(Restart, SaveAndLoadContinueIdentically) {
  // Without reordering both runs keep the file's particle order, so a faithful restart
  // (positions, integrator velocities, spins, tangential histories, the lists' reference
  // positions: the rows' order is the force sums'; with sleeping, which grains sleep and their
  // reference forces) continues bit for bit, on one thread and on two.
  const std::vector<std::pair<int, double>> cases = {{1, 0.0}, {2, 0.0}, {1, 0.01}, {2, 0.01}};
  for (const auto& [threads, sleep] : cases) {
    Scene sc = load_scene(kScenes / "small_impact.toml");
    sc.system.threads = threads;
    sc.system.reorder_every = 0;
    sc.system.sleep_speed = sleep;
    sc.system.sleep_steps = 20;
    sc.bed.settle_time = 0.01;
    System a = make_system(sc);
    prepare_bed(sc, a, {}, nullptr);
    add_projectile(sc, a);  // saved mid-impact, the lists dating from before the save
    a.set_max_speed(100.0);
    a.start();
    a.run(150);
    if (sleep > 0) {
      ASSERT_GT(a.diagnostics().asleep, 100) << "grains asleep at the save";
    }
    const ejecta::test::TempDir tmp;
    const std::filesystem::path file = tmp / "restart.bin";
    a.save(file);
    System b = make_system(sc);
    b.load(file);
    b.set_max_speed(a.options().max_speed);
    b.start();
    a.run(200);
    b.run(200);
    ASSERT_EQ(a.size(), b.size());
    double worst = 0;
    for (std::size_t i = 0; i < a.size(); ++i) {
      std::size_t j = 0;
      while (b.id(j) != a.id(i)) ++j;
      worst = std::max(worst, std::abs(a.position(i).z - b.position(j).z));
    }
    EXPECT_EQ(worst, 0.0) << threads << " threads, sleep_speed " << sleep;
    if (sleep > 0) {
      EXPECT_EQ(a.diagnostics().asleep, b.diagnostics().asleep);
    }
  }
}

TEST(Restart, ParticlesAddedAfterLoadGetTheNextId) {
  // A reordered state's ids come back in storage order; the next particle must still get
  // id = number of particles so far (ids are the order of addition, 0-based).
  Scene sc = load_scene(kScenes / "small_impact.toml");
  sc.system.threads = 1;
  sc.system.reorder_every = 1;  // reorder at every rebuild: ids no longer follow indices
  sc.bed.settle_time = 0.01;
  System a = make_system(sc);
  prepare_bed(sc, a, {}, nullptr);
  ASSERT_GT(a.diagnostics().reorders, 0);
  const ejecta::test::TempDir tmp;
  const std::filesystem::path file = tmp / "ids.bin";
  a.save(file);
  System b = make_system(sc);
  b.load(file);
  const std::size_t n = b.size();
  const std::size_t k = b.add_particle({0.0, 0.0, 0.1}, {}, sc.bed.radius, 0, 2);
  EXPECT_EQ(b.id(k), n);
}

TEST(Scene, BadKeysAreNamed) {
  try {
    parse_scene("[bed]\nheigth = 3\n", "x.toml");
    FAIL();
  } catch (const ejecta::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("heigth"), std::string::npos);
  }
  EXPECT_THROW(parse_scene("[simulation]\neffects = [\"glue\"]\n[bed]\n", "x.toml"),
               ejecta::InputError);
  EXPECT_THROW(parse_scene("[simulation]\nmodel = \"lj\"\n", "x.toml"), ejecta::InputError);
  EXPECT_THROW(parse_scene("[simulation]\nsleep_speed = -1.0\n", "x.toml"), ejecta::InputError);
  EXPECT_THROW(parse_scene("[simulation]\nsleep_steps = 0\n", "x.toml"), ejecta::InputError);
  EXPECT_THROW(parse_scene("[simulation]\nskin_steps = -1\n", "x.toml"), ejecta::InputError);
  EXPECT_THROW(parse_scene("[simulation]\nskin_cap = 0.5\n", "x.toml"), ejecta::InputError);
  EXPECT_THROW(parse_scene("[bed]\nmethod = \"rain\"\n", "x.toml"), ejecta::InputError);
  const Scene skins =
      parse_scene("[simulation]\nskin_steps = 0\nskin_cap = 3\n[projectile]\n", "x.toml");
  EXPECT_EQ(skins.system.skin_steps, 0.0);
  EXPECT_EQ(skins.system.skin_cap, 3.0);
  EXPECT_EQ(parse_scene("[projectile]\n", "x.toml").system.skin_steps, SystemOptions{}.skin_steps);
}

TEST(Scene, CohesionSleepingAndDepositKeysReachTheSystem) {
  const Scene sc = parse_scene(
      "[simulation]\neffects = [\"gravity\", \"cohesion\"]\nsleep_speed = 0.01\n"
      "sleep_steps = 50\n[[materials]]\nname = \"m\"\ncohesion_energy_density = 1.5e5\n"
      "[bed]\nmethod = \"deposit\"\n",
      "x.toml");
  EXPECT_TRUE(sc.system.effects.cohesion);
  EXPECT_FALSE(sc.system.effects.friction);
  EXPECT_DOUBLE_EQ(sc.system.sleep_speed, 0.01);
  EXPECT_EQ(sc.system.sleep_steps, 50);
  EXPECT_DOUBLE_EQ(sc.materials.at(0).cohesion_energy_density, 1.5e5);
  EXPECT_EQ(sc.bed.method, "deposit");
  // A deposited bed needs gravity to be loaded, like a poured one.
  EXPECT_THROW(parse_scene("[simulation]\neffects = [\"walls\"]\n[bed]\nmethod = \"deposit\"\n",
                           "x.toml"),
               ejecta::InputError);
}

TEST(Scene, DepositedBedIsPreparedAtRest) {
  // method = "deposit" through prepare_bed: every grain placed, loaded under gravity until the
  // fastest grain is slower than settle_speed, inside the box.
  Scene sc = parse_scene(
      "[simulation]\neffects = [\"gravity\", \"friction\", \"walls\"]\n"
      "[[materials]]\nname = \"bed\"\ndensity = 2700\nyoungs_modulus = 9.4e6\n"
      "poisson_ratio = 0.17\nrestitution = 0.1\nfriction = 0.5\n"
      "[box]\nsize = [0.02, 0.02, 0.03]\n"
      "[bed]\nmethod = \"deposit\"\nradius = 1.0e-3\ncount = 400\nsettle_time = 0.2\n"
      "settle_speed = 0.02\n",
      "x.toml");
  sc.projectile.enabled = false;
  System s = make_system(sc);
  std::vector<std::string> warnings;
  const PhaseReport ph = prepare_bed(sc, s, {}, &warnings);
  ASSERT_EQ(s.size(), 400u);
  EXPECT_GT(ph.steps, 0);
  EXPECT_EQ(ph.particles, 400);
  double vmax = 0.0;
  for (std::size_t i = 0; i < s.size(); ++i) {
    const Vec3 v = s.velocity(i), x = s.position(i);
    vmax = std::max(vmax, std::sqrt(v.x * v.x + v.y * v.y + v.z * v.z));
    EXPECT_GE(x.z, sc.box.lo.z);
    EXPECT_LE(std::abs(x.x), 0.01);
    EXPECT_LE(std::abs(x.y), 0.01);
  }
  EXPECT_LT(vmax, 0.02);
  EXPECT_TRUE(warnings.empty()) << warnings.front();
}

namespace {

// A run stopped after its first snapshot (the hook throws, as a killed process would stop)
// leaves a checkpoint; the same call again resumes from it (no second bed preparation), hands
// the first snapshot to the hook again, and writes a last snapshot identical byte for byte
// to an uninterrupted run's. The checkpoint files are gone at the end.
Scene resume_scene(bool adaptive) {
  Scene sc = load_scene(kScenes / "small_impact.toml");
  sc.system.threads = 1;
  sc.system.reorder_every = 0;
  sc.system.adaptive_dt = adaptive;
  sc.bed.settle_time = 0.01;
  sc.times_ms = {0.2, 0.5};
  sc.gzip = false;
  return sc;
}

void check_resume(const Scene& sc) {
  const bool adaptive = sc.system.adaptive_dt;
  const ejecta::test::TempDir scratch;
  const std::filesystem::path& tmp = scratch.path;

  RunOptions plain;
  plain.out_dir = tmp / "plain";
  const SceneResult a = run_scene(sc, plain);
  ASSERT_EQ(a.status, "ok");
  ASSERT_EQ(a.snapshots.size(), 2u);

  RunOptions ro;
  ro.out_dir = tmp / "stopped";
  ro.checkpoint = tmp / "stopped" / "checkpoint.state";
  ro.checkpoint_every_s = 1e9;
  int seen = 0;
  ro.on_snapshot = [&](const SnapshotInfo&, const System&) {
    if (++seen == 2) throw std::runtime_error("stopped");
  };
  EXPECT_THROW(run_scene(sc, ro), std::runtime_error);
  EXPECT_TRUE(std::filesystem::exists(ro.checkpoint));

  seen = 0;
  std::vector<long> steps;
  ro.on_snapshot = [&](const SnapshotInfo& info, const System&) { steps.push_back(info.step); };
  const SceneResult b = run_scene(sc, ro);
  EXPECT_TRUE(b.resumed);
  EXPECT_EQ(b.status, "ok");
  ASSERT_EQ(b.snapshots.size(), 2u);
  ASSERT_EQ(steps.size(), 2u);
  EXPECT_EQ(steps[0], a.snapshots[0].step);
  EXPECT_EQ(b.snapshots[1].step, a.snapshots[1].step);
  EXPECT_EQ(b.snapshots[1].band_particles, a.snapshots[1].band_particles);
  const std::string last = a.snapshots[1].file.filename().string();
  EXPECT_EQ(ejecta::test::slurp(tmp / "stopped" / last), ejecta::test::slurp(tmp / "plain" / last));
  // ... and reports the whole impact's diagnostics and step history, not the resumed part's.
  const Diagnostics& da = a.diagnostics;
  const Diagnostics& db = b.diagnostics;
  EXPECT_EQ(db.steps, da.steps);
  EXPECT_EQ(db.steps, a.snapshots[1].step);
  EXPECT_GE(db.rebuilds, da.rebuilds);
  EXPECT_LE(db.rebuilds, da.rebuilds + 1);  // the restart's own rebuild, if any
  EXPECT_EQ(db.overlap_events, da.overlap_events);
  EXPECT_EQ(db.worst_overlap, da.worst_overlap);
  EXPECT_GT(da.worst_overlap, 0.0);  // the impact did press grains together
  EXPECT_EQ(db.supersonic_events, da.supersonic_events);
  EXPECT_EQ(db.fastest_approach, da.fastest_approach);
  EXPECT_EQ(db.fast_moves, da.fast_moves);
  EXPECT_EQ(db.dt_updates, da.dt_updates);
  EXPECT_EQ(db.over_bound, da.over_bound);
  EXPECT_EQ(db.dt_min, da.dt_min);
  EXPECT_EQ(db.dt_median, da.dt_median);
  EXPECT_EQ(db.dt_max, da.dt_max);
  ASSERT_EQ(b.dt_history.size(), a.dt_history.size());
  for (std::size_t k = 0; k < a.dt_history.size(); ++k) {
    EXPECT_EQ(b.dt_history[k].step, a.dt_history[k].step) << k;
    EXPECT_EQ(b.dt_history[k].dt, a.dt_history[k].dt) << k;
  }
  EXPECT_FALSE(std::filesystem::exists(ro.checkpoint));
  EXPECT_FALSE(std::filesystem::exists(ro.checkpoint.string() + ".json"));

  // Saving every slice (every 200 steps: checkpoint_every_s = 0) does not change the trajectory.
  RunOptions sliced;
  sliced.out_dir = tmp / "sliced";
  sliced.checkpoint = tmp / "sliced" / "checkpoint.state";
  sliced.checkpoint_every_s = 0.0;
  const SceneResult d = run_scene(sc, sliced);
  EXPECT_EQ(d.status, "ok");
  EXPECT_EQ(ejecta::test::slurp(tmp / "sliced" / last), ejecta::test::slurp(tmp / "plain" / last));
  if (adaptive) {  // the step did change, and the resumed runs took the same steps
    EXPECT_GT(a.diagnostics.dt_max, a.diagnostics.dt_min);
    EXPECT_GT(d.diagnostics.dt_updates, 10);
    EXPECT_EQ(d.snapshots.back().step, a.snapshots.back().step);
  }
}

}  // namespace

TEST(Checkpoint, AStoppedRunResumesAndEndsAsAnUninterruptedOne) {
  const Scene sc = resume_scene(false);
  check_resume(sc);
  const ejecta::test::TempDir scratch;
  const std::filesystem::path& tmp = scratch.path;
  RunOptions ro;
  ro.out_dir = tmp / "stopped";
  ro.checkpoint = tmp / "stopped" / "checkpoint.state";
  ro.checkpoint_every_s = 1e9;

  // A checkpoint of an edited scene is not used: the run starts over, and says so.
  EXPECT_THROW(run_scene(sc, [&] {
                 RunOptions r = ro;
                 r.on_snapshot = [](const SnapshotInfo&, const System&) {
                   throw std::runtime_error("stopped");
                 };
                 return r;
               }()),
               std::runtime_error);
  Scene edited = sc;
  edited.name = "edited";
  edited.path.clear();
  const SceneResult c = run_scene(edited, ro);
  EXPECT_FALSE(c.resumed);
  bool warned = false;
  for (const std::string& w : c.warnings) warned |= w.find("another scene") != std::string::npos;
  EXPECT_TRUE(warned);
}

TEST(Checkpoint, AnAdaptiveStepRunResumesByteIdentical) {
  // The same with the adaptive step: the state file keeps the step, its speed bound and the
  // lists' reference positions, so the resumed run re-chooses the same steps at the same times.
  check_resume(resume_scene(true));
}

TEST(Checkpoint, ASleepingRunResumesByteIdentical) {
  // And with sleeping: the state file keeps which grains sleep and what they were tested on.
  Scene sc = resume_scene(true);
  sc.system.sleep_speed = 0.01;
  sc.system.sleep_steps = 20;
  check_resume(sc);
}
