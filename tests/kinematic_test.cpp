// Kinematic curtain mode (kinematic.hpp): the launch law and its sampling, the Gaussian random
// field's variance and covariance, ballistic flight, the launch-statistics fit (recovering a known
// law, and the real LIGGGHTS run whose numbers are the scene's defaults), which mechanism makes the
// azimuthal pattern, the collisions path through dem::System, the scene table and its errors.
#include "ejecta/dem/kinematic.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <numbers>
#include <string>
#include <unordered_map>
#include <vector>

#include "ejecta/analysis/launch_statistics.hpp"
#include "ejecta/analysis/particles.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/dem/scene.hpp"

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
        s1 += a * f.value(x + l, y);        // d = l: exp(-1/2)
        s2 += a * f.value(x, y + 2.0 * l);  // d = 2 l: exp(-2)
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
  for (double t = 0.0; t <= 0.0801; t += 0.004)
    snaps.push_back(ballistic_snapshot(launches, t, 0.07));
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
  // The whole run at 0 and 80 ms; at the steps between only the grains above 75 mm
  // (data/liggghts/README.md): the fit reads a grain only once it is min_height (5 mm) above the
  // 71.1 mm surface, so it sees every grain it would see in the whole dumps.
  const fs::path dir = fs::path(EJECTA_DATA_DIR) / "liggghts";
  std::vector<Snapshot> snaps;
  for (const char* file :
       {"dump_50k_v100.000000.txt.gz", "above_75mm/dump_50k_v100.002000.txt.gz",
        "above_75mm/dump_50k_v100.004000.txt.gz", "above_75mm/dump_50k_v100.006000.txt.gz",
        "above_75mm/dump_50k_v100.008000.txt.gz", "above_75mm/dump_50k_v100.012000.txt.gz",
        "dump_50k_v100.016000.txt.gz"})
    for (Snapshot& s : read_dump(dir / file)) snaps.push_back(std::move(s));
  const ImpactAxis axis = resolve_axis(snaps, ParticleAnalysisOptions{});
  const LaunchStatistics st = fit_launch_statistics(snaps, axis.x, axis.y, axis.z0, 5e-6);
  std::printf(
      "LIGGGHTS 50k, 100 m/s: %ld ejected, %ld in [r_in, R]; C = %.3f, mu = %.3f "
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

  // scenes/paper_scaled.toml carries the derivation its header documents (rounded as written
  // there): the fit's angle and correlated fraction; the fit's correlation length scaled from the
  // run's grain radius to the scene's (the same number of grains); and not the fit's f but the
  // paper's <v_a>/<v_r> ratio (f = 0.02, docs/method.md 12: 1/3 .. 1/4 of theta_c ~ 0.06).
  const Scene sc = load_scene(fs::path(EJECTA_SOURCE_DIR) / "scenes" / "paper_scaled.toml");
  ASSERT_TRUE(sc.kinematic.enabled);
  EXPECT_NEAR(sc.kinematic.law.angle_deg, st.law.angle_deg, 0.5);
  EXPECT_NEAR(sc.kinematic.correlated_fraction, st.correlated_fraction, 0.005);
  const double run_radius = st.grain_radius;  // the fitted grains' median radius: 2 mm
  EXPECT_NEAR(run_radius, 2e-3, 1e-9);
  EXPECT_NEAR(sc.kinematic.grain_radius, 0.7e-3, 1e-12);
  EXPECT_NEAR(sc.kinematic.correlation_length,
              st.correlation_length * sc.kinematic.grain_radius / run_radius, 0.00001);
  EXPECT_DOUBLE_EQ(sc.kinematic.fluctuation_ratio, 0.02);
  // f is not the 2 mm run's (0.155): that one stays the documented alternative.
  EXPECT_GT(st.fluctuation_ratio, 5.0 * sc.kinematic.fluctuation_ratio);
}

