// Grainy curtains with a known ensemble pattern, seen from the side (grain_curtain.hpp).
#include "ejecta/render/grain_curtain.hpp"

#include <algorithm>
#include <cmath>
#include <random>
#include <sstream>

#include "ejecta/core/error.hpp"
#include "ejecta/core/text.hpp"
#include "ejecta/dem/kinematic.hpp"
#include "ejecta/io/io.hpp"

namespace ejecta {
namespace {

std::string fmt(double v) {
  return format_significant(v, 10);
}

// The strip's middle row is the line; the impact point lies line_height below it.
double line_row(const SideView& view) {
  return (view.rows - 1) / 2.0;
}
cv::Point2d impact_px(const SideView& view) {
  return {(view.width - 1) / 2.0, line_row(view) + view.line_height_mm / view.mm_per_px};
}

// Grains within this height of the line can reach the strip (its half height, a footprint's
// reach of a few px and a margin).
double strip_half_height_mm(const SideView& view) {
  return (view.rows / 2.0 + 8.0) * view.mm_per_px;
}

double footprint_sigma_px(const SideView& view, double grain_radius_mm) {
  return std::max(0.5 * grain_radius_mm / view.mm_per_px, view.min_sigma_px);
}

// One frame of grains at world points (mm), and what the truth needs from it: the grains within
// half a pixel of the line's height, their count and sum of rho^2.
struct RowTally {
  double grains = 0.0, rho2 = 0.0;
  void add(const Vec3& p, const SideView& view) {
    if (std::abs(p[2] - view.line_height_mm) < 0.5 * view.mm_per_px) {
      grains += 1.0;
      rho2 += p[0] * p[0] + p[1] * p[1];
    }
  }
};

cv::Mat render_frame(const std::vector<Vec3>& points, double grain_radius_mm,
                     const ParticleRenderOptions& options, std::uint64_t frame_index) {
  const std::vector<double> radii(points.size(), grain_radius_mm);
  const OpticalDepth od = splat_optical_depth(points, radii, options);
  return quantise_frame(brightness_from_tau(od.tau, options), options, frame_index);
}

// Per-window truth from the frames' tallies.
void add_window_truth(GrainShot& shot, double theta, const std::vector<RowTally>& frames) {
  double grains = 0.0, rho2 = 0.0;
  for (const RowTally& t : frames) {
    grains += t.grains;
    rho2 += t.rho2;
  }
  const double rho = grains > 0.0 ? std::sqrt(rho2 / grains) : 0.0;
  shot.window_rho_mm.push_back(rho);
  shot.window_lambda_mm.push_back(theta * rho);
  shot.window_row_grains.push_back(frames.empty() ? 0.0 : grains / frames.size());
}

void finish_shot(GrainShot& shot, const SideView& view, double psf_sigma_px) {
  shot.psf_sigma_px = psf_sigma_px;
  shot.shot_toml = side_view_shot_toml(view, shot.times_ms.front(), psf_sigma_px);
  shot.shot = parse_shot(shot.shot_toml, "grain_curtain/shot.toml");
}

double standard_normal_cdf(double x) {
  return 0.5 * std::erfc(-x * M_SQRT1_2);
}

}  // namespace

ParticleRenderOptions side_view_render_options(const SideView& view) {
  ParticleRenderOptions o;
  o.width = view.width;
  o.height = view.rows;
  o.camera.projection = Projection::Orthographic;
  o.camera.mm_per_px = view.mm_per_px;
  o.camera.impact_px = impact_px(view);
  o.background = view.background;
  o.level = view.level;
  o.noise_sigma = view.noise_sigma;
  o.bits = 16;
  o.bits_used = view.bits_used;
  o.min_sigma_px = view.min_sigma_px;
  validate(o, "side view");
  return o;
}

std::string side_view_shot_toml(const SideView& view, double first_ms, double psf_sigma_px,
                                const std::string& extra_analysis, const std::string& line_keys) {
  const cv::Point2d impact = impact_px(view);
  const double half = (view.samples - 1) / 2.0, row = line_row(view);
  std::ostringstream t;
  t << "name = \"grain_curtain\"\n\n[frames]\nsource = \"frames\"\ninterval_ms = "
    << fmt(view.interval_ms) << "\nfirst_ms = " << fmt(first_ms) << "\n\n"
    << "[target]\ncrater_diameter_mm = " << fmt(kSimulationCraterMm) << "\n\n"
    << "[camera]\nprojection = \"orthographic\"\nmm_per_px = " << fmt(view.mm_per_px)
    << "\nimpact_px = [" << fmt(impact.x) << ", " << fmt(impact.y) << "]\n\n"
    << "[curtain]\nradius = \"auto\"\n\n"
    << "[[lines]]\nname = \"line\"\nfrom_px = [" << fmt(impact.x - half) << ", " << fmt(row)
    << "]\nto_px = [" << fmt(impact.x + half) << ", " << fmt(row) << "]\nsamples = " << view.samples
    << "\n"
    << line_keys << "\n"
    << "[analysis]\nstart_ms = " << fmt(first_ms - 0.5 * view.interval_ms)
    << "\nwindow_ms = " << fmt(view.frames_per_window * view.interval_ms)
    << "\npsf_sigma_px = " << fmt(psf_sigma_px) << "\n"
    << extra_analysis;
  return t.str();
}

std::vector<double> gaussian_ring_field(double theta_rad, std::uint64_t seed, int points) {
  // s_m^2 = exp(-theta^2 (m / 2 pi)^2) / Z, Z = sum over m >= 1, so Var g = 1; harmonics until
  // s_m^2 < 1e-12 of the first.
  const double b = theta_rad * theta_rad / (4.0 * M_PI * M_PI);
  const int harmonics = std::max(1, static_cast<int>(std::ceil(std::sqrt(27.631021115928547 / b))));
  std::vector<double> var(harmonics + 1, 0.0);
  double z = 0.0;
  for (int m = 1; m <= harmonics; ++m) z += var[m] = std::exp(-b * m * m);
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::vector<double> g(points, 0.0);
  for (int m = 1; m <= harmonics; ++m) {
    const double s = std::sqrt(var[m] / z);
    const double x = s * normal(rng), y = s * normal(rng);
    // cos(m phi_j), sin(m phi_j) by rotation from phi_0 = 0 (renormalised every 1024 steps).
    const double step = 2.0 * M_PI * m / points;
    const double cs = std::cos(step), sn = std::sin(step);
    double c = 1.0, si = 0.0;
    for (int j = 0; j < points; ++j) {
      g[j] += x * c + y * si;
      const double c2 = c * cs - si * sn;
      si = si * cs + c * sn;
      c = c2;
      if ((j & 1023) == 1023) {
        const double r = std::hypot(c, si);
        c /= r;
        si /= r;
      }
    }
  }
  return g;
}

double clip_power_fraction(double contrast) {
  // Var(max(0, 1 + c g)) by quadrature over g (Simpson, +-12 standard deviations), against the
  // first Hermite term's (c Phi(1 / c))^2.
  const double c = contrast;
  if (!(c > 0.0)) return 0.0;
  const int n = 24000;
  const double lo = -12.0, h = 24.0 / n;
  double m1 = 0.0, m2 = 0.0;
  for (int i = 0; i <= n; ++i) {
    const double g = lo + i * h;
    const double w = (i == 0 || i == n) ? 1.0 : (i % 2 ? 4.0 : 2.0);
    const double pdf = std::exp(-0.5 * g * g) / std::sqrt(2.0 * M_PI);
    const double v = std::max(0.0, 1.0 + c * g);
    m1 += w * pdf * v;
    m2 += w * pdf * v * v;
  }
  m1 *= h / 3.0;
  m2 *= h / 3.0;
  const double var = m2 - m1 * m1;
  const double a1 = c * standard_normal_cdf(1.0 / c);
  return var > 0.0 ? std::max(0.0, 1.0 - a1 * a1 / var) : 0.0;
}

GrainShot cox_curtain_window(const CoxCurtain& cc, const SideView& view, double t_mid_ms,
                             std::uint64_t seed) {
  if (!(cc.theta_rad > 0.0) || !(cc.contrast >= 0.0) || !(cc.grains_per_mm > 0.0) ||
      !(cc.grain_radius_mm > 0.0) || !(cc.radius_mm > 0.0) || !(cc.half_height_mm > 0.0))
    throw InputError("Cox curtain: theta, grains, grain radius, radius and height must be > 0");
  const std::vector<double> g = gaussian_ring_field(cc.theta_rad, seed * 2 + 1);
  const int table = static_cast<int>(g.size());
  const double g_max = *std::max_element(g.begin(), g.end());
  const double bound = std::max(1e-12, 1.0 + cc.contrast * g_max);
  const double slope = std::tan(cc.half_angle_deg * M_PI / 180.0);
  const double R = cc.radius_mm, H = cc.half_height_mm, h = view.line_height_mm;

  // Candidates uniform in area on the cone (height density proportional to rho), thinned to the
  // intensity max(0, 1 + c g(phi)) / bound.
  std::mt19937_64 rng(seed * 2 + 2);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  std::poisson_distribution<long> count(cc.grains_per_mm * 2.0 * H * bound);
  const long candidates = count(rng);
  std::vector<double> phi, height;
  phi.reserve(candidates);
  height.reserve(candidates);
  for (long i = 0; i < candidates; ++i) {
    const double a = 2.0 * M_PI * uniform(rng);
    const double q = uniform(rng);
    // u = z - h with density proportional to R + u slope on [-H, H] (inverse of its CDF).
    double u = (2.0 * q - 1.0) * H;
    if (slope > 0.0) {
      const double c0 = R * H - slope * H * H / 2.0 - 2.0 * R * H * q;
      u = (-R + std::sqrt(std::max(0.0, R * R - 2.0 * slope * c0))) / slope;
    }
    const double at = a / (2.0 * M_PI) * table;
    const int j = static_cast<int>(at) % table;
    const double f = at - std::floor(at);
    const double gv = (1.0 - f) * g[j] + f * g[(j + 1) % table];
    if (uniform(rng) * bound > 1.0 + cc.contrast * gv) continue;
    phi.push_back(a);
    height.push_back(h + u);
  }

  const ParticleRenderOptions options = side_view_render_options(view);
  GrainShot shot;
  std::vector<RowTally> tallies;
  const int F = view.frames_per_window;
  std::vector<Vec3> points;
  for (int k = 0; k < F; ++k) {
    const double t = t_mid_ms + (k - F / 2) * view.interval_ms;
    const double dt = t - t_mid_ms;
    const double radius = R + cc.growth_mm_per_ms * dt;
    points.clear();
    RowTally tally;
    for (std::size_t i = 0; i < phi.size(); ++i) {
      const double z = height[i] + cc.rise_mm_per_ms * dt;
      const double rho = radius + (z - h) * slope;
      if (!(rho > 0.0)) continue;
      // Azimuth 0 faces the camera (-y), increasing with x (geometry.hpp azimuth_rad).
      const Vec3 p(rho * std::sin(phi[i]), -rho * std::cos(phi[i]), z);
      tally.add(p, view);
      points.push_back(p);
    }
    tallies.push_back(tally);
    shot.frames.push_back(render_frame(points, cc.grain_radius_mm, options, seed * 64 + k));
    shot.times_ms.push_back(t);
  }
  add_window_truth(shot, cc.theta_rad, tallies);
  finish_shot(shot, view, footprint_sigma_px(view, cc.grain_radius_mm));
  return shot;
}

GrainShot cluster_curtain_frames(const dem::Scene& scene, const SideView& view, double first_mid_ms,
                                 int windows, std::uint64_t seed) {
  const dem::KinematicSpec& k = scene.kinematic;
  if (!k.enabled || !(k.cluster_angle > 0.0))
    throw InputError(scene.path.string() +
                     ": [kinematic] cluster_angle: the cluster curtain needs "
                     "clusters (cluster_angle > 0)");
  const double ix = scene.projectile.impact_x, iy = scene.projectile.impact_y;
  const std::vector<dem::Launch> launches =
      dem::draw_launches(k, ix, iy, scene.system.gravity, seed);
  const ParticleRenderOptions options = side_view_render_options(view);
  const double reach = strip_half_height_mm(view);
  const double radius_mm = k.grain_radius * 1000.0;
  const int F = view.frames_per_window;
  GrainShot shot;
  std::vector<Vec3> points;
  for (int w = 0; w < windows; ++w) {
    std::vector<RowTally> tallies;
    for (int f = 0; f < F; ++f) {
      const double t_ms = first_mid_ms + (w * F + f - F / 2) * view.interval_ms;
      const double t = t_ms * 1e-3;
      points.clear();
      RowTally tally;
      for (const dem::Launch& l : launches) {
        if (l.t > t) break;  // launches are sorted by time
        dem::Vec3 p, v;
        bool landed = false;
        dem::ballistic_state(l, t, k.surface_z, scene.system.gravity, p, v, &landed);
        const Vec3 q((p.x - ix) * 1000.0, (p.y - iy) * 1000.0, (p.z - k.surface_z) * 1000.0);
        if (landed || std::abs(q[2] - view.line_height_mm) > reach) continue;
        tally.add(q, view);
        points.push_back(q);
      }
      tallies.push_back(tally);
      shot.frames.push_back(
          render_frame(points, radius_mm, options, seed * 1024 + shot.frames.size()));
      shot.times_ms.push_back(t_ms);
    }
    add_window_truth(shot, k.cluster_angle, tallies);
  }
  finish_shot(shot, view, footprint_sigma_px(view, radius_mm));
  return shot;
}

}  // namespace ejecta
