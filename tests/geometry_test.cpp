// Geometry stage: arc length against closed forms, ray-cone intersections, limb, silhouette.
#include "ejecta/stages/geometry.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>

using namespace ejecta;

namespace {
Camera ortho() {
  Camera c;
  c.mm_per_px = 1.27;
  c.impact_px = {200.0, 230.0};
  return c;
}
Camera perspective() {
  Camera c;
  c.projection = Projection::Perspective;
  c.focal_px = 1200.0;
  c.principal_px = {199.5, 149.5};
  c.position_mm = Vec3(0.0, -1500.0, 100.0);
  c.pitch_deg = 3.0;
  return c;
}
}  // namespace

TEST(MapToArc, OrthographicMatchesAsinClosedForm) {
  const Camera cam = ortho();
  const double R = 140.0;
  Cone cone{R, row_height_mm(cam, 150.0), M_PI / 4};
  auto samples = line_samples({136.0, 150.0}, {263.0, 150.0}, 128);
  auto m = map_to_arc(cam, cone, samples);
  ASSERT_TRUE(m.ok()) << m.message;
  const double h = 80 * 1.27;
  const double x0 = (136.0 - 200.0) * 1.27;
  for (int j = 0; j < 128; ++j) {
    const double x = (samples[j].x - 200.0) * 1.27;
    EXPECT_NEAR(m.s[j], R * (std::asin(x / R) - std::asin(x0 / R)), 1e-9) << j;
    EXPECT_NEAR(m.r[j], std::hypot(R, h), 1e-9);
  }
  EXPECT_NEAR(m.mean_r_mm, std::hypot(R, h), 1e-9);
  EXPECT_NEAR(m.max_limb_fraction, 64 * 1.27 / R, 1e-12);
}

TEST(MapToArc, AxisOverrideShiftsTheCentre) {
  const Camera cam = ortho();
  Cone cone{150.0, 0.0, M_PI / 4};
  auto samples = line_samples({210.0, 230.0}, {230.0, 230.0}, 3);
  auto m = map_to_arc(cam, cone, samples, {}, 220.0);
  ASSERT_TRUE(m.ok());
  EXPECT_NEAR(m.points[1][0], 0.0, 1e-12);  // the middle sample sits on the axis
}

TEST(MapToArc, LimbIsAStatusNotNaN) {
  const Camera cam = ortho();
  Cone cone{100.0, 0.0, M_PI / 4};
  // The last sample at x = 0.9995 R: beyond the 0.999 threshold.
  const double u_end = 200.0 + 0.9995 * 100.0 / 1.27;
  auto m = map_to_arc(cam, cone, line_samples({200.0, 230.0}, {u_end, 230.0}, 64));
  EXPECT_EQ(m.status, ArcMapping::Status::Limb);
  EXPECT_EQ(m.limb_samples, 1);
  // Beyond the silhouette altogether.
  auto beyond = map_to_arc(cam, cone, line_samples({100.0, 230.0}, {320.0, 230.0}, 64));
  EXPECT_EQ(beyond.status, ArcMapping::Status::Limb);
  EXPECT_GT(beyond.limb_samples, 2);
  EXPECT_TRUE(std::isfinite(beyond.max_limb_fraction));
}

TEST(MapToArc, ZeroLengthLineIsDegenerate) {
  auto m = map_to_arc(ortho(), Cone{100.0, 0.0, M_PI / 4}, line_samples({200.0, 200.0}, {200.0, 200.0}, 8));
  EXPECT_EQ(m.status, ArcMapping::Status::Degenerate);
  auto one = map_to_arc(ortho(), Cone{100.0, 0.0, M_PI / 4}, line_samples({200.0, 200.0}, {201.0, 200.0}, 1));
  EXPECT_EQ(one.status, ArcMapping::Status::Degenerate);
}

TEST(MapToArc, TwoSamplesGiveTheArcBetweenThem) {
  const Camera cam = ortho();
  Cone cone{100.0, 0.0, M_PI / 4};
  auto m = map_to_arc(cam, cone, line_samples({200.0, 230.0}, {250.0, 230.0}, 2));
  ASSERT_TRUE(m.ok());
  EXPECT_NEAR(m.s[1], 100.0 * std::asin(50 * 1.27 / 100.0), 1e-9);
}

