// Launch statistics of a DEM run; see launch_statistics.hpp.
#include "ejecta/analysis/launch_statistics.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <unordered_map>
#include <utility>

#include "ejecta/core/error.hpp"

namespace ejecta::dem {

namespace {

constexpr double kPi = std::numbers::pi;

// Least squares y = a + b x; false when x has no spread.
bool line_fit(const std::vector<double>& x, const std::vector<double>& y, double& a, double& b,
              double& rms) {
  const std::size_t n = x.size();
  if (n < 2) return false;
  double mx = 0, my = 0;
  for (std::size_t i = 0; i < n; ++i) mx += x[i], my += y[i];
  mx /= n, my /= n;
  double sxx = 0, sxy = 0;
  for (std::size_t i = 0; i < n; ++i)
    sxx += (x[i] - mx) * (x[i] - mx), sxy += (x[i] - mx) * (y[i] - my);
  if (!(sxx > 1e-300)) return false;
  b = sxy / sxx;
  a = my - b * mx;
  double ss = 0;
  for (std::size_t i = 0; i < n; ++i) ss += std::pow(y[i] - a - b * x[i], 2);
  rms = std::sqrt(ss / n);
  return true;
}

double quantile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const double f = q * (v.size() - 1);
  const std::size_t i = static_cast<std::size_t>(f);
  if (i + 1 >= v.size()) return v.back();
  return v[i] + (f - i) * (v[i + 1] - v[i]);
}

}  // namespace

