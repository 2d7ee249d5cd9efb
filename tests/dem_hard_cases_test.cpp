// DEM hard cases: inputs at the edges of what the engine accepts, each with the exact
// behaviour expected of it. Restitution exactly 0 and 1, friction effect with mu = 0, glass
// stiffness at the automatic step, grains placed overlapping, a grain in a wall corner, a 1 km/s
// projectile, one particle, no particles.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <numbers>
#include <vector>

#include "ejecta/core/error.hpp"
#include "ejecta/dem/contact.hpp"
#include "ejecta/dem/scene.hpp"
#include "ejecta/dem/system.hpp"

using namespace ejecta::dem;

namespace {

constexpr double kR = 0.7e-3;

Material paper_grain(double e, double mu = 0.5) {
  Material m;  // docs/dem.md: 2700 kg/m^3, 9.4 MPa, nu 0.17
  m.restitution = e;
  m.friction = mu;
  return m;
}

Material glass(double e) {
  Material m;
  m.name = "glass";
  m.density = 2500;
  m.youngs_modulus = 70e9;
  m.poisson_ratio = 0.22;
  m.restitution = e;
  return m;
}

Box walled_box(double side) {
  Box b;
  b.lo = {0, 0, 0};
  b.hi = {side, side, side};
  return b;
}

bool finite(Vec3 v) {
  return std::isfinite(v.x) && std::isfinite(v.y) && std::isfinite(v.z);
}
double norm2(Vec3 v) {
  return v.x * v.x + v.y * v.y + v.z * v.z;
}

struct Collision {
  double restitution = 0.0;
  double ke_before = 0.0, ke_after = 0.0;
  TimeStepReport report;
  Diagnostics diag;
  bool finite = true;
};

// Two grains head-on at relative speed v (each moving v/2), first touch half a step in; run until
// they part (or `max_steps`). max_speed is left at `max_speed` (0: set to v).
Collision collide(NormalModel model, const Material& m, double v, double max_speed = 0.0) {
  SystemOptions o;
  o.model = model;
  o.max_speed = max_speed > 0.0 ? max_speed : v;
  o.threads = 1;
  System s(o, {m}, Box{});
  s.add_particle({-kR - 1e-9, 0, 0}, {v / 2, 0, 0}, kR, 0, 1);
  s.add_particle({kR + 1e-9, 0, 0}, {-v / 2, 0, 0}, kR, 0, 1);
  Collision c;
  c.report = s.start();
  c.ke_before = s.energy().kinetic;
  bool touched = false;
  for (long k = 0; k < 200000; ++k) {
    s.step();
    const double gap = s.position(1).x - s.position(0).x - 2 * kR;
    if (gap < 0) touched = true;
    // Parted, or (e ~ 0) come to rest against each other: 3 contact times after the touch.
    if (touched && (gap > 0 || s.time() > 3 * c.report.contact_time + 2e-9 / v)) break;
  }
  c.restitution = (s.velocity(1).x - s.velocity(0).x) / v;
  c.ke_after = s.energy().kinetic;
  c.diag = s.diagnostics();
  for (std::size_t i = 0; i < s.size(); ++i)
    c.finite = c.finite && finite(s.position(i)) && finite(s.velocity(i));
  return c;
}

bool mentions(const TimeStepReport& r, const std::string& what) {
  for (const std::string& w : r.warnings)
    if (w.find(what) != std::string::npos) return true;
  return false;
}

}  // namespace

// --- restitution exactly 1 and exactly 0 ------------------------------------------------------

TEST(HardCaseRestitution, OneHasNoDashpotAndGivesTheEnergyBack) {
  EXPECT_EQ(HertzNormal::param_type(4e6, 2e6, 1.0).damping, 0.0);
  EXPECT_EQ(HookeNormal::param_type(1e3, 1.0, 0.2).damping_ratio, 0.0);
  for (NormalModel model : {NormalModel::kHertz, NormalModel::kHooke}) {
    const Collision c = collide(model, paper_grain(1.0), 1.0);
    ASSERT_TRUE(c.finite);
    EXPECT_TRUE(c.report.warnings.empty()) << c.report.warnings.front();
    // Verlet's energy error over one resolved contact is O(dt^2): the same speed back to 1e-3.
    EXPECT_NEAR(c.restitution, 1.0, 1e-3) << model_name(model);
    EXPECT_NEAR(c.ke_after / c.ke_before, 1.0, 2e-3) << model_name(model);
  }
}

