"""The whole accelerator in amaranth.sim against ``orbacc.model.extract``, record for record.

Small frames (64 x 64, border 21) because the Python simulator runs about 600 cycles/s on the
full core; the cocotb regressions run larger frames on Icarus and Verilator.
"""

import sys

import numpy as np
import pytest
import skimage.data
from amaranth.sim import Simulator

from orbacc.hw.top import OrbTop
from orbacc.model import OrbConfig, extract, records, video

W = H = 64
BASE = dict(width=W, height=H, border=21, cell_size=16, angle_bins=8)


def _frames():
    cam = skimage.data.camera()
    ast = skimage.data.astronaut()[..., 1]
    noise = np.random.default_rng(1).integers(0, 256, (H, W), dtype=np.uint8)
    return {"camera": cam[200:264, 200:264].copy(), "astronaut": ast[100:164, 150:214].copy(),
            "noise": noise, "flat": np.full((H, W), 255, np.uint8)}


FRAMES = _frames()


async def drive(ctx, dut, beats, footers, valid=lambda c: True, ready=lambda c: True,
                before=None, timeline=None):
    """Offer ``beats`` (pixel, tuser, tlast) and collect the output until ``footers`` footers
    have left; return the output beats ``(tdata, tlast)`` of each frame.

    The source rule of ``orbacc.model.cycles``: at cycle n the next beat is offered when
    ``valid(n)`` and held until taken; ``m_axis.tready`` is ``ready(n)``. ``before(ctx, i)``,
    if given, runs before each cycle with the index of the next beat (the place to write
    run-time inputs such as the thresholds). ``timeline``, if given, is a dict that receives
    the cycles of the accepted inputs, the outputs ``(cycle, is_footer)`` and the stalls.
    """
    out, frame = [], []
    inputs, outputs, stalls = [], [], []
    i, cycle, offering = 0, 0, False
    while len(out) < footers:
        if before is not None:
            before(ctx, i)
        if not offering and i < len(beats) and valid(cycle):
            offering = True
            p, u, last = beats[i]
            ctx.set(dut.s_axis.tdata, p)
            ctx.set(dut.s_axis.tuser, u)
            ctx.set(dut.s_axis.tlast, last)
        ctx.set(dut.s_axis.tvalid, int(offering))
        rdy = int(ready(cycle))
        ctx.set(dut.m_axis.tready, rdy)
        await ctx.delay(1e-9)
        accepted = offering and ctx.get(dut.s_axis.tready)
        if accepted:
            inputs.append(cycle)
        elif offering:
            stalls.append(cycle)
        if rdy and ctx.get(dut.m_axis.tvalid):
            frame.append((ctx.get(dut.m_axis.tdata), ctx.get(dut.m_axis.tlast)))
            outputs.append((cycle, bool(frame[-1][1])))
            if frame[-1][1]:
                out.append(frame)
                frame = []
        await ctx.tick()
        cycle += 1
        if accepted:
            i, offering = i + 1, False
        assert cycle < 8 * len(beats) + 40000, "the core stopped"
    if timeline is not None:
        timeline.update(inputs=inputs, outputs=outputs, stalls=stalls)
    return out


# amaranth.sim compiles a memory write as one Python expression per bit of the word: the raw
# line buffer of 54 rows at eight lanes (3,456 bits) nests deeper than Python's default limit of
# 1,000 allows the compiler. Raised on import, not inside a test (Hypothesis, which drives
# ``simulate`` in tb/test_stream_fuzz.py, refuses a limit changed during a test).
sys.setrecursionlimit(max(sys.getrecursionlimit(), 20000))


def simulate(top, bench):
    sim = Simulator(top)
    sim.add_clock(1e-8)
    sim.add_testbench(bench)
    sim.run()


def run_stream(config, beats, footers, valid=lambda cycle: True, ready=lambda cycle: True):
    """Drive raw beats through a fresh core; return the output beats of each frame."""
    dut = OrbTop(config)
    out = []

    async def bench(ctx):
        out.extend(await drive(ctx, dut, beats, footers, valid, ready))

    simulate(dut, bench)
    return out


