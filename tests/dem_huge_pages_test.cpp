// The DEM engine's allocator for its large arrays (src/dem/huge_pages.hpp): large buffers start on
// a huge-page boundary and, where the kernel offers transparent huge pages on request, are backed
// by them; small ones come from the ordinary heap; either way a HugeVector is a std::vector.
#include "../src/dem/huge_pages.hpp"

#include <gtest/gtest.h>

#include <cstdint>
#include <fstream>
#include <numeric>
#include <sstream>
#include <string>

namespace ejecta::dem {
namespace {

// kB of huge pages in the mapping of /proc/self/smaps that holds `p`; -1 if none holds it.
long anon_huge_kb_at(const void* p) {
  std::ifstream smaps("/proc/self/smaps");
  const auto at = reinterpret_cast<std::uintptr_t>(p);
  bool inside = false;
  for (std::string line; std::getline(smaps, line);) {
    std::uintptr_t lo = 0, hi = 0;
    char dash = 0;
    std::istringstream head(line);
    if (head >> std::hex >> lo >> dash >> hi && dash == '-' && line.find(':') > line.find(' ')) {
      inside = lo <= at && at < hi;
      continue;
    }
    if (inside && line.rfind("AnonHugePages:", 0) == 0) return std::stol(line.substr(14));
  }
  return -1;
}

// Whether this kernel gives transparent huge pages to a region that asks (madvise or always).
bool huge_pages_on_request() {
  std::ifstream f("/sys/kernel/mm/transparent_hugepage/enabled");
  std::string mode;
  std::getline(f, mode);
  return mode.find("[always]") != std::string::npos || mode.find("[madvise]") != std::string::npos;
}

TEST(HugePages, LargeBuffersStartOnAHugePageAndKeepTheirContentsThroughGrowth) {
  HugeVector<std::uint64_t> v(kHugePageMinBytes / sizeof(std::uint64_t) + 3);
  EXPECT_EQ(reinterpret_cast<std::uintptr_t>(v.data()) % kHugePageBytes, 0u);
  std::iota(v.begin(), v.end(), std::uint64_t{7});
  v.resize(3 * v.size());
  EXPECT_EQ(reinterpret_cast<std::uintptr_t>(v.data()) % kHugePageBytes, 0u);
  for (std::size_t i = 0; i < v.size() / 3; ++i) ASSERT_EQ(v[i], i + 7) << "at " << i;
  for (std::size_t i = v.size() / 3; i < v.size(); ++i) ASSERT_EQ(v[i], 0u) << "at " << i;
}

TEST(HugePages, SmallBuffersAreOrdinaryVectors) {
  HugeVector<double> v{1.0, 2.0, 3.0};
  v.push_back(4.0);
  EXPECT_EQ(v.size(), 4u);
  EXPECT_DOUBLE_EQ(std::accumulate(v.begin(), v.end(), 0.0), 10.0);
  HugeVector<double> w = v;
  EXPECT_EQ(w, v);
}

TEST(HugePages, ALargeBufferIsBackedByHugePagesWhereTheKernelOffersThem) {
  if (!huge_pages_on_request()) GTEST_SKIP() << "transparent huge pages are off on this system";
  HugeVector<char> v(4 * kHugePageBytes, 1);  // written: the pages are faulted in
  const long kb = anon_huge_kb_at(v.data());
  ASSERT_GE(kb, 0) << "no mapping in /proc/self/smaps holds the buffer";
  EXPECT_GE(kb, static_cast<long>(kHugePageBytes / 1024));
}

}  // namespace
}  // namespace ejecta::dem
