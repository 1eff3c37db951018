"""``orbacc cycles`` with the model backend: schema, patterns, bad input."""

import json

import cv2
import pytest

from orbacc.model import OrbConfig, cycles, video
from orbacc.sim.cli import main
from orbacc.sim.images import load_image

W, H = 192, 128
SIZE = ["--set", f"width={W}", f"height={H}"]


def _image(tmp_path):
    """A crop of the camera photograph (the Python cycle model runs ~100k cycles/s)."""
    path = tmp_path / "camera.png"
    if not path.exists():
        cv2.imwrite(str(path), load_image("skimage:camera")[0][150:150 + H, 200:200 + W])
    return path


def _run(tmp_path, *extra):
    out = tmp_path / "c.json"
    assert main(["cycles", str(_image(tmp_path)), "--backend", "model", *SIZE, *extra,
                 "--json", str(out)]) == 0
    return json.loads(out.read_text())


def test_cycles_json(tmp_path):
    doc = _run(tmp_path, "--ready-duty", "0.5", "--ready-seed", "3")
    img, _ = load_image(str(_image(tmp_path)))
    config = OrbConfig(width=W, height=H)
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
    assert doc["totals"]["input_beats"] == 2 * W * H
    assert all(c > W * H / 0.8 * 0.95 for c in doc["totals"]["cycles_per_frame"])


@pytest.mark.parametrize("bad", [["--valid-duty", "0"], ["--ready-duty", "1.5"],
                                 ["--ready-duty", "x"], ["--frames", "0"],
                                 ["--set", "angle_bins=none"], ["--valid-seed", "-1"]])
def test_cycles_bad_input(tmp_path, capsys, bad):
    assert main(["cycles", str(_image(tmp_path)), "--backend", "model", *SIZE, *bad,
                 "--json", str(tmp_path / "c.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("orbacc: error: ") or "usage" in err[0]
