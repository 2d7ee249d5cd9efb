// The reports: each page holds its table's numbers as formatted from the JSON the run wrote,
// never "NaN", is self-contained (no external src or href; the batch page links only to its
// shots' pages, relative), and every <img> is a data URI that decodes to a PNG. Inputs: the
// shipped synthetic shot (data_synthetic/default, rendered by `ejecta render
// scenes/synthetic/default.toml`, 32 frames 256 px wide, true theta_c in its truth.json) analysed
// with diagnostics and in a two-shot batch with a failing third; hand-made results.json and
// summary.json with failed windows (null numbers); particle dumps of a known azimuthal pattern
// (two snapshots of ~10k grains, built here), analysed as `ejecta particles` does.
#include "ejecta/report/report.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
#include <set>
#include <sstream>

#include <opencv2/imgcodecs.hpp>

#include "cli_support.hpp"
#include "ejecta/analysis/analysis.hpp"
#include "ejecta/analysis/particles.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/core/progress.hpp"
#include "ejecta/io/batch.hpp"
#include "ejecta/io/io.hpp"

namespace fs = std::filesystem;
using json = nlohmann::json;
using namespace ejecta;
using ejecta::test::slurp;

namespace {

fs::path scratch(const std::string& name) {
  const fs::path dir =
      fs::temp_directory_path() / ("ejecta-report-test-" + std::to_string(getpid())) / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

std::string base64_decode(const std::string& in) {
  auto value = [](char c) -> int {
    if (c >= 'A' && c <= 'Z') return c - 'A';
    if (c >= 'a' && c <= 'z') return c - 'a' + 26;
    if (c >= '0' && c <= '9') return c - '0' + 52;
    if (c == '+') return 62;
    if (c == '/') return 63;
    return -1;
  };
  std::string out;
  unsigned buf = 0;
  int bits = 0;
  for (char c : in) {
    const int v = value(c);
    if (v < 0) break;  // '=' padding
    buf = (buf << 6) | static_cast<unsigned>(v);
    bits += 6;
    if (bits >= 8) {
      bits -= 8;
      out += static_cast<char>((buf >> bits) & 0xFF);
    }
  }
  return out;
}

constexpr const char* kUriPrefix = "src=\"data:image/png;base64,";

// The embedded images' base64 payloads, in page order (plain scanning: std::regex recurses per
// character and overflows the stack on a megabyte of base64).
std::vector<std::string> data_uris(const std::string& html) {
  std::vector<std::string> out;
  const std::string prefix = kUriPrefix;
  for (std::size_t i = html.find(prefix); i != std::string::npos; i = html.find(prefix, i)) {
    i += prefix.size();
    const std::size_t end = html.find('"', i);
    out.push_back(html.substr(i, end - i));
  }
  return out;
}

// The page's text without the images' base64 (which may spell anything, "nan" included).
std::string without_data_uris(const std::string& html) {
  std::string out;
  const std::string prefix = kUriPrefix;
  std::size_t from = 0;
  for (std::size_t i = html.find(prefix); i != std::string::npos; i = html.find(prefix, from)) {
    out += html.substr(from, i + prefix.size() - from);
    from = html.find('"', i + prefix.size());
  }
  return out + html.substr(from);
}

// Every data URI in the page decodes to a non-empty image; returns how many there were.
int check_images(const std::string& html) {
  int count = 0;
  for (const std::string& uri : data_uris(html)) {
    const std::string bytes = base64_decode(uri);
    const cv::Mat img =
        cv::imdecode(std::vector<uchar>(bytes.begin(), bytes.end()), cv::IMREAD_COLOR);
    EXPECT_FALSE(img.empty()) << "image " << count << " does not decode";
    ++count;
  }
  // No <img> without a data URI (nothing external, nothing broken).
  int tags = 0;
  for (std::size_t i = html.find("<img "); i != std::string::npos; i = html.find("<img ", i + 1)) {
    ++tags;
  }
  EXPECT_EQ(tags, count);
  return count;
}

// Every data URI decodes to PNG bytes (the signature, then OpenCV reads it).
void expect_png_uris(const std::string& html) {
  for (const std::string& uri : data_uris(html)) {
    const std::string bytes = base64_decode(uri);
    EXPECT_EQ(bytes.substr(0, 8), std::string("\x89PNG\r\n\x1a\n", 8));
  }
}

// The values of every src="..." and href="..." attribute.
std::vector<std::string> attributes(const std::string& html, const std::string& name) {
  std::vector<std::string> out;
  const std::string key = " " + name + "=\"";
  for (std::size_t i = html.find(key); i != std::string::npos; i = html.find(key, i)) {
    i += key.size();
    out.push_back(html.substr(i, html.find('"', i) - i));
  }
  return out;
}

std::string percent_decode(const std::string& s) {
  std::string out;
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (s[i] == '%' && i + 2 < s.size()) {
      out += static_cast<char>(std::stoi(s.substr(i + 1, 2), nullptr, 16));
      i += 2;
    } else {
      out += s[i];
    }
  }
  return out;
}

// Self-contained: images are data URIs, links are relative paths to existing files in `dir`'s
// subfolders, nothing names a scheme (http:, file:, ...).
void expect_self_contained(const std::string& html, const fs::path& dir) {
  for (const std::string& src : attributes(html, "src")) {
    EXPECT_EQ(src.rfind("data:image/png;base64,", 0), 0u) << src.substr(0, 60);
  }
  for (const std::string& href : attributes(html, "href")) {
    EXPECT_EQ(href.find(':'), std::string::npos) << href;
    EXPECT_NE(href.front(), '/') << href;
    EXPECT_TRUE(fs::exists(dir / percent_decode(href))) << href;
  }
  const std::string text = without_data_uris(html);
  EXPECT_EQ(text.find("http"), std::string::npos);
  EXPECT_EQ(text.find("NaN"), std::string::npos);
  EXPECT_EQ(text.find("nan"), std::string::npos);
  for (const char* infinity : {"Infinity", ">inf", "inf<", " inf", "-inf"}) {
    EXPECT_EQ(text.find(infinity), std::string::npos) << infinity;
  }
}

// A LIGGGHTS dump of one timestep: grains on a ring (r 50 mm, 100 mm above the floor, in the
// 83-120 mm band) whose count per box (512 over [-pi, pi)) follows
// 20 (1 + sum_n a_n cos(n phi + psi_n)), a_n = 0.05 exp(-theta^2 k_n^2 / 2): a Gaussian spectrum
// of width theta_c = theta. Velocities radial, 3 m/s out and 1 m/s up.
std::string patterned_dump(std::int64_t step, double theta, unsigned seed) {
  const double pi = std::acos(-1.0);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::vector<double> a(200), psi(200);
  for (int n = 1; n < 200; ++n) {
    const double k = n / (2 * pi);
    a[n] = 0.05 * std::exp(-theta * theta * k * k / 2);
    psi[n] = 2 * pi * u(rng);
  }
  std::ostringstream atoms;
  int count = 0;
  for (int j = 0; j < 512; ++j) {
    const double phi = -pi + (j + 0.5) * 2 * pi / 512;
    double f = 1.0;
    for (int n = 1; n < 200; ++n) f += a[n] * std::cos(n * phi + psi[n]);
    const int c = std::max(0, static_cast<int>(std::lround(20 * f)));
    for (int i = 0; i < c; ++i) {
      const double p = -pi + (j + 0.1 + 0.8 * u(rng)) * 2 * pi / 512;
      char line[160];
      std::snprintf(line, sizeof line, "%d 1 %.6f %.6f 0.1 %.4f %.4f 1.0 0.001\n", ++count,
                    0.05 * std::cos(p), 0.05 * std::sin(p), 3 * std::cos(p), 3 * std::sin(p));
      atoms << line;
    }
  }
  return "ITEM: TIMESTEP\n" + std::to_string(step) + "\nITEM: NUMBER OF ATOMS\n" +
         std::to_string(count) +
         "\nITEM: BOX BOUNDS ff ff ff\n-0.2 0.2\n-0.2 0.2\n0 0.3\nITEM: ATOMS id type x y z vx vy "
         "vz radius\n" +
         atoms.str();
}

// Two patterned snapshots (theta_c 0.08 at step 400, 0.06 at step 800) analysed as
// `ejecta particles a.dump b.dump --bed-height-mm 70 --dt-s 1e-4` does, into `dir`.
CurtainSeries particle_run(const fs::path& dir) {
  std::ofstream(dir / "a.dump") << patterned_dump(400, 0.08, 1);
  std::ofstream(dir / "b.dump") << patterned_dump(800, 0.06, 2);
  std::vector<Snapshot> snaps = read_dump(dir / "a.dump");
  for (Snapshot& s : read_dump(dir / "b.dump")) snaps.push_back(std::move(s));
  ParticleAnalysisOptions o;
  o.bed_height_mm = 70.0;
  o.dt_s = 1e-4;
  const CurtainSeries series = analyse_series(snaps, o);
  Provenance provenance;
  for (const char* f : {"a.dump", "b.dump"})
    provenance.inputs.push_back(hash_input_file(dir / f, "snapshot"));
  write_curtain(series, dir, provenance);
  return series;
}

}  // namespace

