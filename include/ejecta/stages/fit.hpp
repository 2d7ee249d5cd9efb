// Stage 5 — fit: P(k) = A exp(-B k^2) by unweighted least squares on P itself (docs/method.md 6).
//
// Conditioning: k is scaled by the band's largest |k| and P by its largest |P| before fitting, so
// the solver sees numbers of order one whatever the units (1e-300 or 1e+300 both work). Positivity:
// the solver's unknowns are a = log A', b = log B' (A', B' the scaled parameters), so A, B > 0
// hold by construction. Seed: the closed-form log-linear estimate (a straight line through
// log P vs k^2 over the positive points). Errors: the covariance (J^T J)^-1 of (A, B) at the
// solution, scaled by the residual variance s^2 = sum r^2 / (n - 2).
//
// Whittle (fit_gaussian_whittle; FitMethod::Whittle): a periodogram harmonic of one realization is
// not Gaussian about its mean S_n but exponential (chi^2 with 2 dof), and the mean of nu
// independent ones is S_n chi^2_{2 nu} / (2 nu), so the unweighted fit above follows single large
// points and its residual-scaled error does not know how they scatter. The Whittle likelihood
// minimises sum_n nu [log S_n + P_n / S_n] with S_n = N_n + A exp(-B k_n^2): P_n the RAW averaged
// power (not noise-subtracted), N_n the noise at harmonic n (known: the Poisson floor, the noise
// band, a band's rows), nu the (effective) number of independent periodograms averaged. The same
// conventions as above (scaled k and P, log-parameters, bounds, the log-linear seed, here of
// P_n - N_n, Ceres): the solver sees the deviance residuals
//   r_n = sign(P_n - S_n) sqrt(2 nu (P_n / S_n - 1 - log(P_n / S_n))),
// whose sum of squares is twice the negative log-likelihood less its minimum over each S_n (a
// constant), so the least-squares minimum is the likelihood's maximum; analytic Jacobian, with the
// series about P = S where the square root's derivative is 0 / 0. Errors: the inverse Fisher
// information I = sum_n nu grad S_n grad S_n^T / S_n^2 (not residual-scaled). A scalar nu does not
// move (A, B); it scales the errors by 1 / sqrt(nu) and the likelihood ratio by nu. nu may
// differ by harmonic (pattern_averages: frames sharing one realization of the pattern).
// Significance: the likelihood ratio LR = 2 nu sum_n [log(N_n / S_n) + P_n / N_n - P_n / S_n] of
// the fit against S = N (no pattern); sqrt(LR) is its significance in standard deviations (the
// signed root of a one-sided test of A = 0; B is undefined under S = N, which makes that
// conservative as a global significance only when the threshold is high, as the 5 used here).
#pragma once

#include <optional>
#include <span>
#include <string>
#include <vector>

