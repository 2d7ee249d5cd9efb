// `ejecta batch` end to end through the built executable (EJECTA_CLI): failure isolation and exit
// 3, resume (skips, redoes what changed), --force, shards and --merge, the summary's numbers.
//
// The shots are made here: 10 frames of 200 x 120 px, 16-bit PNG, 2 ms apart from 15 ms, of an
// orthographic view (1 mm/px, impact at (100, 110)) of a curtain of given radius R = 100 mm whose
// brightness depends on the azimuth only: g(phi) = sum_m a_m cos(m phi + psi_m) with
// a_m = exp(-B m^2 / (2 (2 pi R)^2)), B = (theta_c r)^2, r = sqrt(R^2 + 50^2) on the line's row
// (h = 50 mm), theta_c = 0.06 and phases psi_m drawn per frame from the shot's seed; each column
// x has phi = asin((x - 100) / R). I = 20000 (1 + 0.2 g / g_rms). With D_c = 40 mm (tau = 63.9 ms)
// and 4 ms windows, the five windows sit at t/tau = 0.25 .. 0.50, four of them in 0.3-0.8. The
// values of theta_c are not asserted (the render -> analyse tests do that); the summary is
// checked against the windows in each results.json, computed again here.
#include <signal.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include "cli_support.hpp"
#include "test_support.hpp"

namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {

using ejecta::test::CliRun;
using ejecta::test::shell_quote;
using ejecta::test::slurp;

constexpr double kPi = 3.14159265358979323846;

cv::Mat curtain_frame(unsigned seed) {
  const int w = 200, h = 120;
  const double R = 100.0, r = std::sqrt(R * R + 50.0 * 50.0), theta = 0.06;
  const double B = (theta * r) * (theta * r);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> phase(0.0, 2.0 * kPi);
  std::vector<double> a, psi;
  double rms2 = 0.0;
  for (int m = 1; m <= 600; ++m) {
    const double k = m / (2.0 * kPi * R);
    a.push_back(std::exp(-B * k * k / 2.0));
    psi.push_back(phase(rng));
    rms2 += a.back() * a.back() / 2.0;
  }
  cv::Mat img(h, w, CV_16U);
  for (int x = 0; x < w; ++x) {
    const double phi = std::asin(std::clamp((x - 100.0) / R, -1.0, 1.0));
    double g = 0.0;
    for (std::size_t m = 0; m < a.size(); ++m) g += a[m] * std::cos((m + 1) * phi + psi[m]);
    const double v = 20000.0 * (1.0 + 0.2 * g / std::sqrt(rms2));
    for (int y = 0; y < h; ++y) img.at<std::uint16_t>(y, x) = cv::saturate_cast<std::uint16_t>(v);
  }
  return img;
}

std::string shot_toml(const std::string& name, const std::string& material, double velocity) {
  return "name = \"" + name + R"("
[frames]
source = "frames"
interval_ms = 2.0
first_ms = 15.0
[target]
crater_diameter_mm = 40.0
[camera]
mm_per_px = 1.0
impact_px = [100.0, 110.0]
[curtain]
radius = 100.0
[[lines]]
name = "h50"
from_px = [36.0, 60.0]
to_px = [163.0, 60.0]
[analysis]
window_ms = 4.0
[metadata]
material = ")" + material + R"("
velocity_km_s = )" + std::to_string(velocity) + "\n";
}

class CliBatch : public ::testing::Test {
 protected:
  void SetUp() override {
    make_shot("GB50_1", "glass beads", 4.1, 11);
    make_shot("GB50_2", "glass beads", 5.2, 23);
    make_shot("SS70_1", "silica sand", 3.3, 37);
    make_shot("XX_bad", "unknown", 2.0, 41);
    // A frame that is not an image: the shot's analysis throws InputError naming it.
    std::ofstream(root_ / "archive" / "XX_bad" / "frames" / "f3.png") << "not a png at all";
    std::ofstream(root_ / "batch.toml") << "shots = [\"archive/*/shot.toml\"]\n";
  }

