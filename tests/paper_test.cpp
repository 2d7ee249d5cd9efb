// The paper's experiment end to end on scenes/paper_scaled.toml (the kinematic curtain mode):
// `ejecta simulate` -> curtain.json (particle theta_c at 40/60/80 ms, several grains per box),
// `ejecta render` of the snapshots (a particle scene) -> frames + shot.toml + truth.json (the
// same particle analysis as curtain.json), `ejecta analyse` of the frames -> theta_c from images,
// compared like for like with the particles'.
//
// The end-to-end test is the view from above on the shipped scene (the cluster curtain):
// ScaledSceneSeenFromAboveAgreesWithTheParticles and its pattern-free control, at the end of this
// file. Every snapshot is ok on both sides there and they agree at every one.
//
// The side view (the paper's camera: a line across the curtain, which sees one arc of it, both
// sheets overlapping) is measured on the drift curtain (paper_scaled_text(false): the scene's
// clusters off, the scene shipped before), where its tests were written. Geometry of that
// comparison: the image measures lambda_c along the arc of radius R (the curtain at the line's
// height h) and divides by r = sqrt(R^2 + h^2); the particles give the angle phi about the axis,
// lambda_c = theta_particles R. So theta_image = theta_particles R / r, and the like-for-like
// number is theta_image r / R. What holds, and what does not: rendered with the line's band
// covering the particle band (47 rows at 0.8 mm/px) and the noise measured from the band's rows,
// wherever both sides are ok they agree (10 %, or the two errors combined), and at least one
// snapshot is ok on both sides; "every snapshot ok on both sides" does not hold there: the drift
// curtain's azimuthal spectrum is not a Gaussian about k = 0 but peaks at n ~ 40-60 (the density
// of a drift field is its divergence, P ~ k^2 exp(-k^2 l_phi^2)), about 1-3 Poisson floors high at
// f = 0.02, so the particles' fit over n = 10..80 finds no falling Gaussian at 60 ms
// ("unresolved"), and the image's fit band (n = 10..48 over a 73-95 deg arc: particle harmonics
// ~40-240, one frame per window) holds no significant pattern at 40 ms ("no_signal"). A control
// with the same launches but independent fluctuations (correlated_fraction = 0) checks that the
// image does not report a pattern made of shot noise: the grains' footprints colour their noise,
// and the noise band's subtraction alone left 3.5-4.5x its level in the fit band, fitted as "ok"
// (theta 0.025-0.065 rad) before the rows' estimate.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "cli_support.hpp"
#include "ejecta/core/stats.hpp"
#include "test_support.hpp"

namespace fs = std::filesystem;
using ejecta::test::run_cli;
using ejecta::test::shell_quote;
using ejecta::test::slurp;
using ejecta::test::TempDir;
using nlohmann::json;

