"""cocotb test module of the whole core (``orbacc_top``) against :func:`orbacc.model.extract`.

It is started by :func:`orbacc.sim.simulate.backends.run_frames` (through
:func:`orbacc.sim.simulate.runner.run_cocotb`), which writes the frames as ``.npy`` (or ``.pgm``) files
and this module's arguments as JSON (:func:`orbacc.sim.simulate.runner.cocotb_args`):

``config``
    The configuration (``OrbConfig.to_dict()``) the core was generated for.
``frames``
    ``[{"path": ..., "name": ...}, ...]``: frames of the configured size, streamed back to back
    without reset (the next frame's first pixel is offered as soon as the core takes it).
``thresholds``
    Optional ``[[high, low], ...]`` per frame: the run-time thresholds driven on
    ``threshold_high``/``threshold_low`` while the frame's first pixel (start of frame, where
    the core samples them) is offered; the configuration's thresholds otherwise.
``driver``
    ``"lean"`` (default): :class:`LeanDriver` and :class:`LeanMonitor`, a few handle accesses
    per cycle, for speed. ``"axi"``: cocotbext-axi's ``AxiStreamSource`` and ``AxiStreamSink``
    (:class:`AxiDriver`, :class:`AxiMonitor`), with pause generators for backpressure tests.
``valid_duty``, ``ready_duty``, ``seed``
    Optional fractions of cycles with the input offered (``tvalid``) and with the output
    accepted (``tready``); random gaps drawn from ``seed``. 1.0 (no gaps) by default.
``check``
    Compare every record (every field) and every footer with the model as they arrive, in
    order, and fail at the first difference, naming the frame, the record and the fields.
``output``
    File for the beats received: JSON lines ``{"frame", "tdata" (hex), "tlast", "cycle"}``.

Measurements go to ``metrics.json`` (:func:`orbacc.sim.simulate.runner.write_metrics`): cycles and wall
time of the streaming loop, cycles per second, cycles of each frame (first and last pixel
accepted, footer received), model and set-up time.

Structure, after cocotb's ``matrix_multiplier`` example: a driver (pixels in), a monitor
(beats out), a model (:class:`CoreModel`, expected records per frame), an in-order scoreboard
(:class:`Scoreboard`) wired to the monitor by callbacks, and :class:`CoreTB` owning the clock,
the reset and all of them.

Sampling: the drivers and monitors act on the rising clock edge, as cocotbext-axi does. In
the edge's callback both simulators still show the values from before the edge (the ones the
core samples), and writes made there take effect after it.
"""

import dataclasses
import json
import logging
import time
import warnings
from pathlib import Path

import cocotb
import numpy as np
from cocotb.clock import Clock
from cocotb.triggers import (ClockCycles, Event, ReadOnly, RisingEdge, SimTimeoutError, Timer,
                             with_timeout)
from cocotb.utils import get_sim_time

from orbacc.model import OrbConfig, extract, records, video
from orbacc.sim.simulate.runner import Monitor, Task, cocotb_args, write_metrics

__all__ = ["CLOCK_NS", "Beat", "load_frame", "LeanDriver", "LeanMonitor", "AxiDriver",
           "AxiMonitor", "CoreModel", "Scoreboard", "UnknownWatch", "CoreTB", "CycleDriver"]

