// Helpers shared by every kernel: included as `#include "common.cl"` (the host inlines it from
// the embedded copy; `-I kernels` does the same for an offline compile).
#ifndef CN3D_COMMON_CL
#define CN3D_COMMON_CL

// Slope of every LeakyReLU in CenterNet3D (spec §2, §3, §4).
#ifndef LEAKY_SLOPE
#define LEAKY_SLOPE 0.01f
#endif

inline float leaky_relu(float x) { return x > 0.0f ? x : x * LEAKY_SLOPE; }
inline float8 leaky_relu8(float8 x) { return select(x * LEAKY_SLOPE, x, x > (float8)(0.0f)); }
inline float16 leaky_relu16(float16 x) {
  return select(x * LEAKY_SLOPE, x, x > (float16)(0.0f));
}

inline float sigmoid(float x) { return 1.0f / (1.0f + exp(-x)); }

#endif  // CN3D_COMMON_CL
