// The configuration reader (config.hpp): the key check, the typed getters and their messages.
#include "ejecta/core/config.hpp"
#include "ejecta/analysis/rays.hpp"
#include "ejecta/dem/scene.hpp"
#include "ejecta/io/batch.hpp"
#include "ejecta/render/particle_render.hpp"
#include "ejecta/render/render.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>

#include <stdexcept>
#include <string>

namespace {

namespace fs = std::filesystem;
using ejecta::InputError;
using ejecta::config::Document;
using ejecta::config::Range;
using ejecta::config::Schema;
using ejecta::config::Table;

const Schema& schema() {
  static const Schema s = {
      {"", {"name", "count"}},
      {"[camera]", {"mm_per_px", "impact_px", "projection", "flag", "label"}},
      {"[[lines]]", {"name", "band_px", "band_noise", "fit_band"}},
      {"[metadata]", {"*"}},
      {"[[shot]]", {"path"}},
      {"[shot.override]", {"*"}},
  };
  return s;
}

// The message of the InputError that loading `text` throws ("no error" when it loads).
std::string load_error(const std::string& text) {
  try {
    const Document doc(text, "dir/file.toml", schema());
  } catch (const InputError& e) {
    return e.what();
  }
  return "no error";
}

// The message of the InputError that `read` throws on the loaded text.
template <typename Read>
std::string read_error(const std::string& text, Read read) {
  try {
    const Document doc(text, "dir/file.toml", schema());
    read(doc.root());
  } catch (const InputError& e) {
    return e.what();
  }
  return "no error";
}

TEST(ConfigSchema, ListsEveryKeyDotted) {
  const std::vector<std::string> expected = {"name",
                                             "count",
                                             "[camera].mm_per_px",
                                             "[camera].impact_px",
                                             "[camera].projection",
                                             "[camera].flag",
                                             "[camera].label",
                                             "[[lines]].name",
                                             "[[lines]].band_px",
                                             "[[lines]].band_noise",
                                             "[[lines]].fit_band",
                                             "[metadata].*",
                                             "[[shot]].path",
                                             "[shot.override].*"};
  EXPECT_EQ(schema().keys(), expected);
}

TEST(ConfigSchema, RefusesMalformedDeclarations) {
  EXPECT_THROW(Schema({{"camera", {"a"}}}), std::logic_error);                 // no brackets
  EXPECT_THROW(Schema({{"[a.b]", {"x"}}}), std::logic_error);                  // parent missing
  EXPECT_THROW(Schema({{"[a]", {"x"}}, {"[a]", {"y"}}}), std::logic_error);    // twice
  EXPECT_THROW(Schema({{"[a]", {"*"}}, {"[a.b]", {"y"}}}), std::logic_error);  // under free-form
}

TEST(ConfigDocument, UnknownKeysAreErrorsWithTheNearMiss) {
  EXPECT_EQ(load_error("nmae = \"x\"\n"), "dir/file.toml: nmae: unknown key (did you mean name?)");
  EXPECT_EQ(load_error("[camera]\nmm_per_pix = 1.0\n"),
            "dir/file.toml: [camera].mm_per_pix: unknown key (did you mean mm_per_px?)");
  EXPECT_EQ(load_error("[[lines]]\nname = \"a\"\n[[lines]]\nband_pz = 3\n"),
            "dir/file.toml: [[lines]][2].band_pz: unknown key (did you mean band_px?)");
  // A unit left out is a near miss however many letters it has.
  EXPECT_EQ(load_error("[camera]\nmm_per = 1.0\n"),
            "dir/file.toml: [camera].mm_per: unknown key (did you mean mm_per_px?)");
  // No suggestion when nothing declared is within two edits.
  EXPECT_EQ(load_error("[camera]\nvelocity = 3\n"),
            "dir/file.toml: [camera].velocity: unknown key");
  // Tables are suggested as they are written.
  EXPECT_EQ(load_error("[camrea]\nmm_per_px = 1.0\n"),
            "dir/file.toml: [camrea]: unknown table (did you mean [camera]?)");
  EXPECT_EQ(load_error("[[line]]\nname = \"a\"\n"),
            "dir/file.toml: [[line]]: unknown table (did you mean [[lines]]?)");
}

TEST(ConfigDocument, TablesMustBeTablesAndArraysArrays) {
  EXPECT_EQ(load_error("camera = 3\n"),
            "dir/file.toml: camera: expected a table ([camera]), got an integer");
  EXPECT_EQ(
      load_error("lines = [1, 2]\n"),
      "dir/file.toml: lines: expected an array of tables ([[lines]]), got an array of values");
  EXPECT_EQ(load_error("[lines]\nname = \"a\"\n"),
            "dir/file.toml: lines: expected an array of tables ([[lines]]), got a table");
}

TEST(ConfigDocument, FreeFormTablesTakeAnyKey) {
  EXPECT_EQ(load_error("[metadata]\nvelocity_km_s = 6.2\nmaterial = \"sand\"\n"
                       "nested = { a = 1, b = [1, 2] }\n[metadata.deeper]\nx = true\n"),
            "no error");
  EXPECT_EQ(load_error("[[shot]]\npath = \"a\"\n[shot.override.analysis]\nwindow_ms = 20.0\n"
                       "anything = 1\n"),
            "no error");
  // A free-form table is still a table.
  EXPECT_EQ(load_error("metadata = 1\n"),
            "dir/file.toml: metadata: expected a table ([metadata]), got an integer");
}

TEST(ConfigDocument, SyntaxErrorsNameLineAndColumn) {
  const std::string e = load_error("name = \"x\"\ncount = = 3\n");
  EXPECT_EQ(e.rfind("dir/file.toml:2:", 0), 0u) << e;
  EXPECT_NE(e.find("TOML syntax error"), std::string::npos) << e;
  EXPECT_EQ(e.find('\n'), std::string::npos) << e;
}

TEST(ConfigTable, WrongTypesNameTheKeyTheTypeAndTheUnit) {
  auto mm = [](const Table& t) { t.table("camera").number("mm_per_px", {}, "mm/px"); };
  EXPECT_EQ(read_error("[camera]\nmm_per_px = \"1.27\"\n", mm),
            "dir/file.toml: [camera].mm_per_px: expected a number (mm/px), got a string");
  auto count = [](const Table& t) { t.integer("count"); };
  EXPECT_EQ(read_error("count = 2.5\n", count),
            "dir/file.toml: count: expected an integer, got a float");
  auto flag = [](const Table& t) { t.table("camera").boolean("flag"); };
  EXPECT_EQ(read_error("[camera]\nflag = 1\n", flag),
            "dir/file.toml: [camera].flag: expected a boolean (true or false), got an integer");
  auto label = [](const Table& t) { t.table("camera").string("label"); };
  EXPECT_EQ(read_error("[camera]\nlabel = [1]\n", label),
            "dir/file.toml: [camera].label: expected a string, got an array");
  auto impact = [](const Table& t) { t.table("camera").array<2>("impact_px", "px"); };
  EXPECT_EQ(read_error("[camera]\nimpact_px = [1.0]\n", impact),
            "dir/file.toml: [camera].impact_px: expected an array of 2 numbers (px), got an "
            "array of 1");
  EXPECT_EQ(read_error("[camera]\nimpact_px = [1.0, \"y\"]\n", impact),
            "dir/file.toml: [camera].impact_px: expected an array of 2 numbers (px), got an "
            "array holding a string");
}

TEST(ConfigTable, RangesAreCheckedAndSaid) {
  auto positive = [](const Table& t) {
    t.table("camera").number("mm_per_px", Range::positive(), "mm/px");
  };
  EXPECT_EQ(read_error("[camera]\nmm_per_px = -1\n", positive),
            "dir/file.toml: [camera].mm_per_px: must be > 0 (mm/px), got -1");
  EXPECT_EQ(read_error("[camera]\nmm_per_px = 0.0\n", positive),
            "dir/file.toml: [camera].mm_per_px: must be > 0 (mm/px), got 0");
  EXPECT_EQ(read_error("[camera]\nmm_per_px = nan\n", positive),
            "dir/file.toml: [camera].mm_per_px: must be finite, got nan");
  EXPECT_EQ(read_error("[camera]\nmm_per_px = 2\n", positive), "no error");  // integers are numbers
  auto count = [](const Table& t) { t.integer("count", Range::closed(8, 1000)); };
  EXPECT_EQ(read_error("count = 4\n", count), "dir/file.toml: count: must be in [8, 1000], got 4");
  EXPECT_EQ(read_error("count = 1000\n", count), "no error");
  EXPECT_EQ(Range::open(0, 90).text(), "in (0, 90)");
  EXPECT_EQ(Range::closed_open(0, 0.5).text(), "in [0, 0.5)");
  EXPECT_EQ(Range::at_least(1).text(), ">= 1");
  EXPECT_EQ(Range::at_most(50).text(), "<= 50");
  EXPECT_TRUE(Range::open_closed(-90, 90).contains(90.0));
  EXPECT_FALSE(Range::open_closed(-90, 90).contains(-90.0));
}

TEST(ConfigTable, DefaultsRequiredKeysAndBands) {
  const Document doc("[camera]\nmm_per_px = 1.5\n[[lines]]\nfit_band = [10, 48]\n", "dir/file.toml",
                     schema());
  const Table root = doc.root();
  EXPECT_EQ(root.table("camera").number_or("mm_per_px", 9.0), 1.5);
  EXPECT_EQ(root.number_or("count", 7.0), 7.0);
  EXPECT_FALSE(root.table("metadata").present());
  const std::vector<Table> lines = root.tables("lines");
  ASSERT_EQ(lines.size(), 1u);
  EXPECT_EQ(lines[0].label(), "[[lines]][1]");
  EXPECT_EQ(*lines[0].index_band("fit_band"), (std::array<int, 2>{10, 48}));
  EXPECT_EQ(read_error("[camera]\n",
                       [](const Table& t) { t.table("camera").required_number("mm_per_px"); }),
            "dir/file.toml: [camera].mm_per_px: missing (required)");
  auto band = [](const Table& t) { t.tables("lines").front().index_band("fit_band"); };
  EXPECT_EQ(
      read_error("[[lines]]\nfit_band = [0, 5]\n", band),
      "dir/file.toml: [[lines]][1].fit_band: lo must be >= 1 (n = 0 is the mean), got [0, 5]");
  EXPECT_EQ(read_error("[[lines]]\nfit_band = [10.0, 48]\n", band),
            "dir/file.toml: [[lines]][1].fit_band: expected an array of 2 integers [lo, hi], got "
            "an array holding a float");
}

enum class Noise { Band, Rows };
constexpr ejecta::config::Name<Noise> kNoiseNames[] = {{"noise_band", Noise::Band},
                                                       {"rows", Noise::Rows}};

TEST(ConfigTable, EnumsByName) {
  const Document doc("[[lines]]\nband_noise = \"rows\"\n", "f.toml", schema());
  EXPECT_EQ(doc.root().tables("lines")[0].choice("band_noise", kNoiseNames), Noise::Rows);
  EXPECT_EQ(ejecta::config::name_of(kNoiseNames, Noise::Band), "noise_band");
  auto noise = [](const Table& t) { t.tables("lines")[0].choice("band_noise", kNoiseNames); };
  EXPECT_EQ(read_error("[[lines]]\nband_noise = \"row\"\n", noise),
            "dir/file.toml: [[lines]][1].band_noise: expected one of \"noise_band\", \"rows\", "
            "got \"row\"");
}

TEST(ConfigTable, WordOrNumber) {
  auto radius = [](const Table& t) {
    t.table("camera").number_or_word("mm_per_px", "auto", Range::positive(), "mm");
  };
  EXPECT_EQ(read_error("[camera]\nmm_per_px = \"auto\"\n", radius), "no error");
  EXPECT_EQ(read_error("[camera]\nmm_per_px = \"big\"\n", radius),
            "dir/file.toml: [camera].mm_per_px: expected \"auto\" or a number (mm), got \"big\"");
  EXPECT_EQ(read_error("[camera]\nmm_per_px = true\n", radius),
            "dir/file.toml: [camera].mm_per_px: expected \"auto\" or a number (mm), got a boolean");
  EXPECT_EQ(read_error("[camera]\nmm_per_px = -3\n", radius),
            "dir/file.toml: [camera].mm_per_px: must be > 0 (mm), got -3");
}

TEST(ConfigTable, ReadingAnUndeclaredKeyIsAProgrammingError) {
  const Document doc("", "f.toml", schema());
  EXPECT_THROW(doc.root().number("velocity"), std::logic_error);
  EXPECT_THROW(doc.root().table("optics"), std::logic_error);
  EXPECT_THROW(doc.root().table("lines"), std::logic_error);         // an array of tables
  EXPECT_NO_THROW(doc.root().table("metadata").number("anything"));  // free-form
}

TEST(ConfigDocument, ReadsFilesAndSaysWhyNot) {
  try {
    Document::load("/nonexistent/dir/f.toml", schema());
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_EQ(std::string(e.what()), "/nonexistent/dir/f.toml: cannot read (no such file)");
  }
  try {
    Document::load("/", schema());
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_EQ(std::string(e.what()), "/: is a directory (expected a file)");
  }
}

TEST(ConfigEditDistance, CountsEdits) {
  EXPECT_EQ(ejecta::config::edit_distance("band_px", "band_px"), 0u);
  EXPECT_EQ(ejecta::config::edit_distance("band_pz", "band_px"), 1u);
  EXPECT_EQ(ejecta::config::edit_distance("fit_bnd", "fit_band"), 1u);
  EXPECT_EQ(ejecta::config::edit_distance("", "abc"), 3u);
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Every kind of input file goes through the reader: a typo'd key is an InputError naming the file,
// the dotted key and the key that was meant; a value of the wrong type names its key.

namespace {

template <typename Parse>
std::string parse_error(Parse parse) {
  try {
    parse();
  } catch (const InputError& e) {
    return e.what();
  }
  return "no error";
}

}  // namespace

TEST(ConfigKinds, SiteToml) {
  const std::string site = R"(body_radius_km = 1737.4
[map]
file = "maps/moon.jpg"
[rings]
azimuths = 512
[[craters]]
name = "Tycho"
lat = -43.31
lon = -11.36
rim_radius_km = 42.5
)";
  auto error = [](const std::string& text) {
    return parse_error([&] { ejecta::parse_site(text, "sites/moon.toml"); });
  };
  EXPECT_EQ(error(site), "no error");
  EXPECT_EQ(error(site + "[[craters]]\nname = \"C\"\nlat = 1\nlon = 2\nrim_radius = 3\n"),
            "sites/moon.toml: [[craters]][2].rim_radius: unknown key (did you mean "
            "rim_radius_km?)");
  EXPECT_EQ(error("body_radius = 1.0\n" + site.substr(site.find('\n') + 1)),
            "sites/moon.toml: body_radius: unknown key (did you mean body_radius_km?)");
  EXPECT_EQ(error(std::string(site).replace(site.find("azimuths = 512"), 14, "azimuths = 512.0")),
            "sites/moon.toml: [rings].azimuths: expected an integer, got a float");
}

TEST(ConfigKinds, SyntheticScene) {
  const std::string scene = R"(name = "s"
[camera]
mm_per_px = 1.27
impact_px = [175.5, 118.0]
[image]
width = 352
height = 130
[frames]
first_ms = 30.0
interval_ms = 2.0
count = 5
[target]
crater_diameter_mm = 200.0
[pattern]
theta_c_rad = 0.06
[[lines]]
from_px = [112.0, 55.0]
to_px = [239.0, 55.0]
)";
  auto error = [](const std::string& text) {
    return parse_error([&] { ejecta::parse_render_scene(text, "scenes/s.toml"); });
  };
  EXPECT_EQ(error(scene), "no error");
  EXPECT_EQ(error(scene + "[sensor]\nnoise_sigm = 4.0\n"),
            "scenes/s.toml: [sensor].noise_sigm: unknown key (did you mean noise_sigma?)");
  EXPECT_EQ(
      error(scene + "[[lines]]\nfrom_px = [112.0, 60.0]\nto_px = [239.0, 60.0]\nsample = 64\n"),
      "scenes/s.toml: [[lines]][2].sample: unknown key (did you mean samples?)");
  EXPECT_EQ(error(scene + "[curtain]\nobliquity = 1\n"),
            "scenes/s.toml: [curtain].obliquity: expected a boolean (true or false), got an "
            "integer");
}

