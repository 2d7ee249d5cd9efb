// Analysis stage on frames made in memory: windows, statuses, and a known answer through the
// whole chain (geometry -> profile -> spectrum -> fit), independent of the renderer.
#include "ejecta/analysis/analysis.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>

#include "ejecta/core/error.hpp"
#include "ejecta/io/io.hpp"
#include "ejecta/stages/memory_frames.hpp"

#include <opencv2/imgproc.hpp>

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

// f() must throw an InputError of one line naming each of `names` (the file, the key).
template <class F>
void expect_one_line_error(F&& f, std::initializer_list<const char*> names) {
  try {
    f();
    FAIL() << "no error";
  } catch (const InputError& e) {
    const std::string m = e.what();
    for (const char* n : names) EXPECT_NE(m.find(n), std::string::npos) << m;
    EXPECT_EQ(m.find('\n'), std::string::npos) << m;
  }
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
  // The paper's fit: on noise-free frames the noise band holds the interpolation's residue, which
  // the default weighted fit's 1 / S_n^2 weights follow at the fit band's top (1.0 % high here).
  shot.analysis.fit.method = FitMethod::LeastSquares;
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

namespace {

// A 45 deg cone (rho(z) = R + (z - h) tan 45, R at the line's height h = 80 px above the impact
// point) carrying one azimuthal pattern g(phi) at every height: harmonics of s = R phi aligned
// with the centre row's DFT bins, amplitudes sqrt(exp(-B k_n^2)), fixed phases; plus Gaussian
// pixel noise (seeded). The centre row equals exact_pattern_frame's; a row dy px above sees the
// same azimuths at radius R + dy mm_per_px, so at other columns.
cv::Mat cone_pattern_frame(double R, double B, double noise_sigma, unsigned seed) {
  const int w = 400, h = 260;
  const double mm = 1.27, u_axis = 200.0, v_impact = 230.0, h_line = 80 * mm;
  cv::Mat img(h, w, CV_32F, cv::Scalar(50.0f));
  const double xa = (136.0 - u_axis) * mm, xb = (263.0 - u_axis) * mm;
  const double sa = R * std::asin(xa / R), sb = R * std::asin(xb / R);
  const double L = 128 * (sb - sa) / 127.0;
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> ph(0.0, 2 * M_PI);
  std::vector<double> psi(65);
  for (auto& p : psi) p = ph(rng);
  std::mt19937 noise_rng(seed);
  std::normal_distribution<double> noise(0.0, noise_sigma);
  for (int y = 0; y < h; ++y) {
    const double rho = R + ((v_impact - y) * mm - h_line);  // tan 45 = 1
    for (int u = 0; u < w; ++u) {
      const double x = (u - u_axis) * mm;
      if (!(rho > 0.0) || std::abs(x) >= rho) continue;
      const double s = R * std::asin(x / rho);  // the azimuth in arc length of the centre row
      double g = 0.0;
      for (int n = 1; n <= 64; ++n) {
        const double k = n / L;
        g += std::sqrt(std::exp(-B * k * k)) * std::cos(2 * M_PI * n * (s - sa) / L + psi[n]);
      }
      img.at<float>(y, u) =
          static_cast<float>(1000.0 + 300.0 * g + (noise_sigma > 0 ? noise(noise_rng) : 0.0));
    }
  }
  return img;
}

// `count` copies of `clean` with independent Gaussian pixel noise of `sigma` (RNG seed `seed`).
std::vector<cv::Mat> with_pixel_noise(const cv::Mat& clean, int count, double sigma,
                                      std::uint64_t seed) {
  std::vector<cv::Mat> frames;
  cv::RNG rng(seed);
  for (int i = 0; i < count; ++i) {
    cv::Mat noise(clean.size(), CV_32F);
    rng.fill(noise, cv::RNG::NORMAL, 0.0, sigma);
    frames.push_back(clean + noise);
  }
  return frames;
}

}  // namespace

TEST(AnalyseShotBand, BandOfOneRowIsTheSingleLineBitwise) {
  const double R = 140.0, lambda = 0.06 * std::hypot(R, 80 * 1.27);
  const cv::Mat clean = cone_pattern_frame(R, lambda * lambda, 0.0, 0);
  const std::vector<cv::Mat> frames = with_pixel_noise(clean, 5, 40.0, 1);
  Shot one = paper_shot(), plain = paper_shot();
  one.lines[0].band_px = 1;
  MemorySource a(frames), b(frames);
  const auto wa = analyse_shot(one, a).lines[0].windows.at(0);
  const auto wb = analyse_shot(plain, b).lines[0].windows.at(0);
  ASSERT_EQ(wa.status, "ok") << wa.message;
  EXPECT_EQ(*wa.theta_rad, *wb.theta_rad);
  EXPECT_EQ(*wa.theta_err_rad, *wb.theta_err_rad);
  EXPECT_EQ(*wa.B_mm2, *wb.B_mm2);
  EXPECT_EQ(*wa.radius_mm, *wb.radius_mm);
}

TEST(AnalyseShotBand, RowsOnAConeAveragedInAzimuthKeepTheSingleLineAnswer) {
  // Noiseless: 31 rows span +-19 mm of radius about R = 140 mm, so one column is a different
  // azimuth on each row (up to 1.9 deg at the line's ends); averaged in azimuth the band gives the
  // centre row's answer. What remains is the image interpolation: the centre line's samples sit on
  // pixel centres (no loss), a line shifted by half a pixel loses the most to the Keys kernel
  // (measured +2.3 % in theta_c on this pattern), and the band's rows sample at every fraction of
  // a pixel in between: its theta_c lies between the two (measured +0.9 %).
  const double R = 140.0, r = std::hypot(R, 80 * 1.27), theta = 0.06, lambda = theta * r;
  std::vector<cv::Mat> frames(5, cone_pattern_frame(R, lambda * lambda, 0.0, 0));
  auto theta_of = [&](bool given, int band_px, double shift_px) {
    Shot shot = paper_shot();
    shot.analysis.fit.method = FitMethod::LeastSquares;  // the losses above are its (noise-free)
    if (given) shot.radius_mm = R;
    shot.lines[0].band_px = band_px;
    shot.lines[0].from_px.x += shift_px;
    shot.lines[0].to_px.x += shift_px;
    MemorySource src(frames);
    const auto w = analyse_shot(shot, src).lines[0].windows.at(0);
    EXPECT_EQ(w.status, "ok") << w.message;
    return w.theta_rad.value_or(0.0);
  };
  for (const bool given : {true, false}) {
    const double on_pixels = theta_of(given, 1, 0.0), between = theta_of(given, 1, 0.5);
    const double band = theta_of(given, 31, 0.0), band_shifted = theta_of(given, 31, 0.5);
    std::printf(
        "%s R: one row %.5f (on pixel centres) .. %.5f (half a pixel off), 31 rows %.5f / %.5f\n",
        given ? "given" : "auto", on_pixels, between, band, band_shifted);
    const double lo = std::min(on_pixels, between), hi = std::max(on_pixels, between);
    for (const double b : {band, band_shifted}) {
      EXPECT_GT(b, lo * 0.998);
      EXPECT_LT(b, hi * 1.002);
    }
    if (given) {
      EXPECT_NEAR(band / theta, 1.0, 0.015);
    }
  }
}

TEST(AnalyseShotBand, BandBeatsTheNoiseOfOneRow) {
  // A given R (the silhouette's own error out of the way), heavy pixel noise: over 8 windows of
  // 5 frames the 31-row band's theta_c scatters less and its fit error is smaller than one row's.
  const double R = 140.0, r = std::hypot(R, 80 * 1.27), theta = 0.06, lambda = theta * r;
  const cv::Mat clean = cone_pattern_frame(R, lambda * lambda, 0.0, 0);
  const std::vector<cv::Mat> frames = with_pixel_noise(clean, 40, 150.0, 100);
  Shot line = paper_shot();
  line.radius_mm = R;
  // Least squares' errors, which scale with the noise: the default's carry the pattern's own
  // realisation scatter too, which the band's rows share and cannot beat down.
  line.analysis.fit.method = FitMethod::LeastSquares;
  Shot band = line;
  band.lines[0].band_px = 31;
  MemorySource a(frames), b(frames);
  Shot rows = band;
  rows.lines[0].band_noise = BandNoise::Rows;
  MemorySource c(frames);
  const auto r1 = analyse_shot(line, a), rk = analyse_shot(band, b), rr = analyse_shot(rows, c);
  ASSERT_EQ(r1.lines[0].windows.size(), 8u);
  auto stats = [&](const AnalysisResult& res, double& mean, double& sd, double& err) {
    std::vector<double> t;
    err = 0.0;
    for (const auto& w : res.lines[0].windows) {
      if (w.status != "ok") continue;
      t.push_back(*w.theta_rad / theta);
      err += *w.theta_err_rad / theta;
    }
    mean = sd = 0.0;
    for (double v : t) mean += v;
    mean /= std::max<std::size_t>(1, t.size());
    for (double v : t) sd += (v - mean) * (v - mean);
    sd = std::sqrt(sd / std::max<std::size_t>(1, t.size() - 1));
    err /= std::max<std::size_t>(1, t.size());
    return static_cast<int>(t.size());
  };
  double m1, s1, e1, mk, sk, ek;
  const int ok1 = stats(r1, m1, s1, e1), okk = stats(rk, mk, sk, ek);
  std::printf(
      "one row: %d of 8 ok, theta/truth %.4f sd %.4f, fit error %.4f; 31 rows: %d ok, %.4f sd "
      "%.4f, error %.4f\n",
      ok1, m1, s1, e1, okk, mk, sk, ek);
  EXPECT_EQ(okk, 8);
  ASSERT_GE(ok1, 3);
  EXPECT_NEAR(mk, 1.0, 0.02);
  EXPECT_LT(sk, 0.5 * s1);
  EXPECT_LT(ek, 0.5 * e1);
  // White noise: the rows' noise estimate agrees with the noise band's, and so does theta_c.
  double mr, sr, er;
  EXPECT_EQ(stats(rr, mr, sr, er), 8);
  std::printf("31 rows, noise from the rows: theta/truth %.4f sd %.4f, error %.4f\n", mr, sr, er);
  EXPECT_NEAR(mr, mk, 0.01);
  EXPECT_LT(sr, 0.5 * s1);
}

TEST(AnalyseShotBand, BandLeavingTheImageIsBadInput) {
  std::vector<cv::Mat> frames(1, cone_pattern_frame(140.0, 100.0, 0.0, 0));
  MemorySource src(frames);
  Shot shot = paper_shot();
  shot.lines[0].band_px = 303;  // rows 150 +- 151: above the top row
  expect_one_line_error([&] { analyse_shot(shot, src); }, {"test/shot.toml", "band_px"});
}

TEST(AnalyseShotBand, PerspectiveBandKeepsTheAnswer) {
  // A far perspective camera at the centre row's height sees nearly the orthographic view: each
  // band row is a parallel image row whose rays meet the cone at their own heights.
  const double R = 140.0, r = std::hypot(R, 80 * 1.27), theta = 0.06, lambda = theta * r;
  std::vector<cv::Mat> frames(5, cone_pattern_frame(R, lambda * lambda, 0.0, 0));
  Shot line = paper_shot();
  line.camera.projection = Projection::Perspective;
  line.camera.position_mm = Vec3(0.0, -1e6, 80 * 1.27);
  line.camera.focal_px = 1e6 / 1.27;
  line.principal_px = cv::Point2d(200.0, 150.0);
  Shot band = line;
  band.lines[0].band_px = 21;
  MemorySource a(frames), b(frames);
  const auto w1 = analyse_shot(line, a).lines[0].windows.at(0);
  const auto wk = analyse_shot(band, b).lines[0].windows.at(0);
  ASSERT_EQ(w1.status, "ok") << w1.message;
  ASSERT_EQ(wk.status, "ok") << wk.message;
  EXPECT_NEAR(*wk.theta_rad / *w1.theta_rad, 1.0, 0.015);  // the interpolation envelope, above
}

TEST(AnalyseShotBand, RowsNoiseRemovesColouredNoiseTheNoiseBandLeaves) {
  // No pattern, only noise blurred by 0.5 px (the particle renderer's footprint floor): its power
  // falls with k, so the noise band (n = 49..64) holds less than the fit band and the paper's
  // subtraction leaves most of the fit band's noise; the rows' own scatter measures it at every n.
  // What the rows leave: adjacent rows share a blurred grain, so groups of 5-6 rows see ~8 % less
  // scatter than independent groups would (the correlation lost at their edges), plus the
  // estimate's own scatter.
  const cv::Mat flat = cone_pattern_frame(140.0, 1e6, 0.0, 0);  // B huge: no pattern, 1000 inside
  cv::Mat inside = flat > 100.0f;                               // the cone, where the noise goes
  std::vector<cv::Mat> frames;
  cv::RNG rng(9);
  for (int i = 0; i < 10; ++i) {
    cv::Mat noise(flat.size(), CV_32F);
    rng.fill(noise, cv::RNG::NORMAL, 0.0, 400.0);
    cv::GaussianBlur(noise, noise, cv::Size(0, 0), 0.5);
    cv::Mat frame(flat.size(), CV_32F, cv::Scalar(50.0f));
    cv::Mat lit = cv::Mat(flat.size(), CV_32F, cv::Scalar(1000.0f)) + noise;
    lit.copyTo(frame, inside);
    frames.push_back(frame);
  }
  Shot band = paper_shot();
  band.radius_mm = 140.0;
  band.lines[0].band_px = 31;
  band.analysis.keep_diagnostics = true;
  // The paper's subtraction (the default weighted fit whitens the noise band's spectra first).
  band.analysis.fit.method = FitMethod::LeastSquares;
  Shot rows = band;
  rows.lines[0].band_noise = BandNoise::Rows;
  MemorySource a(frames), b(frames);
  const auto rb = analyse_shot(band, a), rr = analyse_shot(rows, b);
  for (std::size_t i = 0; i < 2; ++i) {
    const auto& sb = rb.lines[0].windows.at(i).diagnostics->spectrum;
    const auto& sr = rr.lines[0].windows.at(i).diagnostics->spectrum;
    double raw = 0.0, left_b = 0.0, left_r = 0.0;
    for (int n = 10; n <= 48; ++n) {
      raw += sb.power[n] + sb.noise_level;
      left_b += sb.power[n];
      left_r += sr.power[n];
    }
    std::printf(
        "window %zu: of the fit band's noise power the noise band leaves %.3f (%s), the rows %.3f "
        "(%s)\n",
        i, left_b / raw, rb.lines[0].windows[i].status.c_str(), left_r / raw,
        rr.lines[0].windows[i].status.c_str());
    EXPECT_GT(left_b / raw, 0.5);
    EXPECT_LT(std::abs(left_r / raw), 0.15);
    EXPECT_EQ(rr.lines[0].windows[i].status, "no_signal") << rr.lines[0].windows[i].message;
  }
}

// ---- [analysis] fit = "whittle" (analysis.hpp "Whittle") ----
namespace {
const char* kWhittleShot = R"(name = "w"
[frames]
source = "frames"
interval_ms = 2.0
first_ms = 30.0
[target]
crater_diameter_mm = 200
[camera]
mm_per_px = 1.27
impact_px = [200, 230]
[[lines]]
from_px = [136.0, 150.0]
to_px = [263.0, 150.0]
[analysis]
)";
}  // namespace

