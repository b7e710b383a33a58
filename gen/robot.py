"""Robot descriptions: a validated TOML format of standard Denavit-Hartenberg links with rigid-body data.

A robot file looks like this (one ``[[link]]`` table per joint, base to hand)::

    name = "puma560"
    gravity = [0.0, 0.0, -9.80621]     # gravitational acceleration in base coordinates, m/s^2
    [[link]]
    joint = "revolute"                 # or "prismatic"
    alpha = -1.5707963267948966        # rad, twist about x_i
    a = 0.0                            # m, length along x_i
    d = 0.0                            # m, offset along z_{i-1}; constant part for a prismatic joint
    theta = 0.0                        # rad, angle about z_{i-1}; constant part for a revolute joint
    mass = 0.0                         # kg
    com = [0.0, 0.0, 0.0]              # centre of mass in link frame i, m
    inertia = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # Ixx, Iyy, Izz, Ixy, Iyz, Ixz about the COM, frame i, kg m^2
    qlim = [-2.8, 2.8]                 # optional joint range (rad or m)

The link transform is the standard DH one, ``A_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``, with the joint
variable added to ``theta`` (revolute) or ``d`` (prismatic).

Validation rules (a violation raises :class:`RobotError`, a ``ValueError`` whose message names the file, the
link index, 1-based as in the DH table, and the field):

- ``name`` a non-empty string; ``gravity`` a 3-vector of finite numbers (optional, default
  ``[0, 0, -9.80621]``, the paper's constant); at least one ``[[link]]``; no unknown keys anywhere.
- ``joint`` is ``"revolute"`` or ``"prismatic"``; ``alpha, a, d, theta`` finite numbers (required).
- ``mass`` finite and **non-negative**.  Zero is allowed on purpose: a link whose mass does not matter
  (the PUMA's link 1 in Armstrong/Corke's data carries only a rotor inertia about its axis) or a purely
  kinematic description.  A negative mass is rejected.
- ``inertia`` six finite numbers forming a symmetric positive semi-definite tensor (eigenvalues
  >= -1e-12 * max(1, |I|)).  The triangle inequality (``Ixx + Iyy >= Izz`` ...) is *not* enforced, because
  the published PUMA data with a lumped rotor inertia violates it; it is reported by
  :meth:`Link.physically_consistent`.
- ``com`` a 3-vector of finite numbers.  ``mass``, ``com`` and ``inertia`` go together: a link gives all
  three, or none for a kinematics-only robot (they default to zero and :attr:`Link.has_dynamics` is
  False); a link with some of them is an error naming the link and the missing field.
- ``qlim`` (optional) two finite numbers with ``lower < upper``.
"""

from dataclasses import dataclass, field
import math
from pathlib import Path
import tomllib

import numpy as np

from robocordic.hdl.errors import RobocordicError

__all__ = ["RobotError", "Link", "Robot", "PRESETS", "load_robot", "parse_robot", "dumps_robot", "chain",
           "DEFAULT_GRAVITY"]

#: The paper's gravitational constant, pointing down the base z axis (m/s^2).
DEFAULT_GRAVITY = (0.0, 0.0, -9.80621)

_PRESET_DIR = Path(__file__).with_name("robots")
#: Names accepted by :func:`load_robot` besides file paths.
PRESETS = tuple(sorted(p.stem for p in _PRESET_DIR.glob("*.toml")))

_JOINTS = ("revolute", "prismatic")
_TOP_KEYS = {"name", "gravity", "link", "description"}
_LINK_KEYS = {"joint", "alpha", "a", "d", "theta", "mass", "com", "inertia", "qlim", "name"}
#: A link's dynamics: all three fields or none.
_DYNAMICS_KEYS = ("mass", "com", "inertia")


class RobotError(RobocordicError):
    """A robot description is malformed; the message names the file, link and field."""


def _frozen(array):
    array = np.array(array, dtype=np.float64)
    array.setflags(write=False)
    return array


def inertia_matrix(six):
    """3 x 3 tensor from ``(Ixx, Iyy, Izz, Ixy, Iyz, Ixz)`` (kg m^2)."""
    ixx, iyy, izz, ixy, iyz, ixz = (float(v) for v in six)
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


