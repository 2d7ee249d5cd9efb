// Stage 1 — frames: every source type on tiny images made here, with exact expected values.
#include "ejecta/stages/frames.hpp"

#include <gtest/gtest.h>
#include <tiffio.h>
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "ejecta/core/error.hpp"
#include "test_support.hpp"

namespace fs = std::filesystem;
using ejecta::InputError;

namespace {

using ejecta::test::input_error_of;
using ejecta::test::TempDir;

void write_text(const fs::path& p, const std::string& text) {
  std::ofstream(p, std::ios::binary) << text;
}

// 16-bit test frame: a ramp (x + 40 y + seed) with three marked pixels (those inside it).
cv::Mat frame16(int w, int h, int seed) {
  cv::Mat m(h, w, CV_16U);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      m.at<std::uint16_t>(y, x) = static_cast<std::uint16_t>(x + 40 * y + seed);
  m.at<std::uint16_t>(0, 0) = 1234;
  if (h > 2 && w > 3) m.at<std::uint16_t>(2, 3) = 4095;
  if (h > 5 && w > 10) m.at<std::uint16_t>(5, 10) = 65535;
  return m;
}

float grey_at(const cv::Mat& frame, int x, int y) {
  return ejecta::to_grey(frame).at<float>(y, x);
}

// One row of n samples as TIFF stores it: 16-bit in native order (libtiff swaps as needed), or
// 9-15 bits packed MSB-first (TIFF 6.0, FillOrder 1), the row padded to a whole byte.
std::vector<unsigned char> pack_row(const std::uint16_t* codes, int n, int bits) {
  std::vector<unsigned char> row((n * bits + 7) / 8, 0);
  if (bits == 16) {
    std::memcpy(row.data(), codes, n * 2);
    return row;
  }
  for (int x = 0; x < n; ++x)
    for (int b = 0; b < bits; ++b)
      if (codes[x] >> (bits - 1 - b) & 1) {
        const int bit = x * bits + b;
        row[bit / 8] |= static_cast<unsigned char>(0x80 >> (bit % 8));
      }
  return row;
}

// Writes a one-page grey TIFF through libtiff with the given layout; `codes` holds h*w samples.
void write_tiff_page(TIFF* tif, int w, int h, int bits, const std::vector<std::uint16_t>& codes,
                     std::uint16_t compression, int rows_per_strip,
                     std::optional<std::uint16_t> max_sample = std::nullopt) {
  TIFFSetField(tif, TIFFTAG_IMAGEWIDTH, w);
  TIFFSetField(tif, TIFFTAG_IMAGELENGTH, h);
  TIFFSetField(tif, TIFFTAG_BITSPERSAMPLE, bits);
  TIFFSetField(tif, TIFFTAG_SAMPLESPERPIXEL, 1);
  TIFFSetField(tif, TIFFTAG_PHOTOMETRIC, PHOTOMETRIC_MINISBLACK);
  TIFFSetField(tif, TIFFTAG_PLANARCONFIG, PLANARCONFIG_CONTIG);
  TIFFSetField(tif, TIFFTAG_COMPRESSION, compression);
  TIFFSetField(tif, TIFFTAG_ROWSPERSTRIP, rows_per_strip);
  if (max_sample) TIFFSetField(tif, TIFFTAG_MAXSAMPLEVALUE, *max_sample);
  for (int y = 0; y < h; ++y) {
    std::vector<unsigned char> row = pack_row(&codes[y * w], w, bits);
    ASSERT_EQ(TIFFWriteScanline(tif, row.data(), y, 0), 1);
  }
}

std::vector<std::uint16_t> ramp_codes(int w, int h, int mod, int offset) {
  std::vector<std::uint16_t> c(w * h);
  for (int i = 0; i < w * h; ++i) c[i] = static_cast<std::uint16_t>((i * 37 + offset) % mod);
  return c;
}

}  // namespace

// ------------------------------------------------------------------------------------------------

TEST(NaturalLess, DigitRunsCompareByValue) {
  using ejecta::natural_less;
  EXPECT_TRUE(natural_less("f2", "f10"));
  EXPECT_FALSE(natural_less("f10", "f2"));
  EXPECT_TRUE(natural_less("f9", "f10a"));
  EXPECT_TRUE(natural_less("f10", "f10a"));
  EXPECT_TRUE(natural_less("f10a", "f11"));
  EXPECT_TRUE(natural_less("a99", "b1"));
  EXPECT_FALSE(natural_less("f10", "f10"));
  // Longer than any integer type: still by value.
  EXPECT_TRUE(natural_less("x99999999999999999999999", "x100000000000000000000000"));
  // Equal values with different leading zeros: one strict, byte-wise order either way.
  EXPECT_NE(natural_less("f01", "f1"), natural_less("f1", "f01"));
  EXPECT_TRUE(natural_less("f01", "f1"));
  EXPECT_TRUE(natural_less("f001", "f01"));
}