TEST(HardCaseRestitution, ZeroIsTheCalibrationsFiniteLimitAndTheGrainsStick) {
  for (NormalModel model : {NormalModel::kHertz, NormalModel::kHooke}) {
    const Collision c = collide(model, paper_grain(0.0), 1.0);
    const Collision tenth = collide(model, paper_grain(0.1), 1.0);
    ASSERT_TRUE(c.finite) << model_name(model);
    EXPECT_TRUE(mentions(c.report, "simulated as")) << model_name(model);
    // Parting speed at most kMinRestitution of the approach (never negative: no pass-through).
    EXPECT_GE(c.restitution, 0.0) << model_name(model);
    EXPECT_LE(c.restitution, 1.05 * kMinRestitution) << model_name(model);
    EXPECT_LT(c.ke_after, 2e-6 * c.ke_before) << model_name(model);
    // The step follows the shorter calibrated contact (Hertz 2.8x, Hooke 4.2x shorter than at
    // e = 0.1) and still resolves it with the requested steps.
    EXPECT_NEAR(c.report.steps_per_contact, 30.0, 1e-9);
    EXPECT_LT(c.report.dt, tenth.report.dt / 2.5) << model_name(model);
  }
}

TEST(HardCaseRestitution, ZeroGrainDroppedOnTheFloorStaysThere) {
  SystemOptions o;
  o.effects = {.gravity = true, .friction = true, .rolling = false, .walls = true};
  o.max_speed = 0.5;
  o.threads = 1;
  System s(o, {paper_grain(0.0)}, walled_box(0.01));
  s.add_particle({0.005, 0.005, kR + 1e-6}, {0, 0, -0.5}, kR, 0, 1);
  s.start();
  double highest_after_touch = 0.0;
  bool touched = false;
  while (s.time() < 0.01) {
    s.step();
    const double z = s.position(0).z;
    touched = touched || z < kR;
    if (touched) highest_after_touch = std::max(highest_after_touch, z);
  }
  ASSERT_TRUE(touched);
  // A bounce at kMinRestitution * 0.5 m/s would rise 1.3e-8 m: it stays within the overlap.
  EXPECT_LT(highest_after_touch - kR, 2e-8);
  EXPECT_LT(std::sqrt(norm2(s.velocity(0))), 1e-4);
}

TEST(HardCaseFriction, ZeroCoefficientGivesNoTangentialForceAndNoSpin) {
  // Friction effect on, mu = 0: a grain sliding on the floor keeps its speed and never spins.
  SystemOptions o;
  o.effects = {.gravity = true, .friction = true, .rolling = true, .walls = true};
  o.max_speed = 1.0;
  o.threads = 1;
  Material m = paper_grain(0.5, 0.0);
  m.rolling_friction = 0.0;
  System s(o, {m}, walled_box(0.02));
  s.add_particle({0.002, 0.01, kR}, {0.2, 0, 0}, kR, 0, 1);
  // And an oblique collision between two grains, which friction would spin up.
  s.add_particle({0.01, 0.004, 0.005}, {0, 0.3, 0}, kR, 0, 1);
  s.add_particle({0.01, 0.008, 0.005 + kR}, {0, -0.3, 0}, kR, 0, 1);
  s.start();
  while (s.time() < 0.02) s.step();
  for (std::size_t i = 0; i < s.size(); ++i) {
    ASSERT_TRUE(finite(s.position(i)) && finite(s.velocity(i)));
    EXPECT_EQ(norm2(s.angular_velocity(i)), 0.0) << "grain " << s.id(i);
  }
  std::size_t slider = 0;
  while (s.id(slider) != 0) ++slider;
  EXPECT_NEAR(s.velocity(slider).x, 0.2, 1e-12);
}

// --- stiffness, overlaps, corners, speed ------------------------------------------------------

TEST(HardCaseGlass, SeventyGigapascalAtTheAutomaticStepKeepsTheRestitution) {
  for (NormalModel model : {NormalModel::kHertz, NormalModel::kHooke})
    for (double e : {0.1, 0.9}) {
      const Collision c = collide(model, glass(e), 1.0);
      ASSERT_TRUE(c.finite);
      EXPECT_NEAR(c.restitution / e, 1.0, 0.01) << model_name(model) << " e " << e;
      EXPECT_EQ(c.report.limited_by, "contact");
      EXPECT_LT(c.report.dt, 2e-7);  // a ~3 us contact at 30 steps
      EXPECT_TRUE(c.report.warnings.empty()) << c.report.warnings.front();
    }
}

