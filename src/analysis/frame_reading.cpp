// How the analysis reads its frames (frame_reading.hpp).
#include "frame_reading.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <utility>

#include "ejecta/analysis/analysis.hpp"

namespace ejecta {

int rows_the_lines_reach(const Shot& shot, int height) {
  const AnalysisOptions& opt = shot.analysis;
  // The widest kernel (Lanczos-3) reads 3 rows beyond its sample; a silhouette averages
  // rows_averaged rows about the line's; a band's rows lie band_px / 2 below it.
  const int reach = std::max(3, std::max(0, opt.silhouette.rows_averaged) / 2) + 2;
  double lowest = 0.0;
  for (const LineSpec& line : shot.lines) {
    const double bottom =
        line.is_ring() ? line.center_px.y + *line.ring_px : std::max(line.from_px.y, line.to_px.y);
    lowest = std::max(lowest, bottom + line.band_px / 2);
  }
  const double rows = std::ceil(lowest) + reach + 1;
  return rows >= height ? height : static_cast<int>(rows);
}

FramesAhead::FramesAhead(FrameSource& frames, std::vector<std::size_t> indices, int threads,
                         Prepare prepare)
    : frames_(frames), indices_(std::move(indices)), prepare_(std::move(prepare)) {
  if (threads == 0) threads = static_cast<int>(std::thread::hardware_concurrency());
  if (threads < 2 || !frames_.reads_in_parallel() || indices_.size() < 2) return;
  // threads - 1 decoding threads; the caller's own thread decodes while it would wait.
  const auto n = static_cast<std::size_t>(threads);
  slots_.resize(8 * n);
  for (std::size_t t = 0; t + 1 < n; ++t) threads_.emplace_back([this] { decode_ahead(); });
}

FramesAhead::~FramesAhead() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stopping_ = true;
  }
  changed_.notify_all();
  for (std::thread& t : threads_) t.join();
}

cv::Mat FramesAhead::read_one(std::size_t k) {
  return prepare_(frames_.read(indices_[k]));
}

// Each thread takes the next frame not yet taken, once its slot has been handed out.
void FramesAhead::decode_ahead() {
  std::unique_lock<std::mutex> lock(mutex_);
  for (;;) {
    changed_.wait(lock, [&] { return stopping_ || can_claim(); });
    if (stopping_) return;
    decode_claimed(lock);
    if (claimed_ == indices_.size()) return;
  }
}

bool FramesAhead::can_claim() const {
  return claimed_ < indices_.size() && claimed_ < handed_out_ + slots_.size();
}

// Decodes the next unclaimed frame into its slot; called and returns with `lock` held.
void FramesAhead::decode_claimed(std::unique_lock<std::mutex>& lock) {
  const std::size_t k = claimed_++;
  lock.unlock();
  Slot done;
  try {
    done.image = read_one(k);
  } catch (...) {
    done.error = std::current_exception();
  }
  done.ready = true;
  lock.lock();
  slots_[k % slots_.size()] = std::move(done);
  changed_.notify_all();
}

cv::Mat FramesAhead::next() {
  const std::size_t k = handed_out_;
  if (k >= indices_.size()) throw std::logic_error("FramesAhead::next: past the last frame");
  if (threads_.empty()) {
    ++handed_out_;
    return read_one(k);
  }
  std::unique_lock<std::mutex> lock(mutex_);
  Slot& slot = slots_[k % slots_.size()];
  // Rather than wait for the frame, decode one of those after it meanwhile.
  while (!slot.ready) {
    if (can_claim())
      decode_claimed(lock);
    else
      changed_.wait(lock);
  }
  Slot taken = std::move(slot);
  slot = Slot{};
  ++handed_out_;
  lock.unlock();
  changed_.notify_all();
  if (taken.error) std::rethrow_exception(taken.error);
  return taken.image;
}

}  // namespace ejecta
