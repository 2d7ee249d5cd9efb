// Stage 7 — io: shot.toml in (read through config.hpp; every key is in docs/shot-toml.md),
// results.json / results.csv / a table out.
//
// Every message names the shot.toml as given and the key, on one line:
//   "shots/a/shot.toml: [camera].mm_per_px: expected a number (mm/px), got a string".
#include "ejecta/io/io.hpp"

#include <fcntl.h>
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <initializer_list>
#include <limits>
#include <sstream>
#include <system_error>

#include <toml++/toml.h>

#include "ejecta/analysis/enum_names.hpp"
#include "ejecta/core/config.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/core/text.hpp"
#include "ejecta/stages/mraw.hpp"

namespace ejecta {
namespace {

namespace fs = std::filesystem;

// ---------------------------------------------------------------------------------------------
// shot.toml: the keys (config.hpp checks every key of the file against them) and one reader per
// table.

using config::Range;

const config::Schema& shot_schema() {
  static const config::Schema schema = {
      {"", {"name"}},
      {"[frames]", {"source", "interval_ms", "first_ms", "first_index", "last_index", "stride"}},
      {"[target]", {"crater_diameter_mm", "gravity_m_s2"}},
      {"[camera]",
       {"projection", "mm_per_px", "impact_px", "focal_px", "principal_px", "position_mm",
        "pitch_deg"}},
      {"[curtain]", {"radius", "half_angle_deg", "limb_threshold"}},
      {"[[lines]]",
       {"name", "from_px", "to_px", "samples", "band_px", "band_noise", "ring_px", "center_px",
        "height_mm", "span_mm", "fit_band", "noise_band", "during_ms"}},
      {"[analysis]",
       {"start_ms", "window_ms", "noise_band", "fit_band", "psf_sigma_px", "optical_depth",
        "interpolation", "sampling", "resampling", "taper", "detrend", "arc_correction", "fit"}},
      {"[metadata]", {"*"}},
  };
  return schema;
}

// Camera files that record their frame rate and trigger time: .cine, and an MRAW recording named
// by any of its files.
bool records_its_timing(const fs::path& p) {
  std::string ext = p.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return std::tolower(c); });
  return ext == ".cine" || is_mraw_extension(p);
}

cv::Point2d to_point(const std::array<double, 2>& p) {
  return {p[0], p[1]};
}

Band to_band(const std::array<int, 2>& b) {
  return Band{b[0], b[1]};
}

std::optional<Band> band(const config::Table& s, std::string_view key) {
  if (auto b = s.index_band(key)) return to_band(*b);
  return std::nullopt;
}

// ---------------------------------------------------------------------------------------------
// Names for the settings block of results.json (the name tables are literals, so data() ends
// with the name).

const char* interpolation_name(Interpolation m) {
  return config::name_of(kInterpolationNames, m).data();
}

const char* fit_method_name(FitMethod m) {
  return config::name_of(kFitMethodNames, m).data();
}

// The top level: the shot's name, by default its folder's.
void read_name(const config::Table& top, const fs::path& folder, Shot& shot) {
  if (!top.has("name") && folder.filename().empty()) {
    top.fail("name", "missing, and the shot.toml's folder has no name to default to");
  }
  shot.name = top.string_or("name", folder.filename().string());
  if (shot.name.empty() || shot.name == "." || shot.name == ".." ||
      shot.name.find_first_of("/\\") != std::string::npos) {
    top.fail("name",
             "must be a plain name (it names the results folder), got \"" + shot.name + "\"");
  }
}

// Frames a caller holds (parse_shot_table): their name, and whether they carry their own times.
struct GivenFrames {
  std::string name;
  bool timed = false;
};

void read_frames(const config::Table& s, const fs::path& folder, Shot& shot,
                 const GivenFrames* given = nullptr) {
  bool from_source = false;
  if (given) {
    if (s.has("source")) s.fail("source", "not taken here (the frames are given)");
    shot.source = given->name;
    from_source = given->timed;
  } else {
    const std::string source = s.required_string("source");
    if (source.empty()) s.fail("source", "must not be empty");
    shot.source = fs::path(source).is_absolute() ? fs::path(source) : folder / source;
    shot.source = shot.source.lexically_normal();
    // A camera file records its frame rate and trigger time; other sources need both keys.
    from_source = records_its_timing(shot.source);
  }
  if (!from_source && !s.has("interval_ms")) s.missing("interval_ms");
  if (!from_source && !s.has("first_ms")) s.missing("first_ms");
  shot.interval_ms = s.number("interval_ms", Range::positive(), "ms");
  shot.first_ms = s.number("first_ms", {}, "ms");
  // Ours: which frames of the source to use (0-based indices, last included).
  if (auto v = s.integer("first_index", Range::at_least(0)))
    shot.range.first_index = static_cast<std::size_t>(*v);
  if (auto v = s.integer("last_index")) {
    if (*v < static_cast<std::int64_t>(shot.range.first_index)) {
      s.fail("last_index", "must be >= first_index (" + std::to_string(shot.range.first_index) +
                               "), got " + std::to_string(*v));
    }
    shot.range.last_index = static_cast<std::size_t>(*v);
  }
  if (auto v = s.integer("stride", Range::at_least(1)))
    shot.range.stride = static_cast<std::size_t>(*v);
}

