"""Steered BRIEF from a rotation table folded into wiring (the hardware of ``model/brief.py``).

The model's docstring is the specification: for a keypoint at ``(x, y)`` in bin ``b`` of B,
bit ``k`` of the descriptor is ``I(p1) < I(p2)`` for pair ``k`` of :func:`orbacc.model.brief.lut`
row ``b``, on the blurred image. This component computes one descriptor per ``en`` cycle.

The rotation table never exists as a memory. It is resolved at generation time into constant
wiring, three register stages, each advanced by ``en``:

========  =====================================================================================
stage     registers
========  =====================================================================================
window    the patch: a shift register of blurred pixels, one column entering per beat at the
          right, offsets ``dx = -18 .. +18``, ``dy = -18 .. +18`` from the centre column
          (positions that no bin samples, the left corners, are left out). In the same beat:
          ``sel<d>``, the bin decoded into a select for each *decoder* (below).
sample    one register per distinct sample point of the pattern (375 of the 512 points are
          distinct): a multiplexer, selected by its decoder, over the distinct window positions
          the point takes in the B bins.
compare   the 256 comparisons ``p1 < p2``: ``descriptor``.
========  =====================================================================================

Sharing, all decided at generation time from the table:

* Pattern points with the same coordinates steer to the same position in every bin, so they
  share one sample register.
* A point's multiplexer has one input per *distinct* position it takes over the bins, not one
  per bin (at 360 bins: 128 positions for a point at radius 17 to 18.4, 8 at radius 1).
* Quarter turns (``quarter_turns``): when the table is symmetric under quarter turns (bin
  ``b + k B/4`` samples bin ``b``'s positions turned ``k`` times, checked exactly at generation
  time) and this saves multiplexer inputs, a point's multiplexer spans only the ``B/4`` bins of
  one quadrant, and reads ``turn_r<row>_c<col>``: the window pixel at that position turned by
  the keypoint's quadrant (``quad``, decoded with the selects), a 4:1 multiplexer shared by
  every point that reads the position. At B = 32: 2,904 point inputs and 901 turned positions
  (6,508 multiplexer inputs) instead of 11,564, with the same depth (4:1 then 8:1 = 32:1).
* The select of a multiplexer numbers its positions in order of their first bin. Points whose
  bins fall into the same groups (same position in the same bins, as for all points when B = 8,
  where every bin has its own position) then need the same select: one decoder serves them
  all (15 decoders at B = 32, 174 at B = 360). The decode reads ``i_bin`` in the window beat,
  in parallel with the window shift, so it costs no latency.

``i_bin`` values ``B .. 2**bin_bits - 1`` (out of range) select the positions of bin 0.
"""

import numpy as np
from amaranth.hdl import Cat, Module, Mux, Signal, unsigned
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from orbacc.hw.gaussian import PIXEL_BITS
from orbacc.model import brief as model
from orbacc.model.config import OrbConfig
from orbacc.model.pattern import load_pattern
from orbacc.model import timing as model_timing

__all__ = ["SIDE", "PAIRS", "Brief"]

#: Side of the square patch: rows and columns the window spans.
SIDE = 2 * model.REACH + 1
#: Point pairs, one descriptor bit each.
PAIRS = len(load_pattern())


def _signed_name(v):
    """Spell an offset for a signal name: -3 -> ``m3``, 5 -> ``p5``."""
    return f"{'m' if v < 0 else 'p'}{abs(v)}"


def _quarter_turn(steered):
    """The quarter turn ``turn(p, k)`` under which the table is symmetric, or None.

    ``steered`` is ``lut(B)`` as (B, 512, 2) offsets. The table is symmetric when B is a
    multiple of 4 and row ``b + k * B / 4`` is row ``b`` with every offset turned ``k``
    quarter turns, for every ``b`` and ``k``, in one sense of rotation for all.
    """
    bins = len(steered)
    if bins % 4:
        return None
    q = bins // 4
    for sense in (1, -1):
        def turn(p, k, sense=sense):
            x, y = p
            for _ in range(k % 4):
                x, y = (-sense * y, sense * x)
            return (x, y)
        base = steered[:q].astype(int)
        ok = True
        for k in range(1, 4):
            x, y = base[..., 0], base[..., 1]
            for _ in range(k):
                x, y = -sense * y, sense * x
            if not np.array_equal(np.stack([x, y], -1), steered[k * q:(k + 1) * q]):
                ok = False
                break
        if ok:
            return turn
    return None


