"""Formal properties of ``hw/cells.py`` (``Cells``): output stream, band buffer, banks, FIFOs.

Wrappers around one ``Cells`` for :data:`CONFIG` (64 x 64, cells of 16, four bands per frame,
``band_capacity = 3`` so that a band fills within a few cycles):

* :class:`CellsAxis` -- **no assumption at all**: every input of ``Cells`` (candidates,
  records, ``n_row_next``, ``en``, ``frame_done``, ``errors``, ``m_axis.tready``) and the reset are
  free at every cycle. Properties: the AXI4-Stream source rules of ``m_axis`` (``tvalid`` is
  not withdrawn and ``tdata``/``tlast`` stay put while ``tready`` is low; ``tuser`` is 0), and
  the output FIFO is never written when full. Because the inputs are free, the same holds in
  ``OrbTop`` (whose ``m_axis`` is this port) whatever the rest of the pipeline does.
* :class:`CellsBuffers` -- under the contract of the top (assumptions, below): the candidate
  side keeps at most ``band_depth`` candidates per band and counts every admitted candidate
  it does not keep as overflow; every dropped keypoint is counted, and at ``frame_done`` (and
  in the event of the frame's last band, which the footer reads) admitted = started + dropped
  + overflow. Every record is written, into the bank of **its own band** (the band its
  keypoint started in) at its place in the band, below ``band_depth``, never into the bank
  being emitted; at most one band is closing, and none at ``frame_done``; a band is queued
  only with all the records of its started keypoints; emission never reads past a band's end;
  the event FIFO is never written when full (it never holds more than 2 events; ``bounded``:
  never more than 1 waiting).
* :class:`FifoContract` -- the event FIFO alone: it behaves as a FIFO (what the k-induction
  of :class:`CellsBuffers` assumes of it).

Contract assumed by :class:`CellsBuffers` (what ``OrbTop`` provides):

* ``stall`` → no ``en`` and no ``frame_done`` in the next cycle (``VideoIn`` gates both, proved
  in ``tb/formal/video.py``, and the top registers them), ``frame_done`` → no ``en`` (also
  proved there), and ``frame_done`` → ``ending`` in the cycle before (``VideoIn`` raises
  ``ending`` in the state that sends ``frame_done``);
* candidates arrive in raster order within a frame (``c_y`` does not decrease until
  ``frame_done``), as NMS produces them; the bands of the valid ``n_row`` of ``en`` cycles do
  not decrease within a frame;
* ``s_valid`` and ``d_valid`` come only with ``en``, never together, and only for a kept
  candidate of the open band (the band of the last valid ``n_row`` of an earlier ``en``
  cycle) that has not started or been dropped yet, and not in the ``en`` cycle whose
  ``n_row`` opens the next band (that beat ends a row, where no keypoint starts: keypoints
  lie inside the border, and a start is 15 columns right of the beat at the start stage).
  Every kept candidate of a frame has started or been dropped by its ``frame_done``;
* a record (``w_valid``, any cycle) comes only while a started keypoint has no record yet,
  and records come in start order (so a record belongs to the oldest band with records to
  come, the frame before's last band first); at most ``2 * engines + 1`` are outstanding.

That at most one band is closing is *proved*, not assumed: the band after the open one would
open the bank of the closing band, which is busy until that band is emitted.

Internal signals are read by name through :class:`flow.Probe` (no change to the design).
"""

from amaranth.hdl import Elaboratable, Fragment, Module, Mux, Signal
from amaranth.lib.fifo import SyncFIFOBuffered
from amaranth.utils import ceil_log2

from orbacc.hw.cells import Cells
from orbacc.model import OrbConfig

from .flow import Probe, Properties, elaborate

__all__ = ["CONFIG", "CellsAxis", "CellsBuffers", "FifoContract"]

#: Small configuration: 4 cells by 4 bands per frame, 3 records per band.
CONFIG = OrbConfig(width=64, height=64, border=21, cell_size=16, angle_bins=4, band_capacity=3)


def _ports(component):
    return [value for _path, _member, value in component.signature.flatten(component)]


