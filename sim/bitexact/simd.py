"""Bit-exact numpy model of the SIMD array (:mod:`hdl.simd`), vectorised over many samples.

It executes a :class:`hdl.simd_isa.SimdProgram` with exactly the integer semantics of the RTL (see
the instruction description in :mod:`hdl.simd_isa`): products of ``W``-bit codes, a ``2W + 4``-bit
accumulator, round-half-up write-back, the exact ``W``-bit additions of the ADD slot, merge of operand
``c`` / ``add_y`` in disabled lanes, overflow of enabled lanes only, and the write timing of both slots.  :func:`run_float` executes the same program in float64 (no rounding, no wrap) to measure
the value range of every register, which is how :mod:`gen.program` chooses formats.
"""

import numpy as np

from hdl.fixed import wrap
from hdl.simd_isa import ACC_ACC, ACC_C, ACC_ZERO

__all__ = ["run", "run_float", "int_dtype"]


def int_dtype(program):
    """numpy dtype holding the accumulator: int64 when ``2W + 4 <= 63`` bits, else Python ints."""
    return np.int64 if program.acc_width <= 63 else object


def _sources(program):
    return [np.asarray(program.route_sources(r), dtype=np.int64) for r in range(len(program.routes))]


def _enabled(mask, lanes):
    return np.array([(mask >> j) & 1 for j in range(lanes)], dtype=bool)[None, :]


def run(program, inputs):
    """Execute ``program`` on integer inputs, cycle by cycle as the RTL does.

    Both slots of an instruction read the register file as it is at the start of the cycle; the
    ADD slot's result is written at the end of the cycle, the MAC slot's ``stages - 1`` cycles later.

    Parameters
    ----------
    program : SimdProgram
    inputs : array_like of int, shape (N, lanes, n_inputs)
        Input register codes (must fit the format).

    Returns
    -------
    outputs : numpy.ndarray, shape (N, lanes, len(program.outputs))
        Output register codes.
    overflow : numpy.ndarray of bool, shape (N,)
        Some enabled lane of some write-back overflowed while processing that sample.
    """
    dtype = int_dtype(program)
    fmt = program.fmt
    inputs = np.asarray(inputs)
    n, lanes = inputs.shape[0], program.lanes
    if inputs.shape[1:] != (lanes, program.n_inputs):
        raise ValueError(f"inputs must have shape (N, {lanes}, {program.n_inputs}), not {inputs.shape}")
    if ((inputs < fmt.min_int) | (inputs > fmt.max_int)).any():
        raise ValueError(f"input codes do not fit {fmt}")
    regs = np.zeros((n, lanes, program.n_regs), dtype=dtype)
    regs[:, :, :program.n_const] = np.asarray(program.constants, dtype=np.int64).astype(dtype)[None]
    base = program.input_base
    regs[:, :, base:base + program.n_inputs] = inputs.astype(np.int64).astype(dtype)
    acc = np.zeros((n, lanes), dtype=dtype)
    overflow = np.zeros(n, dtype=bool)
    sources = _sources(program)
    F = fmt.frac
    half = 1 << (F - 1)
    pending = None            # stages=2: the MAC write of the previous instruction
    for ins in program.code:
        # reads (start of the cycle)
        a = regs[:, sources[ins.route], ins.a]
        b = regs[:, :, ins.b]
        c = regs[:, :, ins.c]
        x = regs[:, sources[ins.add_route], ins.add_x]
        y = regs[:, :, ins.add_y]
        # MAC slot
        prod = a * b
        if ins.acc_src == ACC_ZERO:
            base_v = np.zeros_like(acc)
        elif ins.acc_src == ACC_ACC:
            base_v = acc
        else:
            base_v = -(c * (1 << F)) if ins.cneg else c * (1 << F)
        acc = wrap(base_v - prod if ins.neg else base_v + prod, program.acc_width)
        writes = []
        mac_write = None
        if ins.wb:
            enabled = _enabled(ins.mask, lanes)
            rounded = (acc + half) >> F
            overflow |= (((rounded < fmt.min_int) | (rounded > fmt.max_int)) & enabled).any(axis=1)
            mac_write = (ins.rd, np.where(enabled, wrap(rounded, fmt.width), c))
        # ADD slot
        if ins.add_wb:
            enabled = _enabled(ins.add_mask, lanes)
            total = x + y if ins.add_y_en else x
            overflow |= (((total < fmt.min_int) | (total > fmt.max_int)) & enabled).any(axis=1)
            writes.append((ins.add_rd, np.where(enabled, wrap(total, fmt.width), y)))
        # writes (end of the cycle)
        if program.stages == 2:
            pending, mac_write = mac_write, pending
        if mac_write is not None:
            writes.append(mac_write)
        for rd, value in writes:
            regs[:, :, rd] = value
    if pending is not None:
        regs[:, :, pending[0]] = pending[1]
    outs = regs[:, :, list(program.outputs)]
    return outs.astype(np.int64) if dtype is np.int64 else outs, overflow


def run_float(program, inputs, constants=None):
    """Execute ``program`` in float64 on real-valued ``inputs`` (N, lanes, n_inputs).

    ``constants`` (lanes, n_const) real values default to the program's codes times one LSB.
    Returns ``(outputs, peak)`` where ``peak[r]`` is the largest magnitude register ``r`` held in an
    enabled lane (inputs and constants included).
    """
    fmt = program.fmt
    inputs = np.asarray(inputs, dtype=np.float64)
    n, lanes = inputs.shape[0], program.lanes
    regs = np.zeros((n, lanes, program.n_regs))
    consts = (np.asarray(program.constants, dtype=np.float64) * fmt.lsb if constants is None
              else np.asarray(constants, dtype=np.float64))
    regs[:, :, :program.n_const] = consts[None]
    base = program.input_base
    regs[:, :, base:base + program.n_inputs] = inputs
    peak = np.zeros(program.n_regs)
    peak[:base + program.n_inputs] = np.abs(regs[:, :, :base + program.n_inputs]).max(axis=(0, 1))
    acc = np.zeros((n, lanes))
    acc_peak = 0.0
    sources = _sources(program)
    pending = None
    for ins in program.code:
        a = regs[:, sources[ins.route], ins.a]
        prod = a * regs[:, :, ins.b]
        c = regs[:, :, ins.c]
        x = regs[:, sources[ins.add_route], ins.add_x]
        y = regs[:, :, ins.add_y]
        base_v = (0.0 if ins.acc_src == ACC_ZERO else acc if ins.acc_src == ACC_ACC
                  else (-c if ins.cneg else c))
        acc = base_v - prod if ins.neg else base_v + prod
        writes, mac_write = [], None
        for wb, rd, mask, value, other in ((ins.wb, ins.rd, ins.mask, acc, c),
                                           (ins.add_wb, ins.add_rd, ins.add_mask, x + y if ins.add_y_en else x, y)):
            if not wb:
                continue
            enabled = _enabled(mask, lanes)[0]
            if enabled.any():
                peak[rd] = max(peak[rd], float(np.abs(value[:, enabled]).max()))
            result = (rd, np.where(enabled[None, :], value, other))
            if value is acc:
                mac_write = result
            else:
                writes.append(result)
        if program.stages == 2:
            pending, mac_write = mac_write, pending
        if mac_write is not None:
            writes.append(mac_write)
        for rd, value in writes:
            regs[:, :, rd] = value
    if pending is not None:
        regs[:, :, pending[0]] = pending[1]
    return regs[:, :, list(program.outputs)], peak
