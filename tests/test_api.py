"""The public face: ``import robocordic`` and nothing else, from a directory outside the checkout.

The README's "Use it in your design" snippet is run exactly as printed (extracted from README.md), in
a fresh interpreter whose working directory is a temporary directory, so it sees only the installed
package.  Its printed magnitude and angle are held against ``math.hypot`` / ``math.atan2`` within the
PE's analytic error bound, and its Verilog against the component's ports.
"""

import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from amaranth.hdl import Fragment

import robocordic
from robocordic.gen.puma_ik import puma_ik_graph
from robocordic.sim.bitexact.cordic import error_bound

README = Path(__file__).resolve().parents[1] / "README.md"


def _python(code, cwd):
    # -I: isolated mode (no PYTHONPATH, no user site, script directory only), as a user's script runs
    return subprocess.run([sys.executable, "-I", "-c", code], cwd=cwd, capture_output=True, text=True,
                          timeout=300)


def readme_snippet():
    """The first ```python block after the README's "Use it in your design" heading."""
    text = README.read_text()
    section = text.split("## Use it in your design", 1)
    assert len(section) == 2, "README has no 'Use it in your design' section"
    match = re.search(r"```python\n(.*?)```", section[1], re.S)
    assert match, "the 'Use it in your design' section has no python block"
    return match.group(1)


def test_readme_snippet_is_short():
    lines = [line for line in readme_snippet().splitlines() if line.strip()]
    assert len(lines) < 20, f"the README snippet has {len(lines)} lines"


def test_readme_snippet_builds_emits_and_simulates(tmp_path):
    code = readme_snippet()
    assert re.findall(r"^(?:from|import) (\w+)", code, re.M) and all(
        name in ("amaranth", "robocordic") for name in re.findall(r"^(?:from|import) (\w+)", code, re.M))
    run = _python(code, tmp_path)
    assert run.returncode == 0, run.stderr
    magnitude, angle = (float(v) for v in run.stdout.split())
    config = robocordic.CordicConfig(mode="vectoring")
    lsb = 2.0 ** -config.frac
    bound = error_bound(config, "circular", "vectoring") * lsb
    assert abs(magnitude - math.hypot(3, 4)) <= bound
    assert abs(angle - math.atan2(4, 3)) <= bound
    # what the README says the snippet prints, and the bound it quotes, are today's
    after = README.read_text().split("## Use it in your design", 1)[1]
    assert f"It prints `{run.stdout.strip()}`" in after
    assert f"({error_bound(config, 'circular', 'vectoring'):.2f} LSB of" in after
    verilog = (tmp_path / "polar.v").read_text()
    assert re.search(r"^module polar\(", verilog, re.M)
    for port in ("i__payload", "i__valid", "i__ready", "o__payload", "o__valid", "o__ready"):
        assert re.search(rf"\b(input|output)\b[^;]*\b{port}\b", verilog), port


@pytest.mark.parametrize("name", ["hdl", "gen", "sim"])
def test_no_generic_top_level_packages(tmp_path, name):
    run = _python(f"import {name}", tmp_path)
    assert run.returncode != 0 and "ModuleNotFoundError" in run.stderr


def test_public_names():
    for name in robocordic.__all__:
        assert getattr(robocordic, name) is not None, name
    # the names a user instantiates are the library's own classes, not copies
    from robocordic.hdl.cordic import CordicPE
    from robocordic.hdl.delay import TappedDelayLine
    assert robocordic.CordicPE is CordicPE and robocordic.TappedDelayLine is TappedDelayLine


def test_ik_pipeline_from_one_call():
    """build_ik_plan(robot) -> IKPipeline and its bit-exact model: the angles come back to the joint
    vector the pose was made from (the golden model's forward kinematics and configuration)."""
    from robocordic.sim.golden.kinematics import config_indicators
    robot = robocordic.load_robot("puma560")
    plan = robocordic.build_ik_plan(robot, arch="serial")
    assert len(plan.ccms) == len(puma_ik_graph(robot).ccms) == 28    # one PE per CCM of the graph
    pipeline = robocordic.IKPipeline(plan)
    assert {"i", "o"} <= set(pipeline.signature.members)
    Fragment.get(pipeline, None)          # it elaborates from the plan alone
    q = np.array([[0.3, -0.5, 0.4, 0.2, 0.7, 0.1]])
    poses = robocordic.fkine(robot, q)
    codes = robocordic.encode_poses(plan, poses, config_indicators(robot, q))
    angles = robocordic.decode_angles(plan, robocordic.pipeline_model(plan, codes))
    assert np.max(np.abs(np.angle(np.exp(1j * (angles - q))))) < 1e-4
