"""Operation counts of the inverse-dynamics algorithms by instrumented execution.

Nothing here is a formula for *our* counts: the models of :mod:`robocordic.sim.golden.dynamics` and
:mod:`robocordic.sim.golden.rne_link` are run on :class:`Sym` scalars, which carry the float value and count every
multiplication and addition actually performed, attributed to the (phase, processor) the model declares
with :func:`robocordic.sim.golden.vec3.at`.  The paper's formulas appear only as the published figures we compare
against (:func:`paper_figures`).

Counting rules (what a generator of hardware/firmware for a *given* robot would do):

- ``q, qd, qdd``, the sines and cosines of the joint angles, and the external force/moment are run-time
  *variables*; the DH constants, masses, centres of mass, inertias and gravity are *structural constants*.
- An operation with a constant 0 or +-1 operand, or with two constant operands (folded at generation
  time), is free; so is a negation.  Subtraction counts as an addition.  Everything else counts.
- Work marked ``setup`` is not counted: the DH rotation matrices ``i-1R_i`` and ``ip*_i`` are inputs
  of the algorithm in the paper (item (a)), and Luh-Walker-Paul's count also starts from them.
- Parallel time: phases are separated by barriers (SIMD); a phase's time is the largest number of
  multiplications (and, separately, additions) any one processor does in it; the total parallel time is
  the sum over phases.  A recurrence solver step is one phase.
- Dataflow critical path (``path_mults``, ``path_adds``): the longest chain of dependent counted
  operations from the inputs to a torque — the time with unlimited processors and free communication,
  a lower bound for any schedule of this code.
"""

from dataclasses import dataclass, field
import math

import numpy as np

from robocordic.sim.golden import vec3
from robocordic.sim.golden.dynamics import ne_base_scalars, RECURRENCES
from robocordic.sim.golden.recurrence import pfp_paper_time, pfp_trace
from robocordic.sim.golden.rne_link import rne_link_scalars

__all__ = ["Sym", "Counter", "OpCount", "count_ne_base", "count_rne_link", "paper_figures", "summary"]


class Sym:
    """A counting scalar: value (float) and whether it is a structural constant."""

    __slots__ = ("value", "const", "depth")

    def __init__(self, value, const=False, depth=(0, 0)):
        self.value = float(value)
        self.const = const
        self.depth = depth      # (mults, adds) on the longest dependence chain that produced this value

    def __repr__(self):
        return f"Sym({self.value!r}{', const' if self.const else ''})"

    @staticmethod
    def lift(x):
        return x if isinstance(x, Sym) else Sym(x, True)

    def __neg__(self):
        return Sym(-self.value, self.const, self.depth)

    def __pos__(self):
        return self

    def __mul__(self, other):
        a, b = self, Sym.lift(other)
        if a.const and b.const:
            return Sym(a.value * b.value, True)
        for c, x in ((a, b), (b, a)):
            if c.const:
                if c.value == 0.0:
                    return Sym(0.0, True)
                if c.value == 1.0:
                    return x
                if c.value == -1.0:
                    return -x
        d = _longer(a.depth, b.depth)
        return Sym(a.value * b.value, False, (d[0] + 1, d[1]) if _record(0) else d)

    __rmul__ = __mul__

    def _sum(self, other, sign):
        a, b = self, Sym.lift(other)
        if sign < 0:
            b = -b
        if a.const and b.const:
            return Sym(a.value + b.value, True)
        if a.const and a.value == 0.0:
            return b
        if b.const and b.value == 0.0:
            return a
        d = _longer(a.depth, b.depth)
        return Sym(a.value + b.value, False, (d[0], d[1] + 1) if _record(1) else d)

    def __add__(self, other):
        return self._sum(other, 1)

    __radd__ = __add__

    def __sub__(self, other):
        return self._sum(other, -1)

    def __rsub__(self, other):
        return Sym.lift(other)._sum(self, -1)

    def cos_sin(self):
        if self.const:
            c, s = vec3.exact_cos_sin(self.value)
            return Sym(c, True), Sym(s, True)
        return Sym(math.cos(self.value)), Sym(math.sin(self.value))


def _longer(d1, d2):
    """The longer of two dependence chains (by operation count, then by multiplications)."""
    return d1 if (d1[0] + d1[1], d1[0]) >= (d2[0] + d2[1], d2[0]) else d2


