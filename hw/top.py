"""The accelerator: AXI4-Stream video in, keypoint records out (1, 2, 4 or 8 pixels per clock).

Stages and their alignment follow ``docs/architecture.md``. Every stage of the pixel pipeline
advances on one enable ``en`` (an accepted pixel or a flush step), so it has fixed latencies
counted in ``en`` cycles; ``pos[k]`` is the position of the beat accepted ``k`` en-cycles ago
and every stage finds its centre as a constant offset from it.

With ``pixels_per_clock`` = 2 a beat holds two columns: ``pos[k]`` is then its left column,
every 2-D stage has two lanes, and the differences from one lane are in ``docs/architecture.md``
("Two pixels per clock, built"): a keypoint starts with its lane, its bin comes after its
capture (``late_bin``), and the stall is the next cycle's condition rather than a register.
At 4 and 8 (``wide``; "Four and eight pixels per clock, built") the cell filter takes every
lane of a beat, the keypoints of one beat start one a cycle while the stream waits, the
moments are taken at their output, P / 2 CORDICs serve pairs of lanes and the engines set
their evaluations up in start order.

The enable is a register (a copy per group of stages), and so is the beat: the input
(``VideoIn``) decides in one cycle what the pipeline does in the next, from a ``stall`` that
is itself a register, loaded in the cycle before with the pipeline's condition for the cycle
after next (the engines' and the output's, from what each becomes). So no logic lies between
a stage register and its enable, and ``s_axis.tready`` depends on registers only.

=========================  =======================================  ===================
stage                      output at                                centre offset
=========================  =======================================  ===================
raw line buffer            2 (block RAM, output register)           column at x
FAST (7x7 window + PE)     ``fast_stage``                           (3, 3) or (6, 6)
NMS (score lines + 3x3)    ``candidate_stage``                      FAST + (1, 1)
engine start (patch)       ``start_stage``                          (-15, 21 + D)
moments (tag at stage 2)   2 + L_moments                            (15, 21 + D)
Gaussian                   2 + L_gauss, then ``blur_delay``         (3, 3)
=========================  =======================================  ===================

D is ``start_rows``: every description waits D rows for its band's cell decision, so the raw
and blurred line buffers hold ``37 + D`` rows (``line_rows``); the patch and the moments' disc
are read from their oldest rows. A kept keypoint waits in the cell filter's queue
(``Cells``) until its band is decided, and a survivor then until the blurred column 18 left
of it reaches the descriptor engines (``start_stage``); a free engine copies its 37 columns as
they pass, the moments are tagged ``moments_delay`` beats later, and the bin reaches the
engine with the patch's next-to-last column. The engine's evaluation then runs on its own
clock cycles (256 pairs, one per cycle), and the records go out (``Records``) in start order,
which is the raster order of the survivors.
"""

from amaranth.hdl import Array, Cat, Const, Module, Mux, Signal, signed
from amaranth.lib import data, stream, wiring
from amaranth.lib.fifo import SyncFIFOBuffered
from amaranth.lib.wiring import In, Out

from orbacc.model import brief as model_brief
from orbacc.model import fast as model_fast
from orbacc.model import moments as model_moments
from orbacc.model import records
from orbacc.model.config import PIXEL_BITS, OrbConfig
from orbacc.model.timing import DESCRIPTION_OFFSET as _DESC
from orbacc.model.timing import START_OFFSET
from orbacc.model.timing import timing

from .cells import Cells
from .cordic import Cordic
from .engine import BriefEngine
from .fast import Fast
from .gaussian import Gaussian
from .linebuffer import LineBuffer, Window
from .moments import Moments
from .nms import Nms
from .records import Records
from .video import VideoIn, axis_signature

__all__ = ["OrbTop", "timing", "status_layout", "band_signature"]

#: Rows of the patch (2 * 18 + 1), the oldest rows of the blurred line buffer.
_SIDE = 2 * model_brief.REACH + 1


def band_signature(config):
    """The stream of a level core's band counts (``OrbTop(..., band_counts=True).bands``)."""
    return stream.Signature(range(config.band_depth + 1), always_ready=True)


def status_layout(config):
    """Peak occupancies since reset: what ``orbacc cycles`` reads to size the buffers.

    Those of level 0's core in a pyramid, and then ``peak_level<l>_queue``: the most record
    beats waiting for the merge in level l's queue (:attr:`OrbConfig.level_queue_depth`)."""
    fields = {
        "peak_keypoint_queue": range(config.keypoint_queue_depth + 1),
        "peak_band_records":   range(config.band_depth + 1),
        "peak_output_queue":   range(config.output_queue_depth + 1),
    }
    if config.levels > 1:
        fields.update((f"peak_level{lv}_queue", range(config.level_queue_depth + 1))
                      for lv in range(config.levels))
    return data.StructLayout(fields)


