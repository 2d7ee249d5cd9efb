// The DEM engine's private state (System::Impl) and the records its loops read. Only the
// engine's own files include it:
//
//   system.cpp       construction, particles, accessors
//   pair_forces.cpp  the contact force loop (PairBatch, evaluate_batch, force_kernel, pick_kernel)
//   neighbours.cpp   cell grid, Verlet lists and skins, rebuild test, thread ranges of equal cost
//   time_step.cpp    contact parameters, start()'s step rules, the adaptive step
//   run_loop.cpp     start(), step(), run() in fused regions, kick and drift, quench()
//   diagnostics.cpp  counts and extremes, step lengths, energies, contacts, memory
//   restart.cpp      the state file (save, load)
//
// The helpers that loops in several files call are inline here, so every loop inlines them; and
// every engine file is compiled with the same options (CMakeLists.txt EJECTA_DEM_ENGINE_SOURCES:
// -fno-math-errno, -march=native, and EJECTA_DEM_ENGINE, checked below), so a step computes the
// same, bit for bit, whichever file its code is in.
#pragma once

#ifndef EJECTA_DEM_ENGINE
#error "a DEM engine source must be listed in EJECTA_DEM_ENGINE_SOURCES (CMakeLists.txt)"
#endif

#include <algorithm>
#include <cstdint>
#include <limits>
#include <vector>

#include "ejecta/dem/contact.hpp"
#include "ejecta/dem/system.hpp"
#include "huge_pages.hpp"

namespace ejecta::dem {

// The record the pair loop reads per neighbour: one cache line.
struct alignas(64) Hot {
  double x, y, z, r;
  double vx, vy, vz, inv_m;  // predicted full-step velocity
};

struct Rot {
  double x, y, z, inv_i;  // angular velocity (half step), inverse moment of inertia
};

// A reaction on a particle of another thread's range, added by its owner after the barrier.
struct Remote {
  std::uint32_t j;
  std::uint32_t marks;  // sleeping only: kMarkHot | kMarkShift for j (fills the padding)
  double f[3];
  double t[3];
};

struct WallEntry {
  std::uint32_t i;
  std::uint32_t w;  // 0 floor, 1 x lo, 2 x hi, 3 y lo, 4 y hi
};

// A tangential history to carry over a rebuild: pair (i, j) with i < j, or a wall (j = kWallKey - w).
struct Carried {
  std::uint32_t i, j;
  Vec3 h;
};
constexpr std::uint32_t kWallKey = std::numeric_limits<std::uint32_t>::max();

inline bool operator<(const Carried& a, const Carried& b) {
  return a.i < b.i || (a.i == b.i && a.j < b.j);
}

template <class N>
struct PairParam {
  typename N::param_type n;
  double mu = 0.0;
  double mu_r = 0.0;
  double bar_speed = 0.0;
  double cohesion = 0.0;  // SJKR cohesion energy density (J/m^3), with the cohesion effect
};

struct alignas(64) ThreadData {
  std::size_t begin = 0, end = 0;
  HugeVector<std::uint32_t> offsets;  // CSR rows of [begin, end)
  HugeVector<std::uint32_t> nbr;
  HugeVector<Vec3> hist;  // parallel to nbr, only with friction
  HugeVector<WallEntry> walls;
  HugeVector<Vec3> wall_hist;
  HugeVector<Remote> remote;
  long overlap_events = 0;
  double worst_overlap = 0.0;
  long supersonic = 0;
  double fastest = 0.0;
  long fast_moves = 0;
  long nonfinite = 0;
  // Displacements since the last rebuild: the two largest |d_i| - skin_i / 2 and the
  // displacements' bounding box.
  double disp1 = 0.0, disp2 = 0.0;
  double disp_lo[3] = {0, 0, 0}, disp_hi[3] = {0, 0, 0};
  long over_bound = 0;      // adaptive step: contact-steps approaching faster than the bound
  double worst_over = 0.0;  // their largest approach speed / bound
  // Adaptive step: the speeds of this range (adapt()), squared: the fastest approach among the
  // list pairs, the fastest normal speed at a wall, the fastest grain.
  double vrel2 = 0.0, vwall2 = 0.0, vabs2 = 0.0;
  bool speeds_taken = false;        // by the last pair loop (its kernel_speeds), for adapt()
  // Sleeping (only when on): counters.
  long asleep = 0, wakeups = 0, slept = 0;

