// Kinematic curtain mode: ballistic ejecta launched from an excavation-flow model instead of a
// granular bed, so that a curtain of the paper's grain size and ejected mass costs seconds, not
// hours.
//
// Model. Frame of the scene: the bed surface is the plane z = z_s, the impact point (x_i, y_i),
// gravity g = |g| pointing down, x the horizontal distance of a launch point from the axis.
//   - Launch positions: x in [r_in, R] (R = D / 2, D the rim-to-rim crater diameter of the scene;
//     r_in the inner radius, the projectile's footprint), azimuth uniform; the number launched
//     inside x grows as N(<x) ∝ x^m - r_in^m (drawn by inverting that CDF), m the number
//     exponent (m = 3 for a constant ejected mass per crater volume, Housen & Holsapple 2011).
//   - Launch speed (Housen & Holsapple's power law, gravity regime, without the rim factor):
//       v(x) = C sqrt(g R) (x / R)^(-1 / mu)
//   - Ejection angle alpha above the horizontal, the velocity pointing radially outward:
//       v0 = v(x) (cos alpha e_x, sin alpha e_z), e_x the horizontal unit vector away from the axis
//   - Launch time (the crater front passing x):  t_L(x) = T (x / R)^q
//   - Fluctuation velocity, added to v0: dv = sigma(x) (a G(x, y) + sqrt(1 - a^2) xi), with
//       sigma(x) = s v(x),  s = f sqrt(pi / 2)
//     so that a Gaussian component has mean |dv_a| = f v(x): f is the fluctuation ratio
//     <|v_a|> / <|v|> of the launch velocities (fit_launch_statistics measures it). xi: three
//     independent standard normals per grain; G: three independent stationary Gaussian random
//     fields of unit variance on the launch surface with covariance exp(-d^2 / (2 l^2)), d the
//     distance of two launch points, l the correlation length; a^2 = correlated_fraction, the
//     share of the fluctuation variance that is spatially correlated. G is white noise on a grid
//     of spacing h = l / 4 convolved with the separable kernel k_j ∝ exp(-(j h)^2 / l^2)
//     (normalised to sum k_j^2 = 1 per axis, so unit variance and the covariance above) and read
//     by bilinear interpolation. Independent per-grain fluctuations (a = 0) give a flat (Poisson)
//     azimuthal spectrum; the correlated field makes neighbouring grains move together, so the
//     curtain's azimuthal density (the grains' azimuthal drift dv_a t / r converging and diverging)
//     carries its correlation scale: the rays.
//   - Flight: p(t) = p0 + v0' (t - t_L) + g (t - t_L)^2 / 2 for t >= t_L (v0' = v0 + dv), until
//     the grain comes back down to z_s: then it lies at its landing point at rest (the deposit).
//     Grains not yet launched are not in a snapshot; grains are numbered in launch order, so ids
//     stay the same from one snapshot to the next.
//   - Optional clusters (cluster_angle > 0; absent or 0: everything above, bitwise): the grains
//     leave the surface in clusters, a Thomas (Neyman-Scott) process on the launch surface. Cluster
//     centres: launch radius x_c from the law's N(<x) (so the grains' radial density is the law's),
//     azimuth phi_c uniform; each cluster has M ~ Poisson(mbar) members (mbar = cluster_grains),
//     drawn until `grains` are placed (the last cluster cut short). Member j leaves from
//       x_j = x_c (1 + sigma_c xi_1),  phi_j = phi_c + sigma_c xi_2,  sigma_c = theta_k / (2 pi)
//     (x_j clamped to [r_in, R]): an isotropic Gaussian blob of standard deviation sigma_c x_c on
//     the surface, theta_k = cluster_angle. Why 2 pi: the paper's lambda_c = sqrt(B) of a
//     Gaussian profile of standard deviation s is 2 pi s (P ~ exp(-4 pi^2 s^2 k^2), k in cycles
//     per length), so theta_k is the profile's own theta_c. A member flies with its own v(x_j),
//     alpha and t_L(x_j), plus the correlated part a G (at its own launch point) as above, but the
//     independent part is the cluster's: sigma(x_c) sqrt(1 - a^2) (xi_r e_r + xi_a e_phi + xi_z
//     e_z), one xi per cluster, in each member's own radial / azimuthal / vertical frame. The
//     reading (docs/method.md 13, the paper's 4.1): inelastic collisions have dissipated the
//     members' relative velocities, so a cluster moves as one; in its own frame a member's flight
//     is the centre's rotated about the axis, and a cluster keeps its angular size as the curtain
//     expands. Azimuthal spectrum of the band (counts in `bins` boxes, P_n = |sum_j exp(-i n
//     phi_j)|^2 over the boxes' centres): for the N band grains, Q = sum over clusters of m_c (m_c
//     - 1) (m_c its members in the band), two members' azimuths differ by sigma_c sqrt(2) xi (plus
//     the drift of their common velocity over slightly different radii, negligible), different
//     clusters are independent and uniform, hence for 0 < n < bins / 2
//       E P_n = N + Q exp(-n^2 sigma_c^2) sinc^2(pi n / bins)
//     (the sinc^2: a grain's place inside its box, uniform and independent; a stationary Thomas
//     process gives Q = N mbar, all members in the band together). The Gaussian in k_n = n / 2 pi
//     is exp(-theta_k^2 k^2): B = theta_k^2 (cluster_spectrum computes E P_n).
//   - Optional inelastic ejecta-ejecta collisions (collisions = true): the launched grains move in
//     one dem::System with effects gravity + contacts only (no bed, no walls, the scene's contact
//     model and material, hence its restitution); every `batch_s` of the System's clock the grains
//     launched by then join it at their ballistic state, each once it is clear of every grain
//     already there (grains launched from one spot in one batch would overlap; until clear they fly
//     ballistically, and one that lands first never joins). A grain found below z_s has landed: it
//     is written where its path crossed z_s, at rest. Snapshots are taken at the System's time,
//     within half a step of the asked time. The engine is the same one the bed scenes use; without
//     collisions the flight is the closed form above (exact).
#pragma once