TEST(ConfigKinds, ParticleScene) {
  const std::string scene = R"([particles]
sources = ["dump.0.txt.gz"]
dt_s = 5e-6
[camera]
mm_per_px = 0.8
impact_px = [199.5, 200.0]
[line]
fraction = 0.8
)";
  auto error = [](const std::string& text) {
    return parse_error([&] { ejecta::parse_particle_scene(text, "scenes/p.toml"); });
  };
  EXPECT_EQ(error(scene), "no error");
  EXPECT_EQ(error(scene + "sample = 64\n"),
            "scenes/p.toml: [line].sample: unknown key (did you mean samples?)");
  EXPECT_EQ(error(scene + "[light]\nlevl = 3000.0\n"),
            "scenes/p.toml: [light].levl: unknown key (did you mean level?)");
  EXPECT_EQ(error(scene + "[analysis]\nfit = \"robust\"\n"),
            "scenes/p.toml: [analysis].fit: expected \"least_squares\" or \"whittle\" (the fits "
            "both analyses have), got \"robust\"");
  EXPECT_EQ(error(scene + "[image]\nwidth = 400.0\n"),
            "scenes/p.toml: [image].width: expected an integer (px), got a float");
}

TEST(ConfigKinds, DemScene) {
  const std::string scene = R"(name = "drop"
[simulation]
effects = ["gravity", "walls"]
[[materials]]
name = "grain"
[box]
size = [0.05, 0.05, 0.1]
[projectile]
radius = 0.005
grains = 1
velocity = [0.0, 0.0, -1.0]
[output]
times_ms = [1.0]
)";
  auto error = [](const std::string& text) {
    return parse_error([&] { ejecta::dem::parse_scene(text, "scenes/dem/drop.toml"); });
  };
  EXPECT_EQ(error(scene), "no error");
  EXPECT_EQ(error(scene + "[[materials]]\nname = \"wall\"\nrestitutoin = 0.5\n"),
            "scenes/dem/drop.toml: [[materials]][2].restitutoin: unknown key (did you mean "
            "restitution?)");
  EXPECT_EQ(error(std::string(scene).replace(scene.find("grains = 1"), 10, "grain = 1")),
            "scenes/dem/drop.toml: [projectile].grain: unknown key (did you mean grains?)");
  EXPECT_EQ(error(scene + "[bed]\nmethod = 3\n"),
            "scenes/dem/drop.toml: [bed].method: expected a string, got an integer");
}

