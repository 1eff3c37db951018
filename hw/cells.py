"""Dual-threshold cell filter and the queue of surviving keypoints (the hardware of ``model/cells.py``).

Candidates come from NMS in raster order; the survivors leave in raster order, each only once
its band has been decided, so that the descriptor engines describe nothing that the cell rule
throws away and no record waits for a decision.

* **Admission** (NMS time, ``c_*``): per band, cell flags "a strong candidate has gone by"
  decide admission exactly as ``model.cells`` does; admitted candidates are kept while the
  band has fewer than ``band_depth`` of them and go into the keypoint queue, the rest are
  counted as overflow. A band's flags are cleared by its first candidate; ``flag_banks``
  bands keep theirs at once (bank = band modulo ``flag_banks``).
* **Decision**: the queue's oldest keypoint waits in a register until the candidate stage has
  passed the last row of its band (``c_row`` beyond it, or beyond the last row that can hold
  a candidate); then its cell's flag, now final, is read: a survivor (strong, or its cell has
  no strong candidate) goes on into the head queue, the others are discarded.
  The top's timing (``orbacc.model.timing.describe_delay``) makes every start come
  ``DECISION_MARGIN`` en-cycles after its band's decision.
* **Head** (``k_*``): the oldest survivor, for the start stage, which pops it (``k_pop``)
  when it starts or is dropped.

The queue is a block RAM queue read through the RAM's output register (``hw/queue.py``), the
decision register and a three-entry queue of registers whose first two entries the start
stage reads, so that the decision and the start test read flip-flops; together they hold
``keypoint_queue_depth`` keypoints.
"""

from amaranth.hdl import Array, Cat, Const, Module, Mux, Signal, signed
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out
from amaranth.utils import ceil_log2

from orbacc.model.config import OrbConfig

from orbacc.model.timing import timing

from .queue import BlockQueue

__all__ = ["Cells"]


class _HeadQueue(wiring.Component):
    """Three words in registers, oldest first: ``r_data`` the oldest, ``n_data`` the next.

    A word written in cycle n can be read from cycle n + 1; ``w_rdy`` is low while three are
    held, whether or not one is taken in the same cycle.
    """

    def __init__(self, width, *, ahead=False):
        self._width = width
        self._ahead = ahead
        super().__init__({
            "w_data": In(width), "w_en": In(1), "w_rdy": Out(1),
            "r_data": Out(width), "r_rdy": Out(1), "r_en": In(1),
            "n_data": Out(width), "n_rdy": Out(1), "level": Out(range(4)),
            # With ``ahead``: what r_data, r_rdy, n_data and n_rdy become at this clock edge.
            **({"r_data_next": Out(width), "r_rdy_next": Out(1),
                "n_data_next": Out(width), "n_rdy_next": Out(1)} if ahead else {}),
        })

    def elaborate(self, platform):
        m = Module()
        words = [Signal(self._width, name=f"word{k}", reset_less=True) for k in range(3)]
        held = [Signal(name=f"held{k}") for k in range(3)]
        pop = self.r_en & held[0]
        write = self.w_en & self.w_rdy
        m.d.comb += [self.w_rdy.eq(~held[2]), self.r_data.eq(words[0]), self.r_rdy.eq(held[0]),
                     self.n_data.eq(words[1]), self.n_rdy.eq(held[1]),
                     self.level.eq(held[0] + held[1] + held[2])]
        # After a pop the words move up a place; a written word takes the first free place.
        for k in range(3):
            stay = Mux(pop, held[k + 1] if k < 2 else 0, held[k])
            keep = Mux(pop, words[k + 1] if k < 2 else words[k], words[k])
            free_before = ~stay & (Const(1) if k == 0 else Mux(pop, held[k], held[k - 1]))
            with m.If(write & free_before):
                m.d.sync += [words[k].eq(self.w_data), held[k].eq(1)]
            with m.Else():
                m.d.sync += [words[k].eq(keep), held[k].eq(stay)]
            if self._ahead and k < 2:
                data, rdy = ((self.r_data_next, self.r_rdy_next) if k == 0 else
                             (self.n_data_next, self.n_rdy_next))
                m.d.comb += [data.eq(Mux(write & free_before, self.w_data, keep)),
                             rdy.eq((write & free_before) | stay)]
        return m


