// The shot page: figures from results.json / diagnostics.json (the paper's Figs. 3-5 and a frame
// overlay), one self-contained HTML page.
#include "ejecta/report/report.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

#include <opencv2/imgproc.hpp>

#include <nlohmann/json.hpp>

#include "ejecta/core/atomic_file.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/stages/frames.hpp"
#include "ejecta/stages/png_file.hpp"
#include "page.hpp"

namespace ejecta {

namespace fs = std::filesystem;
using json = nlohmann::json;
using namespace report_page;

namespace {

std::vector<double> numbers(const json& j) {
  std::vector<double> out;
  if (!j.is_array()) return out;
  for (const json& v : j) out.push_back(v.is_number() ? v.get<double>() : std::nan(""));
  return out;
}

std::string png_string(const cv::Mat& img) {
  const std::vector<std::uint8_t> bytes = encode_png(img);
  return std::string(bytes.begin(), bytes.end());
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

// A results.json line that is a ring seen from above (analysis.hpp "Rings").
bool is_ring_line(const json& line) {
  return line.contains("ring_px") && line["ring_px"].is_number();
}

}  // namespace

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
  // Shown relative to the largest P_n (n >= 1): the scale is arbitrary (docs/method.md 5).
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
  // Pixel centres are integer coordinates (docs/method.md 3): centre of pixel x maps to (x + 0.5)
  // s.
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
  make_figure_dir(fig_dir, options);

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
                    png_string(overlay)};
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
  h << notes_html(summary.notes);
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

}  // namespace ejecta
