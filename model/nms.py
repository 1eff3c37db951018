"""3x3 non-maximum suppression (the model of ``hw/nms.py``).

A corner survives when its score is strictly greater than the score of each of its 8
neighbours, where a pixel that is not a corner (including every untested pixel) counts 0.
Corner scores are always >= 1 (t >= 1), so a corner never loses to a non-corner. Equal scores
suppress each other. One NMS serves both thresholds: it runs on the corner map at
``effective_low``; with the ``"opencv"`` score, a strong survivor is exactly a survivor of an
NMS run at ``threshold_high`` alone, because every corner that is weak has a smaller score.
"""

import numpy as np

__all__ = ["suppress"]

_NEIGHBOURS = ((-1, -1), (0, -1), (1, -1), (-1, 0), (1, 0), (-1, 1), (0, 1), (1, 1))


def suppress(corners, shape):
    """Return the mask of corners that survive NMS.

    Parameters
    ----------
    corners : fast.Corners
    shape : (height, width)

    Returns
    -------
    numpy.ndarray of bool, shape (len(corners),)
    """
    h, w = shape
    plane = np.zeros(h * w, np.int16)
    base = corners.y.astype(np.int64) * w + corners.x
    plane[base] = corners.score
    keep = np.ones(len(corners), bool)
    for dx, dy in _NEIGHBOURS:
        keep &= corners.score > plane[base + dy * w + dx]
    return keep
