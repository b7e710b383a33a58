"""NE in base coordinates: solver agreement and physics identities against independent references.

The references are forward kinematics (``gen.robot.Link.transform``, the kinematics helper's code) and
finite differences: potential energy, kinetic energy from finite-differenced link velocities, the
geometric Jacobian.  None of them uses the Newton-Euler code.
"""

import json

import numpy as np
import pytest

from robocordic.gen.cli import main
from robocordic.gen.commands import simd as simd_commands
from robocordic.gen.robot import Link, Robot, load_robot
from robocordic.gen.testrobots import chain, random_states, stanford
from robocordic.sim.golden.dynamics import RECURRENCES, ne_base, program_traces, recurrence_lengths
from robocordic.sim.golden.recurrence import validate_trace
from robocordic.sim.golden.rne_link import rne_link


def robots():
    return [load_robot("puma560"), stanford(), chain(1, 3), chain(2, 4, prismatic=[1]),
            chain(5, 5, prismatic="mixed"), chain(7, 6, alpha="right"), chain(9, 7, prismatic=[0, 4])]


ROBOTS = robots()
IDS = [r.name for r in ROBOTS]


def frames(robot, q):
    """Base-to-link transforms ``T[i]`` (i = 0..n), each (N, 4, 4)."""
    q = np.atleast_2d(q)
    T = [np.broadcast_to(np.eye(4), (q.shape[0], 4, 4))]
    for i, lk in enumerate(robot.links):
        T.append(T[-1] @ lk.transform(q[:, i]))
    return T


def potential(robot, q):
    """V = -sum m_i g . c_i (J), gravity from the description."""
    T = frames(robot, q)
    V = 0.0
    for i, lk in enumerate(robot.links):
        c = T[i + 1][:, :3, :3] @ lk.com + T[i + 1][:, :3, 3]
        V = V - lk.mass * c @ robot.gravity
    return V


def kinetic(robot, q, qd, h=1e-6):
    """Kinetic energy from central differences of the link poses along qd."""
    Tp, Tm, T0 = frames(robot, q + h * qd), frames(robot, q - h * qd), frames(robot, q)
    K = 0.0
    for i, lk in enumerate(robot.links):
        def com(T):
            return T[:, :3, :3] @ lk.com + T[:, :3, 3]
        v = (com(Tp[i + 1]) - com(Tm[i + 1])) / (2 * h)
        R = T0[i + 1][:, :3, :3]
        W = (Tp[i + 1][:, :3, :3] - Tm[i + 1][:, :3, :3]) / (2 * h) @ np.swapaxes(R, 1, 2)
        w = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], axis=-1)
        Iw = R @ lk.inertia @ np.swapaxes(R, 1, 2)
        K = K + 0.5 * lk.mass * np.sum(v * v, axis=-1) + 0.5 * np.einsum("ni,nij,nj->n", w, Iw, w)
    return K


def jacobian(robot, q, h=1e-6):
    """Geometric Jacobian (N, 6, n) at the origin of frame n, base coordinates, by central differences."""
    N, n = q.shape
    J = np.zeros((N, 6, n))
    R = frames(robot, q)[-1][:, :3, :3]
    for j in range(n):
        dq = np.zeros(n)
        dq[j] = h
        Tp, Tm = frames(robot, q + dq)[-1], frames(robot, q - dq)[-1]
        J[:, :3, j] = (Tp[:, :3, 3] - Tm[:, :3, 3]) / (2 * h)
        W = (Tp[:, :3, :3] - Tm[:, :3, :3]) / (2 * h) @ np.swapaxes(R, 1, 2)
        J[:, 3:, j] = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], axis=-1)
    return J


