"""The list scheduler of the SIMD program generator (gen.program_schedule)."""

import pytest

from robocordic.gen.newton_euler_program import NewtonEulerBuilder
from robocordic.gen.program_builder import ProgramBuilder
from robocordic.gen.program_schedule import ListScheduler, mac_ops
from robocordic.gen.testrobots import chain
from robocordic.hdl.simd_isa import ACC_ACC, ACC_C, add_stages_for


@pytest.mark.parametrize("stages", [1, 2, 7])
@pytest.mark.parametrize("adder", [True, False])
def test_list_schedule_respects_latencies(stages, adder):
    """Every operation is scheduled once, a MAC chain's instructions are contiguous, and no operand
    is read before its producer's result is readable (MAC ``stages``, ADD ``add_stages`` cycles)."""
    b, _layout, tau, _ = NewtonEulerBuilder(chain(5, seed=3, prismatic="mixed"), 4).build()
    blocks, outputs = b._with_output_copies(tau)
    mac_slots, add_slots, length = ListScheduler(blocks, stages, adder, {v.index for v in outputs if v.kind == "temp"},
                                                 zero=b.zero).run()
    assert len(mac_slots) == len(add_slots) == length
    assert adder or not any(add_slots)
    readable, placed = {}, []
    for t in range(length):
        if mac_slots[t] is not None and mac_slots[t]["rd"] is not None:
            readable[mac_slots[t]["rd"].index] = t + stages
            placed.append(mac_slots[t]["blk"].index)
        if add_slots[t] is not None:
            readable[add_slots[t]["rd"].index] = t + add_stages_for(stages)
            placed.append(add_slots[t]["blk"].index)
    assert sorted(placed) == list(range(len(blocks)))
    for t in range(length):
        reads = []
        if mac_slots[t] is not None:
            op = mac_slots[t]
            reads += [op["a"], op["b"], op["c"]]
            if not op["wb"]:
                assert mac_slots[t + 1] is not None and mac_slots[t + 1]["blk"] is op["blk"]
        if add_slots[t] is not None:
            reads += [add_slots[t]["x"], add_slots[t]["y"]]
        for v in reads:
            if v.kind == "temp":
                assert readable[v.index] <= t


def test_mac_ops_of_a_chain():
    """A chain's first instruction takes the base (``c``, negated with ``cneg``), the others the
    accumulator; the last one writes and carries the fallback as ``c``."""
    b = ProgramBuilder(2)
    x, y, w = b.input("x"), b.input("y"), b.input("w")
    rd = b.chain([(1, x, y), (-1, y, y)], add=w, cneg=True, mask=0b01, fallback=x)
    blk = b.blocks[-1]
    assert blk.rd is rd
    ops = mac_ops(blk, blk.terms, b.zero)
    assert [op["acc_src"] for op in ops] == [ACC_C, ACC_ACC]
    assert [op["wb"] for op in ops] == [False, True] and [op["neg"] for op in ops] == [False, True]
    assert ops[0]["c"] is w and ops[0]["cneg"] and ops[1]["c"] is x and ops[1]["c_is_fallback"]
    assert ops[1]["rd"] is rd and ops[0]["rd"] is None and all(op["mask"] == 0b01 for op in ops)
