"""3x3 non-maximum suppression of one pixel per beat (the hardware of ``model/nms.py``)."""

from amaranth.hdl import Module, Signal, unsigned
from amaranth.lib import data, wiring
from amaranth.lib.wiring import In, Out

from ..model.config import OrbConfig
from ..model import timing as model_timing

__all__ = ["Nms"]

#: Pixels of the 3x3 window, and the index of its centre (row-major).
WINDOW = 9
CENTRE = 4


class Nms(wiring.Component):
    """Strict 3x3 non-maximum suppression over a window of corner scores.

    The input is the 3x3 window of the score plane, row-major (index ``3 * dy + dx`` for
    ``dy, dx`` in 0..2, centre at index 4), in which every pixel that is not a corner at
    ``effective_low`` (untested pixels included) is already 0. Every corner has a score
    >= 1, so a score of 0 marks a non-corner and no separate corner bit is needed: ``keep``
    is 1 exactly when the centre score is greater than all 8 others, which implies that it
    is not 0. Equal scores suppress each other, as in :func:`orbacc.model.nms.suppress`.

    One register stage, which advances only when ``en`` is 1.

    Parameters
    ----------
    config : OrbConfig
        Uses ``score_bits``.

    Attributes
    ----------
    en : In(1)
        Pipeline enable: the output register advances when 1 and holds when 0.
    i_valid : In(1)
        Tag of the input beat; comes out as ``o_valid`` after :attr:`latency` ``en`` beats.
    scores : In(data.ArrayLayout(unsigned(config.score_bits), 9))
        The window, row-major, centre at index 4; non-corners 0.
    o_valid : Out(1)
        ``i_valid`` delayed.
    keep : Out(1)
        The centre is a corner and survives: its score is greater than each of the 8 others.
    """

    #: En-cycles from input to output.
    LATENCY = 1
    assert LATENCY == model_timing.NMS

    def __init__(self, config):
        if not isinstance(config, OrbConfig):
            raise TypeError(f"Configuration must be an OrbConfig, not {config!r}")
        self._config = config
        super().__init__({
            "en":      In(1),
            "i_valid": In(1),
            "scores":  In(data.ArrayLayout(unsigned(config.score_bits), WINDOW)),
            "o_valid": Out(1),
            "keep":    Out(1),
        })

    @property
    def config(self):
        """The configuration this NMS was built for."""
        return self._config

    @property
    def latency(self):
        """``en`` beats from an input to the outputs that depend on it."""
        return 1

    def elaborate(self, platform):
        m = Module()
        centre = self.scores[CENTRE]
        greater = Signal(WINDOW - 1)
        m.d.comb += [greater[j].eq(centre > self.scores[i])
                     for j, i in enumerate(i for i in range(WINDOW) if i != CENTRE)]
        with m.If(self.en):
            m.d.sync += [self.o_valid.eq(self.i_valid), self.keep.eq(greater.all())]
        return m
