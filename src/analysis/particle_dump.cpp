// Particle snapshots and the LIGGGHTS `dump custom` reader, plain or gzip (particles.hpp).
#include <zlib.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include "ejecta/analysis/particles.hpp"
#include "ejecta/core/error.hpp"

namespace ejecta {

namespace fs = std::filesystem;

void Snapshot::add(std::int64_t id_, int type_, double x_, double y_, double z_, double vx_,
                   double vy_, double vz_, double radius_) {
  id.push_back(id_);
  type.push_back(type_);
  x.push_back(x_);
  y.push_back(y_);
  z.push_back(z_);
  vx.push_back(vx_);
  vy.push_back(vy_);
  vz.push_back(vz_);
  radius.push_back(radius_);
}

namespace {

// The whole file, inflated when it is gzip (zlib reads plain files through the same calls).
std::string read_all(const fs::path& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) throw InputError(path.string() + ": no such file");
  if (fs::is_directory(path, ec)) throw InputError(path.string() + ": is a directory, not a dump");
  gzFile file = gzopen(path.c_str(), "rb");
  if (!file) throw InputError(path.string() + ": cannot open");
  gzbuffer(file, 1 << 17);
  std::string text;
  std::vector<char> buffer(1 << 17);
  for (;;) {
    const int n = gzread(file, buffer.data(), static_cast<unsigned>(buffer.size()));
    if (n <= 0) break;
    text.append(buffer.data(), static_cast<std::size_t>(n));
  }
  int err = Z_OK;
  const std::string message = gzerror(file, &err);
  const int close = gzclose(file);
  if (err != Z_OK || close != Z_OK) {
    // Z_BUF_ERROR: the gzip stream stops in the middle (a file cut short).
    const bool cut = err == Z_BUF_ERROR || close == Z_BUF_ERROR;
    throw InputError(path.string() + ": cannot read: " +
                     (cut               ? std::string("compressed data ends early (truncated file)")
                      : message.empty() ? std::string("read error")
                                        : message));
  }
  return text;
}

bool is_space(char c) {
  return c == ' ' || c == '\t' || c == '\r' || c == '\f' || c == '\v';
}

std::string_view trim(std::string_view s) {
  while (!s.empty() && is_space(s.front())) s.remove_prefix(1);
  while (!s.empty() && is_space(s.back())) s.remove_suffix(1);
  return s;
}

void split(std::string_view s, std::vector<std::string_view>& out) {
  out.clear();
  std::size_t i = 0;
  while (i < s.size()) {
    while (i < s.size() && is_space(s[i])) ++i;
    const std::size_t start = i;
    while (i < s.size() && !is_space(s[i])) ++i;
    if (i > start) out.push_back(s.substr(start, i - start));
  }
}

bool parse_double(std::string_view s, double& value) {
  if (!s.empty() && s.front() == '+') s.remove_prefix(1);
  const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), value);
  return ec == std::errc() && end == s.data() + s.size() && std::isfinite(value);
}

template <class Int>
bool parse_int(std::string_view s, Int& value) {
  if (!s.empty() && s.front() == '+') s.remove_prefix(1);
  const auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), value);
  return ec == std::errc() && end == s.data() + s.size();
}

std::string shorten(std::string_view s) {
  s = trim(s);
  return s.size() > 60 ? std::string(s.substr(0, 57)) + "..." : std::string(s);
}

// Lines of a text with their 1-based numbers; messages name "origin:line".
class LineReader {
 public:
  LineReader(std::string_view text, const std::string& origin) : text_(text), origin_(origin) {}

  // The next line (without its end), or nullopt at the end of the text.
  std::optional<std::string_view> next() {
    if (pos_ >= text_.size()) return std::nullopt;
    const std::size_t end = text_.find('\n', pos_);
    const std::size_t stop = end == std::string_view::npos ? text_.size() : end;
    std::string_view line = text_.substr(pos_, stop - pos_);
    pos_ = end == std::string_view::npos ? text_.size() : end + 1;
    ++line_;
    return line;
  }

  // The next line that is not blank, or nullopt at the end.
  std::optional<std::string_view> next_nonblank() {
    while (auto line = next()) {
      if (!trim(*line).empty()) return line;
    }
    return std::nullopt;
  }

  [[noreturn]] void fail(const std::string& what, int line = -1) const {
    throw InputError(origin_ + ":" + std::to_string(line < 0 ? line_ : line) + ": " + what);
  }

