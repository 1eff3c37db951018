"""Cycle-accurate model of the accelerator's control: when every beat enters and leaves.

Given the input beats, an input-valid pattern and an output-ready pattern, :func:`simulate`
steps the core's control cycle by cycle exactly as the RTL does and reports the cycle of every
accepted input beat, of every output beat (records and footers) and of every stall. What each
record holds comes from the functional model; only *when* things happen is modelled here.

Conventions
-----------
* Cycle n is the n-th rising clock edge after reset; a transfer happens at cycle n when
  ``tvalid`` and ``tready`` are both high at that edge.
* The source (input driver) holds one beat at a time: at cycle n it starts offering its next
  beat when ``valid(n)`` is true, and keeps ``tvalid`` high until the beat is accepted (AXI).
  ``m_axis.tready`` at cycle n is ``ready(n)``.
* A *stall* is a cycle in which a beat is offered and not accepted.

The control it reproduces (``hw/video.py``, ``hw/cells.py``, ``hw/records.py``, ``hw/top.py``):

* The pixel pipeline advances (``en``) on each accepted pixel, on each padding pixel of a broken
  frame and on each of the ``flush`` steps after a frame (positions that go on in raster
  order below the frame); it holds otherwise. The input decides in cycle n, and the pipeline
  advances in cycle n + 1 (the enable, the beat and ``frame_done`` are registers); the
  input's ``stall`` in cycle n is the pipeline's condition for cycle n + 1, on the
  pipeline's state of that cycle.
* A kept candidate enters the keypoint queue in the en-cycle in which NMS decides it (the
  candidate stage holds the beat ``candidate_offset`` columns and rows after it). The queue's
  oldest keypoint moves into the decision register as soon as that is free, and leaves it
  once the candidate stage's centre row is past its band (or past the last row that can hold
  a candidate): a survivor into the three-entry head queue when it has room, a keypoint its
  cell rule throws away discarded. The keypoint queue is ``hw/queue.py``'s block RAM queue (a
  word written at cycle n can be read from cycle n + 5), the head queue registers (from
  n + 1), the output queue ``amaranth.lib.fifo.SyncFIFOBuffered`` (from n + 2).
* The head keypoint (x, y) starts at the start stage ``start_stage``, in the en-cycle of the
  beat (x - 15, y + 21 + start_rows): the first free engine (lowest index) takes it and
  copies one column per en-cycle; 36 en-cycles later its patch is complete, and counted in
  clock cycles from that one the engine's result comes ``ENGINE_RESULT`` cycles later and
  the engine is free again ``ENGINE_FREE`` cycles later (``orbacc.model.timing``). With every
  engine busy the keypoint is dropped if all of them are still copying
  (``orbacc.model.engine``), else the whole pipeline holds until one is free; with an engine
  free it holds while the output queue has no beat to reserve.
* Records go into the output queue (``output_queue_depth`` beats) as the engines deliver
  them. Every start and every ``frame_done`` reserves a beat: ``used`` counts them, less the
  beats read one cycle late, and a start or frame end may come in the next cycle only while
  ``used <= depth - 2`` (the pipeline, or ``frame_done``, waits otherwise). A frame's footer
  is written once none of its started keypoints has a record to come.

A pyramid (``config.levels`` > 1, ``hw/pyramid.py``) is that core once per level, composed
cycle by cycle as the RTL wires them; every ready in it comes from registers, so each cycle
takes the readies first and then the transfers:

* A level's beat moves only into both of its sinks at once, its core and the next level's
  resizer (``hw/resize.py``): the core's ``tvalid`` is the beat's valid and the resizer's
  ready, so it can fall without a transfer. The resizer's ready is low in the two cycles
  after reset, at its virtual positions, and while its outputs in flight and queued fill its
  16-beat queue; an output comes 11 cycles after the step that completes it into that queue
  (visible two cycles later: 13).
* Each core's records and band counts (``OrbTop._bands``: a band's count in the cycle its
  start stage reaches the next band's first row, the bottom bands' one a cycle after
  ``frame_done``) wait in ``SyncFIFOBuffered`` queues for the merge (``hw/merge.py``), which
  walks its table of bands: a cycle to load a band's count once its queue has one, a record a
  cycle while its output register can load, a cycle to move on; then a level footer per
  level and the footer, a cycle each at least.
"""

import collections
import dataclasses

import numpy as np

from . import cells, engine, fast, nms, pipeline, resize, timing, video
from .gaussian import blur

__all__ = ["Duty", "Sequence", "duty", "pattern_from_dict", "pattern_dict", "Timeline",
           "simulate", "pipeline_timing", "frame_period", "footer_latency", "footer_latency_bound",
           "first_difference"]

_DESC = 21


