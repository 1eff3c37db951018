"""``orbacc sweep`` and ``orbacc synth`` through the command line: results and one-line errors."""

import csv

import pytest

from orbacc.sim.cli import main

SMALL = ["--set", "width=160", "height=120", "border=21", "cell_size=16"]


def test_sweep_command_writes_rows_and_plot(tmp_path, capsys):
    out = tmp_path / "sw"
    assert main(["sweep", "--vary", "angle_bins=8,64", "--images", "skimage:camera",
                 "--thetas", "10", "--workers", "1", "--no-progress", *SMALL, "-o", str(out)]) == 0
    with (out / "sweep.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [r["angle_bins"] for r in rows] == ["8", "64"]
    assert all(r["width"] == "160" and r["cell_size"] == "16" for r in rows)
    # 8 bins steer each descriptor up to 22.5 degrees off: more wrong matches than 64 bins.
    assert float(rows[0]["dg_err_10"]) > float(rows[1]["dg_err_10"])
    assert (out / "error_vs_bins.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "metrics_vs_angle_bins.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = capsys.readouterr().out
    assert "angle_bins" in table and "2 points (0 cached, 0 failed)" in table
    # Resumed: nothing is evaluated again.
    assert main(["sweep", "--vary", "angle_bins=8,64", "--images", "skimage:camera",
                 "--thetas", "10", "--workers", "1", "--no-progress", *SMALL, "-o", str(out)]) == 0
    assert "2 points (2 cached, 0 failed)" in capsys.readouterr().out


def test_sweep_of_the_gaussian_q_plots_the_descriptor_distance(tmp_path, capsys):
    """q = 6 quantises OpenCV's kernel coarsely, q = 16 finely: fewer bits differ from cv2.ORB."""
    out = tmp_path / "g"
    assert main(["sweep", "--vary", "gaussian=6,16", "--images", "skimage:camera",
                 "--thetas", "10", "--workers", "1", "--no-progress", *SMALL, "-o", str(out)]) == 0
    with (out / "sweep.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [r["gaussian"] for r in rows] == ["6", "16"]
    assert float(rows[0]["desc_dist"]) > 1.0 > 0.1 > float(rows[1]["desc_dist"])
    assert (out / "metrics_vs_gaussian.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    err = capsys.readouterr().err
    assert "error_vs_bins.png skipped: angle_bins is not varied" in err


def test_sweep_scales_columns_and_none(tmp_path, capsys):
    """--scales picks the scale protocol's factors; --scales none leaves it out."""
    out = tmp_path / "s"
    assert main(["sweep", "--vary", "levels=1,2", "--images", "skimage:camera", "--thetas", "10",
                 "--scales", "0.7", "1.4", "--workers", "1", "--no-progress", *SMALL,
                 "-o", str(out)]) == 0
    with (out / "sweep.csv").open() as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        for c in ("scale_err_0.7", "cv2_scale_err_1.4", "scale_rep_mean", "cv2_scale_rep_0.7"):
            assert 0.0 <= float(r[c]) <= 1.0, (c, r[c])
        assert "scale_err_0.5" not in r
    assert (out / "scale.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "scale_err_mean" in capsys.readouterr().out
    none = tmp_path / "n"
    assert main(["sweep", "--vary", "angle_bins=8,16", "--images", "skimage:camera",
                 "--thetas", "10", "--scales", "none", "--workers", "1", "--no-progress",
                 *SMALL, "-o", str(none)]) == 0
    with (none / "sweep.csv").open() as f:
        header = next(csv.reader(f))
    assert not any(c.startswith(("scale_rep", "scale_err", "cv2_")) for c in header)
    assert not (none / "scale.png").exists()
    assert "scale.png skipped: no scale protocol (--scales none)" in capsys.readouterr().err


@pytest.mark.parametrize("command, message", [
    (["sweep", "--vary", "foo=1,2", "-o", "OUT"], "unknown field 'foo'"),
    (["sweep", "--vary", "angle_bins=8,1000", "-o", "OUT"], "angle_bins must be"),
    (["sweep", "--vary", "angle_bins=8", "--images", "skimage:nope", "-o", "OUT"], "nope"),
    (["synth", "--target", "ecp5", "--set", "gaussian=float"], "floating-point reference"),
    (["sweep", "--vary", "angle_bins=8", "--scales", "0", "2", "-o", "OUT"],
     "--scales must be positive finite numbers, not '0'"),
    (["sweep", "--vary", "angle_bins=8", "--scales", "2", "none", "-o", "OUT"],
     "--scales must be positive numbers (or none alone), not 'none'"),
])
def test_bad_input_is_one_line(tmp_path, capsys, command, message):
    command = [str(tmp_path / "o") if c == "OUT" else c for c in command]
    assert main(command) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("orbacc") and message in err[0], err
