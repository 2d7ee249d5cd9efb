// The plotting layer: PNG and SVG figures are written, decode to the requested size, are not
// blank, carry their legend text, and a failed write leaves no file.
#include "ejecta/report/plot.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <regex>
#include <sstream>
#include <utility>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "ejecta/core/error.hpp"
#include "test_support.hpp"

namespace fs = std::filesystem;
using namespace ejecta;
using ejecta::test::slurp;
using ejecta::test::TempDir;

namespace {

// A Gaussian spectrum with a fit and two shaded bands, like the spectrum figure.
Figure sample_figure() {
  Figure f;
  f.title = "Spectrum";
  f.x_label = "k (mm#u-1#d)";
  f.y_label = "P(k)";
  Series data{"data", {}, {}, {}, false, true};
  Series fit{"Gaussian fit, lambda_c = 9.80 mm", {}, {}, {}, true, false};
  for (int n = 0; n <= 64; ++n) {
    const double k = n / 160.0;
    data.x.push_back(k);
    data.y.push_back(std::exp(-96.0 * k * k) + 0.02 * std::sin(7.0 * n));
    fit.x.push_back(k);
    fit.y.push_back(std::exp(-96.0 * k * k));
  }
  data.y[5] = std::numeric_limits<double>::quiet_NaN();  // must be skipped, not drawn
  f.series = {data, fit};
  f.bands = {{0.0, 9.5 / 160.0, "excluded (n < 10)"}, {48.5 / 160.0, 64.0 / 160.0, "noise band"}};
  f.width_px = 640;
  f.height_px = 480;
  return f;
}

// "&#x6c;&#x61;" -> "la" (ASCII references only; others are left as they are).
std::string decode_char_refs(const std::string& s) {
  std::string out;
  for (std::size_t i = 0; i < s.size();) {
    if (s.compare(i, 3, "&#x") == 0) {
      const std::size_t end = s.find(';', i);
      if (end != std::string::npos && end - i <= 8) {
        const unsigned long c = std::stoul(s.substr(i + 3, end - i - 3), nullptr, 16);
        if (c < 128) {
          out += static_cast<char>(c);
          i = end + 1;
          continue;
        }
      }
    }
    out += s[i++];
  }
  return out;
}

// The value of attribute `name` of the document's root <svg> element ("" when absent).
std::string svg_root_attribute(const std::string& svg, const std::string& name) {
  const std::size_t open = svg.find("<svg");
  if (open == std::string::npos) return "";
  const std::string root = svg.substr(open, svg.find('>', open) - open);
  std::smatch m;
  if (!std::regex_search(root, m, std::regex("\\s" + name + "=\"([^\"]*)\""))) return "";
  return m[1].str();
}

}  // namespace

TEST(Plot, PngHasRequestedSizeAndIsNotBlank) {
  const TempDir tmp;
  const fs::path png = tmp / "spectrum.png";
  write_figure(sample_figure(), png);
  const cv::Mat img = cv::imread(png.string(), cv::IMREAD_COLOR);
  ASSERT_FALSE(img.empty());
  EXPECT_EQ(img.cols, 640);
  EXPECT_EQ(img.rows, 480);
  cv::Scalar mean, sd;
  cv::meanStdDev(img, mean, sd);
  EXPECT_GT(sd[0], 1.0);
  // The background is white: most pixels are, not all.
  cv::Mat grey;
  cv::extractChannel(img, grey, 0);
  const double white = cv::countNonZero(grey == 255) / static_cast<double>(grey.total());
  EXPECT_GT(white, 0.5);
  EXPECT_LT(white, 0.995);
}

TEST(Plot, SvgCarriesLegendAndAxisText) {
  const TempDir tmp;
  const fs::path svg = tmp / "spectrum.svg";
  write_figure(sample_figure(), svg);
  const std::string raw = slurp(svg);
  EXPECT_NE(raw.find("<svg"), std::string::npos);
  // PLplot's svg driver writes every character of a <text> as a character reference.
  const std::string text = decode_char_refs(raw);
  EXPECT_NE(text.find("lambda_c = 9.80 mm"), std::string::npos);
  EXPECT_NE(text.find("noise band"), std::string::npos);
  EXPECT_NE(text.find("k (mm"), std::string::npos);
  // The NaN point was skipped: no coordinate reads "nan".
  EXPECT_FALSE(std::regex_search(raw, std::regex("[\"\\s,]-?nan")));
}

TEST(Plot, SvgDecodesWithTheRequestedViewport) {
  // PLplot's svg driver states the page in its root element: width and height in points, the
  // viewBox in user units, one per requested pixel; every drawn point lies inside that box.
  for (const auto& [w, h] : {std::pair{640, 480}, std::pair{1000, 300}}) {
    Figure f = sample_figure();
    f.width_px = w;
    f.height_px = h;
    const std::string bytes = render_figure(f, PlotFormat::Svg);
    const std::string size = std::to_string(w) + " x " + std::to_string(h);
    EXPECT_EQ(svg_root_attribute(bytes, "width"), std::to_string(w) + "pt") << size;
    EXPECT_EQ(svg_root_attribute(bytes, "height"), std::to_string(h) + "pt") << size;
    EXPECT_EQ(svg_root_attribute(bytes, "viewBox"),
              "0 0 " + std::to_string(w) + " " + std::to_string(h))
        << size;
    const std::regex points("points=\"([^\"]*)\"");
    const std::regex pair("(-?[0-9.e+-]+),(-?[0-9.e+-]+)");
    int drawn = 0, outside = 0;
    for (auto p = std::sregex_iterator(bytes.begin(), bytes.end(), points);
         p != std::sregex_iterator(); ++p) {
      const std::string list = (*p)[1].str();
      for (auto q = std::sregex_iterator(list.begin(), list.end(), pair);
           q != std::sregex_iterator(); ++q) {
        const double x = std::stod((*q)[1].str()), y = std::stod((*q)[2].str());
        ++drawn;
        outside += !(x >= 0.0 && x <= w && y >= 0.0 && y <= h);
      }
    }
    EXPECT_GT(drawn, 100) << size;  // axes, ticks, both series and the bands
    EXPECT_EQ(outside, 0) << size;
  }
}

TEST(Plot, FailedWriteLeavesNoFile) {
  const TempDir tmp;
  const fs::path missing = tmp / "no-such-dir" / "sub" / "figure.png";
  EXPECT_THROW(write_figure(sample_figure(), missing), InputError);
  EXPECT_FALSE(fs::exists(missing));
  const fs::path bad_ext = tmp / "figure.gif";
  EXPECT_THROW(write_figure(sample_figure(), bad_ext), InputError);
  EXPECT_FALSE(fs::exists(bad_ext));
}

TEST(Plot, EmptyFigureStillRenders) {
  Figure f;
  f.x_label = "x";
  f.y_label = "y";
  const std::string png = render_figure(f, PlotFormat::Png);
  const cv::Mat img = cv::imdecode(std::vector<uchar>(png.begin(), png.end()), cv::IMREAD_COLOR);
  ASSERT_FALSE(img.empty());
  EXPECT_EQ(img.cols, 800);
}
