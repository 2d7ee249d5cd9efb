// How the analysis reads its frames (internal to the analysis layer): only the rows its lines
// reach, and decoded ahead of it.
//
// rows_the_lines_reach(shot) is how many rows from the top of a frame the analysis of `shot` can
// read (its lines, bands, rings and silhouettes, with the sampling kernel's reach and a margin);
// the source decodes no more where its format allows (FrameSource::decode_rows_above), and the
// rows below are set to NaN, so that a sample reaching them would show as non-finite.
//
// FramesAhead hands out the frames `indices` of a source in that order, each turned into the
// analysis' grey image by `prepare`. On a source that allows parallel reads (a folder of images)
// and with threads > 1 (0: one per core), threads - 1 threads decode up to 8 x threads frames ahead of the caller,
// and the caller decodes too whenever its next frame is not ready; otherwise each frame is read
// when asked for. Either way next() returns the same images in the
// same order, and a frame that cannot be read throws its InputError from next() at its turn.
#pragma once

#include <condition_variable>
#include <cstddef>
#include <exception>
#include <functional>
#include <mutex>
#include <thread>
#include <vector>

#include <opencv2/core.hpp>

#include "ejecta/stages/frames.hpp"

namespace ejecta {

struct Shot;

// Rows from the top that the analysis of `shot` reads in a frame of `height` rows (at most height).
int rows_the_lines_reach(const Shot& shot, int height);

// Sets a source's decode_rows_above for as long as it lives; then all rows again.
class RowsDecoded {
 public:
  RowsDecoded(FrameSource& frames, int rows) : frames_(frames) { frames_.decode_rows_above(rows); }
  RowsDecoded(const RowsDecoded&) = delete;
  RowsDecoded& operator=(const RowsDecoded&) = delete;
  ~RowsDecoded() { frames_.decode_rows_above(-1); }

 private:
  FrameSource& frames_;
};

class FramesAhead {
 public:
  using Prepare = std::function<cv::Mat(const cv::Mat& frame)>;
  FramesAhead(FrameSource& frames, std::vector<std::size_t> indices, int threads, Prepare prepare);
  FramesAhead(const FramesAhead&) = delete;
  FramesAhead& operator=(const FramesAhead&) = delete;
  ~FramesAhead();

  // The next frame of `indices`, prepared. Throws what reading or preparing it threw.
  cv::Mat next();

 private:
  struct Slot {
    bool ready = false;
    cv::Mat image;
    std::exception_ptr error;
  };
  void decode_ahead();
  bool can_claim() const;
  void decode_claimed(std::unique_lock<std::mutex>& lock);
  cv::Mat read_one(std::size_t k);

  FrameSource& frames_;
  std::vector<std::size_t> indices_;
  Prepare prepare_;
  std::vector<Slot> slots_;     // frame k of indices_ in slot k % slots_.size()
  std::size_t handed_out_ = 0;  // frames next() has returned
  std::size_t claimed_ = 0;     // frames a decoding thread has taken
  bool stopping_ = false;
  std::mutex mutex_;
  std::condition_variable changed_;
  std::vector<std::thread> threads_;
};

}  // namespace ejecta
