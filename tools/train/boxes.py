"""Box geometry on the runtime's box convention ([x, y, z, l, w, h, theta], geometric center)."""

import numpy as np


def bev_corners(boxes):
    """[N, 7] -> [N, 4, 2] BEV corners, counter-clockwise."""
    boxes = np.asarray(boxes, np.float64).reshape(-1, 7)
    c, s = np.cos(boxes[:, 6]), np.sin(boxes[:, 6])
    hl, hw = boxes[:, 3] / 2, boxes[:, 4] / 2
    local = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], np.float64)
    lx = local[None, :, 0] * hl[:, None]
    ly = local[None, :, 1] * hw[:, None]
    x = boxes[:, None, 0] + lx * c[:, None] - ly * s[:, None]
    y = boxes[:, None, 1] + lx * s[:, None] + ly * c[:, None]
    return np.stack([x, y], axis=-1)


def points_in_boxes(points, boxes, enlarge=0.0):
    """[P, >=3] points, [N, 7] boxes -> bool [N, P]: inside the 3D box (grown by `enlarge` m)."""
    boxes = np.asarray(boxes, np.float64).reshape(-1, 7)
    if boxes.shape[0] == 0 or points.shape[0] == 0:
        return np.zeros((boxes.shape[0], points.shape[0]), bool)
    d = points[None, :, :3] - boxes[:, None, :3]
    c, s = np.cos(boxes[:, 6])[:, None], np.sin(boxes[:, 6])[:, None]
    lx = d[..., 0] * c + d[..., 1] * s
    ly = -d[..., 0] * s + d[..., 1] * c
    return ((np.abs(lx) <= boxes[:, 3:4] / 2 + enlarge) & (np.abs(ly) <= boxes[:, 4:5] / 2 + enlarge)
            & (np.abs(d[..., 2]) <= boxes[:, 5:6] / 2 + enlarge))


def points_in_footprints(points, boxes, enlarge=0.0):
    """Like points_in_boxes, but any height: the BEV footprint. -> bool [P] (inside any box)."""
    boxes = np.asarray(boxes, np.float64).reshape(-1, 7).copy()
    if boxes.shape[0] == 0:
        return np.zeros(points.shape[0], bool)
    boxes[:, 5] = 1e6
    return points_in_boxes(points, boxes, enlarge).any(axis=0)


def _separated(a, b):
    """Separating-axis test of two convex quads [4, 2]: True if they do not overlap."""
    for poly in (a, b):
        for i in range(4):
            e = poly[(i + 1) % 4] - poly[i]
            n = np.array([-e[1], e[0]])
            pa, pb = a @ n, b @ n
            if pa.max() < pb.min() or pb.max() < pa.min():
                return True
    return False


def bev_collides(box, others, margin=0.0):
    """Does box [7] overlap any of others [N, 7] in BEV (each grown by `margin` m)?"""
    others = np.asarray(others, np.float64).reshape(-1, 7)
    if others.shape[0] == 0:
        return False
    grow = np.array([0, 0, 0, 2 * margin, 2 * margin, 0, 0])
    a = bev_corners(np.asarray(box) + grow)[0]
    radius = np.hypot(box[3], box[4]) / 2 + margin
    cb = bev_corners(others + grow)
    for j in range(others.shape[0]):
        rb = np.hypot(others[j, 3], others[j, 4]) / 2 + margin
        if np.hypot(box[0] - others[j, 0], box[1] - others[j, 1]) > radius + rb:
            continue
        if not _separated(a, cb[j]):
            return True
    return False


def _clip(poly, a, b):
    """Sutherland-Hodgman: the part of convex poly [n, 2] left of the directed edge a -> b."""
    out = []
    n = len(poly)
    side = lambda p: (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])  # noqa: E731
    for i in range(n):
        p, q = poly[i], poly[(i + 1) % n]
        sp, sq = side(p), side(q)
        if sp >= 0:
            out.append(p)
        if (sp >= 0) != (sq >= 0):
            t = sp / (sp - sq)
            out.append(p + t * (q - p))
    return out


def _area(poly):
    if len(poly) < 3:
        return 0.0
    p = np.asarray(poly)
    return 0.5 * abs(np.dot(p[:, 0], np.roll(p[:, 1], -1)) - np.dot(p[:, 1], np.roll(p[:, 0], -1)))


def bev_iou(a, b):
    """Rotated BEV IoU of two boxes [7]."""
    ca, cb = bev_corners(a)[0], bev_corners(b)[0]
    inter = list(ca)
    for i in range(4):
        inter = _clip(inter, cb[i], cb[(i + 1) % 4])
        if not inter:
            return 0.0
    ia = _area(inter)
    union = a[3] * a[4] + b[3] * b[4] - ia
    return ia / union if union > 0 else 0.0
