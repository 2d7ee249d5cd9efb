// Analysis stage on frames made in memory: windows, statuses, and a known answer through the
// whole chain (geometry -> profile -> spectrum -> fit), independent of the renderer.
#include "ejecta/analysis.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "ejecta/error.hpp"
#include "ejecta/memory_frames.hpp"

using namespace ejecta;

namespace {

using MemorySource = MemoryFrames;

// The paper's geometry: 1.27 mm/px, a 128-sample line 80 px above the impact point.
Shot paper_shot() {
  Shot s;
  s.name = "test";
  s.config_path = "test/shot.toml";
  s.interval_ms = 2.0;
  s.first_ms = 30.0;
  s.crater_diameter_mm = 200.0;
  s.camera.mm_per_px = 1.27;
  s.camera.impact_px = {200.0, 230.0};
  s.lines.push_back({"h80", {136.0, 150.0}, {263.0, 150.0}, 128});
  return s;
}

// A frame whose row values follow g(s(x)) with s = R asin(x / R): harmonics aligned with the
// line's DFT bins, amplitudes sqrt(exp(-B k_n^2)), fixed random phases (seed 1).
cv::Mat exact_pattern_frame(double R, double B, double base = 1000.0, double contrast = 300.0) {
  const int w = 400, h = 260;
  cv::Mat img(h, w, CV_32F, cv::Scalar(50.0f));
  const double mm = 1.27, u_axis = 200.0;
  const double xa = (136.0 - u_axis) * mm, xb = (263.0 - u_axis) * mm;
  const double sa = R * std::asin(xa / R), sb = R * std::asin(xb / R);
  const double ds = (sb - sa) / 127.0, L = 128 * ds;
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> ph(0.0, 2 * M_PI);
  std::vector<double> psi(65);
  for (auto& p : psi) p = ph(rng);
  for (int u = 0; u < w; ++u) {
    const double x = (u - u_axis) * mm;
    if (std::abs(x) >= R) continue;
    const double s = R * std::asin(x / R);
    double g = 0.0;
    for (int n = 1; n <= 64; ++n) {
      const double k = n / L;
      g += std::sqrt(std::exp(-B * k * k)) * std::cos(2 * M_PI * n * (s - sa) / L + psi[n]);
    }
    for (int y = 0; y < h; ++y) img.at<float>(y, u) = static_cast<float>(base + contrast * g);
  }
  return img;
}

}  // namespace

TEST(CraterTime, IsSqrtDOverG) { EXPECT_NEAR(crater_time_ms(200.0, 9.81), 142.784, 1e-3); }

TEST(AnalyseShot, KnownAnswerThroughTheWholeChain) {
  const double R = 140.0, r = std::hypot(R, 80 * 1.27);
  const double theta = 0.06, lambda = theta * r, B = lambda * lambda;
  std::vector<cv::Mat> frames(10, exact_pattern_frame(R, B));
  MemorySource src(frames);
  Shot shot = paper_shot();
  shot.radius_mm = R;
  auto res = analyse_shot(shot, src);
  ASSERT_EQ(res.lines.size(), 1u);
  ASSERT_EQ(res.lines[0].windows.size(), 2u);
  for (const auto& w : res.lines[0].windows) {
    ASSERT_EQ(w.status, "ok") << w.message;
    EXPECT_NEAR(*w.r_mm, r, 1e-9);
    EXPECT_NEAR(*w.theta_rad / theta, 1.0, 0.01);
    EXPECT_GT(*w.theta_err_rad, 0.0);
  }
  EXPECT_DOUBLE_EQ(res.lines[0].windows[0].t_ms, 34.0);
  EXPECT_DOUBLE_EQ(res.lines[0].windows[1].t_ms, 44.0);
  EXPECT_NEAR(res.lines[0].windows[0].t_over_tau, 34.0 / 142.784, 1e-4);
}

TEST(AnalyseShot, AutoRadiusFromTheSilhouette) {
  const double R = 140.0, r = std::hypot(R, 80 * 1.27);
  const double lambda = 0.06 * r;
  std::vector<cv::Mat> frames(5, exact_pattern_frame(R, lambda * lambda));
  MemorySource src(frames);
  auto res = analyse_shot(paper_shot(), src);
  const auto& w = res.lines[0].windows.at(0);
  ASSERT_EQ(w.status, "ok") << w.message;
  EXPECT_NEAR(*w.radius_mm, R, 1.27);
  EXPECT_NEAR(*w.theta_rad / 0.06, 1.0, 0.03);
}

