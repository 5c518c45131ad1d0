#include "runtime/lifetime_plan.h"

#include <algorithm>
#include <numeric>
#include <stdexcept>

namespace cn3d::rt {

size_t SharingPlan::total_bytes() const {
  return std::accumulate(slot_bytes.begin(), slot_bytes.end(), size_t{0});
}

SharingPlan plan_sharing(const std::vector<size_t>& bytes, const std::vector<Lifetime>& lifetimes) {
  if (bytes.size() != lifetimes.size())
    throw std::invalid_argument("plan_sharing: one lifetime per buffer");
  for (const Lifetime& life : lifetimes)
    if (life.first > life.last) throw std::invalid_argument("plan_sharing: lifetime ends first");
  std::vector<size_t> order(bytes.size());
  std::iota(order.begin(), order.end(), size_t{0});
  std::stable_sort(order.begin(), order.end(),
                   [&](size_t a, size_t b) { return bytes[a] > bytes[b]; });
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