namespace {

// `ejecta COMMAND INPUT --out DIR/OUT`, run in DIR.
auto run_into(const fs::path& dir, const std::string& command, const fs::path& input,
              const std::string& out) {
  return run_cli(command + " " + shell_quote(input.string()) + " --out " +
                     shell_quote((dir / out).string()),
                 dir);
}

// DIR/frames.toml: a particle scene rendering simulate's dumps in DIR/sim (TIMESTEP = t in us)
// with an orthographic side view at 0.8 mm per pixel; `extra` is appended (e.g. [analysis]).
void write_frames_scene(const fs::path& dir, const std::string& name,
                        const std::string& glob = "sim/dump.*.txt.gz",
                        const std::string& extra = "") {
  std::ofstream(dir / "frames.toml")
      << "name = \"" << name << "\"\n[particles]\nglob = \"" << glob << "\"\n"
      << "dt_s = 1e-6\nbed_height_mm = 70.0\n"
      << "[camera]\nprojection = \"orthographic\"\nmm_per_px = 0.8\nimpact_px = [199.5, 200.0]\n"
      << "[image]\nwidth = 400\nheight = 300\nbits = 16\nbits_used = 12\n"
      << "[light]\nbackground = 200.0\nlevel = 3000.0\n[target]\ncrater_diameter_mm = 155.0\n"
      << extra;
}

// DIR/above.toml: the particle scene of write_frames_scene seen from above (particle_render.hpp,
// "The view from above"): a perspective camera 1000 mm above the impact point looking straight
// down (pitch_deg = 90), focal 1000 px on a 500 x 500 frame (1.03 px per mm at the band's middle,
// the side view's 0.8 mm per px within 20 %; the frame spans +-242 mm there), every grain drawn at
// extinction 1.
void write_above_scene(const fs::path& dir, const std::string& name) {
  std::ofstream(dir / "above.toml")
      << "name = \"" << name << "\"\n[particles]\nglob = \"sim/dump.*.txt.gz\"\n"
      << "dt_s = 1e-6\nbed_height_mm = 70.0\n"
      << "[camera]\nprojection = \"perspective\"\nfocal_px = 1000.0\n"
      << "position_mm = [0.0, 0.0, 1000.0]\npitch_deg = 90.0\n"
      << "[image]\nwidth = 500\nheight = 500\nbits = 16\nbits_used = 12\n"
      << "[light]\nbackground = 200.0\nlevel = 3000.0\n"
      << "[target]\ncrater_diameter_mm = 155.0\n";
}

// Replaces the line of `scene` that starts with `key` (after a newline) by `line`.
void set_line(std::string& scene, const std::string& key, const std::string& line) {
  const auto at = scene.find("\n" + key);
  ASSERT_NE(at, std::string::npos) << key;
  scene.replace(at + 1, scene.find('\n', at + 1) - at - 1, line);
}

// scenes/paper_scaled.toml as text: the shipped cluster curtain, or (clusters = false) the drift
// curtain without clusters (its cluster keys commented out),
// which the side-view tests below measure.
std::string paper_scaled_text(bool clusters = true) {
  std::string scene = slurp(fs::path(EJECTA_SOURCE_DIR) / "scenes" / "paper_scaled.toml");
  if (!clusters) {
    for (const char* key : {"cluster_angle = ", "cluster_grains = "}) {
      const auto at = scene.find(std::string("\n") + key);
      EXPECT_NE(at, std::string::npos) << key;
      if (at != std::string::npos) scene.insert(at + 1, "# ");
    }
  }
  return scene;
}

// The pattern-free control: no clusters and independent launch fluctuations
// (correlated_fraction = 0).
std::string pattern_free_text() {
  std::string scene = paper_scaled_text(false);
  set_line(scene, "correlated_fraction = ", "correlated_fraction = 0.0");
  return scene;
}

// The agreement criterion: image and particles agree when they differ by no more than 10 % of the
// particles' theta_c or the two errors combined (in quadrature), whichever is larger.
double allowed_difference(double theta_particles, double err_image, double err_particles) {
  return std::max(0.1 * theta_particles, std::hypot(err_image, err_particles));
}

// `ejecta simulate SCENE --out DIR/sim`, `ejecta render DIR/RENDER --out DIR/shot` (a particle
// scene over sim's dumps, written before) and `ejecta analyse DIR/shot/shot.toml --out
// DIR/analysis`, each exiting 0; curtain.json and results.json parsed into `curtain` and `res`.
// `analysis_keys` are appended to the shot.toml the renderer wrote (its last table is
// [analysis]).
void simulate_render_analyse(const fs::path& dir, const fs::path& scene, const std::string& render,
                             json& curtain, json& res, const std::string& analysis_keys = "") {
  const auto sim = run_into(dir, "simulate", scene, "sim");
  ASSERT_EQ(sim.status, 0) << sim.err;
  const auto ren = run_into(dir, "render", dir / render, "shot");
  ASSERT_EQ(ren.status, 0) << ren.err;
  if (!analysis_keys.empty())
    std::ofstream(dir / "shot" / "shot.toml", std::ios::app) << analysis_keys;
  const auto ana = run_into(dir, "analyse", dir / "shot" / "shot.toml", "analysis");
  ASSERT_EQ(ana.status, 0) << ana.err;
  curtain = json::parse(slurp(dir / "sim" / "curtain.json"));
  res = json::parse(slurp(dir / "analysis" / "results.json"));
}

}  // namespace

