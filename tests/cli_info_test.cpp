// `ejecta info` (docs/results.md) run as a user runs it: the built executable, its stdout JSON, its
// exit status and its stderr. Numbers are checked against data/cine's
// expected_frames.csv (computed by an independent reader) and against a tiny PNG directory made
// here with known pixels.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include "cli_support.hpp"
#include "test_support.hpp"

namespace fs = std::filesystem;
using Json = nlohmann::json;

namespace {

using ejecta::test::CliRun;
using ejecta::test::slurp;

const fs::path kCineDir = fs::path(EJECTA_DATA_DIR) / "cine";

using ejecta::test::TempDir;

CliRun run_info(const std::string& args, const fs::path& tmp) {
  return ejecta::test::run_cli("info " + args, tmp);
}

std::string quoted(const fs::path& p) {
  return ejecta::test::shell_quote(p.string());
}

// The CSV row of `file` (e.g. "dice/packed_12bpp.cine") and frame `index`, as named strings.
std::map<std::string, std::string> expected_row(const std::string& file, int index) {
  std::ifstream in(kCineDir / "expected_frames.csv");
  std::string line;
  std::getline(in, line);
  if (!line.empty() && line.back() == '\r') line.pop_back();  // the CSV has CRLF line ends
  std::vector<std::string> names;
  {
    std::stringstream ss(line);
    std::string c;
    while (std::getline(ss, c, ',')) names.push_back(c);
  }
  while (std::getline(in, line)) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    std::vector<std::string> f;
    std::stringstream ss(line);
    std::string c;
    while (std::getline(ss, c, ',')) f.push_back(c);
    if (f.size() < 2 || f[0] != file || std::stoi(f[1]) != index) continue;
    std::map<std::string, std::string> row;
    for (std::size_t k = 0; k < f.size() && k < names.size(); ++k) row[names[k]] = f[k];
    return row;
  }
  return {};
}

void expect_frame_matches_csv(const std::string& file, int index, long long first_image_no,
                              int bits_used, double rate) {
  TempDir tmp;
  const auto row = expected_row(file, index);
  ASSERT_FALSE(row.empty()) << file << " frame " << index << " is not in the CSV";
  const CliRun r =
      run_info(quoted(kCineDir / file) + " --frame " + std::to_string(index), tmp.path);
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_TRUE(r.err.empty()) << r.err;
  const Json j = Json::parse(r.out);
  EXPECT_EQ(j["frames"], 6);
  EXPECT_EQ(j["width"], 256);
  EXPECT_EQ(j["height"], 128);
  EXPECT_EQ(j["bits_stored"], 16);
  EXPECT_EQ(j["bits_used"], bits_used);
  EXPECT_EQ(j["frame_rate_hz"].get<double>(), rate);
  EXPECT_EQ(j["first_image_no"], first_image_no);
  EXPECT_EQ(j["first_image_no"].get<long long>() + index, std::stoll(row.at("image_no")));
  // trigger_ms is frame 0's time; the frame's own time is frame.time_ms.
  const auto row0 = expected_row(file, 0);
  EXPECT_NEAR(j["trigger_ms"].get<double>(), std::stod(row0.at("t_minus_trigger_s")) * 1e3, 1e-6);
  const Json& f = j["frame"];
  EXPECT_EQ(f["index"], index);
  EXPECT_NEAR(f["time_ms"].get<double>(), std::stod(row.at("t_minus_trigger_s")) * 1e3, 1e-6);
  EXPECT_EQ(f["sum"].get<long long>(), std::stoll(row.at("sum")));
  EXPECT_EQ(f["min"].get<long long>(), std::stoll(row.at("min")));
  EXPECT_EQ(f["max"].get<long long>(), std::stoll(row.at("max")));
  EXPECT_NEAR(f["mean"].get<double>(), std::stod(row.at("mean")), 0.5e-4 + 1e-9);
  const std::pair<const char*, const char*> keys[] = {
      {"0,0", "px_0_0"},       {"W-1,0", "px_w1_0"},    {"0,H-1", "px_0_h1"},
      {"W-1,H-1", "px_w1_h1"}, {"W/2,H/2", "px_cx_cy"}, {"10,20", "px_10_20"}};
  for (const auto& [key, column] : keys) {
    ASSERT_TRUE(f["pixels"].contains(key)) << key;
    EXPECT_EQ(f["pixels"][key].get<long long>(), std::stoll(row.at(column))) << key;
  }
  EXPECT_EQ(f["pixel_xy"]["W-1,0"], Json::array({255, 0}));
  EXPECT_EQ(f["pixel_xy"]["W/2,H/2"], Json::array({128, 64}));
}

}  // namespace

TEST(CliInfo, PackedTenBitFrameMatchesTheCsv) {
  expect_frame_matches_csv("dice/packed_12bpp.cine", 0, 60, 10, 100.0);
}

TEST(CliInfo, SixteenBitFrameMatchesTheCsv) {
  expect_frame_matches_csv("dice/phantom_v1610_16bpp.cine", 4, -85, 12, 100.0);
}

