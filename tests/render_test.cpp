// Synthetic shots (render.hpp): the rendered intensities against the closed form, output depth,
// truth.json, the silhouette, bad scenes. The scenes are scenes/synthetic/*.toml, changed in the
// struct where a test needs it (noise off, one ray per pixel, ...).
#include "ejecta/render/render.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <fstream>
#include <sstream>

#include <opencv2/imgcodecs.hpp>

#include "ejecta/core/error.hpp"
#include "ejecta/io/io.hpp"
#include "test_support.hpp"

namespace fs = std::filesystem;
using namespace ejecta;

namespace {

const fs::path kScenes = fs::path(EJECTA_SOURCE_DIR) / "scenes" / "synthetic";

using ejecta::test::TempDir;

// The default scene without noise, one ray per pixel at its centre, all 16 bits: pixel values
// are then the closed form rounded to an integer.
RenderScene exact_default() {
  RenderScene s = load_render_scene(kScenes / "default.toml");
  s.sensor.noise_sigma = 0.0;
  s.sensor.supersample = 1;
  s.bits_used = 16;
  s.curtain.background = 3000.0;
  s.curtain.level = 20000.0;
  return s;
}

// tau = sqrt(D_c / g) = sqrt(0.2 m / 9.81 m/s^2) = 142.784 ms; r_rim = 100 mm (t / tau)^0.4.
double rim_closed_form(double t_ms) {
  return 100.0 * std::pow(t_ms / 142.78431229270645, 0.4);
}

}  // namespace

TEST(Render, DefaultSceneLoads) {
  const RenderScene s = load_render_scene(kScenes / "default.toml");
  EXPECT_EQ(s.name, "default");
  EXPECT_EQ(s.width, 352);
  EXPECT_EQ(s.frame_count, 30);
  EXPECT_DOUBLE_EQ(s.camera.mm_per_px, 1.27);
  EXPECT_DOUBLE_EQ(s.pattern.theta_c_rad, 0.06);
  EXPECT_EQ(s.pattern.mode, PatternMode::Exact);
  ASSERT_EQ(s.lines.size(), 1u);
  EXPECT_EQ(s.lines[0].samples, 128);
  EXPECT_NEAR(s.tau_ms(), 142.784, 1e-3);
  EXPECT_NEAR(rim_radius_mm(s, 30.0), rim_closed_form(30.0), 1e-9);
  EXPECT_NEAR(rim_radius_mm(s, 500.0), 100.0, 1e-12);  // the rim stops at D_c / 2
}

// The line's pixels (row 55, h = 63 x 1.27 mm) against the exact pattern written out here from
// the formula of render.hpp: s = R phi, phi = asin(x / R), harmonics on the line's DFT bins.
TEST(Render, LineIntensityMatchesClosedForm) {
  const RenderScene s = exact_default();
  for (int frame : {0, 17}) {
    const double t = s.frame_time_ms(frame);
    const double h = 63 * 1.27;
    const double R = rim_closed_form(t) + h;  // tan 45 deg = 1
    const double r = std::sqrt(R * R + h * h);
    const int N = 128;
    auto arc = [&](double px_x) { return R * std::asin((px_x - 175.5) * 1.27 / R); };
    const double s_a = arc(112.0), s_b = arc(239.0);
    const double L = N * (s_b - s_a) / (N - 1);
    const double B = std::pow(0.06 * r, 2);
    const std::vector<double> psi = pattern_phases(1, N / 2);
    double power = 0.0;
    std::vector<double> a(N / 2 + 1);
    for (int n = 1; n <= N / 2; ++n) {
      a[n] = std::exp(-0.5 * B * std::pow(n / L, 2));
      power += 0.5 * a[n] * a[n];
    }
    const cv::Mat img = render_frame(s, frame);
    ASSERT_EQ(img.type(), CV_16UC1);
    double worst = 0.0;
    for (int x = 112; x <= 239; ++x) {
      double g = 0.0;
      for (int n = 1; n <= N / 2; ++n)
        g += a[n] * std::cos(2 * M_PI * n * (arc(x) - s_a) / L + psi[n - 1]);
      const double expected = 3000.0 + 20000.0 * (1.0 + 0.2 * g / std::sqrt(power));
      worst = std::max(worst, std::abs(img.at<uint16_t>(55, x) - expected));
    }
    // Rounding to integers (0.5) and the pattern's float table (< 1e-4 of the modulation).
    EXPECT_LT(worst, 0.6) << "frame " << frame;
    // Off the curtain: background; above the top (row 0) and beyond the silhouette (column 0).
    EXPECT_EQ(img.at<uint16_t>(0, 175), 3000);
    EXPECT_EQ(img.at<uint16_t>(55, 0), 3000);
    EXPECT_EQ(img.at<uint16_t>(125, 175), 3000);  // below the target surface
  }
}

