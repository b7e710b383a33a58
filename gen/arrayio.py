"""Reading and writing sample arrays for the ``eval`` commands: ``.npy`` and ``.csv``.

One sample per row.  A sample can itself be an array (a 4 x 4 pose, a 3 x n state): its *trailing shape*
``shape_tail`` is fixed by the command, and in CSV each row holds the sample flattened in C order
(row-major: a 4 x 4 pose is 16 columns ``T[0,0], T[0,1], ..., T[3,3]``).  In ``.npy`` the array has shape
``(N, *shape_tail)``.  CSV lines that start with ``#`` are comments (:func:`save_array` writes the column
names there); blank lines are ignored.

Every error is an :class:`ArrayFileError` (a ``ValueError``, so the command line prints it and exits
with status 2) that names the file, and the row and column where that makes sense.  Values are never
silently dropped, clipped or wrapped.
"""

import math
from pathlib import Path

import numpy as np

from robocordic.hdl.errors import RobocordicError

__all__ = ["ArrayFileError", "SUFFIXES", "load_array", "save_array", "check_representable",
           "representable_rows", "first_unrepresentable",
           "flat_columns"]

SUFFIXES = (".npy", ".csv")


class ArrayFileError(RobocordicError):
    """A sample file that cannot be used: missing, wrong type, wrong shape, bad values."""


def _suffix(path, what):
    suffix = Path(path).suffix.lower()
    if suffix not in SUFFIXES:
        raise ArrayFileError(f"{what} file {path}: unsupported extension {Path(path).suffix!r}; "
                             f"use one of {', '.join(SUFFIXES)}")
    return suffix


def _shape_text(shape, samples=True):
    """``(N, n, 3, 3)``: N the samples (rows, the first axis when ``samples``), n a free inner axis
    (e.g. the elements of a recurrence)."""
    names = ["N" if k == 0 and samples else "n" for k in range(len(shape))]
    return "(" + ", ".join(names[k] if s is None else str(s) for k, s in enumerate(shape)) + ")"


def _normalise_tail(shape_tail):
    if shape_tail is None:
        return None
    if isinstance(shape_tail, int):
        shape_tail = (shape_tail,)
    tail = tuple(shape_tail)
    for s in tail:
        if s is not None and (not isinstance(s, (int, np.integer)) or s < 1):
            raise ValueError(f"shape_tail entries must be positive ints or None, not {shape_tail!r}")
    return tail


def flat_columns(columns, shape_tail):
    """CSV column names for a sample of ``shape_tail``: ``columns`` if given, else ``c[i,j]`` names."""
    if columns is not None:
        return list(columns)
    tail = tuple(shape_tail)
    if len(tail) == 1:
        return [f"c{i}" for i in range(tail[0])]
    return ["c[" + ",".join(map(str, idx)) + "]" for idx in np.ndindex(*tail)]


def _read_csv(path, name):
    rows = []
    lines = []
    with open(path, newline="") as f:
        for line_no, line in enumerate(f, start=1):
            text = line.strip()
            if not text or text.startswith("#"):
                continue
            cells = [c.strip() for c in text.split(",")]
            values = []
            for col, cell in enumerate(cells):
                try:
                    if "_" in cell:             # float() reads '1_0' as 10, a typing error as data
                        raise ValueError(cell)
                    values.append(float(cell))
                except ValueError:
                    hint = " (a header line must start with '#')" if not rows else ""
                    raise ArrayFileError(
                        f"{name} file {path}: line {line_no}, column {col}: {cell!r} is not a "
                        f"number{hint}") from None
            if rows and len(values) != len(rows[0]):
                raise ArrayFileError(
                    f"{name} file {path}: line {line_no} has {len(values)} columns, the first data "
                    f"line (line {lines[0]}) has {len(rows[0])}")
            rows.append(values)
            lines.append(line_no)
    if not rows:
        raise ArrayFileError(f"{name} file {path} holds no data rows")
    return np.asarray(rows, dtype=np.float64), lines


def _resolve_csv_tail(tail, n_cols, name, path):
    """Fit ``n_cols`` flat columns to ``tail`` (at most one ``None`` entry, inferred)."""
    known = math.prod(s for s in tail if s is not None)
    wild = [k for k, s in enumerate(tail) if s is None]
    if not wild:
        if n_cols != known:
            raise ArrayFileError(
                f"{name} file {path}: expected {known} columns per row (one sample of shape "
                f"{_shape_text(tail, samples=False)} flattened), got {n_cols}")
        return tail
    if len(wild) > 1 or n_cols % known:
        raise ArrayFileError(
            f"{name} file {path}: {n_cols} columns per row do not fit samples of shape "
            f"{_shape_text(tail, samples=False)}")
    resolved = list(tail)
    resolved[wild[0]] = n_cols // known
    return tuple(resolved)


