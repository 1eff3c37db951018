#!/usr/bin/env python3
"""Speed of the cocotb runs of the full core on Verilator and Icarus (``orbacc.sim.simulate.backends``).

For each simulator: the time to generate and build the core, the cycles per second of the
lean driver (``sim/simulate/cocotb_core.py``) and of cocotbext-axi's source and sink on the same frame,
and three baselines while the core takes a pixel every cycle: the simulator with no Python
per cycle, with one edge await per cycle, and with an await, a read and a write per cycle
(the lean driver's least work). The split between them says what limits the speed. Verilator
streams a VGA frame (scikit-image's astronaut, 640 x 480, ``cv2.INTER_AREA``, default
configuration); Icarus a 64 x 64 crop (border 21, cells of 16). The targets of ``docs/spec.md``:
at least 30 000 cycles/s and a VGA frame within 20 s on Verilator.

Builds go to ``sim_build/top-<name>-<sim>/`` (the folders of ``tb/test_cocotb_top.py``), so a
warm build is reused; ``--cold`` deletes the folder first to time a build from scratch.

    python scripts/bench_sim.py                    # both simulators
    python scripts/bench_sim.py --sims verilator --cold
    python scripts/bench_sim.py --lanes 1 8        # Verilator, VGA: pixels/s at P = 1 and 8

With ``--lanes`` the script streams the VGA frame through the default core at each P on
Verilator (lean driver, records checked against the model) and prints cycles/s and
simulated pixels/s side by side, relative to the first P, with what limits it.
"""

import argparse
import shutil
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import skimage.data

from orbacc.model import OrbConfig, extract
from orbacc.sim.simulate import backends, runner

ROOT = Path(__file__).resolve().parents[1]
BUILD_ROOT = ROOT / "sim_build"

def _setups():
    """(build folder name, configuration, frame, label) per simulator."""
    astronaut = cv2.cvtColor(skimage.data.astronaut(), cv2.COLOR_RGB2GRAY)
    vga = cv2.resize(astronaut, (640, 480), interpolation=cv2.INTER_AREA)
    camera = skimage.data.camera()
    small = OrbConfig(width=64, height=64, border=21, cell_size=16)
    return {
        "verilator": ("vga", OrbConfig(), vga, "astronaut 640x480"),
        "icarus": ("defaults", small, np.ascontiguousarray(camera[184:248, 218:282]),
                   "camera crop 64x64"),
    }


def _limit(lean, base):
    """One sentence on what bounds the lean driver's speed.

    The Python cost per cycle is the baselines' difference (constant pixels: the simulator's
    own cost is then small and the same in both); the rest of a lean cycle is the simulator's.
    """
    diff = 1 / base["await_read_write"] - 1 / base["simulator_alone"]
    python = max(0.0, diff)
    share = min(1.0, python * lean)
    cost = (f"{python * 1e6:.1f} us" if diff > 0 else
            f"less than the baselines' noise ({-diff * 1e6:.0f} us)")
    text = (f"Python costs {cost} per cycle, {100 * share:.0f} % of a lean cycle "
            f"({1e6 / lean:.1f} us); the simulator's evaluation of the core is the other "
            f"{100 * (1 - share):.0f} %")
    if lean < 0.5 * base["simulator_alone"]:
        text += (f"; the frame's signal activity makes the simulator "
                 f"{base['simulator_alone'] / lean:.0f}x slower than with a constant pixel")
    return text + (", so the simulator is the limit" if share < 0.5 else
                   ", so Python per-cycle work is the limit")


def bench(sim, cold, baseline_cycles):
    name, config, frame, label = _setups()[sim]
    found, reason = backends.simulator_available(sim)
    if not found:
        print(f"{sim}: skipped ({reason})")
        return True
    build_dir = BUILD_ROOT / f"top-{name}-{sim}"
    if cold:
        shutil.rmtree(build_dir, ignore_errors=True)
    print(f"{sim}: {label}, {config.width}x{config.height}, build folder {build_dir}")
    started = time.perf_counter()
    base, times = backends.simulator_baseline(config, sim, build_dir=build_dir,
                                              cycles=baseline_cycles)
    print(f"  generate {times['generate_seconds']:.1f} s, build {times['build_seconds']:.1f} s"
          f" ({'cold' if cold else 'as cached; --cold for a build from scratch'})")
    print(f"  baselines, constant pixel streaming ({baseline_cycles} cycles each): simulator "
          f"alone {base['simulator_alone']:,.0f} cycles/s, one edge await per cycle "
          f"{base['one_await']:,.0f}, await + read + write {base['await_read_write']:,.0f}")
    rates = {}
    for driver in ("lean", "axi"):
        t0 = time.perf_counter()
        done = backends.run_frames([frame], config, sim, build_dir=build_dir, names=[label],
                                   driver=driver, check=False)
        wall = time.perf_counter() - t0
        m = done.metrics
        rates[driver] = m["cycles_per_second"]
        print(f"  {driver:4s} driver: {m['cycles']:,} cycles ({m['frames'][0]['footer']:,} to the "
              f"footer) in {m['seconds']:.2f} s: {m['cycles_per_second']:,.0f} cycles/s; "
              f"whole run {wall:.1f} s (simulator start-up and set-up included)")
        if driver == "lean":
            lean_done = done
    t0 = time.perf_counter()
    want = extract(frame, config)
    model_seconds = time.perf_counter() - t0
    got = backends.features_from_beats(lean_done.beats[0], config)
    same = got.records() == want.records() and got.footer == want.footer
    print(f"  output equals the model: {same} ({len(got)} keypoints; model {model_seconds:.2f} s)")
    faster = max(rates, key=rates.get)
    print(f"  faster driver: {faster} ({rates[faster] / min(rates.values()):.1f}x)")
    print(f"  limit: {_limit(rates['lean'], base)}")
    if sim == "verilator":
        ok = rates["lean"] >= 30000
        print(f"  target >= 30 000 cycles/s: {'met' if ok else 'NOT met'}; VGA frame "
              f"{lean_done.metrics['seconds']:.1f} s in the loop (target <= 20 s)")
    print(f"  total {time.perf_counter() - started:.1f} s")
    return same


