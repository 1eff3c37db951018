"""Formal properties of ``hw/cells.py`` (``Cells``): output stream, band buffer, banks, FIFOs.

Wrappers around one ``Cells`` for :data:`CONFIG` (64 x 64, cells of 16, four bands per frame,
``band_capacity = 3`` so that a band fills within a few cycles):

* :class:`CellsAxis` -- **no assumption at all**: every input of ``Cells`` (candidates,
  records, ``n_row``, ``en``, ``frame_done``, ``errors``, ``m_axis.tready``) and the reset are
  free at every cycle. Properties: the AXI4-Stream source rules of ``m_axis`` (``tvalid`` is
  not withdrawn and ``tdata``/``tlast`` stay put while ``tready`` is low; ``tuser`` is 0), and
  the output FIFO is never written when full. Because the inputs are free, the same holds in
  ``OrbTop`` (whose ``m_axis`` is this port) whatever the rest of the pipeline does.
* :class:`CellsBuffers` -- under the contract of the top (assumptions, below): the candidate
  side keeps at most ``band_depth`` candidates per band and counts every admitted candidate
  it does not keep as overflow; the band buffer never writes past ``band_depth``, never drops
  an offered record, never writes into the bank being emitted and never reads past a band's
  end; the event FIFO is never written when full (it never holds more than 2 events).
* :class:`FifoContract` -- the event FIFO alone: it behaves as a FIFO (what the k-induction
  of :class:`CellsBuffers` assumes of it).

Contract assumed by :class:`CellsBuffers` (what ``OrbTop`` provides):

* ``stall`` → no ``en`` and no ``frame_done`` (``VideoIn`` gates both; proved in
  ``tb/formal/video.py``), and ``frame_done`` → no ``en`` (also proved there);
* candidates arrive in raster order within a frame (``c_y`` does not decrease until
  ``frame_done``), as NMS produces them;
* a record arrives only for a kept candidate of its band: for each band of the frame, the
  records so far are fewer than the candidates kept (``k_valid``) so far; and a record belongs
  to the band of the last valid ``n_row`` of an earlier ``en`` cycle of the frame (the
  description row of a record is the ``n_row`` of the beat before it).

Internal signals are read by name through :class:`flow.Probe` (no change to the design).
"""

