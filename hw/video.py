"""AXI4-Stream video input: frame and line tracking, flush, error flags, run-time thresholds."""

from amaranth.hdl import Module, Signal, unsigned
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from orbacc.model.config import PIXEL_BITS, OrbConfig

__all__ = ["axis_signature", "VideoIn"]


def axis_signature(data_bits, user_bits=1):
    """AXI4-Stream signature (source side) with the AXI member names.

    Amaranth joins the port names with ``__`` (``s_axis__tdata``), which cocotbext-axi's
    ``AxiStreamBus.from_prefix(dut, "s_axis_")`` finds.
    """
    return wiring.Signature({
        "tdata":  Out(data_bits),
        "tuser":  Out(user_bits),
        "tlast":  Out(1),
        "tvalid": Out(1),
        "tready": In(1),
    })


class VideoIn(wiring.Component):
    """Accept a raster stream of pixels and drive the pixel pipeline.

    A frame starts with a beat whose ``tuser[0]`` is 1 and has ``height`` lines of ``width``
    pixels, each ending with ``tlast``. A beat carries ``P = config.pixels_per_clock`` pixels of
    one line, lane ``p`` in ``tdata`` bits ``8p .. 8p + 7``, lane 0 the leftmost (``width`` is a
    multiple of P), so a line is ``width / P`` beats; every rule below counts beats. After its last pixel the input stalls (``tready = 0``)
    for ``flush`` steps while the pipeline advances on its own (``en = 1``, positions that go
    on in raster order below the frame, from ``(0, height)``: virtual rows in which nothing
    is a keypoint, and the late starts' patches pass), then ``frame_done`` pulses for one
    cycle and the next frame may start.

    Malformed input (``orbacc.model.video`` states the same rules for the model):

    * a line whose ``tlast`` comes early (short line) or is missing at its last pixel (long
      line) sets error bit 0; its pixels so far are kept, the rest of the frame is padded with
      zeros (one per cycle, input stalled) and the rest of its beats, up to the next start of
      frame, are dropped;
    * a start of frame before the frame is complete (too few lines) sets bit 1; the frame is
      padded and the start-of-frame beat begins the next frame;
    * ``tlast`` on the start-of-frame beat ends a one-beat line: a short line (bit 0);
    * other beats outside a frame (before the first start of frame, extra lines after a
      complete frame) are dropped and set bit 2 of the next frame's footer: they are seen only
      after the footer of the frame before them has gone.
    * the last pixel of a frame without ``tlast`` sets bit 0 of that frame (nothing to pad).

    Parameters
    ----------
    config : OrbConfig
    flush : int
        Steps (beats of P positions) the pipeline needs after the last pixel.

    Members
    -------
    s_axis : In(axis_signature(8 * P))
        Video input.
    stall : In(1)
        Hold everything this cycle (the band buffer has no room).
    en : Out(1)
        The pipeline advances: a pixel was accepted, or a flush step.
    pixel : Out(8 * P)
        The accepted pixel(s).
    x, y : Out
        Position of the accepted beat: ``x`` the column of its lane 0, a multiple of P
        (``y >= height`` during the flush).
    sof : Out(1)
        The accepted beat starts a frame.
    frame_done : Out(1)
        One cycle after the flush of a frame.
    ending : Out(1)
        The flush is over and ``frame_done`` waits for ``stall`` to fall.
    ending_next : Out(1)
        What ``ending`` will be in the next cycle (the stall is computed a cycle ahead).
    errors : Out(16)
        Error flags of the current frame (``orbacc.model.records.ERRORS``), cleared by
        ``frame_done``'s next cycle.
    threshold_high, threshold_low : In(8)
        Run-time thresholds, sampled in the cycle the start-of-frame beat is accepted (also
        when that beat is an early start, held while the frame before it is padded).
    t_high, t_low : Out(8)
        The thresholds of the current frame (``t_low`` is ``t_high`` without cells).
    """

    def __init__(self, config, flush):
        if not isinstance(config, OrbConfig):
            raise TypeError(f"Configuration must be an OrbConfig, not {config!r}")
        self._config = config
        self._flush = flush
        # The flush goes on in raster order below the frame: rows height .. height + flush/beats.
        y_top = config.height + -(-flush // (config.width // config.pixels_per_clock))
        super().__init__({
            "s_axis":         In(axis_signature(PIXEL_BITS * config.pixels_per_clock)),
            "stall":          In(1),
            "threshold_high": In(8, init=config.threshold_high),
            "threshold_low":  In(8, init=config.threshold_low),
            "en":             Out(1),
            "pixel":          Out(PIXEL_BITS * config.pixels_per_clock),
            "x":              Out(config.x_bits),
            "y":              Out(unsigned(y_top.bit_length())),
            "sof":            Out(1),
            "frame_done":     Out(1),
            "ending":         Out(1),
            "ending_next":    Out(1),
            "errors":         Out(16),
            "t_high":         Out(8, init=config.threshold_high),
            "t_low":          Out(8, init=config.effective_low),
        })

    @property
    def config(self):
        return self._config

    @property
    def flush(self):
        return self._flush

    def elaborate(self, platform):
        m = Module()
        cfg = self._config
        w, h = cfg.width, cfg.height
        lanes = cfg.pixels_per_clock
        axis = self.s_axis

        x = Signal.like(self.x, name="next_x")
        y = Signal.like(self.y, name="next_y")
        count = Signal(range(self._flush + 1), name="flush_count")
        beat = Signal()
        # A start of frame that arrived before the current frame was complete: its pixel waits
        # here while the current frame is padded, then starts the next frame.
        held = Signal(name="held_sof")
        held_pixel = Signal.like(self.pixel, name="held_pixel")
        held_tlast = Signal(name="held_tlast")
        # The thresholds belong to the start-of-frame beat: they are sampled when it is
        # accepted, even when the frame before it is still being padded.
        held_t_high = Signal(8, name="held_t_high")
        held_t_low = Signal(8, name="held_t_low")
        # Set when a broken line ended the frame early: the rest of that frame's beats, up to
        # the next start of frame, are dropped without flagging the next frame.
        discard = Signal(name="discard")
        # The comparisons of the position with the frame's last column and row, and of the
        # flush count with its end, are registers set with the position itself: the state
        # register's next-state logic then starts from flip-flops, not from comparators.
        last_x = Signal(name="last_x")
        last_y = Signal(name="last_y")
        last_pixel = Signal(name="last_pixel")
        flush_last = Signal(name="flush_last")
        m.d.comb += [beat.eq(axis.tvalid & axis.tready), self.pixel.eq(axis.tdata),
                     last_pixel.eq(last_x & last_y)]

        # ``old`` given: the new value is ``old + 1`` (``old + P`` for x), so the flag compares
        # ``old`` instead.
        def set_x(value, old=None):
            m.d.sync += x.eq(value)
            m.d.sync += last_x.eq(int(value == w - lanes) if old is None else old == w - 2 * lanes)

        def set_y(value, old=None):
            m.d.sync += y.eq(value)
            m.d.sync += last_y.eq(int(value == h - 1) if old is None else old == h - 2)

        def start_frame(pixel, tlast, t_high, t_low):
            m.d.comb += [self.en.eq(1), self.sof.eq(1), self.x.eq(0), self.y.eq(0),
                         self.pixel.eq(pixel)]
            set_x(lanes)
            set_y(0)
            m.d.sync += [self.t_high.eq(t_high),
                         self.t_low.eq(t_low if cfg.cell_size else t_high)]
            # width / P >= 8, so tlast on the start-of-frame beat ends a one-beat line: a short
            # line, handled as any other (padded, the rest dropped up to the next start).
            with m.If(tlast):
                m.d.sync += [self.errors[0].eq(1), discard.eq(1)]
                m.next = "Pad"
            with m.Else():
                m.d.sync += discard.eq(0)
                m.next = "Frame"

        def advance():
            with m.If(last_x):
                set_x(0)
                set_y(y + 1, y)
            with m.Else():
                set_x(x + lanes, x)

        def end_frame():
            set_x(0)
            set_y(h)
            m.d.sync += [count.eq(0), flush_last.eq(int(self._flush == 1))]
            m.next = "Flush"

        with m.FSM(name="video"):
            with m.State("Wait"):
                with m.If(held):
                    with m.If(~self.stall):
                        start_frame(held_pixel, held_tlast, held_t_high, held_t_low)
                        m.d.sync += held.eq(0)
                with m.Else():
                    # Beats before a start of frame are dropped and flagged.
                    m.d.comb += axis.tready.eq(~self.stall)
                    with m.If(beat):
                        with m.If(axis.tuser[0]):
                            start_frame(axis.tdata, axis.tlast, self.threshold_high,
                                        self.threshold_low)
                        with m.Elif(~discard):
                            m.d.sync += self.errors[2].eq(1)
            with m.State("Frame"):
                m.d.comb += [axis.tready.eq(~self.stall), self.x.eq(x), self.y.eq(y)]
                with m.If(beat):
                    with m.If(axis.tuser[0]):
                        # Early start of frame (too few lines, or a short frame): keep it for
                        # the next frame and pad this one.
                        m.d.sync += [self.errors[1].eq(1), held.eq(1), held_pixel.eq(axis.tdata),
                                     held_tlast.eq(axis.tlast),
                                     held_t_high.eq(self.threshold_high),
                                     held_t_low.eq(self.threshold_low)]
                        m.next = "Pad"
                    with m.Else():
                        m.d.comb += self.en.eq(1)
                        with m.If(last_pixel):
                            m.d.sync += self.errors[0].eq(self.errors[0] | ~axis.tlast)
                            end_frame()
                        with m.Elif(axis.tlast != last_x):
                            # Short line (tlast early) or long line (no tlast at the end):
                            # the frame is padded and the rest of the stream up to the next
                            # start of frame is dropped (and flagged).
                            m.d.sync += [self.errors[0].eq(1), discard.eq(1)]
                            advance()
                            m.next = "Pad"
                        with m.Else():
                            advance()
            with m.State("Pad"):
                # Zero pixels complete a broken frame, so every stage drains exactly as after
                # a whole frame and the next frame starts from a clean pipeline.
                m.d.comb += [self.x.eq(x), self.y.eq(y), self.pixel.eq(0),
                             self.en.eq(~self.stall)]
                with m.If(~self.stall):
                    with m.If(last_pixel):
                        end_frame()
                    with m.Else():
                        advance()
            with m.State("Flush"):
                m.d.comb += [self.x.eq(x), self.y.eq(y), self.en.eq(~self.stall)]
                with m.If(~self.stall):
                    advance()
                    m.d.sync += [count.eq(count + 1), flush_last.eq(count == self._flush - 2)]
                    with m.If(flush_last):
                        m.d.comb += self.ending_next.eq(1)
                        m.next = "Done"
            with m.State("Done"):
                # Waits while the band buffer can take no frame-end event.
                m.d.comb += [self.ending.eq(1), self.ending_next.eq(self.stall)]
                with m.If(~self.stall):
                    m.d.comb += self.frame_done.eq(1)
                    set_x(0)
                    set_y(0)
                    m.d.sync += self.errors.eq(0)
                    m.next = "Wait"
        return m