  // The counts and extremes a phase reports (Diagnostics), from zero at each start().
  void clear_counts() {
    overlap_events = supersonic = fast_moves = nonfinite = over_bound = wakeups = slept = 0;
    worst_overlap = fastest = worst_over = 0.0;
  }
};

// Sleeping state bits (System::Impl::state) and the per-particle bookkeeping behind them.
// kChanged: fell asleep or woke at the last drift, so the grains it touches see a different set
// of awake neighbours from this force pass on.
constexpr std::uint8_t kAsleep = 1, kFast = 2, kChanged = 4;
// What the last force pass found for a grain (System::Impl::marks, written by its range's thread
// alone; another range's finds come in Remote::marks): touched by a fast grain; woken by a change
// of its force; a touching grain fell asleep or woke, so its force jumped by that contact.
constexpr std::uint8_t kMarkHot = 1, kMarkWake = 2, kMarkShift = 4;
// A sleeper's force test (read by sleepers and at the transitions alone).
struct SleepAux {
  std::uint8_t fresh = 0;   // fell asleep this step: its force is the reference
  Vec3 f_ref{};             // force from awake neighbours when it fell asleep, plus the jumps
  Vec3 f_last{};            // force from awake neighbours at the last force pass
};
// One grain's sleeping state as a state file keeps it.
struct SleepRecord {
  std::uint8_t state = 0, marks = 0;
  std::int32_t calm = 0;
  SleepAux aux;
};

// m1 >= m2 the two largest values seen so far; d the next one.
inline void keep_two_largest(double& m1, double& m2, double d) {
  if (d > m1) {
    m2 = m1;
    m1 = d;
  } else if (d > m2) {
    m2 = d;
  }
}

// The adaptive step's speeds (squared), as range_speeds and the pair loop's kernel_speeds take
// them: a touching pair's relative speed raised by the speed its stored elastic energy can
// release (|v|^2 + 2 E / m*), and a grain's normal speed at a wall it touches (m* = m).
template <class N>
inline double touching_pair_speed2(const typename N::param_type& p, double v2, double delta,
                                   double r_eff, double m_eff) {
  return v2 + 2.0 * N::elastic_energy(p, delta, r_eff) / m_eff;
}
template <class N>
inline double touching_wall_speed2(const typename N::param_type& p, double vn2, double delta,
                                   double r, double inv_m) {
  return vn2 + 2.0 * N::elastic_energy(p, delta, r) * inv_m;
}

// Overlaps present at start(): the largest (over the smaller radius), how many exceed the
// warning level, and the relative speed their stored energy could give: max over grains of
// sqrt(4 E_i / m_i), E_i the elastic energy of all of grain i's contacts (two equal grains
// sharing E_i part at that speed).
struct InitialOverlap {
  double worst = 0.0;
  long beyond = 0;
  double release_speed = 0.0;
};

// One material pair's contact time scales (derive_parameters), from which step_rules evaluates
// start()'s rules at any speed: Hertz's clamped contact scales as T ~ v^-1/5, Hooke's is fixed.
// A wall scale is a grain of one material against the box's wall (m* = m, R* = R: at the same
// speed its contact lasts 2^(1/5) times a pair's of equal Hertz grains).
struct PairScale {
  bool hertz = true;
  bool wall = false;
  double duration = 0.0, overlap = 0.0;  // the clamped contact, dimensionless
  double k_hertz_r = 0.0;                // Hertz: 4/3 E* sqrt(R*)
  double w0 = 0.0;                       // Hooke: sqrt(k / m*)
  double m_eff = 0.0, r_eff = 0.0, e_star = 0.0;
  double r_small = 0.0;  // the smaller nominal radius (overlap / R)
  double size = 1.0;     // min(1, smallest / nominal radius): contact time scales with R
};

// start()'s three rules at contact speeds (between grains, and normal to a wall) and a
// displacement speed.
struct StepRules {
  double contact_time = 0.0, hertz_time = 0.0, overlap = 0.0;
  double dt_contact = 0.0, dt_rayleigh = 0.0, dt_move = 0.0;
  double dt = 0.0;
  const char* limited_by = "contact";
  bool by_wall = false;  // the shortest contact is a grain's against a wall
};

inline Vec3 wall_normal(std::uint32_t w) {
  switch (w) {
    case 0: return {0, 0, 1};
    case 1: return {1, 0, 0};
    case 2: return {-1, 0, 0};
    case 3: return {0, 1, 0};
    default: return {0, -1, 0};
  }
}

// A grain's speed along wall w's normal, squared: the part of its velocity that closes the gap.
inline double wall_normal_speed2(const Hot& p, std::uint32_t w) {
  const Vec3 n = wall_normal(w);
  const double v = p.vx * n.x + p.vy * n.y + p.vz * n.z;
  return v * v;
}

// Distance from a grain's centre to wall w (numbered as wall_normal), positive inside the box.
inline double wall_distance(const Hot& p, std::uint32_t w, const Box& box) {
  switch (w) {
    case 0: return p.z - box.lo.z;
    case 1: return p.x - box.lo.x;
    case 2: return box.hi.x - p.x;
    case 3: return p.y - box.lo.y;
    default: return box.hi.y - p.y;
  }
}

// Linked cells over the particles' bounding box, each at least `cut` wide. When ejecta fly far
// above the bed the grid would need more than ~4 cells per particle: it then keeps its cells
// `cut` high from the bottom up and the grains above that share the top layer (cell_of clamps,
// so every pair within `cut` is still found). Stretching the cells instead put ~5 bed layers
// into each cell once the curtain was metres high, and every rebuild compared 5x the pairs.
// `order` lists the particles cell by cell: cell k holds order[start[k]] ..
// order[start[k + 1] - 1]; cell[i] is particle i's.
struct CellGrid {
  double lo[3] = {1e300, 1e300, 1e300};
  double width[3] = {1.0, 1.0, 1.0};
  long dims[3] = {1, 1, 1};
  long stride[2] = {1, 1};  // cell index = c[0] stride[0] + c[1] stride[1] + c[2] (z fastest)
  HugeVector<std::uint32_t> cell, start, order;