TEST(AnalyseShotWhittle, ShotTomlKeyAndBadValueInOneLine) {
  EXPECT_EQ(parse_shot(std::string(kWhittleShot) + "fit = \"whittle\"\n", "w/shot.toml")
                .analysis.fit.method,
            FitMethod::Whittle);
  EXPECT_EQ(parse_shot(kWhittleShot, "w/shot.toml").analysis.fit.method, FitMethod::Weighted);
  EXPECT_EQ(parse_shot(std::string(kWhittleShot) + "fit = \"least_squares\"\n", "w/shot.toml")
                .analysis.fit.method,
            FitMethod::LeastSquares);
  EXPECT_EQ(parse_shot(std::string(kWhittleShot) + "fit = \"weighted\"\n", "w/shot.toml")
                .analysis.fit.method,
            FitMethod::Weighted);
  expect_one_line_error(
      [] { parse_shot(std::string(kWhittleShot) + "fit = \"whitle\"\n", "w/shot.toml"); },
      {"w/shot.toml", "fit"});
}

// A pattern with pixel noise on a band of 31 rows (rows noise): the Whittle fit finds it, within
// three of its errors, significant, with nu between 1 and the 5 frames (the pattern is the same in
// every frame, the noise not: the frames' fluctuations are partly shared). Default least squares
// reports neither significance nor averages.
TEST(AnalyseShotWhittle, FindsAPatternInNoiseWithItsErrorAndAverages) {
  const double R = 140.0, r = std::hypot(R, 80 * 1.27);
  const double theta = 0.06, lambda = theta * r;
  const cv::Mat clean = cone_pattern_frame(R, lambda * lambda, 0.0, 0);
  const std::vector<cv::Mat> frames = with_pixel_noise(clean, 10, 400.0, 5);
  Shot ls = paper_shot();
  ls.radius_mm = R;
  ls.lines[0].band_px = 31;
  ls.lines[0].band_noise = BandNoise::Rows;
  Shot wh = ls;
  wh.analysis.fit.method = FitMethod::Whittle;
  MemorySource a(frames), b(frames);
  const auto rl = analyse_shot(ls, a), rw = analyse_shot(wh, b);
  for (std::size_t i = 0; i < 2; ++i) {
    const WindowResult &l = rl.lines[0].windows.at(i), &w = rw.lines[0].windows.at(i);
    ASSERT_EQ(w.status, "ok") << w.message;
    std::printf(
        "window %zu: Whittle theta %.4f +- %.4f (%.1f sigma, nu %.2f); least squares %s "
        "%.4f +- %.4f; truth %.4f\n",
        i, *w.theta_rad, *w.theta_err_rad, *w.significance, *w.averages, l.status.c_str(),
        l.theta_rad.value_or(0.0), l.theta_err_rad.value_or(0.0), theta);
    EXPECT_LT(std::abs(*w.theta_rad - theta), 3.0 * *w.theta_err_rad);
    EXPECT_GT(*w.theta_err_rad, 0.0);
    EXPECT_GE(*w.significance, 5.0);
    EXPECT_GE(*w.averages, 1.0);
    EXPECT_LE(*w.averages, 5.0);
    EXPECT_FALSE(l.significance.has_value());
    EXPECT_FALSE(l.averages.has_value());
  }
}

