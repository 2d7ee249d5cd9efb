// Gaussian fit P(k) = A exp(-B k^2): closed-form seed, Ceres refinement, covariance errors.
#include "ejecta/stages/fit.hpp"

#include <ceres/ceres.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "ejecta/core/stats.hpp"

namespace ejecta {
namespace {

// Bounds of the solver's unknowns (scaled units: u = k / k_max, q = P / P_max). B' outside them
// means lambda_c far below the sample spacing or far beyond the line: the analysis calls that
// "unresolved". A' is bounded so that exp() never overflows.
constexpr double kLogBMin = -27.631021115928547;  // log(1e-12)
constexpr double kLogBMax = 18.420680743952367;   // log(1e8)
constexpr double kLogAMin = -27.631021115928547;
constexpr double kLogAMax = 27.631021115928547;
// The weighted fit's noise dispersion: from the harmonics where the pattern is below this share
// of S_n, when they leave at least kMinNoiseHarmonics degrees of freedom (else the dispersion of
// all harmonics).
constexpr double kNoiseDominated = 0.05;
constexpr int kMinNoiseHarmonics = 8;
// A fitted noise level stays within this factor (in log) of the one given.
constexpr double kLogNoiseRange = 4.605170185988091;  // log(100)

struct GaussianResidual {
  GaussianResidual(double u, double q) : u2(u * u), q(q) {}
  template <typename T>
  bool operator()(const T* const a, const T* const b, T* residual) const {
    residual[0] = exp(a[0] - exp(b[0]) * u2) - q;
    return true;
  }
  double u2, q;
};

struct Seed {
  bool ok = false;
  double log_a = 0.0, log_b = 0.0;
  double sigma_b_scaled = 0.0;  // standard error of B' from the weighted regression
};

// log q = log A' - B' u^2 over the points with q > 0, weighted by q^2 (the weights that undo the
// log transform's amplification of small values).
Seed log_linear_seed(const std::vector<double>& u, const std::vector<double>& q) {
  double sw = 0, sx = 0, sy = 0, sxx = 0, sxy = 0;
  int m = 0;
  for (std::size_t i = 0; i < u.size(); ++i) {
    if (!(q[i] > 0.0)) continue;
    double w = q[i] * q[i], x = u[i] * u[i], y = std::log(q[i]);
    sw += w;
    sx += w * x;
    sy += w * y;
    sxx += w * x * x;
    sxy += w * x * y;
    ++m;
  }
  Seed seed;
  double det = sw * sxx - sx * sx;
  if (m < 2 || !(det > 1e-300 * sw * sxx) || !(sw > 0.0)) return seed;
  double slope = (sw * sxy - sx * sy) / det;
  double intercept = (sy - slope * sx) / sw;
  seed.ok = true;
  seed.log_b = std::clamp(slope < 0.0 ? std::log(-slope) : kLogBMin, kLogBMin, kLogBMax);
  seed.log_a = std::clamp(intercept, kLogAMin, kLogAMax);
  if (m > 2) {
    double ss = 0.0;
    for (std::size_t i = 0; i < u.size(); ++i) {
      if (!(q[i] > 0.0)) continue;
      double r = std::log(q[i]) - (intercept + slope * u[i] * u[i]);
      ss += q[i] * q[i] * r * r;
    }
    // Weighted least squares: var(slope) = s^2 sum(w) / det with s^2 = sum(w r^2) / (m - 2).
    seed.sigma_b_scaled = std::sqrt(std::max(0.0, ss / (m - 2) * sw / det));
  }
  return seed;
}

// Both fits' solve: (log A', log B') within the bounds above, the options' stopping rules.
ceres::Solver::Summary solve_bounded(ceres::Problem& problem, double& log_a, double& log_b,
                                     const GaussianFitOptions& options) {
  problem.SetParameterLowerBound(&log_a, 0, kLogAMin);
  problem.SetParameterUpperBound(&log_a, 0, kLogAMax);
  problem.SetParameterLowerBound(&log_b, 0, kLogBMin);
  problem.SetParameterUpperBound(&log_b, 0, kLogBMax);
  ceres::Solver::Options solver;
  solver.linear_solver_type = ceres::DENSE_QR;
  solver.max_num_iterations = options.max_iterations;
  solver.function_tolerance = options.function_tolerance;
  solver.gradient_tolerance = options.gradient_tolerance;
  solver.parameter_tolerance = options.parameter_tolerance;
  solver.logging_type = ceres::SILENT;
  solver.minimizer_progress_to_stdout = false;
  solver.num_threads = 1;
  ceres::Solver::Summary summary;
  ceres::Solve(solver, &problem, &summary);
  return summary;
}

}  // namespace

const char* to_string(FitStatus status) {
  switch (status) {
    case FitStatus::Ok: return "ok";
    case FitStatus::TooFewPoints: return "too_few_points";
    case FitStatus::NoConvergence: return "no_convergence";
    case FitStatus::RankDeficient: return "rank_deficient";
    case FitStatus::NotFinite: return "not_finite";
    case FitStatus::BadInput: return "bad_input";
  }
  return "unknown";
}

GaussianFit fit_gaussian(std::span<const double> k, std::span<const double> power,
                         const GaussianFitOptions& options) {
  const std::size_t n = std::min(k.size(), power.size());
  if (options.method == FitMethod::Whittle || options.method == FitMethod::Weighted) {
    const std::vector<double> zero(n, 0.0);  // P taken as signal alone (fit.hpp)
    if (options.method == FitMethod::Weighted)
      return fit_gaussian_weighted(k.first(n), power.first(n), zero, options);
    return fit_gaussian_whittle(k.first(n), power.first(n), zero, 1.0, options);
  }
  GaussianFit fit;
  fit.points = static_cast<int>(n);
  double k_max = 0.0, p_max = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    if (!std::isfinite(k[i]) || !std::isfinite(power[i])) {
      fit.status = FitStatus::NotFinite;
      fit.message = "a wavenumber or power is not finite";
      return fit;
    }
    k_max = std::max(k_max, std::abs(k[i]));
    p_max = std::max(p_max, std::abs(power[i]));
    if (power[i] > 0.0) ++fit.positive_points;
  }
  if (n < 3 || fit.positive_points < std::max(options.min_positive_points, 2) || !(k_max > 0.0) ||
      !(p_max > 0.0)) {
    fit.status = FitStatus::TooFewPoints;
    fit.message = "need at least 3 points, " + std::to_string(std::max(options.min_positive_points, 2)) +
                  " of them positive; got " + std::to_string(n) + " points, " +
                  std::to_string(fit.positive_points) + " positive";
    return fit;
  }