namespace {

// A scene in the kinematic mode (no file: parse_scene on text).
Scene kinematic_scene(const std::string& kinematic, const std::string& times = "[40.0]") {
  return parse_scene(
      "[simulation]\neffects = [\"gravity\"]\n[box]\nsize = [0.2, 0.2, 0.15]\n"
      "[bed]\nheight = 0.07\n[projectile]\nimpact_point = [0.0, 0.0]\n"
      "[output]\ntimes_ms = " +
          times + "\ngzip = false\n[kinematic]\n" + kinematic,
      "test.toml");
}

// The one-line error of a kinematic scene, or "no error".
std::string kinematic_scene_error(const std::string& kinematic) {
  try {
    kinematic_scene(kinematic);
  } catch (const InputError& e) {
    return e.what();
  }
  return "no error";
}

ParticleAnalysis band_analysis(const Scene& sc, double t_ms) {
  Snapshot snap;
  ParticleAnalysis a;
  RunOptions ro;
  ro.write_snapshots = false;
  ro.on_snapshot = [&](const SnapshotInfo& info, const System& s) {
    if (std::abs(info.t_s * 1e3 - t_ms) > 1e-9) return;
    snap.box_lo = {-0.1, -0.1, 0.0};
    snap.box_hi = {0.1, 0.1, 0.15};
    for (std::size_t i = 0; i < s.size(); ++i) {
      const Vec3 p = s.position(i), v = s.velocity(i);
      snap.add(s.id(i) + 1, 1, p.x, p.y, p.z, v.x, v.y, v.z, s.radius(i));
    }
    a = analyse_particles(snap, ImpactAxis{0.0, 0.0, info.bed_top_z});
  };
  const SceneResult r = run_scene(sc, ro);
  EXPECT_EQ(r.status, "ok");
  return a;
}

}  // namespace

TEST(Kinematic, CorrelatedFluctuationsMakeThePatternIndependentOnesDoNot) {
  // Same launches, same fluctuation size; only where the fluctuation comes from differs.
  const std::string common =
      "grains = 40000\nfluctuation_ratio = 0.05\ncorrelation_length = 0.005\n";
  const ParticleAnalysis indep =
      band_analysis(kinematic_scene(common + "correlated_fraction = 0.0\n"), 40.0);
  const ParticleAnalysis corr =
      band_analysis(kinematic_scene(common + "correlated_fraction = 1.0\n"), 40.0);
  std::printf(
      "band at 40 ms: independent %d grains, significance %.1f (%s); correlated %d grains, "
      "significance %.1f (%s), theta_c %.3f rad, va/vr %.4f\n",
      indep.particles, indep.significance.value_or(0.0), indep.status.c_str(), corr.particles,
      corr.significance.value_or(0.0), corr.status.c_str(), corr.theta_rad.value_or(0.0),
      corr.va_over_vr.value_or(0.0));
  ASSERT_GT(indep.particles, 2 * 512);
  ASSERT_GT(corr.particles, 2 * 512);
  // Independent per-grain fluctuations: the Poisson floor (flat spectrum), within 5 sigma.
  EXPECT_EQ(indep.status, "sparse");
  ASSERT_TRUE(indep.significance);
  EXPECT_LT(std::abs(*indep.significance), 5.0);
  // The correlated field: far above the floor, a fitted theta_c.
  EXPECT_EQ(corr.status, "ok") << corr.message;
  ASSERT_TRUE(corr.significance);
  EXPECT_GT(*corr.significance, 20.0);
  ASSERT_TRUE(corr.va_over_vr);
  EXPECT_NEAR(*corr.va_over_vr, 0.05, 0.02);  // the band's <|v_a|>/<v_r> is about f
}

