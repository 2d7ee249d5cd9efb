// Source info: a frame source's metadata and one frame's statistics as JSON (`ejecta info`,
// docs/results.md), so that a user can check a file before analysing it.
//
// Values are as stored: no scaling, no linearisation (packed 10-bit .cine gives its 10-bit codes),
// row 0 at the top. The "pixels" keys are literal names ("W-1,0", "W/2,H/2", ...) so that a
// script reads the same keys for every source; "pixel_xy" gives the (x, y) each name stood for. A
// point outside the image (e.g. "10,20" on a tiny one) is null. Unknown values are null, never NaN.
#pragma once

#include <cstddef>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "ejecta/stages/frames.hpp"

namespace ejecta {

// format, frames, size, channels, bit depths, frame rate, first image number, trigger time and,
// for a .cine or an .mraw, its camera header ("cine", "mraw"); `name` is written as "source".
nlohmann::ordered_json frame_source_json(const FrameSource& source, const std::string& name);

// One frame as read (any depth, any channels): index, time_ms, sum, min, max, mean over every
// finite sample (integers summed exactly), non_finite_samples when there are any, and the samples
// at the corners, the centre and (10, 20).
nlohmann::ordered_json frame_statistics_json(const cv::Mat& frame, std::size_t index,
                                             std::optional<double> time_ms);

}  // namespace ejecta
