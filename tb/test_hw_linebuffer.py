"""Tests of ``hw/linebuffer.py``: the line buffer and the sliding window against numpy frames.

The reference is the pixel stream itself: for an input pixel of line ``Y`` of the stream (lines
of successive frames concatenated), output row ``r`` of its column is line
``Y - (rows - 1) + r`` of the stream, or 0 before the first line (the memory starts at zero).
This also checks the documented frame start: the rows above row 0 hold the previous frame.
Beats are separated by random idle cycles during which the inputs carry junk and the outputs
must hold.
"""


import numpy as np
import pytest

from hwsim import pack, raises, run, unpack
from orbacc.hw.linebuffer import LineBuffer, Window
from orbacc.model import OrbConfig

BITS = 8


def _config(lanes=1):
    return OrbConfig(width=64, height=64, pixels_per_clock=lanes)


def _stream_lines(dut, lines, rng, idle):
    """Drive ``lines`` (stream of lines, shape (N, width)) beat by beat with random idle cycles.

    Returns, for every accepted beat, ``(line, beat, column array (lanes, rows), o_valid, tag)``.
    """
    lanes, rows = dut.lanes, dut.rows
    results = []

    async def bench(ctx):
        held = None
        for y, line in enumerate(lines):
            for b in range(dut.depth):
                while rng.random() < idle:
                    ctx.set(dut.en, 0)
                    ctx.set(dut.x, int(rng.integers(dut.depth)))
                    ctx.set(dut.i.as_value(), pack(rng.integers(0, 256, lanes)))
                    ctx.set(dut.i_valid, int(rng.integers(2)))
                    await ctx.tick()
                    if held is not None:
                        assert ctx.get(dut.o.as_value()) == held[0]
                        assert ctx.get(dut.o_valid) == held[1]
                tag = int(rng.integers(2))
                ctx.set(dut.en, 1)
                ctx.set(dut.x, b)
                ctx.set(dut.i.as_value(), pack(line[b * lanes:(b + 1) * lanes]))
                ctx.set(dut.i_valid, tag)
                await ctx.tick()
                word, valid = ctx.get(dut.o.as_value()), ctx.get(dut.o_valid)
                held = word, valid
                results.append((y, b, unpack(word, lanes * rows).reshape(lanes, rows),
                                valid, tag))

    run(dut, bench)
    return results


def _expected_column(lines, y, columns, rows):
    """Rows ``y - rows + 1 .. y`` of the stream at ``columns``, zeros before line 0."""
    out = np.zeros((len(columns), rows), dtype=np.int64)
    for r in range(rows):
        src = y - (rows - 1) + r
        if src >= 0:
            out[:, r] = lines[src, columns]
    return out


def _check_stream(dut, lines, results):
    """The output after each beat is the column of the beat ``latency - 1`` beats before it."""
    assert len(results) == len(lines) * dut.depth
    lag = dut.latency - 1
    for (y, b, _, _, tag), (_, _, got, valid, _) in zip(results, results[lag:]):
        columns = np.arange(b * dut.lanes, (b + 1) * dut.lanes)
        np.testing.assert_array_equal(got, _expected_column(lines, y, columns, dut.rows),
                                      err_msg=f"line {y} beat {b}")
        assert valid == tag


@pytest.mark.parametrize("rows, transparent", [(2, True), (3, True), (7, True), (7, False)])
def test_frames(rows, transparent):
    """Three 64x6 random frames back to back, every output column of every beat."""
    rng = np.random.default_rng(rows)
    lines = rng.integers(0, 256, (3 * 6, 64))
    dut = LineBuffer(_config(), rows, transparent=transparent)
    assert dut.latency == 2 and dut.depth == 64 and dut.width == 64
    assert dut.transparent == transparent
    _check_stream(dut, lines, _stream_lines(dut, lines, rng, idle=0.3))


def test_frames_extreme_pixels():
    """Lines of 0 and 255 alternating with random ones, no idle cycles."""
    rng = np.random.default_rng(7)
    lines = rng.integers(0, 256, (8, 64))
    lines[::3] = 255
    lines[1::4] = 0
    dut = LineBuffer(_config(), 4)
    _check_stream(dut, lines, _stream_lines(dut, lines, rng, idle=0.0))


def test_two_lanes():
    """P = 2: 32 beats per line, two columns per beat."""
    rng = np.random.default_rng(2)
    lines = rng.integers(0, 256, (2 * 4, 64))
    dut = LineBuffer(_config(lanes=2), 3)
    assert dut.depth == 32 and dut.lanes == 2
    _check_stream(dut, lines, _stream_lines(dut, lines, rng, idle=0.3))


@pytest.mark.parametrize("lanes", [1, 2])
def test_single_beat_lines(lanes):
    """Lines of one beat: read and write hit the same address on every beat (transparency)."""
    rng = np.random.default_rng(lanes)
    lines = rng.integers(0, 256, (40, lanes))
    dut = LineBuffer(_config(lanes), 5, width=lanes)
    assert dut.depth == 1
    _check_stream(dut, lines, _stream_lines(dut, lines, rng, idle=0.3))