namespace {

// 27 grains on a cubic lattice of spacing 1.5 R: every neighbour pair overlaps by 0.5 R (and the
// outer ones overlap the walls by 0.25 R). No gravity: only the stored energy can move them.
struct Release {
  TimeStepReport report;
  double elastic0 = 0.0, total0 = 0.0, ke_max = 0.0, e_final = 0.0;
  bool finite = true;
};

Release release_overlaps(NormalModel model, double e) {
  SystemOptions o;
  o.model = model;
  o.effects.walls = true;
  o.threads = 1;
  const double a = 1.5 * kR;
  Box box;
  box.lo = {0, 0, 0};
  box.hi = {4 * a - 0.5 * kR, 4 * a - 0.5 * kR, 4 * a - 0.5 * kR};
  System s(o, {paper_grain(e)}, box);
  for (int i = 1; i <= 3; ++i)
    for (int j = 1; j <= 3; ++j)
      for (int k = 1; k <= 3; ++k)
        s.add_particle({i * a - 0.25 * kR, j * a - 0.25 * kR, k * a - 0.25 * kR}, {}, kR, 0, 1);
  Release r;
  r.report = s.start();
  r.elastic0 = s.energy().elastic;
  r.total0 = s.energy().total();
  for (long k = 0; k < 6000; ++k) {
    s.step();
    if (k % 10 == 0) r.ke_max = std::max(r.ke_max, s.energy().kinetic);
  }
  r.e_final = s.energy().total();
  for (std::size_t i = 0; i < s.size(); ++i)
    r.finite = r.finite && finite(s.position(i)) && finite(s.velocity(i));
  return r;
}

}  // namespace

TEST(HardCaseOverlap, PlacedOverlappingGrainsDoNotExplode) {
  // What the engine does: it does not cap the repulsion (that would change the contact law);
  // start() finds the overlaps, warns, and sets the time step for the speed their stored energy
  // can release, so the release is resolved and the kinetic energy stays below what was stored.
  for (NormalModel model : {NormalModel::kHertz, NormalModel::kHooke}) {
    for (double e : {1.0, 0.5}) {
      const Release r = release_overlaps(model, e);
      ASSERT_TRUE(r.finite) << model_name(model);
      EXPECT_TRUE(mentions(r.report, "initial overlaps")) << model_name(model);
      EXPECT_NEAR(r.report.initial_overlap, 0.5, 1e-9);
      EXPECT_GT(r.report.release_speed, 1.0);  // faster than max_speed (1 m/s) ...
      // ... so the step is set for it (Hooke: the fixed point of stiffness and speed, to 0.1%).
      EXPECT_NEAR(r.report.max_speed / r.report.release_speed, 1.0, 1e-3);
      EXPECT_GT(r.elastic0, 0.0);
      EXPECT_LT(r.ke_max, 1.01 * r.elastic0) << model_name(model) << " e " << e;
      EXPECT_GT(r.ke_max, 0.3 * r.elastic0) << model_name(model) << " e " << e;  // it moved
      if (e == 1.0)
        EXPECT_NEAR(r.e_final / r.total0, 1.0, 1e-2) << model_name(model);
      else
        EXPECT_LT(r.e_final, r.total0) << model_name(model);
    }
  }
}

TEST(HardCaseCorner, GrainPushedIntoThreeWallsIsPushedOut) {
  SystemOptions o;
  o.effects = {.gravity = true, .friction = true, .rolling = false, .walls = true};
  o.threads = 1;
  System s(o, {paper_grain(0.1)}, walled_box(0.01));
  s.add_particle({0.7 * kR, 0.7 * kR, 0.7 * kR}, {}, kR, 0, 1);  // 0.3 R into floor, x and y
  const TimeStepReport rep = s.start();
  EXPECT_NEAR(rep.initial_overlap, 0.3, 1e-9);
  const double stored = s.energy().elastic;
  double ke_max = 0.0;
  while (s.time() < 0.002) {
    s.step();
    ke_max = std::max(ke_max, s.energy().kinetic);
  }
  // Out of all three walls within 2 ms, moving away from each, with less energy than was stored
  // (e = 0.1 took most of it); x and y alike (the floor differs by gravity only).
  const Vec3 p = s.position(0), v = s.velocity(0);
  ASSERT_TRUE(finite(p) && finite(v) && finite(s.angular_velocity(0)));
  EXPECT_GT(p.x, kR);
  EXPECT_GT(p.y, kR);
  EXPECT_GT(p.z, kR);
  EXPECT_GT(v.x, 0.0);
  EXPECT_GT(v.z, 0.0);
  EXPECT_DOUBLE_EQ(v.x, v.y);
  EXPECT_LT(ke_max, stored);
  EXPECT_GT(ke_max, 0.005 * stored);  // e^2 = 0.01 of it comes back, from three walls at once
  // Later it bounces around the box and stays in it.
  while (s.time() < 0.05) s.step();
  const Vec3 q = s.position(0);
  ASSERT_TRUE(finite(q) && finite(s.velocity(0)));
  for (double c : {q.x, q.y}) {
    EXPECT_GT(c, 0.9 * kR);
    EXPECT_LT(c, 0.01 - 0.9 * kR);
  }
  EXPECT_GT(q.z, 0.9 * kR);
}

