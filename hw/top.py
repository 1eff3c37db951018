"""The accelerator: AXI4-Stream video in, keypoint records out (one pixel per clock).

Stages and their alignment follow ``docs/architecture.md``. Every stage advances on one enable
``en`` (an accepted pixel or a flush step), so the whole pipeline has fixed latencies counted in
``en`` cycles; ``pos[k]`` is the position of the beat accepted ``k`` en-cycles ago and every
stage finds its centre as a constant offset from it:

=========================  =======================================  ===================
stage                      output at                                centre offset
=========================  =======================================  ===================
raw line buffer (37 rows)  1                                        column at x
FAST (7x7 window + PE)     ``fast_stage``                           (3, 3) or (6, 6)
NMS (score lines + 3x3)    ``candidate_stage``                      FAST + (1, 1)
moments (tag at stage 1)   1 + L_moments                            (15, 21)
Gaussian                   1 + L_gauss, then ``blur_delay``         (3, 3)
BRIEF (blurred 37 rows)    ``record_stage``                         (21, 21)
=========================  =======================================  ===================

The orientation bin of a keypoint tagged at stage 1 (moments centre) must meet its patch, which
completes 6 beats later at the BRIEF input; ``blur_delay`` and ``bin_delay`` make them meet.
"""

from amaranth.hdl import Cat, Module, Mux, Signal, signed
from amaranth.lib import data, wiring
from amaranth.lib.fifo import SyncFIFOBuffered
from amaranth.lib.wiring import In, Out

from orbacc.model import brief as model_brief
from orbacc.model import fast as model_fast
from orbacc.model import moments as model_moments
from orbacc.model import records
from orbacc.model.config import PIXEL_BITS, OrbConfig
from orbacc.model.timing import DESCRIPTION_OFFSET as _DESC
from orbacc.model.timing import timing

from .brief import Brief
from .cells import Cells
from .cordic import Cordic
from .fast import Fast
from .gaussian import Gaussian
from .linebuffer import LineBuffer, Window
from .moments import Moments
from .nms import Nms
from .video import VideoIn, axis_signature

__all__ = ["OrbTop", "timing", "status_layout"]

#: Rows of the raw and blurred line buffers: the patch side (2 * 18 + 1).
_ROWS = 2 * model_brief.REACH + 1


def status_layout(config):
    """Peak occupancies since reset: what ``orbacc cycles`` reads to size the buffers."""
    return data.StructLayout({
        "peak_keypoint_queue": range(config.keypoint_queue_depth + 1),
        "peak_band_records":   range(config.band_depth + 1),
        "peak_event_queue":    range(5),
        "peak_output_queue":   range(9),
    })


