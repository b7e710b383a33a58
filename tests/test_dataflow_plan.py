"""The dataflow plan: its checks, its timing and the histories it asks of the hardware."""

import pytest

from robocordic.hdl.dataflow_plan import ADDEND_READ, REMOTE_DELAY, DataflowOp, DataflowPlan, LATENCY, operand_reads


def _plan(ops, ii=2, units=None, outputs=(("op", 0),)):
    return DataflowPlan(name="t", width=16, ii=ii, ops=tuple(ops), units=units or {"mul": 1, "add": 1},
                        input_names=("x", "y"), input_fracs=(8, 8), outputs=tuple(outputs),
                        output_names=tuple(f"o{i}" for i in range(len(outputs))),
                        output_fracs=tuple(8 for _ in outputs))


def test_ready_and_history():
    mul = DataflowOp("mul", ("input", 0), ("input", 1), 8, 0, 0)
    add = DataflowOp("add", ("op", 0), ("input", 0), 0, 0, LATENCY["mul"] + 3)
    p = _plan([mul, add], ii=2, outputs=(("op", 1), ("op", 0)))
    assert p.ready(("op", 0)) == LATENCY["mul"]
    assert p.output_time == add.time + LATENCY["add"] + 1
    h = p.history()
    assert LATENCY["mul"] == 3 and LATENCY["add"] == 1     # the hand figures below assume these
    # the product (ready 3) is read at 6 and as an output at 8: (8 - 3 - 1) // 2 + 1 = 3 places
    assert h[("op", 0)] == 3
    # input 0 is read at cycle 0 (directly) and at cycle 6: (6 - 1) // 2 + 1 = 3 places
    assert h[("input", 0)] == 3
    assert p.counts == {"mul": 1, "add": 1} and p.n_mul == 1 and p.initiation_interval == 2


@pytest.mark.parametrize("ops, units, message", [
    ([DataflowOp("mul", ("input", 0), ("input", 1), 0, 0, 0),
      DataflowOp("mul", ("input", 0), ("input", 0), 0, 0, 2)], None, "share mul unit 0 at slot 0"),
    ([DataflowOp("mul", ("input", 0), ("input", 1), 0, 0, 0),
      DataflowOp("add", ("op", 0), ("input", 1), 0, 0, 1)], None, f"readable there only from cycle {LATENCY['mul']}"),
    ([DataflowOp("mul", ("input", 0), ("input", 5), 0, 0, 0)], None, "input 5 outside"),
    ([DataflowOp("mul", ("input", 0), ("input", 1), 0, 1, 0)], None, "unit 1 outside 0..0"),
    ([DataflowOp("add", ("input", 0), ("input", 1), 3, 0, 0)], None, "shift 3"),
    ([DataflowOp("mul", ("input", 0), ("const", 1 << 15), 0, 0, 0)], None, "does not fit 16 bits"),
    ([DataflowOp("div", ("input", 0), ("input", 1), 0, 0, 0)], None, "kind must be one of"),
])
def test_bad_plans(ops, units, message):
    with pytest.raises(ValueError, match=message):
        _plan(ops, units=units)


def test_clusters_delay_remote_operands_and_inputs():
    mul = DataflowOp("mul", ("input", 0), ("input", 1), 8, 0, 1)
    near = DataflowOp("add", ("op", 0), ("const", 1), 0, 0, 1 + LATENCY["mul"])
    far = DataflowOp("add", ("op", 0), ("const", 1), 0, 1, 1 + LATENCY["mul"])
    units = {"mul": 2, "add": 2}
    make = lambda ops, cluster: DataflowPlan("t", 16, 2, tuple(ops), units, ("x", "y"), (8, 8), (("op", 1),),
                                             ("o",), (8,), cluster=cluster)
    assert make([mul, near], 1).delay(("op", 0), near) == 0
    assert make([mul, far], 0).delay(("op", 0), far) == 0          # one cluster: no imports
    with pytest.raises(ValueError, match=f"readable there only from cycle {2 + LATENCY['mul']}"):
        make([mul, far], 1)                                           # unit 1 is another cluster
    p = make([mul, DataflowOp("add", ("op", 0), ("const", 1), 0, 1, 2 + LATENCY["mul"])], 1)
    assert p.delay(("op", 0), p.ops[1]) == REMOTE_DELAY == 1
    with pytest.raises(ValueError, match="readable there only from cycle 1"):
        make([DataflowOp("mul", ("input", 0), ("input", 1), 8, 0, 0), near], 1)
    with pytest.raises(ValueError, match="cluster must be an integer >= 0"):
        make([mul, near], -1)


def test_bad_width_and_ii():
    op = DataflowOp("mul", ("input", 0), ("input", 1), 0, 0, 0)
    with pytest.raises(ValueError, match="width must be an integer in 8..32"):
        DataflowPlan("t", 40, 1, (op,), {"mul": 1}, ("x", "y"), (8, 8), (("op", 0),), ("o",), (8,))
    with pytest.raises(ValueError, match="ii must be an integer >= 1"):
        _plan([op], ii=0)


