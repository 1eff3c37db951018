"""The bit-exact golden model: the stages chained as the accelerator chains them.

``extract(image, config)`` runs, on one 8-bit frame of the configured size:

1. ``gaussian.blur`` (integer kernel) -> the blurred frame;
2. ``fast.detect`` on the raw frame (or the blurred one with ``blur_before_fast``) at
   ``effective_low``, with the configured score and the strong flag;
3. ``nms.suppress``; 4. ``cells.in_border`` and ``cells.select``;
5. ``moments.moments`` on the raw frame and ``cordic.to_bin``;
6. ``brief.describe`` on the blurred frame with the rotation table row of each keypoint's bin.

Records come out in raster order. ``level`` is 0 (one pyramid level).
"""

import dataclasses

import numpy as np

from . import brief, cells, cordic, fast, gaussian, moments, nms

__all__ = ["Features", "extract", "check_image", "candidates"]


@dataclasses.dataclass
class Features:
    """Keypoints and descriptors of one frame, in raster order.

    Attributes
    ----------
    x, y : numpy.ndarray of int32
    score : numpy.ndarray of int32
    angle_bin : numpy.ndarray of int32
        Bin index, or -1 where the angle is continuous (reference with ``angle_bins=None``).
    strong : numpy.ndarray of bool
    level : numpy.ndarray of int32
    descriptors : numpy.ndarray of uint8, shape (N, 32)
        OpenCV byte and bit order.
    footer : dict
        ``keypoints``, ``strong``, ``weak``, ``candidates``, ``overflow``, ``errors``.
    angle : numpy.ndarray of float64 or None
        Degrees in [0, 360): the continuous angle (reference, OpenCV) or the bin's angle.
    """

    x: np.ndarray
    y: np.ndarray
    score: np.ndarray
    angle_bin: np.ndarray
    strong: np.ndarray
    level: np.ndarray
    descriptors: np.ndarray
    footer: dict
    angle: np.ndarray | None = None

    def __len__(self):
        return len(self.x)

    def records(self):
        """Return the keypoints as a list of dicts (the JSON schema's ``keypoints``)."""
        return [{"x": int(x), "y": int(y), "score": int(s), "angle_bin": int(b),
                 "strong": bool(st), "level": int(lv), "descriptor": d.tobytes().hex()}
                for x, y, s, b, st, lv, d in zip(self.x, self.y, self.score, self.angle_bin,
                                                 self.strong, self.level, self.descriptors)]


def check_image(image, config):
    """Return ``image`` as a C-contiguous uint8 array, or raise ValueError if it does not fit."""
    img = np.asarray(image)
    if img.ndim != 2:
        raise ValueError(f"image must be 2-D (grey), not {img.ndim}-D with shape {img.shape}")
    if img.dtype != np.uint8:
        raise ValueError(f"image must be uint8, not {img.dtype}")
    if img.shape != (config.height, config.width):
        raise ValueError(f"image is {img.shape[1]}x{img.shape[0]} but the configuration is "
                         f"{config.width}x{config.height} (set width and height)")
    return np.ascontiguousarray(img)


def candidates(image, blurred, config):
    """Run FAST, NMS, the border rule and the cell filter.

    Returns
    -------
    (y, x, score, strong, footer)
        The surviving keypoints in raster order and the footer counts.
    """
    corners = fast.detect(blurred if config.blur_before_fast else image, config)
    keep = nms.suppress(corners, image.shape)
    y, x, score, strong = corners.y[keep], corners.x[keep], corners.score[keep], corners.strong[keep]
    inside = cells.in_border(y, x, config)
    y, x, score, strong = y[inside], x[inside], score[inside], strong[inside]
    survive, overflow = cells.select(y, x, strong, config)
    footer = {"keypoints": int(survive.sum()), "strong": int(strong[survive].sum()),
              "weak": int((~strong[survive]).sum()), "candidates": int(len(y)),
              "overflow": overflow, "errors": 0}
    return y[survive], x[survive], score[survive], strong[survive], footer


def extract(image, config):
    """Extract ORB features bit-exactly as the accelerator does.

    Parameters
    ----------
    image : numpy.ndarray of uint8, shape (height, width)
    config : OrbConfig
        Must be bit-exact (integer blur, binned angles).

    Returns
    -------
    Features
    """
    config.require_exact()
    img = check_image(image, config)
    blurred = gaussian.blur(img, config.gaussian)
    y, x, score, strong, footer = candidates(img, blurred, config)
    m10, m01 = moments.moments(img, y, x)
    bins = cordic.to_bin(m10, m01, config)
    desc = brief.describe_binned(blurred, y, x, bins, config.angle_bins)
    n = len(y)
    return Features(x=x.astype(np.int32), y=y.astype(np.int32), score=score.astype(np.int32),
                    angle_bin=bins.astype(np.int32), strong=strong, level=np.zeros(n, np.int32),
                    descriptors=desc, footer=footer,
                    angle=cordic.bin_angle(bins, config.angle_bins))
