// A folder's times.csv: one time per frame, in the one-column or the file,t_ms form (frames.hpp).
#include "times_csv.hpp"

#include <cctype>
#include <charconv>
#include <cmath>
#include <fstream>
#include <optional>
#include <sstream>
#include <string>
#include <string_view>
#include <system_error>
#include <unordered_map>

#include "ejecta/core/error.hpp"

namespace ejecta {
namespace fs = std::filesystem;

namespace {

std::string_view trim(std::string_view s) {
  while (!s.empty() && std::isspace(static_cast<unsigned char>(s.front()))) s.remove_prefix(1);
  while (!s.empty() && std::isspace(static_cast<unsigned char>(s.back()))) s.remove_suffix(1);
  if (s.size() >= 2 && s.front() == '"' && s.back() == '"') s = s.substr(1, s.size() - 2);
  return s;
}

std::optional<double> parse_number(std::string_view s) {
  if (!s.empty() && s.front() == '+') s.remove_prefix(1);
  double v = 0.0;
  const auto [ptr, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
  if (ec != std::errc() || ptr != s.data() + s.size() || s.empty()) return std::nullopt;
  return v;
}

std::string number(double v) {
  std::ostringstream o;
  o << v;
  return o.str();
}

std::vector<std::string_view> split_fields(std::string_view line) {
  std::vector<std::string_view> out;
  std::size_t start = 0;
  for (;;) {
    const std::size_t comma = line.find(',', start);
    out.push_back(trim(line.substr(start, comma - start)));
    if (comma == std::string_view::npos) break;
    start = comma + 1;
  }
  return out;
}

}  // namespace

std::vector<double> read_times_csv(const fs::path& csv, const std::vector<fs::path>& files) {
  const std::string name = csv.string();
  std::ifstream in(csv);
  if (!in) throw InputError(name + ": cannot be opened");

  struct Row {
    std::size_t line;
    std::string file;  // empty in the one-column form
    double t;
  };
  std::vector<Row> rows;
  std::optional<std::size_t> columns;
  bool seen_first = false;
  std::string text;
  for (std::size_t line_no = 1; std::getline(in, text); ++line_no) {
    if (line_no == 1 && text.rfind("\xEF\xBB\xBF", 0) == 0) text.erase(0, 3);  // UTF-8 BOM
    const std::string_view line = trim(text);
    if (line.empty() || line.front() == '#') continue;
    const std::string where = name + ":" + std::to_string(line_no) + ": ";
    const auto fields = split_fields(line);
    const bool first = !seen_first;
    seen_first = true;
    if (fields.size() > 2)
      throw InputError(where + "expected `t_ms` or `file,t_ms`, found " +
                       std::to_string(fields.size()) + " fields");
    const auto t = parse_number(fields.back());
    if (!t) {
      if (first) continue;  // a header line
      throw InputError(where + "'" + std::string(fields.back()) + "' is not a time in ms");
    }
    if (!std::isfinite(*t)) throw InputError(where + "the time is not finite");
    if (columns && *columns != fields.size())
      throw InputError(where + "has " + std::to_string(fields.size()) + " fields, earlier rows " +
                       std::to_string(*columns));
    columns = fields.size();
    if (fields.size() == 2 && fields[0].empty()) throw InputError(where + "empty file name");
    rows.push_back({line_no, fields.size() == 2 ? std::string(fields[0]) : std::string(), *t});
  }
  if (in.bad()) throw InputError(name + ": read error");

  std::vector<double> times(files.size(), 0.0);
  std::vector<std::size_t> line_of(files.size(), 0);
  if (!columns || *columns == 1) {
    if (rows.size() != files.size()) {
      const std::string at = rows.empty() ? "" : ":" + std::to_string(rows.back().line);
      throw InputError(name + at + ": " + std::to_string(rows.size()) + " time rows, but the " +
                       "directory has " + std::to_string(files.size()) + " frames");
    }
    for (std::size_t i = 0; i < rows.size(); ++i) {
      times[i] = rows[i].t;
      line_of[i] = rows[i].line;
    }
  } else {
    std::unordered_map<std::string, std::size_t> index;
    for (std::size_t i = 0; i < files.size(); ++i) index.emplace(files[i].filename().string(), i);
    std::vector<bool> seen(files.size(), false);
    for (const Row& r : rows) {
      const std::string where = name + ":" + std::to_string(r.line) + ": ";
      const std::string key = fs::path(r.file).filename().string();
      const auto it = index.find(key);
      if (it == index.end()) throw InputError(where + "'" + r.file + "' is not a frame here");
      if (seen[it->second]) throw InputError(where + "a second row for '" + r.file + "'");
      seen[it->second] = true;
      times[it->second] = r.t;
      line_of[it->second] = r.line;
    }
    for (std::size_t i = 0; i < files.size(); ++i)
      if (!seen[i])
        throw InputError(name + ": no row for frame " + std::to_string(i) + " (" +
                         files[i].filename().string() + ")");
  }
  for (std::size_t i = 1; i < times.size(); ++i)
    if (!(times[i] > times[i - 1]))
      throw InputError(name + ":" + std::to_string(line_of[i]) + ": time " + number(times[i]) +
                       " ms of frame " + std::to_string(i) + " is not after frame " +
                       std::to_string(i - 1) + "'s " + number(times[i - 1]) + " ms");
  return times;
}

}  // namespace ejecta
