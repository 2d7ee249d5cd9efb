// The contact forces: the one neighbour loop (force_kernel), instantiated per contact law and
// effect set, its vectorised batches of touching pairs (evaluate_batch), and the merge of the
// reactions queued across thread ranges.
#include "system_impl.hpp"

#include <omp.h>

#include <cmath>
#include <cstddef>
#include <cstring>
#include <numbers>
#include <type_traits>

namespace ejecta::dem {

// The pair loop and its helpers have internal linkage: GCC then inlines each kernel's batch code
// into it as local code (with the COMDAT linkage of a template it would keep the sleeping
// kernels' flush out of line).
namespace {

// Area of the circle where spheres of radii a and b at centre distance d < a + b intersect:
// pi a_c^2 with a_c^2 = (d - a - b)(d + a - b)(d - a + b)(d + a + b) / (-4 d^2).
inline double contact_area(double d, double a, double b) {
  if (!(d > 0.0)) return std::numbers::pi * std::min(a, b) * std::min(a, b);
  const double q = (d - a - b) * (d + a - b) * (d - a + b) * (d + a + b);
  return std::max(0.0, -0.25 * std::numbers::pi * q / (d * d));
}

// Four doubles that the pair loop's search computes and writes as one vector (GCC's and clang's
// vector extensions) and the batch evaluation reads back as four components.
using Lanes4 = double __attribute__((vector_size(32)));
// (Built without AVX, GCC warns that passing such a vector by value has another ABI there, at
// these helpers and at the pair loop's calls of them; all have internal linkage and the helpers
// are inlined, so no call crosses an ABI. GCC reports it for the kernels' instantiations after
// the file's last line, where no pop could restore it: it stays off for the rest of the file.)
#pragma GCC diagnostic ignored "-Wpsabi"
struct alignas(32) Quad {
  double a, b, c, d;
};

inline Lanes4 load4(const double* p) {
  Lanes4 v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

inline void store4(Quad& q, Lanes4 v) {
  std::memcpy(&q, &v, sizeof v);
}

// The first three lanes of a, the fourth of b.
inline Lanes4 first3(Lanes4 a, Lanes4 b) {
  return __builtin_shufflevector(a, b, 0, 1, 2, 7);
}

// The pair loop reads a grain's position and radius, its velocity and inverse mass, and its
// spin and inverse inertia each as four consecutive doubles (load4 from the first).
static_assert(offsetof(Hot, r) == offsetof(Hot, x) + 3 * sizeof(double));
static_assert(offsetof(Hot, inv_m) == offsetof(Hot, vx) + 3 * sizeof(double));
static_assert(offsetof(Rot, inv_i) == offsetof(Rot, x) + 3 * sizeof(double));

// Touching pairs between the pair loop's search and their forces: what each pair's force needs,
// copied from the two grains' records, and what the force pass gives back. kBatch pairs of 38
// doubles' worth: 19.5 kB, in the first-level cache. The inputs are records of four (Quad),
// written by the search with one vector store each; the outputs one array per component.
constexpr int kBatch = 64;
struct alignas(64) PairBatch {
  int n = 0;
  alignas(64) std::uint32_t k[kBatch], i[kBatch], j[kBatch], param[kBatch];
  // In: the centre offset i - j and r_j; the relative velocity and inv_m_i + inv_m_j; with
  // friction r_i w_i + r_j w_j and r_i, and the history; with rolling w_i - w_j and
  // inv_I_i + inv_I_j.
  Quad pos[kBatch], vel[kBatch], spin[kBatch], hist[kBatch], roll[kBatch];
  // Out: the force on i (j gets minus it), the torques on i and on j, the new history (apart
  // from the old one, so that a batch can be evaluated again).
  alignas(64) double fx[kBatch], fy[kBatch], fz[kBatch];
  alignas(64) double tix[kBatch], tiy[kBatch], tiz[kBatch];
  alignas(64) double tjx[kBatch], tjy[kBatch], tjz[kBatch];
  alignas(64) double new_hx[kBatch], new_hy[kBatch], new_hz[kBatch];
  // Each pair's overlap, approach speed and speed where it counts (beyond the warning, the bar
  // wave, the step's bound), else 0.
  alignas(64) double overlap[kBatch], supersonic[kBatch], over_bound[kBatch];
  // The adaptive step's speed (squared) of the pair, where the pass takes it (range_speeds).
  alignas(64) double speed2[kBatch];
};

struct StepConstants {
  double dt, inv_dt, dt_hist, warn, vbound;
};

// A batch's counts of contact-steps: overlaps beyond the warning, faster than the bar wave,
// faster than the step's bound, and first touches.
struct BatchCounts {
  long over = 0, super = 0, bound = 0, entries = 0;
};

// The forces of a batch of touching pairs, lane by lane (no branches: both sides of each choice
// are computed and one kept), and the overlap, wave-speed and step-bound counts. kEntry: with
// the exact impulse of a first touch's partial step; without, the pass only counts the first
// touches (the lanes that would need it). kUniform: one parameter set for all pairs (B.param
// unread).
template <class N, bool kFric, bool kRoll, bool kCoh, bool kSpeeds, bool kEntry, bool kUniform>
BatchCounts evaluate_lanes(PairBatch& B, const PairParam<N>* pp, const StepConstants& sc) {
  const double dt = sc.dt, inv_dt = sc.inv_dt, dt_hist = sc.dt_hist, warn = sc.warn,
               vbound = sc.vbound;
  // The counts are at most kBatch. As 32-bit integers they also keep the loop at 16 lanes: GCC
  // takes the lane count from the narrowest type, and with 64-bit counts and the parameters
  // not indexed it took 8 (and other lanes went through the scalar remainder, which contracts
  // the products into other fused multiply-adds: results changed at round-off).
  int n_over = 0, n_super = 0, n_bound = 0, n_entry = 0;
  const int n = B.n;
  // (The extremes are taken in a loop of their own: clang vectorises no floating-point maximum
  // without -ffinite-math-only.)
#pragma omp simd reduction(+ : n_over, n_super, n_bound, n_entry)
  for (int q = 0; q < n; ++q) {
    const PairParam<N>& P = pp[kUniform ? 0 : B.param[q]];
    const double dx = B.pos[q].a, dy = B.pos[q].b, dz = B.pos[q].c;
    const double ri = B.spin[q].d, rj = B.pos[q].d, rs = ri + rj;
    const double d = std::sqrt(dx * dx + dy * dy + dz * dz);
    const double invd = d > 0.0 ? 1.0 / d : 0.0;
    const double nx = dx * invd, ny = dy * invd, nz = dz * invd;  // from j to i
    const double delta = rs - d;
    const double vrx = B.vel[q].a, vry = B.vel[q].b, vrz = B.vel[q].c;
    const double vn = -(vrx * nx + vry * ny + vrz * nz);  // approach speed
    const double m_eff = 1.0 / B.vel[q].d;
    const double r_eff = ri * rj / rs;
    const ContactForce c = N::evaluate(P.n, delta, vn, m_eff, r_eff);
    const bool entry = delta < vn * dt;  // first touch within this step (so vn > 0)
    n_entry += entry;
    // (Without kEntry c.fd still goes through the same choice: written as fd = c.fd, the
    // results differed from the pass with kEntry at round-off, the compiler free to contract
    // fn's sum differently.)
    double fd_entry = 0.0;
    if constexpr (kEntry) {
      const double vn_entry = entry ? vn : 1.0;
      fd_entry =
          N::entry_impulse(P.n, vn_entry, m_eff, r_eff, delta / vn_entry + 0.5 * dt) * inv_dt;
    }
    const double fd = entry ? fd_entry : c.fd;
    const double fn = c.fe + fd > 0.0 ? c.fe + fd : 0.0;

    const double rmin = ri < rj ? ri : rj;
    const bool over = delta > warn * rmin;
    n_over += over;
    B.overlap[q] = over ? delta : 0.0;
    const bool super = vn > P.bar_speed;
    n_super += super;
    B.supersonic[q] = super ? vn : 0.0;
    const bool bound = vn > vbound;
    n_bound += bound;
    B.over_bound[q] = bound ? vn : 0.0;
    if constexpr (kSpeeds)
      B.speed2[q] =
          touching_pair_speed2<N>(P.n, vrx * vrx + vry * vry + vrz * vrz, delta, r_eff, m_eff);

    // Cohesion (SJKR): an attraction k A over the contact area A = pi a^2 of the two spheres'
    // intersection circle, added after the clamp (so the pair may pull); friction is capped
    // by the repulsive force alone.
    double fnet = fn;
    if constexpr (kCoh) fnet -= P.cohesion * contact_area(d, ri, rj);
    double Fx = fnet * nx, Fy = fnet * ny, Fz = fnet * nz;
    if constexpr (kFric) {
      // Relative velocity of the contact points: v_i - v_j - (r_i w_i + r_j w_j) x n.
      const double ax = B.spin[q].a, ay = B.spin[q].b, az = B.spin[q].c;
      const double vcx = vrx - (ay * nz - az * ny), vcy = vry - (az * nx - ax * nz),
                   vcz = vrz - (ax * ny - ay * nx);
      const double vcn = vcx * nx + vcy * ny + vcz * nz;
      const double vtx = vcx - vcn * nx, vty = vcy - vcn * ny, vtz = vcz - vcn * nz;
      double hx = B.hist[q].a, hy = B.hist[q].b, hz = B.hist[q].c;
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
      B.new_hx[q] = slide ? -(ftx + c.ct * vtx) * ikt : hx;
      B.new_hy[q] = slide ? -(fty + c.ct * vty) * ikt : hy;
      B.new_hz[q] = slide ? -(ftz + c.ct * vtz) * ikt : hz;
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
        const double wrx = B.roll[q].a, wry = B.roll[q].b, wrz = B.roll[q].c;
        const double wr = std::sqrt(wrx * wrx + wry * wry + wrz * wrz);
        const double i_eff = 1.0 / B.roll[q].d;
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
  return {n_over, n_super, n_bound, n_entry};
}

template <class N, bool kFric, bool kRoll, bool kCoh, bool kSpeeds>
void evaluate_batch(PairBatch& B, const PairParam<N>* pp, const StepConstants& sc, bool uniform,
                    ThreadData& T) {
  // With one parameter set the lanes read it as constants; indexed, each lane loads its own
  // (GCC gathers them element by element).
  auto lanes = [&]<bool kEntry>() {
    return uniform ? evaluate_lanes<N, kFric, kRoll, kCoh, kSpeeds, kEntry, true>(B, pp, sc)
                   : evaluate_lanes<N, kFric, kRoll, kCoh, kSpeeds, kEntry, false>(B, pp, sc);
  };
  // A first touch's impulse costs each lane two more square roots and two more divisions. Few
  // batches have one (on the benchmark bed 0.1 % at rest, 0.6 % in the 100 m/s impact): a batch
  // that has is evaluated again with them.
  BatchCounts c = lanes.template operator()<false>();
  if (c.entries > 0) c = lanes.template operator()<true>();
  T.overlap_events += c.over;
  T.supersonic += c.super;
  T.over_bound += c.bound;
  for (int q = 0; q < B.n; ++q) {
    T.fastest = std::max(T.fastest, B.supersonic[q]);
    if constexpr (kSpeeds) T.vrel2 = std::max(T.vrel2, B.speed2[q]);
  }
  // The ratios, only in the few batches with a pair past the warning or the bound (in the
  // vectorised loop they cost every lane two more divisions: 1.2-2.5 % of the step on the
  // benchmark bed). The other pairs hold 0, which leaves the maxima (never below 0) as they are.
  if (c.over > 0)
    for (int q = 0; q < B.n; ++q)  // r_i and r_j in the fourth lanes
      T.worst_overlap = std::max(T.worst_overlap, B.overlap[q] / std::min(B.spin[q].d, B.pos[q].d));
  if (c.bound > 0)
    for (int q = 0; q < B.n; ++q)
      T.worst_over = std::max(T.worst_over, B.over_bound[q] / sc.vbound);
}

// kSpeeds: the pass also takes the adaptive step's speeds (ThreadData::vrel2 ..), the values
// range_speeds (time_step.cpp) would find over the same records, so that the step which ends
// with an update of the step does not read every list pair a second time.
template <class N, bool kFric, bool kRoll, bool kSleep, bool kCoh, bool kSpeeds>
void force_kernel(System::Impl& s, ThreadData& T) {
  static_assert(!(kSleep && kSpeeds), "a sleeping pass leaves the speeds to range_speeds");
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
  const double vbound = s.v_bound, vwall_bound = s.v_wall_bound;
  const std::size_t begin = T.begin, end = T.end;
  // The neighbour records are fetched kAhead list entries (~4 rows) before use: once the grains
  // outgrow the cache much of the loop waits for hot[j] (17 % of its profile at that one load on
  // paper_full's 1.14e6 grains). Measured interleaved there: 6-11 % less time per step; a 50k
  // bed, which fits the cache: no change. The force and torque that the batch adds into j's are
  // fetched with them (for writing): 2 % less time per step in paper_full's impact.
  const std::size_t n_nbr = T.nbr.size();
  constexpr std::size_t kAhead = 16;
  const std::uint32_t* nbr = T.nbr.data();
  const std::uint32_t* offsets = T.offsets.data();
  Vec3* hist = kFric ? T.hist.data() : nullptr;

  for (std::size_t i = begin; i < end; ++i) {
    f[i] = {};
    if constexpr (kFric) tq[i] = {};
  }
  T.remote.clear();
  T.speeds_taken = kSpeeds;
  double vrel2 = 0.0, vwall2 = 0.0, vabs2 = 0.0;  // kSpeeds: the pairs apart, walls, grains
  if constexpr (kSpeeds) T.vrel2 = 0.0;

  // The touching pairs go through in batches (PairBatch): found and copied row by row, their
  // forces evaluated for the whole batch in one vectorised loop (evaluate_batch), then added to
  // the grains in the batch's order. One pair at a time, the loop waited on its chain of three
  // square roots and three divisions.
  PairBatch B;
  int nb = 0;  // the batch's pairs so far, in a register while the walk runs (B.n at each flush)
  auto flush = [&] {
    B.n = nb;
    const StepConstants sc{dt, inv_dt, dt_hist, warn, vbound};
    evaluate_batch<N, kFric, kRoll, kCoh, kSpeeds>(B, pp.data(), sc, uniform, T);
    for (int q = 0; q < nb; ++q) {
      const std::uint32_t i = B.i[q], j = B.j[q];
      f[i].x += B.fx[q];
      f[i].y += B.fy[q];
      f[i].z += B.fz[q];
      if constexpr (kFric) {
        hist[B.k[q]] = {B.new_hx[q], B.new_hy[q], B.new_hz[q]};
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
        std::uint32_t marks = 0;
        if constexpr (kSleep) {
          if (st[i] & kFast) marks |= kMarkHot;
          if ((st[i] & kChanged) && (st[j] & kAsleep)) marks |= kMarkShift;
        }
        Remote r{j, marks, {-B.fx[q], -B.fy[q], -B.fz[q]}, {0, 0, 0}};
        if constexpr (kFric) r.t[0] = B.tjx[q], r.t[1] = B.tjy[q], r.t[2] = B.tjz[q];
        T.remote.push_back(r);
      }
    }
    nb = 0;
  };

  // The walk fills a batch and returns, and the flush runs between walks: with the flush inside
  // the walk's loop, GCC kept the loop's index and bounds on the stack.
  std::size_t row = begin;  // where the next walk starts: its row and list entry
  std::uint32_t entry = offsets[0];
  auto walk = [&] {
    std::uint32_t k = entry;
    double vrel2_w = vrel2, vabs2_w = vabs2;
    for (std::size_t i = row; i < end; ++i) {
      // The row's grain as two vectors, its scalars taken from them (with a copy of the record,
      // stored to the stack as one 64-byte vector and read back as scalars: 0.5-0.8 % fewer
      // particle-steps per second on one thread, the benchmark bed).
      const Lanes4 pos_i = load4(&hot[i].x), vel_i = load4(&hot[i].vx);
      const double xi = pos_i[0], yi = pos_i[1], zi = pos_i[2], r_i = pos_i[3];
      Lanes4 w_i{};
      if constexpr (kFric) w_i = load4(&rot[i].x);
      const std::uint32_t k1 = offsets[i - begin + 1];
      std::uint8_t si = 0;  // the row's sleeping state (kSleep only)
      if constexpr (kSleep) si = st[i];
      const bool sleeper = si & kAsleep;
      const int mi = uniform ? 0 : mat[i] * nmat;
      if constexpr (kSpeeds)
        vabs2_w =
            std::max(vabs2_w, vel_i[0] * vel_i[0] + vel_i[1] * vel_i[1] + vel_i[2] * vel_i[2]);
      for (; k < k1; ++k) {
        const std::uint32_t j = nbr[k];
        if (k + kAhead < n_nbr) {
          const std::uint32_t ja = nbr[k + kAhead];
          // Sleepers sit among sleepers: a sleeper row's sleeping neighbours are not read.
          bool skip = false;
          if constexpr (kSleep) skip = sleeper && (st[ja] & kAsleep);
          if (!skip) {
            __builtin_prefetch(&hot[ja]);
            __builtin_prefetch(&f[ja], 1);
            if constexpr (kFric) __builtin_prefetch(&rot[ja]), __builtin_prefetch(&tq[ja], 1);
          }
        }
        // Two sleepers: frozen against each other, nothing to compute (their history is kept).
        // When one of them has just fallen asleep, the other's force from awake grains loses
        // this contact: both take the jump into their reference.
        if constexpr (kSleep)
          if (sleeper && (st[j] & kAsleep)) {
            if ((si | st[j]) & kChanged) {
              s.marks[i] |= kMarkShift;
              if (j >= begin && j < end)
                s.marks[j] |= kMarkShift;
              else
                T.remote.push_back({j, kMarkShift, {0, 0, 0}, {0, 0, 0}});
            }
            continue;
          }
        const Hot& pj = hot[j];
        const double dx = xi - pj.x, dy = yi - pj.y, dz = zi - pj.z;
        const double d2 = dx * dx + dy * dy + dz * dz;
        const double rs = r_i + pj.r;
        const bool touch = d2 < rs * rs;
        if constexpr (kSleep) {
          if (!touch) {
            if constexpr (kFric) hist[k] = {};
            continue;
          }
          // Touches of fast grains, for the next step's sleep decisions.
          const std::uint8_t sj = st[j];
          if (sj & kFast) s.marks[i] |= kMarkHot;
          // A sleeper whose touching grain has just woken gains this contact's force.
          if (sleeper && (sj & kChanged)) s.marks[i] |= kMarkShift;
          if (j >= begin && j < end) {
            if (si & kFast) s.marks[j] |= kMarkHot;
            if ((si & kChanged) && (sj & kAsleep)) s.marks[j] |= kMarkShift;
          }
        }
        // The pair's record goes into the batch's next slot whether it touches or not, and the
        // slot is kept only when it does: no branch for the loop to mispredict where two in five
        // of the list pairs are apart (the benchmark bed at rest).
        const int q = nb;
        nb += touch;
        B.k[q] = k, B.i[q] = static_cast<std::uint32_t>(i), B.j[q] = j;
        if (!uniform) B.param[q] = mi + mat[j];
        const Lanes4 pos_j = load4(&pj.x), vel_j = load4(&pj.vx), dv = vel_i - vel_j;
        store4(B.pos[q], first3(pos_i - pos_j, pos_j));
        store4(B.vel[q], first3(dv, vel_i + vel_j));
        // Apart: the relative speed (a touching pair's is in its batch).
        if constexpr (kSpeeds)
          vrel2_w = std::max(vrel2_w, touch ? 0.0 : dv[0] * dv[0] + dv[1] * dv[1] + dv[2] * dv[2]);
        if constexpr (kFric) {
          const Rot& wj = rot[j];
          const Lanes4 w_j = load4(&wj.x);
          store4(B.spin[q], first3(r_i * w_i + pj.r * w_j, pos_i));
          // A touching pair's history comes back from the batch; a pair apart has none.
          Vec3& h = hist[k];
          B.hist[q].a = h.x, B.hist[q].b = h.y, B.hist[q].c = h.z;
          h = {};
          if constexpr (kRoll) store4(B.roll[q], first3(w_i - w_j, w_i + w_j));
        } else {
          store4(B.spin[q], pos_i);  // r_i in the fourth lane
        }
        if (nb == kBatch) {
          row = i, entry = k + 1;
          vrel2 = vrel2_w, vabs2 = vabs2_w;
          return;
        }
      }
    }
    row = end;
    vrel2 = vrel2_w, vabs2 = vabs2_w;
  };
  while (row < end) {
    walk();
    flush();
  }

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
      if constexpr (kSpeeds) vwall2 = std::max(vwall2, wall_normal_speed2(pi, w));
      continue;
    }
    const Vec3 n = wall_normal(w);
    const double vn = -(pi.vx * n.x + pi.vy * n.y + pi.vz * n.z);
    const double m_eff = 1.0 / pi.inv_m;
    const PairParam<N>& P = pp[uniform ? 0 : mat[i] * nmat + s.box.wall_material];
    if constexpr (kSpeeds)
      vwall2 = std::max(vwall2, touching_wall_speed2<N>(P.n, vn * vn, delta, pi.r, pi.inv_m));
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
    if (vn > vwall_bound) {
      ++T.over_bound;
      if (vn > T.worst_over * vwall_bound) T.worst_over = vn / vwall_bound;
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
  if constexpr (kSpeeds) {
    T.vrel2 = std::max(T.vrel2, vrel2);
    T.vwall2 = vwall2;
    T.vabs2 = vabs2;
  }
}

template <class N, bool kSleep, bool kCoh, bool kSpeeds>
Kernel kernel_for(const Effects& e) {
  if (!e.friction) return &force_kernel<N, false, false, kSleep, kCoh, kSpeeds>;
  if (!e.rolling) return &force_kernel<N, true, false, kSleep, kCoh, kSpeeds>;
  return &force_kernel<N, true, true, kSleep, kCoh, kSpeeds>;
}

template <class N, bool kCoh>
Kernel kernel_for(const Effects& e, bool sleeping, bool speeds) {
  if (sleeping) return speeds ? nullptr : kernel_for<N, true, kCoh, false>(e);
  return speeds ? kernel_for<N, false, kCoh, true>(e) : kernel_for<N, false, kCoh, false>(e);
}

}  // namespace

template <class N>
Kernel pick_kernel(const Effects& e, bool sleeping, bool speeds) {
  return e.cohesion ? kernel_for<N, true>(e, sleeping, speeds)
                    : kernel_for<N, false>(e, sleeping, speeds);
}

template Kernel pick_kernel<HertzNormal>(const Effects& e, bool sleeping, bool speeds);
template Kernel pick_kernel<HookeNormal>(const Effects& e, bool sleeping, bool speeds);

void System::Impl::compute_forces(bool speeds) {
  const Kernel k = speeds && kernel_speeds ? kernel_speeds : kernel;
#pragma omp parallel num_threads(nthreads)
  {
    const int tid = omp_get_thread_num();
    k(*this, td[tid]);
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
      if (r.marks) marks[r.j] |= static_cast<std::uint8_t>(r.marks);  // sleeping only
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
  // wakes it at the next drift. A touching grain falling asleep or waking changes which
  // contacts are evaluated, not the forces: that jump goes into the reference.
  if (sleeping()) {
    const double rate = opt.sleep_speed / (std::max(1, opt.sleep_steps) * dt);
    for (std::size_t i = T.begin; i < T.end; ++i) {
      if (!(state[i] & kAsleep)) continue;
      SleepAux& a = sleep_aux[i];
      const bool shift = marks[i] & kMarkShift;
      marks[i] &= static_cast<std::uint8_t>(~kMarkShift);
      if (a.fresh) {
        a.f_ref = a.f_last = force[i];
        a.fresh = 0;
        continue;
      }
      if (shift) {
        a.f_ref.x += force[i].x - a.f_last.x;
        a.f_ref.y += force[i].y - a.f_last.y;
        a.f_ref.z += force[i].z - a.f_last.z;
      }
      a.f_last = force[i];
      const double dx = force[i].x - a.f_ref.x, dy = force[i].y - a.f_ref.y,
                   dz = force[i].z - a.f_ref.z;
      const double limit = rate / hot[i].inv_m;
      if (dx * dx + dy * dy + dz * dz > limit * limit) marks[i] |= kMarkWake;
    }
  }
}

}  // namespace ejecta::dem
