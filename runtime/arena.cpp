#include "runtime/arena.h"

#include <algorithm>
#include <sstream>

namespace cn3d::rt {
namespace {

// Lifetime of a buffer planned before any step: the whole frame.
constexpr Lifetime kWholeFrame{INT_MIN, INT_MAX};

}  // namespace

size_t BufferArena::add(std::string name, size_t count, size_t element_bytes, bool output) {
  if (allocated_) throw std::logic_error("BufferArena::plan(" + name + ") after allocate()");
  Lifetime life = kWholeFrame;
  if (step_) life = {*step_, output ? std::max(*step_ + 1, outputs_until_.value_or(0)) : *step_};
  entries_.push_back({std::move(name), count, element_bytes, output, life, {}});
  return entries_.size() - 1;
}

void BufferArena::begin_step(int step) {
  if (allocated_) throw std::logic_error("BufferArena::begin_step after allocate()");
  step_ = step;
}

void BufferArena::keep_outputs_until(int last) {
  if (allocated_) throw std::logic_error("BufferArena::keep_outputs_until after allocate()");
  outputs_until_ = last;
  for (Entry& entry : entries_)
    if (entry.output && entry.life.last != INT_MAX)
      entry.life.last = std::max(entry.life.last, last);
}

void BufferArena::set_sharing(bool on) {
  if (allocated_) throw std::logic_error("BufferArena::set_sharing after allocate()");
  sharing_ = on;
}

SharingPlan BufferArena::sharing_plan() const {
  std::vector<size_t> bytes;
  std::vector<Lifetime> lives;
  for (size_t i = 0; i < entries_.size(); ++i) {
    // At least one byte: OpenCL refuses empty buffers.
    bytes.push_back(std::max<size_t>(entries_[i].bytes(), 1));
    // Without sharing, all are taken as live at once.
    lives.push_back(sharing_ ? entries_[i].life : kWholeFrame);
  }
  return plan_sharing(bytes, lives);
}

void BufferArena::allocate(Context& context) {
  if (allocated_) throw std::logic_error("BufferArena::allocate called twice");
  const SharingPlan plan = sharing_plan();
  // Refuse the whole plan up front rather than fail at some buffer of it (see Buffer<T>).
  std::string largest = report();
  for (size_t pos = 0, lines = 0; pos < largest.size(); ++pos)
    if (largest[pos] == '\n' && ++lines == 3) largest.resize(pos);
  for (char& c : largest)
    if (c == '\n') c = ';';
  context.check_fits(
      plan.total_bytes(),
      "device buffers (" + std::to_string(plan.slot_bytes.size()) + ", largest: " + largest + ")");
  std::vector<cl::Buffer> slots;
  for (const size_t bytes : plan.slot_bytes) {
    // Buffer<char> does the size check against the device limit and counts the allocation.
    slots.push_back(Buffer<char>(context, bytes).cl());
  }
  for (size_t i = 0; i < entries_.size(); ++i) entries_[i].buffer = slots[plan.slot_of[i]];
  allocated_ = true;
}

size_t BufferArena::planned_bytes() const {
  size_t total = 0;
  for (const Entry& entry : entries_) total += entry.bytes();
  return total;
}

std::string BufferArena::report() const {
  const SharingPlan plan = sharing_plan();
  std::vector<size_t> slots(plan.slot_bytes.size());
  for (size_t s = 0; s < slots.size(); ++s) slots[s] = s;
  std::stable_sort(slots.begin(), slots.end(),
                   [&](size_t a, size_t b) { return plan.slot_bytes[a] > plan.slot_bytes[b]; });
  std::ostringstream out;
  for (const size_t slot : slots) {
    out << plan.slot_bytes[slot] << " bytes:";
    const char* separator = " ";
    for (size_t i = 0; i < entries_.size(); ++i)
      if (plan.slot_of[i] == slot) {
        out << separator << entries_[i].name;
        separator = ", ";
      }
    out << "\n";
  }
  return out.str();
}

}  // namespace cn3d::rt
