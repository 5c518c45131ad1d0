// Winograd F(m x m, 3x3) convolution, stride 1, pad 1, on CHW8 maps, for output tiles of
// WINO_M = 2, 4 or 6 pixels a side (alpha = WINO_M + 2 input pixels, WINO_XI = alpha^2 transform
// positions), in three passes:
//   winograd_input:  V[xi][cin_block][tile][8] = B^T d B for every alpha x alpha input patch d
//                    of an m x m output tile (zero outside the map), eight channels at once;
//   winograd_gemm:   M[xi] = U[xi] V[xi] for each transform position xi, a 1x1 conv over the
//                    tiles, register-tiled like kernels/conv2d.cl;
//   winograd_output: Y = A^T M A per tile, plus the folded bias/BatchNorm shift and LeakyReLU.
// F(2,3) does 2.25x, F(4,3) 4x and F(6,3) 5.06x fewer multiplies than direct convolution; the
// larger tiles' transform constants cost accuracy (docs/conv2d.md has each measured). The transforms are the
// standard Lavin & Gray matrices, written out so every 0 and 1 folds away.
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
#ifndef WINO_M
#define WINO_M 2
#endif
#ifndef HEAD_EPILOGUE
#define HEAD_EPILOGUE 0  // 1: also the head's fused epilogue kernels (end of this file)
#endif
#define WINO_A (WINO_M + 2)
#define WINO_XI (WINO_A * WINO_A)

#if WINO_M == 2
// r = B^T d for one column (or row) of alpha = 4 values.
inline void input_transform(const float8 d[4], float8 r[4]) {
  r[0] = d[0] - d[2];
  r[1] = d[1] + d[2];
  r[2] = d[2] - d[1];
  r[3] = d[1] - d[3];
}
// r = A^T q for one column (or row): 4 values in, 2 out.
inline void output_transform(const float8 q[4], float8 r[2]) {
  r[0] = q[0] + q[1] + q[2];
  r[1] = q[1] - q[2] - q[3];
}
#elif WINO_M == 4
inline void input_transform(const float8 d[6], float8 r[6]) {
  r[0] = fma((float8)(4.0f), d[0], fma((float8)(-5.0f), d[2], d[4]));
  r[1] = fma((float8)(-4.0f), d[1] + d[2], d[3] + d[4]);
  r[2] = fma((float8)(4.0f), d[1] - d[2], d[4] - d[3]);
  r[3] = fma((float8)(2.0f), d[3] - d[1], d[4] - d[2]);
  r[4] = fma((float8)(2.0f), d[1] - d[3], d[4] - d[2]);
  r[5] = fma((float8)(4.0f), d[1], fma((float8)(-5.0f), d[3], d[5]));
}
inline void output_transform(const float8 q[6], float8 r[4]) {
  const float8 a = q[1] + q[2], b = q[1] - q[2], c = q[3] + q[4], e = q[3] - q[4];
  r[0] = q[0] + a + c;
  r[1] = fma((float8)(2.0f), e, b);
  r[2] = fma((float8)(4.0f), c, a);
  r[3] = fma((float8)(8.0f), e, b) + q[5];
}
#elif WINO_M == 6
// Interpolation points 0, +-1, +-2, +-1/2 and infinity (the usual F(6,3) set), factored into
// the even and odd halves so each pair of rows shares its sums.
inline void input_transform(const float8 d[8], float8 r[8]) {
  r[0] = fma((float8)(5.25f), d[4] - d[2], d[0] - d[6]);
  r[7] = fma((float8)(5.25f), d[3] - d[5], d[7] - d[1]);
  float8 a = fma((float8)(-4.25f), d[4], d[2] + d[6]);
  float8 b = fma((float8)(-4.25f), d[3], d[1] + d[5]);
  r[1] = a + b;
  r[2] = a - b;
  a = fma((float8)(0.25f), d[2], fma((float8)(-1.25f), d[4], d[6]));
  b = fma((float8)(0.5f), d[1], fma((float8)(-2.5f), d[3], (float8)(2.0f) * d[5]));
  r[3] = a + b;
  r[4] = a - b;
  a = fma((float8)(4.0f), d[2], fma((float8)(-5.0f), d[4], d[6]));
  b = fma((float8)(2.0f), d[1], fma((float8)(-2.5f), d[3], (float8)(0.5f) * d[5]));
  r[5] = a + b;
  r[6] = a - b;
}
inline void output_transform(const float8 q[8], float8 r[6]) {
  const float8 a = q[1] + q[2], b = q[1] - q[2], c = q[3] + q[4], e = q[3] - q[4];
  const float8 f = q[5] + q[6], h = q[5] - q[6];
  r[0] = q[0] + a + c + f;
  r[1] = fma((float8)(2.0f), e, fma((float8)(0.5f), h, b));
  r[2] = fma((float8)(4.0f), c, fma((float8)(0.25f), f, a));
  r[3] = fma((float8)(8.0f), e, fma((float8)(0.125f), h, b));
  r[4] = fma((float8)(16.0f), c, fma((float8)(0.0625f), f, a));
  r[5] = fma((float8)(32.0f), e, fma((float8)(0.03125f), h, b)) + q[7];
}
#else
#error "WINO_M must be 2, 4 or 6"
#endif

