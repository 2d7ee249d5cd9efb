// `ejecta particles SNAPSHOT... --out DIR`: the particle-based theta_c of docs/method.md section 12
// on LIGGGHTS `dump custom` files or the project's own snapshots (docs/results.md).
#include <cstdint>
#include <cstdio>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "command.hpp"
#include "ejecta/analysis/particles.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/report/report.hpp"

namespace {

struct Opts {
  std::vector<std::string> snapshots;
  std::string out;
  std::string axis_mm, band_mm, fit_band;
  double bed_height_mm = 0.0, dt_s = 0.0, crater_mm = 0.0;
  int bins = 512;
  int bed_type = 1;
  double projectile_radius_mm = 13.0;
  bool subtract_poisson = false, box_correction = false;
  bool no_significance_gate = false;
  int poisson_trials = 0;
  std::uint64_t poisson_seed = 1;
  bool report = false;
  bool crater_from_bed = false;
  CLI::Option *bed_height = nullptr, *dt = nullptr, *crater = nullptr;
};

// "A,B" -> two numbers; InputError naming the option otherwise.
std::pair<double, double> parse_pair(const std::string& text, const std::string& option) {
  const auto comma = text.find(',');
  try {
    if (comma == std::string::npos) throw std::invalid_argument("no comma");
    std::size_t used_a = 0, used_b = 0;
    const std::string a = text.substr(0, comma), b = text.substr(comma + 1);
    const double x = std::stod(a, &used_a), y = std::stod(b, &used_b);
    if (used_a != a.size() || used_b != b.size()) throw std::invalid_argument("trailing text");
    return {x, y};
  } catch (const std::exception&) {
    throw ejecta::InputError(option + ": expected two numbers A,B, got '" + text + "'");
  }
}

std::string fmt(const std::optional<double>& v, const char* format) {
  if (!v) return "-";
  char buf[32];
  std::snprintf(buf, sizeof buf, format, *v);
  return buf;
}

int run(const Opts& o) {
  ejecta::ParticleAnalysisOptions options;
  if (!o.axis_mm.empty()) {
    const auto [x, y] = parse_pair(o.axis_mm, "--axis-mm");
    options.axis_mm = std::array<double, 2>{x, y};
  }
  if (!o.band_mm.empty()) {
    const auto [lo, hi] = parse_pair(o.band_mm, "--band-mm");
    options.band_lo_mm = lo;
    options.band_hi_mm = hi;
  }
  if (!o.fit_band.empty()) {
    const auto [lo, hi] = parse_pair(o.fit_band, "--fit-band");
    if (lo != static_cast<int>(lo) || hi != static_cast<int>(hi)) {
      throw ejecta::InputError("--fit-band: expected two integers LO,HI, got '" + o.fit_band + "'");
    }
    options.fit_band = {static_cast<int>(lo), static_cast<int>(hi)};
  }
  if (o.bed_height->count()) options.bed_height_mm = o.bed_height_mm;
  if (o.dt->count()) options.dt_s = o.dt_s;
  if (o.crater->count()) options.crater_diameter_mm = o.crater_mm;
  options.crater_from_bed = o.crater_from_bed;
  options.bins = o.bins;
  options.bed_type = o.bed_type;
  options.projectile_radius_mm = o.projectile_radius_mm;
  options.subtract_poisson_floor = o.subtract_poisson;
  options.box_size_correction = o.box_correction;
  options.significance_gate = !o.no_significance_gate;
  if (o.poisson_trials < 0) {
    throw ejecta::InputError("--poisson-trials: expected a count >= 0, got " +
                             std::to_string(o.poisson_trials));
  }
  options.poisson_null_trials = o.poisson_trials;
  options.poisson_null_seed = o.poisson_seed;
  ejecta::validate(options, "ejecta particles");

  // Everything is read and analysed before anything is written: a bad file leaves no output.
  std::vector<ejecta::Snapshot> snapshots;
  ejecta::Provenance provenance;
  for (const auto& path : o.snapshots) {
    auto read = ejecta::read_dump(path);
    for (auto& s : read) snapshots.push_back(std::move(s));
    provenance.inputs.push_back(ejecta::hash_input_file(path, "snapshot"));
  }
  const ejecta::CurtainSeries series = ejecta::analyse_series(snapshots, options);
  ejecta::write_curtain(series, o.out, provenance);

  std::printf("%8s %9s %9s %6s %8s %9s %9s %s\n", "step", "t_ms", "t/tau", "grains", "per_box",
              "theta_rad", "va/vr", "status");
  for (const auto& t : series.times) {
    std::printf("%8lld %9s %9s %6d %8.3f %9s %9s %s\n", static_cast<long long>(t.step),
                fmt(t.t_ms, "%.3f").c_str(), fmt(t.t_over_tau, "%.4f").c_str(), t.particles,
                t.grains_per_box, fmt(t.theta_rad, "%.4f").c_str(),
                fmt(t.va_over_vr, "%.4f").c_str(), t.status.c_str());
  }
  if (o.poisson_trials > 0) {
    std::printf("\ncounting noise alone: %d Poisson curtains of each band count, seed %llu, no "
                "gate\n%8s %6s %7s %24s %8s %9s\n",
                o.poisson_trials, static_cast<unsigned long long>(o.poisson_seed), "step",
                "grains", "fitted", "theta_rad 5% / 50% / 95%", "sig_p95", "p(sig)");
    for (const auto& t : series.times) {
      const ejecta::PoissonNull& p = *t.poisson_null;
      const std::string thetas = fmt(p.theta_p05_rad, "%.4f") + " / " +
                                 fmt(p.theta_median_rad, "%.4f") + " / " +
                                 fmt(p.theta_p95_rad, "%.4f");
      std::printf("%8lld %6d %7d %24s %8s %9s\n", static_cast<long long>(t.step), p.particles,
                  p.fitted, thetas.c_str(), fmt(p.significance_p95, "%.2f").c_str(),
                  fmt(p.significance_p_value, "%.4f").c_str());
    }
  }
  if (series.crater && series.crater->status == "ok") {
    std::printf("crater: D_c %.1f mm rim to rim, %.1f mm deep, rim %.1f mm high (%s)\n",
                *series.crater->diameter_mm, *series.crater->depth_mm,
                *series.crater->rim_height_mm, series.crater->source.c_str());
  }
  std::printf("%s; D_c: %s\nwrote %s/curtain.json and curtain.csv\n", series.axis_note.c_str(),
              series.crater_note.c_str(), o.out.c_str());
  if (o.report) {
    const ejecta::ReportSummary s = ejecta::write_simulation_report(o.out);
    for (const std::string& n : s.notes) std::fprintf(stderr, "note: %s\n", n.c_str());
    std::printf("report: %s\n", s.html.string().c_str());
  }
  return ejecta::cli::kExitOk;
}

const bool registered = ejecta::cli::register_command(
    {"particles", "Particle-based theta_c of snapshots / LIGGGHTS dumps (docs/method.md 12)", 40,
     [](CLI::App& sub) {
       auto o = std::make_shared<Opts>();
       sub.footer(ejecta::cli::help_footer(
           "", {"ejecta particles tests/data/particles/two_steps.dump.gz --bed-height-mm 90 "
                "--dt-s 1e-5 --out results/two_steps",
                "ejecta particles results/small_impact/dump.*.txt --bed-height-mm 13.9 --out "
                "results/small_impact_particles   # after ejecta simulate (its --help); the bed "
                "top is its curtain.json bed_height_mm"}));
       sub.add_option("SNAPSHOT", o->snapshots,
                      "LIGGGHTS `dump custom` files (plain or .gz; several timesteps per file "
                      "allowed)")
           ->required();
       sub.add_option("--out", o->out, "output folder for curtain.json and curtain.csv")
           ->required();
       sub.add_option("--axis-mm", o->axis_mm,
                      "X,Y of the impact axis in mm (default: the box centre)");
       o->bed_height = sub.add_option(
           "--bed-height-mm", o->bed_height_mm,
           "z coordinate (mm) of the bed surface at the impact point (default: highest bed grain "
           "within the projectile radius of the axis in the step-0 snapshot, which must then be "
           "among the inputs)");
       o->dt = sub.add_option("--dt-s", o->dt_s, "the run's time step (s): t = step * dt");
       sub.add_option("--band-mm", o->band_mm,
                      "LO,HI of the band in mm above the box floor (default 83,120)");
       sub.add_option("--bins", o->bins, "azimuthal boxes (default 512)");
       sub.add_option("--fit-band", o->fit_band, "LO,HI harmonics fitted (default 10,80)");
       o->crater = sub.add_option("--crater-mm", o->crater_mm,
                                  "crater diameter D_c for t/tau (default 155, docs/method.md 12)");
       sub.add_flag("--crater-from-bed", o->crater_from_bed,
                    "without --crater-mm: measure D_c rim to rim from the latest snapshot's bed "
                    "surface (curtain.json \"crater\"); the default when none is found");
       sub.add_option("--bed-type", o->bed_type, "type of the bed's grains (default 1)");
       sub.add_option("--projectile-radius-mm", o->projectile_radius_mm,
                      "search radius for the bed height (default 13)");
       sub.add_flag("--subtract-poisson", o->subtract_poisson,
                    "fit P_n - N (the Poisson floor) instead of P_n");
       sub.add_flag("--box-correction", o->box_correction,
                    "divide P_n by sinc^2(pi n / bins), the boxes' smoothing");
       sub.add_flag("--no-significance-gate", o->no_significance_gate,
                    "the paper's reading: fit the Gaussian over the fit band even when its power "
                    "is not 5 standard errors above the Poisson floor; such a theta_c gets the "
                    "status below_poisson_floor, and curtain.json's gate_status says what the "
                    "gate says (ok or sparse)");
       sub.add_option("--poisson-trials", o->poisson_trials,
                      "also analyse this many Poisson curtains of each snapshot's band count "
                      "(uniform azimuths, no pattern) without the gate: curtain.json's "
                      "poisson_null says how often counting noise alone gives a theta_c, its "
                      "spread, and the snapshot's significance p-value (default 0: none)");
       sub.add_option("--poisson-seed", o->poisson_seed,
                      "seed of the Poisson curtains (default 1)");
       sub.add_flag("--report", o->report,
                    "also write DIR/report.html: Fig. 7, each snapshot's azimuthal distribution "
                    "and spectrum with the fit");
       return std::function<int()>([o] { return run(*o); });
     }});

}  // namespace