class OrbTop(wiring.Component):
    """ORB feature extractor for one configuration.

    Members
    -------
    s_axis : In(axis_signature(8 * P))
        Video, P = ``pixels_per_clock`` pixels a beat (lane 0, the leftmost, in bits 0..7):
        ``tuser[0]`` = start of frame, ``tlast`` = end of line.
    m_axis : Out(axis_signature(records.BEAT_BITS))
        Keypoint records, then a footer with ``tlast`` (``orbacc.model.records``).
    threshold_high, threshold_low : In(8)
        Run-time thresholds, sampled at each start of frame.
    status : Out(status_layout(config))
        Peak occupancies since reset (of level 0 in a pyramid).
    bands : Out(stream.Signature(range(band_depth + 1), always_ready=True))
        With ``band_counts`` only: the records of each band (``band_rows`` rows), in band
        order, each count as soon as every keypoint of the band has started or been dropped.
        A pyramid's merge takes exactly that many records of a level before it turns to the
        next band of the model's order (``orbacc.hw.pyramid``).

    With ``config.levels`` > 1 the component is the pyramid (``orbacc.hw.pyramid``): the same
    ports, with every level's records and footers on ``m_axis``.
    """

    def __init__(self, config, *, band_counts=False):
        try:
            self._check(config)
        except (TypeError, ValueError):
            # A rejected component was never meant to be used: silence Amaranth's unused warning.
            self._MustUse__silence = True
            raise
        self._config = config
        self._band_counts = bool(band_counts)
        self._timing = timing(config.level_config(0))
        members = {
            "s_axis":         In(axis_signature(PIXEL_BITS * config.pixels_per_clock)),
            "m_axis":         Out(axis_signature(records.BEAT_BITS)),
            "threshold_high": In(8, init=config.threshold_high),
            "threshold_low":  In(8, init=config.threshold_low),
            "status":         Out(status_layout(config)),
        }
        if band_counts:
            if config.levels != 1:
                raise ValueError(f"Band counts are those of one level, not of "
                                 f"{config.levels} levels")
            members["bands"] = Out(band_signature(config))
        super().__init__(members)

    @staticmethod
    def _check(config):
        if not isinstance(config, OrbConfig):
            raise TypeError(f"Configuration must be an OrbConfig, not {config!r}")
        # The one check of what the hardware builds (orbacc.sim.build applies the same).
        config.require_buildable("the generator")

    @property
    def config(self):
        return self._config

    @property
    def timing(self):
        return dict(self._timing)

    def elaborate(self, platform):
        if self._config.levels > 1:
            from .pyramid import Pyramid
            m = Module()
            m.submodules.pyramid = pyramid = Pyramid(self._config)
            wiring.connect(m, wiring.flipped(self.s_axis), pyramid.s_axis)
            wiring.connect(m, pyramid.m_axis, wiring.flipped(self.m_axis))
            m.d.comb += [pyramid.threshold_high.eq(self.threshold_high),
                         pyramid.threshold_low.eq(self.threshold_low),
                         self.status.eq(pyramid.status)]
            return m
        m = Module()
        cfg = self._config
        t = self._timing
        w, h = cfg.width, cfg.height
        rows = t["line_rows"]
        desc_rows = _DESC + t["start_rows"]                  # rows from a start beat to its keypoint

        m.submodules.video = video = VideoIn(cfg, flush=t["flush"])
        m.submodules.cells = cells = Cells(cfg)
        m.submodules.records = out = Records(cfg)
        cw = max(cfg.x_bits, len(video.y)) + 2               # signed centre coordinates
        wiring.connect(m, wiring.flipped(self.s_axis), video.s_axis)
        wiring.connect(m, out.m_axis, wiring.flipped(self.m_axis))
        engine_stall = Signal(name="engine_stall")
        # A frame ends only with a reserved beat for its footer (``Records``).
        m.d.comb += [video.threshold_high.eq(self.threshold_high),
                     video.threshold_low.eq(self.threshold_low),
                     video.stall.eq(engine_stall)]

        # -- the input beat, registered -----------------------------------------------------------
        # The input decides in this cycle what the pipeline does in the next: its enable and
        # beat are registers, and ``stall`` (from the band buffer and the engines) is the stall
        # condition of the next cycle, computed from next-state values. So no stage register's
        # enable comes from logic: each group of stages has a copy of the enable register.
        # Equal registers with one input are merged back into one by synthesis tools (Yosys
        # ignores ``keep`` on flip-flops), and one register driving every stage is the net
        # that the registered enable exists to avoid. So each copy loads ``video.en`` under a
        # clock enable of its own, ``video.en | copy | term``: whatever ``term`` is, the copy
        # is ``video.en`` of the cycle before (a 1 loads, a 0 loads or is held as 0), but no
        # two copies have the same inputs. The terms are bits of the beat registers.
        beat_x = Signal.like(video.x, name="beat_x")
        beat_y = Signal.like(video.y, name="beat_y")
        bits = list(beat_x) + list(beat_y)
        copies = []

        def enable(name):
            copy = Signal(name=f"en_{name}", attrs={"keep": 1})
            n = len(copies)
            term = bits[n % len(bits)]
            if n >= len(bits):
                term = term & bits[(n // len(bits) + n) % len(bits)]
            with m.If(video.en | copy | term):
                m.d.sync += copy.eq(video.en)
            copies.append(copy)
            return copy

        en = enable("control")
        beat_pixel = Signal.like(video.pixel, name="beat_pixel")
        frame_done = Signal(name="frame_done")
        errors = Signal.like(video.errors, name="frame_errors")
        m.d.sync += [beat_x.eq(video.x), beat_y.eq(video.y), beat_pixel.eq(video.pixel),
                     frame_done.eq(video.frame_done), errors.eq(video.errors)]

        # -- positions of the beats in flight ---------------------------------------------------
        depth = max(t["start_stage"], t["candidate_stage"]) + 1
        pos_x = [beat_x] + [Signal(cfg.x_bits, name=f"pos{k}_x") for k in range(1, depth)]
        pos_y = [beat_y] + [Signal(len(video.y), name=f"pos{k}_y") for k in range(1, depth)]
        en_pos = enable("positions")
        with m.If(en_pos):
            for k in range(1, depth):
                m.d.sync += [pos_x[k].eq(pos_x[k - 1]), pos_y[k].eq(pos_y[k - 1])]

        def centre(stage, ox, oy, name):
            cx = Signal(signed(cw), name=f"{name}_x")
            cy = Signal(signed(cw), name=f"{name}_y")
            m.d.comb += [cx.eq(pos_x[stage] - ox), cy.eq(pos_y[stage] - oy)]
            return cx, cy

        def centres(stage, ox, oy, names):
            """The centres of pos[stage], pos[stage - 1], ... as registers (for pos = 0 at
            reset), one per name: (x, y) pairs.

            The last one loads the centre of the position behind it when the positions move,
            and each one before takes the one behind it, so one subtraction serves them all and
            none lies between them and the logic that reads them (the admission test, the
            engines' stall).
            """
            k = len(names)
            assert stage >= k + 1
            regs = [[Signal(signed(cw), name=f"{n}_{a}", init=-o) for a, o in (("x", ox), ("y", oy))]
                    for n in names]
            with m.If(en_pos):
                m.d.sync += [regs[-1][0].eq(pos_x[stage - k] - ox),
                             regs[-1][1].eq(pos_y[stage - k] - oy)]
                for j in range(k - 1):
                    m.d.sync += [regs[j][0].eq(regs[j + 1][0]), regs[j][1].eq(regs[j + 1][1])]
            return regs

        def delay(sig, n, name, en):
            for k in range(n):
                nxt = Signal.like(sig, name=f"{name}_d{k + 1}")
                with m.If(en):
                    m.d.sync += nxt.eq(sig)
                sig = nxt
            return sig

        # -- raw line buffer, Gaussian, blurred line buffer -------------------------------------
        # With P lanes a beat is P columns: positions are lane 0's column, the line buffers are
        # addressed by beat (x / P), and every 2-D stage has P lanes side by side.
        lanes = cfg.pixels_per_clock
        shift = lanes.bit_length() - 1
        # At four and eight lanes a beat can hold several keypoints that start with it: they
        # start one a cycle while the stream waits (``docs/architecture.md``, "Four and eight
        # pixels per clock").
        wide = lanes >= 4
        m.submodules.raw_lines = raw = LineBuffer(cfg, rows=rows, transparent=False)
        m.d.comb += [raw.en.eq(enable("raw_lines")), raw.x.eq(beat_x >> shift),
                     raw.i.eq(beat_pixel)]
        raw_cols = [raw.o[p] for p in range(lanes)]
        raw_col = raw_cols[0]

        m.submodules.gaussian = gauss = Gaussian(cfg)
        en_gauss = enable("gaussian")
        m.d.comb += gauss.en.eq(en_gauss)
        for p in range(lanes):
            for r in range(7):
                m.d.comb += gauss.i[p][r].eq(raw_cols[p][rows - 7 + r])
        blur_x = pos_x[LineBuffer.LATENCY + Gaussian.LATENCY + t["blur_delay"]]
        m.submodules.blur_lines = blur = LineBuffer(cfg, rows=rows, transparent=False)
        m.d.comb += [blur.en.eq(enable("blur_lines")), blur.x.eq(blur_x >> shift)]
        if lanes == 1:
            blurred = delay(gauss.o[0], t["blur_delay"], "blurred", en_gauss)
            m.d.comb += blur.i[0].eq(blurred)
        else:
            m.d.comb += blur.i.eq(delay(gauss.o.as_value(), t["blur_delay"], "blurred", en_gauss))
        blur_cols = [blur.o[p] for p in range(lanes)]
        blur_col = blur_cols[0]

        # -- FAST, score lines, NMS ---------------------------------------------------------------
        fast_cols = blur_cols if cfg.blur_before_fast else raw_cols
        fast_in = t["brief_in"] if cfg.blur_before_fast else LineBuffer.LATENCY
        # A window of 6 + P columns holds the 7 x 7 neighbourhood of each lane's centre.
        m.submodules.fast_window = fwin = Window(7, 6 + lanes, lanes=lanes)
        m.d.comb += fwin.en.eq(enable("fast_window"))
        for p in range(lanes):
            for r in range(7):
                m.d.comb += fwin.i[p][r].eq(fast_cols[p][rows - 7 + r])
        fasts = []
        en_fast = enable("fast")
        for p in range(lanes):
            fast = Fast(cfg)
            m.submodules["fast" if lanes == 1 else f"fast{p}"] = fast
            m.d.comb += [fast.en.eq(en_fast), fast.i_valid.eq(1),
                         fast.centre.eq(fwin.o[3][3 + p]),
                         fast.t_low.eq(video.t_low), fast.t_high.eq(video.t_high)]
            for i, (dx, dy) in enumerate(model_fast.RING):
                m.d.comb += fast.ring[i].eq(fwin.o[3 + dy][3 + dx + p])
            fasts.append(fast)
        assert fast_in + Window.LATENCY + Fast.LATENCY == t["fast_stage"]

        fo = t["fast_offset"]
        fx, fy = centre(t["fast_stage"], fo, fo, "fast_centre")
        sbits = cfg.score_bits
        m.submodules.score_lines = slines = LineBuffer(cfg, rows=3, bits=sbits + 1,
                                                       transparent=False)
        en_nms = enable("nms")
        m.d.comb += [slines.en.eq(en_nms), slines.x.eq(pos_x[t["fast_stage"]] >> shift)]
        for p, fast in enumerate(fasts):
            sfx = "" if lanes == 1 else str(p)
            tested = Signal(name=f"tested{sfx}")
            m.d.comb += tested.eq((fx + p >= 3) & (fx + p <= w - 4) & (fy >= 3) & (fy <= h - 4))
            score_in = Signal(sbits + 1, name=f"score_in{sfx}")
            m.d.comb += [score_in.eq(Mux(tested & fast.corner, Cat(fast.score, fast.strong), 0)),
                         slines.i[p].eq(score_in)]
        m.submodules.score_window = swin = Window(3, 2 + lanes, bits=sbits + 1, lanes=lanes)
        m.d.comb += swin.en.eq(en_nms)
        for p in range(lanes):
            for r in range(3):
                m.d.comb += swin.i[p][r].eq(slines.o[p][r])
        keeps, nms_scores, nms_strongs = [], [], []
        for p in range(lanes):
            sfx = "" if lanes == 1 else str(p)
            nms = Nms(cfg)
            m.submodules[f"nms{sfx}"] = nms
            m.d.comb += [nms.en.eq(en_nms), nms.i_valid.eq(1)]
            for r in range(3):
                for col in range(3):
                    m.d.comb += nms.scores[3 * r + col].eq(swin.o[r][col + p][:sbits])
            keeps.append(nms.keep)
            nms_scores.append(delay(swin.o[1][1 + p][:sbits], Nms.LATENCY, f"nms_score{sfx}", en_nms))
            nms_strongs.append(delay(swin.o[1][1 + p][sbits], Nms.LATENCY, f"nms_strong{sfx}",
                                     en_nms))

        # The candidate's centre and that of the beat behind it (the cell filter looks its cell
        # flag up a beat ahead).
        co = t["candidate_offset"]
        (kx, ky), (px1, py1) = centres(t["candidate_stage"], co, co, ["candidate", "precandidate"])
        b = cfg.border
        if lanes == 1:
            inside = Signal(name="inside_border")
            m.d.comb += inside.eq((kx >= b) & (kx < w - b) & (ky >= b) & (ky < h - b))
            m.d.comb += [cells.c_valid.eq(keeps[0] & inside), cells.c_x.eq(kx),
                         cells.c_score.eq(nms_scores[0]), cells.c_strong.eq(nms_strongs[0])]
        else:
            kept = []
            for p in range(lanes):
                inside = Signal(name=f"inside_border{p}")
                m.d.comb += inside.eq((kx + p >= b) & (kx + p < w - b) & (ky >= b) & (ky < h - b))
                kept.append(keeps[p] & inside)
        if lanes >= 4:
            # Up to P / 2 candidates a beat: the cell filter takes every lane.
            m.d.comb += [cells.c_valid.eq(Cat(kept)), cells.c_x.eq(kx),
                         cells.c_strong.eq(Cat(nms_strongs))]
            for p in range(lanes):
                m.d.comb += cells.c_score[p].eq(nms_scores[p])
        elif lanes == 2:
            # NMS keeps no two neighbours, so at two lanes a beat holds one candidate at most.
            m.d.comb += [cells.c_valid.eq(kept[0] | kept[1]),
                         cells.c_x.eq(kx + kept[1]),
                         cells.c_score.eq(Mux(kept[1], nms_scores[1], nms_scores[0])),
                         cells.c_strong.eq(Mux(kept[1], nms_strongs[1], nms_strongs[0]))]
        # The cell flag is read a beat ahead for the beat's lane 0: cells are a multiple of P
        # columns wide, so every lane of a beat is in the same cell.
        m.d.comb += [cells.en.eq(en), cells.c_y.eq(ky), cells.c_row.eq(ky),
                     cells.p_x.eq(px1), cells.p_y.eq(py1),
                     cells.frame_done.eq(frame_done)]
        m.d.comb += [self.status.peak_keypoint_queue.eq(cells.peak_queue),
                     self.status.peak_band_records.eq(cells.peak_band),
                     self.status.peak_output_queue.eq(out.peak_output)]
        head_x, head_y = cells.k_x, cells.k_y
        kp_fields = [cfg.x_bits, cfg.y_bits, sbits, 1]
        head_word = Cat(cells.k_x, cells.k_y, cells.k_score, cells.k_strong)

        # -- descriptor engines -----------------------------------------------------------------
        # A surviving keypoint starts when the blurred column 18 left of it reaches the engines:
        # the beat at start_stage is then START_OFFSET columns left of it and 21 + start_rows
        # rows below. The first free engine takes it. A keypoint can not reach an empty head
        # as its start beat passes: its band is decided DECISION_MARGIN en-cycles before
        # (orbacc.model.timing).
        S = t["start_stage"]
        (sx, sy), (px, py), (qx, qy) = centres(S, -START_OFFSET, desc_rows,
                                               ["start_centre", "prestart_centre",
                                                "preprestart_centre"])
        def in_beat(cx, hx):
            """The keypoint of column ``hx`` starts with the beat whose lane 0 starts centre
            ``cx``: ``hx`` is one of the beat's P centres."""
            if lanes == 1:
                return cx == hx
            d = hx - cx
            return (d >= 0) & (d < lanes)

        # match: the head is the keypoint of the start stage's beat. A register, loaded with
        # what it will be in the next cycle (below, once the pop is known), so that the start
        # that every engine, the records and the queues take compares nothing: the comparison
        # behind it was the full core's longest path on ECP5.
        match = Signal(name="start_match")
        # Engines in pairs share one rotation table: a ROM with a read port for each of them
        # (block RAMs have two), half the table memories of a table per engine.
        engines = []
        for i in range(cfg.engines):
            m.submodules[f"engine{i}"] = eng = BriefEngine(cfg, own_table=False,
                                                           late_bin=lanes > 1,
                                                           in_order=wide)
            engines.append(eng)
        for j in range(0, cfg.engines, 2):
            pair = engines[j:j + 2]
            for n, mem in enumerate(pair[0].table_memories()):
                m.submodules[f"table{j // 2}_{n}"] = mem
                for eng in pair:
                    port = mem.read_port()
                    m.d.comb += [port.addr.eq(eng.t_addr), eng.t_data[n].eq(port.data)]
        free = Signal(cfg.engines, name="engine_free")
        m.d.comb += free.eq(Cat(~eng.busy for eng in engines))
        # Every engine busy: the pipeline waits for one, unless all of them are still copying
        # patches, which only the stream moving on can complete: then the keypoint is dropped
        # and counted (orbacc.model.engine states the rule). A free engine takes the keypoint
        # only with a beat of the output queue reserved for its record: the stall below holds
        # the pipeline otherwise, so a start needs no test of its own.
        copying = Signal(name="engines_copying")
        # With lanes an engine also waits for its bin after its capture, which the stream must
        # move on for too (``bound``).
        m.d.comb += copying.eq(Cat(eng.capturing if lanes == 1 else eng.bound
                                   for eng in engines).all())
        start = Signal(name="start")
        drop = Signal(name="drop")
        if wide:
            # A start or a drop in any cycle: the engines wait for the start beat's columns
            # (``in_order``), and the records' reservation is tested here (a start may come
            # while the stream waits, where the stall below does not hold it back).
            m.d.comb += [start.eq(match & free.any() & out.room),
                         drop.eq(match & ~free.any() & copying)]
        else:
            m.d.comb += [start.eq(en & match & free.any()),
                         drop.eq(en & match & ~free.any() & copying)]
        m.d.comb += cells.k_pop.eq(start | drop)
        # The input's stall, a register: in this cycle, the pipeline's condition for the cycle
        # after next, which the input then obeys in the next cycle (a keypoint at the start
        # stage that can neither start nor be dropped, or a frame end without a reserved beat
        # for its footer). It is computed from this cycle's registers and decisions: whether
        # the pipeline advances now (``en``) and next (``video.en``), the pop now (after which
        # the keypoint behind the head is the head), the engines taken now, and what each
        # engine, the output and the input become. A keypoint written into the head queue now
        # can not be at the start stage within two cycles (its band was decided
        # DECISION_MARGIN en-cycles before its start), so only the two oldest are compared.
        # So the stall reaches the input from a flip-flop, not through this logic.
        # Each term is built for the three things that can happen now (no pop; a start, which
        # takes the lowest free engine and reserves a beat; a drop) from registers alone, and
        # the pop, the start and ``video.en`` only select, last: no comparison lies behind them.
        en_next = video.en
        pop = start | drop
        first = [free[i] & (~free[:i].any() if i else 1) for i in range(cfg.engines)]
        # The beats at the start stage and the one behind it in the next cycle.
        nsx, nsy = Mux(en, px, sx), Mux(en, py, sy)
        npx, npy = Mux(en, qx, px), Mux(en, qy, py)
        # The head in the next cycle: the one behind it after a pop, or itself. A keypoint
        # written into the head queue now is not at the start stage in the next cycle (see
        # above), so the word written now need not be compared.
        match_hold = Signal(name="start_match_hold")
        match_pop = Signal(name="start_match_pop")
        m.d.comb += [match_hold.eq(cells.k_rdy & in_beat(nsx, head_x) & (nsy == head_y)),
                     match_pop.eq(cells.n_rdy & in_beat(nsx, cells.n_x) & (nsy == cells.n_y))]
        if wide:
            # Keypoints of one beat start in consecutive cycles, so the one written into the
            # head now may be the next cycle's head: the head and the one after it in the
            # next cycle come from the head queue as they will be (``a_*``, ``b_*``).
            head_next = Signal(name="start_head_next")
            second_next = Signal(name="start_second_next")
            m.d.comb += [
                head_next.eq(cells.a_rdy & in_beat(nsx, cells.a_x) & (nsy == cells.a_y)),
                second_next.eq(cells.b_rdy & in_beat(nsx, cells.b_x) & (nsy == cells.b_y)),
            ]
            m.d.sync += match.eq(head_next)
        else:
            m.d.sync += match.eq(Mux(pop, match_pop, match_hold))

        def engines_next(taken):
            """All engines busy, all copying and all copying a column on, in the next cycle,
            with the lowest free engine taken now (``taken``) or none."""
            tk = first if taken else [0] * cfg.engines
            return (Cat(eng.busy_next2 | t for eng, t in zip(engines, tk)).all(),
                    Cat(t | (eng.capturing & ~(en & eng.last_column))
                        for eng, t in zip(engines, tk)).all(),
                    Cat(t | (eng.capturing & ~eng.last_column & ~(en & eng.last_two))
                        for eng, t in zip(engines, tk)).all())

        def stall_case(name, rdy, hx, hy, taken, room):
            busy_n, copying_n, copying_nn = engines_next(taken)
            case = Signal(name=f"stall_next_{name}")
            m.d.comb += case.eq(Mux(en_next,
                                    rdy & in_beat(npx, hx) & (npy == hy)
                                    & Mux(busy_n, ~copying_nn, ~room),
                                    rdy & in_beat(nsx, hx) & (nsy == hy)
                                    & Mux(busy_n, ~copying_n, ~room))
                                | (video.ending_next & ~room))
            return case

        def stall_case_next(name, rdy, hx, hy, taken, room):
            """The pipeline's condition in the next cycle (with lanes): the head then (the one
            behind it after a pop now) at the start stage then, every engine busy then."""
            tk = first if taken else [0] * cfg.engines
            busy_n = Cat(eng.busy_next | t for eng, t in zip(engines, tk)).all()
            copying_n = Cat(t | eng.bound_next for eng, t in zip(engines, tk)).all()
            case = Signal(name=f"stall_{name}")
            # (The frame end waiting now, not the next cycle's: that one depends on the stall.)
            m.d.comb += case.eq((rdy & in_beat(nsx, hx) & (nsy == hy)
                                 & Mux(busy_n, ~copying_n, ~room))
                                | (video.ending & ~room))
            return case

        # No pop: a frame end now reserves a beat; a pop comes with ``en``, never with it.
        room_hold = Mux(frame_done, out.room_next_event, out.room_next)
        if wide:
            # The next cycle's condition: its head can neither start nor be dropped, or
            # another keypoint of the same beat comes after it (the beat waits for it).
            tk = [first[i] & start for i in range(cfg.engines)]
            busy_n = Cat(eng.busy_next | t for eng, t in zip(engines, tk)).all()
            copying_n = Cat(eng.bound_next | t for eng, t in zip(engines, tk)).all()
            room_n = Mux(start | frame_done, out.room_next_event, out.room_next)
            m.d.comb += engine_stall.eq((head_next & (second_next
                                                      | Mux(busy_n, ~copying_n, ~room_n)))
                                        | (video.ending & ~room_n))
        elif lanes == 1:
            hold = stall_case("hold", cells.k_rdy, head_x, head_y, False, room_hold)
            started = stall_case("start", cells.n_rdy, cells.n_x, cells.n_y, True,
                                 out.room_next_event)
            dropped = stall_case("drop", cells.n_rdy, cells.n_x, cells.n_y, False,
                                 out.room_next)
            stall_next = Signal(name="stall_next")
            stall = Signal(name="stall")
            m.d.comb += [stall_next.eq(Mux(pop, Mux(start, started, dropped), hold)),
                         engine_stall.eq(stall)]
            m.d.sync += stall.eq(stall_next)
        else:
            # With lanes two keypoints can start in consecutive beats (x and x + 3 at two
            # lanes), so the condition of the cycle after next would depend on a pop in the
            # next cycle too: the stall is the next cycle's condition instead, from this
            # cycle's registers and decisions (a longer path, as before the registered stall;
            # still none from m_axis.tready).
            hold = stall_case_next("hold", cells.k_rdy, head_x, head_y, False, room_hold)
            started = stall_case_next("start", cells.n_rdy, cells.n_x, cells.n_y, True,
                                      out.room_next_event)
            dropped = stall_case_next("drop", cells.n_rdy, cells.n_x, cells.n_y, False,
                                      out.room_next)
            m.d.comb += engine_stall.eq(Mux(pop, Mux(start, started, dropped), hold))

        # The engine that takes a start is the lowest free one; its number goes into the
        # ``described`` queue beside the keypoint, so that the result is picked by a registered
        # index rather than by an OR of every engine's result gated by its ``o_valid``.
        taker = Signal(range(max(2, cfg.engines)), name="engine_taker")
        for i in reversed(range(cfg.engines)):
            with m.If(free[i]):
                m.d.comb += taker.eq(i)

        # -- orientation: tagged when the moments' disc is centred on the started keypoint -------
        en_orient = enable("orientation")
        m.submodules.moments = mom = Moments(cfg)
        if wide:
            # Two keypoints whose moments come out with the same beat are two or more lanes
            # apart (NMS), so lanes 2g and 2g + 1 share CORDIC g: P / 2 of them.
            cordics = [Cordic(cfg) for _ in range(lanes // 2)]
            for g, cd in enumerate(cordics):
                m.submodules[f"cordic{g}"] = cd
                m.d.comb += cd.en.eq(en_orient)
        else:
            m.submodules.cordic = cordic = Cordic(cfg)
            m.d.comb += cordic.en.eq(en_orient)
        m.d.comb += mom.en.eq(en_orient)
        # The disc is read from the oldest rows of the raw lines: its centre is 21 + start_rows
        # rows above the beat, as the patch's.
        if lanes == 1:
            tag = delay(start, t["moments_delay"], "moments_tag", en_orient)
            m.d.comb += mom.i_valid.eq(tag & en_orient)
            for r in range(2 * model_moments.RADIUS + 1):
                m.d.comb += mom.column[r].eq(raw_col[r])
            m.d.comb += [cordic.i_valid.eq(mom.o_valid),
                         cordic.m10.eq(mom.m10), cordic.m01.eq(mom.m01)]
        elif wide:
            # The moments of every lane come out in every beat; a keypoint's are those of its
            # lane (x mod P) ``moments_tags`` en-cycles after its start (the disc completes
            # before the start here: the tag could not go in with it). The tag carries the
            # engine that took the keypoint; a start while the stream waits enters the tag
            # with the next beat (``pending``), as the engine takes the start beat then.
            for r in range(lanes):
                for v in range(2 * model_moments.RADIUS + 1):
                    m.d.comb += mom.column[r][v].eq(raw_cols[r][v])
            m.d.comb += mom.i_valid.eq(0)
            here = [Signal(name=f"start_lane{r}") for r in range(lanes)]
            outs = []
            for r, d in enumerate(t["moments_tags"]):
                pending = Signal(name=f"moments_pending{r}")
                pending_eng = Signal.like(taker, name=f"moments_pending{r}_engine")
                m.d.comb += here[r].eq(start & (head_x[:shift] == r))
                with m.If(en_orient):
                    m.d.sync += pending.eq(0)
                with m.Elif(here[r]):
                    m.d.sync += [pending.eq(1), pending_eng.eq(taker)]
                tag_in = Signal(1 + len(taker), name=f"moments_tag{r}_in")
                m.d.comb += tag_in.eq(Mux(pending, Cat(1, pending_eng), Cat(here[r], taker)))
                outs.append(delay(tag_in, d, f"moments_tag{r}", en_orient))
            bins = []
            for g, cd in enumerate(cordics):
                lo, hi = outs[2 * g], outs[2 * g + 1]
                eng_in = Signal.like(taker, name=f"cordic{g}_engine_in")
                m.d.comb += [cd.i_valid.eq(lo[0] | hi[0]),
                             cd.m10.eq(Mux(hi[0], mom.m10[2 * g + 1], mom.m10[2 * g])),
                             cd.m01.eq(Mux(hi[0], mom.m01[2 * g + 1], mom.m01[2 * g])),
                             eng_in.eq(Mux(hi[0], hi[1:], lo[1:]))]
                bins.append((cd.o_valid & en_orient, delay(eng_in, cd.latency, f"cordic{g}_engine",
                                                          en_orient), cd.bin))
        else:
            # The tag goes in on the keypoint's lane (x mod P) with the beat that completes its
            # disc, a count of en-cycles after the start that depends on that lane; no two
            # tags meet (they would be neighbours, which NMS does not keep).
            for r, d in enumerate(t["moments_delays"]):
                tag = delay(start & (head_x[:shift] == r), d, f"moments_tag{r}", en_orient)
                m.d.comb += mom.i_valid[r].eq(tag & en_orient)
                for v in range(2 * model_moments.RADIUS + 1):
                    m.d.comb += mom.column[r][v].eq(raw_cols[r][v])
            m10, m01 = mom.m10[0], mom.m01[0]
            for r in range(1, lanes):
                m10 = Mux(mom.o_valid[r], mom.m10[r], m10)
                m01 = Mux(mom.o_valid[r], mom.m01[r], m01)
            m.d.comb += [cordic.i_valid.eq(mom.o_valid.any()), cordic.m10.eq(m10),
                         cordic.m01.eq(m01)]
        if not wide:
            bin_valid = delay(cordic.o_valid, t["bin_delay"], "bin_valid", en_orient)
            bin_value = delay(cordic.bin, t["bin_delay"], "bin", en_orient)

        taken = Const(0, 1)
        if lanes == 1:
            patch = Cat(blur_col[r] for r in range(_SIDE))        # the oldest 37 blurred rows
        elif wide:
            # The engines set up their evaluations one a cycle, in start order (two of one
            # beat complete their patches together): the next one's number waits here.
            m.submodules.setups = setups = SyncFIFOBuffered(width=len(taker),
                                                            depth=2 * cfg.engines)
            m.d.comb += [setups.w_en.eq(start), setups.w_data.eq(taker),
                         setups.r_en.eq(Cat(eng.setup for eng in engines).any())]
            start_lane = Signal(shift, name="start_lane")
            m.d.comb += start_lane.eq(head_x - sx)
        else:
            # The bins come in start order, one per en-cycle at most: each goes to the engine
            # that took its keypoint, whose number waits here from the start.
            # (At most one keypoint per engine waits for its bin; SyncFIFOBuffered keeps a
            # word less in its inner queue than its depth, so twice as deep as ``described``.)
            m.submodules.bin_takers = bin_takers = SyncFIFOBuffered(width=len(taker),
                                                                    depth=2 * cfg.engines)
            bin_pulse = Signal(name="bin_pulse")
            m.d.comb += [bin_pulse.eq(bin_valid & en_orient),
                         bin_takers.w_en.eq(start), bin_takers.w_data.eq(taker),
                         bin_takers.r_en.eq(bin_pulse)]
            start_lane = Signal(shift, name="start_lane")
            m.d.comb += start_lane.eq(head_x - sx)
        for i, eng in enumerate(engines):
            # Priority to the lowest free engine.
            en_eng = enable(f"engine{i}")
            m.d.comb += eng.col_valid.eq(en_eng)
            if wide:
                m.d.comb += eng.start.eq(match & out.room & free[i] & ~taken)
                # The bin from the CORDIC whose tag names this engine (one at most).
                value, valid = Const(0, cfg.bin_bits), Const(0, 1)
                for pulse, number, bin_g in bins:
                    mine = pulse & (number == i)
                    value, valid = Mux(mine, bin_g, value), valid | mine
                m.d.comb += [eng.bin.eq(value), eng.bin_valid.eq(valid),
                             eng.go.eq(setups.r_rdy & (setups.r_data == i))]
            else:
                m.d.comb += [eng.start.eq(match & free[i] & ~taken), eng.bin.eq(bin_value)]
            if wide:
                for j in range(lanes):
                    m.d.comb += eng.column[j].eq(Cat(blur_cols[j][r] for r in range(_SIDE)))
                m.d.comb += eng.lane.eq(start_lane)
            elif lanes == 1:
                m.d.comb += [eng.column.eq(patch), eng.bin_valid.eq(bin_valid & en_eng)]
            else:
                for j in range(lanes):
                    m.d.comb += eng.column[j].eq(Cat(blur_cols[j][r] for r in range(_SIDE)))
                m.d.comb += [eng.lane.eq(start_lane),
                             eng.bin_valid.eq(bin_pulse & (bin_takers.r_data == i))]
            taken = taken | free[i]

        # Position, score and strong flag wait in start order for the engine's result; results
        # come in that order too (a patch completes 36 columns after its start, and every
        # evaluation takes as long), at most two per engine outstanding.
        m.submodules.described = described = SyncFIFOBuffered(width=sum(kp_fields) + len(taker),
                                                              depth=2 * cfg.engines)
        done = Signal(name="described_valid")
        result = Signal(256, name="result_descriptor")
        result_bin = Signal(cfg.bin_bits, name="result_bin")
        m.d.comb += [
            described.w_en.eq(start), described.w_data.eq(Cat(head_word, taker)),
            done.eq(Cat(eng.o_valid for eng in engines).any()),
            described.r_en.eq(done),
        ]
        # The result comes from the engine of the queue's head (results come in start order).
        which = described.r_data[sum(kp_fields):]
        m.d.comb += [result.eq(Array(eng.descriptor for eng in engines)[which]),
                     result_bin.eq(Array(eng.o_bin for eng in engines)[which])]

        # -- record -----------------------------------------------------------------------------
        rd = described.r_data
        m.d.comb += [
            out.s_valid.eq(start), out.d_valid.eq(drop),
            out.w_valid.eq(done), out.w_x.eq(rd[:cfg.x_bits]),
            out.w_y.eq(rd[cfg.x_bits:cfg.x_bits + cfg.y_bits]),
            out.w_score.eq(rd[cfg.x_bits + cfg.y_bits:][:sbits]),
            out.w_strong.eq(rd[cfg.x_bits + cfg.y_bits + sbits]),
            out.w_bin.eq(result_bin), out.w_descriptor.eq(result),
            out.frame_done.eq(frame_done),
            out.candidates.eq(cells.candidates), out.overflow.eq(cells.overflow),
            out.errors.eq(errors),
        ]
        if self._band_counts:
            self._bands(m, start, sy, frame_done)
        return m

    def _bands(self, m, start, sy, frame_done):
        """Count the starts of each band and give each count once the band is over.

        Starts come in raster order and the start stage's centre row ``sy`` moves down one
        row at a time, so a band is over once that row is the next band's first: a start in
        that cycle is the next band's (its keypoint is at ``sy``). The bottom bands end with
        the frame (``frame_done`` comes after the last start): their counts follow it, one a
        cycle, the band open at the frame's end first and zeros after it.
        """
        cfg = self._config
        rows = cfg.band_rows
        n = cfg.bands
        closed = Signal(range(n + 1), name="bands_closed")
        count = Signal(range(cfg.band_depth + 1), name="band_starts")
        next_row = Signal.like(sy, name="band_next_row", init=rows)
        closing = Signal(name="bands_closing")
        m.d.comb += self.bands.payload.eq(count)
        with m.If(closing):
            m.d.comb += self.bands.valid.eq(1)
            m.d.sync += [closed.eq(closed + 1), count.eq(0)]
            with m.If(closed == n - 1):
                m.d.sync += [closing.eq(0), closed.eq(0), next_row.eq(rows)]
        with m.Elif(frame_done):
            m.d.sync += [closing.eq(1), count.eq(count + start)]
        with m.Elif((sy == next_row) & (closed < n - 1)):
            m.d.comb += self.bands.valid.eq(1)
            m.d.sync += [closed.eq(closed + 1), count.eq(start), next_row.eq(next_row + rows)]
        with m.Else():
            m.d.sync += count.eq(count + start)