  std::vector<double> u(n), q(n);
  for (std::size_t i = 0; i < n; ++i) {
    u[i] = k[i] / k_max;
    q[i] = power[i] / p_max;
  }
  Seed seed = log_linear_seed(u, q);
  if (!seed.ok) {
    fit.status = FitStatus::TooFewPoints;
    fit.message = "the positive points do not span two distinct wavenumbers";
    return fit;
  }
  fit.seed_B = std::exp(seed.log_b) / (k_max * k_max);

  double log_a = seed.log_a, log_b = seed.log_b;
  if (options.method != FitMethod::LogLinear) {
    ceres::Problem problem;
    ceres::LossFunction* loss = nullptr;
    if (options.method == FitMethod::Robust) {
      std::vector<double> abs_res(n);
      for (std::size_t i = 0; i < n; ++i)
        abs_res[i] = std::abs(std::exp(log_a - std::exp(log_b) * u[i] * u[i]) - q[i]);
      double scale = std::max(upper_median(abs_res), 1e-12);
      loss = new ceres::CauchyLoss(scale);
    }
    for (std::size_t i = 0; i < n; ++i) {
      auto* cost = new ceres::AutoDiffCostFunction<GaussianResidual, 1, 1, 1>(new GaussianResidual(u[i], q[i]));
      problem.AddResidualBlock(cost, loss, &log_a, &log_b);
    }
    ceres::Solver::Summary summary = solve_bounded(problem, log_a, log_b, options);
    fit.iterations = static_cast<int>(summary.iterations.size());
    if (summary.termination_type != ceres::CONVERGENCE || !std::isfinite(log_a) || !std::isfinite(log_b)) {
      fit.status = FitStatus::NoConvergence;
      fit.message = "solver: " + summary.message;
      return fit;
    }
  }

