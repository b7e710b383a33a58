"""The scan of gen.program_scan: operator steps and their trace, directly on a builder."""

import pytest

from robocordic.gen.program_builder import ProgramBuilder
from robocordic.gen.program_scan import OPS, combine, scan, trace_dict
from robocordic.hdl.simd_isa import Layout
from robocordic.sim.golden.recurrence import Trace, validate_trace


@pytest.mark.parametrize("direction", ["forward", "backward"])
def test_pfp_scan_phases_and_segments(direction):
    layout = Layout(6, 4)                         # 2 slots on 3 lanes: P3, two doubling steps, P5
    b = ProgramBuilder(4)
    x = [[b.input(f"e{t}_{k}") for k in range(3)] for t in range(layout.slots)]
    trace = []
    out = scan(b, layout, x, "vecsum", direction, trace)
    assert len(out) == layout.slots and all(len(c) == 3 for c in out)
    assert [phase for phase, _ in trace] == ["P3", "D1", "D2", "P5", "outputs"]
    whole = [(0, e) if direction == "forward" else (e, 5) for e in range(6)]
    assert [tuple(seg) for seg in trace[-1][1]] == whole
    d = trace_dict(layout, direction, trace)
    assert d["algorithm"] == "pfp" and d["length"] == 6 and d["processors"] == 4
    validate_trace(Trace.from_dict(d))
    # one vector sum per lane and step: 3 chains each, 4 steps
    assert len(b.blocks) == 3 * 4


def test_combine_rotation_multiplies_out_two_columns():
    b = ProgramBuilder(2)
    left = [b.input(f"l{k}") for k in range(9)]
    right = [b.input(f"r{k}") for k in range(9)]
    product = combine(b, OPS["matprod"][1], left, right, b.full, right)
    n_product = len(b.blocks)
    rotation = combine(b, OPS["rotprod"][1], left, right, b.full, right)
    assert n_product == 9 and len(product) == len(rotation) == 9
    macs = [len(blk.terms) for blk in b.blocks[n_product:]]
    assert sum(macs) == 6 * 3 + 3 * 2             # columns 0, 1 by products, column 2 as a cross product
    with pytest.raises(ValueError, match="only operand a"):
        combine(b, "sum", left[:3], right[:3], b.full, right[:3], left_src=(1, 0), right_src=(1, 0))
    with pytest.raises(ValueError, match="direction"):
        scan(b, Layout(2, 2), [left[:3]], "vecsum", "sideways")
