"""Robot description format: the PUMA preset against Lee's table, validation messages, round trips."""

import math

import numpy as np
import pytest

from robocordic.gen.robot import PRESETS, Link, RobotError, chain, dumps_robot, load_robot, parse_robot

MINIMAL = """
name = "two"
gravity = [0.0, 0.0, -9.81]
[[link]]
joint = "revolute"
alpha = 0.0
a = 1.0
d = 0.0
theta = 0.0
mass = 1.0
com = [0.5, 0.0, 0.0]
inertia = [0.1, 0.2, 0.3, 0.0, 0.0, 0.0]
[[link]]
joint = "prismatic"
alpha = 0.0
a = 0.0
d = 0.1
theta = 0.0
"""


def test_puma_preset_matches_lee_table():
    robot = load_robot("puma560")
    assert "puma560" in PRESETS
    assert robot.n == 6 and robot.name == "puma560"
    # Fu, Gonzalez & Lee's table in mm and degrees (shared/notes/puma560.md), converted here.
    alpha_deg = [-90, 0, 90, -90, 90, 0]
    a_mm = [0, 431.8, -20.32, 0, 0, 0]
    d_mm = [0, 149.09, 0, 433.07, 0, 56.25]
    for link, al, a, d in zip(robot.links, alpha_deg, a_mm, d_mm):
        assert link.joint == "revolute"
        assert link.alpha == pytest.approx(math.radians(al), abs=1e-15)
        assert link.a == pytest.approx(a / 1000, abs=1e-15)
        assert link.d == pytest.approx(d / 1000, abs=1e-15)
        assert link.theta == 0.0
    np.testing.assert_array_equal(robot.gravity, [0.0, 0.0, -9.80621])
    # Armstrong/Corke masses (notes), the total the dynamics issues rely on.
    assert [lk.mass for lk in robot.links] == [0.0, 17.4, 4.8, 0.82, 0.34, 0.09]
    assert all(lk.has_dynamics for lk in robot.links)


def test_link_transform_is_standard_dh():
    def rz(t):
        c, s = math.cos(t), math.sin(t)
        return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])

    def rx(t):
        c, s = math.cos(t), math.sin(t)
        return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])

    def tz(d):
        m = np.eye(4)
        m[2, 3] = d
        return m

    def tx(a):
        m = np.eye(4)
        m[0, 3] = a
        return m

    rev = Link("revolute", alpha=0.3, a=0.2, d=-0.1, theta=0.4)
    pri = Link("prismatic", alpha=-1.1, a=0.05, d=0.3, theta=0.7)
    for q in (0.0, 1.3, -2.0):
        np.testing.assert_allclose(rev.transform(q), rz(0.4 + q) @ tz(-0.1) @ tx(0.2) @ rx(0.3), atol=1e-15)
        np.testing.assert_allclose(pri.transform(q), rz(0.7) @ tz(0.3 + q) @ tx(0.05) @ rx(-1.1), atol=1e-15)
    assert rev.transform(np.zeros((5, 2))).shape == (5, 2, 4, 4)


def test_minimal_file_and_defaults(tmp_path):
    path = tmp_path / "two.toml"
    path.write_text(MINIMAL)
    robot = load_robot(path)
    assert robot.n == 2 and robot.source == str(path)
    assert robot.links[0].has_dynamics and not robot.links[1].has_dynamics
    assert robot.links[1].mass == 0.0
    np.testing.assert_array_equal(robot.links[0].inertia, np.diag([0.1, 0.2, 0.3]))
    assert load_robot(str(path)).n == 2
    assert load_robot(robot) is robot


def test_default_gravity_is_the_papers():
    robot = parse_robot(MINIMAL.replace("gravity = [0.0, 0.0, -9.81]\n", ""))
    np.testing.assert_array_equal(robot.gravity, [0.0, 0.0, -9.80621])


def test_round_trip_preserves_everything():
    for robot in (load_robot("puma560"), chain(7, seed=3, joints="mixed")):
        again = parse_robot(dumps_robot(robot))
        assert again.name == robot.name and again.n == robot.n
        for x, y in zip(robot.links, again.links):
            assert (x.joint, x.alpha, x.a, x.d, x.theta, x.mass, x.qlim) == \
                   (y.joint, y.alpha, y.a, y.d, y.theta, y.mass, y.qlim)
            np.testing.assert_array_equal(x.com, y.com)
            np.testing.assert_array_equal(x.inertia, y.inertia)


