"""The pyramid's resizer: ``cv2.resize(src, (w, h), interpolation=cv2.INTER_LINEAR_EXACT)``, bit
for bit, for the downscales a configuration allows (the model of the hardware resizer).

Measured on OpenCV as a black box (``tb/test_resize.py`` repeats the measurements): impulses
of every value 0..255 in one column of a frame give each output pixel's two weights, and random
frames, photographs and every size pair with exact ties check the whole rule. The rule, which
is the hardware's specification:

**Taps.** Along each axis separately, source length ``S`` and destination length ``D``
(``D <= S``), output index ``d`` in 0..D-1. In IEEE double arithmetic, in this order::

    inv   = D / S
    scale = 1 / inv                     # not S / D: that differs at exact ties
    f     = (d + 0.5) * scale - 0.5     # >= 0, since scale >= 1
    i     = floor(f)
    w1    = rint((f - i) * 256)         # half to even
    if w1 == 256: i, w1 = i + 1, 0      # the same output; keeps the weight in 8 bits

The output reads source pixels ``i`` and ``min(i + 1, S - 1)`` with weights ``w0 = 256 - w1``
and ``w1``, both in 0..256 with 8 fraction bits (the clamp only ever meets a zero weight).
The ties of ``w1`` are real: with ``256 | D`` the exact fraction is k + 1/2, and the double
``scale`` decides them, so a table computed from the exact ratio would differ (D = 768,
S = 1535 has such a column). Consecutive outputs advance ``i`` by 1 or 2 for scale factors
up to 2, and by at most 3 when the rounded level sizes make ``S / D`` a little above 2.

**Sum and rounding.** In exact integers: the horizontal pass gives
``r = w0 * p[i] + w1 * p[i + 1]``, 16 bits (at most 255 * 256); the vertical pass
``v = w0' * r[j] + w1' * r[j + 1]``, 24 bits (at most 255 * 2**16), with the taps ``j`` and
weights of the rows; the output is ``(v + 2**15) >> 16``: one rounding, half up, in 0..255.
Nothing is rounded between the passes, so the order of the passes does not matter.

A destination as large as the source (a level that rounds to the size of the one before) is a
copy: ``scale`` is 1, every ``w1`` is 0.

The pyramid (:func:`pyramid`): level 0 is the frame; level l is this resize of level l - 1 to
``config.level_sizes[l]``, as ``cv2.ORB`` builds its levels from the level before (a resize
from level 0 gives other pixels, and other keypoints).
"""

import functools

import numpy as np

__all__ = ["WEIGHT_BITS", "taps", "axis_plan", "resize", "pyramid"]

#: Fraction bits of a resize weight (the two weights of an output sum to ``2**WEIGHT_BITS``).
WEIGHT_BITS = 8


@functools.lru_cache(maxsize=64)
def _taps(src, dst):
    d = np.arange(dst, dtype=np.float64)
    scale = 1.0 / (float(dst) / float(src))
    f = (d + 0.5) * scale - 0.5
    i = np.floor(f)
    w1 = np.rint((f - i) * 256.0).astype(np.int64)
    i = i.astype(np.int64)
    carry = w1 == 256
    i[carry] += 1
    w1[carry] = 0
    i0 = np.minimum(i, src - 1)
    i1 = np.minimum(i + 1, src - 1)
    out = (i0, i1, (256 - w1).astype(np.int64), w1)
    for a in out:
        a.setflags(write=False)
    return out


def taps(src, dst):
    """The taps of one axis, from ``src`` pixels down to ``dst``.

    Parameters
    ----------
    src, dst : int
        Source and destination lengths, ``1 <= dst <= src``.

    Returns
    -------
    (i0, i1, w0, w1) : tuple of read-only numpy.ndarray of int64, shape (dst,)
        Output d is ``(w0[d] * p[i0[d]] + w1[d] * p[i1[d]])`` in units of 1/256;
        ``w0 + w1 == 256``, ``w1`` in 0..255 and ``i1 == min(i0 + 1, src - 1)``.
    """
    if isinstance(src, bool) or isinstance(dst, bool) or not (
            isinstance(src, (int, np.integer)) and isinstance(dst, (int, np.integer))):
        raise ValueError(f"src and dst must be integers, not {src!r} and {dst!r}")
    if not 1 <= dst <= src:
        raise ValueError(f"resize needs 1 <= dst <= src (a downscale), not {dst} from {src}")
    return _taps(int(src), int(dst))


