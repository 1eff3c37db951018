"""cocotb regressions of the whole core (``sim/simulate/cocotb_core.py``) on Icarus and Verilator.

Each case generates the core for one configuration, builds it once in
``sim_build/top-<config>-<sim>/`` (kept between runs: an unchanged design is neither
regenerated nor rebuilt) and streams all of its frames back to back, without reset, through
one simulator run; the cocotb module compares every record and footer with
:func:`orbacc.model.extract` as they arrive and fails at the first difference. The
back-pressure cases reuse the ``defaults`` build (runs in one build folder take turns on a
lock, so ``pytest -n 2`` is safe).

Configurations: the default suite runs the defaults, no cell filter, and two builds that
together hold every other option (FAST-12 + SAD score + q=10 blur; blur before FAST + 8 bins),
plus 360 bins on Icarus; each option alone, and the Icarus backpressure run, are marked slow
(``pytest -m slow``), to keep the default run inside its time budget.

Frame sizes: Icarus runs the full core at about 100-340 cycles/s (a 64 x 64 frame takes 12-40
s, two to three times more on a busy machine), so its cases use 64 x 64 frames (border 21,
cells of 16) and one or two frames each;
Verilator runs 160 x 120 frames (default border and cells) and every stimulus on every
configuration, and one full 640 x 480 photograph.

Stimuli: crops of photographs (scikit-image camera, astronaut, coffee), uniform noise, flat
black and white frames, a saturated frame (random 0/255 pixels), a lattice of bright pixels
(``x = 2y mod 4``: no lattice point has another on its ring, so every one is a corner, one
per 2 x 2 block, the most strict 3 x 3 NMS allows; at 160 x 120 it overflows the bands) on a
wavy background that spreads the angles over all bins, and frames with two strong and four
weak points in every cell (and in a checkerboard of cells, weak points only). One frame of
each Verilator run uses run-time thresholds other than the configuration's.

Also: ``orbacc detect --backend verilator`` against ``--backend model`` (same keypoints and
footer) and a build failure as one error line.
"""

import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import skimage.data

from orbacc.model import OrbConfig
from orbacc.sim.simulate import backends

BUILD_ROOT = Path(__file__).resolve().parents[1] / "sim_build"

#: Frame geometry per simulator.
SIZES = {
    "icarus": {"width": 64, "height": 64, "border": 21, "cell_size": 16},
    "verilator": {"width": 160, "height": 120},
}

#: Configurations, by readable name (changes from the size's defaults).
CONFIGS = {
    "defaults": {},
    "fast12": {"fast_arc": 12},
    "sad": {"score": "sad"},
    "blur": {"blur_before_fast": True},
    "cells0": {"cell_size": 0},
    "bins8": {"angle_bins": 8},
    "bins360": {"angle_bins": 360},
    "q10": {"gaussian": 10},
    # Every option of the single-change configurations above, on two builds: the default suite
    # runs these (each simulator build costs about a minute on Verilator), the single changes
    # run with -m slow.
    "fast12-sad-q10": {"fast_arc": 12, "score": "sad", "gaussian": 10},
    "blur-bins8": {"blur_before_fast": True, "angle_bins": 8},
    # Two pixels per clock (beats of two lanes): the records of one.
    "lanes2": {"pixels_per_clock": 2},
    # Four and eight: several candidates and starts a beat.
    "lanes4": {"pixels_per_clock": 4},
    "lanes8": {"pixels_per_clock": 8},
    # Icarus evaluates the wide cores' LUT-RAM patch rings slowly (a 64 x 64 frame at eight
    # lanes with eight engines took 9 minutes there): two engines, which also drop; eight
    # lanes (about 6 minutes even so) is a slow case.
    "lanes4-engines2": {"pixels_per_clock": 4, "engines": 2},
    "lanes8-engines2": {"pixels_per_clock": 8, "engines": 2},
    # A pyramid: every level's records in the model's order, the level footers.
    "levels2": {"levels": 2},
    "levels3": {"levels": 3},
}

#: Configurations of the default suite; the others are marked slow.
DEFAULT_CONFIGS = {"verilator": ["defaults", "cells0", "fast12-sad-q10", "blur-bins8", "lanes2",
                                 "lanes4", "lanes8", "levels3"],
                   "icarus": ["defaults", "cells0", "fast12-sad-q10", "blur-bins8", "bins360",
                              "lanes2", "lanes4-engines2", "levels2"]}

