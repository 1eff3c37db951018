"""``orbacc.model.cycles`` against the RTL in amaranth.sim: the same cycle for every accepted
input beat, every output beat and every stall, for one level and for a pyramid (whose parts,
the queues, the resizer and the merge, are also held to their RTL alone)."""

import numpy as np
import pytest

from orbacc.hw.top import OrbTop, timing
from orbacc.model import OrbConfig, cycles, pipeline, video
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


@pytest.mark.parametrize("lanes,changes,frames,valid_duty,ready_duty", [
    (2, {}, ["camera", "noise"], 1.0, 1.0),
    # two engines, which drop keypoints and hold the input while they wait for their bins;
    # tvalid gaps and backpressure
    (2, {"engines": 2, **DENSE}, ["noise", "dots"], 0.7, 0.05),
    # Four and eight: the keypoints of a beat start one a cycle while the stream waits (the
    # lattice puts two and three in a beat), starts while the input starves, evaluations set
    # up in start order.
    pytest.param(4, {}, ["camera", "noise"], 1.0, 1.0, marks=pytest.mark.slow),
    (4, {"engines": 2, **DENSE}, ["noise", "dots"], 0.7, 0.05),
    pytest.param(8, {}, ["camera", "noise"], 1.0, 1.0, marks=pytest.mark.slow),
    (8, {"engines": 2, **DENSE}, ["noise", "dots"], 0.7, 0.05),
    pytest.param(8, DENSE, ["dots"], 0.5, 0.3, marks=pytest.mark.slow),
], ids=["2-free", "2-engines2-both", "4-free", "4-engines2-both", "8-free", "8-engines2-both",
        "8-dots-both"])
