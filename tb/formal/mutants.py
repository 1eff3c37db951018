"""Mutants: copies of ``hw/cells.py``, ``hw/queue.py``, ``hw/records.py`` and ``hw/video.py``
with one bug each, loaded in memory.

Each mutant replaces one exact piece of the source text and must make a given proof fail (not
PASS), so that the proofs are seen to have teeth beyond their one deliberately false property.
Nothing under ``hw/`` is written: the mutated text is compiled into a throwaway module, and the
proof builds its class (``component``, by default the file's main component) in place of the
real one.
"""

import types
from dataclasses import dataclass
from pathlib import Path

from . import cells, records, video

__all__ = ["Mutant", "MUTANTS", "load"]

_HW = Path(__file__).resolve().parents[2] / "hw"


@dataclass(frozen=True)
class Mutant:
    name: str
    file: str          # "cells", "queue", "records" or "video"
    old: str
    new: str
    proof: str         # the proof that must not pass
    bug: str
    component: str = ""    # the class the proof builds (default: the file's, _TARGETS)


MUTANTS = [
    Mutant("keep_one_more", "cells", "(adm_count >= depth)", "(adm_count > depth)",
           "cells_queue", "a band keeps band_depth + 1 candidates"),
    Mutant("overflow_uncounted", "cells", "n_candidates, n_overflow = 1, admitted & ~self.k_valid\n",
           "n_candidates, n_overflow = 1, admitted & ~self.k_valid & self.c_strong\n",
           "cells_queue",
           "weak admitted candidates that do not fit are not counted"),
    Mutant("flags_not_cleared", "cells",
           "flags[c_bank].eq(bits)",
           "flags[c_bank].eq(flags[c_bank] | bits)", "cells_queue",
           "a band's first candidate does not clear the flags its bank held for an older band"),
    Mutant("flag_ahead_of_older_band", "cells",
           "reg.eq(p_same & ((adm_same & flag) | p_set))",
           "reg.eq(p_same & (flag | p_set))", "cells_queue",
           "the flag looked up a beat ahead for a band's second candidate is its bank's old flag "
           "when the first one opened the band"),
    Mutant("decide_on_last_row", "cells", "decided.eq((self.c_row > band_last)",
           "decided.eq((self.c_row >= band_last)", "cells_queue",
           "a band is decided while the candidate stage is still on its last row"),
    Mutant("decide_at_once", "cells",
           "leave.eq(d_valid & decided & (~survive | kh.w_rdy)),\n"
           "                kh.w_en.eq(d_valid & decided & survive),",
           "leave.eq(d_valid & (~survive | kh.w_rdy)),\n"
           "                kh.w_en.eq(d_valid & survive),", "cells_queue",
           "the decision register does not wait for its keypoint's band"),
    Mutant("decided_on_queue_head", "cells", "band_last.eq(d_y | (c.band_rows - 1))",
           "band_last.eq(unpack(kq.r_data)[1] | (c.band_rows - 1))", "cells_queue",
           "the decision register waits for the band of the queue's oldest keypoint, not its own"),
    Mutant("decision_overwritten", "cells", "take.eq(kq.r_rdy & (~d_valid | leave))",
           "take.eq(kq.r_rdy)", "cells_queue",
           "a keypoint is taken into the decision register while another waits there"),
    Mutant("weak_always_survives", "cells",
           "survive.eq(d_strong | ~flags[bank_of(d_y)].bit_select(cell_of(d_x), 1))",
           "survive.eq(1)", "cells_queue",
           "the decision keeps weak keypoints in a cell with a strong one"),
    Mutant("head_write_after_pop", "cells",
           "free_before = ~stay & (Const(1) if k == 0 else Mux(pop, held[k], held[k - 1]))",
           "free_before = ~stay & (Const(1) if k == 0 else held[k - 1])", "head_queue",
           "a word written into the head queue as it is popped also takes the place after the "
           "first free one", component="_HeadQueue"),
    Mutant("head_no_shift", "cells",
           "keep = Mux(pop, words[k + 1] if k < 2 else words[k], words[k])",
           "keep = words[k]", "cells_queue",
           "the head queue's words do not move up after a pop"),
    Mutant("head_next_third", "cells", "self.n_data.eq(words[1])", "self.n_data.eq(words[2])",
           "cells_queue", "n_* is the head queue's third word, not its second"),
    Mutant("queue_flight_uncounted", "queue",
           "room.eq(_count(room, taken, issue))", "room.eq(_count(room, taken, 0))", "block_queue",
           "the RAM is read ahead without counting the reads in flight: the small queue "
           "overflows"),
    Mutant("queue_ram_full", "queue", "n = self._depth - BUFFER + 1",
           "n = self._depth - BUFFER", "block_queue",
           "the RAM without its spare slot: a write goes to the address read in the same cycle"),
    Mutant("queue_level_short", "queue", "self.level.eq(_count(self.level, write, taken))",
           "self.level.eq(_count(self.level, write, taken | latched))", "block_queue",
           "the level leaves out a word once it is in the RAM's latch"),
    Mutant("queue_full_late", "queue", "full.eq(almost)", "full.eq(full)", "block_queue",
           "full is not set when the last free word is written: the queue takes a word too many"),
    Mutant("room_one_more", "records", "self.room.eq(used <= depth - 2)",
           "self.room.eq(used <= depth - 1)", "records_reserve",
           "room counts the beat of this cycle's start as free"),
    Mutant("room_next_event_late", "records",
           "self.room_next_event.eq(used + 1 <= depth - 2 + read_d)",
           "self.room_next_event.eq(used <= depth - 2 + read_d)", "records_reserve",
           "the room predicted after a start or frame end leaves out that event's beat"),
    Mutant("footer_before_records", "records",
           "write_footer.eq(pending & (outstanding == 0) & ~self.w_valid & ~self.frame_done)",
           "write_footer.eq(pending & ~self.w_valid & ~self.frame_done)", "records_reserve",
           "the footer is written while a record of its frame is still to come"),
    Mutant("dropped_not_snapshotted", "records", "f_dropped.eq(dropped), dropped.eq(0)]",
           "dropped.eq(0)]", "records_reserve",
           "the footer does not carry the frame's dropped count"),
    Mutant("strong_miscounted", "records", "kp_strong.eq(kp_strong + self.w_strong)",
           "kp_strong.eq(kp_strong + 1)", "records_reserve",
           "every record is counted as strong in the footer"),
    Mutant("read_without_tready", "records", "out.r_en.eq(self.m_axis.tready)",
           "out.r_en.eq(1)", "records_axis",
           "the output queue drops its head beat whether or not the sink took it"),
    Mutant("drop_unflagged", "video",
           "with m.Elif(~discard):\n                            m.d.sync += self.errors[2].eq(1)",
           "with m.Elif(~discard):\n                            pass", "video",
           "a beat before a start of frame is dropped without bit 2"),
    Mutant("flush_short", "video", "flush_last.eq(count == self._flush - 2)",
           "flush_last.eq(count == self._flush - 3)", "video", "one flush step too few"),
    Mutant("flush_stays_on_row", "video",
           "                with m.If(~self.stall):\n                    advance()\n",
           "                with m.If(~self.stall):\n                    set_x(x + 1, x)\n",
           "video_flush_rows", "the flush does not wrap to the next row below the frame"),
    Mutant("ending_next_ignores_stall", "video",
           "m.d.comb += [self.ending.eq(1), self.ending_next.eq(self.stall)]",
           "m.d.comb += [self.ending.eq(1), self.ending_next.eq(1)]", "video",
           "ending_next stays high in the cycle in which the frame ends"),
    Mutant("errors_cleared_at_sof", "video", "m.d.sync += discard.eq(0)\n",
           "m.d.sync += [discard.eq(0), self.errors.eq(0)]\n", "video",
           "bit 2 of beats dropped before a start of frame is lost at that start of frame"),
    Mutant("sof_tlast_ignored", "video", "            with m.If(tlast):\n",
           "            with m.If(tlast & 0):\n", "video",
           "tlast on the start-of-frame beat is ignored (the line goes on at x = 1)"),
    Mutant("held_thresholds_late", "video",
           "start_frame(held_pixel, held_tlast, held_t_high, held_t_low)",
           "start_frame(held_pixel, held_tlast, self.threshold_high, self.threshold_low)",
           "video", "a held start of frame takes the thresholds of the cycle it begins in"),
]

#: The main component class of each mutated file, and the proof module that builds it.
_TARGETS = {"cells": ("Cells", cells), "queue": ("BlockQueue", cells),
            "records": ("Records", records), "video": ("VideoIn", video)}


def load(mutant):
    """Return the mutated component class, or ``None`` if the source no longer has the text."""
    path = _HW / f"{mutant.file}.py"
    text = path.read_text()
    if text.count(mutant.old) != 1:
        return None
    module = types.ModuleType(f"orbacc.hw._mutant_{mutant.name}")
    module.__package__ = "orbacc.hw"
    module.__file__ = str(path)
    exec(compile(text.replace(mutant.old, mutant.new), str(path), "exec"), module.__dict__)
    return getattr(module, mutant.component or _TARGETS[mutant.file][0])


class patched:
    """Context manager: the proofs build ``mutant`` instead of the real component."""

    def __init__(self, mutant, cls):
        default, self._target = _TARGETS[mutant.file]
        self._attr = mutant.component or default
        self._cls = cls

    def __enter__(self):
        self._saved = getattr(self._target, self._attr)
        setattr(self._target, self._attr, self._cls)

    def __exit__(self, *exc):
        setattr(self._target, self._attr, self._saved)