def _record(kind):
    """Count one operation; True when it counts (not inside ``setup``)."""
    counter = vec3.ACTIVE[0]
    if counter is not None:
        return counter.record(kind)
    return True


class Counter:
    """Context manager collecting ``(phase, pe) -> [mults, adds]`` while active."""

    def __init__(self, generic=False):
        self.counts = {}
        self.location = ("unassigned", 0)
        self.generic = generic
        self._saved = None

    @staticmethod
    def variable(x):
        """Robot data as a run-time variable (generic counting, see :func:`robocordic.sim.golden.vec3.data`)."""
        return Sym(x.value if isinstance(x, Sym) else x)

    def __enter__(self):
        self._saved = vec3.ACTIVE[0]
        vec3.ACTIVE[0] = self
        return self

    def __exit__(self, *exc):
        vec3.ACTIVE[0] = self._saved

    def record(self, kind):
        if self.location[0] == "setup":
            return False
        self.counts.setdefault(self.location, [0, 0])[kind] += 1
        return True

    def phases(self):
        """``{phase: {"mults", "adds", "time_mults", "time_adds", "pes"}}`` in execution order."""
        out = {}
        for (phase, pe), (m, a) in self.counts.items():
            d = out.setdefault(phase, {"mults": 0, "adds": 0, "time_mults": 0, "time_adds": 0, "pes": 0})
            d["mults"] += m
            d["adds"] += a
            d["time_mults"] = max(d["time_mults"], m)
            d["time_adds"] = max(d["time_adds"], a)
            d["pes"] += 1
        return out


@dataclass
class OpCount:
    """Counts of one algorithm on one robot.

    ``mults``/``adds`` are totals over all processors; ``time_mults``/``time_adds`` the parallel time in
    multiplication / addition steps (sum over phases of the busiest processor).  ``groups`` splits the
    time into the paper's items: (a) the rotation recurrence, (b) the vector-sum recurrences, (c) the
    per-joint work.
    """
    algorithm: str
    robot: str
    n: int
    processors: int
    mults: int
    adds: int
    time_mults: int
    time_adds: int
    path_mults: int = 0
    path_adds: int = 0
    groups: dict = field(default_factory=dict)
    phases: dict = field(default_factory=dict)
    tau: list = field(default_factory=list)

    def to_dict(self, phases=False):
        d = {"algorithm": self.algorithm, "robot": self.robot, "n": self.n, "processors": self.processors,
             "mults": self.mults, "adds": self.adds, "time_mults": self.time_mults,
             "time_adds": self.time_adds, "path_mults": self.path_mults, "path_adds": self.path_adds,
             "groups": self.groups}
        if phases:
            d["phases"] = self.phases
        return d


def _inputs(robot, seed, external):
    rng = np.random.default_rng(seed)
    n = robot.n
    q, qd, qdd = ([Sym(x) for x in rng.uniform(-1.5, 1.5, n)] for _ in range(3))
    fe = ne = None
    if external:
        fe = tuple(Sym(x) for x in rng.normal(size=3))
        ne = tuple(Sym(x) for x in rng.normal(size=3))
    return q, qd, qdd, fe, ne


def _group(phase):
    head = phase.split("/")[0]
    if head == "rotation":
        return "a_rotation"
    if head in {s.name for s in RECURRENCES}:
        return "b_vector_sums"
    return "c_per_joint"


def _summarise(counter, algorithm, robot, processors, tau):
    phases = counter.phases()
    if "unassigned" in phases:
        raise RuntimeError("operations outside any declared phase: the model forgot a vec3.at(...)")
    groups = {}
    for name, d in phases.items():
        g = groups.setdefault(_group(name), {"mults": 0, "adds": 0, "time_mults": 0, "time_adds": 0})
        for k in g:
            g[k] += d[k]
    tot = lambda k: sum(d[k] for d in phases.values())
    path = (0, 0)
    for t in tau:
        if isinstance(t, Sym):
            path = _longer(path, t.depth)
    return OpCount(path_mults=path[0], path_adds=path[1], algorithm=algorithm, robot=robot.name, n=robot.n, processors=processors,
                   mults=tot("mults"), adds=tot("adds"), time_mults=tot("time_mults"),
                   time_adds=tot("time_adds"), groups=groups, phases=phases,
                   tau=[t.value if isinstance(t, Sym) else float(t) for t in tau])


