"""The bit-exact golden model: the stages chained as the accelerator chains them.

``extract(image, config)`` runs, on one 8-bit frame of the configured size and on every
pyramid level of it (``config.levels``, level 0 being the frame):

0. ``resize.pyramid``: level l is level l - 1 resized to ``config.level_sizes[l]`` (the
   two-tap ``INTER_LINEAR_EXACT`` rule of ``model/resize.py``);
1. ``gaussian.blur`` (integer kernel) -> the blurred level;
2. ``fast.detect`` on the raw level (or the blurred one with ``blur_before_fast``) at
   ``effective_low``, with the configured score and the strong flag;
3. ``nms.suppress``; 4. ``cells.in_border``, ``cells.band_buffer`` and ``engine.started``;
5. ``moments.moments`` on the raw level and ``cordic.to_bin``;
6. ``brief.describe`` on the blurred level with the rotation table row of each keypoint's bin.

**Levels.** Each level runs with ``config.level_config(l)``: the level's own width and height,
so its own border rule (``border <= x < w_l - border``, the same for y), its own cells and bands
anchored at its origin, and its own band buffer (``band_depth`` derived from its width unless
``band_capacity`` is set); the thresholds, the blur, the bins and every other field are the
same at every level. Records carry their level and their coordinates in that level's image.

**Order.** With one level, records come out in raster order, as before. With more, the
records of a band (one row of cells, or one image row without cells) leave together once the
band is complete, and bands of different levels interleave by the moment of the input frame
at which they complete:

* the band of level l whose last row is ``y_last`` is complete when level-l row
  ``min(y_last, h_l - 1 - border) + DESCRIBE_ROWS`` has been computed (the description of a
  keypoint reads ``DESCRIBE_ROWS`` = 21 rows below it: the pattern's reach, 18, and the blur's
  radius, 3; a keypoint lies at most ``h_l - 1 - border`` down, so that row is in the level);
* level-l row r is computed once level-(l-1) row ``i1`` of the vertical resize taps of row r
  has arrived (the second tap, ``min(i0 + 1, h_(l-1) - 1)``, whether or not its weight is 0),
  and so on down to level 0: this gives the band's *release row*, a row of the input frame
  (:func:`release_rows`);
* records are sorted by (release row, level, y, x): bands by release row, a band of a lower
  level first on equal rows, raster order within a band. Within one level this is raster
  order.

**Footer.** ``keypoints``, ``strong``, ``weak``, ``candidates``, ``overflow``, ``dropped``
count over all levels and ``errors`` is 0, the keys and meaning of the one-level footer
(which is unchanged). With more than one level, ``level<l>_<count>`` (``level0_keypoints``,
``level0_strong``, ..., ``level7_dropped``: :func:`level_key`) gives each of those six counts for
level l alone, so the footer stays a flat mapping of names to integers.
"""

import dataclasses

import numpy as np

from . import brief, cells, cordic, engine, fast, gaussian, moments, nms, resize

__all__ = ["Features", "extract", "check_image", "candidates", "over_levels", "release_rows",
           "band_schedule", "DESCRIBE_ROWS", "LEVEL_COUNTS", "level_key"]

#: Rows below a keypoint that its description reads: the pattern's reach and the blur radius.
DESCRIBE_ROWS = brief.REACH + gaussian.RADIUS

_RING_RADIUS = max(max(abs(dx), abs(dy)) for dx, dy in fast.RING)

#: The footer counts also kept per level (:func:`level_key`) when there is more than one level.
LEVEL_COUNTS = ("keypoints", "strong", "weak", "candidates", "overflow", "dropped")


