// The .cine reader against the real files of data/cine (one per storage the reader supports; their
// README and expected_frames.csv, computed by an independent reader, and the DICe / hypercine gold
// images), against tiny synthetic files built here with known pixels, and against broken files.
#include "ejecta/stages/cine.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <numeric>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "ejecta/core/error.hpp"
#include "test_support.hpp"

namespace fs = std::filesystem;
using ejecta::CineOptions;
using ejecta::CineSource;
using ejecta::InputError;

namespace {

const fs::path kCineDir = fs::path(EJECTA_DATA_DIR) / "cine";

std::vector<std::uint8_t> slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

void spit(const fs::path& p, const std::vector<std::uint8_t>& bytes) {
  std::ofstream out(p, std::ios::binary);
  out.write(reinterpret_cast<const char*>(bytes.data()), std::streamsize(bytes.size()));
}

void put16(std::vector<std::uint8_t>& b, std::size_t at, std::uint16_t v) {
  b[at] = std::uint8_t(v);
  b[at + 1] = std::uint8_t(v >> 8);
}
void put32(std::vector<std::uint8_t>& b, std::size_t at, std::uint32_t v) {
  for (int k = 0; k < 4; ++k) b[at + k] = std::uint8_t(v >> (8 * k));
}
void put64(std::vector<std::uint8_t>& b, std::size_t at, std::uint64_t v) {
  for (int k = 0; k < 8; ++k) b[at + k] = std::uint8_t(v >> (8 * k));
}
std::uint32_t get32(const std::vector<std::uint8_t>& b, std::size_t at) {
  return std::uint32_t(b[at]) | std::uint32_t(b[at + 1]) << 8 | std::uint32_t(b[at + 2]) << 16 |
         std::uint32_t(b[at + 3]) << 24;
}
std::uint64_t get64(const std::vector<std::uint8_t>& b, std::size_t at) {
  return get32(b, at) | std::uint64_t(get32(b, at + 4)) << 32;
}

using ejecta::test::TempDir;

// ---------------------------------------------------------------------------------------------
// A synthetic .cine built from the public layout: file header (44), bitmap header (40), a SETUP of
// `setup_length` bytes (zero but for Mark, Length, FrameRate, RealBPP), a 1002 time-stamp block,
// the 64-bit offsets, then per image an 8-byte annotation (size, ImageSize) and the pixels.
// Pixel (x, y) of frame f (y = 0 at the top of the picture) has the code `code(f, x, y)`.
struct Synthetic {
  int width = 5, height = 3, frames = 2;
  int bits = 16;                      // 8 or 16 (plain), or 10 for packed 10-bit
  std::uint32_t setup_length = 1600;  // past RealBPP (896 + 4), before BlackLevel
  std::uint32_t frame_rate = 1000;
  std::uint32_t real_bpp = 12;
  std::uint32_t trigger_s = 1000, trigger_frac = 0;
  static std::uint16_t code(int f, int x, int y, int bits) {
    const int mask = bits == 8 ? 255 : bits == 10 ? 1023 : 4095;
    return std::uint16_t((100 * f + 10 * y + x + 7 * x * y) & mask);
  }
  std::vector<std::uint8_t> build() const {
    const bool packed = bits == 10;
    const std::size_t pixels = std::size_t(width) * height;
    const std::size_t image_bytes = packed ? (pixels * 10 + 7) / 8 : pixels * (bits / 8);
    const std::size_t off_setup = 84, off_tags = off_setup + setup_length;
    const std::size_t tag_bytes = 8 + 8 * std::size_t(frames);
    const std::size_t off_offsets = off_tags + tag_bytes;
    const std::size_t off_images = off_offsets + 8 * std::size_t(frames);
    std::vector<std::uint8_t> b(off_images + frames * (8 + image_bytes), 0);
    b[0] = 'C', b[1] = 'I';
    put16(b, 2, 44);
    put16(b, 6, 1);                   // Version
    put32(b, 16, std::uint32_t(-3));  // FirstImageNo
    put32(b, 20, std::uint32_t(frames));
    put32(b, 24, 44);
    put32(b, 28, std::uint32_t(off_setup));
    put32(b, 32, std::uint32_t(off_offsets));
    put32(b, 36, trigger_frac);
    put32(b, 40, trigger_s);
    put32(b, 44, 40);
    put32(b, 48, std::uint32_t(width));
    put32(b, 52, std::uint32_t(height));
    put16(b, 56, 1);
    put16(b, 58, std::uint16_t(packed ? 16 : bits));
    put32(b, 60, packed ? 256 : 0);
    put32(b, 64, std::uint32_t(image_bytes));
    put32(b, 80, packed ? 1024 : 1u << (bits == 8 ? 8 : real_bpp));
    b[off_setup + 140] = 'S', b[off_setup + 141] = 'T';
    put16(b, off_setup + 142, std::uint16_t(setup_length));
    put32(b, off_setup + 768, frame_rate);
    put32(b, off_setup + 896, packed ? 10 : bits == 8 ? 8 : real_bpp);
    put32(b, off_tags, std::uint32_t(tag_bytes));
    put16(b, off_tags + 4, 1002);
    for (int f = 0; f < frames; ++f) {
      // Frame f at trigger + 0.25 s + f / frame_rate, in units of 2^-32 s (rounded down, so the
      // tests allow 1e-6 ms).
      const double t = 0.25 + double(f) / frame_rate;
      const std::uint64_t ticks =
          std::uint64_t(trigger_s) * 4294967296ull + trigger_frac + std::uint64_t(t * 4294967296.0);
      put32(b, off_tags + 8 + 8 * f, std::uint32_t(ticks & 0xFFFFFFFFu));
      put32(b, off_tags + 12 + 8 * f, std::uint32_t(ticks >> 32));
      const std::size_t off = off_images + f * (8 + image_bytes);
      put64(b, off_offsets + 8 * f, off);
      put32(b, off, 8);
      put32(b, off + 4, std::uint32_t(image_bytes));
      std::uint8_t* px = b.data() + off + 8;
      if (packed) {  // top-down bit stream, 10 bits per code, MSB first
        for (std::size_t k = 0; k < pixels; ++k) {
          const int x = int(k % width), y = int(k / width);
          const unsigned c = code(f, x, y, 10);
          for (int bit = 0; bit < 10; ++bit)
            if (c >> (9 - bit) & 1)
              px[(k * 10 + bit) / 8] |= std::uint8_t(0x80 >> ((k * 10 + bit) % 8));
        }
      } else {  // bottom-up rows: stored row 0 is the bottom of the picture
        for (int y = 0; y < height; ++y)
          for (int x = 0; x < width; ++x) {
            const std::size_t at = std::size_t(height - 1 - y) * width + x;
            const std::uint16_t c = code(f, x, y, bits);
            if (bits == 8) {
              px[at] = std::uint8_t(c);
            } else {
              px[2 * at] = std::uint8_t(c);
              px[2 * at + 1] = std::uint8_t(c >> 8);
            }
          }
      }
    }
    return b;
  }
};

void expect_codes(CineSource& src, const Synthetic& s) {
  for (int f = 0; f < s.frames; ++f) {
    const cv::Mat m = src.read(f);
    ASSERT_EQ(m.rows, s.height);
    ASSERT_EQ(m.cols, s.width);
    ASSERT_EQ(m.channels(), 1);
    ASSERT_EQ(m.depth(), s.bits == 8 ? CV_8U : CV_16U);
    for (int y = 0; y < s.height; ++y)
      for (int x = 0; x < s.width; ++x) {
        const int got = s.bits == 8 ? m.at<std::uint8_t>(y, x) : m.at<std::uint16_t>(y, x);
        ASSERT_EQ(got, Synthetic::code(f, x, y, s.bits))
            << "frame " << f << " x " << x << " y " << y;
      }
  }
}

// ---------------------------------------------------------------------------------------------
// expected_frames.csv
struct ExpectedRow {
  std::string file;
  std::size_t index = 0;
  long long image_no = 0;
  double sum = 0, min = 0, max = 0, mean = 0;
  int px[6] = {};  // 0,0  W-1,0  0,H-1  W-1,H-1  W/2,H/2  10,20
  std::optional<double> lut12_sum;
  double t_minus_trigger_s = 0;
};

std::vector<ExpectedRow> load_expected() {
  std::ifstream in(kCineDir / "expected_frames.csv");
  std::string line;
  std::getline(in, line);  // header
  std::vector<ExpectedRow> rows;
  while (std::getline(in, line)) {
    if (!line.empty() && line.back() == '\r') line.pop_back();  // the CSV has CRLF line ends
    if (line.empty()) continue;
    std::vector<std::string> f;
    std::stringstream ss(line);
    std::string cell;
    while (std::getline(ss, cell, ',')) f.push_back(cell);
    if (line.back() == ',') f.push_back("");
    EXPECT_EQ(f.size(), 15u) << line;
    if (f.size() != 15u) continue;
    ExpectedRow r;
    r.file = f[0];
    r.index = std::stoul(f[1]);
    r.image_no = std::stoll(f[2]);
    r.sum = std::stod(f[3]);
    r.min = std::stod(f[4]);
    r.max = std::stod(f[5]);
    r.mean = std::stod(f[6]);
    for (int k = 0; k < 6; ++k) r.px[k] = std::stoi(f[7 + k]);
    if (!f[13].empty()) r.lut12_sum = std::stod(f[13]);
    r.t_minus_trigger_s = std::stod(f[14]);
    rows.push_back(r);
  }
  return rows;
}

struct Stats {
  double sum = 0, min = 0, max = 0, mean = 0;
};
Stats stats_of(const cv::Mat& m) {
  cv::Mat d;
  m.convertTo(d, CV_64F);
  Stats s;
  s.sum = cv::sum(d)[0];
  cv::minMaxLoc(d, &s.min, &s.max);
  s.mean = s.sum / double(m.total());
  return s;
}
int px_at(const cv::Mat& m, int x, int y) {
  return m.depth() == CV_8U ? m.at<std::uint8_t>(y, x) : m.at<std::uint16_t>(y, x);
}

// .rawi (DICe): uint32 width, height, bytes per value (8 or 4), then rows of little-endian floats.
cv::Mat read_rawi(const fs::path& p) {
  const auto b = slurp(p);
  if (b.size() < 12) return {};
  const int w = int(get32(b, 0)), h = int(get32(b, 4)), bpv = int(get32(b, 8));
  if (b.size() != 12 + std::size_t(w) * h * bpv) return {};
  cv::Mat out(h, w, CV_64F);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const std::size_t at = 12 + (std::size_t(y) * w + x) * bpv;
      if (bpv == 8) {
        double v;
        std::memcpy(&v, b.data() + at, 8);
        out.at<double>(y, x) = v;
      } else {
        float v;
        std::memcpy(&v, b.data() + at, 4);
        out.at<double>(y, x) = v;
      }
    }
  return out;
}