TEST(IntersectFrontSheet, PerspectiveHitsTheConeNearestTheCamera) {
  const Camera cam = perspective();
  Cone cone{150.0, 100.0, M_PI / 4};
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> ux(120.0, 280.0), uy(100.0, 200.0);
  int hits = 0;
  for (int i = 0; i < 200; ++i) {
    const cv::Point2d px(ux(rng), uy(rng));
    const Ray ray = pixel_ray(cam, px);
    auto p = intersect_front_sheet(ray, cone);
    if (!p) continue;
    ++hits;
    // On the cone, in front of the camera, and the first crossing: brute-force march from the
    // camera finds no earlier point inside the cone.
    EXPECT_NEAR(std::hypot((*p)[0], (*p)[1]), cone.radius_at((*p)[2]), 1e-7);
    const double t_hit = cv::norm(*p - ray.origin);
    for (double t = 0.0; t < t_hit - 1e-3; t += 0.5) {
      Vec3 q = ray.origin + ray.direction * t;
      EXPECT_GT(std::hypot(q[0], q[1]), cone.radius_at(q[2]) - 1e-9);
    }
    EXPECT_LT((*p)[1], 0.0);  // front sheet: the camera's side
    auto back = project_to_image(cam, *p);
    ASSERT_TRUE(back);
    EXPECT_NEAR(back->x, px.x, 1e-7);
    EXPECT_NEAR(back->y, px.y, 1e-7);
  }
  EXPECT_GT(hits, 100);
}

TEST(IntersectFrontSheet, CameraInsideTheConeSeesTheSheetAhead) {
  Camera cam = perspective();
  cam.position_mm = Vec3(0.0, 0.0, 300.0);  // on the axis, inside the cone
  Cone cone{150.0, 100.0, M_PI / 4};
  const Ray ray = pixel_ray(cam, cam.principal_px);
  auto p = intersect_front_sheet(ray, cone);
  ASSERT_TRUE(p);
  EXPECT_NEAR(std::hypot((*p)[0], (*p)[1]), cone.radius_at((*p)[2]), 1e-7);
  EXPECT_GT((*p)[1], 0.0);
}

TEST(MapToArc, PerspectiveCentralViewMatchesOrthographicForAFarCamera) {
  // A camera 1e7 mm away with a matched focal length is nearly orthographic (the front sheet is
  // ~120 mm nearer than the axis: its scale differs by ~1e-5, 0.002 mm over the line).
  Camera p = perspective();
  p.pitch_deg = 0.0;
  p.position_mm = Vec3(0.0, -1e7, 100.0);
  p.focal_px = 1e7 / 1.27;
  p.principal_px = {200.0, 150.0};
  Cone cone{140.0, 100.0, M_PI / 4};
  auto samples = line_samples({150.0, 150.0}, {250.0, 150.0}, 32);
  auto m = map_to_arc(p, cone, samples);
  ASSERT_TRUE(m.ok()) << m.message;
  const double x0 = -50 * 1.27;
  for (int j = 0; j < 32; ++j) {
    const double x = (samples[j].x - 200.0) * 1.27;
    EXPECT_NEAR(m.s[j], 140.0 * (std::asin(x / 140.0) - std::asin(x0 / 140.0)), 0.01) << j;
  }
}

TEST(LimbFraction, IsXOverRForTheSideView) {
  for (double x : {0.0, 30.0, -70.0, 99.0}) {
    Vec3 p(x, -std::sqrt(100.0 * 100.0 - x * x), 5.0);
    EXPECT_NEAR(limb_fraction(p, Vec3(0, 1, 0)), std::abs(x) / 100.0, 1e-12);
  }
}

TEST(Silhouette, EdgesWithinAPixelOfTheTruth) {
  // A row with a curtain covering [60.3, 251.8] exactly: partial pixels get their area fraction.
  cv::Mat img(40, 320, CV_32F, cv::Scalar(10.0f));
  const double left = 60.3, right = 251.8;
  for (int x = 0; x < 320; ++x) {
    const double a = std::max(x - 0.5, left), b = std::min(x + 0.5, right);
    const double cover = std::max(0.0, b - a);
    for (int y = 0; y < 40; ++y) img.at<float>(y, x) = static_cast<float>(10.0 + 200.0 * cover);
  }
  auto s = measure_silhouette(img, 20.0);
  ASSERT_TRUE(s.found) << s.message;
  EXPECT_NEAR(s.left_px, left, 0.25);
  EXPECT_NEAR(s.right_px, right, 0.25);
  EXPECT_NEAR(s.background, 10.0, 1e-6);
  EXPECT_NEAR(s.level, 210.0, 1e-6);
  EXPECT_NEAR(radius_from_silhouette(ortho(), s, 20.0, 0.0, M_PI / 4), 0.5 * (right - left) * 1.27, 0.3);
}

