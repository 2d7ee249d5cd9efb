// The Photron MRAW reader against the two real recordings of data/mraw (their expected_frames.csv
// was computed by an independent reading), against tiny recordings written here with known pixels
// (8-bit, 16-bit with its effective bits low or high, 12-bit packed; .cihx and .cih headers), and
// against broken ones: each refused with one line naming the file and what is wrong.
#include "ejecta/stages/mraw.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "cli_support.hpp"
#include "ejecta/core/error.hpp"
#include "ejecta/io/io.hpp"
#include "ejecta/stages/frames.hpp"
#include "test_support.hpp"

namespace fs = std::filesystem;
using ejecta::InputError;
using ejecta::MrawSource;
using ejecta::test::TempDir;

namespace {

const fs::path kMrawDir = fs::path(EJECTA_DATA_DIR) / "mraw";

struct Row {
  std::string file;
  std::size_t index = 0;
  long long image_no = 0, sum = 0, min = 0, max = 0;
  double mean = 0.0;
  long long px[6] = {};  // (0,0) (W-1,0) (0,H-1) (W-1,H-1) (W/2,H/2) (10,20)
};

std::vector<Row> expected_rows() {
  std::ifstream in(kMrawDir / "expected_frames.csv");
  std::string line;
  std::getline(in, line);  // header
  std::vector<Row> rows;
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    std::replace(line.begin(), line.end(), ',', ' ');
    std::istringstream s(line);
    Row r;
    s >> r.file >> r.index >> r.image_no >> r.sum >> r.min >> r.max >> r.mean;
    for (long long& p : r.px) s >> p;
    rows.push_back(r);
  }
  return rows;
}

void expect_row(MrawSource& src, const Row& r) {
  SCOPED_TRACE(r.file + " frame " + std::to_string(r.index));
  const cv::Mat m = src.read(r.index);
  ASSERT_EQ(m.type(), CV_16UC1);
  EXPECT_EQ(src.info().first_image_no.value() + static_cast<long long>(r.index), r.image_no);
  long long sum = 0, lo = 1 << 30, hi = -1;
  for (int y = 0; y < m.rows; ++y)
    for (int x = 0; x < m.cols; ++x) {
      const long long v = m.at<std::uint16_t>(y, x);
      sum += v;
      lo = std::min(lo, v);
      hi = std::max(hi, v);
    }
  EXPECT_EQ(sum, r.sum);
  EXPECT_EQ(lo, r.min);
  EXPECT_EQ(hi, r.max);
  EXPECT_NEAR(double(sum) / double(m.total()), r.mean, 5e-5);
  const int w = m.cols, h = m.rows;
  const int xy[6][2] = {{0, 0}, {w - 1, 0}, {0, h - 1}, {w - 1, h - 1}, {w / 2, h / 2}, {10, 20}};
  for (int k = 0; k < 6; ++k)
    EXPECT_EQ(m.at<std::uint16_t>(xy[k][1], xy[k][0]), r.px[k]) << "pixel " << k;
}

void spit(const fs::path& p, const std::string& bytes) {
  std::ofstream(p, std::ios::binary).write(bytes.data(), std::streamsize(bytes.size()));
}

// A tiny recording's header, in either kind.
struct Header {
  int width = 6, height = 4, frames = 3, bit = 16, depth = 12;
  std::string side = "Lower", type = "Mono", camera = "FASTCAM Mini type 100K-M-16GB";
  long long start = -5, skip = 4;
  double rate = 20000.0;

  std::string cihx() const {
    std::ostringstream x;
    x << "!!! This file can not be edited. !!!" << std::string(8, '\0') << "CIHX"
      << std::string(4, '\x01') << "<?xml version='1.0' encoding='UTF-8'?>\r\n<cih>\r\n"
      << "<imageFileInfo><fileFormat>Mraw</fileFormat></imageFileInfo>\r\n"
      << "<imageDataInfo><resolution><width>" << width << "</width><height>" << height
      << "</height></resolution><colorInfo><type>" << type << "</type><bit>" << bit
      << "</bit></colorInfo><effectiveBit><depth>" << depth << "</depth><side>" << side
      << "</side></effectiveBit></imageDataInfo>\r\n<frameInfo><recordedFrame>100</recordedFrame>"
      << "<totalFrame>" << frames << "</totalFrame><startFrame>" << start
      << "</startFrame><skipFrame>" << skip << "</skipFrame></frameInfo>\r\n<recordInfo>"
      << "<recordRate>" << rate << "</recordRate><shutterSpeed>50000</shutterSpeed>"
      << "</recordInfo>\r\n<deviceInfo><deviceName>" << camera << "</deviceName></deviceInfo>\r\n"
      << "</cih>\r\n"
      << std::string(16, '\x1a');
    return x.str();
  }
  std::string cih() const {
    std::ostringstream t;
    t << "#Camera Information Header\r\nDate : 2024/1/2\r\nTime : 10:11\r\nCamera Type : " << camera
      << "\r\nRecord Rate(fps) : " << rate << "\r\nShutter Speed(s) : 1/50000\r\n"
      << "Total Frame : " << frames << "\r\nStart Frame : " << start << "\r\nSkip Frame : " << skip
      << "\r\nImage Width : " << width << "\r\nImage Height : " << height
      << "\r\nColor Type : " << type << "\r\nColor Bit : " << bit << "\r\nFile Format : MRaw\r\n"
      << "EffectiveBit Depth : " << depth << "\r\nEffectiveBit Side : " << side << "\r\nEND\r\n";
    return t.str();
  }
};

