// What accuracy costs in time: each knob of the analysis varied alone on synthetic shots with a
// known answer (render.hpp), error against the truth and wall time side by side, medians over
// repeats; the Pareto front of (time, error); how cost grows with frames and samples; and whether
// the fit's error bars are honest over many pattern realisations.
//
// Frames are rendered once per scene variant and held in memory, so the times are the analysis'
// own (decoding is measured by bench/analysis_bench).
#pragma once

#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

namespace ejecta {

struct TradeoffOptions {
  std::filesystem::path scene;       // a render scene (exact pattern): the accuracy reference
  std::filesystem::path noisy_scene; // the same with noise: frames per window, estimators
  int repeats = 5;                   // timing repeats per setting (median)
  int seeds = 24;                    // random-pattern realisations for the error-bar check
  bool quick = false;                // fewer settings and repeats (tests)
};

struct TradeoffRow {
  std::string group;    // "interpolation", "samples", ...
  std::string setting;  // "cubic", "256", ...
  bool is_default = false;
  int ok_windows = 0;
  int windows = 0;
  std::optional<double> mean_abs_error;  // mean |theta / truth - 1| over ok windows
  std::optional<double> max_abs_error;
  double time_ms = 0.0;                  // median wall time of one analysis of the shot
  bool pareto = false;                   // on the (time, error) front of its group
  std::string note;
};

struct ErrorBarCheck {
  int realisations = 0;
  double spread = 0.0;          // standard deviation of theta over realisations (one window)
  double mean_reported = 0.0;   // mean reported theta_err over the same
  double ratio = 0.0;           // spread / mean_reported: 1 for honest error bars
  double mean_theta = 0.0, truth = 0.0;
};

struct ScalingRow {
  std::string what;  // "frames" or "samples"
  int value = 0;
  double time_ms = 0.0;
  double per_unit_us = 0.0;  // time per frame or per sample
};

struct TradeoffReport {
  std::vector<TradeoffRow> rows;
  std::vector<ScalingRow> scaling;
  ErrorBarCheck error_bars;
  std::string table() const;
  std::string csv() const;
};

// Progress: (done, total) steps.
TradeoffReport measure_tradeoffs(const TradeoffOptions& options,
                                 const std::function<void(int, int)>& progress = {});

// Marks, within each group, the settings no other setting beats in both time and error.
void mark_pareto(std::vector<TradeoffRow>& rows);

}  // namespace ejecta
