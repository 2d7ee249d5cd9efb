// Spectrum stage: exact answers on tiny inputs.
#include "ejecta/stages/spectrum.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <thread>

using namespace ejecta;

namespace {
std::vector<double> cosine(int n, int cycles, double amplitude, double phase = 0.3, double offset = 0.0) {
  std::vector<double> x(n);
  for (int j = 0; j < n; ++j) x[j] = offset + amplitude * std::cos(2 * M_PI * cycles * j / n + phase);
  return x;
}
}  // namespace

TEST(PowerSpectrum, PureCosineLandsInItsBin) {
  const int n = 128;
  auto p = power_spectrum(cosine(n, 7, 2.0));
  ASSERT_EQ(p.size(), 65u);
  // |F_7| = N A / 2 for a cosine of amplitude A.
  EXPECT_NEAR(p[7], std::pow(n * 2.0 / 2.0, 2), 1e-8 * p[7]);
  for (int i = 0; i <= n / 2; ++i)
    if (i != 7) {
      EXPECT_LT(p[i], 1e-18 * p[7]) << "bin " << i;
    }
}

TEST(PowerSpectrum, ParsevalHolds) {
  std::mt19937 rng(3);
  std::normal_distribution<double> g;
  std::vector<double> x(100);
  double energy = 0;
  for (auto& v : x) { v = g(rng); energy += v * v; }
  auto p = power_spectrum(x);
  double sum = p[0] + p[50];
  for (int i = 1; i < 50; ++i) sum += 2 * p[i];
  EXPECT_NEAR(sum / 100.0, energy, 1e-9 * energy);
}

TEST(PowerSpectrum, DetrendRemovesARampAndKeepsACosine) {
  const int n = 64;
  auto x = cosine(n, 5, 1.0, 0.0, 10.0);
  for (int j = 0; j < n; ++j) x[j] += 0.5 * j;
  SpectrumOptions o;
  o.detrend = true;
  auto p = power_spectrum(x, o);
  EXPECT_LT(p[0], 1e-18);
  // The ramp's residual leakage is small against the cosine's bin (N/2)^2 = 1024.
  EXPECT_NEAR(p[5], 1024.0, 30.0);
}

TEST(PowerSpectrum, HannTaperKeepsWhiteNoiseLevel) {
  std::mt19937 rng(5);
  std::normal_distribution<double> g;
  double plain = 0, tapered = 0;
  SpectrumOptions hann;
  hann.taper = Taper::Hann;
  for (int rep = 0; rep < 200; ++rep) {
    std::vector<double> x(128);
    for (auto& v : x) v = g(rng);
    auto a = power_spectrum(x), b = power_spectrum(x, hann);
    for (int i = 10; i < 60; ++i) { plain += a[i]; tapered += b[i]; }
  }
  EXPECT_NEAR(tapered / plain, 1.0, 0.05);
}

TEST(PowerSpectrum, ConcurrentCallsMatchSerial) {
  std::vector<std::vector<double>> inputs;
  for (int n : {64, 128, 96, 256, 128, 64}) inputs.push_back(cosine(n, 3, 1.0, 0.1 * n));
  std::vector<std::vector<double>> serial, parallel(inputs.size());
  for (auto& x : inputs) serial.push_back(power_spectrum(x));
  std::vector<std::thread> threads;
  for (std::size_t i = 0; i < inputs.size(); ++i)
    threads.emplace_back([&, i] { for (int r = 0; r < 50; ++r) parallel[i] = power_spectrum(inputs[i]); });
  for (auto& t : threads) t.join();
  EXPECT_EQ(serial, parallel);
}

TEST(SpectrumAverager, AveragesIndexByIndexAndPeriods) {
  SpectrumAverager avg;
  avg.add(std::vector<double>{1, 2, 3}, 10.0);
  avg.add(std::vector<double>{3, 4, 5}, 12.0);
  EXPECT_EQ(avg.count(), 2);
  EXPECT_EQ(avg.mean_power(), (std::vector<double>{2, 3, 4}));
  EXPECT_DOUBLE_EQ(avg.mean_period(), 11.0);
  EXPECT_THROW(avg.add(std::vector<double>{1, 2}, 1.0), std::invalid_argument);
  auto ns = subtract_noise(avg.mean_power(), avg.mean_period(), Band{1, 2});
  EXPECT_DOUBLE_EQ(ns.k[2], 2.0 / 11.0);
}

TEST(SubtractNoise, MeanAndSigmaOverTheBandClipped) {
  std::vector<double> p{100, 50, 10, 2, 4, 6};
  auto ns = subtract_noise(p, 5.0, Band{3, 9});  // clipped to 3..5
  EXPECT_DOUBLE_EQ(ns.noise_level, 4.0);
  EXPECT_DOUBLE_EQ(ns.noise_sigma, 2.0);
  EXPECT_DOUBLE_EQ(ns.power[1], 46.0);
  EXPECT_DOUBLE_EQ(ns.power[3], -2.0);
  auto none = subtract_noise(p, 5.0, Band{7, 9});
  EXPECT_DOUBLE_EQ(none.noise_level, 0.0);
  EXPECT_DOUBLE_EQ(none.power[0], 100.0);
}

TEST(FitBandSignificant, FiveSigmaRule) {
  NoiseSubtracted ns;
  ns.power = {0, 1, 1, 1, 1};
  ns.noise_sigma = 0.4;  // 5 * 0.4 * sqrt(4) = 4: a sum of 4 is just significant
  EXPECT_TRUE(fit_band_significant(ns, Band{1, 4}));
  ns.noise_sigma = 0.41;
  EXPECT_FALSE(fit_band_significant(ns, Band{1, 4}));
  ns.power = {0, -1, -1, -1, -1};
  ns.noise_sigma = 0.0;
  EXPECT_FALSE(fit_band_significant(ns, Band{1, 4}));
}

TEST(BandData, ClipsToTheSpectrum) {
  std::vector<double> k{0, 1, 2, 3}, p{9, 8, 7, 6};
  auto b = band_data(k, p, Band{2, 10});
  EXPECT_EQ(b.k, (std::vector<double>{2, 3}));
  EXPECT_EQ(b.power, (std::vector<double>{7, 6}));
}