std::unique_ptr<CineSource> open_real(const std::string& rel, CineOptions opt = {}) {
  return CineSource::open(kCineDir / rel, opt);
}

}  // namespace

// ---------------------------------------------------------------------------------------------
TEST(CineLinLut, TableFactsFromTheReadme) {
  const auto& lut = ejecta::cine_linlut();
  EXPECT_EQ(std::accumulate(lut.begin(), lut.end(), 0LL), 1398175);
  for (std::size_t k = 1; k < lut.size(); ++k) ASSERT_LE(lut[k - 1], lut[k]) << k;
  const std::map<int, int> checkpoints = {
      {0, 2},     {1, 5},     {27, 30},   {55, 56},     {64, 64},    {85, 84},
      {115, 112}, {189, 189}, {243, 268}, {256, 290},   {299, 372},  {351, 491},
      {403, 632}, {442, 751}, {512, 998}, {1014, 4064}, {1023, 4095}};
  for (const auto& [code, value] : checkpoints) EXPECT_EQ(lut[code], value) << "code " << code;
}

TEST(CineUnpack, TenBitCodesMostSignificantBitFirst) {
  // Codes 1023, 0, 512, 1 | 5: 1111111111 0000000000 1000000000 0000000001 | 0000000101
  const std::uint8_t packed[7] = {0xFF, 0xC0, 0x08, 0x00, 0x01, 0x01, 0x40};
  std::uint16_t out[5] = {};
  ejecta::unpack_p10(packed, 5, out);
  EXPECT_EQ(out[0], 1023);
  EXPECT_EQ(out[1], 0);
  EXPECT_EQ(out[2], 512);
  EXPECT_EQ(out[3], 1);
  EXPECT_EQ(out[4], 5);
}

