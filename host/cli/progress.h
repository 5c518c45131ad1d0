// A one-line progress bar on stderr for long runs over many frames. Redraws at most ten times a
// second; on a terminal it rewrites its line, elsewhere (logs, CI) it prints a line every 10%.
#pragma once

#include <chrono>
#include <cstddef>
#include <string>

namespace cn3d::cli {

class Progress {
 public:
  Progress(std::string label, size_t total);
  void update(size_t done, const std::string& detail = {});
  void finish();

 private:
  std::string label_;
  size_t total_;
  bool terminal_;
  size_t last_decile_ = 0;
  std::chrono::steady_clock::time_point start_, last_draw_;
};

}  // namespace cn3d::cli
