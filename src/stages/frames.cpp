// Stage 1 — frames: directories of images, multi-page TIFF, video, .cine (frames.hpp says what).
#include "ejecta/stages/frames.hpp"

#include <tiffio.h>

#include <algorithm>
#include <array>
#include <bit>
#include <cctype>
#include <cmath>
#include <cstdarg>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <limits>
#include <memory>
#include <sstream>
#include <stdexcept>
#include <string_view>
#include <system_error>

#include <opencv2/imgproc.hpp>

#include "ejecta/core/error.hpp"
#include "ejecta/stages/cine.hpp"
#include "ejecta/stages/mraw.hpp"
#include "ejecta/stages/png_file.hpp"
#include "opencv_module.hpp"
#include "times_csv.hpp"

namespace ejecta {
namespace fs = std::filesystem;

namespace {

// A frame larger than this is refused before anything is allocated for it (a corrupt header
// claiming a huge image must not exhaust memory).
constexpr std::uint64_t kMaxFrameBytes = std::uint64_t{1} << 31;

std::string lower_extension(const fs::path& p) {
  std::string e = p.extension().string();
  std::transform(e.begin(), e.end(), e.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return e;
}

bool is_tiff_extension(const std::string& e) {
  return e == ".tif" || e == ".tiff";
}

bool is_video_extension(const std::string& e) {
  static constexpr std::array<std::string_view, 13> kVideo = {
      ".avi",  ".mp4",  ".mov", ".mkv", ".m4v", ".wmv", ".mpg",
      ".mpeg", ".webm", ".flv", ".ts",  ".mj2", ".ogv"};
  return std::find(kVideo.begin(), kVideo.end(), e) != kVideo.end();
}

int bits_of_depth(int depth) {
  switch (depth) {
    case CV_8U:
      return 8;
    case CV_16U:
      return 16;
    case CV_32F:
      return 32;
    default:
      return 0;  // not a depth a FrameSource delivers
  }
}

// "320x200 16-bit", "320x200 8-bit 3-channel", "320x200 32-bit float".
std::string describe(const cv::Mat& m) {
  std::string s = std::to_string(m.cols) + "x" + std::to_string(m.rows) + " ";
  switch (m.depth()) {
    case CV_8U:
      s += "8-bit";
      break;
    case CV_8S:
      s += "signed 8-bit";
      break;
    case CV_16U:
      s += "16-bit";
      break;
    case CV_16S:
      s += "signed 16-bit";
      break;
    case CV_32S:
      s += "signed 32-bit";
      break;
    case CV_32F:
      s += "32-bit float";
      break;
    case CV_64F:
      s += "64-bit float";
      break;
    default:
      s += "unknown-depth";
      break;
  }
  if (m.channels() != 1) s += " " + std::to_string(m.channels()) + "-channel";
  return s;
}

// Frames must be 8/16-bit unsigned or 32-bit float with 1, 3 (BGR) or 4 (BGRA) channels.
void check_sample_type(const cv::Mat& m, const std::string& name) {
  if (bits_of_depth(m.depth()) == 0)
    throw InputError(name + ": " + describe(m) +
                     " samples are not supported (8/16-bit unsigned or 32-bit float)");
  if (m.channels() != 1 && m.channels() != 3 && m.channels() != 4)
    throw InputError(name + ": " + describe(m) + " frames are not supported (1, 3 or 4 channels)");
}

// Bits needed for the largest code of a 16-bit frame (all channels): 4095 -> 12, 4096 -> 13.
int bits_for_max_code(const cv::Mat& m16) {
  double mx = 0.0;
  cv::minMaxLoc(m16.reshape(1), nullptr, &mx);
  const auto code = static_cast<std::uint32_t>(std::max(0.0, mx));
  return std::max(1, static_cast<int>(std::bit_width(code)));
}

// ------------------------------------------------------------------------------------------------
// TIFF through libtiff: pages decoded one at a time from an open file, errors captured per handle
// (never printed) so that they can be put into the one-line InputError.

class TiffFile {
 public:
  explicit TiffFile(const fs::path& path) : path_(path) {
    TIFFOpenOptions* opts = TIFFOpenOptionsAlloc();
    TIFFOpenOptionsSetErrorHandlerExtR(opts, &TiffFile::on_error, this);
    TIFFOpenOptionsSetWarningHandlerExtR(opts, &TiffFile::on_warning, this);
    TIFFOpenOptionsSetMaxSingleMemAlloc(opts, static_cast<tmsize_t>(kMaxFrameBytes));
    // "m": no memory-mapping, so resident memory stays one page, whatever the file size.
    tif_ = TIFFOpenExt(path.string().c_str(), "rm", opts);
    TIFFOpenOptionsFree(opts);
    std::error_code ec;
    file_bytes_ = fs::file_size(path, ec);
    if (ec) file_bytes_ = 0;
  }
  ~TiffFile() {
    if (tif_) TIFFClose(tif_);
  }
  TiffFile(const TiffFile&) = delete;
  TiffFile& operator=(const TiffFile&) = delete;

  TIFF* get() const { return tif_; }
  explicit operator bool() const { return tif_ != nullptr; }
  // The last libtiff error, or `fallback` when it reported none.
  std::string error_or(const std::string& fallback) const {
    return last_error_.empty() ? fallback : last_error_;
  }
  void clear_error() { last_error_.clear(); }
  std::uint64_t file_bytes() const { return file_bytes_; }
  bool has_error() const { return !last_error_.empty(); }

 private:
  static int on_error(TIFF*, void* user, const char* module, const char* fmt, va_list ap) {
    char buf[512];
    std::vsnprintf(buf, sizeof buf, fmt, ap);
    auto* self = static_cast<TiffFile*>(user);
    self->last_error_ = (module && *module) ? std::string(module) + ": " + buf : std::string(buf);
    return 1;  // handled: libtiff prints nothing
  }
  static int on_warning(TIFF*, void*, const char*, const char*, va_list) { return 1; }

  fs::path path_;
  TIFF* tif_ = nullptr;
  std::string last_error_;
  std::uint64_t file_bytes_ = 0;
};

template <typename T>
T tiff_field_or(TIFF* tif, ttag_t tag, T fallback) {
  T v{};
  return TIFFGetField(tif, tag, &v) ? v : fallback;
}

// Significant bits the current TIFF page declares: BitsPerSample below 16, or MaxSampleValue.
std::optional<int> tiff_significant_bits(TIFF* tif) {
  const auto bps = tiff_field_or<std::uint16_t>(tif, TIFFTAG_BITSPERSAMPLE, 1);
  if (bps > 8 && bps < 16) return bps;
  std::uint16_t max_value = 0;
  if (bps == 16 && TIFFGetField(tif, TIFFTAG_MAXSAMPLEVALUE, &max_value) && max_value > 0 &&
      max_value < 0xffff)
    return static_cast<int>(std::bit_width(static_cast<unsigned>(max_value)));
  return std::nullopt;
}

// Unpacks one row of MSB-first packed `bits`-bit samples (9..15) into 16-bit codes.
void unpack_row(const unsigned char* src, std::uint16_t* dst, std::size_t n, int bits) {
  std::uint32_t acc = 0;
  int have = 0;
  for (std::size_t i = 0; i < n; ++i) {
    while (have < bits) {
      acc = (acc << 8) | *src++;
      have += 8;
    }
    have -= bits;
    dst[i] = static_cast<std::uint16_t>((acc >> have) & ((1u << bits) - 1u));
  }
}

// Decodes the current page of `tf` when its layout is one of the plain ones (strips or tiles; 1
// grey or 3 RGB contiguous samples; 8/16-bit or packed 9-15-bit unsigned, 32-bit float); nullopt
// for any other layout, which the caller hands to OpenCV. Throws InputError naming `name` when
// the page is corrupt or truncated.
// With rows_needed >= 0, only the strips and tiles that reach above that row are decoded, and the
// rows from it down are 0.
std::optional<cv::Mat> decode_tiff_page(TiffFile& tf, const std::string& name,
                                        int rows_needed = -1) {
  TIFF* tif = tf.get();
  std::uint32_t w = 0, h = 0;
  if (!TIFFGetField(tif, TIFFTAG_IMAGEWIDTH, &w) || !TIFFGetField(tif, TIFFTAG_IMAGELENGTH, &h) ||
      w == 0 || h == 0)
    throw InputError(name + ": TIFF page without a valid image size");
  const auto bps = tiff_field_or<std::uint16_t>(tif, TIFFTAG_BITSPERSAMPLE, 1);
  const auto spp = tiff_field_or<std::uint16_t>(tif, TIFFTAG_SAMPLESPERPIXEL, 1);
  const auto format = tiff_field_or<std::uint16_t>(tif, TIFFTAG_SAMPLEFORMAT, SAMPLEFORMAT_UINT);
  const auto planar = tiff_field_or<std::uint16_t>(tif, TIFFTAG_PLANARCONFIG, PLANARCONFIG_CONTIG);
  const auto photometric =
      tiff_field_or<std::uint16_t>(tif, TIFFTAG_PHOTOMETRIC, PHOTOMETRIC_MINISBLACK);
  const auto compression = tiff_field_or<std::uint16_t>(tif, TIFFTAG_COMPRESSION, COMPRESSION_NONE);

  const bool grey = spp == 1 && photometric == PHOTOMETRIC_MINISBLACK;
  const bool rgb = spp == 3 && photometric == PHOTOMETRIC_RGB && planar == PLANARCONFIG_CONTIG;
  if (!grey && !rgb) return std::nullopt;
  int depth = -1;
  if (format == SAMPLEFORMAT_UINT && bps == 8) depth = CV_8U;
  if (format == SAMPLEFORMAT_UINT && bps == 16) depth = CV_16U;
  if (format == SAMPLEFORMAT_UINT && bps > 8 && bps < 16 && grey) depth = CV_16U;  // packed
  if (format == SAMPLEFORMAT_IEEEFP && bps == 32) depth = CV_32F;
  if (depth < 0) return std::nullopt;
  const bool packed = depth == CV_16U && bps != 16;

  const std::uint64_t bytes = std::uint64_t{w} * h * spp * CV_ELEM_SIZE1(depth);
  if (bytes > kMaxFrameBytes || w > static_cast<std::uint32_t>(std::numeric_limits<int>::max()) ||
      h > static_cast<std::uint32_t>(std::numeric_limits<int>::max()))
    throw InputError(name + ": TIFF page of " + std::to_string(w) + "x" + std::to_string(h) +
                     " is too large");

  // Strips and tiles alike are blocks of bw x bh pixels, row-major over the page.
  const bool tiled = TIFFIsTiled(tif);
  std::uint32_t bw = w, bh = 0;
  if (tiled) {
    bw = tiff_field_or<std::uint32_t>(tif, TIFFTAG_TILEWIDTH, 0);
    bh = tiff_field_or<std::uint32_t>(tif, TIFFTAG_TILELENGTH, 0);
  } else {
    bh = std::min<std::uint32_t>(tiff_field_or<std::uint32_t>(tif, TIFFTAG_ROWSPERSTRIP, h), h);
  }
  const tmsize_t block_row_bytes = tiled ? TIFFTileRowSize(tif) : TIFFScanlineSize(tif);
  const tmsize_t block_bytes = tiled ? TIFFTileSize(tif) : TIFFStripSize(tif);
  const std::uint64_t pixel_bytes = std::uint64_t{spp} * CV_ELEM_SIZE1(depth);
  if (bw == 0 || bh == 0 || block_row_bytes <= 0 || block_bytes <= 0 ||
      (!packed && static_cast<std::uint64_t>(block_row_bytes) < bw * pixel_bytes) ||
      static_cast<std::uint64_t>(block_bytes) < std::uint64_t{bh} * block_row_bytes)
    throw InputError(name + ": TIFF page with an inconsistent strip or tile layout");
  const std::uint64_t across = (w + std::uint64_t{bw} - 1) / bw;
  const std::uint64_t down = (h + std::uint64_t{bh} - 1) / bh;
  const std::uint32_t blocks = tiled ? TIFFNumberOfTiles(tif) : TIFFNumberOfStrips(tif);
  if (blocks != across * down)
    throw InputError(name + ": TIFF page with " + std::to_string(blocks) + " strips or tiles for " +
                     std::to_string(across * down) + " expected");

  // A header may claim any size: before allocating, check that the file holds the page's data
  // (uncompressed: all of it; compressed: no codec expands by more than ~4096).
  std::uint64_t stored = 0;
  for (std::uint32_t b = 0; b < blocks; ++b) {
    int err = 0;
    stored += TIFFGetStrileByteCountWithErr(tif, b, &err);
    if (err) throw InputError(name + ": corrupt TIFF strip table (" + tf.error_or("") + ")");
  }
  const std::uint64_t needed = tiled
                                   ? std::uint64_t{blocks} * static_cast<std::uint64_t>(block_bytes)
                                   : std::uint64_t{h} * static_cast<std::uint64_t>(block_row_bytes);
  if (stored > tf.file_bytes() ||
      (compression == COMPRESSION_NONE ? stored < needed : needed > 4096 * stored + (1u << 20)))
    throw InputError(name + ": truncated TIFF (the page claims " + std::to_string(w) + "x" +
                     std::to_string(h) + " samples, more than the file holds)");

  cv::Mat m(static_cast<int>(h), static_cast<int>(w), CV_MAKETYPE(depth, spp));
  std::vector<unsigned char> buf(static_cast<std::size_t>(block_bytes));
  std::vector<std::uint16_t> unpacked(packed ? bw : 0);
  for (std::uint32_t b = 0; b < blocks; ++b) {
    const auto x0 = static_cast<std::uint32_t>((b % across) * bw);
    const auto y0 = static_cast<std::uint32_t>((b / across) * bh);
    const std::uint32_t rows = std::min(bh, h - y0), cols = std::min(bw, w - x0);
    if (rows_needed >= 0 && y0 >= static_cast<std::uint32_t>(rows_needed)) continue;
    tf.clear_error();
    const tmsize_t got = tiled ? TIFFReadEncodedTile(tif, b, buf.data(), block_bytes)
                               : TIFFReadEncodedStrip(tif, b, buf.data(), block_bytes);
    if (got < 0 || got < static_cast<tmsize_t>(rows) * block_row_bytes)
      throw InputError(name + ": corrupt or truncated TIFF data (" +
                       tf.error_or("block " + std::to_string(b) + " is short") + ")");
    for (std::uint32_t r = 0; r < rows; ++r) {
      const unsigned char* src = buf.data() + static_cast<std::size_t>(r) * block_row_bytes;
      unsigned char* dst = m.ptr(static_cast<int>(y0 + r)) + x0 * pixel_bytes;
      if (packed) {
        unpack_row(src, unpacked.data(), bw, bps);  // block rows start on a byte
        std::memcpy(dst, unpacked.data(), cols * sizeof(std::uint16_t));
      } else {
        std::memcpy(dst, src, cols * pixel_bytes);
      }
    }
  }
  if (rows_needed >= 0 && rows_needed < m.rows) m.rowRange(rows_needed, m.rows).setTo(0);
  if (rgb) cv::cvtColor(m, m, cv::COLOR_RGB2BGR);
  return m;
}

// Reads one image file as stored: PNG through libpng, TIFF through libtiff (other TIFF layouts and
// other formats through OpenCV's reader, in its module), or throws InputError naming it. With
// `rows` >= 0, PNG and TIFF decode only the rows above it.
cv::Mat read_image_file(const fs::path& file, int rows = -1) {
  const std::string name = file.string();
  const std::string ext = lower_extension(file);
  if (ext == ".png") return read_png(file, rows).image;
  std::string tiff_error;
  if (is_tiff_extension(ext)) {
    TiffFile tf(file);
    if (tf) {
      if (auto m = decode_tiff_page(tf, name, rows)) return *m;
    } else {
      tiff_error = tf.error_or("not a TIFF file");
    }
  }
  std::error_code ec;
  if (!fs::exists(file, ec)) throw InputError(name + ": cannot be read as an image (no such file)");
  cv::Mat m = read_image_page_with_opencv(name, 0);
  if (m.empty()) {
    std::string why = "corrupt, truncated or not an image";
    if (!tiff_error.empty()) why = tiff_error;
    if (ext == ".exr") why += "; OpenCV reads EXR only with OPENCV_IO_ENABLE_OPENEXR=1";
    throw InputError(name + ": cannot be read as an image (" + why + ")");
  }
  return m;
}

// ------------------------------------------------------------------------------------------------
// The common part of every source here: frame 0 fixes size, depth and channels.

class CheckedSource : public FrameSource {
 public:
  const FrameInfo& info() const override { return info_; }

 protected:
  // Records frame 0's geometry into info_ (and bits_used, from the file or estimated).
  void set_frame0(const cv::Mat& m, std::optional<int> declared_bits) {
    check_sample_type(m, frame_name(0));
    frame0_size_ = m.size();
    frame0_type_ = m.type();
    frame0_desc_ = describe(m);
    info_.width = m.cols;
    info_.height = m.rows;
    info_.channels = m.channels();
    info_.bits_stored = bits_of_depth(m.depth());
    info_.bits_used = info_.bits_stored;
    if (m.depth() == CV_16U)
      info_.bits_used = declared_bits ? *declared_bits : bits_for_max_code(m);
  }
  // Throws InputError naming frame i when it does not match frame 0.
  void check_like_frame0(const cv::Mat& m, std::size_t i) const {
    if (m.size() == frame0_size_ && m.type() == frame0_type_) return;
    throw InputError(frame_name(i) + ": " + describe(m) + ", but frame 0 (" + frame_name(0) +
                     ") is " + frame0_desc_);
  }
  void check_index(std::size_t i) const {
    if (i >= info_.frames)
      throw std::out_of_range("frame " + std::to_string(i) + " of a source with " +
                              std::to_string(info_.frames) + " frames");
  }

  FrameInfo info_;

 private:
  cv::Size frame0_size_;
  int frame0_type_ = -1;
  std::string frame0_desc_;
};

// ------------------------------------------------------------------------------------------------
// A directory of images (or one image file).

class ImageFilesSource final : public CheckedSource {
 public:
  ImageFilesSource(std::vector<fs::path> files, std::vector<double> times, std::string format)
      : files_(std::move(files)), times_(std::move(times)) {
    info_.frames = files_.size();
    info_.format = std::move(format);
    const std::string ext = lower_extension(files_[0]);
    cv::Mat m0;
    std::optional<int> declared;
    if (ext == ".png") {
      PngImage png = read_png(files_[0]);
      m0 = png.image;
      declared = png.significant_bits;
    } else {
      m0 = read_image_file(files_[0]);
    }
    check_sample_type(m0, frame_name(0));
    if (is_tiff_extension(ext)) {
      TiffFile tf(files_[0]);
      if (tf) declared = tiff_significant_bits(tf.get());
    }
    set_frame0(m0, declared);
  }

  cv::Mat read(std::size_t i) override {
    check_index(i);
    cv::Mat m = read_checked(i);
    check_like_frame0(m, i);
    return m;
  }
  std::string frame_name(std::size_t i) const override { return files_.at(i).string(); }
  std::optional<double> frame_time_ms(std::size_t i) const override {
    if (i < times_.size()) return times_[i];
    return std::nullopt;
  }
  void decode_rows_above(int rows) override { rows_ = rows; }
  bool reads_in_parallel() const override { return true; }

 private:
  cv::Mat read_checked(std::size_t i) const {
    cv::Mat m = read_image_file(files_[i], rows_);
    check_sample_type(m, frame_name(i));
    return m;
  }

  std::vector<fs::path> files_;
  std::vector<double> times_;  // empty without times.csv
  int rows_ = -1;              // decode_rows_above
};

// ------------------------------------------------------------------------------------------------
// A multi-page TIFF, read page after page from one open handle.

class TiffStackSource final : public CheckedSource {
 public:
  explicit TiffStackSource(const fs::path& path) : path_(path), tf_(path) {
    if (!tf_)
      throw InputError(path.string() + ": cannot be opened as TIFF (" +
                       tf_.error_or("unknown error") + ")");
    // Index the full-resolution pages once (reading directories only, no pixels).
    std::uint32_t dir = 0;
    do {
      const auto subfile = tiff_field_or<std::uint32_t>(tf_.get(), TIFFTAG_SUBFILETYPE, 0);
      if (!(subfile & FILETYPE_REDUCEDIMAGE)) pages_.push_back(dir);
      ++dir;
      tf_.clear_error();
    } while (TIFFReadDirectory(tf_.get()));
    if (tf_.has_error())
      throw InputError(path.string() + ": TIFF directory " + std::to_string(dir) + " is corrupt (" +
                       tf_.error_or("") + ")");
    if (pages_.empty()) throw InputError(path.string() + ": TIFF file without full-size pages");
    info_.frames = pages_.size();
    info_.format = "tiff";
    const cv::Mat m0 = read_page(0);
    set_frame0(m0, tiff_significant_bits(tf_.get()));
  }

  cv::Mat read(std::size_t i) override {
    check_index(i);
    cv::Mat m = read_page(i);
    check_like_frame0(m, i);
    return m;
  }
  std::string frame_name(std::size_t i) const override {
    return path_.string() + " frame " + std::to_string(i);
  }
  void decode_rows_above(int rows) override { rows_ = rows; }

 private:
  cv::Mat read_page(std::size_t i) {
    const std::uint32_t dir = pages_[i];
    tf_.clear_error();
    TIFF* tif = tf_.get();
    const bool ok = TIFFCurrentDirectory(tif) == dir ||
                    (TIFFCurrentDirectory(tif) + 1 == dir ? TIFFReadDirectory(tif)
                                                          : TIFFSetDirectory(tif, dir));
    if (!ok || TIFFCurrentDirectory(tif) != dir)
      throw InputError(frame_name(i) + ": cannot read its TIFF directory (" +
                       tf_.error_or("unknown error") + ")");
    std::optional<cv::Mat> m = decode_tiff_page(tf_, frame_name(i), rows_);
    if (!m) m = read_page_with_opencv(dir, i);
    check_sample_type(*m, frame_name(i));
    return *m;
  }

  // Layouts the direct decoder does not handle (tiles, planes, palettes, ...). OpenCV skips the
  // pages before `dir` itself, so this is slower for late pages but still one page in memory.
  cv::Mat read_page_with_opencv(std::uint32_t dir, std::size_t i) const {
    const cv::Mat m = read_image_page_with_opencv(path_.string(), static_cast<int>(dir));
    if (m.empty())
      throw InputError(frame_name(i) + ": cannot be decoded (unsupported TIFF layout or corrupt)");
    return m;
  }

  fs::path path_;
  int rows_ = -1;  // decode_rows_above
  TiffFile tf_;
  std::vector<std::uint32_t> pages_;  // TIFF directory of each frame
};

// ------------------------------------------------------------------------------------------------
// A video, decoded in order; seeking backwards re-opens it (decoders seek unreliably).

class VideoSource final : public CheckedSource {
 public:
  explicit VideoSource(const fs::path& path)
      : path_(path), decoder_(make_video_decoder(path.string())) {
    open();
    const double fps = decoder_->frame_rate();
    if (std::isfinite(fps) && fps > 0.0) info_.frame_rate_hz = fps;
    // The container's frame count is wrong for many files, so count what actually decodes
    // (grab() decodes without converting the picture).
    std::size_t n = 0;
    while (decoder_->grab()) ++n;
    if (n == 0) throw InputError(path.string() + ": video without decodable frames");
    info_.frames = n;
    info_.format = "video";
    open();
    const cv::Mat m0 = read_next(0);
    set_frame0(m0, std::nullopt);
  }

  cv::Mat read(std::size_t i) override {
    check_index(i);
    if (i < next_) open();
    while (next_ < i) {
      if (!decoder_->grab())
        throw InputError(frame_name(next_) + ": cannot be decoded (the video ends early)");
      ++next_;
    }
    cv::Mat m = read_next(i);
    check_sample_type(m, frame_name(i));
    check_like_frame0(m, i);
    return m;
  }
  std::string frame_name(std::size_t i) const override {
    return path_.string() + " frame " + std::to_string(i);
  }

 private:
  void open() {
    if (!decoder_->open(path_.string()))
      throw InputError(path_.string() + ": cannot be opened as a video");
    next_ = 0;
  }
  cv::Mat read_next(std::size_t i) {
    cv::Mat m;
    if (!decoder_->read(m)) throw InputError(frame_name(i) + ": cannot be decoded");
    ++next_;
    return m.clone();  // the decoder may reuse its buffer
  }

  fs::path path_;
  std::unique_ptr<VideoDecoder> decoder_;
  std::size_t next_ = 0;  // index of the frame the next read() returns
};

}  // namespace

// ------------------------------------------------------------------------------------------------

bool natural_less(const std::string& a, const std::string& b) {
  const auto is_digit = [](char c) { return c >= '0' && c <= '9'; };
  std::size_t i = 0, j = 0;
  while (i < a.size() && j < b.size()) {
    if (is_digit(a[i]) && is_digit(b[j])) {
      std::size_t ie = i, je = j;
      while (ie < a.size() && is_digit(a[ie])) ++ie;
      while (je < b.size() && is_digit(b[je])) ++je;
      // Compare values without converting (runs may be longer than any integer type).
      std::size_t ia = i, jb = j;
      while (ia + 1 < ie && a[ia] == '0') ++ia;
      while (jb + 1 < je && b[jb] == '0') ++jb;
      const std::size_t la = ie - ia, lb = je - jb;
      if (la != lb) return la < lb;
      const int c = a.compare(ia, la, b, jb, lb);
      if (c != 0) return c < 0;
      i = ie;
      j = je;
    } else {
      if (a[i] != b[j]) return static_cast<unsigned char>(a[i]) < static_cast<unsigned char>(b[j]);
      ++i;
      ++j;
    }
  }
  if ((i < a.size()) != (j < b.size())) return j < b.size();  // a prefix sorts first
  return a < b;  // equal naturally ("f01" and "f1"): byte-wise, so the order is total
}

bool is_image_extension(const fs::path& file) {
  static constexpr std::array<std::string_view, 11> kImage = {
      ".png", ".tif", ".tiff", ".jpg", ".jpeg", ".bmp", ".pgm", ".ppm", ".pnm", ".pbm", ".exr"};
  const std::string e = lower_extension(file);
  return std::find(kImage.begin(), kImage.end(), e) != kImage.end();
}

std::vector<fs::path> list_image_files(const fs::path& dir) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) throw InputError(dir.string() + ": not a directory");
  std::vector<fs::path> files;
  fs::directory_iterator it(dir, ec);
  if (ec) throw InputError(dir.string() + ": cannot be listed (" + ec.message() + ")");
  for (const fs::directory_entry& e : it) {
    const std::string name = e.path().filename().string();
    if (name.empty() || name.front() == '.') continue;  // hidden files, macOS "._" forks
    std::error_code fec;
    if (!e.is_regular_file(fec) || !is_image_extension(e.path())) continue;
    files.push_back(dir / e.path().filename());
  }
  std::sort(files.begin(), files.end(), [](const fs::path& x, const fs::path& y) {
    return natural_less(x.filename().string(), y.filename().string());
  });
  return files;
}

