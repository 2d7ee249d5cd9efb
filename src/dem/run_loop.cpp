// The run: start() (parameters, lists, forces and the integrator's state, from scratch or a
// state file), step() and run() (fused parallel regions), velocity Verlet's kick and drift
// with the sleeping decisions, and quench().
#include "system_impl.hpp"

#include <omp.h>

#include <chrono>
#include <cmath>

#include "ejecta/core/error.hpp"

namespace ejecta::dem {

void System::Impl::kick_drift() {
#pragma omp parallel num_threads(nthreads)
  kick_drift_range(td[omp_get_thread_num()]);
}

// One range's kick and drift: it reads and writes only its own particles (and the forces of
// its own range, complete once merge_reactions has run for it).
void System::Impl::kick_drift_range(ThreadData& T) {
  const double fast2 = std::pow(opt.max_step_fraction, 2);
  const Vec3 g = opt.effects.gravity ? opt.gravity : Vec3{};
  const bool fric = friction();
  const bool sleep = sleeping();
  const double ss2 = opt.sleep_speed * opt.sleep_speed;
  const int sleep_steps = opt.sleep_steps;
  const double hbase = base_half_skin();
  const float* hs = half_skin.data();
  {
    double m1 = -hbase, m2 = -hbase;
    double lo[3] = {1e300, 1e300, 1e300}, hi[3] = {-1e300, -1e300, -1e300};
    auto displaced = [&](std::size_t i) {
      const double m[3] = {hot[i].x - x_build[i].x, hot[i].y - x_build[i].y,
                           hot[i].z - x_build[i].z};
      const double d2 = m[0] * m[0] + m[1] * m[1] + m[2] * m[2];
      keep_two_largest(m1, m2, std::sqrt(d2) - hs[i]);
      for (int a = 0; a < 3; ++a) lo[a] = std::min(lo[a], m[a]), hi[a] = std::max(hi[a], m[a]);
    };
    long fast = 0, bad = 0, asleep_now = 0;
    for (std::size_t i = T.begin; i < T.end; ++i) {
      if (sleep) {
        // Sleep decisions from the last force pass: a sleeper touched by a fast grain (or whose
        // force changed) wakes, at rest this step, with its whole force computed from the next
        // pass on; an awake grain calm for sleep_steps and touching nothing fast falls asleep.
        const bool hot_or_woken = marks[i] & (kMarkHot | kMarkWake);
        marks[i] &= static_cast<std::uint8_t>(~(kMarkHot | kMarkWake));
        state[i] &= static_cast<std::uint8_t>(~kChanged);
        if (state[i] & kAsleep) {
          if (hot_or_woken) {
            state[i] = kChanged;
            calm[i] = 0;
            ++T.wakeups;
          } else {
            ++asleep_now;
          }
          displaced(i);  // a sleeper keeps its displacement since the rebuild
          continue;
        }
        if (calm[i] >= sleep_steps && !hot_or_woken) {
          state[i] = kAsleep | kChanged;
          sleep_aux[i].fresh = 1;
          vh[i] = {};
          hot[i].vx = hot[i].vy = hot[i].vz = 0.0;
          if (fric) rot[i].x = rot[i].y = rot[i].z = 0.0;
          ++asleep_now;
          displaced(i);
          continue;
        }
      }
      Hot& p = hot[i];
      const double ax = force[i].x * p.inv_m + g.x, ay = force[i].y * p.inv_m + g.y,
                   az = force[i].z * p.inv_m + g.z;
      Vec3& v = vh[i];
      v.x += dt * ax;
      v.y += dt * ay;
      v.z += dt * az;
      p.x += dt * v.x;
      p.y += dt * v.y;
      p.z += dt * v.z;
      p.vx = v.x + 0.5 * dt * ax;
      p.vy = v.y + 0.5 * dt * ay;
      p.vz = v.z + 0.5 * dt * az;
      if (fric) {
        Rot& w = rot[i];
        w.x += dt * torque[i].x * w.inv_i;
        w.y += dt * torque[i].y * w.inv_i;
        w.z += dt * torque[i].z * w.inv_i;
      }
      displaced(i);
      const double step2 = (v.x * v.x + v.y * v.y + v.z * v.z) * dt * dt;
      if (step2 > fast2 * p.r * p.r) ++fast;
      if (!(std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z))) ++bad;
      if (sleep) {
        double s2 = p.vx * p.vx + p.vy * p.vy + p.vz * p.vz;
        if (fric)
          s2 += (rot[i].x * rot[i].x + rot[i].y * rot[i].y + rot[i].z * rot[i].z) * p.r * p.r;
        if (s2 < ss2) {
          ++calm[i];
          state[i] &= static_cast<std::uint8_t>(~kFast);
        } else {
          calm[i] = 0;
          state[i] |= kFast;
        }
      }
    }
    T.disp1 = m1, T.disp2 = m2;
    for (int a = 0; a < 3; ++a) T.disp_lo[a] = lo[a], T.disp_hi[a] = hi[a];
    T.asleep = asleep_now;
    T.slept += asleep_now;
    T.fast_moves += fast;
    T.nonfinite += bad;
  }
}

