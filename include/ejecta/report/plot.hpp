// Figures: a small plotting layer over PLplot (line plots, error bars, shaded x-bands, legends).
//
// A Figure is plain data (series, bands, labels); render_figure draws it with PLplot and returns
// the encoded bytes (PNG through the pngcairo driver, SVG through PLplot's own svg driver, which
// keeps text as <text> so labels stay searchable). write_figure writes those bytes through a
// temporary file and a rename, so a failed write leaves no file. PLplot is not thread-safe: calls
// are serialised internally.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace ejecta {

enum class PlotFormat { Png, Svg };

// RGB, 0-255.
using Rgb = std::array<std::uint8_t, 3>;

// A colour-blind-safe cycle (Okabe & Ito 2008), for series that do not pick their own colour.
Rgb palette_colour(int i);

struct Series {
  std::string label;  // legend text; empty: not in the legend
  std::vector<double> x, y;
  std::vector<double> y_err;  // empty, or one symmetric error per point (drawn as bars)
  bool line = true;           // join the points
  bool markers = false;       // draw a marker at each point
  double line_width = 1.5;
  bool dashed = false;
  int colour = -1;  // index into palette_colour; -1: the series' position
};

// A shaded vertical band x_lo <= x <= x_hi (e.g. wavenumbers excluded from a fit).
struct XBand {
  double x_lo = 0.0, x_hi = 0.0;
  std::string label;
  Rgb colour{200, 200, 200};
};

struct Figure {
  std::string title, x_label, y_label;  // PLplot text escapes allowed (#gl = lambda, #gh = theta)
  std::vector<Series> series;
  std::vector<XBand> bands;
  // Axis ranges; when lo >= hi the range is taken from the data (with a 5% margin).
  double x_lo = 0.0, x_hi = 0.0, y_lo = 0.0, y_hi = 0.0;
  bool log_x = false, log_y = false;  // logarithmic axes (points <= 0 are skipped)
  bool y_from_zero = false;           // auto y range starts at 0 (when the data is >= 0)
  bool legend = true;
  bool legend_bottom = false;  // legend at the bottom right instead of the top right
  int width_px = 800, height_px = 600;
};

// Draws the figure; returns the encoded file (PNG or SVG). Throws std::runtime_error when PLplot
// cannot produce it. Non-finite points are skipped (they break a line).
std::string render_figure(const Figure& figure, PlotFormat format);

// Renders and writes atomically to `path` (format from the extension: .png or .svg). Throws
// ejecta::InputError naming the path when it cannot be written; nothing is left behind then.
void write_figure(const Figure& figure, const std::filesystem::path& path);

}  // namespace ejecta
