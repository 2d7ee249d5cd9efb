// Atomic file writing; see atomic_file.hpp.
#include "ejecta/core/atomic_file.hpp"

#include <fcntl.h>
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <charconv>
#include <cstring>
#include <limits>
#include <string_view>
#include <system_error>

#include "ejecta/core/error.hpp"

namespace ejecta {

namespace fs = std::filesystem;

void write_file_atomic(const fs::path& path, const std::string& content) {
  // A unique temporary name in the same directory (rename is atomic only within a filesystem).
  static std::atomic<unsigned> counter{0};
  const fs::path dir = path.has_parent_path() ? path.parent_path() : fs::path(".");
  std::string name = ".";  // appended piece by piece: GCC 12 misreads "." + string (bug 105329)
  name += path.filename().string();
  name += ".tmp-" + std::to_string(::getpid()) + "-" + std::to_string(counter++);
  const fs::path temp = dir / name;
  auto failure = [&](const std::string& what, int err) {
    std::error_code ignored;
    fs::remove(temp, ignored);
    return InputError(path.string() + ": cannot write (" + what + ": " + std::strerror(err) + ")");
  };

  const int fd = ::open(temp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd < 0) throw InputError(path.string() + ": cannot write (" + std::strerror(errno) + ")");
  const char* data = content.data();
  std::size_t left = content.size();
  while (left > 0) {
    const ssize_t n = ::write(fd, data, left);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      const int err = errno;
      ::close(fd);
      throw failure("write", err);
    }
    data += n;
    left -= static_cast<std::size_t>(n);
  }
  // On disk before the rename, so a crash leaves the old file or the new, never a torn one.
  if (::fsync(fd) != 0) {
    const int err = errno;
    ::close(fd);
    throw failure("fsync", err);
  }
  if (::close(fd) != 0) throw failure("close", errno);
  std::error_code ec;
  fs::rename(temp, path, ec);
  if (ec) throw failure("rename", ec.value());
}

std::size_t remove_stale_temporaries(const fs::path& dir) {
  std::size_t removed = 0;
  std::error_code ec;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    // write_file_atomic's names: "." + file name + ".tmp-" + pid + "-" + counter.
    const std::string name = it->path().filename().string();
    const auto tag = name.rfind(".tmp-");
    if (name.size() < 2 || name[0] != '.' || tag == std::string::npos || tag == 0) continue;
    const std::string_view rest = std::string_view(name).substr(tag + 5);
    const auto dash = rest.find('-');
    if (dash == std::string_view::npos || dash == 0 || dash + 1 == rest.size()) continue;
    const std::string_view pid_text = rest.substr(0, dash), counter = rest.substr(dash + 1);
    auto digits = [](std::string_view t) {
      return std::all_of(t.begin(), t.end(), [](char c) { return c >= '0' && c <= '9'; });
    };
    long pid = 0;
    const auto [end_pid, pid_err] =
        std::from_chars(pid_text.data(), pid_text.data() + pid_text.size(), pid);
    if (!digits(pid_text) || !digits(counter) || pid_err != std::errc() || pid <= 0 ||
        pid > std::numeric_limits<pid_t>::max()) {
      continue;
    }
    // Only a writer that no longer exists: a live one (this process included) renames its file
    // in a moment. EPERM means alive but someone else's.
    if (::kill(static_cast<pid_t>(pid), 0) == 0 || errno != ESRCH) continue;
    std::error_code rm;
    if (it->is_regular_file(rm) && fs::remove(it->path(), rm)) ++removed;
  }
  return removed;
}

}  // namespace ejecta
