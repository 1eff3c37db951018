"""Steered BRIEF with a rotation look-up table (the model of ``hw/brief.py``).

* The 256 point pairs are the ones measured from ``cv2.ORB`` (:func:`pattern.load_pattern`),
  coordinates within +-13, x right and y down.
* Steering to an angle of ``theta`` degrees follows OpenCV in float32:
  ``r = float32(theta) * float32(pi/180)``, ``a = float32(cos r)``, ``b = float32(sin r)``,
  ``x' = rint(x*a - y*b)``, ``y' = rint(x*b + y*a)`` with every product and difference rounded
  to float32 and rint rounding half to even. Steered points lie within +-18 (:data:`REACH`).
* The hardware table holds, for each bin b, the pattern steered to ``360*b/B`` degrees
  (:func:`lut`), built at generation time: 512 points of two 6-bit signed offsets per bin.
* Bit i of byte j is set when ``I(p1) < I(p2)`` for pair 8j+i (LSB first), where I is the
  blurred image; the descriptor is 32 bytes in OpenCV's order.
"""

import functools

import numpy as np

from .pattern import load_pattern

__all__ = ["REACH", "steer", "lut", "describe", "describe_binned"]

#: Largest |offset| of a steered point; the patch is (2*REACH+1) pixels square.
REACH = 18


def steer(angles):
    """Steer the pattern to each angle as ``cv2.ORB`` does.

    Parameters
    ----------
    angles : array of float, shape (N,)
        Degrees.

    Returns
    -------
    numpy.ndarray of int8, shape (N, 256, 4)
        ``[x1', y1', x2', y2']`` per pair.
    """
    p = load_pattern().astype(np.float32)
    r = np.asarray(angles, np.float32) * np.float32(np.pi / 180)
    a = np.cos(r.astype(np.float64)).astype(np.float32)[:, None]
    b = np.sin(r.astype(np.float64)).astype(np.float32)[:, None]
    out = np.empty((len(r), 256, 4), np.int8)
    for k in (0, 2):
        x, y = p[None, :, k], p[None, :, k + 1]
        out[:, :, k] = np.rint(x * a - y * b)
        out[:, :, k + 1] = np.rint(x * b + y * a)
    return out


@functools.cache
def lut(bins):
    """Return the rotation table: the pattern steered to each bin's angle, shape (bins, 256, 4)."""
    table = steer(360.0 * np.arange(bins) / bins)
    table.setflags(write=False)
    return table


def _sample(blurred, y, x, off1, off2):
    """Compare blurred pixels at flat offsets ``off1`` and ``off2`` (N, 256) from each keypoint."""
    flat = np.ascontiguousarray(blurred).ravel()
    base = (np.asarray(y, np.int32) * blurred.shape[1] + np.asarray(x, np.int32))[:, None]
    return np.packbits(flat.take(base + off1) < flat.take(base + off2), axis=1, bitorder="little")


def describe(blurred, y, x, points):
    """Sample the blurred image with steered pairs and pack the bits.

    Parameters
    ----------
    blurred : numpy.ndarray of uint8, shape (H, W)
    y, x : arrays of int, shape (N,)
        Keypoints, at least :data:`REACH` pixels from every edge.
    points : numpy.ndarray of int, shape (N, 256, 4)
        Steered pairs for each keypoint (rows of :func:`lut` or of :func:`steer`).

    Returns
    -------
    numpy.ndarray of uint8, shape (N, 32)
    """
    w = blurred.shape[1]
    p = np.asarray(points, np.int32)
    return _sample(blurred, y, x, p[:, :, 1] * w + p[:, :, 0], p[:, :, 3] * w + p[:, :, 2])


@functools.cache
def _lut_offsets(bins, width):
    p = lut(bins).astype(np.int32)
    return p[:, :, 1] * width + p[:, :, 0], p[:, :, 3] * width + p[:, :, 2]


def describe_binned(blurred, y, x, bins, angle_bins):
    """Same as :func:`describe` with the rotation-table row of each keypoint's bin."""
    off1, off2 = _lut_offsets(angle_bins, blurred.shape[1])
    b = np.asarray(bins, np.intp)
    return _sample(blurred, y, x, off1[b], off2[b])
