"""Oracle tests of the golden model against OpenCV and against plain statements of its rules.

* FAST + NMS (``cell_size=0``) against ``cv2.FastFeatureDetector`` (FAST-9) on real photographs,
  and FAST-9..12 against a brute-force numpy statement of the segment test.
* Reference angles against ``cv2.ORB``: equal, as the float32 ``KeyPoint.angle`` values.
* Reference descriptors against ``cv2.ORB`` bit for bit; the integer blur against
  ``cv2.GaussianBlur``; the whole float reference (``gaussian="float"``, ``angle_bins=None``)
  against ``cv2.ORB`` end to end (keypoints, angles, every descriptor bit), also on more
  photographs and on crops, mirror images and rotations of them.
* Bit-exact model: CORDIC bins against the rounded exact angle (up to the documented
  tolerance at bin edges) and LUT descriptors against ``cv2.ORB.compute`` at the bins' angles.
* The dual-threshold cell rule and band buffer against a plain loop written from the
  ``cells.py`` docstring (hypothesis, and end to end against OpenCV's FAST).

Photographs: scikit-image's camera, astronaut, brick, coffee and rocket (colour ones converted
with ``cv2.cvtColor(RGB2GRAY)``), at FAST thresholds 7, 20 and 40; the end-to-end test of the
reference adds :data:`VARIANTS`.
"""

import functools
import math

import cv2
import numpy as np
import pytest
import skimage.data
from hypothesis import Phase, given, settings
from hypothesis import strategies as st

from orbacc.model import OrbConfig, extract
from orbacc.model import brief, cells, cordic, fast, gaussian, moments, nms, reference

IMAGES = ("camera", "astronaut", "brick", "coffee", "rocket")
THRESHOLDS = (7, 20, 40)
BORDER = 31                       # the configuration default and ORB's edgeThreshold
CASES = [(name, t) for name in IMAGES for t in THRESHOLDS]
CASE_IDS = [f"{name}-t{t}" for name, t in CASES]


# -- cached inputs and OpenCV outputs (each computed once per session) ------------------------

@functools.cache
def photo(name):
    """Grey uint8 photograph, read-only."""
    img = getattr(skimage.data, name)()
    if img.ndim == 3:
        img = cv2.cvtColor(img[..., :3], cv2.COLOR_RGB2GRAY)
    img = np.ascontiguousarray(img, np.uint8)
    img.setflags(write=False)
    return img


@pytest.fixture(scope="module")
def photos():
    """All photographs, loaded once."""
    return {name: photo(name) for name in IMAGES}


#: Enough descriptor engines that none can be dropped (strict 3 x 3 NMS puts at most 19
#: keypoints within the 37 columns of one patch): OpenCV knows no engines.
NO_DROPS = {"engines": 19}


def plain_config(img, t, **kw):
    """Configuration of the image's size with the cell filter off (plain FAST at ``t``)."""
    h, w = img.shape
    return OrbConfig(width=w, height=h, cell_size=0, threshold_high=t, threshold_low=t,
                     **{**NO_DROPS, **kw})


def make_orb(t):
    return cv2.ORB_create(nfeatures=5000, nlevels=1, scoreType=cv2.ORB_FAST_SCORE,
                          fastThreshold=t, edgeThreshold=BORDER, patchSize=31)


@functools.cache
def cv_fast(name, t):
    """OpenCV FAST-9 with NMS inside the border: dict (x, y) -> response."""
    img = photo(name)
    h, w = img.shape
    kps = cv2.FastFeatureDetector_create(t, True, cv2.FAST_FEATURE_DETECTOR_TYPE_9_16).detect(img)
    out = {}
    for kp in kps:
        x, y = kp.pt
        assert x == int(x) and y == int(y)
        x, y = int(x), int(y)
        if BORDER <= x < w - BORDER and BORDER <= y < h - BORDER:
            out[(x, y)] = int(kp.response)
    return out


@functools.cache
def cv_orb(name, t):
    """``cv2.ORB`` keypoints and descriptors: (x, y, angle, descriptors)."""
    img = photo(name)
    kps, des = make_orb(t).detectAndCompute(img, None)
    pts = np.array([kp.pt for kp in kps])
    assert len(kps) > 50 and np.array_equal(pts, np.rint(pts))
    assert all(kp.octave == 0 for kp in kps)
    x, y = pts[:, 0].astype(np.int64), pts[:, 1].astype(np.int64)
    angle = np.array([kp.angle for kp in kps], np.float64)   # float32 values, exactly
    return x, y, angle, des


