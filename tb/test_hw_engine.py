"""Tests of ``hw/engine.py`` (one descriptor engine) against ``orbacc.model.brief``.

The engine is fed a stream of 37-pixel columns: the columns of 37-row bands of a blurred
photograph (``skimage.data.camera`` and ``astronaut``, blurred by the model) laid end to end,
or of noise (uniform, and 0/1/254/255 for comparisons at the extremes), with random cycles
without a column (junk on ``column``). The bench starts keypoints in bins 0, B/4, B/2, 3B/4,
1, B - 1, odd and random ones (and, at B = 360, the bins whose table rows are not turns and
bins out of range), as soon as ``busy`` falls (back to back) or after random delays, and
raises ``start`` in busy cycles and cycles without a column, which the engine must ignore.
Every descriptor is checked against :func:`orbacc.model.brief.describe_binned` at the centre
18 columns right of its start column, ``o_bin`` against the bin, and each ``o_valid`` and
the fall of ``busy`` against the stated schedule (``latency``, ``cycles_per_keypoint``).
Without simulation: the table folding reproduces every row of ``lut(B)`` for several B, the
sizes, errors, and the Verilog (Verilator lint).

At P = 2, 4 and 8 lanes (``pixels_per_clock``) the same stream comes P columns a beat and every
start names the lane of its patch's left column: every lane, back to back and with gaps, on
photographs and noise, at 8, 32 and 360 bins. Each descriptor against ``describe_binned``, each
``o_valid`` and fall of ``busy`` exactly at ``orbacc.model.timing``'s ``engine_result`` and
``engine_free`` cycles after the patch's last beat (``engine_latency`` and ``engine_cycles``
after the start without gaps), and ``busy_next``, ``busy_next2``, ``capturing``,
``last_column`` and ``last_two`` in every cycle against what ``busy`` and the capture do.
"""

import numpy as np
import pytest
import skimage.color
import skimage.data
from amaranth.sim import Simulator

import hwsim
from hwsim import raises
from orbacc.hw.engine import PAIRS, RING, SIDE, BriefEngine
from orbacc.model import OrbConfig
from orbacc.model import brief as model
from orbacc.model import gaussian
from orbacc.model import timing
from orbacc.sim.generate.verilog import convert

R = model.REACH


def _config(bins):
    return OrbConfig(width=640, height=480, angle_bins=bins)


@pytest.fixture(scope="module")
def photos():
    return [gaussian.blur(skimage.data.camera(), "opencv"),
            gaussian.blur((skimage.color.rgb2gray(skimage.data.astronaut()) * 255)
                          .round().astype(np.uint8), "opencv")]


def _bands(photos, width, rng):
    """Columns of random 37-row bands of the photographs laid end to end, ``width`` in all."""
    parts, total = [], 0
    while total < width:
        img = photos[int(rng.integers(len(photos)))]
        y = int(rng.integers(R, img.shape[0] - R))
        x0 = int(rng.integers(0, img.shape[1] - 64))
        n = int(rng.integers(40, img.shape[1] - x0 + 1))
        parts.append(img[y - R:y + R + 1, x0:x0 + n])
        total += n
    return np.ascontiguousarray(np.concatenate(parts, axis=1)[:, :width])


def _noise(width, rng):
    band = rng.integers(0, 256, (SIDE, width), dtype=np.uint8)
    extreme = rng.random(width) < 0.5
    band[:, extreme] = rng.choice(np.array([0, 1, 254, 255], np.uint8), (SIDE, extreme.sum()))
    return band


def _pack(pixels):
    """Pack a column of 37 pixels, element 0 in the low byte."""
    return int.from_bytes(np.asarray(pixels, np.uint8).tobytes(), "little")



