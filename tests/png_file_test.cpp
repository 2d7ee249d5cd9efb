// PNG files (png_file.hpp): the direct decoder and libpng agree with OpenCV's reader on every
// filter and layout, the row limit, and the refusals.
#include "ejecta/stages/png_file.hpp"

#include <gtest/gtest.h>
#include <png.h>
#include <zlib.h>

#include <cstdint>
#include <fstream>
#include <functional>
#include <random>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "ejecta/core/error.hpp"
#include "test_support.hpp"

namespace fs = std::filesystem;
using ejecta::InputError;
using ejecta::read_png;
using ejecta::test::input_error_of;
using ejecta::test::TempDir;

namespace {

cv::Mat random_image(int rows, int cols, int type, unsigned seed) {
  cv::Mat m(rows, cols, type);
  cv::RNG rng(seed);
  if (CV_MAT_DEPTH(type) == CV_16U)
    rng.fill(m, cv::RNG::UNIFORM, 0, 65536);
  else
    rng.fill(m, cv::RNG::UNIFORM, 0, 256);
  // Smooth runs as well as noise, so that every filter wins on some rows.
  for (int y = 0; y < rows; y += 3) m.row(y).setTo(cv::Scalar::all(y * 7 % 200));
  return m;
}

void write_bytes(const fs::path& file, const std::vector<std::uint8_t>& bytes) {
  std::ofstream(file, std::ios::binary)
      .write(reinterpret_cast<const char*>(bytes.data()),
             static_cast<std::streamsize>(bytes.size()));
}

std::vector<std::uint8_t> read_bytes(const fs::path& file) {
  std::ifstream in(file, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), {}};
}

// A PNG written by libpng with what OpenCV cannot ask for: one filter type (PNG_FILTER_*),
// interlacing, a colour type and depth of the caller's (rows given as PNG stores them).
void write_with_libpng(const fs::path& file, int width, int height, int depth, int colour,
                       int filters, bool interlaced,
                       const std::vector<std::vector<std::uint8_t>>& rows,
                       const std::vector<png_color>& palette = {}) {
  std::FILE* f = std::fopen(file.c_str(), "wb");
  ASSERT_NE(f, nullptr);
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
  png_infop info = png_create_info_struct(png);
  png_init_io(png, f);
  png_set_IHDR(png, info, width, height, depth, colour,
               interlaced ? PNG_INTERLACE_ADAM7 : PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT,
               PNG_FILTER_TYPE_DEFAULT);
  if (!palette.empty()) png_set_PLTE(png, info, palette.data(), static_cast<int>(palette.size()));
  png_set_filter(png, PNG_FILTER_TYPE_BASE, filters);
  png_write_info(png, info);
  std::vector<png_bytep> pointers;
  for (const auto& r : rows) pointers.push_back(const_cast<png_bytep>(r.data()));
  png_write_image(png, pointers.data());
  png_write_end(png, nullptr);
  png_destroy_write_struct(&png, &info);
  std::fclose(f);
}

// The rows of `m` (CV_8U or CV_16U, 1/3/4 channels BGR(A)) as PNG stores them: RGB(A), big-endian.
std::vector<std::vector<std::uint8_t>> png_rows(const cv::Mat& m) {
  std::vector<std::vector<std::uint8_t>> out;
  const int ch = m.channels();
  const bool wide = m.depth() == CV_16U;
  for (int y = 0; y < m.rows; ++y) {
    std::vector<std::uint8_t> r;
    for (int x = 0; x < m.cols; ++x)
      for (int k = 0; k < ch; ++k) {
        const int from = ch >= 3 && k < 3 ? 2 - k : k;
        const unsigned v =
            wide ? m.ptr<std::uint16_t>(y)[x * ch + from] : m.ptr<std::uint8_t>(y)[x * ch + from];
        if (wide) r.push_back(static_cast<std::uint8_t>(v >> 8));
        r.push_back(static_cast<std::uint8_t>(v & 0xff));
      }
    out.push_back(r);
  }
  return out;
}

double max_difference(const cv::Mat& a, const cv::Mat& b) {
  if (a.size() != b.size() || a.type() != b.type()) return -1.0;
  return cv::norm(a, b, cv::NORM_INF);
}

}  // namespace

