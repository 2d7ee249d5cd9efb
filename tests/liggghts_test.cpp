// LIGGGHTS interop (include/ejecta/dem/liggghts_deck.hpp, `ejecta simulate --export-liggghts`):
// what the exported deck says for which scene (always), and, where `liggghts` is installed, the
// same small scenes run in both engines: restitution of a head-on grain-wall collision and the
// packing fraction of a settled bed, read back from LIGGGHTS' own dumps with read_dump.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>

#include "cli_support.hpp"
#include "ejecta/analysis/particles.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/dem/liggghts_deck.hpp"
#include "ejecta/dem/scene.hpp"

using namespace ejecta::dem;

namespace {

const std::filesystem::path kRepo = EJECTA_SOURCE_DIR;

std::size_t count(const std::string& text, const std::string& what) {
  std::size_t n = 0;
  for (std::size_t p = text.find(what); p != std::string::npos; p = text.find(what, p + 1)) ++n;
  return n;
}

bool has(const std::string& text, const std::string& what) {
  return text.find(what) != std::string::npos;
}

// A small scene: a bed of `grains` (when > 0) and a one-sphere projectile at 5 m/s.
std::string scene_text(const std::string& model, const std::string& effects, long grains,
                       const std::string& extra_simulation = "", const std::string& extra_bed = "",
                       const std::string& wall = "grain") {
  std::string s = "name = \"t\"\n[simulation]\nmodel = \"" + model + "\"\neffects = [" + effects +
                  "]\nseed = 2\nthreads = 1\n" + extra_simulation +
                  "\n[[materials]]\nname = \"grain\"\ndensity = 2700\nyoungs_modulus = 9.4e6\n"
                  "poisson_ratio = 0.17\nrestitution = 0.1\nfriction = 0.5\n"
                  "rolling_friction = 0.05\n"
                  "[[materials]]\nname = \"ball\"\ndensity = 1000\nyoungs_modulus = 2e7\n"
                  "poisson_ratio = 0.3\nrestitution = 0.4\nfriction = 0.3\n"
                  "[[materials]]\nname = \"steel\"\ndensity = 7800\nyoungs_modulus = 2e8\n"
                  "poisson_ratio = 0.3\nrestitution = 0.6\nfriction = 0.2\n"
                  "[box]\nsize = [0.02, 0.02, 0.04]\nwall_material = \"" +
                  wall + "\"\n";
  if (grains > 0)
    s += "[bed]\nmaterial = \"grain\"\nradius = 1e-3\ncount = " + std::to_string(grains) +
         "\nsettle_time = 0.002\nsettle_speed = 0.01\n" + extra_bed + "\n";
  s += "[projectile]\nmaterial = \"ball\"\nradius = 2e-3\ngrains = 1\n"
       "velocity = [0.0, 0.0, -5.0]\ngap = 1e-3\n[output]\ntimes_ms = [0.0, 0.5, 1.25]\n";
  return s;
}

Scene scene(const std::string& text) {
  return parse_scene(text, "test.toml");
}

// `liggghts` on PATH (and mpirun, which Debian's build needs even for one rank).
bool have_liggghts() {
  return std::system(
             "command -v liggghts > /dev/null 2>&1 && command -v mpirun > /dev/null "
             "2>&1") == 0;
}

// Runs DIR/in.ejecta in LIGGGHTS from inside DIR; returns the exit status (log in DIR/log.txt).
int run_liggghts(const std::filesystem::path& dir, int ranks, const std::string& vars = "") {
  const std::string root = geteuid() == 0 ? " --allow-run-as-root" : "";
  const std::string cmd = "cd " + ejecta::test::shell_quote(dir.string()) + " && mpirun" + root +
                          " --oversubscribe -np " + std::to_string(ranks) +
                          " liggghts -in in.ejecta " + vars + " > log.txt 2>&1";
  const int raw = std::system(cmd.c_str());
  return WIFEXITED(raw) ? WEXITSTATUS(raw) : -1;
}

std::string log_tail(const std::filesystem::path& dir) {
  const std::string log = ejecta::test::slurp(dir / "log.txt");
  return log.substr(log.size() > 3000 ? log.size() - 3000 : 0);
}

std::filesystem::path fresh_dir(const std::string& name) {
  const auto dir = std::filesystem::temp_directory_path() /
                   ("liggghts_test_" + name + "_" + std::to_string(getpid()));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

// Bulk packing fraction of the grains of a snapshot, measured as run_scene measures ours:
// the same packing_fraction, 3 diameters away from floor, walls and surface.
double bulk_packing(const Scene& sc, const ejecta::Snapshot& snap) {
  System s = make_system(sc);
  double top = sc.box.lo.z;
  for (std::size_t i = 0; i < snap.size(); ++i) {
    s.add_particle({snap.x[i], snap.y[i], snap.z[i]}, {}, snap.radius[i], 0, snap.type[i]);
    top = std::max(top, snap.z[i]);
  }
  const double d = 2.0 * sc.bed.radius;
  return packing_fraction(s, sc.box.lo.z + 3 * d, top - 3 * d, 3 * d);
}

}  // namespace

// ---- the deck's content --------------------------------------------------------------------

TEST(LiggghtsDeck, BenchSceneHasItsPhysicsMaterialsAndCounts) {
  const Scene sc = load_scene(kRepo / "scenes/bench/bed_50k_2mm.toml");
  const LiggghtsDeck d = liggghts_deck(sc);
  const std::string& t = d.text;
  EXPECT_TRUE(has(t, "pair_style      gran model hertz tangential history\n"));
  EXPECT_FALSE(has(t, "rolling_friction"));
  EXPECT_FALSE(has(t, "no_history"));
  EXPECT_EQ(count(t, "fix gravi all gravity 9.81 vector 0 0 -1\n"), 2u);  // settle and impact
  EXPECT_EQ(count(t, "wall/gran model hertz tangential history primitive type 1"), 10u);
  EXPECT_EQ(count(t, "fix wall_z0 all wall/gran"), 2u);
  EXPECT_TRUE(has(t, "boundary        f f m\n"));
  EXPECT_TRUE(has(t, "youngsModulus peratomtype 9400000 9400000\n"));
  EXPECT_TRUE(has(t, "coefficientRestitution peratomtypepair 2 0.1 0.1 0.1 0.1\n"));
  EXPECT_TRUE(has(t, "coefficientFriction peratomtypepair 2 0.5 0.5 0.5 0.5\n"));
  EXPECT_FALSE(has(t, "characteristicVelocity"));
  EXPECT_TRUE(has(t, "atom_type 1 density constant 2700 radius constant 0.002\n"));
  EXPECT_TRUE(has(t, "atom_type 2 density constant 1000 radius constant 0.002\n"));
  EXPECT_TRUE(has(t, "particles_in_region 50000 region pour\n"));
  EXPECT_TRUE(has(t, "particles_in_region 43 region clump\n"));
  EXPECT_TRUE(has(t, "vel constant 0 0 -100 particles_in_region 43"));
  EXPECT_TRUE(has(t, "region clump sphere 0 0 ${zc} 0.013 units box\n"));
  // The clump's centre: bed top + bed radius + gap + clump radius.
  EXPECT_TRUE(has(t, "variable zc equal $(c_bed_top+0.017)\n"));
  EXPECT_TRUE(has(t, "write_restart   ejecta_bed.restart\n"));
  EXPECT_TRUE(has(t, "read_restart    ejecta_bed.restart\n"));
  EXPECT_TRUE(has(t, "variable nsettle equal round(0.25/${dt_settle})\n"));
  EXPECT_TRUE(has(t, "${vmax} < 0.02\" then \"jump SELF settled\""));
  EXPECT_EQ(d.bed_grains, 50000);
  EXPECT_EQ(d.projectile_grains, 43);
  // Dumps at the scene's times after release, step = round(t / dt_impact).
  ASSERT_EQ(d.dump_steps.size(), 3u);
  const double times[] = {40.0, 60.0, 80.0};
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(d.dump_steps[i], std::lround(times[i] * 1e-3 / d.impact.dt));
    char name[32];
    std::snprintf(name, sizeof name, "dump.%08ld.txt", d.dump_steps[i]);
    EXPECT_EQ(d.dump_files[i], name);
  }
  EXPECT_TRUE(has(t,
                  "variable snap1 equal round(0.04/${dt_impact})\nrun             ${snap1} upto\n"
                  "dump            snap1 all custom ${snap1} dump.*.txt id type x y z vx vy vz "
                  "radius\n"));
  EXPECT_EQ(count(t, "dump_modify     snap"), 3u);
  EXPECT_EQ(count(t, " pad 8 sort id format"), 3u);
  // The header says which time steps and why; the variables carry them.
  char dt_line[64];
  std::snprintf(dt_line, sizeof dt_line, "variable dt_impact index %.10g\n", d.impact.dt);
  EXPECT_TRUE(has(t, dt_line));
  EXPECT_TRUE(has(t, "impact: dt_impact = "));
  EXPECT_TRUE(has(t, "limited by contact"));
  EXPECT_EQ(d.impact.limited_by, "contact");
  EXPECT_GT(d.settle.dt, d.impact.dt);  // the settle's slow contacts allow a longer step
}

