// Rays: sphere geometry, map sampling (seam, poles), SITE.toml validation, and the ring analysis
// on synthetic sphere maps with a known answer and on the shipped real maps.
#include "ejecta/analysis/rays.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <complex>
#include <filesystem>
#include <random>
#include <set>

#include "ejecta/core/error.hpp"

namespace {

using namespace ejecta;

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;
constexpr double kMoonKm = 1737.4;

// ---- geometry -----------------------------------------------------------------------------------

TEST(RaysGeometry, DestinationIsAtTheDistanceAndAzimuthAsked) {
  const LonLat origins[] = {{0.3, 0.1}, {-2.0, 1.2}, {3.1, -0.75}, {0.0, -1.5}};
  for (const LonLat& o : origins)
    for (double az : {0.0, 0.7, 1.9, 3.0, 4.4, 6.0})
      for (double delta : {1e-4, 0.05, 0.3, 1.2}) {
        const LonLat p = destination(o, az, delta);
        EXPECT_NEAR(angular_distance(o, p), delta, 1e-12 + 1e-10 * delta);
        const double back = initial_azimuth(o, p);
        EXPECT_NEAR(std::remainder(back - az, 2.0 * kPi), 0.0, 1e-8);
      }
}

TEST(RaysGeometry, DestinationAlongAMeridianAndTheEquator) {
  const LonLat north = destination({0.2, 0.1}, 0.0, 0.3);
  EXPECT_NEAR(north.lat, 0.4, 1e-14);
  EXPECT_NEAR(north.lon, 0.2, 1e-14);
  const LonLat east = destination({0.2, 0.0}, kPi / 2, 0.3);
  EXPECT_NEAR(east.lat, 0.0, 1e-14);
  EXPECT_NEAR(east.lon, 0.5, 1e-14);
}

// ---- the map ------------------------------------------------------------------------------------

MapSpec globe() {
  return MapSpec{};
}

TEST(RayMap, PixelCentresFollowTheReadme) {
  const RayMap map(cv::Mat::zeros(2048, 4096, CV_32F), globe(), kMoonKm);
  // README: the centre of (col i, row j) is lon = -180 + (i + 0.5) 360/4096, lat = 90 - (j + 0.5)
  // 180/2048.
  const double lon = -180.0 + (100 + 0.5) * 360.0 / 4096, lat = 90.0 - (700 + 0.5) * 180.0 / 2048;
  const cv::Point2d px = map.to_pixel({lon * kDeg, lat * kDeg});
  EXPECT_NEAR(px.x, 100.0, 1e-9);
  EXPECT_NEAR(px.y, 700.0, 1e-9);
  EXPECT_NEAR(map.pixel_km(), kMoonKm * kPi / 2048, 1e-9);
}

TEST(RayMap, SamplingIsSeamlessAcrossTheLongitudeEdge) {
  // A pattern periodic in longitude (3 cycles around): cubic sampling at the seam must see the
  // wrapped neighbours, not a clamped edge.
  const int W = 64, H = 32;
  cv::Mat img(H, W, CV_32F);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x)
      img.at<float>(y, x) = static_cast<float>(std::cos(2 * kPi * 3 * x / W));
  const RayMap map(img, globe(), kMoonKm);
  for (double x : {-0.5, -0.25, W - 0.75, W - 0.5, W + 0.3}) {
    const double expected = std::cos(2 * kPi * 3 * x / W);
    EXPECT_NEAR(map.sample({x, 10.0}, Interpolation::Cubic), expected, 2e-3) << "x = " << x;
  }
  EXPECT_NEAR(map.sample({-0.25, 10.0}, Interpolation::Cubic),
              map.sample({W - 0.25, 10.0}, Interpolation::Cubic), 1e-12);
  EXPECT_TRUE(map.contains({-3.0, 10.0}));
}

TEST(RayMap, BeyondAPoleIsTheOppositeMeridian) {
  const int W = 16, H = 8;
  cv::Mat img(H, W, CV_32F);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) img.at<float>(y, x) = static_cast<float>(100 * y + x);
  const RayMap map(img, globe(), kMoonKm);
  // Row -1 (just beyond the north pole) at column 3 is row 0 at column 3 + W/2.
  EXPECT_EQ(map.sample({3.0, -1.0}, Interpolation::Nearest), 0 * 100 + 11);
  EXPECT_EQ(map.sample({12.0, static_cast<double>(H)}, Interpolation::Nearest), (H - 1) * 100 + 4);
}

