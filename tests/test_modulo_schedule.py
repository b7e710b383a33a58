"""Modulo list scheduling: every placement respects units, slots and dependences."""

import random

import pytest

from robocordic.gen.modulo_schedule import WINDOWS, best_schedule, modulo_schedule, resource_ii
from robocordic.hdl.dataflow_plan import ADDEND_READ, LATENCY, REMOTE_DELAY, UNIT_CLASS, cluster_of


def _random_program(n, seed):
    rng = random.Random(seed)
    kinds, operands = [], []
    for k in range(n):
        kinds.append(rng.choice(("mul", "add", "sub")))
        operands.append([rng.randrange(k) for _ in range(rng.randint(0, 2))] if k else [])
    return kinds, operands


def _check(kinds, operands, units, times, bound, ii):
    taken = set()
    for k, (t, u) in enumerate(zip(times, bound)):
        cls = UNIT_CLASS[kinds[k]]
        assert 0 <= u < units[cls]
        assert (cls, u, t % ii) not in taken
        taken.add((cls, u, t % ii))
        for o in operands[k]:
            assert t >= times[o] + LATENCY[kinds[o]]


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("window", [None, 8])
def test_schedules_are_valid(seed, window):
    kinds, operands = _random_program(200, seed)
    units = {"mul": 3, "add": 2}
    times, bound, ii = modulo_schedule(kinds, operands, units, window=window)
    assert ii == resource_ii(kinds, units)
    _check(kinds, operands, units, times, bound, ii)


@pytest.mark.parametrize("cluster", [1, 2])
def test_clustered_schedules_wait_for_remote_operands(cluster):
    kinds, operands = _random_program(200, 7)
    reads_input = [not ops for ops in operands]          # the leaves read input words
    units = {"mul": 4, "add": 4}
    times, bound, ii = modulo_schedule(kinds, operands, units, cluster=cluster, reads_input=reads_input)
    _check(kinds, operands, units, times, bound, ii)
    home = [u // cluster for u in bound]
    remote = 0
    for k, ops in enumerate(operands):
        assert not reads_input[k] or times[k] >= REMOTE_DELAY
        for o in ops:
            if home[o] != home[k]:
                remote += 1
                assert times[k] >= times[o] + LATENCY[kinds[o]] + REMOTE_DELAY
    assert 0 < remote < sum(len(ops) for ops in operands)


def test_affinity_binds_each_operation_to_its_cluster():
    kinds, operands = _random_program(200, 11)
    reads_input = [not ops for ops in operands]
    affinity = [(min(2, k // 70),) for k in range(200)]    # three clusters of 1, 2 and 1 pairs
    affinity[150:] = [(1, 2)] * 50                        # the last ones in either of two
    cluster = (1, 2, 1)
    units = {"mul": 4, "add": 4}
    times, bound, ii = best_schedule(kinds, operands, units, ii=60, cluster=cluster,
                                     reads_input=reads_input, affinity=affinity)
    _check(kinds, operands, units, times, bound, ii)
    home = [0 if u < 1 else 1 if u < 3 else 2 for u in bound]
    assert all(h in a for h, a in zip(home, affinity))
    assert {home[k] for k in range(150, 200)} == {1, 2}
    for k, ops in enumerate(operands):
        for o in ops:
            if home[o] != home[k]:
                assert times[k] >= times[o] + LATENCY[kinds[o]] + REMOTE_DELAY


def test_resource_bound_and_a_chain():
    # a chain of 3 multiplications on one unit, ii 3: each waits 3 cycles for its operand, and
    # finds its slot 3 % 3 = 0 taken by the first (it recurs every 3 cycles): 4, then 8 (slot 2)
    assert LATENCY["mul"] == 3
    kinds, operands = ["mul"] * 3, [[], [0], [1]]
    times, bound, ii = modulo_schedule(kinds, operands, {"mul": 1, "add": 1})
    assert ii == 3 and times == [0, 4, 8]
    # with ii 4 the second finds slot 3 free: 3
    assert modulo_schedule(["mul", "mul"], [[], [0]], {"mul": 1, "add": 1}, ii=4)[0] == [0, 3]
    assert resource_ii(["mul"] * 7 + ["add"] * 3, {"mul": 2, "add": 1}) == 4


def test_best_schedule_not_later_than_asap_placement():
    kinds, operands = _random_program(300, 9)
    units = {"mul": 2, "add": 2}
    end = lambda ts: max(t + LATENCY[k] for t, k in zip(ts, kinds))
    plain = modulo_schedule(kinds, operands, units)[0]
    times, bound, ii = best_schedule(kinds, operands, units)
    _check(kinds, operands, units, times, bound, ii)
    assert end(times) <= end(plain) and None in WINDOWS


def test_errors():
    with pytest.raises(ValueError, match="no add unit"):
        resource_ii(["add"], {"mul": 1, "add": 0})
    with pytest.raises(ValueError, match="ii must be an integer >= 2"):
        modulo_schedule(["mul", "mul"], [[], []], {"mul": 1, "add": 1}, ii=1)


@pytest.mark.parametrize("cluster", [0, {"mul": (2, 1), "add": (1, 1)}])
def test_read_offsets_let_an_operation_issue_before_a_late_operand(cluster):
    # multiply-adds read their third operand ADDEND_READ cycles after issue: each may issue that
    # much before it is ready, and never earlier
    rng = random.Random(5)
    kinds, operands, offsets = [], [], []
    for k in range(150):
        kind = rng.choice(("mul", "add", "muladd")) if k > 2 else "mul"
        ops = [rng.randrange(k) for _ in range(rng.randint(0, 2))] if k else []
        offs = [0] * len(ops)
        if kind == "muladd":
            ops, offs = ops + [rng.randrange(k)], offs + [ADDEND_READ]
        kinds.append(kind), operands.append(ops), offsets.append(offs)
    units = {"mul": 3, "add": 2}
    times, bound, ii = modulo_schedule(kinds, operands, units, cluster=cluster, offsets=offsets)
    early = 0
    for k in range(len(kinds)):
        for o, off in zip(operands[k], offsets[k]):
            far = cluster and cluster_of(bound[o], cluster, UNIT_CLASS[kinds[o]]) != \
                cluster_of(bound[k], cluster, UNIT_CLASS[kinds[k]])
            ready = times[o] + LATENCY[kinds[o]] + (REMOTE_DELAY if far else 0)
            assert times[k] + off >= ready
            early += off and times[k] < ready
    assert early > 0
