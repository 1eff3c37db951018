"""Formal properties of ``hw/cells.py`` (``Cells``) and of its two queues.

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
  rows that can hold candidates); whenever ``n_rdy``, ``n_x``, ``n_y`` are the survivor after
  it, its band decided too. So the survivors reach the head in the order they came, each once
  and only once its band is decided, and no other kept candidate does; and the next survivor
  reaches the head within :data:`WAIT` cycles of its band's decision (6, which is reached:
  a survivor kept in the cycle before its band is decided goes through the block RAM queue's
  five cycles, the decision register and the head);
* **decision**: a keypoint leaves the decision register only once its band is decided, and the
  cell flag it reads then is the model's, final; the keypoint queue is never written when full
  (it never holds more than the frame's kept candidates, 6, and takes a write whenever it holds
  fewer than 9); at ``frame_done`` the filter holds no keypoint.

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
head queue (``_HeadQueue``) is registers: its words are proved to be the model's. The keypoint
queue (``hw/queue.py``'s ``BlockQueue``) keeps its words in two memories (the block RAM and
its small ``SyncFIFOBuffered``): the induction assumes that its ``r_data`` is the oldest word
written and not read (against a model queue kept from its ports), which
:class:`BlockQueueProof` proves on the queue alone with every input free (k-induction, the
memories' words read through :meth:`flow.Probe.memory_words`). Its counters (the RAM's count,
the reads in flight, the small queue's levels) are proved here too, with what the decision
register adds to them; :class:`HeadQueueProof` proves the head queue alone.
"""

from amaranth.hdl import Array, Cat, Const, Elaboratable, Fragment, Module, Mux, Signal
from amaranth.utils import ceil_log2

from orbacc.hw.cells import Cells, _HeadQueue
from orbacc.hw.queue import BUFFER, READ_STAGES, BlockQueue
from orbacc.model import OrbConfig

from .flow import Probe, Properties, elaborate

__all__ = ["CONFIG", "QUIET", "WAIT", "FLOW", "CellsQueue", "BlockQueueProof", "HeadQueueProof",
           "fifo_invariants", "block_queue_invariants"]

#: Small configuration: 4 cells by 4 bands per frame, 3 kept candidates per band, one engine
#: (an output queue of 6 beats for ``tb/formal/records.py``); a keypoint queue of 16
#: (``keypoint_queue_depth``): a block RAM queue of 12, the decision register, a head of 3.
CONFIG = OrbConfig(width=64, height=64, border=21, cell_size=16, angle_bins=4, band_capacity=3,
                   engines=1)

#: Cycles without a pop, past the candidate rows, that the contract puts before a frame end.
QUIET = 8

#: Cycles within which the next survivor reaches the head once its band is decided.
WAIT = 6

#: Cycles of free flow (the queue read whenever ``r_rdy``) within which every word of the
#: keypoint queue reaches its output, under the contract of :class:`CellsQueue`.
FLOW = 4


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


class _Stages:
    """Where the words of a ``BlockQueue`` are, oldest first: the small queue's read register
    (``ready``), the rest of the small queue (``level`` in all), the output register
    (``loaded``), the RAM's read latch (``latched``), the RAM (``stored``)."""

    def __init__(self, queue, probe):
        """``probe``: the :class:`flow.Probe` of the queue's own body."""
        self.queue = queue
        self.ram_depth = queue.depth - BUFFER + 1
        self.buffer = probe.submodule("buffer")
        self.inner = probe.subprobe("buffer")["inner_level"]
        self.ready = self.buffer.r_rdy
        self.level = self.buffer.level
        self.loaded, self.latched = probe["loaded"], probe["latched"]
        self.stored = probe["stored"]
        self.flight = self.level + self.loaded + self.latched   # words out of the RAM

    def free_flow(self, i):
        """Cycles until the word ``i`` places from the oldest is at ``r_data`` with ``r_rdy``,
        if the queue is read whenever ``r_rdy``: one word a cycle, and each word at least its
        stage's latency (read register 0, small queue 1, output register 2, latch 3, RAM 4 and
        one more per word ahead of it in the RAM)."""
        stage = Mux(i < self.ready, 0,
                    Mux(i < self.level, 1,
                        Mux(i < self.level + self.loaded, 2,
                            Mux(i < self.flight, 3, 4 + i - self.flight))))
        order = i + 1 - self.ready
        return Mux(order > stage, order, stage)


