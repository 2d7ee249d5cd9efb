// Running the built `ejecta` (EJECTA_CLI) from tests: exit code, stdout and stderr.
#pragma once

#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include "test_support.hpp"

namespace ejecta::test {

struct CliRun {
  int status = -1;  // the exit code; -1 when the process did not exit normally
  std::string out, err;
};

// `s` as one shell word: single-quoted, embedded quotes escaped.
inline std::string shell_quote(const std::string& s) {
  std::string out = "'";
  for (char c : s) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}

// `ejecta ARGS` through the shell (ARGS quoted by the caller), run in `cwd` when given, its
// output captured in `scratch`.
inline CliRun run_cli(const std::string& args, const std::filesystem::path& scratch,
                      const std::filesystem::path& cwd = {}) {
  const auto out = scratch / "stdout.txt", err = scratch / "stderr.txt";
  const std::string cd = cwd.empty() ? std::string() : "cd " + shell_quote(cwd.string()) + " && ";
  const std::string cmd = cd + shell_quote(EJECTA_CLI) + " " + args + " > " + shell_quote(out.string()) +
                          " 2> " + shell_quote(err.string());
  const int raw = std::system(cmd.c_str());
  CliRun r;
  r.status = WIFEXITED(raw) ? WEXITSTATUS(raw) : -1;
  r.out = slurp(out);
  r.err = slurp(err);
  return r;
}

}  // namespace ejecta::test
