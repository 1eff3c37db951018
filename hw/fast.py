"""FAST segment test and corner score of one pixel per beat (the hardware of ``model/fast.py``)."""

from amaranth.hdl import Module, Mux, Signal, signed, unsigned
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from ..model import fast as model_fast
from ..model.config import PIXEL_BITS, OrbConfig
from ..model import timing as model_timing

__all__ = ["Fast"]

#: Bits of a pixel and of a one-sided ring difference.
#: Ring pixels.
RING_SIZE = len(model_fast.RING)


def _min(a, b):
    return Mux(b < a, b, a)


def _max(a, b):
    return Mux(b > a, b, a)


class Fast(wiring.Component):
    """FAST-``fast_arc`` segment test and corner score, one pixel per ``en`` beat.

    The arc score of the model (:func:`orbacc.model.fast.arc_score`) is
    ``max(bright, dark) - 1``, where ``bright`` is the largest, over the 16 wrapping arcs of
    ``fast_arc`` ring pixels, of the smallest ``ring_i - centre`` on the arc, and ``dark`` the
    same for ``centre - ring_i``. The hardware works on the one-sided differences saturated at
    0, ``b_i = max(ring_i - centre, 0)`` and ``k_i = max(centre - ring_i, 0)`` (8 bits each):
    saturation commutes with min and max, so ``arc_max = max over arcs of min b or min k``
    equals ``max(bright, dark, 0)``. Since a pixel is never both brighter and darker than the
    centre, on each arc at most one of the two minima is non-zero and they merge with an OR
    (``|d_i| = b_i | k_i`` likewise). Then, for every threshold ``t`` in 0..255,
    ``arc_score >= t`` exactly when ``arc_max > t``, with no 9-bit signed arithmetic.

    Pipeline stages (each a register bank that advances only when ``en`` is 1):

    1. ``diff``: the one-sided differences ``b_i``, ``k_i``;
    2. ``win2``, 3. ``win4``, 4. ``win8``: minima over wrapping windows of 2, 4 and 8 ring
       pixels, for both sides (the SAD adder tree advances alongside, one level per stage);
    5. ``arc``: an arc of ``fast_arc`` pixels starting at ``k`` is the union of the windows of
       8 starting at ``k`` and ``k + fast_arc - 8``; the two sides merge with an OR;
    6. ``max4``, 7. ``max1``: maximum tree over the 16 arcs, two levels per stage;
    8. ``out``: threshold compares and the score.

    The thresholds travel down the pipeline with the pixel they were presented with, so they
    may change on any beat (at a frame boundary, the last pixels of the previous frame keep
    their thresholds).

    Parameters
    ----------
    config : OrbConfig
        Uses ``fast_arc``, ``score`` and ``score_bits``.

    Attributes
    ----------
    en : In(1)
        Pipeline enable: every register advances when 1 and holds when 0.
    i_valid : In(1)
        Tag of the input beat; comes out as ``o_valid`` after :attr:`latency` ``en`` beats.
    ring : In(data.ArrayLayout(unsigned(8), 16))
        The 16 ring pixels in :data:`orbacc.model.fast.RING` order.
    centre : In(unsigned(8))
        The centre pixel.
    t_low, t_high : In(unsigned(8))
        Thresholds of ``corner`` and ``strong`` (any value 0..255 is exact; the top drives
        ``config.effective_low`` and ``config.threshold_high`` or their run-time values).
    o_valid : Out(1)
        ``i_valid`` delayed.
    corner : Out(1)
        Arc score ``>= t_low``.
    strong : Out(1)
        Arc score ``>= t_high``.
    score : Out(unsigned(config.score_bits))
        ``"opencv"``: ``max(arc score, 0)`` (0..254; the arc score itself for every corner at
        a threshold >= 0). ``"sad"``: the sum of the 16 absolute differences (0..4080),
        whether or not the pixel is a corner. The top zeroes the score of non-corners.
    """

    _STAGES = ("diff", "win2", "win4", "win8", "arc", "max4", "max1", "out")
    #: En-cycles from a ring to its flags and score.
    LATENCY = len(_STAGES)
    assert LATENCY == model_timing.FAST

    def __init__(self, config):
        if not isinstance(config, OrbConfig):
            raise TypeError(f"Configuration must be an OrbConfig, not {config!r}")
        self._config = config
        super().__init__({
            "en":      In(1),
            "i_valid": In(1),
            "ring":    In(data.ArrayLayout(unsigned(PIXEL_BITS), RING_SIZE)),
            "centre":  In(unsigned(PIXEL_BITS)),
            "t_low":   In(unsigned(PIXEL_BITS)),
            "t_high":  In(unsigned(PIXEL_BITS)),
            "o_valid": Out(1),
            "corner":  Out(1),
            "strong":  Out(1),
            "score":   Out(unsigned(config.score_bits)),
        })

    @property
    def config(self):
        """The configuration this PE was built for."""
        return self._config

    @property
    def latency(self):
        """``en`` beats from an input to the outputs that depend on it."""
        return len(self._STAGES)

    def elaborate(self, platform):
        m = Module()
        arc = self._config.fast_arc
        n = RING_SIZE

        def regs(name, count, shape=unsigned(PIXEL_BITS)):
            return [Signal(shape, name=f"{name}_{i}") for i in range(count)]

        # Tags and thresholds travel with the pixel: one copy per stage.
        valid = [Signal(name=f"valid_{s}") for s in self._STAGES[:-1]] + [self.o_valid]
        t_low = [Signal(PIXEL_BITS, name=f"t_low_{s}") for s in self._STAGES[:-1]]
        t_high = [Signal(PIXEL_BITS, name=f"t_high_{s}") for s in self._STAGES[:-1]]
        with m.If(self.en):
            m.d.sync += [valid[0].eq(self.i_valid), t_low[0].eq(self.t_low), t_high[0].eq(self.t_high)]
            m.d.sync += [valid[i].eq(valid[i - 1]) for i in range(1, len(valid))]
            m.d.sync += [t_low[i].eq(t_low[i - 1]) for i in range(1, len(t_low))]
            m.d.sync += [t_high[i].eq(t_high[i - 1]) for i in range(1, len(t_high))]

        # 1. diff: one-sided differences, saturated at 0 (bit 8 of the 9-bit difference is its sign).
        bright = regs("bright", n)
        dark = regs("dark", n)
        for i in range(n):
            up = Signal(signed(PIXEL_BITS + 1), name=f"up_{i}")
            down = Signal(signed(PIXEL_BITS + 1), name=f"down_{i}")
            m.d.comb += [up.eq(self.ring[i] - self.centre), down.eq(self.centre - self.ring[i])]
            with m.If(self.en):
                m.d.sync += [bright[i].eq(Mux(up[-1], 0, up[:PIXEL_BITS])),
                             dark[i].eq(Mux(down[-1], 0, down[:PIXEL_BITS]))]

        # 2..4. win2, win4, win8: minima over wrapping windows; window w at k covers k..k+w-1.
        def windows_of_8(side, name):
            for span in (2, 4, 8):
                wider = regs(f"{name}_w{span}", n)
                with m.If(self.en):
                    m.d.sync += [wider[k].eq(_min(side[k], side[(k + span // 2) % n])) for k in range(n)]
                side = wider
            return side

        bright_w8 = windows_of_8(bright, "bright")
        dark_w8 = windows_of_8(dark, "dark")

        # 5. arc: arc k..k+arc-1 = windows of 8 at k and k+arc-8; one side at most is non-zero.
        arc_min = regs("arc_min", n)
        with m.If(self.en):
            m.d.sync += [arc_min[k].eq(_min(bright_w8[k], bright_w8[(k + arc - 8) % n]) |
                                       _min(dark_w8[k], dark_w8[(k + arc - 8) % n]))
                         for k in range(n)]

        # 6. max4: four maxima of four arcs each.  7. max1: the largest arc minimum.
        # The first level of each is combinational, named so that it is computed once.
        pair8 = [Signal(PIXEL_BITS, name=f"arc_pair_{j}") for j in range(n // 2)]
        m.d.comb += [pair8[j].eq(_max(arc_min[2 * j], arc_min[2 * j + 1])) for j in range(n // 2)]
        max4 = regs("arc_max4", n // 4)
        pair2 = [Signal(PIXEL_BITS, name=f"arc_max4_pair_{j}") for j in range(2)]
        m.d.comb += [pair2[j].eq(_max(max4[2 * j], max4[2 * j + 1])) for j in range(2)]
        arc_max = Signal(PIXEL_BITS)
        with m.If(self.en):
            m.d.sync += [max4[j].eq(_max(pair8[2 * j], pair8[2 * j + 1])) for j in range(n // 4)]
            m.d.sync += arc_max.eq(_max(pair2[0], pair2[1]))

        # 8. out: arc score >= t  <=>  max(bright, dark) - 1 >= t  <=>  arc_max > t (t >= 0).
        with m.If(self.en):
            m.d.sync += [self.corner.eq(arc_max > t_low[-1]), self.strong.eq(arc_max > t_high[-1])]

        if self._config.score == "opencv":
            with m.If(self.en):
                m.d.sync += self.score.eq(Mux(arc_max.any(), arc_max - 1, 0))   # max(arc score, 0)
        else:
            # SAD: adder tree over |d_i| = bright_i | dark_i, one level per stage win2..arc,
            # then delayed through max4 and max1.
            terms = [Signal(PIXEL_BITS, name=f"abs_{i}") for i in range(n)]
            m.d.comb += [terms[i].eq(bright[i] | dark[i]) for i in range(n)]
            level = 0
            while len(terms) > 1:
                level += 1
                sums = regs(f"sad_l{level}", len(terms) // 2, unsigned(PIXEL_BITS + level))
                with m.If(self.en):
                    m.d.sync += [sums[j].eq(terms[2 * j] + terms[2 * j + 1]) for j in range(len(sums))]
                terms = sums
            sad_max4 = Signal(self._config.score_bits)
            sad_max1 = Signal(self._config.score_bits)
            with m.If(self.en):
                m.d.sync += [sad_max4.eq(terms[0]), sad_max1.eq(sad_max4), self.score.eq(sad_max1)]

        return m
