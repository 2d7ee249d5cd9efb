// Stage 4 — spectrum: power spectra, averaged over a window, noise subtracted (docs/method.md 5).
//
// One mechanism for every analysis in the project: the curtain lines (k in cycles/mm), the DEM's
// azimuthal particle counts (k in cycles/rad), the rings around real craters (cycles/km).
//
// Power P_n = |F_n|^2 of the real DFT (FFTW r2c, unnormalised), n = 0 .. N/2. FFTW plans are made
// once per size and kept; planning is guarded by a mutex (FFTW's planner is not thread-safe),
// executing a plan is not (new-array execute on thread-local buffers).
#pragma once

#include <span>
#include <string>
#include <vector>

namespace ejecta {

enum class Taper { None, Hann };

struct SpectrumOptions {
  Taper taper = Taper::None;  // the paper uses none
  bool detrend = false;       // remove the least-squares straight line first; the paper does not
};

// Indices n, inclusive at both ends.
struct Band {
  int lo = 0;
  int hi = 0;
  int count() const { return hi >= lo ? hi - lo + 1 : 0; }
};

// P_n for n = 0 .. N/2 of the samples (N >= 2).
std::vector<double> power_spectrum(std::span<const double> samples, const SpectrumOptions& options = {});

// Power spectra of one window, averaged index by index; k_n = n / mean(period).
class SpectrumAverager {
 public:
  // `period` is L = N ds, in the unit whose inverse k is reported in (mm for k in mm^-1).
  void add(std::span<const double> power, double period);
  int count() const { return count_; }
  bool empty() const { return count_ == 0; }
  std::vector<double> mean_power() const;
  double mean_period() const { return count_ ? period_sum_ / count_ : 0.0; }
  void clear();

 private:
  std::vector<double> sum_;
  double period_sum_ = 0.0;
  int count_ = 0;
};

// A window's spectrum after noise subtraction, with what the fit needs.
struct NoiseSubtracted {
  std::vector<double> k;          // k_n = n / period, n = 0 .. N/2
  std::vector<double> power;      // averaged P_n minus `noise_level` (may be <= 0)
  double noise_level = 0.0;       // mean of the averaged P_n over the noise band
  double noise_sigma = 0.0;       // standard deviation of the averaged P_n over the noise band
  double period = 0.0;
};

// Subtracts the mean over `noise_band` from every P_n. A band reaching past N/2 is clipped; an
// empty band subtracts nothing.
NoiseSubtracted subtract_noise(std::span<const double> mean_power, double period, Band noise_band);

// docs/method.md section 5: the fit band is significant when the sum of its noise-subtracted P_n
// reaches 5 sigma_noise sqrt(n_fit). With sigma_noise = 0 (no noise band) any positive sum passes.
bool fit_band_significant(const NoiseSubtracted& spectrum, Band fit_band, double n_sigma = 5.0);

// The fit band's k and P, clipped to the spectrum's length.
struct BandData {
  std::vector<double> k;
  std::vector<double> power;
};
BandData band_data(std::span<const double> k, std::span<const double> power, Band band);

}  // namespace ejecta
