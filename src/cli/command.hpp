// The CLI's sub-command registry. Each src/cli/<name>.cpp registers one sub-command with a static
// `const bool registered = ejecta::cli::register_command({...});` so adding a command touches only
// its own file. Commands stay thin: parse options, call the library, write, return an exit code.
#pragma once

#include <functional>
#include <string>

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

// Exit codes (CONTRACT.md).
inline constexpr int kExitOk = 0;
inline constexpr int kExitBadInput = 2;

}  // namespace ejecta::cli