TEST(NaturalLess, SortsAShuffledSequenceDeterministically) {
  const std::vector<std::string> expected = {"f0.png",  "f1.png",   "f2.png",  "f9.png",
                                             "f10.png", "f10a.png", "f11.png", "f100.png"};
  std::vector<std::string> names = expected;
  std::mt19937 rng(7);
  for (int k = 0; k < 5; ++k) {
    std::shuffle(names.begin(), names.end(), rng);
    std::sort(names.begin(), names.end(), ejecta::natural_less);
    EXPECT_EQ(names, expected);
  }
}

TEST(ListImageFiles, IgnoresNonImagesHiddenFilesAndFolders) {
  TempDir dir;
  const cv::Mat img(4, 4, CV_8U, cv::Scalar(7));
  for (const char* n : {"f10.png", "f2.PNG", "f1.tif", ".hidden.png", "._f3.png"})
    cv::imwrite((dir / n).string(), img);
  write_text(dir / "notes.txt", "x");
  write_text(dir / "times.csv", "1\n");
  fs::create_directories(dir / "sub.png");
  const auto files = ejecta::list_image_files(dir.path);
  std::vector<std::string> names;
  for (const auto& f : files) names.push_back(f.filename().string());
  EXPECT_EQ(names, (std::vector<std::string>{"f1.tif", "f2.PNG", "f10.png"}));
}

TEST(DirectorySource, ReadsInNaturalOrderAndIgnoresOtherFiles) {
  TempDir dir;
  // f1 holds 1, f2 holds 2, f10 holds 10: the read order must be 1, 2, 10.
  for (int v : {10, 1, 2})
    cv::imwrite((dir / cv::format("f%d.png", v)).string(), cv::Mat(6, 8, CV_8U, cv::Scalar(v)));
  write_text(dir / "readme.txt", "not a frame");
  auto src = ejecta::open_frames(dir.path);
  ASSERT_EQ(src->size(), 3u);
  EXPECT_EQ(src->info().format, "directory");
  EXPECT_EQ(src->info().width, 8);
  EXPECT_EQ(src->info().height, 6);
  EXPECT_EQ(src->info().bits_stored, 8);
  EXPECT_EQ(src->info().bits_used, 8);
  EXPECT_FALSE(src->info().frame_rate_hz);
  EXPECT_FLOAT_EQ(grey_at(src->read(0), 3, 3), 1.0f);
  EXPECT_FLOAT_EQ(grey_at(src->read(1), 3, 3), 2.0f);
  EXPECT_FLOAT_EQ(grey_at(src->read(2), 3, 3), 10.0f);
  EXPECT_EQ(src->frame_name(2), (dir / "f10.png").string());
  EXPECT_FALSE(src->frame_time_ms(0));
}

TEST(DirectorySource, Png16BitKeepsExactCodes) {
  TempDir dir;
  for (int i = 0; i < 3; ++i)
    ASSERT_TRUE(cv::imwrite((dir / cv::format("f%d.png", i)).string(), frame16(32, 24, i)));
  auto src = ejecta::open_frames(dir.path);
  EXPECT_EQ(src->info().bits_stored, 16);
  EXPECT_EQ(src->info().bits_used, 16);  // estimated from frame 0's maximum, 65535
  const cv::Mat f = src->read(2);
  EXPECT_EQ(f.type(), CV_16UC1);
  const cv::Mat g = ejecta::to_grey(f);
  EXPECT_EQ(g.type(), CV_32FC1);
  EXPECT_EQ(g.at<float>(0, 0), 1234.0f);
  EXPECT_EQ(g.at<float>(2, 3), 4095.0f);
  EXPECT_EQ(g.at<float>(5, 10), 65535.0f);
  EXPECT_EQ(g.at<float>(7, 9), 9.0f + 40 * 7 + 2);
  ejecta::test::expect_rows_above_decode_alone(*src, 3);
}

TEST(DirectorySource, Tiff16BitSequenceWithTwelveBitsUsed) {
  TempDir dir;
  for (int i = 0; i < 2; ++i) {
    cv::Mat m = frame16(32, 24, i) & 0x0fff;  // a 12-bit camera in a 16-bit container
    m.at<std::uint16_t>(4, 4) = 4095;
    m.at<std::uint16_t>(0, 0) = 1234;
    ASSERT_TRUE(cv::imwrite((dir / cv::format("img_%d.tif", i)).string(), m));
  }
  auto src = ejecta::open_frames(dir.path);
  EXPECT_EQ(src->info().bits_stored, 16);
  EXPECT_EQ(src->info().bits_used, 12);  // estimate: frame 0's maximum is 4095
  const cv::Mat g = ejecta::to_grey(src->read(1));
  EXPECT_EQ(g.at<float>(4, 4), 4095.0f);
  EXPECT_EQ(g.at<float>(0, 0), 1234.0f);
  EXPECT_EQ(g.at<float>(3, 5), static_cast<float>((5 + 40 * 3 + 1) & 0x0fff));
  ejecta::test::expect_rows_above_decode_alone(*src, 3);
}

