// PLplot behind ejecta::Figure: one plstream per figure, drawn to a private temporary file that
// is read back (PLplot drivers only write to files), then written atomically where asked.
#include "ejecta/report/plot.hpp"

#include <plplot/plstream.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <fstream>
#include <limits>
#include <mutex>
#include <sstream>
#include <stdexcept>

#include "ejecta/core/atomic_file.hpp"
#include "ejecta/core/error.hpp"

namespace ejecta {

namespace fs = std::filesystem;

namespace {

// cmap0 slots: 0 background, 1..8 the palette, 9 axes and text, 10.. bands (one each).
constexpr int kPaletteSlots = 8;
constexpr int kInk = 9;
constexpr int kFirstBand = 10;
constexpr int kMaxBands = 6;

std::mutex& plplot_mutex() {
  static std::mutex m;
  return m;
}

struct Range {
  double lo = std::numeric_limits<double>::infinity();
  double hi = -std::numeric_limits<double>::infinity();
  void add(double v) {
    if (!std::isfinite(v)) return;
    lo = std::min(lo, v);
    hi = std::max(hi, v);
  }
  bool valid() const { return lo <= hi; }
};

// A padded range around the data; a flat or empty range becomes a unit-wide one.
void auto_range(const Range& r, double margin, double& lo, double& hi) {
  if (!r.valid()) {
    lo = 0.0;
    hi = 1.0;
    return;
  }
  double span = r.hi - r.lo;
  if (!(span > 0.0)) span = std::max(std::abs(r.hi), 1.0);
  lo = r.lo - margin * span;
  hi = r.hi + margin * span;
}

std::string read_whole(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

fs::path private_temp_path(PlotFormat format) {
  static std::atomic<unsigned> counter{0};
  return fs::temp_directory_path() /
         ("ejecta-plot-" + std::to_string(::getpid()) + "-" + std::to_string(counter++) +
          (format == PlotFormat::Png ? ".png" : ".svg"));
}

// Log axes: PLplot draws log10 of the data with "l" in the box options.
Figure to_log_axes(const Figure& in) {
  if (!in.log_x && !in.log_y) return in;
  Figure f = in;
  auto lg = [](double v) { return v > 0.0 ? std::log10(v) : std::nan(""); };
  for (Series& s : f.series) {
    for (std::size_t i = 0; i < s.x.size() && i < s.y.size(); ++i) {
      if (f.log_x) s.x[i] = lg(s.x[i]);
      if (f.log_y) {
        const double y = s.y[i];
        s.y[i] = lg(y);
        // An asymmetric bar cannot be kept: the larger side, so none is understated.
        if (i < s.y_err.size()) s.y_err[i] = std::max(lg(y + s.y_err[i]) - s.y[i], 0.0);
      }
    }
  }
  if (f.log_x) {
    for (XBand& b : f.bands) {
      b.x_lo = lg(b.x_lo);
      b.x_hi = lg(b.x_hi);
    }
    if (f.x_lo < f.x_hi) f.x_lo = lg(f.x_lo), f.x_hi = lg(f.x_hi);
  }
  if (f.log_y && f.y_lo < f.y_hi) f.y_lo = lg(f.y_lo), f.y_hi = lg(f.y_hi);
  f.y_from_zero = f.y_from_zero && !f.log_y;
  return f;
}

void draw(plstream& pls, const Figure& figure) {
  const Figure f = to_log_axes(figure);
  // Axis ranges: from the data where not given.
  Range xr, yr;
  for (const Series& s : f.series) {
    for (std::size_t i = 0; i < s.x.size() && i < s.y.size(); ++i) {
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) continue;
      xr.add(s.x[i]);
      const double e = i < s.y_err.size() && std::isfinite(s.y_err[i]) ? s.y_err[i] : 0.0;
      yr.add(s.y[i] - e);
      yr.add(s.y[i] + e);
    }
  }
  double x_lo = f.x_lo, x_hi = f.x_hi, y_lo = f.y_lo, y_hi = f.y_hi;
  if (!(x_lo < x_hi)) auto_range(xr, 0.03, x_lo, x_hi);
  if (!(y_lo < y_hi)) {
    if (f.y_from_zero && yr.valid() && yr.lo >= 0.0) yr.lo = 0.0;
    auto_range(yr, 0.06, y_lo, y_hi);
    if (f.y_from_zero && yr.valid() && yr.lo >= 0.0) y_lo = 0.0;
  }

  pls.adv(0);
  pls.vpor(0.13, 0.96, 0.12, 0.91);
  pls.wind(x_lo, x_hi, y_lo, y_hi);

  // Bands under everything else, clipped to the window.
  const int nbands = std::min<int>(static_cast<int>(f.bands.size()), kMaxBands);
  for (int b = 0; b < nbands; ++b) {
    const XBand& band = f.bands[b];
    const double a = std::clamp(std::min(band.x_lo, band.x_hi), x_lo, x_hi);
    const double z = std::clamp(std::max(band.x_lo, band.x_hi), x_lo, x_hi);
    if (!(z > a)) continue;
    PLFLT bx[4] = {a, z, z, a};
    PLFLT by[4] = {y_lo, y_lo, y_hi, y_hi};
    pls.col0(kFirstBand + b);
    pls.fill(4, bx, by);
  }

  pls.col0(kInk);
  pls.width(1.0);
  pls.lsty(1);
  // Plain tick labels ("0.06", not "6" with a "(x10^-2)" tucked in a corner).
  pls.sxax(6, 0);
  pls.syax(6, 0);
  pls.box(f.log_x ? "bcnstl" : "bcnst", 0.0, 0, f.log_y ? "bcnstvl" : "bcnstv", 0.0, 0);
  pls.mtex("b", 3.2, 0.5, 0.5, f.x_label.c_str());
  pls.mtex("l", 4.6, 0.5, 0.5, f.y_label.c_str());
  if (!f.title.empty()) pls.mtex("t", 1.6, 0.5, 0.5, f.title.c_str());

  for (std::size_t si = 0; si < f.series.size(); ++si) {
    const Series& s = f.series[si];
    const int slot = 1 + (s.colour >= 0 ? s.colour : static_cast<int>(si)) % kPaletteSlots;
    pls.col0(slot);
    pls.width(s.line_width);
    pls.lsty(s.dashed ? 2 : 1);
    const std::size_t n = std::min(s.x.size(), s.y.size());
    if (s.line) {
      // Finite runs only: a NaN breaks the line instead of reaching PLplot.
      std::vector<PLFLT> xs, ys;
      auto flush = [&] {
        if (xs.size() >= 2) pls.line(static_cast<PLINT>(xs.size()), xs.data(), ys.data());
        xs.clear();
        ys.clear();
      };
      for (std::size_t i = 0; i < n; ++i) {
        if (std::isfinite(s.x[i]) && std::isfinite(s.y[i])) {
          xs.push_back(s.x[i]);
          ys.push_back(s.y[i]);
        } else {
          flush();
        }
      }
      flush();
    }
    pls.lsty(1);
    std::vector<PLFLT> ex, elo, ehi, mx, my;
    for (std::size_t i = 0; i < n; ++i) {
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) continue;
      mx.push_back(s.x[i]);
      my.push_back(s.y[i]);
      if (i < s.y_err.size() && std::isfinite(s.y_err[i]) && s.y_err[i] > 0.0) {
        ex.push_back(s.x[i]);
        elo.push_back(s.y[i] - s.y_err[i]);
        ehi.push_back(s.y[i] + s.y_err[i]);
      }
    }
    if (!ex.empty()) {
      pls.width(1.2);
      pls.erry(static_cast<PLINT>(ex.size()), ex.data(), elo.data(), ehi.data());
    }
    if (s.markers && !mx.empty()) {
      pls.ssym(0.0, 0.65);
      pls.string(static_cast<PLINT>(mx.size()), mx.data(), my.data(), "#(840)");
    }
  }

