// libFuzzer target: arbitrary bytes through the .cine parser (CineSource::from_bytes, no file).
// Every input must either be refused with ejecta::InputError or be read; anything else (a crash,
// a sanitizer report, another exception, an allocation beyond -rss_limit_mb) is a finding.
// Build and run: fuzz/run.sh.
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "ejecta/core/error.hpp"
#include "ejecta/stages/cine.hpp"

namespace {

void exercise(const std::uint8_t* data, std::size_t size, const ejecta::CineOptions& options) {
  try {
    auto src = ejecta::CineSource::from_bytes(std::vector<std::uint8_t>(data, data + size),
                                              "fuzz.cine", options);
    const std::size_t n = src->size();
    // The first frames and the last: enough to reach every decode path without making a long
    // input cost more than its bytes.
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
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  exercise(data, size, {});
  ejecta::CineOptions all;
  all.linearise_packed10 = true;
  all.raw_colour = true;
  exercise(data, size, all);
  return 0;
}