def test_cycles_match_rtl_with_lanes(lanes, changes, frames, valid_duty, ready_duty):
    """P pixels per clock: beats of P columns, captures of 19, 10 or 5-6 beats, the bins
    after the captures, the stall of the next cycle; the model equal to the RTL on every
    cycle."""
    config = OrbConfig(**{**BASE, **changes, "pixels_per_clock": lanes})
    images = {**FRAMES, "dots": _dots()}
    beats = [b for name in frames for b in video.beats_of(images[name], lanes)]
    valid, ready = cycles.duty(valid_duty, 21), cycles.duty(ready_duty, 22)
    model = cycles.simulate(beats, config, valid, ready)
    assert (model.inputs, model.outputs, model.stalls, model.peaks) == \
        rtl_timeline(config, beats, len(frames), valid, ready)
    if valid_duty == 1.0 and ready_duty == 1.0:
        # Back to back without backpressure: the frame's beats, its flush and frame_done.
        # At four and eight a beat waits a cycle for each keypoint that starts with it
        # behind another (or for an engine): at most a cycle per record of the frame.
        extra = model.inputs[W * H // lanes] - model.inputs[0] - cycles.frame_period(config)
        records = sum(1 for c, footer in model.outputs if not footer and c < model.inputs[-1])
        assert extra == 0 if lanes < 4 else 0 <= extra <= records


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


# -- the pyramid ----------------------------------------------------------------------------------

def test_fifo_is_sync_fifo_buffered():
    """``cycles._Fifo`` against ``SyncFIFOBuffered`` on random writes and reads: the same
    ``w_rdy``, ``r_rdy``, head and level on every cycle (the level queues, the count queues,
    the resizer's queue and the core's output queue are all of them)."""
    from amaranth.lib.fifo import SyncFIFOBuffered

    for depth, seed in ((2, 1), (3, 2), (16, 3)):
        dut = SyncFIFOBuffered(width=8, depth=depth)
        model = cycles._Fifo(depth)
        rng = np.random.default_rng(seed)

        async def bench(ctx):
            for n in range(1500):
                # Phases of mostly writing and mostly reading, so that it fills and empties.
                bias = 0.8 if (n // 100) % 2 == 0 else 0.2
                w_en, r_en = bool(rng.random() < bias), bool(rng.random() < 1 - bias)
                ctx.set(dut.w_en, w_en)
                ctx.set(dut.w_data, n & 0xFF)
                ctx.set(dut.r_en, r_en)
                await ctx.delay(1e-9)
                head = ctx.get(dut.r_data) if ctx.get(dut.r_rdy) else None
                assert (ctx.get(dut.w_rdy), head, ctx.get(dut.level)) == \
                    (model.w_rdy, model.reg, model.level), (depth, n)
                model.step(w_en, n & 0xFF, r_en)
                await ctx.tick()

        simulate(dut, bench)


def _resize_config(name):
    return {"64x64": OrbConfig(**BASE, levels=3),
            "copy": OrbConfig(**BASE, levels=2, scale_factor=1.001),
            "odd": OrbConfig(**{**BASE, "width": 72, "height": 66, "levels": 3})}[name]


@pytest.mark.parametrize("name,level,p_valid,p_ready", [
    ("64x64", 1, 1.0, 1.0), ("64x64", 2, 0.8, 0.3), ("copy", 1, 0.9, 0.6), ("odd", 2, 0.7, 0.9)])
def test_resize_model_is_the_rtl(name, level, p_valid, p_ready):
    """``cycles._Resize`` against ``hw/resize.py``: the same ``i.ready`` and ``o.valid`` on
    every cycle of two frames with random gaps and back-pressure (the copy at scale 1.001 has
    a virtual position after every line and a virtual row after every frame)."""
    from orbacc.hw.resize import Resize

    config = _resize_config(name)
    dut, model = Resize(config, level), cycles._Resize(config, level)
    sw, sh = config.level_sizes[level - 1]
    if name == "copy":
        assert model.cols[-1][1] and model.rows[-1][1]
    pixels = 2 * sw * sh
    rng = np.random.default_rng(level)

    async def bench(ctx):
        taken = outputs = n = 0
        while outputs < 2 * np.prod(config.level_sizes[level]):
            i_valid = taken < pixels and bool(rng.random() < p_valid)
            o_ready = bool(rng.random() < p_ready)
            ctx.set(dut.i.valid, i_valid)
            ctx.set(dut.i.payload, n & 0xFF)
            ctx.set(dut.o.ready, o_ready)
            await ctx.delay(1e-9)
            assert (ctx.get(dut.i.ready), ctx.get(dut.o.valid)) == \
                (model.i_ready, model.o_valid), n
            taken += i_valid and model.i_ready
            outputs += o_ready and model.o_valid
            model.step(i_valid, o_ready)
            await ctx.tick()
            n += 1

    simulate(dut, bench)


def test_merge_model_is_the_rtl():
    """``cycles._Merge`` against ``hw/merge.py`` on random counts, records and footers of
    three levels, with random gaps on every input and back-pressure: the same readies and the
    same output beat on every cycle."""
    from orbacc.hw.merge import Merge

    config = OrbConfig(**BASE, levels=3)
    dut, model = Merge(config), cycles._Merge(config)
    rng = np.random.default_rng(4)
    order = pipeline.band_schedule(config)
    frames = 6
    streams = [[] for _ in range(3)]
    counts = [[] for _ in range(3)]
    for _ in range(frames):
        for lv in order:
            n = int(rng.choice([0, 0, 1, 2, 3]))
            counts[lv].append(n)
            streams[lv] += [False] * n
        for lv in range(3):
            streams[lv].append(True)

    async def bench(ctx):
        pos, cpos = [0] * 3, [0] * 3
        footers = cycle = 0
        while footers < frames:
            recs, cnts = [], []
            for lv in range(3):
                live = pos[lv] < len(streams[lv]) and rng.random() < 0.7
                recs.append(streams[lv][pos[lv]] if live else None)
                ctx.set(dut.records[lv].tvalid, live)
                ctx.set(dut.records[lv].tlast, bool(live and recs[-1]))
                live = cpos[lv] < len(counts[lv]) and rng.random() < 0.5
                cnts.append(counts[lv][cpos[lv]] if live else None)
                ctx.set(dut.bands[lv].valid, live)
                ctx.set(dut.bands[lv].payload, cnts[-1] or 0)
            ready = bool(rng.random() < 0.6)
            ctx.set(dut.m_axis.tready, ready)
            await ctx.delay(1e-9)
            out, rec_ready, cnt_ready = model.step(ready, recs, cnts)
            rtl_out = bool(ctx.get(dut.m_axis.tlast)) if ready and ctx.get(dut.m_axis.tvalid) \
                else None
            assert rtl_out == out, cycle
            assert [bool(ctx.get(r.tready)) for r in dut.records] == rec_ready, cycle
            assert [bool(ctx.get(b.ready)) for b in dut.bands] == cnt_ready, cycle
            for lv in range(3):
                pos[lv] += recs[lv] is not None and rec_ready[lv]
                cpos[lv] += cnts[lv] is not None and cnt_ready[lv]
            footers += bool(out)
            await ctx.tick()
            cycle += 1

    simulate(dut, bench)


def pyramid_timeline(config, beats, footers, valid, ready):
    """:func:`rtl_timeline` of the pyramid: its ``status`` holds level 0's peaks and those of
    each level's record queue."""
    from orbacc.hw.top import status_layout

    dut = OrbTop(config)
    got = {}

    async def bench(ctx):
        await drive(ctx, dut, beats, footers, valid, ready, timeline=got)
        status = ctx.get(dut.status)
        got["peaks"] = {name.removeprefix("peak_"): int(getattr(status, name))
                        for name, _ in status_layout(config)}

    simulate(dut, bench)
    return got["inputs"], got["outputs"], got["stalls"], got["peaks"]


def _odd_frame():
    import skimage.data

    rng = np.random.default_rng(5)
    img = skimage.data.astronaut()[..., 1][80:146, 200:272].copy()
    img[::9, ::7] = rng.integers(0, 256, img[::9, ::7].shape)
    return img


# amaranth.sim runs a pyramid of 64 x 64 at 100-300 cycles/s (every level's core); the default
# suite keeps two cases, about 3 minutes on two cores.
@pytest.mark.parametrize("frames,changes,valid_duty,ready_duty", [
    # Three levels of one-row bands, two engines that drop and stall each level's input: the
    # level cores' tvalid falls while the resizer after them is full; gaps and back-pressure.
    (["noise"], {"levels": 3, "cell_size": 0, "engines": 2,
                 **{k: DENSE[k] for k in ("threshold_low", "threshold_high")}}, 0.9, 0.1),
    # Two levels, back to back (the merge's footers, then the next frame's bands).
    pytest.param(["camera", "astronaut"], {"levels": 2}, 1.0, 1.0, marks=pytest.mark.slow),
    pytest.param(["camera", "astronaut"], {"levels": 3}, 0.7, 0.3, marks=pytest.mark.slow),
    pytest.param(["noise"], {"levels": 2, "engines": 2, **DENSE}, 0.8, 0.02,
                 marks=pytest.mark.slow),
    # A copy (scale 1.001): virtual positions after every line and frame of level 1.
    pytest.param(["camera", "noise"], {"levels": 2, "scale_factor": 1.001}, 0.8, 0.5,
                 marks=pytest.mark.slow),
    # 72 x 66, 60 x 55, 50 x 46: sizes that neither the cells nor the bands divide.
    pytest.param(["odd"], {"levels": 3, "width": 72, "height": 66}, 0.6, 0.5,
                 marks=pytest.mark.slow),
], ids=["3-levels-rows-drops-both", "2-levels-free", "3-levels-both", "2-levels-dense-full",
        "copy-virtual", "odd-sizes"])
def test_pyramid_cycles_match_rtl(frames, changes, valid_duty, ready_duty):
    """The pyramid's timeline (every level's core, the resizers, the level queues and the
    merge) equal to the RTL's on every cycle, level footers among the outputs."""
    config = OrbConfig(**{**BASE, **changes})
    images = {**FRAMES, "odd": _odd_frame()}
    beats = [b for name in frames for b in video.beats_of(images[name])]
    valid, ready = cycles.duty(valid_duty, 11), cycles.duty(ready_duty, 12)
    model = cycles.simulate(beats, config, valid, ready)
    # Each frame: its records, a level footer per level (tlast 0), the footer.
    assert sum(last for _, last in model.outputs) == len(frames)
    assert (model.inputs, model.outputs, model.stalls, model.peaks) == \
        pyramid_timeline(config, beats, len(frames), valid, ready)


def test_pyramid_model_refuses_a_broken_frame():
    config = OrbConfig(**BASE, levels=2)
    beats = video.beats_of(FRAMES["flat"])
    with pytest.raises(ValueError, match=r"^a pyramid's cycles are modelled for well-formed "
                                         r"64x64 frames only \(the resizers count pixels\)$"):
        cycles.simulate(beats[:100] + beats, config)