  if (!f.legend) return;
  // Legend: labelled series (line and/or marker) and labelled bands (colour boxes).
  std::vector<PLINT> opts, text_colours, box_colours, box_patterns, line_colours, line_styles,
      symbol_colours, symbol_numbers;
  std::vector<PLFLT> box_scales, box_widths, line_widths, symbol_scales;
  std::vector<std::string> texts;
  std::vector<const char*> text_ptrs, symbols;
  for (std::size_t si = 0; si < f.series.size(); ++si) {
    const Series& s = f.series[si];
    if (s.label.empty()) continue;
    const int slot = 1 + (s.colour >= 0 ? s.colour : static_cast<int>(si)) % kPaletteSlots;
    PLINT o = 0;
    if (s.line) o |= PL_LEGEND_LINE;
    if (s.markers || !s.line) o |= PL_LEGEND_SYMBOL;
    opts.push_back(o);
    texts.push_back(s.label);
    text_colours.push_back(kInk);
    box_colours.push_back(0);
    box_patterns.push_back(0);
    box_scales.push_back(0.0);
    box_widths.push_back(0.0);
    line_colours.push_back(slot);
    line_styles.push_back(s.dashed ? 2 : 1);
    line_widths.push_back(s.line_width);
    symbol_colours.push_back(slot);
    symbol_scales.push_back(0.8);
    symbol_numbers.push_back(1);
    symbols.push_back("#(840)");
  }
  for (int b = 0; b < nbands; ++b) {
    if (f.bands[b].label.empty()) continue;
    opts.push_back(PL_LEGEND_COLOR_BOX);
    texts.push_back(f.bands[b].label);
    text_colours.push_back(kInk);
    box_colours.push_back(kFirstBand + b);
    box_patterns.push_back(0);
    box_scales.push_back(0.7);
    box_widths.push_back(1.0);
    line_colours.push_back(kInk);
    line_styles.push_back(1);
    line_widths.push_back(1.0);
    symbol_colours.push_back(kInk);
    symbol_scales.push_back(1.0);
    symbol_numbers.push_back(0);
    symbols.push_back("");
  }
  if (opts.empty()) return;
  for (const std::string& t : texts) text_ptrs.push_back(t.c_str());
  PLFLT legend_w = 0.0, legend_h = 0.0;
  pls.width(1.0);
  pls.legend(&legend_w, &legend_h, PL_LEGEND_BACKGROUND | PL_LEGEND_BOUNDING_BOX,
             (f.legend_bottom ? PL_POSITION_BOTTOM : PL_POSITION_TOP) | PL_POSITION_RIGHT |
                 PL_POSITION_INSIDE,
             0.02, 0.03, 0.07, 0, kInk, 1, 0, 0, static_cast<PLINT>(opts.size()), opts.data(), 0.8,
             0.85, 1.6, 0.0, text_colours.data(), text_ptrs.data(), box_colours.data(),
             box_patterns.data(), box_scales.data(), box_widths.data(), line_colours.data(),
             line_styles.data(), line_widths.data(), symbol_colours.data(), symbol_scales.data(),
             symbol_numbers.data(), symbols.data());
}

}  // namespace

