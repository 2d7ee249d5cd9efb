// The shot report: the page holds the table's numbers as formatted from results.json, never
// "NaN", and every embedded image decodes. Inputs: the shipped synthetic shot
// (data_synthetic/default, rendered by `ejecta render scenes/synthetic/default.toml`, 32 frames
// 256 px wide, true theta_c in its truth.json) analysed with diagnostics, and a hand-made
// results.json with failed windows (null numbers).
#include "ejecta/report.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <opencv2/imgcodecs.hpp>

#include "ejecta/analysis.hpp"
#include "ejecta/error.hpp"
#include "ejecta/io.hpp"

namespace fs = std::filesystem;
using json = nlohmann::json;
using namespace ejecta;

namespace {

fs::path scratch(const std::string& name) {
  const fs::path dir =
      fs::temp_directory_path() / ("ejecta-report-test-" + std::to_string(getpid())) / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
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
  if (!fs::exists(shot_toml)) GTEST_SKIP() << "no " << shot_toml;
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
