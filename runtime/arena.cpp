#include "runtime/arena.h"

#include <algorithm>
#include <sstream>

namespace cn3d::rt {

void BufferArena::allocate(Context& context) {
  if (allocated_) throw std::logic_error("BufferArena::allocate called twice");
  // Refuse the whole plan up front rather than fail at some buffer of it (see Buffer<T>).
  std::string largest = report();
  for (size_t pos = 0, lines = 0; pos < largest.size(); ++pos)
    if (largest[pos] == '\n' && ++lines == 3) largest.resize(pos);
  for (char& c : largest)
    if (c == '\n') c = ';';
  context.check_fits(planned_bytes(), "device buffers (" + std::to_string(entries_.size()) +
                                          ", largest: " + largest + ")");
  for (Entry& entry : entries_) {
    // Buffer<char> does the size check against the device limit and counts the allocation.
    Buffer<char> raw(context, std::max<size_t>(entry.count * entry.element_bytes, 1));
    entry.buffer = raw.cl();
  }
  allocated_ = true;
}

size_t BufferArena::planned_bytes() const {
  size_t total = 0;
  for (const Entry& entry : entries_) total += entry.count * entry.element_bytes;
  return total;
}

std::string BufferArena::report() const {
  std::vector<const Entry*> sorted;
  for (const Entry& entry : entries_) sorted.push_back(&entry);
  std::stable_sort(sorted.begin(), sorted.end(), [](const Entry* a, const Entry* b) {
    return a->count * a->element_bytes > b->count * b->element_bytes;
  });
  std::ostringstream out;
  for (const Entry* entry : sorted)
    out << entry->name << ": " << entry->count * entry->element_bytes << " bytes\n";
  return out.str();
}

}  // namespace cn3d::rt
