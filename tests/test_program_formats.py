"""Formats per quantity (gen.program_formats) on a hand-made schedule with known peaks."""

from robocordic.gen.program_builder import ProgramBuilder
from robocordic.gen.program_formats import QuantityFormats
from robocordic.gen.program_schedule import ListScheduler


def test_values_combined_without_a_shift_share_a_format():
    b = ProgramBuilder(2)
    x, y, z = b.input("x"), b.input("y"), b.input("z")
    s = b.chain([(1, x, b.one)], add=y)          # x + y: an ADD-slot operation, no alignment
    p = b.chain([(1, s, z)])                      # a product: a format of its own
    blocks, outputs = b._with_output_copies([p])
    mac, add, length = ListScheduler(blocks, 1, True, {p.index}, zero=b.zero).run()
    assert any(op is not None and op["rd"] is s for op in add)
    inputs = {("input", 0): 1.0, ("input", 1): 100.0, ("input", 2): 0.5}
    per_pc = {(slot, t): peak for t in range(length) for slot, peak in (("add", 101.0), ("mac", 50.5), ("acc", 50.5))}
    f = QuantityFormats(blocks, mac, add, (inputs, per_pc), width=16, acc_width=36, headroom=4.0)
    # x, y and x + y: one group, I = 1 + ceil(log2(4 * 101)) = 10 integer bits of 16
    assert f.frac_of(x) == f.frac_of(y) == f.frac_of(s) == 6
    assert f.frac_of(z) == 16 - 2                 # I = 1 + ceil(log2(4 * 0.5))
    assert f.frac_of(p) == 16 - 9                 # I = 1 + ceil(log2(4 * 50.5))
    # the accumulator keeps the terms' 6 + 14 fraction bits (its range would allow 36 - 9)
    chain = next(op["blk"] for op in mac if op is not None and op["rd"] is p)
    assert f.f_acc[id(chain)] == 20
    # a constant gets the most fraction bits its values allow
    assert f.const_frac((0.75, -0.5)) == 15 and f.const_frac((3.0, 0.0)) == 13
