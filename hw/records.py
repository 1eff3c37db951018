"""Record output: the described keypoints and each frame's footer on ``m_axis`` (``model/records.py``).

The engines describe only survivors of the cell rule, in start order, which is the raster
order of the records; so each result becomes a beat of the output queue as it comes, and a
frame's footer follows its last record.

* **Reservations.** An engine's result can not wait, so every start (``s_valid``) and every
  frame end (``frame_done``) reserves a beat of the queue before it happens: ``used`` counts
  the reserved beats (starts whose records are still to come, footers still to write, beats
  in the queue), less the beats read, one cycle late. ``room`` says whether a start or a frame
  end may happen in the *next* cycle: ``used <= depth - 2``, since the one of this cycle is
  not yet counted. The top stalls the input on it; no input reaches it from ``m_axis.tready``
  in the same cycle.
* **Footer.** ``frame_done`` takes the frame's counts (candidates, overflow, errors, dropped);
  the footer is written once no started keypoint has its record to come, with the records
  and strong records counted as they were written.
"""

from amaranth.hdl import Cat, Const, Module, Mux, Signal
from amaranth.lib import wiring
from amaranth.lib.fifo import SyncFIFOBuffered
from amaranth.lib.wiring import In, Out

from orbacc.model import records
from orbacc.model.config import OrbConfig

from .video import axis_signature

__all__ = ["Records"]


class Records(wiring.Component):
    """Output queue of keypoint records and footers.

    Members
    -------
    s_valid : In(1)
        A keypoint starts its description (its record will come; one reserved beat).
    d_valid : In(1)
        A keypoint is dropped (no engine could take it), counted in the footer.
    w_valid, w_x, w_y, w_score, w_bin, w_strong, w_descriptor : In
        A described keypoint, in any cycle; records come in the order their keypoints started.
    frame_done : In(1)
        The frame is over (one reserved beat, for its footer).
    candidates, overflow, errors : In
        The frame's counts, read with ``frame_done``.
    room : Out(1)
        A start or a frame end may happen in the next cycle.
    room_next, room_next_event : Out(1)
        What ``room`` will be in the next cycle without and with a start or frame end in this
        one (the top computes its stall a cycle ahead and picks one).
    m_axis : Out(axis_signature(BEAT_BITS))
        Records, then the footer with ``tlast``.
    peak_output : Out
        Most beats in the output queue since reset.
    """

    def __init__(self, config):
        if not isinstance(config, OrbConfig):
            raise TypeError(f"Configuration must be an OrbConfig, not {config!r}")
        self._config = config
        c = config
        self._depth = c.output_queue_depth
        super().__init__({
            "s_valid":      In(1),
            "d_valid":      In(1),
            "w_valid":      In(1),
            "w_x":          In(c.x_bits),
            "w_y":          In(c.y_bits),
            "w_score":      In(c.score_bits),
            "w_bin":        In(c.bin_bits),
            "w_strong":     In(1),
            "w_descriptor": In(256),
            "frame_done":   In(1),
            "candidates":   In(32),
            "overflow":     In(32),
            "errors":       In(16),
            "room":         Out(1),
            "room_next":    Out(1),
            "room_next_event": Out(1),
            "m_axis":       Out(axis_signature(records.BEAT_BITS)),
            "peak_output":  Out(range(self._depth + 1)),
        })

    @property
    def config(self):
        return self._config

    def elaborate(self, platform):
        m = Module()
        c = self._config
        depth = self._depth
        m.submodules.out = out = SyncFIFOBuffered(width=records.BEAT_BITS + 1, depth=depth)

        # -- reservations ------------------------------------------------------------------------
        used = Signal(range(depth + 1), name="reserved")
        read = Signal(name="read")
        read_d = Signal(name="read_d")
        m.d.comb += read.eq(out.r_rdy & self.m_axis.tready)
        m.d.sync += [read_d.eq(read),
                     used.eq(used + (self.s_valid | self.frame_done) - read_d)]
        m.d.comb += [self.room.eq(used <= depth - 2),
                     self.room_next.eq(used <= depth - 2 + read_d),
                     self.room_next_event.eq(used + 1 <= depth - 2 + read_d)]

        # -- records -------------------------------------------------------------------------------
        outstanding = Signal(range(depth + 1), name="outstanding")
        m.d.sync += outstanding.eq(outstanding + self.s_valid - self.w_valid)
        kp_count = Signal(32, name="emitted")
        kp_strong = Signal(32, name="emitted_strong")
        dropped = Signal(32, name="dropped")
        with m.If(self.d_valid):
            m.d.sync += dropped.eq(dropped + 1)

        f = records.KEYPOINT_FIELDS
        beat = Signal(records.BEAT_BITS, name="keypoint_beat")
        m.d.comb += beat.eq(self.w_descriptor
                            | (self.w_x << f["x"][0]) | (self.w_y << f["y"][0])
                            | (self.w_score << f["score"][0])
                            | (self.w_bin << f["angle_bin"][0])
                            | (self.w_strong << f["strong"][0]))

        # -- footer ----------------------------------------------------------------------------------
        pending = Signal(name="footer_pending")
        f_candidates = Signal(32, name="footer_candidates")
        f_overflow = Signal(32, name="footer_overflow")
        f_errors = Signal(16, name="footer_errors")
        f_dropped = Signal(32, name="footer_dropped")
        with m.If(self.frame_done):
            m.d.sync += [pending.eq(1), f_candidates.eq(self.candidates),
                         f_overflow.eq(self.overflow), f_errors.eq(self.errors),
                         f_dropped.eq(dropped), dropped.eq(0)]
        footer = Signal(records.BEAT_BITS, name="footer_beat")
        g = records.FOOTER_FIELDS
        m.d.comb += footer.eq(kp_count | (kp_strong << g["strong"][0])
                              | ((kp_count - kp_strong)[:32] << g["weak"][0])
                              | (f_candidates << g["candidates"][0])
                              | (f_overflow << g["overflow"][0])
                              | (f_errors << g["errors"][0])
                              | (f_dropped << g["dropped"][0]))
        write_footer = Signal(name="write_footer")
        m.d.comb += write_footer.eq(pending & (outstanding == 0) & ~self.w_valid & ~self.frame_done)
        with m.If(self.w_valid):
            m.d.comb += [out.w_en.eq(1), out.w_data.eq(Cat(beat, Const(0, 1)))]
            m.d.sync += [kp_count.eq(kp_count + 1), kp_strong.eq(kp_strong + self.w_strong)]
        with m.Elif(write_footer):
            m.d.comb += [out.w_en.eq(1), out.w_data.eq(Cat(footer, Const(1, 1)))]
            m.d.sync += [kp_count.eq(0), kp_strong.eq(0), pending.eq(0)]

        with m.If(out.level > self.peak_output):
            m.d.sync += self.peak_output.eq(out.level)

        # The queue's read register has no reset value (a block RAM's output latch), so before
        # the first beat it is unknown; the port shows zeros while no beat is valid.
        m.d.comb += [
            self.m_axis.tdata.eq(Mux(out.r_rdy, out.r_data[:records.BEAT_BITS], 0)),
            self.m_axis.tlast.eq(out.r_rdy & out.r_data[records.BEAT_BITS]),
            self.m_axis.tuser.eq(0),
            self.m_axis.tvalid.eq(out.r_rdy),
            out.r_en.eq(self.m_axis.tready),
        ]
        return m
