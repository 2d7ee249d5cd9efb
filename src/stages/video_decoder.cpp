// Loading libejecta_video.so (video_decoder.hpp).
#include "video_decoder.hpp"

#include <dlfcn.h>

#include <filesystem>
#include <vector>

#include "ejecta/core/error.hpp"

namespace ejecta {
namespace {

namespace fs = std::filesystem;

constexpr const char* kModule = "libejecta_video.so";

// Where the module may be: beside the binary holding this code (the executable, or a shared
// object such as the Python extension), then the build folder.
std::vector<fs::path> module_candidates() {
  std::vector<fs::path> out;
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  Dl_info info{};
  if (dladdr(reinterpret_cast<void*>(&make_video_decoder), &info) != 0 && info.dli_fname &&
      *info.dli_fname)
    out.push_back(fs::absolute(info.dli_fname, ec).parent_path() / kModule);
  if (!exe.empty()) out.push_back(exe.parent_path() / kModule);
#ifdef EJECTA_VIDEO_MODULE_DIR
  out.push_back(fs::path(EJECTA_VIDEO_MODULE_DIR) / kModule);
#endif
  return out;
}

struct Module {
  MakeVideoDecoder make = nullptr;
  std::string looked_in;  // the candidates, for the message when none loads
};

// Loaded once per process and kept (never unloaded: decoders may outlive any one source).
const Module& module() {
  static const Module loaded = [] {
    Module m;
    for (const fs::path& candidate : module_candidates()) {
      m.looked_in += (m.looked_in.empty() ? "" : ", ") + candidate.string();
      void* handle = dlopen(candidate.c_str(), RTLD_NOW | RTLD_LOCAL);
      if (!handle) continue;
      m.make = reinterpret_cast<MakeVideoDecoder>(dlsym(handle, kMakeVideoDecoderSymbol));
      if (m.make) break;
    }
    return m;
  }();
  return loaded;
}

}  // namespace

std::unique_ptr<VideoDecoder> make_video_decoder(const std::string& video) {
  const Module& m = module();
  if (!m.make) {
    throw InputError(video + ": reading a video needs " + kModule + ", not found in " +
                     m.looked_in);
  }
  return std::unique_ptr<VideoDecoder>(m.make());
}

}  // namespace ejecta
