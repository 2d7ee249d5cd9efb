// Contact parameters from physical quantities (material.hpp): the clamped-dashpot calibration and
// the textbook time scales it must agree with.
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "ejecta/dem/contact.hpp"
#include "ejecta/dem/material.hpp"

using namespace ejecta::dem;

namespace {

// Hooke's clamped contact by brute force (RK4, dimensionless), to check the closed form.
ClampedContact integrate_hooke(double xi) {
  const double h = 1e-4;
  double s = 0, v = 1, t = 0, smax = 0;
  auto acc = [xi](double s, double v) { return s > 0 ? -std::max(0.0, s + 2 * xi * v) : 0.0; };
  for (;;) {
    const double k1v = acc(s, v), k1s = v;
    const double k2v = acc(s + 0.5 * h * k1s, v + 0.5 * h * k1v), k2s = v + 0.5 * h * k1v;
    const double k3v = acc(s + 0.5 * h * k2s, v + 0.5 * h * k2v), k3s = v + 0.5 * h * k2v;
    const double k4v = acc(s + h * k3s, v + h * k3v), k4s = v + h * k3v;
    s += h / 6 * (k1s + 2 * k2s + 2 * k3s + k4s);
    v += h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v);
    t += h;
    smax = std::max(smax, s);
    if (v < 0 && (s + 2 * xi * v <= 0 || s <= 0)) return {-v, t, smax};
  }
}

}  // namespace

TEST(HookeClampedContact, ClosedFormMatchesIntegration) {
  for (double xi : {0.0, 0.05, 0.3, 0.7, 0.99, 1.0, 1.01, 1.5, 3.0}) {
    const ClampedContact a = hooke_clamped_contact(xi), b = integrate_hooke(xi);
    EXPECT_NEAR(a.restitution, b.restitution, 2e-4) << "xi " << xi;
    EXPECT_NEAR(a.duration, b.duration, 2e-3) << "xi " << xi;
    EXPECT_NEAR(a.max_overlap, b.max_overlap, 1e-4) << "xi " << xi;
  }
}

TEST(HookeClampedContact, ElasticLimitIsHalfAPeriod) {
  const ClampedContact c = hooke_clamped_contact(0.0);
  EXPECT_DOUBLE_EQ(c.restitution, 1.0);
  EXPECT_NEAR(c.duration, std::numbers::pi, 1e-12);
}

TEST(HookeClampedContact, CriticalDampingIsContinuous) {
  // Underdamped and overdamped branches meet at exp(-2) = 0.135, the floor of the textbook
  // clamped law; below it the calibration goes overdamped rather than failing.
  EXPECT_NEAR(hooke_clamped_contact(1.0 - 1e-7).restitution, std::exp(-2.0), 1e-5);
  EXPECT_NEAR(hooke_clamped_contact(1.0 + 1e-7).restitution, std::exp(-2.0), 1e-5);
}

TEST(RestitutionCalibration, InvertsForBothLawsAndIsFiniteAtTheEnds) {
  for (double e : {kMinRestitution, 0.1, 0.25, 0.5, 0.9, 0.999, 1.0}) {
    const double xi = hooke_damping_ratio_for_restitution(e);
    const double g = hertz_damping_for_restitution(e);
    EXPECT_TRUE(std::isfinite(xi) && std::isfinite(g)) << e;
    EXPECT_NEAR(hooke_clamped_contact(xi).restitution, e, 1e-9) << e;
    EXPECT_NEAR(hertz_clamped_contact(g).restitution, e, 1e-6) << e;
  }
  EXPECT_EQ(hooke_damping_ratio_for_restitution(1.0), 0.0);
  EXPECT_EQ(hertz_damping_for_restitution(1.0), 0.0);
}

TEST(RestitutionCalibration, ZeroIsTheFiniteLimitNotAnInfiniteDashpot) {
  // e = 0 would need an infinite dashpot; it is calibrated as kMinRestitution instead.
  EXPECT_EQ(hooke_damping_ratio_for_restitution(0.0),
            hooke_damping_ratio_for_restitution(kMinRestitution));
  EXPECT_EQ(hertz_damping_for_restitution(0.0), hertz_damping_for_restitution(kMinRestitution));
  const double xi = hooke_damping_ratio_for_restitution(0.0);
  const double g = hertz_damping_for_restitution(0.0);
  EXPECT_TRUE(std::isfinite(xi) && xi > 1.0 && xi < 20.0) << xi;  // overdamped, finite
  EXPECT_TRUE(std::isfinite(g) && g > 1.0 && g < 50.0) << g;
  // The cost in contact time the kMinRestitution comment quotes (vs e = 0.1).
  const double hooke_ratio =
      hooke_clamped_contact(hooke_damping_ratio_for_restitution(0.1)).duration /
      hooke_clamped_contact(xi).duration;
  const double hertz_ratio = hertz_clamped_contact(hertz_damping_for_restitution(0.1)).duration /
                             hertz_clamped_contact(g).duration;
  EXPECT_NEAR(hooke_ratio, 4.2, 0.05);
  EXPECT_NEAR(hertz_ratio, 2.8, 0.05);
}