TEST(CliInfo, MetadataWithoutFrameAndTheDecimatedRate) {
  TempDir tmp;
  const CliRun r = run_info(quoted(kCineDir / "pims/cine_781.cine"), tmp.path);
  ASSERT_EQ(r.status, 0) << r.err;
  const Json j = Json::parse(r.out);
  EXPECT_EQ(j["frames"], 15);
  EXPECT_EQ(j["width"], 256);
  EXPECT_EQ(j["height"], 256);
  EXPECT_EQ(j["first_image_no"], -5417);
  EXPECT_EQ(j["frame_rate_hz"].get<double>(), 9000.0);
  EXPECT_EQ(j["cine"]["recording_rate_hz"].get<double>(), 90000.0);
  EXPECT_EQ(j["cine"]["decimation"].get<double>(), 10.0);
  EXPECT_FALSE(j.contains("frame"));
}

TEST(CliInfo, ColourCineExitsTwoWithOneLine) {
  TempDir tmp;
  const CliRun r = run_info(quoted(kCineDir / "dice/invalid_color.cine") + " --frame 0", tmp.path);
  EXPECT_EQ(r.status, 2);
  EXPECT_TRUE(r.out.empty()) << r.out;
  ASSERT_FALSE(r.err.empty());
  EXPECT_EQ(r.err.find('\n'), r.err.size() - 1) << r.err;  // exactly one line
  EXPECT_NE(r.err.find("colour .cine files are not supported"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("invalid_color.cine"), std::string::npos) << r.err;
}

TEST(CliInfo, UnreadableSourcesAndBadFrameExitTwo) {
  TempDir tmp;
  {
    std::ofstream(tmp.path / "zero.cine").close();
    const CliRun r = run_info(quoted(tmp.path / "zero.cine"), tmp.path);
    EXPECT_EQ(r.status, 2);
    EXPECT_NE(r.err.find("zero.cine"), std::string::npos) << r.err;
    EXPECT_EQ(r.err.find('\n'), r.err.size() - 1) << r.err;
  }
  {
    const CliRun r =
        run_info(quoted(kCineDir / "dice/phantom_v1610.cine") + " --frame 6", tmp.path);
    EXPECT_EQ(r.status, 2);
    EXPECT_NE(r.err.find("out of range"), std::string::npos) << r.err;
    EXPECT_TRUE(r.out.empty());
  }
}

// Any FrameSource, not only .cine: a directory of two 16-bit PNGs with known pixels
// (value = 100 * frame + 7 * x + y), 12 x 25 so that "10,20" lies inside and "W/2,H/2" is (6, 12).
TEST(CliInfo, DirectoryOfImagesUsesTheSameKeys) {
  TempDir tmp;
  const fs::path dir = tmp.path / "frames";
  fs::create_directories(dir);
  for (int f = 0; f < 2; ++f) {
    cv::Mat m(25, 12, CV_16UC1);
    for (int y = 0; y < m.rows; ++y)
      for (int x = 0; x < m.cols; ++x)
        m.at<std::uint16_t>(y, x) = std::uint16_t(100 * f + 7 * x + y);
    ASSERT_TRUE(cv::imwrite((dir / ("f" + std::to_string(f) + ".png")).string(), m));
  }
  const CliRun r = run_info(quoted(dir) + " --frame 1", tmp.path);
  ASSERT_EQ(r.status, 0) << r.err;
  const Json j = Json::parse(r.out);
  EXPECT_EQ(j["frames"], 2);
  EXPECT_EQ(j["width"], 12);
  EXPECT_EQ(j["height"], 25);
  EXPECT_EQ(j["bits_stored"], 16);
  EXPECT_TRUE(j["first_image_no"].is_null());
  const Json& p = j["frame"]["pixels"];
  EXPECT_EQ(p["0,0"], 100);
  EXPECT_EQ(p["W-1,0"], 100 + 7 * 11);
  EXPECT_EQ(p["0,H-1"], 100 + 24);
  EXPECT_EQ(p["W-1,H-1"], 100 + 77 + 24);
  EXPECT_EQ(p["W/2,H/2"], 100 + 42 + 12);
  EXPECT_EQ(p["10,20"], 100 + 70 + 20);
  // sum over x, y of (100 + 7x + y) = 300 * 100 + 7 * 66 * 25 + 12 * 300
  EXPECT_EQ(j["frame"]["sum"], 30000 + 11550 + 3600);
  EXPECT_EQ(j["frame"]["min"], 100);
  EXPECT_EQ(j["frame"]["max"], 100 + 77 + 24);
  EXPECT_DOUBLE_EQ(j["frame"]["mean"].get<double>(), 45150.0 / 300.0);
}

TEST(CliInfo, AVideoIsReadThroughTheOpenCvModule) {
  // The executable links neither OpenCV's videoio nor imgcodecs: its first video loads
  // libejecta_opencv.so.
  TempDir tmp;
  const fs::path file = tmp.path / "shot.avi";
  {
    cv::VideoWriter writer(file.string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 50.0,
                           cv::Size(64, 48), true);
    ASSERT_TRUE(writer.isOpened());
    for (int v = 0; v < 7; ++v) writer.write(cv::Mat(48, 64, CV_8UC3, cv::Scalar::all(30 * v)));
  }
  const CliRun r = run_info(quoted(file) + " --frame 3", tmp.path);
  ASSERT_EQ(r.status, 0) << r.err;
  const Json j = Json::parse(r.out);
  EXPECT_EQ(j["format"], "video");
  EXPECT_EQ(j["frames"], 7);
  EXPECT_EQ(j["width"], 64);
  EXPECT_NEAR(j["frame_rate_hz"].get<double>(), 50.0, 1e-6);
  EXPECT_NEAR(j["frame"]["mean"].get<double>(), 90.0, 4.0) << r.out;
}