  CellGrid(const HugeVector<Hot>& hot, double cut) {
    const std::size_t n = hot.size();
    double hi[3] = {-1e300, -1e300, -1e300};
    for (const Hot& p : hot) {
      const double q[3] = {p.x, p.y, p.z};
      for (int a = 0; a < 3; ++a) lo[a] = std::min(lo[a], q[a]), hi[a] = std::max(hi[a], q[a]);
    }
    for (int a = 0; a < 3; ++a) {
      const double ext = std::max(hi[a] - lo[a], cut);
      dims[a] = std::max(1L, std::min(100000L, static_cast<long>(ext / cut)));
      width[a] = ext / static_cast<double>(dims[a]) * (1.0 + 1e-12);
    }
    const long cap = std::max<long>(1000, 4 * static_cast<long>(n));
    if (dims[0] * dims[1] * dims[2] > cap) dims[2] = std::max(1L, cap / (dims[0] * dims[1]));
    // Column by column (z fastest), the columns along the wider horizontal axis last: the thread
    // ranges, contiguous in this order once the grains are reordered, are then slabs across the
    // bed's width, and their faces cut few contacts. (Numbered layer by layer, the ranges of a
    // flat bed met across a whole layer: measured on the benchmark bed, 2 threads, 8-10 % fewer
    // particle-steps per second.)
    const int outer = dims[1] > dims[0] ? 1 : 0, inner = 1 - outer;
    stride[inner] = dims[2];
    stride[outer] = dims[2] * dims[inner];
    const long ncell = dims[0] * dims[1] * dims[2];
    cell.resize(n);
    start.assign(ncell + 1, 0);
    order.resize(n);
    long c[3];
    for (std::size_t i = 0; i < n; ++i) {
      cell[i] = static_cast<std::uint32_t>(cell_of(hot[i], c));
      ++start[cell[i] + 1];
    }
    for (long k = 0; k < ncell; ++k) start[k + 1] += start[k];
    HugeVector<std::uint32_t> fill(start.begin(), start.end() - 1);
    for (std::size_t i = 0; i < n; ++i) order[fill[cell[i]]++] = static_cast<std::uint32_t>(i);
  }

