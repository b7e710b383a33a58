"""A stream design's emitted Verilog under Icarus Verilog, driven by cocotb: a second simulator of the
Verilog users take away, beside Verilator (:mod:`robocordic.sim.verilator`).

:func:`run_icarus` emits the design as module ``top`` (:func:`robocordic.sim.verilator.emit_top_verilog`),
builds it with ``iverilog`` through cocotb's runner, runs the cocotb testbench
:func:`robocordic.sim.cocotb_bench.stream_bench` with the stimulus of :func:`robocordic.sim.testbench.run_stream`
(:func:`robocordic.sim.stream_run.stream_coins`, the same seed gives the same cycles) and returns a
:class:`robocordic.sim.stream_run.StreamRun`, so its outputs compare with the Amaranth simulation and the
bit-exact models directly.  Needs cocotb (PyPI) and Icarus Verilog (Debian ``iverilog``).
"""

import json
import os
import shutil
import time
from pathlib import Path

from amaranth.hdl import Shape, ShapeCastable

from robocordic.sim.stream_run import (StreamRun, design_timing, flatten_payload, payload_shape,
                                       payload_to_python, stream_coins)
from robocordic.sim.verilator import emit_top_verilog

__all__ = ["icarus_available", "run_icarus"]


def icarus_available():
    """True when ``iverilog``/``vvp`` are on PATH and cocotb imports."""
    if shutil.which("iverilog") is None or shutil.which("vvp") is None:
        return False
    try:
        import cocotb_tools.runner  # noqa: F401  (optional dependency)
    except ImportError:
        return False
    return True


def _decode(shape, raw):
    if isinstance(shape, ShapeCastable):
        return payload_to_python(shape.from_bits(raw))
    shape = Shape.cast(shape)
    return raw - (1 << shape.width) if shape.signed and raw >> (shape.width - 1) else raw


def run_icarus(component, inputs, *, build_dir, in_valid_prob=1.0, out_ready_prob=1.0, seed=0,
               max_cycles=None):
    """Simulate ``component`` (streams ``i`` and ``o``) on payloads ``inputs`` under Icarus Verilog.

    Parameters are those of :func:`robocordic.sim.testbench.run_stream` (same coins for the same ``seed``);
    ``build_dir`` holds the Verilog, the simulator build and the stimulus.  Returns a
    :class:`robocordic.sim.stream_run.StreamRun` (``seconds``: the simulation, not the build).
    """
    from cocotb_tools.runner import get_runner
    build_dir = Path(build_dir).resolve()
    build_dir.mkdir(parents=True, exist_ok=True)
    valid, ready, max_cycles = stream_coins(len(inputs), len(inputs), in_valid_prob, out_ready_prob, seed,
                                            max_cycles, *design_timing(component))
    i_shape, o_shape = payload_shape(component.i), payload_shape(component.o)
    (build_dir / "top.v").write_text(emit_top_verilog(component))
    stimulus, result = build_dir / "stimulus.json", build_dir / "result.txt"
    stimulus.write_text(json.dumps({
        "inputs": [f"{flatten_payload(i_shape, v):x}" for v in inputs], "n_out": len(inputs),
        "max_cycles": max_cycles, "valid": "".join("1" if c else "0" for c in valid),
        "ready": "".join("1" if c else "0" for c in ready)}))
    runner = get_runner("icarus")
    runner.build(sources=[build_dir / "top.v"], hdl_toplevel="top", build_dir=build_dir / "sim",
                 timescale=("1ns", "1ps"), log_file=build_dir / "build.log")
    start = time.perf_counter()
    runner.test(test_module="robocordic.sim.cocotb_bench", hdl_toplevel="top",
                build_dir=build_dir / "sim", test_dir=build_dir, log_file=build_dir / "test.log",
                extra_env={"ROBOCORDIC_COCOTB_STIMULUS": str(stimulus),
                           "ROBOCORDIC_COCOTB_RESULT": str(result),
                           "PYTHONPATH": os.pathsep.join(filter(None, [os.environ.get("PYTHONPATH")]))})
    seconds = time.perf_counter() - start
    run = StreamRun(outputs=[], in_cycles=[], out_cycles=[], cycles=0, seconds=seconds)
    for line in (result.read_text() if result.exists() else "").splitlines():
        kind, *rest = line.split()
        if kind == "I":
            run.in_cycles.append(int(rest[0]))
        elif kind == "O":
            run.out_cycles.append(int(rest[0]))
            run.outputs.append(_decode(o_shape, int(rest[1], 16)))
        elif kind == "C":
            run.cycles = int(rest[0])
    if len(run.outputs) != len(inputs):
        raise RuntimeError(f"run_icarus: {len(run.outputs)} of {len(inputs)} outputs; log "
                           f"{build_dir / 'test.log'}")
    return run
