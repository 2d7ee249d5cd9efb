// Particles into frames (particle_render.hpp): footprints where project_to_image puts them, optical
// depth conserved, and render -> analyse_shot agreeing with analyse_particles on a synthetic
// curtain of known angular spectrum; a real LIGGGHTS dump rendered end to end.
#include "ejecta/render/particle_render.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "cli_support.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/io/io.hpp"
#include "ejecta/stages/memory_frames.hpp"
#include "test_support.hpp"

namespace fs = std::filesystem;
using namespace ejecta;

namespace {

constexpr double kPi = std::numbers::pi;
const fs::path kLiggghts = fs::path(EJECTA_DATA_DIR) / "liggghts";

ParticleRenderOptions ortho_options() {
  ParticleRenderOptions o;
  o.width = 400;
  o.height = 300;
  o.camera.projection = Projection::Orthographic;
  o.camera.mm_per_px = 1.0;
  o.camera.impact_px = {200.0, 250.0};
  o.background = 300.0;
  o.level = 3000.0;
  return o;
}

struct Moments {
  double sum = 0.0, cx = 0.0, cy = 0.0;
};
Moments moments(const cv::Mat& tau) {
  Moments m;
  for (int y = 0; y < tau.rows; ++y)
    for (int x = 0; x < tau.cols; ++x) {
      const double v = tau.at<double>(y, x);
      m.sum += v;
      m.cx += v * x;
      m.cy += v * y;
    }
  if (m.sum > 0.0) {
    m.cx /= m.sum;
    m.cy /= m.sum;
  }
  return m;
}

// The synthetic curtain: a cone shell rho = rim + z (45 deg) between world heights 20 and 90 mm,
// azimuthal density 1 + c sum_n a_n cos(n phi + psi_n), a_n = exp(-w^2 k_n^2 / 2), k_n = n / 2 pi:
// the counts' power spectrum is then Gaussian, exp(-w^2 k^2), theta_c = w (docs/method.md 12).
constexpr double kBedZ = 0.050;  // z_0 (m); the floor is z_f = 0
constexpr double kRimMm = 60.0;
constexpr double kGrainMm = 0.03;  // sub-pixel grains: tau < 0.1, brightness ~linear in tau

Snapshot synthetic_curtain(double w, int count, std::uint64_t seed) {
  Snapshot s;
  s.box_lo = {-0.2, -0.2, 0.0};
  s.box_hi = {0.2, 0.2, 0.2};
  s.step = 8000;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const int harmonics = 250;
  std::vector<double> amp(harmonics + 1), phase(harmonics + 1);
  for (int n = 1; n <= harmonics; ++n) {
    const double k = n / (2.0 * kPi);
    amp[n] = std::exp(-0.5 * w * w * k * k);
    phase[n] = 2.0 * kPi * u(rng);
  }
  auto g = [&](double phi) {
    double v = 0.0;
    for (int n = 1; n <= harmonics; ++n) v += amp[n] * std::cos(n * phi + phase[n]);
    return v;
  };
  // Tabulated on 8192 points (linear interpolation: the highest harmonic that matters, n ~ 100,
  // has 80 points per period) so that a million draws stay fast.
  constexpr int kTable = 8192;
  std::vector<double> table(kTable + 1);
  double gmax = 0.0;
  for (int i = 0; i <= kTable; ++i) {
    table[i] = g(-kPi + 2.0 * kPi * i / kTable);
    gmax = std::max(gmax, std::abs(table[i]));
  }
  const double c = 0.8 / gmax;  // density stays >= 0.2
  auto density = [&](double phi) {
    const double f = (phi + kPi) / (2.0 * kPi) * kTable;
    const int i = std::clamp(static_cast<int>(f), 0, kTable - 1);
    return 1.0 + c * (table[i] + (f - i) * (table[i + 1] - table[i]));
  };
  std::int64_t id = 1;
  while (static_cast<int>(s.size()) < count) {
    const double phi = -kPi + 2.0 * kPi * u(rng);
    if (u(rng) * 1.8 > density(phi)) continue;
    const double zw = 20.0 + 70.0 * u(rng);                  // mm above the surface
    const double rho = kRimMm + zw + 1.0 * (u(rng) - 0.5);  // a 1 mm thick shell
    const double x = rho * std::cos(phi) * 1e-3, y = rho * std::sin(phi) * 1e-3;
    const double v = 2.0;
    s.add(id++, 1, x, y, kBedZ + zw * 1e-3, v * M_SQRT1_2 * std::cos(phi),
          v * M_SQRT1_2 * std::sin(phi), v * M_SQRT1_2, kGrainMm * 1e-3);
  }
  return s;
}

}  // namespace

TEST(ParticleRender, SingleGrainLandsWhereProjectToImageSays) {
  ParticleRenderOptions o = ortho_options();
  for (double radius : {2.0, 0.6, 0.2}) {  // sigma 1 px, 0.5 px (= floor), floor
    const Vec3 p(12.37, 5.0, 34.71);
    const OpticalDepth od = splat_optical_depth({p}, {radius}, o);
    const auto c = project_to_image(o.camera, p);
    ASSERT_TRUE(c);
    const Moments m = moments(od.tau);
    EXPECT_NEAR(m.cx, c->x, 0.05) << radius;
    EXPECT_NEAR(m.cy, c->y, 0.05) << radius;
    const double area = kPi * radius * radius;  // mm^2 = px^2 at 1 mm/px
    EXPECT_NEAR(m.sum / area, 1.0, 0.01) << radius;
    EXPECT_NEAR(od.total_area_px, area, 1e-9);
    EXPECT_EQ(od.splatted, 1);
  }
}

