"""Comparison of two `centernet3d detect` box lists (issue 7's tolerances), shared by the golden
parity check (check_reference_golden.py) and the Oclgrind-vs-PoCL check (compare_detections.py):
the same boxes in the same order with the same classes, scores within 1e-4, centres and sizes
within 1e-3 m (velocities within 1e-3 m/s), yaw within 1e-3 rad (mod 2 pi)."""

import math

SCORE_TOLERANCE = 1e-4
METRE_TOLERANCE = 1e-3
RADIAN_TOLERANCE = 1e-3


def compare_boxes(boxes, ref_boxes):
    """Returns (worst, failures): the largest score, metre and yaw differences, and a list of
    messages, empty when `boxes` equals `ref_boxes` within the tolerances."""
    failures = []
    if len(boxes) != len(ref_boxes):
        failures.append(f"{len(boxes)} boxes, the reference has {len(ref_boxes)}")
    worst = {"score": 0.0, "metre": 0.0, "yaw": 0.0}
    for i, (a, b) in enumerate(zip(boxes, ref_boxes)):
        if a["class"] != b["class"]:
            failures.append(f"box {i}: class {a['class']} != reference {b['class']}")
            continue
        worst["score"] = max(worst["score"], abs(a["score"] - b["score"]))
        worst["metre"] = max(worst["metre"], *(abs(a[k] - b[k]) for k in "xyzlwh"))
        turn = (a["yaw"] - b["yaw"]) % (2 * math.pi)
        worst["yaw"] = max(worst["yaw"], min(turn, 2 * math.pi - turn))
        if ("vx" in a) != ("vx" in b):
            failures.append(f"box {i}: velocity in one of the runtime and the reference only")
        elif "vx" in a:  # velocity models: m/s, held to the metre tolerance
            worst["metre"] = max(worst["metre"], abs(a["vx"] - b["vx"]), abs(a["vy"] - b["vy"]))
    if worst["score"] > SCORE_TOLERANCE or worst["metre"] > METRE_TOLERANCE or worst["yaw"] > RADIAN_TOLERANCE:
        failures.append(f"box values outside tolerance: {worst}")
    return worst, failures