  long cell_of(const Hot& p, long c[3]) const {
    const double q[3] = {p.x, p.y, p.z};
    for (int a = 0; a < 3; ++a)
      c[a] = std::clamp(static_cast<long>((q[a] - lo[a]) / width[a]), 0L, dims[a] - 1);
    return c[0] * stride[0] + c[1] * stride[1] + c[2];
  }

  // f(j) for every particle j in the (2 layers + 1)^3 cells around p's (p's own included):
  // all j closer than layers x the cut. A column's cells are consecutive (z fastest), so each
  // column's run of them is one range of `order`.
  template <class F>
  void for_each_near(const Hot& p, F&& f, long layers = 1) const {
    long c[3];
    cell_of(p, c);
    const long z0 = std::max(0L, c[2] - layers), z1 = std::min(dims[2] - 1, c[2] + layers);
    for (long x = std::max(0L, c[0] - layers); x <= std::min(dims[0] - 1, c[0] + layers); ++x)
      for (long y = std::max(0L, c[1] - layers); y <= std::min(dims[1] - 1, c[1] + layers); ++y) {
        const long column = x * stride[0] + y * stride[1];
        for (std::uint32_t q = start[column + z0]; q < start[column + z1 + 1]; ++q) f(order[q]);
      }
  }
};

struct System::Impl {
  SystemOptions opt;
  std::vector<Material> mats;
  Box box;
  int nmat = 0;

  // Particles (structure of arrays, grouped by access; the large arrays on huge pages).
  HugeVector<Hot> hot;
  HugeVector<Vec3> vh;  // half-step velocity (before start(): the full initial velocity)
  HugeVector<Vec3> force;
  HugeVector<Rot> rot;      // only with friction
  HugeVector<Vec3> torque;  // only with friction
  HugeVector<Vec3> x_build;
  HugeVector<float> half_skin;  // each grain's skin / 2 at the last rebuild (skin_steps)
  std::vector<std::uint32_t> ids;
  std::vector<std::int32_t> types, mat;
  std::vector<std::uint8_t> state;  // only with sleeping: kAsleep | kFast | kChanged per particle
  // Only with sleeping, per particle: marks (kMark*), consecutive steps slower than sleep_speed,
  // and the sleeper's force test. Apart, so that the pair loop's marks and the drift's counts
  // touch a byte or four per grain.
  std::vector<std::uint8_t> marks;
  std::vector<std::int32_t> calm;
  std::vector<SleepAux> sleep_aux;
  std::size_t pending_from = 0;  // particles from here on were added since the last start()
  std::uint32_t next_id = 0;

  std::vector<PairParam<HertzNormal>> hertz;
  std::vector<PairParam<HookeNormal>> hooke;
  bool uniform = true;  // every material pair has the same contact parameters

  std::vector<ThreadData> td;
  int nthreads = 1;
  // Thread ranges of equal pair-loop cost (balance_ranges): each row's cost as counted at the last
  // rebuild, and the lists the moved ranges are copied into (kept, like the rebuild's scratch).
  HugeVector<std::uint32_t> row_cost;
  std::vector<ThreadData> spare;
  HugeVector<Carried> carry;  // histories loaded from a file, used at the next rebuild
  // The rebuild's scratch, kept between rebuilds: a 1e6-grain bed carries ~100 MB of histories,
  // and fresh buffers each time cost more in page faults than the rebuild's own work.
  HugeVector<Carried> carry_old, carry_by_i;
  HugeVector<std::uint32_t> carry_first;
  // Integrator velocities from a state file: used by start() when the time step is unchanged.
  std::vector<Vec3> restart_vh, restart_vp;
  double restart_dt = 0.0;
  std::vector<Vec3> restart_f, restart_t;
  // Sleeping's state from a state file (v7): start() goes on with the same sleepers.
  std::vector<SleepRecord> restart_sleep;
  bool advance_history = true;

