"""Board builds (:mod:`robocordic.gen.board`): the EHXPLLL dividers against Trellis' ``ecppll``, the
serial divisor check, and a ULX3S top level prepared for the Trellis flow (pins, clock constraint, PLL);
no place and route here (``docs/host.md`` has the built bitstream's report)."""

import re
import shutil
import subprocess

import pytest

from robocordic.gen.board import BOARDS, BoardTop, check_pll, clock_plan, link_rate, pll_outputs, pll_params
from robocordic.gen.cli import main
from robocordic.hdl.cordic import CordicPE
from robocordic.hdl.cordic_config import CordicConfig
from robocordic.hdl.errors import RobocordicError

TARGETS = (100.0, 212.0, 77.7, 33.3, 150.0)


@pytest.mark.skipif(shutil.which("yowasp-ecppll") is None, reason="yowasp-ecppll not installed")
@pytest.mark.parametrize("fout", TARGETS)
def test_pll_output_frequency_equals_ecppll(fout, tmp_path):
    text = subprocess.run(["yowasp-ecppll", "-i", "25", "-o", str(fout), "-f", "pll.v"], cwd=tmp_path,
                          capture_output=True, text=True).stdout
    reference = float(re.search(r"clkout0 frequency: ([0-9.]+) MHz", text).group(1))
    p = pll_params(25.0, fout)
    assert p["fout"] == pytest.approx(reference, abs=1e-3)
    fpfd = 25.0 / p["clki_div"]
    assert 3.125 <= fpfd <= 400 and 400 <= p["fvco"] <= 800
    assert p["fvco"] == pytest.approx(fpfd * p["clkfb_div"] * p["clkop_div"])


def test_pll_and_divisor_are_checked():
    with pytest.raises(RobocordicError, match=r"--freq must be in 3.125..400 MHz"):
        pll_params(25.0, 500.0)
    with pytest.raises(RobocordicError, match="--baud 3000000 at 10 MHz: divisor 3"):
        clock_plan(25.0, 10.0, 3_000_000)
    with pytest.raises(RobocordicError, match=r"--baud 6000000 at 25 MHz: divisor 4 is 4.2 % off"):
        clock_plan(25.0, 25.0, 6_000_000)
    assert clock_plan(25.0, 25.0, 1_000_000)[1] == 25
    pll, divisor = clock_plan(25.0, 100.0, 115200)
    pe = CordicPE(CordicConfig(width=12, frac=8))
    pe._MustUse__silence = True
    assert divisor == 868 and pll["fout"] == 100.0
    # 12-bit PE: 36-bit samples (5 + 5 bytes), 37-bit results (5 + 6): 11,520 bytes/s / 11
    assert link_rate(pe, 115200) == pytest.approx(11520 / 11)


def test_ulx3s_top_level_has_the_pll_the_uart_pins_and_the_clock_constraint(tmp_path):
    from amaranth_boards.ulx3s import ULX3S_85F_Platform
    top = BoardTop(CordicPE(CordicConfig(width=12, frac=8)), 50.0, 115200, 0x1234)
    plan = ULX3S_85F_Platform().prepare(top, name="top")
    files = plan.files
    lpf, rtlil = files["top.lpf"], files["top.il"]
    rtlil = rtlil if isinstance(rtlil, str) else rtlil.decode()
    assert re.search(r'LOCATE COMP "uart_0__rx__io" SITE "M1"', lpf)
    assert re.search(r'LOCATE COMP "uart_0__tx__io" SITE "L4"', lpf)
    assert re.search(r'FREQUENCY NET "pll_clk" 50000000', lpf)
    assert "EHXPLLL" in rtlil and re.search(r"parameter \\CLKFB_DIV 2\b", rtlil)
    assert re.search(r"parameter \\CLKOP_DIV 12\b", rtlil)


def test_a_clock_the_pll_cannot_make_is_refused_with_the_nearest_it_makes():
    # 12 MHz (ECP5-EVN): the phase detector needs >= 3.125 MHz, so CLKI_DIV <= 3 and the outputs are
    # multiples of 4, 6 or 12 MHz (of 12 / 3, 12 / 2, 12 / 1) that have a VCO divider in 400..800 MHz
    outs = pll_outputs(12.0)
    assert 80.0 in outs and 84.0 in outs and not [f for f in outs if 80 < f < 84]
    assert all(min(abs(f / 4 - round(f / 4)), abs(f / 6 - round(f / 6))) < 1e-9 for f in outs)
    with pytest.raises(RobocordicError, match=r"--freq 81.37: .* ecp5-evn's 12 MHz oscillator .* 80 and 84 MHz"):
        check_pll(12.0, 81.37, "ecp5-evn")
    with pytest.raises(RobocordicError, match=r"--freq 3.2: .* the nearest clock it makes is 4 MHz"):
        check_pll(12.0, 3.2, "ecp5-evn")
    assert check_pll(25.0, 81.37)["fout"] == 81.25            # 25 / 4 * 13, 0.15 % off: accepted
    assert check_pll(12.0, 397.3)["fout"] == 396.0            # 12 * 33


