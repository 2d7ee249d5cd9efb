// The batch summaries: theta_c's statistics per shot over a t/tau range, summary.csv and
// summary.json from the shots' results.json (batch.hpp).
#include "ejecta/io/batch.hpp"

#include <algorithm>
#include <cmath>
#include <optional>
#include <set>
#include <span>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "ejecta/core/error.hpp"
#include "ejecta/core/json_values.hpp"
#include "ejecta/core/text.hpp"

namespace ejecta {
namespace {

using json = nlohmann::json;

// Shortest text that reads back as the same double (the summaries are compared exactly).
json optional_json(const std::optional<double>& v) {
  return finite_or_null(v);
}

std::optional<double> json_number(const json& j, const char* key) {
  auto it = j.find(key);
  if (it == j.end() || !it->is_number()) return std::nullopt;
  const double v = it->get<double>();
  return std::isfinite(v) ? std::optional<double>(v) : std::nullopt;
}

}  // namespace

std::optional<double> correlated_mean_error(std::span<const double> sigma, double rho) {
  if (sigma.empty() || !(rho >= 0.0 && rho <= 1.0)) return std::nullopt;
  double sum = 0.0, squares = 0.0;
  for (double v : sigma) {
    if (!(v > 0.0) || !std::isfinite(v)) return std::nullopt;
    sum += v;
    squares += v * v;
  }
  // sum_{i != j} sigma_i sigma_j = (sum sigma)^2 - sum sigma^2.
  const double var = squares + rho * (sum * sum - squares);
  return std::sqrt(var) / static_cast<double>(sigma.size());
}

ThetaStats theta_statistics(const std::vector<double>& theta, const std::vector<double>& err) {
  ThetaStats s;
  double sum = 0.0;
  std::vector<double> used;
  double wsum = 0.0, wxsum = 0.0;
  for (std::size_t i = 0; i < theta.size(); ++i) {
    if (!std::isfinite(theta[i])) continue;
    used.push_back(theta[i]);
    sum += theta[i];
    if (i < err.size() && std::isfinite(err[i]) && err[i] > 0.0) {
      const double w = 1.0 / (err[i] * err[i]);
      if (std::isfinite(w)) {
        wsum += w;
        wxsum += w * theta[i];
        ++s.weighted_windows;
      }
    }
  }
  s.windows = static_cast<int>(used.size());
  if (s.windows >= 1) s.mean_rad = sum / s.windows;
  std::vector<double> used_err;
  for (std::size_t i = 0; i < theta.size(); ++i)
    if (std::isfinite(theta[i])) used_err.push_back(i < err.size() ? err[i] : 0.0);
  s.mean_err_rad = correlated_mean_error(used_err, kWindowCorrelation);
  if (s.windows >= 2) {
    double ss = 0.0;  // two-pass: no cancellation
    for (double x : used) ss += (x - *s.mean_rad) * (x - *s.mean_rad);
    s.sd_rad = std::sqrt(ss / (s.windows - 1));
  }
  if (s.weighted_windows >= 1 && wsum > 0.0 && std::isfinite(wsum)) {
    s.weighted_mean_rad = wxsum / wsum;
    s.weighted_err_rad = 1.0 / std::sqrt(wsum);
  } else {
    s.weighted_windows = 0;
  }
  return s;
}

SummaryProvenance summary_provenance(const json& results) {
  SummaryProvenance p;
  auto text = [](const json& j, const char* key) {
    auto it = j.find(key);
    return it != j.end() && it->is_string() ? it->get<std::string>() : std::string();
  };
  const auto it = results.find("made_from");
  if (it == results.end() || !it->is_object()) return p;
  p.tool_version = text(*it, "tool_version");
  if (auto inputs = it->find("inputs"); inputs != it->end() && inputs->is_array()) {
    for (const json& f : *inputs) {
      if (f.is_object() && text(f, "role") == "shot") p.shot_toml_fnv1a64 = text(f, "fnv1a64");
    }
  }
  if (auto frames = it->find("frames"); frames != it->end() && frames->is_object()) {
    p.frames_stat_fnv1a64 = text(*frames, "stat_fnv1a64");
  }
  return p;
}

std::vector<SummaryRow> summarise_results(const json& results, const TauRange& range) {
  std::vector<SummaryRow> rows;
  const std::string shot = results.value("shot", std::string());
  std::map<std::string, std::string> metadata;
  if (auto it = results.find("metadata"); it != results.end() && it->is_object()) {
    for (const auto& [k, v] : it->items())
      metadata[k] = v.is_string() ? v.get<std::string>() : v.dump();
  }
  const SummaryProvenance provenance = summary_provenance(results);
  auto lines = results.find("lines");
  if (lines == results.end() || !lines->is_array()) return rows;
  for (const json& line : *lines) {
    SummaryRow row;
    row.shot = shot;
    row.provenance = provenance;
    row.line = line.value("name", std::string());
    row.tau_ms = json_number(results, "tau_ms");
    row.metadata = metadata;
    std::vector<double> theta, err;
    if (auto w = line.find("windows"); w != line.end() && w->is_array()) {
      row.windows_total = static_cast<int>(w->size());
      for (const json& win : *w) {
        const auto t = json_number(win, "t_over_tau");
        const auto th = json_number(win, "theta_rad");
        if (win.value("status", std::string()) != "ok" || !t || !th) continue;
        if (*t < range.lo || *t > range.hi) continue;
        theta.push_back(*th);
        err.push_back(json_number(win, "theta_err_rad").value_or(0.0));
      }
    }
    row.stats = theta_statistics(theta, err);
    rows.push_back(std::move(row));
  }
  return rows;
}

std::string summary_csv(const std::vector<SummaryRow>& rows, const TauRange& range) {
  std::set<std::string> keys;
  for (const SummaryRow& r : rows) {
    for (const auto& [k, v] : r.metadata) keys.insert(k);
  }
  std::string out =
      "shot,line,tau_ms,t_over_tau_lo,t_over_tau_hi,windows_total,windows,theta_mean_rad,"
      "theta_sd_rad,weighted_windows,theta_wmean_rad,theta_wmean_err_rad,theta_mean_err_rad,"
      "tool_version,shot_toml_fnv1a64,frames_stat_fnv1a64";
  for (const std::string& k : keys) {
    out += ',';
    out += csv_field(k);
  }
  out += "\n";
  for (const SummaryRow& r : rows) {
    const ThetaStats& s = r.stats;
    out += csv_field(r.shot) + "," + csv_field(r.line) + "," + csv_number(r.tau_ms) + "," +
           format_number(range.lo) + "," + format_number(range.hi) + "," +
           std::to_string(r.windows_total) + "," + std::to_string(s.windows) + "," +
           csv_number(s.mean_rad) + "," + csv_number(s.sd_rad) + "," +
           std::to_string(s.weighted_windows) + "," + csv_number(s.weighted_mean_rad) + "," +
           csv_number(s.weighted_err_rad) + "," + csv_number(s.mean_err_rad) + "," +
           csv_field(r.provenance.tool_version) + "," + csv_field(r.provenance.shot_toml_fnv1a64) +
           "," + csv_field(r.provenance.frames_stat_fnv1a64);
    for (const std::string& k : keys) {
      auto it = r.metadata.find(k);
      out += ',';
      if (it != r.metadata.end()) out += csv_field(it->second);
    }
    out += "\n";
  }
  return out;
}

json summary_json(const std::vector<SummaryRow>& rows, const TauRange& range) {
  json out;
  out["t_over_tau_range"] = {range.lo, range.hi};
  out["rows"] = json::array();
  for (const SummaryRow& r : rows) {
    const ThetaStats& s = r.stats;
    json meta = json::object();
    for (const auto& [k, v] : r.metadata) meta[k] = v;
    out["rows"].push_back({{"shot", r.shot},
                           {"line", r.line},
                           {"tau_ms", optional_json(r.tau_ms)},
                           {"windows_total", r.windows_total},
                           {"windows", s.windows},
                           {"theta_mean_rad", optional_json(s.mean_rad)},
                           {"theta_sd_rad", optional_json(s.sd_rad)},
                           {"weighted_windows", s.weighted_windows},
                           {"theta_wmean_rad", optional_json(s.weighted_mean_rad)},
                           {"theta_wmean_err_rad", optional_json(s.weighted_err_rad)},
                           {"theta_mean_err_rad", optional_json(s.mean_err_rad)},
                           {"tool_version", text_or_null(r.provenance.tool_version)},
                           {"shot_toml_fnv1a64", text_or_null(r.provenance.shot_toml_fnv1a64)},
                           {"frames_stat_fnv1a64", text_or_null(r.provenance.frames_stat_fnv1a64)},
                           {"metadata", std::move(meta)}});
  }
  return out;
}

std::vector<SummaryRow> summary_rows_from_json(const json& summary, const std::string& origin,
                                               TauRange* range) {
  auto bad = [&](const std::string& what) { return InputError(origin + ": " + what); };
  if (!summary.is_object()) throw bad("expected a JSON object");
  auto r = summary.find("t_over_tau_range");
  if (r == summary.end() || !r->is_array() || r->size() != 2 || !(*r)[0].is_number() ||
      !(*r)[1].is_number()) {
    throw bad("t_over_tau_range: expected [lo, hi]");
  }
  if (range) *range = {(*r)[0].get<double>(), (*r)[1].get<double>()};
  auto rows_it = summary.find("rows");
  if (rows_it == summary.end() || !rows_it->is_array()) throw bad("rows: expected an array");
  std::vector<SummaryRow> rows;
  for (const json& j : *rows_it) {
    if (!j.is_object() || !j.contains("shot") || !j["shot"].is_string()) {
      throw bad("rows: each row needs a \"shot\" string");
    }
    SummaryRow row;
    row.shot = j["shot"].get<std::string>();
    row.line = j.value("line", std::string());
    row.tau_ms = json_number(j, "tau_ms");
    row.windows_total = j.value("windows_total", 0);
    row.stats.windows = j.value("windows", 0);
    row.stats.mean_rad = json_number(j, "theta_mean_rad");
    row.stats.sd_rad = json_number(j, "theta_sd_rad");
    row.stats.weighted_windows = j.value("weighted_windows", 0);
    row.stats.weighted_mean_rad = json_number(j, "theta_wmean_rad");
    row.stats.weighted_err_rad = json_number(j, "theta_wmean_err_rad");
    row.stats.mean_err_rad = json_number(j, "theta_mean_err_rad");
    auto text = [&](const char* key) {
      auto it = j.find(key);
      return it != j.end() && it->is_string() ? it->get<std::string>() : std::string();
    };
    row.provenance.tool_version = text("tool_version");
    row.provenance.shot_toml_fnv1a64 = text("shot_toml_fnv1a64");
    row.provenance.frames_stat_fnv1a64 = text("frames_stat_fnv1a64");
    if (auto m = j.find("metadata"); m != j.end() && m->is_object()) {
      for (const auto& [k, v] : m->items()) {
        row.metadata[k] = v.is_string() ? v.get<std::string>() : v.dump();
      }
    }
    rows.push_back(std::move(row));
  }
  return rows;
}

std::string BatchResult::brief() const {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.1f", wall_s);
  return "batch: " + std::to_string(shots.size()) + " shots: analysed " + std::to_string(analysed) +
         ", skipped " + std::to_string(skipped) + ", failed " + std::to_string(failed) + " (" +
         buf + " s)";
}

}  // namespace ejecta
