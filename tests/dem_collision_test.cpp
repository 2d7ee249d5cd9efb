// Binary collisions and energy: the engine against the calibrated contact laws, at the time step
// the engine chooses itself.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <numbers>
#include <random>

#include "ejecta/core/error.hpp"
#include "ejecta/dem/scene.hpp"
#include "ejecta/dem/system.hpp"

using namespace ejecta::dem;

namespace {

Material paper_grain(double e) {
  Material m;  // docs/dem.md: 2700 kg/m^3, 9.4 MPa, nu 0.17
  m.restitution = e;
  return m;
}

Material glass(double e) {
  Material m;
  m.name = "glass";
  m.density = 2500;
  m.youngs_modulus = 63e9;
  m.poisson_ratio = 0.22;
  m.restitution = e;
  return m;
}

struct Collision {
  double restitution = 0;
  double duration = 0;  // force-active time
  double dt = 0;
  TimeStepReport report;
  Diagnostics diag;
};

// Two spheres of radius r approaching head-on at relative speed v, grain 0 of the first
// material and grain 1 of the last, stepped until they part; their first touch `offset` of a
// step after the start (the step is the one the engine chooses for them).
Collision head_on(const SystemOptions& o, const std::vector<Material>& materials, double r,
                  double v, double offset) {
  auto place = [&](System& s, double gap) {
    s.add_particle({-r - gap, 0, 0}, {v / 2, 0, 0}, r, 0, 1);
    s.add_particle({r + gap, 0, 0}, {-v / 2, 0, 0}, r, static_cast<int>(materials.size()) - 1, 1);
  };
  System probe(o, materials, Box{});  // the chosen step, to place the first touch
  place(probe, 1e-9);
  const double dt = probe.start().dt;
  System s(o, materials, Box{});
  place(s, 1e-9 + offset * v * dt / 2);
  Collision c;
  c.report = s.start();
  c.dt = s.dt();
  long active = 0;
  double prev = s.velocity(1).x;
  for (long k = 0; k < 100000; ++k) {
    s.step();
    const double now = s.velocity(1).x;
    const bool changed = now != prev;
    if (changed) ++active;
    prev = now;
    if (active > 0 && !changed && s.position(1).x - s.position(0).x > 2 * r) break;
  }
  c.restitution = (s.velocity(1).x - s.velocity(0).x) / v;
  c.duration = active * c.dt;
  c.diag = s.diagnostics();
  return c;
}

// Two 0.7 mm spheres of one material (the restitution must not depend on where in a step they
// meet: `offset`).
Collision collide(NormalModel model, const Material& m, double v, double offset = 0.0,
                  double steps_per_contact = SystemOptions{}.steps_per_contact) {
  SystemOptions o;
  o.model = model;
  o.steps_per_contact = steps_per_contact;
  o.max_speed = v;
  o.threads = 1;
  return head_on(o, {m}, 0.7e-3, v, offset);
}

}  // namespace

class Restitution : public ::testing::TestWithParam<std::tuple<NormalModel, double>> {};

TEST_P(Restitution, WithinOnePercentAtTheChosenStepPaperGrainAt1mps) {
  const auto [model, e] = GetParam();
  for (double offset : {0.0, 0.37, 0.81}) {
    const Collision c = collide(model, paper_grain(e), 1.0, offset);
    EXPECT_NEAR(c.restitution / e, 1.0, 0.01) << model_name(model) << " e " << e << " " << offset;
    EXPECT_EQ(c.report.limited_by, "contact");
  }
}

TEST_P(Restitution, WithinOnePercentAtTheChosenStepGlassAt100mps) {
  const auto [model, e] = GetParam();
  const Collision c = collide(model, glass(e), 100.0, 0.5);
  EXPECT_NEAR(c.restitution / e, 1.0, 0.01) << model_name(model) << " e " << e;
  EXPECT_TRUE(c.report.warnings.empty()) << c.report.warnings.front();
  EXPECT_EQ(c.diag.overlap_events, 0);
  EXPECT_LT(c.diag.worst_overlap, 0.1);
  EXPECT_EQ(c.diag.supersonic_events, 0);
}

