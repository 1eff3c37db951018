"""The pyramid's output: the records of every level in the model's order, then the footers
(``orbacc.model.pipeline``, "Order" and "Footer"; ``orbacc.model.records``).

The model orders records by band: a band of level l leaves once its release row of the input
frame has arrived, bands on equal rows lower level first, raster order within a band. That
order of (level, band) pairs depends on the configuration alone, so it is a table made at
generation time (:func:`schedule`), and the merge walks it: for each entry it takes the count
of the band's records from that level's ``bands`` stream (``OrbTop(band_counts=True)``), then
exactly that many records from the level's record stream, each with its level written into
its ``level`` field. Since a count comes once every keypoint of its band has started or been
dropped, the merge never waits for a record that a later band's could overtake, and never
needs to see past a band to know it is over (a level with no keypoint for many bands would
otherwise hold every other level up until its next record).

After the last entry each level's stream holds its footer: the merge forwards each as a level
footer (``LEVEL_FOOTER_BIT`` set, the level in the keypoint's ``level`` field), sums the counts,
and ends the frame with the footer of all levels (``errors``: those of any level; the model's
frames have none).
"""

from amaranth.hdl import Array, Cat, Const, Module, Mux, Signal
from amaranth.lib import stream, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from orbacc.model import pipeline, records
from orbacc.model.config import OrbConfig

from .video import axis_signature

__all__ = ["schedule", "Merge"]


#: The levels of the model's order of bands (``orbacc.model.pipeline.band_schedule``).
schedule = pipeline.band_schedule


class Merge(wiring.Component):
    """Records and band counts of every level in, one frame's beats in the model's order out.

    Parameters
    ----------
    config : OrbConfig
        The pyramid's configuration (``levels`` >= 2).

    Members
    -------
    records : In(axis_signature(BEAT_BITS)).array(levels)
        Each level's records, then its footer (``tlast``), as a one-level core writes them.
    bands : In(stream.Signature(16)).array(levels)
        Each level's band counts, in band order (``OrbTop.bands``, through a queue).
    m_axis : Out(axis_signature(BEAT_BITS))
        The frame: records, one level footer per level, the footer.
    """

    def __init__(self, config):
        if not isinstance(config, OrbConfig):
            raise TypeError(f"Configuration must be an OrbConfig, not {config!r}")
        if config.levels < 2:
            raise ValueError(f"Merge needs at least 2 levels, not {config.levels}")
        self._config = config
        self._schedule = schedule(config)
        self._count_bits = max(config.level_config(lv).band_depth
                               for lv in range(config.levels)).bit_length()
        super().__init__({
            "records": In(axis_signature(records.BEAT_BITS)).array(config.levels),
            "bands":   In(stream.Signature(self._count_bits)).array(config.levels),
            "m_axis":  Out(axis_signature(records.BEAT_BITS)),
        })

    @property
    def config(self):
        return self._config

    @property
    def count_bits(self):
        """Bits of a band count on ``bands``."""
        return self._count_bits

    def elaborate(self, platform):
        m = Module()
        levels = self._config.levels
        order = self._schedule
        lbits = max(1, (levels - 1).bit_length())

        # The table is read asynchronously (a few LUTs: one 3-bit entry per band), at the
        # entry index register.
        m.submodules.order = table = Memory(shape=lbits, depth=len(order), init=order)
        port = table.read_port(domain="comb")
        index = Signal(range(len(order) + 1), name="band_index")
        m.d.comb += port.addr.eq(index)

        # The output beat is a register that loads when empty or read, so no logic follows it
        # on m_axis.
        o_valid = Signal(name="out_valid")
        o_data = Signal(records.BEAT_BITS, name="out_data")
        o_last = Signal(name="out_last")
        take = Signal(name="out_take")
        m.d.comb += [take.eq(~o_valid | self.m_axis.tready),
                     self.m_axis.tvalid.eq(o_valid), self.m_axis.tdata.eq(o_data),
                     self.m_axis.tlast.eq(o_last), self.m_axis.tuser.eq(0)]
        with m.If(self.m_axis.tready):
            m.d.sync += o_valid.eq(0)

        level = Signal(lbits, name="level")
        left = Signal(self._count_bits, name="band_left")
        loaded = Signal(name="band_loaded")
        rec = Array(self.records)[level]
        cnt = Array(self.bands)[level]
        f = records.KEYPOINT_FIELDS
        level_bits = Cat(Const(0, f["level"][0]), level)

        g = records.FOOTER_FIELDS
        sums = {k: Signal(32, name=f"total_{k}") for k in records.LEVEL_FOOTER_FIELDS}
        errors = Signal(g["errors"][1], name="total_errors")

        def field(word, name):
            lo, w = g[name]
            return word[lo:lo + w]

        with m.FSM(name="merge"):
            with m.State("bands"):
                m.d.comb += level.eq(port.data)
                with m.If(~loaded):
                    m.d.comb += cnt.ready.eq(1)
                    with m.If(cnt.valid):
                        m.d.sync += [left.eq(cnt.payload), loaded.eq(1)]
                with m.Elif(left == 0):
                    m.d.sync += [loaded.eq(0), index.eq(index + 1)]
                    with m.If(index == len(order) - 1):
                        m.d.sync += index.eq(0)
                        m.next = "footers"
                with m.Else():
                    m.d.comb += rec.tready.eq(take)
                    with m.If(rec.tvalid & take):
                        m.d.sync += [o_valid.eq(1), o_last.eq(0),
                                     o_data.eq(rec.tdata | level_bits), left.eq(left - 1)]
            with m.State("footers"):
                # ``index`` counts the levels here.
                m.d.comb += [level.eq(index), rec.tready.eq(take)]
                with m.If(rec.tvalid & take):
                    word = rec.tdata
                    lf = Cat([field(word, k) if k in sums else Const(0, g[k][1])
                              for k in g])
                    m.d.sync += [o_valid.eq(1), o_last.eq(0),
                                 o_data.eq(lf | level_bits
                                           | Const(1 << records.LEVEL_FOOTER_BIT,
                                                   records.BEAT_BITS)),
                                 errors.eq(errors | field(word, "errors")),
                                 index.eq(index + 1)]
                    m.d.sync += [s.eq(s + field(word, k)) for k, s in sums.items()]
                    with m.If(index == levels - 1):
                        m.d.sync += index.eq(0)
                        m.next = "total"
            with m.State("total"):
                with m.If(take):
                    m.d.sync += [o_valid.eq(1), o_last.eq(1),
                                 o_data.eq(Cat([sums[k] if k in sums else errors for k in g])),
                                 errors.eq(0)]
                    m.d.sync += [s.eq(0) for s in sums.values()]
                    m.next = "bands"
        return m