TEST(Silhouette, EmptyRowIsNotFound) {
  cv::Mat img(10, 100, CV_32F, cv::Scalar(5.0f));
  EXPECT_FALSE(measure_silhouette(img, 5.0).found);
  EXPECT_FALSE(measure_silhouette(img, 50.0).found);
}

TEST(RadiusFromSilhouette, PerspectiveTangentRaysGiveR) {
  Camera cam = perspective();
  cam.pitch_deg = 0.0;
  cam.position_mm = Vec3(0.0, -1500.0, 100.0);
  const double R = 150.0, h = 100.0;
  // The tangent points of the horizontal circle at the camera's height, seen from distance D.
  const double D = 1500.0;
  const double phi = std::acos(R / D);
  Vec3 right_tangent(R * std::sin(phi), -R * std::cos(phi), h), left_tangent(-R * std::sin(phi), -R * std::cos(phi), h);
  auto pr = project_to_image(cam, right_tangent), pl = project_to_image(cam, left_tangent);
  ASSERT_TRUE(pr && pl);
  Silhouette s;
  s.found = true;
  s.left_px = pl->x;
  s.right_px = pr->x;
  EXPECT_NEAR(radius_from_silhouette(cam, s, pr->y, h, M_PI / 4), R, 1e-4);
  EXPECT_NEAR(line_reference_height_mm(cam, {cam.principal_px.x, pr->y}), h, 1e-9);
}

TEST(ArcBlurGain, OrthographicMatchesClosedForm) {
  // gain = mm^2 mean_j (1 / cos^2 phi_j + tan^2 phi_j tan^2 alpha) for a horizontal line.
  const Camera cam = ortho();
  const double R = 140.0, alpha = M_PI / 4;
  Cone cone{R, row_height_mm(cam, 150.0), alpha};
  auto samples = line_samples({136.0, 150.0}, {263.0, 150.0}, 128);
  double expected = 0.0;
  for (const auto& p : samples) {
    const double phi = std::asin((p.x - 200.0) * 1.27 / R);
    expected += 1.0 / std::pow(std::cos(phi), 2) + std::pow(std::tan(phi) * std::tan(alpha), 2);
  }
  expected *= 1.27 * 1.27 / samples.size();
  EXPECT_NEAR(arc_blur_gain(cam, cone, samples), expected, 2e-3 * expected);
  // Vertical blur does not move a point on a cylinder (alpha = 0) to another azimuth.
  Cone cylinder{R, 0.0, 0.0};
  double flat = 0.0;
  for (const auto& p : samples) flat += 1.0 / (1.0 - std::pow((p.x - 200.0) * 1.27 / R, 2));
  flat *= 1.27 * 1.27 / samples.size();
  EXPECT_NEAR(arc_blur_gain(cam, cylinder, samples), flat, 2e-3 * flat);
}