def test_imports_carry_a_remote_register_and_histories_stay_with_the_reader():
    # one unit pair per cluster: the product (cluster 0, its inputs imported: issued at 1, ready at
    # 1 + 3) is read by cluster 1 in the cycle after it is ready and ii + 2 cycles later; the
    # input word y by cluster 1 four cycles after its import holds it
    ii, r = 4, 1 + LATENCY["mul"]
    mul = DataflowOp("mul", ("input", 0), ("input", 1), 8, 0, 1)
    soon = DataflowOp("add", ("op", 0), ("input", 1), 0, 1, r + 1)
    late = DataflowOp("add", ("op", 0), ("const", 1), 0, 1, r + 1 + ii + 2)
    p = DataflowPlan("t", 16, ii, (mul, soon, late), {"mul": 1, "add": 2}, ("x", "y"), (8, 8), (("op", 2),),
                     ("o",), (8,), cluster=1)
    assert p.source(("input", 0), mul) == ("import", 0, ("input", 0))
    assert p.source(("op", 0), soon) == ("import", 1, ("result", "mul", 0))
    # ii + 2 cycles after the import holds it: one sample back in the reader's own history
    assert p.source(("op", 0), late) == ("import", 1, ("op", 0), 1)
    assert p.source(("input", 1), soon) == ("import", 1, ("input", 1), 0)
    assert p.import_history() == {(1, ("op", 0)): 2, (1, ("input", 1)): 1}
    assert p.imports() == {(0, ("input", 0)), (0, ("input", 1)), (1, ("result", "mul", 0)), (1, ("input", 1))}
    # the maker keeps no history for reads from another cluster
    assert p.history()[("op", 0)] == 0


def test_multiply_add_reads_its_addend_when_its_product_is_there():
    # muladd issued at 0 reads x, y then and the addend (the add, ready at 1) at ADDEND_READ
    add = DataflowOp("add", ("input", 0), ("input", 1), 0, 0, 0)
    fma = DataflowOp("muladd", ("input", 0), ("input", 1), 8, 0, 0, c=("op", 0))
    p = _plan([add, fma], ii=2, outputs=(("op", 1),))
    assert ADDEND_READ == LATENCY["mul"] and LATENCY["muladd"] == LATENCY["mul"] + 1
    assert [(port, t) for port, _, t in operand_reads(fma)] == [("a", 0), ("b", 0), ("c", ADDEND_READ)]
    assert p.ready(("op", 1)) == LATENCY["muladd"]
    assert p.place(("op", 1), 4) == ("result", "mac", 0)       # the multiplier's second result register
    # the add's result (ready 1) is read at 3: (3 - 1 - 1) // 2 = 0, its first history place
    assert p.source(("op", 0), fma, ADDEND_READ) == ("history", ("op", 0), 0)
    assert p.history()[("op", 0)] == 1 and p.counts == {"mul": 1, "add": 1} and p.n_fused == 1
    assert ("mul", 0, "c") in p.operand_sources()


@pytest.mark.parametrize("ops, message", [
    ([DataflowOp("muladd", ("input", 0), ("input", 1), 0, 0, 0)], "a muladd needs an addend c"),
    ([DataflowOp("mul", ("input", 0), ("input", 1), 0, 0, 0, c=("input", 0))], "a mul has no addend c"),
    # an addend ready at 3 (a product issued at 0) read at ADDEND_READ = 3 of an op issued at -1 + 1
    ([DataflowOp("mul", ("input", 0), ("input", 1), 0, 0, 0),
      DataflowOp("mulsub", ("input", 0), ("input", 1), 0, 0, 1, c=("op", 2))], "must be an earlier operation"),
])
def test_bad_multiply_adds(ops, message):
    with pytest.raises(ValueError, match=message):
        _plan(ops, units={"mul": 1, "add": 1})


def test_multiply_add_addend_timing_is_checked():
    # the product is ready at 1 + 3 = 4; a multiply-add on the other multiplier issued at 0 would
    # read it at ADDEND_READ = 3, one issued at 1 reads it in time
    mul = DataflowOp("mul", ("input", 0), ("input", 1), 0, 0, 1)
    early = DataflowOp("muladd", ("input", 0), ("input", 1), 0, 1, 0, c=("op", 0))
    with pytest.raises(ValueError, match=rf"reads \('op', 0\) at cycle {ADDEND_READ} \(port c\), readable "
                                         rf"there only from cycle {1 + LATENCY['mul']}"):
        _plan([mul, early], ii=4, units={"mul": 2, "add": 0})
    ok = DataflowOp("muladd", ("input", 0), ("input", 1), 0, 1, 1, c=("op", 0))
    assert _plan([mul, ok], ii=4, units={"mul": 2, "add": 0}).ready(("op", 1)) == 1 + LATENCY["muladd"]


def test_clusters_per_class():
    # three multipliers in two clusters (2 + 1), one adder, in the second cluster
    ops = (DataflowOp("mul", ("input", 0), ("input", 1), 8, 2, 1),
           DataflowOp("add", ("op", 0), ("const", 1), 0, 0, 1 + LATENCY["mul"]))
    p = DataflowPlan("t", 16, 2, ops, {"mul": 3, "add": 1}, ("x", "y"), (8, 8), (("op", 1),), ("o",), (8,),
                     cluster={"mul": (2, 1), "add": (0, 1)})
    assert [p.home(u, "mul") for u in range(3)] == [0, 0, 1] and p.home(0, "add") == 1
    assert p.delay(("op", 0), ops[1]) == 0
    with pytest.raises(ValueError, match="cluster as a dict must give"):
        DataflowPlan("t", 16, 2, ops, {"mul": 3, "add": 1}, ("x", "y"), (8, 8), (("op", 1),), ("o",), (8,),
                     cluster={"mul": (2, 1), "add": (1,)})
