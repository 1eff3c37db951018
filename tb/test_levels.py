"""The pyramid: level sizes, keypoints, angles and descriptors per level against ``cv2.ORB``, the
per-level cells against a plain statement of the rule, the order and the footer.

* Level sizes measured on ``cv2.ORB`` as a black box: on noise every column holds keypoints, so
  the largest x of a level's keypoints is ``w_l - border - 1``; the cases are those where
  ``round(W / s**l)`` or other float rules would give another size than ``OrbConfig.level_sizes``.
* The measured fact the pyramid rests on: on the 640 x 480 astronaut at s = 1.2 with 4 levels,
  FAST with NMS on the model's level images, inside the border, gives exactly ``cv2.ORB``'s
  keypoints per octave (1256, 913, 710, 567); resizing from level 0, or with INTER_LINEAR, does
  not.
* Oracle (``cv2.ORB`` with ``nlevels`` L, FAST score, large ``nfeatures``; ``cell_size=0``) on
  photographs for L in 1, 2, 4, 8: keypoints per level equal and score = response; the float
  reference's angles and descriptors equal, bit for bit, at every level, and ``ORB.compute``
  of the reference reproduces ``cv2.ORB``'s descriptors; the bit-exact model's descriptors
  equal ``cv2.ORB.compute`` at the bin angles (on the float blur) and plain sampling of
  ``cv2.GaussianBlur`` (on the integer blur).
* The dual-threshold cells per level against ``test_oracle.plain_select`` on OpenCV's FAST of
  the level images; the record order and the footer against the statements of
  ``model/pipeline.py``.
"""

import functools
import math

import cv2
import numpy as np
import pytest
import skimage.data

from orbacc.model import ORB, OrbConfig, extract, reference
from orbacc.model import brief, gaussian, pipeline
from test_oracle import plain_select, sample_descriptors

BORDER = 31


@functools.cache
def photo(name):
    """Grey photograph, read-only; ``astronaut`` at 640 x 480 as the hardware tests make it."""
    img = getattr(skimage.data, name)()
    if img.ndim == 3:
        img = cv2.cvtColor(img[..., :3], cv2.COLOR_RGB2GRAY)
    if name == "astronaut":
        img = cv2.resize(img, (640, 480), interpolation=cv2.INTER_AREA)
    img = np.ascontiguousarray(img, np.uint8)
    img.setflags(write=False)
    return img


def cv_pyramid(img, config):
    """Level images by ``cv2.resize`` from the previous level (the model's sizes)."""
    out = [img]
    for size in config.level_sizes[1:]:
        out.append(cv2.resize(out[-1], size, interpolation=cv2.INTER_LINEAR_EXACT))
    return out


def make_orb(levels, s=1.2, t=20):
    return cv2.ORB_create(nfeatures=10 ** 6, nlevels=levels, scaleFactor=s, edgeThreshold=BORDER,
                          patchSize=31, scoreType=cv2.ORB_FAST_SCORE, fastThreshold=t)


def per_level(kps, config):
    """cv2 keypoints by level: {level: (x, y, index)} with positions ``rint(pt / sigma_l)``."""
    out = {}
    for lv in range(config.levels):
        sel = [i for i, k in enumerate(kps) if k.octave == lv]
        sigma = config.level_scales[lv]
        x = np.array([np.rint(kps[i].pt[0] / sigma) for i in sel], np.int64)
        y = np.array([np.rint(kps[i].pt[1] / sigma) for i in sel], np.int64)
        out[lv] = (x, y, np.array(sel, np.int64))
    assert sum(len(v[2]) for v in out.values()) == len(kps), "keypoint of an unknown octave"
    return out


def match(features, lv, x, y):
    """Indices into ``features`` of the level-``lv`` records at (x, y), asserting the sets equal."""
    mine = np.flatnonzero(features.level == lv)
    index = {(int(features.x[i]), int(features.y[i])): int(i) for i in mine}
    assert len(index) == len(mine), "duplicate positions"
    theirs = list(zip(x.tolist(), y.tolist()))
    assert len(set(theirs)) == len(theirs)
    missing = set(theirs) - set(index)
    extra = set(index) - set(theirs)
    assert not missing and not extra, (f"level {lv}: {len(missing)} of cv2.ORB's keypoints "
                                       f"missing, {len(extra)} extra")
    return np.array([index[p] for p in theirs], np.int64)