TEST(HardCaseSpeed, OneKilometrePerSecondAdaptsTheStep) {
  // Glass at 1 km/s relative, max_speed left at 1 m/s: the step adapts to the grains' speed
  // and the restitution holds; the 0.5 R Hertz overlap is reported.
  const Collision c = collide(NormalModel::kHertz, glass(0.5), 1000.0, 1.0);
  ASSERT_TRUE(c.finite);
  EXPECT_TRUE(mentions(c.report, "faster than max_speed"));
  EXPECT_EQ(c.report.max_speed, 500.0);  // each grain's speed (the relative one is twice)
  EXPECT_NEAR(c.restitution / 0.5, 1.0, 0.01);
  EXPECT_GT(c.diag.worst_overlap, 0.1);
  EXPECT_GT(c.diag.overlap_events, 0);

  // The soft paper grains at 1 km/s: far beyond their 59 m/s bar-wave speed; the run is
  // finite and says so instead of returning silent nonsense.
  const Collision soft = collide(NormalModel::kHertz, paper_grain(0.1), 1000.0);
  ASSERT_TRUE(soft.finite);
  EXPECT_TRUE(mentions(soft.report, "bar-wave"));
  EXPECT_GT(soft.diag.supersonic_events, 0);
  EXPECT_NEAR(soft.diag.fastest_approach, 1000.0, 10.0);
  EXPECT_GT(soft.diag.worst_overlap, 1.0);

  // A given step too long for 1 km/s is refused with the reason.
  SystemOptions o;
  o.max_speed = 1000.0;
  o.dt = 1e-6;
  System s(o, {paper_grain(0.5)}, Box{});
  s.add_particle({0, 0, 0}, {0, 0, -1000.0}, kR, 0, 1);
  const TimeStepReport rep = s.start();
  ASSERT_TRUE(rep.refused);
  EXPECT_NE(rep.warnings.back().find("tunnel"), std::string::npos);
  EXPECT_THROW(s.step(), ejecta::InputError);
}

// --- one particle, none ------------------------------------------------------------------------

TEST(HardCaseOneParticle, FallsExactlyUnderGravity) {
  SystemOptions o;
  o.effects.gravity = true;
  o.threads = 1;
  System s(o, {paper_grain(0.1)}, Box{});
  const double z0 = 0.1, g = 9.81;
  s.add_particle({0.01, -0.02, z0}, {}, kR, 0, 1);
  s.start();
  s.run(20000);
  const double t = s.time();
  EXPECT_GT(t, 0.05);
  // Velocity Verlet integrates a constant force exactly: only rounding remains.
  EXPECT_NEAR(s.position(0).z, z0 - 0.5 * g * t * t, 1e-9);
  EXPECT_NEAR(s.velocity(0).z, -g * t, 1e-9);
  EXPECT_EQ(s.position(0).x, 0.01);
  EXPECT_EQ(s.position(0).y, -0.02);
}

TEST(HardCaseEmpty, StartIsFineAndRunDoesNothing) {
  SystemOptions o;
  o.effects = {.gravity = true, .friction = true, .rolling = false, .walls = true};
  System s(o, {paper_grain(0.1)}, Box{});
  const TimeStepReport rep = s.start();
  EXPECT_EQ(rep.limited_by, "empty");
  EXPECT_FALSE(rep.refused);
  EXPECT_TRUE(mentions(rep, "no particles"));
  s.run(100);
  EXPECT_EQ(s.time(), 0.0);
  EXPECT_EQ(s.steps(), 0);
  EXPECT_EQ(s.energy().total(), 0.0);
  EXPECT_EQ(s.contacts(), 0u);
  // A bad material is still refused with nothing to simulate.
  System bad(o, {paper_grain(1.5)}, Box{});
  EXPECT_THROW(bad.start(), ejecta::InputError);
  // Particles added later: start() again and it runs.
  s.add_particle({0, 0, 0.05}, {}, kR, 0, 1);
  EXPECT_THROW(s.step(), ejecta::InputError);  // not started since
  EXPECT_GT(s.start().dt, 0.0);
  s.run(10);
  EXPECT_EQ(s.steps(), 10);
}

// --- sleeping ------------------------------------------------------------------------------------

namespace {

// A 9 x 9 layer of grains resting on the floor of a walled box (a hair apart), no friction.
System resting_layer(double sleep_speed) {
  SystemOptions o;
  o.effects = {.gravity = true, .friction = true, .rolling = false, .walls = true};
  o.max_speed = 1.0;
  o.threads = 1;
  o.sleep_speed = sleep_speed;
  o.sleep_steps = 50;
  const double a = 2 * kR + 1e-6;
  Box box;
  box.lo = {0, 0, 0};
  box.hi = {9 * a, 9 * a, 0.02};
  System s(o, {paper_grain(0.3)}, box);
  for (int i = 0; i < 9; ++i)
    for (int j = 0; j < 9; ++j) s.add_particle({(i + 0.5) * a, (j + 0.5) * a, kR}, {}, kR, 0, 1);
  s.start();
  return s;
}

}  // namespace

