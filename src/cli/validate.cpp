// `ejecta validate SCENE.toml [--out DIR] [--tolerance X]`: render -> analyse -> compare with the
// truth. Exit 0 when every ok window is within the tolerance (and one is ok), 1 otherwise.
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <memory>
#include <optional>

#include "command.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/render/render.hpp"

namespace {

namespace fs = std::filesystem;

struct Opts {
  std::string scene;
  std::string out;
  std::optional<double> tolerance;
};

// A fresh private folder under the system's temporary directory.
fs::path make_temp_dir() {
  std::string pattern = (fs::temp_directory_path() / "ejecta-validate-XXXXXX").string();
  if (!::mkdtemp(pattern.data()))
    throw ejecta::InputError(pattern + ": cannot create a temporary folder");
  return pattern;
}

const bool registered = ejecta::cli::register_command(
    {"validate", "Render a scene, analyse it, compare theta_c with the truth", 21,
     [](CLI::App& sub) {
       auto opts = std::make_shared<Opts>();
       sub.footer(ejecta::cli::help_footer(
           "Exit status: 0 when every ok window is within the tolerance, 1 otherwise, 2 for bad "
           "input.",
           {"ejecta validate scenes/synthetic/default.toml",
            "ejecta validate scenes/synthetic/noisy_blurred.toml --out results/noisy_blurred"}));
       sub.add_option("SCENE", opts->scene, "analytic render scene TOML (scenes/synthetic/)")
           ->required();
       sub.add_option("--out", opts->out,
                      "keep the rendered shot here (default: a temporary folder)");
       sub.add_option("--tolerance", opts->tolerance,
                      "largest |theta / truth - 1| per ok window (default: the scene's, 0.03)")
           ->check(CLI::PositiveNumber);
       return std::function<int()>([opts] {
         const ejecta::RenderScene scene = ejecta::load_render_scene(opts->scene);
         const bool temporary = opts->out.empty();
         const fs::path dir = temporary ? make_temp_dir() : fs::path(opts->out);
         struct Cleanup {
           fs::path dir;
           bool active;
           ~Cleanup() {
             std::error_code ec;
             if (active) fs::remove_all(dir, ec);
           }
         } cleanup{dir, temporary};
         const ejecta::ValidationReport report =
             ejecta::validate_scene(scene, dir, opts->tolerance.value_or(scene.tolerance));
         std::cout << "scene " << scene.name << " (" << opts->scene
                   << "), theta_c = " << scene.pattern.theta_c_rad << " rad"
                   << (temporary ? "" : ", shot in " + dir.string()) << "\n"
                   << report.table();
         return report.passed() ? ejecta::cli::kExitOk : 1;
       });
     }});

}  // namespace
