// Accuracy against time for the analysis' knobs, on rendered shots with a known answer.
#include "ejecta/studies/tradeoffs.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <sstream>

#include "ejecta/analysis/analysis.hpp"
#include "ejecta/analysis/enum_names.hpp"
#include "ejecta/core/config.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/core/stats.hpp"
#include "ejecta/io/io.hpp"
#include "ejecta/render/render.hpp"
#include "ejecta/stages/memory_frames.hpp"

namespace ejecta {
namespace {

// A rendered shot in memory with its truth and the shot.toml the renderer would write.
struct Variant {
  RenderScene scene;
  std::vector<cv::Mat> frames;
  nlohmann::json truth;
  Shot shot;
  double render_ms = 0.0;
};

double now_ms() {
  using namespace std::chrono;
  return duration<double, std::milli>(steady_clock::now().time_since_epoch()).count();
}

Variant render_variant(const RenderScene& scene) {
  Variant v;
  v.scene = scene;
  const double t0 = now_ms();
  for (int i = 0; i < scene.frame_count; ++i) v.frames.push_back(render_frame(scene, i));
  v.render_ms = now_ms() - t0;
  v.truth = scene_truth(scene);
  v.shot = parse_shot(shot_toml_text(scene), scene.scene_path.parent_path() / "shot.toml");
  return v;
}

// Per window: status and theta / truth - 1. In the "exact" pattern mode every frame's truth is the
// scene's theta_c (render.hpp), so windows of any length compare with it directly.
struct Measured {
  std::vector<std::pair<std::string, std::optional<double>>> windows;
  double time_ms = 0.0;
};

Measured measure(const Variant& v, const Shot& shot, int repeats) {
  Measured m;
  std::vector<double> times;
  AnalysisResult result;
  for (int r = 0; r < std::max(1, repeats); ++r) {
    MemoryFrames frames(v.frames, v.scene.name);
    const double t0 = now_ms();
    result = analyse_shot(shot, frames);
    times.push_back(now_ms() - t0);
  }
  m.time_ms = median(times);
  const double truth = v.scene.pattern.theta_c_rad;
  for (const auto& line : result.lines)
    for (const auto& w : line.windows)
      m.windows.emplace_back(w.status, w.theta_rad && truth > 0 ? std::optional<double>(*w.theta_rad / truth - 1.0)
                                                                  : std::nullopt);
  return m;
}

TradeoffRow row_from(const std::string& group, const std::string& setting, bool is_default, const Measured& m) {
  TradeoffRow row;
  row.group = group;
  row.setting = setting;
  row.is_default = is_default;
  row.time_ms = m.time_ms;
  row.windows = static_cast<int>(m.windows.size());
  double sum = 0.0, worst = 0.0;
  for (const auto& [status, deviation] : m.windows) {
    if (status != "ok" || !deviation) continue;
    ++row.ok_windows;
    sum += std::abs(*deviation);
    worst = std::max(worst, std::abs(*deviation));
  }
  if (row.ok_windows > 0) {
    row.mean_abs_error = sum / row.ok_windows;
    row.max_abs_error = worst;
  }
  return row;
}

// The paper's bands scaled to N samples so they cover the same k range (k_n = n / L, L fixed).
void scale_bands(Shot& shot, int samples) {
  const double f = samples / 128.0;
  const int nyquist = samples / 2;
  shot.analysis.fit_band = {std::max(1, static_cast<int>(std::lround(10 * f))), std::min(nyquist - 1, static_cast<int>(std::lround(48 * f)))};
  shot.analysis.noise_band = {std::min(nyquist, static_cast<int>(std::lround(49 * f))), std::min(nyquist, static_cast<int>(std::lround(64 * f)))};
  if (shot.analysis.noise_band.lo <= shot.analysis.fit_band.hi) shot.analysis.fit_band.hi = shot.analysis.noise_band.lo - 1;
}

std::string fmt_pct(const std::optional<double>& v) {
  if (!v) return "-";
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.2f%%", 100.0 * *v);
  return buf;
}

}  // namespace

void mark_pareto(std::vector<TradeoffRow>& rows) {
  for (auto& a : rows) {
    a.pareto = false;
    if (!a.mean_abs_error) continue;
    bool dominated = false;
    for (const auto& b : rows) {
      if (&a == &b || b.group != a.group || !b.mean_abs_error) continue;
      const bool no_worse = b.time_ms <= a.time_ms && *b.mean_abs_error <= *a.mean_abs_error;
      const bool better = b.time_ms < a.time_ms || *b.mean_abs_error < *a.mean_abs_error;
      if (no_worse && better) { dominated = true; break; }
    }
    a.pareto = !dominated;
  }
}

TradeoffReport measure_tradeoffs(const TradeoffOptions& options, const std::function<void(int, int)>& progress) {
  TradeoffReport report;
  const int repeats = options.quick ? 1 : options.repeats;
  RenderScene base = load_render_scene(options.scene);
  if (options.quick) base.frame_count = std::min(base.frame_count, 10);
  RenderScene noisy = options.noisy_scene.empty() ? base : load_render_scene(options.noisy_scene);
  if (options.quick) noisy.frame_count = std::min(noisy.frame_count, 10);
  for (const RenderScene* s : {&base, &noisy})
    if (s->pattern.mode != PatternMode::Exact)
      throw InputError(s->scene_path.string() + ": [pattern] mode: tradeoffs needs \"exact\" (its truth holds for any window)");

  const std::vector<Interpolation> interps =
      options.quick ? std::vector<Interpolation>{Interpolation::Linear, Interpolation::Cubic}
                    : std::vector<Interpolation>{Interpolation::Nearest, Interpolation::Linear,
                                                 Interpolation::Cubic, Interpolation::Lanczos};
  const std::vector<int> samples = options.quick ? std::vector<int>{64, 128} : std::vector<int>{64, 128, 256, 512};
  const std::vector<int> per_window = options.quick ? std::vector<int>{1, 5} : std::vector<int>{1, 3, 5, 10};
  const std::vector<int> supersample = options.quick ? std::vector<int>{1, 3} : std::vector<int>{1, 2, 3, 4};
  const int total = 3 + static_cast<int>(interps.size() + samples.size() + per_window.size() + supersample.size()) + 5 + 1;
  int done = 0;
  auto step = [&] { if (progress) progress(++done, total); };

  const Variant ref = render_variant(base);
  step();
  const Variant ref_noisy = render_variant(noisy);
  step();

  // Interpolation: sampling and resampling together.
  for (auto i : interps) {
    Shot shot = ref.shot;
    shot.analysis.profile = {i, i};
    report.rows.push_back(row_from("interpolation",
                                   std::string(config::name_of(kInterpolationNames, i)),
                                   i == Interpolation::Cubic, measure(ref, shot, repeats)));
    step();
  }
  // Samples per line: the scene's line re-rendered with N samples (exact pattern on its bins).
  for (int n : samples) {
    RenderScene s = base;
    for (auto& l : s.lines) l.samples = n;
    Variant v = n == base.lines.front().samples ? ref : render_variant(s);
    Shot shot = v.shot;
    scale_bands(shot, n);
    report.rows.push_back(row_from("samples", std::to_string(n), n == 128, measure(v, shot, repeats)));
    step();
  }
  // Frames per window, on the noisy scene (averaging only matters with noise).
  for (int f : per_window) {
    Shot shot = ref_noisy.shot;
    shot.analysis.window_ms = f * noisy.interval_ms;
    report.rows.push_back(row_from("frames_per_window", std::to_string(f), f == 5, measure(ref_noisy, shot, repeats)));
    step();
  }
  // Spectral estimator and fit, on the noisy scene.
  {
    Shot shot = ref_noisy.shot;
    report.rows.push_back(row_from("estimator", "periodogram", true, measure(ref_noisy, shot, repeats)));
    shot.analysis.spectrum.taper = Taper::Hann;
    report.rows.push_back(row_from("estimator", "hann", false, measure(ref_noisy, shot, repeats)));
    step();
  }
  for (FitMethod method :
       {FitMethod::Weighted, FitMethod::LeastSquares, FitMethod::Robust, FitMethod::LogLinear}) {
    Shot shot = ref_noisy.shot;
    shot.analysis.fit.method = method;
    report.rows.push_back(row_from("fit", std::string(config::name_of(kFitMethodNames, method)),
                                   method == AnalysisOptions{}.fit.method,
                                   measure(ref_noisy, shot, repeats)));
  }
  step();
  for (double tol : {1e-4, 1e-8, 1e-14}) {
    Shot shot = ref_noisy.shot;
    shot.analysis.fit.function_tolerance = tol;
    char name[32];
    std::snprintf(name, sizeof name, "ftol=%.0e", tol);
    report.rows.push_back(row_from("solver_tolerance", name, tol == GaussianFitOptions{}.function_tolerance, measure(ref_noisy, shot, repeats)));
  }
  step();
  // The renderer's supersampling: how exact the reference itself is; time = rendering.
  for (int ss : supersample) {
    RenderScene s = base;
    s.sensor.supersample = ss;
    Variant v = ss == base.sensor.supersample ? ref : render_variant(s);
    TradeoffRow row = row_from("render_supersample", std::to_string(ss), ss == 3, measure(v, v.shot, 1));
    row.time_ms = v.render_ms;
    row.note = "time: rendering the shot";
    report.rows.push_back(row);
    step();
  }
  mark_pareto(report.rows);

  // Cost growth: analysis time vs frames, and vs samples (from the rows above).
  for (int count : options.quick ? std::vector<int>{5, 10} : std::vector<int>{5, 10, 20, 30}) {
    if (count > ref.scene.frame_count) continue;
    Variant v = ref;
    v.frames.resize(count);
    Measured m = measure(v, v.shot, repeats);
    report.scaling.push_back({"frames", count, m.time_ms, 1e3 * m.time_ms / count});
  }
  for (const auto& r : report.rows)
    if (r.group == "samples") {
      const int n = std::stoi(r.setting);
      report.scaling.push_back({"samples", n, r.time_ms, 1e3 * r.time_ms / (n * ref.scene.frame_count)});
    }
  step();

  // Honest error bars: random patterns (rays fixed in azimuth), one window, many seeds.
  {
    RenderScene s = noisy;
    s.pattern.mode = PatternMode::Random;
    s.frame_count = std::min(s.frame_count, 5);
    std::vector<double> thetas, errs;
    double truth = 0.0;
    const int seeds = options.quick ? 6 : options.seeds;
    for (int seed = 1; seed <= seeds; ++seed) {
      s.pattern.seed = static_cast<std::uint64_t>(seed);
      Variant v = render_variant(s);
      MemoryFrames frames(v.frames, s.name);
      AnalysisResult res = analyse_shot(v.shot, frames);
      const auto& w = res.lines.front().windows.front();
      if (w.status != "ok" || !w.theta_rad || !w.theta_err_rad) continue;
      thetas.push_back(*w.theta_rad);
      errs.push_back(*w.theta_err_rad);
      truth = v.truth["lines"][0]["windows"][0]["theta_rad"].get<double>();
    }
    ErrorBarCheck& e = report.error_bars;
    e.realisations = static_cast<int>(thetas.size());
    e.truth = truth;
    if (thetas.size() >= 2) {
      double mean = 0.0, var = 0.0, err = 0.0;
      for (double t : thetas) mean += t;
      mean /= thetas.size();
      for (double t : thetas) var += (t - mean) * (t - mean);
      for (double x : errs) err += x;
      e.mean_theta = mean;
      e.spread = std::sqrt(var / (thetas.size() - 1));
      e.mean_reported = err / errs.size();
      e.ratio = e.mean_reported > 0.0 ? e.spread / e.mean_reported : 0.0;
    }
  }
  step();
  return report;
}

std::string TradeoffReport::table() const {
  std::ostringstream o;
  char buf[256];
  std::snprintf(buf, sizeof buf, "%-20s %-15s %8s %9s %9s %11s  %s\n", "knob", "setting", "ok/win", "mean|err|",
                "max|err|", "time_ms", "");
  o << buf;
  for (const auto& r : rows) {
    std::snprintf(buf, sizeof buf, "%-20s %-15s %4d/%-3d %9s %9s %11.2f  %s%s%s\n", r.group.c_str(), r.setting.c_str(),
                  r.ok_windows, r.windows, fmt_pct(r.mean_abs_error).c_str(), fmt_pct(r.max_abs_error).c_str(),
                  r.time_ms, r.is_default ? "default " : "", r.pareto ? "pareto " : "", r.note.c_str());
    o << buf;
  }
  o << "\ncost growth (analysis of the in-memory shot):\n";
  for (const auto& s : scaling) {
    std::snprintf(buf, sizeof buf, "  %-8s %5d  %9.2f ms  %8.2f us per %s\n", s.what.c_str(), s.value, s.time_ms,
                  s.per_unit_us, s.what == "frames" ? "frame" : "sample-frame");
    o << buf;
  }
  const auto& e = error_bars;
  std::snprintf(buf, sizeof buf,
                "\nerror bars over %d random-pattern realisations (first window): spread of theta %.5f rad, "
                "mean reported error %.5f rad, ratio %.2f (1 = honest); mean theta %.5f vs truth %.5f\n",
                e.realisations, e.spread, e.mean_reported, e.ratio, e.mean_theta, e.truth);
  o << buf;
  return o.str();
}

std::string TradeoffReport::csv() const {
  std::ostringstream o;
  o << "group,setting,default,pareto,ok_windows,windows,mean_abs_error,max_abs_error,time_ms,note\n";
  for (const auto& r : rows) {
    o << r.group << ',' << r.setting << ',' << (r.is_default ? 1 : 0) << ',' << (r.pareto ? 1 : 0) << ','
      << r.ok_windows << ',' << r.windows << ',';
    if (r.mean_abs_error) o << *r.mean_abs_error;
    o << ',';
    if (r.max_abs_error) o << *r.max_abs_error;
    o << ',' << r.time_ms << ',' << r.note << '\n';
  }
  for (const auto& s : scaling) o << "scaling_" << s.what << ',' << s.value << ",0,0,,,,," << s.time_ms << ",\n";
  o << "error_bars,realisations=" << error_bars.realisations << ",0,0,,,," << error_bars.ratio << ",,spread/mean_reported\n";
  return o.str();
}

}  // namespace ejecta
