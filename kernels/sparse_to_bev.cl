// Densify the last sparse stage into the BEV map (spec §2): sites of a [DEPTH][H][W] grid with
// CHANNELS features each become the CHW8 map [CHANNELS*DEPTH/8][H][W][8] with BEV channel
// c*DEPTH + d. One work-item per BEV cell writes its float8 of every channel block, so every
// value (empty cells: exactly 0) is written once and the map needs no clearing pass.
#ifndef DEPTH
#define DEPTH 2
#endif
#ifndef CHANNELS  // features per site (real channels)
#define CHANNELS 64
#endif
#ifndef IN_STRIDE  // floats per site row (a multiple of 8, >= CHANNELS)
#define IN_STRIDE CHANNELS
#endif
#define BLOCKS ((CHANNELS * DEPTH + 7) / 8)

// index: [DEPTH][height][width] site row or -1 (built on the host from the site coordinates).
__kernel void sparse_to_bev(__global const float* features, __global const int* index,
                            const int height, const int width, __global float8* bev) {
  const int x = (int)get_global_id(0);
  const int y = (int)get_global_id(1);
  if (x >= width) return;
  const size_t plane = (size_t)height * width;
  const size_t cell = (size_t)y * width + x;
  int rows[DEPTH];
  for (int d = 0; d < DEPTH; ++d) rows[d] = index[d * plane + cell];
  __global float8* out = bev + cell;
#if DEPTH == 2 && CHANNELS % 4 == 0
  // Block b holds channels c = 4b..4b+3 of both depths, interleaved (c0d0, c0d1, c1d0, ...).
  const float4 zero = (float4)(0.0f);
  for (int b = 0; b < BLOCKS; ++b) {
    const float4 v0 = rows[0] >= 0 ? vload4(0, features + (size_t)rows[0] * IN_STRIDE + 4 * b) : zero;
    const float4 v1 = rows[1] >= 0 ? vload4(0, features + (size_t)rows[1] * IN_STRIDE + 4 * b) : zero;
    out[(size_t)b * plane] = shuffle2(v0, v1, (uint8)(0, 4, 1, 5, 2, 6, 3, 7));
  }
#else
  for (int b = 0; b < BLOCKS; ++b) {
    float v[8];
    for (int lane = 0; lane < 8; ++lane) {
      const int ch = b * 8 + lane;
      const int c = ch / DEPTH;
      const int row = rows[ch % DEPTH];
      v[lane] = (row >= 0 && c < CHANNELS) ? features[(size_t)row * IN_STRIDE + c] : 0.0f;
    }
    out[(size_t)b * plane] = vload8(0, v);
  }
#endif
}