// The modulation's RMS over the line is `contrast` times the level (g is normalised).
TEST(Render, ContrastIsTheRelativeRms) {
  RenderScene s = exact_default();
  const cv::Mat img = render_frame_float(s, 5);
  double sum = 0.0, sum2 = 0.0;
  for (int x = 112; x <= 239; ++x) {
    const double v = (img.at<float>(55, x) - 3000.0) / 20000.0 - 1.0;
    sum += v;
    sum2 += v * v;
  }
  const double mean = sum / 128, rms = std::sqrt(sum2 / 128 - mean * mean);
  // Samples uneven in s and a finite sum: within 15% of 0.2.
  EXPECT_NEAR(rms, 0.2, 0.03);
}

TEST(Render, SixteenBitOutputKeepsDepth) {
  TempDir dir;
  RenderScene s = load_render_scene(kScenes / "default.toml");
  s.frame_count = 2;
  const RenderSummary summary = render_shot(s, dir.path);
  EXPECT_EQ(summary.frames, 2);
  const cv::Mat read =
      cv::imread((dir.path / "frames" / "f0001.png").string(), cv::IMREAD_UNCHANGED);
  ASSERT_EQ(read.type(), CV_16UC1);
  double lo = 0, hi = 0;
  cv::minMaxLoc(read, &lo, &hi);
  EXPECT_GT(hi, 2000.0);  // the curtain: background 300 + level 2000 (x modulation)
  EXPECT_LE(hi, 4095.0);  // 12 bits used
  EXPECT_EQ(cv::norm(read, render_frame(s, 1), cv::NORM_INF), 0.0);  // exactly what was rendered

  s.bits = 8;
  s.bits_used = 8;
  s.curtain.background = 20.0;
  s.curtain.level = 150.0;
  TempDir dir8;
  render_shot(s, dir8.path);
  const cv::Mat read8 =
      cv::imread((dir8.path / "frames" / "f0000.png").string(), cv::IMREAD_UNCHANGED);
  EXPECT_EQ(read8.type(), CV_8UC1);
}

