#include "array_frames.hpp"

#include "ejecta/core/error.hpp"

namespace ejecta::python {

namespace {

// The cv depth of a numpy dtype the frames may have; -1 for others.
int depth_of(const py::dtype& dtype) {
  if (dtype.is(py::dtype::of<std::uint8_t>())) return CV_8U;
  if (dtype.is(py::dtype::of<std::uint16_t>())) return CV_16U;
  if (dtype.is(py::dtype::of<float>())) return CV_32F;
  if (dtype.kind() == 'u' && dtype.itemsize() == 1) return CV_8U;
  if (dtype.kind() == 'u' && dtype.itemsize() == 2) return CV_16U;
  if (dtype.kind() == 'f' && dtype.itemsize() == 4) return CV_32F;
  return -1;
}

std::string dtype_text(const py::dtype& dtype) {
  return py::str(static_cast<const py::handle&>(dtype)).cast<std::string>();
}

}  // namespace

ArrayFrames::ArrayFrames(py::object frames, std::optional<std::vector<double>> times_ms)
    : frames_(std::move(frames)), times_ms_(std::move(times_ms)) {
  info_.format = "memory";
  const py::module_ np = py::module_::import("numpy");
  if (py::isinstance<py::array>(frames_)) {
    py::array a = py::reinterpret_borrow<py::array>(frames_);
    if (a.ndim() != 3 && a.ndim() != 4)
      throw InputError("frames: expected an array of shape (T, H, W) or (T, H, W, C), got " +
                       std::to_string(a.ndim()) + " dimensions");
    if (depth_of(a.dtype()) < 0) {
      // float64 and the like: cast once, the whole stack (the caller's array stays as it is).
      if (a.dtype().kind() == 'f' || a.dtype().kind() == 'i' || a.dtype().kind() == 'u')
        a = np.attr("ascontiguousarray")(a, "float32");
      else
        throw InputError("frames: " + dtype_text(a.dtype()) +
                         " samples are not supported (uint8, uint16 or float)");
    }
    stack_depth_ = depth_of(a.dtype());
    stack_channels_ = a.ndim() == 4 ? static_cast<int>(a.shape(3)) : 1;
    if (stack_channels_ != 1 && stack_channels_ != 3 && stack_channels_ != 4)
      throw InputError("frames: " + std::to_string(stack_channels_) +
                       " channels are not supported (1, 3 or 4)");
    stack_ = a;
    info_.frames = static_cast<std::size_t>(a.shape(0));
  } else {
    if (!py::hasattr(frames_, "__len__") || !py::hasattr(frames_, "__getitem__"))
      throw InputError("frames: expected a numpy array or a sequence of 2-D arrays, got a Python " +
                       py::str(py::type::handle_of(frames_).attr("__name__")).cast<std::string>());
    info_.frames = py::len(frames_);
  }
  if (times_ms_ && times_ms_->size() != info_.frames)
    throw InputError("times_ms: " + std::to_string(times_ms_->size()) + " times for " +
                     std::to_string(info_.frames) + " frames");
  if (info_.frames == 0) throw InputError("frames: no frames");
  const cv::Mat first = read(0);
  info_.width = first.cols;
  info_.height = first.rows;
  info_.channels = first.channels();
  info_.bits_stored = first.depth() == CV_8U ? 8 : first.depth() == CV_16U ? 16 : 32;
  info_.bits_used = info_.bits_stored;
  type_ = first.type();
  have_first_ = true;
}

ArrayFrames::~ArrayFrames() {
  py::gil_scoped_acquire gil;
  stack_.reset();
  frames_ = py::object();
}

std::optional<double> ArrayFrames::frame_time_ms(std::size_t i) const {
  if (!times_ms_ || i >= times_ms_->size()) return std::nullopt;
  return (*times_ms_)[i];
}

cv::Mat ArrayFrames::wrap(const py::array& frame, std::size_t i) const {
  const int depth = depth_of(frame.dtype());
  const int channels = frame.ndim() == 3 ? static_cast<int>(frame.shape(2)) : 1;
  if (frame.ndim() != 2 && frame.ndim() != 3)
    throw InputError(frame_name(i) + ": expected a 2-D frame (H, W) or (H, W, C), got " +
                     std::to_string(frame.ndim()) + " dimensions");
  if (channels != 1 && channels != 3 && channels != 4)
    throw InputError(frame_name(i) + ": " + std::to_string(channels) +
                     " channels are not supported (1, 3 or 4)");
  const int rows = static_cast<int>(frame.shape(0)), cols = static_cast<int>(frame.shape(1));
  const py::ssize_t item = frame.itemsize();
  // A row must be contiguous (pixels, then channels) for a cv::Mat header; rows may be strided.
  const bool rows_contiguous =
      frame.strides(1) == item * channels && (channels == 1 || frame.strides(2) == item);
  if (!rows_contiguous || frame.strides(0) <= 0) return cv::Mat();
  return cv::Mat(rows, cols, CV_MAKETYPE(depth, channels), const_cast<void*>(frame.data()),
                 static_cast<std::size_t>(frame.strides(0)));
}

cv::Mat ArrayFrames::read(std::size_t i) {
  if (i >= info_.frames) throw InputError(frame_name(i) + ": no such frame");
  cv::Mat mat;
  if (stack_) {
    const py::ssize_t index = static_cast<py::ssize_t>(i);
    // The stack's memory is read in place; no Python call is needed (nor the GIL).
    const py::array& a = *stack_;
    const int channels = stack_channels_, depth = stack_depth_;
    const py::ssize_t item = a.itemsize();
    const bool rows_contiguous =
        a.strides(2) == item * channels && (channels == 1 || a.strides(3) == item);
    const char* base = static_cast<const char*>(a.data()) + index * a.strides(0);
    if (rows_contiguous && a.strides(1) > 0) {
      mat = cv::Mat(static_cast<int>(a.shape(1)), static_cast<int>(a.shape(2)),
                    CV_MAKETYPE(depth, channels), const_cast<char*>(base),
                    static_cast<std::size_t>(a.strides(1)));
    } else {
      // Not contiguous in its rows (a transposed view): this frame is copied, once.
      py::gil_scoped_acquire gil;
      const py::array frame =
          py::module_::import("numpy").attr("ascontiguousarray")(a[py::int_(index)]);
      mat = wrap(frame, i).clone();
    }
  } else {
    py::gil_scoped_acquire gil;
    py::object item;
    try {
      item = frames_[py::int_(i)];
    } catch (py::error_already_set& e) {
      throw InputError(frame_name(i) + ": cannot be read (" + std::string(e.what()) + ")");
    }
    py::array frame = py::module_::import("numpy").attr("asarray")(item);
    if (depth_of(frame.dtype()) < 0) {
      const char kind = frame.dtype().kind();
      if (kind != 'f' && kind != 'i' && kind != 'u')
        throw InputError(frame_name(i) + ": " + dtype_text(frame.dtype()) +
                         " samples are not supported (uint8, uint16 or float)");
      frame = py::module_::import("numpy").attr("asarray")(frame, "float32");
    }
    cv::Mat view = wrap(frame, i);
    if (view.empty()) {
      frame = py::module_::import("numpy").attr("ascontiguousarray")(frame);
      view = wrap(frame, i);
    }
    mat = view.clone();  // the one copy: the Python frame may go once the GIL is released
  }
  if (have_first_) {
    if (mat.cols != info_.width || mat.rows != info_.height || mat.type() != type_) {
      throw InputError(frame_name(i) + ": " + std::to_string(mat.cols) + "x" +
                       std::to_string(mat.rows) + " differs from frame 0's " +
                       std::to_string(info_.width) + "x" + std::to_string(info_.height) +
                       " (or its sample type)");
    }
  }
  return mat;
}

}  // namespace ejecta::python
