"""Descriptor engines: which surviving keypoints get a description (the model of ``hw/engine.py``).

The core describes keypoints with a pool of ``config.engines`` engines. An engine copies a
keypoint's patch as its 37 columns stream by, starting with the blurred column 18 left of the
keypoint (:data:`orbacc.model.timing.ENGINE_COLUMNS` beats of the stream, one column each),
then evaluates the 256 point pairs on its own. A keypoint *starts* in the beat of its patch's
first column; the stream beats of one frame are its pixels in raster order, so keypoint k of
row y at column x starts at beat index ``s = y * width + x`` (up to a constant).

**Lanes.** With P pixels per clock a start beat holds P columns, a capture lasts
``orbacc.model.timing.engine_beats`` beats, and the engine waits for its bin after the capture
(``late_bin``), which the stream must move on for too: a keypoint is dropped when each of the
``engines`` keypoints started last is still within its capture or its wait, i.e. its start
beat lies at most ``max(engine_beats - 1, bin_at)`` beats after theirs (``timing()['bin_at']``,
by ``x mod P``). At four and eight lanes several keypoints can start with one beat; they are
taken in raster (column) order, one a clock while the stream waits, and the rule is the same
(a keypoint of the same beat as the ones before it lies 0 beats after them).

**Rule.** The survivors of the cell rule (``orbacc.model.cells.band_buffer``; the core starts
a description only after the keypoint's band is decided) are taken in raster order. A
keypoint finds every engine busy and all of them still copying patches exactly when the
``engines`` keypoints started last all started within the 36 beats before it (``s - s_j <= 36``:
their patches are not yet complete, and no engine can become free without the stream moving
on): it is *dropped* (not described, never sent) and counted in the footer's ``dropped``.
Otherwise it is described; if every engine is busy but one of them is already evaluating, the
input stalls until an engine is free, which changes only when things happen
(:mod:`orbacc.model.cycles`), never the records.

Keypoints of different rows start at least ``2 * border >= 42`` beats apart (a row of
``width`` beats less the columns keypoints can take, ``width - 2 * border``), so only keypoints
of one row copy patches at the same time: a drop needs more than ``engines`` surviving keypoints
within 37 columns of one row. Strict 3 x 3 NMS allows at most 19 there (two columns apart),
so with ``engines >= 19`` nothing is ever dropped: the configuration to compare with OpenCV,
which knows no engines, on dense frames. With the default 8 engines, bundled photographs at 640 x 480 drop none, except
scikit-image's ``page`` (2 of 3,307 survivors; ``docs/architecture.md``).
"""

import collections

import numpy as np

from . import timing as _timing
from .timing import ENGINE_COLUMNS

__all__ = ["started"]


def started(y, x, config):
    """Mask of the surviving keypoints that an engine describes.

    Parameters
    ----------
    y, x : arrays of int, shape (N,)
        Surviving keypoints of one frame (one level), raster order.
    config : OrbConfig
        Gives ``engines`` and ``width``.

    Returns
    -------
    numpy.ndarray of bool, shape (N,)
        False for the dropped keypoints (see the module docstring).
    """
    y, x = np.asarray(y, np.int64), np.asarray(x, np.int64)
    keep = np.ones(len(y), bool)
    e = config.engines
    lanes = config.pixels_per_clock
    if lanes == 1:
        span = np.full(len(y), ENGINE_COLUMNS - 1)
        beat = y * config.width + x
    else:
        # In beats of P columns; an engine is bound to the stream until its bin has come.
        first = y * config.width + x - _timing.START_OFFSET
        beat, lane = first // lanes, first % lanes
        bin_at = np.array(_timing.timing(config)["bin_at"])[x % lanes]
        beats = np.array([_timing.engine_beats(lanes, n) for n in range(lanes)])[lane]
        span = np.maximum(beats - 1, bin_at)
    # Only a run of more than `engines` keypoints close together can drop one.
    if len(beat) <= e or not np.any(beat[e:] - beat[:-e] <= span.max()):
        return keep
    recent = collections.deque(maxlen=e)             # (beat, span) of the last `engines` started
    for k, (s, d) in enumerate(zip(beat.tolist(), span.tolist())):
        if len(recent) == e and all(s - r <= q for r, q in recent):
            keep[k] = False
        else:
            recent.append((s, d))
    return keep
