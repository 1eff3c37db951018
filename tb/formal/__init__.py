"""Formal proofs of the core's ports and buffers (SymbiYosys); see ``docs/formal.md``.

``flow`` runs a wrapper through SymbiYosys, ``cells`` and ``video`` hold the wrappers and their
properties, ``proofs`` the table of jobs (and a command line), ``mutants`` the in-memory bugs
that the proofs must catch.
"""
