// Power spectra with FFTW: one plan per size, made once under a lock, executed on per-thread
// buffers (FFTW's planner is not thread-safe; fftw_execute_dft_r2c on other arrays is).
#include "ejecta/stages/spectrum.hpp"

#include <fftw3.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <mutex>
#include <numeric>
#include <stdexcept>

namespace ejecta {
namespace {

std::mutex& planner_mutex() {
  static std::mutex m;
  return m;
}

// Plans live for the whole process (a handful of sizes is typical): the cache is never destroyed,
// so no thread can meet a destroyed plan during exit, and the plans stay reachable to the end.
fftw_plan plan_for_size(int n) {
  static auto* plans = new std::map<int, fftw_plan>;
  std::lock_guard<std::mutex> lock(planner_mutex());
  auto it = plans->find(n);
  if (it != plans->end()) return it->second;
  double* in = fftw_alloc_real(n);
  fftw_complex* out = fftw_alloc_complex(n / 2 + 1);
  fftw_plan plan = fftw_plan_dft_r2c_1d(n, in, out, FFTW_ESTIMATE);
  fftw_free(in);
  fftw_free(out);
  if (!plan) throw std::runtime_error("FFTW could not plan a transform of size " + std::to_string(n));
  plans->emplace(n, plan);
  return plan;
}

// SIMD-aligned buffers (fftw_alloc_*), so any plan of the same size may run on them.
struct ThreadBuffers {
  int n = 0;
  double* in = nullptr;
  fftw_complex* out = nullptr;
  void ensure(int size) {
    if (size == n) return;
    release();
    in = fftw_alloc_real(size);
    out = fftw_alloc_complex(size / 2 + 1);
    n = size;
  }
  void release() {
    if (in) fftw_free(in);
    if (out) fftw_free(out);
    in = nullptr;
    out = nullptr;
    n = 0;
  }
  ~ThreadBuffers() { release(); }
};

void remove_linear_trend(std::vector<double>& y) {
  const double n = static_cast<double>(y.size());
  const double mean_x = (n - 1.0) / 2.0;
  double mean_y = std::accumulate(y.begin(), y.end(), 0.0) / n;
  double sxy = 0.0, sxx = 0.0;
  for (std::size_t j = 0; j < y.size(); ++j) {
    double dx = static_cast<double>(j) - mean_x;
    sxy += dx * (y[j] - mean_y);
    sxx += dx * dx;
  }
  double slope = sxx > 0.0 ? sxy / sxx : 0.0;
  for (std::size_t j = 0; j < y.size(); ++j)
    y[j] -= mean_y + slope * (static_cast<double>(j) - mean_x);
}

}  // namespace

std::vector<double> power_spectrum(std::span<const double> samples, const SpectrumOptions& options) {
  const int n = static_cast<int>(samples.size());
  if (n < 2) throw std::invalid_argument("power_spectrum: need at least 2 samples");
  std::vector<double> x(samples.begin(), samples.end());
  if (options.detrend) remove_linear_trend(x);
  if (options.taper == Taper::Hann) {
    // Periodic Hann window, power rescaled by 1/mean(w^2) so white noise keeps its level.
    double w2 = 0.0;
    for (int j = 0; j < n; ++j) {
      double w = 0.5 * (1.0 - std::cos(2.0 * M_PI * j / n));
      x[j] *= w;
      w2 += w * w;
    }
    w2 /= n;
    for (auto& v : x) v /= std::sqrt(w2);
  }

  thread_local ThreadBuffers buffers;
  buffers.ensure(n);
  std::copy(x.begin(), x.end(), buffers.in);
  fftw_execute_dft_r2c(plan_for_size(n), buffers.in, buffers.out);
  std::vector<double> power(n / 2 + 1);
  for (int i = 0; i <= n / 2; ++i)
    power[i] = buffers.out[i][0] * buffers.out[i][0] + buffers.out[i][1] * buffers.out[i][1];
  return power;
}

void SpectrumAverager::add(std::span<const double> power, double period) {
  if (count_ == 0) {
    sum_.assign(power.begin(), power.end());
  } else {
    if (power.size() != sum_.size())
      throw std::invalid_argument("SpectrumAverager: spectra of different lengths in one window");
    for (std::size_t i = 0; i < power.size(); ++i) sum_[i] += power[i];
  }
  period_sum_ += period;
  ++count_;
}

std::vector<double> SpectrumAverager::mean_power() const {
  std::vector<double> mean(sum_);
  if (count_ > 0)
    for (auto& v : mean) v /= count_;
  return mean;
}

void SpectrumAverager::clear() {
  sum_.clear();
  period_sum_ = 0.0;
  count_ = 0;
}

NoiseSubtracted subtract_noise(std::span<const double> mean_power, double period, Band noise_band) {
  NoiseSubtracted out;
  out.period = period;
  const int m = static_cast<int>(mean_power.size());
  out.k.resize(m);
  for (int i = 0; i < m; ++i) out.k[i] = period > 0.0 ? i / period : 0.0;
  int lo = std::max(noise_band.lo, 0), hi = std::min(noise_band.hi, m - 1);
  int count = hi >= lo ? hi - lo + 1 : 0;
  if (count > 0) {
    double sum = 0.0;
    for (int i = lo; i <= hi; ++i) sum += mean_power[i];
    out.noise_level = sum / count;
    if (count > 1) {
      double ss = 0.0;
      for (int i = lo; i <= hi; ++i) ss += (mean_power[i] - out.noise_level) * (mean_power[i] - out.noise_level);
      out.noise_sigma = std::sqrt(ss / (count - 1));
    }
  }
  out.power.resize(m);
  for (int i = 0; i < m; ++i) out.power[i] = mean_power[i] - out.noise_level;
  return out;
}

bool fit_band_significant(const NoiseSubtracted& spectrum, Band fit_band, double n_sigma) {
  int lo = std::max(fit_band.lo, 0);
  int hi = std::min(fit_band.hi, static_cast<int>(spectrum.power.size()) - 1);
  if (hi < lo) return false;
  double sum = 0.0;
  for (int i = lo; i <= hi; ++i) sum += spectrum.power[i];
  const double n_fit = hi - lo + 1;
  return sum > 0.0 && sum >= n_sigma * spectrum.noise_sigma * std::sqrt(n_fit);
}

BandData band_data(std::span<const double> k, std::span<const double> power, Band band) {
  BandData out;
  const int m = static_cast<int>(std::min(k.size(), power.size()));
  int lo = std::max(band.lo, 0), hi = std::min(band.hi, m - 1);
  for (int i = lo; i <= hi; ++i) {
    out.k.push_back(k[i]);
    out.power.push_back(power[i]);
  }
  return out;
}

}  // namespace ejecta
