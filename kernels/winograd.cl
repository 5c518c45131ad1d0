// Winograd F(2x2, 3x3) convolution, stride 1, pad 1, on CHW8 maps, in three passes:
//   winograd_input:  V[xi][cin_block][tile][8] = B^T d B for every 4x4 input patch d of a 2x2
//                    output tile (zero outside the map), eight channels at once as float8;
//   winograd_gemm:   M[xi] = U[xi] V[xi] for each of the 16 transform positions xi, a 1x1 conv
//                    over the tiles, register-tiled like kernels/conv2d.cl;
//   winograd_output: Y = A^T M A per tile, plus the folded bias/BatchNorm shift and LeakyReLU.
// 2.25x fewer multiplies than direct convolution, at the cost of the V and M round trips
// through memory. docs/conv2d.md has the measurements.
#include "common.cl"

#ifndef TILE_W
#define TILE_W 2
#endif
#ifndef OC_BLOCKS
#define OC_BLOCKS 4
#endif
#ifndef ACTIVATION
#define ACTIVATION 0
#endif

// Global (tiles_w, tiles_h, cin_blocks).
__kernel void winograd_input(__global const float* restrict input, __global float* restrict v,
                             const int height, const int width, const int cin_blocks) {
  const int tx = (int)get_global_id(0), ty = (int)get_global_id(1), cib = (int)get_global_id(2);
  const int tiles_w = (width + 1) / 2, tiles_h = (height + 1) / 2;
  if (tx >= tiles_w || ty >= tiles_h) return;
  __global const float* block = input + (size_t)cib * height * width * 8;
  float8 d[4][4];
  _Pragma("unroll") for (int i = 0; i < 4; ++i) {
    const int y = 2 * ty - 1 + i;
    _Pragma("unroll") for (int j = 0; j < 4; ++j) {
      const int x = 2 * tx - 1 + j;
      d[i][j] = (y >= 0 && y < height && x >= 0 && x < width)
                    ? vload8(0, block + ((size_t)y * width + x) * 8)
                    : (float8)(0.0f);
    }
  }
  float8 t[4][4];  // B^T d
  _Pragma("unroll") for (int j = 0; j < 4; ++j) {
    t[0][j] = d[0][j] - d[2][j];
    t[1][j] = d[1][j] + d[2][j];
    t[2][j] = d[2][j] - d[1][j];
    t[3][j] = d[1][j] - d[3][j];
  }
  const size_t tiles = (size_t)tiles_w * tiles_h;
  const size_t tile = (size_t)ty * tiles_w + tx;
  _Pragma("unroll") for (int i = 0; i < 4; ++i) {  // (B^T d) B
    const float8 r[4] = {t[i][0] - t[i][2], t[i][1] + t[i][2], t[i][2] - t[i][1],
                         t[i][1] - t[i][3]};
    _Pragma("unroll") for (int j = 0; j < 4; ++j) {
      const int xi = i * 4 + j;
      vstore8(r[j], 0, v + (((size_t)xi * cin_blocks + cib) * tiles + tile) * 8);
    }
  }
}