def block_queue_invariants(p, probe, name):
    """Invariants of the ``BlockQueue`` submodule ``name``: its counters, not its memories.
    Returns its :class:`_Stages`."""
    queue = probe.submodule(name)
    qp = probe.subprobe(name)
    fifo_invariants(p, qp, "buffer")
    s = _Stages(queue, qp)
    p.asserts(s.flight <= BUFFER,
              f"invariant: {name}: the small queue has room for the reads in flight")
    p.asserts(qp["room"] == BUFFER - s.flight,
              f"invariant: {name}: room counts the small queue's free words")
    p.asserts(~s.loaded | s.buffer.w_rdy, f"{name}: the small queue is never written when full")
    p.asserts(s.stored <= s.ram_depth, f"invariant: {name}: the RAM holds at most its depth")
    p.asserts((s.stored <= 1) | (s.flight >= BUFFER - 1),
              f"invariant: {name}: words wait in the RAM only behind a (nearly) full small queue")
    p.asserts(queue.level == s.stored + s.flight, f"{name}: level counts every word")
    p.asserts((qp["full"] == (queue.level == queue.depth))
              & (qp["almost_full"] == (queue.level == queue.depth - 1)),
              f"invariant: {name}: full and almost_full say where level stands")
    return s


class _ModelQueue:
    """A model queue of ``depth`` entries kept from a queue's ports (``push``, ``pop`` the
    handshakes): each entry a tuple of the ``values`` pushed (``(shape, value)`` pairs)."""

    def __init__(self, m, name, depth, push, pop, values):
        self.depth = depth
        self.level = Signal(range(depth + 1), name=f"{name}_level")
        self.fields = [[Signal(shape, name=f"{name}_{k}_{i}") for i in range(depth)]
                       for k, (shape, _value) in enumerate(values)]
        with m.If(pop):
            for i in range(depth - 1):
                m.d.sync += [f[i].eq(f[i + 1]) for f in self.fields]
        with m.If(push):
            for i in range(depth):
                with m.If(self.level - pop == i):
                    m.d.sync += [f[i].eq(value) for f, (_shape, value) in
                                 zip(self.fields, values)]
        m.d.sync += self.level.eq(self.level + push - pop)

    def entry(self, i, k=0):
        return self.fields[k][i]