TEST(ParticleRender, PerspectiveRadiusScalesWithFocalOverDepth) {
  ParticleRenderOptions o = ortho_options();
  o.camera.projection = Projection::Perspective;
  o.camera.focal_px = 2000.0;
  o.camera.principal_px = {199.5, 149.5};
  o.camera.position_mm = Vec3(0.0, -1000.0, 40.0);
  for (double y : {-100.0, 0.0, 200.0}) {
    const Vec3 p(20.0, y, 50.0);
    const OpticalDepth od = splat_optical_depth({p}, {1.0}, o);
    const auto c = project_to_image(o.camera, p);
    ASSERT_TRUE(c);
    const double a_px = 1.0 * 2000.0 / (y + 1000.0);
    const Moments m = moments(od.tau);
    EXPECT_NEAR(m.sum, kPi * a_px * a_px, 0.01 * kPi * a_px * a_px) << y;
    EXPECT_NEAR(m.cx, c->x, 0.05);
    EXPECT_NEAR(m.cy, c->y, 0.05);
  }
  // Behind the camera: nothing.
  const OpticalDepth behind = splat_optical_depth({Vec3(0, -2000, 40)}, {1.0}, o);
  EXPECT_EQ(behind.behind, 1);
  EXPECT_EQ(cv::sum(behind.tau)[0], 0.0);
}

TEST(ParticleRender, OpticalDepthIsConservedAndEdgesLoseOnlyWhatFallsOutside) {
  ParticleRenderOptions o = ortho_options();
  std::vector<Vec3> pts;
  std::vector<double> radii;
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> ux(-150.0, 150.0), uz(10.0, 200.0), ur(0.1, 3.0);
  for (int i = 0; i < 5000; ++i) {
    pts.emplace_back(ux(rng), 0.0, uz(rng));
    radii.push_back(ur(rng));
  }
  OpticalDepth od = splat_optical_depth(pts, radii, o);
  EXPECT_EQ(od.lost_area_px, 0.0);
  EXPECT_NEAR(cv::sum(od.tau)[0] / od.total_area_px, 1.0, 1e-9);
  // Grains straddling the image edge: what is inside plus what is counted lost is the total.
  pts.emplace_back(-200.5, 0.0, 100.0);  // centre on column -0.5
  radii.push_back(2.0);
  od = splat_optical_depth(pts, radii, o);
  EXPECT_GT(od.lost_area_px, 0.3 * kPi * 4.0);
  EXPECT_NEAR((cv::sum(od.tau)[0] + od.lost_area_px) / od.total_area_px, 1.0, 1e-9);
}

TEST(ParticleRender, BrightnessSaturatesAndNoiseIsSeeded) {
  ParticleRenderOptions o = ortho_options();
  o.bits = 16;
  o.bits_used = 12;
  cv::Mat tau(1, 3, CV_64F);
  tau.at<double>(0, 0) = 0.0;
  tau.at<double>(0, 1) = 1.0;
  tau.at<double>(0, 2) = 50.0;
  cv::Mat b = brightness_from_tau(tau, o);
  EXPECT_FLOAT_EQ(b.at<float>(0, 0), 300.0f);
  EXPECT_NEAR(b.at<float>(0, 1), 300.0 + 3000.0 * (1.0 - std::exp(-1.0)), 1e-3);
  EXPECT_NEAR(b.at<float>(0, 2), 3300.0, 1e-3);
  o.light_dir = Vec3(0.0, -1.0, 0.0);  // light behind the camera: full phase
  EXPECT_NEAR(phase_factor(o), 1.0, 1e-12);
  o.light_dir = Vec3(0.0, 1.0, 0.0);  // backlit: a Lambertian sphere shows its dark side
  EXPECT_NEAR(phase_factor(o), 0.0, 1e-12);
  o.light_dir = Vec3(1.0, 0.0, 0.0);
  EXPECT_NEAR(phase_factor(o), 1.0 / kPi, 1e-12);
  o.light_dir.reset();
  o.noise_sigma = 20.0;
  cv::Mat flat(20, 20, CV_32F, cv::Scalar(4090.0f));
  const cv::Mat a1 = quantise_frame(flat, o, 3), a2 = quantise_frame(flat, o, 3),
                a3 = quantise_frame(flat, o, 4);
  EXPECT_EQ(cv::norm(a1, a2, cv::NORM_L1), 0.0);
  EXPECT_GT(cv::norm(a1, a3, cv::NORM_L1), 0.0);
  double mx = 0.0;
  cv::minMaxLoc(a1, nullptr, &mx);
  EXPECT_LE(mx, 4095.0);  // clipped to bits_used
  ParticleRenderOptions bad;
  bad.bits = 10;
  EXPECT_THROW(validate(bad), InputError);
}

