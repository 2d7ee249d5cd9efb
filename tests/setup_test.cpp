// `ejecta setup` on rendered shots whose geometry is known (render.hpp): the surface row and the
// impact point within 2 px, the half-angle within 2 degrees, and theta_c from setup's own
// shot.toml within 5 % of the truth in every ok window; frames that cannot give a geometry (too
// dark, saturated, no surface in view) refused with the frames named; the CLI writing nothing
// then and exiting 2.
#include "ejecta/setup.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>

#include "cli_support.hpp"
#include "ejecta/analysis.hpp"
#include "ejecta/frames.hpp"
#include "ejecta/io.hpp"
#include "ejecta/render.hpp"
#include "test_support.hpp"

namespace fs = std::filesystem;
using namespace ejecta;
using ejecta::test::TempDir;

namespace {

// The paper's geometry (scenes/synthetic/default.toml) over ten frames: two windows.
// impact (175.5, 118), 1.27 mm/px, half-angle 45 deg, theta_c 0.06.
std::string scene_toml(int bits, double background, double level, double noise,
                       double half_angle_deg = 45.0, double impact_y = 118.0) {
  std::ostringstream t;
  t << "name = \"setup\"\n[camera]\nprojection = \"orthographic\"\nmm_per_px = 1.27\n"
    << "impact_px = [175.5, " << impact_y
    << "]\n[image]\nwidth = 352\nheight = 130\nbits = " << bits << "\n"
    << (bits == 16 ? "bits_used = 12\n" : "")
    << "[frames]\nfirst_ms = 30.0\ninterval_ms = 2.0\ncount = 10\n"
    << "[target]\ncrater_diameter_mm = 200.0\n"
    << "[curtain]\nhalf_angle_deg = " << half_angle_deg
    << "\ntop_mm = 120.0\nbackground = " << background << "\nlevel = " << level << "\n"
    << "[pattern]\nmode = \"exact\"\ntheta_c_rad = 0.06\ncontrast = 0.2\nseed = 1\n"
    << "[sensor]\nnoise_sigma = " << noise << "\nseed = 7\nsupersample = 3\n"
    << "[[lines]]\nname = \"h80\"\nfrom_px = [112.0, 55.0]\nto_px = [239.0, 55.0]\n"
    << "samples = 128\n";
  return t.str();
}

RenderScene render(const TempDir& dir, const std::string& toml) {
  const RenderScene scene = parse_render_scene(toml, dir / "scene.toml");
  render_shot(scene, dir / "shot");
  return scene;
}

SetupOptions options_for(const TempDir& dir) {
  SetupOptions o;
  o.mm_per_px = 1.27;
  o.interval_ms = 2.0;
  o.first_ms = 30.0;
  o.crater_diameter_mm = 200.0;
  o.shot_toml = dir / "setup" / "shot.toml";
  return o;
}

// Setup's shot.toml analysed: every ok window's theta_c against the rendered pattern's (setup's
// lines are its own, so the truth is the pattern's theta_c, not truth.json's per-line rows).
void expect_theta_within(const TempDir& dir, const RenderScene& scene, const SetupResult& r,
                         double tolerance) {
  const Shot shot = parse_shot(r.shot_toml, dir / "setup" / "shot.toml");
  const AnalysisResult result = analyse_shot(shot);
  int ok = 0;
  for (const LineResult& line : result.lines)
    for (const WindowResult& w : line.windows) {
      std::cout << line.name << " " << w.t_ms << " ms: " << w.status << " theta "
                << w.theta_rad.value_or(NAN) << "\n";
      if (w.status != "ok") continue;
      ++ok;
      ASSERT_TRUE(w.theta_rad);
      EXPECT_NEAR(*w.theta_rad / scene.pattern.theta_c_rad, 1.0, tolerance)
          << line.name << " " << w.t_ms << " ms";
    }
  EXPECT_GT(ok, 0);
}

void expect_geometry(const SetupResult& r, double impact_y, double half_angle_deg) {
  ASSERT_EQ(r.status, "ok") << r.message;
  EXPECT_NEAR(r.impact_px.x, 175.5, 2.0);
  EXPECT_NEAR(r.impact_px.y, impact_y, 2.0);
  EXPECT_NEAR(r.surface_row_px, impact_y, 2.0);
  EXPECT_NEAR(r.half_angle_deg, half_angle_deg, 2.0);
  EXPECT_EQ(r.first_frame, 0u);
  EXPECT_EQ(r.last_frame, 9u);
  ASSERT_FALSE(r.lines.empty());
  EXPECT_FALSE(r.overlay_png.empty());
}

}  // namespace