TEST(PositionsAtAzimuths, OrthographicRowsMeetTheAzimuthsAtTheirOwnRadius) {
  // A 45 deg cone, R = 140 mm at row 150; a row 15 px above (larger radius) and one 15 px below.
  // The positions must map back to the asked azimuths, at x = rho(z) sin(phi) for the row.
  const Camera cam = ortho();
  const Cone cone{140.0, row_height_mm(cam, 150.0), M_PI / 4};
  std::vector<double> phi;
  for (int i = 0; i < 64; ++i) phi.push_back(-0.6 + 1.2 * i / 63.0);  // |x| / R up to 0.56
  for (const double dy : {-15.0, 15.0}) {
    const double y = 150.0 + dy, rho = cone.radius_at(row_height_mm(cam, y));
    const auto at = positions_at_azimuths(cam, cone, {136.0, y}, {263.0, y}, phi);
    ASSERT_TRUE(at.ok()) << at.message;
    ASSERT_EQ(at.positions.size(), phi.size());
    for (std::size_t i = 0; i < phi.size(); ++i) {
      EXPECT_NEAR(at.positions[i].y, y, 1e-12);
      const double x = (at.positions[i].x - cam.impact_px.x) * cam.mm_per_px;
      EXPECT_NEAR(x, rho * std::sin(phi[i]), 1e-3) << "row " << y;  // linear inversion at 512 pts
      const auto hit = intersect_front_sheet(pixel_ray(cam, at.positions[i]), cone);
      ASSERT_TRUE(hit);
      EXPECT_NEAR(azimuth_rad(*hit), phi[i], 1e-5);
    }
  }
  // A row above needs columns beyond the line's ends (the line is extended), one below does not.
  const double wide = 0.8;  // asin(0.8 R / R)
  std::vector<double> ends = {-std::asin(wide * 0.999), std::asin(wide * 0.999)};
  const auto above = positions_at_azimuths(cam, cone, {200.0 - 0.8 * 140 / 1.27, 135.0},
                                           {200.0 + 0.8 * 140 / 1.27, 135.0}, ends);
  ASSERT_TRUE(above.ok()) << above.message;
  EXPECT_LT(above.positions[0].x, 200.0 - 0.8 * 140 / 1.27 - 5.0);
  // Right to left: the same positions.
  const auto reversed = positions_at_azimuths(cam, cone, {263.0, 165.0}, {136.0, 165.0}, phi);
  const auto forward = positions_at_azimuths(cam, cone, {136.0, 165.0}, {263.0, 165.0}, phi);
  ASSERT_TRUE(reversed.ok() && forward.ok());
  for (std::size_t i = 0; i < phi.size(); ++i)
    EXPECT_NEAR(reversed.positions[i].x, forward.positions[i].x, 1e-3);
}

TEST(PositionsAtAzimuths, PerspectiveRoundTripsAndLimbIsAStatus) {
  const Camera cam = perspective();
  const Cone cone{150.0, line_reference_height_mm(cam, {200.0, 140.0}), M_PI / 4};
  std::vector<double> phi;
  for (int i = 0; i < 32; ++i) phi.push_back(-0.5 + 1.0 * i / 31.0);
  const auto at = positions_at_azimuths(cam, cone, {120.0, 140.0}, {280.0, 140.0}, phi);
  ASSERT_TRUE(at.ok()) << at.message;
  for (std::size_t i = 0; i < phi.size(); ++i) {
    EXPECT_NEAR(at.positions[i].y, 140.0, 1e-9);
    const auto hit = intersect_front_sheet(pixel_ray(cam, at.positions[i]), cone);
    ASSERT_TRUE(hit);
    EXPECT_NEAR(azimuth_rad(*hit), phi[i], 1e-5);
  }
  // Azimuths past the limb cannot be reached: a status, no NaN.
  const std::vector<double> beyond = {-1.7, 1.7};
  const auto limb = positions_at_azimuths(cam, cone, {120.0, 140.0}, {280.0, 140.0}, beyond);
  EXPECT_FALSE(limb.ok());
  EXPECT_TRUE(limb.positions.empty());
  EXPECT_FALSE(limb.message.empty());
}

TEST(BandSilhouettes, StraightEdgeFitAveragesTheRowsNoise) {
  // A cone's outline: edges moving 1 px per row apart (45 deg, orthographic), noisy rows. Each
  // row measured alone scatters; the band's fitted edges stay within a fraction of that.
  const int rows = 41, w = 400, h = 120;
  cv::Mat img(h, w, CV_32F);
  cv::RNG rng(3);
  rng.fill(img, cv::RNG::NORMAL, 0.0, 40.0);
  auto left_at = [](double y) { return 120.3 - (60.0 - y); };  // widens upward
  auto right_at = [](double y) { return 280.6 + (60.0 - y); };
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const double a = std::max(x - 0.5, left_at(y)), b = std::min(x + 0.5, right_at(y));
      img.at<float>(y, x) += static_cast<float>(10.0 + 200.0 * std::clamp(b - a, 0.0, 1.0));
    }
  std::vector<double> ys;
  for (int i = 0; i < rows; ++i) ys.push_back(40.0 + i);
  const auto band = measure_band_silhouettes(img, ys);
  ASSERT_EQ(band.size(), ys.size());
  double single_sq = 0.0, band_sq = 0.0;
  for (int i = 0; i < rows; ++i) {
    ASSERT_TRUE(band[i].found) << band[i].message;
    const auto one = measure_silhouette(img, ys[i]);
    single_sq +=
        std::pow(one.left_px - left_at(ys[i]), 2) + std::pow(one.right_px - right_at(ys[i]), 2);
    band_sq += std::pow(band[i].left_px - left_at(ys[i]), 2) +
               std::pow(band[i].right_px - right_at(ys[i]), 2);
  }
  const double single_rms = std::sqrt(single_sq / (2 * rows)),
               band_rms = std::sqrt(band_sq / (2 * rows));
  std::printf("edge rms: rows alone %.3f px, band fit %.3f px\n", single_rms, band_rms);
  EXPECT_LT(band_rms, 0.5 * single_rms);
  EXPECT_LT(band_rms, 0.25);
  // A row without a curtain: the band is not found.
  cv::Mat empty(h, w, CV_32F, cv::Scalar(5.0f));
  EXPECT_FALSE(measure_band_silhouettes(empty, ys).front().found);
}

