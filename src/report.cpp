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

#include "ejecta/batch.hpp"
#include "ejecta/error.hpp"
#include "ejecta/frames.hpp"
#include "ejecta/io.hpp"
#include "ejecta/particles.hpp"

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

namespace {
// A results.json line that is a ring seen from above (analysis.hpp "Rings").
bool is_ring_line(const json& line) {
  return line.contains("ring_px") && line["ring_px"].is_number();
}
}  // namespace

bool WindowView::ring() const { return line_json && is_ring_line(*line_json); }

Figure profiles_figure(const WindowView& view) {
  Figure f;
  const double t_ms = number_or_nan(*view.window, "t_ms");
  f.title = std::string(view.ring() ? "Profiles around the ring: " : "Profiles along the arc: ") +
            view.line + ", window at " + fmt(t_ms, 1) + " ms";
  f.x_label = view.ring() ? "azimuth #gf (rad)" : "arc length s (mm)";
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
  const bool ring = view.ring();  // k in rad^-1, B in rad^2, the ring's own bands
  f.x_label = ring ? "k (rad#u-1#d)" : "k (mm#u-1#d)";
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
  // [lo, hi] of `key` in `from`, when it holds one.
  auto read_band = [](const json& from, const char* key, int& lo, int& hi) {
    if (!from.contains(key) || from[key].size() != 2) return;
    lo = from[key][0].get<int>();
    hi = from[key][1].get<int>();
  };
  const json& bands = ring ? *view.line_json : settings;
  read_band(bands, "fit_band", fit_lo, fit_hi);
  read_band(bands, "noise_band", noise_lo, noise_hi);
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

  const double A = number_or_nan(w, "A") / unit, B = number_or_nan(w, ring ? "B_rad2" : "B_mm2");
  if (std::isfinite(A) && std::isfinite(B) && !k.empty()) {
    Series fit;
    fit.label = ring ? "Gaussian fit, #gh#dc#u = " + fmt(number_or_nan(w, "theta_rad"), 4) +
                           " #(2233) " + fmt(number_or_nan(w, "theta_err_rad"), 4) + " rad"
                     : "Gaussian fit, #gl#dc#u = " + fmt(number_or_nan(w, "lambda_mm"), 2) +
                           " #(2233) " + fmt(number_or_nan(w, "lambda_err_mm"), 2) + " mm";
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
    const json centre = line.value("center_px", json::array());
    if (is_ring_line(line) && centre.size() == 2 && centre[0].is_number() &&
        centre[1].is_number()) {
      // A ring seen from above: its circle, and its band of rings' edges thin; only the rings
      // that see this frame (a ring per snapshot, during_ms).
      const std::string name = line.value("name", std::string());
      const bool sees = std::any_of(windows_at_frame.begin(), windows_at_frame.end(),
                                    [&](const WindowView& v) { return v.line == name; });
      if (!sees && !windows_at_frame.empty()) {
        ++li;
        continue;
      }
      const cv::Scalar colour = bgr(li == 0 ? 4 : li + 1);
      const double r = line["ring_px"].get<double>(), half = (line.value("band_px", 1) - 1) / 2.0;
      const cv::Point c = at(centre[0].get<double>(), centre[1].get<double>());
      cv::circle(out, c, static_cast<int>(std::lround(r * scale)), colour, thick, cv::LINE_AA);
      if (half > 0.0)
        for (const double edge : {r - half, r + half})
          cv::circle(out, c, static_cast<int>(std::lround(edge * scale)), colour, 1, cv::LINE_AA);
      cv::putText(out, line.value("name", std::string()),
                  c + cv::Point(static_cast<int>(std::lround((r + half) * scale * 0.72)) + 4,
                                -static_cast<int>(std::lround((r + half) * scale * 0.72))),
                  cv::FONT_HERSHEY_SIMPLEX, 0.5, colour, 1, cv::LINE_AA);
      ++li;
      continue;
    }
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

// Flattens an object into (key path, value) rows.
void flatten(const json& j, const std::string& prefix,
             std::vector<std::pair<std::string, std::string>>& rows, bool compact = false) {
  if (j.is_object()) {
    for (auto it = j.begin(); it != j.end(); ++it) {
      flatten(it.value(), prefix.empty() ? it.key() : prefix + "." + it.key(), rows, compact);
    }
    return;
  }
  rows.emplace_back(prefix, value_text(j, compact));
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

std::string page_head(const std::string& title) {
  return "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>" +
         html_escape(title) + "</title><style>" + kCss + "</style></head><body>\n";
}

std::string page_tail() {
  return std::string(kImageCheckScript) + "\n</body></html>\n";
}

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
  remove_stale_temporaries(dir);  // what a report killed mid-write left
  remove_stale_temporaries(fig_dir);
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
      WindowView v{name, &w, nullptr, &line};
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
  h << page_head("ejecta report: " + shot);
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
  h << "</table>\n" << page_tail();
  summary.html = dir / "report.html";
  write_file_atomic(summary.html, h.str());
  return summary;
}

// ---------------------------------------------------------------------------------------------
// Shared pieces of the batch, simulation and trade-off pages

namespace {

json optional_json(const std::optional<double>& v) {
  return v && std::isfinite(*v) ? json(*v) : json(nullptr);
}

std::string cell(const std::optional<double>& v, int precision) {
  return format_cell(optional_json(v), precision);
}

// "a ± b", or "—" when a is missing; "a" alone when b is.
std::string plus_minus(const json& a, const json& b, int precision) {
  const std::string x = format_cell(a, precision);
  if (x == "—") return x;
  const std::string e = format_cell(b, precision);
  return e == "—" ? x : x + " ± " + e;
}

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

// The folder's own name ("out" for "out/", "." or a path ending in "/").
std::string folder_name(const fs::path& dir) {
  fs::path p = fs::absolute(dir).lexically_normal();
  if (p.filename().empty()) p = p.parent_path();
  return p.filename().string();
}

// A name usable as one folder below DIR (batch shot names are; never "..", never a path).
bool plain_folder_name(const std::string& name) {
  return !name.empty() && name != "." && name != ".." && name.find('/') == std::string::npos &&
         name.find('\\') == std::string::npos;
}

void make_figure_dir(const fs::path& fig_dir, const ReportOptions& options) {
  if (!options.write_figure_files) return;
  std::error_code ec;
  fs::create_directories(fig_dir, ec);
  if (ec) throw InputError(fig_dir.string() + ": cannot create (" + ec.message() + ")");
}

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

std::string notes_html(const std::vector<std::string>& notes) {
  if (notes.empty()) return {};
  std::ostringstream h;
  h << "<h2>Notes</h2>\n<ul class=\"note\">";
  for (const std::string& n : notes) h << "<li>" << html_escape(n) << "</li>";
  h << "</ul>\n";
  return h.str();
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// The batch page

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

// ---------------------------------------------------------------------------------------------
// The simulation page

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

ReportSummary write_report(const fs::path& dir, const BatchReportOptions& options) {
  if (fs::exists(dir / "results.json")) return write_shot_report(dir, options.shot);
  if (fs::exists(dir / "summary.json")) return write_batch_report(dir, options);
  if (fs::exists(dir / "curtain.json")) return write_simulation_report(dir, options.shot);
  throw InputError(dir.string() +
                   ": no results.json (analyse), summary.json (batch) or curtain.json "
                   "(simulate, particles) to report on");
}

// ---------------------------------------------------------------------------------------------
// The trade-off page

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
