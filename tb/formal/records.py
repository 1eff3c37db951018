"""Formal properties of ``hw/records.py`` (``Records``): output stream, reservations, footer.

Wrappers around one ``Records`` for :data:`CONFIG` (one engine, so that the output queue has
``output_queue_depth = 6`` beats and its reservations run out within a few cycles):

* :class:`RecordsAxis` -- **no assumption at all**: every input (starts, drops, records,
  ``frame_done``, the frame's counts, ``m_axis.tready``) and the reset are free at every
  cycle. Properties: the AXI4-Stream source rules of ``m_axis`` (``tvalid`` is not withdrawn
  and ``tdata``/``tlast`` stay put while ``tready`` is low; ``tuser`` is 0). Because the
  inputs are free, they hold in ``OrbTop`` (whose ``m_axis`` is this port) whatever the rest
  of the core does. (With free inputs a record may come into a full queue: that it never
  does is :class:`RecordsReserve`'s, under the top's contract.)
* :class:`RecordsReserve` -- under the contract of the top (below): the output queue is never
  written when full and no more beats are reserved than it has; every record is written as
  it comes, as a keypoint beat of its fields; every frame end gets one footer, written in the
  first cycle in which the frame's last record is in, so that it follows exactly the records
  of the keypoints started in its frame and comes before any record of the next frame; it
  carries the frame's ``candidates``, ``overflow`` and ``errors`` (as they were at
  ``frame_done``), the keypoints dropped in the frame, and the records and strong records
  written since the footer before (the weak ones the difference); ``room_next`` and
  ``room_next_event`` are the next cycle's ``room`` without and with a start or frame end
  in this one (the top's stall, a register, is computed from them a cycle ahead).

Contract assumed by :class:`RecordsReserve` (what ``OrbTop`` provides):

* a start (``s_valid``) or a frame end (``frame_done``) in a cycle only if ``room`` was 1 in
  the cycle before (the top stalls the input on ``~room``: ``VideoIn``'s decision of cycle n
  is the pipeline's cycle n + 1); no start or drop (``d_valid``) with ``frame_done``
  (``frame_done`` comes without ``en``, starts and drops only with it);
* a record (``w_valid``) only while a started keypoint has no record yet (records come in
  start order, from the engines' ``described`` queue);
* no start while the frame before still has records to come, and no frame end while a footer
  is still due (the footer of the frame before has not been written). In ``OrbTop`` a frame
  is ``width * height`` beats and more, a start comes at least 21 rows into its frame, and
  a record comes ``ENGINE_RESULT`` (266) cycles after its start: the records of a frame are
  in long before the next frame's first start or end.

Internal signals are read by name through :class:`flow.Probe` (no change to the design).
"""

from amaranth.hdl import Elaboratable, Module, Mux, Signal

from orbacc.hw.records import Records
from orbacc.model import records

from .cells import CONFIG, fifo_invariants
from .flow import Properties, elaborate

__all__ = ["CONFIG", "RecordsAxis", "RecordsReserve"]


def _ports(component):
    return [value for _path, _member, value in component.signature.flatten(component)]


def _field(word, fields, name):
    lo, width = fields[name]
    return word[lo:lo + width]


class _RecordsProof(Elaboratable):
    def __init__(self, config=CONFIG, false_property=False):
        self.config = config
        self.dut = Records(config)
        self.false_property = false_property
        self.names = {}

    @property
    def ports(self):
        return _ports(self.dut)

    def _axis_properties(self, m, p):
        """AXI4-Stream source rules on ``m_axis``; returns whether a beat was shown and not
        taken in the last cycle."""
        axis = self.dut.m_axis
        # Registered copies of the last cycle (reset with the design: no obligation after reset).
        prev_valid = Signal(name="prev_tvalid")
        prev_ready = Signal(name="prev_tready")
        prev_data = Signal.like(axis.tdata, name="prev_tdata")
        prev_last = Signal(name="prev_tlast")
        m.d.sync += [prev_valid.eq(axis.tvalid), prev_ready.eq(axis.tready),
                     prev_data.eq(axis.tdata), prev_last.eq(axis.tlast)]
        stalled = prev_valid & ~prev_ready
        p.asserts(~stalled | axis.tvalid, "m_axis: tvalid held while tready is low")
        p.asserts(~stalled | (axis.tdata == prev_data), "m_axis: tdata stable while stalled")
        p.asserts(~stalled | (axis.tlast == prev_last), "m_axis: tlast stable while stalled")
        p.asserts(axis.tuser == 0, "m_axis: tuser is 0")
        return stalled


