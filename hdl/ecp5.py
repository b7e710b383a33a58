"""Technology-mapped arithmetic for Lattice ECP5, chosen at elaboration from the ``platform`` argument.

Yosys 0.5x/0.70 maps an ECP5 ``$alu`` onto ``CCU2C`` carry cells using only the A and B inputs of
each half (``techlibs/ecp5/arith_map.v``), so an add/sub with a run-time direction,
``a + ((b & en) ^ sub) + cin``, costs a LUT level and one LUT4 per bit in front of the carry chain.
A CCU2C half is a LUT4 (the *propagate* ``P``, ``INIT``) plus a LUT2 of its A and B inputs (the
*generate* ``G``, ``INIT[3:0]``): ``S = P ^ CIN``, ``COUT = P ? CIN : G``.  :func:`add_sub` puts
the whole bit function into the half: ``A = a``, ``B = b``, ``C = sub``, ``D = en``,

    ``P = A ^ ((B & D) ^ C)``    (``INIT = 0x965A``),    ``G = A``  (``INIT[3:0] = 0xA``)

(``G`` only matters when ``P = 0``, i.e. ``a == t``, where the carry out is ``a``).  The carry-in
``(cin & en) ^ sub`` occupies one extra position below the LSB with ``A = 1, B = cin``, whose
carry out is exactly that bit (a fabric-driven ``CIN`` of the first cell would make nextpnr insert
a feed-in cell).  One CCU2C per two result bits, no LUT in front.

The platform marker :class:`ECP5Tech` is what :func:`robocordic.gen.synth.synthesize` passes to
``amaranth.back.rtlil.convert(..., platform=...)`` for ECP5 targets.  With any other platform
(``None``: simulation, ``robocordic emit``, Verilator) the behavioural expression is used.

:func:`register_copies` gives registered copies of a value that synthesis keeps apart (one per group
of users of a high-fan-out select): Yosys' ``opt_merge`` merges flip-flops with the same input even
when their wires carry ``keep`` -- robocordic's flow marks such flip-flops ``keep``
(:func:`robocordic.gen.synth.keep_registers_script`) -- and with an ECP5 platform each copy is a ``TRELLIS_FF``
primitive per bit.

:func:`mux4` is a 4:1 multiplexer per bit as one slice's LUT4 pair and its ``PFUMX`` (ABC otherwise
maps some bits as two LUT4s in series, with a routed hop between them); :func:`mux8` an 8:1 one as
two such slices and their ``L6MUX21`` (no routed hop inside either).

:func:`mult18` is an 18 x 18 signed multiplier: a ``MULT18X18D`` with input and output registers
on ECP5 (Yosys 0.70 packs no registers into ECP5 DSPs, leaving the 3.9 ns multiplier between two
fabric registers), registers and ``*`` elsewhere -- the same cycle timing either way.
"""

from amaranth.hdl import Cat, Const, Instance, Mux, Signal, Value, signed, ClockSignal, ResetSignal

__all__ = ["ECP5Tech", "is_ecp5", "add_sub", "add_sub_behavioural", "less_than", "greater_than", "negate_if", "add_signed_const", "mult18", "split_multiply",
           "register_copies", "mux4", "mux8", "MUX2_LUT4_INIT", "CCU2C_INIT", "NEGATE_IF_INIT", "MULT18_BITS"]

#: Widest signed operands of :func:`mult18` (one MULT18X18D; the 18 x 18 of most FPGA families).
MULT18_BITS = 18

#: INIT of the LUT4s of :func:`mux4`: ``Z = C ? B : A`` (``D`` unused).
MUX2_LUT4_INIT = sum((((i >> 1) & 1) if (i >> 2) & 1 else (i & 1)) << i for i in range(16))

#: INIT of every CCU2C half made by :func:`add_sub`: ``P = A ^ ((B & D) ^ C)``, ``G = A``.
CCU2C_INIT = 0x965A

#: INIT of the CCU2C halves of :func:`negate_if`: ``P = A ^ ((C | D) & ~B)`` -- the sum
#: ``v + F (~(2 v)) + F`` with ``A = v_i``, ``B = v_(i-1)``, ``F = C | D``; with ``C = D = 0`` it
#: is ``A``, so the generate LUT2 (``INIT[3:0]``) is ``A`` as in :data:`CCU2C_INIT`.
NEGATE_IF_INIT = sum(((i & 1) ^ ((((i >> 2) | (i >> 3)) & 1) & (1 - ((i >> 1) & 1)))) << i
                     for i in range(16))


