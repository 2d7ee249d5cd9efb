// The coverage study of theta_c's error bars on grainy curtains (coverage.hpp), as a table.
//   build/coverage_study [--cox N] [--control N] [--seeds N] [--windows N] [--first-seed N]
//                        [--scene SCENE] [--csv FILE] [--no-clusters]
// Defaults (CoverageOptions): 600 Cox windows, 40 pattern-free ones, the cluster curtain of
// scenes/paper_scaled.toml (the source tree's, or --scene) over 60 seeds of 5 windows. Prints the
// Markdown table of docs/validation.md; --csv writes every window's record.
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <string>

#include "ejecta/core/error.hpp"
#include "ejecta/studies/coverage.hpp"

namespace {

int usage(const char* why) {
  std::fprintf(stderr,
               "coverage_study: %s\nusage: coverage_study [--cox N] [--control N] [--seeds N] "
               "[--windows N] [--first-seed N] [--scene SCENE] [--csv FILE] [--no-clusters]\n",
               why);
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  ejecta::CoverageOptions o;
  o.cluster_scene = std::string(EJECTA_SOURCE_DIR) + "/scenes/paper_scaled.toml";
  std::string csv;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&]() -> const char* { return i + 1 < argc ? argv[++i] : nullptr; };
    auto count = [&](int& target) {
      const char* v = value();
      if (!v) return false;
      char* end = nullptr;
      const long n = std::strtol(v, &end, 10);
      if (*end != '\0' || n < 0) return false;
      target = static_cast<int>(n);
      return true;
    };
    if (a == "--cox") {
      if (!count(o.cox_windows)) return usage("--cox needs a count");
    } else if (a == "--control") {
      if (!count(o.control_windows)) return usage("--control needs a count");
    } else if (a == "--seeds") {
      if (!count(o.cluster_seeds)) return usage("--seeds needs a count");
    } else if (a == "--windows") {
      if (!count(o.cluster_windows)) return usage("--windows needs a count");
    } else if (a == "--first-seed") {
      int first = 0;
      if (!count(first) || first < 1) return usage("--first-seed needs a seed >= 1");
      o.first_seed = static_cast<std::uint64_t>(first);
    } else if (a == "--scene") {
      const char* v = value();
      if (!v) return usage("--scene needs a file");
      o.cluster_scene = v;
    } else if (a == "--csv") {
      const char* v = value();
      if (!v) return usage("--csv needs a file");
      csv = v;
    } else if (a == "--no-clusters") {
      o.cluster_scene.clear();
    } else {
      return usage(("unknown argument " + a).c_str());
    }
  }
  try {
    const ejecta::CoverageStudy study = ejecta::run_coverage_study(o, [](int done, int total) {
      std::fprintf(stderr, "\rcoverage_study: %d / %d shots", done, total);
      if (done == total) std::fprintf(stderr, "\n");
    });
    std::cout << study.table();
    // How alike one seed's windows are (the cluster curtain: one curtain at several times).
    for (const ejecta::CoverageRow& r : study.rows) {
      if (r.model != "cluster") continue;
      const auto rho = ejecta::pull_correlation(study.records, r.model, r.estimator);
      if (rho)
        std::printf("cluster, %s: pull correlation between windows of one seed %+.2f\n",
                    r.estimator.c_str(), *rho);
    }
    if (!csv.empty()) {
      std::ofstream out(csv);
      out << study.csv();
      if (!out) {
        std::fprintf(stderr, "coverage_study: %s: cannot be written\n", csv.c_str());
        return 2;
      }
    }
  } catch (const ejecta::InputError& e) {
    std::fprintf(stderr, "coverage_study: %s\n", e.what());
    return 2;
  }
  return 0;
}