  void make_shot(const std::string& name, const std::string& material, double v, unsigned seed) {
    const fs::path dir = root_ / "archive" / name;
    fs::create_directories(dir / "frames");
    for (int i = 0; i < 10; ++i) {
      ASSERT_TRUE(cv::imwrite((dir / "frames" / (std::string("f") + std::to_string(i) + ".png")).string(),
                              curtain_frame(seed * 100 + i)));
    }
    std::ofstream(dir / "shot.toml") << shot_toml(name, material, v);
  }

  CliRun ejecta(const std::string& args) const { return ejecta::test::run_cli(args, root_, root_); }
  CliRun batch(const std::string& out, const std::string& extra = "") const {
    return ejecta("batch batch.toml --out " + shell_quote((root_ / out).string()) + " " + extra);
  }

  const ejecta::test::TempDir dir_;
  const fs::path& root_ = dir_.path;
};

const std::vector<std::string> kGood = {"GB50_1", "GB50_2", "SS70_1"};

fs::file_time_type mtime(const fs::path& p) { return fs::last_write_time(p); }

TEST(CliBatchFrames, SyntheticShotIsAnalysable) {
  // The test shots must give ok windows, or the summary tests below would test nothing.
  const cv::Mat f = curtain_frame(1);
  double lo, hi;
  cv::minMaxLoc(f, &lo, &hi);
  EXPECT_GT(hi - lo, 2000.0);
  EXPECT_LT(hi, 65535.0);
}

TEST_F(CliBatch, BadShotIsRecordedAndTheOthersFinish) {
  const CliRun run = batch("out", "--jobs 2");
  EXPECT_EQ(run.status, 3) << run.out << run.err;
  for (const std::string& s : kGood) {
    EXPECT_TRUE(fs::exists(root_ / "out" / s / "results.json")) << s;
    EXPECT_TRUE(fs::exists(root_ / "out" / s / "inputs.json")) << s;
  }
  EXPECT_FALSE(fs::exists(root_ / "out" / "XX_bad" / "results.json"));
  const std::string failures = slurp(root_ / "out" / "failures.csv");
  std::istringstream lines(failures);
  std::string header, row, extra;
  std::getline(lines, header);
  std::getline(lines, row);
  EXPECT_EQ(header, "shot,file,reason");
  EXPECT_FALSE(std::getline(lines, extra)) << failures;
  EXPECT_EQ(row.rfind("XX_bad,", 0), 0u) << row;
  EXPECT_NE(row.find((fs::path("archive") / "XX_bad" / "shot.toml").string()), std::string::npos)
      << row;
  EXPECT_NE(row.find("f3.png"), std::string::npos) << "the reason names the frame: " << row;
  EXPECT_NE(run.out.find("analysed 3, skipped 0, failed 1"), std::string::npos) << run.out;
  // Not a terminal: no progress line on stderr, only the failure.
  EXPECT_EQ(run.err.find("\r"), std::string::npos);
  EXPECT_NE(run.err.find("XX_bad"), std::string::npos);
}

