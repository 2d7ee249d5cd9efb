// Sub-pixel image sampling and 1-D resampling to even arc length.
#include "ejecta/stages/profile.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace ejecta {
namespace {

// Keys (1981) cubic convolution kernel with a = -0.5: exact for quadratics, the usual "bicubic".
double keys(double x) {
  x = std::abs(x);
  constexpr double a = -0.5;
  if (x < 1.0) return ((a + 2.0) * x - (a + 3.0)) * x * x + 1.0;
  if (x < 2.0) return ((a * x - 5.0 * a) * x + 8.0 * a) * x - 4.0 * a;
  return 0.0;
}

double lanczos3(double x) {
  x = std::abs(x);
  if (x < 1e-12) return 1.0;
  if (x >= 3.0) return 0.0;
  double px = M_PI * x;
  return 3.0 * std::sin(px) * std::sin(px / 3.0) / (px * px);
}

inline float pixel(const cv::Mat& img, int x, int y) {
  x = std::clamp(x, 0, img.cols - 1);
  y = std::clamp(y, 0, img.rows - 1);
  return img.at<float>(y, x);
}

// Separable kernel interpolation with `radius` taps on each side.
template <typename Kernel>
double separable(const cv::Mat& img, double x, double y, int radius, Kernel kernel) {
  const int x0 = static_cast<int>(std::floor(x)), y0 = static_cast<int>(std::floor(y));
  double wx[6], wy[6];
  double sx = 0.0, sy = 0.0;
  const int taps = 2 * radius;
  for (int i = 0; i < taps; ++i) {
    wx[i] = kernel(x - (x0 - radius + 1 + i));
    wy[i] = kernel(y - (y0 - radius + 1 + i));
    sx += wx[i];
    sy += wy[i];
  }
  double sum = 0.0;
  for (int j = 0; j < taps; ++j) {
    double row = 0.0;
    for (int i = 0; i < taps; ++i) row += wx[i] * pixel(img, x0 - radius + 1 + i, y0 - radius + 1 + j);
    sum += wy[j] * row;
  }
  // Lanczos weights do not sum to exactly one: normalise so flat images stay flat.
  return sum / (sx * sy);
}

// Natural cubic spline second derivatives on strictly increasing nodes (tridiagonal solve).
std::vector<double> spline_second_derivatives(std::span<const double> x, std::span<const double> y) {
  const std::size_t n = x.size();
  std::vector<double> m(n, 0.0), c(n, 0.0), d(n, 0.0);
  for (std::size_t i = 1; i + 1 < n; ++i) {
    double h0 = x[i] - x[i - 1], h1 = x[i + 1] - x[i];
    double a = h0 / 6.0, b = (h0 + h1) / 3.0, cc = h1 / 6.0;
    double rhs = (y[i + 1] - y[i]) / h1 - (y[i] - y[i - 1]) / h0;
    double denom = b - a * c[i - 1];
    c[i] = cc / denom;
    d[i] = (rhs - a * d[i - 1]) / denom;
  }
  for (std::size_t i = n - 1; i-- > 1;) m[i] = d[i] - c[i] * m[i + 1];
  return m;
}

}  // namespace

double sample_image(const cv::Mat& grey, cv::Point2d p, Interpolation method) {
  if (grey.type() != CV_32FC1) throw std::invalid_argument("sample_image: expects a CV_32FC1 image");
  switch (method) {
    case Interpolation::Nearest:
      return pixel(grey, static_cast<int>(std::lround(p.x)), static_cast<int>(std::lround(p.y)));
    case Interpolation::Linear:
      return separable(grey, p.x, p.y, 1, [](double t) { return std::max(0.0, 1.0 - std::abs(t)); });
    case Interpolation::Cubic:
      return separable(grey, p.x, p.y, 2, keys);
    case Interpolation::Lanczos:
      return separable(grey, p.x, p.y, 3, lanczos3);
  }
  return 0.0;
}

std::vector<double> sample_image(const cv::Mat& grey, std::span<const cv::Point2d> positions,
                                 Interpolation method) {
  std::vector<double> out;
  out.reserve(positions.size());
  for (const auto& p : positions) out.push_back(sample_image(grey, p, method));
  return out;
}

