// `ejecta rays`: the CLI on a shipped site, and bad input (exit 2, one line, nothing written).
#include <gtest/gtest.h>

#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>

#include "cli_support.hpp"

namespace {

namespace fs = std::filesystem;
using ejecta::test::CliRun;
using ejecta::test::run_cli;
using ejecta::test::slurp;

fs::path scratch_dir(const std::string& name) {
  const fs::path dir =
      fs::temp_directory_path() / ("ejecta_cli_rays_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

TEST(CliRays, WritesResultsWithoutNaNOnAShippedSite) {
  const fs::path dir = scratch_dir("ok");
  const fs::path site = fs::path(EJECTA_SOURCE_DIR) / "sites" / "mercury_sss_debussy.toml";
  const CliRun r =
      run_cli("rays \"" + site.string() + "\" --out \"" + (dir / "out").string() + "\"", dir);
  ASSERT_EQ(r.status, 0) << r.err;
  const std::string text = slurp(dir / "out" / "results.json");
  EXPECT_EQ(text.find("NaN"), std::string::npos);
  EXPECT_EQ(text.find("Infinity"), std::string::npos);
  const nlohmann::json j = nlohmann::json::parse(text);
  EXPECT_EQ(j["site"], "mercury_sss_debussy");
  ASSERT_EQ(j["craters"].size(), 1u);
  const auto& crater = j["craters"][0];
  EXPECT_EQ(crater["name"], "Debussy");
  ASSERT_FALSE(crater["rings"].empty());
  for (const auto& ring : crater["rings"]) {
    ASSERT_TRUE(ring["status"].is_string());
    for (const char* key : {"distance_km", "distance_rim", "r_km", "lambda_km", "lambda_err_km",
                            "theta_rad", "theta_err_rad"})
      EXPECT_TRUE(ring.contains(key)) << key;
    if (ring["status"] == "ok") {
      EXPECT_TRUE(ring["theta_rad"].is_number());
      // lambda in map pixels: the 2k map's pixel is 2439.4 km * pi / 1024 north-south.
      const double pixel_km = 2439.4 * 3.14159265358979323846 / 1024;
      EXPECT_NEAR(ring["lambda_px"].get<double>(), ring["lambda_km"].get<double>() / pixel_km,
                  1e-9);
      EXPECT_NEAR(ring["theta_rad"].get<double>(),
                  ring["lambda_km"].get<double>() / ring["r_km"].get<double>(), 1e-12);
    } else {
      EXPECT_TRUE(ring["theta_rad"].is_null());
    }
  }
  EXPECT_TRUE(crater["azimuthal"]["status"].is_string());
  EXPECT_TRUE(fs::exists(dir / "out" / "results.csv"));
  EXPECT_GT(fs::file_size(dir / "out" / "Debussy_unwrap.png"), 1000u);
  EXPECT_GT(fs::file_size(dir / "out" / "Debussy_map.png"), 1000u);
  EXPECT_GT(fs::file_size(dir / "out" / "Debussy_spectrum.png"), 1000u);
  EXPECT_NE(r.out.find("azimuthal"), std::string::npos) << r.out;
  fs::remove_all(dir);
}

TEST(CliRays, BadInputExitsTwoWithOneLineAndWritesNothing) {
  const fs::path dir = scratch_dir("bad");
  {
    std::ofstream site(dir / "bad.toml");
    site << "body_radius_km = 1737.4\n[map]\nfile = \"map.png\"\n[[craters]]\nname = \"A\"\n"
            "lat = 0.0\nlon = 0.0\n";  // no rim_radius_km
  }
  CliRun r = run_cli(
      "rays \"" + (dir / "bad.toml").string() + "\" --out \"" + (dir / "out").string() + "\"", dir);
  EXPECT_EQ(r.status, 2);
  EXPECT_NE(r.err.find("rim_radius_km"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("bad.toml"), std::string::npos) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_FALSE(fs::exists(dir / "out" / "results.json"));

  // A valid SITE.toml whose map file does not exist.
  {
    std::ofstream site(dir / "nomap.toml");
    site << "body_radius_km = 1737.4\n[map]\nfile = \"missing.png\"\n[[craters]]\nname = \"A\"\n"
            "lat = 0.0\nlon = 0.0\nrim_radius_km = 10.0\n";
  }
  r = run_cli(
      "rays \"" + (dir / "nomap.toml").string() + "\" --out \"" + (dir / "out2").string() + "\"",
      dir);
  EXPECT_EQ(r.status, 2);
  EXPECT_NE(r.err.find("missing.png"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir / "out2" / "results.json"));

  r = run_cli("rays \"" + (dir / "absent.toml").string() + "\"", dir);
  EXPECT_EQ(r.status, 2);
  fs::remove_all(dir);
}

}  // namespace