TEST_P(Restitution, ContactDurationMatchesTheCalibratedContact) {
  const auto [model, e] = GetParam();
  const Collision c = collide(model, paper_grain(e), 1.0, 0.5);
  // Counted in whole steps: within a step and a half of the analytic (clamped) duration.
  EXPECT_NEAR(c.duration, c.report.contact_time, 1.5 * c.dt) << model_name(model) << " e " << e;
}

TEST_P(Restitution, WithinOnePercentAtPaperFullsStepsPerContact) {
  // scenes/paper_full.toml takes fewer steps per contact than the default (the error grows as
  // its inverse square, README "DEM knobs"); its own value must keep e within 1 %.
  const auto [model, e] = GetParam();
  const double spc =
      load_scene(std::filesystem::path(EJECTA_SOURCE_DIR) / "scenes/paper_full.toml")
          .system.steps_per_contact;
  double worst = 0.0;
  for (double offset : {0.0, 0.37, 0.81}) {
    const Collision c = collide(model, paper_grain(e), 1.0, offset, spc);
    worst = std::max(worst, std::abs(c.restitution / e - 1.0));
    ASSERT_EQ(c.report.limited_by, "contact");  // so the step is the contact time / spc
    EXPECT_NEAR(c.report.contact_time / c.dt, spc, 1e-9 * spc);
  }
  EXPECT_LT(worst, 0.01) << model_name(model) << " e " << e << " at " << spc << " steps per contact";
  std::printf("%s e %.1f, %.0f steps per contact: worst restitution error %.2f %%\n",
              model_name(model), e, spc, 100 * worst);
}

INSTANTIATE_TEST_SUITE_P(HookeAndHertz, Restitution,
                         ::testing::Combine(::testing::Values(NormalModel::kHooke,
                                                              NormalModel::kHertz),
                                            ::testing::Values(0.1, 0.5, 0.9)));

TEST(ContactDuration, ElasticHertzMatchesTheTextbookTime) {
  const Collision c = collide(NormalModel::kHertz, paper_grain(1.0), 1.0, 0.5);
  EXPECT_NEAR(c.duration, c.report.hertz_elastic_time, 1.5 * c.dt);
  EXPECT_NEAR(c.report.contact_time / c.report.hertz_elastic_time, 1.0, 2e-3);
}

TEST(ContactDuration, UnlikeGrainsCollideWithTheirPairsContact) {
  // A soft paper grain against a glass one, both elastic: the pair's contact (E*, R*, m* of the
  // two) sets the duration, not either material's own. Two materials of different contact
  // properties take the pair loop's indexed parameters; the paper grains' own pair would last
  // 1.3x longer, the glass grains' 0.04x as long.
  SystemOptions o;
  o.max_speed = 1.0;
  o.threads = 1;
  const Material a = paper_grain(1.0), b = glass(1.0);
  const double r = 0.7e-3, v = 1.0;
  const Collision c = head_on(o, {a, b}, r, v, 0.0);
  const double volume = 4.0 / 3.0 * std::numbers::pi * r * r * r;
  const double ma = a.density * volume, mb = b.density * volume;
  const double e_star = 1.0 / ((1 - a.poisson_ratio * a.poisson_ratio) / a.youngs_modulus +
                               (1 - b.poisson_ratio * b.poisson_ratio) / b.youngs_modulus);
  const double expected = hertz_elastic_contact_time(e_star, r / 2, ma * mb / (ma + mb), v);
  EXPECT_NEAR(c.duration, expected, 1.5 * c.dt);
  // Elastic: they part at the speed they met (within the step's 1 % accuracy).
  EXPECT_NEAR(c.restitution, 1.0, 0.01);
}

