"""Descriptor engine: steered BRIEF of one keypoint at a time from a private patch memory.

The model's docstring (:mod:`orbacc.model.brief`) is the specification: for a keypoint in bin
``b`` of B, bit ``k`` of the descriptor is ``I(p1) < I(p2)`` for pair ``k`` of
:func:`orbacc.model.brief.lut` row ``b``, on the blurred image. Where :class:`orbacc.hw.brief.Brief`
computes a descriptor in every beat from multiplexers over a 37 x 37 register window, an engine
copies one keypoint's patch as its columns stream by and then reads the 256 pairs from that
copy, one pair per cycle. A pool of engines (built elsewhere) takes the keypoints in turn.

Lanes. With P = ``pixels_per_clock`` lanes a beat of the blurred stream brings P columns (lane 0
the leftmost) and a keypoint's left column may lie in any lane of its start beat; the engine
captures whole beats, from the start beat to the one that holds the patch's 37th column
(``orbacc.model.timing.engine_beats``: 37 beats at P = 1, 19 at 2, 10 at 4, 5 or 6 at 8), and
everything the pool sees (``busy``, ``capturing``, ``last_column`` ...) counts beats. At P = 1
the generated Verilog is the one-lane engine's, byte for byte.

Patch memory. The blurred stream delivers P whole columns of 37 pixels per beat, so the memory
is written a beat per cycle: words of P columns of 37 pixels (P x 296 bits), split by rows into
:data:`BANK_ROWS`-row banks (4 ``Memory`` of 10, 10, 10 and 7 rows, each P columns wide).
Column ``c`` of the ring is lane ``c % P`` of word ``c // P``. A pair needs two pixels at
arbitrary positions in the same cycle, so each bank has two asynchronous read ports (LUT RAM;
Yosys maps each read port to a copy of its own), and the byte of each point's row and column
is selected by a multiplexer in three registered stages (:data:`ROW_FANIN`: 2:1 over rows, and
P:1 over the lanes of the word, in the read stage, then 4:1, then 5:1 over rows). This layout
was chosen over

* block RAM: one column word is 296 bits, so a read port alone takes 5 RAMB36 (512 x 72, 64 of
  whose words would be used) on UltraScale+ or 9 EBR on ECP5, per engine and read port;
* one memory per row, each with its own read address (one copy of the storage, 37 address
  multiplexers): two points in the same row (frequent in some bins) would then conflict, and the
  cycles per keypoint would depend on the bin;
* one pair in two cycles from one read port: half the storage per engine, but half the rate, so
  twice the engines (and their table ports) for the same keypoint rate.

The banks are for timing: each has its own copies of the write pointer and of the two read
addresses, so that no register drives all of the LUT RAMs (592 TRELLIS_DPR16X4 on ECP5). The
ring is written in every cycle (constant write enable), at the write pointer, which moves on
only with a captured beat; a cycle without a beat or without a capture writes the word that
the next captured beat overwrites, which no patch being read holds.

The memory is a ring of :data:`RING` = 64 columns at P = 1 and 2 (the depth a LUT RAM has
anyway), ``32 * P`` at 4 and 8 (``orbacc.model.timing.engine_ring``: a LUT RAM of 16 or 8 words
costs as many LUTs as one of 32, and at P = 8 a ring of 8 words could not hold the next
patch's beats beside the current one's 5 or 6): the next keypoint's patch is written behind the
current one while its pairs are still being read, and at P = 1 only its 28th column
(64 - 37 + 1) reaches the current patch's first column, so capture and evaluation overlap by
:data:`RING` - 37 = 27 cycles less the read latency (at P lanes, ``ring / P`` - beats beats).

Rotation table. A ``Memory`` ROM (block RAM) of one 24-bit word per pair, ``u1 v1 u2 v2``:
offsets plus :data:`orbacc.model.brief.REACH` (0 .. 36; ``u`` the column, ``v`` the row), at
address ``row * 256 + k``. Quarter-turn folding, checked exactly at generation time: bin
``b + k B/4`` is stored as bin ``b`` and read with its offsets turned ``k`` times (swaps and
``36 - u`` negations) when every one of its 512 points equals bin ``b``'s turned; a bin that
is not such a turn keeps its own row (quadrant 0). So B = 8 stores 2 rows, B = 32 stores 8,
and B = 360, whose table breaks the symmetry in 5 bins (84 points that round differently in
float32: 120, 150, 210, 300, 330), stores 90 + 5 = 95 rows instead of 360. Tables whose B is
not a multiple of 4, or that fold no better than unfolded, are stored whole. A table of more
than :data:`TABLE_BLOCK` words is split into blocks of that many, read in parallel and registered
before the block of the address is selected (B = 360: 6 blocks).

Schedule, in cycles (a beat entering in every cycle of the capture; N = ``engine_beats(P,
lane)``, 37 at P = 1, and F the step at which ``busy`` falls, below):

============  ================================================================================
cycle         what happens (for a keypoint accepted in cycle 0)
============  ================================================================================
0 .. N - 1    capture: the start beat and the next N - 1 valid beats are written to the ring
N             the patch is complete; its evaluation is set up (table row, quadrant, ring base
              = word of the start beat x P + lane)
N + 1 + k     step ``k`` = 0 .. 255: the table word of pair ``k`` is addressed; the pipeline
              then registers the words (the block RAMs' output registers), picks the block's,
              turns it by the quadrant, adds the ring base, reads the two words (cycle
              N + 6 + k), selects the rows and the lane in three stages, compares, and shifts
              the bit into the descriptor (:data:`PIPELINE`)
N + 1 + F     ``busy`` low: a start may be taken again (:meth:`BriefEngine.lane_cycles_per_keypoint`)
N + 265       ``o_valid`` (:meth:`BriefEngine.lane_latency`)
============  ================================================================================

``busy`` is a register, high from the accepting cycle until the evaluation issues step F, the
first step that meets two bounds: no read of the current patch comes later than a capture
started then may overwrite the patch's first word (``ring / P - N`` beats on: 27 at P = 1),
and a capture started then, however short (``36 // P + 1`` beats), completes no sooner than the
current evaluation's last step, so that an evaluation never waits; F is the largest over the
start lanes, one number per P:

===  =====  ===========  =======  ===================  =================  ================
P    ring   N (lanes)    F        latency              cycles/keypoint    bound
===  =====  ===========  =======  ===================  =================  ================
1    64     37           233      302                  271                ring
2    64     19           247      284                  267                ring
4    128    10           246      275                  257                evaluation
8    256    5 (0..3),    251      270 (0..3),          257 (0..3),        evaluation
            6 (4..7)              271 (4..7)           258 (4..7)
===  =====  ===========  =======  ===================  =================  ================

so at P = 1 a start is taken again :attr:`BriefEngine.cycles_per_keypoint` = 271 cycles after
the previous one at the earliest, the sustained rate of one engine with a column per cycle, and
at P = 4 and 8 an engine evaluates nearly back to back (256 steps in 257 cycles). With gaps in
``col_valid`` the capture takes as many more cycles as there are gaps; the evaluation never
waits, so ``o_valid`` comes 266 cycles after the patch's last beat at any P
(``orbacc.model.timing.engine_result``) and ``busy`` falls F + 2 cycles after it (235 at P = 1,
``engine_free``). Where the next evaluation may be set up within 8 cycles of the last step (P = 4
and 8), the stages that read the quadrant, the ring base and the bin after the step is issued
read copies delayed by as many cycles.

A start in a cycle with ``busy`` = 1 or ``col_valid`` = 0 is ignored (with ``in_order``, only
with ``busy`` = 1: a start without a beat takes the next valid beat as its start beat): the
pool that owns the engine decides what happens to a keypoint no engine takes (stall or drop
and count).
"""

