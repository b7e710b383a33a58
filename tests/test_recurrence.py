"""Recurrence solvers and traces: against numpy prefix/suffix products and the paper's step counts."""

import json
import math

import numpy as np
import pytest

from robocordic.sim.golden import vec3
from robocordic.sim.golden.recurrence import (DIRECTIONS, Op, Recurrence, Step, Trace, TraceError, doubling_trace, execute,
                                   make_trace, pfp_paper_time, pfp_trace, serial_trace, solve, validate_trace)


def all_traces(L):
    yield serial_trace(L, "forward")
    for d in DIRECTIONS:
        yield serial_trace(L, d)
        for p in (None, 1, 2, 3, 7):
            yield doubling_trace(L, p, d)
        for p in range(1, L + 2):
            yield pfp_trace(L, p, d)
            yield pfp_trace(L, p, d, blocks="balanced")


@pytest.mark.parametrize("L", list(range(1, 18)) + [33])
def test_every_trace_obeys_the_format(L):
    for trace in all_traces(L):
        validate_trace(trace)
        # every output x[k] exists exactly once, every element is read or is itself an output
        assert len(trace.outputs) == L
        for step in trace.steps:
            assert 1 <= len(step.ops) <= trace.processors


def _random_matrices(L, N, rng):
    return rng.normal(size=(L, N, 3, 3))


