// Modulated deformable convolution (DCNv2, spec §3; mmcv ModulatedDeformConv2d semantics):
// 3x3 kernel, pad 1, stride 1, one deform group, with bias, folded BatchNorm and optional
// LeakyReLU fused.
//
// Layouts (docs/deform_conv2d.md):
//   input   CHW8 [CIN_BLOCKS][H][W][8]
//   offmask CHW8 [4][H][W][8]: the raw 27-channel offset-conv output (padded to 32);
//           channel 2t = dy, 2t+1 = dx of tap t = i*3 + j, channel 18 + t = mask logit.
//   weights [COUT_TILES][9 taps][CIN_BLOCKS*8 input channels][CO_TILE output channels]
//           (repacked once on the host; output channels past Cout are zero)
//   scale, shift [COUT_TILES*CO_TILE]: out = acc * scale + shift (bias and BN folded)
//   output  CHW8 [COUT_BLOCKS][H][W][8]
//
// For one sampling point the 4 bilinear corner weights (times the mask) and the 4 corner
// addresses are shared by every input channel, so the sample of 8 channels is 4 float8 loads
// and 4 float8 multiply-adds. Invalid corners get weight 0 and a clamped (valid) address, so
// the channel loop has no branches.
//
// Two schedules, chosen by STAGE_COLUMNS:
//   1 (CPU): a work-item owns PIX_TILE pixels of one row and every output channel. It first
//     samples the whole deformable "column" of its pixels (9 taps x Cin channels x PIX_TILE
//     pixels) into private memory, once, then runs a register-tiled GEMM over it:
//     PIX_SUB pixels x CO_TILE output channels of ACC_VEC-wide accumulators, weights streamed
//     along K = 9 * Cin, column values broadcast from private (L1) memory.
//   0 (GPU): a work-item owns PIX_SUB pixels x CO_TILE output channels and samples on the fly
//     (no private arrays); work-items of other output-channel tiles re-sample the same points
//     from cache.
// Accumulation order is fixed (taps, then input channels ascending), so results are
// deterministic.
#include "common.cl"

#ifndef CIN_BLOCKS
#define CIN_BLOCKS 16
#endif
#ifndef COUT_BLOCKS
#define COUT_BLOCKS 16
#endif
#ifndef CO_TILE
#define CO_TILE 16
#endif
#ifndef PIX_TILE
#define PIX_TILE 8
#endif
#ifndef PIX_SUB
#define PIX_SUB 4
#endif
#ifndef STAGE_COLUMNS
#define STAGE_COLUMNS 1
#endif
#ifndef TAPS_PER_BLOCK
#define TAPS_PER_BLOCK 9
#endif
#ifndef APPLY_LEAKY
#define APPLY_LEAKY 1
#endif
// Accumulators: ACC_VEC channels each (common.cl); the weights hold a tile's output channels
// contiguously.
#define CO_VECS (CO_TILE / ACC_VEC)
#define CO_BLOCKS (CO_TILE / 8)
#define CIN_PAD (CIN_BLOCKS * 8)
#define COUT_TILES ((COUT_BLOCKS + CO_BLOCKS - 1) / CO_BLOCKS)

#if CO_TILE % ACC_VEC != 0
#error "CO_TILE must be a multiple of ACC_VEC"
#endif
#if STAGE_COLUMNS && (PIX_TILE % PIX_SUB != 0)
#error "PIX_TILE must be a multiple of PIX_SUB"
#endif
#if 9 % TAPS_PER_BLOCK != 0
#error "TAPS_PER_BLOCK must divide 9"
#endif

// One sampling point: corner weights (mask and validity folded in) and float8 indices of the
// 4 corners (low/low, low/high, high/low, high/high) within one channel block's plane.
typedef struct {
  float4 weight;
  int4 index;
} Tap;