TEST(ConfigKinds, BatchManifest) {
  const fs::path dir =
      fs::temp_directory_path() / ("ejecta_config_test_" + std::to_string(getpid()));
  fs::create_directories(dir / "A");
  std::ofstream(dir / "A" / "shot.toml") << "";
  auto error = [&](const std::string& text) {
    std::ofstream(dir / "batch.toml") << text;
    return parse_error([&] { ejecta::load_manifest(dir / "batch.toml"); });
  };
  const std::string file = (dir / "batch.toml").string();
  EXPECT_EQ(error("shots = [\"A/shot.toml\"]\n"), "no error");
  EXPECT_EQ(error("shot = [\"A/shot.toml\"]\n"),
            file + ": shot: expected an array of tables ([[shot]]), got an array of values");
  EXPECT_EQ(error("[[shot]]\npaht = \"A/shot.toml\"\n"),
            file + ": [[shot]][1].paht: unknown key (did you mean path?)");
  EXPECT_EQ(error("[overide]\nname = \"x\"\nshots = \"A/shot.toml\"\n"),
            file + ": [overide]: unknown table (did you mean [override]?)");
  EXPECT_EQ(error("shots = 3\n"), file + ": shots: expected a string or an array of strings");
  // The overrides are free-form here: parse_shot checks them once merged into each shot.toml.
  EXPECT_EQ(error("shots = \"A/shot.toml\"\n[override]\nanything = 1\n[override.analysis]\n"
                  "window_ms = 20.0\n"),
            "no error");
  fs::remove_all(dir);
}
