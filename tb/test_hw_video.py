"""``hw/video.py`` (``VideoIn``) against ``model/video.py`` with 1, 2, 4 and 8 pixels per clock.

The reference is the model's :func:`orbacc.model.video.frames`: the frames (pixels, zero where
padded) and error flags the core makes of a stream of beats, malformed ones included. The
bench drives random streams of well-formed and broken frames with random ``tvalid`` and
``stall``, rebuilds each frame from the ``en``/``pixel``/``x``/``y`` outputs and its flags from
``errors`` at ``frame_done``, and checks the flush: ``flush`` steps in raster order below the
frame, P positions each.
"""

import numpy as np
import pytest

from orbacc.hw.video import VideoIn
from orbacc.model import OrbConfig
from orbacc.model import video as model_video
from hwsim import run

W, H = 64, 64


def _config(lanes):
    return OrbConfig(width=W, height=H, border=21, cell_size=0, angle_bins=8,
                     pixels_per_clock=lanes)


def _stream(rng, lanes):
    """Beats of a few frames, some broken: (pixel, tuser, tlast)."""
    beats = []
    per_line = W // lanes
    for kind in ["good", "short", "good", "long", "early", "good", "junk", "good", "sof_tlast",
                 "good"]:
        image = rng.integers(0, 256, (H, W), dtype=np.uint8)
        frame = model_video.beats_of(image, lanes)
        if kind == "short":               # tlast one beat early in line 3
            i = 3 * per_line + per_line - 2
            frame[i] = (frame[i][0], 0, 1)
        elif kind == "long":              # no tlast at the end of line 2
            i = 2 * per_line + per_line - 1
            frame[i] = (frame[i][0], 0, 0)
        elif kind == "early":             # the frame stops after 5 lines
            frame = frame[:5 * per_line]
        elif kind == "junk":              # beats outside a frame
            frame = [(int.from_bytes(rng.bytes(lanes), "little"), 0, int(rng.random() < 0.2))
                     for _ in range(7)]
        elif kind == "sof_tlast":
            frame[0] = (frame[0][0], 1, 1)
        beats += frame
    return beats


@pytest.mark.parametrize("lanes", [1, 2, 4, 8])
def test_video_lanes_against_model(lanes):
    config = _config(lanes)
    flush = 2 * (W // lanes) + 3                # wraps onto two rows below the frame
    dut = VideoIn(config, flush=flush)
    rng = np.random.default_rng(lanes)
    beats = _stream(rng, lanes)
    want = [f for f in model_video.frames(beats, config) if f.complete]
    got = []

    async def bench(ctx):
        i, image, flushed, cycles = 0, None, [], 0
        while len(got) < len(want):
            cycles += 1
            assert cycles < 40 * len(beats), "the stream stopped"
            valid = i < len(beats) and rng.random() < 0.8
            stall = rng.random() < 0.15
            if valid:
                pixel, tuser, tlast = beats[i]
                ctx.set(dut.s_axis.tdata, pixel)
                ctx.set(dut.s_axis.tuser, tuser)
                ctx.set(dut.s_axis.tlast, tlast)
            ctx.set(dut.s_axis.tvalid, valid)
            ctx.set(dut.stall, stall)
            await ctx.delay(1e-9)
            if valid and ctx.get(dut.s_axis.tready):
                i += 1
            if ctx.get(dut.en):
                x, y, pixel = ctx.get(dut.x), ctx.get(dut.y), ctx.get(dut.pixel)
                assert x % lanes == 0
                if ctx.get(dut.sof):
                    image, flushed = np.zeros((H, W), np.uint8), []
                if y < H:
                    for lane in range(lanes):
                        image[y, x + lane] = (pixel >> (8 * lane)) & 0xFF
                else:
                    flushed.append((x, y))
            if ctx.get(dut.frame_done):
                # The flush: flush steps in raster order from (0, height), P positions each.
                steps = [divmod(H * W + k * lanes, W)[::-1] for k in range(flush)]
                assert flushed == steps
                got.append((image.copy(), ctx.get(dut.errors)))
            await ctx.tick()

    run(dut, bench)
    # The stream exercised every rule: good frames, broken lines, an early start, junk.
    flags = [f.errors for f in want]
    assert len(want) == 9 and 0 in flags and 1 in flags and any(e & 2 for e in flags)
    assert any(e & 4 for e in flags) and len(got) == len(want)
    for (image, errors), frame in zip(got, want):
        assert errors == frame.errors
        assert np.array_equal(image, frame.image)


def test_beats_of_lanes():
    image = np.arange(2 * 64, dtype=np.uint8).reshape(2, 64)
    beats = model_video.beats_of(image, 4)
    assert len(beats) == 32
    assert beats[0] == (0x03020100, 1, 0) and beats[15][2] == 1 and beats[16][1:] == (0, 0)
    frames = model_video.frames(beats, OrbConfig(width=64, height=2 * 32, pixels_per_clock=4))
    assert not frames[0].complete and np.array_equal(frames[0].image[:2], image)
