// The batch library (ejecta/io/batch.hpp) on tiny exact inputs: the summary statistics, the TOML
// override merge, globs, manifests, the resume fingerprint, and run_batch's worker pool (results
// with 4 threads byte-identical to those with 1; the FFTW plan cache is shared between them).
//
// Shots for run_batch: 6 frames of 160 x 100 px, 16-bit PNG, of Gaussian-blurred uniform noise
// (cv::RNG seeded per shot and frame, blur sigma 2 px, around 20000), orthographic 1 mm/px, curtain
// radius 120 mm, one 128-sample line: a texture with a Gaussian-like spectrum so the fit has
// something to fit. Its theta_c is not asserted (other tests do); only the batch's bookkeeping.
#include "ejecta/io/batch.hpp"

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <toml++/toml.h>

#include <nlohmann/json.hpp>

#include "ejecta/core/error.hpp"
#include "test_support.hpp"

namespace fs = std::filesystem;
using ejecta::test::slurp;
using json = nlohmann::json;

namespace {

std::vector<std::string> split(const std::string& line) {
  std::vector<std::string> out(1);
  for (char c : line) {
    if (c == ',') {
      out.emplace_back();
    } else {
      out.back() += c;
    }
  }
  return out;
}

// Each test's shots and manifests in a directory of its own.
class BatchFiles : public ::testing::Test {
 protected:
  void write(const fs::path& rel, const std::string& text) {
    fs::create_directories((root_ / rel).parent_path());
    std::ofstream(root_ / rel) << text;
  }
  void make_shot(const std::string& name, unsigned seed) {
    const fs::path dir = root_ / "shots" / name;
    fs::create_directories(dir / "frames");
    for (int i = 0; i < 6; ++i) {
      cv::RNG rng(seed * 100 + i);
      cv::Mat noise(100, 160, CV_32F);
      rng.fill(noise, cv::RNG::UNIFORM, -1.0, 1.0);
      cv::GaussianBlur(noise, noise, cv::Size(0, 0), 2.0);
      cv::Mat frame;
      noise.convertTo(frame, CV_16U, 40000.0, 20000.0);
      const fs::path file = dir / "frames" / (std::string("f") + std::to_string(i) + ".png");
      ASSERT_TRUE(cv::imwrite(file.string(), frame));
    }
    write(fs::path("shots") / name / "shot.toml", R"([frames]
source = "frames"
interval_ms = 2.0
first_ms = 30.0
[target]
crater_diameter_mm = 100.0
[camera]
mm_per_px = 1.0
impact_px = [80.0, 95.0]
[curtain]
radius = 120.0
[[lines]]
from_px = [16.0, 50.0]
to_px = [143.0, 50.0]
[analysis]
window_ms = 4.0
)");
  }
  const ejecta::test::TempDir dir_;
  const fs::path& root_ = dir_.path;
};

// ---------------------------------------------------------------------------------------------
// Statistics

using ejecta::ThetaStats;
using ejecta::theta_statistics;

TEST(ThetaStatistics, PlainMeanAndSampleSd) {
  // 0.05, 0.06, 0.07: mean 0.06, sd = sqrt((1e-4 + 0 + 1e-4) / 2) = 0.01.
  const ThetaStats s = theta_statistics({0.05, 0.06, 0.07}, {0.01, 0.01, 0.01});
  EXPECT_EQ(s.windows, 3);
  EXPECT_NEAR(*s.mean_rad, 0.06, 1e-15);
  EXPECT_NEAR(*s.sd_rad, 0.01, 1e-15);
  // Equal errors: the weighted mean is the plain one, its error 0.01 / sqrt(3).
  EXPECT_EQ(s.weighted_windows, 3);
  EXPECT_NEAR(*s.weighted_mean_rad, 0.06, 1e-15);
  EXPECT_NEAR(*s.weighted_err_rad, 0.01 / std::sqrt(3.0), 1e-15);
}

TEST(ThetaStatistics, WeightsAreInverseVariances) {
  // 0.04 +- 0.01 (w = 1e4) and 0.07 +- 0.02 (w = 2500): (400 + 175) / 12500 = 0.046,
  // error 1 / sqrt(12500).
  const ThetaStats s = theta_statistics({0.04, 0.07}, {0.01, 0.02});
  EXPECT_NEAR(*s.mean_rad, 0.055, 1e-15);
  EXPECT_NEAR(*s.weighted_mean_rad, 0.046, 1e-15);
  EXPECT_NEAR(*s.weighted_err_rad, 1.0 / std::sqrt(12500.0), 1e-15);
}

TEST(ThetaStatistics, MeanErrorTakesTheWindowsAsSeeingTheSameRays) {
  // Fully correlated errors (the summary's assumption): the mean's error is the mean error,
  // (0.01 + 0.02 + 0.03) / 3 = 0.02, not the independent 0.0374 / 3 = 0.0125.
  const ThetaStats s = theta_statistics({0.05, 0.06, 0.07}, {0.01, 0.02, 0.03});
  ASSERT_TRUE(s.mean_err_rad);
  EXPECT_NEAR(*s.mean_err_rad, 0.02, 1e-15);
  // A window without an error leaves the mean's error unknown, not smaller.
  EXPECT_FALSE(theta_statistics({0.05, 0.06}, {0.01, 0.0}).mean_err_rad);
}

TEST(CorrelatedMeanError, SpansIndependentToFullyCorrelated) {
  using ejecta::correlated_mean_error;
  const std::vector<double> sigma{0.01, 0.02, 0.02};
  // rho = 0: sqrt(1 + 4 + 4) 0.01 / 3 = 0.01; rho = 1: 0.05 / 3.
  EXPECT_NEAR(*correlated_mean_error(sigma, 0.0), 0.01, 1e-15);
  EXPECT_NEAR(*correlated_mean_error(sigma, 1.0), 0.05 / 3.0, 1e-15);
  // rho = 0.5: sqrt(9e-4 + 0.5 (25e-4 - 9e-4)) / 3 = sqrt(17e-4) / 3.
  EXPECT_NEAR(*correlated_mean_error(sigma, 0.5), std::sqrt(17e-4) / 3.0, 1e-15);
  // Four equal errors: the independent mean shrinks by 2, the correlated one not at all.
  const std::vector<double> four(4, 0.01);
  EXPECT_NEAR(*correlated_mean_error(four, 0.0), 0.005, 1e-15);
  EXPECT_NEAR(*correlated_mean_error(four, 1.0), 0.01, 1e-15);
  // Nothing to say: no values, a missing error, a correlation outside [0, 1].
  EXPECT_FALSE(correlated_mean_error({}, 1.0));
  EXPECT_FALSE(correlated_mean_error(std::vector<double>{0.01, NAN}, 1.0));
  EXPECT_FALSE(correlated_mean_error(std::vector<double>{0.01, -0.01}, 1.0));
  EXPECT_FALSE(correlated_mean_error(sigma, 1.5));
}

TEST(ThetaStatistics, TooFewWindowsGiveNoValueNotNaN) {
  const ThetaStats none = theta_statistics({}, {});
  EXPECT_EQ(none.windows, 0);
  EXPECT_FALSE(none.mean_rad);
  EXPECT_FALSE(none.sd_rad);
  EXPECT_FALSE(none.weighted_mean_rad);
  const ThetaStats one = theta_statistics({0.05}, {0.0});
  EXPECT_EQ(one.windows, 1);
  EXPECT_DOUBLE_EQ(*one.mean_rad, 0.05);
  EXPECT_FALSE(one.sd_rad);
  EXPECT_EQ(one.weighted_windows, 0);  // an error of 0 cannot be a weight
  EXPECT_FALSE(one.weighted_mean_rad);
  // Non-finite values are not windows (results.json has null there; this guards the API).
  const ThetaStats odd = theta_statistics({NAN, 0.05, INFINITY, 0.07}, {1, NAN, 1, 0.01});
  EXPECT_EQ(odd.windows, 2);
  EXPECT_NEAR(*odd.mean_rad, 0.06, 1e-15);
  EXPECT_EQ(odd.weighted_windows, 1);
  EXPECT_DOUBLE_EQ(*odd.weighted_mean_rad, 0.07);
}

TEST(SummariseResults, UsesOkWindowsInTheRangeOnly) {
  const json results = json::parse(R"({
    "shot": "S", "tau_ms": 140.0, "metadata": {"material": "sand", "velocity_km_s": "4.5"},
    "made_from": {"tool_version": "9.8.7",
                   "inputs": [{"role": "shot", "path": "S/shot.toml", "bytes": 3,
                               "fnv1a64": "00000000000000aa"},
                              {"role": "manifest", "path": "m.toml", "bytes": 4,
                               "fnv1a64": "00000000000000bb"}],
                   "frames": {"stat_fnv1a64": "00000000000000cc"}},
    "lines": [
      {"name": "a", "windows": [
        {"t_over_tau": 0.25, "theta_rad": 0.5,  "theta_err_rad": 0.01, "status": "ok"},
        {"t_over_tau": 0.30, "theta_rad": 0.05, "theta_err_rad": 0.01, "status": "ok"},
        {"t_over_tau": 0.50, "theta_rad": null, "theta_err_rad": null, "status": "no_signal"},
        {"t_over_tau": 0.60, "theta_rad": 0.9,  "theta_err_rad": 0.01, "status": "limb"},
        {"t_over_tau": 0.70, "theta_rad": 0.07, "theta_err_rad": null, "status": "ok"},
        {"t_over_tau": 0.81, "theta_rad": 0.5,  "theta_err_rad": 0.01, "status": "ok"}]},
      {"name": "b", "windows": []}]})");
  const auto rows = ejecta::summarise_results(results, {0.3, 0.8});
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_EQ(rows[0].shot, "S");
  EXPECT_EQ(rows[0].line, "a");
  EXPECT_EQ(rows[0].windows_total, 6);
  EXPECT_EQ(rows[0].stats.windows, 2);  // 0.30 (inclusive) and 0.70
  EXPECT_NEAR(*rows[0].stats.mean_rad, 0.06, 1e-15);
  EXPECT_EQ(rows[0].stats.weighted_windows, 1);  // 0.70 has no error
  EXPECT_EQ(rows[0].metadata.at("material"), "sand");
  for (const auto& row : rows) {  // the shot's provenance on each of its rows
    EXPECT_EQ(row.provenance.tool_version, "9.8.7");
    EXPECT_EQ(row.provenance.shot_toml_fnv1a64, "00000000000000aa");
    EXPECT_EQ(row.provenance.frames_stat_fnv1a64, "00000000000000cc");
  }
  EXPECT_EQ(rows[1].stats.windows, 0);
  EXPECT_FALSE(rows[1].stats.mean_rad);