class ECP5Tech:
    """Platform marker for Lattice ECP5 technology mapping (see the module docstring).

    It is not an :class:`amaranth.build.Platform`: it carries no pins or clocks, only the family
    name, so that components can choose device primitives in ``elaborate(platform)``.
    """

    family = "ecp5"

    def __repr__(self):
        return "ECP5Tech()"


def is_ecp5(platform):
    """True when ``platform`` asks for ECP5 primitives (an :class:`ECP5Tech` or any object whose
    ``family`` is ``"ecp5"``)."""
    return getattr(platform, "family", None) == "ecp5"


def _bit1(v, what):
    """A 1-bit Value, or a Python int 0/1 (a constant), from v."""
    if isinstance(v, int):                  # bool included
        if int(v) not in (0, 1):
            raise ValueError(f"add_sub {what} must be a 1-bit value or 0/1, not {v!r}")
        return int(v)
    v = Value.cast(v)
    if len(v) != 1:
        raise ValueError(f"add_sub {what} must be 1 bit wide, not {len(v)}")
    if isinstance(v, Const):
        return int(v.value) & 1
    return v


def _extend(v, width):
    """v sign- (signed shape) or zero-extended (unsigned) to ``width`` bits (truncated above)."""
    v = Value.cast(v)
    if len(v) >= width:
        return v[:width]
    fill = v[-1] if v.shape().signed else Const(0, 1)
    return Cat(v, fill.replicate(width - len(v)))


def _init(sub_inv, c_pin, d_pin):
    """INIT of a CCU2C half with A = a, B = b, C = sub source, D = en: ``P = A ^ ((B & D) ^ C ^
    sub_inv)``, ``G = A`` (``INIT[3:0] = 0xA``); None when that is impossible (the LUT2 reads
    ``INIT[3:0]``, the LUT4 entries of C = D = 0, which must then be A ^ 0 unless C or D is tied
    high -- nextpnr leaves INIT unchanged for tied-high pins)."""
    init = 0
    for i in range(16):
        A, B, C, D = i & 1, (i >> 1) & 1, (i >> 2) & 1, (i >> 3) & 1
        init |= (A ^ ((B & D) ^ C ^ sub_inv)) << i
    if init & 0xF != 0xA:
        if c_pin != 1 and d_pin != 1:
            return None
        init = (init & ~0xF) | 0xA
    return init


def _ccu2c_chain(m, name, cells):
    """Instantiate one carry chain: ``cells`` is an even-length list of bit positions
    ``(A, B, C, D, INIT)`` (ints are constant bits), two per CCU2C, carry-in 0.  Returns the
    Signal of the positions' sum outputs ``S`` (names ``{name}_s``, ``{name}_c<k>``,
    ``{name}_ccu<k>``)."""
    assert len(cells) % 2 == 0

    def pin(v):
        return Const(v, 1) if isinstance(v, int) else v

    sums = Signal(len(cells), name=f"{name}_s")
    carry = Const(0, 1)
    for k in range(0, len(cells), 2):
        cout = Signal(name=f"{name}_c{k // 2}")
        (a0, b0, c0, d0, i0), (a1, b1, c1, d1, i1) = cells[k], cells[k + 1]
        m.submodules[f"{name}_ccu{k // 2}"] = Instance(
            "CCU2C",
            p_INIT0=Const(i0, 16), p_INIT1=Const(i1, 16),
            p_INJECT1_0="NO", p_INJECT1_1="NO",
            i_CIN=carry,
            i_A0=pin(a0), i_B0=pin(b0), i_C0=pin(c0), i_D0=pin(d0),
            i_A1=pin(a1), i_B1=pin(b1), i_C1=pin(c1), i_D1=pin(d1),
            o_S0=sums[k], o_S1=sums[k + 1], o_COUT=cout)
        carry = cout
    return sums


