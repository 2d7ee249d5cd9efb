// Stage 2 — geometry: from pixels on a line to arc length on the curtain (docs/method.md 3).
//
// World frame (docs/method.md section 1): origin at the impact point on the target surface, z up,
// the camera on the -y side looking along +y; lengths in mm. The curtain is a cone about the z axis
// whose horizontal radius at height z is rho(z) = R + (z - h_ref) tan(alpha): R is the radius on
// the analysed line (given, or measured from the silhouette), alpha the opening half-angle.
//
// Pixel coordinates are OpenCV's: 0-based, integer = pixel centre, y grows down.
#pragma once

#include <cmath>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace ejecta {

using Vec3 = cv::Vec3d;

enum class Projection { Orthographic, Perspective };

struct Camera {
  Projection projection = Projection::Orthographic;
  // Orthographic: scale on the plane through the axis, and the impact point's pixel.
  double mm_per_px = 1.0;
  cv::Point2d impact_px{0.0, 0.0};
  // Perspective (pinhole, no distortion): focal length and principal point in pixels, the camera
  // centre in the world frame, looking along +y, pitched down by pitch_deg (positive = down).
  double focal_px = 1000.0;
  cv::Point2d principal_px{0.0, 0.0};
  Vec3 position_mm{0.0, -1500.0, 0.0};
  double pitch_deg = 0.0;
};

// The perspective camera's viewing axis in the world frame: (0, cos p, -sin p) for pitch p, and
// exactly (0, 0, -1) at pitch_deg = 90 (the view from above).
Vec3 viewing_direction(const Camera& camera);

// A ray in the world frame; `direction` has unit length.
struct Ray {
  Vec3 origin;
  Vec3 direction;
};

// The ray that images onto pixel `px`. Orthographic rays start on the plane y = -1e6 mm.
Ray pixel_ray(const Camera& camera, cv::Point2d px);

// Where world point p lands in the image; nullopt when it is behind a perspective camera.
std::optional<cv::Point2d> project_to_image(const Camera& camera, const Vec3& p);

struct Cone {
  double radius_mm = 100.0;      // R: horizontal radius at h_ref
  double ref_height_mm = 0.0;    // h_ref: height (above the target surface) where R holds
  double half_angle_rad = M_PI / 4.0;  // alpha, from vertical; docs/method.md 1: about 45 deg
  double radius_at(double z) const { return radius_mm + (z - ref_height_mm) * std::tan(half_angle_rad); }
};

// The first crossing of the ray with the cone's upper nappe (rho >= 0): the sheet nearest the
// camera. nullopt when the ray misses (beyond the limb).
std::optional<Vec3> intersect_front_sheet(const Ray& ray, const Cone& cone);

// How close to the limb a curtain point seen along `direction` is: the sine of the angle between
// the horizontal line of sight and the horizontal surface normal. For the orthographic side view
// this is exactly |x| / R. 0 at the centre of the sheet, 1 at the limb.
double limb_fraction(const Vec3& point, const Vec3& direction);

struct ArcOptions {
  // A sample with limb_fraction >= limb_threshold (or that misses the curtain) makes the frame's
  // line unusable ("limb"): near the limb d(phi)/dx diverges (docs/method.md section 3).
  double limb_threshold = 0.999;
};

// The line's samples on the curtain: 3-D points, arc length s (mm, increasing from the first
// sample, s[0] = 0) and distance r from the impact point (mm).
struct ArcMapping {
  enum class Status { Ok, Limb, Degenerate };
  Status status = Status::Ok;
  std::vector<Vec3> points;
  std::vector<double> s;
  std::vector<double> r;
  double mean_r_mm = 0.0;
  double max_limb_fraction = 0.0;
  int limb_samples = 0;  // samples at or beyond the limb threshold, or missing the curtain
  std::string message;
  bool ok() const { return status == Status::Ok; }
};