#: Frames of each Icarus case (a 64 x 64 frame costs 20-40 s there), chosen for keypoints
#: under that configuration (a blurred FAST finds none in the photograph crops or the
#: lattice); ``defaults`` streams two frames back to back.
ICARUS_FRAMES = {
    "defaults": ["astronaut", "lattice"],
    "fast12": ["noise"],
    "sad": ["astronaut"],
    "blur": ["noise"],
    "cells0": ["camera"],
    "bins8": ["cells_mixed"],
    "bins360": ["noise"],
    "q10": ["saturated"],
    "fast12-sad-q10": ["noise"],
    "blur-bins8": ["noise"],
    "lanes2": ["astronaut", "lattice"],
    "lanes4": ["lattice"],
    "lanes8": ["noise"],
    "lanes4-engines2": ["astronaut"],
    "lanes8-engines2": ["noise"],
    "levels2": ["astronaut"],
    "levels3": ["astronaut"],
}

#: Frames of each Verilator case, in streaming order (back to back, no reset).
VERILATOR_FRAMES = ["camera", "black", "astronaut", "lattice", "noise", "white", "coffee",
                    "cells", "saturated", "cells_mixed", "camera"]

#: Run-time thresholds (high, low) of the last Verilator frame: the core samples them at its
#: start of frame, so the frame before and after keep the configuration's.
RUNTIME_THRESHOLDS = (30, 12)


# -- stimuli ----------------------------------------------------------------------------------

def _grey(img):
    return img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)


def photo_crop(name, width, height, fx, fy):
    """A ``width`` x ``height`` crop of a scikit-image photograph, at fractions (fx, fy) of the
    free room."""
    img = _grey(getattr(skimage.data, name)())
    y0 = int((img.shape[0] - height) * fy)
    x0 = int((img.shape[1] - width) * fx)
    return np.ascontiguousarray(img[y0:y0 + height, x0:x0 + width])


def lattice(width, height):
    """Bright pixels where ``x = 2y (mod 4)`` on a dark, wavy background (30..90).

    No ring pixel (radius 3) of a lattice point is on the lattice, so each is a corner of score
    well above the thresholds, and its 8 neighbours are not: one keypoint per 2 x 2 block, the
    densest strict 3 x 3 NMS allows. The background tilts each patch, spreading the angles.
    """
    y, x = np.mgrid[0:height, 0:width]
    base = 30 + 60 * (0.5 + 0.5 * np.sin(x / 9.0) * np.cos(y / 7.0))
    return np.where((x - 2 * y) % 4 == 0, 255, np.rint(base)).astype(np.uint8)


