// Frames held in memory as a FrameSource: rendered curtains, DEM renderings, tests.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include "ejecta/stages/frames.hpp"

namespace ejecta {

class MemoryFrames : public FrameSource {
 public:
  explicit MemoryFrames(std::vector<cv::Mat> frames, std::string name = "memory")
      : frames_(std::move(frames)), name_(std::move(name)) {
    info_.frames = frames_.size();
    if (!frames_.empty()) {
      info_.width = frames_[0].cols;
      info_.height = frames_[0].rows;
      info_.channels = frames_[0].channels();
      info_.bits_stored = frames_[0].depth() == CV_8U ? 8 : frames_[0].depth() == CV_16U ? 16 : 32;
      info_.bits_used = info_.bits_stored;
    }
    info_.format = "memory";
  }
  const FrameInfo& info() const override { return info_; }
  cv::Mat read(std::size_t i) override { return frames_.at(i); }
  std::string frame_name(std::size_t i) const override { return name_ + " frame " + std::to_string(i); }

 private:
  std::vector<cv::Mat> frames_;
  std::string name_;
  FrameInfo info_;
};

}  // namespace ejecta
