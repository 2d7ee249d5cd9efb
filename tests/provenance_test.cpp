// Provenance (provenance.hpp): the FNV-1a 64 hash against its published test values, input files'
// content hashes, the frames' fingerprint and what changes it; then the "made_from" of the files
// the tools write, through the built executable (EJECTA_CLI): results.json of `ejecta analyse`
// (and how it follows a changed shot.toml or frame), curtain.json of `ejecta particles`, and the
// summaries and per-shot results.json of `ejecta batch`.
#include <unistd.h>

#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "cli_support.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/io/batch.hpp"
#include "ejecta/stages/frames.hpp"
#include "ejecta/stages/provenance.hpp"

namespace fs = std::filesystem;
using json = nlohmann::json;
using ejecta::test::CliRun;
using ejecta::test::shell_quote;
using ejecta::test::slurp;

namespace {

class Provenance : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    root_ = fs::temp_directory_path() /
            ("ejecta_provenance_" + std::string(info->name()) + "_" + std::to_string(::getpid()));
    fs::remove_all(root_);
    fs::create_directories(root_);
  }
  void TearDown() override { fs::remove_all(root_); }

  // A folder of `n` 16-bit grey frames f1.png ... fn.png of `w` x `h` pixels (natural order:
  // f2 before f10), each a different constant.
  fs::path frames(const std::string& name, int n, int w, int h) const {
    const fs::path dir = root_ / name;
    fs::create_directories(dir);
    for (int i = 1; i <= n; ++i) {
      cv::imwrite((dir / ("f" + std::to_string(i) + ".png")).string(),
                  cv::Mat(h, w, CV_16U, cv::Scalar(1000 + i)));
    }
    return dir;
  }

  CliRun ejecta(const std::string& args) const { return ejecta::test::run_cli(args, root_, root_); }

  // data_synthetic/default copied to DIR/default, so its files may be changed.
  fs::path default_shot() const {
    const fs::path to = root_ / "default";
    fs::copy(fs::path(EJECTA_SOURCE_DIR) / "data_synthetic/default", to,
             fs::copy_options::recursive);
    return to;
  }

  fs::path root_;
};

void shift_mtime(const fs::path& file, int seconds) {
  fs::last_write_time(file, fs::last_write_time(file) + std::chrono::seconds(seconds));
}

// The frames' stat hash alone, and the whole fingerprint of an opened source.
ejecta::FramesFingerprint fingerprint(const fs::path& source) {
  return ejecta::fingerprint_frames(source, ejecta::open_frames(source)->info());
}

const json* input_with_role(const json& provenance, const std::string& role) {
  for (const json& f : provenance["inputs"]) {
    if (f["role"] == role) return &f;
  }
  return nullptr;
}

}  // namespace

TEST(Fnv1a64, PublishedTestValues) {
  // The FNV reference values of FNV-1a 64 (Fowler, Noll, Vo).
  EXPECT_EQ(ejecta::fnv1a64_hex(""), "cbf29ce484222325");
  EXPECT_EQ(ejecta::fnv1a64_hex("a"), "af63dc4c8601ec8c");
  EXPECT_EQ(ejecta::fnv1a64_hex("foobar"), "85944171f73967e8");
  ejecta::Fnv1a64 pieces;
  pieces.add_bytes("foo", 3);
  pieces.add_bytes("bar", 3);
  EXPECT_EQ(pieces.hex(), "85944171f73967e8");  // piece by piece = all at once
  EXPECT_EQ(pieces.value(), 0x85944171f73967e8ull);
}

TEST(Fnv1a64, FieldsAreSeparated) {
  ejecta::Fnv1a64 a, b;
  a.add_field("ab");
  a.add_field("c");
  b.add_field("a");
  b.add_field("bc");
  EXPECT_NE(a.hex(), b.hex());
  ejecta::Fnv1a64 c;
  c.add_field("ab");
  c.add_field("c");
  EXPECT_EQ(a.hex(), c.hex());
}

