"""Spreading a feature budget over pyramid levels and over the image, as ORB-SLAM2 does.

The accelerator emits every keypoint that survives its cell filter; a SLAM front end wants a
fixed number of them, spread evenly. This module is that host-side step, written from the
published description of ORB-SLAM2's extractor (and of the ARM-side octree filtering in "A
High-Performance ORB Feature Extraction Accelerator for SLAM", and the RISC-V top-K of
"HcveAcc"); no code was copied.

Per-level budgets (:func:`level_budgets`)
    With ``n`` features, ``L`` levels and scale factor ``s``, put ``f = 1/s``; level ``l``
    wants ``n (1 - f) / (1 - f^L) f^l`` features (a geometric series summing to ``n``).
    Arithmetic is in single precision, as ORB-SLAM2 (and ``cv2.ORB``) compute it: ``f`` is
    ``1/s`` rounded to float32, the first term ``n (1 - f) / (1 - float32(f^L))`` in float32
    with ``f^L`` taken in double; levels ``0 .. L-2`` get that term rounded half to even (the
    C library's ``lrint`` of ``cvRound``), the term being multiplied by ``f`` in float32 after
    each level; the last level gets the remainder ``max(n - sum, 0)``. One level gets ``n``.
    The budgets sum to ``n`` unless the rounded terms alone exceed it (``n = 7`` over 8 levels
    at 1.2 gives 2, 1, 1, 1, 1, 1, 1, 0), which ``cv2.ORB`` does as well.

Quadtree distribution (:func:`quadtree`; ORB-SLAM2 calls it an octree)
    Keypoints of one level with their responses, a budget ``N`` and a rectangle of integer
    corners ``[x0, x1) x [y0, y1)`` (level coordinates):

    1. *Roots.* ``k = max(1, round_half_away(w / h))`` columns of the rectangle
       (``w = x1 - x0``, ``h = y1 - y0``), column ``i`` spanning ``[x0 + int(i*hx),
       x0 + int((i+1)*hx))`` with ``hx = w / k``; a point goes to column
       ``min(int((x - x0) / hx), k - 1)``. Empty roots are dropped.
    2. *Split rule.* A node of corners ``[a, b) x [c, d)`` splits at ``mx = a + ceil((b-a)/2)``
       and ``my = c + ceil((d-c)/2)`` into four children (upper left, upper right, lower left,
       lower right); a point goes left when ``x < mx`` and up when ``y < my``. Empty children
       are dropped. A node holding one point, or only points at one position, is never split
       (ORB-SLAM2 would split the latter without changing anything until the node count stops
       changing, which ends in the same nodes).
    3. *Rounds.* While there are fewer than ``N`` nodes and some node can be split: if
       splitting every splittable node cannot overshoot (``nodes + 3 * splittable <= N``,
       each split adding at most three nodes), split them all; otherwise split them one at a
       time, the nodes with most points first, and stop as soon as there are ``N`` nodes or
       more. So the result holds between ``N`` and ``N + 2`` nodes whenever the points allow
       ``N`` (and at least the non-empty roots). ORB-SLAM2 splits all roots once before its
       first check; that differs from this rule only for budgets below four nodes per root.
       Among nodes with as many points, the one whose upper-left corner comes first in raster
       order (y, then x) splits first; ORB-SLAM2 leaves that order to memory addresses.
    4. *Keep.* Each node keeps its point of highest response; of equal responses the first in
       the input order.

Top-K (:func:`top_k`)
    The ``k`` highest responses; of equal responses the first in the input order.

:func:`select` applies a distribution per level with the per-level budgets. Everything returns
indices into the input, in increasing order, so the records keep their raster order.
"""

import math

import numpy as np

__all__ = ["DISTRIBUTIONS", "level_budgets", "quadtree", "top_k", "select"]

#: Names accepted by :func:`select` (and ``ORB(distribution=...)``).
DISTRIBUTIONS = ("octree", "topk", "all")