TEST(Kinematic, CollisionsGoThroughTheSystemAndDissipate) {
  // A slow, dense launch (0.3-1 m/s from 40-77 mm): ejecta-ejecta contacts within 10 ms.
  const std::string law =
      "inner_radius = 0.04\nspeed_coefficient = 0.3\ntime_coefficient = 0.01\n"
      "fluctuation_ratio = 0.1\ncorrelation_length = 0.0\nbatch_s = 0.001\n";
  struct Run {
    double energy = 0.0, t_s = 0.0;  // specific mechanical energy summed over grains (J/kg)
    std::vector<Vec3> pos;           // by id (= launch order)
    SceneResult result;
  };
  auto run = [&](bool collisions, int grains) {
    const Scene sc = kinematic_scene(law + "grains = " + std::to_string(grains) +
                                         "\ncollisions = " + (collisions ? "true" : "false") + "\n",
                                     "[5.0, 10.0]");
    Run r;
    RunOptions ro;
    ro.write_snapshots = false;
    ro.on_snapshot = [&](const SnapshotInfo& info, const System& s) {
      if (info.t_s < 0.0075) return;
      r.t_s = info.t_s;
      r.pos.assign(s.size(), Vec3{});
      for (std::size_t i = 0; i < s.size(); ++i) {
        const Vec3 p = s.position(i), v = s.velocity(i);
        r.energy += 0.5 * (v.x * v.x + v.y * v.y + v.z * v.z) + 9.81 * (p.z - 0.07);
        r.pos[s.id(i)] = p;
      }
    };
    r.result = run_scene(sc, ro);
    EXPECT_EQ(r.result.status, "ok") << r.result.message;
    if (collisions) {
      EXPECT_EQ(r.result.phases.front().name, "collisions");
      EXPECT_GT(r.result.phases.front().steps, 100);
    }
    return r;
  };
  // Sparse (20 grains, centimetres apart): no contact, so the System's flight is the closed form
  // (velocity Verlet is exact under constant gravity) at the System's snapshot time.
  const Run sparse = run(true, 20);
  EXPECT_NEAR(sparse.t_s, 0.010, 0.5 * sparse.result.phases.front().time_step.dt + 1e-12);
  Scene ref = kinematic_scene(law + "grains = 20\n");
  const auto launches = draw_launches(ref.kinematic, 0.0, 0.0, kGravity, ref.seed);
  std::size_t launched = 0;
  double worst = 0.0;
  for (std::size_t i = 0; i < launches.size() && launches[i].t <= sparse.t_s; ++i, ++launched) {
    Vec3 p, v;
    ballistic_state(launches[i], sparse.t_s, 0.07, kGravity, p, v);
    ASSERT_LT(i, sparse.pos.size());
    worst = std::max({worst, std::abs(p.x - sparse.pos[i].x), std::abs(p.y - sparse.pos[i].y),
                      std::abs(p.z - sparse.pos[i].z)});
  }
  EXPECT_EQ(launched, sparse.pos.size());
  EXPECT_LT(worst, 1e-9);
  // Dense: inelastic contacts (e = 0.1) take energy out of the same launches (both runs count a
  // landed grain at rest on the surface; half a step of time offset changes the energy by ~1e-5).
  const Run b = run(false, 1000), c = run(true, 1000);
  std::printf(
      "1000 grains at 10 ms: specific energy %.4f J/kg ballistic, %.4f with collisions; "
      "%ld steps of %.3g s\n",
      b.energy / b.pos.size(), c.energy / c.pos.size(), c.result.phases.front().steps,
      c.result.phases.front().time_step.dt);
  ASSERT_EQ(b.pos.size(), c.pos.size());
  EXPECT_LT(c.energy, 0.998 * b.energy);
}

TEST(Kinematic, SceneTableErrorsNameTheKey) {
  const auto message = kinematic_scene_error;
  EXPECT_NE(message("mu = -1.0\n").find("[kinematic].mu: must be > 0, got -1"), std::string::npos);
  EXPECT_NE(message("inner_radius = 0.1\n").find("[kinematic].inner_radius"), std::string::npos);
  EXPECT_NE(message("angle_deg = 90.0\n").find("[kinematic].angle_deg"), std::string::npos);
  EXPECT_NE(message("grains = 0\n").find("[kinematic].grains"), std::string::npos);
  EXPECT_NE(message("collisions = 1\n")
                .find("[kinematic].collisions: expected a boolean (true or false), got an integer"),
            std::string::npos);
  EXPECT_NE(message("speed = 1.0\n").find("[kinematic].speed: unknown key"), std::string::npos);
  EXPECT_NE(message("correlated_fraction = 1.5\n").find("[kinematic].correlated_fraction"),
            std::string::npos);
  EXPECT_EQ(message("grains = 10\n"), "no error");
  const Scene sc = kinematic_scene("crater_diameter = 0.2\nsurface_height = 0.05\n");
  EXPECT_TRUE(sc.kinematic.enabled);
  EXPECT_NEAR(sc.kinematic.law.crater_radius, 0.1, 1e-15);
  EXPECT_NEAR(sc.kinematic.surface_z, 0.05, 1e-15);
}