TEST(OverlapWarning, PaperSoftGrainsAt100mpsAreReported) {
  // 100 m/s is faster than these grains' 59 m/s bar-wave speed: the run must say so.
  const Collision c = collide(NormalModel::kHertz, paper_grain(0.1), 100.0, 0.5);
  ASSERT_FALSE(c.report.warnings.empty());
  EXPECT_NE(c.report.warnings.front().find("bar-wave"), std::string::npos);
  EXPECT_GT(c.report.max_overlap_estimate, 1.0);
  EXPECT_GT(c.diag.overlap_events, 0);
  EXPECT_GT(c.diag.worst_overlap, 1.0);  // LIGGGHTS: 1.72 R, silently
  EXPECT_GT(c.diag.supersonic_events, 0);
  EXPECT_NEAR(c.diag.fastest_approach, 100.0, 1.0);
}

TEST(OverlapWarning, CountsStartAgainWithEachPhase) {
  // A deep, supersonic contact, then the system started again (as a scene does when it adds its
  // projectile): the new phase's diagnostics hold none of the first phase's events or extremes.
  SystemOptions o;
  o.max_speed = 100.0;
  o.threads = 1;
  System s(o, {paper_grain(0.1)}, Box{});
  const double r = 0.7e-3;
  s.add_particle({-r - 1e-6, 0, 0}, {50, 0, 0}, r, 0, 1);
  s.add_particle({r + 1e-6, 0, 0}, {-50, 0, 0}, r, 0, 1);
  s.start();
  s.run(4000);
  const Diagnostics first = s.diagnostics();
  ASSERT_GT(first.overlap_events, 0);
  ASSERT_GT(first.worst_overlap, 1.0);
  ASSERT_GT(first.supersonic_events, 0);
  ASSERT_GT(s.position(1).x - s.position(0).x, 2 * r);  // apart again
  s.add_particle({0, 1.0, 0}, {}, r, 0, 1);  // far from both
  s.start();
  s.run(100);
  const Diagnostics second = s.diagnostics();
  EXPECT_EQ(second.overlap_events, 0);
  EXPECT_EQ(second.worst_overlap, 0.0);
  EXPECT_EQ(second.supersonic_events, 0);
  EXPECT_EQ(second.fastest_approach, 0.0);
  EXPECT_EQ(second.steps, first.steps + 100);  // the lifetime sums go on
}

TEST(TimeStep, GivenStepThatWouldTunnelIsRefused) {
  SystemOptions o;
  o.max_speed = 100.0;
  o.dt = 1e-4;  // the 0.7 mm grains move 10 mm = 14 R per step
  System s(o, {paper_grain(0.5)}, Box{});
  s.add_particle({0, 0, 0}, {}, 0.7e-3, 0, 1);
  const TimeStepReport rep = s.start();
  EXPECT_TRUE(rep.refused);
  EXPECT_THROW(s.step(), ejecta::InputError);
}

namespace {

// N grains with random velocities in a small walled box, no gravity, no friction, e = 1.
double energy_drift(NormalModel model, double steps_per_contact, long steps, int threads,
                    long* collisions, bool adaptive = false, std::size_t* dt_changes = nullptr,
                    double* rise = nullptr) {
  SystemOptions o;
  o.model = model;
  o.effects.walls = true;
  o.max_speed = 2.0;
  o.adaptive_dt = adaptive;
  o.adapt_min_speed = 0.05;  // let the step follow the gas's ~1 m/s speeds both ways
  o.steps_per_contact = steps_per_contact;
  o.threads = threads;
  Box box;
  box.lo = {0, 0, 0};
  box.hi = {0.01, 0.01, 0.01};
  System s(o, {paper_grain(1.0)}, box);
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(-1, 1);
  const double r = 0.7e-3;
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j)
      for (int k = 0; k < 4; ++k)
        s.add_particle({(i + 0.5) * 2.4e-3, (j + 0.5) * 2.4e-3, (k + 0.5) * 2.4e-3},
                       {0.5 * u(rng), 0.5 * u(rng), 0.5 * u(rng)}, r, 0, 1);
  s.start();
  const double e0 = s.energy().total();
  double worst = 0;
  long touching_steps = 0;
  for (long n = 0; n < steps; ++n) {
    s.step();
    if (n % 50 == 0) {
      const double e = s.energy().total() / e0 - 1;
      worst = std::max(worst, std::abs(e));
      if (rise) *rise = std::max(*rise, e);
    }
    touching_steps += static_cast<long>(s.contacts());
  }
  if (dt_changes) *dt_changes = s.dt_history().size() - 1;
  *collisions = static_cast<long>(touching_steps / steps_per_contact);  // ~ pair contacts
  return worst;
}

}  // namespace

