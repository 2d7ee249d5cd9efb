// Batch re-analysis of archived shots: `ejecta batch MANIFEST --out DIR` (docs/manifest.md, docs/results.md).
//
// A manifest names shot.toml files. Each shot is analysed exactly as `ejecta analyse` does it
// (load_shot / parse_shot, analyse_shot, write_results), into DIR/<shot name>/, by a pool of
// worker threads. Bad input in one shot (an InputError) is recorded in DIR/failures.csv and never
// stops the others. DIR/summary.csv and DIR/summary.json give, per shot and line, theta_c over a
// t/tau range. Re-running resumes: a shot whose results are complete and whose inputs did not
// change is skipped.
//
// MANIFEST is either a directory, searched recursively for files named `shot.toml` (folders whose
// name starts with '.' are skipped), or a TOML file:
//
//   shots = ["archive/2019/*/shot.toml", "GB50_1/shot.toml"]  # paths or globs, relative to the
//                                                            # manifest's folder (* ? [..] within
//                                                            # one component, ** for any folders)
//   [override]                  # optional: merged over EVERY shot's shot.toml
//   analysis = { window_ms = 10.0 }
//
//   [[shot]]                    # optional, repeatable: shots (path or glob) with own overrides
//   path = "archive/2019/SS70_3/shot.toml"
//   [shot.override.analysis]    # merged over this shot's shot.toml (after [override])
//   window_ms = 20.0
//   [[shot.override.lines]]     # an array replaces the shot's array: here the whole line list
//   name = "h60"
//   from_px = [120.0, 170.0]
//   to_px = [247.0, 170.0]
//
// Overrides: a table is merged key by key into the shot's table of the same name (recursively);
// any other value (number, string, array, array of tables) replaces the shot's. The merged
// document is then validated by parse_shot, so an override is checked like shot.toml itself;
// its paths are relative to the shot.toml's folder. An override may rename a shot (`name =
// ...`), which is how one shot.toml is analysed twice with different settings.
// A file matched by `shots` and by a [[shot]] entry is run once, with the entry's overrides; each
// [[shot]] entry that matches a file runs it (so two entries need different names). A pattern
// matching no file, an unknown key, or two shots with one name (after overrides) is bad input to
// the batch itself (InputError, exit 2), with the manifest named; the two shot.toml are named.
//
// DIR/<shot>/ holds what `ejecta analyse --out DIR/<shot>` writes (results.json, results.csv;
// the "made_from" of results.json also lists the manifest file), then `inputs.json`, written
// LAST and atomically: a fingerprint of the effective configuration (the shot.toml text and the
// overrides) and of the frame list (the frames' stat hash, provenance.hpp: for a directory each
// image's name, size and mtime, and times.csv's; for a single-file source its own). A shot is
// complete when inputs.json exists and matches the current fingerprint; otherwise (or with
// `force`) it is redone: inputs.json is removed first, so a batch killed mid-way leaves every
// finished shot complete and every unfinished one incomplete (write_results writes atomically).
// A shot that fails has its old results removed, so the summary never shows stale numbers.
//
// Sharding: with shard {i, n} the shots, sorted by name, are taken at positions i, i + n, ...
// (0-based), so `--shard $SLURM_ARRAY_TASK_ID/$N` splits an archive; give every shard its own
// DIR and combine them with merge_batches (`ejecta batch --merge DIR... --out DIR`).
#pragma once

#include <cstddef>
#include <filesystem>
#include <functional>
#include <map>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace ejecta {

// Exit status of `ejecta batch` when it ran but some shots failed (0: all succeeded; 2: bad input
// to the batch itself, e.g. an unreadable manifest).
inline constexpr int kBatchExitSomeFailed = 3;

// One shot of a manifest.
struct BatchEntry {
  std::filesystem::path shot_toml;  // absolute, normalised
  std::string overrides;            // TOML text merged over shot.toml; empty: none
  std::string origin;               // where the manifest names it ("batch.toml [[shot]][2]")
};

struct Manifest {
  std::filesystem::path path;  // the manifest file or directory
  std::vector<BatchEntry> entries;
};