// The loop the issue asks for: the same snapshot measured from its particles and from its image.
TEST(ParticleRender, RenderedCurtainGivesTheParticleThetaC) {
  const double w = 0.06;
  const int count = 1000000;
  const Snapshot snap = synthetic_curtain(w, count, 11);
  ParticleAnalysisOptions pa;
  pa.axis_mm = std::array<double, 2>{0.0, 0.0};
  pa.bed_height_mm = kBedZ * 1000.0;
  const ImpactAxis axis{0.0, 0.0, kBedZ};
  const ParticleAnalysis particles = analyse_particles(snap, axis, pa);
  ASSERT_EQ(particles.status, "ok") << particles.message;
  ASSERT_TRUE(particles.theta_rad);

  ParticleScene scene;
  scene.render = ortho_options();
  scene.analysis = pa;
  const ParticleLine line = choose_line(scene, {snap}, axis);
  EXPECT_NEAR(line.height_mm, 101.5 - 50.0, 1e-9);  // the band's middle above the surface
  EXPECT_NEAR(line.radius_mm, kRimMm + 51.5, 2.0);   // the shell at the band's middle height
  EXPECT_NEAR(line.spec.from_px.y, 250.0 - 51.5, 1e-9);

  std::vector<Vec3> pts;
  std::vector<double> radii;
  snapshot_to_world(snap, axis, pts, radii);
  // One frame sees a +-53 deg arc of the front sheet (and the back sheet behind it), a small part
  // of one random pattern, so its theta scatters by ~20%; the particles see the whole circle. As
  // the paper averages the 5 frames of a window, we average 5 views of the same curtain turned by
  // 72 deg about the axis (the particle analysis is invariant under that turn).
  std::vector<cv::Mat> frames_in_window;
  for (int view = 0; view < 5; ++view) {
    const double a = view * 2.0 * kPi / 5.0;
    std::vector<Vec3> turned(pts.size());
    for (std::size_t i = 0; i < pts.size(); ++i)
      turned[i] = Vec3(pts[i][0] * std::cos(a) - pts[i][1] * std::sin(a),
                       pts[i][0] * std::sin(a) + pts[i][1] * std::cos(a), pts[i][2]);
    const OpticalDepth od = splat_optical_depth(turned, radii, scene.render);
    EXPECT_EQ(od.lost_area_px, 0.0);
    EXPECT_NEAR(cv::sum(od.tau)[0] / od.total_area_px, 1.0, 1e-9);
    EXPECT_NEAR(od.total_area_px, count * kPi * kGrainMm * kGrainMm,
                1e-6 * od.total_area_px);
    frames_in_window.push_back(
        quantise_frame(brightness_from_tau(od.tau, scene.render), scene.render, view));
  }

  Shot shot;
  shot.name = "synthetic_particles";
  shot.interval_ms = 2.0;
  shot.first_ms = 40.0;
  shot.crater_diameter_mm = 155.0;
  shot.camera = scene.render.camera;
  shot.lines = {line.spec};
  shot.analysis.start_ms = 39.0;
  shot.analysis.window_ms = 10.0;
  shot.analysis.psf_sigma_px = 0.5;  // the footprint floor: these grains are sub-pixel
  MemoryFrames frames(std::move(frames_in_window));
  const AnalysisResult res = analyse_shot(shot, frames);
  ASSERT_EQ(res.lines.size(), 1u);
  ASSERT_EQ(res.lines[0].windows.size(), 1u);
  const WindowResult& win = res.lines[0].windows[0];
  ASSERT_EQ(win.status, "ok") << win.message;
  ASSERT_TRUE(win.theta_rad && win.radius_mm && win.r_mm);
  // The image measures lambda_c = w R along the arc and divides by r = sqrt(R^2 + h^2), so its
  // theta is w R / r; the particles give w itself.
  const double geometric = *win.radius_mm / *win.r_mm;
  std::printf("particles theta_c = %.4f +- %.4f rad; image theta_c = %.4f +- %.4f rad "
              "(R = %.1f mm, r = %.1f mm, R/r = %.3f); image / particles = %.3f, "
              "image r/R / particles = %.3f\n",
              *particles.theta_rad, particles.theta_err_rad.value_or(0.0), *win.theta_rad,
              win.theta_err_rad.value_or(0.0), *win.radius_mm, *win.r_mm, geometric,
              *win.theta_rad / *particles.theta_rad,
              *win.theta_rad / geometric / *particles.theta_rad);
  // Like for like: the image's angular width lambda / R = theta r / R against the particles'.
  // Measured (seed 11): the line now averages the particle band's 37 rows in azimuth (choose_line's
  // default band_px, noise from the rows): image r/R / particles 0.942, fit error 8.6 %; the same
  // band with the noise band's subtraction 0.952; the single row (band = 1) gave 0.91, error 11 %.
  EXPECT_NEAR(*win.theta_rad / geometric / *particles.theta_rad, 1.0, 0.15);
  EXPECT_NEAR(geometric, (kRimMm + 51.5) / std::hypot(kRimMm + 51.5, 51.5), 0.02);
  EXPECT_NEAR(*win.radius_mm, kRimMm + 51.5, 3.0);  // the silhouette finds the shell
}

