#include "ejecta/dem/packing.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numbers>
#include <random>

#include "ejecta/core/error.hpp"
#include "ejecta/dem/scene.hpp"

namespace ejecta::dem {

namespace {

// Placed spheres in a dense cell grid over the box: x and y fixed, layers in z appended as the
// deposit grows (z is the outer index, so growing keeps every index valid).
struct DepositGrid {
  double x0 = 0, y0 = 0, z0 = 0, cell = 1;
  long nx = 1, ny = 1, nz = 0;
  std::vector<std::vector<std::uint32_t>> cells;
  std::vector<Vec3> pos;
  std::vector<double> rad;

  long ix(double v, double o, long n) const {
    return std::clamp(static_cast<long>(std::floor((v - o) / cell)), 0L, n - 1);
  }
  void add(const Vec3& p, double r) {
    const long kz = std::max(0L, static_cast<long>(std::floor((p.z - z0) / cell)));
    if (kz >= nz) {
      nz = kz + 1;
      cells.resize(static_cast<std::size_t>(nx * ny * nz));
    }
    cells[static_cast<std::size_t>((kz * ny + ix(p.y, y0, ny)) * nx + ix(p.x, x0, nx))].push_back(
        static_cast<std::uint32_t>(pos.size()));
    pos.push_back(p);
    rad.push_back(r);
  }
  // Calls f(j) for every placed sphere in the cells within `reach` of p (z limited to [zlo, zhi]).
  template <class F>
  void near(const Vec3& p, double reach, double zlo, double zhi, F&& f) const {
    if (nz == 0) return;
    const long xa = ix(p.x - reach, x0, nx), xb = ix(p.x + reach, x0, nx);
    const long ya = ix(p.y - reach, y0, ny), yb = ix(p.y + reach, y0, ny);
    const long za = std::max(0L, static_cast<long>(std::floor((zlo - z0) / cell)));
    const long zb = std::min(nz - 1, static_cast<long>(std::floor((zhi - z0) / cell)));
    for (long z = za; z <= zb; ++z)
      for (long y = ya; y <= yb; ++y)
        for (long x = xa; x <= xb; ++x)
          for (std::uint32_t j : cells[static_cast<std::size_t>((z * ny + y) * nx + x)]) f(j);
  }
};

// Pushes p out of every placed sphere and the walls, a few sweeps; returns the largest overlap
// left (m).
double project_out(const DepositGrid& g, const Box& box, double r, double rmax, Vec3& p) {
  double worst = 0.0;
  for (int sweep = 0; sweep < 12; ++sweep) {
    worst = 0.0;
    p.x = std::clamp(p.x, box.lo.x + r, box.hi.x - r);
    p.y = std::clamp(p.y, box.lo.y + r, box.hi.y - r);
    p.z = std::max(p.z, box.lo.z + r);
    g.near(p, r + rmax, p.z - r - rmax, p.z + r + rmax, [&](std::uint32_t j) {
      const Vec3& q = g.pos[j];
      const double dx = p.x - q.x, dy = p.y - q.y, dz = p.z - q.z, rs = r + g.rad[j];
      const double d2 = dx * dx + dy * dy + dz * dz;
      if (d2 >= rs * rs) return;
      const double d = std::sqrt(d2);
      if (!(d > 0.0)) {  // coincident centres: straight up
        p.z += rs;
        worst = std::max(worst, rs);
        return;
      }
      const double push = rs - d;
      worst = std::max(worst, push);
      p.x += push * dx / d, p.y += push * dy / d, p.z += push * dz / d;
    });
    // The walls after the spheres: a push must not leave the grain in a wall.
    const double wall = std::max({box.lo.x + r - p.x, p.x - (box.hi.x - r), box.lo.y + r - p.y,
                                  p.y - (box.hi.y - r), box.lo.z + r - p.z, 0.0});
    worst = std::max(worst, wall);
    if (worst <= 0.0) break;
  }
  p.x = std::clamp(p.x, box.lo.x + r, box.hi.x - r);
  p.y = std::clamp(p.y, box.lo.y + r, box.hi.y - r);
  p.z = std::max(p.z, box.lo.z + r);
  return worst;
}

}  // namespace

Deposit deposit_bed(const Box& box, const std::vector<double>& radii, const DepositOptions& o) {
  Deposit out;
  if (radii.empty()) return out;
  const double rmax = *std::max_element(radii.begin(), radii.end());
  if (!(box.hi.x - box.lo.x > 2 * rmax && box.hi.y - box.lo.y > 2 * rmax))
    throw InputError("box narrower than a grain");
  DepositGrid g;
  g.x0 = box.lo.x, g.y0 = box.lo.y, g.z0 = box.lo.z, g.cell = 2.0 * rmax;
  g.nx = std::max(1L, static_cast<long>((box.hi.x - box.lo.x) / g.cell));
  g.ny = std::max(1L, static_cast<long>((box.hi.y - box.lo.y) / g.cell));
  g.cell = std::max((box.hi.x - box.lo.x) / g.nx, (box.hi.y - box.lo.y) / g.ny);
  std::mt19937_64 rng(o.seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  out.positions.reserve(radii.size());
  double top = box.lo.z;
  for (double r : radii) {
    Vec3 p{box.lo.x + r + u(rng) * (box.hi.x - box.lo.x - 2 * r),
           box.lo.y + r + u(rng) * (box.hi.y - box.lo.y - 2 * r), box.lo.z + r};
    // Straight down to the first touch: the highest resting height over the spheres below.
    g.near(p, r + rmax, box.lo.z, top + rmax, [&](std::uint32_t j) {
      const Vec3& q = g.pos[j];
      const double dx = p.x - q.x, dy = p.y - q.y, rs = r + g.rad[j];
      const double h2 = rs * rs - dx * dx - dy * dy;
      if (h2 > 0.0) p.z = std::max(p.z, q.z + std::sqrt(h2));
    });
    // Roll down: step down by h, project out of the spheres and walls; where no step of any
    // size lowers it, it rests (a local minimum of the height under the constraints).
    // Vertical trial steps stall where two constraints meet at a saddle (a grain on one sphere
    // against a wall, or in the groove between two spheres); there, trial steps sideways (eight
    // directions, a tenth of the radius, slightly down) find the way on if there is one.
    const double tol = o.tolerance * r;
    double h = 0.25 * r;
    int it = 0;
    for (; it < o.max_iterations; ++it) {
      if (h <= 1e-3 * r) {
        Vec3 best = p;
        for (int k = 0; k < 8; ++k) {
          const double a = 2.0 * std::numbers::pi * (k + 0.5 * u(rng)) / 8.0;
          Vec3 q{p.x + 0.1 * r * std::cos(a), p.y + 0.1 * r * std::sin(a), p.z - 0.02 * r};
          if (project_out(g, box, r, rmax, q) <= tol && q.z < best.z - 1e-5 * r) best = q;
        }
        if (best.z >= p.z) break;  // a true minimum: resting
        p = best;
        h = 0.25 * r;
        continue;
      }
      Vec3 q{p.x, p.y, p.z - h};
      const double left = project_out(g, box, r, rmax, q);
      if (left > tol || p.z - q.z < 1e-3 * h) {
        h *= 0.5;
        continue;
      }
      p = q;
      h = std::min(0.25 * r, 2.0 * h);
    }
    if (it >= o.max_iterations) ++out.unrested;
    const double left = project_out(g, box, r, rmax, p);
    double worst = left / r;
    g.near(p, r + rmax, p.z - r - rmax, p.z + r + rmax, [&](std::uint32_t j) {
      const Vec3& q = g.pos[j];
      const double dx = p.x - q.x, dy = p.y - q.y, dz = p.z - q.z;
      const double d = std::sqrt(dx * dx + dy * dy + dz * dz);
      worst = std::max(worst, (r + g.rad[j] - d) / std::min(r, g.rad[j]));
    });
    out.worst_overlap = std::max(out.worst_overlap, worst);
    g.add(p, r);
    out.positions.push_back(p);
    top = std::max(top, p.z);
  }
  out.top = top;
  return out;
}

double precompress_deposit(std::vector<Vec3>& positions, const Box& box, double radius,
                           const Material& material, const PrecompressOptions& o) {
  if (positions.empty() || !(o.scale > 0.0) || !(radius > 0.0) || !(o.coordination > 0.0) ||
      !(o.gravity > 0.0))
    return 0.0;
  const double nu = material.poisson_ratio;
  const double e_star = material.youngs_modulus / (2.0 * (1.0 - nu * nu));  // two equal grains
  const double k = 4.0 / 3.0 * e_star * std::sqrt(0.5 * radius);
  if (!(k > 0.0)) return 0.0;
  // eps(d) = c d^(2/3); u(z) = scale * 3c/5 (H^(5/3) - (H - z)^(5/3)), H the highest centre.
  const double c = std::pow(8.0 * std::numbers::pi * radius * radius * material.density *
                                o.gravity / (o.coordination * k),
                            2.0 / 3.0) /
                   (2.0 * radius);
  double top = box.lo.z;
  for (const Vec3& p : positions) top = std::max(top, p.z);
  const double h = top - box.lo.z;
  const double a = o.scale * 0.6 * c, h53 = std::pow(h, 5.0 / 3.0);
  for (Vec3& p : positions) {
    const double z = std::clamp(p.z - box.lo.z, 0.0, h);
    p.z -= a * (h53 - std::pow(h - z, 5.0 / 3.0));
  }
  return a * h53;
}

RelaxReport relax_bed(System& s, const RelaxOptions& o) {
  RelaxReport rep;
  const auto t0 = std::chrono::steady_clock::now();
  const double start = s.time();
  const long steps0 = s.steps();
  double rms = 0.0;
  auto report = [&] {
    if (!o.on_progress) return;
    const double wall =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const double ps = static_cast<double>(s.steps() - steps0) * static_cast<double>(s.size());
    o.on_progress(s.time() - start, o.max_time, s.steps() - steps0, wall > 0.0 ? ps / wall : 0.0);
  };
  auto fastest = [&] {
    report();
    double v2 = 0.0, sum = 0.0;
    for (std::size_t i = 0; i < s.size(); ++i) {
      const Vec3 v = s.velocity(i);
      const double q = v.x * v.x + v.y * v.y + v.z * v.z;
      v2 = std::max(v2, q);
      sum += q;
    }
    rms = std::sqrt(sum / static_cast<double>(std::max<std::size_t>(1, s.size())));
    return std::sqrt(v2);
  };
  if (s.size() == 0 || !(s.dt() > 0.0)) return rep;
  if (o.quench_every > 0.0 && o.quench_time > 0.0) {
    const long every = std::max(1L, std::lround(o.quench_every / s.dt()));
    while (s.time() - start < std::min(o.quench_time, o.max_time)) {
      s.run(every);
      if (s.diagnostics().nonfinite > 0) break;
      rep.max_speed = fastest();
      // At rest: stopped quench_every ago, nothing has started moving again, and the bed as a
      // whole hardly (a bed still creeping into its load would pass the first test alone).
      if (s.time() - start >= o.min_time && rep.max_speed < o.settle_speed &&
          rms < o.rest_rms_fraction * o.settle_speed) {
        rep.settled = true;
        break;
      }
      s.quench();
    }
  }
  if (rep.settled && o.free_time > 0.0) {  // then free, under the same criterion
    rep.settled = false;
    const double quenched = s.time();
    const long chunk = std::max(1L, std::lround(0.002 / s.dt()));
    while (s.time() - start < o.max_time) {
      s.run(chunk);
      if (s.diagnostics().nonfinite > 0) break;
      rep.max_speed = fastest();
      if (s.time() - quenched >= o.free_time && rep.max_speed < o.settle_speed) {
        rep.settled = true;
        break;
      }
    }
  }
  const long chunk = std::max(1L, std::lround(0.002 / s.dt()));  // checked every 2 ms
  while (!rep.settled && s.time() - start < o.max_time) {
    s.run(chunk);
    if (s.diagnostics().nonfinite > 0) break;
    rep.max_speed = fastest();
    if (s.time() - start >= o.min_time && rep.max_speed < o.settle_speed) {
      rep.settled = true;
      break;
    }
  }
  rep.simulated_s = s.time() - start;
  rep.steps = s.steps() - steps0;
  rep.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return rep;
}

StressProfile stress_profile(const System& s, int bins, double inset, double floor_gap,
                             double gravity) {
  StressProfile out;
  if (s.size() == 0 || bins < 1) return out;
  const Box& b = s.box();
  // Surface: the mean of the highest centres (one per grain-sized column cell) plus a radius,
  // robust against a few grains resting on top.
  double rmean = 0.0, rho = 0.0;
  for (std::size_t i = 0; i < s.size(); ++i) {
    rmean += s.radius(i);
    rho += s.mass(i) / (4.0 / 3.0 * std::numbers::pi * std::pow(s.radius(i), 3));
  }
  rmean /= static_cast<double>(s.size());
  rho /= static_cast<double>(s.size());
  const double cell = 2.0 * rmean;
  const long nx = std::max(1L, static_cast<long>((b.hi.x - b.lo.x) / cell));
  const long ny = std::max(1L, static_cast<long>((b.hi.y - b.lo.y) / cell));
  std::vector<double> column_top(static_cast<std::size_t>(nx * ny), b.lo.z);
  for (std::size_t i = 0; i < s.size(); ++i) {
    const Vec3 p = s.position(i);
    const long cx = std::clamp(static_cast<long>((p.x - b.lo.x) / cell), 0L, nx - 1);
    const long cy = std::clamp(static_cast<long>((p.y - b.lo.y) / cell), 0L, ny - 1);
    double& t = column_top[static_cast<std::size_t>(cy * nx + cx)];
    t = std::max(t, p.z);
  }
  double mean_top = 0.0;
  for (double t : column_top) mean_top += t;
  out.surface = mean_top / static_cast<double>(column_top.size()) + rmean;

  const double z_lo = b.lo.z + floor_gap, z_hi = out.surface;
  if (!(z_hi > z_lo)) return out;
  const double d = 2.0 * rmean;
  // Bulk: between the profile's floor gap and two diameters below the surface, inset as the bins.
  out.bulk_packing = packing_fraction(s, z_lo, out.surface - 2 * d, inset);
  const double hbin = (z_hi - z_lo) / bins;
  const double x0 = b.lo.x + inset, x1 = b.hi.x - inset, y0 = b.lo.y + inset, y1 = b.hi.y - inset;
  if (!(x1 > x0 && y1 > y0)) return out;
  out.bins.resize(static_cast<std::size_t>(bins));
  std::vector<long> contacts_of(s.size(), 0), bin_contacts(static_cast<std::size_t>(bins), 0);
  auto inside_xy = [&](const Vec3& p) { return p.x > x0 && p.x < x1 && p.y > y0 && p.y < y1; };
  auto bin_of = [&](double z) {
    return static_cast<long>(std::floor((z_hi - z) / hbin));  // 0 at the surface
  };
  for (const ContactSample& c : s.contact_samples()) {
    ++contacts_of[c.i];
    if (c.j >= 0) ++contacts_of[static_cast<std::size_t>(c.j)];
    if (c.j < 0 || !inside_xy(c.point)) continue;
    const long k = bin_of(c.point.z);
    if (k < 0 || k >= bins) continue;
    StressBin& sb = out.bins[static_cast<std::size_t>(k)];
    sb.sigma_zz += c.fn * c.normal.z * c.normal.z * c.branch;
    sb.mean_force += c.fn;
    ++bin_contacts[static_cast<std::size_t>(k)];
  }
  std::vector<long> coord(static_cast<std::size_t>(bins), 0);
  long bulk_grains = 0, bulk_contacts = 0;
  for (std::size_t i = 0; i < s.size(); ++i) {
    const Vec3 p = s.position(i);
    if (!inside_xy(p)) continue;
    const long k = bin_of(p.z);
    if (k < 0 || k >= bins) continue;
    ++out.bins[static_cast<std::size_t>(k)].grains;
    coord[static_cast<std::size_t>(k)] += contacts_of[i];
    if (p.z > z_lo && p.z < out.surface - 2 * d)
      ++bulk_grains, bulk_contacts += contacts_of[i];
  }
  out.coordination = bulk_grains ? static_cast<double>(bulk_contacts) / bulk_grains : 0.0;
  const double volume = (x1 - x0) * (y1 - y0) * hbin;
  for (int k = 0; k < bins; ++k) {
    StressBin& sb = out.bins[static_cast<std::size_t>(k)];
    sb.depth = (k + 0.5) * hbin;
    sb.sigma_zz /= volume;
    sb.mean_force = bin_contacts[static_cast<std::size_t>(k)]
                        ? sb.mean_force / bin_contacts[static_cast<std::size_t>(k)]
                        : 0.0;
    sb.coordination =
        sb.grains ? static_cast<double>(coord[static_cast<std::size_t>(k)]) / sb.grains : 0.0;
    sb.hydrostatic = rho * out.bulk_packing * gravity * sb.depth;
  }
  return out;
}

}  // namespace ejecta::dem
