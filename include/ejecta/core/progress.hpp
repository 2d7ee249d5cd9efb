// Progress for long runs: a bar with ETA on stderr when stderr is a terminal, nothing otherwise
// except the final summary line (so logs and tests stay clean).
//
//   ejecta::Progress progress("frames", total);
//   for (...) { ...; progress.update(done); }
//   progress.finish();   // "frames: 32/32 in 1.2 s" (always printed unless quiet)
//
// update() may carry a note ("failed 1") and the caller's own ETA (e.g. a batch that knows its
// skipped shots cost nothing); clear() ends the bar without a summary, for callers that print
// their own final line.
//
// Redraws at most ten times a second. Not thread-safe: call from one thread (or guard it).
#pragma once

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <optional>
#include <string>

namespace ejecta {

class Progress {
 public:
  // quiet: no bar and no summary. The bar is drawn only when stderr is a terminal.
  Progress(std::string what, std::size_t total, bool quiet = false)
      : what_(std::move(what)),
        total_(total),
        quiet_(quiet),
        bar_(!quiet && ::isatty(STDERR_FILENO)),
        start_(Clock::now()),
        last_draw_(start_ - std::chrono::seconds(1)) {}

  // Without finish() (an exception unwinding) only the bar is cleared: no summary of a failed run.
  ~Progress() {
    if (!finished_ && bar_) std::fputs("\r\x1b[K", stderr);
  }

  // `note` is appended to the bar; `eta_s`, when given, replaces the bar's own estimate
  // (elapsed / done * remaining).
  void update(std::size_t done, const std::string& note = {},
              std::optional<double> eta_s = std::nullopt) {
    done_ = done;
    if (!bar_) return;
    const auto now = Clock::now();
    if (done < total_ && now - last_draw_ < std::chrono::milliseconds(100)) return;
    last_draw_ = now;
    std::fputs(
        ("\r" + format(what_, done_, total_, seconds(now), 30, note, eta_s) + "\x1b[K").c_str(),
        stderr);
    std::fflush(stderr);
  }

  // Ends the bar without a summary (the caller prints its own final line).
  void clear() {
    if (finished_) return;
    finished_ = true;
    if (bar_) std::fputs("\r\x1b[K", stderr);
  }

  // For runs that learn their size late (a batch after sharding).
  void reset_total(std::size_t total) { total_ = total; }
  std::size_t total() const { return total_; }

  // True when a bar is drawn (stderr is a terminal and not quiet): callers interleaving their own
  // messages clear the line first.
  bool drawing() const { return bar_; }

  // Ends the bar and prints the summary once.
  void finish() {
    if (finished_) return;
    finished_ = true;
    if (quiet_) return;
    const double s = seconds(Clock::now());
    if (bar_) std::fputs("\r\x1b[K", stderr);
    std::fprintf(stderr, "%s: %zu/%zu in %.1f s\n", what_.c_str(), done_, total_, s);
  }

  // The bar's text, e.g. "frames [#########-----------]  45% 9/20 ETA 3.1 s" (for tests too),
  // then the note when there is one. A non-finite or negative eta_s reads "ETA --".
  static std::string format(const std::string& what, std::size_t done, std::size_t total,
                            double elapsed_s, int width = 30, const std::string& note = {},
                            std::optional<double> eta_s = std::nullopt) {
    const double f = total > 0 ? std::min(1.0, static_cast<double>(done) / total) : 1.0;
    const int filled = static_cast<int>(f * width + 0.5);
    std::string bar(filled, '#');
    bar.append(width - filled, '-');
    char eta[48] = "ETA --";
    if (done < total && eta_s) {
      if (*eta_s >= 0.0 && *eta_s < 1e9) std::snprintf(eta, sizeof eta, "ETA %.1f s", *eta_s);
    } else if (done > 0 && done < total && elapsed_s > 0.0) {
      std::snprintf(eta, sizeof eta, "ETA %.1f s", elapsed_s / done * (total - done));
    } else if (done >= total) {
      std::snprintf(eta, sizeof eta, "%.1f s", elapsed_s);
    }
    char out[256];
    std::snprintf(out, sizeof out, "%s [%s] %3d%% %zu/%zu %s", what.c_str(), bar.c_str(),
                  static_cast<int>(f * 100.0), done, total, eta);
    return note.empty() ? std::string(out) : std::string(out) + ", " + note;
  }

 private:
  using Clock = std::chrono::steady_clock;
  double seconds(Clock::time_point t) const {
    return std::chrono::duration<double>(t - start_).count();
  }

  std::string what_;
  std::size_t total_ = 0, done_ = 0;
  bool quiet_ = false, bar_ = false, finished_ = false;
  Clock::time_point start_, last_draw_;
};

}  // namespace ejecta
