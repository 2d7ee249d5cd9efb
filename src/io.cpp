// Stage 7 — io: shot.toml in (validated), results.json / results.csv / a table out.
//
// Every message names the shot.toml as given and the key, on one line:
//   "shots/a/shot.toml: [camera] mm_per_px: expected a number, got a string".
//
// Keys beyond CONTRACT.md (ours; each documented where it is read below):
//   [frames]   first_index, last_index, stride           -> Shot::range
//   [camera]   principal_px                               -> Shot::principal_px (nullopt = centre)
//   [curtain]  half_angle_deg (45), limb_threshold (0.999)
//   [[lines]]  band_px (1: the paper's single row; an odd K averages K rows in azimuth,
//              analysis.hpp), band_noise ("noise_band", the paper's; "rows"; "psf"); a
//              ring instead of from_px / to_px: ring_px, center_px (impact_px), height_mm, samples
//              (512), fit_band ([10, 80]), noise_band ([3N/8, N/2]); the camera then looks down
//              (analysis.hpp "Rings"); during_ms ([first, last]: the frames a line sees)
//   [camera]   pitch_deg = 90: the view from above (position_mm z > 0 instead of y < 0)
//   [analysis] psf_sigma_px, optical_depth ([background, opaque] counts), interpolation,
//              sampling, resampling, taper, detrend, arc_correction, fit ("weighted", the
//              default: weighted by each harmonic's scatter, noise levels fitted;
//              "least_squares", the paper's; "robust", "log_linear",
//              "whittle": the Whittle likelihood with its own significance test, analysis.hpp)
//   [metadata] free keys (strings, numbers, booleans) kept as strings in Shot::metadata
#include "ejecta/io.hpp"
#include "toml_support.hpp"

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

#include "ejecta/error.hpp"

namespace ejecta {
namespace {

namespace fs = std::filesystem;

// ---------------------------------------------------------------------------------------------
// Small helpers

std::string value_phrase(const toml::node& node) {
  if (auto s = node.value_exact<std::string>()) return "\"" + *s + "\"";
  if (auto i = node.value_exact<std::int64_t>()) return std::to_string(*i);
  if (auto d = node.value_exact<double>()) return format_number(*d);
  if (auto b = node.value_exact<bool>()) return *b ? "true" : "false";
  return toml_type_phrase(node);
}

// Levenshtein distance, for "did you mean" on unknown keys.
std::size_t edit_distance(std::string_view a, std::string_view b) {
  std::vector<std::size_t> row(b.size() + 1);
  for (std::size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (std::size_t i = 1; i <= a.size(); ++i) {
    std::size_t diagonal = row[0];
    row[0] = i;
    for (std::size_t j = 1; j <= b.size(); ++j) {
      const std::size_t up = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diagonal + (a[i - 1] == b[j - 1] ? 0 : 1)});
      diagonal = up;
    }
  }
  return row[b.size()];
}

// ---------------------------------------------------------------------------------------------
// A table of the shot.toml with its known keys: typed accessors that throw InputError naming the
// file and the key, and warnings for every key that is not known.

class Section {
 public:
  Section(std::string origin, const toml::table* table, std::string label,
          std::initializer_list<std::string_view> known, std::vector<std::string>* warnings)
      : origin_(std::move(origin)), table_(table), label_(std::move(label)), known_(known) {
    if (!table_) return;
    for (const auto& [key, node] : *table_) {
      const std::string_view name = key.str();
      if (std::find(known_.begin(), known_.end(), name) != known_.end()) continue;
      unknown_.emplace_back(name);
      if (!warnings) continue;
      std::string where =
          label_.empty() ? (node.is_table() ? "[" + std::string(name) + "]" : std::string(name))
                         : label_ + " " + std::string(name);
      std::string note = "ignored";
      if (auto guess = closest_known(name)) note += "; did you mean " + *guess + "?";
      warnings->push_back(origin_ + ": unknown key " + where + " (" + note + ")");
    }
  }

  bool has(std::string_view key) const { return node(key) != nullptr; }

  [[noreturn]] void fail(std::string_view key, const std::string& what) const {
    throw InputError(one_line(origin_ + ": " + where(key) + ": " + what));
  }

  [[noreturn]] void missing(std::string_view key) const {
    std::string what = "missing (required)";
    if (!unknown_.empty()) {
      what += "; unknown key(s) here:";
      for (const auto& u : unknown_) what += " " + u;
    }
    fail(key, what);
  }

  const toml::node* node(std::string_view key) const { return table_ ? table_->get(key) : nullptr; }

  std::optional<double> number(std::string_view key) const {
    const toml::node* n = node(key);
    if (!n) return std::nullopt;
    if (!n->is_number()) fail(key, "expected a number, got " + toml_type_phrase(*n));
    const double v = *n->value<double>();  // integers are accepted where numbers are expected
    if (!std::isfinite(v)) fail(key, "must be finite, got " + value_phrase(*n));
    return v;
  }

  double required_number(std::string_view key) const {
    if (!has(key)) missing(key);
    return *number(key);
  }

  // Range checks: "must be > 0, got -1".
  double positive(std::string_view key, double v) const {
    if (!(v > 0.0)) fail(key, "must be > 0, got " + format_number(v));
    return v;
  }

  std::optional<std::int64_t> integer(std::string_view key) const {
    const toml::node* n = node(key);
    if (!n) return std::nullopt;
    if (!n->is_integer()) fail(key, "expected an integer, got " + toml_type_phrase(*n));
    return *n->value_exact<std::int64_t>();
  }

