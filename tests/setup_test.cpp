// `ejecta setup` on rendered shots whose geometry is known (render.hpp): the surface row and the
// impact point within 2 px, the half-angle within 2 degrees, and theta_c from setup's own
// shot.toml within 5 % of the truth in every ok window; frames that cannot give a geometry (too
// dark, saturated, no surface in view) refused with the frames named; the CLI writing nothing
// then and exiting 2.
#include "ejecta/io/setup.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <random>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "cli_support.hpp"
#include "ejecta/analysis/analysis.hpp"
#include "ejecta/analysis/particles.hpp"
#include "ejecta/io/io.hpp"
#include "ejecta/render/particle_render.hpp"
#include "ejecta/render/render.hpp"
#include "ejecta/stages/frames.hpp"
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
  std::cout << "impact (" << r.impact_px.x << ", " << r.impact_px.y << "), surface row "
            << r.surface_row_px << ", half-angle " << r.half_angle_deg << " deg, line at "
            << r.lines.at(0).height_mm << " mm\n";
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
// +1.5 % (8-bit below: impact (175.48, 112.25), half-angle 40.02 deg; +1.1 % and +1.8 %).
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
// would give 40.6), the line at 62 mm; theta_c +1.8 % and +3.9 %.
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

// A particle-rendered curtain (particle_render.hpp): grains on a 45-degree cone shell from the
// surface up to 90 mm, rim 60 mm, their azimuthal density a random pattern of angular width 0.06,
// seen by an orthographic camera (1 mm/px, impact at (200, 250)); five frames, each the same
// curtain turned by 72 degrees (five views of one pattern, as the paper averages five frames).
// The truth of the geometry is the render's; theta_c's reference is the analysis of the same
// frames through the true geometry (impact point, half-angle), since a particle curtain's image
// measures theta_c with a bias of its own (particle_render_test.cpp). Measured: impact
// (200.02, 250.12), half-angle 44.96 deg, the line at 45 mm; theta_c -0.14 % from the reference.
TEST(Setup, ParticleRenderedShot) {
  constexpr double kPi = 3.14159265358979323846;
  const ImpactAxis axis{0.0, 0.0, 0.05};
  Snapshot snap;
  snap.box_lo = {-0.2, -0.2, 0.0};
  snap.box_hi = {0.2, 0.2, 0.2};
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::vector<double> amp(201), phase(201);
  for (int n = 1; n <= 200; ++n) {
    const double k = n / (2.0 * kPi);
    amp[n] = std::exp(-0.5 * 0.06 * 0.06 * k * k);
    phase[n] = 2.0 * kPi * u(rng);
  }
  constexpr int kTable = 4096;
  std::vector<double> table(kTable + 1);
  double gmax = 0.0;
  for (int i = 0; i <= kTable; ++i) {
    double v = 0.0;
    for (int n = 1; n <= 200; ++n)
      v += amp[n] * std::cos(n * (-kPi + 2.0 * kPi * i / kTable) + phase[n]);
    table[i] = v;
    gmax = std::max(gmax, std::abs(v));
  }
  for (std::int64_t id = 1; snap.size() < 400000;) {
    const double phi = -kPi + 2.0 * kPi * u(rng);
    const double density =
        1.0 + 0.8 / gmax * table[std::size_t((phi + kPi) / (2.0 * kPi) * kTable)];
    if (u(rng) * 1.8 > density) continue;
    const double z = 90.0 * u(rng), rho = 60.0 + z + (u(rng) - 0.5);
    snap.add(id++, 1, rho * std::cos(phi) * 1e-3, rho * std::sin(phi) * 1e-3, 0.05 + z * 1e-3, 0.0,
             0.0, 0.0, 0.05e-3);
  }
  ParticleRenderOptions ro;
  ro.width = 400;
  ro.height = 300;
  ro.camera.projection = Projection::Orthographic;
  ro.camera.mm_per_px = 1.0;
  ro.camera.impact_px = {200.0, 250.0};
  ro.background = 300.0;
  ro.level = 3000.0;
  ro.noise_sigma = 3.0;
  ro.bits = 16;
  ro.bits_used = 12;
  TempDir dir;
  fs::create_directories(dir / "frames");
  for (int view = 0; view < 5; ++view) {
    Snapshot turned = snap;
    const double a = view * 2.0 * kPi / 5.0;
    for (std::size_t i = 0; i < turned.size(); ++i) {
      const double x = snap.x[i], y = snap.y[i];
      turned.x[i] = x * std::cos(a) - y * std::sin(a);
      turned.y[i] = x * std::sin(a) + y * std::cos(a);
    }
    char name[32];
    std::snprintf(name, sizeof name, "f%04d.png", view);
    cv::imwrite((dir / "frames" / name).string(), render_particles(turned, axis, ro, view));
  }
  SetupOptions o = options_for(dir);
  o.mm_per_px = 1.0;
  o.crater_diameter_mm = 155.0;
  const SetupResult r = setup_shot(dir / "frames", o);
  ASSERT_EQ(r.status, "ok") << r.message;
  std::cout << "impact (" << r.impact_px.x << ", " << r.impact_px.y << "), half-angle "
            << r.half_angle_deg << " deg, line at " << r.lines.at(0).height_mm << " mm\n";
  EXPECT_NEAR(r.impact_px.x, 200.0, 2.0);
  EXPECT_NEAR(r.impact_px.y, 250.0, 2.0);
  EXPECT_NEAR(r.surface_row_px, 250.0, 2.0);
  EXPECT_NEAR(r.half_angle_deg, 45.0, 2.0);

  const Shot found = parse_shot(r.shot_toml, o.shot_toml);
  Shot truth = found;
  truth.camera.impact_px = {200.0, 250.0};
  truth.analysis.half_angle_deg = 45.0;
  const double dy = 250.0 - r.surface_row_px, dx = 200.0 - r.impact_px.x;
  for (LineSpec& l : truth.lines) {  // the same height and span about the true axis
    l.from_px += cv::Point2d(dx, dy);
    l.to_px += cv::Point2d(dx, dy);
  }
  const AnalysisResult a = analyse_shot(found), b = analyse_shot(truth);
  ASSERT_EQ(a.lines.size(), b.lines.size());
  int ok = 0;
  for (std::size_t i = 0; i < a.lines.size(); ++i)
    for (std::size_t k = 0; k < a.lines[i].windows.size(); ++k) {
      const WindowResult &wa = a.lines[i].windows[k], &wb = b.lines[i].windows.at(k);
      std::cout << a.lines[i].name << " " << wa.t_ms << " ms: " << wa.status << " "
                << wa.theta_rad.value_or(NAN) << " (true geometry " << wb.theta_rad.value_or(NAN)
                << ")\n";
      if (wa.status != "ok" || wb.status != "ok") continue;
      ++ok;
      EXPECT_NEAR(*wa.theta_rad / *wb.theta_rad, 1.0, 0.05);
    }
  EXPECT_GT(ok, 0);
}

