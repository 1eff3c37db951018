"""Tests of ``orbacc.model.OrbConfig``: defaults, validation, files, overrides, derived values.

The expected values come from ``docs/spec.md`` (defaults) and from the docstrings of
``model/config.py`` (ranges and derived parameters), never from running the code under test.
"""

import dataclasses
import json
import math
import re

import pytest

from orbacc.model import ConfigError, OrbConfig


def raises_naming(field, value):
    """``pytest.raises`` for a ConfigError whose message names ``field`` and then ``value``."""
    return pytest.raises(ConfigError, match=rf"\b{field}\b.*{re.escape(repr(value))}")


# -- defaults ---------------------------------------------------------------------------------

SPEC_DEFAULTS = {
    "width": 640, "height": 480, "pixels_per_clock": 1, "fast_arc": 9,
    "threshold_high": 20, "threshold_low": 7, "cell_size": 32, "score": "opencv",
    "blur_before_fast": False, "gaussian": "opencv", "angle_bins": 32,
    "cordic_iterations": None, "border": 31, "band_capacity": None,
    "levels": 1, "scale_factor": 1.2,
}


def test_defaults_match_spec():
    c = OrbConfig()
    for name, value in SPEC_DEFAULTS.items():
        got = getattr(c, name)
        assert got == value and type(got) is type(value), name


def test_spec_fields_all_present():
    names = {f.name for f in dataclasses.fields(OrbConfig)}
    assert set(SPEC_DEFAULTS) <= names


def test_frozen():
    c = OrbConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.width = 320


def test_config_error_is_value_error():
    assert issubclass(ConfigError, ValueError)
    with pytest.raises(ValueError):
        OrbConfig(width=10)


# -- validation: every field rejects bad values, naming the field and the value ---------------

BAD_VALUES = [
    ("width", 10), ("width", 63), ("width", 4097), ("width", 640.0), ("width", "640"),
    ("width", True), ("width", None),
    ("height", 10), ("height", 4097), ("height", False), ("height", 480.5),
    ("pixels_per_clock", 3), ("pixels_per_clock", 0), ("pixels_per_clock", 16),
    ("pixels_per_clock", True),
    ("pixels_per_clock", 2.0), ("pixels_per_clock", 1.0),
    ("fast_arc", 8), ("fast_arc", 13), ("fast_arc", 16), ("fast_arc", True), ("fast_arc", 9.0),
    ("threshold_high", 0), ("threshold_high", 255), ("threshold_high", True),
    ("threshold_high", 20.0),
    ("threshold_low", 0), ("threshold_low", -1), ("threshold_low", True),
    ("cell_size", 3), ("cell_size", 7), ("cell_size", 481), ("cell_size", -8), ("cell_size", 24),
    ("cell_size", 512),
    ("cell_size", True), ("cell_size", False), ("cell_size", 0.0), ("cell_size", 32.0),
    ("score", "foo"), ("score", "OpenCV"), ("score", 1), ("score", None),
    ("blur_before_fast", 1), ("blur_before_fast", 0), ("blur_before_fast", "true"),
    ("blur_before_fast", None),
    ("gaussian", 3), ("gaussian", 5), ("gaussian", 17), ("gaussian", True), ("gaussian", False),
    ("gaussian", "foo"), ("gaussian", 8.0), ("gaussian", None),
    ("angle_bins", 2), ("angle_bins", 3), ("angle_bins", 361), ("angle_bins", True),
    ("angle_bins", 32.0), ("angle_bins", "32"),
    ("cordic_iterations", 3), ("cordic_iterations", 25), ("cordic_iterations", True),
    ("cordic_iterations", 8.0),
    ("border", 20), ("border", 0), ("border", 240), ("border", True), ("border", 31.0),
    ("band_capacity", 0), ("band_capacity", 65537), ("band_capacity", True),
    ("band_capacity", 16.0),
    ("levels", 0), ("levels", 9), ("levels", -1), ("levels", 2.0), ("levels", True),
    ("levels", "4"), ("levels", None),
    ("scale_factor", 1.0), ("scale_factor", 1), ("scale_factor", 0.5), ("scale_factor", 2.0001),
    ("scale_factor", 3), ("scale_factor", float("inf")), ("scale_factor", float("nan")),
    ("scale_factor", True), ("scale_factor", "1.2"), ("scale_factor", None),
]


def _ids(values):
    return [f"{v.values[0]}={v.values[1]!r}" if hasattr(v, "values") else f"{v[0]}={v[1]!r}"
            for v in values]