TimeStepReport System::start() {
  Impl& s = *impl_;
  TimeStepReport rep;
  if (s.n() == 0) {
    // Nothing to simulate is not an error: the inputs are checked, there is no time scale, and
    // step()/run() do nothing (time does not advance) until particles are added and start()
    // is called again.
    s.validate_inputs();
    rep.dt = s.opt.dt > 0.0 ? s.opt.dt : 0.0;
    rep.limited_by = "empty";
    rep.max_speed = s.opt.max_speed;
    rep.warnings.push_back("no particles: nothing to simulate");
    s.dt = rep.dt;
    s.td.clear();
    s.pending_from = 0;
    s.started = true;
    return rep;
  }
  if (s.n() >= kWallKey / 2) throw InputError("too many particles");
  s.derive_parameters(rep);
  if (rep.refused) return rep;
  const bool hertz = s.opt.model == NormalModel::kHertz;
  for (const bool speeds : {false, true})
    (speeds ? s.kernel_speeds : s.kernel) =
        hertz ? pick_kernel<HertzNormal>(s.opt.effects, s.sleeping(), speeds)
              : pick_kernel<HookeNormal>(s.opt.effects, s.sleeping(), speeds);
  // A start() begins a phase: its per-contact counts and their extremes count from here, so a
  // projectile's overlaps are not mixed with the bed's (the lifetime sums, steps, rebuilds and
  // wall time, go on).
  for (ThreadData& T : s.td) T.clear_counts();
  // Everything starts awake (a new projectile re-examines the whole bed), except in a restart at
  // the saved step of a file that kept the sleepers (below).
  if (s.sleeping()) {
    s.state.assign(s.n(), 0);
    s.marks.assign(s.n(), 0);
    s.calm.assign(s.n(), 0);
    s.sleep_aux.assign(s.n(), SleepAux{});
  }
  // Full-step velocities: from the integrator for particles already running, as given for new.
  std::vector<Vec3> vfull(s.n());
  for (std::size_t i = 0; i < s.n(); ++i) {
    if (s.started && i < s.pending_from) {
      const Vec3 a = s.accel(i);
      vfull[i] = {s.vh[i].x + 0.5 * s.dt * a.x, s.vh[i].y + 0.5 * s.dt * a.y,
                  s.vh[i].z + 0.5 * s.dt * a.z};
    } else {
      vfull[i] = s.vh[i];
    }
  }
  s.dt = rep.dt;
  s.v_start = rep.max_speed;
  s.rest_dt = rep.rest_dt;
  s.v_bound = rep.adaptive ? rep.max_speed : std::numeric_limits<double>::infinity();
  s.v_wall_bound = s.v_bound;
  // An adaptive run's state file goes on with its own step, speed bound and lists.
  const bool adaptive_restart = rep.adaptive && s.restart_v_bound > 0.0 &&
                                s.restart_vh.size() == s.n() && s.restart_xb.size() == s.n();
  if (adaptive_restart) {
    s.dt = s.restart_dt;
    s.v_bound = s.restart_v_bound;
    s.v_wall_bound = s.restart_v_wall_bound;
    s.v_start = s.restart_v_start;
  }
  for (std::size_t i = 0; i < s.n(); ++i) {
    s.hot[i].vx = vfull[i].x, s.hot[i].vy = vfull[i].y, s.hot[i].vz = vfull[i].z;
    s.vh[i] = vfull[i];
  }
  // A sleeper's saved force is partial: a file without its sleep state (or a system that does
  // not sleep) has it marked unknown, and restarts by recomputing the forces.
  bool exact = s.restart_vh.size() == s.n() && s.restart_dt == s.dt;
  for (std::size_t i = 0; exact && i < s.restart_f.size(); ++i)
    exact = std::isfinite(s.restart_f[i].x);
  if (exact) {  // a restart at the same step: the saved integrator state, in file order
    for (std::size_t i = 0; i < s.n(); ++i) {
      s.hot[i].vx = s.restart_vp[i].x, s.hot[i].vy = s.restart_vp[i].y;
      s.hot[i].vz = s.restart_vp[i].z;
      s.vh[i] = s.restart_vh[i];
    }
    if (s.sleeping() && s.restart_sleep.size() == s.n())  // before the lists: their costs
      for (std::size_t i = 0; i < s.n(); ++i) {
        const SleepRecord& g = s.restart_sleep[i];
        s.state[i] = g.state, s.marks[i] = g.marks, s.calm[i] = g.calm, s.sleep_aux[i] = g.aux;
      }
  }
  s.restart_sleep.clear();
  if (exact && s.restart_xb.size() == s.n()) {
    // The lists as saved: built at their reference positions (the adaptive step reads every
    // list pair, so the same pairs give the same steps; the rows' order is the force sums'),
    // then the particles put back.
    for (std::size_t i = 0; i < s.n(); ++i) {
      std::swap(s.hot[i].x, s.restart_xb[i].x);
      std::swap(s.hot[i].y, s.restart_xb[i].y);
      std::swap(s.hot[i].z, s.restart_xb[i].z);
    }
    // With their skins, when the base skin is the one they were built with (files before v6:
    // one skin for all, as they were built).
    if (s.restart_hs.size() == s.n() && s.restart_hb == s.base_half_skin())
      s.half_skin.assign(s.restart_hs.begin(), s.restart_hs.end());
    else
      s.half_skin.assign(s.n(), s.base_half_skin());
    s.rebuild(false, true);
    for (std::size_t i = 0; i < s.n(); ++i) {
      std::swap(s.hot[i].x, s.restart_xb[i].x);
      std::swap(s.hot[i].y, s.restart_xb[i].y);
      std::swap(s.hot[i].z, s.restart_xb[i].z);
    }
  } else {
    s.rebuild(s.opt.reorder_every > 0 && !exact);
  }
  s.restart_xb.clear();
  s.restart_hs.clear();
  s.restart_v_bound = 0.0;
  if (exact) {  // the forces of the saved instant (recomputing them would move the histories)
    s.force.assign(s.restart_f.begin(), s.restart_f.end());
    if (s.friction()) s.torque.assign(s.restart_t.begin(), s.restart_t.end());
    for (ThreadData& T : s.td) T.remote.clear();
  } else {
    s.advance_history = false;
    s.compute_forces();
    s.advance_history = true;
  }
  s.restart_vh.clear(), s.restart_vp.clear(), s.restart_f.clear(), s.restart_t.clear();
  if (!exact) {
    for (std::size_t i = 0; i < s.n(); ++i) {
      const Vec3 a = s.accel(i);
      s.vh[i] = {s.hot[i].vx - 0.5 * s.dt * a.x, s.hot[i].vy - 0.5 * s.dt * a.y,
                 s.hot[i].vz - 0.5 * s.dt * a.z};
    }
  }
  s.pending_from = s.n();
  s.started = true;
  s.rebuilt = false;
  for (ThreadData& T : s.td) T.speeds_taken = false;
  s.dt_updates = 0;
  s.dt_log.assign(1, {s.nstep, s.t, s.dt, rep.adaptive ? s.v_bound : rep.max_speed});
  return rep;
}

