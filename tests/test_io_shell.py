"""hdl.io_shell: every port of the wrapped design reached through the two shift registers."""

import gc

from amaranth.hdl import Cat
from amaranth.sim import Simulator
import pytest

from robocordic.hdl.io_shell import SerialIoShell
from robocordic.hdl.ports import port_members


def test_shell_widths_and_ports(inspected_add_one):
    shell = SerialIoShell(inspected_add_one)
    shell._MustUse__silence = True                      # only inspected
    # inputs: i.payload (16), i.valid, o.ready; outputs: i.ready, o.payload (16), o.valid, flag (2), count (8)
    assert (shell.input_bits, shell.output_bits) == (18, 28)
    assert shell.flip_flops == 2 * (18 + 28)
    bare = SerialIoShell(inspected_add_one, port_registers=False)
    bare._MustUse__silence = True
    assert bare.flip_flops == 18 + 28
    assert [name for name, _v, _d in port_members(shell)] == ["serial_in", "load", "serial_out"]


@pytest.mark.parametrize("port_registers", [True, False])
def test_bits_shift_in_to_the_inputs_and_out_of_the_outputs(add_one, port_registers):
    """The word shifted in reaches the design's inputs (a cycle later through the port
    registers), and a load captures the design's outputs (as registered a cycle earlier, or
    as they are without port registers) for shifting out."""
    shell = SerialIoShell(add_one(), port_registers=port_registers)
    design = shell.design
    inputs = [v for _n, v, is_in in port_members(design) if is_in]
    outputs = Cat(*[v for _n, v, is_in in port_members(design) if not is_in])
    # i.payload = {a: 5, b: -3}, i.valid = 1, o.ready = 1: bit k of the input register, last in first
    word = 5 | ((-3 & 0xFF) << 8) | (1 << 16) | (1 << 17)
    bits = [(word >> k) & 1 for k in reversed(range(18))]
    lag = int(port_registers)
    seen = {}

    async def bench(ctx):
        for b in bits:
            ctx.set(shell.serial_in, b)
            await ctx.tick()
        seen["shifted_in"] = [ctx.get(v) for v in inputs]      # (the copy is a cycle behind)
        for _ in range(lag):
            await ctx.tick()
        seen["inputs"] = [ctx.get(v) for v in inputs]
        await ctx.tick()                    # the design registers what it was given (the shift goes on)
        seen["captured"] = ctx.get(outputs)                    # (registered by the shell now)
        for _ in range(lag):
            await ctx.tick()
        ctx.set(shell.load, 1)                                 # loaded into the shift register
        await ctx.tick()
        ctx.set(shell.load, 0)
        out = []
        for _ in range(28):
            out.append(ctx.get(shell.serial_out))
            await ctx.tick()
        seen["shifted"] = sum(b << k for k, b in enumerate(out))

    sim = Simulator(shell)
    sim.add_clock(1e-6)
    sim.add_testbench(bench)
    sim.run()
    assert seen["inputs"] == [word & 0xFFFF, 1, 1]
    assert (seen["shifted_in"] == seen["inputs"]) == (not port_registers)
    assert seen["shifted"] == seen["captured"]
    assert (seen["captured"] >> 1) & 0xFF == 6                 # o.payload.a = i.payload.a + 1


@pytest.mark.filterwarnings("ignore::amaranth.hdl.UnusedElaboratable")   # the refused instance
def test_port_registers_must_be_a_bool(inspected_add_one):
    with pytest.raises(TypeError, match="port_registers"):
        SerialIoShell(inspected_add_one, port_registers=1)
    gc.collect()                            # (its UnusedElaboratable warning here, filtered)