@pytest.mark.parametrize("field,value", BAD_VALUES, ids=_ids(BAD_VALUES))
def test_bad_value_rejected(field, value):
    with raises_naming(field, value):
        OrbConfig(**{field: value})


def test_threshold_low_above_high():
    with raises_naming("threshold_low", 30):
        OrbConfig(threshold_high=20, threshold_low=30)
    with raises_naming("threshold_low", 21):
        OrbConfig(threshold_high=20, threshold_low=21)
    assert OrbConfig(threshold_high=20, threshold_low=20).threshold_low == 20


def test_border_bound_depends_on_frame():
    # 21..min(w, h)//2 - 1
    assert OrbConfig(width=64, height=200, border=31).border == 31
    with raises_naming("border", 32):
        OrbConfig(width=64, height=200, border=32)
    with raises_naming("border", 40):
        OrbConfig(width=200, height=80, border=40)
    assert OrbConfig(width=200, height=80, border=39).border == 39


def test_cell_size_bound_depends_on_frame():
    assert OrbConfig(width=100, height=64, cell_size=64).cell_size == 64
    with raises_naming("cell_size", 65):
        OrbConfig(width=100, height=64, cell_size=65)


def test_width_multiple_of_pixels_per_clock():
    with pytest.raises(ConfigError, match=r"width.*pixels_per_clock.*100"):
        OrbConfig(width=100, pixels_per_clock=8)
    assert OrbConfig(width=104, pixels_per_clock=8).pixels_per_clock == 8


def test_messages_say_what_is_allowed():
    with pytest.raises(ConfigError, match=r"64\.\.4096"):
        OrbConfig(width=10)
    with pytest.raises(ConfigError, match=r"9\.\.12"):
        OrbConfig(fast_arc=8)
    with pytest.raises(ConfigError, match=r"'opencv'.*'sad'"):
        OrbConfig(score="foo")
    with pytest.raises(ConfigError, match=r"6\.\.16"):
        OrbConfig(gaussian=3)
    with pytest.raises(ConfigError, match=r"4\.\.360"):
        OrbConfig(angle_bins=2)
    with pytest.raises(ConfigError, match=r"1\.\.8"):
        OrbConfig(levels=9)
    with pytest.raises(ConfigError, match=r"1 < scale_factor <= 2"):
        OrbConfig(scale_factor=1.0)


GOOD_VALUES = [
    ("width", 64), ("width", 4096), ("height", 64), ("height", 4096),
    ("pixels_per_clock", 2), ("pixels_per_clock", 4), ("pixels_per_clock", 8),
    ("fast_arc", 9), ("fast_arc", 12), ("threshold_high", 254), ("threshold_low", 1),
    ("cell_size", 0), ("cell_size", 8), ("cell_size", 256), ("score", "sad"),
    ("blur_before_fast", True), ("gaussian", 6), ("gaussian", 16), ("gaussian", "float"),
    ("angle_bins", 4), ("angle_bins", 360), ("angle_bins", None),
    ("cordic_iterations", 4), ("cordic_iterations", 24), ("border", 21), ("border", 239),
    ("band_capacity", 1), ("band_capacity", 65536),
    ("levels", 1), ("levels", 4), ("levels", 8), ("scale_factor", 1.2), ("scale_factor", 2.0),
    ("scale_factor", 2), ("scale_factor", 1.0001), ("scale_factor", 1.5),
]


@pytest.mark.parametrize("field,value", GOOD_VALUES, ids=_ids(GOOD_VALUES))
def test_good_value_accepted(field, value):
    assert getattr(OrbConfig(**{field: value}), field) == value


def test_replace_revalidates():
    c = OrbConfig()
    assert c.replace(width=320).width == 320
    with raises_naming("width", 10):
        c.replace(width=10)


# -- files ------------------------------------------------------------------------------------