TEST(LiggghtsDeck, TimeStepsAreTheOnesOurEnginePicks) {
  // run_scene on a tiny bed (300 grains, 2 ms of settling) reports the dt of each phase; the deck
  // must carry the same, and the same dump steps.
  const Scene sc = scene(scene_text("hertz", "\"gravity\", \"friction\", \"walls\"", 300));
  const LiggghtsDeck d = liggghts_deck(sc);
  const SceneResult res = run_scene(sc, {});
  ASSERT_EQ(res.status, "ok") << res.message;
  ASSERT_EQ(res.phases.size(), 2u);
  EXPECT_DOUBLE_EQ(d.settle.dt, res.phases[0].time_step.dt);
  EXPECT_DOUBLE_EQ(d.settle.skin, res.phases[0].time_step.skin);
  EXPECT_DOUBLE_EQ(d.impact.dt, res.phases[1].time_step.dt);
  EXPECT_DOUBLE_EQ(d.impact.skin, res.phases[1].time_step.skin);
  ASSERT_EQ(res.snapshots.size(), d.dump_steps.size());
  for (std::size_t i = 0; i < d.dump_steps.size(); ++i)
    EXPECT_EQ(d.dump_steps[i], res.snapshots[i].step) << i;
  EXPECT_EQ(d.settle_steps, std::lround(0.002 / d.settle.dt));
  EXPECT_EQ(d.settle_steps, res.phases[0].steps);
  // A given dt is used as given, in both phases.
  const Scene given = scene(scene_text("hertz", "\"gravity\", \"walls\"", 300, "dt = 2e-6\n"));
  const LiggghtsDeck dg = liggghts_deck(given);
  EXPECT_EQ(dg.settle.dt, 2e-6);
  EXPECT_EQ(dg.impact.dt, 2e-6);
  EXPECT_EQ(dg.impact.limited_by, "given");
  EXPECT_TRUE(has(dg.text, "the scene's [simulation].dt"));
}

