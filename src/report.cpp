// The shot report: figures from results.json / diagnostics.json, one self-contained HTML page.
#include "ejecta/report.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <sstream>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "ejecta/error.hpp"
#include "ejecta/frames.hpp"
#include "ejecta/io.hpp"

namespace ejecta {

namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

double number_or_nan(const json& j, const char* key) {
  if (!j.is_object()) return std::nan("");
  auto it = j.find(key);
  return it != j.end() && it->is_number() ? it->get<double>() : std::nan("");
}

std::vector<double> numbers(const json& j) {
  std::vector<double> out;
  if (!j.is_array()) return out;
  for (const json& v : j) out.push_back(v.is_number() ? v.get<double>() : std::nan(""));
  return out;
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

std::string encode_png(const cv::Mat& img) {
  std::vector<uchar> buf;
  if (!cv::imencode(".png", img, buf)) return {};
  return std::string(buf.begin(), buf.end());
}

// "GB100_2 h80 34.0 ms" -> "h80_t034.0" style file stems.
std::string window_stem(const std::string& line, double t_ms) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "_t%06.1f", std::isfinite(t_ms) ? t_ms : 0.0);
  std::string stem = line;
  for (char& c : stem) {
    if (!std::isalnum(static_cast<unsigned char>(c))) c = '_';
  }
  return stem + buf;
}

std::string fmt(double v, int precision) {
  return format_cell(std::isfinite(v) ? json(v) : json(nullptr), precision);
}

}  // namespace

std::string format_cell(const json& value, int precision) {
  if (!value.is_number()) return "—";
  const double v = value.get<double>();
  if (!std::isfinite(v)) return "—";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", precision, v);
  return buf;
}

std::string base64_encode(const std::string& bytes) {
  static const char* kAlphabet = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((bytes.size() + 2) / 3 * 4);
  std::size_t i = 0;
  for (; i + 2 < bytes.size(); i += 3) {
    const unsigned v = (static_cast<unsigned char>(bytes[i]) << 16) |
                       (static_cast<unsigned char>(bytes[i + 1]) << 8) |
                       static_cast<unsigned char>(bytes[i + 2]);
    out += kAlphabet[(v >> 18) & 63];
    out += kAlphabet[(v >> 12) & 63];
    out += kAlphabet[(v >> 6) & 63];
    out += kAlphabet[v & 63];
  }
  if (i < bytes.size()) {
    unsigned v = static_cast<unsigned char>(bytes[i]) << 16;
    if (i + 1 < bytes.size()) v |= static_cast<unsigned char>(bytes[i + 1]) << 8;
    out += kAlphabet[(v >> 18) & 63];
    out += kAlphabet[(v >> 12) & 63];
    out += i + 1 < bytes.size() ? kAlphabet[(v >> 6) & 63] : '=';
    out += '=';
  }
  return out;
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

Figure theta_figure_shots(const std::vector<json>& shots) {
  Figure f;
  f.title = "Characteristic angle of the ray pattern";
  f.x_label = "t / #gt";
  f.y_label = "#gh#dc#u (rad)";
  f.y_from_zero = true;
  int colour = 0;
  for (const json& results : shots) {
    const std::string shot = results.value("shot", std::string());
    if (!results.contains("lines") || !results["lines"].is_array()) continue;
    for (const json& line : results["lines"]) {
      if (!line.is_object()) continue;
      Series s;
      s.label = shots.size() > 1 ? shot + " " + line.value("name", std::string())
                                 : line.value("name", std::string());
      s.line = false;
      s.markers = true;
      s.colour = colour++;
      for (const json& w : line.value("windows", json::array())) {
        if (!w.is_object()) continue;
        if (w.value("status", std::string()) != "ok") continue;
        const double x = number_or_nan(w, "t_over_tau"), y = number_or_nan(w, "theta_rad");
        if (!std::isfinite(x) || !std::isfinite(y)) continue;
        s.x.push_back(x);
        s.y.push_back(y);
        const double e = number_or_nan(w, "theta_err_rad");
        s.y_err.push_back(std::isfinite(e) ? e : 0.0);
      }
      f.series.push_back(std::move(s));
    }
  }
  // The paper's frame (Fig. 5): 0 <= t/tau <= 1 and theta_c from 0, widened to fit the data.
  double x_max = 1.0, y_max = 0.1;
  for (const Series& s : f.series) {
    for (std::size_t i = 0; i < s.x.size(); ++i) {
      x_max = std::max(x_max, 1.05 * s.x[i]);
      y_max = std::max(y_max, 1.15 * (s.y[i] + s.y_err[i]));
    }
  }
  f.x_lo = 0.0;
  f.x_hi = x_max;
  f.y_lo = 0.0;
  f.y_hi = y_max;
  f.legend_bottom = true;
  return f;
}

Figure theta_figure(const json& results) {
  Figure f = theta_figure_shots({results});
  f.legend_bottom = true;
  f.title = "#gh#dc#u vs t / #gt: " + results.value("shot", std::string());
  return f;
}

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
  f.series = {theta, ratio};
  f.legend_bottom = true;
  return f;
}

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