  std::optional<std::string> string(std::string_view key) const {
    const toml::node* n = node(key);
    if (!n) return std::nullopt;
    if (!n->is_string()) fail(key, "expected a string, got " + toml_type_phrase(*n));
    return *n->value_exact<std::string>();
  }

  std::optional<bool> boolean(std::string_view key) const {
    const toml::node* n = node(key);
    if (!n) return std::nullopt;
    if (!n->is_boolean()) fail(key, "expected a boolean (true or false), got " + toml_type_phrase(*n));
    return *n->value_exact<bool>();
  }

  // An array of `size` finite numbers.
  std::optional<std::vector<double>> numbers(std::string_view key, std::size_t size) const {
    const toml::node* n = node(key);
    if (!n) return std::nullopt;
    const std::string expected = "expected an array of " + std::to_string(size) + " numbers, got ";
    const toml::array* array = n->as_array();
    if (!array) fail(key, expected + toml_type_phrase(*n));
    if (array->size() != size) fail(key, expected + "an array of " + std::to_string(array->size()));
    std::vector<double> out;
    for (const toml::node& item : *array) {
      if (!item.is_number()) fail(key, expected + "an array holding " + toml_type_phrase(item));
      const double v = *item.value<double>();
      if (!std::isfinite(v)) fail(key, "must be finite, got " + value_phrase(item));
      out.push_back(v);
    }
    return out;
  }

  std::optional<cv::Point2d> point(std::string_view key) const {
    auto v = numbers(key, 2);
    if (!v) return std::nullopt;
    return cv::Point2d((*v)[0], (*v)[1]);
  }

  // [lo, hi] indices n of k_n, inclusive; 1 <= lo <= hi.
  std::optional<Band> band(std::string_view key) const {
    const toml::node* n = node(key);
    if (!n) return std::nullopt;
    const std::string expected = "expected an array of 2 integers [lo, hi], got ";
    const toml::array* array = n->as_array();
    if (!array) fail(key, expected + toml_type_phrase(*n));
    if (array->size() != 2) fail(key, expected + "an array of " + std::to_string(array->size()));
    for (const toml::node& item : *array) {
      if (!item.is_integer()) fail(key, expected + "an array holding " + toml_type_phrase(item));
    }
    const std::int64_t lo = *array->get(0)->value_exact<std::int64_t>();
    const std::int64_t hi = *array->get(1)->value_exact<std::int64_t>();
    const std::string text = "[" + std::to_string(lo) + ", " + std::to_string(hi) + "]";
    if (lo < 1) fail(key, "lo must be >= 1 (n = 0 is the mean), got " + text);
    if (lo > hi) fail(key, "lo must be <= hi, got " + text);
    if (hi > 1'000'000) fail(key, "hi is implausibly large, got " + text);
    return Band{static_cast<int>(lo), static_cast<int>(hi)};
  }

  // One of a fixed set of strings.
  template <typename T>
  std::optional<T> choice(std::string_view key,
                          std::initializer_list<std::pair<std::string_view, T>> options) const {
    auto s = string(key);
    if (!s) return std::nullopt;
    std::string list;
    for (const auto& [name, value] : options) {
      if (name == *s) return value;
      list += (list.empty() ? "\"" : ", \"") + std::string(name) + "\"";
    }
    fail(key, "expected one of " + list + ", got \"" + *s + "\"");
  }

  const toml::table* table() const { return table_; }
  const std::string& label() const { return label_; }

 private:
  std::string where(std::string_view key) const {
    return label_.empty() ? std::string(key) : label_ + " " + std::string(key);
  }

  std::optional<std::string> closest_known(std::string_view name) const {
    std::optional<std::string> best;
    std::size_t best_distance = 3;  // suggest only near misses (<= 2 edits)
    for (std::string_view k : known_) {
      const std::size_t d = edit_distance(name, k);
      if (d < best_distance) best_distance = d, best = std::string(k);
    }
    return best;
  }

  std::string origin_;
  const toml::table* table_;
  std::string label_;
  std::vector<std::string_view> known_;
  std::vector<std::string> unknown_;
};

// The table under `key` of the document (nullptr when absent); an error when it is not a table.
const toml::table* sub_table(const std::string& origin, const toml::table& root,
                             std::string_view key) {
  const toml::node* n = root.get(key);
  if (!n) return nullptr;
  if (!n->is_table()) {
    throw InputError(origin + ": " + std::string(key) + ": expected a table ([" + std::string(key) +
                     "]), got " + toml_type_phrase(*n));
  }
  return n->as_table();
}

bool ends_with_cine(const fs::path& p) {
  std::string ext = p.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return std::tolower(c); });
  return ext == ".cine";
}

// ---------------------------------------------------------------------------------------------
// Names for the settings block of results.json

const char* interpolation_name(Interpolation m) {
  switch (m) {
    case Interpolation::Nearest:
      return "nearest";
    case Interpolation::Linear:
      return "linear";
    case Interpolation::Cubic:
      return "cubic";
    case Interpolation::Lanczos:
      return "lanczos";
  }
  return "?";
}

const char* fit_method_name(FitMethod m) {
  switch (m) {
    case FitMethod::LeastSquares:
      return "least_squares";
    case FitMethod::Robust:
      return "robust";
    case FitMethod::LogLinear:
      return "log_linear";
    case FitMethod::Whittle:
      return "whittle";
    case FitMethod::Weighted:
      return "weighted";
  }
  return "?";
}