TEST_F(CliBatch, ResultsAreExactlyThoseOfAnalyse) {
  ASSERT_EQ(batch("out", "--jobs 2").status, 3);
  for (const std::string& s : kGood) {
    const fs::path single = root_ / "single" / s;
    const CliRun run = ejecta("analyse archive/" + s + "/shot.toml --quiet --out " +
                              shell_quote(single.string()));
    ASSERT_EQ(run.status, 0) << run.err;
    // The same text but for the provenance, which names the files as each was given them
    // (batch: absolute paths) and, for batch, the manifest too.
    auto parsed = [](const fs::path& file) { return nlohmann::ordered_json::parse(slurp(file)); };
    nlohmann::ordered_json in_batch = parsed(root_ / "out" / s / "results.json");
    nlohmann::ordered_json alone = parsed(single / "results.json");
    const nlohmann::ordered_json batch_p = in_batch["made_from"], alone_p = alone["made_from"];
    in_batch.erase("made_from");
    alone.erase("made_from");
    EXPECT_EQ(in_batch.dump(2), alone.dump(2));
    EXPECT_EQ(slurp(root_ / "out" / s / "results.csv"), slurp(single / "results.csv"));
    ASSERT_EQ(alone_p["inputs"].size(), 1u);
    ASSERT_EQ(batch_p["inputs"].size(), 2u);
    EXPECT_EQ(batch_p["inputs"][0]["role"], "shot");
    EXPECT_EQ(batch_p["inputs"][0]["fnv1a64"], alone_p["inputs"][0]["fnv1a64"]);
    EXPECT_EQ(fs::path(batch_p["inputs"][0]["path"].get<std::string>()),
              fs::absolute(root_ / "archive" / s / "shot.toml").lexically_normal());
    EXPECT_EQ(batch_p["inputs"][1]["role"], "manifest");
    EXPECT_EQ(batch_p["inputs"][1]["path"], "batch.toml");
    nlohmann::ordered_json frames_b = batch_p["frames"], frames_a = alone_p["frames"];
    frames_b.erase("source");
    frames_a.erase("source");
    EXPECT_EQ(frames_b, frames_a);
  }
}

TEST_F(CliBatch, SecondRunSkipsWhatIsCompleteAndRedoesWhatChanged) {
  ASSERT_EQ(batch("out").status, 3);
  std::map<std::string, fs::file_time_type> first;
  for (const std::string& s : kGood) first[s] = mtime(root_ / "out" / s / "results.json");

  CliRun run = batch("out");
  EXPECT_EQ(run.status, 3);  // the bad shot is retried, and fails again
  EXPECT_NE(run.out.find("analysed 0, skipped 3, failed 1"), std::string::npos) << run.out;
  for (const std::string& s : kGood) EXPECT_EQ(mtime(root_ / "out" / s / "results.json"), first[s]);

  // A frame touched: only that shot is redone.
  const fs::path frame = root_ / "archive" / "GB50_2" / "frames" / "f4.png";
  fs::last_write_time(frame, mtime(frame) + std::chrono::seconds(5));
  run = batch("out");
  EXPECT_NE(run.out.find("analysed 1, skipped 2, failed 1"), std::string::npos) << run.out;
  EXPECT_EQ(mtime(root_ / "out" / "GB50_1" / "results.json"), first["GB50_1"]);
  EXPECT_NE(mtime(root_ / "out" / "GB50_2" / "results.json"), first["GB50_2"]);
  EXPECT_EQ(mtime(root_ / "out" / "SS70_1" / "results.json"), first["SS70_1"]);

  // The config edited (same numbers, a comment): redone too, it is a different text.
  std::ofstream(root_ / "archive" / "SS70_1" / "shot.toml", std::ios::app) << "# edited\n";
  run = batch("out");
  EXPECT_NE(run.out.find("analysed 1, skipped 2, failed 1"), std::string::npos) << run.out;

  // Killed between results.json and inputs.json: inputs.json missing means not complete.
  fs::remove(root_ / "out" / "GB50_1" / "inputs.json");
  run = batch("out");
  EXPECT_NE(run.out.find("analysed 1, skipped 2, failed 1"), std::string::npos) << run.out;
  EXPECT_TRUE(fs::exists(root_ / "out" / "GB50_1" / "inputs.json"));

  // --force redoes every shot.
  run = batch("out", "--force");
  EXPECT_NE(run.out.find("analysed 3, skipped 0, failed 1"), std::string::npos) << run.out;

  // Once the bad shot is repaired, it is analysed and the batch exits 0.
  make_shot("XX_bad", "unknown", 2.0, 41);
  run = batch("out");
  EXPECT_EQ(run.status, 0) << run.out << run.err;
  EXPECT_NE(run.out.find("analysed 1, skipped 3, failed 0"), std::string::npos) << run.out;
  EXPECT_EQ(slurp(root_ / "out" / "failures.csv"), "shot,file,reason\n");
}

