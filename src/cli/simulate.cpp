// `ejecta simulate SCENE.toml --out DIR` (docs/results.md): run_simulation (simulation.hpp) runs
// the embedded DEM (or the kinematic curtain), writes LIGGGHTS `dump custom` snapshots at the
// scene's times, analyses each as it is written (docs/method.md 12, the same code as `ejecta
// particles`) and writes DIR/curtain.json with the performance counters; --report adds
// DIR/report.html. While it runs DIR/checkpoint.state(.json) holds a checkpoint: the same command
// after a stop resumes from it (curtain.json "resumed"). `ejecta simulate SCENE.toml
// --export-liggghts DIR` writes the equivalent LIGGGHTS 3.8 deck
// (include/ejecta/dem/liggghts_deck.hpp) to DIR and exits without simulating.
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <functional>
#include <iostream>
#include <memory>

#include "command.hpp"
#include "ejecta/analysis/simulation.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/dem/liggghts_deck.hpp"
#include "ejecta/dem/scene.hpp"
#include "ejecta/report/report.hpp"

namespace {

struct Opts {
  std::string scene;
  std::string out;
  std::string export_liggghts;
  int threads = 0;
  bool report = false;
  bool no_checkpoint = false;
  bool crater_from_bed = false;
  double checkpoint_every_s = 300.0;
  double progress_every_s = 60.0;  // between progress lines when stderr is not a terminal
};

int export_deck(const Opts& o) {
  const ejecta::dem::Scene scene = ejecta::dem::load_scene(o.scene);
  std::vector<std::string> notes;
  const auto file = ejecta::dem::write_liggghts_deck(scene, o.export_liggghts, {}, &notes);
  for (const std::string& n : notes) std::fprintf(stderr, "note: %s\n", n.c_str());
  std::fprintf(stderr, "ejecta simulate: wrote %s (run it there: mpirun -np N liggghts -in %s)\n",
               file.string().c_str(), file.filename().string().c_str());
  return ejecta::cli::kExitOk;
}

// Progress on stderr: rewritten in place on a terminal, a line every `every` seconds into a log.
// The ETA is from the pace of simulated time since this run first reported the phase, so a
// resumed run or a phase run in checkpoint slices gets its own.
std::function<void(const ejecta::dem::Progress&)> progress_printer(bool tty, double every_s) {
  struct Pace {
    std::string phase;
    double t0 = 0.0;
    std::chrono::steady_clock::time_point wall0, last_line;
  };
  auto pace = std::make_shared<Pace>();
  const auto every = std::chrono::duration<double>(every_s);
  return [pace, tty, every](const ejecta::dem::Progress& p) {
    const auto now = std::chrono::steady_clock::now();
    if (pace->phase != p.phase) {
      *pace = {p.phase, p.t, now, now};
      if (!tty && every.count() > 0.0) return;  // a log's first line after `every` of the phase
    }
    if (!tty && now - pace->last_line < every) return;
    pace->last_line = now;
    const double wall = std::chrono::duration<double>(now - pace->wall0).count();
    const double done = p.t - pace->t0;
    char eta[32] = "?";
    if (done > 0.0 && wall > 0.0) {
      const double left = std::max(0.0, p.end - p.t) * wall / done;
      if (left < 120.0)
        std::snprintf(eta, sizeof eta, "%.0f s", left);
      else
        std::snprintf(eta, sizeof eta, "%.0f min", left / 60.0);
    }
    char asleep[32] = "";
    if (p.asleep_fraction >= 0.0)
      std::snprintf(asleep, sizeof asleep, ", %.0f %% asleep", 100.0 * p.asleep_fraction);
    std::fprintf(stderr,
                 "%s%s: step %ld, %.4f / %.4f s simulated, %.3g particle-steps/s%s, ETA %s%s%s",
                 tty ? "\r" : "", p.phase.c_str(), p.steps, p.t, p.end, p.particle_steps_per_s,
                 asleep, p.until_at_rest ? "at most " : "", eta, tty ? "   " : "\n");
    std::fflush(stderr);
  };
}

int run(const Opts& o) {
  if (!o.export_liggghts.empty()) return export_deck(o);
  if (o.out.empty())
    throw ejecta::InputError("--out DIR is required (or --export-liggghts DIR)");
  const bool tty = isatty(fileno(stderr));
  ejecta::SimulateOptions so;
  so.scene = o.scene;
  so.out_dir = o.out;
  so.threads = o.threads;
  so.checkpoint = !o.no_checkpoint;
  so.checkpoint_every_s = o.checkpoint_every_s;
  so.crater_from_bed = o.crater_from_bed;
  so.on_progress = progress_printer(tty, o.progress_every_s);
  if (!tty) so.progress_every_s = std::min(so.progress_every_s, o.progress_every_s);
  const ejecta::SimulationResult res = ejecta::run_simulation(so);
  if (tty) std::fprintf(stderr, "\n");
  for (const std::string& w : res.run.warnings)
    std::cerr << "ejecta simulate: warning: " << w << "\n";
  if (res.run.status == "refused") throw ejecta::InputError(o.scene + ": " + res.run.message);
  std::cerr << "ejecta simulate: " << ejecta::simulation_summary(res) << "\n";
  if (o.report) {
    const ejecta::ReportSummary r = ejecta::write_simulation_report(o.out);
    for (const std::string& n : r.notes) std::cerr << "ejecta simulate: note: " << n << "\n";
    std::cout << "report: " << r.html.string() << "\n";
  }
  return res.run.status == "ok" ? ejecta::cli::kExitOk : 1;
}

const bool registered = ejecta::cli::register_command(
    {"simulate", "Run the embedded DEM on a scene (snapshots + curtain.json)", 40,
     [](CLI::App& sub) {
       auto opts = std::make_shared<Opts>();
       sub.footer(ejecta::cli::help_footer(
           "Exit status: 0 when the run finished, 1 when it stopped on non-finite values, 2 for "
           "bad input.",
           {"ejecta simulate scenes/dem/small_impact.toml --out results/small_impact --report",
            "ejecta simulate scenes/paper_scaled_dem.toml --export-liggghts "
            "results/paper_scaled_deck"}));
       sub.add_option("SCENE", opts->scene, "scene TOML (scenes/*.toml)")->required();
       sub.add_option("--out", opts->out, "output directory (required unless --export-liggghts)");
       sub.add_option("--export-liggghts", opts->export_liggghts,
                      "write the equivalent LIGGGHTS 3.8 deck (in.ejecta) to DIR and exit");
       sub.add_option("--threads", opts->threads, "OpenMP threads (default: the scene's / all)");
       sub.add_flag("--report", opts->report,
                    "also write DIR/report.html (Fig. 7, per-snapshot distribution and spectrum, "
                    "run tables)");
       sub.add_option("--checkpoint-every", opts->checkpoint_every_s,
                      "seconds of wall time between checkpoints (DIR/checkpoint.state; a stopped "
                      "run resumes when run again)")
           ->check(CLI::PositiveNumber);
       sub.add_flag("--no-checkpoint", opts->no_checkpoint, "write no checkpoint");
       sub.add_option("--progress-every", opts->progress_every_s,
                      "seconds between progress lines when stderr is not a terminal (default 60; "
                      "on a terminal the line is rewritten in place)")
           ->check(CLI::NonNegativeNumber);
       sub.add_flag("--crater-from-bed", opts->crater_from_bed,
                    "t/tau from D_c measured rim to rim on the last snapshot's bed surface "
                    "(curtain.json \"crater\", reported either way) instead of the paper's 155 mm");
       return std::function<int()>([opts] { return run(*opts); });
     }});

}  // namespace