def scale_of(t):
    return max(1.0, float(np.abs(t).max()))


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_three_solvers_agree(robot):
    q, qd, qdd = random_states(robot, 40, seed=1)
    rng = np.random.default_rng(2)
    fe, me = rng.normal(size=(40, 3)), rng.normal(size=(40, 3))
    ref = ne_base(robot, q, qd, qdd, fe, me)
    runs = [ne_base(robot, q, qd, qdd, fe, me, "doubling")]
    runs += [ne_base(robot, q, qd, qdd, fe, me, "doubling", p) for p in (1, 2)]
    for p in range(1, robot.n + 1):
        runs.append(ne_base(robot, q, qd, qdd, fe, me, "pfp", p))
        runs.append(ne_base(robot, q, qd, qdd, fe, me, "pfp", p, blocks="balanced"))
    for tau in runs:
        np.testing.assert_allclose(tau, ref, rtol=0, atol=1e-12 * scale_of(ref))


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_static_torques_are_the_gradient_of_potential_energy(robot):
    q, _, _ = random_states(robot, 20, seed=3)
    zero = np.zeros_like(q)
    tau = ne_base(robot, q, zero, zero)
    h = 1e-6
    grad = np.zeros_like(q)
    for j in range(robot.n):
        dq = np.zeros(robot.n)
        dq[j] = h
        grad[:, j] = (potential(robot, q + dq) - potential(robot, q - dq)) / (2 * h)
    np.testing.assert_allclose(tau, grad, rtol=0, atol=1e-6 * scale_of(grad))


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_inertia_matrix_from_unit_accelerations_is_symmetric_positive_definite(robot):
    q, _, _ = random_states(robot, 10, seed=4)
    n = robot.n
    zero = np.zeros_like(q)
    bias = ne_base(robot, q, zero, zero)
    M = np.stack([ne_base(robot, q, zero, np.broadcast_to(np.eye(n)[j], q.shape)) - bias for j in range(n)],
                 axis=-1)
    np.testing.assert_allclose(M, np.swapaxes(M, 1, 2), rtol=0, atol=1e-12 * scale_of(M))
    assert np.all(np.linalg.eigvalsh(M) > 0)
    # and the kinetic energy 1/2 qd^T M qd equals the one from finite-differenced link velocities
    qd = np.random.default_rng(5).normal(size=q.shape)
    np.testing.assert_allclose(0.5 * np.einsum("ni,nij,nj->n", qd, M, qd), kinetic(robot, q, qd),
                               rtol=1e-7, atol=1e-9)


def mass_matrix(robot, q):
    n = robot.n
    zero = np.zeros_like(q)
    bias = ne_base(robot, q, zero, zero)
    return np.stack([ne_base(robot, q, zero, np.broadcast_to(np.eye(n)[j], q.shape)) - bias
                     for j in range(n)], axis=-1)


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_velocity_terms_are_the_christoffel_terms_of_the_inertia_matrix(robot):
    """tau = M qdd + C(q, qd) qd + g with C from derivatives of M (Lagrange).  M and g are taken at
    qd = 0, where no velocity term of NE runs, so this checks every velocity term (centripetal,
    Coriolis, gyroscopic w x (J w), which does no work and escapes the energy test)."""
    q, qd, qdd = random_states(robot, 6, seed=11)
    n = robot.n
    h = 1e-6
    dM = []
    for k in range(n):
        dq = np.zeros(n)
        dq[k] = h
        dM.append((mass_matrix(robot, q + dq) - mass_matrix(robot, q - dq)) / (2 * h))
    dM = np.stack(dM, axis=-1)                       # dM[:, i, j, k] = d M_ij / d q_k
    christoffel = 0.5 * (dM + np.swapaxes(dM, 2, 3) - np.transpose(dM, (0, 3, 2, 1)))
    coriolis = np.einsum("nijk,nj,nk->ni", christoffel, qd, qd)
    zero = np.zeros_like(q)
    expect = np.einsum("nij,nj->ni", mass_matrix(robot, q), qdd) + coriolis + ne_base(robot, q, zero, zero)
    tau = ne_base(robot, q, qd, qdd)
    np.testing.assert_allclose(tau, expect, rtol=0, atol=1e-6 * scale_of(expect))


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_power_of_the_torques_is_the_rate_of_total_energy(robot):
    """Free motion (no external force): qd . tau = d/dt (K + V) along q(t) = q + qd t + qdd t^2 / 2."""
    q, qd, qdd = random_states(robot, 10, seed=6)
    tau = ne_base(robot, q, qd, qdd)
    dt = 1e-4

    def energy(t):
        qt, qdt = q + qd * t + 0.5 * qdd * t * t, qd + qdd * t
        return kinetic(robot, qt, qdt) + potential(robot, qt)

    dE = (energy(dt) - energy(-dt)) / (2 * dt)
    power = np.sum(qd * tau, axis=-1)
    np.testing.assert_allclose(power, dE, rtol=0, atol=2e-5 * max(1.0, np.abs(dE).max()))