// M[xi][block][tile][8] = sum_ci U[xi][block][ci] V[xi][ci][tile] for the output groups
// group_offset .. group_offset + get_global_size(0) (one chunk: M holds m_blocks blocks, so its
// size is bounded however wide the conv). u: per xi, the 1x1 layout of kernels/conv2d.cl,
// [groups][cin_block][ci 0..7][OC_BLOCKS][8]. Global (groups in the chunk, ceil(tiles / TILE_W)
// rounded up to the local size, 16); consecutive work-groups are the groups of the same tiles,
// so V is read from memory about once per chunk.
__kernel void winograd_gemm(__global const float* restrict v, __global const float* restrict u,
                            __global float* restrict m, const int tiles, const int cin_blocks,
                            const int groups, const int group_offset, const int m_blocks) {
  const int gl = (int)get_global_id(0);  // group within this pass's chunk
  const int g = group_offset + gl;
  const int t0 = (int)get_global_id(1) * TILE_W;
  const int xi = (int)get_global_id(2);
  if (t0 >= tiles) return;
  float8 acc[TILE_W][OC_BLOCKS];
  _Pragma("unroll") for (int p = 0; p < TILE_W; ++p)
      _Pragma("unroll") for (int ob = 0; ob < OC_BLOCKS; ++ob) acc[p][ob] = (float8)(0.0f);
  __global const float* wp =
      u + ((size_t)xi * groups + g) * (size_t)cin_blocks * (8 * OC_BLOCKS * 8);
  __global const float* vp = v + ((size_t)xi * cin_blocks * tiles + t0) * 8;
  const bool full = t0 + TILE_W <= tiles;
  for (int cib = 0; cib < cin_blocks; ++cib) {
    _Pragma("unroll") for (int ci = 0; ci < 8; ++ci) {
      float8 w[OC_BLOCKS];
      _Pragma("unroll") for (int ob = 0; ob < OC_BLOCKS; ++ob) w[ob] =
          vload8(ci * OC_BLOCKS + ob, wp);
      _Pragma("unroll") for (int p = 0; p < TILE_W; ++p) {
        const float a = (full || t0 + p < tiles) ? vp[p * 8 + ci] : 0.0f;
        const float8 a8 = (float8)(a);
        _Pragma("unroll") for (int ob = 0; ob < OC_BLOCKS; ++ob) acc[p][ob] =
            fma(a8, w[ob], acc[p][ob]);
      }
    }
    wp += 8 * OC_BLOCKS * 8;
    vp += (size_t)tiles * 8;
  }
  _Pragma("unroll") for (int ob = 0; ob < OC_BLOCKS; ++ob) {
    __global float* out = m + (((size_t)xi * m_blocks + gl * OC_BLOCKS + ob) * tiles + t0) * 8;
    _Pragma("unroll") for (int p = 0; p < TILE_W; ++p) if (full || t0 + p < tiles)
        vstore8(acc[p][ob], p, out);
  }
}

// Output blocks block_offset .. block_offset + get_global_size(2) from one chunk of M
// ([16][m_blocks][tiles][8]). Global (tiles_w, tiles_h, output blocks in the chunk).
__kernel void winograd_output(__global const float* restrict m, __global const float* restrict shift,
                              __global float* restrict output, const int height, const int width,
                              const int m_blocks, const int block_offset) {
  const int tx = (int)get_global_id(0), ty = (int)get_global_id(1);
  const int local_block = (int)get_global_id(2), block = block_offset + local_block;
  const int tiles_w = (width + 1) / 2, tiles_h = (height + 1) / 2;
  if (tx >= tiles_w || ty >= tiles_h) return;
  const size_t tiles = (size_t)tiles_w * tiles_h;
  const size_t tile = (size_t)ty * tiles_w + tx;
  float8 q[4][4];
  _Pragma("unroll") for (int xi = 0; xi < 16; ++xi) q[xi / 4][xi % 4] =
      vload8(0, m + (((size_t)xi * m_blocks + local_block) * tiles + tile) * 8);
  float8 r[2][4];  // A^T M
  _Pragma("unroll") for (int j = 0; j < 4; ++j) {
    r[0][j] = q[0][j] + q[1][j] + q[2][j];
    r[1][j] = q[1][j] - q[2][j] - q[3][j];
  }
  const float8 s = vload8(block, shift);
  __global float* out = output + (size_t)block * height * width * 8;
  _Pragma("unroll") for (int i = 0; i < 2; ++i) {
    const int y = 2 * ty + i;
    float8 o[2] = {r[i][0] + r[i][1] + r[i][2], r[i][1] - r[i][2] - r[i][3]};  // (A^T M) A
    _Pragma("unroll") for (int j = 0; j < 2; ++j) {
      const int x = 2 * tx + j;
      if (y < height && x < width) {
        float8 val = o[j] + s;
#if ACTIVATION == 1
        val = leaky_relu8(val);
#endif
        vstore8(val, 0, out + ((size_t)y * width + x) * 8);
      }
    }
  }
}