# -- level sizes, measured on cv2.ORB ---------------------------------------------------------

def orb_level_sizes(w, h, s, levels, seeds=(0, 1)):
    """(width, height) of each level as cv2.ORB's keypoints on noise reveal them."""
    found = [[0, 0] for _ in range(levels)]
    sigma = OrbConfig(width=w, height=h, scale_factor=s, levels=levels).level_scales
    orb = cv2.ORB_create(nfeatures=10 ** 7, nlevels=levels, scaleFactor=s, edgeThreshold=BORDER,
                         patchSize=31, scoreType=cv2.ORB_FAST_SCORE, fastThreshold=1)
    for seed in seeds:
        img = np.random.default_rng(seed).integers(0, 256, (h, w), dtype=np.uint8)
        for k in orb.detect(img, None):
            lv = k.octave
            found[lv][0] = max(found[lv][0], int(np.rint(k.pt[0] / sigma[lv])) + BORDER + 1)
            found[lv][1] = max(found[lv][1], int(np.rint(k.pt[1] / sigma[lv])) + BORDER + 1)
    return [tuple(v) for v in found]


def _f32_round(w, s, lv):
    return int(np.rint(np.float32(w) * (np.float32(1) / np.float32(s ** lv))))


# (width, height, s, level, the size of another plausible rule that cv2.ORB does not follow)
SIZE_CASES = [
    (342, 300, 1.2, 2, round(342 / 1.2 ** 2)),          # round(): 237.5 -> 238; cv2.ORB: 237
    (540, 300, 1.2, 3, round(540 / 1.2 ** 3)),          # 312.5 -> 313; cv2.ORB: 312
    (324, 300, 1.2, 3, _f32_round(324, 1.2, 3)),        # float32(s**l) from the double power
    (141, 300, 1.2, 1, round(141 * float(np.float32(1) / np.float32(1.2)))),   # product in double
    (205, 300, 2.0, 1, math.floor(205 / 2 + 0.5)),      # 102.5: half up would give 103
]


@pytest.mark.parametrize("w,h,s,lv,other", SIZE_CASES, ids=[f"{c[0]}-s{c[2]}-l{c[3]}" for c in SIZE_CASES])
def test_level_sizes_are_cv2_orbs(w, h, s, lv, other):
    config = OrbConfig(width=w, height=h, scale_factor=s, levels=lv + 1, border=21)
    measured = orb_level_sizes(w, h, s, lv + 1)
    assert measured[lv][0] == config.level_sizes[lv][0]
    assert measured[lv][0] != other, "the case does not tell the rules apart"
    assert [m for m in measured] == list(config.level_sizes)


def _other_rules(w, s, lv):
    """Widths of level ``lv`` under other plausible float rules than cv2.ORB's."""
    f32 = np.float32
    prod = f32(1)
    for _ in range(lv):
        prod = prod * f32(s)                      # float32 product repeated lv times
    dbl = 1.0
    for _ in range(lv):
        dbl = float(f32(dbl * s))                  # products in double, each rounded to float32
    return {"round": round(w / s ** lv),
            "repeated float32 product": int(np.rint(f32(w) * (f32(1) / prod))),
            "power of the double s": _f32_round(w, s, lv),
            "products in double": int(np.rint(f32(w) * (f32(1) / f32(dbl))))}


@pytest.mark.parametrize("w,s,lv", [(954, 1.1876401804331926, 3), (1041, 1.6098795540741704, 3),
                                    (980, 1.2, 7), (521, 1.1, 5), (637, 1.1629164702508255, 5),
                                    (1160, 1.15, 6), (672, 1.6288445119386203, 3)])
def test_level_sizes_are_cv2_orbs_more(w, s, lv):
    config = OrbConfig(width=w, height=w, scale_factor=s, levels=lv + 1, border=21)
    want = config.level_sizes[lv][0]
    assert any(v != want for v in _other_rules(w, s, lv).values()), "the case tells no rule apart"
    assert orb_level_sizes(w, w, s, lv + 1, seeds=(0,))[lv][0] == want