// ---------------------------------------------------------------------------------------------
// Synthetic files: known codes, known orientation.
TEST(CineSynthetic, SixteenBitBottomUpIsFlippedToTopRowFirst) {
  Synthetic s;
  auto src = CineSource::from_bytes(s.build(), "synthetic16");
  const auto& info = src->info();
  EXPECT_EQ(info.frames, 2u);
  EXPECT_EQ(info.width, 5);
  EXPECT_EQ(info.height, 3);
  EXPECT_EQ(info.bits_stored, 16);
  EXPECT_EQ(info.bits_used, 12);
  EXPECT_EQ(info.first_image_no, -3);
  ASSERT_TRUE(info.frame_rate_hz.has_value());
  EXPECT_DOUBLE_EQ(*info.frame_rate_hz, 1000.0);
  EXPECT_EQ(info.format, "cine");
  expect_codes(*src, s);
  ASSERT_TRUE(info.trigger_ms.has_value());
  EXPECT_NEAR(*info.trigger_ms, 250.0, 1e-6);
  ASSERT_TRUE(src->frame_time_ms(1).has_value());
  EXPECT_NEAR(*src->frame_time_ms(1), 251.0, 1e-6);
  EXPECT_FALSE(src->frame_time_ms(2).has_value());
  // A SETUP of 1600 bytes ends before BlackLevel (5732): absent, not read from the tags.
  EXPECT_FALSE(src->metadata().black_level.has_value());
  EXPECT_TRUE(src->metadata().camera_model.empty());
}

