#include "ejecta/dem/system.hpp"

#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <numbers>
#include <sstream>
#include <type_traits>

#include "ejecta/dem/contact.hpp"
#include "ejecta/error.hpp"

namespace ejecta::dem {

namespace {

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
  std::uint32_t hot;  // sleeping only: j touched by a fast grain (fills the padding)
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

// The pair loop's cost model (balance_ranges), in list entries: a touching pair or wall costs
// kTouchCost more than an entry that only checks the distance; a row costs kRowCost besides.
constexpr std::uint32_t kTouchCost = 2;
constexpr double kRowCost = 1.0;

bool operator<(const Carried& a, const Carried& b) { return a.i < b.i || (a.i == b.i && a.j < b.j); }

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
  std::vector<std::uint32_t> offsets;  // CSR rows of [begin, end)
  std::vector<std::uint32_t> nbr;
  std::vector<Vec3> hist;  // parallel to nbr, only with friction
  std::vector<WallEntry> walls;
  std::vector<Vec3> wall_hist;
  std::vector<Remote> remote;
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
  double vrel2 = 0.0, vabs2 = 0.0;  // adaptive step: the speeds of this range (adapt())
  // Sleeping (only when on): counters.
  long asleep = 0, wakeups = 0, slept = 0;

  // The counts and extremes a phase reports (Diagnostics), from zero at each start().
  void clear_counts() {
    overlap_events = supersonic = fast_moves = nonfinite = over_bound = wakeups = slept = 0;
    worst_overlap = fastest = worst_over = 0.0;
  }
};

// Sleeping state bits (System::Impl::state) and the per-particle bookkeeping behind them.
constexpr std::uint8_t kAsleep = 1, kFast = 2;
struct SleepAux {
  std::int32_t calm = 0;    // consecutive steps slower than sleep_speed
  std::uint8_t hot = 0;     // touched by a fast grain this step
  std::uint8_t wake = 0;    // woken by a change of its force (seen after the last force pass)
  std::uint8_t fresh = 0;   // fell asleep this step: its force is the reference
  Vec3 f_ref{};             // force from awake neighbours when it fell asleep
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
struct PairScale {
  bool hertz = true;
  double duration = 0.0, overlap = 0.0;  // the clamped contact, dimensionless
  double k_hertz_r = 0.0;                // Hertz: 4/3 E* sqrt(R*)
  double w0 = 0.0;                       // Hooke: sqrt(k / m*)
  double m_eff = 0.0, r_eff = 0.0, e_star = 0.0;
  double r_small = 0.0;  // the smaller nominal radius (overlap / R)
  double size = 1.0;     // min(1, smallest / nominal radius): contact time scales with R
};

// start()'s three rules at a contact speed and a displacement speed.
struct StepRules {
  double contact_time = 0.0, hertz_time = 0.0, overlap = 0.0;
  double dt_contact = 0.0, dt_rayleigh = 0.0, dt_move = 0.0;
  double dt = 0.0;
  const char* limited_by = "contact";
};

// Area of the circle where spheres of radii a and b at centre distance d < a + b intersect:
// pi a_c^2 with a_c^2 = (d - a - b)(d + a - b)(d - a + b)(d + a + b) / (-4 d^2).
inline double contact_area(double d, double a, double b) {
  if (!(d > 0.0)) return std::numbers::pi * std::min(a, b) * std::min(a, b);
  const double q = (d - a - b) * (d + a - b) * (d - a + b) * (d + a + b);
  return std::max(0.0, -0.25 * std::numbers::pi * q / (d * d));
}

inline Vec3 wall_normal(std::uint32_t w) {
  switch (w) {
    case 0: return {0, 0, 1};
    case 1: return {1, 0, 0};
    case 2: return {-1, 0, 0};
    case 3: return {0, 1, 0};
    default: return {0, -1, 0};
  }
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
  std::vector<std::uint32_t> cell, start, order;

  CellGrid(const std::vector<Hot>& hot, double cut) {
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
    std::vector<std::uint32_t> fill(start.begin(), start.end() - 1);
    for (std::size_t i = 0; i < n; ++i) order[fill[cell[i]]++] = static_cast<std::uint32_t>(i);
  }

  long cell_of(const Hot& p, long c[3]) const {
    const double q[3] = {p.x, p.y, p.z};
    for (int a = 0; a < 3; ++a)
      c[a] = std::clamp(static_cast<long>((q[a] - lo[a]) / width[a]), 0L, dims[a] - 1);
    return (c[2] * dims[1] + c[1]) * dims[0] + c[0];
  }

  // f(j) for every particle j in the (2 layers + 1)^3 cells around p's (p's own included):
  // all j closer than layers x the cut.
  template <class F>
  void for_each_near(const Hot& p, F&& f, long layers = 1) const {
    long c[3];
    cell_of(p, c);
    for (long z = std::max(0L, c[2] - layers); z <= std::min(dims[2] - 1, c[2] + layers); ++z)
      for (long y = std::max(0L, c[1] - layers); y <= std::min(dims[1] - 1, c[1] + layers); ++y)
        for (long x = std::max(0L, c[0] - layers); x <= std::min(dims[0] - 1, c[0] + layers); ++x) {
          const long cc = (z * dims[1] + y) * dims[0] + x;
          for (std::uint32_t q = start[cc]; q < start[cc + 1]; ++q) f(order[q]);
        }
  }
};

}  // namespace

struct System::Impl {
  SystemOptions opt;
  std::vector<Material> mats;
  Box box;
  int nmat = 0;

  // Particles (structure of arrays, grouped by access).
  std::vector<Hot> hot;
  std::vector<Vec3> vh;  // half-step velocity (before start(): the full initial velocity)
  std::vector<Vec3> force;
  std::vector<Rot> rot;      // only with friction
  std::vector<Vec3> torque;  // only with friction
  std::vector<Vec3> x_build;
  std::vector<float> half_skin;  // each grain's skin / 2 at the last rebuild (skin_steps)
  std::vector<std::uint32_t> ids;
  std::vector<std::int32_t> types, mat;
  std::vector<std::uint8_t> state;  // only with sleeping: kAsleep | kFast per particle
  std::vector<SleepAux> sleep_aux;  // only with sleeping
  std::size_t pending_from = 0;  // particles from here on were added since the last start()
  std::uint32_t next_id = 0;

  std::vector<PairParam<HertzNormal>> hertz;
  std::vector<PairParam<HookeNormal>> hooke;
  bool uniform = true;  // every material pair has the same contact parameters

  std::vector<ThreadData> td;
  int nthreads = 1;
  // Thread ranges of equal pair-loop cost (balance_ranges): each row's cost as counted at the last
  // rebuild, and the lists the moved ranges are copied into (kept, like the rebuild's scratch).
  std::vector<std::uint32_t> row_cost;
  std::vector<ThreadData> spare;
  std::vector<Carried> carry;  // histories loaded from a file, used at the next rebuild
  // The rebuild's scratch, kept between rebuilds: a 1e6-grain bed carries ~100 MB of histories,
  // and fresh buffers each time cost more in page faults than the rebuild's own work.
  std::vector<Carried> carry_old, carry_by_i;
  std::vector<std::uint32_t> carry_first;
  // Integrator velocities from a state file: used by start() when the time step is unchanged.
  std::vector<Vec3> restart_vh, restart_vp;
  double restart_dt = 0.0;
  std::vector<Vec3> restart_f, restart_t;
  bool advance_history = true;

  double dt = 0.0, t = 0.0, skin = 0.0, rmax = 0.0;
  long nstep = 0;
  bool started = false;