import numpy as np
from amaranth.hdl import C, Array, Cat, Const, Module, Mux, Signal, unsigned
from amaranth.lib import data, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from orbacc.hw.gaussian import PIXEL_BITS
from orbacc.model import brief as model
from orbacc.model import timing as model_timing
from orbacc.model.config import OrbConfig
from orbacc.model.pattern import load_pattern

__all__ = ["SIDE", "PAIRS", "RING", "ROW_FANIN", "BANK_ROWS", "TABLE_BLOCK", "PIPELINE",
           "BriefEngine"]

#: Side of the square patch: columns captured, pixels per column.
SIDE = 2 * model.REACH + 1
#: Point pairs, one descriptor bit each, one evaluation step each.
PAIRS = len(load_pattern())
#: Columns of the patch ring (a power of two, so ring addresses wrap for free).
RING = 64
#: Fan-in of each stage of the row multiplexer (37:1 in all): rows per lane in the read stage,
#: bank by bank, then lanes per group, then groups per pixel.
ROW_FANIN = (2, 4, 8)
#: Rows of each bank of the patch memory (a multiple of ``ROW_FANIN[0]``); each bank has its
#: own copies of the write and read addresses, so that no address register drives all the LUT
#: RAMs.
BANK_ROWS = 10
#: Words of each block of the rotation table (a power of two). A larger table is split into
#: blocks whose outputs are registered before one is selected, so that no multiplexer follows
#: a block RAM output in the same cycle (at 360 bins, 24,320 words, the multiplexer of the
#: EBRs' depth cascade was the critical path on ECP5; ``docs/synthesis.md``).
TABLE_BLOCK = 4096
#: Register stages from a step's table address to its bit in the descriptor.
PIPELINE = ("rom", "rom_out", "rom_mux", "turn", "address", "lane", "group", "pixel", "bit")
#: Stages from the table address to the patch read (the read is combinational in that stage).
_READ_DELAY = PIPELINE.index("address") + 1
#: Coordinate bits of a table entry (0 .. SIDE - 1).
_COORD_BITS = (SIDE - 1).bit_length()
#: Bits of a table word: u1, v1, u2, v2.
_WORD_BITS = 4 * _COORD_BITS

#: Rows ``lo .. hi - 1`` of each bank.
_BANKS = [(lo, min(lo + BANK_ROWS, SIDE)) for lo in range(0, SIDE, BANK_ROWS)]

assert RING & (RING - 1) == 0 and RING >= SIDE and BANK_ROWS % ROW_FANIN[0] == 0


def _copy(m, n, reg, value, valid):
    """Load ``value`` into ``reg`` in every cycle where ``valid`` is 1, as copy ``n`` of it.

    Copies of one register (the same value loaded in the same cycles) would be merged back
    into one by the synthesis tool, so each copy is a different kind of flip-flop with the
    same contents whenever ``valid`` is 1 (loaded always, enabled by ``valid``, cleared or set
    when ``valid`` is 0): four copies that no tool may merge.
    """
    kind = n % 4
    if kind == 0:
        m.d.sync += reg.eq(value)
    elif kind == 1:
        with m.If(valid):
            m.d.sync += reg.eq(value)
    else:
        m.d.sync += reg.eq(Mux(valid, value, 0 if kind == 2 else (1 << len(reg)) - 1))