def test_load_toml(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text('width = 320\nheight = 240\nthreshold_high = 30\nscore = "sad"\n'
                 'blur_before_fast = true\ngaussian = 10\nangle_bins = "none"\n'
                 'cell_size = 16\n')
    c = OrbConfig.load(p)
    assert c == OrbConfig(width=320, height=240, threshold_high=30, score="sad",
                          blur_before_fast=True, gaussian=10, angle_bins=None, cell_size=16)


def test_load_toml_orbacc_table(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text('[orbacc]\nfast_arc = 12\ncordic_iterations = "derived"\nband_capacity = 64\n')
    assert OrbConfig.load(p) == OrbConfig(fast_arc=12, band_capacity=64)
    p.write_text('[orbacc]\nfast_arc = 8\n')
    with raises_naming("fast_arc", 8):
        OrbConfig.load(p)


def test_load_json(tmp_path):
    p = tmp_path / "c.json"
    p.write_text(json.dumps({"width": 512, "height": 512, "angle_bins": None,
                             "gaussian": "float", "border": 25}))
    assert OrbConfig.load(p) == OrbConfig(width=512, height=512, angle_bins=None,
                                          gaussian="float", border=25)
    p.write_text(json.dumps({"orbacc": {"threshold_low": 5}}))
    assert OrbConfig.load(p) == OrbConfig(threshold_low=5)


def test_json_round_trip(tmp_path):
    c = OrbConfig(width=320, height=240, angle_bins=None, band_capacity=100, gaussian=12,
                  cordic_iterations=10, blur_before_fast=True)
    p = tmp_path / "rt.json"
    p.write_text(json.dumps(c.to_dict()))
    assert OrbConfig.load(p) == c
    assert OrbConfig.from_dict(c.to_dict()) == c


@pytest.mark.parametrize("suffix", [".toml", ".json"])
def test_unknown_field_rejected(tmp_path, suffix):
    p = tmp_path / f"c{suffix}"
    p.write_text('nosuch = 1\n' if suffix == ".toml" else '{"nosuch": 1}')
    with pytest.raises(ConfigError, match="nosuch"):
        OrbConfig.load(p)
    with pytest.raises(ConfigError, match="nosuch"):
        OrbConfig.from_dict({"width": 640, "nosuch": 1})


def test_bad_values_in_files(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text('width = true\n')
    with raises_naming("width", True):
        OrbConfig.load(p)
    p = tmp_path / "c.json"
    p.write_text('{"width": 640.0}')
    with raises_naming("width", 640.0):
        OrbConfig.load(p)
    p.write_text('[1, 2]')
    with pytest.raises(ConfigError):
        OrbConfig.load(p)


def test_bad_toml_syntax(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('width = = 3\n[[\n')
    with pytest.raises(ConfigError, match="bad.toml"):
        OrbConfig.load(p)


def test_bad_json_syntax(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text('{"width": 640,')
    with pytest.raises(ConfigError, match="bad.json"):
        OrbConfig.load(p)


def test_bad_suffix_and_missing_file(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("width: 640\n")
    with pytest.raises(ConfigError, match="c.yaml"):
        OrbConfig.load(p)
    with pytest.raises(ConfigError, match="missing.toml"):
        OrbConfig.load(tmp_path / "missing.toml")


# -- overrides --------------------------------------------------------------------------------

def test_with_overrides():
    base = OrbConfig()
    c = base.with_overrides(["threshold_high=30", "blur_before_fast=true", "gaussian=10",
                             "angle_bins=none"])
    assert c == OrbConfig(threshold_high=30, blur_before_fast=True, gaussian=10, angle_bins=None)
    assert c.gaussian == 10 and type(c.gaussian) is int
    assert base == OrbConfig(), "the original must not change"


def test_with_overrides_more_types():
    c = OrbConfig().with_overrides(["score=sad", "gaussian=float", "blur_before_fast=off",
                                    "cordic_iterations=derived", "band_capacity=None",
                                    "width = 320 ", "cell_size=0"])
    assert c == OrbConfig(score="sad", gaussian="float", width=320, cell_size=0)
    assert OrbConfig().with_overrides([]) == OrbConfig()
    # The last of repeated overrides wins.
    assert OrbConfig().with_overrides(["fast_arc=10", "fast_arc=11"]).fast_arc == 11


@pytest.mark.parametrize("item,pattern", [
    ("width", "width"),
    ("width=abc", r"width.*'abc'"),
    ("nosuch=1", "nosuch"),
    ("=5", "=5"),
    ("width=10", r"width.*10"),
    ("blur_before_fast=maybe", r"blur_before_fast.*maybe"),
    ("score=foo", r"score.*'foo'"),
    ("gaussian=3", r"gaussian.*3"),
    ("angle_bins=2", r"angle_bins.*2"),
    ("border=True", r"border.*True"),
    ("threshold_high=5", r"threshold_low.*7"),   # the default low (7) is then above high
])
def test_bad_overrides(item, pattern):
    with pytest.raises(ConfigError, match=pattern):
        OrbConfig().with_overrides([item])


# -- exactness --------------------------------------------------------------------------------

def test_require_exact():
    OrbConfig().require_exact()
    OrbConfig(gaussian=12, angle_bins=360).require_exact()
    assert OrbConfig().exact
    with pytest.raises(ConfigError, match="gaussian"):
        OrbConfig(gaussian="float").require_exact()
    with pytest.raises(ConfigError, match="angle_bins"):
        OrbConfig(angle_bins=None).require_exact()
    assert not OrbConfig(gaussian="float").exact
    assert not OrbConfig(angle_bins=None).exact


def test_extract_rejects_reference_only_configs():
    import numpy as np
    from orbacc.model import extract
    img = np.zeros((64, 64), np.uint8)
    for kw in ({"gaussian": "float"}, {"angle_bins": None}):
        with pytest.raises(ConfigError, match=next(iter(kw))):
            extract(img, OrbConfig(width=64, height=64, **kw))


# -- derived properties -----------------------------------------------------------------------

@pytest.mark.parametrize("bins", [None, 4, 5, 8, 12, 16, 17, 32, 90, 256, 257, 360])
def test_cordic_stages(bins):
    # Default: bits of a bin index + 4 (360 bins when None); explicit iterations win.
    bin_bits = max(1, math.ceil(math.log2(bins or 360)))
    c = OrbConfig(angle_bins=bins)
    assert c.bin_bits == bin_bits
    assert c.cordic_stages == min(bin_bits + 4, 24)
    assert OrbConfig(angle_bins=bins, cordic_iterations=17).cordic_stages == 17


def _depth_from_docstring(width, cell_size):
    """``width * cell_size / 16`` rounded up to a multiple of 256."""
    return math.ceil(width * cell_size / 16 / 256) * 256


@pytest.mark.parametrize("width,cell_size", [
    (640, 32), (512, 32), (640, 8), (64, 8), (64, 64), (100, 16), (1920, 64), (4096, 256),
    (96, 8), (65, 16), (1024, 64), (1025, 64),
])
def test_band_depth(width, cell_size):
    c = OrbConfig(width=width, height=max(64, cell_size), cell_size=cell_size)
    assert c.band_depth == _depth_from_docstring(width, cell_size)
    assert c.band_depth % 256 == 0 and c.band_depth * 16 >= width * cell_size


def test_band_depth_other_cases():
    assert OrbConfig(cell_size=0).band_depth == (640 - 2 * 31 + 1) // 2
    assert OrbConfig(cell_size=0).band_rows == 1 and OrbConfig().band_rows == 32
    assert OrbConfig(band_capacity=100).band_depth == 100
    assert OrbConfig(cell_size=0, band_capacity=5).band_depth == 5


def test_effective_low():
    assert OrbConfig(threshold_high=30, threshold_low=9).effective_low == 9
    assert OrbConfig(threshold_high=30, threshold_low=9, cell_size=0).effective_low == 30


def test_bit_widths():
    c = OrbConfig(width=640, height=480)
    assert (c.x_bits, c.y_bits) == (10, 9)
    assert OrbConfig(width=513, height=512).x_bits == 10
    assert OrbConfig(width=1024, height=1024).y_bits == 10
    assert OrbConfig(score="opencv").score_bits == 8
    assert OrbConfig(score="sad").score_bits == 12


# -- pyramid ----------------------------------------------------------------------------------

def test_scale_factor_is_stored_as_float():
    c = OrbConfig(scale_factor=2)
    assert c.scale_factor == 2.0 and type(c.scale_factor) is float
    assert c == OrbConfig(scale_factor=2.0)
    import numpy as np
    assert type(OrbConfig(scale_factor=np.float32(1.5)).scale_factor) is float


# Sizes stated in model/config.py's level_size docstring and in docs/spec.md (measured on
# cv2.ORB; tb/test_levels.py measures them again).
LEVEL_SIZES = [
    ((640, 480, 1.2, 4), [(640, 480), (533, 400), (444, 333), (370, 278)]),
    ((342, 540, 1.2, 3), [(342, 540), (285, 450), (237, 375)]),      # 342 / 1.44 = 237.5 -> 237
    ((540, 540, 1.2, 4), [(540, 540), (450, 450), (375, 375), (312, 312)]),  # 312.5 -> 312
    ((205, 203, 2.0, 2), [(205, 203), (102, 102)]),                  # 102.5 -> 102, 101.5 -> 102
]


@pytest.mark.parametrize("args,sizes", LEVEL_SIZES, ids=[str(a) for a, _ in LEVEL_SIZES])
def test_level_sizes(args, sizes):
    w, h, s, n = args
    c = OrbConfig(width=w, height=h, scale_factor=s, levels=n, border=21 if w < 300 else 31)
    assert c.level_sizes == tuple(sizes)
    assert OrbConfig(width=w, height=h, border=21).level_sizes == (sizes[0],)


def test_level_scales_are_float32_powers():
    import numpy as np
    c = OrbConfig(levels=8)
    assert c.level_scales[0] == 1.0 and len(c.level_scales) == 8
    for lv, v in enumerate(c.level_scales):
        assert v == float(np.float32(float(np.float32(1.2)) ** lv))
        assert abs(v - 1.2 ** lv) < 1e-6 * 1.2 ** lv


def test_levels_bound_depends_on_frame():
    # 600 x 400 at s = 2: 300 x 200, 150 x 100, 75 x 50; with border 31 a level needs
    # min(w, h) // 2 - 1 >= 31, so 75 x 50 (24) is out and three levels are the most.
    assert OrbConfig(width=600, height=400, scale_factor=2.0, levels=3).max_levels == 3
    with pytest.raises(ConfigError, match=r"levels must be an integer in 1\.\.3 .*not 4"):
        OrbConfig(width=600, height=400, scale_factor=2.0, levels=4)
    # With border 21 the 75 x 50 level fits (24 >= 21), and 37 x 25 does not.
    assert OrbConfig(width=600, height=400, scale_factor=2.0, border=21, levels=4).max_levels == 4
    assert OrbConfig().max_levels == 8
    # 64 x 64 at 1.2: 53 x 53 (25), 44 x 44 (21), 37 x 37 (17).
    assert OrbConfig(width=64, height=64, border=21).max_levels == 3
    with raises_naming("levels", 4):
        OrbConfig(width=64, height=64, border=21, levels=4)
    assert OrbConfig(width=64, height=64, border=31).max_levels == 1
    with raises_naming("levels", 2):
        OrbConfig(width=64, height=64, border=31, levels=2)


def test_level_config():
    c = OrbConfig(levels=4)
    assert c.level_config(0).width == 640 and c.level_config(0).levels == 1
    lc = c.level_config(2)
    assert (lc.width, lc.height, lc.levels) == (444, 333, 1)
    # band_depth: ceil(444 * 32 / 16 / 256) * 256 for the level's own width.
    assert lc.band_depth == 1024 and c.level_config(0).band_depth == 1280
    assert (lc.x_bits, lc.y_bits) == (9, 9)
    assert all(getattr(lc, f) == getattr(c, f) for f in SPEC_DEFAULTS
               if f not in ("width", "height", "levels"))
    assert OrbConfig(levels=4, band_capacity=77).level_config(3).band_depth == 77
    assert OrbConfig(levels=4, cell_size=0).level_config(1).band_depth == (533 - 62 + 1) // 2
    one = OrbConfig()
    assert one.level_config(0) is one
    for bad in (4, -1, 1.0, True):
        with pytest.raises(ConfigError, match="level"):
            c.level_config(bad)


def test_pyramid_fields_in_files_and_overrides(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("levels = 4\nscale_factor = 1.5\n")
    assert OrbConfig.load(p) == OrbConfig(levels=4, scale_factor=1.5)
    p.write_text("scale_factor = 2\n")
    assert OrbConfig.load(p).scale_factor == 2.0
    p.write_text("levels = 4.0\n")
    with raises_naming("levels", 4.0):
        OrbConfig.load(p)
    c = OrbConfig(levels=8, scale_factor=1.3)
    j = tmp_path / "c.json"
    j.write_text(json.dumps(c.to_dict()))
    assert OrbConfig.load(j) == c and OrbConfig.from_dict(c.to_dict()) == c
    assert c.to_dict()["levels"] == 8 and c.to_dict()["scale_factor"] == 1.3
    o = OrbConfig().with_overrides(["levels=4", "scale_factor=1.25"])
    assert o == OrbConfig(levels=4, scale_factor=1.25)
    assert OrbConfig().with_overrides(["scale_factor=2"]).scale_factor == 2.0
    for item, pattern in (("scale_factor=abc", r"scale_factor.*'abc'"),
                          ("scale_factor=1", r"scale_factor.*1\.0"),
                          ("levels=1.5", r"levels.*'1\.5'"), ("levels=9", r"levels.*9")):
        with pytest.raises(ConfigError, match=pattern):
            OrbConfig().with_overrides([item])
