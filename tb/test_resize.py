"""The pyramid's resizer (``model/resize.py``) against ``cv2.resize(..., INTER_LINEAR_EXACT)``.

* The weights, measured on OpenCV as a black box: a frame whose row v holds the value v in every
  third column gives, for each output pixel, the function v -> output of the one impulse it
  reads; it is ``(w * v + 128) >> 8`` for exactly one weight w in 0..256, which is the weight
  OpenCV gives that column. The measured weights equal :func:`resize.taps`, including the
  columns where the exact fraction is a tie (k + 1/2) and the double arithmetic decides.
* Whole frames (noise and photographs) at every level pair of several configurations, the
  half-up final rounding (2:1, where it matters for a quarter of the pixels), copies, the
  pyramid of the photographs.

The slow tests cover every size pair with a possible weight tie (256 | D) and random pairs.
"""

import functools

import cv2
import numpy as np
import pytest
import skimage.data

from orbacc.model import OrbConfig
from orbacc.model import resize


def cv_resize(img, size):
    return cv2.resize(img, size, interpolation=cv2.INTER_LINEAR_EXACT)


# -- the weights, measured --------------------------------------------------------------------

CURVES = ((np.arange(257)[:, None] * np.arange(256)[None, :] + 128) >> 8)    # [w, v]


def measured_weights(src, dst):
    """OpenCV's horizontal weights from ``src`` to ``dst`` columns, measured with impulses.

    Returns a list, per output column, of a dict {source column: weight} of its non-zero
    weights.
    """
    v = np.arange(256, dtype=np.uint8)[:, None]
    out = [dict() for _ in range(dst)]
    for phase in range(3):
        img = np.zeros((256, src), np.uint8)
        img[:, phase::3] = v
        got = cv_resize(img, (dst, 256)).astype(np.int64)         # [v, d]; rows unchanged
        for d in range(dst):
            match = np.flatnonzero((CURVES == got[:, d][None, :]).all(axis=1))
            assert len(match) == 1, f"output {d} is not (w * v + 128) >> 8 for one w"
            w = int(match[0])
            if w:
                # The impulse it reads: the one column of this phase within 1.5 of the
                # output's centre in source coordinates (its taps are within 1).
                centre = (d + 0.5) * src / dst
                cols = [c for c in range(phase, src, 3) if abs(c + 0.5 - centre) < 1.5]
                assert len(cols) == 1
                out[d][cols[0]] = w
    return out


def model_weights(src, dst):
    i0, i1, w0, w1 = resize.taps(src, dst)
    out = []
    for a, b, wa, wb in zip(i0.tolist(), i1.tolist(), w0.tolist(), w1.tolist()):
        m = {}
        for c, w in ((a, wa), (b, wb)):
            if w:
                m[c] = m.get(c, 0) + w
        out.append(m)
    return out


# (src, dst): the level pairs of 640 x 480 at 1.2, 2:1, a scale a little over 2, and pairs with
# weight ties (256 | dst) that the double arithmetic decides.
PROBES = [(640, 533), (533, 444), (480, 400), (400, 333), (130, 65), (65, 32), (1535, 768),
          (391, 256), (614, 512)]


@pytest.mark.parametrize("src,dst", PROBES)
def test_weights_equal_opencvs(src, dst):
    assert measured_weights(src, dst) == model_weights(src, dst)


