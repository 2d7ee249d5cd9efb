// Stage 1 — frames: where images come from.
//
// A FrameSource is an indexed sequence of equally sized frames read one at a time, so memory does
// not grow with the number of frames. Sources: a directory of images in natural order (f2 < f10),
// one video file (OpenCV videoio), one multi-page TIFF, a Phantom .cine file (cine.hpp).
//
// read(i) returns the frame AS STORED (CV_8U, CV_16U or CV_32F; 1 or 3 channels; row 0 at the top),
// to_grey() turns it into single-channel CV_32F without losing depth (16-bit codes stay exact).
// Every error is an InputError naming the frame ("frames/f0012.png: ...").
#pragma once

#include <cstddef>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace ejecta {

// What a source says about itself; the fields of `ejecta info` (CONTRACT.md).
struct FrameInfo {
  std::size_t frames = 0;
  int width = 0;
  int height = 0;
  int channels = 1;
  int bits_stored = 8;  // bits per sample in the container (8, 16, 32 for float)
  int bits_used = 8;    // significant bits (e.g. 12 in a 16-bit container)
  std::optional<double> frame_rate_hz;   // when the source records it
  std::optional<long long> first_image_no;  // camera's number of frame 0 (.cine)
  std::optional<double> trigger_ms;      // time of frame 0 relative to the trigger, ms
  std::string format;                    // "directory", "video", "tiff", "cine"
};

// Which frames of a source to use: indices first_index, first_index + stride, ... <= last_index.
struct FrameRange {
  std::size_t first_index = 0;
  std::optional<std::size_t> last_index;  // default: the last frame
  std::size_t stride = 1;
};

class FrameSource {
 public:
  virtual ~FrameSource() = default;
  virtual const FrameInfo& info() const = 0;
  std::size_t size() const { return info().frames; }
  // Frame i as stored. Throws InputError (naming the frame) when it cannot be read, or when its
  // size or depth differs from frame 0's.
  virtual cv::Mat read(std::size_t i) = 0;
  // A short name for messages: the file of frame i, or "<file> frame i".
  virtual std::string frame_name(std::size_t i) const = 0;
  // Optional per-frame times (ms after impact) when the source records them (times.csv, .cine).
  virtual std::optional<double> frame_time_ms(std::size_t /*i*/) const { return std::nullopt; }
};

// Opens a directory, a video, a TIFF stack or a .cine file. Throws InputError (naming `path`) when
// it does not exist, is empty, or is of a kind that cannot be read.
std::unique_ptr<FrameSource> open_frames(const std::filesystem::path& path);

// Single-channel CV_32F: grey frames converted as they are, colour (BGR) by Rec. 601 luma.
cv::Mat to_grey(const cv::Mat& frame);

// Natural order: digit runs compare by value ("f2" < "f10"), the rest byte-wise.
bool natural_less(const std::string& a, const std::string& b);

// The image files (by extension) of a directory, sorted in natural order.
std::vector<std::filesystem::path> list_image_files(const std::filesystem::path& dir);

}  // namespace ejecta
