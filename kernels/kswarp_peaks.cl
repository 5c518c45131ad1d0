// Fused KSWarp + 3x3 max-pool + peak extraction (spec §5), one pass over the head outputs.
//
// For every pixel and class: decode the box regressed at the pixel, sample its keypoints in the
// heatmaps, combine the samples into the confidence; a pixel whose confidence equals the maximum
// of its 3x3 neighbourhood (max pool, stride 1, pad 1: outside the map never wins) and exceeds
// the threshold is a candidate, appended to a list with the regression values of its pixel.
//
// Work split: one work-item computes a strip of STRIP_ROWS rows x 8 columns of confidences for
// every class, as float8 rows in a sliding window of three (the rows above and below the strip
// are its vertical halo, recomputed, never read back); the box geometry of a pixel is computed
// once for all classes, only the heatmap samples are per class. The horizontal halo (the columns
// left and right of the 8) is computed only where a first- or last-lane pixel is a candidate
// against its in-vector neighbours: one extra call gathering the 6 halo pixels of that row, so
// on a real heatmap (few pixels above the threshold) a work-item computes barely more than its
// own pixels. Every confidence, halo or not, comes out of the same float8 arithmetic
// (FP_CONTRACT is off; the host asks for correctly rounded divide and sqrt where the device has
// them), so two work-items that compute a pixel get the same bits, and the `==` of the max pool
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
// Classes (channels of the center and corner heatmaps); a work-item computes all of them.
#ifndef NUM_CLASSES
#define NUM_CLASSES 1
#endif
// Output rows per work-item.
#ifndef STRIP_ROWS
#define STRIP_ROWS 16
#endif

// Columns a work-item emits: its 8 lanes.
#define OUT_COLS 8
// Words per candidate record: class, row, col (as int bits), score, 8 regression values.
#define RECORD_WORDS 12

#define LANE_OFFSETS ((int8)(0, 1, 2, 3, 4, 5, 6, 7))

// Bilinear sample of `map` ([H][W]) at (u, v) = (col, row), neighbours outside the map counting
// 0: sum over i ∈ {⌊u⌋, ⌊u⌋+1}, j ∈ {⌊v⌋, ⌊v⌋+1} of map[j][i]·max(0, 1−|i−u|)·max(0, 1−|j−v|).
// The 2x2 window is read at a start clamped into [0, W−2] x [0, H−2] with the weights computed
// from the columns actually read, so a neighbour outside the map gets weight exactly 0 without a
// branch (needs H, W >= 2). The point is first clamped to [−2, W + 1] x [−2, H + 1], which
// changes no weight (every neighbour of a point beyond is outside the map); the integer clamp
// keeps the reads inside the map whatever the input, a NaN coordinate included (whose sample is
// then unspecified).
// `below` is map + W: the second row of the window, read with the same index.
// clamp of int8 to scalar bounds, through the all-vector overload: Oclgrind 21.10 computes the
// (int8, int, int) and (int8, int) forms of clamp / min / max wrongly (lanes of garbage, so
// out-of-map reads), though OpenCL C 1.1 defines them; the vector form is right everywhere.
inline int8 clamp8(const int8 x, const int lo, const int hi) {
  return clamp(x, (int8)(lo), (int8)(hi));
}
inline int8 floor_clamped(const float8 x, const int hi) {
  const int8 t = convert_int8(x);                       // toward zero
  const int8 f = t + (convert_float8(t) > x);           // comparison true is −1: floor
  return clamp8(f, 0, hi);
}
inline float8 bilinear8(__global const float* map, __global const float* below, const int H,
                        const int W, float8 u, float8 v) {
  u = min(max(u, -2.0f), (float)W + 1.0f);
  v = min(max(v, -2.0f), (float)H + 1.0f);
  const int8 s = floor_clamped(u, W - 2);
  const int8 t = floor_clamped(v, H - 2);
  const float8 sf = convert_float8(s);
  const float8 tf = convert_float8(t);
  const float8 wx0 = max(1.0f - fabs(sf - u), 0.0f);
  const float8 wx1 = max(1.0f - fabs((sf + 1.0f) - u), 0.0f);
  const float8 wy0 = max(1.0f - fabs(tf - v), 0.0f);
  const float8 wy1 = max(1.0f - fabs((tf + 1.0f) - v), 0.0f);
  const int8 i = t * W + s;
  // Pairs (left, right) of the top and bottom rows, lane by lane; .even/.odd split them.
  const float16 top = (float16)(vload2(0, map + i.s0), vload2(0, map + i.s1),
                                vload2(0, map + i.s2), vload2(0, map + i.s3),
                                vload2(0, map + i.s4), vload2(0, map + i.s5),
                                vload2(0, map + i.s6), vload2(0, map + i.s7));
  const float16 bottom = (float16)(vload2(0, below + i.s0), vload2(0, below + i.s1),
                                   vload2(0, below + i.s2), vload2(0, below + i.s3),
                                   vload2(0, below + i.s4), vload2(0, below + i.s5),
                                   vload2(0, below + i.s6), vload2(0, below + i.s7));
  return wy0 * (wx0 * top.even + wx1 * top.odd) + wy1 * (wx0 * bottom.even + wx1 * bottom.odd);
}

