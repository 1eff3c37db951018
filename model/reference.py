"""Floating-point reference: the same pipeline with continuous angles and the float blur.

The bridge to OpenCV. Detection (FAST, NMS, border, cells) is shared with the bit-exact model.
The angle is ``cv2.ORB``'s: ``cv2.fastAtan2(m01, m10)`` (degrees in [0, 360), computed in
float32) of the same integer disc moments (:func:`orbacc.model.moments.moments`), reported as
the float32 value ``cv2.ORB`` puts in ``KeyPoint.angle``. ``fastAtan2`` is an approximation, up
to about 0.01 degree from the exact ``atan2``, and that difference moves a rounded steered
sample point now and then, so the exact angle would not give ``cv2.ORB``'s descriptors; it is
:func:`exact_angles`, which the tests of the CORDIC bins compare against.

What was measured of ``cv2.ORB`` (as a black box; ``tb/test_oracle.py`` checks it): its angle
equals ``cv2.fastAtan2`` of the integer moments converted to float32, on every keypoint of the
test photographs. The moments are integers below 2**20 in magnitude, so float32 holds them and
every partial sum exactly: summing in integers or in float32 gives the same float32 inputs.
``cv2.phase`` in degrees is not the same function: it differs in the last bit on about 1 % of
the keypoints.

The descriptor samples the float32 blur (``gaussian.blur_float``, as inside ``cv2.ORB``) when
``gaussian="float"``, or the configured integer blur otherwise, with the pattern steered to the
angle (``brief.steer``). With ``gaussian="float"``, ``angle_bins=None`` and ``cell_size=0``
(plain FAST at one threshold), ``extract`` is ``cv2.ORB`` with ``scoreType=ORB_FAST_SCORE``,
``edgeThreshold=31``, ``patchSize=31``, ``nfeatures`` above the keypoint count and the same
``nlevels`` and ``scaleFactor``: the same keypoints per level, angles (float32 values,
exactly) and descriptors (every bit). With ``angle_bins`` set the reference still reports the
bin its angle rounds to (half up), for comparison with the model.
"""

import numpy as np

from . import brief, gaussian, moments
from .pipeline import Features, candidates, check_image, over_levels

__all__ = ["extract", "angles", "exact_angles", "blur", "describe"]


def blur(image, config):
    """The descriptor blur of the configuration, float or integer."""
    if config.gaussian == "float":
        return gaussian.blur_float(image)
    return gaussian.blur(image, config.gaussian)


def angles(image, y, x):
    """Orientation in degrees, [0, 360), as ``cv2.ORB`` computes it from the disc moments.

    ``cv2.fastAtan2(m01, m10)`` of each keypoint's integer moments (exact in float32).

    Returns
    -------
    numpy.ndarray of float64
        The float32 results of ``fastAtan2``, widened (``KeyPoint.angle`` of ``cv2.ORB``).
    """
    import cv2

    m10, m01 = moments.moments(image, y, x)
    # fastAtan2 takes C floats: the moments (|m| < 2**20) convert exactly. It is called one
    # keypoint at a time because the array function, cv2.phase, rounds differently.
    return np.array([cv2.fastAtan2(float(b), float(a)) for a, b in zip(m10.tolist(),
                                                                        m01.tolist())],
                    np.float32).astype(np.float64)


def exact_angles(image, y, x):
    """The exact orientation ``degrees(atan2(m01, m10)) mod 360`` in float64, [0, 360)."""
    m10, m01 = moments.moments(image, y, x)
    return np.degrees(np.arctan2(m01, m10)) % 360.0


def describe(blurred, y, x, angle):
    """Descriptors steered to continuous angles (degrees), as ``cv2.ORB.compute`` does."""
    return brief.describe(blurred, y, x, brief.steer(angle))


def extract(image, config):
    """Extract features with continuous angles; any configuration is accepted.

    Every level of ``config.levels`` runs as in :func:`orbacc.model.extract` (the same pyramid,
    per-level rules, order and footer).

    Returns
    -------
    Features
        ``angle`` holds the continuous angles (:func:`angles`); ``angle_bin`` the nearest bin,
        or -1 when ``angle_bins`` is None.
    """
    return over_levels(check_image(image, config), config, _extract_level)


def _extract_level(img, config):
    """:func:`extract` on one level image (``config``: that level's configuration)."""
    blurred = blur(img, config)
    # FAST on a float blur is not defined by the hardware; detection always uses integer data.
    fast_input = gaussian.blur(img, "opencv" if config.gaussian == "float" else config.gaussian)
    y, x, score, strong, footer = candidates(img, fast_input, config)
    ang = angles(img, y, x)
    if config.angle_bins:
        bins = np.floor(ang * config.angle_bins / 360.0 + 0.5).astype(np.int32) % config.angle_bins
    else:
        bins = np.full(len(y), -1, np.int32)
    desc = describe(blurred, y, x, ang)
    n = len(y)
    return Features(x=x.astype(np.int32), y=y.astype(np.int32), score=score.astype(np.int32),
                    angle_bin=bins, strong=strong, level=np.zeros(n, np.int32),
                    descriptors=desc, footer=footer, angle=ang)
