// Kinematic curtain mode (kinematic.hpp): the launch law and its sampling, the Gaussian random
// field's variance and covariance, ballistic flight, the launch-statistics fit (recovering a known
// law, and the real LIGGGHTS run whose numbers are the scene's defaults), which mechanism makes the
// azimuthal pattern, the collisions path through dem::System, the scene table and its errors.
#include "ejecta/dem/kinematic.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <numbers>
#include <string>
#include <vector>

#include "ejecta/dem/scene.hpp"
#include "ejecta/error.hpp"
#include "ejecta/particles.hpp"

namespace fs = std::filesystem;
using namespace ejecta;
using namespace ejecta::dem;

namespace {

constexpr double kPi = std::numbers::pi;
const Vec3 kGravity{0.0, 0.0, -9.81};

// The snapshot of launched grains at time t (ballistic), as the particle analysis reads it.
Snapshot ballistic_snapshot(const std::vector<Launch>& launches, double t, double zs) {
  Snapshot s;
  s.box_lo = {-0.1, -0.1, 0.0};
  s.box_hi = {0.1, 0.1, 0.15};
  s.step = std::lround(t * 1e6);
  s.time_s = t;
  std::int64_t id = 1;
  for (const Launch& l : launches) {
    if (l.t > t) break;
    Vec3 p, v;
    ballistic_state(l, t, zs, kGravity, p, v);
    s.add(id++, 1, p.x, p.y, p.z, v.x, v.y, v.z, 0.7e-3);
  }
  return s;
}


}  // namespace

TEST(Kinematic, LaunchLawAndRadiusQuantile) {
  LaunchLaw law;
  law.crater_radius = 0.08;
  law.inner_radius = 0.01;
  law.speed_coefficient = 0.6;
  law.mu = 0.4;
  law.number_exponent = 3.0;
  // v(R) = C sqrt(g R); halving x multiplies v by 2^(1/mu).
  EXPECT_NEAR(launch_speed(law, 0.08, 9.81), 0.6 * std::sqrt(9.81 * 0.08), 1e-12);
  EXPECT_NEAR(launch_speed(law, 0.02, 9.81) / launch_speed(law, 0.04, 9.81), std::pow(2.0, 2.5),
              1e-9);
  EXPECT_NEAR(launch_radius_quantile(law, 0.0), 0.01, 1e-12);
  EXPECT_NEAR(launch_radius_quantile(law, 1.0), 0.08, 1e-12);
  // The fraction launched inside x is (x^3 - r_in^3) / (R^3 - r_in^3).
  const double x = launch_radius_quantile(law, 0.3);
  EXPECT_NEAR((std::pow(x, 3) - 1e-6) / (std::pow(0.08, 3) - 1e-6), 0.3, 1e-12);
  law.time_coefficient = 0.05;
  law.time_exponent = 2.0;
  EXPECT_NEAR(launch_time(law, 0.04), 0.05 * 0.25, 1e-15);
}

TEST(Kinematic, GaussianFieldHasUnitVarianceAndGaussianCovariance) {
  const double l = 0.004;
  double s0 = 0, s1 = 0, s2 = 0;
  long n = 0;
  for (std::uint64_t seed = 1; seed <= 16; ++seed) {
    const GaussianField f(0.1, l, seed);
    EXPECT_NEAR(f.spacing(), l / 4.0, 1e-15);
    for (double y = -0.08; y <= 0.08; y += 0.002)
      for (double x = -0.08; x <= 0.08; x += 0.002) {
        const double a = f.value(x, y);
        s0 += a * a;
        s1 += a * f.value(x + l, y);          // d = l: exp(-1/2)
        s2 += a * f.value(x, y + 2.0 * l);    // d = 2 l: exp(-2)
        ++n;
      }
  }
  // Read between grid points the bilinear interpolation keeps ~97% of the variance.
  EXPECT_NEAR(s0 / n, 1.0, 0.05);  // ~6000 correlation areas: 2% standard error
  EXPECT_NEAR(s1 / s0, std::exp(-0.5), 0.05);
  EXPECT_NEAR(s2 / s0, std::exp(-2.0), 0.05);
}

TEST(Kinematic, BallisticFlightRisesAndLands) {
  Launch l;
  l.t = 0.01;
  l.position = {0.02, 0.0, 0.07};
  l.velocity = {1.0, 0.0, 1.0};
  Vec3 p, v;
  bool landed = true;
  ballistic_state(l, 0.01 + 1.0 / 9.81, 0.07, kGravity, p, v, &landed);  // the apex
  EXPECT_FALSE(landed);
  EXPECT_NEAR(p.z, 0.07 + 1.0 / (2 * 9.81), 1e-12);
  EXPECT_NEAR(v.z, 0.0, 1e-12);
  EXPECT_NEAR(p.x, 0.02 + 1.0 / 9.81, 1e-12);
  ballistic_state(l, 1.0, 0.07, kGravity, p, v, &landed);  // long after: at rest where it landed
  EXPECT_TRUE(landed);
  EXPECT_NEAR(p.x, 0.02 + 2.0 / 9.81, 1e-12);
  EXPECT_EQ(p.z, 0.07);
  EXPECT_EQ(v.x, 0.0);
}