def circular_diff(a, b):
    """|a - b| in degrees on the circle."""
    return np.abs((np.asarray(a) - np.asarray(b) + 180.0) % 360.0 - 180.0)


# -- a. FAST and NMS --------------------------------------------------------------------------

@pytest.mark.parametrize("name,t", CASES, ids=CASE_IDS)
def test_plain_fast_matches_opencv(photos, name, t):
    img = photos[name]
    f = extract(img, plain_config(img, t))
    got = {(int(x), int(y)): int(s) for x, y, s in zip(f.x, f.y, f.score)}
    expected = cv_fast(name, t)
    assert len(got) == len(f), "duplicate positions"
    assert len(expected) > 50
    assert got.keys() == expected.keys()
    assert got == expected, "scores differ from cv2 responses"
    assert f.strong.all()
    assert f.footer["overflow"] == 0
    assert f.footer["candidates"] == len(expected)


@pytest.mark.parametrize("name", IMAGES)
def test_fast_on_blurred_image_matches_opencv(photos, name):
    """``blur_before_fast``: FAST and NMS run on ``cv2.GaussianBlur`` output."""
    img = photos[name]
    h, w = img.shape
    t = 7
    f = extract(img, plain_config(img, t, blur_before_fast=True))
    blurred = cv2.GaussianBlur(img, (7, 7), 2, borderType=cv2.BORDER_REFLECT_101)
    kps = cv2.FastFeatureDetector_create(t, True, cv2.FAST_FEATURE_DETECTOR_TYPE_9_16).detect(blurred)
    expected = {(int(k.pt[0]), int(k.pt[1])): int(k.response) for k in kps
                if BORDER <= k.pt[0] < w - BORDER and BORDER <= k.pt[1] < h - BORDER}
    assert len(expected) > 10
    assert {(int(x), int(y)): int(s) for x, y, s in zip(f.x, f.y, f.score)} == expected


def _ring_by_angle():
    """The Bresenham circle of radius 3 (round(distance) == 3), sorted by angle."""
    pts = [(dx, dy) for dx in range(-3, 4) for dy in range(-3, 4)
           if round(math.hypot(dx, dy)) == 3]
    return sorted(pts, key=lambda p: math.atan2(p[1], p[0]))


RING = _ring_by_angle()


def test_ring_is_the_radius_3_circle_in_circular_order():
    assert len(RING) == 16 and len(fast.RING) == 16
    ours = RING
    k = ours.index(tuple(fast.RING[0]))
    forward = [ours[(k + i) % 16] for i in range(16)]
    backward = [ours[(k - i) % 16] for i in range(16)]
    assert [tuple(p) for p in fast.RING] in (forward, backward)


def brute_fast(img, arc):
    """Brute-force segment test over every tested pixel, looping over the 16 arc starts.

    Returns ``d`` (16, h-6, w-6) ring differences and ``score`` (h-6, w-6): for pixel
    (x, y) of the image, index [y-3, x-3].
    """
    h, w = img.shape
    c = img[3:h - 3, 3:w - 3].astype(np.int16)
    d = np.stack([img[3 + dy:h - 3 + dy, 3 + dx:w - 3 + dx].astype(np.int16) - c
                  for dx, dy in RING])
    best = np.full(c.shape, -1000, np.int16)
    for s in range(16):
        a = d[[(s + k) % 16 for k in range(arc)]]
        best = np.maximum(best, np.maximum(a.min(axis=0), (-a).min(axis=0)))
    return d, best - 1


def brute_corners(d, t, arc):
    """Pixels with ``arc`` contiguous ring pixels all > centre + t or all < centre - t."""
    hit = np.zeros(d.shape[1:], bool)
    for s in range(16):
        a = d[[(s + k) % 16 for k in range(arc)]]
        hit |= (a > t).all(axis=0) | (a < -t).all(axis=0)
    return hit


