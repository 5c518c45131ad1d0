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

// A head module's output value from its 1x1's float8 partial sums: the lanes summed in a fixed
// order, + bias, then the channel's activation (0 none, 1 sigmoid, 2 tanh, 3 sigmoid − 0.5: a
// centred sub-pixel offset, host/model/model_config.h XyOffset). Shared by the
// separate 1x1 pass (head.cl) and the fused one (winograd.cl), which must agree bit for bit.
inline float head_output(const float8 partial, const float bias, const int activation) {
  const float4 s4 = partial.lo + partial.hi;
  const float2 s2 = s4.lo + s4.hi;
  const float v = (s2.x + s2.y) + bias;
  return activation == 1   ? sigmoid(v)
         : activation == 2 ? tanh(v)
         : activation == 3 ? sigmoid(v) - 0.5f
                           : v;
}

// Accumulator vectors of ACC_VEC output channels: 8 (one channel block), or 16 (two adjacent
// blocks, for devices whose native float vector is 16 wide; docs/portability.md). The kernels
// that take it (-D ACC_VEC) lay their weights out so a vector's channels are adjacent, so each
// output sums the same terms in the same order at either width.
#ifndef ACC_VEC
#define ACC_VEC 8
#endif
#if ACC_VEC == 16
typedef float16 acc_t;
#define LOAD_ACC(i, p) vload16(i, p)
inline acc_t leaky_relu_acc(acc_t x) { return leaky_relu16(x); }
// Channel block h (0 .. ACC_BLOCKS - 1) of an accumulator vector.
inline float8 acc_block(const acc_t a, const int h) { return h == 0 ? a.lo : a.hi; }
#elif ACC_VEC == 8
typedef float8 acc_t;
#define LOAD_ACC(i, p) vload8(i, p)
inline acc_t leaky_relu_acc(acc_t x) { return leaky_relu8(x); }
inline float8 acc_block(const acc_t a, const int h) { return a; }
#else
#error "ACC_VEC must be 8 or 16"
#endif
#define ACC_BLOCKS (ACC_VEC / 8)  // channel blocks per accumulator vector

#endif  // CN3D_COMMON_CL
