"""DSP floorplans: where each multiplier of a dataflow pipeline goes on the device.

A multiplier of more than 18 bits takes four MULT18X18D (:func:`robocordic.hdl.ecp5.split_multiply`),
and an ECP5 DSP *block* holds four, side by side in one DSP row (sites ``MULT18_0``, ``_1``, ``_4``,
``_5`` at columns ``x``, ``x + 1``, ``x + 4``, ``x + 5``).  Left to itself nextpnr's placer puts
the DSPs of a 26-bit product in different blocks and the whole pipeline's near the middle of the
die, so the products and the operand multiplexers crowd one region.  :func:`dsp_floorplan` gives
each multiplier a block of its own and each cluster of the plan a strip of block columns, the
columns shared out in proportion to the squares of the clusters' multipliers (a cluster's wires
grow with its reads and its span) and each cluster's spread over its strip's blocks, the clusters left to right in order (a link's neighbours are the next strips): the
logic spreads over the die, each cluster's around its own DSPs.

The DSP grids are the devices' (:data:`DSP_GRID`, read from nextpnr's placement of a design that
fills every DSP site).
"""

import math
from dataclasses import dataclass

from robocordic.hdl.dataflow_plan import DataflowPlan
from robocordic.hdl.ecp5 import MULT18_BITS
from robocordic.hdl.errors import RobocordicError

__all__ = ["DspGrid", "DSP_GRID", "dsp_floorplan"]


@dataclass(frozen=True)
class DspGrid:
    """The DSP blocks of a device: block ``(column, row)`` is the four MULT18X18D sites at tile
    columns ``x, x + 1, x + 4, x + 5`` of tile row ``y`` (``x = columns[column]``, ``y = rows[row]``).
    ``rows`` in the order a strip fills them: the die's middle first, so that a cluster's logic
    has room on both sides of its DSPs."""
    rows: tuple
    columns: tuple

    #: (column offset, site name) of the four sites of a block, in :func:`split_multiply`'s order
    #: of its products (``ll``, ``lh``, ``hl``, ``hh``).
    SITES = ((0, "MULT18_0"), (1, "MULT18_1"), (4, "MULT18_4"), (5, "MULT18_5"))

    def sites(self, column, row):
        """The four sites of block ``(column, row)`` as nextpnr names them (``X4/Y10/MULT18_0``)."""
        x, y = self.columns[column], self.rows[row]
        return tuple(f"X{x + dx}/Y{y}/{name}" for dx, name in self.SITES)

    @property
    def blocks(self):
        return len(self.rows) * len(self.columns)


#: The DSP grids of the devices the flow knows (``robocordic synth --target``).
DSP_GRID = {
    "ecp5-85": DspGrid(rows=(58, 34, 10), columns=(4, 13, 22, 31, 40, 49, 58, 69, 78, 87, 96, 105, 114)),
    "ecp5-45": DspGrid(rows=(46, 22), columns=(4, 13, 22, 31, 42, 51, 60, 69, 78)),
}


def _strips(sizes, grid):
    """Block ``(column, row)`` lists per cluster of ``sizes[c]`` blocks: each cluster a strip of
    whole columns, the columns shared out in proportion to the squares of the sizes (largest
    remainders, at least the columns a cluster fills), its blocks spread over the strip; else
    (more clusters' columns than the grid has) consecutive blocks, column by column."""
    rows, ncol = len(grid.rows), len(grid.columns)
    order = [(c, r) for c in range(ncol) for r in range(rows)]
    need = [math.ceil(n / rows) for n in sizes]
    out = []
    if sum(need) > ncol:
        start = 0
        for n in sizes:
            out.append(order[start:start + n])
            start += n
        return out
    # a cluster's wires grow with its reads times its span, its room with its area: columns in
    # proportion to the square of its multipliers keep the wires per area about even
    weight = [n * n for n in sizes]
    share = [ncol * w / sum(weight) for w in weight]
    cols = [max(k, math.floor(s)) for k, s in zip(need, share)]
    for c in sorted(range(len(sizes)), key=lambda c: cols[c] - share[c]):   # most short of its share first
        if sum(cols) < ncol:
            cols[c] += 1
    while sum(cols) > ncol:                     # the floors of the minimums overshoot: take back
        c = max((c for c in range(len(sizes)) if cols[c] > need[c]), key=lambda c: cols[c] - share[c])
        cols[c] -= 1
    start = 0
    for n, k in zip(sizes, cols):
        slots = order[start * rows:(start + k) * rows]
        out.append([slots[i * len(slots) // n] for i in range(n)])          # spread over the strip
        start += k
    return out


def dsp_floorplan(plan, target):
    """``{multiplier: DSP sites}`` for ``plan``'s multipliers on ``target`` (a key of
    :data:`DSP_GRID`), for :class:`robocordic.hdl.dataflow.DataflowCore`'s ``dsp_sites``: a block
    per multiplier (products of more than 18 bits; four multipliers per block below), the
    clusters in strips of block columns (module docstring).  The DSPs of other logic (the CORDIC
    front end's) are left to the placer, on the blocks left free."""
    if not isinstance(plan, DataflowPlan):
        raise TypeError(f"plan must be a DataflowPlan, not {type(plan).__name__}")
    if target not in DSP_GRID:
        raise RobocordicError(f"no DSP grid for target {target!r} (known: {', '.join(DSP_GRID)})")
    grid = DSP_GRID[target]
    per_block = 1 if plan.width > MULT18_BITS else 4
    clusters = {}
    for u in range(plan.multipliers):
        clusters.setdefault(plan.home(u, "mul"), []).append(u)
    units = [clusters[c] for c in sorted(clusters)]
    sizes = [math.ceil(len(us) / per_block) for us in units]
    if sum(sizes) > grid.blocks:
        raise RobocordicError(f"{plan.multipliers} multipliers of {plan.width} bits need {sum(sizes)} DSP blocks; "
                              f"{target} has {grid.blocks}")
    plan_sites = {}
    for us, blocks in zip(units, _strips(sizes, grid)):
        sites = [s for blk in blocks for s in grid.sites(*blk)]
        for i, u in enumerate(us):
            plan_sites[u] = tuple(sites[4 * i:4 * i + 4]) if per_block == 1 else (sites[i],)
    return plan_sites
