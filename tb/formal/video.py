"""Formal properties of ``hw/video.py`` (``VideoIn``): the AXI4-Stream sink and frame tracking.

:class:`VideoProof` wraps one ``VideoIn`` for :data:`CONFIG` with ``flush`` the top's flush
(``orbacc.hw.top.timing``). **Every input is free at every cycle**: ``s_axis`` (any ``tvalid``,
``tdata``, ``tuser``, ``tlast``: any malformed stream), ``stall`` (any band-buffer stall), the
thresholds and the reset. No assumption is made, so the properties hold inside ``OrbTop``
whatever the stream and the rest of the core do.

A frame of ``CONFIG`` is 4096 beats, far beyond any BMC depth, so the proof is by k-induction
(``mode prove``): it holds at every depth. The wrapper keeps a model of the documented frame
structure computed from the ports only (``spec_*`` registers): positions in raster order from
the start of frame, ``width * height`` of them (pixels or padding), then exactly ``flush`` flush
steps whose positions go on in raster order below the frame, from ``(0, height)`` (``x`` wraps
after ``width - 1``, ``y`` counts the rows below), then ``frame_done``. Invariants that tie
that model to the FSM's registers make the properties inductive; they are asserted (proved)
like the rest. The top's flush of :data:`CONFIG` (23 steps) stays on row ``height``; a proof
with a longer flush (``flush=2 * width + 5``) covers the rows below it.

With P pixels per clock (:func:`lanes_config`) a beat is P positions of a line: ``x`` is the
column of lane 0 and steps by P (it wraps after ``width - P``), a frame is ``width * height / P``
beats and a flush step is a beat; the same properties are proved for P = 2, 4 and 8.
"""

from amaranth.hdl import Elaboratable, Module, Signal

from orbacc.hw.top import timing
from orbacc.hw.video import VideoIn
from orbacc.model import OrbConfig

from .flow import Properties, elaborate

__all__ = ["CONFIG", "VideoProof", "lanes_config"]

CONFIG = OrbConfig(width=64, height=64, border=21, cell_size=16, angle_bins=4, band_capacity=3)


def lanes_config(lanes):
    """:data:`CONFIG` with ``lanes`` pixels per clock."""
    return CONFIG.replace(pixels_per_clock=lanes)


