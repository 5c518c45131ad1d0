// Buffers that are never needed at the same time can share device memory. Given each planned
// buffer's size and the steps of a frame during which it is live, either
// - places every buffer at an offset in one pool such that buffers live at the same time never
//   overlap (plan_offsets: the pool comes close to the peak of live bytes), or
// - assigns every buffer to a slot, a whole allocation shared by buffers with disjoint
//   lifetimes (plan_sharing: more bytes, but each allocation only as large as its largest
//   buffer, for devices whose max allocation size is below the pool's).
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

struct OffsetPlan {
  std::vector<size_t> offset_of;  // per buffer, a multiple of the alignment
  size_t pool_bytes = 0;
};

// Greedy, largest buffer first: each buffer at the lowest aligned offset where it overlaps no
// placed buffer whose lifetime overlaps its own. Deterministic: ties keep the planning order.
OffsetPlan plan_offsets(const std::vector<size_t>& bytes, const std::vector<Lifetime>& lifetimes,
                        size_t alignment);

// The most bytes live at any one step: the least any sharing could reach.
size_t peak_live_bytes(const std::vector<size_t>& bytes, const std::vector<Lifetime>& lifetimes);

}  // namespace cn3d::rt
