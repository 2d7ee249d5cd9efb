// The `ejecta._ejecta` extension: the library's entry points for Python, thin. The pure-Python
// layer (python/ejecta/__init__.py) gives them their final form (result objects, slicing).
//
// Every long call releases the GIL; its progress hook takes the GIL back to call the caller's
// progress function and PyErr_CheckSignals, so that Ctrl-C stops it (a KeyboardInterrupt raised
// through the library, which leaves nothing half-written, as for any exception). InputError
// becomes ejecta.InputError, a ValueError with the CLI's one-line message.
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <pybind11/functional.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>
#include <pybind11/stl/filesystem.h>

#include "array_frames.hpp"
#include "convert.hpp"
#include "ejecta/analysis/analysis.hpp"
#include "ejecta/analysis/particles.hpp"
#include "ejecta/analysis/simulation.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/dem/scene.hpp"
#include "ejecta/io/io.hpp"
#include "ejecta/render/particle_render.hpp"
#include "ejecta/render/render.hpp"
#include "ejecta/stages/frames.hpp"
#include "ejecta/stages/source_info.hpp"

namespace py = pybind11;
namespace fs = std::filesystem;

namespace ejecta::python {
namespace {

// Takes the GIL, raises a pending signal (Ctrl-C) as its Python exception, then calls `progress`
// (when not None) with the arguments.
template <typename... Args>
void report_progress(const py::object& progress, Args&&... args) {
  py::gil_scoped_acquire gil;
  if (PyErr_CheckSignals() != 0) throw py::error_already_set();
  if (!progress.is_none()) progress(std::forward<Args>(args)...);
}

ProgressCallback frame_progress(const py::object& progress) {
  return
      [progress](std::size_t done, std::size_t total) { report_progress(progress, done, total); };
}

void warn_all(const std::vector<std::string>& warnings) {
  for (const std::string& w : warnings)
    PyErr_WarnEx(PyExc_UserWarning, w.c_str(), 2) == 0 ? void() : throw py::error_already_set();
}

py::array vector_array(const std::vector<double>& v) {
  return py::array_t<double>(static_cast<py::ssize_t>(v.size()), v.data());
}

py::array rows_array(const std::vector<std::vector<double>>& rows) {
  const std::size_t cols = rows.empty() ? 0 : rows.front().size();
  py::array_t<double> out({static_cast<py::ssize_t>(rows.size()), static_cast<py::ssize_t>(cols)});
  auto view = out.mutable_unchecked<2>();
  for (std::size_t r = 0; r < rows.size(); ++r)
    for (std::size_t c = 0; c < cols && c < rows[r].size(); ++c) view(r, c) = rows[r][c];
  return out;
}

// Per line, per window: the profiles and the noise-subtracted spectrum (None where a window kept
// none).
py::list diagnostics_list(const AnalysisResult& result) {
  py::list lines;
  for (const LineResult& line : result.lines) {
    py::list windows;
    for (const WindowResult& w : line.windows) {
      if (!w.diagnostics) {
        windows.append(py::none());
        continue;
      }
      const WindowDiagnostics& d = *w.diagnostics;
      py::dict out;
      out["profiles"] = rows_array(d.profiles);
      out["frame_times_ms"] = vector_array(d.frame_times_ms);
      out["ds_mm"] = d.ds_mm;
      out["k"] = vector_array(d.spectrum.k);
      out["power"] = vector_array(d.spectrum.power);
      out["noise_level"] = d.spectrum.noise_level;
      out["noise_sigma"] = d.spectrum.noise_sigma;
      out["period"] = d.spectrum.period;
      out["silhouette_left_px"] = vector_array(d.silhouette_left_px);
      out["silhouette_right_px"] = vector_array(d.silhouette_right_px);
      windows.append(out);
    }
    lines.append(windows);
  }
  return lines;
}

// What both analyses return: results.json's fields, the per-window diagnostics, the CLI's table.
py::tuple analysis_output(const AnalysisResult& result, const Shot& shot,
                          const Provenance* provenance) {
  const nlohmann::json json = results_to_json(result, shot, provenance);
  return py::make_tuple(json_to_python(json), diagnostics_list(result), results_table(result));
}

py::tuple analyse(const fs::path& shot_toml, bool diagnostics, const py::object& progress,
                  int threads) {
  std::vector<std::string> warnings;
  Shot shot;
  std::unique_ptr<FrameSource> frames;
  Provenance provenance;
  AnalysisResult result;
  {
    py::gil_scoped_release release;
    shot = load_shot(shot_toml, &warnings);
  }
  warn_all(warnings);
  shot.analysis.keep_diagnostics = shot.analysis.keep_diagnostics || diagnostics;
  {
    py::gil_scoped_release release;
    frames = open_frames(shot.source);
    provenance = shot_provenance(shot, frames->info());
    ReadOptions reading;
    reading.threads = threads;  // 0: one per core
    result = analyse_shot(shot, *frames, frame_progress(progress), reading);
  }
  return analysis_output(result, shot, &provenance);
}

py::tuple analyse_frames(const py::object& frames, std::optional<std::vector<double>> times_ms,
                         const py::dict& tables, bool diagnostics, const py::object& progress) {
  const std::string origin = "analyse_frames";
  const bool timed = times_ms.has_value();
  auto source = std::make_unique<ArrayFrames>(frames, std::move(times_ms));
  std::vector<std::string> warnings;
  Shot shot = parse_shot_table(to_toml_table(tables, origin), origin, "frames", timed, &warnings);
  warn_all(warnings);
  shot.analysis.keep_diagnostics = shot.analysis.keep_diagnostics || diagnostics;
  AnalysisResult result;
  {
    py::gil_scoped_release release;
    result = analyse_shot(shot, *source, frame_progress(progress));
  }
  return analysis_output(result, shot, nullptr);
}

// ejecta.open(): a frame source of any format the tool reads.
class Reader {
 public:
  explicit Reader(const fs::path& path) : name_(path.string()) {
    py::gil_scoped_release release;
    source_ = open_frames(path);
  }
  std::size_t size() const { return source_->size(); }
  py::array read(std::size_t i) {
    if (i >= source_->size()) throw py::index_error("frame " + std::to_string(i) + " out of range");
    cv::Mat mat;
    {
      py::gil_scoped_release release;
      mat = source_->read(i);
    }
    return mat_to_array(mat);
  }
  std::optional<double> time_ms(std::size_t i) const { return source_->frame_time_ms(i); }
  std::string frame_name(std::size_t i) const { return source_->frame_name(i); }
  // The metadata `ejecta info` prints (stages/source_info.hpp), the camera's header included.
  py::object metadata() const { return json_to_python(frame_source_json(*source_, name_)); }

