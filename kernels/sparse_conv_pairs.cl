// The per-offset pair-list alternative to kernels/sparse_conv.cl, kept only so that
// bench/sparse_encoder_bench can measure it against the neighbour table the encoder uses
// (docs/sparse-encoder.md): one launch per kernel offset k, each work-item takes
// SITES_PER_ITEM (input, output) pairs of that offset and adds in[i] * W[k] to out[o]. Within
// one offset every output appears at most once, and the offsets run in order on an in-order
// queue, so this is deterministic too; the outputs must hold the bias beforehand.
#ifndef CIN
#define CIN 16
#endif
#ifndef IN_STRIDE
#define IN_STRIDE CIN
#endif
#ifndef COUT8
#define COUT8 2
#endif
#ifndef SITES_PER_ITEM
#define SITES_PER_ITEM 16
#endif

#define FOR_BLOCKS(b) _Pragma("unroll") for (int b = 0; b < COUT8; ++b)

// pairs [n_pairs] (input row, output row) of one offset; wk [CIN][COUT8] float8 of that offset.
__kernel void sparse_conv_offset(__global const float* in, __global const int2* pairs,
                                 const int n_pairs, __global const float8* wk,
                                 __global float8* out) {
  const int first = (int)get_global_id(0) * SITES_PER_ITEM;
  if (first >= n_pairs) return;
  const int count = min(SITES_PER_ITEM, n_pairs - first);
  for (int s = 0; s < count; ++s) {
    const int2 pair = pairs[first + s];
    __global const float* x = in + (size_t)pair.x * IN_STRIDE;
    __global float8* o = out + (size_t)pair.y * COUT8;
    float8 a[COUT8];
    FOR_BLOCKS(b) a[b] = o[b];
    for (int c = 0; c < CIN; ++c) {
      const float8 v = (float8)(x[c]);
      FOR_BLOCKS(b) a[b] = fma(v, wk[c * COUT8 + b], a[b]);
    }
    FOR_BLOCKS(b) o[b] = a[b];
  }
}
