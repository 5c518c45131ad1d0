#include "runtime/context.h"

#include <cstdlib>
#include <fstream>
#include <utility>

#include "runtime/buffer.h"
#include "runtime/embedded_sources.h"
#include "runtime/error.h"
#include "runtime/limits.h"

namespace cn3d::rt {
namespace {

struct LiveBytesToken {
  std::shared_ptr<std::atomic<size_t>> live;
  size_t bytes;
};

void CL_CALLBACK release_live_bytes(cl_mem, void* user_data) {
  const auto* token = static_cast<LiveBytesToken*>(user_data);
  token->live->fetch_sub(token->bytes);
  delete token;
}

// CN3D_KERNEL_BUILD_LOG=FILE appends "file<TAB>options" for every program built, so
// scripts/check-kernels-strict.sh compiles every option set the runtime passes.
void log_build(const std::string& first_line, const std::string& flags) {
  const char* path = std::getenv("CN3D_KERNEL_BUILD_LOG");
  const std::string prefix = "#line 1 \"";
  if (path == nullptr || *path == '\0' || !first_line.starts_with(prefix)) return;
  const std::string file = first_line.substr(prefix.size(), first_line.size() - prefix.size() - 1);
  std::ofstream(path, std::ios::app) << file << '\t' << flags << '\n';
}

}  // namespace

Context::Context(DeviceInfo device, Options options)
    : device_(std::move(device)), options_(options) {
  cl_int status = CL_SUCCESS;
  context_ = cl::Context(device_.device, nullptr, nullptr, nullptr, &status);
  check(status, "clCreateContext");
  const cl_command_queue_properties properties = options_.profiling ? CL_QUEUE_PROFILING_ENABLE : 0;
  queue_ = cl::CommandQueue(context_, device_.device, properties, &status);
  check(status, "clCreateCommandQueue");
}

const cl::Program& Context::program(std::string_view kernel_file, const BuildOptions& options) {
  return program_from_text(kernel_source(kernel_file), options);
}

const cl::Program& Context::program_from_text(const std::string& source,
                                              const BuildOptions& options) {
  std::string flags = options.str();
  if (!options_.extra_build_options.empty()) flags += " " + options_.extra_build_options;
  std::string key = flags + '\n' + source;
  std::lock_guard lock(programs_mutex_);
  if (auto it = programs_.find(key); it != programs_.end()) return *it->second;

  auto program =
      std::make_unique<cl::Program>(program_cache_.get(context_, device_, source, flags));
  // Builds that succeeded only (tests build broken programs on purpose). The first line of the
  // source names the file (#line 1 "x.cl").
  log_build(source.substr(0, source.find('\n')), flags);
  return *programs_.emplace(std::move(key), std::move(program)).first->second;
}

cl::Kernel Context::kernel(std::string_view kernel_file, const char* kernel_name,
                           const BuildOptions& options) {
  const cl::Program& built = program(kernel_file, options);
  cl_int status = CL_SUCCESS;
  cl::Kernel result(built, kernel_name, &status);
  check(status, (std::string("clCreateKernel(") + kernel_name + ")").c_str());
  // Refused here, while the op is being built, rather than at its first launch.
  check_local_memory(device_, kernel_limits(result, device_),
                     std::string("clCreateKernel(") + kernel_name + ")");
  return result;
}

void Context::enqueue(const cl::Kernel& kernel, const std::string& name, const cl::NDRange& global,
                      const cl::NDRange& preferred_local) {
  ++enqueues_;
  bool fail = lost_.load();
  if (!fail && enqueues_until_failure_.load() >= 0 && enqueues_until_failure_-- == 0) {
    fail = true;
    lost_ = injected_device_lost_;
  }
  if (fail)
    throw ClError(injected_failure_, "clEnqueueNDRangeKernel(" + name + ") [injected failure]");
  const KernelLimits limits = kernel_limits(kernel, device_);
  const cl::NDRange local = fit_local_size(device_, limits, preferred_local);
  check_launch(device_, limits, name, global, local);
  if (options_.profiling) {
    cl::Event event;
    check(queue_.enqueueNDRangeKernel(kernel, cl::NullRange, global, local, nullptr, &event),
          ("clEnqueueNDRangeKernel(" + name + ")").c_str());
    profiler_.record(name, std::move(event));
  } else {
    check(queue_.enqueueNDRangeKernel(kernel, cl::NullRange, global, local),
          ("clEnqueueNDRangeKernel(" + name + ")").c_str());
  }
}

void Context::check_fits(size_t bytes, const std::string& what) const {
  const size_t live = live_bytes();
  if (live + bytes > device_.global_memory_bytes)
    throw ClError(CL_MEM_OBJECT_ALLOCATION_FAILURE,
                  what + ": " + std::to_string(bytes) + " bytes with " + std::to_string(live) +
                      " in use > device global memory of " +
                      std::to_string(device_.global_memory_bytes) + " bytes");
}

void Context::track_allocation(const cl::Buffer& buffer, size_t bytes) {
  ++allocations_;
  allocated_bytes_ += bytes;
  *live_bytes_ += bytes;
  auto* token = new LiveBytesToken{live_bytes_, bytes};
  const cl_int status = clSetMemObjectDestructorCallback(buffer(), release_live_bytes, token);
  if (status != CL_SUCCESS) {
    *live_bytes_ -= bytes;
    delete token;
    check(status, "clSetMemObjectDestructorCallback");
  }
}

const cl::Buffer& Context::scratch(const std::string& name, size_t bytes) {
  std::lock_guard lock(scratch_mutex_);
  Scratch& entry = scratch_[name];
  if (entry.bytes < bytes) {
    entry.buffer = Buffer<char>(*this, bytes).cl();  // size-checked and counted like any other
    entry.bytes = bytes;
  }
  return entry.buffer;
}

size_t Context::scratch_bytes() const {
  std::lock_guard lock(scratch_mutex_);
  size_t total = 0;
  for (const auto& [name, entry] : scratch_) total += entry.bytes;
  return total;
}

void Context::inject_enqueue_failure(size_t after, cl_int code, bool device_lost) {
  injected_failure_ = code;
  injected_device_lost_ = device_lost;
  enqueues_until_failure_ = static_cast<long long>(after);
}

void Context::finish() {
  if (lost_) throw ClError(injected_failure_, "clFinish [injected failure: device lost]");
  check(queue_.finish(), "clFinish");
}

size_t Context::programs_built() const {
  std::lock_guard lock(programs_mutex_);
  return programs_.size();
}

void Context::use_program_cache(std::filesystem::path dir) {
  std::lock_guard lock(programs_mutex_);
  program_cache_.set_dir(std::move(dir));
}

ProgramCache::Stats Context::program_stats() const {
  std::lock_guard lock(programs_mutex_);
  return program_cache_.stats();
}

}  // namespace cn3d::rt
