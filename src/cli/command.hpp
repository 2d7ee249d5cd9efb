// The CLI's sub-command registry. Each src/cli/<name>.cpp registers one sub-command with a static
// `const bool registered = ejecta::cli::register_command({...});` so adding a command touches only
// its own file. Commands stay thin: parse options, call the library, write, return an exit code.
#pragma once

#include <functional>
#include <initializer_list>
#include <string>
#include <string_view>

#include <CLI/CLI.hpp>

namespace ejecta::cli {

struct Command {
  std::string name;
  std::string description;
  int order = 100;  // position in --help
  // Adds the options to the sub-command `sub` and returns the function that runs it (exit code).
  // InputError thrown by the runner becomes one line on stderr and exit status 2.
  std::function<std::function<int()>(CLI::App& sub)> setup;
};

bool register_command(Command command);

// The end of a sub-command's --help (CLI::App::footer): `text` (may be empty), then "Examples:"
// and one command per line, each run from the repository's root on the files it ships. Outputs
// go under results/ (tests/cli_help_test.cpp checks every other path an example names).
inline std::string help_footer(std::string_view text,
                               std::initializer_list<std::string_view> examples) {
  std::string out(text);
  if (!out.empty()) out += "\n\n";
  out += "Examples:";
  for (std::string_view e : examples) {
    out += "\n  ";
    out += e;
  }
  return out;
}

// Exit codes (docs/results.md, "Exit status").
inline constexpr int kExitOk = 0;
inline constexpr int kExitBadInput = 2;

}  // namespace ejecta::cli
