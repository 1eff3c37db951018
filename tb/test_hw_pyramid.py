"""The pyramid (``hw/pyramid.py``, ``hw/merge.py``) against ``orbacc.model.extract`` with levels.

The merge alone, on random streams against a Python statement of its rule; its table of bands
against the order of the model's records on photographs; the whole pyramid in amaranth.sim on
small frames (the cocotb regressions run 160 x 120 on Verilator, 64 x 64 on Icarus and the
640 x 480 astronaut at four levels).
"""

import random

import numpy as np
import pytest
import skimage.data

from orbacc.hw.merge import Merge, schedule
from orbacc.hw.top import OrbTop
from orbacc.model import OrbConfig, extract, records
from orbacc.model.config import ConfigError

from hwsim import raises, run
from test_hw_top import BASE, FRAMES, check, run_frames

F = records.FOOTER_FIELDS


def _bands_of(features, config):
    """The (level, band) of each record, in output order, consecutive repeats merged."""
    out = []
    for lv, y in zip(features.level.tolist(), features.y.tolist()):
        band = (lv, y // config.level_config(lv).band_rows)
        if not out or out[-1] != band:
            out.append(band)
    return out


@pytest.mark.parametrize("changes", [
    dict(width=640, height=480, levels=4),
    dict(width=640, height=480, levels=8),
    dict(width=333, height=251, levels=5, cell_size=0),
    dict(width=200, height=180, levels=3, cell_size=16, scale_factor=1.5, border=21),
], ids=["vga-4", "vga-8", "odd-rows", "odd-cells"])
def test_schedule_is_the_model_order(changes):
    """The merge's table lists every band of every level once, the bands of a level in their
    order, and the records of the model come band by band in the table's order."""
    config = OrbConfig(**changes)
    table = schedule(config)
    sizes = [config.level_config(lv).bands for lv in range(config.levels)]
    assert [table.count(lv) for lv in range(config.levels)] == sizes
    # The table as (level, band): each level's entries are its bands 0, 1, 2, ...
    seen = [0] * config.levels
    pairs = []
    for lv in table:
        pairs.append((lv, seen[lv]))
        seen[lv] += 1
    rank = {p: k for k, p in enumerate(pairs)}
    w, h = config.width, config.height
    for name in ("astronaut", "camera", "coffee"):
        img = getattr(skimage.data, name)()
        img = img if img.ndim == 2 else img[..., 1]
        img = np.ascontiguousarray(np.resize(img, (h, w)) if img.shape[0] < h or img.shape[1] < w
                                   else img[:h, :w])
        bands = _bands_of(extract(img, config), config)
        assert len(bands) == len(set(bands)), name      # a band's records come together
        ranks = [rank[b] for b in bands]
        assert ranks == sorted(ranks), name
        assert len({lv for lv, _ in bands}) == config.levels, name


def _merge_case(config, frames, seed):
    """Random band counts, records and footers of each level for ``frames`` frames; return
    the inputs and the beats the merge must give."""
    rng = random.Random(seed)
    table = schedule(config)
    streams = [[] for _ in range(config.levels)]          # (tdata, tlast) per level
    counts = [[] for _ in range(config.levels)]
    want = []
    tag = 0
    for _ in range(frames):
        for lv in table:
            n = rng.choice([0, 0, 1, 2, 3])
            counts[lv].append(n)
            for _ in range(n):
                tag += 1
                word = rng.getrandbits(records.BEAT_BITS - 7) | tag << 200
                streams[lv].append((word, 0))
                want.append((word | lv << 321, 0))
        total = {k: 0 for k in F}
        for lv in range(config.levels):
            footer = {k: rng.getrandbits(12) for k in F}
            footer["errors"] = rng.choice([0, 0, 0, 1, 4])
            streams[lv].append((records.encode_footer(footer), 1))
            want.append((records.encode_level_footer(
                lv, {k: footer[k] for k in records.LEVEL_FOOTER_FIELDS}), 0))
            for k in F:
                total[k] = total[k] | footer[k] if k == "errors" else total[k] + footer[k]
        want.append((records.encode_footer(total), 1))
    return streams, counts, want


@pytest.mark.parametrize("changes", [
    dict(levels=3), dict(levels=2, cell_size=0), dict(levels=4, width=96, height=96)],
    ids=["3-levels", "rows", "4-levels"])
def test_merge_against_its_rule(changes):
    """Two frames of random streams with random gaps and back-pressure: the merge gives each
    band's records in the table's order, the level footers and the sum."""
    config = OrbConfig(**{**BASE, **changes})
    dut = Merge(config)
    streams, counts, want = _merge_case(config, 2, seed=len(changes) + config.levels)
    got = []

    async def bench(ctx):
        rng = random.Random(7)
        pos = [0] * config.levels
        cpos = [0] * config.levels
        cycle = 0
        while len(got) < len(want):
            for lv in range(config.levels):
                rec, band = dut.records[lv], dut.bands[lv]
                live = pos[lv] < len(streams[lv]) and rng.random() < 0.7
                ctx.set(rec.tvalid, live)
                if live:
                    ctx.set(rec.tdata, streams[lv][pos[lv]][0])
                    ctx.set(rec.tlast, streams[lv][pos[lv]][1])
                live = cpos[lv] < len(counts[lv]) and rng.random() < 0.5
                ctx.set(band.valid, live)
                if live:
                    ctx.set(band.payload, counts[lv][cpos[lv]])
            ready = rng.random() < 0.6
            ctx.set(dut.m_axis.tready, ready)
            await ctx.delay(1e-9)
            if ready and ctx.get(dut.m_axis.tvalid):
                got.append((ctx.get(dut.m_axis.tdata), ctx.get(dut.m_axis.tlast)))
            for lv in range(config.levels):
                if ctx.get(dut.records[lv].tvalid) and ctx.get(dut.records[lv].tready):
                    pos[lv] += 1
                if ctx.get(dut.bands[lv].valid) and ctx.get(dut.bands[lv].ready):
                    cpos[lv] += 1
            await ctx.tick()
            cycle += 1
            assert cycle < 20 * len(want) + 1000, "the merge stopped"

    run(dut, bench)
    assert got == want


def _level_footers(config):
    def also(name, beats):
        lf = [w for w, last in beats if not last and records.is_level_footer(w)]
        assert len(lf) == config.levels and len(set(lf)) == config.levels, name
    return also


@pytest.mark.parametrize("changes,names,ready", [
    # Back to back, no reset (slow: Verilator streams 11 frames back to back at 3 levels).
    pytest.param({"levels": 2}, ["camera", "astronaut"], None, marks=pytest.mark.slow),
    # Bands of one row at every level, two engines that drop, a sink that takes a beat in three.
    ({"levels": 3, "cell_size": 0, "engines": 2}, ["noise"], lambda c: c % 3 == 0),
    # Engines by the levels' rates (4, 3, 2).
    pytest.param({"levels": 3, "engines": 4, "level_engines": "rate"}, ["astronaut"], None,
                 marks=pytest.mark.slow),
], ids=["2-levels", "3-levels-rows-drops-backpressure", "3-levels-rate-engines"])
def test_pyramid_bit_exact(changes, names, ready):
    config = OrbConfig(**{**BASE, **changes})
    check(config, names, _level_footers(config), **({"ready": ready} if ready else {}))


@pytest.mark.slow
def test_pyramid_odd_sizes():
    """Level sizes that neither the cells nor the bands divide (100 x 90, 83 x 75, 69 x 62; the
    default suite has odd level sizes on Verilator, 160 x 120 at three levels)."""
    config = OrbConfig(**{**BASE, "width": 100, "height": 90, "levels": 3})
    assert config.level_sizes == ((100, 90), (83, 75), (69, 62))
    img = skimage.data.astronaut()[..., 1][60:150, 180:280].copy()
    want = extract(img, config)
    assert set(want.level.tolist()) == {0, 1, 2}
    (beats,) = run_frames(config, [img])
    keypoints, footer = records.decode(beats)
    assert keypoints == want.records() and footer == want.footer


def test_pyramid_refusals():
    raises(ConfigError, r"^pixels_per_clock must be 1 with levels=2, not 2 \(a pyramid's "
           r"resizers take one pixel per clock\)$",
           lambda: OrbTop(OrbConfig(levels=2, pixels_per_clock=2)))
    raises(ValueError, r"^Band counts are those of one level, not of 2 levels$",
           lambda: OrbTop(OrbConfig(levels=2), band_counts=True))
    raises(ValueError, r"^Merge needs at least 2 levels, not 1$", lambda: Merge(OrbConfig()))