  const std::string csv = ejecta::summary_csv(rows, {0.3, 0.8});
  std::istringstream in(csv);
  std::string header, a, b, extra;
  std::getline(in, header);
  std::getline(in, a);
  std::getline(in, b);
  EXPECT_FALSE(std::getline(in, extra));
  EXPECT_EQ(header,
            "shot,line,tau_ms,t_over_tau_lo,t_over_tau_hi,windows_total,windows,theta_mean_rad,"
            "theta_sd_rad,weighted_windows,theta_wmean_rad,theta_wmean_err_rad,"
            "theta_mean_err_rad,tool_version,shot_toml_fnv1a64,frames_stat_fnv1a64,material,"
            "velocity_km_s");
  const std::vector<std::string> fa = split(a);
  ASSERT_EQ(fa.size(), 18u) << a;
  EXPECT_EQ(std::vector<std::string>(fa.begin(), fa.begin() + 7),
            (std::vector<std::string>{"S", "a", "140", "0.3", "0.8", "6", "2"}));
  EXPECT_NEAR(std::stod(fa[7]), 0.06, 1e-15);
  EXPECT_NEAR(std::stod(fa[8]), std::sqrt(2.0) * 0.01, 1e-15);
  EXPECT_EQ(fa[9], "1");
  EXPECT_NEAR(std::stod(fa[10]), 0.05, 1e-15);
  EXPECT_NEAR(std::stod(fa[11]), 0.01, 1e-15);
  EXPECT_EQ(fa[12], "");  // one of the two windows has no error: the mean's is unknown
  EXPECT_EQ(fa[13], "9.8.7");
  EXPECT_EQ(fa[14], "00000000000000aa");
  EXPECT_EQ(fa[15], "00000000000000cc");
  EXPECT_EQ(fa[16], "sand");
  EXPECT_EQ(fa[17], "4.5");
  EXPECT_EQ(b, "S,b,140,0.3,0.8,0,0,,,0,,,,9.8.7,00000000000000aa,00000000000000cc,sand,4.5");
  // A results.json without provenance (an older one): empty cells.
  json old = results;
  old.erase("made_from");
  const auto plain = ejecta::summarise_results(old, {0.3, 0.8});
  std::istringstream plain_csv(ejecta::summary_csv(plain, {0.3, 0.8}));
  std::string plain_header, plain_row;
  std::getline(plain_csv, plain_header);
  std::getline(plain_csv, plain_row);
  EXPECT_EQ(plain_header, header);
  const std::vector<std::string> fp = split(plain_row);
  ASSERT_EQ(fp.size(), 18u) << plain_row;
  EXPECT_EQ(fp[13] + fp[14] + fp[15], "");
  // JSON: null for the missing values, and it reads back to the same CSV (the merge relies on it).
  const json j = ejecta::summary_json(rows, {0.3, 0.8});
  EXPECT_TRUE(j["rows"][1]["theta_mean_rad"].is_null());
  ejecta::TauRange back{};
  const auto again = ejecta::summary_rows_from_json(json::parse(j.dump()), "x", &back);
  EXPECT_EQ(ejecta::summary_csv(again, back), csv);
}

