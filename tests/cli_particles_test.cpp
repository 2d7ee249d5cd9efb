// `ejecta particles` end to end through the built executable (EJECTA_CLI): curtain.json with
// docs/results.md's fields for valid input (sparse or not: exit 0), and for bad input exit 2, one
// line on stderr naming the file (and line), and no curtain.json.
#include <sys/wait.h>

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>

#include "cli_support.hpp"
#include "test_support.hpp"

namespace fs = std::filesystem;

namespace {

using ejecta::test::CliRun;
using ejecta::test::slurp;
const auto quote = ejecta::test::shell_quote;

const fs::path kData = fs::path(EJECTA_SOURCE_DIR) / "tests/data/particles";
const fs::path kLiggghts = fs::path(EJECTA_DATA_DIR) / "liggghts";

class CliParticles : public ::testing::Test {
 protected:
  fs::path out_dir() const { return dir_ / "out"; }

  CliRun particles(const std::string& args) const {
    return ejecta::test::run_cli("particles " + args + " --out " + quote(out_dir().string()), dir_);
  }

  void expect_bad_input(const CliRun& run, const std::string& piece) const {
    EXPECT_EQ(run.status, 2) << run.err;
    EXPECT_EQ(std::count(run.err.begin(), run.err.end(), '\n'), 1) << run.err;
    EXPECT_NE(run.err.find(piece), std::string::npos) << run.err;
    EXPECT_FALSE(fs::exists(out_dir() / "curtain.json"));
    EXPECT_FALSE(fs::exists(out_dir() / "curtain.csv"));
  }

  const ejecta::test::TempDir tmp_;
  const fs::path& dir_ = tmp_.path;
};

}  // namespace

TEST_F(CliParticles, RealDumpsGiveSparseEntriesInTimeOrder) {
  // Step 8000 holds only the grains above 75 mm (data/liggghts/README.md): every one the curtain
  // band (83-120 mm) counts.
  const fs::path t0 = kLiggghts / "dump_50k_v100.000000.txt.gz";
  const fs::path t40 = kLiggghts / "above_75mm" / "dump_50k_v100.008000.txt.gz";
  // Given out of order: the entries come back sorted by step.
  const CliRun run = particles(quote(t40.string()) + " " + quote(t0.string()) + " --dt-s 5e-6");
  ASSERT_EQ(run.status, 0) << run.err;
  ASSERT_TRUE(fs::exists(out_dir() / "curtain.json"));
  ASSERT_TRUE(fs::exists(out_dir() / "curtain.csv"));
  const auto j = nlohmann::json::parse(slurp(out_dir() / "curtain.json"));
  EXPECT_EQ(j["bins"], 512);
  EXPECT_EQ(j["band_mm"], nlohmann::json::array({83.0, 120.0}));
  EXPECT_EQ(j["fit_band"], nlohmann::json::array({10, 80}));
  EXPECT_EQ(j["crater_diameter_mm"], 155.0);
  EXPECT_NEAR(j["bed_height_mm"].get<double>(), 71.11, 1e-9);
  EXPECT_EQ(j["axis_mm"], nlohmann::json::array({0.0, 0.0}));
  const auto& times = j["times"];
  ASSERT_EQ(times.size(), 2u);
  const int steps[] = {0, 8000};
  const int grains[] = {36, 51};
  for (int i = 0; i < 2; ++i) {
    const auto& t = times[i];
    for (const char* key : {"t_ms", "t_over_tau", "theta_rad", "theta_err_rad", "va_over_vr",
                            "particles", "status", "step", "grains_per_box"}) {
      EXPECT_TRUE(t.contains(key)) << key;
    }
    EXPECT_EQ(t["step"], steps[i]);
    EXPECT_NEAR(t["t_ms"].get<double>(), steps[i] * 5e-3, 1e-9);
    EXPECT_EQ(t["particles"], grains[i]);
    EXPECT_EQ(t["status"], "sparse");
    EXPECT_TRUE(t["theta_rad"].is_null());
    EXPECT_TRUE(t["theta_err_rad"].is_null());
  }
  EXPECT_TRUE(times[1]["va_over_vr"].is_number());
  const std::string csv = slurp(out_dir() / "curtain.csv");
  EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), 3) << csv;
  EXPECT_NE(run.out.find("sparse"), std::string::npos);
}

TEST_F(CliParticles, WithoutStepZeroTheBedHeightMustBeGiven) {
  const std::string dump = quote((kData / "two_steps.dump").string());
  expect_bad_input(particles(dump), "--bed-height-mm");
  const CliRun run = particles(dump + " --bed-height-mm 50 --axis-mm 0,50");
  ASSERT_EQ(run.status, 0) << run.err;
  const auto j = nlohmann::json::parse(slurp(out_dir() / "curtain.json"));
  ASSERT_EQ(j["times"].size(), 2u);
  EXPECT_TRUE(j["times"][0]["t_ms"].is_null());  // no --dt-s
  EXPECT_TRUE(j["times"][0]["t_over_tau"].is_null());
  EXPECT_EQ(j["times"][0]["status"], "sparse");
  EXPECT_EQ(j["axis_mm"], nlohmann::json::array({0.0, 50.0}));
}

TEST_F(CliParticles, BadFileGivesExit2AndOneLine) {
  const std::string good = quote((kData / "two_steps.dump").string());
  expect_bad_input(
      particles(good + " " + quote((kData / "bad_number.dump").string()) + " --bed-height-mm 50"),
      "bad_number.dump:11:");
  expect_bad_input(particles(quote((kData / "truncated.dump.gz").string()) + " --bed-height-mm 50"),
                   "truncated.dump.gz");
  expect_bad_input(particles(good + " --bed-height-mm 50 --axis-mm 1"), "--axis-mm");
  expect_bad_input(particles(good + " --bed-height-mm 50 --bins 100"), "fit band");
}

TEST_F(CliParticles, PoissonTrialsReadCurtainsOfTheSameCounts) {
  const fs::path t0 = kLiggghts / "dump_50k_v100.000000.txt.gz";
  const fs::path t40 = kLiggghts / "above_75mm" / "dump_50k_v100.008000.txt.gz";
  const CliRun run = particles(quote(t0.string()) + " " + quote(t40.string()) +
                               " --no-significance-gate --poisson-trials 25 --poisson-seed 3");
  ASSERT_EQ(run.status, 0) << run.err;
  const auto j = nlohmann::json::parse(slurp(out_dir() / "curtain.json"));
  ASSERT_EQ(j["times"].size(), 2u);
  for (const auto& t : j["times"]) {
    EXPECT_EQ(t["power"].size(), 257u);  // n = 0 .. bins / 2
    const auto& null = t["poisson_null"];
    EXPECT_EQ(null["particles"], t["particles"]);
    EXPECT_EQ(null["trials"], 25);
    EXPECT_EQ(null["seed"], 3);
    int counted = 0;
    for (const auto& [status, count] : null["statuses"].items()) counted += count.get<int>();
    EXPECT_EQ(counted, 25);
    // Fewer grains than boxes: every curtain of that count is "sparse", none gives a theta_c.
    EXPECT_EQ(null["statuses"]["sparse"], 25);
    EXPECT_EQ(null["fitted"], 0);
    EXPECT_TRUE(null["theta_median_rad"].is_null());
  }
  EXPECT_NE(run.out.find("counting noise alone"), std::string::npos) << run.out;
  fs::remove_all(out_dir());
  expect_bad_input(particles(quote(t0.string()) + " --poisson-trials -1"), "--poisson-trials");
}