TEST_F(Provenance, InputFileIsHashedByContent) {
  const fs::path file = root_ / "shot.toml";
  std::ofstream(file, std::ios::binary) << "name = \"x\"\n";
  const ejecta::InputFile f = ejecta::hash_input_file(file, "shot");
  EXPECT_EQ(f.role, "shot");
  EXPECT_EQ(f.path, file);
  EXPECT_EQ(f.bytes, 11u);
  EXPECT_EQ(f.fnv1a64, ejecta::fnv1a64_hex("name = \"x\"\n"));
  EXPECT_EQ(ejecta::hash_input_text(file, "name = \"x\"\n", "shot").fnv1a64, f.fnv1a64);
  // One byte changed, the size and time kept: another hash (content, not metadata).
  const auto mtime = fs::last_write_time(file);
  std::ofstream(file, std::ios::binary) << "name = \"y\"\n";
  fs::last_write_time(file, mtime);
  EXPECT_NE(ejecta::hash_input_file(file, "shot").fnv1a64, f.fnv1a64);
  // Larger than one read block: the same as hashing the text at once.
  std::string big(200000, 'q');
  big[123456] = 'z';
  std::ofstream(root_ / "big.dump", std::ios::binary) << big;
  EXPECT_EQ(ejecta::hash_input_file(root_ / "big.dump", "snapshot").fnv1a64,
            ejecta::fnv1a64_hex(big));
  EXPECT_EQ(ejecta::hash_input_file(root_ / "big.dump", "snapshot").bytes, big.size());
  EXPECT_THROW(ejecta::hash_input_file(root_ / "missing.toml", "shot"), ejecta::InputError);
  EXPECT_THROW(ejecta::hash_input_file(root_, "shot"), ejecta::InputError);
}

TEST_F(Provenance, FolderFingerprintAndWhatChangesIt) {
  const fs::path dir = frames("frames", 12, 40, 30);
  const ejecta::FramesFingerprint fp = fingerprint(dir);
  EXPECT_EQ(fp.source, dir);
  EXPECT_EQ(fp.kind, "folder");
  EXPECT_EQ(fp.count, 12u);
  EXPECT_EQ(fp.width, 40);
  EXPECT_EQ(fp.height, 30);
  EXPECT_EQ(fp.first, "f1.png");
  EXPECT_EQ(fp.last, "f12.png");  // natural order
  std::uintmax_t bytes = 0;
  for (const auto& e : fs::directory_iterator(dir)) bytes += e.file_size();
  EXPECT_EQ(fp.bytes, bytes);
  EXPECT_TRUE(std::regex_match(fp.modified, std::regex(R"(\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ)")))
      << fp.modified;
  EXPECT_EQ(fp.stat_fnv1a64.size(), 16u);
  // One mechanism: the stat hash alone, and batch's resume fingerprint, are the same value.
  std::uint64_t files = 0;
  EXPECT_EQ(ejecta::frames_stat_fnv1a64(dir, &files), fp.stat_fnv1a64);
  EXPECT_EQ(files, 12u);
  EXPECT_EQ(ejecta::input_fingerprint("cfg", "", dir)["frames_fnv1a64"], fp.stat_fnv1a64);
  EXPECT_EQ(fingerprint(dir).stat_fnv1a64, fp.stat_fnv1a64);  // deterministic

  // A middle frame written again (a newer time): only the stat hash and the time tell.
  shift_mtime(dir / "f5.png", 7);
  const ejecta::FramesFingerprint touched = fingerprint(dir);
  EXPECT_NE(touched.stat_fnv1a64, fp.stat_fnv1a64);
  EXPECT_EQ(touched.first, fp.first);
  EXPECT_EQ(touched.last, fp.last);
  EXPECT_EQ(touched.count, fp.count);
  // times.csv belongs to the frames.
  std::ofstream(dir / "times.csv") << "t_ms\n0\n1\n2\n3\n4\n5\n6\n7\n8\n9\n10\n11\n";
  const ejecta::FramesFingerprint timed = fingerprint(dir);
  EXPECT_NE(timed.stat_fnv1a64, touched.stat_fnv1a64);
  EXPECT_EQ(timed.bytes, touched.bytes + fs::file_size(dir / "times.csv"));
  // A frame added.
  cv::imwrite((dir / "f13.png").string(), cv::Mat(30, 40, CV_16U, cv::Scalar(7)));
  std::ofstream(dir / "times.csv") << "t_ms\n0\n1\n2\n3\n4\n5\n6\n7\n8\n9\n10\n11\n12\n";
  const ejecta::FramesFingerprint added = fingerprint(dir);
  EXPECT_EQ(added.count, 13u);
  EXPECT_EQ(added.last, "f13.png");
  EXPECT_NE(added.stat_fnv1a64, timed.stat_fnv1a64);
  EXPECT_THROW(ejecta::frames_stat_fnv1a64(root_ / "missing"), ejecta::InputError);
}

