// Placeholder until the .cine reader lands: refuses every file with a clear message.
#include "ejecta/cine.hpp"

#include "ejecta/error.hpp"

namespace ejecta {

std::unique_ptr<FrameSource> open_cine(const std::filesystem::path& path) {
  throw InputError(path.string() + ": .cine files are not supported yet");
}

}  // namespace ejecta
