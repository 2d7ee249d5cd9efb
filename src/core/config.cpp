// The one TOML reader (config.hpp): schemas, the key check, typed getters, and the pre-check of
// the text that keeps toml++ away from what it cannot read.
#include "ejecta/core/config.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <system_error>

#include "ejecta/core/text.hpp"

namespace ejecta {
namespace config {
namespace {

namespace fs = std::filesystem;

bool is_free_form(const std::vector<std::string>& keys) {
  return keys.size() == 1 && keys.front() == "*";
}

// Whether `a` is `b` with a "_suffix" (a unit left out or added: height / height_mm).
bool differ_by_suffix(std::string_view a, std::string_view b) {
  if (a.size() < b.size()) std::swap(a, b);
  return !b.empty() && a.starts_with(b) && a[b.size()] == '_';
}

// The suggestion for an unknown key: the declared name nearest to it, if within two edits or
// differing by a suffix such as a unit.
std::optional<std::string> nearest(std::string_view name, const std::vector<std::string>& names) {
  std::optional<std::string> best;
  std::size_t best_distance = std::string::npos;
  for (const std::string& candidate : names) {
    const std::size_t d = edit_distance(name, candidate);
    if ((d <= 2 || differ_by_suffix(name, candidate)) && d < best_distance)
      best_distance = d, best = candidate;
  }
  return best;
}

std::string with_unit(std::string_view what, std::string_view unit) {
  std::string out(what);
  if (!unit.empty()) out += " (" + std::string(unit) + ")";
  return out;
}

bool is_array_of_tables(const toml::node& node) {
  const toml::array* a = node.as_array();
  return a && !a->empty() && a->is_array_of_tables();
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Schema

Schema::Schema(std::initializer_list<TableSpec> tables) {
  entries_.push_back({"", false, false, {}, ""});
  for (const TableSpec& spec : tables) {
    const std::string& h = spec.header;
    Entry e;
    e.header = h;
    e.keys = spec.keys;
    e.free_form = is_free_form(spec.keys);
    if (h.empty()) {
      if (e.free_form) throw std::logic_error("config: the top level cannot be free-form");
      entries_.front().keys = spec.keys;
      continue;
    }
    if (h.size() > 4 && h.starts_with("[[") && h.ends_with("]]")) {
      e.array = true;
      e.path = h.substr(2, h.size() - 4);
    } else if (h.size() > 2 && h.front() == '[' && h.back() == ']') {
      e.path = h.substr(1, h.size() - 2);
    } else {
      throw std::logic_error("config: bad table header \"" + h + "\"");
    }
    const std::size_t dot = e.path.rfind('.');
    if (dot != std::string::npos) {
      const Entry* parent = find(std::string_view(e.path).substr(0, dot));
      if (!parent || parent->free_form)
        throw std::logic_error("config: " + h + " comes before its parent table");
    }
    if (find(e.path)) throw std::logic_error("config: " + h + " declared twice");
    entries_.push_back(std::move(e));
  }
}

const Schema::Entry* Schema::find(std::string_view path) const {
  for (const Entry& e : entries_)
    if (e.path == path) return &e;
  return nullptr;
}

std::vector<std::string> Schema::keys() const {
  std::vector<std::string> out;
  for (const Entry& e : entries_) {
    for (const std::string& k : e.keys) out.push_back(e.path.empty() ? k : e.header + "." + k);
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// Range

bool Range::contains(double v) const {
  const bool above_lo = lo_open ? v > lo : v >= lo;
  const bool below_hi = hi_open ? v < hi : v <= hi;
  return above_lo && below_hi;
}

namespace {

// A bound as a user writes it: whole numbers in full ("1000000", not "1e+06").
std::string bound_text(double v) {
  if (v == std::floor(v) && std::abs(v) < 1e15) return std::to_string(static_cast<long long>(v));
  return format_number(v);
}

}  // namespace

std::string Range::text() const {
  const bool has_lo = std::isfinite(lo), has_hi = std::isfinite(hi);
  if (has_lo && has_hi)
    return std::string("in ") + (lo_open ? "(" : "[") + bound_text(lo) + ", " + bound_text(hi) +
           (hi_open ? ")" : "]");
  if (has_lo) return (lo_open ? "> " : ">= ") + bound_text(lo);
  if (has_hi) return (hi_open ? "< " : "<= ") + bound_text(hi);
  return "";
}

// ---------------------------------------------------------------------------------------------
// Phrases

std::string type_phrase(const toml::node& node) {
  switch (node.type()) {
    case toml::node_type::string:
      return "a string";
    case toml::node_type::integer:
      return "an integer";
    case toml::node_type::floating_point:
      return "a float";
    case toml::node_type::boolean:
      return "a boolean";
    case toml::node_type::array:
      return "an array";
    case toml::node_type::table:
      return "a table";
    case toml::node_type::date:
      return "a date";
    case toml::node_type::time:
      return "a time";
    case toml::node_type::date_time:
      return "a date-time";
    default:
      return "nothing";
  }
}

std::string value_phrase(const toml::node& node) {
  if (auto s = node.value_exact<std::string>()) return "\"" + *s + "\"";
  if (auto i = node.value_exact<std::int64_t>()) return std::to_string(*i);
  if (auto d = node.value_exact<double>()) return format_number(*d);
  if (auto b = node.value_exact<bool>()) return *b ? "true" : "false";
  return type_phrase(node);
}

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
// Document

toml::table parse_toml(std::string_view text, const std::string& origin) {
  try {
    check_toml_text(text, origin);
    return toml::parse(text, origin);
  } catch (const toml::parse_error& e) {
    const auto& begin = e.source().begin;
    throw InputError(one_line(origin + ":" + std::to_string(begin.line) + ":" +
                              std::to_string(begin.column) +
                              ": TOML syntax error: " + std::string(e.description())));
  }
}

std::string read_text(const fs::path& file) {
  std::error_code ec;
  if (fs::is_directory(file, ec))
    throw InputError(file.string() + ": is a directory (expected a file)");
  std::ifstream in(file, std::ios::binary);
  if (!in) {
    throw InputError(file.string() + ": cannot read (" +
                     (fs::exists(file, ec) ? "permission denied" : "no such file") + ")");
  }
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) throw InputError(file.string() + ": cannot read");
  return text.str();
}

namespace {

// How messages name a table below `parent_label` (see Table::label).
std::string child_label(const std::string& parent_label, const Schema::Entry& child,
                        std::string_view key) {
  if (parent_label.empty()) return child.array ? "[[" + child.path + "]]" : "[" + child.path + "]";
  return parent_label + "." + std::string(key);
}

std::string element_label(const std::string& array_label, std::size_t index) {
  return array_label + "[" + std::to_string(index + 1) + "]";
}

// Every key of `table` against its schema entry, depth first: the one unknown-key policy.
void check_keys(const std::string& origin, const Schema& schema, const toml::table& table,
                const Schema::Entry& entry, const std::string& label) {
  if (entry.free_form) return;
  for (const auto& [k, node] : table) {
    const std::string key(k.str());
    if (std::find(entry.keys.begin(), entry.keys.end(), key) != entry.keys.end()) continue;
    const std::string path = entry.path.empty() ? key : entry.path + "." + key;
    const Schema::Entry* child = schema.find(path);
    const std::string where = label.empty() ? key : label + "." + key;
    if (!child) {
      // The names a user may have meant: this table's keys and its sub-tables (as headers at
      // the top level, where they are written so).
      std::vector<std::string> names = entry.keys;
      std::vector<std::string> shown = entry.keys;
      for (const Schema::Entry& e : schema.entries()) {
        const std::size_t dot = e.path.rfind('.');
        const std::string parent = dot == std::string::npos ? "" : e.path.substr(0, dot);
        if (e.path.empty() || parent != entry.path) continue;
        const std::string name = e.path.substr(dot == std::string::npos ? 0 : dot + 1);
        names.push_back(name);
        shown.push_back(label.empty() ? e.header : name);
      }
      const bool is_table = node.is_table() || is_array_of_tables(node);
      std::string what = (label.empty() && node.is_table())            ? "[" + key + "]"
                         : (label.empty() && is_array_of_tables(node)) ? "[[" + key + "]]"
                                                                       : where;
      std::string message = origin + ": " + what + ": unknown " + (is_table ? "table" : "key");
      if (auto guess = nearest(key, names)) {
        const std::size_t i = std::find(names.begin(), names.end(), *guess) - names.begin();
        message += " (did you mean " + shown[i] + "?)";
      }
      throw InputError(one_line(message));
    }
    const std::string sub_label = child_label(label, *child, key);
    if (child->array) {
      const toml::array* a = node.as_array();
      if (!a || !a->is_array_of_tables())
        throw InputError(one_line(origin + ": " + where + ": expected an array of tables (" +
                                  child->header + "), got " +
                                  (a ? std::string("an array of values") : type_phrase(node))));
      for (std::size_t i = 0; i < a->size(); ++i)
        check_keys(origin, schema, *a->get(i)->as_table(), *child, element_label(sub_label, i));
    } else {
      if (!node.is_table())
        throw InputError(one_line(origin + ": " + where + ": expected a table (" + child->header +
                                  "), got " + type_phrase(node)));
      check_keys(origin, schema, *node.as_table(), *child, sub_label);
    }
  }
}

}  // namespace

Document::Document(std::string_view text, std::string origin, const Schema& schema)
    : origin_(std::move(origin)), schema_(schema), root_(parse_toml(text, origin_)) {
  check_keys(origin_, schema_, root_, schema_.root(), "");
}

Document::Document(toml::table table, std::string origin, const Schema& schema)
    : origin_(std::move(origin)), schema_(schema), root_(std::move(table)) {
  check_keys(origin_, schema_, root_, schema_.root(), "");
}

Document Document::load(const fs::path& file, const Schema& schema) {
  return Document(read_text(file), file.string(), schema);
}

Table Document::root() const {
  return Table(this, &root_, &schema_.root(), "");
}

// ---------------------------------------------------------------------------------------------
// Table

const std::string& Table::origin() const {
  return doc_->origin();
}

std::string Table::where(std::string_view key) const {
  return label_.empty() ? std::string(key) : label_ + "." + std::string(key);
}

void Table::fail(std::string_view key, const std::string& what) const {
  throw InputError(one_line(origin() + ": " + where(key) + ": " + what));
}

void Table::fail_table(const std::string& what) const {
  throw InputError(one_line(origin() + ": " + (label_.empty() ? "" : label_ + ": ") + what));
}

void Table::missing(std::string_view key, std::string_view why) const {
  fail(key, "missing (" + std::string(why) + ")");
}

void Table::fail_choice(std::string_view key, const std::vector<std::string_view>& names,
                        const std::string& got) const {
  std::string list;
  for (std::string_view n : names) list += (list.empty() ? "\"" : ", \"") + std::string(n) + "\"";
  fail(key, "expected one of " + list + ", got \"" + got + "\"");
}

const toml::node* Table::node(std::string_view key) const {
  if (!entry_->free_form &&
      std::find(entry_->keys.begin(), entry_->keys.end(), key) == entry_->keys.end())
    throw std::logic_error("config: " + where(key) + " is read but not declared in the schema");
  return table_ ? table_->get(key) : nullptr;
}

const Schema::Entry& Table::child(std::string_view key) const {
  const std::string path =
      entry_->path.empty() ? std::string(key) : entry_->path + "." + std::string(key);
  const Schema::Entry* e = doc_->schema_.find(path);
  if (!e) throw std::logic_error("config: table " + path + " is read but not declared");
  return *e;
}

Table Table::table(std::string_view key) const {
  const Schema::Entry& e = child(key);
  if (e.array) throw std::logic_error("config: " + e.header + " is an array of tables");
  const toml::node* n = table_ ? table_->get(key) : nullptr;
  return Table(doc_, n ? n->as_table() : nullptr, &e, child_label(label_, e, key));
}

std::vector<Table> Table::tables(std::string_view key) const {
  const Schema::Entry& e = child(key);
  if (!e.array) throw std::logic_error("config: " + e.header + " is not an array of tables");
  std::vector<Table> out;
  const toml::node* n = table_ ? table_->get(key) : nullptr;
  if (!n) return out;
  const std::string label = child_label(label_, e, key);
  const toml::array& a = *n->as_array();  // the document's check saw an array of tables
  for (std::size_t i = 0; i < a.size(); ++i)
    out.push_back(Table(doc_, a.get(i)->as_table(), &e, element_label(label, i)));
  return out;
}

namespace {

double checked(const Table& t, std::string_view key, const toml::node& n, Range range,
               std::string_view unit) {
  const double v = *n.value<double>();  // integers are numbers too
  if (!std::isfinite(v)) t.fail(key, "must be finite, got " + value_phrase(n));
  if (!range.contains(v))
    t.fail(key, with_unit("must be " + range.text(), unit) + ", got " + value_phrase(n));
  return v;
}

}  // namespace

std::optional<double> Table::number(std::string_view key, Range range,
                                    std::string_view unit) const {
  const toml::node* n = node(key);
  if (!n) return std::nullopt;
  if (!n->is_number()) fail(key, with_unit("expected a number", unit) + ", got " + type_phrase(*n));
  return checked(*this, key, *n, range, unit);
}

double Table::number_or(std::string_view key, double fallback, Range range,
                        std::string_view unit) const {
  return number(key, range, unit).value_or(fallback);
}

double Table::required_number(std::string_view key, Range range, std::string_view unit) const {
  if (!has(key)) missing(key);
  return *number(key, range, unit);
}

std::optional<std::int64_t> Table::integer(std::string_view key, Range range,
                                           std::string_view unit) const {
  const toml::node* n = node(key);
  if (!n) return std::nullopt;
  if (!n->is_integer())
    fail(key, with_unit("expected an integer", unit) + ", got " + type_phrase(*n));
  const std::int64_t v = *n->value_exact<std::int64_t>();
  if (!range.contains(static_cast<double>(v)))
    fail(key, with_unit("must be " + range.text(), unit) + ", got " + std::to_string(v));
  return v;
}

std::int64_t Table::integer_or(std::string_view key, std::int64_t fallback, Range range,
                               std::string_view unit) const {
  return integer(key, range, unit).value_or(fallback);
}

std::int64_t Table::required_integer(std::string_view key, Range range,
                                     std::string_view unit) const {
  if (!has(key)) missing(key);
  return *integer(key, range, unit);
}

std::optional<bool> Table::boolean(std::string_view key) const {
  const toml::node* n = node(key);
  if (!n) return std::nullopt;
  if (!n->is_boolean()) fail(key, "expected a boolean (true or false), got " + type_phrase(*n));
  return *n->value_exact<bool>();
}

bool Table::boolean_or(std::string_view key, bool fallback) const {
  return boolean(key).value_or(fallback);
}

std::optional<std::string> Table::string(std::string_view key) const {
  const toml::node* n = node(key);
  if (!n) return std::nullopt;
  if (!n->is_string()) fail(key, "expected a string, got " + type_phrase(*n));
  return *n->value_exact<std::string>();
}

std::string Table::string_or(std::string_view key, std::string fallback) const {
  auto s = string(key);
  return s ? *s : std::move(fallback);
}

std::string Table::required_string(std::string_view key) const {
  if (!has(key)) missing(key);
  return *string(key);
}

std::optional<double> Table::number_or_word(std::string_view key, std::string_view word,
                                            Range range, std::string_view unit) const {
  const toml::node* n = node(key);
  if (!n) return std::nullopt;
  const std::string expected =
      with_unit("expected \"" + std::string(word) + "\" or a number", unit) + ", got ";
  if (n->is_string()) {
    if (*n->value_exact<std::string>() == word) return std::nullopt;
    fail(key, expected + value_phrase(*n));
  }
  if (!n->is_number()) fail(key, expected + type_phrase(*n));
  return checked(*this, key, *n, range, unit);
}

std::optional<std::int64_t> Table::integer_or_word(std::string_view key, std::string_view word,
                                                   Range range, std::string_view unit) const {
  const toml::node* n = node(key);
  if (!n) return std::nullopt;
  const std::string expected =
      with_unit("expected \"" + std::string(word) + "\" or an integer", unit) + ", got ";
  if (n->is_string()) {
    if (*n->value_exact<std::string>() == word) return std::nullopt;
    fail(key, expected + value_phrase(*n));
  }
  if (!n->is_integer()) fail(key, expected + type_phrase(*n));
  return integer(key, range, unit);
}

std::optional<std::vector<double>> Table::numbers(std::string_view key, std::size_t size,
                                                  Range range, std::string_view unit) const {
  const toml::node* n = node(key);
  if (!n) return std::nullopt;
  const std::string expected =
      with_unit(size ? "expected an array of " + std::to_string(size) + " numbers"
                     : std::string("expected an array of numbers"),
                unit) +
      ", got ";
  const toml::array* a = n->as_array();
  if (!a) fail(key, expected + type_phrase(*n));
  if (size && a->size() != size) fail(key, expected + "an array of " + std::to_string(a->size()));
  std::vector<double> out;
  for (const toml::node& item : *a) {
    if (!item.is_number()) fail(key, expected + "an array holding " + type_phrase(item));
    const double v = *item.value<double>();
    if (!std::isfinite(v)) fail(key, "must be finite, got " + value_phrase(item));
    if (!range.contains(v))
      fail(key, with_unit("each must be " + range.text(), unit) + ", got " + value_phrase(item));
    out.push_back(v);
  }
  return out;
}

std::optional<std::array<int, 2>> Table::index_band(std::string_view key) const {
  const toml::node* n = node(key);
  if (!n) return std::nullopt;
  const std::string expected = "expected an array of 2 integers [lo, hi], got ";
  const toml::array* a = n->as_array();
  if (!a) fail(key, expected + type_phrase(*n));
  if (a->size() != 2) fail(key, expected + "an array of " + std::to_string(a->size()));
  for (const toml::node& item : *a) {
    if (!item.is_integer()) fail(key, expected + "an array holding " + type_phrase(item));
  }
  const std::int64_t lo = *a->get(0)->value_exact<std::int64_t>();
  const std::int64_t hi = *a->get(1)->value_exact<std::int64_t>();
  const std::string text = "[" + std::to_string(lo) + ", " + std::to_string(hi) + "]";
  if (lo < 1) fail(key, "lo must be >= 1 (n = 0 is the mean), got " + text);
  if (lo > hi) fail(key, "lo must be <= hi, got " + text);
  if (hi > 1'000'000) fail(key, "hi is implausibly large, got " + text);
  return std::array<int, 2>{static_cast<int>(lo), static_cast<int>(hi)};
}

std::optional<std::vector<std::string>> Table::strings(std::string_view key) const {
  const toml::node* n = node(key);
  if (!n) return std::nullopt;
  const std::string expected = "expected an array of strings, got ";
  const toml::array* a = n->as_array();
  if (!a) fail(key, expected + type_phrase(*n));
  std::vector<std::string> out;
  for (const toml::node& item : *a) {
    if (!item.is_string()) fail(key, expected + "an array holding " + type_phrase(item));
    out.push_back(*item.value_exact<std::string>());
  }
  return out;
}

}  // namespace config

// ---------------------------------------------------------------------------------------------
// The text's pre-check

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

}  // namespace ejecta