// ---------------------------------------------------------------------------------------------
// Overrides

TEST(MergeToml, TablesMergeOtherValuesReplace) {
  const std::string base = R"(name = "A"
[analysis]
window_ms = 10.0
fit_band = [10, 48]
[[lines]]
name = "one"
[[lines]]
name = "two"
)";
  const std::string over = R"([analysis]
window_ms = 20.0
[[lines]]
name = "three"
)";
  const toml::table merged = toml::parse(ejecta::merge_toml(base, over, "base.toml", "over"));
  EXPECT_EQ(merged["name"].value<std::string>(), "A");
  EXPECT_EQ(merged["analysis"]["window_ms"].value<double>(), 20.0);
  EXPECT_EQ(merged["analysis"]["fit_band"][1].value<int>(), 48);  // kept: tables merge
  ASSERT_EQ(merged["lines"].as_array()->size(), 1u);              // replaced: arrays do not
  EXPECT_EQ(merged["lines"][0]["name"].value<std::string>(), "three");
  // No overrides: the text itself, byte for byte.
  EXPECT_EQ(ejecta::merge_toml(base, "", "base.toml", "over"), base);
  // Doubles survive the round trip through text exactly.
  const toml::table exact = toml::parse(ejecta::merge_toml(
      "[a]\nx = 0.1\n", "[a]\ny = 1.2345678901234567\n", "b", "o"));
  EXPECT_EQ(exact["a"]["x"].value<double>(), 0.1);
  EXPECT_EQ(exact["a"]["y"].value<double>(), 1.2345678901234567);
}

