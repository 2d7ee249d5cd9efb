// Stage 3 — profile: intensities along a line, evenly spaced in arc length (docs/method.md 3-4).
//
// Two interpolations happen: sampling the image at sub-pixel positions, then resampling the
// samples (uneven in arc length s) to N points evenly spaced in s. Both default to cubic: linear
// interpolation damps high wavenumbers and inflates lambda_c by 3-10% (docs/method.md section 4).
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

// A Gaussian spot of `sigma` px centred at c, integrated over pixels first .. first + n - 1 of one
// axis (pixel i covers [i - 0.5, i + 0.5)), renormalised to sum 1; sigma = 0 is a point: the
// pixel holding c gets 1. The image of a grain, or of any source much smaller than its blur.
void pixel_integrated_gaussian(double c, double sigma, int first, int n, std::vector<double>& w);

// The optical depth of each pixel from its brightness (Beer-Lambert: a grain cloud of optical depth
// tau scatters or blocks 1 - exp(-tau) of the light, so brightness saturates with the number of
// grains and fluctuations are damped where the curtain is thick): tau = -ln(1 - (I - background) /
// (opaque - background)), background the counts of no curtain and opaque those of an opaque one
// (a back-lit shadowgraph: opaque < background, the same formula). Brightness at or past the
// opaque level is clipped half a count short of it (tau <= ln(2 |opaque - background|)); beyond
// the background (noise) tau goes negative, as a linear signal would. NaN stays NaN.
// Requires opaque != background (the caller checks).
cv::Mat optical_depth_image(const cv::Mat& grey, double background, double opaque);

// Resamples values given at strictly increasing positions s to `n` points evenly spaced from
// s.front() to s.back(), both included.
std::vector<double> resample_even(std::span<const double> s, std::span<const double> values, int n,
                                  Interpolation method);

}  // namespace ejecta
