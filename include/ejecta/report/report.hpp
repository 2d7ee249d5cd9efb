// Figures of an analysed shot (the paper's Figs. 3-5), of a batch, of a particle simulation
// (Fig. 7) and of the trade-off study, and their one-page HTML reports.
//
// Everything here reads what the tools wrote (results.json and diagnostics.json of `analyse`;
// summary.json of `batch`; curtain.json and the snapshot dumps of `simulate` / `particles`), so
// `ejecta report DIR` and the `--report` flags share one path. The shot page's frame overlay
// reads one frame from the source recorded in results.json's settings; the simulation page
// re-reads the snapshots named in curtain.json and analyses them again with analyse_particles
// (the same code as the run) for the per-snapshot distribution and spectrum.
//
// Every page is ONE self-contained file: figures are embedded as base64 PNG data URIs, the CSS
// and a small script are inline, there are no external links (the batch page links only to its
// shots' own pages, relative). SVG copies of every figure go to DIR/figures/. The script sets
// document.title to "... [images N, broken M]" once the page has loaded (M: images whose
// naturalWidth is 0), so a headless browser can tell whether any picture failed.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "ejecta/core/text.hpp"  // base64_encode
#include "ejecta/report/plot.hpp"
#include "ejecta/studies/tradeoffs.hpp"

namespace ejecta {

// One (line, window) of results.json with its diagnostics.json entry, when there is one.
struct WindowView {
  std::string line;
  const nlohmann::json* window = nullptr;       // results.json lines[i].windows[j]
  const nlohmann::json* diagnostics = nullptr;  // diagnostics.json entry, or null
  const nlohmann::json* line_json = nullptr;    // results.json lines[i] (a ring's own bands)
  bool ring() const;                            // a ring seen from above: azimuth in rad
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
// in the legend. `settings` is results.json's "settings" (for the bands; a ring's own bands, k in
// rad^-1 and B in rad^2 when view.line_json is a ring's).
Figure spectrum_figure(const WindowView& view, const nlohmann::json& settings);

// The frame (grey, scaled to 8 bits, BGR) with each line, the silhouette edges found on its row
// (when the diagnostics hold them) and the impact point drawn on it; a ring (seen from above) as
// its circle and its band's edges, only when it sees the frame (one of windows_at_frame's lines).
// Upscaled so that the shorter side is at least min_side_px.
cv::Mat frame_overlay(const cv::Mat& frame, const nlohmann::json& results,
                      const std::vector<WindowView>& windows_at_frame, int min_side_px = 480);

// Numbers as the report's table shows them: fixed `precision` decimals, "—" for null or a
// non-number (never "nan").
std::string format_cell(const nlohmann::json& value, int precision);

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

struct BatchReportOptions {
  ReportOptions shot;              // for the shots' own pages
  bool write_shot_reports = true;  // write DIR/<shot>/report.html (else link those present)
};

// The batch page: reads DIR/summary.json (`ejecta batch`: rows, shots, failures, the t/tau
// range) and each DIR/<shot>/results.json present, writes DIR/report.html with the summary
// table, theta_c vs t/tau of every shot in one plot (theta_figure_shots), the shots with links to
// their pages and the failures. Shots whose folder is absent (a merged batch keeps them in the
// shard folders) are listed without a link. Throws InputError naming the file when summary.json
// is missing or malformed; a shot's unreadable results.json is a note, not an error.
ReportSummary write_batch_report(const std::filesystem::path& dir,
                                 const BatchReportOptions& options = {});

// Fig. 7's companions for one snapshot (from analyse_particles' counts, k and power):
// grains per azimuthal box vs phi (deg) ...
Figure azimuth_figure(const nlohmann::json& entry, const std::vector<int>& counts);
// ... and P_n vs k_n (n >= 1) with the fitted band shaded, the Poisson floor (dashed) and the
// fit A exp(-B k^2) drawn (theta_c in the legend). `fit_band` = {lo, hi} harmonics; A and B from
// `entry` (curtain.json's time entry, or the recomputation).
Figure particle_spectrum_figure(const nlohmann::json& entry, const std::vector<double>& k,
                                const std::vector<double>& power, int fit_lo, int fit_hi,
                                double poisson_floor);

// The simulation page: reads DIR/curtain.json (`ejecta simulate` or `ejecta particles`), writes
// DIR/report.html with Fig. 7 (curtain_figure), the table of times, per snapshot the azimuthal
// distribution and its spectrum with the fit (the snapshot re-read and re-analysed: entries name
// it by "snapshot", a file in DIR, or "source", a path as given to `ejecta particles`, tried as
// it is, then relative to DIR), and the run's time-step, performance and diagnostics tables and
// warnings when curtain.json has them. A snapshot that cannot be read, or whose re-analysis gives
// another theta_c than curtain.json's, is a note on the page. Throws InputError naming
// curtain.json when it is missing or malformed.
ReportSummary write_simulation_report(const std::filesystem::path& dir,
                                      const ReportOptions& options = {});

// `ejecta report DIR`: the shot page when DIR holds results.json, else the batch page
// (summary.json), else the simulation page (curtain.json); InputError naming DIR otherwise.
ReportSummary write_report(const std::filesystem::path& dir,
                           const BatchReportOptions& options = {});

// `ejecta tradeoffs --out DIR`: DIR/pareto.png and DIR/pareto.svg (tradeoff_figure) and
// DIR/tradeoffs.html (the figure and the table of rows). Returns the files written.
std::vector<std::filesystem::path> write_tradeoff_report(const TradeoffReport& report,
                                                         const std::filesystem::path& dir);

}  // namespace ejecta