TEST(Kinematic, LaunchFitRecoversAKnownLaw) {
  KinematicSpec k;
  k.law.speed_coefficient = 1.0;  // v(R) 0.87 m/s: every grain rises above min_height
  k.law.mu = 0.45;
  k.law.angle_deg = 50.0;
  k.law.time_coefficient = 0.06;
  k.law.time_exponent = 3.0;
  k.law.number_exponent = 2.5;
  k.fluctuation_ratio = 0.05;
  k.correlation_length = 0.0;  // independent fluctuations
  k.grains = 6000;
  k.surface_z = 0.07;
  const auto launches = draw_launches(k, 0.0, 0.0, kGravity, 3);
  std::vector<Snapshot> snaps;
  for (double t = 0.0; t <= 0.0801; t += 0.004) snaps.push_back(ballistic_snapshot(launches, t, 0.07));
  LaunchFitOptions o;
  const LaunchStatistics st = fit_launch_statistics(snaps, 0.0, 0.0, 0.07, 0.0, o);
  ASSERT_EQ(st.status, "ok");
  EXPECT_GT(st.fitted, 4500);  // the slowest, latest grains are still in flight or not yet out
  EXPECT_NEAR(st.law.speed_coefficient, 1.0, 0.03);
  EXPECT_NEAR(st.law.mu, 0.45, 0.01);
  EXPECT_NEAR(st.law.angle_deg, 50.0, 1.0);
  EXPECT_NEAR(st.law.time_coefficient, 0.06, 0.002);
  EXPECT_NEAR(st.law.time_exponent, 3.0, 0.05);
  EXPECT_NEAR(st.law.number_exponent, 2.5, 0.15);
  EXPECT_NEAR(st.fluctuation_ratio, 0.05, 0.005);
  // Independent fluctuations: no correlation between neighbours.
  ASSERT_FALSE(st.correlation.empty());
  EXPECT_NEAR(st.correlation[0], 0.0, 0.05);

  // A correlated field is seen as a correlation that falls off with distance.
  k.correlation_length = 0.006;
  k.correlated_fraction = 1.0;
  const auto corr = draw_launches(k, 0.0, 0.0, kGravity, 3);
  snaps.clear();
  for (double t = 0.0; t <= 0.0801; t += 0.004) snaps.push_back(ballistic_snapshot(corr, t, 0.07));
  const LaunchStatistics sc = fit_launch_statistics(snaps, 0.0, 0.0, 0.07, 0.0, o);
  ASSERT_GE(sc.correlation.size(), 2u);
  EXPECT_GT(sc.correlation[0], 0.5);
  EXPECT_LT(sc.correlation[1], sc.correlation[0]);
  EXPECT_NEAR(sc.correlation_length, 0.006, 0.002);
}

TEST(Kinematic, LiggghtsLaunchStatisticsAreTheSceneDefaults) {
  const fs::path dir = fs::path(EJECTA_SHARED_DIR) / "liggghts";
  if (!fs::exists(dir / "dump_50k_v100.016000.txt.gz")) GTEST_SKIP() << "no " << dir;
  std::vector<Snapshot> snaps;
  for (const char* step : {"000000", "002000", "004000", "006000", "008000", "012000", "016000"})
    for (Snapshot& s : read_dump(dir / ("dump_50k_v100." + std::string(step) + ".txt.gz")))
      snaps.push_back(std::move(s));
  const ImpactAxis axis = resolve_axis(snaps, ParticleAnalysisOptions{});
  const LaunchStatistics st = fit_launch_statistics(snaps, axis.x, axis.y, axis.z0, 5e-6);
  std::printf("LIGGGHTS 50k, 100 m/s: %ld ejected, %ld in [r_in, R]; C = %.3f, mu = %.3f "
              "(rms log v %.2f), alpha = %.1f deg (IQR %.1f), T = %.4f s, q = %.2f (rms log t "
              "%.2f), m = %.2f, f = <|v_a|>/<|v|> = %.3f, pair correlation",
              st.ejected, st.fitted, st.law.speed_coefficient, st.law.mu, st.speed_fit_rms,
              st.law.angle_deg, st.angle_iqr_deg, st.law.time_coefficient, st.law.time_exponent,
              st.time_fit_rms, st.law.number_exponent, st.fluctuation_ratio);
  for (std::size_t j = 0; j < st.correlation.size(); ++j)
    std::printf(" %.3f (%ld pairs)", st.correlation[j], st.pairs[j]);
  std::printf("; l = %.5f m, a^2 = %.4f\n", st.correlation_length, st.correlated_fraction);
  ASSERT_EQ(st.status, "ok");
  // Measured: 149 ejected grains, launched 14-46 mm from the axis at 0.45-1.1 m/s: a small, slow
  // crater whose speeds do not follow a power law in x / R for the paper's R (mu ~2.6, rms log v
  // 0.22), launch times scattered (rms log t 0.64). What carries over: the angle, the
  // fluctuation ratio and the neighbours' correlation.
  EXPECT_GT(st.fitted, 100);
  EXPECT_GT(st.law.angle_deg, 25.0);
  EXPECT_LT(st.law.angle_deg, 65.0);
  EXPECT_GT(st.fluctuation_ratio, 0.0);
  EXPECT_LT(st.fluctuation_ratio, 0.5);
  ASSERT_FALSE(st.correlation.empty());
  EXPECT_GT(st.correlation[0], 0.0);  // touching grains leave together

  // scenes/paper_scaled.toml carries these numbers (rounded as written there).
  const Scene sc = load_scene(fs::path(EJECTA_SOURCE_DIR) / "scenes" / "paper_scaled.toml");
  ASSERT_TRUE(sc.kinematic.enabled);
  EXPECT_NEAR(sc.kinematic.law.angle_deg, st.law.angle_deg, 0.5);
  EXPECT_NEAR(sc.kinematic.fluctuation_ratio, st.fluctuation_ratio, 0.005);
  EXPECT_NEAR(sc.kinematic.correlated_fraction, st.correlated_fraction, 0.005);
  EXPECT_NEAR(sc.kinematic.correlation_length, st.correlation_length, 0.0001);
}