Figure profiles_figure(const WindowView& view) {
  Figure f;
  const double t_ms = number_or_nan(*view.window, "t_ms");
  f.title = "Profiles along the arc: " + view.line + ", window at " + fmt(t_ms, 1) + " ms";
  f.x_label = "arc length s (mm)";
  f.y_label = "I / #fi<I>#fn + offset";
  f.legend = true;
  if (!view.diagnostics) return f;
  const json& d = *view.diagnostics;
  const double ds = number_or_nan(d, "ds_mm");
  const std::vector<double> times = numbers(d.value("frame_times_ms", json::array()));
  const json profiles = d.value("profiles", json::array());
  for (std::size_t i = 0; i < profiles.size(); ++i) {
    std::vector<double> p = numbers(profiles[i]);
    double sum = 0.0;
    int n = 0;
    for (double v : p) {
      if (std::isfinite(v)) {
        sum += v;
        ++n;
      }
    }
    const double mean = n > 0 ? sum / n : 0.0;
    Series s;
    s.label = i < times.size() ? "t = " + fmt(times[i], 1) + " ms" : "";
    s.colour = static_cast<int>(i);
    s.line_width = 1.2;
    for (std::size_t j = 0; j < p.size(); ++j) {
      s.x.push_back(std::isfinite(ds) ? j * ds : static_cast<double>(j));
      // Each profile relative to its mean, offset by 1 per frame as in the paper's Fig. 3.
      const double rel = std::abs(mean) > 1e-300 ? p[j] / mean : std::nan("");
      s.y.push_back(rel + static_cast<double>(i));
    }
    f.series.push_back(std::move(s));
  }
  if (!std::isfinite(ds)) f.x_label = "sample j";
  return f;
}