TEST_F(CliBatch, KilledMidwayLosesNothingFinished) {
  // Kill the batch (SIGKILL) as soon as its first shot is complete (its inputs.json, written
  // last, appears); every shot folder then holds either a complete result or no results.json, and
  // the next run only does what is missing.
  for (int i = 0; i < 6; ++i) make_shot("more_" + std::to_string(i), "glass beads", 4.0, 50 + i);
  const std::string command = "exec " + shell_quote(EJECTA_CLI) + " batch " +
                              shell_quote((root_ / "batch.toml").string()) + " --jobs 1 --out " +
                              shell_quote((root_ / "out").string()) + " >/dev/null 2>&1";
  const pid_t pid = ::fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    ::execl("/bin/sh", "sh", "-c", command.c_str(), static_cast<char*>(nullptr));
    ::_exit(127);
  }
  // Wait for that event, or for the batch to end on its own; the bound only keeps a hung batch
  // from hanging the test.
  const fs::path first_complete = root_ / "out" / "GB50_1" / "inputs.json";
  const auto give_up = std::chrono::steady_clock::now() + std::chrono::minutes(5);
  int status = 0;
  bool ended = false;
  while (!fs::exists(first_complete) && std::chrono::steady_clock::now() < give_up) {
    ended = ::waitpid(pid, &status, WNOHANG) == pid;
    if (ended) break;
    ::usleep(2000);
  }
  const bool seen = fs::exists(first_complete);
  if (!ended) {
    ::kill(pid, SIGKILL);
    ::waitpid(pid, &status, 0);
  }
  ASSERT_TRUE(seen) << (ended ? "the batch ended before its first shot was complete"
                              : "no shot was complete after 5 minutes");
  // It was killed mid-run, not finished before the kill.
  ASSERT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL) << "wait status " << status;
  std::size_t complete = 0;
  for (const auto& e : fs::directory_iterator(root_ / "out")) {
    if (!e.is_directory()) continue;
    const bool has_results = fs::exists(e.path() / "results.json");
    if (fs::exists(e.path() / "inputs.json")) {
      ++complete;
      EXPECT_TRUE(has_results) << e.path();
    }
    if (has_results) {
      EXPECT_NO_THROW(json::parse(slurp(e.path() / "results.json"))) << e.path();
    }
  }
  EXPECT_GE(complete, 1u);
  const CliRun run = batch("out");
  EXPECT_EQ(run.status, 3);
  EXPECT_NE(run.out.find("skipped " + std::to_string(complete)), std::string::npos) << run.out;
  EXPECT_NE(run.out.find("analysed " + std::to_string(9 - complete)), std::string::npos)
      << run.out;
}

