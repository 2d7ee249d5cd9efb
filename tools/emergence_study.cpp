// The emergence study (emergence.hpp): curtain patches where nothing is put in, colliding with the
// paper's material, against the controls (collisions off, elastic), and the scans of restitution,
// fluctuation ratio and launch density, over seeds.
//   build/emergence_study [--seeds N] [--first-seed N] [--out DIR] [--only NAME]
// Writes DIR/emergence.csv (every run's every snapshot), DIR/emergence.md (the table of
// docs/paper.md) and DIR/emergence.png (significance and theta_c against t / t_e); prints the
// table. Defaults: 4 seeds from 1, DIR = emergence.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "ejecta/core/atomic_file.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/report/plot.hpp"
#include "ejecta/studies/emergence.hpp"

namespace {

using ejecta::EmergenceOptions;
using ejecta::EmergenceResult;

struct Variant {
  std::string name;  // a row of the table
  std::string scan;  // which scan it belongs to
  std::function<void(EmergenceOptions&)> set;
};

std::vector<Variant> variants() {
  std::vector<Variant> v;
  v.push_back({"no collisions", "control", [](EmergenceOptions& o) { o.collisions = false; }});
  v.push_back({"e = 0.1, no friction", "control", [](EmergenceOptions& o) { o.friction = false; }});
  for (double e : {0.1, 0.3, 0.6, 0.9, 1.0}) {
    char name[32];
    std::snprintf(name, sizeof name, "e = %.1f", e);
    v.push_back({name, "restitution", [e](EmergenceOptions& o) { o.material.restitution = e; }});
  }
  for (double f : {0.01, 0.05, 0.1}) {
    char name[32];
    std::snprintf(name, sizeof name, "f = %.2f", f);
    v.push_back({name, "fluctuation", [f](EmergenceOptions& o) { o.fluctuation_ratio = f; }});
  }
  for (double d : {0.5, 2.0, 4.0}) {
    char name[32];
    std::snprintf(name, sizeof name, "density x %.1f", d);
    v.push_back({name, "density", [d](EmergenceOptions& o) { o.density = d; }});
  }
  return v;
}

struct MeanSe {
  int n = 0;
  double mean = 0.0, se = 0.0;
};

MeanSe mean_se(const std::vector<double>& x) {
  MeanSe m;
  m.n = static_cast<int>(x.size());
  if (x.empty()) return m;
  for (double v : x) m.mean += v;
  m.mean /= m.n;
  if (m.n > 1) {
    double ss = 0.0;
    for (double v : x) ss += (v - m.mean) * (v - m.mean);
    m.se = std::sqrt(ss / (m.n - 1) / m.n);
  }
  return m;
}

std::string fmt(const MeanSe& m, const char* f) {
  if (m.n == 0) return "-";
  char a[32], b[32];
  std::snprintf(a, sizeof a, f, m.mean);
  std::snprintf(b, sizeof b, f, m.se);
  return std::string(a) + " +- " + b;
}

std::string opt(const std::optional<double>& v) {
  if (!v) return "";
  char s[32];
  std::snprintf(s, sizeof s, "%.6g", *v);
  return s;
}

int usage(const char* why) {
  std::fprintf(stderr,
               "emergence_study: %s\nusage: emergence_study [--seeds N] [--first-seed N] "
               "[--out DIR] [--only NAME]\n",
               why);
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  int seeds = 4, first = 1;
  std::filesystem::path out = "emergence";
  std::string only;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    const char* v = i + 1 < argc ? argv[i + 1] : nullptr;
    auto count = [&](int& target, int lo) {
      if (!v) return false;
      char* end = nullptr;
      const long n = std::strtol(v, &end, 10);
      if (*end != '\0' || n < lo) return false;
      target = static_cast<int>(n);
      ++i;
      return true;
    };
    if (a == "--seeds") {
      if (!count(seeds, 1)) return usage("--seeds needs a count >= 1");
    } else if (a == "--first-seed") {
      if (!count(first, 1)) return usage("--first-seed needs a seed >= 1");
    } else if (a == "--out" && v) {
      out = v, ++i;
    } else if (a == "--only" && v) {
      only = v, ++i;
    } else {
      return usage(("unknown or incomplete option " + a).c_str());
    }
  }
  try {
    std::filesystem::create_directories(out);
    std::ostringstream csv;
    csv << "variant,scan,seed,grains,joined,t_e_s,coverage,t_over_te,colliding,particles,status,"
           "significance,theta_rad,theta_err_rad,va_over_vr,va_over_vr_err,ratio,ratio_err,"
           "freeze_t_over_te\n";
    std::ostringstream md;
    md << "| run | scan | grains | joined | ok snapshots | largest significance (at t / t_e) "
          "| significance at 8 t_e | excess over no collisions at 8 t_e | <v_a>/<v_r> at 8 t_e "
          "| of no collisions' | theta_c where ok (rad) | theta_c / (<v_a>/<v_r>) |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|---|\n";
    ejecta::Figure sig;
    sig.title = "Excess power over the Poisson floor, mean of the seeds";
    sig.x_label = "t / t#de#u";
    sig.y_label = "significance (standard errors)";
    int colour = 0;
    auto write_csv = [&](const std::string& name, const std::string& scan, int s,
                         const EmergenceResult& r) {
      for (const ejecta::EmergenceTime& t : r.times) {
        const ejecta::ParticleAnalysis& p = t.analysis;
        csv << '"' << name << "\"," << scan << ',' << s << ',' << r.grains << ',' << r.joined << ','
            << r.expansion_time_s << ',' << r.launch_coverage << ',' << t.t_over_te << ','
            << (t.colliding ? 1 : 0) << ',' << p.particles << ',' << p.status << ','
            << opt(p.significance) << ',' << opt(p.theta_rad) << ',' << opt(p.theta_err_rad) << ','
            << opt(p.va_over_vr) << ',' << opt(p.va_over_vr_err) << ',' << opt(t.ratio) << ','
            << opt(t.ratio_err) << ',' << opt(r.freeze_t_over_te) << '\n';
      }
    };
    for (const Variant& var : variants()) {
      if (!only.empty() && var.name != only) continue;
      // Each run beside its control: the same options and seed (the same launches) without
      // collisions, whose counts are exactly Poisson.
      std::vector<EmergenceResult> runs, controls;
      for (int s = first; s < first + seeds; ++s) {
        EmergenceOptions o;
        var.set(o);
        o.seed = static_cast<std::uint64_t>(s);
        runs.push_back(ejecta::run_emergence(o));
        o.collisions = false;
        controls.push_back(ejecta::run_emergence(o));
        for (const EmergenceResult* r : {&runs.back(), &controls.back()})
          if (r->status != "ok") throw std::runtime_error(var.name + ": " + r->message);
        write_csv(var.name, var.scan, s, runs.back());
        const ejecta::ParticleAnalysis& last = runs.back().times.back().analysis;
        std::fprintf(stderr, "%s seed %d: %ld grains, %ld joined, last %s (significance %.1f)\n",
                     var.name.c_str(), s, runs.back().grains, runs.back().joined,
                     last.status.c_str(), last.significance.value_or(0.0));
      }
      // The row: over seeds; theta_c and the ratio over every "ok" snapshot of every seed.
      const std::size_t nt = runs.front().times.size();
      std::vector<double> mean_sig(nt, 0.0), se_sig(nt, 0.0);
      for (std::size_t k = 0; k < nt; ++k) {
        std::vector<double> a;
        for (const EmergenceResult& r : runs)
          a.push_back(r.times[k].analysis.significance.value_or(0.0));
        const MeanSe m = mean_se(a);
        mean_sig[k] = m.mean, se_sig[k] = m.se;
      }
      std::size_t kmax = 0;
      for (std::size_t k = 1; k < nt; ++k)
        if (mean_sig[k] > mean_sig[kmax]) kmax = k;
      std::vector<double> excess, va, va_rel, th, ra;
      int ok = 0, snaps = 0;
      for (std::size_t j = 0; j < runs.size(); ++j) {
        const ejecta::ParticleAnalysis& p = runs[j].times.back().analysis;
        const ejecta::ParticleAnalysis& c = controls[j].times.back().analysis;
        excess.push_back(p.significance.value_or(0.0) - c.significance.value_or(0.0));
        if (p.va_over_vr) va.push_back(*p.va_over_vr);
        if (p.va_over_vr && c.va_over_vr) va_rel.push_back(*p.va_over_vr / *c.va_over_vr);
        for (const ejecta::EmergenceTime& t : runs[j].times) {
          ++snaps;
          if (t.analysis.status != "ok") continue;
          ++ok, th.push_back(*t.analysis.theta_rad);
          if (t.ratio) ra.push_back(*t.ratio);
        }
      }
      char peak[64];
      std::snprintf(peak, sizeof peak, "%.1f +- %.1f (%.2g)", mean_sig[kmax], se_sig[kmax],
                    runs.front().times[kmax].t_over_te);
      md << "| " << var.name << " | " << var.scan << " | " << runs.front().grains << " | "
         << runs.front().joined << " | " << ok << " / " << snaps << " | " << peak << " | "
         << fmt(MeanSe{static_cast<int>(runs.size()), mean_sig[nt - 1], se_sig[nt - 1]}, "%.1f")
         << " | " << fmt(mean_se(excess), "%.1f") << " | " << fmt(mean_se(va), "%.4f") << " | "
         << fmt(mean_se(va_rel), "%.3f") << " | " << fmt(mean_se(th), "%.3f") << " | "
         << fmt(mean_se(ra), "%.1f") << " |\n";
      if (var.scan == "control" || var.scan == "restitution" || var.name == "density x 4.0") {
        ejecta::Series line;
        line.label = var.name;
        line.markers = true;
        line.colour = colour++;
        for (std::size_t k = 0; k < nt; ++k) {
          line.x.push_back(runs.front().times[k].t_over_te);
          line.y.push_back(mean_sig[k]);
          line.y_err.push_back(se_sig[k]);
        }
        sig.series.push_back(line);
      }
    }
    ejecta::Series floor5;
    floor5.label = "5 standard errors: \"ok\"";
    floor5.dashed = true;
    floor5.colour = 7;
    floor5.x = {0.25, 8.0};
    floor5.y = {5.0, 5.0};
    sig.series.push_back(floor5);
    sig.log_x = true;
    ejecta::write_file_atomic(out / "emergence.csv", csv.str());
    ejecta::write_file_atomic(out / "emergence.md", md.str());
    ejecta::write_figure(sig, out / "emergence.png");
    std::cout << md.str();
  } catch (const ejecta::InputError& e) {
    std::fprintf(stderr, "emergence_study: %s\n", e.what());
    return 2;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "emergence_study: %s\n", e.what());
    return 1;
  }
  return 0;
}
