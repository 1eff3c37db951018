"""Latencies of the core's stages and how the pipeline aligns them (pure Python).

The RTL (``hw/``) and the cycle model (:mod:`orbacc.model.cycles`) both take their numbers from
here: each component of ``hw/`` asserts that its own latency, counted from its register stages,
is the one below, and ``hw/top.py`` places the stages with :func:`timing`. A latency is the
number of ``en`` cycles (accepted pixels, padding or flush steps) from an input of the stage to
the output that depends on it.

Alignment (one pixel per clock; ``docs/architecture.md``): the raw line buffer turns the stream
into columns; FAST sees a 7 x 7 window of them (of the blurred ones with ``blur_before_fast``),
NMS a 3 x 3 window of scores; the moments take the raw column of their disc centre's
right-most column + 15 and are tagged at stage ``LINE_BUFFER``; the blurred column reaches the BRIEF window
``brief_in`` stages after its raw column, and the orientation bin of a keypoint must meet its
patch there, so ``blur_delay`` and ``bin_delay`` stages of registers make them meet.
"""

from . import brief as _brief
from . import moments as _moments

__all__ = ["INPUT", "LINE_BUFFER", "WINDOW", "FAST", "NMS", "GAUSSIAN", "MOMENTS", "BRIEF", "cordic",
           "DESCRIPTION_OFFSET", "START_OFFSET", "ENGINE_COLUMNS", "ENGINE_RESULT", "ENGINE_FREE",
           "DECISION_MARGIN", "QUEUE_BUFFER", "QUEUE_READ_STAGES", "describe_delay", "timing",
           "ENGINE_LANES", "engine_ring", "engine_beats", "engine_result", "engine_free",
           "engine_latency", "engine_cycles", "engine_ready", "moments_latency",
           "moments_centre_beats", "moments_delays", "moments_tag_delays"]

#: Input register: clock cycles from the cycle in which the input accepts a beat (and decides
#: that the pipeline advances) to the cycle in which the pipeline takes it (``hw/top.py``).
INPUT = 1
#: Line buffer: the column of a beat, two en-cycles after it (block RAM read, then the
#: output register).
LINE_BUFFER = 2
#: Sliding window: a register per column.
WINDOW = 1
#: FAST PE: differences, arc windows of 2, 4 and 8, the arc, four maximum levels, the output.
FAST = 10
#: 3 x 3 non-maximum suppression: the 8 comparisons, then their AND.
NMS = 2
#: Separable blur: an input register (the column comes from block RAM), then four stages per
#: pass (pairs, products, two adder levels).
GAUSSIAN = 9
#: Disc moments: column register, pairs, five adder levels, the chains' terms, the chains
#: (one carry chain per stage).
MOMENTS = 9
#: BRIEF of the register-window component (``hw/brief.py``, not in the core): window,
#: samples, comparisons.
BRIEF = 3
#: Descriptor engine (``hw/engine.py``): columns of a patch, captured one per ``en`` cycle from
#: the start; then, counted in clock cycles from the cycle of the patch's last column (the
#: evaluation runs on its own, whether or not the pipeline advances), the result (``o_valid``)
#: and the first cycle in which the engine takes a start again.
ENGINE_COLUMNS = 2 * _brief.REACH + 1
ENGINE_RESULT = 266
ENGINE_FREE = 235
#: Columns from the beat at the start stage to the keypoint it starts: that beat's blurred column
#: is the patch's left one (the pattern's reach to the left of the keypoint, less the blur's
#: radius between a raw beat and its blurred column).
START_OFFSET = _brief.REACH - 3
#: Rows and columns from the beat at the BRIEF input to the description centre: the pattern's
#: reach plus the blur's radius.
DESCRIPTION_OFFSET = _brief.REACH + 3
#: En-cycles the cell decision of a band must precede the start of its first keypoint. After
#: the decision a survivor reaches the head queue of ``hw/cells.py`` within 6 clock cycles
#: (proved in ``tb/formal/cells.py``, tight for a keypoint queued in the cycle before its
#: band's decision, which the core's timing does not even allow), and the top's registered
#: stall compares the head queue's two oldest keypoints with the start stage 2 cycles before
#: a start; a clock cycle lasts at least as long as an en-cycle. 12 leaves 4 to spare.
DECISION_MARGIN = 12
#: The keypoint queue in block RAM (``hw/queue.py``): clock cycles from a read of the RAM to
#: the word in the small queue of flip-flops after it (the RAM's latch, its output register),
#: and the words that small queue holds.
QUEUE_READ_STAGES = 2
QUEUE_BUFFER = 5

