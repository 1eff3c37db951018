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
* The select of a multiplexer numbers its positions in order of their first bin. Points whose
  bins fall into the same groups (same position in the same bins, as for all points when B = 8,
  where every bin has its own position) then need the same select: one decoder serves them
  all (15 decoders at B = 32, 174 at B = 360). The decode reads ``i_bin`` in the window beat,
  in parallel with the window shift, so it costs no latency.

``i_bin`` values ``B .. 2**bin_bits - 1`` (out of range) select the positions of bin 0.
"""

import numpy as np
from amaranth.hdl import Cat, Module, Signal, unsigned
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from orbacc.hw.gaussian import PIXEL_BITS
from orbacc.model import brief as model
from orbacc.model.config import OrbConfig
from orbacc.model.pattern import load_pattern

__all__ = ["SIDE", "PAIRS", "Brief"]

#: Side of the square patch: rows and columns the window spans.
SIDE = 2 * model.REACH + 1
#: Point pairs, one descriptor bit each.
PAIRS = len(load_pattern())


def _signed_name(v):
    """Spell an offset for a signal name: -3 -> ``m3``, 5 -> ``p5``."""
    return f"{'m' if v < 0 else 'p'}{abs(v)}"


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

        decoders = {}                                        # bin labels -> decoder number
        self._points = []                                    # (x, y, decoder, positions)
        for i in firsts:
            positions, labels = [], []
            for b in range(bins):
                dx, dy = (int(v) for v in steered[b, i])
                if (dx, dy) not in positions:
                    positions.append((dx, dy))
                labels.append(positions.index((dx, dy)))
            decoder = decoders.setdefault(tuple(labels), len(decoders))
            x, y = (int(v) for v in flat[i])
            self._points.append((x, y, decoder, positions))
        self._decoders = list(decoders)

        # The window keeps, in each row, the columns from the leftmost sampled one to the
        # entering one (+REACH): the shift chain must pass every pixel through them.
        used = {p for *_, positions in self._points for p in positions}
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
        window_pixels = sum(model.REACH + 1 - lo for lo in self._window.values())
        counts = {
            "points":          len(self._points),
            "mux_inputs":      sum(len(p[3]) for p in self._points),
            "max_mux_inputs":  max(len(p[3]) for p in self._points),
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

    def positions(self, b):
        """Return the window offsets ``(dx, dy)`` the 512 pattern points sample in bin ``b``,
        shape (256, 4) like a row of :func:`orbacc.model.brief.lut`, as the wiring selects them
        (decoder label of ``b``, then that input of each point's multiplexer)."""
        out = []
        for n1, n2 in self._pairs:
            row = []
            for n in (n1, n2):
                _, _, decoder, positions = self._points[n]
                row.extend(positions[self._decoders[decoder][b]])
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
        samples = [Signal(PIXEL_BITS, name=f"pt{n}_x{_signed_name(x)}_y{_signed_name(y)}",
                          reset_less=True)
                   for n, (x, y, _, _) in enumerate(self._points)]
        tags = Signal(self.latency)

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
                if list(labels) == list(range(bins)) and bins == 1 << bin_bits:
                    m.d.sync += sel.eq(self.i_bin)       # every bin its own position
                    continue
                with m.Switch(self.i_bin):
                    for j in range(1, count):
                        with m.Case(*[b for b in range(bins) if labels[b] == j]):
                            m.d.sync += sel.eq(j)
                    with m.Default():                    # label 0 (bin 0) and out-of-range bins
                        m.d.sync += sel.eq(0)

            # -- sample: per distinct point, a multiplexer over its distinct positions ------------
            for sample, (_, _, decoder, positions) in zip(samples, self._points):
                if len(positions) == 1:
                    m.d.sync += sample.eq(win[positions[0]])
                    continue
                with m.Switch(sels[decoder]):
                    for j, pos in enumerate(positions[:-1]):
                        with m.Case(j):
                            m.d.sync += sample.eq(win[pos])
                    with m.Default():                    # the last position
                        m.d.sync += sample.eq(win[positions[-1]])

            # -- compare ------------------------------------------------------------------------
            m.d.sync += self.descriptor.eq(Cat(samples[n1] < samples[n2]
                                               for n1, n2 in self._pairs))
            m.d.sync += tags.eq(Cat(self.i_valid, tags[:-1]))

        m.d.comb += self.o_valid.eq(tags[-1])
        return m
