// Lines in physical terms ([[lines]] height_mm with span_mm or samples): end points through the
// camera model, the same line on the curtain when the camera is zoomed or moved, and the keys
// that do not go together refused with one line naming the key.
#include <gtest/gtest.h>

#include <string>

#include "ejecta/core/error.hpp"
#include "ejecta/io/io.hpp"
#include "ejecta/stages/geometry.hpp"

using namespace ejecta;

namespace {

std::string shot_toml(const std::string& camera, const std::string& line) {
  return "[frames]\nsource = \"f\"\ninterval_ms = 2.0\nfirst_ms = 30.0\n"
         "[target]\ncrater_diameter_mm = 200.0\n[camera]\n" +
         camera + "\n[[lines]]\n" + line + "\n";
}

const std::string kOrtho = "mm_per_px = 1.27\nimpact_px = [175.5, 118.0]";
const std::string kPerspective =
    "projection = \"perspective\"\nfocal_px = 630.0\nposition_mm = [0.0, -800.0, 40.0]\n"
    "principal_px = [175.5, 89.5]";

LineSpec line_of(const std::string& camera, const std::string& line) {
  const Shot shot = parse_shot(shot_toml(camera, line), "l/shot.toml");
  EXPECT_EQ(shot.lines.size(), 1u);
  return shot.lines.at(0);
}

void expect_refused(const std::string& camera, const std::string& line,
                    std::initializer_list<const char*> words) {
  try {
    parse_shot(shot_toml(camera, line), "l/shot.toml");
    ADD_FAILURE() << "accepted: " << line;
  } catch (const InputError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("l/shot.toml"), std::string::npos) << m;
    for (const char* w : words) EXPECT_NE(m.find(w), std::string::npos) << m;
    EXPECT_EQ(m.find('\n'), std::string::npos) << m;
  }
}

}  // namespace

// scenes/synthetic/default.toml's line h80 is row 55 from x = 112 to 239: 63 px above the
// impact row at 1.27 mm/px is 80.01 mm, and 128 samples one pixel apart span 127 px.
TEST(LinePlacement, OrthographicHeightAndSamplesGiveThePixelLine) {
  const LineSpec l = line_of(kOrtho, "height_mm = 80.01\nsamples = 128");
  EXPECT_NEAR(l.from_px.x, 112.0, 1e-9);
  EXPECT_NEAR(l.to_px.x, 239.0, 1e-9);
  EXPECT_NEAR(l.from_px.y, 55.0, 1e-9);
  EXPECT_NEAR(l.to_px.y, 55.0, 1e-9);
  EXPECT_EQ(l.samples, 128);
}

TEST(LinePlacement, SpanIsMillimetresOnTheAxisPlaneAndFollowsAZoom) {
  const LineSpec l = line_of(kOrtho, "height_mm = 80.0\nspan_mm = 127.0");
  EXPECT_NEAR(l.to_px.x - l.from_px.x, 100.0, 1e-9);
  EXPECT_NEAR(0.5 * (l.from_px.x + l.to_px.x), 175.5, 1e-9);
  // The camera zoomed in twice and moved: the same toml puts the line on the same curtain.
  const LineSpec z =
      line_of("mm_per_px = 0.635\nimpact_px = [300.0, 400.0]", "height_mm = 80.0\nspan_mm = 127.0");
  EXPECT_NEAR(z.to_px.x - z.from_px.x, 200.0, 1e-9);
  EXPECT_NEAR(z.from_px.y, 400.0 - 80.0 / 0.635, 1e-9);
  EXPECT_NEAR(0.5 * (z.from_px.x + z.to_px.x), 300.0, 1e-9);
}

TEST(LinePlacement, PerspectiveEndsAreTheImagesOfTheLinesEnds) {
  Camera c;
  c.projection = Projection::Perspective;
  c.focal_px = 630.0;
  c.position_mm = Vec3(0.0, -800.0, 40.0);
  c.principal_px = {175.5, 89.5};
  const LineSpec l = line_of(kPerspective, "height_mm = 51.0\nspan_mm = 160.0");
  const cv::Point2d from = *project_to_image(c, Vec3(-80.0, 0.0, 51.0));
  const cv::Point2d to = *project_to_image(c, Vec3(80.0, 0.0, 51.0));
  EXPECT_NEAR(l.from_px.x, from.x, 1e-9);
  EXPECT_NEAR(l.from_px.y, from.y, 1e-9);
  EXPECT_NEAR(l.to_px.x, to.x, 1e-9);
  // On the axis plane 800 mm away: 630 / 800 px per mm, row 89.5 - 630 * 11 / 800.
  EXPECT_NEAR(l.to_px.x - l.from_px.x, 160.0 * 630.0 / 800.0, 1e-9);
  EXPECT_NEAR(l.from_px.y, 89.5 - 630.0 * 11.0 / 800.0, 1e-9);
  // Without span_mm: samples - 1 pixels there.
  const LineSpec n = line_of(kPerspective, "height_mm = 51.0\nsamples = 100");
  EXPECT_NEAR(n.to_px.x - n.from_px.x, 99.0, 1e-9);
}

TEST(LinePlacement, KeysThatDoNotGoTogetherAreRefused) {
  expect_refused(kOrtho, "height_mm = 80.0\nfrom_px = [1.0, 1.0]", {"from_px", "height_mm"});
  expect_refused(kOrtho, "from_px = [1.0, 1.0]\nto_px = [9.0, 1.0]\nspan_mm = 10.0",
                 {"span_mm", "needs height_mm"});
  expect_refused(kOrtho, "height_mm = -5.0", {"height_mm"});
  expect_refused(kOrtho, "height_mm = 80.0\nspan_mm = 0.0", {"span_mm"});
}
