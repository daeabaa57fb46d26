// fec/core/progress.hpp: a one-line progress bar for long loops (training epochs, rollouts).
//
//   ProgressBar bar("epoch 3/80", total_batches);
//   bar.update(done, "loss 0.0123");   // redraws at most every 0.1 s
//   bar.finish("loss 0.0120");
//
// On a terminal it redraws one line with '\r'; otherwise (a log file, CI) it prints a plain
// line at most every `log_interval` seconds (60 by default, so a bar shorter than that is one
// line in a log) and the finished line. The rate is items per second since the start.
#pragma once

#include <chrono>
#include <cmath>
#include <cstdio>
#include <string>
#include <string_view>
#include <unistd.h>

namespace fec {

class ProgressBar {
 public:
  ProgressBar(std::string label, long total, std::FILE* out = stderr, bool enabled = true, double log_interval = 60.0)
      : label_(std::move(label)), total_(total > 0 ? total : 1), out_(out), enabled_(enabled && out != nullptr),
        tty_(enabled_ && ::isatty(::fileno(out)) != 0), log_interval_(log_interval), start_(clock::now()),
        last_draw_(start_) {}

  /// `done` of `total` items finished; `status` is shown after the bar (e.g. the loss).
  void update(long done, std::string_view status = {}) {
    if (!enabled_ || finished_) return;
    const auto now = clock::now();
    if (tty_) {
      if (done < total_ && now - last_draw_ < std::chrono::milliseconds(100)) return;
    } else if (done >= total_ || std::chrono::duration<double>(now - last_draw_).count() < log_interval_) {
      return;  // a log line per interval; the last one is finish()'s
    }
    last_draw_ = now;
    draw(done, status, !tty_);
  }

  /// Prints the final line (on a terminal, over the bar) and ends it.
  void finish(std::string_view status = {}) {
    if (!enabled_ || finished_) return;
    finished_ = true;
    draw(total_, status, true);
  }

  double seconds() const { return std::chrono::duration<double>(clock::now() - start_).count(); }

 private:
  using clock = std::chrono::steady_clock;

  void draw(long done, std::string_view status, bool last) {
    constexpr int width = 24;
    const double frac = double(done) / double(total_);
    const int filled = static_cast<int>(std::lround(frac * width));
    std::string bar(static_cast<std::size_t>(filled), '#');
    bar.append(static_cast<std::size_t>(width - filled), '.');
    const double secs = seconds();
    const double rate = secs > 0 ? double(done) / secs : 0.0;
    const std::string text(status);
    std::fprintf(out_, "%s%s [%s] %3d%% %.0f/s %.1fs %s%s", tty_ ? "\r" : "", label_.c_str(), bar.c_str(),
                 static_cast<int>(std::lround(frac * 100)), rate, secs, text.c_str(), last ? "\n" : "\033[K");
    std::fflush(out_);
  }

  std::string label_;
  long total_;
  std::FILE* out_;
  bool enabled_, tty_;
  double log_interval_;
  bool finished_ = false;
  clock::time_point start_, last_draw_;
};

}  // namespace fec