TEST(AnalyseShot, WindowsFollowStartAndWidth) {
  std::vector<cv::Mat> frames(13, exact_pattern_frame(140.0, 100.0));
  MemorySource src(frames);
  Shot shot = paper_shot();
  shot.radius_mm = 140.0;
  shot.analysis.start_ms = 34.0;  // frames at 30, 32 are before the start
  auto res = analyse_shot(shot, src);
  const auto& ws = res.lines[0].windows;
  ASSERT_EQ(ws.size(), 3u);
  EXPECT_EQ(ws[0].frames, 5);  // 34..42
  EXPECT_DOUBLE_EQ(ws[0].t_ms, 38.0);
  EXPECT_EQ(ws[1].frames, 5);  // 44..52
  EXPECT_EQ(ws[2].frames, 1);  // 54: fewer frames than asked, still analysed
  EXPECT_DOUBLE_EQ(ws[2].t_ms, 54.0);
}

TEST(AnalyseShot, ConstantFramesAreNoSignal) {
  std::vector<cv::Mat> frames(5, cv::Mat(260, 400, CV_32F, cv::Scalar(700.0f)));
  MemorySource src(frames);
  Shot shot = paper_shot();
  shot.radius_mm = 140.0;
  auto res = analyse_shot(shot, src);
  const auto& w = res.lines[0].windows.at(0);
  EXPECT_EQ(w.status, "no_signal");
  EXPECT_FALSE(w.theta_rad);
  EXPECT_FALSE(w.lambda_mm);
}

TEST(AnalyseShot, LineAtTheLimbGivesLimbStatus) {
  std::vector<cv::Mat> frames(5, exact_pattern_frame(140.0, 100.0));
  MemorySource src(frames);
  Shot shot = paper_shot();
  shot.radius_mm = 70.0;  // the line spans |x| up to 81 mm: beyond R
  auto res = analyse_shot(shot, src);
  const auto& w = res.lines[0].windows.at(0);
  EXPECT_EQ(w.status, "limb");
  EXPECT_FALSE(w.theta_rad);
  EXPECT_EQ(w.frames_used, 0);
}

TEST(AnalyseShot, HalfTheFramesUsableStillCounts) {
  std::vector<cv::Mat> frames;
  const double R = 140.0, lambda = 0.06 * std::hypot(R, 80 * 1.27);
  for (int i = 0; i < 5; ++i) {
    cv::Mat f = exact_pattern_frame(R, lambda * lambda);
    if (i < 2) f.setTo(cv::Scalar(50.0f));  // no curtain: no silhouette
    frames.push_back(f);
  }
  MemorySource src(frames);
  auto res = analyse_shot(paper_shot(), src);
  const auto& w = res.lines[0].windows.at(0);
  EXPECT_EQ(w.frames, 5);
  EXPECT_EQ(w.frames_used, 3);
  EXPECT_EQ(w.status, "ok") << w.message;
}

TEST(AnalyseShot, NaNPixelsMakeTheFrameUnusable) {
  std::vector<cv::Mat> frames(5, exact_pattern_frame(140.0, 100.0));
  for (auto& f : frames) {
    f = f.clone();
    f.at<float>(150, 200) = NAN;
  }
  MemorySource src(frames);
  Shot shot = paper_shot();
  shot.radius_mm = 140.0;
  auto res = analyse_shot(shot, src);
  EXPECT_EQ(res.lines[0].windows.at(0).status, "bad_pixels");
}

TEST(AnalyseShot, LineOutsideTheImageIsBadInput) {
  std::vector<cv::Mat> frames(3, cv::Mat(100, 100, CV_32F, cv::Scalar(1.0f)));
  MemorySource src(frames);
  try {
    analyse_shot(paper_shot(), src);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("h80"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("outside"), std::string::npos);
  }
}

TEST(AnalyseShot, StreamsFramesInOrderOneAtATime) {
  // A source that fails if a frame is read twice or out of order.
  struct Strict : MemorySource {
    using MemorySource::MemorySource;
    std::size_t next = 0;
    cv::Mat read(std::size_t i) override {
      EXPECT_EQ(i, next);
      next = i + 1;
      return MemorySource::read(i);
    }
  };
  Strict src(std::vector<cv::Mat>(7, exact_pattern_frame(140.0, 100.0)));
  Shot shot = paper_shot();
  shot.radius_mm = 140.0;
  analyse_shot(shot, src);
  EXPECT_EQ(src.next, 7u);
}