def add_sub_behavioural(a, b, *, sub, cin=0, en=None, width, sub_inv=False):
    """The portable expression of :func:`add_sub` (what it emits without an ECP5 platform)."""
    if sub_inv:
        sub = (1 - sub) if isinstance(sub, int) else ~Value.cast(sub)
    b = Value.cast(b)
    if len(b) < width:
        b = _extend(b, width).as_signed()
    en_v = Const(1, 1) if en is None else Value.cast(en)
    sub_v = Value.cast(sub)
    t = (b.as_unsigned() & en_v.replicate(len(b))) ^ sub_v.replicate(len(b))
    return Value.cast(a) + t + ((Value.cast(cin) & en_v) ^ sub_v)


def add_sub(m, platform, a, b, *, sub, cin=0, en=None, width, name, sub_inv=False, zero_lsbs=0):
    """``a + ((b & en) ^ sub) + ((cin & en) ^ sub)`` modulo ``2**width`` as one carry chain.

    That is ``a + (b + cin)`` (``sub = 0``) or ``a - (b + cin)`` (``sub = 1``) where ``en = 1``,
    and ``a`` where ``en = 0``: the add/sub of a (rounded) shifted CORDIC term.

    Parameters
    ----------
    m : amaranth.hdl.Module
        Module the logic (and, on ECP5, the CCU2C instances) goes into.
    platform : object or None
        The ``elaborate`` platform; :func:`is_ecp5` selects the CCU2C mapping.
    a, b : Value
        Operands, sign-extended (signed shape) or zero-extended to ``width``.
    sub, cin, en : Value (1 bit) or int 0/1
        Direction, carry-in (the rounding bit of the term, applied with the term's sign) and
        term enable (``None``: always enabled).  Constants (ints or ``Const``) become tied cell
        inputs (nextpnr folds them into the INIT); a constant-0 carry-in drops the extra LSB
        position.
    width : int
        Result width.
    name : str
        Name of the result signal (and prefix of the cell names).
    sub_inv : bool
        The direction is ``~sub``: on ECP5 folded into the INIT (no inverter LUT in front of the
        chain) when ``en`` is a constant.
    zero_lsbs : int
        The caller's promise that the low ``zero_lsbs`` bits of ``b`` are 0 (``cin`` must then
        be the constant 0): the result's low bits are those of ``a`` -- and the carry out of
        them is ``sub`` with either direction (``a + ~0 + 1``), which is what the upper chain's
        own carry-in supplies -- so the chain covers only the upper ``width - zero_lsbs`` bits
        (the shifted terms of the first micro-rotations, whose ``a`` is 0 there as well; angle
        constants that are multiples of a power of two).  Both implementations build the same
        structure, so simulation checks the promise.

    Returns
    -------
    Signal
        ``signed(width)`` result.
    """
    if not isinstance(width, int) or width < 1:
        raise ValueError(f"add_sub width must be a positive integer, not {width!r}")
    if not isinstance(zero_lsbs, int) or not 0 <= zero_lsbs < width:
        raise ValueError(f"add_sub zero_lsbs must be an integer in 0..{width - 1}, not {zero_lsbs!r}")
    if zero_lsbs:
        if _bit1(cin, "cin") != 0:
            raise ValueError("add_sub zero_lsbs needs the constant carry-in 0")
        av, bv = _extend(Value.cast(a), width), _extend(Value.cast(b), width)
        hi = add_sub(m, platform, av[zero_lsbs:].as_signed(), bv[zero_lsbs:].as_signed(), sub=sub,
                     en=en, width=width - zero_lsbs, name=f"{name}_hi", sub_inv=sub_inv)
        out = Signal(signed(width), name=name)
        m.d.comb += out.eq(Cat(av[:zero_lsbs], hi))
        return out
    out = Signal(signed(width), name=name)
    sub_b = _bit1(sub, "sub")
    cin_b = _bit1(cin, "cin")
    en_b = 1 if en is None else _bit1(en, "en")
    if isinstance(sub_b, int) and sub_inv:
        sub_b, sub_inv = 1 - sub_b, False
    if not is_ecp5(platform):
        m.d.comb += out.eq(add_sub_behavioural(a, b, sub=sub_b, cin=cin_b, en=en_b, width=width,
                                               sub_inv=sub_inv))
        return out
    init = _init(int(sub_inv), sub_b if isinstance(sub_b, int) else None,
                 en_b if isinstance(en_b, int) else None)
    if init is None:                       # inversion not foldable: an inverter in the fabric
        inv = Signal(name=f"{name}_sub")
        m.d.comb += inv.eq(~sub_b)
        sub_b, sub_inv = inv, False
        init = _init(0, None, None)
    av, bv = _extend(a, width), _extend(b, width)
    # bit positions (A, B); position 0 carries the carry-in unless it is the constant 0
    pos = []
    carry_in_zero = not sub_inv and isinstance(sub_b, int) and sub_b == 0 and (
        (isinstance(cin_b, int) and cin_b == 0) or (isinstance(en_b, int) and en_b == 0))
    if not carry_in_zero:
        pos.append((Const(1, 1), cin_b))
    first_sum = len(pos)
    pos += [(av[i], bv[i]) for i in range(width)]
    if len(pos) % 2:
        pos.append((Const(0, 1), Const(0, 1)))
    sums = _ccu2c_chain(m, name, [(a_, b_, sub_b, en_b, init) for a_, b_ in pos])
    m.d.comb += out.eq(sums[first_sum:first_sum + width])
    return out


