"""Formal properties of ``hw/cells.py`` (``Cells``): admission, decision, keypoint queue.

:class:`CellsQueue` wraps one ``Cells`` for :data:`CONFIG` (64 x 64, cells of 16, four bands
of 16 rows, ``band_capacity = 3`` so that a band fills within a few cycles; candidates lie in
rows 21 .. 42, bands 1 and 2, so a frame keeps at most 6) and keeps a model of the cell rule
built from the ports alone (``spec_*``): the cell flags of every band of the frame (set by its
strong candidates), the admission test, and the list of the frame's kept candidates in the
order they came. Under the top's contract (below) it proves:

* **admission**: a candidate is kept exactly when the model keeps it (admitted, that is strong
  or in a cell without an earlier strong candidate of its band, and its band holds fewer than
  ``band_depth``), so at most ``band_depth`` per band; every candidate is counted, and
  admitted = kept + overflow in every frame;
* **head** (the ports ``k_*``): whenever ``k_rdy``, the head is the first kept candidate after
  the last one popped that survives (strong, or its cell has no strong candidate in its band)
  and its band is decided (the candidate stage, ``c_row``, is past its last row or past the
  rows that can hold candidates). So the survivors reach the head in the order they came,
  each once and only once its band is decided, and no other kept candidate does; and the next
  survivor reaches the head within :data:`WAIT` cycles of its band's decision (5, which is
  reached: two non-survivors ahead of it);
* **decision**: the cell flag read at the decision is the model's, final; the keypoint queue is
  never written when full (its FIFO never holds more than ``band_depth`` keypoints: a band's
  keypoints wait in it until the band is decided, then move on into the decision register
  and the head; with the pops free, this rests on a frame keeping at most 6, 4 of which fit
  there); at ``frame_done`` the filter holds no keypoint.

Contract assumed (what ``OrbTop`` provides):

* ``frame_done`` comes without ``en`` (``VideoIn``, proved in ``tb/formal/video.py``, and the
  top registers both); ``k_pop`` only while ``k_rdy`` (the top pops the head when it starts
  or drops it);
* a candidate (``en & c_valid``) lies inside the border, and its position is the ``p_x, p_y``
  of the last ``en`` cycle before it, after the last ``frame_done`` (the top's candidate
  centre and the one behind it are a pair of registers that move with ``en``; the first beats
  after a frame end are flush positions, no candidates);
* within a frame ``c_row`` does not decrease, and a candidate's ``c_row`` is its ``c_y`` (in
  ``OrbTop`` both are the candidate stage's centre row): candidates come in raster order;
* a frame ends (``frame_done``) only once every survivor of the frame has been popped, and
  after :data:`QUIET` cycles without a pop and with ``c_row`` past the rows that hold
  candidates. In ``OrbTop`` the last start of a frame comes at least the flush (23 en-cycles
  here) before its end, and the candidate stage leaves row ``height - border`` some 20 rows
  before that; the quiet cycles let the decision discard the frame's last non-survivors.

Internal signals are read by name through :class:`flow.Probe` (no change to the design). The
induction assumes that the two FIFOs of ``Cells`` (``SyncFIFOBuffered``) return their entries
in the order they were written (a model queue of each, kept from the FIFO's ports, stands for
its memory, which no property can name); :class:`FifoContract` checks that on each FIFO alone
(BMC). Their counters (levels, read register) are proved, not assumed.
"""

from amaranth.hdl import Array, Cat, Const, Elaboratable, Fragment, Module, Mux, Signal
from amaranth.lib.fifo import SyncFIFOBuffered
from amaranth.utils import ceil_log2

from orbacc.hw.cells import Cells
from orbacc.model import OrbConfig

from .flow import Probe, Properties, elaborate

__all__ = ["CONFIG", "QUIET", "WAIT", "CellsQueue", "FifoContract", "fifo_invariants"]

#: Small configuration: 4 cells by 4 bands per frame, 3 kept candidates per band, one engine
#: (an output queue of 6 beats for ``tb/formal/records.py``).
CONFIG = OrbConfig(width=64, height=64, border=21, cell_size=16, angle_bins=4, band_capacity=3,
                   engines=1)

