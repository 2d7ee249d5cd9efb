// libFuzzer target: arbitrary text through the shot.toml parser (parse_shot). Every input must be
// accepted or refused with ejecta::InputError; a crash, a sanitizer report or another exception is
// a finding. Build and run: fuzz/run.sh shot.
#include <cstddef>
#include <cstdint>
#include <string>

#include "ejecta/core/error.hpp"
#include "ejecta/io/io.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    std::vector<std::string> warnings;
    const ejecta::Shot shot = ejecta::parse_shot(text, "/fuzz/shot.toml", &warnings);
    if (shot.lines.empty()) __builtin_trap();  // a valid shot has at least one line
  } catch (const ejecta::InputError&) {
  }
  return 0;
}