TEST(Report, FormatsNullAsDashNeverNan) {
  EXPECT_EQ(format_cell(json(nullptr), 3), "—");
  EXPECT_EQ(format_cell(json("x"), 3), "—");
  EXPECT_EQ(format_cell(json(0.06126), 4), "0.0613");
  EXPECT_EQ(format_cell(json(34.0), 1), "34.0");
}

TEST(Report, Base64RoundTrips) {
  for (const std::string s : {"", "a", "ab", "abc", "abcd", "\xff\x00\x10z"}) {
    EXPECT_EQ(base64_decode(base64_encode(s)), s);
  }
  EXPECT_EQ(base64_encode("Man"), "TWFu");
  EXPECT_EQ(base64_encode("Ma"), "TWE=");
}

TEST(Report, HandMadeResultsWithFailedWindows) {
  const fs::path dir = scratch("hand");
  const json results = json::parse(R"({
    "shot": "T1", "tau_ms": 142.8,
    "lines": [{"name": "h80", "from_px": [10.0, 20.0], "to_px": [100.0, 20.0], "windows": [
      {"t_ms": 34.0, "t_over_tau": 0.238, "frames": 5, "frames_used": 5, "r_mm": 160.25,
       "lambda_mm": 9.8123, "lambda_err_mm": 0.7, "theta_rad": 0.06126, "theta_err_rad": 0.0043,
       "status": "ok"},
      {"t_ms": 44.0, "t_over_tau": 0.308, "frames": 5, "frames_used": 0, "r_mm": null,
       "lambda_mm": null, "lambda_err_mm": null, "theta_rad": null, "theta_err_rad": null,
       "status": "no_signal", "message": "flat <profile>"}]}],
    "tool": {"name": "ejecta", "version": "9.9.9"},
    "settings": {"fit_band": [10, 48], "noise_band": [49, 64], "radius": "auto"}})");
  std::ofstream(dir / "results.json") << results.dump(2);
  ReportOptions options;
  options.frame_overlay = false;
  const ReportSummary s = write_shot_report(dir, options);
  const std::string html = slurp(s.html);
  EXPECT_NE(html.find("<td>34.0</td><td>0.238</td><td>5/5</td><td>160.2</td>"), std::string::npos);
  EXPECT_NE(html.find("9.81 ± 0.70"), std::string::npos);
  EXPECT_NE(html.find("0.0613 ± 0.0043"), std::string::npos);
  EXPECT_NE(html.find("<td>0/5</td><td>—</td><td>—</td><td>—</td>"), std::string::npos);
  EXPECT_NE(html.find("no_signal"), std::string::npos);
  EXPECT_NE(html.find("flat &lt;profile&gt;"), std::string::npos);  // escaped
  EXPECT_NE(html.find("9.9.9"), std::string::npos);
  const std::string text = without_data_uris(html);
  EXPECT_EQ(text.find("NaN"), std::string::npos);
  EXPECT_EQ(text.find("nan"), std::string::npos);
  EXPECT_EQ(text.find("http"), std::string::npos);  // self-contained
  EXPECT_GE(check_images(html), 1);                 // theta figure, without diagnostics
  EXPECT_FALSE(s.notes.empty());                    // says why profiles/spectra are missing
}

