// What `detect --verbose` and `bench` print about a Detector besides its boxes: its device
// memory by kind, and where the time from process start to the first result went.
#pragma once

#include <filesystem>
#include <iosfwd>
#include <optional>

#include "host/cli/args.h"
#include "host/network/detector.h"

namespace cn3d::cli {

// --program-cache: a folder, "off" (none), or absent (the default folder).
std::optional<std::filesystem::path> program_cache_option(const Args& args);

// --memory-plan: planned (default) or unshared; anything else is a UsageError. With
// --head-strip-rows N > 0, the head runs in strips of at most N output rows in either plan.
MemoryPlan memory_plan_option(const Args& args);

// Milliseconds since this program's static initialization (after the dynamic loader, before
// main): the start of "process start to first result".
double ms_since_process_start();

// "device memory: 451.2 MB (activations 250.1 MB, 1403.4 MB unshared; Winograd scratch ...)".
void print_device_memory(std::ostream& out, const Detector& detector);
// The arena's allocations, one "bytes: buffer, buffer" line each.
void print_memory_plan(std::ostream& out, const Detector& detector);
// The start-up phases (StartupTimes), the first frame and the total to the first result.
void print_startup(std::ostream& out, const Detector& detector, double first_frame_ms,
                   double to_first_result_ms);

}  // namespace cn3d::cli