TEST(Energy, ConservedToOnePartPerMillionOverManyCollisions) {
  // Verlet is symplectic: the energy error is bounded, not drifting, and shrinks as dt^2. Below
  // 1e-6 over hundreds of collisions (KE + elastic) takes 300 steps per contact for Hertz and
  // 600 for Hooke, whose force has a kink at first touch (measured: 2e-6 at 300).
  for (auto [model, spc] :
       {std::pair{NormalModel::kHertz, 300.0}, std::pair{NormalModel::kHooke, 600.0}}) {
    long collisions = 0;
    const double drift = energy_drift(model, spc, static_cast<long>(130 * spc), 1, &collisions);
    EXPECT_LT(drift, 1e-6) << model_name(model);
    EXPECT_GT(collisions, 100) << model_name(model);
  }
}

TEST(Energy, BoundedAtTheAutomaticStep) {
  long collisions = 0;
  const double drift = energy_drift(NormalModel::kHertz, 30.0, 8000, 1, &collisions);
  EXPECT_LT(drift, 1e-3);
  EXPECT_GT(collisions, 20);
}

namespace {

// Two equal grains held by SJKR cohesion at their equilibrium overlap, pulled apart at relative
// speed v. With e = 1 the contact is conservative, so they part exactly when
// m*/2 v^2 > W = integral over [0, delta_eq] of (k A(delta) - F_hertz(delta)).
struct CohesivePair {
  double delta_eq = 0, threshold = 0;  // m, m/s (analytic)
};

CohesivePair cohesive_pair(const Material& m, double r) {
  const double e_star = effective_youngs_modulus(m, m), r_eff = r / 2;
  const double mass = m.density * 4.0 / 3.0 * std::numbers::pi * r * r * r;
  const double k = m.cohesion_energy_density;
  auto net = [&](double delta) {  // attraction minus repulsion
    const double half = r - delta / 2;
    return k * std::numbers::pi * (r * r - half * half) -
           4.0 / 3.0 * e_star * std::sqrt(r_eff * delta) * delta;
  };
  double lo = 1e-12 * r, hi = r;  // net > 0 below delta_eq, < 0 above
  for (int it = 0; it < 200; ++it) {
    const double mid = 0.5 * (lo + hi);
    (net(mid) > 0 ? lo : hi) = mid;
  }
  CohesivePair p;
  p.delta_eq = 0.5 * (lo + hi);
  const int n = 20000;  // Simpson
  double w = 0;
  for (int i = 0; i <= n; ++i) {
    const double c = (i == 0 || i == n) ? 1 : (i % 2 ? 4 : 2);
    w += c * net(p.delta_eq * i / n);
  }
  w *= p.delta_eq / n / 3;
  p.threshold = std::sqrt(2 * w / (mass / 2));
  return p;
}

// True when the pair is still touching after `steps` (started at delta_eq, parting at v).
bool stays_stuck(const Material& m, double r, double v, long steps, int threads) {
  SystemOptions o;
  o.effects.cohesion = true;
  o.threads = threads;
  System s(o, {m}, Box{});
  const double d = 2 * r - cohesive_pair(m, r).delta_eq;
  s.add_particle({-d / 2, 0, 0}, {-v / 2, 0, 0}, r, 0, 1);
  s.add_particle({d / 2, 0, 0}, {v / 2, 0, 0}, r, 0, 1);
  s.start();
  s.run(steps);
  const double dx = std::abs(s.position(1).x - s.position(0).x);
  return dx < 2 * r;
}

}  // namespace

