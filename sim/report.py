"""The results report (``docs/results.md`` and its plots) from the folder of a sweep.

    orbacc sweep --vary angle_bins=18,30,32,64,72,360 --synth xilinx -o out/results \
        --report docs/results.md
    python -m orbacc.sim.report out/results [-o docs/results.md] [--ecp5]

The report puts seed 002's Table III (matching error against angle discretisation) beside
orbacc's figures on the same protocol, the floating-point reference's row (computed here with
the same metrics), the resources of every point against seed 001's, the Pareto front and the
configuration it recommends (rule below). With ``--ecp5`` the recommended configuration is also
placed and routed on an LFE5UM-85F for its Fmax (``orbacc.sim.synth``, cached).
"""

import argparse
import dataclasses
import json
import math
import shutil
import sys
from pathlib import Path

from orbacc.model import OrbConfig, metrics, reference
from orbacc.sim import sweep
from orbacc.sim.images import load_image

#: Seed 002, Table III: angle discretisation (degrees) -> (max distance, total, matched, error).
TABLE_III = {20: (76, 500, 149, 0.702), 12: (60, 500, 278, 0.444), 5: (5, 500, 493, 0.014),
             1: (4, 500, 498, 0.004)}

#: Seed 001 (KR260, four pyramid levels at 640 x 480).
SEED_001 = {"lut": 35059, "ff": 28214, "dsp": 1, "bram_bits": 2.1e6}

#: A point is "as accurate" as the best when its descriptor-only error is within this many
#: percentage points of the smallest one.
SLACK = 0.01

PLOTS = ("error_vs_bins.png", "resources_vs_bins.png", "pareto.png")


def pct(x):
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f} %"


def num(x, digits=0):
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    return f"{x:,.{digits}f}"


def float_reference_row(doc):
    """The metrics of the floating-point reference (continuous angles, float blur) on the
    sweep's images and angles: the row no discretisation can beat."""
    p = doc["parameters"]
    base = OrbConfig.from_dict(p["base"])
    config = dataclasses.replace(base, angle_bins=None, gaussian="float")
    images = [sweep.fit_image(load_image(s)[0], base.width, base.height) for s in p["images"]]
    row = {}
    for theta in p["thetas"]:
        rot = [metrics.rotation_error(i, config, theta, extract=reference.extract)["error"]
               for i in images]
        dg = [metrics.descriptor_rotation_error(i, config, theta, extract=reference.extract)
              ["error"] for i in images]
        row[sweep.theta_column(theta)] = sum(rot) / len(rot)
        row[sweep.dg_column(theta)] = sum(dg) / len(dg)
    row["rot_err_mean"] = sum(row[sweep.theta_column(t)] for t in p["thetas"]) / len(p["thetas"])
    row["dg_err_mean"] = sum(row[sweep.dg_column(t)] for t in p["thetas"]) / len(p["thetas"])
    return row


def recommend(rows, lut, budget=SEED_001["lut"]):
    """Pick from the LUT / descriptor-error Pareto front.

    Returns ``(choice, slack_choice, front)``: ``choice`` is the most accurate point of the
    front within ``budget`` LUTs (seed 001's, the cheapest complete published ORB core: the
    project's aim is to beat it), or the cheapest point when none fits; ``slack_choice`` is the
    cheapest point whose error is within :data:`SLACK` of the best point's (what accuracy alone
    would pick).
    """
    placed = [r for r in rows if r.get(lut) is not None and r.get("dg_err_mean") is not None]
    if not placed:
        return None, None, []
    front = sweep.pareto_front(placed, x=lut, y="dg_err_mean")
    best = min(r["dg_err_mean"] for r in placed)
    slack_choice = min((r for r in front if r["dg_err_mean"] <= best + SLACK),
                       key=lambda r: r[lut])
    fits = [r for r in front if r[lut] <= budget]
    choice = (min(fits, key=lambda r: (r["dg_err_mean"], r[lut])) if fits
              else min(front, key=lambda r: r[lut]))
    return choice, slack_choice, front