TEST(LiggghtsDeck, OnlyTheEffectsTheSceneNames) {
  // No friction: no tangential force at all (no_history with zero friction), no rolling.
  const LiggghtsDeck nf = liggghts_deck(scene(scene_text("hertz", "\"gravity\", \"walls\"", 50)));
  EXPECT_TRUE(has(nf.text, "pair_style      gran model hertz tangential no_history\n"));
  EXPECT_FALSE(has(nf.text, "tangential history"));
  EXPECT_TRUE(has(nf.text, "coefficientFriction peratomtypepair 2 0 0 0 0\n"));
  EXPECT_FALSE(has(nf.text, "rolling_friction"));
  EXPECT_TRUE(has(nf.text, "fix gravi"));
  // Rolling (needs friction): cdt in the pair style and every wall, per-pair coefficients with
  // ejecta's mixing rule (the smaller of the two: ball has none).
  const LiggghtsDeck ro = liggghts_deck(
      scene(scene_text("hertz", "\"gravity\", \"friction\", \"rolling\", \"walls\"", 50)));
  EXPECT_TRUE(
      has(ro.text, "pair_style      gran model hertz tangential history rolling_friction cdt\n"));
  EXPECT_EQ(count(ro.text, "wall/gran model hertz tangential history rolling_friction cdt"), 10u);
  EXPECT_TRUE(has(ro.text, "coefficientRollingFriction peratomtypepair 2 0.05 0 0 0\n"));
  EXPECT_TRUE(has(ro.text, "coefficientFriction peratomtypepair 2 0.5 0.3 0.3 0.3\n"));
  EXPECT_TRUE(has(ro.text, "coefficientRestitution peratomtypepair 2 0.1 0.1 0.1 0.4\n"));
  EXPECT_TRUE(has(ro.text, "youngsModulus peratomtype 9400000 20000000\n"));
  EXPECT_TRUE(has(ro.text, "poissonsRatio peratomtype 0.17 0.3\n"));
  // No bed, no gravity, no walls: nothing of them, open boundaries, the sphere created directly
  // at gap + radius above the floor.
  const LiggghtsDeck bare = liggghts_deck(scene(scene_text("hertz", "", 0)));
  EXPECT_FALSE(has(bare.text, "gravity"));
  EXPECT_FALSE(has(bare.text, "wall/gran"));
  EXPECT_FALSE(has(bare.text, "insert/pack"));
  EXPECT_FALSE(has(bare.text, "restart"));  // neither the restart file nor its variables
  EXPECT_FALSE(has(bare.text, "settle"));
  EXPECT_TRUE(has(bare.text, "boundary        m m m\n"));
  EXPECT_TRUE(has(bare.text, "create_atoms    2 single 0 0 0.003 units box\n"));
  EXPECT_TRUE(has(bare.text, "set             type 2 diameter 0.004\n"));
  EXPECT_TRUE(has(bare.text, "velocity        projectile set 0 0 -5 units box\n"));
  EXPECT_FALSE(bare.has_bed);
  // t = 0 is dumped at once (every 1), later times after `run N upto`.
  EXPECT_TRUE(has(bare.text, "dump            snap1 all custom 1 dump.*.txt"));
  EXPECT_EQ(count(bare.text, " upto\n"), 2u);
}

