"""``orbacc cycles`` with the model backend: schema, patterns, bad input."""

import json

import pytest

from orbacc.model import OrbConfig, cycles, video
from orbacc.sim.cli import main
from orbacc.sim.images import load_image

SIZE = ["--set", "width=512", "height=512"]


def _run(tmp_path, *extra):
    out = tmp_path / "c.json"
    assert main(["cycles", "skimage:camera", "--backend", "model", *SIZE, *extra,
                 "--json", str(out)]) == 0
    return json.loads(out.read_text())


def test_cycles_json(tmp_path):
    doc = _run(tmp_path, "--ready-duty", "0.5", "--ready-seed", "3")
    img, _ = load_image("skimage:camera")
    config = OrbConfig(width=512, height=512)
    want = cycles.simulate(video.beats_of(img), config, ready=cycles.duty(0.5, 3))
    assert [(o["cycle"], o["footer"]) for o in doc["outputs"]] == want.outputs
    assert doc["totals"]["stall_cycles"] == len(want.stalls)
    assert doc["totals"]["cycles"] == want.cycles == doc["outputs"][-1]["cycle"] + 1
    assert doc["peaks"] == want.peaks
    assert doc["patterns"]["ready"] == {"duty": 0.5, "seed": 3}
    assert doc["totals"]["latency"][0] == doc["outputs"][-1]["cycle"] - doc["totals"]["last_input"]


def test_two_frames_and_valid_gaps(tmp_path):
    doc = _run(tmp_path, "--frames", "2", "--valid-duty", "0.8")
    assert sum(o["footer"] for o in doc["outputs"]) == 2
    assert doc["totals"]["input_beats"] == 2 * 512 * 512
    assert all(c > 512 * 512 for c in doc["totals"]["cycles_per_frame"])


@pytest.mark.parametrize("bad", [["--valid-duty", "0"], ["--ready-duty", "1.5"],
                                 ["--ready-duty", "x"], ["--frames", "0"],
                                 ["--set", "angle_bins=none"]])
def test_cycles_bad_input(tmp_path, capsys, bad):
    assert main(["cycles", "skimage:camera", "--backend", "model", *SIZE, *bad,
                 "--json", str(tmp_path / "c.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("orbacc: error: ") or "usage" in err[0]