TEST(Sleeping, OffByDefaultCostsNoMemory) {
  System plain = resting_layer(0.0), sleepy = resting_layer(1e-3);
  EXPECT_EQ(SystemOptions{}.sleep_speed, 0.0);
  plain.run(200);
  sleepy.run(200);
  EXPECT_EQ(plain.diagnostics().asleep, 0);
  EXPECT_EQ(plain.diagnostics().asleep_particle_steps, 0);
  EXPECT_LT(plain.bytes_per_particle(), sleepy.bytes_per_particle());
}

TEST(Sleeping, RestingGrainsSleepAndAFastOneWakesOnlyWhatItTouches) {
  System s = resting_layer(1e-3);
  s.run(400);  // the grains sink into the floor by their weight, then rest
  ASSERT_EQ(s.diagnostics().asleep, 81);
  EXPECT_EQ(norm2(s.velocity(0)), 0.0);  // asleep: at rest
  // A grain falling at 0.5 m/s from 2 mm above the middle of the layer: start() wakes
  // everything, the layer falls asleep again long before the grain lands and wakes what it hits.
  const double a = 2 * kR + 1e-6;
  s.add_particle({4.5 * a, 4.5 * a, 3 * kR + 2e-3}, {0, 0, -0.5}, kR, 0, 2);
  s.start();
  s.run(200);
  EXPECT_EQ(s.diagnostics().asleep, 81);
  std::vector<Vec3> before(82);
  for (std::size_t i = 0; i < s.size(); ++i) before[s.id(i)] = s.position(i);
  s.run(2800);
  const Diagnostics d = s.diagnostics();
  EXPECT_GT(d.wakeups, 0);
  EXPECT_GT(d.asleep_particle_steps, 81 * 2000);
  long moved_far = 0, asleep_far = 0, moved_near = 0;
  for (std::size_t i = 0; i < s.size(); ++i) {
    const Vec3 p = s.position(i);
    ASSERT_TRUE(finite(p) && finite(s.velocity(i)));
    if (s.type(i) != 1) continue;
    const Vec3 q = before[s.id(i)];
    const double r = std::hypot(q.x - 4.5 * a, q.y - 4.5 * a);
    const bool moved = std::sqrt(norm2({p.x - q.x, p.y - q.y, p.z - q.z})) > 1e-6 * kR;
    if (r > 3 * a) {
      asleep_far += norm2(s.velocity(i)) == 0.0;
      moved_far += moved;
    } else if (r < 0.5 * a) {
      moved_near += moved;
    }
  }
  EXPECT_EQ(moved_near, 1);   // the grain hit was woken and pushed into the floor
  EXPECT_GT(asleep_far, 30);  // the layer's rim slept through it
  EXPECT_EQ(moved_far, 0);
}

namespace {

// The 100 m/s impact of small_impact.toml (8-grain clump into a ~1800-grain bed) from one settled
// state, run to 2 ms with the given sleep_speed (0 = off) and projectile offset.
struct ImpactOutcome {
  long ejecta = 0;           // bed grains above the bed top by more than a diameter
  double ejecta_energy = 0;  // their kinetic energy (J)
  long displaced = 0;        // bed grains moved by more than a radius (the crater)
  double bed_energy = 0;     // kinetic energy of all bed grains (J)
  double wall_s = 0;         // in step()
  long asleep_particle_steps = 0, particle_steps = 0;
  long steps = 0, rebuilds = 0, escaped = 0;  // escaped: grains beyond a wall or the floor
  Diagnostics diag;
};

const std::filesystem::path kImpactScene =
    std::filesystem::path(EJECTA_SOURCE_DIR) / "scenes" / "dem" / "small_impact.toml";

ImpactOutcome impact_from(const std::filesystem::path& bed, double sleep_speed, double offset,
                          bool adaptive = false, double duration = 2e-3) {
  Scene sc = load_scene(kImpactScene);
  sc.system.threads = 1;
  sc.system.sleep_speed = sleep_speed;
  sc.system.adaptive_dt = adaptive;
  sc.system.sleep_steps = 50;
  sc.projectile.impact_x += offset;
  System s = make_system(sc);
  s.load(bed);
  std::vector<Vec3> x0(s.size());
  for (std::size_t i = 0; i < s.size(); ++i) x0[s.id(i)] = s.position(i);
  const double top = add_projectile(sc, s);
  s.set_max_speed(100.0);
  s.start();
  const double t_end = s.time() + duration;
  while (s.time() < t_end - 0.5 * s.dt()) s.step();
  ImpactOutcome o;
  const double r = sc.bed.radius;
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (s.type(i) != 1) continue;
    const Vec3 p = s.position(i), v = s.velocity(i), q = x0[s.id(i)];
    const double ke = 0.5 * s.mass(i) * norm2(v);
    o.bed_energy += ke;
    if (p.z > top + 2 * r) ++o.ejecta, o.ejecta_energy += ke;
    if (norm2({p.x - q.x, p.y - q.y, p.z - q.z}) > r * r) ++o.displaced;
  }
  o.wall_s = s.diagnostics().wall_s;
  o.asleep_particle_steps = s.diagnostics().asleep_particle_steps;
  o.particle_steps = s.diagnostics().steps * static_cast<long>(s.size());
  o.steps = s.diagnostics().steps;
  o.rebuilds = s.diagnostics().rebuilds;
  o.diag = s.diagnostics();
  const Box& b = s.box();
  for (std::size_t i = 0; i < s.size(); ++i) {
    const Vec3 p = s.position(i);
    o.escaped += !(p.x > b.lo.x && p.x < b.hi.x && p.y > b.lo.y && p.y < b.hi.y && p.z > b.lo.z);
  }
  return o;
}