TEST(Report, MissingResultsIsInputError) {
  const fs::path dir = scratch("empty");
  EXPECT_THROW(write_shot_report(dir), InputError);
  EXPECT_FALSE(fs::exists(dir / "report.html"));
  std::ofstream(dir / "results.json") << "{not json";
  EXPECT_THROW(write_shot_report(dir), InputError);
  EXPECT_FALSE(fs::exists(dir / "report.html"));
}

TEST(Report, SyntheticShotWithDiagnostics) {
  const fs::path shot_toml = fs::path(EJECTA_SOURCE_DIR) / "data_synthetic/default/shot.toml";
  ASSERT_TRUE(fs::exists(shot_toml)) << shot_toml;
  Shot shot = load_shot(shot_toml);
  shot.analysis.keep_diagnostics = true;
  const AnalysisResult result = analyse_shot(shot);
  const fs::path dir = scratch("synthetic");
  write_results(result, shot, dir);
  const ReportSummary s = write_shot_report(dir);
  const std::string html = slurp(s.html);
  const std::string text = without_data_uris(html);
  EXPECT_EQ(text.find("NaN"), std::string::npos);
  EXPECT_EQ(text.find("nan"), std::string::npos);

  // Every window's theta_c appears as results.json formats it.
  const json written = json::parse(slurp(dir / "results.json"));
  int windows = 0;
  for (const json& line : written["lines"]) {
    for (const json& w : line["windows"]) {
      ++windows;
      const std::string cell = format_cell(w["theta_rad"], 4);
      if (cell != "—") {
        EXPECT_NE(html.find(cell + " ± "), std::string::npos) << cell;
      }
      EXPECT_NE(html.find("<td>" + format_cell(w["t_ms"], 1) + "</td>"), std::string::npos);
    }
  }
  ASSERT_GT(windows, 0);
  // theta figure + frame overlay + (profiles + spectrum) per window.
  EXPECT_EQ(check_images(html), 2 + 2 * windows);
  EXPECT_TRUE(s.notes.empty()) << s.notes.front();
  // SVG copies carry the fit's legend.
  bool found_fit_legend = false;
  for (const fs::path& f : s.figures) {
    if (f.extension() == ".svg" && f.string().find("spectrum") != std::string::npos) {
      // PLplot's svg driver writes each character of a <text> as a reference: "&#x47;&#x61;..".
      std::string refs;
      for (char c : std::string("Gaussian fit")) {
        char buf[16];
        std::snprintf(buf, sizeof buf, "&#x%x;", static_cast<unsigned char>(c));
        refs += buf;
      }
      found_fit_legend = found_fit_legend || slurp(f).find(refs) != std::string::npos;
    }
  }
  EXPECT_TRUE(found_fit_legend);
}

