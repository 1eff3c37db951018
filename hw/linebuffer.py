"""Line buffer and sliding window: the storage every 2-D stage of the pixel pipeline reads.

A :class:`LineBuffer` turns the raster stream of beats into columns of ``rows`` vertically
aligned pixels; a :class:`Window` turns the columns into a ``rows x cols`` neighbourhood.
Neither computes anything, so there is no model stage of the same name: the reference is the
numpy frame itself (``frame[y - rows + 1 + r, x]``).

Index conventions, shared with every consumer:

* A beat carries ``P = config.pixels_per_clock`` pixels in lanes; lane ``p`` of beat ``b`` of a
  line is pixel column ``b * P + p``.
* A column is indexed by row, 0 = the oldest (topmost) line.
* A window is indexed ``[row][column]`` like a numpy image, ``[0][0]`` = oldest line, oldest
  (leftmost) column.
"""

from amaranth.hdl import Module, Signal, unsigned
from amaranth.lib import data, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out
from amaranth.utils import ceil_log2

from orbacc.model.config import OrbConfig
from orbacc.model import timing as model_timing

__all__ = ["LineBuffer", "Window"]


def _check_count(name, value, minimum):
    if isinstance(value, bool) or not isinstance(value, int):
        raise TypeError(f"{name} must be an integer, not {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be an integer greater than or equal to {minimum}, "
                         f"not {value!r}")