@dataclass(frozen=True, eq=False)
class Link:
    """One standard-DH link (joint i and the body that follows it).

    Attributes
    ----------
    joint : str
        ``"revolute"`` (variable added to ``theta``) or ``"prismatic"`` (variable added to ``d``).
    alpha, a, d, theta : float
        DH twist (rad), length (m), offset (m), angle (rad); constant parts.
    mass : float
        kg, >= 0.
    com : numpy.ndarray, shape (3,)
        Centre of mass in link frame i, m.
    inertia : numpy.ndarray, shape (3, 3)
        Inertia tensor about the centre of mass, expressed in link frame i, kg m^2; symmetric PSD.
    qlim : tuple of float or None
        Joint range ``(lower, upper)``, rad or m.
    has_dynamics : bool
        False when the file gave none of ``mass``, ``com``, ``inertia``.
    """

    joint: str
    alpha: float
    a: float
    d: float
    theta: float
    mass: float = 0.0
    com: np.ndarray = field(default_factory=lambda: _frozen(np.zeros(3)))
    inertia: np.ndarray = field(default_factory=lambda: _frozen(np.zeros((3, 3))))
    qlim: tuple | None = None
    has_dynamics: bool = True
    name: str | None = None

    def __post_init__(self):
        object.__setattr__(self, "com", _frozen(self.com))
        inertia = np.asarray(self.inertia, dtype=np.float64)
        if inertia.shape == (6,):
            inertia = inertia_matrix(inertia)
        object.__setattr__(self, "inertia", _frozen(inertia))
        if self.qlim is not None:
            object.__setattr__(self, "qlim", (float(self.qlim[0]), float(self.qlim[1])))

    @property
    def revolute(self):
        return self.joint == "revolute"

    @property
    def inertia6(self):
        """``(Ixx, Iyy, Izz, Ixy, Iyz, Ixz)`` in kg m^2, the file's order."""
        i = self.inertia
        return (i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[1, 2], i[0, 2])

    def physically_consistent(self, tol=1e-12):
        """True when the principal moments satisfy the triangle inequality (a real rigid body)."""
        ev = np.linalg.eigvalsh(self.inertia)
        s = ev.sum()
        return bool(np.all(ev >= -tol) and np.all(s - 2 * ev >= -tol * max(1.0, s)))

    def transform(self, q):
        """DH transforms ``A_i(q)``, shape ``q.shape + (4, 4)``."""
        q = np.asarray(q, dtype=np.float64)
        theta = self.theta + (q if self.revolute else 0.0)
        d = self.d + (0.0 if self.revolute else q)
        theta, d = np.broadcast_arrays(theta, d)
        ct, st = np.cos(theta), np.sin(theta)
        ca, sa = math.cos(self.alpha), math.sin(self.alpha)
        out = np.zeros(theta.shape + (4, 4))
        out[..., 0, 0] = ct
        out[..., 0, 1] = -st * ca
        out[..., 0, 2] = st * sa
        out[..., 0, 3] = self.a * ct
        out[..., 1, 0] = st
        out[..., 1, 1] = ct * ca
        out[..., 1, 2] = -ct * sa
        out[..., 1, 3] = self.a * st
        out[..., 2, 1] = sa
        out[..., 2, 2] = ca
        out[..., 2, 3] = d
        out[..., 3, 3] = 1.0
        return out


@dataclass(frozen=True, eq=False)
class Robot:
    """A serial manipulator: name, gravity and DH links from base to hand.

    Attributes
    ----------
    name : str
    gravity : numpy.ndarray, shape (3,)
        Gravitational acceleration in base coordinates, m/s^2 (e.g. ``[0, 0, -9.80621]``).
    links : tuple of Link
    source : str
        Where the description came from (file path, preset name or ``"<string>"``), used in messages.
    """

    name: str
    gravity: np.ndarray
    links: tuple
    source: str = "<robot>"
    description: str = ""

    def __post_init__(self):
        object.__setattr__(self, "gravity", _frozen(self.gravity))
        object.__setattr__(self, "links", tuple(self.links))

    @property
    def n(self):
        """Number of joints."""
        return len(self.links)

    @property
    def qlim(self):
        """``(n, 2)`` array of joint ranges; ``(-inf, inf)`` where a link has none."""
        return np.array([lk.qlim if lk.qlim is not None else (-np.inf, np.inf) for lk in self.links])

    def within_limits(self, q):
        """Boolean ``q.shape[:-1]``: every joint inside its ``qlim`` (revolute angles compared as given)."""
        q = np.asarray(q, dtype=np.float64)
        lim = self.qlim
        return np.all((q >= lim[:, 0]) & (q <= lim[:, 1]), axis=-1)

    def __repr__(self):
        return f"Robot({self.name!r}, n={self.n}, source={self.source!r})"


