// The process's resident memory, for the soak's "memory stays flat" check.
#pragma once

#include <cstddef>

namespace cn3d {

// Resident set size in bytes (Linux: /proc/self/statm); 0 where the system does not say.
size_t resident_set_bytes();

}  // namespace cn3d