TEST(ParticleRender, RealLiggghtsDumpRendersWithCurtainWhereExpected) {
  const fs::path d0 = kLiggghts / "dump_50k_v100.000000.txt.gz";
  const fs::path d1 = kLiggghts / "dump_50k_v100.016000.txt.gz";
  const fs::path dir = fs::temp_directory_path() / "ejecta_particle_render_test";
  fs::remove_all(dir);
  fs::create_directories(dir);
  std::ostringstream t;
  t << "name = \"liggghts\"\n[particles]\nsources = [\"" << d0.string() << "\", \"" << d1.string()
    << "\"]\ndt_s = 5e-6\n[camera]\nmm_per_px = 0.8\nimpact_px = [200.0, 200.0]\n"
    << "[image]\nwidth = 400\nheight = 300\nbits = 16\nbits_used = 12\n"
    << "[light]\nbackground = 200\nlevel = 3000\n";
  const fs::path scene_file = dir / "scene.toml";
  std::ofstream(scene_file) << t.str();
  ASSERT_TRUE(is_particle_scene(scene_file));
  const ParticleScene scene = load_particle_scene(scene_file);
  const ParticleRenderSummary sum = render_particle_shot(scene, dir / "out");
  ASSERT_EQ(sum.frames, 2);
  EXPECT_NEAR(sum.times_ms[1], 80.0, 1e-9);
  std::printf("render: %.3f s per 50k-grain frame (PNG write included); line at %.1f mm, R %.1f mm\n",
              sum.seconds_per_frame, sum.line.height_mm, sum.line.radius_mm);
  // Bed top ~73.4 mm above the floor, so the band's middle is ~28 mm above the surface.
  const Snapshot s0 = read_dump(d0).front();
  const auto z0 = bed_surface_z(s0, 0.0, 0.0, ParticleAnalysisOptions{});
  ASSERT_TRUE(z0);
  EXPECT_NEAR(sum.line.height_mm, 101.5 - (*z0 - s0.box_lo[2]) * 1000.0, 1e-6);
  EXPECT_NEAR(sum.line.height_mm, 101.5 - 73.4, 4.0);
  EXPECT_GT(sum.line.radius_mm, 30.0);  // the curtain at 80 ms, not the projectile at t = 0

  const cv::Mat f0 = cv::imread((dir / "out/frames/f0000.png").string(), cv::IMREAD_UNCHANGED);
  const cv::Mat f1 = cv::imread((dir / "out/frames/f0001.png").string(), cv::IMREAD_UNCHANGED);
  ASSERT_EQ(f0.type(), CV_16U);
  // t = 0: the bed fills the rows below the impact point; above it (off the projectile) nothing.
  EXPECT_GT(f0.at<std::uint16_t>(215, 100), 2500);
  EXPECT_EQ(f0.at<std::uint16_t>(150, 100), 200);
  EXPECT_GT(f0.at<std::uint16_t>(190, 200), 500);  // the projectile sits on the axis
  // t = 80 ms: the curtain crosses the line's row near x = axis +- R; the line's ends are inside.
  const int row = static_cast<int>(std::lround(sum.line.spec.from_px.y));
  double on_line = 0.0;
  for (int x = static_cast<int>(sum.line.spec.from_px.x); x <= sum.line.spec.to_px.x; ++x)
    on_line += f1.at<std::uint16_t>(row, x);
  on_line /= sum.line.spec.to_px.x - sum.line.spec.from_px.x + 1;
  EXPECT_GT(on_line, 250.0);
  EXPECT_EQ(f1.at<std::uint16_t>(row, 2), 200);  // far outside the curtain
  EXPECT_NEAR(0.5 * (sum.line.spec.from_px.x + sum.line.spec.to_px.x), 200.0, 1e-6);

  // shot.toml loads and analyses; truth.json holds both snapshots.
  const Shot shot = load_shot(sum.shot_toml);
  EXPECT_NEAR(shot.camera.impact_px.x, 200.0, 1e-9);
  EXPECT_NEAR(shot.camera.impact_px.y, 200.0, 1e-9);
  const AnalysisResult res = analyse_shot(shot);
  ASSERT_EQ(res.lines.size(), 1u);
  std::ifstream tj(sum.truth_json);
  const nlohmann::json truth = nlohmann::json::parse(tj);
  ASSERT_EQ(truth["times"].size(), 2u);
  EXPECT_EQ(truth["times"][1]["t_ms"].get<double>(), 80.0);
  fs::remove_all(dir);
}

TEST(ParticleRender, BadScenesNameTheFileAndKey) {
  const fs::path scene = "scenes/particles/bad.toml";
  auto message = [&](const std::string& text) -> std::string {
    try {
      parse_particle_scene(text, scene);
    } catch (const InputError& e) {
      return e.what();
    }
    return "";
  };
  const std::string ok_head = "[particles]\nsources = [\"a.gz\"]\n";
  EXPECT_NE(message("name = \"x\"\n").find("[particles]: missing"), std::string::npos);
  EXPECT_NE(message("[particles]\ndt_s = 1e-5\n").find("needs sources or glob"), std::string::npos);
  EXPECT_NE(message(ok_head + "dt_s = -1\n[camera]\nimpact_px = [1, 2]\n").find("dt_s"),
            std::string::npos);
  EXPECT_NE(message(ok_head).find("[camera].impact_px: missing"), std::string::npos);
  EXPECT_NE(message(ok_head + "[camera]\nimpact_px = [1, 2]\n[image]\nbits = 12\n").find("bits"),
            std::string::npos);
  EXPECT_NE(message(ok_head + "[camera]\nimpact_px = [1, 2]\n[line]\nfraction = 1.5\n")
                .find("[line].fraction"),
            std::string::npos);
  EXPECT_NE(message("[particles]\nglob = \"nothing_*.gz\"\n").find("glob"), std::string::npos);
  EXPECT_NE(message("[particles\n").find("bad.toml:1"), std::string::npos);
  const ParticleScene s = parse_particle_scene(ok_head + "[camera]\nimpact_px = [1, 2]\n", scene);
  EXPECT_EQ(s.name, "bad");
  EXPECT_EQ(s.sources.front(), fs::path("scenes/particles/a.gz"));
  // A snapshot without time and no dt_s: refused before anything is written.
  const ejecta::test::TempDir tmp;
  const fs::path dir = tmp / "out", dump = tmp / "bad.txt";
  std::ofstream(dump) << "ITEM: TIMESTEP\n5\nITEM: NUMBER OF ATOMS\n1\nITEM: BOX BOUNDS ff ff ff\n"
                         "-0.1 0.1\n-0.1 0.1\n0 0.2\nITEM: ATOMS id type x y z vx vy vz radius\n"
                         "1 1 0 0 0.05 0 0 0 0.001\n";
  ParticleScene t = s;
  t.sources = {dump};
  t.analysis.bed_height_mm = 50.0;
  EXPECT_THROW(render_particle_shot(t, dir), InputError);
  EXPECT_FALSE(fs::exists(dir));
}

