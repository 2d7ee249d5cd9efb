// The coverage study (coverage.hpp).
#include "ejecta/studies/coverage.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>

#include "ejecta/core/stats.hpp"
#include "ejecta/core/text.hpp"
#include "ejecta/dem/scene.hpp"
#include "ejecta/io/io.hpp"
#include "ejecta/stages/memory_frames.hpp"

namespace ejecta {
namespace {

// The shot of `grains` with the estimator's keys, parsed as analyse would.
Shot shot_for(const GrainShot& grains, const SideView& view, const Estimator& e) {
  Shot shot = parse_shot(
      side_view_shot_toml(view, grains.times_ms.front(), grains.psf_sigma_px, e.analysis_keys,
                          e.line_keys.empty() ? kGrainLineKeys : e.line_keys),
      "grain_curtain/shot.toml");
  if (e.adjust) e.adjust(shot);
  return shot;
}

// Every estimator on one shot; one record per window and estimator.
void analyse_grains(const GrainShot& grains, const CoverageOptions& o, const std::string& model,
                    std::uint64_t seed, std::vector<CoverageRecord>& out) {
  for (const Estimator& e : o.estimators) {
    const Shot shot = shot_for(grains, o.view, e);
    MemoryFrames frames(grains.frames, model);
    const AnalysisResult result = analyse_shot(shot, frames);
    const std::vector<WindowResult>& windows = result.lines.front().windows;
    for (std::size_t w = 0; w < windows.size() && w < grains.window_lambda_mm.size(); ++w) {
      const WindowResult& wr = windows[w];
      CoverageRecord r;
      r.model = model;
      r.estimator = e.name;
      r.seed = seed;
      r.window = static_cast<int>(w);
      r.t_ms = wr.t_ms;
      r.status = wr.status;
      r.message = wr.message;
      r.theta_rad = wr.theta_rad;
      r.theta_err_rad = wr.theta_err_rad;
      if (wr.r_mm && *wr.r_mm > 0.0) r.truth_rad = grains.window_lambda_mm[w] / *wr.r_mm;
      out.push_back(std::move(r));
    }
  }
}

std::string cell(const std::optional<double>& v, const char* format) {
  if (!v) return "-";
  char buf[32];
  std::snprintf(buf, sizeof buf, format, *v);
  return buf;
}

}  // namespace

Estimator default_estimator() {
  return {"default: weighted, psf", "", ""};
}

Estimator paper_estimator() {
  return {"least_squares, noise_band (the paper's)", "fit = \"least_squares\"\n",
          "band_noise = \"noise_band\"\n"};
}

std::vector<Estimator> study_estimators(const SideView& view) {
  char od[96];
  std::snprintf(od, sizeof od, "optical_depth = [%.10g, %.10g]\n", view.background,
                view.background + view.level);
  const std::string noise_band = "band_noise = \"noise_band\"\n";
  auto fixed_noise = [](Shot& s) { s.analysis.fit.fit_noise_level = false; };
  return {
      paper_estimator(),
      {"whittle, noise_band", "fit = \"whittle\"\n", noise_band},
      {"weighted, noise_band", "", noise_band},
      {"least_squares, psf", "fit = \"least_squares\"\n", ""},
      {"whittle, psf", "fit = \"whittle\"\n", ""},
      {"weighted, psf, noise level known", "", "", fixed_noise},
      default_estimator(),
      {"whittle, psf, optical depth", std::string("fit = \"whittle\"\n") + od, ""},
      {"default, optical depth", od, ""},
  };
}

double cox_radius_at(double t_ms) {
  return 75.0 + 0.5 * (t_ms - 40.0);
}

std::vector<CoverageRow> summarise_coverage(const std::vector<CoverageRecord>& records) {
  std::vector<CoverageRow> rows;
  std::map<std::pair<std::string, std::string>, std::vector<const CoverageRecord*>> groups;
  for (const CoverageRecord& r : records) {
    auto key = std::pair(r.model, r.estimator);
    if (!groups.count(key)) {
      CoverageRow row;
      row.model = r.model;
      row.estimator = r.estimator;
      rows.push_back(std::move(row));
    }
    groups[key].push_back(&r);
  }
  for (CoverageRow& row : rows) {
    std::vector<double> dev, err;
    for (const CoverageRecord* r : groups[{row.model, row.estimator}]) {
      ++row.windows;
      if (r->status != "ok" || !r->theta_rad) continue;
      ++row.ok;
      if (!(r->truth_rad > 0.0) || !r->theta_err_rad) continue;
      const double d = *r->theta_rad - r->truth_rad, s = *r->theta_err_rad;
      dev.push_back(d / r->truth_rad);
      err.push_back(s / r->truth_rad);
      row.within_1 += std::abs(d) <= s;
      row.within_2 += std::abs(d) <= 2.0 * s;
    }
    if (dev.empty()) continue;
    const double n = static_cast<double>(dev.size());
    double mean = 0.0;
    for (double d : dev) mean += d / n;
    row.bias_median = median(dev);
    row.bias_mean = mean;
    std::vector<double> sorted = dev;
    std::sort(sorted.begin(), sorted.end());
    row.spread_68 = 0.5 * (quantile_of_sorted(sorted, 0.8413) - quantile_of_sorted(sorted, 0.1587));
    row.error_median = median(err);
    if (dev.size() > 1) {
      double ss = 0.0;
      for (double d : dev) ss += (d - mean) * (d - mean);
      row.spread = std::sqrt(ss / (n - 1.0));
    }
    row.coverage_1 = row.within_1 / n;
    row.coverage_2 = row.within_2 / n;
  }
  return rows;
}

std::optional<double> pull_correlation(const std::vector<CoverageRecord>& records,
                                       const std::string& model, const std::string& estimator) {
  std::map<std::uint64_t, std::vector<double>> pulls;
  for (const CoverageRecord& r : records) {
    if (r.model != model || r.estimator != estimator || r.status != "ok" || !r.theta_rad ||
        !r.theta_err_rad || !(*r.theta_err_rad > 0.0) || !(r.truth_rad > 0.0))
      continue;
    pulls[r.seed].push_back((*r.theta_rad - r.truth_rad) / *r.theta_err_rad);
  }
  double cross = 0.0, square = 0.0;
  long pairs = 0, values = 0;
  for (const auto& [seed, z] : pulls) {
    for (std::size_t i = 0; i < z.size(); ++i) {
      square += z[i] * z[i];
      ++values;
      for (std::size_t j = i + 1; j < z.size(); ++j) {
        cross += z[i] * z[j];
        ++pairs;
      }
    }
  }
  if (pairs == 0 || !(square > 0.0)) return std::nullopt;
  return (cross / pairs) / (square / values);
}

std::string CoverageStudy::table() const {
  std::string t =
      "| model | estimator | ok / windows | bias median | bias mean | spread | spread 68 % | "
      "median error | +-1 sigma | +-2 sigma |\n|---|---|---|---|---|---|---|---|---|---|\n";
  for (const CoverageRow& r : rows) {
    t += "| " + r.model + " | " + r.estimator + " | " + std::to_string(r.ok) + " / " +
         std::to_string(r.windows) + " | " + cell(r.bias_median, "%+.3f") + " | " +
         cell(r.bias_mean, "%+.3f") + " | " + cell(r.spread, "%.3f") + " | " +
         cell(r.spread_68, "%.3f") + " | " + cell(r.error_median, "%.3f") + " | " +
         cell(r.coverage_1, "%.2f") + " | " + cell(r.coverage_2, "%.2f") + " |\n";
  }
  return t;
}

std::string CoverageStudy::csv() const {
  std::string t =
      "model,estimator,seed,window,t_ms,status,theta_rad,theta_err_rad,truth_rad,message\n";
  for (const CoverageRecord& r : records) {
    t += r.model + "," + csv_field(r.estimator) + "," + std::to_string(r.seed) + "," +
         std::to_string(r.window) + "," + cell(r.t_ms, "%.3f") + "," + r.status + "," +
         (r.theta_rad ? cell(r.theta_rad, "%.6g") : "") + "," +
         (r.theta_err_rad ? cell(r.theta_err_rad, "%.6g") : "") + "," + cell(r.truth_rad, "%.6g") +
         "," + csv_field(r.message) + "\n";
  }
  return t;
}

CoverageStudy run_coverage_study(const CoverageOptions& o,
                                 const std::function<void(int, int)>& progress) {
  CoverageStudy study;
  const bool clusters = !o.cluster_scene.empty();
  const int total = o.cox_windows + o.control_windows + (clusters ? o.cluster_seeds : 0);
  int done = 0;
  auto step = [&]() {
    if (progress) progress(++done, total);
  };
  auto cox_window = [&](int i, double contrast, const std::string& model, std::uint64_t seed) {
    CoxCurtain cox = o.cox;
    cox.contrast = contrast;
    const double t = o.cox_first_ms + 10.0 * (i % std::max(1, o.cox_times));
    cox.radius_mm = cox_radius_at(t);
    analyse_grains(cox_curtain_window(cox, o.view, t, seed), o, model, seed, study.records);
    step();
  };
  for (int i = 0; i < o.cox_windows; ++i) cox_window(i, o.cox.contrast, "cox", o.first_seed + i);
  for (int i = 0; i < o.control_windows; ++i)
    cox_window(i, 0.0, "control", o.first_seed + 100000 + i);
  if (clusters) {
    dem::Scene scene = dem::load_scene(o.cluster_scene);
    scene.kinematic.correlated_fraction = 0.0;  // the clusters' pattern alone (coverage.hpp)
    for (int s = 0; s < o.cluster_seeds; ++s) {
      const std::uint64_t seed = o.first_seed + s;
      analyse_grains(
          cluster_curtain_frames(scene, o.view, o.cluster_first_ms, o.cluster_windows, seed), o,
          "cluster", seed, study.records);
      step();
    }
  }
  study.rows = summarise_coverage(study.records);
  return study;
}

}  // namespace ejecta