def _collect(ctx, dut, cycle, outputs):
    """After a clock edge: append the engine's result ``(cycle, bytes, o_bin)`` if it has one."""
    if ctx.get(dut.o_valid):
        outputs.append((cycle, ctx.get(dut.descriptor).to_bytes(PAIRS // 8, "little"),
                        ctx.get(dut.o_bin)))


def _simulate(dut, bench):
    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(bench)
    sim.run()


def _pack_beats(band, lanes):
    """The band's columns as beats of ``lanes`` packed columns, lane 0 in the low bits."""
    return [sum(_pack(band[:, b * lanes + j]) << (j * 8 * SIDE) for j in range(lanes))
            for b in range(band.shape[1] // lanes)]

def _bins(bins, rng, count):
    """Bins to start: the quadrant starts, 1, B - 1, odd ones, then random ones."""
    first = [0, bins // 4, bins // 2, 3 * bins // 4, 1, bins - 1, bins // 4 + 1,
             bins // 2 + 3 if bins > 8 else 3]
    rest = rng.integers(bins, size=max(0, count - len(first))).tolist()
    return (first + rest)[:count]


def _run(bins, band, wanted, rng, gap=0.0, delay=0.0, spurious=0.3):
    """Stream ``band``'s columns, starting a keypoint with each bin of ``wanted`` in turn.

    A start goes in at the first column where ``busy`` is low (or, with probability
    ``delay``, a few columns later), while its patch fits in the band. Returns the taken starts
    ``[(cycle, column, bin)]``, the outputs ``[(cycle, bytes, o_bin)]``, the valid columns'
    cycles and the cycles where ``busy`` fell.
    """
    dut = BriefEngine(_config(bins))
    bin_mask = (1 << dut.config.bin_bits) - 1
    w = band.shape[1]
    starts, outputs, col_cycles, falls = [], [], [], []

    async def bench(ctx):
        todo = list(wanted)
        cycle, col, was_busy, hold = 0, 0, False, None
        # Run until every start is taken and its descriptor is out (the band may end first).
        while (todo and col < w) or len(outputs) < len(starts):
            valid = col < w and rng.random() >= gap
            busy = ctx.get(dut.busy)
            if was_busy and not busy:
                falls.append(cycle)
            was_busy = busy
            want = False
            if valid and todo and col + SIDE <= w and not busy:
                if hold is None:                 # columns to wait once the engine is free
                    hold = int(rng.integers(1, 8)) if rng.random() < delay else 0
                want, hold = (True, None) if hold == 0 else (False, hold - 1)
            # Starts that must be ignored: while busy, or without a column.
            junk = (busy or not valid) and rng.random() < spurious
            ctx.set(dut.col_valid, int(valid))
            ctx.set(dut.column.as_value(),
                    _pack(band[:, col] if valid else rng.integers(0, 256, SIDE)))
            ctx.set(dut.start, int(want or junk))
            ctx.set(dut.bin, todo[0] if want else int(rng.integers(bin_mask + 1)))
            if want:
                starts.append((cycle, col, todo.pop(0)))
            if valid:
                col_cycles.append(cycle)
                col += 1
            await ctx.tick()
            cycle += 1
            _collect(ctx, dut, cycle, outputs)
            assert cycle < 400 * (len(wanted) + 2) + 2 * w, "the engine stopped"

    _simulate(dut, bench)
    return dut, starts, outputs, col_cycles, falls


def _check(bins, band, wanted, rng, **kwargs):
    dut, starts, outputs, col_cycles, falls = _run(bins, band, wanted, rng, **kwargs)
    assert [b for *_, b in starts] == list(wanted)
    assert len(outputs) == len(starts)
    xs = np.array([c + R for _, c, _ in starts])
    want = model.describe_binned(band, np.full(len(xs), R), xs,
                                 [b if b < bins else 0 for _, _, b in starts], bins)
    index = {c: n for n, c in enumerate(col_cycles)}
    for (t0, c, b), (t, got, o_bin), row in zip(starts, outputs, want):
        assert o_bin == b
        assert got == row.tobytes(), f"start column {c} (centre x={c + R}) bin {b}"
        # The schedule: o_valid 266 cycles after the 37th column, 302 after the start when
        # the columns came in consecutive cycles.
        last = col_cycles[index[t0] + SIDE - 1]
        assert t == last + dut.latency - (SIDE - 1)
        if last == t0 + SIDE - 1:
            assert t - t0 == dut.latency
    # busy falls cycles_per_keypoint - 36 cycles after the 37th column of the patch.
    for t0, _, _ in starts:
        last = col_cycles[index[t0] + SIDE - 1]
        assert last + dut.cycles_per_keypoint - (SIDE - 1) in falls
    return dut, starts


@pytest.mark.parametrize("bins", [8, 32])
def test_photograph_back_to_back(photos, bins):
    """Blurred photographs, a column every cycle, every keypoint started as busy falls: the
    starts come exactly cycles_per_keypoint apart."""
    rng = np.random.default_rng(bins)
    wanted = _bins(bins, rng, 10)
    band = _bands(photos, 300 * len(wanted), rng)
    dut, starts = _check(bins, band, wanted, rng)
    assert dut.cycles_per_keypoint == 271
    assert np.diff([t for t, _, _ in starts]).tolist() == [271] * (len(starts) - 1)


@pytest.mark.parametrize("bins", [8, 32])
def test_photograph_gaps(photos, bins):
    """Cycles without a column (30 %) and random delays before the starts."""
    rng = np.random.default_rng(100 + bins)
    wanted = _bins(bins, rng, 10)
    band = _bands(photos, 320 * len(wanted), rng)
    _check(bins, band, wanted, rng, gap=0.3, delay=0.3)


@pytest.mark.parametrize("bins", [8, 32])
def test_noise(bins):
    """Uniform and extreme noise (every pixel differs from its neighbours: a column read from
    the wrong ring position or overwritten too early changes the bits)."""
    rng = np.random.default_rng(200 + bins)
    wanted = _bins(bins, rng, 8)
    _check(bins, _noise(300 * len(wanted), rng), wanted, rng, gap=0.1)


def test_photograph_360(photos):
    """B = 360: quadrant starts, odd bins, the five bins with rows of their own, and bins out
    of range (360, 511: described as bin 0), back to back and with gaps."""
    rng = np.random.default_rng(360)
    wanted = [0, 90, 180, 270, 1, 359, 120, 330, 211, 360, 511]
    band = _bands(photos, 300 * len(wanted), rng)
    _check(360, band, wanted[:6], rng)
    _check(360, _noise(300 * 5, rng), wanted[6:], rng, gap=0.2)


def test_constant():
    """A constant patch: every comparison is equal, so every bit is 0."""
    rng = np.random.default_rng(1)
    band = np.full((SIDE, 300 * 3), 173, dtype=np.uint8)
    _check(32, band, [5, 16, 31], rng)


@pytest.mark.slow
@pytest.mark.parametrize("bins", [4, 5, 12, 20, 90, 180, 360])
def test_many_bins(photos, bins):
    """Other B (folded with rows of their own, or stored whole) and many random bins."""
    rng = np.random.default_rng(1000 + bins)
    wanted = _bins(bins, rng, 40)
    dut = BriefEngine(_config(bins))
    # The bins with rows of their own, and the bins a quarter turn from them.
    own = [b for b in dut.table_rows if b >= bins // 4 and dut.quarter_turns]
    wanted[8:8] = own + [(b + bins // 4) % bins for b in own]
    dut._MustUse__silence = True
    band = _bands(photos, 320 * len(wanted), rng)
    _check(bins, band, wanted, rng, gap=0.2, delay=0.3)


@pytest.mark.parametrize("bins", [4, 5, 8, 12, 20, 32, 64, 90, 180, 360])
def test_table_reproduces_lut(bins):
    """For every bin, the table row and quadrant turn the engine uses are lut(B)'s offsets;
    out-of-range bins use bin 0's."""
    dut = BriefEngine(_config(bins))
    for b in range(bins):
        np.testing.assert_array_equal(dut.positions(b), model.lut(bins)[b])
    top = (1 << dut.config.bin_bits) - 1
    if top >= bins:
        np.testing.assert_array_equal(dut.positions(top), model.lut(bins)[0])
    dut._MustUse__silence = True


def test_folding():
    """Rows stored: a quarter of the bins plus the bins that are not turns (360: 5 of them)."""
    expected = {4: 1, 5: 5, 8: 2, 32: 8, 90: 90, 180: 50, 360: 95}
    for bins, rows in expected.items():
        dut = BriefEngine(_config(bins))
        assert len(dut.table_rows) == rows
        assert dut.quarter_turns == (rows < bins)
        assert dut.resources["table_bits"] == rows * PAIRS * 24
        assert dut.resources["patch_bits"] == RING * SIDE * 8
        dut._MustUse__silence = True
    dut = BriefEngine(_config(360))
    assert dut.table_rows[90:] == (120, 150, 210, 300, 330)
    assert dut.decode(120) == (90, 0) and dut.decode(121) == (31, 1) and dut.decode(511) == (0, 0)
    raises(ValueError, r"^Bin must be in 0\.\.511, not 512$", lambda: dut.decode(512))
    dut._MustUse__silence = True


def test_errors():
    raises(TypeError, r"^Configuration must be an OrbConfig, not 32$", lambda: BriefEngine(32))
    raises(ValueError, r"^BriefEngine needs an integer angle_bins in 4\.\.360, not None",
           lambda: BriefEngine(OrbConfig(angle_bins=None)))


def test_signature():
    dut = BriefEngine(_config(360))
    assert dut.config.angle_bins == dut.angle_bins == 360
    assert len(dut.bin) == len(dut.o_bin) == 9
    assert len(dut.descriptor) == PAIRS == 256
    assert len(dut.column.as_value()) == 8 * SIDE
    assert (dut.latency, dut.cycles_per_keypoint) == (302, 271)
    assert (dut.lanes, dut.ring) == (1, RING) and "lane" not in dut.signature.members
    dut._MustUse__silence = True


#: hwsim's waivers plus two idioms of Amaranth's Verilog that this component has (waived for
#: the whole core in sim/waivers.vlt too): constants written at their own width, which the
#: operator extends as Amaranth defines, and the named copies of memory-port nets, which
#: Yosys's memory cells do not read.
_WAIVERS = hwsim.LINT_WAIVERS + """lint_off -rule WIDTHEXPAND
""" + "".join(f"""lint_off -rule UNUSEDSIGNAL -file "*" -match "*: '{name}'"
""" for name in ("addr1", "addr2", "wptr", "wr__*", "rom__addr"))


@pytest.mark.parametrize("bins", [8, 360])
def test_verilog(tmp_path, monkeypatch, bins):
    """The Verilog converts (with the Icarus-safe post-processing) and lints clean."""
    text = convert(BriefEngine(_config(bins)), "engine")
    assert "module engine(" in text
    for name in ("descriptor", "busy", "o_bin", "pixel1", "turn_u1"):
        assert name in text
    path = tmp_path / "engine.v"
    path.write_text(text)
    monkeypatch.setattr(hwsim, "LINT_WAIVERS", _WAIVERS)
    hwsim.lint(path)


# -- P lanes -----------------------------------------------------------------------------------
#
# A beat carries P columns, lane 0 the leftmost; a start names the lane of its patch's left
# column. The Python reference is the same as at one lane: describe_binned at the centre 18
# columns right of that column; the schedule is orbacc.model.timing's engine_* functions,
# counted in beats.

LANES = (2, 4, 8)


def _lane_config(bins, lanes):
    return OrbConfig(width=640, height=480, angle_bins=bins, pixels_per_clock=lanes)


def _run_lanes(bins, lanes, band, wanted, rng, gap=0.0, delay=0.0, spurious=0.3, late=None):
    """Stream ``band``'s columns P a beat, starting a keypoint with each ``(bin, lane)`` of
    ``wanted`` in turn, as soon as ``busy`` is low (or, with probability ``delay``, a few beats
    later) while its patch fits in the band.

    With ``late`` = (lo, hi) the engine is built with ``late_bin`` and each keypoint's bin comes
    in one ``bin_valid`` pulse lo .. hi cycles after its start (during the capture or after).

    Returns the engine, the taken starts ``[(cycle, beat, lane, bin)]`` (with ``late``, also
    the cycle of the bin), the outputs
    ``[(cycle, bytes, o_bin)]``, the valid beats' cycles, the cycles where ``busy`` fell, and a
    trace per cycle of ``(take, valid, busy, busy_next, busy_next2, capturing, last_column,
    last_two)``.
    """
    dut = BriefEngine(_lane_config(bins, lanes), late_bin=late is not None)
    bin_mask = (1 << dut.config.bin_bits) - 1
    w = band.shape[1]
    assert w % lanes == 0
    beats = w // lanes
    packed = _pack_beats(band, lanes)
    starts, outputs, col_cycles, falls, trace = [], [], [], [], []

    async def bench(ctx):
        todo = list(wanted)
        cycle, beat, was_busy, hold = 0, 0, False, None
        bin_at = {}                                   # cycle -> the late bin due then
        while (todo and beat < beats) or len(outputs) < len(starts):
            valid = beat < beats and rng.random() >= gap
            busy = ctx.get(dut.busy)
            if was_busy and not busy:
                falls.append(cycle)
            was_busy = busy
            want = False
            if valid and todo and (beat * lanes + todo[0][1] + SIDE <= w) and not busy:
                if hold is None:
                    hold = int(rng.integers(1, 8)) if rng.random() < delay else 0
                want, hold = (True, None) if hold == 0 else (False, hold - 1)
            junk = (busy or not valid) and rng.random() < spurious
            ctx.set(dut.col_valid, int(valid))
            ctx.set(dut.column.as_value(), packed[beat] if valid else
                    int(rng.integers(0, 1 << 62)) * int(rng.integers(0, 1 << 62)))
            ctx.set(dut.start, int(want or junk))
            due = bin_at.pop(cycle, None)
            if late is None:
                ctx.set(dut.bin, todo[0][0] if want else int(rng.integers(bin_mask + 1)))
            else:
                # The start's own bin input is junk: only the pulse counts.
                ctx.set(dut.bin, due if due is not None else int(rng.integers(bin_mask + 1)))
                ctx.set(dut.bin_valid, int(due is not None))
            ctx.set(dut.lane, todo[0][1] if want else int(rng.integers(lanes)))
            trace.append((want, valid) + tuple(ctx.get(s) for s in (
                dut.busy, dut.busy_next, dut.busy_next2, dut.capturing, dut.last_column,
                dut.last_two)))
            if want:
                b, lane = todo.pop(0)
                if late is None:
                    starts.append((cycle, beat, lane, b))
                else:
                    t_bin = cycle + int(rng.integers(late[0], late[1] + 1))
                    bin_at[t_bin] = b
                    starts.append((cycle, beat, lane, b, t_bin))
            if valid:
                col_cycles.append(cycle)
                beat += 1
            await ctx.tick()
            cycle += 1
            _collect(ctx, dut, cycle, outputs)
            assert cycle < 400 * (len(wanted) + 2) + 2 * beats, "the engine stopped"

    _simulate(dut, bench)
    return dut, starts, outputs, col_cycles, falls, trace


def _check_lanes(bins, lanes, band, wanted, rng, **kwargs):
    """Run and check every descriptor, o_bin, the o_valid and busy-fall cycles against
    orbacc.model.timing, and the look-ahead outputs against what busy and capturing do."""
    dut, starts, outputs, col_cycles, falls, trace = _run_lanes(bins, lanes, band, wanted, rng,
                                                                **kwargs)
    # Without a late bin, no bin cycle: the counts start at the patch's last beat.
    starts = [s if len(s) == 5 else (*s, None) for s in starts]
    assert [(b, lane) for _, _, lane, b, _ in starts] == list(wanted)
    assert len(outputs) == len(starts)
    xs = np.array([beat * lanes + lane + R for _, beat, lane, _, _ in starts])
    want = model.describe_binned(band, np.full(len(xs), R), xs,
                                 [b if b < bins else 0 for _, _, _, b, _ in starts], bins)
    index = {c: n for n, c in enumerate(col_cycles)}
    expected_falls, capture = [], {}
    waited = 0
    for (t0, beat, lane, b, t_bin), (t, got, o_bin), row in zip(starts, outputs, want):
        assert o_bin == b
        assert got == row.tobytes(), f"start beat {beat} lane {lane} (x={beat * lanes + lane + R}) bin {b}"
        n = timing.engine_beats(lanes, lane)
        mine = col_cycles[index[t0]:index[t0] + n]
        capture.update({c: n - k for k, c in enumerate(mine)})    # beats left, this one included
        last = mine[-1]
        ready = timing.engine_ready(last, t_bin)
        waited += ready > last
        assert t == ready + timing.engine_result(lanes, lane)
        expected_falls.append(ready + timing.engine_free(lanes, lane))
        if last == t0 + n - 1 and ready == last:  # a beat every cycle of the capture, no wait
            assert t - t0 == timing.engine_latency(lanes, lane) == dut.lane_latency(lane)
            assert (expected_falls[-1] - t0 == timing.engine_cycles(lanes, lane)
                    == dut.lane_cycles_per_keypoint(lane))
    assert falls == expected_falls
    # busy_next, busy_next2: what busy becomes without a take; last_column, last_two: the next
    # (the one after the next) valid beat is the patch's last; capturing: beats are to come.
    takes = [i for i, tr in enumerate(trace) if tr[0]]
    left = 0
    for i, (take, valid, busy, nxt, nxt2, capturing, last1, last2) in enumerate(trace):
        assert capturing == (left > 0)
        assert last1 == (left == 1) and last2 == (left == 2)
        if i + 1 < len(trace) and not take:
            assert nxt == trace[i + 1][2]
        if i + 2 < len(trace) and not take and not trace[i + 1][0]:
            assert nxt2 == trace[i + 2][2]
        if take:
            left = capture[i] - 1
        elif valid and left:
            left -= 1
    assert takes == [t0 for t0, *_ in starts]
    if kwargs.get("late"):
        assert waited, "no evaluation waited for its bin"
    return dut, starts


def _lane_starts(bins, lanes, rng, rounds=1):
    """Every lane ``rounds`` times in random order, each with a bin from _bins."""
    order = [lane for _ in range(rounds) for lane in rng.permutation(lanes).tolist()]
    return list(zip(_bins(bins, rng, len(order)), order))


@pytest.mark.parametrize("lanes", LANES)
@pytest.mark.parametrize("bins", [8, 32])
def test_lanes_photograph_back_to_back(photos, bins, lanes):
    """Blurred photographs, a beat every cycle, every lane started twice, each start in the
    cycle busy falls: the starts come exactly engine_cycles(P, lane) apart."""
    rng = np.random.default_rng(10 * lanes + bins)
    wanted = _lane_starts(bins, lanes, rng, rounds=2)
    band = _bands(photos, 300 * lanes * (len(wanted) + 1), rng)
    dut, starts = _check_lanes(bins, lanes, band, wanted, rng)
    gaps = np.diff([t for t, *_ in starts]).tolist()
    assert gaps == [timing.engine_cycles(lanes, lane) for _, _, lane, *_ in starts[:-1]]


@pytest.mark.parametrize("lanes", LANES)
def test_lanes_photograph_gaps(photos, lanes):
    """Cycles without a beat (30 %), random delays before the starts, every lane."""
    rng = np.random.default_rng(300 + lanes)
    wanted = _lane_starts(32, lanes, rng)
    band = _bands(photos, 400 * lanes * (len(wanted) + 1), rng)
    _check_lanes(32, lanes, band, wanted, rng, gap=0.3, delay=0.3)


@pytest.mark.parametrize("lanes", LANES)
def test_lanes_noise(lanes):
    """Uniform and extreme noise, every lane, back to back and with 20 % gaps: a column read
    from the wrong lane, word or ring position, or overwritten too early, changes the bits."""
    rng = np.random.default_rng(400 + lanes)
    wanted = _lane_starts(32, lanes, rng)
    _check_lanes(32, lanes, _noise(300 * lanes * (len(wanted) + 1), rng), wanted, rng)
    wanted = _lane_starts(32, lanes, rng)
    _check_lanes(32, lanes, _noise(400 * lanes * (len(wanted) + 1), rng), wanted, rng,
                 gap=0.2, delay=0.2)


@pytest.mark.parametrize("lanes", LANES)
def test_lanes_360(photos, lanes):
    """B = 360 at P lanes: quadrant starts, the bins with rows of their own and bins out of
    range, every lane, back to back on a photograph and with gaps on noise."""
    rng = np.random.default_rng(3600 + lanes)
    bins = [0, 90, 180, 270, 1, 359, 120, 330, 211, 360, 511, 150, 210, 300, 45, 7]
    order = rng.permutation(lanes).tolist()
    wanted = list(zip(bins, order))
    _check_lanes(360, lanes, _bands(photos, 300 * lanes * (lanes + 1), rng), wanted, rng)
    wanted = list(zip(bins[::-1], rng.permutation(lanes).tolist()))
    _check_lanes(360, lanes, _noise(400 * lanes * (lanes + 1), rng), wanted, rng, gap=0.2)


@pytest.mark.parametrize("lanes", LANES)
def test_lanes_late_bin(photos, lanes):
    """late_bin: each bin in one pulse 1 to 60 cycles after its start, during the capture (which
    lasts 5 to 19 beats) or after it, with gaps in the beats: the descriptor of that bin, and
    o_valid and the fall of busy counted from the later of the patch's last beat and the cycle
    after the bin (engine_ready); some evaluations wait for their bin."""
    rng = np.random.default_rng(70 + lanes)
    wanted = _lane_starts(32, lanes, rng, rounds=3)
    band = _bands(photos, 400 * lanes * (len(wanted) + 1), rng)
    _check_lanes(32, lanes, band, wanted, rng, gap=0.2, delay=0.3, late=(1, 60))


def test_lanes_timing():
    """orbacc.model.timing's engine functions: today's constants at one lane, the values of
    every lane at 2, 4 and 8, and the engine's own schedule equal to them."""
    assert timing.engine_beats(1, 0) == SIDE
    assert (timing.engine_result(1, 0), timing.engine_free(1, 0)) == (timing.ENGINE_RESULT,
                                                                      timing.ENGINE_FREE)
    assert (timing.engine_latency(1, 0), timing.engine_cycles(1, 0)) == (302, 271)
    expected = {2: ([19] * 2, 249), 4: ([10] * 4, 248), 8: ([5] * 4 + [6] * 4, 253)}
    for lanes, (beats, free) in expected.items():
        dut = BriefEngine(_lane_config(32, lanes))
        assert dut.lanes == lanes and dut.ring == timing.engine_ring(lanes)
        assert dut.resources["ring_columns"] == dut.ring == {2: 64, 4: 128, 8: 256}[lanes]
        assert dut.resources["ring_words"] == dut.ring // lanes
        for lane in range(lanes):
            assert timing.engine_beats(lanes, lane) == beats[lane]
            assert timing.engine_result(lanes, lane) == 266
            assert timing.engine_free(lanes, lane) == free
            assert dut.lane_latency(lane) == timing.engine_latency(lanes, lane) == beats[lane] + 265
            assert (dut.lane_cycles_per_keypoint(lane) == timing.engine_cycles(lanes, lane)
                    == beats[lane] - 1 + free)
        assert len(dut.lane) == (lanes - 1).bit_length()
        assert len(dut.column.as_value()) == 8 * SIDE * lanes
        dut._MustUse__silence = True
    for bad in (0, 3, 16, True):
        with pytest.raises(ValueError, match=rf"^Lanes must be one of 1, 2, 4, 8, not {bad!r}$"):
            timing.engine_beats(bad, 0)
    for bad in (-1, 4, 1.0):
        with pytest.raises(ValueError, match=rf"^Lane must be an integer in 0\.\.3, not "):
            timing.engine_free(4, bad)


@pytest.mark.parametrize("lanes", LANES)
def test_lanes_verilog(tmp_path, monkeypatch, lanes):
    """The Verilog at P lanes converts and lints clean."""
    text = convert(BriefEngine(_lane_config(32, lanes)), "engine")
    assert "module engine(" in text and "lane" in text
    path = tmp_path / "engine.v"
    path.write_text(text)
    monkeypatch.setattr(hwsim, "LINT_WAIVERS", _WAIVERS)
    hwsim.lint(path)


@pytest.mark.parametrize("lanes", [4, 8])
def test_lanes_in_order(photos, lanes):
    """in_order (the pool's engines at four and eight lanes): a start in a cycle without a beat
    takes the next valid beat as its start beat; the evaluation is set up only with ``go``,
    and ``o_valid`` follows ``setup`` by a fixed count; every descriptor is its patch's, in the
    bin of its late pulse."""
    bins = 32
    rng = np.random.default_rng(900 + lanes)
    dut = BriefEngine(_lane_config(bins, lanes), late_bin=True, in_order=True)
    wanted = _lane_starts(bins, lanes, rng, rounds=2)
    band = _bands(photos, 600 * lanes * (len(wanted) + 1), rng)
    w = band.shape[1]
    beats = w // lanes
    packed = _pack_beats(band, lanes)
    starts, outputs, setups, beatless = [], [], [], []

    async def bench(ctx):
        todo = list(wanted)
        cycle, beat, bin_at = 0, 0, {}
        while (todo and beat < beats) or len(outputs) < len(starts):
            valid = beat < beats and rng.random() >= 0.3
            want = (bool(todo) and not ctx.get(dut.busy) and beat * lanes + todo[0][1] + SIDE <= w
                    and rng.random() < 0.5)
            ctx.set(dut.col_valid, int(valid))
            ctx.set(dut.column.as_value(), packed[beat] if valid else
                    int(rng.integers(0, 1 << 62)) * int(rng.integers(0, 1 << 62)))
            ctx.set(dut.start, int(want))
            ctx.set(dut.lane, todo[0][1] if want else int(rng.integers(lanes)))
            due = bin_at.pop(cycle, None)
            ctx.set(dut.bin, due if due is not None else int(rng.integers(bins)))
            ctx.set(dut.bin_valid, int(due is not None))
            ctx.set(dut.go, int(rng.random() < 0.3))
            if ctx.get(dut.setup):
                setups.append(cycle)
            if want:
                b, lane = todo.pop(0)
                bin_at[cycle + int(rng.integers(1, 40))] = b
                # The start beat: this one if it is valid, else the next valid one, which is
                # the same index (the stream has not moved on).
                starts.append((beat, lane, b))
                if not valid:
                    beatless.append(cycle)
            if valid:
                beat += 1
            await ctx.tick()
            cycle += 1
            _collect(ctx, dut, cycle, outputs)
            assert cycle < 2000 * (len(wanted) + 2) + 4 * beats, "the engine stopped"

    _simulate(dut, bench)
    assert beatless, "no start came without a beat"
    assert len(outputs) == len(setups) == len(starts) == len(wanted)
    xs = np.array([beat * lanes + lane + R for beat, lane, _ in starts])
    want = model.describe_binned(band, np.full(len(xs), R), xs, [b for *_, b in starts], bins)
    for (beat, lane, b), (_, got, o_bin), row in zip(starts, outputs, want):
        assert o_bin == b and got == row.tobytes(), f"start beat {beat} lane {lane} bin {b}"
    # o_valid a fixed count after the setup: ENGINE_RESULT cycles count from the ready cycle
    # (engine_ready), and an evaluation is set up in the cycle after it at the earliest.
    assert {t - s for (t, *_), s in zip(outputs, setups)} == {timing.ENGINE_RESULT - 1}
