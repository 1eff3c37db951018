#!/usr/bin/env python3
"""Time the golden model against cv2.ORB (nlevels=1) on the same 640x480 photograph.

Both run in this process on the same frame; each figure is the median of --runs runs after one
warm-up. cv2.ORB is asked for as many features as it can find (nfeatures=100000, FAST score,
threshold 20, edge 31), so it computes as many descriptors as the model does; the line
"cv2.ORB default" is the 500-feature default for scale. The target (``docs/spec.md``) is
model <= 5x ORB.

    python scripts/bench_model.py [--image skimage:astronaut] [--runs 15] [--set k=v ...]
"""

import argparse
import statistics
import sys
import time

import cv2
import numpy as np

from orbacc.model import OrbConfig, extract, reference
from orbacc.sim.images import load_image


def _median_ms(fn, runs):
    fn()
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times) * 1e3


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--image", default="skimage:astronaut")
    ap.add_argument("--runs", type=int, default=15)
    ap.add_argument("--set", dest="overrides", nargs="+", action="extend", default=[])
    args = ap.parse_args(argv)
    config = OrbConfig().with_overrides(args.overrides)
    img, _ = load_image(args.image)
    img = cv2.resize(img, (config.width, config.height), interpolation=cv2.INTER_AREA)

    orb_all = cv2.ORB_create(nfeatures=100000, nlevels=1, edgeThreshold=31, patchSize=31,
                             fastThreshold=config.threshold_high, scoreType=cv2.ORB_FAST_SCORE)
    orb_500 = cv2.ORB_create(nlevels=1)
    n_orb = len(orb_all.detect(img, None))
    n_model = len(extract(img, config))
    rows = [
        ("golden model (orbacc.model.extract)", _median_ms(lambda: extract(img, config), args.runs), n_model),
        ("float reference", _median_ms(lambda: reference.extract(img, config.replace(gaussian="float", angle_bins=None)), args.runs), n_model),
        ("cv2.ORB all features, FAST score", _median_ms(lambda: orb_all.detectAndCompute(img, None), args.runs), n_orb),
        ("cv2.ORB default (500, Harris)", _median_ms(lambda: orb_500.detectAndCompute(img, None), args.runs), 500),
    ]
    print(f"{args.image} resized to {config.width}x{config.height}; cv2 {cv2.__version__}, "
          f"numpy {np.__version__}, {cv2.getNumThreads()} OpenCV threads; median of {args.runs}")
    print(f"{'':40s} {'ms':>8s} {'keypoints':>10s} {'x ORB':>7s}")
    base = rows[2][1]
    for name, ms, n in rows:
        print(f"{name:40s} {ms:8.2f} {n:10d} {ms / base:7.2f}")
    ratio = rows[0][1] / base
    print(f"ratio model / cv2.ORB = {ratio:.2f} (target <= 5)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
