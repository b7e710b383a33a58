"""The SIMD array RTL (hdl.simd) against its bit-exact model and the golden torques."""

import argparse
from dataclasses import replace

import numpy as np
import pytest

from robocordic.gen.cli import main
from robocordic.gen.commands.fpga import DESIGNS
from robocordic.gen.program import dynamics_inputs, dynamics_outputs, dynamics_program, recurrence_inputs, recurrence_program
from robocordic.gen.robot import load_robot
from robocordic.gen.testrobots import chain, random_states, stanford
from robocordic.hdl.fixed import FixedFormat
from robocordic.hdl.shuffle import route
from robocordic.hdl.simd import SimdArray
from robocordic.hdl.simd_dynamics import SimdDynamics, cordic_config_for, state_codes
from robocordic.hdl.simd_isa import ACC_C, PIPELINED_STAGES, Instruction, SimdProgram
from robocordic.sim.bitexact.simd import run
from robocordic.sim.bitexact.simd_dynamics import front_end_model
from robocordic.sim.golden.dynamics import ne_base
from robocordic.sim.simd_run import simulate, simulate_dynamics

RNG = np.random.default_rng(77)


@pytest.mark.parametrize("op,direction,n,lanes,stages", [
    ("vecsum", "backward", 6, 8, 1), ("matprod", "forward", 12, 8, 1), ("matsum", "backward", 5, 4, 1),
    ("matprod", "backward", 3, 1, 1), ("vecsum", "forward", 1, 2, 2), ("vecsum", "backward", 5, 4, 2),
    ("matprod", "forward", 12, 8, 7), ("vecsum", "forward", 1, 2, 7), ("matsum", "backward", 5, 4, 7)])
def test_recurrence_rtl_equals_model(op, direction, n, lanes, stages):
    program = recurrence_program(op, direction, n, lanes=lanes, width=20, stages=stages)
    shape = (4, n, 3) if op == "vecsum" else (4, n, 3, 3)
    x = RNG.uniform(-0.7, 0.7, size=shape)
    codes = recurrence_inputs(program, x)
    out, ovf, stream = simulate(program, codes, in_valid_prob=0.7, out_ready_prob=0.6, seed=3)
    ref, ref_ovf = run(program, codes)
    assert np.array_equal(out, ref)
    assert np.array_equal(ovf, ref_ovf)
    # back to back: one sample per period (one cycle more only when the last instruction reads an input)
    out, _, stream = simulate(program, codes)
    assert np.array_equal(out, ref) and (np.diff(stream.out_cycles) == program.period).all()
    assert stream.out_cycles[0] - stream.in_cycles[0] == program.latency


def test_cycles_per_sample_back_to_back():
    program = recurrence_program("matprod", "forward", 6, lanes=8, width=18)
    codes = recurrence_inputs(program, np.linalg.qr(RNG.normal(size=(18, 3, 3)))[0].reshape(3, 6, 3, 3))
    _, _, stream = simulate(program, codes)
    gaps = np.diff(stream.out_cycles)
    # samples overlap: the next one is accepted while this one runs, so one per len(code) cycles
    assert len(program.code) == 81                          # 3 doubling steps x 27 MACs
    assert (gaps == 81).all() and program.period == 81 == _unelaborated(program).period
    assert stream.out_cycles[0] - stream.in_cycles[0] == 81 + 1 == program.latency


def _unelaborated(program):
    """A SimdArray built to read its timing properties only."""
    dut = SimdArray(program)
    dut._MustUse__silence = True
    return dut


def _tiny(code, constants, outputs, n_inputs=1, n_temps=2):
    return SimdProgram(lanes=2, fmt=FixedFormat(8, 4), constants=constants, n_inputs=n_inputs, n_temps=n_temps,
                       outputs=outputs, routes=(SimdProgram.identity_route(2),), code=tuple(code))