class Duty:
    """A seeded pattern ``cycle -> bool``, true for about ``fraction`` of cycles.

    ``fraction`` 1 is always true. The pattern is the same for every caller with the same
    arguments (numpy's PCG64, seeded with ``[seed, block]``, drawing blocks of 2**16 uniform
    numbers), so a simulator process can rebuild it from :meth:`to_dict`.
    """

    def __init__(self, fraction, seed=0):
        if (isinstance(fraction, bool) or not isinstance(fraction, (int, float))
                or not 0 < fraction <= 1):
            raise ValueError(f"duty cycle must be in (0, 1], not {fraction!r}")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, not {seed!r}")
        self.fraction, self.seed = float(fraction), seed
        self._blocks = {}

    def __call__(self, cycle):
        if self.fraction == 1:
            return True
        b = cycle >> 16
        block = self._blocks.get(b)
        if block is None:
            rng = np.random.Generator(np.random.PCG64([self.seed, b]))
            block = self._blocks[b] = (rng.random(1 << 16) < self.fraction).tolist()
        return block[cycle & 0xFFFF]

    def to_dict(self):
        return {"duty": self.fraction, "seed": self.seed}


class Sequence:
    """An explicit pattern: ``bits[cycle]`` for the listed cycles, ``then`` afterwards."""

    def __init__(self, bits, then=True):
        self.bits = [bool(b) for b in bits]
        self.then = bool(then)

    def __call__(self, cycle):
        return self.bits[cycle] if cycle < len(self.bits) else self.then

    def to_dict(self):
        return {"bits": "".join("1" if b else "0" for b in self.bits), "then": self.then}


def duty(fraction, seed=0):
    """Return a :class:`Duty` pattern (``cycle -> bool``)."""
    return Duty(fraction, seed)


def pattern_from_dict(spec):
    """Rebuild a :class:`Duty` or :class:`Sequence` from its :meth:`to_dict`."""
    if "bits" in spec:
        return Sequence((c == "1" for c in spec["bits"]), spec.get("then", True))
    return Duty(spec["duty"], spec.get("seed", 0))


def pattern_dict(pattern):
    """The :meth:`to_dict` of a pattern, or ``None`` for "always true"; other callables raise
    ``TypeError`` (a simulator in another process cannot run them)."""
    if pattern is None:
        return None
    if isinstance(pattern, (Duty, Sequence)):
        return pattern.to_dict()
    raise TypeError(f"a pattern for the RTL must be cycles.Duty or cycles.Sequence, "
                    f"not {pattern!r}")


def pipeline_timing(config):
    """The stage numbers of the RTL (:func:`orbacc.model.timing.timing`)."""
    return timing.timing(config)


@dataclasses.dataclass
class Timeline:
    """When things happened.

    Attributes
    ----------
    inputs : list of int
        Cycle of every accepted input beat (pixels and dropped beats), in order.
    outputs : list of (int, bool)
        Cycle of every output beat and whether it is a footer (``tlast``; a pyramid's level
        footers, ``tlast`` 0, are not).
    stalls : list of int
        Cycles in which a beat was offered and not accepted.
    peaks : dict
        Peak occupancies: ``output_queue``, ``band_records`` (most records in one band),
        ``keypoint_queue`` (of level 0's core in a pyramid, as the ``status`` port gives them),
        and in a pyramid ``level<l>_queue``, each level's queue of records for the merge.
    cycles : int
        Cycles until the last footer has left (its cycle + 1).
    simulation : dict or None
        For a timeline measured on the RTL: the simulator's metrics and timings
        (``orbacc.sim.simulate.backends``); None for the model's.
    """

    inputs: list
    outputs: list
    stalls: list
    peaks: dict
    cycles: int
    simulation: dict | None = None

    def to_dict(self):
        return {"inputs": list(self.inputs), "outputs": [[c, bool(f)] for c, f in self.outputs],
                "stalls": list(self.stalls), "peaks": dict(self.peaks), "cycles": self.cycles}

    @classmethod
    def from_dict(cls, d):
        return cls(list(d["inputs"]), [(int(c), bool(f)) for c, f in d["outputs"]],
                   list(d["stalls"]), dict(d["peaks"]), int(d["cycles"]))


def first_difference(want, got):
    """Describe the first difference between two :class:`Timeline` (``want`` the model's), or
    return ``None`` when they are equal."""
    for name in ("inputs", "outputs", "stalls"):
        a, b = getattr(want, name), getattr(got, name)
        if a != b:
            k = next((k for k, (x, y) in enumerate(zip(a, b)) if x != y), min(len(a), len(b)))
            return (f"{name} differ at entry {k} of {len(a)} (model) / {len(b)} (RTL): "
                    f"model {a[k] if k < len(a) else 'none'}, RTL {b[k] if k < len(b) else 'none'}")
    if want.peaks != got.peaks:
        return f"peaks differ: model {want.peaks}, RTL {got.peaks}"
    if want.cycles != got.cycles:
        return f"cycles differ: model {want.cycles}, RTL {got.cycles}"
    return None


class _Fifo:
    """``SyncFIFOBuffered`` of depth >= 2: an inner queue of depth - 1 and an output register."""

    def __init__(self, depth):
        self.inner = collections.deque()
        self.reg = None
        self.size = depth - 1
        self.peak = 0

    @property
    def w_rdy(self):
        return len(self.inner) != self.size

    @property
    def level(self):
        return len(self.inner) + (self.reg is not None)

    def step(self, w_en, data, r_en):
        """One clock edge; return the value read (or None)."""
        if not w_en and self.reg is None and not self.inner:
            return None                                 # empty and staying so
        do_write = w_en and self.w_rdy
        read = self.reg if (r_en and self.reg is not None) else None
        if self.inner and (self.reg is None or r_en):
            new_reg = self.inner.popleft()
        elif r_en:
            new_reg = None
        else:
            new_reg = self.reg
        if do_write:
            self.inner.append(data)
        self.reg = new_reg
        self.peak = max(self.peak, self.level)
        return read


