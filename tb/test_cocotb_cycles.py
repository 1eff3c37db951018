"""Cycle equality of the generated core with :mod:`orbacc.model.cycles`, in cocotb on Verilator
and Icarus.

The cocotb test ``test_core_cycles`` (``sim/simulate/cocotb_core.py``) drives the input with the model's
source rule and the output's ``tready`` with the same seeded pattern, records the cycle of every
accepted input beat, every output beat and every stall and reads the peak occupancies from the
``status`` port; it fails, naming the first difference, unless all of them equal
:func:`orbacc.model.cycles.simulate`. Here the timeline it wrote is compared once more, and
``orbacc cycles`` must write the same file from the RTL as from the model.

The runs reuse the builds of ``test_cocotb_top.py`` (``sim_build/top-<config>-<sim>``): only
the Python test module differs, so nothing is rebuilt when those ran first.
"""

import json

import cv2
import pytest

from orbacc.model import OrbConfig, cycles, video
from orbacc.sim.simulate import backends
from test_cocotb_top import BUILD_ROOT, CONFIGS, SIZES, make_frame


def _require(sim):
    found, reason = backends.simulator_available(sim)
    if not found:
        pytest.skip(reason)


def _stream(config, names, seed=0):
    return [b for k, n in enumerate(names)
            for b in video.beats_of(make_frame(n, config, seed + k), config.pixels_per_clock)]


def _compare(sim, config_name, beats, valid, ready):
    config = OrbConfig(**{**SIZES[sim], **CONFIGS[config_name]})
    want = cycles.simulate(beats, config, valid, ready)
    got = backends.run_cycles(beats, config, sim, valid, ready,
                              build_dir=BUILD_ROOT / f"top-{config_name}-{sim}")
    assert cycles.first_difference(want, got) is None
    assert (got.inputs, got.outputs, got.stalls, got.peaks) == \
        (want.inputs, want.outputs, want.stalls, want.peaks)
    return want


#: (config, frames, valid duty, ready duty) on Verilator (160 x 120).
VERILATOR_CASES = {
    "free": ("defaults", ["camera", "astronaut"], 1.0, 1.0),
    "valid-gaps": ("defaults", ["coffee", "lattice"], 0.6, 1.0),
    "backpressure": ("defaults", ["lattice", "camera"], 1.0, 0.2),
    # At 4 % ready the lattice's records (the densest frame NMS allows) leave more slowly
    # than the engines describe them: the output queue's reservations hold the input.
    "both-reserve-stall": ("defaults", ["lattice", "noise"], 0.7, 0.04),
    "rows": ("cells0", ["noise", "astronaut"], 0.9, 0.05),
    # Two pixels per clock: the densest frame, both gaps, the output's reservations.
    "lanes2": ("lanes2", ["lattice", "noise"], 0.7, 0.04),
    # Four and eight: the lattice puts two and three keypoints in a beat, which start one a
    # cycle while the stream waits; starts while the input starves.
    "lanes4": ("lanes4", ["lattice", "noise"], 0.7, 0.04),
    "lanes8": ("lanes8", ["lattice", "noise"], 0.7, 0.04),
    # Three levels: the resizers, the pixel and record queues, the merge; the densest frame
    # with the output held back, so that the merge's waits and the queues reach the input.
    "levels3": ("levels3", ["lattice"], 0.8, 0.05),
}


@pytest.mark.parametrize("case", list(VERILATOR_CASES))
def test_verilator_cycles_equal_model(case):
    _require("verilator")
    config_name, names, vd, rd = VERILATOR_CASES[case]
    config = OrbConfig(**{**SIZES["verilator"], **CONFIGS[config_name]})
    want = _compare("verilator", config_name, _stream(config, names),
                    cycles.duty(vd, 21), cycles.duty(rd, 22))
    if case == "free":
        # Free running, the input waits only for descriptor engines: with 32 of them (none
        # ever busy at a start on these frames) no pixel of the first frame is refused.
        wide = cycles.simulate(_stream(config, names), config.replace(engines=32))
        assert not any(c for c in wide.stalls if c < config.width * config.height)
    if case == "both-reserve-stall":
        # Stalls beyond the flush cycles: the output's backpressure reached the input.
        assert len(want.stalls) > 2 * (cycles.pipeline_timing(config)["flush"] + 1) + 1000


