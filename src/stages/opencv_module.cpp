// Loading libejecta_opencv.so (opencv_module.hpp).
#include "opencv_module.hpp"

#include <dlfcn.h>

#include <filesystem>
#include <vector>

#include "ejecta/core/error.hpp"

namespace ejecta {
namespace {

namespace fs = std::filesystem;

constexpr const char* kModule = "libejecta_opencv.so";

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
#ifdef EJECTA_OPENCV_MODULE_DIR
  out.push_back(fs::path(EJECTA_OPENCV_MODULE_DIR) / kModule);
#endif
  return out;
}

struct Module {
  MakeVideoDecoder make_video = nullptr;
  ReadImagePage read_page = nullptr;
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
      m.make_video = reinterpret_cast<MakeVideoDecoder>(dlsym(handle, kMakeVideoDecoderSymbol));
      m.read_page = reinterpret_cast<ReadImagePage>(dlsym(handle, kReadImagePageSymbol));
      if (m.make_video && m.read_page) break;
      m.make_video = nullptr;
      m.read_page = nullptr;
    }
    return m;
  }();
  return loaded;
}

const Module& module_for(const std::string& file, const char* what) {
  const Module& m = module();
  if (!m.make_video)
    throw InputError(file + ": reading " + what + " needs " + kModule + ", not found in " +
                     m.looked_in);
  return m;
}

}  // namespace

std::unique_ptr<VideoDecoder> make_video_decoder(const std::string& video) {
  return std::unique_ptr<VideoDecoder>(module_for(video, "a video").make_video());
}

cv::Mat read_image_page_with_opencv(const std::string& file, int page) {
  cv::Mat out;
  std::string error;
  if (!module_for(file, "this image").read_page(file, page, out, error))
    throw InputError(file + ": cannot be read as an image (" + error + ")");
  return out;
}

}  // namespace ejecta