TEST(LiggghtsDeck, HookeStiffnessSpeedAndWallMaterial) {
  // Hooke: characteristicVelocity = the scene's hooke_characteristic_speed in both phases ...
  const LiggghtsDeck given = liggghts_deck(scene(scene_text(
      "hooke", "\"gravity\", \"friction\", \"walls\"", 50, "hooke_characteristic_speed = 2.5\n")));
  EXPECT_TRUE(has(given.text, "pair_style      gran model hooke tangential history\n"));
  EXPECT_EQ(count(given.text, "characteristicVelocity scalar 2.5\n"), 2u);
  // ... or, when 0, each phase's maximum speed, as ejecta's engine does (impact: 5 m/s).
  const LiggghtsDeck own =
      liggghts_deck(scene(scene_text("hooke", "\"gravity\", \"friction\", \"walls\"", 50)));
  EXPECT_TRUE(has(own.text, "characteristicVelocity scalar 5\n"));
  EXPECT_TRUE(has(
      own.text, "characteristicVelocity scalar " + [&] {
        char b[64];
        std::snprintf(b, sizeof b, "%.10g\n", own.settle.max_speed);
        return std::string(b);
      }()));
  EXPECT_GE(own.settle.max_speed, 0.5);
  // A wall material that neither bed nor projectile is made of becomes atom type 3.
  const LiggghtsDeck steel = liggghts_deck(
      scene(scene_text("hertz", "\"gravity\", \"friction\", \"walls\"", 50, "", "", "steel")));
  EXPECT_TRUE(has(steel.text, "create_box      3 domain\n"));
  EXPECT_TRUE(has(steel.text, "youngsModulus peratomtype 9400000 20000000 200000000\n"));
  EXPECT_TRUE(has(steel.text,
                  "coefficientRestitution peratomtypepair 3 0.1 0.1 0.1 0.1 0.4 0.4 "
                  "0.1 0.4 0.6\n"));
  EXPECT_EQ(count(steel.text, "primitive type 3 "), 10u);
}

