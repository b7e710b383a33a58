"""3-vector and 3 x 3 matrix primitives written as scalar arithmetic, shared by the dynamics models.

A *vector* is a tuple of three scalars and a *matrix* a tuple of three row tuples.  A *scalar* is anything
with ``+ - *``: a Python float, a numpy array of shape ``(N,)`` (so every primitive is vectorised over N
states at once) or a :class:`robocordic.sim.opcount.Sym` counting scalar.  Because the models call only these
primitives, the very same code computes torques for N states with numpy and, run on ``Sym`` scalars,
counts the multiplications and additions it performs (see :mod:`robocordic.sim.opcount`).  Nothing here knows about
counting except :func:`at`, which tells an active counter which phase and processor the following
operations belong to.

Every primitive performs exactly the operations a textbook scalar implementation does (a dot product is
three multiplications and two additions); zeros and ones in the operands are *not* special-cased here —
a ``Sym`` counter skips the operations whose operand is a structural constant 0 or +-1 by itself.
"""

from contextlib import contextmanager
import math

import numpy as np

__all__ = ["add", "sub", "neg", "scale", "dot", "cross", "matvec", "matTvec", "matmul", "transpose",
           "identity", "zeros", "from_array", "to_array", "mat_from_array", "mat_to_array", "at",
           "cos_sin", "exact_cos_sin", "data", "ACTIVE"]

#: The active :class:`robocordic.sim.opcount.Counter` (or None); set by ``Counter.__enter__``.
ACTIVE = [None]


@contextmanager
def at(phase, pe=0):
    """Attribute the operations done inside the block to ``phase`` on processor ``pe`` (if counting)."""
    counter = ACTIVE[0]
    if counter is None:
        yield
        return
    saved = counter.location
    counter.location = (phase, pe)
    try:
        yield
    finally:
        counter.location = saved


def data(x):
    """Mark ``x`` (a scalar, or a tuple / nested tuple of scalars) as *robot data*: DH values, rotation
    entries, masses, centres of mass, inertias, gravity.  Normally returns ``x`` unchanged; under a
    *generic* operation counter (a program that reads the robot from a table, so that no robot value is a
    compile-time 0 or 1) every entry becomes a run-time variable."""
    counter = ACTIVE[0]
    if counter is None or not getattr(counter, "generic", False):
        return x
    if isinstance(x, tuple):
        return tuple(data(e) for e in x)
    return counter.variable(x)


def add(u, v):
    return (u[0] + v[0], u[1] + v[1], u[2] + v[2])


def sub(u, v):
    return (u[0] - v[0], u[1] - v[1], u[2] - v[2])


def neg(u):
    return (-u[0], -u[1], -u[2])


def scale(s, v):
    """``s * v`` for a scalar ``s``."""
    return (s * v[0], s * v[1], s * v[2])


def dot(u, v):
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def cross(u, v):
    return (u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0])


def matvec(m, v):
    """``M v``."""
    return (dot(m[0], v), dot(m[1], v), dot(m[2], v))


def matTvec(m, v):
    """``M^T v``."""
    return tuple(m[0][j] * v[0] + m[1][j] * v[1] + m[2][j] * v[2] for j in range(3))


def matmul(a, b):
    """``A B``."""
    return tuple(tuple(a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j] for j in range(3))
                 for i in range(3))


def transpose(m):
    return tuple(tuple(m[i][j] for i in range(3)) for j in range(3))


def identity():
    return ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


def zeros():
    return (0.0, 0.0, 0.0)


def from_array(a):
    """numpy ``(..., 3)`` -> vector of ``(...)`` arrays (a ``(3,)`` array gives floats)."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 1:
        return tuple(float(x) for x in a)
    return (a[..., 0], a[..., 1], a[..., 2])


def to_array(v, shape=()):
    """Vector -> numpy ``shape + (3,)`` (scalar components are broadcast to ``shape``)."""
    return np.stack([np.broadcast_to(np.asarray(c, dtype=np.float64), shape) for c in v], axis=-1)


def mat_from_array(a):
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 2:
        return tuple(tuple(float(x) for x in row) for row in a)
    return tuple(tuple(a[..., i, j] for j in range(3)) for i in range(3))


def mat_to_array(m, shape=()):
    return np.stack([to_array(row, shape) for row in m], axis=-2)


def exact_cos_sin(angle):
    """``(cos, sin)`` of a constant angle, exact (0, +-1) at multiples of pi/2.

    ``math.cos(pi/2)`` is 6.1e-17, not 0; snapping keeps the structural zeros of a DH rotation matrix
    (what an operation count exploits and what the hardware constants are) and changes results by
    < 1e-16.
    """
    k = angle / (math.pi / 2)
    r = round(k)
    if abs(k - r) < 1e-12:
        return ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))[r % 4]
    return math.cos(angle), math.sin(angle)


def cos_sin(x):
    """``(cos x, sin x)`` for a joint-angle scalar (float, ndarray or ``Sym``)."""
    if isinstance(x, (int, float)):
        return exact_cos_sin(float(x))
    if isinstance(x, np.ndarray):
        return np.cos(x), np.sin(x)
    return x.cos_sin()
