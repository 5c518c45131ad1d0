// Typed, size-checked device buffers. A Buffer<T> knows its element count; every transfer is
// checked against it before it reaches the driver.
#pragma once

#include <climits>
#include <span>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>

#include "runtime/context.h"
#include "runtime/error.h"

namespace cn3d::rt {

template <typename T>
class Buffer {
  static_assert(std::is_trivially_copyable_v<T>, "device buffers hold plain data");

 public:
  Buffer() = default;

  // Allocates `count` elements (at least one element is allocated, since OpenCL refuses empty
  // buffers, but size() stays `count`).
  Buffer(Context& context, size_t count, cl_mem_flags flags = CL_MEM_READ_WRITE) : count_(count) {
    cl_int status = CL_SUCCESS;
    const size_t bytes = std::max<size_t>(count, 1) * sizeof(T);
    if (bytes > context.device().max_allocation_bytes)
      throw ClError(CL_INVALID_BUFFER_SIZE,
                    "clCreateBuffer(" + std::to_string(bytes) + " bytes > device max allocation " +
                        std::to_string(context.device().max_allocation_bytes) + ")");
    // The kernels index buffers in int (32 bits on every device) counting 4-byte elements or
    // larger, so a buffer of 2^31 or more such words could not be addressed without overflow.
    if (bytes / 4 > static_cast<size_t>(INT_MAX))
      throw ClError(CL_INVALID_BUFFER_SIZE,
                    "clCreateBuffer(" + std::to_string(bytes) +
                        " bytes > 2^31 - 1 four-byte words, the int index range of the kernels)");
    context.check_fits(bytes, "clCreateBuffer");
    buffer_ = cl::Buffer(context.cl_context(), flags, bytes, nullptr, &status);
    check(status, "clCreateBuffer");
    context.track_allocation(buffer_, bytes);
  }

  // A typed view of an existing cl::Buffer of at least count elements (used by BufferArena).
  Buffer(cl::Buffer buffer, size_t count) : buffer_(std::move(buffer)), count_(count) {}

  size_t size() const { return count_; }
  size_t bytes() const { return count_ * sizeof(T); }
  bool empty() const { return count_ == 0; }
  const cl::Buffer& cl() const { return buffer_; }

  void write(cl::CommandQueue& queue, std::span<const T> data, size_t offset = 0) {
    check_range(data.size(), offset, "write");
    if (data.empty()) return;
    check(queue.enqueueWriteBuffer(buffer_, CL_TRUE, offset * sizeof(T), data.size() * sizeof(T),
                                   data.data()),
          "clEnqueueWriteBuffer");
  }

  void read(cl::CommandQueue& queue, std::span<T> out, size_t offset = 0) const {
    check_range(out.size(), offset, "read");
    if (out.empty()) return;
    check(queue.enqueueReadBuffer(buffer_, CL_TRUE, offset * sizeof(T), out.size() * sizeof(T),
                                  out.data()),
          "clEnqueueReadBuffer");
  }

  // The first `count` elements (all of them by default).
  std::vector<T> read(cl::CommandQueue& queue, size_t count = SIZE_MAX) const {
    std::vector<T> out(count == SIZE_MAX ? count_ : count);
    read(queue, std::span<T>(out));
    return out;
  }

  // Writes the whole buffer from the host through a map (CL_MAP_WRITE_INVALIDATE_REGION):
  // `fill(std::span<T>)` must set every element. No host copy and no upload to wait for, and on
  // a CPU device (PoCL) the mapped memory is the device memory itself; a GPU driver stages it.
  // The buffer is unmapped before this returns (enqueued: later commands of the queue see it),
  // also when `fill` throws.
  template <typename Fill>
  void write_mapped(cl::CommandQueue& queue, Fill&& fill) {
    if (count_ == 0) return;
    cl_int status = CL_SUCCESS;
    void* mapped = queue.enqueueMapBuffer(buffer_, CL_TRUE, CL_MAP_WRITE_INVALIDATE_REGION, 0,
                                          bytes(), nullptr, nullptr, &status);
    check(status, "clEnqueueMapBuffer");
    try {
      fill(std::span<T>(static_cast<T*>(mapped), count_));
    } catch (...) {
      queue.enqueueUnmapMemObject(buffer_, mapped);  // best effort: the fill's error wins
      throw;
    }
    check(queue.enqueueUnmapMemObject(buffer_, mapped), "clEnqueueUnmapMemObject");
  }

  // A blocking write of `count` copies of `value`, not clEnqueueFillBuffer: Oclgrind 21.10's
  // uninitialised-value check does not take a fill as initialising memory and then reports
  // every kernel that reads it, or later writes it and reads it back (docs/oclgrind.md). The
  // fills are small (a counter, the tests' sentinels), so the host copy costs nothing.
  void fill(cl::CommandQueue& queue, T value, size_t count = SIZE_MAX, size_t offset = 0) {
    if (count == SIZE_MAX) count = count_ - std::min(offset, count_);
    check_range(count, offset, "fill");
    if (count == 0) return;
    const std::vector<T> copies(count, value);
    write(queue, std::span<const T>(copies), offset);
  }

 private:
  void check_range(size_t count, size_t offset, const char* what) const {
    if (offset > count_ || count > count_ - offset)
      throw std::out_of_range(std::string("Buffer::") + what + " of " + std::to_string(count) +
                              " elements at " + std::to_string(offset) + " exceeds its " +
                              std::to_string(count_));
  }

  cl::Buffer buffer_;
  size_t count_ = 0;
};

}  // namespace cn3d::rt