def test_build_refuses_bad_options_before_any_work(capsys, cli):
    assert main(["build", "cordic", "--board", "ulx3s-85f", "-o", "build/x.bin"]) == 2
    assert "must end in .bit" in capsys.readouterr().err
    assert main(["build", "cordic", "--board", "ulx3s-85f", "--freq", "900", "-o", "build/x.bit"]) == 2
    assert "--freq must be in 3.125..400 MHz" in capsys.readouterr().err
    assert set(BOARDS) >= {"ulx3s-85f", "ecp5-evn"}
    # a board-name typo, --freq the PLL cannot make, --baud beyond the serial chip: refused in a
    # second, before the (IK) design is built
    with pytest.raises(SystemExit) as exit_:                   # argparse's choices: exit status 2
        main(["build", "cordic", "--board", "ulx3s", "-o", "build/x.bit"])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and "--board: invalid choice: 'ulx3s'" in err and "'ulx3s-85f'" in err
    assert "the nearest clocks it makes are 80 and 84 MHz" in cli.error(
        ["build", "ik", "--arch", "serial", "--board", "ecp5-evn", "--freq", "81.37", "-o", "build/x.bit"])
    assert "--baud must be in 300..3000000 for ulx3s-85f, not 5000000" in cli.error(
        ["build", "ik", "--board", "ulx3s-85f", "--baud", "5000000", "-o", "build/x.bit"])


def test_every_default_clock_is_one_the_board_s_pll_makes():
    from argparse import Namespace

    from robocordic.gen.board import board_platform
    from robocordic.gen.commands.host import BUILD_FREQ, build_freq
    for board in BOARDS:
        fin = board_platform(board).default_clk_frequency / 1e6
        for name, default in BUILD_FREQ.items():
            for arch, want in (default.items() if isinstance(default, dict) else [(None, default)]):
                freq = build_freq(name, Namespace(freq=None, arch=arch, board=board))
                assert freq <= want and check_pll(fin, freq, board)["fout"] == pytest.approx(freq)
                assert freq > want - (4 if fin == 12 else 1)         # the nearest below: within a step
    # 75 MHz (the serial IK's default) from the ECP5-EVN's 12 MHz: 72 (76 would be faster than asked)
    assert build_freq("ik", Namespace(freq=None, arch="serial", board="ecp5-evn")) == 72.0


_FAKE_TOOL = r'''
import json, pathlib, sys
args = sys.argv[1:]
def opt(name):
    return args[args.index(name) + 1]
tool = pathlib.Path(sys.argv[0]).name
with open("calls.log", "a") as f:
    f.write(tool + " " + " ".join(args) + "\n")
if tool == "yosys":
    pathlib.Path("top.json").write_text("{}")
elif tool == "nextpnr":
    seed = int(opt("--seed"))
    fmax = {1: 70.0, 2: 81.5, 3: 76.0}[seed]
    pathlib.Path(opt("--report")).write_text(json.dumps({
        "fmax": {"pll_clk": {"achieved": fmax, "constraint": 75.0}},
        "utilization": {"TRELLIS_COMB": {"used": 900 + seed, "available": 83640}}}))
    pathlib.Path(opt("--textcfg")).write_text(f"config of seed {seed}")
    pathlib.Path(opt("--log")).write_text("")
else:
    pathlib.Path(opt("--bit")).write_text(pathlib.Path(opt("--input")).read_text())
'''


def test_build_seed_sweep_runs_yosys_once_and_packs_the_best_seed(tmp_path, monkeypatch, capsys):
    """``build_bitstream(..., seeds=...)`` on the board's own build script, with stand-in tools (no
    place and route here): Yosys once, nextpnr once per seed with that seed and its own files,
    ecppack on the configuration of the seed with the highest Fmax; the report lists each seed."""
    import sys

    from robocordic.gen import board
    tools = {}
    for var, name in (("YOSYS", "yosys"), ("NEXTPNR_ECP5", "nextpnr"), ("ECPPACK", "ecppack")):
        script = tmp_path / "tools" / name
        script.parent.mkdir(exist_ok=True)
        script.write_text(f"#!{sys.executable}\n{_FAKE_TOOL}")
        script.chmod(0o755)
        tools[var] = str(script)
    monkeypatch.setattr(board, "TOOL_ENV", tools)
    pe = CordicPE(CordicConfig(width=8, frac=5, iterations=5))
    out = tmp_path / "pe.bit"
    report = board.build_bitstream(pe, "cordic", 1, "ulx3s-85f", 75.0, 115200, out, seeds="1-3",
                                   progress=sys.stdout)
    calls = (tmp_path / "pe.bit.d" / "calls.log").read_text().splitlines()
    assert [c.split()[0] for c in calls] == ["yosys", "nextpnr", "nextpnr", "nextpnr", "ecppack"]
    for seed, call in zip((1, 2, 3), calls[1:4]):
        assert f"--seed {seed} " in call and f"--textcfg seed{seed}/top.config" in call
        assert "--router router1" in call and "--freq" not in call     # (the clock is in the LPF)
    assert "--input seed2/top.config" in calls[4]
    assert out.read_text() == "config of seed 2"
    assert report.seed == 2 and report.fmax_mhz == 81.5 and report.timing_met
    assert report.seeds == [{"seed": 1, "fmax_mhz": 70.0, "timing_met": False, "lut_positions": 901},
                            {"seed": 2, "fmax_mhz": 81.5, "timing_met": True, "lut_positions": 902},
                            {"seed": 3, "fmax_mhz": 76.0, "timing_met": True, "lut_positions": 903}]
    text = "\n".join(report.lines())
    assert "met on 2 of 3 seeds; the bitstream is seed 2's" in text
    assert "seed 1 70.0 MHz not met, seed 2 81.5 MHz met, seed 3 76.0 MHz met" in text


def test_build_seeds_option_errors(cli):
    base = ["build", "cordic", "--board", "ulx3s-85f", "-o", "build/x.bit"]
    assert "--seeds must be a range A-B or a list A,B,C" in cli.error(base + ["--seeds", "3-1"])
    assert "--seed 2 and --seeds 1-3: give one" in cli.error(base + ["--seeds", "1-3", "--seed", "2"])
