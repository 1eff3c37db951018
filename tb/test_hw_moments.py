"""Tests of the sliding-window moments (``orbacc.hw.moments``) against ``orbacc.model.moments``.

A band of 31 rows is fed one column per ``en`` (toggled at random); every disc centre whose 31
columns have entered is compared with ``moments.moments`` on the same rows, together with
``o_valid`` and ``en = 0`` holding the outputs. Bands come from a
real photograph and from adversarial columns: all 255, all 0, alternating columns, rows and
pixels, and the step edges that give the extreme moments +-624240. The tag ``i_valid`` of the
column that completes a disc comes out as that disc's ``o_valid``.

With lanes (P = 2, 4, 8 columns per beat) the same bands go in P columns per ``en`` and every
lane of every beat is compared; the adversarial band adds steps that move one lane at a time,
so that every lane reaches the extreme moments, and ramps and checkerboards, and each lane's
tag bit must come out with its own lane's disc.
"""

import numpy as np
import pytest
import skimage.data
from amaranth.back import verilog
from amaranth.hdl import Fragment, Shape, Value
from amaranth.sim import Simulator

from orbacc.hw.moments import DIAMETER, Moments
from orbacc.model import OrbConfig
from orbacc.model import moments

R = moments.RADIUS
EXTREME = 624240


def run_band(band, tags, rng, lanes=1):
    """Stream the columns of ``band`` (31 x N uint8, N a multiple of ``lanes``) into a Moments
    of ``lanes`` lanes, one beat of ``lanes`` columns per ``en``; return per completing beat
    ``b`` the outputs ``(m10, m01, o_valid)``, lists over the lanes and the tag bits, for the
    discs centred on the columns of beat ``b - centre_beats``. ``tags[b]`` is the ``i_valid``
    of beat ``b`` (an int, bit ``p`` for lane ``p``)."""
    dut = Moments(OrbConfig(pixels_per_clock=lanes))
    assert band.shape[1] % lanes == 0
    beats = band.shape[1] // lanes
    columns = band.T.astype(int).reshape(beats, lanes, DIAMETER).tolist()
    if lanes == 1:
        columns = [beat[0] for beat in columns]

    def outputs(ctx):
        m10, m01 = ctx.get(dut.m10), ctx.get(dut.m01)
        if lanes == 1:
            m10, m01 = [m10], [m01]
        return [int(v) for v in m10], [int(v) for v in m01], ctx.get(dut.o_valid)

    out = []

    async def bench(ctx):
        taken, edges = 0, 0
        previous = outputs(ctx)
        while len(out) < beats:
            en = int(rng.random() < 0.7)
            if taken < beats:
                ctx.set(dut.column, columns[taken])
                ctx.set(dut.i_valid, tags[taken])
            else:                          # after the last beat, present garbage
                garbage = rng.integers(0, 256, (lanes, DIAMETER)).tolist()
                ctx.set(dut.column, garbage[0] if lanes == 1 else garbage)
                ctx.set(dut.i_valid, 0)
            ctx.set(dut.en, en)
            await ctx.tick()
            now = outputs(ctx)
            if not en:
                assert now == previous, "en = 0 must hold the outputs"
            else:
                edges += 1
                taken += 1
                if edges >= dut.latency:
                    out.append(now)
                else:
                    assert now[2] == 0, "o_valid before the first disc arrived"
            previous = now

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(bench)
    sim.run()
    return out, dut.centre_beats


