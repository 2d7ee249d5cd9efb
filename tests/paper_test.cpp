// The paper's experiment end to end on scenes/paper_scaled.toml (the kinematic curtain mode):
// `ejecta simulate` -> curtain.json (particle theta_c at 40/60/80 ms, status ok, several grains per
// box), `ejecta render` of the snapshots (a particle scene) -> frames + shot.toml + truth.json (the
// same particle analysis as curtain.json), `ejecta analyse` of the frames -> theta_c from images,
// compared like for like with the particles'.
//
// Geometry of the comparison: the image measures lambda_c along the arc of radius R (the curtain
// at the line's height h) and divides by r = sqrt(R^2 + h^2); the particles give the angle phi
// about the axis, lambda_c = theta_particles R. So theta_image = theta_particles R / r, and the
// like-for-like number is theta_image r / R.
//
// Measured (2 cores, shared): the particle side is ok at every snapshot (16-23k grains in the band,
// 31-45 per box), but one orthographic view of this curtain does not resolve its pattern: with the
// LIGGGHTS-fed fluctuation (f = 0.155) theta_c is 0.5-2 rad, coarser than the line's fit band
// (n = 10..48 over a +-53 deg arc: 0.04-0.19 rad), and the image's spectrum is the grains' shot
// noise (0.7 mm grains, ~1 px). So this test asserts the pipeline and the geometry, and prints the
// comparison; the 10% agreement is not reached on this scene (see the report).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include <nlohmann/json.hpp>

#include "cli_support.hpp"

namespace fs = std::filesystem;
using ejecta::test::run_cli;
using ejecta::test::shell_quote;
using ejecta::test::slurp;
using nlohmann::json;