TEST(RayMap, APartialMapDoesNotWrap) {
  MapSpec spec;
  spec.lon_min_deg = -10.0;
  spec.lon_max_deg = 10.0;
  const RayMap map(cv::Mat::zeros(100, 100, CV_32F), spec, kMoonKm);
  EXPECT_FALSE(map.wraps_longitude());
  EXPECT_FALSE(map.contains({-1.0, 50.0}));
  EXPECT_TRUE(map.contains({99.4, 50.0}));
}

// ---- synthetic ray maps -------------------------------------------------------------------------

// A ray pattern whose brightness depends on azimuth alone, around a crater at (lon0, lat0):
//   f(az) = 100 + 10 sum_{n=1}^{n_max} a_n cos(n az + phi_n),  a_n = sqrt(exp(-B k_n^2)),
// k_n = n / (2 pi) cycles per radian, B = theta^2, phases phi_n uniform (std::mt19937, seed 7).
// Its azimuthal power is exactly P_n ~ exp(-B k_n^2): theta_c = theta. Painted on a 4096 x 2048
// equirectangular Moon map (2.665 km per pixel) at every pixel within 6 rim radii of the centre,
// from the pixel centre's great-circle azimuth; 100 elsewhere. n_max: a_n < 1e-8, at most 255
// (no aliasing on 512 azimuths).
struct SyntheticRays {
  double lon_deg, lat_deg, rim_km, theta;
};

cv::Mat paint_rays(const SyntheticRays& s, int W, int H, double radius_km) {
  const double B = s.theta * s.theta;
  std::vector<std::complex<double>> c;  // c_n = a_n exp(i phi_n), n = 1 ..
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> phase(0.0, 2.0 * kPi);
  for (int n = 1; n <= 255; ++n) {
    const double k = n / (2.0 * kPi);
    const double a = std::sqrt(std::exp(-B * k * k));
    if (a < 1e-8) break;
    c.push_back(std::polar(a, phase(rng)));
  }
  cv::Mat img(H, W, CV_32F, cv::Scalar(100.0f));
  const LonLat centre{s.lon_deg * kDeg, s.lat_deg * kDeg};
  const double reach = 6.0 * s.rim_km / radius_km;  // radians
  for (int y = 0; y < H; ++y) {
    const double lat = (90.0 - (y + 0.5) * 180.0 / H) * kDeg;
    if (std::abs(lat - centre.lat) > reach) continue;
    for (int x = 0; x < W; ++x) {
      const LonLat p{(-180.0 + (x + 0.5) * 360.0 / W) * kDeg, lat};
      if (angular_distance(centre, p) > reach) continue;
      const double az = initial_azimuth(centre, p);
      const std::complex<double> z = std::polar(1.0, az);
      std::complex<double> zn = 1.0;
      double f = 0.0;
      for (const auto& cn : c) {
        zn *= z;
        f += (cn * zn).real();
      }
      img.at<float>(y, x) = static_cast<float>(100.0 + 10.0 * f);
    }
  }
  return img;
}