def load_array(path, *, name="input", shape_tail=None, allow_nonfinite=False):
    """Load samples from a ``.npy`` or ``.csv`` file as float64.

    Parameters
    ----------
    path : str or pathlib.Path
        The file; its extension (``.npy``/``.csv``, any case) selects the format.
    name : str
        What the file is, for error messages (``"input"``, ``"poses"``).
    shape_tail : tuple of int or None, optional
        Shape of one sample, e.g. ``(3,)`` for (x, y, z) rows, ``(4, 4)`` for poses, ``(3, None)`` for a
        3 x n state with n free (at most one ``None`` for CSV, inferred from the column count).  ``None``:
        any 2-D CSV / any ``.npy`` with at least one axis.
    allow_nonfinite : bool
        Accept NaN and +-inf (default: reject, naming the row and column).

    Returns
    -------
    numpy.ndarray
        float64, shape ``(N, *shape_tail)``; ``N >= 1``.

    Raises
    ------
    ArrayFileError
        Missing file, wrong extension, unreadable or non-numeric content, wrong shape (expected vs got),
        non-finite values.
    """
    path = Path(path)
    suffix = _suffix(path, name)
    tail = _normalise_tail(shape_tail)
    if not path.exists():
        raise ArrayFileError(f"{name} file {path} does not exist")
    if path.is_dir():
        raise ArrayFileError(f"{name} file {path} is a directory")
    lines = None
    if suffix == ".npy":
        arr = _load_npy(path, name, tail)
    else:
        arr, lines = _load_csv(path, name, tail)
    if not allow_nonfinite:
        _check_finite(arr, path, name, lines)
    return arr


def _load_npy(path, name, tail):
    """A ``.npy`` file as float64 samples of shape ``(N, *tail)`` (any shape with ``tail`` None)."""
    try:
        arr = np.load(path, allow_pickle=False)
    except Exception as exc:  # numpy raises ValueError/OSError/EOFError... for corrupt files
        raise ArrayFileError(f"{name} file {path} is not a readable .npy array: {exc}") from None
    if not isinstance(arr, np.ndarray):
        raise ArrayFileError(f"{name} file {path} does not hold a single array")
    if arr.dtype.kind == "b":
        raise ArrayFileError(f"{name} file {path}: array of dtype bool holds flags, not real numbers "
                             f"(convert it to float explicitly if 0/1 is meant)")
    if arr.dtype.kind not in "iuf":
        raise ArrayFileError(f"{name} file {path}: array of dtype {arr.dtype} is not real numbers")
    arr = arr.astype(np.float64)
    if tail is not None:
        ok = arr.ndim == len(tail) + 1 and all(
            s is None or s == g for s, g in zip(tail, arr.shape[1:]))
        if not ok:
            hint = ""
            if arr.shape == tuple(tail):
                hint = " (a single sample needs a leading axis: shape (1, ...))"
            raise ArrayFileError(f"{name} file {path}: expected shape {_shape_text((None, *tail))}, "
                                 f"got {arr.shape}{hint}")
    elif arr.ndim < 1:
        raise ArrayFileError(f"{name} file {path}: expected an array of samples, got a scalar")
    if arr.shape[0] == 0:
        raise ArrayFileError(f"{name} file {path} holds no samples (shape {arr.shape})")
    return arr


def _load_csv(path, name, tail):
    """A CSV file as float64 samples (rows reshaped to ``tail``) and the file line of each row."""
    try:
        flat, lines = _read_csv(path, name)
    except UnicodeDecodeError:
        raise ArrayFileError(f"{name} file {path} is not a text CSV file") from None
    if tail is None:
        return flat, lines
    resolved = _resolve_csv_tail(tail, flat.shape[1], name, path)
    return flat.reshape((flat.shape[0], *resolved)), lines


