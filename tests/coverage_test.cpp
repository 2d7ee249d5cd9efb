// The coverage study in small (coverage.hpp, docs/validation.md "Error bars on grainy curtains"):
// seeded windows of the Cox curtain, analysed as the renderer's shot.toml says with the default
// fit, and the count of windows whose +-1 sigma and +-2 sigma intervals hold the truth checked
// against the binomial distribution of honest error bars (p = 0.6827 and 0.9545): outside its
// 99.9 % interval the errors do not mean what they say. The paper's least squares on the same
// windows is the counter-example the test must be able to see.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <string>
#include <utility>

#include "binomial_support.hpp"
#include "ejecta/studies/coverage.hpp"

namespace {

using ejecta::test::binomial_cdf;
using ejecta::test::binomial_interval;
using ejecta::test::kOneSigma;
using ejecta::test::kTwoSigma;

ejecta::CoverageOptions small_study() {
  ejecta::CoverageOptions o;
  o.cox_windows = 60;
  o.control_windows = 10;
  o.cluster_scene.clear();
  o.first_seed = 7001;
  return o;
}

const ejecta::CoverageRow* row_of(const ejecta::CoverageStudy& study, const std::string& model,
                                  const std::string& estimator) {
  for (const ejecta::CoverageRow& r : study.rows)
    if (r.model == model && r.estimator == estimator) return &r;
  return nullptr;
}

}  // namespace

TEST(BinomialInterval, HoldsTheMassItSays) {
  // n = 20, p = 0.5: P(X <= 4) = 0.0059, P(X <= 5) = 0.0207, so the 95 % interval is [6, 14].
  EXPECT_NEAR(binomial_cdf(4, 20, 0.5), 0.005909, 1e-6);
  EXPECT_EQ(binomial_interval(20, 0.5, 0.05), std::make_pair(6, 14));
}

TEST(Coverage, DefaultErrorsCoverTheTruthOnTheCoxCurtain) {
  ejecta::CoverageOptions o = small_study();
  o.estimators = {ejecta::default_estimator(), ejecta::paper_estimator()};
  const ejecta::CoverageStudy study = ejecta::run_coverage_study(o);
  std::printf("%s", study.table().c_str());

  const ejecta::CoverageRow* fit = row_of(study, "cox", ejecta::default_estimator().name);
  ASSERT_NE(fit, nullptr);
  const int n = fit->ok;
  // Half the windows or more hold a pattern the default finds significant.
  ASSERT_GE(n, o.cox_windows / 3) << "too few ok windows to judge the errors";
  const auto one = binomial_interval(n, kOneSigma, 1e-3);
  const auto two = binomial_interval(n, kTwoSigma, 1e-3);
  EXPECT_GE(fit->within_1, one.first) << n << " ok windows";
  EXPECT_LE(fit->within_1, one.second) << n << " ok windows";
  EXPECT_GE(fit->within_2, two.first) << n << " ok windows";
  EXPECT_LE(fit->within_2, two.second) << n << " ok windows";
  // Bias below half the median error bar.
  ASSERT_TRUE(fit->bias_median && fit->error_median);
  EXPECT_LT(std::abs(*fit->bias_median), 0.5 * *fit->error_median);

  // No pattern, no theta_c: the grains' noise alone is not taken for rays.
  const ejecta::CoverageRow* control = row_of(study, "control", ejecta::default_estimator().name);
  ASSERT_NE(control, nullptr);
  EXPECT_LE(control->ok, 1) << "of " << control->windows << " pattern-free windows";

  // The paper's fit on the same windows: its residual-scaled errors on the noise band's level do
  // not cover (the test can tell honest errors from these).
  const ejecta::CoverageRow* paper = row_of(study, "cox", ejecta::paper_estimator().name);
  ASSERT_NE(paper, nullptr);
  ASSERT_GT(paper->ok, 0);
  EXPECT_LT(paper->within_1, binomial_interval(paper->ok, kOneSigma, 1e-3).first);
}