// The rest of a step whose kick and drift are done: the lists if they no longer hold, the forces,
// the clock, and the adaptive step when it is due.
void System::Impl::finish_step() {
  if (needs_rebuild()) {
    const bool reorder = opt.reorder_every > 0 && (diag.rebuilds % opt.reorder_every) == 0;
    const auto r0 = std::chrono::steady_clock::now();
    rebuild(reorder);
    rebuilt = true;
    diag.rebuild_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - r0).count();
  }
  compute_forces(adapt_due(1));  // this step ends with the adaptive update: it takes the speeds
  t += dt;
  ++nstep;
  ++diag.steps;
  adapt_if_due();
}

// The adaptive update, when this step ends with one; the rebuild it re-checks for is then seen.
void System::Impl::adapt_if_due() {
  if (!adapt_due()) return;
  adapt();
  rebuilt = false;
}

// Up to max_steps whole steps in one parallel region, two barriers each: after the drift (the
// forces read every position) and after the pair loops (reactions cross ranges); each range's
// merge of its reactions runs straight into its next kick and drift, which touch only that
// range. (step()'s separate regions meet five times a step.) It stops before a step that needs
// new lists (its kick and drift done: rebuild_due, finished by finish_step) and after a step
// that is due an adaptive update. The same operations in the same order as step(): bitwise the
// same results.
long System::Impl::run_fused(long max_steps, bool& rebuild_due) {
  long done = 0;
  bool due = false;
#pragma omp parallel num_threads(nthreads)
  {
    const int tid = omp_get_thread_num();
    ThreadData& T = td[tid];
    for (long k = 0;;) {
      kick_drift_range(T);
#pragma omp barrier
      if (needs_rebuild()) {  // every thread reads the same displacements: all stop here
        if (tid == 0) due = true, done = k;
        break;
      }
      // The step that ends the region with an adaptive update takes its speeds in the pass.
      (adapt_due(k + 1) && kernel_speeds ? kernel_speeds : kernel)(*this, T);
#pragma omp barrier
      merge_reactions(tid);
      ++k;
      if (k == max_steps || adapt_due(k)) {
        if (tid == 0) done = k;
        break;
      }
    }
  }
  rebuild_due = due;
  return done;
}