def _turn(u, v, k, sense):
    """Turn table coordinates (``u``, ``v`` = offset + REACH) by ``k`` quarter turns.

    ``sense`` +1 turns ``(x, y)`` into ``(-y, x)``, -1 into ``(y, -x)``. Works on ints and
    numpy arrays alike.
    """
    top = SIDE - 1
    for _ in range(k % 4):
        u, v = (top - v, u) if sense > 0 else (v, top - u)
    return u, v


def _fold(points):
    """Choose the rows the rotation table stores.

    ``points`` is ``lut(B)`` as (B, 512, 2) offsets. Returns ``(sense, rows, decode)``:
    ``rows`` the bins stored (one table row each), ``decode[b] = (row, quadrant)`` for each bin,
    ``sense`` the turn (+1, -1) of the folding, or None when the table is stored whole.
    """
    bins = len(points)
    whole = (None, list(range(bins)), [(b, 0) for b in range(bins)])
    if bins % 4:
        return whole
    q = bins // 4
    uv = points.astype(np.int64) + model.REACH
    best = whole
    for sense in (1, -1):
        rows, decode = list(range(q)), [(b, 0) for b in range(q)]
        for b in range(q, bins):
            j, k = b % q, b // q
            u, v = _turn(uv[j, :, 0], uv[j, :, 1], k, sense)
            if np.array_equal(u, uv[b, :, 0]) and np.array_equal(v, uv[b, :, 1]):
                decode.append((j, k))
            else:                                    # not a turn of its quadrant-0 bin
                decode.append((len(rows), 0))
                rows.append(b)
        if len(rows) < len(best[1]):
            best = (sense, rows, decode)
    return best


