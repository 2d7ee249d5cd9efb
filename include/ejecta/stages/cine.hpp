// Phantom .cine files (Vision Research): the cameras' own format, read frame by frame.
//
// Layout read (Vision Research's public Cine File Format description; every offset below is
// checked against the file's size before it is used):
//   CINEFILEHEADER (44 bytes, Type "CI", Version 1)  ->  BITMAPINFOHEADER (40 bytes)
//   SETUP at OffSetup (Mark "ST" at +140, Length at +142; fields past Length are absent: old
//   files such as PCC 649's 5692-byte SETUP stop after Description)
//   tagged blocks from OffSetup + Length to OffImageOffsets (1002 = one TIME64 per image)
//   ImageCount 64-bit image offsets; per image a uint32 AnnotationSize, the annotation (ending
//   with ImageSize), then the pixels.
//
// What read(i) returns (docs/results.md, `ejecta info`): one channel, the STORED codes, row 0 at
// the top of the picture, x to the right.
//   - 8-bit  (biBitCount 8,  biCompression 0): CV_8U, stored bottom-up, flipped here.
//   - 16-bit (biBitCount 16, biCompression 0): CV_16U little-endian, RealBPP (12, 14) bits used,
//     stored bottom-up, flipped here.
//   - packed 10-bit (biCompression 256, "P10"): 4 pixels in 5 bytes, MSB first, stored top-down
//     (no flip). CV_16U holding the 10-bit codes. The codes are NOT linear: Vision Research's
//     LinLUT maps them to 12-bit linear values; CineOptions::linearise_packed10 applies it, and
//     cine_linlut() exposes the table.
// bFlipV / bFlipH are reported in CineMetadata but not applied (no reader we compared with
// applies them, and the DICe gold images confirm the storage-order rule above).
//
// Refused with InputError (one line naming the file): colour files (file-header Compression 2,
// a CFA pattern, or a 24/48-bit bitmap), JPEG-compressed files, packed 12-bit (P12L, no sample
// exists to check its bit order), and anything truncated, inconsistent or absurd. Nothing is
// allocated in proportion to a size the file claims before that size is checked against the
// bytes actually there.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "ejecta/stages/frames.hpp"

namespace ejecta {

struct CineOptions {
  // Map packed 10-bit codes through the LinLUT to 12-bit linear values (DICe's convention).
  // Off by default: `ejecta info` and the analysis see the stored codes, as the contract says.
  // Has no effect on 8- and 16-bit files, which are linear already.
  bool linearise_packed10 = false;
  // Read an uninterpolated colour file (file-header Compression 2, a CFA pattern) as its raw
  // single-channel mosaic codes instead of refusing it. WARNING: those codes are Bayer samples of
  // different colours, not grey levels; this is for inspecting and testing the reader, not for
  // analysis. Interpolated (24/48-bit) and JPEG files are refused regardless.
  bool raw_colour = false;
};

// What the headers say beyond FrameInfo. Optional fields are absent when the SETUP predates them.
struct CineMetadata {
  std::uint16_t file_compression = 0;  // 0 grey, 1 JPEG, 2 uninterpolated colour (refused)
  std::uint32_t bi_compression = 0;    // 0 plain, 256 packed 10-bit, 1024 packed 12-bit
  int bit_count = 0;                   // biBitCount
  std::uint32_t setup_length = 0;      // SETUP Length: fields beyond it are not read
  bool packed10 = false;
  bool colour = false;       // a colour file read through CineOptions::raw_colour
  std::uint32_t cfa = 0;     // SETUP CFA (0 = grey sensor, 3 = Bayer, ...)
  bool bottom_up = false;    // storage order (flipped on read when true)
  std::string camera_model;  // SETUP CameraModel, empty when absent
  std::uint32_t camera_version = 0;
  std::uint32_t serial = 0;
  std::uint32_t software_version = 0;  // PCC build, e.g. 749
  long long first_movie_image = 0;
  std::uint32_t total_image_count = 0;
  std::optional<std::uint32_t> real_bpp;    // SETUP RealBPP
  std::optional<double> recording_rate_hz;  // SETUP frame rate at recording
  double decimation = 1.0;                  // SETUP fDecimation (1 when absent)
  std::optional<double> timestamp_rate_hz;  // (N - 1) / (t_last - t_0) from tag 1002
  std::optional<int> black_level;
  std::optional<int> white_level;
  std::optional<std::uint32_t> shutter_ns;
  bool flip_v = false;                 // bFlipV as recorded; NOT applied
  bool flip_h = false;                 // bFlipH as recorded; NOT applied
  std::uint32_t trigger_seconds = 0;   // TriggerTime, seconds since 1970 (UTC)
  std::uint32_t trigger_fraction = 0;  // TriggerTime, fraction of a second / 2^32
};

// A .cine file (or an in-memory copy of one) as a FrameSource.
//
// info().frame_rate_hz is the rate of the frames IN THE FILE: the SETUP recording rate (dFrameRate,
// else FrameRate, else FrameRate16) divided by fDecimation. A user takes 1 / frame_rate_hz as the
// time between consecutive frames (`interval_ms`), so the recording rate alone would be wrong by
// the decimation factor: pims/cine_781.cine was recorded at 90 000 fps and saved with decimation
// 10, so it reports 9000 Hz. (Its time stamps space frames 111.07 us apart, 9003.2 fps: the stamps
// are the camera's clock and are available per frame through frame_time_ms(); metadata() also keeps
// recording_rate_hz and timestamp_rate_hz.)
//
// trigger_ms is frame 0's time stamp minus TriggerTime, frame_time_ms(i) frame i's, both in ms and
// both from tag 1002 (absent when the file has no time stamps). Note that these times are relative
// to the camera's trigger, not to the impact.
class CineSource final : public FrameSource {
 public:
  // A file on disk; frames are read one at a time (memory does not grow with frames).
  static std::unique_ptr<CineSource> open(const std::filesystem::path& path,
                                          const CineOptions& options = {});
  // The same parser over bytes in memory (`name` appears in messages). Used by the fuzzer.
  static std::unique_ptr<CineSource> from_bytes(std::vector<std::uint8_t> bytes, std::string name,
                                                const CineOptions& options = {});
  ~CineSource() override;

  const FrameInfo& info() const override;
  cv::Mat read(std::size_t i) override;
  std::string frame_name(std::size_t i) const override;
  std::optional<double> frame_time_ms(std::size_t i) const override;
  // Reads and unpacks only the rows above `rows` (the rest 0); -1: whole frames.
  void decode_rows_above(int rows) override;

  const CineMetadata& metadata() const;

  struct Impl;

 private:
  explicit CineSource(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// Opens a .cine file as a FrameSource. Throws InputError naming the file for anything that is not
// a readable monochrome .cine (colour files are refused).
std::unique_ptr<FrameSource> open_cine(const std::filesystem::path& path);

// Vision Research's fixed 10-bit -> 12-bit linearisation table ("LinLUT") for packed 10-bit files.
const std::array<std::uint16_t, 1024>& cine_linlut();

// Unpacks `count` 10-bit codes (4 pixels in 5 bytes, most significant bit first) from `packed`,
// which must hold at least ceil(count * 10 / 8) bytes.
void unpack_p10(const std::uint8_t* packed, std::size_t count, std::uint16_t* out);

}  // namespace ejecta
