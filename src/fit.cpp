// Gaussian fit P(k) = A exp(-B k^2): closed-form seed, Ceres refinement, covariance errors.
#include "ejecta/fit.hpp"

#include <ceres/ceres.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <vector>

namespace ejecta {
namespace {

// Bounds of the solver's unknowns (scaled units: u = k / k_max, q = P / P_max). B' outside them
// means lambda_c far below the sample spacing or far beyond the line: the analysis calls that
// "unresolved". A' is bounded so that exp() never overflows.
constexpr double kLogBMin = -27.631021115928547;  // log(1e-12)
constexpr double kLogBMax = 18.420680743952367;   // log(1e8)
constexpr double kLogAMin = -27.631021115928547;
constexpr double kLogAMax = 27.631021115928547;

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

}  // namespace

const char* to_string(FitStatus status) {
  switch (status) {
    case FitStatus::Ok: return "ok";
    case FitStatus::TooFewPoints: return "too_few_points";
    case FitStatus::NoConvergence: return "no_convergence";
    case FitStatus::RankDeficient: return "rank_deficient";
    case FitStatus::NotFinite: return "not_finite";
  }
  return "unknown";
}

GaussianFit fit_gaussian(std::span<const double> k, std::span<const double> power,
                         const GaussianFitOptions& options) {
  GaussianFit fit;
  const std::size_t n = std::min(k.size(), power.size());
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
      std::nth_element(abs_res.begin(), abs_res.begin() + n / 2, abs_res.end());
      double scale = std::max(abs_res[n / 2], 1e-12);
      loss = new ceres::CauchyLoss(scale);
    }
    for (std::size_t i = 0; i < n; ++i) {
      auto* cost = new ceres::AutoDiffCostFunction<GaussianResidual, 1, 1, 1>(new GaussianResidual(u[i], q[i]));
      problem.AddResidualBlock(cost, loss, &log_a, &log_b);
    }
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

}  // namespace ejecta