@dataclasses.dataclass
class Features:
    """Keypoints and descriptors of one frame, in the model's order (raster order on one level).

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
        ``keypoints``, ``strong``, ``weak``, ``candidates``, ``overflow``, ``errors``,
        ``dropped`` (``orbacc.model.engine``); with more than one level also the per-level counts (:func:`level_key`).
    angle : numpy.ndarray of float64 or None
        Degrees in [0, 360): the continuous angle (reference, OpenCV) or the bin's angle.
    simulation : dict or None
        For a frame run on the generated RTL: the simulator, cycles and timings
        (``orbacc.sim.simulate.backends.run_core``); None for the model and OpenCV.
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
    simulation: dict | None = None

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
    # Only corners within one pixel of the border area matter (a candidate's NMS neighbours),
    # so FAST and NMS run on the crop that tests exactly those: the same candidates, faster.
    m = config.border - 1 - _RING_RADIUS
    src = blurred if config.blur_before_fast else image
    crop = src[m:config.height - m, m:config.width - m]
    corners = fast.detect(crop, config)
    keep = nms.suppress(corners, crop.shape)
    y, x = corners.y[keep] + np.int32(m), corners.x[keep] + np.int32(m)
    score, strong = corners.score[keep], corners.strong[keep]
    inside = cells.in_border(y, x, config)
    y, x, score, strong = y[inside], x[inside], score[inside], strong[inside]
    kept, survive, overflow = cells.band_buffer(y, x, strong, config)
    described = np.zeros(len(y), bool)
    described[survive] = engine.started(y[survive], x[survive], config)
    dropped = int(survive.sum() - described.sum())
    survive = described
    footer = {"keypoints": int(survive.sum()), "strong": int(strong[survive].sum()),
              "weak": int((~strong[survive]).sum()), "candidates": int(len(y)),
              "overflow": overflow, "errors": 0, "dropped": dropped}
    return y[survive], x[survive], score[survive], strong[survive], footer


def extract(image, config):
    """Extract ORB features bit-exactly as the accelerator does, on every level.

    Parameters
    ----------
    image : numpy.ndarray of uint8, shape (height, width)
    config : OrbConfig
        Must be bit-exact (integer blur, binned angles).

    Returns
    -------
    Features
        In the order of the module docstring, ``level`` and level coordinates per record.
    """
    config.require_exact()
    return over_levels(check_image(image, config), config, _extract_level)


def _extract_level(img, config):
    """:func:`extract` on one level image, ``config`` being that level's configuration."""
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


def release_rows(config, level, y):
    """The release row (module docstring) of the bands of records at rows ``y`` of ``level``.

    Parameters
    ----------
    config : OrbConfig
    level : int
    y : array of int
        Rows in the level's image.

    Returns
    -------
    numpy.ndarray of int64
        Rows of the input frame (level 0).
    """
    lc = config.level_config(level)
    rows = lc.band_rows
    last = np.minimum((np.asarray(y, np.int64) // rows + 1) * rows, lc.height) - 1
    need = np.minimum(last, lc.height - 1 - lc.border) + DESCRIBE_ROWS
    sizes = config.level_sizes
    for lv in range(level, 0, -1):
        _, i1, _, _ = resize.taps(sizes[lv - 1][1], sizes[lv][1])
        need = i1[need]
    return need


def band_schedule(config):
    """The order of the bands of every level in the records (the module docstring): the
    level of each band, one entry per band of every level, sorted by (release row, level,
    band). The pyramid's merge walks it (``hw/merge.py``).

    Parameters
    ----------
    config : OrbConfig

    Returns
    -------
    list of int
        The level of each band, in output order (the bands of one level in their order).
    """
    entries = []
    for lv in range(config.levels):
        lc = config.level_config(lv)
        release = release_rows(config, lv, list(range(0, lc.height, lc.band_rows)))
        entries += [(int(r), lv, b) for b, r in enumerate(release)]
    return [lv for _, lv, _ in sorted(entries)]


def level_key(level, count):
    """The footer key of ``count`` (one of :data:`LEVEL_COUNTS`) for ``level``: ``level1_weak``."""
    return f"level{level}_{count}"


def over_levels(image, config, run):
    """Run ``run(level_image, level_config) -> Features`` on every level and merge the records.

    ``image`` is the checked level-0 frame. With one level this is ``run(image, config)``;
    otherwise the level images come from :func:`resize.pyramid`, each record gets its level, and
    records and footers are merged as the module docstring says.
    """
    if config.levels == 1:
        return run(image, config)
    parts = []
    for lv, img in enumerate(resize.pyramid(image, config)):
        f = run(img, config.level_config(lv))
        f.level = np.full(len(f), lv, np.int32)
        parts.append(f)
    level = np.concatenate([f.level for f in parts])
    y = np.concatenate([f.y for f in parts])
    x = np.concatenate([f.x for f in parts])
    release = np.concatenate([release_rows(config, lv, f.y) for lv, f in enumerate(parts)])
    order = np.lexsort((x, y, level, release))
    footer = {k: sum(int(f.footer[k]) for f in parts) for k in LEVEL_COUNTS}
    footer["errors"] = 0
    for lv, f in enumerate(parts):
        footer.update((level_key(lv, k), int(f.footer[k])) for k in LEVEL_COUNTS)
    angle = (None if any(f.angle is None for f in parts)
             else np.concatenate([np.asarray(f.angle) for f in parts])[order])
    return Features(x=x[order], y=y[order],
                    score=np.concatenate([f.score for f in parts])[order],
                    angle_bin=np.concatenate([f.angle_bin for f in parts])[order],
                    strong=np.concatenate([f.strong for f in parts])[order],
                    level=level[order],
                    descriptors=np.concatenate([f.descriptors for f in parts])[order],
                    footer=footer, angle=angle)
