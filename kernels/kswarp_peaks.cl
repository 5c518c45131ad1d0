// Fused KSWarp + 3x3 max-pool + peak extraction (spec §5), one pass over the head outputs.
//
// For every pixel and class: decode the box regressed at the pixel, sample its keypoints in the
// heatmaps, combine the samples into the confidence; a pixel whose confidence equals the maximum
// of its 3x3 neighbourhood (max pool, stride 1, pad 1: outside the map never wins) and exceeds
// the threshold is a candidate, appended to a list with the regression values of its pixel.
//
// Work split: one work-item computes a strip of STRIP_ROWS rows x 8 columns of confidences for
// one class, as float8 rows in a sliding window of three; the outer two lanes of every row are
// the horizontal halo and the rows above and below the strip the vertical one, so a work-item
// emits 6 columns x STRIP_ROWS rows and recomputes its halo instead of reading it back from a
// confidence map. Every confidence, halo or not, comes out of the same float8 code, so two
// work-items that both compute a pixel get the same bits (FP_CONTRACT is off; the host asks for
// correctly rounded divide and sqrt where the device has them), and the `==` of the max-pool
// decides plateaus exactly like the reference.
//
// Inputs are planar [channels][H][W] float buffers: each quantity is a pointer plus the element
// offset of its channel, so the Split head's six buffers and the Merge head's three feed the same
// kernel. Candidate slots come from an atomic int counter: their order in the list is not
// deterministic, the host sorts them (score desc, class, row, col asc) before keeping the top K.
#pragma OPENCL FP_CONTRACT OFF
#include "common.cl"

// 0: no KSWarp (center heatmap), 1: paper form (bilinear, mean of 5), 2: code form (nearest,
// center + mean of 4 corners).
#ifndef KSWARP_FORM
#define KSWARP_FORM 1
#endif
// 1: the direction pair is (cos r, sin r) of KITTI's rotation_y r (code-form regression) and the
// heading is θ = −r − π/2; 0: it is (cos θ, sin θ) of the heading itself.
#ifndef HEADING_FROM_ROTATION_Y
#define HEADING_FROM_ROTATION_Y 0
#endif
// Output rows per work-item.
#ifndef STRIP_ROWS
#define STRIP_ROWS 16
#endif

// Columns a work-item emits: the 8 lanes minus one halo lane on each side.
#define OUT_COLS 6
// Words per candidate record: class, row, col (as int bits), score, 8 regression values.
#define RECORD_WORDS 12

#define LANE_OFFSETS ((int8)(0, 1, 2, 3, 4, 5, 6, 7))

// 8 consecutive values of one row of a plane, lanes at clamped columns `colc`; `full` when the 8
// columns starting at colc.s0 are all inside the row (one vector load).
inline float8 load_row8(__global const float* row, const int full, const int8 colc) {
  if (full) return vload8(0, row + colc.s0);
  return (float8)(row[colc.s0], row[colc.s1], row[colc.s2], row[colc.s3], row[colc.s4],
                  row[colc.s5], row[colc.s6], row[colc.s7]);
}

// Bilinear sample of `map` ([H][W]) at (u, v) = (col, row), neighbours outside the map counting
// 0: sum over i ∈ {⌊u⌋, ⌊u⌋+1}, j ∈ {⌊v⌋, ⌊v⌋+1} of map[j][i]·max(0, 1−|i−u|)·max(0, 1−|j−v|).
// The 2x2 window is read at a start clamped into [0, W−2] x [0, H−2] with the weights computed
// from the columns actually read, so a neighbour outside the map gets weight exactly 0 without a
// branch (needs H, W >= 2). Non-finite or far-away points sample 0.
#define GATHER_2X2(i)                                \
  {                                                  \
    __global const float* p = map + index.s##i;      \
    const float2 top = vload2(0, p);                 \
    const float2 bottom = vload2(0, p + W);          \
    v00.s##i = top.x;                                \
    v01.s##i = top.y;                                \
    v10.s##i = bottom.x;                             \
    v11.s##i = bottom.y;                             \
  }
inline float8 bilinear8(__global const float* map, const int H, const int W, float8 u, float8 v) {
  u = fmin(fmax(u, -2.0f), (float)W + 1.0f);  // fmax maps NaN to -2: weight 0 everywhere
  v = fmin(fmax(v, -2.0f), (float)H + 1.0f);
  const int8 s = clamp(convert_int8(floor(u)), 0, W - 2);
  const int8 t = clamp(convert_int8(floor(v)), 0, H - 2);
  const float8 sf = convert_float8(s);
  const float8 tf = convert_float8(t);
  const float8 wx0 = fmax(1.0f - fabs(sf - u), 0.0f);
  const float8 wx1 = fmax(1.0f - fabs((sf + 1.0f) - u), 0.0f);
  const float8 wy0 = fmax(1.0f - fabs(tf - v), 0.0f);
  const float8 wy1 = fmax(1.0f - fabs((tf + 1.0f) - v), 0.0f);
  const int8 index = t * W + s;
  float8 v00, v01, v10, v11;
  GATHER_2X2(0)
  GATHER_2X2(1)
  GATHER_2X2(2)
  GATHER_2X2(3)
  GATHER_2X2(4)
  GATHER_2X2(5)
  GATHER_2X2(6)
  GATHER_2X2(7)
  return wy0 * (wx0 * v00 + wx1 * v01) + wy1 * (wx0 * v10 + wx1 * v11);
}

