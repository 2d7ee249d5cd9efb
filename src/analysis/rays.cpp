// Rays: rings on the sphere around real craters, their spectra and theta_c (see rays.hpp).
#include "ejecta/analysis/rays.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numeric>
#include <sstream>

#include <opencv2/imgproc.hpp>

#include <nlohmann/json.hpp>

#include "ejecta/analysis/enum_names.hpp"
#include "ejecta/core/atomic_file.hpp"
#include "ejecta/core/config.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/core/json_values.hpp"
#include "ejecta/core/stats.hpp"
#include "ejecta/core/text.hpp"
#include "ejecta/stages/frames.hpp"
#include "ejecta/stages/geometry.hpp"
#include "ejecta/stages/png_file.hpp"

namespace ejecta {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;
constexpr int kPad = 4;  // padding for the cubic / Lanczos kernels (3 taps each side at most)

// ---------------------------------------------------------------------------------------------
// Numbers and figures.

struct MeanStd {
  double mean = 0.0, stddev = 0.0, variance = 0.0;
};

MeanStd mean_std(const std::vector<double>& v) {
  MeanStd m;
  if (v.empty()) return m;
  m.mean = std::accumulate(v.begin(), v.end(), 0.0) / v.size();
  double ss = 0.0;
  for (double x : v) ss += (x - m.mean) * (x - m.mean);
  m.variance = ss / v.size();
  m.stddev = std::sqrt(m.variance);
  return m;
}

// 8-bit stretch of the finite values between their 1st and 99th percentiles; NaN -> 0.
cv::Mat stretch_to_8u(const cv::Mat& f32) {
  std::vector<float> values;
  values.reserve(f32.total());
  for (int y = 0; y < f32.rows; ++y)
    for (int x = 0; x < f32.cols; ++x)
      if (std::isfinite(f32.at<float>(y, x))) values.push_back(f32.at<float>(y, x));
  double lo = 0.0, hi = 1.0;
  if (!values.empty()) {
    auto at = [&](double q) {
      std::size_t i = static_cast<std::size_t>(q * (values.size() - 1));
      std::nth_element(values.begin(), values.begin() + i, values.end());
      return static_cast<double>(values[i]);
    };
    lo = at(0.01);
    hi = at(0.99);
    if (!(hi > lo)) hi = lo + 1.0;
  }
  cv::Mat out(f32.size(), CV_8U);
  for (int y = 0; y < f32.rows; ++y)
    for (int x = 0; x < f32.cols; ++x) {
      const float v = f32.at<float>(y, x);
      out.at<uint8_t>(y, x) =
          std::isfinite(v) ? cv::saturate_cast<uint8_t>(255.0 * (v - lo) / (hi - lo)) : 0;
    }
  return out;
}

std::string png_bytes(const cv::Mat& image) {
  const std::vector<uint8_t> bytes = encode_png(image);
  return std::string(bytes.begin(), bytes.end());
}

nlohmann::json opt_json(const std::optional<double>& v) {
  return finite_or_null(v);
}

}  // namespace

std::string crater_file_stem(const std::string& name) {
  std::string s;
  for (char c : name)
    s += (std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '_') ? c : '_';
  return s.empty() ? "crater" : s;
}

// -----------------------------------------------------------------------------------------------
// Sphere geometry.

LonLat destination(LonLat from, double azimuth, double delta) {
  const double sl = std::sin(from.lat), cl = std::cos(from.lat);
  const double sd = std::sin(delta), cd = std::cos(delta);
  const double s = std::clamp(sl * cd + cl * sd * std::cos(azimuth), -1.0, 1.0);
  const double lat = std::asin(s);
  // atan2 is well defined everywhere except at a pole start (cl = 0), where every azimuth is
  // "south" (north pole) and longitude is the azimuth's reading: keep atan2's answer.
  const double lon = from.lon + std::atan2(std::sin(azimuth) * sd * cl, cd - sl * s);
  return {lon, lat};
}

double angular_distance(LonLat a, LonLat b) {
  const double dlat = std::sin(0.5 * (b.lat - a.lat));
  const double dlon = std::sin(0.5 * (b.lon - a.lon));
  const double h =
      std::clamp(dlat * dlat + std::cos(a.lat) * std::cos(b.lat) * dlon * dlon, 0.0, 1.0);
  return 2.0 * std::atan2(std::sqrt(h), std::sqrt(1.0 - h));
}