class CellsQueue(Elaboratable):
    """Admission, decision and head of ``Cells`` under the top's contract (k-induction).

    ``false_property`` adds a deliberately false assertion: no kept keypoint is ever discarded
    at the decision (weak keypoints in a cell with a strong one are). ``wait`` and ``quiet``
    replace :data:`WAIT` and :data:`QUIET` (to show that one cycle less fails), and ``select``
    keeps only the assertions it accepts by name (:class:`flow.Properties`).
    """

    def __init__(self, config=CONFIG, false_property=False, wait=WAIT, quiet=QUIET,
                 select=None):
        self.config = config
        self.dut = Cells(config)
        self.false_property = false_property
        self.wait, self.quiet = wait, quiet
        self.select = select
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
        WAIT, QUIET = self.wait, self.quiet
        # The model compares each band's flags with its bank: every band of a frame needs a
        # bank of its own (4 bands, 4 banks here: banks are reused only across frames).
        assert bands <= nbanks
        first_row, end_row = c.border, c.height - c.border   # rows that can hold candidates
        # The frame's kept candidates: at most band_depth in each band that holds candidates.
        slots = (((end_row - 1) >> rows_log) - (first_row >> rows_log) + 1) * depth
        inner, probe = elaborate(dut)
        m.submodules.cells = inner
        p = Properties(m, select=self.select)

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
        survive_of, x_of, y_of = Array(survive), Array(ex), Array(ey)
        # The first survivor not yet popped, and the one after it.
        nxt = Signal(range(slots), name="spec_next")
        has_nxt = Signal(name="spec_has_next")
        for j in reversed(range(slots)):
            with m.If((j >= ptr) & (j < n) & survive[j]):
                m.d.comb += [nxt.eq(j), has_nxt.eq(1)]
        nxt2 = Signal(range(slots), name="spec_next2")
        has_nxt2 = Signal(name="spec_has_next2")
        for j in reversed(range(slots)):
            with m.If(has_nxt & (j > nxt) & (j < n) & survive[j]):
                m.d.comb += [nxt2.eq(j), has_nxt2.eq(1)]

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
        kq = probe.submodule("queue")
        kh = probe.submodule("head")
        hp = probe.subprobe("head")
        qs = block_queue_invariants(p, probe, "queue")
        taken = Signal(range(slots + 1), name="obs_taken")     # list entries taken from kq
        take = kq.r_en & kq.r_rdy
        with m.If(take):
            m.d.sync += taken.eq(taken + 1)
        d_valid, d_word = probe["decision_valid"], probe["decision_word"]
        d_decided, d_survive = probe["decided"], probe["survive"]
        d_index = Signal(range(slots + 1), name="obs_decision_index")
        m.d.comb += d_index.eq(taken - 1)
        # The keypoint queue's words (assumed to come out in order: BlockQueueProof) and the
        # list indices of the head queue's words (proved).
        mq = _ModelQueue(m, "model_queue", kq.depth, kq.w_en & kq.w_rdy, take,
                         [(len(kq.w_data), kq.w_data)])
        lq = mq.level
        h_push, h_pop = kh.w_en & kh.w_rdy, kh.r_en & kh.r_rdy
        mh = _ModelQueue(m, "model_head", 3, h_push, h_pop, [(range(slots), d_index)])
        lh = mh.level
        p.assumes(~kq.r_rdy | (kq.r_data == mq.entry(0)),
                  "queue contract: its r_data is the oldest word not read")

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
        p.asserts(~dut.n_rdy | (dut.k_rdy & has_nxt2 & decided(dut.c_row, y_of[nxt2])
                                & (dut.n_x == x_of[nxt2]) & (dut.n_y == y_of[nxt2])),
                  "head: n_* the survivor after it, its band decided")
        p.asserts(~dut.k_valid | kq.w_rdy, "queue: never written when full")
        p.asserts(~(d_valid & ~d_decided) | ~kh.w_en & ~probe["decision_leave"],
                  "decision: a keypoint leaves only once its band is decided")
        p.asserts(~d_valid | (d_survive == survive_of[d_index]),
                  "decision: the cell flag read is the model's")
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
        p.asserts(row_valid | (n == 0), "invariant: nothing kept before c_row is known")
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
            p.asserts(~(i < lq) | (mq.entry(i) == word[taken + i]),
                      "invariant: the queue's words are the kept ones not taken, in order")
        p.asserts(~d_valid | ((taken >= ptr + 1) & (d_word == word[d_index])),
                  "invariant: the decision holds the last one taken")
        # The keypoint queue is never backed up: with the decision register empty its read
        # register has just been loaded (so at most 4 words are out of the RAM, 1 in it).
        p.asserts(~(~d_valid & qs.ready) | ((qs.flight <= BUFFER - 1) & (qs.stored <= 1)),
                  "invariant: the queue's read register waits only for the decision register")
        p.asserts((lq == 0) | (qs.free_flow(lq - 1) <= FLOW),
                  f"invariant: every word of the queue is within {FLOW} cycles of its output")
        # The head queue: its registers hold the model's entries, oldest first.
        held = [hp[f"held{k}"] for k in range(3)]
        hwords = [hp[f"word{k}"] for k in range(3)]
        hi = [mh.entry(i) for i in range(3)]
        p.asserts(kh.level == lh, "invariant: the head's level is the model's")
        end = Signal(range(slots + 1), name="obs_decided_end")    # taken and past the decision
        m.d.comb += end.eq(taken - d_valid)
        for i in range(3):
            p.asserts(held[i] == (i < lh), "invariant: the head's words fill its first places")
            p.asserts(~(i < lh) | ((hwords[i] == word[hi[i]]) & (hi[i] >= ptr) & (hi[i] < end)
                                   & survive_of[hi[i]] & row_valid
                                   & decided(last_row, y_of[hi[i]])),
                      "invariant: the head's words are decided survivors past the decision")
            if i + 1 < 3:
                p.asserts(~(i + 1 < lh) | (hi[i] < hi[i + 1]),
                          "invariant: the head's words in the order kept")
        for j in range(slots):
            in_head = sum(((i < lh) & (hi[i] == j)).as_unsigned() for i in range(3))
            p.asserts(~((j >= ptr) & (j < end) & survive[j]) | (in_head != 0),
                      "invariant: every survivor past the decision, not popped, is in the head")

        # Bounded progress: the next survivor reaches the head within WAIT cycles of its band's
        # decision (the keypoints ahead of it are decided non-survivors, discarded one a cycle,
        # and the head holds nothing before it). ``remaining`` bounds the cycles still needed:
        # in the queue, its free flow to the queue's output, then the decision register and the
        # head; in the decision register, one.
        waiting = Signal(name="obs_waiting")
        wait = Signal(range(WAIT + 1), name="obs_wait")
        remaining = Signal(range(kq.depth + 8), name="obs_remaining")
        m.d.comb += [
            waiting.eq(has_nxt & decided(dut.c_row, y_of[nxt]) & ~dut.k_rdy),
            remaining.eq(Mux(nxt >= taken, 2 + qs.free_flow(nxt - taken),
                             Mux(d_valid & (nxt == d_index), 1, 0))),
        ]
        with m.If(waiting & (wait != WAIT)):
            m.d.sync += wait.eq(wait + 1)
        with m.Elif(~waiting):
            m.d.sync += wait.eq(0)
        p.asserts(~waiting | (wait < WAIT),
                  f"head: the next survivor reaches it within {WAIT} cycles of its band's decision")
        p.asserts(~waiting | (wait + remaining <= WAIT),
                  "invariant: the cycles the next survivor still needs to reach the head")
        # Draining: with no survivor left and the candidate stage past the candidates' rows,
        # the decision discards one keypoint a cycle; ``drain`` counts the cycles it needs
        # (the free flow of the queue's last word, then the decision register).
        drain = Signal(range(kq.depth + 8), name="obs_drain")
        m.d.comb += drain.eq(Mux(lq != 0, 2 + qs.free_flow(lq - 1), d_valid))
        p.asserts((quiet == 0) | ~row_valid | (last_row >= end_row),
                  "invariant: quiet cycles only past the candidates' rows")
        p.asserts(~((quiet != 0) & ~has_nxt) | (drain == 0) | (drain + quiet <= FLOW + 2),
                  "invariant: the last non-survivors drain during the quiet cycles")

        # -- reachability ------------------------------------------------------------------
        p.covers(cand & admit & ~dut.k_valid, "a band overflowing")
        p.covers(d_valid & ~d_decided & kq.r_rdy,
                 "a keypoint waiting in the decision register for its band, another behind it")
        p.covers(d_valid & d_decided & ~d_survive, "a weak keypoint discarded at the decision")
        p.covers(dut.k_rdy & ~dut.k_strong, "a weak survivor at the head")
        p.covers(dut.n_rdy, "two survivors at the head")
        p.covers(d_valid & d_decided & d_survive & ~kh.w_rdy,
                 "a survivor waiting for a full head")
        p.covers(kh.w_en & kh.w_rdy & dut.k_pop, "a survivor into the head as the head is popped")
        p.covers(waiting & (wait == WAIT - 1), f"a survivor reaching the head after {WAIT} cycles")
        p.covers(dut.frame_done & (ptr != 0), "a frame end after its survivors were popped")
        p.covers(cand & ~probe["adm_same"] & (Array(flags)[band(dut.c_y) % nbanks] != 0),
                 "a band's first candidate clears its bank")
        if self.false_property:
            # Deliberately false: the decision does discard (the flow must find it).
            p.asserts(~(d_valid & d_decided & ~d_survive),
                      "FALSE: no keypoint is discarded at the decision")
        self.names = p.names
        return m


