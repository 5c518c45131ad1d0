#include "host/cli/startup_report.h"

#include <chrono>
#include <climits>
#include <iomanip>
#include <ostream>
#include <sstream>

namespace cn3d::cli {
namespace {

using Clock = std::chrono::steady_clock;
const Clock::time_point kProcessStart = Clock::now();

std::string mb(size_t bytes) {
  std::ostringstream out;
  out << std::fixed << std::setprecision(1) << static_cast<double>(bytes) / 1e6 << " MB";
  return out.str();
}

}  // namespace

std::optional<std::filesystem::path> program_cache_option(const Args& args) {
  const auto value = args.get("program-cache");
  if (!value) return std::nullopt;
  if (*value == "off") return std::filesystem::path();
  return std::filesystem::path(*value);
}

MemoryPlan memory_plan_option(const Args& args) {
  const std::string value = args.get_or("memory-plan", "planned");
  MemoryPlan plan;
  if (value == "unshared")
    plan = {.share = false, .head_strip_rows = INT_MAX, .fuse_head_epilogue = false};
  else if (value != "planned")
    throw UsageError("--memory-plan must be planned or unshared, got '" + value + "'");
  // 0 keeps the plan's own choice (the Head's default: whole when fused; none for unshared).
  const long long rows = args.get_int("head-strip-rows", 0, 0, INT_MAX);
  if (rows > 0) plan.head_strip_rows = static_cast<int>(rows);
  return plan;
}

double ms_since_process_start() {
  return std::chrono::duration<double, std::milli>(Clock::now() - kProcessStart).count();
}

void print_device_memory(std::ostream& out, const Detector& detector) {
  const DeviceMemory memory = detector.device_memory();
  out << "device memory: " << mb(memory.total) << " (activations " << mb(memory.activations) << ", "
      << mb(memory.activations_unshared) << " if unshared; Winograd scratch " << mb(memory.scratch)
      << "; weights and tables " << mb(memory.other()) << ")\n";
}

void print_memory_plan(std::ostream& out, const Detector& detector) {
  out << "activation buffers (those never live at once share memory; steps: the stages of "
         "a frame, 1 voxel_features ... 5 decode):\n";
  std::istringstream lines(detector.memory_report());
  for (std::string line; std::getline(lines, line);) out << "  " << line << "\n";
}

void print_startup(std::ostream& out, const Detector& detector, double first_frame_ms,
                   double to_first_result_ms) {
  const StartupTimes& t = detector.startup();
  const rt::ProgramCache::Stats& programs = t.program_stats;
  out << std::fixed << std::setprecision(1) << "start-up: model read " << t.model_read
      << " ms, device " << t.device << " ms, programs " << t.programs << " ms (" << programs.built
      << " built, " << programs.loaded << " from the cache";
  if (programs.rejected > 0) out << ", " << programs.rejected << " cache entries rebuilt";
  if (programs.store_failures > 0) out << ", " << programs.store_failures << " not cached";
  out << "), prepare " << t.prepare << " ms, allocate " << t.allocate << " ms; first frame "
      << first_frame_ms << " ms; process start to first result " << to_first_result_ms << " ms\n";
}

}  // namespace cn3d::cli