def _monotony(rows, lut):
    """A sentence on the largest inversion of LUTs against the bin count, if any."""
    pts = sorted((r["angle_bins"], r[lut]) for r in rows
                 if isinstance(r.get("angle_bins"), int) and r.get(lut))
    worst = max(((a, b) for i, a in enumerate(pts) for b in pts[i + 1:] if b[1] < a[1]),
                key=lambda ab: ab[0][1] / ab[1][1], default=None)
    if worst is None:
        return " The LUT count grows with the bin count."
    (b1, l1), (b2, l2) = worst
    return (f" The LUT count is not monotonic in the bin count: {b1} bins cost "
            f"{100 * (l1 / l2 - 1):.0f} % more than {b2} (quarter-turn symmetry of the "
            "rotation table, used when the bin count is a multiple of 4 and it is exact, "
            "shares the BRIEF multiplexers; see `hw/brief.py`).")


def _ecp5_line(config):
    """The ECP5 figures of the base configuration, from the synthesis cache only."""
    from orbacc.sim import synth
    try:
        rep = synth.cached_result(config, "ecp5") or synth.cached_result(config, "ecp5",
                                                                         pnr=False)
    except (synth.SynthError, ValueError, TypeError):
        rep = None                      # no tools (no key can be made), or no core to build
    if rep is None:
        return ("ECP5 figures of the base configuration are not in the synthesis cache "
                "(`orbacc synth --target ecp5` places and routes it); the measured ones and the "
                "per-stage Fmax are in [synthesis.md](synthesis.md).")
    fmax = (f"Fmax **{rep['fmax_mhz']:.1f} MHz** after place and route "
            f"(critical path {rep['critical_path']['delay_ns']:.1f} ns, "
            f"{rep['critical_path']['logic_steps']} logic steps, from "
            f"`{rep['critical_path']['from']}` to `{rep['critical_path']['to']}`)"
            if rep.get("fmax_mhz") else "not placed and routed (no Fmax)")
    return (f"ECP5 (LFE5UM-85F, Yosys `synth_ecp5` and nextpnr-ecp5, base configuration): "
            f"{rep['lut4']:,} LUT4 ({100 * rep['lut4'] / 83640:.0f} % of 83,640), "
            f"{rep['ff']:,} FF, {rep['ebr']} EBR, {rep['dsp']} DSP; {fmax}. Per-stage figures: "
            "[synthesis.md](synthesis.md).")


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m orbacc.sim.report",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("sweep_dir", type=Path)
    ap.add_argument("-o", "--output", type=Path, default=Path("docs/results.md"))
    ap.add_argument("--ecp5", action="store_true",
                    help="also place and route the recommended configuration on ECP5 (Fmax)")
    args = ap.parse_args(argv)
    try:
        path = write_report(args.sweep_dir, args.output, ecp5=args.ecp5)
    except ValueError as e:
        print(f"orbacc report: error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {path} and its plots in {path.parent / 'results'}")
    return 0