class Brief(wiring.Component):
    """Describe the keypoint at the centre of the patch window, one per ``en`` cycle.

    Bit-exact with :func:`orbacc.model.brief.describe_binned` for ``angle_bins`` bins.

    Alignment: in a beat (a cycle with ``en`` = 1) whose ``column`` holds blurred column
    ``X``, rows ``y - 18 .. y + 18``, the tag ``i_valid`` / ``i_bin`` is that of the keypoint
    centred at ``(X - 18, y)`` — the one whose 37 x 37 patch this column completes. Its
    descriptor is on ``descriptor`` with ``o_valid`` = ``i_valid`` right after the
    ``latency``-th beat counting that one (the edge that samples the input is the first), and
    it stays there while ``en`` = 0. Tags may come in every beat (fully pipelined).

    The window is a plain shift register (not reset, not cleared between lines): the patch of a
    tag is the tag's column and the 36 columns of the beats before it. For a line fed from
    column 0, every centre ``x >= 18`` has its own line's patch, which covers every keypoint
    (``border >= 21``); a tag at a smaller ``x`` mixes in the previous line's last columns.

    Parameters
    ----------
    config : OrbConfig
        Gives ``angle_bins`` (B, an integer) and ``bin_bits``.

    Raises
    ------
    TypeError
        If ``config`` is not an :class:`OrbConfig`.
    ValueError
        If ``config.angle_bins`` is None (continuous angles are for the reference only).

    Members
    -------
    en : In(1)
        A beat is accepted this cycle; with ``en`` = 0 every register holds.
    column : In(ArrayLayout(unsigned(8), 37))
        Blurred pixels of the column entering the window, element 0 = top row (``y - 18``).
    i_valid : In(1)
        A keypoint is centred 18 columns behind ``column`` (see above).
    i_bin : In(unsigned(config.bin_bits))
        Its angle bin, 0 .. B - 1.
    o_valid : Out(1)
        ``i_valid`` delayed by ``latency`` beats.
    descriptor : Out(unsigned(256))
        Bit ``k`` = pair ``k`` = bit ``k % 8`` of byte ``k // 8``: the model's 32 bytes are
        ``int(descriptor).to_bytes(32, "little")``. Meaningful when ``o_valid`` is 1.
    """

    _STAGES = ("window", "sample", "compare")
    #: En-cycles from a column (and its tag) to the descriptor.
    LATENCY = len(_STAGES)
    assert LATENCY == model_timing.BRIEF

    def __init__(self, config):
        # A rejected component was never meant to be used: silence Amaranth's unused warning.
        if not isinstance(config, OrbConfig):
            self._MustUse__silence = True
            raise TypeError(f"Configuration must be an OrbConfig, not {config!r}")
        if config.angle_bins is None:
            self._MustUse__silence = True
            raise ValueError("Brief needs an integer angle_bins in 4..360, not None "
                             "(continuous angles are for the floating-point reference only)")
        self._config = config
        self._plan()
        super().__init__({
            "en":         In(1),
            "column":     In(data.ArrayLayout(unsigned(PIXEL_BITS), SIDE)),
            "i_valid":    In(1),
            "i_bin":      In(unsigned(config.bin_bits)),
            "o_valid":    Out(1),
            "descriptor": Out(unsigned(PAIRS)),
        })

    def _plan(self):
        """Resolve the rotation table into points, decoders and window positions."""
        bins = self._config.angle_bins
        flat = load_pattern().reshape(-1, 2)                 # 512 points (x, y), pair k = 2k, 2k+1
        steered = model.lut(bins).reshape(bins, -1, 2)       # (B, 512, [x, y])
        index, firsts = {}, []
        for i, (x, y) in enumerate(flat.tolist()):
            if (x, y) not in index:
                index[(x, y)] = len(firsts)
                firsts.append(i)
        self._pairs = [(index[tuple(flat[2 * k])], index[tuple(flat[2 * k + 1])])
                       for k in range(PAIRS)]

        # Quarter turns: when bin b + k*B/4 samples the positions of bin b turned by k quarter
        # turns (exact in integers, checked here), the multiplexers can cover the bins of one
        # quadrant over the window turned by the keypoint's quadrant (4:1 multiplexers shared
        # by all points that read a position).
        # They do so only where that makes fewer multiplexer inputs in all (at B = 32, 6,508
        # instead of 11,564; at B = 8, where each point has one position per bin, it does not).
        def points(span):
            decoders, out = {}, []                           # bin labels -> decoder number
            for i in firsts:
                positions, labels = [], []
                for b in range(span):
                    dx, dy = (int(v) for v in steered[b, i])
                    if (dx, dy) not in positions:
                        positions.append((dx, dy))
                    labels.append(positions.index((dx, dy)))
                decoder = decoders.setdefault(tuple(labels), len(decoders))
                x, y = (int(v) for v in flat[i])
                out.append((x, y, decoder, positions))       # (x, y, decoder, positions)
            turned = sorted({p for *_, positions in out for p in positions})
            return out, list(decoders), turned

        self._turn = _quarter_turn(steered)
        self._span = bins
        self._points, self._decoders, self._turned = points(bins)
        if self._turn is not None:
            quarter = points(bins // 4)
            if (sum(len(p[3]) for p in quarter[0]) + 4 * len(quarter[2])
                    < sum(len(p[3]) for p in self._points)):
                self._span = bins // 4
                self._points, self._decoders, self._turned = quarter
            else:
                self._turn = None

        # The window keeps, in each row, the columns from the leftmost sampled one to the
        # entering one (+REACH): the shift chain must pass every pixel through them.
        used = set(self._turned)
        if self._turn is not None:
            used = {self._turn(p, k) for p in self._turned for k in range(4)}
        assert all(max(abs(dx), abs(dy)) <= model.REACH for dx, dy in used)
        self._window = {}
        for dy in range(-model.REACH, model.REACH + 1):
            row = [dx for dx, ry in used if ry == dy]
            if row:
                self._window[dy] = min(row)

    @property
    def config(self):
        """The configuration the component was built for."""
        return self._config

    @property
    def angle_bins(self):
        """Orientation bins B of the rotation table."""
        return self._config.angle_bins

    @property
    def latency(self):
        """Beats from the column that completes a patch to its descriptor: 3 (window, sample,
        compare)."""
        return len(self._STAGES)

    @property
    def resources(self):
        """Counts of the generated logic, a dict.

        ``points`` (sample registers), ``mux_inputs`` (sum over points of the distinct
        positions a point takes), ``max_mux_inputs``, ``decoders``, ``select_bits``,
        ``window_pixels``; register bits ``window_bits``, ``select_bits``, ``sample_bits``,
        ``descriptor_bits``, ``tag_bits`` and their sum ``register_bits``; ``comparators``.
        """
        widths = [(len(set(labels)) - 1).bit_length() for labels in self._decoders]
        if self._turn is not None:
            widths.append(2)                                 # the quadrant
        window_pixels = sum(model.REACH + 1 - lo for lo in self._window.values())
        turned = len(self._turned) if self._turn is not None else 0
        counts = {
            "points":          len(self._points),
            "mux_inputs":      sum(len(p[3]) for p in self._points),
            "max_mux_inputs":  max(len(p[3]) for p in self._points),
            "turned_positions": turned,
            "turn_mux_inputs": 4 * turned,
            "decoders":        len(self._decoders),
            "comparators":     PAIRS,
            "window_pixels":   window_pixels,
            "window_bits":     window_pixels * PIXEL_BITS,
            "select_bits":     sum(widths),
            "sample_bits":     len(self._points) * PIXEL_BITS,
            "descriptor_bits": PAIRS,
            "tag_bits":        self.latency,
        }
        counts["register_bits"] = sum(counts[k] for k in ("window_bits", "select_bits",
                                                          "sample_bits", "descriptor_bits",
                                                          "tag_bits"))
        return counts

    @property
    def quarter_turns(self):
        """True when the multiplexers span one quadrant of bins over the window turned by the
        keypoint's quadrant: the table has quarter-turn symmetry (B a multiple of 4; every such
        B tried but 360) and this makes fewer multiplexer inputs (B >= 12)."""
        return self._turn is not None

    def positions(self, b):
        """Return the window offsets ``(dx, dy)`` the 512 pattern points sample in bin ``b``,
        shape (256, 4) like a row of :func:`orbacc.model.brief.lut`, as the wiring selects them
        (decoder label of ``b``, then that input of each point's multiplexer, then the quarter
        turn of ``b``'s quadrant)."""
        k, j = divmod(b, self._span)
        out = []
        for n1, n2 in self._pairs:
            row = []
            for n in (n1, n2):
                _, _, decoder, positions = self._points[n]
                pos = positions[self._decoders[decoder][j]]
                row.extend(self._turn(pos, k) if self._turn is not None else pos)
            out.append(row)
        return np.array(out, dtype=np.int8)

    def elaborate(self, platform):
        m = Module()
        bins, bin_bits = self._config.angle_bins, self._config.bin_bits
        r = model.REACH

        # Data registers need no reset: the tag (valid) says when they mean something.
        win = {(dx, dy): Signal(PIXEL_BITS, name=f"win_r{dy + r:02d}_c{dx + r:02d}",
                                reset_less=True)
               for dy, lo in self._window.items() for dx in range(lo, r + 1)}
        sels = [Signal(range(len(set(labels))), name=f"sel{d}", reset_less=True)
                for d, labels in enumerate(self._decoders)]
        span = self._span
        span_bits = span.bit_length() - 1
        # Bins as the i_bin bits spell them: no decode logic (no out-of-range values either).
        plain_bits = bins == 1 << bin_bits and span == 1 << span_bits
        samples = [Signal(PIXEL_BITS, name=f"pt{n}_x{_signed_name(x)}_y{_signed_name(y)}",
                          reset_less=True)
                   for n, (x, y, _, _) in enumerate(self._points)]
        tags = Signal(self.latency)

        # The window turned by the keypoint's quadrant, at the positions the multiplexers read.
        quad = Signal(2, name="quad", reset_less=True)
        source = win
        if self._turn is not None:
            source = {}
            for pos in self._turned:
                dx, dy = pos
                turned = Signal(PIXEL_BITS, name=f"turn_r{dy + r:02d}_c{dx + r:02d}")
                w = [win[self._turn(pos, k)] for k in range(4)]
                m.d.comb += turned.eq(Mux(quad[1], Mux(quad[0], w[3], w[2]),
                                          Mux(quad[0], w[1], w[0])))
                source[pos] = turned

        with m.If(self.en):
            # -- window: column enters at dx = +REACH, every pixel moves one column left ------
            for (dx, dy), reg in win.items():
                src = self.column[dy + r] if dx == r else win[(dx + 1, dy)]
                m.d.sync += reg.eq(src)

            # -- the bin decoded into each decoder's select, in the same beat ---------------------
            for sel, labels in zip(sels, self._decoders):
                count = len(set(labels))
                if count == 1:
                    continue
                if list(labels) == list(range(span)) and plain_bits:
                    m.d.sync += sel.eq(self.i_bin[:span_bits])  # every bin its own position
                    continue
                with m.Switch(self.i_bin):
                    for j in range(1, count):
                        with m.Case(*[b for b in range(bins) if labels[b % span] == j]):
                            m.d.sync += sel.eq(j)
                    with m.Default():                    # label 0 (bin 0) and out-of-range bins
                        m.d.sync += sel.eq(0)
            if self._turn is not None:
                if plain_bits:
                    m.d.sync += quad.eq(self.i_bin[span_bits:])
                else:
                    with m.Switch(self.i_bin):
                        for k in range(1, 4):
                            with m.Case(*range(k * span, (k + 1) * span)):
                                m.d.sync += quad.eq(k)
                        with m.Default():                # quadrant 0 and out-of-range bins
                            m.d.sync += quad.eq(0)

            # -- sample: per distinct point, a multiplexer over its distinct positions ------------
            for sample, (_, _, decoder, positions) in zip(samples, self._points):
                if len(positions) == 1:
                    m.d.sync += sample.eq(source[positions[0]])
                    continue
                with m.Switch(sels[decoder]):
                    for j, pos in enumerate(positions[:-1]):
                        with m.Case(j):
                            m.d.sync += sample.eq(source[pos])
                    with m.Default():                    # the last position
                        m.d.sync += sample.eq(source[positions[-1]])

            # -- compare ------------------------------------------------------------------------
            m.d.sync += self.descriptor.eq(Cat(samples[n1] < samples[n2]
                                               for n1, n2 in self._pairs))
            m.d.sync += tags.eq(Cat(self.i_valid, tags[:-1]))

        m.d.comb += self.o_valid.eq(tags[-1])
        return m