TEST(MergeToml, SyntaxErrorNamesTheFile) {
  try {
    ejecta::merge_toml("[analysis\n", "a = 1\n", "shots/x/shot.toml", "batch.toml override");
    FAIL() << "no error";
  } catch (const ejecta::InputError& e) {
    EXPECT_EQ(std::string(e.what()).rfind("shots/x/shot.toml:1:", 0), 0u) << e.what();
  }
}

// ---------------------------------------------------------------------------------------------
// Globs and manifests

class Glob : public BatchFiles {};

TEST_F(Glob, StarQuestionAndDoubleStar) {
  write("a/s1/shot.toml", "");
  write("a/s2/shot.toml", "");
  write("a/s10/shot.toml", "");
  write("a/.hidden/shot.toml", "");
  write("b/deep/er/shot.toml", "");
  write("a/s1/other.toml", "");
  auto names = [&](const std::string& pattern) {
    std::vector<std::string> out;
    for (const fs::path& p : ejecta::glob_files(pattern, root_)) {
      out.push_back(p.lexically_relative(root_).string());
    }
    return out;
  };
  EXPECT_EQ(names("a/*/shot.toml"),
            (std::vector<std::string>{"a/s1/shot.toml", "a/s10/shot.toml", "a/s2/shot.toml"}));
  EXPECT_EQ(names("a/s?/shot.toml"), (std::vector<std::string>{"a/s1/shot.toml", "a/s2/shot.toml"}));
  EXPECT_EQ(names("a/s[12]/*.toml"),
            (std::vector<std::string>{"a/s1/other.toml", "a/s1/shot.toml", "a/s2/shot.toml"}));
  EXPECT_EQ(names("**/er/shot.toml"), (std::vector<std::string>{"b/deep/er/shot.toml"}));
  EXPECT_EQ(names("**/shot.toml").size(), 4u);  // not the hidden one
  EXPECT_EQ(names("a/s1/shot.toml"), (std::vector<std::string>{"a/s1/shot.toml"}));
  EXPECT_TRUE(names("a/s3/shot.toml").empty());
  EXPECT_TRUE(names("a/*").empty());  // folders are not files
  EXPECT_EQ(ejecta::glob_files((root_ / "a/s2/shot.toml").string(), "/nowhere").size(), 1u);
}