TEST_F(Provenance, SingleFileFingerprint) {
  const fs::path file = root_ / "still.png";
  cv::imwrite(file.string(), cv::Mat(20, 50, CV_8U, cv::Scalar(9)));
  const ejecta::FramesFingerprint fp = fingerprint(file);
  EXPECT_EQ(fp.kind, "file");
  EXPECT_EQ(fp.count, 1u);
  EXPECT_EQ(fp.width, 50);
  EXPECT_EQ(fp.height, 20);
  EXPECT_EQ(fp.first, "still.png");
  EXPECT_EQ(fp.last, "still.png");
  EXPECT_EQ(fp.bytes, fs::file_size(file));
  std::uint64_t files = 0;
  EXPECT_EQ(ejecta::frames_stat_fnv1a64(file, &files), fp.stat_fnv1a64);
  EXPECT_EQ(files, 1u);
  shift_mtime(file, 3);
  EXPECT_NE(fingerprint(file).stat_fnv1a64, fp.stat_fnv1a64);
}

TEST_F(Provenance, JsonFieldsInOrder) {
  const fs::path dir = frames("frames", 3, 8, 6);
  ejecta::Provenance p;
  p.inputs.push_back(ejecta::hash_input_text(root_ / "shot.toml", "x = 1\n", "shot"));
  p.frames = fingerprint(dir);
  const nlohmann::ordered_json j = ejecta::provenance_to_json(p);
  EXPECT_EQ(j["tool_version"], EJECTA_VERSION);
  std::vector<std::string> keys;
  for (const auto& [k, v] : j.items()) keys.push_back(k);
  EXPECT_EQ(keys, (std::vector<std::string>{"tool_version", "inputs", "frames"}));
  ASSERT_EQ(j["inputs"].size(), 1u);
  EXPECT_EQ(j["inputs"][0], nlohmann::ordered_json({{"role", "shot"},
                                                    {"path", (root_ / "shot.toml").string()},
                                                    {"bytes", 6},
                                                    {"fnv1a64", ejecta::fnv1a64_hex("x = 1\n")}}));
  const auto& f = j["frames"];
  EXPECT_EQ(f["kind"], "folder");
  EXPECT_EQ(f["count"], 3);
  EXPECT_EQ(f["width"], 8);
  EXPECT_EQ(f["height"], 6);
  EXPECT_EQ(f["first"], "f1.png");
  EXPECT_EQ(f["last"], "f3.png");
  EXPECT_EQ(f["stat_fnv1a64"], p.frames->stat_fnv1a64);
  EXPECT_FALSE(ejecta::provenance_to_json(ejecta::Provenance{}).contains("frames"));
}

