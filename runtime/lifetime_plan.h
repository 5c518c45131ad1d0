// Buffers that are never needed at the same time can share device memory. Given each planned
// buffer's size and the steps of a frame during which it is live, assigns every buffer to a
// slot (one device allocation) such that buffers in one slot have disjoint lifetimes. Whole
// buffers share a slot, not offsets in one pool: each slot stays a separate allocation, under
// the device's max allocation size, with no sub-buffer alignment rules.
#pragma once

#include <cstddef>
#include <vector>

namespace cn3d::rt {

struct Lifetime {
  int first = 0;
  int last = 0;  // inclusive
  bool overlaps(const Lifetime& other) const { return first <= other.last && other.first <= last; }
};

struct SharingPlan {
  std::vector<size_t> slot_of;     // per buffer
  std::vector<size_t> slot_bytes;  // per slot: its largest buffer
  size_t total_bytes() const;
};

// Greedy, largest buffer first: each buffer goes to the smallest slot whose buffers' lifetimes
// all miss its own (that slot, made by a larger buffer, already holds it), or to a new slot.
// Deterministic: ties keep the planning order.
SharingPlan plan_sharing(const std::vector<size_t>& bytes, const std::vector<Lifetime>& lifetimes);

// The most bytes live at any one step: the least any sharing could reach.
size_t peak_live_bytes(const std::vector<size_t>& bytes, const std::vector<Lifetime>& lifetimes);

}  // namespace cn3d::rt
