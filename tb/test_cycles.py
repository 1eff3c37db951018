"""``orbacc.model.cycles`` against the RTL in amaranth.sim: the same cycle for every accepted
input beat, every output beat and every stall."""

import numpy as np
import pytest

from orbacc.hw.top import OrbTop, timing
from orbacc.model import OrbConfig, cycles, video
from test_hw_top import BASE, FRAMES, H, W, drive, simulate


def rtl_timeline(config, beats, footers, valid, ready):
    """Drive ``beats`` with the model's source rule and record when things happen."""
    dut = OrbTop(config)
    got = {}

    async def bench(ctx):
        await drive(ctx, dut, beats, footers, valid, ready, timeline=got)
        status = ctx.get(dut.status)
        got["peaks"] = {name: int(getattr(status, "peak_" + name)) for name in
                        ("keypoint_queue", "band_records", "output_queue")}

    simulate(dut, bench)
    return got["inputs"], got["outputs"], got["stalls"], got["peaks"]


def _dots():
    # Isolated bright pixels on a 3-pixel lattice: a corner at every dot.
    img = np.zeros((H, W), np.uint8)
    img[::3, ::3] = 255
    return img


DENSE = dict(cell_size=8, threshold_low=1, threshold_high=5)


# The Verilog of the core is held to the same cycles in cocotb (tb/test_cocotb_cycles.py), on
# every one of these stimuli; amaranth.sim runs the core at about 600 cycles/s, so the default
# suite keeps two cases here and the rest are slow.
@pytest.mark.parametrize("frames,changes,valid_duty,ready_duty", [
    (["camera", "astronaut"], {}, 1.0, 1.0),            # no stalls
    pytest.param(["camera"], {}, 0.6, 1.0, marks=pytest.mark.slow),     # tvalid gaps
    pytest.param(["noise"], {"band_capacity": 6, **DENSE}, 1.0, 0.2,    # backpressure
                 marks=pytest.mark.slow),
    pytest.param(["noise", "dots"], DENSE, 0.7, 0.01,   # both; the reservations hold the input
                 marks=pytest.mark.slow),
    (["noise"], {"cell_size": 0, **{k: DENSE[k] for k in ("threshold_low", "threshold_high")}},
     0.9, 0.02),                                        # one-row bands
], ids=["free", "valid-gaps", "backpressure", "both", "rows"])
def test_cycles_match_rtl(frames, changes, valid_duty, ready_duty):
    config = OrbConfig(**{**BASE, **changes})
    images = {**FRAMES, "dots": _dots()}
    beats = [b for name in frames for b in video.beats_of(images[name])]
    valid, ready = cycles.duty(valid_duty, 11), cycles.duty(ready_duty, 12)
    model = cycles.simulate(beats, config, valid, ready)
    rtl = rtl_timeline(config, beats, len(frames), valid, ready)
    assert model.inputs == rtl[0]
    assert model.outputs == rtl[1]
    assert model.stalls == rtl[2]
    assert model.peaks == rtl[3]


def test_cycles_match_rtl_when_starts_wait_and_the_output_is_full():
    """Bands of 32 rows: every start waits 16 rows for its band's decision (a border of 21
    leaves the start stage less than DECISION_MARGIN behind the decision at 15), the last ones
    into the flush; two engines, and a sink that takes nothing for 7,000 cycles, so that the
    engines and the output queue's reservations both hold the input (the queue fills)."""
    config = OrbConfig(**{**BASE, **DENSE, "cell_size": 32, "engines": 2})
    assert timing(config)["start_rows"] == 16
    beats = [b for name in ("camera", "noise") for b in video.beats_of(FRAMES[name])]
    valid, ready = cycles.duty(0.8, 11), cycles.Sequence([0] * 7000)
    model = cycles.simulate(beats, config, valid, ready)
    assert model.peaks["output_queue"] >= config.output_queue_depth - 1
    assert (model.inputs, model.outputs, model.stalls, model.peaks) == \
        rtl_timeline(config, beats, 2, valid, ready)


@pytest.mark.slow
def test_cycles_match_rtl_on_malformed_frames():
    config = OrbConfig(**BASE)
    good = video.beats_of
    short = good(FRAMES["noise"])
    short = short[:30 * W + 5] + [(1, 0, 1)] + short[30 * W + 6:]
    beats = (good(FRAMES["camera"]) + short + [(3, 0, 0)] * 7
             + good(FRAMES["camera"])[:2000] + good(FRAMES["noise"]))
    valid, ready = cycles.duty(0.8, 3), cycles.duty(0.1, 4)
    model = cycles.simulate(beats, config, valid, ready)
    footers = sum(last for _, last in model.outputs)
    assert footers == 4
    assert (model.inputs, model.outputs, model.stalls, model.peaks) == \
        rtl_timeline(config, beats, footers, valid, ready)