def less_than(m, platform, v, c, *, name):
    """``v < c`` for a signed value ``v`` and an integer constant ``c``, as one bit.

    On ECP5 the sign of ``v - c`` from one CCU2C chain's last sum output (:func:`add_sub`;
    synthesis' compare maps to a chain and a LUT after it), so that each compare made this way
    is a chain of its own, which synthesis does not merge with an equal one; else ``v < c``.
    """
    v = Value.cast(v).as_signed()
    if not is_ecp5(platform):
        return v < c
    width = max(len(v), abs(c).bit_length() + 1) + 1        # v - c cannot overflow
    return add_sub(m, platform, v, Const(c, signed(width)), sub=1, width=width, name=name)[-1]


def greater_than(m, platform, v, c, *, name):
    """``v > c`` as :func:`less_than` does ``v < c``: on ECP5 the sign of ``c - v`` (no LUT
    after the chain, as there would be for ``~(v < c + 1)``)."""
    v = Value.cast(v).as_signed()
    if not is_ecp5(platform):
        return v > c
    width = max(len(v), abs(c).bit_length() + 1) + 1        # c - v cannot overflow
    return add_sub(m, platform, Const(c, signed(width)), v, sub=1, width=width, name=name)[-1]


def negate_if(m, platform, v, c, d, *, width, name, zero_lsbs=0):
    """``-v`` where ``c | d``, else ``v``, modulo ``2**width``: one carry chain, the OR inside it.

    ``v + F (~(2 v)) + F = (1 - 2F) v`` with ``F = c | d`` computed by the carry cells themselves
    (``A = v_i``, ``B = v_(i-1)``, ``C = c``, ``D = d``, :data:`NEGATE_IF_INIT`; the carry-in
    ``F`` from an extra position ``A = 1, B = 0``): two flags (registers) drive the chain with
    no LUT in front -- the fold of the unrolled rotation PE, whose two range compares decide
    the negation.  ``zero_lsbs``: the low bits of ``v`` are 0 (so are the result's; the chain
    covers the rest).  Behavioural off ECP5 (:func:`add_sub` with ``sub = c | d``).
    """
    if not is_ecp5(platform):
        f = Signal(name=f"{name}_neg")
        m.d.comb += f.eq(Value.cast(c) | Value.cast(d))
        return add_sub(m, platform, Const(0, 1), v, sub=f, width=width, name=name,
                       zero_lsbs=zero_lsbs)
    out = Signal(signed(width), name=name)
    vv = _extend(Value.cast(v), width)
    hw = width - zero_lsbs
    below = [Const(0, 1)] + [vv[zero_lsbs + i] for i in range(hw - 1)]   # v_(i-1); v_(L-1) = 0
    pos = [(Const(1, 1), Const(0, 1))] + [(vv[zero_lsbs + i], below[i]) for i in range(hw)]
    if len(pos) % 2:
        pos.append((Const(0, 1), Const(0, 1)))
    sums = _ccu2c_chain(m, name, [(a_, b_, c, d, NEGATE_IF_INIT) for a_, b_ in pos])
    m.d.comb += out.eq(Cat(Const(0, zero_lsbs), sums[1:1 + hw]))
    return out