// The rows-noise test's pattern-free coloured noise: the Whittle significance test says
// "no_signal" too, with its likelihood ratio below 5 sigma.
TEST(AnalyseShotWhittle, NoPatternIsNoSignal) {
  const cv::Mat flat = cone_pattern_frame(140.0, 1e6, 0.0, 0);
  cv::Mat inside = flat > 100.0f;
  std::vector<cv::Mat> frames;
  cv::RNG rng(9);
  for (int i = 0; i < 10; ++i) {
    cv::Mat noise(flat.size(), CV_32F);
    rng.fill(noise, cv::RNG::NORMAL, 0.0, 400.0);
    cv::GaussianBlur(noise, noise, cv::Size(0, 0), 0.5);
    cv::Mat frame(flat.size(), CV_32F, cv::Scalar(50.0f));
    cv::Mat lit = cv::Mat(flat.size(), CV_32F, cv::Scalar(1000.0f)) + noise;
    lit.copyTo(frame, inside);
    frames.push_back(frame);
  }
  Shot shot = paper_shot();
  shot.radius_mm = 140.0;
  shot.lines[0].band_px = 31;
  shot.lines[0].band_noise = BandNoise::Rows;
  shot.analysis.fit.method = FitMethod::Whittle;
  MemorySource src(frames);
  const auto res = analyse_shot(shot, src);
  for (const WindowResult& w : res.lines[0].windows) {
    EXPECT_EQ(w.status, "no_signal") << w.message;
    EXPECT_FALSE(w.theta_rad);
    if (w.significance) {
      EXPECT_LT(*w.significance, 5.0);
    }
  }
  // Constant frames: no variation, as for least squares.
  std::vector<cv::Mat> flat_frames(5, cv::Mat(260, 400, CV_32F, cv::Scalar(700.0f)));
  MemorySource flat_src(flat_frames);
  Shot one = paper_shot();
  one.radius_mm = 140.0;
  one.analysis.fit.method = FitMethod::Whittle;
  EXPECT_EQ(analyse_shot(one, flat_src).lines[0].windows.at(0).status, "no_signal");
}

