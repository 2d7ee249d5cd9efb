// The batch page: the summary of `ejecta batch`, theta_c of every shot, links to the shots'
// own pages, the failures.
#include "ejecta/report/report.hpp"

#include <algorithm>
#include <cctype>
#include <cstdio>
#include <sstream>

#include <nlohmann/json.hpp>

#include "ejecta/core/atomic_file.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/core/text.hpp"
#include "ejecta/io/batch.hpp"
#include "page.hpp"

namespace ejecta {

namespace fs = std::filesystem;
using json = nlohmann::json;
using namespace report_page;

namespace {

// A relative link to a path segment: everything but unreserved characters percent-encoded.
std::string url_segment(const std::string& name) {
  std::string out;
  for (unsigned char c : name) {
    if (std::isalnum(c) || c == '-' || c == '_' || c == '.' || c == '~') {
      out += static_cast<char>(c);
    } else {
      char buf[4];
      std::snprintf(buf, sizeof buf, "%%%02X", c);
      out += buf;
    }
  }
  return out;
}

// A name usable as one folder below DIR (batch shot names are; never "..", never a path).
bool plain_folder_name(const std::string& name) {
  return !name.empty() && name != "." && name != ".." && name.find('/') == std::string::npos &&
         name.find('\\') == std::string::npos;
}

}  // namespace

ReportSummary write_batch_report(const fs::path& dir, const BatchReportOptions& options) {
  ReportSummary summary;
  const fs::path summary_path = dir / "summary.json";
  if (!fs::exists(summary_path)) throw InputError(summary_path.string() + ": not found");
  const json j = read_json(summary_path);
  TauRange range;
  // The batch's own reader: the same checks as `ejecta batch --merge`.
  const std::vector<SummaryRow> rows = summary_rows_from_json(j, summary_path.string(), &range);

  // The shots: summary.json's list, else the rows' shots in order.
  struct ShotEntry {
    std::string name, status, shot_toml;
    bool has_results = false, has_page = false;
  };
  std::vector<ShotEntry> shots;
  if (auto it = j.find("shots"); it != j.end() && it->is_array()) {
    for (const json& s : *it) {
      if (!s.is_object()) continue;
      shots.push_back({s.value("name", std::string()), s.value("status", std::string()),
                       s.value("shot_toml", std::string())});
    }
  } else {
    for (const SummaryRow& r : rows) {
      if (shots.empty() || shots.back().name != r.shot) shots.push_back({r.shot, "", ""});
    }
  }

  const fs::path fig_dir = dir / "figures";
  remove_stale_temporaries(dir);  // what a report killed mid-write left
  remove_stale_temporaries(fig_dir);
  make_figure_dir(fig_dir, options.shot);
  std::vector<json> results;
  for (ShotEntry& s : shots) {
    if (!plain_folder_name(s.name)) continue;
    const fs::path shot_dir = dir / s.name;
    if (!fs::exists(shot_dir / "results.json")) continue;
    try {
      results.push_back(read_json(shot_dir / "results.json"));
      s.has_results = true;
      if (options.write_shot_reports) {
        const ReportSummary shot_report = write_shot_report(shot_dir, options.shot);
        for (const std::string& n : shot_report.notes) {
          // The batch keeps no diagnostics: that note would repeat for every shot.
          if (n.rfind("no diagnostics.json", 0) != 0) summary.notes.push_back(s.name + ": " + n);
        }
      }
    } catch (const std::exception& e) {
      summary.notes.push_back(s.name + ": " + one_line(e.what()));
    }
    s.has_page = fs::exists(shot_dir / "report.html");
  }

  Figure theta = theta_figure_shots(results);
  theta.title = "#gh#dc#u vs t / #gt, every shot of the batch";
  // Past a dozen (shot, line) series a legend hides the data; the colours then only separate.
  if (theta.series.size() > 12) theta.legend = false;
  const FigureOut theta_fig =
      emit(theta, "theta_vs_t_shots",
           "theta_c vs t/tau of every shot and line, ok windows, with the fits' errors" +
               std::string(theta.legend ? "" : " (too many series for a legend)"),
           fig_dir, options.shot, summary);

  auto link = [&](const std::string& name) {
    for (const ShotEntry& s : shots) {
      if (s.name == name && s.has_page) {
        return "<a href=\"" + html_escape(url_segment(name)) + "/report.html\">" +
               html_escape(name) + "</a>";
      }
    }
    return html_escape(name);
  };

  std::size_t analysed = 0, skipped = 0, failed = 0;
  for (const ShotEntry& s : shots) {
    analysed += s.status == "analysed";
    skipped += s.status == "skipped";
    failed += s.status == "failed";
  }
  std::vector<std::string> meta_keys;
  for (const SummaryRow& r : rows) {
    for (const auto& [k, v] : r.metadata) {
      if (std::find(meta_keys.begin(), meta_keys.end(), k) == meta_keys.end()) {
        meta_keys.push_back(k);
      }
    }
  }
  std::sort(meta_keys.begin(), meta_keys.end());

  std::ostringstream h;
  const std::string name = folder_name(dir);
  h << page_head("ejecta batch report: " + name);
  h << "<h1>Batch " << html_escape(name) << "</h1>\n<p>" << shots.size() << " shots: analysed "
    << analysed << ", skipped (complete) " << skipped << ", failed " << failed
    << " &middot; theta_c over " << format_number(range.lo) << " &le; t/tau &le; "
    << format_number(range.hi) << "</p>\n";
  h << "<h2>Summary per shot and line</h2>\n<table id=\"summary\"><tr><th class=\"l\">shot</th>"
       "<th class=\"l\">line</th><th>tau (ms)</th><th>windows</th><th>theta_c mean &plusmn; sd "
       "(rad)</th><th>weighted mean &plusmn; err (rad)</th><th>weighted windows</th>";
  for (const std::string& k : meta_keys) h << "<th class=\"l\">" << html_escape(k) << "</th>";
  h << "</tr>\n";
  for (const SummaryRow& r : rows) {
    const ThetaStats& st = r.stats;
    h << "<tr" << (st.windows == 0 ? " class=\"bad\"" : "") << "><td class=\"l\">" << link(r.shot)
      << "</td><td class=\"l\">" << html_escape(r.line) << "</td><td>" << cell(r.tau_ms, 1)
      << "</td><td>" << st.windows << "/" << r.windows_total << "</td><td>"
      << plus_minus(optional_json(st.mean_rad), optional_json(st.sd_rad), 4) << "</td><td>"
      << plus_minus(optional_json(st.weighted_mean_rad), optional_json(st.weighted_err_rad), 4)
      << "</td><td>" << st.weighted_windows << "</td>";
    for (const std::string& k : meta_keys) {
      auto it = r.metadata.find(k);
      h << "<td class=\"l\">" << html_escape(it == r.metadata.end() ? "" : it->second) << "</td>";
    }
    h << "</tr>\n";
  }
  h << "</table>\n<h2>theta_c of every shot</h2>\n<div class=\"wide\">" << img_tag(theta_fig)
    << "</div>\n";
  h << "<h2>Shots</h2>\n<table id=\"shots\"><tr><th class=\"l\">shot</th><th class=\"l\">status"
       "</th><th class=\"l\">shot.toml</th></tr>\n";
  for (const ShotEntry& s : shots) {
    h << "<tr" << (s.status == "failed" ? " class=\"bad\"" : "") << "><td class=\"l\">"
      << link(s.name) << "</td><td class=\"l\">" << html_escape(s.status) << "</td><td class=\"l\">"
      << html_escape(s.shot_toml) << "</td></tr>\n";
  }
  h << "</table>\n<h2>Failures</h2>\n";
  const json failures = j.value("failures", json::array());
  if (!failures.is_array() || failures.empty()) {
    h << "<p id=\"failures\">none</p>\n";
  } else {
    h << "<table id=\"failures\"><tr><th class=\"l\">shot</th><th class=\"l\">file</th>"
         "<th class=\"l\">reason</th></tr>\n";
    for (const json& f : failures) {
      if (!f.is_object()) continue;
      h << "<tr class=\"bad\"><td class=\"l\">" << html_escape(f.value("shot", std::string()))
        << "</td><td class=\"l\">" << html_escape(f.value("file", std::string()))
        << "</td><td class=\"l\">" << html_escape(f.value("reason", std::string()))
        << "</td></tr>\n";
    }
    h << "</table>\n";
  }
  h << notes_html(summary.notes) << page_tail();
  summary.html = dir / "report.html";
  write_file_atomic(summary.html, h.str());
  return summary;
}

}  // namespace ejecta