TEST(Cohesion, GrainsStickBelowTheAnalyticSeparationSpeedAndPartAbove) {
  Material m = paper_grain(1.0);
  m.cohesion_energy_density = 1.5e5;  // J/m^3: equilibrium overlap ~1% of R
  const double r = 0.7e-3;
  const CohesivePair p = cohesive_pair(m, r);
  EXPECT_GT(p.delta_eq, 0.003 * r);
  EXPECT_LT(p.delta_eq, 0.03 * r);
  EXPECT_GT(p.threshold, 0.005);  // a few cm/s
  // Measured: stuck at 0.99 of the threshold, parted at 1.01 (Verlet's O(dt^2) energy error).
  EXPECT_TRUE(stays_stuck(m, r, 0.97 * p.threshold, 6000, 1)) << p.threshold;
  EXPECT_FALSE(stays_stuck(m, r, 1.03 * p.threshold, 6000, 1)) << p.threshold;
  // At rest at delta_eq they stay where they are (the equilibrium): no drift apart or together.
  EXPECT_TRUE(stays_stuck(m, r, 0.0, 6000, 1));
}

TEST(Cohesion, OffWithoutTheEffectAndWithZeroDensity) {
  Material m = paper_grain(1.0);
  m.cohesion_energy_density = 1.5e5;
  const double r = 0.7e-3;
  const double v = 0.5 * cohesive_pair(m, r).threshold;
  // The same pair at half the threshold: without the effect nothing holds it (they part).
  SystemOptions o;
  o.threads = 1;
  System s(o, {m}, Box{});
  const double d = 2 * r - cohesive_pair(m, r).delta_eq;
  s.add_particle({-d / 2, 0, 0}, {-v / 2, 0, 0}, r, 0, 1);
  s.add_particle({d / 2, 0, 0}, {v / 2, 0, 0}, r, 0, 1);
  s.start();
  s.run(6000);
  EXPECT_GT(s.position(1).x - s.position(0).x, 2 * r);
  // The effect on with k = 0 behaves as no cohesion at all, bit for bit.
  Material plain = paper_grain(1.0);
  auto run = [&](bool effect) {
    SystemOptions q;
    q.threads = 1;
    q.effects.cohesion = effect;
    System t(q, {plain}, Box{});
    t.add_particle({-r, 0, 0}, {0.3, 0, 0}, r, 0, 1);
    t.add_particle({r + 1e-5, 0, 0}, {-0.3, 0, 0}, r, 0, 1);
    t.start();
    t.run(3000);
    return std::pair{t.position(0).x, t.velocity(1).x};
  };
  EXPECT_EQ(run(true), run(false));
  Material bad = paper_grain(1.0);
  bad.cohesion_energy_density = -1;
  EXPECT_NE(validate(bad).find("cohesion_energy_density"), std::string::npos);
}

// ---------------------------------------------------------------------------------------------
// The adaptive time step (SystemOptions::adaptive_dt).