inline Tap make_tap(__global const float* offmask, const int plane, const int pixel,
                    const int t, const int y, const int x, const int H, const int W,
                    const bool pixel_valid) {
  // Channel c lies in block c >> 3, lane c & 7, and tap t in row i = t / 3, column t - 3i:
  // never a / and a % of the same value, which LLVM fuses through a `freeze` instruction that
  // Oclgrind's uninitialised-value check cannot execute (docs/oclgrind.md). t, c >= 0.
  const int c_dy = 2 * t, c_dx = 2 * t + 1, c_m = 18 + t;
  const int ti = t / 3, tj = t - 3 * ti;
  const float dy = offmask[((size_t)(c_dy >> 3) * plane + pixel) * 8 + (c_dy & 7)];
  const float dx = offmask[((size_t)(c_dx >> 3) * plane + pixel) * 8 + (c_dx & 7)];
  const float mask = sigmoid(offmask[((size_t)(c_m >> 3) * plane + pixel) * 8 + (c_m & 7)]);
  const float h = (float)(y - 1 + ti) + dy;
  const float w = (float)(x - 1 + tj) + dx;
  const bool inside = pixel_valid && h > -1.0f && h < (float)H && w > -1.0f && w < (float)W;
  // Clamped so that floor/convert stay defined for huge offsets; the weights are zero then.
  const float hc = clamp(h, -1.0f, (float)H);
  const float wc = clamp(w, -1.0f, (float)W);
  const float hf = floor(hc), wf = floor(wc);
  const int h_low = (int)hf, w_low = (int)wf;
  const int h_high = h_low + 1, w_high = w_low + 1;
  const float lh = hc - hf, lw = wc - wf;
  const float hh = 1.0f - lh, hw = 1.0f - lw;
  const float m = inside ? mask : 0.0f;
  const bool hl_ok = h_low >= 0, hh_ok = h_high <= H - 1;
  const bool wl_ok = w_low >= 0, wh_ok = w_high <= W - 1;
  Tap tap;
  tap.weight = (float4)((hl_ok && wl_ok) ? m * (hh * hw) : 0.0f,
                        (hl_ok && wh_ok) ? m * (hh * lw) : 0.0f,
                        (hh_ok && wl_ok) ? m * (lh * hw) : 0.0f,
                        (hh_ok && wh_ok) ? m * (lh * lw) : 0.0f);
  const int yl = clamp(h_low, 0, H - 1) * W, yh = clamp(h_high, 0, H - 1) * W;
  const int xl = clamp(w_low, 0, W - 1), xh = clamp(w_high, 0, W - 1);
  tap.index = (int4)(yl + xl, yl + xh, yh + xl, yh + xh);
  return tap;
}

// The masked bilinear sample of the 8 channels of one block (block_base: that block's plane).
inline float8 sample8(__global const float8* block_base, const Tap tap) {
  float8 s = tap.weight.s0 * block_base[tap.index.s0];
  s = fma((float8)(tap.weight.s1), block_base[tap.index.s1], s);
  s = fma((float8)(tap.weight.s2), block_base[tap.index.s2], s);
  s = fma((float8)(tap.weight.s3), block_base[tap.index.s3], s);
  return s;
}

inline float8 epilogue(const float8 acc, __global const float* scale,
                       __global const float* shift, const int channel) {
  const float8 r = fma(acc, vload8(0, scale + channel), vload8(0, shift + channel));
#if APPLY_LEAKY
  return leaky_relu8(r);
#else
  return r;
#endif
}

// The register tile is a local array acc_t acc[PIX_SUB][CO_VECS] of the kernel. The helpers
// below are macros, not functions: passing the array to a function made PoCL keep it in memory
// (a store after every multiply-add, ~4x slower); as macros it lives in registers.

