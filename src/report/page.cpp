// The pieces every report page shares (page.hpp) and the public formatting helpers.
#include "ejecta/report/report.hpp"

#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <system_error>

#include <nlohmann/json.hpp>

#include "ejecta/core/atomic_file.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/core/json_values.hpp"
#include "page.hpp"

namespace ejecta {

namespace fs = std::filesystem;
using json = nlohmann::json;
using namespace report_page;

std::string format_cell(const json& value, int precision) {
  if (!value.is_number()) return "—";
  const double v = value.get<double>();
  if (!std::isfinite(v)) return "—";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", precision, v);
  return buf;
}

std::string html_escape(const std::string& text) {
  std::string out;
  for (char c : text) {
    switch (c) {
      case '&':
        out += "&amp;";
        break;
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '"':
        out += "&quot;";
        break;
      default:
        out += c;
    }
  }
  return out;
}

namespace report_page {

namespace {

// A value as a table shows it: strings bare, null "—"; compact: floats to 6 significant digits
// (arrays of them too), else JSON as written.
std::string value_text(const json& j, bool compact) {
  if (j.is_null()) return "—";
  if (j.is_string()) return j.get<std::string>();
  if (compact && j.is_number_float()) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.6g", j.get<double>());
    return buf;
  }
  if (compact && j.is_array()) {
    std::string out = "[";
    for (std::size_t i = 0; i < j.size(); ++i) out += (i ? ", " : "") + value_text(j[i], true);
    return out + "]";
  }
  return j.dump();
}

const char* kCss =
    R"(body{font-family:system-ui,-apple-system,"Segoe UI",sans-serif;margin:2em auto;
max-width:1100px;color:#222;line-height:1.4}h1{font-size:1.6em}h2{font-size:1.25em;margin-top:1.6em;
border-bottom:1px solid #ccc}table{border-collapse:collapse;margin:0.5em 0;font-size:0.92em}
td,th{padding:3px 10px;border-bottom:1px solid #e4e4e4;text-align:right}th{background:#f3f3f3}
td.l,th.l{text-align:left}tr.bad td{color:#a33}figure{display:inline-block;margin:6px;
vertical-align:top}figure img{max-width:520px;border:1px solid #ddd}figcaption{font-size:0.85em;
color:#555;max-width:520px}.wide img{max-width:800px}.note{color:#666;font-size:0.9em})";

// Inline, no external source: once loaded, the title says how many images the page has and how
// many did not decode (naturalWidth 0), for a headless browser's --dump-dom to read.
const char* kImageCheckScript =
    R"(<script>window.addEventListener("load",function(){var im=document.images,b=0;)"
    R"(for(var i=0;i<im.length;i++){if(!im[i].complete||im[i].naturalWidth===0)b++;})"
    R"(document.title+=" [images "+im.length+", broken "+b+"]";});</script>)";

}  // namespace

double number_or_nan(const json& j, const char* key) {
  if (!j.is_object()) return std::nan("");
  auto it = j.find(key);
  return it != j.end() && it->is_number() ? it->get<double>() : std::nan("");
}

json read_json(const fs::path& path) {
  std::ifstream in(path);
  if (!in) throw InputError(path.string() + ": cannot read");
  try {
    return json::parse(in);
  } catch (const json::exception& e) {
    throw InputError(path.string() + ": not valid JSON (" + e.what() + ")");
  }
}

std::string fmt(double v, int precision) {
  return format_cell(finite_or_null(v), precision);
}

FigureOut emit(const Figure& f, const std::string& stem, const std::string& caption,
               const fs::path& fig_dir, const ReportOptions& options, ReportSummary& summary) {
  FigureOut out{caption, render_figure(f, PlotFormat::Png)};
  if (options.write_figure_files) {
    write_file_atomic(fig_dir / (stem + ".png"), out.png);
    write_file_atomic(fig_dir / (stem + ".svg"), render_figure(f, PlotFormat::Svg));
    summary.figures.push_back(fig_dir / (stem + ".png"));
    summary.figures.push_back(fig_dir / (stem + ".svg"));
  }
  return out;
}

std::string img_tag(const FigureOut& fig) {
  return "<figure><img alt=\"" + html_escape(fig.caption) + "\" src=\"data:image/png;base64," +
         base64_encode(fig.png) + "\"><figcaption>" + html_escape(fig.caption) +
         "</figcaption></figure>\n";
}

void flatten(const json& j, const std::string& prefix,
             std::vector<std::pair<std::string, std::string>>& rows, bool compact) {
  if (j.is_object()) {
    for (auto it = j.begin(); it != j.end(); ++it) {
      flatten(it.value(), prefix.empty() ? it.key() : prefix + "." + it.key(), rows, compact);
    }
    return;
  }
  rows.emplace_back(prefix, value_text(j, compact));
}

std::string page_head(const std::string& title) {
  return "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>" +
         html_escape(title) + "</title><style>" + kCss + "</style></head><body>\n";
}

std::string page_tail() {
  return std::string(kImageCheckScript) + "\n</body></html>\n";
}

json optional_json(const std::optional<double>& v) {
  return finite_or_null(v);
}

std::string cell(const std::optional<double>& v, int precision) {
  return format_cell(optional_json(v), precision);
}

std::string plus_minus(const json& a, const json& b, int precision) {
  const std::string x = format_cell(a, precision);
  if (x == "—") return x;
  const std::string e = format_cell(b, precision);
  return e == "—" ? x : x + " ± " + e;
}

std::string folder_name(const fs::path& dir) {
  fs::path p = fs::absolute(dir).lexically_normal();
  if (p.filename().empty()) p = p.parent_path();
  return p.filename().string();
}

void make_figure_dir(const fs::path& fig_dir, const ReportOptions& options) {
  if (!options.write_figure_files) return;
  std::error_code ec;
  fs::create_directories(fig_dir, ec);
  if (ec) throw InputError(fig_dir.string() + ": cannot create (" + ec.message() + ")");
}

std::string notes_html(const std::vector<std::string>& notes) {
  if (notes.empty()) return {};
  std::ostringstream h;
  h << "<h2>Notes</h2>\n<ul class=\"note\">";
  for (const std::string& n : notes) h << "<li>" << html_escape(n) << "</li>";
  h << "</ul>\n";
  return h.str();
}

}  // namespace report_page

}  // namespace ejecta