class Cells(wiring.Component):
    """Cell filter and keypoint queue.

    Members
    -------
    en : In(1)
        The pixel pipeline advances.
    c_valid, c_x, c_y, c_score, c_strong : In
        A candidate (NMS survivor inside the border) this beat.
        At four and eight lanes (P) ``c_valid``, ``c_score`` and ``c_strong`` have a lane
        each (lane 0 at ``c_x``, the beat's left column): the beat's candidates, admitted in
        column order as if they came one at a time. The queue then holds a word per beat,
        and the decision passes its survivors to the head one a cycle.
    c_row : In(signed)
        Row of the candidate stage's centre, candidate or not: the bands above it are decided.
    p_x, p_y : In
        The position ``c_x``, ``c_y`` take in the next ``en`` cycle (the candidate stage's
        next beat): its cell flag is looked up a beat ahead, so that the admission test starts
        at a register.
    frame_done : In(1)
        The frame is over: its counts are read (``candidates``, ``overflow``) and cleared.
    k_valid : Out(1)
        The candidate is kept (comb, valid with ``en``).
    k_rdy, k_x, k_y, k_score, k_strong : Out
        The oldest surviving keypoint not yet started.
    n_rdy, n_x, n_y : Out
        The one after it (the top computes its stall a cycle ahead, across a pop).
    a_rdy, a_x, a_y, b_rdy, b_x, b_y : Out, only at four and eight lanes
        The head and the one after it as they will be in the next cycle, after this cycle's
        pop and write (comb): keypoints of one beat start in consecutive cycles, so the
        keypoint written now may start in the next.
    k_pop : In(1)
        It started or was dropped.
    candidates, overflow : Out(32)
        Candidates and admitted candidates not kept, since the frame began.
    peak_queue, peak_band : Out
        Most keypoints in the queue (admitted, not yet started or discarded) and most kept
        candidates of one band, since reset.
    """

    def __init__(self, config):
        if not isinstance(config, OrbConfig):
            raise TypeError(f"Configuration must be an OrbConfig, not {config!r}")
        config.require_exact("the cell filter")
        self._config = config
        c = config
        # At four and eight lanes a beat holds up to P / 2 candidates (NMS keeps no two
        # neighbours): the filter takes the beat's lanes at once.
        self._slots = slots = c.pixels_per_clock if c.pixels_per_clock >= 4 else 1
        row_bits = signed(max(c.x_bits, c.y_bits) + 3)
        wide = {} if slots == 1 else {
            "c_valid":     In(slots),
            "c_score":     In(data.ArrayLayout(c.score_bits, slots)),
            "c_strong":    In(slots),
            "a_rdy":       Out(1),
            "a_x":         Out(c.x_bits),
            "a_y":         Out(c.y_bits),
            "b_rdy":       Out(1),
            "b_x":         Out(c.x_bits),
            "b_y":         Out(c.y_bits),
        }
        super().__init__({
            "en":          In(1),
            "c_valid":     In(1),
            "c_x":         In(c.x_bits),
            "c_y":         In(c.y_bits),
            "c_score":     In(c.score_bits),
            "c_strong":    In(1),
            "c_row":       In(row_bits),
            "p_x":         In(c.x_bits),
            "p_y":         In(c.y_bits),
            "frame_done":  In(1),
            "k_valid":     Out(1),
            "k_rdy":       Out(1),
            "k_x":         Out(c.x_bits),
            "k_y":         Out(c.y_bits),
            "k_score":     Out(c.score_bits),
            "k_strong":    Out(1),
            "k_pop":       In(1),
            "n_rdy":       Out(1),
            "n_x":         Out(c.x_bits),
            "n_y":         Out(c.y_bits),
            "candidates":  Out(32),
            "overflow":    Out(32),
            "peak_queue":  Out(range(c.keypoint_queue_depth + 1)),
            "peak_band":   Out(range(c.band_depth + 1)),
            **wide,
        })

    @property
    def config(self):
        return self._config

    def elaborate(self, platform):
        m = Module()
        c = self._config
        depth = c.band_depth
        rows_log = ceil_log2(c.band_rows)
        cell_log = ceil_log2(c.cell_size) if c.cell_size else None
        cells_x = -(-c.width // c.cell_size) if c.cell_size else 1
        nbanks = c.flag_banks
        bank_bits = max(1, ceil_log2(nbanks))

        def cell_of(x):
            return x >> cell_log if cell_log is not None else Const(0)

        def bank_of(y):
            return (y >> rows_log)[:bank_bits] if nbanks > 1 else Const(0, 1)

        flags = Array(Signal(cells_x, name=f"flags_{i}") for i in range(nbanks))

        # -- admission -------------------------------------------------------------------------
        c_band = Signal(c.y_bits, name="c_band")
        c_bank = Signal(bank_bits, name="c_bank")
        # At least one bit: with one cell per row (cell_size 0) a zero-width signal would be
        # emitted as "wire [-1:0]", which Verilator's lint rejects (ASCRANGE).
        c_cell = Signal(max(1, ceil_log2(cells_x)), name="c_cell")
        # The flag of the candidate's cell, as the flags stand when the candidate is tested:
        # looked up when it enters the candidate stage (see "cell flag, a beat ahead" below).
        c_flag = Signal(name="c_flag")
        # At four and eight lanes: the first lane in the next cell when the beat crosses one.
        slots = self._slots
        split = slots
        if slots > 1:
            split = (timing(c)["candidate_offset"] % slots) or slots
        if split < slots:
            c_cell_b = Signal.like(c_cell, name="c_cell_b")
            c_cross = Signal(name="c_cross")
            c_flag_b = Signal(name="c_flag_b")
        admitted = Signal(name="admitted")
        adm_band = Signal(c.y_bits, name="adm_band")
        adm_open = Signal(name="adm_open")
        adm_count = Signal(range(depth + 1), name="adm_count")
        adm_now = Signal.like(adm_count, name="adm_now")
        adm_after = Signal.like(adm_count, name="adm_after")
        adm_same = Signal(name="adm_same")
        m.d.comb += [
            c_band.eq(self.c_y >> rows_log),
            c_bank.eq(bank_of(self.c_y)),
            c_cell.eq(cell_of(self.c_x)),
            adm_same.eq(adm_open & (adm_band == c_band)),
            adm_now.eq(Mux(adm_same, adm_count, 0)),
        ]
        cell_bit = (Const(1, cells_x) << c_cell)[:cells_x]
        if slots == 1:
            any_valid, any_strong = self.c_valid, self.c_strong
            m.d.comb += [
                admitted.eq(self.c_strong | ~c_flag),
                # The count after a kept candidate, from registers alone, so that the admission
                # test ends in a multiplexer rather than in an incrementer's carry chain.
                adm_after.eq(Mux(adm_same, adm_count + 1, 1)),
                self.k_valid.eq(self.en & self.c_valid & admitted
                                & ~(adm_same & (adm_count >= depth))),
            ]
            n_candidates, n_overflow = 1, admitted & ~self.k_valid
            kept = None
        else:
            # The lanes of a beat in column order: a lane is admitted when it is strong or no
            # strong candidate of its cell came before it (in earlier beats: the cell's flag as
            # looked up a beat ahead; in this one: a lane to its left in the same cell), and
            # kept while the band has room. The beat's centres need not start at a multiple
            # of P (the candidate stage's centre offset), so lanes ``split ..`` may lie in the
            # next cell (``c_cross``): cell B, whose flag is looked up too.
            any_valid = Signal(name="c_any")
            any_strong = Signal(name="c_any_strong")
            strong_at = [self.c_valid[j] & self.c_strong[j] for j in range(slots)]
            m.d.comb += [any_valid.eq(self.c_valid.any()), any_strong.eq(Cat(strong_at).any())]
            if split < slots:
                m.d.comb += [c_cell_b.eq(cell_of(self.c_x + split)),
                             c_cross.eq(c_cell_b != c_cell)]
            admits, kept = [], []
            for j in range(slots):
                if j < split:
                    flag = c_flag | Cat(strong_at[:j]).any() if j else c_flag
                else:
                    same = Cat(strong_at[split:j]).any() if j > split else Const(0)
                    flag = c_flag_b | same | (~c_cross & Cat(strong_at[:split]).any())
                adm = Signal(name=f"admitted{j}")
                m.d.comb += adm.eq(self.c_valid[j] & (self.c_strong[j] | ~flag))
                rank = sum((admits[i] for i in range(j)), Const(0, range(slots + 1)))
                keep = Signal(name=f"kept{j}")
                m.d.comb += keep.eq(adm & (adm_now + rank < depth))
                admits.append(adm)
                kept.append(keep)
            n_kept = Signal(range(slots + 1), name="c_kept")
            n_adm = Signal(range(slots + 1), name="c_admitted")
            n_candidates = Signal(range(slots + 1), name="c_count")
            m.d.comb += [n_kept.eq(sum(kept)), n_adm.eq(sum(admits)),
                         n_candidates.eq(sum(self.c_valid[j] for j in range(slots))),
                         admitted.eq(Cat(admits).any()),
                         adm_after.eq(adm_now + n_kept),
                         self.k_valid.eq(self.en & Cat(kept).any())]
            n_overflow = n_adm - n_kept
        with m.If(self.en & any_valid):
            m.d.sync += [self.candidates.eq(self.candidates + n_candidates), adm_band.eq(c_band),
                         adm_open.eq(1), adm_count.eq(Mux(self.k_valid, adm_after, adm_now))]
            # The first candidate of a band clears the flags its bank held for an older band.
            if split < slots:
                strong_a = Cat(strong_at[:split]).any()
                strong_b = Cat(strong_at[split:]).any()
                bits = (Mux(strong_a, cell_bit, 0)
                        | Mux(strong_b, (Const(1, cells_x) << c_cell_b)[:cells_x], 0))
            else:
                bits = Mux(any_strong, cell_bit, 0)
            with m.If(~adm_same):
                m.d.sync += flags[c_bank].eq(bits)
            with m.Elif(any_strong):
                m.d.sync += flags[c_bank].eq(flags[c_bank] | bits)
            if slots == 1:
                with m.If(n_overflow):
                    m.d.sync += self.overflow.eq(self.overflow + 1)
            else:
                m.d.sync += self.overflow.eq(self.overflow + n_overflow)
        with m.If(self.k_valid & (adm_after > self.peak_band)):
            m.d.sync += self.peak_band.eq(adm_after)
        with m.If(self.frame_done):
            m.d.sync += [adm_open.eq(0), self.candidates.eq(0), self.overflow.eq(0)]

        # -- cell flag, a beat ahead -------------------------------------------------------------
        # In each ``en`` cycle the flag of the next candidate's cell is read into ``c_flag`` as
        # it will stand after this cycle: its own band's bank, with this candidate's bit if it
        # is strong and in the same cell, and nothing if that band is not open (its bank still
        # holds an older band's flags, which its first candidate clears). While the pipeline
        # holds, the flags do not change.
        p_band = Signal(c.y_bits, name="p_band")
        p_cell = Signal.like(c_cell, name="p_cell")
        p_flag = Signal(name="p_flag")
        m.d.comb += [p_band.eq(self.p_y >> rows_log), p_cell.eq(cell_of(self.p_x)),
                     p_flag.eq(flags[bank_of(self.p_y)].bit_select(p_cell, 1))]
        looks = [(c_flag, p_cell, p_flag)]
        if split < slots:
            p_cell_b = Signal.like(c_cell, name="p_cell_b")
            p_flag_b = Signal(name="p_flag_b")
            m.d.comb += [p_cell_b.eq(cell_of(self.p_x + split)),
                         p_flag_b.eq(flags[bank_of(self.p_y)].bit_select(p_cell_b, 1))]
            looks.append((c_flag_b, p_cell_b, p_flag_b))
        for reg, cell, flag in looks:
            with m.If(self.en & any_valid):
                p_same = p_band == c_band
                if split < slots:
                    p_set = ((strong_a & (cell == c_cell)) | (strong_b & (cell == c_cell_b)))
                else:
                    p_set = any_strong & (cell == c_cell)
                m.d.sync += reg.eq(p_same & ((adm_same & flag) | p_set))
            with m.Elif(self.en):
                m.d.sync += reg.eq(adm_open & (p_band == adm_band) & flag)

        # -- keypoint queue and decision ---------------------------------------------------------
        fields = [c.x_bits, c.y_bits, c.score_bits, 1]
        width = sum(fields)
        # At four and eight lanes a word is a beat: its column, row and each lane's kept flag,
        # score and strong flag.
        lane_fields = [1, c.score_bits, 1]
        q_width = width if slots == 1 else c.x_bits + c.y_bits + slots * sum(lane_fields)
        assert c.keypoint_queue_depth >= 6
        m.submodules.queue = kq = BlockQueue(q_width, c.keypoint_queue_depth - 4)
        kh = _HeadQueue(width, ahead=slots > 1)
        m.submodules.head = kh
        m.d.comb += kq.w_en.eq(self.k_valid)
        if slots == 1:
            m.d.comb += kq.w_data.eq(Cat(self.c_x, self.c_y, self.c_score, self.c_strong))
        else:
            m.d.comb += kq.w_data.eq(Cat(self.c_x, self.c_y,
                                         *(Cat(kept[j], self.c_score[j], self.c_strong[j])
                                           for j in range(slots))))

        def unpack(word, fields=fields):
            out, lo = [], 0
            for f in fields:
                out.append(word[lo:lo + f])
                lo += f
            return out

        # The queue's oldest keypoint moves into the decision register as soon as that is free
        # (the block RAM's output goes into a register, not into logic); it leaves once the
        # candidate stage has left the last row of its band, or the last row that can hold a
        # candidate, and its cell's flag, now final, says whether it goes on into the head.
        # At four and eight lanes the register holds a beat's word, whose survivors go into the
        # head one a cycle, from the left (``d_done``: those gone already).
        d_valid = Signal(name="decision_valid")
        d_word = Signal(q_width, name="decision_word")
        decided = Signal(name="decided")
        band_last = Signal(c.y_bits, name="decision_band_last")
        survive = Signal(name="survive")
        leave = Signal(name="decision_leave")
        take = Signal(name="decision_take")
        if slots == 1:
            d_x, d_y, d_score, d_strong = unpack(d_word)
            m.d.comb += [
                survive.eq(d_strong | ~flags[bank_of(d_y)].bit_select(cell_of(d_x), 1)),
                leave.eq(d_valid & decided & (~survive | kh.w_rdy)),
                kh.w_en.eq(d_valid & decided & survive),
                kh.w_data.eq(d_word),
            ]
        else:
            d_x, d_y = unpack(d_word, [c.x_bits, c.y_bits])
            lanes = unpack(d_word[c.x_bits + c.y_bits:], [sum(lane_fields)] * slots)
            d_done = Signal(slots, name="decision_done")
            # The flags of the cells of lanes 0 .. split - 1 and split .. (see the admission).
            cell_strong = Signal(name="decision_cell_strong")
            cell_strong_b = Signal(name="decision_cell_strong_b")
            m.d.comb += [cell_strong.eq(flags[bank_of(d_y)].bit_select(cell_of(d_x), 1)),
                         cell_strong_b.eq(flags[bank_of(d_y)].bit_select(cell_of(d_x + split), 1))]
            remaining = Signal(slots, name="decision_remaining")
            m.d.comb += remaining.eq(Cat(ln[0] & (ln[-1] | ~(cell_strong if j < split
                                                              else cell_strong_b))
                                         for j, ln in enumerate(lanes)) & ~d_done)
            lowest = Signal(range(slots), name="decision_lane")
            for j in reversed(range(slots)):
                with m.If(remaining[j]):
                    m.d.comb += lowest.eq(j)
            picked = Array(Cat(ln[1:]) for ln in lanes)[lowest]
            single = Signal(name="decision_single")
            # A survivor goes into the head through a register (``stage``): the start stage
            # reads the word written into the head in the same cycle (``a_*``, ``b_*``), so
            # the decision's flag lookup, lane search and column sum stay off that path.
            st_valid = Signal(name="stage_valid")
            st_word = Signal(width, name="stage_word", reset_less=True)
            st_free = Signal(name="stage_free")
            emit = Signal(name="decision_emit")
            m.d.comb += [
                single.eq((remaining & (remaining - 1)) == 0),
                survive.eq(remaining.any()),
                st_free.eq(~st_valid | kh.w_rdy),
                leave.eq(d_valid & decided & (~survive | (single & st_free))),
                emit.eq(d_valid & decided & survive & st_free),
                kh.w_en.eq(st_valid),
                kh.w_data.eq(st_word),
            ]
            with m.If(emit):
                m.d.sync += [st_valid.eq(1),
                             st_word.eq(Cat((d_x + lowest)[:c.x_bits], d_y, picked))]
            with m.Elif(kh.w_rdy):
                m.d.sync += st_valid.eq(0)
            with m.If(take):
                m.d.sync += d_done.eq(0)
            with m.Elif(emit):
                m.d.sync += d_done.eq(d_done | (Const(1, slots) << lowest)[:slots])
        m.d.comb += [
            band_last.eq(d_y | (c.band_rows - 1)),
            decided.eq((self.c_row > band_last) | (self.c_row >= c.height - c.border)),
            take.eq(kq.r_rdy & (~d_valid | leave)),
            kq.r_en.eq(take),
        ]
        with m.If(take):
            m.d.sync += [d_valid.eq(1), d_word.eq(kq.r_data)]
        with m.Elif(leave):
            m.d.sync += d_valid.eq(0)

        h_x, h_y, h_score, h_strong = unpack(kh.r_data)
        n_x, n_y, _, _ = unpack(kh.n_data)
        m.d.comb += [self.k_rdy.eq(kh.r_rdy), self.k_x.eq(h_x), self.k_y.eq(h_y),
                     self.k_score.eq(h_score), self.k_strong.eq(h_strong),
                     self.n_rdy.eq(kh.n_rdy), self.n_x.eq(n_x), self.n_y.eq(n_y),
                     kh.r_en.eq(self.k_pop)]
        if slots > 1:
            a_x, a_y, _, _ = unpack(kh.r_data_next)
            b_x, b_y, _, _ = unpack(kh.n_data_next)
            m.d.comb += [self.a_rdy.eq(kh.r_rdy_next), self.a_x.eq(a_x), self.a_y.eq(a_y),
                         self.b_rdy.eq(kh.n_rdy_next), self.b_x.eq(b_x), self.b_y.eq(b_y)]

        # The peak follows the level a cycle late, from a register: the sum and the comparison
        # in one cycle were the filter's longest path on ECP5 (and the peak is read only once
        # the queue has long been empty).
        level = Signal.like(self.peak_queue, name="queue_level")
        m.d.sync += level.eq(kq.level + d_valid + kh.level + (st_valid if slots > 1 else 0))
        with m.If(level > self.peak_queue):
            m.d.sync += self.peak_queue.eq(level)
        return m