class LineBuffer(wiring.Component):
    """Keep the last ``rows - 1`` lines and output ``rows`` vertically aligned pixels per beat.

    Storage is **one wide memory** of ``width // P`` words, one word per beat position, each
    word holding that beat's ``P`` pixels of all ``rows - 1`` stored lines (oldest line in the
    low bits). Every beat reads the word at its column and, on the next beat, writes it back
    shifted by one line with the new pixels appended. One wide memory rather than one per line
    because block RAMs are deep and narrow: ``rows - 1`` memories of ``width`` bytes take a
    block RAM apiece (a 640 x 8 line fills 28 % of an 18 kbit BRAM), while one
    ``width x 8(rows-1)P`` memory is split by the synthesis tool into blocks used at their full
    width (640 x 288 bits, for ``rows`` = 37: 8 BRAM36 as 1K x 36, 62 % full, instead of 36
    BRAM18), with one address decoder, one read and one write port; the shift is wiring.

    Timing (``latency`` = 2): the read port is synchronous and enabled by ``en``; the input
    beat is registered alongside it; then the read word and the beat are registered again
    (``column``, ``column_pixels``), the output register a block RAM has, so that no stage
    reads a block RAM's output directly (its clock-to-out, 5.6 ns on ECP5, and the routing to
    the consumers were the stage's critical path). So ``o`` shows the column of a beat from the
    clock edge that accepts the next beat until the edge after it, during which a downstream
    stage samples it. The write-back of a beat happens during the next accepted beat, from the
    read port itself, whose read is then at the next beat position. Only two consecutive beats at the same
    position (a line of one beat) read the address being written; with ``transparent`` (the
    default) the read port is transparent to the write port and even such lines stay exact.
    ``transparent=False`` removes the bypass that transparency costs in the generated Verilog
    (a registered address comparison and an ``8(rows-1)P``-bit multiplexer plus two word
    registers, as block RAMs do not forward between their two ports), and writes each word
    back from the output register one beat later, during the beat after next (no path from a
    block RAM output to a block RAM input); the output is then exact for lines of at least
    three beats, which every well-formed frame has (``width // P >= 8``).

    Frame start: the memory is never cleared (it starts at zero after configuration). During
    the first ``rows - 1`` lines of a frame, output rows ``r < rows - 1 - y`` (rows above row 0)
    hold the last lines of the previous frame at the same columns, or zeros after power-up;
    the top ignores every output that depends on a row before 0. Nothing else depends on the
    frame: back-to-back frames need no reset.

    Parameters
    ----------
    config : OrbConfig
        Gives ``pixels_per_clock`` (``P``, the lanes of a beat) and ``width``.
    rows : int
        Pixels per output column, at least 2 (``rows - 1`` stored lines).
    width : int or None
        Pixels per line, a positive multiple of ``P``; ``None`` means ``config.width``.
    bits : int
        Bits per pixel, at least 1.
    transparent : bool
        Forward a write to a read of the same address in the same cycle (see above).

    Raises
    ------
    TypeError
        If ``config`` is not an :class:`OrbConfig` or a count is not an integer.
    ValueError
        If a count is out of range or ``width`` is not a multiple of ``P``.

    Members
    -------
    en : In(1)
        A beat is accepted this cycle. With ``en`` = 0 nothing changes (the memory neither
        reads nor writes).
    x : In(ceil_log2(width // P))
        Index of the input beat in its line, ``0 .. width // P - 1`` (pixel columns
        ``x * P .. x * P + P - 1``; for ``P`` = 1 the column). It addresses the memory: the top
        provides its beat counter and must keep it below ``width // P`` on malformed lines.
    i : In(ArrayLayout(unsigned(bits), P))
        The beat's pixels, lane ``p`` = column ``x * P + p``.
    i_valid : In(1)
        Tag carried with the beat (e.g. "inside the frame"); ``o_valid`` is it delayed.
    o : Out(ArrayLayout(ArrayLayout(unsigned(bits), rows), P))
        ``o[p][r]``: column ``x * P + p`` of the beat accepted ``latency`` beats ago, row ``r``
        of it: the line ``rows - 1 - r`` lines above the input line (``r = rows - 1`` is the
        input pixel itself).
    o_valid : Out(1)
        ``i_valid`` of that beat.
    """

    #: En-cycles from input to output.
    LATENCY = 2
    assert LATENCY == model_timing.LINE_BUFFER

    def __init__(self, config, rows, width=None, bits=8, *, transparent=True):
        if not isinstance(config, OrbConfig):
            raise TypeError(f"Configuration must be an OrbConfig, not {config!r}")
        _check_count("Rows", rows, 2)
        lanes = config.pixels_per_clock
        if width is None:
            width = config.width
        _check_count("Width", width, 1)
        if width % lanes:
            raise ValueError(f"Width must be a multiple of pixels_per_clock ({lanes}), "
                             f"not {width!r}")
        _check_count("Bits", bits, 1)

        self._config = config
        self._rows   = rows
        self._width  = width
        self._bits   = bits
        self._lanes  = lanes
        self._depth  = width // lanes
        self._transparent = bool(transparent)

        pixels = data.ArrayLayout(unsigned(bits), lanes)
        super().__init__({
            "en":      In(1),
            "x":       In(ceil_log2(self._depth)),
            "i":       In(pixels),
            "i_valid": In(1),
            "o":       Out(data.ArrayLayout(data.ArrayLayout(unsigned(bits), rows), lanes)),
            "o_valid": Out(1),
        })

    @property
    def config(self):
        """The configuration the buffer was built for."""
        return self._config

    @property
    def rows(self):
        """Pixels per output column."""
        return self._rows

    @property
    def width(self):
        """Pixels per line."""
        return self._width

    @property
    def bits(self):
        """Bits per pixel."""
        return self._bits

    @property
    def lanes(self):
        """Pixels per beat (``config.pixels_per_clock``)."""
        return self._lanes

    @property
    def depth(self):
        """Words of the memory: beats per line."""
        return self._depth

    @property
    def transparent(self):
        """Whether the read port forwards a simultaneous write to the same address."""
        return self._transparent

    @property
    def latency(self):
        """Accepted beats from an input beat to its output column: 2."""
        return self.LATENCY

    def elaborate(self, platform):
        m = Module()

        # word[k][p]: stored line k (0 = oldest) at lane p of the beat position.
        word = data.ArrayLayout(data.ArrayLayout(unsigned(self._bits), self._lanes),
                                self._rows - 1)
        m.submodules.mem = mem = Memory(shape=word, depth=self._depth, init=[])
        wr = mem.write_port()
        rd = mem.read_port(transparent_for=(wr,) if self._transparent else ())

        last_i = Signal.like(self.i)
        last_x = Signal.like(self.x)
        primed = Signal()       # a beat has been read and awaits its write-back

        m.d.comb += [
            rd.en.eq(self.en),
            rd.addr.eq(self.x),
        ]
        column = Signal(word, name="column")
        column_pixels = Signal.like(self.i, name="column_pixels")
        column_x = Signal.like(self.x, name="column_x")
        column_primed = Signal()
        last_valid = Signal()
        with m.If(self.en):
            m.d.sync += [
                last_i.eq(self.i),
                last_x.eq(self.x),
                primed.eq(1),
                last_valid.eq(self.i_valid),
                column.eq(rd.data),
                column_pixels.eq(last_i),
                column_x.eq(last_x),
                column_primed.eq(primed),
                self.o_valid.eq(last_valid),
            ]

        # Write back a beat's word, one line older, with its pixels appended: transparent, from
        # the read port during the next beat (so that even a line of one beat is exact); else
        # from the output register during the beat after next, so that no path runs from one
        # block RAM's output to another's input (the shift by a line moves bits between the
        # blocks of a wide word), which lines of three beats or more allow.
        if self._transparent:
            src, src_pixels, src_x, src_primed = rd.data, last_i, last_x, primed
        else:
            src, src_pixels, src_x, src_primed = column, column_pixels, column_x, column_primed
        m.d.comb += [
            wr.en.eq(self.en & src_primed),
            wr.addr.eq(src_x),
            wr.data[self._rows - 2].eq(src_pixels),
        ]
        for k in range(self._rows - 2):
            m.d.comb += wr.data[k].eq(src[k + 1])

        for p in range(self._lanes):
            for r in range(self._rows - 1):
                m.d.comb += self.o[p][r].eq(column[r][p])
            m.d.comb += self.o[p][self._rows - 1].eq(column_pixels[p])
        return m