// Maps image samples (pixel positions along a line) to the front sheet. For the orthographic
// horizontal view this is x = (u - axis_u) mm_per_px, phi = asin(x / R), s = R phi.
// `axis_px_x` overrides the axis column of an orthographic camera (the silhouette's midpoint);
// by default the axis passes through camera.impact_px.
ArcMapping map_to_arc(const Camera& camera, const Cone& cone, std::span<const cv::Point2d> samples,
                      const ArcOptions& options = {}, std::optional<double> axis_px_x = std::nullopt);

// How an isotropic image blur of 1 px maps onto arc length along the line: the mean over the
// samples of |grad_px s|^2 = rho^2 (phi_u^2 + phi_v^2) in mm^2 per px^2, phi the azimuth on the
// front sheet of pixel (u, v). A blur of sigma px then damps the power like a Gaussian of variance
// sigma^2 times this gain along s. Both image directions count: on a cone, a vertical offset moves
// a point to another height where the same column sits at another azimuth (orthographic:
// gain = mm_per_px^2 (1 / cos^2 phi + tan^2 phi tan^2 alpha)). Samples whose shifted rays miss
// the curtain are skipped; 0 when none is usable.
double arc_blur_gain(const Camera& camera, const Cone& cone, std::span<const cv::Point2d> samples,
                     std::optional<double> axis_px_x = std::nullopt);

// Azimuth of a world point about the z axis: 0 toward the camera side (-y), increasing with x.
double azimuth_rad(const Vec3& point);

// Where a line of the image meets given azimuths on the front sheet: the positions P(t) =
// from + t (to - from), t extended past [0, 1] where the azimuths need it, whose rays hit `cone`
// at each of `azimuths` (a band's other rows, resampled onto the centre row's azimuths: a row
// above or below sees the same azimuths at a larger or smaller radius, so at other columns). The
// line is mapped with map_to_arc at `dense` points and t(phi) inverted linearly between them;
// "limb" when the mapping meets the limb, "uncovered" when the line does not reach an azimuth
// within 4 extensions, "degenerate" when phi is not strictly monotonic along the line.
struct AzimuthPositions {
  enum class Status { Ok, Limb, Uncovered, Degenerate };
  Status status = Status::Ok;
  std::vector<cv::Point2d> positions;  // one per azimuth
  std::string message;
  bool ok() const { return status == Status::Ok; }
};
AzimuthPositions positions_at_azimuths(const Camera& camera, const Cone& cone, cv::Point2d from,
                                       cv::Point2d to, std::span<const double> azimuths,
                                       int dense = 512, const ArcOptions& options = {},
                                       std::optional<double> axis_px_x = std::nullopt);

// Evenly spaced sample positions from `from` to `to`, both included (n >= 2).
std::vector<cv::Point2d> line_samples(cv::Point2d from, cv::Point2d to, int n);

// Positions on the image circle of radius `radius_px` about `center` at angles a clockwise from
// image up: (cx + r sin a, cy - r cos a). The second form takes a_j = 2 pi j / n, j = 0 .. n-1.
// (The crater rings of rays.hpp on plain maps use the same circle.)
std::vector<cv::Point2d> circle_samples(cv::Point2d center, double radius_px,
                                        std::span<const double> angles_rad);
std::vector<cv::Point2d> circle_samples(cv::Point2d center, double radius_px, int n);

