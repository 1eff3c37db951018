"""Intensity-centroid moments of a sliding disc (the hardware of ``model/moments.py``).

The disc of :mod:`orbacc.model.moments` is a stack of rectangles: the rows with the same
half-width ``w`` form a *band group* (|v| in 0..3 have w = 15, 4..6 have 14, 7..8 have 13, then
one |v| each for w = 12, 11, 10, 9, 8, 6, 3). A column at offset ``u`` from the centre takes
part with the rows of every group whose ``w >= |u|``, which are always the rows ``|v| <= h``
for one *band* ``h`` (the cumulative groups). So, with ``S_h(c)`` the sum of column ``c``'s
pixels with ``|v| <= h`` and ``T_h(c)`` their ``v``-weighted sum,

    m10(x) = sum over u of u * S_h(|u|)(x + u),     m01(x) = sum over u of T_h(|u|)(x + u).

The pipeline computes the band sums of each entering column once, then adds them into two
chains of 31 registers in transposed form: chain register ``d`` (0 .. 30) holds the partial sum
of the terms of the columns at offsets ``u <= 15 - d`` for the centre that will be complete
``d`` columns later; each ``en`` it takes the chain register ``d + 1`` plus the entering
column's term for offset ``u = 15 - d``. Register 0 is the output. This is the adder tree over
the 31 column sums, retimed: every output is a finite sum of the band sums of the last 31
columns, never a running total, so it is exact from the 31st column after a reset (or an upset
of any data register), and the data registers need no reset.

The band sums are prefix sums over ``|v|``: ``S_h`` of the pair sums ``a_v = I(v) + I(-v)``
(``a_0 = I(0)``), ``T_h`` of the products ``e_v = v * d_v`` of the pair differences
``d_v = I(v) - I(-v)``, each by a Sklansky network whose register ``s_{lo}_{hi}`` (or
``t_{lo}_{hi}``) holds the sum of ``a_lo .. a_hi`` (of ``e_lo .. e_hi``); so ``S_h`` is
``s_0_h`` and ``T_h`` is ``t_1_h``. Every register-to-register path holds one adder, i.e. one
carry chain: on ECP5 one of 21 bits with its routing takes most of the 5 ns of 200 MHz, so a
second in series would not fit (the measurements are in ``docs/synthesis.md``). A sum goes to the stage after its later operand; a value needed later
than it is ready goes through delay registers ``{name}_at{n}`` (the value at stage ``n``),
shared by all its uses there.

========  =============================================================================
stage     registers
========  =============================================================================
column    ``in_r``: the entering column (it comes from a block RAM, whose output is slow)
pairs     ``a_v``, ``d_v``
level_1   ``e_v`` of two signed digits (one digit is a shift: ``e_1, e_2, e_4, e_8`` are
          ``d_v`` itself), ``e_11_hi``, ``e_13_hi`` (the two upper digits); ``s`` and ``t``
          sums
level_2   ``e_11``, ``e_13``; ``s`` and ``t`` sums
level_3   ``s`` and ``t`` sums
level_4   the last ``s`` sums (every band sum ``s_0_h`` is complete); ``t`` sums
level_5   ``t`` sums; ``ws_11_hi``, ``ws_13_hi``, the two upper digits of ``ws_11``, ``ws_13``
terms     ``ws_k = k * s_0_h`` for k = 1 .. 15 and the band ``h`` of the offsets ``+-k``
          (shift-adds; a power of two is ``s_0_h`` shifted), shared by ``u = k`` and ``-k``;
          the last ``t`` sums, ``t_1_13 .. t_1_15``
lanes_n   (P > 1 only, n = 1 .. log2 P) the sums of a beat's terms of one disc, ``g10_...``,
          ``g01_...``
chain     ``c10_d``, ``c01_d`` (d = 1 .. 30) and ``m10``, ``m01`` (d = 0); per lane at P > 1
========  =============================================================================

The chains take every term at one stage, ``terms``: the term of the column at offset ``u``
must meet the partial sum of its own disc, whatever its band. The slowest term sets that stage:
``ws_11 = 11 * s_0_10`` adds 11 pair sums times the three signed digits of 11, 33 operands,
more than the 32 that five levels of two-operand adders after the pairs can take.

**Lanes.** With ``P = config.pixels_per_clock`` > 1 a beat ``b`` brings the ``P`` columns
``b*P .. b*P + P - 1`` (lane 0 the leftmost), and the stage gives the moments of the ``P``
discs centred on the columns of beat ``b - K``, ``K = ceil(15 / P)``: the latest beat whose
discs all end within beat ``b`` (``K * P >= 15``). Each lane ``q``'s column has the pipeline
above up to ``terms``, once (registers ``l{q}_...``), and its terms are shared by every disc
that covers it. The chains advance ``P`` columns per beat: a pair of chains per lane ``p`` of
centres (``c10_l{p}_{d}``, ``c01_l{p}_{d}``), whose register ``d`` holds the partial sum of
the centre that will be complete ``d`` beats later and takes, each beat, the sum of the
entering beat's terms for that disc: those of the columns at the offsets
``u = (K - d) * P + q - p`` with ``|u| <= 15``, registers ``d = 0 .. K + (P + 14 - p) // P``
(17 and 16 at P = 2, 33 per moment for the two lanes against 31 for one). Those up-to-``P``
terms are summed before the chain by a balanced tree of two-operand registers
(``g10_l{p}_{d}_{q0}_{q1}``: lanes ``q0 .. q1``) over the ``ceil(log2 P)`` stages ``lanes_1``
.. between ``terms`` and ``chain``, so that a chain register still adds only its predecessor
and one value; a subtree over the same terms at the same stage is built once and shared (the
``t_h`` of neighbouring offsets in one band often are). A lane whose disc ends a beat early
(``K * P > 15 + p``: lane 0, as ``K * P = 16`` at P = 2, 4, 8) takes nothing at ``d = 0``, which only delays it, so
that all lanes of a beat come out together. The latency grows by the tree's stages,
``9 + ceil(log2 P)`` beats; with ``P = 1`` there are none, and the hardware is the one lane
described above, register for register.

All multiplications are by constants and written as shifts and adds. Register widths come
from the exact value ranges of 8-bit pixels, computed at generation time.
"""

