"""Assembly of scheduled programs (gen.program_assemble): constants, routes, register allocation."""

import numpy as np

from robocordic.gen.program import dynamics_program
from robocordic.gen.program_builder import ProgramBuilder
from robocordic.gen.robot import load_robot
from robocordic.hdl.fixed import FixedFormat
from robocordic.hdl.shuffle import route
from robocordic.hdl.simd_isa import SimdProgram
from robocordic.sim.bitexact.simd import run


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
