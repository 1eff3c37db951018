"""The cell filter and its queue of survivors (``hw/cells.py``) against ``model.cells.select``.

The top's timing is reproduced in the testbench: in the en-cycle in which the candidate stage
(``candidate_stage`` en-cycles behind the input) holds the beat (x, y), the candidate at
(x - 4, y - 4) arrives, and the start stage (``start_stage`` behind) holds the beat at which
the keypoint (x + 15, y - 21 - start_rows) starts: the head of the queue must then be that
keypoint if it survives, and it is popped. The pipeline holds at random (cycles without
``en``), so the decision stage runs on clock cycles of its own. Candidates are dense random
sets (any positions inside the border, random strong flags), so band overflow, all-weak cells,
weak candidates that a later strong one throws away, and bands decided long before or just in
time for their first start are exercised.
"""

import numpy as np
import pytest
from amaranth.sim import Simulator

from orbacc.hw.cells import Cells
from orbacc.model import OrbConfig, cells, timing

W = H = 64
NMS = 4


def _candidates(config, rng, density):
    ys, xs = np.nonzero(rng.random((H, W)) < density)
    inside = cells.in_border(ys, xs, config)
    ys, xs = ys[inside], xs[inside]
    return ys, xs, rng.integers(1, 255, len(ys)), rng.random(len(ys)) < 0.3


def _simulate(config, frames, hold, rng):
    """Run the frames; return per frame the keypoints popped at their starts and the counts
    read at ``frame_done``."""
    dut = Cells(config)
    t = timing.timing(config)
    C, S = t["candidate_stage"], t["start_stage"]
    desc = timing.DESCRIPTION_OFFSET + t["start_rows"]
    result = []

    async def bench(ctx):
        cycle = 0
        for ys, xs, score, strong in frames:
            cand = {(int(y), int(x)): (int(s), bool(st))
                    for y, x, s, st in zip(ys, xs, score, strong)}
            survive, _ = cells.select(ys, xs, strong, config)
            starts = {(int(x) - timing.START_OFFSET, int(y) + desc): (int(x), int(y))
                      for x, y in zip(xs[survive], ys[survive])}
            # The frame's beats, then the flush in raster order below it, as the video input.
            beats = [(x, y) for y in range(H) for x in range(W)]
            beats += [(k % W, H + k // W) for k in range(t["flush"])]
            popped = []
            n = 0                                     # en-cycles of this frame so far
            while n < len(beats) + max(C, S):
                en = rng.random() >= hold
                cx, cy = beats[n - C] if 0 <= n - C < len(beats) else (0, 0)
                sx, sy = beats[n - S] if 0 <= n - S < len(beats) else (0, 0)
                c = cand.get((cy - NMS, cx - NMS)) if en and n >= C else None
                px, py = beats[n + 1 - C] if 0 <= n + 1 - C < len(beats) else (0, 0)
                ctx.set(dut.en, en)
                ctx.set(dut.c_valid, c is not None)
                ctx.set(dut.c_x, max(cx - NMS, 0)); ctx.set(dut.c_y, max(cy - NMS, 0))
                ctx.set(dut.c_row, cy - NMS if n >= C else -NMS)
                ctx.set(dut.p_x, max(px - NMS, 0)); ctx.set(dut.p_y, max(py - NMS, 0))
                ctx.set(dut.c_score, c[0] if c else 0); ctx.set(dut.c_strong, c[1] if c else 0)
                ctx.set(dut.frame_done, 0)
                k = starts.get((sx, sy)) if en and n >= S else None
                ctx.set(dut.k_pop, k is not None)
                await ctx.delay(1e-9)
                if k is not None:
                    assert ctx.get(dut.k_rdy), f"keypoint {k} not at the head at its start"
                    head = (ctx.get(dut.k_x), ctx.get(dut.k_y))
                    assert head == k, f"head {head} at the start of {k}"
                    popped.append((ctx.get(dut.k_x), ctx.get(dut.k_y), ctx.get(dut.k_score),
                                   bool(ctx.get(dut.k_strong))))
                await ctx.tick()
                cycle += 1
                n += en
            ctx.set(dut.en, 0); ctx.set(dut.c_valid, 0); ctx.set(dut.k_pop, 0)
            ctx.set(dut.frame_done, 1)
            await ctx.delay(1e-9)
            counts = {"candidates": ctx.get(dut.candidates), "overflow": ctx.get(dut.overflow)}
            queue_empty = not ctx.get(dut.k_rdy)
            await ctx.tick()
            ctx.set(dut.frame_done, 0)
            result.append((popped, counts, queue_empty))

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(bench)
    sim.run()
    return result


@pytest.mark.parametrize("cell_size,capacity,density,hold", [
    (16, None, 0.2, 0.0),
    (8, 6, 0.3, 0.3),        # overflow in most bands, holds
    (32, 5, 0.3, 0.5),       # starts wait 15 rows for the decision, some into the flush
    (0, None, 0.2, 0.2),     # no cells: one-row bands
])
def test_cells_against_model(cell_size, capacity, density, hold):
    config = OrbConfig(width=W, height=H, border=21, cell_size=cell_size, angle_bins=8,
                       band_capacity=capacity)
    rng = np.random.default_rng(cell_size * 100 + (capacity or 0))
    frames = [_candidates(config, rng, density) for _ in range(2)]
    if cell_size == 0:                   # without cells NMS ran at threshold_high: all strong
        frames = [(y, x, s, np.ones_like(st)) for y, x, s, st in frames]
    for (ys, xs, score, strong), (popped, counts, empty) in zip(
            frames, _simulate(config, frames, hold, rng)):
        survive, overflow = cells.select(ys, xs, strong, config)
        assert popped == [(int(x), int(y), int(s), bool(st)) for x, y, s, st in
                          zip(xs[survive], ys[survive], score[survive], strong[survive])]
        assert counts == {"candidates": len(ys), "overflow": overflow}
        assert empty
        if cell_size:
            assert survive.sum() < len(ys)   # the rule threw something away
