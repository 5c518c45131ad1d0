#include "runtime/profiler.h"

#include <algorithm>
#include <utility>

#include "runtime/error.h"

namespace cn3d::rt {

void Profiler::record(std::string name, cl::Event event) {
  std::lock_guard lock(mutex_);
  pending_.emplace_back(std::move(name), std::move(event));
}

const std::map<std::string, KernelTiming>& Profiler::collect() {
  std::lock_guard lock(mutex_);
  for (auto& [name, event] : pending_) {
    check(event.wait(), "clWaitForEvents(profiling)");
    cl_ulong start = 0, end = 0;
    check(event.getProfilingInfo(CL_PROFILING_COMMAND_START, &start), "clGetEventProfilingInfo");
    check(event.getProfilingInfo(CL_PROFILING_COMMAND_END, &end), "clGetEventProfilingInfo");
    const double ms = static_cast<double>(end - start) * 1e-6;
    auto& timing = timings_[name];
    timing.min_ms = timing.count == 0 ? ms : std::min(timing.min_ms, ms);
    timing.max_ms = timing.count == 0 ? ms : std::max(timing.max_ms, ms);
    timing.total_ms += ms;
    ++timing.count;
  }
  pending_.clear();
  return timings_;
}

void Profiler::reset() {
  std::lock_guard lock(mutex_);
  pending_.clear();
  timings_.clear();
}

}  // namespace cn3d::rt