double initial_azimuth(LonLat a, LonLat b) {
  const double dlon = b.lon - a.lon;
  return std::atan2(
      std::sin(dlon) * std::cos(b.lat),
      std::cos(a.lat) * std::sin(b.lat) - std::sin(a.lat) * std::cos(b.lat) * std::cos(dlon));
}

// -----------------------------------------------------------------------------------------------
// The map.

RayMap::RayMap(const cv::Mat& grey, const MapSpec& spec, double body_radius_km)
    : spec_(spec), radius_km_(body_radius_km), width_(grey.cols), height_(grey.rows) {
  if (grey.empty() || grey.channels() != 1)
    throw std::invalid_argument("RayMap: expected a non-empty single-channel image");
  cv::Mat f;
  if (grey.type() == CV_32F) {
    f = grey;
  } else {
    grey.convertTo(f, CV_32F);
  }
  const bool equi = spec.projection == MapProjection::Equirectangular;
  wrap_lon_ = equi && std::abs(spec.lon_max_deg - spec.lon_min_deg - 360.0) < 1e-9;
  wrap_poles_ =
      wrap_lon_ && spec.lat_min_deg <= -90.0 && spec.lat_max_deg >= 90.0 && width_ % 2 == 0;
  // One padded copy: columns beyond the edges wrap (or replicate); rows beyond a pole are the rows
  // at the same latitude on the opposite meridian, column + W/2 (or replicate).
  const int W = width_, H = height_;
  padded_.create(H + 2 * kPad, W + 2 * kPad, CV_32F);
  auto column = [&](int c) { return wrap_lon_ ? ((c % W) + W) % W : std::clamp(c, 0, W - 1); };
  for (int i = 0; i < padded_.rows; ++i) {
    int row = i - kPad, shift = 0;
    if (row < 0 || row >= H) {
      if (wrap_poles_) {
        row = row < 0 ? -1 - row : 2 * H - 1 - row;
        shift = W / 2;
      }
      row = std::clamp(row, 0, H - 1);
    }
    const float* src = f.ptr<float>(row);
    float* dst = padded_.ptr<float>(i);
    for (int j = 0; j < padded_.cols; ++j) dst[j] = src[column(j - kPad + shift)];
  }
}

RayMap RayMap::load(const MapSpec& spec, double body_radius_km,
                    const std::filesystem::path& origin) {
  const std::string where =
      (origin.empty() ? std::string() : origin.string() + ": ") + "[map] file: ";
  std::error_code ec;
  if (!std::filesystem::is_regular_file(spec.file, ec))
    throw InputError(where + "no such file " + spec.file.string());
  cv::Mat image;
  try {
    image = read_image(spec.file);
  } catch (const InputError& e) {
    throw InputError(where + e.what());
  }
  if (image.depth() != CV_8U && image.depth() != CV_16U && image.depth() != CV_32F)
    throw InputError(where + spec.file.string() + ": unsupported pixel depth (8, 16 bit or float)");
  // Split at the stored depth (a 4k colour map is 25 MB as 8 bit, 100 MB as float), then combine
  // in float so luminance keeps its fractional levels.
  cv::Mat grey;
  if (image.channels() == 1) {
    image.convertTo(grey, CV_32F);
  } else if (image.channels() == 3 || image.channels() == 4) {
    std::vector<cv::Mat> bgr;
    cv::split(image, bgr);  // OpenCV's order: B, G, R (, A)
    auto channel = [&](int i) {
      cv::Mat c;
      bgr[i].convertTo(c, CV_32F);
      return c;
    };
    switch (spec.channel) {
      case MapChannel::Red:
        grey = channel(2);
        break;
      case MapChannel::Green:
        grey = channel(1);
        break;
      case MapChannel::Blue:
        grey = channel(0);
        break;
      default:
        grey = channel(2) * 0.299;
        cv::scaleAdd(channel(1), 0.587, grey, grey);
        cv::scaleAdd(channel(0), 0.114, grey, grey);
        break;
    }
  } else {
    throw InputError(where + spec.file.string() + ": unsupported number of channels (" +
                     std::to_string(image.channels()) + ")");
  }
  return RayMap(grey, spec, body_radius_km);
}

