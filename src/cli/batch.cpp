// `ejecta batch MANIFEST --out DIR` (docs/results.md): re-analyses many shots; see
// ejecta/io/batch.hpp.
//
// Thin: parse the options, load the manifest, run (or merge), print progress on a terminal
// (ejecta::Progress: a bar with the batch's own ETA and the failures so far) and one summary line
// always; with --report, DIR/report.html and each shot's page at the end. Exit 0 when every shot
// succeeded, 3 when some failed (listed in DIR/failures.csv), 2 for bad input to the batch itself
// (manifest, options, duplicate names).
#include <cmath>
#include <cstdio>
#include <iostream>
#include <memory>
#include <mutex>
#include <sstream>
#include <string>
#include <vector>

#include "command.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/core/progress.hpp"
#include "ejecta/io/batch.hpp"
#include "ejecta/report/report.hpp"

namespace {

struct Opts {
  std::string manifest;
  std::string out;
  int jobs = 0;
  bool force = false;
  std::string range = "0.3,0.8";
  std::string shard = "0/1";
  std::vector<std::string> merge;
  bool quiet = false;
  bool report = false;
  bool diagnostics = false;
};

ejecta::TauRange parse_range(const std::string& text) {
  ejecta::TauRange r;
  const auto comma = text.find(',');
  bool ok = comma != std::string::npos;
  if (ok) {
    try {
      std::size_t a = 0, b = 0;
      r.lo = std::stod(text.substr(0, comma), &a);
      r.hi = std::stod(text.substr(comma + 1), &b);
      ok = a == comma && b == text.size() - comma - 1;
    } catch (const std::exception&) {
      ok = false;
    }
  }
  if (!ok || !std::isfinite(r.lo) || !std::isfinite(r.hi) || !(r.lo < r.hi)) {
    throw ejecta::InputError("--range " + text + ": expected LO,HI with LO < HI (e.g. 0.3,0.8)");
  }
  return r;
}

void parse_shard(const std::string& text, int* index, int* count) {
  const auto slash = text.find('/');
  bool ok = slash != std::string::npos;
  if (ok) {
    try {
      std::size_t a = 0, b = 0;
      *index = std::stoi(text.substr(0, slash), &a);
      *count = std::stoi(text.substr(slash + 1), &b);
      ok = a == slash && b == text.size() - slash - 1;
    } catch (const std::exception&) {
      ok = false;
    }
  }
  if (!ok || *count < 1 || *index < 0 || *index >= *count) {
    throw ejecta::InputError("--shard " + text + ": expected i/n with 0 <= i < n (e.g. 0/4)");
  }
}

int run_batch_command(const Opts& opts) {
  if (opts.out.empty()) throw ejecta::InputError("--out DIR is required");
  ejecta::BatchResult result;
  if (!opts.merge.empty()) {
    if (!opts.manifest.empty()) {
      throw ejecta::InputError("--merge takes shard folders, not a MANIFEST (got " + opts.manifest +
                               ")");
    }
    std::vector<std::filesystem::path> dirs(opts.merge.begin(), opts.merge.end());
    result = ejecta::merge_batches(dirs, opts.out);
  } else {
    if (opts.manifest.empty()) throw ejecta::InputError("MANIFEST is required (or --merge DIR...)");
    ejecta::BatchOptions options;
    options.jobs = opts.jobs;
    options.force = opts.force;
    options.keep_diagnostics = opts.diagnostics || opts.report;
    options.range = parse_range(opts.range);
    parse_shard(opts.shard, &options.shard_index, &options.shard_count);
    if (opts.jobs < 0) throw ejecta::InputError("--jobs must be >= 0 (0 = all cores)");
    // The bar only for a person watching a terminal (Progress draws nothing otherwise); the
    // summary line is ours (result.brief()), so the bar is cleared, not finished.
    auto bar = std::make_shared<ejecta::Progress>("shots", 0, opts.quiet);
    auto bar_mutex = std::make_shared<std::mutex>();
    options.progress = [bar, bar_mutex](const ejecta::BatchProgress& p) {
      const std::lock_guard<std::mutex> lock(*bar_mutex);
      if (!bar->drawing()) return;
      if (bar->total() != p.total) bar->reset_total(p.total);
      bar->update(p.done,
                  "failed " + std::to_string(p.failed) + ", skipped " + std::to_string(p.skipped),
                  p.eta_s.value_or(-1.0));  // -1: "ETA --" until a shot was analysed
    };
    if (!opts.quiet) {
      options.warning = [bar, bar_mutex](const std::string& w) {
        const std::lock_guard<std::mutex> lock(*bar_mutex);
        std::fprintf(stderr, "%swarning: %s\n", bar->drawing() ? "\r\033[K" : "", w.c_str());
      };
    }
    const ejecta::Manifest manifest = ejecta::load_manifest(opts.manifest);
    result = ejecta::run_batch(manifest, opts.out, options);
    bar->clear();
  }
  if (!opts.quiet) {
    for (const ejecta::BatchFailure& f : result.failures) {
      std::cerr << "failed: " << f.shot << ": " << f.reason << "\n";
    }
  }
  const std::filesystem::path out(opts.out);
  std::cout << result.brief() << "; summary " << (out / "summary.csv").string();
  if (result.failed > 0) std::cout << ", failures " << (out / "failures.csv").string();
  std::cout << "\n";
  if (opts.report) {
    const ejecta::ReportSummary report = ejecta::write_batch_report(out);
    if (!opts.quiet) {
      for (const std::string& n : report.notes) std::cerr << "note: " << n << "\n";
      std::cout << "report: " << report.html.string() << "\n";
    }
  }
  return result.failed > 0 ? ejecta::kBatchExitSomeFailed : ejecta::cli::kExitOk;
}

const bool registered = ejecta::cli::register_command(
    {"batch", "Re-analyse many shots (MANIFEST -> DIR/<shot>/, DIR/summary.csv); resumes", 15,
     [](CLI::App& sub) {
       auto opts = std::make_shared<Opts>();
       sub.footer(ejecta::cli::help_footer(
           "MANIFEST: a TOML file (shots = [globs], [override], [[shot]] path + override) or a "
           "folder searched for shot.toml files.\nExit status: 0 all shots succeeded; 3 some "
           "failed (DIR/failures.csv: shot,file,reason); 2 bad input to the batch itself.",
           {"ejecta batch data_synthetic --out results/batch",
            "ejecta batch data_synthetic --out results/batch --report   # and "
            "results/batch/report.html"}));
       sub.add_option("MANIFEST", opts->manifest, "manifest TOML or a folder of shots");
       sub.add_option("--out", opts->out, "output folder: DIR/<shot>/, summary.csv, summary.json")
           ->required();
       sub.add_option("--jobs,-j", opts->jobs, "parallel shots (default 0 = all cores)");
       sub.add_flag("--force", opts->force, "redo shots whose results are complete");
       sub.add_option("--range", opts->range, "t/tau range LO,HI of the summary (default 0.3,0.8)");
       sub.add_option("--shard", opts->shard,
                      "i/n: only the shots at positions i, i+n, ... by name (default 0/1)");
       sub.add_option("--merge", opts->merge, "combine these shard folders' summaries into --out")
           ->expected(1, -1);
       sub.add_flag("--quiet,-q", opts->quiet, "print only the summary line");
       sub.add_flag("--diagnostics", opts->diagnostics,
                    "keep each shot's profiles and spectra (DIR/<shot>/diagnostics.json)");
       sub.add_flag("--report", opts->report,
                    "also write DIR/report.html (summary, theta_c of every shot, failures) and "
                    "each shot's DIR/<shot>/report.html (implies --diagnostics)");
       return std::function<int()>([opts] { return run_batch_command(*opts); });
     }});

}  // namespace