@pytest.mark.parametrize("robot", ROBOTS, ids=IDS)
def test_external_force_enters_through_the_jacobian_transpose(robot):
    q, qd, qdd = random_states(robot, 10, seed=7)
    rng = np.random.default_rng(8)
    fe, me = rng.normal(size=(10, 3)) * 20, rng.normal(size=(10, 3)) * 5
    delta = ne_base(robot, q, qd, qdd, fe, me) - ne_base(robot, q, qd, qdd)
    wrench = np.concatenate([fe, me], axis=-1)
    expect = np.einsum("nkj,nk->nj", jacobian(robot, q), wrench)
    np.testing.assert_allclose(delta, expect, rtol=0, atol=1e-6 * scale_of(expect))


def test_single_revolute_pendulum_analytic():
    """Joint axis horizontal (alpha = pi/2 makes z1 horizontal, but joint 1 turns about z0): rotate the
    gravity so z0 is horizontal: tau = (Izz + m r^2) qdd + m g r cos(q) for a point at (r, 0, 0)."""
    m, r, izz, g = 2.0, 0.3, 0.05, 9.80621
    inertia = np.diag([0.01, 0.02, izz])
    rob = Robot("pend", np.array([0.0, -g, 0.0]),
                [Link("revolute", 0.0, 0.0, 0.0, 0.0, mass=m, com=[r, 0, 0], inertia=inertia)])
    q = np.linspace(-3, 3, 7)[:, None]
    qd = np.full_like(q, 1.3)
    qdd = np.full_like(q, -0.7)
    tau = ne_base(rob, q, qd, qdd)
    np.testing.assert_allclose(tau[:, 0], (izz + m * r * r) * qdd[:, 0] + m * g * r * np.cos(q[:, 0]),
                               rtol=1e-13)


def test_single_vertical_prismatic_joint_analytic():
    m = 3.5
    rob = Robot("lift", np.array([0.0, 0.0, -9.80621]),
                [Link("prismatic", 0.3, 0.1, 0.0, 0.2, mass=m, com=[0.1, 0.2, 0.3], inertia=np.eye(3) * 0.1)])
    q = np.array([[0.1], [0.5]])
    tau = ne_base(rob, q, np.ones_like(q) * 2.0, np.ones_like(q) * 1.5)
    np.testing.assert_allclose(tau[:, 0], m * (1.5 + 9.80621), rtol=1e-14)


def test_vectorised_equals_one_state_at_a_time():
    robot = stanford()
    q, qd, qdd = random_states(robot, 5, seed=9)
    tau = ne_base(robot, q, qd, qdd, algorithm="pfp", processors=3)
    for k in range(5):
        np.testing.assert_array_equal(ne_base(robot, q[k], qd[k], qdd[k], algorithm="pfp", processors=3)[0],
                                      tau[k])


def test_details_hold_every_recurrence_and_a_valid_trace():
    robot = load_robot("puma560")
    q, qd, qdd = random_states(robot, 3, seed=10)
    res = ne_base(robot, q, qd, qdd, algorithm="pfp", processors=4, details=True)
    assert list(res.recurrences) == [s.name for s in RECURRENCES]
    lengths = recurrence_lengths(robot.n)
    schedule = program_traces(robot.n, "pfp", 4)
    for name, rec in res.recurrences.items():
        assert rec.length == lengths[name]
        assert rec.trace == schedule[name]
        validate_trace(rec.trace)
    # the rotation recurrence's solution is the forward kinematics' orientation
    R06 = np.stack([np.stack(row, axis=-1) for row in res.recurrences["rotation"].solution[-1]], axis=-2)
    np.testing.assert_allclose(R06, frames(robot, q)[-1][:, :3, :3], atol=1e-14)


def test_bad_inputs_name_the_problem():
    robot = load_robot("puma560")
    z = np.zeros((4, 6))
    with pytest.raises(ValueError, match="q must have shape"):
        ne_base(robot, np.zeros((4, 5)), z, z)
    with pytest.raises(ValueError, match="qd contains NaN"):
        ne_base(robot, z, np.full((4, 6), np.nan), z)
    with pytest.raises(ValueError, match="number of states"):
        ne_base(robot, z, np.zeros((3, 6)), z)
    with pytest.raises(ValueError, match=r"processors must be an integer in 1\.\.6"):
        ne_base(robot, z, z, z, algorithm="pfp", processors=7)
    with pytest.raises(ValueError, match="processors"):
        ne_base(robot, z, z, z, algorithm="pfp")
    with pytest.raises(ValueError, match="algorithm"):
        ne_base(robot, z, z, z, algorithm="fast")
    with pytest.raises(ValueError, match="f_ext must have shape"):
        ne_base(robot, z, z, z, f_ext=np.zeros(4))


