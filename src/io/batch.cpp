// Batch re-analysis: manifest -> planned shots -> worker threads -> DIR/<shot>/ + summaries.
//
// Each shot goes through the same functions as `ejecta analyse` (parse_shot, analyse_shot,
// write_results); only the bookkeeping around them is here: the manifest, the resume fingerprint,
// failure isolation, the summary statistics and the merge of shards.
#include "ejecta/io/batch.hpp"

#include <fnmatch.h>

#include <algorithm>
#include <atomic>
#include <charconv>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <mutex>
#include <set>
#include <sstream>
#include <system_error>
#include <thread>

#include <toml++/toml.h>

#include "ejecta/analysis/analysis.hpp"
#include "ejecta/core/config.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/core/text.hpp"
#include "ejecta/io/io.hpp"
#include "ejecta/stages/frames.hpp"
#include "ejecta/stages/provenance.hpp"

namespace ejecta {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

std::string toml_text(const toml::table& table) {
  std::ostringstream out;
  out << toml::toml_formatter(table);
  return out.str() + "\n";
}

// Tables merge key by key; everything else (values, arrays, arrays of tables) replaces.
void merge_into(toml::table& base, const toml::table& over) {
  for (const auto& [key, node] : over) {
    toml::node* mine = base.get(key);
    if (mine && mine->is_table() && node.is_table()) {
      merge_into(*mine->as_table(), *node.as_table());
    } else {
      base.insert_or_assign(key, node);
    }
  }
}

using config::read_text;

bool has_wildcard(const std::string& s) { return s.find_first_of("*?[") != std::string::npos; }

void glob_walk(const fs::path& dir, const std::vector<std::string>& parts, std::size_t i,
               std::set<fs::path>& found) {
  std::error_code ec;
  if (i == parts.size()) {
    if (fs::is_regular_file(dir, ec)) found.insert(dir.lexically_normal());
    return;
  }
  const std::string& part = parts[i];
  if (part == "**") {
    glob_walk(dir, parts, i + 1, found);  // zero folders
    for (fs::directory_iterator it(dir, fs::directory_options::skip_permission_denied, ec), end;
         !ec && it != end; it.increment(ec)) {
      const std::string name = it->path().filename().string();
      if (!name.empty() && name[0] != '.' && it->is_directory(ec)) glob_walk(it->path(), parts, i, found);
    }
    return;
  }
  if (!has_wildcard(part)) {
    glob_walk(dir / part, parts, i + 1, found);
    return;
  }
  for (fs::directory_iterator it(dir, fs::directory_options::skip_permission_denied, ec), end;
       !ec && it != end; it.increment(ec)) {
    const std::string name = it->path().filename().string();
    if (::fnmatch(part.c_str(), name.c_str(), FNM_PERIOD) == 0) {
      glob_walk(it->path(), parts, i + 1, found);
    }
  }
}

const char* status_name(BatchShot::Status s) {
  switch (s) {
    case BatchShot::Status::Analysed: return "analysed";
    case BatchShot::Status::Skipped: return "skipped";
    case BatchShot::Status::Failed: return "failed";
  }
  return "?";
}

// Everything write_results (and this file) puts in a shot's folder; removed when a shot fails so
// no earlier run's numbers are mistaken for this run's. inputs.json first: the "complete" mark.
void remove_shot_results(const fs::path& dir) {
  std::error_code ec;
  fs::remove(dir / "inputs.json", ec);
  remove_results(dir);
  fs::remove(dir, ec);  // only when empty (fs::remove does not remove a non-empty folder)
}

// A shot as planned: parsed (or failed to parse), with the text its fingerprint is made of.
struct Planned {
  std::string name;
  BatchEntry entry;
  std::string config_text;
  std::optional<Shot> shot;
  std::string error;  // when the shot could not be parsed
  std::vector<std::string> warnings;
};

Planned plan_shot(const BatchEntry& entry) {
  Planned p;
  p.entry = entry;
  p.name = entry.shot_toml.parent_path().filename().string();  // parse_shot's default name
  const std::string origin = entry.shot_toml.string();
  try {
    p.config_text = read_text(entry.shot_toml);
    const std::string merged =
        merge_toml(p.config_text, entry.overrides, origin, entry.origin + " override");
    if (!entry.overrides.empty()) {
      // The name as the overrides leave it, for the failure record if parse_shot throws.
      const toml::table root = config::parse_toml(merged, origin);
      if (auto n = root["name"].value<std::string>()) p.name = *n;
    }
    try {
      p.shot = parse_shot(merged, entry.shot_toml, &p.warnings);
    } catch (const InputError& e) {
      if (entry.overrides.empty()) throw;
      throw InputError(std::string(e.what()) + " (with the overrides of " + entry.origin + ")");
    }
    p.name = p.shot->name;
  } catch (const InputError& e) {
    p.error = e.what();
  }
  return p;
}

void write_failures_csv(const fs::path& out, const std::vector<BatchFailure>& failures) {
  std::string csv = "shot,file,reason\n";
  for (const BatchFailure& f : failures) {
    csv += csv_field(f.shot) + "," + csv_field(f.file) + "," + csv_field(f.reason) + "\n";
  }
  write_file_atomic(out / "failures.csv", csv);
}

// `provenance`: what the batch itself read (the manifest file, or the merged shards' summaries);
// each shot's own is in its entry of "shots", as its results.json has it.
void write_summaries(const fs::path& out, const BatchResult& result, const TauRange& range,
                     const Provenance& provenance) {
  json j = summary_json(result.summary, range);
  j["made_from"] = json(provenance_to_json(provenance));
  json shots = json::array();
  for (const BatchShot& s : result.shots) {
    shots.push_back({{"name", s.name},
                     {"shot_toml", s.shot_toml.string()},
                     {"status", status_name(s.status)},
                     {"made_from", s.provenance}});
  }
  json failures = json::array();
  for (const BatchFailure& f : result.failures) {
    failures.push_back({{"shot", f.shot}, {"file", f.file}, {"reason", f.reason}});
  }
  j["shots"] = std::move(shots);
  j["failures"] = std::move(failures);
  write_file_atomic(out / "summary.csv", summary_csv(result.summary, range));
  write_file_atomic(out / "summary.json", j.dump(2) + "\n");
  write_failures_csv(out, result.failures);
}

void make_out_dir(const fs::path& out) {
  std::error_code ec;
  fs::create_directories(out, ec);
  if (ec || !fs::is_directory(out)) {
    throw InputError(out.string() + ": cannot create the output folder (" +
                     (ec ? ec.message() : std::string("not a directory")) + ")");
  }
  remove_stale_temporaries(out);  // summaries a killed run was writing
}

}  // namespace

