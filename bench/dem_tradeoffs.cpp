// What DEM accuracy costs (include/ejecta/dem/tradeoffs.hpp): time step, Hooke vs Hertz, Verlet
// skin, sleeping, grain size, and time and memory per particle vs the particle count, each a
// markdown table with the error against the known answer and the wall time side by side (medians
// over
// --repeats), the rows in OUT/dem_tradeoffs.csv and OUT/dem_scaling.csv, the time-step Pareto
// plot in OUT/dem_tradeoffs.png and the scaling in OUT/dem_scaling.png.
//
//   build-*/bench/dem_tradeoffs [--out DIR] [--repeats N] [--threads T] [--quick]
//                               [--no-resolution] [--max-particles N]
//
// --quick: fewer settings, the two coarsest grain sizes, N up to 20k (a smoke run, ~1 min).
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <sstream>
#include <string>
#include <vector>

#include "ejecta/core/atomic_file.hpp"
#include "ejecta/core/stats.hpp"
#include "ejecta/core/text.hpp"
#include "ejecta/dem/scene.hpp"
#include "ejecta/dem/tradeoffs.hpp"
#include "ejecta/report/plot.hpp"
#include "ejecta/report/report.hpp"
#include "ejecta/studies/tradeoffs.hpp"

using namespace ejecta;
using namespace ejecta::dem;

namespace {

const std::filesystem::path kSource = EJECTA_SOURCE_DIR;

std::string g(double v, int digits = 3) {
  char b[48];
  std::snprintf(b, sizeof b, "%.*g", digits, v);
  return b;
}

std::string pct(const std::optional<double>& v) {
  if (!v) return "-";
  char b[48];
  std::snprintf(b, sizeof b, "%.3g%%", 100.0 * *v);
  return b;
}

// The engine's results in TradeoffRow form (group, setting, error, time) for mark_pareto and
// tradeoff_figure.
TradeoffRow collision_row(const std::string& group, const std::string& setting, bool is_default,
                          const CollisionResult& r) {
  TradeoffRow row;
  row.group = group;
  row.setting = setting;
  row.is_default = is_default;
  row.time_ms = r.wall_ms;
  if (r.refused) {
    row.note = "refused by the engine (would tunnel)";
    return row;
  }
  row.mean_abs_error = r.restitution_error_mean;
  row.max_abs_error = r.restitution_error_max;
  char buf[96];
  std::snprintf(buf, sizeof buf, "%.1f steps/contact, duration error %.2g", r.steps_per_contact,
                r.duration_error_max);
  row.note = buf;
  return row;
}

TradeoffRow gas_row(const std::string& group, const std::string& setting, bool is_default,
                    const GasResult& r) {
  TradeoffRow row;
  row.group = group;
  row.setting = setting;
  row.is_default = is_default;
  row.time_ms = r.wall_ms;
  row.mean_abs_error = r.energy_error;
  row.max_abs_error = r.energy_error;
  char buf[96];
  std::snprintf(buf, sizeof buf, "%ld steps, ~%ld collisions", r.steps, r.collisions);
  row.note = buf;
  return row;
}

struct Args {
  std::filesystem::path out = "dem_tradeoffs";
  int repeats = 3;
  int threads = 1;
  bool quick = false;
  bool resolution = true;
  long max_particles = 200000;
};

void print_rows(const std::vector<TradeoffRow>& rows, const char* error_name) {
  std::printf("| group | setting | mean %s | max %s | wall ms (median) | note |\n", error_name,
              error_name);
  std::printf("|---|---|---|---|---|---|\n");
  for (const TradeoffRow& r : rows)
    std::printf("| %s | %s%s%s | %s | %s | %s | %s |\n", r.group.c_str(), r.setting.c_str(),
                r.is_default ? " (default)" : "", r.pareto ? " *" : "",
                pct(r.mean_abs_error).c_str(), pct(r.max_abs_error).c_str(), g(r.time_ms).c_str(),
                r.note.c_str());
  std::fflush(stdout);
}

std::string rows_csv(const std::vector<TradeoffRow>& rows) {
  std::ostringstream o;
  o << "group,setting,default,pareto,mean_abs_error,max_abs_error,time_ms,note\n";
  for (const TradeoffRow& r : rows)
    o << csv_field(r.group) << ',' << csv_field(r.setting) << ',' << (r.is_default ? 1 : 0) << ','
      << (r.pareto ? 1 : 0) << ',' << csv_number(r.mean_abs_error) << ','
      << csv_number(r.max_abs_error) << ',' << csv_number(r.time_ms) << ',' << csv_field(r.note)
      << '\n';
  return o.str();
}

}  // namespace

