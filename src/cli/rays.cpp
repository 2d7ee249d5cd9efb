// `ejecta rays SITE.toml --out DIR`: theta_c of a real crater's rays on an orbital map.
#include <filesystem>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "command.hpp"
#include "ejecta/analysis/rays.hpp"

namespace {

struct Opts {
  std::string site;
  std::string out;
};

int run_rays(const Opts& opts) {
  std::vector<std::string> warnings;
  const ejecta::Site site = ejecta::load_site(opts.site, &warnings);
  for (const std::string& w : warnings) std::cerr << "warning: " << w << "\n";
  // Everything that can fail on bad input (the map file) happens before anything is written.
  const ejecta::RayMap map = ejecta::RayMap::load(site.map, site.body_radius_km, site.config_path);
  const ejecta::RaysResult result = ejecta::analyse_site(site, map);
  const std::filesystem::path dir = opts.out.empty() ? std::filesystem::path("results") / site.name
                                                     : std::filesystem::path(opts.out);
  ejecta::write_rays(result, site, map, dir);
  std::cout << ejecta::rays_table(result);
  std::cout << "results: " << (dir / "results.json").string() << "\n";
  return ejecta::cli::kExitOk;
}

const bool registered = ejecta::cli::register_command(
    {"rays", "Measure theta_c of real crater rays on an orbital map (rings on the sphere)", 60,
     [](CLI::App& sub) {
       auto opts = std::make_shared<Opts>();
       sub.footer(ejecta::cli::help_footer(
           "", {"ejecta rays sites/moon_lroc.toml --out results/moon_lroc",
                "ejecta rays sites/mercury_mdis_debussy.toml --out results/debussy"}));
       sub.add_option("SITE", opts->site, "SITE.toml: the map, the body and the craters")
           ->required();
       sub.add_option("--out", opts->out, "output directory (default: results/<site name>)");
       return std::function<int()>([opts] { return run_rays(*opts); });
     }});

}  // namespace
