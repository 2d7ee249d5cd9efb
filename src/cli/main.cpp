// ejecta: one executable, one sub-command per job (docs/results.md).
#include <malloc.h>

#include <algorithm>
#include <cstdio>
#include <exception>
#include <iostream>
#include <vector>

#include "command.hpp"
#include "ejecta/core/error.hpp"

namespace ejecta::cli {

static std::vector<Command>& registry() {
  static std::vector<Command> commands;
  return commands;
}

bool register_command(Command command) {
  registry().push_back(std::move(command));
  return true;
}

}  // namespace ejecta::cli

int main(int argc, char** argv) {
  using namespace ejecta::cli;
  // Frames are decoded on worker threads into buffers of a few hundred kB that the analysis frees
  // on its own thread. With glibc's defaults each such buffer goes back to the kernel and is
  // faulted in again for the next frame (bench/process_floor.sh: 0.29 s instead of 0.18 s on two
  // threads); kept in the heap, they are reused.
  mallopt(M_MMAP_THRESHOLD, 32 << 20);
  mallopt(M_TRIM_THRESHOLD, 128 << 20);
  CLI::App app{"ejecta: crater-ray patterns in ejecta curtains (Kadono et al.'s theta_c)"};
  app.set_version_flag("--version", std::string("ejecta ") + EJECTA_VERSION);
  app.require_subcommand(1);

  auto commands = registry();
  std::sort(commands.begin(), commands.end(),
            [](const Command& a, const Command& b) { return a.order < b.order || (a.order == b.order && a.name < b.name); });
  std::vector<std::pair<CLI::App*, std::function<int()>>> runners;
  for (const auto& command : commands) {
    CLI::App* sub = app.add_subcommand(command.name, command.description);
    runners.emplace_back(sub, command.setup(*sub));
  }

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    int code = app.exit(e);
    return code == 0 ? 0 : kExitBadInput;
  }

  for (auto& [sub, run] : runners) {
    if (!sub->parsed()) continue;
    try {
      return run();
    } catch (const ejecta::InputError& e) {
      std::cerr << "ejecta " << sub->get_name() << ": " << e.what() << "\n";
      return kExitBadInput;
    } catch (const std::exception& e) {
      std::cerr << "ejecta " << sub->get_name() << ": internal error: " << e.what() << "\n";
      return 1;
    }
  }
  return kExitBadInput;
}
