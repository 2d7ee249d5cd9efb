// Stage 5 — fit: P(k) = A exp(-B k^2) by unweighted least squares on P itself (METHOD.md 4).
//
// Conditioning: k is scaled by the band's largest |k| and P by its largest |P| before fitting, so
// the solver sees numbers of order one whatever the units (1e-300 or 1e+300 both work). Positivity:
// the solver's unknowns are a = log A', b = log B' (A', B' the scaled parameters), so A, B > 0
// hold by construction. Seed: the closed-form log-linear estimate (a straight line through
// log P vs k^2 over the positive points). Errors: the covariance (J^T J)^-1 of (A, B) at the
// solution, scaled by the residual variance s^2 = sum r^2 / (n - 2).
#pragma once

#include <span>
#include <string>

namespace ejecta {

enum class FitStatus {
  Ok,
  TooFewPoints,   // fewer than min_positive_points points > 0, or fewer than 3 points in all
  NoConvergence,  // the solver stopped without converging
  RankDeficient,  // J^T J is singular to working precision: no honest error bar
  NotFinite,      // an input was NaN or infinite
};

const char* to_string(FitStatus status);

enum class FitMethod {
  LeastSquares,  // Ceres, plain squared loss: the paper's fit (default)
  Robust,        // Ceres with a Cauchy loss (scale: the median absolute residual of the seed)
  LogLinear,     // the closed-form seed alone (biased by 6-23%, METHOD.md 4; for comparison)
};

struct GaussianFitOptions {
  FitMethod method = FitMethod::LeastSquares;
  // Positive points needed for the log-linear seed (a line needs two).
  int min_positive_points = 2;
  // Ceres stopping rules; defaults converge exact Gaussian data to 1e-10 relative in B.
  int max_iterations = 200;
  double function_tolerance = 1e-14;
  double gradient_tolerance = 1e-16;
  double parameter_tolerance = 1e-12;
  // Reciprocal condition number of the scaled J^T J below which the covariance is refused.
  double min_reciprocal_condition = 1e-12;
};

struct GaussianFit {
  FitStatus status = FitStatus::TooFewPoints;
  double A = 0.0, B = 0.0;              // in the caller's units of P and k
  double sigma_A = 0.0, sigma_B = 0.0;  // 1-sigma, covariance scaled by the residual variance
  double lambda = 0.0;                  // sqrt(B)
  double sigma_lambda = 0.0;            // sigma_B / (2 lambda)
  double residual_variance = 0.0;       // sum r^2 / (n - 2), in the caller's units of P^2
  double seed_B = 0.0;                  // the log-linear estimate the solver started from
  int points = 0;
  int positive_points = 0;
  int iterations = 0;
  std::string message;
  bool ok() const { return status == FitStatus::Ok; }
};

GaussianFit fit_gaussian(std::span<const double> k, std::span<const double> power,
                         const GaussianFitOptions& options = {});

}  // namespace ejecta
