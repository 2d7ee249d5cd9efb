// Hard cases of the image pipeline ([tradeoffs] issue): each asserts the exact expected behaviour,
// and invariances checked over random inputs (property tests with fixed seeds).
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "ejecta/analysis/analysis.hpp"
#include "ejecta/stages/memory_frames.hpp"

using namespace ejecta;

namespace {

struct Pattern {
  double R = 140.0, theta = 0.06, u_axis = 200.0, mm = 1.27;
  double from_u = 136.0, to_u = 263.0, row = 150.0, impact_v = 230.0;
  std::uint32_t seed = 1;
  double shift_mm = 0.0;  // shifts the periodic pattern along the arc
  double base = 1000.0, contrast = 300.0, background = 50.0;
  double r() const { return std::hypot(R, (impact_v - row) * mm); }
};

// Frames whose line profile is exactly Gaussian-spectral on the line's bins (see analysis_test).
cv::Mat pattern_frame(const Pattern& p, int w = 400, int h = 260) {
  cv::Mat img(h, w, CV_32F, cv::Scalar(static_cast<float>(p.background)));
  const double xa = (p.from_u - p.u_axis) * p.mm, xb = (p.to_u - p.u_axis) * p.mm;
  const double sa = p.R * std::asin(xa / p.R), sb = p.R * std::asin(xb / p.R);
  const double L = 128 * (sb - sa) / 127.0;
  const double B = std::pow(p.theta * p.r(), 2);
  std::mt19937 rng(p.seed);
  std::uniform_real_distribution<double> ph(0.0, 2 * M_PI);
  std::vector<double> psi(65);
  for (auto& v : psi) v = ph(rng);
  for (int u = 0; u < w; ++u) {
    const double x = (u - p.u_axis) * p.mm;
    if (std::abs(x) >= p.R) continue;
    const double s = p.R * std::asin(x / p.R) - p.shift_mm;
    double g = 0.0;
    for (int n = 1; n <= 64; ++n)
      g += std::exp(-0.5 * B * std::pow(n / L, 2)) * std::cos(2 * M_PI * n * (s - sa) / L + psi[n]);
    for (int y = 0; y < h; ++y) img.at<float>(y, u) = static_cast<float>(p.base + p.contrast * g);
  }
  return img;
}

// The paper's fit (fit = "least_squares"): these frames are exact and noise-free, so their noise
// band holds only the interpolation's residue, and the default weighted fit, whose weights are
// 1 / S_n^2, follows that residue at the fit band's top (1-8 % off, shifts of the pattern moving
// it by up to 3 %); least squares weights by the pattern's own power and gives its answer.
Shot shot_for(const Pattern& p, std::optional<double> radius) {
  Shot s;
  s.analysis.fit.method = FitMethod::LeastSquares;
  s.name = "hard";
  s.config_path = "hard/shot.toml";
  s.interval_ms = 2.0;
  s.first_ms = 30.0;
  s.crater_diameter_mm = 200.0;
  s.camera.mm_per_px = p.mm;
  s.camera.impact_px = {p.u_axis, p.impact_v};
  s.radius_mm = radius;
  s.lines.push_back({"l", {p.from_u, p.row}, {p.to_u, p.row}, 128});
  return s;
}

WindowResult first_window(const Shot& shot, std::vector<cv::Mat> frames) {
  MemoryFrames src(std::move(frames));
  auto res = analyse_shot(shot, src);
  return res.lines.at(0).windows.at(0);
}

void expect_no_numbers(const WindowResult& w) {
  EXPECT_FALSE(w.lambda_mm || w.lambda_err_mm || w.theta_rad || w.theta_err_rad) << w.status;
}

}  // namespace

TEST(HardCases, SaturatedFramesAreNoSignalNotNaN) {
  Pattern p;
  std::vector<cv::Mat> frames(5, cv::Mat(260, 400, CV_32F, cv::Scalar(4095.0f)));
  auto w = first_window(shot_for(p, 140.0), frames);
  EXPECT_EQ(w.status, "no_signal");
  expect_no_numbers(w);
}

TEST(HardCases, InfinitePixelsAreBadPixels) {
  Pattern p;
  cv::Mat f = pattern_frame(p);
  f.at<float>(150, 180) = INFINITY;
  auto w = first_window(shot_for(p, 140.0), std::vector<cv::Mat>(5, f));
  EXPECT_EQ(w.status, "bad_pixels");
  expect_no_numbers(w);
}

TEST(HardCases, ASingleFrameIsAnalysed) {
  Pattern p;
  auto w = first_window(shot_for(p, 140.0), {pattern_frame(p)});
  EXPECT_EQ(w.frames, 1);
  ASSERT_EQ(w.status, "ok") << w.message;
  EXPECT_NEAR(*w.theta_rad / p.theta, 1.0, 0.01);
}

TEST(HardCases, ALineThroughTheAxisIsFine) {
  // The default line is centred on the axis; a short one from the axis outwards also works.
  Pattern p;
  p.from_u = 200.0;
  p.to_u = 263.0;
  auto w = first_window(shot_for(p, 140.0), std::vector<cv::Mat>(5, pattern_frame(p)));
  ASSERT_EQ(w.status, "ok") << w.message;
  EXPECT_NEAR(*w.theta_rad / p.theta, 1.0, 0.02);
}

TEST(HardCases, RadiusTendingToZeroIsLimbNotNaN) {
  Pattern p;
  for (double R : {1e-3, 1e-9, 0.0}) {
    auto w = first_window(shot_for(p, R), std::vector<cv::Mat>(5, pattern_frame(p)));
    EXPECT_EQ(w.status, "limb") << R;
    expect_no_numbers(w);
  }
}