class OrbTop(wiring.Component):
    """ORB feature extractor for one configuration.

    Members
    -------
    s_axis : In(axis_signature(8))
        Video: ``tuser[0]`` = start of frame, ``tlast`` = end of line.
    m_axis : Out(axis_signature(records.BEAT_BITS))
        Keypoint records, then a footer with ``tlast`` (``orbacc.model.records``).
    threshold_high, threshold_low : In(8)
        Run-time thresholds, sampled at each start of frame.
    """

    def __init__(self, config):
        try:
            self._check(config)
        except (TypeError, ValueError):
            # A rejected component was never meant to be used: silence Amaranth's unused warning.
            self._MustUse__silence = True
            raise
        self._config = config
        self._timing = timing(config)
        super().__init__({
            "s_axis":         In(axis_signature(PIXEL_BITS)),
            "m_axis":         Out(axis_signature(records.BEAT_BITS)),
            "threshold_high": In(8, init=config.threshold_high),
            "threshold_low":  In(8, init=config.threshold_low),
            "status":         Out(status_layout(config)),
        })

    @staticmethod
    def _check(config):
        if not isinstance(config, OrbConfig):
            raise TypeError(f"Configuration must be an OrbConfig, not {config!r}")
        config.require_exact("the generator")
        if config.pixels_per_clock != 1:
            raise ValueError(f"pixels_per_clock must be 1 (2, 4 and 8 are not built yet), "
                             f"not {config.pixels_per_clock}")
        if config.levels != 1:
            raise ValueError(f"levels must be 1 (the pyramid is not built in hardware yet), "
                             f"not {config.levels}")

    @property
    def config(self):
        return self._config

    @property
    def timing(self):
        return dict(self._timing)

    def elaborate(self, platform):
        m = Module()
        cfg = self._config
        t = self._timing
        w, h = cfg.width, cfg.height
        cw = cfg.x_bits + 2                                  # signed centre coordinates

        m.submodules.video = video = VideoIn(cfg, flush=t["flush"])
        m.submodules.cells = cells = Cells(cfg)
        wiring.connect(m, wiring.flipped(self.s_axis), video.s_axis)
        wiring.connect(m, cells.m_axis, wiring.flipped(self.m_axis))
        m.d.comb += [video.threshold_high.eq(self.threshold_high),
                     video.threshold_low.eq(self.threshold_low),
                     video.stall.eq(cells.stall)]
        en = video.en

        # -- positions of the beats in flight ---------------------------------------------------
        depth = max(t["record_stage"], t["candidate_stage"]) + 1
        pos_x = [video.x] + [Signal(cfg.x_bits, name=f"pos{k}_x") for k in range(1, depth)]
        pos_y = [video.y] + [Signal(len(video.y), name=f"pos{k}_y") for k in range(1, depth)]
        with m.If(en):
            for k in range(1, depth):
                m.d.sync += [pos_x[k].eq(pos_x[k - 1]), pos_y[k].eq(pos_y[k - 1])]

        def centre(stage, ox, oy, name):
            cx = Signal(signed(cw), name=f"{name}_x")
            cy = Signal(signed(cw), name=f"{name}_y")
            m.d.comb += [cx.eq(pos_x[stage] - ox), cy.eq(pos_y[stage] - oy)]
            return cx, cy

        def delay(sig, n, name):
            for k in range(n):
                nxt = Signal.like(sig, name=f"{name}_d{k + 1}")
                with m.If(en):
                    m.d.sync += nxt.eq(sig)
                sig = nxt
            return sig

        # -- raw line buffer, Gaussian, blurred line buffer -------------------------------------
        m.submodules.raw_lines = raw = LineBuffer(cfg, rows=_ROWS, transparent=False)
        m.d.comb += [raw.en.eq(en), raw.x.eq(video.x), raw.i.eq(video.pixel)]
        raw_col = raw.o[0]

        m.submodules.gaussian = gauss = Gaussian(cfg)
        m.d.comb += gauss.en.eq(en)
        for r in range(7):
            m.d.comb += gauss.i[0][r].eq(raw_col[_ROWS - 7 + r])
        blurred = delay(gauss.o[0], t["blur_delay"], "blurred")
        blur_x = pos_x[1 + Gaussian.LATENCY + t["blur_delay"]]
        m.submodules.blur_lines = blur = LineBuffer(cfg, rows=_ROWS, transparent=False)
        m.d.comb += [blur.en.eq(en), blur.x.eq(blur_x), blur.i[0].eq(blurred)]
        blur_col = blur.o[0]

        # -- FAST, score lines, NMS ---------------------------------------------------------------
        fast_col = blur_col if cfg.blur_before_fast else raw_col
        fast_in = t["brief_in"] if cfg.blur_before_fast else 1
        m.submodules.fast_window = fwin = Window(7, 7)
        m.d.comb += fwin.en.eq(en)
        for r in range(7):
            m.d.comb += fwin.i[0][r].eq(fast_col[_ROWS - 7 + r])
        m.submodules.fast = fast = Fast(cfg)
        m.d.comb += [fast.en.eq(en), fast.i_valid.eq(1), fast.centre.eq(fwin.o[3][3]),
                     fast.t_low.eq(video.t_low), fast.t_high.eq(video.t_high)]
        for i, (dx, dy) in enumerate(model_fast.RING):
            m.d.comb += fast.ring[i].eq(fwin.o[3 + dy][3 + dx])
        assert fast_in + Window.LATENCY + Fast.LATENCY == t["fast_stage"]

        fo = t["fast_offset"]
        fx, fy = centre(t["fast_stage"], fo, fo, "fast_centre")
        tested = Signal(name="tested")
        m.d.comb += tested.eq((fx >= 3) & (fx <= w - 4) & (fy >= 3) & (fy <= h - 4))
        sbits = cfg.score_bits
        m.submodules.score_lines = slines = LineBuffer(cfg, rows=3, bits=sbits + 1,
                                                       transparent=False)
        score_in = Signal(sbits + 1, name="score_in")
        m.d.comb += score_in.eq(Mux(tested & fast.corner, Cat(fast.score, fast.strong), 0))
        m.d.comb += [slines.en.eq(en), slines.x.eq(pos_x[t["fast_stage"]]), slines.i[0].eq(score_in)]
        m.submodules.score_window = swin = Window(3, 3, bits=sbits + 1)
        m.d.comb += swin.en.eq(en)
        for r in range(3):
            m.d.comb += swin.i[0][r].eq(slines.o[0][r])
        m.submodules.nms = nms = Nms(cfg)
        m.d.comb += [nms.en.eq(en), nms.i_valid.eq(1)]
        for r in range(3):
            for col in range(3):
                m.d.comb += nms.scores[3 * r + col].eq(swin.o[r][col][:sbits])
        nms_score = delay(swin.o[1][1][:sbits], Nms.LATENCY, "nms_score")
        nms_strong = delay(swin.o[1][1][sbits], Nms.LATENCY, "nms_strong")

        co = t["candidate_offset"]
        kx, ky = centre(t["candidate_stage"], co, co, "candidate")
        b = cfg.border
        inside = Signal(name="inside_border")
        m.d.comb += inside.eq((kx >= b) & (kx < w - b) & (ky >= b) & (ky < h - b))
        m.d.comb += [cells.en.eq(en), cells.c_valid.eq(nms.keep & inside),
                     cells.c_x.eq(kx), cells.c_y.eq(ky), cells.c_score.eq(nms_score),
                     cells.c_strong.eq(nms_strong)]

        # -- keypoints waiting for their description --------------------------------------------
        kp_fields = [cfg.x_bits, cfg.y_bits, sbits, 1]
        # The queue is a block RAM FIFO followed by a three-entry FIFO in flip-flops (``head``;
        # three, since Amaranth gives two entries a zero-width address, which lint rejects),
        # so that the comparison of the head with the moments centre, which decides ``tag`` and
        # the pop, starts at flip-flops rather than at a block RAM's slow output. Together they
        # hold keypoint_queue_depth entries and their levels add up to the one queue's.
        assert cfg.keypoint_queue_depth >= 4          # 9 * ceil(width / 2) or bands of records
        m.submodules.keypoints = kq = SyncFIFOBuffered(width=sum(kp_fields),
                                                       depth=cfg.keypoint_queue_depth - 3)
        m.submodules.keypoint_head = kh = SyncFIFOBuffered(width=sum(kp_fields), depth=3)
        m.d.comb += [kq.w_en.eq(cells.k_valid),
                     kq.w_data.eq(Cat(kx[:cfg.x_bits], ky[:cfg.y_bits], nms_score, nms_strong)),
                     kh.w_en.eq(kq.r_rdy), kh.w_data.eq(kq.r_data), kq.r_en.eq(kh.w_rdy)]
        peak_kq = self.status.peak_keypoint_queue
        kq_level = Signal(range(cfg.keypoint_queue_depth + 1), name="keypoint_queue_level")
        m.d.comb += kq_level.eq(kq.level + kh.level)
        with m.If(kq_level > peak_kq):
            m.d.sync += peak_kq.eq(kq_level)
        m.d.comb += [self.status.peak_band_records.eq(cells.peak_band),
                     self.status.peak_event_queue.eq(cells.peak_events),
                     self.status.peak_output_queue.eq(cells.peak_output)]
        head_x = kh.r_data[:cfg.x_bits]
        head_y = kh.r_data[cfg.x_bits:cfg.x_bits + cfg.y_bits]
        head_rest = kh.r_data[cfg.x_bits + cfg.y_bits:]
        mx, my = centre(1, model_moments.RADIUS, _DESC, "moments_centre")
        tag = Signal(name="moments_tag")
        m.d.comb += [tag.eq(en & kh.r_rdy & (mx == head_x) & (my == head_y)),
                     kh.r_en.eq(tag)]

        # -- orientation --------------------------------------------------------------------------
        m.submodules.moments = mom = Moments(cfg)
        m.d.comb += [mom.en.eq(en), mom.i_valid.eq(tag)]
        for r in range(2 * model_moments.RADIUS + 1):
            m.d.comb += mom.column[r].eq(raw_col[r])
        m.submodules.cordic = cordic = Cordic(cfg)
        m.d.comb += [cordic.en.eq(en), cordic.i_valid.eq(mom.o_valid),
                     cordic.m10.eq(mom.m10), cordic.m01.eq(mom.m01)]
        bin_valid = delay(cordic.o_valid, t["bin_delay"], "bin_valid")
        bin_value = delay(cordic.bin, t["bin_delay"], "bin")

        # Score and strong flag travel in order from the tag to the record.
        m.submodules.pending = pending = SyncFIFOBuffered(width=sbits + 1, depth=16)
        m.d.comb += [pending.w_en.eq(tag), pending.w_data.eq(head_rest)]

        # -- descriptor and record ---------------------------------------------------------------
        m.submodules.brief = brief = Brief(cfg)
        m.d.comb += [brief.en.eq(en), brief.column.eq(blur_col),
                     brief.i_valid.eq(bin_valid), brief.i_bin.eq(bin_value)]
        rec_bin = delay(bin_value, Brief.LATENCY, "record_bin")
        rx, ry = centre(t["record_stage"], _DESC, _DESC, "record")
        # The description row of the beat entering the record stage next, kept in a register
        # that advances with the beat (from stage record_stage - 2): it decides ``stall``, and
        # so ``en``, and a subtraction less in front of ``en`` is a shorter critical path.
        nstage = t["record_stage"] - 1
        assert nstage >= 2
        n_row = Signal(signed(cfg.y_bits + 2), name="next_record_row",
                       init=-_DESC)                          # its value for pos_y = 0 (reset)
        with m.If(en):
            m.d.sync += n_row.eq(Mux(pos_y[nstage - 1] < h, pos_y[nstage - 1] - _DESC, -1))
        m.d.comb += [
            pending.r_en.eq(en & brief.o_valid),
            cells.w_valid.eq(brief.o_valid), cells.w_x.eq(rx), cells.w_y.eq(ry),
            cells.w_score.eq(pending.r_data[:sbits]), cells.w_strong.eq(pending.r_data[sbits]),
            cells.w_bin.eq(rec_bin), cells.w_descriptor.eq(brief.descriptor),
            # Flush beats (row ``height``) open no band: the frame's last band stays open
            # until ``frame_done`` closes it, and a stale flush beat can not open one later.
            cells.n_row.eq(n_row),
            cells.frame_done.eq(video.frame_done),
            cells.errors.eq(video.errors),
        ]
        return m