// The training code's corner read: the point truncated toward zero, clamped into the map, then
// PyTorch grid_sample nearest (align_corners false) of that integer point, which reads the pixel
// itself except on the last row and column, where it reads 0.
inline float8 nearest8(__global const float* map, const int H, const int W, float8 u, float8 v) {
  u = fmin(fmax(u, -1.0f), (float)W);  // NaN to -1, which truncates and clamps to 0 as in PyTorch
  v = fmin(fmax(v, -1.0f), (float)H);
  const int8 ix = clamp(convert_int8(u), 0, W - 1);  // convert_int8 rounds toward zero
  const int8 iy = clamp(convert_int8(v), 0, H - 1);
  const int8 index = iy * W + ix;
  const float8 value = (float8)(map[index.s0], map[index.s1], map[index.s2], map[index.s3],
                                map[index.s4], map[index.s5], map[index.s6], map[index.s7]);
  return select(value, (float8)(0.0f), (ix == W - 1) | (iy == H - 1));
}

// Confidences of class c at row y for the 8 columns x0 − 1 .. x0 + 6; lanes outside the map are
// −∞ (the max pool's padding).
inline float8 row_confidence(__global const float* center, __global const float* corner,
                             __global const float* dx, __global const float* dy,
                             __global const float* len, __global const float* wid,
                             __global const float* dcos, __global const float* dsin, const int H,
                             const int W, const int y, const int x0, const float inv_cell_x,
                             const float inv_cell_y) {
  const int8 col = (int8)(x0 - 1) + LANE_OFFSETS;
  const int8 inside = (col >= 0) & (col < W);
  const int8 colc = clamp(col, 0, W - 1);
  const int full = x0 - 1 >= 0 && x0 + 7 <= W;
  const size_t row = (size_t)y * (size_t)W;
#if KSWARP_FORM == 0
  const float8 conf = load_row8(center + row, full, colc);
#else
  const float8 cx = convert_float8(col) + load_row8(dx + row, full, colc);
  const float8 cy = (float8)((float)y) + load_row8(dy + row, full, colc);
  const float8 half_l = 0.5f * (load_row8(len + row, full, colc) * inv_cell_x);
  const float8 half_w = 0.5f * (load_row8(wid + row, full, colc) * inv_cell_y);
  const float8 a = load_row8(dcos + row, full, colc);
  const float8 b = load_row8(dsin + row, full, colc);
  // (cos, sin) of atan2(b, a) without the transcendental functions: the normalized pair; (1, 0)
  // for (0, 0), as atan2(0, 0) = 0.
  const float8 norm = sqrt(a * a + b * b);
  const int8 has_norm = norm > 0.0f;
  float8 ct = select((float8)(1.0f), a / norm, has_norm);
  float8 st = select((float8)(0.0f), b / norm, has_norm);
#if HEADING_FROM_ROTATION_Y
  {  // θ = −r − π/2: cos θ = −sin r, sin θ = −cos r
    const float8 cos_r = ct;
    ct = -st;
    st = -cos_r;
  }
#endif
  const float8 ax = half_l * ct;  // half the length along the heading
  const float8 ay = half_l * st;
  const float8 bx = -(half_w * st);  // half the width across it
  const float8 by = half_w * ct;
#if KSWARP_FORM == 1
  const float8 k_center = bilinear8(center, H, W, cx, cy);
  const float8 k0 = bilinear8(corner, H, W, (cx + ax) + bx, (cy + ay) + by);
  const float8 k1 = bilinear8(corner, H, W, (cx + ax) - bx, (cy + ay) - by);
  const float8 k2 = bilinear8(corner, H, W, (cx - ax) - bx, (cy - ay) - by);
  const float8 k3 = bilinear8(corner, H, W, (cx - ax) + bx, (cy - ay) + by);
  const float8 conf = ((((k_center + k0) + k1) + k2) + k3) / 5.0f;
#else
  const float8 k0 = nearest8(corner, H, W, (cx + ax) + bx, (cy + ay) + by);
  const float8 k1 = nearest8(corner, H, W, (cx + ax) - bx, (cy + ay) - by);
  const float8 k2 = nearest8(corner, H, W, (cx - ax) - bx, (cy - ay) - by);
  const float8 k3 = nearest8(corner, H, W, (cx - ax) + bx, (cy - ay) + by);
  const float8 conf = load_row8(center + row, full, colc) + (((k0 + k1) + k2) + k3) * 0.25f;
#endif
#endif
  return select((float8)(-INFINITY), conf, inside);
}