  // The next line; at the end of the text, an error saying what was expected.
  std::string_view require(const std::string& expected) {
    auto line = next();
    if (!line) {
      ++line_;
      fail("file ends where " + expected + " was expected (truncated?)");
    }
    return *line;
  }

  // The item name after "ITEM:" on the next line, which must be an ITEM line.
  std::string_view require_item(const std::string& expected) {
    const std::string_view line = trim(require("'ITEM: " + expected + "'"));
    if (line.substr(0, 5) != "ITEM:") {
      fail("expected 'ITEM: " + expected + "', got '" + shorten(line) + "'");
    }
    return trim(line.substr(5));
  }

  int line() const { return line_; }

 private:
  std::string_view text_;
  const std::string& origin_;
  std::size_t pos_ = 0;
  int line_ = 0;
};

bool starts_with(std::string_view s, std::string_view prefix) {
  return s.substr(0, prefix.size()) == prefix;
}

// Column indices of the quantities we read; -1 when absent.
struct Columns {
  int id = -1, type = -1, x = -1, y = -1, z = -1, vx = -1, vy = -1, vz = -1, radius = -1,
      diameter = -1;
  int count = 0;
  std::string names;              // as written, for messages
  std::vector<std::string> name;  // each column's name
};

Columns parse_columns(std::string_view spec, LineReader& reader) {
  std::vector<std::string_view> names;
  split(spec, names);
  Columns c;
  c.count = static_cast<int>(names.size());
  bool scaled = false;
  for (int i = 0; i < c.count; ++i) {
    const std::string_view n = names[i];
    c.name.emplace_back(n);
    if (i) c.names += ' ';
    c.names += n;
    int* slot = nullptr;
    if (n == "id")
      slot = &c.id;
    else if (n == "type")
      slot = &c.type;
    else if (n == "x" || n == "xu")
      slot = &c.x;
    else if (n == "y" || n == "yu")
      slot = &c.y;
    else if (n == "z" || n == "zu")
      slot = &c.z;
    else if (n == "vx")
      slot = &c.vx;
    else if (n == "vy")
      slot = &c.vy;
    else if (n == "vz")
      slot = &c.vz;
    else if (n == "radius")
      slot = &c.radius;
    else if (n == "diameter")
      slot = &c.diameter;
    else if (n == "xs" || n == "ys" || n == "zs" || n == "xsu" || n == "ysu" || n == "zsu")
      scaled = true;
    if (!slot) continue;
    if (*slot >= 0) reader.fail("column '" + std::string(n) + "' appears twice in 'ITEM: ATOMS'");
    *slot = i;
  }
  std::string missing;
  const std::pair<int, const char*> required[] = {{c.x, "x"},   {c.y, "y"},   {c.z, "z"},
                                                  {c.vx, "vx"}, {c.vy, "vy"}, {c.vz, "vz"}};
  for (const auto& [index, name] : required) {
    if (index < 0) missing += std::string(missing.empty() ? "" : " ") + name;
  }
  if (!missing.empty()) {
    reader.fail("'ITEM: ATOMS' lacks column(s) " + missing + " (needs x y z vx vy vz" +
                (scaled ? ", unscaled: dump x y z, not xs ys zs)" : ")"));
  }
  return c;
}

}  // namespace

