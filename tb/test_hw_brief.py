"""Tests of ``hw/brief.py`` against ``orbacc.model.brief.describe_binned``.

The component is fed the columns of a 37-row band of a blurred image, one per beat, with
random idle cycles carrying junk; keypoint tags ride with the column that completes their
patch (centre 18 columns behind). Every beat's ``o_valid`` is checked against the tag of the
beat ``latency`` earlier, every tagged descriptor against the model, and every idle cycle
for held outputs. Images: bands of ``skimage.data.camera()`` blurred by the model (B = 8, 32
and a shorter run at 360), uniform noise, a constant patch (all bits 0) and a 0/255/1/254
noise (comparisons at the extremes). Bins are random with 0 and B - 1 always present, and
tags come in runs of consecutive beats. Without simulation: the generated wiring reproduces
every row of ``lut(B)`` for several B, the resource counts, errors and Verilog conversion.
"""


import numpy as np
import pytest
import skimage.data
from amaranth.back import verilog
from amaranth.sim import Simulator

from hwsim import raises
from orbacc.hw.brief import PAIRS, SIDE, Brief
from orbacc.model import OrbConfig
from orbacc.model import brief as model
from orbacc.model import gaussian

R = model.REACH


def _config(bins):
    return OrbConfig(width=640, height=480, angle_bins=bins)


@pytest.fixture(scope="module")
def blurred():
    return gaussian.blur(skimage.data.camera(), "opencv")


def _pack(pixels):
    """Pack a column of 37 pixels, element 0 in the low byte."""
    return int.from_bytes(np.asarray(pixels, np.uint8).tobytes(), "little")


def _tags(width, bins, rng, density=0.35, extra=()):
    """Return ``{centre x: bin}`` for centres whose patch lies in a band ``width`` wide.

    Runs of 1..4 consecutive centres; bins 0 and B - 1 always appear, first in a run.
    """
    centres = range(R, width - R)
    tags, x = {}, centres.start
    while x < centres.stop:
        if rng.random() < density:
            for _ in range(int(rng.integers(1, 5))):
                if x < centres.stop:
                    tags[x] = int(rng.integers(bins))
                    x += 1
        x += 1
    xs = sorted(tags)
    for x, b in zip(xs, [0, bins - 1, *extra]):
        tags[x] = b
    return tags