TEST(DirectorySource, TiffTagsGiveSignificantBits) {
  TempDir dir;
  // Big-endian, LZW, three strips (the last one short), MaxSampleValue = 1023: 10 bits.
  const int w = 13, h = 11;
  const auto codes = ramp_codes(w, h, 1024, 5);
  TIFF* tif = TIFFOpen((dir / "a.tif").string().c_str(), "wb");
  ASSERT_NE(tif, nullptr);
  write_tiff_page(tif, w, h, 16, codes, COMPRESSION_LZW, 4, std::uint16_t{1023});
  TIFFClose(tif);
  auto src = ejecta::open_frames(dir.path);
  EXPECT_EQ(src->info().bits_used, 10);
  const cv::Mat f = src->read(0);
  ASSERT_EQ(f.type(), CV_16UC1);
  for (int i = 0; i < w * h; ++i) ASSERT_EQ(f.at<std::uint16_t>(i / w, i % w), codes[i]) << i;
}

TEST(TiffStack, PackedTwelveBitPagesDecodeExactly) {
  TempDir dir;
  const int w = 7, h = 5;  // odd width: rows end mid-byte
  const fs::path file = dir / "packed.tif";
  TIFF* tif = TIFFOpen(file.string().c_str(), "w");
  ASSERT_NE(tif, nullptr);
  std::vector<std::vector<std::uint16_t>> pages;
  for (int p = 0; p < 2; ++p) {
    pages.push_back(ramp_codes(w, h, 4096, 1000 * p + 4090));
    write_tiff_page(tif, w, h, 12, pages.back(), COMPRESSION_NONE, 2);
    ASSERT_TRUE(TIFFWriteDirectory(tif));
  }
  TIFFClose(tif);
  auto src = ejecta::open_frames(file);
  ASSERT_EQ(src->size(), 2u);
  EXPECT_EQ(src->info().bits_stored, 16);
  EXPECT_EQ(src->info().bits_used, 12);  // from BitsPerSample
  for (int p : {1, 0}) {
    const cv::Mat f = src->read(p);
    ASSERT_EQ(f.type(), CV_16UC1);
    for (int i = 0; i < w * h; ++i)
      ASSERT_EQ(f.at<std::uint16_t>(i / w, i % w), pages[p][i]) << "page " << p << " sample " << i;
  }
}

TEST(TiffStack, ReadsEachPageInAnyOrder) {
  TempDir dir;
  std::vector<cv::Mat> pages = {frame16(20, 10, 0), frame16(20, 10, 100), frame16(20, 10, 200)};
  pages[1].at<std::uint16_t>(9, 19) = 777;
  const fs::path file = dir / "stack.tiff";
  ASSERT_TRUE(cv::imwritemulti(file.string(), pages));
  auto src = ejecta::open_frames(file);
  EXPECT_EQ(src->info().format, "tiff");
  ASSERT_EQ(src->size(), 3u);
  EXPECT_EQ(src->info().width, 20);
  EXPECT_EQ(src->info().height, 10);
  for (std::size_t i : {0u, 1u, 2u, 1u, 0u, 2u}) {
    const cv::Mat f = src->read(i);
    ASSERT_EQ(f.type(), CV_16UC1);
    EXPECT_EQ(cv::norm(f, pages[i], cv::NORM_INF), 0.0) << "page " << i;
  }
  EXPECT_FLOAT_EQ(grey_at(src->read(1), 19, 9), 777.0f);
  EXPECT_EQ(src->frame_name(2), file.string() + " frame 2");
  ejecta::test::expect_rows_above_decode_alone(*src, 3);
}