def test_overflow_sticky_and_merge():
    # consts: 0 -> 0.0, 1 -> 1.0; input at 2; temps 3, 4.  rd3 = in + in (lane 0 only; lane 1 keeps c=in).
    code = [Instruction(a=2, b=1, c=2, rd=3, acc_src=ACC_C, wb=True, mask=0b01),
            Instruction(a=3, b=1, c=3, rd=4, acc_src=ACC_C, wb=True, mask=0b11)]
    program = _tiny(code, ((0, 16), (0, 16)), (3, 4))
    codes = np.array([[[16], [16]], [[80], [-40]], [[8], [8]]])     # 1.0 | 5.0 -> 20 overflows | 0.5
    out, ovf, stream = simulate(program, codes)
    ref, ref_ovf = run(program, codes)
    assert np.array_equal(out, ref) and np.array_equal(ovf, ref_ovf)
    assert ovf.tolist() == [False, True, False]
    assert out[0].tolist() == [[32, 64], [16, 32]]                   # lane 1 merged its input
    assert out[2].tolist() == [[16, 32], [8, 16]]


def test_program_validation():
    ok = [Instruction(a=0, b=1, c=0, rd=3, wb=True, mask=1)]
    with pytest.raises(ValueError, match="register a=9"):
        _tiny([Instruction(a=9, b=1)], ((0, 16), (0, 16)), (3,))
    with pytest.raises(ValueError, match="writable"):
        _tiny([Instruction(a=0, b=1, rd=1, wb=True)], ((0, 16), (0, 16)), (3,))
    with pytest.raises(ValueError, match="constant code"):
        _tiny(ok, ((0, 999), (0, 16)), (3,))
    with pytest.raises(ValueError, match="power of two"):
        SimdProgram(lanes=3, fmt=FixedFormat(8, 4), constants=((0,),) * 3, n_inputs=0, n_temps=1, outputs=(0,),
                    routes=((),), code=tuple(ok))


@pytest.mark.parametrize("name,lanes,count", [("puma560", 8, 2), ("stanford", 8, 1), ("chain7", 8, 1),
                                              ("chain12", 8, 1)])
def test_dynamics_rtl_equals_model_and_golden(name, lanes, count):
    robot = {"puma560": lambda: load_robot("puma560"), "stanford": stanford,
             "chain7": lambda: chain(7, seed=1), "chain12": lambda: chain(12, seed=2)}[name]()
    program = dynamics_program(robot, lanes=lanes)
    q, qd, qdd = random_states(robot, count, seed=11)
    codes = dynamics_inputs(program, robot, q, qd, qdd)
    out, ovf, stream = simulate(program, codes)
    ref, ref_ovf = run(program, codes)
    assert np.array_equal(out, ref) and not ovf.any() and not ref_ovf.any()
    tau = dynamics_outputs(program, robot, out)
    gold = ne_base(robot, q, qd, qdd)
    assert (np.abs(tau - gold).max(axis=1) / np.abs(gold).max(axis=1)).max() <= 1e-3
    assert stream.out_cycles[0] - stream.in_cycles[0] == program.latency == _unelaborated(program).latency
    if count > 1:
        assert (np.diff(stream.out_cycles) == len(program.code)).all()


def test_cli_recurrence_and_dynamics(tmp_path):
    x = RNG.uniform(-1, 1, size=(3, 6, 3))
    np.save(tmp_path / "x.npy", x)
    for backend in ("golden", "model"):
        assert main(["eval", "recurrence", "--op", "vecsum", "--direction", "backward", "--in",
                     str(tmp_path / "x.npy"), "--out", str(tmp_path / f"{backend}.npy"), "--backend", backend]) == 0
    golden = np.load(tmp_path / "golden.npy")
    assert np.allclose(golden[:, 0], x.sum(axis=1))
    assert np.abs(np.load(tmp_path / "model.npy") - golden).max() < 1e-5
    assert main(["eval", "recurrence", "--op", "vecsum", "--in", str(tmp_path / "x.npy"), "--out",
                 str(tmp_path / "y.npy"), "--pes", "6"]) == 2
    robot = load_robot("puma560")
    q, qd, qdd = random_states(robot, 4, seed=8)
    np.save(tmp_path / "s.npy", np.stack([q, qd, qdd], axis=1))
    assert main(["eval", "dynamics", "--robot", "puma560", "--backend", "model", "--in", str(tmp_path / "s.npy"),
                 "--out", str(tmp_path / "t.npy")]) == 0
    gold = ne_base(robot, q, qd, qdd)
    assert np.abs(np.load(tmp_path / "t.npy") - gold).max() <= 1e-3 * np.abs(gold).max()
    # bench dynamics: tests/test_simd_bench.py
    # rotprod takes rotation matrices only
    np.save(tmp_path / "m.npy", RNG.normal(size=(2, 4, 3, 3)))
    assert main(["eval", "recurrence", "--op", "rotprod", "--in", str(tmp_path / "m.npy"), "--out",
                 str(tmp_path / "r.npy")]) == 2


