// The particle analysis without its significance gate (ParticleAnalysisOptions::significance_gate
// = false, `ejecta particles --no-significance-gate`): the paper's reading, a Gaussian fitted over
// n = 10..80 whatever the Poisson floor, its theta_c reported as "below_poisson_floor" when the
// gate would have said "sparse", and the gate's verdict beside it.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "ejecta/analysis/particles.hpp"
#include "ejecta/core/error.hpp"

using ejecta::ImpactAxis;
using ejecta::ParticleAnalysisOptions;
using ejecta::Snapshot;

namespace {

constexpr double kPi = std::numbers::pi;

// A uniform double in [0, 1) from the generator's bits (mt19937_64 is specified by the standard;
// the distributions are not).
double uniform(std::mt19937_64& rng) {
  return static_cast<double>(rng() >> 11) * 0x1.0p-53;
}

// Grains at radius 50 mm and height 100 mm above the floor of a 20 cm box, at azimuths phi.
Snapshot ring(const std::vector<double>& phis) {
  Snapshot s;
  s.step = 1;
  s.box_lo = {-0.1, -0.1, 0.0};
  s.box_hi = {0.1, 0.1, 0.2};
  s.source = "test";
  for (double phi : phis)
    s.add(static_cast<std::int64_t>(s.size()) + 1, 1, 0.05 * std::cos(phi), 0.05 * std::sin(phi),
          0.1, 0.0, 0.0, 0.0, 0.001);
  return s;
}

// n grains at independent uniform azimuths: a Poisson curtain, no pattern at all.
Snapshot poisson_curtain(int n, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<double> phis(n);
  for (double& phi : phis) phi = -kPi + 2.0 * kPi * uniform(rng);
  return ring(phis);
}

// n grains in clusters of `per_cluster` grains at uniform centres, each grain Gaussian about its
// centre with an angular spread sigma: the counts' power above the floor is
// N per_cluster exp(-sigma^2 n^2), a Gaussian in k_n = n / 2 pi with theta_c = 2 pi sigma.
Snapshot clustered_curtain(int n, int per_cluster, double sigma, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<double> phis;
  phis.reserve(n);
  while (static_cast<int>(phis.size()) < n) {
    const double centre = -kPi + 2.0 * kPi * uniform(rng);
    for (int i = 0; i < per_cluster && static_cast<int>(phis.size()) < n; ++i) {
      // Box-Muller on the generator's bits.
      const double u1 = 1.0 - uniform(rng), u2 = uniform(rng);
      const double g = std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * kPi * u2);
      phis.push_back(std::remainder(centre + sigma * g, 2.0 * kPi));
    }
  }
  return ring(phis);
}

ParticleAnalysisOptions ungated() {
  ParticleAnalysisOptions o;
  o.significance_gate = false;
  return o;
}

}  // namespace

TEST(ParticleGate, APoissonCurtainIsSparseWithTheGateAndBelowTheFloorWithout) {
  // 5000 grains, ten per box as in the paper's full DEM: nothing above the floor. With the gate
  // every curtain is "sparse" and unfitted; without it the fit runs, and no curtain is "ok": those
  // whose fit resolves a theta_c report it as "below_poisson_floor", the gate's "sparse" beside it;
  // the others end "unresolved". About a quarter resolve one (3 of the first 12 seeds, at
  // 0.05-0.08 rad), so 32 curtains hold at least one but for a 1e-4 chance.
  int below = 0;
  for (std::uint64_t seed = 1; seed <= 32; ++seed) {
    const Snapshot s = poisson_curtain(5000, seed);
    const auto gated = ejecta::analyse_particles(s, ImpactAxis{0, 0, 0.07});
    ASSERT_EQ(gated.status, "sparse") << "seed " << seed << ": " << gated.message;
    EXPECT_FALSE(gated.theta_rad);
    EXPECT_FALSE(gated.gate_status) << "only written without the gate";
    const auto r = ejecta::analyse_particles(s, ImpactAxis{0, 0, 0.07}, ungated());
    ASSERT_TRUE(r.gate_status);
    EXPECT_EQ(*r.gate_status, "sparse");
    EXPECT_NE(r.status, "ok") << "seed " << seed;
    EXPECT_EQ(r.significance, gated.significance) << "the same test, only not a gate";
    EXPECT_EQ(r.message.empty(), false);
    if (r.status == "below_poisson_floor") {
      ++below;
      ASSERT_TRUE(r.theta_rad && r.theta_err_rad);
      EXPECT_GE(*r.theta_rad, 2.0 * 2.0 * kPi / 512);
      EXPECT_EQ(r.message, gated.message) << "the gate's reason";
    } else {
      EXPECT_TRUE(r.status == "unresolved" || r.status == "no_fit") << r.status;
      EXPECT_FALSE(r.theta_rad);
    }
    const auto json = ejecta::particle_analysis_to_json(r);
    EXPECT_EQ(json["gate_status"], "sparse");
    EXPECT_EQ(json["status"], r.status);
  }
  EXPECT_GT(below, 0) << "the paper's reading gives a theta_c from counting noise alone";
}