class _CellsProof(Elaboratable):
    def __init__(self, config=CONFIG, false_property=False):
        self.config = config
        self.dut = Cells(config)
        self.false_property = false_property
        self.names = {}

    @property
    def ports(self):
        return _ports(self.dut)

    def _axis_properties(self, m, p, probe, covers=True):
        """AXI4-Stream source rules on ``m_axis`` and the output FIFO's write side."""
        axis = self.dut.m_axis
        out = probe.submodule("out")
        # Registered copies of the last cycle (reset with the design: no obligation after reset).
        prev_valid = Signal(name="prev_tvalid")
        prev_ready = Signal(name="prev_tready")
        prev_data = Signal.like(axis.tdata, name="prev_tdata")
        prev_last = Signal(name="prev_tlast")
        m.d.sync += [prev_valid.eq(axis.tvalid), prev_ready.eq(axis.tready),
                     prev_data.eq(axis.tdata), prev_last.eq(axis.tlast)]
        stalled = prev_valid & ~prev_ready
        p.lemma(~stalled | axis.tvalid, "m_axis: tvalid held while tready is low")
        p.lemma(~stalled | (axis.tdata == prev_data), "m_axis: tdata stable while stalled")
        p.lemma(~stalled | (axis.tlast == prev_last), "m_axis: tlast stable while stalled")
        p.lemma(axis.tuser == 0, "m_axis: tuser is 0")
        p.lemma(~out.w_en | out.w_rdy, "output FIFO: no write when full")
        # Invariants that make the above inductive (k-induction), true properties themselves.
        inflight, fetched, loaded = probe["inflight"], probe["fetched"], probe["loaded"]
        p.lemma(~inflight | (probe.in_state("emit", "Band") & (out.level <= out.depth - 4)),
                "emission: a read in flight has room, in state Band")
        p.lemma(~fetched | (probe.in_state("emit", "Band") & (out.level <= out.depth - 3)),
                "emission: a fetched record has room, in state Band")
        p.lemma(~loaded | (probe.in_state("emit", "Band") & (out.level <= out.depth - 2)),
                "emission: a loaded record has room, in state Band")
        if covers:
            p.covers(stalled & axis.tvalid, "m_axis stalled with a beat")
            p.covers(axis.tvalid & axis.tready & axis.tlast, "footer beat sent")
            p.covers(~out.w_rdy, "output FIFO full")
        return out


class CellsAxis(_CellsProof):
    """``m_axis`` of ``Cells`` with every input free (any backpressure, any upstream)."""

    def elaborate(self, platform):
        m = Module()
        inner, probe = elaborate(self.dut)
        m.submodules.cells = inner
        p = Properties(m)
        self._axis_properties(m, p, probe)
        if self.false_property:
            # Deliberately false: a beat does come out (the flow must find it).
            p.asserts(~self.dut.m_axis.tvalid, "FALSE: m_axis.tvalid is never high")
        self.names = p.names
        return m