void read_target(const config::Table& s, Shot& shot) {
  shot.crater_diameter_mm = s.required_number("crater_diameter_mm", Range::positive(), "mm");
  shot.gravity_m_s2 = s.number_or("gravity_m_s2", shot.gravity_m_s2, Range::positive(), "m/s^2");
}

// Returns whether impact_px was given (a ring's centre defaults to it).
bool read_camera(const config::Table& s, Shot& shot) {
  Camera& c = shot.camera;
  c.projection = s.choice_or("projection", Projection::Orthographic, kProjectionNames);
  const bool ortho = c.projection == Projection::Orthographic;
  // The orthographic camera needs its scale and the impact point's pixel; the perspective
  // camera is placed by position_mm in the world frame, whose origin is the impact point.
  if (ortho && !s.has("mm_per_px")) s.missing("mm_per_px");
  if (ortho && !s.has("impact_px")) s.missing("impact_px");
  c.mm_per_px = s.number_or("mm_per_px", c.mm_per_px, Range::positive(), "mm/px");
  const auto impact = s.array<2>("impact_px", "px");
  if (impact) c.impact_px = to_point(*impact);
  if (!ortho) {
    if (!s.has("focal_px")) s.missing("focal_px");
    if (!s.has("position_mm")) s.missing("position_mm");
  }
  c.focal_px = s.number_or("focal_px", c.focal_px, Range::positive(), "px");
  if (auto p = s.array<2>("principal_px", "px")) shot.principal_px = to_point(*p);
  if (shot.principal_px) c.principal_px = *shot.principal_px;
  // Ours: pitch_deg = 90 exactly is the view from above (straight down, image up = +y), for
  // rings ([[lines]] ring_px); otherwise the camera sits on the -y side looking along +y.
  c.pitch_deg = s.number_or("pitch_deg", c.pitch_deg, Range::open_closed(-90.0, 90.0), "deg");
  if (auto v = s.array<3>("position_mm", "mm")) {
    c.position_mm = Vec3((*v)[0], (*v)[1], (*v)[2]);
    if (!ortho && c.pitch_deg == 90.0) {
      if (!((*v)[2] > 0.0))
        s.fail("position_mm", "z must be > 0 (a camera looking down from above the target), got " +
                                  format_number((*v)[2]));
    } else if (!ortho && !((*v)[1] < 0.0)) {
      s.fail("position_mm", "y must be < 0 (the camera is on the -y side looking along +y), got " +
                                format_number((*v)[1]));
    }
  }
  return impact.has_value();
}

void read_curtain(const config::Table& s, Shot& shot) {
  shot.radius_mm = s.number_or_word("radius", "auto", Range::positive(), "mm");
  // Ours: the cone's opening half-angle from vertical (about 45 deg).
  shot.analysis.half_angle_deg =
      s.number_or("half_angle_deg", shot.analysis.half_angle_deg, Range::open(0.0, 90.0), "deg");
  // Ours: |x|/R at or beyond which a sample counts as at the limb (0.999).
  shot.analysis.arc.limb_threshold =
      s.number_or("limb_threshold", shot.analysis.arc.limb_threshold, Range::open_closed(0.0, 1.0));
}

// A ring line ([[lines]] ring_px, analysis.hpp "Rings"): the image circle about center_px (default
// the camera's impact_px), seen by a perspective camera looking straight down (pitch_deg = 90:
// only then is an image circle one height circle on the curtain), at the curtain's height
// height_mm (the view from above cannot tell it); 512 samples by default (the particle
// analysis' boxes) and its own bands. The camera is read before the lines.
void read_ring(const config::Table& s, const Shot& shot, bool impact_given, LineSpec& line) {
  const Camera& c = shot.camera;
  if (c.projection != Projection::Perspective || c.pitch_deg != 90.0)
    s.fail("ring_px",
           "a ring needs the view from above ([camera] projection = \"perspective\" "
           "with pitch_deg = 90): a side view sees no height circle as a circle");
  for (const char* key : {"from_px", "to_px"})
    if (s.has(key)) s.fail(key, "a ring (ring_px) takes no " + std::string(key));
  line.ring_px = s.number("ring_px", Range::positive(), "px");
  if (auto p = s.array<2>("center_px", "px"))
    line.center_px = to_point(*p);
  else if (impact_given)
    line.center_px = c.impact_px;
  else
    s.fail("center_px", "missing, and [camera] gives no impact_px to default to");
  line.ring_height_mm = s.required_number("height_mm", {}, "mm");
  line.samples = 512;
  line.fit_band = band(s, "fit_band");
  line.noise_band = band(s, "noise_band");
}

