"""``hw/queue.py`` (``BlockQueue``) against a Python deque: order, level, fullness, rate."""

import collections

import numpy as np
import pytest

from orbacc.hw.queue import BUFFER, MIN_DEPTH, READ_STAGES, BlockQueue
from hwsim import raises, run


@pytest.mark.parametrize("depth,w_duty,r_duty,block", [
    (12, 1.0, 1.0, 512), (12, 0.9, 0.3, 512), (40, 0.5, 0.9, 512), (9, 1.0, 0.05, 512),
    # RAMs of several blocks, the last one short (36 slots in blocks of 8, 6 in blocks of 4),
    # and of exactly two blocks (8 slots in blocks of 4)
    (40, 0.9, 0.3, 8), (40, 1.0, 1.0, 8), (10, 0.7, 0.6, 4), (12, 1.0, 0.2, 4)])
def test_queue_against_deque(depth, w_duty, r_duty, block):
    dut = BlockQueue(16, depth, block=block)
    rng = np.random.default_rng(depth + block)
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


@pytest.mark.parametrize("block", [512, 4])
def test_queue_passes_a_word_per_cycle(block):
    """Written every cycle and read every cycle, a word comes out in every cycle from the
    fifth on, whether the RAM is one block or several."""
    dut = BlockQueue(8, 20, block=block)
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
    raises(ValueError, r"^Block must be a power of two of at least 2, not 6$",
           lambda: BlockQueue(8, 12, block=6))
