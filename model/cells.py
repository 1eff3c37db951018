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

**Band buffer.** Holds the first ``config.band_depth`` candidates of each band in raster order
(strong and weak alike, since a weak one may still survive); later candidates of that band are
dropped and counted in the footer's ``overflow``. A kept candidate survives when it is strong or
its cell has no strong candidate. Survivors are exactly the kept candidates that pass the rule.

With ``cell_size = 0`` there are no cells: every candidate is strong (NMS ran at
``threshold_high``) and every candidate survives; nothing overflows in the model (the hardware
back-pressures its input instead of dropping, see the manifest).
"""

import numpy as np

__all__ = ["in_border", "select"]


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
        Candidates dropped for lack of room in the band buffer.
    """
    n = len(y)
    cs = config.cell_size
    if not cs or n == 0:
        return np.ones(n, bool), 0
    band = np.asarray(y) // cs
    # Rank of each candidate within its band (raster order is band-major).
    first = np.searchsorted(band, band, side="left")
    kept = (np.arange(n) - first) < config.band_depth
    cells_x = -(-config.width // cs)
    cell = band * cells_x + np.asarray(x) // cs
    has_strong = np.zeros(band.max() * cells_x + cells_x, bool)
    has_strong[cell[strong]] = True
    survive = kept & (strong | ~has_strong[cell])
    return survive, int(n - kept.sum())
