"""README.md and docs/*.md say what the code does today.

* Every quoted command output (a fenced block after ``<!-- output: CMD -->`` or ``<!-- transcript -->``)
  equals what the command prints now, except for timings and speeds (a number followed by ``ms``,
  ``s``, ``min``, ``cycles/s`` or ``samples/s``, or in a table column headed ``... cycles/s``) and
  column padding: the rule of :mod:`robocordic.gen.docfigures`.  Blocks marked ``<!-- output, slow: CMD -->`` take minutes and are
  re-run only by ``python -m robocordic.gen.docfigures --slow``; ``--write`` rewrites stale blocks.
* The README's headline cells that cheap library calls give (PE latencies, the IK task graph and its
  schedule, the IK pipelines' latency and period, the NE operation counts, the SIMD array's cycles per
  torque set) are computed here and must be the first number of their cell.
* No page speaks of the project's history (work periods, issue numbers, commit hashes) except
  ``docs/history.md``'s dates.
"""

import re

import pytest

from robocordic import CordicConfig, build_ik_plan, dynamics_program, load_robot
from robocordic.gen.docfigures import differences, documents, find_blocks, normalise, produce, repository_root
from robocordic.gen.puma_ik import puma_ik_graph
from robocordic.gen.schedule import assign_buffers, node_latencies
from robocordic.sim.opcount import count_ne_base

BLOCKS = [b for path in documents() for b in find_blocks(path) if not b.slow]


def test_comparison_ignores_timings_speeds_and_padding_only():
    assert normalise("solved in 10.0 ms (1,234 cycles/s), done in 3 s") == normalise("solved in 8.3 ms (99 cycles/s), done in 12.9 s")
    table = "mode     latency  RTL sim cycles/s  ok\nrotation      25               354  yes"
    assert normalise(table) == normalise(table.replace("  354", "2,595"))
    assert normalise(table) != normalise(table.replace("25 ", "26 "))
    assert normalise("latency 25 cycles") != normalise("latency 32 cycles")


def test_pages_quote_outputs():
    assert len(BLOCKS) >= 5, "the marked output blocks were not found"


@pytest.mark.parametrize("block", BLOCKS, ids=[b.where() for b in BLOCKS])
def test_quoted_output_is_current(block):
    diff = differences(block, produce(block))
    assert not diff, ("quoted output is stale (python -m robocordic.gen.docfigures --write refreshes it):\n"
                      + "\n".join(diff))