cv::Mat read_image(const fs::path& file) {
  return read_image_file(file);
}

std::unique_ptr<FrameSource> open_frames(const fs::path& path) {
  std::error_code ec;
  const auto status = fs::status(path, ec);
  if (ec || !fs::exists(status)) throw InputError(path.string() + ": no such file or directory");
  if (fs::is_directory(status)) {
    std::vector<fs::path> files = list_image_files(path);
    if (files.empty())
      throw InputError(path.string() + ": no image files (png, tif, jpg, bmp, pgm, exr) found");
    std::vector<double> times;
    const fs::path csv = path / "times.csv";
    if (fs::is_regular_file(csv, ec)) times = read_times_csv(csv, files);
    return std::make_unique<ImageFilesSource>(std::move(files), std::move(times), "directory");
  }
  const std::string ext = lower_extension(path);
  if (ext == ".cine") return open_cine(path);
  if (is_mraw_extension(path)) return MrawSource::open(path);
  if (is_tiff_extension(ext)) return std::make_unique<TiffStackSource>(path);
  if (is_video_extension(ext)) return std::make_unique<VideoSource>(path);
  if (is_image_extension(path))
    return std::make_unique<ImageFilesSource>(std::vector<fs::path>{path}, std::vector<double>{},
                                              "image");
  throw InputError(path.string() + ": unsupported kind of frame source (expected a directory of " +
                   "images, a video, a TIFF stack, a .cine or a Photron .mraw/.cihx/.cih file)");
}

cv::Mat to_grey(const cv::Mat& frame) {
  if (frame.empty()) throw std::invalid_argument("to_grey: empty frame");
  const int ch = frame.channels();
  if (ch == 1) {
    cv::Mat out;
    frame.convertTo(out, CV_32F);  // exact for 8/16-bit codes; float unchanged (NaN/Inf kept)
    return out;
  }
  if (ch != 3 && ch != 4)
    throw std::invalid_argument("to_grey: " + std::to_string(ch) + "-channel frame");
  cv::Mat f;
  frame.convertTo(f, CV_MAKETYPE(CV_64F, ch));
  cv::Mat out(frame.size(), CV_32F);
  for (int y = 0; y < f.rows; ++y) {
    const double* p = f.ptr<double>(y);
    float* q = out.ptr<float>(y);
    for (int x = 0; x < f.cols; ++x, p += ch)  // BGR(A) order
      q[x] = static_cast<float>(0.114 * p[0] + 0.587 * p[1] + 0.299 * p[2]);
  }
  return out;
}

}  // namespace ejecta
