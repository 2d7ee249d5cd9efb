#include "ejecta/dem/tradeoffs.hpp"

#include <malloc.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <random>

#include "ejecta/core/stats.hpp"
#include "ejecta/dem/contact.hpp"

namespace ejecta::dem {

namespace {

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

double norm(Vec3 v) {
  return std::sqrt(v.x * v.x + v.y * v.y + v.z * v.z);
}

double fastest(const System& s) {
  double v = 0.0;
  for (std::size_t i = 0; i < s.size(); ++i) v = std::max(v, norm(s.velocity(i)));
  return v;
}

// Heap in use (small chunks and mmapped blocks): an account independent of the engine's own.
double heap_in_use() {
  const struct mallinfo2 m = mallinfo2();
  return static_cast<double>(m.uordblks) + static_cast<double>(m.hblkhd);
}

struct OneCollision {
  double restitution = 0.0;
  double duration = 0.0;
  long steps = 0;
  double wall_s = 0.0;
  TimeStepReport report;
};

// Two grains approaching head-on, first touch `offset` of a step after the start.
OneCollision collide(const CollisionOptions& o, double offset) {
  SystemOptions so;
  so.model = o.model;
  so.max_speed = o.speed;
  so.steps_per_contact = o.steps_per_contact;
  so.dt = o.dt;
  so.threads = 1;
  const Material m = paper_grain(o.restitution);
  const double r = o.radius, v = o.speed;
  OneCollision c;
  double dt = o.dt;
  if (!(dt > 0.0)) {  // the step the engine would choose, to place the first touch
    System probe(so, {m}, Box{});
    probe.add_particle({-r - 1.0, 0, 0}, {}, r, 0, 1);
    probe.add_particle({r + 1.0, 0, 0}, {}, r, 0, 1);
    dt = probe.start().dt;
  }
  System s(so, {m}, Box{});
  const double gap = 1e-9 + offset * v * dt / 2;
  s.add_particle({-r - gap, 0, 0}, {v / 2, 0, 0}, r, 0, 1);
  s.add_particle({r + gap, 0, 0}, {-v / 2, 0, 0}, r, 0, 1);
  c.report = s.start();
  if (c.report.refused) return c;
  // First touch when the gap has closed (known). The contact ends when the clamped force
  // vanishes, before the grains part (the dashpot holds them back): the unclamped force of the
  // law (contact.hpp) is evaluated from the state after each step and its zero interpolated
  // between steps (Hertz: or the overlap's zero when that comes first): a sub-step duration.
  const double t_touch = 2.0 * gap / v;
  const double e_star = effective_youngs_modulus(m, m), m_eff = 0.5 * s.mass(0), r_eff = 0.5 * r;
  const HertzNormal::param_type hertz(e_star, effective_shear_modulus(m, m), m.restitution);
  const HookeNormal::param_type hooke(hooke_stiffness(e_star, r_eff, m_eff, o.speed), m.restitution,
                                      m.poisson_ratio);
  auto unclamped_force = [&](double delta, double vn) {
    const ContactForce f = o.model == NormalModel::kHertz
                               ? HertzNormal::evaluate(hertz, delta, vn, m_eff, r_eff)
                               : HookeNormal::evaluate(hooke, delta, vn, m_eff, r_eff);
    return f.fe + f.fd;
  };
  double t_end = 0.0, f_prev = 0.0, delta_prev = 0.0;
  bool touched = false;
  const auto t0 = std::chrono::steady_clock::now();
  for (long k = 0; k < 1000000; ++k) {
    s.step();
    const double delta = 2 * r - (s.position(1).x - s.position(0).x);
    const double vn = s.velocity(0).x - s.velocity(1).x;
    // Hooke's law continues linearly through delta = 0 (its dashpot is still there); Hertz's
    // force vanishes with the overlap.
    if (delta <= 0.0 && !(touched && o.model == NormalModel::kHooke && t_end == 0.0)) {
      if (touched) {
        if (t_end == 0.0) t_end = s.time() - s.dt() * -delta / std::max(delta_prev - delta, 1e-300);
        break;
      }
      continue;
    }
    const double f = unclamped_force(delta, vn);
    if (touched && f <= 0.0 && t_end == 0.0)
      t_end = s.time() - s.dt() * -f / std::max(f_prev - f, 1e-300);
    touched = true;
    f_prev = f;
    delta_prev = delta;
  }
  c.wall_s = seconds_since(t0);
  c.restitution = (s.velocity(1).x - s.velocity(0).x) / v;
  c.duration = t_end > 0.0 ? t_end - t_touch : 0.0;
  c.steps = s.steps();
  return c;
}

// Positions sorted by id (ids are unique but, after System::load, not necessarily 0 .. N-1).
std::vector<Vec3> positions_by_id(const System& s) {
  std::vector<std::pair<std::uint32_t, Vec3>> p(s.size());
  for (std::size_t i = 0; i < s.size(); ++i) p[i] = {s.id(i), s.position(i)};
  std::sort(p.begin(), p.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
  std::vector<Vec3> out(p.size());
  for (std::size_t i = 0; i < p.size(); ++i) out[i] = p[i].second;
  return out;
}

}  // namespace

Material paper_grain(double e) {
  Material m;  // the defaults are the paper's grain
  m.restitution = e;
  return m;
}

// --- time step -------------------------------------------------------------------------------

CollisionResult binary_collision(const CollisionOptions& o) {
  CollisionResult res;
  std::vector<double> walls;
  for (int rep = 0; rep < std::max(1, o.repeats); ++rep) {
    double wall = 0.0, err_sum = 0.0, err_max = 0.0, dur_max = 0.0;
    for (double offset : o.offsets) {
      const OneCollision c = collide(o, offset);
      if (c.report.refused) {
        res.refused = true;
        res.dt = c.report.dt;
        res.steps_per_contact = c.report.steps_per_contact;
        return res;
      }
      const double err = std::abs(c.restitution / o.restitution - 1.0);
      err_sum += err;
      err_max = std::max(err_max, err);
      if (c.report.contact_time > 0.0)
        dur_max = std::max(dur_max, std::abs(c.duration / c.report.contact_time - 1.0));
      wall += c.wall_s;
      res.dt = c.report.dt;
      res.steps_per_contact = c.report.steps_per_contact;
      res.steps = c.steps;
    }
    const double n = static_cast<double>(std::max<std::size_t>(1, o.offsets.size()));
    res.restitution_error_mean = err_sum / n;
    res.restitution_error_max = err_max;
    res.duration_error_max = dur_max;
    walls.push_back(wall / n);
  }
  res.wall_ms = 1e3 * median(walls);
  return res;
}

GasResult elastic_gas(const GasOptions& o) {
  GasResult res;
  std::vector<double> walls;
  for (int rep = 0; rep < std::max(1, o.repeats); ++rep) {
    SystemOptions so;
    so.model = o.model;
    so.effects.walls = true;
    so.max_speed = 2.0;  // the largest relative speed of two grains at |v_i| < 0.87 m/s
    so.steps_per_contact = o.steps_per_contact;
    so.dt = o.dt;
    so.threads = 1;
    Box box;
    const double spacing = 2.4e-3, r = 0.7e-3;
    box.lo = {0, 0, 0};
    box.hi = {o.side * spacing, o.side * spacing, o.side * spacing};
    System s(so, {paper_grain(1.0)}, box);
    std::mt19937_64 rng(o.seed);
    std::uniform_real_distribution<double> u(-0.5, 0.5);
    for (int i = 0; i < o.side; ++i)
      for (int j = 0; j < o.side; ++j)
        for (int k = 0; k < o.side; ++k)
          s.add_particle({(i + 0.5) * spacing, (j + 0.5) * spacing, (k + 0.5) * spacing},
                         {u(rng), u(rng), u(rng)}, r, 0, 1);
    const TimeStepReport ts = s.start();
    if (ts.refused) return res;
    const double e0 = s.energy().total();
    const long steps = std::max(1L, std::lround(o.contact_times * ts.contact_time / ts.dt));
    double worst = 0.0;
    long touching = 0;
    for (long n = 0; n < steps; ++n) {
      s.step();
      worst = std::max(worst, std::abs(s.energy().total() / e0 - 1.0));
      touching += static_cast<long>(s.contacts());
    }
    res.energy_error = worst;
    res.steps = steps;
    res.collisions =
        std::lround(static_cast<double>(touching) / std::max(1.0, ts.steps_per_contact));
    walls.push_back(s.diagnostics().wall_s);  // step() alone: the energy sampling is not the cost
  }
  res.wall_ms = 1e3 * median(walls);
  return res;
}

// --- Verlet skin -----------------------------------------------------------------------------

std::vector<SkinResult> skin_sweep(const Scene& scene, const std::filesystem::path& start_state,
                                   bool impact, const SkinOptions& o) {
  const double r = scene.bed.radius;
  auto run = [&](double skin_r, std::vector<Vec3>* final_positions) {
    Scene sc = scene;
    sc.system.skin = skin_r * r;
    sc.system.threads = o.threads;
    sc.system.reorder_every = o.reorder_every;
    System s = make_system(sc);
    s.load(start_state);
    double vmax = std::max(0.5, fastest(s));
    if (impact) {
      add_projectile(sc, s);
      vmax = std::max(vmax, norm(sc.projectile.velocity));
    }
    s.set_max_speed(vmax);
    SkinResult res;
    res.skin_over_radius = skin_r;
    const TimeStepReport ts = s.start();
    res.skin_used_over_radius = ts.skin / r;
    if (ts.refused) {
      res.refused = true;
      return res;
    }
    const long r0 = s.diagnostics().rebuilds;
    s.run(o.steps);
    res.rebuilds = s.diagnostics().rebuilds - r0;
    res.steps = o.steps;
    res.mean_list_length = s.mean_list_length();
    res.bytes_per_particle = s.bytes_per_particle();
    res.wall_ms = 1e3 * s.diagnostics().wall_s;
    if (final_positions) *final_positions = positions_by_id(s);
    return res;
  };
  std::vector<Vec3> reference;
  run(o.reference_over_radius, &reference);
  std::vector<SkinResult> out;
  for (double skin_r : o.skins_over_radius) {
    std::vector<Vec3> p;
    SkinResult res = run(skin_r, &p);
    if (!res.refused) {
      std::vector<double> walls{res.wall_ms};
      for (int rep = 1; rep < o.repeats; ++rep) walls.push_back(run(skin_r, nullptr).wall_ms);
      res.wall_ms = median(walls);
      double d = 0.0;
      for (std::size_t i = 0; i < p.size() && i < reference.size(); ++i) {
        const Vec3 a = p[i], b = reference[i];
        d = std::max(d, norm({a.x - b.x, a.y - b.y, a.z - b.z}));
      }
      res.max_position_difference = d / r;  // same state, same ids: the sizes agree
    }
    out.push_back(res);
  }
  return out;
}

// --- grain size ------------------------------------------------------------------------------

std::vector<ResolutionResult> resolution_sweep(const Scene& scene, const ResolutionOptions& o) {
  std::vector<ResolutionResult> out;
  const ProjectileSpec& p0 = scene.projectile;
  for (double r : o.radii) {
    Scene sc = scene;
    sc.box.lo = {-o.box_xy / 2, -o.box_xy / 2, 0.0};
    sc.box.hi = {o.box_xy / 2, o.box_xy / 2, scene.box.hi.z};
    sc.bed.radius = r;
    sc.bed.height = o.bed_height;
    sc.bed.count = 0;
    sc.bed.method = "pour";
    sc.bed.save.clear();
    sc.bed.settle_time = o.settle_time;
    sc.projectile.radius = o.projectile_radius;
    sc.projectile.grain_radius = r;
    // The clump's grains follow the bed's at the clump's mass.
    sc.projectile.grains =
        p0.grains <= 1 ? 1
                       : std::max(1L, std::lround(p0.grains * std::pow(p0.grain_radius / r, 3)));
    sc.system.threads = o.threads;
    sc.seed = o.seed;
    ResolutionResult res;
    res.radius = r;
    System s = make_system(sc);
    auto t0 = std::chrono::steady_clock::now();
    const PhaseReport settle = prepare_bed(sc, s, {}, nullptr);
    res.settle_ms = 1e3 * seconds_since(t0);
    res.settle_steps = settle.steps;
    res.bed_grains = static_cast<long>(s.size());
    const double t_release = s.time();
    double top_all = sc.box.lo.z;  // the highest grain anywhere: above it, a grain was thrown
    for (std::size_t i = 0; i < s.size(); ++i) top_all = std::max(top_all, s.position(i).z + r);
    const double bed_top = add_projectile(sc, s);
    res.projectile_grains = static_cast<long>(s.size()) - res.bed_grains;
    s.set_max_speed(std::max({norm(sc.projectile.velocity), 0.5, fastest(s)}));
    const TimeStepReport ts = s.start();
    if (ts.refused) {
      res.status = "refused";
      out.push_back(res);
      continue;
    }
    const long k0 = s.steps();
    t0 = std::chrono::steady_clock::now();
    while (s.time() < t_release + o.impact_time - 0.5 * s.dt()) {
      s.run(100);
      if (s.diagnostics().nonfinite > 0) break;
    }
    res.impact_ms = 1e3 * seconds_since(t0);
    res.impact_steps = s.steps() - k0;
    if (s.diagnostics().nonfinite > 0) {
      res.status = "nonfinite";
      out.push_back(res);
      continue;
    }
    // The surface is the top of the highest bed grain near the axis, not its centre.
    const double surface = bed_top + r;
    double mp = 0.0, mz = 0.0, ejected = 0.0;
    Vec3 mv;
    for (std::size_t i = 0; i < s.size(); ++i) {
      const double m = s.mass(i);
      const Vec3 x = s.position(i), v = s.velocity(i);
      if (s.type(i) == 2) {
        mp += m, mz += m * x.z;
        mv = {mv.x + m * v.x, mv.y + m * v.y, mv.z + m * v.z};
      } else if (x.z > top_all + o.ejecta_height) {
        ejected += m;
      }
    }
    if (mp > 0.0) {
      res.penetration = surface - mz / mp;
      res.projectile_speed = norm(mv) / mp;
      res.ejected_mass_fraction = ejected / mp;
    }
    out.push_back(res);
  }
  return out;
}

// --- sleeping --------------------------------------------------------------------------------

std::vector<SleepResult> sleep_sweep(const Scene& scene, const std::filesystem::path& start_state,
                                     const SleepOptions& o) {
  const double r = scene.bed.radius;
  struct Run {
    SleepResult res;
    std::vector<Vec3> positions;
    Vec3 projectile;
  };
  auto run = [&](double v_sleep) {
    Scene sc = scene;
    sc.system.sleep_speed = v_sleep;
    sc.system.sleep_steps = o.sleep_steps;
    sc.system.threads = o.threads;
    System s = make_system(sc);
    s.load(start_state);
    add_projectile(sc, s);
    s.set_max_speed(std::max({0.5, fastest(s), norm(sc.projectile.velocity)}));
    Run out;
    out.res.sleep_speed = v_sleep;
    if (s.start().refused) return out;
    s.run(o.steps);
    const Diagnostics& d = s.diagnostics();
    out.res.asleep_fraction = static_cast<double>(d.asleep_particle_steps) /
                              std::max(1.0, static_cast<double>(d.steps) * s.size());
    out.res.wakeups = d.wakeups;
    out.res.wall_ms = 1e3 * d.wall_s;
    out.positions = positions_by_id(s);
    double m = 0.0;
    for (std::size_t i = 0; i < s.size(); ++i) {
      if (s.type(i) != 2) continue;
      const Vec3 x = s.position(i);
      m += s.mass(i);
      out.projectile = {out.projectile.x + s.mass(i) * x.x, out.projectile.y + s.mass(i) * x.y,
                        out.projectile.z + s.mass(i) * x.z};
    }
    if (m > 0.0)
      out.projectile = {out.projectile.x / m, out.projectile.y / m, out.projectile.z / m};
    return out;
  };
  const Run reference = run(0.0);
  std::vector<SleepResult> results;
  for (double v : o.sleep_speeds) {
    Run a = run(v);
    std::vector<double> walls{a.res.wall_ms};
    for (int k = 1; k < o.repeats; ++k) walls.push_back(run(v).res.wall_ms);
    a.res.wall_ms = median(walls);
    const Vec3 dp{a.projectile.x - reference.projectile.x, a.projectile.y - reference.projectile.y,
                  a.projectile.z - reference.projectile.z};
    a.res.projectile_difference = norm(dp) / r;
    double sum = 0.0, worst = 0.0;
    const std::size_t n = std::min(a.positions.size(), reference.positions.size());
    for (std::size_t i = 0; i < n; ++i) {
      const Vec3 p = a.positions[i], q = reference.positions[i];
      const double d = norm({p.x - q.x, p.y - q.y, p.z - q.z});
      sum += d;
      worst = std::max(worst, d);
    }
    a.res.mean_position_difference = n ? sum / static_cast<double>(n) / r : 0.0;
    a.res.max_position_difference = worst / r;
    results.push_back(a.res);
  }
  return results;
}

// --- scaling ---------------------------------------------------------------------------------

std::vector<Vec3> lattice_bed(const Box& box, double radius, long count, std::uint64_t seed) {
  const double a = 1.996 * radius;
  const long nx = std::max(1L, static_cast<long>((box.hi.x - box.lo.x) / a));
  const long ny = std::max(1L, static_cast<long>((box.hi.y - box.lo.y) / a));
  // Centred in the box: the outermost grains touch the side walls only when the box is a whole
  // number of spacings wide.
  const double x0 = 0.5 * (box.lo.x + box.hi.x) - 0.5 * nx * a;
  const double y0 = 0.5 * (box.lo.y + box.hi.y) - 0.5 * ny * a;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> jitter(-0.005 * radius, 0.005 * radius);
  std::vector<Vec3> pos;
  pos.reserve(static_cast<std::size_t>(std::max(0L, count)));
  for (long k = 0; k < count; ++k) {
    const long z = k / (nx * ny), y = (k / nx) % ny, x = k % nx;
    pos.push_back({x0 + (x + 0.5) * a + jitter(rng), y0 + (y + 0.5) * a + jitter(rng),
                   box.lo.z + 0.998 * radius + z * a + jitter(rng)});
  }
  return pos;
}

DemScalingResult scaling_point(long particles, const ScalingOptions& o) {
  const double r = o.radius, a = 1.996 * r;
  const long layers = std::max(1, o.layers);
  const long side = std::max(
      1L, static_cast<long>(std::ceil(std::sqrt(static_cast<double>(particles) / layers))));
  Box box;
  box.lo = {-0.5 * side * a, -0.5 * side * a, 0.0};
  box.hi = {0.5 * side * a, 0.5 * side * a, (layers + 1) * a};
  const std::vector<Vec3> pos = lattice_bed(box, r, particles, o.seed);
  SystemOptions so;
  so.model = o.model;
  so.effects = {.gravity = true, .friction = true, .rolling = false, .walls = true};
  so.max_speed = 0.5;
  so.threads = o.threads;
  DemScalingResult res;
  res.particles = particles;
  std::vector<double> ns;
  for (int rep = 0; rep < std::max(1, o.repeats); ++rep) {
    const double heap0 = heap_in_use();
    {
      System s(so, {paper_grain(0.1)}, box);
      for (const Vec3& x : pos) s.add_particle(x, {}, r, 0, 1);
      s.start();
      s.run(o.steps);
      ns.push_back(1e9 * s.diagnostics().wall_s /
                   (static_cast<double>(o.steps) * static_cast<double>(particles)));
      if (rep == 0) {
        res.heap_bytes_per_particle = (heap_in_use() - heap0) / static_cast<double>(particles);
        res.bytes_per_particle = s.bytes_per_particle();
        res.mean_list_length = s.mean_list_length();
        res.contacts_per_particle = static_cast<double>(s.contacts()) / particles;
        res.rebuilds = s.diagnostics().rebuilds;
      }
    }
  }
  res.ns_per_particle_step = median(ns);
  return res;
}

}  // namespace ejecta::dem
