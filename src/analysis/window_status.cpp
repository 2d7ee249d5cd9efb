#include "ejecta/analysis/window_status.hpp"

#include <cmath>
#include <utility>

#include "ejecta/core/text.hpp"

namespace ejecta {

StatusLadder::StatusLadder(StatusOptions options) : options_(std::move(options)) {}

bool StatusLadder::fail(const std::string& status, const std::string& why) {
  status_ = status;
  message_ = why;
  return false;
}

bool StatusLadder::data(bool enough, const std::string& status, const std::string& why) {
  if (!undecided()) return false;
  return enough || fail(status, why);
}

bool StatusLadder::varies(bool varies, const std::string& why) {
  if (!undecided()) return false;
  return varies || fail(options_.no_signal, why);
}

bool StatusLadder::significant(bool significant, const std::string& why) {
  if (!undecided()) return false;
  gate_reached_ = true;
  if (significant) return true;
  gate_message_ = why;
  return !options_.significance_gate || fail(options_.no_signal, why);
}

bool StatusLadder::fit(const GaussianFit& fit) {
  if (!undecided()) return false;
  const std::string name = to_string(fit.status);
  if (!fit.ok()) return fail("no_fit", fit.message.empty() ? name : name + ": " + fit.message);
  if (!std::isfinite(fit.lambda) || !std::isfinite(fit.sigma_lambda))
    return fail("no_fit", name + ": lambda_c or its error is not finite");
  return true;
}

bool StatusLadder::resolved(double lambda, const ResolvedRange& range, double k_lo) {
  if (!undecided()) return false;
  const std::string value = range.quantity + " = " + format_significant(lambda) + range.unit;
  if (!(lambda >= range.min))
    return fail("unresolved", value + " is below " + range.min_name + " (" +
                                  format_significant(range.min) + range.unit + ")");
  if (!(lambda <= range.max))
    return fail("unresolved", value + " exceeds " + range.max_name + " (" +
                                  format_significant(range.max) + range.unit + ")");
  if (options_.max_lambda_k_lo && lambda * k_lo > *options_.max_lambda_k_lo)
    return fail("unresolved", value + ": the Gaussian has decayed before the fit band starts (" +
                                  range.quantity + " k_lo = " + format_significant(lambda * k_lo) +
                                  " > " + format_significant(*options_.max_lambda_k_lo) + ")");
  return true;
}

bool StatusLadder::resolved(bool resolved, const std::string& why) {
  if (!undecided()) return false;
  return resolved || fail("unresolved", why);
}

std::string StatusLadder::status() const {
  if (!undecided()) return status_;
  return gate_message_.empty() ? "ok" : options_.below_noise;
}

std::string StatusLadder::message() const {
  return undecided() ? gate_message_ : message_;
}

std::optional<std::string> StatusLadder::gate_status() const {
  if (!gate_reached_) return std::nullopt;
  return gate_message_.empty() ? "ok" : options_.no_signal;
}

}  // namespace ejecta