const std::initializer_list<std::pair<std::string_view, Interpolation>> kInterpolations = {
    {"cubic", Interpolation::Cubic},
    {"linear", Interpolation::Linear},
    {"nearest", Interpolation::Nearest},
    {"lanczos", Interpolation::Lanczos}};

// A ring line ([[lines]] ring_px, analysis.hpp "Rings"): the image circle about center_px (default
// the camera's impact_px), seen by a perspective camera looking straight down (pitch_deg = 90:
// only then is an image circle one height circle on the curtain), at the curtain's height
// height_mm (the view from above cannot tell it); 512 samples by default (the particle
// analysis' boxes) and its own bands. The camera is parsed before the lines.
void parse_ring(const Section& s, const Shot& shot, bool impact_given, LineSpec& line) {
  const Camera& c = shot.camera;
  if (c.projection != Projection::Perspective || c.pitch_deg != 90.0)
    s.fail("ring_px", "a ring needs the view from above ([camera] projection = \"perspective\" "
                      "with pitch_deg = 90): a side view sees no height circle as a circle");
  for (const char* key : {"from_px", "to_px"})
    if (s.has(key)) s.fail(key, "a ring (ring_px) takes no " + std::string(key));
  line.ring_px = s.positive("ring_px", *s.number("ring_px"));
  if (auto p = s.point("center_px")) line.center_px = *p;
  else if (impact_given) line.center_px = c.impact_px;
  else s.fail("center_px", "missing, and [camera] gives no impact_px to default to");
  if (!s.has("height_mm")) s.missing("height_mm");
  line.ring_height_mm = *s.number("height_mm");
  line.samples = 512;
  line.fit_band = s.band("fit_band");
  line.noise_band = s.band("noise_band");
}

// After samples and band_px: the ring's bands within N/2 and its inner band ring of positive radius.
void check_ring_band(const Section& s, const LineSpec& line) {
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

}  // namespace

// -----------------------------------------------------------------------------------------------
// shot.toml

