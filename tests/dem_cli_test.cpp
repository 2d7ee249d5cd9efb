// `ejecta simulate` end to end on a one-grain scene: files, curtain.json fields, bad input.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "test_support.hpp"

namespace {

const std::filesystem::path kRepo = EJECTA_SOURCE_DIR;

int run(const std::string& args, std::string* err) {
  const ejecta::test::TempDir tmp;
  const auto log = tmp / "stderr.txt";
  const int rc = std::system((std::string(EJECTA_CLI) + " " + args + " 2> " + log.string()).c_str());
  std::ifstream in(log);
  std::stringstream ss;
  ss << in.rdbuf();
  *err = ss.str();
  return WEXITSTATUS(rc);
}

}  // namespace

TEST(Simulate, WritesSnapshotsAndCurtainJson) {
  const ejecta::test::TempDir tmp;
  const auto out = tmp / "out";
  std::string err;
  ASSERT_EQ(run("simulate " + (kRepo / "scenes/dem/sphere_on_wall.toml").string() + " --out " +
                    out.string(),
                &err),
            0)
      << err;
  std::ifstream in(out / "curtain.json");
  const nlohmann::json j = nlohmann::json::parse(in);
  for (const char* key : {"particle_steps_per_s", "steps", "particles", "wall_s", "times"})
    EXPECT_TRUE(j.contains(key)) << key;
  EXPECT_EQ(j["particles"], 1);
  ASSERT_EQ(j["times"].size(), 1u);
  EXPECT_NEAR(j["times"][0]["t_ms"].get<double>(), 1.0, 0.01);
  EXPECT_TRUE(j["times"][0]["theta_rad"].is_null());
  const std::string dump = j["times"][0]["snapshot"];
  {  // curtain.csv: `ejecta particles`' columns, one row per snapshot, the JSON's values
    std::ifstream csv(out / "curtain.csv");
    std::string header, row, extra;
    ASSERT_TRUE(std::getline(csv, header));
    EXPECT_EQ(header.rfind("step,t_ms,t_over_tau,particles,grains_per_box,theta_rad,", 0), 0u)
        << header;
    ASSERT_TRUE(std::getline(csv, row));
    EXPECT_FALSE(std::getline(csv, extra));
    std::vector<std::string> f;
    std::stringstream ss(row);
    for (std::string c; std::getline(ss, c, ',');) f.push_back(c);
    ASSERT_GE(f.size(), 15u) << row;
    EXPECT_EQ(std::stol(f[0]), j["times"][0]["step"].get<long>());
    EXPECT_NEAR(std::stod(f[1]), j["times"][0]["t_ms"].get<double>(), 1e-9);
    EXPECT_EQ(f[5], "");  // theta_rad: null in the JSON, empty here
    EXPECT_EQ(f[13], j["times"][0]["status"].get<std::string>());
    EXPECT_EQ(f[14], dump);
  }
  std::ifstream d(out / dump);
  std::string line;
  std::getline(d, line);
  EXPECT_EQ(line, "ITEM: TIMESTEP");
  for (int i = 0; i < 8; ++i) std::getline(d, line);
  EXPECT_EQ(line, "ITEM: ATOMS id type x y z vx vy vz radius ");
  std::getline(d, line);
  std::istringstream row(line);
  int id, type;
  double x, y, z, vx, vy, vz, r;
  row >> id >> type >> x >> y >> z >> vx >> vy >> vz >> r;
  EXPECT_EQ(id, 1);
  EXPECT_DOUBLE_EQ(r, 0.7e-3);
  EXPECT_NEAR(vz / 0.5, 1.0, 0.01);  // bounced off the floor with e = 0.5
  EXPECT_NE(err.find("1 particles"), std::string::npos) << err;  // the summary line
  // The crater of the last snapshot is reported either way: one bouncing grain has no bed at rest.
  EXPECT_EQ(j["crater"]["status"], "no_bed");
  EXPECT_EQ(j["crater_diameter_mm"], 155.0);
  // Written by `ejecta particles`'s writer: its analysis settings, the tool and what was read.
  EXPECT_EQ(j["bins"], 512);
  EXPECT_EQ(j["tool"]["version"], EJECTA_VERSION);
  EXPECT_EQ(j["made_from"]["tool_version"], EJECTA_VERSION);
  ASSERT_EQ(j["made_from"]["inputs"].size(), 1u);
  EXPECT_EQ(j["made_from"]["inputs"][0]["role"], "scene");
  {
    std::ifstream scene(kRepo / "scenes/dem/sphere_on_wall.toml", std::ios::binary);
    std::stringstream text;
    text << scene.rdbuf();
    EXPECT_EQ(j["made_from"]["inputs"][0]["bytes"], text.str().size());
  }
  EXPECT_EQ(j["made_from"]["inputs"][0]["fnv1a64"].get<std::string>().size(), 16u);
  std::filesystem::remove_all(out);
  ASSERT_EQ(run("simulate " + (kRepo / "scenes/dem/sphere_on_wall.toml").string() + " --out " +
                    out.string() + " --crater-from-bed",
                &err),
            0)
      << err;
  std::ifstream again(out / "curtain.json");
  const nlohmann::json k = nlohmann::json::parse(again);
  EXPECT_EQ(k["crater_diameter_note"].get<std::string>().rfind("not measured (no_bed", 0), 0u)
      << k["crater_diameter_note"];
  EXPECT_EQ(k["times"][0]["t_over_tau"], j["times"][0]["t_over_tau"]);  // the default D_c kept
}