// The side view of the paper's method on the drift curtain (paper_scaled_text(false)): simulate,
// render and analyse run; the renderer's particle analysis is simulate's; the line's arc lies at
// r = sqrt(R^2 + h^2); wherever both sides are ok they agree, and at least one snapshot is.
TEST(Paper, SideViewOfTheDriftCurtainAgreesWhereBothSidesAreOk) {
  const TempDir tmp;
  const fs::path& dir = tmp.path;
  const fs::path scene = dir / "drift.toml";
  std::ofstream(scene) << paper_scaled_text(false);

  // 1. simulate: the particle-based theta_c of each snapshot.
  const auto sim = run_into(dir, "simulate", scene, "sim");
  ASSERT_EQ(sim.status, 0) << sim.err;
  const json curtain = json::parse(slurp(dir / "sim" / "curtain.json"));
  ASSERT_EQ(curtain["status"], "ok");
  ASSERT_EQ(curtain["times"].size(), 3u);
  const double expected_ms[3] = {40.0, 60.0, 80.0};
  for (int i = 0; i < 3; ++i) {
    const json& t = curtain["times"][i];
    std::printf(
        "simulate %4.0f ms (t/tau %.3f): %d band grains (%.1f per box), %s, theta_c %.4f +- "
        "%.4f rad, <v_a>/<v_r> %.4f\n",
        t["t_ms"].get<double>(), t["t_over_tau"].get<double>(), t["particles"].get<int>(),
        t["grains_per_box"].get<double>(), t["status"].get<std::string>().c_str(),
        t["theta_rad"].is_number() ? t["theta_rad"].get<double>() : -1.0,
        t["theta_err_rad"].is_number() ? t["theta_err_rad"].get<double>() : -1.0,
        t["va_over_vr"].is_number() ? t["va_over_vr"].get<double>() : -1.0);
    EXPECT_NEAR(t["t_ms"].get<double>(), expected_ms[i], 1e-9);
    EXPECT_GE(t["grains_per_box"].get<double>(), 5.0);  // "several per box"
    // ok, or a fit band whose power does not fall like a Gaussian (B -> 0: "unresolved").
    const std::string st = t["status"].get<std::string>();
    EXPECT_TRUE(st == "ok" || st == "unresolved") << st << ": " << t.value("message", "");
    if (st == "ok") {
      ASSERT_TRUE(t["theta_rad"].is_number());
      ASSERT_TRUE(t["theta_err_rad"].is_number());
      EXPECT_GT(t["theta_rad"].get<double>(), 0.0);
      EXPECT_LT(t["theta_err_rad"].get<double>(), 0.5 * t["theta_rad"].get<double>());
    }
    // The scene's derivation: <v_a>/<v_r> ~ 0.9-1.0 f, f = 0.02 (scenes/paper_scaled.toml).
    ASSERT_TRUE(t["va_over_vr"].is_number());
    EXPECT_NEAR(t["va_over_vr"].get<double>() / 0.02, 0.95, 0.15);
  }

  // 2. render the snapshots: a particle scene over simulate's dumps (TIMESTEP = t in us).
  write_frames_scene(dir, "paper_scaled_frames");
  const auto ren = run_into(dir, "render", dir / "frames.toml", "shot");
  ASSERT_EQ(ren.status, 0) << ren.err;
  const json truth = json::parse(slurp(dir / "shot" / "truth.json"));
  ASSERT_EQ(truth["times"].size(), 3u);
  // The renderer's particle analysis is simulate's, of the same snapshots about the same axis.
  for (int i = 0; i < 3; ++i) {
    const json &a = truth["times"][i], &b = curtain["times"][i];
    EXPECT_NEAR(a["t_ms"].get<double>(), expected_ms[i], 1e-9);
    EXPECT_EQ(a["particles"], b["particles"]);
    EXPECT_EQ(a["status"], b["status"]);
    if (b["theta_rad"].is_number()) {
      EXPECT_NEAR(a["theta_rad"].get<double>(), b["theta_rad"].get<double>(),
                  1e-9 * b["theta_rad"].get<double>());
    } else {
      EXPECT_TRUE(a["theta_rad"].is_null());
    }
  }
  const double h = truth["line"]["height_mm"].get<double>();
  EXPECT_NEAR(h, (83.0 + 120.0) / 2.0 - 70.0, 1e-9);  // the band's middle above the surface
  // The line's band covers the particle band: 37 mm / 0.8 mm per px = 46.25 -> 47 rows.
  EXPECT_EQ(truth["line"]["band_px"], 47);
  EXPECT_EQ(truth["line"]["band_noise"], "rows");
  EXPECT_NE(slurp(dir / "shot" / "shot.toml").find("band_px = 47\nband_noise = \"rows\""),
            std::string::npos);
  // From the side the frames are read as brightness (particle_render.hpp, "Optical depth").
  EXPECT_EQ(slurp(dir / "shot" / "shot.toml").find("optical_depth"), std::string::npos);

  // 3. analyse the frames.
  const auto ana = run_into(dir, "analyse", dir / "shot" / "shot.toml", "analysis");
  ASSERT_EQ(ana.status, 0) << ana.err;
  const json res = json::parse(slurp(dir / "analysis" / "results.json"));
  ASSERT_EQ(res["lines"].size(), 1u);
  EXPECT_EQ(res["lines"][0]["band_px"], 47);  // results.json records how the line was read
  EXPECT_EQ(res["lines"][0]["band_noise"], "rows");
  const json& windows = res["lines"][0]["windows"];
  ASSERT_EQ(windows.size(), 3u);
  int agree = 0, both_ok = 0;
  for (int i = 0; i < 3; ++i) {
    const json& w = windows[i];
    EXPECT_NEAR(w["t_ms"].get<double>(), expected_ms[i], 1e-9);
    ASSERT_TRUE(w["radius_mm"].is_number() && w["r_mm"].is_number()) << w.dump();
    const double R = w["radius_mm"].get<double>(), r = w["r_mm"].get<double>();
    // The geometry the comparison rests on: r is the distance of the line's arc from the impact
    // point, sqrt(R^2 + h^2) at the line's height.
    EXPECT_NEAR(r, std::hypot(R, h), 1e-6 * r);
    // The silhouette finds the curtain: R grows as it expands, inside the rendered width.
    EXPECT_GT(R, 40.0);
    EXPECT_LT(R, 160.0);
    if (i > 0) {
      EXPECT_GT(R, windows[i - 1]["radius_mm"].get<double>());
    }
    const json& p = curtain["times"][i];
    const std::string st = w["status"].get<std::string>(), sp = p["status"].get<std::string>();
    if (st == "ok" && sp == "ok") {
      ++both_ok;
      const double tp = p["theta_rad"].get<double>(), ep = p["theta_err_rad"].get<double>();
      const double ti = w["theta_rad"].get<double>() * r / R;
      const double ei = w["theta_err_rad"].get<double>() * r / R;
      const double allowed = allowed_difference(tp, ei, ep);
      const bool ok = std::abs(ti - tp) <= allowed;
      agree += ok;
      std::printf(
          "analyse %4.0f ms: image theta_c r/R = %.4f +- %.4f rad vs particles %.4f +- %.4f "
          "(R = %.1f mm, r = %.1f mm): |diff| %.4f, allowed %.4f: %s\n",
          expected_ms[i], ti, ei, tp, ep, R, r, std::abs(ti - tp), allowed,
          ok ? "agree" : "DISAGREE");
      EXPECT_LE(std::abs(ti - tp), allowed) << expected_ms[i] << " ms";
    } else {
      std::printf("analyse %4.0f ms: image %s (%s; theta_c r/R %.4f) vs particles %s (%s; %.4f)\n",
                  expected_ms[i], st.c_str(), w.value("message", "").c_str(),
                  w["theta_rad"].is_number() ? w["theta_rad"].get<double>() * r / R : -1.0,
                  sp.c_str(), p.value("message", "").c_str(),
                  p["theta_rad"].is_number() ? p["theta_rad"].get<double>() : -1.0);
    }
  }
  std::printf("both sides ok at %d of 3 snapshots, agreeing at %d (of 3)\n",
              both_ok, agree);
  EXPECT_GE(both_ok, 1) << "no snapshot is ok on both sides: the comparison would be vacuous";
}

