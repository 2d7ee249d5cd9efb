// Stage — particles: particle snapshots (LIGGGHTS `dump custom`, the embedded DEM) and the
// paper's particle-based theta_c (docs/method.md section 12).
//
// Reading. `read_dump` reads a LIGGGHTS/LAMMPS `dump custom` text file, plain or gzip (detected
// from the content, not the name). Columns come in the order the `ITEM: ATOMS` line names them;
// x y z vx vy vz are required (unscaled, SI units: m, m/s), id, type and radius are optional
// (defaults: 1..N, DumpReadOptions::default_type, DumpReadOptions::default_radius_m), any other
// column is read past. Trailing spaces, CRLF line ends, "-0.000", shrink-wrapped bounds ("mm")
// and triclinic bounds lines (a third number, the tilt, ignored: the bounding box is kept) are
// accepted; `ITEM: UNITS` and `ITEM: TIME` blocks are skipped. A file holding several timesteps
// yields one Snapshot per timestep, in file order. Malformed input (a file cut short, a line with
// the wrong number of values, a value that is not a finite number, a missing header) throws
// InputError naming the file and the 1-based line: "dump.gz:12: ...".
//
// Analysis (docs/method.md 12; *(ours)* marks a convention the paper leaves open). For one
// snapshot:
//   - band: every particle, all types, with 83 mm <= z - z_f < 120 mm, z_f the box floor (the
//     snapshot's lower z bound). Edges are decided to 1 nm, far below a dump's printed precision,
//     so a grain printed exactly on an edge falls where docs/method.md 12 says despite binary
//     rounding;
//   - axis: the vertical line through (x_i, y_i); c = (x_i, y_i, z_0), z_0 the bed surface;
//   - phi = atan2(y - y_i, x - x_i), counted in `bins` equal boxes over [-pi, pi) (phi = pi, the
//     same direction as -pi, goes to box 0);
//   - P_n = power_spectrum(counts) (spectrum.hpp, unnormalised: uniform random particles give
//     P_n ~ N, the Poisson floor), k_n = n / (2 pi) rad^-1, P(k) = A exp(-B k^2) fitted over
//     n = 10..80 by fit_gaussian (fit.hpp), theta_c = sqrt(B) rad, sigma = sigma_B / (2 theta_c);
//     by default the power is used as it is (the paper's value);
//   - status "sparse" (no theta_c) when the band holds fewer particles than boxes, or the fit
//     band's mean power does not exceed the Poisson floor N by `significance_sigma` standard
//     errors: under pure Poisson noise each P_n (0 < n < bins/2) is exponential with mean and
//     standard deviation N, so the mean of n_fit of them has standard error N / sqrt(n_fit);
//     "unresolved" when theta_c < 2 boxes or > 2 pi *(ours, as docs/method.md 8)*; "no_fit" when
//     the fit fails (the order of the one ladder, window_status.hpp); without the significance
//     gate an otherwise ok theta_c is "below_poisson_floor";
//   - v_r = v . (p - c) / |p - c| (spherical, away from c), v_a = v . phi_hat with
//     phi_hat = (-sin phi, cos phi, 0); va_over_vr = mean |v_a| / mean v_r, its error the two
//     standard errors of the means propagated as if independent *(ours)*; null unless mean v_r > 0.
// Whittle (options.fit.method = FitMethod::Whittle; off by default): the raw P_n is fitted with
// S_n = N + A exp(-B k_n^2), N the Poisson floor, by the Whittle likelihood (fit.hpp), and
// "sparse"'s significance test becomes the likelihood ratio against S = N: significance =
// sqrt(LR) in standard deviations against significance_sigma. A window's nu_n (fit.hpp,
// pattern_averages): its snapshots hold largely the same grains, so the pattern is one
// realization (nu 1), and the noise's effective number of snapshots F_N is Kish's
// (effective_averages) from their spectra above the fit band (n = fit_band.hi + 1 .. bins/2 - 1)
// about the nu = 1 fit; reported as "averages" (the fit band's mean nu_n) and "noise_averages"
// (F_N). One snapshot: nu = 1.
// box_size_correction divides both P_n and N by sinc^2; subtract_poisson_floor is refused with it.
// z_0 default: the highest centre of a bed grain (type `bed_type`) within `projectile_radius_mm`
// of the axis (horizontal distance) in the step-0 snapshot.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "ejecta/stages/fit.hpp"
#include "ejecta/stages/provenance.hpp"
#include "ejecta/stages/spectrum.hpp"

