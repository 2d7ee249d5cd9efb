// The one reader of the project's TOML input files (shot.toml, the three kinds of scene, SITE.toml,
// the batch manifest).
//
// A reader declares its file's Schema: every table with the keys it takes. Loading a Document
// parses the text (a syntax error is "FILE:LINE:COL: TOML syntax error: ...") and checks every key
// of the file against the schema before anything is read: a key the schema does not name, or a
// table where a value belongs (or the reverse), is an InputError naming the file and the key as a
// dotted path ("shot.toml: [[lines]][2].band_pz: unknown key (did you mean band_px?)"). The
// check covers the whole file up front, so a typo is reported even in a key the reader reads only
// in some cases (a ring's keys, a plain map's) and before any error of value. Tables declared
// free-form ("*") take any key. The reader then takes values through Table's typed
// getters, which name the key, the expected type and unit, and the allowed range in every
// message; reading a key its schema does not declare is a programming error (std::logic_error).
// Schema::keys() lists what a reader accepts, for the documentation test.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <initializer_list>
#include <limits>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <toml++/toml.h>

#include "ejecta/core/error.hpp"

namespace ejecta {

// TOML allows non-ASCII characters only inside strings and comments. toml++ 3.3.0 reaches
// undefined behaviour (TOML_UNREACHABLE in is_non_ascii_horizontal_whitespace) on some of them
// elsewhere (found by fuzz/run.sh shot), so every TOML text is checked with this first.
// Throws InputError "<origin>:LINE:COL: TOML syntax error: non-ASCII character outside ...".
void check_toml_text(std::string_view text, const std::string& origin);

namespace config {

// ---------------------------------------------------------------------------------------------
// Schemas

// One table of a file: its header as written in TOML ("" for the top level, "[camera]",
// "[[lines]]", "[shot.override]" for a table inside each [[shot]]) and its value keys; the keys
// {"*"} make it free-form. Sub-tables are tables of their own whose header extends this one's.
struct TableSpec {
  std::string header;
  std::vector<std::string> keys;
};

class Schema {
 public:
  // Throws std::logic_error on a malformed header or a sub-table without its parent.
  Schema(std::initializer_list<TableSpec> tables);

  // Every accepted key, dotted: "name", "[camera].mm_per_px", "[[lines]].band_px", and
  // "[metadata].*" for a free-form table.
  std::vector<std::string> keys() const;

  struct Entry {
    std::string path;  // "camera", "lines", "shot.override"; "" for the top level
    bool array = false;
    bool free_form = false;
    std::vector<std::string> keys;
    std::string header;
  };
  const Entry* find(std::string_view path) const;  // nullptr when not declared
  const Entry& root() const { return entries_.front(); }
  const std::vector<Entry>& entries() const { return entries_; }

 private:
  std::vector<Entry> entries_;  // the top level first
};

// ---------------------------------------------------------------------------------------------
// Values

// An interval a number must lie in, each end open or closed; messages say it as "> 0", ">= 1",
// "<= 50" or "in (0, 90)", "in [0, 0.5)".
struct Range {
  double lo = -std::numeric_limits<double>::infinity();
  double hi = std::numeric_limits<double>::infinity();
  bool lo_open = false, hi_open = false;

  static Range above(double lo) { return {lo, kInf, true, false}; }                 // (lo, inf)
  static Range at_least(double lo) { return {lo, kInf, false, false}; }             // [lo, inf)
  static Range at_most(double hi) { return {-kInf, hi, false, false}; }             // (-inf, hi]
  static Range open(double lo, double hi) { return {lo, hi, true, true}; }          // (lo, hi)
  static Range closed(double lo, double hi) { return {lo, hi, false, false}; }      // [lo, hi]
  static Range closed_open(double lo, double hi) { return {lo, hi, false, true}; }  // [lo, hi)
  static Range open_closed(double lo, double hi) { return {lo, hi, true, false}; }  // (lo, hi]
  static Range positive() { return above(0.0); }
  static Range non_negative() { return at_least(0.0); }

  bool contains(double v) const;
  std::string text() const;  // "> 0", "in [0, 0.5)"; "" for any number

 private:
  static constexpr double kInf = std::numeric_limits<double>::infinity();
};

// One name of an enum's values; each enum read from a file has one table of them.
template <typename E>
struct Name {
  std::string_view name;
  E value;
};

// The name of `value` in `names` ("?" when absent).
template <typename E, std::size_t N>
constexpr std::string_view name_of(const Name<E> (&names)[N], E value) {
  for (const Name<E>& n : names)
    if (n.value == value) return n.name;
  return "?";
}

// ---------------------------------------------------------------------------------------------
// Reading

class Document;

// A table of a document (or an absent one: every key is then absent). Getters return nullopt
// when the key is absent and throw InputError when it is present but of the wrong type or out of
// range; *_or return the fallback when absent (unchecked); required_* throw "missing (required)".
// `unit` is named in messages ("expected a number (mm), got a string").
class Table {
 public:
  bool present() const { return table_ != nullptr; }
  bool has(std::string_view key) const { return node(key) != nullptr; }
  // How messages name the table: "" (top level), "[camera]", "[[lines]][2]".
  const std::string& label() const { return label_; }
  // How messages name a key of it: "name", "[camera].mm_per_px", "[[lines]][2].band_px".
  std::string where(std::string_view key) const;
  const std::string& origin() const;

  [[noreturn]] void fail(std::string_view key, const std::string& what) const;  // FILE: KEY: what
  [[noreturn]] void fail_table(const std::string& what) const;                  // FILE: TABLE: what
  // "FILE: KEY: missing (why)"; why defaults to "required".
  [[noreturn]] void missing(std::string_view key, std::string_view why = "required") const;