def run_frames(config, frames, ready=lambda cycle: True):
    """Stream frames back to back through the core; return the output beats of each frame."""
    beats = [b for img in frames for b in video.beats_of(img, config.pixels_per_clock)]
    return run_stream(config, beats, len(frames), ready=ready)


def check(config, names, also=None, **kwargs):
    """The records and footer of each frame against the model; ``also(name, beats)``, if
    given, checks more of each frame's beats."""
    frames = [FRAMES[n] for n in names]
    for name, img, beats in zip(names, frames, run_frames(config, frames, **kwargs)):
        want = extract(img, config)
        keypoints, footer = records.decode(beats)
        assert keypoints == want.records(), name
        assert footer == want.footer, name
        if also is not None:
            also(name, beats)


@pytest.mark.parametrize("changes,names", [
    ({}, ["camera", "astronaut"]),                    # back to back, no reset
    ({"angle_bins": 32, "score": "sad"}, ["noise"]),
    ({"blur_before_fast": True, "fast_arc": 12}, ["camera"]),
    ({"cell_size": 0, "gaussian": 10}, ["astronaut", "flat"]),
    ({"band_capacity": 4, "cell_size": 8}, ["noise"]),  # band overflow, counted
    # Bands of 32 rows: every start waits 15 rows for its band's decision, the last ones in
    # the flush; two engines, so that some keypoints are dropped.
    ({"cell_size": 32, "engines": 2}, ["camera", "noise"]),
    # Two pixels per clock: the records of one pixel per clock; and with two engines, whose
    # waits for the bins drop keypoints (orbacc.model.engine's rule at two lanes).
    ({"pixels_per_clock": 2}, ["camera", "astronaut", "noise"]),
    ({"pixels_per_clock": 2, "engines": 2, "cell_size": 32}, ["camera", "noise"]),
    # Four and eight: up to two and four candidates a beat, the keypoints of a beat starting
    # one a cycle; with a beat across two cells (eight lanes, and four with the blur first,
    # whose candidate offset is 7), two engines that drop, bands of 32 rows.
    ({"pixels_per_clock": 4}, ["camera", "astronaut", "noise"]),
    ({"pixels_per_clock": 8}, ["camera", "astronaut", "noise"]),
    ({"pixels_per_clock": 4, "engines": 2, "cell_size": 32}, ["camera", "noise"]),
    pytest.param({"pixels_per_clock": 8, "engines": 2, "cell_size": 32}, ["noise"],
                 marks=pytest.mark.slow),
    pytest.param({"pixels_per_clock": 4, "blur_before_fast": True, "threshold_low": 4,
                  "threshold_high": 12}, ["noise", "astronaut"], marks=pytest.mark.slow),
], ids=["default", "bins32-sad", "blur-arc12", "cells0-q10", "overflow", "cells32-late-starts",
        "lanes2", "lanes2-engines2", "lanes4", "lanes8", "lanes4-engines2", "lanes8-engines2",
        "lanes4-blur"])
def test_top_bit_exact(changes, names):
    check(OrbConfig(**{**BASE, **changes}), names)


def test_top_output_backpressure():
    rng = np.random.default_rng(7)
    pattern = rng.random(200000) < 0.3
    check(OrbConfig(**BASE), ["noise"], ready=lambda c: bool(pattern[c % len(pattern)]))


def test_malformed_frames_are_flagged_and_the_next_is_exact():
    config = OrbConfig(**BASE)
    cam, ast, noise = FRAMES["camera"], FRAMES["astronaut"], FRAMES["noise"]
    good = video.beats_of
    short = good(ast)
    short = short[:30 * W + 10] + [(short[30 * W + 10][0], 0, 1)] + short[30 * W + 11:]  # tlast early
    long_ = [b if i != 20 * W + W - 1 else (b[0], 0, 0) for i, b in enumerate(good(noise))]
    stream = (good(cam) + short + good(cam)
              + [(7, 0, 0)] * 5                            # junk between frames: bit 2 next
              + long_ + good(ast)[:40 * W] + good(cam)     # long line; early start of frame
              + good(noise))
    frames = video.frames(stream, config)
    assert [f.errors for f in frames] == [0, 1, 0, 5, 2, 0, 0]
    got = run_stream(config, stream, len(frames),
                     valid=lambda c: (c * 7919) % 11 != 0)  # and some tvalid gaps
    for n, (frame, beats) in enumerate(zip(frames, got)):
        want = extract(frame.image, config)
        keypoints, footer = records.decode(beats)
        assert footer == {**want.footer, "errors": frame.errors}, n
        assert keypoints == want.records(), n