class RecordsAxis(_RecordsProof):
    """``m_axis`` of ``Records`` with every input free (any backpressure, any upstream)."""

    def elaborate(self, platform):
        m = Module()
        inner, probe = elaborate(self.dut)
        m.submodules.records = inner
        p = Properties(m)
        axis = self.dut.m_axis
        stalled = self._axis_properties(m, p)
        out = probe.submodule("out")
        p.asserts(self.dut.peak_output <= out.depth, "peak_output at most the queue's depth")
        fifo_invariants(p, probe, "out")
        p.covers(stalled & axis.tvalid, "m_axis stalled with a beat")
        p.covers(axis.tvalid & axis.tready & axis.tlast, "footer beat sent")
        self.names = p.names
        return m


class RecordsReserve(_RecordsProof):
    """Reservations, records and footers of ``Records`` under the top's contract (k-induction).

    ``false_property`` adds a deliberately false assertion: no footer counts a dropped keypoint.
    """

    def elaborate(self, platform):
        m = Module()
        dut = self.dut
        inner, probe = elaborate(dut)
        m.submodules.records = inner
        p = Properties(m)
        out = probe.submodule("out")
        depth = out.depth
        used, outstanding = probe["reserved"], probe["outstanding"]
        pending, read_d = probe["footer_pending"], probe["read_d"]
        axis = dut.m_axis

        # -- the contract of the top ------------------------------------------------------------
        reserve = dut.s_valid | dut.frame_done
        # ``room`` of the last cycle; the reset state has room (nothing reserved).
        prev_room = Signal(name="env_prev_room", init=1)
        m.d.sync += prev_room.eq(dut.room)
        p.assumes(~reserve | prev_room, "env: a start or frame end only after a cycle with room")
        p.assumes(~((dut.s_valid | dut.d_valid) & dut.frame_done),
                  "env: no start or drop with frame_done")

        # Model from the ports: started keypoints without a record (``owing``), of them the
        # ones of the frame that ended last (``owed``), whether its footer is due (from its
        # frame_done up to the first cycle in which its last record is in).
        width = range(depth + 2)
        owing = Signal(width, name="spec_owing")
        owed = Signal(width, name="spec_owed")
        due = Signal(name="spec_footer_due")
        p.assumes(~dut.w_valid | (owing != 0), "env: a record only for a started keypoint")
        p.assumes(~dut.s_valid | (owed == 0),
                  "env: no start while the frame before has records to come")
        p.assumes(~dut.frame_done | ~due, "env: no frame end while a footer is due")
        m.d.sync += owing.eq(owing + dut.s_valid - dut.w_valid)
        with m.If(dut.frame_done):
            m.d.sync += [owed.eq(owing - dut.w_valid), due.eq(1)]
        with m.Else():
            with m.If(dut.w_valid & (owed != 0)):
                m.d.sync += owed.eq(owed - 1)
            with m.If(owed == 0):
                m.d.sync += due.eq(0)

        # Counts of the frame and of the records since the last footer.
        starts = Signal(32, name="spec_starts")          # starts of the frame in flight
        dropped = Signal(32, name="spec_dropped")        # drops of the frame in flight
        written = Signal(32, name="spec_records")        # records since the last footer
        strong = Signal(32, name="spec_strong")
        fin = {n: Signal(w, name=f"spec_frame_{n}") for n, w in
               (("starts", 32), ("dropped", 32), ("candidates", 32), ("overflow", 32),
                ("errors", 16))}
        m.d.sync += [starts.eq(starts + dut.s_valid), dropped.eq(dropped + dut.d_valid)]
        with m.If(dut.frame_done):
            m.d.sync += [fin["starts"].eq(starts), fin["dropped"].eq(dropped),
                         fin["candidates"].eq(dut.candidates), fin["overflow"].eq(dut.overflow),
                         fin["errors"].eq(dut.errors), starts.eq(0), dropped.eq(0)]

        # -- the output queue: never written when full, reservations within its depth ----------
        p.asserts(~out.w_en | out.w_rdy, "output queue: no write when full")
        p.asserts(used <= depth, "reservations: at most the queue's depth")
        p.asserts(~prev_room | (used <= depth - 1),
                  "reservations: one beat left for a start or frame end after a cycle with room")
        # What the top's stall, computed a cycle ahead, reads in place of room.
        predicted = Signal(name="env_prev_room_predicted", init=1)
        m.d.sync += predicted.eq(Mux(reserve, dut.room_next_event, dut.room_next))
        p.asserts(dut.room == predicted,
                  "room_next, room_next_event: the next cycle's room, without and with a start "
                  "or frame end in this one")

        # -- records: each one written as it comes ----------------------------------------------
        w_beat, w_last = out.w_data[:records.BEAT_BITS], out.w_data[records.BEAT_BITS]
        k = records.KEYPOINT_FIELDS
        p.asserts(~dut.w_valid
                  | (out.w_en & ~w_last
                     & (_field(w_beat, k, "descriptor") == dut.w_descriptor)
                     & (_field(w_beat, k, "x") == dut.w_x) & (_field(w_beat, k, "y") == dut.w_y)
                     & (_field(w_beat, k, "score") == dut.w_score)
                     & (_field(w_beat, k, "angle_bin") == dut.w_bin)
                     & (_field(w_beat, k, "strong") == dut.w_strong)
                     & (_field(w_beat, k, "level") == 0) & (w_beat[324:] == 0)),
                  "records: every record written, a keypoint beat of its fields")
        footer = out.w_en & w_last
        p.asserts(~footer | ~dut.w_valid, "records: a footer only in a cycle without a record")
        with m.If(dut.w_valid):
            m.d.sync += [written.eq(written + 1), strong.eq(strong + dut.w_strong)]
        with m.Elif(footer):
            m.d.sync += [written.eq(0), strong.eq(0)]

        # -- footer: one per frame end, after the frame's records, with the frame's counts -----
        g = records.FOOTER_FIELDS
        p.asserts(~footer | (due & (owed == 0) & ~dut.frame_done),
                  "footer: only for a frame end, once its last record is in")
        p.asserts(~(due & (owed == 0) & ~dut.w_valid) | footer,
                  "footer: written as soon as its frame's last record is in")
        p.asserts(~footer | (written == fin["starts"]),
                  "footer: follows exactly the records of the keypoints started in its frame")
        p.asserts(~footer
                  | ((_field(w_beat, g, "keypoints") == written)
                     & (_field(w_beat, g, "strong") == strong)
                     & (_field(w_beat, g, "weak") == (written - strong)[:32])),
                  "footer: keypoints, strong and weak are the records since the footer before")
        p.asserts(~footer
                  | ((_field(w_beat, g, "candidates") == fin["candidates"])
                     & (_field(w_beat, g, "overflow") == fin["overflow"])
                     & (_field(w_beat, g, "errors") == fin["errors"])),
                  "footer: candidates, overflow, errors as they were at frame_done")
        p.asserts(~footer | (_field(w_beat, g, "dropped") == fin["dropped"]),
                  "footer: the keypoints dropped in its frame")
        p.asserts(~footer | (w_beat[208:] == 0), "footer: the rest zero")

        # -- invariants tying the model to the design's registers (make the above inductive) ---
        p.asserts(used == out.level + outstanding + pending + read_d,
                  "invariant: reserved = queued + records to come + footer due + read last cycle")
        p.asserts(outstanding == owing, "invariant: outstanding counts the records to come")
        p.asserts(owed <= owing, "invariant: the frame's records to come are among them")
        p.asserts(~due | (owing == owed), "invariant: while a footer is due, only its frame's")
        p.asserts(pending == due, "invariant: footer_pending is the footer due")
        p.asserts(due | (owed == 0), "invariant: no record owed without a footer due")
        fifo_invariants(p, probe, "out")
        p.asserts((probe["emitted"] == written) & (probe["emitted_strong"] == strong),
                  "invariant: the design counts the records since the footer")
        p.asserts(probe["dropped"] == dropped, "invariant: dropped keypoints of the frame")
        p.asserts(~due | ((probe["footer_candidates"] == fin["candidates"])
                          & (probe["footer_overflow"] == fin["overflow"])
                          & (probe["footer_errors"] == fin["errors"])
                          & (probe["footer_dropped"] == fin["dropped"])),
                  "invariant: the footer registers hold the frame's counts")
        p.asserts(~due | ((written + owed)[:32] == fin["starts"]),
                  "invariant: the frame's records, written and to come, are its starts")
        p.asserts(~due | (starts == 0), "invariant: no start while a footer is due")
        p.asserts(due | ((written + owing)[:32] == starts),
                  "invariant: no footer due: the records since the last one are this frame's")

        p.covers(axis.tvalid & axis.tready & axis.tlast, "footer beat sent")
        p.covers(~dut.room, "reservations exhausted (no room)")
        p.covers(~out.w_rdy, "output queue full")
        p.covers(axis.tvalid & ~axis.tready & ~dut.room, "output stalled, no room")
        p.covers(due & dut.w_valid & (owed == 1), "the last record of a frame after its end")
        p.covers(footer & dut.s_valid, "a footer written as the next frame's first keypoint starts")
        p.covers(footer & (_field(w_beat, g, "dropped") != 0), "a footer with a dropped keypoint")
        if self.false_property:
            # Deliberately false: the top does drop keypoints (the flow must find it).
            p.asserts(~footer | (_field(w_beat, g, "dropped") == 0),
                      "FALSE: a footer never counts a dropped keypoint")
        self.names = p.names
        return m
