// What the engine reports about a run: the phase's counts and extremes (diagnostics()), step
// lengths, energies, contacts and their forces, memory and list lengths.
#include "system_impl.hpp"

#include <algorithm>
#include <cmath>
#include <utility>

namespace ejecta::dem {

StepLengths step_lengths(const std::vector<StepChange>& history, long end_step, double current) {
  std::vector<std::pair<double, long>> taken;  // step length, steps taken at it
  for (std::size_t k = 0; k < history.size(); ++k) {
    const long until = k + 1 < history.size() ? history[k + 1].step : end_step;
    if (until > history[k].step) taken.push_back({history[k].dt, until - history[k].step});
  }
  StepLengths out{current, current, current};
  if (taken.empty()) return out;
  std::sort(taken.begin(), taken.end());
  long total = 0;
  for (const auto& [d, c] : taken) total += c;
  out.min = taken.front().first;
  out.max = taken.back().first;
  long seen = 0;
  for (const auto& [d, c] : taken)
    if ((seen += c) * 2 >= total) {
      out.median = d;
      break;
    }
  return out;
}

const Diagnostics& System::diagnostics() const {
  Impl& s = *impl_;
  // The phase's counts and extremes, afresh from the threads' at every call.
  s.diag.overlap_events = s.diag.supersonic_events = s.diag.fast_moves = s.diag.nonfinite = 0;
  s.diag.over_bound = 0;
  s.diag.worst_overlap = s.diag.fastest_approach = s.diag.worst_over_bound = 0.0;
  for (const ThreadData& T : s.td) {
    s.diag.overlap_events += T.overlap_events;
    s.diag.worst_overlap = std::max(s.diag.worst_overlap, T.worst_overlap);
    s.diag.supersonic_events += T.supersonic;
    s.diag.fastest_approach = std::max(s.diag.fastest_approach, T.fastest);
    s.diag.fast_moves += T.fast_moves;
    s.diag.nonfinite += T.nonfinite;
    s.diag.over_bound += T.over_bound;
    s.diag.worst_over_bound = std::max(s.diag.worst_over_bound, T.worst_over);
  }
  s.diag.dt_updates = s.dt_updates;
  const StepLengths l = step_lengths(s.dt_log, s.nstep, s.dt);
  s.diag.dt_min = l.min;
  s.diag.dt_median = l.median;
  s.diag.dt_max = l.max;
  if (s.sleeping()) {
    s.diag.asleep = s.diag.wakeups = s.diag.asleep_particle_steps = 0;
    for (const ThreadData& T : s.td) {
      s.diag.asleep += T.asleep;
      s.diag.wakeups += T.wakeups;
      s.diag.asleep_particle_steps += T.slept;
    }
  }
  return s.diag;
}

namespace {
template <class N>
double elastic_energy(const System::Impl& s, const std::vector<PairParam<N>>& pp) {
  double e = 0.0;
  for (const ThreadData& T : s.td) {
    for (std::size_t i = T.begin; i < T.end && !T.offsets.empty(); ++i) {
      const Hot& pi = s.hot[i];
      for (std::uint32_t k = T.offsets[i - T.begin]; k < T.offsets[i - T.begin + 1]; ++k) {
        const Hot& pj = s.hot[T.nbr[k]];
        const double dx = pi.x - pj.x, dy = pi.y - pj.y, dz = pi.z - pj.z;
        const double d = std::sqrt(dx * dx + dy * dy + dz * dz), rs = pi.r + pj.r;
        if (d >= rs) continue;
        const auto& P = pp[s.uniform ? 0 : s.mat[i] * s.nmat + s.mat[T.nbr[k]]];
        e += N::elastic_energy(P.n, rs - d, pi.r * pj.r / rs);
      }
    }
    for (const WallEntry& w : T.walls) {
      const Hot& p = s.hot[w.i];
      const double dist = wall_distance(p, w.w, s.box);
      if (dist >= p.r) continue;
      const auto& P = pp[s.uniform ? 0 : s.mat[w.i] * s.nmat + s.box.wall_material];
      e += N::elastic_energy(P.n, p.r - dist, p.r);
    }
  }
  return e;
}
}  // namespace

Energy System::energy() const {
  const Impl& s = *impl_;
  Energy e;
  for (std::size_t i = 0; i < s.n(); ++i) {
    const Vec3 v = velocity(i);
    const double m = 1.0 / s.hot[i].inv_m;
    e.kinetic += 0.5 * m * (v.x * v.x + v.y * v.y + v.z * v.z);
    if (s.friction()) {
      const Rot& w = s.rot[i];
      e.kinetic += 0.5 / w.inv_i * (w.x * w.x + w.y * w.y + w.z * w.z);
    }
    if (s.opt.effects.gravity)
      e.gravitational -= m * (s.opt.gravity.x * s.hot[i].x + s.opt.gravity.y * s.hot[i].y +
                              s.opt.gravity.z * s.hot[i].z);
  }
  if (s.started)
    e.elastic = s.opt.model == NormalModel::kHertz ? elastic_energy<HertzNormal>(s, s.hertz)
                                                   : elastic_energy<HookeNormal>(s, s.hooke);
  return e;
}

std::size_t System::contacts() const {
  const Impl& s = *impl_;
  std::size_t c = 0;
  for (const ThreadData& T : s.td)
    for (std::size_t i = T.begin; i < T.end && !T.offsets.empty(); ++i)
      for (std::uint32_t k = T.offsets[i - T.begin]; k < T.offsets[i - T.begin + 1]; ++k) {
        const Hot &pi = s.hot[i], &pj = s.hot[T.nbr[k]];
        const double dx = pi.x - pj.x, dy = pi.y - pj.y, dz = pi.z - pj.z;
        if (dx * dx + dy * dy + dz * dz < (pi.r + pj.r) * (pi.r + pj.r)) ++c;
      }
  return c;
}

namespace {
template <class N>
void sample_contacts(const System::Impl& s, const std::vector<PairParam<N>>& pp,
                     std::vector<ContactSample>& out) {
  for (const ThreadData& T : s.td) {
    for (std::size_t i = T.begin; i < T.end && !T.offsets.empty(); ++i) {
      const Hot& pi = s.hot[i];
      for (std::uint32_t k = T.offsets[i - T.begin]; k < T.offsets[i - T.begin + 1]; ++k) {
        const std::uint32_t j = T.nbr[k];
        const Hot& pj = s.hot[j];
        const double dx = pi.x - pj.x, dy = pi.y - pj.y, dz = pi.z - pj.z;
        const double d = std::sqrt(dx * dx + dy * dy + dz * dz), rs = pi.r + pj.r;
        if (d >= rs || !(d > 0.0)) continue;
        const auto& P = pp[s.uniform ? 0 : s.mat[i] * s.nmat + s.mat[j]];
        const double delta = rs - d, m_eff = 1.0 / (pi.inv_m + pj.inv_m);
        const Vec3 n{dx / d, dy / d, dz / d};
        const double a = pi.r - 0.5 * delta;  // from i's centre to the contact point
        out.push_back({i, static_cast<long>(j), {pi.x - a * n.x, pi.y - a * n.y, pi.z - a * n.z},
                       n, d, N::evaluate(P.n, delta, 0.0, m_eff, pi.r * pj.r / rs).fe});
      }
    }
    for (const WallEntry& w : T.walls) {
      const Hot& p = s.hot[w.i];
      const double dist = wall_distance(p, w.w, s.box);
      if (dist >= p.r) continue;
      const auto& P = pp[s.uniform ? 0 : s.mat[w.i] * s.nmat + s.box.wall_material];
      const Vec3 n = wall_normal(w.w);
      out.push_back({w.i, -1 - static_cast<long>(w.w),
                     {p.x - dist * n.x, p.y - dist * n.y, p.z - dist * n.z}, n, dist,
                     N::evaluate(P.n, p.r - dist, 0.0, 1.0 / p.inv_m, p.r).fe});
    }
  }
}
}  // namespace

std::vector<ContactSample> System::contact_samples() const {
  std::vector<ContactSample> out;
  const Impl& s = *impl_;
  if (!s.started) return out;
  if (s.opt.model == NormalModel::kHertz) sample_contacts<HertzNormal>(s, s.hertz, out);
  else sample_contacts<HookeNormal>(s, s.hooke, out);
  return out;
}

bool System::has_tangential_history() const {
  for (const ThreadData& T : impl_->td)
    if (T.hist.capacity() > 0 || T.wall_hist.capacity() > 0) return true;
  return !impl_->rot.empty() || !impl_->torque.empty();
}

std::size_t System::bytes_per_particle() const {
  const Impl& s = *impl_;
  if (s.n() == 0) return 0;
  std::size_t b = s.hot.capacity() * sizeof(Hot) + s.vh.capacity() * sizeof(Vec3) +
                  s.force.capacity() * sizeof(Vec3) + s.rot.capacity() * sizeof(Rot) +
                  s.torque.capacity() * sizeof(Vec3) + s.x_build.capacity() * sizeof(Vec3) +
                  s.half_skin.capacity() * sizeof(float) + s.ids.capacity() * 4 +
                  s.types.capacity() * 4 + s.mat.capacity() * 4 + s.state.capacity() +
                  s.marks.capacity() + s.calm.capacity() * 4 +
                  s.sleep_aux.capacity() * sizeof(SleepAux);
  for (const ThreadData& T : s.td)
    b += T.offsets.capacity() * 4 + T.nbr.capacity() * 4 + T.hist.capacity() * sizeof(Vec3) +
         T.walls.capacity() * sizeof(WallEntry) + T.wall_hist.capacity() * sizeof(Vec3) +
         T.remote.capacity() * sizeof(Remote);
  return b / s.n();
}

double System::mean_list_length() const {
  std::size_t k = 0;
  for (const ThreadData& T : impl_->td) k += T.nbr.size();
  return impl_->n() ? static_cast<double>(k) / impl_->n() : 0.0;
}

}  // namespace ejecta::dem