def add_signed_const(m, platform, a, k, neg, pos, *, width, name):
    """``a - k`` where ``neg``, ``a + k`` where ``pos``, else ``a`` (``neg``, ``pos`` never both 1;
    ``k`` a non-negative constant), modulo ``2**width``, as one carry chain with the flags inside.

    The term is ``~k`` (+1 carry-in) for ``neg``, ``k`` for ``pos``, 0 otherwise; bit j of it is
    ``pos`` where ``k_j = 1`` and ``neg`` where ``k_j = 0`` -- so each half's INIT is ``A ^ D`` or
    ``A ^ C`` by the constant's bit (``C = neg``, ``D = pos``; both are ``A`` for ``C = D = 0``,
    the generate rule of :data:`CCU2C_INIT`), and the carry-in is ``neg``.  Two flag registers
    drive the chain with no LUT in front (the fold's ``z +- pi``).  Behavioural off ECP5.
    """
    if not isinstance(k, int) or k < 0:
        raise ValueError(f"add_signed_const k must be a non-negative integer, not {k!r}")
    if not is_ecp5(platform):
        out = Signal(signed(width), name=name)
        m.d.comb += out.eq(Value.cast(a) + Mux(neg, -k, Mux(pos, k, 0)))
        return out
    out = Signal(signed(width), name=name)
    av = _extend(Value.cast(a), width)
    init_c = sum(((i & 1) ^ ((i >> 2) & 1)) << i for i in range(16))      # A ^ C
    init_d = sum(((i & 1) ^ ((i >> 3) & 1)) << i for i in range(16))      # A ^ D
    pos_ = [(Const(1, 1), init_c)] + [(av[j], init_d if (k >> j) & 1 else init_c)
                                      for j in range(width)]
    if len(pos_) % 2:
        pos_.append((Const(0, 1), init_c))
    sums = _ccu2c_chain(m, name, [(a_, 0, neg, pos, i_) for a_, i_ in pos_])
    m.d.comb += out.eq(sums[1:1 + width])
    return out


def mult18(m, platform, a, b, *, en, name, output_register=True, site=None):
    """Registered signed multiplier ``p = a * b`` with ``a``, ``b`` at most 18 bits each.

    Timing (both implementations): the operands are registered (clock enable ``en``) and the
    product of the registered operands is registered again (same enable): ``p`` holds, two
    enabled cycles after ``a``, ``b`` were presented, their product.  On ECP5 the two registers
    are the MULT18X18D's own input and output registers (``REG_INPUTA_CLK``, ``REG_INPUTB_CLK``,
    ``REG_OUTPUT_CLK = "CLK0"``); elsewhere fabric registers and ``*``.  With
    ``output_register=False`` the product leaves unregistered, one cycle after ``a``, ``b``.

    Parameters
    ----------
    m : Module
    platform : object or None
    a, b : Value
        Signed operands (at most 18 bits; sign-extended to 18 on the DSP).
    en : Value (1 bit) or int
        Clock enable of both registers (1: free-running).
    name : str
        Prefix of the register / cell names.
    site : str or None
        The DSP site of the MULT18X18D on ECP5 (nextpnr's ``BEL`` attribute, e.g.
        ``"X4/Y10/MULT18_0"``): placed there, not where the placer would choose.

    Returns
    -------
    Signal
        ``signed(len(a) + len(b))`` product register.
    """
    a, b = Value.cast(a), Value.cast(b)
    if len(a) > MULT18_BITS or len(b) > MULT18_BITS:
        raise ValueError(f"mult18 operands must be at most {MULT18_BITS} bits, not {len(a)} x {len(b)}")
    pw = len(a) + len(b)
    # no reset on the data registers (the DSP's are not reset either): reset clears valid bits only
    p = Signal(signed(pw), name=f"{name}_p", reset_less=True)
    en_v = Const(1, 1) if isinstance(en, int) and en else Value.cast(en)
    a18, b18 = _extend(a.as_signed(), 18), _extend(b.as_signed(), 18)
    if not is_ecp5(platform):
        # the DSP's registers: 18-bit sign-extended operands (Yosys merges the duplicate sign FFs)
        ra = Signal(signed(18), name=f"{name}_a", reset_less=True)
        rb = Signal(signed(18), name=f"{name}_b", reset_less=True)
        with m.If(en_v):
            m.d.sync += [ra.eq(a18.as_signed()), rb.eq(b18.as_signed())]
            if output_register:
                m.d.sync += p.eq(ra * rb)
        if not output_register:
            m.d.comb += p.eq(ra * rb)
        return p
    prod = Signal(36, name=f"{name}_dsp")
    ports = {f"i_A{i}": a18[i] for i in range(18)}
    ports.update({f"i_B{i}": b18[i] for i in range(18)})
    ports.update({f"i_C{i}": Const(0, 1) for i in range(18)})
    ports.update({f"o_P{i}": prod[i] for i in range(36)})
    one, zero = Const(1, 1), Const(0, 1)
    m.submodules[f"{name}_mult"] = Instance(
        "MULT18X18D", **({} if site is None else {"a_BEL": site}),
        p_REG_INPUTA_CLK="CLK0", p_REG_INPUTA_CE="CE0", p_REG_INPUTA_RST="RST0",
        p_REG_INPUTB_CLK="CLK0", p_REG_INPUTB_CE="CE0", p_REG_INPUTB_RST="RST0",
        p_REG_INPUTC_CLK="NONE",
        p_REG_PIPELINE_CLK="NONE", p_REG_OUTPUT_CLK="CLK0" if output_register else "NONE", p_REG_OUTPUT_CE="CE0",
        p_REG_OUTPUT_RST="RST0",
        p_CLK0_DIV="ENABLED", p_CLK1_DIV="ENABLED", p_CLK2_DIV="ENABLED", p_CLK3_DIV="ENABLED",
        p_GSR="DISABLED", p_RESETMODE="SYNC", p_SOURCEB_MODE="B_SHIFT", p_MULT_BYPASS="DISABLED",
        p_CAS_MATCH_REG="FALSE",
        i_SIGNEDA=one, i_SIGNEDB=one, i_SOURCEA=zero, i_SOURCEB=zero,
        i_CLK0=ClockSignal("sync"), i_CLK1=zero, i_CLK2=zero, i_CLK3=zero,
        i_CE0=en_v, i_CE1=zero, i_CE2=zero, i_CE3=zero,
        i_RST0=zero, i_RST1=zero, i_RST2=zero, i_RST3=zero,
        **ports)
    m.d.comb += p.eq(prod[:pw])
    return p