void System::step() {
  Impl& s = *impl_;
  if (!s.started || s.pending_from != s.n()) throw InputError("System::step() before start()");
  if (s.n() == 0) return;
  const auto t0 = std::chrono::steady_clock::now();
  s.kick_drift();
  s.finish_step();
  s.diag.wall_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// step() repeated, in fused regions (run_fused). A non-finite position stops the run at the
// next step whose index is a multiple of 256, as it always has: the regions end there.
void System::run(long steps) {
  Impl& s = *impl_;
  if (!s.started || s.pending_from != s.n()) throw InputError("System::run() before start()");
  if (s.n() == 0) return;
  const auto t0 = std::chrono::steady_clock::now();
  for (long k = 0; k < steps;) {
    const long check = (k + 255) / 256 * 256;  // the next step index checked for non-finite
    bool rebuild_due = false;
    const long done = s.run_fused(std::min(steps, check + 1) - k, rebuild_due);
    for (long q = 0; q < done; ++q) {
      s.t += s.dt;
      ++s.nstep;
      ++s.diag.steps;
    }
    k += done;
    if (rebuild_due) {
      s.finish_step();
      ++k;
    } else {
      s.adapt_if_due();
    }
    if (((k - 1) & 255) == 0 && diagnostics().nonfinite > 0) break;
  }
  s.diag.wall_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

void System::quench() {
  Impl& s = *impl_;
  for (std::size_t i = 0; i < s.n(); ++i) {
    s.vh[i] = {};
    s.hot[i].vx = s.hot[i].vy = s.hot[i].vz = 0.0;
  }
  for (Rot& w : s.rot) w.x = w.y = w.z = 0.0;
  // The half-step velocity that makes the full-step one zero now: v(t) = vh + a dt / 2 = 0.
  if (s.started)
    for (std::size_t i = 0; i < s.pending_from; ++i) {
      if (s.asleep(i)) continue;
      const Vec3 a = s.accel(i);
      s.vh[i] = {-0.5 * s.dt * a.x, -0.5 * s.dt * a.y, -0.5 * s.dt * a.z};
    }
}

}  // namespace ejecta::dem
