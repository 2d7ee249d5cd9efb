// Stage 7 — io: shot.toml in, results.json / results.csv and a table out (docs/shot-toml.md,
// docs/results.md).
//
// Parsing validates (config.hpp): a missing required key, a value of the wrong type or an unknown
// key is an InputError naming SHOT.toml and the key ("shots/a/shot.toml: [camera].mm_per_px:
// expected a number (mm/px), got a string"). Results are written atomically (to a
// temporary file in the same directory, then renamed), so a failed run leaves nothing half-written.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <toml++/toml.h>
#include <nlohmann/json.hpp>

#include "ejecta/analysis/analysis.hpp"
#include "ejecta/core/atomic_file.hpp"
#include "ejecta/core/json_values.hpp"
#include "ejecta/stages/frames.hpp"
#include "ejecta/stages/provenance.hpp"

namespace ejecta {

// Reads and validates a shot.toml. Paths inside are resolved relative to its folder. Warnings
// (bands clipped to a short line's N/2, [metadata] values that are not kept) are appended to
// `warnings` when given.
Shot load_shot(const std::filesystem::path& shot_toml,
               std::vector<std::string>* warnings = nullptr);

// Same, from TOML text; `origin` names the file in messages and anchors relative paths.
Shot parse_shot(const std::string& toml_text, const std::filesystem::path& origin,
                std::vector<std::string>* warnings = nullptr);

// For frames a caller holds in memory (the Python module's analyse_frames): the shot's tables as
// a TOML table, every key checked and read as in a file, `origin` naming it in messages (relative
// paths are relative to the current directory). [frames] takes no `source`: the frames are
// `frames_name`. With `frames_timed` (the frames carry their own times, frame_time_ms)
// interval_ms and first_ms may be left out.
Shot parse_shot_table(toml::table table, const std::string& origin, const std::string& frames_name,
                      bool frames_timed, std::vector<std::string>* warnings = nullptr);

// The keys parse_shot accepts, dotted as config::Schema::keys() writes them.
std::vector<std::string> shot_toml_keys();

// results.json (docs/results.md fields, null for what could not be computed, never NaN or
// Infinity), with "made_from" (provenance.hpp) when one is given.
nlohmann::json results_to_json(const AnalysisResult& result, const Shot& shot,
                               const Provenance* provenance = nullptr);

// The text of results.json: the same fields, keys in docs/results.md's order ("shot" first).
std::string results_json_text(const AnalysisResult& result, const Shot& shot,
                              const Provenance* provenance = nullptr);

// What an analysis of `shot` read: its shot.toml (hashed, provenance.hpp) and the frames, whose
// count and size are `frames`, the opened source's info. Throws InputError when the shot.toml or
// a frame file cannot be read or stat'ed.
Provenance shot_provenance(const Shot& shot, const FrameInfo& frames);

// One row per (line, window).
std::string results_to_csv(const AnalysisResult& result);

// The table printed on stdout.
std::string results_table(const AnalysisResult& result);

// Writes DIR/results.json (with `provenance`) and DIR/results.csv atomically; creates DIR.
void write_results(const AnalysisResult& result, const Shot& shot, const std::filesystem::path& dir,
                   const Provenance& provenance);
// The same with shot_provenance(shot, ...) of the shot's files as they are now (the frame source
// is opened again for its count and size).
void write_results(const AnalysisResult& result, const Shot& shot,
                   const std::filesystem::path& dir);

// Removes what write_results puts in DIR (results.json first, then results.csv, diagnostics.json),
// so a failed run leaves no earlier run's numbers to be mistaken for its own. Errors are ignored.
void remove_results(const std::filesystem::path& dir);

}  // namespace ejecta
