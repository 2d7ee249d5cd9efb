// The noise's shape through the PSF (analysis.hpp, "Noise through the PSF"), internal to the
// analysis driver: the mean power of the profile of one point source imaged through a Gaussian
// PSF onto square pixels and sampled like the frames, over sources spread evenly in area over
// where the PSF and the interpolation reach the samples; normalised to 1 at n = 1.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "ejecta/analysis/analysis.hpp"

namespace ejecta {

// One row of the profile: the image positions it samples, and for a line's centre row the arc
// positions of those samples, resampled to the even arc grid (empty: the samples are the grid).
struct ShapeRow {
  std::vector<cv::Point2d> positions;
  std::vector<double> s;
};

// A ring's band (every ring at the same azimuths): sources over the annulus the rings span, the
// margin the PSF and the interpolation reach across.
std::vector<double> ring_psf_noise_shape(const std::vector<ShapeRow>& rings, cv::Point2d centre,
                                         double psf_sigma, const AnalysisOptions& opt);

// A straight line and its band's rows: sources over the rectangle the rows' samples span, with
// the same margin; n the even arc grid's samples. White pixel noise (psf_sigma 0: a source is
// one pixel) takes every pixel of the rectangle once, so its shape is exact (and mirrors with the
// line's geometry).
std::vector<double> line_psf_noise_shape(const std::vector<ShapeRow>& rows, int n, double psf_sigma,
                                         const AnalysisOptions& opt);

}  // namespace ejecta
