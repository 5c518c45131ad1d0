#include "runtime/lifetime_plan.h"

#include <algorithm>
#include <numeric>
#include <stdexcept>

namespace cn3d::rt {

size_t SharingPlan::total_bytes() const {
  return std::accumulate(slot_bytes.begin(), slot_bytes.end(), size_t{0});
}

namespace {

// Buffer indices, largest first (ties in planning order), after checking the input.
std::vector<size_t> largest_first(const std::vector<size_t>& bytes,
                                  const std::vector<Lifetime>& lifetimes) {
  if (bytes.size() != lifetimes.size())
    throw std::invalid_argument("lifetime plan: one lifetime per buffer");
  for (const Lifetime& life : lifetimes)
    if (life.first > life.last) throw std::invalid_argument("lifetime plan: lifetime ends first");
  std::vector<size_t> order(bytes.size());
  std::iota(order.begin(), order.end(), size_t{0});
  std::stable_sort(order.begin(), order.end(),
                   [&](size_t a, size_t b) { return bytes[a] > bytes[b]; });
  return order;
}

}  // namespace

SharingPlan plan_sharing(const std::vector<size_t>& bytes, const std::vector<Lifetime>& lifetimes) {
  const std::vector<size_t> order = largest_first(bytes, lifetimes);
  SharingPlan plan;
  plan.slot_of.assign(bytes.size(), 0);
  std::vector<std::vector<size_t>> members;  // per slot
  for (const size_t buffer : order) {
    size_t best = SIZE_MAX;
    for (size_t slot = 0; slot < members.size(); ++slot) {
      const bool free = std::none_of(members[slot].begin(), members[slot].end(), [&](size_t m) {
        return lifetimes[m].overlaps(lifetimes[buffer]);
      });
      if (free && (best == SIZE_MAX || plan.slot_bytes[slot] < plan.slot_bytes[best])) best = slot;
    }
    if (best == SIZE_MAX) {
      best = members.size();
      members.emplace_back();
      plan.slot_bytes.push_back(bytes[buffer]);
    }
    members[best].push_back(buffer);
    plan.slot_of[buffer] = best;
  }
  return plan;
}

OffsetPlan plan_offsets(const std::vector<size_t>& bytes, const std::vector<Lifetime>& lifetimes,
                        size_t alignment) {
  if (alignment == 0) throw std::invalid_argument("plan_offsets: alignment 0");
  const std::vector<size_t> order = largest_first(bytes, lifetimes);
  OffsetPlan plan;
  plan.offset_of.assign(bytes.size(), 0);
  std::vector<size_t> placed;
  for (const size_t buffer : order) {
    // The placed buffers live at the same time as this one, by offset; take the first gap.
    std::vector<size_t> conflicts;
    for (const size_t other : placed)
      if (lifetimes[other].overlaps(lifetimes[buffer])) conflicts.push_back(other);
    std::stable_sort(conflicts.begin(), conflicts.end(),
                     [&](size_t a, size_t b) { return plan.offset_of[a] < plan.offset_of[b]; });
    size_t offset = 0;
    for (const size_t other : conflicts) {
      if (offset + bytes[buffer] <= plan.offset_of[other]) break;
      const size_t end = plan.offset_of[other] + bytes[other];
      offset = std::max(offset, (end + alignment - 1) / alignment * alignment);
    }
    plan.offset_of[buffer] = offset;
    plan.pool_bytes = std::max(plan.pool_bytes, offset + bytes[buffer]);
    placed.push_back(buffer);
  }
  return plan;
}

size_t peak_live_bytes(const std::vector<size_t>& bytes, const std::vector<Lifetime>& lifetimes) {
  size_t peak = 0;
  for (const Lifetime& at : lifetimes)
    for (const int step : {at.first, at.last}) {
      size_t live = 0;
      for (size_t i = 0; i < bytes.size(); ++i)
        if (lifetimes[i].first <= step && step <= lifetimes[i].last) live += bytes[i];
      peak = std::max(peak, live);
    }
  return peak;
}

}  // namespace cn3d::rt