#: Clock period in ns (any value: the core has no timing of its own in simulation).
CLOCK_NS = 10
#: Bytes of one output beat.
BEAT_BYTES = -(-records.BEAT_BITS // 8)


def _cycle():
    """The current clock cycle (simulated time in periods)."""
    return int(get_sim_time("ns")) // CLOCK_NS


# -- transactions and stimulus ---------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Beat:
    """One output beat of the core, in arrival order: its frame (counted from 0), ``tdata``,
    ``tlast`` and the cycle it was accepted in."""

    frame: int
    tdata: int
    tlast: bool
    cycle: int


def load_frame(path):
    """Read a frame written by the caller: ``.npy`` (2-D uint8) or binary ``.pgm`` (P5, 8-bit)."""
    path = Path(path)
    if path.suffix.lower() == ".npy":
        img = np.load(path)
    else:
        data = path.read_bytes()
        fields, pos = [], 0
        while len(fields) < 4:                      # magic, width, height, maxval
            while data[pos:pos + 1].isspace():
                pos += 1
            if data[pos:pos + 1] == b"#":
                pos = data.index(b"\n", pos) + 1
                continue
            end = pos
            while not data[end:end + 1].isspace():
                end += 1
            fields.append(data[pos:end])
            pos = end
        if fields[0] != b"P5" or int(fields[3]) > 255:
            raise ValueError(f"{path} is not an 8-bit binary PGM (P5)")
        w, h = int(fields[1]), int(fields[2])
        img = np.frombuffer(data, np.uint8, w * h, pos + 1).reshape(h, w)
    if img.ndim != 2 or img.dtype != np.uint8:
        raise ValueError(f"{path}: a frame must be a 2-D uint8 array, not {img.dtype} {img.shape}")
    return np.ascontiguousarray(img)


def _gaps(rng, duty, count):
    """Idle cycles before each of ``count`` transfers, so that about ``duty`` of all cycles
    carry one (geometric gaps: independent of one another)."""
    if duty >= 1:
        return None
    return (rng.geometric(duty, count) - 1).tolist()


def _pause_pattern(rng, duty, length=65536):
    """A repeating pause pattern for cocotbext-axi (True = pause) with ``duty`` of False."""
    pattern = (rng.random(length) >= duty).tolist()

    def generate():
        while True:
            yield from pattern
    return generate()


# -- drivers ----------------------------------------------------------------------------------

def _write_thresholds(dut, pair):
    """Drive the run-time thresholds ``(high, low)``."""
    dut.threshold_high.value, dut.threshold_low.value = pair


class LeanDriver(Task):
    """Streams frames into ``s_axis`` with the fewest handle accesses per cycle.

    Per cycle one edge await and one read of ``tready``; per accepted pixel one write of
    ``tdata``; ``tlast`` and ``tuser`` are written only when they change (twice per line, twice
    per frame). Optional idle gaps (``tvalid = 0``) between pixels, drawn in advance.

    Attributes
    ----------
    done : cocotb.triggers.Event
        Set when the last pixel has been accepted.
    first, last : list of int
        Cycle in which each frame's first and last pixel was accepted.
    """

    def __init__(self, dut, frames, thresholds, gaps=None, lanes=1):
        self._dut = dut
        self._h, width = frames[0].shape
        self._frames = len(frames)
        # A beat of ``lanes`` pixels, lane 0 (the leftmost) in the low byte; _w counts beats.
        self._w = width // lanes
        self._pixels = video.pack_lanes(np.concatenate([f.ravel() for f in frames]),
                                        lanes).tolist()
        self._thresholds = thresholds
        self._gaps = gaps
        self.done = Event()
        self.first, self.last = [], []
        self.log = logging.getLogger("cocotb.tb.core.lean_driver")

    def _set_thresholds(self, frame):
        _write_thresholds(self._dut, self._thresholds[frame])

    async def _run(self):
        dut = self._dut
        tdata, tvalid, tuser, tlast, tready = (dut.s_axis__tdata, dut.s_axis__tvalid,
                                               dut.s_axis__tuser, dut.s_axis__tlast,
                                               dut.s_axis__tready)
        pixels, gaps, w = self._pixels, self._gaps, self._w
        frame_pixels = self._w * self._h
        n = len(pixels)
        edge = RisingEdge(dut.clk)
        await edge
        # pixel i is offered; col is its column; frame_start/frame_end bound its frame
        i, col, frame, frame_start, frame_end = 0, 0, 0, 0, frame_pixels - 1
        if gaps and gaps[0]:
            await ClockCycles(dut.clk, gaps[0])
        self._set_thresholds(0)
        tdata.value = pixels[0]
        tuser.value = 1
        tlast.value = int(w == 1)
        tvalid.value = 1
        while True:
            await edge
            if not tready.value:
                continue
            # pixel i was taken at this edge: offer pixel i + 1
            if i == frame_start:
                self.first.append(_cycle())
            if i == frame_end:
                self.last.append(_cycle())
            i += 1
            if i == n:
                tvalid.value = 0
                tlast.value = 0
                self.done.set()
                return
            if gaps and gaps[i]:
                tvalid.value = 0
                await ClockCycles(dut.clk, gaps[i])
                tvalid.value = 1
            tdata.value = pixels[i]
            col += 1
            if col == w:
                col = 0
                tlast.value = 0
            elif col == w - 1:
                tlast.value = 1
            if i == frame_start + 1:
                tuser.value = 0
            if i > frame_end:
                frame += 1
                frame_start = i
                frame_end += frame_pixels
                self._set_thresholds(frame)
                tuser.value = 1


class AxiDriver(Task):
    """Streams frames into ``s_axis`` with cocotbext-axi's ``AxiStreamSource``: one
    ``AxiStreamFrame`` per line (so ``tlast`` ends each line), ``tuser`` on a frame's first
    pixel, and a pause generator for random ``tvalid`` gaps.

    Attributes
    ----------
    done : cocotb.triggers.Event
        Set when every line has been handed to the bus.
    """

    def __init__(self, dut, frames, thresholds, pause=None):
        from cocotbext.axi import AxiStreamBus, AxiStreamFrame, AxiStreamSource

        self._dut = dut
        self._thresholds = thresholds
        with warnings.catch_warnings():
            # cocotbext-axi 0.1.28 initialises its signals with setimmediatevalue(), which
            # cocotb 2 deprecates; nothing else of it is affected. reset=None: its reset
            # watcher uses the deprecated Edge trigger, and the TB resets before starting it.
            warnings.filterwarnings("ignore", r"Use `handle\.set\(Immediate", DeprecationWarning)
            self.source = AxiStreamSource(AxiStreamBus.from_prefix(dut, "s_axis_"), dut.clk)
        self.source.log.setLevel(logging.WARNING)          # one INFO line per line sent
        if pause is not None:
            self.source.set_pause_generator(pause)
        self._lines = []
        h, w = frames[0].shape
        for k, img in enumerate(frames):
            for row in range(h):
                last = row == h - 1 and k + 1 < len(frames)
                self._lines.append(AxiStreamFrame(
                    bytes(img[row]), tuser=[int(row == 0)] + [0] * (w - 1),
                    tx_complete=(lambda _f, k=k: self._set_thresholds(k + 1)) if last else None))
        self.done = Event()
        self.log = logging.getLogger("cocotb.tb.core.axi_driver")

    def _set_thresholds(self, frame):
        # Called when the previous frame's last beat is put on the bus: before the next
        # start of frame, after every pixel that needs the old thresholds was offered (the
        # core samples them at the start of frame only).
        _write_thresholds(self._dut, self._thresholds[frame])

    async def _run(self):
        self._set_thresholds(0)
        for line in self._lines:
            self.source.send_nowait(line)
        await self.source.wait()
        self.done.set()


# -- monitors ---------------------------------------------------------------------------------

class _Monitor(Monitor):
    """Hands each :class:`Beat` received to its callbacks."""

    def __init__(self, callbacks):
        super().__init__(callbacks)
        self.frame = 0
        self.beats = 0

    def _emit(self, tdata, tlast, cycle):
        beat = Beat(self.frame, tdata, tlast, cycle)
        self.beats += 1
        if tlast:
            self.frame += 1
        self._publish(beat)


class LeanMonitor(_Monitor):
    """Receives ``m_axis`` beats with the fewest handle accesses.

    While ``tvalid`` is low it waits for its rising edge instead of looking at every cycle;
    while it is high, it reads ``tvalid``, ``tdata`` and ``tlast`` once per cycle. ``tready``
    is held high, or follows random gaps drawn in advance.
    """

    def __init__(self, dut, callbacks=(), gaps=None):
        super().__init__(callbacks)
        self._dut = dut
        self._gaps = gaps
        self.log = logging.getLogger("cocotb.tb.core.lean_monitor")

    async def _run(self):
        dut = self._dut
        tdata, tvalid, tlast, tready = (dut.m_axis__tdata, dut.m_axis__tvalid,
                                        dut.m_axis__tlast, dut.m_axis__tready)
        edge, rise = RisingEdge(dut.clk), RisingEdge(tvalid)
        gaps = self._gaps
        g, wait = 0, 0
        ready = True
        tready.value = 1
        while True:
            if not tvalid.value:
                await rise
            await edge
            if ready and tvalid.value:
                self._emit(int(tdata.value), bool(tlast.value), _cycle())
                if gaps:
                    wait = gaps[g]
                    g = (g + 1) % len(gaps)
                    if wait:
                        ready = False
                        tready.value = 0
            elif not ready:
                wait -= 1
                if not wait:
                    ready = True
                    tready.value = 1


class AxiMonitor(_Monitor):
    """Receives ``m_axis`` beats with cocotbext-axi's ``AxiStreamSink`` (one ``AxiStreamFrame``
    per frame: the records and the footer, which has ``tlast``), with a pause generator for
    random ``tready`` backpressure. Beats are handed on when their frame is complete."""

    def __init__(self, dut, callbacks=(), pause=None):
        from cocotbext.axi import AxiStreamBus, AxiStreamSink

        super().__init__(callbacks)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", r"Use `handle\.set\(Immediate", DeprecationWarning)
            self.sink = AxiStreamSink(AxiStreamBus.from_prefix(dut, "m_axis_"), dut.clk)
        self.sink.log.setLevel(logging.WARNING)            # one INFO line per frame
        if pause is not None:
            self.sink.set_pause_generator(pause)
        self.log = logging.getLogger("cocotb.tb.core.axi_monitor")

    async def _run(self):
        while True:
            frame = await self.sink.recv(compact=False)
            data = bytes(frame.tdata)
            if len(data) % BEAT_BYTES:
                raise AssertionError(f"frame {self.frame}: {len(data)} bytes received, not a "
                                     f"multiple of the beat ({BEAT_BYTES} bytes)")
            count = len(data) // BEAT_BYTES
            cycle = _cycle()
            for j in range(count):
                word = int.from_bytes(data[j * BEAT_BYTES:(j + 1) * BEAT_BYTES], "little")
                self._emit(word, j == count - 1, cycle)


class UnknownWatch:
    """Records the first ``x`` or ``z`` bit on any output port of the core after reset.

    Every output of ``m_axis`` (``tdata`` too, valid or not) and ``s_axis__tready`` is checked
    once when the watch starts and then in the read-only phase of each time step in which it
    changed, so the cost is per change, not per cycle. Verilator has no ``x``; there the check passes trivially, and random
    initial values (``--x-initial unique``) play its part.

    Attributes
    ----------
    error : str or None
        The first port seen unknown, with its value and the cycle.
    """

    PORTS = ("m_axis__tvalid", "m_axis__tdata", "m_axis__tlast", "m_axis__tuser",
             "s_axis__tready")

    def __init__(self, dut):
        self._handles = [getattr(dut, name) for name in self.PORTS]
        self._tasks = []
        self.error = None

    def _check(self, handle):
        value = handle.value
        if self.error is None and not value.is_resolvable:
            self.error = (f"{handle._name} is {value} at cycle {_cycle()}: an output must "
                          f"never be x or z after reset")

    async def _watch(self, handle):
        while True:
            # The settled value of the time step: within one, a zero-delay simulator passes
            # through intermediate values (``r_rdy`` rising a delta before the data it gates).
            await ReadOnly()
            self._check(handle)
            await handle.value_change

    def start(self):
        """Start watching (call after reset)."""
        self._tasks = [cocotb.start_soon(self._watch(h)) for h in self._handles]

    def stop(self):
        """Check once more and stop watching."""
        for handle in self._handles:
            self._check(handle)
        for task in self._tasks:
            task.cancel()
        self._tasks = []


# -- model and scoreboard ---------------------------------------------------------------------

class CoreModel:
    """Expected records of each frame: :func:`orbacc.model.extract` with the frame's
    run-time thresholds, as ``(keypoint dicts, footer dict)`` in the layout of
    :func:`orbacc.model.records.decode`."""

    def __init__(self, config, frames, thresholds):
        self._config = config
        self._frames = frames
        self._thresholds = thresholds
        self._expected = {}

    def expected(self, frame):
        """Return the keypoints and footer the model gives for ``frame`` (computed once)."""
        if frame not in self._expected:
            high, low = self._thresholds[frame]
            config = self._config
            if (high, low) != (config.threshold_high, config.threshold_low):
                config = config.replace(threshold_high=high, threshold_low=low)
            features = extract(self._frames[frame], config)
            self._expected[frame] = (features.records(), dict(features.footer))
        return self._expected[frame]


class Scoreboard:
    """In-order checker of the output beats against :class:`CoreModel`.

    Each beat is decoded as it arrives and compared with the next expected record of its
    frame, field by field, or with the footer when it has ``tlast``; the first difference (a
    field, a missing or an extra record) stops the comparison and sets :attr:`finished`.

    Attributes
    ----------
    finished : cocotb.triggers.Event
        Every frame's footer was received, or the first mismatch.
    error : str or None
        The first mismatch.
    """

    def __init__(self, model, names, frames, check=True):
        self._model = model
        self._names = names
        self._frames = frames
        self._check = check
        self._index = 0
        self.error = None
        self.mismatch = None
        self.compared = 0
        self.footers = []
        self._level_footers = []
        self._footer_beats = 1
        self.finished = Event()
        self.log = logging.getLogger("cocotb.tb.core.scoreboard")

    def _fail(self, text, **detail):
        if self.error is None:
            self.error = text
            #: The first mismatch as data: ``frame``, ``name``, ``record`` (an index, or
            #: ``"footer"``) and ``fields`` (name to ``{"rtl", "model"}``), or ``kind``.
            self.mismatch = detail
            self.log.error(text)
            self.finished.set()

    def _where(self, beat):
        name = self._names[beat.frame] if beat.frame < len(self._names) else "?"
        return f"frame {beat.frame} ({name!r})"

    def observe(self, beat):
        """Compare one :class:`Beat` with the model."""
        if self.error is not None:
            return
        if beat.frame >= self._frames:
            self._fail(f"a beat after the last frame's footer: tdata={beat.tdata:#x} "
                       f"tlast={int(beat.tlast)} at cycle {beat.cycle}", kind="extra beat",
                       frame=beat.frame, cycle=beat.cycle)
            return
        if not beat.tlast and records.is_level_footer(beat.tdata):
            # A pyramid's level footer: its counts join the frame's footer.
            self._level_footers.append(beat.tdata)
            return
        if beat.tlast:
            levels = [(word, False) for word in self._level_footers]
            _, footer = records.decode(levels + [(beat.tdata, True)])
            # The level footers are compared with the footer, as its level<l>_ counts.
            self._footer_beats = 1 + len(levels)
            self._level_footers = []
            self.footers.append(footer)
        if self._check:
            self._compare(beat)
        if beat.tlast:
            self._index = 0
            if beat.frame + 1 == self._frames:
                self.finished.set()
        else:
            self._index += 1

    def _compare(self, beat):
        want_kps, want_footer = self._model.expected(beat.frame)
        where = self._where(beat)
        at = {"frame": beat.frame, "name": self._names[beat.frame] if beat.frame < len(self._names)
              else None, "cycle": beat.cycle}
        if beat.tlast:
            if self._index != len(want_kps):
                nxt = want_kps[self._index] if self._index < len(want_kps) else None
                self._fail(f"{where}: footer after {self._index} records, the model has "
                           f"{len(want_kps)}; first missing record (model): {nxt}; "
                           f"footer RTL {self.footers[-1]}, model {want_footer}",
                           kind="missing records", record=self._index,
                           records={"rtl": self._index, "model": len(want_kps)}, **at)
                return
            got = self.footers[-1]
            if got != want_footer:
                keys = [k for k in sorted(set(got) | set(want_footer))
                        if got.get(k) != want_footer.get(k)]
                diff = ", ".join(f"{k}: RTL {got.get(k)} model {want_footer.get(k)}" for k in keys)
                self._fail(f"{where}: footer differs ({diff}); RTL {got}, model {want_footer}",
                           kind="footer differs", record="footer",
                           fields={k: {"rtl": got.get(k), "model": want_footer.get(k)}
                                   for k in keys}, **at)
            self.compared += self._footer_beats
            return
        (got,), _ = records.decode([(beat.tdata, False), (0, True)])
        if self._index >= len(want_kps):
            self._fail(f"{where}: extra record {self._index} (the model has {len(want_kps)}): "
                       f"RTL {got}", kind="extra record", record=self._index,
                       records={"rtl": self._index + 1, "model": len(want_kps)}, **at)
            return
        want = want_kps[self._index]
        if got != want:
            keys = [k for k in want if got[k] != want[k]]
            diff = ", ".join(f"{k}: RTL {got[k]} model {want[k]}" for k in keys)
            self._fail(f"{where}: record {self._index} of {len(want_kps)} differs ({diff}); "
                       f"RTL {got}; model {want}", kind="record differs", record=self._index,
                       fields={k: {"rtl": got[k], "model": want[k]} for k in keys}, **at)
            return
        self.compared += 1


# -- testbench --------------------------------------------------------------------------------

class CoreTB:
    """The clock, reset, driver, monitor, model and scoreboard of one run of the core."""

    def __init__(self, dut, args):
        self.dut = dut
        self.log = logging.getLogger("cocotb.tb.core")
        self.config = OrbConfig.from_dict(args["config"])
        specs = args["frames"]
        self.names = [s.get("name", Path(s["path"]).stem) for s in specs]
        self.frames = [load_frame(s["path"]) for s in specs]
        shape = (self.config.height, self.config.width)
        for name, img in zip(self.names, self.frames):
            if img.shape != shape:
                raise ValueError(f"frame {name!r} is {img.shape[1]}x{img.shape[0]}, the core "
                                 f"is {self.config.width}x{self.config.height}")
        default = (self.config.threshold_high, self.config.threshold_low)
        self.thresholds = [tuple(t) for t in args.get("thresholds") or [default] * len(self.frames)]
        self.kind = args.get("driver", "lean")
        valid, ready = args.get("valid_duty", 1.0), args.get("ready_duty", 1.0)
        rng = np.random.default_rng(args.get("seed", 0))
        self.clock = Clock(dut.clk, CLOCK_NS, unit="ns")
        self.model = CoreModel(self.config, self.frames, self.thresholds)
        self.scoreboard = Scoreboard(self.model, self.names, len(self.frames),
                                     args.get("check", True))
        self.received = []
        lanes = self.config.pixels_per_clock
        if self.kind == "axi" and lanes > 1:
            raise ValueError(f"the axi driver sends one pixel per clock, not {lanes}; use the "
                             f"lean driver")
        if self.kind == "lean":
            beats = sum(img.size for img in self.frames) // lanes
            self.driver = LeanDriver(dut, self.frames, self.thresholds, _gaps(rng, valid, beats),
                                     lanes)
            self.monitor = LeanMonitor(dut, gaps=_gaps(rng, ready, 65536))
        elif self.kind == "axi":
            self.driver = AxiDriver(dut, self.frames, self.thresholds,
                                    _pause_pattern(rng, valid) if valid < 1 else None)
            self.monitor = AxiMonitor(dut, pause=_pause_pattern(rng, ready) if ready < 1 else None)
        else:
            raise ValueError(f"driver must be 'lean' or 'axi', not {self.kind!r}")
        self.monitor.add_callback(self.received.append)
        self.monitor.add_callback(self.scoreboard.observe)
        self.unknown = UnknownWatch(dut)

    async def reset(self):
        """Start the clock and hold ``rst`` for two cycles with the input idle."""
        self.clock.start(start_high=False)
        dut = self.dut
        dut.s_axis__tvalid.value = 0
        dut.s_axis__tuser.value = 0
        dut.s_axis__tlast.value = 0
        dut.s_axis__tdata.value = 0
        dut.m_axis__tready.value = 0
        dut.threshold_high.value, dut.threshold_low.value = self.thresholds[0]
        dut.rst.value = 1
        await ClockCycles(dut.clk, 2)
        dut.rst.value = 0

    def start(self):
        """Start the watch of unknown outputs, the monitor, then the driver."""
        self.unknown.start()
        self.monitor.start()
        self.driver.start()

    def stop(self):
        self.driver.stop()
        self.monitor.stop()
        self.unknown.stop()

    def budget(self, valid, ready):
        """Cycles after which the run is declared stuck: three per pixel and four per expected
        record, stretched by the duty cycles, plus 20 000 per frame."""
        pixels = sum(img.size for img in self.frames)
        outputs = pixels // 4 + len(self.frames)
        return int((3 * pixels / valid + 4 * outputs / ready) + 20000 * len(self.frames))

    def write_output(self, path):
        """Write the beats received as JSON lines."""
        _write_beats(path, self.received)


def _write_beats(path, beats):
    """Write :class:`Beat` s as JSON lines (``orbacc.sim.simulate.backends`` reads them)."""
    digits = -(-records.BEAT_BITS // 4)
    with open(path, "w") as out:
        for b in beats:
            out.write(f'{{"frame": {b.frame}, "tdata": "{b.tdata:0{digits}x}", '
                      f'"tlast": {int(b.tlast)}, "cycle": {b.cycle}}}\n')


class _Progress:
    """JSON lines for the caller to follow while the simulator runs (``args["progress"]``):
    the start, the model's time, and each footer with the records of its frame."""

    def __init__(self, path):
        self._file = open(path, "a") if path else None
        self._records = 0

    def write(self, event):
        if self._file is not None:
            self._file.write(json.dumps(event) + "\n")
            self._file.flush()

    def footer(self, beat, tb):
        if not beat.tlast:
            self._records += 1
            return
        self.write({"event": "frame", "frame": beat.frame,
                    "name": tb.names[beat.frame] if beat.frame < len(tb.names) else None,
                    "records": self._records, "cycle": beat.cycle,
                    "ok": tb.scoreboard.error is None})
        self._records = 0


@cocotb.test()
async def test_core_frames(dut):
    """Stream the frames back to back; every record and footer equals the model's."""
    entered = time.perf_counter()
    args = cocotb_args()
    progress = _Progress(args.get("progress"))
    progress.write({"event": "start"})
    tb = CoreTB(dut, args)
    check = args.get("check", True)
    started_model = time.perf_counter()
    if check:
        for k in range(len(tb.frames)):
            tb.model.expected(k)
    model_seconds = time.perf_counter() - started_model
    progress.write({"event": "model", "seconds": model_seconds})
    tb.monitor.add_callback(lambda beat: progress.footer(beat, tb))
    valid, ready = args.get("valid_duty", 1.0), args.get("ready_duty", 1.0)
    budget = tb.budget(valid, ready)

    await tb.reset()
    start_cycle = _cycle()
    tb.start()
    started = time.perf_counter()
    timed_out = False
    try:
        await with_timeout(tb.scoreboard.finished.wait(), budget * CLOCK_NS, "ns")
    except SimTimeoutError:
        timed_out = True
    seconds = time.perf_counter() - started
    cycles = _cycle() - start_cycle
    tb.stop()

    output = args.get("output")
    if output:
        tb.write_output(output)
    footers = [b.cycle for b in tb.received if b.tlast]
    lean = isinstance(tb.driver, LeanDriver)
    per_frame = []
    for k, name in enumerate(tb.names):
        entry = {"name": name, "footer": footers[k] - start_cycle if k < len(footers) else None}
        if lean and k < len(tb.driver.first):
            entry["first_pixel"] = tb.driver.first[k] - start_cycle
        if lean and k < len(tb.driver.last):
            entry["last_pixel"] = tb.driver.last[k] - start_cycle
        if entry["footer"] is not None:
            entry["cycles"] = entry["footer"] - (per_frame[-1]["footer"] if per_frame else 0)
        per_frame.append(entry)
    tb.log.info("%d frames, %d beats in %d cycles, %.2f s: %.0f cycles/s", len(footers),
                len(tb.received), cycles, seconds, cycles / max(seconds, 1e-9))
    write_metrics({"driver": tb.kind, "frames": per_frame, "beats": len(tb.received),
                   "cycles": cycles, "seconds": seconds,
                   "cycles_per_second": cycles / max(seconds, 1e-9),
                   "model_seconds": model_seconds,
                   "setup_seconds": started - entered - model_seconds,
                   "compared": tb.scoreboard.compared, "footers": tb.scoreboard.footers,
                   "error": tb.unknown.error or tb.scoreboard.error,
                   "mismatch": tb.scoreboard.mismatch})
    # Raised rather than asserted: the message is the scoreboard's, without introspection.
    if tb.unknown.error is not None:
        raise AssertionError(tb.unknown.error)
    if tb.scoreboard.error is not None:
        raise AssertionError(tb.scoreboard.error)
    if timed_out:
        raise AssertionError(f"the core stopped: {len(footers)} of {len(tb.frames)} footers and "
                             f"{len(tb.received)} beats after {budget} cycles")


class CycleDriver(Task):
    """Drives both ports cycle by cycle with the source rule of :mod:`orbacc.model.cycles`, and
    records when things happen, for a cycle-exact comparison with that model.

    Cycle 0 is the first rising edge with ``rst`` low. At cycle n the source starts offering
    its next beat when ``valid(n)`` and holds it (``tvalid`` high, payload stable) until it is
    taken; ``m_axis__tready`` is ``ready(n)``. The input beats may be any stream, malformed
    frames included. The values are written before edge n and the handshakes read in edge
    n's callback, where both simulators still show what the core sampled.

    Attributes
    ----------
    timeline : orbacc.model.cycles.Timeline
        Filled in when :attr:`done` is set (``peaks`` read from the ``status`` port).
    """

    def __init__(self, dut, config, beats, valid, ready, footers, limit, records=False):
        from orbacc.hw.top import status_layout

        self._dut = dut
        self._beats = beats
        self._valid, self._ready = valid, ready
        self._footers = footers
        self._limit = limit
        self._status = [(name, field.offset, field.width)
                        for name, field in status_layout(config)]
        self.done = Event()
        self.stuck = False
        self.timeline = None
        #: The output beats (:class:`Beat`), when asked for with ``records=True``.
        self.records = [] if records else None

    async def _run(self):
        dut = self._dut
        s_data, s_user, s_last, s_valid, s_ready = (dut.s_axis__tdata, dut.s_axis__tuser,
                                                    dut.s_axis__tlast, dut.s_axis__tvalid,
                                                    dut.s_axis__tready)
        m_valid, m_last, m_ready = dut.m_axis__tvalid, dut.m_axis__tlast, dut.m_axis__tready
        m_data = dut.m_axis__tdata
        keep = self.records is not None
        beats, valid, ready = self._beats, self._valid, self._ready
        n = len(beats)
        edge = RisingEdge(dut.clk)
        inputs, outputs, stalls = [], [], []
        i, cycle, offering, footers = 0, 0, False, 0
        shown = (None, None, None)      # payload on the port, written only when it changes
        v_now, r_now = 0, 0
        while footers < self._footers:
            if cycle >= self._limit:
                self.stuck = True
                break
            if not offering and i < n and valid(cycle):
                offering = True
                beat = beats[i]
                if beat[0] != shown[0]:
                    s_data.value = beat[0]
                if beat[1] != shown[1]:
                    s_user.value = beat[1]
                if beat[2] != shown[2]:
                    s_last.value = beat[2]
                shown = beat
            if int(offering) != v_now:
                v_now = int(offering)
                s_valid.value = v_now
            r = int(ready(cycle))
            if r != r_now:
                r_now = r
                m_ready.value = r
            await edge
            if offering:
                if s_ready.value:
                    inputs.append(cycle)
                    i += 1
                    offering = False
                else:
                    stalls.append(cycle)
            if r and m_valid.value:
                last = bool(m_last.value)
                outputs.append((cycle, last))
                if keep:
                    self.records.append(Beat(footers, int(m_data.value), last, cycle))
                footers += last
            cycle += 1
        await Timer(1, "ns")                # the registers after the last edge
        word = int(dut.status.value)
        peaks = {name.removeprefix("peak_"): (word >> lo) & ((1 << width) - 1)
                 for name, lo, width in self._status}
        from orbacc.model.cycles import Timeline
        self.timeline = Timeline(inputs, outputs, stalls, peaks,
                                 outputs[-1][0] + 1 if outputs else 0)
        self.done.set()


@cocotb.test()
async def test_core_cycles(dut):
    """Drive a beat stream with the cycle model's source rule and input/output patterns;
    record the cycle of every accepted input beat, output beat and stall and the peak
    occupancies, and (with ``check``) assert they equal :func:`orbacc.model.cycles.simulate`.

    Arguments: ``config``, ``beats`` (``.npy`` of ``(pixel, tuser, tlast)`` rows),
    ``valid``/``ready`` (:func:`orbacc.model.cycles.pattern_dict`, or null), ``footers``
    (complete frames in the stream), ``timeline`` (JSON output), ``check``, and optionally
    ``output`` (the output beats as JSON lines).
    """
    import json

    from orbacc.model import cycles as cycle_model

    args = cocotb_args()
    config = OrbConfig.from_dict(args["config"])
    beats = [tuple(int(v) for v in row) for row in np.load(args["beats"]).tolist()]
    valid = cycle_model.pattern_from_dict(args["valid"]) if args.get("valid") else (lambda c: True)
    ready = cycle_model.pattern_from_dict(args["ready"]) if args.get("ready") else (lambda c: True)
    limit = 8 * len(beats) + 100 * (config.band_depth + config.width) + 10000
    want = None
    started = time.perf_counter()
    if args.get("check", True):
        want = cycle_model.simulate(beats, config, valid, ready)
    model_seconds = time.perf_counter() - started

    Clock(dut.clk, CLOCK_NS, unit="ns").start(start_high=False)
    dut.s_axis__tvalid.value = 0
    dut.s_axis__tuser.value = 0
    dut.s_axis__tlast.value = 0
    dut.s_axis__tdata.value = 0
    dut.m_axis__tready.value = 0
    dut.threshold_high.value = config.threshold_high
    dut.threshold_low.value = config.threshold_low
    dut.rst.value = 1
    await ClockCycles(dut.clk, 2)
    dut.rst.value = 0
    driver = CycleDriver(dut, config, beats, valid, ready, int(args["footers"]), limit,
                         records=bool(args.get("output")))
    unknown = UnknownWatch(dut)
    started = time.perf_counter()
    unknown.start()
    driver.start()
    await driver.done.wait()
    unknown.stop()
    seconds = time.perf_counter() - started
    got = driver.timeline
    Path(args["timeline"]).write_text(json.dumps(got.to_dict()))
    if driver.records is not None:
        _write_beats(args["output"], driver.records)
    write_metrics({"cycles": got.cycles, "seconds": seconds,
                   "cycles_per_second": got.cycles / max(seconds, 1e-9),
                   "model_seconds": model_seconds})
    if unknown.error is not None:
        raise AssertionError(unknown.error)
    if driver.stuck:
        raise AssertionError(f"the core stopped: {sum(f for _, f in got.outputs)} of "
                             f"{args['footers']} footers after {limit} cycles")
    if want is not None:
        difference = cycle_model.first_difference(want, got)
        if difference is not None:
            raise AssertionError(f"RTL and cycle model differ: {difference}")


@cocotb.test()
async def test_simulator_baseline(dut):
    """Measure the cost of the testbench's Python per cycle (``scripts/bench_sim.py``).

    With ``tvalid`` and ``tuser`` held high the core takes a pixel every cycle (each flagged as
    an early start of frame, which does not stop it). After one frame of warm-up, three runs
    of ``baseline_cycles`` with a constant pixel: the simulator alone (a timer, no Python per
    cycle), one edge await per cycle, and an await, a read of ``tready`` and a write of
    ``tdata`` (the same value) per cycle, the lean driver's least work. Their differences are
    the Python cost per cycle. The constant pixel keeps an event-driven simulator (Icarus),
    whose cost grows with the signal activity, from hiding that cost; Verilator evaluates the
    same code whatever the data.
    """
    args = cocotb_args()
    config = OrbConfig.from_dict(args["config"])
    n = int(args.get("baseline_cycles", 20000))
    tb_log = logging.getLogger("cocotb.tb.core.baseline")
    Clock(dut.clk, CLOCK_NS, unit="ns").start(start_high=False)
    dut.rst.value = 1
    dut.s_axis__tvalid.value = 0
    dut.m_axis__tready.value = 1
    dut.threshold_high.value = config.threshold_high
    dut.threshold_low.value = config.threshold_low
    await ClockCycles(dut.clk, 2)
    dut.rst.value = 0
    pixel = 0x5A
    dut.s_axis__tdata.value = pixel
    dut.s_axis__tuser.value = 1
    dut.s_axis__tlast.value = 0
    dut.s_axis__tvalid.value = 1
    await Timer(config.width * config.height * CLOCK_NS, "ns")
    rates = {}
    started = time.perf_counter()
    await Timer(n * CLOCK_NS, "ns")
    rates["simulator_alone"] = n / (time.perf_counter() - started)
    edge, tready, tdata = RisingEdge(dut.clk), dut.s_axis__tready, dut.s_axis__tdata
    started = time.perf_counter()
    for _ in range(n):
        await edge
    rates["one_await"] = n / (time.perf_counter() - started)
    started = time.perf_counter()
    for _ in range(n):
        await edge
        if tready.value:
            tdata.value = pixel
    rates["await_read_write"] = n / (time.perf_counter() - started)
    tb_log.info("cycles/s: %s", {k: round(v) for k, v in rates.items()})
    write_metrics({"baseline": rates, "baseline_cycles": n})
