"""gen.ik_eval: the pipeline's answers per pose and configuration, in one run or one per configuration."""

import numpy as np
import pytest

from robocordic.gen.ik_eval import model_angles, pipeline_solutions, sample_poses
from robocordic.gen.ik_plan import build_ik_plan
from robocordic.hdl.cordic_config import CordicConfig
from robocordic.sim.golden import kinematics as kin


@pytest.fixture(scope="module")
def plan():
    return build_ik_plan("puma560", arch="unrolled", base_config=CordicConfig(width=16, frac=13))


def test_every_configuration_in_one_run_equals_one_run_each(plan):
    T, configs = sample_poses("puma560", 5, np.random.default_rng(1))
    assert T.shape == (5, 4, 4) and configs.shape == (5, 4)
    angles, status = pipeline_solutions(plan, T, np.array(kin.CONFIGS), "model")
    assert angles.shape == (5, 8, 6) and status.shape == (5, 8)
    for k in (0, 3):
        one, one_status = pipeline_solutions(plan, T, kin.CONFIGS[k], "model")
        np.testing.assert_array_equal(one, angles[:, k])
        np.testing.assert_array_equal(one_status, status[:, k])
    # one configuration per pose (K == N: the shape alone would be ambiguous)
    per_pose, _status = pipeline_solutions(plan, T, configs, "model", every_pose=False)
    raw, _out = model_angles(plan, T, configs)
    np.testing.assert_array_equal(per_pose, kin.wrap_angle(raw))


def test_bad_configurations_and_backend(plan):
    T, _configs = sample_poses("puma560", 2, np.random.default_rng(2))
    with pytest.raises(ValueError, match="K x 4"):
        pipeline_solutions(plan, T, np.ones((3, 3)), every_pose=True)
    with pytest.raises(ValueError, match="backend must be"):
        model_angles(plan, T, (1, 1, 1, 1), backend="spice")
