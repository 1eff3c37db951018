"""``orbacc.model.engine``: which kept keypoints the descriptor engines describe.

Checked against a plain statement of the hardware's behaviour (a pool of engines, each copying
a patch for 37 beats from its start, the lowest free one taking the next keypoint; a keypoint
that finds every engine copying is dropped), on hand cases and random rows, and end to end in
the footer of ``extract``.
"""

import numpy as np
import pytest

from orbacc.model import OrbConfig, engine, extract

W = 256


def _config(engines):
    return OrbConfig(width=W, height=128, border=21, engines=engines)


def _pool(y, x, engines):
    """The engines as the hardware runs them, beat by beat: copying ends 37 beats after a
    start; only copying engines matter for a drop (busy evaluating ones stall instead)."""
    copy_until = [-1] * engines                  # last beat of each engine's copy
    keep = []
    for yy, xx in zip(y, x):
        beat = int(yy) * W + int(xx)
        free = [k for k in range(engines) if copy_until[k] < beat]
        if free:
            copy_until[free[0]] = beat + 36
        keep.append(bool(free))
    return np.array(keep, bool)


def test_a_dense_row_drops_what_the_pool_cannot_copy():
    x = np.arange(30, 72, 2)                      # 21 keypoints two columns apart
    y = np.full(len(x), 40)
    got = engine.started(y, x, _config(8))
    # Eight start (30..44); the next ones find all eight copying until 30 + 36 = 66 has
    # passed; 68 takes the engine freed by 30, 70 the one freed by 32.
    assert x[got].tolist() == [30, 32, 34, 36, 38, 40, 42, 44, 68, 70]
    assert got.tolist() == _pool(y, x, 8).tolist()


def test_nineteen_engines_never_drop():
    # The densest row strict 3 x 3 NMS allows: a keypoint every other column.
    x = np.arange(21, W - 21, 2)
    y = np.full(len(x), 50)
    assert engine.started(y, x, _config(19)).all()
    assert not engine.started(y, x, _config(18)).all()


def test_rows_do_not_share_the_copying():
    # Eight keypoints at the end of a row and eight at the start of the next: 42 beats apart at
    # least (border 21), so the ninth, the next row's first, finds a free engine.
    x = np.concatenate([np.arange(W - 37, W - 21, 2), np.arange(21, 37, 2)])
    y = np.concatenate([np.full(8, 30), np.full(8, 31)])
    assert engine.started(y, x, _config(8)).all()


@pytest.mark.parametrize("engines", [1, 2, 4, 8, 12])
def test_random_rows_equal_the_pool(engines):
    rng = np.random.default_rng(engines)
    for _ in range(20):
        y, x = np.nonzero(rng.random((6, W)) < rng.uniform(0.02, 0.5))
        y, x = y + 30, x
        assert engine.started(y, x, _config(engines)).tolist() == _pool(y, x, engines).tolist()


def test_footer_counts_the_dropped_and_the_records_leave_them_out():
    # A lattice of isolated bright points: every one is a corner and a kept keypoint.
    img = np.zeros((128, W), np.uint8)
    img[::4, ::2] = 255
    many = extract(img, _config(19))
    few = extract(img, _config(4))
    assert many.footer["dropped"] == 0
    assert few.footer["dropped"] > 0
    assert few.footer["keypoints"] + few.footer["dropped"] == many.footer["keypoints"]
    kept = {(int(a), int(b)) for a, b in zip(few.y, few.x)}
    assert kept < {(int(a), int(b)) for a, b in zip(many.y, many.x)}


def _pool_lanes(y, x, config):
    """The pool at P lanes, beat by beat: an engine is bound from its start beat (the beat of
    column x - 15) for max(engine_beats - 1, bin_at) beats (its capture, then its wait for the
    bin); a keypoint that finds every engine bound is dropped. Keypoints of one beat come in
    column order, one after the other."""
    from orbacc.model import timing

    lanes, t = config.pixels_per_clock, timing.timing(config)
    bound_until = [-1] * config.engines
    keep = []
    for yy, xx in zip(y, x):
        first = int(yy) * config.width + int(xx) - timing.START_OFFSET
        beat, lane = divmod(first, lanes)
        span = max(timing.engine_beats(lanes, lane) - 1, t["bin_at"][int(xx) % lanes])
        free = [k for k in range(config.engines) if bound_until[k] < beat]
        if free:
            bound_until[free[0]] = beat + span
        keep.append(bool(free))
    return np.array(keep, bool)


@pytest.mark.parametrize("lanes", [2, 4, 8])
@pytest.mark.parametrize("engines", [1, 2, 8])
def test_random_rows_equal_the_pool_with_lanes(lanes, engines):
    """Up to P/2 keypoints a beat (two columns apart, as NMS leaves them): the model's rule at
    P lanes is the pool's, and it drops some."""
    config = OrbConfig(width=W, height=128, border=21, engines=engines, pixels_per_clock=lanes)
    rng = np.random.default_rng(100 * lanes + engines)
    dropped = 0
    for _ in range(20):
        grid = rng.random((6, W // 2)) < rng.uniform(0.05, 0.6)
        y, x = np.nonzero(grid)
        y, x = y + 30, 2 * x + (y % 2)
        got = engine.started(y, x, config)
        assert got.tolist() == _pool_lanes(y, x, config).tolist()
        dropped += int((~got).sum())
    assert dropped > 0
