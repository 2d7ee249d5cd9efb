// libejecta_video.so: the VideoDecoder of src/stages/video_decoder.hpp on OpenCV's videoio.
#include <opencv2/videoio.hpp>

#include "../video_decoder.hpp"

namespace {

class OpenCvVideoDecoder final : public ejecta::VideoDecoder {
 public:
  bool open(const std::string& path) override {
    capture_.release();
    return capture_.open(path, cv::CAP_ANY) && capture_.isOpened();
  }
  bool grab() override { return capture_.grab(); }
  bool read(cv::Mat& frame) override { return capture_.read(frame) && !frame.empty(); }
  double frame_rate() const override { return capture_.get(cv::CAP_PROP_FPS); }

 private:
  cv::VideoCapture capture_;
};

}  // namespace

extern "C" __attribute__((visibility("default"))) ejecta::VideoDecoder*
ejecta_make_video_decoder() {
  return new OpenCvVideoDecoder();
}