class VideoProof(Elaboratable):
    """``VideoIn`` with free inputs: sink rules, stall contract, no beat lost unflagged."""

    def __init__(self, config=CONFIG, flush=None, false_property=False):
        self.config = config
        self.flush = timing(config)["flush"] if flush is None else flush
        self.dut = VideoIn(config, flush=self.flush)
        self.false_property = false_property
        self.names = {}

    @property
    def ports(self):
        return [v for _p, _m, v in self.dut.signature.flatten(self.dut)]

    def elaborate(self, platform):
        m = Module()
        c = self.config
        w, h, flush = c.width, c.height, self.flush
        lanes = c.pixels_per_clock                           # a beat is P positions of a line
        dut = self.dut
        axis = dut.s_axis
        inner, probe = elaborate(dut)
        m.submodules.video = inner
        p = Properties(m)

        state = {s: probe.in_state("video", s) for s in ("Wait", "Frame", "Pad", "Flush", "Done")}
        nx, ny = probe["next_x"], probe["next_y"]
        count = probe["flush_count"]
        held, held_pixel = probe["held_sof"], probe["held_pixel"]
        discard = probe["discard"]
        beat = axis.tvalid & axis.tready

        # Registered copies of the last cycle (reset with the design).
        prev = {}
        for name, value in [("beat", beat), ("en", dut.en), ("tdata", axis.tdata),
                            ("errors", dut.errors), ("frame_done", dut.frame_done),
                            ("sof", dut.sof), ("threshold_high", dut.threshold_high),
                            ("threshold_low", dut.threshold_low), ("t_high", dut.t_high),
                            ("t_low", dut.t_low), ("held", held), ("held_pixel", held_pixel),
                            ("ending_next", dut.ending_next)]:
            prev[name] = Signal.like(value, name=f"prev_{name}")
            m.d.sync += prev[name].eq(value)
        dropped = prev["beat"] & ~prev["en"]                 # a beat last cycle that was no pixel

        # -- sink rules and the stall contract towards Cells ------------------------------------
        p.asserts(~dut.stall | (~axis.tready & ~dut.en & ~dut.frame_done),
                  "stall: no tready, no en, no frame_done")
        p.asserts(~dut.frame_done | (~dut.en & ~axis.tready), "frame_done: no en, no beat")
        p.asserts(dut.ending == state["Done"], "ending: the flush is over, frame_done waits")
        p.asserts(dut.ending == prev["ending_next"], "ending_next: the next cycle's ending")

        # -- every en is a beat's pixel, a padding zero, a flush step or the held start ---------
        p.asserts(~(dut.en & beat) | (dut.pixel == axis.tdata),
                  "en with a beat: the pixel is the beat's")
        p.asserts(~dut.en | beat
                  | (state["Pad"] & (dut.pixel == 0) & (dut.y < h))
                  | (state["Flush"] & (dut.y >= h))
                  | (state["Wait"] & held & dut.sof & (dut.pixel == held_pixel)),
                  "en without a beat: padding (zero), flush (y >= height) or the held start")

        # -- every accepted beat is a pixel, held for the next frame, or dropped and flagged -------
        footer_bit0 = Signal(name="spec_footer_bit0")  # bit 0 of the last footer
        with m.If(dut.frame_done):
            m.d.sync += footer_bit0.eq(dut.errors[0])
        p.asserts(~dropped
                  | (held & (held_pixel == prev["tdata"]) & dut.errors[1])
                  | dut.errors[2]
                  | (discard & ((state["Wait"] & footer_bit0) | dut.errors[0])),
                  "a beat that is no pixel: held (bit 1), or dropped with bit 2, or dropped "
                  "after a broken line (bit 0 of its frame)")
        p.asserts(~(held & prev["held"]) | (held_pixel == prev["held_pixel"]),
                  "the held start-of-frame pixel is kept")
        errors_cleared = prev["errors"] & ~dut.errors
        p.asserts((errors_cleared == 0) | prev["frame_done"],
                  "error bits stay set until frame_done (they reach the footer)")

        # -- thresholds are sampled when the start-of-frame beat is accepted ---------------------
        # Also an early start, which waits (held) while the frame before it is padded: its
        # thresholds are the ports' values of the cycle it was accepted in, as is its tlast.
        sof_beat = beat & axis.tuser[0]
        sof_t_high = Signal(8, name="spec_sof_threshold_high")
        sof_t_low = Signal(8, name="spec_sof_threshold_low")
        sof_tlast = Signal(name="spec_sof_tlast")
        with m.If(sof_beat):
            m.d.sync += [sof_t_high.eq(dut.threshold_high),
                         sof_t_low.eq(dut.threshold_low if c.cell_size else dut.threshold_high),
                         sof_tlast.eq(axis.tlast)]
        p.asserts(~prev["sof"] | ((dut.t_high == sof_t_high) & (dut.t_low == sof_t_low)),
                  "thresholds: those of the cycle the start-of-frame beat was accepted in")
        p.asserts(prev["sof"] | ((dut.t_high == prev["t_high"]) & (dut.t_low == prev["t_low"])),
                  "thresholds: stable within a frame")

        # -- frame structure, from the ports ---------------------------------------------------
        in_frame = Signal(name="spec_in_frame")
        complete = Signal(name="spec_complete")
        sx = Signal.like(dut.x, name="spec_x")
        sy = Signal.like(dut.y, name="spec_y")
        n_flush = Signal(range(flush + 2), name="spec_flush")

        def step(x_now, y_now, frame=True):
            # In raster order; the frame's last position is followed by the flush's first,
            # (0, height), and the flush goes on in raster order below the frame.
            if frame:
                at_end = (x_now == w - lanes) & (y_now == h - 1)
                with m.If(at_end):
                    m.d.sync += [complete.eq(1), n_flush.eq(0)]
            with m.If(x_now == w - lanes):
                m.d.sync += [sx.eq(0), sy.eq(y_now + 1)]
            with m.Else():
                m.d.sync += [sx.eq(x_now + lanes), sy.eq(y_now)]

        p.asserts(~dut.sof | (dut.en & ~in_frame & (dut.x == 0) & (dut.y == 0)),
                  "frame: a start of frame is the first position (0, 0), outside a frame")
        p.asserts(~dut.en | dut.sof | in_frame, "frame: no en outside a frame")
        p.asserts(~(dut.en & ~dut.sof & in_frame & ~complete) | ((dut.x == sx) & (dut.y == sy)),
                  "frame: positions in raster order")
        p.asserts(~(dut.en & complete) | (state["Flush"] & (dut.x == sx) & (dut.y == sy) & ~beat),
                  "frame: after width x height positions only flush steps, in raster order "
                  "below the frame from (0, height)")
        p.asserts(~dut.frame_done | (in_frame & complete & (n_flush == flush)),
                  "frame: frame_done after width x height positions and flush steps")
        with m.If(dut.en):
            with m.If(dut.sof):
                m.d.sync += [in_frame.eq(1), complete.eq(0)]
                step(0, 0)
            with m.Elif(complete):
                m.d.sync += n_flush.eq(n_flush + 1)
                step(sx, sy, frame=False)
            with m.Else():
                step(sx, sy)
        with m.If(dut.frame_done):
            m.d.sync += [in_frame.eq(0), complete.eq(0)]

        # -- tlast on the start-of-frame beat ends a one-beat line (width / P >= 8) -------------
        p.asserts(~(prev["sof"] & sof_tlast) | (state["Pad"] & discard & dut.errors[0]),
                  "a start of frame with tlast: a short line (bit 0), padded, the rest dropped")
        p.asserts(~(prev["sof"] & ~sof_tlast) | state["Frame"],
                  "a start of frame without tlast: its line goes on")

        # -- invariants tying the model to the FSM (make the above inductive) ----------------------
        p.asserts(~(state["Frame"] | state["Pad"]) | (in_frame & ~complete & (nx == sx) & (ny == sy)
                                                     & (sx < w) & (sy < h)
                                                     & (sx % lanes == 0 if lanes > 1 else 1)),
                  "invariant: Frame/Pad at the model's position")
        p.asserts(~state["Frame"] | (~discard & ~held), "invariant: Frame without discard, held")
        p.asserts(~state["Flush"] | (in_frame & complete & (nx == sx) & (ny == sy)
                                     & (n_flush == count) & (count < flush)
                                     & (sy * w + sx == h * w + count * lanes)
                                     & (sx % lanes == 0 if lanes > 1 else 1)),
                  "invariant: Flush counts the model's flush steps, at the model's position")
        p.asserts(~state["Done"] | (in_frame & complete & (n_flush == flush)),
                  "invariant: Done after the flush")
        p.asserts(~state["Wait"] | (~in_frame & ~complete), "invariant: Wait outside a frame")
        p.asserts((probe["last_x"] == (nx == w - lanes)) & (probe["last_y"] == (ny == h - 1)),
                  "invariant: the last-column and last-row flags follow the position")
        p.asserts(~state["Flush"] | (probe["flush_last"] == (count == flush - 1)),
                  "invariant: the flush's end flag follows its count")
        p.asserts(~held | ~discard, "invariant: no discard while a start of frame is held")
        p.asserts(~held | ((probe["held_t_high"] == sof_t_high)
                           & ((probe["held_t_low"] == sof_t_low) if c.cell_size else 1)
                           & (probe["held_tlast"] == sof_tlast)),
                  "invariant: the held start keeps its beat's thresholds and tlast")
        p.asserts(~held | dut.errors[1] | state["Wait"], "invariant: held implies bit 1")
        p.asserts(~discard | state["Wait"] | dut.errors[0], "invariant: discard implies bit 0")
        p.asserts(~(discard & state["Wait"]) | footer_bit0,
                  "invariant: discard in Wait after a footer with bit 0")

        p.covers(dropped & dut.errors[2], "a beat dropped before a start of frame")
        p.covers(state["Pad"] & held, "an early start of frame held, frame padded")
        p.covers(state["Pad"] & discard, "a broken line, frame padded")
        p.covers(prev["sof"] & sof_tlast, "a start of frame with tlast")
        p.covers(held & sof_tlast & state["Pad"], "an early start of frame with tlast, held")
        p.covers(held & (dut.threshold_high != sof_t_high),
                 "the thresholds change while an early start of frame is held")
        if self.false_property:
            # Deliberately false: beats before a start of frame are dropped (and flagged).
            p.asserts(~(beat & ~dut.en), "FALSE: every accepted beat is a pixel")
        self.names = p.names
        return m
