// Plans every device buffer of a model once (name, type, element count), then allocates them
// together, so running a frame allocates nothing. Typical use: ops call plan() while being
// prepared, the owner calls allocate() once, ops fetch their buffers with get().
#pragma once

#include <cstddef>
#include <stdexcept>
#include <string>
#include <vector>

#include "runtime/buffer.h"
#include "runtime/context.h"

namespace cn3d::rt {

template <typename T>
struct BufferId {
  size_t index = SIZE_MAX;
};

class BufferArena {
 public:
  template <typename T>
  BufferId<T> plan(std::string name, size_t count) {
    if (allocated_) throw std::logic_error("BufferArena::plan(" + name + ") after allocate()");
    entries_.push_back({std::move(name), count, sizeof(T), {}});
    return BufferId<T>{entries_.size() - 1};
  }

  // Allocates every planned buffer; a second call is an error.
  void allocate(Context& context);

  template <typename T>
  Buffer<T> get(BufferId<T> id) const {
    if (!allocated_) throw std::logic_error("BufferArena::get before allocate()");
    const Entry& entry = entries_.at(id.index);
    if (entry.element_bytes != sizeof(T))
      throw std::logic_error("BufferArena::get(" + entry.name + ") with the wrong element type");
    return Buffer<T>(entry.buffer, entry.count);
  }

  bool allocated() const { return allocated_; }
  size_t buffer_count() const { return entries_.size(); }
  size_t planned_bytes() const;
  // "name: bytes" per buffer, largest first: for docs and --verbose output.
  std::string report() const;

 private:
  struct Entry {
    std::string name;
    size_t count;
    size_t element_bytes;
    cl::Buffer buffer;
  };
  std::vector<Entry> entries_;
  bool allocated_ = false;
};

}  // namespace cn3d::rt
