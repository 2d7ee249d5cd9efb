// The trade-off page of `ejecta tradeoffs`: accuracy against time per analysis knob, the
// Pareto fronts, the table of rows and the error-bar check.
#include "ejecta/report/report.hpp"

#include <algorithm>
#include <sstream>
#include <utility>

#include <nlohmann/json.hpp>

#include "ejecta/core/atomic_file.hpp"
#include "page.hpp"

namespace ejecta {

namespace fs = std::filesystem;
using json = nlohmann::json;
using namespace report_page;

Figure tradeoff_figure(const std::vector<TradeoffRow>& rows) {
  Figure f;
  f.title = "Accuracy vs cost of the analysis knobs";
  f.x_label = "analysis time per shot (ms)";
  f.y_label = "mean |#gh / #gh#dtrue#u - 1|";
  f.log_x = true;
  f.log_y = true;
  std::vector<std::string> groups;
  for (const TradeoffRow& r : rows) {
    if (std::find(groups.begin(), groups.end(), r.group) == groups.end()) groups.push_back(r.group);
  }
  for (std::size_t g = 0; g < groups.size(); ++g) {
    Series all{groups[g], {}, {}, {}, false, true};
    Series front{"", {}, {}, {}, true, false};
    all.colour = front.colour = static_cast<int>(g);
    std::vector<std::pair<double, double>> pareto;
    for (const TradeoffRow& r : rows) {
      if (r.group != groups[g] || !r.mean_abs_error || !(*r.mean_abs_error > 0.0)) continue;
      all.x.push_back(r.time_ms);
      all.y.push_back(*r.mean_abs_error);
      if (r.pareto) pareto.emplace_back(r.time_ms, *r.mean_abs_error);
    }
    std::sort(pareto.begin(), pareto.end());
    for (const auto& [t, e] : pareto) {
      front.x.push_back(t);
      front.y.push_back(e);
    }
    f.series.push_back(std::move(all));
    if (front.x.size() >= 2) f.series.push_back(std::move(front));
  }
  return f;
}

std::vector<fs::path> write_tradeoff_report(const TradeoffReport& report, const fs::path& dir) {
  const Figure f = tradeoff_figure(report.rows);
  const std::string png = render_figure(f, PlotFormat::Png);
  write_file_atomic(dir / "pareto.png", png);
  write_file_atomic(dir / "pareto.svg", render_figure(f, PlotFormat::Svg));
  std::ostringstream h;
  h << page_head("ejecta tradeoffs");
  h << "<h1>Accuracy against time</h1>\n<div class=\"wide\">"
    << img_tag({"mean |theta/truth - 1| vs analysis time per knob group; lines join each group's "
                "Pareto front",
                png})
    << "</div>\n<table id=\"tradeoffs\"><tr><th class=\"l\">group</th><th class=\"l\">setting"
       "</th><th>ok/windows</th><th>mean |err|</th><th>max |err|</th><th>time (ms)</th>"
       "<th class=\"l\">Pareto</th><th class=\"l\">note</th></tr>\n";
  for (const TradeoffRow& r : report.rows) {
    h << "<tr><td class=\"l\">" << html_escape(r.group) << "</td><td class=\"l\">"
      << html_escape(r.setting) << (r.is_default ? " (default)" : "") << "</td><td>" << r.ok_windows
      << "/" << r.windows << "</td><td>" << cell(r.mean_abs_error, 4) << "</td><td>"
      << cell(r.max_abs_error, 4) << "</td><td>" << fmt(r.time_ms, 2) << "</td><td class=\"l\">"
      << (r.pareto ? "yes" : "") << "</td><td class=\"l\">" << html_escape(r.note)
      << "</td></tr>\n";
  }
  const ErrorBarCheck& e = report.error_bars;
  h << "</table>\n<p id=\"error-bars\">error bars over " << e.realisations
    << " realisations: spread " << fmt(e.spread, 5) << " rad, mean reported "
    << fmt(e.mean_reported, 5) << " rad, ratio " << fmt(e.ratio, 2) << "</p>\n"
    << page_tail();
  write_file_atomic(dir / "tradeoffs.html", h.str());
  return {dir / "pareto.png", dir / "pareto.svg", dir / "tradeoffs.html"};
}

}  // namespace ejecta