double RayMap::pixel_km() const {
  if (spec_.projection == MapProjection::Plain) return spec_.km_per_px;
  const double ns = radius_km_ * (spec_.lat_max_deg - spec_.lat_min_deg) * kDeg / height_;
  const double ew = radius_km_ * (spec_.lon_max_deg - spec_.lon_min_deg) * kDeg / width_;
  return std::max(ns, ew);
}

cv::Mat RayMap::image() const {
  return padded_(cv::Rect(kPad, kPad, width_, height_));
}

cv::Point2d RayMap::to_pixel(LonLat p) const {
  const double lon = p.lon / kDeg, lat = p.lat / kDeg;
  return {(lon - spec_.lon_min_deg) / (spec_.lon_max_deg - spec_.lon_min_deg) * width_ - 0.5,
          (spec_.lat_max_deg - lat) / (spec_.lat_max_deg - spec_.lat_min_deg) * height_ - 0.5};
}

bool RayMap::contains(cv::Point2d px) const {
  const bool x_ok = wrap_lon_ || (px.x >= -0.5 && px.x <= width_ - 0.5);
  const bool y_ok = px.y >= -0.5 && px.y <= height_ - 0.5;
  return x_ok && y_ok && std::isfinite(px.x) && std::isfinite(px.y);
}

double RayMap::sample(cv::Point2d px, Interpolation method) const {
  double x = px.x;
  if (wrap_lon_) x -= width_ * std::floor((x + 0.5) / width_);
  return sample_image(padded_, {x + kPad, px.y + kPad}, method);
}

std::vector<cv::Point2d> ring_pixels(const RayMap& map, const CraterSpec& crater,
                                     double distance_km, int azimuths) {
  // A plain map is a view from above: the ring is the image circle (geometry.hpp), north up.
  if (map.spec().projection == MapProjection::Plain)
    return circle_samples(crater.center_px, distance_km / map.spec().km_per_px, azimuths);
  std::vector<cv::Point2d> px(azimuths);
  const LonLat centre{crater.lon_deg * kDeg, crater.lat_deg * kDeg};
  const double delta = distance_km / map.body_radius_km();
  for (int j = 0; j < azimuths; ++j)
    px[j] = map.to_pixel(destination(centre, 2.0 * kPi * j / azimuths, delta));
  return px;
}

double ring_radius_km(const RayMap& map, double distance_km) {
  if (map.spec().projection == MapProjection::Plain) return distance_km;
  const double R = map.body_radius_km();
  return R * std::sin(distance_km / R);
}

// -----------------------------------------------------------------------------------------------
// Spectra and fits: the curtain pipeline's stages.

SpectrumFitResult fit_spectrum(const NoiseSubtracted& spectrum, Band fit_band,
                               const GaussianFitOptions& options, const ResolvedRange& range,
                               StatusLadder& ladder) {
  SpectrumFitResult out;
  auto finish = [&] {
    out.status = ladder.status();
    out.message = ladder.message();
    return out;
  };
  if (!ladder.significant(fit_band_significant(spectrum, fit_band),
                          "the fit band's power is not significant above the noise band"))
    return finish();
  const BandData band = band_data(spectrum.k, spectrum.power, fit_band);
  out.fit = fit_gaussian(band.k, band.power, options);
  if (!ladder.fit(out.fit)) return finish();
  out.B = out.fit.B;
  out.B_err = out.fit.sigma_B;
  out.A = out.fit.A;
  const double k_lo = band.k.empty() ? 0.0 : band.k.front();
  if (!ladder.resolved(out.fit.lambda, range, k_lo)) return finish();
  out.lambda = out.fit.lambda;
  out.lambda_err = out.fit.sigma_lambda;
  return finish();
}