// The chaotic spread. A granular impact is chaotic: moving the projectile by 1 um changes the
// outcome, and any change of the integration (sleeping, the step) changes it as a shift does.
// One pair of single runs is not enough at this size: at 2 ms a 1 um shift moved the bed energy
// by 0.1% where halving the fixed step moved it by 12%, and a test passed or failed as the
// rebuild schedule (any roundoff) changed. So each variant runs three times, the projectile at 0
// and +-1 um, to 5 ms; the variant's mean outcome must lie within twice the larger of the two
// ensembles' ranges, plus 1%, of the reference mean.
constexpr double kImpactDuration = 5e-3;
constexpr double kShifts[3] = {0.0, 1e-6, -1e-6};

std::vector<ImpactOutcome> impact_ensemble(const std::filesystem::path& bed, double sleep_speed,
                                           bool adaptive) {
  std::vector<ImpactOutcome> out;
  for (double shift : kShifts)
    out.push_back(impact_from(bed, sleep_speed, shift, adaptive, kImpactDuration));
  return out;
}

// The settled bed of small_impact.toml and the reference ensemble (fixed step, no sleeping),
// computed once.
struct ImpactReference {
  std::filesystem::path bed;
  std::vector<ImpactOutcome> fixed;
  ~ImpactReference() {
    std::error_code ec;
    if (!bed.empty()) std::filesystem::remove(bed, ec);
  }
};

const ImpactReference& impact_reference() {
  static const ImpactReference r = [] {
    ImpactReference out;
    Scene sc = load_scene(kImpactScene);
    sc.system.threads = 1;
    System bed = make_system(sc);
    prepare_bed(sc, bed, {}, nullptr);
    out.bed = std::filesystem::temp_directory_path() /
              ("dem_hard_cases_bed_" + std::to_string(::getpid()) + ".bin");
    bed.save(out.bed);
    out.fixed = impact_ensemble(out.bed, 0.0, false);
    return out;
  }();
  return r;
}

// The ensembles' outcomes agree (see above); prints them.
void expect_within_spread(const std::vector<ImpactOutcome>& ref,
                          const std::vector<ImpactOutcome>& other, const char* label) {
  auto check = [&](const char* what, auto get, double floor) {
    double m[2] = {0, 0}, lo[2] = {1e300, 1e300}, hi[2] = {-1e300, -1e300};
    for (int e = 0; e < 2; ++e) {
      const std::vector<ImpactOutcome>& v = e ? other : ref;
      for (const ImpactOutcome& o : v) {
        const double x = get(o);
        m[e] += x / static_cast<double>(v.size());
        lo[e] = std::min(lo[e], x);
        hi[e] = std::max(hi[e], x);
      }
    }
    const double range = std::max(hi[0] - lo[0], hi[1] - lo[1]);
    EXPECT_LE(std::abs(m[1] - m[0]), std::max(floor, 2.0 * range + 0.01 * std::abs(m[0])))
        << label << ": " << what;
    std::printf("  %s: %s %.4g [%.4g, %.4g] vs reference %.4g [%.4g, %.4g]\n", what, label, m[1],
                lo[1], hi[1], m[0], lo[0], hi[0]);
  };
  check("ejecta", [](const ImpactOutcome& o) { return static_cast<double>(o.ejecta); }, 1.0);
  check("ejecta energy (J)", [](const ImpactOutcome& o) { return o.ejecta_energy; }, 0.0);
  check("displaced grains", [](const ImpactOutcome& o) { return static_cast<double>(o.displaced); },
        0.0);
  check("bed energy (J)", [](const ImpactOutcome& o) { return o.bed_energy; }, 0.0);
}

}  // namespace

