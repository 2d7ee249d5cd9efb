// Profile stage: exact values at pixel centres, exact polynomials, resampling accuracy.
#include "ejecta/stages/profile.hpp"

#include <gtest/gtest.h>

#include <cmath>

using namespace ejecta;

namespace {
cv::Mat arange(int rows, int cols) {
  cv::Mat m(rows, cols, CV_32F);
  for (int y = 0; y < rows; ++y)
    for (int x = 0; x < cols; ++x) m.at<float>(y, x) = static_cast<float>(y * cols + x);
  return m;
}
}  // namespace

TEST(SampleImage, PixelCentresGiveExactValues) {
  cv::Mat img = arange(6, 7);
  for (auto method : {Interpolation::Nearest, Interpolation::Linear, Interpolation::Cubic, Interpolation::Lanczos})
    for (int y = 0; y < 6; ++y)
      for (int x = 0; x < 7; ++x)
        EXPECT_NEAR(sample_image(img, cv::Point2d(x, y), method), y * 7 + x, 1e-9) << int(method);
}

TEST(SampleImage, LinearAndCubicAreExactOnRamps) {
  cv::Mat img = arange(10, 10);
  for (double x : {2.25, 3.5, 6.9})
    for (double y : {2.1, 4.75}) {
      EXPECT_NEAR(sample_image(img, {x, y}, Interpolation::Linear), y * 10 + x, 1e-5);
      EXPECT_NEAR(sample_image(img, {x, y}, Interpolation::Cubic), y * 10 + x, 1e-5);
    }
}

TEST(SampleImage, CubicIsExactOnQuadratics) {
  cv::Mat img(1, 20, CV_32F);
  for (int x = 0; x < 20; ++x) img.at<float>(0, x) = static_cast<float>(0.5 * x * x - 3 * x + 2);
  for (double x : {4.3, 9.5, 12.77}) EXPECT_NEAR(sample_image(img, {x, 0.0}, Interpolation::Cubic), 0.5 * x * x - 3 * x + 2, 1e-4);
}

TEST(SampleImage, BorderReplicatesTheEdgePixel) {
  cv::Mat img = arange(3, 5);
  EXPECT_NEAR(sample_image(img, {-0.5, 1.0}, Interpolation::Linear), 5.0, 1e-9);
  EXPECT_NEAR(sample_image(img, {4.0, 2.0}, Interpolation::Cubic), 14.0, 1e-9);
  EXPECT_NEAR(sample_image(img, {-3.0, 0.0}, Interpolation::Nearest), 0.0, 1e-9);
}

TEST(ResampleEven, EndpointsAndLinearFunctionsExact) {
  std::vector<double> s{0.0, 0.7, 1.9, 2.0, 3.6, 5.0}, v;
  for (double x : s) v.push_back(3.0 * x - 1.0);
  for (auto method : {Interpolation::Linear, Interpolation::Cubic}) {
    auto out = resample_even(s, v, 11, method);
    ASSERT_EQ(out.size(), 11u);
    for (int j = 0; j < 11; ++j) EXPECT_NEAR(out[j], 3.0 * (0.5 * j) - 1.0, 1e-12) << int(method);
  }
  auto nearest = resample_even(s, v, 11, Interpolation::Nearest);
  EXPECT_DOUBLE_EQ(nearest.front(), v.front());
  EXPECT_DOUBLE_EQ(nearest.back(), v.back());
}

TEST(ResampleEven, CubicBeatsLinearOnAPattern) {
  // Uneven nodes s = asin-like stretch, a cosine of 6 samples per cycle: linear damps it.
  const int n = 128;
  std::vector<double> s(n), v(n);
  for (int j = 0; j < n; ++j) {
    double x = -0.6 + 1.2 * j / (n - 1);
    s[j] = std::asin(x);
    v[j] = std::cos(2 * M_PI * s[j] / (6.0 * 0.0095));
  }
  auto cubic = resample_even(s, v, n, Interpolation::Cubic);
  auto linear = resample_even(s, v, n, Interpolation::Linear);
  double ec = 0, el = 0;
  for (int j = 5; j < n - 5; ++j) {
    double t = s.front() + (s.back() - s.front()) * j / (n - 1);
    double truth = std::cos(2 * M_PI * t / (6.0 * 0.0095));
    ec += std::pow(cubic[j] - truth, 2);
    el += std::pow(linear[j] - truth, 2);
  }
  EXPECT_LT(std::sqrt(ec / n), 0.02);
  EXPECT_GT(el, 5.0 * ec);
}