// After samples and band_px: the ring's bands within N/2 and its inner band ring of positive
// radius.
void check_ring_band(const config::Table& s, const LineSpec& line) {
  const int half_n = line.samples / 2;
  const Band fit = line.fit_band.value_or(kRingFitBand);
  const Band noise = line.noise_band.value_or(ring_noise_band(line.samples));
  if (fit.hi > half_n)
    s.fail(line.fit_band ? "fit_band" : "samples",
           "the ring's fit band ends at n = " + std::to_string(fit.hi) + ", beyond N/2 = " +
               std::to_string(half_n) + " (samples = " + std::to_string(line.samples) + ")");
  if (noise.hi > half_n || noise.lo <= fit.hi)
    s.fail(line.noise_band ? "noise_band" : "samples",
           "the ring's noise band [" + std::to_string(noise.lo) + ", " + std::to_string(noise.hi) +
               "] must lie above its fit band and within N/2 = " + std::to_string(half_n));
  const double inner = *line.ring_px - (line.band_px - 1) / 2.0;
  if (!(inner > 0.0))
    s.fail("band_px", std::to_string(line.band_px) + " rings about ring_px = " +
                          format_number(*line.ring_px) + " reach the centre");
}

// A line given in physical terms ([[lines]] height_mm, span_mm): horizontal, centred on the
// curtain's axis at height_mm above the surface, span_mm long on the vertical plane through the
// axis (default: samples - 1 pixels there, one sample per pixel), its end points the images of
// (-+span_mm / 2, 0, height_mm) through the camera model. The same shot.toml then places the
// line on the curtain when the camera is moved or zoomed between shots.
void place_line(const config::Table& s, const Camera& camera, LineSpec& line) {
  const double h = s.required_number("height_mm", Range::positive(), "mm");
  const auto centre = project_to_image(camera, Vec3(0.0, 0.0, h));
  if (!centre) s.fail("height_mm", "the axis at " + format_number(h) + " mm is behind the camera");
  double half = 0.0;
  if (auto span = s.number("span_mm", Range::positive(), "mm")) {
    half = 0.5 * *span;
  } else {
    // One pixel per sample on the axis plane: mm per pixel there, from a unit step along x.
    const auto step = project_to_image(camera, Vec3(1.0, 0.0, h));
    const double px_per_mm = step ? std::abs(step->x - centre->x) : 0.0;
    if (!(px_per_mm > 0.0)) s.fail("height_mm", "the camera gives no scale at the axis");
    half = 0.5 * double(line.samples - 1) / px_per_mm;
  }
  const auto from = project_to_image(camera, Vec3(-half, 0.0, h));
  const auto to = project_to_image(camera, Vec3(half, 0.0, h));
  if (!from || !to) s.fail("span_mm", "the line's ends are behind the camera");
  line.from_px = *from;
  line.to_px = *to;
}

