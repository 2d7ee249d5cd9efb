#include "ejecta/stages/source_info.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <type_traits>

#include "ejecta/core/json_values.hpp"
#include "ejecta/stages/cine.hpp"
#include "ejecta/stages/mraw.hpp"

namespace ejecta {
namespace {

using Json = nlohmann::ordered_json;

template <typename T>
Json or_null(const std::optional<T>& v) {
  if (!v) return nullptr;
  if constexpr (std::is_floating_point_v<T>) {
    if (!std::isfinite(*v)) return nullptr;
  }
  return *v;
}

bool integer_depth(int depth) {
  return depth == CV_8U || depth == CV_16U || depth == CV_8S || depth == CV_16S || depth == CV_32S;
}

// One sample as JSON: an integer for integer images, a number (or null) for float ones.
Json sample_json(double v, bool integer) {
  if (integer) return static_cast<long long>(v);
  return finite_or_null<Json>(v);
}

Json pixel_json(const cv::Mat& m64, int x, int y, bool integer) {
  if (x < 0 || y < 0 || x >= m64.cols || y >= m64.rows) return nullptr;
  const double* p = m64.ptr<double>(y) + std::size_t(x) * m64.channels();
  if (m64.channels() == 1) return sample_json(p[0], integer);
  Json a = Json::array();
  for (int c = 0; c < m64.channels(); ++c) a.push_back(sample_json(p[c], integer));
  return a;
}

Json cine_json(const CineSource& cine) {
  const auto& m = cine.metadata();
  Json j;
  j["camera_model"] = m.camera_model.empty() ? Json(nullptr) : Json(m.camera_model);
  j["camera_version"] = m.camera_version;
  j["software_version"] = m.software_version;
  j["storage"] = m.packed10 ? "packed10" : (m.bit_count == 8 ? "8bit" : "16bit");
  j["recording_rate_hz"] = or_null(m.recording_rate_hz);
  j["decimation"] = finite_or_null<Json>(m.decimation);
  j["timestamp_rate_hz"] = or_null(m.timestamp_rate_hz);
  j["black_level"] = or_null(m.black_level);
  j["white_level"] = or_null(m.white_level);
  j["flip_v_recorded"] = m.flip_v;  // not applied (see cine.hpp)
  j["setup_length"] = m.setup_length;
  return j;
}

Json mraw_json(const MrawSource& mraw) {
  const auto& m = mraw.metadata();
  Json j;
  j["header"] = m.header_path.string();
  j["header_format"] = m.header_format;
  j["camera_model"] = m.camera_model.empty() ? Json(nullptr) : Json(m.camera_model);
  j["colour_type"] = m.colour_type.empty() ? Json(nullptr) : Json(m.colour_type);
  j["storage"] = m.colour_bit == 8 ? "8bit" : (m.colour_bit == 12 ? "packed12" : "16bit");
  j["effective_bits"] = m.effective_bits;
  j["effective_side"] = m.effective_high ? "higher" : "lower";
  j["recording_rate_hz"] = finite_or_null<Json>(m.record_rate_hz);
  j["skip_frame"] = m.skip_frame;
  j["start_frame"] = m.start_frame;
  j["recorded_frames"] = or_null(m.recorded_frames);
  j["shutter_speed_per_s"] = or_null(m.shutter_speed_per_s);
  return j;
}

}  // namespace

nlohmann::ordered_json frame_statistics_json(const cv::Mat& frame, std::size_t index,
                                             std::optional<double> time_ms) {
  const bool integer = integer_depth(frame.depth());
  cv::Mat m64;
  frame.convertTo(m64, CV_64F);  // exact for 8/16/32-bit integers and float32
  // Sum over every sample (all channels); integers are summed exactly.
  long long isum = 0;
  double fsum = 0.0, lo = std::numeric_limits<double>::infinity(), hi = -lo;
  std::size_t finite = 0, non_finite = 0;
  for (int y = 0; y < m64.rows; ++y) {
    const double* p = m64.ptr<double>(y);
    for (std::size_t k = 0, n = std::size_t(m64.cols) * m64.channels(); k < n; ++k) {
      const double v = p[k];
      if (!std::isfinite(v)) {
        ++non_finite;
        continue;
      }
      ++finite;
      if (integer) isum += static_cast<long long>(v);
      fsum += v;
      lo = std::min(lo, v);
      hi = std::max(hi, v);
    }
  }
  Json j;
  j["index"] = index;
  j["time_ms"] = or_null(time_ms);
  if (integer) {
    j["sum"] = isum;
  } else {
    j["sum"] = finite_or_null<Json>(fsum);
  }
  j["min"] = finite ? sample_json(lo, integer) : Json(nullptr);
  j["max"] = finite ? sample_json(hi, integer) : Json(nullptr);
  j["mean"] = finite ? finite_or_null<Json>((integer ? double(isum) : fsum) / double(finite))
                     : Json(nullptr);
  if (non_finite) j["non_finite_samples"] = non_finite;

  const int w = frame.cols, h = frame.rows;
  const struct {
    const char* key;
    int x, y;
  } points[] = {{"0,0", 0, 0},
                {"W-1,0", w - 1, 0},
                {"0,H-1", 0, h - 1},
                {"W-1,H-1", w - 1, h - 1},
                {"W/2,H/2", w / 2, h / 2},
                {"10,20", 10, 20}};
  Json pixels, xy;
  for (const auto& p : points) {
    pixels[p.key] = pixel_json(m64, p.x, p.y, integer);
    xy[p.key] = Json::array({p.x, p.y});
  }
  j["pixels"] = pixels;
  j["pixel_xy"] = xy;
  return j;
}

Json frame_source_json(const FrameSource& source, const std::string& name) {
  const FrameInfo& info = source.info();
  Json out;
  out["source"] = name;
  out["format"] = info.format;
  out["frames"] = info.frames;
  out["width"] = info.width;
  out["height"] = info.height;
  out["channels"] = info.channels;
  out["bits_stored"] = info.bits_stored;
  out["bits_used"] = info.bits_used;
  out["frame_rate_hz"] = or_null(info.frame_rate_hz);
  out["first_image_no"] = or_null(info.first_image_no);
  out["trigger_ms"] = or_null(info.trigger_ms);
  if (const auto* cine = dynamic_cast<const CineSource*>(&source)) out["cine"] = cine_json(*cine);
  if (const auto* mraw = dynamic_cast<const MrawSource*>(&source)) out["mraw"] = mraw_json(*mraw);
  return out;
}

}  // namespace ejecta
