// Dense 2D convolution, stride 1, zero padding KSIZE / 2 (3x3 pad 1 or 1x1 pad 0), on CHW8 maps
// ([C/8][H][W][8], host/ops/feature_map.h), with the bias / folded BatchNorm shift and the
// optional LeakyReLU fused into the store. Direct convolution, register-tiled: one work-item
// computes TILE_W neighbouring output pixels of one row times OC_BLOCKS x 8 output channels as
// TILE_W * OC_BLOCKS float8 accumulators. Each step of the reduction broadcasts one input value
// per pixel and loads OC_BLOCKS float8 weight vectors, then issues TILE_W * OC_BLOCKS FMAs.
// docs/conv2d.md explains the choice (vs implicit GEMM and Winograd) and the measurements.
#include "common.cl"

#ifndef KSIZE
#define KSIZE 3
#endif
// Output pixels along W per work-item.
#ifndef TILE_W
#define TILE_W 4
#endif
// Output channel blocks of 8 per work-item.
#ifndef OC_BLOCKS
#define OC_BLOCKS 2
#endif
// 0: none, 1: LeakyReLU(LEAKY_SLOPE).
#ifndef ACTIVATION
#define ACTIVATION 0
#endif

#define PAD (KSIZE / 2)
// Floats of packed weights per (input channel block, kernel row).
#define W_ROW (KSIZE * 8 * OC_BLOCKS * 8)

// One kernel row (KSIZE taps) of one input channel block. INTERIOR: every input pixel the tile
// reads lies inside the row, so no bounds checks (the common case); else out-of-range pixels
// read as zero. Each output accumulates taps in the fixed order (cib, ky, kx, ci).
#define CONV_ROW(INTERIOR)                                                                \
  _Pragma("unroll 1") for (int kx = 0; kx < KSIZE; ++kx) {                                \
    __global const float* px = row + (x0 + kx - PAD) * 8;                                 \
    __global const float* wk = wp + kx * (8 * OC_BLOCKS * 8);                             \
    _Pragma("unroll") for (int ci = 0; ci < 8; ++ci) {                                    \
      float8 w[OC_BLOCKS];                                                                \
      _Pragma("unroll") for (int ob = 0; ob < OC_BLOCKS; ++ob) w[ob] =                    \
          vload8(ci * OC_BLOCKS + ob, wk);                                                \
      _Pragma("unroll") for (int p = 0; p < TILE_W; ++p) {                                \
        const int ix = x0 + p + kx - PAD;                                                 \
        const float a = (INTERIOR || (ix >= 0 && ix < width)) ? px[p * 8 + ci] : 0.0f;    \
        const float8 a8 = (float8)(a);                                                    \
        _Pragma("unroll") for (int ob = 0; ob < OC_BLOCKS; ++ob) acc[p][ob] =             \
            fma(a8, w[ob], acc[p][ob]);                                                   \
      }                                                                                   \
    }                                                                                     \
  }

// input: CHW8, cin_blocks x height x width. weights: packed by the host as
// [group][cin_block][ky][kx][ci 0..7][OC_BLOCKS][8] (group = OC_BLOCKS output blocks), with
// zeros for padding channels. shift: [groups * OC_BLOCKS * 8] (bias and BatchNorm folded).
// output: CHW8, cout_blocks x height x width. Global size: (ceil(width / TILE_W) rounded up to
// the local size, height, groups).
__kernel void conv2d(__global const float* restrict input, __global const float* restrict weights,
                     __global const float* restrict shift, __global float* restrict output,
                     const int height, const int width, const int cin_blocks,
                     const int cout_blocks) {
  const int x0 = (int)get_global_id(0) * TILE_W;
  const int y = (int)get_global_id(1);
  const int g = (int)get_global_id(2);
  if (x0 >= width || y >= height) return;

  float8 acc[TILE_W][OC_BLOCKS];
  _Pragma("unroll") for (int p = 0; p < TILE_W; ++p)
      _Pragma("unroll") for (int ob = 0; ob < OC_BLOCKS; ++ob) acc[p][ob] = (float8)(0.0f);

  const bool interior = x0 >= PAD && x0 + TILE_W + PAD <= width;
  const size_t plane = (size_t)height * (size_t)width * 8;
  __global const float* wp = weights + (size_t)g * (size_t)cin_blocks * (KSIZE * W_ROW);
  for (int cib = 0; cib < cin_blocks; ++cib) {
    __global const float* block = input + (size_t)cib * plane;
    for (int ky = 0; ky < KSIZE; ++ky) {
      const int iy = y + ky - PAD;
      if (iy >= 0 && iy < height) {
        __global const float* row = block + (size_t)iy * (size_t)width * 8;
        if (interior) {
          CONV_ROW(1)
        } else {
          CONV_ROW(0)
        }
      }
      wp += W_ROW;
    }
  }

  _Pragma("unroll") for (int ob = 0; ob < OC_BLOCKS; ++ob) {
    const int block = g * OC_BLOCKS + ob;
    if (block < cout_blocks) {
      const float8 s = vload8(block, shift);
      __global float* out = output + (((size_t)block * height + y) * width + x0) * 8;
      _Pragma("unroll") for (int p = 0; p < TILE_W; ++p) {
        if (x0 + p < width) {
          float8 v = acc[p][ob] + s;
#if ACTIVATION == 1
          v = leaky_relu8(v);
#endif
          vstore8(v, p, out);
        }
      }
    }
  }
}
