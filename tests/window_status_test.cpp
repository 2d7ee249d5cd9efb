// The one status ladder (window_status.hpp): its rungs in order, the first failure deciding, the
// crater maps' option, and the significance gate's bypass.
#include "ejecta/analysis/window_status.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <string>

using ejecta::FitStatus;
using ejecta::GaussianFit;
using ejecta::ResolvedRange;
using ejecta::StatusLadder;
using ejecta::StatusOptions;

namespace {

// A converged fit with lambda = sqrt(B).
GaussianFit converged(double B) {
  GaussianFit f;
  f.status = FitStatus::Ok;
  f.A = 1.0;
  f.B = B;
  f.lambda = std::sqrt(B);
  f.sigma_B = 0.1 * B;
  f.sigma_lambda = f.sigma_B / (2.0 * f.lambda);
  return f;
}

const ResolvedRange kRange{.min = 1.0, .max = 10.0, .unit = " mm"};

// Climbs every rung with the given outcomes; returns the ladder.
StatusLadder climb(const StatusOptions& o, bool data, bool varies, bool significant,
                   const GaussianFit& fit, double lambda) {
  StatusLadder l(o);
  l.data(data, "limb", "frames unusable");
  l.varies(varies, "flat");
  l.significant(significant, "not significant");
  l.fit(fit);
  l.resolved(lambda, kRange);
  return l;
}

}  // namespace

TEST(StatusLadder, EveryRungPassedIsOk) {
  const StatusLadder l = climb({}, true, true, true, converged(4.0), 2.0);
  EXPECT_TRUE(l.undecided());
  EXPECT_EQ(l.status(), "ok");
  EXPECT_EQ(l.message(), "");
  EXPECT_EQ(l.gate_status(), "ok");
}

TEST(StatusLadder, TheFirstFailedRungDecidesAndLaterOnesChangeNothing) {
  GaussianFit failed;
  failed.status = FitStatus::NoConvergence;
  failed.message = "stuck";
  // Everything fails: the data rung names the status.
  StatusLadder l = climb({}, false, false, false, failed, -1.0);
  EXPECT_EQ(l.status(), "limb");
  EXPECT_EQ(l.message(), "frames unusable");
  EXPECT_FALSE(l.gate_status());  // the gate was never reached
  EXPECT_FALSE(l.varies(true, "")) << "a decided unit stays decided";
  EXPECT_EQ(climb({}, true, false, false, failed, -1.0).status(), "no_signal");
  EXPECT_EQ(climb({}, true, false, false, failed, -1.0).message(), "flat");
  EXPECT_EQ(climb({}, true, true, false, failed, -1.0).message(), "not significant");
  const StatusLadder no_fit = climb({}, true, true, true, failed, -1.0);
  EXPECT_EQ(no_fit.status(), "no_fit");
  EXPECT_EQ(no_fit.message(), "no_convergence: stuck");
  EXPECT_EQ(climb({}, true, true, true, converged(4.0), -1.0).status(), "unresolved");
}

TEST(StatusLadder, AFitWithoutFiniteNumbersIsNoFit) {
  GaussianFit f = converged(4.0);
  f.sigma_lambda = std::numeric_limits<double>::infinity();
  StatusLadder l;
  EXPECT_FALSE(l.fit(f));
  EXPECT_EQ(l.status(), "no_fit");
}

TEST(StatusLadder, TheResolvedRangeSaysWhichEndAndNaNIsUnresolved) {
  StatusLadder below;
  EXPECT_FALSE(below.resolved(0.5, kRange));
  EXPECT_EQ(below.message(), "lambda_c = 0.5 mm is below two samples (1 mm)");
  StatusLadder above;
  EXPECT_FALSE(above.resolved(12.0, kRange));
  EXPECT_EQ(above.message(), "lambda_c = 12 mm exceeds the line (10 mm)");
  StatusLadder nan;
  EXPECT_FALSE(nan.resolved(std::nan(""), kRange));
  EXPECT_EQ(nan.status(), "unresolved");
  StatusLadder edges;
  EXPECT_TRUE(edges.resolved(1.0, kRange));
  EXPECT_TRUE(edges.resolved(10.0, kRange));
  StatusLadder blur;
  EXPECT_FALSE(blur.resolved(false, "the blur correction exceeds the fitted B"));
  EXPECT_EQ(blur.status(), "unresolved");
}

TEST(StatusLadder, TheMapsOptionRefusesAGaussianDecayedBeforeTheBand) {
  // lambda k_lo = 3 x 0.8 = 2.4: within the range, beyond exp(-4) at the band's first harmonic.
  EXPECT_TRUE(StatusLadder().resolved(3.0, kRange, 0.8)) << "off by default";
  StatusLadder maps({.max_lambda_k_lo = 2.0});
  EXPECT_FALSE(maps.resolved(3.0, kRange, 0.8));
  EXPECT_EQ(maps.status(), "unresolved");
  EXPECT_NE(maps.message().find("decayed before the fit band starts"), std::string::npos);
  EXPECT_TRUE(StatusLadder({.max_lambda_k_lo = 2.0}).resolved(2.0, kRange, 0.8));  // 1.6
}

TEST(StatusLadder, TheParticlesNameForNoSignal) {
  const StatusOptions o{.no_signal = "sparse"};
  const StatusLadder l = climb(o, true, true, false, converged(4.0), 2.0);
  EXPECT_EQ(l.status(), "sparse");
  EXPECT_EQ(l.gate_status(), "sparse");
  EXPECT_EQ(l.gate_message(), "not significant");
}

TEST(StatusLadder, WithoutTheGateAnInsignificantBandIsFittedAndSaysSo) {
  const StatusOptions o{
      .no_signal = "sparse", .significance_gate = false, .below_noise = "below_poisson_floor"};
  const StatusLadder l = climb(o, true, true, false, converged(4.0), 2.0);
  EXPECT_TRUE(l.undecided());
  EXPECT_EQ(l.status(), "below_poisson_floor");
  EXPECT_EQ(l.message(), "not significant");
  EXPECT_EQ(l.gate_status(), "sparse");
  // A later rung's failure still decides: the gate's bypass makes nothing ok that was not.
  EXPECT_EQ(climb(o, true, true, false, converged(4.0), 20.0).status(), "unresolved");
  // The flat profile and the data are not the gate: no bypass.
  EXPECT_EQ(climb(o, true, false, false, converged(4.0), 2.0).status(), "sparse");
  EXPECT_EQ(climb(o, false, true, false, converged(4.0), 2.0).status(), "limb");
  // A significant band without the gate is plainly ok.
  const StatusLadder ok = climb(o, true, true, true, converged(4.0), 2.0);
  EXPECT_EQ(ok.status(), "ok");
  EXPECT_EQ(ok.gate_status(), "ok");
}