// The tile rows band_row0 .. band_row0 + band_rows - 1 of the map (one band: V holds only its
// tiles, numbered from the band's first). Global (tiles_w, band_rows, cin_blocks).
__kernel void winograd_input(__global const float* restrict input, __global float* restrict v,
                             const int height, const int width, const int cin_blocks,
                             const int band_row0, const int band_rows) {
  const int tx = (int)get_global_id(0), band_ty = (int)get_global_id(1);
  const int cib = (int)get_global_id(2), ty = band_row0 + band_ty;
  const int tiles_w = (width + WINO_M - 1) / WINO_M;
  if (tx >= tiles_w || band_ty >= band_rows) return;
  __global const float* block = input + (size_t)cib * height * width * 8;
  float8 t[WINO_A][WINO_A];  // t[i][j] = (B^T d)[i][j], one input column j at a time
  _Pragma("unroll") for (int j = 0; j < WINO_A; ++j) {
    const int x = WINO_M * tx - 1 + j;
    float8 column[WINO_A], r[WINO_A];
    _Pragma("unroll") for (int i = 0; i < WINO_A; ++i) {
      const int y = WINO_M * ty - 1 + i;
      column[i] = (y >= 0 && y < height && x >= 0 && x < width)
                      ? vload8(0, block + ((size_t)y * width + x) * 8)
                      : (float8)(0.0f);
    }
    input_transform(column, r);
    _Pragma("unroll") for (int i = 0; i < WINO_A; ++i) t[i][j] = r[i];
  }
  const size_t tiles = (size_t)tiles_w * band_rows;
  const size_t tile = (size_t)band_ty * tiles_w + tx;
  _Pragma("unroll") for (int i = 0; i < WINO_A; ++i) {  // (B^T d) B, one row at a time
    float8 r[WINO_A];
    input_transform(t[i], r);
    _Pragma("unroll") for (int j = 0; j < WINO_A; ++j) {
      const int xi = i * WINO_A + j;
      vstore8(r[j], 0, v + (((size_t)xi * cin_blocks + cib) * tiles + tile) * 8);
    }
  }
}

// M[xi][block][tile][8] = sum_ci U[xi][block][ci] V[xi][ci][tile] for the output groups
// group_offset .. group_offset + get_global_size(0) (one chunk: M holds m_blocks blocks, so its
// size is bounded however wide the conv). u: per xi, the 1x1 layout of kernels/conv2d.cl,
// [groups][cin_block][ci 0..7][OC_BLOCKS][8]. Global (groups in the chunk, ceil(tiles / TILE_W)
// rounded up to the local size, WINO_XI); consecutive work-groups are the groups of the same tiles,
// so V is read from memory about once per chunk.
// Accumulators of ACC_VEC output channels (common.cl; OC_BLOCKS even for 16).
#define GEMM_VECS (OC_BLOCKS * 8 / ACC_VEC)

