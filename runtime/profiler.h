// Optional event timing, aggregated per kernel name. Enabled per Context; when disabled the
// queue has no profiling flag and nothing is recorded.
#pragma once

#include <map>
#include <mutex>
#include <string>
#include <vector>

#include "runtime/cl.h"

namespace cn3d::rt {

struct KernelTiming {
  size_t count = 0;
  double total_ms = 0.0;
  double min_ms = 0.0;
  double max_ms = 0.0;
};

class Profiler {
 public:
  void record(std::string name, cl::Event event);
  // Waits for every recorded event, folds them into the per-name table and returns it.
  const std::map<std::string, KernelTiming>& collect();
  void reset();

 private:
  std::mutex mutex_;
  std::vector<std::pair<std::string, cl::Event>> pending_;
  std::map<std::string, KernelTiming> timings_;
};

}  // namespace cn3d::rt
