// Sparse 3D convolution (submanifold or strided, spec §2) as an output-stationary
// gather-GEMM: each work-item owns SITES_PER_ITEM consecutive output sites and BLOCKS_PER_ITEM
// blocks of eight output channels. For every kernel offset k (in order 0..KVOL-1) and every
// owned site whose neighbour table entry is active, it gathers the input row and multiplies it
// by the offset's weights [CIN][8*BLOCKS_PER_ITEM], accumulating in float8 (or float16: ACC_VEC, common.cl)
// registers. No two work-items write the same output and each output sums its terms in the
// fixed order (k, then input channel), so the result is deterministic without atomics.
//
// BatchNorm is folded into `weights` and `bias` on the host; LeakyReLU is applied at the end.
#include "common.cl"

#ifndef CIN  // input channels read per row
#define CIN 16
#endif
#ifndef IN_STRIDE  // floats per input row (>= CIN)
#define IN_STRIDE CIN
#endif
#ifndef COUT8  // output channel blocks per row (Cout padded to a multiple of 8)
#define COUT8 2
#endif
#ifndef KVOL  // kernel offsets per output (27 for 3x3x3, 3 for 3x1x1)
#define KVOL 27
#endif
#ifndef SITES_PER_ITEM  // output sites per work-item
#define SITES_PER_ITEM 16
#endif
#ifndef BLOCKS_PER_ITEM  // float8 output blocks per work-item; divides COUT8
#define BLOCKS_PER_ITEM COUT8
#endif
#ifndef PAIR_TILE  // 1: two sites share each weight load when both have the offset active
#define PAIR_TILE 1
#endif
// The kernel works in vectors of ACC_VEC output channels (common.cl; for 16, COUT8 and
// BLOCKS_PER_ITEM even): COUTV per row, VECS_PER_ITEM per work-item.
#define COUTV (COUT8 * 8 / ACC_VEC)
#define VECS_PER_ITEM (BLOCKS_PER_ITEM * 8 / ACC_VEC)

// Every loop over the work-item's channel blocks is unrolled, so the accumulators live in
// registers (PoCL/LLVM keeps a non-unrolled private array in memory).
#define FOR_BLOCKS(b) _Pragma("unroll") for (int b = 0; b < VECS_PER_ITEM; ++b)

// weights [KVOL][CIN][COUTV] acc_t, bias [COUTV] acc_t, in [n_in][IN_STRIDE],
// neighbors [n_out][KVOL] (input row or -1), out [n_out][COUTV] acc_t.
__kernel void sparse_conv(__global const float* in, __global const int* neighbors, const int n_out,
                          __global const acc_t* weights, __global const acc_t* bias,
                          __global acc_t* out) {
  const int first = (int)get_global_id(0) * SITES_PER_ITEM;
  const int cb = (int)get_global_id(1) * VECS_PER_ITEM;
  if (first >= n_out) return;
  const int count = min(SITES_PER_ITEM, n_out - first);
  __global acc_t* out_rows = out + (size_t)first * COUTV + cb;
  __global const int* nbr = neighbors + (size_t)first * KVOL;

  for (int s = 0; s < count; ++s)
    FOR_BLOCKS(b) out_rows[s * COUTV + b] = bias[cb + b];

  for (int k = 0; k < KVOL; ++k) {
    __global const acc_t* wk = weights + (size_t)k * CIN * COUTV + cb;
    int s = 0;
#if PAIR_TILE
    // Two sites at a time: each weight vector loaded once feeds two accumulators.
    for (; s + 1 < count; s += 2) {
      const int i0 = nbr[s * KVOL + k];
      const int i1 = nbr[(s + 1) * KVOL + k];
      if (i0 < 0 && i1 < 0) continue;
      if (i0 >= 0 && i1 >= 0) {
        __global const float* x0 = in + (size_t)i0 * IN_STRIDE;
        __global const float* x1 = in + (size_t)i1 * IN_STRIDE;
        acc_t a0[VECS_PER_ITEM], a1[VECS_PER_ITEM];
        FOR_BLOCKS(b) {
          a0[b] = out_rows[s * COUTV + b];
          a1[b] = out_rows[(s + 1) * COUTV + b];
        }
        for (int c = 0; c < CIN; ++c) {
          const acc_t v0 = (acc_t)(x0[c]);
          const acc_t v1 = (acc_t)(x1[c]);
          FOR_BLOCKS(b) {
            const acc_t w = wk[c * COUTV + b];
            a0[b] = fma(v0, w, a0[b]);
            a1[b] = fma(v1, w, a1[b]);
          }
        }
        FOR_BLOCKS(b) {
          out_rows[s * COUTV + b] = a0[b];
          out_rows[(s + 1) * COUTV + b] = a1[b];
        }
        continue;
      }
      const int t = i0 >= 0 ? s : s + 1;
      __global const float* x = in + (size_t)(i0 >= 0 ? i0 : i1) * IN_STRIDE;
      acc_t a[VECS_PER_ITEM];
      FOR_BLOCKS(b) a[b] = out_rows[t * COUTV + b];
      for (int c = 0; c < CIN; ++c) {
        const acc_t v = (acc_t)(x[c]);
        FOR_BLOCKS(b) a[b] = fma(v, wk[c * COUTV + b], a[b]);
      }
      FOR_BLOCKS(b) out_rows[t * COUTV + b] = a[b];
    }
#endif
    for (; s < count; ++s) {
      const int i = nbr[s * KVOL + k];
      if (i < 0) continue;
      __global const float* x = in + (size_t)i * IN_STRIDE;
      acc_t a[VECS_PER_ITEM];
      FOR_BLOCKS(b) a[b] = out_rows[s * COUTV + b];
      for (int c = 0; c < CIN; ++c) {
        const acc_t v = (acc_t)(x[c]);
        FOR_BLOCKS(b) a[b] = fma(v, wk[c * COUTV + b], a[b]);
      }
      FOR_BLOCKS(b) out_rows[s * COUTV + b] = a[b];
    }
  }

  for (int s = 0; s < count; ++s)
    FOR_BLOCKS(b)
      out_rows[s * COUTV + b] = leaky_relu_acc(out_rows[s * COUTV + b]);
}
