// Rays — the curtain measurement on real craters, in two dimensions.
//
// A ray system seen from orbit is the curtain's pattern frozen on the ground: bright streaks
// leaving the crater at fixed azimuths. For each crater we sample rings on the sphere at
// great-circle distances d from the centre, N azimuths evenly spaced (so the samples are evenly
// spaced in arc length along the ring), and run the curtain pipeline's spectrum and fit stages
// (spectrum.hpp, fit.hpp) on each ring:
//
//   ring radius     rho = R sin(d / R)          (R the body's radius; the small circle's radius)
//   circumference   L = 2 pi rho, ds = L / N,   k_n = n / L (cycles per km), n = 0 .. N/2
//   fit             P(k) = A exp(-B k^2),        lambda_c = sqrt(B) (km)
//   angle           theta_c = lambda_c / r,      r = d (the distance along the surface)
//
// The two-dimensional estimator. A ray pattern of constant angular width is a function of
// azimuth alone, f(az); on a ring it has the SAME harmonic index n at every distance, whereas its
// wavenumber in km, n / (2 pi rho), shrinks as the ring grows. So the ring spectra are averaged
// index by index (same n) with the period taken as 2 pi radians of azimuth: k_n = n / (2 pi) in
// cycles per radian, and the fit's B is in rad^2. Since lambda_km = 2 pi rho sqrt(B_n) for a
// Gaussian in n (P ~ exp(-B_n n^2)) and k_rad = n / 2 pi, theta_2d = sqrt(B_rad) = lambda_km / rho
// exactly, one value for all rings. It equals the ring estimator lambda_c / r up to the sphere's
// factor rho / r = sin(delta) / delta, delta = d / R (0.998 at 200 km on the Moon). Ring spectra
// are averaged as they are (not normalised per ring): every ring of a constant-angle pattern has
// the same shape in n, so the average keeps it, and rings with more ray contrast weigh more, which
// keeps featureless far rings from diluting the estimate with their noise. Its "unresolved" floor
// is 2 x the median over rings of max(ds, map pixel) / rho, its ceiling 2 pi.
//
// Projection. Equirectangular maps: col = (lon - lon_min) / (lon_max - lon_min) W - 0.5,
// row = (lat_max - lat) / (lat_max - lat_min) H - 0.5 (pixel centres at integers, OpenCV's
// convention); sampling in (lon, lat) makes the 1/cos(lat) east-west stretch automatic. A map that
// spans 360 degrees wraps in longitude (the image is padded with wrapped columns, so cubic sampling
// is seamless across the edge); one that also spans -90..90 is padded across the poles (the row
// beyond a pole is the row at the same latitude on the opposite meridian). Plain maps are a
// top-down image with a km/px scale and the crater centre in pixels, north up, treated as flat
// (rho = d).
//
// Statuses per ring (the one ladder of window_status.hpp, as the curtain pipeline's windows):
// "ok"; "no_signal" (no variation on the ring, or the fit band is not significant above the noise
// band, docs/method.md 5); "unresolved" (lambda_c < 2 max(ds, map pixel) or lambda_c > L,
// docs/method.md 8 with the map's pixel as a second floor because the rings oversample coarse
// maps; or lambda_c k_lo > 2, k_lo the fit band's first wavenumber: the Gaussian is below exp(-4)
// of its peak before the band starts, so A and B would be an extrapolation (ours)); "no_fit" (the
// fit failed); "outside" (the ring leaves a map that does not cover the globe). Failed values are
// nullopt (JSON null).
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "ejecta/analysis/window_status.hpp"
#include "ejecta/stages/fit.hpp"
#include "ejecta/stages/profile.hpp"
#include "ejecta/stages/spectrum.hpp"

