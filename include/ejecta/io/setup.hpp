// `ejecta setup`: a shot's geometry found in its frames, written as a shot.toml for `analyse`.
//
// From the frames alone (with the scale on the plane through the curtain's axis, and for a
// perspective camera its focal length):
// in each frame examined, every row's silhouette (geometry.hpp measure_silhouette), the longest
// run of rows where the curtain stands out, its two edges fitted as straight lines (a cone's
// outline), the lower end of the silhouette (the target surface's row), the axis on it (the
// impact point), the opening half-angle and the base radius. The shot's values are medians over
// the frames with a curtain; the first of those is the first frame with ejecta. With a scale
// (mm/px, or a known length in the image) and the frame times (the source's metadata, or given),
// lines are placed at heights above the surface and checked against the image and the limb.
//
// Frames are refused one by one with a reason (too dark, saturated, no silhouette, no cone); when
// no frame is left, or the surface is not in view, the result's status says which frames and
// why. The shot.toml text is read back through parse_shot before it is returned, so a result with
// status "ok" is always one `analyse` accepts. The steps, the perspective camera's derivation and
// the choice of the default heights: docs/setup.md.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "ejecta/stages/geometry.hpp"

namespace ejecta {

struct SetupOptions {
  // Scale: mm_per_px, or a known length between two image points. One of them is required.
  std::optional<double> mm_per_px;
  struct KnownLength {
    cv::Point2d from_px, to_px;
    double mm = 0.0;
  };
  std::optional<KnownLength> known_length;
  // A perspective camera (pinhole, looking horizontally) when focal_px is given. The scale then
  // holds on the vertical plane through the curtain's axis, which puts the camera
  // focal_px * mm_per_px from the axis; the impact point's pixel places it sideways and in height.
  // Without focal_px the camera is orthographic.
  std::optional<double> focal_px;
  std::optional<cv::Point2d> principal_px;  // default: the image centre
  // Frame times: interval between frames and frame 0's time after impact (ms). Default: the
  // source's own (a camera file's rate and trigger, a folder's times.csv); required otherwise.
  std::optional<double> interval_ms;
  std::optional<double> first_ms;
  // Final crater diameter. Default: twice the largest base radius seen (marked as an estimate).
  std::optional<double> crater_diameter_mm;
  // Heights of the lines above the surface (mm). Empty: the lowest height at which the curtain
  // spans a `samples`-pixel line within |x| / R <= max_edge_fraction in default_quantile of the
  // frames with a curtain.
  std::vector<double> heights_mm;
  int samples = 128;               // samples per line, one per pixel (the paper's 128)
  double max_edge_fraction = 0.6;  // |x| / R at the line's ends for the default height
  double default_quantile = 1.0;   // share of the frames in which the default height fits
  // Frame quality: a frame whose brightness range (99.5th minus 10th percentile) is below
  // min_contrast of full scale is too dark; one with more than max_saturated of its pixels at
  // full scale is saturated. Full scale = 2^bits_used - 1.
  double min_contrast = 0.02;
  double max_saturated = 0.02;
  // A row belongs to the curtain when its silhouette's level exceeds the row's background by at
  // least row_contrast of the frame's brightness range and it is at least min_half_width_px wide.
  double row_contrast = 0.3;
  double min_half_width_px = 2.0;
  int min_rows = 8;  // rows a silhouette needs
  // A silhouette whose edges open outside this range of half-angles (as the image shows them)
  // is not taken for an ejecta curtain (the paper's open at about 45 degrees).
  double min_half_angle_deg = 20.0;
  double max_half_angle_deg = 70.0;
  std::size_t max_frames = 200;  // frames examined, evenly spaced over the source
  // Where the shot.toml is to be written: the source is written relative to its folder, and the
  // shot's name defaults to that folder's name.
  std::filesystem::path shot_toml = "shot.toml";
  std::string overlay_name;  // named in the shot.toml's comments when not empty
  // Also the check page (SetupResult::check_page_html): up to page_frames of the examined
  // frames, evenly spaced, embedded as PNGs with the geometry over them; the impact point and
  // the lines draggable, the shot.toml following them (its script: src/io/setup_page.js).
  bool check_page = false;
  std::size_t page_frames = 24;
};

// One examined frame.
struct SetupFrame {
  std::size_t index = 0;
  bool curtain = false;
  std::string problem;  // why not, when !curtain ("too dark: ...", "saturated: ...", ...)
  int top_row = 0, bottom_row = 0;  // the silhouette's rows
  int fit_top = 0, fit_bottom = 0;  // the rows its edges are fitted over
  // The fitted edges: x = left0 + left1 * y, x = right0 + right1 * y.
  double left0 = 0.0, left1 = 0.0, right0 = 0.0, right1 = 0.0;
  double surface_row = 0.0;  // the silhouette's lower end (sub-pixel)
  double axis_px = 0.0;      // the axis' column on the surface row
  double half_angle_deg = 0.0;
  double base_radius_px = 0.0;  // half the edges' distance on the surface row
  double base_radius_mm = 0.0;  // the cone's radius at the surface, through the camera model
};

struct SetupLine {
  std::string name;
  double height_mm = 0.0;
  cv::Point2d from_px, to_px;
  int samples = 128;
  double edge_fraction_first = 0.0;  // |x| / R at its ends in the first frame with a curtain
  double edge_fraction_last = 0.0;   // ... and in the last
  std::size_t frames_inside = 0;     // frames whose silhouette holds the whole line
};

struct SetupResult {
  // "ok", or why no shot.toml was made: "no_scale", "no_times", "no_curtain" (no frame has one:
  // `message` lists the frames and reasons), "no_surface" (the curtain runs off the image's
  // bottom), "no_line" (no height fits, or a given one is outside the image or the curtain).
  std::string status = "ok";
  std::string message;  // one line: what was wrong, naming the frames
  int width = 0, height = 0;
  double mm_per_px = 0.0;
  Camera camera;  // as written to the shot.toml
  double surface_row_px = 0.0;
  cv::Point2d impact_px;
  double half_angle_deg = 0.0;
  std::size_t first_frame = 0, last_frame = 0;  // frames with a curtain, first and last
  std::vector<SetupFrame> frames;               // the frames examined, in order
  std::vector<SetupLine> lines;
  std::optional<double> interval_ms, first_ms;  // as written (nullopt: the source's metadata)
  double crater_diameter_mm = 0.0;
  bool crater_estimated = false;
  std::string shot_toml;                  // the text, read back through parse_shot
  std::vector<std::uint8_t> overlay_png;  // a frame with what was found drawn over it
  std::string check_page_html;            // with SetupOptions::check_page: one self-contained page
};

// Opens `source` (any frame source open_frames() takes) and finds the shot's geometry. Throws
// InputError for a source that cannot be read; everything the frames themselves get wrong is the
// result's status.
SetupResult setup_shot(const std::filesystem::path& source, const SetupOptions& options = {});

}  // namespace ejecta