from amaranth.hdl import Module, Shape, Signal, signed, unsigned
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from orbacc.hw.gaussian import csd
from orbacc.model.config import PIXEL_BITS, OrbConfig
from orbacc.model.moments import HALF_WIDTHS, MOMENT_BITS, RADIUS
from orbacc.model import timing as model_timing

__all__ = ["PIXEL", "DIAMETER", "COLUMN", "Moments"]

#: Shape of one raw pixel.
PIXEL = unsigned(PIXEL_BITS)
#: Rows (and columns) the disc spans.
DIAMETER = 2 * RADIUS + 1
#: One column of the window, rows ``y - RADIUS .. y + RADIUS``, index 0 at the top.
COLUMN = data.ArrayLayout(PIXEL, DIAMETER)

_PIXEL_MAX = (1 << PIXEL_BITS) - 1
#: Register stages from the entering column to the moments; ``level_n`` is the n-th adder
#: level after the pairs.
_STAGES = ("column", "pairs", "level_1", "level_2", "level_3", "level_4", "level_5", "terms",
           "chain")
#: Stage (1-based) of the pair sums and differences, and of the terms the chains take.
_PAIRS = _STAGES.index("pairs") + 1
_TERMS = _STAGES.index("terms") + 1


def _stages(lanes):
    """Register stages for ``lanes`` columns per beat: the single-lane ones with, before the
    chain, the ``ceil(log2 lanes)`` levels that sum a beat's terms of one disc."""
    levels = (lanes - 1).bit_length()
    return _STAGES[:-1] + tuple(f"lanes_{n}" for n in range(1, levels + 1)) + _STAGES[-1:]


def _bands():
    """Return the band of each column offset ``|u|`` (0 .. 15): the largest ``h`` such that
    the rows ``|v| <= h`` are those whose half-width reaches ``|u|``."""
    return [max(v for v, w in enumerate(HALF_WIDTHS) if w >= k) for k in range(RADIUS + 1)]


def _shape(lo, hi):
    """Smallest shape holding every integer in ``lo .. hi``."""
    return Shape.cast(range(lo, hi + 1))