def cell_points(config, rng, strong_everywhere=True):
    """Two strong (+100) and four weak (+12: between the thresholds) isolated points in every
    cell that reaches inside the border, on a faint texture; with ``strong_everywhere`` False,
    a checkerboard of cells has weak points only, so that their weak points are kept."""
    w, h, b = config.width, config.height, config.border
    cs = config.cell_size or 16
    y, x = np.mgrid[0:h, 0:w]
    img = 100 + 3 * np.sin(x / 5.0 + y / 11.0)
    for cy in range(0, h, cs):
        for cx in range(0, w, cs):
            xs = np.arange(max(cx, b + 1), min(cx + cs, w - b - 1))
            ys = np.arange(max(cy, b + 1), min(cy + cs, h - b - 1))
            if not len(xs) or not len(ys):
                continue
            strong = 2 if strong_everywhere or (cx // cs + cy // cs) % 2 == 0 else 0
            placed = []
            for k in range(60):
                if len(placed) == strong + 4:
                    break
                px, py = int(rng.choice(xs)), int(rng.choice(ys))
                if all(max(abs(px - qx), abs(py - qy)) > 4 for qx, qy in placed):
                    img[py, px] = 100 + (100 if len(placed) < strong else 12)
                    placed.append((px, py))
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def make_frame(name, config, seed=0):
    """The stimulus ``name`` at the configuration's size."""
    w, h = config.width, config.height
    rng = np.random.default_rng(seed)
    if name == "camera":
        return photo_crop("camera", w, h, 0.45, 0.35)
    if name == "astronaut":
        return photo_crop("astronaut", w, h, 0.5, 0.2)
    if name == "coffee":
        return photo_crop("coffee", w, h, 0.5, 0.4)
    if name == "noise":
        return rng.integers(0, 256, (h, w), dtype=np.uint8)
    if name == "black":
        return np.zeros((h, w), np.uint8)
    if name == "white":
        return np.full((h, w), 255, np.uint8)
    if name == "saturated":
        return (rng.integers(0, 2, (h, w)) * 255).astype(np.uint8)
    if name == "lattice":
        return lattice(w, h)
    if name == "cells":
        return cell_points(config, rng)
    if name == "cells_mixed":
        return cell_points(config, rng, strong_everywhere=False)
    raise ValueError(f"unknown stimulus {name!r}")


def vga_astronaut():
    """scikit-image's astronaut in grey, resized to 640 x 480 (``cv2.INTER_AREA``)."""
    return cv2.resize(_grey(skimage.data.astronaut()), (640, 480), interpolation=cv2.INTER_AREA)


# -- runs -------------------------------------------------------------------------------------

def _require(sim):
    found, reason = backends.simulator_available(sim)
    if not found:
        pytest.skip(reason)


def _run(sim, config_name, config, names, frames, record_property, **kwargs):
    started = time.perf_counter()
    done = backends.run_frames(frames, config, sim,
                               build_dir=BUILD_ROOT / f"top-{config_name}-{sim}",
                               names=names, check=True, **kwargs)
    total = time.perf_counter() - started
    m = done.metrics
    assert len(done.beats) == len(frames) and all(b and b[-1][1] for b in done.beats)
    assert m["compared"] == sum(len(b) for b in done.beats)
    record_property("generate_seconds", round(done.generate_seconds, 2))
    record_property("build_seconds", round(done.build_seconds, 2))
    record_property("cycles_per_second", round(m["cycles_per_second"]))
    cycles = [f.get("cycles") for f in m["frames"]]
    print(f"\n{sim} {config_name} ({config.width}x{config.height}, {len(frames)} frames, "
          f"{m['driver']} driver): generate {done.generate_seconds:.1f} s, build "
          f"{done.build_seconds:.1f} s, run {done.test_seconds:.1f} s ({m['cycles']} cycles in "
          f"{m['seconds']:.1f} s, {m['cycles_per_second']:.0f} cycles/s; model "
          f"{m['model_seconds']:.1f} s); {m['beats']} records compared; cycles per frame "
          f"{cycles}; total {total:.1f} s")
    return done


def _frames(sim, config_name, config):
    if sim == "icarus":
        names = ICARUS_FRAMES[config_name]
    else:
        names = VERILATOR_FRAMES
    frames = [make_frame(n, config, seed=k) for k, n in enumerate(names)]
    thresholds = None
    if sim == "verilator":
        default = (config.threshold_high, config.threshold_low)
        thresholds = [default] * (len(names) - 1) + [RUNTIME_THRESHOLDS]
        names = names[:-1] + [f"{names[-1]}@{RUNTIME_THRESHOLDS[0]}/{RUNTIME_THRESHOLDS[1]}"]
    return names, frames, thresholds


def _config(sim, config_name):
    return OrbConfig(**{**SIZES[sim], **CONFIGS[config_name]})


@pytest.mark.parametrize("lanes, levels", [(1, 1), (2, 1), (8, 1), (1, 4)],
                         ids=["vga", "vga-lanes2", "vga-lanes8", "vga-levels4"])
def test_core_vga_photograph(record_property, lanes, levels):
    """The astronaut at 640 x 480, default configuration, on Verilator, at one, two and eight
    pixels per clock and with four levels: every record and footer."""
    _require("verilator")
    config = OrbConfig(pixels_per_clock=lanes, levels=levels)
    name = "vga" + (f"-lanes{lanes}" if lanes > 1 else "") + (f"-levels{levels}" if levels > 1 else "")
    _run("verilator", name, config, ["astronaut-640x480"], [vga_astronaut()], record_property)


@pytest.mark.parametrize("sim, config_name", [
    pytest.param(sim, name, id=f"{sim}-{name}",
                 marks=() if name in DEFAULT_CONFIGS[sim] else pytest.mark.slow)
    for sim in ("verilator", "icarus") for name in CONFIGS])
def test_core_matches_model(sim, config_name, record_property):
    """Every record and footer of every frame, streamed back to back, equals the model's."""
    _require(sim)
    config = _config(sim, config_name)
    names, frames, thresholds = _frames(sim, config_name, config)
    _run(sim, config_name, config, names, frames, record_property, thresholds=thresholds)


#: The reports of a difference between Icarus and the model (an ``always @*`` block that Icarus
#: never ran at time zero): sizes whose cells and bands do not divide the frame.
ODD_SIZES = {
    "defaults-96x80-camera": ({"width": 96, "height": 80}, "camera"),
    "sad-blur-112x72-noise": ({"width": 112, "height": 72, "score": "sad",
                               "blur_before_fast": True}, "noise"),
    # Widths of whole beats that cells of 16 do not divide; heights no band divides.
    "lanes4-100x75-astronaut": ({"width": 100, "height": 75, "pixels_per_clock": 4}, "astronaut"),
    "lanes8-136x100-noise": ({"width": 136, "height": 100, "pixels_per_clock": 8}, "noise"),
}


@pytest.mark.slow
@pytest.mark.parametrize("sim", ["icarus", "verilator"])
@pytest.mark.parametrize("case", list(ODD_SIZES))
def test_core_odd_sizes(sim, case, record_property):
    _require(sim)
    changes, name = ODD_SIZES[case]
    config = OrbConfig(**changes)
    _run(sim, f"odd-{case}", config, [name], [make_frame(name, config)], record_property)


#: Back-pressure runs: random pauses of cocotbext-axi's source and sink (pause generators),
#: or the lean driver's and monitor's own random gaps.
BACKPRESSURE = {
    "icarus": {"frames": ["noise"], "valid_duty": 0.7, "ready_duty": 0.3},
    # At 4 % ready, a band of the lattice (512 records) drains more slowly than the next band
    # fills, so the core must also stall its input.
    "verilator": {"frames": ["lattice", "noise", "camera"], "valid_duty": 0.7, "ready_duty": 0.04},
}


@pytest.mark.parametrize("sim, driver",
                         [("verilator", "axi"), ("verilator", "lean"),
                          pytest.param("icarus", "axi", marks=pytest.mark.slow)],
                         ids=["verilator-backpressure-axi", "verilator-backpressure-lean",
                              "icarus-backpressure-axi"])
def test_core_backpressure(sim, driver, record_property):
    """Random ``tvalid`` gaps and ``tready`` backpressure lose, duplicate or reorder no record."""
    _require(sim)
    config = _config(sim, "defaults")
    spec = BACKPRESSURE[sim]
    frames = [make_frame(n, config, seed=10 + k) for k, n in enumerate(spec["frames"])]
    done = _run(sim, "defaults", config, spec["frames"], frames, record_property, driver=driver,
                valid_duty=spec["valid_duty"], ready_duty=spec["ready_duty"], seed=3)
    if sim == "verilator":
        # The output backpressure stalled the input (beyond the tvalid gaps).
        pixels = sum(f.size for f in frames)
        assert done.metrics["cycles"] > 1.1 * pixels / spec["valid_duty"]


@pytest.mark.slow
def test_core_icarus_unpruned(record_property):
    """Icarus on the generator's Verilog exactly as written (with the unread debug copies of
    view fields that :func:`orbacc.sim.generate.ip.clean_verilog` drops): three to five times slower
    (about 100 s for this frame)."""
    _require("icarus")
    config = _config("icarus", "defaults")
    _run("icarus", "unpruned", config, ["camera"], [make_frame("camera", config)],
         record_property, icarus_prune=False)


# -- the backend and its helpers --------------------------------------------------------------

@pytest.mark.parametrize("config_name", ["defaults", "lanes8"])
def test_cli_detect_verilator_equals_model(tmp_path, monkeypatch, capsys, config_name):
    """``orbacc detect --backend verilator`` writes the model's keypoints and footer (also at
    eight pixels per clock)."""
    import json

    from orbacc.sim import cli

    _require("verilator")
    config = _config("verilator", config_name)
    image = tmp_path / "camera.png"
    cv2.imwrite(str(image), make_frame("camera", config))
    # The build of test_core_matches_model[verilator-<config>] (warm when that ran first).
    monkeypatch.setattr(backends, "core_build_dir",
                        lambda config, sim: BUILD_ROOT / f"top-{config_name}-{sim}")
    size = ["--set", f"width={config.width}", f"height={config.height}",
            f"pixels_per_clock={config.pixels_per_clock}"]
    out = {}
    for backend in ("verilator", "model"):
        out[backend] = tmp_path / f"{backend}.json"
        assert cli.main(["detect", str(image), "--backend", backend, *size,
                         "--json", str(out[backend])]) == 0
    rtl, model = (json.loads(out[b].read_text()) for b in ("verilator", "model"))
    assert rtl["keypoints"] == model["keypoints"] and rtl["footer"] == model["footer"]
    assert rtl["config"] == model["config"] and rtl["image"] == model["image"]
    assert (rtl["extras"]["simulation"]["cycles"]
            >= config.width * config.height // config.pixels_per_clock)


def test_cli_build_failure_is_one_line(tmp_path, monkeypatch, capsys):
    from orbacc.sim import cli
    from orbacc.sim.simulate import runner

    _require("icarus")

    def broken(*args, **kwargs):
        raise runner.SimulatorBuildError("icarus build of orbacc_top in /x failed (status 1); "
                                         "end of /x/build.log:\nfoo.v:3: syntax error\nI give up.")

    monkeypatch.setattr(runner, "run_cocotb", broken)
    monkeypatch.setattr(backends, "prepare_core", lambda *a, **k: (tmp_path / "x.v", 0.0))
    monkeypatch.setattr(backends, "core_build_dir", lambda config, sim: tmp_path / "build")
    config = _config("icarus", "defaults")
    image = tmp_path / "flat.png"
    cv2.imwrite(str(image), np.zeros((config.height, config.width), np.uint8))
    status = cli.main(["detect", str(image), "--backend", "icarus", "--set", "width=64",
                       "height=64", "border=21", "cell_size=16",
                       "--json", str(tmp_path / "o.json")])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1
    assert err[0].startswith("orbacc: error: backend icarus: "
                             "the simulator could not build the core")
    assert "syntax error" in err[0] and "build.log" in err[0]
