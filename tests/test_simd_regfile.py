"""The pipelined PE's banked register file (hdl.simd_regfile): the producer analysis, and the RTL
reading the right bank (against the bit-exact model and hand-computed values)."""

import numpy as np
import pytest

from robocordic.hdl.fixed import FixedFormat
from robocordic.hdl.shuffle import route
from robocordic.hdl.simd_isa import PIPELINED_STAGES, Instruction, SimdProgram
from robocordic.hdl.simd_regfile import SRC_ADD, SRC_DIRECT, SRC_MAC, SRC_ZERO, RegisterBanks
from robocordic.sim.bitexact.simd import run
from robocordic.sim.simd_run import simulate


def _program():
    # 2 lanes, Q4.4; constants 0 -> 0.0, 1 -> 1.0, 2 -> 0.5, 3 -> 0.25; inputs 4, 5; temps 6 (the
    # output), 7, 8.  MAC writes land at the end of pc + 6, ADD writes at the end of pc + 2.
    nop = Instruction(a=0, b=0)
    code = [nop] * 9
    code[0] = Instruction(a=4, b=1, rd=7, wb=True, mask=0b11)                         # r7 <- in4 (lands 6)
    code[1] = Instruction(a=0, b=0, add_x=5, add_rd=7, add_wb=True, add_mask=0b11)    # r7 <- in5 (lands 3)
    # r8 <- in4 of the other lane + r8, which no write precedes: 0, as the model starts every sample
    code[2] = Instruction(a=0, b=0, add_x=4, add_y=8, add_y_en=True, add_route=1, add_rd=8, add_wb=True,
                          add_mask=0b11)                                                # (lands 4)
    code[5] = Instruction(a=7, b=1, mask=0b11)                                          # acc = r7 (ADD's) * 1
    code[6] = Instruction(a=0, b=0, acc_src=1, mask=0b11)                               # (the chain goes on)
    code[7] = Instruction(a=7, b=2, acc_src=1, mask=0b11)                               # += r7 (MAC's) * 0.5
    code[8] = Instruction(a=8, b=3, acc_src=1, rd=6, wb=True, mask=0b11)                # += r8 * 0.25 -> r6
    return SimdProgram(lanes=2, fmt=FixedFormat(8, 4), constants=((0, 16, 8, 4),) * 2, n_inputs=2, n_temps=3,
                       outputs=(6,), routes=(SimdProgram.identity_route(2), route([1, 0])), code=tuple(code),
                       stages=PIPELINED_STAGES)


def test_producer_of_every_read():
    banks = RegisterBanks(_program())
    assert banks.direct == (0, 1, 2, 3, 4, 5, 6)           # constants, inputs, the output register
    # r7 is read in cycle 5 after the ADD write (landed 3) and before the MAC write (lands 6), in
    # cycle 7 after both; r8 in cycle 8 after its ADD write; r8 in cycle 2 before any write
    assert banks.copies == {("a", "add"): (7, 8), ("a", "mac"): (7,)}
    assert banks.reads[5]["a"] == (SRC_ADD, 0)
    assert banks.reads[7]["a"] == (SRC_MAC, 0)
    assert banks.reads[8]["a"] == (SRC_ADD, 1)
    assert banks.reads[2]["add_y"] == (SRC_ZERO, 0)
    assert banks.reads[0]["a"] == (SRC_DIRECT, 4) and banks.reads[8]["b"] == (SRC_DIRECT, 3)
    assert banks.copy_address("a", "mac", 8) is None
    assert banks.words == 3 and banks.addr_bits == 3


def test_rtl_reads_the_producing_bank():
    program = _program()
    inputs = np.array([[[16, 8], [-8, 4]],           # lane 0: in4 = 1.0, in5 = 0.5; lane 1: -0.5, 0.25
                       [[-16, 12], [8, -4]]])
    ref, _ = run(program, inputs)
    # r6 = r7(ADD) + r7(MAC) / 2 + r8 / 4 with r8 = the other lane's in4:
    # sample 0: 0.5 + 0.5 - 0.125 = 0.875 (14) | 0.25 - 0.25 + 0.25 = 0.25 (4)
    # sample 1: 0.75 - 0.5 + 0.125 = 0.375 (6) | -0.25 + 0.25 - 0.25 = -0.25 (-4)
    assert ref[:, :, 0].tolist() == [[14, 4], [6, -4]]
    for valid_p, ready_p in ((1.0, 1.0), (0.6, 0.5)):
        out, ovf, _ = simulate(program, np.concatenate([inputs, inputs[::-1]]), in_valid_prob=valid_p,
                               out_ready_prob=ready_p, seed=4)
        assert out[:, :, 0].tolist() == [[14, 4], [6, -4], [6, -4], [14, 4]]
        assert not ovf.any()


def test_program_type_checked():
    with pytest.raises(TypeError, match="SimdProgram"):
        RegisterBanks("program")