TEST_F(CliBatch, ShardsCoverEveryShotOnceAndMergeEqualsOneRun) {
  ASSERT_EQ(batch("whole").status, 3);
  const CliRun s0 = batch("s0", "--shard 0/2"), s1 = batch("s1", "--shard 1/2");
  EXPECT_NE(s0.status, 2) << s0.err;
  EXPECT_NE(s1.status, 2) << s1.err;
  // Sorted by name: GB50_1 GB50_2 SS70_1 XX_bad -> shard 0: GB50_1, SS70_1; shard 1: the rest.
  std::multiset<std::string> seen;
  for (const char* dir : {"s0", "s1"}) {
    const json summary = json::parse(slurp(root_ / dir / "summary.json"));
    for (const json& s : summary["shots"]) seen.insert(s["name"].get<std::string>());
  }
  EXPECT_EQ(seen, (std::multiset<std::string>{"GB50_1", "GB50_2", "SS70_1", "XX_bad"}));
  EXPECT_TRUE(fs::exists(root_ / "s0" / "GB50_1" / "results.json"));
  EXPECT_TRUE(fs::exists(root_ / "s0" / "SS70_1" / "results.json"));
  EXPECT_TRUE(fs::exists(root_ / "s1" / "GB50_2" / "results.json"));
  EXPECT_FALSE(fs::exists(root_ / "s1" / "GB50_1"));

  const CliRun merged = ejecta("batch --merge s0 s1 --out merged");
  EXPECT_EQ(merged.status, 3) << merged.err;  // the merged batch has a failure
  EXPECT_EQ(slurp(root_ / "merged" / "summary.csv"), slurp(root_ / "whole" / "summary.csv"));
  EXPECT_EQ(slurp(root_ / "merged" / "failures.csv"),
            slurp(root_ / "whole" / "failures.csv"));

  // A shard merged twice is a shot in two shards: bad input to the merge.
  const CliRun twice = ejecta("batch --merge s0 s0 --out m2");
  EXPECT_EQ(twice.status, 2);
  EXPECT_NE(twice.err.find("two shards"), std::string::npos) << twice.err;
}

// mean / sd / weighted mean of the ok windows in [lo, hi], computed from results.json here.
struct Expected {
  int n = 0;
  double mean = 0, sd = 0, wmean = 0, werr = 0;
};
Expected expected_from(const json& line, double lo, double hi) {
  std::vector<double> th, er;
  for (const json& w : line["windows"]) {
    if (w["status"] != "ok" || w["theta_rad"].is_null()) continue;
    const double t = w["t_over_tau"].get<double>();
    if (t < lo || t > hi) continue;
    th.push_back(w["theta_rad"].get<double>());
    er.push_back(w["theta_err_rad"].get<double>());
  }
  Expected e;
  e.n = static_cast<int>(th.size());
  double s = 0, sw = 0, swx = 0;
  for (std::size_t i = 0; i < th.size(); ++i) {
    s += th[i];
    sw += 1 / (er[i] * er[i]);
    swx += th[i] / (er[i] * er[i]);
  }
  e.mean = s / e.n;
  double ss = 0;
  for (double x : th) ss += (x - e.mean) * (x - e.mean);
  e.sd = std::sqrt(ss / (e.n - 1));
  e.wmean = swx / sw;
  e.werr = 1 / std::sqrt(sw);
  return e;
}

