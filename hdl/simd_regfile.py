"""The pipelined SIMD PE's register file as LUT RAM: one bank per writing slot, one copy per read port.

A PE's register file has five read ports (``a``, ``b``, ``c``, ``add_x``, ``add_y``) and two write
ports (the MAC and the ADD slot).  Built from flip-flops it is five 32-bit multiplexers over ~53
registers per PE -- most of the array's LUTs, and wiring that place-and-route cannot untangle in
hours.  An FPGA's distributed RAM (ECP5 ``TRELLIS_DPR16X4``: 16 x 4 bits, one synchronous write port,
one asynchronous read port) replaces it when

- every write port has its own bank (the MAC slot writes the *MAC bank*, the ADD slot the *ADD
  bank*), and
- every read port has its own copy of each bank it reads, holding only the registers that port
  reads from that bank (a copy is written whenever its bank is written at one of its registers).

Which bank holds the value an instruction reads is known at elaboration time: the program is fixed,
its timing inside a sample is fixed (the array stalls only before a sample's last instruction), and
every working register an instruction reads was written earlier by the same sample's program -- so
the *producer* of each read (the write that landed last before it, :mod:`robocordic.hdl.simd_isa` timing) is
either a MAC or an ADD write, the same in every sample.  No live-value table is needed.  A read that
no write of the program precedes gives 0, as in :func:`robocordic.sim.bitexact.simd.run` (which starts every
sample from zeroed working registers).

Constants (a per-PE ROM), input registers (rewritten by the input stream while a program runs: a third
writer) and output registers (read by the output latch: a sixth reader) are not banked: constants are
wires, the other two are flip-flops.  Together they are the *direct* part of the file, indexed by
``direct_index``.

:class:`RegisterBanks` is the analysis: per instruction and read port, where the operand comes from
(:data:`SRC_DIRECT`, :data:`SRC_MAC`, :data:`SRC_ADD` or :data:`SRC_ZERO`) and its address in that
source; per bank copy, the registers it holds.  :class:`robocordic.hdl.simd.SimdArray` builds from it.
"""

from .simd_isa import SimdProgram

__all__ = ["READ_PORTS", "SLOTS", "SRC_DIRECT", "SRC_MAC", "SRC_ADD", "SRC_ZERO", "RegisterBanks"]

#: The read ports, named by the instruction field that addresses them.
READ_PORTS = ("a", "b", "c", "add_x", "add_y")
#: The writing slots (= the banks): the MAC slot writes ``rd``, the ADD slot ``add_rd``.
SLOTS = ("mac", "add")
#: Operand sources: the direct part (constants, inputs, outputs), one of the banks, or zero.
SRC_DIRECT, SRC_MAC, SRC_ADD, SRC_ZERO = range(4)
_SRC_OF_SLOT = {"mac": SRC_MAC, "add": SRC_ADD}


class RegisterBanks:
    """Where every operand of ``program`` is read from when the working registers live in banks.

    Parameters
    ----------
    program : SimdProgram

    Attributes
    ----------
    direct : tuple of int
        Register addresses of the direct part, in ``direct_index`` order: the constants, the input
        registers, then the output registers.
    copies : dict
        ``copies[(port, slot)]`` = sorted tuple of the working registers read port ``port`` reads as
        values written by ``slot``; a copy's address of register ``r`` is its position there.  Copies
        that would be empty are absent.
    reads : tuple of dict
        ``reads[pc][port] = (source, address)`` for every instruction: ``source`` one of
        ``SRC_DIRECT`` (``address`` = direct index), ``SRC_MAC`` / ``SRC_ADD`` (``address`` in the
        copy ``(port, slot)``) or ``SRC_ZERO`` (``address`` 0).
    """

    def __init__(self, program):
        if not isinstance(program, SimdProgram):
            raise TypeError(f"program must be a SimdProgram, not {type(program).__name__}")
        self.program = program
        n_fixed = program.n_const + program.n_inputs
        outputs = tuple(dict.fromkeys(r for r in program.outputs if r >= n_fixed))
        self.direct = tuple(range(n_fixed)) + outputs
        self._direct_index = {r: k for k, r in enumerate(self.direct)}
        code = program.code
        L, La = program.stages, program.add_stages
        # Writes in landing order per register: (landing cycle, slot).  Two writes to one register
        # never land in the same cycle (SimdProgram checks), so the order is total.
        writes = {}
        for pc, ins in enumerate(code):
            if ins.wb:
                writes.setdefault(ins.rd, []).append((pc + L - 1, "mac"))
            if ins.add_wb:
                writes.setdefault(ins.add_rd, []).append((pc + La - 1, "add"))
        producers = []            # producers[pc][port] = (register, slot or None) for banked reads
        members = {(port, slot): set() for port in READ_PORTS for slot in SLOTS}
        for pc, ins in enumerate(code):
            row = {}
            for port in READ_PORTS:
                r = getattr(ins, port)
                if r in self._direct_index:
                    row[port] = (r, None)
                    continue
                # Reads see the writes landed by the end of the previous cycle.
                landed = [w for w in writes.get(r, ()) if w[0] <= pc - 1]
                slot = max(landed)[1] if landed else None
                row[port] = (r, slot if landed else "zero")
                if landed:
                    members[(port, slot)].add(r)
            producers.append(row)
        self.copies = {key: tuple(sorted(regs)) for key, regs in members.items() if regs}
        index = {key: {r: k for k, r in enumerate(regs)} for key, regs in self.copies.items()}
        reads = []
        for row in producers:
            out = {}
            for port, (r, slot) in row.items():
                if slot is None:
                    out[port] = (SRC_DIRECT, self._direct_index[r])
                elif slot == "zero":
                    out[port] = (SRC_ZERO, 0)
                else:
                    out[port] = (_SRC_OF_SLOT[slot], index[(port, slot)][r])
            reads.append(out)
        self.reads = tuple(reads)
        self._index = index

    @property
    def addr_bits(self):
        """Bits of a read address: enough for the direct part and every copy."""
        depth = max([len(self.direct)] + [len(regs) for regs in self.copies.values()])
        return max(1, (depth - 1).bit_length())

    def direct_index(self, register):
        """Index of ``register`` in the direct part (``KeyError`` if it is banked)."""
        return self._direct_index[register]

    def copy_address(self, port, slot, register):
        """Address of ``register`` in copy ``(port, slot)``, or None if that copy does not hold it."""
        return self._index.get((port, slot), {}).get(register)

    def copies_of(self, slot):
        """The ``(port, registers)`` copies of ``slot``'s bank."""
        return [(port, regs) for (port, s), regs in self.copies.items() if s == slot]

    @property
    def words(self):
        """Storage of the banks per PE (words, all copies)."""
        return sum(len(regs) for regs in self.copies.values())