CraterResult analyse_crater(const RayMap& map, const CraterSpec& crater,
                            const RingOptions& options) {
  CraterResult result;
  result.crater = crater;
  const int N = options.azimuths;
  SpectrumAverager angular;  // all rings, period 2 pi: k in cycles per radian
  std::vector<double> angular_resolution;

  for (double dr : options.distances_rim) {
    RingResult ring;
    ring.distance_rim = dr;
    ring.distance_km = dr * crater.rim_radius_km;
    ring.r_km = ring.distance_km;
    ring.rho_km = ring_radius_km(map, ring.distance_km);
    ring.circumference_km = 2.0 * kPi * ring.rho_km;
    ring.ds_km = ring.circumference_km / N;
    ring.map_pixel_km = map.pixel_km();
    const std::vector<cv::Point2d> px = ring_pixels(map, crater, ring.distance_km, N);
    StatusLadder ladder(options.status);
    if (!ladder.data(
            std::all_of(px.begin(), px.end(), [&](cv::Point2d p) { return map.contains(p); }),
            "outside", "the ring leaves the map")) {
      ring.status = ladder.status();
      ring.message = ladder.message();
      result.rings.push_back(std::move(ring));
      continue;
    }
    ring.samples.resize(N);
    for (int j = 0; j < N; ++j) ring.samples[j] = map.sample(px[j], options.sampling);
    const MeanStd ms = mean_std(ring.samples);
    ring.mean = ms.mean;
    ring.stddev = ms.stddev;

    const std::vector<double> power = power_spectrum(ring.samples, options.spectrum);
    angular.add(power, 2.0 * kPi);
    // Resolution: the ring's sample spacing or the map's pixel, whichever is coarser.
    const double resolution_km = std::max(ring.ds_km, map.pixel_km());
    angular_resolution.push_back(resolution_km / ring.rho_km);

    if (!ladder.varies(ms.variance > 1e-12 * ms.mean * ms.mean && ms.variance != 0.0,
                       "no variation along the ring")) {
      ring.status = ladder.status();
      ring.message = ladder.message();
      result.rings.push_back(std::move(ring));
      continue;
    }
    SpectrumAverager one;
    one.add(power, ring.circumference_km);
    const NoiseSubtracted spectrum =
        subtract_noise(one.mean_power(), one.mean_period(), options.noise_band);
    const SpectrumFitResult fit =
        fit_spectrum(spectrum, options.fit_band, options.fit,
                     {.min = 2.0 * resolution_km,
                      .max = ring.circumference_km,
                      .unit = " km",
                      .min_name = "two samples or map pixels, whichever is coarser",
                      .max_name = "the ring"},
                     ladder);
    ring.status = fit.status;
    ring.message = fit.message;
    ring.B_km2 = fit.B;
    ring.B_err_km2 = fit.B_err;
    if (fit.lambda && ring.r_km > 0.0) {
      ring.lambda_km = fit.lambda;
      ring.lambda_err_km = fit.lambda_err;
      ring.theta_rad = *fit.lambda / ring.r_km;
      ring.theta_err_rad = *fit.lambda_err / ring.r_km;
    }
    result.rings.push_back(std::move(ring));
  }

  AzimuthalResult& az = result.azimuthal;
  az.rings_used = angular.count();
  StatusLadder ladder(options.status);
  if (!ladder.data(!angular.empty(), "outside", "no ring lies inside the map")) {
    az.status = ladder.status();
    az.message = ladder.message();
  } else {
    az.spectrum = subtract_noise(angular.mean_power(), angular.mean_period(), options.noise_band);
    const SpectrumFitResult fit =
        fit_spectrum(az.spectrum, options.fit_band, options.fit,
                     {.min = 2.0 * median(angular_resolution),
                      .max = 2.0 * kPi,
                      .quantity = "theta_c",
                      .unit = " rad",
                      .min_name = "two samples or map pixels, whichever is coarser",
                      .max_name = "the circle"},
                     ladder);
    az.status = fit.status;
    az.message = fit.message;
    az.B_rad2 = fit.B;
    az.B_err_rad2 = fit.B_err;
    az.theta_rad = fit.lambda;
    az.theta_err_rad = fit.lambda_err;
    az.A = fit.A;
  }

  // The unwrap: azimuth x distance.
  const double d_out = options.distances_rim.back() * crater.rim_radius_km;
  const double d_in =
      std::min(options.unwrap_inner_rim, options.distances_rim.front()) * crater.rim_radius_km;
  const int rows = std::max(2, options.unwrap_rows);
  result.unwrap = cv::Mat(rows, N, CV_32F);
  for (int i = 0; i < rows; ++i) {
    const double d = d_in + (d_out - d_in) * i / (rows - 1);
    result.unwrap_distances_km.push_back(d);
    const std::vector<cv::Point2d> px = ring_pixels(map, crater, d, N);
    for (int j = 0; j < N; ++j)
      result.unwrap.at<float>(i, j) = map.contains(px[j])
                                          ? static_cast<float>(map.sample(px[j], options.sampling))
                                          : std::numeric_limits<float>::quiet_NaN();
  }
  return result;
}

