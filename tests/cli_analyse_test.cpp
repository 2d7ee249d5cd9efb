// `ejecta analyse` end to end through the built executable (EJECTA_CLI): bad input gives exit 2,
// exactly one line on stderr naming the file / key / frame, and no results.json; good input gives
// exit 0, results.json with docs/results.md's fields, and the table on stdout.
//
// The shots are made here in a temporary folder: 5 frames of 256 x 200 pixels, 16-bit PNG, of
// Gaussian-blurred uniform noise (seed 7, blur sigma 3 px) around a mean of 20000 — a texture
// whose power spectrum falls off like a Gaussian, so the fit has something to fit. Its theta_c is
// not asserted here (the render -> analyse tests do that); only what the CLI promises.
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include "cli_support.hpp"
#include "test_support.hpp"

namespace fs = std::filesystem;

namespace {

using ejecta::test::CliRun;
using ejecta::test::shell_quote;
using ejecta::test::slurp;

const char* kShot = R"(name = "cli_shot"

[frames]
source = "frames"
interval_ms = 2.0
first_ms = 30.0

[target]
crater_diameter_mm = 200.0

[camera]
mm_per_px = 1.0
impact_px = [128.0, 190.0]

[curtain]
radius = 150.0

[[lines]]
name = "h90"
from_px = [64.0, 100.0]
to_px = [191.0, 100.0]

[analysis]
window_ms = 10.0
)";

cv::Mat texture(int width, int height, unsigned seed) {
  cv::RNG rng(seed);
  cv::Mat noise(height, width, CV_32F);
  rng.fill(noise, cv::RNG::UNIFORM, -1.0, 1.0);
  cv::GaussianBlur(noise, noise, cv::Size(0, 0), 3.0);
  cv::Mat out;
  noise.convertTo(out, CV_16U, 40000.0, 20000.0);
  return out;
}

class CliAnalyse : public ::testing::Test {
 protected:
  void SetUp() override {
    fs::create_directories(shot_dir_ / "frames");
    for (int i = 0; i < 5; ++i) write_frame(i, texture(256, 200, 7 + i));
    write_shot(kShot);
  }
  void write_frame(int i, const cv::Mat& image) {
    ASSERT_TRUE(cv::imwrite((shot_dir_ / "frames" / frame_file(i)).string(), image));
  }
  static std::string frame_file(int i) { return "f" + std::to_string(i) + ".png"; }
  void write_shot(const std::string& text) { std::ofstream(shot_dir_ / "shot.toml") << text; }
  void edit_shot(const std::string& from, const std::string& to) {
    std::string text = kShot;
    const auto at = text.find(from);
    ASSERT_NE(at, std::string::npos) << from;
    write_shot(text.replace(at, from.size(), to));
  }
  fs::path out_dir() const { return root_ / "out"; }

  // Runs `ejecta analyse shot.toml ARGS` in `cwd` (default: the test's root folder).
  CliRun analyse(const std::string& args, const fs::path& cwd = {}) const {
    return ejecta::test::run_cli("analyse " + shell_quote((shot_dir_ / "shot.toml").string()) + " " + args,
                                 root_, cwd.empty() ? root_ : cwd);
  }

  // The bad-input promise: exit 2, one line on stderr holding every `expected` piece, nothing in
  // the output folder.
  void expect_bad_input(const std::vector<std::string>& expected) const {
    const CliRun run = analyse("--out " + shell_quote(out_dir().string()));
    EXPECT_EQ(run.status, 2) << run.err;
    EXPECT_EQ(std::count(run.err.begin(), run.err.end(), '\n'), 1) << run.err;
    EXPECT_EQ(run.err.back(), '\n');
    for (const std::string& piece : expected) {
      EXPECT_NE(run.err.find(piece), std::string::npos) << "'" << piece << "' not in: " << run.err;
    }
    EXPECT_FALSE(fs::exists(out_dir() / "results.json"));
    EXPECT_FALSE(fs::exists(out_dir())) << "the output folder was created by a failed run";
    EXPECT_EQ(run.out, "");
  }

  const ejecta::test::TempDir dir_;
  const fs::path& root_ = dir_.path;
  const fs::path shot_dir_ = root_ / "cli_shot";
};

}  // namespace

