// Stage 7 — io: shot.toml parsing and validation, results.json / CSV / table, atomic writes.
//
// Every input is a small TOML text written here; the origin "/data/GB100_2/shot.toml" need not
// exist (parse_shot does not touch the disk), which pins the default name and relative paths.
#include "ejecta/io/io.hpp"

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <fstream>
#include <limits>
#include <regex>
#include <sstream>

#include "ejecta/core/config.hpp"
#include "ejecta/core/error.hpp"

namespace fs = std::filesystem;
using ejecta::InputError;
using ejecta::Shot;

namespace {

const fs::path kOrigin = "/data/GB100_2/shot.toml";

// The smallest valid orthographic shot; tests append or replace keys.
const char* kMinimal = R"(
[frames]
source = "frames"
interval_ms = 2.0
first_ms = 30.0

[target]
crater_diameter_mm = 200.0

[camera]
mm_per_px = 1.27
impact_px = [200.0, 230.0]

[[lines]]
from_px = [136.0, 150.0]
to_px = [263.0, 150.0]
)";

std::string replace(std::string text, const std::string& from, const std::string& to) {
  const auto at = text.find(from);
  EXPECT_NE(at, std::string::npos) << from;
  if (at != std::string::npos) text.replace(at, from.size(), to);
  return text;
}

