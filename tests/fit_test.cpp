// Fit stage: exact recovery, honest errors, and a status for every hard case.
#include "ejecta/stages/fit.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <iostream>
#include <random>
#include <vector>

#include "binomial_support.hpp"
#include "ejecta/core/stats.hpp"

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
    ASSERT_TRUE(f.ok()) << to_string(f.status);
    EXPECT_LT(f.lambda, 1e-4);  // far below any sample spacing: "unresolved"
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

// ---- Whittle likelihood (fit.hpp) ----
namespace {
// The particle band: n = 10..80 of 512 boxes, k_n = n / 2 pi rad^-1; Poisson floor N = 2000
// grains; a pattern of theta_c = 0.08 rad (B = 0.0064 rad^2) at A = 3 N (S falls from 4 N to
// 2.0 N over the band).
struct Spectrum {
  std::vector<double> k, s, noise;
};
Spectrum particle_spectrum(double A = 6000.0, double B = 0.0064, double N = 2000.0) {
  Spectrum sp;
  for (int n = 10; n <= 80; ++n) {
    const double k = n / (2.0 * M_PI);
    sp.k.push_back(k);
    sp.noise.push_back(N);
    sp.s.push_back(N + A * std::exp(-B * k * k));
  }
  return sp;
}
// A mean of nu independent periodograms of S: S chi^2_{2 nu} / (2 nu) = S Gamma(nu, 1 / nu).
std::vector<double> draw(const std::vector<double>& s, double nu, std::mt19937& rng) {
  std::gamma_distribution<double> g(nu, 1.0 / nu);
  std::vector<double> p(s.size());
  for (std::size_t i = 0; i < s.size(); ++i) p[i] = s[i] * g(rng);
  return p;
}
struct Scatter {
  double mean = 0.0, sd = 0.0, median_sigma = 0.0;
  int ok = 0;
};
Scatter scatter(std::vector<double> b, std::vector<double> sigma) {
  Scatter sc;
  sc.ok = static_cast<int>(b.size());
  for (double v : b) sc.mean += v / b.size();
  for (double v : b) sc.sd += (v - sc.mean) * (v - sc.mean);
  sc.sd = std::sqrt(sc.sd / (b.size() - 1));
  sc.median_sigma = upper_median(sigma);
  return sc;
}
}  // namespace

TEST(FitWhittle, RecoversAnExactSpectrumWithItsNoise) {
  const Spectrum sp = particle_spectrum();
  const GaussianFit f = fit_gaussian_whittle(sp.k, sp.s, sp.noise, 1.0);
  ASSERT_TRUE(f.ok()) << f.message;
  EXPECT_NEAR(f.B, 0.0064, 1e-7 * 0.0064);
  EXPECT_NEAR(f.A, 6000.0, 1e-7 * 6000.0);
  EXPECT_NEAR(f.lambda, 0.08, 1e-7);
  EXPECT_NEAR(f.residual_variance, 0.0, 1e-12);  // deviance 0 at P = S
  ASSERT_TRUE(f.likelihood_ratio.has_value());
  EXPECT_GT(*f.likelihood_ratio, 0.0);
  // nu does not move the estimate; it scales the errors by 1 / sqrt(nu) and LR by nu.
  const GaussianFit f4 = fit_gaussian_whittle(sp.k, sp.s, sp.noise, 4.0);
  ASSERT_TRUE(f4.ok());
  EXPECT_NEAR(f4.B, f.B, 1e-7 * f.B);
  EXPECT_NEAR(f4.sigma_B, 0.5 * f.sigma_B, 1e-6 * f.sigma_B);
  EXPECT_NEAR(*f4.likelihood_ratio, 4.0 * *f.likelihood_ratio, 1e-6 * *f.likelihood_ratio);
  EXPECT_NEAR(f4.averages, 4.0, 1e-12);
}