namespace ejecta {

enum class MapProjection { Equirectangular, Plain };
enum class MapChannel { Luminance, Red, Green, Blue };

const char* to_string(MapProjection projection);
const char* to_string(MapChannel channel);

struct MapSpec {
  std::filesystem::path file;  // absolute after load_site
  MapProjection projection = MapProjection::Equirectangular;
  // Equirectangular: the longitudes of the left and right EDGES of the image, the latitudes of
  // its bottom and top edges (degrees, east and north positive). Default: the whole globe with
  // -180 at the left edge, as the three shipped maps.
  double lon_min_deg = -180.0, lon_max_deg = 180.0;
  double lat_min_deg = -90.0, lat_max_deg = 90.0;
  // Plain: the scale (km per pixel, square pixels).
  double km_per_px = 0.0;
  // Colour images: luminance 0.299 R + 0.587 G + 0.114 B (Rec. 601), or one channel.
  MapChannel channel = MapChannel::Luminance;
};

struct CraterSpec {
  std::string name;
  double lon_deg = 0.0, lat_deg = 0.0;  // equirectangular: the centre
  cv::Point2d center_px{0.0, 0.0};      // plain: the centre in pixels
  double rim_radius_km = 0.0;
};

struct RingOptions {
  // Ring distances from the centre, in rim radii: 1.5 to 5 (the README's 2-4 rim radii with a
  // margin each side; inside ~1.5 the continuous ejecta blanket, not rays, dominates).
  std::vector<double> distances_rim = {1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0};
  // Azimuths per ring: 512 like the paper's simulation (its 512 azimuthal boxes), a power of two
  // for the FFT; 2 pi / 512 = 0.012 rad, five times finer than the laboratory 0.06 rad.
  int azimuths = 512;
  // Bands in n (k_n = n / L). Fit: n = 10 .. 80, the paper's simulation band (k = 1.6 .. 12.7
  // per radian): below 10 sits the large-scale albedo (mare vs highland), above 80 the rays of a
  // ~0.06 rad pattern have decayed. Noise: the top quarter n = 192 .. 256 (as the curtain's
  // 49 .. 64 of 64), far above the rays, where only map noise and texture remain.
  Band fit_band{10, 80};
  Band noise_band{192, 256};
  Interpolation sampling = Interpolation::Cubic;  // map pixels at the ring points
  SpectrumOptions spectrum;
  GaussianFitOptions fit;
  // The status ladder (window_status.hpp) with the maps' own rule: lambda_c k_lo > 2 is
  // "unresolved" (a Gaussian wider than a fifth of the ring passes the range test, yet has
  // fallen below exp(-4) of its peak at n = 10: the fit would see only its tail).
  StatusOptions status{.max_lambda_k_lo = 2.0};
  // Unwrap image: rows evenly spaced from unwrap_inner_rim (or the first ring, if smaller) to
  // the last ring, one column per azimuth.
  double unwrap_inner_rim = 1.0;
  int unwrap_rows = 256;
};

struct Site {
  std::string name;
  MapSpec map;
  double body_radius_km = 0.0;
  std::vector<CraterSpec> craters;
  RingOptions rings;
  std::filesystem::path config_path;  // the SITE.toml, for messages
};

// Reads and validates a SITE.toml (docs/site-toml.md; sites/*.toml). A missing key, a bad value or
// an unknown key is an InputError naming the file and the key (config.hpp); every problem in a
// SITE.toml is an error, so nothing is appended to `warnings` at present.
Site load_site(const std::filesystem::path& site_toml,
               std::vector<std::string>* warnings = nullptr);
Site parse_site(const std::string& toml_text, const std::filesystem::path& origin,
                std::vector<std::string>* warnings = nullptr);

// The keys parse_site accepts, dotted as config::Schema::keys() writes them.
std::vector<std::string> site_keys();

// A crater's name as a file name stem for its figures (letters, digits, '-' and '_'; others
// become '_'): parse_site refuses two craters with the same stem.
std::string crater_file_stem(const std::string& name);

// A point on the sphere, radians.
struct LonLat {
  double lon = 0.0, lat = 0.0;
};

// The destination formula: the point at angular distance `delta` (rad) from `from` along the
// great circle leaving it at `azimuth` (rad, clockwise from north).
LonLat destination(LonLat from, double azimuth, double delta);

// The great-circle angle between two points (haversine; well conditioned at small angles).
double angular_distance(LonLat a, LonLat b);

// The initial azimuth (clockwise from north) of the great circle from a to b.
double initial_azimuth(LonLat a, LonLat b);

// A map ready for sampling: one channel, CV_32F, padded so that sampling wraps in longitude and
// across the poles where the map covers them.
class RayMap {
 public:
  // `grey`: single channel, any depth (converted to CV_32F).
  RayMap(const cv::Mat& grey, const MapSpec& spec, double body_radius_km);

  // Reads the map file (8 or 16 bit, grey or colour) and reduces it to spec.channel. Throws
  // InputError naming the file when it cannot be read.
  static RayMap load(const MapSpec& spec, double body_radius_km,
                     const std::filesystem::path& origin = {});

  int width() const { return width_; }
  int height() const { return height_; }
  const MapSpec& spec() const { return spec_; }
  double body_radius_km() const { return radius_km_; }
  bool wraps_longitude() const { return wrap_lon_; }
  // The map's coarsest pixel size on the ground (km): north-south for equirectangular maps.
  double pixel_km() const;
  // The unpadded image (CV_32F), for figures.
  cv::Mat image() const;

  // Pixel coordinates (unpadded, OpenCV convention) of a point; longitudes are NOT wrapped, so a
  // ring crossing the seam stays a continuous curve (drawing); sample() wraps.
  cv::Point2d to_pixel(LonLat p) const;
  // Whether sampling at px reads real pixels (always true across a wrapped seam / pole).
  bool contains(cv::Point2d px) const;
  double sample(cv::Point2d px, Interpolation method) const;