#: Cycles without a pop, past the candidate rows, that the contract puts before a frame end.
QUIET = 8

#: Cycles within which the next survivor reaches the head once its band is decided.
WAIT = 5


def _ports(component):
    return [value for _path, _member, value in component.signature.flatten(component)]


def fifo_invariants(p, probe, name):
    """Invariants of the ``SyncFIFOBuffered`` submodule ``name`` (its counters, not its memory):
    the entries of its memory within its depth, and the read register loaded unless the memory
    holds at most one entry. Returns the FIFO and its memory's level."""
    fifo = probe.submodule(name)
    inner = probe.subprobe(name)["inner_level"]
    p.asserts((inner <= fifo.depth - 1) & (fifo.level == inner + fifo.r_rdy),
              f"invariant: {name} holds at most its depth")
    p.asserts(fifo.r_rdy | (inner <= 1), f"invariant: {name} loads its read register")
    return fifo, inner


def _model_queue(m, fifo, name, extra=()):
    """A model queue of ``fifo``'s entries, kept from its ports: ``(entries, level)``; each
    ``(signal, value)`` of ``extra`` is a further field pushed and shifted with the entries."""
    entries = [Signal(fifo.width, name=f"{name}_{i}") for i in range(fifo.depth)]
    fields = [[Signal.like(sig, name=f"{sig.name}_{i}") for i in range(fifo.depth)]
              for sig, _value in extra]
    level = Signal(range(fifo.depth + 1), name=f"{name}_level")
    push = fifo.w_en & fifo.w_rdy
    pop = fifo.r_en & fifo.r_rdy
    with m.If(pop):
        for i in range(fifo.depth - 1):
            m.d.sync += entries[i].eq(entries[i + 1])
            m.d.sync += [f[i].eq(f[i + 1]) for f in fields]
    with m.If(push):
        for i in range(fifo.depth):
            with m.If(level - pop == i):
                m.d.sync += entries[i].eq(fifo.w_data)
                m.d.sync += [f[i].eq(value) for f, (_sig, value) in zip(fields, extra)]
    m.d.sync += level.eq(level + push - pop)
    return entries, level, fields


