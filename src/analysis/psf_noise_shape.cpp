// The noise's shape through the PSF (psf_noise_shape.hpp): a fixed sequence of sources, the same
// shape on every machine and run.
#include "psf_noise_shape.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>

namespace ejecta {
namespace {

// 64 random bits, a fixed sequence (splitmix64): the same shape on every machine and run.
std::uint64_t next_bits(std::uint64_t& state) {
  std::uint64_t z = (state += 0x9E3779B97F4A7C15ULL);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}
double next_uniform(std::uint64_t& state) {
  return (next_bits(state) >> 11) * 0x1.0p-53;
}

// The noise's shape through the PSF (analysis.hpp, "Noise through the PSF"): the mean power of
// the profile of one point source imaged through a Gaussian PSF of psf_sigma px onto square
// pixels and sampled like the frames (the same sample_image, resample_even and power_spectrum),
// over positions spread evenly in area over where the PSF and the interpolation reach the samples
// (kPsfSources of a fixed sequence, the same shape every run; for white pixel noise on a straight
// line every pixel once); normalised to 1 at n = 1.
constexpr int kPsfSources = 2048;  // the sources

// How far from a sample a point source still reaches it: the spot and the interpolation kernel.
int psf_reach_px(double psf_sigma) {
  return static_cast<int>(std::ceil(4.0 * psf_sigma)) + 4;
}

// A row's resampling to the even arc grid as the linear map it is (every interpolation of
// resample_even is linear in the values): column j, the grid's response to sample j alone. A
// source reaches a few samples of a row, so adding their columns costs a few grid lengths where
// resampling the whole row again would cost a spline through every sample.
std::vector<std::vector<double>> resampling_columns(const ShapeRow& row, int n,
                                                    Interpolation method) {
  std::vector<std::vector<double>> columns;
  if (row.s.empty()) return columns;
  std::vector<double> unit(row.s.size(), 0.0);
  for (std::size_t j = 0; j < row.s.size(); ++j) {
    unit[j] = 1.0;
    columns.push_back(resample_even(row.s, unit, n, method));
    unit[j] = 0.0;
  }
  return columns;
}

// `next_source(state)` draws the next of `sources` source positions from the splitmix state.
template <typename Source>
std::vector<double> psf_noise_shape(const std::vector<ShapeRow>& rows, int n, double psf_sigma,
                                    const AnalysisOptions& opt, int sources, Source next_source) {
  const int reach = psf_reach_px(psf_sigma);
  const int half = reach + 4, size = 2 * half + 2;
  std::uint64_t state = 0x5EED;
  std::vector<double> shape, wx, wy, profile(n);
  std::vector<std::vector<std::vector<double>>> columns;
  for (const ShapeRow& row : rows)
    columns.push_back(resampling_columns(row, n, opt.profile.resampling));
  cv::Mat patch(size, size, CV_32F);
  for (int s = 0; s < sources; ++s) {
    const cv::Point2d q = next_source(state);
    const int x0 = static_cast<int>(std::floor(q.x)) - half,
              y0 = static_cast<int>(std::floor(q.y)) - half;
    pixel_integrated_gaussian(q.x, psf_sigma, x0, size, wx);
    pixel_integrated_gaussian(q.y, psf_sigma, y0, size, wy);
    for (int j = 0; j < size; ++j) {
      float* row = patch.ptr<float>(j);
      for (int i = 0; i < size; ++i) row[i] = static_cast<float>(wy[j] * wx[i]);
    }
    std::fill(profile.begin(), profile.end(), 0.0);
    for (std::size_t r = 0; r < rows.size(); ++r) {
      const ShapeRow& row = rows[r];
      for (std::size_t j = 0; j < row.positions.size(); ++j) {
        const cv::Point2d d = row.positions[j] - q;
        if (!(std::abs(d.x) < reach && std::abs(d.y) < reach)) continue;
        const double value =
            sample_image(patch, row.positions[j] - cv::Point2d(x0, y0), opt.profile.sampling);
        if (columns[r].empty()) {
          if (j < profile.size()) profile[j] += value;  // the samples are the grid
        } else {
          const std::vector<double>& column = columns[r][j];
          for (int i = 0; i < n; ++i) profile[i] += value * column[i];
        }
      }
    }
    const std::vector<double> p = power_spectrum(profile, opt.spectrum);
    if (shape.empty()) shape.assign(p.size(), 0.0);
    for (std::size_t i = 0; i < p.size(); ++i) shape[i] += p[i];
  }
  const double unit = shape.size() > 1 ? shape[1] : 0.0;
  for (double& v : shape) v = unit > 0.0 ? v / unit : 0.0;
  return shape;
}

}  // namespace

std::vector<double> ring_psf_noise_shape(const std::vector<ShapeRow>& rings, cv::Point2d centre,
                                         double psf_sigma, const AnalysisOptions& opt) {
  double r_lo = 1e300, r_hi = 0.0;
  for (const ShapeRow& ring : rings)
    for (const cv::Point2d& p : ring.positions) {
      const double r = cv::norm(p - centre);
      r_lo = std::min(r_lo, r);
      r_hi = std::max(r_hi, r);
    }
  const int reach = psf_reach_px(psf_sigma);
  const double a2 = std::pow(std::max(0.0, r_lo - reach), 2), b2 = std::pow(r_hi + reach, 2);
  const int n = static_cast<int>(rings.front().positions.size());
  return psf_noise_shape(rings, n, psf_sigma, opt, kPsfSources, [&](std::uint64_t& state) {
    const double r = std::sqrt(a2 + (b2 - a2) * next_uniform(state));
    const double phi = 2.0 * M_PI * next_uniform(state);
    return centre + r * cv::Point2d(std::cos(phi), std::sin(phi));
  });
}

std::vector<double> line_psf_noise_shape(const std::vector<ShapeRow>& rows, int n, double psf_sigma,
                                         const AnalysisOptions& opt) {
  double x_lo = 1e300, x_hi = -1e300, y_lo = 1e300, y_hi = -1e300;
  for (const ShapeRow& row : rows)
    for (const cv::Point2d& p : row.positions) {
      x_lo = std::min(x_lo, p.x);
      x_hi = std::max(x_hi, p.x);
      y_lo = std::min(y_lo, p.y);
      y_hi = std::max(y_hi, p.y);
    }
  const int reach = psf_reach_px(psf_sigma);
  x_lo -= reach, x_hi += reach, y_lo -= reach, y_hi += reach;
  if (!(psf_sigma > 0.0)) {
    std::vector<cv::Point2d> pixels;
    for (int y = static_cast<int>(std::ceil(y_lo)); y <= static_cast<int>(std::floor(y_hi)); ++y)
      for (int x = static_cast<int>(std::ceil(x_lo)); x <= static_cast<int>(std::floor(x_hi)); ++x)
        pixels.emplace_back(x, y);
    std::size_t next = 0;
    return psf_noise_shape(rows, n, 0.0, opt, static_cast<int>(pixels.size()),
                           [&](std::uint64_t&) { return pixels[next++]; });
  }
  return psf_noise_shape(rows, n, psf_sigma, opt, kPsfSources, [&](std::uint64_t& state) {
    const double x = x_lo + (x_hi - x_lo) * next_uniform(state);
    return cv::Point2d(x, y_lo + (y_hi - y_lo) * next_uniform(state));
  });
}

}  // namespace ejecta
