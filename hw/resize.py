"""The pyramid's resizer: one level from the level before, as a pixel stream (the hardware of
``model/resize.py``).

The model's docstring is the specification: per axis, a tap ``i(d)`` and an 8-bit weight
``w1(d)`` per destination index (``w0 = 256 - w1``), the horizontal sum
``r = w0 * p[i] + w1 * p[i + 1]`` (16 bits), the vertical sum ``v = w0' * r[j] + w1' * r[j + 1]``
(24 bits) and one rounding, ``(v + 2**15) >> 16``. The hardware computes each sum as
``256 * a + w1 * (b - a)``: the product of a signed difference and the 8-bit weight is a sum of
eight shifted copies of the difference, one per weight bit, so no multiplier is needed and half
the partial products of ``w0 * a + w1 * b`` are saved.

Both passes run as the frame arrives. A destination column ``d`` is complete when source
column ``i(d) + 1`` arrives, and a destination row when source row ``j(e) + 1`` does. These
*trigger* positions strictly increase along an axis (the scale is at least 1), so each source
position completes at most one destination column and one destination row. The one trigger
that lies past the source is that of a last tap on the last source pixel (``i(D-1) = S - 1``,
whose ``w1`` is 0, e.g. in a copy): it is given a *virtual* position after the line (or a
virtual row after the frame) in which the input is not read and the weight 0 makes the missing
pixel irrelevant, so the clamp ``min(i + 1, S - 1)`` needs no logic of its own.
"""

from amaranth.hdl import Cat, Module, Mux, Signal, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.fifo import SyncFIFOBuffered
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from orbacc.model import resize as model
from orbacc.model.config import PIXEL_BITS, OrbConfig

__all__ = ["axis_plan", "Resize"]

#: The tap table of one axis (``orbacc.model.resize.axis_plan``: the cycle model walks it too).
axis_plan = model.axis_plan

#: Bits of a weight: ``w1`` is in 0..255, ``w0 = 2**WEIGHT_BITS - w1``.
WEIGHT_BITS = model.WEIGHT_BITS
#: Bits of a horizontal sum (at most ``255 * 256``).
ROW_BITS = PIXEL_BITS + WEIGHT_BITS
#: Bits of a vertical sum (at most ``255 * 2**16``).
SUM_BITS = PIXEL_BITS + 2 * WEIGHT_BITS
#: The rounding constant of the vertical sum, half of the output's unit.
ROUND = 1 << (2 * WEIGHT_BITS - 1)


def _entry(plan):
    """The layout of one tap table entry."""
    step_bits = max(e["step"] for e in plan).bit_length()
    return data.StructLayout({"step": unsigned(step_bits), "w1": unsigned(WEIGHT_BITS),
                              "virtual": unsigned(1), "last": unsigned(1)})


def _weighted(m, name, carried, diff, w1, bound):
    """Add ``w1 * diff`` in three register stages; return it and, per stage, ``carried`` as
    registered alongside it.

    Stage 1: the eight partial products ``diff << k`` (for the set bits ``k`` of ``w1``) in four
    pairs; stage 2: two sums; stage 3: the product. ``bound`` is the largest ``|diff|``. Each
    stage is one carry chain: the AND of a weight bit and a difference bit fits in the LUT
    before the chain's adder.
    """
    terms = [(Mux(w1[k], diff, 0) << k, bound << k) for k in range(WEIGHT_BITS)]
    levels = []
    for level in range(3):
        nxt = []
        for j in range(0, len(terms), 2):
            (x, xb), (y, yb) = terms[j:j + 2]
            s = Signal(range(-(xb + yb), xb + yb + 1), name=f"{name}_l{level}_{j // 2}")
            m.d.sync += s.eq(x + y)
            nxt.append((s, xb + yb))
        terms = nxt
        regs = [Signal.like(c, name=f"{name}_l{level}_c{n}") for n, c in enumerate(carried)]
        m.d.sync += [r.eq(c) for r, c in zip(regs, carried)]
        carried = regs
        levels.append(regs)
    (prod, _), = terms
    return prod, levels