Shot parse_shot(const std::string& toml_text, const fs::path& origin_path,
                std::vector<std::string>* warnings) {
  const std::string origin = origin_path.string();
  toml::table root;
  try {
    check_toml_text(toml_text, origin);
    root = toml::parse(toml_text, origin);
  } catch (const toml::parse_error& e) {
    const auto& begin = e.source().begin;
    throw InputError(one_line(origin + ":" + std::to_string(begin.line) + ":" +
                              std::to_string(begin.column) +
                              ": TOML syntax error: " + std::string(e.description())));
  }

  // Relative paths are relative to the shot.toml's folder; the default name is that folder's.
  const fs::path folder = fs::absolute(origin_path).lexically_normal().parent_path();
  Shot shot;
  shot.config_path = origin_path;

  const Section top(
      origin, &root, "",
      {"name", "frames", "target", "camera", "curtain", "lines", "analysis", "metadata"}, warnings);
  if (!top.has("name") && folder.filename().empty()) {
    top.fail("name", "missing, and the shot.toml's folder has no name to default to");
  }
  shot.name = top.string("name").value_or(folder.filename().string());
  if (shot.name.empty() || shot.name == "." || shot.name == ".." ||
      shot.name.find_first_of("/\\") != std::string::npos) {
    top.fail("name",
             "must be a plain name (it names the results folder), got \"" + shot.name + "\"");
  }

  // [frames]
  {
    const Section s(origin, sub_table(origin, root, "frames"), "[frames]",
                    {"source", "interval_ms", "first_ms", "first_index", "last_index", "stride"},
                    warnings);
    if (!s.has("source")) s.missing("source");
    const std::string source = *s.string("source");
    if (source.empty()) s.fail("source", "must not be empty");
    shot.source = fs::path(source).is_absolute() ? fs::path(source) : folder / source;
    shot.source = shot.source.lexically_normal();
    // A .cine file records its frame rate and trigger time; other sources need both keys.
    const bool from_source = ends_with_cine(shot.source);
    if (!from_source && !s.has("interval_ms")) s.missing("interval_ms");
    if (!from_source && !s.has("first_ms")) s.missing("first_ms");
    if (auto v = s.number("interval_ms")) shot.interval_ms = s.positive("interval_ms", *v);
    shot.first_ms = s.number("first_ms");
    // Ours: which frames of the source to use (0-based indices, last included).
    if (auto v = s.integer("first_index")) {
      if (*v < 0) s.fail("first_index", "must be >= 0, got " + std::to_string(*v));
      shot.range.first_index = static_cast<std::size_t>(*v);
    }
    if (auto v = s.integer("last_index")) {
      if (*v < static_cast<std::int64_t>(shot.range.first_index)) {
        s.fail("last_index", "must be >= first_index (" + std::to_string(shot.range.first_index) +
                                 "), got " + std::to_string(*v));
      }
      shot.range.last_index = static_cast<std::size_t>(*v);
    }
    if (auto v = s.integer("stride")) {
      if (*v < 1) s.fail("stride", "must be >= 1, got " + std::to_string(*v));
      shot.range.stride = static_cast<std::size_t>(*v);
    }
  }

  // [target]
  {
    const Section s(origin, sub_table(origin, root, "target"), "[target]",
                    {"crater_diameter_mm", "gravity_m_s2"}, warnings);
    shot.crater_diameter_mm =
        s.positive("crater_diameter_mm", s.required_number("crater_diameter_mm"));
    if (auto g = s.number("gravity_m_s2")) shot.gravity_m_s2 = s.positive("gravity_m_s2", *g);
  }

  // [camera]
  bool impact_given = false;  // a ring's centre defaults to it
  {
    const Section s(origin, sub_table(origin, root, "camera"), "[camera]",
                    {"projection", "mm_per_px", "impact_px", "focal_px", "principal_px",
                     "position_mm", "pitch_deg"},
                    warnings);
    Camera& c = shot.camera;
    c.projection = s.choice<Projection>("projection", {{"orthographic", Projection::Orthographic},
                                                       {"perspective", Projection::Perspective}})
                       .value_or(Projection::Orthographic);
    const bool ortho = c.projection == Projection::Orthographic;
    // The orthographic camera needs its scale and the impact point's pixel; the perspective
    // camera is placed by position_mm in the world frame, whose origin is the impact point.
    if (ortho && !s.has("mm_per_px")) s.missing("mm_per_px");
    if (ortho && !s.has("impact_px")) s.missing("impact_px");
    if (auto v = s.number("mm_per_px")) c.mm_per_px = s.positive("mm_per_px", *v);
    if (auto p = s.point("impact_px")) {
      c.impact_px = *p;
      impact_given = true;
    }
    if (!ortho) {
      if (!s.has("focal_px")) s.missing("focal_px");
      if (!s.has("position_mm")) s.missing("position_mm");
    }
    if (auto v = s.number("focal_px")) c.focal_px = s.positive("focal_px", *v);
    shot.principal_px = s.point("principal_px");
    if (shot.principal_px) c.principal_px = *shot.principal_px;
    // Ours: pitch_deg = 90 exactly is the view from above (straight down, image up = +y), for
    // rings ([[lines]] ring_px); otherwise the camera sits on the -y side looking along +y.
    if (auto v = s.number("pitch_deg")) {
      if (!(std::abs(*v) < 90.0) && *v != 90.0)
        s.fail("pitch_deg",
               "must be in (-90, 90), or 90 (the view from above), got " + format_number(*v));
      c.pitch_deg = *v;
    }
    if (auto v = s.numbers("position_mm", 3)) {
      c.position_mm = Vec3((*v)[0], (*v)[1], (*v)[2]);
      if (!ortho && c.pitch_deg == 90.0) {
        if (!((*v)[2] > 0.0))
          s.fail("position_mm", "z must be > 0 (a camera looking down from above the target), got " +
                                    format_number((*v)[2]));
      } else if (!ortho && !((*v)[1] < 0.0)) {
        s.fail("position_mm",
               "y must be < 0 (the camera is on the -y side looking along +y), got " +
                   format_number((*v)[1]));
      }
    }
  }

  // [curtain]
  {
    const Section s(origin, sub_table(origin, root, "curtain"), "[curtain]",
                    {"radius", "half_angle_deg", "limb_threshold"}, warnings);
    if (const toml::node* n = s.node("radius")) {
      if (n->is_string()) {
        if (*n->value_exact<std::string>() != "auto") {
          s.fail("radius", "expected \"auto\" or a number (mm), got " + value_phrase(*n));
        }
      } else if (n->is_number()) {
        shot.radius_mm = s.positive("radius", *s.number("radius"));
      } else {
        s.fail("radius", "expected \"auto\" or a number (mm), got " + toml_type_phrase(*n));
      }
    }
    // Ours: the cone's opening half-angle from vertical (METHOD.md 1: about 45 deg).
    if (auto v = s.number("half_angle_deg")) {
      if (!(*v > 0.0 && *v < 90.0)) {
        s.fail("half_angle_deg", "must be in (0, 90), got " + format_number(*v));
      }
      shot.analysis.half_angle_deg = *v;
    }
    // Ours: |x|/R at or beyond which a sample counts as at the limb (METHOD.md 2: 0.999).
    if (auto v = s.number("limb_threshold")) {
      if (!(*v > 0.0 && *v <= 1.0)) {
        s.fail("limb_threshold", "must be in (0, 1], got " + format_number(*v));
      }
      shot.analysis.arc.limb_threshold = *v;
    }
  }

  // [[lines]]
  {
    const toml::node* n = root.get("lines");
    if (!n) throw InputError(origin + ": [[lines]]: missing (at least one line is required)");
    const toml::array* array = n->as_array();
    if (!array || !array->is_array_of_tables()) {
      throw InputError(origin + ": lines: expected an array of tables ([[lines]]), got " +
                       (array ? std::string("an array of values") : toml_type_phrase(*n)));
    }
    if (array->empty()) throw InputError(origin + ": [[lines]]: at least one line is required");
    for (std::size_t i = 0; i < array->size(); ++i) {
      const Section s(origin, array->get(i)->as_table(), "[[lines]] #" + std::to_string(i + 1),
                      {"name", "from_px", "to_px", "samples", "band_px", "band_noise", "ring_px",
                       "center_px", "height_mm", "fit_band", "noise_band", "during_ms"},
                      warnings);
      LineSpec line;
      line.name = s.string("name").value_or("line" + std::to_string(i + 1));
      if (line.name.empty()) s.fail("name", "must not be empty");
      for (const LineSpec& other : shot.lines) {
        if (other.name == line.name) s.fail("name", "\"" + line.name + "\" is used by two lines");
      }
      if (s.has("ring_px")) {
        parse_ring(s, shot, impact_given, line);
      } else {
        for (const char* key : {"center_px", "height_mm", "fit_band", "noise_band"})
          if (s.has(key)) s.fail(key, "is a ring's key: give ring_px too, or leave it out");
        if (!s.has("from_px")) s.missing("from_px");
        if (!s.has("to_px")) s.missing("to_px");
        line.from_px = *s.point("from_px");
        line.to_px = *s.point("to_px");
        if (line.from_px == line.to_px) s.fail("to_px", "equals from_px (a line needs a length)");
      }
      if (auto v = s.integer("samples")) {
        if (*v < 8) s.fail("samples", "must be >= 8, got " + std::to_string(*v));
        if (*v > 1'000'000) s.fail("samples", "must be <= 1000000, got " + std::to_string(*v));
        line.samples = static_cast<int>(*v);
      }
      // Ours: the height in pixels of a band of rows centred on the line, averaged in azimuth
      // (analysis.hpp); odd, so the rows sit at whole-pixel offsets about the line's own.
      if (auto v = s.integer("band_px")) {
        if (*v < 1)
          s.fail("band_px", "must be >= 1 (1 = the single line), got " + std::to_string(*v));
        if (*v % 2 == 0)
          s.fail("band_px", "must be odd (rows centred on the line), got " + std::to_string(*v));
        if (*v > 100'001) s.fail("band_px", "must be <= 100001, got " + std::to_string(*v));
        line.band_px = static_cast<int>(*v);
      }
      // Ours: "noise_band" (the paper's), "rows" (from the band's own rows) or "psf" (the noise's
      // colour through the PSF and the line's own sampling), analysis.hpp.
      if (auto v = s.choice<BandNoise>("band_noise", {{"noise_band", BandNoise::NoiseBand},
                                                      {"rows", BandNoise::Rows},
                                                      {"psf", BandNoise::Psf}})) {
        if (*v == BandNoise::Rows && line.band_px < 11) {
          s.fail("band_noise",
                 "\"rows\" needs band_px >= 11 (two groups of 5 rows), got band_px = " +
                     std::to_string(line.band_px));
        }
        line.band_noise = *v;
      }
      if (line.is_ring()) check_ring_band(s, line);
      // Ours: the frames this line sees, [first, last] ms inclusive (a ring placed for one
      // snapshot's curtain sees that snapshot only).
      if (auto v = s.numbers("during_ms", 2)) {
        if (!((*v)[0] <= (*v)[1]))
          s.fail("during_ms", "must be [first, last] with first <= last, got [" +
                                  format_number((*v)[0]) + ", " + format_number((*v)[1]) + "]");
        line.during_ms = std::pair((*v)[0], (*v)[1]);
      }
      shot.lines.push_back(line);
    }
  }

  // [analysis]
  {
    const Section s(
        origin, sub_table(origin, root, "analysis"), "[analysis]",
        {"start_ms", "window_ms", "noise_band", "fit_band", "psf_sigma_px", "optical_depth",
         "interpolation", "sampling", "resampling", "taper", "detrend", "arc_correction", "fit"},
        warnings);
    AnalysisOptions& a = shot.analysis;
    a.start_ms = s.number("start_ms");
    if (auto v = s.number("window_ms")) a.window_ms = s.positive("window_ms", *v);
    if (auto b = s.band("noise_band")) a.noise_band = *b;
    if (auto b = s.band("fit_band")) a.fit_band = *b;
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
      const std::string n_half = std::to_string(shortest / 2);
      const auto band_text = [](Band b) {
        return "[" + std::to_string(b.lo) + ", " + std::to_string(b.hi) + "]";
      };
      if (a.noise_band.lo > shortest / 2) {
        warnings->push_back(origin + ": [analysis] noise_band: " + band_text(a.noise_band) +
                            " lies beyond N/2 = " + n_half +
                            " of the shortest line: no noise is subtracted");
      } else if (a.noise_band.hi > shortest / 2) {
        warnings->push_back(origin + ": [analysis] noise_band: " + band_text(a.noise_band) +
                            " is clipped to N/2 = " + n_half + " of the shortest line");
      }
      if (a.fit_band.hi > shortest / 2) {
        warnings->push_back(origin + ": [analysis] fit_band: " + band_text(a.fit_band) +
                            " is clipped to N/2 = " + n_half + " of the shortest line");
      }
    }
    // Ours: Gaussian blur of the optics, in pixels; its term is removed from B (METHOD.md 3).
    if (auto v = s.number("psf_sigma_px")) {
      if (*v < 0.0) s.fail("psf_sigma_px", "must be >= 0, got " + format_number(*v));
      a.psf_sigma_px = *v;
    }
    // Ours: [background, opaque] counts; profiles of optical depth (profile.hpp).
    if (auto v = s.numbers("optical_depth", 2)) {
      if ((*v)[0] == (*v)[1])
        s.fail("optical_depth",
               "[background, opaque] counts must differ, got " + format_number((*v)[0]) + " twice");
      a.optical_depth = AnalysisOptions::Levels{(*v)[0], (*v)[1]};
    }
    // Ours: the interpolation of both steps (image sampling and arc-length resampling); the
    // keys sampling / resampling override one step each.
    if (auto m = s.choice<Interpolation>("interpolation", kInterpolations)) {
      a.profile.sampling = a.profile.resampling = *m;
    }
    if (auto m = s.choice<Interpolation>("sampling", kInterpolations)) a.profile.sampling = *m;
    if (auto m = s.choice<Interpolation>("resampling", kInterpolations)) a.profile.resampling = *m;
    // Ours: spectrum options (the paper uses neither).
    if (auto t = s.choice<Taper>("taper", {{"none", Taper::None}, {"hann", Taper::Hann}})) {
      a.spectrum.taper = *t;
    }
    if (auto b = s.boolean("detrend")) a.spectrum.detrend = *b;
    // Ours: false treats the pixels as evenly spaced in s (to show what the correction does).
    if (auto b = s.boolean("arc_correction")) a.arc_correction = *b;
    // A band's rows are brought to common azimuths through the arc mapping: without it the rows
    // have no common coordinate.
    if (!a.arc_correction) {
      for (std::size_t i = 0; i < shot.lines.size(); ++i) {
        if (shot.lines[i].band_px > 1) {
          throw InputError(one_line(origin + ": [[lines]] #" + std::to_string(i + 1) +
                                    " band_px: " + std::to_string(shot.lines[i].band_px) +
                                    " needs [analysis] arc_correction = true"));
        }
      }
    }
    // Ours: the fit method (METHOD.md 4: least squares on P is the paper's; the default is the
    // weighted fit, analysis.hpp "The fit").
    if (auto f = s.choice<FitMethod>("fit", {{"least_squares", FitMethod::LeastSquares},
                                             {"robust", FitMethod::Robust},
                                             {"log_linear", FitMethod::LogLinear},
                                             {"whittle", FitMethod::Whittle},
                                             {"weighted", FitMethod::Weighted}})) {
      a.fit.method = *f;
    }
  }

  // [metadata]: ours, free keys (velocity_km_s, grain_um, material, ...) kept as text.
  if (const toml::table* meta = sub_table(origin, root, "metadata")) {
    for (const auto& [key, node] : *meta) {
      const std::string name(key.str());
      if (auto s = node.value_exact<std::string>()) {
        shot.metadata[name] = *s;
      } else if (node.is_number() || node.is_boolean()) {
        shot.metadata[name] = value_phrase(node);
      } else if (warnings) {
        warnings->push_back(origin + ": [metadata] " + name + ": " + toml_type_phrase(node) +
                            " is not kept (only strings, numbers and booleans)");
      }
    }
  }
  return shot;
}