#include <cstdint>
#include <vector>

#include "ejecta/dem/system.hpp"

namespace ejecta::dem {

// The excavation flow: where, when, how fast and at what angle grains leave the surface.
// Defaults: fitted to data/liggghts/dump_50k_v100 (see fit_launch_statistics,
// ejecta/launch_statistics.hpp, and the report).
struct LaunchLaw {
  double crater_radius = 0.0775;   // R = D / 2 (m)
  double inner_radius = 0.013;     // r_in (m)
  double speed_coefficient = 0.5;  // C
  double mu = 0.41;
  double angle_deg = 45.0;         // alpha
  double time_coefficient = 0.05;  // T (s)
  double time_exponent = 3.4;      // q
  double number_exponent = 3.0;    // m
};

// v(x) and t_L(x) of the law (x clamped to [r_in, R]); g in m/s^2.
double launch_speed(const LaunchLaw& law, double x, double g);
double launch_time(const LaunchLaw& law, double x);
// The launch radius at cumulative fraction u in [0, 1] of N(<x) ∝ x^m - r_in^m.
double launch_radius_quantile(const LaunchLaw& law, double u);

struct KinematicSpec {
  bool enabled = false;
  LaunchLaw law;
  double fluctuation_ratio = 0.1;     // f = <|v_a|> / <|v|> at launch
  double correlated_fraction = 1.0;   // a^2
  double correlation_length = 0.004;  // l (m); 0: no correlated field (a = 0)
  long grains = 100000;               // launched between r_in and R
  double grain_radius = 0.7e-3;       // m
  int material = 0;
  double surface_z = 0.07;  // z_s (m): the bed surface
  bool collisions = false;
  double batch_s = 0.5e-3;  // collisions: grains join the System this often
  // Clusters (see the header comment): off when cluster_angle is 0.
  double cluster_angle = 0.0;   // theta_k (rad): the members' profile has sigma = theta_k / 2 pi
  double cluster_grains = 0.0;  // mbar: mean members per cluster (Poisson)
};

// One launched grain.
struct Launch {
  double t = 0.0;     // launch time (s after impact)
  Vec3 position;      // on the surface z = z_s
  Vec3 velocity;      // v0 + dv
  long cluster = -1;  // the cluster it belongs to (clusters on), else -1
};

// E P_n of the cluster process (header comment) for n = 0 .. bins / 2, given the band's grain
// count N and pair count Q = sum_c m_c (m_c - 1); P_0 = N^2 (the mean, not a fluctuation).
std::vector<double> cluster_spectrum(double grains, double pairs, double cluster_angle, int bins);

// Every grain of the spec, sorted by launch time (ties keep their draw order). Deterministic for a
// seed. gravity: the scene's gravity vector (only its magnitude enters v(x)).
std::vector<Launch> draw_launches(const KinematicSpec& spec, double impact_x, double impact_y,
                                  const Vec3& gravity, std::uint64_t seed);

// A stationary Gaussian random field of unit variance and covariance exp(-d^2 / (2 l^2)) on the
// square [-half, half]^2 (m), as described above; value() interpolates bilinearly (outside the
// square: the nearest edge value).
class GaussianField {
 public:
  GaussianField(double half_width, double correlation_length, std::uint64_t seed);
  double value(double x, double y) const;
  int size() const { return n_; }
  double spacing() const { return h_; }

 private:
  double half_ = 0.0, h_ = 0.0;
  int n_ = 0;
  std::vector<double> g_;
};

// Ballistic state at time t of a grain launched as `l` (t >= l.t): flying, or landed at rest on
// z = surface_z. `landed` (optional) says which.
void ballistic_state(const Launch& l, double t, double surface_z, const Vec3& gravity, Vec3& p,
                     Vec3& v, bool* landed = nullptr);

}  // namespace ejecta::dem