#: Lanes (``pixels_per_clock``) a descriptor engine takes: columns per beat.
ENGINE_LANES = (1, 2, 4, 8)
#: The engine's evaluation as ``engine_free`` needs it: point pairs (one per cycle), the
#: register stages from a pair's table address to its patch read, and the ring words no
#: LUT RAM is shallower than (a shallower memory costs as many LUTs).
_ENGINE_PAIRS = 256
_ENGINE_READ_DELAY = 5
_ENGINE_MIN_WORDS = 32


def _check_lanes(lanes, lane=0):
    if isinstance(lanes, bool) or lanes not in ENGINE_LANES:
        raise ValueError(f"Lanes must be one of 1, 2, 4, 8, not {lanes!r}")
    if isinstance(lane, bool) or not isinstance(lane, int) or not 0 <= lane < lanes:
        raise ValueError(f"Lane must be an integer in 0..{lanes - 1}, not {lane!r}")


def engine_ring(lanes):
    """Columns of a descriptor engine's patch ring at ``lanes`` columns per beat.

    64 (the depth of a LUT RAM) at 1 and 2 lanes, ``32 * lanes`` at 4 and 8: the ring is
    ``lanes`` columns wide and ``ring / lanes`` words deep, and a LUT RAM of fewer than 32 words
    costs as many LUTs as one of 32, so the deeper ring is free; at 8 lanes a ring of 64
    columns (8 words) could not even hold the next patch's 6 beats beside the current one.
    """
    _check_lanes(lanes)
    return max(64, _ENGINE_MIN_WORDS * lanes)


def engine_beats(lanes, lane):
    """Beats an engine captures for a patch whose left column is lane ``lane`` of the start
    beat: the start beat and the beats up to the one holding the patch's 37th column.

    ``(lane + 36) // lanes + 1``: 37 at one lane, 19 at two, 10 at four, 5 at eight for lanes
    0 .. 3 and 6 for lanes 4 .. 7.
    """
    _check_lanes(lanes, lane)
    return (lane + ENGINE_COLUMNS - 1) // lanes + 1


def engine_result(lanes, lane):
    """Clock cycles from the patch's last beat to the engine's ``o_valid``, whatever the lanes
    (:data:`ENGINE_RESULT`, 266): the evaluation is set up a cycle after the last beat and
    takes as long at any width."""
    _check_lanes(lanes, lane)
    return ENGINE_RESULT


def engine_free(lanes, lane):
    """Clock cycles from the patch's last beat to the first cycle the engine takes a start
    again (:data:`ENGINE_FREE`, 235, at one lane).

    The engine frees at the first evaluation step F that satisfies both: no read of its
    patch comes after the next capture, started in that cycle, may overwrite the patch's
    first word (``ring / lanes - beats`` beats later, the lane ``lane`` of this patch whatever
    the next one's is), and the next capture, however short (``36 // lanes + 1`` beats),
    completes no sooner than the current evaluation ends, so that no evaluation waits and
    the latency stays fixed. The step is the largest over the start lanes, so F is one
    number per width: 233 at one lane (the ring), 247 at two (the ring), 246 at four and 251 at
    eight (the evaluation). Counted from the last beat: F + 2.
    """
    _check_lanes(lanes, lane)
    words = engine_ring(lanes) // lanes
    overwrite = max(_ENGINE_PAIRS - 1 + _ENGINE_READ_DELAY - (words - engine_beats(lanes, n))
                    for n in range(lanes))
    shortest = min(engine_beats(lanes, n) for n in range(lanes))
    return max(overwrite, _ENGINE_PAIRS - shortest) + 2