Shot load_shot(const fs::path& shot_toml, std::vector<std::string>* warnings) {
  std::error_code ec;
  if (fs::is_directory(shot_toml, ec)) {
    throw InputError(shot_toml.string() + ": is a directory (expected a shot.toml file)");
  }
  std::ifstream in(shot_toml, std::ios::binary);
  if (!in) {
    throw InputError(shot_toml.string() + ": cannot read (" +
                     (fs::exists(shot_toml, ec) ? "permission denied" : "no such file") + ")");
  }
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) throw InputError(shot_toml.string() + ": cannot read");
  return parse_shot(text.str(), shot_toml, warnings);
}

// -----------------------------------------------------------------------------------------------
// Results

std::string one_line(std::string text) {
  for (char& c : text) {
    if (c == '\n' || c == '\r' || c == '\t') c = ' ';
  }
  while (!text.empty() && text.back() == ' ') text.pop_back();
  return text;
}

void check_toml_text(std::string_view text, const std::string& origin) {
  enum class In { Code, Comment, Basic, Literal, MultiBasic, MultiLiteral };
  In in = In::Code;
  int line = 1, col = 0;
  // toml++ reads a value that starts like a number or a date (a digit, + or -) up to the next
  // space, line break, comma, bracket or '#', testing every character for (non-ASCII)
  // whitespace, quotes included (found by fuzz/run.sh shot: `a = 1'\u00e9'`). Such a token holds
  // no string, whatever quotes it has. A value starts after '=', ',' or an array's '['; a '['
  // first on a line outside brackets is a table header.
  bool in_number = false;
  char last = '\n';          // the last character of code (not of strings or comments)
  bool last_header = false;  // `last` is a table header's '['
  bool line_start = true;    // no code yet on this line
  int depth = 0;             // open arrays and inline tables
  for (std::size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    ++col;
    if (c == '\n') {
      ++line;
      col = 0;
      if (in == In::Comment || in == In::Basic || in == In::Literal) in = In::Code;
      in_number = false;
      line_start = true;
      continue;
    }
    const auto starts = [&](std::string_view what) { return text.substr(i, what.size()) == what; };
    if (in == In::Code && in_number) {
      if (c == ' ' || c == '\t' || c == '\r' || c == ',' || c == ']' || c == '}' || c == '#') {
        in_number = false;  // and c is read as code below
      } else if (static_cast<unsigned char>(c) >= 0x80) {
        throw InputError(origin + ":" + std::to_string(line) + ":" + std::to_string(col) +
                         ": TOML syntax error: non-ASCII character in a number or date");
      } else {
        continue;
      }
    }
    if (in == In::Code && c != ' ' && c != '\t' && c != '\r') {
      // (A digit after a digit and a space: the time of a date-time written with a space.)
      const bool value_start = last == '=' || last == ',' || (last == '[' && !last_header) ||
                               (last >= '0' && last <= '9' && c >= '0' && c <= '9' &&
                                (text[i - 1] == ' ' || text[i - 1] == '\t'));
      if (value_start && ((c >= '0' && c <= '9') || c == '+' || c == '-')) in_number = true;
      if (c == '[') {
        last_header = depth == 0 && (line_start || (last == '[' && last_header));
        if (!last_header) ++depth;
      } else {
        last_header = false;
        if (c == '{') ++depth;
        if ((c == ']' || c == '}') && depth > 0) --depth;
      }
      if (c != '#') last = c;
      line_start = false;
    }
    switch (in) {
      case In::Code:
        if (static_cast<unsigned char>(c) >= 0x80)
          throw InputError(origin + ":" + std::to_string(line) + ":" + std::to_string(col) +
                           ": TOML syntax error: non-ASCII character outside a string or comment");
        if (c == '#') {
          in = In::Comment;
        } else if (starts("\"\"\"")) {
          in = In::MultiBasic;
          i += 2;
          col += 2;
        } else if (starts("'''")) {
          in = In::MultiLiteral;
          i += 2;
          col += 2;
        } else if (c == '"') {
          in = In::Basic;
        } else if (c == '\'') {
          in = In::Literal;
        }
        break;
      case In::Basic:
      case In::MultiBasic:
        if (c == '\\') {
          // toml++ 3.3.0 tests what follows a backslash in a multi-line string for non-ASCII
          // whitespace and reaches the same TOML_UNREACHABLE (io.hpp; found by fuzz/run.sh
          // shot): refused when the first character after the backslash and any ASCII
          // whitespace is non-ASCII.
          std::size_t j = i + 1;
          while (in == In::MultiBasic && j < text.size() &&
                 (text[j] == ' ' || text[j] == '\t' || text[j] == '\r' || text[j] == '\n')) {
            ++j;
          }
          if (in == In::MultiBasic && j < text.size() &&
              static_cast<unsigned char>(text[j]) >= 0x80)
            throw InputError(origin + ":" + std::to_string(line) + ":" + std::to_string(col) +
                             ": TOML syntax error: non-ASCII character after a backslash in a "
                             "multi-line string");
          if (i + 1 < text.size() && text[i + 1] != '\n') {  // escaped: part of the string
            ++i;
            ++col;
          }
        } else if (in == In::Basic && c == '"') {
          in = In::Code;
        } else if (in == In::MultiBasic && starts("\"\"\"")) {
          in = In::Code;
          i += 2;
          col += 2;
        }
        break;
      case In::Literal:
        if (c == '\'') in = In::Code;
        break;
      case In::MultiLiteral:
        if (starts("'''")) {
          in = In::Code;
          i += 2;
          col += 2;
        }
        break;
      case In::Comment:
        break;
    }
  }
}

