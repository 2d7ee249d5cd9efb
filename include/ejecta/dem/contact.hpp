// Normal contact laws as small evaluator types (HOOMD-blue style).
//
// The one neighbour loop (src/dem/pair_forces.cpp) is a template over an evaluator; instantiating
// it is the same as inlining the law, so a scene pays only for the law and the effects it names.
// The contract between loop and evaluator:
//   - the loop calls evaluate() only for touching pairs: delta > 0 (no need to check);
//   - vn is the normal approach speed (> 0 while the grains close in), m_eff and r_eff are the
//     pair's reduced mass and radius (a wall: the grain's own);
//   - evaluate() returns the normal force BEFORE clamping; the loop clamps fe + fd at zero (the
//     dashpot never pulls), and the damping in param_type is calibrated for that clamped law
//     (material.hpp), so the clamp does not change the restitution;
//   - kt and ct are the tangential spring and dashpot, used only when friction is on (the
//     compiler drops them otherwise);
//   - entry_impulse(S) is the DASHPOT's impulse over the first S seconds of a contact closing
//     at the constant speed vn. A contact that began within the last step (delta < vn dt) gets
//     this impulse, from its true start to the end of the step's half-cell, divided by dt,
//     instead of the sampled dashpot force: without it the dashpot's jump (Hooke) or steep start
//     (Hertz) at first touch makes the restitution depend on where in a step the grains met
//     (+-8% at e = 0.1, 25 steps per contact). The spring is left to plain Verlet, which keeps
//     the conservative part symplectic (energy conserved for e = 1).
// param_type has a plain constructor from physical quantities so a unit test can build one.
#pragma once

#include <cmath>

#include "ejecta/dem/material.hpp"

namespace ejecta::dem {

struct ContactForce {
  double fe;  // elastic normal force (>= 0)
  double fd;  // dashpot normal force, positive while closing; fe + fd is clamped at 0 by the loop
  double kt;  // tangential stiffness (N/m)
  double ct;  // tangential damping (N s/m)
};

// Hertz (LIGGGHTS' `hertz`): F = 4/3 E* sqrt(R* d) d + g sqrt(m* kn) vn, kn = 4/3 E* sqrt(R* d)
// (the Tsuji dashpot, which makes e independent of speed); Mindlin kt = 8 G* sqrt(R* d).
struct HertzNormal {
  static constexpr const char* name = "hertz";
  struct param_type {
    double k_hertz = 0.0;   // 4/3 E*
    double damping = 0.0;   // g of hertz_damping_for_restitution
    double kt_hertz = 0.0;  // 8 G*
    double ct_ratio = 0.0;  // sqrt(kt / kn), constant for Hertz: ct = c sqrt(kt/kn)
    param_type() = default;
    param_type(double e_star, double g_star, double restitution)
        : k_hertz(4.0 / 3.0 * e_star),
          damping(hertz_damping_for_restitution(restitution)),
          kt_hertz(8.0 * g_star),
          ct_ratio(std::sqrt(8.0 * g_star / (4.0 / 3.0 * e_star))) {}
  };
  static inline ContactForce evaluate(const param_type& p, double delta, double vn, double m_eff,
                                      double r_eff) {
    const double a = std::sqrt(r_eff * delta);  // contact radius
    const double kn = p.k_hertz * a;
    const double c = p.damping * std::sqrt(m_eff * kn);
    return {kn * delta, c * vn, p.kt_hertz * a, c * p.ct_ratio};
  }
  static inline double entry_impulse(const param_type& p, double vn, double m_eff, double r_eff,
                                     double S) {
    const double d = vn * S;
    const double kn = p.k_hertz * std::sqrt(r_eff * d);
    return p.damping * std::sqrt(m_eff * kn) * vn * S / 1.25;
  }
  static inline double elastic_energy(const param_type& p, double delta, double r_eff) {
    return 0.4 * p.k_hertz * std::sqrt(r_eff * delta) * delta * delta;
  }
};

// Linear spring-dashpot: F = k d + 2 xi sqrt(m* k) vn, with k per material pair (from a
// characteristic speed, material.hpp) and xi from hooke_damping_ratio_for_restitution.
// The tangential spring is the Mindlin ratio 2(1 - nu)/(2 - nu) of k.
struct HookeNormal {
  static constexpr const char* name = "hooke";
  struct param_type {
    double k = 0.0;
    double damping_ratio = 0.0;
    double kt_ratio = 0.0;  // kt / k
    param_type() = default;
    param_type(double stiffness, double restitution, double poisson_ratio)
        : k(stiffness),
          damping_ratio(hooke_damping_ratio_for_restitution(restitution)),
          kt_ratio(2.0 * (1.0 - poisson_ratio) / (2.0 - poisson_ratio)) {}
  };
  static inline ContactForce evaluate(const param_type& p, double delta, double vn, double m_eff,
                                      double /*r_eff*/) {
    const double c = 2.0 * p.damping_ratio * std::sqrt(m_eff * p.k);
    return {p.k * delta, c * vn, p.kt_ratio * p.k, c * std::sqrt(p.kt_ratio)};
  }
  static inline double entry_impulse(const param_type& p, double vn, double m_eff,
                                     double /*r_eff*/, double S) {
    const double c = 2.0 * p.damping_ratio * std::sqrt(m_eff * p.k);
    return c * vn * S;
  }
  static inline double elastic_energy(const param_type& p, double delta, double /*r_eff*/) {
    return 0.5 * p.k * delta * delta;
  }
};

}  // namespace ejecta::dem