def _add_program(code, stages=1, outputs=(4, 5)):
    # lanes 0, 1; consts 0 -> 0.0, 1 -> 1.0; input at 2, 3; temps 4, 5; route 1 = exchange the lanes
    return SimdProgram(lanes=2, fmt=FixedFormat(8, 4), constants=((0, 16), (0, 16)), n_inputs=2, n_temps=2,
                       outputs=outputs, routes=(SimdProgram.identity_route(2), route([1, 0])), code=tuple(code),
                       stages=stages)


def test_add_slot_semantics_and_timing():
    # cycle 0: MAC r4 = in2 * 1 (both lanes); ADD r5 = exchanged(in2) + in3 in lane 0 (lane 1 merges in3)
    # cycle 1: MAC r4 = r4 * in3; ADD r5 = r4 (x only, y_en off) in lane 1 (lane 0 merges y = r5)
    code = [Instruction(a=2, b=1, rd=4, wb=True, mask=0b11,
                        add_x=2, add_y=3, add_rd=5, add_route=1, add_y_en=True, add_wb=True, add_mask=0b01),
            Instruction(a=4, b=3, rd=4, wb=True, mask=0b11,
                        add_x=4, add_y=5, add_rd=5, add_wb=True, add_mask=0b10)]
    program = _add_program(code)
    inputs = np.array([[[16, 8], [-24, 4]],        # 1.0, 0.5 | -1.5, 0.25
                       [[100, 100], [100, 0]]])    # 6.25 + 6.25 overflows Q4.4 (ADD slot)
    out, ovf, _ = simulate(program, inputs, out_ready_prob=0.5, seed=1)
    ref, ref_ovf = run(program, inputs)
    assert np.array_equal(out, ref) and np.array_equal(ovf, ref_ovf)
    # lane 0: r4 = 1.0 * 0.5 = 0.5 (8), r5 = -1.5 + 0.5 = -1.0 (-16); lane 1: r4 = -1.5 * 0.25 -> -6,
    # r5 = r4 of cycle 0 = -24 (the MAC result of cycle 0 is readable in cycle 1)
    assert out[0].tolist() == [[8, -16], [-6, -24]]
    assert ovf.tolist() == [False, True]
    # two-stage PEs: the MAC result of cycle 0 is written one cycle later, so cycle 1 reads the old r4
    two = _add_program([Instruction(a=0, b=0)] + code, stages=2)
    out2, _, _ = simulate(two, inputs[:1])
    assert np.array_equal(out2, run(two, inputs[:1])[0])
    assert out2[0].tolist() == [[0, -16], [0, 0]]            # r4 was still 0 when read in cycle 2


def test_accumulator_overflow_flagged():
    # W = 8, 16-bit accumulator: c << 10 does not fit it although the rounded result would wrap into range
    code = [Instruction(a=0, b=0, c=2, rd=4, acc_src=ACC_C, cshl=10, rsh=10, wb=True, mask=0b11)]
    program = SimdProgram(lanes=2, fmt=FixedFormat(8, 4), constants=((0, 16), (0, 16)), n_inputs=2, n_temps=2,
                          outputs=(4,), routes=(SimdProgram.identity_route(2),), code=tuple(code), acc_bits=16)
    inputs = np.array([[[40, 0], [3, 0]]])          # lane 0: 40 << 10 overflows; lane 1: 3 << 10 fits
    out, ovf, _ = simulate(program, inputs)
    ref, ref_ovf = run(program, inputs)
    assert np.array_equal(out, ref) and ovf.tolist() == ref_ovf.tolist() == [True]
    assert out[0, 1, 0] == 3
    with pytest.raises(ValueError, match="rsh=99"):
        SimdProgram(lanes=2, fmt=FixedFormat(8, 4), constants=((0, 16), (0, 16)), n_inputs=2, n_temps=2,
                    outputs=(4,), routes=(SimdProgram.identity_route(2),), code=(Instruction(a=0, b=0, rsh=99),))


@pytest.mark.parametrize("trig,stages", [("host", 2), ("cordic", 1), ("host", PIPELINED_STAGES),
                                         ("cordic", PIPELINED_STAGES)])
