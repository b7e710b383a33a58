"""The cocotb testbench of :mod:`robocordic.sim.icarus`: a stream design's emitted Verilog driven as
:func:`robocordic.sim.testbench.run_stream` drives it (the same per-cycle valid and ready coins, the same
payloads), run by the simulator cocotb starts (Icarus Verilog).

The stimulus and the results are files named by the environment (``ROBOCORDIC_COCOTB_STIMULUS``,
``ROBOCORDIC_COCOTB_RESULT``); this module is imported by cocotb inside the simulator only.
"""

import json
import os

import cocotb
from cocotb.clock import Clock
from cocotb.triggers import FallingEdge, ReadOnly, RisingEdge

__all__ = ["stream_bench"]


@cocotb.test()
async def stream_bench(dut):
    """Offer each payload on ``i`` while its valid coin is up, take ``o`` while its ready coin is;
    write the handshakes (``I cycle``, ``O cycle payload``) and the cycle count."""
    with open(os.environ["ROBOCORDIC_COCOTB_STIMULUS"]) as f:
        stim = json.load(f)
    inputs = [int(v, 16) for v in stim["inputs"]]
    valid_coin, ready_coin = stim["valid"], stim["ready"]
    cocotb.start_soon(Clock(dut.clk, 10, unit="ns").start())
    dut.rst.value = 1
    dut.i__valid.value = 0
    dut.o__ready.value = 0
    await RisingEdge(dut.clk)
    await FallingEdge(dut.clk)
    dut.rst.value = 0
    lines, sent, received, offering = [], 0, 0, False
    for cycle in range(stim["max_cycles"]):
        if received >= stim["n_out"] and sent >= len(inputs):
            break
        if not offering and sent < len(inputs) and valid_coin[cycle] == "1":
            offering = True
            dut.i__payload.value = inputs[sent]
        ready = ready_coin[cycle] == "1"
        dut.i__valid.value = int(offering)
        dut.o__ready.value = int(ready)
        await ReadOnly()
        if offering and int(dut.i__ready.value):
            lines.append(f"I {cycle}")
            sent, offering = sent + 1, False
        if ready and int(dut.o__valid.value):
            lines.append(f"O {cycle} {int(dut.o__payload.value):x}")
            received += 1
        await FallingEdge(dut.clk)
    lines.append(f"C {cycle}")
    with open(os.environ["ROBOCORDIC_COCOTB_RESULT"], "w") as f:
        f.write("\n".join(lines) + "\n")
    assert received == stim["n_out"], f"{received} of {stim['n_out']} outputs in {cycle} cycles"