// -----------------------------------------------------------------------------------------------
// Manifest

std::string merge_toml(const std::string& base, const std::string& overrides,
                       const std::string& base_origin, const std::string& overrides_origin) {
  if (overrides.empty()) return base;  // byte for byte what `ejecta analyse` parses
  toml::table root = config::parse_toml(base, base_origin);
  const toml::table over = config::parse_toml(overrides, overrides_origin);
  merge_into(root, over);
  return toml_text(root);
}

std::vector<fs::path> glob_files(const std::string& pattern, const fs::path& base) {
  const fs::path p(pattern);
  fs::path start = p.is_absolute() ? p.root_path() : base;
  std::vector<std::string> parts;
  for (const fs::path& part : p.relative_path()) {
    const std::string s = part.string();
    if (!s.empty() && s != ".") parts.push_back(s);
  }
  std::set<fs::path> found;
  glob_walk(start, parts, 0, found);
  return {found.begin(), found.end()};
}

namespace {

// A manifest file's keys; its overrides are free-form here and checked as shot.toml once merged.
const config::Schema& manifest_schema() {
  static const config::Schema schema = {
      {"", {"shots"}},
      {"[override]", {"*"}},
      {"[[shot]]", {"path"}},
      {"[shot.override]", {"*"}},
  };
  return schema;
}

// `key` of `t`: a path or glob, or an array of them.
std::vector<std::string> patterns_of(const config::Table& t, std::string_view key) {
  const toml::node* node = t.node(key);
  if (auto s = node->value_exact<std::string>()) return {*s};
  if (!node->is_array()) t.fail(key, "expected a string or an array of strings");
  return *t.strings(key);
}

}  // namespace

