// libFuzzer target: arbitrary bytes as an image file through the frame loader (open_frames, then
// read and to_grey of the first and last frames, whole and with a row limit). The bytes are
// written to a file whose name picks the decoder by its first byte (PNG, TIFF, PGM, BMP, .cine),
// which also picks the row limit. A PNG's chunk CRCs are set right before it is written, so that
// mutations reach the header, the compressed data and the filters rather than stopping at a CRC.
// Every input must be read or refused with ejecta::InputError. Build and run: fuzz/run.sh frames.
#include <unistd.h>
#include <zlib.h>

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "ejecta/core/error.hpp"
#include "ejecta/stages/frames.hpp"

namespace {

// Rewrites the CRC of every whole chunk after the 8-byte signature.
void fix_png_crcs(std::vector<std::uint8_t>& b) {
  std::size_t at = 8;
  while (at + 12 <= b.size()) {
    const std::size_t n = (std::size_t{b[at]} << 24) | (std::size_t{b[at + 1]} << 16) |
                          (std::size_t{b[at + 2]} << 8) | b[at + 3];
    if (n > b.size() - at - 12) return;
    const auto crc =
        static_cast<std::uint32_t>(crc32(0, b.data() + at + 4, static_cast<uInt>(n + 4)));
    for (int k = 0; k < 4; ++k) b[at + 8 + n + k] = static_cast<std::uint8_t>(crc >> (24 - 8 * k));
    at += 12 + n;
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size < 1) return 0;
  static const char* kinds[] = {".png", ".tif", ".pgm", ".bmp", ".cine"};
  const auto dir =
      std::filesystem::temp_directory_path() / ("ejecta_frames_fuzz_" + std::to_string(getpid()));
  std::filesystem::create_directories(dir);
  const auto file = dir / (std::string("input") + kinds[data[0] % 5]);
  {
    std::vector<std::uint8_t> bytes(data + 1, data + size);
    if (data[0] % 5 == 0) fix_png_crcs(bytes);
    std::ofstream out(file, std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(bytes.data()),
              static_cast<std::streamsize>(bytes.size()));
  }
  try {
    auto frames = ejecta::open_frames(file);
    if (frames->size() > 0) {
      (void)ejecta::to_grey(frames->read(0));
      (void)ejecta::to_grey(frames->read(frames->size() - 1));
      frames->decode_rows_above(data[0] / 5 % 16);
      (void)ejecta::to_grey(frames->read(0));
    }
  } catch (const ejecta::InputError&) {
  }
  return 0;
}