LineSpec read_line(const config::Table& s, std::size_t index, const Shot& shot, bool impact_given) {
  LineSpec line;
  line.name = s.string_or("name", "line" + std::to_string(index + 1));
  if (line.name.empty()) s.fail("name", "must not be empty");
  for (const LineSpec& other : shot.lines) {
    if (other.name == line.name) s.fail("name", "\"" + line.name + "\" is used by two lines");
  }
  const bool physical = !s.has("ring_px") && s.has("height_mm");
  if (s.has("ring_px")) {
    read_ring(s, shot, impact_given, line);
    if (s.has("span_mm")) s.fail("span_mm", "a ring (ring_px) takes no span_mm");
  } else {
    for (const char* key : {"center_px", "fit_band", "noise_band"})
      if (s.has(key)) s.fail(key, "is a ring's key: give ring_px too, or leave it out");
    if (physical) {
      const Camera& c = shot.camera;
      if (c.projection == Projection::Perspective && c.pitch_deg == 90.0)
        s.fail("height_mm",
               "is a ring's key in the view from above: give ring_px too, or leave "
               "it out (a straight line by height needs a side view)");
      for (const char* key : {"from_px", "to_px"})
        if (s.has(key))
          s.fail(key, "a line placed by height_mm takes no " + std::string(key) +
                          " (give either height_mm or both end points)");
    } else {
      if (s.has("span_mm")) s.fail("span_mm", "needs height_mm (a line placed on the curtain)");
      if (!s.has("from_px")) s.missing("from_px");
      if (!s.has("to_px")) s.missing("to_px");
      line.from_px = to_point(*s.array<2>("from_px", "px"));
      line.to_px = to_point(*s.array<2>("to_px", "px"));
      if (line.from_px == line.to_px) s.fail("to_px", "equals from_px (a line needs a length)");
    }
  }
  line.samples =
      static_cast<int>(s.integer_or("samples", line.samples, Range::closed(8, 1'000'000)));
  if (physical) place_line(s, shot.camera, line);
  // Ours: the height in pixels of a band of rows centred on the line, averaged in azimuth
  // (analysis.hpp); odd, so the rows sit at whole-pixel offsets about the line's own.
  if (auto v = s.integer("band_px", Range::closed(1, 100'001), "rows")) {
    if (*v % 2 == 0)
      s.fail("band_px", "must be odd (rows centred on the line), got " + std::to_string(*v));
    line.band_px = static_cast<int>(*v);
  }
  // Ours: "noise_band" (the paper's), "rows" (from the band's own rows) or, for a ring, "psf"
  // (the noise's colour through the PSF), analysis.hpp.
  if (auto v = s.choice("band_noise", kBandNoiseNames)) {
    if (*v == BandNoise::Rows && line.band_px < 11) {
      s.fail("band_noise", "\"rows\" needs band_px >= 11 (two groups of 5 rows), got band_px = " +
                               std::to_string(line.band_px));
    }
    line.band_noise = *v;
  }
  if (line.is_ring()) check_ring_band(s, line);
  // Ours: the frames this line sees, [first, last] ms inclusive (a ring placed for one
  // snapshot's curtain sees that snapshot only).
  if (auto v = s.array<2>("during_ms", "ms")) {
    if (!((*v)[0] <= (*v)[1]))
      s.fail("during_ms", "must be [first, last] with first <= last, got [" +
                              format_number((*v)[0]) + ", " + format_number((*v)[1]) + "]");
    line.during_ms = std::pair((*v)[0], (*v)[1]);
  }
  return line;
}

void read_analysis(const config::Table& s, const std::vector<config::Table>& line_tables,
                   Shot& shot, std::vector<std::string>* warnings) {
  AnalysisOptions& a = shot.analysis;
  a.start_ms = s.number("start_ms", {}, "ms");
  a.window_ms = s.number_or("window_ms", a.window_ms, Range::positive(), "ms");
  a.noise_band = band(s, "noise_band").value_or(a.noise_band);
  a.fit_band = band(s, "fit_band").value_or(a.fit_band);
  // Every line must leave the fit band something: n <= N/2 exist.
  int shortest = shot.lines.front().samples;
  for (const LineSpec& line : shot.lines) shortest = std::min(shortest, line.samples);
  if (a.fit_band.lo > shortest / 2) {
    s.fail("fit_band", "starts at n = " + std::to_string(a.fit_band.lo) +
                           ", beyond N/2 = " + std::to_string(shortest / 2) +
                           " of the shortest line (samples = " + std::to_string(shortest) + ")");
  }
  // Bands past N/2 are clipped by the spectrum stage; say so, since the defaults are the
  // paper's for N = 128 and a shorter line quietly changes the method.
  if (warnings) {
    const std::string head = s.origin() + ": ";
    const std::string n_half = std::to_string(shortest / 2);
    const auto band_text = [](Band b) {
      std::string text = "[";  // appended, not "[" + ...: GCC 12 misreads that (bug 105329)
      text += std::to_string(b.lo) + ", " + std::to_string(b.hi) + "]";
      return text;
    };
    if (a.noise_band.lo > shortest / 2) {
      warnings->push_back(head + s.where("noise_band") + ": " + band_text(a.noise_band) +
                          " lies beyond N/2 = " + n_half +
                          " of the shortest line: no noise is subtracted");
    } else if (a.noise_band.hi > shortest / 2) {
      warnings->push_back(head + s.where("noise_band") + ": " + band_text(a.noise_band) +
                          " is clipped to N/2 = " + n_half + " of the shortest line");
    }
    if (a.fit_band.hi > shortest / 2) {
      warnings->push_back(head + s.where("fit_band") + ": " + band_text(a.fit_band) +
                          " is clipped to N/2 = " + n_half + " of the shortest line");
    }
  }
  // Ours: Gaussian blur of the optics, in pixels; its term is removed from B.
  a.psf_sigma_px = s.number_or("psf_sigma_px", a.psf_sigma_px, Range::non_negative(), "px");
  // Ours: [background, opaque] counts; profiles of optical depth (profile.hpp).
  if (auto v = s.array<2>("optical_depth", "counts")) {
    if ((*v)[0] == (*v)[1])
      s.fail("optical_depth",
             "[background, opaque] counts must differ, got " + format_number((*v)[0]) + " twice");
    a.optical_depth = AnalysisOptions::Levels{(*v)[0], (*v)[1]};
  }
  // Ours: the interpolation of both steps (image sampling and arc-length resampling); the
  // keys sampling / resampling override one step each.
  if (auto m = s.choice("interpolation", kInterpolationNames)) {
    a.profile.sampling = a.profile.resampling = *m;
  }
  a.profile.sampling = s.choice_or("sampling", a.profile.sampling, kInterpolationNames);
  a.profile.resampling = s.choice_or("resampling", a.profile.resampling, kInterpolationNames);
  // Ours: spectrum options (the paper uses neither).
  a.spectrum.taper = s.choice_or("taper", a.spectrum.taper, kTaperNames);
  a.spectrum.detrend = s.boolean_or("detrend", a.spectrum.detrend);
  // Ours: false treats the pixels as evenly spaced in s (to show what the correction does).
  a.arc_correction = s.boolean_or("arc_correction", a.arc_correction);
  // A band's rows are brought to common azimuths through the arc mapping: without it the rows
  // have no common coordinate.
  if (!a.arc_correction) {
    for (std::size_t i = 0; i < shot.lines.size(); ++i) {
      if (shot.lines[i].band_px > 1) {
        line_tables[i].fail("band_px", std::to_string(shot.lines[i].band_px) +
                                           " needs [analysis] arc_correction = true");
      }
    }
  }
  // Ours: the fit method (least squares on P is the paper's).
  a.fit.method = s.choice_or("fit", a.fit.method, kFitMethodNames);
}

// [metadata]: ours, free keys (velocity_km_s, grain_um, material, ...) kept as text.
void read_metadata(const config::Table& s, Shot& shot, std::vector<std::string>* warnings) {
  if (!s.present()) return;
  for (const auto& [key, node] : *s.raw()) {
    const std::string name(key.str());
    if (auto text = node.value_exact<std::string>()) {
      shot.metadata[name] = *text;
    } else if (node.is_number() || node.is_boolean()) {
      shot.metadata[name] = config::value_phrase(node);
    } else if (warnings) {
      warnings->push_back(s.origin() + ": " + s.where(name) + ": " + config::type_phrase(node) +
                          " is not kept (only strings, numbers and booleans)");
    }
  }
}

}  // namespace

// -----------------------------------------------------------------------------------------------
// shot.toml

std::vector<std::string> shot_toml_keys() {
  return shot_schema().keys();
}

namespace {

Shot read_shot(const config::Document& doc, const fs::path& origin_path, const GivenFrames* given,
               std::vector<std::string>* warnings) {
  const config::Table top = doc.root();
  // Relative paths are relative to the shot.toml's folder; the default name is that folder's.
  const fs::path folder = fs::absolute(origin_path).lexically_normal().parent_path();
  Shot shot;
  shot.config_path = origin_path;
  read_name(top, folder, shot);
  read_frames(top.table("frames"), folder, shot, given);
  read_target(top.table("target"), shot);
  const bool impact_given = read_camera(top.table("camera"), shot);
  read_curtain(top.table("curtain"), shot);
  const std::vector<config::Table> lines = top.tables("lines");
  if (lines.empty()) top.fail("[[lines]]", "missing (at least one line is required)");
  for (std::size_t i = 0; i < lines.size(); ++i)
    shot.lines.push_back(read_line(lines[i], i, shot, impact_given));
  read_analysis(top.table("analysis"), lines, shot, warnings);
  read_metadata(top.table("metadata"), shot, warnings);
  return shot;
}

}  // namespace

Shot parse_shot(const std::string& toml_text, const fs::path& origin_path,
                std::vector<std::string>* warnings) {
  const config::Document doc(toml_text, origin_path.string(), shot_schema());
  return read_shot(doc, origin_path, nullptr, warnings);
}

Shot parse_shot_table(toml::table table, const std::string& origin, const std::string& frames_name,
                      bool frames_timed, std::vector<std::string>* warnings) {
  const config::Document doc(std::move(table), origin, shot_schema());
  const GivenFrames given{frames_name, frames_timed};
  return read_shot(doc, origin, &given, warnings);
}

Shot load_shot(const fs::path& shot_toml, std::vector<std::string>* warnings) {
  return parse_shot(config::read_text(shot_toml), shot_toml, warnings);
}

// -----------------------------------------------------------------------------------------------
// Results

namespace {

// results.json as a JSON value of type Json: nlohmann::json (keys sorted) or nlohmann::ordered_json
// (keys in docs/results.md's order, for the file people read).
template <typename Json>
Json build_results_json(const AnalysisResult& result, const Shot& shot,
                        const Provenance* provenance) {
  using json = Json;
  auto optional_json = [](const std::optional<double>& v) { return finite_or_null<json>(v); };
  auto point_json = [](cv::Point2d p) {
    return json::array({finite_or_null<json>(p.x), finite_or_null<json>(p.y)});
  };
  json out;
  out["shot"] = result.shot.empty() ? shot.name : result.shot;
  out["tau_ms"] = finite_or_null<json>(result.tau_ms);
  out["lines"] = json::array();
  for (const LineResult& line : result.lines) {
    json jl;
    jl["name"] = line.name;
    if (line.spec.is_ring()) {
      // A ring (analysis.hpp "Rings"): no ends; its circle, height and bands instead.
      jl["from_px"] = nullptr;
      jl["to_px"] = nullptr;
      jl["ring_px"] = finite_or_null<json>(*line.spec.ring_px);
      jl["center_px"] = point_json(line.spec.center_px);
      jl["height_mm"] = finite_or_null<json>(line.spec.ring_height_mm);
      const Band fit = line.spec.fit_band.value_or(kRingFitBand);
      const Band noise = line.spec.noise_band.value_or(ring_noise_band(line.spec.samples));
      jl["fit_band"] = {fit.lo, fit.hi};
      jl["noise_band"] = {noise.lo, noise.hi};
      jl["k_unit"] = "rad^-1";
    } else {
      jl["from_px"] = point_json(line.spec.from_px);
      jl["to_px"] = point_json(line.spec.to_px);
    }
    jl["samples"] = line.spec.samples;
    jl["band_px"] = line.spec.band_px;
    jl["band_noise"] = to_string(line.spec.band_noise);
    jl["windows"] = json::array();
    for (const WindowResult& w : line.windows) {
      json jw;
      jw["t_ms"] = finite_or_null<json>(w.t_ms);
      jw["t_over_tau"] = finite_or_null<json>(w.t_over_tau);
      jw["frames"] = w.frames;
      jw["r_mm"] = optional_json(w.r_mm);
      jw["lambda_mm"] = optional_json(w.lambda_mm);
      jw["lambda_err_mm"] = optional_json(w.lambda_err_mm);
      jw["theta_rad"] = optional_json(w.theta_rad);
      jw["theta_err_rad"] = optional_json(w.theta_err_rad);
      jw["status"] = w.status;
      if (w.status != "ok") jw["message"] = w.message;
      jw["frames_used"] = w.frames_used;
      jw["radius_mm"] = optional_json(w.radius_mm);
      jw["B_mm2"] = optional_json(w.B_mm2);
      jw["B_err_mm2"] = optional_json(w.B_err_mm2);
      jw["A"] = optional_json(w.A);
      if (line.spec.is_ring()) {
        jw["B_rad2"] = optional_json(w.B_rad2);
        jw["B_err_rad2"] = optional_json(w.B_err_rad2);
      }
      // Whittle only (absent otherwise, so the default output is unchanged).
      if (w.significance) jw["significance"] = finite_or_null<json>(*w.significance);
      if (w.averages) jw["averages"] = finite_or_null<json>(*w.averages);
      if (w.noise_averages) jw["noise_averages"] = finite_or_null<json>(*w.noise_averages);
      jl["windows"].push_back(std::move(jw));
    }
    out["lines"].push_back(std::move(jl));
  }

  out["tool"] = {{"name", "ejecta"}, {"version", EJECTA_VERSION}};
  // What was read: the shot.toml's hash and the frames' fingerprint (provenance.hpp).
  if (provenance) out["made_from"] = json(provenance_to_json(*provenance));

  // What produced these numbers, so a results.json can be re-run or compared.
  const AnalysisOptions& a = shot.analysis;
  const Camera& c = shot.camera;
  json camera = {
      {"projection", c.projection == Projection::Orthographic ? "orthographic" : "perspective"}};
  if (c.projection == Projection::Orthographic) {
    camera["mm_per_px"] = finite_or_null<json>(c.mm_per_px);
    camera["impact_px"] = point_json(c.impact_px);
  } else {
    camera["focal_px"] = finite_or_null<json>(c.focal_px);
    camera["principal_px"] = shot.principal_px ? point_json(*shot.principal_px) : json("centre");
    camera["position_mm"] = {finite_or_null<json>(c.position_mm[0]),
                             finite_or_null<json>(c.position_mm[1]),
                             finite_or_null<json>(c.position_mm[2])};
    camera["pitch_deg"] = finite_or_null<json>(c.pitch_deg);
  }
  json frames = {{"source", shot.source.string()},
                 {"interval_ms", shot.interval_ms ? finite_or_null<json>(*shot.interval_ms)
                                                  : finite_or_null<json>(result.interval_ms)},
                 {"first_ms", shot.first_ms ? finite_or_null<json>(*shot.first_ms)
                                            : finite_or_null<json>(result.first_ms)},
                 {"frames_read", result.frames_read},
                 {"first_index", shot.range.first_index},
                 {"last_index", shot.range.last_index ? json(*shot.range.last_index) : json()},
                 {"stride", shot.range.stride}};
  out["settings"] = {
      {"frames", frames},
      {"crater_diameter_mm", finite_or_null<json>(shot.crater_diameter_mm)},
      {"gravity_m_s2", finite_or_null<json>(shot.gravity_m_s2)},
      {"camera", camera},
      {"radius", shot.radius_mm ? finite_or_null<json>(*shot.radius_mm) : json("auto")},
      {"half_angle_deg", finite_or_null<json>(a.half_angle_deg)},
      {"limb_threshold", finite_or_null<json>(a.arc.limb_threshold)},
      {"start_ms", optional_json(a.start_ms)},
      {"window_ms", finite_or_null<json>(a.window_ms)},
      {"noise_band", {a.noise_band.lo, a.noise_band.hi}},
      {"fit_band", {a.fit_band.lo, a.fit_band.hi}},
      {"psf_sigma_px", finite_or_null<json>(a.psf_sigma_px)},
      {"optical_depth", a.optical_depth
                            ? json::array({a.optical_depth->background, a.optical_depth->opaque})
                            : json()},
      {"sampling", interpolation_name(a.profile.sampling)},
      {"resampling", interpolation_name(a.profile.resampling)},
      {"taper", a.spectrum.taper == Taper::Hann ? "hann" : "none"},
      {"detrend", a.spectrum.detrend},
      {"arc_correction", a.arc_correction},
      {"fit", fit_method_name(a.fit.method)}};

  json metadata = json::object();
  for (const auto& [key, value] : shot.metadata) metadata[key] = value;
  out["metadata"] = std::move(metadata);
  return out;
}

}  // namespace

nlohmann::json results_to_json(const AnalysisResult& result, const Shot& shot,
                               const Provenance* provenance) {
  return build_results_json<nlohmann::json>(result, shot, provenance);
}

std::string results_json_text(const AnalysisResult& result, const Shot& shot,
                              const Provenance* provenance) {
  return build_results_json<nlohmann::ordered_json>(result, shot, provenance).dump(2) + "\n";
}

Provenance shot_provenance(const Shot& shot, const FrameInfo& frames) {
  Provenance p;
  p.inputs.push_back(hash_input_file(shot.config_path, "shot"));
  p.frames = fingerprint_frames(shot.source, frames);
  return p;
}

std::string results_to_csv(const AnalysisResult& result) {
  std::string out =
      "line,t_ms,t_over_tau,frames,frames_used,r_mm,radius_mm,lambda_mm,lambda_err_mm,theta_rad,"
      "theta_err_rad,B_mm2,B_err_mm2,A,status,message\n";
  for (const LineResult& line : result.lines) {
    for (const WindowResult& w : line.windows) {
      const std::vector<std::string> fields = {
          csv_field(line.name),
          csv_number(w.t_ms),
          csv_number(w.t_over_tau),
          std::to_string(w.frames),
          std::to_string(w.frames_used),
          csv_number(w.r_mm),
          csv_number(w.radius_mm),
          csv_number(w.lambda_mm),
          csv_number(w.lambda_err_mm),
          csv_number(w.theta_rad),
          csv_number(w.theta_err_rad),
          csv_number(w.B_mm2),
          csv_number(w.B_err_mm2),
          csv_number(w.A),
          csv_field(w.status),
          csv_field(w.status == "ok" ? std::string() : one_line(w.message))};
      for (std::size_t i = 0; i < fields.size(); ++i) out += (i ? "," : "") + fields[i];
      out += '\n';
    }
  }
  return out;
}

std::string results_table(const AnalysisResult& result) {
  // Fixed-precision columns; "-" where a number could not be computed.
  auto num = [](const std::optional<double>& v, int precision) -> std::string {
    if (!v || !std::isfinite(*v)) return "-";
    char buffer[64];
    std::snprintf(buffer, sizeof buffer, "%.*f", precision, *v);
    return buffer;
  };
  auto with_err = [&](const std::optional<double>& v, const std::optional<double>& e,
                      int precision) {
    std::string s = num(v, precision);
    if (s == "-") return s;
    // An error too small for the value's precision is shown in two digits, not as "0.0000".
    if (e && std::isfinite(*e) && *e > 0.0 && *e < 0.5 * std::pow(10.0, -precision)) {
      char buffer[64];
      std::snprintf(buffer, sizeof buffer, "%.1e", *e);
      return s + " ± " + buffer;
    }
    return s + " ± " + num(e, precision);
  };

  std::vector<std::vector<std::string>> rows;
  rows.push_back({"line", "t_ms", "t/tau", "frames", "r_mm", "lambda_mm", "theta_rad", "status"});
  for (const LineResult& line : result.lines) {
    for (const WindowResult& w : line.windows) {
      rows.push_back({line.name, num(w.t_ms, 1), num(w.t_over_tau, 3),
                      std::to_string(w.frames_used) + "/" + std::to_string(w.frames),
                      num(w.r_mm, 1), with_err(w.lambda_mm, w.lambda_err_mm, 2),
                      with_err(w.theta_rad, w.theta_err_rad, 4), w.status});
    }
  }
  // Width in characters, not bytes ("±" is two bytes in UTF-8).
  auto width = [](const std::string& s) {
    std::size_t n = 0;
    for (unsigned char c : s) n += (c & 0xC0) != 0x80;
    return n;
  };
  std::vector<std::size_t> widths(rows.front().size(), 0);
  for (const auto& row : rows) {
    for (std::size_t i = 0; i < row.size(); ++i) widths[i] = std::max(widths[i], width(row[i]));
  }
  std::ostringstream out;
  char tau[64];
  std::snprintf(tau, sizeof tau, "%.1f", result.tau_ms);
  out << "shot " << result.shot << ", tau = " << (std::isfinite(result.tau_ms) ? tau : "-")
      << " ms\n";
  for (std::size_t r = 0; r < rows.size(); ++r) {
    std::string text;
    for (std::size_t i = 0; i < rows[r].size(); ++i) {
      const std::string pad(widths[i] - width(rows[r][i]), ' ');
      // Names and statuses left-aligned, numbers right-aligned.
      const bool left = i == 0 || i + 1 == rows[r].size();
      text += (i ? "  " : "") + (left ? rows[r][i] + pad : pad + rows[r][i]);
    }
    while (!text.empty() && text.back() == ' ') text.pop_back();
    out << text << '\n';
  }
  return out.str();
}

void remove_results(const fs::path& dir) {
  std::error_code ec;
  for (const char* name : {"results.json", "results.csv", "diagnostics.json"})
    fs::remove(dir / name, ec);
  remove_stale_temporaries(dir);
}

void write_results(const AnalysisResult& result, const Shot& shot, const fs::path& dir) {
  write_results(result, shot, dir, shot_provenance(shot, open_frames(shot.source)->info()));
}

void write_results(const AnalysisResult& result, const Shot& shot, const fs::path& dir,
                   const Provenance& provenance) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec || !fs::is_directory(dir)) {
    throw InputError(dir.string() + ": cannot create the results folder (" +
                     (ec ? ec.message() : std::string("not a directory")) + ")");
  }
  remove_stale_temporaries(dir);  // left by an earlier run that was killed mid-write
  // Diagnostics (kept on request) go to their own file: results.json stays small.
  nlohmann::json diagnostics = nlohmann::json::array();
  for (const LineResult& line : result.lines) {
    for (const WindowResult& w : line.windows) {
      if (!w.diagnostics) continue;
      const WindowDiagnostics& d = *w.diagnostics;
      auto finite_array = [](const std::vector<double>& v) {
        nlohmann::json a = nlohmann::json::array();
        for (double x : v) a.push_back(finite_or_null(x));
        return a;
      };
      nlohmann::json profiles = nlohmann::json::array();
      for (const auto& p : d.profiles) profiles.push_back(finite_array(p));
      diagnostics.push_back({{"line", line.name},
                             {"t_ms", finite_or_null(w.t_ms)},
                             {"frame_times_ms", finite_array(d.frame_times_ms)},
                             {"ds_mm", finite_or_null(d.ds_mm)},
                             {"k_per_mm", finite_array(d.spectrum.k)},
                             {"power", finite_array(d.spectrum.power)},
                             {"noise_level", finite_or_null(d.spectrum.noise_level)},
                             {"noise_sigma", finite_or_null(d.spectrum.noise_sigma)},
                             {"period_mm", finite_or_null(d.spectrum.period)},
                             {"silhouette_left_px", finite_array(d.silhouette_left_px)},
                             {"silhouette_right_px", finite_array(d.silhouette_right_px)},
                             {"profiles", std::move(profiles)}});
    }
  }
  if (!diagnostics.empty()) write_file_atomic(dir / "diagnostics.json", diagnostics.dump() + "\n");
  write_file_atomic(dir / "results.csv", results_to_csv(result));
  // results.json last: its presence means the run completed.
  write_file_atomic(dir / "results.json", results_json_text(result, shot, &provenance));
}

}  // namespace ejecta