// ------------------------------------------------------------------------------------------------
// Rings seen from above (analysis.hpp "Rings"). The camera: 1000 mm above the impact point looking
// straight down, focal 800 px, the impact point on the principal point (199.5, 199.5) of a 400 x
// 400 frame. Seen from it a pixel (u, v) lies at the world azimuth phi = atan2(u - c, v - c)
// (image right = +x, image down = -y; azimuth_rad = atan2(x, -y)), whatever the curtain's shape.
namespace {

constexpr double kC = 199.5;

Shot ring_shot(double ring_px = 150.0, int band_px = 1) {
  Shot s;
  s.name = "ring";
  s.config_path = "ring/shot.toml";
  s.interval_ms = 2.0;
  s.first_ms = 30.0;
  s.crater_diameter_mm = 155.0;
  s.camera.projection = Projection::Perspective;
  s.camera.focal_px = 800.0;
  s.camera.principal_px = {kC, kC};
  s.principal_px = cv::Point2d(kC, kC);
  s.camera.position_mm = Vec3(0.0, 0.0, 1000.0);
  s.camera.pitch_deg = 90.0;
  s.camera.impact_px = {kC, kC};
  LineSpec ring;
  ring.name = "ring";
  ring.ring_px = ring_px;
  ring.center_px = {kC, kC};
  ring.ring_height_mm = 30.0;
  ring.samples = 512;
  ring.band_px = band_px;
  s.lines.push_back(ring);
  return s;
}

// A frame whose every pixel holds g(phi), phi its azimuth: harmonics n = 1 .. 256 with amplitudes
// sqrt(exp(-B k_n^2)), k_n = n / 2 pi, fixed random phases (seed 3): the ring's spectrum is
// exp(-B k^2) and sqrt(B) = theta_c, in rad.
cv::Mat azimuthal_pattern_frame(double theta, double base = 1000.0, double contrast = 40.0) {
  const int n_max = 256;
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> ph(0.0, 2 * M_PI);
  std::vector<double> psi(n_max + 1), amp(n_max + 1);
  for (int n = 1; n <= n_max; ++n) {
    psi[n] = ph(rng);
    const double k = n / (2 * M_PI);
    amp[n] = std::sqrt(std::exp(-theta * theta * k * k));
  }
  cv::Mat img(400, 400, CV_32F);
  for (int v = 0; v < 400; ++v)
    for (int u = 0; u < 400; ++u) {
      const double phi = std::atan2(u - kC, v - kC);
      double g = 0.0;
      for (int n = 1; n <= n_max && amp[n] > 1e-6; ++n) g += amp[n] * std::cos(n * phi + psi[n]);
      img.at<float>(v, u) = static_cast<float>(base + contrast * g);
    }
  return img;
}

}  // namespace