def register_copies(m, platform, value, copies, *, name, init=0):
    """``copies`` registers, each loaded with ``value`` in every cycle (domain ``sync``, reset to
    ``init``), that synthesis keeps as separate flip-flops.

    A select that drives many LUTs is registered in copies, each copy driving a group of them, so
    that the placer can put each copy next to its group.  Yosys' ``opt_merge`` merges flip-flops
    with the same input even when their wires carry ``keep``; robocordic's synthesis flow
    (:func:`robocordic.gen.synth.keep_registers_script`) therefore makes every flip-flop of a ``keep`` wire a
    ``keep`` cell, which keeps the plain copies apart (another Yosys flow needs the same
    ``setattr``).  With an ECP5 ``platform`` each bit of each copy is a ``TRELLIS_FF`` instance
    instead (synchronous reset from the domain's reset, ``REGSET`` from ``init``), kept apart in
    any flow -- but also kept when unused or constant.  The same cycle behaviour either way.

    Parameters
    ----------
    m : Module
    platform : object or None
    value : Value
        What every copy registers.
    copies : int
        Number of copies (>= 1).
    name : str
        Copy ``k`` is the signal ``{name}_{k}``.
    init : int
        Reset / initial value of every copy.

    Returns
    -------
    list of Signal
        The copies, shaped like ``value`` (``value`` itself, ``copies`` times, when it is a
        ``Const``: nothing to register, and Yosys keeps folding it).
    """
    if not isinstance(copies, int) or copies < 1:
        raise ValueError(f"register_copies copies must be an integer >= 1, not {copies!r}")
    value = Value.cast(value)
    if isinstance(value, Const):
        # a constant needs no register (and a TRELLIS_FF would hide it from Yosys' folding)
        return [value] * copies
    regs = [Signal(value.shape(), name=f"{name}_{k}", init=init, attrs={"keep": 1})
            for k in range(copies)]
    if not is_ecp5(platform):
        m.d.sync += [r.eq(value) for r in regs]
        return regs
    width = len(value)
    init_bits = Const(init, value.shape()).value & ((1 << width) - 1)
    for k, r in enumerate(regs):
        for i in range(width):
            m.submodules[f"{name}_{k}_ff{i}"] = Instance(
                "TRELLIS_FF",
                p_GSR="DISABLED", p_CEMUX="1", p_CLKMUX="CLK", p_LSRMUX="LSR",
                p_SRMODE="LSR_OVER_CE", p_REGSET="SET" if (init_bits >> i) & 1 else "RESET",
                i_CLK=ClockSignal("sync"), i_LSR=ResetSignal("sync"), i_CE=Const(1, 1),
                i_DI=value[i], o_Q=r[i])
    return regs


