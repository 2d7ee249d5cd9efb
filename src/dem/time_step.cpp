// The time step: the contact parameters per material pair and start()'s rules for the step
// (derive_parameters, step_rules: contact duration, Rayleigh time, displacement per step),
// initial overlaps, and the adaptive step (adapt, change_dt).
#include "system_impl.hpp"

#include <omp.h>

#include <cmath>
#include <numbers>
#include <sstream>
#include <string>

#include "ejecta/core/error.hpp"

namespace ejecta::dem {

template <class N>
InitialOverlap System::Impl::initial_overlaps(const std::vector<PairParam<N>>& pp) const {
  InitialOverlap out;
  const std::size_t N_ = n();
  if (N_ == 0) return out;
  const CellGrid grid(hot, 2.0 * rmax);  // one largest diameter wide; pairs j > i
  std::vector<double> energy(N_, 0.0);
  auto note = [&](double delta, double rmin) {
    out.worst = std::max(out.worst, delta / rmin);
    if (delta > opt.overlap_warning * rmin) ++out.beyond;
  };
  for (std::size_t i = 0; i < N_; ++i) {
    const Hot& pi = hot[i];
    grid.for_each_near(pi, [&](std::uint32_t j) {
      if (j <= i) return;
      const Hot& pj = hot[j];
      const double dx = pi.x - pj.x, dy = pi.y - pj.y, dz = pi.z - pj.z;
      const double rs = pi.r + pj.r, d2 = dx * dx + dy * dy + dz * dz;
      if (d2 >= rs * rs) return;
      const double delta = rs - std::sqrt(d2);
      const auto& P = pp[uniform ? 0 : mat[i] * nmat + mat[j]];
      const double e = N::elastic_energy(P.n, delta, pi.r * pj.r / rs);
      energy[i] += e;
      energy[j] += e;
      note(delta, std::min(pi.r, pj.r));
    });
    if (opt.effects.walls) {
      const double dist[5] = {pi.z - box.lo.z, pi.x - box.lo.x, box.hi.x - pi.x, pi.y - box.lo.y,
                              box.hi.y - pi.y};
      for (double d : dist) {
        if (d >= pi.r) continue;
        const auto& P = pp[uniform ? 0 : mat[i] * nmat + box.wall_material];
        energy[i] += N::elastic_energy(P.n, pi.r - d, pi.r);
        note(pi.r - d, pi.r);
      }
    }
  }
  for (std::size_t i = 0; i < N_; ++i)
    out.release_speed = std::max(out.release_speed, std::sqrt(4.0 * energy[i] * hot[i].inv_m));
  return out;
}

InitialOverlap System::Impl::initial_overlaps() const {
  return opt.model == NormalModel::kHertz ? initial_overlaps<HertzNormal>(hertz)
                                          : initial_overlaps<HookeNormal>(hooke);
}

void System::Impl::validate_inputs() const {
  for (int a = 0; a < nmat; ++a) {
    const std::string err = validate(mats[a]);
    if (!err.empty()) throw InputError("material '" + mats[a].name + "': " + err);
  }
  if (box.wall_material < 0 || box.wall_material >= nmat)
    throw InputError("box wall material index out of range");
}

void System::Impl::derive_parameters(TimeStepReport& rep) {
  validate_inputs();
  // Nominal (mean) and smallest radius per material among the particles present.
  std::vector<double> rsum(nmat, 0.0), rmin_m(nmat, 1e300);
  std::vector<long> count(nmat, 0);
  rmax = 0.0;
  double rmin = 1e300;
  for (std::size_t i = 0; i < n(); ++i) {
    rsum[mat[i]] += hot[i].r;
    rmin_m[mat[i]] = std::min(rmin_m[mat[i]], hot[i].r);
    ++count[mat[i]];
    rmax = std::max(rmax, hot[i].r);
    rmin = std::min(rmin, hot[i].r);
  }
  // The speed the time step is set for: the scene's, raised to the fastest particle present (a
  // projectile launched faster than max_speed adapts the step instead of tunnelling) and, below,
  // to the speed at which initial overlaps release their elastic energy.
  double vfast2 = 0.0;
  for (const Hot& p : hot) vfast2 = std::max(vfast2, p.vx * p.vx + p.vy * p.vy + p.vz * p.vz);
  const double vfast = std::sqrt(vfast2);
  double vmax = std::max({opt.max_speed, 1e-6, vfast});
  if (vfast > opt.max_speed) {
    std::ostringstream w;
    w << "a particle moves at " << vfast << " m/s, faster than max_speed " << opt.max_speed
      << " m/s: the time step is set for " << vfast << " m/s";
    rep.warnings.push_back(w.str());
  }
  for (int a = 0; a < nmat; ++a)
    if (mats[a].restitution < kMinRestitution)
      rep.warnings.push_back("material '" + mats[a].name + "': restitution " +
                             std::to_string(mats[a].restitution) + " is simulated as " +
                             std::to_string(kMinRestitution) +
                             ", the clamped dashpot's limit (grains part at <= 0.1% of their "
                             "approach speed)");

  // Parameters are uniform when every material has the same contact properties.
  uniform = true;
  for (int a = 1; a < nmat; ++a) {
    const Material &m0 = mats[0], &ma = mats[a];
    if (ma.youngs_modulus != m0.youngs_modulus || ma.poisson_ratio != m0.poisson_ratio ||
        ma.restitution != m0.restitution || ma.friction != m0.friction ||
        ma.rolling_friction != m0.rolling_friction ||
        ma.cohesion_energy_density != m0.cohesion_energy_density ||
        (opt.model == NormalModel::kHooke && ma.density != m0.density))
      uniform = false;
  }
  const int np = uniform ? 1 : nmat * nmat;
  hertz.assign(np, {});
  hooke.assign(np, {});
  auto nominal_r = [&](int a) { return count[a] ? rsum[a] / count[a] : rmax; };
  auto mass_of = [&](int a, double r) {
    return mats[a].density * 4.0 / 3.0 * std::numbers::pi * r * r * r;
  };
  // Hooke's stiffness is set for the nominal (mean-radius) pair; walls use the same.
  auto pair_mass_radius = [&](int a, int b, double& m_eff, double& r_eff) {
    const double ra = nominal_r(a), rb = nominal_r(b);
    const double ma_ = mass_of(a, ra), mb_ = mass_of(b, rb);
    m_eff = ma_ * mb_ / (ma_ + mb_), r_eff = ra * rb / (ra + rb);
  };
  auto hooke_k = [&](int a, int b, double vc) {
    double m_eff, r_eff;
    pair_mass_radius(a, b, m_eff, r_eff);
    return hooke_stiffness(effective_youngs_modulus(mats[a], mats[b]), r_eff, m_eff, vc);
  };
  for (int a = 0; a < nmat; ++a) {
    for (int b = 0; b < nmat; ++b) {
      if (uniform && (a != 0 || b != 0)) continue;
      const Material &ma = mats[a], &mb = mats[b];
      const double e = std::min(ma.restitution, mb.restitution);
      const double e_star = effective_youngs_modulus(ma, mb);
      const double g_star = effective_shear_modulus(ma, mb);
      const double bar = std::min(bar_wave_speed(ma), bar_wave_speed(mb));
      const int k = uniform ? 0 : a * nmat + b;
      const double vc = opt.hooke_characteristic_speed > 0.0 ? opt.hooke_characteristic_speed
                                                            : vmax;
      const double coh = std::min(ma.cohesion_energy_density, mb.cohesion_energy_density);
      hertz[k] = {HertzNormal::param_type(e_star, g_star, e), std::min(ma.friction, mb.friction),
                  std::min(ma.rolling_friction, mb.rolling_friction), bar, coh};
      hooke[k] = {HookeNormal::param_type(hooke_k(a, b, vc), e,
                                          0.5 * (ma.poisson_ratio + mb.poisson_ratio)),
                  std::min(ma.friction, mb.friction),
                  std::min(ma.rolling_friction, mb.rolling_friction), bar, coh};
    }
  }

  // Initial overlaps (grains placed overlapping, a grain pushed into a corner) store elastic
  // energy that turns into speed on the first steps: the step is set for that speed too, so the
  // release stays resolved and the kinetic energy stays bounded by what was stored. (Hooke's
  // stiffness grows with the speed it is set for: a few fixed-point passes, ~v^0.2.)
  InitialOverlap ov = initial_overlaps();
  for (int pass = 0; pass < 20 && ov.release_speed > 1.001 * vmax; ++pass) {
    vmax = ov.release_speed;
    if (opt.model != NormalModel::kHooke || opt.hooke_characteristic_speed > 0.0) break;
    for (int a = 0; a < nmat; ++a)
      for (int b = 0; b < nmat; ++b)
        if (!uniform || (a == 0 && b == 0))
          hooke[uniform ? 0 : a * nmat + b].n.k = hooke_k(a, b, vmax);
    ov = initial_overlaps();
  }
  rep.release_speed = ov.release_speed;
  rep.initial_overlap = ov.worst;
  if (ov.worst > opt.overlap_warning) {
    std::ostringstream w;
    w << ov.beyond << " initial overlaps beyond " << opt.overlap_warning << " R (worst "
      << ov.worst << " R) release their elastic energy at up to " << ov.release_speed
      << " m/s: the time step is set for " << vmax << " m/s";
    rep.warnings.push_back(w.str());
  }
  rep.max_speed = vmax;

  // Time scales for the pairs present (grain-grain, and grain-wall which is longer), kept for
  // step_rules (start() now, the adaptive step later).
  scales.clear();
  // The contact law's part of a scale, from the parameters of pair k, for the pair's m* and R*.
  auto add_scale = [&](PairScale sc, int k) {
    sc.hertz = opt.model == NormalModel::kHertz;
    if (sc.hertz) {
      const auto& p = hertz[k].n;
      const ClampedContact cc = hertz_clamped_contact(p.damping);
      sc.duration = cc.duration, sc.overlap = cc.max_overlap;
      sc.k_hertz_r = p.k_hertz * std::sqrt(sc.r_eff);
    } else {
      const auto& p = hooke[k].n;
      const ClampedContact cc = hooke_clamped_contact(p.damping_ratio);
      sc.duration = cc.duration, sc.overlap = cc.max_overlap;
      sc.w0 = std::sqrt(p.k / sc.m_eff);
    }
    scales.push_back(sc);
  };
  double bar_min = 1e300;
  for (int a = 0; a < nmat; ++a) {
    for (int b = 0; b < nmat; ++b) {
      if (!count[a] || !count[b]) continue;
      const Material &ma = mats[a], &mb = mats[b];
      const int k = pair_index(a, b);
      const double ra = nominal_r(a), rb = nominal_r(b);
      PairScale sc;
      pair_mass_radius(a, b, sc.m_eff, sc.r_eff);
      sc.e_star = effective_youngs_modulus(ma, mb);
      sc.r_small = std::min(ra, rb);
      sc.size = std::min(1.0, rmin_m[a] / ra);  // contact time scales with R at fixed material
      add_scale(sc, k);
      bar_min = std::min(bar_min, std::min(bar_wave_speed(ma), bar_wave_speed(mb)));
    }
  }
  // And each material present against the walls: the force law of the wall loop, m* = m and
  // R* = R of a grain of nominal radius.
  for (int a = 0; a < nmat && opt.effects.walls; ++a) {
    if (!count[a]) continue;
    const int k = pair_index(a, box.wall_material);
    PairScale sc;
    sc.wall = true;
    sc.r_eff = sc.r_small = nominal_r(a);
    sc.m_eff = mass_of(a, sc.r_eff);
    sc.e_star = effective_youngs_modulus(mats[a], mats[box.wall_material]);
    sc.size = std::min(1.0, rmin_m[a] / sc.r_eff);
    add_scale(sc, k);
  }
  double tr = 1e300;
  for (int a = 0; a < nmat; ++a)
    if (count[a]) tr = std::min(tr, rayleigh_time(mats[a], rmin_m[a]));
  rayleigh_min = tr;
  this->rmin = rmin;

  const StepRules rules = step_rules(vmax, vmax, vmax);
  const double overlap_max = rules.overlap;
  rep.contact_time = rules.contact_time;
  rep.hertz_elastic_time = rules.hertz_time;
  rep.rayleigh_time = tr;
  rep.bar_wave_speed = bar_min;
  rep.max_overlap_estimate = overlap_max;
  if (opt.dt > 0.0) {
    rep.dt = opt.dt;
    rep.limited_by = "given";
  } else {
    rep.dt = rules.dt;
    rep.limited_by = rules.limited_by;
  }
  rep.steps_per_contact = rules.contact_time / rep.dt;
  rep.max_step_over_radius = vmax * rep.dt / rmin;
  rep.adaptive = adaptive_on();
  if (rep.adaptive) {
    const double v0 = std::max(opt.adapt_min_speed, 1e-6);
    rep.rest_dt = std::max(rep.dt, step_rules(v0, v0, v0).dt);
  }
  skin = opt.skin > 0.0 ? opt.skin : std::max(0.3 * rmax, 2.5 * vmax * rep.dt);
  rep.skin = skin;

  std::ostringstream w;
  if (vmax > bar_min) {
    w << "speed " << vmax << " m/s exceeds the bar-wave speed " << bar_min
      << " m/s: soft-sphere contacts are outside their validity (overlaps ~"
      << overlap_max << " R)";
    rep.warnings.push_back(w.str());
    w.str("");
  }
  if (overlap_max > opt.overlap_warning) {
    w << "predicted peak overlap " << overlap_max << " R at " << vmax
      << " m/s exceeds the warning level " << opt.overlap_warning << " R";
    rep.warnings.push_back(w.str());
    w.str("");
  }
  if (rep.steps_per_contact < 5.0 || rep.max_step_over_radius > 0.5 ||
      vmax * rep.dt > 0.5 * skin) {
    w << "time step " << rep.dt << " s would let grains tunnel (" << rep.steps_per_contact
      << " steps per contact, " << rep.max_step_over_radius << " R per step at " << vmax
      << " m/s)";
    rep.warnings.push_back(w.str());
    rep.refused = true;
  }
}

StepRules System::Impl::step_rules(double v_contact, double v_wall, double v_move) const {
  StepRules r;
  r.contact_time = r.hertz_time = 1e300;
  for (const PairScale& p : scales) {
    const double v = p.wall ? v_wall : v_contact;
    double tc;
    if (p.hertz) {
      const double T = hertz_time_unit(p.k_hertz_r, p.m_eff, v);
      tc = p.duration * T;
      r.overlap = std::max(r.overlap, p.overlap * v * T / p.r_small);
    } else {
      tc = p.duration / p.w0;
      r.overlap = std::max(r.overlap, p.overlap * v / p.w0 / p.r_small);
    }
    if (tc * p.size < r.contact_time) r.contact_time = tc * p.size, r.by_wall = p.wall;
    r.hertz_time =
        std::min(r.hertz_time, hertz_elastic_contact_time(p.e_star, p.r_eff, p.m_eff, v) * p.size);
  }
  r.dt_contact = r.contact_time / opt.steps_per_contact;
  r.dt_rayleigh = opt.rayleigh_fraction * rayleigh_min;
  r.dt_move = opt.max_step_fraction * rmin / v_move;
  r.dt = r.dt_contact;
  if (r.dt_rayleigh < r.dt) r.dt = r.dt_rayleigh, r.limited_by = "rayleigh";
  if (r.dt_move < r.dt) r.dt = r.dt_move, r.limited_by = "displacement";
  return r;
}

// Changes the step at the current instant keeping positions and full-step velocities:
// v(t) = vh + a dt / 2 before and after, so the next kick takes the old half-step's velocity
// to t + dt'/2 with the new step (velocity Verlet with a variable step).
void System::Impl::change_dt(double new_dt) {
  for (std::size_t i = 0; i < pending_from; ++i) {
    if (asleep(i)) continue;  // at rest
    const Vec3 a = accel(i);
    vh[i].x += 0.5 * (dt - new_dt) * a.x;
    vh[i].y += 0.5 * (dt - new_dt) * a.y;
    vh[i].z += 0.5 * (dt - new_dt) * a.z;
  }
  dt = new_dt;
}

namespace {
// The adaptive step's speeds over one thread's range: the fastest relative approach possible
// among its list pairs (|v_i - v_j|, and for a touching pair the speed its stored elastic energy
// releases: |v|^2 + 2 E / m*), the fastest normal speed of its wall entries (|v . n|: a flat wall
// is closed in on along its normal alone; touching, raised the same way), and the fastest grain. A
// pair of sleepers is frozen and releases nothing until one of them wakes, which the next update
// sees. Where nothing sleeps the pair loop takes the same values in the step before the update
// (force_kernel's kSpeeds), and adapt() uses those.
template <class N>
void range_speeds(const System::Impl& s, const std::vector<PairParam<N>>& pp, ThreadData& T) {
  double vrel2 = 0.0, vwall2 = 0.0, vabs2 = 0.0;
  const std::uint8_t* st = s.sleeping() ? s.state.data() : nullptr;
  for (std::size_t i = T.begin; i < T.end; ++i) {
    const Hot& pi = s.hot[i];
    vabs2 = std::max(vabs2, pi.vx * pi.vx + pi.vy * pi.vy + pi.vz * pi.vz);
    const bool sleeper = st && (st[i] & kAsleep);
    for (std::uint32_t k = T.offsets[i - T.begin]; k < T.offsets[i - T.begin + 1]; ++k) {
      if (sleeper && (st[T.nbr[k]] & kAsleep)) continue;
      const Hot& pj = s.hot[T.nbr[k]];
      const double vx = pi.vx - pj.vx, vy = pi.vy - pj.vy, vz = pi.vz - pj.vz;
      double v2 = vx * vx + vy * vy + vz * vz;
      const double dx = pi.x - pj.x, dy = pi.y - pj.y, dz = pi.z - pj.z;
      const double rs = pi.r + pj.r, d2 = dx * dx + dy * dy + dz * dz;
      if (d2 < rs * rs) {
        const auto& P = pp[s.uniform ? 0 : s.mat[i] * s.nmat + s.mat[T.nbr[k]]];
        const double m_eff = 1.0 / (pi.inv_m + pj.inv_m);
        v2 = touching_pair_speed2<N>(P.n, v2, rs - std::sqrt(d2), pi.r * pj.r / rs, m_eff);
      }
      vrel2 = std::max(vrel2, v2);
    }
  }
  for (const WallEntry& w : T.walls) {
    const Hot& p = s.hot[w.i];
    double v2 = wall_normal_speed2(p, w.w);
    const double dist = wall_distance(p, w.w, s.box);
    if (dist < p.r) {
      const auto& P = pp[s.uniform ? 0 : s.mat[w.i] * s.nmat + s.box.wall_material];
      v2 = touching_wall_speed2<N>(P.n, v2, p.r - dist, p.r, p.inv_m);
    }
    vwall2 = std::max(vwall2, v2);
  }
  T.vrel2 = vrel2;
  T.vwall2 = vwall2;
  T.vabs2 = vabs2;
}
}  // namespace

void System::Impl::adapt() {
  // The speeds, from the pair loop that just ran if it took them (kernel_speeds), else a scan.
  bool taken = true;
  for (const ThreadData& T : td) taken = taken && T.speeds_taken;
  if (!taken) {
    const bool hz = opt.model == NormalModel::kHertz;
#pragma omp parallel num_threads(nthreads)
    {
      ThreadData& T = td[omp_get_thread_num()];
      if (hz)
        range_speeds<HertzNormal>(*this, hertz, T);
      else
        range_speeds<HookeNormal>(*this, hooke, T);
    }
  }
  double vrel2 = 0.0, vwall2 = 0.0, vabs2 = 0.0;
  for (const ThreadData& T : td) {
    vrel2 = std::max(vrel2, T.vrel2);
    vwall2 = std::max(vwall2, T.vwall2);
    vabs2 = std::max(vabs2, T.vabs2);
  }
  // Contacts: the margin, capped at the speed start() set the step for (or the measured one, if
  // faster). Displacement: the full margin, so a grain must double its speed between two
  // updates to move more than max_step_fraction R in a step (Diagnostics::fast_moves).
  auto contact_speed = [&](double v2) {
    const double v = std::sqrt(v2);
    return std::max(opt.adapt_min_speed, std::min(opt.adapt_margin * v, std::max(v_start, v)));
  };
  const double vc = contact_speed(vrel2), vw = contact_speed(vwall2);
  const double vm = std::max(opt.adapt_min_speed, opt.adapt_margin * std::sqrt(vabs2));
  const StepRules rules = step_rules(vc, vw, vm);
  const double want = std::min(rules.dt, rest_dt);
  const double next = std::min(want, opt.adapt_growth * dt);
  ++dt_updates;
  v_bound = vc;
  v_wall_bound = vw;
  if (next != dt) {
    change_dt(next);
    dt_log.push_back({nstep, t, dt, rules.by_wall ? vw : vc});
  }
}

void System::set_time_step(double dt) {
  Impl& s = *impl_;
  if (!(dt > 0.0)) throw InputError("time step must be > 0");
  s.change_dt(dt);
  if (s.started) s.dt_log.push_back({s.nstep, s.t, dt, 0.0});
}

void System::set_max_speed(double v) { impl_->opt.max_speed = v; }

void System::set_steps_per_contact(double n) {
  if (!(n > 0.0 && std::isfinite(n))) throw InputError("steps_per_contact must be > 0");
  impl_->opt.steps_per_contact = n;
}

}  // namespace ejecta::dem
