// Densify the last sparse stage into the BEV map (spec §2): sites of a [DEPTH][H][W] grid with
// CHANNELS features each become the CHW8 map [CHANNELS*DEPTH/8][H][W][8] with BEV channel
// c*DEPTH + d. One work-item writes one float8 of the map, so every value (empty cells: exactly
// 0) is written once and the map needs no clearing pass.
#ifndef DEPTH
#define DEPTH 2
#endif
#ifndef CHANNELS  // features per site (real channels)
#define CHANNELS 64
#endif
#ifndef IN_STRIDE  // floats per site row
#define IN_STRIDE CHANNELS
#endif

// index: [DEPTH][height][width] site row or -1 (built on the host from the site coordinates).
__kernel void sparse_to_bev(__global const float* features, __global const int* index,
                            const int height, const int width, __global float8* bev) {
  const int x = (int)get_global_id(0);
  const int y = (int)get_global_id(1);
  const int block = (int)get_global_id(2);
  if (x >= width) return;
  const size_t plane = (size_t)height * width;
  const size_t cell = (size_t)y * width + x;
  int rows[DEPTH];
  for (int d = 0; d < DEPTH; ++d) rows[d] = index[d * plane + cell];
  float v[8];
  for (int lane = 0; lane < 8; ++lane) {
    const int ch = block * 8 + lane;
    const int c = ch / DEPTH;
    const int row = rows[ch % DEPTH];
    v[lane] = (row >= 0 && c < CHANNELS) ? features[(size_t)row * IN_STRIDE + c] : 0.0f;
  }
  bev[((size_t)block * height + y) * width + x] = vload8(0, v);
}