TEST(TiffStack, TiledPagesDecodeIncludingPartialTiles) {
  TempDir dir;
  // 40 x 24 in 16 x 16 tiles: the right column and the bottom row of tiles are partly outside.
  const int w = 40, h = 24, t = 16;
  for (int bits : {16, 12}) {
    const fs::path file = dir / cv::format("tiled%d.tif", bits);
    std::vector<std::vector<std::uint16_t>> pages;
    TIFF* tif = TIFFOpen(file.string().c_str(), "w");
    ASSERT_NE(tif, nullptr);
    for (int p = 0; p < 3; ++p) {
      pages.push_back(ramp_codes(w, h, 1 << bits, 11 * p));
      TIFFSetField(tif, TIFFTAG_IMAGEWIDTH, w);
      TIFFSetField(tif, TIFFTAG_IMAGELENGTH, h);
      TIFFSetField(tif, TIFFTAG_BITSPERSAMPLE, bits);
      TIFFSetField(tif, TIFFTAG_SAMPLESPERPIXEL, 1);
      TIFFSetField(tif, TIFFTAG_PHOTOMETRIC, PHOTOMETRIC_MINISBLACK);
      TIFFSetField(tif, TIFFTAG_PLANARCONFIG, PLANARCONFIG_CONTIG);
      TIFFSetField(tif, TIFFTAG_COMPRESSION, p == 1 ? COMPRESSION_ADOBE_DEFLATE : COMPRESSION_NONE);
      TIFFSetField(tif, TIFFTAG_TILEWIDTH, t);
      TIFFSetField(tif, TIFFTAG_TILELENGTH, t);
      for (int ty = 0; ty < h; ty += t)
        for (int tx = 0; tx < w; tx += t) {
          std::vector<unsigned char> tile;
          for (int y = 0; y < t; ++y) {
            std::vector<std::uint16_t> codes(t, 0);  // outside the image: zeros
            for (int x = 0; x < t; ++x)
              if (ty + y < h && tx + x < w) codes[x] = pages.back()[(ty + y) * w + tx + x];
            const auto row = pack_row(codes.data(), t, bits);
            tile.insert(tile.end(), row.begin(), row.end());
          }
          ASSERT_GE(TIFFWriteTile(tif, tile.data(), tx, ty, 0, 0), 0);
        }
      ASSERT_TRUE(TIFFWriteDirectory(tif));
    }
    TIFFClose(tif);
    auto src = ejecta::open_frames(file);
    ASSERT_EQ(src->size(), 3u);
    EXPECT_EQ(src->info().bits_used, bits == 12 ? 12 : 16);
    for (int p : {2, 0, 1}) {
      const cv::Mat f = src->read(p);
      ASSERT_EQ(f.type(), CV_16UC1);
      for (int i = 0; i < w * h; ++i)
        ASSERT_EQ(f.at<std::uint16_t>(i / w, i % w), pages[p][i])
            << bits << "-bit page " << p << " sample " << i;
    }
    ejecta::test::expect_rows_above_decode_alone(*src, 3);
  }
}

TEST(TiffStack, OtherLayoutsGoThroughOpenCvAndUnsupportedSamplesAreNamed) {
  TempDir dir;
  // Signed 16-bit grey: not decoded directly; OpenCV reads it as CV_16S, which is refused.
  const fs::path file = dir / "signed.tif";
  TIFF* tif = TIFFOpen(file.string().c_str(), "w");
  ASSERT_NE(tif, nullptr);
  const auto codes = ramp_codes(8, 4, 3000, 0);
  TIFFSetField(tif, TIFFTAG_SAMPLEFORMAT, SAMPLEFORMAT_INT);
  write_tiff_page(tif, 8, 4, 16, codes, COMPRESSION_NONE, 4);
  TIFFClose(tif);
  const std::string msg = input_error_of([&] { ejecta::open_frames(file); });
  EXPECT_EQ(msg.rfind(file.string() + " frame 0: 8x4 signed 16-bit samples are not supported", 0),
            0u)
      << msg;

  // Min-is-white 8-bit grey goes through OpenCV (imreadmulti from that page), page by page.
  const fs::path white = dir / "white.tif";
  tif = TIFFOpen(white.string().c_str(), "w");
  ASSERT_NE(tif, nullptr);
  for (int p = 0; p < 2; ++p) {
    TIFFSetField(tif, TIFFTAG_IMAGEWIDTH, 4);
    TIFFSetField(tif, TIFFTAG_IMAGELENGTH, 2);
    TIFFSetField(tif, TIFFTAG_BITSPERSAMPLE, 8);
    TIFFSetField(tif, TIFFTAG_SAMPLESPERPIXEL, 1);
    TIFFSetField(tif, TIFFTAG_PHOTOMETRIC, PHOTOMETRIC_MINISWHITE);
    TIFFSetField(tif, TIFFTAG_ROWSPERSTRIP, 2);
    unsigned char px[8] = {0, 10, 20, 30, 40, 50, 60, static_cast<unsigned char>(70 + p)};
    for (int y = 0; y < 2; ++y) ASSERT_EQ(TIFFWriteScanline(tif, px + 4 * y, y, 0), 1);
    ASSERT_TRUE(TIFFWriteDirectory(tif));
  }
  TIFFClose(tif);
  auto src = ejecta::open_frames(white);
  ASSERT_EQ(src->size(), 2u);
  const cv::Mat f = src->read(1);
  ASSERT_EQ(f.type(), CV_8UC1);
  EXPECT_EQ(f.at<unsigned char>(0, 1), 255 - 10);  // OpenCV inverts: larger is brighter
  EXPECT_EQ(f.at<unsigned char>(1, 3), 255 - 71);  // page 1's own content
}

TEST(TiffStack, PageOfAnotherSizeIsNamed) {
  TempDir dir;
  const fs::path file = dir / "mixed.tif";
  ASSERT_TRUE(cv::imwritemulti(
      file.string(),
      std::vector<cv::Mat>{frame16(20, 10, 0), frame16(20, 10, 0), frame16(18, 10, 0)}));
  auto src = ejecta::open_frames(file);
  EXPECT_NO_THROW(src->read(1));
  const std::string msg = input_error_of([&] { src->read(2); });
  EXPECT_NE(msg.find(file.string() + " frame 2: 18x10 16-bit"), std::string::npos) << msg;
  EXPECT_NE(msg.find("is 20x10 16-bit"), std::string::npos) << msg;
}