// The test: periodograms drawn from a known S_n (exponential, nu = 1, and chi^2 with
// 2 nu = 10 dof), 400 seeds each, for the pattern above (A = 3 N) and a stronger one (A = 10 N).
// The Whittle B is unbiased to the resolution of 400 seeds: its mean within 3 standard errors of
// the mean of the truth (measured: +6.0 % = 1.9 SE for A = 3 N at nu = 1, where one realization
// fixes B to only 64 % and the MLE's small-sample bias of order (sigma_B / B)^2 shows; +2.5 %,
// +0.2 %, +0.6 % elsewhere). Its inverse-Fisher sigma_B matches the scatter over seeds within 20 %
// in every case (measured 0.97-0.99). The least-squares fit of P - N (the existing method)
// scatters more at nu = 1: 1.23x (A = 10 N) and 1.87x (A = 3 N) Whittle's, asserted > 1.1x and,
// for the weak pattern, > 1.5x with an error bar understating its own scatter (median sigma_B /
// scatter 0.60, asserted < 0.8); at nu = 5 the harmonics are nearly Gaussian and the two are
// close (1.08-1.12x, printed).
TEST(FitWhittle, UnbiasedWithHonestErrorsOnExponentialPeriodograms) {
  const double B = 0.0064;
  for (double A : {6000.0, 20000.0}) {
    const Spectrum sp = particle_spectrum(A, B);
    for (double nu : {1.0, 5.0}) {
      std::vector<double> bw, sw, bl, sl;
      for (int seed = 1; seed <= 400; ++seed) {
        std::mt19937 rng(seed);
        const std::vector<double> p = draw(sp.s, nu, rng);
        const GaussianFit w = fit_gaussian_whittle(sp.k, p, sp.noise, nu);
        ASSERT_TRUE(w.ok()) << "nu " << nu << " seed " << seed << ": " << w.message;
        bw.push_back(w.B);
        sw.push_back(w.sigma_B);
        std::vector<double> sub(p);
        for (std::size_t i = 0; i < sub.size(); ++i) sub[i] -= sp.noise[i];
        const GaussianFit l = fit_gaussian(sp.k, sub);
        if (l.ok()) {
          bl.push_back(l.B);
          sl.push_back(l.sigma_B);
        }
      }
      const Scatter w = scatter(bw, sw), l = scatter(bl, sl);
      std::cout << "A/N " << A / 2000.0 << ", nu " << nu << ": Whittle B mean " << w.mean / B
                << " x truth, scatter " << w.sd / B << " x B, median sigma_B / scatter "
                << w.median_sigma / w.sd << "; least squares (" << l.ok << " of 400 ok) mean "
                << l.mean / B << ", scatter " << l.sd / B << " x B = " << l.sd / w.sd
                << " x Whittle's, median sigma_B / scatter " << l.median_sigma / l.sd << "\n";
      EXPECT_NEAR(w.mean, B, 3.0 * w.sd / std::sqrt(400.0)) << "A " << A << " nu " << nu;
      EXPECT_NEAR(w.median_sigma / w.sd, 1.0, 0.2) << "A " << A << " nu " << nu;
      if (nu == 1.0) {
        EXPECT_GT(l.sd, 1.1 * w.sd) << "A " << A;
        if (A < 10000.0) {
          EXPECT_GT(l.sd, 1.5 * w.sd);
          EXPECT_LT(l.median_sigma / l.sd, 0.8);
        }
      }
    }
  }
}

// Significance: under S = N (no pattern) sqrt(LR) stays below 5 in all of 400 seeds and reaches 3
// in at most 3 % (a one-sided 3 sigma is 0.13 %; B free, undefined under S = N, raises it); the
// weak pattern above (A = 3 N, one realization) reaches 5 in at least 98 % of the seeds.
TEST(FitWhittle, LikelihoodRatioSeparatesPatternFromNoise) {
  const Spectrum flat = particle_spectrum(0.0), pattern = particle_spectrum();
  int false_ok = 0, beyond_3 = 0, missed = 0;
  for (int seed = 1; seed <= 400; ++seed) {
    std::mt19937 rng(seed);
    const std::vector<double> p0 = draw(flat.s, 1.0, rng), p1 = draw(pattern.s, 1.0, rng);
    const GaussianFit f0 = fit_gaussian_whittle(flat.k, p0, flat.noise, 1.0);
    // Pure noise: the fit converges (A near 0: maybe no error bar) or has too few points.
    if (f0.likelihood_ratio) {
      EXPECT_TRUE(std::isfinite(*f0.likelihood_ratio) && *f0.likelihood_ratio >= 0.0);
      false_ok += std::sqrt(*f0.likelihood_ratio) >= 5.0;
      beyond_3 += std::sqrt(*f0.likelihood_ratio) >= 3.0;
    } else {
      EXPECT_EQ(f0.status, FitStatus::TooFewPoints) << f0.message;
    }
    EXPECT_TRUE(std::isfinite(f0.A) && std::isfinite(f0.B) && std::isfinite(f0.sigma_B));
    const GaussianFit f1 = fit_gaussian_whittle(pattern.k, p1, pattern.noise, 1.0);
    ASSERT_TRUE(f1.likelihood_ratio.has_value());
    missed += std::sqrt(*f1.likelihood_ratio) < 5.0;
  }
  std::cout << "no pattern: sqrt(LR) >= 3 in " << beyond_3 << ", >= 5 in " << false_ok
            << " of 400; pattern: < 5 in " << missed << "\n";
  EXPECT_EQ(false_ok, 0);
  EXPECT_LE(beyond_3, 12);
  EXPECT_LE(missed, 8);
}