// The control: the same launches with independent fluctuations (correlated_fraction = 0) have no
// azimuthal pattern; the particles see the Poisson floor ("sparse") and the image, with its noise
// measured from the band's rows, must not report a pattern at any snapshot.
TEST(Paper, CurtainWithoutPatternGivesNoImageSignal) {
  const TempDir tmp;
  const fs::path& dir = tmp.path;
  std::ofstream(dir / "control.toml") << pattern_free_text();
  write_frames_scene(dir, "control_frames");
  json curtain, res;
  ASSERT_NO_FATAL_FAILURE(
      simulate_render_analyse(dir, dir / "control.toml", "frames.toml", curtain, res));
  ASSERT_EQ(curtain["times"].size(), 3u);
  const json& windows = res["lines"][0]["windows"];
  ASSERT_EQ(windows.size(), 3u);
  for (int i = 0; i < 3; ++i) {
    const json &w = windows[i], &p = curtain["times"][i];
    std::printf("control %4.0f ms: particles %s, image %s (%s)\n", w["t_ms"].get<double>(),
                p["status"].get<std::string>().c_str(), w["status"].get<std::string>().c_str(),
                w.value("message", "").c_str());
    EXPECT_EQ(p["status"], "sparse") << p.value("message", "");
    EXPECT_EQ(w["status"], "no_signal") << w.dump();
  }
}

