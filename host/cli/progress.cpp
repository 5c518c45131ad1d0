#include "host/cli/progress.h"

#include <unistd.h>

#include <cstdio>

namespace cn3d::cli {

Progress::Progress(std::string label, size_t total)
    : label_(std::move(label)),
      total_(total),
      terminal_(isatty(STDERR_FILENO) != 0),
      start_(std::chrono::steady_clock::now()),
      last_draw_(start_ - std::chrono::seconds(1)) {}

void Progress::update(size_t done, const std::string& detail) {
  const auto now = std::chrono::steady_clock::now();
  const double elapsed = std::chrono::duration<double>(now - start_).count();
  const double fraction =
      total_ == 0 ? 1.0 : static_cast<double>(done) / static_cast<double>(total_);
  const double eta =
      done == 0 ? 0.0 : elapsed / static_cast<double>(done) * static_cast<double>(total_ - done);
  if (terminal_) {
    if (done != total_ && now - last_draw_ < std::chrono::milliseconds(100)) return;
    last_draw_ = now;
    constexpr int kWidth = 30;
    const int filled = static_cast<int>(fraction * kWidth);
    std::fprintf(stderr, "\r%s [%.*s%*s] %zu/%zu  %.1fs, ETA %.1fs  %s\033[K", label_.c_str(),
                 filled, "##############################", kWidth - filled, "", done, total_,
                 elapsed, eta, detail.c_str());
  } else {
    const size_t decile = total_ == 0 ? 10 : done * 10 / total_;
    if (decile <= last_decile_ && done != total_) return;
    last_decile_ = decile;
    std::fprintf(stderr, "%s %zu/%zu (%.0f%%), %.1fs elapsed\n", label_.c_str(), done, total_,
                 fraction * 100.0, elapsed);
  }
  std::fflush(stderr);
}

void Progress::finish() {
  if (terminal_) std::fprintf(stderr, "\n");
}

}  // namespace cn3d::cli