std::vector<std::string> manifest_keys() {
  return manifest_schema().keys();
}

Manifest load_manifest(const fs::path& path) {
  Manifest m;
  m.path = path;
  const std::string origin = path.string();
  std::error_code ec;
  if (fs::is_directory(path, ec)) {
    std::vector<fs::path> files;
    fs::recursive_directory_iterator it(path, fs::directory_options::skip_permission_denied, ec);
    if (ec) throw InputError(origin + ": cannot read the folder (" + ec.message() + ")");
    for (fs::recursive_directory_iterator end; it != end; it.increment(ec)) {
      if (ec) throw InputError(origin + ": cannot read the folder (" + ec.message() + ")");
      const std::string name = it->path().filename().string();
      if (it->is_directory(ec)) {
        if (!name.empty() && name[0] == '.') it.disable_recursion_pending();
        continue;
      }
      if (name == "shot.toml" && it->is_regular_file(ec)) files.push_back(it->path());
    }
    if (files.empty()) throw InputError(origin + ": no shot.toml found in the folder");
    std::sort(files.begin(), files.end());
    for (const fs::path& f : files) {
      m.entries.push_back({fs::absolute(f).lexically_normal(), "", origin});
    }
    return m;
  }

  const config::Document doc = config::Document::load(path, manifest_schema());
  const config::Table top = doc.root();
  const fs::path base = fs::absolute(path).lexically_normal().parent_path();
  auto match = [&](const std::string& pattern, const std::string& where) {
    if (pattern.empty()) throw InputError(origin + ": " + where + ": empty path");
    std::vector<fs::path> files = glob_files(pattern, base);
    if (files.empty()) {
      throw InputError(origin + ": " + where + ": \"" + pattern + "\" matches no file");
    }
    for (fs::path& f : files) f = fs::absolute(f).lexically_normal();
    return files;
  };

  toml::table global;
  if (const config::Table over = top.table("override"); over.present()) global = *over.raw();
  const std::string global_text = global.empty() ? "" : toml_text(global);

  // [[shot]] entries first: a file they name is not run again by `shots`.
  std::set<fs::path> with_entry;
  std::vector<BatchEntry> entries;
  for (const config::Table& t : top.tables("shot")) {
    if (!t.has("path")) t.missing("path");
    toml::table over = global;
    if (const config::Table own = t.table("override"); own.present()) merge_into(over, *own.raw());
    const std::string over_text = over.empty() ? "" : toml_text(over);
    for (const std::string& pattern : patterns_of(t, "path")) {
      for (const fs::path& f : match(pattern, t.where("path"))) {
        with_entry.insert(f);
        entries.push_back({f, over_text, origin + " " + t.label()});
      }
    }
  }
  std::set<fs::path> listed;
  if (top.has("shots")) {
    for (const std::string& pattern : patterns_of(top, "shots")) {
      for (const fs::path& f : match(pattern, "shots")) {
        if (with_entry.count(f) || !listed.insert(f).second) continue;
        entries.push_back({f, global_text, origin});
      }
    }
  }
  if (entries.empty()) throw InputError(origin + ": no shots (give shots = [...] or [[shot]])");
  m.entries = std::move(entries);
  return m;
}

// -----------------------------------------------------------------------------------------------
// Fingerprint