def _cells_queues(config):
    """The keypoint queue and the head queue of an elaborated ``Cells``: their shapes."""
    probe = Probe(Fragment.get(Cells(config), None))
    return probe.submodule("queue"), probe.submodule("head")


def _queue_proof(m, queue, name, depth, width):
    """Elaborate ``queue`` (a FIFO with w/r handshakes) into ``m`` as submodule ``name``
    beside a model of the same queue: returns its probe, the properties and the model."""
    inner, probe = elaborate(queue)
    m.submodules[name] = inner
    push, pop = queue.w_en & queue.w_rdy, queue.r_en & queue.r_rdy
    return probe, Properties(m), _ModelQueue(m, "model", depth, push, pop, [(width, queue.w_data)])


class BlockQueueProof(Elaboratable):
    """The keypoint queue of ``Cells`` (``hw/queue.py``'s ``BlockQueue``, its width and depth)
    alone, every input free (``w_en``, ``w_data``, ``r_en``, reset), k-induction.

    Against a model queue of the whole words kept from its ports: ``level`` counts the words
    written and not read, ``r_rdy`` only with a word, and whenever ``r_rdy``, ``r_data`` is the
    oldest word (what :class:`CellsQueue` assumes of it); ``w_rdy`` exactly while the RAM has
    room, exactly while it holds fewer than ``depth`` words (its capacity is its depth), and its
    RAM is never full (no write goes where a read is); the small queue is never written
    when full. The invariants place every word: in the small queue's memory from its
    read pointer, in the output register, in the RAM's read latch, in the RAM from its read
    pointer (the memories' words are read through :meth:`flow.Probe.memory_words`).
    """

    def __init__(self, config=CONFIG, false_property=False):
        shape, _head = _cells_queues(config)
        self.depth = shape.depth
        self.queue = BlockQueue(shape.width, shape.depth)
        self.false_property = false_property
        self.names = {}

    @property
    def ports(self):
        return _ports(self.queue)

    def elaborate(self, platform):
        m = Module()
        q = self.queue
        probe, p, mq = _queue_proof(m, q, "queue", self.depth, q.width)
        entry = Array(mq.fields[0])
        s = _Stages(q, probe)
        fifo_invariants(p, probe, "buffer")
        n = s.ram_depth
        produce, consume = probe["produce"], probe["consume"]

        def wrap(value, size):
            """``value`` modulo ``size``, for ``value < 2 * size``."""
            return Mux(value >= size, value - size, value)

        p.asserts(q.level == mq.level, "queue: level counts the words written and not read")
        p.asserts(~q.r_rdy | (mq.level != 0), "queue: r_rdy only with a word")
        p.asserts(~q.r_rdy | (q.r_data == mq.entry(0)), "queue: r_data is the oldest word")
        p.asserts(s.stored < n, "queue: the RAM is never full, so no write goes where a read is")
        p.asserts(q.level <= self.depth, "queue: at most depth words")
        p.asserts(q.w_rdy == (q.level < self.depth),
                  "queue: writable exactly while it holds fewer than depth words")
        p.asserts(~s.loaded | s.buffer.w_rdy, "queue: the small queue is never written when full")
        # -- invariants: the counters ------------------------------------------------------------
        p.asserts(q.level == s.stored + s.flight, "invariant: level counts every word")
        p.asserts((probe["full"] == (q.level == self.depth))
                  & (probe["almost_full"] == (q.level == self.depth - 1)),
                  "invariant: full and almost_full say where level stands")
        p.asserts(s.flight <= BUFFER, "invariant: the small queue has room for the reads in flight")
        p.asserts(probe["room"] == BUFFER - s.flight,
                  "invariant: room counts the small queue's free words")
        p.asserts((s.stored <= n) & (produce < n) & (consume < n)
                  & (produce == wrap(consume + s.stored, n)),
                  "invariant: the RAM's pointers are its count apart")
        p.asserts((s.stored <= 1) | (s.flight >= BUFFER - 1),
                  "invariant: words wait in the RAM only behind a (nearly) full small queue")
        # -- invariants: where the words are, oldest first -------------------------------------
        bp = probe.subprobe("buffer")
        b_depth = s.buffer.depth - 1
        b_words = Array(bp.memory_words("storage"))
        b_produce, b_consume = bp["produce"], bp["consume"]
        p.asserts((b_produce < b_depth) & (b_consume < b_depth)
                  & (b_produce == wrap(b_consume + s.inner, b_depth)),
                  "invariant: the small queue's pointers are its count apart")
        for j in range(b_depth):
            p.asserts(~(j < s.inner) | (b_words[wrap(b_consume + j, b_depth)]
                                        == entry[s.ready + j]),
                      "invariant: the small queue's memory holds the words after its read register")
        p.asserts(~s.loaded | (probe["word"] == entry[s.level]),
                  "invariant: the output register holds the word after the small queue's")
        p.asserts(~s.latched | (probe["rd__data"] == entry[s.level + s.loaded]),
                  "invariant: the RAM's latch holds the word after the output register's")
        ram = Array(probe.memory_words("storage"))
        for j in range(n):
            p.asserts(~(j < s.stored) | (ram[wrap(consume + j, n)] == entry[s.flight + j]),
                      "invariant: the RAM holds the words after those out of it, from its read "
                      "pointer")
        p.covers(q.level == self.depth, "queue full (depth words)")
        p.covers(q.w_en & q.w_rdy & (s.stored == n - 1), "a write with the RAM holding depth - BUFFER words")
        if self.false_property:
            p.asserts(~q.r_rdy | (q.r_data == 0), "FALSE: the queue reads zeros")
        self.names = p.names
        return m


