// Files written whole or not at all: through a temporary file in the same folder, flushed to
// disk, then renamed over the target; and the clean-up of the temporaries a killed writer left.
// Every layer writes its files with it (the DEM its LIGGGHTS decks and checkpoint notes), so it
// depends on nothing but the standard library and error.hpp.
#pragma once

#include <cstddef>
#include <filesystem>
#include <string>

namespace ejecta {

// Writes `content` to `path` through a temporary file and a rename.
void write_file_atomic(const std::filesystem::path& path, const std::string& content);

// Removes from DIR (not below it) the temporaries of write_file_atomic (".NAME.tmp-PID-N") whose
// process no longer runs on this machine: what a run killed mid-write leaves. Another live
// process's are kept. Returns how many were removed; errors are ignored. write_results,
// remove_results and run_batch call it.
std::size_t remove_stale_temporaries(const std::filesystem::path& dir);

}  // namespace ejecta