  // Covariance of (A', B') from the Jacobian of the model in those (not the log) parameters, so
  // a B' pinned near zero still has a well-defined error.
  const double a_s = std::exp(log_a), b_s = std::exp(log_b);
  Eigen::Matrix2d jtj = Eigen::Matrix2d::Zero();
  double ss = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    double e = std::exp(-b_s * u[i] * u[i]);
    double r = a_s * e - q[i];
    Eigen::Vector2d j(e, -a_s * u[i] * u[i] * e);
    jtj += j * j.transpose();
    ss += r * r;
  }
  const double s2 = ss / static_cast<double>(n - 2);
  fit.A = a_s * p_max;
  fit.B = b_s / (k_max * k_max);
  fit.lambda = std::sqrt(fit.B);
  fit.residual_variance = s2 * p_max * p_max;

  Eigen::Vector2d d(jtj(0, 0) > 0 ? 1.0 / std::sqrt(jtj(0, 0)) : 0.0,
                    jtj(1, 1) > 0 ? 1.0 / std::sqrt(jtj(1, 1)) : 0.0);
  Eigen::Matrix2d c = d.asDiagonal() * jtj * d.asDiagonal();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(c);
  double ev_min = eig.eigenvalues()(0), ev_max = eig.eigenvalues()(1);
  if (d(0) == 0.0 || d(1) == 0.0 || !(ev_max > 0.0) || ev_min / ev_max < options.min_reciprocal_condition) {
    fit.status = FitStatus::RankDeficient;
    fit.message = "the covariance is singular (reciprocal condition " +
                  std::to_string(ev_max > 0 ? ev_min / ev_max : 0.0) + ")";
    return fit;
  }
  Eigen::Matrix2d cov = d.asDiagonal() * c.inverse() * d.asDiagonal() * s2;
  if (options.method == FitMethod::LogLinear) {
    fit.sigma_B = seed.sigma_b_scaled / (k_max * k_max);
  } else {
    fit.sigma_B = std::sqrt(std::max(0.0, cov(1, 1))) / (k_max * k_max);
  }
  fit.sigma_A = std::sqrt(std::max(0.0, cov(0, 0))) * p_max;
  fit.sigma_lambda = fit.lambda > 0.0 ? fit.sigma_B / (2.0 * fit.lambda) : 0.0;
  fit.status = FitStatus::Ok;
  return fit;
}

namespace {

// x - 1 - log x, with its series about x = 1 (d = x - 1) where the difference cancels.
double whittle_gap(double x) {
  const double d = x - 1.0;
  if (std::abs(d) < 1e-4) return d * d * (0.5 - d * (1.0 / 3.0 - d * 0.25));
  return d - std::log(x);
}

// One harmonic's deviance residual (fit.hpp) in the scaled unknowns a = log A', b = log B'.
class WhittleResidual : public ceres::SizedCostFunction<1, 1, 1> {
 public:
  WhittleResidual(double u, double q, double noise, double nu)
      : u2_(u * u), q_(q), noise_(noise), nu_(nu) {}
  bool Evaluate(double const* const* p, double* residual, double** jacobians) const override {
    const double e = std::exp(p[1][0]) * u2_;
    const double g = std::exp(p[0][0] - e);  // the Gaussian term of S
    const double s = noise_ + g;
    if (!(s > 0.0) || !std::isfinite(s)) return false;
    double r = 0.0, dr_ds = 0.0;
    if (q_ > 0.0) {
      // r = sign(x - 1) sqrt(2 nu (x - 1 - log x)), x = q / S; dr/dS = dr/dx (-x / S).
      const double x = q_ / s, d = x - 1.0;
      const double root = std::sqrt(2.0 * nu_ * whittle_gap(x));
      r = d < 0.0 ? -root : root;
      // dr/dx = sqrt(2 nu) |1 - 1/x| / (2 sqrt(x - 1 - log x)), which tends to
      // sqrt(nu) / ((1 + d) sqrt(1 - 2 d / 3)) as d -> 0.
      const double dr_dx = std::abs(d) < 1e-4 || !(root > 0.0)
                               ? std::sqrt(nu_) / ((1.0 + d) * std::sqrt(1.0 - 2.0 * d / 3.0))
                               : nu_ * std::abs(d) / (x * root);
      dr_ds = -dr_dx * x / s;
    } else {
      // P = 0 (N > 0 here): the minimum over S >= N is at S = N, r = -sqrt(2 nu log(S / N)).
      const double l = std::log1p(g / noise_);
      const double root = std::sqrt(2.0 * nu_ * l);
      r = -root;
      dr_ds = -nu_ / (s * std::max(root, 1e-150));
    }
    residual[0] = r;
    if (jacobians) {
      if (jacobians[0]) jacobians[0][0] = dr_ds * g;
      if (jacobians[1]) jacobians[1][0] = -dr_ds * g * e;
    }
    return std::isfinite(r) && std::isfinite(dr_ds);
  }