TEST(CineSynthetic, EightBitBottomUp) {
  Synthetic s;
  s.bits = 8;
  s.width = 7;
  auto src = CineSource::from_bytes(s.build(), "synthetic8");
  EXPECT_EQ(src->info().bits_stored, 8);
  EXPECT_EQ(src->info().bits_used, 8);
  expect_codes(*src, s);
}

TEST(CineSynthetic, PackedTenBitIsTopDownAndCodesAreStored) {
  Synthetic s;
  s.bits = 10;
  s.width = 7;  // 21 pixels: the bit stream does not end on a 4-pixel group
  auto src = CineSource::from_bytes(s.build(), "synthetic10");
  EXPECT_EQ(src->info().bits_stored, 16);
  EXPECT_EQ(src->info().bits_used, 10);
  EXPECT_TRUE(src->metadata().packed10);
  expect_codes(*src, s);

  CineOptions lin;
  lin.linearise_packed10 = true;
  auto linear = CineSource::from_bytes(s.build(), "synthetic10", lin);
  EXPECT_EQ(linear->info().bits_used, 12);
  const cv::Mat codes = src->read(1), values = linear->read(1);
  for (int y = 0; y < s.height; ++y)
    for (int x = 0; x < s.width; ++x)
      ASSERT_EQ(values.at<std::uint16_t>(y, x),
                ejecta::cine_linlut()[codes.at<std::uint16_t>(y, x)]);
}

TEST(CineSynthetic, OnlyTheRowsAboveALimitAreReadInEveryStorage) {
  // Bottom-up 16 and 8-bit storage (the top rows stored last) and packed 10-bit (top-down, the
  // bit stream not ending on a row).
  for (const int bits : {16, 8, 10}) {
    Synthetic s;
    s.bits = bits;
    s.width = 7;
    s.height = 9;
    auto src = CineSource::from_bytes(s.build(), "synthetic");
    ejecta::test::expect_rows_above_decode_alone(*src);
  }
}

TEST(CineSynthetic, FrameOutOfRangeIsAnInputError) {
  Synthetic s;
  auto src = CineSource::from_bytes(s.build(), "synthetic16");
  EXPECT_THROW(src->read(2), InputError);
  EXPECT_EQ(src->frame_name(1), "synthetic16 frame 1");
}

// ---------------------------------------------------------------------------------------------
// The real files.
TEST(CineReal, EveryExpectedFrameMatchesExactly) {
  const auto rows = load_expected();
  ASSERT_EQ(rows.size(), 30u);  // six frames of each of five files
  CineOptions raw;
  raw.raw_colour = true;  // invalid_color is colour: its rows are raw Bayer codes
  std::map<std::string, std::unique_ptr<CineSource>> open;
  std::size_t matched = 0;
  for (const auto& r : rows) {
    SCOPED_TRACE(r.file + " frame " + std::to_string(r.index));
    auto& src = open[r.file];
    if (!src) {
      src = open_real(r.file, raw);
      ejecta::test::expect_rows_above_decode_alone(*src, 1);
    }
    const auto& info = src->info();
    ASSERT_LT(r.index, info.frames);
    EXPECT_EQ(*info.first_image_no + (long long)r.index, r.image_no);
    const cv::Mat m = src->read(r.index);
    const Stats s = stats_of(m);
    bool ok = true;
    auto check = [&ok](bool good) {
      ok = ok && good;
      return good;
    };
    EXPECT_TRUE(check(s.sum == r.sum)) << s.sum << " vs " << r.sum;
    EXPECT_TRUE(check(s.min == r.min)) << s.min << " vs " << r.min;
    EXPECT_TRUE(check(s.max == r.max)) << s.max << " vs " << r.max;
    // The CSV has 4 decimals.
    EXPECT_TRUE(check(std::abs(s.mean - r.mean) <= 0.5e-4 + 1e-9)) << s.mean << " vs " << r.mean;
    const int w = m.cols, h = m.rows;
    const int xs[6] = {0, w - 1, 0, w - 1, w / 2, 10}, ys[6] = {0, 0, h - 1, h - 1, h / 2, 20};
    for (int k = 0; k < 6; ++k)
      EXPECT_TRUE(check(px_at(m, xs[k], ys[k]) == r.px[k]))
          << "pixel x " << xs[k] << " y " << ys[k] << ": " << px_at(m, xs[k], ys[k]) << " vs "
          << r.px[k];
    const auto t = src->frame_time_ms(r.index);
    ASSERT_TRUE(t.has_value());
    const double tol = 1e-9;  // 9 decimals of seconds in the CSV
    EXPECT_TRUE(check(std::abs(*t / 1000.0 - r.t_minus_trigger_s) <= tol))
        << *t / 1000.0 << " vs " << r.t_minus_trigger_s;
    if (r.lut12_sum) {
      double lut_sum = 0;
      for (auto it = m.begin<std::uint16_t>(); it != m.end<std::uint16_t>(); ++it)
        lut_sum += ejecta::cine_linlut()[*it];
      EXPECT_TRUE(check(lut_sum == *r.lut12_sum)) << lut_sum << " vs " << *r.lut12_sum;
    }
    if (ok) ++matched;
  }
  EXPECT_EQ(matched, rows.size()) << matched << "/" << rows.size() << " frames match";
}