TEST_F(Provenance, AnalyseResultsFollowTheShotAndItsFrames) {
  const fs::path shot = default_shot();
  auto analyse = [&](const std::string& out) {
    const CliRun run = ejecta("analyse default/shot.toml --quiet --out " + out);
    EXPECT_EQ(run.status, 0) << run.err;
    return json::parse(slurp(root_ / out / "results.json"));
  };
  const json first = analyse("first");
  EXPECT_EQ(first["tool"]["version"], EJECTA_VERSION);  // kept beside the provenance
  const json& p = first["made_from"];
  EXPECT_EQ(p["tool_version"], EJECTA_VERSION);
  ASSERT_EQ(p["inputs"].size(), 1u);
  EXPECT_EQ(p["inputs"][0]["role"], "shot");
  EXPECT_EQ(p["inputs"][0]["path"], "default/shot.toml");
  EXPECT_EQ(p["inputs"][0]["fnv1a64"], ejecta::fnv1a64_hex(slurp(shot / "shot.toml")));
  EXPECT_EQ(p["inputs"][0]["bytes"], fs::file_size(shot / "shot.toml"));
  const ejecta::FrameInfo info = ejecta::open_frames(shot / "frames")->info();
  const json& f = p["frames"];
  EXPECT_EQ(f["kind"], "folder");
  EXPECT_EQ(f["count"], info.frames);
  EXPECT_EQ(f["width"], info.width);
  EXPECT_EQ(f["height"], info.height);
  EXPECT_EQ(f["first"], "f0000.png");
  EXPECT_EQ(f["last"], "f0029.png");
  EXPECT_EQ(f["stat_fnv1a64"], ejecta::frames_stat_fnv1a64(shot / "frames"));

  // The shot.toml changed (a comment: the same numbers): its hash follows, the frames' does not.
  std::ofstream(shot / "shot.toml", std::ios::app) << "# checked\n";
  const json edited = analyse("edited");
  EXPECT_NE(edited["made_from"]["inputs"][0]["fnv1a64"], p["inputs"][0]["fnv1a64"]);
  EXPECT_EQ(edited["made_from"]["frames"], f);
  EXPECT_EQ(edited["lines"], first["lines"]);

  // A frame written again: the frames' stat hash follows, the shot.toml's does not.
  const fs::path frame = shot / "frames" / "f0012.png";
  const std::string bytes = slurp(frame);
  std::ofstream(frame, std::ios::binary) << bytes;
  shift_mtime(frame, 5);  // a time surely after the first run's, however coarse the clock
  const json reframed = analyse("reframed");
  EXPECT_EQ(reframed["made_from"]["inputs"], edited["made_from"]["inputs"]);
  EXPECT_NE(reframed["made_from"]["frames"]["stat_fnv1a64"], f["stat_fnv1a64"]);
  EXPECT_EQ(reframed["made_from"]["frames"]["count"], f["count"]);
}

TEST_F(Provenance, ParticlesCurtainNamesItsSnapshots) {
  const fs::path data = fs::path(EJECTA_SOURCE_DIR) / "tests/data/particles";
  fs::copy(data / "two_steps.dump", root_ / "a.dump");
  fs::copy(data / "two_steps.dump.gz", root_ / "b.dump.gz");
  const CliRun run = ejecta("particles a.dump b.dump.gz --bed-height-mm 90 --dt-s 1e-5 --out out");
  ASSERT_EQ(run.status, 0) << run.err;
  const json c = json::parse(slurp(root_ / "out" / "curtain.json"));
  EXPECT_EQ(c["tool"]["version"], EJECTA_VERSION);
  const json& p = c["made_from"];
  EXPECT_EQ(p["tool_version"], EJECTA_VERSION);
  EXPECT_FALSE(p.contains("frames"));
  ASSERT_EQ(p["inputs"].size(), 2u);
  const char* names[] = {"a.dump", "b.dump.gz"};
  for (int i = 0; i < 2; ++i) {
    EXPECT_EQ(p["inputs"][i]["role"], "snapshot");
    EXPECT_EQ(p["inputs"][i]["path"], names[i]);
    // The file as stored: a .gz snapshot's compressed bytes.
    EXPECT_EQ(p["inputs"][i]["fnv1a64"], ejecta::fnv1a64_hex(slurp(root_ / names[i])));
    EXPECT_EQ(p["inputs"][i]["bytes"], fs::file_size(root_ / names[i]));
  }
}

