// Random access to a camera file's bytes, from disk or from memory, for the readers of camera
// formats (cine.cpp, mraw.cpp). Every read is bounds-checked against the size, so a parser that
// checks a claimed offset with read_at() never reads, or allocates, past the bytes that exist.
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <system_error>
#include <utility>
#include <vector>

#include "ejecta/core/error.hpp"

namespace ejecta::detail {

// Random access to the file's bytes: a file on disk, or a buffer (fuzzing, tests).
class ByteSource {
 public:
  virtual ~ByteSource() = default;
  virtual std::uint64_t size() const = 0;
  // false when [offset, offset + n) is not entirely inside the source or the read failed.
  virtual bool read_at(std::uint64_t offset, void* dst, std::size_t n) = 0;
};

class FileBytes final : public ByteSource {
 public:
  explicit FileBytes(const std::filesystem::path& path) {
    std::error_code ec;
    if (!std::filesystem::exists(path, ec)) throw InputError(path.string() + ": no such file");
    if (!std::filesystem::is_regular_file(path, ec))
      throw InputError(path.string() + ": not a regular file");
    size_ = std::filesystem::file_size(path, ec);
    if (ec) throw InputError(path.string() + ": cannot read its size (" + ec.message() + ")");
    in_.open(path, std::ios::binary);
    if (!in_) throw InputError(path.string() + ": cannot open for reading");
  }
  std::uint64_t size() const override { return size_; }
  bool read_at(std::uint64_t offset, void* dst, std::size_t n) override {
    if (offset > size_ || n > size_ - offset) return false;
    if (n == 0) return true;
    in_.clear();
    in_.seekg(static_cast<std::streamoff>(offset));
    in_.read(static_cast<char*>(dst), static_cast<std::streamsize>(n));
    return in_.gcount() == static_cast<std::streamsize>(n);
  }

 private:
  std::ifstream in_;
  std::uint64_t size_ = 0;
};

class MemoryBytes final : public ByteSource {
 public:
  explicit MemoryBytes(std::vector<std::uint8_t> bytes) : bytes_(std::move(bytes)) {}
  std::uint64_t size() const override { return bytes_.size(); }
  bool read_at(std::uint64_t offset, void* dst, std::size_t n) override {
    if (offset > bytes_.size() || n > bytes_.size() - offset) return false;
    if (n) std::memcpy(dst, bytes_.data() + offset, n);
    return true;
  }

 private:
  std::vector<std::uint8_t> bytes_;
};

}  // namespace ejecta::detail