TEST_F(CliAnalyse, GoodShotWritesResultsAndTable) {
  const CliRun run = analyse("--out " + shell_quote(out_dir().string()));
  ASSERT_EQ(run.status, 0) << run.err;
  // stderr may hold a progress summary, but no warning or error.
  EXPECT_EQ(run.err.find("warning"), std::string::npos) << run.err;
  EXPECT_EQ(run.err.find("error"), std::string::npos) << run.err;
  EXPECT_NE(run.out.find("results: " + (out_dir() / "results.json").string() + "\n"),
            std::string::npos)
      << run.out;
  EXPECT_NE(run.out.find("theta_rad"), std::string::npos) << run.out;  // the table's header
  ASSERT_TRUE(fs::exists(out_dir() / "results.json"));
  ASSERT_TRUE(fs::exists(out_dir() / "results.csv"));
  const std::string text = slurp(out_dir() / "results.json");
  EXPECT_EQ(text.find("NaN"), std::string::npos);
  EXPECT_EQ(text.find("nan"), std::string::npos);
  EXPECT_EQ(text.find("Infinity"), std::string::npos);
  const nlohmann::json j = nlohmann::json::parse(text);
  EXPECT_EQ(j["shot"], "cli_shot");
  EXPECT_NEAR(j["tau_ms"].get<double>(), 1000.0 * std::sqrt(0.2 / 9.81), 1e-9);
  ASSERT_EQ(j["lines"].size(), 1u);
  EXPECT_EQ(j["lines"][0]["name"], "h90");
  // Frames at 30 .. 38 ms: one window of five, reported at the median time.
  ASSERT_EQ(j["lines"][0]["windows"].size(), 1u);
  const nlohmann::json& w = j["lines"][0]["windows"][0];
  EXPECT_DOUBLE_EQ(w["t_ms"].get<double>(), 34.0);
  EXPECT_EQ(w["frames"].get<int>(), 5);
  for (const char* key : {"t_over_tau", "r_mm", "lambda_mm", "lambda_err_mm", "theta_rad",
                          "theta_err_rad", "status"}) {
    EXPECT_TRUE(w.contains(key)) << key;
  }
  // r = sqrt(R^2 + h^2): R = 150 mm given, the line 90 px = 90 mm above the impact row.
  EXPECT_NEAR(w["r_mm"].get<double>(), std::hypot(150.0, 90.0), 1e-6);
  if (w["status"] == "ok") {
    EXPECT_GT(w["theta_rad"].get<double>(), 0.0);
  } else {
    EXPECT_TRUE(w["theta_rad"].is_null());
  }
}

TEST_F(CliAnalyse, DefaultOutputIsResultsShotNameUnderTheCwd) {
  const fs::path cwd = root_ / "work";
  fs::create_directories(cwd);
  const CliRun run = analyse("--quiet --diagnostics", cwd);
  ASSERT_EQ(run.status, 0) << run.err;
  const fs::path dir = cwd / "results" / "cli_shot";
  EXPECT_TRUE(fs::exists(dir / "results.json"));
  EXPECT_EQ(run.out, "results: results/cli_shot/results.json\n");  // --quiet: no table
  // --diagnostics: one entry per window, with the window's spectrum (n = 0 .. 128/2).
  std::ifstream in(dir / "diagnostics.json");
  const nlohmann::json d = nlohmann::json::parse(in);
  ASSERT_EQ(d.size(), 1u);
  EXPECT_EQ(d[0]["line"], "h90");
  EXPECT_EQ(d[0]["k_per_mm"].size(), 65u);
  EXPECT_EQ(d[0]["power"].size(), 65u);
}

TEST_F(CliAnalyse, UnknownKeyIsBadInput) {
  edit_shot("window_ms = 10.0", "window_ms = 10.0\nwindow_msx = 3");
  expect_bad_input({"shot.toml: [analysis].window_msx: unknown key (did you mean window_ms?)"});
}

TEST_F(CliAnalyse, CorruptFrame) {
  std::ofstream(shot_dir_ / "frames" / frame_file(2), std::ios::trunc) << "not a PNG at all";
  expect_bad_input({frame_file(2)});
}

TEST_F(CliAnalyse, EmptyFramesDirectory) {
  fs::remove_all(shot_dir_ / "frames");
  fs::create_directories(shot_dir_ / "frames");
  expect_bad_input({"frames"});
}

TEST_F(CliAnalyse, FramesOfDifferentSizes) {
  write_frame(3, texture(128, 200, 99));
  expect_bad_input({frame_file(3)});
}