void expect_recovers(const SyntheticRays& s) {
  const RayMap map(paint_rays(s, 4096, 2048, kMoonKm), globe(), kMoonKm);
  CraterSpec crater;
  crater.name = "synthetic";
  crater.lon_deg = s.lon_deg;
  crater.lat_deg = s.lat_deg;
  crater.rim_radius_km = s.rim_km;
  const RingOptions options;  // defaults: 1.5 .. 5 rim radii, 512 azimuths, n 10..80, 192..256
  const CraterResult result = analyse_crater(map, crater, options);
  ASSERT_EQ(result.rings.size(), options.distances_rim.size());
  double worst = 0.0;
  for (const RingResult& r : result.rings) {
    ASSERT_EQ(r.status, "ok") << "d/R = " << r.distance_rim << ": " << r.message;
    // lambda_km = theta rho exactly for a constant-angle pattern; theta_rad = lambda / r.
    const double expected = s.theta * r.rho_km / r.r_km;
    EXPECT_NEAR(*r.theta_rad, expected, 0.03 * expected) << "d/R = " << r.distance_rim;
    EXPECT_NEAR(*r.lambda_km, s.theta * r.rho_km, 0.03 * s.theta * r.rho_km);
    EXPECT_GT(*r.theta_err_rad, 0.0);
    worst = std::max(worst, std::abs(*r.theta_rad / expected - 1.0));
  }
  const AzimuthalResult& a = result.azimuthal;
  ASSERT_EQ(a.status, "ok") << a.message;
  EXPECT_EQ(a.rings_used, static_cast<int>(options.distances_rim.size()));
  EXPECT_NEAR(*a.theta_rad, s.theta, 0.03 * s.theta);
  std::printf("[ synthetic lat %.0f lon %.0f ] theta %.3f: 2-D %.4f (%+.2f%%), worst ring %.2f%%\n",
              s.lat_deg, s.lon_deg, s.theta, *a.theta_rad, 100.0 * (*a.theta_rad / s.theta - 1.0),
              100.0 * worst);
  // The unwrap has one column per azimuth and no hole on a global map.
  EXPECT_EQ(result.unwrap.cols, options.azimuths);
  EXPECT_EQ(result.unwrap.rows, options.unwrap_rows);
  EXPECT_TRUE(cv::checkRange(result.unwrap));
}

TEST(RaysSynthetic, RecoversThetaAtLowLatitude) {
  expect_recovers({30.0, 10.0, 100.0, 0.25});
}

// theta 0.1 here: a narrower pattern (lambda 15 .. 50 km, 6 .. 19 map pixels) on a map stretched
// 2.4 times east-west.
TEST(RaysSynthetic, RecoversThetaAtHighLatitude) {
  expect_recovers({-40.0, 65.0, 100.0, 0.1});
}

TEST(RaysSynthetic, RecoversThetaAcrossTheLongitudeSeam) {
  expect_recovers({179.0, -20.0, 100.0, 0.25});
}

TEST(RaysSynthetic, RecoversThetaOnAPlainMap) {
  // A flat top-down image, 1 km per pixel, crater at (600, 500), rim 60 km, theta 0.2 rad:
  // f(az) painted from each pixel's azimuth clockwise from north (up). On a plain map rho = r, so
  // every ring and the 2-D estimate give theta itself.
  const double theta = 0.2, B = theta * theta;
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> phase(0.0, 2.0 * kPi);
  std::vector<std::complex<double>> c;
  for (int n = 1; n <= 255; ++n) {
    const double k = n / (2.0 * kPi), a = std::sqrt(std::exp(-B * k * k));
    if (a < 1e-8) break;
    c.push_back(std::polar(a, phase(rng)));
  }
  cv::Mat img(1000, 1200, CV_32F);
  for (int y = 0; y < img.rows; ++y)
    for (int x = 0; x < img.cols; ++x) {
      const double az = std::atan2(x - 600.0, 500.0 - y);
      std::complex<double> zn = 1.0, z = std::polar(1.0, az);
      double f = 0.0;
      for (const auto& cn : c) f += (cn * (zn *= z)).real();
      img.at<float>(y, x) = static_cast<float>(50.0 + 5.0 * f);
    }
  MapSpec spec;
  spec.projection = MapProjection::Plain;
  spec.km_per_px = 1.0;
  const RayMap map(img, spec, 0.0);
  CraterSpec crater{"flat", 0.0, 0.0, {600.0, 500.0}, 60.0};
  const CraterResult result = analyse_crater(map, crater, RingOptions{});
  for (const RingResult& r : result.rings) {
    ASSERT_EQ(r.status, "ok") << r.message;
    EXPECT_DOUBLE_EQ(r.rho_km, r.r_km);
    EXPECT_NEAR(*r.theta_rad, theta, 0.03 * theta) << "d/R = " << r.distance_rim;
  }
  ASSERT_EQ(result.azimuthal.status, "ok");
  EXPECT_NEAR(*result.azimuthal.theta_rad, theta, 0.03 * theta);
}