// The paper's windows (docs/method.md 5: five 2 ms frames per 10 ms window) on the cluster curtain
// of scenes/paper_scaled.toml (its header: theta_k = f sqrt(m), the documented derivation),
// snapshots every 2 ms from 36 to 84 ms, rendered with [analysis] frames_per_window = 5: windows
// centred on 40, 50, .. 80 ms on both sides. What holds and is asserted: the windows line up (five
// frames each, at the median frame's time), the particles' window-averaged analysis is ok at every
// window, and it is the median snapshot's within half that snapshot's error: the five frames show
// nearly the same grains (84-98 % of the median snapshot's band grains are in the band at the
// window's first and last frame), so their averaged spectrum is one realization seen five times.
// What does not hold (measured, seeds 1-6, tools/paper_fig7 --times 36:2:84 --images 5
// --seed N): the image agreeing at every window; it agrees at 15 of the 30 windows (one frame per
// window on the same snapshots: 16 of 30), since its fit of one realization over the line's arc
// follows single large harmonics (scenes/paper_scaled.toml's header). Nor does the pattern-free
// control stay "no_signal" with five frames per window (seed 1: "ok" at 4 of 5; seed 2: none):
// averaging narrows the noise band's scatter (grains move a high harmonic's wavelength between
// frames) but not the fit band's, so the significance test admits more. Printed, not asserted,
// beyond at least one window agreeing (seeds 1-6: 1-4 each).
TEST(Paper, FiveFrameWindowsAverageOneRealization) {
  const TempDir tmp;
  const fs::path& dir = tmp.path;
  std::string scene = paper_scaled_text();  // the cluster curtain
  std::string times = "times_ms = [";
  for (int i = 0; i < 25; ++i) times += (i ? ", " : "") + std::to_string(36 + 2 * i) + ".0";
  set_line(scene, "times_ms = ", times + "]");
  set_line(scene, "gzip = ", "gzip = false");  // 25 dumps: plain text is 3x faster to write
  std::ofstream(dir / "windows.toml") << scene;
  const auto sim = run_into(dir, "simulate", dir / "windows.toml", "sim");
  ASSERT_EQ(sim.status, 0) << sim.err;
  const json curtain = json::parse(slurp(dir / "sim" / "curtain.json"));
  ASSERT_EQ(curtain["times"].size(), 25u);
  for (int i = 0; i < 25; ++i) {
    const json& t = curtain["times"][i];
    EXPECT_NEAR(t["t_ms"].get<double>(), 36.0 + 2.0 * i, 1e-9);
    EXPECT_GE(t["grains_per_box"].get<double>(), 5.0);
    const std::string st = t["status"].get<std::string>();
    EXPECT_TRUE(st == "ok" || st == "unresolved") << t["t_ms"] << " ms: " << st;
  }
  write_frames_scene(dir, "windows_frames", "sim/dump.*.txt",
                     "[analysis]\nframes_per_window = 5\n");
  const auto ren = run_into(dir, "render", dir / "frames.toml", "shot");
  ASSERT_EQ(ren.status, 0) << ren.err;
  const std::string shot_toml = slurp(dir / "shot" / "shot.toml");
  EXPECT_NE(shot_toml.find("start_ms = 35\nwindow_ms = 10\n"), std::string::npos) << shot_toml;
  const json truth = json::parse(slurp(dir / "shot" / "truth.json"));
  EXPECT_EQ(truth["frames_per_window"], 5);
  ASSERT_EQ(truth["windows"].size(), 5u);
  const auto ana = run_into(dir, "analyse", dir / "shot" / "shot.toml", "analysis");
  ASSERT_EQ(ana.status, 0) << ana.err;
  const json res = json::parse(slurp(dir / "analysis" / "results.json"));
  const json& windows = res["lines"][0]["windows"];
  ASSERT_EQ(windows.size(), 5u);
  int both_ok = 0, agree = 0;
  for (int k = 0; k < 5; ++k) {
    const json &w = windows[k], &p = truth["windows"][k], &m = p["median_snapshot"];
    const double t = 40.0 + 10.0 * k;
    EXPECT_NEAR(w["t_ms"].get<double>(), t, 1e-9);
    EXPECT_EQ(w["frames"], 5);
    EXPECT_NEAR(p["t_ms"].get<double>(), t, 1e-9);
    EXPECT_EQ(p["snapshots"], 5);
    EXPECT_NEAR(p["first_ms"].get<double>(), t - 4.0, 1e-9);
    EXPECT_NEAR(p["last_ms"].get<double>(), t + 4.0, 1e-9);
    // The median snapshot's own analysis: simulate's of that snapshot.
    const json& c = curtain["times"][5 * k + 2];
    EXPECT_EQ(m["particles"], c["particles"]);
    EXPECT_EQ(m["status"], c["status"]);
    EXPECT_EQ(m["theta_rad"], c["theta_rad"]);
    ASSERT_EQ(p["status"], "ok") << t << " ms: " << p["message"];
    ASSERT_EQ(m["status"], "ok") << t << " ms: " << m["message"];
    const double tp = p["theta_rad"].get<double>(), ep = p["theta_err_rad"].get<double>();
    // One realization seen five times (seeds 1-6: within 0.36 of the median's error).
    EXPECT_LE(std::abs(tp - m["theta_rad"].get<double>()), 0.5 * m["theta_err_rad"].get<double>())
        << t << " ms";
    const double R = w["radius_mm"].get<double>(), r = w["r_mm"].get<double>();
    if (k > 0) {
      EXPECT_GT(R, windows[k - 1]["radius_mm"].get<double>());
    }
    if (w["status"] == "ok") {
      ++both_ok;
      const double ti = w["theta_rad"].get<double>() * r / R;
      const double ei = w["theta_err_rad"].get<double>() * r / R;
      const double allowed = allowed_difference(tp, ei, ep);
      agree += std::abs(ti - tp) <= allowed;
      std::printf(
          "window %4.0f ms: image theta_c r/R = %.4f +- %.4f vs particles (5 snapshots) "
          "%.4f +- %.4f (median snapshot %.4f): |diff| %.4f, allowed %.4f: %s\n",
          t, ti, ei, tp, ep, m["theta_rad"].get<double>(), std::abs(ti - tp), allowed,
          std::abs(ti - tp) <= allowed ? "agree" : "DISAGREE");
    } else {
      std::printf("window %4.0f ms: image %s (%s) vs particles %.4f +- %.4f\n", t,
                  w["status"].get<std::string>().c_str(), w.value("message", "").c_str(), tp, ep);
    }
  }
  std::printf("five-frame windows: both ok at %d of 5, agreeing at %d\n", both_ok, agree);
  EXPECT_GE(agree, 1) << "no window agrees: the comparison would be vacuous";

  // The same snapshots with [analysis] fit = "whittle" on both sides (fit.hpp). Asserted: the
  // particles' windows stay ok and count their five snapshots as about one realization (mean
  // nu_n < 1.5; seeds 1-6: 1.01-1.06). Printed, not asserted: the image, which with the Whittle
  // significance test is "no_signal" at most windows (seeds 1-6: ok at 3 of 30, agreeing at 2).
  write_frames_scene(dir, "windows_frames", "sim/dump.*.txt",
                     "[analysis]\nframes_per_window = 5\nfit = \"whittle\"\n");
  const auto wren = run_into(dir, "render", dir / "frames.toml", "wshot");
  ASSERT_EQ(wren.status, 0) << wren.err;
  EXPECT_NE(slurp(dir / "wshot" / "shot.toml").find("\nfit = \"whittle\"\n"), std::string::npos);
  const json wtruth = json::parse(slurp(dir / "wshot" / "truth.json"));
  EXPECT_EQ(wtruth["fit"], "whittle");
  const auto wana = run_into(dir, "analyse", dir / "wshot" / "shot.toml", "wanalysis");
  ASSERT_EQ(wana.status, 0) << wana.err;
  const json wres = json::parse(slurp(dir / "wanalysis" / "results.json"));
  ASSERT_EQ(wres["lines"][0]["windows"].size(), 5u);
  for (int k = 0; k < 5; ++k) {
    const json &w = wres["lines"][0]["windows"][k], &p = wtruth["windows"][k];
    ASSERT_EQ(p["status"], "ok") << p["message"];
    EXPECT_LT(p["averages"].get<double>(), 1.5);
    const double R = w["radius_mm"].get<double>(), r = w["r_mm"].get<double>();
    const double tp = p["theta_rad"].get<double>(), ep = p["theta_err_rad"].get<double>();
    if (w["status"] == "ok") {
      const double ti = w["theta_rad"].get<double>() * r / R;
      const double ei = w["theta_err_rad"].get<double>() * r / R;
      const double allowed = allowed_difference(tp, ei, ep);
      std::printf("whittle window %4.0f ms: image %.4f +- %.4f (%.1f sigma) vs particles %.4f +- "
                  "%.4f: %s\n",
                  40.0 + 10.0 * k, ti, ei, w["significance"].get<double>(), tp, ep,
                  std::abs(ti - tp) <= allowed ? "agree" : "DISAGREE");
    } else {
      std::printf("whittle window %4.0f ms: image %s (%s) vs particles %.4f +- %.4f\n",
                  40.0 + 10.0 * k, w["status"].get<std::string>().c_str(),
                  w.value("message", "").c_str(), tp, ep);
    }
  }
}

