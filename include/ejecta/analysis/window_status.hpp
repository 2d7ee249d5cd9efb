// Stage — window status: the method's one status ladder. Every measured unit of the project (a
// window of a line or ring, a ring or the azimuthal estimate around a crater, a particle snapshot
// or window of snapshots) climbs the same rungs in the same order; the first rung it fails names
// its status and says why in one sentence (docs/method.md section 8, docs/results.md "Statuses"):
//   1. data:     enough usable data for a spectrum, else the caller's status (`limb`,
//                `bad_pixels`, `degenerate`, `outside`, `sparse`);
//   2. signal:   a profile that varies, and a fit band significant above the noise (the gate),
//                else `no_signal` (the particle analysis' name for it: `sparse`);
//   3. fit:      the Gaussian fit converged to finite numbers, else `no_fit`;
//   4. resolved: lambda_c within the range the sampling resolves, a blur correction smaller than
//                B, and (an option, the crater maps') a Gaussian not yet decayed where the fit
//                band starts, else `unresolved`;
//   5. `ok`.
// Without the significance gate (StatusOptions::significance_gate = false) a unit whose fit band
// is not significant still goes on to the fit; where it would have been `ok` it ends
// `below_noise` instead (the particles' `below_poisson_floor`), its number reported, and the
// gate's verdict stays readable beside it (gate_status, gate_message).
#pragma once

#include <optional>
#include <string>

#include "ejecta/stages/fit.hpp"

namespace ejecta {

struct StatusOptions {
  // The status of a unit without a pattern above the noise: "no_signal" (the image analysis, the
  // crater maps); the particle analysis says "sparse", as the paper's reading of too few grains.
  std::string no_signal = "no_signal";
  // true (default): a fit band that is not significant ends the unit at the signal rung. false:
  // it is fitted anyway, and an otherwise ok unit gets `below_noise` as its status.
  bool significance_gate = true;
  // The status of an ungated unit that passed every other rung (the particle analysis:
  // "below_poisson_floor").
  std::string below_noise = "below_noise";
  // When set, lambda_c k_lo above it is "unresolved": the Gaussian exp(-lambda^2 k^2) has fallen
  // below exp(-max^2) of its peak at the fit band's first harmonic k_lo, so A and B would be an
  // extrapolation below the band. Unset (default) for the curtains and the particles; the crater
  // maps set 2 (exp(-4)), where the rings' coarse pixels let a wide Gaussian pass the other rungs.
  std::optional<double> max_lambda_k_lo = std::nullopt;
};

// The range of lambda_c a unit resolves, and how the messages name its ends and unit.
struct ResolvedRange {
  double min = 0.0;                   // e.g. two samples
  double max = 0.0;                   // e.g. the line's length, or 2 pi
  std::string quantity = "lambda_c";  // "theta_c" where sqrt(B) is an angle
  std::string unit;                   // " mm", " km", " rad" (with its leading space)
  std::string min_name = "two samples";
  std::string max_name = "the line";
};

// One unit's climb. Each rung returns whether the unit is still undecided, so that a caller does
// the next rung's work only when it is needed; once a rung has failed, later rungs change nothing.
class StatusLadder {
 public:
  explicit StatusLadder(StatusOptions options = {});

  // Rung 1: enough usable data; otherwise `status` (the caller's name for what is missing).
  bool data(bool enough, const std::string& status, const std::string& why);
  // Rung 2, not bypassed: the profile varies at all (a flat one has no spectrum to fit).
  bool varies(bool varies, const std::string& why);
  // Rung 2, the significance gate: the fit band stands above the noise. Without the gate a failed
  // test is remembered (gate_status) and the unit goes on.
  bool significant(bool significant, const std::string& why);
  // Rung 3: the fit converged, with a finite lambda and error.
  bool fit(const GaussianFit& fit);
  // Rung 4: lambda_c within `range`; with max_lambda_k_lo set, lambda k_lo below it.
  bool resolved(double lambda, const ResolvedRange& range, double k_lo = 0.0);
  // Rung 4, a condition of the caller's (the blur correction smaller than the fitted B).
  bool resolved(bool resolved, const std::string& why);

  // True until a rung has failed.
  bool undecided() const { return status_.empty(); }
  // The status: the failed rung's, else "ok" (or below_noise when the gate was bypassed).
  std::string status() const;
  // Why, when the status is not "ok": the failed rung's sentence, or the gate's.
  std::string message() const;
  // What the significance gate says: "ok", or the no_signal status when its test failed (then
  // gate_message says why); nullopt when the unit did not reach the gate.
  std::optional<std::string> gate_status() const;
  const std::string& gate_message() const { return gate_message_; }
  const StatusOptions& options() const { return options_; }

 private:
  bool fail(const std::string& status, const std::string& why);

  StatusOptions options_;
  std::string status_, message_;  // empty while undecided
  bool gate_reached_ = false;
  std::string gate_message_;  // non-empty when the gate's test failed
};

}  // namespace ejecta