Figure spectrum_figure(const WindowView& view, const json& settings) {
  Figure f;
  const json& w = *view.window;
  const double t_ms = number_or_nan(w, "t_ms");
  f.title = "Spectrum: " + view.line + ", window at " + fmt(t_ms, 1) + " ms";
  f.x_label = "k (mm#u-1#d)";
  f.y_label = "(P - noise) / max P";
  if (!view.diagnostics) return f;
  const json& d = *view.diagnostics;
  const std::vector<double> k = numbers(d.value("k_per_mm", json::array()));
  std::vector<double> p = numbers(d.value("power", json::array()));
  // Shown relative to the largest P_n (n >= 1): the scale is arbitrary (METHOD.md 3).
  double p_max = 0.0;
  for (std::size_t i = 1; i < p.size(); ++i) {
    if (std::isfinite(p[i])) p_max = std::max(p_max, std::abs(p[i]));
  }
  const double unit = p_max > 0.0 ? p_max : 1.0;
  for (double& v : p) v /= unit;
  const double period = number_or_nan(d, "period_mm");

  int fit_lo = 10, fit_hi = 48, noise_lo = 49, noise_hi = 64;
  if (settings.contains("fit_band") && settings["fit_band"].size() == 2) {
    fit_lo = settings["fit_band"][0].get<int>();
    fit_hi = settings["fit_band"][1].get<int>();
  }
  if (settings.contains("noise_band") && settings["noise_band"].size() == 2) {
    noise_lo = settings["noise_band"][0].get<int>();
    noise_hi = settings["noise_band"][1].get<int>();
  }
  // Band edges halfway between wavenumbers, so a shaded band covers exactly its points.
  if (std::isfinite(period) && period > 0.0) {
    f.bands.push_back(
        {0.0, (fit_lo - 0.5) / period, "excluded: n < " + std::to_string(fit_lo), {215, 215, 215}});
    f.bands.push_back(
        {(noise_lo - 0.5) / period,
         (noise_hi + 0.5) / period,
         "noise band: n = " + std::to_string(noise_lo) + "-" + std::to_string(noise_hi),
         {250, 225, 190}});
    if (noise_lo > fit_hi + 1) {
      f.bands.push_back({(fit_hi + 0.5) / period,
                         (noise_lo - 0.5) / period,
                         "excluded: n > " + std::to_string(fit_hi),
                         {215, 215, 215}});
    }
  }
  Series data;
  data.label = "averaged, noise subtracted";
  data.line = true;
  data.markers = true;
  data.line_width = 1.0;
  data.colour = 0;
  data.x = k;
  data.y = p;
  // n = 0 is the mean level, not part of the pattern: leave it out of the picture.
  if (!data.x.empty()) {
    data.x.erase(data.x.begin());
    data.y.erase(data.y.begin());
  }
  f.series.push_back(data);

  const double A = number_or_nan(w, "A") / unit, B = number_or_nan(w, "B_mm2");
  if (std::isfinite(A) && std::isfinite(B) && !k.empty()) {
    Series fit;
    fit.label = "Gaussian fit, #gl#dc#u = " + fmt(number_or_nan(w, "lambda_mm"), 2) + " #(2233) " +
                fmt(number_or_nan(w, "lambda_err_mm"), 2) + " mm";
    fit.colour = 1;
    fit.line_width = 2.0;
    const double k_max = k.back();
    for (int i = 0; i <= 200; ++i) {
      const double kk = k_max * i / 200.0;
      fit.x.push_back(kk);
      fit.y.push_back(A * std::exp(-B * kk * kk));
    }
    f.series.push_back(std::move(fit));
    // The y range from the data; the fit's peak at k = 0 lies in the excluded band.
    double lo = 0.0, hi = 0.0;
    for (std::size_t i = 1; i < p.size(); ++i) {
      if (!std::isfinite(p[i])) continue;
      lo = std::min(lo, p[i]);
      hi = std::max(hi, p[i]);
    }
    if (hi > lo) {
      f.y_lo = lo - 0.05 * (hi - lo);
      f.y_hi = hi + 0.12 * (hi - lo);
    }
  }
  if (!k.empty()) {
    f.x_lo = 0.0;
    f.x_hi = k.back();
  }
  return f;
}