// Pixel (x, y) of frame f, inside `bits` bits.
int code(int f, int x, int y, int bits) {
  return (300 * f + 37 * y + 11 * x + 5 * x * y) & ((1 << bits) - 1);
}

// The frame data of `h`, pixel (x, y) of frame f = code(f, x, y, depth), stored as h says.
std::string frames_of(const Header& h) {
  std::string out;
  for (int f = 0; f < h.frames; ++f) {
    std::vector<int> px;
    for (int y = 0; y < h.height; ++y)
      for (int x = 0; x < h.width; ++x) px.push_back(code(f, x, y, h.depth));
    if (h.bit == 8) {
      for (int v : px) out += char(v);
    } else if (h.bit == 16) {
      const int shift = h.side == "Higher" ? 16 - h.depth : 0;
      for (int v : px) {
        const int word = v << shift;
        out += char(word & 0xFF);
        out += char(word >> 8);
      }
    } else {
      for (std::size_t k = 0; k + 1 < px.size(); k += 2) {
        out += char(px[k] >> 4);
        out += char(((px[k] & 0x0F) << 4) | (px[k + 1] >> 8));
        out += char(px[k + 1] & 0xFF);
      }
    }
  }
  return out;
}

void expect_codes(MrawSource& src, const Header& h) {
  ASSERT_EQ(src.size(), std::size_t(h.frames));
  for (int f = 0; f < h.frames; ++f) {
    const cv::Mat m = src.read(std::size_t(f));
    ASSERT_EQ(m.type(), h.bit == 8 ? CV_8UC1 : CV_16UC1);
    ASSERT_EQ(m.cols, h.width);
    ASSERT_EQ(m.rows, h.height);
    for (int y = 0; y < h.height; ++y)
      for (int x = 0; x < h.width; ++x) {
        const int v = h.bit == 8 ? m.at<std::uint8_t>(y, x) : m.at<std::uint16_t>(y, x);
        ASSERT_EQ(v, code(f, x, y, h.depth)) << "frame " << f << " (" << x << ", " << y << ")";
      }
  }
}

// `what` refused with an InputError whose one line contains `needle` and `file`.
template <typename F>
void expect_refused(F&& what, const std::string& needle, const std::string& file) {
  try {
    what();
    ADD_FAILURE() << "not refused; expected \"" << needle << "\"";
  } catch (const InputError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find(needle), std::string::npos) << m;
    EXPECT_NE(m.find(file), std::string::npos) << m;
    EXPECT_EQ(m.find('\n'), std::string::npos) << m;
  }
}

}  // namespace

TEST(Mraw, EveryListedFrameOfTheRealRecordingsIsExact) {
  const auto rows = expected_rows();
  ASSERT_EQ(rows.size(), 5u);
  for (const Row& r : rows) {
    // Through each of the pair's files, as a shot's source may name either.
    for (const char* ext : {".mraw", ".cihx"}) {
      auto src = MrawSource::open(kMrawDir / fs::path(r.file).replace_extension(ext));
      expect_row(*src, r);
      ejecta::test::expect_rows_above_decode_alone(*src, 1);
    }
  }
}

TEST(Mraw, RealHeadersGiveTheRecordingsGeometryAndTimes) {
  auto beam = MrawSource::open(kMrawDir / "beam.cihx");
  EXPECT_EQ(beam->info().format, "mraw");
  EXPECT_EQ(beam->info().frames, 4u);
  EXPECT_EQ(beam->info().width, 1024);
  EXPECT_EQ(beam->info().height, 80);
  EXPECT_EQ(beam->info().bits_stored, 16);
  EXPECT_EQ(beam->info().bits_used, 12);
  // 50 000 fps saved every 2500th frame: 20 frames a second in the file, 50 ms apart.
  EXPECT_DOUBLE_EQ(*beam->info().frame_rate_hz, 20.0);
  EXPECT_DOUBLE_EQ(*beam->frame_time_ms(3) - *beam->frame_time_ms(2), 50.0);
  EXPECT_EQ(beam->metadata().camera_model, "FASTCAM SA-Z type 2100K-M-64GB");

  auto ball = MrawSource::open(kMrawDir / "ball_12bit.mraw");
  EXPECT_EQ(ball->metadata().colour_bit, 12);
  EXPECT_EQ(ball->metadata().header_path, kMrawDir / "ball_12bit.cihx");
  EXPECT_EQ(*ball->info().first_image_no, 52);
  EXPECT_DOUBLE_EQ(*ball->info().frame_rate_hz, 30000.0);
  EXPECT_DOUBLE_EQ(*ball->info().trigger_ms, 52.0 / 30.0);
  EXPECT_DOUBLE_EQ(*ball->frame_time_ms(14), 66.0 / 30.0);
  EXPECT_FALSE(ball->frame_time_ms(15));
}

