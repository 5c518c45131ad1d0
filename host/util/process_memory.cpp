#include "host/util/process_memory.h"

#include <unistd.h>

#include <fstream>

namespace cn3d {

size_t resident_set_bytes() {
  std::ifstream statm("/proc/self/statm");
  size_t total_pages = 0, resident_pages = 0;
  if (!(statm >> total_pages >> resident_pages)) return 0;
  const long page = sysconf(_SC_PAGESIZE);
  return page > 0 ? resident_pages * static_cast<size_t>(page) : 0;
}

}  // namespace cn3d
