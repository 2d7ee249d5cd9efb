// Fit stage: exact recovery, honest errors, and a status for every hard case.
#include "ejecta/fit.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

using namespace ejecta;

namespace {
// The paper's band: n = 10..48 of a 128-sample line of L = 163 mm; lambda_c = 9.6 mm.
struct Data {
  std::vector<double> k, p;
};
Data gaussian(double A, double B, double L = 163.0, int lo = 10, int hi = 48) {
  Data d;
  for (int n = lo; n <= hi; ++n) {
    double k = n / L;
    d.k.push_back(k);
    d.p.push_back(A * std::exp(-B * k * k));
  }
  return d;
}
}  // namespace

TEST(FitGaussian, RecoversExactDataTo1e8) {
  for (double B : {92.16, 10.0, 400.0}) {
    auto d = gaussian(3.7e5, B);
    auto f = fit_gaussian(d.k, d.p);
    ASSERT_TRUE(f.ok()) << f.message;
    EXPECT_NEAR(f.B, B, 1e-8 * B);
    EXPECT_NEAR(f.A, 3.7e5, 1e-8 * 3.7e5);
    EXPECT_NEAR(f.lambda, std::sqrt(B), 1e-8 * std::sqrt(B));
    EXPECT_LT(f.sigma_B, 1e-6 * B);
  }
}

TEST(FitGaussian, LogLinearAndRobustAlsoExactOnExactData) {
  auto d = gaussian(5.0, 92.16);
  for (auto m : {FitMethod::LogLinear, FitMethod::Robust}) {
    GaussianFitOptions o;
    o.method = m;
    auto f = fit_gaussian(d.k, d.p, o);
    ASSERT_TRUE(f.ok()) << f.message;
    EXPECT_NEAR(f.B, 92.16, 1e-8 * 92.16);
  }
}

// Synthetic data: A = 1, B = 92.16 mm^2, additive Gaussian noise of sigma 0.03, seeds 1..400.
// An honest error bar makes the pull (B - B_true) / sigma_B standard normal.
TEST(FitGaussian, ErrorBarsAreHonestOverManySeeds) {
  const double B = 92.16, noise = 0.03;
  auto clean = gaussian(1.0, B);
  std::vector<double> pulls;
  for (int seed = 1; seed <= 400; ++seed) {
    std::mt19937 rng(seed);
    std::normal_distribution<double> g(0.0, noise);
    auto p = clean.p;
    for (auto& v : p) v += g(rng);
    auto f = fit_gaussian(clean.k, p);
    ASSERT_TRUE(f.ok()) << "seed " << seed << ": " << f.message;
    pulls.push_back((f.B - B) / f.sigma_B);
  }
  double mean = 0, var = 0;
  int inside = 0;
  for (double z : pulls) { mean += z; inside += std::abs(z) < 1.0; }
  mean /= pulls.size();
  for (double z : pulls) var += (z - mean) * (z - mean);
  const double sd = std::sqrt(var / (pulls.size() - 1));
  EXPECT_NEAR(mean, 0.0, 0.15);
  EXPECT_NEAR(sd, 1.0, 0.12);
  EXPECT_NEAR(inside / 400.0, 0.683, 0.06);
}

TEST(FitGaussian, NoisyDataWithinItsReportedError) {
  auto clean = gaussian(1.0, 92.16);
  std::mt19937 rng(11);
  std::normal_distribution<double> g(0.0, 0.02);
  auto p = clean.p;
  for (auto& v : p) v += g(rng);
  auto f = fit_gaussian(clean.k, p);
  ASSERT_TRUE(f.ok());
  EXPECT_LT(std::abs(f.B - 92.16), 3.0 * f.sigma_B);
  EXPECT_NEAR(f.sigma_lambda, f.sigma_B / (2 * f.lambda), 1e-15);
}