TEST(Render, TruthJsonHoldsTheAnswerPerWindowAndFrame) {
  const RenderScene s = load_render_scene(kScenes / "default.toml");
  const nlohmann::json truth = scene_truth(s);
  EXPECT_DOUBLE_EQ(truth.at("theta_c_rad").get<double>(), 0.06);
  EXPECT_EQ(truth.at("mode"), "exact");
  EXPECT_NEAR(truth.at("tau_ms").get<double>(), 142.784, 1e-3);
  ASSERT_EQ(truth.at("lines").size(), 1u);
  const auto& line = truth.at("lines")[0];
  EXPECT_EQ(line.at("name"), "h80");
  const auto& frames = line.at("frames");
  ASSERT_EQ(frames.size(), 30u);
  const double h = 63 * 1.27;
  for (int i = 0; i < 30; ++i) {
    const double R = rim_closed_form(30.0 + 2.0 * i) + h;
    EXPECT_NEAR(frames[i].at("R_mm").get<double>(), R, 1e-9);
    EXPECT_NEAR(frames[i].at("r_mm").get<double>(), std::hypot(R, h), 1e-9);
    EXPECT_NEAR(frames[i].at("lambda_mm").get<double>(), 0.06 * std::hypot(R, h), 1e-9);
  }
  const auto& windows = line.at("windows");
  ASSERT_EQ(windows.size(), 6u);  // 30 .. 88 ms in windows of 10 ms from 30 ms
  for (int w = 0; w < 6; ++w) {
    EXPECT_DOUBLE_EQ(windows[w].at("t_ms").get<double>(), 34.0 + 10.0 * w);  // the median frame
    EXPECT_EQ(windows[w].at("frames").get<int>(), 5);
    double r = 0.0;
    for (int i = 5 * w; i < 5 * w + 5; ++i) r += frames[i].at("r_mm").get<double>() / 5.0;
    EXPECT_NEAR(windows[w].at("r_mm").get<double>(), r, 1e-9);
    EXPECT_NEAR(windows[w].at("lambda_mm").get<double>(), 0.06 * r, 1e-9);
    EXPECT_DOUBLE_EQ(windows[w].at("theta_rad").get<double>(), 0.06);
  }
  // The line spans |x| / R <= 63.5 x 1.27 / R at the first frame.
  EXPECT_NEAR(frames[0].at("max_limb_fraction").get<double>(),
              63.5 * 1.27 / (rim_closed_form(30.0) + h), 1e-9);
}

TEST(Render, RenderShotWritesAShotThatLoads) {
  TempDir dir;
  RenderScene s = load_render_scene(kScenes / "noisy_blurred.toml");
  s.frame_count = 3;
  render_shot(s, dir.path);
  std::vector<std::string> warnings;
  const Shot shot = load_shot(dir.path / "shot.toml", &warnings);
  EXPECT_TRUE(warnings.empty()) << warnings.front();
  EXPECT_EQ(shot.name, "noisy_blurred");
  EXPECT_EQ(shot.source, dir.path / "frames");
  EXPECT_DOUBLE_EQ(*shot.interval_ms, 2.0);
  EXPECT_DOUBLE_EQ(*shot.first_ms, 30.0);
  EXPECT_DOUBLE_EQ(shot.crater_diameter_mm, 200.0);
  EXPECT_FALSE(shot.radius_mm.has_value());  // "auto"
  EXPECT_DOUBLE_EQ(shot.camera.mm_per_px, 1.27);
  EXPECT_EQ(shot.camera.impact_px, cv::Point2d(175.5, 118.0));
  ASSERT_EQ(shot.lines.size(), 1u);
  EXPECT_EQ(shot.lines[0].from_px, cv::Point2d(112.0, 55.0));
  // The known blur: Gaussian sigma and the 3 x 3 pixel footprint, (1 - 1/9) / 12 px^2.
  const double blur = s.sensor.blur_sigma_px;
  EXPECT_NEAR(shot.analysis.psf_sigma_px, std::sqrt(blur * blur + (8.0 / 9.0) / 12.0), 1e-12);
  EXPECT_TRUE(fs::exists(dir.path / "truth.json"));
  EXPECT_TRUE(fs::exists(dir.path / "frames" / "f0002.png"));
  EXPECT_FALSE(fs::exists(dir.path / "frames" / "f0003.png"));
}