TEST(CineReal, HeaderFactsOfEveryFile) {
  struct Fact {
    const char* file;
    std::size_t frames;
    int width, height, bits_stored, bits_used;
    long long first_image_no;
    double frame_rate_hz;
  };
  const Fact facts[] = {
      {"dice/invalid_color.cine", 6, 256, 128, 8, 8, 104814, 100},
      {"dice/packed_12bpp.cine", 6, 256, 128, 16, 10, 60, 100},
      {"dice/phantom_v1610.cine", 6, 256, 128, 8, 8, -85, 100},
      {"dice/phantom_v1610_16bpp.cine", 6, 256, 128, 16, 12, -85, 100},
      {"dice/phantom_v7_raw_16bpp.cine", 6, 256, 128, 16, 12, 238292, 80},
      {"dice/phantom_v9_raw_16bpp.cine", 6, 256, 128, 8, 8, 237439, 300},
      {"pims/cine_781.cine", 15, 256, 256, 16, 12, -5417, 9000},  // 90 000 fps / decimation 10
      {"pims/cine_legacy.cine", 97, 128, 128, 16, 14, -7722, 35087},
  };
  // The table names every .cine file of data/cine: a file added there without its facts fails.
  std::set<std::string> listed, present;
  for (const auto& f : facts) listed.insert(f.file);
  for (const auto& e : fs::recursive_directory_iterator(kCineDir))
    if (e.path().extension() == ".cine")
      present.insert(e.path().lexically_relative(kCineDir).generic_string());
  EXPECT_EQ(listed, present);
  CineOptions raw;
  raw.raw_colour = true;
  for (const auto& f : facts) {
    SCOPED_TRACE(f.file);
    auto src = open_real(f.file, raw);
    const auto& info = src->info();
    EXPECT_EQ(info.frames, f.frames);
    EXPECT_EQ(info.width, f.width);
    EXPECT_EQ(info.height, f.height);
    EXPECT_EQ(info.bits_stored, f.bits_stored);
    EXPECT_EQ(info.bits_used, f.bits_used);
    EXPECT_EQ(info.first_image_no, f.first_image_no);
    ASSERT_TRUE(info.frame_rate_hz.has_value());
    EXPECT_DOUBLE_EQ(*info.frame_rate_hz, f.frame_rate_hz);
    ASSERT_TRUE(info.trigger_ms.has_value());
    // Every image can be read (the last one ends exactly at the end of each file).
    const cv::Mat last = src->read(info.frames - 1);
    EXPECT_EQ(last.cols, f.width);
    EXPECT_EQ(last.rows, f.height);
  }
}

TEST(CineReal, DecimationAndTimeStampsOfCine781) {
  auto src = open_real("pims/cine_781.cine");
  const auto& meta = src->metadata();
  ASSERT_TRUE(meta.recording_rate_hz.has_value());
  EXPECT_DOUBLE_EQ(*meta.recording_rate_hz, 90000.0);
  EXPECT_DOUBLE_EQ(meta.decimation, 10.0);
  ASSERT_TRUE(meta.timestamp_rate_hz.has_value());
  EXPECT_NEAR(*meta.timestamp_rate_hz, 9003.21, 0.01);
  EXPECT_TRUE(meta.flip_v);  // recorded, not applied
  EXPECT_EQ(meta.camera_model, "Phantom v2012");
  EXPECT_EQ(meta.setup_length, 10412u);
  // Frame spacing from the stamps: 111.071 us.
  EXPECT_NEAR(*src->frame_time_ms(1) - *src->frame_time_ms(0), 0.111071, 1e-6);
}