// global: (column blocks of OUT_COLS, rounded up to the local size; strips x classes).
// records: capacity x RECORD_WORDS words; count: one int, zeroed before the launch. With
// write_confidence, conf_out ([C][H][W]) receives every confidence (the KSWarp map before the
// max pool).
__kernel void kswarp_peaks(__global const float* center, const int center_offset,
                           __global const float* corner, const int corner_offset,
                           __global const float* dx, const int dx_offset,
                           __global const float* dy, const int dy_offset,
                           __global const float* z, const int z_offset,
                           __global const float* len, const int len_offset,
                           __global const float* wid, const int wid_offset,
                           __global const float* hei, const int hei_offset,
                           __global const float* dcos, const int cos_offset,
                           __global const float* dsin, const int sin_offset,
                           const int num_classes, const int H, const int W, const int strips,
                           const float inv_cell_x, const float inv_cell_y, const float threshold,
                           const int write_confidence, __global float* conf_out,
                           __global float* records, __global int* count, const int capacity) {
  const int block = (int)get_global_id(0);
  const int x0 = block * OUT_COLS;
  if (x0 >= W) return;
  const int c = (int)get_global_id(1) / strips;
  const int y0 = ((int)get_global_id(1) % strips) * STRIP_ROWS;
  if (c >= num_classes || y0 >= H) return;
  const int y_end = min(y0 + STRIP_ROWS, H);
  const size_t plane = (size_t)H * (size_t)W;

  __global const float* center_c = center + center_offset + (size_t)c * plane;
  __global const float* corner_c = corner + corner_offset + (size_t)c * plane;
  __global const float* dx_p = dx + dx_offset;
  __global const float* dy_p = dy + dy_offset;
  __global const float* len_p = len + len_offset;
  __global const float* wid_p = wid + wid_offset;
  __global const float* cos_p = dcos + cos_offset;
  __global const float* sin_p = dsin + sin_offset;

#define ROW_CONF(row)                                                                         \
  row_confidence(center_c, corner_c, dx_p, dy_p, len_p, wid_p, cos_p, sin_p, H, W, row, x0, \
                 inv_cell_x, inv_cell_y)

  const float8 minus_inf = (float8)(-INFINITY);
  float8 above = y0 > 0 ? ROW_CONF(y0 - 1) : minus_inf;
  float8 current = ROW_CONF(y0);
  const int8 col = (int8)(x0 - 1) + LANE_OFFSETS;
  // Lanes this work-item emits: the inner six, inside the map.
  const int8 emits = (LANE_OFFSETS >= 1) & (LANE_OFFSETS <= OUT_COLS) & (col < W);

  for (int y = y0; y < y_end; ++y) {
    const float8 below = y + 1 < H ? ROW_CONF(y + 1) : minus_inf;
    const float8 vertical = fmax(fmax(above, current), below);
    const float8 left = (float8)(-INFINITY, vertical.s0123, vertical.s456);
    const float8 right = (float8)(vertical.s1234, vertical.s567, -INFINITY);
    const float8 pooled = fmax(fmax(left, vertical), right);
    const int8 peak = emits & (current == pooled) & (current > threshold);

    if (write_confidence) {
      float values[8];
      vstore8(current, 0, values);
      __global float* out = conf_out + (size_t)c * plane + (size_t)y * (size_t)W;
      for (int lane = 1; lane <= OUT_COLS; ++lane)
        if (x0 - 1 + lane < W) out[x0 - 1 + lane] = values[lane];
    }
    if (any(peak)) {
      float values[8];
      int flags[8];
      vstore8(current, 0, values);
      vstore8(peak, 0, flags);
      for (int lane = 1; lane <= OUT_COLS; ++lane) {
        if (!flags[lane]) continue;
        const int slot = atomic_inc(count);
        if (slot >= capacity) continue;  // the host sizes capacity to C·H·W: never taken
        const int x = x0 - 1 + lane;
        const size_t pixel = (size_t)y * (size_t)W + (size_t)x;
        __global float* record = records + (size_t)slot * RECORD_WORDS;
        record[0] = as_float(c);
        record[1] = as_float(y);
        record[2] = as_float(x);
        record[3] = values[lane];
        record[4] = dx_p[pixel];
        record[5] = dy_p[pixel];
        record[6] = z[z_offset + pixel];
        record[7] = len_p[pixel];
        record[8] = wid_p[pixel];
        record[9] = hei[hei_offset + pixel];
        record[10] = cos_p[pixel];
        record[11] = sin_p[pixel];
      }
    }
    above = current;
    current = below;
  }
#undef ROW_CONF
}