// ---------------------------------------------------------------------------------------------
// Clusters (kinematic.hpp: the Thomas process of the launch surface).

namespace {

// Every launch's time, position, velocity and cluster the same, bit for bit.
bool same_launches(const std::vector<Launch>& a, const std::vector<Launch>& b) {
  auto bits = [](const Launch& l) {
    const double v[7] = {l.t,          l.position.x, l.position.y, l.position.z,
                         l.velocity.x, l.velocity.y, l.velocity.z};
    std::array<unsigned char, sizeof v> out;
    std::memcpy(out.data(), v, sizeof v);
    return out;
  };
  if (a.size() != b.size()) return false;
  for (std::size_t i = 0; i < a.size(); ++i)
    if (bits(a[i]) != bits(b[i]) || a[i].cluster != b[i].cluster) return false;
  return true;
}

// The largest distance between the empirical distribution of `u` and the uniform one on [0, 1]
// (Kolmogorov-Smirnov): above 2 / sqrt(n) with probability 7e-4 for uniform draws.
double uniform_ks_distance(std::vector<double> u) {
  std::sort(u.begin(), u.end());
  double d = 0.0;
  const double n = static_cast<double>(u.size());
  for (std::size_t i = 0; i < u.size(); ++i)
    d = std::max({d, std::abs((i + 1) / n - u[i]), std::abs(u[i] - i / n)});
  return d;
}

// The drift model's launches (kinematic.hpp, "Model") checked against it: no cluster, on the
// surface, x in [r_in, R], t = t_L(x) and in launch order (exactly, to rounding); the launch
// radii follow N(<x) and the azimuths are uniform (Kolmogorov-Smirnov). Returns each grain's
// fluctuation dv = v - v0(x) over sigma(x) = f sqrt(pi / 2) v(x), three components per grain
// (radial, azimuthal, vertical), for the caller's statistics.
std::vector<double> drift_fluctuations(const KinematicSpec& k, const std::vector<Launch>& ls,
                                       double xi, double yi) {
  const LaunchLaw& law = k.law;
  const double g = 9.81, alpha = law.angle_deg * kPi / 180.0;
  const double m = law.number_exponent, a = std::pow(law.inner_radius, m),
               b = std::pow(law.crater_radius, m);
  std::vector<double> z, u_radius, u_azimuth;
  long in_cluster = 0, off_surface = 0, outside = 0, off_time = 0, out_of_order = 0;
  double previous_t = -1.0;
  for (const Launch& l : ls) {
    in_cluster += l.cluster != -1;
    off_surface += l.position.z != k.surface_z;
    const double dx = l.position.x - xi, dy = l.position.y - yi, x = std::hypot(dx, dy);
    outside += x < law.inner_radius * (1.0 - 1e-12) || x > law.crater_radius * (1.0 + 1e-12);
    off_time += std::abs(l.t - launch_time(law, x)) > 1e-12 * l.t;
    out_of_order += l.t < previous_t;
    previous_t = l.t;
    u_radius.push_back((std::pow(x, m) - a) / (b - a));
    u_azimuth.push_back((std::atan2(dy, dx) + kPi) / (2.0 * kPi));
    const double ex = dx / x, ey = dy / x, v = launch_speed(law, x, g);
    const double sigma = k.fluctuation_ratio * std::sqrt(kPi / 2.0) * v;
    const double wx = l.velocity.x - v * std::cos(alpha) * ex,
                 wy = l.velocity.y - v * std::cos(alpha) * ey,
                 wz = l.velocity.z - v * std::sin(alpha);
    z.push_back((wx * ex + wy * ey) / sigma);
    z.push_back((wy * ex - wx * ey) / sigma);
    z.push_back(wz / sigma);
  }
  EXPECT_EQ(in_cluster, 0);
  EXPECT_EQ(off_surface, 0);
  EXPECT_EQ(outside, 0);
  EXPECT_EQ(off_time, 0);
  EXPECT_EQ(out_of_order, 0);
  const double n = static_cast<double>(ls.size());
  const double ks_radius = uniform_ks_distance(u_radius),
               ks_azimuth = uniform_ks_distance(u_azimuth);
  std::printf(
      "drift model: Kolmogorov-Smirnov distance of launch radii %.4f, azimuths %.4f "
      "(bound %.4f)\n",
      ks_radius, ks_azimuth, 2.0 / std::sqrt(n));
  EXPECT_LT(ks_radius, 2.0 / std::sqrt(n));
  EXPECT_LT(ks_azimuth, 2.0 / std::sqrt(n));
  return z;
}

// paper_scaled's launch law (scenes/paper_scaled.toml) with clusters.
KinematicSpec paper_law_spec(double cluster_angle, double cluster_grains) {
  KinematicSpec k;
  k.law.crater_radius = 0.0775;
  k.law.inner_radius = 0.013;
  k.law.speed_coefficient = 0.55;
  k.law.mu = 0.41;
  k.law.angle_deg = 54.0;
  k.law.time_coefficient = 0.0470;
  k.law.time_exponent = 3.439;
  k.law.number_exponent = 3.0;
  k.fluctuation_ratio = 0.02;
  k.correlation_length = 0.0;
  k.grains = 56859;
  k.surface_z = 0.07;
  k.cluster_angle = cluster_angle;
  k.cluster_grains = cluster_grains;
  return k;
}

}  // namespace