TEST(AnalyseShotRing, OneAzimuthalHarmonicIsTheRingsSpectralPeak) {
  // 400 + 100 cos(20 phi + 0.3): all the ring's power (but the mean) at n = 20.
  cv::Mat img(400, 400, CV_32F);
  for (int v = 0; v < 400; ++v)
    for (int u = 0; u < 400; ++u)
      img.at<float>(v, u) =
          static_cast<float>(400.0 + 100.0 * std::cos(20.0 * std::atan2(u - kC, v - kC) + 0.3));
  MemorySource src(std::vector<cv::Mat>(5, img));
  Shot shot = ring_shot();
  shot.analysis.keep_diagnostics = true;
  const auto res = analyse_shot(shot, src);
  const WindowResult& w = res.lines.at(0).windows.at(0);
  ASSERT_TRUE(w.diagnostics.has_value());
  const NoiseSubtracted& sp = w.diagnostics->spectrum;
  EXPECT_NEAR(sp.period, 2 * M_PI, 1e-12);  // k_n = n / 2 pi, rad^-1
  std::size_t peak = 1;
  for (std::size_t n = 1; n < sp.power.size(); ++n)
    if (sp.power[n] > sp.power[peak]) peak = n;
  EXPECT_EQ(peak, 20u);
  double rest = 0.0;
  for (std::size_t n = 1; n < sp.power.size(); ++n)
    if (n != 20) rest = std::max(rest, std::abs(sp.power[n]));
  EXPECT_LT(rest, 1e-4 * sp.power[20]);
  // The ring's radius and r: the cone through the ring's rays at 30 mm, 150 (1000 - 30) / 800.
  EXPECT_NEAR(*w.radius_mm, 181.875, 1e-6);
  EXPECT_NEAR(*w.r_mm, std::hypot(181.875, 30.0), 1e-6);
}

TEST(AnalyseShotRing, KnownThetaIsTheAzimuthalAngleItself) {
  const double theta = 0.08;
  MemorySource src(std::vector<cv::Mat>(10, azimuthal_pattern_frame(theta)));
  const auto res = analyse_shot(ring_shot(), src);
  ASSERT_EQ(res.lines.at(0).windows.size(), 2u);
  for (const WindowResult& w : res.lines[0].windows) {
    ASSERT_EQ(w.status, "ok") << w.message;
    EXPECT_NEAR(*w.theta_rad / theta, 1.0, 0.02);
    EXPECT_NEAR(*w.B_rad2, *w.theta_rad * *w.theta_rad, 1e-12);
    EXPECT_NEAR(*w.lambda_mm, *w.theta_rad * *w.radius_mm, 1e-9);
    EXPECT_GT(*w.theta_err_rad, 0.0);
  }
}

TEST(AnalyseShotRing, BandOfRingsAtTheCentresAzimuthsKeepsTheAnswer) {
  // 21 rings of 140 .. 160 px, each sampled at the centre ring's azimuths: a pattern of azimuth
  // alone is the same on every ring, so the band's mean is the centre's (within interpolation).
  const double theta = 0.08;
  MemorySource src(std::vector<cv::Mat>(5, azimuthal_pattern_frame(theta)));
  Shot one = ring_shot(150.0, 1), band = ring_shot(150.0, 21);
  const auto a = analyse_shot(one, src);
  const auto b = analyse_shot(band, src);
  const WindowResult &wa = a.lines[0].windows.at(0), &wb = b.lines[0].windows.at(0);
  ASSERT_EQ(wa.status, "ok") << wa.message;
  ASSERT_EQ(wb.status, "ok") << wb.message;
  EXPECT_NEAR(*wb.theta_rad / *wa.theta_rad, 1.0, 0.01);
}

TEST(AnalyseShotRing, FlatFrameIsNoSignalAndRingOutsideIsBadInput) {
  MemorySource flat(std::vector<cv::Mat>(5, cv::Mat(400, 400, CV_32F, cv::Scalar(500.0f))));
  const auto res = analyse_shot(ring_shot(), flat);
  EXPECT_EQ(res.lines.at(0).windows.at(0).status, "no_signal");
  EXPECT_FALSE(res.lines[0].windows[0].theta_rad.has_value());
  expect_one_line_error([&] { analyse_shot(ring_shot(190.0, 21), flat); },
                        {"ring/shot.toml", "ring_px", "'ring'", "400x400"});
}

TEST(AnalyseShotRing, DuringMsRestrictsTheFramesALineSees) {
  MemorySource src(std::vector<cv::Mat>(10, azimuthal_pattern_frame(0.08)));
  Shot shot = ring_shot();
  shot.lines[0].during_ms = std::pair(40.0, 44.0);  // frames at 40, 42, 44 of 30 .. 48
  const auto res = analyse_shot(shot, src);
  ASSERT_EQ(res.lines[0].windows.size(), 1u);
  EXPECT_EQ(res.lines[0].windows[0].frames, 3);
  EXPECT_DOUBLE_EQ(res.lines[0].windows[0].t_ms, 42.0);
}

// shot.toml's ring keys: the view from above required, one line naming the file and the key.
namespace {
constexpr const char* kRingCamera =
    "[frames]\nsource = \"f\"\ninterval_ms = 2.0\nfirst_ms = 30.0\n"
    "[target]\ncrater_diameter_mm = 155.0\n";
std::string ring_toml(const std::string& camera, const std::string& line) {
  return std::string(kRingCamera) + "[camera]\n" + camera + "\n[[lines]]\n" + line + "\n";
}
const std::string kAbove =
    "projection = \"perspective\"\nfocal_px = 800.0\nposition_mm = [0.0, 0.0, 1000.0]\n"
    "pitch_deg = 90.0\nimpact_px = [199.5, 199.5]";
}  // namespace