class ManifestTest : public BatchFiles {};

TEST_F(ManifestTest, EntriesOverridesAndDuplicates) {
  write("x/A/shot.toml", "");
  write("x/B/shot.toml", "");
  write("batch.toml", R"(shots = ["x/*/shot.toml", "x/A/shot.toml"]
[override]
analysis = { window_ms = 20.0 }
[[shot]]
path = "x/B/shot.toml"
override = { name = "B2" }
)");
  const ejecta::Manifest m = ejecta::load_manifest(root_ / "batch.toml");
  ASSERT_EQ(m.entries.size(), 2u);  // B once (its [[shot]] entry), A once (listed twice)
  EXPECT_EQ(m.entries[0].shot_toml, (root_ / "x/B/shot.toml").lexically_normal());
  EXPECT_EQ(m.entries[1].shot_toml, (root_ / "x/A/shot.toml").lexically_normal());
  const toml::table b = toml::parse(m.entries[0].overrides);
  EXPECT_EQ(b["name"].value<std::string>(), "B2");
  EXPECT_EQ(b["analysis"]["window_ms"].value<double>(), 20.0);  // [override] applies to all
  const toml::table a = toml::parse(m.entries[1].overrides);
  EXPECT_FALSE(a["name"]);
  EXPECT_NE(m.entries[0].origin.find("[[shot]][1]"), std::string::npos);
}

TEST_F(ManifestTest, ErrorsNameTheManifestAndTheKey) {
  auto error_of = [&](const std::string& text) {
    write("m.toml", text);
    try {
      ejecta::load_manifest(root_ / "m.toml");
    } catch (const ejecta::InputError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  write("x/A/shot.toml", "");
  EXPECT_NE(error_of("shotz = []").find("shotz: unknown key (did you mean shots?)"),
            std::string::npos);
  EXPECT_NE(error_of("shots = [\"y/*/shot.toml\"]").find("matches no file"), std::string::npos);
  EXPECT_NE(error_of("shots = [1]").find("shots: expected an array of strings"), std::string::npos);
  EXPECT_NE(error_of("[[shot]]\noverride = {}\n").find("path: missing"), std::string::npos);
  EXPECT_NE(error_of("[[shot]]\npath = \"x/A/shot.toml\"\nwindow = 1\n").find("window: unknown"),
            std::string::npos);
  EXPECT_NE(error_of("").find("no shots"), std::string::npos);
  EXPECT_EQ(error_of("shots = \"x/A/shot.toml\"\n"), "no error");
  for (const std::string& e : {error_of("shotz = []"), error_of("shots = [")}) {
    EXPECT_EQ(e.rfind((root_ / "m.toml").string(), 0), 0u) << e;
    EXPECT_EQ(e.find('\n'), std::string::npos) << e;
  }
  try {
    ejecta::load_manifest(root_ / "empty_dir_that_is_missing");
    FAIL();
  } catch (const ejecta::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("no such file"), std::string::npos) << e.what();
  }
}