TEST(RaysSynthetic, AFeaturelessMapHasNoSignalAndNoNumbers) {
  const RayMap map(cv::Mat(512, 1024, CV_32F, cv::Scalar(7.0f)), globe(), kMoonKm);
  CraterSpec crater{"blank", 10.0, 20.0, {}, 50.0};
  const CraterResult result = analyse_crater(map, crater, RingOptions{});
  for (const RingResult& r : result.rings) {
    EXPECT_EQ(r.status, "no_signal");
    EXPECT_FALSE(r.theta_rad);
    EXPECT_FALSE(r.lambda_km);
  }
  EXPECT_EQ(result.azimuthal.status, "no_signal");
  Site site;
  site.name = "blank";
  site.body_radius_km = kMoonKm;
  RaysResult all{"blank", {result}};
  const std::string text = rays_to_json(all, site).dump();
  EXPECT_EQ(text.find("NaN"), std::string::npos);
  EXPECT_NE(text.find("\"theta_rad\":null"), std::string::npos);
}

TEST(RaysSynthetic, RingsLeavingAPartialMapAreOutside) {
  MapSpec spec;
  spec.lon_min_deg = 0.0;
  spec.lon_max_deg = 20.0;
  spec.lat_min_deg = -10.0;
  spec.lat_max_deg = 10.0;
  cv::Mat img(256, 256, CV_32F);
  cv::randu(img, 0.0, 1.0);
  const RayMap map(img, spec, kMoonKm);
  // 1.5 rim radii = 45 km = 1.5 deg fits inside; 5 rim radii = 150 km = 4.9 deg does not (the
  // crater is 3 deg from the western edge).
  CraterSpec crater{"edge", 3.0, 0.0, {}, 30.0};
  const CraterResult result = analyse_crater(map, crater, RingOptions{});
  EXPECT_NE(result.rings.front().status, "outside");
  EXPECT_EQ(result.rings.back().status, "outside");
  EXPECT_FALSE(result.rings.back().theta_rad);
}

// ---- SITE.toml ----------------------------------------------------------------------------------

const char* kGoodSite = R"(
body_radius_km = 1737.4
[map]
file = "maps/moon.jpg"
[rings]
from_rim = 2.0
to_rim = 4.0
step_rim = 1.0
[[craters]]
name = "Tycho"
lat = -43.31
lon = -11.36
rim_radius_km = 42.5
)";

TEST(RaysSite, ParsesWithDefaults) {
  const Site site = parse_site(kGoodSite, "/data/sites/tycho.toml");
  EXPECT_EQ(site.name, "tycho");
  EXPECT_EQ(site.map.file, std::filesystem::path("/data/sites/maps/moon.jpg"));
  EXPECT_EQ(site.map.projection, MapProjection::Equirectangular);
  EXPECT_EQ(site.map.lon_min_deg, -180.0);
  EXPECT_EQ(site.map.channel, MapChannel::Luminance);
  EXPECT_EQ(site.rings.distances_rim, (std::vector<double>{2.0, 3.0, 4.0}));
  EXPECT_EQ(site.rings.azimuths, 512);
  ASSERT_EQ(site.craters.size(), 1u);
  EXPECT_EQ(site.craters[0].lat_deg, -43.31);
}

void expect_input_error(const std::string& text, const std::string& key) {
  try {
    parse_site(text, "site.toml");
    ADD_FAILURE() << "no InputError for " << key;
  } catch (const InputError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("site.toml"), std::string::npos) << what;
    EXPECT_NE(what.find(key), std::string::npos) << what;
    EXPECT_EQ(what.find('\n'), std::string::npos) << what;
  }
}

std::string replace(std::string text, const std::string& from, const std::string& to) {
  const auto at = text.find(from);
  EXPECT_NE(at, std::string::npos) << from;
  return text.replace(at, from.size(), to);
}

