// What every report page shares (src/report/): reading the tools' JSON, numbers as the tables
// show them, figures rendered into the page (and copied to DIR/figures), the page's head and
// tail, and its notes. Internal to the reports.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "ejecta/core/json_values.hpp"
#include "ejecta/report/plot.hpp"
#include "ejecta/report/report.hpp"

namespace ejecta::report_page {

// j[key] when it is a number, else NaN.
double number_or_nan(const nlohmann::json& j, const char* key);

// The file parsed; InputError naming it when it cannot be read or is not JSON.
nlohmann::json read_json(const std::filesystem::path& path);

// format_cell of a double (non-finite: "—").
std::string fmt(double v, int precision);

struct FigureOut {
  std::string caption;
  std::string png;  // bytes
};

// Renders a figure to PNG for the page and, when asked, writes PNG and SVG copies.
FigureOut emit(const Figure& f, const std::string& stem, const std::string& caption,
               const std::filesystem::path& fig_dir, const ReportOptions& options,
               ReportSummary& summary);

// The figure as an <img> with its caption, the PNG inline (base64).
std::string img_tag(const FigureOut& fig);

// Flattens an object into (key path, value) rows; compact: floats to 6 significant digits.
void flatten(const nlohmann::json& j, const std::string& prefix,
             std::vector<std::pair<std::string, std::string>>& rows, bool compact = false);

// The page up to <body> (the inline style sheet) and from the image check script to the end.
std::string page_head(const std::string& title);
std::string page_tail();

// A value for a table: null when absent or not finite.
nlohmann::json optional_json(const std::optional<double>& v);
std::string cell(const std::optional<double>& v, int precision);

// "a ± b", or "—" when a is missing; "a" alone when b is.
std::string plus_minus(const nlohmann::json& a, const nlohmann::json& b, int precision);

// The folder's own name ("out" for "out/", "." or a path ending in "/").
std::string folder_name(const std::filesystem::path& dir);

// Creates DIR/figures when the figures are written; InputError when it cannot.
void make_figure_dir(const std::filesystem::path& fig_dir, const ReportOptions& options);

// The "Notes" section (empty when there are none).
std::string notes_html(const std::vector<std::string>& notes);

}  // namespace ejecta::report_page