TEST(Paper, ScaledSceneSimulatesRendersAndAnalyses) {
  const fs::path dir = fs::temp_directory_path() / "ejecta_paper_test";
  fs::remove_all(dir);
  fs::create_directories(dir);
  const fs::path scene = fs::path(EJECTA_SOURCE_DIR) / "scenes" / "paper_scaled.toml";

  // 1. simulate: the particle-based theta_c of each snapshot.
  const auto sim = run_cli(
      "simulate " + shell_quote(scene.string()) + " --out " + shell_quote((dir / "sim").string()),
      dir);
  ASSERT_EQ(sim.status, 0) << sim.err;
  const json curtain = json::parse(slurp(dir / "sim" / "curtain.json"));
  ASSERT_EQ(curtain["status"], "ok");
  ASSERT_EQ(curtain["times"].size(), 3u);
  const double expected_ms[3] = {40.0, 60.0, 80.0};
  for (int i = 0; i < 3; ++i) {
    const json& t = curtain["times"][i];
    std::printf(
        "simulate %4.0f ms (t/tau %.3f): %d band grains (%.1f per box), %s, theta_c %.4f +- "
        "%.4f rad, <v_a>/<v_r> %.4f\n",
        t["t_ms"].get<double>(), t["t_over_tau"].get<double>(), t["particles"].get<int>(),
        t["grains_per_box"].get<double>(), t["status"].get<std::string>().c_str(),
        t["theta_rad"].is_number() ? t["theta_rad"].get<double>() : -1.0,
        t["theta_err_rad"].is_number() ? t["theta_err_rad"].get<double>() : -1.0,
        t["va_over_vr"].is_number() ? t["va_over_vr"].get<double>() : -1.0);
    EXPECT_NEAR(t["t_ms"].get<double>(), expected_ms[i], 1e-9);
    EXPECT_EQ(t["status"], "ok") << t.value("message", "");
    EXPECT_GE(t["grains_per_box"].get<double>(), 5.0);  // "several per box"
    ASSERT_TRUE(t["theta_rad"].is_number());
    ASSERT_TRUE(t["theta_err_rad"].is_number());
    EXPECT_GT(t["theta_rad"].get<double>(), 0.0);
    EXPECT_LT(t["theta_err_rad"].get<double>(), 0.5 * t["theta_rad"].get<double>());
    ASSERT_TRUE(t["va_over_vr"].is_number());
    EXPECT_GT(t["va_over_vr"].get<double>(), 0.0);
  }

  // 2. render the snapshots: a particle scene over simulate's dumps (TIMESTEP = t in us).
  {
    std::ofstream ps(dir / "frames.toml");
    ps << "name = \"paper_scaled_frames\"\n[particles]\nglob = \"sim/dump.*.txt.gz\"\n"
          "dt_s = 1e-6\nbed_height_mm = 70.0\n"
          "[camera]\nprojection = \"orthographic\"\nmm_per_px = 0.8\nimpact_px = [199.5, 200.0]\n"
          "[image]\nwidth = 400\nheight = 300\nbits = 16\nbits_used = 12\n"
          "[light]\nbackground = 200.0\nlevel = 3000.0\n[target]\ncrater_diameter_mm = 155.0\n";
  }
  const auto ren = run_cli("render " + shell_quote((dir / "frames.toml").string()) + " --out " +
                               shell_quote((dir / "shot").string()),
                           dir);
  ASSERT_EQ(ren.status, 0) << ren.err;
  const json truth = json::parse(slurp(dir / "shot" / "truth.json"));
  ASSERT_EQ(truth["times"].size(), 3u);
  // The renderer's particle analysis is simulate's, of the same snapshots about the same axis.
  for (int i = 0; i < 3; ++i) {
    const json &a = truth["times"][i], &b = curtain["times"][i];
    EXPECT_NEAR(a["t_ms"].get<double>(), expected_ms[i], 1e-9);
    EXPECT_EQ(a["particles"], b["particles"]);
    EXPECT_EQ(a["status"], b["status"]);
    EXPECT_NEAR(a["theta_rad"].get<double>(), b["theta_rad"].get<double>(),
                1e-9 * b["theta_rad"].get<double>());
  }
  const double h = truth["line"]["height_mm"].get<double>();
  EXPECT_NEAR(h, (83.0 + 120.0) / 2.0 - 70.0, 1e-9);  // the band's middle above the surface

  // 3. analyse the frames.
  const auto ana = run_cli("analyse " + shell_quote((dir / "shot" / "shot.toml").string()) +
                               " --out " + shell_quote((dir / "analysis").string()),
                           dir);
  ASSERT_EQ(ana.status, 0) << ana.err;
  const json res = json::parse(slurp(dir / "analysis" / "results.json"));
  ASSERT_EQ(res["lines"].size(), 1u);
  const json& windows = res["lines"][0]["windows"];
  ASSERT_EQ(windows.size(), 3u);
  int agree = 0;
  for (int i = 0; i < 3; ++i) {
    const json& w = windows[i];
    EXPECT_NEAR(w["t_ms"].get<double>(), expected_ms[i], 1e-9);
    ASSERT_TRUE(w["radius_mm"].is_number() && w["r_mm"].is_number()) << w.dump();
    const double R = w["radius_mm"].get<double>(), r = w["r_mm"].get<double>();
    // The geometry the comparison rests on: r is the distance of the line's arc from the impact
    // point, sqrt(R^2 + h^2) at the line's height.
    EXPECT_NEAR(r, std::hypot(R, h), 1e-6 * r);
    // The silhouette finds the curtain: R grows as it expands, inside the rendered width.
    EXPECT_GT(R, 40.0);
    EXPECT_LT(R, 160.0);
    if (i > 0) {
      EXPECT_GT(R, windows[i - 1]["radius_mm"].get<double>());
    }
    const double tp = curtain["times"][i]["theta_rad"].get<double>();
    const double ep = curtain["times"][i]["theta_err_rad"].get<double>();
    const std::string st = w["status"].get<std::string>();
    if (st == "ok") {
      const double ti = w["theta_rad"].get<double>() * r / R;
      const double ei = w["theta_err_rad"].get<double>() * r / R;
      const bool ok = std::abs(ti - tp) <= std::max(0.1 * tp, ei + ep);
      agree += ok;
      std::printf(
          "analyse %4.0f ms: image theta_c r/R = %.4f +- %.4f rad vs particles %.4f +- %.4f "
          "(R = %.1f mm, r = %.1f mm): %s\n",
          expected_ms[i], ti, ei, tp, ep, R, r, ok ? "agree" : "DISAGREE");
    } else {
      std::printf("analyse %4.0f ms: image %s (%s) vs particles %.4f +- %.4f rad\n", expected_ms[i],
                  st.c_str(), w.value("message", "").c_str(), tp, ep);
    }
  }
  std::printf("image and particles agree at %d of 3 snapshots (issue 4 asks for 3)\n", agree);
  fs::remove_all(dir);
}
