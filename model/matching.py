"""Descriptor matching through OpenCV's matchers: brute force and FLANN's LSH index.

Nothing here compares descriptors by hand; every distance comes from ``cv2.BFMatcher``
(``NORM_HAMMING`` for ORB's binary descriptors, ``NORM_L2`` for SIFT's) or from
``cv2.FlannBasedMatcher`` with a locality-sensitive hashing index, the hashing on descriptor
bits that "Oriented FAST and Rotated BRIEF (ORB) Feature Detection Speeds Up Visual SLAM"
describes for ORB (each descriptor hashed into several buckets by subsets of its bits, and a
query compared only with the descriptors of its buckets).

Rules, the same for every function:

* ``query`` and ``train`` are N x D descriptor matrices (``uint8`` for Hamming, ``float32``
  for L2); an empty one gives no match.
* A match is a ``cv2.DMatch`` with ``queryIdx`` into ``query`` and ``trainIdx`` into
  ``train``; results are in increasing ``queryIdx``.
* The ratio test (Lowe's) keeps a query's nearest neighbour when its distance is strictly
  less than ``ratio`` times the second nearest's. A query with no second neighbour (one train
  descriptor, or an LSH search whose buckets held one candidate) is kept only when ``ratio``
  is None.
"""

import cv2
import numpy as np

__all__ = ["FLANN_INDEX_LSH", "bf_matcher", "lsh_matcher", "match_cross_check",
           "match_ratio", "match_lsh", "knn"]

#: FLANN's algorithm number of the LSH index.
FLANN_INDEX_LSH = 6


def _check(name, d, norm):
    d = np.asarray(d)
    if d.ndim != 2:
        raise ValueError(f"{name} descriptors must be a 2-D matrix, not shape {d.shape}")
    want = np.uint8 if norm in (cv2.NORM_HAMMING, cv2.NORM_HAMMING2) else np.float32
    if d.dtype != want:
        raise ValueError(f"{name} descriptors must be {np.dtype(want).name} for this norm, "
                         f"not {d.dtype}")
    return np.ascontiguousarray(d)


def bf_matcher(norm=cv2.NORM_HAMMING, cross_check=False):
    """``cv2.BFMatcher(norm, crossCheck=cross_check)``."""
    return cv2.BFMatcher(norm, crossCheck=cross_check)


def lsh_matcher(table_number=6, key_size=12, multi_probe_level=1, checks=50):
    """``cv2.FlannBasedMatcher`` with an LSH index (OpenCV's documented parameters).

    Parameters
    ----------
    table_number : int
        Hash tables (each descriptor goes into one bucket per table).
    key_size : int
        Bits of the hash key, sampled from the descriptor.
    multi_probe_level : int
        Neighbouring buckets probed as well (0 = only the query's own).
    checks : int
        Candidates examined per query.
    """
    index = {"algorithm": FLANN_INDEX_LSH, "table_number": int(table_number),
             "key_size": int(key_size), "multi_probe_level": int(multi_probe_level)}
    return cv2.FlannBasedMatcher(index, {"checks": int(checks)})


def _sorted(matches):
    return sorted(matches, key=lambda m: (m.queryIdx, m.trainIdx))


def match_cross_check(query, train, norm=cv2.NORM_HAMMING):
    """Mutual nearest neighbours: ``cv2.BFMatcher(norm, crossCheck=True).match``.

    Returns
    -------
    list of cv2.DMatch
    """
    q, t = _check("query", query, norm), _check("train", train, norm)
    if not len(q) or not len(t):
        return []
    return _sorted(bf_matcher(norm, True).match(q, t))


def _ratio(pairs, ratio):
    out = []
    for pair in pairs:
        if not pair:
            continue
        if len(pair) == 1:
            if ratio is None:
                out.append(pair[0])
            continue
        best, second = pair[0], pair[1]
        if ratio is None or best.distance < ratio * second.distance:
            out.append(best)
    return _sorted(out)


def match_ratio(query, train, ratio=0.8, norm=cv2.NORM_HAMMING):
    """Nearest neighbours that pass the ratio test, from ``cv2.BFMatcher.knnMatch(k=2)``.

    ``ratio=None`` keeps every query's nearest neighbour.
    """
    q, t = _check("query", query, norm), _check("train", train, norm)
    if not len(q) or not len(t):
        return []
    return _ratio(bf_matcher(norm).knnMatch(q, t, k=min(2, len(t))), ratio)


def match_lsh(query, train, ratio=0.8, **index):
    """Nearest neighbours through FLANN's LSH index (binary descriptors), with the ratio test.

    ``index`` goes to :func:`lsh_matcher`. The search is approximate: a query's true nearest
    neighbour may be missed when no bucket holds it.
    """
    q, t = _check("query", query, cv2.NORM_HAMMING), _check("train", train, cv2.NORM_HAMMING)
    if not len(q) or not len(t):
        return []
    return _ratio(lsh_matcher(**index).knnMatch(q, t, k=min(2, len(t))), ratio)


def knn(query, train, norm=cv2.NORM_HAMMING):
    """Nearest and second-nearest neighbour of every query (brute force).

    Returns
    -------
    (numpy.ndarray of int64, numpy.ndarray of float64, numpy.ndarray of float64)
        ``trainIdx`` of the nearest (-1 when ``train`` is empty), its distance and the second
        nearest's (``inf`` when there is none).
    """
    q, t = _check("query", query, norm), _check("train", train, norm)
    idx = np.full(len(q), -1, np.int64)
    first = np.full(len(q), np.inf)
    second = np.full(len(q), np.inf)
    if not len(q) or not len(t):
        return idx, first, second
    for pair in bf_matcher(norm).knnMatch(q, t, k=min(2, len(t))):
        if not pair:
            continue
        i = pair[0].queryIdx
        idx[i], first[i] = pair[0].trainIdx, pair[0].distance
        if len(pair) > 1:
            second[i] = pair[1].distance
    return idx, first, second
