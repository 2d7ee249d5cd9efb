// Stage 1 — frames: where images come from.
//
// A FrameSource is an indexed sequence of equally sized frames read one at a time, so memory does
// not grow with the number of frames. Sources: a directory of images in natural order (f2 < f10),
// one video file (OpenCV videoio), one multi-page TIFF, a Phantom .cine file (cine.hpp), a Photron
// .mraw recording named by its .mraw, .cihx or .cih file (mraw.hpp).
//
// read(i) returns the frame AS STORED (CV_8U, CV_16U or CV_32F; 1 or 3 channels; row 0 at the top),
// to_grey() turns it into single-channel CV_32F without losing depth (16-bit codes stay exact).
// Every error is an InputError naming the frame ("frames/f0012.png: ...").
//
// Sources in detail:
// - Directory: every regular file with an image extension (png, tif/tiff, jpg/jpeg, bmp,
//   pgm/ppm/pnm, exr; case-insensitive; names starting with '.' skipped), in natural order. Other
//   files are ignored. Files are read as stored (never converted to 8 bit): PNG through libpng
//   (png_file.hpp), TIFF through libtiff as below, the other formats through OpenCV's imread
//   (IMREAD_UNCHANGED, in the module libejecta_opencv.so, loaded when first needed); a TIFF in a
//   directory contributes its first page.
// - Multi-page TIFF (.tif/.tiff): one frame per full-resolution page (reduced-resolution pages,
//   i.e. thumbnails, are skipped). Pages are decoded one at a time through libtiff, reading
//   forwards without rescanning the file (and without memory-mapping it), so memory does not grow
//   with the pages. 8/16-bit unsigned, 32-bit float and packed 9-15-bit grey, in strips or tiles,
//   are decoded directly; other layouts go through OpenCV (slower for late pages; it inverts
//   min-is-white pages so that larger is brighter); signed samples are refused.
// - Video (.avi .mp4 .mov .mkv .m4v .wmv .mpg .mpeg .webm ...): OpenCV videoio (in the module
//   libejecta_opencv.so, loaded when the first video is opened), decoded in order;
//   reading an earlier frame re-opens the file. Frames are counted by a decode pass at opening
//   (CAP_PROP_FRAME_COUNT is an estimate for many containers). Frames arrive as 8-bit BGR.
// - .cine: open_cine() (cine.hpp). .mraw, .cihx, .cih: MrawSource::open() (mraw.hpp). A single
//   image file of another kind is a one-frame source.
//
// Frame times (times.csv): a directory may hold `times.csv` giving each frame's time in ms after
// impact, for cameras with non-uniform intervals. One row per frame, either `t_ms` (rows in the
// directory's natural order) or `file,t_ms` (rows matched to frames by file name, in any order);
// an optional header line (first line whose time field is not a number); blank lines and lines
// starting with '#' are skipped; fields may be quoted. Times must be finite and strictly
// increasing in frame order. A malformed, short or inconsistent times.csv is an InputError naming
// the file and the line ("frames/times.csv:7: ..."). frame_time_ms(i) then returns row i's time.
//
// bits_used: for 16-bit data, the significant bits from the file when it says so (TIFF
// BitsPerSample < 16 or MaxSampleValue, PNG sBIT); otherwise an ESTIMATE from frame 0's largest
// code, rounded up to a bit count (4095 -> 12, 4096 -> 13; a dark frame 0 underestimates it).
// 8-bit and float data report bits_used = bits_stored.
#pragma once

#include <cstddef>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace ejecta {

// What a source says about itself; the fields of `ejecta info` (docs/results.md).
struct FrameInfo {
  std::size_t frames = 0;
  int width = 0;
  int height = 0;
  int channels = 1;
  int bits_stored = 8;                  // bits per sample in the container (8, 16, 32 for float)
  int bits_used = 8;                    // significant bits (e.g. 12 in a 16-bit container)
  std::optional<double> frame_rate_hz;  // when the source records it
  std::optional<long long> first_image_no;  // camera's number of frame 0 (.cine, .mraw)
  std::optional<double> trigger_ms;         // time of frame 0 relative to the trigger, ms
  std::string format;                       // "directory", "video", "tiff", "cine", "mraw", "image"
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
  // From here on only rows 0 .. rows - 1 of each frame are needed (-1: all). Sources that can
  // stop early (PNG and TIFF files, .cine, .mraw) leave the rows below 0; the others (videos,
  // interlaced PNG, TIFF layouts read by OpenCV) return the whole frame.
  virtual void decode_rows_above(int /*rows*/) {}
  // True when read() may run on several threads at once (for different frames): a folder of
  // images, each frame its own file.
  virtual bool reads_in_parallel() const { return false; }
};

// Opens a directory, a video, a TIFF stack, a .cine or an .mraw recording. Throws InputError
// (naming `path`) when it does not exist, is empty, or is of a kind that cannot be read.
std::unique_ptr<FrameSource> open_frames(const std::filesystem::path& path);

// One image file as stored, read the way a folder's frames are (PNG, TIFF's first page, or a
// format OpenCV reads). Throws InputError naming the file when it cannot be read.
cv::Mat read_image(const std::filesystem::path& file);

// Single-channel CV_32F: grey frames converted as they are, colour (BGR) by Rec. 601 luma
// (0.299 R + 0.587 G + 0.114 B, computed in double), BGRA ignoring alpha. Values keep their stored
// scale (no normalisation): 16-bit codes stay exact, float passes through with NaN/Inf as they
// are (the analysis flags them). Throws std::invalid_argument for an empty frame or 2 channels.
cv::Mat to_grey(const cv::Mat& frame);

// Natural order: digit runs compare by value ("f2" < "f10"), the rest byte-wise. Names that are
// equal under it ("f01", "f1") fall back to byte-wise order, so sorting is deterministic.
bool natural_less(const std::string& a, const std::string& b);

// The image files (by extension) of a directory, sorted in natural order of their file names.
// Throws InputError when `dir` is not a readable directory; an empty result is not an error here.
std::vector<std::filesystem::path> list_image_files(const std::filesystem::path& dir);

// True for the extensions list_image_files() takes (".png", ".TIF", ...; with the dot).
bool is_image_extension(const std::filesystem::path& file);

}  // namespace ejecta