  std::optional<double> number(std::string_view key, Range range = {},
                               std::string_view unit = {}) const;
  double number_or(std::string_view key, double fallback, Range range = {},
                   std::string_view unit = {}) const;
  double required_number(std::string_view key, Range range = {}, std::string_view unit = {}) const;

  std::optional<std::int64_t> integer(std::string_view key, Range range = {},
                                      std::string_view unit = {}) const;
  std::int64_t integer_or(std::string_view key, std::int64_t fallback, Range range = {},
                          std::string_view unit = {}) const;
  std::int64_t required_integer(std::string_view key, Range range = {},
                                std::string_view unit = {}) const;

  std::optional<bool> boolean(std::string_view key) const;
  bool boolean_or(std::string_view key, bool fallback) const;

  std::optional<std::string> string(std::string_view key) const;
  std::string string_or(std::string_view key, std::string fallback) const;
  std::string required_string(std::string_view key) const;

  // One of the names of an enum: "expected one of "a", "b", got "c"".
  template <typename E, std::size_t N>
  std::optional<E> choice(std::string_view key, const Name<E> (&names)[N]) const {
    auto s = string(key);
    if (!s) return std::nullopt;
    for (const Name<E>& n : names)
      if (n.name == *s) return n.value;
    std::vector<std::string_view> list;
    for (const Name<E>& n : names) list.push_back(n.name);
    fail_choice(key, list, *s);
  }
  template <typename E, std::size_t N>
  E choice_or(std::string_view key, E fallback, const Name<E> (&names)[N]) const {
    return choice(key, names).value_or(fallback);
  }

  // The word `word` (nullopt, as when absent) or a number in range: shot.toml's radius = "auto".
  std::optional<double> number_or_word(std::string_view key, std::string_view word,
                                       Range range = {}, std::string_view unit = {}) const;
  // The same with an integer.
  std::optional<std::int64_t> integer_or_word(std::string_view key, std::string_view word,
                                              Range range = {}, std::string_view unit = {}) const;

  // An array of numbers, each in range; `size` 0 takes any length.
  std::optional<std::vector<double>> numbers(std::string_view key, std::size_t size = 0,
                                             Range range = {}, std::string_view unit = {}) const;
  // An array of exactly N numbers: [x, y] points, [x, y, z] positions.
  template <std::size_t N>
  std::optional<std::array<double, N>> array(std::string_view key,
                                             std::string_view unit = {}) const {
    auto v = numbers(key, N, {}, unit);
    if (!v) return std::nullopt;
    std::array<double, N> out{};
    for (std::size_t i = 0; i < N; ++i) out[i] = (*v)[i];
    return out;
  }
  // [lo, hi]: two integers with 1 <= lo <= hi <= 1000000 (a band of harmonic indices n).
  std::optional<std::array<int, 2>> index_band(std::string_view key) const;
  std::optional<std::vector<std::string>> strings(std::string_view key) const;

  // A sub-table (absent: a Table that is not present()) and the tables of an array of tables,
  // both as declared in the schema.
  Table table(std::string_view key) const;
  std::vector<Table> tables(std::string_view key) const;

  // The raw node of a key (nullptr when absent), for a reader's own forms; the key must be
  // declared like any other.
  const toml::node* node(std::string_view key) const;
  // The raw table (nullptr when absent): a free-form table's entries, an override to merge.
  const toml::table* raw() const { return table_; }

 private:
  friend class Document;
  Table(const Document* doc, const toml::table* table, const Schema::Entry* entry,
        std::string label)
      : doc_(doc), table_(table), entry_(entry), label_(std::move(label)) {}
  [[noreturn]] void fail_choice(std::string_view key, const std::vector<std::string_view>& names,
                                const std::string& got) const;
  const Schema::Entry& child(std::string_view key) const;

  const Document* doc_;
  const toml::table* table_;
  const Schema::Entry* entry_;
  std::string label_;
};

// A parsed and key-checked TOML text. Tables refer to it: keep it alive while they are used.
class Document {
 public:
  // `origin` names the file in messages.
  Document(std::string_view text, std::string origin, const Schema& schema);
  // An already parsed table (built by a caller, e.g. from keyword arguments), checked alike.
  Document(toml::table table, std::string origin, const Schema& schema);
  Document(const Document&) = delete;
  Document& operator=(const Document&) = delete;

  // Reads and parses a file (read_text's errors, then the constructor's).
  static Document load(const std::filesystem::path& file, const Schema& schema);

  Table root() const;
  const std::string& origin() const { return origin_; }
  const toml::table& toml() const { return root_; }

 private:
  friend class Table;
  std::string origin_;
  const Schema& schema_;
  toml::table root_;
};

// A file's text: InputError "FILE: is a directory (expected a file)", "FILE: cannot read (no such
// file)", "FILE: cannot read (permission denied)".
std::string read_text(const std::filesystem::path& file);

// Parses TOML text without a schema (for merging texts): syntax errors as Document's.
toml::table parse_toml(std::string_view text, const std::string& origin);

// "a string", "an integer", "an array", ... as the user wrote it in TOML.
std::string type_phrase(const toml::node& node);
// A value as the user wrote it: "\"big\"", "3", "true"; else its type_phrase.
std::string value_phrase(const toml::node& node);

// Levenshtein distance between two keys.
std::size_t edit_distance(std::string_view a, std::string_view b);

}  // namespace config
}  // namespace ejecta