 private:
  std::string name_;
  std::unique_ptr<FrameSource> source_;
};

// A snapshot from a dict of arrays: positions (N, 3) and velocities (N, 3) in m and m/s, and
// optionally box_lo, box_hi (m; default the positions' bounds), step, time_s, type, radius, id.
Snapshot snapshot_from_dict(const py::dict& d, std::size_t index) {
  const std::string where = "snapshots[" + std::to_string(index) + "]";
  for (const char* key : {"positions", "velocities"})
    if (!d.contains(key)) throw InputError(where + ": " + key + ": missing (required)");
  using Array = py::array_t<double, py::array::c_style | py::array::forcecast>;
  const Array pos = Array::ensure(d["positions"]), vel = Array::ensure(d["velocities"]);
  if (!pos || pos.ndim() != 2 || pos.shape(1) != 3)
    throw InputError(where + ": positions: expected an array of shape (N, 3) in m");
  if (!vel || vel.ndim() != 2 || vel.shape(1) != 3 || vel.shape(0) != pos.shape(0))
    throw InputError(where +
                     ": velocities: expected an array of shape (N, 3) in m/s, as positions");
  const std::size_t n = static_cast<std::size_t>(pos.shape(0));
  auto column = [&](const char* key, double fallback) {
    std::vector<double> v(n, fallback);
    if (!d.contains(key) || d[key].is_none()) return v;
    const Array a = Array::ensure(d[key]);
    if (!a || a.ndim() != 1 || static_cast<std::size_t>(a.shape(0)) != n)
      throw InputError(where + ": " + key + ": expected " + std::to_string(n) + " values");
    for (std::size_t i = 0; i < n; ++i) v[i] = a.at(i);
    return v;
  };
  const std::vector<double> type = column("type", 1.0), radius = column("radius", 0.0);
  std::vector<double> id(n);
  for (std::size_t i = 0; i < n; ++i) id[i] = static_cast<double>(i + 1);
  if (d.contains("id")) id = column("id", 0.0);
  Snapshot s;
  s.source = where;
  if (d.contains("step")) s.step = d["step"].cast<std::int64_t>();
  if (d.contains("time_s") && !d["time_s"].is_none()) s.time_s = d["time_s"].cast<double>();
  auto p = pos.unchecked<2>();
  auto v = vel.unchecked<2>();
  for (std::size_t i = 0; i < n; ++i)
    s.add(static_cast<std::int64_t>(id[i]), static_cast<int>(type[i]), p(i, 0), p(i, 1), p(i, 2),
          v(i, 0), v(i, 1), v(i, 2), radius[i]);
  for (int k = 0; k < 3; ++k) {
    s.box_lo[k] = s.box_hi[k] = n ? p(0, k) : 0.0;
    for (std::size_t i = 0; i < n; ++i) {
      s.box_lo[k] = std::min(s.box_lo[k], p(i, k));
      s.box_hi[k] = std::max(s.box_hi[k], p(i, k));
    }
  }
  for (const char* key : {"box_lo", "box_hi"}) {
    if (!d.contains(key) || d[key].is_none()) continue;
    const std::vector<double> b = d[key].cast<std::vector<double>>();
    if (b.size() != 3) throw InputError(where + ": " + key + ": expected 3 numbers (m)");
    for (int k = 0; k < 3; ++k) (std::string(key) == "box_lo" ? s.box_lo : s.box_hi)[k] = b[k];
  }
  return s;
}

py::object particles(const py::list& sources, const py::dict& options) {
  ParticleAnalysisOptions o;
  auto get = [&](const char* key) -> std::optional<py::object> {
    if (!options.contains(key) || options[key].is_none()) return std::nullopt;
    return py::reinterpret_borrow<py::object>(options[key]);
  };
  if (auto v = get("axis_mm")) o.axis_mm = v->cast<std::array<double, 2>>();
  if (auto v = get("bed_height_mm")) o.bed_height_mm = v->cast<double>();
  if (auto v = get("band_mm")) {
    const auto b = v->cast<std::array<double, 2>>();
    o.band_lo_mm = b[0];
    o.band_hi_mm = b[1];
  }
  if (auto v = get("bins")) o.bins = v->cast<int>();
  if (auto v = get("fit_band")) {
    const auto b = v->cast<std::array<int, 2>>();
    o.fit_band = {b[0], b[1]};
  }
  if (auto v = get("bed_type")) o.bed_type = v->cast<int>();
  if (auto v = get("projectile_radius_mm")) o.projectile_radius_mm = v->cast<double>();
  if (auto v = get("dt_s")) o.dt_s = v->cast<double>();
  if (auto v = get("crater_mm")) o.crater_diameter_mm = v->cast<double>();
  if (auto v = get("crater_from_bed")) o.crater_from_bed = v->cast<bool>();
  if (auto v = get("subtract_poisson")) o.subtract_poisson_floor = v->cast<bool>();
  if (auto v = get("box_correction")) o.box_size_correction = v->cast<bool>();
  validate(o, "particles");

  std::vector<Snapshot> snapshots;
  std::vector<fs::path> files;
  for (std::size_t i = 0; i < sources.size(); ++i) {
    const py::handle s = sources[i];
    if (py::isinstance<py::dict>(s)) {
      snapshots.push_back(snapshot_from_dict(py::reinterpret_borrow<py::dict>(s), i));
    } else {
      files.push_back(py::str(py::module_::import("os").attr("fspath")(s)).cast<std::string>());
    }
  }
  CurtainSeries series;
  {
    py::gil_scoped_release release;
    for (const fs::path& f : files)
      for (Snapshot& s : read_dump(f)) snapshots.push_back(std::move(s));
    series = analyse_series(snapshots, o);
  }
  return json_to_python(curtain_to_json(series));
}

py::dict render(const fs::path& scene_toml, const fs::path& out, const py::object& progress) {
  // Either renderer's summary (RenderSummary, ParticleRenderSummary) as the same dict.
  auto summary = [](const auto& s) {
    py::dict d;
    d["frames"] = s.frames;
    d["shot_toml"] = s.shot_toml;
    d["truth_json"] = s.truth_json;
    return d;
  };
  if (is_particle_scene(scene_toml)) {
    ParticleRenderSummary s;
    {
      py::gil_scoped_release release;
      s = render_particle_shot(load_particle_scene(scene_toml), out, frame_progress(progress));
    }
    return summary(s);
  }
  RenderSummary s;
  {
    py::gil_scoped_release release;
    s = render_shot(load_render_scene(scene_toml), out, frame_progress(progress));
  }
  return summary(s);
}

// An analytic scene's frames in memory: (frames (T, H, W), shot.toml's text, truth).
py::tuple render_frames(const fs::path& scene_toml, const py::object& progress) {
  const RenderScene scene = load_render_scene(scene_toml);
  std::vector<cv::Mat> frames;
  {
    py::gil_scoped_release release;
    for (int i = 0; i < scene.frame_count; ++i) {
      frames.push_back(render_frame(scene, i));
      report_progress(progress, static_cast<std::size_t>(i + 1),
                      static_cast<std::size_t>(scene.frame_count));
    }
  }
  py::list arrays;
  for (const cv::Mat& m : frames) arrays.append(mat_to_array(m));
  const py::object stack = py::module_::import("numpy").attr("stack")(arrays);
  return py::make_tuple(stack, shot_toml_text(scene), json_to_python(scene_truth(scene)));
}

// run_simulation (simulation.hpp), the command line's call: the snapshots, OUT/curtain.json and
// OUT/curtain.csv, the same as `ejecta simulate SCENE --out OUT`.
py::dict simulate(const fs::path& scene_toml, const fs::path& out, const py::object& progress,
                  int threads, bool checkpoint, bool crater_from_bed) {
  SimulateOptions so;
  so.scene = scene_toml;
  so.out_dir = out;
  so.threads = threads;
  so.checkpoint = checkpoint;
  so.crater_from_bed = crater_from_bed;
  so.on_progress = [progress](const dem::Progress& p) {
    py::gil_scoped_acquire gil;
    if (PyErr_CheckSignals() != 0) throw py::error_already_set();
    if (progress.is_none()) return;
    py::dict d;
    d["phase"] = p.phase;
    d["t_s"] = p.t;
    d["end_s"] = p.end;
    d["until_at_rest"] = p.until_at_rest;
    d["steps"] = p.steps;
    d["particle_steps_per_s"] = p.particle_steps_per_s;
    if (p.asleep_fraction >= 0.0) d["asleep_fraction"] = p.asleep_fraction;
    progress(d);
  };
  SimulationResult sim;
  {
    py::gil_scoped_release release;
    sim = run_simulation(so);
  }
  const dem::SceneResult& res = sim.run;
  warn_all(res.warnings);
  if (res.status == "refused") throw InputError(scene_toml.string() + ": " + res.message);
  // status, message, resumed and phases as curtain.json has them (simulation.cpp run_json).
  const py::dict curtain = json_to_python(sim.curtain);
  py::dict d;
  for (const char* key : {"status", "message", "resumed", "phases"}) d[key] = curtain[key];
  py::list snaps;
  for (const dem::SnapshotInfo& s : res.snapshots) {
    py::dict sn;
    sn["file"] = s.file;
    sn["t_s"] = s.t_s;
    sn["step"] = s.step;
    sn["axis_mm"] = py::make_tuple(s.axis_x * 1e3, s.axis_y * 1e3);
    sn["bed_height_mm"] = s.bed_top_z * 1e3;
    sn["band_particles"] = s.band_particles;
    snaps.append(sn);
  }
  d["snapshots"] = snaps;
  d["curtain_json"] = sim.curtain_json;
  d["curtain"] = curtain;
  return d;
}

}  // namespace
}  // namespace ejecta::python

