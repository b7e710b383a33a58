"""Models: float golden models (:mod:`robocordic.sim.golden`), bit-exact integer models (:mod:`robocordic.sim.bitexact`),
and testbench helpers."""
