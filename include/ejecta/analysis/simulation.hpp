// Simulation: `ejecta simulate` as one call. Runs a DEM scene (or its kinematic curtain) with
// dem::run_scene, analyses each snapshot as it is written (analyse_particles, the code of
// `ejecta particles`), measures the crater in the last snapshot's bed surface and writes
// OUT/curtain.json and OUT/curtain.csv: the particle series (write_curtain) with the run's
// performance, time-step, bed-stress and diagnostic counters on top (docs/results.md). The command
// line and the Python module both call it, so they write the same curtain.json.
#pragma once

#include <filesystem>
#include <functional>
#include <string>

#include <nlohmann/json.hpp>

#include "ejecta/analysis/particles.hpp"
#include "ejecta/dem/scene.hpp"

namespace ejecta {

struct SimulateOptions {
  std::filesystem::path scene;    // the scene TOML (required)
  std::filesystem::path out_dir;  // snapshots, curtain.json, curtain.csv (required)
  int threads = 0;                // OpenMP threads; 0: the scene's
  // Keep OUT/checkpoint.state(.json) while running, written every checkpoint_every_s of wall
  // time during the impact: the same call after a stop resumes from it (curtain.json "resumed").
  bool checkpoint = true;
  double checkpoint_every_s = 300.0;
  // t/tau from D_c measured rim to rim on the last snapshot's bed surface (when that measurement
  // is "ok") instead of kSimulationCraterMm; the crater is reported either way for a bed scene.
  bool crater_from_bed = false;
  // Called on the running thread about every progress_every_s of wall time (dem::RunOptions).
  std::function<void(const dem::Progress&)> on_progress;
  double progress_every_s = 0.5;
};

struct SimulationResult {
  std::string scene_name;
  // The run: status "ok", "refused" (the scene would tunnel: nothing is written, message says
  // why) or "nonfinite"; its phases, snapshots, diagnostics and warnings.
  dem::SceneResult run;
  CurtainSeries series;    // the particle analysis of each snapshot, in the order written
  nlohmann::json curtain;  // curtain.json as written (null when refused)
  std::filesystem::path curtain_json;  // empty when refused
};

// Runs options.scene into options.out_dir and writes curtain.json / curtain.csv there (atomically,
// after the run). Throws InputError for a bad scene file or a missing scene or out_dir.
SimulationResult run_simulation(const SimulateOptions& options);

// One line for a log: particles, impact steps and dt, throughput, wall time, snapshots, status.
std::string simulation_summary(const SimulationResult& result);

}  // namespace ejecta