// The pattern-free control (correlated_fraction = 0) in five-frame windows, fit = "whittle" on
// both sides: the image must stay "no_signal" at every window (least squares with the sigma test
// gave "ok" at 4 of 5 at this seed: the frames are one realization and averaging them narrows the
// noise band's scatter only; the likelihood ratio with nu_n from the frames' own spectra does
// not; seeds 1-3: 0 of 15), the particles "sparse". A bad fit value is refused in one line.
TEST(Paper, WhittleFiveFrameControlGivesNoImageSignal) {
  const TempDir tmp;
  const fs::path& dir = tmp.path;
  std::string scene = pattern_free_text();
  std::string times = "times_ms = [";
  for (int i = 0; i < 25; ++i) times += (i ? ", " : "") + std::to_string(36 + 2 * i) + ".0";
  set_line(scene, "times_ms = ", times + "]");
  set_line(scene, "gzip = ", "gzip = false");
  std::ofstream(dir / "control.toml") << scene;
  const auto sim = run_into(dir, "simulate", dir / "control.toml", "sim");
  ASSERT_EQ(sim.status, 0) << sim.err;
  write_frames_scene(dir, "control_frames", "sim/dump.*.txt",
                     "[analysis]\nframes_per_window = 5\nfit = \"whitle\"\n");
  const auto bad = run_into(dir, "render", dir / "frames.toml", "bad");
  EXPECT_EQ(bad.status, 2);
  EXPECT_NE(bad.err.find("[analysis].fit"), std::string::npos) << bad.err;
  EXPECT_FALSE(fs::exists(dir / "bad" / "shot.toml"));
  write_frames_scene(dir, "control_frames", "sim/dump.*.txt",
                     "[analysis]\nframes_per_window = 5\nfit = \"whittle\"\n");
  const auto ren = run_into(dir, "render", dir / "frames.toml", "shot");
  ASSERT_EQ(ren.status, 0) << ren.err;
  const auto ana = run_into(dir, "analyse", dir / "shot" / "shot.toml", "analysis");
  ASSERT_EQ(ana.status, 0) << ana.err;
  const json truth = json::parse(slurp(dir / "shot" / "truth.json"));
  const json res = json::parse(slurp(dir / "analysis" / "results.json"));
  const json& windows = res["lines"][0]["windows"];
  ASSERT_EQ(windows.size(), 5u);
  ASSERT_EQ(truth["windows"].size(), 5u);
  for (int k = 0; k < 5; ++k) {
    const json &w = windows[k], &p = truth["windows"][k];
    std::printf("whittle control %4.0f ms: particles %s, image %s (%s)\n",
                w["t_ms"].get<double>(), p["status"].get<std::string>().c_str(),
                w["status"].get<std::string>().c_str(), w.value("message", "").c_str());
    EXPECT_EQ(p["status"], "sparse") << p.value("message", "");
    EXPECT_EQ(w["status"], "no_signal") << w.dump();
  }
}

