"""The dataflow core in simulation: bit for bit with the model, interval and latency as planned."""

import numpy as np
import pytest

from robocordic.gen.ne_dataflow import dataflow_inputs, dataflow_outputs, dataflow_plan
from robocordic.gen.robot import load_robot
from robocordic.gen.testrobots import chain, random_states
from robocordic.hdl.dataflow import DataflowCore
from robocordic.hdl.dataflow_plan import DataflowOp, DataflowPlan
from robocordic.sim.bitexact import dataflow as model
from robocordic.sim.dataflow_run import run_core
from robocordic.sim.golden.dynamics import ne_base


def _rtl_matches_model(plan, codes, **kw):
    """Run the core on ``codes`` (``run_core``'s handshake options ``kw``), assert its words and
    overflow flags equal the bit-exact model's; return the model's ``(words, flags)`` and the run."""
    out, ovf, run = run_core(plan, codes, **kw)
    want, want_ovf = model.run(plan, codes)
    np.testing.assert_array_equal(out, want)
    np.testing.assert_array_equal(ovf, want_ovf)
    return want, want_ovf, run


def test_puma_rtl_equals_model_under_backpressure():
    robot = load_robot("puma560")
    plan = dataflow_plan(robot, multipliers=16)
    q, qd, qdd = random_states(robot, 10, seed=8)
    codes = dataflow_inputs(plan, robot, q, qd, qdd)
    want, want_ovf, run = _rtl_matches_model(plan, codes, in_valid_prob=0.6, out_ready_prob=0.5, seed=3)
    tau = dataflow_outputs(plan, want)
    ref = ne_base(robot, q, qd, qdd)
    assert np.abs(tau - ref).max() / np.abs(ref).max() < 1e-6
    assert min(np.diff(run.in_cycles)) >= plan.ii


def test_full_rate_interval_and_latency_are_the_properties():
    robot = chain(2, seed=3)
    plan = dataflow_plan(robot, multipliers=5)
    core = DataflowCore(plan)
    core._MustUse__silence = True          # only its properties: run_core builds its own
    q, qd, qdd = random_states(robot, 8, seed=1)
    codes = dataflow_inputs(plan, robot, q, qd, qdd)
    out, ovf, run = run_core(plan, codes)
    np.testing.assert_array_equal(out, model.run(plan, codes)[0])
    assert set(np.diff(run.in_cycles)) == {core.initiation_interval}
    assert run.out_cycles[0] - run.in_cycles[0] == core.latency
    assert set(np.diff(run.out_cycles)) == {core.initiation_interval}


def test_clusters_rtl_equals_model_and_latency_is_the_property():
    # two clusters of two unit pairs: remote operands and inputs through import registers
    robot = chain(3, seed=3)
    plan = dataflow_plan(robot, multipliers=4, cluster=2)
    assert any(plan.delay(s, op) for op in plan.ops for s in (op.a, op.b) if s[0] == "op")
    core = DataflowCore(plan)
    core._MustUse__silence = True
    q, qd, qdd = random_states(robot, 6, seed=4)
    codes = dataflow_inputs(plan, robot, q, qd, qdd)
    out, ovf, run = run_core(plan, codes, in_valid_prob=0.7, out_ready_prob=0.6, seed=2)
    np.testing.assert_array_equal(out, model.run(plan, codes)[0])
    out, ovf, run = run_core(plan, codes)
    assert run.out_cycles[0] - run.in_cycles[0] == core.latency


def test_link_clusters_rtl_equals_model_and_golden():
    # a cluster per link (sizes differ): the RTL bit for bit with the model, the torques with NE
    robot = chain(3, seed=5)
    plan = dataflow_plan(robot, multipliers=6, cluster="links")
    assert isinstance(plan.cluster, tuple) and sum(plan.cluster) == plan.multipliers <= 6
    q, qd, qdd = random_states(robot, 6, seed=6)
    codes = dataflow_inputs(plan, robot, q, qd, qdd)
    out, ovf, run = run_core(plan, codes, in_valid_prob=0.8, out_ready_prob=0.7, seed=4)
    np.testing.assert_array_equal(out, model.run(plan, codes)[0])
    ref = ne_base(robot, q, qd, qdd)
    assert np.abs(dataflow_outputs(plan, out) - ref).max() / np.abs(ref).max() < 1e-5


def test_one_sample_per_cycle_and_overflow():
    robot = chain(1, seed=2)
    plan = dataflow_plan(robot, multipliers=64, adders=64, width=16)
    assert plan.ii == 1
    q, qd, qdd = random_states(robot, 12, seed=2)
    qd = qd.copy()
    frac = plan.input_fracs[plan.input_names.index("qd1")]
    qd[3:5] = 0.95 * 2.0 ** (plan.width - 1 - frac)          # squared rates overflow
    codes = dataflow_inputs(plan, robot, q, qd, qdd)
    want, want_ovf, run = _rtl_matches_model(plan, codes, out_ready_prob=0.7, seed=5)
    assert want_ovf[3:5].all() and not want_ovf[:3].any()


