#include "ejecta/analysis/simulation.hpp"

#include <algorithm>
#include <cstdio>
#include <optional>
#include <system_error>
#include <utility>
#include <vector>

#include <sys/resource.h>

#include "ejecta/analysis/analysis.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/core/json_values.hpp"
#include "ejecta/dem/material.hpp"
#include "ejecta/stages/provenance.hpp"

namespace ejecta {
namespace {

namespace fs = std::filesystem;

nlohmann::json num(double v) {
  return finite_or_null(v);
}

// The prepared bed by depth quarter: its vertical stress next to rho phi g depth (a poured bed's,
// dem_bed_test), so a run shows the stress state its impact starts in.
nlohmann::json bed_stress_json(const dem::StressProfile& p) {
  if (p.bins.empty()) return nullptr;
  nlohmann::json quarters = nlohmann::json::array();
  for (const dem::StressBin& b : p.bins)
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

nlohmann::json time_step_json(const dem::TimeStepReport& r) {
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
nlohmann::json dt_history_json(const std::vector<dem::StepChange>& h) {
  nlohmann::json out = nlohmann::json::array();
  const std::size_t every = std::max<std::size_t>(1, h.size() / 200);
  for (std::size_t k = 0; k < h.size(); k += every)
    out.push_back({num(h[k].time * 1e3), num(h[k].dt), num(h[k].speed)});
  if (!h.empty() && (h.size() - 1) % every != 0)
    out.push_back({num(h.back().time * 1e3), num(h.back().dt), num(h.back().speed)});
  return out;
}

const dem::PhaseReport* impact_phase(const dem::SceneResult& run) {
  for (const dem::PhaseReport& p : run.phases)
    if (p.name == "impact") return &p;
  return nullptr;
}

double total_wall_s(const dem::SceneResult& run) {
  double wall = 0.0;
  for (const dem::PhaseReport& p : run.phases) wall += p.wall_s;
  return wall;
}

nlohmann::json phases_json(const dem::SceneResult& run) {
  nlohmann::json phases = nlohmann::json::array();
  for (const dem::PhaseReport& p : run.phases)
    phases.push_back({{"name", p.name},
                      {"steps", p.steps},
                      {"particles", p.particles},
                      {"wall_s", num(p.wall_s)},
                      {"simulated_s", num(p.simulated_s)},
                      {"particle_steps_per_s", num(p.particle_steps_per_s)},
                      {"time_step", time_step_json(p.time_step)}});
  return phases;
}

nlohmann::json dt_stats_json(const dem::SceneResult& run) {
  const dem::PhaseReport* impact = impact_phase(run);
  const dem::Diagnostics& d = run.diagnostics;
  return {{"adaptive", impact && impact->time_step.adaptive},
          {"first_s", num(impact ? impact->time_step.dt : 0.0)},
          {"min_s", num(d.dt_min)},
          {"median_s", num(d.dt_median)},
          {"max_s", num(d.dt_max)},
          {"updates", d.dt_updates},
          {"over_bound", d.over_bound},
          {"worst_over_bound", num(d.worst_over_bound)},
          {"history_t_ms_dt_s_speed", dt_history_json(run.dt_history)}};
}

nlohmann::json diagnostics_json(const dem::Diagnostics& d) {
  return {{"wall_s", num(d.wall_s)},
          {"rebuild_s", num(d.rebuild_s)},
          {"rebuilds", d.rebuilds},
          {"reorders", d.reorders},
          {"overlap_events", d.overlap_events},
          {"worst_overlap_over_r", num(d.worst_overlap)},
          {"supersonic_events", d.supersonic_events},
          {"fastest_approach_m_s", num(d.fastest_approach)},
          {"fast_moves", d.fast_moves},
          {"nonfinite", d.nonfinite}};
}

// The process' peak resident memory so far (bytes; 0 when the system does not say).
long long peak_resident_bytes() {
  rusage usage{};
  if (getrusage(RUSAGE_SELF, &usage) != 0) return 0;
  return static_cast<long long>(usage.ru_maxrss) * 1024;  // Linux reports kilobytes
}

// The run's fields of curtain.json, those write_curtain merges over the particle series's.
// crater_mm and crater_note: the D_c used for t/tau and where it came from.
nlohmann::json run_json(const dem::Scene& scene, const dem::SceneResult& run,
                        const std::optional<CraterMeasurement>& crater, double crater_mm,
                        const std::string& crater_note) {
  const dem::PhaseReport* impact = impact_phase(run);
  return {{"crater", crater ? crater_to_json(*crater) : nlohmann::json(nullptr)},
          {"crater_diameter_mm", num(crater_mm)},
          {"crater_diameter_note", crater_note},
          {"scene", scene.name},
          {"status", run.status},
          {"message", run.message},
          {"resumed", run.resumed},
          {"particle_steps_per_s", num(impact ? impact->particle_steps_per_s : 0.0)},
          {"steps", impact ? impact->steps : 0},
          {"particles", run.particles},
          {"wall_s", num(total_wall_s(run))},
          {"bytes_per_particle", run.bytes_per_particle},
          {"peak_resident_bytes", peak_resident_bytes()},
          // An adaptive step has no single dt (t = step * dt_s would be wrong): null, see dt_stats.
          {"dt_s", impact && impact->time_step.adaptive ? nlohmann::json(nullptr)
                                                        : num(impact ? impact->time_step.dt : 0.0)},
          {"dt_stats", dt_stats_json(run)},
          {"model", dem::model_name(scene.system.model)},
          {"phases", phases_json(run)},
          {"settled_packing", num(run.settled_packing)},
          {"bed_stress", bed_stress_json(run.bed_profile)},
          {"bed_top_z_m", num(run.bed_top_z)},
          {"axis_m", {num(scene.projectile.impact_x), num(scene.projectile.impact_y)}},
          {"diagnostics", diagnostics_json(run.diagnostics)},
          {"warnings", run.warnings}};
}

// What the run reads, hashed before it starts: the scene and the bed it loads (a missing bed file
// is the run's to report).
Provenance run_inputs(const fs::path& scene_file, const dem::Scene& scene) {
  Provenance provenance;
  provenance.inputs.push_back(hash_input_file(scene_file, "scene"));
  std::error_code ec;
  if (scene.bed.method == "file" && fs::is_regular_file(scene.bed.file, ec))
    provenance.inputs.push_back(hash_input_file(scene.bed.file, "bed"));
  return provenance;
}

}  // namespace

SimulationResult run_simulation(const SimulateOptions& options) {
  if (options.scene.empty()) throw InputError("simulate: no scene file given");
  if (options.out_dir.empty())
    throw InputError(options.scene.string() + ": simulate: no output folder given");
  dem::Scene scene = dem::load_scene(options.scene);
  if (options.threads > 0) scene.system.threads = options.threads;
  const Provenance provenance = run_inputs(options.scene, scene);

  dem::RunOptions ro;
  ro.out_dir = options.out_dir;
  if (options.checkpoint) ro.checkpoint = options.out_dir / "checkpoint.state";
  ro.checkpoint_every_s = options.checkpoint_every_s;
  ro.on_progress = options.on_progress;
  ro.progress_every_s = options.progress_every_s;

  // The paper's particle-based analysis (docs/method.md 12) of each snapshot as it is written: the
  // same reader, spectrum and fit as `ejecta particles`, about the scene's own axis and bed top,
  // kept as the same CurtainSeries so that curtain.json's entries and curtain.csv are written by
  // the same code as theirs.
  const ParticleAnalysisOptions particle_options;
  const double default_crater_mm =
      particle_options.crater_diameter_mm.value_or(kSimulationCraterMm);
  const double tau_ms = crater_time_ms(default_crater_mm, particle_options.gravity_m_s2);
  SimulationResult result;
  result.scene_name = scene.name;
  CurtainSeries& series = result.series;
  series.options = particle_options;
  fs::path last_snapshot;
  ImpactAxis last_axis;
  ro.on_snapshot = [&](const dem::SnapshotInfo& info, const dem::System& /*s*/) {
    ParticleAnalysis a;
    a.status = "not_analysed";
    a.particles = static_cast<int>(info.band_particles);
    if (!info.file.empty()) {
      last_snapshot = info.file;
      last_axis = {info.axis_x, info.axis_y, info.bed_top_z};
      const auto snapshots = read_dump(info.file);
      a = analyse_particles(snapshots.front(), last_axis, particle_options);
    }
    // The run's own clock (a dump holds steps, and an adaptive step has no single dt).
    a.source = info.file.filename().string();
    a.step = info.step;
    a.t_ms = info.t_s * 1e3;
    a.t_over_tau = tau_ms > 0 ? std::optional<double>(info.t_s * 1e3 / tau_ms) : std::nullopt;
    series.times.push_back(std::move(a));
  };
  result.run = dem::run_scene(scene, ro);
  if (result.run.status == "refused") return result;

  // The crater in the bed surface of the last snapshot (particles.hpp measure_crater), reported
  // always for a bed scene; with crater_from_bed its D_c also sets t/tau.
  double crater_mm = default_crater_mm;
  std::string crater_note =
      "default: docs/method.md 12, the paper's simulated crater D_c ~ 15.5 cm";
  if (!scene.kinematic.enabled && !last_snapshot.empty()) {
    const auto snaps = read_dump(last_snapshot);
    const CraterMeasurement c = measure_crater(snaps.front(), last_axis);
    series.crater = c;
    if (options.crater_from_bed && c.status == "ok") {
      crater_mm = *c.diameter_mm;
      series.options.crater_diameter_mm = crater_mm;
      crater_note = "measured from the bed surface of " + last_snapshot.filename().string();
      const double tau = crater_time_ms(crater_mm, particle_options.gravity_m_s2);
      for (ParticleAnalysis& a : series.times)
        if (a.t_ms && tau > 0) a.t_over_tau = *a.t_ms / tau;
    } else if (options.crater_from_bed) {
      crater_note = "not measured (" + c.status + ": " + c.message + "); " + crater_note;
    }
  }
  nlohmann::json run = run_json(scene, result.run, series.crater, crater_mm, crater_note);
  nlohmann::json times = nlohmann::json::array();
  for (const ParticleAnalysis& a : series.times) {
    nlohmann::json e = particle_analysis_to_json(a);
    e["snapshot"] = a.source;  // the dump's file name in OUT
    times.push_back(std::move(e));
  }
  run["times"] = std::move(times);
  // The particle analysis's fields are its options and axis (the same for every snapshot).
  series.axis = last_snapshot.empty() ? ImpactAxis{scene.projectile.impact_x,
                                                   scene.projectile.impact_y, result.run.bed_top_z}
                                      : last_axis;
  series.axis_note = "the scene's impact point and the prepared bed's top";
  series.crater_note = crater_note;
  result.curtain = write_curtain(series, options.out_dir, provenance, run);
  result.curtain_json = options.out_dir / "curtain.json";
  return result;
}

std::string simulation_summary(const SimulationResult& result) {
  const dem::PhaseReport* impact = impact_phase(result.run);
  char line[512];
  std::snprintf(line, sizeof line,
                "%s: %ld particles, %ld impact steps (dt %.3g s), %.3g particle-steps/s, %.1f s "
                "wall, %zu snapshots, status %s",
                result.scene_name.c_str(), result.run.particles, impact ? impact->steps : 0L,
                impact ? impact->time_step.dt : 0.0, impact ? impact->particle_steps_per_s : 0.0,
                total_wall_s(result.run), result.run.snapshots.size(), result.run.status.c_str());
  return line;
}

}  // namespace ejecta