TEST(ParticleRender, LineBandCoversTheParticleBandByDefault) {
  // The band 83-120 mm at 1 mm/px: 37 rows (odd); 0.8 mm/px: 46.25 -> 47; [line] band overrides.
  const Snapshot snap = synthetic_curtain(0.06, 4000, 5);
  const ImpactAxis axis{0.0, 0.0, kBedZ};
  ParticleScene scene;
  scene.render = ortho_options();
  scene.analysis.axis_mm = std::array<double, 2>{0.0, 0.0};
  scene.analysis.bed_height_mm = kBedZ * 1000.0;
  EXPECT_EQ(choose_line(scene, {snap}, axis).spec.band_px, 37);
  scene.render.camera.mm_per_px = 0.8;
  scene.render.camera.impact_px = {200.0, 290.0};
  EXPECT_EQ(choose_line(scene, {snap}, axis).spec.band_px, 47);
  // A perspective camera: the rows at the line's depth (1500 mm, focal 1000 px: 24.67 -> 25).
  ParticleScene persp = scene;
  persp.render.camera.projection = Projection::Perspective;
  persp.render.camera.focal_px = 1000.0;
  persp.render.camera.position_mm = Vec3(0.0, -1500.0, 51.5);
  persp.render.camera.principal_px = {199.5, 149.5};
  EXPECT_EQ(choose_line(persp, {snap}, axis).spec.band_px, 25);

  const std::string head =
      "[particles]\nsources = [\"a.gz\"]\n[camera]\nmm_per_px = 1.0\nimpact_px = [200, 250]\n"
      "[line]\n";
  const fs::path file = "scenes/particles/band.toml";
  EXPECT_EQ(parse_particle_scene(head + "band = 5\n", file).line_band_px, 5);
  EXPECT_FALSE(parse_particle_scene(head + "band = \"particles\"\n", file).line_band_px);
  ParticleScene one = scene;
  one.line_band_px = 1;
  EXPECT_EQ(choose_line(one, {snap}, axis).spec.band_px, 1);
  for (const char* bad : {"band = 0", "band = 4", "band = -1", "band = \"rows\"", "band = 2.0"}) {
    try {
      parse_particle_scene(head + bad + "\n", file);
      ADD_FAILURE() << bad << ": accepted";
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find("band.toml: [line].band: "), std::string::npos)
          << e.what();
    }
  }
  // A band taller than the image allows about the line's row: refused, naming the key.
  ParticleScene tall = scene;
  tall.line_band_px = 301;
  try {
    choose_line(tall, {snap}, axis);
    ADD_FAILURE() << "a 301-row band in a 300-row image was accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("[line].band: 301 rows"), std::string::npos) << e.what();
  }
}

namespace {

// A LIGGGHTS `dump custom` text of a snapshot (the renderer's input format).
void write_dump_text(const Snapshot& s, const fs::path& file) {
  std::ofstream out(file);
  out.precision(10);
  out << "ITEM: TIMESTEP\n"
      << s.step << "\nITEM: NUMBER OF ATOMS\n"
      << s.size() << "\nITEM: BOX BOUNDS ff ff ff\n";
  for (int a = 0; a < 3; ++a) out << s.box_lo[a] << " " << s.box_hi[a] << "\n";
  out << "ITEM: ATOMS id type x y z vx vy vz radius\n";
  for (std::size_t i = 0; i < s.size(); ++i)
    out << s.id[i] << " " << s.type[i] << " " << s.x[i] << " " << s.y[i] << " " << s.z[i] << " "
        << s.vx[i] << " " << s.vy[i] << " " << s.vz[i] << " " << s.radius[i] << "\n";
}

// `count` snapshots of independent synthetic curtains at steps 40000 + 2000 i (dt 1 us: 40, 42 ..
// ms) or the given steps, written as dumps into DIR and read back as the renderer reads them.
std::vector<Snapshot> window_snapshots(const fs::path& dir, int count = 6,
                                       const std::vector<std::int64_t>& steps = {}) {
  fs::create_directories(dir);
  std::vector<Snapshot> snaps;
  for (int i = 0; i < count; ++i) {
    Snapshot s = synthetic_curtain(0.06, 20000, 100 + i);
    s.step = steps.empty() ? 40000 + 2000 * i : steps[i];
    char name[32];
    std::snprintf(name, sizeof name, "d%02d.txt", i);
    s.source = (dir / name).string();
    write_dump_text(s, dir / name);
    snaps.push_back(read_dump(dir / name).front());  // as the renderer reads it (printed precision)
  }
  return snaps;
}

// DIR/scene.toml, a particle scene over those dumps with `extra` appended, loaded.
ParticleScene window_scene(const fs::path& dir, const std::string& extra) {
  const std::string text =
      "name = \"windows\"\n[particles]\nglob = \"d*.txt\"\ndt_s = 1e-6\naxis_mm = [0.0, 0.0]\n"
      "bed_height_mm = 50.0\n[camera]\nmm_per_px = 1.0\nimpact_px = [200.0, 250.0]\n"
      "[light]\nbackground = 300.0\nlevel = 3000.0\n" +
      extra;
  std::ofstream(dir / "scene.toml") << text;
  return load_particle_scene(dir / "scene.toml");
}

void expect_same_analysis(const ParticleAnalysis& a, const ParticleAnalysis& b) {
  EXPECT_EQ(a.status, b.status);
  EXPECT_EQ(a.particles, b.particles);
  EXPECT_EQ(a.grains_per_box, b.grains_per_box);
  EXPECT_EQ(a.theta_rad, b.theta_rad);
  EXPECT_EQ(a.theta_err_rad, b.theta_err_rad);
  EXPECT_EQ(a.B_rad2, b.B_rad2);
  EXPECT_EQ(a.significance, b.significance);
  EXPECT_EQ(a.va_over_vr, b.va_over_vr);
  EXPECT_EQ(a.va_over_vr_err, b.va_over_vr_err);
  EXPECT_EQ(a.t_ms, b.t_ms);
  EXPECT_EQ(a.counts, b.counts);
  EXPECT_EQ(a.power, b.power);
}

}  // namespace