TEST(RaysSite, BadInputNamesTheKey) {
  const std::string good = kGoodSite;
  expect_input_error(replace(good, "body_radius_km = 1737.4", ""), "body_radius_km");
  expect_input_error(replace(good, "body_radius_km = 1737.4", "body_radius_km = \"big\""),
                     "body_radius_km");
  expect_input_error(
      replace(good, "file = \"maps/moon.jpg\"", "file = \"m.jpg\"\nprojection = \"mercator\""),
      "projection");
  expect_input_error(replace(good, "rim_radius_km = 42.5", ""), "rim_radius_km");
  expect_input_error(replace(good, "rim_radius_km = 42.5", "rim_radius_km = -3"), "rim_radius_km");
  expect_input_error(replace(good, "lat = -43.31", "lat = -95"), "lat");
  expect_input_error(replace(good, "lon = -11.36", ""), "lon");
  expect_input_error(replace(good, "step_rim = 1.0", "step_rim = 1.0\nazimuths = 128"), "fit_band");
  expect_input_error(replace(good, "step_rim = 1.0", "step_rim = 1.0\nazimuths = 511"), "azimuths");
  expect_input_error(replace(good, "step_rim = 1.0", "step_rim = 1.0\nnoise_band = [9]"),
                     "noise_band");
  expect_input_error(replace(good, "[map]\nfile = \"maps/moon.jpg\"", ""), "[map]");
  expect_input_error(
      replace(good, "file = \"maps/moon.jpg\"", "file = \"m.jpg\"\nchannel = \"alpha\""),
      "channel");
  expect_input_error(replace(good, "rim_radius_km = 42.5", "rim_radius_km = 900"), "rim_radius_km");
  expect_input_error("body_radius_km = 1.0\n[map]\nfile = \"a.png\"\n", "[[craters]]");
  expect_input_error("body_radius_km = = 1\n", "site.toml:1");
}

TEST(RaysSite, AMissingMapFileIsAnInputError) {
  const Site site = parse_site(kGoodSite, "/nonexistent/site.toml");
  EXPECT_THROW(RayMap::load(site.map, site.body_radius_km, site.config_path), InputError);
}

// ---- the shipped real sites ---------------------------------------------------------------------

TEST(RaysReal, ShippedSitesGiveFiniteResultsAndAStatusPerRing) {
  const std::set<std::string> statuses = {"ok", "no_signal", "unresolved", "no_fit", "outside"};
  for (const char* name : {"moon_lroc", "mercury_mdis_debussy", "mercury_sss_debussy"}) {
    const Site site = load_site(std::filesystem::path(EJECTA_SOURCE_DIR) / "sites" /
                                (std::string(name) + ".toml"));
    const RayMap map = RayMap::load(site.map, site.body_radius_km, site.config_path);
    const RaysResult result = analyse_site(site, map);
    ASSERT_EQ(result.craters.size(), site.craters.size());
    for (const CraterResult& c : result.craters) {
      ASSERT_EQ(c.rings.size(), site.rings.distances_rim.size());
      int ok = 0;
      for (const RingResult& r : c.rings) {
        EXPECT_TRUE(statuses.count(r.status)) << r.status;
        EXPECT_NE(r.status, "outside");  // each crop holds every ring of its site
        EXPECT_TRUE(std::isfinite(r.mean) && r.stddev > 0.0);
        if (r.status == "ok") {
          ++ok;
          EXPECT_TRUE(std::isfinite(*r.theta_rad) && *r.theta_rad > 0.0 &&
                      *r.theta_rad < 2.0 * kPi);
          EXPECT_TRUE(std::isfinite(*r.theta_err_rad) && *r.theta_err_rad >= 0.0);
        } else {
          EXPECT_FALSE(r.theta_rad);
        }
      }
      EXPECT_GT(ok, 0) << name << " " << c.crater.name << ": no ring fitted";
      EXPECT_TRUE(statuses.count(c.azimuthal.status));
      if (c.azimuthal.theta_rad) {
        EXPECT_TRUE(std::isfinite(*c.azimuthal.theta_rad));
      }
      std::printf("[ %s %s ] 2-D theta_c = %s (%s)\n", name, c.crater.name.c_str(),
                  c.azimuthal.theta_rad ? std::to_string(*c.azimuthal.theta_rad).c_str() : "null",
                  c.azimuthal.status.c_str());
    }
    const std::string text = rays_to_json(result, site).dump();
    EXPECT_EQ(text.find("NaN"), std::string::npos);
    EXPECT_EQ(text.find("Infinity"), std::string::npos);
  }
}

}  // namespace