// From a camera file: the rendered frames stored as a Photron recording (a .cih text header,
// 16-bit words with 12 effective bits, 500 fps, startFrame 15: frame 0 is 30 ms after the
// trigger, here the impact). Setup takes the frame times from the header: its shot.toml has no
// interval_ms or first_ms, and the analysis' windows fall at the rendered times.
TEST(Setup, CameraRecordingGivesTheFrameTimes) {
  TempDir dir;
  const RenderScene scene = render(dir, scene_toml(16, 300.0, 2000.0, 4.0));
  std::string data;
  int frames = 0;
  for (const auto& f : list_image_files(dir / "shot" / "frames")) {
    const cv::Mat m = cv::imread(f.string(), cv::IMREAD_UNCHANGED);
    ASSERT_EQ(m.type(), CV_16UC1);
    for (int y = 0; y < m.rows; ++y)
      for (int x = 0; x < m.cols; ++x) {
        const std::uint16_t v = m.at<std::uint16_t>(y, x);
        data += char(v & 0xFF);
        data += char(v >> 8);
      }
    ++frames;
  }
  std::ofstream(dir / "rec.mraw", std::ios::binary)
      .write(data.data(), std::streamsize(data.size()));
  std::ofstream(dir / "rec.cih")
      << "#Camera Information Header\nRecord Rate(fps) : 500\nTotal Frame : " << frames
      << "\nStart Frame : 15\nImage Width : 352\nImage Height : 130\nColor Type : Mono\n"
      << "Color Bit : 16\nFile Format : MRaw\nEffectiveBit Depth : 12\n"
      << "EffectiveBit Side : Lower\n";
  SetupOptions o = options_for(dir);
  o.interval_ms.reset();
  o.first_ms.reset();
  const SetupResult r = setup_shot(dir / "rec.cih", o);
  expect_geometry(r, 118.0, 45.0);
  EXPECT_FALSE(r.interval_ms);
  EXPECT_EQ(r.shot_toml.find("interval_ms ="), std::string::npos);
  EXPECT_NE(r.shot_toml.find("start_ms = 29.0"), std::string::npos) << r.shot_toml;
  const AnalysisResult result = analyse_shot(parse_shot(r.shot_toml, o.shot_toml));
  ASSERT_FALSE(result.lines.empty());
  ASSERT_EQ(result.lines[0].windows.size(), 2u);
  EXPECT_NEAR(result.lines[0].windows[0].t_ms, 34.0, 1e-9);
  expect_theta_within(dir, scene, r, 0.05);
}

// A real recording without a curtain (data/mraw/beam: a speckled beam across the whole frame):
// the outline found does not open like a cone, and no shot.toml is made.
TEST(Setup, ARecordingWithoutACurtainIsRefused) {
  TempDir dir;
  SetupOptions o = options_for(dir);
  o.mm_per_px = 0.1;
  o.interval_ms.reset();
  o.first_ms.reset();
  const SetupResult r = setup_shot(fs::path(EJECTA_DATA_DIR) / "mraw" / "beam.cihx", o);
  EXPECT_EQ(r.status, "no_curtain");
  EXPECT_NE(r.message.find("frames 0-3: no cone"), std::string::npos) << r.message;
  EXPECT_TRUE(r.shot_toml.empty());
}