TEST_F(ManifestTest, AFolderIsSearchedRecursively) {
  write("arch/2019/A/shot.toml", "");
  write("arch/2020/deep/B/shot.toml", "");
  write("arch/.trash/C/shot.toml", "");
  write("arch/2020/D/notashot.toml", "");
  const ejecta::Manifest m = ejecta::load_manifest(root_ / "arch");
  ASSERT_EQ(m.entries.size(), 2u);
  EXPECT_EQ(m.entries[0].shot_toml.parent_path().filename(), "A");
  EXPECT_EQ(m.entries[1].shot_toml.parent_path().filename(), "B");
  fs::create_directories(root_ / "nothing");
  EXPECT_THROW(ejecta::load_manifest(root_ / "nothing"), ejecta::InputError);
}

// ---------------------------------------------------------------------------------------------
// Fingerprint

class Fingerprint : public BatchFiles {};

TEST_F(Fingerprint, ChangesWithConfigFramesSizesAndTimes) {
  write("f/a1.png", "x");
  write("f/a2.png", "yy");
  write("f/notes.txt", "ignored");
  const fs::path dir = root_ / "f";
  const json base = ejecta::input_fingerprint("cfg", "", dir);
  EXPECT_EQ(base["frame_files"], 2);
  EXPECT_EQ(ejecta::input_fingerprint("cfg", "", dir), base);  // deterministic
  EXPECT_NE(ejecta::input_fingerprint("cfg2", "", dir)["config_fnv1a64"], base["config_fnv1a64"]);
  EXPECT_NE(ejecta::input_fingerprint("cfg", "x=1", dir)["config_fnv1a64"], base["config_fnv1a64"]);
  EXPECT_NE(ejecta::input_fingerprint("cf", "g", dir)["config_fnv1a64"], base["config_fnv1a64"]);
  // Files that are not frames do not count.
  write("f/notes.txt", "changed");
  EXPECT_EQ(ejecta::input_fingerprint("cfg", "", dir), base);
  // A frame's time, a frame's size, a new frame, times.csv: each changes it.
  fs::last_write_time(dir / "a1.png", fs::last_write_time(dir / "a1.png") + std::chrono::seconds(3));
  const json touched = ejecta::input_fingerprint("cfg", "", dir);
  EXPECT_NE(touched["frames_fnv1a64"], base["frames_fnv1a64"]);
  const auto t = fs::last_write_time(dir / "a2.png");
  write("f/a2.png", "zz!");
  fs::last_write_time(dir / "a2.png", t);
  const json resized = ejecta::input_fingerprint("cfg", "", dir);
  EXPECT_NE(resized["frames_fnv1a64"], touched["frames_fnv1a64"]);
  write("f/a3.png", "");
  const json added = ejecta::input_fingerprint("cfg", "", dir);
  EXPECT_EQ(added["frame_files"], 3);
  write("f/times.csv", "1\n2\n3\n");
  EXPECT_NE(ejecta::input_fingerprint("cfg", "", dir)["frames_fnv1a64"], added["frames_fnv1a64"]);
  // A single-file source: its size and time.
  write("v.cine", "abc");
  const json file = ejecta::input_fingerprint("cfg", "", root_ / "v.cine");
  EXPECT_EQ(file["frame_files"], 1);
  write("v.cine", "abcd");
  EXPECT_NE(ejecta::input_fingerprint("cfg", "", root_ / "v.cine"), file);
  EXPECT_THROW(ejecta::input_fingerprint("cfg", "", root_ / "missing"), ejecta::InputError);
}