TEST(LiggghtsDeck, RadiusSpreadBecomesEquallyLikelyDiscreteSizes) {
  const LiggghtsDeck d = liggghts_deck(
      scene(scene_text("hertz", "\"gravity\", \"walls\"", 200, "", "radius_spread = 0.2\n")));
  ASSERT_EQ(d.bed_radii.size(), 5u);
  const double want[] = {0.84e-3, 0.92e-3, 1.0e-3, 1.08e-3, 1.16e-3};  // bin centres of +-20%
  for (int i = 0; i < 5; ++i) EXPECT_NEAR(d.bed_radii[i], want[i], 1e-12) << i;
  EXPECT_TRUE(has(d.text, "particledistribution/discrete/numberbased"));
  EXPECT_TRUE(has(d.text, " 5 bed_t0 0.2 bed_t1 0.2 bed_t2 0.2 bed_t3 0.2 bed_t4 0.2\n"));
  EXPECT_TRUE(has(d.text, "radius constant 0.00116\n"));
}

TEST(LiggghtsDeck, RefusesWhatLiggghtsCannotExpressInOneLine) {
  // A bed loaded from ejecta's own state file.
  try {
    liggghts_deck(scene(scene_text("hertz", "\"gravity\", \"walls\"", 10, "",
                                   "method = \"file\"\nfile = \"bed.bin\"\n")));
    FAIL() << "not refused";
  } catch (const ejecta::InputError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("test.toml"), std::string::npos) << m;
    EXPECT_NE(m.find("[bed].method"), std::string::npos) << m;
    EXPECT_NE(m.find("LIGGGHTS"), std::string::npos) << m;
    EXPECT_EQ(m.find('\n'), std::string::npos) << m;
  }
  // A geometrically deposited bed (ejecta's packing.hpp): LIGGGHTS has no such insertion, so the
  // deck pours and settles the same grains, and says so.
  {
    const Scene deposit = scene(scene_text("hertz", "\"gravity\", \"walls\"", 10, "",
                                           "method = \"deposit\"\n"));
    const LiggghtsDeck d = liggghts_deck(deposit);
    ASSERT_EQ(d.notes.size(), 1u);
    EXPECT_NE(d.notes[0].find("pours"), std::string::npos) << d.notes[0];
    EXPECT_NE(d.text.find("# NOTE: [bed].method = \"deposit\""), std::string::npos);
    EXPECT_NE(d.text.find("insert/pack"), std::string::npos);
    Scene poured = deposit;
    poured.bed.method = "pour";
    const LiggghtsDeck p = liggghts_deck(poured);
    EXPECT_TRUE(p.notes.empty());
    EXPECT_EQ(d.bed_grains, p.bed_grains);
    EXPECT_EQ(d.settle_steps, p.settle_steps);
  }
  // A given time step that would let grains tunnel: refused as ejecta refuses it.
  try {
    liggghts_deck(scene(scene_text("hertz", "\"walls\"", 0, "dt = 1e-3\n")));
    FAIL() << "not refused";
  } catch (const ejecta::InputError& e) {
    EXPECT_NE(std::string(e.what()).find("tunnel"), std::string::npos) << e.what();
  }
}