TEST(ParticleWindow, AveragesTheSnapshotsSpectraAndReportsTheMedianSnapshot) {
  const ejecta::test::TempDir tmp;
  const fs::path dir = tmp / "snapshots";
  const std::vector<Snapshot> snaps = window_snapshots(dir, 3);
  ParticleAnalysisOptions o;
  o.dt_s = 1e-6;
  const ImpactAxis axis{0.0, 0.0, kBedZ};
  // One snapshot: analyse_particles exactly.
  expect_same_analysis(analyse_particle_window(std::span(snaps).first(1), axis, o),
                       analyse_particles(snaps[0], axis, o));
  // Three identical snapshots: the same spectrum, hence the same fit; counts summed.
  std::vector<Snapshot> same(3, snaps[1]);
  for (int i = 0; i < 3; ++i) same[i].step = 40000 + 2000 * i;  // in increasing step
  const ParticleAnalysis one = analyse_particles(snaps[1], axis, o);
  const ParticleAnalysis three = analyse_particle_window(same, axis, o);
  EXPECT_EQ(three.snapshots, 3);
  EXPECT_EQ(three.status, one.status);
  EXPECT_EQ(three.particles, one.particles);
  ASSERT_TRUE(three.theta_rad && one.theta_rad);
  EXPECT_NEAR(*three.theta_rad, *one.theta_rad, 1e-9 * *one.theta_rad);
  EXPECT_NEAR(*three.significance, *one.significance, 1e-9 * std::abs(*one.significance));
  EXPECT_EQ(three.counts[7], 3 * one.counts[7]);
  // Three different ones: the raw P_n averaged index by index, the floor the mean count, the
  // median snapshot's time, the velocities pooled.
  std::vector<ParticleAnalysis> each;
  for (const Snapshot& s : snaps) each.push_back(analyse_particles(s, axis, o));
  const ParticleAnalysis w = analyse_particle_window(snaps, axis, o);
  ASSERT_EQ(w.power.size(), each[0].power.size());
  for (std::size_t n : {1u, 10u, 47u, 80u, 256u}) {
    const double mean = (each[0].power[n] + each[1].power[n] + each[2].power[n]) / 3.0;
    EXPECT_NEAR(w.power[n], mean, 1e-9 * mean) << n;
  }
  const double floor = (each[0].particles + each[1].particles + each[2].particles) / 3.0;
  EXPECT_NEAR(w.poisson_floor, floor, 1e-9 * floor);
  EXPECT_NEAR(w.grains_per_box, floor / o.bins, 1e-12);
  EXPECT_NEAR(
      w.fit_band_mean_power,
      (each[0].fit_band_mean_power + each[1].fit_band_mean_power + each[2].fit_band_mean_power) /
          3.0,
      1e-9 * w.fit_band_mean_power);
  // The one-snapshot standard error N / sqrt(n_fit) (the window's snapshots are not independent).
  EXPECT_NEAR(*w.significance, (w.fit_band_mean_power - floor) / (floor / std::sqrt(71.0)),
              1e-9 * std::abs(*w.significance));
  EXPECT_EQ(w.t_ms, each[1].t_ms);
  EXPECT_EQ(w.step, snaps[1].step);
  const double vr = (*each[0].mean_vr * each[0].particles + *each[1].mean_vr * each[1].particles +
                     *each[2].mean_vr * each[2].particles) /
                    (3.0 * floor);
  EXPECT_NEAR(*w.mean_vr, vr, 1e-9 * vr);
  ASSERT_EQ(w.status, "ok") << w.message;
  // Independent curtains of theta_c 0.06: the averaged spectrum's fit finds it.
  EXPECT_NEAR(*w.theta_rad, 0.06, 0.015);
  // Refused: an even window (no median snapshot), an empty one, steps out of order.
  EXPECT_THROW(analyse_particle_window(std::span(snaps).first(2), axis, o), InputError);
  EXPECT_THROW(analyse_particle_window(std::span<const Snapshot>(), axis, o), InputError);
  const std::vector<Snapshot> backwards{snaps[2], snaps[1], snaps[0]};
  EXPECT_THROW(analyse_particle_window(backwards, axis, o), InputError);
}