// Reads a manifest (file or directory, see above). Throws InputError naming it (config.hpp).
Manifest load_manifest(const std::filesystem::path& path);

// The keys a manifest file may hold, dotted as config::Schema::keys() writes them.
std::vector<std::string> manifest_keys();

// Merges the TOML table `overrides` over `base` (tables recursively, other values replaced).
// Both are TOML text; returns the merged document as TOML text. Throws InputError on a syntax
// error, naming `origin` (the file the text came from).
std::string merge_toml(const std::string& base, const std::string& overrides,
                       const std::string& base_origin, const std::string& overrides_origin);

// Matches a glob pattern (relative patterns against `base`): '*', '?', '[...]' within one path
// component, "**" for zero or more folders. Returns existing regular files, sorted.
std::vector<std::filesystem::path> glob_files(const std::string& pattern,
                                              const std::filesystem::path& base);

// ---------------------------------------------------------------------------------------------
// The summary

// theta_c statistics of one line over the windows whose status is ok, theta is finite and
// lo <= t/tau <= hi.
struct ThetaStats {
  int windows = 0;                       // windows used
  std::optional<double> mean_rad;        // plain mean (the paper's), >= 1 window
  std::optional<double> sd_rad;          // sample standard deviation (n - 1), >= 2 windows
  // Inverse-variance weighted mean over the used windows with a finite positive error, and its
  // error 1 / sqrt(sum w). It ignores the scatter between windows: when that exceeds the fit
  // errors (as in the paper, 0.009 vs ~0.004), the plain sd is the honest spread. It also takes
  // the windows as independent, which they are not (mean_err_rad).
  int weighted_windows = 0;
  std::optional<double> weighted_mean_rad;
  std::optional<double> weighted_err_rad;
  // The error of mean_rad with the windows' errors fully correlated (correlated_mean_error with
  // rho = kWindowCorrelation): the mean of their errors; nullopt unless every window used has a
  // finite positive error.
  std::optional<double> mean_err_rad;
};

// The windows of one line see the same rays (the pattern persists while the curtain grows), so
// their errors are not independent measurements of the ensemble's theta_c: the summary assumes
// them fully correlated. Their scatter (sd_rad) shows only what changes from window to window.
inline constexpr double kWindowCorrelation = 1.0;

// The error of the plain mean of n values whose errors sigma_i are correlated with coefficient
// rho between any two: sqrt(sum_i sigma_i^2 + rho sum_{i != j} sigma_i sigma_j) / n, the mean of
// the errors at rho = 1 (more windows do not shrink it), sqrt(sum sigma_i^2) / n at rho = 0.
// nullopt when sigma is empty or holds a value that is not finite and positive, or rho is
// outside [0, 1].
std::optional<double> correlated_mean_error(std::span<const double> sigma, double rho);

// theta values and their errors (error <= 0 or non-finite: not weighted).
ThetaStats theta_statistics(const std::vector<double>& theta, const std::vector<double>& err);

// Where a summary row's numbers came from, from its shot's results.json "made_from"
// (provenance.hpp): the version that analysed the shot, its shot.toml's content hash and its
// frames' stat hash. Empty when the results.json has none.
struct SummaryProvenance {
  std::string tool_version;
  std::string shot_toml_fnv1a64;
  std::string frames_stat_fnv1a64;
};

// The compact provenance of a results.json (empty fields where it has none).
SummaryProvenance summary_provenance(const nlohmann::json& results);

struct SummaryRow {
  std::string shot;
  std::string line;
  std::optional<double> tau_ms;
  int windows_total = 0;  // the line's windows, any status, any time
  ThetaStats stats;
  SummaryProvenance provenance;
  std::map<std::string, std::string> metadata;  // shot.toml's free [metadata] keys
};

struct TauRange {
  double lo = 0.3;  // the paper's comparison of SS70 and GB50 (docs/method.md 13)
  double hi = 0.8;
};

// The rows of one shot, from its results.json (as write_results writes it).
std::vector<SummaryRow> summarise_results(const nlohmann::json& results, const TauRange& range);