def _positive_int(name, value, lo=0):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise ValueError(f"{name} must be an integer >= {lo}, not {value!r}")
    return int(value)


def level_budgets(nfeatures, levels=1, scale_factor=1.2):
    """Features wanted on each pyramid level (see the module documentation).

    Parameters
    ----------
    nfeatures : int
        Total, >= 0.
    levels : int
        >= 1.
    scale_factor : float
        > 1.

    Returns
    -------
    list of int
        ``levels`` budgets, summing to ``nfeatures`` unless the rounded terms of the first
        levels already exceed it.
    """
    n = _positive_int("nfeatures", nfeatures)
    levels = _positive_int("levels", levels, 1)
    if not isinstance(scale_factor, (int, float, np.floating)) or isinstance(scale_factor, bool) \
            or not math.isfinite(scale_factor) or scale_factor <= 1:
        raise ValueError(f"scale_factor must be a number > 1, not {scale_factor!r}")
    f32 = np.float32
    factor = f32(1.0) / f32(scale_factor)
    with np.errstate(over="ignore"):
        term = (f32(n) * (f32(1.0) - factor)
                / (f32(1.0) - f32(math.pow(float(factor), float(levels)))))
    out, total = [], 0
    for _ in range(levels - 1):
        k = int(np.rint(term))          # half to even, like lrint in the default rounding mode
        out.append(k)
        total += k
        term = f32(term * factor)
    out.append(max(n - total, 0))
    return out


def top_k(response, k):
    """Indices of the ``k`` highest responses, in increasing order (ties: input order first).

    Parameters
    ----------
    response : array-like, shape (N,)
    k : int
        >= 0; all points are kept when ``k >= N``.

    Returns
    -------
    numpy.ndarray of int64
    """
    k = _positive_int("k", k)
    r = np.asarray(response)
    if r.ndim != 1:
        raise ValueError(f"response must be 1-D, not shape {r.shape}")
    if k >= len(r):
        return np.arange(len(r), dtype=np.int64)
    order = np.argsort(-r.astype(np.float64), kind="stable")
    return np.sort(order[:k]).astype(np.int64)


def _round_half_away(v):
    return int(math.floor(v + 0.5)) if v >= 0 else -int(math.floor(-v + 0.5))


class _Node:
    __slots__ = ("x0", "x1", "y0", "y1", "idx")

    def __init__(self, x0, x1, y0, y1, idx):
        self.x0, self.x1, self.y0, self.y1, self.idx = x0, x1, y0, y1, idx