def brute_nms(score_map, corner_map):
    """3x3 NMS on a full-size map: strictly greater than all 8 neighbours (non-corners 0)."""
    plane = np.where(corner_map, score_map, 0).astype(np.int32)
    p = np.pad(plane, 1)
    h, w = plane.shape
    keep = corner_map.copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dx or dy:
                keep &= plane > p[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
    return keep


def _crops(n_per_image=2, size=64, seed=2024):
    rng = np.random.default_rng(seed)
    out = []
    for name in IMAGES:
        img = photo(name)
        h, w = img.shape
        for _ in range(n_per_image):
            y0, x0 = rng.integers(0, h - size), rng.integers(0, w - size)
            out.append(np.ascontiguousarray(img[y0:y0 + size, x0:x0 + size]))
    return out


@pytest.mark.parametrize("arc", [9, 10, 11, 12])
def test_fast_segment_test_brute_force(arc):
    total = 0
    for crop in _crops():
        d, score = brute_fast(crop, arc)
        sad = np.abs(d).sum(axis=0)
        for t, high in ((3, 12), (10, 25), (25, 40)):
            hit = brute_corners(d, t, arc)
            # "corner at t" <=> arc score >= t
            np.testing.assert_array_equal(hit, score >= t)
            ys, xs = np.nonzero(hit)
            ys, xs = ys + 3, xs + 3                      # raster order, image coordinates
            total += len(ys)
            cfg = OrbConfig(width=64, height=64, fast_arc=arc, threshold_high=high,
                            threshold_low=t, cell_size=32)
            got = fast.detect(crop, cfg)
            np.testing.assert_array_equal(got.y, ys)
            np.testing.assert_array_equal(got.x, xs)
            np.testing.assert_array_equal(got.score, score[ys - 3, xs - 3])
            np.testing.assert_array_equal(got.strong, score[ys - 3, xs - 3] >= high)
            got_sad = fast.detect(crop, cfg.replace(score="sad"))
            np.testing.assert_array_equal(got_sad.y, ys)
            np.testing.assert_array_equal(got_sad.x, xs)
            np.testing.assert_array_equal(got_sad.score, sad[ys - 3, xs - 3])
            # NMS on either score, against a plain 3x3 statement.
            for corners, smap in ((got, score), (got_sad, sad)):
                full_score = np.zeros(crop.shape, np.int32)
                full_score[3:-3, 3:-3] = smap
                full_hit = np.zeros(crop.shape, bool)
                full_hit[3:-3, 3:-3] = hit
                expected = brute_nms(full_score, full_hit)[ys, xs]
                np.testing.assert_array_equal(nms.suppress(corners, crop.shape), expected)
    assert total > 100, "the crops exercise too few corners"


# -- moments ----------------------------------------------------------------------------------

SPEC_HALF_WIDTHS = (15, 15, 15, 15, 14, 14, 14, 13, 13, 12, 11, 10, 9, 8, 6, 3)   # docs/spec.md


def brute_moments(img, y, x):
    """m10 = sum u*I, m01 = sum v*I over the disc, one offset at a time, in Python ints."""
    img = img.astype(np.int64)
    m10 = np.zeros(len(y), np.int64)
    m01 = np.zeros(len(y), np.int64)
    for v in range(-15, 16):
        r = SPEC_HALF_WIDTHS[abs(v)]
        for u in range(-r, r + 1):
            i = img[y + v, x + u]
            m10 += u * i
            m01 += v * i
    return m10, m01


def test_disc_and_moment_range():
    assert sum(2 * r + 1 for v in range(-15, 16) for r in [SPEC_HALF_WIDTHS[abs(v)]]) == 749
    assert moments.disc() == [(u, v) for v in range(-15, 16)
                              for u in range(-SPEC_HALF_WIDTHS[abs(v)], SPEC_HALF_WIDTHS[abs(v)] + 1)]
    # Largest |m10|: 255 on the right half of the disc, 0 elsewhere.
    largest = 255 * sum(r * (r + 1) // 2 for v in range(-15, 16) for r in [SPEC_HALF_WIDTHS[abs(v)]])
    assert largest == 624240 and largest < 2 ** (moments.MOMENT_BITS - 1)


@pytest.mark.parametrize("width", [64, 640, 2901, 2902, 4096])
def test_moments_brute_force(width):
    rng = np.random.default_rng(width)
    h = 64
    imgs = [rng.integers(0, 256, (h, width), dtype=np.uint8),
            np.full((h, width), 255, np.uint8)]
    half = np.zeros((h, width), np.uint8)
    half[:, width // 2 + 1:] = 255                       # right half bright: extreme m10
    imgs.append(half)
    ys = np.concatenate([rng.integers(15, h - 15, 40), [15, h - 16, 32, 32]])
    xs = np.concatenate([rng.integers(15, width - 15, 40), [15, width - 16, width - 16, width // 2]])
    for img in imgs:
        m10, m01 = moments.moments(img, ys, xs)
        e10, e01 = brute_moments(img, ys, xs)
        np.testing.assert_array_equal(m10, e10)
        np.testing.assert_array_equal(m01, e01)
    assert e10[-1] == 624240                           # the half-bright disc, exactly centred


# -- b. reference angles ----------------------------------------------------------------------

@pytest.mark.parametrize("name,t", CASES, ids=CASE_IDS)
def test_reference_angles_match_orb(photos, name, t):
    x, y, angle, _ = cv_orb(name, t)
    ours = reference.angles(photos[name], y, x)
    assert ((ours >= 0) & (ours < 360)).all()
    wrong = int((ours != angle).sum())
    assert wrong == 0, f"{wrong} of {len(ours)} angles differ from cv2.ORB's"
    # The exact angle is within 0.01 degree of ORB's, and not equal to it.
    exact = reference.exact_angles(photos[name], y, x)
    assert circular_diff(exact, angle).max() < 0.01
    assert (np.float32(exact) != angle).mean() > 0.5


# -- c. reference descriptors and blur --------------------------------------------------------

@pytest.mark.parametrize("name,t", CASES, ids=CASE_IDS)
def test_reference_descriptors_match_orb(photos, name, t):
    x, y, angle, des = cv_orb(name, t)
    ours = reference.describe(gaussian.blur_float(photos[name]), y, x, angle)
    assert ours.dtype == np.uint8 and ours.shape == des.shape
    wrong = int(np.unpackbits(ours ^ des).sum())
    assert wrong == 0, f"{wrong} descriptor bits differ from cv2.ORB"


@pytest.mark.parametrize("name", IMAGES)
def test_integer_blur_equals_cv2_gaussian_blur(photos, name):
    img = photos[name]
    expected = cv2.GaussianBlur(img, (7, 7), 2, borderType=cv2.BORDER_REFLECT_101)
    np.testing.assert_array_equal(gaussian.blur(img, "opencv"), expected)


def sample_descriptors(blurred, y, x, points):
    """Plain BRIEF sampling: bit i of byte j set when I(p1) < I(p2) for pair 8j+i."""
    pts = np.asarray(points, np.int64)
    yy, xx = np.asarray(y)[:, None], np.asarray(x)[:, None]
    i1 = blurred[yy + pts[:, :, 1], xx + pts[:, :, 0]].astype(np.int16)
    i2 = blurred[yy + pts[:, :, 3], xx + pts[:, :, 2]].astype(np.int16)
    bits = (i1 < i2).reshape(len(pts), 32, 8).astype(np.uint16)
    return (bits << np.arange(8, dtype=np.uint16)).sum(axis=2).astype(np.uint8)


@pytest.mark.parametrize("name,t", CASES, ids=CASE_IDS)
def test_reference_descriptors_on_integer_blur(photos, name, t):
    img = photos[name]
    x, y, angle, _ = cv_orb(name, t)
    cv_blur = cv2.GaussianBlur(img, (7, 7), 2, borderType=cv2.BORDER_REFLECT_101)
    expected = sample_descriptors(cv_blur, y, x, brief.steer(angle))
    got = reference.describe(gaussian.blur(img, "opencv"), y, x, angle)
    np.testing.assert_array_equal(got, expected)


def _rotated(img, degrees):
    """``img`` turned by ``degrees`` about its centre (bilinear), cropped to the inscribed
    rectangle of the same aspect, so that no padding enters the frame."""
    h, w = img.shape
    turn = cv2.getRotationMatrix2D(((w - 1) / 2, (h - 1) / 2), degrees, 1.0)
    out = cv2.warpAffine(img, turn, (w, h), flags=cv2.INTER_LINEAR)
    c, s = abs(math.cos(math.radians(degrees))), abs(math.sin(math.radians(degrees)))
    k = 1.0 / (c + s * max(w / h, h / w))
    ch, cw = int(h * k) - 2, int(w * k) - 2
    return out[(h - ch) // 2:(h - ch) // 2 + ch, (w - cw) // 2:(w - cw) // 2 + cw]


#: More photographs for the end-to-end test of the reference: name -> (image, FAST threshold).
#: Other scikit-image photographs, and crops (at odd offsets and sizes), mirror images, quarter
#: turns and free rotations of them, which put the moments in every quadrant: 36,544
#: keypoints (28,086 in the cases of :data:`CASES`). The exact atan2 angle (the reference
#: before it followed ``cv2.fastAtan2``) gives other descriptors than cv2.ORB on 1.1 to 3.2 %
#: of the keypoints of every case of either set (measured on OpenCV 5.1).
VARIANTS = {
    "chelsea-t7": (lambda: photo("chelsea"), 7),
    "coins-t20": (lambda: photo("coins"), 20),
    "moon-t7": (lambda: photo("moon"), 7),
    "page-t20": (lambda: photo("page"), 20),
    "text-t7": (lambda: photo("text"), 7),
    "logo-t7": (lambda: photo("logo"), 7),
    "immunohistochemistry-t20": (lambda: photo("immunohistochemistry"), 20),
    "grass-crop-t20": (lambda: photo("grass")[37:290, 101:400], 20),
    "gravel-crop-t40": (lambda: photo("gravel")[5:505, 11:300], 40),
    "hubble-crop-t7": (lambda: photo("hubble_deep_field")[201:601, 333:900], 7),
    "camera-quarter-turn-t7": (lambda: np.rot90(photo("camera")), 7),
    "astronaut-mirror-t7": (lambda: photo("astronaut")[:, ::-1], 7),
    "coffee-flip-crop-t20": (lambda: photo("coffee")[::-1, 50:451], 20),
    "rocket-half-turn-t20": (lambda: np.rot90(photo("rocket"), 2), 20),
    "brick-transposed-t7": (lambda: photo("brick").T, 7),
    "camera-rot30-t20": (lambda: _rotated(photo("camera"), 30), 20),
    "chelsea-rot-47-t7": (lambda: _rotated(photo("chelsea"), -47), 7),
    "coins-rot200-crop-t7": (lambda: _rotated(photo("coins"), 200)[10:, 3:], 7),
}


def _extract_case(case):
    """(image, threshold) of a case of :data:`CASES` or :data:`VARIANTS`."""
    if case in VARIANTS:
        make, t = VARIANTS[case]
        return np.ascontiguousarray(make()), t
    name, t = CASES[CASE_IDS.index(case)]
    return photo(name), t


@pytest.mark.parametrize("case", CASE_IDS + list(VARIANTS))
def test_reference_extract_matches_orb(case):
    """The whole float reference (FAST, NMS, border, angle, float blur) equals cv2.ORB: the same
    keypoints, the same angles (float32, as cv2 reports them) and every descriptor bit."""
    img, t = _extract_case(case)
    ref = reference.extract(img, plain_config(img, t, gaussian="float", angle_bins=None))
    # nfeatures above the keypoint count: ORB keeps every keypoint, as the reference does.
    orb = cv2.ORB_create(nfeatures=10 ** 6, nlevels=1, scoreType=cv2.ORB_FAST_SCORE,
                         fastThreshold=t, edgeThreshold=BORDER, patchSize=31)
    kps, des = orb.detectAndCompute(img, None)
    assert len(kps) > 40 and all(kp.octave == 0 for kp in kps)
    xy = np.array([kp.pt for kp in kps])
    assert np.array_equal(xy, np.rint(xy))
    index = {(int(a), int(b)): i for i, (a, b) in enumerate(zip(ref.x, ref.y))}
    assert len(index) == len(ref) == len(kps)
    assert all((int(a), int(b)) in index for a, b in xy), "ORB keypoint missing"
    idx = np.array([index[(int(a), int(b))] for a, b in xy])
    angle = np.array([kp.angle for kp in kps], np.float64)         # float32 values, exactly
    wrong_angles = int((ref.angle[idx] != angle).sum())
    assert wrong_angles == 0, f"{wrong_angles} of {len(kps)} angles differ from cv2.ORB's"
    wrong = int((ref.descriptors[idx] != des).any(axis=1).sum())
    assert wrong == 0, f"{wrong} of {len(kps)} descriptors differ from cv2.ORB's"
    np.testing.assert_array_equal(ref.descriptors[idx], des)
    assert (ref.angle_bin == -1).all()


# -- d. bit-exact model: CORDIC bins and the rotation LUT -------------------------------------

BIN_COUNTS = (8, 12, 32, 90, 360)


@functools.cache
def binned(bins):
    """Per (image, t): extract() output, the exact (atan2) angle, moments and tolerance."""
    out = []
    for name, t in CASES:
        img = photo(name)
        cfg = plain_config(img, t, angle_bins=bins)
        f = extract(img, cfg)
        m10, m01 = moments.moments(img, f.y, f.x)
        out.append((name, cfg, f, reference.exact_angles(img, f.y, f.x),
                    cordic.tolerance(cfg, m10, m01)))
    return out


@pytest.mark.parametrize("bins", BIN_COUNTS)
def test_cordic_bins_match_rounded_reference(bins):
    width = 360.0 / bins
    total = exempt_total = 0
    expected_exempt = 0.0
    for name, cfg, f, ang, tol in binned(bins):
        assert ((f.angle_bin >= 0) & (f.angle_bin < bins)).all()
        rounded = np.floor(ang * bins / 360.0 + 0.5).astype(np.int64) % bins
        # Distance to the nearest bin edge 360*(b+0.5)/B.
        to_edge = np.abs((ang / width) % 1.0 - 0.5) * width
        exempt = to_edge <= tol
        bad = ~exempt & (f.angle_bin != rounded)
        assert not bad.any(), (f"{name}: {bad.sum()} bins differ from the rounded angle away "
                               f"from an edge, e.g. angle {ang[bad][0]!r}")
        # The nearest edge is the one between bins floor(u) and floor(u)+1 (u = angle in
        # bins); near it the bin is one of those two.
        lower = np.floor(ang / width).astype(np.int64) % bins
        upper = (lower + 1) % bins
        assert ((f.angle_bin == lower) | (f.angle_bin == upper))[exempt].all()
        np.testing.assert_allclose(f.angle, 360.0 * f.angle_bin / bins)
        total += len(f)
        exempt_total += int(exempt.sum())
        expected_exempt += float((2 * tol / width).sum())
    assert total > 20000
    # Angles are spread evenly across a bin: about 2*tol/width of them lie that close to an edge.
    assert exempt_total <= 1.5 * expected_exempt + 10, (exempt_total, expected_exempt)


@pytest.mark.parametrize("bins", BIN_COUNTS)
def test_lut_descriptors_match_orb_compute(bins):
    """The rotation LUT row of a bin equals cv2.ORB steering to the bin's angle."""
    for name, cfg, f, _, _ in binned(bins):
        img = photo(name)
        angles = np.float32(360.0 * f.angle_bin.astype(np.float64) / bins)
        kps = [cv2.KeyPoint(float(x), float(y), 31.0, float(a), 1.0, 0, i)
               for i, (x, y, a) in enumerate(zip(f.x, f.y, angles))]
        kept, des = make_orb(cfg.threshold_high).compute(img, kps)
        idx = np.array([kp.class_id for kp in kept])
        assert len(idx) == len(f) and len(set(idx.tolist())) == len(idx)
        for kp, i in zip(kept, idx):
            assert (kp.pt[0], kp.pt[1]) == (f.x[i], f.y[i]) and kp.angle == angles[i]
        ours = brief.describe(gaussian.blur_float(img), f.y[idx], f.x[idx],
                              brief.lut(bins)[f.angle_bin[idx]])
        wrong = int(np.unpackbits(ours ^ des).sum())
        assert wrong == 0, f"{name}: {wrong} bits differ from cv2.ORB.compute"


@pytest.mark.parametrize("bins", BIN_COUNTS)
def test_extract_descriptors_use_lut_on_integer_blur(bins):
    for name, cfg, f, _, _ in binned(bins):
        img = photo(name)
        cv_blur = cv2.GaussianBlur(img, (7, 7), 2, borderType=cv2.BORDER_REFLECT_101)
        expected = sample_descriptors(cv_blur, f.y, f.x, brief.lut(bins)[f.angle_bin])
        np.testing.assert_array_equal(f.descriptors, expected)
        np.testing.assert_array_equal(
            f.descriptors,
            brief.describe(gaussian.blur(img, "opencv"), f.y, f.x, brief.lut(bins)[f.angle_bin]))


def test_lut_rows_are_steer_at_bin_angles():
    for bins in BIN_COUNTS:
        table = brief.lut(bins)
        assert table.shape == (bins, 256, 4)
        assert np.abs(table.astype(int)).max() <= brief.REACH
        np.testing.assert_array_equal(table, brief.steer(np.float32(360.0 * np.arange(bins) / bins)))


MOMENT = 624240        # largest |m10|, |m01| (moments.py)

# On a failing example hypothesis imports libcst (the "explain" phase and the pytest plugin's
# patch writer), whose DeprecationWarning would turn the failure into a pytest INTERNALERROR
# under PYTHONWARNINGS=error and hide the counterexample.
PHASES = (Phase.explicit, Phase.reuse, Phase.generate, Phase.target, Phase.shrink)
quiet_libcst = pytest.mark.filterwarnings(
    "ignore:mypy_extensions.TypedDict is deprecated:DeprecationWarning")


@quiet_libcst
@settings(max_examples=300, deadline=None, phases=PHASES)
@given(bins=st.integers(4, 360), iterations=st.one_of(st.none(), st.integers(4, 24)),
       m=st.lists(st.tuples(st.integers(-MOMENT, MOMENT), st.integers(-MOMENT, MOMENT)),
                  min_size=1, max_size=50),
       small=st.lists(st.tuples(st.integers(-40, 40), st.integers(-40, 40)), max_size=20))
def test_cordic_within_tolerance_on_any_moments(bins, iterations, m, small):
    cfg = OrbConfig(angle_bins=bins, cordic_iterations=iterations)
    m10, m01 = (np.array(v, np.int64) for v in zip(*(m + small)))
    got = cordic.to_bin(m10, m01, cfg)
    assert ((got >= 0) & (got < bins)).all()
    ang = np.degrees(np.arctan2(m01, m10)) % 360.0
    rounded = np.floor(ang * bins / 360.0 + 0.5).astype(np.int64) % bins
    width = 360.0 / bins
    to_edge = np.abs((ang / width) % 1.0 - 0.5) * width
    tol = cordic.tolerance(cfg, m10, m01)
    assert ((got == rounded) | (to_edge <= tol)).all()
    assert cordic.to_bin(np.zeros(1, np.int64), np.zeros(1, np.int64), cfg)[0] == 0


# -- e. dual-threshold cells and band buffer --------------------------------------------------

def plain_select(y, x, strong, cell_size, depth):
    """The rule of cells.py, stated loop by loop.

    A candidate is admitted when it is strong or no strong candidate of its cell comes before
    it in raster order. Per band (cell_size rows) the first ``depth`` admitted candidates are
    kept; later admitted ones overflow. A cell has a strong candidate if any of its candidates
    (kept or not) is strong. A kept candidate survives when it is strong or its cell has no
    strong candidate. With cell_size 0 a band is one row and the row is one cell.
    """
    if cell_size == 0:
        cell_of = [(yi, 0) for yi in y]
    else:
        cell_of = [(yi // cell_size, xi // cell_size) for yi, xi in zip(y, x)]
    strong_cells = {c for c, s in zip(cell_of, strong) if s}
    strong_seen = set()             # cells whose strong candidate has gone by
    in_band = {}                    # admitted candidates so far per band
    kept = []
    overflow = 0
    for c, s in zip(cell_of, strong):
        admitted = s or c not in strong_seen
        if s:
            strong_seen.add(c)
        if not admitted:
            kept.append(False)
            continue
        band = c[0]
        room = in_band.get(band, 0) < depth
        in_band[band] = in_band.get(band, 0) + 1
        kept.append(room)
        overflow += not room
    survive = [k and (s or c not in strong_cells) for k, s, c in zip(kept, strong, cell_of)]
    return survive, overflow


@st.composite
def cell_problems(draw):
    w = draw(st.integers(64, 160))
    h = draw(st.integers(64, 160))
    cs = draw(st.sampled_from([c for c in (0, 8, 16, 32, 64, 128) if c <= min(w, h)]))
    cap = draw(st.one_of(st.none(), st.integers(1, 40)))
    flat = sorted(draw(st.lists(st.integers(0, w * h - 1), unique=True, max_size=200)))
    strong = draw(st.lists(st.booleans(), min_size=len(flat), max_size=len(flat)))
    cfg = OrbConfig(width=w, height=h, cell_size=cs, band_capacity=cap, **NO_DROPS)
    y = np.array([p // w for p in flat], np.int32)
    x = np.array([p % w for p in flat], np.int32)
    return cfg, y, x, np.array(strong, bool)


@quiet_libcst
@settings(max_examples=400, deadline=None, phases=PHASES)
@given(cell_problems())
def test_cell_select_matches_plain_rule(problem):
    cfg, y, x, strong = problem
    survive, overflow = cells.select(y, x, strong, cfg)
    exp_survive, exp_overflow = plain_select(y.tolist(), x.tolist(), strong.tolist(),
                                             cfg.cell_size, cfg.band_depth)
    assert survive.dtype == bool and survive.shape == y.shape
    assert survive.tolist() == exp_survive
    assert overflow == exp_overflow


@quiet_libcst
@settings(max_examples=50, deadline=None, phases=PHASES)
@given(cell_problems())
def test_cell_size_zero_bands_are_rows(problem):
    cfg, y, x, strong = problem
    cfg = cfg.replace(cell_size=0)
    survive, overflow = cells.select(y, x, strong, cfg)
    want, want_overflow = plain_select(y, x, strong, 0, cfg.band_depth)
    assert survive.tolist() == want and overflow == want_overflow
    # All strong (as NMS at threshold_high makes them) and the default depth: all survive.
    cfg = cfg.replace(band_capacity=None)
    inside = cells.in_border(np.asarray(y), np.asarray(x), cfg)
    rows_ok = all(np.sum(np.asarray(y)[inside] == r) <= cfg.band_depth for r in set(y))
    survive, overflow = cells.select(np.asarray(y)[inside], np.asarray(x)[inside],
                                     np.ones(int(inside.sum()), bool), cfg)
    if rows_ok:
        assert survive.all() and overflow == 0


@pytest.mark.parametrize("name", IMAGES)
@pytest.mark.parametrize("low,high,capacity", [(7, 20, None), (7, 20, 24), (20, 40, None),
                                               (12, 13, 8)])
def test_dual_threshold_end_to_end(photos, name, low, high, capacity):
    """extract() with the cell filter = plain rule applied to OpenCV's FAST at ``low``."""
    img = photos[name]
    h, w = img.shape
    cfg = OrbConfig(width=w, height=h, threshold_low=low, threshold_high=high, **NO_DROPS,
                    band_capacity=capacity)
    cand = sorted(cv_fast(name, low).items(), key=lambda kv: (kv[0][1], kv[0][0]))
    y = [p[1] for p, _ in cand]
    x = [p[0] for p, _ in cand]
    score = [s for _, s in cand]
    strong = [s >= high for s in score]
    survive, overflow = plain_select(y, x, strong, cfg.cell_size, cfg.band_depth)
    f = extract(img, cfg)
    expected = [(xi, yi, si, st_) for xi, yi, si, st_, k in zip(x, y, score, strong, survive) if k]
    got = list(zip(f.x.tolist(), f.y.tolist(), f.score.tolist(), f.strong.tolist()))
    assert got == expected
    assert f.footer["candidates"] == len(cand)
    assert f.footer["overflow"] == overflow
    if capacity is not None:
        assert overflow > 0, "the small band buffer should overflow on a photograph"
    assert f.footer["keypoints"] > 0
    if low == 7:
        assert 0 < f.footer["weak"] < f.footer["keypoints"], "the rule is not exercised"


# -- output order, border and footer ----------------------------------------------------------

@pytest.mark.parametrize("name", IMAGES)
@pytest.mark.parametrize("overrides", [{}, {"cell_size": 0}, {"band_capacity": 16},
                                       {"fast_arc": 12, "score": "sad", "gaussian": 10}])
def test_extract_order_border_footer(photos, name, overrides):
    img = photos[name]
    h, w = img.shape
    cfg = OrbConfig(width=w, height=h, **{**NO_DROPS, **overrides})
    f = extract(img, cfg)
    n = len(f)
    assert n > 20
    key = f.y.astype(np.int64) * w + f.x
    assert (np.diff(key) > 0).all(), "not in strict raster order"
    b = cfg.border
    assert ((f.x >= b) & (f.x < w - b) & (f.y >= b) & (f.y < h - b)).all()
    ft = f.footer
    assert ft["keypoints"] == ft["strong"] + ft["weak"] == n
    assert ft["strong"] == int(f.strong.sum())
    assert ft["candidates"] - ft["overflow"] >= n
    assert ft["errors"] == 0
    for arr in (f.x, f.y, f.score, f.angle_bin, f.strong, f.level):
        assert arr.shape == (n,)
    assert f.descriptors.shape == (n, 32) and f.descriptors.dtype == np.uint8
    assert (f.level == 0).all()
    assert ((f.angle_bin >= 0) & (f.angle_bin < cfg.angle_bins)).all()
    if cfg.score == "opencv":
        assert (f.strong == (f.score >= cfg.threshold_high)).all()
        assert (f.score >= cfg.effective_low).all()
    records = f.records()
    assert len(records) == n and all(len(r["descriptor"]) == 64 for r in records)
