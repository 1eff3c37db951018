"""``orbacc.sim.report``: the results report from a sweep folder (hand-built rows)."""

import json

import pytest

from orbacc.model import OrbConfig
from orbacc.sim import report, sweep

BASE = OrbConfig(width=160, height=120, border=21, cell_size=16)


def _row(bins, lut, dg, rot):
    row = {**BASE.to_dict(), "angle_bins": bins, "lut": lut, "ff": 1000, "carry": 10,
           "lutram": 0, "bram": 4.5, "dsp": 0, "memory_bits": 1, "bram_bits": 1,
           "rot_err_mean": rot, "dg_err_mean": dg, "error": None}
    for t in (10.0,):
        row[sweep.theta_column(t)], row[sweep.dg_column(t)] = rot, dg
    return row


def _sweep_dir(tmp_path, rows):
    d = tmp_path / "sw"
    d.mkdir()
    doc = {"parameters": {"base": BASE.to_dict(), "vary": [["angle_bins", [r["angle_bins"]
                                                                           for r in rows]]],
                          "images": ["skimage:camera"], "thetas": [10.0], "synth": "xilinx",
                          "fit": "centre crop"},
           "rows": rows, "failed": []}
    (d / "sweep.json").write_text(json.dumps(doc))
    (d / "pareto.png").write_bytes(b"\x89PNG\r\n\x1a\nfake")
    return d


def test_report_tables_and_recommendation(tmp_path):
    # Within seed 001's 35,059 LUT, 30 bins is the most accurate; 72 bins is within one point
    # of the best (360) and the cheapest such; 64 bins is dominated by 72 (dearer and worse).
    rows = [_row(18, 30000, 0.10, 0.21), _row(30, 31000, 0.04, 0.18),
            _row(64, 41000, 0.030, 0.18), _row(72, 40000, 0.025, 0.18),
            _row(360, 90000, 0.020, 0.18)]
    out = report.write_report(_sweep_dir(tmp_path, rows), tmp_path / "docs" / "results.md")
    text = out.read_text()
    assert "| 20° | 18 | 70.2 % | 10.0 % | 21.0 % |" in text
    assert "| 1° | 360 | 0.4 % | 2.0 % | 18.0 % |" in text
    assert "It picks **angle_bins=30** (31,000 LUT" in text
    assert "would pick angle_bins=72 (40,000 LUT" in text and "9,000 more LUT" in text
    front = text.split("Pareto front")[1].split("\n")[0]
    assert "angle_bins=64" not in front and "angle_bins=30" in front
    assert "35,059 LUT" in text
    assert (tmp_path / "docs" / "results" / "pareto.png").exists()
    assert "continuous (float reference)" in text


def test_report_rejects_a_missing_or_empty_sweep(tmp_path):
    with pytest.raises(ValueError, match="cannot read"):
        report.write_report(tmp_path / "nothing", tmp_path / "r.md")
    bad = _row(18, 1, 0.1, 0.1)
    bad["error"] = "boom"
    with pytest.raises(ValueError, match="no successful point"):
        report.write_report(_sweep_dir(tmp_path, [bad]), tmp_path / "r.md")
