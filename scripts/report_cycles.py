#!/usr/bin/env python3
"""Print, per configuration, the figures that size a system around the core.

For each configuration: the pipeline latency and footer latency, cycles per VGA frame (back to
back, no stall), the keypoints dropped for want of a free descriptor engine, and on scikit-image's photographs resized to the frame size: the peak records
in one band, the admitted candidates of the densest band (the band depth that never overflows),
the peak keypoint queue, the output-queue peak and the stall cycles with the output taking every
beat and with ``--ready-duty`` (0.5 by default). All figures come from the cycle-accurate model
(``orbacc.model.cycles``), which the regressions hold equal to the RTL.

    python scripts/report_cycles.py [--images camera astronaut ...] [--ready-duty 0.5]
"""

import argparse
import sys

import cv2
import numpy as np
from tqdm import tqdm

from orbacc.model import OrbConfig, cells, cycles, extract, fast, nms, timing, video
from orbacc.model.gaussian import blur
from orbacc.sim.images import load_image

CONFIGS = {
    "default": {},
    "cells 16": {"cell_size": 16},
    "no cells": {"cell_size": 0},
    "FAST-12 SAD": {"fast_arc": 12, "score": "sad"},
    "360 bins, blur first": {"angle_bins": 360, "blur_before_fast": True},
    "4 engines": {"engines": 4},
    "12 engines": {"engines": 12},
}


def admitted_peak(image, config):
    """Most admitted candidates in one band: the band depth at which nothing overflows."""
    b = blur(image, config.gaussian)
    c = fast.detect(b if config.blur_before_fast else image, config)
    k = nms.suppress(c, image.shape)
    y, x, strong = c.y[k], c.x[k], c.strong[k]
    inside = cells.in_border(y, x, config)
    y, x, strong = y[inside], x[inside], strong[inside]
    kept, _, _ = cells.band_buffer(y, x, strong, config.replace(band_capacity=65536))
    bands = y[kept] // config.band_rows
    return int(np.bincount(bands).max()) if len(bands) else 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--images", nargs="+", default=["camera", "astronaut", "coffee", "rocket",
                                                    "brick"])
    ap.add_argument("--ready-duty", type=float, default=0.5)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    args = ap.parse_args(argv)
    photos = {}
    for name in args.images:
        img, _ = load_image(f"skimage:{name}")
        photos[name] = cv2.resize(img, (args.width, args.height), interpolation=cv2.INTER_AREA)

    rows = []
    for label, changes in tqdm(CONFIGS.items(), desc="configurations", file=sys.stderr):
        config = OrbConfig(width=args.width, height=args.height, **changes)
        t = cycles.pipeline_timing(config)
        worst = {"band_records": 0, "admitted": 0, "keypoint_queue": 0, "output_queue": 0,
                 "stalls_free": 0, "stalls_slow": 0, "dropped": 0}
        for img in photos.values():
            beats = video.beats_of(img)
            free = cycles.simulate(beats, config)
            slow = cycles.simulate(beats, config, ready=cycles.duty(args.ready_duty, 1))
            worst["band_records"] = max(worst["band_records"], free.peaks["band_records"])
            worst["keypoint_queue"] = max(worst["keypoint_queue"], free.peaks["keypoint_queue"])
            worst["output_queue"] = max(worst["output_queue"], slow.peaks["output_queue"])
            worst["admitted"] = max(worst["admitted"], admitted_peak(img, config))
            worst["stalls_free"] = max(worst["stalls_free"], len(free.stalls))
            worst["stalls_slow"] = max(worst["stalls_slow"], len(slow.stalls))
            worst["dropped"] = max(worst["dropped"], extract(img, config).footer["dropped"])
        rows.append((label, config, t, worst))

    print(f"{args.width}x{args.height}, worst over {', '.join(args.images)}; "
          f"slow output = tready duty {args.ready_duty}")
    head = ("configuration", "latency", "footer", "cycles/frame", "band peak", "band depth",
            "admitted peak", "kp queue", "queue depth", "out q", "stalls", "stalls slow",
            "dropped")
    print(" | ".join(head))
    for label, config, t, w in rows:
        print(" | ".join(str(v) for v in (
            label, timing.INPUT + t["start_stage"] + timing.ENGINE_RESULT,
            cycles.footer_latency(config),
            cycles.frame_period(config), w["band_records"], config.band_depth, w["admitted"],
            w["keypoint_queue"], config.keypoint_queue_depth, w["output_queue"], w["stalls_free"],
            w["stalls_slow"], w["dropped"])))
    print("latency = cycles from the pixel that completes a keypoint's patch to its record; "
          "stalls = input cycles refused in one frame (the flush after the frame is "
          f"{rows[0][2]['flush'] + 1} of them; the rest wait for a free descriptor engine or, "
          "with the slow output, for a free beat of the output queue); "
          "band depth for zero overflow = admitted peak; dropped = surviving keypoints that "
          "found every engine copying a patch.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