TEST(ToGrey, ColourBecomesRec601Luma) {
  cv::Mat bgr(2, 3, CV_8UC3, cv::Scalar(0, 0, 0));
  bgr.at<cv::Vec3b>(1, 2) = cv::Vec3b(10, 200, 50);  // B, G, R
  const cv::Mat g = ejecta::to_grey(bgr);
  ASSERT_EQ(g.type(), CV_32FC1);
  EXPECT_FLOAT_EQ(g.at<float>(1, 2), static_cast<float>(0.114 * 10 + 0.587 * 200 + 0.299 * 50));
  EXPECT_EQ(g.at<float>(0, 0), 0.0f);

  cv::Mat bgr16(1, 1, CV_16UC3, cv::Scalar(1000, 2000, 3000));
  EXPECT_FLOAT_EQ(ejecta::to_grey(bgr16).at<float>(0, 0), 2185.0f);  // 114 + 1174 + 897

  cv::Mat bgra(1, 1, CV_8UC4, cv::Scalar(100, 100, 100, 3));  // alpha ignored
  EXPECT_FLOAT_EQ(ejecta::to_grey(bgra).at<float>(0, 0), 100.0f);
}

TEST(ToGrey, FloatPassesThroughWithNanAndInf) {
  cv::Mat f(1, 3, CV_32F);
  f.at<float>(0, 0) = 0.25f;
  f.at<float>(0, 1) = std::numeric_limits<float>::quiet_NaN();
  f.at<float>(0, 2) = std::numeric_limits<float>::infinity();
  const cv::Mat g = ejecta::to_grey(f);
  EXPECT_EQ(g.at<float>(0, 0), 0.25f);
  EXPECT_TRUE(std::isnan(g.at<float>(0, 1)));
  EXPECT_TRUE(std::isinf(g.at<float>(0, 2)));
  EXPECT_THROW(ejecta::to_grey(cv::Mat()), std::invalid_argument);
}

TEST(DirectorySource, ColourFrameGivesExactLuma) {
  TempDir dir;
  cv::Mat bgr(4, 5, CV_8UC3, cv::Scalar(1, 2, 3));
  bgr.at<cv::Vec3b>(2, 1) = cv::Vec3b(30, 60, 90);
  ASSERT_TRUE(cv::imwrite((dir / "c0.png").string(), bgr));
  auto src = ejecta::open_frames(dir.path);
  EXPECT_EQ(src->info().channels, 3);
  EXPECT_FLOAT_EQ(grey_at(src->read(0), 1, 2),
                  static_cast<float>(0.114 * 30 + 0.587 * 60 + 0.299 * 90));
}

TEST(VideoSource, MjpgAviCountsFramesAndKeepsContent) {
  TempDir dir;
  const fs::path file = dir / "shot.avi";
  const std::vector<int> levels = {30, 70, 110, 150, 190, 230};
  {
    cv::VideoWriter writer(file.string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 25.0,
                           cv::Size(64, 48), true);
    ASSERT_TRUE(writer.isOpened());
    for (int v : levels) {
      cv::Mat m(48, 64, CV_8UC3, cv::Scalar(v, v, v));
      cv::rectangle(m, cv::Rect(8, 8, 16, 16), cv::Scalar(255 - v, 255 - v, 255 - v), cv::FILLED);
      writer.write(m);
    }
  }
  auto src = ejecta::open_frames(file);
  EXPECT_EQ(src->info().format, "video");
  ASSERT_EQ(src->size(), levels.size());
  EXPECT_EQ(src->info().width, 64);
  EXPECT_EQ(src->info().height, 48);
  ASSERT_TRUE(src->info().frame_rate_hz);
  EXPECT_NEAR(*src->info().frame_rate_hz, 25.0, 1e-6);
  for (std::size_t i : {4u, 1u, 5u, 0u, 3u, 2u}) {  // forwards, backwards (re-opens), skipping
    const cv::Mat g = ejecta::to_grey(src->read(i));
    EXPECT_NEAR(g.at<float>(40, 50), levels[i], 4.0) << "frame " << i;
    EXPECT_NEAR(g.at<float>(16, 16), 255 - levels[i], 4.0) << "frame " << i;
  }
  EXPECT_THROW(src->read(6), std::out_of_range);
}

