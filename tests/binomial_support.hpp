// Binomial limits for tests that count how often an error bar holds the truth.
#pragma once

#include <cmath>
#include <utility>

namespace ejecta::test {

// P(X <= k) for X ~ Binomial(n, p), summed in logs (n up to a few thousand).
inline double binomial_cdf(int k, int n, double p) {
  double sum = 0.0;
  for (int i = 0; i <= k; ++i)
    sum += std::exp(std::lgamma(n + 1.0) - std::lgamma(i + 1.0) - std::lgamma(n - i + 1.0) +
                    i * std::log(p) + (n - i) * std::log1p(-p));
  return sum;
}

// The central interval [lo, hi] that holds X ~ Binomial(n, p) with probability >= 1 - alpha.
inline std::pair<int, int> binomial_interval(int n, double p, double alpha) {
  int lo = 0, hi = n;
  while (lo < n && binomial_cdf(lo, n, p) <= alpha / 2.0) ++lo;
  while (hi > 0 && 1.0 - binomial_cdf(hi - 1, n, p) <= alpha / 2.0) --hi;
  return {lo, hi};
}

// The probabilities that a Gaussian lies within 1 and 2 standard deviations of its mean.
inline constexpr double kOneSigma = 0.682689492137086, kTwoSigma = 0.954499736103642;

}  // namespace ejecta::test
