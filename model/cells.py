"""Border rule and dual-threshold cell filter with its band buffer (the model of ``hw/cells.py``).

**Candidates.** NMS survivors with ``border <= x < width - border`` and
``border <= y < height - border``. Only candidates count anywhere below and in the footer.

**Cells** are squares of ``cell_size`` pixels anchored at the image origin: pixel (x, y) is in
cell ``(x // cell_size, y // cell_size)``; the last column and row of cells may be narrower.
A **band** is one row of cells (``cell_size`` image rows).

**Rule.** A cell keeps its strong candidates if it has any, otherwise its weak ones. Whether a
cell has a strong candidate is decided over all its candidates, including those the band
buffer had no room for, so the decision is the same as without overflow. It is known only when
the band is complete, so survivors leave in raster order band by band.

**Band buffer.** A candidate is *admitted* when it is strong, or when no strong candidate of
its cell comes before it in raster order (a weak one after a strong one of its cell can never
survive, so it takes no room). The buffer holds the first ``config.band_depth`` admitted
candidates of each band in raster order; later admitted candidates of that band are dropped
and counted in the footer's ``overflow``. A kept candidate survives when it is strong or its
cell has no strong candidate. Survivors are exactly the kept candidates that pass the rule, so
without overflow the result is the plain rule.

With ``cell_size = 0`` there are no cells: every candidate is strong (NMS ran at
``threshold_high``), a band is one row (``config.band_rows``) and the default ``band_depth``
holds a full row, so every candidate survives.
"""

import numpy as np

__all__ = ["in_border", "select", "band_buffer"]


def in_border(y, x, config):
    """Mask of positions inside the border."""
    b = config.border
    return (x >= b) & (x < config.width - b) & (y >= b) & (y < config.height - b)


def select(y, x, strong, config):
    """Apply the cell rule and the band buffer to candidates in raster order.

    Parameters
    ----------
    y, x : arrays of int, shape (N,)
        Candidates, raster order.
    strong : array of bool, shape (N,)
    config : OrbConfig

    Returns
    -------
    survive : numpy.ndarray of bool, shape (N,)
    overflow : int
        Admitted candidates dropped for lack of room in the band buffer.
    """
    _, survive, overflow = band_buffer(y, x, strong, config)
    return survive, overflow


def band_buffer(y, x, strong, config):
    """Like :func:`select`, also returning ``kept``: the candidates the band buffer stores
    (every kept candidate is described and read back; the survivors among them are sent)."""
    n = len(y)
    if n == 0:
        return np.ones(0, bool), np.ones(0, bool), 0
    band = np.asarray(y) // config.band_rows
    cs = config.cell_size or config.width           # without cells: one cell per band
    cells_x = -(-config.width // cs)
    cell = band * cells_x + np.asarray(x) // cs
    index = np.arange(n)
    first_strong = np.full(band.max() * cells_x + cells_x, n)
    np.minimum.at(first_strong, cell[strong], index[strong])
    admitted = strong | (index < first_strong[cell])
    # Rank of each admitted candidate among the admitted ones of its band (bands are contiguous).
    rank = np.cumsum(admitted) - 1
    band_start = np.searchsorted(band, band, side="left")
    before = np.concatenate([[0], np.cumsum(admitted)])[band_start]
    kept = admitted & (rank - before < config.band_depth)
    survive = kept & (strong | (first_strong[cell] == n))
    return kept, survive, int(admitted.sum() - kept.sum())
