// The coverage study: do the error bars of theta_c mean what they say on curtains made of grains?
// Many independent windows of the two grain curtains of grain_curtain.hpp (the Cox curtain, one
// realisation per window; the kinematic cluster curtain, seeds x windows) are analysed exactly as
// a user would (analyse_shot of the shot.toml the renderer writes, with each estimator's keys
// added), and every estimate is compared with its window's truth. Per model and estimator: the
// windows that were ok, the bias of theta_c ((theta - truth) / truth: median and mean), its
// spread (standard deviation of that), the median error bar (sigma / truth), and the coverage:
// the fraction of ok windows whose theta +- sigma and theta +- 2 sigma contain the truth. A
// pattern-free control (the Cox curtain at contrast 0) counts the windows each estimator calls
// "ok" where there is no pattern. tools/coverage_study.cpp prints the table (docs/validation.md).
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "ejecta/render/grain_curtain.hpp"

namespace ejecta {

// An estimator is what a user writes in shot.toml: lines added to [analysis] and to [[lines]].
struct Estimator {
  std::string name;
  std::string analysis_keys;  // e.g. "fit = \"least_squares\"\n"
  std::string line_keys;      // e.g. "band_noise = \"noise_band\"\n"; empty: the renderer's
  std::function<void(Shot&)> adjust = {};  // options no key reaches (variants under study)
};

// The analysis as the renderer's shot.toml leaves it (no keys added): the default fit and the
// grains' noise model the renderer writes (kGrainLineKeys).
Estimator default_estimator();
// The paper's: unweighted least squares, the noise band's level subtracted.
Estimator paper_estimator();
// The table's rows: the paper's, the other fits with each noise model, the default, and with
// profiles of optical depth (the brightness law's two levels given).
std::vector<Estimator> study_estimators(const SideView& view = {});

struct CoverageOptions {
  SideView view;
  CoxCurtain cox;
  int cox_windows = 600;       // independent Cox windows (one realisation each)
  double cox_first_ms = 40.0;  // the Cox windows' middles cycle over 40, 50, .. 80 ms,
  int cox_times = 5;           // the cone's radius growing with them (cox_radius_at)
  int control_windows = 40;    // pattern-free Cox windows (contrast 0); 0: none
  // The cluster curtain: scenes/paper_scaled.toml's kinematic curtain, correlated_fraction = 0.
  std::filesystem::path cluster_scene;  // empty: no cluster curtain
  int cluster_seeds = 60;
  int cluster_windows = 5;  // per seed: windows centred on 40, 50, .. ms
  double cluster_first_ms = 40.0;
  std::uint64_t first_seed = 1;
  std::vector<Estimator> estimators = study_estimators(view);
};

// The cone's radius at the line at t ms for the Cox windows: the cluster curtain's at its line
// (75 mm at 40 ms, growing by 0.5 mm per ms; measured on the scene's seeds).
double cox_radius_at(double t_ms);

struct CoverageRecord {
  std::string model;  // "cox", "cluster", "control"
  std::string estimator;
  std::uint64_t seed = 0;
  int window = 0;
  double t_ms = 0.0;
  std::string status, message;
  std::optional<double> theta_rad, theta_err_rad;
  double truth_rad = 0.0;  // lambda_true / r (0 when the window has no r)
};

struct CoverageRow {
  std::string model, estimator;
  int windows = 0, ok = 0;
  // Relative to the truth: (theta - truth) / truth's median and mean, its standard deviation
  // (spread) and half its 16-84 % range (spread_68, which outliers do not dominate), and the
  // median sigma / truth.
  std::optional<double> bias_median, bias_mean, spread, spread_68, error_median;
  int within_1 = 0, within_2 = 0;  // ok windows whose +-1 / +-2 sigma contain the truth
  std::optional<double> coverage_1, coverage_2;
};

struct CoverageStudy {
  std::vector<CoverageRecord> records;
  std::vector<CoverageRow> rows;
  std::string table() const;  // Markdown
  std::string csv() const;    // every record
};

// Summarises records by (model, estimator), in the order met.
std::vector<CoverageRow> summarise_coverage(const std::vector<CoverageRecord>& records);

// How alike the errors of one seed's windows are: the correlation of the pulls
// (theta - truth) / sigma between two ok windows of the same seed (model, estimator), over every
// such pair, about zero mean; nullopt without a pair. The cluster curtain's windows of one seed
// are one curtain at several times; batch summaries assume such windows fully correlated
// (batch.hpp kWindowCorrelation).
std::optional<double> pull_correlation(const std::vector<CoverageRecord>& records,
                                       const std::string& model, const std::string& estimator);

// Runs the study; `progress` gets (shots done, shots in all).
CoverageStudy run_coverage_study(const CoverageOptions& options,
                                 const std::function<void(int, int)>& progress = {});

}  // namespace ejecta