class _BlockQueue:
    """``hw/queue.py``'s ``BlockQueue``: the RAM, two read stages and a small ``_Fifo``."""

    BUFFER = timing.QUEUE_BUFFER

    def __init__(self, depth):
        self.depth = depth
        self.storage = collections.deque()
        self.latched = self.loaded = None
        self.buf = _Fifo(self.BUFFER)

    @property
    def reg(self):
        return self.buf.reg

    @property
    def level(self):
        return (len(self.storage) + (self.latched is not None) + (self.loaded is not None)
                + self.buf.level)

    def step(self, w_en, data, r_en):
        """One clock edge; return the value read (or None)."""
        inflight = (self.latched is not None) + (self.loaded is not None)
        issue = bool(self.storage) and self.buf.level + inflight < self.BUFFER
        write = w_en and self.level < self.depth
        read = self.buf.step(self.loaded is not None, self.loaded, r_en)
        self.loaded = self.latched
        self.latched = self.storage.popleft() if issue else None
        if write:
            self.storage.append(data)
        return read


class _HeadQueue:
    """``hw/cells.py``'s head queue: three words in registers, readable the cycle after."""

    def __init__(self):
        self.items = []

    @property
    def reg(self):
        return self.items[0] if self.items else None

    @property
    def w_rdy(self):
        return len(self.items) < 3

    @property
    def level(self):
        return len(self.items)

    def step(self, w_en, data, r_en):
        write = w_en and self.w_rdy
        read = self.items.pop(0) if r_en and self.items else None
        if write:
            self.items.append(data)
        return read