__kernel void winograd_gemm(__global const float* restrict v, __global const float* restrict u,
                            __global float* restrict m, const int tiles, const int cin_blocks,
                            const int groups, const int group_offset, const int m_blocks) {
  const int gl = (int)get_global_id(0);  // group within this pass's chunk
  const int g = group_offset + gl;
  const int t0 = (int)get_global_id(1) * TILE_W;
  const int xi = (int)get_global_id(2);
  if (t0 >= tiles) return;
  acc_t acc[TILE_W][GEMM_VECS];
  _Pragma("unroll") for (int p = 0; p < TILE_W; ++p)
      _Pragma("unroll") for (int ov = 0; ov < GEMM_VECS; ++ov) acc[p][ov] = (acc_t)(0.0f);
  __global const float* wp =
      u + ((size_t)xi * groups + g) * (size_t)cin_blocks * (8 * OC_BLOCKS * 8);
  __global const float* vp = v + ((size_t)xi * cin_blocks * tiles + t0) * 8;
  const bool full = t0 + TILE_W <= tiles;
  for (int cib = 0; cib < cin_blocks; ++cib) {
    _Pragma("unroll") for (int ci = 0; ci < 8; ++ci) {
      // U's blocks of one input channel are contiguous ([ci][OC_BLOCKS][8]), so a 16-wide
      // load takes two of them; each output element sums in the same order either way.
      acc_t w[GEMM_VECS];
      _Pragma("unroll") for (int ov = 0; ov < GEMM_VECS; ++ov) w[ov] =
          LOAD_ACC(ci * GEMM_VECS + ov, wp);
      _Pragma("unroll") for (int p = 0; p < TILE_W; ++p) {
        const float a = (full || t0 + p < tiles) ? vp[p * 8 + ci] : 0.0f;
        const acc_t av = (acc_t)(a);
        _Pragma("unroll") for (int ov = 0; ov < GEMM_VECS; ++ov) acc[p][ov] =
            fma(av, w[ov], acc[p][ov]);
      }
    }
    wp += 8 * OC_BLOCKS * 8;
    vp += (size_t)tiles * 8;
  }
  _Pragma("unroll") for (int ov = 0; ov < GEMM_VECS; ++ov) {
    __global float* out =
        m + (((size_t)xi * m_blocks + gl * OC_BLOCKS + ov * ACC_BLOCKS) * tiles + t0) * 8;
    _Pragma("unroll") for (int p = 0; p < TILE_W; ++p) if (full || t0 + p < tiles) {
      _Pragma("unroll") for (int h = 0; h < ACC_BLOCKS; ++h)
          vstore8(acc_block(acc[p][ov], h), p, out + (size_t)h * tiles * 8);
    }
  }
}

// r = A^T M of one tile's block local_block of a chunk of M ([WINO_XI][m_blocks][tiles][8]),
// one column of M at a time: the first half of the output transform, shared by
// winograd_output and winograd_output_head.
inline void output_columns(__global const float* restrict m, const int m_blocks,
                           const int local_block, const size_t tiles, const size_t tile,
                           float8 r[WINO_M][WINO_A]) {
  _Pragma("unroll") for (int j = 0; j < WINO_A; ++j) {
    float8 column[WINO_A], o[WINO_M];
    _Pragma("unroll") for (int i = 0; i < WINO_A; ++i) column[i] = vload8(
        0, m + ((((size_t)(i * WINO_A + j)) * m_blocks + local_block) * tiles + tile) * 8);
    output_transform(column, o);
    _Pragma("unroll") for (int i = 0; i < WINO_M; ++i) r[i][j] = o[i];
  }
}