def _sum(values):
    """``sum(sign * value)`` of one or two ``(sign, value)``: one adder, one subtractor or one
    negation, never a negation feeding an adder (two carry chains)."""
    assert len(values) == 1 or (len(values) == 2 and max(s for s, _ in values) > 0), values
    (sign, value), *rest = sorted(values, key=lambda sv: -sv[0])   # a positive one first
    if not rest:
        return value if sign > 0 else -value
    other_sign, other = rest[0]
    return value + other if other_sign > 0 else value - other


class _Term:
    """A register ``name`` of pipeline stage ``stage`` with the exact range of its value."""

    def __init__(self, name, reg, stage, lo, hi):
        self.name, self.reg, self.stage, self.lo, self.hi = name, reg, stage, lo, hi
        self.later = None   # the same value one stage later, once something needs it


def _scaled(operand):
    """Range of an operand ``(sign, term, shift)``, i.e. of ``sign * (term << shift)``."""
    sign, term, shift = operand
    ends = (sign * (term.lo << shift), sign * (term.hi << shift))
    return min(ends), max(ends)


class _Pipeline:
    """Registers that advance only with ``en``. A sum is of at most two operands and goes to a
    register one stage after its later operand, so that no register-to-register path holds more
    than one carry chain; an operand that is ready earlier goes through delay registers
    ``{name}_at{stage}``, shared by every sum that needs it at that stage."""

    def __init__(self, m, en):
        self._m, self._en = m, en

    def register(self, name, value, stage, lo, hi):
        """A register ``name`` of ``stage`` taking ``value``, whose range is ``lo .. hi``."""
        reg = Signal(_shape(lo, hi), name=name, reset_less=True)
        with self._m.If(self._en):
            self._m.d.sync += reg.eq(value)
        return _Term(name, reg, stage, lo, hi)

    def at(self, term, stage):
        """The register holding ``term``'s value at ``stage``."""
        assert stage >= term.stage, (term.name, term.stage, stage)
        base = term.name
        while term.stage < stage:
            if term.later is None:
                term.later = self.register(f"{base}_at{term.stage + 1}", term.reg,
                                           term.stage + 1, term.lo, term.hi)
            term = term.later
        return term

    def value(self, operand, stage):
        """``(sign, value)`` of ``operand`` ``(sign, term, shift)`` at ``stage``."""
        sign, term, shift = operand
        return sign, self.at(term, stage).reg << shift

    def add(self, name, *operands, stage=None):
        """Register ``name`` holding the sum of one or two ``operands`` ``(sign, term, shift)``,
        at ``stage`` (by default the earliest: one after the later operand's)."""
        if stage is None:
            stage = max(term.stage for _, term, _ in operands) + 1
        ranges = [_scaled(op) for op in operands]
        return self.register(name, _sum([self.value(op, stage - 1) for op in operands]), stage,
                             sum(lo for lo, _ in ranges), sum(hi for _, hi in ranges))

    def combine(self, name, a, b, stage):
        """The operand ``a + b`` of two operands, a register ``name`` at ``stage``. Two
        negative operands are added and the sum negated in the operand's sign, since an adder
        cannot take two subtrahends (a negation before it would be a second carry chain)."""
        if a[0] < 0 and b[0] < 0:
            return (-1, self.add(name, (1, *a[1:]), (1, *b[1:]), stage=stage), 0)
        return (1, self.add(name, a, b, stage=stage), 0)

    def total(self, name, operands, stage, built):
        """An operand summing ``operands`` (``(index, operand)`` pairs, ``len`` at most
        ``2**n``), ready by ``stage``: a balanced tree of :meth:`combine` whose root is at
        ``stage`` and whose leaves are read ``n`` stages earlier or later, registers
        ``{name}_{first}_{last}`` named by the indices they sum. ``built`` maps the subtrees
        made so far to their operands, so that equal sums at equal stages are one register."""
        if len(operands) == 1:
            return operands[0][1]
        key = (stage, tuple((sign, id(term), shift) for _, (sign, term, shift) in operands))
        if key not in built:
            half = (len(operands) + 1) // 2
            built[key] = self.combine(
                f"{name}_{operands[0][0]}_{operands[-1][0]}",
                self.total(name, operands[:half], stage - 1, built),
                self.total(name, operands[half:], stage - 1, built), stage)
        return built[key]

    def multiple(self, name, operand, k, stage):
        """The operand ``k * operand`` (constant ``k >= 1``, ``operand`` positive) at ``stage``:
        ``operand`` shifted, or a register ``name`` of shift-adds over the levels just before
        ``stage`` (``{name}_hi``: the two upper of three digits), on ``operand`` delayed as
        late as possible (it is narrower than its multiples)."""
        sign, term, base = operand
        assert sign > 0
        digits = sorted(csd(k), reverse=True)          # the highest (positive) digit first
        ops = [(digit, term, base + shift) for shift, digit in digits]
        if len(ops) == 1:
            return ops[0]
        assert len(ops) <= 3, k
        if len(ops) == 3:
            ops = [(1, self.add(f"{name}_hi", *ops[:2], stage=stage - 1), 0), ops[2]]
        return (1, self.add(name, *ops, stage=stage), 0)

    def prefix(self, name, leaves, first):
        """Prefix sums of ``leaves`` (operands; leaf ``i`` has index ``first + i``) by a
        Sklansky network, depth ceil(log2 n): returns a function of ``hi`` giving the operand
        that sums the leaves ``first .. hi``. Each sum is a register ``{name}_{lo}_{hi}``, built when first
        asked for, so that only the sums some output needs exist."""
        size = 1
        while size < len(leaves):
            size *= 2
        built = {}

        def node(lo, hi, span):   # leaves lo .. hi, within an aligned block of ``span`` leaves
            if span == 1:
                return leaves[lo - first]
            half = span // 2
            mid = lo + half
            if hi < mid:
                return node(lo, hi, half)
            if (lo, hi) not in built:
                built[lo, hi] = (1, self.add(f"{name}_{lo}_{hi}", node(lo, mid - 1, half),
                                             node(mid, hi, half)), 0)
            return built[lo, hi]

        return lambda hi: node(first, hi, size)