namespace ejecta {

enum class FitStatus {
  Ok,
  TooFewPoints,   // fewer than min_positive_points points > 0, or fewer than 3 points in all
  NoConvergence,  // the solver stopped without converging
  RankDeficient,  // J^T J is singular to working precision: no honest error bar
  NotFinite,      // an input was NaN or infinite
  BadInput,       // Whittle: a negative power or noise, or averages not > 0
};

const char* to_string(FitStatus status);

enum class FitMethod {
  LeastSquares,  // Ceres, plain squared loss: the paper's fit (default)
  Robust,        // Ceres with a Cauchy loss (scale: the median absolute residual of the seed)
  LogLinear,     // the closed-form seed alone (biased by 6-23%, docs/method.md 6; for comparison)
  // Whittle likelihood (header). fit_gaussian with it treats P as signal only (N = 0, nu = 1);
  // the analyses call fit_gaussian_whittle with their noise and effective averages.
  Whittle,
  // Least squares weighted by each harmonic's expected scatter (fit_gaussian_weighted); the
  // analyses call it with their noise. fit_gaussian with it treats P as signal only (N = 0).
  Weighted,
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
  // Weighted: the noise N_n is scaled by a fitted factor (GaussianFit::noise_scale, within a
  // factor 100 of 1) instead of taken as known, so its own uncertainty enters the errors (the
  // caller passes the harmonics that fix it, e.g. the noise band's, with the fit band's).
  bool fit_noise_level = false;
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
  // Whittle only: the averages nu used, and LR against S = N (nullopt when some N_n is 0).
  double averages = 0.0;
  std::optional<double> likelihood_ratio;
  double noise_scale = 1.0;  // Weighted with fit_noise_level: the fitted factor on N_n
  std::string message;
  bool ok() const { return status == FitStatus::Ok; }
};

GaussianFit fit_gaussian(std::span<const double> k, std::span<const double> power,
                         const GaussianFitOptions& options = {});

// The Whittle fit of S_n = N_n + A exp(-B k_n^2) to the raw averaged power P_n (header). `noise`
// holds N_n (>= 0) for every k; `averages` is nu (> 0). sigma_A, sigma_B: inverse Fisher
// information; residual_variance: the deviance per degree of freedom sum r_n^2 / (n - 2),
// dimensionless (about 1 + 1 / (6 nu) for an exact model; reported, not used). A solver that
// converged sets A, B and likelihood_ratio even when the covariance is then refused
// (RankDeficient), so a caller can tell "no pattern" from "no error bar".
GaussianFit fit_gaussian_whittle(std::span<const double> k, std::span<const double> power,
                                 std::span<const double> noise, double averages,
                                 const GaussianFitOptions& options = {});
// Same with nu_n per harmonic (`averages[n]` > 0); `averages` of the result is their mean.
GaussianFit fit_gaussian_whittle(std::span<const double> k, std::span<const double> power,
                                 std::span<const double> noise, std::span<const double> averages,
                                 const GaussianFitOptions& options = {});

// The fit of S_n = N_n + A exp(-B k_n^2) to the raw averaged power P_n weighted by each
// harmonic's expected scatter (FitMethod::Weighted): a harmonic of one realization scatters like
// an exponential, its standard deviation its mean S_n, so least squares with weights 1 / S_n^2 at
// the solution's own S_n. That fixed point solves sum (P_n - S_n) grad S_n / S_n^2 = 0, the
// score of the Whittle likelihood with nu = 1, and is found as that likelihood's maximum (one
// Ceres solve from the unweighted fit of P - N; deviance residuals as fit_gaussian_whittle's).
// Its errors: each harmonic's variance is V_n = G_n^2 + (2 G_n N_n + N_n^2) phi_N
// (pattern_averages' variance with F_N = 1 / phi_N), G_n = A exp(-B k_n^2): the pattern one
// realization (the frames of a window see the same rays), the noise as its scatter shows, phi_N
// the Pearson dispersion sum ((P_n - S_n) / S_n)^2 / (m - c) over the m harmonics where G_n <
// 0.05 S_n, c the noise levels fitted (1 for one draw, 1 / F for the mean of F independent ones;
// residual_variance; the dispersion of every harmonic when m - c < 8); the covariance the
// sandwich M^-1 (sum grad S grad S^T V_n / S_n^4) M^-1, M = sum grad S grad S^T / S_n^2. It
// assumes the harmonics independent and S_n's shape right.
GaussianFit fit_gaussian_weighted(std::span<const double> k, std::span<const double> power,
                                  std::span<const double> noise,
                                  const GaussianFitOptions& options = {});

// nu_n for frames that share one realization of the pattern G_n and see F_N effective
// independent draws of the noise N_n (the noise's effective_averages, e.g. over the noise band):
// per frame P = |s + w_i|^2 with s fixed and w_i independent, so the mean of the frames has
// Var = G^2 + (2 G N + N^2) / F_N about G + N, nu_n = (G + N)^2 / Var, clamped to [1, F_N]:
// 1 where the pattern dominates, F_N where the noise does.
std::vector<double> pattern_averages(std::span<const double> pattern, std::span<const double> noise,
                                     double noise_averages);

// The second Whittle pass for frames that share one realization of the pattern: nu_n from the
// first fit's pattern A exp(-B k_n^2) and the noise's effective averages (pattern_averages),
// then the fit again with them.
GaussianFit refit_whittle_shared_pattern(std::span<const double> k, std::span<const double> power,
                                         std::span<const double> noise, const GaussianFit& first,
                                         double noise_averages,
                                         const GaussianFitOptions& options = {});

// Kish's effective number of independent periodograms in a mean of F: nu = F / (1 + (F - 1) rho),
// rho the mean correlation between two frames' normalised fluctuations P_in / S_n - 1 over the
// band's harmonics (each frame's `frames[i][n]` against the model `model[n]`, e.g. a Whittle fit
// with nu = 1), clamped to [0, 1]: frames showing the same grains (rho ~ 1) count once,
// independent frames F times. One frame: 1. Non-positive model values are skipped.
double effective_averages(std::span<const std::vector<double>> frames,
                          std::span<const double> model);

}  // namespace ejecta