from amaranth.hdl import Elaboratable, Fragment, Module, Signal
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
        inflight, loaded = probe["inflight"], probe["loaded"]
        p.lemma(~inflight | (probe.in_state("emit", "Band") & (out.level <= out.depth - 3)),
                "emission: a read in flight has room, in state Band")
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
        inner, probe = elaborate(dut)
        m.submodules.cells = inner
        p = Properties(m, lemmas_assumed=self.bounded)
        events = probe.submodule("events")
        self._axis_properties(m, p, probe, covers=False)

        # -- the contract of the top ------------------------------------------------------------
        p.assumes(~dut.stall | (~dut.en & ~dut.frame_done), "env: stall holds en and frame_done")
        p.assumes(~dut.frame_done | ~dut.en, "env: no en with frame_done")

        last_cy = Signal.like(dut.c_y, name="env_last_cy")
        cand = dut.en & dut.c_valid
        p.assumes(~cand | (dut.c_y >= last_cy), "env: candidates in raster order")
        with m.If(cand):
            m.d.sync += last_cy.eq(dut.c_y)

        c_band = Signal(range(bands), name="env_c_band")
        w_band = Signal(range(bands), name="env_w_band")
        m.d.comb += [c_band.eq(dut.c_y >> rows_log), w_band.eq(dut.w_y >> rows_log)]
        kept = [Signal(6, name=f"env_kept_{b}") for b in range(bands)]
        recs = [Signal(6, name=f"env_records_{b}") for b in range(bands)]
        n_valid = (dut.n_row >= 0) & (dut.n_row < c.height)
        cur_valid = Signal(name="env_band_valid")
        cur_band = Signal.like(w_band, name="env_band")
        with m.If(dut.en & n_valid):
            m.d.sync += [cur_valid.eq(1), cur_band.eq(dut.n_row[:c.y_bits] >> rows_log)]
        write = dut.en & dut.w_valid
        room = Signal(name="env_record_room")
        m.d.comb += room.eq(cur_valid & (w_band == cur_band))
        for b in range(bands):
            with m.If(w_band == b):
                m.d.comb += room.eq(cur_valid & (cur_band == b) & (recs[b] < kept[b]))
        p.assumes(~write | room, "env: a record only for a kept candidate of the open band")
        for b in range(bands):
            with m.If(dut.k_valid & (c_band == b)):
                m.d.sync += kept[b].eq(kept[b] + 1)
            with m.If(write & (w_band == b)):
                m.d.sync += recs[b].eq(recs[b] + 1)

        # Per-frame counts from the ports (the design's counters restart at frame_done).
        admitted = probe["admitted"]
        n_cand = Signal(8, name="obs_candidates")
        n_kept = Signal(8, name="obs_kept")
        n_admitted = Signal(8, name="obs_admitted")
        m.d.sync += [n_cand.eq(n_cand + cand), n_kept.eq(n_kept + dut.k_valid),
                     n_admitted.eq(n_admitted + (cand & admitted))]
        with m.If(dut.frame_done):
            m.d.sync += [last_cy.eq(0), cur_valid.eq(0), n_cand.eq(0), n_kept.eq(0),
                         n_admitted.eq(0)]
            m.d.sync += [s.eq(0) for s in kept + recs]

        # -- candidate side: at most band_depth kept per band, the rest counted -----------------
        for b in range(bands):
            p.lemma(kept[b] <= depth, "candidates: at most band_depth kept per band")
        p.lemma(~dut.k_valid | (cand & admitted), "candidates: kept only if admitted")
        p.lemma(probe["candidates"][:8] == n_cand, "candidates: every candidate counted")
        p.lemma((probe["overflow"] + n_kept)[:8] == n_admitted,
                "candidates: admitted = kept + overflow")
        # Invariants (true, and what makes the above inductive): the design's count of the band
        # in flight is the number kept in that band; later bands have none yet.
        adm_open, adm_band, adm_count = probe["adm_open"], probe["adm_band"], probe["adm_count"]
        for b in range(bands):
            p.lemma(~adm_open | (adm_band != b) | (kept[b] == adm_count),
                    "invariant: adm_count is the kept count of its band")
            p.lemma((adm_open & (adm_band >= b)) | (kept[b] == 0),
                    "invariant: no kept candidate in a band not reached yet")
        p.lemma(~adm_open | (adm_band == (last_cy >> rows_log)),
                "invariant: adm_band is the band of the last candidate")

        # -- band buffer --------------------------------------------------------------------------
        wcount = probe["wcount"]
        open_valid = probe["open_valid"]
        open_band = probe["open_band"]
        p.lemma(wcount <= depth, "band buffer: wcount <= band_depth")
        p.lemma(~write | (open_valid & (wcount < depth)),
                "band buffer: every offered record is written, below band_depth")
        p.lemma((open_valid == cur_valid) & (~open_valid | (open_band == cur_band)),
                "band buffer: the open band is the band of the records")
        for b in range(bands):
            p.lemma(recs[b] <= kept[b], "invariant: records of a band <= kept in it")
            p.lemma(~open_valid | (open_band != b) | (wcount <= recs[b]),
                    "invariant: wcount <= records of the open band")

        # -- banks and the event FIFO ------------------------------------------------------------
        # Model queue of the events in the FIFO (bank parity and record count of each), from the
        # FIFO's ports. The event layout is ``Cells``'s: rbank, fbank, count, ...
        count_lo = 1 + ceil_log2(c.flag_banks)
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
        bank = probe["open_bank"][0]
        busy = probe["bank_busy"]
        index = probe["emit_index"]
        p.asserts(~(write & emitting & (rbank == bank)),
                  "band buffer: no write into the bank being emitted")
        p.asserts(~probe["issue"] | (index < depth), "band buffer: reads stay below band_depth")
        p.asserts(~events.w_en | events.w_rdy, "event FIFO: no write when full")
        p.asserts(events.level <= 2, "event FIFO: at most 2 events (one per bank)")
        # Invariants: each busy bit has exactly one owner -- the open band, a queued event or
        # the event being emitted -- and the counts of queued and emitted events fit a band.
        for b in range(2):
            owners = [open_valid & (bank == b), emitting & (rbank == b)]
            owners += [(q_level > i) & (q_bank[i] == b) for i in range(ev_depth)]
            n_owners = sum(o.as_unsigned() for o in owners)
            p.asserts(busy[b] == (n_owners == 1), "invariant: a busy bit has one owner")
            p.asserts(n_owners <= 1, "invariant: a bank has at most one owner")
        for i in range(ev_depth):
            p.asserts((q_level <= i) | (q_count[i] <= depth),
                      "invariant: a queued band holds at most band_depth")
        p.asserts(~emitting | ((ev_count <= depth) & (index <= ev_count)),
                  "invariant: the emitted band holds at most band_depth, index within it")
        p.covers(events.level == 2, "two bands waiting")
        p.covers(emitting & write, "a band written while another is emitted")
        p.covers(wcount == depth, "a full band")
        p.covers(cand & admitted & ~dut.k_valid, "an overflow")
        p.covers(dut.stall, "bank-busy stall")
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