TEST(HardCases, LambdaBeyondTheLineIsUnresolved) {
  Pattern p;
  p.theta = 2.0;  // lambda ~ 340 mm > L ~ 170 mm: the spectrum is only its first bins
  p.contrast = 3000.0;
  auto w = first_window(shot_for(p, 140.0), std::vector<cv::Mat>(5, pattern_frame(p)));
  EXPECT_NE(w.status, "ok");
  expect_no_numbers(w);
}

TEST(HardCases, PerspectiveCameraInsideTheConeDoesNotCrash) {
  Pattern p;
  Shot shot = shot_for(p, 140.0);
  shot.camera.projection = Projection::Perspective;
  shot.camera.position_mm = Vec3(0.0, 0.0, 300.0);
  shot.camera.focal_px = 300.0;
  shot.principal_px = cv::Point2d(199.5, 129.5);
  auto w = first_window(shot, std::vector<cv::Mat>(5, pattern_frame(p)));
  EXPECT_FALSE(w.status.empty());
  if (w.theta_rad) {
    EXPECT_TRUE(std::isfinite(*w.theta_rad));
  }
}

// Invariances over random patterns (seeds 1..6, theta in [0.045, 0.075], R in [120, 170] mm).
class Invariance : public ::testing::TestWithParam<int> {
 protected:
  Pattern random_pattern() {
    std::mt19937 rng(GetParam());
    Pattern p;
    p.seed = static_cast<std::uint32_t>(GetParam() * 7919);
    p.theta = std::uniform_real_distribution<double>(0.045, 0.075)(rng);
    p.R = std::uniform_real_distribution<double>(120.0, 170.0)(rng);
    return p;
  }
};

TEST_P(Invariance, HorizontalFlip) {
  Pattern p = random_pattern();
  cv::Mat f = pattern_frame(p), flipped;
  cv::flip(f, flipped, 1);
  auto a = first_window(shot_for(p, p.R), std::vector<cv::Mat>(5, f));
  // Mirror the geometry: the axis at w - 1 - u, the line reversed.
  Pattern q = p;
  q.u_axis = 399.0 - p.u_axis;
  q.from_u = 399.0 - p.from_u;
  q.to_u = 399.0 - p.to_u;
  auto b = first_window(shot_for(q, p.R), std::vector<cv::Mat>(5, flipped));
  ASSERT_EQ(a.status, "ok");
  ASSERT_EQ(b.status, "ok");
  EXPECT_NEAR(*b.lambda_mm / *a.lambda_mm, 1.0, 1e-9);
}

TEST_P(Invariance, ShiftAlongTheLine) {
  Pattern p = random_pattern();
  auto a = first_window(shot_for(p, p.R), std::vector<cv::Mat>(5, pattern_frame(p)));
  p.shift_mm = 37.3;  // a circular shift of the periodic pattern: the same power spectrum
  auto b = first_window(shot_for(p, p.R), std::vector<cv::Mat>(5, pattern_frame(p)));
  ASSERT_EQ(a.status, "ok");
  ASSERT_EQ(b.status, "ok");
  EXPECT_NEAR(*b.lambda_mm / *a.lambda_mm, 1.0, 3e-3);
}

TEST_P(Invariance, ConstantBackgroundAndIntensityScale) {
  Pattern p = random_pattern();
  auto ref = first_window(shot_for(p, p.R), std::vector<cv::Mat>(5, pattern_frame(p)));
  ASSERT_EQ(ref.status, "ok");
  for (double offset : {-500.0, 2.5e4}) {
    Pattern q = p;
    q.base += offset;
    q.background += offset;
    auto w = first_window(shot_for(q, p.R), std::vector<cv::Mat>(5, pattern_frame(q)));
    ASSERT_EQ(w.status, "ok");
    // Frames are float32: an offset of 2.5e4 rounds the pattern to ~1e-3 counts of 300.
    EXPECT_NEAR(*w.lambda_mm / *ref.lambda_mm, 1.0, 2e-5) << offset;
  }
  for (double scale : {1e-6, 1e6}) {
    Pattern q = p;
    q.base *= scale;
    q.background *= scale;
    q.contrast *= scale;
    auto w = first_window(shot_for(q, p.R), std::vector<cv::Mat>(5, pattern_frame(q)));
    ASSERT_EQ(w.status, "ok");
    EXPECT_NEAR(*w.lambda_mm / *ref.lambda_mm, 1.0, 1e-6) << scale;  // float32 storage
    EXPECT_NEAR(*w.theta_rad / *ref.theta_rad, 1.0, 1e-6) << scale;
  }
  // The same with the radius from the silhouette: an offset moves background and curtain alike.
  auto autoref = first_window(shot_for(p, std::nullopt), std::vector<cv::Mat>(5, pattern_frame(p)));
  Pattern q = p;
  q.base += 300.0;
  q.background += 300.0;
  auto autow = first_window(shot_for(q, std::nullopt), std::vector<cv::Mat>(5, pattern_frame(q)));
  ASSERT_EQ(autoref.status, "ok");
  ASSERT_EQ(autow.status, "ok");
  EXPECT_NEAR(*autow.lambda_mm / *autoref.lambda_mm, 1.0, 1e-5);
}

INSTANTIATE_TEST_SUITE_P(RandomPatterns, Invariance, ::testing::Range(1, 7));
