"""Training targets on the output map (../shared/spec/training.md §3, in the paper form the
shipped models use: per-class center and corner heatmaps, offsets, z of the box center, sizes
(l, w, h) in metres and the heading pair (cos theta, sin theta)).

Map geometry: pixel (row, col) covers x in [x_min + col * px, ...), px = R * voxel_x, and the same
for y; the runtime decodes x = (col + dx) * px + x_min.

Two peak placements, one per KSWarp form (docs/training.md, "Targets"):
- integer peaks (spec §3, for the code form and no KSWarp): keypoints truncated to their pixel,
  Gaussians centred there, offset target c - trunc(c) in [0, 1);
- sub-pixel peaks (for the paper form): the paper's KSWarp samples the heatmaps bilinearly at the
  regressed keypoints (col + dx, row + dy), so a heatmap whose peak sits at trunc(c) scores the
  pixel left of / above the true one higher whenever the offset exceeds 0.5, and that pixel decodes
  a box one cell off. Measured on the v1 model's own training frames: x biased by -0.19 m
  (0.4 m cells) with KSWarp, +0.04 m without. So the Gaussians are centred at the exact keypoint,
  the pixel nearest to it is the positive (set to 1) and carries the regression, and the offset
  target c - round(c) lies in [-0.5, 0.5).
"""

import math

import numpy as np

from boxes import bev_corners


def gaussian_radius(height, width, min_overlap):
    """CornerNet's radius (spec §3) for a box of height x width pixels."""
    t = min_overlap
    b1 = height + width
    c1 = width * height * (1 - t) / (1 + t)
    r1 = (b1 - math.sqrt(max(b1 ** 2 - 4 * c1, 0.0))) / 2
    b2 = 2 * (height + width)
    c2 = (1 - t) * width * height
    r2 = (b2 - math.sqrt(max(b2 ** 2 - 16 * c2, 0.0))) / 8
    b3 = -2 * t * (height + width)
    c3 = (t - 1) * width * height
    r3 = (b3 + math.sqrt(max(b3 ** 2 - 16 * t * c3, 0.0))) / (8 * t)
    return min(r1, r2, r3)


def draw_gaussian(heat, cx, cy, radius):
    """Element-wise max of a Gaussian of sigma (2r + 1) / 6 centred at the (float) point (cx, cy)
    into heat [H, W]; values below eps * max are left out, as in CenterNet's draw."""
    H, W = heat.shape
    sigma = (2 * radius + 1) / 6
    x0, x1 = max(int(math.floor(cx - radius - 1)), 0), min(int(math.ceil(cx + radius + 1)), W - 1)
    y0, y1 = max(int(math.floor(cy - radius - 1)), 0), min(int(math.ceil(cy + radius + 1)), H - 1)
    if x0 > x1 or y0 > y1:
        return
    xs = np.arange(x0, x1 + 1, dtype=np.float64)[None, :]
    ys = np.arange(y0, y1 + 1, dtype=np.float64)[:, None]
    g = np.exp(-((xs - cx) ** 2 + (ys - cy) ** 2) / (2 * sigma * sigma))
    g[g < np.finfo(np.float64).eps * g.max()] = 0
    np.maximum(heat[y0:y1 + 1, x0:x1 + 1], g.astype(np.float32), out=heat[y0:y1 + 1, x0:x1 + 1])


class TargetMaker:
    def __init__(self, classes, point_range, voxel_size, stride, out_hw, min_overlap=0.1,
                 min_radius=2, max_objects=64, subpixel_peaks=False):
        self.classes = list(classes)
        self.x0, self.y0 = point_range[0], point_range[1]
        self.z0, self.z1 = point_range[2], point_range[5]
        self.px = stride * voxel_size[0]
        self.py = stride * voxel_size[1]
        self.H, self.W = out_hw
        self.min_overlap = min_overlap
        self.min_radius = min_radius
        self.max_objects = max_objects
        self.subpixel_peaks = subpixel_peaks

    def to_pixels(self, x, y):
        """Pixel coordinates (column, row; the map's index points are integers) of a point in
        metres; numbers or numpy arrays."""
        return (x - self.x0) / self.px, (y - self.y0) / self.py

    def positive_pixel(self, px, py):
        """The positive pixel (col, row) of a keypoint at pixel coordinates (px, py): truncated
        (integer peaks), or the nearest pixel inside the map (sub-pixel peaks)."""
        if not self.subpixel_peaks:
            return int(math.floor(px)), int(math.floor(py))
        ci, cj = int(math.floor(px + 0.5)), int(math.floor(py + 0.5))
        if 0 <= px < self.W and 0 <= py < self.H:
            ci, cj = min(ci, self.W - 1), min(cj, self.H - 1)
        return ci, cj

    def _draw_keypoint(self, heat, px, py, radius):
        """Draws one keypoint at pixel coordinates (px, py); returns its positive pixel."""
        ci, cj = self.positive_pixel(px, py)
        if not self.subpixel_peaks:
            draw_gaussian(heat, ci, cj, radius)
            return ci, cj
        draw_gaussian(heat, px, py, radius)
        if 0 <= px < self.W and 0 <= py < self.H:   # the positive is set to 1
            heat[cj, ci] = 1.0
        return ci, cj

    def __call__(self, boxes, names):
        C, H, W = len(self.classes), self.H, self.W
        center = np.zeros((C, H, W), np.float32)
        corner = np.zeros((C, H, W), np.float32)
        K = self.max_objects
        index = np.zeros(K, np.int64)           # row * W + col of each object's center pixel
        mask = np.zeros(K, np.float32)
        reg = np.zeros((K, 8), np.float32)      # dx, dy, z, l, w, h, cos, sin
        n = 0
        for box, name in zip(np.asarray(boxes).reshape(-1, 7), names):
            if name not in self.classes or n >= K:
                continue
            cx, cy = self.to_pixels(box[0], box[1])
            if not (0 <= cx < W and 0 <= cy < H):
                continue
            cls = self.classes.index(name)
            radius = gaussian_radius(box[4] / self.py, box[3] / self.px, self.min_overlap)
            radius = max(int(radius), self.min_radius)
            ci, cj = self._draw_keypoint(center[cls], cx, cy, radius)
            for qx, qy in bev_corners(box[None])[0]:
                # Each corner has an exact peak of 1 like the centre (spec §3).
                self._draw_keypoint(corner[cls], *self.to_pixels(qx, qy), radius)
            index[n] = cj * W + ci
            mask[n] = 1.0
            reg[n] = (cx - ci, cy - cj, box[2], box[3], box[4], box[5], math.cos(box[6]),
                      math.sin(box[6]))
            n += 1
        return {"center": center, "corner": corner, "index": index, "mask": mask, "reg": reg}