def _keypoints(image, config):
    """The kept candidates of a frame in raster order, as ``(y, x, survive, described)`` arrays
    (``described``: a survivor that an engine takes), and the most kept in one band."""
    blurred = blur(image, config.gaussian)
    corners = fast.detect(blurred if config.blur_before_fast else image, config)
    keep = nms.suppress(corners, image.shape)
    y, x, strong = corners.y[keep], corners.x[keep], corners.strong[keep]
    inside = cells.in_border(y, x, config)
    y, x, strong = y[inside], x[inside], strong[inside]
    kept, survive, _ = cells.band_buffer(y, x, strong, config)
    described = np.zeros(len(y), bool)
    described[survive] = engine.started(y[survive], x[survive], config)
    ky, kx = y[kept], x[kept]
    per_band = np.bincount(ky // config.band_rows) if len(ky) else np.zeros(1, int)
    return ky, kx, survive[kept], described[kept], int(per_band.max())


def frame_period(config):
    """Cycles between the starts of back-to-back frames with no stall: ``width * height``
    pixels, the ``flush`` steps and the cycle of ``frame_done``."""
    return config.width * config.height // config.pixels_per_clock + pipeline_timing(config)["flush"] + 1


def footer_latency(config):
    """Cycles from the last pixel of a frame to its footer, with no keypoint and no
    backpressure (measured with :func:`simulate` on a flat frame; it depends on the pipeline's
    stages and the flush only)."""
    side = 1 << (max(64, 2 * config.border + 2) - 1).bit_length()
    small = config.replace(width=side, height=side, cell_size=min(config.cell_size, side))
    flat = np.zeros((side, side), np.uint8)
    timeline = simulate(video.beats_of(flat, config.pixels_per_clock), small)
    extra = pipeline_timing(config)["flush"] - pipeline_timing(small)["flush"]
    return timeline.outputs[-1][0] - timeline.inputs[-1] + extra


def footer_latency_bound(config):
    """Most cycles from the last pixel of a frame to its footer while ``m_axis.tready`` stays
    high: :func:`footer_latency`, the last record's ``ENGINE_RESULT`` cycles, and for every
    keypoint that can start after the last pixel (strict 3x3 NMS allows one per 2x2 block of
    the rows whose starts lie in the flush) one engine's cycles per keypoint, which bounds the
    stalls it can cause. With the output held back the footer waits for it, without bound."""
    t = pipeline_timing(config)
    b = config.border
    rows = max(0, 22 + t["start_rows"] - b)            # keypoint rows h - 22 - D .. h - 1 - b
    late = -(-rows // 2) * -(-(config.width - 2 * b) // 2)
    per_keypoint = timing.ENGINE_COLUMNS - 1 + timing.ENGINE_FREE
    return footer_latency(config) + timing.ENGINE_RESULT + late * per_keypoint


class _Core:
    """One level's core (``hw/top.py``'s ``OrbTop``), stepped one clock cycle at a time.

    Each cycle is two calls, in this order: :meth:`output` (the pipeline, the engines and the
    output queue, given ``m_axis.tready``), after which :attr:`tready` is the input's
    ``s_axis.tready`` of the cycle, then :meth:`input` (the input, given ``s_axis.tvalid``).
    The split follows the RTL: the pipeline of cycle n runs on the input's registers of cycle
    n - 1, and ``tready`` depends on registers only, so a caller can combine it with other
    sinks' readies before it decides ``tvalid`` (a pyramid level's core and resizer).

    Parameters
    ----------
    beats : list of (pixel, tuser, tlast)
        Every beat the core will be offered, in order: :meth:`input` presents the next one
        whenever ``tvalid`` is high (the core needs the frames in advance, for the keypoints
        their pixels hold).
    config : OrbConfig
        A one-level configuration (a pyramid's ``level_config``).
    band_counts : bool
        Also count the starts of each band as ``OrbTop(band_counts=True)`` does
        (:attr:`band_count` after each :meth:`output`).
    """

    def __init__(self, beats, config, band_counts=False):
        t = pipeline_timing(config)
        self.config, self.beats = config, beats
        self.w, self.h = config.width, config.height
        self.rows = config.band_rows
        self.S, self.C, self.co = t["start_stage"], t["candidate_stage"], t["candidate_offset"]
        self.desc = _DESC + t["start_rows"]
        self.flush = t["flush"]
        self.n_engines = config.engines
        self.depth = config.output_queue_depth
        self.last_row = self.h - config.border            # first row that holds no candidate
        # With P lanes a beat is P columns: positions are lane 0's column (x - x mod P), a
        # capture lasts engine_beats(P, lane) beats, and the engine then waits for its bin,
        # bin_at en-cycles after the start (by x mod P); at one lane the bin comes during the
        # capture.
        self.lanes = lanes = config.pixels_per_clock
        self.bin_at = t["bin_at"]

        def lane0(column):
            return column - column % lanes

        self.frames = [f for f in video.frames(beats, config) if f.complete]
        # Per frame: the beat at the candidate stage that queues each kept candidate, with the
        # keypoint's start beat, its band's last row and whether it survives the cell rule.
        self.queued, self.band_peak = [], 0
        rows, co = self.rows, self.co
        # At four and eight lanes a beat queues a word of all its kept candidates: a list.
        self.wide = lanes >= 4
        for f in self.frames:
            ky, kx, survive, _, peak = _keypoints(f.image, config)
            self.band_peak = max(self.band_peak, peak)
            words = {}
            for yy, xx, s in zip(ky, kx, survive):
                key = (lane0(int(xx) + co), int(yy) + co)
                member = ((lane0(int(xx) - timing.START_OFFSET), int(yy) + self.desc),
                          int(yy) | (rows - 1), bool(s), int(xx))
                if self.wide:
                    words.setdefault(key, []).append(member)
                else:
                    words[key] = member
            self.queued.append(words)
        self.frame_index = 0                          # frame being received

        # -- state (all reset to zero, as the RTL's) --------------------------------------------
        self.state, self.x, self.y, self.count = "Wait", 0, 0, 0
        self.held, self.held_tlast = False, False
        depth_pos = max(self.S, self.C) + 1
        self.pos = collections.deque([(0, 0, -1)] * depth_pos, maxlen=depth_pos)  # (x, y, frame)
        self.queue = _BlockQueue(config.keypoint_queue_depth - 4)
        self.head_q = _HeadQueue()
        self.decision = None                          # (start, frame, band_last, survive, x)
        self.done = set()                             # wide: the decision's members gone on
        self.stage = None                             # wide: the survivor on its way to the head
        self.seq, self.started, self.last_setup = [0] * config.engines, 0, -1
        self.queue_peak = 0
        # Engines: beats still to copy (0: not copying), en-cycles until the bin (with lanes;
        # 0: none awaited), the cycle of the last beat and the lane, cycle from which free.
        n = self.n_engines
        self.left = [0] * n
        self.bin_left = [0] * n
        self.last_beat = [0] * n
        self.bin_cycle = [None] * n
        self.engine_lane = [0] * n
        self.free_at = [0] * n
        self.results = collections.deque()            # cycles of the records to come, in order
        self.out = _Fifo(self.depth)
        self.used, self.read_d, self.outstanding, self.pending = 0, False, 0, False
        # The input decides in cycle n what the pipeline does in cycle n + 1: the enable, the
        # beat and frame_done are registers between them (``en``, ``beat``, ``frame_done``).
        self.en, self.beat, self.frame_done = False, None, False
        self.stall = False
        self.i = 0                                    # the next beat to offer
        # _bands: bands closed in this frame, starts in the open band, the next band's first
        # row, and the counts of the bottom bands after the frame.
        self.band_counts = band_counts
        self.bands_n = config.bands
        self.closed, self.band_starts, self.next_row, self.closing = 0, 0, self.rows, False
        self.band_count = None

    @property
    def peaks(self):
        return {"output_queue": self.out.peak, "band_records": self.band_peak,
                "keypoint_queue": self.queue_peak}

    @property
    def tready(self):
        """``s_axis.tready`` in this cycle (valid after :meth:`output`)."""
        if self.state == "Wait":
            return not self.held and not self.stall
        return self.state == "Frame" and not self.stall

    def _head_at_start(self):
        sx, sy, sf = self.pos[self.S - 1]
        hd = self.head_q.reg
        return hd is not None and hd[0] == (sx, sy) and hd[1] == sf

    def _bound(self, k):
        """The engine needs the stream to move on: it copies, or waits for its bin."""
        return self.left[k] > 0 or self.bin_left[k] > 0

    def _free_engines(self, now):
        return [k for k in range(self.n_engines) if not self._bound(k) and now >= self.free_at[k]]

    def output(self, cycle, ready):
        """The pipeline's cycle, given ``m_axis.tready``: return the beat that leaves on
        ``m_axis`` (True for a footer, False for a record) or None."""
        left, bin_left, pos = self.left, self.bin_left, self.pos
        head_q, queue, out = self.head_q, self.queue, self.out
        en, beat, frame_done = self.en, self.beat, self.frame_done
        lanes, n_engines = self.lanes, self.n_engines
        # -- combinational ----------------------------------------------------------------------
        match = self._head_at_start()
        # The engines matter only to a keypoint at the start stage.
        free = self._free_engines(cycle) if match else []
        copying = match and all(self._bound(k) for k in range(n_engines))
        w_valid = bool(self.results) and self.results[0] == cycle
        room = self.used <= self.depth - 2
        if self.wide:
            # A start or drop in any cycle (the keypoints of a beat go one a cycle while the
            # stream waits); a start needs a reserved beat.
            start = match and bool(free) and room
            drop = match and not free and copying
        else:
            start = en and match and bool(free)
            drop = en and match and not free and copying
        # The cell filter: the candidate this beat queues, and the decision.
        cx, cy, cf = pos[self.C - 1]
        push = None
        if en and 0 <= cf < len(self.queued):
            push = self.queued[cf].get((cx, cy))
            if push is not None and self.wide:
                push = ([(mm[0], cf, mm[1], mm[2], mm[3]) for mm in push], cf, push[0][1])
            elif push is not None:
                push = (push[0], cf, push[1], push[2], push[3])
        c_row = cy - self.co
        decision = self.decision
        decided = decision is not None and (c_row > decision[2] or c_row >= self.last_row)
        if self.wide:
            # The word's survivors go into the head one a cycle, from the left.
            # The word's survivors go into the head one a cycle, from the left, through a
            # register (``stage``).
            remaining = [] if decision is None else [
                j for j, mm in enumerate(decision[0]) if mm[3] and j not in self.done]
            stage_free = self.stage is None or head_q.w_rdy
            leave = decided and (not remaining or (len(remaining) == 1 and stage_free))
            emitted = decided and bool(remaining) and stage_free
            into_head, head_word = self.stage is not None, self.stage
            written = into_head and head_q.w_rdy
        else:
            leave = decided and (not decision[3] or head_q.w_rdy)
            into_head = decided and decision[3]
            head_word = decision
        take = queue.reg is not None and (decision is None or leave)
        self.queue_peak = max(self.queue_peak,
                              queue.level + (decision is not None) + head_q.level
                              + (self.stage is not None))
        # Records.
        read = out.reg if out.reg is not None and ready else None
        write_footer = self.pending and self.outstanding == 0 and not w_valid and not frame_done
        if self.band_counts:
            self._bands(start, pos[self.S - 1][1] - self.desc, frame_done)

        # -- clock edge -------------------------------------------------------------------------
        # Engines: the columns of this cycle, then the start (its first column).
        if en:
            ready_now = []
            for k in range(n_engines):
                if not self._bound(k):
                    continue
                if left[k]:
                    left[k] -= 1
                    if left[k] == 0:
                        self.last_beat[k] = cycle
                if bin_left[k]:
                    bin_left[k] -= 1
                    if bin_left[k] == 0:                # the bin's pulse, in this cycle
                        self.bin_cycle[k] = cycle
                if not self._bound(k):
                    ready_now.append(k)
            # At four and eight lanes the engines set up one a cycle, in start order.
            for k in sorted(ready_now, key=lambda k: self.seq[k]):
                since = timing.engine_ready(self.last_beat[k], self.bin_cycle[k])
                if self.wide:
                    since = self.last_setup = max(since, self.last_setup + 1)
                self.free_at[k] = since + timing.engine_free(lanes, self.engine_lane[k])
                self.results.append(since + timing.engine_result(lanes, self.engine_lane[k]))
        if start:
            k, column = free[0], head_q.reg[4] - timing.START_OFFSET
            self.engine_lane[k] = column % lanes
            self.seq[k], self.started = self.started, self.started + 1
            # A start while the stream waits takes its beat, and enters its tag, with the
            # next one.
            late = int(not en)
            left[k] = timing.engine_beats(lanes, self.engine_lane[k]) - 1 + late
            if lanes > 1:
                bin_left[k] = self.bin_at[head_q.reg[4] % lanes] + late
        if w_valid:
            self.results.popleft()
        if en:
            pos.appendleft(beat)
        got = queue.step(push is not None, push, take)
        head_q.step(into_head, head_word, start or drop)
        if take:
            self.decision = got
            self.done = set()
        elif leave:
            self.decision = None
        elif self.wide and emitted:
            self.done.add(remaining[0])
        if self.wide:
            if emitted:
                self.stage = decision[0][remaining[0]]
            elif written:
                self.stage = None
        # Records.
        self.used += int(start or frame_done) - int(self.read_d)
        self.read_d = read is not None
        self.outstanding += int(start) - int(w_valid)
        if frame_done:
            self.pending = True
        elif write_footer:
            self.pending = False
        out.step(w_valid or write_footer, write_footer, ready)

        # -- stall: the pipeline's condition in the next cycle, on its next state ---------------
        engine_stall = False
        if self.wide:
            # Also while another keypoint of the beat comes after the head.
            room = self.used <= self.depth - 2
        if self._head_at_start():
            nxt = self._free_engines(cycle + 1)
            engine_stall = ((not nxt and not all(self._bound(k) for k in range(n_engines)))
                            or (bool(nxt) and not room))
            if self.wide and len(head_q.items) > 1:
                sx, sy, sf = self.pos[self.S - 1]
                second = head_q.items[1]
                engine_stall = engine_stall or (second[0] == (sx, sy) and second[1] == sf)
        self.stall = engine_stall or (self.state == "Done" and not room)
        return read

    def _bands(self, start, sy, frame_done):
        """``OrbTop._bands``: set :attr:`band_count` to the count given in this cycle (or None)
        and step its registers."""
        self.band_count = None
        if self.closing:
            self.band_count = self.band_starts
            self.closed += 1
            self.band_starts = 0
            if self.closed == self.bands_n:
                self.closing, self.closed, self.next_row = False, 0, self.rows
        elif frame_done:
            self.closing = True
            self.band_starts += start
        elif sy == self.next_row and self.closed < self.bands_n - 1:
            self.band_count = self.band_starts
            self.closed += 1
            self.band_starts = int(start)
            self.next_row += self.rows
        else:
            self.band_starts += start

    def input(self, tvalid):
        """The input's cycle, given ``s_axis.tvalid`` (with the next beat on ``tdata``):
        return whether the beat was taken."""
        stall, state, lanes = self.stall, self.state, self.lanes
        w, h, x, y = self.w, self.h, self.x, self.y
        tuser, tlast = self.beats[self.i][1:] if tvalid else (0, 0)
        en_in, accept, done_in, beat_pos = False, False, False, None
        if state == "Wait":
            if self.held:
                if not stall:
                    en_in, beat_pos = True, (0, 0)
            elif tvalid and not stall:
                accept = True
                if tuser:
                    en_in, beat_pos = True, (0, 0)
        elif state == "Frame":
            if tvalid and not stall:
                accept = True
                if not tuser:
                    en_in, beat_pos = True, (x, y)
        elif state in ("Pad", "Flush"):
            if not stall:
                en_in, beat_pos = True, (x, y)
        elif state == "Done":
            done_in = not stall
        self.en, self.frame_done = en_in, done_in
        self.beat = (beat_pos[0], beat_pos[1], self.frame_index) if en_in else None

        # -- clock edge -------------------------------------------------------------------------
        if state == "Wait":
            # A start-of-frame beat with tlast ends a one-pixel line (width >= 64): pad.
            if self.held:
                if not stall:
                    self.held = False
                    self.state, self.x, self.y = "Pad" if self.held_tlast else "Frame", lanes, 0
            elif accept and tuser:
                self.state, self.x, self.y = "Pad" if tlast else "Frame", lanes, 0
        elif state == "Frame" and accept:
            if tuser:
                self.held, self.held_tlast, self.state = True, bool(tlast), "Pad"
            else:
                last_x = x == w - lanes
                if last_x and y == h - 1:
                    self.state, self.x, self.y, self.count = "Flush", 0, h, 0
                else:
                    if bool(tlast) != last_x:
                        self.state = "Pad"
                    self.x, self.y = (0, y + 1) if last_x else (x + lanes, y)
        elif state == "Pad" and not stall:
            if x == w - lanes and y == h - 1:
                self.state, self.x, self.y, self.count = "Flush", 0, h, 0
            else:
                self.x, self.y = (0, y + 1) if x == w - lanes else (x + lanes, y)
        elif state == "Flush" and not stall:
            self.x, self.y = (0, y + 1) if x == w - lanes else (x + lanes, y)
            self.count += 1
            if self.count == self.flush:
                self.state = "Done"
        elif state == "Done" and done_in:
            self.state, self.x, self.y = "Wait", 0, 0
            self.frame_index += 1
        if accept:
            self.i += 1
        return accept


def simulate(beats, config, valid=None, ready=None, max_cycles=None):
    """Step the control of the core over a stream of input beats.

    Parameters
    ----------
    beats : list of (pixel, tuser, tlast)
        The input stream (``video.beats_of`` makes the beats of a well-formed frame). With
        ``config.levels`` > 1 it must be well-formed frames of level 0's size, back to back
        (the pyramid's resizers count pixels, so a broken frame breaks every level after it).
    config : OrbConfig
    valid, ready : callable (cycle -> bool), optional
        Input-valid and output-ready patterns (see :func:`duty`); always true by default.
    max_cycles : int, optional
        Give up after this many cycles (default: generous bound from the stream length).

    Returns
    -------
    Timeline
        With levels, ``outputs`` holds the level footers too (``tlast`` 0, so not footers) and
        ``peaks`` level 0's core's and ``level<l>_queue``, the peak of each level's queue of
        records for the merge.

    Raises
    ------
    ValueError
        If a pyramid's stream is not well-formed frames.
    """
    valid = valid or (lambda c: True)
    ready = ready or (lambda c: True)
    if config.levels > 1:
        return _simulate_pyramid(beats, config, valid, ready, max_cycles)
    core = _Core(beats, config)
    i, offering = 0, False
    inputs, outputs, stalls = [], [], []
    limit = max_cycles or 8 * len(beats) + 100 * (config.band_depth + config.width) + 10000
    n_footers = len(core.frames)
    footers, cycle = 0, 0
    while footers < n_footers:
        if cycle >= limit:
            raise RuntimeError(f"the core made no progress in {limit} cycles")
        read = core.output(cycle, ready(cycle))
        if read is not None:
            outputs.append((cycle, read))
            footers += read
        # The source holds one beat at a time, from valid(cycle) until it is taken.
        if not offering and i < len(beats) and valid(cycle):
            offering = True
        if core.input(offering):
            inputs.append(cycle)
            i += 1
            offering = False
        elif offering:
            stalls.append(cycle)
        cycle += 1
    return Timeline(inputs, outputs, stalls, core.peaks, outputs[-1][0] + 1 if outputs else 0)


# -- the pyramid (hw/pyramid.py) ------------------------------------------------------------------

def _resize_plan(src, dst):
    """One axis of the resizer's tap table (:func:`orbacc.model.resize.axis_plan`): the first
    trigger's position and, per destination index, ``(step, virtual, last)``."""
    first, plan = resize.axis_plan(src, dst)
    return first, [(e["step"], bool(e["virtual"]), bool(e["last"])) for e in plan]


class _Resize:
    """``hw/resize.py``'s ``Resize``: its flow control and the cycles of its outputs.

    ``i.ready`` comes from registers (:attr:`i_ready`): low in the two cycles after reset, at
    a virtual position and without room for one more output, counting those in flight; an
    output leaves the pipeline ``PIPELINE`` cycles after the step that completes it, into a
    ``SyncFIFOBuffered`` of ``QUEUE_DEPTH`` beats.
    """

    PIPELINE = 11
    QUEUE_DEPTH = 16
    _ZERO = (0, False, False)           # a table entry at power-up: (step, virtual, last)

    def __init__(self, config, level):
        (sw, sh), (dw, dh) = config.level_sizes[level - 1], config.level_sizes[level]
        col_first, self.cols = _resize_plan(sw, dw)
        row_first, self.rows = _resize_plan(sh, dh)
        cols, rows = self.cols, self.rows
        # The column entries of this trigger and the next, the table's output register and
        # its read port: a queue of four, filled in the two cycles after reset.
        self.cur, self.nxt = cols[0], cols[1 % dw]
        self.col_q = self.col_data = self._ZERO
        self.col_ptr, self.k = 2 % dw, col_first
        self.rcur, self.row_data, self.rnext = rows[0], self._ZERO, self._ZERO
        self.row_ptr, self.kr = 1 % dh, row_first
        self.warm, self.occupancy, self.room = 0, 0, False
        self.tags = collections.deque([False] * self.PIPELINE, maxlen=self.PIPELINE)
        self.queue = _Fifo(self.QUEUE_DEPTH)

    def _virtual(self):
        return ((self.k == 0 and self.cur[1]) or (self.kr == 0 and self.rcur[1]))

    @property
    def i_ready(self):
        return self.warm == 2 and self.room and not self._virtual()

    @property
    def o_valid(self):
        return self.queue.reg is not None

    def step(self, i_valid, o_ready):
        """One clock edge, given ``i.valid`` and ``o.ready``."""
        col_trigger, row_trigger = self.k == 0, self.kr == 0
        primed = self.warm == 2
        step = primed and self.room and (self._virtual() or i_valid)
        trigger = step and col_trigger
        produce = trigger and row_trigger
        consume = self.o_valid and o_ready
        # The room of the next cycle from this cycle's count: one output more a cycle at most.
        self.room = self.occupancy < self.QUEUE_DEPTH - 1
        self.occupancy += int(produce) - int(consume)
        self.warm = min(2, self.warm + 1)
        cur, col_q = self.cur, self.col_q
        if trigger or not primed:
            self.col_q, self.col_data = self.col_data, self.cols[self.col_ptr]
            self.col_ptr = (self.col_ptr + 1) % len(self.cols)
        if step:
            if col_trigger:
                self.cur, self.nxt, self.k = self.nxt, col_q, self.nxt[0] - 1
            else:
                self.k -= 1
        rnext = self.rnext
        self.rnext, self.row_data = self.row_data, self.rows[self.row_ptr]
        if trigger and cur[2]:                  # the end of a source line
            if row_trigger:
                self.rcur, self.kr = rnext, rnext[0] - 1
                self.row_ptr = (self.row_ptr + 1) % len(self.rows)
            else:
                self.kr -= 1
        self.queue.step(self.tags[-1], True, o_ready)
        self.tags.appendleft(produce)


class _Merge:
    """``hw/merge.py``'s ``Merge``: its FSM and output register, one clock cycle a step.

    In state ``bands`` each table entry takes a cycle to load its count (once that level's
    count queue has one), a cycle per record (while the output register can load) and a cycle
    to move on once its count is spent; then a level footer per level (``footers``) and the
    footer (``total``), each a cycle at least.
    """

    def __init__(self, config):
        self.order = pipeline.band_schedule(config)
        self.levels = config.levels
        self.state, self.index, self.loaded, self.left = "bands", 0, False, 0
        self.o_valid, self.o_last = False, False

    def step(self, ready, records, counts):
        """One clock edge, given ``m_axis.tready`` and the head of each level's record queue
        (True for its footer, False for a record, None when empty) and count queue.

        Returns
        -------
        out : bool or None
            The beat leaving on ``m_axis``: its ``tlast`` (None if none).
        rec_ready, cnt_ready : list of bool
            The ``tready`` of each level's record queue and the ``ready`` of its count queue.
        """
        levels = self.levels
        rec_ready, cnt_ready = [False] * levels, [False] * levels
        out = self.o_last if self.o_valid and ready else None
        take = not self.o_valid or ready
        if ready:
            self.o_valid = False
        if self.state == "bands":
            lv = self.order[self.index]
            if not self.loaded:
                cnt_ready[lv] = True
                if counts[lv] is not None:
                    self.left, self.loaded = counts[lv], True
            elif self.left == 0:
                self.loaded = False
                self.index += 1
                if self.index == len(self.order):
                    self.index, self.state = 0, "footers"
            else:
                rec_ready[lv] = take
                if records[lv] is not None and take:
                    # A count is that of the band's records, all of them before the footer.
                    assert not records[lv], "a level's footer inside its band's records"
                    self.o_valid, self.o_last = True, False
                    self.left -= 1
        elif self.state == "footers":
            lv = self.index
            rec_ready[lv] = take
            if records[lv] is not None and take:
                assert records[lv], "a level's record after its last band"
                self.o_valid, self.o_last = True, False
                self.index += 1
                if self.index == levels:
                    self.index, self.state = 0, "total"
        elif take:
            self.o_valid, self.o_last = True, True
            self.state = "bands"
        return out, rec_ready, cnt_ready


def _simulate_pyramid(beats, config, valid, ready, max_cycles):
    """:func:`simulate` of ``hw/pyramid.py``: every level's core, the resizers, the queues and
    the merge, composed cycle by cycle as the RTL wires them."""
    levels = config.levels
    lc0 = config.level_config(0)
    found = video.frames(beats, lc0)
    w, h = config.width, config.height
    if (any(not f.complete or f.errors for f in found)
            or len(beats) != len(found) * w * h):
        raise ValueError(f"a pyramid's cycles are modelled for well-formed {w}x{h} frames "
                         f"only (the resizers count pixels)")
    images = [resize.pyramid(f.image, config) for f in found]
    cores = [_Core([b for im in images for b in video.beats_of(im[lv])],
                   config.level_config(lv), band_counts=True) for lv in range(levels)]
    resizers = [None] + [_Resize(config, lv) for lv in range(1, levels)]
    # The queue of pixels after each resizer (``level_pixel_depth``).
    pixels = [None] + [_Fifo(config.level_pixel_depth) for _ in range(1, levels)]
    queues = [_Fifo(config.level_queue_depth) for _ in range(levels)]
    counts = [_Fifo(config.level_config(lv).band_count_depth) for lv in range(levels)]
    merge = _Merge(config)
    i, offering = 0, False
    inputs, outputs, stalls = [], [], []
    limit = max_cycles or (8 * len(beats) + 100 * (lc0.band_depth + w) * levels + 10000)
    footers, cycle = 0, 0
    while footers < len(found):
        if cycle >= limit:
            raise RuntimeError(f"the pyramid made no progress in {limit} cycles")
        out, rec_ready, cnt_ready = merge.step(ready(cycle), [q.reg for q in queues],
                                               [c.reg for c in counts])
        if out is not None:
            outputs.append((cycle, out))
            footers += out
        # Every ready is a register or comes from registers: the queues', each core's once its
        # pipeline has run, the resizers'.
        records = [core.output(cycle, q.w_rdy) for core, q in zip(cores, queues)]
        if not offering and i < len(beats) and valid(cycle):
            offering = True
        src_valid = [offering] + [p.reg is not None for p in pixels[1:]]
        made = [None] + [r.o_valid for r in resizers[1:]]
        next_ready = [r.i_ready for r in resizers[1:]] + [True]
        tready = [core.tready for core in cores]
        # A level's beat goes to its core and the next resizer together, when both are ready.
        for lv in range(levels):
            core_valid = src_valid[lv] and next_ready[lv]
            taken = cores[lv].input(core_valid)
            assert taken == (src_valid[lv] and tready[lv] and next_ready[lv])
            if lv == 0:
                if taken:
                    inputs.append(cycle)
                    i += 1
                    offering = False
                elif offering:
                    stalls.append(cycle)
            else:
                room = pixels[lv].w_rdy
                resizers[lv].step(src_valid[lv - 1] and tready[lv - 1], room)
                pixels[lv].step(made[lv] and room, True, tready[lv] and next_ready[lv])
        for lv in range(levels):
            queues[lv].step(records[lv] is not None, records[lv], rec_ready[lv])
            counts[lv].step(cores[lv].band_count is not None, cores[lv].band_count,
                            cnt_ready[lv])
        cycle += 1
    peaks = {**cores[0].peaks, **{f"level{lv}_queue": q.peak for lv, q in enumerate(queues)}}
    return Timeline(inputs, outputs, stalls, peaks, outputs[-1][0] + 1 if outputs else 0)