json input_fingerprint(const std::string& config_text, const std::string& overrides,
                       const fs::path& source) {
  Fnv1a64 config;
  config.add_field(config_text);
  config.add_field(overrides);
  std::uint64_t files = 0;
  const std::string frames = frames_stat_fnv1a64(source, &files);
  return {{"config_fnv1a64", config.hex()},
          {"frames_fnv1a64", frames},
          {"frame_files", files},
          {"source", source.string()}};
}

// -----------------------------------------------------------------------------------------------
// Running

BatchResult run_batch(const Manifest& manifest, const fs::path& out, const BatchOptions& options) {
  const auto start = std::chrono::steady_clock::now();
  if (options.shard_count < 1 || options.shard_index < 0 ||
      options.shard_index >= options.shard_count) {
    throw InputError("shard " + std::to_string(options.shard_index) + "/" +
                     std::to_string(options.shard_count) + ": expected i/n with 0 <= i < n");
  }
  if (!(std::isfinite(options.range.lo) && std::isfinite(options.range.hi) &&
        options.range.lo < options.range.hi)) {
    throw InputError("t/tau range: expected LO < HI, both finite");
  }

  // Plan: parse every shot (cheap) to know its name; a shot that does not parse is a failure.
  std::vector<Planned> plan;
  plan.reserve(manifest.entries.size());
  for (const BatchEntry& e : manifest.entries) plan.push_back(plan_shot(e));
  std::sort(plan.begin(), plan.end(), [](const Planned& a, const Planned& b) {
    return a.name < b.name || (a.name == b.name && a.entry.shot_toml < b.entry.shot_toml);
  });
  for (std::size_t i = 1; i < plan.size(); ++i) {
    if (plan[i].name == plan[i - 1].name) {
      throw InputError(manifest.path.string() + ": two shots are named \"" + plan[i].name +
                       "\": " + plan[i - 1].entry.shot_toml.string() + " and " +
                       plan[i].entry.shot_toml.string() +
                       " (shot names must be unique in a batch; rename one with name = ...)");
    }
  }
  std::vector<Planned> mine;
  for (std::size_t i = 0; i < plan.size(); ++i) {
    if (static_cast<int>(i % static_cast<std::size_t>(options.shard_count)) == options.shard_index) {
      mine.push_back(std::move(plan[i]));
    }
  }
  make_out_dir(out);
  // The manifest file as read now (a folder of shots has none: each shot names its shot.toml).
  Provenance batch_provenance;
  std::error_code manifest_ec;
  if (fs::is_regular_file(manifest.path, manifest_ec)) {
    batch_provenance.inputs.push_back(hash_input_file(manifest.path, "manifest"));
  }

  BatchResult result;
  result.shots.resize(mine.size());
  std::mutex lock;
  BatchProgress progress;
  progress.total = mine.size();
  double analysed_s = 0.0;  // summed wall time of analysed shots, for the ETA

  auto report = [&](std::size_t i, BatchShot::Status status, const std::string& reason,
                    double wall_s) {
    std::lock_guard<std::mutex> guard(lock);
    BatchShot& s = result.shots[i];
    s.name = mine[i].name;
    s.shot_toml = mine[i].entry.shot_toml;
    s.status = status;
    s.reason = reason;
    ++progress.done;
    if (status == BatchShot::Status::Analysed) {
      ++progress.analysed;
      analysed_s += wall_s;
    } else if (status == BatchShot::Status::Skipped) {
      ++progress.skipped;
    } else {
      ++progress.failed;
    }
    progress.elapsed_s =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    if (progress.analysed > 0) {
      // Remaining shots at the pace of those analysed so far, spread over the workers.
      const double per_shot = analysed_s / static_cast<double>(progress.analysed);
      const int jobs = std::max(1, options.jobs > 0
                                       ? options.jobs
                                       : static_cast<int>(std::thread::hardware_concurrency()));
      progress.eta_s = per_shot * static_cast<double>(progress.total - progress.done) / jobs;
    }
    if (options.progress) options.progress(progress);
  };
  auto warn = [&](const std::string& w) {
    std::lock_guard<std::mutex> guard(lock);
    if (options.warning) options.warning(w);
  };

  auto process = [&](std::size_t i) {
    const Planned& p = mine[i];
    const fs::path dir = out / p.name;
    const auto t0 = std::chrono::steady_clock::now();
    for (const std::string& w : p.warnings) warn(w);
    // A killed run's half-written files, also where this shot is skipped (write_results and
    // remove_shot_results clean up the others).
    remove_stale_temporaries(dir);
    if (!p.shot) {
      remove_shot_results(dir);
      report(i, BatchShot::Status::Failed, p.error, 0.0);
      return;
    }
    try {
      const json fingerprint = input_fingerprint(p.config_text, p.entry.overrides, p.shot->source);
      std::error_code ec;
      const bool diagnostics_missing =
          options.keep_diagnostics && !fs::exists(dir / "diagnostics.json", ec);
      if (!options.force && !diagnostics_missing && fs::exists(dir / "results.json", ec)) {
        try {
          if (json::parse(read_text(dir / "inputs.json")) == fingerprint) {
            report(i, BatchShot::Status::Skipped, "", 0.0);
            return;
          }
        } catch (const std::exception&) {
          // no, or an unreadable, inputs.json: not complete
        }
      }
      fs::remove(dir / "inputs.json", ec);  // incomplete from here until the new one is written
      Shot shot = *p.shot;
      shot.analysis.keep_diagnostics = shot.analysis.keep_diagnostics || options.keep_diagnostics;
      const auto frames = open_frames(shot.source);
      Provenance provenance = shot_provenance(shot, frames->info());
      provenance.inputs.insert(provenance.inputs.end(), batch_provenance.inputs.begin(),
                               batch_provenance.inputs.end());
      const AnalysisResult analysis = analyse_shot(shot, *frames);
      write_results(analysis, shot, dir, provenance);
      write_file_atomic(dir / "inputs.json", fingerprint.dump(2) + "\n");
      report(i, BatchShot::Status::Analysed, "",
             std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    } catch (const InputError& e) {
      remove_shot_results(dir);
      report(i, BatchShot::Status::Failed, one_line(e.what()), 0.0);
    } catch (const std::exception& e) {
      // Isolation: whatever one shot throws, the others go on.
      remove_shot_results(dir);
      report(i, BatchShot::Status::Failed, one_line(std::string("internal error: ") + e.what()),
             0.0);
    }
  };

  int jobs = options.jobs > 0 ? options.jobs : static_cast<int>(std::thread::hardware_concurrency());
  jobs = std::clamp(jobs, 1, std::max(1, static_cast<int>(mine.size())));
  std::atomic<std::size_t> next{0};
  auto worker = [&] {
    for (std::size_t i; (i = next.fetch_add(1)) < mine.size();) process(i);
  };
  if (jobs == 1) {
    worker();
  } else {
    std::vector<std::thread> threads;
    for (int t = 0; t < jobs; ++t) threads.emplace_back(worker);
    for (std::thread& t : threads) t.join();
  }

  // Summary and failures, in name order (the shots are sorted).
  for (std::size_t i = 0; i < result.shots.size(); ++i) {
    BatchShot& s = result.shots[i];
    if (s.status == BatchShot::Status::Failed) {
      result.failures.push_back({s.name, s.shot_toml.string(), s.reason});
      continue;
    }
    try {
      const json results = json::parse(read_text(out / s.name / "results.json"));
      s.provenance = results.value("made_from", json(nullptr));
      for (SummaryRow& row : summarise_results(results, options.range)) {
        result.summary.push_back(std::move(row));
      }
    } catch (const std::exception& e) {
      s.status = BatchShot::Status::Failed;
      s.reason = one_line((out / s.name / "results.json").string() + ": unreadable (" + e.what() + ")");
      result.failures.push_back({s.name, s.shot_toml.string(), s.reason});
    }
  }
  for (const BatchShot& s : result.shots) {
    if (s.status == BatchShot::Status::Analysed) ++result.analysed;
    if (s.status == BatchShot::Status::Skipped) ++result.skipped;
    if (s.status == BatchShot::Status::Failed) ++result.failed;
  }
  write_summaries(out, result, options.range, batch_provenance);
  result.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return result;
}

BatchResult merge_batches(const std::vector<fs::path>& shard_dirs, const fs::path& out) {
  const auto start = std::chrono::steady_clock::now();
  if (shard_dirs.empty()) throw InputError("--merge: no shard folders given");
  BatchResult result;
  std::optional<TauRange> range;
  fs::path range_from;
  std::map<std::string, fs::path> seen;  // shot name -> shard folder
  Provenance merge_provenance;           // the shards' summaries
  for (const fs::path& dir : shard_dirs) {
    const fs::path file = dir / "summary.json";
    json j;
    try {
      const std::string text = read_text(file);
      merge_provenance.inputs.push_back(hash_input_text(file, text, "summary"));
      j = json::parse(text);
    } catch (const json::exception& e) {
      throw InputError(file.string() + ": not valid JSON (" + one_line(e.what()) + ")");
    }
    TauRange r;
    std::vector<SummaryRow> rows = summary_rows_from_json(j, file.string(), &r);
    if (range && (range->lo != r.lo || range->hi != r.hi)) {
      throw InputError(file.string() + ": t/tau range [" + format_number(r.lo) + ", " +
                       format_number(r.hi) + "] differs from " + (range_from / "summary.json").string() +
                       "'s [" + format_number(range->lo) + ", " + format_number(range->hi) + "]");
    }
    range = r;
    range_from = dir;
    if (auto shots = j.find("shots"); shots != j.end() && shots->is_array()) {
      for (const json& s : *shots) {
        BatchShot shot;
        shot.name = s.value("name", std::string());
        shot.shot_toml = s.value("shot_toml", std::string());
        const std::string status = s.value("status", std::string());
        shot.status = status == "analysed"  ? BatchShot::Status::Analysed
                      : status == "skipped" ? BatchShot::Status::Skipped
                                            : BatchShot::Status::Failed;
        shot.provenance = s.value("made_from", json(nullptr));
        if (auto [it, fresh] = seen.emplace(shot.name, dir); !fresh) {
          throw InputError("shot \"" + shot.name + "\" is in two shards: " + it->second.string() +
                           " and " + dir.string());
        }
        result.shots.push_back(std::move(shot));
      }
    }
    if (auto f = j.find("failures"); f != j.end() && f->is_array()) {
      for (const json& e : *f) {
        result.failures.push_back({e.value("shot", std::string()), e.value("file", std::string()),
                                   e.value("reason", std::string())});
      }
    }
    for (SummaryRow& row : rows) result.summary.push_back(std::move(row));
  }
  auto by_shot = [](const auto& a, const auto& b) { return a.shot < b.shot; };
  std::stable_sort(result.summary.begin(), result.summary.end(), by_shot);
  std::stable_sort(result.failures.begin(), result.failures.end(), by_shot);
  std::stable_sort(result.shots.begin(), result.shots.end(),
                   [](const BatchShot& a, const BatchShot& b) { return a.name < b.name; });
  for (const BatchShot& s : result.shots) {
    if (s.status == BatchShot::Status::Analysed) ++result.analysed;
    if (s.status == BatchShot::Status::Skipped) ++result.skipped;
    if (s.status == BatchShot::Status::Failed) ++result.failed;
  }
  make_out_dir(out);
  write_summaries(out, result, *range, merge_provenance);
  result.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return result;
}

}  // namespace ejecta
