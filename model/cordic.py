"""Integer CORDIC from moments to an angle bin (the model of ``hw/cordic.py``).

With B = ``angle_bins``, bin b stands for the angle 360*b/B degrees and holds the directions
nearest to it: bin 0 spans -180/B .. +180/B degrees. The angle is ``atan2(m01, m10)`` with y
down, as ``cv2.ORB`` measures it. Steps, all in two's-complement integers:

1. ``x = m10 << G``, ``y = m01 << G`` with G = ``config.cordic_guard``; ``(0, 0)`` (a
   perfectly balanced patch) is bin 0, like ``atan2(0, 0) = 0``, and skips the rest.
2. Half-plane fold: if ``x < 0`` then ``x, y = -x, -y`` and the accumulator starts at
   ``z = B * 2**(F-1)`` (half a turn); otherwise ``z = 0``. F = ``config.cordic_frac``; z
   counts bins with F fraction bits.
3. Vectoring stages i = 0 .. n-1 (n = ``config.cordic_stages``), with ``>>`` an arithmetic
   (flooring) shift and both updates from the old x and y:
   if ``y > 0``: ``x, y, z = x + (y >> i), y - (x >> i), z + A[i]``;
   else: ``x, y, z = x - (y >> i), y + (x >> i), z - A[i]``,
   where ``A[i] = round(atan(2**-i) * B / (2*pi) * 2**F)`` (:func:`angle_table`, round half
   to even).
4. ``bin = ((z + 2**(F-1)) >> F) mod B``: the angle rounded half up to the nearest bin, so a
   CORDIC angle exactly half-way lands in the upper bin. The stages turn the folded vector by at
   most 99.9 degrees, so before the modulo the value lies in -B .. B-1 (about -B/4 .. 3B/4 with
   enough stages), and the hardware adds B to a negative value and nothing else.

Widths: x and y need ``MOMENT_BITS + G + 3`` bits (the CORDIC gain is below 1.65 and the fold
adds no bit); z needs ``bin_bits + F + 2``.

The CORDIC angle differs from the exact one by at most :func:`tolerance` degrees, so a direction
closer than that to a bin edge may fall into either neighbouring bin, which is the only way
the bin can differ from rounding the exact angle.
"""

import math

import numpy as np

from .moments import MOMENT_BITS

__all__ = ["angle_table", "xy_bits", "z_bits", "to_bin", "bin_angle", "tolerance"]


def angle_table(config):
    """Return the per-stage angle constants ``A[i]`` in bins * 2**F, as Python ints."""
    scale = config.angle_bins / (2 * math.pi) * 2 ** config.cordic_frac
    return tuple(int(np.rint(math.atan(2.0 ** -i) * scale)) for i in range(config.cordic_stages))


def xy_bits(config):
    """Width of the CORDIC x and y registers."""
    return MOMENT_BITS + config.cordic_guard + 3


def z_bits(config):
    """Width of the CORDIC angle accumulator."""
    return config.bin_bits + config.cordic_frac + 2


def to_bin(m10, m01, config):
    """Turn moments into angle bins with the integer steps above.

    Parameters
    ----------
    m10, m01 : arrays of int
    config : OrbConfig

    Returns
    -------
    numpy.ndarray of int16
    """
    config.require_exact("the CORDIC")
    bins, frac = config.angle_bins, config.cordic_frac
    x = np.asarray(m10, np.int64) << config.cordic_guard
    y = np.asarray(m01, np.int64) << config.cordic_guard
    fold = x < 0
    x = np.where(fold, -x, x)
    y = np.where(fold, -y, y)
    z = np.where(fold, bins << (frac - 1), 0).astype(np.int64)
    for i, a in enumerate(angle_table(config)):
        cw = y > 0
        x, y = np.where(cw, x + (y >> i), x - (y >> i)), np.where(cw, y - (x >> i), y + (x >> i))
        z = np.where(cw, z + a, z - a)
    b = ((z + (1 << (frac - 1))) >> frac) % bins
    zero = (np.asarray(m10) == 0) & (np.asarray(m01) == 0)
    return np.where(zero, 0, b).astype(np.int16)


def bin_angle(b, bins):
    """Angle in degrees that bin ``b`` stands for: ``360 * b / bins``."""
    return 360.0 * np.asarray(b) / bins


def tolerance(config, m10=None, m01=None):
    """Bound in degrees on |CORDIC angle - exact angle|.

    The sum of the residual after n stages (atan(2**-(n-1))), the rounding of the angle table
    (n/2 units of 2**-F bins) and, when the moments are given, the truncation of the shifts
    (at most 2 units in the last place of a vector of length 2**G * max(|m10|, |m01|) per stage).
    """
    n, frac = config.cordic_stages, config.cordic_frac
    deg = math.degrees(math.atan(2.0 ** -(n - 1))) + 360.0 / config.angle_bins * n * 2.0 ** -(frac + 1)
    if m10 is None:
        return deg
    mag = np.maximum(np.maximum(np.abs(m10), np.abs(m01)), 1).astype(np.float64) * 2.0 ** config.cordic_guard
    return deg + np.degrees(2.0 * n / mag)