class Window(wiring.Component):
    """Hold the last ``cols`` columns of ``rows`` pixels: a sliding ``rows x cols`` window.

    A shift register of columns, advanced by ``lanes`` columns on every accepted beat. Its input
    has the shape of :attr:`LineBuffer.o`, so a line buffer of the same ``rows`` and lanes
    connects directly. With ``lanes`` = P > 1, ``cols + P - 1`` columns give the full ``cols``
    -wide window of each of the P centres of a beat.

    Parameters
    ----------
    rows : int
        Pixels per column, at least 1.
    cols : int
        Columns held, at least 1.
    bits : int
        Bits per pixel, at least 1.
    lanes : int
        Columns shifted in per beat, at least 1 (``config.pixels_per_clock``).

    Raises
    ------
    TypeError
        If a count is not an integer.
    ValueError
        If a count is below its minimum.

    Members
    -------
    en : In(1)
        Shift in the input columns this cycle; with ``en`` = 0 the window holds.
    i : In(ArrayLayout(ArrayLayout(unsigned(bits), rows), lanes))
        ``i[p][r]``: the columns of the beat, lane ``p`` to the right of lane ``p - 1``.
    o : Out(ArrayLayout(ArrayLayout(unsigned(bits), cols), rows))
        ``o[r][c]``: row ``r`` (0 = top) of column ``c`` (``cols - 1`` = lane ``lanes - 1`` of
        the beat accepted ``latency`` beats ago, ``cols - 1 - j`` = the ``j``-th column before it).
    """

    #: En-cycles from input to output.
    LATENCY = 1
    assert LATENCY == model_timing.WINDOW

    def __init__(self, rows, cols, bits=8, *, lanes=1):
        _check_count("Rows", rows, 1)
        _check_count("Columns", cols, 1)
        _check_count("Bits", bits, 1)
        _check_count("Lanes", lanes, 1)
        self._rows  = rows
        self._cols  = cols
        self._bits  = bits
        self._lanes = lanes
        column = data.ArrayLayout(unsigned(bits), rows)
        super().__init__({
            "en": In(1),
            "i":  In(data.ArrayLayout(column, lanes)),
            "o":  Out(data.ArrayLayout(data.ArrayLayout(unsigned(bits), cols), rows)),
        })

    @property
    def rows(self):
        """Pixels per column."""
        return self._rows

    @property
    def cols(self):
        """Columns held."""
        return self._cols

    @property
    def bits(self):
        """Bits per pixel."""
        return self._bits

    @property
    def lanes(self):
        """Columns shifted in per beat."""
        return self._lanes

    @property
    def latency(self):
        """Accepted beats from an input column to its appearance in the last column: 1."""
        return 1

    def elaborate(self, platform):
        m = Module()
        column = data.ArrayLayout(unsigned(self._bits), self._rows)
        held = [Signal(column, name=f"col{c}") for c in range(self._cols)]
        # The held columns followed by the new ones; the window keeps the last `cols`.
        seq = held + [self.i[p] for p in range(self._lanes)]
        with m.If(self.en):
            for c in range(self._cols):
                m.d.sync += held[c].eq(seq[c + self._lanes])
        for r in range(self._rows):
            for c in range(self._cols):
                m.d.comb += self.o[r][c].eq(held[c][r])
        return m