TEST(FitWhittle, EffectiveAveragesCountSharedFramesOnce) {
  const Spectrum sp = particle_spectrum();
  std::mt19937 rng(7);
  std::vector<std::vector<double>> same(5, draw(sp.s, 1.0, rng)), independent;
  for (int f = 0; f < 5; ++f) independent.push_back(draw(sp.s, 1.0, rng));
  EXPECT_NEAR(effective_averages(same, sp.s), 1.0, 1e-12);
  const double nu = effective_averages(independent, sp.s);
  EXPECT_GT(nu, 3.5);  // 5 in expectation; 71 harmonics estimate rho to about +-0.05
  EXPECT_LE(nu, 5.0);
  // Half shared: each frame the mean of a common and an own exponential draw (rho = 1/2):
  // nu = 5 / (1 + 4 / 2) = 5 / 3.
  std::vector<double> common = draw(sp.s, 1.0, rng);
  std::vector<std::vector<double>> half;
  for (int f = 0; f < 5; ++f) {
    std::vector<double> own = draw(sp.s, 1.0, rng), p(own.size());
    for (std::size_t i = 0; i < p.size(); ++i) p[i] = 0.5 * (own[i] + common[i]);
    half.push_back(p);
  }
  // Such a mean has variance S^2 / 2: normalised fluctuations correlate by (1/4) / (1/2) = 1/2.
  EXPECT_NEAR(effective_averages(half, sp.s), 5.0 / 3.0, 0.4);
  EXPECT_EQ(effective_averages(std::vector<std::vector<double>>(1, sp.s), sp.s), 1.0);
  EXPECT_EQ(effective_averages({}, sp.s), 1.0);
}

TEST(FitWhittle, BadInputIsAStatusNeverNaN) {
  const Spectrum sp = particle_spectrum();
  std::vector<double> p = sp.s;
  p[3] = NAN;
  EXPECT_EQ(fit_gaussian_whittle(sp.k, p, sp.noise, 1.0).status, FitStatus::NotFinite);
  p[3] = -1.0;
  EXPECT_EQ(fit_gaussian_whittle(sp.k, p, sp.noise, 1.0).status, FitStatus::BadInput);
  EXPECT_EQ(fit_gaussian_whittle(sp.k, sp.s, sp.noise, 0.0).status, FitStatus::BadInput);
  EXPECT_EQ(fit_gaussian_whittle(sp.k, sp.s, sp.noise, NAN).status, FitStatus::NotFinite);
  std::vector<double> neg_noise = sp.noise;
  neg_noise[0] = -1.0;
  EXPECT_EQ(fit_gaussian_whittle(sp.k, sp.s, neg_noise, 1.0).status, FitStatus::BadInput);
  // Power exactly at the noise: nothing above it.
  EXPECT_EQ(fit_gaussian_whittle(sp.k, sp.noise, sp.noise, 1.0).status, FitStatus::TooFewPoints);
  // Zero power with zero noise has no likelihood maximum.
  std::vector<double> zero(sp.k.size(), 0.0), p0 = sp.s;
  p0[5] = 0.0;
  EXPECT_EQ(fit_gaussian_whittle(sp.k, p0, zero, 1.0).status, FitStatus::BadInput);
  // A zero harmonic above positive noise is allowed (the P = 0 residual).
  const GaussianFit z = fit_gaussian_whittle(sp.k, p0, sp.noise, 1.0);
  EXPECT_TRUE(z.ok()) << z.message;
  EXPECT_TRUE(std::isfinite(z.B) && std::isfinite(z.sigma_B));
  // Without noise there is no test against it.
  const GaussianFit nn = fit_gaussian_whittle(sp.k, sp.s, zero, 1.0);
  EXPECT_TRUE(nn.ok()) << nn.message;
  EXPECT_FALSE(nn.likelihood_ratio.has_value());
}

