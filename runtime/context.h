// One OpenCL device in use: its context, an in-order queue, the programs built for it and the
// optional profiler. Programs are built once per (source text, options) and kept.
#pragma once

#include <atomic>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>

#include "runtime/build_options.h"
#include "runtime/cl.h"
#include "runtime/device.h"
#include "runtime/profiler.h"
#include "runtime/program_cache.h"

namespace cn3d::rt {

class Context {
 public:
  struct Options {
    bool profiling = false;  // per-kernel event timing (see profiler())
    // Appended to every program build, e.g. "-cl-mad-enable" when trying a device out. An
    // option the compiler rejects fails the build (ClError with the log) like a bad kernel.
    std::string extra_build_options;
  };

  explicit Context(DeviceInfo device, Options options);
  explicit Context(DeviceInfo device) : Context(std::move(device), Options{}) {}
  Context(const Context&) = delete;
  Context& operator=(const Context&) = delete;

  const DeviceInfo& device() const { return device_; }
  const cl::Context& cl_context() const { return context_; }
  cl::CommandQueue& queue() { return queue_; }
  bool profiling() const { return options_.profiling; }
  Profiler& profiler() { return profiler_; }

  // The program built from an embedded kernels/*.cl file (includes expanded) with these
  // options; built on first use. A failed build throws ClError with the full build log.
  const cl::Program& program(std::string_view kernel_file, const BuildOptions& options = {});
  // Same for source text not embedded in the binary (tests, tools).
  const cl::Program& program_from_text(const std::string& source, const BuildOptions& options = {});
  // A new kernel object (one per user: setArg is not thread-safe on a shared one). A kernel that
  // needs more local memory than the device (or CN3D_LIMIT_LOCAL_MEM) allows throws ClError
  // (CL_OUT_OF_RESOURCES) naming the limit.
  cl::Kernel kernel(std::string_view kernel_file, const char* kernel_name,
                    const BuildOptions& options = {});

  // Enqueues a kernel on the queue; with profiling on, times it under `name`. The local size is
  // the op's preferred one: where the device (or CN3D_LIMIT_MAX_WORK_GROUP) or the kernel allows
  // fewer work-items, a divisor of it that fits is launched (rt::fit_local_size). A launch that
  // cannot fit (local memory, a global size beyond the kernels' int range or the address width)
  // throws ClError naming the limit before anything reaches the driver (runtime/limits.h).
  void enqueue(const cl::Kernel& kernel, const std::string& name, const cl::NDRange& global,
               const cl::NDRange& preferred_local = cl::NullRange);
  void finish();

  // Device allocations made through Buffer<T> since construction and their bytes (lets tests
  // and the soak prove that the steady state allocates nothing), and the bytes still alive.
  size_t allocation_count() const { return allocations_.load(); }
  size_t allocated_bytes() const { return allocated_bytes_.load(); }
  size_t live_bytes() const { return live_bytes_->load(); }
  // Throws ClError(CL_MEM_OBJECT_ALLOCATION_FAILURE) naming `what` unless `bytes` more fit in
  // the device's global memory beside live_bytes(). Drivers that overcommit (PoCL among them)
  // would fail later, mid-frame, or make the host swap, so Buffer<T> and BufferArena refuse
  // up front what the device cannot hold.
  void check_fits(size_t bytes, const std::string& what) const;
  // Called by Buffer<T> for each new buffer: counts it, and uncounts it from live_bytes() when
  // the driver releases it (a destructor callback, so copies of the handle are accounted for).
  void track_allocation(const cl::Buffer& buffer, size_t bytes);
  size_t programs_built() const;
  // Caches program binaries in `dir` across processes from now on (runtime/program_cache.h);
  // empty: off (the default).
  void use_program_cache(std::filesystem::path dir);
  // Builds from source and loads from the program cache since construction, with their times.
  ProgramCache::Stats program_stats() const;

  // Device scratch shared, by name, by every op of this context: ops run one after another on
  // the in-order queue, so each needs its temporaries only while its own kernels run (the
  // Winograd convs' transformed tiles: ~150 MB each at KITTI size). At least `bytes` long;
  // asking for more allocates a larger buffer (the old one lives on while a kernel holds it),
  // so ops ask with their largest size while being prepared. Ops of one context must not run
  // from several threads at once (the Detector's mutex sees to it).
  const cl::Buffer& scratch(const std::string& name, size_t bytes);
  // Bytes of all scratch buffers held.
  size_t scratch_bytes() const;

  // Kernel enqueues since construction.
  size_t enqueue_count() const { return enqueues_.load(); }

  // Fault injection for tests of error handling: the `after`-th kernel enqueue from now (0: the
  // next one) throws ClError(code) instead of reaching the driver, as a device that runs out of
  // memory or resources mid-frame does. With device_lost, that enqueue and every enqueue and
  // finish() after it fail too, as on a lost device. Production code never calls it.
  void inject_enqueue_failure(size_t after, cl_int code, bool device_lost = false);

 private:
  DeviceInfo device_;
  Options options_;
  cl::Context context_;
  cl::CommandQueue queue_;
  Profiler profiler_;
  mutable std::mutex programs_mutex_;
  std::map<std::string, std::unique_ptr<cl::Program>, std::less<>> programs_;
  ProgramCache program_cache_;  // guarded by programs_mutex_
  std::atomic<size_t> allocations_{0};
  std::atomic<size_t> allocated_bytes_{0};
  // Shared with the destructor callbacks, which may run after this Context is gone.
  std::shared_ptr<std::atomic<size_t>> live_bytes_ = std::make_shared<std::atomic<size_t>>(0);
  struct Scratch {
    cl::Buffer buffer;
    size_t bytes = 0;
  };
  mutable std::mutex scratch_mutex_;
  std::map<std::string, Scratch, std::less<>> scratch_;
  std::atomic<size_t> enqueues_{0};
  std::atomic<long long> enqueues_until_failure_{-1};
  cl_int injected_failure_ = CL_SUCCESS;
  bool injected_device_lost_ = false;
  std::atomic<bool> lost_{false};
};

}  // namespace cn3d::rt