// ---------------------------------------------------------------------------------------------
// Running

class RunBatch : public BatchFiles {};

TEST_F(RunBatch, FourThreadsGiveTheResultsOfOne) {
  for (int i = 0; i < 6; ++i) make_shot("s" + std::to_string(i), 3 + i);
  const ejecta::Manifest m = ejecta::load_manifest(root_ / "shots");
  ASSERT_EQ(m.entries.size(), 6u);
  ejecta::BatchOptions one, four;
  one.jobs = 1;
  four.jobs = 4;
  std::size_t progress_calls = 0, last_done = 0;
  four.progress = [&](const ejecta::BatchProgress& p) {
    ++progress_calls;
    EXPECT_EQ(p.done, last_done + 1);  // called under the lock, one shot at a time
    last_done = p.done;
    EXPECT_EQ(p.total, 6u);
  };
  const ejecta::BatchResult r1 = ejecta::run_batch(m, root_ / "one", one);
  const ejecta::BatchResult r4 = ejecta::run_batch(m, root_ / "four", four);
  EXPECT_EQ(r1.analysed, 6u);
  EXPECT_EQ(r4.analysed, 6u);
  EXPECT_EQ(progress_calls, 6u);
  for (int i = 0; i < 6; ++i) {
    const std::string s = "s" + std::to_string(i);
    const std::string a = slurp(root_ / "one" / s / "results.json");
    EXPECT_FALSE(a.empty());
    EXPECT_EQ(a, slurp(root_ / "four" / s / "results.json")) << s;
  }
  EXPECT_EQ(slurp(root_ / "one" / "summary.csv"), slurp(root_ / "four" / "summary.csv"));
  EXPECT_EQ(r1.brief().rfind("batch: 6 shots: analysed 6, skipped 0, failed 0", 0), 0u);
  // Again: all skipped.
  last_done = 0;
  const ejecta::BatchResult again = ejecta::run_batch(m, root_ / "four", four);
  EXPECT_EQ(again.skipped, 6u);
  EXPECT_EQ(progress_calls, 12u);
  EXPECT_EQ(slurp(root_ / "one" / "summary.csv"), slurp(root_ / "four" / "summary.csv"));
}

TEST_F(RunBatch, ShardsPartitionTheShotsByName) {
  for (int i = 0; i < 5; ++i) make_shot("s" + std::to_string(i), 3 + i);
  const ejecta::Manifest m = ejecta::load_manifest(root_ / "shots");
  std::vector<std::string> names;
  for (int k = 0; k < 3; ++k) {
    ejecta::BatchOptions o;
    o.jobs = 1;
    o.shard_index = k;
    o.shard_count = 3;
    for (const ejecta::BatchShot& s : ejecta::run_batch(m, root_ / ("k" + std::to_string(k)), o).shots) {
      names.push_back(s.name + "@" + std::to_string(k));
    }
  }
  std::sort(names.begin(), names.end());
  EXPECT_EQ(names, (std::vector<std::string>{"s0@0", "s1@1", "s2@2", "s3@0", "s4@1"}));
  ejecta::BatchOptions bad;
  bad.shard_index = 3;
  bad.shard_count = 3;
  EXPECT_THROW(ejecta::run_batch(m, root_ / "bad", bad), ejecta::InputError);
  EXPECT_FALSE(fs::exists(root_ / "bad"));
  // Merging all three equals one run.
  const ejecta::BatchResult merged =
      ejecta::merge_batches({root_ / "k0", root_ / "k1", root_ / "k2"}, root_ / "merged");
  EXPECT_EQ(merged.shots.size(), 5u);
  ejecta::BatchOptions all;
  all.jobs = 2;
  ejecta::run_batch(m, root_ / "all", all);
  EXPECT_EQ(slurp(root_ / "merged" / "summary.csv"), slurp(root_ / "all" / "summary.csv"));
}

