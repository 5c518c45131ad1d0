#include "runtime/arena.h"

#include <algorithm>
#include <climits>
#include <sstream>

#include "runtime/error.h"

namespace cn3d::rt {
namespace {

// Lifetime of a buffer planned before any step: the whole frame.
constexpr Lifetime kWholeFrame{INT_MIN, INT_MAX};

// Whole-frame buffers keep an allocation each; the others share the pool.
bool whole_frame(const Lifetime& life) { return life.first == kWholeFrame.first; }

}  // namespace

size_t BufferArena::add(std::string name, size_t count, size_t element_bytes, bool output) {
  if (allocated_) throw std::logic_error("BufferArena::plan(" + name + ") after allocate()");
  Lifetime life = kWholeFrame;
  if (step_) {
    life = {*step_, *step_};
    if (output) life.last = std::max(*step_ + 1, outputs_until_.value_or(*step_ + 1));
  }
  entries_.push_back({std::move(name), count, element_bytes, output, life, {}, 0, 0});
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

std::vector<size_t> BufferArena::sizes() const {
  std::vector<size_t> bytes;
  for (const Entry& entry : entries_) bytes.push_back(std::max<size_t>(entry.bytes(), 1));
  return bytes;
}

std::vector<Lifetime> BufferArena::lifetimes() const {
  std::vector<Lifetime> lives;
  for (const Entry& entry : entries_) lives.push_back(sharing_ ? entry.life : kWholeFrame);
  return lives;
}

void BufferArena::allocate(Context& context) {
  if (allocated_) throw std::logic_error("BufferArena::allocate called twice");
  if (!(sharing_ && allocate_pool(context))) allocate_slots(context);
  allocated_ = true;
}

bool BufferArena::allocate_pool(Context& context) {
  // The buffers of steps go in the pool; whole-frame ones keep an allocation each.
  std::vector<size_t> stepped, bytes;
  std::vector<Lifetime> lives;
  size_t whole_frame_bytes = 0;
  const std::vector<size_t> all_bytes = sizes();
  for (size_t i = 0; i < entries_.size(); ++i) {
    if (whole_frame(entries_[i].life)) {
      whole_frame_bytes += all_bytes[i];
      continue;
    }
    stepped.push_back(i);
    bytes.push_back(all_bytes[i]);
    lives.push_back(entries_[i].life);
  }
  if (stepped.empty()) return false;
  // Sub-buffer origins must be multiples of the device's base address alignment (in bits).
  cl_uint align_bits = 0;
  check(context.device().device.getInfo(CL_DEVICE_MEM_BASE_ADDR_ALIGN, &align_bits),
        "clGetDeviceInfo(CL_DEVICE_MEM_BASE_ADDR_ALIGN)");
  const size_t alignment = std::max<size_t>(256, align_bits / 8);
  const OffsetPlan plan = plan_offsets(bytes, lives, alignment);
  // Too large for one allocation (or for the kernels' int indices): whole allocations instead.
  if (plan.pool_bytes > std::min<size_t>(pool_limit_, context.device().max_allocation_bytes) ||
      plan.pool_bytes / 4 > static_cast<size_t>(INT_MAX))
    return false;
  // Refuse the whole plan up front rather than fail at some buffer of it (see Buffer<T>).
  context.check_fits(plan.pool_bytes + whole_frame_bytes,
                     "device buffers (a pool for " + std::to_string(stepped.size()) + " and " +
                         std::to_string(entries_.size() - stepped.size()) + " more)");
  cl::Buffer pool = Buffer<char>(context, plan.pool_bytes).cl();
  slot_bytes_ = {plan.pool_bytes};
  for (size_t k = 0; k < stepped.size(); ++k) {
    Entry& entry = entries_[stepped[k]];
    const cl_buffer_region region{plan.offset_of[k], bytes[k]};
    cl_int status = CL_SUCCESS;
    entry.buffer =
        pool.createSubBuffer(CL_MEM_READ_WRITE, CL_BUFFER_CREATE_TYPE_REGION, &region, &status);
    check(status, ("clCreateSubBuffer(" + entry.name + ")").c_str());
    entry.offset = plan.offset_of[k];
  }
  for (size_t i = 0; i < entries_.size(); ++i)
    if (whole_frame(entries_[i].life)) {
      entries_[i].slot = slot_bytes_.size();
      entries_[i].buffer = Buffer<char>(context, all_bytes[i]).cl();
      slot_bytes_.push_back(all_bytes[i]);
    }
  pooled_ = true;
  allocated_bytes_ = plan.pool_bytes + whole_frame_bytes;
  return true;
}

void BufferArena::allocate_slots(Context& context) {
  const SharingPlan plan = plan_sharing(sizes(), lifetimes());
  // Refuse the whole plan up front, naming its largest buffers.
  std::vector<const Entry*> sorted;
  for (const Entry& entry : entries_) sorted.push_back(&entry);
  std::stable_sort(sorted.begin(), sorted.end(),
                   [](const Entry* a, const Entry* b) { return a->bytes() > b->bytes(); });
  std::string largest;
  for (size_t i = 0; i < std::min<size_t>(3, sorted.size()); ++i)
    largest +=
        (i ? "; " : "") + sorted[i]->name + ": " + std::to_string(sorted[i]->bytes()) + " bytes";
  context.check_fits(
      plan.total_bytes(),
      "device buffers (" + std::to_string(plan.slot_bytes.size()) + ", largest: " + largest + ")");
  std::vector<cl::Buffer> slots;
  for (const size_t bytes : plan.slot_bytes) {
    // Buffer<char> does the size check against the device limit and counts the allocation.
    slots.push_back(Buffer<char>(context, bytes).cl());
  }
  for (size_t i = 0; i < entries_.size(); ++i) {
    entries_[i].slot = plan.slot_of[i];
    entries_[i].buffer = slots[plan.slot_of[i]];
  }
  slot_bytes_ = plan.slot_bytes;
  allocated_bytes_ = plan.total_bytes();
}

size_t BufferArena::planned_bytes() const {
  size_t total = 0;
  for (const Entry& entry : entries_) total += entry.bytes();
  return total;
}

std::string BufferArena::report() const {
  if (!allocated_) return "not allocated\n";
  std::ostringstream out;
  const auto steps = [](const Lifetime& life) {
    if (whole_frame(life)) return std::string("whole frame");
    return "steps " + std::to_string(life.first) + "-" + std::to_string(life.last);
  };
  if (pooled_) {
    std::vector<const Entry*> sorted;
    for (const Entry& entry : entries_)
      if (!whole_frame(entry.life)) sorted.push_back(&entry);
    std::stable_sort(sorted.begin(), sorted.end(),
                     [](const Entry* a, const Entry* b) { return a->offset < b->offset; });
    out << "pool of " << slot_bytes_[0] << " bytes:\n";
    for (const Entry* entry : sorted)
      out << "  " << entry->bytes() << " bytes: " << entry->name << " at " << entry->offset << " ("
          << steps(entry->life) << ")\n";
    for (const Entry& entry : entries_)
      if (whole_frame(entry.life))
        out << slot_bytes_[entry.slot] << " bytes: " << entry.name << " (whole frame)\n";
    return out.str();
  }
  std::vector<size_t> slots(slot_bytes_.size());
  for (size_t slot = 0; slot < slots.size(); ++slot) slots[slot] = slot;
  std::stable_sort(slots.begin(), slots.end(),
                   [&](size_t a, size_t b) { return slot_bytes_[a] > slot_bytes_[b]; });
  for (const size_t slot : slots) {
    out << slot_bytes_[slot] << " bytes:";
    const char* separator = " ";
    for (const Entry& entry : entries_)
      if (entry.slot == slot) {
        out << separator << entry.name;
        separator = ", ";
      }
    out << "\n";
  }
  return out.str();
}

}  // namespace cn3d::rt
