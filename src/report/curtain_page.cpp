// The simulation page: a curtain.json of `ejecta simulate` or `ejecta particles` (the paper's
// Fig. 7), each snapshot re-read and re-analysed for its azimuthal distribution and spectrum,
// and the run's time-step, performance and diagnostics tables.
#include "ejecta/report/report.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <sstream>

#include <nlohmann/json.hpp>

#include "ejecta/analysis/particles.hpp"
#include "ejecta/core/atomic_file.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/core/text.hpp"
#include "page.hpp"

namespace ejecta {

namespace fs = std::filesystem;
using json = nlohmann::json;
using namespace report_page;

Figure curtain_figure(const json& curtain) {
  Figure f;
  f.title = "Particle analysis of the curtain";
  f.y_label = "#gh#dc#u (rad), <v#da#u>/<v#dr#u>";
  f.y_from_zero = true;
  const json times = curtain.is_object() ? curtain.value("times", json::array()) : json::array();
  bool all_tau = true;
  for (const json& t : times) {
    if (t.is_object() && !std::isfinite(number_or_nan(t, "t_over_tau"))) all_tau = false;
  }
  f.x_label = all_tau ? "t / #gt" : "t (ms)";
  Series theta{"#gh#dc#u (azimuthal spectrum)", {}, {}, {}, false, true};
  Series ratio{"<v#da#u>/<v#dr#u>", {}, {}, {}, false, true};
  theta.colour = 0;
  ratio.colour = 1;
  for (const json& t : times) {
    if (!t.is_object()) continue;
    const double x = number_or_nan(t, all_tau ? "t_over_tau" : "t_ms");
    if (!std::isfinite(x)) continue;
    const double va = number_or_nan(t, "va_over_vr");
    if (std::isfinite(va)) {
      ratio.x.push_back(x);
      ratio.y.push_back(va);
    }
    if (t.value("status", std::string("ok")) != "ok") continue;
    const double th = number_or_nan(t, "theta_rad");
    if (!std::isfinite(th)) continue;
    theta.x.push_back(x);
    theta.y.push_back(th);
    const double e = number_or_nan(t, "theta_err_rad");
    theta.y_err.push_back(std::isfinite(e) ? e : 0.0);
  }
  // As Fig. 5: t/tau from 0 to at least 1, so runs compare at a glance.
  if (all_tau) {
    f.x_lo = 0.0;
    f.x_hi = 1.0;
    for (const Series* s : {&theta, &ratio}) {
      for (double x : s->x) f.x_hi = std::max(f.x_hi, 1.05 * x);
    }
  }
  f.series = {theta, ratio};
  f.legend_bottom = true;
  return f;
}

Figure azimuth_figure(const json& entry, const std::vector<int>& counts) {
  Figure f;
  const std::int64_t step = entry.value("step", std::int64_t{0});
  const double t_ms = number_or_nan(entry, "t_ms");
  f.title = "Grains per azimuthal box, step " + std::to_string(step) +
            (std::isfinite(t_ms) ? ", t = " + fmt(t_ms, 1) + " ms" : std::string());
  f.x_label = "#gf (deg)";
  f.y_label = "grains per box";
  f.y_from_zero = true;
  Series s;
  s.label = "band counts";
  s.colour = 0;
  s.line_width = 1.0;
  double total = 0.0;
  const std::size_t bins = counts.size();
  for (std::size_t j = 0; j < bins; ++j) {
    s.x.push_back(-180.0 + (j + 0.5) * 360.0 / bins);
    s.y.push_back(counts[j]);
    total += counts[j];
  }
  f.series.push_back(std::move(s));
  if (bins > 0) {
    Series mean{"mean " + fmt(total / bins, 2), {-180.0, 180.0}, {total / bins, total / bins}, {}};
    mean.dashed = true;
    mean.colour = 1;
    f.series.push_back(std::move(mean));
  }
  f.x_lo = -180.0;
  f.x_hi = 180.0;
  return f;
}

Figure particle_spectrum_figure(const json& entry, const std::vector<double>& k,
                                const std::vector<double>& power, int fit_lo, int fit_hi,
                                double poisson_floor) {
  Figure f;
  const std::int64_t step = entry.value("step", std::int64_t{0});
  f.title = "Azimuthal spectrum, step " + std::to_string(step);
  f.x_label = "k (rad#u-1#d)";
  // In units of the band's grain count N, the Poisson floor's level: the floor reads 1.
  const double grains = number_or_nan(entry, "particles");
  const double unit = grains > 0.0 ? grains : 1.0;
  f.y_label = grains > 0.0 ? "P#dn#u / N" : "P#dn#u";
  const std::size_t n = std::min(k.size(), power.size());
  // k_n = n / 2 pi: band edges halfway between harmonics cover exactly the fitted points.
  const double per_n = n > 1 && k[1] > 0.0 ? k[1] : 1.0 / (2.0 * std::acos(-1.0));
  f.bands.push_back({(fit_lo - 0.5) * per_n,
                     (fit_hi + 0.5) * per_n,
                     "fit band: n = " + std::to_string(fit_lo) + "-" + std::to_string(fit_hi),
                     {250, 225, 190}});
  Series data;
  data.label = "P#dn#u of the box counts";
  data.markers = true;
  data.line_width = 1.0;
  data.colour = 0;
  double lo = 0.0, hi = 0.0;
  // n = 0 is the squared total, not part of the pattern.
  for (std::size_t i = 1; i < n; ++i) {
    data.x.push_back(k[i]);
    const double y = power[i] / unit;
    data.y.push_back(y);
    if (std::isfinite(y)) {
      lo = std::min(lo, y);
      hi = std::max(hi, y);
    }
  }
  f.series.push_back(std::move(data));
  const double k_max = n > 0 ? k[n - 1] : 0.0;
  if (std::isfinite(poisson_floor) && k_max > 0.0) {
    const double level = poisson_floor / unit;
    Series floor{"Poisson floor N = " + fmt(poisson_floor, 0), {0.0, k_max}, {level, level}, {}};
    floor.dashed = true;
    floor.colour = 2;
    f.series.push_back(std::move(floor));
    hi = std::max(hi, level);
  }
  const double A = number_or_nan(entry, "A") / unit, B = number_or_nan(entry, "B_rad2");
  if (std::isfinite(A) && std::isfinite(B) && k_max > 0.0) {
    Series fit;
    fit.label =
        "Gaussian fit, #gh#dc#u = " +
        plus_minus(entry.value("theta_rad", json()), entry.value("theta_err_rad", json()), 4) +
        " rad";
    fit.colour = 1;
    fit.line_width = 2.0;
    for (int i = 0; i <= 200; ++i) {
      const double kk = k_max * i / 200.0;
      fit.x.push_back(kk);
      fit.y.push_back(A * std::exp(-B * kk * kk));
    }
    f.series.push_back(std::move(fit));
  }
  // The y range from the data (the fit's peak at k = 0 lies below the fitted band).
  if (hi > lo) {
    f.y_lo = lo - 0.05 * (hi - lo);
    f.y_hi = hi + 0.15 * (hi - lo);
  }
  f.x_lo = 0.0;
  f.x_hi = k_max > 0.0 ? k_max : 1.0;
  return f;
}

namespace {

// A key/value table of the scalars of an object (nested objects as dotted keys), `skip`ped keys
// left out.
std::string kv_table(const json& j, const std::vector<std::string>& skip, const std::string& id) {
  std::vector<std::pair<std::string, std::string>> rows;
  if (j.is_object()) {
    for (auto it = j.begin(); it != j.end(); ++it) {
      if (std::find(skip.begin(), skip.end(), it.key()) != skip.end()) continue;
      if (it.value().is_array() && !it.value().empty() && it.value().front().is_structured()) {
        continue;  // arrays of objects get their own tables
      }
      flatten(it.value(), it.key(), rows, true);
    }
  }
  std::ostringstream h;
  h << "<table id=\"" << id << "\">";
  for (const auto& [k, v] : rows) {
    h << "<tr><td class=\"l\">" << html_escape(k) << "</td><td class=\"l\">" << html_escape(v)
      << "</td></tr>";
  }
  h << "</table>\n";
  return h.str();
}

// Objects side by side: one column per object of `items` (headed by its "name"), one row per
// field (nested objects as dotted fields), fields in order of first appearance.
std::string objects_table(const json& items, const std::string& id) {
  std::vector<std::string> fields;
  std::vector<std::map<std::string, std::string>> columns;
  std::vector<std::string> names;
  for (const json& item : items) {
    if (!item.is_object()) continue;
    std::vector<std::pair<std::string, std::string>> flat;
    flatten(item, "", flat, true);
    std::map<std::string, std::string> column;
    for (auto& [k, v] : flat) {
      if (k == "name") continue;
      if (std::find(fields.begin(), fields.end(), k) == fields.end()) fields.push_back(k);
      column[k] = v;
    }
    names.push_back(item.value("name", std::to_string(names.size() + 1)));
    columns.push_back(std::move(column));
  }
  std::ostringstream h;
  h << "<table id=\"" << id << "\"><tr><th class=\"l\"></th>";
  for (const std::string& n : names) h << "<th>" << html_escape(n) << "</th>";
  h << "</tr>\n";
  for (const std::string& f : fields) {
    h << "<tr><td class=\"l\">" << html_escape(f) << "</td>";
    for (const auto& column : columns) {
      auto it = column.find(f);
      h << "<td>" << html_escape(it == column.end() ? "—" : it->second) << "</td>";
    }
    h << "</tr>\n";
  }
  h << "</table>\n";
  return h.str();
}

// curtain.json's analysis settings back into options (what `ejecta particles` wrote; `ejecta
// simulate` writes none and used the defaults).
ParticleAnalysisOptions options_from_curtain(const json& c) {
  ParticleAnalysisOptions o;
  auto num = [&](const char* key) -> std::optional<double> {
    auto it = c.find(key);
    if (it == c.end() || !it->is_number()) return std::nullopt;
    return it->get<double>();
  };
  if (auto v = num("bins")) o.bins = static_cast<int>(*v);
  if (auto it = c.find("fit_band"); it != c.end() && it->is_array() && it->size() == 2 &&
                                    (*it)[0].is_number_integer() && (*it)[1].is_number_integer()) {
    o.fit_band = {(*it)[0].get<int>(), (*it)[1].get<int>()};
  }
  if (auto it = c.find("band_mm"); it != c.end() && it->is_array() && it->size() == 2 &&
                                   (*it)[0].is_number() && (*it)[1].is_number()) {
    o.band_lo_mm = (*it)[0].get<double>();
    o.band_hi_mm = (*it)[1].get<double>();
  }
  if (auto v = num("bed_type")) o.bed_type = static_cast<int>(*v);
  if (auto v = num("projectile_radius_mm")) o.projectile_radius_mm = *v;
  if (auto v = num("significance_sigma")) o.significance_sigma = *v;
  if (auto v = num("gravity_m_s2")) o.gravity_m_s2 = *v;
  if (auto v = num("crater_diameter_mm")) o.crater_diameter_mm = *v;
  if (auto v = num("dt_s")) o.dt_s = *v;
  o.subtract_poisson_floor = c.value("poisson_floor_subtracted", false);
  o.box_size_correction = c.value("box_size_corrected", false);
  return o;
}

// The axis the run used: `ejecta particles` writes axis_mm and bed_height_mm, `ejecta simulate`
// axis_m and bed_top_z_m.
std::optional<ImpactAxis> axis_from_curtain(const json& c) {
  auto pair = [&](const char* key) -> std::optional<std::array<double, 2>> {
    auto it = c.find(key);
    if (it == c.end() || !it->is_array() || it->size() != 2 || !(*it)[0].is_number() ||
        !(*it)[1].is_number()) {
      return std::nullopt;
    }
    return std::array<double, 2>{(*it)[0].get<double>(), (*it)[1].get<double>()};
  };
  if (auto xy = pair("axis_mm");
      xy && c.contains("bed_height_mm") && c["bed_height_mm"].is_number()) {
    return ImpactAxis{(*xy)[0] * 1e-3, (*xy)[1] * 1e-3, c["bed_height_mm"].get<double>() * 1e-3};
  }
  if (auto xy = pair("axis_m"); xy && c.contains("bed_top_z_m") && c["bed_top_z_m"].is_number()) {
    return ImpactAxis{(*xy)[0], (*xy)[1], c["bed_top_z_m"].get<double>()};
  }
  return std::nullopt;
}

// Where a time entry's snapshot is: "snapshot" (a file in DIR) or "source" (as given, which
// may be relative to where the run was started: tried as it is, relative to DIR, then its file
// name in DIR, where `ejecta simulate` writes its snapshots).
std::optional<fs::path> snapshot_file(const json& entry, const fs::path& dir) {
  if (auto it = entry.find("snapshot");
      it != entry.end() && it->is_string() && !it->get<std::string>().empty()) {
    return dir / it->get<std::string>();
  }
  if (auto it = entry.find("source");
      it != entry.end() && it->is_string() && !it->get<std::string>().empty()) {
    const fs::path p = it->get<std::string>();
    for (const fs::path& candidate : {p, dir / p, dir / p.filename()}) {
      if (fs::exists(candidate)) return candidate;
    }
    return p;  // read_dump names it in the note
  }
  return std::nullopt;
}

}  // namespace

ReportSummary write_simulation_report(const fs::path& dir, const ReportOptions& options) {
  ReportSummary summary;
  const fs::path curtain_path = dir / "curtain.json";
  if (!fs::exists(curtain_path)) throw InputError(curtain_path.string() + ": not found");
  const json curtain = read_json(curtain_path);
  if (!curtain.is_object() || !curtain.contains("times") || !curtain["times"].is_array()) {
    throw InputError(curtain_path.string() + ": no \"times\" array");
  }
  const json& times = curtain["times"];
  const fs::path fig_dir = dir / "figures";
  remove_stale_temporaries(dir);  // what a report killed mid-write left
  remove_stale_temporaries(fig_dir);
  make_figure_dir(fig_dir, options);

  const FigureOut fig7 = emit(curtain_figure(curtain), "curtain",
                              "Fig. 7: theta_c (ok snapshots, with the fit's errors) and "
                              "<v_a>/<v_r> vs time",
                              fig_dir, options, summary);

  // Per snapshot: read the dump again and analyse it with the run's options and axis.
  ParticleAnalysisOptions popts = options_from_curtain(curtain);
  std::optional<ImpactAxis> axis = axis_from_curtain(curtain);
  try {
    validate(popts, curtain_path.string());
  } catch (const InputError& e) {
    summary.notes.push_back(std::string("snapshots not re-analysed: ") + e.what());
    axis.reset();
  }
  if (!axis && !times.empty()) {
    summary.notes.push_back(
        "no impact axis in curtain.json (axis_mm + bed_height_mm, or axis_m + bed_top_z_m): "
        "snapshots not re-analysed");
  }
  std::map<fs::path, std::vector<Snapshot>> dumps;  // a file may hold several timesteps
  std::vector<std::pair<std::string, std::vector<FigureOut>>> per_snapshot;
  for (std::size_t i = 0; axis && i < times.size(); ++i) {
    const json& entry = times[i];
    if (!entry.is_object()) continue;
    const std::optional<fs::path> file = snapshot_file(entry, dir);
    const std::int64_t step = entry.value("step", std::int64_t{-1});
    const std::string label = "step " + std::to_string(step);
    if (!file) {
      summary.notes.push_back(label + ": curtain.json names no snapshot file");
      continue;
    }
    try {
      auto it = dumps.find(*file);
      if (it == dumps.end()) it = dumps.emplace(*file, read_dump(*file)).first;
      const Snapshot* snap = nullptr;
      for (const Snapshot& s : it->second) {
        if (s.step == step || (step < 0 && it->second.size() == 1)) snap = &s;
      }
      if (!snap) throw InputError(file->string() + ": no timestep " + std::to_string(step));
      const ParticleAnalysis a = analyse_particles(*snap, *axis, popts);
      // The page shows the recomputation; say so when it disagrees with what the run wrote.
      const double theta_run = number_or_nan(entry, "theta_rad");
      const double theta_now = a.theta_rad.value_or(std::nan(""));
      const bool same_theta = (std::isnan(theta_run) && std::isnan(theta_now)) ||
                              std::abs(theta_run - theta_now) <= 1e-9 * std::abs(theta_run);
      if (!same_theta || a.status != entry.value("status", a.status)) {
        summary.notes.push_back(label + ": re-analysis of " + file->filename().string() +
                                " gives theta_c " + fmt(theta_now, 5) + " (" + a.status +
                                "), curtain.json says " + fmt(theta_run, 5) + " (" +
                                entry.value("status", std::string("?")) + ")");
      }
      if (a.particles == 0) {
        summary.notes.push_back(label + ": no grains in the band, nothing to draw");
        continue;
      }
      json shown = entry;
      shown["A"] = optional_json(a.A);
      shown["B_rad2"] = optional_json(a.B_rad2);
      shown["theta_rad"] = optional_json(a.theta_rad);
      shown["theta_err_rad"] = optional_json(a.theta_err_rad);
      const double floor = popts.subtract_poisson_floor || popts.box_size_correction
                               ? std::nan("")
                               : a.poisson_floor;
      const std::string stem = "step" + std::to_string(step);
      const std::string when = label + (a.t_ms ? ", " + fmt(*a.t_ms, 1) + " ms" : std::string());
      std::vector<FigureOut> figs;
      figs.push_back(emit(azimuth_figure(shown, a.counts), stem + "_azimuth",
                          when + ": grains per box of the band (" + std::to_string(a.particles) +
                              " grains, " + std::to_string(popts.bins) + " boxes)",
                          fig_dir, options, summary));
      figs.push_back(emit(particle_spectrum_figure(shown, a.k, a.power, popts.fit_band.lo,
                                                   popts.fit_band.hi, floor),
                          stem + "_spectrum",
                          when + ": spectrum, fitted band shaded, status " + a.status +
                              (a.message.empty() ? std::string() : " (" + a.message + ")"),
                          fig_dir, options, summary));
      per_snapshot.emplace_back(when, std::move(figs));
    } catch (const std::exception& e) {
      summary.notes.push_back(label + ": " + one_line(e.what()));
    }
  }

  // A simulation is named by its scene; a particle analysis by its folder.
  const bool simulated = curtain.contains("scene") && curtain["scene"].is_string();
  const std::string title = simulated ? curtain["scene"].get<std::string>() : folder_name(dir);
  std::ostringstream h;
  h << page_head("ejecta simulation report: " + title);
  h << "<h1>" << (simulated ? "Simulation " : "Particle analysis: ") << html_escape(title)
    << "</h1>\n<p>";
  if (curtain.contains("status")) {
    h << "status " << html_escape(curtain.value("status", std::string()));
    const std::string message = curtain.value("message", std::string());
    if (!message.empty()) h << " (" << html_escape(message) << ")";
    h << " &middot; ";
  }
  // A curtain.json without tau_ms: t / (t/tau) of the first timed entry.
  json tau = curtain.value("tau_ms", json());
  for (const json& t : times) {
    if (tau.is_number()) break;
    const double t_ms = number_or_nan(t, "t_ms"), ratio = number_or_nan(t, "t_over_tau");
    if (std::isfinite(t_ms) && ratio > 0.0) tau = t_ms / ratio;
  }
  h << "tau = " << format_cell(tau, 1) << " ms &middot; " << times.size() << " snapshots</p>\n";
  const json warnings = curtain.value("warnings", json::array());
  if (warnings.is_array() && !warnings.empty()) {
    h << "<h2>Warnings</h2>\n<ul id=\"warnings\" class=\"bad\">";
    for (const json& w : warnings) {
      h << "<li>" << html_escape(w.is_string() ? w.get<std::string>() : w.dump()) << "</li>";
    }
    h << "</ul>\n";
  }
  h << "<h2>theta_c per snapshot</h2>\n<table id=\"times\"><tr><th>step</th><th>t (ms)</th>"
       "<th>t/tau</th><th>grains</th><th>per box</th><th>theta_c (rad)</th><th>va/vr</th>"
       "<th>significance</th><th class=\"l\">status</th></tr>\n";
  for (const json& t : times) {
    if (!t.is_object()) continue;
    const std::string status = t.value("status", std::string());
    h << "<tr" << (status == "ok" ? "" : " class=\"bad\"") << "><td>"
      << html_escape(t.contains("step") ? t["step"].dump() : "—") << "</td><td>"
      << format_cell(t.value("t_ms", json()), 2) << "</td><td>"
      << format_cell(t.value("t_over_tau", json()), 4) << "</td><td>"
      << html_escape(t.contains("particles") ? t["particles"].dump() : "—") << "</td><td>"
      << format_cell(t.value("grains_per_box", json()), 3) << "</td><td>"
      << plus_minus(t.value("theta_rad", json()), t.value("theta_err_rad", json()), 4)
      << "</td><td>"
      << plus_minus(t.value("va_over_vr", json()), t.value("va_over_vr_err", json()), 4)
      << "</td><td>" << format_cell(t.value("significance", json()), 1)
      << "</td><td class=\"l\" title=\"" << html_escape(t.value("message", std::string())) << "\">"
      << html_escape(status) << "</td></tr>\n";
  }
  h << "</table>\n<h2>Figures</h2>\n<div class=\"wide\">" << img_tag(fig7) << "</div>\n";
  for (const auto& [when, figs] : per_snapshot) {
    h << "<h2>Snapshot " << html_escape(when) << "</h2>\n";
    for (const FigureOut& f : figs) h << img_tag(f);
  }
  if (auto it = curtain.find("phases"); it != curtain.end() && it->is_array() && !it->empty()) {
    h << "<h2>Phases: time step and performance</h2>\n" << objects_table(*it, "phases");
  }
  if (auto it = curtain.find("diagnostics"); it != curtain.end() && it->is_object()) {
    h << "<h2>Diagnostics</h2>\n" << kv_table(*it, {}, "diagnostics");
  }
  h << notes_html(summary.notes);
  h << "<h2>Run and settings</h2>\n"
    << kv_table(curtain, {"times", "phases", "diagnostics", "warnings"}, "settings") << page_tail();
  summary.html = dir / "report.html";
  write_file_atomic(summary.html, h.str());
  return summary;
}

}  // namespace ejecta