TEST(DirectorySource, FormatsOtherThanPngAndTiffGoThroughOpenCvsReader) {
  // BMP and 16-bit PGM frames are read by OpenCV's imread in libejecta_opencv.so, as stored.
  TempDir dir;
  cv::Mat colour(6, 9, CV_8UC3);
  cv::randu(colour, 0, 256);
  fs::create_directories(dir / "bmp");
  ASSERT_TRUE(cv::imwrite((dir / "bmp" / "f0.bmp").string(), colour));
  auto bmp = ejecta::open_frames(dir / "bmp");
  EXPECT_EQ(cv::norm(bmp->read(0), colour, cv::NORM_INF), 0.0);
  fs::create_directories(dir / "pgm");
  const cv::Mat wide = frame16(13, 7, 3);
  ASSERT_TRUE(cv::imwrite((dir / "pgm" / "f0.pgm").string(), wide));
  auto pgm = ejecta::open_frames(dir / "pgm");
  EXPECT_EQ(pgm->info().bits_stored, 16);
  EXPECT_EQ(cv::norm(pgm->read(0), wide, cv::NORM_INF), 0.0);
}

TEST(DirectorySource, FrameOfAnotherSizeIsNamed) {
  TempDir dir;
  for (int i = 0; i < 13; ++i)
    cv::imwrite((dir / cv::format("f%04d.png", i)).string(), frame16(i == 12 ? 300 : 320, 200, i));
  auto src = ejecta::open_frames(dir.path);
  EXPECT_NO_THROW(src->read(11));
  const std::string msg = input_error_of([&] { src->read(12); });
  EXPECT_EQ(msg, (dir / "f0012.png").string() + ": 300x200 16-bit, but frame 0 (" +
                     (dir / "f0000.png").string() + ") is 320x200 16-bit");
}

TEST(DirectorySource, FrameOfAnotherDepthOrChannelsIsNamed) {
  TempDir dir;
  cv::imwrite((dir / "f0.png").string(), frame16(8, 8, 0));
  cv::imwrite((dir / "f1.png").string(), cv::Mat(8, 8, CV_8U, cv::Scalar(1)));
  cv::imwrite((dir / "f2.png").string(), cv::Mat(8, 8, CV_16UC3, cv::Scalar(1, 2, 3)));
  auto src = ejecta::open_frames(dir.path);
  std::string msg = input_error_of([&] { src->read(1); });
  EXPECT_NE(msg.find("f1.png: 8x8 8-bit, but frame 0"), std::string::npos) << msg;
  msg = input_error_of([&] { src->read(2); });
  EXPECT_NE(msg.find("f2.png: 8x8 16-bit 3-channel, but frame 0"), std::string::npos) << msg;
}

TEST(DirectorySource, CorruptFrameIsNamed) {
  TempDir dir;
  for (int i = 0; i < 3; ++i)
    cv::imwrite((dir / cv::format("f%d.png", i)).string(), frame16(8, 8, i));
  std::string junk(300, '\0');
  std::mt19937 rng(3);
  for (char& c : junk) c = static_cast<char>(rng() & 0xff);
  write_text(dir / "f1.png", junk);
  write_text(dir / "f2.png", "");  // zero bytes
  auto src = ejecta::open_frames(dir.path);
  std::string msg = input_error_of([&] { src->read(1); });
  EXPECT_EQ(msg.rfind((dir / "f1.png").string() + ": cannot be read as an image", 0), 0u) << msg;
  msg = input_error_of([&] { src->read(2); });
  EXPECT_EQ(msg.rfind((dir / "f2.png").string() + ": ", 0), 0u) << msg;

  // A corrupt frame 0 fails at opening; so does a corrupt .tif (libtiff's reason is kept).
  write_text(dir / "f0.png", junk);
  msg = input_error_of([&] { ejecta::open_frames(dir.path); });
  EXPECT_EQ(msg.rfind((dir / "f0.png").string() + ": ", 0), 0u) << msg;
  write_text(dir / "bad.tif", junk);
  msg = input_error_of([&] { ejecta::open_frames(dir / "bad.tif"); });
  EXPECT_EQ(msg.rfind((dir / "bad.tif").string() + ": ", 0), 0u) << msg;
}

TEST(OpenFrames, EmptyDirectoryMissingPathAndUnknownKindAreInputErrors) {
  TempDir dir;
  std::string msg = input_error_of([&] { ejecta::open_frames(dir.path); });
  EXPECT_NE(msg.find(dir.path.string() + ": no image files"), std::string::npos) << msg;
  write_text(dir / "notes.txt", "x");  // only non-images: still empty
  msg = input_error_of([&] { ejecta::open_frames(dir.path); });
  EXPECT_NE(msg.find("no image files"), std::string::npos) << msg;
  msg = input_error_of([&] { ejecta::open_frames(dir / "nope"); });
  EXPECT_NE(msg.find((dir / "nope").string() + ": no such file"), std::string::npos) << msg;
  msg = input_error_of([&] { ejecta::open_frames(dir / "notes.txt"); });
  EXPECT_NE(msg.find("unsupported kind"), std::string::npos) << msg;
}

TEST(OpenFrames, SingleImageIsAOneFrameSource) {
  TempDir dir;
  ASSERT_TRUE(cv::imwrite((dir / "one.png").string(), frame16(9, 7, 0)));
  auto src = ejecta::open_frames(dir / "one.png");
  EXPECT_EQ(src->info().format, "image");
  ASSERT_EQ(src->size(), 1u);
  EXPECT_FLOAT_EQ(grey_at(src->read(0), 3, 2), 4095.0f);
}