def test_single_beat_lines_opaque():
    """Without transparency a line of one beat misses the previous beat's write-back."""
    rng = np.random.default_rng(4)
    lines = rng.integers(0, 256, (20, 1))
    dut = LineBuffer(_config(), 5, width=1, transparent=False)
    with pytest.raises(AssertionError):
        _check_stream(dut, lines, _stream_lines(dut, lines, rng, idle=0.0))


def test_opaque_lines_of_three_beats():
    """Without transparency a word is written back during the beat after next: lines of three
    beats are exact, lines of two are not (the write-back and the next read coincide)."""
    rng = np.random.default_rng(5)
    lines = rng.integers(0, 256, (20, 3))
    dut = LineBuffer(_config(), 5, width=3, transparent=False)
    _check_stream(dut, lines, _stream_lines(dut, lines, rng, idle=0.3))
    dut = LineBuffer(_config(), 5, width=2, transparent=False)
    with pytest.raises(AssertionError):
        _check_stream(dut, lines[:, :2], _stream_lines(dut, lines[:, :2], rng, idle=0.3))


def test_bits():
    """A 1-bit line buffer (e.g. for a corner map)."""
    rng = np.random.default_rng(1)
    lines = rng.integers(0, 2, (6, 64))
    dut = LineBuffer(_config(), 3, bits=1)
    lanes, rows, results = dut.lanes, dut.rows, []

    async def bench(ctx):
        for y, line in enumerate(lines):
            for b in range(64):
                ctx.set(dut.en, 1)
                ctx.set(dut.x, b)
                ctx.set(dut.i.as_value(), int(line[b]))
                await ctx.tick()
                results.append((y, b, unpack(ctx.get(dut.o.as_value()), rows, 1)))

    run(dut, bench)
    lag = dut.latency - 1
    for (y, b, _), (_, _, got) in zip(results, results[lag:]):
        np.testing.assert_array_equal(got, _expected_column(lines, y, [b], rows)[0])
    assert lanes == 1


@pytest.mark.parametrize("args, kwargs, error, message", [
    ((1,), {}, ValueError, r"^Rows must be an integer greater than or equal to 2, not 1$"),
    ((7.0,), {}, TypeError, r"^Rows must be an integer, not 7\.0$"),
    ((7,), {"width": 0}, ValueError,
     r"^Width must be an integer greater than or equal to 1, not 0$"),
    ((7,), {"bits": 0}, ValueError, r"^Bits must be an integer greater than or equal to 1, not 0$"),
])
def test_linebuffer_errors(args, kwargs, error, message):
    raises(error, message, lambda: LineBuffer(_config(), *args, **kwargs))


def test_linebuffer_errors_config():
    raises(TypeError, r"^Configuration must be an OrbConfig, not 64$", lambda: LineBuffer(64, 7))
    raises(ValueError, r"^Width must be a multiple of pixels_per_clock \(2\), not 63$",
           lambda: LineBuffer(_config(lanes=2), 7, width=63))


def _check_window(rows, cols, lanes, beats, seed):
    rng = np.random.default_rng(seed)
    dut = Window(rows, cols, lanes=lanes)
    stream = rng.integers(0, 256, (beats * lanes, rows))   # columns in stream order
    results = []

    async def bench(ctx):
        held = None
        for b in range(beats):
            while rng.random() < 0.3:
                ctx.set(dut.en, 0)
                ctx.set(dut.i.as_value(), pack(rng.integers(0, 256, lanes * rows)))
                await ctx.tick()
                if held is not None:
                    assert ctx.get(dut.o.as_value()) == held
            ctx.set(dut.en, 1)
            ctx.set(dut.i.as_value(), pack(stream[b * lanes:(b + 1) * lanes].ravel()))
            await ctx.tick()
            held = ctx.get(dut.o.as_value())
            results.append((b, unpack(held, rows * cols).reshape(rows, cols)))

    run(dut, bench)
    padded = np.concatenate([np.zeros((cols, rows), dtype=stream.dtype), stream])
    for b, got in results:
        end = cols + (b + 1) * lanes                       # one past the newest column
        np.testing.assert_array_equal(got, padded[end - cols:end].T, err_msg=f"beat {b}")
    assert dut.latency == 1


@pytest.mark.parametrize("rows, cols", [(7, 7), (3, 31), (1, 1)])
def test_window(rows, cols):
    """The window holds the last ``cols`` columns, ``o[r][c]``, newest at ``c = cols - 1``."""
    _check_window(rows, cols, 1, beats=3 * cols + 5, seed=rows * cols)


@pytest.mark.parametrize("rows, cols, lanes", [(7, 8, 2), (2, 3, 4)])
def test_window_lanes(rows, cols, lanes):
    """Several columns per beat, including more lanes than columns."""
    _check_window(rows, cols, lanes, beats=20, seed=lanes)


def test_window_errors():
    raises(ValueError, r"^Columns must be an integer greater than or equal to 1, not 0$",
           lambda: Window(7, 0))
    raises(TypeError, r"^Lanes must be an integer, not '2'$", lambda: Window(7, 7, lanes="2"))


def test_verilog():
    """The wide memory converts to Verilog as one memory array."""
    from amaranth.back import verilog

    text = verilog.convert(LineBuffer(_config(), 7), name="linebuffer")
    assert "module linebuffer" in text
    assert text.count("reg [47:0]") >= 1        # one word of 6 stored lines of 8 bits