class BriefEngine(wiring.Component):
    """Describe one keypoint at a time from a copy of its patch, one pair per cycle.

    Bit-exact with :func:`orbacc.model.brief.describe_binned` for ``angle_bins`` bins: a
    keypoint accepted with the column of ``x - 18`` (the patch's left column) and whose 36
    next valid columns are ``x - 17 .. x + 18``, each column holding rows ``y - 18 .. y + 18``,
    gets the descriptor of centre ``(x, y)``. With P = ``pixels_per_clock`` > 1 lanes a beat
    brings P columns, lane 0 the leftmost: the start's ``lane`` holds ``x - 18`` and the
    columns to its right in that beat and the next valid beats are the rest of the patch
    (``orbacc.model.timing.engine_beats`` beats in all). See the module docstring for the
    memories, the table folding and the schedule.

    Parameters
    ----------
    config : OrbConfig
        Gives ``angle_bins`` (B, an integer), ``bin_bits`` and ``pixels_per_clock`` (P, the
        columns per beat: 1, 2, 4 or 8).
    own_table : bool
        Build the rotation table inside the engine (default). With ``False`` the engine reads
        it through ``t_addr`` and ``t_data`` from memories built elsewhere
        (:meth:`table_memories`), so that one dual-port table serves two engines.
    in_order : bool
        (Four and eight lanes.) A start is taken in any cycle with ``busy`` = 0: without
        ``col_valid`` the engine waits for the next valid beat, which is the start beat
        (the pool holds the stream while keypoints of a beat start one a cycle); and the
        evaluation is set up only with ``go`` (``setup`` says when). Needs ``late_bin``.
    late_bin : bool
        The keypoint's bin comes after its start in one ``bin_valid`` pulse, during the
        capture or after it, and the evaluation waits for it (``False``, the default: the bin
        comes with the start and again during the capture, the last one before the patch's
        last beat counting). With lanes the bin comes after the capture (the moments of a
        keypoint are complete only ⌈30/P⌉ beats and the CORDIC after its start, a capture
        lasts ⌈37/P⌉ beats): ``o_valid`` and the fall of ``busy`` then count from the later of
        the patch's last beat and the cycle after the bin (:func:`orbacc.model.timing.engine_ready`).

    Raises
    ------
    TypeError
        If ``config`` is not an :class:`OrbConfig`.
    ValueError
        If ``config.angle_bins`` is None (continuous angles are for the reference only).

    Members
    -------
    column : In(ArrayLayout(unsigned(8), 37)) at P = 1, In(ArrayLayout(ArrayLayout(unsigned(8), 37), P)) at P > 1
        Blurred pixels of the column (at P > 1 the P columns, element 0 the leftmost) of this
        cycle's beat, element 0 of a column = top row (``y - 18``), as for
        :class:`orbacc.hw.brief.Brief`.
    col_valid : In(1)
        A beat enters this cycle.
    start : In(1)
        A keypoint whose patch begins with this cycle's beat. Taken when ``col_valid`` = 1
        and ``busy`` = 0, ignored otherwise.
    lane : In(range(P)), only at P > 1
        The lane of the start beat that holds the patch's left column, taken with the start.
    bin : In(unsigned(config.bin_bits))
        Its angle bin, 0 .. B - 1; ``B .. 2**bin_bits - 1`` describe as bin 0. Taken with the
        start, and again in every cycle of the capture with ``bin_valid`` = 1 and
        ``col_valid`` = 1 before the patch's last beat (the last one taken counts): the
        core knows a keypoint's bin only when most of its patch has gone by.
    bin_valid : In(1)
        ``bin`` is (again) the bin of the keypoint in capture; with ``late_bin``, the bin of
        the keypoint taken last, exactly once after its start (a pulse before the next start
        is not allowed; one while no keypoint waits for its bin is ignored).
    busy : Out(1)
        A start would be ignored. A register (no path from the inputs).
    capturing : Out(1)
        Beats of a taken start are still to come (a register): an engine that is busy only
        this way becomes free only if beats keep coming.
    busy_next : Out(1)
        What ``busy`` will be in the next cycle unless a start is taken in this one: the pool
        decides one cycle ahead whether its pipeline may advance, and a take in this cycle
        means that no keypoint waits for an engine in the next.
    last_column : Out(1)
        The next beat taken (``col_valid``) is the patch's last: ``capturing`` then falls.
        From registers only, so that the pool can compute what ``capturing`` becomes both
        when ``col_valid`` is 1 and when it is 0 before it knows which.
    bound, bound_next : Out(1), only with ``late_bin``
        The engine copies its patch or waits for its bin, both of which need the stream to
        move on; what ``bound`` will be in the next cycle unless a start is taken in this one.
    busy_next2, last_two : Out(1)
        The same a cycle further ahead: what ``busy`` will be in two cycles unless a start is
        taken in this or the next one, and whether the patch's last beat is the one after
        the next beat taken (the pool computes its stall for the cycle after next).
    go, setup : In(1), Out(1), only with ``in_order``
        The engine may set up its evaluation in this cycle; it does (a one-cycle pulse). The
        pool lets one engine at a time set up, in start order, so that no two results come
        in one cycle (at four and eight lanes two keypoints of one beat complete their
        patches together).
    o_valid : Out(1)
        One-cycle pulse: ``descriptor`` and ``o_bin`` hold a keypoint's result in this cycle.
    descriptor : Out(unsigned(256))
        Bit ``k`` = pair ``k`` = bit ``k % 8`` of byte ``k // 8`` (as ``Brief``): the model's 32
        bytes are ``int(descriptor).to_bytes(32, "little")``.
    o_bin : Out(unsigned(config.bin_bits))
        The ``bin`` the keypoint was started with.
    t_addr : Out(unsigned(block bits)), only with ``own_table=False``
        Address within each block of the table (the same for every block).
    t_data : In(ArrayLayout(unsigned(24), blocks)), only with ``own_table=False``
        The word of each block at ``t_addr``, one cycle later (a synchronous read port).
    """

    #: Cycles from a start to ``o_valid`` with a column in every cycle of the capture, at one
    #: lane (:meth:`lane_latency` at P lanes).
    LATENCY = SIDE + 1 + PAIRS - 1 + len(PIPELINE)
    assert LATENCY - (SIDE - 1) == model_timing.ENGINE_RESULT
    #: First step from which no read of the current patch comes later than a capture started
    #: in the same cycle may overwrite it (its 28th column, 27 cycles on): busy falls there.
    _FREE_STEP = PAIRS - 1 + _READ_DELAY - (RING - SIDE)
    #: Cycles from a start to the next start at the earliest, with a column every cycle, at
    #: one lane (:meth:`lane_cycles_per_keypoint` at P lanes).
    CYCLES_PER_KEYPOINT = SIDE + 1 + _FREE_STEP
    assert CYCLES_PER_KEYPOINT - (SIDE - 1) == model_timing.ENGINE_FREE
    assert SIDE == model_timing.ENGINE_COLUMNS

    def __init__(self, config, *, own_table=True, late_bin=False, in_order=False):
        # A rejected component was never meant to be used: silence Amaranth's unused warning.
        if not isinstance(config, OrbConfig):
            self._MustUse__silence = True
            raise TypeError(f"Configuration must be an OrbConfig, not {config!r}")
        if config.angle_bins is None:
            self._MustUse__silence = True
            raise ValueError("BriefEngine needs an integer angle_bins in 4..360, not None "
                             "(continuous angles are for the floating-point reference only)")
        self._config = config
        self._lanes = lanes = config.pixels_per_clock
        self._ring = model_timing.engine_ring(lanes)
        assert self._ring & (self._ring - 1) == 0 and self._ring % lanes == 0
        # Beats of a patch per start lane, and the evaluation step at which busy falls: the
        # first from which no read of the patch comes later than a capture started then may
        # overwrite the patch's first word (ring / P - beats beats on), and no sooner than a
        # capture started then, however short, completes after this evaluation's last step,
        # so that an evaluation never waits and its result comes at a fixed cycle.
        self._beats = [(n + SIDE - 1) // lanes + 1 for n in range(lanes)]
        words = self._ring // lanes
        self._free_step = max(max(PAIRS - 1 + _READ_DELAY - (words - b) for b in self._beats),
                              PAIRS - min(self._beats))
        # freeing and freeing_next are loaded from the steps two and three before.
        assert 3 <= self._free_step < PAIRS
        for n, b in enumerate(self._beats):
            assert b == model_timing.engine_beats(lanes, n)
            assert self.lane_latency(n) - (b - 1) == model_timing.engine_result(lanes, n)
            assert self.lane_cycles_per_keypoint(n) - (b - 1) == model_timing.engine_free(lanes, n)
        if lanes == 1:
            assert self._free_step == self._FREE_STEP
        bins = config.angle_bins
        self._lut = model.lut(bins)
        self._sense, self._rows, self._decode = _fold(self._lut.reshape(bins, -1, 2))
        uv = self._lut[self._rows].astype(np.int64) + model.REACH     # (rows, 256, 4)
        words = sum(uv[..., i] << (i * _COORD_BITS) for i in range(4))
        self._words = [int(w) for w in words.ravel()]                 # address row * 256 + k
        self._own_table = bool(own_table)
        self._late_bin = bool(late_bin)
        self._in_order = bool(in_order)
        if in_order and not late_bin:
            self._MustUse__silence = True
            raise ValueError("An engine that starts in any cycle and evaluates in order "
                             "(in_order=True) needs late_bin=True")
        blocks = -(-len(self._words) // TABLE_BLOCK)
        table = {} if self._own_table else {
            "t_addr": Out(self.block_bits),
            "t_data": In(data.ArrayLayout(unsigned(_WORD_BITS), blocks)),
        }
        column = data.ArrayLayout(unsigned(PIXEL_BITS), SIDE)
        beat = {"column": In(column)} if lanes == 1 else {
            "column": In(data.ArrayLayout(column, lanes)),
        }
        super().__init__({
            **beat,
            "col_valid":  In(1),
            "start":      In(1),
            **({} if lanes == 1 else {"lane": In(range(lanes))}),
            "bin":        In(unsigned(config.bin_bits)),
            "bin_valid":  In(1),
            "busy":       Out(1),
            "capturing":  Out(1),
            "busy_next":  Out(1),
            "last_column": Out(1),
            "busy_next2": Out(1),
            "last_two":   Out(1),
            "o_valid":    Out(1),
            "descriptor": Out(unsigned(PAIRS)),
            "o_bin":      Out(unsigned(config.bin_bits)),
            **table,
            **({"bound": Out(1), "bound_next": Out(1)} if self._late_bin else {}),
            **({"go": In(1), "setup": Out(1)} if self._in_order else {}),
        })

    @property
    def config(self):
        """The configuration the engine was built for."""
        return self._config

    @property
    def angle_bins(self):
        """Orientation bins B of the rotation table."""
        return self._config.angle_bins

    @property
    def lanes(self):
        """Columns per beat P (``config.pixels_per_clock``)."""
        return self._lanes

    @property
    def ring(self):
        """Columns of the patch ring (``orbacc.model.timing.engine_ring``): P columns a word."""
        return self._ring

    @property
    def latency(self):
        """Cycles from an accepted start to ``o_valid`` when the 36 columns after the start
        column come in the 36 cycles after it (302); each cycle without a column during the
        capture adds one. At P lanes, the value for lane 0 (:meth:`lane_latency`)."""
        return self.lane_latency(0)

    def lane_latency(self, lane):
        """Cycles from a start at ``lane`` to ``o_valid`` with a beat in every cycle of the
        capture: ``engine_beats(P, lane) + 265`` (``orbacc.model.timing.engine_latency``)."""
        return self._beats[lane] + 1 + PAIRS - 1 + len(PIPELINE)

    def lane_cycles_per_keypoint(self, lane):
        """Cycles from a start at ``lane`` to the first cycle ``busy`` is low again with a
        beat in every cycle of the capture (``orbacc.model.timing.engine_cycles``)."""
        return self._beats[lane] + 1 + self._free_step

    @property
    def cycles_per_keypoint(self):
        """Sustained rate: cycles from an accepted start to the first cycle in which ``busy``
        is low again, with a column every cycle (271). The next start may come then, while
        the previous keypoint is still being evaluated; cycles without a column during the
        capture add to it one for one. At P lanes, the value for lane 0
        (:meth:`lane_cycles_per_keypoint`)."""
        return self.lane_cycles_per_keypoint(0)

    @property
    def block_bits(self):
        """Address bits of one block of the rotation table."""
        return (min(TABLE_BLOCK, len(self._words)) - 1).bit_length()

    def table_memories(self):
        """New ``Memory`` ROMs holding this engine's rotation table, one per block (the words
        of block ``n`` are table addresses ``n * TABLE_BLOCK ..``): what an engine built with
        ``own_table=False`` reads. Give each memory one read port per engine it serves."""
        return [Memory(shape=unsigned(_WORD_BITS), depth=len(self._words[lo:lo + TABLE_BLOCK]),
                       init=self._words[lo:lo + TABLE_BLOCK])
                for lo in range(0, len(self._words), TABLE_BLOCK)]

    @property
    def quarter_turns(self):
        """True when the table is folded by quarter turns (see the module docstring)."""
        return self._sense is not None

    @property
    def table_rows(self):
        """Bins whose rows the table stores, a tuple (``range(B // 4)`` then the bins that are
        not turns of their quadrant-0 bin, or every bin)."""
        return tuple(self._rows)

    @property
    def resources(self):
        """Sizes of the generated memories and registers, a dict.

        ``table_rows``, ``table_words`` (256 per row), ``table_bits``; ``patch_bits`` (the ring,
        one copy; Yosys makes one copy per read port), ``read_ports``; ``descriptor_bits``;
        ``ring_columns``, ``ring_words`` (P columns a word).
        """
        return {
            "table_rows":      len(self._rows),
            "table_words":     len(self._words),
            "table_bits":      len(self._words) * _WORD_BITS,
            "patch_bits":      self._ring * SIDE * PIXEL_BITS,
            "read_ports":      2,
            "descriptor_bits": PAIRS,
            "ring_columns":    self._ring,
            "ring_words":      self._ring // self._lanes,
        }

    def decode(self, b):
        """Return ``(row, quadrant)``: the table row (index into :attr:`table_rows`) and the
        quarter turns the engine applies for bin ``b`` (``b >= B`` as bin 0)."""
        if not 0 <= b < (1 << self._config.bin_bits):
            raise ValueError(f"Bin must be in 0..{(1 << self._config.bin_bits) - 1}, not {b!r}")
        return self._decode[b if b < self.angle_bins else 0]

    def positions(self, b):
        """Return the offsets ``(dx, dy)`` the engine samples for bin ``b``, shape (256, 4)
        like a row of :func:`orbacc.model.brief.lut`, as the hardware forms them: the table
        words of its row, turned by its quadrant."""
        row, quad = self.decode(b)
        words = np.array(self._words[row * PAIRS:(row + 1) * PAIRS], np.int64)
        mask = (1 << _COORD_BITS) - 1
        u1, v1, u2, v2 = ((words >> (i * _COORD_BITS)) & mask for i in range(4))
        u1, v1 = _turn(u1, v1, quad, self._sense or 1)
        u2, v2 = _turn(u2, v2, quad, self._sense or 1)
        return (np.stack([u1, v1, u2, v2], -1) - model.REACH).astype(np.int8)

    def elaborate(self, platform):
        m = Module()
        bins, bin_bits = self._config.angle_bins, self._config.bin_bits
        rows = len(self._rows)
        top = SIDE - 1
        lanes, ring = self._lanes, self._ring
        lane_bits = (lanes - 1).bit_length()
        words = ring // lanes

        if self._own_table:
            ports = []
            for n, mem in enumerate(self.table_memories()):
                m.submodules[f"table{n}"] = mem
                ports.append(mem.read_port())
            roms = [(port.addr, port.data) for port in ports]
        else:
            roms = [(self.t_addr, self.t_data[n]) for n in range(self.t_data.shape().length)]
        patches = []
        # A word holds the P columns of a beat (lane-major), so that a beat is one write.
        for n, (lo, hi) in enumerate(_BANKS):
            mem = Memory(shape=data.ArrayLayout(unsigned(PIXEL_BITS), (hi - lo) * lanes),
                         depth=words, init=[])
            m.submodules[f"patch{n}"] = mem
            patches.append((mem.write_port(), [mem.read_port(domain="comb") for _ in range(2)]))

        # -- capture: the start beat and the next valid beats up to the patch's last column ----
        wptr = Signal(range(words))                  # a word per beat
        capturing = self.capturing
        left = Signal(range(max(self._beats) + self._in_order))   # beats still to capture
        pending = Signal()                           # a complete patch awaits its evaluation
        cap_base = Signal(range(ring), reset_less=True)
        cap_bin = Signal(bin_bits, reset_less=True)
        cap_row = Signal(range(rows), reset_less=True)
        cap_quad = Signal(2, reset_less=True)

        active = Signal()                            # the evaluation issues steps
        step = Signal(range(PAIRS))
        ev_base = Signal(range(ring), reset_less=True)
        ev_row = Signal(range(rows), reset_less=True)
        ev_quad = Signal(2, reset_less=True)
        ev_bin = Signal(bin_bits, reset_less=True)

        # busy, as a register: high from a take until the evaluation issues free_step (while
        # capturing, pending or evaluating before that step), so take depends on no logic.
        take = self.start & ~self.busy if self._in_order else self.start & self.col_valid & ~self.busy
        # freeing: the evaluation issues step free_step - 1 in this cycle (busy falls next);
        # freeing_next: it issues free_step - 2. Registers, loaded a cycle ahead (the step
        # advances in every active cycle), so that busy_next and busy_next2, which the pool's
        # registered stall reads, compare nothing.
        freeing = Signal()
        freeing_next = Signal()
        m.d.sync += [freeing.eq(active & (step == self._free_step - 2)),
                     freeing_next.eq(active & (step == self._free_step - 3))]
        with m.If(take):
            m.d.sync += self.busy.eq(1)
        with m.Elif(freeing):
            m.d.sync += self.busy.eq(0)
        # The ring is written in every cycle, at the write pointer, which moves on only with a
        # captured beat: a cycle without a beat, or without a capture, writes the word that
        # the next captured beat overwrites, which no patch being read holds (the pointer is
        # never more than ring / P - beats words past the patch being read, as busy ensures).
        # So the write enable is a constant: as logic it fanned out to all 592 LUT RAMs on
        # ECP5. One pointer per bank (counters, each in a loop of its own, are not merged by
        # the tools). The columns of a start beat left of the start lane, and those of the
        # last beat right of the patch, are written too and never read.
        if lanes == 1:
            beat = [self.column.as_value()]
        else:
            beat = [self.column[j].as_value() for j in range(lanes)]
        wptrs = [wptr] + [Signal(range(words), name=f"wptr{n}") for n in range(1, len(_BANKS))]
        for ptr, (lo, hi), (wr, _) in zip(wptrs, _BANKS, patches):
            m.d.comb += [wr.addr.eq(ptr),
                         wr.data.eq(Cat(col[lo * PIXEL_BITS:hi * PIXEL_BITS] for col in beat)),
                         wr.en.eq(1)]
            with m.If(self.col_valid & (take | capturing)):
                m.d.sync += ptr.eq(ptr + 1)          # wraps at ring / P
        # The patch's left column is ring column wptr * P + lane.
        if lanes == 1:
            first, base = SIDE - 1, wptr
        else:
            first, base = (self.lane + (SIDE - 1))[lane_bits:], Cat(self.lane, wptr)
        if self._in_order:
            # A start without a beat captures its start beat with the next valid one.
            first = Mux(self.col_valid, first, first + 1)
        with m.If(take):
            m.d.sync += [capturing.eq(1), left.eq(first), cap_base.eq(base),
                         cap_bin.eq(self.bin)]
        with m.Elif(capturing & self.col_valid):
            m.d.sync += left.eq(left - 1)
            with m.If(left == 1):
                m.d.sync += [capturing.eq(0), pending.eq(1)]
            with m.Elif(Const(0) if self._late_bin else self.bin_valid):
                # Not with the last beat: cap_row and cap_quad need a cycle after it.
                m.d.sync += cap_bin.eq(self.bin)
        # With late_bin: got, the keypoint's bin is in cap_bin; ready, a cycle later, its table
        # row and quadrant are in cap_row and cap_quad too, and the evaluation may be set up.
        if self._late_bin:
            got = Signal(name="bin_got")
            ready = Signal(name="bin_ready")
            with m.If(take):
                m.d.sync += [got.eq(0), ready.eq(0)]
            with m.Else():
                m.d.sync += ready.eq(got)
                with m.If(self.bin_valid & ~got):
                    m.d.sync += [cap_bin.eq(self.bin), got.eq(1)]

        # The bin's table row and quadrant, registered from cap_bin (stable from the cycle
        # after its last load, before the patch's last column, until the evaluation is set up).
        # Written as multiplexers rather than case statements: the bins a row serves are ranges.
        if self._sense is None:
            row_of, quad_of = Mux(cap_bin < bins, cap_bin, 0), C(0, 2)
        else:
            q = bins // 4
            inside = cap_bin < bins
            above = [inside & (cap_bin >= k * q) for k in (1, 2, 3)]
            quad_of = Mux(above[2], 3, Mux(above[1], 2, Mux(above[0], 1, 0)))
            row_of = (cap_bin - Mux(above[2], 3 * q, Mux(above[1], 2 * q, Mux(above[0], q, 0))))
            row_of = Mux(inside, row_of, 0)
            # Bins that are not turns of their quadrant-0 bin have rows of their own.
            for b, (row, quad) in enumerate(self._decode):
                if row >= q:
                    mine = cap_bin == b
                    row_of, quad_of = Mux(mine, row, row_of), Mux(mine, 0, quad_of)
        m.d.sync += [cap_row.eq(row_of), cap_quad.eq(quad_of)]

        # -- evaluation: one table word per cycle ----------------------------------------------
        can_setup = (pending & ready if self._late_bin else pending) & ~active
        if self._in_order:
            can_setup = can_setup & self.go
            m.d.comb += self.setup.eq(can_setup)
        with m.If(can_setup):
            m.d.sync += [pending.eq(0), active.eq(1), step.eq(0), ev_base.eq(cap_base),
                         ev_row.eq(cap_row), ev_quad.eq(cap_quad), ev_bin.eq(cap_bin)]
        with m.If(active):
            m.d.sync += step.eq(step + 1)
            with m.If(step == PAIRS - 1):
                m.d.sync += active.eq(0)
        address = Cat(step, ev_row)                  # row * 256 + k

        # ev_quad, ev_base and ev_bin are read by the stages "turn", "address" and "bit" of
        # PIPELINE, 3, 4 and 8 cycles after a step is issued. At one and two lanes the next
        # evaluation is set up after the last step has passed them; at four and eight it may
        # be set up a cycle after the last step is issued, so those stages read copies delayed
        # by their distance (shift registers without reset: SRLs, a LUT a bit, on Xilinx).
        gap = min(self._beats) + 1 + self._free_step     # setup to the next setup, at least

        def at_stage(value, stage):
            distance = PIPELINE.index(stage)
            if gap >= PAIRS + distance:
                return value
            chain = [Signal.like(value, name=f"{value.name}_{stage}{n}", reset_less=True)
                     for n in range(distance)]
            m.d.sync += [d.eq(s) for d, s in zip(chain, [value] + chain[:-1])]
            return chain[-1]
        ev_quad, ev_base, ev_bin = (at_stage(ev_quad, "turn"), at_stage(ev_base, "address"),
                                    at_stage(ev_bin, "bit"))
        block_bits = (TABLE_BLOCK - 1).bit_length()
        for addr in ([rom[0] for rom in roms] if self._own_table else [self.t_addr]):
            m.d.comb += addr.eq(address[:block_bits])

        # Tags per stage (valid, last step), as far as the comparison needs them.
        tags = {}
        prev = (active, step == PAIRS - 1)
        for name in PIPELINE[:PIPELINE.index("pixel") + 1]:
            tags[name] = (Signal(name=f"{name}_valid"), Signal(name=f"{name}_last"))
            m.d.sync += [tags[name][0].eq(prev[0]), tags[name][1].eq(prev[1])]
            prev = tags[name]

        # rom_out: the block RAMs' output registers; rom_mux: the block of the address.
        outs = [Signal(_WORD_BITS, name=f"table{n}_out", reset_less=True)
                for n in range(len(roms))]
        m.d.sync += [out.eq(rom[1]) for out, rom in zip(outs, roms)]
        word = Signal(_WORD_BITS, reset_less=True)
        if len(roms) == 1:
            m.d.sync += word.eq(outs[0])
        else:
            block = address[block_bits:]
            delayed = [Signal(len(block), name=f"block_{stage}", reset_less=True)
                       for stage in ("rom", "rom_out")]
            m.d.sync += [delayed[0].eq(block), delayed[1].eq(delayed[0])]
            padded = outs + [outs[-1]] * ((1 << len(block)) - len(outs))
            m.d.sync += word.eq(Array(padded)[delayed[1]])
        coords = [word[i * _COORD_BITS:(i + 1) * _COORD_BITS] for i in range(4)]

        # turn: by the keypoint's quadrant, with swaps and top - c negations (_turn).
        turned = [Signal(_COORD_BITS, name=f"turn_{n}", reset_less=True)
                  for n in ("u1", "v1", "u2", "v2")]
        for p in range(2):
            u, v = coords[2 * p], coords[2 * p + 1]
            tu, tv = turned[2 * p], turned[2 * p + 1]
            if self._sense is None:
                m.d.sync += [tu.eq(u), tv.eq(v)]
                continue
            nu, nv = top - u, top - v
            options = ([(u, v), (nv, u), (nu, nv), (v, nu)] if self._sense > 0 else
                       [(u, v), (v, nu), (nu, nv), (nv, u)])
            with m.Switch(ev_quad):
                for k, (ou, ov) in enumerate(options):
                    with m.Case(k):
                        m.d.sync += [tu.eq(ou), tv.eq(ov)]

        # address: the ring word of each point, a copy per bank, and its row and lane: the row
        # within a group of rows and the lane, a copy per bank, and the rest of the row, for
        # the later multiplexer stages. (The row multiplexer's first stage, "lane" in
        # PIPELINE, reduces each group of ROW_FANIN[0] rows to one byte; at P > 1 it also
        # selects the beat lane of the point's column, 2P:1 after the LUT RAM.)
        sel_bits = [(f - 1).bit_length() for f in ROW_FANIN]
        assert sum(sel_bits) == _COORD_BITS
        lane_rows = ROW_FANIN[0]
        valid = tags["turn"][0]
        pixels = []
        for p in range(2):
            u, v = turned[2 * p], turned[2 * p + 1]
            column_at = ev_base + u                  # wraps at ring
            rest = Signal(_COORD_BITS - sel_bits[0], name=f"row{p + 1}_address", reset_less=True)
            m.d.sync += rest.eq(v[sel_bits[0]:])
            if lanes == 1:
                word_at, sel_at = column_at, v[:sel_bits[0]]
            else:
                word_at = column_at[lane_bits:(ring - 1).bit_length()]
                sel_at = Cat(v[:sel_bits[0]], column_at[:lane_bits])
            # lane: the read, bank by bank, reduced to one byte per lane of lane_rows rows.
            groups = [Signal(PIXEL_BITS, name=f"lane{p + 1}_{g}", reset_less=True)
                      for g in range((SIDE + lane_rows - 1) // lane_rows)]
            for n, ((lo, hi), (_, reads)) in enumerate(zip(_BANKS, patches)):
                addr = Signal(range(words), name=f"addr{p + 1}_{n}", reset_less=True)
                sel = Signal(len(sel_at), name=f"sel{p + 1}_{n}", reset_less=True)
                _copy(m, n, addr, word_at, valid)
                _copy(m, n, sel, sel_at, valid)
                m.d.comb += reads[p].addr.eq(addr)
                for g in range(lo // lane_rows, (hi + lane_rows - 1) // lane_rows):
                    group = list(range(g * lane_rows, min((g + 1) * lane_rows, hi)))
                    if len(group) == 1:              # a group of one row: the lane alone
                        index = sel[sel_bits[0]:]
                    else:
                        index = sel
                        group += [group[-1]] * (lane_rows - len(group))
                    members = [reads[p].data[j * (hi - lo) + r - lo]
                               for j in range(lanes) for r in group]
                    pick = members[0] if len(members) == 1 else Array(members)[index]
                    m.d.sync += groups[g].eq(pick)
            # group, pixel: each stage selects one of ROW_FANIN[k] bytes with the next bits
            # of the row (arrays padded to a power of two: no case is left out).
            items = groups
            for stage, fanin, bits in zip(("group", "pixel"), ROW_FANIN[1:], sel_bits[1:]):
                delayed = Signal(len(rest), name=f"row{p + 1}_{stage}", reset_less=True)
                m.d.sync += delayed.eq(rest)
                picked = [Signal(PIXEL_BITS, name=f"{stage}{p + 1}_{j}", reset_less=True)
                          for j in range((len(items) + fanin - 1) // fanin)]
                for j, out in enumerate(picked):
                    members = items[j * fanin:(j + 1) * fanin]
                    members += [members[-1]] * ((1 << bits) - len(members))
                    m.d.sync += out.eq(Array(members)[delayed[:bits]])
                items, rest = picked, delayed[bits:]
            assert len(items) == 1 and len(rest) == 0
            pixels.append(items[0])

        # bit: compare and shift in at the top, so pair 0 ends at bit 0.
        valid, last = tags["pixel"]
        with m.If(valid):
            m.d.sync += self.descriptor.eq(Cat(self.descriptor[1:], pixels[0] < pixels[1]))
        m.d.sync += self.o_valid.eq(valid & last)
        with m.If(valid & last):
            m.d.sync += self.o_bin.eq(ev_bin)
        if self._late_bin:
            # bound: the engine needs the stream to move on (it copies its patch, or waits for
            # its bin, which comes through the en-driven moments and CORDIC); bound_next, what
            # it will be unless a start is taken now. The pool drops a keypoint that finds
            # every engine busy and bound, as it drops one that finds them all copying.
            ends = capturing & self.col_valid & (left == 1)
            m.d.comb += [
                self.bound.eq(capturing | (pending & ~got)),
                self.bound_next.eq((capturing & ~ends)
                                   | ((pending | ends) & ~got & ~self.bin_valid)),
            ]
        # What busy and capturing become unless a start is taken in this cycle.
        m.d.comb += [
            self.busy_next.eq(self.busy & ~freeing),
            self.last_column.eq(capturing & (left == 1)),
            self.busy_next2.eq(self.busy & ~(freeing | freeing_next)),
            self.last_two.eq(capturing & (left == 2)),
        ]
        return m