TEST_F(RunBatch, AShotThatFailsLosesItsOldResults) {
  make_shot("s0", 3);
  make_shot("s1", 4);
  const ejecta::Manifest m = ejecta::load_manifest(root_ / "shots");
  ejecta::BatchOptions o;
  o.jobs = 2;
  ASSERT_EQ(ejecta::run_batch(m, root_ / "out", o).analysed, 2u);
  ASSERT_TRUE(fs::exists(root_ / "out" / "s1" / "results.json"));
  // The shot's config breaks: no stale numbers are left to be summarised.
  write("shots/s1/shot.toml", "[frames]\nsource = \"frames\"\n");
  const ejecta::BatchResult r = ejecta::run_batch(m, root_ / "out", o);
  EXPECT_EQ(r.failed, 1u);
  EXPECT_EQ(r.skipped, 1u);
  EXPECT_FALSE(fs::exists(root_ / "out" / "s1"));
  ASSERT_EQ(r.failures.size(), 1u);
  EXPECT_EQ(r.failures[0].shot, "s1");
  EXPECT_NE(r.failures[0].reason.find("shot.toml"), std::string::npos) << r.failures[0].reason;
  for (const ejecta::SummaryRow& row : r.summary) EXPECT_EQ(row.shot, "s0");
}

// A batch killed mid-write leaves write_file_atomic's temporaries (".NAME.tmp-PID-N"); the next
// run removes those of dead processes, in DIR and in the shot folders, skipped shots included.
TEST_F(RunBatch, AKilledRunsTemporariesAreRemovedNextTime) {
  make_shot("s0", 3);
  make_shot("s1", 4);
  const ejecta::Manifest m = ejecta::load_manifest(root_ / "shots");
  ejecta::BatchOptions o;
  o.jobs = 2;
  ASSERT_EQ(ejecta::run_batch(m, root_ / "out", o).analysed, 2u);
  const pid_t dead = ::fork();
  if (dead == 0) ::_exit(0);
  ::waitpid(dead, nullptr, 0);
  const std::string tag = ".tmp-" + std::to_string(dead) + "-0";
  const std::vector<fs::path> stale = {root_ / "out" / (".summary.csv" + tag),
                                       root_ / "out" / "s0" / (".inputs.json" + tag),
                                       root_ / "out" / "s1" / (".results.json" + tag)};
  for (const fs::path& f : stale) std::ofstream(f) << "half";
  fs::remove(root_ / "out" / "s1" / "inputs.json");  // s1 is redone, s0 skipped
  const ejecta::BatchResult r = ejecta::run_batch(m, root_ / "out", o);
  EXPECT_EQ(r.skipped, 1u);
  EXPECT_EQ(r.analysed, 1u);
  for (const fs::path& f : stale) EXPECT_FALSE(fs::exists(f)) << f;
  // Merging cleans its --out too.
  std::ofstream(root_ / "out" / (".summary.json" + tag)) << "half";
  ejecta::merge_batches({root_ / "out"}, root_ / "out");
  EXPECT_FALSE(fs::exists(root_ / "out" / (".summary.json" + tag)));
}

}  // namespace
