// Every sub-command's --help through the built executable (EJECTA_CLI): exit 0, and the text ends
// with examples of that sub-command whose input paths are files of the repository (outputs go
// under results/, which the examples do not need to exist).
#include <unistd.h>

#include <gtest/gtest.h>

#include <filesystem>
#include <sstream>
#include <string>
#include <vector>

#include "cli_support.hpp"

namespace fs = std::filesystem;

namespace {

using ejecta::test::CliRun;

const char* const kCommands[] = {"analyse",   "render", "validate", "info",      "simulate",
                                 "particles", "batch",  "rays",     "tradeoffs", "report"};

class CliHelp : public ::testing::TestWithParam<const char*> {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("ejecta_cli_help_" + std::string(GetParam()) + "_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  fs::path dir_;
};

std::vector<std::string> lines_of(const std::string& text) {
  std::vector<std::string> lines;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) lines.push_back(line);
  while (!lines.empty() && lines.back().find_first_not_of(" \t") == std::string::npos) {
    lines.pop_back();
  }
  return lines;
}

std::vector<std::string> words_of(const std::string& text) {
  std::vector<std::string> words;
  std::istringstream in(text);
  for (std::string w; in >> w;) words.push_back(w);
  return words;
}

// The example lines at the end of the help: those after the last "Examples:".
std::vector<std::string> examples_of(const std::vector<std::string>& lines) {
  std::vector<std::string> examples;
  for (std::size_t i = lines.size(); i-- > 0;) {
    if (lines[i] == "Examples:") {
      examples.assign(lines.begin() + static_cast<std::ptrdiff_t>(i) + 1, lines.end());
      break;
    }
  }
  return examples;
}

}  // namespace

TEST_P(CliHelp, EndsWithExamplesWhosePathsExist) {
  const std::string command = GetParam();
  // From an empty folder: the examples' paths are checked against the source tree, not the cwd.
  const CliRun run = ejecta::test::run_cli(command + " --help", dir_, dir_);
  ASSERT_EQ(run.status, 0) << run.err;
  const std::vector<std::string> lines = lines_of(run.out);
  ASSERT_FALSE(lines.empty());
  const std::vector<std::string> examples = examples_of(lines);
  ASSERT_GE(examples.size(), 1u) << "no \"Examples:\" at the end of:\n" << run.out;
  ASSERT_LE(examples.size(), 2u) << run.out;
  for (const std::string& example : examples) {
    // A command to paste, up to an optional shell comment: "ejecta <command> ...".
    const std::string code = example.substr(0, example.find('#'));
    const std::vector<std::string> words = words_of(code);
    ASSERT_GE(words.size(), 2u) << example;
    EXPECT_EQ(example.rfind("  ejecta " + command + " ", 0), 0u) << example;
    EXPECT_EQ(words[0], "ejecta") << example;
    EXPECT_EQ(words[1], command) << example;
    // Every path it names (and every one its comment names) is in the repository, but outputs.
    for (const std::string& w : words_of(example)) {
      if (w.find('/') == std::string::npos || w.rfind("results/", 0) == 0) continue;
      EXPECT_TRUE(fs::exists(fs::path(EJECTA_SOURCE_DIR) / w))
          << "`" << command << " --help` names " << w << ", not in the repository: " << example;
    }
  }
}

INSTANTIATE_TEST_SUITE_P(EverySubCommand, CliHelp, ::testing::ValuesIn(kCommands),
                         [](const auto& info) { return std::string(info.param); });

TEST(CliHelpRender, SaysItRendersCurtainsAndParticles) {
  const fs::path dir =
      fs::temp_directory_path() / ("ejecta_cli_help_render_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const CliRun run = ejecta::test::run_cli("render --help", dir);
  fs::remove_all(dir);
  ASSERT_EQ(run.status, 0) << run.err;
  EXPECT_NE(run.out.find("analytic curtain"), std::string::npos) << run.out;
  EXPECT_NE(run.out.find("particle snapshots"), std::string::npos) << run.out;
  EXPECT_NE(run.out.find("[particles]"), std::string::npos) << run.out;
}