TEST(Kinematic, ClusterKeysAbsentAreBitwiseTheDriftModel) {
  // Without cluster_angle the launches are the drift model's: cluster_grains alone is not read
  // (the same launches, bit for bit, as without it), and they are what the model says.
  KinematicSpec k;
  k.grains = 3000;
  k.correlation_length = 0.0;  // independent fluctuations only (a = 0)
  const auto indep = draw_launches(k, 0.001, -0.002, kGravity, 7);
  ASSERT_EQ(indep.size(), 3000u);
  k.cluster_grains = 5.0;
  EXPECT_TRUE(same_launches(draw_launches(k, 0.001, -0.002, kGravity, 7), indep));
  // Three independent standard normals per grain, in its radial / azimuthal / vertical frame:
  // mean 0, variance 1 and mean |xi| = sqrt(2 / pi) (the last makes <|dv_a|> = f v), each within
  // 5 standard errors of 9000 draws.
  const std::vector<double> z = drift_fluctuations(k, indep, 0.001, -0.002);
  double mean = 0.0, mean_abs = 0.0, var = 0.0;
  for (double v : z) mean += v / z.size(), mean_abs += std::abs(v) / z.size();
  for (double v : z) var += (v - mean) * (v - mean) / (z.size() - 1);
  const double n = static_cast<double>(z.size());
  std::printf(
      "drift model, independent: fluctuation / sigma mean %.4f, variance %.4f, mean |.| "
      "%.4f (sqrt(2 / pi) = %.4f)\n",
      mean, var, mean_abs, std::sqrt(2.0 / kPi));
  EXPECT_NEAR(mean, 0.0, 5.0 / std::sqrt(n));
  EXPECT_NEAR(var, 1.0, 5.0 * std::sqrt(2.0 / n));
  EXPECT_NEAR(mean_abs, std::sqrt(2.0 / kPi), 5.0 * std::sqrt((1.0 - 2.0 / kPi) / n));

  // With the correlated field (a^2 = 0.4) as well: the same, and the fluctuation's variance
  // a^2 var(G) + (1 - a^2), var(G) ~0.97 as the field is read between its grid points.
  k.cluster_grains = 0.0;
  k.correlated_fraction = 0.4;
  k.correlation_length = 0.002;
  const auto drift = draw_launches(k, 0.0, 0.0, kGravity, 11);
  k.cluster_grains = 5.0;
  EXPECT_TRUE(same_launches(draw_launches(k, 0.0, 0.0, kGravity, 11), drift));
  const std::vector<double> zc = drift_fluctuations(k, drift, 0.0, 0.0);
  double var_c = 0.0;
  for (double v : zc) var_c += v * v / zc.size();
  std::printf("drift model, a^2 = 0.4: fluctuation / sigma mean square %.4f\n", var_c);
  EXPECT_NEAR(var_c, 0.4 * 0.97 + 0.6, 0.1);
  // A scene without the keys has them off.
  const Scene sc = kinematic_scene("grains = 10\n");
  EXPECT_EQ(sc.kinematic.cluster_angle, 0.0);
  EXPECT_EQ(sc.kinematic.cluster_grains, 0.0);
  // With them the launches are another process (and every grain is in a cluster).
  k.cluster_angle = 0.1;
  k.cluster_grains = 8.0;
  const auto cl = draw_launches(k, 0.0, 0.0, kGravity, 11);
  ASSERT_EQ(cl.size(), drift.size());
  EXPECT_FALSE(same_launches(cl, drift));
  for (const Launch& l : cl) ASSERT_GE(l.cluster, 0);
}

