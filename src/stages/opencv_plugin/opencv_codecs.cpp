// libejecta_opencv.so: the entry points of src/stages/opencv_module.hpp on OpenCV's videoio and
// imgcodecs.
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include <vector>

#include "../opencv_module.hpp"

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

extern "C" __attribute__((visibility("default"))) bool ejecta_read_image_page(
    const std::string& path, int page, cv::Mat& out, std::string& error) {
  try {
    if (page == 0) {
      out = cv::imread(path, cv::IMREAD_UNCHANGED);
    } else {
      std::vector<cv::Mat> pages;
      cv::imreadmulti(path, pages, page, 1, cv::IMREAD_UNCHANGED);
      out = pages.size() == 1 ? pages[0] : cv::Mat();
    }
  } catch (const cv::Exception& e) {
    error = e.err;
    return false;
  }
  return true;
}
