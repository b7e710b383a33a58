"""Bit-exact numpy model of the SIMD array (:mod:`robocordic.hdl.simd`), vectorised over many samples.

It executes a :class:`robocordic.hdl.simd_isa.SimdProgram` with exactly the integer semantics of the RTL (see
the instruction description in :mod:`robocordic.hdl.simd_isa`): products of ``W``-bit codes, a ``2W + 4``-bit
accumulator (with the alignment shifts of per-quantity formats), round-half-up write-back, the
exact ``W``-bit additions of the ADD slot, merge of operand ``c`` / ``add_y`` in disabled lanes,
overflow of enabled lanes only, and the write timing of both slots.  :func:`run_float` executes the
same program in float64 (no rounding, no wrap) to measure the value range of every register, which
is how :mod:`robocordic.gen.program` chooses formats.
"""

import numpy as np

from robocordic.hdl.fixed import wrap
from robocordic.hdl.simd_isa import ACC_ACC, ACC_ZERO

__all__ = ["run", "run_float", "int_dtype"]


def _write_back(regs, pending, cycle):
    """End of ``cycle``: apply the pending writes ``(lands, rd, value)`` that land in it (the ADD
    slot's ``add_stages - 1`` and the MAC slot's ``stages - 1`` cycles after their instruction);
    returns the writes still pending."""
    later = []
    for lands, rd, value in sorted(pending, key=lambda w: w[0]):
        if lands <= cycle:
            regs[:, :, rd] = value
        else:
            later.append((lands, rd, value))
    return later


def int_dtype(program):
    """numpy dtype for the accumulator arithmetic: int64 when every intermediate (aligned product,
    shifted ``c``, their sum) fits 63 bits, else Python ints."""
    W = program.fmt.width
    widest = max([program.acc_width] + [2 * W + ins.pshl + 1 for ins in program.code]
                 + [W + ins.cshl + 1 for ins in program.code])
    return np.int64 if widest <= 62 else object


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
    AW = program.acc_width
    lo, hi = -(1 << (AW - 1)), (1 << (AW - 1)) - 1
    pending = []              # writes in flight: (landing cycle, rd, value)
    L, La = program.stages, program.add_stages
    for pc, ins in enumerate(program.code):
        # reads (start of the cycle)
        a = regs[:, sources[ins.route], ins.a]
        b = regs[:, :, ins.b]
        c = regs[:, :, ins.c]
        x = regs[:, sources[ins.add_route], ins.add_x]
        y = regs[:, :, ins.add_y]
        # MAC slot
        prod = a * b
        if ins.pshl:
            prod = prod * (1 << ins.pshl)
        if ins.pshr:
            prod = prod >> ins.pshr
        if ins.acc_src == ACC_ZERO:
            base_v = np.zeros_like(acc)
        elif ins.acc_src == ACC_ACC:
            base_v = acc
        else:
            base_v = -(c * (1 << ins.cshl)) if ins.cneg else c * (1 << ins.cshl)
        full = base_v - prod if ins.neg else base_v + prod
        if ins.mask:
            overflow |= (((full < lo) | (full > hi)) & _enabled(ins.mask, lanes)).any(axis=1)
        acc = wrap(full, AW)
        if ins.wb:
            enabled = _enabled(ins.mask, lanes)
            rounded = (acc + ((1 << ins.rsh) >> 1)) >> ins.rsh
            overflow |= (((rounded < fmt.min_int) | (rounded > fmt.max_int)) & enabled).any(axis=1)
            pending.append((pc + L - 1, ins.rd, np.where(enabled, wrap(rounded, fmt.width), c)))
        # ADD slot
        if ins.add_wb:
            enabled = _enabled(ins.add_mask, lanes)
            total = x + y if ins.add_y_en else x
            overflow |= (((total < fmt.min_int) | (total > fmt.max_int)) & enabled).any(axis=1)
            pending.append((pc + La - 1, ins.add_rd, np.where(enabled, wrap(total, fmt.width), y)))
        # writes (end of the cycle)
        pending = _write_back(regs, pending, pc)
    _write_back(regs, pending, len(program.code) + L)
    outs = regs[:, :, list(program.outputs)]
    return outs.astype(np.int64) if dtype is np.int64 else outs, overflow


def run_float(program, inputs, constants=None, by_instruction=False):
    """Execute ``program`` in float64 on real-valued ``inputs`` (N, lanes, n_inputs).

    ``constants`` (lanes, n_const) real values default to the program's codes times their LSB.
    Returns ``(outputs, peak)`` where ``peak[r]`` is the largest magnitude register ``r`` held in an
    enabled lane (inputs and constants included); with ``by_instruction`` also a dict of the largest
    magnitudes per instruction ``pc`` in enabled lanes: ``("mac", pc)`` the MAC result written,
    ``("add", pc)`` the ADD result written, ``("acc", pc)`` the accumulator.
    """
    per_pc = {}
    inputs = np.asarray(inputs, dtype=np.float64)
    n, lanes = inputs.shape[0], program.lanes
    regs = np.zeros((n, lanes, program.n_regs))
    lsbs = np.array([2.0 ** -program.const_frac(k) for k in range(program.n_const)])
    consts = (np.asarray(program.constants, dtype=np.float64) * lsbs[None, :] if constants is None
              else np.asarray(constants, dtype=np.float64))
    regs[:, :, :program.n_const] = consts[None]
    base = program.input_base
    regs[:, :, base:base + program.n_inputs] = inputs
    peak = np.zeros(program.n_regs)
    peak[:base + program.n_inputs] = np.abs(regs[:, :, :base + program.n_inputs]).max(axis=(0, 1))
    acc = np.zeros((n, lanes))
    sources = _sources(program)
    pending = []
    L, La = program.stages, program.add_stages
    for pc, ins in enumerate(program.code):
        a = regs[:, sources[ins.route], ins.a]
        prod = a * regs[:, :, ins.b]
        c = regs[:, :, ins.c]
        x = regs[:, sources[ins.add_route], ins.add_x]
        y = regs[:, :, ins.add_y]
        base_v = (0.0 if ins.acc_src == ACC_ZERO else acc if ins.acc_src == ACC_ACC
                  else (-c if ins.cneg else c))
        acc = base_v - prod if ins.neg else base_v + prod
        mac_en = _enabled(ins.mask, lanes)[0]
        per_pc["acc", pc] = float(np.abs(acc[:, mac_en]).max()) if mac_en.any() else 0.0
        for wb, rd, mask, value, other in ((ins.wb, ins.rd, ins.mask, acc, c),
                                           (ins.add_wb, ins.add_rd, ins.add_mask, x + y if ins.add_y_en else x, y)):
            if not wb:
                continue
            enabled = _enabled(mask, lanes)[0]
            top = float(np.abs(value[:, enabled]).max()) if enabled.any() else 0.0
            peak[rd] = max(peak[rd], top)
            per_pc["mac" if value is acc else "add", pc] = top
            pending.append((pc + (L if value is acc else La) - 1, rd, np.where(enabled[None, :], value, other)))
        pending = _write_back(regs, pending, pc)
    _write_back(regs, pending, len(program.code) + L)
    if by_instruction:
        return regs[:, :, list(program.outputs)], peak, per_pc
    return regs[:, :, list(program.outputs)], peak