TEST(DirectorySource, PngSignificantBitsChunk) {
  TempDir dir;
  cv::Mat m = frame16(8, 8, 0) & 0x3ff;  // 10-bit data; the file says 12 significant bits
  std::vector<unsigned char> png;
  ASSERT_TRUE(cv::imencode(".png", m, png));
  // Insert an sBIT chunk right after IHDR (8-byte signature + 25-byte IHDR chunk).
  std::vector<unsigned char> chunk = {0, 0, 0, 1, 's', 'B', 'I', 'T', 12};
  const uLong crc = crc32(0L, chunk.data() + 4, 5);
  for (int s : {24, 16, 8, 0}) chunk.push_back(static_cast<unsigned char>(crc >> s));
  png.insert(png.begin() + 33, chunk.begin(), chunk.end());
  std::ofstream(dir / "f.png", std::ios::binary)
      .write(reinterpret_cast<const char*>(png.data()), static_cast<std::streamsize>(png.size()));
  auto src = ejecta::open_frames(dir.path);
  EXPECT_EQ(src->info().bits_used, 12);  // the file's word, not the 10-bit estimate
  EXPECT_FLOAT_EQ(grey_at(src->read(0), 0, 0), static_cast<float>(1234 & 0x3ff));
}

TEST(TimesCsv, OneColumnWithHeader) {
  TempDir dir;
  for (int i = 0; i < 3; ++i)
    cv::imwrite((dir / cv::format("f%d.png", i)).string(), cv::Mat::zeros(4, 4, CV_8U));
  write_text(dir / "times.csv", "t_ms\r\n30.0\r\n# a comment\r\n32.5\r\n\r\n34.75\r\n");
  auto src = ejecta::open_frames(dir.path);
  ASSERT_TRUE(src->frame_time_ms(2));
  EXPECT_DOUBLE_EQ(*src->frame_time_ms(0), 30.0);
  EXPECT_DOUBLE_EQ(*src->frame_time_ms(1), 32.5);
  EXPECT_DOUBLE_EQ(*src->frame_time_ms(2), 34.75);
  EXPECT_FALSE(src->frame_time_ms(3));

  // A spreadsheet's UTF-8 byte-order mark before a header-less first row.
  write_text(dir / "times.csv",
             "\xEF\xBB\xBF"
             "1.5\n2.5\n3.5\n");
  EXPECT_DOUBLE_EQ(*ejecta::open_frames(dir.path)->frame_time_ms(0), 1.5);
}

TEST(TimesCsv, FileColumnMatchesByName) {
  TempDir dir;
  for (int i : {1, 2, 10})
    cv::imwrite((dir / cv::format("f%d.png", i)).string(), cv::Mat::zeros(4, 4, CV_8U));
  // Listed in byte-wise order, which is not the frames' natural order.
  write_text(dir / "times.csv", "f1.png,1.0\n\"f10.png\", 9.5\nf2.png,2.0\n");
  auto src = ejecta::open_frames(dir.path);
  EXPECT_DOUBLE_EQ(*src->frame_time_ms(0), 1.0);
  EXPECT_DOUBLE_EQ(*src->frame_time_ms(1), 2.0);
  EXPECT_DOUBLE_EQ(*src->frame_time_ms(2), 9.5);
}

TEST(TimesCsv, BadFilesAreRejectedNamingTheLine) {
  TempDir dir;
  for (int i = 0; i < 3; ++i)
    cv::imwrite((dir / cv::format("f%d.png", i)).string(), cv::Mat::zeros(4, 4, CV_8U));
  const std::string csv = (dir / "times.csv").string();
  const auto error_for = [&](const std::string& text) {
    write_text(dir / "times.csv", text);
    return input_error_of([&] { ejecta::open_frames(dir.path); });
  };
  EXPECT_EQ(error_for("t_ms\n30\n3x2\n34\n").rfind(csv + ":3: '3x2' is not a time", 0), 0u);
  EXPECT_EQ(error_for("30\n32\n").rfind(csv + ":2: 2 time rows, but the directory has 3", 0), 0u);
  EXPECT_EQ(error_for("30\n32\n31\n").rfind(csv + ":3: time 31", 0), 0u);
  EXPECT_EQ(error_for("30\n32\nnan\n").rfind(csv + ":3: the time is not finite", 0), 0u);
  EXPECT_EQ(error_for("30\n32\n34\n36\n").rfind(csv + ":4: 4 time rows", 0), 0u);
  EXPECT_EQ(
      error_for("f0.png,1\nf1.png,2\nf9.png,3\n").rfind(csv + ":3: 'f9.png' is not a frame", 0),
      0u);
  EXPECT_EQ(error_for("f0.png,1\nf1.png,2\nf1.png,3\n").rfind(csv + ":3: a second row", 0), 0u);
  EXPECT_EQ(error_for("f0.png,1\nf1.png,2\n").rfind(csv + ": no row for frame 2 (f2.png)", 0), 0u);
  EXPECT_EQ(error_for("f0.png,1\n2\n").rfind(csv + ":2: has 1 fields", 0), 0u);
  EXPECT_EQ(error_for("").rfind(csv + ": 0 time rows", 0), 0u);
}