TEST(Report, CurtainFigureKeepsOkEntriesOnly) {
  const json curtain = json::parse(R"({"times": [
    {"t_ms": 40.0, "t_over_tau": 0.32, "theta_rad": 0.05, "theta_err_rad": 0.004,
     "va_over_vr": 0.015, "status": "ok"},
    {"t_ms": 60.0, "t_over_tau": 0.48, "theta_rad": null, "theta_err_rad": null,
     "va_over_vr": 0.014, "status": "sparse"}]})");
  const Figure f = curtain_figure(curtain);
  ASSERT_EQ(f.series.size(), 2u);
  EXPECT_EQ(f.series[0].x, std::vector<double>({0.32}));  // theta: the ok entry only
  EXPECT_EQ(f.series[0].y_err, std::vector<double>({0.004}));
  EXPECT_EQ(f.series[1].y, std::vector<double>({0.015, 0.014}));  // v_a/v_r where measured
  const std::string png = render_figure(f, PlotFormat::Png);
  EXPECT_FALSE(cv::imdecode(std::vector<uchar>(png.begin(), png.end()), cv::IMREAD_COLOR).empty());
}

TEST(Report, TradeoffFigureJoinsTheParetoFront) {
  std::vector<TradeoffRow> rows(4);
  rows[0] = {"interpolation", "linear", false, 6, 6, 0.05, 0.07, 10.0, true, ""};
  rows[1] = {"interpolation", "cubic", true, 6, 6, 0.004, 0.006, 14.0, true, ""};
  rows[2] = {"interpolation", "slow", false, 6, 6, 0.01, 0.02, 40.0, false, ""};
  rows[3] = {"samples", "64", false, 0, 6, std::nullopt, std::nullopt, 5.0, false, "failed"};
  const Figure f = tradeoff_figure(rows);
  ASSERT_EQ(f.series.size(), 3u);  // interpolation points + its front, samples (no points)
  EXPECT_EQ(f.series[0].x.size(), 3u);
  EXPECT_EQ(f.series[1].x, std::vector<double>({10.0, 14.0}));
  EXPECT_TRUE(f.series[2].x.empty());
  const std::string png = render_figure(f, PlotFormat::Png);
  EXPECT_FALSE(cv::imdecode(std::vector<uchar>(png.begin(), png.end()), cv::IMREAD_COLOR).empty());
  write_figure(f, scratch("tradeoff") / "pareto.png");
}

TEST(Report, ProgressBarTextCarriesNoteAndGivenEta) {
  EXPECT_EQ(Progress::format("shots", 1, 4, 2.0, 4), "shots [#---]  25% 1/4 ETA 6.0 s");
  EXPECT_EQ(Progress::format("shots", 1, 4, 2.0, 4, "failed 1", 30.0),
            "shots [#---]  25% 1/4 ETA 30.0 s, failed 1");
  EXPECT_EQ(Progress::format("shots", 0, 4, 2.0, 4, "", std::nan("")),
            "shots [----]   0% 0/4 ETA --");
  EXPECT_EQ(Progress::format("shots", 4, 4, 2.5, 4), "shots [####] 100% 4/4 2.5 s");
}