namespace {

// Two 0.7 mm grains approaching head-on at 1 m/s in a scene declared for 50 m/s: start() picks
// the 50 m/s step and the adaptive step grows (by 1% per step here) from the first step on,
// through the whole contact, towards the 2 m/s step (the margin 2 on the 1 m/s approach).
struct AdaptiveCollision {
  double restitution = 0;
  double dt_first = 0, dt_last = 0;
  long changes_in_contact = 0;
  Diagnostics diag;
};

AdaptiveCollision adaptive_collision(double e) {
  SystemOptions o;
  o.model = NormalModel::kHertz;
  o.max_speed = 50.0;
  o.threads = 1;
  o.adaptive_dt = true;
  o.adapt_every = 1;
  o.adapt_growth = 1.01;
  System s(o, {paper_grain(e)}, Box{});
  const double r = 0.7e-3, v = 1.0;
  s.add_particle({-r - 1e-5, 0, 0}, {v / 2, 0, 0}, r, 0, 1);
  s.add_particle({r + 1e-5, 0, 0}, {-v / 2, 0, 0}, r, 0, 1);
  AdaptiveCollision c;
  const TimeStepReport rep = s.start();
  EXPECT_TRUE(rep.adaptive);
  c.dt_first = s.dt();
  bool touched = false;
  for (long k = 0; k < 100000; ++k) {
    const double before = s.dt();
    s.step();
    const bool touching = s.contacts() > 0;
    touched |= touching;
    if (touching && s.dt() != before) ++c.changes_in_contact;
    if (touched && !touching && s.position(1).x - s.position(0).x > 2 * r + 1e-6) break;
  }
  c.restitution = (s.velocity(1).x - s.velocity(0).x) / v;
  c.dt_last = s.dt();
  c.diag = s.diagnostics();
  return c;
}

// A grain at 20 m/s flying at the floor (walls, no gravity: the rebound speed is exact): in free
// flight nothing can touch it and the step grows to the at-rest one; the rebuild that lists the
// floor brings it back down at once, before the contact, to the step of a contact with the wall
// at 20 m/s (m* = m, R* = R: 2^(1/5) times as long as the pair contact the fixed step is for).
struct WallBounce {
  double restitution = 0;
  double dt_flight = 0, dt_contact = 0, dt_fixed = 0;  // largest in flight, at first touch
  long steps_touching = 0;
  Diagnostics diag;
};

// One Hertz grain in a box with walls, the adaptive step on; the scene's max_speed is low, so
// start() sets the step for the grain's own speed.
SystemOptions adaptive_wall_options() {
  SystemOptions o;
  o.model = NormalModel::kHertz;
  o.effects.walls = true;
  o.max_speed = 0.5;  // raised to the grain's 20 m/s by start()
  o.threads = 1;
  o.adaptive_dt = true;
  return o;
}

WallBounce adaptive_wall_bounce(double e) {
  const SystemOptions o = adaptive_wall_options();
  Box box;
  box.lo = {-0.01, -0.01, 0.0};
  box.hi = {0.01, 0.01, 0.05};
  const double r = 0.7e-3, v = 20.0;
  WallBounce w;
  {
    SystemOptions f = o;
    f.adaptive_dt = false;
    System fixed(f, {paper_grain(e)}, box);
    fixed.add_particle({0, 0, 0.01}, {0, 0, -v}, r, 0, 1);
    w.dt_fixed = fixed.start().dt;
  }
  System s(o, {paper_grain(e)}, box);
  s.add_particle({0, 0, 0.01}, {0, 0, -v}, r, 0, 1);
  s.start();
  bool touched = false;
  for (long k = 0; k < 100000; ++k) {
    s.step();
    const bool touching = s.position(0).z < r;
    w.steps_touching += touching;
    if (!touched && !touching) w.dt_flight = std::max(w.dt_flight, s.dt());
    if (touching && !touched) w.dt_contact = s.dt();  // the step the contact began with
    touched |= touching;
    if (touched && s.position(0).z > 2 * r) break;
  }
  w.restitution = s.velocity(0).z / v;
  w.diag = s.diagnostics();
  return w;
}

}  // namespace

TEST(AdaptiveStep, HeadOnPairWhoseStepGrowsThroughTheContactKeepsTheRestitution) {
  for (double e : {0.1, 0.9}) {
    const AdaptiveCollision c = adaptive_collision(e);
    EXPECT_NEAR(c.restitution / e, 1.0, 0.01) << "e " << e;
    EXPECT_GT(c.changes_in_contact, 5) << "e " << e;  // the step changed during the contact
    EXPECT_GT(c.dt_last, 1.5 * c.dt_first) << "e " << e;
    EXPECT_EQ(c.diag.over_bound, 0) << "e " << e;
    EXPECT_LT(c.diag.dt_min, c.diag.dt_max);
    std::printf("adaptive pair e %.2f: measured %.5f, dt %.3g -> %.3g s, %ld changes in contact\n",
                e, c.restitution, c.dt_first, c.dt_last, c.changes_in_contact);
  }
}