TEST(Mraw, OpenFramesDispatchesEveryFileOfThePair) {
  for (const char* f : {"beam.mraw", "beam.cihx"}) {
    auto src = ejecta::open_frames(kMrawDir / f);
    EXPECT_EQ(src->info().format, "mraw") << f;
    EXPECT_EQ(src->frame_name(1), (kMrawDir / "beam.mraw").string() + " frame 1");
  }
}

TEST(Mraw, SyntheticStoragesReadBackTheirCodes) {
  struct Case {
    int bit, depth;
    const char* side;
  };
  for (const Case c : {Case{8, 8, "Lower"}, Case{16, 12, "Lower"}, Case{16, 10, "Higher"},
                       Case{16, 16, "Lower"}, Case{12, 12, "Lower"}}) {
    for (const bool xml : {true, false}) {
      SCOPED_TRACE(std::to_string(c.bit) + " bits, " + c.side + (xml ? ", cihx" : ", cih"));
      Header h;
      h.bit = c.bit;
      h.depth = c.depth;
      h.side = c.side;
      TempDir tmp;
      spit(tmp / (xml ? "shot.cihx" : "shot.cih"), xml ? h.cihx() : h.cih());
      spit(tmp / "shot.mraw", frames_of(h));
      auto src = MrawSource::open(tmp / "shot.mraw");
      EXPECT_EQ(src->metadata().header_format, xml ? "cihx" : "cih");
      EXPECT_EQ(src->info().bits_used, c.depth);
      EXPECT_EQ(src->info().bits_stored, c.bit == 8 ? 8 : 16);
      expect_codes(*src, h);
      ejecta::test::expect_rows_above_decode_alone(*src);
      // An odd width: a row limit that ends inside a 12-bit pair of codes.
      Header odd = h;
      odd.width = 5;
      spit(tmp / (xml ? "shot.cihx" : "shot.cih"), xml ? odd.cihx() : odd.cih());
      spit(tmp / "shot.mraw", frames_of(odd));
      auto narrow = MrawSource::open(tmp / "shot.mraw");
      expect_codes(*narrow, odd);
      ejecta::test::expect_rows_above_decode_alone(*narrow);
      // startFrame -5, one frame in 4 at 20 000 fps: frame i at (-5 + 4 i) / 20 ms.
      EXPECT_DOUBLE_EQ(*src->info().frame_rate_hz, 5000.0);
      EXPECT_DOUBLE_EQ(*src->frame_time_ms(2), 3.0 / 20.0);
      EXPECT_EQ(*src->info().first_image_no, -5);
    }
  }
}

TEST(Mraw, AShotSourceNamingTheHeaderNeedsNoTimingKeys) {
  const std::string toml =
      "[frames]\nsource = \"beam.cihx\"\n[target]\ncrater_diameter_mm = 100\n"
      "[camera]\nmm_per_px = 0.5\nimpact_px = [512, 70]\n"
      "[[lines]]\nfrom_px = [100, 40]\nto_px = [900, 40]\n";
  const ejecta::Shot shot = ejecta::parse_shot(toml, kMrawDir / "shot.toml");
  EXPECT_EQ(shot.source, kMrawDir / "beam.cihx");
  EXPECT_FALSE(shot.interval_ms);
}

TEST(Mraw, TruncatedAndOversizedDataAreRefused) {
  Header h;
  TempDir tmp;
  spit(tmp / "a.cihx", h.cihx());
  const std::string data = frames_of(h);
  spit(tmp / "a.mraw", data.substr(0, data.size() - 1));
  expect_refused([&] { MrawSource::open(tmp / "a.cihx"); }, "truncated", "a.mraw");
  spit(tmp / "a.mraw", data + std::string(48, '\0'));  // one frame more than the header says
  expect_refused([&] { MrawSource::open(tmp / "a.cihx"); }, "describes 3 frames", "a.mraw");
  spit(tmp / "a.mraw", "");
  expect_refused([&] { MrawSource::open(tmp / "a.cihx"); }, "truncated", "a.mraw");
}

