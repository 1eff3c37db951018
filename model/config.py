"""The one configuration object shared by the model, the RTL generator, the simulators and sweeps."""

import dataclasses
import functools
import json
import math
import numbers
import tomllib
from fractions import Fraction
from pathlib import Path

__all__ = ["OrbConfig", "ConfigError", "PIXEL_BITS", "level_size"]

#: Bits of one input pixel (8-bit grey).
PIXEL_BITS = 8


class ConfigError(ValueError):
    """A configuration value, file or override is invalid.

    A subclass of :class:`ValueError`, so callers may catch either.
    """


_SCORES = ("opencv", "sad")
_GAUSSIAN_NAMES = ("opencv", "float")
_GAUSSIAN_Q = range(6, 17)      # kernel sum 2^q per axis
_PIXELS_PER_CLOCK = (1, 2, 4, 8)
_MAX_LEVELS = 8
# scale_factor lies in (1, 2]: every level is smaller than the one it is resized from, and a
# two-tap linear resize down by at most 2 reads every pixel of the previous level (no pixel
# skipped, as cv2.ORB's pyramids at 1.2..2 do).
_SCALE_MIN, _SCALE_MAX = 1.0, 2.0
_BOOL_WORDS = {"true": True, "1": True, "yes": True, "on": True,
               "false": False, "0": False, "no": False, "off": False}


#: Per field: the values the hardware generator builds, and what the other values still lack
#: (the model runs them all). Widening what the hardware builds is an edit of this table.
NOT_BUILT = {}   # empty: the generator builds every value the configuration accepts


