"""``orbacc cycles IMAGE --backend B ... --json OUT``: when every beat enters and leaves the core.

Streams one image through the core (the cycle model, or the RTL once the simulators have added
their backends to :data:`CYCLE_BACKENDS`) with seeded input-valid and output-ready patterns and
writes the cycle of each output beat, the totals and the peak buffer occupancies; every backend
writes the same file for the same inputs.
"""

import json
import sys
import time
from pathlib import Path

from orbacc.model import cycles, video

from ..errors import UsageError
from ..files import prepare_output
from .common import (PROG, add_config_arguments, duty, load_config, load_sized_image, seed,
                     write_output)

__all__ = ["CYCLE_BACKENDS", "register_cycle_backend", "cycles_document", "HELP", "DESCRIPTION",
           "add_arguments", "run"]

HELP = "predict or measure when every beat enters and leaves the core"
DESCRIPTION = ("Stream one image through the core (cycle model or RTL) with seeded input-valid "
               "and output-ready patterns and write, as JSON, the cycle of each output beat, the "
               "totals and the peak buffer occupancies. Every backend writes the same file for "
               "the same inputs.")


def _model_cycles(beats, config, valid, ready):
    return cycles.simulate(beats, config, valid, ready)


#: name -> (run(beats, config, valid, ready) -> cycles.Timeline, help)
CYCLE_BACKENDS = {"model": (_model_cycles, "the cycle-accurate model (orbacc.model.cycles)")}


def register_cycle_backend(name, run, help):
    """Add (or replace) an ``orbacc cycles`` backend."""
    CYCLE_BACKENDS[name] = (run, help)


def cycles_document(timeline, config, image, source, args):
    """Return the JSON document of one ``cycles`` run: the same for every backend."""
    footers = [c for c, last in timeline.outputs if last]
    frame_inputs = config.width * config.height // config.pixels_per_clock     # beats a frame
    return {
        "config": config.to_dict(),
        "image": {"width": int(image.shape[1]), "height": int(image.shape[0]), "source": source},
        "frames": args.frames,
        "patterns": {"valid": {"duty": args.valid_duty, "seed": args.valid_seed},
                     "ready": {"duty": args.ready_duty, "seed": args.ready_seed}},
        "outputs": [{"cycle": c, "footer": bool(last)} for c, last in timeline.outputs],
        "totals": {
            "cycles": timeline.cycles,
            "cycles_per_frame": [b - a for a, b in zip([-1] + footers, footers)],
            "input_beats": len(timeline.inputs),
            "first_input": timeline.inputs[0] if timeline.inputs else None,
            "last_input": timeline.inputs[-1] if timeline.inputs else None,
            "stall_cycles": len(timeline.stalls),
            "latency": [f - timeline.inputs[(k + 1) * frame_inputs - 1]
                        for k, f in enumerate(footers)],
        },
        "peaks": dict(sorted(timeline.peaks.items())),
    }


def add_arguments(parser):
    """Add the arguments of ``orbacc cycles`` (the backend choices are :data:`CYCLE_BACKENDS`
    now)."""
    parser.epilog = ("Backends: " + "; ".join(f"{k}: {v[1]}" for k, v in CYCLE_BACKENDS.items())
                     + ".")
    parser.add_argument("image", metavar="IMAGE", help="image file, or skimage:NAME")
    parser.add_argument("--backend", required=True, choices=list(CYCLE_BACKENDS), metavar="B",
                        help="one of " + ", ".join(CYCLE_BACKENDS))
    add_config_arguments(parser)
    for side in ("valid", "ready"):
        parser.add_argument(f"--{side}-duty", type=duty, default=1.0, metavar="D",
                            help=f"fraction of cycles with t{side} offered (0 < D <= 1; default 1)")
        parser.add_argument(f"--{side}-seed", type=seed, default=0, metavar="S",
                            help=f"seed of the t{side} pattern (default 0)")
    parser.add_argument("--frames", type=int, default=1, metavar="N",
                        help="stream the image N times back to back (default 1)")
    parser.add_argument("--json", required=True, metavar="OUT", dest="json_out",
                        help="output JSON file ('-' for stdout)")


def run(args):
    """Run ``orbacc cycles``; return the exit status."""
    config = load_config(args)
    config.require_exact("the cycle model")
    if args.frames < 1:
        raise UsageError(f"--frames must be at least 1, not {args.frames}")
    json_out = None if args.json_out == "-" else Path(args.json_out)
    image, note = load_sized_image(args.image, config)
    if json_out is not None:
        prepare_output(json_out)
    if note:
        print(f"{PROG} cycles: note: {args.image}: {note}", file=sys.stderr)
    beats = video.beats_of(image, config.pixels_per_clock) * args.frames
    run = CYCLE_BACKENDS[args.backend][0]
    start = time.perf_counter()
    timeline = run(beats, config, cycles.duty(args.valid_duty, args.valid_seed),
                   cycles.duty(args.ready_duty, args.ready_seed))
    seconds = time.perf_counter() - start
    doc = cycles_document(timeline, config, image, args.image, args)
    text = json.dumps(doc, sort_keys=True, indent=1) + "\n"
    if json_out is None:
        sys.stdout.write(text)
    else:
        write_output(json_out, text.encode())
    print(f"{PROG} cycles: {timeline.cycles} cycles, {len(timeline.stalls)} stall cycles, "
          f"{len(timeline.outputs)} output beats in {seconds:.1f} s -> {args.json_out}",
          file=sys.stderr)
    return 0