def write_report(sweep_dir, output, *, ecp5=False, command=None):
    """Write the report of the sweep in ``sweep_dir`` to ``output`` (Markdown), copying the
    plots into ``output``'s folder, under ``results/``. Returns ``output`` as a Path.

    Raises ValueError (one line) when the sweep cannot be read or has no successful point.
    """
    sweep_dir, output = Path(sweep_dir), Path(output)
    args = argparse.Namespace(sweep_dir=sweep_dir, output=output, ecp5=ecp5)
    try:
        doc = json.loads((args.sweep_dir / "sweep.json").read_text())
    except (OSError, ValueError) as e:
        raise ValueError(f"cannot read {args.sweep_dir / 'sweep.json'}: {e}") from None
    p = doc["parameters"]
    rows = [r for r in doc["rows"] if not r.get("error")]
    if not rows:
        raise ValueError(f"the sweep in {sweep_dir} has no successful point")
    target = p.get("synth")
    lut = {"xilinx": "lut", "ecp5": "lut4"}.get(target)
    thetas = p["thetas"]
    ref = float_reference_row(doc)
    figures = args.output.parent / "results"
    figures.mkdir(parents=True, exist_ok=True)
    shown = []
    for name in PLOTS:
        if (args.sweep_dir / name).exists():
            shutil.copyfile(args.sweep_dir / name, figures / name)
            shown.append(name)

    varied = [v[0] for v in p["vary"]]
    command = command or ("orbacc sweep " + " ".join(
        f"--vary {n}={','.join('none' if x is None else str(x).lower() for x in vs)}"
        for n, vs in p["vary"]) + (f" --synth {target}" if target else "")
        + " --images " + " ".join(p["images"])
        + " --thetas " + " ".join(f"{t:g}" for t in thetas) + f" -o {args.sweep_dir}"
        + f" --report {args.output}")
    out = ["# Results: accuracy against cost", "",
           "Produced by (2 cores; the synthesis of each point dominates, see "
           "[synthesis.md](synthesis.md)):", "", "```sh", command, "```", "",
           f"Base configuration: the defaults ({p['base']['width']}×{p['base']['height']}), "
           f"varying {', '.join(varied)}. Images: {', '.join(p['images'])}, fitted to the "
           f"frame ({p['fit']}). Rotations θ: {', '.join(f'{t:g}°' for t in thetas)}. "
           "Metric definitions: `orbacc.model.metrics` (docstrings).", ""]

    out += ["## Rotation matching error against angle discretisation (seed 002, Table III)", "",
            "Two readings of the protocol, both with the 500 strongest keypoints, "
            "nearest-Hamming matches and 3 px:", "",
            "- *detected again* (`rotation_error`, the issue's protocol): keypoints are "
            "detected in the photograph and in its rotated copy; the error includes the "
            "keypoints FAST and NMS do not find again at the rotated position, which no "
            "descriptor can match.",
            "- *descriptors alone* (`descriptor_rotation_error`): the keypoints of the "
            "photograph are carried to the rotated copy by the true rotation and described "
            "there; seed 002 evaluates its descriptor generator (\"DG accuracy\") this way.",
            "", "| discretisation | angle_bins | seed 002 error | orbacc, descriptors alone "
            "| orbacc, detected again |", "|---|---|---|---|---|"]
    by_bins = {r["angle_bins"]: r for r in rows}
    for deg, (_, _, _, err) in TABLE_III.items():
        r = by_bins.get(360 // deg)
        out.append(f"| {deg}° | {360 // deg} | {pct(err)} | "
                   f"{pct(r and r['dg_err_mean'])} | {pct(r and r['rot_err_mean'])} |")
    out.append(f"| continuous (float reference) | – | – | {pct(ref['dg_err_mean'])} | "
               f"{pct(ref['rot_err_mean'])} |")
    out += ["", "Per θ (descriptors alone / detected again):", "",
            "| angle_bins | " + " | ".join(f"θ={t:g}°" for t in thetas) + " |",
            "|---" * (len(thetas) + 1) + "|"]
    for r in sorted(rows, key=lambda r: (r["angle_bins"] or 0)):
        out.append(f"| {r['angle_bins']} | " + " | ".join(
            f"{pct(r[sweep.dg_column(t)])} / {pct(r[sweep.theta_column(t)])}" for t in thetas)
            + " |")
    out.append("| float | " + " | ".join(
        f"{pct(ref[sweep.dg_column(t)])} / {pct(ref[sweep.theta_column(t)])}" for t in thetas)
        + " |")
    out += ["", "Seed 002 does not state θ; its error falls from 70 % to 0.4 % between 20° and "
            "1° bins. Here the descriptor-only error also falls with finer bins, but from a much "
            "lower start: a bin of 360/B degrees steers each pattern at most half a bin off, and "
            "the rotation-table descriptors equal `cv2.ORB`'s at the bin angle. With 18 bins "
            "and θ a multiple of 20° every keypoint moves by whole bins, so the error depends "
            "on θ modulo the bin width (hence several θ).", ""]
    if "error_vs_bins.png" in shown:
        out += ["![rotation error against angle bins](results/error_vs_bins.png)", ""]

    out += ["## Resources", ""]
    if target is None:
        out += ["The sweep ran without `--synth`.", ""]
    else:
        cols = sweep.RESOURCE_COLUMNS[target]
        cols = [c for c in cols if c not in ("synth_seconds",)]
        out += [f"Target: {target}" + (" (Yosys `synth_xilinx -family xcup`, mapping only; "
                                       "BRAM in RAMB36 equivalents)" if target == "xilinx"
                                       else " (Yosys `synth_ecp5` and nextpnr-ecp5)") + ".", "",
                "| " + " | ".join(varied + cols + ["dg_err_mean"]) + " |",
                "|---" * (len(varied) + len(cols) + 1) + "|"]
        for r in sorted(rows, key=lambda r: [str(r[n]) if not isinstance(r[n], int) else
                                             f"{r[n]:08d}" for n in varied]):
            out.append("| " + " | ".join([str(r[n]) for n in varied]
                                         + [num(r.get(c), 1 if c in ("bram", "fmax_mhz") else 0)
                                            for c in cols] + [pct(r["dg_err_mean"])]) + " |")
        spent = [r.get("synth_seconds") for r in rows if r.get("synth_seconds")]
        bits = [r["bram_bits"] for r in rows if r.get("bram_bits")]
        out += ["", f"Seed 001 (four pyramid levels at 640×480, KR260): {SEED_001['lut']:,} LUT, "
                f"{SEED_001['ff']:,} FF, {SEED_001['dsp']} DSP, 2.1 Mb BRAM. orbacc's core is one "
                "level; it uses no DSP (shift-add blur, CORDIC)"
                + (f" and {min(bits) / 1e6:.2f}–{max(bits) / 1e6:.2f} Mb of block RAM (line "
                   "buffers, band buffers, queues)" if bits else "") + "."
                + _monotony(rows, lut), ""]
        out += [_ecp5_line(OrbConfig.from_dict(p["base"])), ""]
        if spent:
            out += ["Synthesis time per point (as cached): "
                    + ", ".join(f"{r['angle_bins'] if 'angle_bins' in r else '?'}: "
                                f"{r['synth_seconds']:.0f} s" for r in rows
                                if r.get("synth_seconds"))
                    + f"; {sum(spent) / 60:.1f} min in all, about {sum(spent) / 120:.0f} min "
                    "of wall time on 2 workers.", ""]
        for name in ("resources_vs_bins.png", "pareto.png"):
            if name in shown:
                out += [f"![{name[:-4]}](results/{name})", ""]
        choice, slack_choice, front = recommend(rows, lut)
        if choice is not None:
            def name(r):
                return ", ".join(f"{n}={r[n]}" for n in varied)

            def figures(r):
                return (f"{num(r[lut])} LUT, {pct(r['dg_err_mean'])} descriptor-only, "
                        f"{pct(r['rot_err_mean'])} detected again")

            out += ["## Recommendation", "",
                    "Pareto front (LUT against descriptor-only error): " + ", ".join(
                        f"{name(r)} ({num(r[lut])} LUT, {pct(r['dg_err_mean'])})"
                        for r in front) + ".", "",
                    f"Rule: the most accurate point of the front within seed 001's "
                    f"{SEED_001['lut']:,} LUT (the cheapest complete ORB core published; "
                    f"orbacc aims below it). It picks **{name(choice)}** ({figures(choice)}).",
                    "",
                    f"For comparison, accuracy alone (the cheapest point within "
                    f"{100 * SLACK:.0f} percentage point of the best error) would pick "
                    f"{name(slack_choice)} ({figures(slack_choice)})"
                    + ("." if slack_choice is choice else
                       f": {pct(choice['dg_err_mean'] - slack_choice['dg_err_mean'])} less "
                       f"descriptor error for {num(slack_choice[lut] - choice[lut])} more LUT."),
                    ""]
            default = OrbConfig()
            same = all(getattr(default, n) == choice[n] for n in varied)
            out.append("`OrbConfig`'s defaults already hold this choice." if same else
                       "`OrbConfig`'s defaults differ from this choice: " + ", ".join(
                           f"{n}={getattr(default, n)}" for n in varied) + ".")
            out.append("")
            if args.ecp5:
                from orbacc.sim import synth
                cfg = OrbConfig.from_dict({k: choice[k] for k in p["base"]})
                rep = synth.synthesize(cfg, "ecp5")
                out += [f"On ECP5 (LFE5UM-85F, nextpnr-ecp5): {synth.summary(rep)}.", ""]
    args.output.write_text("\n".join(out).rstrip() + "\n")
    return args.output


if __name__ == "__main__":
    raise SystemExit(main())