TEST(FitWhittle, FitGaussianWithWhittleIsTheNoiseFreeLikelihood) {
  auto d = gaussian(3.7e5, 92.16);
  GaussianFitOptions o;
  o.method = FitMethod::Whittle;
  const GaussianFit f = fit_gaussian(d.k, d.p, o);
  ASSERT_TRUE(f.ok()) << f.message;
  EXPECT_NEAR(f.B, 92.16, 1e-7 * 92.16);
  EXPECT_EQ(std::string(to_string(FitStatus::BadInput)), "bad_input");
}

TEST(FitWhittle, ScaleOfPowerDoesNotMatter) {
  const Spectrum sp = particle_spectrum();
  std::mt19937 rng(3);
  const std::vector<double> p = draw(sp.s, 1.0, rng);
  const GaussianFit ref = fit_gaussian_whittle(sp.k, p, sp.noise, 1.0);
  ASSERT_TRUE(ref.ok());
  for (double scale : {1e-200, 1e200}) {
    std::vector<double> ps(p), ns(sp.noise);
    for (auto& v : ps) v *= scale;
    for (auto& v : ns) v *= scale;
    const GaussianFit f = fit_gaussian_whittle(sp.k, ps, ns, 1.0);
    ASSERT_TRUE(f.ok()) << scale;
    EXPECT_NEAR(f.B, ref.B, 1e-8 * ref.B) << scale;
    EXPECT_NEAR(f.sigma_B, ref.sigma_B, 1e-8 * ref.sigma_B) << scale;
    EXPECT_NEAR(*f.likelihood_ratio, *ref.likelihood_ratio, 1e-8 * *ref.likelihood_ratio);
  }
}

// pattern_averages: the mean of F frames P_i = |s + w_i|^2 sharing one pattern draw s (variance G)
// with independent noise w_i (variance N) scatters like a Gamma of nu = (G + N)^2 / Var, Var =
// G^2 + (2 G N + N^2) / F; checked against 20000 such draws (nu within 5 %) and at its limits.
TEST(FitWhittle, PatternAveragesOfFramesSharingOnePattern) {
  const double f = 5.0;
  const std::vector<double> g{0.0, 1.0, 3.0, 10.0}, n{1.0, 1.0, 1.0, 0.0};
  const std::vector<double> nu = pattern_averages(g, n, f);
  ASSERT_EQ(nu.size(), 4u);
  EXPECT_NEAR(nu[0], 5.0, 1e-12);                      // noise only: F_N
  EXPECT_NEAR(nu[1], 4.0 / (1.0 + 3.0 / 5.0), 1e-12);  // G = N: 2.5
  EXPECT_NEAR(nu[3], 1.0, 1e-12);                      // pattern only: one realization
  std::mt19937 rng(17);
  std::normal_distribution<double> z(0.0, std::sqrt(0.5));  // complex: var 1 in all
  double sum = 0.0, sq = 0.0;
  const int draws = 20000;
  for (int d = 0; d < draws; ++d) {
    const double sr = std::sqrt(3.0) * z(rng), si = std::sqrt(3.0) * z(rng);
    double mean = 0.0;
    for (int i = 0; i < 5; ++i) {
      const double re = sr + z(rng), im = si + z(rng);
      mean += (re * re + im * im) / 5.0;
    }
    sum += mean;
    sq += mean * mean;
  }
  const double m = sum / draws, var = sq / draws - m * m;
  EXPECT_NEAR(m, 4.0, 0.1);
  EXPECT_NEAR(m * m / var, nu[2], 0.05 * nu[2]);
  // Guards: negative inputs count as 0, F_N below 1 as 1, nothing is NaN.
  const std::vector<double> bad =
      pattern_averages(std::vector<double>{-1.0, 0.0}, std::vector<double>{0.0, 0.0}, 0.2);
  for (double v : bad) EXPECT_EQ(v, 1.0);
}

// ---- The weighted fit (fit.hpp, fit_gaussian_weighted) ----
namespace {
// A straight line's harmonics: n = 10..64 of 128 samples over L = 110 mm, k_n = n / L; the noise
// flat at N = 1; a pattern of lambda_c = 5.9 mm (B = 35 mm^2) at A = 3 N, gone (< 0.003 N) above
// n = 48, so n = 49..64 hold the noise alone, as the noise band does.
Spectrum line_spectrum(double A = 3.0, double B = 35.0) {
  Spectrum sp;
  for (int n = 10; n <= 64; ++n) {
    const double k = n / 110.0;
    sp.k.push_back(k);
    sp.noise.push_back(1.0);
    sp.s.push_back(1.0 + A * std::exp(-B * k * k));
  }
  return sp;
}
}  // namespace

