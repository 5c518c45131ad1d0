// Launch-size helpers shared by the ops.
#pragma once

#include <cstddef>

namespace cn3d {

// Smallest multiple of `multiple` that is >= value (value 0 gives one multiple, since an
// NDRange of 0 is invalid).
inline size_t round_up(size_t value, size_t multiple) {
  if (value == 0) return multiple;
  return (value + multiple - 1) / multiple * multiple;
}

}  // namespace cn3d
