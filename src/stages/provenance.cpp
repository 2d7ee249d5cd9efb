// Provenance (provenance.hpp): content hashes of the files a run read, the frame files'
// fingerprint.
#include "ejecta/stages/provenance.hpp"

#include <chrono>
#include <cstdio>
#include <ctime>
#include <fstream>
#include <system_error>

#include "ejecta/core/error.hpp"
#include "ejecta/core/json_values.hpp"
#include "ejecta/stages/frames.hpp"

namespace ejecta {

namespace fs = std::filesystem;

void Fnv1a64::add_bytes(const void* data, std::size_t n) {
  const auto* p = static_cast<const unsigned char*>(data);
  for (std::size_t i = 0; i < n; ++i) {
    h_ ^= p[i];
    h_ *= 1099511628211ull;  // the FNV 64-bit prime
  }
}

void Fnv1a64::add_field(std::string_view text) {
  add_bytes(text.data(), text.size());
  add_bytes("\0", 1);
}

void Fnv1a64::add_field(std::uint64_t value) {
  add_bytes(&value, sizeof value);
}

std::string Fnv1a64::hex() const {
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(h_));
  return buf;
}

std::string fnv1a64_hex(std::string_view bytes) {
  Fnv1a64 h;
  h.add_bytes(bytes.data(), bytes.size());
  return h.hex();
}

InputFile hash_input_text(const fs::path& file, std::string_view content, std::string role) {
  return {std::move(role), file, content.size(), fnv1a64_hex(content)};
}

InputFile hash_input_file(const fs::path& file, std::string role) {
  std::error_code ec;
  if (fs::is_directory(file, ec)) throw InputError(file.string() + ": is a folder, not a file");
  std::ifstream in(file, std::ios::binary);
  if (!in) throw InputError(file.string() + ": cannot be read");
  // In blocks: a snapshot may be tens of megabytes, and only its hash is kept.
  Fnv1a64 h;
  std::uint64_t bytes = 0;
  std::vector<char> block(1 << 16);
  while (in) {
    in.read(block.data(), static_cast<std::streamsize>(block.size()));
    const auto n = static_cast<std::size_t>(in.gcount());
    h.add_bytes(block.data(), n);
    bytes += n;
  }
  if (in.bad()) throw InputError(file.string() + ": cannot be read");
  return {std::move(role), file, bytes, h.hex()};
}

namespace {

// "YYYY-MM-DDThh:mm:ssZ" of a file time.
std::string utc_text(fs::file_time_type t) {
  const auto sys = std::chrono::file_clock::to_sys(t);
  const std::time_t seconds =
      std::chrono::system_clock::to_time_t(std::chrono::floor<std::chrono::seconds>(sys));
  std::tm tm{};
  gmtime_r(&seconds, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

// The frame files in the order they are hashed: a folder's images in natural order, then its
// times.csv; a single-file source alone.
struct FrameFiles {
  bool folder = false;
  std::vector<fs::path> images;  // the frames' files
  std::vector<fs::path> hashed;  // images, then times.csv where there is one
};

FrameFiles frame_files(const fs::path& source) {
  FrameFiles f;
  std::error_code ec;
  if (fs::is_directory(source, ec)) {
    f.folder = true;
    f.images = list_image_files(source);
    f.hashed = f.images;
    const fs::path times = source / "times.csv";
    if (fs::exists(times, ec)) f.hashed.push_back(times);
  } else if (fs::exists(source, ec)) {
    f.images = {source};
    f.hashed = {source};
  } else {
    throw InputError(source.string() + ": no such file or folder (the shot's frames)");
  }
  return f;
}

struct FileStat {
  std::uint64_t size = 0;
  fs::file_time_type mtime;
};

FileStat stat_file(const fs::path& file) {
  std::error_code ec;
  FileStat s;
  s.size = fs::file_size(file, ec);
  if (ec) throw InputError(file.string() + ": cannot read its size (" + ec.message() + ")");
  s.mtime = fs::last_write_time(file, ec);
  if (ec) throw InputError(file.string() + ": cannot read its time (" + ec.message() + ")");
  return s;
}

void add_file_stat(Fnv1a64& hash, const fs::path& file, const FileStat& s) {
  hash.add_field(file.filename().string());
  hash.add_field(s.size);
  hash.add_field(static_cast<std::uint64_t>(s.mtime.time_since_epoch().count()));
}

}  // namespace

std::string frames_stat_fnv1a64(const fs::path& source, std::uint64_t* files) {
  const FrameFiles f = frame_files(source);
  Fnv1a64 hash;
  for (const fs::path& file : f.hashed) add_file_stat(hash, file, stat_file(file));
  if (files) *files = f.images.size();
  return hash.hex();
}

FramesFingerprint fingerprint_frames(const fs::path& source, const FrameInfo& info) {
  const FrameFiles f = frame_files(source);
  FramesFingerprint fp;
  fp.source = source;
  fp.kind = f.folder ? "folder" : "file";
  fp.count = info.frames;
  fp.width = info.width;
  fp.height = info.height;
  if (!f.images.empty()) {
    fp.first = f.images.front().filename().string();
    fp.last = f.images.back().filename().string();
  }
  Fnv1a64 hash;
  std::optional<fs::file_time_type> newest;
  for (const fs::path& file : f.hashed) {
    const FileStat s = stat_file(file);
    add_file_stat(hash, file, s);
    fp.bytes += s.size;
    if (!newest || s.mtime > *newest) newest = s.mtime;
  }
  if (newest) fp.modified = utc_text(*newest);
  fp.stat_fnv1a64 = hash.hex();
  return fp;
}

nlohmann::ordered_json provenance_to_json(const Provenance& p) {
  nlohmann::ordered_json j;
  j["tool_version"] = p.tool_version;
  j["inputs"] = nlohmann::ordered_json::array();
  for (const InputFile& f : p.inputs) {
    j["inputs"].push_back(
        {{"role", f.role}, {"path", f.path.string()}, {"bytes", f.bytes}, {"fnv1a64", f.fnv1a64}});
  }
  if (p.frames) {
    const FramesFingerprint& f = *p.frames;
    j["frames"] = {{"source", f.source.string()},
                   {"kind", f.kind},
                   {"count", f.count},
                   {"width", f.width},
                   {"height", f.height},
                   {"first", text_or_null<nlohmann::ordered_json>(f.first)},
                   {"last", text_or_null<nlohmann::ordered_json>(f.last)},
                   {"bytes", f.bytes},
                   {"modified", text_or_null<nlohmann::ordered_json>(f.modified)},
                   {"stat_fnv1a64", f.stat_fnv1a64}};
  }
  return j;
}

}  // namespace ejecta
