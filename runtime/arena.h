// Plans every device buffer of a model once (name, type, element count), then allocates them
// together, so running a frame allocates nothing. Typical use: ops call plan() while being
// prepared, the owner calls allocate() once, ops fetch their buffers with get().
//
// Lifetimes: the owner may number the steps of a frame (begin_step before preparing the op of
// each step). A buffer planned in step s is live in s only; plan_output's buffers, which the
// next step reads, in s and s + 1. Buffers whose lifetimes miss each other share device memory
// (runtime/lifetime_plan.h): sub-buffers of one pool where the device allows an allocation that
// large, else whole allocations shared. So an op must write every element of a buffer it reads
// within the buffer's lifetime, never rely on what a previous step or frame left there. Buffers
// planned before any begin_step live for the whole frame and share nothing.
#pragma once

#include <climits>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "runtime/buffer.h"
#include "runtime/context.h"
#include "runtime/lifetime_plan.h"

namespace cn3d::rt {

template <typename T>
struct BufferId {
  size_t index = SIZE_MAX;
};

class BufferArena {
 public:
  template <typename T>
  BufferId<T> plan(std::string name, size_t count) {
    return BufferId<T>{add(std::move(name), count, sizeof(T), false)};
  }
  // A buffer the next step reads too (an op's result).
  template <typename T>
  BufferId<T> plan_output(std::string name, size_t count) {
    return BufferId<T>{add(std::move(name), count, sizeof(T), true)};
  }

  // Buffers planned from now on belong to `step` (any order: an owner may prepare the op of a
  // later step first).
  void begin_step(int step);
  // Every output planned (before or after this call) lives on to `last`: for dumps, which read
  // the ops' results after the frame.
  void keep_outputs_until(int last);
  // Off: every buffer gets its own allocation (the plan before lifetimes; for A/B tests).
  void set_sharing(bool on);
  // Shares through whole allocations (slots) rather than a pool larger than this (default: the
  // device's max allocation size); for tests of that path.
  void limit_pool(size_t bytes) { pool_limit_ = bytes; }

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
  // Bytes of all planned buffers, each on its own, and of the allocations made (0 before
  // allocate()).
  size_t planned_bytes() const;
  size_t allocated_bytes() const { return allocated_bytes_; }
  // One line per allocation, "bytes: name, name" (a pool: "pool of N bytes", then a line per
  // buffer with its offset and steps): for docs and --verbose output.
  std::string report() const;

 private:
  struct Entry {
    std::string name;
    size_t count;
    size_t element_bytes;
    bool output;
    Lifetime life;
    cl::Buffer buffer;
    size_t slot = 0;    // which allocation
    size_t offset = 0;  // in the pool
    size_t bytes() const { return count * element_bytes; }
  };
  size_t add(std::string name, size_t count, size_t element_bytes, bool output);
  // Sizes (at least 1 byte: OpenCL refuses empty buffers) and lifetimes as the planners take
  // them; without sharing every buffer is taken as live at all times.
  std::vector<size_t> sizes() const;
  std::vector<Lifetime> lifetimes() const;
  bool allocate_pool(Context& context);
  void allocate_slots(Context& context);

  std::vector<Entry> entries_;
  bool allocated_ = false;
  bool pooled_ = false;  // one pool of sub-buffers, else whole allocations (slots)
  std::vector<size_t> slot_bytes_;
  size_t allocated_bytes_ = 0;
  bool sharing_ = true;
  size_t pool_limit_ = SIZE_MAX;
  std::optional<int> step_;  // none: whole-frame lifetimes
  std::optional<int> outputs_until_;
};

}  // namespace cn3d::rt