class CellsBuffers(_CellsProof):
    """Band buffer, candidate side, banks and FIFOs of ``Cells`` under the top's contract.

    ``bounded=False`` (k-induction): every property, with the invariants that make them
    inductive, assuming that the event FIFO (``amaranth.lib.fifo.SyncFIFOBuffered``) behaves as
    a FIFO: its ``level`` counts the events written and not read, and when ``r_rdy`` its head is
    the oldest of them (a model queue of the events' bank and count, kept from the FIFO's
    ports, stands for its contents, which no property can name). :class:`FifoContract` checks
    that contract on the FIFO alone.

    ``bounded=True`` (BMC): the same, without that assumption (the contract is asserted
    instead, on the FIFO in place); the properties proved by induction that do not involve the
    event FIFO are assumed as lemmas.
    """

    def __init__(self, config=CONFIG, false_property=False, bounded=False):
        super().__init__(config, false_property)
        self.bounded = bounded

    def elaborate(self, platform):
        m = Module()
        c = self.config
        dut = self.dut
        depth = c.band_depth
        rows_log = ceil_log2(c.band_rows)
        bands = -(-c.height // c.band_rows)
        bank_bits = ceil_log2(c.flag_banks)
        inner, probe = elaborate(dut)
        m.submodules.cells = inner
        p = Properties(m, lemmas_assumed=self.bounded)
        events = probe.submodule("events")
        self._axis_properties(m, p, probe, covers=False)

        def total(values):
            return sum(v.as_unsigned() for v in values)

        # -- the contract of the top ------------------------------------------------------------
        # The top registers the input's decisions: a stall holds the next cycle.
        prev_stall = Signal(name="env_prev_stall")
        prev_ending = Signal(name="env_prev_ending")
        m.d.sync += [prev_stall.eq(dut.stall), prev_ending.eq(dut.ending)]
        p.assumes(~prev_stall | (~dut.en & ~dut.frame_done),
                  "env: stall holds en and frame_done in the next cycle")
        p.assumes(~dut.frame_done | ~dut.en, "env: no en with frame_done")
        p.assumes(~dut.frame_done | prev_ending, "env: frame_done only after ending")

        last_cy = Signal.like(dut.c_y, name="env_last_cy")
        cand = dut.en & dut.c_valid
        p.assumes(~cand | (dut.c_y >= last_cy), "env: candidates in raster order")
        with m.If(cand):
            m.d.sync += last_cy.eq(dut.c_y)

        # Model of the frame in flight, per band: kept candidates, keypoints started and
        # dropped, records written; and of the last band of the frame before (``late``), whose
        # records may still come after its frame_done.
        cnt = range(depth + 1)
        c_band = Signal(range(bands), name="env_c_band")
        m.d.comb += c_band.eq(dut.c_y >> rows_log)
        kept = [Signal(cnt, name=f"env_kept_{b}") for b in range(bands)]
        started = [Signal(cnt, name=f"env_started_{b}") for b in range(bands)]
        drops = [Signal(cnt, name=f"env_dropped_{b}") for b in range(bands)]
        recs = [Signal(cnt, name=f"env_records_{b}") for b in range(bands)]
        late_left = Signal(cnt, name="env_late_left")
        late_written = Signal(cnt, name="env_late_written")
        late_bank = Signal(name="env_late_bank")
        ebase = Signal(bank_bits, name="env_base")

        def bank_of(b):
            return (ebase + b)[0]

        n_row = probe["n_row"]
        n_valid = Signal(name="env_n_valid")
        n_band = Signal(range(bands), name="env_n_band")
        m.d.comb += [n_valid.eq((n_row >= 0) & (n_row < c.height)),
                     n_band.eq(n_row[:c.y_bits] >> rows_log)]
        cur_valid = Signal(name="env_band_valid")
        cur_band = Signal(range(bands), name="env_band")
        prev_valid = Signal(name="env_prev_valid")
        prev_band = Signal(range(bands), name="env_prev_band")
        p.assumes(~(dut.en & n_valid & cur_valid) | (n_band >= cur_band),
                  "env: bands open in order within a frame")
        with m.If(dut.en & n_valid):
            m.d.sync += [cur_valid.eq(1), cur_band.eq(n_band)]
            with m.If(cur_valid & (n_band != cur_band)):
                m.d.sync += [prev_valid.eq(1), prev_band.eq(cur_band)]

        pending = Signal(cnt, name="env_pending")
        cur_started = Signal(cnt, name="env_cur_started")
        cur_recs = Signal(cnt, name="env_cur_records")
        for b in range(bands):
            with m.If(cur_band == b):
                m.d.comb += [pending.eq(kept[b] - started[b] - drops[b]),
                             cur_started.eq(started[b]), cur_recs.eq(recs[b])]
        sd = dut.s_valid | dut.d_valid
        p.assumes(~sd | dut.en, "env: starts and drops only with en")
        p.assumes(~(dut.s_valid & dut.d_valid), "env: one start or drop at a time")
        # A keypoint starts in the band opened before this beat (the beat that opens a band is at
        # the end of a row, where no keypoint starts: their columns are inside the border).
        p.assumes(~sd | (cur_valid & ~(n_valid & (n_band != cur_band)) & (pending != 0)),
                  "env: a start or drop only for a pending kept keypoint of the open band")
        with m.If(dut.frame_done):
            for b in range(bands):
                p.assumes(kept[b] == started[b] + drops[b],
                          "env: every kept keypoint started or dropped by frame_done")

        # Records come in start order: the late band's first, then the frame's bands in order.
        outstanding = Signal(8, name="env_outstanding")
        m.d.comb += outstanding.eq(late_left + total(started[b] - recs[b] for b in range(bands)))
        p.assumes(~dut.w_valid | (outstanding != 0), "env: a record only for a started keypoint")
        p.assumes(outstanding <= 2 * c.engines + 1, "env: at most 2 engines + 1 outstanding")
        r_late = Signal(name="env_record_late")
        r_band = [Signal(name=f"env_record_in_{b}") for b in range(bands)]
        r_bank = Signal(name="env_record_bank")
        r_index = Signal(cnt, name="env_record_index")
        m.d.comb += r_late.eq(dut.w_valid & (late_left != 0))
        earlier = r_late
        for b in range(bands):
            m.d.comb += r_band[b].eq(dut.w_valid & ~earlier & (recs[b] < started[b]))
            earlier = earlier | r_band[b]
        m.d.comb += [r_bank.eq(late_bank), r_index.eq(late_written)]
        for b in range(bands):
            with m.If(r_band[b]):
                m.d.comb += [r_bank.eq(bank_of(b)), r_index.eq(recs[b])]

        for b in range(bands):
            with m.If(dut.k_valid & (c_band == b)):
                m.d.sync += kept[b].eq(kept[b] + 1)
            with m.If(dut.s_valid & (cur_band == b)):
                m.d.sync += started[b].eq(started[b] + 1)
            with m.If(dut.d_valid & (cur_band == b)):
                m.d.sync += drops[b].eq(drops[b] + 1)
            with m.If(r_band[b]):
                m.d.sync += recs[b].eq(recs[b] + 1)
        with m.If(r_late):
            m.d.sync += [late_left.eq(late_left - 1), late_written.eq(late_written + 1)]

        # Per-frame counts from the ports (the design's counters restart at frame_done).
        admitted = probe["admitted"]
        n_cand = Signal(8, name="obs_candidates")
        n_kept = Signal(8, name="obs_kept")
        n_admitted = Signal(8, name="obs_admitted")
        n_dropped = Signal(8, name="obs_dropped")
        n_started = Signal(8, name="obs_started")
        m.d.sync += [n_cand.eq(n_cand + cand), n_kept.eq(n_kept + dut.k_valid),
                     n_admitted.eq(n_admitted + (cand & admitted)),
                     n_dropped.eq(n_dropped + dut.d_valid), n_started.eq(n_started + dut.s_valid)]
        # The frame's totals at frame_done, which its last band's event carries to the footer.
        fin_admitted = Signal(8, name="fin_admitted")
        fin_started = Signal(8, name="fin_started")
        fin_dropped = Signal(8, name="fin_dropped")
        cur_to = Signal(name="env_record_cur")
        m.d.comb += cur_to.eq(0)
        for b in range(bands):
            with m.If(cur_band == b):
                m.d.comb += cur_to.eq(r_band[b])
        with m.If(dut.frame_done):
            m.d.sync += [last_cy.eq(0), cur_valid.eq(0), prev_valid.eq(0), n_cand.eq(0),
                         n_kept.eq(0), n_admitted.eq(0), n_dropped.eq(0), n_started.eq(0),
                         fin_admitted.eq(n_admitted), fin_started.eq(n_started),
                         fin_dropped.eq(n_dropped), ebase.eq(ebase + bands)]
            m.d.sync += [s.eq(0) for s in kept + started + drops + recs]
            # The open band's records still to come become the late band's.
            m.d.sync += [late_left.eq(cur_started - cur_recs - cur_to),
                         late_written.eq(cur_recs + cur_to), late_bank.eq(bank_of(cur_band))]

        # -- candidate side: at most band_depth kept per band, the rest counted -----------------
        for b in range(bands):
            p.lemma(kept[b] <= depth, "candidates: at most band_depth kept per band")
        p.lemma(~dut.k_valid | (cand & admitted), "candidates: kept only if admitted")
        p.lemma(probe["candidates"][:8] == n_cand, "candidates: every candidate counted")
        p.lemma((probe["overflow"] + n_kept)[:8] == n_admitted,
                "candidates: admitted = kept + overflow")
        adm_open, adm_band, adm_count = probe["adm_open"], probe["adm_band"], probe["adm_count"]
        for b in range(bands):
            p.lemma(~adm_open | (adm_band != b) | (kept[b] == adm_count),
                    "invariant: adm_count is the kept count of its band")
            p.lemma((adm_open & (adm_band >= b)) | (kept[b] == 0),
                    "invariant: no kept candidate in a band not reached yet")
        p.lemma(~adm_open | (adm_band == (last_cy >> rows_log)),
                "invariant: adm_band is the band of the last candidate")

        # -- accounting: dropped + started + overflow ---------------------------------------------
        d_overflow, d_dropped = probe["overflow"], probe["dropped"]
        p.lemma(d_dropped[:8] == n_dropped, "accounting: every dropped keypoint counted")
        p.lemma(n_started + n_dropped == total(started[b] + drops[b] for b in range(bands)),
                "invariant: starts and drops of the frame are in its bands")
        p.lemma(n_kept == total(kept), "invariant: kept of the frame are in its bands")
        with m.If(dut.frame_done):
            p.lemma((d_overflow + d_dropped + n_started)[:8] == n_admitted,
                    "accounting: admitted = started + dropped + overflow at frame_done")
        closing, closing_last = probe["closing"], probe["closing_last"]
        p.lemma(~(closing & closing_last)
                | ((probe["closing_dropped"][:8] == fin_dropped)
                   & ((probe["closing_overflow"] + fin_dropped + fin_started)[:8] == fin_admitted)),
                "accounting: the last band's event carries the frame's dropped and overflow")

        # -- band buffer --------------------------------------------------------------------------
        wcount, closing_count = probe["wcount"], probe["closing_count"]
        closing_left = probe["closing_left"]
        open_valid, open_band = probe["open_valid"], probe["open_band"]
        open_bank = probe["open_bank"]
        closing_bank = probe["closing_bank"]
        wports = [probe.submodule(f"bank{i}").write_ports[0] for i in range(2)]
        w_any = wports[0].en | wports[1].en
        w_bank = wports[1].en
        w_addr = Signal.like(wports[0].addr, name="obs_write_addr")
        m.d.comb += w_addr.eq(wports[0].addr | wports[1].addr)
        p.lemma(wcount <= depth, "band buffer: wcount <= band_depth")
        p.lemma(closing_count <= depth, "band buffer: closing_count <= band_depth")
        p.lemma(~(wports[0].en & wports[1].en), "band buffer: one bank written at a time")
        p.lemma(dut.w_valid == w_any, "band buffer: every record is written")
        p.lemma(~dut.w_valid | ((w_addr < depth) & (wports[0].addr == wports[1].addr)),
                "band buffer: records written below band_depth")
        p.lemma(~dut.w_valid | ((w_bank == r_bank) & (w_addr == r_index)),
                "band buffer: a record is written into its band's bank, at its place in the band")
        begin = probe["begin_closing"]
        p.lemma(~(begin & closing), "band buffer: at most one band closing")
        p.lemma(~dut.frame_done | ~closing, "band buffer: no band closing at frame_done")
        # Invariants: the design's open and closing bands are the model's.
        p.lemma(probe["outstanding"] == outstanding, "invariant: outstanding records counted")
        p.lemma(probe["band_base"] == ebase, "invariant: band base")
        p.lemma((open_valid == cur_valid)
                & (~open_valid | ((open_band == cur_band) & (open_bank[0] == bank_of(cur_band))
                                  & (wcount == cur_recs))),
                "invariant: the open band is the model's")
        p.lemma(~prev_valid | (cur_valid & (prev_band < cur_band)), "invariant: previous band")
        p.lemma((late_left + late_written) <= depth, "invariant: the late band fits")
        for b in range(bands):
            p.lemma(started[b] + drops[b] <= kept[b], "invariant: started + dropped <= kept")
            p.lemma(recs[b] <= started[b], "invariant: records <= started")
            # (Candidates are kept ahead of the start row, so kept[b] may be anything.)
            p.lemma((cur_valid & (b <= cur_band))
                    | ((started[b] == 0) & (drops[b] == 0) & (recs[b] == 0)),
                    "invariant: nothing started in a band not opened yet")
            other = ~(cur_valid & (cur_band == b))
            p.lemma(~other | closing | (started[b] == recs[b]),
                    "invariant: not closing, only the open band has records to come")
            p.lemma(~other | ~closing | closing_last | ~(prev_band == b) | ~prev_valid
                    | (started[b] == recs[b] + closing_left),
                    "invariant: the closing band's records to come")
            p.lemma(~other | ~closing | (~closing_last & prev_valid & (prev_band == b))
                    | (started[b] == recs[b]),
                    "invariant: only the open and the closing band have records to come")
        p.lemma(closing | (late_left == 0), "invariant: late records only while closing")
        p.lemma(~(closing & closing_last)
                | ((late_left == closing_left) & (late_written == closing_count)
                   & (late_bank == closing_bank[0]) & ~prev_valid),
                "invariant: the closing last band is the late band")
        prev_recs = Signal(cnt, name="env_prev_records")
        prev_started = Signal(cnt, name="env_prev_started")
        for b in range(bands):
            with m.If(prev_band == b):
                m.d.comb += [prev_recs.eq(recs[b]), prev_started.eq(started[b])]
        p.lemma(~closing | closing_last
                | (prev_valid & (late_left == 0) & (closing_bank[0] == bank_of(prev_band))
                   & (closing_count == prev_recs) & (closing_left == prev_started - prev_recs)),
                "invariant: a closing band of the frame is the previous band")
        close = probe["close"]
        # (Follows from the invariants: a band is queued with every record of its keypoints.)
        p.lemma(~close | Mux(closing_last, late_left == 0, prev_started == prev_recs),
                "band buffer: a band closes complete")

        # -- banks and the event FIFO ------------------------------------------------------------
        count_lo = 1 + bank_bits
        count_bits = depth.bit_length()
        ev_depth = events.depth
        q_bank = [Signal(name=f"queue_bank_{i}") for i in range(ev_depth)]
        q_count = [Signal(count_bits, name=f"queue_count_{i}") for i in range(ev_depth)]
        q_level = Signal(range(ev_depth + 1), name="queue_level")
        push = events.w_en & events.w_rdy
        pop = events.r_en & events.r_rdy
        with m.If(pop):
            for i in range(ev_depth - 1):
                m.d.sync += [q_bank[i].eq(q_bank[i + 1]), q_count[i].eq(q_count[i + 1])]
        with m.If(push):
            for i in range(ev_depth):
                with m.If(q_level - pop == i):
                    m.d.sync += [q_bank[i].eq(events.w_data[0]),
                                 q_count[i].eq(events.w_data[count_lo:count_lo + count_bits])]
        m.d.sync += q_level.eq(q_level + push - pop)
        r_count = events.r_data[count_lo:count_lo + count_bits]
        contract = (events.level == q_level) & (
            ~events.r_rdy | ((q_level > 0) & (events.r_data[0] == q_bank[0])
                             & (r_count == q_count[0])))
        if self.bounded:
            p.asserts(contract, "event FIFO contract: level and head are the model queue's")
        else:
            p.assumes(contract, "event FIFO contract: level and head are the model queue's")

        emitting = probe.in_state("emit", "Band")
        ev = probe["event"]
        rbank, ev_count = ev[0], ev[count_lo:count_lo + count_bits]
        busy = probe["bank_busy"]
        index = probe["emit_index"]
        for i in range(2):
            p.asserts(~(wports[i].en & emitting & (rbank == i)),
                      "band buffer: no write into the bank being emitted")
        p.asserts(~probe["issue"] | (index < depth), "band buffer: reads stay below band_depth")
        p.asserts(~events.w_en | events.w_rdy, "event FIFO: no write when full")
        p.asserts(events.level <= 2, "event FIFO: at most 2 events (one per bank)")
        if self.bounded:
            # A band closes at least a cycle after it begins closing, and the emitter takes an
            # event as soon as the FIFO shows it: so one event at most waits. That depends on
            # the FIFO's latency, which its contract leaves out: BMC only.
            p.asserts(events.level <= 1, "event FIFO: at most 1 event waiting")
        # Invariants: each busy bit has exactly one owner -- the open band, the closing band, a
        # queued event or the event being emitted -- and the counts of queued and emitted events
        # fit a band.
        for b in range(2):
            owners = [open_valid & (open_bank[0] == b), closing & (closing_bank[0] == b),
                      emitting & (rbank == b)]
            owners += [(q_level > i) & (q_bank[i] == b) for i in range(ev_depth)]
            n_owners = total(owners)
            p.asserts(busy[b] == (n_owners == 1), "invariant: a busy bit has one owner")
            p.asserts(n_owners <= 1, "invariant: a bank has at most one owner")
        for i in range(ev_depth):
            p.asserts((q_level <= i) | (q_count[i] <= depth),
                      "invariant: a queued band holds at most band_depth")
        p.asserts(~emitting | ((ev_count <= depth) & (index <= ev_count)),
                  "invariant: the emitted band holds at most band_depth, index within it")
        p.covers((events.level == 1) & closing, "a band waiting while the next closes")
        p.covers(emitting & dut.w_valid, "a band written while another is emitted")
        p.covers(wcount == depth, "a full band")
        p.covers(cand & admitted & ~dut.k_valid, "an overflow")
        p.covers(dut.stall & ~dut.ending, "bank-busy stall")
        p.covers(dut.stall & dut.ending & closing, "frame end waits for the closing band")
        p.covers(dut.d_valid, "a dropped keypoint")
        p.covers(dut.w_valid & probe["to_closing"] & open_valid,
                 "a record of the closing band while the next is open")
        p.covers(r_late & cur_valid, "a record of the last frame's band in the next frame")
        p.covers(dut.m_axis.tvalid & dut.m_axis.tlast, "a footer")
        if self.false_property:
            # Deliberately false: bands do fill up (the flow must find it).
            p.asserts(wcount < depth, "FALSE: a band never fills")
        self.names = p.names
        return m


class FifoContract(Elaboratable):
    """The contract :class:`CellsBuffers` assumes of its event FIFO, on the FIFO alone.

    A ``SyncFIFOBuffered`` of the event FIFO's width and depth, every input free (``w_en``,
    ``w_data``, ``r_en``, reset): its ``level`` is the number of entries written and not read,
    and whenever ``r_rdy`` its ``r_data`` is the oldest of them -- against a model queue of the
    whole entries. The FIFO's memory can not be named in a property, so this is BMC.
    """

    def __init__(self, config=CONFIG, false_property=False):
        # The event FIFO's shape, read off an elaborated Cells.
        events = Probe(Fragment.get(Cells(config), None)).submodule("events")
        self.depth = events.depth
        self.fifo = SyncFIFOBuffered(width=events.width, depth=events.depth)
        self.false_property = false_property
        self.names = {}

    @property
    def ports(self):
        f = self.fifo
        return [f.w_en, f.w_data, f.r_en, f.w_rdy, f.r_rdy, f.r_data, f.level]

    def elaborate(self, platform):
        m = Module()
        f = self.fifo
        m.submodules.fifo = f
        p = Properties(m)
        entries = [Signal(f.width, name=f"queue_{i}") for i in range(self.depth)]
        q_level = Signal(range(self.depth + 1), name="queue_level")
        push = f.w_en & f.w_rdy
        pop = f.r_en & f.r_rdy
        with m.If(pop):
            for i in range(self.depth - 1):
                m.d.sync += entries[i].eq(entries[i + 1])
        with m.If(push):
            for i in range(self.depth):
                with m.If(q_level - pop == i):
                    m.d.sync += entries[i].eq(f.w_data)
        m.d.sync += q_level.eq(q_level + push - pop)
        p.asserts(f.level == q_level, "FIFO: level counts the entries")
        p.asserts(~f.r_rdy | ((q_level > 0) & (f.r_data == entries[0])),
                  "FIFO: r_data is the oldest entry")
        p.asserts(f.w_rdy | (q_level > 0), "FIFO: an empty FIFO takes a write")
        p.covers(q_level == self.depth, "FIFO full")
        if self.false_property:
            p.asserts(~f.r_rdy | (f.r_data == 0), "FALSE: the FIFO reads zeros")
        self.names = p.names
        return m
