// PNG files through libpng: frames read as stored, rendered frames and figures written.
//
// Frames, rendered frames and the figures of the pages go through here rather than through
// OpenCV's image codecs, whose dependencies (GDAL and about a hundred libraries behind it) would
// otherwise load at the start of every command. Common frames (8 or 16 bits, grey, RGB or RGBA,
// not interlaced) are inflated by libdeflate and only the rows a measurement needs unfiltered;
// the other kinds go through libpng. Both check the file's CRCs and the image data's checksum.
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <vector>

#include <opencv2/core.hpp>

namespace ejecta {

struct PngImage {
  // As stored: 1 channel (grey), 3 (BGR) or 4 (BGRA; grey with alpha becomes BGRA), CV_8U or
  // CV_16U. Grey of 1, 2 or 4 bits is widened to 8 bits (full scale stays full scale), palettes
  // are expanded to BGR (BGRA with a transparency chunk).
  cv::Mat image;
  // The sBIT chunk of a 16-bit image: the most significant bits of any colour channel.
  std::optional<int> significant_bits;
};

// Reads `file`. With `rows` >= 0 only the rows above it are decoded and the rest are left 0
// (an interlaced image is always decoded whole). Throws InputError naming the file, with
// libpng's reason, when it is missing, truncated, corrupt or not a PNG.
PngImage read_png(const std::filesystem::path& file, int rows = -1);

// `image` (CV_8U or CV_16U; 1 channel grey, 3 BGR or 4 BGRA) as the bytes of a PNG file, with
// zlib compression level `compression` (0 = none ... 9 = smallest). Throws std::invalid_argument
// for any other image.
std::vector<std::uint8_t> encode_png(const cv::Mat& image, int compression = 6);

// Writes encode_png(image, compression) to `file`. Throws InputError naming the file when it
// cannot be written.
void write_png(const std::filesystem::path& file, const cv::Mat& image, int compression = 6);

}  // namespace ejecta
