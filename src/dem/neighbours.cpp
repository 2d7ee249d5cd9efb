// The neighbour lists: Verlet lists over a cell grid (rebuild), each grain's skin, the test for
// when they no longer hold (needs_rebuild), the tangential histories carried over a rebuild,
// and the thread ranges of equal pair-loop cost (balance_ranges).
#include "system_impl.hpp"

#include <omp.h>

#include <cmath>

namespace ejecta::dem {

namespace {

// The pair loop's cost model (balance_ranges), in list entries: a touching pair or wall costs
// kTouchCost more than an entry that only checks the distance; a row costs kRowCost besides.
constexpr std::uint32_t kTouchCost = 2;
constexpr double kRowCost = 1.0;

}  // namespace

HugeVector<Carried> System::Impl::collect_histories() const {
  HugeVector<Carried> out;
  collect_histories(out);
  return out;
}

void System::Impl::collect_histories(HugeVector<Carried>& out) const {
  out.assign(carry.begin(), carry.end());
  if (!friction()) return;
  // Each range's histories in its rows' order, then its walls', the ranges in order: counted,
  // then written, one range a thread.
  const int nt = static_cast<int>(td.size());
  std::vector<std::size_t> at(nt + 1, out.size());
  auto nonzero = [](const Vec3& h) { return h.x != 0.0 || h.y != 0.0 || h.z != 0.0; };
#pragma omp parallel for num_threads(nthreads) schedule(static, 1)
  for (int t = 0; t < nt; ++t) {
    const ThreadData& T = td[t];
    const std::size_t listed = T.offsets.empty() ? 0 : T.offsets.back();
    at[t + 1] =
        static_cast<std::size_t>(std::count_if(T.hist.begin(), T.hist.begin() + listed, nonzero) +
                                 std::count_if(T.wall_hist.begin(), T.wall_hist.end(), nonzero));
  }
  for (int t = 0; t < nt; ++t) at[t + 1] += at[t];
  out.resize(at[nt]);
#pragma omp parallel for num_threads(nthreads) schedule(static, 1)
  for (int t = 0; t < nt; ++t) {
    const ThreadData& T = td[t];
    Carried* o = out.data() + at[t];
    for (std::size_t i = T.begin; i < T.end && !T.offsets.empty(); ++i) {
      for (std::uint32_t k = T.offsets[i - T.begin]; k < T.offsets[i - T.begin + 1]; ++k) {
        const Vec3& h = T.hist[k];
        if (!nonzero(h)) continue;
        // Keyed by (lower, higher) index: a fast grain's row also lists lower ones.
        const std::uint32_t j = T.nbr[k];
        if (j > i)
          *o++ = {static_cast<std::uint32_t>(i), j, h};
        else
          *o++ = {j, static_cast<std::uint32_t>(i), {-h.x, -h.y, -h.z}};
      }
    }
    for (std::size_t k = 0; k < T.walls.size(); ++k) {
      const Vec3& h = T.wall_hist[k];
      if (nonzero(h)) *o++ = {T.walls[k].i, kWallKey - T.walls[k].w, h};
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
  HugeVector<Carried>& old = carry_old;
  collect_histories(old);
  carry.clear();

  CellGrid grid(hot, 2.0 * rmax + skin);
  HugeVector<std::uint32_t>& order = grid.order;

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
    permute(state), permute(marks), permute(calm), permute(sleep_aux);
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
    HugeVector<std::uint32_t>& first = carry_first;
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
  const HugeVector<std::uint32_t>& first = carry_first;  // after the sort: block ends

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
      // Two sleepers' entry is passed over in the pair loop: it costs a quarter of an entry.
      const bool sleeper = asleep(i);
      std::uint32_t touching = 0, frozen = 0;
      for (const auto& [gap, j] : cand) {
        T.nbr.push_back(j);
        if (fric) T.hist.push_back(find_old(j));
        if (sleeper && asleep(j))
          ++frozen;
        else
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
            touching += dist[w] < pi.r && !sleeper;
          }
        }
      }
      row_cost[i] = static_cast<std::uint32_t>(cand.size()) - frozen + frozen / 4 +
                    kTouchCost * touching;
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
// The cost depends on the positions (and which grains sleep) alone: the same state gives the
// same ranges, so results stay deterministic for a fixed thread count.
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

}  // namespace ejecta::dem
