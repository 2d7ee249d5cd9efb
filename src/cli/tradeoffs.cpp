// ejecta tradeoffs: what accuracy costs in time (prints a table; with --out writes the CSV, the
// Pareto plot as PNG and SVG, and a page with both).
#include <filesystem>
#include <iostream>
#include <memory>

#include "command.hpp"
#include "ejecta/core/atomic_file.hpp"
#include "ejecta/core/progress.hpp"
#include "ejecta/report/report.hpp"
#include "ejecta/studies/tradeoffs.hpp"

namespace {

struct Options {
  std::string scene = "scenes/synthetic/default.toml";
  std::string noisy = "scenes/synthetic/noisy_blurred.toml";
  std::string out;
  int repeats = 5;
  int seeds = 24;
  bool quick = false;
};

const bool registered = ejecta::cli::register_command(
    {"tradeoffs",
     "Accuracy against time for each analysis knob, on synthetic shots with a known answer", 80,
     [](CLI::App& sub) {
       auto o = std::make_shared<Options>();
       sub.footer(ejecta::cli::help_footer(
           "", {"ejecta tradeoffs --quick",
                "ejecta tradeoffs --scene scenes/synthetic/default.toml --noisy-scene "
                "scenes/synthetic/noisy_blurred.toml --out results/tradeoffs"}));
       sub.add_option("--scene", o->scene, "exact-pattern render scene (accuracy reference)");
       sub.add_option("--noisy-scene", o->noisy,
                      "the same with noise (frames per window, estimators, fits)");
       sub.add_option("--out", o->out,
                      "directory for tradeoffs.csv, pareto.png, pareto.svg and tradeoffs.html");
       sub.add_option("--repeats", o->repeats, "timing repeats per setting (median)");
       sub.add_option("--seeds", o->seeds, "random-pattern realisations for the error-bar check");
       sub.add_flag("--quick", o->quick, "fewer settings and repeats");
       return std::function<int()>([o] {
         ejecta::TradeoffOptions opt;
         opt.scene = o->scene;
         opt.noisy_scene = o->noisy;
         opt.repeats = o->repeats;
         opt.seeds = o->seeds;
         opt.quick = o->quick;
         ejecta::Progress bar("tradeoffs", 0);
         auto report = ejecta::measure_tradeoffs(opt, [&bar](int done, int total) {
           bar.reset_total(static_cast<std::size_t>(total));
           bar.update(static_cast<std::size_t>(done));
         });
         bar.finish();
         std::cout << report.table();
         if (!o->out.empty()) {
           const std::filesystem::path out(o->out);
           std::filesystem::create_directories(out);
           ejecta::write_file_atomic(out / "tradeoffs.csv", report.csv());
           std::cout << "csv: " << (out / "tradeoffs.csv").string() << "\n";
           for (const auto& f : ejecta::write_tradeoff_report(report, out)) {
             std::cout << "wrote " << f.string() << "\n";
           }
         }
         return 0;
       });
     }});

}  // namespace
