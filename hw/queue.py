"""A first-in first-out queue in block RAM whose reads go through the RAM's output register.

``amaranth.lib.fifo.SyncFIFOBuffered`` hands out the word in the block RAM's read latch, so
whatever reads ``r_data`` starts at the RAM's clock-to-out without its output register (5.8 ns
on ECP5 against 1.0 ns with it), and a queue deeper than one block adds the multiplexer of the
blocks' depth cascade behind it. Here the read word is registered at once, with nothing
between (the register that synthesis moves into the block, ``OUTREG`` on ECP5, ``DOB_REG`` on
UltraScale+), and goes into a small queue in flip-flops that ``r_data`` reads; the RAM is read
ahead while that small queue has room for the words in flight, so the queue still passes a
word per cycle.

=========  ====================================================================================
cycle      a word written in cycle 0 into an empty queue
=========  ====================================================================================
0          ``w_en``: written into the RAM
1          read from the RAM (its address is the oldest word's)
2          in the RAM's read latch
3          in the output register, written into the small queue
5          ``r_rdy`` (the small queue is an ``amaranth.lib.fifo.SyncFIFOBuffered``)
=========  ====================================================================================

``level`` counts every word held (RAM, reads in flight, small queue), and ``w_rdy`` is exactly
``level < depth``, so the queue holds ``depth`` of them: the reads in flight and the small
queue ``BUFFER`` at most (a read ahead is issued only into room of the small queue), the RAM
the rest. The RAM has one slot more than the ``depth - BUFFER`` it can hold, so that a write
never goes to the address read in the same cycle (block RAMs leave that word undefined on
some ports).
"""

from amaranth.hdl import Module, Mux, Signal
from amaranth.lib import wiring
from amaranth.lib.fifo import SyncFIFOBuffered
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from orbacc.model import timing as model_timing

__all__ = ["BUFFER", "READ_STAGES", "MIN_DEPTH", "BlockQueue"]


def _next(pointer, n):
    """``pointer + 1`` modulo ``n``."""
    return Mux(pointer == n - 1, 0, pointer + 1)

#: Words of the small queue after the output register: the two reads in flight, the two
#: cycles a word spends in the small queue and one more, so that the RAM is read every cycle
#: while words are taken every cycle; and the cycles from a read of the RAM to the word in
#: the small queue (latch, output register). The cycle model takes both from
#: ``orbacc.model.timing``.
BUFFER = model_timing.QUEUE_BUFFER
READ_STAGES = model_timing.QUEUE_READ_STAGES
#: The least depth: two words in the RAM and the small queue (with the reads in flight).
MIN_DEPTH = 2 + BUFFER


class BlockQueue(wiring.Component):
    """FIFO queue of ``depth`` words of ``width`` bits, ``BUFFER`` of them in flip-flops.

    Parameters
    ----------
    width : int
        Bits of a word.
    depth : int
        Words held, at least :data:`MIN_DEPTH`.

    Members
    -------
    w_data, w_en, w_rdy : write side (a word is written when ``w_en & w_rdy``).
    r_data, r_rdy, r_en : read side (the oldest word, taken when ``r_en & r_rdy``).
    level : Out(range(depth + 1))
        Words held.
    """

    def __init__(self, width, depth):
        if not isinstance(width, int) or width < 1:
            raise TypeError(f"Width must be a positive integer, not {width!r}")
        if not isinstance(depth, int) or depth < MIN_DEPTH:
            raise ValueError(f"Depth must be an integer of at least {MIN_DEPTH}, not {depth!r}")
        self._width, self._depth = width, depth
        super().__init__({
            "w_data": In(width), "w_en": In(1), "w_rdy": Out(1),
            "r_data": Out(width), "r_rdy": Out(1), "r_en": In(1),
            "level": Out(range(depth + 1)),
        })

    @property
    def width(self):
        return self._width

    @property
    def depth(self):
        return self._depth

    def elaborate(self, platform):
        m = Module()
        n = self._depth - BUFFER + 1                     # slots of the RAM
        m.submodules.storage = mem = Memory(shape=self._width, depth=n, init=[])
        wr, rd = mem.write_port(), mem.read_port(transparent_for=())
        m.submodules.buffer = buf = SyncFIFOBuffered(width=self._width, depth=BUFFER)

        produce = Signal(range(n), name="produce")
        consume = Signal(range(n), name="consume")
        stored = Signal(range(n + 1), name="stored")
        write = Signal(name="write")
        issue = Signal(name="issue")
        latched = Signal(name="latched")              # a read's word is in the RAM's latch
        loaded = Signal(name="loaded")                # ... in the output register
        word = Signal(self._width, name="word")       # the output register
        room = Signal(range(BUFFER + 1), name="room", init=BUFFER)
        m.d.comb += [
            self.w_rdy.eq(self.level < self._depth),
            write.eq(self.w_en & self.w_rdy),
            wr.en.eq(write), wr.addr.eq(produce), wr.data.eq(self.w_data),
            # Read ahead while the small queue has room for this read and those in flight:
            # ``room`` counts it as a register (BUFFER less the small queue's words and the
            # reads in flight), so the read needs no adder.
            issue.eq((stored != 0) & (room != 0)),
            rd.en.eq(issue), rd.addr.eq(consume),
        ]
        with m.If(write):
            m.d.sync += produce.eq(_next(produce, n))
        with m.If(issue):
            m.d.sync += consume.eq(_next(consume, n))
        taken = Signal(name="taken")
        m.d.comb += taken.eq(buf.r_en & buf.r_rdy)
        m.d.sync += [stored.eq(stored + write - issue), latched.eq(issue), loaded.eq(latched),
                     word.eq(rd.data), room.eq(room - issue + taken)]
        m.d.comb += [
            buf.w_en.eq(loaded), buf.w_data.eq(word),
            self.r_data.eq(buf.r_data), self.r_rdy.eq(buf.r_rdy), buf.r_en.eq(self.r_en),
            # The words out of the RAM are those the small queue has no room for.
            self.level.eq(stored + BUFFER - room),
        ]
        return m