LaunchStatistics fit_launch_statistics(std::span<const Snapshot> snaps, double xi, double yi,
                                       double zs, double dt_s, const LaunchFitOptions& o) {
  LaunchStatistics st;
  st.surface_z = zs;
  st.law.crater_radius = o.crater_radius;
  st.law.inner_radius = o.inner_radius;
  const double g = o.gravity, R = o.crater_radius;
  std::vector<std::pair<double, const Snapshot*>> order;
  for (const Snapshot& s : snaps) {
    double t = 0.0;
    if (dt_s > 0.0)
      t = static_cast<double>(s.step) * dt_s;
    else if (s.time_s)
      t = *s.time_s;
    else
      throw InputError(s.source + ": launch statistics: the snapshot has no time (give dt_s)");
    order.push_back({t, &s});
  }
  std::stable_sort(order.begin(), order.end(),
                   [](const auto& p, const auto& q) { return p.first < q.first; });
  struct Grain {
    double x, y, r, t, vx, vy, vz, radius;
  };
  std::unordered_map<std::int64_t, Grain> found;
  for (const auto& [tk, sp] : order) {
    if (!(tk > 0.0)) continue;
    const Snapshot& s = *sp;
    for (std::size_t i = 0; i < s.size(); ++i) {
      if (s.type[i] != o.bed_type || found.count(s.id[i])) continue;
      const double h = s.z[i] - zs, vz = s.vz[i];
      const double speed = std::sqrt(s.vx[i] * s.vx[i] + s.vy[i] * s.vy[i] + vz * vz);
      if (!(h > o.min_height) || !(speed >= o.min_speed)) continue;
      // Back to the surface: g tau^2 / 2 + v_z tau - h = 0, the positive root in a stable form.
      const double disc = std::sqrt(vz * vz + 2.0 * g * h);
      const double tau = vz >= 0.0 ? 2.0 * h / (vz + disc) : (disc - vz) / g;
      Grain gr;
      gr.x = s.x[i] - s.vx[i] * tau - xi;
      gr.y = s.y[i] - s.vy[i] * tau - yi;
      gr.r = std::hypot(gr.x, gr.y);
      gr.t = tk - tau;
      gr.vx = s.vx[i], gr.vy = s.vy[i], gr.vz = vz + g * tau;
      gr.radius = s.radius[i];
      found.emplace(s.id[i], gr);
    }
  }
  st.ejected = static_cast<long>(found.size());
  std::vector<Grain> in;
  for (const auto& [id, gr] : found)
    if (gr.r >= o.inner_radius && gr.r <= R) in.push_back(gr);
  // Deterministic order (the map's is not).
  std::sort(in.begin(), in.end(), [](const Grain& p, const Grain& q) {
    return p.t != q.t ? p.t < q.t : (p.x != q.x ? p.x < q.x : p.y < q.y);
  });
  st.fitted = static_cast<long>(in.size());
  if (in.size() < 20) {
    st.status = "too_few";
    return st;
  }
  std::vector<double> lx, lv, lxt, lt, angle, rad, radii;
  double sum_va = 0.0, sum_v = 0.0;
  std::vector<double> u(in.size());
  for (std::size_t i = 0; i < in.size(); ++i) {
    const Grain& gr = in[i];
    const double ex = gr.x / gr.r, ey = gr.y / gr.r;
    const double vrad = gr.vx * ex + gr.vy * ey, va = -gr.vx * ey + gr.vy * ex;
    const double v = std::sqrt(gr.vx * gr.vx + gr.vy * gr.vy + gr.vz * gr.vz);
    lx.push_back(std::log(gr.r / R));
    lv.push_back(std::log(v));
    if (gr.t > 0.0) lxt.push_back(std::log(gr.r / R)), lt.push_back(std::log(gr.t));
    angle.push_back(std::atan2(gr.vz, vrad) * 180.0 / kPi);
    rad.push_back(gr.r);
    radii.push_back(gr.radius);
    sum_va += std::abs(va);
    sum_v += v;
    u[i] = v > 0.0 ? va / v : 0.0;
  }
  double a = 0, b = 0;
  if (line_fit(lx, lv, a, b, st.speed_fit_rms) && b < 0.0) {
    st.law.mu = -1.0 / b;
    st.law.speed_coefficient = std::exp(a) / std::sqrt(g * R);
  } else {
    st.status = "no_fit";
  }
  if (line_fit(lxt, lt, a, b, st.time_fit_rms)) {
    st.law.time_coefficient = std::exp(a);
    st.law.time_exponent = b;
  } else {
    st.status = "no_fit";
  }
  st.law.angle_deg = quantile(angle, 0.5);
  st.angle_iqr_deg = quantile(angle, 0.75) - quantile(angle, 0.25);
  st.fluctuation_ratio = sum_v > 0.0 ? sum_va / sum_v : 0.0;
  st.grain_radius = quantile(radii, 0.5);
  // m from the median launch radius: x_50(m) = ((R^m + r_in^m) / 2)^(1/m) grows with m.
  const double x50 = quantile(rad, 0.5), ri = o.inner_radius;
  auto median_of = [&](double m) {
    return std::pow(0.5 * (std::pow(R, m) + std::pow(ri, m)), 1.0 / m);
  };
  double lo = 0.05, hi = 30.0;
  for (int it = 0; it < 100; ++it) {
    const double mid = 0.5 * (lo + hi);
    (median_of(mid) < x50 ? lo : hi) = mid;
  }
  st.law.number_exponent = 0.5 * (lo + hi);
  // Pair correlation of u in distance bins.
  const auto& bins = o.correlation_bins;
  if (bins.size() >= 2) {
    double mu_u = 0.0, var_u = 0.0;
    for (double v : u) mu_u += v;
    mu_u /= u.size();
    for (double v : u) var_u += (v - mu_u) * (v - mu_u);
    var_u /= u.size();
    const std::size_t nb = bins.size() - 1;
    std::vector<double> sum(nb, 0.0), dsum(nb, 0.0);
    st.pairs.assign(nb, 0);
    const double dmax = bins.back();
    std::vector<std::size_t> idx(in.size());
    for (std::size_t i = 0; i < idx.size(); ++i) idx[i] = i;
    std::sort(idx.begin(), idx.end(),
              [&](std::size_t p, std::size_t q) { return in[p].x < in[q].x; });
    for (std::size_t p = 0; p < idx.size(); ++p)
      for (std::size_t q = p + 1; q < idx.size(); ++q) {
        const Grain &A = in[idx[p]], &B = in[idx[q]];
        if (B.x - A.x >= dmax) break;
        const double d = std::hypot(B.x - A.x, B.y - A.y);
        if (d >= dmax) continue;
        const std::size_t j =
            static_cast<std::size_t>(std::upper_bound(bins.begin(), bins.end(), d) - bins.begin());
        if (j == 0 || j > nb) continue;
        sum[j - 1] += (u[idx[p]] - mu_u) * (u[idx[q]] - mu_u);
        dsum[j - 1] += d;
        ++st.pairs[j - 1];
      }
    st.correlation.assign(nb, 0.0);
    std::vector<double> dmean(nb, 0.0);
    for (std::size_t j = 0; j < nb; ++j)
      if (st.pairs[j] > 0 && var_u > 0.0) {
        st.correlation[j] = sum[j] / st.pairs[j] / var_u;
        dmean[j] = dsum[j] / st.pairs[j];
      }
    // C(d) = a^2 exp(-d^2 / (2 l^2)) through the first two bins, when it decreases and stays > 0.
    if (nb >= 2 && st.pairs[0] > 0 && st.pairs[1] > 0) {
      const double c1 = st.correlation[0], c2 = st.correlation[1];
      st.correlated_fraction = std::clamp(c1, 0.0, 1.0);
      if (c1 > c2 && c2 > 0.0) {
        st.correlation_length =
            std::sqrt((dmean[1] * dmean[1] - dmean[0] * dmean[0]) / (2.0 * std::log(c1 / c2)));
        st.correlated_fraction =
            std::clamp(c1 * std::exp(dmean[0] * dmean[0] /
                                     (2.0 * st.correlation_length * st.correlation_length)),
                       0.0, 1.0);
      }
    }
  }
  return st;
}

}  // namespace ejecta::dem