def resize(image, size):
    """Resize a uint8 image down to ``size = (width, height)`` as INTER_LINEAR_EXACT does.

    Parameters
    ----------
    image : numpy.ndarray of uint8, shape (H, W)
    size : (int, int)
        ``(width, height)``, each no larger than the image's.

    Returns
    -------
    numpy.ndarray of uint8, shape (height, width)
    """
    img = np.asarray(image)
    if img.ndim != 2 or img.dtype != np.uint8:
        raise ValueError(f"image must be a 2-D uint8 array, not {img.dtype} {img.shape}")
    w, h = size
    x0, x1, a0, a1 = taps(img.shape[1], w)
    y0, y1, b0, b1 = taps(img.shape[0], h)
    # Rows first (fewer rows for the wider horizontal pass); uint16 holds 255 * 256 and uint32
    # the 24-bit sum, so both passes are exact.
    rows = (img[y0].astype(np.uint32) * b0.astype(np.uint32)[:, None]
            + img[y1].astype(np.uint32) * b1.astype(np.uint32)[:, None])
    v = rows[:, x0] * a0.astype(np.uint32) + rows[:, x1] * a1.astype(np.uint32)
    v += np.uint32(1 << 15)
    v >>= np.uint32(16)
    return v.astype(np.uint8)


def pyramid(image, config):
    """The level images of ``image`` under ``config``: a list of ``config.levels`` uint8 arrays,
    level 0 the image itself, level l the resize of level l - 1 to ``config.level_sizes[l]``."""
    levels = [np.asarray(image)]
    for w, h in config.level_sizes[1:]:
        levels.append(resize(levels[-1], (w, h)))
    return levels


def axis_plan(src, dst, axis="width"):
    """The tap table of one axis as the hardware walks it: one entry per destination index.

    The trigger of destination ``d`` is source position ``t(d) = i(d) + 1`` (``i`` from
    :func:`taps`), the position at which both of its pixels are in. A
    trigger at ``t = src`` is *virtual*: a position after the line that reads no pixel. The
    table is walked cyclically, line after line, so entry 0's step is counted from the last
    trigger of the line before.

    Parameters
    ----------
    src, dst : int
        Source and destination lengths, ``4 <= dst <= src``.
    axis : str
        Name used in error messages.

    Returns
    -------
    first : int
        ``t(0)``, the position of the first trigger in a line (the countdown's start).
    entries : list of dict
        Per destination index: ``step`` (positions since the previous trigger, at least 1),
        ``w1``, ``virtual`` (the trigger is the virtual position) and ``last`` (``d = dst - 1``).

    Raises
    ------
    ValueError
        If the sizes are not a downscale the hardware walks: ``dst`` below 4 (the line memory
        is read three triggers ahead of its write), or a last trigger before the last source
        position (the line would end after its last destination column, beyond a factor of
        about 3).
    """
    if not 4 <= dst <= src:
        raise ValueError(f"{axis} must be a destination size in 4..{src} (from {src}), not {dst}")
    i0, _, _, w1 = taps(src, dst)
    t = [int(i) + 1 for i in i0]
    if t[-1] < src - 1:
        raise ValueError(f"{axis} must shrink by at most about 3 ({src} to {dst} leaves source "
                         f"positions after the last tap)")
    length = src + (t[-1] == src)       # positions per line, the virtual one included
    steps = [length - t[-1] + t[0]] + [b - a for a, b in zip(t, t[1:])]
    assert min(steps) >= 1
    assert t[-1] < src or w1[-1] == 0  # the clamp only meets a zero weight
    return t[0], [{"step": s, "w1": int(w), "virtual": int(tt == src), "last": int(d == dst - 1)}
                  for d, (s, w, tt) in enumerate(zip(steps, w1, t))]
