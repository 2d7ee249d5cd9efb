// libFuzzer target: arbitrary bytes through the Photron MRAW parser (MrawSource::from_bytes, no
// file). An input is a header and frame data in one: a 16-bit little-endian length L, then L
// bytes of header (.cihx or .cih, recognised from its bytes), then the .mraw's bytes. Every input
// must either be refused with ejecta::InputError or be read; anything else is a finding.
// Build and run: fuzz/run.sh mraw. Seeds: fuzz/make_mraw_seeds.py.
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "ejecta/core/error.hpp"
#include "ejecta/stages/mraw.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size < 2) return 0;
  const std::size_t header_bytes = std::min<std::size_t>(data[0] | (data[1] << 8), size - 2);
  const std::vector<std::uint8_t> header(data + 2, data + 2 + header_bytes);
  std::vector<std::uint8_t> frames(data + 2 + header_bytes, data + size);
  try {
    auto src = ejecta::MrawSource::from_bytes(header, std::move(frames), "fuzz.mraw");
    const std::size_t n = src->size();
    for (std::size_t i = 0; i < std::min<std::size_t>(n, 3); ++i) {
      const cv::Mat m = src->read(i);
      (void)src->frame_time_ms(i);
      if (m.rows != src->info().height || m.cols != src->info().width) __builtin_trap();
    }
    if (n > 3) (void)src->read(n - 1);
    (void)src->read(n);  // out of range: must throw InputError
    __builtin_trap();
  } catch (const ejecta::InputError&) {
  }
  return 0;
}