TEST(LiggghtsDeck, CliExportsWithoutSimulating) {
  const auto dir = fresh_dir("cli");
  const auto scene_file = kRepo / "scenes/liggghts/wall_bounce.toml";
  const auto r = ejecta::test::run_cli(
      "simulate " + ejecta::test::shell_quote(scene_file.string()) + " --export-liggghts " +
          ejecta::test::shell_quote((dir / "deck").string()),
      dir);
  EXPECT_EQ(r.status, 0) << r.err;
  const std::string deck = ejecta::test::slurp(dir / "deck" / "in.ejecta");
  EXPECT_EQ(deck, liggghts_deck(load_scene(scene_file)).text);
  EXPECT_FALSE(std::filesystem::exists(dir / "deck" / "curtain.json"));
  EXPECT_EQ(std::distance(std::filesystem::directory_iterator(dir / "deck"),
                          std::filesystem::directory_iterator()),
            1);
  // A simulation still needs --out.
  const auto no_out =
      ejecta::test::run_cli("simulate " + ejecta::test::shell_quote(scene_file.string()), dir);
  EXPECT_EQ(no_out.status, 2);
  EXPECT_NE(no_out.err.find("--out"), std::string::npos) << no_out.err;
  // A refused scene: exit 2, one line, no deck.
  std::ofstream(dir / "bad.toml") << scene_text("hertz", "\"gravity\", \"walls\"", 10, "",
                                                "method = \"file\"\nfile = \"bed.bin\"\n");
  const auto bad = ejecta::test::run_cli(
      "simulate " + ejecta::test::shell_quote((dir / "bad.toml").string()) + " --export-liggghts " +
          ejecta::test::shell_quote((dir / "bad").string()),
      dir);
  EXPECT_EQ(bad.status, 2);
  EXPECT_EQ(std::count(bad.err.begin(), bad.err.end(), '\n'), 1) << bad.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "bad" / "in.ejecta"));
  std::filesystem::remove_all(dir);
}

// ---- both engines (only where LIGGGHTS is installed) ---------------------------------------

TEST(LiggghtsRun, HeadOnWallCollisionRestitution) {
  if (!have_liggghts()) GTEST_SKIP() << "liggghts is not installed";
  // One paper grain onto the floor at 1 m/s (scenes/liggghts/wall_bounce.toml, e = 0.1).
  const Scene sc = load_scene(kRepo / "scenes/liggghts/wall_bounce.toml");
  const double e = sc.materials[0].restitution;
  const auto dir = fresh_dir("bounce");
  write_liggghts_deck(sc, dir);
  const LiggghtsDeck d = liggghts_deck(sc);
  ASSERT_EQ(run_liggghts(dir, 1), 0) << log_tail(dir);
  const auto snaps = ejecta::read_dump(dir / d.dump_files.at(0));
  ASSERT_EQ(snaps.size(), 1u);
  ASSERT_EQ(snaps[0].size(), 1u);
  EXPECT_EQ(snaps[0].step, d.dump_steps[0]);
  EXPECT_EQ(snaps[0].type[0], 2);
  EXPECT_DOUBLE_EQ(snaps[0].radius[0], 0.7e-3);
  const double e_liggghts = snaps[0].vz[0] / 1.0;
  // Ours at the same scene (its own dt, the one the deck carries).
  double e_ours = 0.0;
  RunOptions ro;
  ro.write_snapshots = false;
  ro.on_snapshot = [&](const SnapshotInfo&, const System& s) { e_ours = s.velocity(0).z / 1.0; };
  const SceneResult res = run_scene(sc, ro);
  ASSERT_EQ(res.status, "ok");
  EXPECT_DOUBLE_EQ(res.phases.back().time_step.dt, d.impact.dt);
  // Ours: within 1% of e at its chosen step (~30 steps per contact), the [dem] requirement.
  EXPECT_NEAR(e_ours / e, 1.0, 0.01) << e_ours;
  // LIGGGHTS at the same step: its textbook dashpot, sampled at half-step velocities, loses
  // energy to first order in dt (5.1% low measured here; data/liggghts/README.md: 6-11% at
  // 25-53 steps per contact, e = 0.1). It must be low and within 7%.
  EXPECT_LT(e_liggghts, e);
  EXPECT_NEAR(e_liggghts / e, 1.0, 0.07) << e_liggghts;
  // At a 4x finer step (-var dt_impact) LIGGGHTS converges to the set e (1.2% low measured):
  // within 2%, so the deck's materials and damping carry the scene's e; only LIGGGHTS'
  // discretisation differs.
  char var[64], fine_file[64];
  std::snprintf(var, sizeof var, "-var dt_impact %.10g", d.impact.dt / 4);
  std::snprintf(fine_file, sizeof fine_file, "dump.%08ld.txt",
                std::lround(sc.times_ms[0] * 1e-3 / (d.impact.dt / 4)));  // steps follow the dt
  ASSERT_EQ(run_liggghts(dir, 1, var), 0) << log_tail(dir);
  const auto fine = ejecta::read_dump(dir / fine_file);
  const double e_fine = fine.at(0).vz.at(0);
  EXPECT_NEAR(e_fine / e, 1.0, 0.02) << e_fine;
  EXPECT_GT(e_fine, e_liggghts);
  std::printf("restitution (set %.3g): ours %.5f; LIGGGHTS %.5f at the same dt, %.5f at dt / 4\n",
              e, e_ours, e_liggghts, e_fine);
  std::filesystem::remove_all(dir);
}