TEST(PngFile, EveryFilterDepthAndColourDecodesAsOpenCvReadsIt) {
  TempDir dir;
  const int filters[] = {PNG_FILTER_NONE, PNG_FILTER_SUB,   PNG_FILTER_UP,
                         PNG_FILTER_AVG,  PNG_FILTER_PAETH, PNG_ALL_FILTERS};
  const int types[] = {CV_8UC1, CV_8UC3, CV_8UC4, CV_16UC1, CV_16UC3, CV_16UC4};
  int n = 0;
  for (int type : types)
    for (int filter : filters) {
      const cv::Mat m = random_image(23, 37, type, 11u + n);
      const int ch = m.channels();
      const int colour = ch == 1   ? PNG_COLOR_TYPE_GRAY
                         : ch == 3 ? PNG_COLOR_TYPE_RGB
                                   : PNG_COLOR_TYPE_RGB_ALPHA;
      const fs::path file = dir / ("f" + std::to_string(n++) + ".png");
      write_with_libpng(file, m.cols, m.rows, m.depth() == CV_16U ? 16 : 8, colour, filter, false,
                        png_rows(m));
      const cv::Mat theirs = cv::imread(file.string(), cv::IMREAD_UNCHANGED);
      ASSERT_EQ(max_difference(theirs, m), 0.0) << "the test's writer, " << file;
      EXPECT_EQ(max_difference(read_png(file).image, m), 0.0)
          << "type " << type << " filter " << filter;
    }
}

TEST(PngFile, PalettesLowBitGreyAndInterlacingGoThroughLibpng) {
  TempDir dir;
  const int w = 19, h = 13;
  std::vector<std::vector<std::uint8_t>> indices(h, std::vector<std::uint8_t>(w));
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) indices[y][x] = static_cast<std::uint8_t>((x + 2 * y) % 3);
  const std::vector<png_color> palette = {{10, 20, 30}, {200, 100, 0}, {0, 0, 255}};
  write_with_libpng(dir / "palette.png", w, h, 8, PNG_COLOR_TYPE_PALETTE, PNG_FILTER_NONE, false,
                    indices, palette);
  const cv::Mat p = read_png(dir / "palette.png").image;
  ASSERT_EQ(p.type(), CV_8UC3);
  EXPECT_EQ(p.at<cv::Vec3b>(4, 5), cv::Vec3b(0, 100, 200));  // index (5 + 2 * 4) % 3 = 1, as BGR
  EXPECT_EQ(max_difference(p, cv::imread((dir / "palette.png").string(), cv::IMREAD_UNCHANGED)),
            0.0);

  // 1-bit grey: eight pixels a byte, full scale stays full scale.
  std::vector<std::vector<std::uint8_t>> bits(h, std::vector<std::uint8_t>((w + 7) / 8));
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      if ((x + y) % 2) bits[y][x / 8] |= static_cast<std::uint8_t>(0x80 >> (x % 8));
  write_with_libpng(dir / "bits.png", w, h, 1, PNG_COLOR_TYPE_GRAY, PNG_FILTER_NONE, false, bits);
  const cv::Mat b = read_png(dir / "bits.png").image;
  ASSERT_EQ(b.type(), CV_8UC1);
  EXPECT_EQ(b.at<std::uint8_t>(0, 1), 255);
  EXPECT_EQ(b.at<std::uint8_t>(0, 2), 0);

  // Interlaced 16-bit grey: the whole image, also when fewer rows are asked for.
  const cv::Mat m = random_image(h, w, CV_16UC1, 5);
  write_with_libpng(dir / "adam7.png", w, h, 16, PNG_COLOR_TYPE_GRAY, PNG_ALL_FILTERS, true,
                    png_rows(m));
  EXPECT_EQ(max_difference(read_png(dir / "adam7.png").image, m), 0.0);
  EXPECT_EQ(max_difference(read_png(dir / "adam7.png", 4).image, m), 0.0);
}

TEST(PngFile, OnlyTheRowsAboveTheLimitAreDecoded) {
  TempDir dir;
  for (int type : {CV_8UC1, CV_16UC3}) {
    const cv::Mat m = random_image(40, 31, type, 7);
    const fs::path file = dir / "f.png";
    ejecta::write_png(file, m);
    const cv::Mat top = read_png(file, 12).image;
    ASSERT_EQ(top.size(), m.size());
    EXPECT_EQ(max_difference(top.rowRange(0, 12), m.rowRange(0, 12)), 0.0);
    EXPECT_EQ(cv::countNonZero(top.rowRange(12, 40).reshape(1)), 0);
    EXPECT_EQ(max_difference(read_png(file, 40).image, m), 0.0);
    EXPECT_EQ(max_difference(read_png(file, 400).image, m), 0.0);
    EXPECT_EQ(max_difference(read_png(file, 0).image, cv::Mat::zeros(m.size(), m.type())), 0.0);
  }
}