TEST(Sleeping, ASettledBedManyGrainsDeepFallsAsleepAndStaysAsleep) {
  // small_impact's settled bed left alone: its grains fall asleep within a few
  // sleep_steps and stay asleep. A sleeper's contacts with other sleepers are not evaluated, so
  // each neighbour that falls asleep (or wakes) removes (adds) a whole contact force from the
  // force it is tested on; deep in the bed that is many times the force change that wakes it.
  // Those jumps are not changes of the load and must not wake it. (Measured: 91 % asleep and 16
  // wakeups in the second 400 steps; tested on the jumps, 41 % and 5,568. Of the rest, 30 are
  // still faster than 1 cm/s; the others touch those, spin, or have not been calm for long.)
  const ImpactReference& R = impact_reference();
  Scene sc = load_scene(kImpactScene);
  sc.system.threads = 1;
  sc.system.sleep_speed = 0.01;
  sc.system.sleep_steps = 50;
  System s = make_system(sc);
  s.load(R.bed);
  s.start();
  s.run(400);
  const long n = static_cast<long>(s.size());
  const Diagnostics d1 = s.diagnostics();
  EXPECT_GT(d1.asleep, 0.85 * n) << d1.asleep << " of " << n;
  s.run(400);
  const Diagnostics d2 = s.diagnostics();
  EXPECT_GT(d2.asleep, 0.85 * n) << d2.asleep << " of " << n;
  EXPECT_LT(d2.wakeups - d1.wakeups, n / 20) << "wakeups in 400 steps at rest";
  for (std::size_t i = 0; i < s.size(); ++i) ASSERT_TRUE(finite(s.position(i)));
  std::printf("settled bed at rest: %ld of %ld asleep, %ld wakeups in the last 400 steps\n",
              d2.asleep, n, d2.wakeups - d1.wakeups);
}

TEST(Sleeping, ImpactAccuracyCostIsWithinTheChaoticSpread) {
  // Sleeping at 1 cm/s (sleep_steps 50) against the reference, within the chaotic spread (above).
  const ImpactReference& R = impact_reference();
  const std::vector<ImpactOutcome> sleepy = impact_ensemble(R.bed, 0.01, false);
  expect_within_spread(R.fixed, sleepy, "sleeping");
  long asleep = 0, total = 0;
  double wall_ref = 0, wall_sleepy = 0;
  for (std::size_t k = 0; k < sleepy.size(); ++k) {
    EXPECT_EQ(R.fixed[k].asleep_particle_steps, 0);
    // Sleeping engaged (3.0 % of the particle-steps over the 5 ms: the impact's disturbance
    // crosses the small bed early).
    EXPECT_GT(sleepy[k].asleep_particle_steps, 0.01 * sleepy[k].particle_steps);
    EXPECT_GT(R.fixed[k].ejecta, 0);
    EXPECT_GT(R.fixed[k].displaced, 50);
    asleep += sleepy[k].asleep_particle_steps, total += sleepy[k].particle_steps;
    wall_ref += R.fixed[k].wall_s, wall_sleepy += sleepy[k].wall_s;
  }
  std::printf("impact 5 ms x 3, 1 thread: wall %.3f s without sleeping, %.3f s with (%.1f%% "
              "asleep)\n",
              wall_ref, wall_sleepy, 100.0 * asleep / std::max(1L, total));
}