RaysResult analyse_site(const Site& site, const RayMap& map) {
  RaysResult result;
  result.site = site.name;
  for (const CraterSpec& crater : site.craters)
    result.craters.push_back(analyse_crater(map, crater, site.rings));
  return result;
}

// -----------------------------------------------------------------------------------------------
// Output.

nlohmann::json rays_to_json(const RaysResult& result, const Site& site) {
  using nlohmann::json;
  json out;
  out["site"] = result.site;
  const MapSpec& m = site.map;
  json map;
  map["file"] = m.file.string();
  map["projection"] = to_string(m.projection);
  map["channel"] = to_string(m.channel);
  if (m.projection == MapProjection::Equirectangular) {
    map["lon_min"] = m.lon_min_deg;
    map["lon_max"] = m.lon_max_deg;
    map["lat_min"] = m.lat_min_deg;
    map["lat_max"] = m.lat_max_deg;
  } else {
    map["km_per_px"] = m.km_per_px;
  }
  out["map"] = map;
  out["body_radius_km"] = site.body_radius_km > 0.0 ? json(site.body_radius_km) : json(nullptr);
  const RingOptions& o = site.rings;
  out["rings"] = {{"azimuths", o.azimuths},
                  {"distances_rim", o.distances_rim},
                  {"fit_band", {o.fit_band.lo, o.fit_band.hi}},
                  {"noise_band", {o.noise_band.lo, o.noise_band.hi}}};
  out["craters"] = json::array();
  for (const CraterResult& c : result.craters) {
    json jc;
    jc["name"] = c.crater.name;
    if (m.projection == MapProjection::Equirectangular) {
      jc["lon_deg"] = c.crater.lon_deg;
      jc["lat_deg"] = c.crater.lat_deg;
    } else {
      jc["center_px"] = {c.crater.center_px.x, c.crater.center_px.y};
    }
    jc["rim_radius_km"] = c.crater.rim_radius_km;
    jc["rings"] = json::array();
    for (const RingResult& r : c.rings) {
      json jr;
      jr["distance_km"] = finite_or_null(r.distance_km);
      jr["distance_rim"] = finite_or_null(r.distance_rim);
      jr["r_km"] = finite_or_null(r.r_km);
      jr["rho_km"] = finite_or_null(r.rho_km);
      jr["circumference_km"] = finite_or_null(r.circumference_km);
      jr["ds_km"] = finite_or_null(r.ds_km);
      jr["lambda_km"] = opt_json(r.lambda_km);
      jr["lambda_err_km"] = opt_json(r.lambda_err_km);
      jr["lambda_px"] = r.lambda_km && r.map_pixel_km > 0.0
                            ? finite_or_null(*r.lambda_km / r.map_pixel_km)
                            : json(nullptr);
      jr["theta_rad"] = opt_json(r.theta_rad);
      jr["theta_err_rad"] = opt_json(r.theta_err_rad);
      jr["B_km2"] = opt_json(r.B_km2);
      jr["B_err_km2"] = opt_json(r.B_err_km2);
      jr["mean"] = r.samples.empty() ? json(nullptr) : finite_or_null(r.mean);
      jr["stddev"] = r.samples.empty() ? json(nullptr) : finite_or_null(r.stddev);
      jr["status"] = r.status;
      if (r.status != "ok") jr["message"] = r.message;
      jc["rings"].push_back(jr);
    }
    const AzimuthalResult& a = c.azimuthal;
    json ja;
    ja["rings_used"] = a.rings_used;
    ja["theta_rad"] = opt_json(a.theta_rad);
    ja["theta_err_rad"] = opt_json(a.theta_err_rad);
    ja["B_rad2"] = opt_json(a.B_rad2);
    ja["B_err_rad2"] = opt_json(a.B_err_rad2);
    ja["status"] = a.status;
    if (a.status != "ok") ja["message"] = a.message;
    ja["noise_level"] = finite_or_null(a.spectrum.noise_level);
    json k = json::array(), p = json::array();
    for (double v : a.spectrum.k) k.push_back(finite_or_null(v));
    for (double v : a.spectrum.power) p.push_back(finite_or_null(v));
    ja["k_per_rad"] = k;
    ja["power"] = p;
    jc["azimuthal"] = ja;
    const std::string stem = crater_file_stem(c.crater.name);
    jc["figures"] = {{"unwrap", stem + "_unwrap.png"},
                     {"map", stem + "_map.png"},
                     {"spectrum", stem + "_spectrum.png"}};
    out["craters"].push_back(jc);
  }
  return out;
}