// The silhouette of a rendered frame (measure_silhouette, as the analysis does) is within a pixel
// of the true rho at that row, and centred on the axis.
TEST(Render, SilhouetteMatchesTheCone) {
  RenderScene s = load_render_scene(kScenes / "default.toml");
  s.sensor.noise_sigma = 0.0;
  for (int frame : {0, 29}) {
    const cv::Mat img = render_frame_float(s, frame);
    for (int row : {40, 55, 90}) {
      const Silhouette sil = measure_silhouette(img, row);
      ASSERT_TRUE(sil.found) << sil.message;
      const double rho_px = (rim_closed_form(s.frame_time_ms(frame)) + (118 - row) * 1.27) / 1.27;
      EXPECT_NEAR(sil.half_width_px(), rho_px, 1.0) << "frame " << frame << " row " << row;
      EXPECT_NEAR(sil.axis_px(), 175.5, 0.5);
    }
  }
}

TEST(Render, PerspectiveLineGeometryMeetsTheCone) {
  const RenderScene s = load_render_scene(kScenes / "perspective.toml");
  const LineGeometry g = line_geometry(s, s.lines[0], 40.0);
  ASSERT_TRUE(g.ok);
  // Every sample's ray meets the cone: its point projects back onto the sample's pixel.
  const Cone cone = curtain_cone(s, 40.0);
  for (const cv::Point2d& px : line_samples(s.lines[0].from_px, s.lines[0].to_px, 8)) {
    auto p = intersect_front_sheet(pixel_ray(s.camera, px), cone);
    ASSERT_TRUE(p.has_value());
    EXPECT_NEAR(std::hypot((*p)[0], (*p)[1]), cone.radius_at((*p)[2]), 1e-6);
    auto back = project_to_image(s.camera, *p);
    ASSERT_TRUE(back.has_value());
    EXPECT_NEAR(back->x, px.x, 1e-6);
    EXPECT_NEAR(back->y, px.y, 1e-6);
  }
  EXPECT_GT(g.s_b - g.s_a, 0.0);
  EXPECT_NEAR(g.L, 128 * g.ds, 1e-9);
}

TEST(Render, RandomPatternIsFixedInAzimuth) {
  RenderScene s = load_render_scene(kScenes / "random.toml");
  const RayPattern a = RayPattern::build(s, 30.0), b = RayPattern::build(s, 48.0);
  for (double phi : {-1.0, -0.3, 0.0, 0.2, 0.9}) EXPECT_DOUBLE_EQ(a.exact(phi), b.exact(phi));
  // A different seed is a different realisation.
  s.pattern.seed = 2;
  EXPECT_NE(RayPattern::build(s, 30.0).exact(0.2), a.exact(0.2));
}