def _check_finite(arr, path, name, lines):
    """``ArrayFileError`` naming the first NaN or infinity (row, CSV line, column, element)."""
    bad = ~np.isfinite(arr)
    if not bad.any():
        return
    index = tuple(int(i) for i in np.argwhere(bad)[0])
    row, rest = index[0], index[1:]
    where = f"row {row}"
    if lines is not None:
        where += f" (line {lines[row]})"
    if rest:
        col = int(np.ravel_multi_index(rest, arr.shape[1:]))
        where += f", column {col}"
        if len(rest) > 1:
            where += f" (element {list(rest)})"
    raise ArrayFileError(f"{name} file {path}: {where} is {float(arr[index])!r}; "
                         f"values must be finite numbers")


def save_array(path, arr, *, name="output", columns=None, fmt="%.17g"):
    """Save samples to ``.npy`` or ``.csv`` (chosen by extension); creates parent directories.

    Parameters
    ----------
    path : str or pathlib.Path
    arr : array_like
        Shape ``(N, ...)``; CSV rows hold each sample flattened in C order.
    name : str
        For error messages.
    columns : list of str, optional
        CSV column names, written as a ``# a,b,c`` comment line (read back as a comment).
    fmt : str
        CSV number format; the default round-trips float64 exactly.

    Returns
    -------
    pathlib.Path
    """
    path = Path(path)
    suffix = _suffix(path, name)
    arr = np.asarray(arr)
    if arr.ndim < 1:
        raise ArrayFileError(f"{name}: expected an array of samples, got a scalar")
    if path.is_dir():
        raise ArrayFileError(f"{name} file {path} is a directory")
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".npy":
        np.save(path, arr)
        return path
    flat = arr.reshape((arr.shape[0], -1)) if arr.ndim > 1 else arr.reshape((-1, 1))
    if columns is not None and len(columns) != flat.shape[1]:
        raise ValueError(f"{name}: {len(columns)} column names for {flat.shape[1]} columns")
    header = ",".join(columns) if columns is not None else ""
    np.savetxt(path, flat.astype(np.float64), delimiter=",", fmt=fmt, header=header, comments="# ")
    return path


def representable_rows(arr, fmt):
    """Boolean ``(N,)``: the samples (rows) of ``arr`` whose every value ``fmt`` holds after rounding
    to nearest (finite, inside ``[fmt.min_value, fmt.max_value]`` once rounded)."""
    arr = np.asarray(arr, dtype=np.float64)
    bad = ~fmt.holds(arr)
    return ~bad.reshape((arr.shape[0], -1)).any(axis=1)


def first_unrepresentable(arr, fmt, *, columns=None):
    """``"row R, column C (z) = 12.5"``: the first value of ``arr`` that ``fmt`` cannot hold, or None."""
    arr = np.asarray(arr, dtype=np.float64)
    flat = arr.reshape((arr.shape[0], -1))
    bad = ~fmt.holds(flat)
    if not bad.any():
        return None
    row, col = (int(i) for i in np.argwhere(bad)[0])
    label = f" ({columns[col]})" if columns is not None and col < len(columns) else ""
    return f"row {row}, column {col}{label} = {float(flat[row, col])!r}"


def check_representable(arr, fmt, *, name="input", columns=None, path=None):
    """Reject values a fixed-point format cannot hold, naming the first offending row and column.

    Parameters
    ----------
    arr : numpy.ndarray
        Real values, shape ``(N, ...)``.
    fmt : hdl.fixed.FixedFormat
        The format values will be converted to (after rounding to nearest).
    columns : list of str, optional
        Names of the flattened columns (e.g. ``["x", "y", "z"]``) for the message.
    path : optional
        The file the values came from, for the message.

    Raises
    ------
    ArrayFileError
        ``"<name> row R, column C (z) = 9.5 is outside the range of Q4.20 [-8.0, 7.99999904]"``.
    """
    arr = np.asarray(arr, dtype=np.float64)
    bad = ~fmt.holds(arr)
    if not bad.any():
        return
    index = tuple(int(i) for i in np.argwhere(bad)[0])
    flat = arr.reshape((arr.shape[0], -1)) if arr.ndim > 1 else arr.reshape((-1, 1))
    col = int(np.ravel_multi_index(index[1:], arr.shape[1:])) if arr.ndim > 1 else 0
    label = f" ({columns[col]})" if columns is not None and col < len(columns) else ""
    source = f" file {path}" if path is not None else ""
    count = int(bad.reshape(flat.shape).any(axis=1).sum())
    raise ArrayFileError(
        f"{name}{source}: row {index[0]}, column {col}{label} = {float(flat[index[0], col])!r} is outside "
        f"the range of {fmt} [{fmt.min_value!r}, {fmt.max_value!r}] ({count} row(s) out of range)")