class CellsQueue(Elaboratable):
    """Admission, decision and head of ``Cells`` under the top's contract (k-induction).

    ``false_property`` adds a deliberately false assertion: no kept keypoint is ever discarded
    at the decision (weak keypoints in a cell with a strong one are).
    """

    def __init__(self, config=CONFIG, false_property=False):
        self.config = config
        self.dut = Cells(config)
        self.false_property = false_property
        self.names = {}

    @property
    def ports(self):
        return _ports(self.dut)

    def elaborate(self, platform):
        m = Module()
        c = self.config
        dut = self.dut
        depth = c.band_depth
        rows_log = ceil_log2(c.band_rows)
        cell_log = ceil_log2(c.cell_size)
        cells_x = -(-c.width // c.cell_size)
        bands = -(-c.height // c.band_rows)
        nbanks = c.flag_banks
        # The model compares each band's flags with its bank: every band of a frame needs a
        # bank of its own (4 bands, 4 banks here: banks are reused only across frames).
        assert bands <= nbanks
        first_row, end_row = c.border, c.height - c.border   # rows that can hold candidates
        # The frame's kept candidates: at most band_depth in each band that holds candidates.
        slots = (((end_row - 1) >> rows_log) - (first_row >> rows_log) + 1) * depth
        inner, probe = elaborate(dut)
        m.submodules.cells = inner
        p = Properties(m)

        def band(y):
            return y >> rows_log

        def cell(x):
            return x >> cell_log

        def decided(row, y):
            """The band of row ``y`` is decided once the candidate stage is at ``row``."""
            return (row > (y | (c.band_rows - 1))) | (row >= end_row)

        cand = dut.en & dut.c_valid

        # -- the contract of the top ------------------------------------------------------------
        p.assumes(~dut.frame_done | ~dut.en, "env: no en with frame_done")
        p.assumes(~dut.k_pop | dut.k_rdy, "env: a pop only of a head keypoint")
        p.assumes(~cand | ((dut.c_y >= first_row) & (dut.c_y < end_row)
                           & (dut.c_x >= c.border) & (dut.c_x < c.width - c.border)),
                  "env: candidates inside the border")
        # The position of the last en cycle's next beat (``p_x``, ``p_y``), in this frame.
        lp_valid = Signal(name="env_p_valid")
        lp_x = Signal.like(dut.p_x, name="env_p_x")
        lp_y = Signal.like(dut.p_y, name="env_p_y")
        with m.If(dut.en):
            m.d.sync += [lp_valid.eq(1), lp_x.eq(dut.p_x), lp_y.eq(dut.p_y)]
        p.assumes(~cand | (lp_valid & (dut.c_x == lp_x) & (dut.c_y == lp_y)),
                  "env: a candidate is at the position given a beat ahead")
        # c_row of the last cycle in this frame.
        row_valid = Signal(name="env_row_valid")
        last_row = Signal.like(dut.c_row, name="env_last_row")
        m.d.sync += [row_valid.eq(1), last_row.eq(dut.c_row)]
        p.assumes(~row_valid | (dut.c_row >= last_row), "env: c_row does not decrease in a frame")
        p.assumes(~cand | (dut.c_row == dut.c_y), "env: a candidate is on the row c_row")
        # Quiet cycles: no pop, the candidate stage past the candidates' rows.
        quiet = Signal(range(QUIET + 1), name="env_quiet")
        with m.If(dut.k_pop | (dut.c_row < end_row)):
            m.d.sync += quiet.eq(0)
        with m.Elif(quiet != QUIET):
            m.d.sync += quiet.eq(quiet + 1)

        # -- model of the cell rule ----------------------------------------------------------
        sflags = [Signal(cells_x, name=f"spec_flags_{b}") for b in range(bands)]
        seen = Signal(bands, name="spec_seen")            # bands with a candidate in the frame
        any_cand = Signal(name="spec_any")
        last_cy = Signal.like(dut.c_y, name="spec_last_cy")
        sflag_of = Array(sflags)

        def flag_at(x, y):
            return sflag_of[band(y)].bit_select(cell(x), 1)

        admit = Signal(name="spec_admitted")
        m.d.comb += admit.eq(dut.c_strong | ~flag_at(dut.c_x, dut.c_y))

        # The frame's kept candidates, in the order they came.
        ex = [Signal.like(dut.c_x, name=f"spec_x_{j}") for j in range(slots)]
        ey = [Signal.like(dut.c_y, name=f"spec_y_{j}") for j in range(slots)]
        es = [Signal.like(dut.c_score, name=f"spec_score_{j}") for j in range(slots)]
        est = [Signal(name=f"spec_strong_{j}") for j in range(slots)]
        word = Array(Cat(ex[j], ey[j], es[j], est[j]) for j in range(slots))
        n = Signal(range(slots + 1), name="spec_kept")
        ptr = Signal(range(slots + 1), name="spec_popped")   # after the last one popped
        count = [Signal(range(slots + 1), name=f"spec_band_kept_{b}") for b in range(bands)]
        for b in range(bands):
            m.d.comb += count[b].eq(sum(((j < n) & (band(ey[j]) == b)).as_unsigned()
                                        for j in range(slots)))
        count_of = Array(count)
        keep = Signal(name="spec_keep")
        m.d.comb += keep.eq(cand & admit & (count_of[band(dut.c_y)] < depth))

        survive = [Signal(name=f"spec_survives_{j}") for j in range(slots)]
        for j in range(slots):
            m.d.comb += survive[j].eq(est[j] | ~flag_at(ex[j], ey[j]))
        survive_of, y_of = Array(survive), Array(ey)
        # The first survivor not yet popped.
        nxt = Signal(range(slots), name="spec_next")
        has_nxt = Signal(name="spec_has_next")
        for j in reversed(range(slots)):
            with m.If((j >= ptr) & (j < n) & survive[j]):
                m.d.comb += [nxt.eq(j), has_nxt.eq(1)]

        with m.If(cand):
            m.d.sync += [any_cand.eq(1), last_cy.eq(dut.c_y)]
            for b in range(bands):
                with m.If(band(dut.c_y) == b):
                    m.d.sync += seen[b].eq(1)
                    with m.If(dut.c_strong):
                        bit = (Const(1, cells_x) << cell(dut.c_x))[:cells_x]
                        m.d.sync += sflags[b].eq(sflags[b] | bit)
        with m.If(dut.k_valid):
            for j in range(slots):
                with m.If(n == j):
                    m.d.sync += [ex[j].eq(dut.c_x), ey[j].eq(dut.c_y), es[j].eq(dut.c_score),
                                 est[j].eq(dut.c_strong)]
            m.d.sync += n.eq(n + 1)
        with m.If(dut.k_pop):
            m.d.sync += ptr.eq(nxt + 1)
        n_cand = Signal(8, name="spec_candidates")
        n_adm = Signal(8, name="spec_admitted_count")
        m.d.sync += [n_cand.eq(n_cand + cand), n_adm.eq(n_adm + (cand & admit))]

        p.assumes(~dut.frame_done | (~has_nxt & (quiet == QUIET)),
                  "env: a frame ends once its survivors are popped, after quiet cycles")

        # -- the design's queue, decision register and head, tied to the model ---------------
        kq, kq_inner = fifo_invariants(p, probe, "queue")
        kh, _ = fifo_invariants(p, probe, "head")
        taken = Signal(range(slots + 1), name="obs_taken")     # list entries taken from kq
        take = kq.r_en & kq.r_rdy
        with m.If(take):
            m.d.sync += taken.eq(taken + 1)
        d_valid, d_word = probe["decision_valid"], probe["decision_word"]
        d_index = Signal(range(slots + 1), name="obs_decision_index")
        m.d.comb += d_index.eq(taken - 1)
        sq, lq, _ = _model_queue(m, kq, "model_queue")
        sh, lh, (hi,) = _model_queue(m, kh, "model_head",
                                     [(Signal(range(slots), name="model_head_index"), d_index)])
        for fifo, entries, name in ((kq, sq, "queue"), (kh, sh, "head")):
            p.assumes(~fifo.r_rdy | (fifo.r_data == entries[0]),
                      f"{name} FIFO contract: its head is the oldest entry")

        with m.If(dut.frame_done):
            m.d.sync += [any_cand.eq(0), seen.eq(0), n.eq(0), ptr.eq(0), taken.eq(0),
                         n_cand.eq(0), n_adm.eq(0), lp_valid.eq(0), row_valid.eq(0)]
            m.d.sync += [s.eq(0) for s in sflags]

        # -- properties --------------------------------------------------------------------
        p.asserts(dut.k_valid == keep, "admission: kept exactly as the cell rule keeps")
        for b in range(bands):
            p.asserts(count[b] <= depth, "admission: at most band_depth kept per band")
        p.asserts(~dut.k_valid | (n < slots), "admission: the frame's kept candidates fit")
        p.asserts(dut.candidates[:8] == n_cand, "admission: every candidate counted")
        p.asserts((dut.overflow + n)[:8] == n_adm, "admission: admitted = kept + overflow")
        p.asserts(dut.peak_band <= depth, "peak_band at most band_depth")
        p.asserts(dut.peak_queue <= c.keypoint_queue_depth,
                  "peak_queue at most keypoint_queue_depth")
        head = Cat(dut.k_x, dut.k_y, dut.k_score, dut.k_strong)
        p.asserts(~dut.k_rdy | (has_nxt & decided(dut.c_row, y_of[nxt])
                                & (head == word[nxt])),
                  "head: the next survivor in the order kept, its band decided")
        p.asserts(~dut.k_valid | kq.w_rdy, "queue: never written when full")
        p.asserts(kq.level <= depth, "queue: at most band_depth keypoints")
        p.asserts(~d_valid | (probe["survive"] == survive_of[d_index]),
                  "decision: the cell flag read is the model's (final)")
        p.asserts(~dut.frame_done | ((kq.level == 0) & ~d_valid & (kh.level == 0)),
                  "frame_done: the filter holds no keypoint")

        # -- invariants (make the above inductive) ------------------------------------------
        adm_open, adm_band = probe["adm_open"], probe["adm_band"]
        adm_count, c_flag = probe["adm_count"], probe["c_flag"]
        flags = [probe[f"flags_{i}"] for i in range(nbanks)]
        p.asserts(adm_open == any_cand, "invariant: a band is open once a candidate came")
        p.asserts(~any_cand | ((adm_band == band(last_cy)) & (adm_count == count_of[adm_band])
                               & row_valid & (last_row >= last_cy) & seen.bit_select(adm_band, 1)),
                  "invariant: the open band is the last candidate's, adm_count its kept")
        for b in range(bands):
            p.asserts(~seen[b] | (any_cand & (b <= band(last_cy))
                                  & (flags[b % nbanks] == sflags[b])),
                      "invariant: the flags of a band with candidates are the model's")
            p.asserts(seen[b] | (sflags[b] == 0), "invariant: no flag in a band not seen")
        p.asserts(~(lp_valid & (~any_cand | (band(lp_y) >= band(last_cy))))
                  | (c_flag == flag_at(lp_x, lp_y)),
                  "invariant: c_flag is the model's flag of the position a beat ahead")
        p.asserts((n == 0) | any_cand, "invariant: kept candidates only after a candidate")
        for j in range(slots):
            in_list = j < n
            p.asserts(~in_list | ((ey[j] >= first_row) & (ey[j] < end_row) & (ey[j] <= last_cy)
                                  & seen.bit_select(band(ey[j]), 1)),
                      "invariant: kept candidates are candidates up to the last one, in seen bands")
            if j + 1 < slots:
                p.asserts(~(j + 1 < n) | (ey[j] <= ey[j + 1]),
                          "invariant: kept candidates in raster order")
        p.asserts((ptr <= taken) & (taken <= n) & (n <= slots),
                  "invariant: popped <= taken <= kept <= slots")
        p.asserts(lq == n - taken, "invariant: the queue holds the kept ones not taken")
        p.asserts(kq.level == lq, "invariant: the queue's level is the model's")
        for i in range(kq.depth):
            p.asserts(~(i < lq) | (sq[i] == word[taken + i]),
                      "invariant: the queue's entries are the kept ones not taken, in order")
        p.asserts(~d_valid | ((taken >= ptr + 1) & (d_word == word[d_index])
                              & row_valid & decided(last_row, y_of[d_index])),
                  "invariant: the decision holds the last one taken, its band decided")
        p.asserts(kh.level == lh, "invariant: the head's level is the model's")
        end = Signal(range(slots + 1), name="obs_decided_end")    # taken and past the decision
        m.d.comb += end.eq(taken - d_valid)
        for i in range(kh.depth):
            p.asserts(~(i < lh) | ((sh[i] == word[hi[i]]) & (hi[i] >= ptr) & (hi[i] < end)
                                   & survive_of[hi[i]] & row_valid
                                   & decided(last_row, y_of[hi[i]])),
                      "invariant: the head's entries are decided survivors past the decision")
            if i + 1 < kh.depth:
                p.asserts(~(i + 1 < lh) | (hi[i] < hi[i + 1]),
                          "invariant: the head's entries in the order kept")
        for j in range(slots):
            in_head = sum(((i < lh) & (hi[i] == j)).as_unsigned() for i in range(kh.depth))
            p.asserts(~((j >= ptr) & (j < end) & survive[j]) | (in_head != 0),
                      "invariant: every survivor past the decision, not popped, is in the head")
        # Draining: with no survivor left and the candidate stage past the candidates' rows,
        # the decision discards one keypoint a cycle; ``drain`` counts the cycles it needs.
        drain = Signal(range(kq.depth + 3), name="obs_drain")
        m.d.comb += drain.eq(Mux(kq_inner != 0, kq_inner + 2, Mux(kq.r_rdy, 2, d_valid)))
        p.asserts(~((quiet != 0) & ~has_nxt) | (drain == 0) | (drain + quiet <= depth + 2),
                  "invariant: the last non-survivors drain during the quiet cycles")

        # Bounded progress: the next survivor reaches the head within WAIT cycles of its band's
        # decision (the keypoints ahead of it are decided non-survivors, discarded one a cycle,
        # and the head holds nothing before it). ``remaining`` bounds the cycles still needed:
        # one per keypoint from it to the queue's head, one more while the queue's read
        # register loads, then the decision register and the head's read register.
        waiting = Signal(name="obs_waiting")
        wait = Signal(range(WAIT + 1), name="obs_wait")
        remaining = Signal(range(kq.depth + 4), name="obs_remaining")
        m.d.comb += [
            waiting.eq(has_nxt & decided(dut.c_row, y_of[nxt]) & ~dut.k_rdy),
            remaining.eq(Mux(nxt >= taken, nxt - taken + 3 + ~kq.r_rdy,
                             Mux(d_valid & (nxt == d_index), 2, 1))),
        ]
        with m.If(waiting & (wait != WAIT)):
            m.d.sync += wait.eq(wait + 1)
        with m.Elif(~waiting):
            m.d.sync += wait.eq(0)
        p.asserts(~waiting | (wait < WAIT),
                  f"head: the next survivor reaches it within {WAIT} cycles of its band's decision")
        p.asserts(~waiting | (wait + remaining <= WAIT),
                  "invariant: the cycles the next survivor still needs to reach the head")

        # -- reachability ------------------------------------------------------------------
        p.covers(cand & admit & ~dut.k_valid, "a band overflowing")
        p.covers(d_valid & ~probe["survive"], "a weak keypoint discarded at the decision")
        p.covers(dut.k_rdy & ~dut.k_strong, "a weak survivor at the head")
        p.covers(d_valid & probe["survive"] & ~kh.w_rdy, "a survivor waiting for a full head")
        p.covers(dut.frame_done & (ptr != 0), "a frame end after its survivors were popped")
        p.covers(cand & ~probe["adm_same"] & (Array(flags)[band(dut.c_y) % nbanks] != 0),
                 "a band's first candidate clears its bank")
        if self.false_property:
            # Deliberately false: the decision does discard (the flow must find it).
            p.asserts(~(d_valid & ~probe["survive"]),
                      "FALSE: no keypoint is discarded at the decision")
        self.names = p.names
        return m


class FifoContract(Elaboratable):
    """The contract :class:`CellsQueue` assumes of the FIFO ``name`` of ``Cells``, on a FIFO of
    its width and depth alone.

    Every input free (``w_en``, ``w_data``, ``r_en``, reset): whenever ``r_rdy``, ``r_data``
    is the oldest entry written and not read, against a model queue of the whole entries (and
    ``level`` counts them). The FIFO's memory can not be named in a property, so this is BMC.
    """

    def __init__(self, name="queue", config=CONFIG, false_property=False):
        # The FIFO's shape, read off an elaborated Cells.
        shape = Probe(Fragment.get(Cells(config), None)).submodule(name)
        self.depth = shape.depth
        self.fifo = SyncFIFOBuffered(width=shape.width, depth=shape.depth)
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
        entries, level, _ = _model_queue(m, f, "model")
        p.asserts(f.level == level, "FIFO: level counts the entries")
        p.asserts(~f.r_rdy | ((level > 0) & (f.r_data == entries[0])),
                  "FIFO: r_data is the oldest entry")
        p.covers(level == self.depth, "FIFO full")
        if self.false_property:
            p.asserts(~f.r_rdy | (f.r_data == 0), "FALSE: the FIFO reads zeros")
        self.names = p.names
        return m