// A ring of the image seen from above (a perspective camera on the axis looking down, pitch_deg
// = 90): a cone opening upward maps one-to-one onto an annulus, and an image circle about the
// impact pixel is one height circle on the curtain, the whole 360 deg, no front and back sheets.
//
// The view from above gives no depth: the curtain's height on the ring is given (height_mm), and
// the cone is the one of half-angle alpha through the centre ring's rays at that height
// (ring_cone: R = the mean horizontal distance from the axis of those rays at height_mm). Every
// position is mapped through pixel_ray and intersect_front_sheet, so the azimuths are exact
// under perspective and for a camera off the axis too (where an image circle is no longer quite a
// height circle).
//
// map_ring: the positions on the image circle whose rays meet the cone at the given azimuths
// (radians, any order; the circle is mapped at `dense` points and the image angle inverted
// linearly in the unwrapped azimuth). Empty `azimuths`: n even azimuths 2 pi / n apart starting
// at the azimuth of the circle's top point (a = 0), increasing. "missed" when a ray misses the
// cone; "degenerate" when the azimuth is not strictly monotonic around the circle or does not
// turn once (the circle does not enclose the axis).
struct RingMapping {
  enum class Status { Ok, Missed, Degenerate };
  Status status = Status::Ok;
  std::vector<double> azimuths;        // rad, one per position
  std::vector<cv::Point2d> positions;  // image positions (px)
  std::vector<Vec3> points;            // their curtain points (world, mm)
  double mean_r_mm = 0.0;              // mean distance of the points from the impact point
  double mean_radius_mm = 0.0;         // mean horizontal distance from the axis
  std::string message;
  bool ok() const { return status == Status::Ok; }
};
std::optional<Cone> ring_cone(const Camera& camera, cv::Point2d center, double radius_px,
                              double height_mm, double half_angle_rad, int dense = 512);
RingMapping map_ring(const Camera& camera, const Cone& cone, cv::Point2d center, double radius_px,
                     std::span<const double> azimuths, int n = 512, int dense = 2048);

// How an isotropic blur of 1 px maps onto azimuth at image positions: the mean of |grad_px phi|^2
// (rad^2 per px^2), phi the azimuth of the pixel's curtain point (1 / r_px^2 on a circle of r_px
// about the axis, for the camera on it). 0 when no position is usable.
double ring_blur_gain(const Camera& camera, const Cone& cone, std::span<const cv::Point2d> positions);

// Height above the target surface (mm) of image row y for the orthographic camera.
double row_height_mm(const Camera& camera, double y);

struct SilhouetteOptions {
  int rows_averaged = 3;          // rows around the line's row averaged to beat noise
  double edge_fraction = 0.05;    // outermost fraction of the row taken as background
};

// The curtain's outline on one image row: its two edges to sub-pixel precision (the interpolated
// crossing of the threshold halfway between background and curtain level, docs/method.md 3).
struct Silhouette {
  bool found = false;
  double left_px = 0.0;
  double right_px = 0.0;
  double background = 0.0;
  double level = 0.0;       // the curtain's typical intensity on the row
  double threshold = 0.0;
  double axis_px() const { return 0.5 * (left_px + right_px); }
  double half_width_px() const { return 0.5 * (right_px - left_px); }
  std::string message;
};

Silhouette measure_silhouette(const cv::Mat& grey, double row, const SilhouetteOptions& options = {});

// The silhouettes of a band of rows (consecutive, ascending): each row measured, then its two
// edges replaced by straight-line least-squares fits of the edges against the row. A cone's
// outline is two straight lines in both camera models (the images of its two contour
// generators), so the fit keeps the geometry and averages the edges' noise over the band: rows
// measured one by one would put each row's axis and radius off by its own noise, and a band
// averaged through them smears the pattern in azimuth. Every row not found: all not found (the
// first such row's message).
std::vector<Silhouette> measure_band_silhouettes(const cv::Mat& grey, std::span<const double> rows,
                                                 const SilhouetteOptions& options = {});

// The curtain's radius (mm) at the line's reference height from a silhouette. Orthographic: half
// the edge distance times mm_per_px. Perspective: each edge's pixel ray is tangent to the cone, so
// R = min over the ray of (rho_xy - (z - h_ref) tan alpha); the two edges' values are averaged.
double radius_from_silhouette(const Camera& camera, const Silhouette& silhouette, double row,
                              double ref_height_mm, double half_angle_rad);

// The reference height of a line: for the orthographic camera the height of its middle sample;
// for the perspective camera the height where the middle sample's ray passes closest to the axis.
double line_reference_height_mm(const Camera& camera, cv::Point2d middle_px);

}  // namespace ejecta