std::string rays_to_csv(const RaysResult& result) {
  std::ostringstream s;
  s << "crater,kind,distance_rim,distance_km,r_km,rho_km,ds_km,lambda_km,lambda_err_km,theta_rad,"
       "theta_err_rad,status\n";
  for (const CraterResult& c : result.craters) {
    for (const RingResult& r : c.rings)
      s << csv_field(c.crater.name) << ",ring," << format_number(r.distance_rim) << ","
        << format_number(r.distance_km) << "," << format_number(r.r_km) << ","
        << format_number(r.rho_km) << "," << format_number(r.ds_km) << ","
        << csv_number(r.lambda_km) << "," << csv_number(r.lambda_err_km) << ","
        << csv_number(r.theta_rad) << "," << csv_number(r.theta_err_rad) << "," << r.status << "\n";
    const AzimuthalResult& a = c.azimuthal;
    s << csv_field(c.crater.name) << ",azimuthal,,,,,,,," << csv_number(a.theta_rad) << ","
      << csv_number(a.theta_err_rad) << "," << a.status << "\n";
  }
  return s.str();
}

std::string rays_table(const RaysResult& result) {
  std::ostringstream s;
  char line[256];
  for (const CraterResult& c : result.craters) {
    s << c.crater.name << " (rim radius " << format_number(c.crater.rim_radius_km) << " km)\n";
    std::snprintf(line, sizeof line, "  %6s %9s %10s %8s %10s %10s  %s\n", "d/R", "r_km",
                  "lambda_km", "(px)", "theta_rad", "+-", "status");
    s << line;
    for (const RingResult& r : c.rings) {
      auto f = [](const std::optional<double>& v) {
        char b[32];
        if (v)
          std::snprintf(b, sizeof b, "%.4f", *v);
        else
          std::snprintf(b, sizeof b, "-");
        return std::string(b);
      };
      std::string px = "-";
      if (r.lambda_km && r.map_pixel_km > 0.0) {
        char b[32];
        std::snprintf(b, sizeof b, "%.1f", *r.lambda_km / r.map_pixel_km);
        px = b;
      }
      std::snprintf(line, sizeof line, "  %6.2f %9.1f %10s %8s %10s %10s  %s\n", r.distance_rim,
                    r.r_km, f(r.lambda_km).c_str(), px.c_str(), f(r.theta_rad).c_str(),
                    f(r.theta_err_rad).c_str(), r.status.c_str());
      s << line;
    }
    const AzimuthalResult& a = c.azimuthal;
    if (a.theta_rad) {
      std::snprintf(line, sizeof line, "  azimuthal (2-D, %d rings): theta_c = %.4f +- %.4f rad\n",
                    a.rings_used, *a.theta_rad, a.theta_err_rad.value_or(0.0));
    } else {
      std::snprintf(line, sizeof line, "  azimuthal (2-D, %d rings): %s (%s)\n", a.rings_used,
                    a.status.c_str(), a.message.c_str());
    }
    s << line;
  }
  return s.str();
}

cv::Mat unwrap_figure(const CraterResult& crater) {
  return crater.unwrap.empty() ? cv::Mat() : stretch_to_8u(crater.unwrap);
}