void pixel_integrated_gaussian(double c, double sigma, int first, int n, std::vector<double>& w) {
  w.assign(n, 0.0);
  if (!(sigma > 0.0)) {
    const long i = std::lround(std::floor(c + 0.5)) - first;
    if (i >= 0 && i < n) w[i] = 1.0;
    return;
  }
  auto cdf = [&](double x) { return 0.5 * std::erfc(-((x - c) / sigma) * M_SQRT1_2); };
  double prev = cdf(first - 0.5), sum = 0.0;
  for (int i = 0; i < n; ++i) {
    const double next = cdf(first + i + 0.5);
    w[i] = next - prev;
    sum += w[i];
    prev = next;
  }
  if (sum > 0.0)
    for (double& v : w) v /= sum;
}

cv::Mat optical_depth_image(const cv::Mat& grey, double background, double opaque) {
  if (grey.type() != CV_32FC1) throw std::invalid_argument("optical_depth_image: expects CV_32FC1");
  const double range = opaque - background;
  if (!(std::abs(range) > 0.0))
    throw std::invalid_argument("optical_depth_image: opaque == background");
  const double floor = 0.5 / std::abs(range);  // half a count of transmission
  cv::Mat out(grey.size(), CV_32F);
  for (int y = 0; y < grey.rows; ++y) {
    const float* g = grey.ptr<float>(y);
    float* t = out.ptr<float>(y);
    for (int x = 0; x < grey.cols; ++x) {
      const double transmission = 1.0 - (g[x] - background) / range;
      t[x] = std::isnan(transmission)
                 ? g[x]
                 : static_cast<float>(-std::log(std::max(transmission, floor)));
    }
  }
  return out;
}

std::vector<double> resample_even(std::span<const double> s, std::span<const double> values, int n,
                                  Interpolation method) {
  const std::size_t m = s.size();
  if (m != values.size() || m < 2 || n < 2)
    throw std::invalid_argument("resample_even: need matching arrays of at least 2 points");
  for (std::size_t i = 1; i < m; ++i)
    if (!(s[i] > s[i - 1])) throw std::invalid_argument("resample_even: positions must increase strictly");

  std::vector<double> out(n);
  const double s0 = s.front(), s1 = s.back();
  std::vector<double> m2;
  if (method == Interpolation::Cubic) m2 = spline_second_derivatives(s, values);
  std::size_t seg = 0;
  for (int j = 0; j < n; ++j) {
    // Endpoints exactly, whatever the rounding of s0 + j ds.
    double t = j == n - 1 ? s1 : s0 + (s1 - s0) * j / (n - 1);
    while (seg + 2 < m && t > s[seg + 1]) ++seg;
    const double h = s[seg + 1] - s[seg];
    const double f = std::clamp((t - s[seg]) / h, 0.0, 1.0);
    switch (method) {
      case Interpolation::Nearest:
        out[j] = f < 0.5 ? values[seg] : values[seg + 1];
        break;
      case Interpolation::Linear:
        out[j] = (1.0 - f) * values[seg] + f * values[seg + 1];
        break;
      case Interpolation::Cubic: {
        double a = 1.0 - f, b = f;
        out[j] = a * values[seg] + b * values[seg + 1] +
                 ((a * a * a - a) * m2[seg] + (b * b * b - b) * m2[seg + 1]) * h * h / 6.0;
        break;
      }
      case Interpolation::Lanczos: {
        // Windowed sinc in the index space of the samples (nodes are nearly even in practice).
        double x = static_cast<double>(seg) + f, sum = 0.0, wsum = 0.0;
        int i0 = static_cast<int>(std::floor(x));
        for (int i = i0 - 2; i <= i0 + 3; ++i) {
          int ic = std::clamp(i, 0, static_cast<int>(m) - 1);
          double w = lanczos3(x - i);
          sum += w * values[ic];
          wsum += w;
        }
        out[j] = sum / wsum;
        break;
      }
    }
  }
  return out;
}

}  // namespace ejecta
