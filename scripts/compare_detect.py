#!/usr/bin/env python3
"""Compare two ``orbacc detect`` JSON files record by record and print the differences.

    python scripts/compare_detect.py out/astronaut.model.json out/astronaut.verilator.json

Exit status 0 when keypoints and footers are identical, 1 otherwise.
"""

import json
import sys


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print("usage: compare_detect.py A.json B.json", file=sys.stderr)
        return 2
    a, b = (json.load(open(p)) for p in argv)
    diffs = [k for k, (x, y) in enumerate(zip(a["keypoints"], b["keypoints"])) if x != y]
    diffs += list(range(min(len(a["keypoints"]), len(b["keypoints"])),
                        max(len(a["keypoints"]), len(b["keypoints"]))))
    footer = a["footer"] == b["footer"]
    print(f"{a['backend']} vs {b['backend']}: {len(a['keypoints'])} and {len(b['keypoints'])} "
          f"keypoints, {len(diffs)} differing records, footers "
          f"{'equal' if footer else 'differ'}")
    for k in diffs[:5]:
        print(f"  record {k}: {a['keypoints'][k] if k < len(a['keypoints']) else None} "
              f"!= {b['keypoints'][k] if k < len(b['keypoints']) else None}")
    return 0 if not diffs and footer else 1


if __name__ == "__main__":
    sys.exit(main())