TEST(Kinematic, ClusterMembersShareTheClustersVelocityAndItsSize) {
  // Without the correlated field a member's azimuthal and vertical fluctuation is its cluster's,
  // exactly, in its own frame; its launch point scatters about the centre by theta_k / 2 pi.
  KinematicSpec k = paper_law_spec(0.12, 10.0);
  const auto ls = draw_launches(k, 0.0, 0.0, kGravity, 5);
  ASSERT_EQ(static_cast<long>(ls.size()), k.grains);
  const double alpha = 54.0 * kPi / 180.0;
  struct Acc {
    double va = 0.0, dz = 0.0, s = 0.0, c = 0.0;
    long n = 0;
  };
  std::unordered_map<long, Acc> first;  // the first member's values, and the members' mean phase
  double worst = 0.0, sum_va = 0.0, sum_v = 0.0;
  for (const Launch& l : ls) {
    const double phi = std::atan2(l.position.y, l.position.x),
                 x = std::hypot(l.position.x, l.position.y);
    const double va = -l.velocity.x * std::sin(phi) + l.velocity.y * std::cos(phi);
    const double dz = l.velocity.z - launch_speed(k.law, x, 9.81) * std::sin(alpha);
    auto [it, fresh] = first.try_emplace(l.cluster, Acc{va, dz, 0.0, 0.0, 0});
    if (!fresh)
      worst = std::max({worst, std::abs(va - it->second.va), std::abs(dz - it->second.dz)});
    it->second.s += std::sin(phi), it->second.c += std::cos(phi), ++it->second.n;
    sum_va += std::abs(va);
    sum_v += std::sqrt(l.velocity.x * l.velocity.x + l.velocity.y * l.velocity.y +
                       l.velocity.z * l.velocity.z);
  }
  EXPECT_LT(worst, 1e-12);
  // Poisson(10) members: ~5700 clusters.
  EXPECT_NEAR(static_cast<double>(ls.size()) / first.size(), 10.0, 0.4);
  // The fluctuation ratio is f, now per cluster.
  EXPECT_NEAR(sum_va / sum_v, 0.02, 0.002);
  // Azimuthal scatter about each cluster's mean direction: sigma_c^2 (M - 1) / M per member.
  double ss = 0.0, dof = 0.0;
  for (const Launch& l : ls) {
    const Acc& a = first[l.cluster];
    if (a.n < 2) continue;
    const double d =
        std::remainder(std::atan2(l.position.y, l.position.x) - std::atan2(a.s, a.c), 2.0 * kPi);
    ss += d * d;
    dof += (a.n - 1.0) / a.n;
  }
  EXPECT_NEAR(std::sqrt(ss / dof), 0.12 / (2.0 * kPi), 0.02 * 0.12 / (2.0 * kPi));
}