def _run(band, bins, tags, rng, idle=0.3, in_range=True):
    """Feed ``band`` (37 x W) column by column with the ``tags``; return the descriptors.

    Returns ``{centre x: 32 bytes}`` of every tagged centre, as ``bytes``.
    """
    assert band.shape[0] == SIDE
    dut = Brief(_config(bins))
    h, w = band.shape
    bin_mask = (1 << dut.config.bin_bits) - 1
    # Beat n carries column n and the tag of centre n - R; then junk beats flush the pipe.
    beats = list(range(w)) + [None] * (dut.latency - 1)
    got = {}

    async def bench(ctx):
        sent, held = [], None
        for n, col in enumerate(beats):
            while rng.random() < idle:
                ctx.set(dut.en, 0)
                ctx.set(dut.column.as_value(), _pack(rng.integers(0, 256, SIDE)))
                ctx.set(dut.i_valid, int(rng.integers(2)))
                ctx.set(dut.i_bin, int(rng.integers(bin_mask + 1)))
                await ctx.tick()
                if held is not None:
                    assert (ctx.get(dut.o_valid), ctx.get(dut.descriptor)) == held
            centre = None if col is None else col - R
            tagged = centre in tags
            sent.append(centre if tagged else None)
            ctx.set(dut.en, 1)
            ctx.set(dut.column.as_value(),
                    _pack(band[:, col] if col is not None else rng.integers(0, 256, SIDE)))
            ctx.set(dut.i_valid, int(tagged))
            ctx.set(dut.i_bin, tags[centre] if tagged else int(rng.integers(bin_mask + 1)))
            await ctx.tick()
            held = ctx.get(dut.o_valid), ctx.get(dut.descriptor)
            src = n - dut.latency + 1           # the beat whose result is now on the outputs
            if src < 0:
                continue
            assert held[0] == (sent[src] is not None)
            if held[0]:
                got[sent[src]] = held[1].to_bytes(PAIRS // 8, "little")

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(bench)
    sim.run()
    return got


def _check(band, bins, tags, rng, **kwargs):
    got = _run(band, bins, tags, rng, **kwargs)
    assert sorted(got) == sorted(tags)
    xs = np.array(sorted(tags))
    # An out-of-range bin selects the positions of bin 0.
    want_bins = [tags[x] if tags[x] < bins else 0 for x in xs]
    want = model.describe_binned(band, np.full(len(xs), R), xs, want_bins, bins)
    for x, row in zip(xs, want):
        assert got[x] == row.tobytes(), f"centre x={x} bin={tags[x]}"
    return got


@pytest.mark.parametrize("bins, y, x0, width", [
    (8, 200, 100, 150),
    (32, 120, 250, 150),
    (32, 380, 30, 100),
])
def test_photograph(blurred, bins, y, x0, width):
    """Bands of the blurred camera photograph, every tagged descriptor bit for bit."""
    rng = np.random.default_rng(bins * 1000 + y)
    band = blurred[y - R:y + R + 1, x0:x0 + width]
    _check(band, bins, _tags(width, bins, rng), rng)


def test_photograph_360(blurred):
    """B = 360 (9-bit bins, decoders that are not the identity), a shorter band."""
    rng = np.random.default_rng(360)
    width = 100
    band = blurred[300 - R:300 + R + 1, 200:200 + width]
    tags = _tags(width, 360, rng, density=0.5, extra=(90, 179, 180, 270))
    _check(band, 360, tags, rng, idle=0.2)


def test_out_of_range_bin():
    """B = 360: bins 360..511 select the positions of bin 0."""
    rng = np.random.default_rng(7)
    band = rng.integers(0, 256, (SIDE, 44), dtype=np.uint8)
    tags = {R + 1: 511, R + 2: 360, R + 3: 0, R + 5: 359}
    _check(band, 360, tags, rng, idle=0.0)


@pytest.mark.parametrize("bins", [8, 20, 32])
def test_noise(bins):
    """Uniform noise, and noise of 0, 1, 254, 255 (comparisons at the extremes)."""
    rng = np.random.default_rng(bins)
    width = 60
    band = rng.integers(0, 256, (SIDE, width), dtype=np.uint8)
    band[:, width // 2:] = rng.choice(np.array([0, 1, 254, 255], np.uint8), (SIDE, width // 2))
    _check(band, bins, _tags(width, bins, rng, density=0.6), rng)


def test_constant():
    """A constant patch: every comparison is equal, so every bit is 0, in every bin."""
    rng = np.random.default_rng(1)
    band = np.full((SIDE, SIDE + 7), 173, dtype=np.uint8)
    tags = {R + k: b for k, b in enumerate([0, 31, 5, 17, 16, 1, 30, 8])}
    got = _check(band, 32, tags, rng)
    assert all(d == bytes(PAIRS // 8) for d in got.values())


@pytest.mark.parametrize("bins", [4, 5, 8, 12, 16, 20, 32, 64, 90, 360])
def test_wiring_reproduces_lut(bins):
    """For every bin, the decoder label and multiplexer input chosen are lut(B)'s offsets."""
    dut = Brief(_config(bins))
    for b in range(bins):
        np.testing.assert_array_equal(dut.positions(b), model.lut(bins)[b])
    res = dut.resources
    assert res["points"] == len(np.unique(model.lut(bins)[0].reshape(-1, 2), axis=0))
    assert res["comparators"] == PAIRS
    assert res["register_bits"] == (res["window_bits"] + res["select_bits"] + res["sample_bits"]
                                    + res["descriptor_bits"] + res["tag_bits"])
    assert res["window_pixels"] <= SIDE * SIDE
    dut._MustUse__silence = True


def test_resources():
    """The counts reported for B = 8, 32, 360 (a change here is a change of the design)."""
    expected = {
        8:   dict(points=375, mux_inputs=3000, max_mux_inputs=8, turned_positions=0,
                  decoders=1, select_bits=3, window_bits=8872, register_bits=12134),
        32:  dict(points=375, mux_inputs=2904, max_mux_inputs=8, turned_positions=901,
                  turn_mux_inputs=3604, decoders=15, select_bits=43, window_bits=9640,
                  register_bits=12942),
        360: dict(points=375, mux_inputs=28628, max_mux_inputs=128, decoders=174,
                  select_bits=1140, window_bits=9944, register_bits=14343),
    }
    for bins, counts in expected.items():
        dut = Brief(_config(bins))
        assert {k: dut.resources[k] for k in counts} == counts
        assert dut.latency == 3
        assert dut.quarter_turns == (bins == 32)      # 8: no saving; 360: not symmetric
        dut._MustUse__silence = True


def test_errors():
    raises(TypeError, r"^Configuration must be an OrbConfig, not 32$", lambda: Brief(32))
    raises(ValueError, r"^Brief needs an integer angle_bins in 4\.\.360, not None",
           lambda: Brief(OrbConfig(angle_bins=None)))


def test_signature():
    dut = Brief(_config(360))
    assert dut.config.angle_bins == dut.angle_bins == 360
    assert len(dut.i_bin) == 9
    assert len(dut.descriptor) == PAIRS == 256
    assert len(dut.column.as_value()) == 8 * SIDE
    dut._MustUse__silence = True


def test_verilog():
    """The Verilog of B = 8 converts, with the named window, select and sample registers."""
    text = verilog.convert(Brief(_config(8)), name="brief")
    assert "module brief" in text
    for name in ("win_r18_c18", "win_r00_c18", "sel0", "pt0_xp8_ym3", "descriptor"):
        assert name in text