// The view from above (rings, analysis.hpp): a perspective camera 1000 mm above the impact point
// looking straight down. pitch_deg = 90 is exact: the optical axis is -z, image right +x, image
// down -y, so the impact point lands on the principal point and a world point's pixel is
// principal + f (x, -y) / (H - z).
namespace {
Camera from_above(double x_mm = 0.0, double y_mm = 0.0) {
  Camera c;
  c.projection = Projection::Perspective;
  c.focal_px = 800.0;
  c.principal_px = {199.5, 199.5};
  c.position_mm = Vec3(x_mm, y_mm, 1000.0);
  c.pitch_deg = 90.0;
  return c;
}
}  // namespace

TEST(ViewFromAbove, PitchNinetyLooksStraightDown) {
  const Camera cam = from_above();
  const Ray axis = pixel_ray(cam, cam.principal_px);
  EXPECT_EQ(axis.direction, Vec3(0.0, 0.0, -1.0));  // exactly: no cos(pi / 2) residue
  const auto p = project_to_image(cam, Vec3(30.0, 40.0, 200.0));
  ASSERT_TRUE(p.has_value());
  EXPECT_NEAR(p->x, 199.5 + 800.0 * 30.0 / 800.0, 1e-12);
  EXPECT_NEAR(p->y, 199.5 - 800.0 * 40.0 / 800.0, 1e-12);
  // Round trip: the pixel's ray passes through the point.
  const Ray r = pixel_ray(cam, *p);
  const double t = (200.0 - r.origin[2]) / r.direction[2];
  const Vec3 q = r.origin + r.direction * t;
  EXPECT_NEAR(q[0], 30.0, 1e-9);
  EXPECT_NEAR(q[1], 40.0, 1e-9);
}

TEST(CircleSamples, ClockwiseFromImageUp) {
  const auto px = circle_samples({10.0, 20.0}, 5.0, 4);
  ASSERT_EQ(px.size(), 4u);
  EXPECT_NEAR(px[0].x, 10.0, 1e-12);  // up
  EXPECT_NEAR(px[0].y, 15.0, 1e-12);
  EXPECT_NEAR(px[1].x, 15.0, 1e-12);  // right
  EXPECT_NEAR(px[1].y, 20.0, 1e-12);
  EXPECT_NEAR(px[2].y, 25.0, 1e-12);  // down
  EXPECT_NEAR(px[3].x, 5.0, 1e-12);   // left
}

TEST(RingCone, PassesThroughTheRingsRaysAtItsHeight) {
  const Camera cam = from_above();
  // A ring of 100 px about the impact pixel: at height 30 mm its rays are 100 (1000 - 30) / 800
  // = 121.25 mm from the axis.
  const auto cone = ring_cone(cam, cam.principal_px, 100.0, 30.0, M_PI / 4.0);
  ASSERT_TRUE(cone.has_value());
  EXPECT_NEAR(cone->radius_mm, 121.25, 1e-9);
  EXPECT_EQ(cone->ref_height_mm, 30.0);
  // A height above the camera is not reached looking down.
  EXPECT_FALSE(ring_cone(cam, cam.principal_px, 100.0, 1500.0, M_PI / 4.0).has_value());
}