@pytest.mark.parametrize("changes,frames,valid_duty,ready_duty", [
    ({}, ["camera", "noise"], 1.0, 1.0),
    # two engines, which drop keypoints and hold the input while they wait for their bins;
    # tvalid gaps and backpressure
    ({"engines": 2, **DENSE}, ["noise", "dots"], 0.7, 0.05),
], ids=["free", "engines2-both"])
def test_cycles_match_rtl_at_two_lanes(changes, frames, valid_duty, ready_duty):
    """Two pixels per clock: beats of two columns, captures of 19 beats, the bins after the
    captures, the stall of the next cycle; the model equal to the RTL on every cycle."""
    config = OrbConfig(**{**BASE, **changes, "pixels_per_clock": 2})
    images = {**FRAMES, "dots": _dots()}
    beats = [b for name in frames for b in video.beats_of(images[name], 2)]
    valid, ready = cycles.duty(valid_duty, 21), cycles.duty(ready_duty, 22)
    model = cycles.simulate(beats, config, valid, ready)
    assert (model.inputs, model.outputs, model.stalls, model.peaks) == \
        rtl_timeline(config, beats, len(frames), valid, ready)
    if valid_duty == 1.0 and ready_duty == 1.0:
        # Back to back without backpressure: the frame's beats, its flush and frame_done.
        assert model.inputs[W * H // 2] - model.inputs[0] == cycles.frame_period(config)


def test_frame_period_without_stalls_is_pixels_plus_flush():
    """Back to back with no backpressure, a frame takes width*height + flush + 1 cycles (the
    pixels, the flush and the cycle of frame_done), as the manifest says."""
    config = OrbConfig(**BASE)
    beats = video.beats_of(FRAMES["camera"]) * 3
    model = cycles.simulate(beats, config)
    starts = [model.inputs[k * W * H] for k in range(3)]
    period = timing(config)["flush"] + W * H + 1
    assert [b - a for a, b in zip(starts, starts[1:])] == [period, period]
    assert cycles.frame_period(config) == period
    assert len(model.stalls) == 2 * (timing(config)["flush"] + 1)


def test_duty_patterns_are_reproducible():
    a, b = cycles.duty(0.3, 5), cycles.duty(0.3, 5)
    seq = [a(c) for c in range(200000)]
    assert seq == [b(c) for c in range(200000)]
    assert 0.28 < np.mean(seq) < 0.32
    with pytest.raises(ValueError, match="duty cycle"):
        cycles.duty(0, 1)


def test_cycle_model_imports_no_hardware():
    """``orbacc.model.cycles`` takes its stage numbers from ``orbacc.model.timing``: neither
    Amaranth nor ``orbacc.hw`` is loaded with it."""
    import subprocess
    import sys

    code = ("import sys, orbacc.model.cycles, orbacc.model.timing; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'amaranth' "
            "or m.startswith('orbacc.hw')))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0 and done.stdout.strip() == "[]", done.stdout + done.stderr


def test_component_latencies_are_the_models():
    from amaranth.hdl import Fragment

    from orbacc.hw.brief import Brief
    from orbacc.hw.cordic import Cordic
    from orbacc.hw.fast import Fast
    from orbacc.hw.gaussian import Gaussian
    from orbacc.hw.linebuffer import LineBuffer, Window
    from orbacc.hw.moments import Moments
    from orbacc.hw.nms import Nms
    from orbacc.model import timing

    assert (Fast.LATENCY, Nms.LATENCY, Gaussian.LATENCY, Moments.LATENCY, Brief.LATENCY,
            LineBuffer.LATENCY, Window.LATENCY) == (timing.FAST, timing.NMS, timing.GAUSSIAN,
                                                   timing.MOMENTS, timing.BRIEF,
                                                   timing.LINE_BUFFER, timing.WINDOW)
    for bins in (8, 32, 360):
        config = OrbConfig(angle_bins=bins)
        cordic = Cordic(config)
        assert cordic.latency == timing.cordic(config)
        Fragment.get(cordic, None)      # elaborated, so Amaranth does not warn it unused


def test_cycle_model_refuses_a_pyramid():
    from orbacc.model import ConfigError

    config = OrbConfig(**BASE, levels=2)
    with pytest.raises(ConfigError, match=r"^the cycle model covers one level .*levels=2$"):
        cycles.simulate(video.beats_of(FRAMES["flat"]), config)
