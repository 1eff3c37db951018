"""The pyramid: every level of ``config.levels`` in one core, from the one input stream
(``orbacc.model.pipeline``: level l is level l - 1 resized).

Each level is a one-level core (``OrbTop`` of ``config.level_config(l)``) with its own line
buffers, FAST, NMS, cells and descriptor engines, at the rate of its image. Level 0 takes the
input; a chain of resizers (``Resize``) makes level l from level l - 1 as the frame arrives,
each level's pixels going both to its core and to the next resizer. A level's core sees an
AXI4-Stream video of its size (start of frame and end of line counted from its pixels). The
records of each level wait in a queue of their own until the merge (``Merge``) takes them in
the model's order of bands, and the frame ends with the level footers and the footer of all
levels.

Flow control: a beat moves into two sinks (a core and a resizer) only when both are ready, so
each level's core or resizer can hold the chain, and through it the input: a level's
descriptor engines or its queue full of records that the merge does not take yet. The queues
(``level_queue_depth`` beats a level) are sized so that the merge's waits, for a band whose
count comes later, do not reach back to the input.

A pyramid builds at one pixel per clock only (the resizers take a pixel a cycle).
"""

from amaranth.hdl import Cat, Module, Mux, Signal
from amaranth.lib import wiring
from amaranth.lib.fifo import SyncFIFOBuffered
from amaranth.lib.wiring import In, Out

from orbacc.model import records
from orbacc.model.config import PIXEL_BITS, OrbConfig

from .merge import Merge
from .resize import Resize
from .top import OrbTop, status_layout
from .video import axis_signature

__all__ = ["Pyramid"]