TEST_F(CliAnalyse, LineOutsideTheImage) {
  edit_shot("to_px = [191.0, 100.0]", "to_px = [300.0, 100.0]");
  expect_bad_input({"shot.toml", "h90"});
}

TEST_F(CliAnalyse, MissingKey) {
  edit_shot("mm_per_px = 1.0", "");
  expect_bad_input({"shot.toml", "[camera].mm_per_px", "missing"});
}

TEST_F(CliAnalyse, MistypedKey) {
  edit_shot("mm_per_px = 1.0", "mm_per_px = \"1.0\"");
  expect_bad_input({"shot.toml", "[camera].mm_per_px", "expected a number (mm/px), got a string"});
}

TEST_F(CliAnalyse, SyntaxError) {
  edit_shot("[curtain]", "[curtain");
  expect_bad_input({"shot.toml:15:", "TOML syntax error"});
}

TEST_F(CliAnalyse, MissingShotFile) {
  fs::remove(shot_dir_ / "shot.toml");
  expect_bad_input({"shot.toml", "cannot read"});
}

TEST_F(CliAnalyse, FailedRunLeavesNoEarlierResultsBehind) {
  ASSERT_EQ(analyse("--out " + shell_quote(out_dir().string())).status, 0);
  ASSERT_TRUE(fs::exists(out_dir() / "results.json"));
  std::ofstream(shot_dir_ / "frames" / frame_file(4), std::ios::trunc) << "broken";
  const CliRun run = analyse("--out " + shell_quote(out_dir().string()));
  EXPECT_EQ(run.status, 2);
  EXPECT_NE(run.err.find(frame_file(4)), std::string::npos) << run.err;
  EXPECT_FALSE(fs::exists(out_dir() / "results.json"));
  EXPECT_FALSE(fs::exists(out_dir() / "results.csv"));
}

// [[lines]] band_px (ours): an odd number of rows >= 1; the rows must fit in the image.
TEST_F(CliAnalyse, BandPxOutOfRangeIsBadInput) {
  for (const char* bad : {"0", "-3", "4"}) {
    edit_shot("to_px = [191.0, 100.0]", std::string("to_px = [191.0, 100.0]\nband_px = ") + bad);
    expect_bad_input({"shot.toml", "[[lines]][1].band_px", bad});
  }
  edit_shot("to_px = [191.0, 100.0]", "to_px = [191.0, 100.0]\nband_px = 2.5");
  expect_bad_input({"shot.toml", "[[lines]][1].band_px", "expected an integer"});
  // 203 rows about row 100 of a 200-row image: outside.
  edit_shot("to_px = [191.0, 100.0]", "to_px = [191.0, 100.0]\nband_px = 203");
  expect_bad_input({"shot.toml", "[[lines]] 'h90' band_px", "outside the 256x200 image"});
  // Without the arc mapping a band's rows have no common azimuths.
  edit_shot("window_ms = 10.0", "window_ms = 10.0\narc_correction = false");
  {
    std::string text = slurp(shot_dir_ / "shot.toml");
    text.replace(text.find("to_px = [191.0, 100.0]"), 22, "to_px = [191.0, 100.0]\nband_px = 5");
    write_shot(text);
  }
  expect_bad_input({"shot.toml", "[[lines]][1].band_px", "arc_correction = true"});
  // band_noise: "noise_band" or "rows"; "rows" needs two groups of 5 rows.
  edit_shot("to_px = [191.0, 100.0]", "to_px = [191.0, 100.0]\nband_px = 9\nband_noise = \"rows\"");
  expect_bad_input({"shot.toml", "[[lines]][1].band_noise", "band_px >= 11"});
  edit_shot("to_px = [191.0, 100.0]",
            "to_px = [191.0, 100.0]\nband_px = 11\nband_noise = \"pixels\"");
  expect_bad_input({"shot.toml", "[[lines]][1].band_noise"});
}