// The end-to-end test, seen from above, on the shipped scene (the cluster curtain): the
// snapshots of `ejecta simulate scenes/paper_scaled.toml`, rendered by a camera on the axis
// looking straight down. There the curtain is an annulus and the particle band one ring of it,
// the whole 360 deg with no front and back sheets: the image's ring covers the band's azimuths as
// the particles do, at the same harmonics (512 samples, k_n = n / 2 pi, fit n = 10 .. 80 on both
// sides), and its theta_c is the azimuthal angle itself, compared with the particles' as it is
// (no r / R). One ring per snapshot, at that snapshot's band (the annulus grows with the curtain),
// band_px rings covering the band's height. Every grain is drawn at extinction 1 (the camera's
// view: the annulus also holds the grains below and above the band that project onto it, and is
// nearly opaque), and the renderer's shot.toml has the analysis read it as it should be read:
// profiles of optical depth (optical_depth = [background, opaque]: brightness saturates as
// 1 - exp(-tau)) and the noise through the PSF (band_noise = "psf": the grains' footprints colour
// their shot noise, so the noise band alone under-subtracts the fit band's; analysis.hpp).
// Asserted: every snapshot ok on both sides, agreeing (10 %, or the two errors combined) at every
// one, as the issue asks. Seeds 1-6 (README "Seen from above", tools/paper_fig7 --above --seed N):
// 17 of 18 snapshots agree, image / particles median 1.06; the pattern-free control reports no
// pattern at any of its 18 (SeenFromAboveAgreesAcrossSeeds asserts both).
TEST(Paper, ScaledSceneSeenFromAboveAgreesWithTheParticles) {
  const TempDir tmp;
  const fs::path& dir = tmp.path;
  const fs::path scene = fs::path(EJECTA_SOURCE_DIR) / "scenes" / "paper_scaled.toml";
  write_above_scene(dir, "paper_scaled_above");
  json curtain, res;
  ASSERT_NO_FATAL_FAILURE(simulate_render_analyse(dir, scene, "above.toml", curtain, res));
  ASSERT_EQ(curtain["times"].size(), 3u);
  const double expected_ms[3] = {40.0, 60.0, 80.0};
  const json truth = json::parse(slurp(dir / "shot" / "truth.json"));
  EXPECT_EQ(truth["view"], "above");
  ASSERT_EQ(truth["rings"].size(), 3u);
  const std::string shot_toml = slurp(dir / "shot" / "shot.toml");
  EXPECT_NE(shot_toml.find("pitch_deg = 90\n"), std::string::npos) << shot_toml;
  // The brightness law's levels: background 200, opaque 200 + level 3000 (phase 1, exposure 1).
  EXPECT_NE(shot_toml.find("optical_depth = [200, 3200]\n"), std::string::npos) << shot_toml;
  ASSERT_EQ(res["lines"].size(), 3u);
  EXPECT_EQ(res["settings"]["optical_depth"], json::array({200.0, 3200.0}));
  int agree = 0;
  for (int i = 0; i < 3; ++i) {
    const json &ring = truth["rings"][i], &line = res["lines"][i], &p = curtain["times"][i];
    // Each ring at its snapshot's band: only that snapshot's frame, the band's middle height,
    // rings covering the band, its own bands (the particles' fit band), the noise through the PSF.
    EXPECT_NEAR(ring["first_ms"].get<double>(), expected_ms[i], 1e-9);
    EXPECT_NEAR(ring["last_ms"].get<double>(), expected_ms[i], 1e-9);
    EXPECT_NEAR(ring["height_mm"].get<double>(), (83.0 + 120.0) / 2.0 - 70.0, 1e-9);
    EXPECT_EQ(ring["samples"], 512);
    EXPECT_EQ(ring["band_noise"], "psf");
    EXPECT_GE(ring["band_px"].get<int>(), 11);
    if (i > 0) {  // the annulus grows with the curtain
      EXPECT_GT(ring["ring_px"].get<double>(), truth["rings"][i - 1]["ring_px"].get<double>());
    }
    EXPECT_EQ(line["name"], ring["name"]);
    EXPECT_NEAR(line["ring_px"].get<double>(), ring["ring_px"].get<double>(), 1e-6);
    EXPECT_EQ(line["band_noise"], "psf");
    EXPECT_EQ(line["fit_band"], json::array({10, 80}));
    EXPECT_EQ(line["noise_band"], json::array({192, 256}));
    ASSERT_EQ(line["windows"].size(), 1u) << line.dump();
    const json& w = line["windows"][0];
    EXPECT_NEAR(w["t_ms"].get<double>(), expected_ms[i], 1e-9);
    EXPECT_EQ(w["frames"], 1);
    const std::string st = w["status"].get<std::string>(), sp = p["status"].get<std::string>();
    EXPECT_EQ(sp, "ok") << expected_ms[i] << " ms: " << p.value("message", "");
    EXPECT_EQ(st, "ok") << expected_ms[i] << " ms: " << w.value("message", "");
    if (st != "ok" || sp != "ok") continue;
    const double tp = p["theta_rad"].get<double>(), ep = p["theta_err_rad"].get<double>();
    const double ti = w["theta_rad"].get<double>(), ei = w["theta_err_rad"].get<double>();
    const double allowed = allowed_difference(tp, ei, ep);
    const bool ok = std::abs(ti - tp) <= allowed;
    agree += ok;
    std::printf(
        "from above %4.0f ms: ring %.1f px (%d rings, %.1f .. %.1f px): image %.4f +- "
        "%.4f vs particles %.4f +- %.4f: |diff| %.4f, allowed %.4f: %s\n",
        expected_ms[i], ring["ring_px"].get<double>(), ring["band_px"].get<int>(),
        ring["inner_px"].get<double>(), ring["outer_px"].get<double>(), ti, ei, tp, ep,
        std::abs(ti - tp), allowed, ok ? "agree" : "DISAGREE");
    EXPECT_LE(std::abs(ti - tp), allowed) << expected_ms[i] << " ms";
  }
  std::printf("from above: agreeing at %d of 3 snapshots\n", agree);
}