TEST(ParticleWindow, RenderWritesWindowsOfFramesCentredOnTheirMedianFrame) {
  const ejecta::test::TempDir tmp;
  const fs::path dir = tmp / "snapshots";
  const std::vector<Snapshot> snaps = window_snapshots(dir);
  const ParticleScene scene = window_scene(dir, "[analysis]\nframes_per_window = 3\n");
  EXPECT_EQ(scene.frames_per_window, 3);
  const ParticleRenderSummary sum = render_particle_shot(scene, dir / "shot");
  EXPECT_EQ(sum.frames, 6);
  const std::string shot_text = ejecta::test::slurp(sum.shot_toml);
  EXPECT_NE(shot_text.find("start_ms = 39\nwindow_ms = 6\n"), std::string::npos) << shot_text;
  const nlohmann::json truth = nlohmann::json::parse(ejecta::test::slurp(sum.truth_json));
  EXPECT_EQ(truth["frames_per_window"], 3);
  ASSERT_EQ(truth["times"].size(), 6u);
  ASSERT_EQ(truth["windows"].size(), 2u);
  const ImpactAxis axis{0.0, 0.0, kBedZ};
  for (int k = 0; k < 2; ++k) {
    const nlohmann::json& w = truth["windows"][k];
    EXPECT_DOUBLE_EQ(w["t_ms"].get<double>(), 42.0 + 6.0 * k);
    EXPECT_EQ(w["snapshots"], 3);
    EXPECT_DOUBLE_EQ(w["first_ms"].get<double>(), 40.0 + 6.0 * k);
    EXPECT_DOUBLE_EQ(w["last_ms"].get<double>(), 44.0 + 6.0 * k);
    EXPECT_EQ(w["median_snapshot"], truth["times"][3 * k + 1]);  // that snapshot's own analysis
    const ParticleAnalysis expected =
        analyse_particle_window(std::span(snaps).subspan(3 * k, 3), axis, scene.analysis);
    EXPECT_EQ(w["status"], expected.status);
    ASSERT_TRUE(expected.theta_rad);
    EXPECT_NEAR(w["theta_rad"].get<double>(), *expected.theta_rad, 1e-12);
    EXPECT_EQ(w["particles"], expected.particles);
  }
  // `ejecta analyse` cuts the same windows: three frames each, reported at the median frame.
  const Shot shot = load_shot(sum.shot_toml);
  const AnalysisResult res = analyse_shot(shot);
  ASSERT_EQ(res.lines.size(), 1u);
  ASSERT_EQ(res.lines[0].windows.size(), 2u);
  for (int k = 0; k < 2; ++k) {
    EXPECT_EQ(res.lines[0].windows[k].frames, 3);
    EXPECT_DOUBLE_EQ(res.lines[0].windows[k].t_ms, truth["windows"][k]["t_ms"].get<double>());
  }

  // The default, one frame per window: no "windows" in truth.json, a window per frame.
  const ParticleScene single = window_scene(dir, "");
  EXPECT_EQ(single.frames_per_window, 1);
  const ParticleRenderSummary one = render_particle_shot(single, dir / "single");
  EXPECT_FALSE(nlohmann::json::parse(ejecta::test::slurp(one.truth_json)).contains("windows"));
  EXPECT_NE(ejecta::test::slurp(one.shot_toml).find("start_ms = 39\nwindow_ms = 2\n"),
            std::string::npos);
}

TEST(ParticleWindow, InconsistentWindowsAreRefusedBeforeAnythingIsWritten) {
  const ejecta::test::TempDir tmp;
  const fs::path dir = tmp / "snapshots";
  auto refused = [&](const ParticleScene& scene) -> std::string {
    try {
      render_particle_shot(scene, dir / "shot");
    } catch (const InputError& e) {
      EXPECT_FALSE(fs::exists(dir / "shot")) << e.what();
      return e.what();
    }
    return "";
  };
  // Four snapshots are not whole windows of three.
  fs::remove_all(dir);
  window_snapshots(dir, 4);
  std::string m = refused(window_scene(dir, "[analysis]\nframes_per_window = 3\n"));
  EXPECT_NE(m.find("scene.toml: [analysis].frames_per_window = 3: 4 snapshots are not a whole "
                   "number of windows"),
            std::string::npos)
      << m;
  // Uneven times (40, 42, 45 ms).
  fs::remove_all(dir);
  window_snapshots(dir, 3, {40000, 42000, 45000});
  m = refused(window_scene(dir, "[analysis]\nframes_per_window = 3\n"));
  EXPECT_NE(m.find("frames_per_window = 3: snapshot times are not evenly spaced"),
            std::string::npos)
      << m;
  // ... are fine one frame per window.
  EXPECT_NO_THROW(render_particle_shot(window_scene(dir, ""), dir / "shot"));
  // Bad values of the key, one line naming it.
  for (const char* bad : {"0", "2", "-3", "2.5", "\"five\""}) {
    try {
      window_scene(dir, std::string("[analysis]\nframes_per_window = ") + bad + "\n");
      ADD_FAILURE() << bad << ": accepted";
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find("scene.toml: [analysis].frames_per_window: "),
                std::string::npos)
          << e.what();
      EXPECT_EQ(std::string(e.what()).find('\n'), std::string::npos);
    }
  }
}

