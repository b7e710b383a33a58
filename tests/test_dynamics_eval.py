"""gen.dynamics_eval: the paper's step counts, the golden recurrences, recurrences on the array."""

import numpy as np

from robocordic.gen.dynamics_eval import (PAPER_PUMA_MULT_STEPS, golden_recurrence, paper_add_steps,
                                          paper_mult_steps, recurrence_solution, relative_error)


def test_paper_steps():
    assert paper_mult_steps(6) == PAPER_PUMA_MULT_STEPS == 197
    assert paper_add_steps(6) == 183
    assert paper_mult_steps(1) == 116


def test_golden_recurrences():
    rng = np.random.default_rng(1)
    v = rng.normal(size=(2, 5, 3))
    np.testing.assert_allclose(golden_recurrence("vecsum", "forward", v), np.cumsum(v, axis=1))
    m = rng.normal(size=(2, 4, 3, 3))
    fwd = golden_recurrence("matprod", "forward", m)
    np.testing.assert_allclose(fwd[:, 2], m[:, 0] @ m[:, 1] @ m[:, 2])
    back = golden_recurrence("matprod", "backward", m)
    np.testing.assert_allclose(back[:, 1], m[:, 1] @ m[:, 2] @ m[:, 3])
    np.testing.assert_allclose(golden_recurrence("matsum", "backward", m)[:, 0], m.sum(axis=1))


def test_recurrence_on_the_array_model():
    m = np.random.default_rng(2).uniform(-1, 1, (3, 4, 3, 3))
    y, ovf, program = recurrence_solution("matprod", "forward", m, lanes=2, width=24)
    assert program.lanes == 2 and not ovf.any()
    assert np.abs(y - golden_recurrence("matprod", "forward", m)).max() < 1e-4


def test_relative_error():
    gold = np.array([[1.0, -2.0], [4.0, 0.5]])
    assert relative_error(gold, gold) == 0.0
    assert abs(relative_error(gold + [[0.0, 0.02], [0.0, 0.0]], gold) - 0.01) < 1e-12
