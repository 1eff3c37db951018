"""FAST segment test and corner scores (the model of ``hw/fast.py``).

Widths and rules, which the RTL implements exactly:

* The ring is the 16 pixels of the Bresenham circle of radius 3, in the order of :data:`RING`
  (clockwise from straight below the centre, as OpenCV lists it). Arcs wrap around the ring.
* Differences ``d_i = ring_i - centre`` are 9-bit signed (-255..255).
* The **arc score** is ``max over the 16 arcs of fast_arc contiguous pixels of the minimum of d
  over the arc`` for the bright side, the same with ``-d`` for the dark side; the larger of the
  two, minus 1. It is in -256..254. A pixel is a corner at threshold ``t`` exactly when its arc
  score is ``>= t``: some arc is all ``> centre + t`` or all ``< centre - t``. The arc score does
  not depend on ``t``; with ``fast_arc=9`` it is OpenCV's ``FastFeatureDetector`` response.
* ``score="opencv"`` reports the arc score (8 bits unsigned for corners, since t >= 1).
  ``score="sad"`` reports ``sum(|d_i|)`` over the 16 pixels, 12 bits (0..4080); the segment
  test still decides cornerness.
* Only pixels with ``3 <= x <= width-4`` and ``3 <= y <= height-4`` are tested.
* The corner map that feeds NMS is taken at ``config.effective_low``; a corner is *strong* when
  its arc score is ``>= threshold_high``.
"""

import functools

import numpy as np

__all__ = ["RING", "arc_score", "sad_score", "Corners", "detect"]

#: (dx, dy) of the 16 ring pixels; y grows downwards.
RING = ((0, 3), (1, 3), (2, 2), (3, 1), (3, 0), (3, -1), (2, -2), (1, -3),
        (0, -3), (-1, -3), (-2, -2), (-3, -1), (-3, 0), (-3, 1), (-2, 2), (-1, 3))


def _arc_min(d, arc):
    """Minimum of ``d`` over each of the 16 wrapping arcs of length ``arc`` (9..16).

    ``d`` has the ring on its first axis, shape (16, K); so does the result.
    """
    dd = np.concatenate([d, d[:arc - 1]])
    m = np.minimum(dd[:-1], dd[1:])                 # windows of 2
    m = np.minimum(m[:-2], m[2:])                   # windows of 4
    m = np.minimum(m[:-4], m[4:])                   # windows of 8
    # Two windows of 8 starting at k and k+arc-8 cover the arc k..k+arc-1 exactly.
    return np.minimum(m[:16], m[arc - 8:arc + 8])


def arc_score(ring, centre, arc):
    """Arc score of pixels given their ring values.

    Parameters
    ----------
    ring : array of shape (K, 16)
        Ring pixel values in :data:`RING` order.
    centre : array of shape (K,)
        Centre pixel values.
    arc : int
        Contiguous pixels needed (``fast_arc``).

    Returns
    -------
    numpy.ndarray of int16, shape (K,)
        ``max(max_k min_arc d, max_k min_arc -d) - 1``; corner at t exactly when ``>= t``.
    """
    d = np.asarray(ring, np.int16).T - np.asarray(centre, np.int16)[None, :]
    bright = _arc_min(d, arc).max(axis=0)
    dark = _arc_min(-d, arc).max(axis=0)
    return (np.maximum(bright, dark) - 1).astype(np.int16)


def sad_score(ring, centre):
    """Sum of the 16 absolute ring differences, shape (K,), int16 in 0..4080."""
    d = ring.astype(np.int16) - np.asarray(centre, np.int16)[:, None]
    return np.abs(d).sum(axis=1, dtype=np.int16)


class Corners:
    """Corners of one image in raster order (y, then x).

    Attributes
    ----------
    y, x : numpy.ndarray of int32
        Positions.
    score : numpy.ndarray of int16
        The configured score (arc score or SAD).
    strong : numpy.ndarray of bool
        Arc score ``>= threshold_high``.
    """

    def __init__(self, y, x, score, strong):
        self.y, self.x, self.score, self.strong = y, x, score, strong

    def __len__(self):
        return len(self.y)


_STRIP = 65536


@functools.cache
def _runs(arc):
    """Table over all 16-bit ring masks: whether the mask has ``arc`` contiguous bits, wrapping."""
    m = np.arange(1 << 16, dtype=np.uint32)
    m |= m << 16                                     # unroll the ring once so runs can wrap
    r = m & (m >> 1)                                 # runs of 2
    r &= r >> 2                                      # runs of 4
    r &= r >> 4                                      # runs of 8
    r &= r >> (arc - 8)                              # two runs of 8 cover an arc of 9..12
    return (r & 0xFFFF) != 0


def _segment_test(img, t, arc):
    """Return the flat indices of the tested pixels that are corners at ``t``.

    Works on contiguous flat slices of the 8-bit image (row wrap-around lands only on the
    columns that are not tested, which are masked off): each side's 16 comparisons are packed
    into a 16-bit mask and a table says whether the mask holds a long enough run.
    ``centre + t`` and ``centre - t`` saturate at 255 and 0, where no ring pixel can pass anyway.
    """
    h, w = img.shape
    flat = img.ravel()
    lo_i, hi_i = 3 * w + 3, (h - 3) * w - 3          # (3, 3) .. (w-4, h-4)
    offsets = [dy * w + dx for dx, dy in RING]
    runs = _runs(arc)
    found = np.empty(hi_i - lo_i, bool)
    # Strips small enough to stay in cache: the temporaries then cost no page faults.
    for a in range(lo_i, hi_i, _STRIP):
        b = min(a + _STRIP, hi_i)
        c = flat[a:b]
        hi = np.minimum(c, 255 - t) + np.uint8(t)
        lo = np.maximum(c, t) - np.uint8(t)
        bright = np.zeros(b - a, np.uint16)
        dark = np.zeros(b - a, np.uint16)
        for k, o in enumerate(offsets):
            p = flat[a + o:b + o]
            bright |= np.left_shift(p > hi, k, dtype=np.uint16)
            dark |= np.left_shift(p < lo, k, dtype=np.uint16)
        found[a - lo_i:b - lo_i] = runs[bright] | runs[dark]
    full = np.zeros(h * w, bool)
    full[lo_i:hi_i] = found
    full.reshape(h, w)[:, np.r_[0:3, w - 3:w]] = False
    return np.flatnonzero(full)


def detect(image, config):
    """Find the corners that feed NMS: arc score ``>= config.effective_low``.

    Parameters
    ----------
    image : numpy.ndarray of uint8, shape (height, width)
        The image FAST runs on (raw, or blurred when ``blur_before_fast``).
    config : OrbConfig

    Returns
    -------
    Corners
    """
    img = np.ascontiguousarray(image, np.uint8)
    h, w = img.shape
    t = config.effective_low
    base = _segment_test(img, t, config.fast_arc)
    ys, xs = np.divmod(base, w)
    ys, xs = ys.astype(np.int32), xs.astype(np.int32)
    flat = img.ravel()
    ring_off = np.array([dy * w + dx for dx, dy in RING], np.int64)
    ring = flat[ring_off[:, None] + base[None, :]].T
    centre = flat[base]
    arc = arc_score(ring, centre, config.fast_arc)
    score = arc if config.score == "opencv" else sad_score(ring, centre)
    return Corners(ys, xs, score, arc >= config.threshold_high)