int main(int argc, char** argv) {
  Args a;
  for (int i = 1; i < argc; ++i) {
    const std::string k = argv[i];
    const bool has = i + 1 < argc;
    if (k == "--quick")
      a.quick = true;
    else if (k == "--no-resolution")
      a.resolution = false;
    else if (k == "--out" && has)
      a.out = argv[++i];
    else if (k == "--repeats" && has)
      a.repeats = std::max(1, std::atoi(argv[++i]));
    else if (k == "--threads" && has)
      a.threads = std::max(1, std::atoi(argv[++i]));
    else if (k == "--max-particles" && has)
      a.max_particles = std::atol(argv[++i]);
    else {
      std::fprintf(stderr,
                   "usage: %s [--out DIR] [--repeats N] [--threads T] [--quick] "
                   "[--no-resolution] [--max-particles N]\n",
                   argv[0]);
      return 2;
    }
  }
  if (a.quick) a.max_particles = std::min(a.max_particles, 20000L);
  std::setvbuf(stdout, nullptr, _IOLBF, 0);  // a long run: show each row as it comes
  std::filesystem::create_directories(a.out);
  const auto t_all = std::chrono::steady_clock::now();
  std::vector<TradeoffRow> rows;

  // --- time step: binary collisions -------------------------------------------------------
  const std::vector<double> spcs =
      a.quick ? std::vector<double>{5, 10, 30, 100} : std::vector<double>{5, 10, 20, 30, 50, 100};
  std::printf(
      "## Time step: head-on binary collision, 0.7 mm paper grains at 1 m/s\n\n"
      "Error: |e_measured / e - 1| over 4 first-touch phases within a step; note: the "
      "worst contact-time error against the calibrated clamped contact.\n\n");
  std::vector<TradeoffRow> dt_rows;
  for (NormalModel model : {NormalModel::kHertz, NormalModel::kHooke})
    for (double e : {0.1, 0.9})
      for (double spc : spcs) {
        CollisionOptions o;
        o.model = model;
        o.restitution = e;
        o.steps_per_contact = spc;
        // One collision takes 0.05-1 ms, less than one preemption on a shared machine: these
        // times are the noisiest of the bench (the step counts in the notes are exact).
        o.repeats = a.repeats;
        const std::string group = std::string("restitution ") + model_name(model) + " e=" + g(e);
        dt_rows.push_back(
            collision_row(group, g(spc) + " steps/contact", spc == 30.0, binary_collision(o)));
      }

  // --- time step: energy of an e = 1 gas -----------------------------------------------------
  std::vector<TradeoffRow> energy_rows;
  for (NormalModel model : {NormalModel::kHertz, NormalModel::kHooke})
    for (double spc : spcs) {
      GasOptions o;
      o.model = model;
      o.steps_per_contact = spc;
      o.repeats = a.repeats;
      energy_rows.push_back(gas_row(std::string("energy ") + model_name(model) + " e=1",
                                    g(spc) + " steps/contact", spc == 30.0, elastic_gas(o)));
    }
  mark_pareto(dt_rows);
  mark_pareto(energy_rows);
  print_rows(dt_rows, "|e/e_set - 1|");
  std::printf(
      "\n## Time step: energy of an e = 1 frictionless gas (64 grains, walled 1 cm box, "
      "130 contact times)\n\nError: max |E / E0 - 1| over the run (KE + elastic); time: "
      "step() only.\n\n");
  print_rows(energy_rows, "|E/E0 - 1|");

  // --- Hooke vs Hertz at the same step ----------------------------------------------------------
  std::printf("\n## Hooke vs Hertz at one time step\n\n");
  std::vector<TradeoffRow> model_rows;
  {
    CollisionOptions probe;  // the Hertz default step for e = 0.1 (the paper's grains)
    probe.repeats = 1;
    probe.offsets = {0.5};
    const double dt = binary_collision(probe).dt;
    std::printf(
        "dt = %.3g s (Hertz, e = 0.1, 30 steps per contact at 1 m/s). Cost: a %ld-grain "
        "lattice bed with friction, gravity and walls, ns per particle-step.\n\n",
        dt, a.quick ? 5000L : 20000L);
    std::printf(
        "| model | e | restitution error | contact-time error | steps/contact | "
        "ns per particle-step |\n|---|---|---|---|---|---|\n");
    // The two laws' costs alternate repeat by repeat, so a change in the machine's load hits
    // both alike; the median of each is taken.
    std::vector<double> ns[2];
    for (int rep = 0; rep < a.repeats; ++rep)
      for (int m = 0; m < 2; ++m) {
        ScalingOptions so;
        so.model = m == 0 ? NormalModel::kHertz : NormalModel::kHooke;
        so.threads = a.threads;
        so.repeats = 1;
        ns[m].push_back(scaling_point(a.quick ? 5000 : 20000, so).ns_per_particle_step);
      }
    for (int m = 0; m < 2; ++m) {
      const NormalModel model = m == 0 ? NormalModel::kHertz : NormalModel::kHooke;
      DemScalingResult cost;
      cost.ns_per_particle_step = ejecta::upper_median(ns[m]);
      for (double e : {0.1, 0.9}) {
        CollisionOptions o;
        o.model = model;
        o.restitution = e;
        o.dt = dt;
        o.repeats = a.repeats;
        const CollisionResult c = binary_collision(o);
        std::printf("| %s | %s | %s | %s | %.1f | %.0f |\n", model_name(model), g(e).c_str(),
                    pct(c.restitution_error_max).c_str(), pct(c.duration_error_max).c_str(),
                    c.steps_per_contact, cost.ns_per_particle_step);
        TradeoffRow row = collision_row(std::string("model e=") + g(e), model_name(model),
                                        model == NormalModel::kHertz, c);
        row.time_ms = cost.ns_per_particle_step * 1e-6;  // ms per particle-step
        row.note += ", time: ms per particle-step of the lattice bed";
        model_rows.push_back(row);
      }
    }
  }

  // --- Verlet skin ----------------------------------------------------------------------------
  std::printf(
      "\n## Verlet skin (scenes/dem/small_impact.toml: poured and settled bed of 1 mm "
      "grains, then its 100 m/s impact)\n\n");
  std::vector<TradeoffRow> skin_rows;
  {
    Scene sc = load_scene(kSource / "scenes" / "dem" / "small_impact.toml");
    sc.system.threads = a.threads;
    const std::filesystem::path bed = a.out / "small_impact_bed.bin";
    {
      System s = make_system(sc);
      const PhaseReport ph = prepare_bed(sc, s, {}, nullptr);
      s.save(bed);
      std::printf("bed: %zu grains settled in %ld steps (%.3f s simulated)\n\n", s.size(), ph.steps,
                  ph.simulated_s);
    }
    std::printf(
        "| phase | reorder | skin / R | rebuilds | list/particle | bytes/particle | "
        "us per step (median) | max position difference / R vs the automatic skin |\n"
        "|---|---|---|---|---|---|---|---|\n");
    for (bool impact : {false, true})
      for (int reorder : {0, 10}) {
        SkinOptions o;
        o.reorder_every = reorder;
        o.threads = a.threads;
        o.repeats = a.repeats;
        o.steps = a.quick ? 200 : 1000;
        if (a.quick) o.skins_over_radius = {0.0, 0.1, 0.3, 1.0};
        for (const SkinResult& r : skin_sweep(sc, bed, impact, o)) {
          const char* phase = impact ? "impact" : "settled";
          const std::string skin =
              r.skin_over_radius > 0 ? g(r.skin_over_radius) : "auto " + g(r.skin_used_over_radius);
          if (r.refused) {
            std::printf("| %s | %d | %s | refused: v dt > skin / 2 at 100 m/s | | | | |\n", phase,
                        reorder, skin.c_str());
            continue;
          }
          std::printf("| %s | %d | %s | %ld | %.2f | %zu | %.1f | %.3g |\n", phase, reorder,
                      skin.c_str(), r.rebuilds, r.mean_list_length, r.bytes_per_particle,
                      1e3 * r.wall_ms / std::max(1L, r.steps), r.max_position_difference);
          TradeoffRow row;
          row.group = std::string("skin ") + phase + (reorder ? " reorder" : "");
          row.setting = skin + " R";
          row.is_default = r.skin_over_radius == 0.0;
          row.mean_abs_error = row.max_abs_error = r.max_position_difference;
          row.time_ms = r.wall_ms / std::max(1L, r.steps);
          row.note = std::to_string(r.rebuilds) + " rebuilds; error: position difference / R";
          skin_rows.push_back(row);
        }
      }
    std::filesystem::remove(bed);
  }

  // --- sleeping -------------------------------------------------------------------------------
  std::vector<TradeoffRow> sleep_rows;
  {
    // A wide bed (most grains far from the impact: what sleeping is for), lattice-built.
    Scene sc = load_scene(kSource / "scenes" / "dem" / "small_impact.toml");
    sc.system.threads = a.threads;
    const double side = a.quick ? 0.04 : 0.08, r = sc.bed.radius;
    sc.box.lo = {-side / 2, -side / 2, 0.0};
    sc.box.hi = {side / 2, side / 2, sc.box.hi.z};
    const long n_side = static_cast<long>(side / (1.996 * r));
    const long grains = n_side * n_side * 6;
    const std::filesystem::path bed = a.out / "sleep_bed.bin";
    {
      System s = make_system(sc);
      for (const dem::Vec3& x : lattice_bed(sc.box, r, grains, 11)) s.add_particle(x, {}, r, 0, 1);
      s.set_max_speed(0.5);
      s.start();
      s.run(200);
      s.save(bed);
    }
    SleepOptions o;
    o.threads = a.threads;
    o.repeats = a.repeats;
    o.steps = a.quick ? 1000 : 3000;
    if (a.quick) o.sleep_speeds = {0.0, 1e-2, 3e-2};
    std::printf(
        "\n## Sleeping (%ld-grain lattice bed of 1 mm grains, %.0f x %.0f cm, 6 layers; "
        "small_impact's 8-grain clump at 100 m/s; %ld steps)\n\nDifference: against "
        "sleeping off, / R.\n\n| sleep_speed (m/s) | asleep particle-steps | wakeups | "
        "wall ms (median) | ratio to off | clump centre difference | mean grain "
        "difference | max grain difference |\n|---|---|---|---|---|---|---|---|\n",
        grains, side * 100, side * 100, o.steps);
    const std::vector<SleepResult> res = sleep_sweep(sc, bed, o);
    for (const SleepResult& x : res) {
      std::printf("| %s | %.1f%% | %ld | %.0f | %.3f | %.3g | %.3g | %.3g |\n",
                  x.sleep_speed > 0 ? g(x.sleep_speed).c_str() : "off", 100 * x.asleep_fraction,
                  x.wakeups, x.wall_ms, x.wall_ms / res.front().wall_ms, x.projectile_difference,
                  x.mean_position_difference, x.max_position_difference);
      TradeoffRow row;
      row.group = "sleeping";
      row.setting = x.sleep_speed > 0 ? g(x.sleep_speed) + " m/s" : "off";
      row.is_default = x.sleep_speed == 0.0;
      row.mean_abs_error = x.mean_position_difference;
      row.max_abs_error = x.max_position_difference;
      row.time_ms = x.wall_ms;
      row.note = "error: position difference / R vs off";
      sleep_rows.push_back(row);
    }
    std::filesystem::remove(bed);
  }

  // --- grain size -----------------------------------------------------------------------------
  std::vector<TradeoffRow> size_rows;
  if (a.resolution) {
    ResolutionOptions o;
    o.threads = a.threads;
    o.radii =
        a.quick ? std::vector<double>{3e-3, 2e-3} : std::vector<double>{3e-3, 2e-3, 1.5e-3, 1e-3};
    std::printf(
        "\n## Grain size: paper_scaled_dem's materials, clump and 100 m/s impact into a "
        "%.0f x %.0f cm bed %.0f cm deep, measured %.0f ms after release (one run each)"
        "\n\nReference: the finest run (%.2g mm).\n\n",
        o.box_xy * 100, o.box_xy * 100, o.bed_height * 100, o.impact_time * 1e3,
        o.radii.back() * 1e3);
    const std::vector<ResolutionResult> res =
        resolution_sweep(load_scene(kSource / "scenes" / "paper_scaled_dem.toml"), o);
    const ResolutionResult& ref = res.back();
    std::printf(
        "| grain radius (mm) | bed grains | clump grains | penetration (mm) | "
        "projectile speed (m/s) | ejected mass / projectile mass | settle s | impact s | "
        "status |\n|---|---|---|---|---|---|---|---|---|\n");
    for (const ResolutionResult& r : res) {
      std::printf("| %s | %ld | %ld | %.2f | %.2f | %.3f | %.1f | %.1f | %s |\n",
                  g(r.radius * 1e3).c_str(), r.bed_grains, r.projectile_grains, r.penetration * 1e3,
                  r.projectile_speed, r.ejected_mass_fraction, r.settle_ms * 1e-3,
                  r.impact_ms * 1e-3, r.status.c_str());
      TradeoffRow row;
      row.group = "grain size";
      row.setting = g(r.radius * 1e3) + " mm";
      row.is_default = std::abs(r.radius - 1e-3) < 1e-9;  // paper_scaled's grains
      row.time_ms = r.settle_ms + r.impact_ms;
      if (r.status == "ok" && ref.status == "ok" && ref.penetration > 0 &&
          ref.ejected_mass_fraction > 0) {
        const double ep = std::abs(r.penetration / ref.penetration - 1);
        const double em = std::abs(r.ejected_mass_fraction / ref.ejected_mass_fraction - 1);
        row.mean_abs_error = 0.5 * (ep + em);
        row.max_abs_error = std::max(ep, em);
        row.note = "vs finest: penetration " + pct(ep) + ", ejected mass " + pct(em);
      } else {
        row.note = r.status;
      }
      size_rows.push_back(row);
    }
  }

  // --- scaling --------------------------------------------------------------------------------
  std::printf(
      "\n## Cost growth: lattice bed of 1 mm grains, 20 layers, friction + gravity + "
      "walls, %d thread(s), 100 steps\n\n",
      a.threads);
  std::printf(
      "| N | ns per particle-step (median) | ratio to smallest N | bytes/particle "
      "(engine) | ratio | heap bytes/particle (mallinfo2) | list/particle | "
      "contacts/particle |\n|---|---|---|---|---|---|---|---|\n");
  std::vector<DemScalingResult> scaling;
  std::ostringstream scsv;
  scsv << "particles,ns_per_particle_step,bytes_per_particle,heap_bytes_per_particle,"
          "mean_list_length,contacts_per_particle,rebuilds\n";
  for (long n : {5000L, 10000L, 20000L, 50000L, 100000L, 200000L}) {
    if (n > a.max_particles) break;
    ScalingOptions o;
    o.threads = a.threads;
    o.repeats = a.repeats;
    const DemScalingResult r = scaling_point(n, o);
    scaling.push_back(r);
    const DemScalingResult& s0 = scaling.front();
    std::printf("| %ld | %.0f | %.3f | %zu | %.3f | %.0f | %.2f | %.2f |\n", n,
                r.ns_per_particle_step, r.ns_per_particle_step / s0.ns_per_particle_step,
                r.bytes_per_particle,
                static_cast<double>(r.bytes_per_particle) / s0.bytes_per_particle,
                r.heap_bytes_per_particle, r.mean_list_length, r.contacts_per_particle);
    std::fflush(stdout);
    scsv << n << ',' << csv_number(r.ns_per_particle_step) << ',' << r.bytes_per_particle << ','
         << csv_number(r.heap_bytes_per_particle) << ',' << csv_number(r.mean_list_length) << ','
         << csv_number(r.contacts_per_particle) << ',' << r.rebuilds << '\n';
  }

  // --- files ----------------------------------------------------------------------------------
  std::vector<TradeoffRow> all = dt_rows;
  for (const auto* v : {&energy_rows, &model_rows, &skin_rows, &sleep_rows, &size_rows})
    all.insert(all.end(), v->begin(), v->end());
  write_file_atomic(a.out / "dem_tradeoffs.csv", rows_csv(all));
  write_file_atomic(a.out / "dem_scaling.csv", scsv.str());
  std::vector<TradeoffRow> plotted = dt_rows;
  plotted.insert(plotted.end(), energy_rows.begin(), energy_rows.end());
  Figure f = tradeoff_figure(plotted);
  f.title = "DEM time step: error vs wall time (steps per contact 5 .. 100)";
  f.x_label = "wall time (ms): one collision / the gas run";
  f.y_label = "|e / e#dset#u - 1|, max |E / E#d0#u - 1|";
  write_figure(f, a.out / "dem_tradeoffs.png");
  if (scaling.size() >= 2) {
    Figure fs;
    fs.title = "DEM cost vs particle count (lattice bed)";
    fs.x_label = "particles N";
    fs.y_label = "relative to the smallest N";
    fs.log_x = true;
    fs.y_lo = 0.0;
    fs.y_hi = 2.0;
    Series t{"time per particle-step", {}, {}, {}, true, true};
    Series m{"bytes per particle", {}, {}, {}, true, true};
    for (const DemScalingResult& r : scaling) {
      t.x.push_back(static_cast<double>(r.particles));
      m.x.push_back(static_cast<double>(r.particles));
      t.y.push_back(r.ns_per_particle_step / scaling.front().ns_per_particle_step);
      m.y.push_back(static_cast<double>(r.bytes_per_particle) / scaling.front().bytes_per_particle);
    }
    fs.series = {t, m};
    write_figure(fs, a.out / "dem_scaling.png");
  }
  std::printf("\nwrote %s/{dem_tradeoffs.csv, dem_scaling.csv, dem_tradeoffs.png%s} in %.0f s\n",
              a.out.string().c_str(), scaling.size() >= 2 ? ", dem_scaling.png" : "",
              std::chrono::duration<double>(std::chrono::steady_clock::now() - t_all).count());
  return 0;
}
