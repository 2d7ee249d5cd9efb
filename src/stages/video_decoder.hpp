// The video reader behind a small interface (internal to the stages layer). OpenCV's videoio
// pulls in FFmpeg and GStreamer, over a hundred shared libraries that every command would load at
// start-up; the decoder is therefore its own module, libejecta_video.so
// (src/stages/video_plugin/), loaded when the first video is opened.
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

// The module's one entry point (C linkage, looked up by name).
using MakeVideoDecoder = VideoDecoder* (*)();
inline constexpr const char* kMakeVideoDecoderSymbol = "ejecta_make_video_decoder";

// A decoder from the module: the first call loads libejecta_video.so from the folder of the
// binary that holds this code (the executable, or the Python extension), else from the build
// folder it was compiled in. Throws InputError naming `video` and the places looked in when the
// module is not found.
std::unique_ptr<VideoDecoder> make_video_decoder(const std::string& video);

}  // namespace ejecta