TEST(ShotTomlRing, ParsesWithDefaultsAndRefusesWhatMakesNoSense) {
  const Shot s = parse_shot(ring_toml(kAbove, "ring_px = 120.0\nheight_mm = 30.0"), "r/shot.toml");
  ASSERT_EQ(s.lines.size(), 1u);
  const LineSpec& l = s.lines[0];
  ASSERT_TRUE(l.is_ring());
  EXPECT_EQ(*l.ring_px, 120.0);
  EXPECT_EQ(l.center_px, cv::Point2d(199.5, 199.5));  // the impact pixel
  EXPECT_EQ(l.samples, 512);
  EXPECT_FALSE(l.fit_band.has_value());
  EXPECT_EQ(s.camera.pitch_deg, 90.0);
  // A side view: no ring.
  expect_one_line_error(
      [] {
        parse_shot(ring_toml("mm_per_px = 1.0\nimpact_px = [10.0, 10.0]",
                             "ring_px = 120.0\nheight_mm = 30.0"),
                   "r/shot.toml");
      },
      {"r/shot.toml", "ring_px", "pitch_deg = 90"});
  expect_one_line_error(
      [] { parse_shot(ring_toml(kAbove, "ring_px = 120.0"), "r/shot.toml"); },
      {"r/shot.toml", "height_mm", "missing"});
  expect_one_line_error(
      [] {
        parse_shot(ring_toml(kAbove, "ring_px = 120.0\nheight_mm = 30.0\nfrom_px = [1.0, 1.0]"),
                   "r/shot.toml");
      },
      {"r/shot.toml", "from_px"});
  expect_one_line_error(
      [] {
        parse_shot(ring_toml(kAbove, "ring_px = 120.0\nheight_mm = 30.0\nsamples = 128"),
                   "r/shot.toml");
      },
      {"r/shot.toml", "samples", "N/2 = 64"});
  expect_one_line_error(
      [] {
        parse_shot(ring_toml(kAbove, "ring_px = 10.0\nheight_mm = 30.0\nband_px = 31"),
                   "r/shot.toml");
      },
      {"r/shot.toml", "band_px"});
  expect_one_line_error(
      [] {
        parse_shot(ring_toml(kAbove, "from_px = [1.0, 1.0]\nto_px = [9.0, 1.0]\nheight_mm = 3.0"),
                   "r/shot.toml");
      },
      {"r/shot.toml", "height_mm", "ring"});
  // pitch_deg beyond 90, or a camera from above below the surface.
  expect_one_line_error(
      [] {
        parse_shot(ring_toml("projection = \"perspective\"\nfocal_px = 800.0\n"
                             "position_mm = [0.0, -10.0, 100.0]\npitch_deg = 91.0",
                             "from_px = [1.0, 1.0]\nto_px = [9.0, 1.0]"),
                   "r/shot.toml");
      },
      {"r/shot.toml", "pitch_deg"});
  expect_one_line_error(
      [] {
        parse_shot(ring_toml("projection = \"perspective\"\nfocal_px = 800.0\n"
                             "position_mm = [0.0, 0.0, -5.0]\npitch_deg = 90.0",
                             "from_px = [1.0, 1.0]\nto_px = [9.0, 1.0]"),
                   "r/shot.toml");
      },
      {"r/shot.toml", "position_mm", "z must be > 0"});
}

// The noise through the PSF (analysis.hpp, "Noise through the PSF"): frames of point sources (the
// grains) spread over an annulus, each imaged as a Gaussian spot of 1.5 px integrated over the
// pixels; seen on a ring of 150 px that is 0.01 rad of azimuth, so the spots' shot noise falls
// like exp(-n^2 0.01^2) (x 0.53 at n = 80, x 0.03 at n = 192 .. 256, the noise band) and the
// paper's noise band leaves most of it in the fit band. Without a pattern the PSF model must see
// no signal; with a pattern of known theta it must measure it, the spots' own blur removed.
namespace {

// Five frames of `spots` point sources each (fresh positions per frame, seed 11 + frame), their
// azimuths drawn from a density 1 + g(phi), g the Gaussian-spectrum pattern of
// azimuthal_pattern_frame scaled to |g| <= g_max (0: uniform), radii uniform in area over
// 135 .. 165 px about the frame centre.
std::vector<cv::Mat> spot_frames(double theta, double g_max, int spots = 60000) {
  const int n_max = 256, grid = 4096;
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> ph(0.0, 2 * M_PI);
  std::vector<double> g(grid, 0.0);
  for (int n = 1; n <= n_max; ++n) {
    const double psi = ph(rng), k = n / (2 * M_PI),
                 amp = std::sqrt(std::exp(-theta * theta * k * k));
    for (int i = 0; i < grid; ++i) g[i] += amp * std::cos(n * (2 * M_PI * i / grid - M_PI) + psi);
  }
  double top = 0.0;
  for (double v : g) top = std::max(top, std::abs(v));
  for (double& v : g) v *= top > 0.0 ? g_max / top : 0.0;
  std::vector<cv::Mat> frames;
  std::vector<double> wx, wy;
  const double sigma = 1.5;
  const int half = 8;
  for (int f = 0; f < 5; ++f) {
    std::mt19937_64 r(11 + f);
    std::uniform_real_distribution<double> u(0.0, 1.0);
    cv::Mat img(400, 400, CV_32F, cv::Scalar(100.0f));
    for (int s = 0; s < spots;) {
      const double phi = -M_PI + 2 * M_PI * u(r);
      const double gi = g[std::min(grid - 1, static_cast<int>((phi + M_PI) / (2 * M_PI) * grid))];
      if (u(r) * (1.0 + g_max) > 1.0 + gi)
        continue;  // accept with probability (1 + g) / (1 + g_max)
      ++s;
      const double rad = std::sqrt(135.0 * 135.0 + (165.0 * 165.0 - 135.0 * 135.0) * u(r));
      // Image azimuth phi = atan2(x - c, y - c) (the ring_shot camera's convention).
      const double x = kC + rad * std::sin(phi), y = kC + rad * std::cos(phi);
      const int x0 = static_cast<int>(std::floor(x)) - half,
                y0 = static_cast<int>(std::floor(y)) - half;
      pixel_integrated_gaussian(x, sigma, x0, 2 * half + 2, wx);
      pixel_integrated_gaussian(y, sigma, y0, 2 * half + 2, wy);
      for (int j = 0; j < 2 * half + 2; ++j)
        for (int i = 0; i < 2 * half + 2; ++i)
          img.at<float>(y0 + j, x0 + i) += static_cast<float>(50.0 * wx[i] * wy[j]);
    }
    frames.push_back(img);
  }
  return frames;
}

Shot spot_ring_shot(BandNoise noise) {
  Shot s = ring_shot(150.0, 21);
  s.analysis.psf_sigma_px = 1.5;
  s.analysis.window_ms = 10.0;  // the five frames in one window
  s.lines[0].band_noise = noise;
  return s;
}

}  // namespace