std::string format_number(double v) {
  char buffer[64];
  auto [end, ec] = std::to_chars(buffer, buffer + sizeof buffer, v);
  if (ec != std::errc()) return std::to_string(v);
  return std::string(buffer, end);
}

std::string csv_field(const std::string& s) {
  if (s.find_first_of(",\"\n\r") == std::string::npos) return s;
  std::string out = "\"";
  for (char c : s) {
    if (c == '"') out += '"';
    out += c;
  }
  return out + "\"";
}

std::string csv_number(const std::optional<double>& v) {
  return v && std::isfinite(*v) ? format_number(*v) : std::string();
}

nlohmann::json finite_or_null(double value) {
  return std::isfinite(value) ? nlohmann::json(value) : nlohmann::json(nullptr);
}

namespace {

// results.json as a JSON value of type Json: nlohmann::json (keys sorted) or nlohmann::ordered_json
// (keys in CONTRACT.md's order, for the file people read).
template <typename Json>
Json build_results_json(const AnalysisResult& result, const Shot& shot) {
  using json = Json;
  auto finite_or_null = [](double v) { return std::isfinite(v) ? json(v) : json(nullptr); };
  auto optional_json = [&](const std::optional<double>& v) {
    return v ? finite_or_null(*v) : json(nullptr);
  };
  auto point_json = [&](cv::Point2d p) {
    return json::array({finite_or_null(p.x), finite_or_null(p.y)});
  };
  json out;
  out["shot"] = result.shot.empty() ? shot.name : result.shot;
  out["tau_ms"] = finite_or_null(result.tau_ms);
  out["lines"] = json::array();
  for (const LineResult& line : result.lines) {
    json jl;
    jl["name"] = line.name;
    if (line.spec.is_ring()) {
      // A ring (analysis.hpp "Rings"): no ends; its circle, height and bands instead.
      jl["from_px"] = nullptr;
      jl["to_px"] = nullptr;
      jl["ring_px"] = finite_or_null(*line.spec.ring_px);
      jl["center_px"] = point_json(line.spec.center_px);
      jl["height_mm"] = finite_or_null(line.spec.ring_height_mm);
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
      jw["t_ms"] = finite_or_null(w.t_ms);
      jw["t_over_tau"] = finite_or_null(w.t_over_tau);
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
      if (w.significance) jw["significance"] = finite_or_null(*w.significance);
      if (w.averages) jw["averages"] = finite_or_null(*w.averages);
      if (w.noise_averages) jw["noise_averages"] = finite_or_null(*w.noise_averages);
      jl["windows"].push_back(std::move(jw));
    }
    out["lines"].push_back(std::move(jl));
  }

  out["tool"] = {{"name", "ejecta"}, {"version", EJECTA_VERSION}};

  // What produced these numbers, so a results.json can be re-run or compared.
  const AnalysisOptions& a = shot.analysis;
  const Camera& c = shot.camera;
  json camera = {
      {"projection", c.projection == Projection::Orthographic ? "orthographic" : "perspective"}};
  if (c.projection == Projection::Orthographic) {
    camera["mm_per_px"] = finite_or_null(c.mm_per_px);
    camera["impact_px"] = point_json(c.impact_px);
  } else {
    camera["focal_px"] = finite_or_null(c.focal_px);
    camera["principal_px"] = shot.principal_px ? point_json(*shot.principal_px) : json("centre");
    camera["position_mm"] = {finite_or_null(c.position_mm[0]), finite_or_null(c.position_mm[1]),
                             finite_or_null(c.position_mm[2])};
    camera["pitch_deg"] = finite_or_null(c.pitch_deg);
  }
  json frames = {{"source", shot.source.string()},
                 {"interval_ms", shot.interval_ms ? finite_or_null(*shot.interval_ms)
                                                  : finite_or_null(result.interval_ms)},
                 {"first_ms",
                  shot.first_ms ? finite_or_null(*shot.first_ms) : finite_or_null(result.first_ms)},
                 {"frames_read", result.frames_read},
                 {"first_index", shot.range.first_index},
                 {"last_index", shot.range.last_index ? json(*shot.range.last_index) : json()},
                 {"stride", shot.range.stride}};
  out["settings"] = {{"frames", frames},
                     {"crater_diameter_mm", finite_or_null(shot.crater_diameter_mm)},
                     {"gravity_m_s2", finite_or_null(shot.gravity_m_s2)},
                     {"camera", camera},
                     {"radius", shot.radius_mm ? finite_or_null(*shot.radius_mm) : json("auto")},
                     {"half_angle_deg", finite_or_null(a.half_angle_deg)},
                     {"limb_threshold", finite_or_null(a.arc.limb_threshold)},
                     {"start_ms", optional_json(a.start_ms)},
                     {"window_ms", finite_or_null(a.window_ms)},
                     {"noise_band", {a.noise_band.lo, a.noise_band.hi}},
                     {"fit_band", {a.fit_band.lo, a.fit_band.hi}},
                     {"psf_sigma_px", finite_or_null(a.psf_sigma_px)},
                     {"optical_depth", a.optical_depth ? json::array({a.optical_depth->background,
                                                                      a.optical_depth->opaque})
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

nlohmann::json results_to_json(const AnalysisResult& result, const Shot& shot) {
  return build_results_json<nlohmann::json>(result, shot);
}

std::string results_json_text(const AnalysisResult& result, const Shot& shot) {
  return build_results_json<nlohmann::ordered_json>(result, shot).dump(2) + "\n";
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

void write_file_atomic(const fs::path& path, const std::string& content) {
  // A unique temporary name in the same directory (rename is atomic only within a filesystem).
  static std::atomic<unsigned> counter{0};
  const fs::path dir = path.has_parent_path() ? path.parent_path() : fs::path(".");
  const fs::path temp = dir / ("." + path.filename().string() + ".tmp-" +
                               std::to_string(::getpid()) + "-" + std::to_string(counter++));
  auto failure = [&](const std::string& what, int err) {
    std::error_code ignored;
    fs::remove(temp, ignored);
    return InputError(path.string() + ": cannot write (" + what + ": " + std::strerror(err) + ")");
  };

  const int fd = ::open(temp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd < 0) throw InputError(path.string() + ": cannot write (" + std::strerror(errno) + ")");
  const char* data = content.data();
  std::size_t left = content.size();
  while (left > 0) {
    const ssize_t n = ::write(fd, data, left);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const int err = errno;
      ::close(fd);
      throw failure("write", err);
    }
    data += n;
    left -= static_cast<std::size_t>(n);
  }
  // On disk before the rename, so a crash leaves the old file or the new, never a torn one.
  if (::fsync(fd) != 0) {
    const int err = errno;
    ::close(fd);
    throw failure("fsync", err);
  }
  if (::close(fd) != 0) throw failure("close", errno);
  std::error_code ec;
  fs::rename(temp, path, ec);
  if (ec) throw failure("rename", ec.value());
}

std::size_t remove_stale_temporaries(const fs::path& dir) {
  std::size_t removed = 0;
  std::error_code ec;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    // write_file_atomic's names: "." + file name + ".tmp-" + pid + "-" + counter.
    const std::string name = it->path().filename().string();
    const auto tag = name.rfind(".tmp-");
    if (name.size() < 2 || name[0] != '.' || tag == std::string::npos || tag == 0) continue;
    const std::string_view rest = std::string_view(name).substr(tag + 5);
    const auto dash = rest.find('-');
    if (dash == std::string_view::npos || dash == 0 || dash + 1 == rest.size()) continue;
    const std::string_view pid_text = rest.substr(0, dash), counter = rest.substr(dash + 1);
    auto digits = [](std::string_view t) {
      return std::all_of(t.begin(), t.end(), [](char c) { return c >= '0' && c <= '9'; });
    };
    long pid = 0;
    const auto [end_pid, pid_err] =
        std::from_chars(pid_text.data(), pid_text.data() + pid_text.size(), pid);
    if (!digits(pid_text) || !digits(counter) || pid_err != std::errc() || pid <= 0 ||
        pid > std::numeric_limits<pid_t>::max()) {
      continue;
    }
    // Only a writer that no longer exists: a live one (this process included) renames its file
    // in a moment. EPERM means alive but someone else's.
    if (::kill(static_cast<pid_t>(pid), 0) == 0 || errno != ESRCH) continue;
    std::error_code rm;
    if (it->is_regular_file(rm) && fs::remove(it->path(), rm)) ++removed;
  }
  return removed;
}

void remove_results(const fs::path& dir) {
  std::error_code ec;
  for (const char* name : {"results.json", "results.csv", "diagnostics.json"}) fs::remove(dir / name, ec);
  remove_stale_temporaries(dir);
}

void write_results(const AnalysisResult& result, const Shot& shot, const fs::path& dir) {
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
  write_file_atomic(dir / "results.json", results_json_text(result, shot));
}

}  // namespace ejecta