// The training code's corner read: the point truncated toward zero, clamped into the map, then
// PyTorch grid_sample nearest (align_corners false) of that integer point, which reads the pixel
// itself except on the last row and column, where it reads 0.
inline float8 nearest8(__global const float* map, const int H, const int W, const float8 u,
                       const float8 v) {
  // The float clamp keeps the conversion in range (a NaN converts to some int, which the int
  // clamp then brings into the map: PyTorch's cast gives INT_MIN there, clamped to 0).
  const int8 ix = clamp8(convert_int8(min(max(u, -1.0f), (float)W)), 0, W - 1);  // toward zero
  const int8 iy = clamp8(convert_int8(min(max(v, -1.0f), (float)H)), 0, H - 1);
  const int8 index = iy * W + ix;
  const float8 value = (float8)(map[index.s0], map[index.s1], map[index.s2], map[index.s3],
                                map[index.s4], map[index.s5], map[index.s6], map[index.s7]);
  return select(value, (float8)(0.0f), (ix == W - 1) | (iy == H - 1));
}

// The planes the confidences read: heatmaps of class 0 (class c at + c·H·W), regression planes.
typedef struct {
  __global const float* center;
  __global const float* corner;
  __global const float* dx;
  __global const float* dy;
  __global const float* len;
  __global const float* wid;
  __global const float* dcos;
  __global const float* dsin;
  int H;
  int W;
  float inv_cell_x;
  float inv_cell_y;
} Maps;

// The confidences of 8 pixels at (col, row), every class, from their regression values and
// center heatmap values (center_value[c], read only by the code and off forms): what every
// confidence of this kernel comes from. The box geometry is shared by the classes; only the
// heatmap samples are per class.
inline void confidence8(const Maps* m, const int8 col, const int8 row,
                        const float8 center_value[NUM_CLASSES], const float8 dx, const float8 dy,
                        const float8 len, const float8 wid, const float8 a, const float8 b,
                        float8 conf[NUM_CLASSES]) {
#if KSWARP_FORM == 0
  for (int c = 0; c < NUM_CLASSES; ++c) conf[c] = center_value[c];
#else
  const int H = m->H, W = m->W;
  const size_t plane = (size_t)H * (size_t)W;
  const float8 cx = convert_float8(col) + dx;
  const float8 cy = convert_float8(row) + dy;
  const float8 half_l = 0.5f * (len * m->inv_cell_x);
  const float8 half_w = 0.5f * (wid * m->inv_cell_y);
  // (cos, sin) of atan2(b, a) without the transcendental functions: the normalized pair; (1, 0)
  // for (0, 0), as atan2(0, 0) = 0.
  const float8 norm = sqrt(a * a + b * b);
  const int8 has_norm = norm > 0.0f;
  const float8 inv_norm = 1.0f / norm;
  float8 ct = select((float8)(1.0f), a * inv_norm, has_norm);
  float8 st = select((float8)(0.0f), b * inv_norm, has_norm);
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
  const float8 u0 = (cx + ax) + bx, v0 = (cy + ay) + by;
  const float8 u1 = (cx + ax) - bx, v1 = (cy + ay) - by;
  const float8 u2 = (cx - ax) - bx, v2 = (cy - ay) - by;
  const float8 u3 = (cx - ax) + bx, v3 = (cy - ay) + by;
  for (int c = 0; c < NUM_CLASSES; ++c) {
    __global const float* corner = m->corner + (size_t)c * plane;
#if KSWARP_FORM == 1
    __global const float* center = m->center + (size_t)c * plane;
    const float8 k_center = bilinear8(center, center + W, H, W, cx, cy);
    const float8 k0 = bilinear8(corner, corner + W, H, W, u0, v0);
    const float8 k1 = bilinear8(corner, corner + W, H, W, u1, v1);
    const float8 k2 = bilinear8(corner, corner + W, H, W, u2, v2);
    const float8 k3 = bilinear8(corner, corner + W, H, W, u3, v3);
    conf[c] = ((((k_center + k0) + k1) + k2) + k3) / 5.0f;
#else
    const float8 k0 = nearest8(corner, H, W, u0, v0);
    const float8 k1 = nearest8(corner, H, W, u1, v1);
    const float8 k2 = nearest8(corner, H, W, u2, v2);
    const float8 k3 = nearest8(corner, H, W, u3, v3);
    conf[c] = center_value[c] + (((k0 + k1) + k2) + k3) * 0.25f;
#endif
  }
#endif
}