TEST_F(CliBatch, SummaryIsTheMeanAndSdOfTheWindowsInRange) {
  for (const auto& [range, lo, hi] : {std::tuple<std::string, double, double>{"", 0.3, 0.8},
                                      {"--range 0.35,0.45", 0.35, 0.45}}) {
    const std::string out = range.empty() ? "default" : "narrow";
    ASSERT_EQ(batch(out, range).status, 3);
    const json summary = json::parse(slurp(root_ / out / "summary.json"));
    ASSERT_EQ(summary["rows"].size(), 3u);
    EXPECT_EQ(summary["t_over_tau_range"], json::array({lo, hi}));
    for (const json& row : summary["rows"]) {
      const std::string shot = row["shot"];
      const json results = json::parse(slurp(root_ / out / shot / "results.json"));
      const Expected e = expected_from(results["lines"][0], lo, hi);
      ASSERT_EQ(row["windows"].get<int>(), e.n) << shot;
      EXPECT_EQ(row["windows_total"].get<int>(), 5) << shot;
      ASSERT_GE(e.n, 2) << shot << ": the test shots should give ok windows in range";
      EXPECT_NEAR(row["theta_mean_rad"].get<double>(), e.mean, 1e-12 * e.mean) << shot;
      EXPECT_NEAR(row["theta_sd_rad"].get<double>(), e.sd, 1e-12 * e.mean) << shot;
      EXPECT_NEAR(row["theta_wmean_rad"].get<double>(), e.wmean, 1e-12 * e.mean) << shot;
      EXPECT_NEAR(row["theta_wmean_err_rad"].get<double>(), e.werr, 1e-12 * e.werr) << shot;
      EXPECT_EQ(row["metadata"]["material"], shot.rfind("GB", 0) == 0 ? "glass beads" : "silica sand");
    }
    if (range.empty()) {
      // t/tau of the windows: 0.25, 0.31, 0.38, 0.44, 0.50: four in 0.3-0.8 (when all ok).
      // In 0.35-0.45 only two: the range really selects.
      for (const json& row : summary["rows"]) EXPECT_LE(row["windows"].get<int>(), 4);
    } else {
      for (const json& row : summary["rows"]) EXPECT_LE(row["windows"].get<int>(), 2);
    }
    // Never NaN or Infinity: JSON that parses strictly (it has no NaN), CSV cells that are not.
    EXPECT_NO_THROW(json::parse(slurp(root_ / out / "summary.json")));
    for (const char* file : {"summary.csv", "failures.csv"}) {
      std::string text = slurp(root_ / out / file);
      std::transform(text.begin(), text.end(), text.begin(), ::tolower);
      std::replace(text.begin(), text.end(), '\n', ',');
      std::istringstream cells(text);
      for (std::string cell; std::getline(cells, cell, ',');) {
        for (const char* bad : {"nan", "-nan", "inf", "-inf", "infinity", "-infinity"}) {
          EXPECT_NE(cell, bad) << file;
        }
      }
    }
    // The CSV: header with the metadata columns, one row per shot and line.
    std::istringstream csv(slurp(root_ / out / "summary.csv"));
    std::string header;
    std::getline(csv, header);
    EXPECT_EQ(header,
              "shot,line,tau_ms,t_over_tau_lo,t_over_tau_hi,windows_total,windows,theta_mean_rad,"
              "theta_sd_rad,weighted_windows,theta_wmean_rad,theta_wmean_err_rad,"
              "theta_mean_err_rad,tool_version,shot_toml_fnv1a64,frames_stat_fnv1a64,material,"
              "velocity_km_s");
  }
}

TEST_F(CliBatch, FewWindowsGiveEmptyCellsNotNaN) {
  // A range holding one window: a mean, but no sd (empty cell / null).
  ASSERT_EQ(batch("one", "--range 0.42,0.46").status, 3);
  const json summary = json::parse(slurp(root_ / "one" / "summary.json"));
  for (const json& row : summary["rows"]) {
    ASSERT_LE(row["windows"].get<int>(), 1);
    EXPECT_TRUE(row["theta_sd_rad"].is_null());
    if (row["windows"] == 0) {
      EXPECT_TRUE(row["theta_mean_rad"].is_null());
    }
  }
  ASSERT_EQ(batch("none", "--range 0.9,1.0").status, 3);
  std::istringstream csv(slurp(root_ / "none" / "summary.csv"));
  std::string line;
  std::getline(csv, line);
  while (std::getline(csv, line)) {
    // windows_total 5, windows 0, no mean or sd, weighted_windows 0, no weighted mean, no error of
    // either mean, then the version.
    EXPECT_NE(line.find(",5,0,,,0,,,," EJECTA_VERSION ","), std::string::npos) << line;
  }
}

