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
"""

import collections
import dataclasses

import numpy as np

from . import cells, engine, fast, nms, timing, video
from .config import ConfigError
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
        Cycle of every output beat and whether it is a footer.
    stalls : list of int
        Cycles in which a beat was offered and not accepted.
    peaks : dict
        Peak occupancies: ``event_queue``, ``output_queue``, ``band_records`` (most records in
        one band), ``keypoint_queue``.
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


def simulate(beats, config, valid=None, ready=None, max_cycles=None):
    """Step the control of the core over a stream of input beats.

    Parameters
    ----------
    beats : list of (pixel, tuser, tlast)
        The input stream (``video.beats_of`` makes the beats of a well-formed frame).
    config : OrbConfig
    valid, ready : callable (cycle -> bool), optional
        Input-valid and output-ready patterns (see :func:`duty`); always true by default.
    max_cycles : int, optional
        Give up after this many cycles (default: generous bound from the stream length).

    Returns
    -------
    Timeline
    """
    if config.levels != 1:
        # The core builds one level; a one-level count for a pyramid would be silently wrong.
        raise ConfigError(f"the cycle model covers one level (the core builds one), "
                          f"not levels={config.levels}")
    valid = valid or (lambda c: True)
    ready = ready or (lambda c: True)
    t = pipeline_timing(config)
    w, h = config.width, config.height
    rows = config.band_rows
    S = t["start_stage"]
    C = t["candidate_stage"]
    co = t["candidate_offset"]
    desc = _DESC + t["start_rows"]
    flush = t["flush"]
    n_engines = config.engines
    depth = config.output_queue_depth
    last_row = h - config.border                      # first row that holds no candidate
    # With P lanes a beat is P columns: positions are lane 0's column (x - x mod P), a capture
    # lasts engine_beats(P, lane) beats, and the engine then waits for its bin, bin_at
    # en-cycles after the start (by x mod P); at one lane the bin comes during the capture.
    lanes = config.pixels_per_clock
    bin_at = t["bin_at"]

    def lane0(column):
        return column - column % lanes

    frames = [f for f in video.frames(beats, config) if f.complete]
    # Per frame: the beat at the candidate stage that queues each kept candidate, with the
    # keypoint's start beat, its band's last row and whether it survives the cell rule.
    queued, band_peak = [], 0
    for f in frames:
        ky, kx, survive, _, peak = _keypoints(f.image, config)
        band_peak = max(band_peak, peak)
        queued.append({(lane0(int(xx) + co), int(yy) + co):
                       ((lane0(int(xx) - timing.START_OFFSET), int(yy) + desc),
                        int(yy) | (rows - 1), bool(s), int(xx))
                       for yy, xx, s in zip(ky, kx, survive)})
    frame_index = 0                                  # frame being received by the core

    # -- state (all reset to zero, as the RTL's) ------------------------------------------------
    state, x, y, count, held, held_tlast = "Wait", 0, 0, 0, False, False
    depth_pos = max(S, C) + 1
    pos = collections.deque([(0, 0, -1)] * depth_pos, maxlen=depth_pos)   # (x, y, frame)
    queue, head_q = _BlockQueue(config.keypoint_queue_depth - 4), _HeadQueue()
    decision = None                                  # (start, frame, band_last, survive)
    queue_peak = 0
    # Engines: beats still to copy (0: not copying), en-cycles until the bin (with lanes; 0:
    # none awaited), the cycle of the last beat and the lane, cycle from which free, results.
    left = [0] * n_engines
    bin_left = [0] * n_engines
    last_beat = [0] * n_engines
    bin_cycle = [None] * n_engines
    engine_lane = [0] * n_engines
    free_at = [0] * n_engines
    results = collections.deque()                    # cycles of the records to come, in order
    out = _Fifo(depth)
    used, read_d, outstanding, pending = 0, False, 0, False

    # The input decides in cycle n what the pipeline does in cycle n + 1: the enable, the beat
    # and frame_done are registers between them (``en``, ``beat``, ``frame_done``).
    en, beat, frame_done = False, None, False

    i, offering = 0, False
    inputs, outputs, stalls = [], [], []
    limit = max_cycles or 8 * len(beats) + 100 * (config.band_depth + w) + 10000
    n_footers = len(frames)
    cycle = 0

    def head_at_start():
        sx, sy, sf = pos[S - 1]
        hd = head_q.reg
        return hd is not None and hd[0] == (sx, sy) and hd[1] == sf

    def bound(k):
        """The engine needs the stream to move on: it copies, or waits for its bin."""
        return left[k] > 0 or bin_left[k] > 0

    def free_engines(now):
        return [k for k in range(n_engines) if not bound(k) and now >= free_at[k]]

    footers = 0
    while footers < n_footers:
        if cycle >= limit:
            raise RuntimeError(f"the core made no progress in {limit} cycles")
        # -- the pipeline, combinational ------------------------------------------------------------
        match = head_at_start()
        # The engines matter only to a keypoint at the start stage.
        free = free_engines(cycle) if match else []
        copying = match and all(bound(k) for k in range(n_engines))
        start = en and match and bool(free)
        drop = en and match and not free and copying
        w_valid = bool(results) and results[0] == cycle
        room = used <= depth - 2
        # The cell filter: the candidate this beat queues, and the decision.
        cx, cy, cf = pos[C - 1]
        push = None
        if en and 0 <= cf < len(queued):
            push = queued[cf].get((cx, cy))
            if push is not None:
                push = (push[0], cf, push[1], push[2], push[3])
        c_row = cy - co
        decided = decision is not None and (c_row > decision[2] or c_row >= last_row)
        leave = decided and (not decision[3] or head_q.w_rdy)
        take = queue.reg is not None and (decision is None or leave)
        queue_peak = max(queue_peak, queue.level + (decision is not None) + head_q.level)
        # Records.
        read = out.reg is not None and ready(cycle)
        write_footer = pending and outstanding == 0 and not w_valid and not frame_done
        if read:
            outputs.append((cycle, out.reg))
            footers += out.reg

        # -- the pipeline, clock edge ----------------------------------------------------------------
        # Engines: the columns of this cycle, then the start (its first column).
        if en:
            for k in range(n_engines):
                if not bound(k):
                    continue
                if left[k]:
                    left[k] -= 1
                    if left[k] == 0:
                        last_beat[k] = cycle
                if bin_left[k]:
                    bin_left[k] -= 1
                    if bin_left[k] == 0:                # the bin's pulse, in this cycle
                        bin_cycle[k] = cycle
                if not bound(k):
                    since = timing.engine_ready(last_beat[k], bin_cycle[k])
                    free_at[k] = since + timing.engine_free(lanes, engine_lane[k])
                    results.append(since + timing.engine_result(lanes, engine_lane[k]))
        if start:
            k, column = free[0], head_q.reg[4] - timing.START_OFFSET
            engine_lane[k] = column % lanes
            left[k] = timing.engine_beats(lanes, engine_lane[k]) - 1
            if lanes > 1:
                bin_left[k] = bin_at[head_q.reg[4] % lanes]
        if w_valid:
            results.popleft()
        if en:
            pos.appendleft(beat)
        into_head = decided and decision[3]
        got = queue.step(push is not None, push, take)
        head_q.step(into_head, decision, start or drop)
        if take:
            decision = got
        elif leave:
            decision = None
        # Records.
        used += int(start or frame_done) - int(read_d)
        read_d = read
        outstanding += int(start) - int(w_valid)
        if frame_done:
            pending = True
        elif write_footer:
            pending = False
        out.step(w_valid or write_footer, write_footer, ready(cycle))

        # -- stall: the pipeline's condition in the next cycle, on its next state ---------------
        nxt = free_engines(cycle + 1)
        engine_stall = head_at_start() and ((not nxt and not all(bound(k) for k in range(n_engines)))
                                            or (bool(nxt) and not room))
        stall = engine_stall or (state == "Done" and not room)

        # -- the input, combinational -----------------------------------------------------------------
        if not offering and i < len(beats) and valid(cycle):
            offering = True
        pixel, tuser, tlast = beats[i] if offering else (0, 0, 0)
        en_in, accept, done_in, beat_pos = False, False, False, None
        if state == "Wait":
            if held:
                if not stall:
                    en_in, beat_pos = True, (0, 0)
            elif offering and not stall:
                accept = True
                if tuser:
                    en_in, beat_pos = True, (0, 0)
        elif state == "Frame":
            if offering and not stall:
                accept = True
                if not tuser:
                    en_in, beat_pos = True, (x, y)
        elif state in ("Pad", "Flush"):
            if not stall:
                en_in, beat_pos = True, (x, y)
        elif state == "Done":
            done_in = not stall

        if offering and not accept:
            stalls.append(cycle)
        if accept:
            inputs.append(cycle)
        en, frame_done = en_in, done_in
        beat = (beat_pos[0], beat_pos[1], frame_index) if en_in else None

        # -- the input, clock edge ----------------------------------------------------------------------
        if state == "Wait":
            # A start-of-frame beat with tlast ends a one-pixel line (width >= 64): pad.
            if held:
                if not stall:
                    held, state, x, y = False, "Pad" if held_tlast else "Frame", lanes, 0
            elif accept and tuser:
                state, x, y = "Pad" if tlast else "Frame", lanes, 0
        elif state == "Frame" and accept:
            if tuser:
                held, held_tlast, state = True, bool(tlast), "Pad"
            else:
                last_x = x == w - lanes
                if last_x and y == h - 1:
                    state, x, y, count = "Flush", 0, h, 0
                elif bool(tlast) != last_x:
                    state = "Pad"
                    x, y = (0, y + 1) if last_x else (x + lanes, y)
                else:
                    x, y = (0, y + 1) if last_x else (x + lanes, y)
        elif state == "Pad" and not stall:
            if x == w - lanes and y == h - 1:
                state, x, y, count = "Flush", 0, h, 0
            else:
                x, y = (0, y + 1) if x == w - lanes else (x + lanes, y)
        elif state == "Flush" and not stall:
            x, y = (0, y + 1) if x == w - lanes else (x + lanes, y)
            count += 1
            if count == flush:
                state = "Done"
        elif state == "Done" and done_in:
            state, x, y = "Wait", 0, 0
            frame_index += 1
        if accept:
            i += 1
            offering = False
        cycle += 1

    peaks = {"output_queue": out.peak, "band_records": band_peak, "keypoint_queue": queue_peak}
    return Timeline(inputs, outputs, stalls, peaks, outputs[-1][0] + 1 if outputs else 0)