@pytest.mark.parametrize("L", [1, 2, 3, 6, 7, 8, 13])
def test_solvers_give_numpy_prefix_and_suffix_products(L):
    rng = np.random.default_rng(L)
    mats = _random_matrices(L, 4, rng)
    vecs = rng.normal(size=(L, 4, 3))
    fwd = [mats[0]]
    for k in range(1, L):
        fwd.append(fwd[-1] @ mats[k])
    bwd = [None] * L
    bwd[L - 1] = mats[L - 1]
    for k in range(L - 2, -1, -1):
        bwd[k] = mats[k] @ bwd[k + 1]
    vsum_b = np.cumsum(vecs[::-1], axis=0)[::-1]
    for trace in all_traces(L):
        rec = Recurrence("m", "matrix_product", trace.direction, [vec3.mat_from_array(m) for m in mats])
        out = np.array([vec3.mat_to_array(x, (4,)) for x in execute(rec, trace)])
        ref = np.array(fwd if trace.direction == "forward" else bwd)
        np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-12)
        if trace.direction == "backward":
            rec = Recurrence("v", "vector_sum", "backward", [vec3.from_array(v) for v in vecs])
            out = np.array([vec3.to_array(x, (4,)) for x in execute(rec, trace)])
            np.testing.assert_allclose(out, vsum_b, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("L", range(1, 40))
def test_doubling_step_counts_match_the_paper(L):
    trace = doubling_trace(L)
    assert trace.n_steps == (math.ceil(math.log2(L)) if L > 1 else 0)
    assert trace.processors == max(1, L - 1)
    # Lee & Chang: x(i) is available after ceil(log2(i + 1)) splittings.
    produced = {(0, 0): 0}
    for t, step in enumerate(trace.steps, start=1):
        for op in step.ops:
            produced[op.out] = t
    for k in range(L):
        assert produced[(0, k)] == (math.ceil(math.log2(k + 1)) if k else 0)


def test_serial_is_L_minus_1_steps_on_one_processor():
    for L in range(1, 12):
        t = serial_trace(L)
        assert t.n_steps == L - 1 and t.processors == 1


@pytest.mark.parametrize("n", range(1, 17))
def test_pfp_time_against_the_papers_T_p(n):
    """Equal to the paper's T_p when p divides n + 1; never longer when no block is empty; balanced
    blocks are never longer at all (see docs/dynamics.md)."""
    for p in range(1, n + 1):
        trace = pfp_trace(n + 1, p)
        paper = pfp_paper_time(n, p)
        s = -(-(n + 1) // p)
        if (n + 1) % p == 0:
            assert trace.n_steps == paper, (n, p)
        elif (p - 1) * s < n + 1:
            assert trace.n_steps <= paper, (n, p)
        balanced = pfp_trace(n + 1, p, blocks="balanced")
        validate_trace(balanced)
        assert balanced.n_steps <= paper, (n, p)
    assert pfp_trace(n + 1, 1).n_steps == n


def test_paper_blocking_with_empty_blocks_is_one_step_longer():
    """n = 14, p = 7: s = 3 leaves blocks 6 and 7 empty; the paper's T_p = 6 assumes they are not."""
    assert pfp_paper_time(14, 7) == 6
    assert pfp_trace(15, 7).n_steps == 7
    assert pfp_trace(15, 7, blocks="balanced").n_steps == 6


def test_pfp_phases():
    t = pfp_trace(12, 4)      # s = 3: P3 two steps, P4 two doubling steps, P5 ceil(6/4) = 2 steps
    assert t.phase_steps() == {"P3": 2, "P4": 2, "P5": 2}
    assert all(op.pe == j for j, op in enumerate(t.steps[0].ops))


def test_folded_doubling_uses_at_most_p_processors():
    t = doubling_trace(9, processors=3)
    validate_trace(t)
    assert max(len(s.ops) for s in t.steps) <= 3
    assert t.n_steps > doubling_trace(9).n_steps


def test_trace_json_round_trip():
    t = pfp_trace(7, 3, "backward")
    d = json.loads(t.to_json())
    assert d["format"] == "robocordic.trace/1"
    assert Trace.from_dict(d) == t


def test_validator_rejects_bad_traces():
    good = serial_trace(3)
    two_ops_one_pe = Trace("x", 2, 3, "forward", (Step("s", (Op(0, (0, 1), (0, 0), (1, 1)),
                                                           Op(0, (1, 2), (1, 1), (2, 2)))),),
                           good.outputs)
    with pytest.raises(TraceError, match="two operations"):
        validate_trace(two_ops_one_pe)
    same_step_read = Trace("x", 2, 3, "forward", (Step("s", (Op(0, (0, 1), (0, 0), (1, 1)),
                                                            Op(1, (0, 2), (0, 1), (2, 2)))),), good.outputs)
    with pytest.raises(TraceError, match="not available"):
        validate_trace(same_step_read)
    gap = Trace("x", 1, 3, "forward", (Step("s", (Op(0, (0, 2), (0, 0), (2, 2)),)),), good.outputs)
    with pytest.raises(TraceError, match="does not give"):
        validate_trace(gap)
    missing = Trace("x", 1, 3, "forward", good.steps[:1], good.outputs)
    with pytest.raises(TraceError, match="never computed"):
        validate_trace(missing)


def test_bad_parameters():
    with pytest.raises(ValueError, match="algorithm"):
        make_trace(3, "magic")
    with pytest.raises(ValueError, match="processors"):
        make_trace(3, "pfp")
    with pytest.raises(ValueError, match="processors"):
        make_trace(3, "pfp", 0)
    with pytest.raises(ValueError, match="length"):
        make_trace(0)
    with pytest.raises(ValueError, match="blocks"):
        make_trace(3, "pfp", 2, blocks="even")
    with pytest.raises(ValueError, match="direction"):
        make_trace(3, direction="sideways")
    rec = Recurrence("v", "vector_sum", "forward", [vec3.zeros()] * 3)
    with pytest.raises(TraceError):
        execute(rec, serial_trace(4))


def test_solve_records_trace_and_solution():
    rec = Recurrence("v", "vector_sum", "forward", [(1.0, 0.0, 0.0)] * 5)
    out = solve(rec, "pfp", 2)
    assert [x[0] for x in out] == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert rec.trace.algorithm == "pfp" and rec.solution is out


def test_unfolded_doubling_processor_ownership_is_stable():
    """The SIMD schedule relies on it: one PE per output, the same PE in every round."""
    for L in (2, 5, 8, 13):
        for op in (o for st in doubling_trace(L).steps for o in st.ops):
            assert op.pe == op.out[1] - 1
        for op in (o for st in doubling_trace(L, direction="backward").steps for o in st.ops):
            assert op.pe == L - 2 - op.out[0]
