#include "ejecta/dem/material.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <sstream>

namespace ejecta::dem {

const char* model_name(NormalModel model) {
  return model == NormalModel::kHooke ? "hooke" : "hertz";
}

std::string validate(const Material& m) {
  std::ostringstream os;
  auto positive = [&](const char* key, double v) {
    if (!(v > 0.0) || !std::isfinite(v)) os << key << " must be a positive number (got " << v << ")";
  };
  positive("density", m.density);
  if (!os.str().empty()) return os.str();
  positive("youngs_modulus", m.youngs_modulus);
  if (!os.str().empty()) return os.str();
  if (!(m.poisson_ratio > -1.0 && m.poisson_ratio < 0.5))
    return "poisson_ratio must lie in (-1, 0.5)";
  if (!(m.restitution >= 0.0 && m.restitution <= 1.0)) return "restitution must lie in [0, 1]";
  if (!(m.friction >= 0.0) || !std::isfinite(m.friction)) return "friction must be >= 0";
  if (!(m.rolling_friction >= 0.0) || !std::isfinite(m.rolling_friction))
    return "rolling_friction must be >= 0";
  if (!(m.cohesion_energy_density >= 0.0) || !std::isfinite(m.cohesion_energy_density))
    return "cohesion_energy_density must be >= 0";
  return "";
}

double effective_youngs_modulus(const Material& a, const Material& b) {
  return 1.0 / ((1.0 - a.poisson_ratio * a.poisson_ratio) / a.youngs_modulus +
                (1.0 - b.poisson_ratio * b.poisson_ratio) / b.youngs_modulus);
}

double effective_shear_modulus(const Material& a, const Material& b) {
  return 1.0 / (2.0 * (2.0 - a.poisson_ratio) * (1.0 + a.poisson_ratio) / a.youngs_modulus +
                2.0 * (2.0 - b.poisson_ratio) * (1.0 + b.poisson_ratio) / b.youngs_modulus);
}

double bar_wave_speed(const Material& m) { return std::sqrt(m.youngs_modulus / m.density); }

double rayleigh_time(const Material& m, double radius) {
  const double shear = m.youngs_modulus / (2.0 * (1.0 + m.poisson_ratio));
  return std::numbers::pi * radius * std::sqrt(m.density / shear) /
         (0.1631 * m.poisson_ratio + 0.8766);
}

ClampedContact hooke_clamped_contact(double xi) {
  ClampedContact c;
  if (xi <= 0.0) {  // elastic: half a period
    c.restitution = 1.0;
    c.duration = std::numbers::pi;
    c.max_overlap = 1.0;
    return c;
  }
  // The force k x + c x' vanishes before x does; from then on the grains separate freely, so the
  // restitution is the speed at that instant.
  if (xi < 1.0) {
    const double wd = std::sqrt(1.0 - xi * xi);  // damped frequency in units of omega0
    const double z = xi / wd;
    const double phase = std::atan(z);
    c.duration = (std::numbers::pi - 2.0 * phase) / wd;
    c.restitution = std::exp(-xi * c.duration);
    const double t_peak = (std::numbers::pi / 2.0 - phase) / wd;  // x' = 0
    c.max_overlap = std::exp(-xi * t_peak) * std::sin(wd * t_peak) / wd;
    return c;
  }
  if (xi == 1.0) {
    c.duration = 2.0;
    c.restitution = std::exp(-2.0);
    c.max_overlap = std::exp(-1.0);
    return c;
  }
  const double s = std::sqrt(xi * xi - 1.0);
  const double l1 = xi - s, l2 = xi + s;  // decay rates, l1 l2 = 1
  const double r = l2 / l1;
  c.duration = 2.0 * std::log(r) / (l2 - l1);
  c.restitution = std::exp(-l1 * c.duration) * l1 / l2;
  const double t_peak = std::log(r) / (l2 - l1);
  c.max_overlap = (std::exp(-l1 * t_peak) - std::exp(-l2 * t_peak)) / (l2 - l1);
  return c;
}

namespace {

// Bisection on a monotone decreasing e(d) for the damping d giving the target e.
template <class F>
double invert_restitution(F restitution_of, double e, double hi) {
  if (e >= 1.0) return 0.0;
  double lo = 0.0;
  while (restitution_of(hi) > e) hi *= 2.0;
  for (int it = 0; it < 80 && hi - lo > 1e-13 * hi; ++it) {
    const double mid = 0.5 * (lo + hi);
    (restitution_of(mid) > e ? lo : hi) = mid;
  }
  return 0.5 * (lo + hi);
}

}  // namespace

double hooke_damping_ratio_for_restitution(double e) {
  e = std::clamp(e, kMinRestitution, 1.0);
  return invert_restitution([](double xi) { return hooke_clamped_contact(xi).restitution; }, e, 2.0);
}

ClampedContact hertz_clamped_contact(double g) {
  // RK4 on s'' = -max(0, s^1.5 + g s^0.25 s'); the step is fine enough that the dimensionless
  // restitution is converged to ~1e-7 (checked in dem_material_test against a halved step).
  constexpr double h = 2.5e-4;
  auto accel = [g](double s, double v) {
    if (s <= 0.0) return 0.0;
    const double q = std::sqrt(std::sqrt(s));
    return -std::max(0.0, s * q * q + g * q * v);
  };
  auto force = [g](double s, double v) {
    if (s <= 0.0) return 0.0;
    const double q = std::sqrt(std::sqrt(s));
    return s * q * q + g * q * v;
  };
  double s = 0.0, v = 1.0, t = 0.0, smax = 0.0;
  ClampedContact c;
  for (int i = 0; i < 2000000; ++i) {
    const double k1s = v, k1v = accel(s, v);
    const double k2s = v + 0.5 * h * k1v, k2v = accel(s + 0.5 * h * k1s, v + 0.5 * h * k1v);
    const double k3s = v + 0.5 * h * k2v, k3v = accel(s + 0.5 * h * k2s, v + 0.5 * h * k2v);
    const double k4s = v + h * k3v, k4v = accel(s + h * k3s, v + h * k3v);
    const double s1 = s + h / 6.0 * (k1s + 2.0 * k2s + 2.0 * k3s + k4s);
    const double v1 = v + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
    smax = std::max(smax, s1);
    // End of contact: the force would turn attractive (or the grains part) while unloading.
    const double f0 = force(s, v), f1 = force(s1, v1);
    if (v1 < 0.0 && (f1 <= 0.0 || s1 <= 0.0)) {
      double w = 1.0;  // fraction of the step at the crossing (linear in the force)
      if (f1 <= 0.0 && f0 > 0.0) w = f0 / (f0 - f1);
      else if (s1 <= 0.0 && s > 0.0) w = s / (s - s1);
      c.duration = t + w * h;
      c.restitution = -(v + w * (v1 - v));
      c.max_overlap = smax;
      return c;
    }
    s = s1;
    v = v1;
    t += h;
  }
  c.restitution = 0.0;
  c.duration = t;
  c.max_overlap = smax;
  return c;
}

double hertz_damping_for_restitution(double e) {
  e = std::clamp(e, kMinRestitution, 1.0);
  return invert_restitution([](double g) { return hertz_clamped_contact(g).restitution; }, e, 2.0);
}

double hertz_time_unit(double k_hertz, double m_eff, double speed) {
  return std::pow(m_eff / (k_hertz * std::sqrt(speed)), 0.4);
}

double hertz_elastic_contact_time(double e_star, double r_eff, double m_eff, double speed) {
  return 2.87 * std::pow(m_eff * m_eff / (r_eff * e_star * e_star * speed), 0.2);
}

double hooke_stiffness(double e_star, double r_eff, double m_eff, double vc) {
  const double sr = std::sqrt(r_eff);
  return 16.0 / 15.0 * sr * e_star * std::pow(15.0 * m_eff * vc * vc / (16.0 * sr * e_star), 0.2);
}

}  // namespace ejecta::dem