# ------------------------------------------------------------------------------------------------
# Loading and validation


def _number(value, where, fieldname):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise RobotError(f"{where}: field '{fieldname}' must be a number, not {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise RobotError(f"{where}: field '{fieldname}' must be finite, not {value!r}")
    return value


def _vector(value, n, where, fieldname):
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise RobotError(f"{where}: field '{fieldname}' must be a list of {n} numbers, not {value!r}")
    return [_number(v, where, f"{fieldname}[{i}]") for i, v in enumerate(value)]


def _parse_link(table, index, source):
    where = f"{source}: link {index}"
    if not isinstance(table, dict):
        raise RobotError(f"{where}: must be a [[link]] table")
    unknown = set(table) - _LINK_KEYS
    if unknown:
        raise RobotError(f"{where}: unknown field(s) {sorted(unknown)}; allowed: {sorted(_LINK_KEYS)}")
    for key in ("joint", "alpha", "a", "d", "theta"):
        if key not in table:
            raise RobotError(f"{where}: missing required field '{key}'")
    joint = table["joint"]
    if joint not in _JOINTS:
        raise RobotError(f"{where}: field 'joint' must be one of {list(_JOINTS)}, not {joint!r}")
    alpha, a, d, theta = (_number(table[k], where, k) for k in ("alpha", "a", "d", "theta"))
    given = [k for k in _DYNAMICS_KEYS if k in table]
    if given and len(given) < len(_DYNAMICS_KEYS):
        missing = [k for k in _DYNAMICS_KEYS if k not in table]
        raise RobotError(f"{where}: has {', '.join(repr(k) for k in given)} but no "
                         f"{' or '.join(repr(k) for k in missing)}; 'mass', 'com' and 'inertia' go "
                         f"together (give all three, or none for a kinematics-only link)")
    has_dynamics = bool(given)
    mass = _number(table.get("mass", 0.0), where, "mass")
    if mass < 0:
        raise RobotError(f"{where}: field 'mass' must be >= 0 kg (zero allowed for a massless link), "
                         f"not {mass!r}")
    com = _vector(table.get("com", [0.0] * 3), 3, where, "com")
    six = _vector(table.get("inertia", [0.0] * 6), 6, where, "inertia")
    inertia = inertia_matrix(six)
    ev = np.linalg.eigvalsh(inertia)
    scale = max(1.0, float(np.abs(ev).max()))
    if ev.min() < -1e-12 * scale:
        raise RobotError(f"{where}: field 'inertia' (Ixx, Iyy, Izz, Ixy, Iyz, Ixz) = {six} is not positive "
                         f"semi-definite (smallest eigenvalue {ev.min():.6g} kg m^2)")
    qlim = None
    if "qlim" in table:
        lo, hi = _vector(table["qlim"], 2, where, "qlim")
        if not lo < hi:
            raise RobotError(f"{where}: field 'qlim' must be [lower, upper] with lower < upper, not {[lo, hi]}")
        qlim = (lo, hi)
    name = table.get("name")
    if name is not None and not isinstance(name, str):
        raise RobotError(f"{where}: field 'name' must be a string, not {name!r}")
    return Link(joint=joint, alpha=alpha, a=a, d=d, theta=theta, mass=mass, com=com, inertia=inertia,
                qlim=qlim, has_dynamics=has_dynamics, name=name)


def parse_robot(text, source="<string>"):
    """Parse and validate TOML ``text``; ``source`` names it in error messages."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise RobotError(f"{source}: not valid TOML: {exc}") from None
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise RobotError(f"{source}: unknown top-level field(s) {sorted(unknown)}; allowed: {sorted(_TOP_KEYS)}")
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise RobotError(f"{source}: field 'name' must be a non-empty string, not {name!r}")
    gravity = _vector(data.get("gravity", list(DEFAULT_GRAVITY)), 3, source, "gravity")
    links = data.get("link")
    if not isinstance(links, list) or not links:
        raise RobotError(f"{source}: needs at least one [[link]] table")
    parsed = tuple(_parse_link(t, i + 1, source) for i, t in enumerate(links))
    description = data.get("description", "")
    if not isinstance(description, str):
        raise RobotError(f"{source}: field 'description' must be a string")
    return Robot(name=name, gravity=np.array(gravity), links=parsed, source=source, description=description)


def load_robot(name_or_path):
    """Load a robot: a preset name (see :data:`PRESETS`), a path to a TOML file, or a :class:`Robot`.

    Raises
    ------
    RobotError
        The file is malformed (message names file, link and field), or the name is neither a preset
        nor an existing file.
    """
    if isinstance(name_or_path, Robot):
        return name_or_path
    key = str(name_or_path)
    if key in PRESETS:
        path = _PRESET_DIR / f"{key}.toml"
        return parse_robot(path.read_text(), source=f"preset '{key}' ({path})")
    path = Path(key)
    if path.is_file():
        return parse_robot(path.read_text(), source=str(path))
    raise RobotError(f"robot {key!r} is neither a preset ({', '.join(PRESETS)}) nor an existing file")


def _fmt(x):
    return repr(float(x))


def dumps_robot(robot):
    """TOML text of ``robot`` in the format :func:`parse_robot` reads (round trip exact)."""
    lines = [f"name = {robot.name!r}".replace("'", '"'),
             f"gravity = [{', '.join(_fmt(g) for g in robot.gravity)}]"]
    for lk in robot.links:
        lines += ["", "[[link]]", f'joint = "{lk.joint}"']
        lines += [f"{k} = {_fmt(getattr(lk, k))}" for k in ("alpha", "a", "d", "theta")]
        if lk.has_dynamics:
            lines += [f"mass = {_fmt(lk.mass)}",
                      f"com = [{', '.join(_fmt(c) for c in lk.com)}]",
                      f"inertia = [{', '.join(_fmt(c) for c in lk.inertia6)}]"]
        if lk.qlim is not None:
            lines.append(f"qlim = [{_fmt(lk.qlim[0])}, {_fmt(lk.qlim[1])}]")
    return "\n".join(lines) + "\n"


def chain(n, seed=0, joints="revolute", gravity=DEFAULT_GRAVITY, name=None):
    """A random ``n``-link test chain with physically consistent rigid-body data.

    Parameters
    ----------
    n : int
        Number of links, >= 1.
    seed : int
        numpy random seed; the same seed gives the same chain.
    joints : str or sequence of str
        ``"revolute"``, ``"prismatic"``, ``"mixed"`` (random), or one kind per link.
    """
    if not isinstance(n, int) or n < 1:
        raise ValueError(f"chain: n must be an integer >= 1, not {n!r}")
    rng = np.random.default_rng(seed)
    if isinstance(joints, str):
        if joints == "mixed":
            kinds = [str(k) for k in rng.choice(_JOINTS, size=n)]
        elif joints in _JOINTS:
            kinds = [joints] * n
        else:
            raise ValueError(f"chain: joints must be 'revolute', 'prismatic', 'mixed' or a list, not {joints!r}")
    else:
        kinds = list(joints)
        if len(kinds) != n or any(k not in _JOINTS for k in kinds):
            raise ValueError(f"chain: joints list must hold {n} entries from {_JOINTS}")
    links = []
    for kind in kinds:
        principal = rng.uniform(0.01, 0.5, size=3)
        # Principal moments from a random box so the triangle inequality holds.
        ix, iy, iz = principal[1] + principal[2], principal[0] + principal[2], principal[0] + principal[1]
        rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        inertia = rot @ np.diag([ix, iy, iz]) @ rot.T
        links.append(Link(joint=kind, alpha=float(rng.choice([-np.pi / 2, 0.0, np.pi / 2])),
                          a=float(rng.uniform(-0.5, 0.5)), d=float(rng.uniform(-0.3, 0.3)),
                          theta=float(rng.uniform(-np.pi, np.pi)), mass=float(rng.uniform(0.5, 10.0)),
                          com=rng.uniform(-0.2, 0.2, size=3), inertia=(inertia + inertia.T) / 2))
    return Robot(name=name or f"chain{n}-seed{seed}", gravity=np.array(gravity, dtype=float), links=links,
                 source=f"gen.robot.chain({n}, seed={seed})")
