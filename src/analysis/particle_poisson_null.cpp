// poisson_null_spread: the paper's reading of curtains that hold no pattern at all
// (particles.hpp, docs/method.md 12).
#include <algorithm>
#include <cmath>
#include <map>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "ejecta/analysis/particles.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/core/stats.hpp"

namespace ejecta {

namespace {

constexpr double kPi = std::numbers::pi;

// A uniform double in [0, 1) from the generator's top 53 bits (mt19937_64's output is fixed by
// the standard, so a seed gives the same curtains everywhere).
double uniform01(std::mt19937_64& rng) {
  return static_cast<double>(rng() >> 11) * 0x1.0p-53;
}

// `grains` at independent uniform azimuths on a ring about the axis, all inside the band.
Snapshot poisson_curtain(int grains, const ParticleAnalysisOptions& o, std::mt19937_64& rng) {
  Snapshot s;
  s.box_lo = {-1.0, -1.0, 0.0};
  s.box_hi = {1.0, 1.0, 1.0};
  s.source = "Poisson curtain";
  const double z = 0.5 * (o.band_lo_mm + o.band_hi_mm) * 1e-3;
  for (int i = 0; i < grains; ++i) {
    const double phi = -kPi + 2.0 * kPi * uniform01(rng);
    s.add(i + 1, o.bed_type, 0.1 * std::cos(phi), 0.1 * std::sin(phi), z, 0.0, 0.0, 0.0, 0.0);
  }
  return s;
}

}  // namespace

PoissonNull poisson_null_spread(const ParticleAnalysis& observed,
                                const ParticleAnalysisOptions& options, int trials,
                                std::uint64_t seed) {
  if (trials < 1) {
    throw InputError("particles: Poisson trials must be at least 1, got " + std::to_string(trials));
  }
  ParticleAnalysisOptions o = options;
  o.significance_gate = false;
  o.poisson_null_trials = 0;
  validate(o);

  PoissonNull null;
  null.particles = observed.particles;
  null.trials = trials;
  null.seed = seed;
  std::mt19937_64 rng(seed);
  const ImpactAxis axis{0.0, 0.0, 0.0};
  std::map<std::string, int> statuses;
  std::vector<double> thetas, significances;
  for (int t = 0; t < trials; ++t) {
    const ParticleAnalysis r =
        analyse_particles(poisson_curtain(observed.particles, o, rng), axis, o);
    ++statuses[r.status];
    if (r.theta_rad) thetas.push_back(*r.theta_rad);
    if (r.significance) significances.push_back(*r.significance);
  }
  null.statuses.assign(statuses.begin(), statuses.end());
  null.fitted = static_cast<int>(thetas.size());
  if (!thetas.empty()) {
    std::sort(thetas.begin(), thetas.end());
    null.theta_p05_rad = quantile_of_sorted(thetas, 0.05);
    null.theta_median_rad = quantile_of_sorted(thetas, 0.5);
    null.theta_p95_rad = quantile_of_sorted(thetas, 0.95);
  }
  if (!significances.empty()) {
    std::sort(significances.begin(), significances.end());
    null.significance_p95 = quantile_of_sorted(significances, 0.95);
    if (observed.significance) {
      const auto at_least =
          significances.end() -
          std::lower_bound(significances.begin(), significances.end(), *observed.significance);
      null.significance_p_value =
          static_cast<double>(1 + at_least) / static_cast<double>(1 + trials);
    }
  }
  return null;
}

}  // namespace ejecta