// A batch of the synthetic shot twice (one renamed, with metadata) and a shot.toml that fails.
TEST(Report, BatchPageHoldsTheSummaryLinksAndFailures) {
  const fs::path shot_toml = fs::path(EJECTA_SOURCE_DIR) / "data_synthetic/default/shot.toml";
  ASSERT_TRUE(fs::exists(shot_toml)) << shot_toml;
  const fs::path root = scratch("batch");
  fs::create_directories(root / "bad");
  std::ofstream(root / "bad" / "shot.toml")
      << "name = \"broken\"\n[frames]\nsource = \"nowhere\"\n";
  std::ofstream(root / "batch.toml") << "[[shot]]\npath = \"" << shot_toml.string()
                                     << "\"\n[[shot]]\npath = \"" << shot_toml.string()
                                     << "\"\n[shot.override]\nname = \"second shot\"\n"
                                        "metadata = { material = \"glass <beads>\" }\n"
                                        "[[shot]]\npath = \"bad/shot.toml\"\n";
  BatchOptions bo;
  bo.jobs = 1;
  const BatchResult result = run_batch(load_manifest(root / "batch.toml"), root / "out", bo);
  ASSERT_EQ(result.failed, 1u);
  ASSERT_EQ(result.analysed, 2u);

  const ReportSummary s = write_report(root / "out");  // dispatches on summary.json
  EXPECT_EQ(s.html, root / "out" / "report.html");
  const std::string html = slurp(s.html);
  expect_self_contained(html, root / "out");
  EXPECT_EQ(check_images(html), 1);  // theta_c of every shot
  expect_png_uris(html);
  // Links to both shots' own pages, which were written (the space percent-encoded).
  const std::vector<std::string> hrefs = attributes(html, "href");
  const std::set<std::string> links(hrefs.begin(), hrefs.end());
  EXPECT_EQ(links, (std::set<std::string>{"default/report.html", "second%20shot/report.html"}));
  EXPECT_TRUE(fs::exists(root / "out" / "second shot" / "report.html"));
  // Each row's numbers as summary.json holds them.
  const json summary = json::parse(slurp(root / "out" / "summary.json"));
  ASSERT_EQ(summary["rows"].size(), 2u);
  for (const json& row : summary["rows"]) {
    ASSERT_TRUE(row["theta_mean_rad"].is_number());
    const std::string mean =
        format_cell(row["theta_mean_rad"], 4) + " ± " + format_cell(row["theta_sd_rad"], 4);
    const std::string weighted =
        format_cell(row["theta_wmean_rad"], 4) + " ± " + format_cell(row["theta_wmean_err_rad"], 4);
    const std::string windows = std::to_string(row["windows"].get<int>()) + "/" +
                                std::to_string(row["windows_total"].get<int>());
    EXPECT_NE(html.find("<td>" + windows + "</td><td>" + mean + "</td><td>" + weighted + "</td>"),
              std::string::npos)
        << mean;
  }
  EXPECT_NE(html.find("glass &lt;beads&gt;"), std::string::npos);  // metadata, escaped
  // The failure, with its reason; the figure's two series (one per shot) in its SVG copy.
  EXPECT_NE(html.find(html_escape(result.failures.at(0).reason)), std::string::npos);
  EXPECT_NE(html.find("<tr class=\"bad\"><td class=\"l\">" + result.failures.at(0).shot + "</td>"),
            std::string::npos);
  const Figure f = theta_figure_shots({json::parse(slurp(root / "out/default/results.json")),
                                       json::parse(slurp(root / "out/second shot/results.json"))});
  EXPECT_EQ(f.series.size(), 2u);
  EXPECT_TRUE(fs::exists(root / "out" / "figures" / "theta_vs_t_shots.svg"));

  // The same page from the CLI, linking the shots' pages without rewriting them.
  fs::remove(s.html);
  const auto run = ejecta::test::run_cli(
      "report --link-only " + ejecta::test::shell_quote((root / "out").string()), root);
  EXPECT_EQ(run.status, 0) << run.err;
  EXPECT_NE(slurp(s.html).find("second%20shot/report.html"), std::string::npos);
}

// A batch that keeps diagnostics gives each shot's page the profiles and spectra analyse's own
// --report page has; a complete shot without diagnostics.json is analysed again when asked.
TEST(Report, BatchWithDiagnosticsGivesShotPagesTheirFigures) {
  const fs::path shot_toml = fs::path(EJECTA_SOURCE_DIR) / "data_synthetic/default/shot.toml";
  ASSERT_TRUE(fs::exists(shot_toml)) << shot_toml;
  const fs::path root = scratch("batch_diagnostics");
  std::ofstream(root / "batch.toml") << "[[shot]]\npath = \"" << shot_toml.string() << "\"\n";
  const Manifest manifest = load_manifest(root / "batch.toml");
  BatchOptions plain;
  plain.jobs = 1;
  ASSERT_EQ(run_batch(manifest, root / "out", plain).analysed, 1u);
  const fs::path shot_dir = root / "out" / "default";
  EXPECT_FALSE(fs::exists(shot_dir / "diagnostics.json"));

  BatchOptions keep = plain;
  keep.keep_diagnostics = true;
  const BatchResult again = run_batch(manifest, root / "out", keep);
  EXPECT_EQ(again.analysed, 1u);  // complete, but without what was asked for
  EXPECT_EQ(again.skipped, 0u);
  ASSERT_TRUE(fs::exists(shot_dir / "diagnostics.json"));
  EXPECT_EQ(run_batch(manifest, root / "out", keep).skipped, 1u);  // now complete
  EXPECT_EQ(run_batch(manifest, root / "out", plain).skipped, 1u);

  write_report(root / "out");
  const std::string html = slurp(shot_dir / "report.html");
  const json results = json::parse(slurp(shot_dir / "results.json"));
  int windows = 0;
  for (const json& line : results["lines"]) windows += static_cast<int>(line["windows"].size());
  ASSERT_GT(windows, 0);
  EXPECT_EQ(check_images(html), 2 + 2 * windows);  // as analyse --report's page
}