cv::Mat frame_overlay(const cv::Mat& frame, const json& results,
                      const std::vector<WindowView>& windows_at_frame, int min_side_px) {
  cv::Mat grey = to_grey(frame);
  cv::Mat grey_f;
  grey.convertTo(grey_f, CV_64F);
  double lo = 0.0, hi = 0.0;
  cv::minMaxLoc(grey_f, &lo, &hi);
  cv::Mat grey8;
  grey_f.convertTo(grey8, CV_8U, hi > lo ? 255.0 / (hi - lo) : 1.0,
                   hi > lo ? -lo * 255.0 / (hi - lo) : 0.0);
  const int side = std::min(grey8.cols, grey8.rows);
  const double scale = side > 0 && side < min_side_px ? std::ceil(double(min_side_px) / side) : 1.0;
  cv::Mat big;
  cv::resize(grey8, big, cv::Size(), scale, scale, cv::INTER_NEAREST);
  cv::Mat out;
  cv::cvtColor(big, out, cv::COLOR_GRAY2BGR);
  // Pixel centres are integer coordinates (METHOD.md 2): centre of pixel x maps to (x + 0.5) s.
  auto at = [&](double x, double y) {
    return cv::Point(static_cast<int>(std::lround((x + 0.5) * scale)),
                     static_cast<int>(std::lround((y + 0.5) * scale)));
  };
  auto bgr = [](int i) {
    const Rgb c = palette_colour(i);
    return cv::Scalar(c[2], c[1], c[0]);
  };
  const int thick = std::max(1, static_cast<int>(scale / 2));
  int li = 0;
  for (const json& line : results.value("lines", json::array())) {
    if (!line.is_object()) continue;
    const json from = line.value("from_px", json::array()), to = line.value("to_px", json::array());
    if (from.size() != 2 || to.size() != 2 || !from[0].is_number() || !to[0].is_number()) continue;
    const cv::Scalar colour = bgr(li == 0 ? 4 : li + 1);
    const double y_row = from[1].get<double>();
    cv::line(out, at(from[0].get<double>(), from[1].get<double>()),
             at(to[0].get<double>(), to[1].get<double>()), colour, thick, cv::LINE_AA);
    cv::putText(out, line.value("name", std::string()),
                at(to[0].get<double>(), to[1].get<double>()) + cv::Point(6, -6),
                cv::FONT_HERSHEY_SIMPLEX, 0.6, colour, 1, cv::LINE_AA);
    // The silhouette edges on this line's row, from the frame's diagnostics.
    for (const WindowView& v : windows_at_frame) {
      if (v.line != line.value("name", std::string()) || !v.diagnostics) continue;
      for (const char* key : {"silhouette_left_px", "silhouette_right_px"}) {
        const std::vector<double> xs = numbers(v.diagnostics->value(key, json::array()));
        if (xs.empty() || !std::isfinite(xs.front())) continue;
        const cv::Point c = at(xs.front(), y_row);
        const int h = static_cast<int>(6 * std::max(1.0, scale / 2));
        cv::line(out, c - cv::Point(0, 2 * h), c + cv::Point(0, 2 * h), bgr(5), thick + 1,
                 cv::LINE_AA);
      }
    }
    ++li;
  }
  const json camera = results.value("settings", json::object()).value("camera", json::object());
  const json impact = camera.value("impact_px", json::array());
  if (impact.size() == 2 && impact[0].is_number() && impact[1].is_number()) {
    const cv::Point c = at(impact[0].get<double>(), impact[1].get<double>());
    cv::drawMarker(out, c, bgr(1), cv::MARKER_CROSS,
                   static_cast<int>(12 * std::max(1.0, scale / 2)), thick + 1, cv::LINE_AA);
    cv::putText(out, "impact", c + cv::Point(8, -8), cv::FONT_HERSHEY_SIMPLEX, 0.6, bgr(1), 1,
                cv::LINE_AA);
  }
  return out;
}

