// End to end: render a synthetic shot with a known theta_c (render.hpp), analyse it as
// `ejecta analyse` does (load_shot + analyse_shot), compare per window with truth.json.
// Scenes: scenes/synthetic/*.toml (each says how it is made and why). The deviations measured
// when these tests were written are in the comments; the bounds are the requirements.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <sstream>

#include <opencv2/imgcodecs.hpp>

#include "ejecta/analysis/analysis.hpp"
#include "ejecta/core/stats.hpp"
#include "ejecta/io/io.hpp"
#include "ejecta/render/render.hpp"
#include "test_support.hpp"

namespace fs = std::filesystem;
using namespace ejecta;

namespace {

const fs::path kSource = EJECTA_SOURCE_DIR;
const fs::path kScenes = kSource / "scenes" / "synthetic";

using ejecta::test::TempDir;

// Renders, analyses, prints the table, and checks every window is ok.
ValidationReport run(const RenderScene& scene, const std::function<void(Shot&)>& adjust = {}) {
  TempDir dir;
  ValidationReport report = validate_scene(scene, dir.path, scene.tolerance, adjust);
  std::cout << scene.name << ":\n" << report.table();
  for (const ValidationRow& row : report.rows) EXPECT_EQ(row.status, "ok") << row.t_ms << " ms";
  EXPECT_EQ(report.ok_windows, static_cast<int>(report.rows.size()));
  EXPECT_GT(report.ok_windows, 0);
  return report;
}

}  // namespace

// Measured: +0.98 +0.90 +0.70 +0.83 +0.59 +0.39 % (the 3 x 3 pixel footprint, corrected through
// psf_sigma_px, and the cubic resampling; with one ray per pixel +0.7 .. +0.2 %).
TEST(EndToEnd, NoiselessOrthographicWithin3PercentPerWindow) {
  RenderScene scene = load_render_scene(kScenes / "default.toml");
  scene.sensor.noise_sigma = 0.0;
  const ValidationReport report = run(scene);
  EXPECT_EQ(report.ok_windows, 6);
  EXPECT_LE(report.max_abs_deviation, 0.03);
}

// Measured: +3.4 +4.0 +3.2 % (blur 1 px, noise 12 counts of 4095).
TEST(EndToEnd, NoiseAndBlurWithin8PercentPerWindow) {
  const RenderScene scene = load_render_scene(kScenes / "noisy_blurred.toml");
  ASSERT_DOUBLE_EQ(scene.sensor.blur_sigma_px, 1.0);
  ASSERT_GT(scene.sensor.noise_sigma, 0.0);
  const ValidationReport report = run(scene);
  EXPECT_EQ(report.ok_windows, 3);
  EXPECT_LE(report.max_abs_deviation, 0.08);
}

// Measured: +0.6 +0.45 +0.45 % (pinhole 800 mm from the axis, line's rays on a tilted plane).
TEST(EndToEnd, PerspectiveCameraWithin3PercentPerWindow) {
  const RenderScene scene = load_render_scene(kScenes / "perspective.toml");
  ASSERT_EQ(scene.camera.projection, Projection::Perspective);
  const ValidationReport report = run(scene);
  EXPECT_EQ(report.ok_windows, 3);
  EXPECT_LE(report.max_abs_deviation, 0.03);
}

// A line spanning |x| / R up to 0.9: with the arc-length correction within 3%; without it (pixels
// taken as evenly spaced in s) off by more than 5%. Four realisations (seeds 1..4), since at the
// line's ends the pixels are 2.3 ds apart in s and the error depends on the phases. Measured:
// with +2.5 -2.0 -0.3 -1.3 %, without -18 +352 +58 -34 %.
TEST(EndToEnd, ArcCorrectionMattersOnAWideLine) {
  RenderScene scene = load_render_scene(kScenes / "wide.toml");
  const nlohmann::json truth = scene_truth(scene);
  EXPECT_NEAR(truth["lines"][0]["frames"][0]["max_limb_fraction"].get<double>(), 0.9, 1e-3);
  for (std::uint64_t seed = 1; seed <= 4; ++seed) {
    scene.pattern.seed = seed;
    const ValidationReport with = run(scene);
    EXPECT_LE(with.max_abs_deviation, 0.03) << "seed " << seed;

    TempDir dir;
    const ValidationReport without = validate_scene(
        scene, dir.path, 0.05, [](Shot& shot) { shot.analysis.arc_correction = false; });
    std::cout << "wide, seed " << seed << ", arc_correction = false (must be off by > 5%):\n"
              << without.table();
    for (const ValidationRow& row : without.rows) {
      // Either a wrong theta or a window the analysis could not use: never a right answer.
      if (row.deviation) {
        EXPECT_GT(std::abs(*row.deviation), 0.05) << "seed " << seed;
      }
    }
    EXPECT_GT(without.ok_windows, 0);
  }
}