TEST(AnalyseShotRing, PsfNoiseShapeSeesNoPatternInSpotsWithoutOne) {
  MemorySource src(spot_frames(0.08, 0.0));
  const WindowResult psf =
      analyse_shot(spot_ring_shot(BandNoise::Psf), src).lines.at(0).windows.at(0);
  const WindowResult band =
      analyse_shot(spot_ring_shot(BandNoise::NoiseBand), src).lines.at(0).windows.at(0);
  std::printf("no pattern: psf %s (%s); noise band %s, theta %.4f\n", psf.status.c_str(),
              psf.message.c_str(), band.status.c_str(), band.theta_rad.value_or(-1.0));
  EXPECT_EQ(psf.status, "no_signal") << psf.message;
  EXPECT_FALSE(psf.theta_rad.has_value());
  // The paper's noise band alone takes the spots' coloured noise for a pattern: its significance
  // test passes (the blur correction then leaves nothing, "unresolved").
  EXPECT_NE(band.status, "no_signal") << band.message;
}

TEST(AnalyseShotRing, PsfNoiseShapeMeasuresAKnownPatternWithoutTheBlur) {
  const double theta = 0.08;
  MemorySource src(spot_frames(theta, 0.3));
  const WindowResult psf =
      analyse_shot(spot_ring_shot(BandNoise::Psf), src).lines.at(0).windows.at(0);
  const WindowResult band =
      analyse_shot(spot_ring_shot(BandNoise::NoiseBand), src).lines.at(0).windows.at(0);
  std::printf("theta %.3f: psf %s %.4f +- %.4f; noise band (blur subtracted) %s %.4f +- %.4f\n",
              theta, psf.status.c_str(), psf.theta_rad.value_or(-1.0),
              psf.theta_err_rad.value_or(-1.0), band.status.c_str(), band.theta_rad.value_or(-1.0),
              band.theta_err_rad.value_or(-1.0));
  ASSERT_EQ(psf.status, "ok") << psf.message;
  EXPECT_NEAR(*psf.theta_rad / theta, 1.0, 0.1);
  EXPECT_LT(std::abs(*psf.theta_rad - theta), 2.0 * *psf.theta_err_rad);
}

TEST(AnalyseShotRing, PsfNoiseShapeThatPassesNothingIsDegenerate) {
  // A 6 px PSF on a 150 px ring passes exp(-(256 x 0.04)^2) of the noise at n = 256: nothing.
  // Three frames: the shape is made once, each frame is refused with its reason.
  MemorySource src(std::vector<cv::Mat>(3, azimuthal_pattern_frame(0.08)));
  Shot shot = spot_ring_shot(BandNoise::Psf);
  shot.analysis.psf_sigma_px = 6.0;
  const WindowResult w = analyse_shot(shot, src).lines.at(0).windows.at(0);
  EXPECT_EQ(w.status, "degenerate") << w.message;
  EXPECT_EQ(w.frames, 3);
  EXPECT_EQ(w.frames_used, 0);
  EXPECT_NE(w.message.find("3 of 3 frames unusable"), std::string::npos) << w.message;
  EXPECT_NE(w.message.find("band_noise = \"psf\""), std::string::npos) << w.message;
}

TEST(ShotTomlRing, BandNoisePsfAndOpticalDepthKeys) {
  const Shot s =
      parse_shot(ring_toml(kAbove, "ring_px = 120.0\nheight_mm = 30.0\nband_noise = \"psf\"") +
                     "[analysis]\noptical_depth = [200.0, 3200]\n",
                 "r/shot.toml");
  EXPECT_EQ(s.lines.at(0).band_noise, BandNoise::Psf);
  ASSERT_TRUE(s.analysis.optical_depth.has_value());
  EXPECT_EQ(s.analysis.optical_depth->background, 200.0);
  EXPECT_EQ(s.analysis.optical_depth->opaque, 3200.0);
  EXPECT_FALSE(parse_shot(ring_toml(kAbove, "ring_px = 120.0\nheight_mm = 30.0"), "r/shot.toml")
                   .analysis.optical_depth.has_value());
  // A straight line has the PSF model too (its shape through the line's own sampling).
  EXPECT_EQ(parse_shot(ring_toml(kAbove,
                                 "from_px = [1.0, 1.0]\nto_px = [9.0, 1.0]\n"
                                 "band_noise = \"psf\""),
                       "r/shot.toml")
                .lines.at(0)
                .band_noise,
            BandNoise::Psf);
  for (const char* bad : {"optical_depth = [200.0, 200.0]", "optical_depth = [200.0]",
                          "optical_depth = 200.0", "optical_depth = [200.0, \"x\"]"}) {
    expect_one_line_error(
        [&] {
          parse_shot(
              ring_toml(kAbove, "ring_px = 120.0\nheight_mm = 30.0") + "[analysis]\n" + bad + "\n",
              "r/shot.toml");
        },
        {"r/shot.toml", "optical_depth"});
  }
}