TEST_F(CliAnalyse, BandPxOfOneIsTheDefault) {
  const CliRun plain = analyse("--quiet --out " + shell_quote((root_ / "plain").string()));
  ASSERT_EQ(plain.status, 0) << plain.err;
  edit_shot("to_px = [191.0, 100.0]", "to_px = [191.0, 100.0]\nband_px = 1");
  const CliRun one = analyse("--quiet --out " + shell_quote(out_dir().string()));
  ASSERT_EQ(one.status, 0) << one.err;
  EXPECT_EQ(one.err.find("warning"), std::string::npos) << one.err;  // a known key
  EXPECT_EQ(slurp(root_ / "plain" / "results.csv"), slurp(out_dir() / "results.csv"));
  const nlohmann::json a = nlohmann::json::parse(slurp(root_ / "plain" / "results.json"));
  const nlohmann::json b = nlohmann::json::parse(slurp(out_dir() / "results.json"));
  EXPECT_EQ(a["lines"], b["lines"]);
  // A band of 9 rows runs on the same shot (texture is not a cone: only that it runs, no NaN).
  edit_shot("to_px = [191.0, 100.0]", "to_px = [191.0, 100.0]\nband_px = 9");
  const CliRun band = analyse("--quiet --out " + shell_quote((root_ / "band").string()));
  ASSERT_EQ(band.status, 0) << band.err;
  EXPECT_EQ(slurp(root_ / "band" / "results.json").find("NaN"), std::string::npos);
}

// [[lines]] ring_px (ours, analysis.hpp "Rings"): a ring needs the view from above, and the ring
// must lie in the image; either is bad input (exit 2, one line naming shot.toml and the key,
// nothing written). The same frames seen from above analyse (exit 0) with a ring that fits.
TEST_F(CliAnalyse, RingNeedsTheViewFromAboveAndTheImage) {
  const std::string ring = "[[lines]]\nname = \"r\"\nring_px = 60.0\nheight_mm = 30.0\n";
  // The shot's side view.
  edit_shot("[[lines]]\nname = \"h90\"\nfrom_px = [64.0, 100.0]\nto_px = [191.0, 100.0]\n", ring);
  expect_bad_input({"shot.toml", "[[lines]][1].ring_px", "pitch_deg = 90"});
  // From above, 1000 mm up; impact pixel (128, 100) in the 256 x 200 frames.
  std::string above = kShot;
  const std::string side = "mm_per_px = 1.0\nimpact_px = [128.0, 190.0]";
  above.replace(above.find(side), side.size(),
                "projection = \"perspective\"\nfocal_px = 800.0\nposition_mm = [0.0, 0.0, "
                "1000.0]\npitch_deg = 90.0\nimpact_px = [128.0, 100.0]");
  const std::string line = "[[lines]]\nname = \"h90\"\nfrom_px = [64.0, 100.0]\nto_px = [191.0, 100.0]\n";
  above.replace(above.find(line), line.size(), ring);
  write_shot(above);
  EXPECT_EQ(analyse("--out " + shell_quote(out_dir().string())).status, 0);
  ASSERT_TRUE(fs::exists(out_dir() / "results.json"));
  EXPECT_NE(slurp(out_dir() / "results.json").find("\"ring_px\""), std::string::npos);
  fs::remove_all(out_dir());
  write_shot(std::string(above).replace(above.find("ring_px = 60.0"), 14, "ring_px = 120.0"));
  expect_bad_input({"shot.toml", "'r' ring_px", "256x200"});
}

TEST_F(CliAnalyse, ThreadsDecodingTheFramesDoNotChangeTheResults) {
  // 12 frames of 16-bit PNG: read in turn, and by three threads (the line at row 100 of 200: the
  // lower rows are not decoded either way).
  for (int i = 5; i < 12; ++i) write_frame(i, texture(256, 200, 7 + i));
  edit_shot("window_ms = 10.0", "window_ms = 6.0");
  auto lines_of = [&](const std::string& threads) {
    const fs::path out = root_ / ("out" + threads);
    const CliRun run = analyse("-q --threads " + threads + " --out " + shell_quote(out.string()));
    EXPECT_EQ(run.status, 0) << run.err;
    return nlohmann::json::parse(slurp(out / "results.json"))["lines"];
  };
  const nlohmann::json one = lines_of("1");
  ASSERT_EQ(one[0]["windows"].size(), 4u);
  EXPECT_EQ(lines_of("3"), one);
  EXPECT_EQ(lines_of("0"), one);
  const CliRun bad = analyse("--threads -2 --out " + shell_quote(out_dir().string()));
  EXPECT_EQ(bad.status, 2) << bad.err;
  EXPECT_NE(bad.err.find("--threads"), std::string::npos) << bad.err;
  EXPECT_FALSE(fs::exists(out_dir()));
}
