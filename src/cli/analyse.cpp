// `ejecta analyse SHOT.toml [--out DIR]` (docs/results.md): theta_c per window for every line.
//
// Thin: load the shot (warnings to stderr), analyse it, then write DIR/results.json and
// DIR/results.csv and print the table. DIR is created only after the analysis succeeded, so a
// run that fails on bad input (exit 2) leaves no results.json and no new folder behind.
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <string>
#include <system_error>
#include <vector>

#include "command.hpp"
#include "ejecta/analysis/analysis.hpp"
#include "ejecta/core/progress.hpp"
#include "ejecta/io/io.hpp"
#include "ejecta/report/report.hpp"
#include "ejecta/stages/frames.hpp"

namespace {

namespace fs = std::filesystem;

struct Opts {
  std::string shot;
  std::string out;  // default: results/<shot name> under the current directory
  bool quiet = false;
  bool diagnostics = false;
  bool report = false;  // also DIR/report.html (implies diagnostics)
  int threads = 0;      // frame decoding; 0 = all cores
};

// The files write_results makes; removed when a run fails so none of them is mistaken for its.
int run_analyse(const Opts& opts) {
  std::vector<std::string> warnings;
  ejecta::Shot shot;
  try {
    shot = ejecta::load_shot(opts.shot, &warnings);
  } catch (...) {
    if (!opts.out.empty()) ejecta::remove_results(opts.out);
    throw;
  }
  if (!opts.quiet) {
    for (const std::string& w : warnings) std::cerr << "warning: " << w << "\n";
  }
  shot.analysis.keep_diagnostics =
      shot.analysis.keep_diagnostics || opts.diagnostics || opts.report;
  const fs::path dir = opts.out.empty() ? fs::path("results") / shot.name : fs::path(opts.out);

  // A bar with ETA only for a person watching a terminal; a one-line summary otherwise.
  std::unique_ptr<ejecta::Progress> bar;
  ejecta::ProgressCallback progress;
  if (!opts.quiet) {
    progress = [&bar](std::size_t done, std::size_t all) {
      if (!bar) bar = std::make_unique<ejecta::Progress>("frames", all);
      bar->update(done);
    };
  }
  ejecta::AnalysisResult result;
  ejecta::Provenance provenance;
  try {
    // The frames' fingerprint from the source the analysis reads (opened once).
    const auto frames = ejecta::open_frames(shot.source);
    provenance = ejecta::shot_provenance(shot, frames->info());
    ejecta::ReadOptions reading;
    reading.threads = opts.threads;  // 0: one per core
    result = ejecta::analyse_shot(shot, *frames, progress, reading);
    if (bar) bar->finish();
  } catch (...) {
    // docs/results.md: no results.json at all when the run failed, not even an earlier run's.
    ejecta::remove_results(dir);
    throw;
  }

  std::error_code ec;
  const bool existed = fs::exists(dir, ec);
  try {
    ejecta::write_results(result, shot, dir, provenance);
  } catch (...) {
    if (existed) {
      ejecta::remove_results(dir);
    } else {
      fs::remove_all(dir, ec);  // a folder this run created holds only this run's files
    }
    throw;
  }
  if (!opts.quiet) std::cout << ejecta::results_table(result);
  std::cout << "results: " << (dir / "results.json").string() << "\n";
  if (opts.report) {
    // From the files just written, so the page shows exactly what results.json holds.
    const ejecta::ReportSummary report = ejecta::write_shot_report(dir);
    if (!opts.quiet) {
      for (const std::string& n : report.notes) std::cerr << "note: " << n << "\n";
    }
    std::cout << "report: " << report.html.string() << "\n";
  }
  return ejecta::cli::kExitOk;
}

const bool registered = ejecta::cli::register_command(
    {"analyse", "Measure theta_c in a shot's frames (SHOT.toml -> DIR/results.json)", 10,
     [](CLI::App& sub) {
       auto opts = std::make_shared<Opts>();
       sub.footer(ejecta::cli::help_footer(
           "", {"ejecta analyse data_synthetic/default/shot.toml --out results/default",
                "ejecta analyse data_synthetic/default/shot.toml --report   # and "
                "results/default/report.html"}));
       sub.add_option("SHOT", opts->shot, "the shot's shot.toml")->required();
       sub.add_option("--out", opts->out, "output folder (default: results/<shot name>)");
       sub.add_flag("--quiet,-q", opts->quiet, "print only where the results went");
       sub.add_option(
              "--threads", opts->threads,
              "threads decoding frames (default 0 = all cores; results do not depend on it)")
           ->check(CLI::NonNegativeNumber);
       sub.add_flag("--diagnostics", opts->diagnostics,
                    "keep per-window profiles and spectra (DIR/diagnostics.json)");
       sub.add_flag("--report", opts->report,
                    "also write DIR/report.html and DIR/figures/ (implies --diagnostics)");
       return std::function<int()>([opts] { return run_analyse(*opts); });
     }});

}  // namespace