TEST(ResampleEven, RejectsNonIncreasingPositions) {
  std::vector<double> s{0, 1, 1, 2}, v{0, 1, 2, 3};
  EXPECT_THROW(resample_even(s, v, 4, Interpolation::Cubic), std::invalid_argument);
}

TEST(OpticalDepthImage, InvertsBeerLambertAndClipsAtOpaque) {
  // background 200, opaque 3200: I = 200 + 3000 (1 - exp(-tau)).
  cv::Mat grey(1, 6, CV_32F);
  const double taus[4] = {0.0, 0.5, 2.0, 5.0};
  for (int i = 0; i < 4; ++i)
    grey.at<float>(0, i) = static_cast<float>(200.0 - 3000.0 * std::expm1(-taus[i]));
  grey.at<float>(0, 4) = 3300.0f;  // beyond opaque: clipped half a count short of it
  grey.at<float>(0, 5) = std::nanf("");
  const cv::Mat tau = optical_depth_image(grey, 200.0, 3200.0);
  for (int i = 0; i < 4; ++i)
    EXPECT_NEAR(tau.at<float>(0, i), taus[i], 2e-4 * (1.0 + std::exp(taus[i])));
  EXPECT_NEAR(tau.at<float>(0, 4), std::log(6000.0), 1e-5);
  EXPECT_TRUE(std::isnan(tau.at<float>(0, 5)));
  // Below the background (sensor noise) tau goes negative, as a linear signal would.
  cv::Mat dark(1, 1, CV_32F, cv::Scalar(170.0f));
  EXPECT_NEAR(optical_depth_image(dark, 200.0, 3200.0).at<float>(0, 0), -std::log(1.01), 1e-6);
  // A back-lit shadowgraph: opaque below the background, the same law.
  cv::Mat shadow(1, 1, CV_32F,
                 cv::Scalar(static_cast<float>(3000.0 - 2800.0 * (1.0 - std::exp(-1.0)))));
  EXPECT_NEAR(optical_depth_image(shadow, 3000.0, 200.0).at<float>(0, 0), 1.0, 1e-5);
  EXPECT_THROW(optical_depth_image(grey, 200.0, 200.0), std::invalid_argument);
}

TEST(PixelIntegratedGaussian, SumsToOneCentredOnTheSpot) {
  std::vector<double> w;
  pixel_integrated_gaussian(10.3, 1.5, 0, 21, w);
  double sum = 0.0, mean = 0.0, var = 0.0;
  for (int i = 0; i < 21; ++i) sum += w[i], mean += i * w[i];
  for (int i = 0; i < 21; ++i) var += (i - mean) * (i - mean) * w[i];
  EXPECT_NEAR(sum, 1.0, 1e-12);
  EXPECT_NEAR(mean, 10.3, 1e-9);
  EXPECT_NEAR(var, 1.5 * 1.5 + 1.0 / 12.0, 1e-3);  // the Gaussian's plus a pixel's (Sheppard)
  // sigma = 0: a point, all in the pixel that holds it (pixel i covers [i - 0.5, i + 0.5)).
  pixel_integrated_gaussian(4.49, 0.0, 2, 5, w);
  EXPECT_EQ(w, (std::vector<double>{0.0, 0.0, 1.0, 0.0, 0.0}));
  pixel_integrated_gaussian(4.5, 0.0, 2, 5, w);
  EXPECT_EQ(w, (std::vector<double>{0.0, 0.0, 0.0, 1.0, 0.0}));
}
