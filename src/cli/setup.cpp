// `ejecta setup SOURCE [--out shot.toml]`: the shot's geometry found in its frames (setup.hpp),
// written as a commented shot.toml that `analyse` accepts, with an overlay PNG of what was found.
//
// Thin: parse the options, call setup_shot, write both files atomically. When the frames do not
// give a shot (no curtain, no surface, too dark, saturated, no line fits) nothing is written and
// the reason, naming the frames, is the one line of exit status 2.
#include <filesystem>
#include <iostream>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <system_error>
#include <vector>

#include "command.hpp"
#include "ejecta/core/atomic_file.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/io/setup.hpp"

namespace {

namespace fs = std::filesystem;

struct Opts {
  std::string source;
  std::string out = "shot.toml";
  std::string overlay;  // default: beside the shot.toml, <stem>_setup.png
  std::string html;     // the check page, when given
  std::optional<double> mm_per_px, interval_ms, first_ms, crater_mm, focal_px;
  std::string principal;  // X,Y
  std::string scale;      // X1,Y1,X2,Y2=MM
  std::string heights;    // 60,80,100
  int samples = 128;
};

std::vector<double> numbers(const std::string& text, const std::string& option) {
  std::vector<double> out;
  std::stringstream s(text);
  std::string item;
  while (std::getline(s, item, ',')) {
    try {
      std::size_t used = 0;
      out.push_back(std::stod(item, &used));
      if (used != item.size()) throw std::invalid_argument(item);
    } catch (const std::exception&) {
      throw ejecta::InputError(option + ": '" + item + "' is not a number");
    }
  }
  return out;
}

ejecta::SetupOptions::KnownLength known_length(const std::string& text) {
  const auto eq = text.find('=');
  const std::vector<double> xy =
      eq == std::string::npos ? std::vector<double>{} : numbers(text.substr(0, eq), "--scale");
  if (xy.size() != 4)
    throw ejecta::InputError(
        "--scale: expected X1,Y1,X2,Y2=MM (two image points in px and the "
        "length between them in mm), got '" +
        text + "'");
  ejecta::SetupOptions::KnownLength k;
  k.from_px = {xy[0], xy[1]};
  k.to_px = {xy[2], xy[3]};
  const std::vector<double> mm = numbers(text.substr(eq + 1), "--scale");
  if (mm.size() != 1 || !(mm[0] > 0.0))
    throw ejecta::InputError("--scale: the length after '=' must be one number of mm > 0");
  k.mm = mm[0];
  return k;
}

int run_setup(const Opts& opts) {
  ejecta::SetupOptions o;
  o.mm_per_px = opts.mm_per_px;
  if (!opts.scale.empty()) o.known_length = known_length(opts.scale);
  if (o.mm_per_px && o.known_length)
    throw ejecta::InputError("--mm-per-px and --scale: give one of them, not both");
  o.focal_px = opts.focal_px;
  if (!opts.principal.empty()) {
    const std::vector<double> xy = numbers(opts.principal, "--principal-px");
    if (xy.size() != 2) throw ejecta::InputError("--principal-px: expected X,Y in px");
    o.principal_px = cv::Point2d(xy[0], xy[1]);
  }
  o.interval_ms = opts.interval_ms;
  o.first_ms = opts.first_ms;
  o.crater_diameter_mm = opts.crater_mm;
  if (!opts.heights.empty()) o.heights_mm = numbers(opts.heights, "--heights-mm");
  o.samples = opts.samples;
  o.shot_toml = opts.out;
  const fs::path overlay =
      opts.overlay.empty()
          ? fs::path(opts.out).replace_filename(fs::path(opts.out).stem().string() + "_setup.png")
          : fs::path(opts.overlay);
  o.overlay_name = overlay.filename().string();
  o.check_page = !opts.html.empty();

  const ejecta::SetupResult r = ejecta::setup_shot(opts.source, o);
  if (r.status != "ok") throw ejecta::InputError(opts.source + ": " + r.message);

  std::error_code ec;
  for (const fs::path& p : {fs::path(opts.out), overlay, fs::path(opts.html)})
    if (p.has_parent_path()) fs::create_directories(p.parent_path(), ec);
  ejecta::write_file_atomic(overlay, std::string(r.overlay_png.begin(), r.overlay_png.end()));
  if (!opts.html.empty()) ejecta::write_file_atomic(opts.html, r.check_page_html);
  ejecta::write_file_atomic(opts.out, r.shot_toml);
  std::cout << "wrote " << opts.out << " (impact point [" << r.impact_px.x << ", " << r.impact_px.y
            << "] px, half-angle " << r.half_angle_deg << " deg, " << r.lines.size()
            << " line(s), frames " << r.first_frame << " .. " << r.last_frame << ") and "
            << overlay.string() << (opts.html.empty() ? "" : " and " + opts.html) << "\n";
  return ejecta::cli::kExitOk;
}

const bool registered = ejecta::cli::register_command(
    {"setup", "Find a shot's geometry in its frames and write a shot.toml for analyse", 15,
     [](CLI::App& sub) {
       auto opts = std::make_shared<Opts>();
       sub.footer(ejecta::cli::help_footer(
           "Needs a scale (--mm-per-px or --scale) and, for a source without frame times, "
           "--interval-ms and --first-ms.",
           {"ejecta setup data_synthetic/default/frames --mm-per-px 1.27 --interval-ms 2 "
            "--first-ms 30 --crater-mm 200 --out results/setup/shot.toml"}));
       sub.add_option("SOURCE", opts->source,
                      "the frames: a directory of images, a video, a TIFF stack, a .cine, or a "
                      "Photron .mraw/.cihx/.cih")
           ->required();
       sub.add_option("--out", opts->out, "the shot.toml to write (default shot.toml)");
       sub.add_option("--overlay", opts->overlay,
                      "the overlay PNG (default <out stem>_setup.png beside the shot.toml)");
       sub.add_option("--html", opts->html,
                      "also write a check page: the frames with the geometry, the impact point "
                      "and lines draggable, the shot.toml following them");
       sub.add_option("--mm-per-px", opts->mm_per_px, "scale on the plane of the curtain's axis");
       sub.add_option("--scale", opts->scale,
                      "scale from a known length: X1,Y1,X2,Y2=MM (two image points, px)");
       sub.add_option("--focal-px", opts->focal_px,
                      "a perspective camera's focal length (default: an orthographic camera)")
           ->check(CLI::PositiveNumber);
       sub.add_option("--principal-px", opts->principal,
                      "a perspective camera's principal point X,Y (default: the image centre)");
       sub.add_option("--interval-ms", opts->interval_ms, "time between frames (ms)");
       sub.add_option("--first-ms", opts->first_ms, "time of frame 0 after the impact (ms)");
       sub.add_option("--crater-mm", opts->crater_mm,
                      "final crater diameter (default: estimated from the base radius)");
       sub.add_option("--heights-mm", opts->heights,
                      "line heights above the surface, e.g. 60,80,100 (default: chosen)");
       sub.add_option("--samples", opts->samples, "samples per line (default 128)")
           ->check(CLI::Range(8, 100000));
       return std::function<int()>([opts] { return run_setup(*opts); });
     }});

}  // namespace