def headline_table():
    """{what: figure} of the README's table under '## Headline figures'."""
    text = (repository_root() / "README.md").read_text()
    section = text.split("## Headline figures", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 4 and not set(cells[0]) <= set("-: ") and cells[0] != "what":
            rows[cells[0]] = cells[1]
    return rows


def first_number(cell):
    m = re.search(r"\d[\d,]*(?:\.\d+)?(?:e-?\d+)?", cell)
    assert m, f"no number in {cell!r}"
    return float(m.group().replace(",", ""))


def computed_figures():
    """{start of the README row's 'what': value} from the library."""
    robot = load_robot("puma560")
    graph = puma_ik_graph(robot)
    sched = assign_buffers(graph, node_latencies(graph, "stage"))
    unrolled, serial = build_ik_plan(arch="unrolled"), build_ik_plan(arch="serial")
    ne = count_ne_base(robot, "doubling")
    return {
        "PE latency, unrolled": CordicConfig().latency,
        "PE latency, word-serial": CordicConfig(architecture="serial").latency,
        "IK task graph: CCMs": len(graph.ccms),
        "IK task graph: depth": graph.depth(),
        "IK task graph: buffer stages": sched.buffer_stages,
        "IK pipeline latency, unrolled": unrolled.latency,
        "IK pipeline latency, word-serial": serial.latency,
        "NE parallel time, PUMA 560, doubling p = n: multiplications": ne.time_mults,
        "NE parallel time, PUMA 560, doubling p = n: additions": ne.time_adds,
        "SIMD array (P = 8, 32-bit), one-stage PE": dynamics_program(robot, lanes=8, width=32).cycles,
        "SIMD array, pipelined PE": dynamics_program(robot, lanes=8, width=32, stages=7).cycles,
    }


def test_headline_figures_are_the_library_s():
    rows = headline_table()
    serial = build_ik_plan(arch="serial")
    for start, value in computed_figures().items():
        matches = [what for what in rows if what.startswith(start)]
        assert len(matches) == 1, f"README headline table: one row starting {start!r}, found {matches}"
        assert first_number(rows[matches[0]]) == value, f"{matches[0]}: README {rows[matches[0]]!r}, library {value}"
    assert f"1 pose per {serial.period} cycles" in rows["IK pipeline latency, word-serial"]
    assert CordicConfig(architecture="serial").period == CordicConfig(architecture="serial").latency


def test_readme_fpga_figures_are_those_of_docs_fpga():
    """The README's FPGA table is a summary of docs/fpga.md's results: every cell count and Fmax in it
    appears there (a re-measured design is changed in both places, or this fails)."""
    root = repository_root()
    section = (root / "README.md").read_text().split("## FPGA figures", 1)[1].split("\n## ", 1)[0]
    fpga = (root / "docs" / "fpga.md").read_text().split("## Results", 1)[1]
    rows = [line for line in section.splitlines() if line.startswith("| ") and "robocordic synth" in line]
    assert len(rows) >= 8
    for row in rows:
        cells = [c.strip() for c in row.strip("|").split("|")]
        count, fmax = cells[1], cells[3]
        assert f"| {count} |" in fpga, f"{cells[0]}: {count} cells not in docs/fpga.md"
        assert fmax in fpga, f"{cells[0]}: {fmax} not in docs/fpga.md"


HISTORY = re.compile(r"\bsess[i]ons?\b|\bissues? #?\d+\b|\bmain [0-9a-f]{7,}\b"
                     r"|\b[0-9a-f]{7,12}\b(?=[^\n]*\b(commit|main|netlist)\b)", re.I)


@pytest.mark.parametrize("path", documents(), ids=lambda p: p.name)
def test_pages_describe_the_project_not_its_history(path):
    hits = [f"{path.name}:{i}: {line.strip()[:80]}" for i, line in enumerate(path.read_text().splitlines(), 1)
            if HISTORY.search(line)]
    assert not hits, "\n".join(hits)


def test_dataflow_page_figures_are_the_scheduler_s():
    """docs/dataflow.md's schedule figures (critical path, torques ready, latency) are today's."""
    from robocordic.gen.dataflow_graph import critical_path, reassociate
    from robocordic.gen.ne_dataflow import dataflow_plan, torque_graph
    from robocordic.hdl.dataflow_dynamics import DataflowDynamics
    from robocordic.hdl.dataflow_plan import LATENCY
    text = " ".join((repository_root() / "docs" / "dataflow.md").read_text().split())
    robot = load_robot("puma560")
    g, tau = torque_graph(robot)
    before = critical_path(g, tau, LATENCY)
    after = critical_path(*reassociate(g, tau, LATENCY), LATENCY)
    assert f"({LATENCY['mul']} cycles a multiplication, {LATENCY['add']} an addition) drops from {before} to {after}" in text
    ready = lambda p: max(p.ready(s) for s in p.outputs)
    one = dataflow_plan(robot, multipliers=16, cluster=0)
    assert f"in one cluster the PUMA's torques are ready {ready(one)} cycles after its inputs, {ready(one) - after} cycles over" in text
    m16, m24, m24_one = (dataflow_plan(robot, multipliers=m, cluster=c) for m, c in ((16, None), (24, None), (24, 0)))
    assert (f"torques ready after {ready(m16)} cycles; 24 multipliers (four clusters): {ready(m24)} cycles, "
            f"against {ready(m24_one)} in one cluster") in text
    links = dataflow_plan(robot, multipliers=24, cluster="links")
    assert (f"clusters of {' + '.join(map(str, links.cluster))} pairs (links 5 and 6 together), a set every "
            f"{links.ii} cycles, torques ready after {ready(links)} cycles") in text
    unit = DataflowDynamics(m16, robot)
    unit._MustUse__silence = True                     # built for its latency only, never elaborated
    assert f"# {m16.ii} {unit.latency}" in text