def engine_ready(last_beat, bin_cycle=None):
    """The cycle from which :func:`engine_result` and :func:`engine_free` count: the patch's
    last beat, or, for an engine whose bin comes after its start (``late_bin``), the cycle
    after the bin's ``bin_valid`` if that is later (the bin's table row and quadrant take a
    cycle)."""
    return last_beat if bin_cycle is None else max(last_beat, bin_cycle + 1)


def engine_latency(lanes, lane):
    """Clock cycles from an accepted start to ``o_valid`` with a beat in every cycle of the
    capture: ``engine_beats - 1 + engine_result`` (302 at one lane)."""
    return engine_beats(lanes, lane) - 1 + engine_result(lanes, lane)


def engine_cycles(lanes, lane):
    """Clock cycles from an accepted start to the first cycle ``busy`` is low again with a
    beat in every cycle of the capture: ``engine_beats - 1 + engine_free`` (271 at one
    lane), the sustained rate of one engine."""
    return engine_beats(lanes, lane) - 1 + engine_free(lanes, lane)


def moments_latency(lanes):
    """En-cycles from the beat that completes a disc to its moments (``hw/moments.py``) at
    ``lanes`` pixels per beat: :data:`MOMENTS` and ``ceil(log2 lanes)`` stages that sum each
    beat's terms of a disc (9, 10, 11, 12 at 1, 2, 4, 8)."""
    _check_lanes(lanes)
    return MOMENTS + (lanes - 1).bit_length()