TEST(Report, BatchPageOfAMergedSummaryHasNoLinksAndNoNan) {
  // A merged batch: summary.json only (the shots' folders stay in the shards); one line with no
  // usable window.
  const fs::path dir = scratch("merged");
  std::ofstream(dir / "summary.json") << R"({"t_over_tau_range": [0.3, 0.8], "rows": [
    {"shot": "SS70_1", "line": "h80", "tau_ms": 142.8, "windows_total": 6, "windows": 4,
     "theta_mean_rad": 0.05123, "theta_sd_rad": 0.00912, "weighted_windows": 4,
     "theta_wmean_rad": 0.0507, "theta_wmean_err_rad": 0.0021, "metadata": {}},
    {"shot": "GB50_2", "line": "h80", "tau_ms": null, "windows_total": 6, "windows": 0,
     "theta_mean_rad": null, "theta_sd_rad": null, "weighted_windows": 0,
     "theta_wmean_rad": null, "theta_wmean_err_rad": null, "metadata": {}}],
    "shots": [{"name": "GB50_2", "shot_toml": "a/shot.toml", "status": "analysed"},
              {"name": "SS70_1", "shot_toml": "b/shot.toml", "status": "skipped"}],
    "failures": []})";
  const ReportSummary s = write_batch_report(dir);
  const std::string html = slurp(s.html);
  expect_self_contained(html, dir);
  EXPECT_TRUE(attributes(html, "href").empty());
  EXPECT_NE(html.find("<td>4/6</td><td>0.0512 ± 0.0091</td><td>0.0507 ± 0.0021</td>"),
            std::string::npos);
  EXPECT_NE(html.find("<td>—</td><td>0/6</td><td>—</td><td>—</td>"), std::string::npos);
  EXPECT_NE(html.find("<p id=\"failures\">none</p>"), std::string::npos);
  EXPECT_EQ(check_images(html), 1);

  // A summary.json that is not one: InputError naming it, no page.
  const fs::path bad = scratch("merged_bad");
  std::ofstream(bad / "summary.json") << R"({"rows": []})";
  try {
    write_report(bad);
    ADD_FAILURE() << "no InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("summary.json"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(bad / "report.html"));
  try {
    write_report(scratch("nothing"));
    ADD_FAILURE() << "no InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("curtain.json"), std::string::npos) << e.what();
  }
}

TEST(Report, ParticlePageShowsEachSnapshotsDistributionAndFit) {
  const fs::path dir = scratch("particles");
  const CurtainSeries series = particle_run(dir);
  ASSERT_EQ(series.times.size(), 2u);
  for (const ParticleAnalysis& t : series.times) ASSERT_EQ(t.status, "ok") << t.message;
  // The pattern's width comes back (rounding the counts is the only noise).
  EXPECT_NEAR(*series.times[0].theta_rad, 0.08, 0.004);
  EXPECT_NEAR(*series.times[1].theta_rad, 0.06, 0.003);

  const ReportSummary s = write_report(dir);
  EXPECT_TRUE(s.notes.empty()) << s.notes.front();  // the re-analysis agrees with curtain.json
  const std::string html = slurp(s.html);
  expect_self_contained(html, dir);
  EXPECT_EQ(check_images(html), 1 + 2 * 2);  // Fig. 7, then distribution + spectrum per snapshot
  expect_png_uris(html);
  const json curtain = json::parse(slurp(dir / "curtain.json"));
  for (const json& t : curtain["times"]) {
    const std::string row =
        "<td>" + t["step"].dump() + "</td><td>" + format_cell(t["t_ms"], 2) + "</td><td>" +
        format_cell(t["t_over_tau"], 4) + "</td><td>" + t["particles"].dump() + "</td><td>" +
        format_cell(t["grains_per_box"], 3) + "</td><td>" + format_cell(t["theta_rad"], 4) + " ± " +
        format_cell(t["theta_err_rad"], 4) + "</td>";
    EXPECT_NE(html.find(row), std::string::npos) << row;
  }
  // The spectrum figure: the fitted band shaded and the fit drawn with curtain.json's A, B.
  const ParticleAnalysis& a = series.times[0];
  const json entry = curtain["times"][0];
  const Figure f = particle_spectrum_figure(entry, a.k, a.power, 10, 80, a.poisson_floor);
  ASSERT_EQ(f.bands.size(), 1u);
  EXPECT_NEAR(f.bands[0].x_lo, 9.5 / (2 * std::acos(-1.0)), 1e-12);
  EXPECT_NEAR(f.bands[0].x_hi, 80.5 / (2 * std::acos(-1.0)), 1e-12);
  ASSERT_EQ(f.series.size(), 3u);                   // data, Poisson floor, fit
  EXPECT_EQ(f.series[0].x.size(), a.k.size() - 1);  // n >= 1
  EXPECT_DOUBLE_EQ(f.series[1].y[0], 1.0);          // the floor N in units of N
  EXPECT_DOUBLE_EQ(f.series[2].y[0] * a.particles, *a.A);
  EXPECT_NE(f.series[2].label.find(format_cell(entry["theta_rad"], 4)), std::string::npos);
  const Figure az = azimuth_figure(entry, a.counts);
  ASSERT_EQ(az.series[0].y.size(), 512u);
  EXPECT_DOUBLE_EQ(az.series[1].y[0], a.grains_per_box);

  // `ejecta particles --report` writes the same page.
  const fs::path cli_out = dir / "cli";
  const auto q = ejecta::test::shell_quote;
  const auto run = ejecta::test::run_cli(
      "particles " + q((dir / "a.dump").string()) + " " + q((dir / "b.dump").string()) +
          " --bed-height-mm 70 --dt-s 1e-4 --report --out " + q(cli_out.string()),
      dir);
  ASSERT_EQ(run.status, 0) << run.err;
  EXPECT_EQ(run.err.find("note:"), std::string::npos) << run.err;
  EXPECT_EQ(check_images(slurp(cli_out / "report.html")), 5);
}