 private:
  cv::Mat padded_;
  MapSpec spec_;
  double radius_km_ = 0.0;
  int width_ = 0, height_ = 0;
  bool wrap_lon_ = false, wrap_poles_ = false;
};

// Pixel positions of the ring at surface distance `distance_km` around the crater, N azimuths
// az_j = 2 pi j / N clockwise from north.
std::vector<cv::Point2d> ring_pixels(const RayMap& map, const CraterSpec& crater,
                                     double distance_km, int azimuths);

// The small circle's radius rho (km) at surface distance d: R sin(d / R) on the sphere, d on a
// plain map.
double ring_radius_km(const RayMap& map, double distance_km);

// A spectrum's fit, with the status ladder's last rungs (window_status.hpp).
struct SpectrumFitResult {
  std::string status = "ok";
  std::string message;
  std::optional<double> A, B, B_err, lambda, lambda_err;
  GaussianFit fit;
};

// Climbs `ladder` from the signal gate on for a noise-subtracted spectrum fitted over `fit_band`:
// "no_signal" when the band is not significant, "no_fit" when the solver fails, "unresolved" when
// lambda is outside `range` (or decayed before the band, the ladder's option). A, B and their
// errors are set once the fit converged, lambda once the status is "ok".
SpectrumFitResult fit_spectrum(const NoiseSubtracted& spectrum, Band fit_band,
                               const GaussianFitOptions& options, const ResolvedRange& range,
                               StatusLadder& ladder);

struct RingResult {
  double distance_km = 0.0;
  double distance_rim = 0.0;
  double r_km = 0.0;    // along the surface (= distance_km)
  double rho_km = 0.0;  // the small circle's radius
  double circumference_km = 0.0;
  double ds_km = 0.0;
  double map_pixel_km = 0.0;  // the map's coarsest pixel on the ground: lambda_km / map_pixel_km is
                              // how many map pixels the pattern spans (resolution check)
  std::optional<double> lambda_km, lambda_err_km, theta_rad, theta_err_rad, B_km2, B_err_km2;
  double mean = 0.0, stddev = 0.0;  // of the ring's samples (map units)
  std::string status = "ok";
  std::string message;
  std::vector<double> samples;  // N values, az_j = 2 pi j / N
};

// The two-dimensional estimate: ring spectra averaged index by index, k in cycles per radian.
struct AzimuthalResult {
  int rings_used = 0;
  std::optional<double> theta_rad, theta_err_rad, B_rad2, B_err_rad2, A;
  std::string status = "ok";
  std::string message;
  NoiseSubtracted spectrum;  // k per radian, averaged power minus noise
};

struct CraterResult {
  CraterSpec crater;
  std::vector<RingResult> rings;
  AzimuthalResult azimuthal;
  cv::Mat unwrap;  // CV_32F, rows = distance (inner at the top), cols = azimuth (north first)
  std::vector<double> unwrap_distances_km;
};

struct RaysResult {
  std::string site;
  std::vector<CraterResult> craters;
};

CraterResult analyse_crater(const RayMap& map, const CraterSpec& crater,
                            const RingOptions& options);

// Analyses every crater of the site on its (loaded) map.
RaysResult analyse_site(const Site& site, const RayMap& map);

// results.json: {"site", "map": {...}, "craters": [{..., "rings": [...], "azimuthal": {...}}]};
// null for every value that could not be computed.
nlohmann::json rays_to_json(const RaysResult& result, const Site& site);
// One row per ring and one "azimuthal" row per crater.
std::string rays_to_csv(const RaysResult& result);
// The table printed by the CLI.
std::string rays_table(const RaysResult& result);

// Figures: the unwrap stretched to 8 bit (1st-99th percentile), and a crop of the map around the
// crater with the rings and rim drawn (BGR, upscaled to about `size_px` on its longer side).
cv::Mat unwrap_figure(const CraterResult& crater);
// The 2-D azimuthal spectrum (noise subtracted, linear, as fitted) against k in cycles per radian,
// the fit band's points dark and the others grey, the fitted Gaussian in red.
cv::Mat spectrum_figure(const CraterResult& crater, const RingOptions& options);
cv::Mat crop_figure(const RayMap& map, const CraterResult& crater, const RingOptions& options,
                    int size_px = 800);

// Writes DIR/results.json, DIR/results.csv, DIR/<crater>_unwrap.png, DIR/<crater>_map.png and
// DIR/<crater>_spectrum.png, each atomically; results.json last.
void write_rays(const RaysResult& result, const Site& site, const RayMap& map,
                const std::filesystem::path& dir);

}  // namespace ejecta