// Measured: impact (175.51, 118.25), half-angle 44.98 deg, the line at 82 mm; theta_c +2.1 % and
// +1.5 % (8-bit below: +1.1 % and +1.8 %).
TEST(Setup, SixteenBitOrthographicShot) {
  TempDir dir;
  const RenderScene scene = render(dir, scene_toml(16, 300.0, 2000.0, 4.0));
  const SetupResult r = setup_shot(dir / "shot" / "frames", options_for(dir));
  expect_geometry(r, 118.0, 45.0);
  // The default line: the lowest height where the 128-px line's ends stay within |x| / R <= 0.6.
  EXPECT_LE(r.lines[0].edge_fraction_first, 0.6);
  expect_theta_within(dir, scene, r, 0.05);
}

TEST(Setup, EightBitShotWithAnotherOpeningAndSurface) {
  TempDir dir;
  const RenderScene scene = render(dir, scene_toml(8, 20.0, 150.0, 1.0, 40.0, 112.0));
  SetupOptions o = options_for(dir);
  o.heights_mm = {80.0};
  const SetupResult r = setup_shot(dir / "shot" / "frames", o);
  expect_geometry(r, 112.0, 40.0);
  EXPECT_NEAR(r.lines[0].from_px.y, r.surface_row_px - 80.0 / 1.27, 1e-9);
  expect_theta_within(dir, scene, r, 0.05);
}

// The perspective scene (scenes/synthetic/perspective.toml: 800 mm from the axis, 40 mm above the
// surface, focal 630 px) over ten frames: the impact point's image is (175.5, 89.5 + 630 * 40 /
// 800) = (175.5, 121.0); the silhouette's lower end is the base circle's front, 2.4 px lower.
// Measured: impact (175.49, 121.05), half-angle 45.00 deg (the image's straight-edge slope alone
// would give 40.6), the line at 62 mm; theta_c +1.8 % and +3.8 %.
TEST(Setup, PerspectiveShotThroughItsCamera) {
  TempDir dir;
  std::ifstream in(fs::path(EJECTA_SOURCE_DIR) / "scenes" / "synthetic" / "perspective.toml");
  std::stringstream text;
  text << in.rdbuf();
  std::string toml = text.str();
  const auto count = toml.find("count = 15");
  ASSERT_NE(count, std::string::npos);
  toml.replace(count, 10, "count = 10");
  const RenderScene scene = render(dir, toml);
  SetupOptions o = options_for(dir);
  o.focal_px = 630.0;
  const SetupResult r = setup_shot(dir / "shot" / "frames", o);
  ASSERT_EQ(r.status, "ok") << r.message;
  EXPECT_NEAR(r.impact_px.x, 175.5, 2.0);
  EXPECT_NEAR(r.impact_px.y, 121.0, 2.0);
  EXPECT_NEAR(r.half_angle_deg, 45.0, 2.0);
  EXPECT_EQ(r.camera.projection, Projection::Perspective);
  EXPECT_NEAR(r.camera.position_mm[1], -800.0, 1.0);
  EXPECT_NEAR(r.camera.position_mm[2], 40.0, 2.0);
  EXPECT_NEAR(r.frames.front().base_radius_mm, rim_radius_mm(scene, 30.0), 2.0);
  expect_theta_within(dir, scene, r, 0.05);
}

TEST(Setup, AKnownLengthGivesTheScale) {
  TempDir dir;
  render(dir, scene_toml(16, 300.0, 2000.0, 4.0));
  SetupOptions o = options_for(dir);
  o.mm_per_px.reset();
  o.known_length = SetupOptions::KnownLength{{10.0, 20.0}, {310.0, 20.0}, 381.0};
  const SetupResult r = setup_shot(dir / "shot" / "frames", o);
  ASSERT_EQ(r.status, "ok") << r.message;
  EXPECT_DOUBLE_EQ(r.mm_per_px, 1.27);
  EXPECT_NE(r.shot_toml.find("known length"), std::string::npos);
}