 private:
  double u2_, q_, noise_, nu_;
};

}  // namespace

GaussianFit fit_gaussian_whittle(std::span<const double> k, std::span<const double> power,
                                 std::span<const double> noise, double averages,
                                 const GaussianFitOptions& options) {
  const std::vector<double> nu(std::min({k.size(), power.size(), noise.size()}), averages);
  return fit_gaussian_whittle(k, power, noise, std::span<const double>(nu), options);
}

GaussianFit fit_gaussian_whittle(std::span<const double> k, std::span<const double> power,
                                 std::span<const double> noise, std::span<const double> averages,
                                 const GaussianFitOptions& options) {
  GaussianFit fit;
  const std::size_t n = std::min({k.size(), power.size(), noise.size(), averages.size()});
  fit.points = static_cast<int>(n);
  for (std::size_t i = 0; i < n; ++i) {
    if (!std::isfinite(averages[i])) {
      fit.status = FitStatus::NotFinite;
      fit.message = "the number of averages is not finite";
      return fit;
    }
    if (!(averages[i] > 0.0)) {
      fit.status = FitStatus::BadInput;
      fit.message = "the number of averages must be > 0";
      return fit;
    }
    fit.averages += averages[i] / static_cast<double>(n);
  }
  double k_max = 0.0, p_max = 0.0;
  bool all_noise = true;  // every N_n > 0: the likelihood ratio against S = N exists
  for (std::size_t i = 0; i < n; ++i) {
    if (!std::isfinite(k[i]) || !std::isfinite(power[i]) || !std::isfinite(noise[i])) {
      fit.status = FitStatus::NotFinite;
      fit.message = "a wavenumber, power or noise level is not finite";
      return fit;
    }
    if (power[i] < 0.0 || noise[i] < 0.0) {
      fit.status = FitStatus::BadInput;
      fit.message =
          "the Whittle fit needs raw power and noise >= 0 (harmonic " + std::to_string(i) + ")";
      return fit;
    }
    if (power[i] <= 0.0 && noise[i] <= 0.0) {
      fit.status = FitStatus::BadInput;
      fit.message = "power and noise both 0 at harmonic " + std::to_string(i) +
                    ": the likelihood has no maximum";
      return fit;
    }
    all_noise = all_noise && noise[i] > 0.0;
    k_max = std::max(k_max, std::abs(k[i]));
    p_max = std::max(p_max, power[i]);
    if (power[i] > noise[i]) ++fit.positive_points;
  }
  const int need = std::max(options.min_positive_points, 2);
  if (n < 3 || fit.positive_points < need || !(k_max > 0.0) || !(p_max > 0.0)) {
    fit.status = FitStatus::TooFewPoints;
    fit.message = "need at least 3 points, " + std::to_string(need) +
                  " of them above the noise; got " + std::to_string(n) + " points, " +
                  std::to_string(fit.positive_points) + " above";
    return fit;
  }
  std::vector<double> u(n), q(n), z(n), excess(n);
  for (std::size_t i = 0; i < n; ++i) {
    u[i] = k[i] / k_max;
    q[i] = power[i] / p_max;
    z[i] = noise[i] / p_max;
    excess[i] = q[i] - z[i];
  }
  const Seed seed = log_linear_seed(u, excess);
  if (!seed.ok) {
    fit.status = FitStatus::TooFewPoints;
    fit.message = "the points above the noise do not span two distinct wavenumbers";
    return fit;
  }
  fit.seed_B = std::exp(seed.log_b) / (k_max * k_max);

  double log_a = seed.log_a, log_b = seed.log_b;
  ceres::Problem problem;
  for (std::size_t i = 0; i < n; ++i)
    problem.AddResidualBlock(new WhittleResidual(u[i], q[i], z[i], averages[i]), nullptr, &log_a,
                             &log_b);
  ceres::Solver::Summary summary = solve_bounded(problem, log_a, log_b, options);
  fit.iterations = static_cast<int>(summary.iterations.size());
  if (summary.termination_type != ceres::CONVERGENCE || !std::isfinite(log_a) ||
      !std::isfinite(log_b)) {
    fit.status = FitStatus::NoConvergence;
    fit.message = "solver: " + summary.message;
    return fit;
  }

  // The model, the likelihood ratio against S = N and the Fisher information in (A', B').
  const double a_s = std::exp(log_a), b_s = std::exp(log_b);
  Eigen::Matrix2d info = Eigen::Matrix2d::Zero();
  double deviance = 0.0, lr = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    const double e = std::exp(-b_s * u[i] * u[i]);
    const double s = z[i] + a_s * e;
    const Eigen::Vector2d grad(e, -a_s * u[i] * u[i] * e);
    const double nu = averages[i];
    info += nu * grad * grad.transpose() / (s * s);
    deviance +=
        q[i] > 0.0 ? 2.0 * nu * whittle_gap(q[i] / s) : 2.0 * nu * std::log1p(a_s * e / z[i]);
    if (all_noise) lr += 2.0 * nu * (std::log(z[i] / s) + q[i] / z[i] - q[i] / s);
  }
  fit.A = a_s * p_max;
  fit.B = b_s / (k_max * k_max);
  fit.lambda = std::sqrt(fit.B);
  fit.residual_variance = deviance / static_cast<double>(n - 2);
  if (all_noise) {
    if (std::isfinite(lr)) fit.likelihood_ratio = std::max(lr, 0.0);
  }

  Eigen::Vector2d d(info(0, 0) > 0 ? 1.0 / std::sqrt(info(0, 0)) : 0.0,
                    info(1, 1) > 0 ? 1.0 / std::sqrt(info(1, 1)) : 0.0);
  Eigen::Matrix2d c = d.asDiagonal() * info * d.asDiagonal();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(c);
  const double ev_min = eig.eigenvalues()(0), ev_max = eig.eigenvalues()(1);
  if (d(0) == 0.0 || d(1) == 0.0 || !(ev_max > 0.0) ||
      ev_min / ev_max < options.min_reciprocal_condition) {
    fit.status = FitStatus::RankDeficient;
    fit.message = "the Fisher information is singular (reciprocal condition " +
                  std::to_string(ev_max > 0 ? ev_min / ev_max : 0.0) + ")";
    return fit;
  }
  const Eigen::Matrix2d cov = d.asDiagonal() * c.inverse() * d.asDiagonal();
  fit.sigma_A = std::sqrt(std::max(0.0, cov(0, 0))) * p_max;
  fit.sigma_B = std::sqrt(std::max(0.0, cov(1, 1))) / (k_max * k_max);
  fit.sigma_lambda = fit.lambda > 0.0 ? fit.sigma_B / (2.0 * fit.lambda) : 0.0;
  if (!std::isfinite(fit.sigma_A) || !std::isfinite(fit.sigma_B) || !std::isfinite(fit.lambda)) {
    fit.status = FitStatus::RankDeficient;
    fit.message = "the inverse Fisher information is not finite";
    return fit;
  }
  fit.status = FitStatus::Ok;
  return fit;
}