def test_per_quantity_formats_rtl_equals_model(trig, stages):
    robot = load_robot("puma560") if trig == "host" else stanford()
    program = dynamics_program(robot, width=24, formats="per-quantity", stages=stages)
    q, qd, qdd = random_states(robot, 2, seed=13)
    if trig == "host":
        codes = dynamics_inputs(program, robot, q, qd, qdd)
        out, ovf, _ = simulate(program, codes, out_ready_prob=0.7, seed=4)
    else:
        state = state_codes(program, robot, q, qd, qdd)
        out, ovf, _ = simulate_dynamics(program, robot, state, seed=4)
        codes, inv = front_end_model(program, robot, cordic_config_for(program), state)
        assert not inv.any()
    ref, ref_ovf = run(program, codes)
    assert np.array_equal(out, ref) and not ovf.any() and not ref_ovf.any()
    tau = dynamics_outputs(program, robot, out)
    gold = ne_base(robot, q, qd, qdd)
    assert (np.abs(tau - gold).max(axis=1) / np.abs(gold).max(axis=1)).max() <= 1e-4


def test_program_validation_of_the_add_slot():
    with pytest.raises(ValueError, match="same cycle"):
        _add_program([Instruction(a=2, b=1, rd=4, wb=True, add_x=2, add_rd=4, add_wb=True)])
    with pytest.raises(ValueError, match="same cycle"):          # stages=2: MAC of pc lands with ADD of pc+1
        _add_program([Instruction(a=2, b=1, rd=4, wb=True), Instruction(a=0, b=0, add_x=2, add_rd=4, add_wb=True)],
                     stages=2)
    with pytest.raises(ValueError, match="add_route"):
        _add_program([Instruction(a=0, b=0, add_route=2)])
    with pytest.raises(ValueError, match="output register 4 from the ADD slot"):
        _add_program([Instruction(a=0, b=0, add_x=2, add_rd=4, add_wb=True), Instruction(a=0, b=0)], stages=2)
    assert _add_program([Instruction(a=0, b=0), Instruction(a=3, b=1, rd=4, wb=True)]).last_input_read == 1


def test_two_stage_pes():
    # generated two-stage programs: same numbers as one-stage ones, RTL bit-exact
    program = recurrence_program("matprod", "backward", 12, lanes=8, width=20, stages=2)
    x = np.linalg.qr(RNG.normal(size=(24, 3, 3)))[0].reshape(2, 12, 3, 3)
    codes = recurrence_inputs(program, x)
    out, ovf, stream = simulate(program, codes, out_ready_prob=0.7, seed=5)
    ref, _ = run(program, codes)
    one, _ = run(recurrence_program("matprod", "backward", 12, lanes=8, width=20), codes)
    assert np.array_equal(out, ref) and np.array_equal(ref, one)
    robot = load_robot("puma560")
    p1, p2 = dynamics_program(robot), dynamics_program(robot, stages=2)
    assert p2.cycles <= p1.cycles + 3
    q, qd, qdd = random_states(robot, 2, seed=3)
    codes = dynamics_inputs(p2, robot, q, qd, qdd)
    out, ovf, stream = simulate(p2, codes)
    ref, _ = run(p2, codes)
    assert np.array_equal(out, ref) and np.array_equal(ref, run(p1, codes)[0])
    assert stream.out_cycles[1] - stream.out_cycles[0] == p2.cycles
    assert stream.out_cycles[0] - stream.in_cycles[0] == p2.latency == len(p2.code) + 2