PYBIND11_MODULE(_ejecta, m) {
  using namespace ejecta::python;
  m.doc() = "The ejecta library's entry points (use the `ejecta` package, not this module).";
  m.attr("__version__") = EJECTA_VERSION;
  py::register_exception<ejecta::InputError>(m, "InputError", PyExc_ValueError);
  m.def("analyse", &analyse, py::arg("shot_toml"), py::arg("diagnostics"), py::arg("progress"),
        py::arg("threads"));
  m.def("analyse_frames", &analyse_frames, py::arg("frames"), py::arg("times_ms"),
        py::arg("tables"), py::arg("diagnostics"), py::arg("progress"));
  py::class_<Reader>(m, "Reader")
      .def(py::init<const fs::path&>(), py::arg("path"))
      .def("__len__", &Reader::size)
      .def("read", &Reader::read, py::arg("index"))
      .def("time_ms", &Reader::time_ms, py::arg("index"))
      .def("frame_name", &Reader::frame_name, py::arg("index"))
      .def("metadata", &Reader::metadata);
  m.def("particles", &particles, py::arg("sources"), py::arg("options"));
  m.def("render", &render, py::arg("scene"), py::arg("out"), py::arg("progress"));
  m.def("render_frames", &render_frames, py::arg("scene"), py::arg("progress"));
  m.def("simulate", &simulate, py::arg("scene"), py::arg("out"), py::arg("progress"),
        py::arg("threads"), py::arg("checkpoint"), py::arg("crater_from_bed"));
}
