"""Assembly of scheduled programs (gen.program_assemble): constants, routes, register allocation."""

import numpy as np
import pytest

from robocordic.gen.program import (dynamics_inputs, dynamics_outputs, dynamics_program,
                                    recurrence_program)
from robocordic.gen.program_builder import ProgramBuilder
from robocordic.gen.robot import chain, load_robot
from robocordic.gen.testrobots import random_states
from robocordic.hdl.fixed import FixedFormat
from robocordic.hdl.shuffle import route
from robocordic.hdl.simd_isa import SimdProgram
from robocordic.sim.bitexact.simd import run
from robocordic.sim.golden.dynamics import ne_base


def test_uniform_constants_routes_and_a_remote_product():
    b = ProgramBuilder(4)
    x = b.input("x")
    c = b.const([0.5, 0.25, -1.0, 2.0])
    r = b.chain([(1, (x, (1, 2, 3, 0)), c)])      # lane j: x of lane j + 1 (cyclic) times c_j
    program = b.finish(FixedFormat(16, 8), [r])
    # with one format every constant has a register, in creation order: 0, 1, then c
    assert program.constants == tuple((0, 256, code) for code in (128, 64, -256, 512))
    assert program.routes == (SimdProgram.identity_route(4), route([1, 2, 3, 0]))
    assert program.code[0].route == 1 and program.n_inputs == 1
    out, ovf = run(program, program.input_codes(np.array([[[1.0], [2.0], [3.0], [-1.0]]])))
    assert not ovf.any()
    assert program.output_values(out[0]).ravel().tolist() == [1.0, 0.75, 1.0, 2.0]


def test_assembler_reuses_working_registers():
    """Register allocation over lifetimes: far fewer working registers than values."""
    program = dynamics_program(load_robot("puma560"))
    values = sum(1 for ins in program.code if ins.wb) + sum(1 for ins in program.code if ins.add_wb)
    assert program.n_temps < values / 2
    assert len(program.outputs) == len(set(program.outputs))


def _robot(name):
    return load_robot(name) if name in ("puma560", "stanford") else chain(int(name[5:]), seed=int(name[5:]))


def _same_cycle_writes(program):
    """Registers that two writes land in within one cycle when samples follow without a gap, from
    the program image alone (the MAC write of ``pc`` lands at the end of ``pc + stages - 1``, the ADD
    write at the end of ``pc + add_stages - 1``, both modulo the program length)."""
    n = len(program.code)
    lands = {}                                   # (register, cycle modulo n) -> number of writes
    for pc, ins in enumerate(program.code):
        for wb, reg, latency in ((ins.wb, ins.rd, program.stages), (ins.add_wb, ins.add_rd, program.add_stages)):
            if wb:
                key = (reg, (pc + latency - 1) % n)
                lands[key] = lands.get(key, 0) + 1
    return sorted(key for key, count in lands.items() if count > 1)


@pytest.mark.parametrize("name,lanes,stages", [("puma560", 1, 7), ("puma560", 1, 2), ("stanford", 1, 7),
                                               ("chain5", 1, 7), ("chain6", 2, 2), ("puma560", 8, 7),
                                               ("puma560", 2, 7), ("chain7", 1, 1)])
def test_no_register_gets_two_writes_in_one_cycle_across_samples(name, lanes, stages):
    """Writes that land after the last instruction land in the next sample's program: no register
    gets two writes in one cycle."""
    program = dynamics_program(_robot(name), lanes=lanes, stages=stages)
    assert _same_cycle_writes(program) == []


@pytest.mark.parametrize("op,direction,lanes,stages", [("matprod", "forward", 1, 7), ("vecsum", "backward", 2, 2),
                                                       ("rotprod", "backward", 4, 7), ("matsum", "forward", 1, 2)])
def test_recurrence_no_register_gets_two_writes_in_one_cycle(op, direction, lanes, stages):
    program = recurrence_program(op, direction, 7, lanes=lanes, stages=stages)
    assert _same_cycle_writes(program) == []


def test_single_pipelined_lane_dynamics_builds_and_matches_golden():
    """One lane with the pipelined PE: the last MAC writes land in the next sample's first cycles."""
    robot = load_robot("puma560")
    program = dynamics_program(robot, lanes=1, stages=7)
    q, qd, qdd = random_states(robot, 100, seed=5)
    out, ovf = run(program, dynamics_inputs(program, robot, q, qd, qdd))
    tau = dynamics_outputs(program, robot, out)
    gold = ne_base(robot, q, qd, qdd)
    assert not ovf.any()
    assert (np.abs(tau - gold).max(axis=1) / np.abs(gold).max(axis=1)).max() <= 1e-3
