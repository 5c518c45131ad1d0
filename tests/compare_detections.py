#!/usr/bin/env python3
"""Two `centernet3d detect` JSON outputs hold the same boxes (box_compare.py's tolerances).

  compare_detections.py ACTUAL.json REFERENCE.json

Prints the box count, whether the box lists are bit-identical, and the worst differences.
Exits 1 when a box differs beyond the tolerances or the counts differ, and when the reference
has no box at all (a comparison of nothing proves nothing).
"""

import json
import sys

from box_compare import compare_boxes


def main():
    if len(sys.argv) != 3:
        raise SystemExit(__doc__)
    actual, reference = (json.load(open(path))["boxes"] for path in sys.argv[1:3])
    worst, failures = compare_boxes(actual, reference)
    if not reference:
        failures.append("the reference has no boxes")
    print(f"boxes {len(actual)} vs {len(reference)}, bit-identical: {actual == reference}, "
          f"worst score {worst['score']:.2e}, box {worst['metre']:.2e} m, yaw {worst['yaw']:.2e} rad")
    for failure in failures:
        print("FAIL", failure)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