Rgb palette_colour(int i) {
  static constexpr Rgb kOkabeIto[kPaletteSlots] = {{0, 114, 178},   {213, 94, 0},  {0, 158, 115},
                                                   {204, 121, 167}, {230, 159, 0}, {86, 180, 233},
                                                   {0, 0, 0},       {240, 228, 66}};
  return kOkabeIto[((i % kPaletteSlots) + kPaletteSlots) % kPaletteSlots];
}

std::string render_figure(const Figure& figure, PlotFormat format) {
  if (figure.width_px < 16 || figure.height_px < 16 || figure.width_px > 8000 ||
      figure.height_px > 8000) {
    throw std::runtime_error("figure size out of range");
  }
  const fs::path temp = private_temp_path(format);
  {
    std::lock_guard<std::mutex> lock(plplot_mutex());
    plstream pls;
    pls.sdev(format == PlotFormat::Png ? "pngcairo" : "svg");
    pls.sfnam(temp.c_str());
    pls.spage(0.0, 0.0, figure.width_px, figure.height_px, 0, 0);
    pls.scmap0n(kFirstBand + kMaxBands);
    pls.scol0(0, 255, 255, 255);
    for (int i = 0; i < kPaletteSlots; ++i) {
      const Rgb c = palette_colour(i);
      pls.scol0(1 + i, c[0], c[1], c[2]);
    }
    pls.scol0(kInk, 0, 0, 0);
    for (int b = 0; b < kMaxBands; ++b) {
      const Rgb c =
          b < static_cast<int>(figure.bands.size()) ? figure.bands[b].colour : Rgb{200, 200, 200};
      pls.scol0(kFirstBand + b, c[0], c[1], c[2]);
    }
    pls.setopt("quiet", "");  // no "PLplot" chatter on stdout
    pls.init();
    pls.schr(0.0, 1.15);
    draw(pls, figure);
  }  // ~plstream ends the stream and closes the file
  std::error_code ec;
  std::string bytes = read_whole(temp);
  fs::remove(temp, ec);
  if (bytes.empty()) throw std::runtime_error("PLplot wrote no figure");
  return bytes;
}

void write_figure(const Figure& figure, const fs::path& path) {
  const std::string ext = path.extension().string();
  PlotFormat format;
  if (ext == ".png") {
    format = PlotFormat::Png;
  } else if (ext == ".svg") {
    format = PlotFormat::Svg;
  } else {
    throw InputError(path.string() + ": figure format must be .png or .svg");
  }
  std::string bytes;
  try {
    bytes = render_figure(figure, format);
  } catch (const std::runtime_error& e) {
    throw InputError(path.string() + ": cannot draw the figure (" + e.what() + ")");
  }
  write_file_atomic(path, bytes);
}

}  // namespace ejecta