@pytest.mark.parametrize("shift", [0, 1, 7, 10, 11, 13, 19])
def test_product_rounding_and_overflow_at_every_shift(shift):
    # one product of two 10-bit words: the words at and near the ends of the range and random ones,
    # so the product's rounded value lands on both sides of the 10-bit range at each shift
    W = 10
    plan = DataflowPlan("mul", W, 1, (DataflowOp("mul", ("input", 0), ("input", 1), shift, 0, 0),),
                        {"mul": 1, "add": 0}, ("x", "y"), (0, 0), (("op", 0),), ("p",), (0,))
    edge = [-(1 << (W - 1)), -(1 << (W - 1)) + 1, -(1 << (W // 2)), -1, 0, 1, 1 << (W // 2), (1 << (W - 1)) - 1]
    rng = np.random.default_rng(shift)
    codes = np.array([(a, b) for a in edge for b in edge] +
                     rng.integers(-(1 << (W - 1)), 1 << (W - 1), size=(40, 2)).tolist())
    want, want_ovf, _ = _rtl_matches_model(plan, codes)
    assert want_ovf.any() or shift >= 2 * W - 1 - W       # the edges overflow where a product can


@pytest.mark.filterwarnings("ignore::amaranth.hdl.UnusedElaboratable")   # never elaborated
def test_plan_type_is_checked():
    with pytest.raises(TypeError, match="plan must be a DataflowPlan"):
        DataflowCore({"ops": []})


@pytest.mark.parametrize("kind, shift", [("muladd", 0), ("muladd", 7), ("mulsub", 10), ("mulsub", 13)])
def test_multiply_add_is_the_product_then_the_sum_bit_for_bit(kind, shift):
    # x * y rounded by shift, then +- z, on 10-bit words: the multiply-add (one multiplier, its
    # fourth stage) against the multiplication and the addition it stands for, overflow of either
    # step included; a second multiply-add one slot later keeps the product register busy
    W = 10
    mk = lambda ops, units: DataflowPlan("fma", W, 2, ops, units, ("x", "y", "z"), (0, 0, 0), (("op", len(ops) - 1),),
                                         ("r",), (0,))
    fused = mk((DataflowOp("mul", ("input", 1), ("input", 2), 3, 0, 1),
                DataflowOp(kind, ("input", 0), ("input", 1), shift, 0, 0, c=("input", 2)),
                DataflowOp("add", ("op", 1), ("op", 0), 0, 0, 4)), {"mul": 1, "add": 1})
    pair = mk((DataflowOp("mul", ("input", 1), ("input", 2), 3, 0, 1),
               DataflowOp("mul", ("input", 0), ("input", 1), shift, 1, 0),
               DataflowOp("add" if kind == "muladd" else "sub", ("op", 1), ("input", 2), 0, 0, 3),
               DataflowOp("add", ("op", 2), ("op", 0), 0, 1, 4)), {"mul": 2, "add": 2})
    edge = [-(1 << (W - 1)), -(1 << (W - 1)) + 1, -(1 << (W // 2)), -1, 0, 1, 1 << (W // 2), (1 << (W - 1)) - 1]
    rng = np.random.default_rng(shift)
    codes = np.array([(a, b, c) for a in edge for b in edge for c in edge[::3]] +
                     rng.integers(-(1 << (W - 1)), 1 << (W - 1), size=(40, 3)).tolist())
    want, want_ovf = model.run(pair, codes)
    got, got_ovf = model.run(fused, codes)
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(got_ovf, want_ovf)
    assert want_ovf.any() and not want_ovf.all()
    out, ovf, _ = run_core(fused, codes, out_ready_prob=0.8, seed=1)
    np.testing.assert_array_equal(out, want)
    np.testing.assert_array_equal(ovf, want_ovf)


@pytest.mark.parametrize("most", [None, 5])
def test_multiply_adds_in_link_clusters_rtl_equals_model_and_golden(most):
    robot = load_robot("puma560")
    plan = dataflow_plan(robot, multipliers=24, width=26, cluster="links", fuse=True, max_cluster=most)
    assert plan.n_fused > 100 and plan.adders < plan.multipliers
    q, qd, qdd = random_states(robot, 5, seed=6)
    codes = dataflow_inputs(plan, robot, q, qd, qdd)
    want, want_ovf, _ = _rtl_matches_model(plan, codes, in_valid_prob=0.8, out_ready_prob=0.7, seed=4)
    ref = ne_base(robot, q, qd, qdd)
    assert np.abs(dataflow_outputs(plan, want) - ref).max() / np.abs(ref).max() < 1e-5