// The InputError's message, or "" when parsing succeeded.
std::string error_of(const std::string& text, std::vector<std::string>* warnings = nullptr) {
  try {
    ejecta::parse_shot(text, kOrigin, warnings);
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

fs::path temp_dir(const std::string& name) {
  const fs::path dir =
      fs::temp_directory_path() / ("ejecta_io_test_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

std::vector<std::string> listing(const fs::path& dir) {
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(dir)) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  return names;
}

}  // namespace

TEST(ParseShot, FullFileLandsEveryKey) {
  const std::string text = R"(
name = "GB50_3"

[frames]
source = "../raw/GB50_3"
interval_ms = 2.5
first_ms = 28.0
first_index = 3
last_index = 40
stride = 2

[target]
crater_diameter_mm = 155
gravity_m_s2 = 9.80

[camera]
projection = "perspective"
mm_per_px = 1.5
impact_px = [201.5, 229]
focal_px = 2400.0
principal_px = [255.5, 127.5]
position_mm = [10.0, -1500.0, 100.0]
pitch_deg = 3.5

[curtain]
radius = 120.5
half_angle_deg = 40.0
limb_threshold = 0.99

[[lines]]
name = "h80"
from_px = [136.0, 150.0]
to_px = [263.0, 150.5]
samples = 64

[[lines]]
from_px = [100, 120]
to_px = [300, 120]

[analysis]
start_ms = 32.0
window_ms = 12.5
noise_band = [20, 32]
fit_band = [4, 19]
psf_sigma_px = 0.8
interpolation = "linear"
resampling = "lanczos"
taper = "hann"
detrend = true
arc_correction = false
fit = "robust"

[metadata]
velocity_km_s = 4.2
grain_um = 50
material = "glass beads"
sieved = true
)";
  std::vector<std::string> warnings;
  const Shot shot = ejecta::parse_shot(text, kOrigin, &warnings);
  EXPECT_TRUE(warnings.empty()) << warnings.front();

  EXPECT_EQ(shot.name, "GB50_3");
  EXPECT_EQ(shot.source, fs::path("/data/raw/GB50_3"));
  EXPECT_EQ(shot.config_path, kOrigin);
  EXPECT_DOUBLE_EQ(*shot.interval_ms, 2.5);
  EXPECT_DOUBLE_EQ(*shot.first_ms, 28.0);
  EXPECT_EQ(shot.range.first_index, 3u);
  EXPECT_EQ(*shot.range.last_index, 40u);
  EXPECT_EQ(shot.range.stride, 2u);
  EXPECT_DOUBLE_EQ(shot.crater_diameter_mm, 155.0);  // an integer where a number is expected
  EXPECT_DOUBLE_EQ(shot.gravity_m_s2, 9.80);

  EXPECT_EQ(shot.camera.projection, ejecta::Projection::Perspective);
  EXPECT_DOUBLE_EQ(shot.camera.mm_per_px, 1.5);
  EXPECT_EQ(shot.camera.impact_px, cv::Point2d(201.5, 229.0));
  EXPECT_DOUBLE_EQ(shot.camera.focal_px, 2400.0);
  ASSERT_TRUE(shot.principal_px.has_value());
  EXPECT_EQ(*shot.principal_px, cv::Point2d(255.5, 127.5));
  EXPECT_EQ(shot.camera.principal_px, cv::Point2d(255.5, 127.5));
  EXPECT_EQ(shot.camera.position_mm, ejecta::Vec3(10.0, -1500.0, 100.0));
  EXPECT_DOUBLE_EQ(shot.camera.pitch_deg, 3.5);

  ASSERT_TRUE(shot.radius_mm.has_value());
  EXPECT_DOUBLE_EQ(*shot.radius_mm, 120.5);
  EXPECT_DOUBLE_EQ(shot.analysis.half_angle_deg, 40.0);
  EXPECT_DOUBLE_EQ(shot.analysis.arc.limb_threshold, 0.99);

  ASSERT_EQ(shot.lines.size(), 2u);
  EXPECT_EQ(shot.lines[0].name, "h80");
  EXPECT_EQ(shot.lines[0].from_px, cv::Point2d(136.0, 150.0));
  EXPECT_EQ(shot.lines[0].to_px, cv::Point2d(263.0, 150.5));
  EXPECT_EQ(shot.lines[0].samples, 64);
  EXPECT_EQ(shot.lines[1].name, "line2");
  EXPECT_EQ(shot.lines[1].from_px, cv::Point2d(100.0, 120.0));
  EXPECT_EQ(shot.lines[1].samples, 128);

  const ejecta::AnalysisOptions& a = shot.analysis;
  EXPECT_DOUBLE_EQ(*a.start_ms, 32.0);
  EXPECT_DOUBLE_EQ(a.window_ms, 12.5);
  EXPECT_EQ(a.noise_band.lo, 20);
  EXPECT_EQ(a.noise_band.hi, 32);
  EXPECT_EQ(a.fit_band.lo, 4);
  EXPECT_EQ(a.fit_band.hi, 19);
  EXPECT_DOUBLE_EQ(a.psf_sigma_px, 0.8);
  EXPECT_EQ(a.profile.sampling, ejecta::Interpolation::Linear);     // from interpolation
  EXPECT_EQ(a.profile.resampling, ejecta::Interpolation::Lanczos);  // overridden
  EXPECT_EQ(a.spectrum.taper, ejecta::Taper::Hann);
  EXPECT_TRUE(a.spectrum.detrend);
  EXPECT_FALSE(a.arc_correction);
  EXPECT_EQ(a.fit.method, ejecta::FitMethod::Robust);

  EXPECT_EQ(shot.metadata.at("velocity_km_s"), "4.2");
  EXPECT_EQ(shot.metadata.at("grain_um"), "50");
  EXPECT_EQ(shot.metadata.at("material"), "glass beads");
  EXPECT_EQ(shot.metadata.at("sieved"), "true");
}

TEST(ParseShot, DefaultsAreThePapers) {
  const Shot shot = ejecta::parse_shot(kMinimal, kOrigin);
  EXPECT_EQ(shot.name, "GB100_2");  // the shot.toml's folder
  EXPECT_EQ(shot.source, fs::path("/data/GB100_2/frames"));
  EXPECT_DOUBLE_EQ(shot.gravity_m_s2, 9.81);
  EXPECT_EQ(shot.camera.projection, ejecta::Projection::Orthographic);
  EXPECT_FALSE(shot.principal_px.has_value());
  EXPECT_FALSE(shot.radius_mm.has_value());  // "auto"
  ASSERT_EQ(shot.lines.size(), 1u);
  EXPECT_EQ(shot.lines[0].name, "line1");
  EXPECT_EQ(shot.lines[0].samples, 128);
  EXPECT_FALSE(shot.analysis.start_ms.has_value());  // the first frame's time
  EXPECT_DOUBLE_EQ(shot.analysis.window_ms, 10.0);
  EXPECT_EQ(shot.analysis.noise_band.lo, 49);
  EXPECT_EQ(shot.analysis.noise_band.hi, 64);
  EXPECT_EQ(shot.analysis.fit_band.lo, 10);
  EXPECT_EQ(shot.analysis.fit_band.hi, 48);
  EXPECT_EQ(shot.analysis.profile.sampling, ejecta::Interpolation::Cubic);
  EXPECT_EQ(shot.analysis.profile.resampling, ejecta::Interpolation::Cubic);
  EXPECT_EQ(shot.analysis.spectrum.taper, ejecta::Taper::None);
  EXPECT_FALSE(shot.analysis.spectrum.detrend);
  EXPECT_TRUE(shot.analysis.arc_correction);
  // The one default that is not the paper's: the weighted fit (analysis.hpp "The fit"; the
  // paper's is fit = "least_squares").
  EXPECT_EQ(shot.analysis.fit.method, ejecta::FitMethod::Weighted);
  EXPECT_TRUE(shot.analysis.fit.fit_noise_level);
  EXPECT_DOUBLE_EQ(shot.analysis.half_angle_deg, 45.0);
  EXPECT_DOUBLE_EQ(shot.analysis.arc.limb_threshold, 0.999);
  EXPECT_DOUBLE_EQ(shot.analysis.psf_sigma_px, 0.0);
  EXPECT_EQ(shot.range.first_index, 0u);
  EXPECT_FALSE(shot.range.last_index.has_value());
  EXPECT_EQ(shot.range.stride, 1u);
  EXPECT_TRUE(shot.metadata.empty());
}

TEST(ParseShot, RelativePathsAreRelativeToTheShotFolder) {
  const std::string text = replace(kMinimal, "source = \"frames\"", "source = \"../raw/./a.tif\"");
  EXPECT_EQ(ejecta::parse_shot(text, kOrigin).source, fs::path("/data/raw/a.tif"));
  const std::string absolute = replace(kMinimal, "source = \"frames\"", "source = \"/x/y\"");
  EXPECT_EQ(ejecta::parse_shot(absolute, kOrigin).source, fs::path("/x/y"));
  // A relative shot.toml path resolves through the current directory.
  const Shot rel = ejecta::parse_shot(kMinimal, "shots/GB7/shot.toml");
  EXPECT_EQ(rel.source, (fs::current_path() / "shots/GB7/frames").lexically_normal());
  EXPECT_EQ(rel.name, "GB7");
}

TEST(ParseShot, RadiusAutoOrNumber) {
  const std::string with_auto = std::string(kMinimal) + "[curtain]\nradius = \"auto\"\n";
  EXPECT_FALSE(ejecta::parse_shot(with_auto, kOrigin).radius_mm.has_value());
  const std::string integer = std::string(kMinimal) + "[curtain]\nradius = 150\n";
  EXPECT_DOUBLE_EQ(*ejecta::parse_shot(integer, kOrigin).radius_mm, 150.0);
  EXPECT_EQ(error_of(std::string(kMinimal) + "[curtain]\nradius = \"big\"\n"),
            "/data/GB100_2/shot.toml: [curtain].radius: expected \"auto\" or a number (mm), got "
            "\"big\"");
  EXPECT_EQ(error_of(std::string(kMinimal) + "[curtain]\nradius = -3\n"),
            "/data/GB100_2/shot.toml: [curtain].radius: must be > 0 (mm), got -3");
}

TEST(ParseShot, MissingRequiredKeyNamesIt) {
  EXPECT_EQ(error_of(replace(kMinimal, "mm_per_px = 1.27", "")),
            "/data/GB100_2/shot.toml: [camera].mm_per_px: missing (required)");
  EXPECT_EQ(error_of(replace(kMinimal, "source = \"frames\"", "")),
            "/data/GB100_2/shot.toml: [frames].source: missing (required)");
  EXPECT_EQ(error_of(replace(kMinimal, "interval_ms = 2.0", "")),
            "/data/GB100_2/shot.toml: [frames].interval_ms: missing (required)");
  EXPECT_EQ(error_of(replace(kMinimal, "first_ms = 30.0", "")),
            "/data/GB100_2/shot.toml: [frames].first_ms: missing (required)");
  EXPECT_EQ(error_of(replace(kMinimal, "crater_diameter_mm = 200.0", "")),
            "/data/GB100_2/shot.toml: [target].crater_diameter_mm: missing (required)");
  EXPECT_EQ(error_of(replace(kMinimal, "impact_px = [200.0, 230.0]", "")),
            "/data/GB100_2/shot.toml: [camera].impact_px: missing (required)");
  EXPECT_EQ(error_of(replace(kMinimal, "to_px = [263.0, 150.0]", "")),
            "/data/GB100_2/shot.toml: [[lines]][1].to_px: missing (required)");
  const std::string no_lines = kMinimal;
  EXPECT_EQ(error_of(no_lines.substr(0, no_lines.find("[[lines]]"))),
            "/data/GB100_2/shot.toml: [[lines]]: missing (at least one line is required)");
  // A whole missing table reads the same as its missing key.
  const std::string no_target = replace(kMinimal, "[target]\ncrater_diameter_mm = 200.0", "");
  EXPECT_EQ(error_of(no_target),
            "/data/GB100_2/shot.toml: [target].crater_diameter_mm: missing (required)");
  // A misspelt required key: the unknown key is the error, with the key that was meant.
  EXPECT_EQ(error_of(replace(kMinimal, "mm_per_px = 1.27", "mm_per_pix = 1.27")),
            "/data/GB100_2/shot.toml: [camera].mm_per_pix: unknown key (did you mean "
            "mm_per_px?)");
}

TEST(ParseShot, CineSourceMayOmitFrameTimes) {
  std::string text = replace(kMinimal, "source = \"frames\"", "source = \"shot.CINE\"");
  text = replace(replace(text, "interval_ms = 2.0", ""), "first_ms = 30.0", "");
  const Shot shot = ejecta::parse_shot(text, kOrigin);
  EXPECT_FALSE(shot.interval_ms.has_value());
  EXPECT_FALSE(shot.first_ms.has_value());
}

TEST(ParseShot, PerspectiveNeedsFocalAndPosition) {
  std::string text = replace(kMinimal, "mm_per_px = 1.27", "projection = \"perspective\"");
  EXPECT_EQ(error_of(text), "/data/GB100_2/shot.toml: [camera].focal_px: missing (required)");
  text = replace(text, "projection", "focal_px = 2000.0\nprojection");
  EXPECT_EQ(error_of(text), "/data/GB100_2/shot.toml: [camera].position_mm: missing (required)");
  const std::string behind = replace(text, "projection", "position_mm = [0, 100, 0]\nprojection");
  EXPECT_NE(error_of(behind).find("[camera].position_mm: y must be < 0"), std::string::npos);
  text = replace(text, "projection", "position_mm = [0, -1500, 100]\nprojection");
  const Shot shot = ejecta::parse_shot(text, kOrigin);
  EXPECT_EQ(shot.camera.projection, ejecta::Projection::Perspective);
  EXPECT_FALSE(shot.principal_px.has_value());  // the analysis puts it at the image centre
  EXPECT_DOUBLE_EQ(shot.camera.pitch_deg, 0.0);
}

TEST(ParseShot, WrongTypeNamesKeyAndTypes) {
  EXPECT_EQ(error_of(replace(kMinimal, "mm_per_px = 1.27", "mm_per_px = \"1.27\"")),
            "/data/GB100_2/shot.toml: [camera].mm_per_px: expected a number (mm/px), got a string");
  EXPECT_EQ(
      error_of(replace(kMinimal, "impact_px = [200.0, 230.0]", "impact_px = [200.0]")),
      "/data/GB100_2/shot.toml: [camera].impact_px: expected an array of 2 numbers (px), got an "
      "array of 1");
  EXPECT_EQ(
      error_of(replace(kMinimal, "impact_px = [200.0, 230.0]", "impact_px = 200")),
      "/data/GB100_2/shot.toml: [camera].impact_px: expected an array of 2 numbers (px), got an "
      "integer");
  EXPECT_EQ(error_of(replace(kMinimal, "source = \"frames\"", "source = 3")),
            "/data/GB100_2/shot.toml: [frames].source: expected a string, got an integer");
  EXPECT_EQ(error_of(std::string(kMinimal) + "[analysis]\nfit_band = [10.0, 48]\n"),
            "/data/GB100_2/shot.toml: [analysis].fit_band: expected an array of 2 integers [lo, "
            "hi], got an array holding a float");
  EXPECT_EQ(error_of(replace(kMinimal, "to_px = [263.0, 150.0]",
                             "to_px = [263.0, 150.0]\nsamples = 128.0")),
            "/data/GB100_2/shot.toml: [[lines]][1].samples: expected an integer, got a float");
  EXPECT_EQ(error_of(std::string(kMinimal) + "[analysis]\ndetrend = \"yes\"\n"),
            "/data/GB100_2/shot.toml: [analysis].detrend: expected a boolean (true or false), got "
            "a string");
  EXPECT_EQ(error_of(std::string(kMinimal) + "[analysis]\ninterpolation = \"bicubic\"\n"),
            "/data/GB100_2/shot.toml: [analysis].interpolation: expected one of \"cubic\", "
            "\"linear\", \"nearest\", \"lanczos\", got \"bicubic\"");
}

TEST(ParseShot, SectionOfWrongTypeIsAnError) {
  const std::string text = std::string("analysis = 3\n") + kMinimal;
  EXPECT_EQ(error_of(text),
            "/data/GB100_2/shot.toml: analysis: expected a table ([analysis]), got an integer");
  const std::string no_lines = kMinimal;
  EXPECT_EQ(error_of("lines = [1, 2]\n" + no_lines.substr(0, no_lines.find("[[lines]]"))),
            "/data/GB100_2/shot.toml: lines: expected an array of tables ([[lines]]), got an array "
            "of values");
}

TEST(ParseShot, OutOfRangeValuesNameTheKey) {
  struct Case {
    std::string from, to, expected;
  };
  const std::vector<Case> cases = {
      {"mm_per_px = 1.27", "mm_per_px = 0", "[camera].mm_per_px: must be > 0 (mm/px), got 0"},
      {"mm_per_px = 1.27", "mm_per_px = -1.5", "[camera].mm_per_px: must be > 0 (mm/px), got -1.5"},
      {"mm_per_px = 1.27", "mm_per_px = nan", "[camera].mm_per_px: must be finite, got nan"},
      {"mm_per_px = 1.27", "mm_per_px = inf", "[camera].mm_per_px: must be finite, got inf"},
      {"interval_ms = 2.0", "interval_ms = 0.0", "[frames].interval_ms: must be > 0 (ms), got 0"},
      {"crater_diameter_mm = 200.0", "crater_diameter_mm = -200",
       "[target].crater_diameter_mm: must be > 0 (mm), got -200"},
      {"crater_diameter_mm = 200.0", "crater_diameter_mm = 200.0\ngravity_m_s2 = 0",
       "[target].gravity_m_s2: must be > 0 (m/s^2), got 0"},
      {"to_px = [263.0, 150.0]", "to_px = [263.0, 150.0]\nsamples = 4",
       "[[lines]][1].samples: must be in [8, 1000000], got 4"},
      {"to_px = [263.0, 150.0]", "to_px = [136.0, 150.0]",
       "[[lines]][1].to_px: equals from_px (a line needs a length)"},
      {"impact_px = [200.0, 230.0]", "impact_px = [200.0, -inf]",
       "[camera].impact_px: must be finite, got -inf"},
  };
  for (const Case& c : cases) {
    EXPECT_EQ(error_of(replace(kMinimal, c.from, c.to)), "/data/GB100_2/shot.toml: " + c.expected)
        << c.to;
  }
  auto analysis = [](const std::string& body) {
    return error_of(std::string(kMinimal) + "[analysis]\n" + body + "\n");
  };
  const std::string head = "/data/GB100_2/shot.toml: [analysis].";
  EXPECT_EQ(analysis("window_ms = 0"), head + "window_ms: must be > 0 (ms), got 0");
  EXPECT_EQ(analysis("window_ms = -10"), head + "window_ms: must be > 0 (ms), got -10");
  EXPECT_EQ(analysis("fit_band = [48, 10]"), head + "fit_band: lo must be <= hi, got [48, 10]");
  EXPECT_EQ(analysis("noise_band = [0, 64]"),
            head + "noise_band: lo must be >= 1 (n = 0 is the mean), got [0, 64]");
  EXPECT_EQ(analysis("fit_band = [70, 80]"),
            head +
                "fit_band: starts at n = 70, beyond N/2 = 64 of the shortest line (samples = "
                "128)");
  EXPECT_EQ(analysis("psf_sigma_px = -1"), head + "psf_sigma_px: must be >= 0 (px), got -1");
}

TEST(ParseShot, SyntaxErrorGivesFileLineOnOneLine) {
  const std::string text = replace(kMinimal, "mm_per_px = 1.27", "mm_per_px = = 1.27");
  const std::string message = error_of(text);
  // kMinimal's [camera].mm_per_px is on line 11.
  EXPECT_EQ(message.rfind("/data/GB100_2/shot.toml:11:", 0), 0u) << message;
  EXPECT_NE(message.find("TOML syntax error: "), std::string::npos) << message;
  EXPECT_EQ(message.find('\n'), std::string::npos);
  // Duplicate keys are syntax errors too.
  const std::string twice =
      replace(kMinimal, "mm_per_px = 1.27", "mm_per_px = 1.27\nmm_per_px = 2");
  EXPECT_EQ(error_of(twice).rfind("/data/GB100_2/shot.toml:12:", 0), 0u) << error_of(twice);
}

TEST(ParseShot, UnknownKeysAreErrorsNamingTheKey) {
  const std::string head = "/data/GB100_2/shot.toml: ";
  EXPECT_EQ(error_of(replace(kMinimal, "mm_per_px = 1.27", "mm_per_px = 1.27\nfoo = 1")),
            head + "[camera].foo: unknown key");
  // "velocity" follows [[lines]] in the text, so TOML puts it in that table.
  EXPECT_EQ(error_of(std::string(kMinimal) + "velocity = 4.0\n"),
            head + "[[lines]][1].velocity: unknown key");
  EXPECT_EQ(error_of(std::string(kMinimal) + "[[lines]]\nfrom_px = [1, 2]\nto_px = [3, 2]\n"
                                             "band_pz = 5\n"),
            head + "[[lines]][2].band_pz: unknown key (did you mean band_px?)");
  EXPECT_EQ(error_of(std::string(kMinimal) + "[extras]\na = 1\n"),
            head + "[extras]: unknown table");
  EXPECT_EQ(error_of(std::string(kMinimal) + "[analysys]\nwindow_ms = 10.0\n"),
            head + "[analysys]: unknown table (did you mean [analysis]?)");
  EXPECT_EQ(error_of(std::string(kMinimal) + "[analysis]\nfit_bnd = [10, 48]\n"),
            head + "[analysis].fit_bnd: unknown key (did you mean fit_band?)");
  // [metadata] is free-form: any key, any value.
  std::vector<std::string> warnings;
  const Shot shot = ejecta::parse_shot(
      std::string(kMinimal) + "[metadata]\nanything_at_all = 1\nfit_bnd = \"x\"\n", kOrigin,
      &warnings);
  EXPECT_EQ(shot.metadata.at("anything_at_all"), "1");
  EXPECT_EQ(shot.metadata.at("fit_bnd"), "x");
  EXPECT_TRUE(warnings.empty()) << warnings.front();
}

TEST(ParseShot, BandsPastHalfTheSamplesWarn) {
  // samples = 64: N/2 = 32, so the paper's noise band [49, 64] is empty and [10, 48] is clipped.
  const std::string text =
      replace(kMinimal, "to_px = [263.0, 150.0]", "to_px = [263.0, 150.0]\nsamples = 64");
  std::vector<std::string> warnings;
  const Shot shot = ejecta::parse_shot(text, kOrigin, &warnings);
  EXPECT_EQ(shot.lines[0].samples, 64);
  ASSERT_EQ(warnings.size(), 2u);
  EXPECT_EQ(warnings[0],
            "/data/GB100_2/shot.toml: [analysis].noise_band: [49, 64] lies beyond N/2 = 32 of the "
            "shortest line: no noise is subtracted");
  EXPECT_EQ(warnings[1],
            "/data/GB100_2/shot.toml: [analysis].fit_band: [10, 48] is clipped to N/2 = 32 of the "
            "shortest line");
  warnings.clear();
  ejecta::parse_shot(text + "[analysis]\nnoise_band = [25, 40]\nfit_band = [4, 24]\n", kOrigin,
                     &warnings);
  ASSERT_EQ(warnings.size(), 1u);
  EXPECT_EQ(
      warnings[0],
      "/data/GB100_2/shot.toml: [analysis].noise_band: [25, 40] is clipped to N/2 = 32 of the "
      "shortest line");
  warnings.clear();
  ejecta::parse_shot(kMinimal, kOrigin, &warnings);  // N = 128: the paper's bands fit exactly
  EXPECT_TRUE(warnings.empty());
}

TEST(ParseShot, NamesMustBeUsable) {
  const std::string two = std::string(kMinimal) +
                          "[[lines]]\nname = \"line1\"\nfrom_px = [1, 2]\n"
                          "to_px = [3, 2]\n";
  EXPECT_EQ(error_of(two),
            "/data/GB100_2/shot.toml: [[lines]][2].name: \"line1\" is used by two lines");
  try {
    ejecta::parse_shot(kMinimal, "/shot.toml");
    ADD_FAILURE() << "a shot.toml at / has no folder name to default to";
  } catch (const InputError& e) {
    EXPECT_EQ(std::string(e.what()),
              "/shot.toml: name: missing, and the shot.toml's folder has no name to default to");
  }
  EXPECT_EQ(error_of(std::string("name = \"../x\"\n") + kMinimal),
            "/data/GB100_2/shot.toml: name: must be a plain name (it names the results folder), "
            "got \"../x\"");
}

TEST(LoadShot, ReadsFileAndReportsMissingFile) {
  const fs::path dir = temp_dir("load");
  const fs::path shot_dir = dir / "SS70_1";
  fs::create_directories(shot_dir);
  std::ofstream(shot_dir / "shot.toml") << kMinimal;
  const Shot shot = ejecta::load_shot(shot_dir / "shot.toml");
  EXPECT_EQ(shot.name, "SS70_1");
  EXPECT_EQ(shot.source, shot_dir / "frames");
  try {
    ejecta::load_shot(dir / "nope.toml");
    ADD_FAILURE() << "no error";
  } catch (const InputError& e) {
    EXPECT_EQ(std::string(e.what()), (dir / "nope.toml").string() + ": cannot read (no such file)");
  }
  fs::remove_all(dir);
}

// ---------------------------------------------------------------------------------------------
// Results

namespace {

// Two lines; one ok window, one "no_signal" window whose numbers are empty or non-finite.
ejecta::AnalysisResult sample_result() {
  ejecta::AnalysisResult result;
  result.shot = "GB100_2";
  result.tau_ms = 142.8;
  result.frames_read = 10;
  result.interval_ms = 2.0;
  result.first_ms = 30.0;
  ejecta::LineResult line;
  line.name = "h80";
  line.spec = {"h80", {136.0, 150.0}, {263.0, 150.0}, 128};
  ejecta::WindowResult ok;
  ok.t_ms = 34.0;
  ok.t_over_tau = 0.238;
  ok.frames = 5;
  ok.frames_used = 5;
  ok.r_mm = 160.2;
  ok.radius_mm = 120.0;
  ok.lambda_mm = 9.8;
  ok.lambda_err_mm = 0.7;
  ok.theta_rad = 0.061;
  ok.theta_err_rad = 0.004;
  ok.A = 1.5e6;
  ok.B_mm2 = 96.04;
  ok.B_err_mm2 = 13.7;
  ejecta::WindowResult bad;
  bad.t_ms = 44.0;
  bad.t_over_tau = std::numeric_limits<double>::quiet_NaN();
  bad.frames = 5;
  bad.frames_used = 0;
  bad.r_mm = std::numeric_limits<double>::infinity();
  bad.lambda_mm = std::numeric_limits<double>::quiet_NaN();
  bad.status = "no_signal";
  bad.message = "the profile has no variation, really";
  line.windows = {ok, bad};
  result.lines.push_back(line);
  ejecta::LineResult second;
  second.name = "h, 100";  // a comma for the CSV's quoting
  second.spec = {"h, 100", {100.0, 120.0}, {300.0, 120.0}, 128};
  second.windows = {ok};
  second.windows[0].theta_err_rad = 3e-5;
  result.lines.push_back(second);
  return result;
}

}  // namespace

TEST(ResultsJson, ContractFieldsAndNullsNeverNaN) {
  const Shot shot =
      ejecta::parse_shot(std::string(kMinimal) + "[metadata]\nmaterial = \"GB\"\n", kOrigin);
  const nlohmann::json j = ejecta::results_to_json(sample_result(), shot);
  EXPECT_EQ(j["shot"], "GB100_2");
  EXPECT_DOUBLE_EQ(j["tau_ms"].get<double>(), 142.8);
  ASSERT_EQ(j["lines"].size(), 2u);
  const nlohmann::json& line = j["lines"][0];
  EXPECT_EQ(line["name"], "h80");
  ASSERT_EQ(line["windows"].size(), 2u);
  const nlohmann::json& w = line["windows"][0];
  for (const char* key :
       {"t_ms", "t_over_tau", "frames", "r_mm", "lambda_mm", "lambda_err_mm", "theta_rad",
        "theta_err_rad", "status", "frames_used", "radius_mm", "B_mm2", "B_err_mm2", "A"}) {
    EXPECT_TRUE(w.contains(key)) << key;
  }
  EXPECT_DOUBLE_EQ(w["t_ms"].get<double>(), 34.0);
  EXPECT_DOUBLE_EQ(w["t_over_tau"].get<double>(), 0.238);
  EXPECT_EQ(w["frames"].get<int>(), 5);
  EXPECT_DOUBLE_EQ(w["r_mm"].get<double>(), 160.2);
  EXPECT_DOUBLE_EQ(w["lambda_mm"].get<double>(), 9.8);
  EXPECT_DOUBLE_EQ(w["lambda_err_mm"].get<double>(), 0.7);
  EXPECT_DOUBLE_EQ(w["theta_rad"].get<double>(), 0.061);
  EXPECT_DOUBLE_EQ(w["theta_err_rad"].get<double>(), 0.004);
  EXPECT_EQ(w["status"], "ok");
  EXPECT_FALSE(w.contains("message"));  // only when not ok

  const nlohmann::json& b = line["windows"][1];
  EXPECT_EQ(b["status"], "no_signal");
  EXPECT_EQ(b["message"], "the profile has no variation, really");
  for (const char* key : {"t_over_tau", "r_mm", "lambda_mm", "lambda_err_mm", "theta_rad",
                          "theta_err_rad", "radius_mm", "B_mm2", "B_err_mm2", "A"}) {
    EXPECT_TRUE(b.contains(key) && b[key].is_null()) << key;
  }
  EXPECT_EQ(j["tool"]["name"], "ejecta");
  EXPECT_EQ(j["tool"]["version"], EJECTA_VERSION);
  EXPECT_EQ(j["settings"]["fit_band"], nlohmann::json({10, 48}));
  EXPECT_EQ(j["settings"]["window_ms"], 10.0);
  EXPECT_EQ(j["settings"]["resampling"], "cubic");
  EXPECT_EQ(j["settings"]["radius"], "auto");
  EXPECT_EQ(j["metadata"]["material"], "GB");

  const std::string text = j.dump();
  std::string lower = text;
  std::transform(lower.begin(), lower.end(), lower.begin(), ::tolower);
  EXPECT_EQ(lower.find("nan"), std::string::npos) << text;
  EXPECT_EQ(lower.find("inf"), std::string::npos) << text;
  // And it reads back as JSON.
  nlohmann::json back;
  EXPECT_NO_THROW(back = nlohmann::json::parse(text));
  EXPECT_EQ(back, j);
}

TEST(ResultsJson, FileTextKeepsContractOrder) {
  const Shot shot = ejecta::parse_shot(kMinimal, kOrigin);
  const ejecta::AnalysisResult result = sample_result();
  const std::string text = ejecta::results_json_text(result, shot);
  EXPECT_EQ(nlohmann::json::parse(text), ejecta::results_to_json(result, shot));
  EXPECT_EQ(text.rfind("{\n  \"shot\": \"GB100_2\",\n  \"tau_ms\": 142.8,\n  \"lines\": [", 0), 0u)
      << text.substr(0, 80);
  // Window fields in docs/results.md's order.
  std::size_t at = 0;
  for (const char* key :
       {"\"t_ms\"", "\"t_over_tau\"", "\"frames\"", "\"r_mm\"", "\"lambda_mm\"",
        "\"lambda_err_mm\"", "\"theta_rad\"", "\"theta_err_rad\"", "\"status\""}) {
    const std::size_t next = text.find(key, at);
    ASSERT_NE(next, std::string::npos) << key;
    at = next;
  }
}

TEST(ResultsJson, FiniteOrNull) {
  EXPECT_TRUE(ejecta::finite_or_null(std::nan("")).is_null());
  EXPECT_TRUE(ejecta::finite_or_null(-HUGE_VAL).is_null());
  EXPECT_DOUBLE_EQ(ejecta::finite_or_null(-0.25).get<double>(), -0.25);
}

TEST(ResultsCsv, OneRowPerLineAndWindowEmptyForNull) {
  const std::string csv = ejecta::results_to_csv(sample_result());
  std::vector<std::string> rows;
  std::istringstream in(csv);
  for (std::string row; std::getline(in, row);) rows.push_back(row);
  ASSERT_EQ(rows.size(), 1u + 3u);  // header + 2 windows of h80 + 1 of the second line
  EXPECT_EQ(rows[0].rfind("line,t_ms,t_over_tau,frames,frames_used,r_mm,", 0), 0u);
  EXPECT_EQ(rows[1].rfind("h80,34,0.238,5,5,160.2,120,9.8,0.7,0.061,0.004,", 0), 0u) << rows[1];
  EXPECT_EQ(rows[2], "h80,44,,5,0,,,,,,,,,,no_signal,\"the profile has no variation, really\"");
  EXPECT_EQ(rows[3].rfind("\"h, 100\",34,", 0), 0u) << rows[3];
  // Every row has as many fields as the header (16; quoted commas do not count).
  auto fields = [](const std::string& row) {
    int n = 1;
    bool quoted = false;
    for (char c : row) {
      if (c == '"') quoted = !quoted;
      if (c == ',' && !quoted) ++n;
    }
    return n;
  };
  for (const auto& row : rows) EXPECT_EQ(fields(row), 16) << row;
}

TEST(ResultsTable, AlignedWithErrorsAndDashes) {
  const std::string table = ejecta::results_table(sample_result());
  std::vector<std::string> rows;
  std::istringstream in(table);
  for (std::string row; std::getline(in, row);) rows.push_back(row);
  ASSERT_EQ(rows.size(), 1u + 1u + 3u);  // title, header, 3 windows
  EXPECT_EQ(rows[0], "shot GB100_2, tau = 142.8 ms");
  EXPECT_NE(rows[2].find("0.0610 ± 0.0040"), std::string::npos) << rows[2];
  EXPECT_NE(rows[2].find("9.80 ± 0.70"), std::string::npos) << rows[2];
  EXPECT_NE(rows[4].find("0.0610 ± 3.0e-05"), std::string::npos) << rows[4];  // not "± 0.0000"
  EXPECT_NE(rows[3].find("no_signal"), std::string::npos);
  EXPECT_NE(rows[3].find(" - "), std::string::npos);
  // Columns line up: the status column starts at the same character on every row.
  auto status_column = [](const std::string& row, const std::string& word) {
    const std::string prefix = row.substr(0, row.find(word));
    std::size_t n = 0;
    for (unsigned char c : prefix) n += (c & 0xC0) != 0x80;
    return n;
  };
  EXPECT_EQ(status_column(rows[1], "status"), status_column(rows[2], "ok"));
  EXPECT_EQ(status_column(rows[1], "status"), status_column(rows[3], "no_signal"));
}

TEST(WriteFileAtomic, WritesAndLeavesNoTemporary) {
  const fs::path dir = temp_dir("atomic");
  ejecta::write_file_atomic(dir / "a.txt", "first");
  ejecta::write_file_atomic(dir / "a.txt", "second");  // replaces
  EXPECT_EQ(listing(dir), std::vector<std::string>{"a.txt"});
  std::ifstream in(dir / "a.txt");
  std::string content((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_EQ(content, "second");

  // A rename that fails (the target is a non-empty directory) leaves neither file nor temporary.
  fs::create_directories(dir / "b.txt" / "inner");
  EXPECT_THROW(ejecta::write_file_atomic(dir / "b.txt", "x"), InputError);
  EXPECT_EQ(listing(dir), (std::vector<std::string>{"a.txt", "b.txt"}));
  EXPECT_EQ(listing(dir / "b.txt"), std::vector<std::string>{"inner"});
  // A folder that does not exist: an error naming the file.
  try {
    ejecta::write_file_atomic(dir / "missing" / "c.txt", "x");
    ADD_FAILURE() << "no error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("missing/c.txt: cannot write"), std::string::npos);
  }
  fs::remove_all(dir);
}

// The pid of a process that has exited (and been reaped): what a killed run leaves in its names.
pid_t dead_pid() {
  const pid_t pid = ::fork();
  if (pid == 0) ::_exit(0);
  int status = 0;
  ::waitpid(pid, &status, 0);
  return pid;
}

TEST(WriteFileAtomic, StaleTemporariesOfDeadWritersAreRemoved) {
  const fs::path dir = temp_dir("stale");
  const std::string dead = std::to_string(dead_pid());
  const std::string mine = std::to_string(::getpid());
  for (const std::string& name : std::vector<std::string>{
           ".results.json.tmp-" + dead + "-0",  // a killed writer's: removed
           ".summary.csv.tmp-" + dead + "-17",  // removed
           ".results.csv.tmp-" + mine + "-3",   // this (live) process's: kept
           ".a.tmp-1-0",                        // pid 1 is alive: kept
           "results.json.tmp-" + dead + "-0",   // not write_file_atomic's (no leading dot): kept
           ".b.tmp-" + dead + "-x",             // not a counter: kept
           ".c.tmp-99999999999999999999-0",     // not a pid: kept
           "notes.txt"}) {
    std::ofstream(dir / name) << "x";
  }
  fs::create_directories(dir / (".d.tmp-" + dead + "-0"));  // a folder: kept
  EXPECT_EQ(ejecta::remove_stale_temporaries(dir), 2u);
  EXPECT_EQ(listing(dir),
            (std::vector<std::string>{".a.tmp-1-0", ".b.tmp-" + dead + "-x",
                                      ".c.tmp-99999999999999999999-0", ".d.tmp-" + dead + "-0",
                                      ".results.csv.tmp-" + mine + "-3", "notes.txt",
                                      "results.json.tmp-" + dead + "-0"}));
  EXPECT_EQ(ejecta::remove_stale_temporaries(dir / "missing"), 0u);  // no folder: nothing, no throw

  // write_results and remove_results (the analyse and batch paths) clean up before they write.
  const Shot shot = ejecta::parse_shot(kMinimal, kOrigin);
  const std::string stale = ".results.json.tmp-" + dead + "-5";
  std::ofstream(dir / stale) << "{";
  ejecta::write_results(sample_result(), shot, dir, ejecta::Provenance{});
  EXPECT_FALSE(fs::exists(dir / stale));
  EXPECT_TRUE(fs::exists(dir / "results.json"));
  std::ofstream(dir / stale) << "{";
  ejecta::remove_results(dir);
  EXPECT_FALSE(fs::exists(dir / stale));
  EXPECT_FALSE(fs::exists(dir / "results.json"));
  fs::remove_all(dir);
}

TEST(WriteResults, CreatesFolderWithJsonAndCsv) {
  const fs::path dir = temp_dir("results") / "deeper" / "GB100_2";
  const Shot shot = ejecta::parse_shot(kMinimal, kOrigin);
  ejecta::Provenance provenance;
  provenance.inputs.push_back(ejecta::hash_input_text(kOrigin, kMinimal, "shot"));
  ejecta::write_results(sample_result(), shot, dir, provenance);
  EXPECT_EQ(listing(dir), (std::vector<std::string>{"results.csv", "results.json"}));
  std::ifstream in(dir / "results.json");
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const nlohmann::json j = nlohmann::json::parse(text);
  EXPECT_EQ(j["lines"][0]["windows"][1]["status"], "no_signal");
  // The provenance beside the tool's version, what the file was made from.
  EXPECT_EQ(j["made_from"], nlohmann::json(ejecta::provenance_to_json(provenance)));
  EXPECT_EQ(j["made_from"]["inputs"][0]["fnv1a64"], ejecta::fnv1a64_hex(kMinimal));
  EXPECT_LT(text.find("\"tool\""), text.find("\"made_from\""));
  EXPECT_FALSE(ejecta::results_to_json(sample_result(), shot).contains("made_from"));
  // DIR is a file: an error naming it, and the file is left as it was.
  const fs::path file = dir.parent_path() / "plain_file";
  std::ofstream(file) << "keep";
  try {
    ejecta::write_results(sample_result(), shot, file, provenance);
    ADD_FAILURE() << "no error";
  } catch (const InputError& e) {
    EXPECT_EQ(std::string(e.what()).rfind(file.string() + ": cannot create the results folder", 0),
              0u)
        << e.what();
  }
  std::ifstream kept(file);
  EXPECT_EQ(std::string(std::istreambuf_iterator<char>(kept), {}), "keep");
  fs::remove_all(dir.parent_path().parent_path());
}

// Found by fuzz/run.sh shot: toml++ 3.3.0 asserts in parse_key() on "[=" when built without
// NDEBUG; the shipped (Release) build must refuse it as a syntax error on one line.
TEST(ParseShot, FuzzFoundTableHeaderWithEqualsIsASyntaxError) {
  const std::string text = "[=frames]\nsource = \"rames]\nsource f\"\n";
  try {
    ejecta::parse_shot(text, "/fuzz/shot.toml");
    FAIL() << "expected InputError";
  } catch (const ejecta::InputError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("/fuzz/shot.toml:1:"), std::string::npos) << what;
    EXPECT_NE(what.find("syntax error"), std::string::npos) << what;
    EXPECT_EQ(what.find('\n'), std::string::npos) << what;
  }
}

// Found by fuzz/run.sh shot: a combining mark (U+031A) after a number made toml++ 3.3.0 reach
// TOML_UNREACHABLE (undefined behaviour). check_toml_text refuses non-ASCII outside strings and
// comments before toml++ sees the text; inside them it stays allowed.
TEST(ParseShot, FuzzFoundNonAsciiOutsideStringsIsRefusedFirst) {
  const std::string bad = "[frames]\nsource = \"frames\"\ninterval_ms = 2.0\nfirst_ms = 3\xcc\x9a\n";
  try {
    ejecta::parse_shot(bad, "/fuzz/shot.toml");
    FAIL() << "expected InputError";
  } catch (const ejecta::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("/fuzz/shot.toml:4:13: TOML syntax error: non-ASCII"),
              std::string::npos) << e.what();
  }
  EXPECT_NO_THROW(ejecta::check_toml_text("# Kadono et al., \xc3\xa9t\xc3\xa9\nname = \"GB\xc2\xb5\"\n"
                                          "s = '''\xe2\x80\x94\n'''\nt = \"\"\"a\\\"\xc3\xa9\"\"\"\n", "x"));
  EXPECT_THROW(ejecta::check_toml_text("a = 1 \xc2\xa0\n", "x"), ejecta::InputError);
}

// Found by fuzz/run.sh shot: toml++ 3.3.0 reaches the same TOML_UNREACHABLE when
// a backslash in a multi-line basic string is followed, directly or after ASCII whitespace and
// line breaks (a line-ending backslash), by a non-ASCII character. Refused before toml++ sees it.
TEST(ParseShot, FuzzFoundNonAsciiAfterABackslashInAMultiLineStringIsRefused) {
  // The fuzzer's input, byte for byte (18 backslashes, '^', 3 backslashes, U+FEBF).
  const std::string found = "\"\"\"\t-\tSSSSSeter_mm0\ngravity" + std::string(18, '\\') +
                            "^\\\\\\\xef\xba\xbf\\\"\"\"\t-\tavityeter";
  ASSERT_EQ(found.size(), 68u);
  try {
    ejecta::parse_shot(found, "/fuzz/shot.toml");
    FAIL() << "expected InputError";
  } catch (const ejecta::InputError& e) {
    EXPECT_EQ(std::string(e.what()),
              "/fuzz/shot.toml:2:29: TOML syntax error: non-ASCII character after a backslash in "
              "a multi-line string");
  }
  for (const char* bad : {"a = \"\"\"x\\\xc3\xa9\"\"\"\n", "a = \"\"\"x\\  \n  \xc3\xa9\"\"\"\n",
                          "a = \"\"\"x\\\n\xc3\xa9\"\"\"\n"}) {
    EXPECT_THROW(ejecta::check_toml_text(bad, "x"), ejecta::InputError) << bad;
  }
  // Still read: an escaped backslash before it, non-ASCII after other text, other strings.
  for (const char* good : {"a = \"\"\"x\\\\\xc3\xa9\"\"\"\n", "a = \"\"\"x\\\n y \xc3\xa9\"\"\"\n",
                           "a = \"x\\\\\xc3\xa9\"\n", "a = '''x\\\xc3\xa9'''\n"}) {
    EXPECT_NO_THROW(ejecta::check_toml_text(good, "x")) << good;
  }
  // Line numbers count the line break after a line-ending backslash.
  try {
    ejecta::check_toml_text("a = \"\"\"x\\\ny\\\nz\"\"\"\nb = \xc3\xa9\n", "x");
    FAIL() << "expected InputError";
  } catch (const ejecta::InputError& e) {
    EXPECT_EQ(std::string(e.what()).rfind("x:4:5: ", 0), 0u) << e.what();
  }
}

// Found by fuzz/run.sh shot, after the fix above: toml++ 3.3.0 reads a value
// that starts like a number or a date up to the next space, comma or bracket, testing every
// character for non-ASCII whitespace, quotes included; a quote there starts no string.
TEST(ParseShot, FuzzFoundNonAsciiInANumberTokenIsRefused) {
  // The fuzzer's input, byte for byte.
  const std::string found(
      "# Ur defNms = 2.0\nfirst_ms = 15eter[\0\0\0\0\0\0'[\0\0\0\0\0\0\0\0fram\xef\xba\xbf"
      "e\0\0\x03\0o.",
      66);
  try {
    ejecta::parse_shot(found, "/fuzz/shot.toml");
    FAIL() << "expected InputError";
  } catch (const ejecta::InputError& e) {
    EXPECT_EQ(std::string(e.what()),
              "/fuzz/shot.toml:2:39: TOML syntax error: non-ASCII character in a number or date");
  }
  for (const char* bad : {"a = 15eter'\xc3\xa9'\n", "a = 15=\"\xc3\xa9\"\n", "a = [1'\xc3\xa9']\n",
                          "a = [\n  [2,\n   -1'\xc3\xa9']]\n", "a = 1979-05-27'\xc3\xa9'\n",
                          "a = 1979-05-27 07'\xc3\xa9'\n", "a = {b = 1'\xc3\xa9'}\n"}) {
    EXPECT_THROW(ejecta::check_toml_text(bad, "x"), ejecta::InputError) << bad;
  }
  // Strings after numbers, in arrays and inline tables, keys that start with a digit.
  for (const char* good :
       {"a = 1 '\xc3\xa9'\n", "a = [1, '\xc3\xa9', \"\xc2\xb5\"]\n", "a = {b=1,c=\"\xc3\xa9\"}\n",
        "[t]\n12.\"\xc3\xa9\" = 1\n", "[[t]]\na = -2.5e3 # \xc2\xb5m\n", "a = true'\xc3\xa9'\n",
        "a = 1979-05-27 07:32:00 # \xc3\xa9\n"}) {
    EXPECT_NO_THROW(ejecta::check_toml_text(good, "x")) << good;
  }
}