# -- the measured fact ------------------------------------------------------------------------

def test_fast_on_the_pyramid_is_cv2_orbs_keypoints():
    img = photo("astronaut")
    config = OrbConfig(levels=4, cell_size=0, threshold_low=20, engines=19)
    kps = make_orb(4).detect(img, None)
    levels = per_level(kps, config)
    assert [len(levels[lv][2]) for lv in range(4)] == [1256, 913, 710, 567]
    fast = cv2.FastFeatureDetector_create(20, True, cv2.FAST_FEATURE_DETECTOR_TYPE_9_16)

    def fast_points(level_img):
        h, w = level_img.shape
        return {(int(k.pt[0]), int(k.pt[1])) for k in fast.detect(level_img)
                if BORDER <= k.pt[0] < w - BORDER and BORDER <= k.pt[1] < h - BORDER}

    pyr = cv_pyramid(img, config)
    for lv in range(4):
        x, y, _ = levels[lv]
        assert fast_points(pyr[lv]) == set(zip(x.tolist(), y.tolist())), lv
    # Level 2 resized from level 0, or with INTER_LINEAR from level 1, is another image.
    want = set(zip(levels[2][0].tolist(), levels[2][1].tolist()))
    from_zero = cv2.resize(img, config.level_sizes[2], interpolation=cv2.INTER_LINEAR_EXACT)
    linear = cv2.resize(pyr[1], config.level_sizes[2], interpolation=cv2.INTER_LINEAR)
    assert len(fast_points(from_zero) & want) < 0.9 * len(want)
    assert len(fast_points(linear) & want) < 0.98 * len(want)
    # The model finds the same keypoints.
    f = extract(img, config)
    for lv in range(4):
        match(f, lv, levels[lv][0], levels[lv][1])


# -- oracle: cv2.ORB at L levels --------------------------------------------------------------

PHOTOS = ("astronaut", "camera", "coffee")
LEVELS = (1, 2, 4, 8)
ORACLE = [(name, n) for name in PHOTOS for n in LEVELS]


def plain(img, levels, s=1.2, t=20, **kw):
    h, w = img.shape
    return OrbConfig(width=w, height=h, cell_size=0, threshold_high=t, threshold_low=t,
                     levels=levels, scale_factor=s, **{"engines": 19, **kw})


@functools.cache
def cv_orb(name, levels, s=1.2, t=20):
    kps, des = make_orb(levels, s, t).detectAndCompute(photo(name), None)
    return kps, des


def check_reference(img, kps, des, config):
    ref = reference.extract(img, config.replace(gaussian="float", angle_bins=None))
    levels = per_level(kps, config)
    for lv in range(config.levels):
        x, y, sel = levels[lv]
        assert len(sel) > 5, f"level {lv} has too few keypoints to test"
        idx = match(ref, lv, x, y)
        assert ref.score[idx].tolist() == [kps[i].response for i in sel]
        angle = np.array([kps[i].angle for i in sel], np.float64)
        wrong = int((ref.angle[idx] != angle).sum())
        assert wrong == 0, f"level {lv}: {wrong} of {len(sel)} angles differ from cv2.ORB's"
        bits = int(np.unpackbits(ref.descriptors[idx] ^ des[sel]).sum())
        assert bits == 0, f"level {lv}: {bits} descriptor bits differ from cv2.ORB's"
        # pt is cv2.ORB's float32 product of the level position and the level scale.
        sigma = np.float32(config.level_scales[lv])
        assert all(kps[i].pt == (float(np.float32(xx) * sigma), float(np.float32(yy) * sigma))
                   for i, xx, yy in zip(sel, x, y))
    return ref


@pytest.mark.parametrize("name,levels", ORACLE, ids=[f"{n}-L{k}" for n, k in ORACLE])
def test_reference_equals_cv2_orb_per_level(name, levels):
    img = photo(name)
    kps, des = cv_orb(name, levels)
    assert {k.octave for k in kps} == set(range(levels))
    check_reference(img, kps, des, plain(img, levels))