TEST(RestitutionCalibration, ClampedDampingDiffersFromTheTextbookOne) {
  // The textbook (unclamped) Hooke damping for e = 0.1 gives only e ~ 0.25 once clamped (the
  // LIGGGHTS limitForce result): the calibration must be stronger than that.
  const double l = std::log(0.1);
  const double xi_textbook = -l / std::sqrt(l * l + std::numbers::pi * std::numbers::pi);
  EXPECT_NEAR(hooke_clamped_contact(xi_textbook).restitution, 0.25, 0.03);
  EXPECT_GT(hooke_damping_ratio_for_restitution(0.1), xi_textbook);
}

TEST(HertzClampedContact, ElasticDurationMatchesTheTextbookFormula) {
  // Paper grains: 0.7 mm, 2700 kg/m^3, 9.4 MPa, nu 0.17, at 1 and 100 m/s.
  Material m;
  const double r = 0.7e-3, mass = m.density * 4.0 / 3.0 * std::numbers::pi * r * r * r;
  const double e_star = effective_youngs_modulus(m, m), m_eff = mass / 2, r_eff = r / 2;
  for (double v : {1.0, 100.0}) {
    const double T = hertz_time_unit(4.0 / 3.0 * e_star * std::sqrt(r_eff), m_eff, v);
    const double tc = hertz_clamped_contact(0.0).duration * T;
    EXPECT_NEAR(tc / hertz_elastic_contact_time(e_star, r_eff, m_eff, v), 1.0, 2e-3) << v;
  }
  // The integration step is converged: the dimensionless restitution at e = 0.1.
  EXPECT_NEAR(hertz_clamped_contact(hertz_damping_for_restitution(0.1)).restitution, 0.1, 1e-6);
}

TEST(HookeStiffness, GivesHertzPeakOverlapAtTheCharacteristicSpeed) {
  Material m;
  const double r = 0.7e-3, mass = m.density * 4.0 / 3.0 * std::numbers::pi * r * r * r;
  const double e_star = effective_youngs_modulus(m, m), m_eff = mass / 2, r_eff = r / 2;
  const double vc = 3.0;
  const double k = hooke_stiffness(e_star, r_eff, m_eff, vc);
  const double hooke_peak = vc * std::sqrt(m_eff / k);
  const double hertz_peak =
      std::pow(15.0 * m_eff * vc * vc / (16.0 * e_star * std::sqrt(r_eff)), 0.4);
  EXPECT_NEAR(hooke_peak / hertz_peak, 1.0, 1e-12);
}

TEST(Material, ValidateNamesTheField) {
  Material m;
  EXPECT_EQ(validate(m), "");
  m.restitution = 0.0;  // accepted: simulated at the calibration's limit kMinRestitution
  EXPECT_EQ(validate(m), "");
  m.restitution = 1.0;
  EXPECT_EQ(validate(m), "");
  for (double bad : {-1e-9, 1.0 + 1e-9, std::nan("")}) {
    m.restitution = bad;
    EXPECT_NE(validate(m).find("restitution"), std::string::npos) << bad;
  }
  m = Material{};
  m.friction = 0.0;  // frictionless grains are valid
  EXPECT_EQ(validate(m), "");
  m = Material{};
  m.youngs_modulus = -1;
  EXPECT_NE(validate(m).find("youngs_modulus"), std::string::npos);
}

TEST(Material, WaveSpeedsAndRayleighTime) {
  Material m;  // 9.4 MPa, 2700 kg/m^3: 59 m/s (data/liggghts/README.md)
  EXPECT_NEAR(bar_wave_speed(m), 59.0, 0.1);
  const double G = m.youngs_modulus / (2 * 1.17);
  EXPECT_NEAR(rayleigh_time(m, 0.7e-3),
              std::numbers::pi * 0.7e-3 * std::sqrt(2700 / G) / (0.1631 * 0.17 + 0.8766), 1e-15);
}
