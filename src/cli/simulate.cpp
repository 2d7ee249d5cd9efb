// `ejecta simulate SCENE.toml --out DIR` (docs/results.md): runs the embedded DEM (or the kinematic
// curtain), writes LIGGGHTS `dump custom` snapshots at the scene's times, analyses each as it is
// written (docs/method.md 12, the same code as `ejecta particles`) and writes DIR/curtain.json with
// the performance counters; --report adds DIR/report.html. While it runs
// DIR/checkpoint.state(.json) holds a checkpoint: the same command after a stop resumes from it
// (curtain.json "resumed"). `ejecta simulate SCENE.toml --export-liggghts DIR` writes the
// equivalent LIGGGHTS 3.8 deck (include/ejecta/dem/liggghts_deck.hpp) to DIR and exits without
// simulating.
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <memory>

#include <nlohmann/json.hpp>

#include "command.hpp"
#include "ejecta/analysis/analysis.hpp"
#include "ejecta/analysis/particles.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/core/json_values.hpp"
#include "ejecta/dem/liggghts_deck.hpp"
#include "ejecta/dem/scene.hpp"
#include "ejecta/report/report.hpp"

namespace {

struct Opts {
  std::string scene;
  std::string out;
  std::string export_liggghts;
  int threads = 0;
  bool report = false;
  bool no_checkpoint = false;
  bool crater_from_bed = false;
  double checkpoint_every_s = 300.0;
  double progress_every_s = 60.0;  // between progress lines when stderr is not a terminal
};

nlohmann::json num(double v) {
  return ejecta::finite_or_null(v);
}

// The prepared bed by depth quarter: its vertical stress next to rho phi g depth (a poured bed's,
// dem_bed_test), so a run shows the stress state its impact starts in.
nlohmann::json bed_stress_json(const ejecta::dem::StressProfile& p) {
  if (p.bins.empty()) return nullptr;
  nlohmann::json quarters = nlohmann::json::array();
  for (const ejecta::dem::StressBin& b : p.bins)
    quarters.push_back({{"depth_m", num(b.depth)},
                        {"grains", b.grains},
                        {"coordination", num(b.coordination)},
                        {"sigma_zz_pa", num(b.sigma_zz)},
                        {"hydrostatic_pa", num(b.hydrostatic)},
                        {"sigma_over_hydrostatic",
                         b.hydrostatic > 0.0 ? num(b.sigma_zz / b.hydrostatic) : nullptr}});
  return {{"surface_z_m", num(p.surface)},
          {"bulk_packing", num(p.bulk_packing)},
          {"coordination", num(p.coordination)},
          {"layers", quarters}};
}

nlohmann::json time_step_json(const ejecta::dem::TimeStepReport& r) {
  return {{"dt_s", num(r.dt)},
          {"limited_by", r.limited_by},
          {"contact_time_s", num(r.contact_time)},
          {"hertz_elastic_time_s", num(r.hertz_elastic_time)},
          {"rayleigh_time_s", num(r.rayleigh_time)},
          {"steps_per_contact", num(r.steps_per_contact)},
          {"max_step_over_radius", num(r.max_step_over_radius)},
          {"bar_wave_speed_m_s", num(r.bar_wave_speed)},
          {"max_overlap_estimate_over_r", num(r.max_overlap_estimate)},
          {"skin_m", num(r.skin)},
          {"max_speed_m_s", num(r.max_speed)},
          {"release_speed_m_s", num(r.release_speed)},
          {"initial_overlap_over_r", num(r.initial_overlap)},
          {"adaptive", r.adaptive},
          {"rest_dt_s", r.adaptive ? num(r.rest_dt) : nlohmann::json(nullptr)}};
}

// The adaptive step's history, thinned to at most ~200 entries: [t_ms, dt_s, speed_m_s].
nlohmann::json dt_history_json(const std::vector<ejecta::dem::StepChange>& h, double t0) {
  nlohmann::json out = nlohmann::json::array();
  const std::size_t every = std::max<std::size_t>(1, h.size() / 200);
  for (std::size_t k = 0; k < h.size(); k += every)
    out.push_back({num((h[k].time - t0) * 1e3), num(h[k].dt), num(h[k].speed)});
  if (!h.empty() && (h.size() - 1) % every != 0)
    out.push_back({num((h.back().time - t0) * 1e3), num(h.back().dt), num(h.back().speed)});
  return out;
}

int export_deck(const Opts& o) {
  const ejecta::dem::Scene scene = ejecta::dem::load_scene(o.scene);
  std::vector<std::string> notes;
  const auto file = ejecta::dem::write_liggghts_deck(scene, o.export_liggghts, {}, &notes);
  for (const std::string& n : notes) std::fprintf(stderr, "note: %s\n", n.c_str());
  std::fprintf(stderr, "ejecta simulate: wrote %s (run it there: mpirun -np N liggghts -in %s)\n",
               file.string().c_str(), file.filename().string().c_str());
  return ejecta::cli::kExitOk;
}

int run(const Opts& o) {
  using namespace ejecta::dem;
  if (!o.export_liggghts.empty()) return export_deck(o);
  if (o.out.empty())
    throw ejecta::InputError("ejecta simulate: --out DIR is required (or --export-liggghts DIR)");
  Scene scene = load_scene(o.scene);
  if (o.threads > 0) scene.system.threads = o.threads;
  // What the run reads, hashed before it starts: the scene and the bed it loads (a missing bed
  // file is the run's to report).
  ejecta::Provenance provenance;
  provenance.inputs.push_back(ejecta::hash_input_file(o.scene, "scene"));
  std::error_code bed_ec;
  if (scene.bed.method == "file" && std::filesystem::is_regular_file(scene.bed.file, bed_ec))
    provenance.inputs.push_back(ejecta::hash_input_file(scene.bed.file, "bed"));
  const std::filesystem::path out(o.out);
  const bool tty = isatty(fileno(stderr));
  RunOptions ro;
  ro.out_dir = out;
  // A stopped run resumes when the same command is given again (scene.hpp, RunOptions).
  if (!o.no_checkpoint) ro.checkpoint = out / "checkpoint.state";
  ro.checkpoint_every_s = o.checkpoint_every_s;
  // The paper's particle-based analysis (docs/method.md 12) of each snapshot as it is written: the
  // same reader, spectrum and fit as `ejecta particles`, about the scene's own axis and bed top,
  // kept as the same CurtainSeries so curtain.json's entries and curtain.csv are written by the
  // same code as theirs.
  const ejecta::ParticleAnalysisOptions particle_options;
  const double tau_ms = ejecta::crater_time_ms(
      particle_options.crater_diameter_mm.value_or(ejecta::kSimulationCraterMm), particle_options.gravity_m_s2);
  ejecta::CurtainSeries series;
  series.options = particle_options;
  std::filesystem::path last_snapshot;
  ejecta::ImpactAxis last_axis;
  ro.on_snapshot = [&](const SnapshotInfo& info, const System& /*s*/) {
    ejecta::ParticleAnalysis a;
    a.status = "not_analysed";
    a.particles = static_cast<int>(info.band_particles);
    if (!info.file.empty()) {
      last_snapshot = info.file;
      last_axis = {info.axis_x, info.axis_y, info.bed_top_z};
      const auto snapshots = ejecta::read_dump(info.file);
      a = ejecta::analyse_particles(snapshots.front(), last_axis, particle_options);
    }
    // The run's own clock (a dump holds steps, and an adaptive step has no single dt).
    a.source = info.file.filename().string();
    a.step = info.step;
    a.t_ms = info.t_s * 1e3;
    a.t_over_tau = tau_ms > 0 ? std::optional<double>(info.t_s * 1e3 / tau_ms) : std::nullopt;
    series.times.push_back(std::move(a));
  };
  // Progress on stderr: rewritten in place on a terminal, a line every --progress-every seconds
  // (default a minute) into a log. The ETA is from the pace of simulated time since this run
  // first reported the phase, so a resumed run or a phase run in checkpoint slices gets its own.
  {
    struct Pace {
      std::string phase;
      double t0 = 0.0;
      std::chrono::steady_clock::time_point wall0, last_line;
    };
    auto pace = std::make_shared<Pace>();
    const auto every = std::chrono::duration<double>(o.progress_every_s);
    if (!tty) ro.progress_every_s = std::min(ro.progress_every_s, o.progress_every_s);
    ro.on_progress = [pace, tty, every](const Progress& p) {
      const auto now = std::chrono::steady_clock::now();
      if (pace->phase != p.phase) {
        *pace = {p.phase, p.t, now, now};
        if (!tty && every.count() > 0.0) return;  // a log's first line after `every` of the phase
      }
      if (!tty && now - pace->last_line < every) return;
      pace->last_line = now;
      const double wall = std::chrono::duration<double>(now - pace->wall0).count();
      const double done = p.t - pace->t0;
      char eta[32] = "?";
      if (done > 0.0 && wall > 0.0) {
        const double left = std::max(0.0, p.end - p.t) * wall / done;
        if (left < 120.0)
          std::snprintf(eta, sizeof eta, "%.0f s", left);
        else
          std::snprintf(eta, sizeof eta, "%.0f min", left / 60.0);
      }
      std::fprintf(stderr,
                   "%s%s: step %ld, %.4f / %.4f s simulated, %.3g particle-steps/s, ETA %s%s%s",
                   tty ? "\r" : "", p.phase.c_str(), p.steps, p.t, p.end, p.particle_steps_per_s,
                   p.until_at_rest ? "at most " : "", eta, tty ? "   " : "\n");
      std::fflush(stderr);
    };
  }
  const SceneResult res = run_scene(scene, ro);
  if (tty) std::fprintf(stderr, "\n");
  for (const std::string& w : res.warnings) std::cerr << "ejecta simulate: warning: " << w << "\n";
  if (res.status == "refused")
    throw ejecta::InputError(o.scene + ": " + res.message);

  const PhaseReport* impact = nullptr;
  nlohmann::json phases = nlohmann::json::array();
  double wall = 0.0;
  for (const PhaseReport& p : res.phases) {
    if (p.name == "impact") impact = &p;
    wall += p.wall_s;
    phases.push_back({{"name", p.name},
                      {"steps", p.steps},
                      {"particles", p.particles},
                      {"wall_s", num(p.wall_s)},
                      {"simulated_s", num(p.simulated_s)},
                      {"particle_steps_per_s", num(p.particle_steps_per_s)},
                      {"time_step", time_step_json(p.time_step)}});
  }
  // The crater in the bed surface of the last snapshot (particles.hpp measure_crater), reported
  // always for a bed scene; with --crater-from-bed its D_c also sets t/tau.
  nlohmann::json crater = nullptr;
  double crater_mm = particle_options.crater_diameter_mm.value_or(ejecta::kSimulationCraterMm);
  std::string crater_note =
      "default: docs/method.md 12, the paper's simulated crater D_c ~ 15.5 cm";
  if (!scene.kinematic.enabled && !last_snapshot.empty()) {
    const auto snaps = ejecta::read_dump(last_snapshot);
    const ejecta::CraterMeasurement c = ejecta::measure_crater(snaps.front(), last_axis);
    crater = ejecta::crater_to_json(c);
    series.crater = c;
    if (o.crater_from_bed && c.status == "ok") {
      crater_mm = *c.diameter_mm;
      series.options.crater_diameter_mm = crater_mm;
      crater_note = "measured from the bed surface of " + last_snapshot.filename().string();
      const double tau = ejecta::crater_time_ms(crater_mm, particle_options.gravity_m_s2);
      for (ejecta::ParticleAnalysis& a : series.times)
        if (a.t_ms && tau > 0) a.t_over_tau = *a.t_ms / tau;
    } else if (o.crater_from_bed) {
      crater_note = "not measured (" + c.status + ": " + c.message + "); " + crater_note;
    }
  }
  nlohmann::json times = nlohmann::json::array();
  for (const ejecta::ParticleAnalysis& a : series.times) {
    nlohmann::json e = ejecta::particle_analysis_to_json(a);
    e["snapshot"] = a.source;  // the dump's file name in DIR
    times.push_back(std::move(e));
  }
  const Diagnostics& d = res.diagnostics;
  nlohmann::json j = {
      {"crater", crater},
      {"crater_diameter_mm", num(crater_mm)},
      {"crater_diameter_note", crater_note},
      {"scene", scene.name},
      {"status", res.status},
      {"message", res.message},
      {"resumed", res.resumed},
      {"times", times},
      {"particle_steps_per_s", num(impact ? impact->particle_steps_per_s : 0.0)},
      {"steps", impact ? impact->steps : 0},
      {"particles", res.particles},
      {"wall_s", num(wall)},
      // An adaptive step has no single dt (t = step * dt_s would be wrong): null, see dt_stats.
      {"dt_s", impact && impact->time_step.adaptive ? nlohmann::json(nullptr)
                                                    : num(impact ? impact->time_step.dt : 0.0)},
      {"dt_stats",
       {{"adaptive", impact && impact->time_step.adaptive},
        {"first_s", num(impact ? impact->time_step.dt : 0.0)},
        {"min_s", num(d.dt_min)},
        {"median_s", num(d.dt_median)},
        {"max_s", num(d.dt_max)},
        {"updates", d.dt_updates},
        {"over_bound", d.over_bound},
        {"worst_over_bound", num(d.worst_over_bound)},
        {"history_t_ms_dt_s_speed", dt_history_json(res.dt_history, 0.0)}}},
      {"model", model_name(scene.system.model)},
      {"phases", phases},
      {"settled_packing", num(res.settled_packing)},
      {"bed_stress", bed_stress_json(res.bed_profile)},
      {"bed_top_z_m", num(res.bed_top_z)},
      {"axis_m", {num(scene.projectile.impact_x), num(scene.projectile.impact_y)}},
      {"diagnostics",
       {{"rebuilds", d.rebuilds},
        {"reorders", d.reorders},
        {"overlap_events", d.overlap_events},
        {"worst_overlap_over_r", num(d.worst_overlap)},
        {"supersonic_events", d.supersonic_events},
        {"fastest_approach_m_s", num(d.fastest_approach)},
        {"fast_moves", d.fast_moves},
        {"nonfinite", d.nonfinite}}},
      {"warnings", res.warnings}};
  // One writer for curtain.json and curtain.csv, `ejecta particles`'s: its fields are the particle
  // analysis's options and axis (the same for every snapshot), the run's are `j` on top.
  series.axis = last_snapshot.empty() ? ejecta::ImpactAxis{scene.projectile.impact_x,
                                                           scene.projectile.impact_y, res.bed_top_z}
                                      : last_axis;
  series.axis_note = "the scene's impact point and the prepared bed's top";
  series.crater_note = crater_note;
  ejecta::write_curtain(series, out, provenance, j);
  std::fprintf(stderr,
               "ejecta simulate: %s: %ld particles, %ld impact steps (dt %.3g s), %.3g "
               "particle-steps/s, %.1f s wall, %zu snapshots, status %s\n",
               scene.name.c_str(), res.particles, impact ? impact->steps : 0L,
               impact ? impact->time_step.dt : 0.0, impact ? impact->particle_steps_per_s : 0.0,
               wall, res.snapshots.size(), res.status.c_str());
  if (o.report) {
    const ejecta::ReportSummary r = ejecta::write_simulation_report(out);
    for (const std::string& n : r.notes) std::cerr << "ejecta simulate: note: " << n << "\n";
    std::cout << "report: " << r.html.string() << "\n";
  }
  return res.status == "ok" ? ejecta::cli::kExitOk : 1;
}

const bool registered = ejecta::cli::register_command(
    {"simulate", "Run the embedded DEM on a scene (snapshots + curtain.json)", 40,
     [](CLI::App& sub) {
       auto opts = std::make_shared<Opts>();
       sub.footer(ejecta::cli::help_footer(
           "Exit status: 0 when the run finished, 1 when it stopped on non-finite values, 2 for "
           "bad input.",
           {"ejecta simulate scenes/dem/small_impact.toml --out results/small_impact --report",
            "ejecta simulate scenes/paper_scaled_dem.toml --export-liggghts "
            "results/paper_scaled_deck"}));
       sub.add_option("SCENE", opts->scene, "scene TOML (scenes/*.toml)")->required();
       sub.add_option("--out", opts->out, "output directory (required unless --export-liggghts)");
       sub.add_option("--export-liggghts", opts->export_liggghts,
                      "write the equivalent LIGGGHTS 3.8 deck (in.ejecta) to DIR and exit");
       sub.add_option("--threads", opts->threads, "OpenMP threads (default: the scene's / all)");
       sub.add_flag("--report", opts->report,
                    "also write DIR/report.html (Fig. 7, per-snapshot distribution and spectrum, "
                    "run tables)");
       sub.add_option("--checkpoint-every", opts->checkpoint_every_s,
                      "seconds of wall time between checkpoints (DIR/checkpoint.state; a stopped "
                      "run resumes when run again)")
           ->check(CLI::PositiveNumber);
       sub.add_flag("--no-checkpoint", opts->no_checkpoint, "write no checkpoint");
       sub.add_option("--progress-every", opts->progress_every_s,
                      "seconds between progress lines when stderr is not a terminal (default 60; "
                      "on a terminal the line is rewritten in place)")
           ->check(CLI::NonNegativeNumber);
       sub.add_flag("--crater-from-bed", opts->crater_from_bed,
                    "t/tau from D_c measured rim to rim on the last snapshot's bed surface "
                    "(curtain.json \"crater\", reported either way) instead of the paper's 155 mm");
       return std::function<int()>([opts] { return run(*opts); });
     }});

}  // namespace