class HeadQueueProof(Elaboratable):
    """The head queue of ``Cells`` (``_HeadQueue``, its width) alone, every input free, against a
    model queue of its words (k-induction: its words are registers). ``level`` counts the words,
    ``w_rdy`` while it holds fewer than 3; ``r_data`` is the oldest word whenever ``r_rdy`` (from
    the cycle after its write), ``n_data`` the second oldest whenever ``n_rdy``."""

    def __init__(self, config=CONFIG, false_property=False, ahead=False):
        _queue, shape = _cells_queues(config)
        self.width = len(shape.w_data)
        self.queue = _HeadQueue(self.width, ahead=ahead)
        self.ahead = ahead
        self.false_property = false_property
        self.names = {}

    @property
    def ports(self):
        return _ports(self.queue)

    def elaborate(self, platform):
        m = Module()
        q = self.queue
        probe, p, mq = _queue_proof(m, q, "head", 3, self.width)
        push, pop = q.w_en & q.w_rdy, q.r_en & q.r_rdy
        level = mq.level
        p.asserts(q.level == level, "head queue: level counts the words written and not read")
        p.asserts(q.w_rdy == (level < 3), "head queue: w_rdy while it holds fewer than 3")
        p.asserts((q.r_rdy == (level >= 1)) & (~q.r_rdy | (q.r_data == mq.entry(0))),
                  "head queue: r_data is the oldest word, from the cycle after its write")
        p.asserts((q.n_rdy == (level >= 2)) & (~q.n_rdy | (q.n_data == mq.entry(1))),
                  "head queue: n_data is the second oldest word")
        p.asserts(~probe["held2"] | (probe["word2"] == mq.entry(2)),
                  "invariant: the third word is the third oldest")
        if self.ahead:
            # At four and eight lanes the start stage reads the next cycle's head and second.
            was = {}
            for n in ("r_rdy", "r_data", "n_rdy", "n_data"):
                was[n] = Signal.like(getattr(q, n), name=f"was_{n}_next")
                m.d.sync += was[n].eq(getattr(q, f"{n}_next"))
            p.asserts((q.r_rdy == was["r_rdy"]) & (~q.r_rdy | (q.r_data == was["r_data"])),
                      "head queue: r_data_next, r_rdy_next are the next cycle's r_data, r_rdy")
            p.asserts((q.n_rdy == was["n_rdy"]) & (~q.n_rdy | (q.n_data == was["n_data"])),
                      "head queue: n_data_next, n_rdy_next are the next cycle's n_data, n_rdy")
        p.covers(push & pop & (level == 2), "a write and a pop with two words")
        p.covers(level == 3, "head queue full")
        if self.false_property:
            p.asserts(~q.r_rdy | (q.r_data == 0), "FALSE: the queue reads zeros")
        self.names = p.names
        return m