#define GATHER8(plane, p)                                                                   \
  ((float8)((plane)[p.s0], (plane)[p.s1], (plane)[p.s2], (plane)[p.s3], (plane)[p.s4], \
            (plane)[p.s5], (plane)[p.s6], (plane)[p.s7]))

// Confidences of 8 arbitrary pixels, every class; lanes outside the map are −∞ (the max pool's
// padding).
inline void confidence_at(const Maps* m, const int8 col, const int8 row, float8 conf[NUM_CLASSES]) {
  const int8 inside = (col >= 0) & (col < m->W) & (row >= 0) & (row < m->H);
  const int8 p = clamp8(row, 0, m->H - 1) * m->W + clamp8(col, 0, m->W - 1);
#if KSWARP_FORM != 1
  const size_t plane = (size_t)m->H * (size_t)m->W;
#endif
  float8 center_value[NUM_CLASSES];
  for (int c = 0; c < NUM_CLASSES; ++c) {
#if KSWARP_FORM == 1
    center_value[c] = (float8)(0.0f);  // the paper form samples the center heatmap itself
#else
    center_value[c] = GATHER8(m->center + (size_t)c * plane, p);
#endif
  }
  confidence8(m, col, row, center_value, GATHER8(m->dx, p), GATHER8(m->dy, p),
              GATHER8(m->len, p), GATHER8(m->wid, p), GATHER8(m->dcos, p), GATHER8(m->dsin, p),
              conf);
  for (int c = 0; c < NUM_CLASSES; ++c) conf[c] = select((float8)(-INFINITY), conf[c], inside);
}

// Confidences of row y, columns x0 .. x0 + 7, every class: vector loads where the 8 columns lie
// in the map.
inline void row_confidence(const Maps* m, const int y, const int x0, float8 conf[NUM_CLASSES]) {
  const int8 col = (int8)(x0) + LANE_OFFSETS;
  if (y < 0 || y >= m->H) {
    for (int c = 0; c < NUM_CLASSES; ++c) conf[c] = (float8)(-INFINITY);
    return;
  }
  if (x0 + 8 > m->W) {
    confidence_at(m, col, (int8)(y), conf);
    return;
  }
  const size_t at = (size_t)y * (size_t)m->W + (size_t)x0;
#if KSWARP_FORM != 1
  const size_t plane = (size_t)m->H * (size_t)m->W;
#endif
  float8 center_value[NUM_CLASSES];
  for (int c = 0; c < NUM_CLASSES; ++c) {
#if KSWARP_FORM == 1
    center_value[c] = (float8)(0.0f);
#else
    center_value[c] = vload8(0, m->center + (size_t)c * plane + at);
#endif
  }
  confidence8(m, col, (int8)(y), center_value, vload8(0, m->dx + at), vload8(0, m->dy + at),
              vload8(0, m->len + at), vload8(0, m->wid + at), vload8(0, m->dcos + at),
              vload8(0, m->dsin + at), conf);
}

