// `ejecta report DIR`: DIR/report.html (one self-contained page) and DIR/figures/ from what the
// tools wrote in DIR: `ejecta analyse` (results.json; diagnostics.json for the profiles and
// spectra), `ejecta batch` (summary.json; each shot's page too) or `ejecta simulate` /
// `ejecta particles` (curtain.json and the snapshots it names).
#include <iostream>
#include <memory>
#include <string>

#include "command.hpp"
#include "ejecta/report/report.hpp"

namespace {

struct Opts {
  std::string dir;
  bool no_figures = false;
  bool no_frame = false;
  bool link_only = false;
};

const bool registered = ejecta::cli::register_command(
    {"report",
     "Write DIR/report.html (figures and tables) for an analysed shot, a batch or a simulation", 15,
     [](CLI::App& sub) {
       auto opts = std::make_shared<Opts>();
       sub.footer(ejecta::cli::help_footer(
           "", {"ejecta report results/default   # after ejecta analyse "
                "data_synthetic/default/shot.toml",
                "ejecta report results/batch --link-only   # after ejecta batch "
                "data_synthetic --out results/batch"}));
       sub.add_option("DIR", opts->dir,
                      "a folder written by `ejecta analyse`, `ejecta batch`, `ejecta simulate` or "
                      "`ejecta particles`")
           ->required();
       sub.add_flag("--no-figure-files", opts->no_figures,
                    "embed the figures in the page only (no DIR/figures/)");
       sub.add_flag("--no-frame", opts->no_frame, "do not read a frame for the overlay figure");
       sub.add_flag("--link-only", opts->link_only,
                    "batch: link the shots' existing report.html instead of writing them");
       return std::function<int()>([opts] {
         ejecta::BatchReportOptions options;
         options.shot.write_figure_files = !opts->no_figures;
         options.shot.frame_overlay = !opts->no_frame;
         options.write_shot_reports = !opts->link_only;
         const ejecta::ReportSummary s = ejecta::write_report(opts->dir, options);
         for (const std::string& n : s.notes) std::cerr << "note: " << n << "\n";
         std::cout << "report: " << s.html.string() << "\n";
         return ejecta::cli::kExitOk;
       });
     }});

}  // namespace