def _mux_operands(what, sel, opts, bits, name):
    """``(sel, opts, result signal)`` of a ``2 ** bits``:1 multiplexer, checked: ``bits`` select
    bits, ``2 ** bits`` options of one width."""
    sel = Value.cast(sel)
    if len(sel) != bits:
        raise ValueError(f"{what} sel must be {bits} bits wide, not {len(sel)}")
    opts = [Value.cast(o) for o in opts]
    if len(opts) != 1 << bits or len({len(o) for o in opts}) != 1:
        raise ValueError(f"{what} needs {1 << bits} options of one width, not {[len(o) for o in opts]}")
    return sel, opts, Signal(len(opts[0]), name=name)


def mux4(m, platform, sel, opts, *, name):
    """``opts[sel]`` per bit: a 4:1 multiplexer of four equal-width values.

    On ECP5 each bit is two ``LUT4`` (``sel[0] ? opts[1] : opts[0]`` and ``sel[0] ? opts[3] :
    opts[2]``, :data:`MUX2_LUT4_INIT`) and the ``PFUMX`` of their slice selecting by ``sel[1]``:
    one LUT delay plus the slice's own multiplexer, whatever ABC would make of it; elsewhere
    the behavioural expression.

    Parameters
    ----------
    m : Module
    platform : object or None
    sel : Value
        2-bit select.
    opts : sequence of 4 Value
        The options, all of the same width.
    name : str
        Name of the result signal (and prefix of the cell names).

    Returns
    -------
    Signal
        ``unsigned(width)`` result.
    """
    sel, opts, out = _mux_operands("mux4", sel, opts, 2, name)
    width = len(out)
    if not is_ecp5(platform) or isinstance(sel, Const):
        # (a constant select: plain logic, which Yosys folds)
        m.d.comb += out.eq(Mux(sel[1], Mux(sel[0], opts[3], opts[2]), Mux(sel[0], opts[1], opts[0])))
        return out
    zero = Const(0, 1)
    for i in range(width):
        lo = Signal(name=f"{name}_lo{i}")
        hi = Signal(name=f"{name}_hi{i}")
        for half, a, b in ((lo, opts[0][i], opts[1][i]), (hi, opts[2][i], opts[3][i])):
            m.submodules[f"{half.name}_lut"] = Instance(
                "LUT4", p_INIT=Const(MUX2_LUT4_INIT, 16),
                i_A=a, i_B=b, i_C=sel[0], i_D=zero, o_Z=half)
        # PFUMX: Z = C0 ? ALUT : BLUT
        m.submodules[f"{name}_mux{i}"] = Instance("PFUMX", i_ALUT=hi, i_BLUT=lo, i_C0=sel[1],
                                                  o_Z=out[i])
    return out


def mux8(m, platform, sel, opts, *, name):
    """``opts[sel]`` per bit: an 8:1 multiplexer of eight equal-width values.

    On ECP5 each bit is two :func:`mux4` slices (``sel[:2]`` selecting among ``opts[0:4]`` and
    ``opts[4:8]``) and the ``L6MUX21`` that joins their ``PFUMX`` outputs by ``sel[2]``: a LUT delay
    and the two slice multiplexers, no routed hop (four LUT4 per bit, against six and a hop for
    a 4:1 level after a 2:1 one); elsewhere the behavioural expression.

    Parameters
    ----------
    m : Module
    platform : object or None
    sel : Value
        3-bit select.
    opts : sequence of 8 Value
        The options, all of the same width.
    name : str
        Name of the result signal (and prefix of the cell names).

    Returns
    -------
    Signal
        ``unsigned(width)`` result.
    """
    sel, opts, out = _mux_operands("mux8", sel, opts, 3, name)
    width = len(out)
    if not is_ecp5(platform) or isinstance(sel, Const):
        m.d.comb += out.eq(Mux(sel[2], mux4(m, None, sel[:2], opts[4:], name=f"{name}_h"),
                               mux4(m, None, sel[:2], opts[:4], name=f"{name}_l")))
        return out
    low = mux4(m, platform, sel[:2], opts[:4], name=f"{name}_l")
    high = mux4(m, platform, sel[:2], opts[4:], name=f"{name}_h")
    for i in range(width):
        # L6MUX21: Z = SD ? D1 : D0
        m.submodules[f"{name}_mux6_{i}"] = Instance("L6MUX21", i_D0=low[i], i_D1=high[i],
                                                    i_SD=sel[2], o_Z=out[i])
    return out