TEST(AdaptiveStep, ThePairLoopTakesTheSpeedsAListScanWould) {
  // An update of the adaptive step uses the speeds that the pair loop of the step before it
  // took (every list pair, a touching one with its stored energy, the walls, the grains); a
  // sleeping run scans the lists for them instead. With a threshold no grain comes near,
  // sleeping changes nothing else: both runs must take the same steps, set for the same speeds,
  // and end bit for bit in the same state, in fused regions (run) and step by step, on one
  // thread and on two.
  const ImpactReference& R = impact_reference();
  struct End {
    std::vector<StepChange> steps;
    std::vector<Vec3> x, v;
    long asleep = 0;
  };
  auto impact = [&](double sleep_speed, int threads) {
    Scene sc = load_scene(kImpactScene);
    sc.system.threads = threads;
    sc.system.sleep_speed = sleep_speed;
    sc.system.adaptive_dt = true;
    System s = make_system(sc);
    s.load(R.bed);
    add_projectile(sc, s);
    s.set_max_speed(100.0);
    s.start();
    s.run(700);
    for (int k = 0; k < 45; ++k) s.step();
    End e{s.dt_history(), {}, {}, s.diagnostics().asleep};
    for (std::size_t i = 0; i < s.size(); ++i)
      e.x.push_back(s.position(i)), e.v.push_back(s.velocity(i));
    return e;
  };
  for (const int threads : {1, 2}) {
    const End a = impact(0.0, threads), b = impact(1e-12, threads);
    EXPECT_EQ(b.asleep, 0);
    ASSERT_GT(a.steps.size(), 3u) << "the step changed during the impact";
    ASSERT_EQ(a.steps.size(), b.steps.size()) << threads << " threads";
    for (std::size_t k = 0; k < a.steps.size(); ++k) {
      EXPECT_EQ(a.steps[k].step, b.steps[k].step) << k;
      EXPECT_EQ(a.steps[k].dt, b.steps[k].dt) << k;
      EXPECT_EQ(a.steps[k].speed, b.steps[k].speed) << k;
    }
    ASSERT_EQ(a.x.size(), b.x.size());
    long differ = 0;
    for (std::size_t i = 0; i < a.x.size(); ++i)
      differ += a.x[i].x != b.x[i].x || a.x[i].y != b.x[i].y || a.x[i].z != b.x[i].z ||
                a.v[i].x != b.v[i].x || a.v[i].y != b.v[i].y || a.v[i].z != b.v[i].z;
    EXPECT_EQ(differ, 0) << threads << " threads";
    std::printf("%d thread(s): %zu step changes, the same in both\n", threads, a.steps.size());
  }

  // A lone grain thrown at the floor: its wall entry alone sets the speeds.
  auto bounce = [](double sleep_speed) {
    SystemOptions o;
    o.effects.gravity = o.effects.walls = o.effects.friction = true;
    o.adaptive_dt = true;
    o.sleep_speed = sleep_speed;
    o.threads = 1;
    System s(o, {paper_grain(0.5)}, Box{});
    s.add_particle({0.0, 0.0, 2.0 * kR}, {0.3, 0.0, -5.0}, kR, 0, 1);
    s.set_max_speed(0.1);
    s.start();
    s.run(400);
    return std::pair{s.dt_history(), s.position(0)};
  };
  const auto [a, xa] = bounce(0.0);
  const auto [b, xb] = bounce(1e-12);
  ASSERT_GT(a.size(), 2u) << "the step changed";
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t k = 0; k < a.size(); ++k) {
    EXPECT_EQ(a[k].dt, b[k].dt) << k;
    EXPECT_EQ(a[k].speed, b[k].speed) << k;
  }
  EXPECT_EQ(xa.x, xb.x);
  EXPECT_EQ(xa.z, xb.z);
}

TEST(AdaptiveStep, ImpactOutcomeIsWithinTheChaoticSpreadAndNothingTunnels) {
  // The adaptive step against the fixed one on the 100 m/s impact, within the chaotic spread
  // (above; measured with 8 shifts each, the crater's displaced grains were 489 +- 8 fixed and
  // 511 +- 8.5 adaptive, yet 481 +- 10 and 498 +- 12 with the margin at 1.2 and 4: ensemble
  // means of 8 scatter by ~15). No grain ends beyond a wall or the floor, none moved more than
  // 0.3 R in a step, contacts approaching faster than the speed the step was set for are rare
  // and by little, and the step grew as the flow slowed.
  const ImpactReference& R = impact_reference();
  const std::vector<ImpactOutcome> ad = impact_ensemble(R.bed, 0.0, true);
  expect_within_spread(R.fixed, ad, "adaptive");
  long steps[2] = {0, 0};
  for (std::size_t k = 0; k < ad.size(); ++k) {
    const ImpactOutcome& o = ad[k];
    EXPECT_EQ(o.escaped, 0) << k;
    EXPECT_EQ(R.fixed[k].escaped, 0) << k;
    EXPECT_EQ(o.diag.nonfinite, 0);
    EXPECT_EQ(o.diag.fast_moves, 0) << k;
    EXPECT_LT(o.diag.over_bound, o.steps / 100) << k;
    EXPECT_LT(o.diag.worst_over_bound, 1.5) << k;
    steps[0] += R.fixed[k].steps, steps[1] += o.steps;
    std::printf("adaptive impact 5 ms, shift %.0f um: %ld steps (fixed %ld), dt %.3g / %.3g / "
                "%.3g s, %ld updates, %ld contact-steps over the bound (worst %.2fx)\n",
                kShifts[k] * 1e6, o.steps, R.fixed[k].steps, o.diag.dt_min, o.diag.dt_median,
                o.diag.dt_max, o.diag.dt_updates, o.diag.over_bound, o.diag.worst_over_bound);
  }
  EXPECT_LT(steps[1], 0.75 * steps[0]);
}
