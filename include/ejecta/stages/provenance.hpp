// Provenance: what an output was made from, so that an archived result says what made it.
//
// results.json (`ejecta analyse`, and each shot of `ejecta batch`), curtain.json (`ejecta
// simulate`, `ejecta particles`) and the batch summaries carry, beside the tool's version, a
// "made_from" object (not "provenance": that key holds the letters "nan", which a plain search of
// an output for NaN text would find):
//
//   "made_from": {
//     "tool_version": "0.1.0",
//     "inputs": [{"role": "shot", "path": "data_synthetic/default/shot.toml", "bytes": 584,
//                 "fnv1a64": "2cf28fe834f2174f"}],
//     "frames": {"source": ".../data_synthetic/default/frames", "kind": "folder", "count": 30,
//                "width": 352, "height": 130, "first": "f0000.png", "last": "f0029.png",
//                "bytes": 1587181, "modified": "2025-01-07T10:12:03Z",
//                "stat_fnv1a64": "e7da051268562cb8"}
//   }
//
// inputs: every configuration or data file the run read (the shot.toml, the batch manifest, a
// DEM scene and the bed file it loads, particle snapshots), hashed by CONTENT: FNV-1a 64 over
// the file's bytes as stored (a .gz snapshot's compressed bytes), 16 lower-case hex digits.
// FNV-1a is a change detector, not a cryptographic hash: two different files share a value by
// chance with probability about 2^-64, but a collision can be constructed on purpose, so it
// identifies a file; it does not authenticate one.
//
// frames: the frame source is fingerprinted by its files' metadata, not their content (a
// recording may be many gigabytes, and the analysis has just read it): the frames and their size
// in pixels as the source reports them, the first and last file name (for a single-file source
// - a video, a TIFF stack, a .cine - its own name), the bytes of the files, the newest
// modification time (UTC, to the second) and stat_fnv1a64, FNV-1a 64 over each file's name,
// size and modification time in natural order (for a folder then its times.csv). It changes
// when a frame file is added, removed, renamed, resized or written again; an edit that keeps
// both the size and the modification time (`touch -r`) is not seen. The same stat hash is what
// `ejecta batch` compares to resume (inputs.json "frames_fnv1a64").
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

namespace ejecta {

struct FrameInfo;  // frames.hpp

// FNV-1a, 64 bit, fed piece by piece.
class Fnv1a64 {
 public:
  void add_bytes(const void* data, std::size_t n);
  // A field followed by a NUL separator, so ("ab", "c") and ("a", "bc") differ.
  void add_field(std::string_view text);
  // 8 bytes in the machine's byte order (a fingerprint compared on one machine).
  void add_field(std::uint64_t value);
  std::uint64_t value() const { return h_; }
  std::string hex() const;  // 16 lower-case hex digits

 private:
  std::uint64_t h_ = 14695981039346656037ull;  // the FNV-1a 64 offset basis
};

// FNV-1a 64 of `bytes` alone (no separator): the hash of a file's content.
std::string fnv1a64_hex(std::string_view bytes);

// One file a run read.
struct InputFile {
  std::string role;            // "shot", "manifest", "scene", "bed", "snapshot", "summary"
  std::filesystem::path path;  // as the run was given it
  std::uint64_t bytes = 0;
  std::string fnv1a64;  // of the content
};

// Reads `file` and hashes its content. Throws InputError naming it when it cannot be read.
InputFile hash_input_file(const std::filesystem::path& file, std::string role);
// The same from the text already read (what was parsed, not a second read of the file).
InputFile hash_input_text(const std::filesystem::path& file, std::string_view content,
                          std::string role);

struct FramesFingerprint {
  std::filesystem::path source;  // as the shot gives it (resolved against its folder)
  std::string kind;              // "folder" or "file"
  std::size_t count = 0;         // frames in the source
  int width = 0, height = 0;     // pixels
  std::string first, last;       // file names (a single-file source: its name, twice)
  std::uint64_t bytes = 0;       // the files' sizes summed (a folder's times.csv included)
  std::string modified;          // the newest modification time, "YYYY-MM-DDThh:mm:ssZ"
  std::string stat_fnv1a64;      // FNV-1a 64 over (name, size, mtime) of each file
};

// The frame files' stat hash alone (`ejecta batch`'s inputs.json); `files` receives how many
// frame files it covers (a folder's images; 1 for a single-file source). Throws InputError when
// `source` does not exist or a file cannot be stat'ed.
std::string frames_stat_fnv1a64(const std::filesystem::path& source,
                                std::uint64_t* files = nullptr);

// The whole fingerprint; count, width and height are taken from `info`, what the opened source
// reports (the files are not read again).
FramesFingerprint fingerprint_frames(const std::filesystem::path& source, const FrameInfo& info);

struct Provenance {
  std::string tool_version = EJECTA_VERSION;
  std::vector<InputFile> inputs;
  std::optional<FramesFingerprint> frames;  // analyses of frames only
};

// {"tool_version", "inputs": [{"role", "path", "bytes", "fnv1a64"}], "frames": {...}}; "frames"
// only when there is one. Keys in that order.
nlohmann::ordered_json provenance_to_json(const Provenance& provenance);

}  // namespace ejecta
