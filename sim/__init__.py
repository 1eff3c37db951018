"""orbacc.sim: the host-side workflows of the generated core.

Each workflow has its own modules, and imports go one way, down this list
(``tb/test_cli.py`` checks it):

shared
    :mod:`~orbacc.sim.errors` (bad input to a command), :mod:`~orbacc.sim.files` (cache
    folder, outputs, atomic writes, hashes), :mod:`~orbacc.sim.build` (which configurations the
    generator builds, the design stamp), :mod:`~orbacc.sim.ports` (ports in Verilog text),
    :mod:`~orbacc.sim.images` (image files and ``skimage:NAME``).
generate
    :mod:`~orbacc.sim.verilog`, :mod:`~orbacc.sim.generator`, :mod:`~orbacc.sim.ip`
    (``orbacc generate``).
simulate
    :mod:`~orbacc.sim.runner`, :mod:`~orbacc.sim.cocotb_core`, :mod:`~orbacc.sim.backends`,
    :mod:`~orbacc.sim.regress` (``orbacc regress``, the ``verilator`` and ``icarus`` backends).
synthesis
    :mod:`~orbacc.sim.synth` (``orbacc synth``).
research
    :mod:`~orbacc.sim.sweep`, :mod:`~orbacc.sim.report`, :mod:`~orbacc.sim.plots`,
    :mod:`~orbacc.sim.evaluate` (``orbacc sweep``, ``report``, ``eval``).
command line
    :mod:`~orbacc.sim.cli`, the one module that imports them all.
"""
