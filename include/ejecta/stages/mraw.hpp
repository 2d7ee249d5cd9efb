// Photron FASTCAM recordings: a raw frame file `.mraw` with its header, `.cihx` (XML) or `.cih`
// (text), read frame by frame.
//
// Layout read:
//   .cihx: a text line, "CIHX" and a binary preamble, then an XML document <cih> ... </cih>; the
//          fields are found by their element path (imageDataInfo/resolution/width, ...).
//   .cih:  text lines `Key : Value` ("Image Width : 1024"); '#' lines are comments.
//   .mraw: the frames one after another, rows top to bottom, no padding, no per-frame header:
//     - 8-bit:  one byte per pixel;
//     - 16-bit: one little-endian word per pixel, `effectiveBit/depth` of its bits significant,
//               the low ones (side Lower) or the high ones (side Higher);
//     - 12-bit packed: two pixels in three bytes, most significant bits first
//               (p0 = b0 << 4 | b1 >> 4, p1 = (b1 & 0x0F) << 8 | b2).
//
// What read(i) returns (as for a .cine): one channel, row 0 at the top, x to the right; CV_8U for
// 8-bit files, CV_16U holding the codes otherwise. Side Higher words are shifted down to their
// effective bits, so a code always lies in [0, 2^bits_used - 1].
//
// Frame numbers and times: the header's startFrame is the first saved frame's number relative to
// the trigger, counted in recorded frames, and one frame in skipFrame was saved. Frame i is the
// camera's frame startFrame + i * skipFrame, taken (startFrame + i * skipFrame) / recordRate
// after the trigger; info().frame_rate_hz = recordRate / skipFrame is the rate of the frames IN
// THE FILE, and info().trigger_ms frame 0's time. As for a .cine, these times are relative to the
// camera's trigger, not to the impact.
//
// Refused with InputError (one line naming the file): colour recordings (colorInfo type Color, a
// 24-bit depth, or a Raw Bayer sensor: a camera whose type code ends in "C", e.g. "1100K-C"),
// file formats other than MRaw, bit depths other than 8, 12 (packed) and 16, a header without a
// needed field, and a .mraw whose size is not the header's frames times the frame's bytes
// (truncated, or holding frames the header does not describe).
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "ejecta/stages/frames.hpp"

namespace ejecta {

// What the header says beyond FrameInfo.
struct MrawMetadata {
  std::string header_format;  // "cihx" or "cih"
  std::filesystem::path header_path;
  std::filesystem::path data_path;
  std::string camera_model;     // deviceName / Camera Type, empty when absent
  std::string colour_type;      // colorInfo type as written: "Mono" or "Raw"
  int colour_bit = 0;           // bits stored per pixel: 8, 12 (packed) or 16
  int effective_bits = 0;       // effectiveBit depth
  bool effective_high = false;  // effectiveBit side Higher (codes shifted down on read)
  double record_rate_hz = 0.0;  // recordRate: frames per second at recording
  long long start_frame = 0;    // startFrame: the first saved frame's number (trigger = 0)
  long long skip_frame = 1;     // skipFrame: one frame saved every skip_frame recorded
  std::optional<long long> recorded_frames;   // recordedFrame / Original Total Frame
  std::optional<double> shutter_speed_per_s;  // shutterSpeed, 1/s (exposure = 1 / this)
};

class MrawSource final : public FrameSource {
 public:
  // `path` is the .cihx, the .cih or the .mraw: the other file of the pair has the same name
  // with the other extension (a .mraw looks for its .cihx first, then its .cih).
  static std::unique_ptr<MrawSource> open(const std::filesystem::path& path);
  // The same parser over a header and frame data in memory (`name` appears in messages); the
  // header's kind (XML or text) is recognised from its bytes. Used by the fuzzer and tests.
  static std::unique_ptr<MrawSource> from_bytes(const std::vector<std::uint8_t>& header,
                                                std::vector<std::uint8_t> data, std::string name);
  ~MrawSource() override;

  const FrameInfo& info() const override;
  cv::Mat read(std::size_t i) override;
  std::string frame_name(std::size_t i) const override;
  std::optional<double> frame_time_ms(std::size_t i) const override;
  // Reads and unpacks only the rows above `rows` (the rest 0); -1: whole frames.
  void decode_rows_above(int rows) override;

  const MrawMetadata& metadata() const;

  struct Impl;

 private:
  explicit MrawSource(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// True for the extensions MrawSource::open() takes (.mraw, .cihx, .cih; any case).
bool is_mraw_extension(const std::filesystem::path& path);

// Unpacks `count` 12-bit codes (two pixels in three bytes, most significant bits first) from
// `packed`, which must hold at least ceil(count * 3 / 2) bytes.
void unpack_p12(const std::uint8_t* packed, std::size_t count, std::uint16_t* out);

}  // namespace ejecta