// summary.csv: shot, line, tau_ms, t_over_tau_lo, t_over_tau_hi, windows_total, windows,
// theta_mean_rad, theta_sd_rad, weighted_windows, theta_wmean_rad, theta_wmean_err_rad,
// theta_mean_err_rad (ThetaStats::mean_err_rad), tool_version, shot_toml_fnv1a64,
// frames_stat_fnv1a64 (SummaryProvenance), then one column per metadata key (sorted; the union
// over all rows). Empty cells where a value is missing.
std::string summary_csv(const std::vector<SummaryRow>& rows, const TauRange& range);
// summary.json: {"t_over_tau_range": [lo, hi], "rows": [...]} with null where a value is missing;
// each row has the CSV's fields (its metadata as an object). The file DIR/summary.json adds
// "made_from" (what the batch read: the manifest file, or the merged shards' summary.json),
// "shots" (name, shot_toml, status and each shot's results.json "made_from", null for a failed
// shot) and "failures".
nlohmann::json summary_json(const std::vector<SummaryRow>& rows, const TauRange& range);
// Reads summary.json back (for merge). Throws InputError naming `origin`.
std::vector<SummaryRow> summary_rows_from_json(const nlohmann::json& summary, const std::string& origin,
                                               TauRange* range);

// ---------------------------------------------------------------------------------------------
// Running

struct BatchFailure {
  std::string shot;
  std::string file;    // the shot.toml
  std::string reason;  // the InputError's line
};

struct BatchProgress {
  std::size_t total = 0;  // shots in this run (after sharding)
  std::size_t done = 0;   // analysed + skipped + failed so far
  std::size_t analysed = 0, skipped = 0, failed = 0;
  double elapsed_s = 0.0;
  std::optional<double> eta_s;  // from the analysed shots' pace; nullopt before the first
};

struct BatchOptions {
  int jobs = 0;              // worker threads; 0 = all cores (std::thread::hardware_concurrency)
  bool force = false;        // redo complete shots too
  // Also keep each shot's DIR/<shot>/diagnostics.json (profiles, spectra, silhouettes: the shot
  // page's Figs. 3-4). A complete shot without one is analysed again when this is set.
  bool keep_diagnostics = false;
  TauRange range;
  int shard_index = 0;       // this shard, 0 .. shard_count - 1
  int shard_count = 1;
  // Called (under a lock, from a worker) after every shot; and once for each warning.
  std::function<void(const BatchProgress&)> progress;
  std::function<void(const std::string&)> warning;
};

struct BatchShot {
  std::string name;
  std::filesystem::path shot_toml;
  enum class Status { Analysed, Skipped, Failed } status = Status::Failed;
  std::string reason;  // when failed
  nlohmann::json provenance;  // its results.json "made_from"; null when failed or absent
};

struct BatchResult {
  std::vector<BatchShot> shots;  // this shard's, sorted by name
  std::size_t analysed = 0, skipped = 0, failed = 0;
  std::vector<SummaryRow> summary;
  std::vector<BatchFailure> failures;
  double wall_s = 0.0;
  std::string brief() const;  // one line: "batch: 4 shots: analysed 3, skipped 0, failed 1"
};

// Runs the manifest's shots (this shard's) into `out`, then writes out/summary.csv,
// out/summary.json and out/failures.csv (header only when none failed). Throws InputError for bad
// input to the batch itself (duplicate names, an invalid shard, an unwritable `out`).
BatchResult run_batch(const Manifest& manifest, const std::filesystem::path& out,
                      const BatchOptions& options);

// Combines shard folders' summary.json and failures.csv into out/summary.{csv,json} and
// out/failures.csv. Shots appearing in two shards, or shards summarised over different t/tau
// ranges, are an InputError naming both folders.
BatchResult merge_batches(const std::vector<std::filesystem::path>& shard_dirs,
                          const std::filesystem::path& out);

// The fingerprint stored in DIR/<shot>/inputs.json: effective configuration and frame list.
nlohmann::json input_fingerprint(const std::string& config_text, const std::string& overrides,
                                 const std::filesystem::path& source);

}  // namespace ejecta