def check_model(img, kps, config, orb):
    f = extract(img, config)
    levels = per_level(kps, config)
    pyr = cv_pyramid(img, config)
    table = brief.lut(config.angle_bins)
    for lv in range(config.levels):
        x, y, sel = levels[lv]
        idx = match(f, lv, x, y)
        assert f.score[idx].tolist() == [kps[i].response for i in sel]
        mine = np.flatnonzero(f.level == lv)
        # cv2.ORB.compute at the bins' angles equals the rotation table on OpenCV's float blur.
        sigma = np.float32(config.level_scales[lv])
        angles = np.float32(360.0 * f.angle_bin[mine].astype(np.float64) / config.angle_bins)
        probe = [cv2.KeyPoint(float(np.float32(f.x[i]) * sigma), float(np.float32(f.y[i]) * sigma),
                              float(31 * sigma), float(a), 1.0, lv, k)
                 for k, (i, a) in enumerate(zip(mine, angles))]
        kept, des = orb.compute(img, probe)
        assert len(kept) == len(mine) and [k.class_id for k in kept] == list(range(len(mine)))
        ours = brief.describe(gaussian.blur_float(pyr[lv]), f.y[mine], f.x[mine],
                              table[f.angle_bin[mine]])
        bits = int(np.unpackbits(ours ^ des).sum())
        assert bits == 0, f"level {lv}: {bits} bits differ from cv2.ORB.compute at the bin angles"
        # The model's own descriptors: the same table on the integer blur, = cv2.GaussianBlur.
        cv_blur = cv2.GaussianBlur(pyr[lv], (7, 7), 2, borderType=cv2.BORDER_REFLECT_101)
        np.testing.assert_array_equal(
            f.descriptors[mine], sample_descriptors(cv_blur, f.y[mine], f.x[mine],
                                                    table[f.angle_bin[mine]]))
    return f


@pytest.mark.parametrize("name,levels", ORACLE, ids=[f"{n}-L{k}" for n, k in ORACLE])
def test_model_equals_cv2_orb_per_level(name, levels):
    img = photo(name)
    kps, _ = cv_orb(name, levels)
    check_model(img, kps, plain(img, levels), make_orb(levels))


def test_orb_compute_reproduces_cv2_orb_at_every_level():
    img = photo("astronaut")
    kps, des = cv_orb("astronaut", 4)
    ours = ORB(OrbConfig(levels=4, gaussian="float", angle_bins=None), backend="reference")
    got_kps, got = ours.compute(img, kps)
    assert len(got_kps) == len(kps)
    np.testing.assert_array_equal(got, des)


def test_orb_front_end_gives_cv2_orbs_keypoints():
    img = photo("camera")
    config = plain(img, 4, gaussian="float", angle_bins=None)
    got, desc = ORB(config, backend="reference", distribution="all").detectAndCompute(img)
    kps, des = cv_orb("camera", 4)
    key = {(k.octave, k.pt): i for i, k in enumerate(kps)}
    assert len(got) == len(kps) and all((k.octave, k.pt) in key for k in got)
    for k, d in zip(got, desc):
        want = kps[key[(k.octave, k.pt)]]
        assert (k.size, k.angle, k.response) == (want.size, want.angle, want.response)
    np.testing.assert_array_equal(desc, des[[key[(k.octave, k.pt)] for k in got]])


SLOW_ORACLE = [("rocket", 8, 1.2, 20), ("brick", 4, 1.2, 7), ("chelsea", 8, 1.2, 40),
               ("astronaut", 4, 1.5, 20), ("camera", 5, 1.3, 7), ("coffee", 3, 2.0, 20),
               ("grass", 8, 1.1, 20), ("immunohistochemistry", 6, 1.25, 20)]


@pytest.mark.slow
@pytest.mark.parametrize("name,levels,s,t", SLOW_ORACLE, ids=[f"{c[0]}-L{c[1]}-s{c[2]}-t{c[3]}"
                                                              for c in SLOW_ORACLE])