def test_verilator_cycles_malformed_stream():
    """Short line, stray beats, an early start of frame, then a good frame: the same cycles."""
    _require("verilator")
    config = OrbConfig(**SIZES["verilator"])
    w = config.width
    good = video.beats_of(make_frame("camera", config))
    short = video.beats_of(make_frame("noise", config))
    short = short[:30 * w + 5] + [(1, 0, 1)] + short[30 * w + 6:]
    beats = good + short + [(3, 0, 0)] * 7 + good[:2000] + video.beats_of(make_frame("lattice",
                                                                                     config))
    want = _compare("verilator", "defaults", beats, cycles.duty(0.8, 3), cycles.duty(0.1, 4))
    assert sum(f for _, f in want.outputs) == 4


def test_verilator_explicit_sequences():
    """Explicit tvalid/tready sequences (not seeded duty cycles)."""
    _require("verilator")
    config = OrbConfig(**SIZES["verilator"])
    valid = cycles.Sequence([k % 3 != 2 for k in range(30000)])
    ready = cycles.Sequence([k % 7 == 0 for k in range(40000)], then=True)
    _compare("verilator", "defaults", _stream(config, ["lattice"]), valid, ready)


@pytest.mark.parametrize("config_name", ["defaults", "lanes2",
                                         pytest.param("lanes4", marks=pytest.mark.slow),
                                         pytest.param("lanes8", marks=pytest.mark.slow),
                                         pytest.param("levels2", marks=pytest.mark.slow)])
def test_icarus_cycles_equal_model(config_name):
    """Both gaps at once on the densest frame (64 x 64: Icarus runs the core at a few hundred
    cycles/s, so photographs are in the slow cases), at one and two pixels per clock (four
    and eight, minutes each there, with -m slow; Verilator and amaranth.sim hold them in the
    default suite)."""
    _require("icarus")
    config = OrbConfig(**{**SIZES["icarus"], **CONFIGS[config_name]})
    _compare("icarus", config_name, _stream(config, ["lattice"]),
             cycles.duty(0.7, 5), cycles.duty(0.3, 6))


@pytest.mark.slow
@pytest.mark.parametrize("case", ["free", "backpressure", "both"])
def test_icarus_cycles_photographs(case):
    _require("icarus")
    config = OrbConfig(**SIZES["icarus"])
    vd, rd = {"free": (1.0, 1.0), "backpressure": (1.0, 0.1), "both": (0.7, 0.3)}[case]
    _compare("icarus", "defaults", _stream(config, ["camera", "astronaut"]),
             cycles.duty(vd, 7), cycles.duty(rd, 8))


@pytest.mark.parametrize("sim, lanes", [
    ("verilator", 1), ("verilator", 2), ("verilator", 4), ("verilator", 8),
    pytest.param("icarus", 1, marks=pytest.mark.slow)])
def test_cli_cycles_rtl_writes_the_models_file(tmp_path, monkeypatch, sim, lanes):
    """``orbacc cycles --backend verilator|icarus`` and ``--backend model``: byte-identical
    JSON, at 1, 2, 4 and 8 pixels per clock on Verilator."""
    from orbacc.sim import cli

    _require(sim)
    fields = {**SIZES[sim], "pixels_per_clock": lanes}
    config = OrbConfig(**fields)
    image = tmp_path / "lattice.png"
    cv2.imwrite(str(image), make_frame("lattice", config))
    name = "defaults" if lanes == 1 else f"lanes{lanes}"
    monkeypatch.setattr(backends, "core_build_dir",
                        lambda config, sim: BUILD_ROOT / f"top-{name}-{sim}")
    args = [str(image), "--set", *(f"{k}={v}" for k, v in fields.items()),
            "--valid-duty", "0.9", "--valid-seed", "4", "--ready-duty", "0.3", "--ready-seed",
            "5", "--frames", "2"]
    out = {}
    for backend in (sim, "model"):
        out[backend] = tmp_path / f"{backend}.json"
        assert cli.main(["cycles", *args, "--backend", backend, "--json", str(out[backend])]) == 0
    assert out[sim].read_bytes() == out["model"].read_bytes()
    doc = json.loads(out["model"].read_text())
    assert sum(o["footer"] for o in doc["outputs"]) == 2 and doc["totals"]["stall_cycles"] > 0