TEST(Report, SimulationPageTablesWarningsAndNotes) {
  // curtain.json with `ejecta simulate`'s run fields: snapshots named relative to DIR, the axis
  // in m only (axis_m, bed_top_z_m), no tau_ms, phases with their time step, diagnostics and
  // warnings. Step 800's theta_c is deliberately not what its dump gives, and a third snapshot is
  // missing: both are notes, the page is written.
  const fs::path dir = scratch("simulate");
  const CurtainSeries series = particle_run(dir);
  json times = json::array();
  for (std::size_t i = 0; i < 2; ++i) {
    const ParticleAnalysis& t = series.times[i];
    times.push_back({{"t_ms", *t.t_ms},
                     {"t_over_tau", *t.t_over_tau},
                     {"theta_rad", i == 1 ? 0.5 : *t.theta_rad},
                     {"theta_err_rad", *t.theta_err_rad},
                     {"va_over_vr", nullptr},
                     {"particles", t.particles},
                     {"status", "ok"},
                     {"step", t.step},
                     {"snapshot", i == 0 ? "a.dump" : "b.dump"}});
  }
  times.push_back({{"t_ms", 90.0},
                   {"t_over_tau", 0.72},
                   {"theta_rad", nullptr},
                   {"theta_err_rad", nullptr},
                   {"va_over_vr", nullptr},
                   {"particles", 0},
                   {"status", "sparse"},
                   {"step", 900},
                   {"snapshot", "gone.dump"}});
  const json curtain = {{"scene", "tiny <bed>"},
                        {"status", "ok"},
                        {"message", ""},
                        {"times", times},
                        {"particle_steps_per_s", 1.5e6},
                        {"steps", 1234},
                        {"particles", 10251},
                        {"wall_s", 2.5},
                        {"dt_s", 1e-4},
                        {"model", "hertz"},
                        {"phases",
                         {{{"name", "settle"},
                           {"steps", 1000},
                           {"wall_s", 1.0},
                           {"time_step", {{"dt_s", 2e-4}, {"steps_per_contact", 31.5}}}},
                          {{"name", "impact"},
                           {"steps", 1234},
                           {"wall_s", 1.5},
                           {"time_step", {{"dt_s", 1e-4}, {"steps_per_contact", 44.25}}}}}},
                        {"axis_m", {0.0, 0.0}},
                        {"bed_top_z_m", 0.07},
                        {"diagnostics", {{"rebuilds", 17}, {"worst_overlap_over_r", 0.0125}}},
                        {"warnings", {"dt close to the limit"}}};
  std::ofstream(dir / "curtain.json") << curtain.dump(2);
  const ReportSummary s = write_simulation_report(dir);
  const std::string html = slurp(s.html);
  expect_self_contained(html, dir);
  EXPECT_EQ(check_images(html), 1 + 2 * 2);
  EXPECT_NE(html.find("Simulation tiny &lt;bed&gt;"), std::string::npos);
  // The phases side by side, a row per field; tau from the entries (there is no tau_ms).
  EXPECT_NE(html.find("<th>settle</th><th>impact</th>"), std::string::npos);
  EXPECT_NE(html.find("<td class=\"l\">steps</td><td>1000</td><td>1234</td>"), std::string::npos);
  EXPECT_NE(
      html.find("<td class=\"l\">time_step.steps_per_contact</td><td>31.5</td><td>44.25</td>"),
      std::string::npos);
  EXPECT_NE(
      html.find("tau = " +
                format_cell(json(*series.times[0].t_ms / *series.times[0].t_over_tau), 1) + " ms"),
      std::string::npos);
  EXPECT_NE(html.find("<td class=\"l\">rebuilds</td><td class=\"l\">17</td>"), std::string::npos);
  EXPECT_NE(html.find("<li>dt close to the limit</li>"), std::string::npos);
  EXPECT_NE(html.find("<td class=\"l\">particle_steps_per_s</td><td class=\"l\">1.5e+06</td>"),
            std::string::npos);
  ASSERT_EQ(s.notes.size(), 2u);
  EXPECT_NE(s.notes[0].find("curtain.json says 0.50000"), std::string::npos) << s.notes[0];
  EXPECT_NE(s.notes[1].find("gone.dump"), std::string::npos) << s.notes[1];
}