def test_pipelined_pe_write_timing():
    # stages=7: the MAC result of cycle 0 (r4 = in2 * 1.0) is readable from cycle 7 on, the ADD result
    # of cycle 4 (r5 = in3) from cycle 7 on; earlier reads see the old value (0: registers start cleared)
    def prog(mac_read, add_read):
        code = [Instruction(a=0, b=0) for _ in range(max(mac_read, add_read) + 1)]
        code[0] = Instruction(a=2, b=1, rd=4, wb=True, mask=0b11)
        code[4] = Instruction(a=0, b=0, add_x=3, add_rd=5, add_wb=True, add_mask=0b11)
        # then r4 <- r4 * 1.0 (the MAC reads r4 in cycle mac_read), r5 <- r5 (the ADD reads r5 in add_read)
        code[mac_read] = replace(code[mac_read], a=4, b=1, rd=4, wb=True, mask=0b11)
        code[add_read] = replace(code[add_read], add_x=5, add_rd=5, add_wb=True, add_mask=0b11)
        return _add_program(code, stages=PIPELINED_STAGES)
    inputs = np.array([[[16, 8], [-24, 4]]])
    for mac_read, add_read, expect in ((7, 7, [[16, 8], [-24, 4]]), (6, 6, [[0, 0], [0, 0]]),
                                       (7, 6, [[16, 0], [-24, 0]]), (6, 7, [[0, 8], [0, 4]])):
        program = prog(mac_read, add_read)
        ref, _ = run(program, inputs)
        out, _, stream = simulate(program, inputs, out_ready_prob=0.5, seed=2)
        assert out[0].tolist() == ref[0].tolist() == expect, (mac_read, add_read)
        assert program.latency == len(program.code) + 1 + PIPELINED_STAGES + 1
    # the previous sample's outputs are read in cycle stages - 1 = 6 of the next program: an ADD
    # write landing before that (instructions 0..3) must not target an output register
    with pytest.raises(ValueError, match="output register 4 from the ADD slot"):
        _add_program([Instruction(a=0, b=0)] * 3 + [Instruction(a=0, b=0, add_x=2, add_rd=4, add_wb=True)]
                     + [Instruction(a=0, b=0)] * 4, stages=PIPELINED_STAGES)
    _add_program([Instruction(a=0, b=0)] * 4 + [Instruction(a=0, b=0, add_x=2, add_rd=4, add_wb=True)]
                 + [Instruction(a=0, b=0)] * 4, stages=PIPELINED_STAGES)
    with pytest.raises(ValueError, match="same cycle"):      # MAC of pc lands with ADD of pc + 4
        _add_program([Instruction(a=2, b=1, rd=5, wb=True)] + [Instruction(a=0, b=0)] * 3
                     + [Instruction(a=0, b=0, add_x=2, add_rd=5, add_wb=True)] + [Instruction(a=0, b=0)] * 3,
                     stages=PIPELINED_STAGES)
    with pytest.raises(ValueError, match="stages must be one of"):
        _add_program([Instruction(a=0, b=0)], stages=3)


def test_pipelined_pes_dynamics():
    # the fully registered PE: the same integer torques as the one-stage program, RTL bit-exact,
    # one torque set per len(code) cycles, latency len(code) + 1 + 7 + 1 (instruction and output registers)
    robot = load_robot("puma560")
    p1, p7 = dynamics_program(robot), dynamics_program(robot, stages=PIPELINED_STAGES)
    assert p7.fmt == p1.fmt and len(p1.code) < len(p7.code) <= len(p1.code) + 40
    q, qd, qdd = random_states(robot, 2, seed=21)
    codes = dynamics_inputs(p7, robot, q, qd, qdd)
    out, ovf, stream = simulate(p7, codes)
    ref, ref_ovf = run(p7, codes)
    assert np.array_equal(out, ref) and np.array_equal(ref, run(p1, codes)[0]) and not ovf.any()
    assert stream.out_cycles[1] - stream.out_cycles[0] == p7.period == len(p7.code)
    assert stream.out_cycles[0] - stream.in_cycles[0] == p7.latency == len(p7.code) + 1 + PIPELINED_STAGES + 1


def test_synth_dynamics_builds_the_design_of_its_options():
    """``synth dynamics`` takes the SIMD area's public option set and builder: the component is
    the one the options name (program generated directly here, the reference)."""
    parser = argparse.ArgumentParser()
    DESIGNS["dynamics"].add_options(parser)
    for argv, cls in ((["--pes", "4", "--width", "24", "--trig", "host"], SimdArray),
                      (["--pes", "2", "--width", "20", "--stages", "2"], SimdDynamics)):
        args = parser.parse_args(argv)
        component, tag, _text = DESIGNS["dynamics"].build(args)
        for built in (component, getattr(component, "array", None)):   # built to inspect, not elaborated
            if built is not None:
                built._MustUse__silence = True
        assert type(component) is cls
        ref = dynamics_program(load_robot("puma560"), lanes=args.pes, width=args.width, stages=args.stages)
        assert component.program.code == ref.code and component.program.fmt == ref.fmt
        assert tag == f"dynamics-p{args.pes}-w{args.width}-s{args.stages}-{args.trig}"