class Moments(wiring.Component):
    """Compute the moments ``(m10, m01)`` of the radius-15 disc for a window sliding by columns.

    Each ``en`` cycle a beat of ``P = config.pixels_per_clock`` columns enters the window at
    its right edge; the moments come out in column order, ``P`` pairs per ``en``, bit-exact with
    :func:`orbacc.model.moments.moments`.

    **Alignment.** If the beat ``b`` of image columns ``b*P + q`` (lane ``q``, rows ``y - 15 ..
    y + 15``) is sampled by the rising edge of an ``en = 1`` cycle, then right after the
    :attr:`latency`-th ``en = 1`` edge counting that one, lane ``p`` of ``m10`` and ``m01``
    holds the moments of the disc centred on ``((b - K)*P + p, y)``, ``K =``
    :attr:`centre_beats` ``= ceil(15 / P)``, i.e. on lane ``p`` of the beat that entered
    :attr:`centre_latency` ``= K + latency`` ``en`` cycles earlier, and ``o_valid`` bit ``p``
    holds ``i_valid`` bit ``p`` presented with beat ``b``: the tags travel with the beat that
    completes the discs (every disc of beat ``b - K`` ends within beat ``b``, since ``K*P >=
    15``), so the top tags lane ``p`` of the centres ``x`` of beat ``x // P`` when beat
    ``x // P + K`` enters. With ``P = 1``: centre ``c - 15`` after column ``c``, latency 9. The
    moments are those of the last columns that entered, whatever their tags; the component does
    not know line boundaries, so the top uses only centres whose 31 columns lie in one line
    (``15 <= x < width - 15``).

    The tags are one per lane rather than one per beat with lane numbers: the top marks the
    keypoints of a beat (at most ``ceil(P / 2)``, never two adjacent, at lanes it knows) by
    setting their bits, with no selection logic before or after, and ``P`` bits per stage are
    no more than ``ceil(P / 2)`` tags of ``1 + log2 P`` bits each.

    Parameters
    ----------
    config : OrbConfig
        Gives ``pixels_per_clock`` (``P``, the lanes of a beat); the disc does not depend on it.

    Attributes
    ----------
    en : Signal, in
        A beat enters this cycle; with ``en = 0`` every register holds.
    i_valid : Signal(P), in
        Bit ``p``: tag of the disc centred on lane ``p`` of the beat ``centre_beats`` back,
        which the entering beat completes (with ``P = 1``: the centre 15 columns back).
    column : View(COLUMN), in, with ``P = 1``; View(ArrayLayout(COLUMN, P)) otherwise
        The 31 raw pixels of each entering column, index 0 = top (``v = -15``).
    o_valid : Signal(P), out
        Tags of the discs on ``m10``, ``m01``, lane ``p`` in bit ``p``.
    m10, m01 : Signal(signed(MOMENT_BITS)), out, with ``P = 1``; View(ArrayLayout(signed(MOMENT_BITS), P)) otherwise
        ``sum(u * I)`` and ``sum(v * I)`` over each disc (``v`` down), lane ``p`` the disc
        centred on lane ``p``'s column.

    Raises
    ------
    TypeError
        If ``config`` is not an :class:`OrbConfig`.
    """

    #: En-cycles from the entering column to the moments with one lane.
    LATENCY = len(_STAGES)
    assert LATENCY == model_timing.MOMENTS

    def __init__(self, config):
        if not isinstance(config, OrbConfig):
            self._MustUse__silence = True   # a rejected component is not an unused one
            raise TypeError(f"Configuration must be an OrbConfig, not {config!r}")
        self._config = config
        self._lanes = lanes = config.pixels_per_clock
        moment = signed(MOMENT_BITS)
        super().__init__({
            "en":      In(1),
            "i_valid": In(lanes),
            "column":  In(COLUMN if lanes == 1 else data.ArrayLayout(COLUMN, lanes)),
            "o_valid": Out(lanes),
            "m10":     Out(moment if lanes == 1 else data.ArrayLayout(moment, lanes)),
            "m01":     Out(moment if lanes == 1 else data.ArrayLayout(moment, lanes)),
        })

    @property
    def config(self):
        """Configuration the component was built for."""
        return self._config

    @property
    def lanes(self):
        """Columns per beat, ``P`` (``config.pixels_per_clock``)."""
        return self._lanes

    @property
    def latency(self):
        """``en`` cycles from the beat completing the discs to their moments: one per stage
        (column, pairs, five adder levels, terms, ``ceil(log2 P)`` levels summing each beat's
        terms of a disc, chain), ``9 + ceil(log2 P)``: 9, 10, 11, 12 for P = 1, 2, 4, 8."""
        latency = len(_stages(self._lanes))
        assert latency == model_timing.moments_latency(self._lanes)
        return latency

    @property
    def centre_beats(self):
        """Beats from the beat of the centres to the beat completing their discs, which carries
        their tags: ``ceil(15 / P)``; 15 (= ``RADIUS``), 8, 4, 2 for P = 1, 2, 4, 8."""
        beats = -(-RADIUS // self._lanes)
        assert beats == model_timing.moments_centre_beats(self._lanes)
        return beats

    @property
    def centre_latency(self):
        """``en`` cycles from the beat of the centres entering to their moments appearing:
        ``centre_beats + latency``; 24, 18, 15, 14 for P = 1, 2, 4, 8."""
        return self.centre_beats + self.latency

    def _column(self, pipe, column, prefix):
        """Build one lane's column pipeline up to ``terms``; return its operands ``u * s_h``
        per ``k = |u|`` (1 .. 15) and ``t_h`` per band ``h``, registers named ``{prefix}...``."""
        def pixel(v):   # the entering column's pixel at row offset v, an operand of stage 1
            return (1, _Term(f"{prefix}in_r[{v + RADIUS}]", column[v + RADIUS], 1, 0, _PIXEL_MAX),
                    0)

        # -- pairs: the rows +-v together ------------------------------------------------------
        pairs = [pipe.add(f"{prefix}a_0", pixel(0))]
        diffs = [None]
        for v in range(1, RADIUS + 1):
            pairs.append(pipe.add(f"{prefix}a_{v}", pixel(v), pixel(-v)))
            diffs.append(pipe.add(f"{prefix}d_{v}", pixel(v), (-1, *pixel(-v)[1:])))
        assert all(t.stage == _PAIRS for t in pairs + diffs[1:])

        # -- band sums: prefix sums over |v| of the pairs and of v * (difference) --------------
        # Each product is ready as early as its digits allow, ceil(log2(digits)) levels after
        # the pairs, so that the products of 3 digits (v = 11, 13) hold back as few sums as
        # possible.
        s = pipe.prefix(f"{prefix}s", [(1, a, 0) for a in pairs], 0)
        products = [pipe.multiple(f"{prefix}e_{v}", (1, diffs[v], 0), v,
                                  _PAIRS + (len(csd(v)) - 1).bit_length())
                    for v in range(1, RADIUS + 1)]
        t = pipe.prefix(f"{prefix}t", products, 1)

        # -- terms: per offset u, u * s_h and t_h of its band h, all at the stage _TERMS -------
        band = _bands()
        weighted = {k: pipe.multiple(f"{prefix}ws_{k}", s(band[k]), k, _TERMS)
                    for k in range(1, RADIUS + 1)}   # shared by the offsets +k and -k
        bands = {h: t(h) for h in set(band)}
        return weighted, bands

    def elaborate(self, platform):
        m = Module()
        pipe = _Pipeline(m, self.en)
        lanes, stages = self._lanes, _stages(self._lanes)
        summed = len(stages) - 1           # the stage of a beat's terms of one disc, summed

        column = Signal(self.column.shape(), name="in_r", reset_less=True)
        with m.If(self.en):
            m.d.sync += column.eq(self.column)
        if lanes == 1:
            terms = [self._column(pipe, column, "")]
        else:
            terms = [self._column(pipe, column[q], f"l{q}_") for q in range(lanes)]

        # -- chain: transposed-form sums over the window positions, one pair per lane ---------
        band = _bands()
        built10, built01 = {}, {}          # the trees' subtrees, shared between discs
        for p in range(lanes):
            name = "" if lanes == 1 else f"_l{p}"
            # The last beat that holds a column of the disc, u >= -15, is the oldest position.
            oldest = self.centre_beats + (lanes - 1 - p + RADIUS) // lanes
            lo10 = hi10 = lo01 = hi01 = 0   # value range of the partial sums, for their widths
            prev10 = prev01 = None
            for d in range(oldest, -1, -1):   # from the oldest position to the output
                group10, group01 = [], []    # (lane, operand) of the beat's columns in the disc
                for q in range(lanes):
                    u = (self.centre_beats - d) * lanes + q - p
                    if abs(u) > RADIUS:
                        continue
                    weighted, bands = terms[q]
                    if u:  # u * s_h, from the multiple shared by +u and -u
                        sign, term, shift = weighted[abs(u)]
                        group10.append((q, (sign if u > 0 else -sign, term, shift)))
                    group01.append((q, bands[band[abs(u)]]))
                terms10 = [] if prev10 is None else [(1, prev10)]
                if group10:
                    op = pipe.total(f"g10{name}_{d}", group10, summed, built10)
                    terms10.append(pipe.value(op, summed))
                    lo, hi = _scaled(op)
                    lo10, hi10 = lo10 + lo, hi10 + hi
                terms01 = [] if prev01 is None else [(1, prev01)]
                if group01:   # none when the disc ends a beat early (d = 0, K * P > 15 + p)
                    op = pipe.total(f"g01{name}_{d}", group01, summed, built01)
                    terms01.append(pipe.value(op, summed))
                    lo, hi = _scaled(op)
                    lo01, hi01 = lo01 + lo, hi01 + hi
                if d:
                    c10 = Signal(_shape(lo10, hi10), name=f"c10{name}_{d}", reset_less=True)
                    c01 = Signal(_shape(lo01, hi01), name=f"c01{name}_{d}", reset_less=True)
                else:
                    # The model's claim, checked at generation time: 21 bits hold both moments.
                    assert max(_shape(lo10, hi10).width, _shape(lo01, hi01).width) <= MOMENT_BITS
                    c10, c01 = ((self.m10, self.m01) if lanes == 1
                                else (self.m10[p], self.m01[p]))
                with m.If(self.en):
                    m.d.sync += [c10.eq(_sum(terms10)), c01.eq(_sum(terms01))]
                prev10, prev01 = c10, c01

        # -- validity: the tags of the completing beat, one register per stage ---------------
        valid = self.i_valid
        for k, stage in enumerate(stages):
            tag = self.o_valid if k == len(stages) - 1 else Signal(lanes, name=f"valid_{stage}")
            with m.If(self.en):
                m.d.sync += tag.eq(valid)
            valid = tag
        return m