TEST(LiggghtsRun, SettledBedPackingMatchesOurs) {
  if (!have_liggghts()) GTEST_SKIP() << "liggghts is not installed";
  // 1500 grains of 2 mm poured and settled in both engines (scenes/liggghts/bed_small.toml).
  const Scene sc = load_scene(kRepo / "scenes/liggghts/bed_small.toml");
  const auto dir = fresh_dir("bed");
  write_liggghts_deck(sc, dir);
  const LiggghtsDeck d = liggghts_deck(sc);
  ASSERT_EQ(run_liggghts(dir, 1), 0) << log_tail(dir);
  EXPECT_TRUE(std::filesystem::exists(dir / kLiggghtsBedRestart));
  const auto snaps = ejecta::read_dump(dir / d.dump_files.at(0));
  ASSERT_EQ(snaps.size(), 1u);
  const ejecta::Snapshot& lig = snaps[0];
  ASSERT_EQ(lig.size(), 1500u);  // every grain inserted, none lost
  double zmax = 0.0, vmax = 0.0;
  for (std::size_t i = 0; i < lig.size(); ++i) {
    EXPECT_EQ(lig.type[i], 1);
    EXPECT_DOUBLE_EQ(lig.radius[i], 2e-3);
    EXPECT_GE(lig.x[i], sc.box.lo.x);
    EXPECT_LE(lig.x[i], sc.box.hi.x);
    EXPECT_GE(lig.z[i], sc.box.lo.z);
    zmax = std::max(zmax, lig.z[i]);
    vmax = std::max(vmax, std::hypot(lig.vx[i], lig.vy[i], lig.vz[i]));
  }
  EXPECT_LT(vmax, sc.bed.settle_speed * 2);  // settled (LIGGGHTS' stop rule is ours)
  const double phi_liggghts = bulk_packing(sc, lig);

  double zmax_ours = 0.0;
  RunOptions ro;
  ro.write_snapshots = false;
  ro.on_snapshot = [&](const SnapshotInfo&, const System& s) {
    for (std::size_t i = 0; i < s.size(); ++i) zmax_ours = std::max(zmax_ours, s.position(i).z);
  };
  const SceneResult res = run_scene(sc, ro);
  ASSERT_EQ(res.status, "ok");
  const double phi_ours = res.settled_packing;
  std::printf("settled packing: LIGGGHTS %.4f, ours %.4f; top grain LIGGGHTS %.4f m, ours %.4f m\n",
              phi_liggghts, phi_ours, zmax, zmax_ours);
  // Two random packings of the same grains under the same pour: the same density within 0.03
  // (the sampled bulk holds ~200 grains; both in the random range 0.55-0.64).
  EXPECT_NEAR(phi_liggghts, phi_ours, 0.03) << "LIGGGHTS " << phi_liggghts << ", ours " << phi_ours;
  EXPECT_GT(phi_liggghts, 0.55);
  EXPECT_LT(phi_liggghts, 0.64);
  EXPECT_GT(phi_ours, 0.55);
  EXPECT_LT(phi_ours, 0.64);
  // The settled beds reach the same height (within a grain diameter).
  EXPECT_NEAR(zmax, zmax_ours, 4e-3) << "LIGGGHTS " << zmax << ", ours " << zmax_ours;
  std::filesystem::remove_all(dir);
}