class Pyramid(wiring.Component):
    """All levels of one configuration: video in, the records of every level out.

    Members
    -------
    s_axis : In(axis_signature(8))
        Video of level 0, as for ``OrbTop``.
    m_axis : Out(axis_signature(records.BEAT_BITS))
        The records of every level in the model's order, then the level footers and the
        footer (``orbacc.model.records``).
    threshold_high, threshold_low : In(8)
        Run-time thresholds of every level, sampled at each level's start of frame.
    status : Out(status_layout(config))
        Level 0's peak occupancies and those of the level queues.
    """

    def __init__(self, config):
        if not isinstance(config, OrbConfig):
            raise TypeError(f"Configuration must be an OrbConfig, not {config!r}")
        if config.levels < 2:
            raise ValueError(f"A pyramid has at least 2 levels, not {config.levels}")
        if config.pixels_per_clock != 1:
            raise ValueError(f"A pyramid takes one pixel per clock, not "
                             f"{config.pixels_per_clock}")
        self._config = config
        super().__init__({
            "s_axis":         In(axis_signature(PIXEL_BITS)),
            "m_axis":         Out(axis_signature(records.BEAT_BITS)),
            "threshold_high": In(8, init=config.threshold_high),
            "threshold_low":  In(8, init=config.threshold_low),
            "status":         Out(status_layout(config)),
        })

    @property
    def config(self):
        return self._config

    def elaborate(self, platform):
        m = Module()
        cfg = self._config
        m.submodules.merge = merge = Merge(cfg)
        wiring.connect(m, merge.m_axis, wiring.flipped(self.m_axis))

        # The stream each level's core and the next resizer take: level 0's is the input.
        src_valid, src_data = self.s_axis.tvalid, self.s_axis.tdata
        src_user, src_last = self.s_axis.tuser, self.s_axis.tlast
        src_ready = self.s_axis.tready
        for lv in range(cfg.levels):
            lc = cfg.level_config(lv)
            core = OrbTop(lc, band_counts=True)
            m.submodules[f"level{lv}"] = core
            m.d.comb += [core.threshold_high.eq(self.threshold_high),
                         core.threshold_low.eq(self.threshold_low)]
            if lv == 0:
                m.d.comb += [self.status.peak_keypoint_queue.eq(core.status.peak_keypoint_queue),
                             self.status.peak_band_records.eq(core.status.peak_band_records),
                             self.status.peak_output_queue.eq(core.status.peak_output_queue)]
            # The level's pixels go to its core and to the next resizer, once both are ready.
            nxt = None
            if lv + 1 < cfg.levels:
                nxt = Resize(cfg, lv + 1)
                m.submodules[f"resize{lv + 1}"] = nxt
            next_ready = nxt.i.ready if nxt is not None else 1
            m.d.comb += [core.s_axis.tvalid.eq(src_valid & next_ready),
                         core.s_axis.tdata.eq(src_data), core.s_axis.tuser.eq(src_user),
                         core.s_axis.tlast.eq(src_last),
                         src_ready.eq(core.s_axis.tready & next_ready)]
            if nxt is not None:
                m.d.comb += [nxt.i.valid.eq(src_valid & core.s_axis.tready),
                             nxt.i.payload.eq(src_data)]
                # The resized level as video: start of frame and end of line from a count of
                # its pixels.
                # A queue of pixels after the resizer lets the level's core (or the next
                # resizer) stall while the resizer goes on, so that a level's engine stall
                # reaches the input only when it outlasts the queue.
                w, h = cfg.level_sizes[lv + 1]
                pixels = SyncFIFOBuffered(width=PIXEL_BITS, depth=cfg.level_pixel_depth)
                m.submodules[f"pixels{lv + 1}"] = pixels
                m.d.comb += [pixels.w_en.eq(nxt.o.valid), pixels.w_data.eq(nxt.o.payload),
                             nxt.o.ready.eq(pixels.w_rdy)]
                x = Signal(range(w), name=f"level{lv + 1}_x")
                y = Signal(range(h), name=f"level{lv + 1}_y")
                src_valid, src_data = pixels.r_rdy, pixels.r_data
                src_user = Signal(name=f"level{lv + 1}_sof")
                src_last = Signal(name=f"level{lv + 1}_eol")
                src_ready = pixels.r_en
                m.d.comb += [src_user.eq((x == 0) & (y == 0)), src_last.eq(x == w - 1)]
                with m.If(pixels.r_rdy & pixels.r_en):
                    m.d.sync += x.eq(x + 1)
                    with m.If(x == w - 1):
                        m.d.sync += [x.eq(0), y.eq(Mux(y == h - 1, 0, y + 1))]

            # The level's records wait for the merge in a queue of their own, and its band
            # counts in another (a count can not wait: the queue holds a frame's bands).
            depth = cfg.level_queue_depth
            queue = SyncFIFOBuffered(width=records.BEAT_BITS + 1, depth=depth)
            m.submodules[f"queue{lv}"] = queue
            m.d.comb += [queue.w_en.eq(core.m_axis.tvalid),
                         queue.w_data.eq(Cat(core.m_axis.tdata, core.m_axis.tlast)),
                         core.m_axis.tready.eq(queue.w_rdy),
                         merge.records[lv].tvalid.eq(queue.r_rdy),
                         merge.records[lv].tdata.eq(queue.r_data[:records.BEAT_BITS]),
                         merge.records[lv].tlast.eq(queue.r_data[records.BEAT_BITS]),
                         queue.r_en.eq(merge.records[lv].tready)]
            peak = getattr(self.status, f"peak_level{lv}_queue")
            with m.If(queue.level > peak):
                m.d.sync += peak.eq(queue.level)
            counts = SyncFIFOBuffered(width=merge.count_bits, depth=lc.band_count_depth)
            m.submodules[f"counts{lv}"] = counts
            m.d.comb += [counts.w_en.eq(core.bands.valid), counts.w_data.eq(core.bands.payload),
                         merge.bands[lv].valid.eq(counts.r_rdy),
                         merge.bands[lv].payload.eq(counts.r_data),
                         counts.r_en.eq(merge.bands[lv].ready)]
        return m