TEST(Mraw, ColourAndUnsupportedHeadersAreRefused) {
  struct Case {
    std::string what;
    Header h;
    std::string needle;
  };
  std::vector<Case> cases;
  Header colour;
  colour.type = "Color";
  cases.push_back({"colour type", colour, "colour recordings are not supported"});
  Header bayer;
  bayer.type = "Raw";
  bayer.camera = "FASTCAM Nova S12 type 1000K-C-32GB";
  cases.push_back({"Raw on a colour camera", bayer, "Bayer mosaics are not supported"});
  Header rgb;
  rgb.bit = 24;
  cases.push_back({"24-bit", rgb, "colour recordings are not supported"});
  Header ten;
  ten.bit = 10;
  cases.push_back({"10-bit", ten, "8, 12 packed or 16 bits are read"});
  Header deep;
  deep.depth = 17;
  cases.push_back({"effective depth beyond the word", deep, "outside [1, 16]"});
  Header none;
  none.frames = 0;
  cases.push_back({"no frames", none, "totalFrame is 0"});
  Header odd;
  odd.bit = 12;
  odd.depth = 12;
  odd.width = 3;
  odd.height = 3;
  cases.push_back({"odd packed frame", odd, "is not whole bytes"});
  for (const Case& c : cases) {
    for (const bool xml : {true, false}) {
      SCOPED_TRACE(c.what + (xml ? " (cihx)" : " (cih)"));
      TempDir tmp;
      const fs::path header = tmp / (xml ? "c.cihx" : "c.cih");
      spit(header, xml ? c.h.cihx() : c.h.cih());
      spit(tmp / "c.mraw", std::string(1000, '\0'));
      std::string needle = c.needle;
      if (!xml && needle == "totalFrame is 0") needle = "\"Total Frame\" is 0";
      expect_refused([&] { MrawSource::open(header); }, needle, header.filename().string());
    }
  }
}

TEST(Mraw, MissingFilesAndMalformedHeadersAreRefused) {
  TempDir tmp;
  Header h;
  spit(tmp / "lonely.mraw", frames_of(h));
  expect_refused([&] { MrawSource::open(tmp / "lonely.mraw"); }, "no header beside it",
                 "lonely.mraw");
  spit(tmp / "alone.cihx", h.cihx());
  expect_refused([&] { MrawSource::open(tmp / "alone.cihx"); }, "no frame file beside it",
                 "alone.cihx");

  std::string broken = h.cihx();
  broken.replace(broken.find("</width>"), 8, "</wide>");
  spit(tmp / "b.cihx", broken);
  spit(tmp / "b.mraw", frames_of(h));
  expect_refused([&] { MrawSource::open(tmp / "b.cihx"); }, "malformed XML", "b.cihx");

  std::string no_rate = h.cih();
  no_rate.replace(no_rate.find("Record Rate(fps)"), 6, "Rekord");
  spit(tmp / "r.cih", no_rate);
  spit(tmp / "r.mraw", frames_of(h));
  expect_refused([&] { MrawSource::open(tmp / "r.cih"); }, "\"Record Rate(fps)\" is missing",
                 "r.cih");

  std::string bad_width = h.cih();
  bad_width.replace(bad_width.find("Image Width : 6"), 15, "Image Width : 6x");
  spit(tmp / "w.cih", bad_width);
  spit(tmp / "w.mraw", frames_of(h));
  expect_refused([&] { MrawSource::open(tmp / "w.cih"); }, "is not an integer", "w.cih");
}

TEST(Mraw, InfoReportsTheRecordingAndRefusesABrokenOneWithExitTwo) {
  TempDir tmp;
  const auto info = ejecta::test::run_cli(
      "info " + ejecta::test::shell_quote((kMrawDir / "beam.cihx").string()), tmp.path);
  ASSERT_EQ(info.status, 0) << info.err;
  EXPECT_NE(info.out.find("\"format\": \"mraw\""), std::string::npos) << info.out;
  EXPECT_NE(info.out.find("\"skip_frame\": 2500"), std::string::npos) << info.out;

  Header h;
  spit(tmp / "t.cihx", h.cihx());
  spit(tmp / "t.mraw", frames_of(h).substr(0, 10));
  const auto bad = ejecta::test::run_cli(
      "info " + ejecta::test::shell_quote((tmp / "t.cihx").string()), tmp.path);
  EXPECT_EQ(bad.status, 2);
  EXPECT_NE(bad.err.find("t.mraw: truncated"), std::string::npos) << bad.err;
  EXPECT_EQ(std::count(bad.err.begin(), bad.err.end(), '\n'), 1) << bad.err;
  EXPECT_TRUE(bad.out.empty()) << bad.out;
}
