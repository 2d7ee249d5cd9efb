// OpenCV's video and image readers behind a small interface (internal to the stages layer).
// OpenCV's videoio and imgcodecs pull in FFmpeg, GStreamer and GDAL, well over a hundred shared
// libraries that every command would load at start-up. They live in a module of their own,
// libejecta_opencv.so (src/stages/opencv_plugin/), loaded the first time a video, or an image in
// a format other than PNG and the TIFF layouts frames.cpp decodes itself, is opened.
#pragma once

#include <memory>
#include <string>

#include <opencv2/core.hpp>

namespace ejecta {

class VideoDecoder {
 public:
  virtual ~VideoDecoder() = default;
  // (Re)opens the file at its first frame; false when it cannot be opened as a video.
  virtual bool open(const std::string& path) = 0;
  // Decodes the next frame without converting it; false at the end.
  virtual bool grab() = 0;
  // Decodes and converts the next frame (8-bit BGR); false at the end.
  virtual bool read(cv::Mat& frame) = 0;
  // The container's frame rate, 0 when it gives none.
  virtual double frame_rate() const = 0;
};

// The module's entry points (C linkage, looked up by name).
using MakeVideoDecoder = VideoDecoder* (*)();
inline constexpr const char* kMakeVideoDecoderSymbol = "ejecta_make_video_decoder";
// Page `page` of the image file `path` as stored (OpenCV's IMREAD_UNCHANGED); page 0 of a
// single-image file is the image. An empty `out` when OpenCV cannot read it; false with `error`
// set when OpenCV raised an error.
using ReadImagePage = bool (*)(const std::string& path, int page, cv::Mat& out, std::string& error);
inline constexpr const char* kReadImagePageSymbol = "ejecta_read_image_page";

// A video decoder from the module. The first use of the module loads it from the folder of the
// binary that holds this code (the executable, or the Python extension), else from the build
// folder it was compiled in. Throws InputError naming `video` and the places looked in when the
// module is not found.
std::unique_ptr<VideoDecoder> make_video_decoder(const std::string& video);

// Page `page` of `file` read by OpenCV; empty when OpenCV cannot read it. Throws InputError
// naming `file` when the module is not found or OpenCV raised an error.
cv::Mat read_image_page_with_opencv(const std::string& file, int page = 0);

}  // namespace ejecta