def test_chain_is_reproducible_and_physical():
    a, b = chain(5, seed=11), chain(5, seed=11)
    assert all(x.alpha == y.alpha and x.mass == y.mass for x, y in zip(a.links, b.links))
    assert all(lk.physically_consistent() for lk in a.links)
    assert [lk.joint for lk in chain(3, joints=["prismatic", "revolute", "prismatic"]).links] == \
        ["prismatic", "revolute", "prismatic"]
    with pytest.raises(ValueError, match="n must be"):
        chain(0)


def test_arrays_are_read_only():
    robot = load_robot("puma560")
    with pytest.raises(ValueError):
        robot.links[1].com[0] = 1.0
    with pytest.raises(ValueError):
        robot.gravity[2] = 0.0


@pytest.mark.parametrize("old, new, pattern", [
    ('joint = "prismatic"', 'joint = "spherical"', r"link 2: field 'joint' must be one of"),
    ("mass = 1.0", "mass = -1.0", r"link 1: field 'mass' must be >= 0"),
    ("mass = 1.0", 'mass = "heavy"', r"link 1: field 'mass' must be a number"),
    ("mass = 1.0", "mass = nan", r"link 1: field 'mass' must be finite"),
    ("a = 1.0", "a = inf", r"link 1: field 'a' must be finite"),
    ("a = 1.0\n", "", r"link 1: missing required field 'a'"),
    ("inertia = [0.1, 0.2, 0.3, 0.0, 0.0, 0.0]", "inertia = [0.1, 0.2, 0.3, 0.5, 0.0, 0.0]",
     r"link 1: field 'inertia' .* not positive semi-definite"),
    ("inertia = [0.1, 0.2, 0.3, 0.0, 0.0, 0.0]", "inertia = [0.1, 0.2, 0.3]",
     r"link 1: field 'inertia' must be a list of 6 numbers"),
    ("com = [0.5, 0.0, 0.0]", "com = [0.5, 0.0]", r"link 1: field 'com' must be a list of 3 numbers"),
    ("gravity = [0.0, 0.0, -9.81]", "gravity = [0.0, -9.81]", r"field 'gravity' must be a list of 3"),
    ('name = "two"', "name = 3", r"field 'name' must be a non-empty string"),
    ("d = 0.1\n", "d = 0.1\nqlim = [1.0, -1.0]\n", r"link 2: field 'qlim' must be \[lower, upper\]"),
    ("d = 0.1\n", "d = 0.1\nspeed = 3\n", r"link 2: unknown field\(s\) \['speed'\]"),
    ('name = "two"', 'name = "two"\ncolour = "red"', r"unknown top-level field\(s\) \['colour'\]"),
    ("[[link]]", "[[lnk]]", r"unknown top-level"),
    ("inertia = [0.1, 0.2, 0.3, 0.0, 0.0, 0.0]\n", "",
     r"link 1: has 'mass', 'com' but no 'inertia'; 'mass', 'com' and 'inertia' go together"),
    ("com = [0.5, 0.0, 0.0]\n", "", r"link 1: has 'mass', 'inertia' but no 'com'"),
    ("mass = 1.0\n", "", r"link 1: has 'com', 'inertia' but no 'mass'"),
])
def test_bad_files_name_file_link_and_field(tmp_path, old, new, pattern):
    assert old in MINIMAL
    path = tmp_path / "bad.toml"
    path.write_text(MINIMAL.replace(old, new, 1))
    with pytest.raises(RobotError, match=pattern) as info:
        load_robot(path)
    assert str(path) in str(info.value)


def test_dynamics_fields_all_or_none(tmp_path):
    """A link gives mass, com and inertia together, or none of them (kinematics only)."""
    for field in ("mass", "com", "inertia"):
        assert f"\n{field} = " in MINIMAL
    lines = [ln for ln in MINIMAL.splitlines()
             if not ln.startswith(("mass = ", "com = ", "inertia = "))]
    robot = parse_robot("\n".join(lines) + "\n")
    assert not any(lk.has_dynamics for lk in robot.links)
    assert load_robot("puma560").links[1].has_dynamics


def test_not_toml_and_unknown_name(tmp_path):
    path = tmp_path / "x.toml"
    path.write_text("name = \n")
    with pytest.raises(RobotError, match="not valid TOML"):
        load_robot(path)
    with pytest.raises(RobotError, match="neither a preset .*puma560.* nor an existing file"):
        load_robot("puma9000")
    with pytest.raises(RobotError, match="at least one"):
        parse_robot('name = "empty"\n')
