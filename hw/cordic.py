"""Pipelined integer CORDIC from moments to an angle bin (the hardware of ``model/cordic.py``).

The model's docstring is the specification; this component performs its steps one register
stage each, so that it accepts one pair of moments per ``en`` cycle:

========  =============================================================================
stage     registers (``k`` = 1 .. n, n = ``config.cordic_stages``)
========  =============================================================================
fold      ``x_0, y_0, z_0``: the moments shifted left by G, negated when ``m10 < 0`` (z
          then starts at half a turn, ``B * 2**(F-1)``); ``zero_0`` marks ``(0, 0)``
stage k   ``x_k, y_k, z_k``: micro-rotation ``k-1`` with the generation-time constant
          ``A[k-1]`` of :func:`orbacc.model.cordic.angle_table`; the last stage keeps only
          ``z_n`` (nothing reads its x and y)
round     ``bin``: ``(z_n + 2**(F-1)) >> F``, plus B when negative, 0 for ``(0, 0)``
========  =============================================================================

Every stage also carries the ``zero`` flag and the ``valid`` tag. The latency is n + 2.
"""

from amaranth.hdl import Module, Mux, Signal, signed, unsigned
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from orbacc.model import cordic as model
from orbacc.model.config import ConfigError, OrbConfig
from orbacc.model.moments import MOMENT_BITS
from orbacc.model import timing as model_timing

__all__ = ["Cordic"]


def _add_sub(a, b, subtract):
    """Return ``a - b`` if ``subtract`` else ``a + b`` as one adder, ``a + (b ^ -s) + s``.

    Two adders and a multiplexer would compute the same; this form maps onto one carry chain
    with the inversion in front of it.
    """
    return a + (b ^ Mux(subtract, -1, 0)) + subtract


class Cordic(wiring.Component):
    """Turn intensity-centroid moments into an angle bin, one pair per ``en`` cycle.

    Bit-exact with :func:`orbacc.model.cordic.to_bin`. Each stage is a register that advances
    when ``en`` is 1 and holds otherwise; ``i_valid`` travels with its moments to ``o_valid``.

    Parameters
    ----------
    config : OrbConfig
        A bit-exact configuration (integer ``angle_bins``).

    Attributes
    ----------
    en : Signal, in
        Advance the pipeline this cycle.
    i_valid : Signal, in
        Tag of the moments presented this cycle.
    m10, m01 : Signal(signed(MOMENT_BITS)), in
        Moments, as ``orbacc.model.moments.moments`` returns them.
    o_valid : Signal, out
        Tag of the moments whose bin is on ``bin``.
    bin : Signal(unsigned(config.bin_bits)), out
        Angle bin, 0 .. ``angle_bins - 1``.

    Raises
    ------
    TypeError
        If ``config`` is not an :class:`OrbConfig`.
    ConfigError
        If the configuration is not bit-exact (``angle_bins=None``).
    """

    def __init__(self, config):
        # A rejected component was never meant to be used: silence Amaranth's unused warning.
        if not isinstance(config, OrbConfig):
            self._MustUse__silence = True
            raise TypeError(f"Configuration must be an OrbConfig, not {config!r}")
        try:
            config.require_exact("the CORDIC")
        except ConfigError:
            self._MustUse__silence = True
            raise
        self._config = config
        self._angles = model.angle_table(config)
        super().__init__({
            "en":      In(1),
            "i_valid": In(1),
            "m10":     In(signed(MOMENT_BITS)),
            "m01":     In(signed(MOMENT_BITS)),
            "o_valid": Out(1),
            "bin":     Out(unsigned(config.bin_bits)),
        })

    @property
    def config(self):
        """Configuration the component was built for."""
        return self._config

    @property
    def angles(self):
        """Per-stage angle constants ``A[i]`` (bins * 2**F), fixed at generation time."""
        return self._angles

    @property
    def latency(self):
        """``en`` cycles from moments on the inputs to their bin on ``bin``: stages + 2.

        Moments sampled by the rising edge of an ``en = 1`` cycle appear on ``bin`` and
        ``o_valid`` right after the ``latency``-th ``en = 1`` edge counting that one.
        """
        return model_timing.cordic(self._config)

    def elaborate(self, platform):
        m = Module()
        config = self._config
        bins, guard, frac = config.angle_bins, config.cordic_guard, config.cordic_frac
        xy = signed(model.xy_bits(config))
        zs = signed(model.z_bits(config))

        # Data registers need no reset: the tag (valid) says when they mean something.
        def stage(k, with_xy=True):
            x = Signal(xy, name=f"x_{k}", reset_less=True) if with_xy else None
            y = Signal(xy, name=f"y_{k}", reset_less=True) if with_xy else None
            z = Signal(zs, name=f"z_{k}", reset_less=True)
            zero = Signal(name=f"zero_{k}", reset_less=True)
            valid = Signal(name=f"valid_{k}")
            return x, y, z, zero, valid

        # -- fold: into the right half-plane, x >= 0 -------------------------------------------
        x, y, z, zero, valid = stage(0)
        fold = Signal(name="fold")
        m.d.comb += fold.eq(self.m10 < 0)
        with m.If(self.en):
            m.d.sync += [
                x.eq(_add_sub(0, self.m10, fold) << guard),
                y.eq(_add_sub(0, self.m01, fold) << guard),
                z.eq(Mux(fold, bins << (frac - 1), 0)),
                zero.eq((self.m10 == 0) & (self.m01 == 0)),
                valid.eq(self.i_valid),
            ]

        # -- vectoring stages: drive y to 0, accumulating the angle in z -----------------------
        n = config.cordic_stages
        for i, a in enumerate(self._angles):
            last = i == n - 1
            x_n, y_n, z_n, zero_n, valid_n = stage(i + 1, with_xy=not last)
            cw = Signal(name=f"cw_{i}")  # y > 0: turn by -A[i] towards the x axis, z += A[i]
            m.d.comb += cw.eq(y > 0)
            with m.If(self.en):
                m.d.sync += [
                    zero_n.eq(zero),
                    valid_n.eq(valid),
                    z_n.eq(z + Mux(cw, a, -a)),
                ]
                if not last:
                    m.d.sync += [
                        x_n.eq(_add_sub(x, y >> i, ~cw)),
                        y_n.eq(_add_sub(y, x >> i, cw)),
                    ]
            x, y, z, zero, valid = x_n, y_n, z_n, zero_n, valid_n

        # -- round to the nearest bin (half up), wrap the negative side ------------------------
        # The stages turn by at most 99.9 degrees either way from the folded start (0 or 180),
        # so the rounded angle lies in -B/2 .. 4B/5 bins for any stage count: the modulo is one
        # conditional +B.
        nearest = Signal(signed(model.z_bits(config) - frac + 1), name="nearest")
        m.d.comb += nearest.eq((z + (1 << (frac - 1))) >> frac)
        with m.If(self.en):
            m.d.sync += [
                self.bin.eq(Mux(zero, 0, Mux(nearest < 0, nearest + bins, nearest))),
                self.o_valid.eq(valid),
            ]
        return m