TEST(Setup, DarkAndSaturatedFramesAreNamedWithTheirReason) {
  TempDir dir;
  // Level 1 count over a background of 2: nothing stands out from the dark.
  render(dir, scene_toml(8, 2.0, 1.0, 0.0));
  const SetupResult dark = setup_shot(dir / "shot" / "frames", options_for(dir));
  EXPECT_EQ(dark.status, "no_curtain");
  EXPECT_NE(dark.message.find("frames 0-9: too dark"), std::string::npos) << dark.message;
  EXPECT_TRUE(dark.shot_toml.empty());

  TempDir bright;
  render(bright, scene_toml(8, 255.0, 200.0, 0.0));  // clipped at 255 everywhere
  const SetupResult sat = setup_shot(bright / "shot" / "frames", options_for(bright));
  EXPECT_EQ(sat.status, "no_curtain");
  EXPECT_NE(sat.message.find("frames 0-9: "), std::string::npos) << sat.message;
  EXPECT_NE(sat.message.find("saturated"), std::string::npos) << sat.message;
}

TEST(Setup, ACurtainRunningOffTheImageHasNoSurface) {
  TempDir dir;
  render(dir, scene_toml(16, 300.0, 2000.0, 4.0, 45.0, 135.0));  // surface below the image
  const SetupResult r = setup_shot(dir / "shot" / "frames", options_for(dir));
  EXPECT_EQ(r.status, "no_surface");
  EXPECT_NE(r.message.find("reaches the image's bottom row"), std::string::npos) << r.message;
}

TEST(Setup, WithoutScaleOrTimesNothingIsMade) {
  TempDir dir;
  render(dir, scene_toml(16, 300.0, 2000.0, 4.0));
  SetupOptions o = options_for(dir);
  o.mm_per_px.reset();
  EXPECT_EQ(setup_shot(dir / "shot" / "frames", o).status, "no_scale");
  o = options_for(dir);
  o.interval_ms.reset();
  EXPECT_EQ(setup_shot(dir / "shot" / "frames", o).status, "no_times");
  o = options_for(dir);
  o.heights_mm = {150.0};  // above the curtain's top
  const SetupResult high = setup_shot(dir / "shot" / "frames", o);
  EXPECT_EQ(high.status, "no_line");
}

TEST(Setup, CliWritesAShotTomlThatAnalyseAcceptsOrNothingWithExitTwo) {
  TempDir dir;
  render(dir, scene_toml(16, 300.0, 2000.0, 4.0));
  const std::string frames = ejecta::test::shell_quote((dir / "shot" / "frames").string());
  const fs::path out = dir / "s" / "shot.toml";
  const auto ok = ejecta::test::run_cli("setup " + frames +
                                            " --mm-per-px 1.27 --interval-ms 2 --first-ms 30 "
                                            "--out " +
                                            ejecta::test::shell_quote(out.string()),
                                        dir.path);
  ASSERT_EQ(ok.status, 0) << ok.err;
  EXPECT_TRUE(fs::exists(dir / "s" / "shot_setup.png"));
  const std::string text = ejecta::test::slurp(out);
  EXPECT_NE(text.find("ESTIMATED"), std::string::npos);  // no --crater-mm
  const auto analysed = ejecta::test::run_cli("analyse " + ejecta::test::shell_quote(out.string()) +
                                                  " --quiet --out " +
                                                  ejecta::test::shell_quote((dir / "res").string()),
                                              dir.path);
  EXPECT_EQ(analysed.status, 0) << analysed.err;

  const fs::path none = dir / "none" / "shot.toml";
  const auto bad = ejecta::test::run_cli(
      "setup " + frames + " --interval-ms 2 --out " + ejecta::test::shell_quote(none.string()),
      dir.path);
  EXPECT_EQ(bad.status, 2);
  EXPECT_NE(bad.err.find("no scale"), std::string::npos) << bad.err;
  EXPECT_EQ(std::count(bad.err.begin(), bad.err.end(), '\n'), 1) << bad.err;
  EXPECT_FALSE(fs::exists(none));
  EXPECT_FALSE(fs::exists(dir / "none" / "shot_setup.png"));
}