std::vector<Snapshot> parse_dump(std::string_view text, const std::string& origin,
                                 const DumpReadOptions& options) {
  LineReader reader(text, origin);
  std::vector<Snapshot> snapshots;
  std::vector<std::string_view> tokens;
  for (;;) {
    auto first = reader.next_nonblank();
    if (!first) break;
    std::string_view line = trim(*first);
    if (!starts_with(line, "ITEM:")) {
      reader.fail("expected 'ITEM: TIMESTEP', got '" + shorten(line) + "'" +
                  (snapshots.empty() ? "" : " (more atom lines than NUMBER OF ATOMS?)"));
    }
    std::string_view item = trim(line.substr(5));
    // Optional blocks LAMMPS may write before the timestep.
    while (item == "UNITS" || item == "TIME") {
      reader.require("the value of ITEM: " + std::string(item));
      item = reader.require_item("TIMESTEP");
    }
    if (item != "TIMESTEP")
      reader.fail("expected 'ITEM: TIMESTEP', got 'ITEM: " + shorten(item) + "'");

    Snapshot snap;
    snap.source = origin;
    {
      const std::string_view value = trim(reader.require("the timestep"));
      if (!parse_int(value, snap.step))
        reader.fail("timestep '" + shorten(value) + "' is not an integer");
    }
    if (reader.require_item("NUMBER OF ATOMS") != "NUMBER OF ATOMS") {
      reader.fail("expected 'ITEM: NUMBER OF ATOMS'");
    }
    std::int64_t count = 0;
    {
      const std::string_view value = trim(reader.require("the number of atoms"));
      if (!parse_int(value, count) || count < 0) {
        reader.fail("number of atoms '" + shorten(value) + "' is not a non-negative integer");
      }
    }
    if (!starts_with(reader.require_item("BOX BOUNDS"), "BOX BOUNDS")) {
      reader.fail("expected 'ITEM: BOX BOUNDS'");
    }
    for (int axis = 0; axis < 3; ++axis) {
      const std::string_view value = reader.require("a box bounds line");
      split(value, tokens);
      // Two numbers, or three for a triclinic box (the tilt factor, ignored).
      if (tokens.size() != 2 && tokens.size() != 3) {
        reader.fail("box bounds line needs 2 numbers (lo hi), got " +
                    std::to_string(tokens.size()));
      }
      double lo = 0.0, hi = 0.0;
      if (!parse_double(tokens[0], lo) || !parse_double(tokens[1], hi)) {
        reader.fail("box bounds '" + shorten(value) + "' are not finite numbers");
      }
      if (lo > hi) reader.fail("box bounds lo > hi");
      snap.box_lo[axis] = lo;
      snap.box_hi[axis] = hi;
    }
    const std::string_view atoms = reader.require_item("ATOMS");
    if (!starts_with(atoms, "ATOMS")) reader.fail("expected 'ITEM: ATOMS ...'");
    const Columns c = parse_columns(atoms.substr(5), reader);

    const auto n = static_cast<std::size_t>(count);
    for (auto* v : {&snap.x, &snap.y, &snap.z, &snap.vx, &snap.vy, &snap.vz, &snap.radius}) {
      v->reserve(n);
    }
    snap.id.reserve(n);
    snap.type.reserve(n);
    std::vector<double> values(static_cast<std::size_t>(c.count));
    for (std::size_t i = 0; i < n; ++i) {
      auto data = reader.next();
      if (!data) {
        reader.fail("file ends after " + std::to_string(i) + " of " + std::to_string(n) +
                        " atoms of timestep " + std::to_string(snap.step) + " (truncated?)",
                    reader.line() + 1);
      }
      split(*data, tokens);
      if (static_cast<int>(tokens.size()) != c.count) {
        reader.fail("expected " + std::to_string(c.count) + " values (" + c.names + "), got " +
                    std::to_string(tokens.size()));
      }
      std::int64_t id = static_cast<std::int64_t>(i) + 1;
      int type = options.default_type;
      for (int j = 0; j < c.count; ++j) {
        if (j == c.id || j == c.type) continue;
        if (j != c.x && j != c.y && j != c.z && j != c.vx && j != c.vy && j != c.vz &&
            j != c.radius && j != c.diameter) {
          continue;  // a column we do not use: not checked
        }
        if (!parse_double(tokens[j], values[j])) {
          reader.fail(c.name[j] + " '" + shorten(tokens[j]) + "' (column " + std::to_string(j + 1) +
                      ") is not a finite number");
        }
      }
      if (c.id >= 0 && !parse_int(tokens[c.id], id)) {
        reader.fail("id '" + shorten(tokens[c.id]) + "' is not an integer");
      }
      if (c.type >= 0 && !parse_int(tokens[c.type], type)) {
        reader.fail("type '" + shorten(tokens[c.type]) + "' is not an integer");
      }
      const double radius = c.radius >= 0     ? values[c.radius]
                            : c.diameter >= 0 ? 0.5 * values[c.diameter]
                                              : options.default_radius_m;
      snap.add(id, type, values[c.x], values[c.y], values[c.z], values[c.vx], values[c.vy],
               values[c.vz], radius);
    }
    snapshots.push_back(std::move(snap));
  }
  if (snapshots.empty()) throw InputError(origin + ": no 'ITEM: TIMESTEP' found (empty dump?)");
  return snapshots;
}

std::vector<Snapshot> read_dump(const fs::path& path, const DumpReadOptions& options) {
  return parse_dump(read_all(path), path.string(), options);
}

}  // namespace ejecta