  // Time-step rules (derive_parameters) and the adaptive step's state.
  std::vector<PairScale> scales;
  double rmin = 0.0, rayleigh_min = 0.0;
  double v_start = 0.0;   // the speed start() set the step for
  double rest_dt = 0.0;   // the at-rest step: the adaptive step's ceiling
  double v_bound = std::numeric_limits<double>::infinity();  // the step's contact speed
  bool rebuilt = false;   // a list rebuild in this step (the adaptive step re-checks)
  long dt_updates = 0;
  std::vector<StepChange> dt_log;
  std::vector<Vec3> restart_xb;  // reference positions of the saved lists (adaptive restart)
  std::vector<float> restart_hs;  // and their skins (v6; older files: one skin for all)
  float restart_hb = 0.0f;        // the base half skin they were built with
  double restart_v_bound = 0.0, restart_v_start = 0.0;
  Diagnostics diag;
  void (*kernel)(Impl&, ThreadData&) = nullptr;

  bool friction() const { return opt.effects.friction; }
  // The adaptive step (SystemOptions::adaptive_dt, dt = 0 only), and whether this step ends with
  // its update: after a rebuild, or every adapt_every steps.
  bool adaptive_on() const { return opt.adaptive_dt && opt.dt <= 0.0; }
  bool adapt_due() const {
    return adaptive_on() && (rebuilt || nstep % std::max(1, opt.adapt_every) == 0);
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

  void validate_inputs() const;
  void derive_parameters(TimeStepReport& report);
  InitialOverlap initial_overlaps() const;
  template <class N>
  InitialOverlap initial_overlaps(const std::vector<PairParam<N>>& pp) const;
  void rebuild(bool reorder, bool saved_skins = false);
  void balance_ranges();
  float base_half_skin() const;
  void compute_forces();
  void merge_reactions(int tid);
  void kick_drift();
  void kick_drift_range(ThreadData& T);
  long run_fused(long max_steps, bool& rebuild_due);
  void finish_step();
  StepRules step_rules(double v_contact, double v_move) const;
  bool needs_rebuild() const;
  void change_dt(double new_dt);
  void adapt();
  std::vector<Carried> collect_histories() const;
  void collect_histories(std::vector<Carried>& out) const;
};

// ---------------------------------------------------------------------------------------------
// The one neighbour loop, instantiated per contact law and effect set.

// Touching pairs between the pair loop's search and their forces: what each pair's force needs,
// copied from the two grains' records, and what the force pass gives back. kBatch pairs of
// ~40 doubles: 20 kB, in the first-level cache.
constexpr int kBatch = 64;
struct alignas(64) PairBatch {
  int n = 0;
  alignas(64) std::uint32_t k[kBatch], i[kBatch], j[kBatch], param[kBatch];
  // In: centre offset i - j, relative velocity, radii, inv_m_i + inv_m_j; with friction
  // r_i w_i + r_j w_j and the history (out: the new one); with rolling w_i - w_j and
  // inv_I_i + inv_I_j.
  alignas(64) double dx[kBatch], dy[kBatch], dz[kBatch];
  alignas(64) double vx[kBatch], vy[kBatch], vz[kBatch];
  alignas(64) double ri[kBatch], rj[kBatch], inv_m[kBatch];
  alignas(64) double ax[kBatch], ay[kBatch], az[kBatch];
  alignas(64) double hx[kBatch], hy[kBatch], hz[kBatch];
  alignas(64) double wx[kBatch], wy[kBatch], wz[kBatch], inv_i[kBatch];
  // Out: the force on i (j gets minus it) and the torques on i and on j.
  alignas(64) double fx[kBatch], fy[kBatch], fz[kBatch];
  alignas(64) double tix[kBatch], tiy[kBatch], tiz[kBatch];
  alignas(64) double tjx[kBatch], tjy[kBatch], tjz[kBatch];
  // Each pair's overlap / R_min, approach speed and speed / bound where it counts, else 0.
  alignas(64) double overlap[kBatch], supersonic[kBatch], over_bound[kBatch];
};

struct StepConstants {
  double dt, inv_dt, dt_hist, warn, vbound;
};

// The forces of a batch of touching pairs, lane by lane (no branches: both sides of each choice
// are computed and one kept), and the overlap, wave-speed and step-bound counts.
template <class N, bool kFric, bool kRoll, bool kCoh>
void evaluate_batch(PairBatch& B, const PairParam<N>* pp, const StepConstants& sc, ThreadData& T) {
  const double dt = sc.dt, inv_dt = sc.inv_dt, dt_hist = sc.dt_hist, warn = sc.warn,
               vbound = sc.vbound;
  long n_over = 0, n_super = 0, n_bound = 0;
  const int n = B.n;
  // (The extremes are taken in a loop of their own: clang vectorises no floating-point maximum
  // without -ffinite-math-only.)
#pragma omp simd reduction(+ : n_over, n_super, n_bound)
  for (int q = 0; q < n; ++q) {
    const PairParam<N>& P = pp[B.param[q]];
    const double dx = B.dx[q], dy = B.dy[q], dz = B.dz[q];
    const double ri = B.ri[q], rj = B.rj[q], rs = ri + rj;
    const double d = std::sqrt(dx * dx + dy * dy + dz * dz);
    const double invd = d > 0.0 ? 1.0 / d : 0.0;
    const double nx = dx * invd, ny = dy * invd, nz = dz * invd;  // from j to i
    const double delta = rs - d;
    const double vrx = B.vx[q], vry = B.vy[q], vrz = B.vz[q];
    const double vn = -(vrx * nx + vry * ny + vrz * nz);  // approach speed
    const double m_eff = 1.0 / B.inv_m[q];
    const double r_eff = ri * rj / rs;
    const ContactForce c = N::evaluate(P.n, delta, vn, m_eff, r_eff);
    const bool entry = delta < vn * dt;  // first touch within this step (so vn > 0)
    const double vn_entry = entry ? vn : 1.0;
    const double fd_entry =
        N::entry_impulse(P.n, vn_entry, m_eff, r_eff, delta / vn_entry + 0.5 * dt) * inv_dt;
    const double fd = entry ? fd_entry : c.fd;
    const double fn = c.fe + fd > 0.0 ? c.fe + fd : 0.0;

    const double rmin = ri < rj ? ri : rj;
    const bool over = delta > warn * rmin;
    n_over += over;
    B.overlap[q] = over ? delta / rmin : 0.0;
    const bool super = vn > P.bar_speed;
    n_super += super;
    B.supersonic[q] = super ? vn : 0.0;
    const bool bound = vn > vbound;
    n_bound += bound;
    B.over_bound[q] = bound ? vn / vbound : 0.0;

    // Cohesion (SJKR): an attraction k A over the contact area A = pi a^2 of the two spheres'
    // intersection circle, added after the clamp (so the pair may pull); friction is capped
    // by the repulsive force alone.
    double fnet = fn;
    if constexpr (kCoh) fnet -= P.cohesion * contact_area(d, ri, rj);
    double Fx = fnet * nx, Fy = fnet * ny, Fz = fnet * nz;
    if constexpr (kFric) {
      // Relative velocity of the contact points: v_i - v_j - (r_i w_i + r_j w_j) x n.
      const double ax = B.ax[q], ay = B.ay[q], az = B.az[q];
      const double vcx = vrx - (ay * nz - az * ny), vcy = vry - (az * nx - ax * nz),
                   vcz = vrz - (ax * ny - ay * nx);
      const double vcn = vcx * nx + vcy * ny + vcz * nz;
      const double vtx = vcx - vcn * nx, vty = vcy - vcn * ny, vtz = vcz - vcn * nz;
      double hx = B.hx[q], hy = B.hy[q], hz = B.hz[q];
      const double hn = hx * nx + hy * ny + hz * nz;  // keep the history in the tangent plane
      hx += vtx * dt_hist - hn * nx;
      hy += vty * dt_hist - hn * ny;
      hz += vtz * dt_hist - hn * nz;
      double ftx = -c.kt * hx - c.ct * vtx, fty = -c.kt * hy - c.ct * vty,
             ftz = -c.kt * hz - c.ct * vtz;
      const double ft2 = ftx * ftx + fty * fty + ftz * ftz;
      const double fmax = P.mu * fn;
      // Sliding: cap at mu Fn, the spring holds what the cap allows.
      const bool slide = ft2 > fmax * fmax;
      const double scale = slide ? fmax / std::sqrt(slide ? ft2 : 1.0) : 1.0;
      ftx *= scale;
      fty *= scale;
      ftz *= scale;
      const double ikt = c.kt > 0.0 ? 1.0 / c.kt : 0.0;
      B.hx[q] = slide ? -(ftx + c.ct * vtx) * ikt : hx;
      B.hy[q] = slide ? -(fty + c.ct * vty) * ikt : hy;
      B.hz[q] = slide ? -(ftz + c.ct * vtz) * ikt : hz;
      Fx += ftx;
      Fy += fty;
      Fz += ftz;
      // Torques: on i (-r_i n) x Ft, on j (r_j n) x (-Ft).
      const double cx = ny * ftz - nz * fty, cy = nz * ftx - nx * ftz, cz = nx * fty - ny * ftx;
      double tix = -ri * cx, tiy = -ri * cy, tiz = -ri * cz;
      double tjx = -rj * cx, tjy = -rj * cy, tjz = -rj * cz;
      if constexpr (kRoll) {
        // Constant-torque rolling resistance, limited so it can stop but never reverse the
        // relative rotation within one step.
        const double wrx = B.wx[q], wry = B.wy[q], wrz = B.wz[q];
        const double wr = std::sqrt(wrx * wrx + wry * wry + wrz * wrz);
        const double i_eff = 1.0 / B.inv_i[q];
        const double cap = std::min(P.mu_r * r_eff * fn, wr * i_eff / dt);
        const double m = wr > 0.0 ? cap / (wr > 0.0 ? wr : 1.0) : 0.0;
        tix -= m * wrx;
        tiy -= m * wry;
        tiz -= m * wrz;
        tjx += m * wrx;
        tjy += m * wry;
        tjz += m * wrz;
      }
      B.tix[q] = tix, B.tiy[q] = tiy, B.tiz[q] = tiz;
      B.tjx[q] = tjx, B.tjy[q] = tjy, B.tjz[q] = tjz;
    }
    B.fx[q] = Fx, B.fy[q] = Fy, B.fz[q] = Fz;
  }
  T.overlap_events += n_over;
  T.supersonic += n_super;
  T.over_bound += n_bound;
  for (int q = 0; q < n; ++q) {
    T.worst_overlap = std::max(T.worst_overlap, B.overlap[q]);
    T.fastest = std::max(T.fastest, B.supersonic[q]);
    T.worst_over = std::max(T.worst_over, B.over_bound[q]);
  }
}

template <class N, bool kFric, bool kRoll, bool kSleep, bool kCoh>
void force_kernel(System::Impl& s, ThreadData& T) {
  Hot* hot = s.hot.data();
  const std::uint8_t* st = kSleep ? s.state.data() : nullptr;
  Vec3* f = s.force.data();
  Rot* rot = kFric ? s.rot.data() : nullptr;
  Vec3* tq = kFric ? s.torque.data() : nullptr;
  const auto& pp = [&]() -> const std::vector<PairParam<N>>& {
    if constexpr (std::is_same_v<N, HertzNormal>) return s.hertz;
    else return s.hooke;
  }();
  const bool uniform = s.uniform;
  const std::int32_t* mat = s.mat.data();
  const int nmat = s.nmat;
  const double dt = s.dt, inv_dt = 1.0 / s.dt;
  // Re-evaluating forces at an unchanged instant (start()) must not stretch the springs again.
  const double dt_hist = s.advance_history ? dt : 0.0;
  const double warn = s.opt.overlap_warning;
  const double vbound = s.v_bound;
  const std::size_t begin = T.begin, end = T.end;
  // The neighbour records are fetched kAhead list entries (~4 rows) before use: once the grains
  // outgrow the cache much of the loop waits for hot[j] (17 % of its profile at that one load on
  // paper_full's 1.14e6 grains). Measured interleaved there: 6-11 % less time per step; a 50k
  // bed, which fits the cache: no change.
  const std::size_t n_nbr = T.nbr.size();
  constexpr std::size_t kAhead = 16;

  for (std::size_t i = begin; i < end; ++i) {
    f[i] = {};
    if constexpr (kFric) tq[i] = {};
  }
  T.remote.clear();

  // The touching pairs go through in batches (PairBatch): found and copied row by row, their
  // forces evaluated for the whole batch in one vectorised loop (evaluate_batch), then added to
  // the grains in the batch's order. One pair at a time, the loop waited on its chain of three
  // square roots and three divisions.
  PairBatch B;
  auto flush = [&] {
    evaluate_batch<N, kFric, kRoll, kCoh>(B, pp.data(), {dt, inv_dt, dt_hist, warn, vbound}, T);
    for (int q = 0; q < B.n; ++q) {
      const std::uint32_t i = B.i[q], j = B.j[q];
      f[i].x += B.fx[q];
      f[i].y += B.fy[q];
      f[i].z += B.fz[q];
      if constexpr (kFric) {
        T.hist[B.k[q]] = {B.hx[q], B.hy[q], B.hz[q]};
        tq[i].x += B.tix[q];
        tq[i].y += B.tiy[q];
        tq[i].z += B.tiz[q];
      }
      if (j >= begin && j < end) {
        f[j].x -= B.fx[q];
        f[j].y -= B.fy[q];
        f[j].z -= B.fz[q];
        if constexpr (kFric) {
          tq[j].x += B.tjx[q];
          tq[j].y += B.tjy[q];
          tq[j].z += B.tjz[q];
        }
      } else {
        std::uint32_t hot_j = 0;
        if constexpr (kSleep) hot_j = (st[i] & kFast) != 0;
        Remote r{j, hot_j, {-B.fx[q], -B.fy[q], -B.fz[q]}, {0, 0, 0}};
        if constexpr (kFric) r.t[0] = B.tjx[q], r.t[1] = B.tjy[q], r.t[2] = B.tjz[q];
        T.remote.push_back(r);
      }
    }
    B.n = 0;
  };

  for (std::size_t i = begin; i < end; ++i) {
    const Hot pi = hot[i];
    Rot wi{};
    if constexpr (kFric) wi = rot[i];
    const std::uint32_t k0 = T.offsets[i - begin], k1 = T.offsets[i - begin + 1];
    bool sleeper = false;
    if constexpr (kSleep) sleeper = st[i] & kAsleep;
    const int mi = uniform ? 0 : mat[i] * nmat;
    for (std::uint32_t k = k0; k < k1; ++k) {
      const std::uint32_t j = T.nbr[k];
      if (k + kAhead < n_nbr) {
        const std::uint32_t ja = T.nbr[k + kAhead];
        __builtin_prefetch(&hot[ja]);
        if constexpr (kFric) __builtin_prefetch(&rot[ja]);
      }
      // Two sleepers: frozen against each other, nothing to compute (their history is kept).
      if constexpr (kSleep)
        if (sleeper && (st[j] & kAsleep)) continue;
      const Hot& pj = hot[j];
      const double dx = pi.x - pj.x, dy = pi.y - pj.y, dz = pi.z - pj.z;
      const double d2 = dx * dx + dy * dy + dz * dz;
      const double rs = pi.r + pj.r;
      if (d2 >= rs * rs) {
        if constexpr (kFric) T.hist[k] = {};
        continue;
      }
      if constexpr (kSleep) {  // touches of fast grains, for the next step's sleep decisions
        if (st[j] & kFast) s.sleep_aux[i].hot = 1;
        if ((st[i] & kFast) && j >= begin && j < end) s.sleep_aux[j].hot = 1;
      }
      const int q = B.n++;
      B.k[q] = k, B.i[q] = static_cast<std::uint32_t>(i), B.j[q] = j;
      B.param[q] = uniform ? 0 : mi + mat[j];
      B.dx[q] = dx, B.dy[q] = dy, B.dz[q] = dz;
      B.vx[q] = pi.vx - pj.vx, B.vy[q] = pi.vy - pj.vy, B.vz[q] = pi.vz - pj.vz;
      B.ri[q] = pi.r, B.rj[q] = pj.r;
      B.inv_m[q] = pi.inv_m + pj.inv_m;
      if constexpr (kFric) {
        const Rot& wj = rot[j];
        B.ax[q] = pi.r * wi.x + pj.r * wj.x;
        B.ay[q] = pi.r * wi.y + pj.r * wj.y;
        B.az[q] = pi.r * wi.z + pj.r * wj.z;
        const Vec3& h = T.hist[k];
        B.hx[q] = h.x, B.hy[q] = h.y, B.hz[q] = h.z;
        if constexpr (kRoll) {
          B.wx[q] = wi.x - wj.x, B.wy[q] = wi.y - wj.y, B.wz[q] = wi.z - wj.z;
          B.inv_i[q] = wi.inv_i + wj.inv_i;
        }
      }
      if (B.n == kBatch) flush();
    }
  }
  flush();

  // Walls: the grain against an infinitely heavy flat of the wall material.
  for (std::size_t k = 0; k < T.walls.size(); ++k) {
    const std::uint32_t i = T.walls[k].i, w = T.walls[k].w;
    if constexpr (kSleep)
      if (st[i] & kAsleep) continue;  // a sleeper against a wall: frozen too
    const Hot& pi = hot[i];
    const double dist = wall_distance(pi, w, s.box);
    const double delta = pi.r - dist;
    if (delta <= 0.0) {
      if constexpr (kFric) T.wall_hist[k] = {};
      continue;
    }
    const Vec3 n = wall_normal(w);
    const double vn = -(pi.vx * n.x + pi.vy * n.y + pi.vz * n.z);
    const double m_eff = 1.0 / pi.inv_m;
    const PairParam<N>& P = pp[uniform ? 0 : mat[i] * nmat + s.box.wall_material];
    const ContactForce c = N::evaluate(P.n, delta, vn, m_eff, pi.r);
    const double fd = delta < vn * dt
                          ? N::entry_impulse(P.n, vn, m_eff, pi.r, delta / vn + 0.5 * dt) * inv_dt
                          : c.fd;
    const double fn = c.fe + fd > 0.0 ? c.fe + fd : 0.0;
    if (delta > warn * pi.r) {
      ++T.overlap_events;
      if (delta > T.worst_overlap * pi.r) T.worst_overlap = delta / pi.r;
    }
    if (vn > P.bar_speed) {
      ++T.supersonic;
      if (vn > T.fastest) T.fastest = vn;
    }
    if (vn > vbound) {
      ++T.over_bound;
      if (vn > T.worst_over * vbound) T.worst_over = vn / vbound;
    }
    double fnet = fn;
    if constexpr (kCoh) fnet -= P.cohesion * std::numbers::pi * (pi.r * pi.r - dist * dist);
    double Fx = fnet * n.x, Fy = fnet * n.y, Fz = fnet * n.z;
    if constexpr (kFric) {
      const Rot wi = rot[i];
      const double ax = pi.r * wi.x, ay = pi.r * wi.y, az = pi.r * wi.z;
      const double vcx = pi.vx - (ay * n.z - az * n.y), vcy = pi.vy - (az * n.x - ax * n.z),
                   vcz = pi.vz - (ax * n.y - ay * n.x);
      const double vcn = vcx * n.x + vcy * n.y + vcz * n.z;
      const double vtx = vcx - vcn * n.x, vty = vcy - vcn * n.y, vtz = vcz - vcn * n.z;
      Vec3& h = T.wall_hist[k];
      const double hn = h.x * n.x + h.y * n.y + h.z * n.z;
      h.x += vtx * dt_hist - hn * n.x;
      h.y += vty * dt_hist - hn * n.y;
      h.z += vtz * dt_hist - hn * n.z;
      double ftx = -c.kt * h.x - c.ct * vtx, fty = -c.kt * h.y - c.ct * vty,
             ftz = -c.kt * h.z - c.ct * vtz;
      const double ft2 = ftx * ftx + fty * fty + ftz * ftz;
      const double fmax = P.mu * fn;
      if (ft2 > fmax * fmax) {
        const double scale = fmax / std::sqrt(ft2);
        ftx *= scale;
        fty *= scale;
        ftz *= scale;
        const double ikt = c.kt > 0.0 ? 1.0 / c.kt : 0.0;
        h.x = -(ftx + c.ct * vtx) * ikt;
        h.y = -(fty + c.ct * vty) * ikt;
        h.z = -(ftz + c.ct * vtz) * ikt;
      }
      Fx += ftx;
      Fy += fty;
      Fz += ftz;
      const double cx = n.y * ftz - n.z * fty, cy = n.z * ftx - n.x * ftz,
                   cz = n.x * fty - n.y * ftx;
      tq[i].x -= pi.r * cx;
      tq[i].y -= pi.r * cy;
      tq[i].z -= pi.r * cz;
      if constexpr (kRoll) {
        const double wr = std::sqrt(wi.x * wi.x + wi.y * wi.y + wi.z * wi.z);
        if (wr > 0.0) {
          const double m = std::min(P.mu_r * pi.r * fn, wr / (wi.inv_i * dt)) / wr;
          tq[i].x -= m * wi.x;
          tq[i].y -= m * wi.y;
          tq[i].z -= m * wi.z;
        }
      }
    }
    f[i].x += Fx;
    f[i].y += Fy;
    f[i].z += Fz;
  }
}

using Kernel = void (*)(System::Impl&, ThreadData&);

template <class N, bool kSleep, bool kCoh>
Kernel pick_kernel(const Effects& e) {
  if (!e.friction) return &force_kernel<N, false, false, kSleep, kCoh>;
  if (!e.rolling) return &force_kernel<N, true, false, kSleep, kCoh>;
  return &force_kernel<N, true, true, kSleep, kCoh>;
}

template <class N>
Kernel pick_kernel(const Effects& e, bool sleeping) {
  if (e.cohesion)
    return sleeping ? pick_kernel<N, true, true>(e) : pick_kernel<N, false, true>(e);
  return sleeping ? pick_kernel<N, true, false>(e) : pick_kernel<N, false, false>(e);
}

// ---------------------------------------------------------------------------------------------

void System::Impl::compute_forces() {
#pragma omp parallel num_threads(nthreads)
  {
    const int tid = omp_get_thread_num();
    kernel(*this, td[tid]);
#pragma omp barrier
    merge_reactions(tid);
  }
}

// After every range's pair loop: the reactions the other ranges queued for this one.
void System::Impl::merge_reactions(int tid) {
  ThreadData& T = td[tid];
  // Reactions queued by the other ranges, in thread order: deterministic.
  for (int u = 0; u < nthreads; ++u) {
    if (u == tid) continue;
    for (const Remote& r : td[u].remote) {
      if (r.j < T.begin || r.j >= T.end) continue;
      if (r.hot) sleep_aux[r.j].hot = 1;
      force[r.j].x += r.f[0];
      force[r.j].y += r.f[1];
      force[r.j].z += r.f[2];
      if (friction()) {
        torque[r.j].x += r.t[0];
        torque[r.j].y += r.t[1];
        torque[r.j].z += r.t[2];
      }
    }
  }
  // Sleeping: a sleeper's force (from its awake neighbours only) against the one it had when
  // it fell asleep; a change that would take it past sleep_speed within sleep_steps steps
  // wakes it at the next drift.
  if (sleeping()) {
    const double rate = opt.sleep_speed / (std::max(1, opt.sleep_steps) * dt);
    for (std::size_t i = T.begin; i < T.end; ++i) {
      if (!(state[i] & kAsleep)) continue;
      SleepAux& a = sleep_aux[i];
      if (a.fresh) {
        a.f_ref = force[i];
        a.fresh = 0;
        continue;
      }
      const double dx = force[i].x - a.f_ref.x, dy = force[i].y - a.f_ref.y,
                   dz = force[i].z - a.f_ref.z;
      const double limit = rate / hot[i].inv_m;
      if (dx * dx + dy * dy + dz * dz > limit * limit) a.wake = 1;
    }
  }
}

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
        SleepAux& a = sleep_aux[i];
        const bool hot_or_woken = a.hot || a.wake;
        a.hot = a.wake = 0;
        if (state[i] & kAsleep) {
          if (hot_or_woken) {
            state[i] = 0;
            a.calm = 0;
            ++T.wakeups;
          } else {
            ++asleep_now;
          }
          displaced(i);  // a sleeper keeps its displacement since the rebuild
          continue;
        }
        if (a.calm >= sleep_steps && !hot_or_woken) {
          state[i] = kAsleep;
          a.fresh = 1;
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
        SleepAux& a = sleep_aux[i];
        if (s2 < ss2) {
          ++a.calm;
          state[i] &= static_cast<std::uint8_t>(~kFast);
        } else {
          a.calm = 0;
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

std::vector<Carried> System::Impl::collect_histories() const {
  std::vector<Carried> out;
  collect_histories(out);
  return out;
}

void System::Impl::collect_histories(std::vector<Carried>& out) const {
  out.assign(carry.begin(), carry.end());
  if (!friction()) return;
  for (const ThreadData& T : td) {
    for (std::size_t i = T.begin; i < T.end && !T.offsets.empty(); ++i) {
      for (std::uint32_t k = T.offsets[i - T.begin]; k < T.offsets[i - T.begin + 1]; ++k) {
        const Vec3& h = T.hist[k];
        if (h.x == 0.0 && h.y == 0.0 && h.z == 0.0) continue;
        // Keyed by (lower, higher) index: a fast grain's row also lists lower ones.
        const std::uint32_t j = T.nbr[k];
        if (j > i)
          out.push_back({static_cast<std::uint32_t>(i), j, h});
        else
          out.push_back({j, static_cast<std::uint32_t>(i), {-h.x, -h.y, -h.z}});
      }
    }
    for (std::size_t k = 0; k < T.walls.size(); ++k) {
      const Vec3& h = T.wall_hist[k];
      if (h.x != 0.0 || h.y != 0.0 || h.z != 0.0)
        out.push_back({T.walls[k].i, kWallKey - T.walls[k].w, h});
    }
  }
}

// skin / 2 as a float no larger than it (the cell grid is sized by skin: a rounded-up half
// could list pairs beyond the cells searched).
float System::Impl::base_half_skin() const {
  float h = static_cast<float>(0.5 * skin);
  if (static_cast<double>(h) > 0.5 * skin) h = std::nextafter(h, 0.0f);
  return h;
}

void System::Impl::rebuild(bool reorder, bool saved_skins) {
  const std::size_t N = n();
  std::vector<Carried>& old = carry_old;
  collect_histories(old);
  carry.clear();

  CellGrid grid(hot, 2.0 * rmax + skin);
  std::vector<std::uint32_t>& order = grid.order;

  if (reorder) {
    std::vector<std::uint32_t> inv(N);
    for (std::size_t k = 0; k < N; ++k) inv[order[k]] = static_cast<std::uint32_t>(k);
    auto permute = [&](auto& v) {
      if (v.empty()) return;
      auto copy = v;
      for (std::size_t k = 0; k < N; ++k) v[k] = copy[order[k]];
    };
    permute(hot), permute(vh), permute(force), permute(rot), permute(torque);
    permute(ids), permute(types), permute(mat), permute(grid.cell);
    permute(state), permute(sleep_aux);
    for (Carried& c : old) {
      c.i = inv[c.i];
      if (c.j < N) {
        c.j = inv[c.j];
        if (c.i > c.j) {
          std::swap(c.i, c.j);
          c.h = {-c.h.x, -c.h.y, -c.h.z};
        }
      }
    }
    for (std::size_t k = 0; k < N; ++k) order[k] = static_cast<std::uint32_t>(k);
    ++diag.reorders;
  }
  // By i only (a row's entries are matched by a scan): a counting sort, O(N), stable.
  {
    std::vector<std::uint32_t>& first = carry_first;
    first.assign(N + 1, 0);
    for (const Carried& c : old) ++first[c.i + 1];
    for (std::size_t k = 0; k < N; ++k) first[k + 1] += first[k];
    carry_by_i.resize(old.size());
    for (const Carried& c : old) carry_by_i[first[c.i]++] = c;
    old.swap(carry_by_i);
  }

  // Skins (SystemOptions::skin_steps): 2 skin_steps v dt for a grain moving at v, at least the
  // base skin. A pair is listed when its gap is below h_i + h_j (the half skins).
  const float hb = base_half_skin();
  if (!saved_skins || half_skin.size() != N) {
    half_skin.assign(N, hb);
    if (opt.skin_steps > 0.0 && opt.skin_cap > 1.0) {
      const double k = opt.skin_steps * dt, cap = 0.5 * opt.skin_cap * skin;
      for (std::size_t i = 0; i < N; ++i) {
        const Hot& p = hot[i];
        const double h = std::min(cap, k * std::sqrt(p.vx * p.vx + p.vy * p.vy + p.vz * p.vz));
        if (h > hb) half_skin[i] = static_cast<float>(h);
      }
    }
  }
  float hmax = hb;
  for (float h : half_skin) hmax = std::max(hmax, h);
  // A fast grain's row: all its neighbours within the wider reach (grid.for_each_near with more
  // layers), lower indices too, except fast grains of lower index, whose rows list it; slow
  // rows list only slow grains of higher index, from the 27 cells.
  long layers = 1;
  for (int a = 0; a < 3; ++a)
    layers = std::max(layers, static_cast<long>(std::ceil((2.0 * rmax + 2.0 * hmax) * (1.0 + 1e-9) /
                                                          grid.width[a])));
  const float* hs = half_skin.data();
  auto fast = [hs, hb](std::size_t j) { return hs[j] > hb; };  // a wider skin than the base
  const std::vector<std::uint32_t>& first = carry_first;  // after the sort: block ends

  const bool fric = friction(), walls = opt.effects.walls;
  td.resize(nthreads);
  for (int t = 0; t < nthreads; ++t) {
    td[t].begin = N * t / nthreads;
    td[t].end = N * (t + 1) / nthreads;
  }
  const Vec3 blo = box.lo, bhi = box.hi;
  row_cost.resize(N);
#pragma omp parallel num_threads(nthreads)
  {
    ThreadData& T = td[omp_get_thread_num()];
    T.offsets.assign(T.end - T.begin + 1, 0);
    T.nbr.clear();
    T.hist.clear();
    T.walls.clear();
    T.wall_hist.clear();
    auto it = std::lower_bound(old.begin(), old.end(),
                               Carried{static_cast<std::uint32_t>(T.begin), 0, {}});
    // A row lists its neighbours by gap at this rebuild, smallest first (ties by index): the
    // touching pairs lead, so the pair loop's "touching?" branch (~half the entries touch) runs
    // in a pattern the predictor learns. Measured (dem_bench, 50k grains, 1 thread, interleaved
    // with the index order): +12 % at rest, +13 % during the impact. The price: the order of the
    // force sums now depends on when the lists were built, so another skin or a reordering
    // changes the answer at round-off (dem_tradeoffs_test), no longer bitwise.
    std::vector<std::pair<double, std::uint32_t>> cand;
    for (std::size_t i = T.begin; i < T.end; ++i) {
      const Hot& pi = hot[i];
      const double hi = hs[i];
      cand.clear();
      auto consider = [&](std::uint32_t j) {
        const Hot& pj = hot[j];
        const double dx = pi.x - pj.x, dy = pi.y - pj.y, dz = pi.z - pj.z;
        const double d2 = dx * dx + dy * dy + dz * dz, rc = pi.r + pj.r + (hi + hs[j]);
        if (d2 < rc * rc) cand.push_back({std::sqrt(d2) - pi.r - pj.r, j});
      };
      if (fast(i)) {
        grid.for_each_near(
            pi,
            [&](std::uint32_t j) {
              if (j != i && (j > i || !fast(j))) consider(j);
            },
            layers);
      } else {
        grid.for_each_near(pi, [&](std::uint32_t j) {
          if (j > i && !fast(j)) consider(j);
        });
      }
      std::sort(cand.begin(), cand.end());
      while (it != old.end() && it->i < i) ++it;
      auto find_old = [&](std::uint32_t j) -> Vec3 {
        if (j > i) {
          for (auto q = it; q != old.end() && q->i == i; ++q)
            if (q->j == j) return q->h;
          return {};
        }
        // A lower index (a fast grain's row): the pair is kept under (j, i), the other sense.
        for (std::uint32_t q = j ? first[j - 1] : 0; q < first[j]; ++q)
          if (old[q].j == i) return {-old[q].h.x, -old[q].h.y, -old[q].h.z};
        return {};
      };
      std::uint32_t touching = 0;
      for (const auto& [gap, j] : cand) {
        T.nbr.push_back(j);
        if (fric) T.hist.push_back(find_old(j));
        touching += gap < 0.0;
      }
      T.offsets[i - T.begin + 1] = static_cast<std::uint32_t>(T.nbr.size());
      if (walls) {
        const double dist[5] = {pi.z - blo.z, pi.x - blo.x, bhi.x - pi.x, pi.y - blo.y,
                                bhi.y - pi.y};
        for (std::uint32_t w = 0; w < 5; ++w) {
          if (dist[w] < pi.r + (hi + hb)) {
            T.walls.push_back({static_cast<std::uint32_t>(i), w});
            if (fric) T.wall_hist.push_back(find_old(kWallKey - w));
            touching += dist[w] < pi.r;
          }
        }
      }
      row_cost[i] = static_cast<std::uint32_t>(cand.size()) + kTouchCost * touching;
    }
  }
  balance_ranges();
  x_build.resize(N);
  for (std::size_t i = 0; i < N; ++i) x_build[i] = {hot[i].x, hot[i].y, hot[i].z};
  ++diag.rebuilds;
}

// The ranges rebuild() built its lists in hold equal numbers of grains; their pair loops do not
// cost the same (in a settled bed the lower range holds the compressed bottom and the floor:
// measured on the 50k bench bed, 5 % more list entries and 8 % more touching pairs, and its
// thread spent 5-10 % longer in the pair loop while the other waited). Here the ranges are
// moved to equal estimated cost, list entries plus kTouchCost per touching pair or wall, as
// counted at this rebuild, and the rows are moved with them (in parallel, into the spare lists).
// The cost depends on the positions alone: the same state gives the same ranges, so results
// stay deterministic for a fixed thread count.
void System::Impl::balance_ranges() {
  const std::size_t N = n();
  if (nthreads < 2 || N == 0) return;
  std::vector<std::size_t> bound(nthreads + 1, N);
  bound[0] = 0;
  {
    double total = 0.0;
    for (std::size_t i = 0; i < N; ++i) total += kRowCost + row_cost[i];
    double acc = 0.0;
    int t = 1;
    for (std::size_t i = 0; i < N && t < nthreads; ++i) {
      while (t < nthreads && acc >= total * t / nthreads) bound[t++] = i;
      acc += kRowCost + row_cost[i];
    }
  }
  bool same = true;
  for (int t = 0; t < nthreads; ++t) same = same && td[t].begin == bound[t];
  if (same) return;
  spare.resize(nthreads);
  const bool fric = friction();
#pragma omp parallel num_threads(nthreads)
  {
    const int t = omp_get_thread_num();
    ThreadData& S = spare[t];
    const std::size_t b = bound[t], e = bound[t + 1];
    S.offsets.assign(e - b + 1, 0);
    S.nbr.clear(), S.hist.clear(), S.walls.clear(), S.wall_hist.clear();
    for (const ThreadData& U : td) {  // the old ranges overlapping [b, e), in order
      const std::size_t lo = std::max(b, U.begin), hi = std::min(e, U.end);
      if (lo >= hi) continue;
      const std::uint32_t k0 = U.offsets[lo - U.begin], k1 = U.offsets[hi - U.begin];
      const std::uint32_t shift = static_cast<std::uint32_t>(S.nbr.size()) - k0;
      for (std::size_t i = lo; i < hi; ++i) S.offsets[i - b + 1] = U.offsets[i - U.begin + 1] + shift;
      S.nbr.insert(S.nbr.end(), U.nbr.begin() + k0, U.nbr.begin() + k1);
      if (fric) S.hist.insert(S.hist.end(), U.hist.begin() + k0, U.hist.begin() + k1);
      auto by_i = [](const WallEntry& w, std::size_t i) { return w.i < i; };
      const auto w0 = std::lower_bound(U.walls.begin(), U.walls.end(), lo, by_i);
      const auto w1 = std::lower_bound(w0, U.walls.end(), hi, by_i);
      S.walls.insert(S.walls.end(), w0, w1);
      if (fric)
        S.wall_hist.insert(S.wall_hist.end(), U.wall_hist.begin() + (w0 - U.walls.begin()),
                           U.wall_hist.begin() + (w1 - U.walls.begin()));
    }
  }
  for (int t = 0; t < nthreads; ++t) {
    ThreadData& T = td[t];
    ThreadData& S = spare[t];
    T.begin = bound[t], T.end = bound[t + 1];
    T.offsets.swap(S.offsets), T.nbr.swap(S.nbr), T.hist.swap(S.hist);
    T.walls.swap(S.walls), T.wall_hist.swap(S.wall_hist);
  }
}

// ---------------------------------------------------------------------------------------------

System::System(SystemOptions options, std::vector<Material> materials, Box box)
    : impl_(std::make_unique<Impl>()) {
  impl_->opt = options;
  impl_->mats = std::move(materials);
  impl_->box = box;
  impl_->nmat = static_cast<int>(impl_->mats.size());
  impl_->nthreads = options.threads > 0 ? options.threads : omp_get_max_threads();
  if (impl_->opt.effects.rolling && !impl_->opt.effects.friction)
    throw InputError("effect 'rolling' needs 'friction'");
}
System::~System() = default;
System::System(System&&) noexcept = default;
System& System::operator=(System&&) noexcept = default;

std::size_t System::add_particle(Vec3 x, Vec3 v, double radius, int material, int type) {
  Impl& s = *impl_;
  if (material < 0 || material >= s.nmat) throw InputError("particle material index out of range");
  if (!(radius > 0.0) || !std::isfinite(radius)) throw InputError("particle radius must be > 0");
  const Material& m = s.mats[material];
  const double mass = m.density * 4.0 / 3.0 * std::numbers::pi * radius * radius * radius;
  s.hot.push_back({x.x, x.y, x.z, radius, v.x, v.y, v.z, 1.0 / mass});
  s.vh.push_back(v);
  s.force.push_back({});
  if (s.friction()) {
    s.rot.push_back({0, 0, 0, 1.0 / (0.4 * mass * radius * radius)});
    s.torque.push_back({});
  }
  s.x_build.push_back(x);
  s.ids.push_back(s.next_id++);
  s.types.push_back(type);
  s.mat.push_back(material);
  if (s.sleeping()) {
    s.state.push_back(0);
    s.sleep_aux.push_back({});
  }
  return s.hot.size() - 1;
}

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
  double bar_min = 1e300;
  for (int a = 0; a < nmat; ++a) {
    for (int b = 0; b < nmat; ++b) {
      if (!count[a] || !count[b]) continue;
      const Material &ma = mats[a], &mb = mats[b];
      const int k = uniform ? 0 : a * nmat + b;
      const double ra = nominal_r(a), rb = nominal_r(b);
      PairScale sc;
      pair_mass_radius(a, b, sc.m_eff, sc.r_eff);
      sc.e_star = effective_youngs_modulus(ma, mb);
      sc.r_small = std::min(ra, rb);
      sc.size = std::min(1.0, rmin_m[a] / ra);  // contact time scales with R at fixed material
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
      bar_min = std::min(bar_min, std::min(bar_wave_speed(ma), bar_wave_speed(mb)));
    }
  }
  double tr = 1e300;
  for (int a = 0; a < nmat; ++a)
    if (count[a]) tr = std::min(tr, rayleigh_time(mats[a], rmin_m[a]));
  rayleigh_min = tr;
  this->rmin = rmin;

  const StepRules rules = step_rules(vmax, vmax);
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
    rep.rest_dt = std::max(rep.dt, step_rules(v0, v0).dt);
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

// Whether a pair left out of the lists (or a wall) may now be touching. A pair was left out
// with a gap of at least h_i + h_j (the half skins), and since the last rebuild its distance
// changed by at most |d_i - d_j| <= min(|d_i| + |d_j|, the diagonal of the displacements'
// bounding box): the lists hold while the two largest |d_i| - h_i add up to less than zero and
// that diagonal stays below the smallest listing distance, twice the base half skin. (The usual
// test, max |d| < skin / 2, rebuilds twice as often when a few grains, or a projectile's grains
// together, move through resting ones.) Walls do not move: a zero displacement with the base
// half skin is in both tests (it also stands for any resting grain).
bool System::Impl::needs_rebuild() const {
  const double hb = base_half_skin();
  double m1 = -hb, m2 = -hb;
  const double z = opt.effects.walls ? 0.0 : 1e300;
  double lo[3] = {z, z, z}, hi[3] = {-z, -z, -z};
  for (const ThreadData& T : td) {
    for (double d2 : {T.disp1, T.disp2}) keep_two_largest(m1, m2, d2);
    for (int a = 0; a < 3; ++a)
      lo[a] = std::min(lo[a], T.disp_lo[a]), hi[a] = std::max(hi[a], T.disp_hi[a]);
  }
  double box2 = 0.0;
  for (int a = 0; a < 3; ++a) box2 += hi[a] > lo[a] ? (hi[a] - lo[a]) * (hi[a] - lo[a]) : 0.0;
  return m1 + m2 >= 0.0 && box2 >= 4.0 * hb * hb;
}

StepRules System::Impl::step_rules(double v_contact, double v_move) const {
  StepRules r;
  r.contact_time = r.hertz_time = 1e300;
  for (const PairScale& p : scales) {
    double tc;
    if (p.hertz) {
      const double T = hertz_time_unit(p.k_hertz_r, p.m_eff, v_contact);
      tc = p.duration * T;
      r.overlap = std::max(r.overlap, p.overlap * v_contact * T / p.r_small);
    } else {
      tc = p.duration / p.w0;
      r.overlap = std::max(r.overlap, p.overlap * v_contact / p.w0 / p.r_small);
    }
    r.contact_time = std::min(r.contact_time, tc * p.size);
    r.hertz_time = std::min(r.hertz_time, hertz_elastic_contact_time(p.e_star, p.r_eff, p.m_eff,
                                                                     v_contact) * p.size);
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
// among its list pairs and wall entries (|v_i - v_j|, and for a touching pair the speed its
// stored elastic energy releases: |v|^2 + 2 E / m*), and the fastest grain.
template <class N>
void range_speeds(const System::Impl& s, const std::vector<PairParam<N>>& pp, ThreadData& T) {
  double vrel2 = 0.0, vabs2 = 0.0;
  for (std::size_t i = T.begin; i < T.end; ++i) {
    const Hot& pi = s.hot[i];
    vabs2 = std::max(vabs2, pi.vx * pi.vx + pi.vy * pi.vy + pi.vz * pi.vz);
    for (std::uint32_t k = T.offsets[i - T.begin]; k < T.offsets[i - T.begin + 1]; ++k) {
      const Hot& pj = s.hot[T.nbr[k]];
      const double vx = pi.vx - pj.vx, vy = pi.vy - pj.vy, vz = pi.vz - pj.vz;
      double v2 = vx * vx + vy * vy + vz * vz;
      const double dx = pi.x - pj.x, dy = pi.y - pj.y, dz = pi.z - pj.z;
      const double rs = pi.r + pj.r, d2 = dx * dx + dy * dy + dz * dz;
      if (d2 < rs * rs) {
        const auto& P = pp[s.uniform ? 0 : s.mat[i] * s.nmat + s.mat[T.nbr[k]]];
        const double m_eff = 1.0 / (pi.inv_m + pj.inv_m);
        v2 += 2.0 * N::elastic_energy(P.n, rs - std::sqrt(d2), pi.r * pj.r / rs) / m_eff;
      }
      vrel2 = std::max(vrel2, v2);
    }
  }
  for (const WallEntry& w : T.walls) {
    const Hot& p = s.hot[w.i];
    double v2 = p.vx * p.vx + p.vy * p.vy + p.vz * p.vz;
    const double dist = wall_distance(p, w.w, s.box);
    if (dist < p.r) {
      const auto& P = pp[s.uniform ? 0 : s.mat[w.i] * s.nmat + s.box.wall_material];
      v2 += 2.0 * N::elastic_energy(P.n, p.r - dist, p.r) * p.inv_m;
    }
    vrel2 = std::max(vrel2, v2);
  }
  T.vrel2 = vrel2;
  T.vabs2 = vabs2;
}
}  // namespace

void System::Impl::adapt() {
  const bool hz = opt.model == NormalModel::kHertz;
#pragma omp parallel num_threads(nthreads)
  {
    ThreadData& T = td[omp_get_thread_num()];
    if (hz) range_speeds<HertzNormal>(*this, hertz, T);
    else range_speeds<HookeNormal>(*this, hooke, T);
  }
  double vrel2 = 0.0, vabs2 = 0.0;
  for (const ThreadData& T : td) vrel2 = std::max(vrel2, T.vrel2), vabs2 = std::max(vabs2, T.vabs2);
  // Contacts: the margin, capped at the speed start() set the step for (or the measured one, if
  // faster). Displacement: the full margin, so a grain must double its speed between two
  // updates to move more than max_step_fraction R in a step (Diagnostics::fast_moves).
  const double vc = std::max(opt.adapt_min_speed,
                             std::min(opt.adapt_margin * std::sqrt(vrel2),
                                      std::max(v_start, std::sqrt(vrel2))));
  const double vm = std::max(opt.adapt_min_speed, opt.adapt_margin * std::sqrt(vabs2));
  const double want = std::min(step_rules(vc, vm).dt, rest_dt);
  const double next = std::min(want, opt.adapt_growth * dt);
  ++dt_updates;
  v_bound = vc;
  if (next != dt) {
    change_dt(next);
    dt_log.push_back({nstep, t, dt, vc});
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
  s.kernel = s.opt.model == NormalModel::kHertz
                 ? pick_kernel<HertzNormal>(s.opt.effects, s.sleeping())
                 : pick_kernel<HookeNormal>(s.opt.effects, s.sleeping());
  // A start() begins a phase: its per-contact counts and their extremes count from here, so a
  // projectile's overlaps are not mixed with the bed's (the lifetime sums, steps, rebuilds and
  // wall time, go on).
  for (ThreadData& T : s.td) T.clear_counts();
  // Everything starts awake (a restart or a new projectile re-examines the whole bed).
  if (s.sleeping()) {
    s.state.assign(s.n(), 0);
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
  // An adaptive run's state file goes on with its own step, speed bound and lists.
  const bool adaptive_restart = rep.adaptive && s.restart_v_bound > 0.0 &&
                                s.restart_vh.size() == s.n() && s.restart_xb.size() == s.n();
  if (adaptive_restart) {
    s.dt = s.restart_dt;
    s.v_bound = s.restart_v_bound;
    s.v_start = s.restart_v_start;
  }
  for (std::size_t i = 0; i < s.n(); ++i) {
    s.hot[i].vx = vfull[i].x, s.hot[i].vy = vfull[i].y, s.hot[i].vz = vfull[i].z;
    s.vh[i] = vfull[i];
  }
  // A sleeper's saved force is marked unknown (it was partial): such a file restarts by
  // recomputing the forces.
  bool exact = s.restart_vh.size() == s.n() && s.restart_dt == s.dt;
  for (std::size_t i = 0; exact && i < s.restart_f.size(); ++i)
    exact = std::isfinite(s.restart_f[i].x);
  if (exact) {  // a restart at the same step: the saved integrator state, in file order
    for (std::size_t i = 0; i < s.n(); ++i) {
      s.hot[i].vx = s.restart_vp[i].x, s.hot[i].vy = s.restart_vp[i].y;
      s.hot[i].vz = s.restart_vp[i].z;
      s.vh[i] = s.restart_vh[i];
    }
  }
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
      s.half_skin = s.restart_hs;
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
    s.force = s.restart_f;
    if (s.friction()) s.torque = s.restart_t;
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
  s.dt_updates = 0;
  s.dt_log.assign(1, {s.nstep, s.t, s.dt, rep.adaptive ? s.v_bound : rep.max_speed});
  return rep;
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
  compute_forces();
  t += dt;
  ++nstep;
  ++diag.steps;
  if (adapt_due()) {
    adapt();
    rebuilt = false;
  }
}

// Up to max_steps whole steps in one parallel region, two barriers each: after the drift (the
// forces read every position) and after the pair loops (reactions cross ranges); each range's
// merge of its reactions runs straight into its next kick and drift, which touch only that
// range. (step()'s separate regions meet five times a step.) It stops before a step that needs
// new lists (its kick and drift done: rebuild_due, finished by finish_step) and after a step
// that is due an adaptive update. The same operations in the same order as step(): bitwise the
// same results.
long System::Impl::run_fused(long max_steps, bool& rebuild_due) {
  const bool adaptive = adaptive_on();
  const long every = std::max(1, opt.adapt_every);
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
      kernel(*this, T);
#pragma omp barrier
      merge_reactions(tid);
      ++k;
      if (k == max_steps || (adaptive && (nstep + k) % every == 0)) {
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
    } else if (s.adapt_due()) {
      s.adapt();
      s.rebuilt = false;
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

std::size_t System::size() const { return impl_->n(); }
double System::time() const { return impl_->t; }
double System::dt() const { return impl_->dt; }
long System::steps() const { return impl_->nstep; }
const SystemOptions& System::options() const { return impl_->opt; }
const std::vector<Material>& System::materials() const { return impl_->mats; }
const Box& System::box() const { return impl_->box; }
const std::vector<StepChange>& System::dt_history() const { return impl_->dt_log; }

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

Vec3 System::position(std::size_t i) const {
  const Hot& p = impl_->hot[i];
  return {p.x, p.y, p.z};
}
Vec3 System::velocity(std::size_t i) const {
  const Impl& s = *impl_;
  if (!s.started || i >= s.pending_from) return s.vh[i];
  if (s.asleep(i)) return {};
  const Vec3 a = s.accel(i);
  return {s.vh[i].x + 0.5 * s.dt * a.x, s.vh[i].y + 0.5 * s.dt * a.y,
          s.vh[i].z + 0.5 * s.dt * a.z};
}
Vec3 System::angular_velocity(std::size_t i) const {
  if (!impl_->friction()) return {};
  const Rot& w = impl_->rot[i];
  return {w.x, w.y, w.z};
}
double System::radius(std::size_t i) const { return impl_->hot[i].r; }
double System::mass(std::size_t i) const { return 1.0 / impl_->hot[i].inv_m; }
std::uint32_t System::id(std::size_t i) const { return impl_->ids[i]; }
int System::type(std::size_t i) const { return impl_->types[i]; }
int System::material(std::size_t i) const { return impl_->mat[i]; }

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

// ---------------------------------------------------------------------------------------------
// Restart files: a header, then per particle id, type, material, x, r, full velocity, omega;
// then the carried tangential histories; then (version 4) a flag: 1 the adaptive step's state
// (the speed bound, start()'s speed and the lists' reference positions), (version 5) 2 the
// lists' reference positions alone (a fixed step): a restart rebuilds the very lists the run
// had, whose rows (ordered by gap when built) set the order of the force sums.

namespace {
constexpr char kMagic[8] = {'E', 'J', 'D', 'E', 'M', '0', '0', '6'};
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
      const Vec3 f = !run ? Vec3{} : s.asleep(i) ? Vec3{unknown, unknown, unknown} : s.force[i];
      const Vec3 tq = run && s.friction() ? s.torque[i] : Vec3{};
      const double rec[22] = {s.hot[i].x, s.hot[i].y, s.hot[i].z, s.hot[i].r, v.x,  v.y,
                              v.z,        w.x,        w.y,        w.z,        h.x,  h.y,
                              h.z,        pv.x,       pv.y,       pv.z,       f.x,  f.y,
                              f.z,        tq.x,       tq.y,       tq.z};
      os.write(reinterpret_cast<const char*>(rec), sizeof(rec));
    }
    const std::vector<Carried> h = s.started ? s.collect_histories() : s.carry;
    put(os, static_cast<std::uint64_t>(h.size()));
    for (const Carried& c : h) put(os, c);
    const bool adaptive = s.started && s.adaptive_on() &&
                          s.pending_from == s.n() && std::isfinite(s.v_bound) &&
                          s.x_build.size() == s.n();
    const bool lists = s.started && s.pending_from == s.n() && s.x_build.size() == s.n();
    put(os, static_cast<std::uint8_t>(adaptive ? 1 : lists ? 2 : 0));
    if (adaptive) {
      put(os, s.v_bound);
      put(os, s.v_start);
    }
    if (adaptive || lists) {
      for (const Vec3& x : s.x_build) put(os, x);
      put(os, s.base_half_skin());
      for (std::size_t i = 0; i < s.n(); ++i)
        put(os, i < s.half_skin.size() ? s.half_skin[i] : s.base_half_skin());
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
      (std::memcmp(magic, kMagic, 8) != 0 && std::memcmp(magic, kMagic5, 8) != 0 &&
       std::memcmp(magic, kMagic4, 8) != 0 && std::memcmp(magic, kMagic3, 8) != 0))
    throw InputError(file.string() + ": not an ejecta DEM state file");
  const bool v6 = std::memcmp(magic, kMagic, 8) == 0;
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
  s.restart_v_bound = s.restart_v_start = 0.0;
  std::uint8_t adaptive = 0;
  if (v4 && !get(is, adaptive)) throw InputError(file.string() + ": truncated adaptive state");
  if (adaptive > (v5 ? 2 : 1)) throw InputError(file.string() + ": bad list state flag");
  if (adaptive == 1 && (!get(is, s.restart_v_bound) || !get(is, s.restart_v_start)))
    throw InputError(file.string() + ": truncated adaptive state");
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
  s.t = t;
  s.nstep = nstep;
  s.dt = dt;
  s.restart_dt = dt;
  s.started = false;
  s.pending_from = 0;
}

}  // namespace ejecta::dem