def quadtree(x, y, response, n, region):
    """ORB-SLAM2's quadtree distribution of one level (see the module documentation).

    Parameters
    ----------
    x, y : array-like, shape (P,)
        Positions (level coordinates) inside ``region``.
    response : array-like, shape (P,)
    n : int
        Budget, >= 0 (0 keeps nothing).
    region : (int, int, int, int)
        ``(x0, x1, y0, y1)``: the rectangle ``[x0, x1) x [y0, y1)``, non-empty.

    Returns
    -------
    numpy.ndarray of int64
        Indices of the kept points, increasing.
    """
    n = _positive_int("n", n)
    x = np.asarray(x, np.float64)
    y = np.asarray(y, np.float64)
    r = np.asarray(response, np.float64)
    if not (x.ndim == y.ndim == r.ndim == 1 and len(x) == len(y) == len(r)):
        raise ValueError(f"x, y and response must be 1-D of one length, not shapes "
                         f"{x.shape}, {y.shape}, {r.shape}")
    try:
        x0, x1, y0, y1 = (int(v) for v in region)
    except (TypeError, ValueError):
        raise ValueError(f"region must be (x0, x1, y0, y1) integers, not {region!r}") from None
    if x1 <= x0 or y1 <= y0:
        raise ValueError(f"region must be non-empty, not {region!r}")
    if len(x) and (x.min() < x0 or x.max() >= x1 or y.min() < y0 or y.max() >= y1):
        raise ValueError(f"points must lie inside the region [{x0}, {x1}) x [{y0}, {y1})")
    if n == 0 or len(x) == 0:
        return np.zeros(0, np.int64)

    k = max(1, _round_half_away((x1 - x0) / (y1 - y0)))
    hx = (x1 - x0) / k
    column = np.minimum(((x - x0) / hx).astype(np.int64), k - 1)
    nodes = []
    for i in range(k):
        idx = np.flatnonzero(column == i)
        if len(idx):
            nodes.append(_Node(x0 + int(i * hx), x0 + int((i + 1) * hx), y0, y1, idx))

    def splittable(node):
        pts = node.idx
        return len(pts) > 1 and (np.ptp(x[pts]) > 0 or np.ptp(y[pts]) > 0)

    def split(node):
        mx = node.x0 + math.ceil((node.x1 - node.x0) / 2)
        my = node.y0 + math.ceil((node.y1 - node.y0) / 2)
        left = x[node.idx] < mx
        up = y[node.idx] < my
        out = []
        for sel, (a, b, c, d) in ((left & up, (node.x0, mx, node.y0, my)),
                                  (~left & up, (mx, node.x1, node.y0, my)),
                                  (left & ~up, (node.x0, mx, my, node.y1)),
                                  (~left & ~up, (mx, node.x1, my, node.y1))):
            if sel.any():
                out.append(_Node(a, b, c, d, node.idx[sel]))
        return out

    while len(nodes) < n:
        grow = [nd for nd in nodes if splittable(nd)]
        if not grow:
            break
        if len(nodes) + 3 * len(grow) <= n:
            nodes = [c for nd in nodes for c in (split(nd) if splittable(nd) else [nd])]
            continue
        # The next full round could overshoot: most crowded nodes first, one at a time.
        grow.sort(key=lambda nd: (-len(nd.idx), nd.y0, nd.x0))
        chosen = set()
        count = len(nodes)
        for nd in grow:
            if count >= n:
                break
            chosen.add(id(nd))
            count += len(split(nd)) - 1
        nodes = [c for nd in nodes for c in (split(nd) if id(nd) in chosen else [nd])]

    keep = []
    for nd in nodes:
        best = int(np.argmax(r[nd.idx]))        # the first of equal maxima
        keep.append(nd.idx[best])
    return np.sort(np.asarray(keep, np.int64))


def select(x, y, level, response, budgets, method="octree", regions=None):
    """Choose keypoints level by level with ``method``.

    Parameters
    ----------
    x, y, level, response : array-like, shape (P,)
        Positions in level coordinates and the level of each keypoint.
    budgets : sequence of int
        Budget of each level (:func:`level_budgets`); a point of a level beyond the list is
        dropped.
    method : str
        ``"octree"`` (:func:`quadtree`), ``"topk"`` (:func:`top_k`) or ``"all"`` (no choice).
    regions : sequence of (x0, x1, y0, y1), optional
        The quadtree's rectangle of each level; needed for ``"octree"``.

    Returns
    -------
    numpy.ndarray of int64
        Indices of the kept points, increasing.
    """
    if method not in DISTRIBUTIONS:
        raise ValueError(f"distribution must be one of {', '.join(DISTRIBUTIONS)}, not {method!r}")
    level = np.asarray(level, np.int64)
    if method == "all":
        return np.arange(len(level), dtype=np.int64)
    x, y, response = np.asarray(x), np.asarray(y), np.asarray(response)
    if method == "octree" and (regions is None or len(regions) < len(budgets)):
        raise ValueError("distribution 'octree' needs a region for every level")
    keep = []
    for lv, budget in enumerate(budgets):
        idx = np.flatnonzero(level == lv)
        if method == "topk":
            chosen = top_k(response[idx], budget)
        else:
            chosen = quadtree(x[idx], y[idx], response[idx], budget, regions[lv])
        keep.append(idx[chosen])
    return np.sort(np.concatenate(keep)) if keep else np.zeros(0, np.int64)