TEST(AdaptiveStep, GrainHittingTheFloorFastKeepsTheRestitution) {
  for (double e : {0.1, 0.9}) {
    const WallBounce w = adaptive_wall_bounce(e);
    EXPECT_NEAR(w.restitution / e, 1.0, 0.01) << "e " << e;
    EXPECT_GT(w.dt_flight, 1.5 * w.dt_fixed) << "e " << e;  // grew in free flight
    // and was back for the contact: the wall's, longer than the pair contact's
    EXPECT_GT(w.dt_contact, w.dt_fixed) << "e " << e;
    EXPECT_LE(w.dt_contact, std::pow(2.0, 0.2) * w.dt_fixed * (1 + 1e-12)) << "e " << e;
    EXPECT_GE(w.steps_touching, adaptive_wall_options().steps_per_contact) << "e " << e;
    EXPECT_EQ(w.diag.over_bound, 0) << "e " << e;
    EXPECT_EQ(w.diag.fast_moves, 0) << "e " << e;
    std::printf(
        "adaptive wall bounce e %.2f at 20 m/s: measured %.5f, dt fixed %.3g, in flight "
        "%.3g, at first touch %.3g s, %ld steps touching\n",
        e, w.restitution, w.dt_fixed, w.dt_flight, w.dt_contact, w.steps_touching);
  }
}

// A grain gliding at 20 m/s along a side wall, a hair away from it, cannot close in on it: the
// step is set by its speed along the wall's normal (none here), not by its speed, and grows to
// the at-rest one, capped only by the displacement rule at 20 m/s.
TEST(AdaptiveStep, GrainGlidingAlongAWallDoesNotShortenTheStep) {
  const SystemOptions o = adaptive_wall_options();
  Box box;
  box.lo = {-0.01, -0.05, 0.0};
  box.hi = {0.01, 0.05, 0.05};
  const double r = 0.7e-3, v = 20.0;
  System s(o, {paper_grain(0.1)}, box);
  s.add_particle({box.lo.x + r + 1e-6, -0.04, 0.01}, {0, v, 0}, r, 0, 1);
  const TimeStepReport rep = s.start();
  const double dt0 = s.dt();
  for (int k = 0; k < 400 && s.position(0).y < 0.03; ++k) s.step();
  const double dt_move = o.max_step_fraction * r / (o.adapt_margin * v);
  EXPECT_NEAR(s.dt(), std::min(rep.rest_dt, dt_move), 1e-12) << "start " << dt0;
  EXPECT_GT(s.dt(), 1.5 * dt0);
  EXPECT_EQ(s.diagnostics().over_bound, 0);
  std::printf("gliding grain at 20 m/s: dt %.3g s at start, %.3g s along the wall (rest %.3g)\n",
              dt0, s.dt(), rep.rest_dt);
}

TEST(AdaptiveStep, EnergyOfAnElasticGasNeverGrows) {
  // The elastic gas of Energy.ConservedToOnePartPerMillion with the adaptive step: its step now
  // follows the relative speeds in the lists (it changes hundreds of times), still within 1e-6.
  long collisions = 0;
  std::size_t changes = 0;
  double rise = -1.0;
  const double drift =
      energy_drift(NormalModel::kHertz, 300.0, 39000, 1, &collisions, true, &changes, &rise);
  EXPECT_LT(drift, 1e-6);
  EXPECT_LT(rise, 1e-6);
  EXPECT_GT(collisions, 100);
  EXPECT_GT(changes, 100u);
  std::printf("adaptive elastic gas: |dE|/E %.3g (largest rise %.3g), %ld collisions, %zu step "
              "changes\n", drift, rise, collisions, changes);
}

