// Stage 3 — profile: intensities along a line, evenly spaced in arc length (METHOD.md 2-3).
//
// Two interpolations happen: sampling the image at sub-pixel positions, then resampling the
// samples (uneven in arc length s) to N points evenly spaced in s. Both default to cubic: linear
// interpolation damps high wavenumbers and inflates lambda_c by 3-10% (METHOD.md section 3).
//
// Border: image sampling clamps to the nearest edge pixel (replicate); callers check first that a
// line lies inside the image.
#pragma once

#include <span>
#include <vector>

#include <opencv2/core.hpp>

namespace ejecta {

enum class Interpolation {
  Nearest,
  Linear,   // bilinear on images
  Cubic,    // Keys cubic convolution (a = -0.5) on images; natural cubic spline in 1-D
  Lanczos,  // windowed sinc, Lanczos-3 (images and 1-D)
};

struct ProfileOptions {
  Interpolation sampling = Interpolation::Cubic;    // image -> line samples
  Interpolation resampling = Interpolation::Cubic;  // uneven s -> even s
};

// Image value at sub-pixel position p of a single-channel CV_32F image.
double sample_image(const cv::Mat& grey, cv::Point2d p, Interpolation method);

// Values of `grey` at each position.
std::vector<double> sample_image(const cv::Mat& grey, std::span<const cv::Point2d> positions,
                                 Interpolation method);

// Resamples values given at strictly increasing positions s to `n` points evenly spaced from
// s.front() to s.back(), both included.
std::vector<double> resample_even(std::span<const double> s, std::span<const double> values, int n,
                                  Interpolation method);

}  // namespace ejecta