def test_oracle_more_photographs(name, levels, s, t):
    img = photo(name)
    kps, des = make_orb(levels, s, t).detectAndCompute(img, None)
    config = plain(img, levels, s, t)
    check_reference(img, kps, des, config)
    check_model(img, kps, config, make_orb(levels, s, t))


# -- cells per level --------------------------------------------------------------------------

def fast_candidates(level_img, t):
    """OpenCV's FAST-9 with NMS inside the border, raster order: (y, x, score) lists."""
    h, w = level_img.shape
    kps = cv2.FastFeatureDetector_create(t, True, cv2.FAST_FEATURE_DETECTOR_TYPE_9_16).detect(level_img)
    pts = sorted((int(k.pt[1]), int(k.pt[0]), int(k.response)) for k in kps
                 if BORDER <= k.pt[0] < w - BORDER and BORDER <= k.pt[1] < h - BORDER)
    return [p[0] for p in pts], [p[1] for p in pts], [p[2] for p in pts]


CELL_CASES = [("astronaut", 4, None), ("astronaut", 8, 24), ("coffee", 4, None), ("camera", 3, 8)]


@pytest.mark.parametrize("name,levels,capacity", CELL_CASES,
                         ids=[f"{n}-L{k}-cap{c}" for n, k, c in CELL_CASES])
def test_cells_per_level_are_the_plain_rule(name, levels, capacity):
    img = photo(name)
    h, w = img.shape
    # 19 engines: nothing dropped, so the plain rule is the whole story.
    config = OrbConfig(width=w, height=h, levels=levels, band_capacity=capacity, engines=19)
    f = extract(img, config)
    pyr = cv_pyramid(img, config)
    assert set(f.footer) == set(pipeline.LEVEL_COUNTS) | {"errors"} | {
        pipeline.level_key(lv, k) for lv in range(levels) for k in pipeline.LEVEL_COUNTS}
    assert all(type(v) is int for v in f.footer.values())
    overflow_seen = weak_seen = 0
    for lv in range(levels):
        lw, lh = config.level_sizes[lv]
        # band_depth from the statement: the capacity, or ceil(w_l * 32 / 16 / 256) * 256.
        depth = capacity if capacity else math.ceil(lw * 32 / 16 / 256) * 256
        y, x, score = fast_candidates(pyr[lv], config.threshold_low)
        strong = [s >= config.threshold_high for s in score]
        survive, overflow = plain_select(y, x, strong, 32, depth)
        want = [(xi, yi, si, st) for xi, yi, si, st, k in zip(x, y, score, strong, survive) if k]
        mine = np.flatnonzero(f.level == lv)
        got = list(zip(f.x[mine].tolist(), f.y[mine].tolist(), f.score[mine].tolist(),
                       f.strong[mine].tolist()))
        assert got == want, f"level {lv}"
        counts = {k: f.footer[f"level{lv}_{k}"] for k in pipeline.LEVEL_COUNTS}
        assert counts == {"keypoints": len(want), "strong": sum(st for *_, st in want),
                          "weak": sum(not st for *_, st in want), "candidates": len(y),
                          "overflow": overflow, "dropped": 0}, f"level {lv}"
        overflow_seen += overflow
        weak_seen += counts["weak"]
    assert weak_seen > 0, "the rule is not exercised"
    if capacity is not None:
        assert overflow_seen > 0, "the small band buffer should overflow"
    for key in pipeline.LEVEL_COUNTS:
        assert f.footer[key] == sum(f.footer[f"level{lv}_{key}"] for lv in range(levels))
    assert f.footer["errors"] == 0 and f.footer["keypoints"] == len(f)


# -- order and footer -------------------------------------------------------------------------

@functools.cache
def second_tap_rows(src, dst):
    """Per destination row r: the later source row it reads, ``min(floor(f) + 1, src - 1)`` with
    ``f = (r + 0.5) / (dst / src) - 0.5`` in doubles, one more when the weight rounds to 256."""
    out = []
    for r in range(dst):
        f = (r + 0.5) * (1.0 / (dst / src)) - 0.5
        i = math.floor(f)
        if round((f - i) * 256) == 256:
            i += 1
        out.append(min(i + 1, src - 1))
    return out