TEST(MapRing, AzimuthsAreExactAndTheRingIsOneHeightCircle) {
  const Camera cam = from_above();
  const Cone cone = *ring_cone(cam, cam.principal_px, 100.0, 30.0, M_PI / 4.0);
  const RingMapping m = map_ring(cam, cone, cam.principal_px, 100.0, {}, 512, 2048);
  ASSERT_TRUE(m.ok()) << m.message;
  ASSERT_EQ(m.positions.size(), 512u);
  for (std::size_t k = 0; k < m.positions.size(); ++k) {
    // Each position's ray meets the cone at the asked azimuth, at the ring's height and radius.
    const auto hit = intersect_front_sheet(pixel_ray(cam, m.positions[k]), cone);
    ASSERT_TRUE(hit.has_value());
    double d = azimuth_rad(*hit) - m.azimuths[k];
    d -= 2.0 * M_PI * std::round(d / (2.0 * M_PI));
    EXPECT_NEAR(d, 0.0, 1e-9) << k;
    EXPECT_NEAR((*hit)[2], 30.0, 1e-6);
    EXPECT_NEAR(std::hypot((*hit)[0], (*hit)[1]), 121.25, 1e-6);
    EXPECT_NEAR(cv::norm(m.positions[k] - cam.principal_px), 100.0, 1e-9);
    if (k > 0) {
      EXPECT_NEAR(m.azimuths[k] - m.azimuths[k - 1], 2.0 * M_PI / 512, 1e-12);
    }
  }
  EXPECT_NEAR(m.mean_radius_mm, 121.25, 1e-6);
  EXPECT_NEAR(m.mean_r_mm, std::hypot(121.25, 30.0), 1e-6);
  // A band's other ring at the centre's azimuths: the same azimuths, on a lower height circle.
  const RingMapping inner = map_ring(cam, cone, cam.principal_px, 90.0, m.azimuths, 512, 2048);
  ASSERT_TRUE(inner.ok());
  for (std::size_t k = 0; k < 512; k += 37) {
    double d = azimuth_rad(inner.points[k]) - m.azimuths[k];
    d -= 2.0 * M_PI * std::round(d / (2.0 * M_PI));
    EXPECT_NEAR(d, 0.0, 1e-9);
    EXPECT_LT(inner.points[k][2], 30.0);
  }
}

TEST(MapRing, OffAxisCameraStillGivesExactAzimuths) {
  // The camera 60 mm off the axis: image circles are no longer height circles, but every
  // position's ray meets the cone at its asked azimuth (the inversion of the dense mapping).
  const Camera cam = from_above(60.0, -40.0);
  const auto centre = *project_to_image(cam, Vec3(0.0, 0.0, 0.0));
  const Cone cone = *ring_cone(cam, centre, 100.0, 30.0, M_PI / 4.0);
  const RingMapping m = map_ring(cam, cone, centre, 100.0, {}, 256, 4096);
  ASSERT_TRUE(m.ok()) << m.message;
  double worst = 0.0;
  for (std::size_t k = 0; k < m.positions.size(); ++k) {
    const auto hit = intersect_front_sheet(pixel_ray(cam, m.positions[k]), cone);
    ASSERT_TRUE(hit.has_value());
    double d = azimuth_rad(*hit) - m.azimuths[k];
    d -= 2.0 * M_PI * std::round(d / (2.0 * M_PI));
    worst = std::max(worst, std::abs(d));
  }
  EXPECT_LT(worst, 1e-5);  // linear inversion between 4096 points around the circle
}

TEST(MapRing, ARingBesideTheAxisIsDegenerate) {
  const Camera cam = from_above();
  const Cone cone = *ring_cone(cam, cam.principal_px, 100.0, 30.0, M_PI / 4.0);
  // A small ring that does not enclose the impact pixel: its azimuth swings, never turns once.
  const RingMapping m = map_ring(cam, cone, cam.principal_px + cv::Point2d(120.0, 0.0), 10.0, {});
  EXPECT_EQ(m.status, RingMapping::Status::Degenerate);
  EXPECT_FALSE(m.message.empty());
}

TEST(RingBlurGain, IsOneOverTheRadiusSquaredOnAxis) {
  const Camera cam = from_above();
  const Cone cone = *ring_cone(cam, cam.principal_px, 100.0, 30.0, M_PI / 4.0);
  const RingMapping m = map_ring(cam, cone, cam.principal_px, 100.0, {}, 64, 1024);
  ASSERT_TRUE(m.ok());
  EXPECT_NEAR(ring_blur_gain(cam, cone, m.positions), 1.0 / (100.0 * 100.0), 1e-8);
}
