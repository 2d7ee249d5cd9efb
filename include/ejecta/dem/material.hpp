// DEM materials in physical terms, and the contact parameters derived from them.
//
// A scene names what a grain is made of (density, Young's modulus, Poisson ratio, restitution,
// friction); everything a contact law needs (spring, dashpot, tangential stiffness) is derived
// here, MercuryDPM-style: a restitution coefficient and a collision time (or a modulus) go in,
// spring and dashpot come out, and the derivation can be checked against the closed forms below.
//
// The dashpot never pulls. Clamping the normal force at zero (as LIGGGHTS' `limitForce` does)
// changes the restitution of the textbook formulas (0.1 becomes 0.25), so the damping is instead
// calibrated FOR the clamped law: for Hooke in closed form (hooke_clamped_contact), for Hertz by
// integrating the dimensionless contact equation (hertz_clamped_contact). Both laws are
// scale-free, so one calibration per restitution holds at every speed and grain size. The
// calibration is monotone and finite for 0 < e <= 1: e = 1 gives no damping (no dashpot at all),
// e -> 0 needs an ever stronger dashpot (the clamped law's e falls only as ~1/(4 xi^2)), so a
// restitution below kMinRestitution, e = 0 included, is simulated AS kMinRestitution: the
// calibration's limit, finite, with grains parting at <= 0.1% of their approach speed (in effect
// they stick). start() says so in its warnings.
#pragma once

#include <string>

namespace ejecta::dem {

enum class NormalModel { kHooke, kHertz };

const char* model_name(NormalModel model);

// Smallest restitution the calibration goes to. At 1e-3 the calibrated contact is 4.2x (Hooke) or
// 2.8x (Hertz) shorter than at e = 0.1, so the automatic time step shrinks by as much; each
// further decade would cost another ~2.4x (Hooke) / ~1.9x (Hertz) for a difference nobody sees.
inline constexpr double kMinRestitution = 1e-3;

struct Material {
  std::string name = "grain";
  double density = 2700.0;         // kg/m^3
  double youngs_modulus = 9.4e6;   // Pa (the paper's soft grains)
  double poisson_ratio = 0.17;
  double restitution = 0.1;        // normal, head-on; 0 .. 1 (below kMinRestitution: as it)
  double friction = 0.5;           // Coulomb sliding coefficient (used with the friction effect)
  double rolling_friction = 0.0;   // rolling resistance coefficient (used with the rolling effect)
  // Cohesion energy density k (J/m^3, LIGGGHTS' cohesionEnergyDensity, used with the cohesion
  // effect): touching grains attract with k times their contact area (SJKR); a pair takes the
  // smaller of its two materials' values, like friction.
  double cohesion_energy_density = 0.0;
};

// Empty when valid; else one line naming the bad field.
std::string validate(const Material& m);

// 1/E* = (1 - nu_a^2)/E_a + (1 - nu_b^2)/E_b (Hertz). A wall is made of the material given.
double effective_youngs_modulus(const Material& a, const Material& b);
// 1/G* = 2(2 - nu_a)(1 + nu_a)/E_a + 2(2 - nu_b)(1 + nu_b)/E_b (Mindlin).
double effective_shear_modulus(const Material& a, const Material& b);
// sqrt(E / rho): an impact faster than this is outside what a soft-sphere contact can describe.
double bar_wave_speed(const Material& m);
// Rayleigh-wave time across a grain: pi R sqrt(rho / G) / (0.1631 nu + 0.8766).
double rayleigh_time(const Material& m, double radius);

// One head-on contact in dimensionless form, integrated or solved until the (clamped) normal
// force vanishes: the restitution, the contact duration and the largest overlap.
struct ClampedContact {
  double restitution = 1.0;
  double duration = 0.0;     // Hooke: in 1/omega0; Hertz: in the Hertz time unit T (below)
  double max_overlap = 0.0;  // Hooke: in v0/omega0; Hertz: in v0 T
};

// Hooke: m* x'' = -max(0, k x + c x'), c = 2 xi sqrt(m* k). Closed form: underdamped
// e = exp(-z (pi - 2 atan z)), z = xi / sqrt(1 - xi^2); critical e = exp(-2); overdamped
// e = r^(-(r + 1)/(r - 1)) with r the ratio of the two decay rates.
ClampedContact hooke_clamped_contact(double damping_ratio);
// The damping ratio xi whose clamped contact has restitution e (bisection on the closed form).
double hooke_damping_ratio_for_restitution(double e);

// Hertz with a Tsuji dashpot: m* x'' = -max(0, K x^1.5 + g sqrt(m* K) x^0.25 x'),
// K = 4/3 E* sqrt(R*). In units T = (m* / (K sqrt(v0)))^0.4 and v0 T it reads
// s'' = -max(0, s^1.5 + g s^0.25 s'), s(0) = 0, s'(0) = 1: e depends on g alone.
ClampedContact hertz_clamped_contact(double damping);
double hertz_damping_for_restitution(double e);
// The time unit T above.
double hertz_time_unit(double k_hertz, double m_eff, double speed);

// Elastic Hertz collision duration 2.87 (m*^2 / (R* E*^2 v))^(1/5) (textbook check).
double hertz_elastic_contact_time(double e_star, double r_eff, double m_eff, double speed);

// Hooke stiffness that gives the Hertz maximum overlap at the characteristic speed vc
// (LIGGGHTS' convention): k = 16/15 sqrt(R*) E* (15 m* vc^2 / (16 sqrt(R*) E*))^(1/5).
double hooke_stiffness(double e_star, double r_eff, double m_eff, double characteristic_speed);

}  // namespace ejecta::dem