// ------------------------------------------------------------------------------------------------
// How the frames are read (ReadOptions, FrameSource::decode_rows_above): neither the rows decoded
// nor the threads decoding change a result.
namespace {

// Every window's numbers and status, to full precision, for comparing two analyses.
std::string window_summary(const AnalysisResult& r) {
  std::string out;
  auto add = [&](const std::optional<double>& v) {
    char buf[40];
    std::snprintf(buf, sizeof buf, " %.17g", v.value_or(-1.0));
    out += buf;
  };
  for (const LineResult& line : r.lines)
    for (const WindowResult& w : line.windows) {
      out += line.name + " " + w.status + " " + std::to_string(w.frames_used);
      for (const auto& v : {w.radius_mm, w.theta_rad, w.theta_err_rad, w.A, w.B_mm2, w.B_rad2}) add(v);
      out += "\n";
    }
  return out;
}

// A source that decodes only the rows it is told to and fills the others with what a careless
// decoder might leave there (a bright ramp), remembering the limit it was given.
struct RowsLimited : MemorySource {
  using MemorySource::MemorySource;
  int rows = -1;
  int smallest_limit = -1;
  void decode_rows_above(int r) override {
    rows = r;
    if (r >= 0) smallest_limit = smallest_limit < 0 ? r : std::min(smallest_limit, r);
  }
  cv::Mat read(std::size_t i) override {
    cv::Mat m = MemorySource::read(i).clone();
    for (int y = std::max(rows, 0); rows >= 0 && y < m.rows; ++y) m.row(y).setTo(5000.0f + 37.0f * y);
    return m;
  }
};

// A source read by several threads at once; frames in `bad` cannot be read.
struct ParallelFrames : MemorySource {
  ParallelFrames(std::vector<cv::Mat> frames, std::vector<std::size_t> bad = {})
      : MemorySource(std::move(frames)), bad_(std::move(bad)) {}
  bool reads_in_parallel() const override { return true; }
  cv::Mat read(std::size_t i) override {
    if (std::find(bad_.begin(), bad_.end(), i) != bad_.end())
      throw InputError(frame_name(i) + ": cannot be read as an image (test)");
    return MemorySource::read(i);
  }

 private:
  std::vector<std::size_t> bad_;
};

}  // namespace

TEST(AnalyseShotReading, RowsBelowWhatTheLinesReachAreNeitherReadNorNeeded) {
  // A line with its silhouette, a band of 31 rows and a ring band: each analysed from frames
  // whose rows past the limit hold a ramp, and from the frames whole.
  const double R = 140.0, lambda = 0.06 * std::hypot(R, 80 * 1.27);
  const std::vector<cv::Mat> cone =
      with_pixel_noise(cone_pattern_frame(R, lambda * lambda, 0.0, 0), 10, 4.0, 7);
  Shot line = paper_shot();
  Shot band = paper_shot();
  band.lines[0].band_px = 31;
  Shot ring = ring_shot(150.0, 21);
  const std::vector<cv::Mat> rings(10, azimuthal_pattern_frame(0.08));
  for (const auto& [shot, frames] :
       {std::pair{line, cone}, std::pair{band, cone}, std::pair{ring, rings}}) {
    MemorySource whole(frames);
    RowsLimited limited(frames);
    const AnalysisResult expected = analyse_shot(shot, whole);
    ASSERT_EQ(expected.lines.at(0).windows.at(0).status, "ok") << shot.name;
    EXPECT_EQ(window_summary(analyse_shot(shot, limited)), window_summary(expected)) << shot.name;
    EXPECT_GT(limited.smallest_limit, 0) << shot.name;
    EXPECT_LT(limited.smallest_limit, frames[0].rows) << shot.name << ": the test limits nothing";
    EXPECT_EQ(limited.rows, -1) << "the source is left decoding whole frames";
  }
}

TEST(AnalyseShotReading, ThreadsGiveTheSameResultsAndTheFirstBadFrameInOrder) {
  const double R = 140.0, lambda = 0.06 * std::hypot(R, 80 * 1.27);
  const std::vector<cv::Mat> frames =
      with_pixel_noise(cone_pattern_frame(R, lambda * lambda, 0.0, 0), 23, 4.0, 9);
  Shot shot = paper_shot();
  shot.analysis.window_ms = 6.0;
  MemorySource one(frames);
  const std::string expected = window_summary(analyse_shot(shot, one));
  ASSERT_GE(std::count(expected.begin(), expected.end(), '\n'), 3);
  ASSERT_EQ(expected.find(" ok "), 3u) << expected;
  for (int threads : {2, 3, 8}) {
    ParallelFrames parallel(frames);
    ReadOptions reading;
    reading.threads = threads;
    EXPECT_EQ(window_summary(analyse_shot(shot, parallel, {}, reading)), expected) << threads;
    // Frames 6 and 15 cannot be read: the error is frame 6's, however far ahead others were.
    ParallelFrames broken(frames, {15, 6});
    try {
      analyse_shot(shot, broken, {}, reading);
      ADD_FAILURE() << "no error with " << threads << " threads";
    } catch (const InputError& e) {
      EXPECT_EQ(std::string(e.what()), "memory frame 6: cannot be read as an image (test)");
    }
  }
}
