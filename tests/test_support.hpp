// Helpers the tests share.
#pragma once

#include <gtest/gtest.h>
#include <stdlib.h>

#include <algorithm>
#include <cctype>
#include <cstddef>
#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <system_error>

#include "ejecta/core/error.hpp"

namespace ejecta::test {

// The message of the InputError `f` throws ("" when it throws none; other exceptions fail).
inline std::string input_error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const InputError& e) {
    return e.what();
  }
  return "";
}

// The bytes of file `p` ("" when it cannot be read).
inline std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// A fresh, empty directory of its own under the system's temporary directory, removed with all
// it holds when the object goes. Its name carries the running test's suite and name (whose folder
// it is) and a unique suffix (mkdtemp), so that tests run in parallel, or the suites of two
// checkouts on one machine, never share a directory.
class TempDir {
 public:
  TempDir() : path(make()) {}
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;

  std::filesystem::path operator/(const std::filesystem::path& rel) const { return path / rel; }

  const std::filesystem::path path;

 private:
  static std::filesystem::path make() {
    std::string name = "ejecta";
    if (const auto* t = ::testing::UnitTest::GetInstance()->current_test_info())
      name += std::string("_") + t->test_suite_name() + "_" + t->name();
    for (char& c : name)
      if (!std::isalnum(static_cast<unsigned char>(c))) c = '_';
    name.resize(std::min<std::size_t>(name.size(), 160));  // a file name has at most 255 bytes
    std::string pattern = (std::filesystem::temp_directory_path() / (name + "_XXXXXX")).string();
    if (!::mkdtemp(pattern.data())) throw std::runtime_error("mkdtemp failed for " + pattern);
    return pattern;
  }
};

}  // namespace ejecta::test
