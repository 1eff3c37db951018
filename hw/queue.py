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

A RAM deeper than :data:`BLOCK` words is built as blocks of that many, one ``Memory`` each
(``storage0``, ``storage1``, ...), each read into an output register of its own; the block of
the read is selected after those registers, as the word goes into the small queue. So the
multiplexer of a depth cascade never lies between a block RAM and its output register (on
ECP5 that multiplexer kept Yosys from using ``OUTREG``, and was the keypoint queue's worst
path), and the reads still take :data:`READ_STAGES` cycles.

``level`` counts every word held (RAM, reads in flight, small queue; a register), and
``w_rdy`` is exactly ``level < depth`` (from registers too), so the queue holds ``depth`` of them: the reads in flight and the small
queue ``BUFFER`` at most (a read ahead is issued only into room of the small queue), the RAM
the rest. The RAM has one slot more than the ``depth - BUFFER`` it can hold, so that a write
never goes to the address read in the same cycle (block RAMs leave that word undefined on
some ports).
"""

from amaranth.hdl import Array, Module, Mux, Signal
from amaranth.lib import wiring
from amaranth.lib.fifo import SyncFIFOBuffered
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from orbacc.model import timing as model_timing

__all__ = ["BUFFER", "READ_STAGES", "MIN_DEPTH", "BLOCK", "BlockQueue"]


def _next(pointer, n):
    """``pointer + 1`` modulo ``n``."""
    return Mux(pointer == n - 1, 0, pointer + 1)


def _count(value, up, down):
    """``value + up - down`` as an increment and a decrement side by side, then a choice: two
    adders in series were the queue's longest path on ECP5."""
    return Mux(up & ~down, value + 1, Mux(down & ~up, value - 1, value))

#: Words of the small queue after the output register: the two reads in flight, the two
#: cycles a word spends in the small queue and one more, so that the RAM is read every cycle
#: while words are taken every cycle; and the cycles from a read of the RAM to the word in
#: the small queue (latch, output register). The cycle model takes both from
#: ``orbacc.model.timing``.
BUFFER = model_timing.QUEUE_BUFFER
READ_STAGES = model_timing.QUEUE_READ_STAGES
#: The least depth: two words in the RAM and the small queue (with the reads in flight).
MIN_DEPTH = 2 + BUFFER
#: Words of each block of the RAM (a power of two): 512 x 36 is one ECP5 EBR and one
#: UltraScale+ RAMB18 at their widest.
BLOCK = 512


class BlockQueue(wiring.Component):
    """FIFO queue of ``depth`` words of ``width`` bits, ``BUFFER`` of them in flip-flops.

    Parameters
    ----------
    width : int
        Bits of a word.
    depth : int
        Words held, at least :data:`MIN_DEPTH`.
    block : int
        Words of each block of the RAM, a power of two (:data:`BLOCK` by default; tests use
        small blocks).

    Members
    -------
    w_data, w_en, w_rdy : write side (a word is written when ``w_en & w_rdy``).
    r_data, r_rdy, r_en : read side (the oldest word, taken when ``r_en & r_rdy``).
    level : Out(range(depth + 1))
        Words held.
    """

    def __init__(self, width, depth, *, block=BLOCK):
        if not isinstance(width, int) or width < 1:
            raise TypeError(f"Width must be a positive integer, not {width!r}")
        if not isinstance(depth, int) or depth < MIN_DEPTH:
            raise ValueError(f"Depth must be an integer of at least {MIN_DEPTH}, not {depth!r}")
        if not isinstance(block, int) or block < 2 or block & (block - 1):
            raise ValueError(f"Block must be a power of two of at least 2, not {block!r}")
        self._width, self._depth, self._block = width, depth, block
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
        m.submodules.buffer = buf = SyncFIFOBuffered(width=self._width, depth=BUFFER)

        produce = Signal(range(n), name="produce")
        consume = Signal(range(n), name="consume")
        stored = Signal(range(n + 1), name="stored")
        write = Signal(name="write")
        issue = Signal(name="issue")
        latched = Signal(name="latched")              # a read's word is in the RAM's latch
        loaded = Signal(name="loaded")                # ... in the output register
        room = Signal(range(BUFFER + 1), name="room", init=BUFFER)
        # level as a counter, and whether it is at the depth or one short of it as registers:
        # w_rdy compares nothing (the sum of the RAM's and the small queue's words and the
        # comparison with the depth, then the counters, were a chain of four carry chains).
        full = Signal(name="full")
        almost = Signal(name="almost_full")
        m.d.comb += [
            self.w_rdy.eq(~full),
            write.eq(self.w_en & self.w_rdy),
            # Read ahead while the small queue has room for this read and those in flight:
            # ``room`` counts it as a register (BUFFER less the small queue's words and the
            # reads in flight), so the read needs no adder.
            issue.eq((stored != 0) & (room != 0)),
        ]
        # The blocks: pointer bits below ``low`` address a word within a block, the rest the
        # block. Every block is read at the oldest word's address; the output register of the
        # block the word is in is picked two cycles later.
        low = (self._block - 1).bit_length()
        blocks = -(-n // self._block)
        words = []
        for k in range(blocks):
            size = min(self._block, n - k * self._block)
            mem = Memory(shape=self._width, depth=size, init=[])
            m.submodules["storage" if blocks == 1 else f"storage{k}"] = mem
            wr, rd = mem.write_port(), mem.read_port(transparent_for=())
            mine = (produce[low:] == k) if blocks > 1 else 1
            out = Signal(self._width, name="word" if blocks == 1 else f"word{k}")
            m.d.comb += [wr.en.eq(write & mine), wr.addr.eq(produce[:low]),
                         wr.data.eq(self.w_data), rd.en.eq(issue), rd.addr.eq(consume[:low])]
            m.d.sync += out.eq(rd.data)                   # the block's output register
            words.append(out)
        if blocks == 1:
            word = words[0]
        else:
            which = [Signal(range(blocks), name=f"block_{stage}") for stage in ("latched", "loaded")]
            m.d.sync += [which[0].eq(consume[low:]), which[1].eq(which[0])]
            word = Signal(self._width, name="word")
            padded = words + [words[-1]] * ((1 << len(which[0])) - blocks)
            m.d.comb += word.eq(Array(padded)[which[1]])
        with m.If(write):
            m.d.sync += produce.eq(_next(produce, n))
        with m.If(issue):
            m.d.sync += consume.eq(_next(consume, n))
        taken = Signal(name="taken")
        m.d.comb += taken.eq(buf.r_en & buf.r_rdy)
        m.d.sync += [stored.eq(_count(stored, write, issue)), latched.eq(issue),
                     loaded.eq(latched), room.eq(_count(room, taken, issue)),
                     self.level.eq(_count(self.level, write, taken))]
        grow, shrink = write & ~taken, taken & ~write
        with m.If(grow):
            m.d.sync += [full.eq(almost), almost.eq(self.level == self._depth - 2)]
        with m.Elif(shrink):
            m.d.sync += [full.eq(0), almost.eq(full)]
        m.d.comb += [
            buf.w_en.eq(loaded), buf.w_data.eq(word),
            self.r_data.eq(buf.r_data), self.r_rdy.eq(buf.r_rdy), buf.r_en.eq(self.r_en),
        ]
        return m
