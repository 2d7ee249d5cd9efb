// The state file: exact positions, velocities, integrator state and histories for a restart.
#include "system_impl.hpp"

#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <string>

#include "ejecta/core/error.hpp"

namespace ejecta::dem {

// Restart files: a header, then per particle id, type, material, x, r, full velocity, omega;
// then the carried tangential histories; then (version 4) a flag: 1 the adaptive step's state
// (the speed bound, start()'s speed and the lists' reference positions), (version 5) 2 the
// lists' reference positions alone (a fixed step): a restart rebuilds the very lists the run
// had, whose rows (ordered by gap when built) set the order of the force sums; then (version 7)
// a flag: 1 each particle's sleeping state follows, so that a sleeping run goes on with the same
// sleepers (without it a restart wakes every grain); (version 8) the adaptive step's state holds
// its speed bound at the walls after the one between grains.

namespace {
constexpr char kMagic[8] = {'E', 'J', 'D', 'E', 'M', '0', '0', '8'};
constexpr char kMagic7[8] = {'E', 'J', 'D', 'E', 'M', '0', '0', '7'};  // read: one speed bound
constexpr char kMagic6[8] = {'E', 'J', 'D', 'E', 'M', '0', '0', '6'};  // read: no sleep state
constexpr char kMagic5[8] = {'E', 'J', 'D', 'E', 'M', '0', '0', '5'};  // read: one skin for all
constexpr char kMagic4[8] = {'E', 'J', 'D', 'E', 'M', '0', '0', '4'};  // read: no list-only flag
constexpr char kMagic3[8] = {'E', 'J', 'D', 'E', 'M', '0', '0', '3'};  // read: no adaptive state
template <class T>
void put(std::ostream& os, const T& v) {
  os.write(reinterpret_cast<const char*>(&v), sizeof(T));
}
template <class T>
bool get(std::istream& is, T& v) {
  return static_cast<bool>(is.read(reinterpret_cast<char*>(&v), sizeof(T)));
}
}  // namespace

void System::save(const std::filesystem::path& file) const {
  const Impl& s = *impl_;
  const std::filesystem::path tmp = file.string() + ".tmp";
  {
    std::ofstream os(tmp, std::ios::binary);
    if (!os) throw InputError(file.string() + ": cannot write");
    os.write(kMagic, 8);
    const std::uint64_t n = s.n();
    const bool sleep = s.started && s.sleeping() && s.pending_from == s.n();
    put(os, n);
    put(os, s.t);
    put(os, s.dt);
    put(os, s.nstep);
    put(os, static_cast<std::int32_t>(s.nmat));
    put(os, static_cast<std::uint8_t>(s.friction()));
    for (std::size_t i = 0; i < s.n(); ++i) {
      const Vec3 v = velocity(i), w = angular_velocity(i);
      put(os, s.ids[i]);
      put(os, s.types[i]);
      put(os, s.mat[i]);
      // Full-step velocity, then the integrator's own half-step and predicted velocities so that
      // a restart with the same time step continues the very same trajectory.
      const bool run = s.started && i < s.pending_from;
      const Vec3 h = run ? s.vh[i] : v;
      const Vec3 pv = run ? Vec3{s.hot[i].vx, s.hot[i].vy, s.hot[i].vz} : v;
      const double unknown = std::numeric_limits<double>::quiet_NaN();
      // A sleeper's force is its awake neighbours' alone: of use only with its sleep state.
      const Vec3 f = !run                     ? Vec3{}
                     : s.asleep(i) && !sleep ? Vec3{unknown, unknown, unknown}
                                             : s.force[i];
      const Vec3 tq = run && s.friction() ? s.torque[i] : Vec3{};
      const double rec[22] = {s.hot[i].x, s.hot[i].y, s.hot[i].z, s.hot[i].r, v.x,  v.y,
                              v.z,        w.x,        w.y,        w.z,        h.x,  h.y,
                              h.z,        pv.x,       pv.y,       pv.z,       f.x,  f.y,
                              f.z,        tq.x,       tq.y,       tq.z};
      os.write(reinterpret_cast<const char*>(rec), sizeof(rec));
    }
    const HugeVector<Carried> h = s.started ? s.collect_histories() : s.carry;
    put(os, static_cast<std::uint64_t>(h.size()));
    for (const Carried& c : h) put(os, c);
    const bool adaptive = s.started && s.adaptive_on() &&
                          s.pending_from == s.n() && std::isfinite(s.v_bound) &&
                          s.x_build.size() == s.n();
    const bool lists = s.started && s.pending_from == s.n() && s.x_build.size() == s.n();
    put(os, static_cast<std::uint8_t>(adaptive ? 1 : lists ? 2 : 0));
    if (adaptive) {
      put(os, s.v_bound);
      put(os, s.v_wall_bound);
      put(os, s.v_start);
    }
    if (adaptive || lists) {
      for (const Vec3& x : s.x_build) put(os, x);
      put(os, s.base_half_skin());
      for (std::size_t i = 0; i < s.n(); ++i)
        put(os, i < s.half_skin.size() ? s.half_skin[i] : s.base_half_skin());
    }
    put(os, static_cast<std::uint8_t>(sleep));
    if (sleep)
      for (std::size_t i = 0; i < s.n(); ++i) {
        const SleepAux& a = s.sleep_aux[i];
        put(os, s.state[i]), put(os, s.marks[i]), put(os, s.calm[i]);
        put(os, a.fresh), put(os, a.f_ref), put(os, a.f_last);
      }
    if (!os) throw InputError(file.string() + ": write failed");
  }
  std::filesystem::rename(tmp, file);
}

void System::load(const std::filesystem::path& file) {
  Impl& s = *impl_;
  std::ifstream is(file, std::ios::binary);
  if (!is) throw InputError(file.string() + ": cannot read");
  char magic[8];
  std::uint64_t n = 0;
  std::int32_t nmat = 0;
  std::uint8_t fric = 0;
  if (!is.read(magic, 8) ||
      (std::memcmp(magic, kMagic, 8) != 0 && std::memcmp(magic, kMagic7, 8) != 0 &&
       std::memcmp(magic, kMagic6, 8) != 0 && std::memcmp(magic, kMagic5, 8) != 0 &&
       std::memcmp(magic, kMagic4, 8) != 0 && std::memcmp(magic, kMagic3, 8) != 0))
    throw InputError(file.string() + ": not an ejecta DEM state file");
  const bool v8 = std::memcmp(magic, kMagic, 8) == 0;
  const bool v7 = v8 || std::memcmp(magic, kMagic7, 8) == 0;
  const bool v6 = v7 || std::memcmp(magic, kMagic6, 8) == 0;
  const bool v5 = v6 || std::memcmp(magic, kMagic5, 8) == 0;
  const bool v4 = v5 || std::memcmp(magic, kMagic4, 8) == 0;
  double t = 0, dt = 0;
  long nstep = 0;
  if (!get(is, n) || !get(is, t) || !get(is, dt) || !get(is, nstep) || !get(is, nmat) ||
      !get(is, fric))
    throw InputError(file.string() + ": truncated header");
  if (nmat > s.nmat)
    throw InputError(file.string() + ": uses " + std::to_string(nmat) +
                     " materials, the scene defines fewer");
  s.restart_vh.clear(), s.restart_vp.clear(), s.restart_f.clear(), s.restart_t.clear();
  s.hot.clear(), s.vh.clear(), s.force.clear(), s.rot.clear(), s.torque.clear();
  s.x_build.clear(), s.ids.clear(), s.types.clear(), s.mat.clear(), s.td.clear();
  // add_particle counts ids up in loading order; the file's ids (reordered) replace them, and the
  // next particle added gets the largest loaded id + 1.
  std::uint32_t next_id = 0;
  std::vector<Vec3> omega;
  for (std::uint64_t i = 0; i < n; ++i) {
    std::uint32_t id;
    std::int32_t type, m;
    double rec[22];
    if (!get(is, id) || !get(is, type) || !get(is, m) ||
        !is.read(reinterpret_cast<char*>(rec), sizeof(rec)))
      throw InputError(file.string() + ": truncated at particle " + std::to_string(i));
    if (m < 0 || m >= s.nmat || !(rec[3] > 0.0))
      throw InputError(file.string() + ": bad material or radius at particle " +
                       std::to_string(i));
    add_particle({rec[0], rec[1], rec[2]}, {rec[4], rec[5], rec[6]}, rec[3], m, type);
    s.restart_vh.push_back({rec[10], rec[11], rec[12]});
    s.restart_vp.push_back({rec[13], rec[14], rec[15]});
    s.restart_f.push_back({rec[16], rec[17], rec[18]});
    s.restart_t.push_back({rec[19], rec[20], rec[21]});
    s.ids.back() = id;
    next_id = std::max(next_id, id + 1);
    if (s.friction()) s.rot.back().x = rec[7], s.rot.back().y = rec[8], s.rot.back().z = rec[9];
  }
  s.next_id = next_id;
  std::uint64_t nh = 0;
  if (!get(is, nh)) throw InputError(file.string() + ": truncated history");
  s.carry.clear();
  for (std::uint64_t k = 0; k < nh; ++k) {
    Carried c;
    if (!get(is, c)) throw InputError(file.string() + ": truncated history");
    if (s.friction()) s.carry.push_back(c);
  }
  s.restart_xb.clear();
  s.restart_v_bound = s.restart_v_wall_bound = s.restart_v_start = 0.0;
  std::uint8_t adaptive = 0;
  if (v4 && !get(is, adaptive)) throw InputError(file.string() + ": truncated adaptive state");
  if (adaptive > (v5 ? 2 : 1)) throw InputError(file.string() + ": bad list state flag");
  if (adaptive == 1 && (!get(is, s.restart_v_bound) || (v8 && !get(is, s.restart_v_wall_bound)) ||
                        !get(is, s.restart_v_start)))
    throw InputError(file.string() + ": truncated adaptive state");
  if (adaptive == 1 && !v8) s.restart_v_wall_bound = s.restart_v_bound;
  s.restart_hs.clear();
  if (adaptive) {
    s.restart_xb.resize(n);
    for (Vec3& x : s.restart_xb)
      if (!get(is, x)) throw InputError(file.string() + ": truncated adaptive state");
    if (v6) {
      if (!get(is, s.restart_hb)) throw InputError(file.string() + ": truncated list skins");
      s.restart_hs.resize(n);
      for (float& h : s.restart_hs)
        if (!get(is, h) || !(h > 0.0f) || !std::isfinite(h))
          throw InputError(file.string() + ": truncated or bad list skins");
    }
  }
  s.restart_sleep.clear();
  std::uint8_t sleep = 0;
  if (v7 && !get(is, sleep)) throw InputError(file.string() + ": truncated sleep state");
  if (sleep > 1) throw InputError(file.string() + ": bad sleep state flag");
  if (sleep) {
    s.restart_sleep.resize(n);
    for (SleepRecord& g : s.restart_sleep)
      if (!get(is, g.state) || !get(is, g.marks) || !get(is, g.calm) || !get(is, g.aux.fresh) ||
          !get(is, g.aux.f_ref) || !get(is, g.aux.f_last))
        throw InputError(file.string() + ": truncated sleep state");
    // A system that does not sleep cannot use a sleeper's partial force: recomputed at start().
    if (!s.sleeping())
      for (std::uint64_t i = 0; i < n; ++i)
        if (s.restart_sleep[i].state & kAsleep) s.restart_f[i] = {std::nan(""), 0.0, 0.0};
  }
  s.t = t;
  s.nstep = nstep;
  s.dt = dt;
  s.restart_dt = dt;
  s.started = false;
  s.pending_from = 0;
}

}  // namespace ejecta::dem
