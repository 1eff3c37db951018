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

========  =============================================================================
stage     registers
========  =============================================================================
column    ``in_r``: the entering column (it comes from a block RAM, whose output is slow)
groups    per band group ``g``: ``p_g`` = sum of its pixels, ``q_g`` = sum of ``v * I``
prefix    the first two levels of the prefix sums over the groups (Sklansky network):
          ``sp_{g}_r``, ``tp_{g}_r``
bands     per band ``h``: ``s_h``, ``t_h`` (the last two levels of the prefix sums)
weights   ``ws_k`` = ``k * s_h`` for k = 1 .. 15, shift-add constant multiples shared by the
          offsets ``u`` and ``-u``, and ``tw_h``, the band sums ``t_h`` one stage later
chain     ``c10_d``, ``c01_d`` (d = 1 .. 30) and ``m10``, ``m01`` (d = 0)
========  =============================================================================

The prefix sums and the weights have stages of their own so that no register-to-register
path holds more than two adders in series (with four adders from ``q_g`` to ``t_h`` the
stage's ECP5 Fmax was far lower; ``docs/synthesis.md`` has both figures).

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
#: Register stages from the entering column to the moments.
_STAGES = ("column", "groups", "prefix", "bands", "weights", "chain")


def _groups():
    """Return the band groups as ``(half_width, [|v|, ...])``, |v| ascending."""
    groups = []
    for v, w in enumerate(HALF_WIDTHS):
        if groups and groups[-1][0] == w:
            groups[-1][1].append(v)
        else:
            groups.append((w, [v]))
    return groups


def _shape(lo, hi):
    """Smallest shape holding every integer in ``lo .. hi``."""
    return Shape.cast(range(lo, hi + 1))


def _tree(terms):
    """Balanced adder tree over ``terms``, a list of ``(sign, value)``; returns the sum."""
    def add(values):
        while len(values) > 1:
            values = [values[i] + values[i + 1] if i + 1 < len(values) else values[i]
                      for i in range(0, len(values), 2)]
        return values[0]
    plus = [v for s, v in terms if s > 0]
    minus = [v for s, v in terms if s < 0]
    if not minus:
        return add(plus)
    if not plus:
        return -add(minus)
    return add(plus) - add(minus)


def _weighted(terms):
    """Shift-add sum of ``(k, value)`` pairs with integer constants ``k``: ``sum(k * value)``."""
    return _tree([(sign * (1 if k > 0 else -1), value << shift)
                  for k, value in terms if k
                  for shift, sign in csd(abs(k))])


def _sklansky(m, name, values, shapes, en, cut):
    """Prefix sums of ``values`` (Sklansky network, depth ceil(log2 n)); returns the n prefixes.

    Intermediate prefixes are named comb signals ``{name}_{i}_{level}`` so that every
    sum is built once. After the first ``cut`` levels every prefix goes through a register
    ``{name}_{i}_r`` (advanced by ``en``): the network spans two pipeline stages.
    """
    def stage(prefix):
        staged = []
        for i, value in enumerate(prefix):
            reg = Signal.like(value, name=f"{name}_{i}_r", reset_less=True)
            with m.If(en):
                m.d.sync += reg.eq(value)
            staged.append(reg)
        return staged

    prefix = list(values)
    span, level = 1, 0
    while span < len(prefix):
        if level == cut:
            prefix = stage(prefix)
        nxt = list(prefix)
        for i in range(len(prefix)):
            if (i // span) % 2:  # upper half of a block of 2 * span: add the lower half's last
                node = Signal(shapes[i], name=f"{name}_{i}_{level}")
                m.d.comb += node.eq(prefix[i] + prefix[(i // span) * span - 1])
                nxt[i] = node
        prefix, span, level = nxt, span * 2, level + 1
    if level <= cut:                 # a network of at most ``cut`` levels: register its output
        prefix = stage(prefix)
    return prefix


class Moments(wiring.Component):
    """Compute the moments ``(m10, m01)`` of the radius-15 disc for a window sliding by columns.

    Each ``en`` cycle one column enters the window at its right edge; the moments come out in
    column order, one pair per ``en``, bit-exact with :func:`orbacc.model.moments.moments`.

    **Alignment.** If the column of image column ``c`` (rows ``y - 15 .. y + 15``) is sampled
    by the rising edge of an ``en = 1`` cycle, then right after the :attr:`latency`-th
    ``en = 1`` edge counting that one, ``m10`` and ``m01`` hold the moments of the disc centred
    on ``(c - 15, y)``, i.e. on the column that entered :attr:`centre_latency` ``= 15 +
    latency`` ``en`` cycles earlier, and ``o_valid`` holds the ``i_valid`` presented with
    column ``c``: the tag travels with the column that completes the disc, so the top tags a
    centre ``x`` when column ``x + 15`` enters. The moments are those of the last 31 columns
    that entered, whatever their tags; the component does not know line boundaries, so the
    top uses only centres whose 31 columns lie in one line (``15 <= x < width - 15``).

    Parameters
    ----------
    config : OrbConfig
        The configuration (the disc does not depend on it).

    Attributes
    ----------
    en : Signal, in
        A column enters this cycle; with ``en = 0`` every register holds.
    i_valid : Signal, in
        Tag of the disc that the entering column completes (centre 15 columns back).
    column : View(COLUMN), in
        The 31 raw pixels of the entering column, index 0 = top (``v = -15``).
    o_valid : Signal, out
        Tag of the disc on ``m10``, ``m01``.
    m10, m01 : Signal(signed(MOMENT_BITS)), out
        ``sum(u * I)`` and ``sum(v * I)`` over the disc (``v`` down).

    Raises
    ------
    TypeError
        If ``config`` is not an :class:`OrbConfig`.
    """

    #: En-cycles from the entering column to the moments.
    LATENCY = len(_STAGES)
    assert LATENCY == model_timing.MOMENTS

    def __init__(self, config):
        if not isinstance(config, OrbConfig):
            self._MustUse__silence = True   # a rejected component is not an unused one
            raise TypeError(f"Configuration must be an OrbConfig, not {config!r}")
        self._config = config
        super().__init__({
            "en":      In(1),
            "i_valid": In(1),
            "column":  In(COLUMN),
            "o_valid": Out(1),
            "m10":     Out(signed(MOMENT_BITS)),
            "m01":     Out(signed(MOMENT_BITS)),
        })

    @property
    def config(self):
        """Configuration the component was built for."""
        return self._config

    @property
    def latency(self):
        """``en`` cycles from the column at ``x + 15`` entering to the moments of centre ``x``
        appearing: one per stage (column, groups, prefix, bands, weights, chain), 6."""
        return len(_STAGES)

    @property
    def centre_latency(self):
        """``en`` cycles from the column at ``x`` entering to the moments of centre ``x``
        appearing: ``RADIUS + latency``."""
        return RADIUS + self.latency

    def elaborate(self, platform):
        m = Module()
        groups = _groups()
        npix = [len(vs) * 2 - (vs[0] == 0) for _, vs in groups]   # pixels of each group
        vsum = [sum(vs) for _, vs in groups]                      # sum of |v| on one side

        column = Signal(COLUMN, name="in_r", reset_less=True)
        with m.If(self.en):
            m.d.sync += column.eq(self.column)

        def at(v):   # pixel of the entering column at row offset v
            return column[v + RADIUS]

        # -- groups: per-group sum and v-weighted sum of the entering column -------------------
        p, q = [], []
        for g, (w, vs) in enumerate(groups):
            p_g = Signal(_shape(0, _PIXEL_MAX * npix[g]), name=f"p_{g}", reset_less=True)
            q_g = Signal(_shape(-_PIXEL_MAX * vsum[g], _PIXEL_MAX * vsum[g]),
                         name=f"q_{g}", reset_less=True)
            diffs = []
            for v in vs:
                if v:   # a named signal, so that every use shares one subtractor
                    d_v = Signal(signed(PIXEL_BITS + 1), name=f"d_{v}")
                    m.d.comb += d_v.eq(at(v) - at(-v))
                    diffs.append((v, d_v))
            pixels = [at(v) for v in vs] + [at(-v) for v in vs if v]
            with m.If(self.en):
                m.d.sync += p_g.eq(_tree([(1, x) for x in pixels]))
                m.d.sync += q_g.eq(_weighted(diffs) if diffs else 0)
            p.append(p_g)
            q.append(q_g)

        # -- bands: prefix sums over the groups ------------------------------------------------
        # Band g holds the rows of groups 0..g, |v| <= groups[g][1][-1].
        s_hi = [_PIXEL_MAX * sum(npix[:g + 1]) for g in range(len(groups))]
        t_hi = [_PIXEL_MAX * sum(vsum[:g + 1]) for g in range(len(groups))]
        s_next = _sklansky(m, "sp", p, [_shape(0, hi) for hi in s_hi], self.en, cut=2)
        t_next = _sklansky(m, "tp", q, [_shape(-hi, hi) for hi in t_hi], self.en, cut=2)
        s, t = [], []
        for g, (w, vs) in enumerate(groups):
            h = vs[-1]
            s_g = Signal(_shape(0, s_hi[g]), name=f"s_{h}", reset_less=True)
            t_g = Signal(_shape(-t_hi[g], t_hi[g]), name=f"t_{h}", reset_less=True)
            with m.If(self.en):
                m.d.sync += [s_g.eq(s_next[g]), t_g.eq(t_next[g])]
            s.append(s_g)
            t.append(t_g)

        # -- chain: transposed-form sums over the 31 window positions --------------------------
        # Offset u uses the widest band whose half-width still reaches |u|.
        band = [max(g for g, (w, _) in enumerate(groups) if w >= k) for k in range(RADIUS + 1)]
        weighted = {}
        for k in range(1, RADIUS + 1):  # k * s, shared by the offsets +k and -k
            ws = Signal(_shape(0, k * s_hi[band[k]]), name=f"ws_{k}", reset_less=True)
            with m.If(self.en):
                m.d.sync += ws.eq(_weighted([(k, s[band[k]])]))
            weighted[k] = ws
        t_late = []
        for g, t_g in enumerate(t):
            tw = Signal.like(t_g, name=f"tw_{groups[g][1][-1]}", reset_less=True)
            with m.If(self.en):
                m.d.sync += tw.eq(t_g)
            t_late.append(tw)
        t = t_late

        lo10 = hi10 = lo01 = hi01 = 0   # value range of the partial sums, for their widths
        prev10 = prev01 = None
        for d in range(DIAMETER - 1, -1, -1):   # from the oldest position (u = -15) to the output
            u = RADIUS - d
            b = band[abs(u)]
            terms10 = [] if prev10 is None else [(1, prev10)]
            if u:  # u * s_b, from the multiple shared by +u and -u
                terms10.append((1 if u > 0 else -1, weighted[abs(u)]))
                lo10, hi10 = lo10 + min(0, u * s_hi[b]), hi10 + max(0, u * s_hi[b])
            terms01 = ([] if prev01 is None else [(1, prev01)]) + [(1, t[b])]
            lo01, hi01 = lo01 - t_hi[b], hi01 + t_hi[b]
            if d:
                c10 = Signal(_shape(lo10, hi10), name=f"c10_{d}", reset_less=True)
                c01 = Signal(_shape(lo01, hi01), name=f"c01_{d}", reset_less=True)
            else:
                # The model's claim, checked at generation time: 21 bits hold both moments.
                assert max(_shape(lo10, hi10).width, _shape(lo01, hi01).width) <= MOMENT_BITS
                c10, c01 = self.m10, self.m01
            with m.If(self.en):
                m.d.sync += [c10.eq(_tree(terms10)), c01.eq(_tree(terms01))]
            prev10, prev01 = c10, c01

        # -- validity: the tag of the completing column, one register per stage --------------
        valid = self.i_valid
        for k, stage in enumerate(_STAGES):
            tag = self.o_valid if k == len(_STAGES) - 1 else Signal(name=f"valid_{stage}")
            with m.If(self.en):
                m.d.sync += tag.eq(valid)
            valid = tag
        return m