TEST(PngFile, WrittenFilesAreWhatOpenCvReadsAndKeepTheirSamples) {
  TempDir dir;
  int n = 0;
  for (int type : {CV_8UC1, CV_8UC3, CV_8UC4, CV_16UC1, CV_16UC3}) {
    const cv::Mat m = random_image(17, 29, type, 3u + n);
    for (int level : {0, 6, 9}) {
      const fs::path file = dir / ("w" + std::to_string(n++) + ".png");
      ejecta::write_png(file, m, level);
      EXPECT_EQ(max_difference(cv::imread(file.string(), cv::IMREAD_UNCHANGED), m), 0.0)
          << "type " << type << " level " << level;
      EXPECT_EQ(max_difference(read_png(file).image, m), 0.0);
      EXPECT_EQ(ejecta::encode_png(m, level), read_bytes(file));
    }
  }
  EXPECT_THROW(ejecta::encode_png(cv::Mat(4, 4, CV_32F, cv::Scalar(1))), std::invalid_argument);
  EXPECT_THROW(ejecta::encode_png(cv::Mat(4, 4, CV_8UC2, cv::Scalar(1))), std::invalid_argument);
  EXPECT_THROW(ejecta::encode_png(cv::Mat()), std::invalid_argument);
  const std::string msg =
      input_error_of([&] { ejecta::write_png(dir / "no" / "such.png", cv::Mat(2, 2, CV_8U)); });
  EXPECT_EQ(msg.rfind((dir / "no" / "such.png").string() + ": cannot be written", 0), 0u) << msg;
}

TEST(PngFile, SixteenBitSignificantBitsComeFromTheSbitChunk) {
  TempDir dir;
  const cv::Mat m = random_image(6, 9, CV_16UC1, 2) & 0x0fff;
  const fs::path file = dir / "f.png";
  ejecta::write_png(file, m);
  EXPECT_FALSE(read_png(file).significant_bits.has_value());
  std::vector<std::uint8_t> bytes = read_bytes(file);
  // An sBIT chunk of 12 bits right after IHDR (8-byte signature + 25-byte IHDR chunk).
  std::vector<std::uint8_t> chunk = {0, 0, 0, 1, 's', 'B', 'I', 'T', 12};
  const std::uint32_t crc = static_cast<std::uint32_t>(crc32(0L, chunk.data() + 4, 5));
  for (int s : {24, 16, 8, 0}) chunk.push_back(static_cast<std::uint8_t>(crc >> s));
  bytes.insert(bytes.begin() + 33, chunk.begin(), chunk.end());
  write_bytes(file, bytes);
  const ejecta::PngImage p = read_png(file);
  EXPECT_EQ(p.significant_bits, 12);
  EXPECT_EQ(max_difference(p.image, m), 0.0);
}

TEST(PngFile, DamagedFilesAreInputErrorsNamingTheFileAndWhatIsWrong) {
  TempDir dir;
  const cv::Mat m = random_image(30, 30, CV_8UC1, 9);
  const fs::path good = dir / "good.png";
  ejecta::write_png(good, m);
  const std::vector<std::uint8_t> bytes = read_bytes(good);
  auto error_for = [&](const std::string& name, std::vector<std::uint8_t> b) {
    write_bytes(dir / name, b);
    return input_error_of([&] { read_png(dir / name); });
  };
  auto expect = [&](const std::string& msg, const std::string& name, const std::string& reason) {
    EXPECT_EQ(msg.rfind((dir / name).string() + ": cannot be read as an image (", 0), 0u) << msg;
    EXPECT_NE(msg.find(reason), std::string::npos) << msg;
  };
  std::vector<std::uint8_t> flipped = bytes;
  flipped[bytes.size() / 2] ^= 0x10;  // inside the image data
  expect(error_for("flipped.png", flipped), "flipped.png", "CRC error in its IDAT chunk");
  expect(error_for("short.png", {bytes.begin(), bytes.begin() + bytes.size() / 2}), "short.png",
         "the file ends");
  expect(error_for("empty.png", {}), "empty.png", "not a PNG file");
  std::vector<std::uint8_t> junk(200);
  std::mt19937 rng(4);
  for (auto& c : junk) c = static_cast<std::uint8_t>(rng());
  expect(error_for("junk.png", junk), "junk.png", "not a PNG file");
  // A header claiming 100,663,312 x 12 pixels over the image data of 30 x 30: refused before
  // anything is allocated for it, by either decoder.
  for (const int colour : {PNG_COLOR_TYPE_GRAY, PNG_COLOR_TYPE_PALETTE}) {
    std::vector<std::uint8_t> claim = bytes;
    const std::uint8_t header[13] = {
        0x06, 0, 0, 0x10, 0, 0, 0, 12, 8, static_cast<std::uint8_t>(colour), 0, 0, 0};
    std::copy(header, header + 13, claim.begin() + 16);
    const auto crc = static_cast<std::uint32_t>(crc32(0L, claim.data() + 12, 17));
    for (int k = 0; k < 4; ++k) claim[29 + k] = static_cast<std::uint8_t>(crc >> (24 - 8 * k));
    expect(error_for("huge.png", claim), "huge.png", "claims 100663312 x 12 pixels");
  }
  const std::string missing = input_error_of([&] { read_png(dir / "missing.png"); });
  EXPECT_EQ(missing,
            (dir / "missing.png").string() + ": cannot be read as an image (no such file)");
}