TEST(Render, BadScenesNameTheFileAndKey) {
  const fs::path origin = "/scenes/bad.toml";
  std::ifstream in(kScenes / "default.toml");
  std::stringstream text;
  text << in.rdbuf();
  const std::string good = text.str();
  auto message = [&](const std::string& toml) {
    try {
      parse_render_scene(toml, origin);
    } catch (const InputError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  auto replace = [&](const std::string& from, const std::string& to) {
    std::string t = good;
    t.replace(t.find(from), from.size(), to);
    return t;
  };
  EXPECT_EQ(message(replace("theta_c_rad = 0.06", "")),
            "/scenes/bad.toml: [pattern].theta_c_rad: missing (required)");
  EXPECT_EQ(message(replace("mm_per_px = 1.27", "mm_per_px = \"x\"")),
            "/scenes/bad.toml: [camera].mm_per_px: expected a number (mm/px), got a string");
  EXPECT_EQ(message(replace("bits = 16", "bits = 12")),
            "/scenes/bad.toml: [image].bits: must be 8 or 16, got 12");
  EXPECT_EQ(message(replace("supersample = 3", "supersampel = 3")),
            "/scenes/bad.toml: [sensor].supersampel: unknown key (did you mean supersample?)");
  EXPECT_EQ(message(replace("to_px = [239.0, 55.0]", "to_px = [400.0, 55.0]")),
            "/scenes/bad.toml: [[lines]][1].to_px: outside the image");
  EXPECT_NE(message(replace("\n[image]\n", "\n[image\n")).find("/scenes/bad.toml:"),
            std::string::npos);
}

// A render that fails leaves no truth.json (not even an older one).
TEST(Render, FailedRenderLeavesNoTruth) {
  TempDir dir;
  RenderScene s = load_render_scene(kScenes / "default.toml");
  s.frame_count = 1;
  render_shot(s, dir.path);
  ASSERT_TRUE(fs::exists(dir.path / "truth.json"));
  // The line beyond the curtain's silhouette: exact mode cannot align the pattern with it.
  s.lines[0].from_px = {5.0, 55.0};
  EXPECT_THROW(render_shot(s, dir.path), InputError);
  EXPECT_FALSE(fs::exists(dir.path / "truth.json"));
}

TEST(RenderCli, WritesTheShotAndRejectsBadScenes) {
  TempDir dir;
  const fs::path scene = dir.path / "scene.toml";
  {
    std::ifstream in(kScenes / "wide.toml");
    std::ofstream out(scene);
    out << in.rdbuf();
  }
  const std::string cli = EJECTA_CLI;
  const fs::path out = dir.path / "shot";
  int rc = std::system(
      (cli + " render " + scene.string() + " --out " + out.string() + " > /dev/null").c_str());
  EXPECT_EQ(WEXITSTATUS(rc), 0);
  EXPECT_TRUE(fs::exists(out / "truth.json"));
  EXPECT_TRUE(fs::exists(out / "frames" / "f0004.png"));

  std::ofstream(scene, std::ios::app) << "\n[bogus]\nx = 1\n";
  const fs::path err = dir.path / "err.txt";
  rc = std::system((cli + " render " + scene.string() + " --out " + (dir.path / "bad").string() +
                    " 2> " + err.string())
                       .c_str());
  EXPECT_EQ(WEXITSTATUS(rc), 2);
  std::ifstream e(err);
  std::string first, second;
  std::getline(e, first);
  EXPECT_NE(first.find("scene.toml: [bogus]: unknown table"), std::string::npos) << first;
  EXPECT_FALSE(std::getline(e, second)) << "one line only";
  EXPECT_FALSE(fs::exists(dir.path / "bad" / "truth.json"));
}

// The optional brightness laws at one curtain point, against their formulas (render.hpp).
TEST(Render, BrightnessLawsAndObliquity) {
  RenderScene s = exact_default();
  const double t = 40.0;
  const RayPattern pattern = RayPattern::build(s, t);
  const Cone cone = curtain_cone(s, t);
  const Ray ray = pixel_ray(s.camera, {150.0, 55.0});
  const auto p = intersect_front_sheet(ray, cone);
  ASSERT_TRUE(p.has_value());
  const double phi = std::atan2((*p)[0], -(*p)[1]);
  const double m = 1.0 + 0.2 * pattern(phi);
  EXPECT_NEAR(curtain_brightness(s, pattern, *p, ray.direction, cone), 3000.0 + 20000.0 * m, 1e-6);

  // Obliquity: 1 / |cos i| with i between the line of sight (+y) and the cone's unit normal
  // (x / rho, y / rho, -tan 45) / sqrt(2): cos i = |y| / (rho sqrt 2).
  s.curtain.obliquity = true;
  const double rho = std::hypot((*p)[0], (*p)[1]);
  const double cos_i = std::abs((*p)[1]) / (rho * std::sqrt(2.0));
  EXPECT_NEAR(curtain_brightness(s, pattern, *p, ray.direction, cone), 3000.0 + 20000.0 * m / cos_i,
              1e-6);

  s.curtain.obliquity = false;
  s.curtain.brightness = BrightnessLaw::OpticalDepth;
  s.curtain.optical_depth = 2.0;
  EXPECT_NEAR(curtain_brightness(s, pattern, *p, ray.direction, cone),
              3000.0 + 20000.0 * (1.0 - std::exp(-2.0 * m)) / (1.0 - std::exp(-2.0)), 1e-6);
}