cv::Mat spectrum_figure(const CraterResult& crater, const RingOptions& options) {
  const NoiseSubtracted& s = crater.azimuthal.spectrum;
  if (s.k.size() < 2 || s.power.size() != s.k.size()) return cv::Mat();
  const int W = 720, H = 420, left = 70, right = 20, top = 40, bottom = 50;
  cv::Mat fig(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
  const int n_hi = std::min<int>(static_cast<int>(s.k.size()) - 1,
                                 std::max(options.fit_band.hi * 3 / 2, options.fit_band.hi + 1));
  const double k_max = s.k[n_hi];
  double p_max = 0.0;
  for (int n = options.fit_band.lo; n <= std::min(options.fit_band.hi, n_hi); ++n)
    p_max = std::max(p_max, s.power[n]);
  if (crater.azimuthal.A) p_max = std::max(p_max, *crater.azimuthal.A);
  if (!(p_max > 0.0) || !(k_max > 0.0)) return cv::Mat();
  const double p_min = -0.1 * p_max;
  auto X = [&](double k) { return left + (W - left - right) * k / k_max; };
  auto Y = [&](double p) {
    return top + (H - top - bottom) *
                     (1.0 - (std::clamp(p, p_min, 1.1 * p_max) - p_min) / (1.1 * p_max - p_min));
  };
  const cv::Scalar black(0, 0, 0), grey(170, 170, 170), red(0, 0, 220);
  cv::rectangle(fig, cv::Point(left, top), cv::Point(W - right, H - bottom), black, 1);
  cv::line(fig, cv::Point(left, static_cast<int>(Y(0.0))),
           cv::Point(W - right, static_cast<int>(Y(0.0))), grey, 1);
  for (int n = 1; n <= n_hi; ++n) {
    const bool in_band = n >= options.fit_band.lo && n <= options.fit_band.hi;
    cv::circle(fig, cv::Point(static_cast<int>(X(s.k[n])), static_cast<int>(Y(s.power[n]))),
               in_band ? 3 : 2, in_band ? black : grey, cv::FILLED, cv::LINE_AA);
  }
  const AzimuthalResult& a = crater.azimuthal;
  if (a.A && a.B_rad2) {
    std::vector<cv::Point> curve;
    for (int i = 0; i <= 300; ++i) {
      const double k = k_max * i / 300.0;
      curve.emplace_back(static_cast<int>(X(k)),
                         static_cast<int>(Y(*a.A * std::exp(-*a.B_rad2 * k * k))));
    }
    cv::polylines(fig, std::vector<std::vector<cv::Point>>{curve}, false, red, 2, cv::LINE_AA);
  }
  char text[200];
  if (a.theta_rad)
    std::snprintf(text, sizeof text, "%s: theta_c = %.3f +- %.3f rad (2-D, %d rings)",
                  crater.crater.name.c_str(), *a.theta_rad, a.theta_err_rad.value_or(0.0),
                  a.rings_used);
  else
    std::snprintf(text, sizeof text, "%s: %s (2-D, %d rings)", crater.crater.name.c_str(),
                  a.status.c_str(), a.rings_used);
  cv::putText(fig, text, cv::Point(left, 26), cv::FONT_HERSHEY_SIMPLEX, 0.55, black, 1,
              cv::LINE_AA);
  std::snprintf(text, sizeof text,
                "k (cycles per radian of azimuth), 0 .. %.1f; fit band n = %d .. %d", k_max,
                options.fit_band.lo, options.fit_band.hi);
  cv::putText(fig, text, cv::Point(left, H - 18), cv::FONT_HERSHEY_SIMPLEX, 0.5, black, 1,
              cv::LINE_AA);
  cv::putText(fig, "P - noise", cv::Point(6, top + 14), cv::FONT_HERSHEY_SIMPLEX, 0.45, black, 1,
              cv::LINE_AA);
  return fig;
}

cv::Mat crop_figure(const RayMap& map, const CraterResult& crater, const RingOptions& options,
                    int size_px) {
  // The rings' pixel curves (continuous across the seam), and the rim.
  std::vector<std::vector<cv::Point2d>> curves;
  for (const RingResult& r : crater.rings)
    curves.push_back(ring_pixels(map, crater.crater, r.distance_km, options.azimuths));
  curves.push_back(ring_pixels(map, crater.crater, crater.crater.rim_radius_km, options.azimuths));
  double x0 = 1e300, x1 = -1e300, y0 = 1e300, y1 = -1e300;
  for (const auto& curve : curves)
    for (const cv::Point2d& p : curve) {
      x0 = std::min(x0, p.x), x1 = std::max(x1, p.x), y0 = std::min(y0, p.y),
      y1 = std::max(y1, p.y);
    }
  const double margin = 0.08 * std::max(x1 - x0, y1 - y0) + 3.0;
  int ix0 = static_cast<int>(std::floor(x0 - margin)),
      ix1 = static_cast<int>(std::ceil(x1 + margin));
  int iy0 = static_cast<int>(std::floor(y0 - margin)),
      iy1 = static_cast<int>(std::ceil(y1 + margin));
  iy0 = std::max(iy0, 0), iy1 = std::min(iy1, map.height() - 1);
  if (!map.wraps_longitude()) ix0 = std::max(ix0, 0), ix1 = std::min(ix1, map.width() - 1);
  if (ix1 - ix0 + 1 > map.width()) ix1 = ix0 + map.width() - 1;
  if (ix1 < ix0 || iy1 < iy0) return cv::Mat();
  cv::Mat crop(iy1 - iy0 + 1, ix1 - ix0 + 1, CV_32F);
  for (int y = iy0; y <= iy1; ++y)
    for (int x = ix0; x <= ix1; ++x)
      crop.at<float>(y - iy0, x - ix0) =
          static_cast<float>(map.sample({double(x), double(y)}, Interpolation::Nearest));
  const int scale = std::max(1, size_px / std::max(crop.cols, crop.rows));
  cv::Mat grey8 = stretch_to_8u(crop), big, bgr;
  cv::resize(grey8, big, cv::Size(), scale, scale, cv::INTER_NEAREST);
  cv::cvtColor(big, bgr, cv::COLOR_GRAY2BGR);
  constexpr int kShift = 4;
  auto to_figure = [&](cv::Point2d p) {
    return cv::Point(
        static_cast<int>(std::lround(((p.x - ix0 + 0.5) * scale - 0.5) * (1 << kShift))),
        static_cast<int>(std::lround(((p.y - iy0 + 0.5) * scale - 0.5) * (1 << kShift))));
  };
  for (std::size_t i = 0; i < curves.size(); ++i) {
    std::vector<cv::Point> pts;
    for (const cv::Point2d& p : curves[i]) pts.push_back(to_figure(p));
    const bool rim = i + 1 == curves.size();
    const bool ok = !rim && crater.rings[i].status == "ok";
    const cv::Scalar colour = rim  ? cv::Scalar(0, 0, 255)
                              : ok ? cv::Scalar(0, 220, 255)
                                   : cv::Scalar(160, 160, 160);
    cv::polylines(bgr, std::vector<std::vector<cv::Point>>{pts}, true, colour, 1, cv::LINE_AA,
                  kShift);
  }
  return bgr;
}

void write_rays(const RaysResult& result, const Site& site, const RayMap& map,
                const std::filesystem::path& dir) {
  std::filesystem::create_directories(dir);
  for (const CraterResult& c : result.craters) {
    const std::string stem = crater_file_stem(c.crater.name);
    const cv::Mat unwrap = unwrap_figure(c);
    if (!unwrap.empty()) write_file_atomic(dir / (stem + "_unwrap.png"), png_bytes(unwrap));
    const cv::Mat crop = crop_figure(map, c, site.rings);
    if (!crop.empty()) write_file_atomic(dir / (stem + "_map.png"), png_bytes(crop));
    const cv::Mat spectrum = spectrum_figure(c, site.rings);
    if (!spectrum.empty()) write_file_atomic(dir / (stem + "_spectrum.png"), png_bytes(spectrum));
  }
  write_file_atomic(dir / "results.csv", rays_to_csv(result));
  write_file_atomic(dir / "results.json", rays_to_json(result, site).dump(2) + "\n");
}

}  // namespace ejecta
