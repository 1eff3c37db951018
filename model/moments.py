"""Intensity-centroid moments over the disc of radius 15 (the model of ``hw/moments.py``).

The disc has, for row offset ``v`` (-15..15, y down), the columns ``-r(|v|)..r(|v|)`` with
``r = HALF_WIDTHS``: 749 pixels, the patch of ``cv2.ORB`` with patchSize 31. On the unblurred
image, ``m10 = sum(u * I)`` and ``m01 = sum(v * I)``. Both are exact integers in
-624240..624240, so 21-bit two's complement holds them.

The model sums each row segment from row prefix sums (``sum I`` and ``sum x*I``), which is the
same integer as the direct sum; the hardware keeps per-column partial sums as the window slides.
"""

import numpy as np

__all__ = ["RADIUS", "HALF_WIDTHS", "MOMENT_BITS", "disc", "moments"]

RADIUS = 15
HALF_WIDTHS = (15, 15, 15, 15, 14, 14, 14, 13, 13, 12, 11, 10, 9, 8, 6, 3)
MOMENT_BITS = 21


def disc():
    """Return the (u, v) offsets of the 749 disc pixels, rows top to bottom, left to right."""
    return [(u, v) for v in range(-RADIUS, RADIUS + 1)
            for u in range(-HALF_WIDTHS[abs(v)], HALF_WIDTHS[abs(v)] + 1)]


def moments(image, y, x):
    """Return ``(m10, m01)`` of the disc around each keypoint.

    Parameters
    ----------
    image : numpy.ndarray of uint8, shape (H, W)
        The unblurred image.
    y, x : arrays of int
        Keypoints, at least 15 pixels from every edge.

    Returns
    -------
    (numpy.ndarray of int64, numpy.ndarray of int64)
    """
    img = np.asarray(image)
    h, w = img.shape
    # Row prefix sums of I and x*I; int32 holds them up to width 2900.
    acc = np.int32 if 255 * w * w < 2 ** 31 else np.int64
    s = np.zeros((h, w + 1), acc)
    t = np.zeros((h, w + 1), acc)
    np.cumsum(img, axis=1, dtype=acc, out=s[:, 1:])
    np.cumsum(img * np.arange(w, dtype=acc), axis=1, out=t[:, 1:])
    s, t = s.ravel(), t.ravel()
    y = np.asarray(y, np.int64)[:, None]
    x = np.asarray(x, np.int64)[:, None]
    v = np.arange(-RADIUS, RADIUS + 1)[None, :]
    r = np.array(HALF_WIDTHS)[np.abs(v)]
    row = (y + v) * (w + 1)
    right, left = row + x + r + 1, row + x - r
    seg_s = s[right] - s[left]
    seg_t = t[right] - t[left]
    m10 = (seg_t - x * seg_s).sum(axis=1, dtype=np.int64)
    m01 = (v * seg_s).sum(axis=1, dtype=np.int64)
    return m10, m01