TEST(FitGaussian, ScaleOfPowerDoesNotMatter) {
  auto d = gaussian(1.0, 92.16);
  std::mt19937 rng(2);
  std::normal_distribution<double> g(0.0, 0.02);
  for (auto& v : d.p) v += g(rng);
  auto ref = fit_gaussian(d.k, d.p);
  ASSERT_TRUE(ref.ok());
  for (double scale : {1e-300, 1e-12, 1e12, 1e300}) {
    std::vector<double> p(d.p);
    for (auto& v : p) v *= scale;
    auto f = fit_gaussian(d.k, p);
    ASSERT_TRUE(f.ok()) << scale;
    EXPECT_NEAR(f.B, ref.B, 1e-9 * ref.B) << scale;
    EXPECT_NEAR(f.sigma_B, ref.sigma_B, 1e-9 * ref.sigma_B) << scale;
  }
}

TEST(FitGaussian, UnitsOfKOnlyRescaleB) {
  auto d = gaussian(1.0, 92.16);
  std::vector<double> k_m(d.k);
  for (auto& v : k_m) v *= 1000.0;  // mm^-1 -> m^-1: B in m^2
  auto f = fit_gaussian(k_m, d.p);
  ASSERT_TRUE(f.ok());
  EXPECT_NEAR(f.B, 92.16e-6, 1e-8 * 92.16e-6);
}

TEST(FitGaussian, AllZeroAndAllNonPositiveAreTooFewPoints) {
  std::vector<double> k{1, 2, 3, 4}, zero(4, 0.0), neg{-1, -2, 0, -0.5};
  EXPECT_EQ(fit_gaussian(k, zero).status, FitStatus::TooFewPoints);
  EXPECT_EQ(fit_gaussian(k, neg).status, FitStatus::TooFewPoints);
  std::vector<double> one{-1, 2, -1, -0.5};
  EXPECT_EQ(fit_gaussian(k, one).status, FitStatus::TooFewPoints);
  std::vector<double> k2{1, 2};
  EXPECT_EQ(fit_gaussian(k2, std::vector<double>{2, 1}).status, FitStatus::TooFewPoints);
}

TEST(FitGaussian, TwoPositivePointsGiveAFiniteAnswerOrAStatus) {
  std::vector<double> k{1, 2, 3, 4, 5}, p{1.0, 0.5, -0.1, 0.05, -0.02};
  p[3] = -0.05;
  auto f = fit_gaussian(k, p);
  EXPECT_TRUE(std::isfinite(f.B) && std::isfinite(f.sigma_B));
  if (f.ok()) {
    EXPECT_GT(f.B, 0.0);
  }
}

TEST(FitGaussian, RisingAndFlatSpectraPinBAtItsFloor) {
  std::vector<double> k, rising, flat;
  for (int n = 1; n <= 20; ++n) {
    k.push_back(n * 0.01);
    rising.push_back(1.0 + n);
    flat.push_back(2.0);
  }
  for (auto* p : {&rising, &flat}) {
    auto f = fit_gaussian(k, *p);
    EXPECT_TRUE(std::isfinite(f.B) && std::isfinite(f.lambda) && std::isfinite(f.sigma_B));
    if (f.ok()) {
      EXPECT_LT(f.lambda, 1e-4);  // far below any sample spacing: "unresolved"
    }
  }
}

TEST(FitGaussian, NonFiniteInputIsAStatus) {
  std::vector<double> k{1, 2, 3}, p{1, NAN, 0.5};
  EXPECT_EQ(fit_gaussian(k, p).status, FitStatus::NotFinite);
  std::vector<double> q{1, INFINITY, 0.5};
  EXPECT_EQ(fit_gaussian(k, q).status, FitStatus::NotFinite);
}

TEST(FitGaussian, NearSingularCovarianceIsRefused) {
  // Three wavenumbers equal to 1e-9 relative: B is not determined by the data.
  std::vector<double> k{1.0, 1.0 + 1e-9, 1.0 + 2e-9}, p{0.5, 0.5, 0.5};
  auto f = fit_gaussian(k, p);
  EXPECT_NE(f.status, FitStatus::Ok);
  EXPECT_TRUE(std::isfinite(f.B));
}
