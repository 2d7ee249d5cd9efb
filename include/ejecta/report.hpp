// Figures of an analysed shot (the paper's Figs. 3-5) and its one-page HTML report.
//
// Everything here reads what the analysis wrote (results.json, and diagnostics.json when the
// analysis kept them), so `ejecta report DIR` and `ejecta analyse --report` share one path. The
// frame overlay reads one frame from the source recorded in results.json's settings.
//
// The report is ONE self-contained file: figures are embedded as base64 PNG data URIs, the CSS
// is inline, there are no external links. SVG copies of every figure go to DIR/figures/.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "ejecta/plot.hpp"
#include "ejecta/tradeoffs.hpp"

namespace ejecta {

// One (line, window) of results.json with its diagnostics.json entry, when there is one.
struct WindowView {
  std::string line;
  const nlohmann::json* window = nullptr;       // results.json lines[i].windows[j]
  const nlohmann::json* diagnostics = nullptr;  // diagnostics.json entry, or null
};

// Fig. 5: theta_c vs t/tau with error bars, one series per line ("ok" windows only).
Figure theta_figure(const nlohmann::json& results);

// Fig. 5 for several shots: one series per (shot, line).
Figure theta_figure_shots(const std::vector<nlohmann::json>& results);

// Fig. 7 (particles): theta_c with its error and <v_a>/<v_r> vs t/tau from a curtain.json
// (`ejecta simulate` / `ejecta particles`); entries without t_over_tau are placed at t_ms and the
// axis says so. Entries whose status is not "ok" are left out.
Figure curtain_figure(const nlohmann::json& curtain);

// The accuracy/time trade-off (`ejecta tradeoffs`): mean |theta / truth - 1| vs analysis time,
// log-log, one colour per knob group, each group's Pareto front joined. Rows without an error
// are left out.
Figure tradeoff_figure(const std::vector<TradeoffRow>& rows);

// Fig. 3: the window's resampled profiles along the arc, each divided by its mean and offset.
Figure profiles_figure(const WindowView& view);

// Fig. 4: the window's averaged, noise-subtracted spectrum with the bands excluded from the fit
// shaded (n < fit_band.lo and the noise band) and the Gaussian fit A exp(-B k^2) drawn, lambda_c
// in the legend. `settings` is results.json's "settings" (for the bands).
Figure spectrum_figure(const WindowView& view, const nlohmann::json& settings);

// The frame (grey, scaled to 8 bits, BGR) with each line, the silhouette edges found on its row
// (when the diagnostics hold them) and the impact point drawn on it. Upscaled so that the
// shorter side is at least min_side_px.
cv::Mat frame_overlay(const cv::Mat& frame, const nlohmann::json& results,
                      const std::vector<WindowView>& windows_at_frame, int min_side_px = 480);

// Numbers as the report's table shows them: fixed `precision` decimals, "—" for null or a
// non-number (never "nan").
std::string format_cell(const nlohmann::json& value, int precision);

std::string base64_encode(const std::string& bytes);
std::string html_escape(const std::string& text);

struct ReportOptions {
  bool write_figure_files = true;  // DIR/figures/*.png and *.svg besides the page
  bool frame_overlay = true;       // read a frame from the source for the overlay figure
};

struct ReportSummary {
  std::filesystem::path html;
  std::vector<std::filesystem::path> figures;  // files written under DIR/figures
  std::vector<std::string> notes;              // what was left out and why
};

// Reads DIR/results.json (and DIR/diagnostics.json when present) and writes DIR/report.html.
// Throws InputError naming the file when results.json is missing or malformed.
ReportSummary write_shot_report(const std::filesystem::path& dir,
                                const ReportOptions& options = {});

}  // namespace ejecta