def count_ne_base(robot, algorithm="serial", processors=None, external=True, seed=0, generic=False):
    """Instrumented NE in base coordinates (Steps 1-11) with the given recurrence solver.

    ``external``: count ``f_{n+1}, n_{n+1}`` as run-time inputs (the paper's recurrences of size n + 1);
    False treats them as structural zeros.  ``generic``: robot data (DH values, rotation entries,
    masses, COMs, inertias, gravity) are run-time variables too — a program that reads any robot from a
    table, exploiting only the algorithm's own zeros (``z_0 = (0, 0, 1)``, ``omega_0 = 0``).
    """
    n = robot.n
    p = 1 if algorithm == "serial" else (n if processors is None else processors)
    q, qd, qdd, fe, ne = _inputs(robot, seed, external)
    with Counter(generic) as c:
        tau, _ = ne_base_scalars(robot, q, qd, qdd, fe, ne, algorithm, p if algorithm != "serial" else None)
    return _summarise(c, algorithm, robot, p, tau)


def count_rne_link(robot, external=True, seed=0, generic=False, moment_form="reuse"):
    """Instrumented Luh-Walker-Paul NE in link coordinates on one processor (external force in frame n);
    ``generic`` as in :func:`count_ne_base`."""
    q, qd, qdd, fe, ne = _inputs(robot, seed, external)
    with Counter(generic) as c:
        tau = rne_link_scalars(robot, q, qd, qdd, fe, ne, moment_form)
    return _summarise(c, "link-serial", robot, 1, tau)


def _clog2(x):
    return math.ceil(math.log2(x)) if x > 1 else 0


def paper_figures(n, p=None):
    """The published figures for an n-link arm (for comparison only).

    ``serial``: Luh-Walker-Paul (150n - 48) mults, (131n - 48) adds.  ``parallel``: Lee & Chang with
    p = n, (27 ceil(log2 n) + 116) mults, (24 ceil(log2 n) + 9 ceil(log2(n+1)) + 84) adds, and their
    items (a) (27 ceil(log2 n) - 19, 18 ceil(log2 n) - 14), (b) (0, 6 ceil(log2 n) + 9 ceil(log2(n+1))),
    (c) (135, 98).  The sign of the constants in (a) is lost in the text; minus is the only reading that
    adds up to the stated totals.
    """
    L, L1 = _clog2(n), _clog2(n + 1)
    return {
        "serial": {"mults": 150 * n - 48, "adds": 131 * n - 48},
        "parallel": {"mults": 27 * L + 116, "adds": 24 * L + 9 * L1 + 84,
                     "a_rotation": {"mults": 27 * L - 19, "adds": 18 * L - 14},
                     "b_vector_sums": {"mults": 0, "adds": 6 * L + 9 * L1},
                     "c_per_joint": {"mults": 135, "adds": 98}},
    }


def summary(robot, external=True, pfp_processors=None, generic=False, moment_form="reuse"):
    """All algorithms on one robot: the dict the ``opcount`` command prints and writes as JSON."""
    n = robot.n
    link = count_rne_link(robot, external, generic=generic, moment_form=moment_form)
    base = count_ne_base(robot, "serial", external=external, generic=generic)
    dbl = count_ne_base(robot, "doubling", n, external=external, generic=generic)
    pfps = []
    for p in (pfp_processors or range(1, n + 1)):
        c = count_ne_base(robot, "pfp", p, external=external, generic=generic)
        d = c.to_dict()
        d["recurrence_steps"] = pfp_trace(n + 1, p).n_steps
        d["paper_T_p"] = pfp_paper_time(n, p)
        pfps.append(d)
    return {
        "robot": robot.name, "n": n, "external_force_counted": external, "generic": generic,
        "moment_form": moment_form,
        "serial": {"algorithm": "link-coordinate NE (Luh-Walker-Paul), 1 processor",
                   "mults": link.mults, "adds": link.adds,
                   "path_mults": link.path_mults, "path_adds": link.path_adds},
        "serial_base": {"algorithm": "base-coordinate NE, serial recurrences, 1 processor",
                        "mults": base.mults, "adds": base.adds,
                        "path_mults": base.path_mults, "path_adds": base.path_adds},
        "parallel": {"algorithm": "base-coordinate NE, recursive doubling", "processors": n,
                     "mults": dbl.time_mults, "adds": dbl.time_adds,
                     "total_mults": dbl.mults, "total_adds": dbl.adds,
                     "path_mults": dbl.path_mults, "path_adds": dbl.path_adds, "groups": dbl.groups},
        "pfp": pfps,
        "paper": paper_figures(n),
    }
