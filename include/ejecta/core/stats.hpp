// The median of a set of numbers, in the two conventions the project uses.
//
// median: the middle value; for an even count the mean of the two middle values. Used where the
// result is a reported number (a window's time, a timing, a ring's surface height).
// upper_median: the value at index n / 2 of the sorted values, so for an even count the larger
// of the two middle values; always one of the samples, found in linear time by partial ordering.
// Used for robust levels inside the measurement (a background, a blur width, a loss scale).
// Both return 0 for an empty set.
#pragma once

#include <algorithm>
#include <cstddef>
#include <span>
#include <vector>

namespace ejecta {

inline double median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const std::size_t h = v.size() / 2;
  return v.size() % 2 ? v[h] : 0.5 * (v[h - 1] + v[h]);
}

// Reorders `v`.
inline double upper_median(std::span<double> v) {
  if (v.empty()) return 0.0;
  const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

}  // namespace ejecta