TEST(FitWeighted, RecoversAnExactSpectrumAndItsNoiseLevel) {
  const Spectrum sp = line_spectrum();
  GaussianFitOptions o;
  o.fit_noise_level = true;
  std::vector<double> low(sp.noise);  // the noise given 20 % low: its level is fitted
  for (double& v : low) v *= 0.8;
  const GaussianFit f = fit_gaussian_weighted(sp.k, sp.s, low, o);
  ASSERT_TRUE(f.ok()) << f.message;
  EXPECT_NEAR(f.B, 35.0, 1e-6 * 35.0);
  EXPECT_NEAR(f.A, 3.0, 1e-6 * 3.0);
  EXPECT_NEAR(f.noise_scale, 1.25, 1e-6);
  EXPECT_NEAR(f.residual_variance, 0.0, 1e-12);
  // The noise known: its level stays.
  const GaussianFit known = fit_gaussian_weighted(sp.k, sp.s, sp.noise);
  ASSERT_TRUE(known.ok()) << known.message;
  EXPECT_NEAR(known.B, 35.0, 1e-6 * 35.0);
  EXPECT_EQ(known.noise_scale, 1.0);
}

TEST(FitWeighted, IsTheWhittleEstimateWhenTheNoiseIsKnown) {
  // Its fixed point solves the Whittle score at nu = 1 (fit.hpp): the Whittle likelihood's
  // maximum. From several starts it finds that maximum at least as well as the Whittle fit (the
  // likelihood of one realisation can have a narrow and a wide maximum), and where both find the
  // same one, the same B.
  const Spectrum sp = line_spectrum();
  auto deviance = [&](const std::vector<double>& p, const GaussianFit& f) {
    double d = 0.0;
    for (std::size_t i = 0; i < p.size(); ++i) {
      const double x = p[i] / (sp.noise[i] + f.A * std::exp(-f.B * sp.k[i] * sp.k[i]));
      d += 2.0 * (x - 1.0 - std::log(x));
    }
    return d;
  };
  int same = 0;
  for (int seed = 1; seed <= 40; ++seed) {
    std::mt19937 rng(seed);
    const std::vector<double> p = draw(sp.s, 1.0, rng);
    const GaussianFit w = fit_gaussian_whittle(sp.k, p, sp.noise, 1.0);
    const GaussianFit f = fit_gaussian_weighted(sp.k, p, sp.noise);
    ASSERT_TRUE(f.ok()) << seed << ": " << f.message;
    if (!w.ok()) continue;
    EXPECT_LE(deviance(p, f), deviance(p, w) + 1e-6) << seed;
    same += std::abs(f.B - w.B) <= 1e-5 * w.B;
  }
  EXPECT_GE(same, 30);
}

// A window's spectrum as the analysis sees it: F frames of one realisation of the pattern (a
// complex Gaussian of variance G_n, the same in every frame) plus independent noise (variance
// N_n per frame), P_n the mean of |s + w_f|^2 over the frames.
std::vector<double> draw_frames(const Spectrum& sp, int frames, std::mt19937& rng) {
  std::normal_distribution<double> z(0.0, std::sqrt(0.5));
  std::vector<double> p(sp.s.size(), 0.0);
  for (std::size_t i = 0; i < p.size(); ++i) {
    const double g = std::sqrt(sp.s[i] - sp.noise[i]), w = std::sqrt(sp.noise[i]);
    const double sr = g * z(rng), si = g * z(rng);
    for (int f = 0; f < frames; ++f) {
      const double re = sr + w * z(rng), im = si + w * z(rng);
      p[i] += (re * re + im * im) / frames;
    }
  }
  return p;
}

