// `ejecta report DIR`: DIR/report.html (one self-contained page) and DIR/figures/ from what
// `ejecta analyse` wrote there (results.json; diagnostics.json for the profiles and spectra).
#include <iostream>
#include <memory>
#include <string>

#include "command.hpp"
#include "ejecta/report.hpp"

namespace {

struct Opts {
  std::string dir;
  bool no_figures = false;
  bool no_frame = false;
};

const bool registered = ejecta::cli::register_command(
    {"report", "Write DIR/report.html (figures, table of windows, settings) from DIR/results.json",
     15, [](CLI::App& sub) {
       auto opts = std::make_shared<Opts>();
       sub.add_option("DIR", opts->dir, "a folder written by `ejecta analyse`")->required();
       sub.add_flag("--no-figure-files", opts->no_figures,
                    "embed the figures in the page only (no DIR/figures/)");
       sub.add_flag("--no-frame", opts->no_frame, "do not read a frame for the overlay figure");
       return std::function<int()>([opts] {
         ejecta::ReportOptions options;
         options.write_figure_files = !opts->no_figures;
         options.frame_overlay = !opts->no_frame;
         const ejecta::ReportSummary s = ejecta::write_shot_report(opts->dir, options);
         for (const std::string& n : s.notes) std::cerr << "note: " << n << "\n";
         std::cout << "report: " << s.html.string() << "\n";
         return ejecta::cli::kExitOk;
       });
     }});

}  // namespace
