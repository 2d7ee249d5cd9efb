// Frames a Python caller holds, as a FrameSource (frames.hpp) the analysis streams from.
//
// A numpy array (T, H, W) or (T, H, W, C) of uint8, uint16 or float32 is read in place: read(i)
// is a cv::Mat header on frame i's own memory, no copy (a frame that is not C-contiguous in its
// rows is copied once, when read). Any other sequence of 2-D arrays (a list, a PIMS reader) is
// asked for one frame at a time under the GIL, and that frame is copied once into the cv::Mat the
// analysis reads (float64 and other depths numpy can cast losslessly to float32 are cast then).
// Frames must be equally sized; every error is an InputError naming the frame ("frames[3]: ...").
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include "ejecta/stages/frames.hpp"

namespace ejecta::python {

namespace py = pybind11;

class ArrayFrames : public FrameSource {
 public:
  // Call with the GIL held. `times_ms`, when given, holds one time per frame.
  ArrayFrames(py::object frames, std::optional<std::vector<double>> times_ms);
  // Releases the Python objects under the GIL (safe to destroy without it).
  ~ArrayFrames() override;

  const FrameInfo& info() const override { return info_; }
  cv::Mat read(std::size_t i) override;
  std::string frame_name(std::size_t i) const override {
    return "frames[" + std::to_string(i) + "]";
  }
  std::optional<double> frame_time_ms(std::size_t i) const override;

 private:
  cv::Mat wrap(const py::array& frame, std::size_t i) const;

  py::object frames_;
  std::optional<py::array> stack_;  // a numpy stack read in place
  // The stack's cv depth and channels, found under the GIL: read() touches no Python object's
  // reference count without it.
  int stack_depth_ = 0, stack_channels_ = 1;
  std::optional<std::vector<double>> times_ms_;
  FrameInfo info_;
  int type_ = 0;             // frame 0's cv type
  bool have_first_ = false;  // frame 0 read: later frames are checked against it
};

}  // namespace ejecta::python