TEST(CineReal, LegacySetupEndsAfterDescription) {
  auto src = open_real("pims/cine_legacy.cine");
  const auto& meta = src->metadata();
  EXPECT_EQ(meta.setup_length, 5692u);
  EXPECT_FALSE(meta.black_level.has_value());
  EXPECT_FALSE(meta.white_level.has_value());
  EXPECT_TRUE(meta.camera_model.empty());
  EXPECT_EQ(meta.camera_version, 73u);
  EXPECT_EQ(meta.software_version, 649u);
  EXPECT_DOUBLE_EQ(meta.decimation, 1.0);
  // 97 frames at 35 087 fps nominal; the stamps say 35 087.73.
  ASSERT_TRUE(meta.timestamp_rate_hz.has_value());
  EXPECT_NEAR(*meta.timestamp_rate_hz, 35087.73, 0.01);
  const cv::Mat m = src->read(96);
  double mx = 0;
  cv::minMaxLoc(m, nullptr, &mx);
  EXPECT_LT(mx, 16384.0);  // 14 bits used
}

TEST(CineReal, BlackAndWhiteLevelsFromSetup) {
  auto src = open_real("dice/packed_12bpp.cine");
  EXPECT_EQ(src->metadata().black_level, 64);
  EXPECT_EQ(src->metadata().white_level, 1014);
  EXPECT_EQ(src->metadata().camera_model, "Phantom v1610");
  EXPECT_EQ(src->metadata().real_bpp, 10u);
}

// DICe gold images (README section 3): the 8-bit-converted full frames and 12-bit windows.
TEST(CineReal, DiceGoldFullFrames) {
  const auto& lut = ejecta::cine_linlut();
  struct Case {
    const char* cine;
    const char* gold;
    int kind;  // 0: raw (8-bit), 1: raw * 255 / 4095, 2: LUT[raw] * 255 / 4095
  };
  const Case cases[] = {
      {"dice/packed_12bpp.cine", "gold/dice/packed_12bpp_d_0.rawi", 2},
      {"dice/phantom_v1610.cine", "gold/dice/phantom_v1610_d_0.rawi", 0},
      {"dice/phantom_v1610_16bpp.cine", "gold/dice/phantom_v1610_16bpp_d_0.rawi", 1}};
  for (const auto& c : cases) {
    SCOPED_TRACE(c.cine);
    const cv::Mat gold = read_rawi(kCineDir / c.gold);
    ASSERT_FALSE(gold.empty());
    const cv::Mat m = open_real(c.cine)->read(0);
    ASSERT_EQ(gold.size(), m.size());
    double worst = 0;
    for (int y = 0; y < m.rows; ++y)
      for (int x = 0; x < m.cols; ++x) {
        const int code = px_at(m, x, y);
        const double want = c.kind == 0   ? code
                            : c.kind == 1 ? code * 255.0 / 4095.0
                                          : lut[code] * 255.0 / 4095.0;
        worst = std::max(worst, std::abs(gold.at<double>(y, x) - want));
      }
    EXPECT_LT(worst, 1e-9);
  }
}

TEST(CineReal, DiceGoldMotionWindows) {
  const auto& lut = ejecta::cine_linlut();
  struct Case {
    const char* cine;
    std::size_t frame;
    int x, y;
    const char* gold;
    bool linear;  // LUT[raw] (12-bit) or raw
  };
  const Case cases[] = {
      {"dice/packed_12bpp.cine", 0, 170, 13, "gold/dice/motion_window_d_0.rawi", true},
      {"dice/packed_12bpp.cine", 0, 196, 72, "gold/dice/motion_window_d_1.rawi", true},
      {"dice/phantom_v1610.cine", 5, 158, 15, "gold/dice/motion_window_d_8.rawi", false},
      {"dice/phantom_v1610_16bpp.cine", 5, 95, 83, "gold/dice/motion_window_d_16.rawi", false}};
  for (const auto& c : cases) {
    SCOPED_TRACE(c.gold);
    const cv::Mat gold = read_rawi(kCineDir / c.gold);
    ASSERT_FALSE(gold.empty());
    const cv::Mat m = open_real(c.cine)->read(c.frame);
    ASSERT_LE(c.x + gold.cols, m.cols);
    ASSERT_LE(c.y + gold.rows, m.rows);
    for (int y = 0; y < gold.rows; ++y)
      for (int x = 0; x < gold.cols; ++x) {
        const int code = px_at(m, c.x + x, c.y + y);
        ASSERT_EQ(gold.at<double>(y, x), c.linear ? lut[code] : code) << "x " << x << " y " << y;
      }
  }
  // The same through the option: linearise_packed10 returns LUT[code].
  CineOptions lin;
  lin.linearise_packed10 = true;
  const cv::Mat gold = read_rawi(kCineDir / "gold/dice/motion_window_d_0.rawi");
  const cv::Mat m = open_real("dice/packed_12bpp.cine", lin)->read(0);
  for (int y = 0; y < gold.rows; ++y)
    for (int x = 0; x < gold.cols; ++x)
      ASSERT_EQ(gold.at<double>(y, x), m.at<std::uint16_t>(13 + y, 170 + x));
}

