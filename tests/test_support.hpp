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

#include <opencv2/core.hpp>

#include "ejecta/core/error.hpp"
#include "ejecta/stages/frames.hpp"

namespace ejecta::test {

// FrameSource::decode_rows_above's promise on the first `frames` frames of `src`: with a limit
// of r rows, rows above r are the whole frame's and the rest are 0; -1 gives whole frames again.
inline void expect_rows_above_decode_alone(FrameSource& src, std::size_t frames = 2) {
  const int h = src.info().height;
  for (std::size_t i = 0; i < std::min(frames, src.size()); ++i) {
    src.decode_rows_above(-1);
    const cv::Mat whole = src.read(i).clone();
    for (const int rows : {0, 1, h / 3, h - 1, h, h + 7}) {
      src.decode_rows_above(rows);
      const cv::Mat part = src.read(i);
      ASSERT_EQ(part.size(), whole.size());
      ASSERT_EQ(part.type(), whole.type());
      const int top = std::clamp(rows, 0, h);
      EXPECT_EQ(cv::norm(part.rowRange(0, top), whole.rowRange(0, top), cv::NORM_INF), 0.0)
          << "frame " << i << ", rows " << rows;
      if (top < h) {
        EXPECT_EQ(cv::countNonZero(part.rowRange(top, h).reshape(1)), 0)
            << "frame " << i << ", rows " << rows;
      }
    }
    src.decode_rows_above(-1);
    EXPECT_EQ(cv::norm(src.read(i), whole, cv::NORM_INF), 0.0);
  }
}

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