namespace {
// A grain of radius r at 10 m/s, 20 mm from a resting one, on one thread.
System flyer_onto_resting_grain(SystemOptions o, double r) {
  o.max_speed = 10.0;
  o.threads = 1;
  System s(o, {paper_grain(0.5)}, Box{});
  s.add_particle({-0.02, 0, 0}, {10.0, 0, 0}, r, 0, 1);
  s.add_particle({2 * r, 0, 0}, {0, 0, 0}, r, 0, 1);
  return s;
}

// Flies grain 0 onto grain 1 and on until they are 4 r apart: the rebuilds done when they first
// touched (-1: never).
long rebuilds_at_first_touch(System& s, double r) {
  long touched_at = -1;
  for (long k = 0; k < 100000; ++k) {
    s.step();
    if (touched_at < 0 && s.contacts() > 0) touched_at = s.diagnostics().rebuilds;
    if (touched_at >= 0 && s.position(1).x - s.position(0).x > 4 * r) break;
  }
  return touched_at;
}
}  // namespace

TEST(VerletList, OneFastGrainRebuildsOncePerSkinAndMissesNoContact) {
  // A grain flying 20 mm at 10 m/s onto a resting one: a pair's distance changes by at most
  // |d_i| + |d_j|, so with one grain moving the lists hold until it has moved a whole skin
  // (the usual max |d| < skin / 2 test rebuilt twice as often); the collision is still found
  // at first touch (restitution within 1%).
  SystemOptions o;
  o.skin_steps = 0.0;  // one skin for all (the next test: the flyer's own wider skin)
  const double r = 0.7e-3;
  System s = flyer_onto_resting_grain(o, r);
  const TimeStepReport rep = s.start();
  const long touched_at = rebuilds_at_first_touch(s, r);
  ASSERT_GE(touched_at, 0);
  const double flight = 0.02;  // the flyer's travel to first touch (centres 2 r apart)
  // A rebuild at the first step whose displacement reaches the skin: every ceil(skin / v dt) steps.
  const double per_rebuild = std::ceil(rep.skin / (10.0 * rep.dt)) * 10.0 * rep.dt;
  EXPECT_NEAR(touched_at, flight / per_rebuild, 2.0);
  EXPECT_LT(touched_at, 0.6 * flight / (0.5 * rep.skin));
  // Momentum goes to the resting grain: v1' = (1 + e) / 2 * 10 m/s for equal masses.
  EXPECT_NEAR(s.velocity(1).x / (0.75 * 10.0), 1.0, 0.01);
}

TEST(VerletList, AFastGrainsWiderSkinRebuildsLessAndMissesNoContact) {
  // The same flight with SystemOptions::skin_steps: the flyer's skin is 2 skin_steps v dt, capped
  // at skin_cap skins. Its pair with the resting grain was listed below half the two skins
  // together, and the resting grain has not moved: a rebuild when the flyer has moved
  // (its skin + the base skin) / 2, and the collision still found at first touch.
  const SystemOptions o;
  const double r = 0.7e-3;
  System s = flyer_onto_resting_grain(o, r);
  const TimeStepReport rep = s.start();
  const long touched_at = rebuilds_at_first_touch(s, r);
  ASSERT_GE(touched_at, 0);
  const double flyer_skin = std::min(o.skin_cap * rep.skin, 2 * o.skin_steps * 10.0 * rep.dt);
  ASSERT_GT(flyer_skin, 2 * rep.skin);
  const double reach = 0.5 * (flyer_skin + rep.skin);
  const double per_rebuild = std::ceil(reach / (10.0 * rep.dt)) * 10.0 * rep.dt;
  EXPECT_NEAR(touched_at, 0.02 / per_rebuild, 2.0);
  EXPECT_NEAR(s.velocity(1).x / (0.75 * 10.0), 1.0, 0.01);
}