// Output blocks block_offset .. block_offset + get_global_size(2) from one chunk of M
// ([WINO_XI][m_blocks][band tiles][8]) of the band of tile rows band_row0 .. + band_rows - 1.
// Global (tiles_w, band_rows, output blocks in the chunk).
__kernel void winograd_output(__global const float* restrict m, __global const float* restrict shift,
                              __global float* restrict output, const int height, const int width,
                              const int m_blocks, const int block_offset, const int band_row0,
                              const int band_rows) {
  const int tx = (int)get_global_id(0), band_ty = (int)get_global_id(1);
  const int ty = band_row0 + band_ty;
  const int local_block = (int)get_global_id(2), block = block_offset + local_block;
  const int tiles_w = (width + WINO_M - 1) / WINO_M;
  if (tx >= tiles_w || band_ty >= band_rows) return;
  const size_t tiles = (size_t)tiles_w * band_rows;
  const size_t tile = (size_t)band_ty * tiles_w + tx;
  float8 r[WINO_M][WINO_A];
  output_columns(m, m_blocks, local_block, tiles, tile, r);
  const float8 s = vload8(block, shift);
  __global float* out = output + (size_t)block * height * width * 8;
  _Pragma("unroll") for (int i = 0; i < WINO_M; ++i) {
    const int y = WINO_M * ty + i;
    float8 o[WINO_M];
    output_transform(r[i], o);  // (A^T M) A
    _Pragma("unroll") for (int j = 0; j < WINO_M; ++j) {
      const int x = WINO_M * tx + j;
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

// The head's fused epilogue (host/ops/head.h): per tile, the output transform of one head
// module's hidden blocks (+ shift and LeakyReLU, exactly as winograd_output computes them) goes
// straight into that module's 1x1 conv + bias + output activation (the sums of
// kernels/head.cl's head_1x1, in its order), so the wide hidden map is never written or read.
// m: one chunk of M, as winograd_output reads it; the module's blocks are local_block0 ..
// local_block0 + hidden_blocks - 1 of the chunk and block0 .. of the conv (for the shift).
// weights, bias, activation: head_1x1's ([out padded to HEAD_MAX_CHUNK][hidden_blocks * 8],
// ...).
// Of this map's rows only keep_row0 .. keep_row0 + keep_rows - 1 are written (a row strip drops
// its halo), as rows out_row0 .. of the planar [out_channels][out_plane] outputs.
// A work-item takes out_chunk (1 to HEAD_MAX_CHUNK) output channels of one tile: out_chunk x m
// x m float8 partial sums, the rest of the HEAD_MAX_CHUNK untouched (a fixed 4 spent most of a
// one-channel module's work on padding; one kernel per count made the program about 4x
// larger to load, 2.7 against 0.64 MB: docs/conv2d.md).
// Global (tiles_w rounded up to the local size, band_rows, ceil(out_channels / out_chunk)).
// Built only where the host defines HEAD_EPILOGUE (the head's conv: Conv2dParams), with
// HEAD_MAX_CHUNK = Head::kOutChunk, the row padding of the 1x1 weights.
#if HEAD_EPILOGUE
#ifndef HEAD_MAX_CHUNK
#error "HEAD_EPILOGUE needs HEAD_MAX_CHUNK (the host passes Head::kOutChunk)"
#endif
__kernel void winograd_output_head(__global const float* restrict m, __global const float* restrict shift,
                        const int height, const int width, const int m_blocks,
                        const int local_block0, const int block0, const int hidden_blocks,
                        const int band_row0, const int band_rows,
                        __global const float* restrict weights, __global const float* restrict bias,
                        __global const int* restrict activation, const int out_channels,
                        __global float* restrict output, const int out_plane, const int keep_row0,
                        const int keep_rows, const int out_row0, const int out_chunk) {
  const int tx = (int)get_global_id(0), band_ty = (int)get_global_id(1);
  const int co0 = (int)get_global_id(2) * out_chunk;
  const int ty = band_row0 + band_ty;
  const int tiles_w = (width + WINO_M - 1) / WINO_M;
  if (tx >= tiles_w || band_ty >= band_rows) return;
  const size_t tiles = (size_t)tiles_w * band_rows;
  const size_t tile = (size_t)band_ty * tiles_w + tx;
  __global const float* w = weights + (size_t)co0 * hidden_blocks * 8;
  float8 acc[HEAD_MAX_CHUNK][WINO_M][WINO_M];
  _Pragma("unroll") for (int k = 0; k < HEAD_MAX_CHUNK; ++k)
      _Pragma("unroll") for (int i = 0; i < WINO_M; ++i)
          _Pragma("unroll") for (int j = 0; j < WINO_M; ++j) acc[k][i][j] = (float8)(0.0f);
  for (int b = 0; b < hidden_blocks; ++b) {
    const int local_block = local_block0 + b;
    float8 r[WINO_M][WINO_A];
    output_columns(m, m_blocks, local_block, tiles, tile, r);
    const float8 s = vload8(block0 + b, shift);
    float8 wk[HEAD_MAX_CHUNK];
    _Pragma("unroll") for (int k = 0; k < HEAD_MAX_CHUNK; ++k) wk[k] =
        k < out_chunk ? vload8((size_t)k * hidden_blocks + b, w) : (float8)(0.0f);
    _Pragma("unroll") for (int i = 0; i < WINO_M; ++i) {
      float8 o[WINO_M];
      output_transform(r[i], o);  // (A^T M) A
      _Pragma("unroll") for (int j = 0; j < WINO_M; ++j) {
        float8 val = o[j] + s;
#if ACTIVATION == 1
        val = leaky_relu8(val);
#endif
        _Pragma("unroll") for (int k = 0; k < HEAD_MAX_CHUNK; ++k) if (k < out_chunk)
            acc[k][i][j] = fma(val, wk[k], acc[k][i][j]);
      }
    }
  }
  _Pragma("unroll") for (int i = 0; i < WINO_M; ++i) {
    const int y = WINO_M * ty + i;
    if (y < keep_row0 || y >= keep_row0 + keep_rows || y >= height) continue;
    __global float* row = output + (size_t)(out_row0 + y - keep_row0) * width;
    _Pragma("unroll") for (int j = 0; j < WINO_M; ++j) {
      const int x = WINO_M * tx + j;
      if (x >= width) continue;
      // Left a loop: its bound is known only at run time, so an unroll pragma here failed
      // (PoCL's "loop not unrolled" warnings). Unrolling it to HEAD_MAX_CHUNK with a guard was
      // slower: the F(6,3) 8-wide kernel took 84-101 against 54-56 ms per frame (two rounds).
      for (int k = 0; k < out_chunk; ++k) {
        const int co = co0 + k;
        if (co < out_channels)
          row[(size_t)co * out_plane + x] = head_output(acc[k][i][j], bias[co], activation[co]);
      }
    }
  }
}

#endif  // HEAD_EPILOGUE
