// `ejecta info SOURCE [--frame I]` (docs/results.md): a frame source's metadata as JSON on stdout
// and, with --frame, one frame's statistics, so a user can check a file before analysing it.
//
// Any source open_frames() takes (directory, video, TIFF stack, .cine, .mraw); the JSON is the
// library's (source_info.hpp).
#include <iostream>
#include <memory>
#include <optional>
#include <string>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "command.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/stages/frames.hpp"
#include "ejecta/stages/source_info.hpp"

namespace {

struct Opts {
  std::string source;
  std::optional<long long> frame;
};

int run_info(const Opts& opts) {
  nlohmann::ordered_json out;
  try {
    const std::unique_ptr<ejecta::FrameSource> src = ejecta::open_frames(opts.source);
    out = ejecta::frame_source_json(*src, opts.source);
    if (opts.frame) {
      const long long i = *opts.frame;
      const std::size_t frames = src->info().frames;
      if (i < 0 || static_cast<unsigned long long>(i) >= frames)
        throw ejecta::InputError(opts.source + ": --frame " + std::to_string(i) +
                                 " is out of range (the source has " + std::to_string(frames) +
                                 " frames, 0-based)");
      const auto index = static_cast<std::size_t>(i);
      out["frame"] =
          ejecta::frame_statistics_json(src->read(index), index, src->frame_time_ms(index));
    }
  } catch (const cv::Exception& e) {
    // A codec or container OpenCV cannot read is an unreadable source, not an internal error.
    throw ejecta::InputError(opts.source + ": cannot be read (" + e.err + ")");
  }
  std::cout << out.dump(2) << "\n";
  return ejecta::cli::kExitOk;
}

const bool registered = ejecta::cli::register_command(
    {"info", "Print a frame source's metadata (and one frame's statistics) as JSON", 60,
     [](CLI::App& sub) {
       auto opts = std::make_shared<Opts>();
       sub.footer(
           ejecta::cli::help_footer("", {"ejecta info data_synthetic/default/frames",
                                         "ejecta info data_synthetic/default/frames --frame 0"}));
       sub.add_option("SOURCE", opts->source,
                      "a directory of images, a video, a TIFF stack, a .cine file, or a Photron "
                      "recording's .mraw, .cihx or .cih")
           ->required();
       sub.add_option("--frame", opts->frame, "also print frame I's statistics (0-based index)");
       return std::function<int()>([opts] { return run_info(*opts); });
     }});

}  // namespace
