// libFuzzer target: arbitrary bytes as an image file through the frame loader (open_frames, then
// read and to_grey of the first and last frames). The bytes are written to a file whose name
// picks the decoder by its first byte (PNG, TIFF, PGM, BMP, .cine). Every input must be read or
// refused with ejecta::InputError. Build and run: fuzz/run.sh frames.
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <string>

#include "ejecta/core/error.hpp"
#include "ejecta/stages/frames.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size < 1) return 0;
  static const char* kinds[] = {".png", ".tif", ".pgm", ".bmp", ".cine"};
  const auto dir = std::filesystem::temp_directory_path() / ("ejecta_frames_fuzz_" + std::to_string(getpid()));
  std::filesystem::create_directories(dir);
  const auto file = dir / (std::string("input") + kinds[data[0] % 5]);
  {
    std::ofstream out(file, std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(data + 1), static_cast<std::streamsize>(size - 1));
  }
  try {
    auto frames = ejecta::open_frames(file);
    if (frames->size() > 0) {
      (void)ejecta::to_grey(frames->read(0));
      (void)ejecta::to_grey(frames->read(frames->size() - 1));
    }
  } catch (const ejecta::InputError&) {
  }
  return 0;
}