@dataclasses.dataclass(frozen=True)
class OrbConfig:
    """Parameters of one ORB accelerator.

    Every field is validated at construction; a bad value raises :class:`ConfigError`
    (a :class:`ValueError`) whose message names the field, the value and what is allowed.

    Parameters
    ----------
    width, height : int
        Frame size in pixels, 64..4096 and 64..4096.
    pixels_per_clock : int
        Pixels per input beat: 1, 2, 4 or 8.
    fast_arc : int
        Contiguous ring pixels needed for a corner, 9..12.
    threshold_high : int
        FAST threshold of the strong pass, 1..254.
    threshold_low : int
        FAST threshold of the weak pass, 1..``threshold_high``.
    cell_size : int
        Side of the square cells of the dual-threshold filter: 0, or a power of two in
        8..min(width, height, 256). 0 disables the filter: plain FAST at ``threshold_high``.
    score : str
        ``"opencv"`` (largest threshold at which the pixel is a corner) or ``"sad"`` (sum of the
        16 absolute ring differences).
    blur_before_fast : bool
        Run FAST (and so NMS) on the blurred image instead of the raw one.
    gaussian : str or int
        Descriptor blur: ``"opencv"`` (the integer kernel of ``cv2.GaussianBlur``), an integer
        ``q`` in 6..16 (kernel of sigma 2 quantised to sum ``2**q`` per axis) or ``"float"``
        (floating-point reference only).
    angle_bins : int or None
        Orientation bins of the steered pattern, 4..360; ``None`` selects continuous angles
        (floating-point reference only).
    cordic_iterations : int or None
        CORDIC micro-rotations, 4..24; ``None`` derives the smallest count that resolves the bins
        (see :attr:`cordic_stages`).
    border : int
        Keypoints need ``border <= x < width - border`` and the same for y; 21..min(w, h)//2 - 1.
    band_capacity : int or None
        Candidate keypoints one band of cells can hold, 1..65536; ``None`` derives it
        (see :attr:`band_depth`, computed per level from the level's width).
    levels : int
        Pyramid levels, 1..8, and at most as many as keep every level large enough for the
        border rule (``border <= min(w_l, h_l) // 2 - 1``; see :attr:`max_levels`). 1 by
        default: the generated core builds one level, and one level is what the hardware
        regressions compare.
    scale_factor : float
        Scale between consecutive levels, a number with ``1 < scale_factor <= 2`` (stored as a
        float; 1.2 by default, as ``cv2.ORB``). Level sizes: :attr:`level_sizes`.
    engines : int
        Descriptor engines of the core, 1..32 (8 by default). Each describes one keypoint at a
        time from a copy of its patch, one point pair per cycle; when a keypoint's patch begins
        and every engine is busy the input stalls until one is free, so no keypoint is lost and
        the records never depend on this number, only the cycles do
        (:mod:`orbacc.model.cycles`; the default and its cost are measured in
        ``docs/architecture.md``).
    level_engines : str
        Engines of each pyramid level (:attr:`level_engine_counts`): ``"same"`` (``engines`` at
        every level, the default) or ``"rate"`` (in proportion to the level's pixels, which
        arrive that much more slowly: ``ceil(engines * w_l * h_l / (width * height))``, at
        least 2 and at most ``engines``). Fewer engines can drop more keypoints in bursts
        (``orbacc.model.engine``), so the records may differ from ``"same"``.
    """

    width: int = 640
    height: int = 480
    pixels_per_clock: int = 1
    fast_arc: int = 9
    threshold_high: int = 20
    threshold_low: int = 7
    cell_size: int = 32
    score: str = "opencv"
    blur_before_fast: bool = False
    gaussian: str | int = "opencv"
    angle_bins: int | None = 32
    cordic_iterations: int | None = None
    border: int = 31
    band_capacity: int | None = None
    levels: int = 1
    scale_factor: float = 1.2
    engines: int = 8
    level_engines: str = "same"

    def __post_init__(self):
        def fail(name, allowed):
            raise ConfigError(f"{name} must be {allowed}, not {getattr(self, name)!r}")

        def integer(name, lo, hi, allow_none=False):
            v = getattr(self, name)
            if v is None and allow_none:
                return
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                fail(name, f"an integer in {lo}..{hi}" + (" or None" if allow_none else ""))

        integer("width", 64, 4096)
        integer("height", 64, 4096)
        ppc = self.pixels_per_clock
        if isinstance(ppc, bool) or not isinstance(ppc, int) or ppc not in _PIXELS_PER_CLOCK:
            fail("pixels_per_clock", "one of 1, 2, 4, 8")
        if self.width % self.pixels_per_clock:
            raise ConfigError(f"width must be a multiple of pixels_per_clock "
                              f"({self.pixels_per_clock}), not {self.width}")
        integer("fast_arc", 9, 12)
        integer("threshold_high", 1, 254)
        integer("threshold_low", 1, self.threshold_high)
        cs, top = self.cell_size, min(self.width, self.height, 256)
        # Powers of two, so that the hardware finds a pixel's cell by dropping bits.
        if (isinstance(cs, bool) or not isinstance(cs, int)
                or (cs != 0 and not (8 <= cs <= top and cs & (cs - 1) == 0))):
            fail("cell_size", f"0 or a power of two in 8..{top}")
        if self.score not in _SCORES:
            fail("score", "'opencv' or 'sad'")
        if not isinstance(self.blur_before_fast, bool):
            fail("blur_before_fast", "True or False")
        g = self.gaussian
        if isinstance(g, bool) or not (g in _GAUSSIAN_NAMES or (isinstance(g, int) and g in _GAUSSIAN_Q)):
            fail("gaussian", f"'opencv', 'float' or an integer q in {_GAUSSIAN_Q.start}..{_GAUSSIAN_Q.stop - 1}")
        integer("angle_bins", 4, 360, allow_none=True)
        integer("cordic_iterations", 4, 24, allow_none=True)
        integer("border", 21, min(self.width, self.height) // 2 - 1)
        integer("band_capacity", 1, 65536, allow_none=True)
        integer("engines", 1, 32)
        if self.level_engines not in ("same", "rate"):
            fail("level_engines", "'same' or 'rate'")
        sf = self.scale_factor
        if (isinstance(sf, bool) or not isinstance(sf, numbers.Real)
                or not math.isfinite(float(sf)) or not _SCALE_MIN < float(sf) <= _SCALE_MAX):
            fail("scale_factor", f"a number with {_SCALE_MIN:g} < scale_factor <= {_SCALE_MAX:g}")
        object.__setattr__(self, "scale_factor", float(sf))
        lv, top = self.levels, self.max_levels
        if isinstance(lv, bool) or not isinstance(lv, int) or not 1 <= lv <= top:
            why = "" if top == _MAX_LEVELS else (
                f" (at {self.width}x{self.height}, scale_factor {self.scale_factor:g} and border "
                f"{self.border}, level {top} would be too small for the border)")
            fail("levels", f"an integer in 1..{top}{why}")

    # -- derived, read-only parameters: the one place each is computed ---------------------------

    def require_buildable(self, what="the generated core"):
        """Raise :class:`ConfigError` unless the hardware generator builds this configuration:
        it must be bit-exact (:meth:`require_exact`) and hold, for every field of
        :data:`NOT_BUILT`, a value the generator builds (one line,
        ``"<field> must be <values>, not <value> (...)"``)."""
        self.require_exact(what)
        for field, (built, why) in NOT_BUILT.items():
            value = getattr(self, field)
            if value not in built:
                values = " or ".join(str(v) for v in built)
                raise ConfigError(f"{field} must be {values}, not {value} ({field}={value} is "
                                  f"not built yet: {why})")
        if self.levels > 1 and self.pixels_per_clock != 1:
            raise ConfigError(f"pixels_per_clock must be 1 with levels={self.levels}, not "
                              f"{self.pixels_per_clock} (a pyramid's resizers take one pixel "
                              f"per clock)")
        return self

    @property
    def exact(self):
        """Whether this configuration is bit-exact (integer blur and binned angles)."""
        return self.gaussian != "float" and self.angle_bins is not None

    def require_exact(self, what="the bit-exact model"):
        """Raise :class:`ConfigError` unless the configuration is bit-exact."""
        if self.gaussian == "float":
            raise ConfigError(f"gaussian='float' is for the floating-point reference only; "
                              f"{what} needs 'opencv' or an integer q")
        if self.angle_bins is None:
            raise ConfigError(f"angle_bins=None is for the floating-point reference only; "
                              f"{what} needs an integer in 4..360")

    @property
    def effective_low(self):
        """Threshold of the corner map that NMS sees: ``threshold_low``, or ``threshold_high``
        when the cell filter is off."""
        return self.threshold_low if self.cell_size else self.threshold_high

    @property
    def cordic_stages(self):
        """CORDIC micro-rotations used: ``cordic_iterations`` or the derived default.

        The default is ``bin_bits + 4``: after n stages the angle is within atan(2^-(n-1)) of the
        true one, which is then about 1/50 of a bin.
        """
        if self.cordic_iterations is not None:
            return self.cordic_iterations
        return min(self.bin_bits + 4, 24)

    @property
    def cordic_guard(self):
        """Bits the moments are shifted left by before the first CORDIC stage (8), so that the
        truncating shifts of later stages lose nothing of the angle of real moments."""
        return 8

    @property
    def cordic_frac(self):
        """Fraction bits of the CORDIC angle accumulator, which counts in bins (12)."""
        return 12

    @property
    def band_rows(self):
        """Image rows of one band: ``cell_size``, or 1 when the cell filter is off."""
        return self.cell_size or 1

    @property
    def bands(self):
        """Bands of a frame: ``ceil(height / band_rows)``."""
        return -(-self.height // self.band_rows)

    @property
    def band_count_depth(self):
        """Band counts a pyramid queues for each level's merge: two frames' :attr:`bands` and
        two more, since a count can not wait (``orbacc.hw.pyramid``)."""
        return 2 * self.bands + 2

    @property
    def band_depth(self):
        """Admitted candidates one band holds: ``band_capacity`` or the derived default.

        With cells, the default is ``width * cell_size / 16`` rounded up to a multiple of 256:
        one admitted candidate per 16 pixels of a band. The densest bundled photograph,
        scikit-image's grass, admits at most 852 candidates in one 512 x 32 band at thresholds
        20/7 (1024 fit). Without cells a band is one row, and the default is the most
        keypoints a row can hold under strict 3x3 NMS, ``ceil((width - 2 * border) / 2)``, so
        nothing can overflow.
        """
        if self.band_capacity is not None:
            return self.band_capacity
        if not self.cell_size:
            return (self.width - 2 * self.border + 1) // 2
        return -(-self.width * self.cell_size // (16 * 256)) * 256

    @property
    def start_rows(self):
        """Rows each keypoint's description waits for its band's cell decision
        (:func:`orbacc.model.timing.describe_delay`; 15 at the defaults, 0 with bands of at
        most 16 rows)."""
        from .timing import describe_delay            # timing reads this configuration
        return describe_delay(self)

    @property
    def flag_banks(self):
        """Bands whose cell flags the hardware keeps at once: a power of two at or above
        ``3 + (18 + start_rows) // band_rows``. A band's flags are cleared by its first
        candidate and read until its last keypoint leaves the decision stage, before its last
        start, when NMS is at most ``17 + start_rows`` rows further down."""
        need = 3 + (18 + self.start_rows) // self.band_rows
        return 1 << (need - 1).bit_length()

    @property
    def keypoint_queue_depth(self):
        """Kept candidates waiting between NMS and their start (``18 + start_rows`` rows).

        The smaller of two bounds that can not be exceeded: strict 3x3 NMS allows one
        keypoint per 2x2 block (``ceil(rows / 2) * ceil(width / 2)`` in ``rows`` rows), and
        the bands that those rows span hold at most ``band_depth`` kept candidates each; and
        16 at least, the smallest queue the hardware builds.
        """
        rows = 18 + self.start_rows
        nms_bound = -(-rows // 2) * -(-self.width // 2)
        band_bound = (-(-(rows - 1) // self.band_rows) + 1) * self.band_depth
        # 16 at least: the block RAM queue, its read stages and the registers after it.
        return max(16, min(nms_bound, band_bound))

    @property
    def output_queue_depth(self):
        """Beats of the output queue: ``2 * engines + 4``. Every start and every frame end
        reserves a beat before it happens (the input stalls while none is free), so the
        engines' results, which can not wait, always find room; with ``m_axis.tready`` high
        the reservations (at most two records per engine in flight, the beats in the queue's
        registers) never run out."""
        return 2 * self.engines + 4

    @property
    def level_queue_depth(self):
        """Record beats each level of a pyramid keeps for the merge (``orbacc.hw.pyramid``):
        512 (a block RAM queue, measured against the peaks of the bundled photographs in
        ``docs/synthesis.md``)."""
        return 512

    @property
    def level_pixel_depth(self):
        """Pixels of each resized level that a pyramid queues between its resizer and the
        level's core (``orbacc.hw.pyramid``): 256, so that a level's descriptor engines can
        stall its core for a keypoint's evaluation (about 270 cycles) while the resizer, and
        so the input, goes on (a level above 0 gets at most 0.7 pixels a cycle)."""
        return 256

    @property
    def x_bits(self):
        """Bits of a column index."""
        return max(1, (self.width - 1).bit_length())

    @property
    def y_bits(self):
        """Bits of a row index."""
        return max(1, (self.height - 1).bit_length())

    @property
    def score_bits(self):
        """Bits of a corner score: 8 for ``"opencv"`` (0..254), 12 for ``"sad"`` (0..4080)."""
        return 8 if self.score == "opencv" else 12

    @property
    def bin_bits(self):
        """Bits of an angle bin."""
        return max(1, ((self.angle_bins or 360) - 1).bit_length())

    # -- pyramid ----------------------------------------------------------------------------------

    @property
    def max_levels(self):
        """Most levels this frame, border and scale factor allow (1..8): every level must keep
        ``border <= min(w_l, h_l) // 2 - 1``, the rule level 0 is held to."""
        for n in range(2, _MAX_LEVELS + 1):
            w, h = level_size(self.width, self.height, self.scale_factor, n - 1)
            if self.border > min(w, h) // 2 - 1:
                return n - 1
        return _MAX_LEVELS

    @property
    def level_scales(self):
        """Scale of each level against level 0, as ``cv2.ORB`` computes it: the float32 nearest
        to ``float32(scale_factor) ** l`` (1.0 for level 0). Tuple of ``levels`` floats."""
        return tuple(_level_scale(self.scale_factor, lv) for lv in range(self.levels))

    @property
    def level_sizes(self):
        """``(width, height)`` of each level, level 0 first (:func:`level_size`)."""
        return tuple(level_size(self.width, self.height, self.scale_factor, lv)
                     for lv in range(self.levels))

    @property
    def level_engine_counts(self):
        """Descriptor engines of each level, level 0 first (:attr:`level_engines`)."""
        if self.level_engines == "same":
            return (self.engines,) * self.levels
        area = self.width * self.height
        return tuple(self.engines if lv == 0 else
                     min(self.engines, max(2, -(-self.engines * w * h // area)))
                     for lv, (w, h) in enumerate(self.level_sizes))

    def level_config(self, level):
        """The configuration level ``level`` runs with: these fields with the level's width and
        height and ``levels = 1``.

        Every per-level parameter follows from it (``band_depth``, ``x_bits``, the border
        rule, the cells). It is not validated again: a level may be narrower than 64 pixels
        or than ``cell_size`` (its only cell column is then narrower), which only level 0 is
        held to. Level 0 of a one-level configuration is the configuration itself.
        """
        if isinstance(level, bool) or not isinstance(level, int) or not 0 <= level < self.levels:
            raise ConfigError(f"level must be an integer in 0..{self.levels - 1}, not {level!r}")
        if self.levels == 1:
            return self
        w, h = self.level_sizes[level]
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        fields.update(width=w, height=h, levels=1, engines=self.level_engine_counts[level])
        out = object.__new__(type(self))
        for name, value in fields.items():
            object.__setattr__(out, name, value)
        return out

    # -- I/O --------------------------------------------------------------------------------------

    def to_dict(self):
        """Return the fields as a plain dictionary (JSON- and TOML-compatible apart from None)."""
        return dataclasses.asdict(self)

    def replace(self, **changes):
        """Return a copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_dict(cls, data, source="configuration"):
        """Build a configuration from a mapping, rejecting unknown names."""
        if not isinstance(data, dict):
            raise ConfigError(f"{source} must be a table of fields, not {type(data).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ConfigError(f"{source}: unknown field {unknown[0]!r}; fields are {', '.join(sorted(names))}")
        # TOML has no null: the string "none"/"derived" stands for None where a field allows it.
        fixed = {k: (None if isinstance(v, str) and v.lower() in ("none", "derived")
                     and k in ("angle_bins", "cordic_iterations", "band_capacity") else v)
                 for k, v in data.items()}
        return cls(**fixed)

    @classmethod
    def load(cls, path):
        """Load a configuration from a ``.toml`` or ``.json`` file."""
        path = Path(path)
        try:
            text = path.read_bytes()
        except OSError as e:
            raise ConfigError(f"cannot read configuration {path}: {e.strerror}") from None
        try:
            if path.suffix.lower() == ".toml":
                data = tomllib.loads(text.decode())
            elif path.suffix.lower() == ".json":
                data = json.loads(text)
            else:
                raise ConfigError(f"configuration {path} must end in .toml or .json")
        except (tomllib.TOMLDecodeError, json.JSONDecodeError, UnicodeDecodeError) as e:
            raise ConfigError(f"configuration {path} is not valid {path.suffix[1:].upper()}: {e}") from None
        # Accept either a bare table or one under [orbacc].
        if isinstance(data, dict) and set(data) == {"orbacc"}:
            data = data["orbacc"]
        return cls.from_dict(data, source=str(path))

    def with_overrides(self, items):
        """Return a copy with ``name=value`` strings applied (the CLI's ``--set``)."""
        types = {f.name: f.type for f in dataclasses.fields(self)}
        changes = {}
        for item in items:
            name, sep, text = item.partition("=")
            name = name.strip()
            if not sep or not name:
                raise ConfigError(f"--set needs name=value, not {item!r}")
            if name not in types:
                raise ConfigError(f"--set: unknown field {name!r}; fields are {', '.join(sorted(types))}")
            changes[name] = _parse_value(name, text.strip(), getattr(self, name))
        return self.replace(**changes)


def _round_float32(value):
    """The float32 nearest to the rational ``value`` (> 0), ties to even, as a Python float."""
    value = Fraction(value)
    e = value.numerator.bit_length() - value.denominator.bit_length()
    # Scale into [2**23, 2**24): 24 significant bits, as float32 keeps (normal numbers only:
    # every value here lies within 2**-12..2**13).
    e -= 24
    while value / Fraction(2) ** e >= 2 ** 24:
        e += 1
    while value / Fraction(2) ** e < 2 ** 23:
        e -= 1
    return float(round(value / Fraction(2) ** e) * Fraction(2) ** e)


@functools.cache
def _level_scale(scale_factor, level):
    return _round_float32(Fraction(_round_float32(scale_factor)) ** level)


@functools.cache
def level_size(width, height, scale_factor, level):
    """``(width, height)`` of pyramid level ``level``, as ``cv2.ORB`` sizes its levels.

    Measured on ``cv2.ORB`` as a black box (``tb/test_levels.py`` checks it against the level
    widths ``cv2.ORB`` detects in): in float32 arithmetic, ``sigma = float32(s) ** level``
    rounded to float32, ``inv = 1 / sigma`` rounded to float32, and each side is
    ``W * inv`` rounded to float32 and then to an integer half to even (``cvRound``). This is
    ``round(W / s**l)`` except near a half: at s = 1.2, 342 / 1.44 = 237.5 gives 237, not 238,
    and 540 / 1.728 = 312.5 gives 312; at s = 2, 205 / 2 = 102.5 gives 102 and 203 / 2 gives 102.
    """
    inv = _round_float32(1 / Fraction(_level_scale(scale_factor, level)))
    return tuple(round(_round_float32(Fraction(side) * Fraction(inv))) for side in (width, height))


def _parse_value(name, text, current):
    """Turn the text of one ``--set`` value into the field's type."""
    low = text.lower()
    if name == "blur_before_fast":
        if low not in _BOOL_WORDS:
            raise ConfigError(f"blur_before_fast must be true or false, not {text!r}")
        return _BOOL_WORDS[low]
    if name in ("score", "level_engines"):
        return text
    if name == "gaussian":
        try:
            return int(text)
        except ValueError:
            return text
    if name in ("angle_bins", "cordic_iterations", "band_capacity") and low in ("none", "derived"):
        return None
    if name == "scale_factor":
        try:
            return float(text)
        except ValueError:
            raise ConfigError(f"scale_factor must be a number, not {text!r}") from None
    for base in (10, 0):
        try:
            return int(text, base)
        except ValueError:
            pass
    raise ConfigError(f"{name} must be an integer, not {text!r}")
