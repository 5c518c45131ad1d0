// ConvTranspose2d, kernel 2, stride 2, pad 0 (spec §3, backbone.deblocks.0.1) on CHW8 maps, with
// the folded BatchNorm shift and the optional LeakyReLU fused into the store. Each output pixel
// (2y + dy, 2x + dx) sees exactly one input pixel (y, x), through tap (dy, dx):
// out[co][2y+dy][2x+dx] = sum_ci in[ci][y][x] * W[ci][co][dy][dx]. One work-item computes one
// output row (fixed dy) for TILE_W input pixels x 2 taps dx x OC_BLOCKS x 8 output channels.
#include "common.cl"

#ifndef TILE_W
#define TILE_W 2
#endif
#ifndef OC_BLOCKS
#define OC_BLOCKS 2
#endif
#ifndef ACTIVATION
#define ACTIVATION 1
#endif
// Accumulators: ACC_VEC channels each (common.cl; OC_BLOCKS even for 16): a tap's blocks are
// adjacent in the packed weights, so one load takes a vector.
#if (OC_BLOCKS * 8) % ACC_VEC != 0
#error "OC_BLOCKS * 8 must be a multiple of ACC_VEC"
#endif
#define OC_VECS (OC_BLOCKS * 8 / ACC_VEC)

// input: CHW8 cin_blocks x height x width. weights: packed by the host as
// [group][dy][cin_block][ci 0..7][dx][OC_BLOCKS][8]. shift: [groups * OC_BLOCKS * 8].
// output: CHW8 cout_blocks x 2 height x 2 width. Global size: (ceil(width / TILE_W) rounded up
// to the local size, 2 height, groups).
__kernel void conv_transpose2d(__global const float* restrict input,
                               __global const float* restrict weights,
                               __global const float* restrict shift,
                               __global float* restrict output, const int height, const int width,
                               const int cin_blocks, const int cout_blocks) {
  const int x0 = (int)get_global_id(0) * TILE_W;
  const int yo = (int)get_global_id(1);
  const int g = (int)get_global_id(2);
  if (x0 >= width || yo >= 2 * height) return;
  const int y = yo >> 1, dy = yo & 1;

  acc_t acc[TILE_W][2][OC_VECS];
  _Pragma("unroll") for (int p = 0; p < TILE_W; ++p)
      _Pragma("unroll") for (int dx = 0; dx < 2; ++dx)
          _Pragma("unroll") for (int ov = 0; ov < OC_VECS; ++ov) acc[p][dx][ov] = (acc_t)(0.0f);

  const bool full = x0 + TILE_W <= width;
  const size_t plane = (size_t)height * (size_t)width * 8;
  __global const float* wp =
      weights + ((size_t)g * 2 + (size_t)dy) * (size_t)cin_blocks * (8 * 2 * OC_BLOCKS * 8);
  __global const float* px = input + ((size_t)y * width + x0) * 8;
  for (int cib = 0; cib < cin_blocks; ++cib) {
    _Pragma("unroll") for (int ci = 0; ci < 8; ++ci) {
      acc_t w[2][OC_VECS];
      _Pragma("unroll") for (int dx = 0; dx < 2; ++dx)
          _Pragma("unroll") for (int ov = 0; ov < OC_VECS; ++ov) w[dx][ov] =
              LOAD_ACC((ci * 2 + dx) * OC_VECS + ov, wp);
      _Pragma("unroll") for (int p = 0; p < TILE_W; ++p) {
        const float a = (full || x0 + p < width) ? px[p * 8 + ci] : 0.0f;
        const acc_t av = (acc_t)(a);
        _Pragma("unroll") for (int dx = 0; dx < 2; ++dx)
            _Pragma("unroll") for (int ov = 0; ov < OC_VECS; ++ov) acc[p][dx][ov] =
                fma(av, w[dx][ov], acc[p][dx][ov]);
      }
    }
    px += plane;
    wp += 8 * 2 * OC_BLOCKS * 8;
  }

  const int wo = 2 * width;
  _Pragma("unroll") for (int ov = 0; ov < OC_VECS; ++ov)
      _Pragma("unroll") for (int h = 0; h < ACC_BLOCKS; ++h) {
    const int block = g * OC_BLOCKS + ov * ACC_BLOCKS + h;
    if (block < cout_blocks) {
      const float8 s = vload8(block, shift);
      __global float* out = output + (((size_t)block * 2 * height + yo) * wo + 2 * x0) * 8;
      _Pragma("unroll") for (int p = 0; p < TILE_W; ++p) {
        if (x0 + p < width) {
          _Pragma("unroll") for (int dx = 0; dx < 2; ++dx) {
            float8 v = acc_block(acc[p][dx][ov], h) + s;
#if ACTIVATION == 1
            v = leaky_relu8(v);
#endif
            vstore8(v, 2 * p + dx, out);
          }
        }
      }
    }
  }
}
