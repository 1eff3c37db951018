#!/usr/bin/env python3
"""Time the golden model against cv2.ORB at 1, 4 and 8 pyramid levels on one 640x480 photograph.

Both run in this process on the same frame, one after the other in each round, so that both see
the same machine load; each figure is the median of --runs rounds, each timed run following an
untimed run of the same function (the model is memory-bound numpy: timed straight after
another function's run it took about 1.5x as long). cv2.ORB
has the same levels and scale factor as the model and is asked for as many features as it can
find (nfeatures=100000, FAST score, threshold_high, edge 31), so it describes every keypoint as
the model does; the float reference and the 500-feature default of cv2.ORB are shown at one
level for scale. The target (``docs/spec.md``) is model <= 5x cv2.ORB at every level count.

    python scripts/bench_model.py [--image skimage:astronaut] [--runs 15] [--levels 1 4 8]
                                  [--set k=v ...]
"""

import argparse
import os
import statistics
import sys
import time

import cv2
import numpy as np

from orbacc.model import OrbConfig, extract, reference
from orbacc.sim.images import load_image


def _medians_ms(fns, runs):
    """Median milliseconds of each function over ``runs`` rounds; in each round every function
    runs once untimed (so that its own data, not the previous function's, is in the caches)
    and once timed."""
    times = [[] for _ in fns]
    for _ in range(runs):
        for fn, out in zip(fns, times):
            fn()
            t = time.perf_counter()
            fn()
            out.append(time.perf_counter() - t)
    return [statistics.median(t) * 1e3 for t in times]


def _orb(config, levels, nfeatures=100000):
    return cv2.ORB_create(nfeatures=nfeatures, nlevels=levels, scaleFactor=config.scale_factor,
                          edgeThreshold=31, patchSize=31, fastThreshold=config.threshold_high,
                          scoreType=cv2.ORB_FAST_SCORE)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--image", default="skimage:astronaut")
    ap.add_argument("--runs", type=int, default=15)
    ap.add_argument("--levels", type=int, nargs="+", default=[1, 4, 8])
    ap.add_argument("--set", dest="overrides", nargs="+", action="extend", default=[])
    args = ap.parse_args(argv)
    base = OrbConfig().with_overrides(args.overrides)
    img, _ = load_image(args.image)
    img = cv2.resize(img, (base.width, base.height), interpolation=cv2.INTER_AREA)

    rows = []
    for levels in args.levels:
        config = base.replace(levels=levels)
        orb = _orb(config, levels)
        n_model = len(extract(img, config))
        n_orb = len(orb.detect(img, None))
        fns = [lambda: extract(img, config), lambda: orb.detectAndCompute(img, None)]
        names = [f"golden model, {levels} level(s)", f"cv2.ORB all features, {levels} level(s)"]
        counts = [n_model, n_orb]
        if levels == 1:
            ref_config = config.replace(gaussian="float", angle_bins=None)
            orb_500 = cv2.ORB_create(nlevels=1)
            fns += [lambda: reference.extract(img, ref_config),
                    lambda: orb_500.detectAndCompute(img, None)]
            names += ["float reference, 1 level", "cv2.ORB default (500, Harris), 1 level"]
            counts += [n_model, 500]
        ms = _medians_ms(fns, args.runs)
        rows.append((levels, list(zip(names, ms, counts))))

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"{args.image} resized to {base.width}x{base.height}, scale factor {base.scale_factor:g}; "
          f"cv2 {cv2.__version__}, numpy {np.__version__}, {cv2.getNumThreads()} OpenCV threads; "
          f"median of {args.runs}; load average {load:.1f} on {os.cpu_count()} cores")
    print(f"{'':42s} {'ms':>8s} {'keypoints':>10s} {'x ORB':>7s}")
    ratios = []
    for levels, lines in rows:
        orb_ms = lines[1][1]
        for name, ms, n in lines:
            print(f"{name:42s} {ms:8.2f} {n:10d} {ms / orb_ms:7.2f}")
        ratios.append((levels, lines[0][1] / orb_ms))
    print("ratio model / cv2.ORB: " + ", ".join(f"{r:.2f} at {lv} level(s)" for lv, r in ratios)
          + " (target <= 5)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
