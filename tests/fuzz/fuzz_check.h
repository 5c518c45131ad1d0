// What the fuzz targets share: an invariant check that stops the run (libFuzzer then saves the
// input as a crash) with a message saying which property failed.
#pragma once

#include <cstdio>
#include <cstdlib>

namespace cn3d::fuzz {

inline void check(bool condition, const char* what) {
  if (condition) return;
  std::fprintf(stderr, "fuzz invariant violated: %s\n", what);
  std::abort();
}

}  // namespace cn3d::fuzz
