"""BRIEF test point pairs of OpenCV's ORB, as measured data.

The 256 point pairs were measured as a black box through
``cv2.ORB.compute`` by ``scripts/measure_pattern.py`` and are stored, with
their provenance, in ``data/brief_pattern.json`` of this package.

Pair ``k = 8*byte + bit`` (LSB first) sets its descriptor bit when
``I(x1, y1) < I(x2, y2)`` on the blurred image, with offsets (x right,
y down) from the keypoint, rotated by the keypoint angle.
"""

import functools
import importlib.resources
import json

import numpy as np

__all__ = ["load_pattern", "load_provenance"]

_PATTERN_RESOURCE = ("data", "brief_pattern.json")


@functools.cache
def _load_document():
    """Read and parse the pattern JSON document once.

    Returns
    -------
    dict
        Parsed document with keys ``"provenance"`` and ``"pairs"``.
    """
    resource = importlib.resources.files("orbacc.model").joinpath(*_PATTERN_RESOURCE)
    return json.loads(resource.read_text(encoding="utf-8"))


@functools.cache
def load_pattern():
    """Return ORB's 256 BRIEF test point pairs.

    Returns
    -------
    numpy.ndarray
        Read-only int16 array of shape (256, 4); row ``k`` is
        ``[x1, y1, x2, y2]`` for pair ``k = 8*byte + bit``.  The same
        (cached) array is returned on every call.

    Raises
    ------
    ValueError
        If the stored data does not have shape (256, 4).
    """
    pairs = np.array(_load_document()["pairs"], dtype=np.int16)
    if pairs.shape != (256, 4):
        raise ValueError(f"BRIEF pattern has shape {pairs.shape}, expected (256, 4)")
    pairs.setflags(write=False)
    return pairs


def load_provenance():
    """Return how and with which OpenCV version the pattern was measured.

    Returns
    -------
    dict of str to str
        A fresh copy with keys ``"method"``, ``"opencv_version"``,
        ``"script"`` and ``"measured"`` (ISO date).
    """
    return dict(_load_document()["provenance"])