TEST_F(Provenance, BatchSummariesAndShotResults) {
  default_shot();
  std::ofstream(root_ / "batch.toml") << "shots = [\"default/shot.toml\"]\n";
  CliRun run = ejecta("batch batch.toml --quiet --out out");
  ASSERT_EQ(run.status, 0) << run.err;
  const json results = json::parse(slurp(root_ / "out" / "default" / "results.json"));
  const json& shot_p = results["made_from"];
  const json* shot_input = input_with_role(shot_p, "shot");
  const json* manifest_input = input_with_role(shot_p, "manifest");
  ASSERT_TRUE(shot_input && manifest_input) << shot_p.dump(2);
  EXPECT_EQ((*shot_input)["fnv1a64"], ejecta::fnv1a64_hex(slurp(root_ / "default/shot.toml")));
  EXPECT_EQ((*manifest_input)["fnv1a64"], ejecta::fnv1a64_hex(slurp(root_ / "batch.toml")));
  EXPECT_EQ(shot_p["frames"]["stat_fnv1a64"],
            ejecta::frames_stat_fnv1a64(root_ / "default" / "frames"));
  // The resume fingerprint is the same frames' stat hash.
  EXPECT_EQ(json::parse(slurp(root_ / "out" / "default" / "inputs.json"))["frames_fnv1a64"],
            shot_p["frames"]["stat_fnv1a64"]);

  const json summary = json::parse(slurp(root_ / "out" / "summary.json"));
  EXPECT_EQ(summary["made_from"]["tool_version"], EJECTA_VERSION);
  const json* summary_manifest = input_with_role(summary["made_from"], "manifest");
  ASSERT_TRUE(summary_manifest) << summary["made_from"].dump(2);
  EXPECT_EQ((*summary_manifest)["fnv1a64"], (*manifest_input)["fnv1a64"]);
  ASSERT_EQ(summary["shots"].size(), 1u);
  EXPECT_EQ(summary["shots"][0]["made_from"], shot_p);
  ASSERT_GE(summary["rows"].size(), 1u);
  for (const json& row : summary["rows"]) {
    EXPECT_EQ(row["tool_version"], EJECTA_VERSION);
    EXPECT_EQ(row["shot_toml_fnv1a64"], (*shot_input)["fnv1a64"]);
    EXPECT_EQ(row["frames_stat_fnv1a64"], shot_p["frames"]["stat_fnv1a64"]);
  }

  // summary.csv: the same three values in named columns (a plain CSV: no comment lines).
  std::istringstream csv(slurp(root_ / "out" / "summary.csv"));
  std::string header, row;
  ASSERT_TRUE(std::getline(csv, header));
  ASSERT_TRUE(std::getline(csv, row));
  auto fields = [](const std::string& line) {
    std::vector<std::string> out;
    std::stringstream in(line);
    for (std::string f; std::getline(in, f, ',');) out.push_back(f);
    return out;
  };
  const std::vector<std::string> names = fields(header), values = fields(row);
  ASSERT_EQ(names.size(), values.size()) << header << "\n" << row;
  auto column = [&](const std::string& name) {
    for (std::size_t i = 0; i < names.size(); ++i) {
      if (names[i] == name) return values[i];
    }
    ADD_FAILURE() << "no column " << name << " in " << header;
    return std::string();
  };
  EXPECT_EQ(column("tool_version"), EJECTA_VERSION);
  EXPECT_EQ(column("shot_toml_fnv1a64"), (*shot_input)["fnv1a64"].get<std::string>());
  EXPECT_EQ(column("frames_stat_fnv1a64"), shot_p["frames"]["stat_fnv1a64"].get<std::string>());

  // A merge names the shards' summaries it read and keeps each shot's provenance.
  run = ejecta("batch --merge out --out merged");
  ASSERT_EQ(run.status, 0) << run.err;
  const json merged = json::parse(slurp(root_ / "merged" / "summary.json"));
  const json* shard = input_with_role(merged["made_from"], "summary");
  ASSERT_TRUE(shard) << merged["made_from"].dump(2);
  EXPECT_EQ((*shard)["fnv1a64"], ejecta::fnv1a64_hex(slurp(root_ / "out" / "summary.json")));
  EXPECT_EQ(merged["shots"][0]["made_from"], shot_p);
  EXPECT_EQ(slurp(root_ / "merged" / "summary.csv"), slurp(root_ / "out" / "summary.csv"));
}