TEST(Kinematic, ClusterSpectrumIsTheThomasProcessClosedForm) {
  // The band's spectrum against E P_n = N + Q exp(-n^2 sigma_c^2) sinc^2(pi n / 512), Q counted
  // from the band's own members: the fitted theta_c of each seed against the same fit of the
  // closed form, and the seeds' mean power against the closed form's, band by band.
  const double t = 0.040;
  for (const double angle : {0.12, 0.07}) {
    double sum_p[3] = {0, 0, 0}, sum_e[3] = {0, 0, 0};
    int within = 0;
    const int seeds = 4;
    for (int seed = 1; seed <= seeds; ++seed) {
      const KinematicSpec k = paper_law_spec(angle, 10.0);
      const auto ls = draw_launches(k, 0.0, 0.0, kGravity, seed);
      const Snapshot snap = ballistic_snapshot(ls, t, 0.07);
      std::unordered_map<long, long> members;
      long n_band = 0;
      for (const Launch& l : ls) {
        if (l.t > t) break;
        Vec3 p, v;
        ballistic_state(l, t, 0.07, kGravity, p, v);
        if (p.z >= 0.083 && p.z < 0.120) ++members[l.cluster], ++n_band;
      }
      double q = 0.0;
      for (const auto& [c, m] : members) q += static_cast<double>(m) * (m - 1);
      const ParticleAnalysis a = analyse_particles(snap, ImpactAxis{0.0, 0.0, 0.07});
      ASSERT_EQ(a.particles, n_band);
      ASSERT_EQ(a.status, "ok") << a.message;
      const std::vector<double> e = cluster_spectrum(n_band, q, angle, 512);
      std::vector<double> kk, pe;
      for (int n = 10; n <= 80; ++n) kk.push_back(n / (2.0 * kPi)), pe.push_back(e[n]);
      const GaussianFit cf = fit_gaussian(kk, pe);
      ASSERT_TRUE(cf.ok());
      const double err = *a.theta_err_rad, diff = std::abs(*a.theta_rad - cf.lambda);
      within += diff <= 2.0 * err;
      std::printf(
          "theta_k %.2f seed %d: %ld band grains, Q/N %.2f; theta_c %.4f +- %.4f vs closed form "
          "%.4f (%.1f sigma)\n",
          angle, seed, n_band, q / n_band, *a.theta_rad, err, cf.lambda, diff / err);
      for (int n = 10; n <= 80; ++n) {
        const int b = n <= 30 ? 0 : (n <= 55 ? 1 : 2);
        sum_p[b] += a.power[n];
        sum_e[b] += e[n];
      }
    }
    // Each P_n scatters like an exponential about its mean; ~4 x 24 of them per band: 10 %.
    for (int b = 0; b < 3; ++b) {
      std::printf("theta_k %.2f band %d: mean power / closed form %.3f\n", angle, b,
                  sum_p[b] / sum_e[b]);
      EXPECT_NEAR(sum_p[b] / sum_e[b], 1.0, 0.3) << angle << " band " << b;
    }
    EXPECT_GE(within, seeds - 1) << angle;
  }
}

TEST(Kinematic, ClusterKeysErrorsNameTheKey) {
  const auto message = kinematic_scene_error;
  EXPECT_NE(
      message("cluster_angle = 0.05\n").find("[kinematic].cluster_angle: needs cluster_grains"),
      std::string::npos);
  EXPECT_NE(message("cluster_grains = 5\n").find("[kinematic].cluster_grains: needs cluster_angle"),
            std::string::npos);
  EXPECT_NE(message("cluster_angle = 0.0\ncluster_grains = 5\n")
                .find("[kinematic].cluster_angle: must be in (0, pi] (rad), got 0"),
            std::string::npos);
  EXPECT_NE(message("cluster_angle = 0.05\ncluster_grains = 0.5\n")
                .find("[kinematic].cluster_grains: must be in [1, 100000], got 0.5"),
            std::string::npos);
  EXPECT_NE(message("cluster_angle = \"wide\"\ncluster_grains = 5\n")
                .find("[kinematic].cluster_angle: expected a number (rad), got a string"),
            std::string::npos);
  const Scene sc = kinematic_scene("cluster_angle = 0.07\ncluster_grains = 12\n");
  EXPECT_DOUBLE_EQ(sc.kinematic.cluster_angle, 0.07);
  EXPECT_DOUBLE_EQ(sc.kinematic.cluster_grains, 12.0);
}