// acc[p][v] += sum over the 8 input channels of one block: weights wk[lane][CO_TILE] times the
// column value ck[p * 8 + lane] (ck: private float pointer to PIX_SUB float8 of samples).
#define ACCUMULATE_BLOCK(acc, wk, ck)                                               \
  do {                                                                              \
    _Pragma("unroll") for (int lane_ = 0; lane_ < 8; ++lane_) {                     \
      acc_t wv_[CO_VECS];                                                           \
      _Pragma("unroll") for (int v_ = 0; v_ < CO_VECS; ++v_) wv_[v_] =              \
          LOAD_ACC(v_, (wk) + lane_ * CO_TILE);                                     \
      _Pragma("unroll") for (int p_ = 0; p_ < PIX_SUB; ++p_) {                      \
        const acc_t c_ = (acc_t)((ck)[p_ * 8 + lane_]);                             \
        _Pragma("unroll") for (int v_ = 0; v_ < CO_VECS; ++v_) acc[p_][v_] =        \
            fma(wv_[v_], c_, acc[p_][v_]);                                          \
      }                                                                             \
    }                                                                               \
  } while (0)

#define ZERO_TILE(acc)                                                      \
  do {                                                                      \
    _Pragma("unroll") for (int p_ = 0; p_ < PIX_SUB; ++p_)                  \
        _Pragma("unroll") for (int v_ = 0; v_ < CO_VECS; ++v_) acc[p_][v_] = \
            (acc_t)(0.0f);                                                  \
  } while (0)

// Epilogue and store of the tile at pixels (y, x0 .. x0 + PIX_SUB - 1), output-channel tile ct;
// pixels past the row and blocks past COUT_BLOCKS are skipped.
#define STORE_TILE(acc, ct, y, x0)                                                     \
  do {                                                                                 \
    _Pragma("unroll") for (int p_ = 0; p_ < PIX_SUB; ++p_) {                           \
      const int x_ = (x0) + p_;                                                        \
      if (x_ >= W) continue;                                                           \
      _Pragma("unroll") for (int v_ = 0; v_ < CO_VECS; ++v_)                           \
          _Pragma("unroll") for (int h_ = 0; h_ < ACC_BLOCKS; ++h_) {                  \
        const int ob_ = (ct) * CO_BLOCKS + v_ * ACC_BLOCKS + h_;                       \
        if (ob_ >= COUT_BLOCKS) continue;                                              \
        vstore8(epilogue(acc_block(acc[p_][v_], h_), scale, shift, ob_ * 8),           \
                ((size_t)ob_ * H + (y)) * W + x_, output);                             \
      }                                                                                \
    }                                                                                  \
  } while (0)

#if STAGE_COLUMNS

