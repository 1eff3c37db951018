#!/usr/bin/env python3
"""Synthesize each stage of the core alone and print its resources and ECP5 Fmax.

Every stage of ``orbacc.hw`` is converted on its own (default configuration unless ``--set``)
and run through ``orbacc.sim.synthesis.synth.synthesize_verilog`` for each target (cached like any
synthesis). The ECP5 figures come from nextpnr with the stage inside the timing harness of
``synth.harness_verilog``, so its paths start and end at registers, as in the core. The full
core's row comes from ``synthesize`` (``--core``; tens of minutes on ECP5).

    python scripts/synth_stages.py [--target xilinx ecp5] [--stage fast cordic ...] [--core]
"""

import argparse
import sys

from amaranth.back import verilog
from tqdm import tqdm

from orbacc.hw.brief import Brief
from orbacc.hw.cells import Cells
from orbacc.hw.cordic import Cordic
from orbacc.hw.engine import BriefEngine
from orbacc.hw.fast import Fast
from orbacc.hw.gaussian import Gaussian
from orbacc.hw.linebuffer import LineBuffer
from orbacc.hw.moments import Moments
from orbacc.hw.nms import Nms
from orbacc.hw.records import Records
from orbacc.hw.resize import Resize
from orbacc.hw.video import VideoIn
from orbacc.model import ConfigError, OrbConfig
from orbacc.sim.synthesis import synth

STAGES = {
    "video": lambda c: VideoIn(c, flush=15),
    "raw_lines": lambda c: LineBuffer(c, rows=37, transparent=False),
    "gaussian": Gaussian,
    "fast": Fast,
    "nms": Nms,
    "moments": Moments,
    "cordic": Cordic,
    "brief": Brief,
    "engine": BriefEngine,
    "cells": Cells,
    "records": Records,
    # Level 1 from level 0 (a configuration of one level is given a second one to size it).
    "resize": lambda c: Resize(c if c.levels > 1 else c.replace(levels=2), 1),
}


def row(name, r):
    if r is None:
        return f"| {name} | error | | | |"
    if r["target"] == "xilinx":
        res = f"{r['lut']:,} LUT / {r['ff']:,} FF / {r['carry']:,} CARRY4 / {r['bram']:g} BRAM"
    else:
        res = f"{r['lut4']:,} LUT4 / {r['ff']:,} FF / {r['ebr']} EBR"
    fmax = "—"
    if r.get("fmax_mhz") is not None:
        cp = r.get("critical_path") or {}
        fmax = (f"{r['fmax_mhz']:.1f} MHz ({cp.get('delay_ns', 0):.1f} ns, "
                f"{cp.get('logic_steps', '?')} logic steps, {cp.get('from')} → {cp.get('to')})")
    elif r["target"] == "ecp5" and r.get("pnr"):
        fmax = "no register-to-register path"
    return f"| {name} | {r['target']} | {res} | {fmax} | {r['seconds']:.0f} s |"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--target", nargs="+", choices=synth.TARGETS, default=list(synth.TARGETS))
    ap.add_argument("--stage", nargs="+", choices=list(STAGES), default=list(STAGES))
    ap.add_argument("--set", action="append", default=[], metavar="K=V")
    ap.add_argument("--core", action="store_true", help="also the whole core")
    ap.add_argument("--timeout", type=float, default=None, help="seconds per tool run")
    args = ap.parse_args(argv)
    try:
        config = OrbConfig().with_overrides(args.set)
    except ConfigError as e:
        print(f"synth_stages: error: {e}", file=sys.stderr)
        return 2
    jobs = [(s, t) for s in args.stage for t in args.target]
    if args.core:
        jobs += [("core", t) for t in args.target]
    lines = ["| stage | target | resources | ECP5 Fmax (critical path) | time |",
             "|---|---|---|---|---|"]
    for name, target in tqdm(jobs, desc="synthesis", unit="run"):
        try:
            if name == "core":
                r = synth.synthesize(config, target, timeout=args.timeout)
            else:
                text = verilog.convert(STAGES[name](config), name=name, emit_src=False)
                r = synth.synthesize_verilog(text, name, target, timeout=args.timeout)
        except synth.SynthError as e:
            tqdm.write(f"{name} {target}: {e}")
            r = None
        lines.append(row(name, r))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