// The shipped shot (data_synthetic/default, made by `ejecta render scenes/synthetic/default.toml`)
// analysed as it is: within 3% of its own truth.json. Measured: +0.97 .. +0.39 %.
TEST(EndToEnd, ShippedDefaultShotMatchesItsTruth) {
  const fs::path dir = kSource / "data_synthetic" / "default";
  ASSERT_TRUE(fs::exists(dir / "shot.toml"));
  std::ifstream in(dir / "truth.json");
  const nlohmann::json truth = nlohmann::json::parse(in);
  EXPECT_DOUBLE_EQ(truth.at("theta_c_rad").get<double>(), 0.06);
  const Shot shot = load_shot(dir / "shot.toml");
  const AnalysisResult result = analyse_shot(shot);
  const ValidationReport report = compare_with_truth(result, truth, 0.03);
  std::cout << report.table();
  EXPECT_EQ(report.ok_windows, 6);
  EXPECT_LE(report.max_abs_deviation, 0.03);
  // The shipped frames are what the committed scene renders (same seeds): frame 7 bit for bit.
  const RenderScene scene = load_render_scene(kScenes / "default.toml");
  const cv::Mat shipped = cv::imread((dir / "frames" / "f0007.png").string(), cv::IMREAD_UNCHANGED);
  ASSERT_FALSE(shipped.empty());
  EXPECT_EQ(cv::norm(shipped, render_frame(scene, 7), cv::NORM_INF), 0.0);
}

// Random ray patterns: one realisation per seed (the rays are fixed in azimuth, so a window's five
// frames see nearly the same one; render.hpp's "random" mode gives each harmonic of the circle a
// fixed amplitude and a random phase, so the line's harmonics scatter less than a Gaussian
// field's). The scatter has heavy tails (a realisation with little fine structure fits a much
// wider Gaussian), so the checks are robust. The paper's least squares (fit = "least_squares"):
// over 12 seeds the median deviation is within 3 robust standard errors of 0, the scatter (1.4826
// MAD) is far beyond the exact mode's 3%, and the median |deviation / reported error| is within a
// factor 2 of 0.674, its value for honest Gaussian errors. Measured: median -6.4 %, scatter
// 16.6 %, median |z| 1.23: its errors are about 1.8 times too small for a single realisation (its
// residuals are neither independent nor of equal variance). The default weighted fit on the same
// seeds: median +1.8 %, scatter 2.3 %, median |z| 0.34: it scatters less than least squares and its
// errors, made for a Gaussian field's exponential scatter, do not understate these patterns'.
TEST(EndToEnd, RandomPatternsScatterAsTheirErrorBarsSay) {
  RenderScene scene = load_render_scene(kScenes / "random.toml");
  scene.frame_count = 5;
  struct Scatter {
    double median, sd, median_z;
    std::size_t n;
  };
  auto run = [&](bool least_squares) {
    std::vector<double> dev, z;
    for (std::uint64_t seed = 1; seed <= 12; ++seed) {
      scene.pattern.seed = seed;
      TempDir dir;
      const ValidationReport r = validate_scene(scene, dir.path, 1.0, [&](Shot& shot) {
        if (least_squares) shot.analysis.fit.method = FitMethod::LeastSquares;
      });
      EXPECT_EQ(r.rows.size(), 1u);
      if (r.rows.size() != 1 || !r.rows[0].deviation) {
        ADD_FAILURE() << "seed " << seed << ": " << (r.rows.empty() ? "" : r.rows[0].status);
        continue;
      }
      EXPECT_GT(*r.rows[0].theta_err_rad, 0.0);
      dev.push_back(*r.rows[0].deviation);
      z.push_back(std::abs(*r.rows[0].theta_rad - r.rows[0].truth_rad) / *r.rows[0].theta_err_rad);
    }
    const double med = median(dev);
    std::vector<double> spread;
    for (double d : dev) spread.push_back(std::abs(d - med));
    const Scatter sc{med, 1.4826 * median(spread), median(z), dev.size()};
    std::cout << (least_squares ? "least squares" : "default") << ": median deviation "
              << 100 * sc.median << " %, robust scatter " << 100 * sc.sd << " %, median |z| "
              << sc.median_z << " (0.674 for honest errors)\n";
    return sc;
  };
  const Scatter ls = run(true), def = run(false);
  ASSERT_EQ(ls.n, 12u);
  ASSERT_EQ(def.n, 12u);
  EXPECT_LT(std::abs(ls.median), 3.0 * 1.2533 * ls.sd / std::sqrt(12.0));
  EXPECT_GT(ls.sd, 0.06);
  EXPECT_GT(ls.median_z, 0.674 / 2.0);
  EXPECT_LT(ls.median_z, 0.674 * 2.0);
  EXPECT_LT(std::abs(def.median), 3.0 * 1.2533 * def.sd / std::sqrt(12.0));
  EXPECT_LT(def.sd, ls.sd);
  EXPECT_LT(def.median_z, 0.674);
}

// `ejecta validate`: exit 0 within the tolerance, 1 beyond it; prints the table.
TEST(ValidateCli, ExitStatusFollowsTheTolerance) {
  TempDir dir;
  const std::string cli = EJECTA_CLI;
  const std::string scene = (kScenes / "wide.toml").string();
  const fs::path log = dir.path / "out.txt";
  int rc = std::system((cli + " validate " + scene + " > " + log.string()).c_str());
  EXPECT_EQ(WEXITSTATUS(rc), 0);
  std::ifstream in(log);
  std::stringstream text;
  text << in.rdbuf();
  EXPECT_NE(text.str().find("PASS"), std::string::npos) << text.str();
  // The wide line's +0.39 % (seed 1) is beyond a tolerance of 0.1 %.
  rc = std::system((cli + " validate " + scene + " --tolerance 0.001 --out " +
                    (dir.path / "kept").string() + " > /dev/null")
                       .c_str());
  EXPECT_EQ(WEXITSTATUS(rc), 1);
  EXPECT_TRUE(fs::exists(dir.path / "kept" / "truth.json"));  // --out keeps the shot
}