// The view from above (particle_render.hpp): one ring per snapshot at the band's annulus. The
// synthetic cone rho = 60 mm + z, the band 33-70 mm above the surface; the camera 1000 mm above
// the impact point, focal 1000 px: the band's lowest tenth (33-36.7 mm, rho ~94.85 mm) lands at
// ~98.3 px from the impact pixel, its highest (66.3-70 mm, rho ~128.15 mm) at ~137.5 px, so the
// ring sits at ~117.9 px with (137.5 - 98.3) / 0.9 = 43.6 -> 43 or 45 rings.
TEST(ParticleRender, ViewFromAbovePlacesOneRingPerSnapshotAtTheBand) {
  const Snapshot snap = synthetic_curtain(0.06, 20000, 9);
  const ImpactAxis axis{0.0, 0.0, kBedZ};
  ParticleScene scene;
  scene.render.width = scene.render.height = 500;
  Camera& cam = scene.render.camera;
  cam.projection = Projection::Perspective;
  cam.focal_px = 1000.0;
  cam.principal_px = {249.5, 249.5};
  cam.position_mm = Vec3(0.0, 0.0, 1000.0);
  cam.pitch_deg = 90.0;
  ASSERT_TRUE(is_view_from_above(cam));
  scene.analysis.bed_height_mm = kBedZ * 1000.0;
  const std::vector<ParticleRing> rings = choose_rings(scene, {snap, snap}, {40.0, 60.0}, axis);
  ASSERT_EQ(rings.size(), 2u);
  const LineSpec& l = rings[0].spec;
  ASSERT_TRUE(l.is_ring());
  EXPECT_NEAR(*l.ring_px, 117.9, 1.0);
  EXPECT_NEAR(rings[0].inner_px, 98.3, 1.0);
  EXPECT_NEAR(rings[0].outer_px, 137.5, 1.0);
  EXPECT_EQ(l.band_px % 2, 1);
  EXPECT_NEAR(l.band_px, 43.6, 2.0);
  EXPECT_EQ(l.center_px, cv::Point2d(249.5, 249.5));
  EXPECT_NEAR(l.ring_height_mm, (83.0 + 120.0) / 2.0 - 50.0, 1e-9);
  EXPECT_EQ(l.samples, 512);
  EXPECT_EQ(l.band_noise, BandNoise::Psf);  // the noise through the grains' footprints
  ASSERT_TRUE(l.during_ms.has_value());
  EXPECT_EQ(l.during_ms->first, 40.0);
  EXPECT_EQ(rings[1].spec.during_ms->first, 60.0);
  EXPECT_EQ(rings[1].spec.name, "ring_60ms");
  // A frame too small for the ring: refused, naming the scene's key.
  ParticleScene small = scene;
  small.render.width = small.render.height = 200;
  small.render.camera.principal_px = {99.5, 99.5};
  try {
    choose_rings(small, {snap}, {40.0}, axis);
    ADD_FAILURE() << "a ring of 118 px in a 200 x 200 frame was accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("[camera]: the ring of the band at 40 ms"),
              std::string::npos)
        << e.what();
  }
  // [particles] draw: "all" (default) or "band", which keeps only the band's grains.
  const std::string head = "[particles]\nsources = [\"a.gz\"]\n[camera]\nmm_per_px = 1.0\n"
                           "impact_px = [200, 250]\n";
  const fs::path file = "scenes/particles/draw.toml";
  EXPECT_FALSE(parse_particle_scene(head, file).draw_band_only);
  const std::string draw_band = "[particles]\nsources = [\"a.gz\"]\ndraw = \"band\"\n[camera]\n"
                                "mm_per_px = 1.0\nimpact_px = [200, 250]\n";
  EXPECT_TRUE(parse_particle_scene(draw_band, file).draw_band_only);
  const Snapshot band = band_grains(snap, scene.analysis);
  EXPECT_GT(band.size(), 0u);
  EXPECT_LT(band.size(), snap.size());
  for (std::size_t i = 0; i < band.size(); ++i) {
    EXPECT_GE(band.z[i] * 1000.0, 83.0);
    EXPECT_LT(band.z[i] * 1000.0, 120.0);
  }
  try {
    std::string bad = draw_band;
    parse_particle_scene(bad.replace(bad.find("\"band\""), 6, "\"bands\""), file);
    ADD_FAILURE() << "draw = \"bands\" was accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("[particles].draw"), std::string::npos) << e.what();
  }
  // [analysis] optical_depth: absent (the view decides), true or false; nothing else.
  EXPECT_FALSE(parse_particle_scene(head, file).optical_depth.has_value());
  EXPECT_EQ(parse_particle_scene(head + "[analysis]\noptical_depth = false\n", file).optical_depth,
            std::optional<bool>(false));
  try {
    parse_particle_scene(head + "[analysis]\noptical_depth = 1\n", file);
    ADD_FAILURE() << "optical_depth = 1 was accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("draw.toml: [analysis].optical_depth"), std::string::npos)
        << e.what();
  }
}

TEST(ParticleRender, OpticalDepthOfTheFramesIsTheSplattedOne) {
  // The analysis' inversion (profile.hpp optical_depth_image) undoes the renderer's brightness
  // law with the levels render writes into shot.toml: background, background + level.
  ParticleRenderOptions o = ortho_options();
  o.background = 200.0;
  o.level = 3000.0;
  cv::Mat tau(1, 5, CV_64F);
  const double taus[5] = {0.0, 0.01, 0.3, 1.7, 4.0};
  for (int i = 0; i < 5; ++i) tau.at<double>(0, i) = taus[i];
  const cv::Mat back = optical_depth_image(brightness_from_tau(tau, o), 200.0, 3200.0);
  for (int i = 0; i < 5; ++i)
    EXPECT_NEAR(back.at<float>(0, i), taus[i], 1e-6 * std::exp(taus[i]) * 3200.0 / 3000.0) << i;
}