def release_row(config, lv, y):
    """The input row at which the band holding row y of level lv completes (pipeline.py)."""
    lc = config.level_config(lv)
    rows = config.cell_size or 1
    last = min((y // rows + 1) * rows, lc.height) - 1
    r = min(last, lc.height - 1 - config.border) + 21
    sizes = config.level_sizes
    for m in range(lv, 0, -1):
        r = second_tap_rows(sizes[m - 1][1], sizes[m][1])[r]
    return r


@pytest.mark.parametrize("overrides", [{}, {"cell_size": 0}, {"cell_size": 16, "scale_factor": 1.5}])
def test_order_is_release_row_then_level_then_raster(overrides):
    img = photo("astronaut")
    config = OrbConfig(levels=4, **overrides)
    f = extract(img, config)
    keys = [(release_row(config, int(lv), int(y)), int(lv), int(y), int(x))
            for lv, y, x in zip(f.level, f.y, f.x)]
    assert keys == sorted(keys)
    assert len(set(keys)) == len(keys)
    # Levels interleave: not all of level 0 comes first.
    first_upper = int(np.flatnonzero(f.level > 0)[0])
    assert (f.level[first_upper:] == 0).any()
    for lv in range(4):
        sel = f.level == lv
        key = f.y[sel].astype(np.int64) * config.level_sizes[lv][0] + f.x[sel]
        assert (np.diff(key) > 0).all(), "not raster order within a level"
        lw, lh = config.level_sizes[lv]
        b = config.border
        assert ((f.x[sel] >= b) & (f.x[sel] < lw - b) & (f.y[sel] >= b) & (f.y[sel] < lh - b)).all()
    np.testing.assert_array_equal(pipeline.release_rows(config, 2, f.y[f.level == 2]),
                                  [k[0] for k in keys if k[1] == 2])


def test_one_level_is_unchanged_and_level_zero_does_not_depend_on_levels():
    img = photo("camera")
    one = extract(img, OrbConfig(width=512, height=512))
    assert list(one.footer) == ["keypoints", "strong", "weak", "candidates", "overflow", "errors",
                                "dropped"]
    assert (one.level == 0).all()
    many = extract(img, OrbConfig(width=512, height=512, levels=4))
    zero = many.level == 0
    for field in ("x", "y", "score", "angle_bin", "strong", "descriptors"):
        np.testing.assert_array_equal(getattr(many, field)[zero], getattr(one, field))
    assert all(many.footer[f"level0_{k}"] == one.footer[k] for k in pipeline.LEVEL_COUNTS)
    assert set(many.level.tolist()) == {0, 1, 2, 3}
    records = many.records()
    assert {r["level"] for r in records} == {0, 1, 2, 3}


def test_the_core_refuses_a_pyramid_of_lanes():
    from orbacc.hw.top import OrbTop
    from orbacc.sim.simulate import backends
    with pytest.raises(ValueError, match="pixels_per_clock must be 1 with levels=4, not 2"):
        OrbTop(OrbConfig(levels=4, pixels_per_clock=2))
    with pytest.raises(ValueError, match="pixels_per_clock must be 1 with levels=2, not 2"):
        backends._check_config(OrbConfig(levels=2, pixels_per_clock=2))


def test_cli_detect_and_refusals(tmp_path, capsys):
    import json

    from orbacc.sim import cli
    size = ["--set", "width=512", "height=512", "levels=4"]
    out = tmp_path / "d.json"
    assert cli.main(["detect", "skimage:camera", "--backend", "model", *size, "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    f = extract(photo("camera"), OrbConfig(width=512, height=512, levels=4))
    assert doc["footer"] == f.footer and doc["config"]["levels"] == 4
    assert [r["level"] for r in doc["keypoints"]] == f.level.tolist()
    capsys.readouterr()
    for argv in (["detect", "skimage:camera", "--backend", "opencv", *size, "--json", str(out)],
                 ["generate", *size, "pixels_per_clock=2", "-o", str(tmp_path / "gen")]):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "levels" in err and "Traceback" not in err