def exact_ties(src, dst):
    """Output columns whose exact weight (f - floor f) * 256 is k + 1/2, in rationals."""
    from fractions import Fraction
    out = []
    for d in range(dst):
        f = Fraction((2 * d + 1) * src - dst, 2 * dst)
        if ((f - (f.numerator // f.denominator)) * 256).denominator == 2:
            out.append(d)
    return out


def test_ties_are_decided_by_the_double_arithmetic():
    # 1535 -> 768: exact ties in every third column; rounding them half to even, or computing
    # scale as S / D, would give other weights in some of them than OpenCV's (measured above).
    src, dst = 1535, 768
    ties = exact_ties(src, dst)
    assert len(ties) == 256
    _, _, _, w1 = resize.taps(src, dst)
    d = np.arange(dst, dtype=np.float64)
    f = (d + 0.5) * (src / dst) - 0.5
    naive = np.rint((f - np.floor(f)) * 256).astype(np.int64) % 256
    assert (naive != w1).sum() > 0, "the S / D rule should differ at some tie"
    assert (naive[ties] != w1[ties]).sum() == (naive != w1).sum(), "only at ties"
    from fractions import Fraction
    exact = [(Fraction((2 * k + 1) * src - dst, 2 * dst) % 1) * 256 for k in ties]
    half_even = np.array([round(e) % 256 for e in exact])
    assert (half_even != w1[ties]).any(), "exact half-to-even should differ too"


def test_taps_shape_and_ranges():
    for src, dst in PROBES + [(100, 100), (4096, 2048), (4096, 4095), (64, 33)]:
        i0, i1, w0, w1 = resize.taps(src, dst)
        assert i0.shape == (dst,) and (w0 + w1 == 256).all() and (0 <= w1).all() and (w1 < 256).all()
        assert (i1 == np.minimum(i0 + 1, src - 1)).all() and i0.min() >= 0 and i1.max() < src
        steps = np.diff(i0)
        assert steps.min() >= 1
        assert steps.max() <= (2 if src <= 2 * dst else 3)
    i0, _, _, w1 = resize.taps(77, 77)
    assert (i0 == np.arange(77)).all() and not w1.any()


@pytest.mark.parametrize("src,dst", [(0, 0), (10, 11), (10, 0), (10.0, 5), (True, 1)])
def test_taps_reject_bad_sizes(src, dst):
    with pytest.raises(ValueError, match="dst"):
        resize.taps(src, dst)


# -- whole frames -----------------------------------------------------------------------------

def level_pairs(config):
    sizes = config.level_sizes
    return list(zip(sizes[:-1], sizes[1:]))


CONFIGS = [OrbConfig(levels=8), OrbConfig(levels=4, scale_factor=1.5),
           OrbConfig(width=1280, height=720, levels=4, scale_factor=2.0),
           OrbConfig(width=331, height=257, levels=4, scale_factor=1.37, border=21),
           OrbConfig(width=1000, height=1000, levels=8, scale_factor=1.05),
           OrbConfig(width=342, height=540, levels=4, scale_factor=1.2)]


@pytest.mark.parametrize("config", CONFIGS, ids=lambda c: f"{c.width}x{c.height}-s{c.scale_factor}")
def test_noise_at_every_level_pair(config):
    rng = np.random.default_rng(config.width)
    for (sw, sh), (dw, dh) in level_pairs(config):
        img = rng.integers(0, 256, (sh, sw), dtype=np.uint8)
        np.testing.assert_array_equal(resize.resize(img, (dw, dh)), cv_resize(img, (dw, dh)))


def test_final_rounding_is_half_up():
    # 2:1 gives weights 128 / 128 on both axes: v = 2**14 * (a + b + c + d), a tie of the final
    # rounding whenever the sum is 2 mod 4; half up gives (sum + 2) >> 2.
    rng = np.random.default_rng(7)
    img = rng.integers(0, 256, (240, 320), dtype=np.uint8)
    got = resize.resize(img, (160, 120))
    s = img.reshape(120, 2, 160, 2).astype(np.int64).sum(axis=(1, 3))
    assert ((s % 4) == 2).mean() > 0.2
    np.testing.assert_array_equal(got, (s + 2) >> 2)
    np.testing.assert_array_equal(got, cv_resize(img, (160, 120)))


def test_equal_size_is_a_copy():
    img = np.random.default_rng(1).integers(0, 256, (70, 90), dtype=np.uint8)
    np.testing.assert_array_equal(resize.resize(img, (90, 70)), img)
    np.testing.assert_array_equal(cv_resize(img, (90, 70)), img)


@functools.cache
def grey(name):
    img = getattr(skimage.data, name)()
    return img if img.ndim == 2 else cv2.cvtColor(img[..., :3], cv2.COLOR_RGB2GRAY)


@pytest.mark.parametrize("name", ["camera", "astronaut", "coffee", "brick"])
def test_pyramid_of_photographs(name):
    img = grey(name)
    h, w = img.shape
    config = OrbConfig(width=w, height=h, levels=min(8, OrbConfig(width=w, height=h).max_levels))
    levels = resize.pyramid(img, config)
    assert len(levels) == config.levels > 1 and levels[0] is img
    expected = img
    for lv, (lw, lh) in enumerate(config.level_sizes):
        if lv:
            expected = cv_resize(expected, (lw, lh))
        assert levels[lv].shape == (lh, lw) and levels[lv].dtype == np.uint8
        np.testing.assert_array_equal(levels[lv], expected)


def test_resize_rejects_bad_images():
    with pytest.raises(ValueError, match="uint8"):
        resize.resize(np.zeros((10, 10), np.float32), (5, 5))
    with pytest.raises(ValueError, match="dst"):
        resize.resize(np.zeros((10, 10), np.uint8), (11, 5))


# -- slow: every pair with a weight tie, and random pairs --------------------------------------

def _rows_check(rng, src, dst, rows=16):
    """Horizontal and vertical resize of random data from ``src`` to ``dst``."""
    img = rng.integers(0, 256, (rows, src), dtype=np.uint8)
    ok = np.array_equal(resize.resize(img, (dst, rows)), cv_resize(img, (dst, rows)))
    t = np.ascontiguousarray(img.T)
    return ok and np.array_equal(resize.resize(t, (rows, dst)), cv_resize(t, (rows, dst)))


@pytest.mark.slow
def test_every_pair_with_ties():
    rng = np.random.default_rng(0)
    bad = [(src, dst) for dst in range(256, 4096, 256)
           for src in range(dst + 1, min(2 * dst + 2, 4096) + 1) if not _rows_check(rng, src, dst)]
    assert not bad, bad[:10]


@pytest.mark.slow
def test_random_pairs():
    rng = np.random.default_rng(1)
    bad = []
    for _ in range(20000):
        src = int(rng.integers(64, 4097))
        dst = int(rng.integers((src + 1) // 2 - 1, src + 1))
        if not _rows_check(rng, src, dst):
            bad.append((src, dst))
    assert not bad, bad[:10]


@pytest.mark.slow
@pytest.mark.parametrize("src,dst", [(4096, 3413), (4096, 2048), (3413, 2844), (2001, 1000),
                                     (1281, 1024), (999, 512)])
def test_weights_equal_opencvs_wide(src, dst):
    assert measured_weights(src, dst) == model_weights(src, dst)