def bench_lanes(lanes_list, cold):
    """Verilator on the VGA astronaut at each P of ``lanes_list``; returns whether every run's
    records equal the model's."""
    _, _, frame, label = _setups()["verilator"]
    found, reason = backends.simulator_available("verilator")
    if not found:
        print(f"verilator: skipped ({reason})")
        return True
    rows, ok = [], True
    for lanes in lanes_list:
        config = OrbConfig(pixels_per_clock=lanes)
        build_dir = BUILD_ROOT / ("top-vga-verilator" if lanes == 1 else
                                  f"top-vga-lanes{lanes}-verilator")
        if cold:
            shutil.rmtree(build_dir, ignore_errors=True)
        t0 = time.perf_counter()
        done = backends.run_frames([frame], config, "verilator", build_dir=build_dir,
                                   names=[label], check=False)
        wall = time.perf_counter() - t0
        got = backends.features_from_beats(done.beats[0], config)
        want = extract(frame, config)
        same = got.records() == want.records() and got.footer == want.footer
        ok &= same
        m = done.metrics
        pixels = frame.size / m["seconds"]
        base, _ = backends.simulator_baseline(config, "verilator", build_dir=build_dir,
                                              cycles=30000)
        rows.append((lanes, m["cycles"], m["seconds"], m["cycles_per_second"], pixels, wall, same,
                     base["simulator_alone"]))
    print(f"verilator, {label}, default core, lean driver (records checked against the model)")
    print(f"  {'P':>2} {'cycles':>9} {'loop s':>7} {'cycles/s':>9} {'pixels/s':>10} "
          f"{'x P=' + str(rows[0][0]):>7} {'alone/s':>9} {'run s':>6}  equal")
    for lanes, cyc, sec, cps, pps, wall, same, alone in rows:
        print(f"  {lanes:>2} {cyc:>9,} {sec:>7.1f} {cps:>9,.0f} {pps:>10,.0f} "
              f"{pps / rows[0][4]:>7.2f} {alone:>9,.0f} {wall:>6.1f}  {same}")
    print("  (alone/s: cycles/s of the simulator with a constant pixel and no Python per cycle)")
    first, last = rows[0], rows[-1]
    if len(rows) > 1:
        beats = frame.size // last[0]
        print(f"  limit: a cycle at P = {last[0]} costs {first[3] / last[3]:.1f}x one at P = "
              f"{first[0]} in the loop and {first[7] / last[7]:.1f}x with the simulator alone "
              f"(it evaluates {last[0]} lanes of every stage and {last[0]}-lane engine rings), "
              f"and the frame takes {last[1]:,} cycles for its {beats:,} beats (the engines "
              f"hold the input), so pixels/s change {last[4] / first[4]:.2f}x for "
              f"{last[0] // first[0]}x the pixels a beat")
    return ok


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sims", nargs="+", default=list(runner.SIMULATORS),
                        choices=runner.SIMULATORS)
    parser.add_argument("--cold", action="store_true", help="delete the build folders first")
    parser.add_argument("--baseline-cycles", type=int, default=None,
                        help="cycles of each baseline (default 30000 Verilator, 1500 Icarus)")
    parser.add_argument("--lanes", nargs="+", type=int, choices=(1, 2, 4, 8),
                        help="Verilator only: the VGA frame at each of these pixels_per_clock")
    args = parser.parse_args(argv)
    if args.lanes:
        return 0 if bench_lanes(args.lanes, args.cold) else 1
    versions = runner.simulator_versions()
    print("versions: " + "; ".join(f"{k} {v}" for k, v in versions.items()))
    ok = True
    for sim in args.sims:
        cycles = args.baseline_cycles or (30000 if sim == "verilator" else 1500)
        ok &= bench(sim, args.cold, cycles)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