// global (ceil(W / PIX_TILE), H)
__kernel void deform_conv2d_3x3(__global const float* input, __global const float* offmask,
                                __global const float* weights, __global const float* scale,
                                __global const float* shift, __global float* output,
                                const int H, const int W) {
  const int x0 = (int)get_global_id(0) * PIX_TILE;
  const int y = (int)get_global_id(1);
  if (y >= H || x0 >= W) return;
  const int plane = H * W;
  __global const float8* in8 = (__global const float8*)input;

  // Phase 1: the masked, sampled column of every tap, input channel and pixel of the tile.
  // col[(t * CIN_BLOCKS + cb) * PIX_TILE + p] holds input channels cb*8..cb*8+7.
  float8 col[9 * CIN_BLOCKS * PIX_TILE];
  for (int p = 0; p < PIX_TILE; ++p) {
    const int x = x0 + p;
    const bool pixel_valid = x < W;
    const int pixel = y * W + min(x, W - 1);
    for (int t = 0; t < 9; ++t) {
      const Tap tap = make_tap(offmask, plane, pixel, t, y, x, H, W, pixel_valid);
      for (int cb = 0; cb < CIN_BLOCKS; ++cb)
        col[(t * CIN_BLOCKS + cb) * PIX_TILE + p] = sample8(in8 + (size_t)cb * plane, tap);
    }
  }

  // Phase 2: GEMM of the packed weights with the column, PIX_SUB x CO_TILE at a time. K is
  // blocked by TAPS_PER_BLOCK taps so that one block of weights (TAPS_PER_BLOCK * Cin * CO_TILE
  // floats) stays in L1 while every pixel sub-tile uses it; partial sums wait in `part`.
  for (int ct = 0; ct < COUT_TILES; ++ct) {
    __global const float* wt = weights + (size_t)ct * 9 * CIN_PAD * CO_TILE;
#if TAPS_PER_BLOCK < 9
    acc_t part[PIX_TILE / PIX_SUB][PIX_SUB][CO_VECS];
#endif
    for (int t0 = 0; t0 < 9; t0 += TAPS_PER_BLOCK) {
      for (int ps = 0; ps < PIX_TILE; ps += PIX_SUB) {
        acc_t acc[PIX_SUB][CO_VECS];
#if TAPS_PER_BLOCK < 9
        if (t0 == 0) {
          ZERO_TILE(acc);
        } else {
#pragma unroll
          for (int p = 0; p < PIX_SUB; ++p)
#pragma unroll
            for (int v = 0; v < CO_VECS; ++v) acc[p][v] = part[ps / PIX_SUB][p][v];
        }
#else
        ZERO_TILE(acc);
#endif
        for (int k = t0 * CIN_BLOCKS; k < (t0 + TAPS_PER_BLOCK) * CIN_BLOCKS; ++k) {
          __global const float* wk = wt + (size_t)k * 8 * CO_TILE;
          const float* ck = (const float*)(col + k * PIX_TILE + ps);
          ACCUMULATE_BLOCK(acc, wk, ck);
        }
        if (t0 + TAPS_PER_BLOCK >= 9) {
          STORE_TILE(acc, ct, y, x0 + ps);
        } else {
#if TAPS_PER_BLOCK < 9
#pragma unroll
          for (int p = 0; p < PIX_SUB; ++p)
#pragma unroll
            for (int v = 0; v < CO_VECS; ++v) part[ps / PIX_SUB][p][v] = acc[p][v];
#endif
        }
      }
    }
  }
}

#else  // !STAGE_COLUMNS

// global (ceil(W / PIX_SUB), H, COUT_TILES)
__kernel void deform_conv2d_3x3(__global const float* input, __global const float* offmask,
                                __global const float* weights, __global const float* scale,
                                __global const float* shift, __global float* output,
                                const int H, const int W) {
  const int x0 = (int)get_global_id(0) * PIX_SUB;
  const int y = (int)get_global_id(1);
  const int ct = (int)get_global_id(2);
  if (y >= H || x0 >= W || ct >= COUT_TILES) return;
  const int plane = H * W;
  __global const float8* in8 = (__global const float8*)input;
  __global const float* wt = weights + (size_t)ct * 9 * CIN_PAD * CO_TILE;

  acc_t acc[PIX_SUB][CO_VECS];
  ZERO_TILE(acc);
  for (int t = 0; t < 9; ++t) {
    Tap taps[PIX_SUB];
#pragma unroll
    for (int p = 0; p < PIX_SUB; ++p) {
      const int x = x0 + p;
      taps[p] = make_tap(offmask, plane, y * W + min(x, W - 1), t, y, x, H, W, x < W);
    }
    for (int cb = 0; cb < CIN_BLOCKS; ++cb) {
      float8 s[PIX_SUB];
#pragma unroll
      for (int p = 0; p < PIX_SUB; ++p) s[p] = sample8(in8 + (size_t)cb * plane, taps[p]);
      __global const float* wk = wt + (size_t)(t * CIN_BLOCKS + cb) * 8 * CO_TILE;
      const float* ck = (const float*)s;
      ACCUMULATE_BLOCK(acc, wk, ck);
    }
  }
  STORE_TILE(acc, ct, y, x0);
}

#endif  // STAGE_COLUMNS