namespace {

// One harmonic of the weighted fit, as the deviance residual of its Whittle likelihood with
// nu = 1 (WhittleResidual's) in the scaled unknowns a = log A', b = log B', c = log of the noise's
// factor: S = A' exp(-B' u^2) + exp(c) z.
class WeightedResidual : public ceres::SizedCostFunction<1, 1, 1, 1> {
 public:
  WeightedResidual(double u, double q, double z) : u2_(u * u), q_(std::max(q, 1e-300)), z_(z) {}
  bool Evaluate(double const* const* p, double* residual, double** jacobians) const override {
    const double e = std::exp(p[1][0]) * u2_;
    const double g = std::exp(p[0][0] - e);
    const double noise = std::exp(p[2][0]) * z_;
    const double s = g + noise;
    if (!(s > 0.0) || !std::isfinite(s)) return false;
    const double x = q_ / s, d = x - 1.0;
    const double root = std::sqrt(2.0 * whittle_gap(x));
    residual[0] = d < 0.0 ? -root : root;
    const double dr_dx = std::abs(d) < 1e-4 || !(root > 0.0)
                             ? 1.0 / ((1.0 + d) * std::sqrt(1.0 - 2.0 * d / 3.0))
                             : std::abs(d) / (x * root);
    const double dr_ds = -dr_dx * x / s;
    if (jacobians) {
      if (jacobians[0]) jacobians[0][0] = dr_ds * g;
      if (jacobians[1]) jacobians[1][0] = -dr_ds * g * e;
      if (jacobians[2]) jacobians[2][0] = dr_ds * noise;
    }
    return std::isfinite(residual[0]) && std::isfinite(dr_ds);
  }