TEST(Report, TradeoffPageWritesTheParetoPlotAndTable) {
  TradeoffReport report;
  report.rows = {{"interpolation", "linear", false, 6, 6, 0.05, 0.07, 10.0, true, ""},
                 {"interpolation", "cubic", true, 6, 6, 0.004, 0.006, 14.0, true, ""},
                 {"samples", "64", false, 0, 6, std::nullopt, std::nullopt, 5.0, false, "failed"}};
  report.error_bars = {24, 0.0031, 0.0029, 1.07, 0.06, 0.06};
  const fs::path dir = scratch("tradeoff_page");
  const std::vector<fs::path> files = write_tradeoff_report(report, dir);
  ASSERT_EQ(files.size(), 3u);
  EXPECT_EQ(slurp(dir / "pareto.png").substr(0, 8), std::string("\x89PNG\r\n\x1a\n", 8));
  EXPECT_NE(slurp(dir / "pareto.svg").find("<svg"), std::string::npos);
  const std::string html = slurp(dir / "tradeoffs.html");
  expect_self_contained(html, dir);
  EXPECT_EQ(check_images(html), 1);
  EXPECT_NE(html.find("cubic (default)</td><td>6/6</td><td>0.0040</td><td>0.0060</td><td>14.00"),
            std::string::npos);
  EXPECT_NE(html.find("<td>0/6</td><td>—</td><td>—</td>"), std::string::npos);
  EXPECT_NE(html.find("ratio 1.07"), std::string::npos);
}

TEST(Report, RingSpectrumIsInRadiansWithTheRingsOwnBands) {
  // A ring seen from above (analysis.hpp "Rings"): k in rad^-1 over the period 2 pi, B in rad^2,
  // its own fit band n = 10 .. 80 and noise band 192 .. 256, not [analysis]'s.
  const json line = {
      {"name", "ring_40ms"}, {"ring_px", 79.2}, {"fit_band", {10, 80}}, {"noise_band", {192, 256}}};
  const json window = {{"t_ms", 40.0},     {"A", 2.0},          {"B_mm2", 30.0},
                       {"B_rad2", 0.0049}, {"theta_rad", 0.07}, {"theta_err_rad", 0.02}};
  std::vector<double> k, p;
  for (int n = 0; n <= 256; ++n) {
    k.push_back(n / (2 * M_PI));
    p.push_back(2.0 * std::exp(-0.0049 * k.back() * k.back()));
  }
  const json diag = {{"line", "ring_40ms"},
                     {"t_ms", 40.0},
                     {"k_per_mm", k},
                     {"power", p},
                     {"period_mm", 2 * M_PI}};
  const json settings = {{"fit_band", {10, 48}}, {"noise_band", {49, 64}}};
  const Figure f = spectrum_figure(WindowView{"ring_40ms", &window, &diag, &line}, settings);
  EXPECT_NE(f.x_label.find("rad"), std::string::npos) << f.x_label;
  ASSERT_EQ(f.bands.size(), 3u);
  EXPECT_NEAR(f.bands[0].x_hi, 9.5 / (2 * M_PI), 1e-12);    // excluded: n < 10
  EXPECT_NEAR(f.bands[1].x_lo, 191.5 / (2 * M_PI), 1e-12);  // the ring's noise band
  EXPECT_NEAR(f.bands[2].x_lo, 80.5 / (2 * M_PI), 1e-12);   // excluded: n > 80
  // The fit drawn with B in rad^2 (relative to the largest P_n, n >= 1: p[1]), as the data.
  ASSERT_EQ(f.series.size(), 2u);
  const Series& fit = f.series[1];
  const std::size_t at = std::lower_bound(fit.x.begin(), fit.x.end(), 10.0) - fit.x.begin();
  ASSERT_LT(at, fit.x.size());
  EXPECT_NEAR(fit.y[at], 2.0 / p[1] * std::exp(-0.0049 * fit.x[at] * fit.x[at]), 1e-12);
  EXPECT_NE(fit.label.find("0.0700"), std::string::npos) << fit.label;
  // The same window as a straight line keeps mm and [analysis]'s bands.
  const Figure g = spectrum_figure(WindowView{"ring_40ms", &window, &diag, nullptr}, settings);
  EXPECT_NE(g.x_label.find("mm"), std::string::npos);
  EXPECT_NEAR(g.bands[1].x_lo, 48.5 / (2 * M_PI), 1e-12);
}

TEST(Report, FrameOverlayDrawsTheRingsThatSeeTheFrame) {
  const cv::Mat frame(200, 200, CV_32F, cv::Scalar(100.0f));
  const json results = {
      {"lines",
       {{{"name", "ring_40ms"}, {"ring_px", 50.0}, {"center_px", {99.5, 99.5}}, {"band_px", 1}},
        {{"name", "ring_60ms"}, {"ring_px", 80.0}, {"center_px", {99.5, 99.5}}, {"band_px", 1}}}}};
  const json window = {{"t_ms", 40.0}};
  const cv::Mat out = frame_overlay(frame, results, {WindowView{"ring_40ms", &window}}, 0);
  auto coloured = [&](int x, int y) {
    const cv::Vec3b p = out.at<cv::Vec3b>(y, x);
    return p[0] != p[1] || p[1] != p[2];
  };
  EXPECT_TRUE(coloured(150, 100));   // ring_40ms at 50 px right of the centre pixel (100, 100)
  EXPECT_FALSE(coloured(180, 100));  // ring_60ms does not see this frame
}