namespace {

struct FigureOut {
  std::string caption;
  std::string png;  // bytes
};

// Renders a figure to PNG for the page and, when asked, writes PNG and SVG copies.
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

// Flattens the settings object into (key path, value) rows.
void flatten(const json& j, const std::string& prefix,
             std::vector<std::pair<std::string, std::string>>& rows) {
  if (j.is_object()) {
    for (auto it = j.begin(); it != j.end(); ++it) {
      flatten(it.value(), prefix.empty() ? it.key() : prefix + "." + it.key(), rows);
    }
    return;
  }
  if (j.is_null()) {
    rows.emplace_back(prefix, "—");
  } else if (j.is_string()) {
    rows.emplace_back(prefix, j.get<std::string>());
  } else {
    rows.emplace_back(prefix, j.dump());
  }
}

const char* kCss =
    R"(body{font-family:system-ui,-apple-system,"Segoe UI",sans-serif;margin:2em auto;
max-width:1100px;color:#222;line-height:1.4}h1{font-size:1.6em}h2{font-size:1.25em;margin-top:1.6em;
border-bottom:1px solid #ccc}table{border-collapse:collapse;margin:0.5em 0;font-size:0.92em}
td,th{padding:3px 10px;border-bottom:1px solid #e4e4e4;text-align:right}th{background:#f3f3f3}
td.l,th.l{text-align:left}tr.bad td{color:#a33}figure{display:inline-block;margin:6px;
vertical-align:top}figure img{max-width:520px;border:1px solid #ddd}figcaption{font-size:0.85em;
color:#555;max-width:520px}.wide img{max-width:800px}.note{color:#666;font-size:0.9em})";

}  // namespace

ReportSummary write_shot_report(const fs::path& dir, const ReportOptions& options) {
  ReportSummary summary;
  const fs::path results_path = dir / "results.json";
  if (!fs::exists(results_path)) throw InputError(results_path.string() + ": not found");
  const json results = read_json(results_path);
  if (!results.is_object() || !results.contains("lines") || !results["lines"].is_array()) {
    throw InputError(results_path.string() + ": no \"lines\" array");
  }
  json diagnostics = json::array();
  if (fs::exists(dir / "diagnostics.json")) {
    diagnostics = read_json(dir / "diagnostics.json");
    if (!diagnostics.is_array()) {
      throw InputError((dir / "diagnostics.json").string() + ": expected an array of windows");
    }
  } else {
    summary.notes.push_back(
        "no diagnostics.json: profiles and spectra need `ejecta analyse --diagnostics` (or "
        "--report)");
  }
  const json settings = results.value("settings", json::object());
  const fs::path fig_dir = dir / "figures";
  if (options.write_figure_files) {
    std::error_code ec;
    fs::create_directories(fig_dir, ec);
    if (ec) throw InputError(fig_dir.string() + ": cannot create (" + ec.message() + ")");
  }

  // Each window with its diagnostics entry (matched by line name and window time).
  std::vector<WindowView> views;
  for (const json& line : results["lines"]) {
    if (!line.is_object()) continue;
    const std::string name = line.value("name", std::string());
    if (!line.contains("windows") || !line["windows"].is_array()) continue;
    // By reference: the views point into `results`.
    for (const json& w : line["windows"]) {
      if (!w.is_object()) continue;
      WindowView v{name, &w, nullptr};
      const double t = number_or_nan(w, "t_ms");
      for (const json& d : diagnostics) {
        if (!d.is_object()) continue;
        if (d.value("line", std::string()) == name &&
            std::abs(number_or_nan(d, "t_ms") - t) < 1e-6) {
          v.diagnostics = &d;
          break;
        }
      }
      views.push_back(v);
    }
  }

  std::vector<FigureOut> top;
  top.push_back(emit(theta_figure(results), "theta_vs_t",
                     "theta_c vs t/tau with the fit's errors "
                     "(ok windows only)",
                     fig_dir, options, summary));

  // The frame overlay: the middle frame of the first window that has diagnostics.
  if (options.frame_overlay) {
    try {
      const json frames = settings.value("frames", json::object());
      const std::string source = frames.value("source", std::string());
      const double first_ms = number_or_nan(frames, "first_ms");
      const double interval = number_or_nan(frames, "interval_ms");
      const int first_index = frames.value("first_index", 0);
      const int stride = std::max(1, frames.value("stride", 1));
      if (source.empty() || !fs::exists(source)) throw InputError("frame source not found");
      auto src = open_frames(source);
      std::size_t index = static_cast<std::size_t>(std::max(0, first_index));
      std::vector<WindowView> at_frame;
      for (const WindowView& v : views) {
        if (!v.diagnostics) continue;
        const std::vector<double> times =
            numbers(v.diagnostics->value("frame_times_ms", json::array()));
        if (times.empty() || !std::isfinite(first_ms) || !(interval > 0.0)) continue;
        const double t = times.front();
        index = static_cast<std::size_t>(
            std::max(0L, first_index + stride * std::lround((t - first_ms) / interval)));
        for (const WindowView& u : views) {
          if (u.diagnostics && std::abs(number_or_nan(*u.window, "t_ms") -
                                        number_or_nan(*v.window, "t_ms")) < 1e-6) {
            at_frame.push_back(u);
          }
        }
        break;
      }
      if (index >= src->info().frames) index = 0;
      const cv::Mat overlay = frame_overlay(src->read(index), results, at_frame);
      FigureOut fig{"frame " + std::to_string(index) + " (" + src->frame_name(index) +
                        "): sampled lines, silhouette edges on the line rows (blue ticks), "
                        "impact point (cross)",
                    encode_png(overlay)};
      if (options.write_figure_files) {
        write_file_atomic(fig_dir / "frame_overlay.png", fig.png);
        summary.figures.push_back(fig_dir / "frame_overlay.png");
      }
      top.push_back(std::move(fig));
    } catch (const std::exception& e) {
      summary.notes.push_back(std::string("no frame overlay: ") + e.what());
    }
  }

  std::vector<std::pair<std::string, std::vector<FigureOut>>> per_line;
  for (const WindowView& v : views) {
    if (!v.diagnostics) continue;
    if (per_line.empty() || per_line.back().first != v.line) per_line.push_back({v.line, {}});
    const double t = number_or_nan(*v.window, "t_ms");
    const std::string stem = window_stem(v.line, t);
    per_line.back().second.push_back(emit(profiles_figure(v), stem + "_profiles",
                                          v.line + ", " + fmt(t, 1) + " ms: profiles (Fig. 3)",
                                          fig_dir, options, summary));
    per_line.back().second.push_back(emit(spectrum_figure(v, settings), stem + "_spectrum",
                                          v.line + ", " + fmt(t, 1) +
                                              " ms: spectrum and fit, "
                                              "status " +
                                              v.window->value("status", std::string()),
                                          fig_dir, options, summary));
  }

  // The page.
  const std::string shot = results.value("shot", std::string());
  const json tool = results.value("tool", json::object());
  std::ostringstream h;
  h << "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>ejecta report: "
    << html_escape(shot) << "</title><style>" << kCss << "</style></head><body>\n";
  h << "<h1>Shot " << html_escape(shot)
    << "</h1>\n<p>tau = " << format_cell(results.value("tau_ms", json()), 1) << " ms &middot; "
    << html_escape(tool.value("name", std::string("ejecta"))) << " "
    << html_escape(tool.value("version", std::string("?"))) << "</p>\n";
  h << "<h2>theta_c per window</h2>\n<table id=\"windows\"><tr><th class=\"l\">line</th><th>t "
       "(ms)</th>"
       "<th>t/tau</th><th>frames</th><th>r (mm)</th><th>lambda_c (mm)</th><th>theta_c (rad)</th>"
       "<th class=\"l\">status</th></tr>\n";
  for (const WindowView& v : views) {
    const json& w = *v.window;
    const std::string status = w.value("status", std::string());
    auto pm = [&](const char* a, const char* b, int p) {
      const std::string x = format_cell(w.value(a, json()), p);
      if (x == "—") return x;
      return x + " ± " + format_cell(w.value(b, json()), p);
    };
    h << "<tr" << (status == "ok" ? "" : " class=\"bad\"") << "><td class=\"l\">"
      << html_escape(v.line) << "</td><td>" << format_cell(w.value("t_ms", json()), 1)
      << "</td><td>" << format_cell(w.value("t_over_tau", json()), 3) << "</td><td>"
      << w.value("frames_used", w.value("frames", 0)) << "/" << w.value("frames", 0) << "</td><td>"
      << format_cell(w.value("r_mm", json()), 1) << "</td><td>"
      << pm("lambda_mm", "lambda_err_mm", 2) << "</td><td>" << pm("theta_rad", "theta_err_rad", 4)
      << "</td><td class=\"l\" title=\"" << html_escape(w.value("message", std::string())) << "\">"
      << html_escape(status) << "</td></tr>\n";
  }
  h << "</table>\n<h2>Figures</h2>\n<div class=\"wide\">";
  for (const FigureOut& f : top) h << img_tag(f);
  h << "</div>\n";
  for (const auto& [line, figs] : per_line) {
    h << "<h2>Line " << html_escape(line) << ": profiles and spectra</h2>\n";
    for (const FigureOut& f : figs) h << img_tag(f);
  }
  if (!summary.notes.empty()) {
    h << "<h2>Notes</h2>\n<ul class=\"note\">";
    for (const std::string& n : summary.notes) h << "<li>" << html_escape(n) << "</li>";
    h << "</ul>\n";
  }
  h << "<h2>Settings</h2>\n<table id=\"settings\">";
  std::vector<std::pair<std::string, std::string>> rows;
  flatten(settings, "", rows);
  for (const auto& [k, v] : rows) {
    h << "<tr><td class=\"l\">" << html_escape(k) << "</td><td class=\"l\">" << html_escape(v)
      << "</td></tr>";
  }
  h << "</table>\n</body></html>\n";
  summary.html = dir / "report.html";
  write_file_atomic(summary.html, h.str());
  return summary;
}

}  // namespace ejecta
