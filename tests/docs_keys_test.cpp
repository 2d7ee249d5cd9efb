// The reference pages of the input files (docs/shot-toml.md, scene-toml.md, site-toml.md,
// manifest.md) against the readers: every key a reader accepts is documented, and every key
// documented is accepted. And every input file shipped in the repository holds only keys its
// reader accepts.
//
// A page is read by the convention written at its top: "<!-- keys: KIND -->" starts the keys of
// one kind of file; under a "## [table]", "## [[table]]" or "## Top level" heading, each row of
// a markdown table whose first cell is a key in backticks documents that key ("*": any key of a
// free-form table). Other headings end a table's rows.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "ejecta/analysis/rays.hpp"
#include "ejecta/core/config.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/dem/scene.hpp"
#include "ejecta/io/batch.hpp"
#include "ejecta/io/io.hpp"
#include "ejecta/render/particle_render.hpp"
#include "ejecta/render/render.hpp"

namespace {

namespace fs = std::filesystem;

const fs::path kSource = EJECTA_SOURCE_DIR;

// The documented keys of each kind on a page, dotted as config::Schema::keys() writes them.
std::map<std::string, std::set<std::string>> documented_keys(const std::string& page) {
  static const std::regex kind_marker(R"(^<!-- keys: (.+) -->\s*$)");
  static const std::regex table_heading(R"(^## (\[\[?[A-Za-z0-9_.]+\]\]?)\s*$)");
  static const std::regex key_row(R"(^\| `([^`]+)` \|)");
  std::map<std::string, std::set<std::string>> keys;
  std::istringstream in(page);
  std::string line, kind;
  std::optional<std::string> table;  // nullopt: not under a table's heading
  std::smatch m;
  while (std::getline(in, line)) {
    if (std::regex_match(line, m, kind_marker)) {
      kind = m[1];
      table.reset();
    } else if (line.starts_with("#")) {
      if (std::regex_match(line, m, table_heading))
        table = m[1];
      else if (line == "## Top level")
        table = "";
      else
        table.reset();
    } else if (table && !kind.empty() && std::regex_search(line, m, key_row)) {
      keys[kind].insert(table->empty() ? std::string(m[1]) : *table + "." + std::string(m[1]));
    }
  }
  return keys;
}

std::string read(const fs::path& file) {
  std::ifstream in(file);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

// The first ```toml block after each kind's marker: the page's example of that kind.
std::map<std::string, std::string> examples(const std::string& page) {
  static const std::regex kind_marker(R"(^<!-- keys: (.+) -->\s*$)");
  std::map<std::string, std::string> out;
  std::istringstream in(page);
  std::string line, kind;
  bool inside = false;
  std::smatch m;
  while (std::getline(in, line)) {
    if (std::regex_match(line, m, kind_marker)) {
      kind = m[1];
    } else if (!inside && line == "```toml" && !kind.empty() && !out.count(kind)) {
      inside = true;
      out[kind];
    } else if (inside && line == "```") {
      inside = false;
    } else if (inside) {
      out[kind] += line + "\n";
    }
  }
  return out;
}

struct Kind {
  const char* page;  // under docs/
  const char* name;  // its "<!-- keys: NAME -->"
  std::vector<std::string> (*accepted)();
  void (*parse)(const std::string& text);  // reads a file of this kind
};

const fs::path kExampleDir = fs::temp_directory_path() / "ejecta_docs_keys_test";

const Kind kKinds[] = {
    {"shot-toml.md", "shot.toml", ejecta::shot_toml_keys,
     [](const std::string& t) { ejecta::parse_shot(t, kExampleDir / "GB100_2" / "shot.toml"); }},
    {"scene-toml.md", "synthetic scene", ejecta::render_scene_keys,
     [](const std::string& t) { ejecta::parse_render_scene(t, kExampleDir / "scene.toml"); }},
    {"scene-toml.md", "particle scene", ejecta::particle_scene_keys,
     [](const std::string& t) { ejecta::parse_particle_scene(t, kExampleDir / "scene.toml"); }},
    {"scene-toml.md", "DEM scene", ejecta::dem::scene_keys,
     [](const std::string& t) { ejecta::dem::parse_scene(t, kExampleDir / "scene.toml"); }},
    {"site-toml.md", "SITE.toml", ejecta::site_keys,
     [](const std::string& t) { ejecta::parse_site(t, kExampleDir / "site.toml"); }},
    // The manifest's globs match no file here: only its keys are checked (below).
    {"manifest.md", "manifest", ejecta::manifest_keys,
     [](const std::string& t) {
       fs::create_directories(kExampleDir);
       std::ofstream(kExampleDir / "batch.toml") << t;
       ejecta::load_manifest(kExampleDir / "batch.toml");
     }},
};

// Whether an InputError's message is about the file's keys (rather than, say, a missing file).
bool about_keys(const std::string& what) {
  for (const char* phrase :
       {"unknown key", "unknown table", "expected a table", "expected an array of tables"})
    if (what.find(phrase) != std::string::npos) return true;
  return false;
}

// The keys in `a` that are not in `b`, on one line.
std::string missing_from(const std::set<std::string>& a, const std::set<std::string>& b) {
  std::string out;
  for (const std::string& k : a)
    if (!b.count(k)) out += (out.empty() ? "" : ", ") + k;
  return out;
}

}  // namespace

TEST(DocsKeys, EveryAcceptedKeyIsDocumentedAndNothingElse) {
  for (const Kind& kind : kKinds) {
    const fs::path page = kSource / "docs" / kind.page;
    ASSERT_TRUE(fs::exists(page)) << page;
    const auto documented = documented_keys(read(page));
    ASSERT_TRUE(documented.count(kind.name))
        << page << " has no <!-- keys: " << kind.name << " -->";
    const std::vector<std::string> list = kind.accepted();
    const std::set<std::string> accepted(list.begin(), list.end());
    ASSERT_EQ(accepted.size(), list.size()) << kind.name << ": a key declared twice";
    const std::set<std::string>& docs = documented.at(kind.name);
    EXPECT_EQ(missing_from(accepted, docs), "")
        << kind.name << ": accepted by the reader but not documented in docs/" << kind.page;
    EXPECT_EQ(missing_from(docs, accepted), "")
        << kind.name << ": documented in docs/" << kind.page << " but not accepted by the reader";
  }
}

// Each page's example of each kind is a file its reader takes as it is.
TEST(DocsKeys, TheExamplesRead) {
  for (const Kind& kind : kKinds) {
    const auto found = examples(read(kSource / "docs" / kind.page));
    ASSERT_TRUE(found.count(kind.name)) << "docs/" << kind.page << ": no example of " << kind.name;
    try {
      kind.parse(found.at(kind.name));
    } catch (const ejecta::InputError& e) {
      const bool manifest = std::string(kind.name) == "manifest";
      EXPECT_TRUE(manifest && !about_keys(e.what())) << kind.name << " example: " << e.what();
    }
  }
  fs::remove_all(kExampleDir);
}

// The page parser itself: a row outside a table heading, or of another kind, does not count.
TEST(DocsKeys, ThePageConventionIsReadAsWritten) {
  const std::string page =
      "<!-- keys: a -->\n# Title\n| `ignored` | x |\n## Top level\n| key | type |\n|---|---|\n"
      "| `name` | string |\n## [camera]\n| `mm_per_px` | number |\n## Notes\n| `not_a_key` | x |\n"
      "## [[lines]]\n| `band_px` | integer |\n## [metadata]\n| `*` | any |\n<!-- keys: b -->\n"
      "## [shot.override]\n| `*` | any |\n";
  const auto keys = documented_keys(page);
  EXPECT_EQ(keys.at("a"), (std::set<std::string>{"name", "[camera].mm_per_px", "[[lines]].band_px",
                                                 "[metadata].*"}));
  EXPECT_EQ(keys.at("b"), (std::set<std::string>{"[shot.override].*"}));
}

// Every input file of the repository holds only keys its reader accepts (other errors, such as
// a map file that is not there, do not matter here: the key check runs before anything is read).
TEST(DocsKeys, ShippedInputFilesHoldOnlyAcceptedKeys) {
  std::vector<fs::path> files;
  for (const char* dir : {"scenes", "sites", "data_synthetic", "tests/data", "fuzz/corpus/shot"}) {
    if (!fs::exists(kSource / dir)) continue;
    for (const auto& e : fs::recursive_directory_iterator(kSource / dir))
      if (e.is_regular_file() &&
          (e.path().extension() == ".toml" || std::string(dir) == "fuzz/corpus/shot"))
        files.push_back(e.path());
  }
  ASSERT_GT(files.size(), 15u);
  for (const fs::path& file : files) {
    const std::string rel = fs::relative(file, kSource).string();
    std::string kind;
    try {
      if (rel.starts_with("sites/")) {
        kind = "site";
        ejecta::load_site(file);
      } else if (rel.starts_with("scenes/")) {
        const toml::table root = ejecta::config::parse_toml(read(file), file.string());
        if (root.contains("particles")) {
          kind = "particle scene";
          ejecta::load_particle_scene(file);
        } else if (root.contains("pattern") || root.contains("image")) {
          kind = "synthetic scene";
          ejecta::load_render_scene(file);
        } else {
          kind = "DEM scene";
          ejecta::dem::load_scene(file);
        }
      } else {
        kind = "shot.toml";
        ejecta::load_shot(file);
      }
    } catch (const ejecta::InputError& e) {
      EXPECT_FALSE(about_keys(e.what())) << rel << " (" << kind << "): " << e.what();
    }
  }
}
