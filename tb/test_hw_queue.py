"""``hw/queue.py`` (``BlockQueue``) against a Python deque: order, level, fullness, rate."""

import collections

import numpy as np
import pytest

from orbacc.hw.queue import BUFFER, MIN_DEPTH, READ_STAGES, BlockQueue
from hwsim import raises, run


@pytest.mark.parametrize("depth,w_duty,r_duty", [(12, 1.0, 1.0), (12, 0.9, 0.3), (40, 0.5, 0.9),
                                                 (9, 1.0, 0.05)])
def test_queue_against_deque(depth, w_duty, r_duty):
    dut = BlockQueue(16, depth)
    rng = np.random.default_rng(depth)
    want = collections.deque()
    taken, full_seen = [], False

    async def bench(ctx):
        nonlocal full_seen
        value = 0
        for cycle in range(3000):
            w = rng.random() < w_duty
            r = rng.random() < r_duty
            ctx.set(dut.w_en, w); ctx.set(dut.w_data, value & 0xFFFF); ctx.set(dut.r_en, r)
            await ctx.delay(1e-9)
            # Every word written and not yet read is held, and level counts them.
            assert ctx.get(dut.level) == len(want)
            wrote = w and ctx.get(dut.w_rdy)
            full_seen |= not ctx.get(dut.w_rdy)
            if not ctx.get(dut.w_rdy):
                assert len(want) == depth          # refused only when full
            if r and ctx.get(dut.r_rdy):
                taken.append(ctx.get(dut.r_data))
                assert taken[-1] == want.popleft()
            if wrote:
                want.append(value & 0xFFFF)
                value += 1
            await ctx.tick()

    run(dut, bench)
    assert len(taken) > 100
    if r_duty < w_duty:
        assert full_seen


def test_queue_passes_a_word_per_cycle():
    """Written every cycle and read every cycle, a word comes out in every cycle from the
    fifth on."""
    dut = BlockQueue(8, 20)
    out = []

    async def bench(ctx):
        ctx.set(dut.w_en, 1); ctx.set(dut.r_en, 1)
        for cycle in range(60):
            ctx.set(dut.w_data, cycle)
            await ctx.delay(1e-9)
            if ctx.get(dut.r_rdy):
                out.append((cycle, ctx.get(dut.r_data)))
            await ctx.tick()

    run(dut, bench)
    assert out[0] == (5, 0)
    assert out == [(c, c - 5) for c in range(5, 60)]


def test_queue_rejects_bad_sizes():
    raises(ValueError, rf"^Depth must be an integer of at least {MIN_DEPTH}, not 5$",
           lambda: BlockQueue(8, 5))
    raises(TypeError, r"^Width must be a positive integer, not 0$", lambda: BlockQueue(0, 8))