class Resize(wiring.Component):
    """Resize pyramid level ``level - 1`` to level ``level``, pixel stream in, pixel stream out.

    The input is level ``level - 1`` in raster order, one pixel per beat, frames back to back
    (``config.level_sizes[level - 1]``, counted: there are no frame or line markers, and a frame
    must have exactly that many pixels). The output is level ``level`` in raster order,
    ``config.level_sizes[level]``, equal to :func:`orbacc.model.resize.resize` of each frame.

    Flow control. ``i.ready`` depends only on registers: it is low in the cycles of a virtual
    position (one after each line when the last destination column's tap is the last source
    column, a whole line's positions after each frame when the last destination row's tap is
    the last source row; see the module docstring), in the two cycles after reset (the column
    table's queue fills) and while the output queue has no room.
    Every pipeline register advances on every cycle, with a tag marking the cycles that carry
    an output; the queue at the end (``queue_depth`` entries) takes every output of the
    pipeline, as the input is only accepted while the outputs in flight and queued are fewer
    than its depth. So ``o.ready`` low fills the queue and then stalls the input, without a
    combinational path from ``o.ready`` to ``i.ready``; with ``o.ready`` high the queue never
    fills and the input runs at one pixel per cycle apart from the virtual positions.

    Pipeline (one carry chain per stage): the front (tap counters, the previous pixel); the
    difference ``b - a`` of the two pixels; three adder levels of ``w1 * (b - a)``; ``r`` (with
    ``r_prev``, the line memory's word of column ``d``, read two stages earlier and registered
    twice, so that no logic follows the block RAM); the difference ``r - r_prev`` and the base
    ``r_prev + 128`` (the rounding constant, ``2**15 = 128 * 256``); three adder levels; ``v``,
    whose bits 16..23 are the output pixel; then the queue. Latency (:attr:`latency`, 13
    cycles): from the cycle in which the beat that completes an output pixel is accepted (or
    its virtual position passes) to the first cycle in which ``o.valid`` shows it, through an
    empty queue.

    Storage. The line memory holds the horizontal sums of the last source line, one 16-bit word
    per destination column (block RAM). The tap tables are ROMs (``Memory`` with ``init``), one
    entry per destination column and per destination row: the step to the next trigger, ``w1``
    and two flags. Tables rather than counters: the taps follow IEEE double arithmetic, whose
    rounding of ``scale`` decides the exact ties of ``w1`` (``256 | D``), so a run-time
    accumulator of the exact ratio would differ, and the tables are small (one block RAM each
    at 640 x 480). The column table is read two entries ahead, so that triggers on consecutive
    cycles find their entry in a register; the row table one entry ahead (a line lies between
    two row triggers).

    Parameters
    ----------
    config : OrbConfig
        Gives ``level_sizes`` (``levels`` and ``scale_factor``) and ``pixels_per_clock`` (1).
    level : int
        The level produced, ``1 .. config.levels - 1``.

    Raises
    ------
    TypeError
        If ``config`` is not an :class:`OrbConfig`.
    ValueError
        If ``level`` is out of range, ``pixels_per_clock`` is not 1, or the level sizes are
        not a downscale the hardware walks (:func:`axis_plan`; no valid configuration's
        levels are).

    Members
    -------
    i : In(stream.Signature(unsigned(8)))
        Pixels of level ``level - 1``, raster order.
    o : Out(stream.Signature(unsigned(8)))
        Pixels of level ``level``, raster order.
    """

    #: Register stages from an accepted beat to the queue's input: the front; the difference,
    #: three adder levels and ``r``; the same five for the vertical pass, to ``v``.
    PIPELINE = 1 + 2 * 5
    #: Cycles through :class:`~amaranth.lib.fifo.SyncFIFOBuffered` from its write to ``r_rdy``.
    QUEUE = 2

    def __init__(self, config, level):
        if not isinstance(config, OrbConfig):
            raise TypeError(f"Configuration must be an OrbConfig, not {config!r}")
        if config.levels < 2:
            raise ValueError(f"levels must be at least 2 for a resized level, not "
                             f"{config.levels}")
        if isinstance(level, bool) or not isinstance(level, int) \
                or not 1 <= level < config.levels:
            raise ValueError(f"level must be an integer in 1..{config.levels - 1}, not {level!r}")
        if config.pixels_per_clock != 1:
            raise ValueError(f"pixels_per_clock must be 1, not {config.pixels_per_clock} "
                             f"(the resizer takes one pixel per beat)")
        self._config = config
        self._level = level
        self._src = config.level_sizes[level - 1]
        self._dst = config.level_sizes[level]
        (sw, sh), (dw, dh) = self._src, self._dst
        self._col_first, self._columns = axis_plan(sw, dw, "width")
        self._row_first, self._rows = axis_plan(sh, dh, "height")
        # Outputs in flight when the output runs freely: one per cycle of the latency.
        self._queue_depth = 1 << (self.PIPELINE + self.QUEUE + 1).bit_length()
        super().__init__({
            "i": In(stream.Signature(unsigned(PIXEL_BITS))),
            "o": Out(stream.Signature(unsigned(PIXEL_BITS))),
        })

    @property
    def config(self):
        """The configuration the resizer was built for."""
        return self._config

    @property
    def level(self):
        """The level produced."""
        return self._level

    @property
    def src_size(self):
        """``(width, height)`` of the input level."""
        return self._src

    @property
    def dst_size(self):
        """``(width, height)`` of the output level."""
        return self._dst

    @property
    def column_plan(self):
        """The column tap table (:func:`axis_plan` of the widths)."""
        return self._columns

    @property
    def row_plan(self):
        """The row tap table (:func:`axis_plan` of the heights)."""
        return self._rows

    @property
    def queue_depth(self):
        """Entries of the output queue: a power of two above the latency, so that a freely
        running output never stalls the input."""
        return self._queue_depth

    @property
    def latency(self):
        """Cycles from accepting the beat that completes an output pixel to ``o.valid`` showing
        it, through an empty queue: 13."""
        return self.PIPELINE + self.QUEUE

    def elaborate(self, platform):
        m = Module()
        cols, rows = self._columns, self._rows
        dw, dh = len(cols), len(rows)
        col_entry, row_entry = _entry(cols), _entry(rows)

        m.submodules.col_taps = col_rom = Memory(shape=col_entry, depth=dw, init=cols)
        m.submodules.row_taps = row_rom = Memory(shape=row_entry, depth=dh, init=rows)
        m.submodules.line = line = Memory(shape=unsigned(ROW_BITS), depth=dw, init=[])
        col_rd = col_rom.read_port()
        row_rd = row_rom.read_port()
        line_rd = line.read_port()
        line_wr = line.write_port()
        m.submodules.queue = queue = SyncFIFOBuffered(width=PIXEL_BITS, depth=self._queue_depth)

        # -- front: positions, triggers, flow control --------------------------------------------
        # The column entries of the current trigger and the next one, then the table's output
        # register and its read latch: a queue of four entries that moves on every trigger
        # (filled in the two cycles after reset), so that triggers on consecutive cycles find
        # their entries in registers and the block RAM's output goes to a register alone (its
        # own output register, which the ECP5 flow absorbs: reset-less and zero at power-up).
        cur = Signal(col_entry, init=cols[0])
        nxt = Signal(col_entry, init=cols[1 % dw])
        col_q = Signal(col_entry, reset_less=True)
        col_ptr = Signal(range(dw), init=2 % dw)
        # Positions left before the next trigger (a trigger when 0).
        k = Signal(range(max(max(e["step"] for e in cols), self._col_first) + 1),
                   init=self._col_first)
        rcur = Signal(row_entry, init=rows[0])
        row_ptr = Signal(range(dh), init=1 % dh)
        kr = Signal(range(max(max(e["step"] for e in rows), self._row_first) + 1),
                    init=self._row_first)
        d = Signal(range(dw))
        prev = Signal(PIXEL_BITS)
        warm = Signal(2)                # cycles since reset, counted to 2 in ones
        primed = warm[1]                # the column queue is full
        occupancy = Signal(range(self._queue_depth + 1))
        room = Signal()

        col_trigger = Signal()
        row_trigger = Signal()
        virtual = Signal()
        step = Signal()
        trigger = Signal()
        produce = Signal()
        consume = Signal()
        m.d.comb += [
            col_trigger.eq(~k.any()),
            row_trigger.eq(~kr.any()),
            virtual.eq((col_trigger & cur.virtual) | (row_trigger & rcur.virtual)),
            step.eq(primed & room & (virtual | self.i.valid)),
            self.i.ready.eq(primed & room & ~virtual),
            trigger.eq(step & col_trigger),
            produce.eq(trigger & row_trigger),
            consume.eq(self.o.valid & self.o.ready),
        ]
        m.d.sync += warm.eq(Cat(1, warm[0]))
        # One output more per cycle at most: room for the next cycle is known from this
        # cycle's count alone, which keeps the handshake out of the comparison's path.
        m.d.sync += [occupancy.eq(occupancy + produce - consume),
                     room.eq(occupancy < self._queue_depth - 1)]

        m.d.comb += [col_rd.addr.eq(col_ptr), col_rd.en.eq(trigger | ~primed),
                     row_rd.addr.eq(row_ptr)]
        with m.If(trigger | ~primed):
            m.d.sync += [col_ptr.eq(Mux(col_ptr == dw - 1, 0, col_ptr + 1)),
                         col_q.eq(col_rd.data)]
        with m.If(self.i.valid & self.i.ready):
            m.d.sync += prev.eq(self.i.payload)
        with m.If(step):
            with m.If(col_trigger):
                m.d.sync += [cur.eq(nxt), nxt.eq(col_q), k.eq(nxt.step - 1),
                             d.eq(Mux(d == dw - 1, 0, d + 1))]
            with m.Else():
                m.d.sync += k.eq(k - 1)
        # The row table's output is registered once more before use: a block RAM's
        # clock-to-out and the countdown's subtraction do not fit one cycle, and row triggers
        # are a line apart.
        rnext = Signal(row_entry, reset_less=True)
        m.d.sync += rnext.eq(row_rd.data)
        with m.If(trigger & cur.last):          # the end of a source line
            with m.If(row_trigger):
                m.d.sync += [rcur.eq(rnext), kr.eq(rnext.step - 1),
                             row_ptr.eq(Mux(row_ptr == dh - 1, 0, row_ptr + 1))]
            with m.Else():
                m.d.sync += kr.eq(kr - 1)

        # -- horizontal pass: r = 256 * a + w1 * (b - a) -----------------------------------------
        pixel_max = (1 << PIXEL_BITS) - 1
        h_a = Signal(PIXEL_BITS)
        h_b = Signal(PIXEL_BITS)
        h_w1 = Signal(WEIGHT_BITS)
        h_tags = Signal(data.StructLayout({"valid": 1, "out": 1, "w1": WEIGHT_BITS,
                                           "addr": range(dw)}))
        m.d.sync += [h_a.eq(prev), h_b.eq(self.i.payload), h_w1.eq(cur.w1),
                     h_tags.valid.eq(trigger), h_tags.out.eq(produce),
                     h_tags.w1.eq(rcur.w1), h_tags.addr.eq(d)]
        h_diff = Signal(signed(PIXEL_BITS + 1))
        h_base = Signal(PIXEL_BITS)
        h_w1d = Signal(WEIGHT_BITS)
        h_tags1 = Signal.like(h_tags)
        m.d.sync += [h_diff.eq(h_b - h_a), h_base.eq(h_a), h_w1d.eq(h_w1), h_tags1.eq(h_tags)]
        h_prod, levels = _weighted(m, "h", [h_base, h_tags1], h_diff, h_w1d, pixel_max)
        h_base3, h_tags3 = levels[-1]
        # The line memory is read two levels before the product and its data registered
        # twice, in the block RAM's output register and next to ``r``, so that no logic
        # follows the block RAM. A column is read three triggers before the write of the one
        # three columns back, a different column as ``dw >= 4``.
        m.d.comb += [line_rd.addr.eq(levels[0][1].addr), line_rd.en.eq(levels[0][1].valid)]
        line_q = Signal(ROW_BITS, reset_less=True)
        r = Signal(ROW_BITS)
        r_tags = Signal.like(h_tags)
        r_prev = Signal(ROW_BITS, reset_less=True)
        m.d.sync += [line_q.eq(line_rd.data), r.eq((h_base3 << WEIGHT_BITS) + h_prod),
                     r_tags.eq(h_tags3), r_prev.eq(line_q)]

        # -- vertical pass: v = 256 * r_prev + w1' * (r - r_prev) + 2**15 -------------------------
        m.d.comb += [line_wr.addr.eq(r_tags.addr), line_wr.data.eq(r),
                     line_wr.en.eq(r_tags.valid)]
        v_diff = Signal(signed(ROW_BITS + 1))
        v_base = Signal(ROW_BITS + 1)
        v_w1 = Signal(WEIGHT_BITS)
        v_out = Signal()
        m.d.sync += [v_diff.eq(r - r_prev), v_base.eq(r_prev + (ROUND >> WEIGHT_BITS)),
                     v_w1.eq(r_tags.w1), v_out.eq(r_tags.out)]
        v_prod, levels = _weighted(m, "v", [v_base, v_out], v_diff, v_w1,
                                   pixel_max << WEIGHT_BITS)
        v_base3, v_out3 = levels[-1]
        v = Signal(SUM_BITS)
        v_valid = Signal()
        m.d.sync += [v.eq((v_base3 << WEIGHT_BITS) + v_prod), v_valid.eq(v_out3)]

        m.d.comb += [
            queue.w_en.eq(v_valid),
            queue.w_data.eq(v[2 * WEIGHT_BITS:]),
            self.o.valid.eq(queue.r_rdy),
            self.o.payload.eq(queue.r_data),
            queue.r_en.eq(self.o.ready),
        ]
        return m
