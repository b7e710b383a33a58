"""The dataflow pipeline's command line: verilog, eval dynamics --arch dataflow, option errors."""

import re
import numpy as np
import pytest

from robocordic.gen.cli import main
from robocordic.gen.robot import load_robot
from robocordic.gen.testrobots import random_states
from robocordic.sim.golden.dynamics import ne_base


def _states(tmp_path, n=5):
    robot = load_robot("puma560")
    q, qd, qdd = random_states(robot, n, seed=2)
    s = np.stack([q, qd, qdd], axis=1)
    s[2, 1, 0] = 1e5                      # a rate no qd port holds
    np.save(tmp_path / "s.npy", s)
    return robot, s


def test_eval_dynamics_model_and_rtl(tmp_path, capsys):
    robot, s = _states(tmp_path)
    for backend in ("model", "rtl"):
        assert main(["eval", "dynamics", "--arch", "dataflow", "--backend", backend, "--in", str(tmp_path / "s.npy"),
                     "--out", str(tmp_path / f"{backend}.npy")]) == 0
    err = capsys.readouterr().err
    assert "1 of 5 states outside the input range of the dataflow pipeline" in err
    model, rtl = np.load(tmp_path / "model.npy"), np.load(tmp_path / "rtl.npy")
    np.testing.assert_array_equal(model, rtl)
    assert np.isnan(model[2]).all() and not np.isnan(np.delete(model, 2, axis=0)).any()
    ref = ne_base(robot, s[:, 0], s[:, 1], s[:, 2])
    ok = [0, 1, 3, 4]
    assert np.abs(model[ok] - ref[ok]).max() / np.abs(ref[ok]).max() < 1e-6


@pytest.mark.parametrize("extra, message", [
    (["--arch", "dataflow", "--pes", "4"], "--pes configures the SIMD array"),
    (["--multipliers", "4"], "--multipliers configures the dataflow pipeline"),
    (["--arch", "dataflow", "--multipliers", "0"], "--multipliers must be in 1..512"),
    (["--arch", "dataflow", "--width", "40"], "--width must be in 8..32 bits with --arch dataflow"),
    (["--arch", "dataflow", "--f-ext", "1", "0", "0"], "without an external wrench"),
])
def test_eval_dynamics_option_errors(tmp_path, capsys, extra, message):
    _states(tmp_path)
    assert main(["eval", "dynamics", "--backend", "model", "--in", str(tmp_path / "s.npy"),
                 "--out", str(tmp_path / "t.npy")] + extra) == 2
    assert message in capsys.readouterr().err


def test_verilog(tmp_path, capsys):
    assert main(["verilog", "dynamics-dataflow", "--multipliers", "32", "--trig", "host",
                 "-o", str(tmp_path / "d.v")]) == 0
    out = capsys.readouterr().out
    n_mul = int(re.search(r"for (\d+) multiplications", out).group(1))
    assert "32 multipliers" in out and f"a torque set every {-(-n_mul // 32)} cycles" in out
    assert "module" in (tmp_path / "d.v").read_text()
    assert main(["verilog", "dynamics-dataflow", "--multipliers", "0"]) == 2


def test_verilog_link_clusters_and_cluster_errors(tmp_path, capsys):
    assert main(["verilog", "dynamics-dataflow", "--multipliers", "24", "--cluster", "links", "--trig", "host",
                 "-o", str(tmp_path / "d.v")]) == 0
    out = capsys.readouterr().out
    pairs = [int(x) for x in re.search(r"a cluster per link, of ([\d + ]+) unit pairs", out).group(1).split(" + ")]
    assert f"{sum(pairs)} multipliers + {sum(pairs)} adders" in out and sum(pairs) <= 24
    with pytest.raises(SystemExit):                     # argparse refuses the value
        main(["verilog", "dynamics-dataflow", "--cluster", "many"])
    assert "must be an integer (unit pairs per cluster) or 'links'" in capsys.readouterr().err
    assert main(["verilog", "dynamics-dataflow", "--multipliers", "24", "--cluster", "30"]) == 2
    assert "--cluster must be in 0..24" in capsys.readouterr().err


def test_verilog_multiply_adds_and_split_clusters(tmp_path, capsys):
    assert main(["verilog", "dynamics-dataflow", "--multipliers", "24", "--width", "26", "--cluster", "links",
                 "--fuse", "--max-cluster", "5", "--trig", "host", "-o", str(tmp_path / "d.v")]) == 0
    out = capsys.readouterr().out
    mul = [int(x) for x in re.search(r"link clusters of ([\d + ]+) multipliers", out).group(1).split(" + ")]
    add = [int(x) for x in re.search(r"multipliers and ([\d + ]+) adders", out).group(1).split(" + ")]
    n_fused = int(re.search(r"\((\d+) of them multiply-adds\)", out).group(1))
    n_add = int(re.search(r"\+ (\d+) additions", out).group(1))
    assert max(mul) <= 5 and f"{sum(mul)} multipliers + {sum(add)} adders" in out and sum(mul) <= 24
    assert n_fused + n_add == 207                        # the PUMA's additions, each fused or not
    assert main(["verilog", "dynamics-dataflow", "--multipliers", "24", "--max-cluster", "5"]) == 2
    assert "--max-cluster 5: an integer >= 1, with --cluster links --fuse" in capsys.readouterr().err