TEST(TiffStack, ColourAndFloatPagesKeepTheirValues) {
  TempDir dir;
  cv::Mat bgr(6, 5, CV_16UC3, cv::Scalar(1, 2, 3));
  bgr.at<cv::Vec3w>(4, 3) = cv::Vec3w(1000, 2000, 3000);        // B, G, R
  ASSERT_TRUE(cv::imwrite((dir / "rgb16.tif").string(), bgr));  // stored as RGB
  auto src = ejecta::open_frames(dir / "rgb16.tif");
  const cv::Mat f = src->read(0);
  ASSERT_EQ(f.type(), CV_16UC3);
  EXPECT_EQ(cv::norm(f, bgr, cv::NORM_INF), 0.0);  // back in BGR order
  EXPECT_FLOAT_EQ(grey_at(f, 3, 4), 2185.0f);

  cv::Mat fl(3, 4, CV_32F, cv::Scalar(0.5));
  fl.at<float>(1, 2) = std::numeric_limits<float>::quiet_NaN();
  fl.at<float>(2, 3) = -1.0e-3f;
  ASSERT_TRUE(cv::imwrite((dir / "float.tif").string(), fl));
  src = ejecta::open_frames(dir / "float.tif");
  EXPECT_EQ(src->info().bits_stored, 32);
  const cv::Mat g = ejecta::to_grey(src->read(0));
  EXPECT_TRUE(std::isnan(g.at<float>(1, 2)));
  EXPECT_EQ(g.at<float>(2, 3), -1.0e-3f);
  EXPECT_EQ(g.at<float>(0, 0), 0.5f);
}

TEST(TiffStack, HeaderClaimingMoreThanTheFileHoldsIsRefused) {
  TempDir dir;
  // A hand-made little-endian TIFF: 30000 x 30000 8-bit grey in one uncompressed strip, 900 MB
  // claimed, 122 bytes present. It must be refused before any frame buffer is allocated.
  std::string t = std::string("II*\0", 4) + std::string("\x08\0\0\0", 4);
  const auto u16 = [&](unsigned v) {
    t += static_cast<char>(v & 0xff);
    t += static_cast<char>(v >> 8);
  };
  const auto u32 = [&](std::uint32_t v) {
    u16(v & 0xffff);
    u16(v >> 16);
  };
  const auto entry = [&](unsigned tag, unsigned type, std::uint32_t value) {
    u16(tag);
    u16(type);
    u32(1);
    if (type == 3) {  // SHORT: value in the first two bytes of the field
      u16(value);
      u16(0);
    } else {
      u32(value);
    }
  };
  u16(8);
  entry(256, 4, 30000);       // ImageWidth
  entry(257, 4, 30000);       // ImageLength
  entry(258, 3, 8);           // BitsPerSample
  entry(259, 3, 1);           // Compression: none
  entry(262, 3, 1);           // Photometric: min-is-black
  entry(273, 4, 110);         // StripOffsets
  entry(278, 4, 30000);       // RowsPerStrip
  entry(279, 4, 900000000u);  // StripByteCounts
  u32(0);                     // no next IFD
  t += std::string(12, '\x7f');
  write_text(dir / "claims.tif", t);
  const std::string msg = input_error_of([&] {
    auto src = ejecta::open_frames(dir / "claims.tif");
    src->read(0);
  });
  EXPECT_EQ(msg.rfind((dir / "claims.tif").string(), 0), 0u) << msg;
  EXPECT_NE(msg.find("more than the file holds"), std::string::npos) << msg;
}

TEST(VideoSource, Mp4ThroughFfmpeg) {
  TempDir dir;
  const fs::path file = dir / "shot.mp4";
  {
    cv::VideoWriter writer(file.string(), cv::VideoWriter::fourcc('m', 'p', '4', 'v'), 50.0,
                           cv::Size(64, 48), true);
    if (!writer.isOpened()) GTEST_SKIP() << "no MPEG-4 encoder in this OpenCV build";
    for (int i = 0; i < 9; ++i)
      writer.write(cv::Mat(48, 64, CV_8UC3, cv::Scalar::all(20 + 25 * i)));
  }
  auto src = ejecta::open_frames(file);
  ASSERT_EQ(src->size(), 9u);
  EXPECT_NEAR(*src->info().frame_rate_hz, 50.0, 1e-6);
  for (std::size_t i : {8u, 2u, 5u})
    EXPECT_NEAR(cv::mean(ejecta::to_grey(src->read(i)))[0], 20 + 25 * static_cast<double>(i), 4.0);
}
