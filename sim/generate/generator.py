"""The Verilog of the core for one configuration, as Amaranth writes it, and its manifest.

:func:`verilog_text` is Amaranth's text of the core; ``orbacc generate`` turns it into the IP
folder of :mod:`orbacc.sim.generate.ip` (plain names, a prefix, lint-clean Verilog) and extends
:func:`manifest`; the simulators and synthesis (:mod:`orbacc.sim.synthesis.synth`) take that Verilog
too.
"""

from orbacc.hw.top import OrbTop, timing
from orbacc.model import cycles, records
from orbacc.model import timing as model_timing

from . import verilog
from ..build import TOP_NAME
from ..ports import read_ports

__all__ = ["TOP_NAME", "verilog_text", "manifest"]

_DIRECTIONS = {"input": "in", "output": "out", "inout": "inout"}


def verilog_text(config):
    """Return the Verilog of the core (no source locations, so the text is reproducible)."""
    return verilog.convert(OrbTop(config), TOP_NAME)


def manifest(config, text, *, top=TOP_NAME):
    """Return the manifest of the core (a JSON-ready dict), given its Verilog ``text`` in which
    the top is module ``top``. :func:`orbacc.sim.generate.ip.write_ip` adds the IP folder's entries.

    With more than one level, ``pipeline`` describes level 0's core and ``pyramid`` the levels;
    ``pipeline``'s cycle counts are level 0's core's alone, and says so: a pyramid's come from
    simulating its frames with ``orbacc.model.cycles`` (``orbacc cycles``), which takes tens of
    seconds at 640 x 480, too long for a manifest (the resized levels' flushes and virtual
    positions can lengthen the frame, and the last level's footer comes later)."""
    levels, full = config.levels, config
    pyramid = None
    if levels > 1:
        pyramid = {"levels": levels, "scale_factor": config.scale_factor,
                   "level_sizes": [list(s) for s in config.level_sizes],
                   "level_queue_depth": config.level_queue_depth,
                   "output": "the records of every level in the model's order of bands "
                             "(orbacc.model.pipeline), then one level footer per level "
                             f"(tlast 0, bit {records.LEVEL_FOOTER_BIT} set), then the footer",
                   "cycles_note": "pipeline's cycle counts are level 0's core alone; the "
                                  "pyramid's (its frame period and footer latency, which can "
                                  "be longer) are those of orbacc cycles, which simulates "
                                  "the frames"}
        config = config.level_config(0)
    t = timing(config)
    out = {
        "top": top,
        "config": full.to_dict(),
        "ports": [{"name": p.name, "direction": _DIRECTIONS[p.direction], "width": p.width}
                  for p in read_ports(text, top)],
        "clock": {"name": "clk", "edge": "rising"},
        "reset": {"name": "rst", "polarity": "high", "kind": "synchronous"},
        "input": {"interface": "AXI4-Stream", "prefix": "s_axis__", "tdata_bits": 8,
                  "tuser": "bit 0: start of frame", "tlast": "end of line"},
        "output": {"interface": "AXI4-Stream", "prefix": "m_axis__",
                   "tdata_bits": records.BEAT_BITS,
                   "keypoint_fields": {k: {"lsb": lo, "bits": n}
                                       for k, (lo, n) in records.KEYPOINT_FIELDS.items()},
                   "footer_fields": {k: {"lsb": lo, "bits": n}
                                     for k, (lo, n) in records.FOOTER_FIELDS.items()},
                   "footer": "one beat with tlast after the frame's keypoints",
                   "error_bits": {str(k): v for k, v in records.ERRORS.items()}},
        "pipeline": {
            **t,
            "latency_cycles": (model_timing.INPUT + t["start_stage"]
                               + model_timing.ENGINE_RESULT),
            "latency_note": "from the pixel that completes a keypoint's patch to its record in "
                            "the output queue: one cycle of input register, start_stage "
                            "en-cycles (accepted pixels or flush steps) to the descriptor "
                            "engine, then engine_result_cycles clock cycles of evaluation",
            "engines": config.engines,
            "engine_result_cycles": model_timing.ENGINE_RESULT,
            "engine_cycles_per_keypoint": model_timing.ENGINE_COLUMNS - 1 + model_timing.ENGINE_FREE,
            "cycles_per_frame": cycles.frame_period(config),
            "cycles_per_frame_note": "back to back, no stall: width*height + flush + 1",
            "footer_latency_cycles": cycles.footer_latency(config),
            "footer_latency_max_cycles": cycles.footer_latency_bound(config),
            "footer_latency_note": "cycles from the last pixel to the footer: the minimum, "
                                   "when no keypoint is described after the last pixel; at "
                                   "most the maximum (the last record's evaluation and one "
                                   "engine's cycles per keypoint that can start in the "
                                   "flush) while m_axis__tready stays high; a sink that "
                                   "holds tready low delays the footer without bound",
            "throughput": "one pixel per cycle while the output takes every beat; the input "
                          "stalls for the flush after each frame, while every descriptor engine "
                          "is busy as a keypoint's patch begins (one engine takes a keypoint per "
                          "engine_cycles_per_keypoint cycles; when all of them are still "
                          "copying patches the keypoint is dropped instead, counted in the "
                          "footer's dropped), and while the output queue has no free beat "
                          "to reserve for the next record or footer (only when "
                          "m_axis__tready is low for long)",
            "band_rows": config.band_rows, "band_depth": config.band_depth,
            "keypoint_queue_depth": config.keypoint_queue_depth,
            "output_queue_depth": config.output_queue_depth,
            "line_buffer_rows": {"raw": t["line_rows"], "blurred": t["line_rows"], "score": 3},
        },
    }
    if pyramid is not None:
        out["pyramid"] = pyramid
    return out