// global: (column blocks of OUT_COLS, rounded up to the local size; strips of STRIP_ROWS).
// records: capacity x RECORD_WORDS words; count: one int, zeroed before the launch. With
// write_confidence, conf_out ([C][H][W]) receives every confidence (the KSWarp map before the
// max pool).
__kernel void kswarp_peaks(__global const float* center, const int center_offset,
                           __global const float* corner, const int corner_offset,
                           __global const float* dx, const int dx_offset, __global const float* dy,
                           const int dy_offset, __global const float* z, const int z_offset,
                           __global const float* len, const int len_offset,
                           __global const float* wid, const int wid_offset,
                           __global const float* hei, const int hei_offset,
                           __global const float* dcos, const int cos_offset,
                           __global const float* dsin, const int sin_offset, const int H,
                           const int W, const float inv_cell_x, const float inv_cell_y,
                           const float threshold, const int write_confidence,
                           __global float* conf_out, __global float* records,
                           __global int* count, const int capacity) {
  const int x0 = (int)get_global_id(0) * OUT_COLS;
  const int y0 = (int)get_global_id(1) * STRIP_ROWS;
  if (x0 >= W || y0 >= H) return;
  const int y_end = min(y0 + STRIP_ROWS, H);
  const size_t plane = (size_t)H * (size_t)W;

  Maps m;
  m.center = center + center_offset;
  m.corner = corner + corner_offset;
  m.dx = dx + dx_offset;
  m.dy = dy + dy_offset;
  m.len = len + len_offset;
  m.wid = wid + wid_offset;
  m.dcos = dcos + cos_offset;
  m.dsin = dsin + sin_offset;
  m.H = H;
  m.W = W;
  m.inv_cell_x = inv_cell_x;
  m.inv_cell_y = inv_cell_y;

  const int8 inside = ((int8)(x0) + LANE_OFFSETS) < W;
  float8 above[NUM_CLASSES], current[NUM_CLASSES], below[NUM_CLASSES];
  row_confidence(&m, y0 - 1, x0, above);
  row_confidence(&m, y0, x0, current);

  for (int y = y0; y < y_end; ++y) {
    row_confidence(&m, y + 1, x0, below);
    int8 peak[NUM_CLASSES];
    int edge = 0;  // some first/last-lane pixel is a candidate within the block
    for (int c = 0; c < NUM_CLASSES; ++c) {
      const float8 vertical = fmax(fmax(above[c], current[c]), below[c]);
      const float8 left = (float8)(-INFINITY, vertical.s0123, vertical.s456);
      const float8 right = (float8)(vertical.s1234, vertical.s567, -INFINITY);
      const float8 pooled = fmax(fmax(left, vertical), right);
      // Candidates against their neighbours within the 8 columns.
      peak[c] = inside & (current[c] == pooled) & (current[c] > threshold);
      edge |= (peak[c].s0 && x0 > 0) || (peak[c].s7 && x0 + 8 < W);
    }
    // The first and last lanes also need the columns beside the block: their 3 pixels each,
    // computed here only when it can change the answer.
    if (edge) {
      float8 halo[NUM_CLASSES];
      confidence_at(&m, (int8)(x0 - 1, x0 - 1, x0 - 1, x0 + 8, x0 + 8, x0 + 8, x0 - 1, x0 - 1),
                    (int8)(y - 1, y, y + 1, y - 1, y, y + 1, y, y), halo);
      for (int c = 0; c < NUM_CLASSES; ++c) {
        const float halo_left = fmax(fmax(halo[c].s0, halo[c].s1), halo[c].s2);
        const float halo_right = fmax(fmax(halo[c].s3, halo[c].s4), halo[c].s5);
        if (!(current[c].s0 == fmax(current[c].s0, halo_left))) peak[c].s0 = 0;
        if (!(current[c].s7 == fmax(current[c].s7, halo_right))) peak[c].s7 = 0;
      }
    }

    for (int c = 0; c < NUM_CLASSES; ++c) {
      if (write_confidence) {
        float values[8];
        vstore8(current[c], 0, values);
        __global float* out = conf_out + (size_t)c * plane + (size_t)y * (size_t)W;
        for (int lane = 0; lane < 8; ++lane)
          if (x0 + lane < W) out[x0 + lane] = values[lane];
      }
      if (!any(peak[c])) continue;
      float values[8];
      int flags[8];
      vstore8(current[c], 0, values);
      vstore8(peak[c], 0, flags);
      for (int lane = 0; lane < 8; ++lane) {
        if (!flags[lane]) continue;
        const int slot = atomic_inc(count);
        if (slot >= capacity) continue;  // the host sizes capacity to C·H·W: never taken
        const int x = x0 + lane;
        const size_t pixel = (size_t)y * (size_t)W + (size_t)x;
        __global float* record = records + (size_t)slot * RECORD_WORDS;
        record[0] = as_float(c);
        record[1] = as_float(y);
        record[2] = as_float(x);
        record[3] = values[lane];
        record[4] = m.dx[pixel];
        record[5] = m.dy[pixel];
        record[6] = z[z_offset + pixel];
        record[7] = m.len[pixel];
        record[8] = m.wid[pixel];
        record[9] = hei[hei_offset + pixel];
        record[10] = m.dcos[pixel];
        record[11] = m.dsin[pixel];
      }
    }
    for (int c = 0; c < NUM_CLASSES; ++c) {
      above[c] = current[c];
      current[c] = below[c];
    }
  }
}