 private:
  double u2_, q_, z_;
};

}  // namespace

GaussianFit fit_gaussian_weighted(std::span<const double> k, std::span<const double> power,
                                  std::span<const double> noise,
                                  const GaussianFitOptions& options) {
  const std::size_t n = std::min({k.size(), power.size(), noise.size()});
  GaussianFit fit;
  fit.points = static_cast<int>(n);
  for (std::size_t i = 0; i < n; ++i) {
    if (!(noise[i] >= 0.0) || !std::isfinite(noise[i])) {
      fit.status = std::isfinite(noise[i]) ? FitStatus::BadInput : FitStatus::NotFinite;
      fit.message = "the weighted fit needs noise >= 0 (harmonic " + std::to_string(i) + ")";
      return fit;
    }
  }
  // The unweighted fit of P - N (the paper's): the first start.
  std::vector<double> excess(n);
  for (std::size_t i = 0; i < n; ++i) excess[i] = power[i] - noise[i];
  GaussianFitOptions first = options;
  first.method = FitMethod::LeastSquares;
  fit = fit_gaussian(k.first(n), excess, first);
  if (fit.status != FitStatus::Ok && fit.status != FitStatus::RankDeficient) return fit;
  double k_max = 0.0, p_max = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    k_max = std::max(k_max, std::abs(k[i]));
    p_max = std::max(p_max, std::abs(power[i]));
  }
  std::vector<double> u(n), q(n), z(n), scaled_excess(n);
  for (std::size_t i = 0; i < n; ++i) {
    u[i] = k[i] / k_max;
    q[i] = power[i] / p_max;
    z[i] = noise[i] / p_max;
    scaled_excess[i] = excess[i] / p_max;
  }
  const bool free_noise = options.fit_noise_level;
  // The Whittle likelihood's maximum (nu = 1): the fixed point of least squares weighted by
  // 1 / S_n^2 (header). It may have more than one local maximum (a narrow pattern and a wide
  // one), so the solver starts from the unweighted fit, the log-linear seed and widths putting
  // the pattern's half power at a quarter and at half the band's largest k, and the largest
  // likelihood (smallest deviance) is kept.
  struct Start {
    double log_a, log_b;
  };
  std::vector<Start> starts;
  auto add_start = [&](double a_scaled, double b_scaled) {
    if (!(a_scaled > 0.0) || !(b_scaled > 0.0) || !std::isfinite(a_scaled) ||
        !std::isfinite(b_scaled))
      return;
    starts.push_back({std::clamp(std::log(a_scaled), kLogAMin, kLogAMax),
                      std::clamp(std::log(b_scaled), kLogBMin, kLogBMax)});
  };
  add_start(fit.A / p_max, fit.B * k_max * k_max);
  if (const Seed seed = log_linear_seed(u, scaled_excess); seed.ok)
    add_start(std::exp(seed.log_a), std::exp(seed.log_b));
  double a0 = 0.0;  // the excess over the band's lowest quarter (at least 3 harmonics)
  int low = 0;
  for (std::size_t i = 0; i < n; ++i)
    if (u[i] <= 0.25 || i < 3) {
      a0 += scaled_excess[i];
      ++low;
    }
  a0 = low > 0 ? a0 / low : 0.0;
  add_start(a0, std::log(2.0) / (0.25 * 0.25));
  add_start(a0, std::log(2.0) / (0.5 * 0.5));
  fit.iterations = 0;
  double best = std::numeric_limits<double>::infinity();
  double log_a = 0.0, log_b = 0.0, log_c = 0.0;
  std::string failure = "no start for the solver (no excess over the noise)";
  for (const Start& st : starts) {
    double a = st.log_a, b = st.log_b, c = 0.0;
    ceres::Problem problem;
    for (std::size_t i = 0; i < n; ++i)
      problem.AddResidualBlock(new WeightedResidual(u[i], q[i], z[i]), nullptr, &a, &b, &c);
    if (free_noise) {
      problem.SetParameterLowerBound(&c, 0, -kLogNoiseRange);
      problem.SetParameterUpperBound(&c, 0, kLogNoiseRange);
    } else {
      problem.SetParameterBlockConstant(&c);
    }
    const ceres::Solver::Summary summary = solve_bounded(problem, a, b, options);
    fit.iterations += static_cast<int>(summary.iterations.size());
    if (summary.termination_type != ceres::CONVERGENCE || !std::isfinite(a) || !std::isfinite(b) ||
        !std::isfinite(c)) {
      failure = "solver: " + summary.message;
      continue;
    }
    if (summary.final_cost < best) {
      best = summary.final_cost;
      log_a = a;
      log_b = b;
      log_c = c;
    }
  }
  if (!std::isfinite(best)) {
    fit.status = FitStatus::NoConvergence;
    fit.message = failure;
    return fit;
  }

  // The errors (header): the harmonics' variance V_n = G_n^2 + (2 G_n N_n + N_n^2) phi_N, one
  // realisation of the pattern and the noise as the noise-dominated harmonics' residuals show it,
  // through the sandwich M^-1 (sum j j^T V_n / S_n^4) M^-1, M = sum j j^T / S_n^2, j = grad S_n
  // in (A', B'[, c]).
  const double a_s = std::exp(log_a), b_s = std::exp(log_b), c_s = std::exp(log_c);
  const int np = free_noise ? 3 : 2;
  std::vector<double> pattern(n), floor(n), total(n);
  double pearson = 0.0, pearson_noise = 0.0;
  int noise_harmonics = 0;
  for (std::size_t i = 0; i < n; ++i) {
    pattern[i] = a_s * std::exp(-b_s * u[i] * u[i]);
    floor[i] = c_s * z[i];
    total[i] = std::max(pattern[i] + floor[i], 1e-300);
    const double r = (q[i] - total[i]) / total[i];
    pearson += r * r;
    if (pattern[i] < kNoiseDominated * total[i]) {
      pearson_noise += r * r;
      ++noise_harmonics;
    }
  }
  fit.A = a_s * p_max;
  fit.B = b_s / (k_max * k_max);
  fit.lambda = std::sqrt(fit.B);
  fit.noise_scale = c_s;
  if (n <= static_cast<std::size_t>(np)) {
    fit.status = FitStatus::TooFewPoints;
    fit.message = "no more harmonics than parameters: no error bar";
    return fit;
  }
  const int noise_dof = noise_harmonics - (free_noise ? 1 : 0);
  const double phi_noise = noise_dof >= kMinNoiseHarmonics ? pearson_noise / noise_dof
                                                           : pearson / static_cast<double>(n - np);
  fit.residual_variance = phi_noise;
  Eigen::MatrixXd info = Eigen::MatrixXd::Zero(np, np), meat = Eigen::MatrixXd::Zero(np, np);
  for (std::size_t i = 0; i < n; ++i) {
    const double e = std::exp(-b_s * u[i] * u[i]);
    Eigen::VectorXd j(np);
    j(0) = e;
    j(1) = -a_s * u[i] * u[i] * e;
    if (free_noise) j(2) = z[i];
    const double s2 = total[i] * total[i];
    const double v =
        pattern[i] * pattern[i] + (2.0 * pattern[i] * floor[i] + floor[i] * floor[i]) * phi_noise;
    info += j * j.transpose() / s2;
    meat += j * j.transpose() * (v / (s2 * s2));
  }
  Eigen::VectorXd d(np);
  for (int i = 0; i < np; ++i) d(i) = info(i, i) > 0 ? 1.0 / std::sqrt(info(i, i)) : 0.0;
  const Eigen::MatrixXd c = d.asDiagonal() * info * d.asDiagonal();
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(c);
  const double ev_min = eig.eigenvalues()(0), ev_max = eig.eigenvalues()(np - 1);
  if (d.minCoeff() == 0.0 || !(ev_max > 0.0) ||
      ev_min / ev_max < options.min_reciprocal_condition) {
    fit.status = FitStatus::RankDeficient;
    fit.message = "the covariance is singular (reciprocal condition " +
                  std::to_string(ev_max > 0 ? ev_min / ev_max : 0.0) + ")";
    return fit;
  }
  const Eigen::MatrixXd bread = d.asDiagonal() * c.inverse() * d.asDiagonal();
  const Eigen::MatrixXd cov = bread * meat * bread;
  fit.sigma_A = std::sqrt(std::max(0.0, cov(0, 0))) * p_max;
  fit.sigma_B = std::sqrt(std::max(0.0, cov(1, 1))) / (k_max * k_max);
  fit.sigma_lambda = fit.lambda > 0.0 ? fit.sigma_B / (2.0 * fit.lambda) : 0.0;
  if (!std::isfinite(fit.sigma_A) || !std::isfinite(fit.sigma_B)) {
    fit.status = FitStatus::RankDeficient;
    fit.message = "the covariance is not finite";
    return fit;
  }
  fit.status = FitStatus::Ok;
  fit.message.clear();
  return fit;
}