namespace ejecta {

// One instant of a particle system, structure of arrays, SI units (m, m/s).
struct Snapshot {
  std::int64_t step = 0;           // the dump's timestep (integration steps since the start)
  std::optional<double> time_s;    // physical time when the producer knows it (DEM); dumps: none
  std::array<double, 3> box_lo{};  // box bounds (m); box_lo[2] is the floor z_f
  std::array<double, 3> box_hi{};
  std::vector<std::int64_t> id;
  std::vector<int> type;
  std::vector<double> x, y, z;     // centres (m)
  std::vector<double> vx, vy, vz;  // velocities (m/s)
  std::vector<double> radius;      // (m)
  std::string source;              // where it came from, for messages and reports

  std::size_t size() const { return x.size(); }
  // Appends one particle (all arrays grow together).
  void add(std::int64_t id_, int type_, double x_, double y_, double z_, double vx_, double vy_,
           double vz_, double radius_);
};

struct DumpReadOptions {
  double default_radius_m = 0.0;  // radius when the dump has no `radius` column (unknown: 0)
  int default_type = 1;           // type when the dump has no `type` column (bed grains)
};

// Every timestep in a `dump custom` file, plain or gzip. Throws InputError naming file and line.
std::vector<Snapshot> read_dump(const std::filesystem::path& path,
                                const DumpReadOptions& options = {});

// Same, from text already in memory; `origin` names it in messages.
std::vector<Snapshot> parse_dump(std::string_view text, const std::string& origin,
                                 const DumpReadOptions& options = {});

// The vertical axis through the impact point and the bed surface there (m).
struct ImpactAxis {
  double x = 0.0, y = 0.0;  // (x_i, y_i)
  double z0 = 0.0;          // bed-surface height at the impact point (a z coordinate, m)
};

// docs/method.md 12: the crater of the paper's simulation, D_c ~ 15.5 cm (the default D_c).
inline constexpr double kSimulationCraterMm = 155.0;

struct ParticleAnalysisOptions {
  // The axis through (x_i, y_i) in mm; default: the box centre of the reference snapshot.
  std::optional<std::array<double, 2>> axis_mm;
  // z_0 as a z coordinate in mm (the dump's frame; = height above the floor when z_f = 0);
  // default: from the step-0 snapshot (see the header comment).
  std::optional<double> bed_height_mm;
  double band_lo_mm = 83.0;            // docs/method.md 12: 8.3 cm above the box floor, inclusive
  double band_hi_mm = 120.0;           // 12 cm, exclusive
  int bins = 512;                      // azimuthal boxes over [-pi, pi)
  Band fit_band{10, 80};               // n of k_n = n / 2 pi: k 1.5 .. 12.8 rad^-1 (the paper's)
  int bed_type = 1;                    // the bed's grains (LIGGGHTS dumps: 1 bed, 2 projectile)
  double projectile_radius_mm = 13.0;  // the paper's 1.3 cm: the z_0 search radius
  double significance_sigma = 5.0;     // standard errors above the Poisson floor for "ok"
  // The significance gate (window_status.hpp). true: a fit band not significance_sigma above the
  // Poisson floor is "sparse", unfitted. false, the paper's reading: the Gaussian is fitted over
  // the fit band anyway, and a theta_c that would otherwise be "ok" is reported with the status
  // "below_poisson_floor"; gate_status says what the gate says.
  bool significance_gate = true;
  // Options *(ours)*, off by default as in the paper:
  bool subtract_poisson_floor = false;  // fit P_n - N instead of P_n
  bool box_size_correction = false;     // divide P_n by sinc^2(pi n / bins), the boxes' smoothing
  // Time: t = step * dt_s when given, else the snapshot's own time_s (DEM), else unknown (null).
  std::optional<double> dt_s;
  // D_c for tau = sqrt(D_c / g); nullopt: kSimulationCraterMm, docs/method.md 12's ~15.5 cm.
  std::optional<double> crater_diameter_mm;
  // Without a given D_c: measure it from the bed surface of the latest snapshot (measure_crater)
  // and use that when its status is "ok"; else kSimulationCraterMm (curtain.json says which).
  bool crater_from_bed = false;
  double gravity_m_s2 = 9.81;
  // The spectrum is always power_spectrum's default (no taper, no detrend): a taper would change
  // the Poisson floor and the counts are periodic in phi, so there is nothing to detrend.
  GaussianFitOptions fit;
  // What counting noise alone gives (poisson_null_spread): with trials > 0, analyse_series
  // sets every snapshot's poisson_null from that many Poisson curtains of its band count.
  int poisson_null_trials = 0;
  std::uint64_t poisson_null_seed = 1;
};

// Throws InputError ("<what>: ...") when an option is out of range (bins < 4, an empty band, a
// fit band beyond bins / 2, a non-positive dt or crater diameter, a non-finite axis ...).
void validate(const ParticleAnalysisOptions& options, const std::string& what = "particles");

// Grain i's centre height above the snapshot's box floor (mm), and whether such a height lies in
// the analysis' band: the one band test of the particle analysis and of everything that draws
// or places its band (particle_render).
double height_above_floor_mm(const Snapshot& snapshot, std::size_t i);
bool in_band(double height_mm, const ParticleAnalysisOptions& options);

// The highest bed-grain centre within the projectile radius of (x_i, y_i); nullopt when none.
std::optional<double> bed_surface_z(const Snapshot& snapshot, double x_i, double y_i,
                                    const ParticleAnalysisOptions& options);

// Resolves the axis for a series of snapshots: (x_i, y_i) from the options or the reference
// snapshot's box centre; z_0 from the options or bed_surface_z of the step-0 snapshot (the one
// with the smallest step, when that step is 0). Throws InputError when z_0 is needed but no
// step-0 snapshot is given (then --bed-height-mm must be), or the step-0 snapshot has no bed grain
// near the axis. `how` (optional) receives a sentence saying where each value came from.
ImpactAxis resolve_axis(std::span<const Snapshot> snapshots, const ParticleAnalysisOptions& options,
                        std::string* how = nullptr);

// The crater in the bed surface of one snapshot (D_c measured from the bed surface at
// the end of a run long enough for the crater to form). The surface: grains slower than
// rest_speed (ejecta in flight are not surface), binned in rings about the axis and in azimuthal
// sectors; a ring's surface height is the median over its sectors of each sector's highest centre
// (the median keeps a lone grain on top, or a sector still flowing, from making a rim), relative
// to z_0 like the axis' own bed height (centres, not tops). The rim is the highest ring inside the
// nearest side wall less two rings (the walls hold the bed up), refined by a parabola through it
// and its two neighbours; D_c = 2 rho_rim, rim to rim. "ok" needs a rim at least min_relief above
// z_0 and, inside it, a floor at least min_relief below: a flat or merely roughened bed is
// "no_crater", a snapshot without resting grains "no_bed".
struct CraterOptions {
  double ring_mm = 0.0;        // ring width; 0 = four median grain radii (two diameters)
  double rest_speed = 0.1;     // m/s
  int sectors = 16;            // a ring needs half of them holding a grain to have a surface
  double min_relief_mm = 0.0;  // 0 = one median grain radius
  int bed_type = 0;            // grains of this type only; 0 = every type (the projectile's too)
};

struct CraterMeasurement {
  std::string source;
  std::int64_t step = 0;
  std::string status = "no_bed";                               // "ok", "no_bed", "no_crater"
  std::string message;                                         // why, when not ok
  std::optional<double> diameter_mm, depth_mm, rim_height_mm;  // rim to rim; below / above z_0
  double ring_mm = 0.0;
  std::vector<double> ring_centre_mm, surface_mm;  // rings with a surface only, from the axis out
};

// Throws InputError for invalid options (ring or speed not positive and finite, sectors < 4).
CraterMeasurement measure_crater(const Snapshot& snapshot, const ImpactAxis& axis,
                                 const CraterOptions& options = {});

// The spread of the paper's reading over curtains without a pattern: `trials` curtains of the
// same band count, each grain at its own uniform azimuth (multinomial box counts), analysed like
// the snapshot but always without the significance gate. It answers whether a theta_c read
// below the Poisson floor could come from counting noise alone.
struct PoissonNull {
  int particles = 0;  // grains per curtain: the snapshot's band count
  int trials = 0;
  std::uint64_t seed = 1;
  int fitted = 0;  // trials whose fit gave a theta_c ("below_poisson_floor", or "ok" by chance)
  std::vector<std::pair<std::string, int>> statuses;  // how many trials ended in each status
  // Over the fitted trials (empty when none): 5th, 50th and 95th percentiles of theta_c (linear
  // interpolation between order statistics).
  std::optional<double> theta_p05_rad, theta_median_rad, theta_p95_rad;
  std::optional<double> significance_p95;  // over the trials that reached the fit band
  // The snapshot's significance against the null: (1 + #{trial >= observed}) / (1 + trials).
  std::optional<double> significance_p_value;
};

struct ParticleAnalysis {
  std::string source;
  std::int64_t step = 0;
  std::optional<double> t_ms, t_over_tau;
  ImpactAxis axis;
  double floor_z = 0.0;  // z_f (m)
  int particles = 0;     // in the band
  double grains_per_box = 0.0;
  // "ok", "sparse", "unresolved", "no_fit"; "below_poisson_floor" without the significance gate
  std::string status = "sparse";
  std::string message;  // why, when not ok
  // Without the significance gate: "ok" or "sparse", the gate's verdict on the fit band (nullopt
  // with the gate, or when the band held too few grains to reach it).
  std::optional<std::string> gate_status;
  std::optional<double> theta_rad, theta_err_rad;
  std::optional<double> A, B_rad2, B_err_rad2;
  std::string fit_status;  // to_string(FitStatus) when the fit ran, else empty
  // Significance of the fit band: mean raw P_n there, the floor N and (mean - N) / (N / sqrt(n)).
  double fit_band_mean_power = 0.0;
  double poisson_floor = 0.0;
  std::optional<double> significance;
  std::optional<double> averages;        // Whittle: the fit band's mean nu_n (header)
  std::optional<double> noise_averages;  // Whittle: the noise's effective snapshots F_N
  // Velocities (m/s) of the band's particles.
  std::optional<double> mean_va_abs, mean_va_abs_err, mean_va, mean_vr, mean_vr_err;
  std::optional<double> va_over_vr, va_over_vr_err;
  std::vector<int> counts;       // per box, box j covering [-pi + j w, -pi + (j + 1) w)
  std::vector<double> k, power;  // k_n (rad^-1) and the P_n that were fitted, n = 0 .. bins/2
  int snapshots = 1;             // analysed together (analyse_particle_window)
  std::optional<PoissonNull> poisson_null;  // with options.poisson_null_trials > 0
};

// The analysis of one snapshot about a given axis. Throws InputError for invalid options
// (validate).
ParticleAnalysis analyse_particles(const Snapshot& snapshot, const ImpactAxis& axis,
                                   const ParticleAnalysisOptions& options = {});

// poisson_null_spread: `observed`'s band count and significance against `trials` Poisson
// curtains (PoissonNull) analysed with `options` less the significance gate. Deterministic for
// a seed (mt19937_64). Throws InputError for trials < 1 or invalid options.
PoissonNull poisson_null_spread(const ParticleAnalysis& observed,
                                const ParticleAnalysisOptions& options, int trials,
                                std::uint64_t seed);

// A window of snapshots analysed together, like the image analysis' windows of several frames
// (docs/method.md 5: spectra averaged over the window, one fit): the snapshots' raw P_n are
// averaged index by index (the boxes are the same at every time, so n is the same k_n), the Poisson
// floor is the mean band count N, and the averaged power goes through the one snapshot's steps
// above (significance, options, fit, status). Conventions *(ours)*:
//   - time, step, source, box floor: the median snapshot's (an odd count is required; the image
//     analysis reports a window at its median frame time);
//   - particles: the mean band count (rounded), grains_per_box its exact mean over bins; counts:
//     the boxes' counts summed over the window; "sparse" when the mean count is below bins;
//   - significance: (mean fit-band power - N) / (N / sqrt(n_fit)), the one-snapshot standard error,
//     not / sqrt(n_fit F): the snapshots of a window, a few ms apart, hold largely the same grains,
//     so their spectra are not independent and the F-fold gain would overstate it (conservative);
//   - velocities: every band entry of every snapshot pooled (a grain counts once per snapshot it
//     is in), their errors computed as if the entries were independent (so they are understated);
//   - snapshots = F. One snapshot gives analyse_particles' result exactly.
// Throws InputError for an empty or even-sized window, snapshots not in increasing step, or
// invalid options.
ParticleAnalysis analyse_particle_window(std::span<const Snapshot> snapshots,
                                         const ImpactAxis& axis,
                                         const ParticleAnalysisOptions& options = {});

// A series: validates, resolves the axis once (resolve_axis), analyses every snapshot, returns
// them sorted by step (stable: equal steps keep their order).
struct CurtainSeries {
  ImpactAxis axis;
  std::string axis_note;  // where the axis and z_0 came from
  // With crater_from_bed: the latest snapshot's crater, and where the D_c used came from.
  std::optional<CraterMeasurement> crater;
  std::string crater_note;
  ParticleAnalysisOptions options;
  std::vector<ParticleAnalysis> times;
};
CurtainSeries analyse_series(std::span<const Snapshot> snapshots,
                             const ParticleAnalysisOptions& options = {});

// The measurement as curtain.json's "crater" (null for what is missing).
nlohmann::json crater_to_json(const CraterMeasurement& crater);

// curtain.json (docs/results.md's fields for `ejecta simulate` / `ejecta particles`, plus ours);
// null wherever a value is missing, never NaN or Infinity.
nlohmann::json curtain_to_json(const CurtainSeries& series);
// A PoissonNull as the "poisson_null" object of a curtain.json time entry.
nlohmann::json poisson_null_to_json(const PoissonNull& null);
// One analysis as an entry of curtain.json's "times" (curtain_to_json writes these), null for
// what is missing.
nlohmann::json particle_analysis_to_json(const ParticleAnalysis& analysis);
// One row per snapshot; empty fields for null.
std::string curtain_to_csv(const CurtainSeries& series);
// Writes DIR/curtain.json and DIR/curtain.csv atomically (creates DIR). `extra` keys are merged
// into the top level of the JSON (e.g. `ejecta simulate`'s performance counters); then "tool"
// (name, version) and "made_from" (provenance.hpp: the snapshots or the scene the run read).
// Returns the JSON written.
nlohmann::json write_curtain(const CurtainSeries& series, const std::filesystem::path& dir,
                             const Provenance& provenance,
                             const nlohmann::json& extra = nlohmann::json::object());

}  // namespace ejecta