// hypercine's golds: packed frame 60 as round(raw * 255 / 1023), v7 frame 238292 as
// floor(raw * 255 / 4095). The v7 file has no row in expected_frames.csv: this covers it.
TEST(CineReal, HypercineGoldFrames) {
  {
    const cv::Mat gold = cv::imread(
        (kCineDir / "gold/hypercine/packed_12bpp_frame_60.tiff").string(), cv::IMREAD_UNCHANGED);
    ASSERT_EQ(gold.type(), CV_8UC1);
    const cv::Mat m = open_real("dice/packed_12bpp.cine")->read(0);
    ASSERT_EQ(gold.size(), m.size());
    for (int y = 0; y < m.rows; ++y)
      for (int x = 0; x < m.cols; ++x)
        ASSERT_EQ(gold.at<std::uint8_t>(y, x),
                  int(std::lround(m.at<std::uint16_t>(y, x) * 255.0 / 1023.0)))
            << "x " << x << " y " << y;
  }
  {
    const cv::Mat gold =
        cv::imread((kCineDir / "gold/hypercine/phantom_v7_raw_16bpp_frame_238292.tiff").string(),
                   cv::IMREAD_UNCHANGED);
    ASSERT_EQ(gold.type(), CV_8UC1);
    const cv::Mat m = open_real("dice/phantom_v7_raw_16bpp.cine")->read(0);
    ASSERT_EQ(gold.size(), m.size());
    for (int y = 0; y < m.rows; ++y)
      for (int x = 0; x < m.cols; ++x)
        ASSERT_EQ(gold.at<std::uint8_t>(y, x), m.at<std::uint16_t>(y, x) * 255 / 4095)
            << "x " << x << " y " << y;
  }
}

TEST(CineReal, ColourFilesAreRefused) {
  const char* f = "dice/invalid_color.cine";
  try {
    ejecta::open_cine(kCineDir / f);
    ADD_FAILURE() << f << " was not refused";
  } catch (const InputError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("colour .cine files are not supported"), std::string::npos) << what;
    EXPECT_NE(what.find(f), std::string::npos) << what;
    EXPECT_EQ(what.find('\n'), std::string::npos) << what;
  }
}

// ---------------------------------------------------------------------------------------------
// Broken files: always an InputError (one line naming the file), never a crash.
namespace {
void expect_refused(const fs::path& p, const std::string& needle = "") {
  try {
    auto src = CineSource::open(p);
    for (std::size_t i = 0; i < src->size(); ++i) src->read(i);
    ADD_FAILURE() << p << " was read without error";
  } catch (const InputError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find(p.string()), std::string::npos) << what;
    EXPECT_EQ(what.find('\n'), std::string::npos) << what;
    if (!needle.empty()) {
      EXPECT_NE(what.find(needle), std::string::npos) << what;
    }
  }
}
void expect_refused_bytes(std::vector<std::uint8_t> b, const std::string& needle) {
  try {
    auto src = CineSource::from_bytes(std::move(b), "crafted.cine");
    for (std::size_t i = 0; i < src->size(); ++i) src->read(i);
    ADD_FAILURE() << "crafted file was read without error (" << needle << ")";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
  }
}
}  // namespace

TEST(CineBroken, ZeroByteAndWrongMagic) {
  TempDir tmp;
  spit(tmp.path / "empty.cine", {});
  expect_refused(tmp.path / "empty.cine", "empty");
  auto b = Synthetic{}.build();
  b[0] = 'X';
  spit(tmp.path / "magic.cine", b);
  expect_refused(tmp.path / "magic.cine", "not a .cine file");
  spit(tmp.path / "short.cine", {'C', 'I', 44, 0});
  expect_refused(tmp.path / "short.cine", "too short");
  expect_refused(tmp.path / "missing.cine", "no such file");
  fs::create_directories(tmp.path / "dir.cine");
  expect_refused(tmp.path / "dir.cine", "not a regular file");
}