TEST(Simulate, BadSceneIsOneLineExitTwoNothingWritten) {
  const ejecta::test::TempDir dir;
  std::ofstream(dir / "bad.toml") << "[bed]\nradius = -1\n";
  std::string err;
  EXPECT_EQ(run("simulate " + (dir / "bad.toml").string() + " --out " + (dir / "out").string(),
                &err),
            2);
  EXPECT_NE(err.find("radius"), std::string::npos) << err;
  EXPECT_EQ(std::count(err.begin(), err.end(), '\n'), 1) << err;
  EXPECT_FALSE(std::filesystem::exists(dir / "out" / "curtain.json"));
}

TEST(Simulate, ReportAndNoCheckpointLeftBehind) {
  // --report writes the simulation page; a finished run leaves no checkpoint and says it did not
  // resume.
  const ejecta::test::TempDir tmp;
  const auto out = tmp / "out";
  std::string err;
  ASSERT_EQ(run("simulate " + (kRepo / "scenes/dem/sphere_on_wall.toml").string() + " --out " +
                    out.string() + " --report > /dev/null",
                &err),
            0)
      << err;
  EXPECT_TRUE(std::filesystem::exists(out / "report.html"));
  EXPECT_FALSE(std::filesystem::exists(out / "checkpoint.state"));
  EXPECT_FALSE(std::filesystem::exists(out / "checkpoint.state.json"));
  std::ifstream in(out / "curtain.json");
  const nlohmann::json j = nlohmann::json::parse(in);
  EXPECT_EQ(j["resumed"], false);
}

TEST(Simulate, AdaptiveStepIsReportedInCurtainJson) {
  // sphere_on_wall with the adaptive step: the bounce keeps e = 0.5, curtain.json gives the
  // steps taken (dt_stats) and no single dt_s (t = step * dt_s would be wrong).
  const ejecta::test::TempDir dir;
  std::ifstream src(kRepo / "scenes/dem/sphere_on_wall.toml");
  std::stringstream text;
  text << src.rdbuf();
  std::string scene = text.str();
  const std::string section = "[simulation]\n";
  scene.insert(scene.find(section) + section.size(), "adaptive_dt = true\n");
  std::ofstream(dir / "scene.toml") << scene;
  std::string err;
  ASSERT_EQ(run("simulate " + (dir / "scene.toml").string() + " --out " + (dir / "out").string(),
                &err),
            0)
      << err;
  std::ifstream in(dir / "out" / "curtain.json");
  const nlohmann::json j = nlohmann::json::parse(in);
  EXPECT_TRUE(j["dt_s"].is_null());
  const nlohmann::json& d = j["dt_stats"];
  EXPECT_TRUE(d["adaptive"].get<bool>());
  EXPECT_LT(d["min_s"].get<double>(), d["max_s"].get<double>());
  EXPECT_LE(d["min_s"].get<double>(), d["median_s"].get<double>());
  EXPECT_LE(d["median_s"].get<double>(), d["max_s"].get<double>());
  EXPECT_GT(d["history_t_ms_dt_s_speed"].size(), 1u);
  EXPECT_TRUE(j["phases"].back()["time_step"]["adaptive"].get<bool>());
  EXPECT_NEAR(j["times"][0]["t_ms"].get<double>(), 1.0, 0.01);
  std::ifstream dump(dir / "out" / j["times"][0]["snapshot"].get<std::string>());
  std::string line;
  for (int i = 0; i < 10; ++i) std::getline(dump, line);
  std::istringstream row(line);
  int id, type;
  double x, y, z, vx, vy, vz, r;
  row >> id >> type >> x >> y >> z >> vx >> vy >> vz >> r;
  EXPECT_NEAR(vz / 0.5, 1.0, 0.01);  // bounced off the floor with e = 0.5
}

TEST(Simulate, ProgressLinesIntoALogGiveStepsTimeRateAndEta) {
  // stderr is a file here: one line per report with --progress-every 0. The pour's line says its
  // end is at most (it stops at rest); the impact's counts toward the last snapshot (2 ms) across
  // its segments, and its steps only grow.
  const ejecta::test::TempDir tmp;
  const auto out = tmp / "out";
  std::string err;
  ASSERT_EQ(run("simulate " + (kRepo / "scenes/dem/small_impact.toml").string() + " --out " +
                    out.string() + " --progress-every 0 --checkpoint-every 1 > /dev/null",
                &err),
            0)
      << err;
  std::istringstream lines(err);
  std::string line;
  int settle = 0, impact = 0;
  long last_step = -1;
  double last_t = -1.0;
  while (std::getline(lines, line)) {
    long step = 0;
    double t = 0.0, end = 0.0, rate = 0.0;
    if (std::sscanf(line.c_str(), "impact: step %ld, %lf / %lf s simulated, %lf", &step, &t, &end,
                    &rate) == 4) {
      ++impact;
      EXPECT_DOUBLE_EQ(end, 0.002) << line;
      EXPECT_GT(step, last_step) << line;
      EXPECT_GE(t, last_t) << line;
      EXPECT_LE(t, end * (1 + 1e-9)) << line;
      EXPECT_GT(rate, 0.0) << line;
      EXPECT_NE(line.find(", ETA "), std::string::npos) << line;
      EXPECT_EQ(line.find("at most"), std::string::npos) << line;
      last_step = step, last_t = t;
    } else if (std::sscanf(line.c_str(), "settle: step %ld, %lf / %lf", &step, &t, &end) == 3) {
      ++settle;
      EXPECT_DOUBLE_EQ(end, 0.15) << line;  // the scene's settle_time
      EXPECT_NE(line.find("ETA at most "), std::string::npos) << line;
    }
  }
  EXPECT_GT(settle, 0) << err;
  EXPECT_GT(impact, 1) << err;
}
