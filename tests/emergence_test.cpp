// The emergence patch (emergence.hpp): its controls give no pattern above the Poisson floor, and a
// patch with a known cluster pattern put in is recovered by the same measurement.
#include <gtest/gtest.h>

#include <cmath>
#include <map>

#include "ejecta/core/error.hpp"
#include "ejecta/stages/fit.hpp"
#include "ejecta/studies/emergence.hpp"

namespace {

using ejecta::EmergenceOptions;
using ejecta::EmergenceResult;

EmergenceOptions small_patch(std::uint64_t seed) {
  EmergenceOptions o;
  o.times = {0.5, 2.0, 8.0};
  o.collisions_end = 2.0;
  o.seed = seed;
  return o;
}

void expect_no_pattern(const EmergenceResult& r) {
  ASSERT_EQ(r.status, "ok") << r.message;
  for (const ejecta::EmergenceTime& t : r.times) {
    EXPECT_EQ(t.analysis.status, "sparse") << "t / t_e = " << t.t_over_te;
    ASSERT_TRUE(t.analysis.significance.has_value());
    EXPECT_LT(*t.analysis.significance, 5.0) << "t / t_e = " << t.t_over_te;
    EXPECT_FALSE(t.ratio.has_value());
  }
  EXPECT_FALSE(r.freeze_t_over_te.has_value());
}

TEST(Emergence, PatchHoldsTheLawsGrainsBetweenItsRadii) {
  const EmergenceOptions o = small_patch(3);
  const std::vector<ejecta::dem::Launch> launches = ejecta::patch_launches(o);
  // N(<x) of the law: the patch's share of the 56,859 grains, (x_hi^3 - x_lo^3) / (R^3 - r_in^3).
  const double share = (std::pow(o.patch_hi, 3) - std::pow(o.patch_lo, 3)) /
                       (std::pow(o.law.crater_radius, 3) - std::pow(o.law.inner_radius, 3));
  const double expected = share * static_cast<double>(o.law_grains);
  EXPECT_NEAR(static_cast<double>(launches.size()), expected, 4.0 * std::sqrt(expected));
  for (std::size_t i = 0; i < launches.size(); ++i) {
    const double x = std::hypot(launches[i].position.x, launches[i].position.y);
    EXPECT_GE(x, o.patch_lo);
    EXPECT_LT(x, o.patch_hi);
    if (i > 0) {
      EXPECT_LE(launches[i - 1].t, launches[i].t);
    }
  }
}

TEST(Emergence, WithoutCollisionsThereIsNoPattern) {
  for (std::uint64_t seed : {1u, 2u}) {
    EmergenceOptions o = small_patch(seed);
    o.collisions = false;
    const EmergenceResult r = ejecta::run_emergence(o);
    expect_no_pattern(r);
    EXPECT_EQ(r.joined, 0);
    EXPECT_GT(r.grains, o.bins);  // dense enough to be measured: not sparse for want of grains
  }
}

TEST(Emergence, ElasticCollisionsMakeNoPattern) {
  EmergenceOptions o = small_patch(1);
  o.material.restitution = 1.0;
  const EmergenceResult r = ejecta::run_emergence(o);
  expect_no_pattern(r);
  EXPECT_GT(r.joined, r.grains / 2);  // the collisions did run
  EXPECT_TRUE(r.times.front().colliding);
  EXPECT_FALSE(r.times.back().colliding);
}

TEST(Emergence, KnownClusterPatternIsRecovered) {
  // Clusters of ~10 grains of angular size theta_k put in at launch, no collisions. A cluster keeps
  // its angular size, so at every time the band's spectrum is the closed form's (kinematic.hpp
  // cluster_spectrum, with the band's N and pair count Q), and the measured theta_c is that
  // spectrum's fit over the same band; the pattern is frozen from the first snapshot on.
  const double kPi = 3.14159265358979323846;
  for (std::uint64_t seed : {5u, 6u}) {
    EmergenceOptions o = small_patch(seed);
    o.collisions = false;
    o.cluster_angle = 0.10;
    o.cluster_grains = 10.0;
    std::map<long, int> members;
    for (const ejecta::dem::Launch& l : ejecta::patch_launches(o)) ++members[l.cluster];
    double q = 0.0;
    for (const auto& [c, m] : members) q += static_cast<double>(m) * (m - 1);
    const EmergenceResult r = ejecta::run_emergence(o);
    ASSERT_EQ(r.status, "ok") << r.message;
    for (const ejecta::EmergenceTime& t : r.times) {
      const ejecta::ParticleAnalysis& a = t.analysis;
      ASSERT_EQ(a.status, "ok") << "t / t_e = " << t.t_over_te << ": " << a.message;
      ASSERT_EQ(a.particles, r.grains);  // every grain in flight, none landed yet
      const std::vector<double> e = ejecta::dem::cluster_spectrum(a.particles, q, 0.10, o.bins);
      std::vector<double> k, p;
      for (int n = o.fit_band.lo; n <= o.fit_band.hi; ++n)
        k.push_back(n / (2.0 * kPi)), p.push_back(e[n]);
      const ejecta::GaussianFit cf = ejecta::fit_gaussian(k, p);
      ASSERT_TRUE(cf.ok());
      const double th = *a.theta_rad, err = *a.theta_err_rad;
      EXPECT_LT(err, 0.3 * cf.lambda);
      EXPECT_NEAR(th, cf.lambda, 3.0 * err) << "seed " << seed << " t / t_e " << t.t_over_te;
      ASSERT_TRUE(t.ratio.has_value());
    }
    ASSERT_TRUE(r.freeze_t_over_te.has_value());
    EXPECT_EQ(*r.freeze_t_over_te, o.times.front());
  }
}

TEST(Emergence, BadOptionsNameWhatIsWrong) {
  EmergenceOptions o;
  o.patch_lo = 0.04, o.patch_hi = 0.03;
  EXPECT_THROW(ejecta::validate(o), ejecta::InputError);
  EmergenceOptions q;
  q.times = {1.0, 0.5};
  try {
    ejecta::validate(q);
    FAIL() << "decreasing times accepted";
  } catch (const ejecta::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("times"), std::string::npos) << e.what();
  }
}

}  // namespace