def test_thresholds_change_at_the_next_start_of_frame():
    config = OrbConfig(**BASE)
    dut = OrbTop(config)
    frames = [FRAMES["camera"], FRAMES["camera"], FRAMES["astronaut"]]
    # (high, low) written in the middle of frame k, taking effect from frame k + 1.
    writes = [(40, 15), (10, 3), (10, 3)]
    beats = [b for img in frames for b in video.beats_of(img)]
    n = W * H
    out = []

    def before(ctx, i):
        k, pos = divmod(i, n)
        if pos == n // 2 and k < len(writes):
            ctx.set(dut.threshold_high, writes[k][0])
            ctx.set(dut.threshold_low, writes[k][1])

    async def bench(ctx):
        out.extend(await drive(ctx, dut, beats, len(frames), before=before))

    simulate(dut, bench)
    used = [(config.threshold_high, config.threshold_low)] + writes[:-1]
    for img, (high, low), beats in zip(frames, used, out):
        want = extract(img, config.replace(threshold_high=high, threshold_low=low))
        keypoints, footer = records.decode(beats)
        assert keypoints == want.records() and footer == want.footer, (high, low)
    assert len(out[1]) != len(out[0])        # the change is visible


def test_thresholds_of_an_early_start_of_frame():
    """An early start of frame waits while the frame before it is padded; its thresholds are
    those of the cycle it was accepted in, not those of the cycle its frame begins."""
    config = OrbConfig(**BASE)
    dut = OrbTop(config)
    cut = 2000
    beats = video.beats_of(FRAMES["noise"])[:cut] + video.beats_of(FRAMES["camera"])
    late = (40, 12)
    out, written = [], []

    def before(ctx, i):
        if i == cut + 1 and not written:           # the cycle after the start was taken
            ctx.set(dut.threshold_high, late[0])
            ctx.set(dut.threshold_low, late[1])
            written.append(i)

    async def bench(ctx):
        out.extend(await drive(ctx, dut, beats, 2, before=before))

    simulate(dut, bench)
    want = extract(FRAMES["camera"], config)
    other = extract(FRAMES["camera"], config.replace(threshold_high=late[0],
                                                     threshold_low=late[1]))
    assert want.records() != other.records()            # the rule is visible
    keypoints, footer = records.decode(out[1])
    assert footer == want.footer and keypoints == want.records()


def test_reset_in_mid_frame_recovers():
    from amaranth.hdl import ClockDomain, Module

    config = OrbConfig(**BASE)
    dut = OrbTop(config)
    top = Module()
    top.domains.sync = sync = ClockDomain("sync")  # a reset the testbench drives
    top.submodules.dut = dut
    half = FRAMES["noise"].ravel()[: W * H // 2]
    full = FRAMES["camera"]
    out = []

    async def bench(ctx):
        ctx.set(dut.m_axis.tready, 1)
        for i, p in enumerate(half):                    # half a frame, then reset
            ctx.set(dut.s_axis.tvalid, 1)
            ctx.set(dut.s_axis.tdata, int(p))
            ctx.set(dut.s_axis.tuser, int(i == 0))
            ctx.set(dut.s_axis.tlast, int(i % W == W - 1))
            await ctx.tick()
        ctx.set(dut.s_axis.tvalid, 0)
        ctx.set(sync.rst, 1)
        await ctx.delay(3e-8)                            # three clock edges in reset
        ctx.set(sync.rst, 0)
        await ctx.tick()
        out.extend(await drive(ctx, dut, video.beats_of(full), 1))

    simulate(top, bench)
    want = extract(full, config)
    keypoints, footer = records.decode(out[0])
    assert keypoints == want.records() and footer == want.footer