def test_cli_eval_dynamics(tmp_path, capsys):
    robot = stanford()
    q, qd, qdd = random_states(robot, 7, seed=12)
    states = np.stack([q, qd, qdd], axis=1)
    np.save(tmp_path / "s.npy", states)
    np.savetxt(tmp_path / "s.csv", states.reshape(7, -1), delimiter=",")
    ref = rne_link(robot, q, qd, qdd, [1.0, 2.0, 3.0], [0.0, 0.5, 0.0])
    assert main(["eval", "dynamics", "--robot", "stanford", "--in", str(tmp_path / "s.npy"),
                 "--out", str(tmp_path / "t.npy"), "--algorithm", "pfp", "--processors", "4",
                 "--f-ext", "1", "2", "3", "--n-ext", "0", "0.5", "0",
                 "--trace", str(tmp_path / "tr.json")]) == 0
    np.testing.assert_allclose(np.load(tmp_path / "t.npy"), ref, rtol=1e-10, atol=1e-10)
    traces = json.loads((tmp_path / "tr.json").read_text())
    assert sorted(traces) == sorted(s.name for s in RECURRENCES)
    assert all(t["format"] == "robocordic.trace/1" and t["processors"] == 4 for t in traces.values())
    assert main(["eval", "dynamics", "--robot", "stanford", "--in", str(tmp_path / "s.csv"),
                 "--out", str(tmp_path / "t.csv"), "--algorithm", "doubling"]) == 0
    out = np.loadtxt(tmp_path / "t.csv", delimiter=",")
    np.testing.assert_allclose(out, rne_link(robot, q, qd, qdd), rtol=1e-10, atol=1e-10)
    capsys.readouterr()
    np.save(tmp_path / "five.npy", states[:, :, :5])
    bad = [(["--in", str(tmp_path / "five.npy"), "--robot", "stanford"], "shape"),
           (["--in", str(tmp_path / "s.npy"), "--robot", "stanford", "--algorithm", "pfp", "--processors", "7"],
            "1..6"),
           (["--in", str(tmp_path / "s.npy"), "--robot", "stanford", "--algorithm", "pfp"], "--processors"),
           (["--in", str(tmp_path / "s.npy"), "--robot", "stanford", "--backend", "rtl"], "solve_dynamics")]
    states[3, 2, 1] = np.nan
    np.save(tmp_path / "nan.npy", states)
    bad.append((["--in", str(tmp_path / "nan.npy"), "--robot", "stanford"], "nan"))
    for extra, words in bad:
        if "rtl" in extra and hasattr(simd_commands, "solve_dynamics"):
            continue
        assert main(["eval", "dynamics", "--out", str(tmp_path / "x.npy")] + extra) == 2
        assert words in capsys.readouterr().err


def test_cli_per_state_wrench(tmp_path, capsys):
    robot = load_robot("puma560")
    q, qd, qdd = random_states(robot, 6, seed=13)
    wrench = np.random.default_rng(14).normal(size=(6, 6))
    np.save(tmp_path / "s.npy", np.stack([q, qd, qdd], axis=1))
    np.savetxt(tmp_path / "w.csv", wrench, delimiter=",")
    assert main(["eval", "dynamics", "--in", str(tmp_path / "s.npy"), "--wrench", str(tmp_path / "w.csv"),
                 "--out", str(tmp_path / "t.npy")]) == 0
    np.testing.assert_allclose(np.load(tmp_path / "t.npy"), rne_link(robot, q, qd, qdd, wrench[:, :3], wrench[:, 3:]),
                               rtol=1e-10, atol=1e-10)
    np.savetxt(tmp_path / "w5.csv", wrench[:5], delimiter=",")
    capsys.readouterr()
    assert main(["eval", "dynamics", "--in", str(tmp_path / "s.npy"), "--wrench", str(tmp_path / "w5.csv"),
                 "--out", str(tmp_path / "t.npy")]) == 2
    assert "5 rows" in capsys.readouterr().err
    assert main(["eval", "dynamics", "--in", str(tmp_path / "s.npy"), "--wrench", str(tmp_path / "w.csv"),
                 "--f-ext", "1", "0", "0", "--out", str(tmp_path / "t.npy")]) == 2
    assert "not both" in capsys.readouterr().err