def moments_centre_beats(lanes):
    """Beats from the beat of a disc's centre to the beat that completes the disc:
    ``ceil(15 / lanes)`` (15, 8, 4, 2)."""
    _check_lanes(lanes)
    return -(-_moments.RADIUS // lanes)


def _stages(config):
    """(start_stage, candidate_stage, candidate_offset) of :func:`timing`, without the delay."""
    brief_in = LINE_BUFFER + GAUSSIAN + _blur_delay(config) + LINE_BUFFER
    if config.blur_before_fast:
        fast_stage, fast_offset = brief_in + WINDOW + FAST, 6
    else:
        fast_stage, fast_offset = LINE_BUFFER + WINDOW + FAST, 3
    return brief_in, fast_stage + LINE_BUFFER + WINDOW + NMS, fast_offset + 1


def _blur_delay(config):
    """Beats the blurred stream waits before its line buffer: at one lane, until a keypoint's
    bin reaches the engines with its patch's next-to-last column (:func:`timing`); with lanes
    none (the bin comes after the capture: ``late_bin``)."""
    if config.pixels_per_clock > 1:
        return 0
    lag = DESCRIPTION_OFFSET - _moments.RADIUS
    return max(0, MOMENTS + cordic(config) + 1 - (lag + LINE_BUFFER + GAUSSIAN))


def moments_delays(config):
    """En-cycles from a keypoint's start to its moments' tag, by the keypoint's ``x mod P``.

    The start is the beat holding column ``x - 15`` at ``start_stage``; the tag goes in at the
    moments' input (stage :data:`LINE_BUFFER`) with the beat that completes the disc of centre
    ``x``, :func:`moments_centre_beats` beats after the beat of ``x``, on lane ``x mod P``. The
    count depends on ``x mod P`` only. A tuple of P counts. At 4 and 8 lanes they are
    negative (the disc completes before the start), so the core takes the moments at the
    moments' output instead, :func:`moments_tag_delays` en-cycles after the start (the
    moments of every lane are computed in every beat; the tag only says which to use).
    """
    lanes = config.pixels_per_clock
    start = _stages(config)[0]
    k = moments_centre_beats(lanes)
    out = []
    for r in range(lanes):
        x = r + 16 * lanes                           # any x with x mod P = r, x >= 15
        out.append(x // lanes + k + LINE_BUFFER - ((x - START_OFFSET) // lanes + start))
    return tuple(out)


def moments_tag_delays(config):
    """En-cycles from a keypoint's start to its moments at the moments' output, by
    ``x mod P``: :func:`moments_delays` plus :func:`moments_latency`. Positive for every P
    (the core relies on it at 4 and 8 lanes, where it tags the output)."""
    out = tuple(d + moments_latency(config.pixels_per_clock) for d in moments_delays(config))
    assert min(out) >= 1, out
    return out


def describe_delay(config):
    """Rows every start waits so that its band's cell decision comes first (``start_rows``).

    Keypoints are described only when they survive the cell rule, which is known for a band
    once NMS has passed its last row. The start of a keypoint (x, y) is the beat
    (x - START_OFFSET, y + DESCRIPTION_OFFSET + D) at the start stage; the band of rows
    r .. r + band_rows - 1 is decided when the candidate stage's centre reaches row
    r + band_rows (the beat of column 0, row r + band_rows + candidate_offset). D is the
    smallest count of rows for which the band's first possible keypoint (x = border, y = r)
    starts :data:`DECISION_MARGIN` en-cycles after that, whatever r: the raw and blurred line
    buffers hold D rows more than the patch (``2 * D * width`` bytes), in place of band
    banks of whole records.
    """
    start_stage, candidate_stage, co = _stages(config)
    w, lanes = config.width, config.pixels_per_clock
    d = 0
    # In beats: a row is w / P of them, and a column c lies in beat c // P.
    while (((DESCRIPTION_OFFSET + d - config.band_rows - co) * w
            + config.border - START_OFFSET) // lanes + start_stage - candidate_stage) < DECISION_MARGIN:
        d += 1
    return d


def cordic(config):
    """Latency of the CORDIC: 2n + 3 if :func:`timing` has room for it, else n + 2.

    n = ``cordic_stages``. The fold, the n micro-rotations and the output register make n + 2;
    a register between the operands and the adders of the fold and of every micro-rotation
    adds n + 1 and leaves one carry chain per cycle rather than the operands' LUTs in front
    of the chains (the clock rates of both forms are in ``docs/synthesis.md``). The alignment below works only while the
    keypoint starts no later than its moments are tagged (``moments_delay >= 0``), that is for
    latencies up to ``START_OFFSET + DESCRIPTION_OFFSET - MOMENTS - 1``.
    """
    n = config.cordic_stages
    if config.pixels_per_clock > 1:
        return 2 * n + 3                 # with lanes the bin comes after the capture anyway
    room = START_OFFSET + DESCRIPTION_OFFSET - MOMENTS - 1
    return 2 * n + 3 if 2 * n + 3 <= room else n + 2


def timing(config):
    """Return the pipeline's stage numbers and delays for a configuration (a dict).

    Keys: ``fast_stage``, ``fast_offset``, ``candidate_stage``, ``candidate_offset``,
    ``blur_delay``, ``bin_delay``, ``brief_in``, ``start_stage``, ``moments_delay``,
    ``start_rows`` (:func:`describe_delay`), ``line_rows`` (rows of the raw and blurred line
    buffers: the patch's 37 and ``start_rows``) and ``flush``.

    ``brief_in`` is the stage at which the blurred column of a beat reaches the descriptor
    engines; the beat at ``start_stage`` (= ``brief_in``) 15 columns left of a keypoint and
    21 rows below it carries the patch's first column, so the keypoint starts there; its
    moments are tagged ``moments_delay`` stages later (at stage ``LINE_BUFFER``, 15 columns
    right of it), and its bin reaches the engines ``bin_delay`` stages after the CORDIC, with the patch's
    next-to-last column (the engine takes the bin before the patch is complete). All of this
    happens ``start_rows`` rows later than the keypoint's patch first allows, after its cell
    decision; the moments' disc is read as many rows further up the raw line buffer.

    ``flush`` counts the steps after a frame's last pixel: until the beat of the last column
    of the last possible keypoint's patch has reached the start stage, and the last
    candidate the cell filter, with two steps to spare.
    """
    l_cordic = cordic(config)
    # A tag injected at stage LINE_BUFFER leaves the CORDIC after MOMENTS + l_cordic
    # en-cycles; the patch column of the same centre 17 columns right of it is at the engines
    # (stage brief_in) with the beat 5 columns after the tag's (the last column, 18 right,
    # comes a beat later).
    lag = DESCRIPTION_OFFSET - _moments.RADIUS
    lanes = config.pixels_per_clock
    blur_delay = _blur_delay(config)
    brief_in = LINE_BUFFER + GAUSSIAN + blur_delay + LINE_BUFFER
    if lanes == 1:
        bin_delay = (lag + brief_in - 1 - LINE_BUFFER) - (MOMENTS + l_cordic)
        assert bin_delay >= 0
        # The start (patch column x - 18, beat x - 15 at brief_in) precedes the moments tag
        # (beat x + 15 at stage LINE_BUFFER) by 30 + LINE_BUFFER - brief_in en-cycles.
        moments_delay = _moments.RADIUS + START_OFFSET + LINE_BUFFER - brief_in
        assert moments_delay >= 0
        delays = (moments_delay,)
    else:
        # With lanes the tag's delay depends on the keypoint's x mod P, and the bin comes after
        # the capture, straight from the CORDIC (late_bin).
        bin_delay = 0
        delays = moments_delays(config)
        moments_delay = None
    # En-cycles from a start to its bin at the engines, by x mod P (with lanes only: at one
    # lane the bin comes during the capture).
    bin_at = None if lanes == 1 else tuple(d + moments_latency(lanes) + l_cordic for d in delays)
    if config.blur_before_fast:
        fast_stage = brief_in + WINDOW + FAST
        fast_offset = 6
    else:
        fast_stage = LINE_BUFFER + WINDOW + FAST
        fast_offset = 3
    candidate_stage = fast_stage + LINE_BUFFER + WINDOW + NMS
    rows = describe_delay(config)
    # Beats after the frame's last one (index w * h - 1) up to the last patch column of the
    # keypoint at (w - 1 - border, h - 1 - border): rows beyond the frame when the start waits.
    w, h, b = config.width, config.height, config.border
    last = (h - 1 - b + DESCRIPTION_OFFSET + rows) * w + (w - 1 - b) - START_OFFSET + ENGINE_COLUMNS - 1
    beyond = max(0, last // lanes - (w * h // lanes - 1))       # in beats of P columns
    if lanes > 1:
        # The last keypoint's bin comes after its capture, through the en-driven moments and
        # CORDIC: the flush goes on until it has.
        beyond += max(0, max(bin_at) - min(engine_beats(lanes, n) - 1 for n in range(lanes)))
    return {
        "fast_stage": fast_stage, "fast_offset": fast_offset,
        "candidate_stage": candidate_stage, "candidate_offset": fast_offset + 1,
        "blur_delay": blur_delay, "bin_delay": bin_delay,
        "brief_in": brief_in, "start_stage": brief_in, "moments_delay": moments_delay,
        "moments_delays": delays, "bin_at": bin_at,
        "moments_tags": moments_tag_delays(config) if lanes > 1 else None,
        "start_rows": rows, "line_rows": ENGINE_COLUMNS + rows,
        "flush": beyond + max(brief_in, candidate_stage) + 2,
    }
