// ejecta tradeoffs: what accuracy costs in time (prints a table, writes CSV).
#include <unistd.h>

#include <filesystem>
#include <iostream>
#include <memory>

#include "command.hpp"
#include "ejecta/io.hpp"
#include "ejecta/tradeoffs.hpp"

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
    {"tradeoffs", "Accuracy against time for each analysis knob, on synthetic shots with a known answer", 80,
     [](CLI::App& sub) {
       auto o = std::make_shared<Options>();
       sub.add_option("--scene", o->scene, "exact-pattern render scene (accuracy reference)");
       sub.add_option("--noisy-scene", o->noisy, "the same with noise (frames per window, estimators, fits)");
       sub.add_option("--out", o->out, "directory for tradeoffs.csv");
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
         const bool tty = isatty(2);
         auto report = ejecta::measure_tradeoffs(opt, [tty](int done, int total) {
           if (tty) std::cerr << "\rtradeoffs: " << done << "/" << total << std::flush;
         });
         if (tty) std::cerr << "\n";
         std::cout << report.table();
         if (!o->out.empty()) {
           std::filesystem::create_directories(o->out);
           ejecta::write_file_atomic(std::filesystem::path(o->out) / "tradeoffs.csv", report.csv());
           std::cout << "csv: " << (std::filesystem::path(o->out) / "tradeoffs.csv").string() << "\n";
         }
         return 0;
       });
     }});

}  // namespace