TEST(ParticleGate, AClusteredCurtainIsOkEitherWay) {
  // 20000 grains in clusters of 40 with sigma = 0.01 rad (theta_c = 0.063 rad): the fit band
  // stands ~10^2 times above the floor, so the gate passes and its bypass changes nothing.
  const Snapshot s = clustered_curtain(20000, 40, 0.01, 7);
  const auto gated = ejecta::analyse_particles(s, ImpactAxis{0, 0, 0.07});
  const auto r = ejecta::analyse_particles(s, ImpactAxis{0, 0, 0.07}, ungated());
  ASSERT_EQ(gated.status, "ok") << gated.message;
  ASSERT_EQ(r.status, "ok") << r.message;
  ASSERT_TRUE(r.gate_status);
  EXPECT_EQ(*r.gate_status, "ok");
  EXPECT_GT(*r.significance, 5.0);
  EXPECT_EQ(*r.theta_rad, *gated.theta_rad);
  EXPECT_EQ(*r.theta_err_rad, *gated.theta_err_rad);
}

TEST(ParticleGate, TooFewGrainsStaySparseWithoutTheGate) {
  // Fewer grains than boxes: no spectrum to fit, gate or not; the gate is not reached.
  const auto r =
      ejecta::analyse_particles(poisson_curtain(300, 3), ImpactAxis{0, 0, 0.07}, ungated());
  EXPECT_EQ(r.status, "sparse");
  EXPECT_FALSE(r.gate_status);
  EXPECT_FALSE(r.theta_rad);
}

TEST(ParticleGate, WhittleWithoutTheGate) {
  // The Whittle fit's own significance is the likelihood ratio; without the gate a Poisson
  // curtain is never "ok" and says what the gate says.
  ParticleAnalysisOptions o = ungated();
  o.fit.method = ejecta::FitMethod::Whittle;
  for (std::uint64_t seed = 1; seed <= 4; ++seed) {
    const auto r =
        ejecta::analyse_particles(poisson_curtain(5000, seed), ImpactAxis{0, 0, 0.07}, o);
    EXPECT_NE(r.status, "ok") << "seed " << seed;
    ASSERT_TRUE(r.gate_status);
    EXPECT_EQ(*r.gate_status, "sparse");
  }
  const auto c =
      ejecta::analyse_particles(clustered_curtain(20000, 40, 0.01, 7), ImpactAxis{0, 0, 0.07}, o);
  EXPECT_EQ(c.status, "ok") << c.message;
  EXPECT_EQ(c.gate_status, "ok");
}

// poisson_null_spread: the same reading on curtains that hold no pattern.
TEST(ParticleGate, ThePoissonNullOfAClusteredCurtainPutsItBeyondEveryTrial) {
  // Clusters of 20 grains 0.02 rad wide: far above the floor, so no Poisson curtain of its count
  // reaches its significance and its p-value is the smallest a run of trials can give.
  const ImpactAxis axis{0.0, 0.0, 0.07};
  const auto observed =
      ejecta::analyse_particles(clustered_curtain(2000, 20, 0.02, 5), axis, ungated());
  ASSERT_TRUE(observed.significance);
  const int trials = 49;
  const ejecta::PoissonNull null = ejecta::poisson_null_spread(observed, ungated(), trials, 7);
  EXPECT_EQ(null.particles, observed.particles);
  EXPECT_EQ(null.trials, trials);
  int counted = 0;
  for (const auto& [status, count] : null.statuses) counted += count;
  EXPECT_EQ(counted, trials);
  ASSERT_TRUE(null.significance_p_value);
  EXPECT_DOUBLE_EQ(*null.significance_p_value, 1.0 / (1 + trials));
  ASSERT_TRUE(null.significance_p95);
  EXPECT_LT(*null.significance_p95, *observed.significance);
  EXPECT_LT(*null.significance_p95, 5.0);  // the gate's threshold holds for counting noise
  if (null.fitted > 0) {
    EXPECT_LE(*null.theta_p05_rad, *null.theta_median_rad);
    EXPECT_LE(*null.theta_median_rad, *null.theta_p95_rad);
  }
  // Deterministic for a seed, and another seed draws other curtains.
  const ejecta::PoissonNull again = ejecta::poisson_null_spread(observed, ungated(), trials, 7);
  EXPECT_EQ(again.significance_p95, null.significance_p95);
  EXPECT_EQ(again.fitted, null.fitted);
  const ejecta::PoissonNull other = ejecta::poisson_null_spread(observed, ungated(), trials, 8);
  EXPECT_NE(other.significance_p95, null.significance_p95);
}

TEST(ParticleGate, PoissonCurtainsHaveUniformPValuesAgainstThePoissonNull) {
  // A Poisson curtain is a draw from the null itself, so its p-value is uniform: of 40 curtains,
  // the number with p <= 0.2 is binomial(40, 0.2) (about 0.2 after the p-value's discreteness over
  // 49 trials). 99.9 % interval: 1 .. 17.
  const ImpactAxis axis{0.0, 0.0, 0.07};
  int low = 0;
  for (std::uint64_t seed = 100; seed < 140; ++seed) {
    const auto observed = ejecta::analyse_particles(poisson_curtain(1024, seed), axis, ungated());
    const ejecta::PoissonNull null = ejecta::poisson_null_spread(observed, ungated(), 49, seed);
    ASSERT_TRUE(null.significance_p_value);
    if (*null.significance_p_value <= 0.2) ++low;
  }
  EXPECT_GE(low, 1);
  EXPECT_LE(low, 17);
}

TEST(ParticleGate, ThePoissonNullRefusesNoTrials) {
  const auto observed = ejecta::analyse_particles(poisson_curtain(1024, 1),
                                                  ImpactAxis{0.0, 0.0, 0.07}, ungated());
  EXPECT_THROW(ejecta::poisson_null_spread(observed, ungated(), 0, 1), ejecta::InputError);
  ParticleAnalysisOptions o = ungated();
  o.poisson_null_trials = -1;
  EXPECT_THROW(ejecta::validate(o), ejecta::InputError);
}