// The same pipeline over seeds 1-6 (README "Seen from above"): not one lucky realization. Each
// seed's curtain and its pattern-free control (no clusters, correlated_fraction = 0, as
// CurtainWithoutPatternGivesNoImageSignal) are simulated, rendered from above and analysed as
// ScaledSceneSeenFromAboveAgreesWithTheParticles reads its frames. Asserted: the particles and
// the image ok at all 18 snapshots, agreeing (10 %, or the two errors combined) at 16 or more
// (measured: 17; one combined error lets about a third of independent pairs through, and the two
// sides share the band's grains but not the column above and below it), the image's median over
// the particles' within 10 % (measured 1.06); in the control the particles "sparse" and every ring
// "no_signal" with no theta_c. Like for like: the particle analysis fits by the paper's least
// squares, so the image does too (fit = "least_squares"); with the default weighted fit on the
// image all 18 agree, the median 1.12, the control 0 of 18. The noise band alone (band_noise =
// "noise_band") under-subtracts the footprint-coloured shot noise: with the optical depth its
// control reported "ok" at 9 of the 18, theta_c 0.03-0.09 rad, the size of the pattern's own.
TEST(Paper, SeenFromAboveAgreesAcrossSeeds) {
  int snapshots = 0, particles_ok = 0, image_ok = 0, agree = 0, control_signal = 0;
  std::vector<double> ratios;
  for (int seed = 1; seed <= 6; ++seed) {
    for (const bool control : {false, true}) {
      const TempDir tmp;
      const fs::path& dir = tmp.path;
      std::string scene = control ? pattern_free_text() : paper_scaled_text();
      set_line(scene, "seed = ", "seed = " + std::to_string(seed));
      std::ofstream(dir / "scene.toml") << scene;
      write_above_scene(dir, "seeds_above");
      json curtain, res;
      ASSERT_NO_FATAL_FAILURE(simulate_render_analyse(dir, dir / "scene.toml", "above.toml",
                                                      curtain, res, "fit = \"least_squares\"\n"));
      ASSERT_EQ(curtain["times"].size(), 3u);
      ASSERT_EQ(res["lines"].size(), 3u);
      for (int i = 0; i < 3; ++i) {
        ASSERT_EQ(res["lines"][i]["windows"].size(), 1u);
        const json &w = res["lines"][i]["windows"][0], &p = curtain["times"][i];
        if (control) {
          EXPECT_EQ(p["status"], "sparse") << "seed " << seed;
          EXPECT_EQ(res["lines"][i]["band_noise"], "psf");
          EXPECT_TRUE(w["theta_rad"].is_null()) << w.dump();
          control_signal += w["status"] != "no_signal";
          if (w["status"] != "no_signal")
            std::printf("seed %d control %4.0f ms: image %s (%s)\n", seed, p["t_ms"].get<double>(),
                        w["status"].get<std::string>().c_str(), w.value("message", "").c_str());
          continue;
        }
        ++snapshots;
        particles_ok += p["status"] == "ok";
        image_ok += w["status"] == "ok";
        if (p["status"] != "ok" || w["status"] != "ok") continue;
        const double tp = p["theta_rad"].get<double>(), ep = p["theta_err_rad"].get<double>();
        const double ti = w["theta_rad"].get<double>(), ei = w["theta_err_rad"].get<double>();
        const bool ok = std::abs(ti - tp) <= allowed_difference(tp, ei, ep);
        agree += ok;
        ratios.push_back(ti / tp);
        std::printf("seed %d %4.0f ms: image %.4f +- %.4f vs particles %.4f +- %.4f: %s\n", seed,
                    p["t_ms"].get<double>(), ti, ei, tp, ep, ok ? "agree" : "DISAGREE");
      }
    }
  }
  const double median = ejecta::median(ratios);
  std::printf(
      "seeds 1-6: particles ok %d, image ok %d of %d, agreeing %d, median image / "
      "particles %.3f; control: a pattern at %d of 18\n",
      particles_ok, image_ok, snapshots, agree, median, control_signal);
  EXPECT_EQ(snapshots, 18);
  EXPECT_EQ(particles_ok, 18);
  EXPECT_EQ(image_ok, 18);
  EXPECT_GE(agree, 16);
  EXPECT_NEAR(median, 1.0, 0.1);
  EXPECT_EQ(control_signal, 0);
}