def split_multiply(m, platform, a, b, width, name, final_register=True, dsp_output_register=True, sites=None):
    """``a * b`` (``width``-bit signed operands) on registered 18x18 DSPs plus two registered sum stages.

    ``a`` and ``b`` are presented in cycle ``_N`` (they enter the DSP input registers at its end); the
    ``2 * width``-bit product is in the returned register from cycle ``_S2 + 1`` on, i.e. four
    cycles later.  ``width <= 18``: one DSP; ``width <= 35``: four (17-bit unsigned low and signed
    high halves: ``p = hh << 2l + (hl + lh) << l + ll``, the two partial sums in parallel, then one
    final sum).  ``final_register=False``: the final sum is returned unregistered (combinational
    from the partial-sum registers, three cycles after ``a``, ``b``), for a caller that registers
    it after logic of its own.  ``dsp_output_register=False``: the DSPs' products go unregistered
    into the partial sums (:func:`mult18`), one cycle less.  ``sites``: the DSP sites
    (:func:`mult18`'s ``site``) of the one DSP or of the four (``ll``, ``lh``, ``hl``, ``hh``), or
    None.
    """
    n_dsp = 1 if width <= MULT18_BITS else 4
    if sites is not None and (len(sites) != n_dsp or len(set(sites)) != n_dsp):
        raise ValueError(f"split_multiply of {width} bits needs {n_dsp} distinct DSP sites, not {sites!r}")
    site = (lambda k: None) if sites is None else sites.__getitem__
    if width <= MULT18_BITS:
        p = mult18(m, platform, a, b, en=1, name=f"{name}_dsp", output_register=dsp_output_register, site=site(0))
        s1 = Signal(signed(2 * width), name=f"{name}_s1", reset_less=True)
        m.d.sync += s1.eq(p)
        if not final_register:
            return s1
        s2 = Signal(signed(2 * width), name=f"{name}_prod", reset_less=True)
        m.d.sync += s2.eq(s1)
        return s2
    if width > 2 * (MULT18_BITS - 1) + 1:
        raise ValueError(f"split_multiply multiplies at most {2 * (MULT18_BITS - 1) + 1}-bit registers on "
                         f"18x18 DSPs; width {width} is not supported")
    lo = width // 2                       # low halves unsigned (lo <= 17 bits), high halves signed
    al, bl = Cat(a[:lo], Const(0, 1)).as_signed(), Cat(b[:lo], Const(0, 1)).as_signed()
    ah, bh = a[lo:].as_signed(), b[lo:].as_signed()
    ll, lh, hl, hh = (mult18(m, platform, x, y, en=1, name=f"{name}_{part}", output_register=dsp_output_register,
                             site=site(k))
                      for k, (part, x, y) in enumerate((("ll", al, bl), ("lh", al, bh), ("hl", ah, bl), ("hh", ah, bh))))
    mid = Signal(signed(2 * width - lo + 1), name=f"{name}_mid", reset_less=True)
    upper = Signal(signed(2 * width - lo + 1), name=f"{name}_upper", reset_less=True)
    low = Signal(lo, name=f"{name}_low", reset_less=True)
    m.d.sync += [mid.eq(lh + hl), upper.eq((hh << lo) + (ll >> lo)), low.eq(ll[:lo])]
    total = Cat(low, (upper + mid)[:2 * width - lo]).as_signed()
    if not final_register:
        return total
    prod = Signal(signed(2 * width), name=f"{name}_prod", reset_less=True)
    m.d.sync += prod.eq(total)
    return prod

