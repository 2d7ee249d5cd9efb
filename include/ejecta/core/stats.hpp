// The median of a set of numbers, in the two conventions the project uses.
//
// median: the middle value; for an even count the mean of the two middle values. Used where the
// result is a reported number (a window's time, a timing, a ring's surface height).
// upper_median: the value at index n / 2 of the sorted values, so for an even count the larger
// of the two middle values; always one of the samples, found in linear time by partial ordering.
// Used for robust levels inside the measurement (a background, a blur width, a loss scale).
// Both return 0 for an empty set.
// quantile_of_sorted: the p-th quantile (0 <= p <= 1) of values sorted ascending, interpolated
// linearly between the order statistics at p (n - 1); 0 for an empty set.
#pragma once

#include <algorithm>
#include <cstddef>
#include <span>
#include <vector>

namespace ejecta {

inline double median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  const std::size_t h = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(h), v.end());
  if (v.size() % 2) return v[h];
  // The lower middle value is the largest of those before v[h].
  return 0.5 * (*std::max_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(h)) + v[h]);
}

// Reorders `v`.
inline double upper_median(std::span<double> v) {
  if (v.empty()) return 0.0;
  const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

inline double quantile_of_sorted(std::span<const double> sorted, double p) {
  if (sorted.empty()) return 0.0;
  const double at = std::clamp(p, 0.0, 1.0) * static_cast<double>(sorted.size() - 1);
  const auto lo = static_cast<std::size_t>(at);
  const std::size_t hi = std::min(lo + 1, sorted.size() - 1);
  return sorted[lo] + (at - static_cast<double>(lo)) * (sorted[hi] - sorted[lo]);
}

}  // namespace ejecta