  double dt = 0.0, t = 0.0, skin = 0.0, rmax = 0.0;
  long nstep = 0;
  bool started = false;

  // Time-step rules (derive_parameters) and the adaptive step's state.
  std::vector<PairScale> scales;
  double rmin = 0.0, rayleigh_min = 0.0;
  double v_start = 0.0;   // the speed start() set the step for
  double rest_dt = 0.0;   // the at-rest step: the adaptive step's ceiling
  // The contact speeds the step is set for, between grains and normal to a wall.
  double v_bound = std::numeric_limits<double>::infinity();
  double v_wall_bound = std::numeric_limits<double>::infinity();
  bool rebuilt = false;   // a list rebuild in this step (the adaptive step re-checks)
  long dt_updates = 0;
  std::vector<StepChange> dt_log;
  std::vector<Vec3> restart_xb;  // reference positions of the saved lists (adaptive restart)
  std::vector<float> restart_hs;  // and their skins (v6; older files: one skin for all)
  float restart_hb = 0.0f;        // the base half skin they were built with
  double restart_v_bound = 0.0, restart_v_wall_bound = 0.0, restart_v_start = 0.0;
  Diagnostics diag;
  // The pair loop, and the same loop also taking the adaptive step's speeds for the update that
  // follows it (nullptr when sleeping: adapt() then scans the lists itself).
  void (*kernel)(Impl&, ThreadData&) = nullptr;
  void (*kernel_speeds)(Impl&, ThreadData&) = nullptr;

  bool friction() const { return opt.effects.friction; }
  // The adaptive step (SystemOptions::adaptive_dt, dt = 0 only), and whether the step that
  // brings the count to nstep + ahead ends with its update: after a rebuild, or every
  // adapt_every steps (ahead > 0: asked before that step's force pass, which then takes the
  // update's speeds).
  bool adaptive_on() const { return opt.adaptive_dt && opt.dt <= 0.0; }
  bool adapt_due(long ahead = 0) const {
    return adaptive_on() && (rebuilt || (nstep + ahead) % std::max(1, opt.adapt_every) == 0);
  }
  bool sleeping() const { return opt.sleep_speed > 0.0; }
  bool asleep(std::size_t i) const { return sleeping() && (state[i] & kAsleep); }
  std::size_t n() const { return hot.size(); }
  Vec3 accel(std::size_t i) const {
    Vec3 a{force[i].x * hot[i].inv_m, force[i].y * hot[i].inv_m, force[i].z * hot[i].inv_m};
    if (opt.effects.gravity) {
      a.x += opt.gravity.x;
      a.y += opt.gravity.y;
      a.z += opt.gravity.z;
    }
    return a;
  }
  int pair_index(int a, int b) const { return uniform ? 0 : a * nmat + b; }

  // time_step.cpp
  void validate_inputs() const;
  void derive_parameters(TimeStepReport& report);
  InitialOverlap initial_overlaps() const;
  template <class N>
  InitialOverlap initial_overlaps(const std::vector<PairParam<N>>& pp) const;
  StepRules step_rules(double v_contact, double v_wall, double v_move) const;
  void change_dt(double new_dt);
  void adapt();
  void adapt_if_due();
  // neighbours.cpp
  void rebuild(bool reorder, bool saved_skins = false);
  void balance_ranges();
  float base_half_skin() const;
  bool needs_rebuild() const;
  HugeVector<Carried> collect_histories() const;
  void collect_histories(HugeVector<Carried>& out) const;
  // pair_forces.cpp
  void compute_forces(bool speeds = false);
  void merge_reactions(int tid);
  // run_loop.cpp
  void kick_drift();
  void kick_drift_range(ThreadData& T);
  long run_fused(long max_steps, bool& rebuild_due);
  void finish_step();
};

// The pair loop for the scene's contact law and effects (pair_forces.cpp; instantiated there
// for HertzNormal and HookeNormal); with speeds, the one that also takes the adaptive step's
// speeds (none when sleeping).
using Kernel = void (*)(System::Impl&, ThreadData&);
template <class N>
Kernel pick_kernel(const Effects& e, bool sleeping, bool speeds);

}  // namespace ejecta::dem
