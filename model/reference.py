"""Floating-point reference: the same pipeline with continuous angles and the float blur.

The bridge to OpenCV. Detection (FAST, NMS, border, cells) is shared with the bit-exact model;
the angle is ``degrees(atan2(m01, m10)) mod 360`` in float64 from the same integer moments, and
the descriptor samples the float32 blur (``gaussian.blur_float``, as inside ``cv2.ORB``) when
``gaussian="float"``, or the configured integer blur otherwise, with the pattern steered to the
angle itself (``brief.steer``). With ``angle_bins`` set the reference still reports the bin the
exact angle rounds to (half up), for comparison with the model.
"""

import numpy as np

from . import brief, gaussian, moments
from .pipeline import Features, candidates, check_image

__all__ = ["extract", "angles", "blur", "describe"]


def blur(image, config):
    """The descriptor blur of the configuration, float or integer."""
    if config.gaussian == "float":
        return gaussian.blur_float(image)
    return gaussian.blur(image, config.gaussian)


def angles(image, y, x):
    """Continuous orientation in degrees, [0, 360), from the disc moments."""
    m10, m01 = moments.moments(image, y, x)
    return np.degrees(np.arctan2(m01, m10)) % 360.0


def describe(blurred, y, x, angle):
    """Descriptors steered to continuous angles (degrees), as ``cv2.ORB.compute`` does."""
    return brief.describe(blurred, y, x, brief.steer(angle))


def extract(image, config):
    """Extract features with continuous angles; any configuration is accepted.

    Returns
    -------
    Features
        ``angle`` holds the continuous angles; ``angle_bin`` the nearest bin, or -1 when
        ``angle_bins`` is None.
    """
    img = check_image(image, config)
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