std::vector<double> pattern_averages(std::span<const double> pattern, std::span<const double> noise,
                                     double noise_averages) {
  const std::size_t n = std::min(pattern.size(), noise.size());
  std::vector<double> nu(n, 1.0);
  const double f = std::max(noise_averages, 1.0);
  for (std::size_t i = 0; i < n; ++i) {
    const double g = std::max(pattern[i], 0.0), z = std::max(noise[i], 0.0);
    const double var = g * g + (2.0 * g * z + z * z) / f;
    const double v = var > 0.0 ? (g + z) * (g + z) / var : 1.0;
    nu[i] = std::isfinite(v) ? std::clamp(v, 1.0, f) : 1.0;
  }
  return nu;
}

double effective_averages(std::span<const std::vector<double>> frames,
                          std::span<const double> model) {
  const std::size_t f = frames.size();
  if (f <= 1) return 1.0;
  // Per frame, the normalised fluctuations at the harmonics every frame has.
  std::size_t m = model.size();
  for (const auto& p : frames) m = std::min(m, p.size());
  double same = 0.0, cross = 0.0;  // sums of products of fluctuations: i = j, i != j
  long harmonics = 0;
  for (std::size_t n = 0; n < m; ++n) {
    if (!(model[n] > 0.0) || !std::isfinite(model[n])) continue;
    double sum = 0.0, sq = 0.0;
    bool finite = true;
    for (const auto& p : frames) {
      const double x = p[n] / model[n] - 1.0;
      finite = finite && std::isfinite(x);
      sum += x;
      sq += x * x;
    }
    if (!finite) continue;
    same += sq;
    cross += sum * sum - sq;  // sum over ordered pairs i != j of x_i x_j
    ++harmonics;
  }
  const double fd = static_cast<double>(f);
  double rho = 1.0;  // nothing to measure: count the frames once
  if (harmonics > 0 && same > 0.0) rho = (cross / (fd * (fd - 1.0))) / (same / fd);
  rho = std::clamp(rho, 0.0, 1.0);
  return fd / (1.0 + (fd - 1.0) * rho);
}

GaussianFit refit_whittle_shared_pattern(std::span<const double> k, std::span<const double> power,
                                         std::span<const double> noise, const GaussianFit& first,
                                         double noise_averages, const GaussianFitOptions& options) {
  std::vector<double> pattern(k.size());
  for (std::size_t i = 0; i < k.size(); ++i) pattern[i] = first.A * std::exp(-first.B * k[i] * k[i]);
  const std::vector<double> nu = pattern_averages(pattern, noise, noise_averages);
  return fit_gaussian_whittle(k, power, noise, std::span<const double>(nu), options);
}

}  // namespace ejecta