TEST(CineBroken, TruncatedCopiesOfARealFile) {
  TempDir tmp;
  const auto whole = slurp(kCineDir / "dice/phantom_v1610_16bpp.cine");
  ASSERT_EQ(whole.size(), 403932u);
  // Inside: the file header, the bitmap header, SETUP, the tags (10476..10620), the offset table,
  // the first annotation, the first image, the last image, the last byte.
  for (std::size_t cut : {1ul, 43ul, 60ul, 100ul, 5000ul, 10475ul, 10500ul, 10630ul, 10668ul,
                          10670ul, 30000ul, 403931ul}) {
    SCOPED_TRACE(cut);
    const fs::path p = tmp.path / ("cut_" + std::to_string(cut) + ".cine");
    spit(p, {whole.begin(), whole.begin() + cut});
    expect_refused(p);
  }
  spit(tmp.path / "whole.cine", whole);
  EXPECT_NO_THROW({
    auto src = CineSource::open(tmp.path / "whole.cine");
    src->read(5);
  });
}

TEST(CineBroken, CraftedHeaderClaimingABillionFrames) {
  TempDir tmp;
  auto b = Synthetic{}.build();
  put32(b, 20, 1000000000u);
  expect_refused_bytes(b, "ImageCount 1000000000");
  spit(tmp.path / "billion.cine", b);
  expect_refused(tmp.path / "billion.cine", "ImageCount");
}

TEST(CineBroken, OffsetsAndSizesPastTheFile) {
  const Synthetic s;
  const auto good = s.build();
  const std::size_t off_offsets = get32(good, 32);
  {
    auto b = good;  // second image offset far past the end
    put64(b, off_offsets + 8, 1ull << 40);
    expect_refused_bytes(b, "image 1 at offset");
  }
  {
    auto b = good;  // absurd width and height
    put32(b, 48, 1000000);
    put32(b, 52, 1000000);
    expect_refused_bytes(b, "implausible image size");
  }
  {
    auto b = good;  // plausible sides, but one image larger than the whole file
    put32(b, 48, 4000);
    put32(b, 52, 3000);
    expect_refused_bytes(b, "more than the whole file");
  }
  {
    auto b = good;  // the first annotation claims 4 GB
    put32(b, get64(good, off_offsets), 0xFFFFFFFFu);
    expect_refused_bytes(b, "annotation size");
  }
  {
    auto b = good;  // ImageSize smaller than the image
    put32(b, get64(good, off_offsets) + 4, 3);
    expect_refused_bytes(b, "ImageSize 3");
  }
  {
    auto b = good;  // offset table past the end
    put32(b, 32, 0xFFFFFF00u);
    expect_refused_bytes(b, "image offset table");
  }
  {
    auto b = good;  // SETUP Length past the end
    put16(b, 84 + 142, 65535);
    expect_refused_bytes(b, "SETUP");
  }
  {
    auto b = good;  // SETUP without its mark
    b[84 + 140] = 'X';
    expect_refused_bytes(b, "'ST'");
  }
  {
    auto b = good;
    put32(b, 20, 0);
    expect_refused_bytes(b, "no images");
  }
  {
    auto b = good;
    put32(b, 60, 1024);
    expect_refused_bytes(b, "packed 12-bit");
  }
  {
    auto b = good;  // a colour flag alone (CFA) is enough to refuse
    put32(b, 84 + 808, 3);
    expect_refused_bytes(b, "colour .cine files are not supported");
  }
}

TEST(CineBroken, MalformedTagsOnlyLoseTheTimes) {
  const Synthetic s;
  auto b = s.build();
  put32(b, 84 + s.setup_length, 3);  // block size below its own header: the walk stops
  auto src = CineSource::from_bytes(std::move(b), "tags.cine");
  EXPECT_FALSE(src->info().trigger_ms.has_value());
  EXPECT_FALSE(src->frame_time_ms(0).has_value());
  expect_codes(*src, s);
}

// Crafted broken inputs kept as regressions (tests/data/cine/*.cine, a few KB, made by
// `fuzz/make_cine_seeds.py --regressions tests/data/cine`; fuzz/run.sh findings go there too):
// each must be refused with one InputError line naming the file, never crash.
TEST(CineRegression, StoredBrokenInputsAreRefused) {
  const fs::path dir = fs::path(EJECTA_SOURCE_DIR) / "tests" / "data" / "cine";
  ASSERT_TRUE(fs::exists(dir)) << dir;
  std::size_t n = 0;
  for (const auto& e : fs::directory_iterator(dir)) {
    if (e.path().extension() != ".cine") continue;
    SCOPED_TRACE(e.path().string());
    expect_refused(e.path());
    ++n;
  }
  EXPECT_GE(n, 4u);
}
