// Kinematic curtain mode; see kinematic.hpp.
#include "ejecta/dem/kinematic.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <optional>
#include <random>
#include <unordered_map>

#include "ejecta/core/error.hpp"
#include "ejecta/dem/scene.hpp"

namespace ejecta::dem {

namespace {

constexpr double kPi = std::numbers::pi;

double clamp_x(const LaunchLaw& law, double x) {
  return std::clamp(x, law.inner_radius, law.crater_radius);
}

}  // namespace

double launch_speed(const LaunchLaw& law, double x, double g) {
  const double R = law.crater_radius;
  return law.speed_coefficient * std::sqrt(g * R) * std::pow(clamp_x(law, x) / R, -1.0 / law.mu);
}

double launch_time(const LaunchLaw& law, double x) {
  return law.time_coefficient * std::pow(clamp_x(law, x) / law.crater_radius, law.time_exponent);
}

double launch_radius_quantile(const LaunchLaw& law, double u) {
  const double m = law.number_exponent;
  const double a = std::pow(law.inner_radius, m), b = std::pow(law.crater_radius, m);
  return clamp_x(law, std::pow(a + std::clamp(u, 0.0, 1.0) * (b - a), 1.0 / m));
}

// ---------------------------------------------------------------------------------------------

GaussianField::GaussianField(double half_width, double l, std::uint64_t seed) : half_(half_width) {
  if (!(half_width > 0.0) || !(l > 0.0)) throw InputError("Gaussian field: sizes must be > 0");
  // Spacing l / 4 (bilinear reading then keeps ~97% of the variance), at most 4096 points a side.
  h_ = std::max(l / 4.0, 2.0 * half_width / 4095.0);
  n_ = static_cast<int>(std::ceil(2.0 * half_width / h_)) + 1;
  const int K = static_cast<int>(std::ceil(3.0 * l / h_));  // kernel exp(-(jh)^2 / l^2): 1e-4 at K
  std::vector<double> k(2 * K + 1);
  double s2 = 0.0;
  for (int j = -K; j <= K; ++j) {
    k[j + K] = std::exp(-std::pow(j * h_ / l, 2));
    s2 += k[j + K] * k[j + K];
  }
  for (double& v : k) v /= std::sqrt(s2);  // sum k^2 = 1: unit variance
  const int m = n_ + 2 * K;
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> nd(0.0, 1.0);
  std::vector<double> w(static_cast<std::size_t>(m) * m);
  for (double& v : w) v = nd(rng);
  // Along x (m rows of n_ outputs), then along y.
  std::vector<double> t(static_cast<std::size_t>(m) * n_, 0.0);
  for (int r = 0; r < m; ++r)
    for (int c = 0; c < n_; ++c) {
      double acc = 0.0;
      const double* row = &w[static_cast<std::size_t>(r) * m + c];
      for (int j = 0; j <= 2 * K; ++j) acc += k[j] * row[j];
      t[static_cast<std::size_t>(r) * n_ + c] = acc;
    }
  g_.assign(static_cast<std::size_t>(n_) * n_, 0.0);
  for (int r = 0; r < n_; ++r)
    for (int j = 0; j <= 2 * K; ++j) {
      const double kj = k[j];
      const double* src = &t[static_cast<std::size_t>(r + j) * n_];
      double* dst = &g_[static_cast<std::size_t>(r) * n_];
      for (int c = 0; c < n_; ++c) dst[c] += kj * src[c];
    }
}

double GaussianField::value(double x, double y) const {
  const double fx = std::clamp((x + half_) / h_, 0.0, n_ - 1.0);
  const double fy = std::clamp((y + half_) / h_, 0.0, n_ - 1.0);
  const int c = std::min(static_cast<int>(fx), n_ - 2), r = std::min(static_cast<int>(fy), n_ - 2);
  const double ax = fx - c, ay = fy - r;
  auto at = [&](int rr, int cc) { return g_[static_cast<std::size_t>(rr) * n_ + cc]; };
  return (1 - ay) * ((1 - ax) * at(r, c) + ax * at(r, c + 1)) +
         ay * ((1 - ax) * at(r + 1, c) + ax * at(r + 1, c + 1));
}

// ---------------------------------------------------------------------------------------------

namespace {

// The cluster process of the header comment: fills `out` cluster by cluster (the last one cut
// short when `out` is full). a, b: the correlated and independent shares of sigma(x).
void draw_clusters(const KinematicSpec& k, double xi, double yi, double g, double a, double b,
                   double alpha, const std::vector<GaussianField>& field, std::mt19937_64& rng,
                   std::vector<Launch>& out) {
  if (!(k.cluster_grains > 0.0))
    throw InputError("kinematic: cluster_grains must be > 0 when cluster_angle is given");
  const LaunchLaw& law = k.law;
  const double s = k.fluctuation_ratio * std::sqrt(kPi / 2.0);
  const double sc = k.cluster_angle / (2.0 * kPi);  // the members' standard deviation (rad)
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::normal_distribution<double> nd(0.0, 1.0);
  std::poisson_distribution<long> members(k.cluster_grains);
  std::size_t placed = 0;
  for (long cluster = 0; placed < out.size(); ++cluster) {
    const double xc = launch_radius_quantile(law, u(rng));
    const double phic = -kPi + 2.0 * kPi * u(rng);
    // The cluster's own fluctuation (radial, azimuthal, vertical), shared by its members.
    const double sigma_c = s * launch_speed(law, xc, g) * b;
    const double fr = sigma_c * nd(rng), fa = sigma_c * nd(rng), fz = sigma_c * nd(rng);
    const long m = members(rng);
    for (long j = 0; j < m && placed < out.size(); ++j) {
      Launch& l = out[placed++];
      const double x = clamp_x(law, xc * (1.0 + sc * nd(rng)));
      const double phi = phic + sc * nd(rng);
      const double ex = std::cos(phi), ey = std::sin(phi);
      const double v = launch_speed(law, x, g), sigma = s * v;
      l.t = launch_time(law, x);
      l.position = {xi + x * ex, yi + x * ey, k.surface_z};
      double corr[3] = {0.0, 0.0, 0.0};
      if (a > 0.0)
        for (int c = 0; c < 3; ++c) corr[c] = sigma * a * field[c].value(x * ex, x * ey);
      const double vh = v * std::cos(alpha) + fr;  // radial, in the member's own frame
      l.velocity = {vh * ex - fa * ey + corr[0], vh * ey + fa * ex + corr[1],
                    v * std::sin(alpha) + fz + corr[2]};
      l.cluster = cluster;
    }
  }
}

}  // namespace

std::vector<double> cluster_spectrum(double grains, double pairs, double cluster_angle, int bins) {
  const int half = std::max(bins, 0) / 2;
  std::vector<double> p(static_cast<std::size_t>(half) + 1, 0.0);
  if (bins <= 0) return p;
  const double sc = cluster_angle / (2.0 * kPi);
  p[0] = grains * grains;
  for (int n = 1; n <= half; ++n) {
    const double x = kPi * n / bins;  // > 0: the box's sinc is finite
    const double sinc = std::sin(x) / x;
    p[static_cast<std::size_t>(n)] =
        grains + pairs * std::exp(-static_cast<double>(n) * n * sc * sc) * sinc * sinc;
  }
  return p;
}

std::vector<Launch> draw_launches(const KinematicSpec& k, double xi, double yi, const Vec3& gravity,
                                  std::uint64_t seed) {
  const double g = std::sqrt(gravity.x * gravity.x + gravity.y * gravity.y + gravity.z * gravity.z);
  const LaunchLaw& law = k.law;
  const double a2 = k.correlation_length > 0.0 ? std::clamp(k.correlated_fraction, 0.0, 1.0) : 0.0;
  const double a = std::sqrt(a2), b = std::sqrt(1.0 - a2);
  const double s = k.fluctuation_ratio * std::sqrt(kPi / 2.0);
  std::vector<GaussianField> field;
  if (a > 0.0)
    for (int c = 0; c < 3; ++c)
      field.emplace_back(law.crater_radius + k.correlation_length, k.correlation_length,
                         seed * 7919 + 101 + c);
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::normal_distribution<double> nd(0.0, 1.0);
  const double alpha = law.angle_deg * kPi / 180.0;
  std::vector<Launch> out(static_cast<std::size_t>(std::max(0L, k.grains)));
  if (k.cluster_angle > 0.0) {
    draw_clusters(k, xi, yi, g, a, b, alpha, field, rng, out);
  } else {
    for (Launch& l : out) {
      const double x = launch_radius_quantile(law, u(rng));
      const double phi = -kPi + 2.0 * kPi * u(rng);
      const double ex = std::cos(phi), ey = std::sin(phi);
      const double v = launch_speed(law, x, g), sigma = s * v;
      l.t = launch_time(law, x);
      l.position = {xi + x * ex, yi + x * ey, k.surface_z};
      double dv[3];
      for (int c = 0; c < 3; ++c) {
        const double corr = a > 0.0 ? field[c].value(x * ex, x * ey) : 0.0;
        dv[c] = sigma * (a * corr + b * nd(rng));
      }
      l.velocity = {v * std::cos(alpha) * ex + dv[0], v * std::cos(alpha) * ey + dv[1],
                    v * std::sin(alpha) + dv[2]};
    }
  }
  std::stable_sort(out.begin(), out.end(),
                   [](const Launch& p, const Launch& q) { return p.t < q.t; });
  return out;
}

void ballistic_state(const Launch& l, double t, double zs, const Vec3& gravity, Vec3& p, Vec3& v,
                     bool* landed) {
  const double g = -gravity.z;
  const Vec3& v0 = l.velocity;
  // Back on the surface after 2 v_z / g (at once when launched downward or without gravity up).
  const double flight = v0.z > 0.0 && g > 0.0 ? 2.0 * v0.z / g : (v0.z > 0.0 ? 1e300 : 0.0);
  const double dt = std::max(0.0, t - l.t);
  const bool down = dt >= flight;
  const double tt = down ? flight : dt;
  p = {l.position.x + v0.x * tt, l.position.y + v0.y * tt,
       down ? zs : l.position.z + v0.z * tt - 0.5 * g * tt * tt};
  v = down ? Vec3{} : Vec3{v0.x, v0.y, v0.z - g * tt};
  if (landed) *landed = down;
}

// ---------------------------------------------------------------------------------------------

namespace {

struct Clock {
  std::chrono::steady_clock::time_point t0 = std::chrono::steady_clock::now();
  double seconds() const {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }
};

// The dump's TIMESTEP in the kinematic mode: the time in units of this clock.
constexpr double kClock = 1e-6;

}  // namespace

SceneResult run_kinematic_scene(const Scene& sc, const RunOptions& ro) {
  return run_kinematic_launches(
      sc,
      draw_launches(sc.kinematic, sc.projectile.impact_x, sc.projectile.impact_y,
                    sc.system.gravity, sc.seed),
      ro);
}

SceneResult run_kinematic_launches(const Scene& sc, const std::vector<Launch>& launches,
                                   const RunOptions& ro, bool friction) {
  const KinematicSpec& k = sc.kinematic;
  SceneResult res;
  Clock clock;
  res.particles = static_cast<long>(launches.size());
  res.bed_top_z = k.surface_z;
  std::vector<double> times = sc.times_ms;
  if (times.empty()) times.push_back(0.0);
  if (ro.write_snapshots && !ro.out_dir.empty()) std::filesystem::create_directories(ro.out_dir);

  PhaseReport impact;
  impact.name = "impact";
  impact.time_step.dt = kClock;
  impact.time_step.limited_by = "given";
  impact.particles = res.particles;

  // Collisions: one System, gravity + contacts only, grains join as they launch, each once it is
  // clear of every grain already there (grains launched from one spot in one batch would overlap:
  // the later ones fly ballistically until they are clear).
  SystemOptions so = sc.system;
  so.effects = Effects{};
  so.effects.gravity = true;
  so.effects.friction = friction;
  std::optional<System> live;
  PhaseReport coll;
  coll.name = "collisions";
  double vmax = 0.5;
  for (const Launch& l : launches)
    vmax = std::max(vmax, std::sqrt(l.velocity.x * l.velocity.x + l.velocity.y * l.velocity.y +
                                    l.velocity.z * l.velocity.z));
  if (k.collisions) live.emplace(so, sc.materials, sc.box);
  std::vector<long> sys_id(launches.size(), -1);  // launch -> System id (-1: not joined)
  std::size_t next = 0;                           // launches before this have been considered
  std::vector<std::size_t> waiting;               // launched, not yet clear
  double t_sys = 0.0, t0 = 0.0;                   // System time = t0 + live->time()
  bool started = false;
  double psteps = 0.0;
  const double d2 = 4.0 * k.grain_radius * k.grain_radius;

  // Joins every launched grain that is clear; returns how many joined.
  auto join = [&](double t) {
    const double cell = 2.0 * k.grain_radius;
    std::unordered_map<std::int64_t, std::vector<Vec3>> grid;
    auto key = [&](long ix, long iy, long iz) {
      return (ix * 73856093LL) ^ (iy * 19349663LL) ^ (iz * 83492791LL);
    };
    auto put = [&](const Vec3& p) {
      grid[key(std::lround(std::floor(p.x / cell)), std::lround(std::floor(p.y / cell)),
               std::lround(std::floor(p.z / cell)))]
          .push_back(p);
    };
    for (std::size_t i = 0; i < live->size(); ++i) put(live->position(i));
    auto clear = [&](const Vec3& p) {
      const long ix = std::lround(std::floor(p.x / cell)), iy = std::lround(std::floor(p.y / cell)),
                 iz = std::lround(std::floor(p.z / cell));
      for (long a = -1; a <= 1; ++a)
        for (long b = -1; b <= 1; ++b)
          for (long c = -1; c <= 1; ++c) {
            auto it = grid.find(key(ix + a, iy + b, iz + c));
            if (it == grid.end()) continue;
            for (const Vec3& q : it->second)
              if ((p.x - q.x) * (p.x - q.x) + (p.y - q.y) * (p.y - q.y) +
                      (p.z - q.z) * (p.z - q.z) <
                  d2)
                return false;
          }
      return true;
    };
    while (next < launches.size() && launches[next].t <= t) waiting.push_back(next++);
    std::size_t added = 0;
    std::vector<std::size_t> still;
    for (std::size_t j : waiting) {
      Vec3 p, v;
      bool landed = false;
      ballistic_state(launches[j], t, k.surface_z, sc.system.gravity, p, v, &landed);
      if (landed) continue;  // down before it was clear: it lies where it landed, never joins
      if (!clear(p)) {
        still.push_back(j);
        continue;
      }
      sys_id[j] = static_cast<long>(live->size());
      live->add_particle(p, v, k.grain_radius, k.material, 1);
      put(p);
      ++added;
    }
    waiting.swap(still);
    return added;
  };

  for (double t_ms : times) {
    const double T = std::max(0.0, t_ms * 1e-3);
    if (live) {
      while (t_sys < T - (started ? 0.5 * live->dt() : 0.0)) {
        if (join(t_sys) > 0) {
          live->set_max_speed(vmax);
          const TimeStepReport rep = live->start();
          coll.time_step = rep;
          if (rep.refused) {
            res.status = "refused";
            res.message = rep.warnings.empty() ? "time step refused" : rep.warnings.back();
            return res;
          }
          if (!started) t0 = t_sys, started = true;
        }
        if (!started) {  // nothing in flight yet: on to the next launch (or the snapshot)
          t_sys = next < launches.size() ? std::min(T, std::max(t_sys, launches[next].t)) : T;
          if (next >= launches.size() || launches[next].t > T) break;
          continue;
        }
        const double t_next = std::min(T, t_sys + k.batch_s);
        const long n = std::max(1L, std::lround((t_next - t_sys) / live->dt()));
        live->run(n);
        coll.steps += n;
        psteps += static_cast<double>(n) * live->size();
        t_sys = t0 + live->time();
        if (live->diagnostics().nonfinite > 0) {
          res.status = "nonfinite";
          res.message = "a particle position became non-finite";
          return res;
        }
      }
    }
    // The snapshot: every grain launched by T, flying or landed, in launch order. With
    // collisions, at the System's time (within half a step of T).
    const double t_snap = live && started ? t_sys : T;
    System out(sc.system, sc.materials, sc.box);
    std::vector<std::size_t> index_of;
    if (live) {
      index_of.assign(live->size(), 0);
      for (std::size_t i = 0; i < live->size(); ++i) index_of[live->id(i)] = i;
    }
    for (std::size_t j = 0; j < launches.size() && launches[j].t <= t_snap; ++j) {
      Vec3 p, v;
      if (live && sys_id[j] >= 0) {
        const std::size_t i = index_of[static_cast<std::size_t>(sys_id[j])];
        p = live->position(i), v = live->velocity(i);
        if (p.z < k.surface_z) {
          // Landed since it last collided: back along its path to the surface, at rest there.
          const double g = -sc.system.gravity.z, h = k.surface_z - p.z;
          const double disc = std::sqrt(std::max(0.0, v.z * v.z - 2.0 * g * h));
          const double tau = g > 0.0 ? (-v.z - disc) / g : (v.z < 0.0 ? h / -v.z : 0.0);
          p = {p.x - v.x * std::max(0.0, tau), p.y - v.y * std::max(0.0, tau), k.surface_z};
          v = {};
        }
      } else {
        ballistic_state(launches[j], t_snap, k.surface_z, sc.system.gravity, p, v);
      }
      out.add_particle(p, v, k.grain_radius, k.material, 1);
    }
    const SnapshotInfo info =
        write_snapshot(sc, out, t_snap, std::lround(t_snap / kClock), k.surface_z, ro);
    if (ro.on_snapshot) ro.on_snapshot(info, out);
    res.snapshots.push_back(info);
  }
  impact.steps = std::lround(times.back() * 1e-3 / kClock);
  impact.simulated_s = std::max(0.0, times.back() * 1e-3);
  impact.wall_s = clock.seconds();
  if (live) {
    coll.particles = static_cast<long>(live->size());
    coll.simulated_s = t_sys - t0;
    coll.wall_s = live->diagnostics().wall_s;
    coll.particle_steps_per_s = coll.wall_s > 0.0 ? psteps / coll.wall_s : 0.0;
    res.diagnostics = live->diagnostics();
    impact.wall_s = std::max(0.0, impact.wall_s - coll.wall_s);  // phases' wall times add up
    res.phases.push_back(coll);
  }
  res.phases.push_back(impact);
  return res;
}

}  // namespace ejecta::dem