// Windows of 1 and 5 frames (draw_frames), 400 seeds, the noise level fitted with the pattern (at
// most 1 % refused as rank deficient). With ~15 harmonics holding the pattern, B's distribution
// has a long tail (a realisation's pattern can look much narrower; the mean is 3.3 x the truth
// in one frame), so its bias is judged as the analysis' is (docs/validation.md): the median
// within half the median error. B +- sigma_B holds the truth as often as a standard deviation
// should: the count within the 99.9 % binomial interval of p = 0.683; the noise's dispersion finds
// the frames (median 1 / F within 20 %). The paper's least squares of P - N, the noise known,
// covers less than that interval's lower end.
TEST(FitWeighted, HonestErrorsOnExponentialPeriodogramsWithTheNoiseLevelFitted) {
  using ejecta::test::binomial_interval;
  const double B = 35.0;
  const Spectrum sp = line_spectrum();
  GaussianFitOptions o;
  o.fit_noise_level = true;
  for (int nu : {1, 5}) {
    std::vector<double> b, sigma, phi;
    int within = 0, ls_ok = 0, ls_within = 0, refused = 0;
    for (int seed = 1; seed <= 400; ++seed) {
      std::mt19937 rng(1000 + seed);
      const std::vector<double> p = draw_frames(sp, nu, rng);
      const GaussianFit f = fit_gaussian_weighted(sp.k, p, sp.noise, o);
      if (!f.ok()) {
        // A realisation whose pattern the noise level absorbs: no error bar, said so.
        EXPECT_EQ(f.status, FitStatus::RankDeficient) << f.message;
        ++refused;
        continue;
      }
      b.push_back(f.B);
      sigma.push_back(f.sigma_B);
      phi.push_back(f.residual_variance);
      within += std::abs(f.B - B) <= f.sigma_B;
      std::vector<double> sub(p);
      for (std::size_t i = 0; i < sub.size(); ++i) sub[i] -= sp.noise[i];
      const GaussianFit l = fit_gaussian(sp.k, sub);
      if (l.ok()) {
        ++ls_ok;
        ls_within += std::abs(l.B - B) <= l.sigma_B;
      }
    }
    const Scatter sc = scatter(b, sigma);
    std::sort(phi.begin(), phi.end());
    std::cout << "nu " << nu << ": weighted B mean " << sc.mean / B << " x truth, scatter "
              << sc.sd / B << " x B, median sigma_B / scatter " << sc.median_sigma / sc.sd
              << ", within 1 sigma " << within << " of " << b.size() << " (" << refused
              << " refused), median dispersion " << phi[phi.size() / 2]
              << "; least squares within 1 sigma " << ls_within << " of " << ls_ok << "\n";
    EXPECT_LE(refused, 4) << "nu " << nu;
    const int fitted = static_cast<int>(b.size());
    std::vector<double> sorted_b(b), sorted_sigma(sigma);
    std::sort(sorted_b.begin(), sorted_b.end());
    std::sort(sorted_sigma.begin(), sorted_sigma.end());
    const double median_b = sorted_b[fitted / 2], median_sigma = sorted_sigma[fitted / 2];
    std::cout << "  median B " << median_b / B << " x truth, median sigma_B " << median_sigma / B
              << " x B\n";
    EXPECT_LT(std::abs(median_b - B), 0.5 * median_sigma) << "nu " << nu;
    const auto one = binomial_interval(fitted, ejecta::test::kOneSigma, 1e-3);
    EXPECT_GE(within, one.first) << "nu " << nu;
    EXPECT_LE(within, one.second) << "nu " << nu;
    EXPECT_NEAR(phi[phi.size() / 2] * nu, 1.0, 0.2) << "nu " << nu;
    ASSERT_GT(ls_ok, 300);
    EXPECT_LT(ls_within, binomial_interval(ls_ok, ejecta::test::kOneSigma, 1e-3).first);
  }
}

TEST(FitWeighted, BadInputIsAStatusNeverNaN) {
  const Spectrum sp = line_spectrum();
  std::vector<double> n(sp.noise);
  n[2] = -1.0;
  EXPECT_EQ(fit_gaussian_weighted(sp.k, sp.s, n).status, FitStatus::BadInput);
  n[2] = NAN;
  EXPECT_EQ(fit_gaussian_weighted(sp.k, sp.s, n).status, FitStatus::NotFinite);
  std::vector<double> p(sp.s);
  p[4] = NAN;
  EXPECT_EQ(fit_gaussian_weighted(sp.k, p, sp.noise).status, FitStatus::NotFinite);
  // fit_gaussian with the weighted method takes P as signal alone, like the Whittle's.
  GaussianFitOptions o;
  o.method = FitMethod::Weighted;
  auto d = gaussian(3.7e5, 92.16);
  const GaussianFit f = fit_gaussian(d.k, d.p, o);
  ASSERT_TRUE(f.ok()) << f.message;
  EXPECT_NEAR(f.B, 92.16, 1e-6 * 92.16);
}
