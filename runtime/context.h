// One OpenCL device in use: its context, an in-order queue, the programs built for it and the
// optional profiler. Programs are built once per (source text, options) and kept.
#pragma once

#include <atomic>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>

#include "runtime/build_options.h"
#include "runtime/cl.h"
#include "runtime/device.h"
#include "runtime/profiler.h"

namespace cn3d::rt {

class Context {
 public:
  struct Options {
    bool profiling = false;  // per-kernel event timing (see profiler())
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
  // A new kernel object (one per user: setArg is not thread-safe on a shared one).
  cl::Kernel kernel(std::string_view kernel_file, const char* kernel_name,
                    const BuildOptions& options = {});

  // Enqueues a kernel on the queue; with profiling on, times it under `name`.
  void enqueue(const cl::Kernel& kernel, const std::string& name, const cl::NDRange& global,
               const cl::NDRange& local = cl::NullRange);
  void finish();

  // Device allocations made through Buffer<T> since construction (lets tests prove that the
  // steady state allocates nothing).
  size_t allocation_count() const { return allocations_.load(); }
  void count_allocation() { ++allocations_; }
  size_t programs_built() const;

 private:
  DeviceInfo device_;
  Options options_;
  cl::Context context_;
  cl::CommandQueue queue_;
  Profiler profiler_;
  mutable std::mutex programs_mutex_;
  std::map<std::string, std::unique_ptr<cl::Program>, std::less<>> programs_;
  std::atomic<size_t> allocations_{0};
};

}  // namespace cn3d::rt