def check_band(band, rng, tags=None, lanes=1):
    """Compare every complete disc of ``band`` with the model, lane by lane, and the tags with
    the ``i_valid`` of the completing beats; return the model moments of the centres
    ``15 .. N - 16`` and the lane of each."""
    n = band.shape[1]
    x = np.arange(R, n - R)
    m10, m01 = moments.moments(band, np.full(len(x), R), x)
    # Centre x is lane x % P of beat x // P, whose discs the beat centre_beats later completes
    # (centre_beats = ceil(15 / P)); with P > 1 that beat may lie past the band, whose last
    # disc ends a beat earlier, so random columns follow up to it.
    centre_beats = -(-R // lanes)
    done = x // lanes + centre_beats
    beats = max(n // lanes, done.max() + 1)
    band = np.concatenate([band, rng.integers(0, 256, (DIAMETER, beats * lanes - n))], axis=1)
    if tags is None:
        tags = [(1 << lanes) - 1] * beats
    tags = list(tags) + [0] * (beats - len(tags))
    got, dut_centre_beats = run_band(band, tags, rng, lanes)
    assert dut_centre_beats == centre_beats
    assert [g[2] for g in got] == tags
    rtl = np.array([[got[b][0][x_ % lanes], got[b][1][x_ % lanes]] for x_, b in zip(x, done)])
    bad = np.flatnonzero((rtl[:, 0] != m10) | (rtl[:, 1] != m01))
    assert not len(bad), (f"{len(bad)} of {len(x)} centres differ, first at x={x[bad[0]]}: "
                          f"rtl {tuple(rtl[bad[0]])}, model {(m10[bad[0]], m01[bad[0]])}")
    return m10, m01, x % lanes


def test_moments_photograph():
    """Four full-width bands of the camera (top and bottom edge rows included), streamed one
    after the other without a reset, as lines follow each other: 2048 columns, 2018 discs."""
    image = skimage.data.camera()
    band = np.concatenate([image[y - R:y + R + 1, :] for y in (R, 120, 300, 511 - R)], axis=1)
    check_band(band, np.random.default_rng(2))


def adversarial_band():
    """31 rows of segments that stress the sums: constant, alternating and step patterns."""
    rows, cols = np.mgrid[0:DIAMETER, 0:40]
    full = np.full((DIAMETER, 40), 255)
    none = np.zeros((DIAMETER, 40), int)
    segments = [
        full, none,
        255 * (cols % 2), 255 * (rows % 2), 255 * ((rows + cols) % 2),   # alternations
        none, full,                                   # a 0|255 step: m10 = +624240
        none,                                         # a 255|0 step: m10 = -624240
        255 * (rows > R), 255 * (rows < R),           # bright below, then above: m01 extremes
        255 * ((rows > R) ^ (cols >= 20)),            # quadrants
        np.random.default_rng(3).integers(0, 256, (DIAMETER, 40)),
        full,
    ]
    return np.concatenate(segments, axis=1).astype(np.uint8)


def test_moments_adversarial():
    m10, m01, _ = check_band(adversarial_band(), np.random.default_rng(1))
    assert m10.max() == EXTREME and m10.min() == -EXTREME
    assert m01.max() == EXTREME and m01.min() == -EXTREME


def test_moments_valid_tags():
    rng = np.random.default_rng(5)
    image = skimage.data.camera()
    band = image[400 - R:400 + R + 1, 200:330]
    tags = (rng.random(band.shape[1]) < 0.3).astype(int).tolist()   # sparse, like keypoints
    check_band(band, rng, tags)


LANES = (2, 4, 8)


@pytest.mark.parametrize("lanes", LANES)
def test_moments_lanes_photograph(lanes):
    """The bands of the photograph test, ``lanes`` columns per beat: every lane of every beat."""
    image = skimage.data.camera()
    band = np.concatenate([image[y - R:y + R + 1, :] for y in (R, 120, 300, 511 - R)], axis=1)
    check_band(band, np.random.default_rng(10 + lanes), lanes=lanes)


def lane_band(lanes):
    """The adversarial band, then patterns whose extremes fall on every lane: 0|255 and 255|0
    steps 33 columns apart (33 = 1 mod 8, so the step moves one lane each time and the two
    centres of extreme m10 on either side of it, u = 0 bright or dark, cover every lane), ramps
    across and down, and checkerboards of 2 and 3 pixel squares."""
    steps = [np.full((DIAMETER, 33), 255 * (i % 2)) for i in range(lanes + 2)]
    rows, cols = np.mgrid[0:DIAMETER, 0:64]
    patterns = [4 * cols, 252 - 4 * cols, 8 * rows, 240 - 8 * rows,
                255 * ((rows // 2 + cols // 2) % 2), 255 * ((rows // 3 + cols // 3) % 2)]
    band = np.concatenate([adversarial_band()] + steps + patterns, axis=1)
    return band[:, :band.shape[1] // lanes * lanes].astype(np.uint8)


@pytest.mark.parametrize("lanes", LANES)
def test_moments_lanes_adversarial(lanes):
    m10, m01, lane = check_band(lane_band(lanes), np.random.default_rng(20 + lanes),
                                lanes=lanes)
    for p in range(lanes):
        for moment in (m10[lane == p], m01[lane == p]):
            assert moment.max() == EXTREME and moment.min() == -EXTREME, p


@pytest.mark.parametrize("lanes", LANES)
def test_moments_lanes_valid_tags(lanes):
    """Sparse tags on every lane, each bit to its own lane's disc."""
    rng = np.random.default_rng(30 + lanes)
    image = skimage.data.camera()
    band = image[400 - R:400 + R + 1, 200:328]
    bits = rng.random((band.shape[1] // lanes, lanes)) < 0.3
    tags = [int(sum(int(b) << p for p, b in enumerate(beat))) for beat in bits]
    assert all(any((t >> p) & 1 for t in tags) for p in range(lanes))
    check_band(band, rng, tags, lanes=lanes)


@pytest.mark.parametrize("lanes, latency, centre_beats", [(1, 9, 15), (2, 10, 8), (4, 11, 4),
                                                          (8, 12, 2)])
def test_moments_lanes_latency(lanes, latency, centre_beats):
    dut = Moments(OrbConfig(pixels_per_clock=lanes))
    Fragment.get(dut, None)   # elaborates (and so uses) the component
    # column, pairs, five adder levels, terms, log2(P) levels of lane sums, chain
    assert (dut.lanes, dut.latency, dut.centre_beats) == (lanes, latency, centre_beats)
    assert dut.centre_latency == centre_beats + latency
    assert centre_beats * lanes >= R > (centre_beats - 1) * lanes   # the first complete beat
    assert (len(dut.i_valid), len(dut.o_valid)) == (lanes, lanes)
    assert Shape.cast(dut.column.shape()).width == lanes * DIAMETER * 8
    for moment in (dut.m10, dut.m01):
        assert len(Value.cast(moment)) == lanes * moments.MOMENT_BITS


def test_moments_latency():
    dut = Moments(OrbConfig())
    # column, pairs, five adder levels, terms, chain
    assert (dut.latency, dut.centre_latency) == (9, R + 9)
    Fragment.get(dut, None)   # elaborates (and so uses) the component


def test_moments_timing_functions():
    """The model's moments timing at every width (what the top and the cycle model will read),
    and its one-line error for a width no stage has."""
    from orbacc.model import timing as model_timing
    assert [model_timing.moments_latency(n) for n in (1, 2, 4, 8)] == [9, 10, 11, 12]
    assert [model_timing.moments_centre_beats(n) for n in (1, 2, 4, 8)] == [15, 8, 4, 2]
    with pytest.raises(ValueError, match=r"^Lanes must be one of 1, 2, 4, 8, not 3$"):
        model_timing.moments_latency(3)


def test_moments_rejects_bad_config():
    with pytest.raises(TypeError, match=r"^Configuration must be an OrbConfig, not None$"):
        Moments(None)


def test_moments_converts_to_verilog():
    text = verilog.convert(Moments(OrbConfig()), name="orbacc_moments")
    assert "module orbacc_moments" in text
    for name in ("a_0", "d_15", "e_11_hi", "s_0_15", "t_1_3", "ws_13_hi", "c10_30", "c01_1",
                 "valid_terms"):
        assert name in text


@pytest.mark.parametrize("lanes", LANES)
def test_moments_lanes_convert_to_verilog(lanes):
    text = verilog.convert(Moments(OrbConfig(pixels_per_clock=lanes)), name="orbacc_moments")
    assert "module orbacc_moments" in text
    last = lanes - 1
    for name in ("l0_a_0", f"l{last}_d_15", f"l{last}_ws_13_hi", f"l{last}_t_1_3", "c10_l0_1",
                 f"c01_l{last}_1", "g10_l0_", "g01_l0_", "valid_terms", "valid_lanes_1"):
        assert name in text