TEST_F(CliBatch, OverridesAreMergedAndValidated) {
  std::ofstream(root_ / "batch.toml") << R"(shots = ["archive/GB50_*/shot.toml"]
[[shot]]
path = "archive/SS70_1/shot.toml"
[shot.override.analysis]
window_ms = 10.0
[[shot]]
path = "archive/SS70_1/shot.toml"
[shot.override]
name = "SS70_1_two_lines"
[[shot.override.lines]]
name = "h40"
from_px = [36.0, 70.0]
to_px = [163.0, 70.0]
[[shot.override.lines]]
name = "h60"
from_px = [36.0, 50.0]
to_px = [163.0, 50.0]
[[shot]]
path = "archive/GB50_1/shot.toml"
[shot.override]
name = "GB50_1_badwindow"
analysis = { window_ms = -1.0 }
)";
  const CliRun run = batch("out");
  EXPECT_EQ(run.status, 3) << run.err;
  const json ss = json::parse(slurp(root_ / "out" / "SS70_1" / "results.json"));
  EXPECT_EQ(ss["settings"]["window_ms"], 10.0);
  EXPECT_EQ(ss["lines"][0]["windows"].size(), 2u);  // 10 frames of 2 ms, 10 ms windows
  const json two = json::parse(slurp(root_ / "out" / "SS70_1_two_lines" / "results.json"));
  ASSERT_EQ(two["lines"].size(), 2u);
  EXPECT_EQ(two["lines"][0]["name"], "h40");
  EXPECT_EQ(two["settings"]["window_ms"], 4.0);  // from the shot.toml, not overridden
  EXPECT_TRUE(fs::exists(root_ / "out" / "GB50_2" / "results.json"));
  // GB50_1 itself was listed by `shots`, but its [[shot]] entry replaces that: only the renamed
  // (and invalid) one runs.
  EXPECT_FALSE(fs::exists(root_ / "out" / "GB50_1"));
  const std::string failures = slurp(root_ / "out" / "failures.csv");
  EXPECT_NE(failures.find("GB50_1_badwindow"), std::string::npos) << failures;
  EXPECT_NE(failures.find("window_ms"), std::string::npos) << failures;
  EXPECT_EQ(failures.find("XX_bad"), std::string::npos) << "not in this manifest";
}

TEST_F(CliBatch, BadInputToTheBatchIsExit2) {
  // Two shots with one name: both shot.toml named.
  std::ofstream(root_ / "batch.toml") << "shots = [\"archive/GB50_*/shot.toml\"]\n"
                                         "[override]\nname = \"same\"\n";
  CliRun run = batch("out");
  EXPECT_EQ(run.status, 2);
  EXPECT_EQ(std::count(run.err.begin(), run.err.end(), '\n'), 1) << run.err;
  EXPECT_NE(run.err.find("GB50_1/shot.toml"), std::string::npos) << run.err;
  EXPECT_NE(run.err.find("GB50_2/shot.toml"), std::string::npos) << run.err;
  EXPECT_FALSE(fs::exists(root_ / "out"));

  std::ofstream(root_ / "batch.toml") << "shots = [\"nowhere/*/shot.toml\"]\n";
  run = batch("out");
  EXPECT_EQ(run.status, 2);
  EXPECT_NE(run.err.find("matches no file"), std::string::npos) << run.err;

  std::ofstream(root_ / "batch.toml") << "shots = [\"archive/*/shot.toml\"\n";
  run = batch("out");
  EXPECT_EQ(run.status, 2);
  EXPECT_NE(run.err.find("batch.toml:"), std::string::npos) << run.err;

  run = ejecta("batch missing.toml --out out");
  EXPECT_EQ(run.status, 2);
  EXPECT_NE(run.err.find("missing.toml"), std::string::npos) << run.err;

  run = ejecta("batch archive --out out --shard 2/2");
  EXPECT_EQ(run.status, 2);
  EXPECT_NE(run.err.find("--shard"), std::string::npos) << run.err;

  run = ejecta("batch archive --out out --range 0.8,0.3");
  EXPECT_EQ(run.status, 2);
  EXPECT_NE(run.err.find("--range"), std::string::npos) << run.err;
}

TEST_F(CliBatch, AFolderIsSearchedForShots) {
  const CliRun run = ejecta("batch archive --out out --jobs 2");
  EXPECT_EQ(run.status, 3) << run.err;
  for (const std::string& s : kGood) EXPECT_TRUE(fs::exists(root_ / "out" / s / "results.json"));
}

}  // namespace
