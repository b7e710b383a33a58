"""gen.ik_schedule: the PUMA IK graph scheduled in stages, beside the paper; its JSON and Graphviz."""

from robocordic.gen.ik_schedule import PAPER, schedule_dot, schedule_ik, schedule_json, schedule_rows
from robocordic.gen.robot import load_robot


def test_stage_schedule_beside_the_paper():
    s = schedule_ik(load_robot("puma560"))
    rows = {name: (ours, paper) for name, ours, paper in schedule_rows(s)}
    assert rows["CORDIC processors (CCMs)"] == (len(s.graph.ccms), PAPER["ccms"])
    assert rows["depth (CCM stages)"][0] < PAPER["initial_delay"] == rows["depth (CCM stages)"][1]
    assert rows["pipelined time (stages)"] == (1, 1)
    ours, _paper = rows["buffer stages (shared lines)"]
    assert ours == s.sched.buffer_stages
    assert rows["  of which data words"][0] + rows["  of which 1-bit configuration"][0] == ours
    doc = schedule_json(s.graph, s.sched)
    assert doc["ccms"] == len(s.graph.ccms) and len(doc["edges"]) == len(s.graph.edges)
    dot = schedule_dot(s.graph, s.sched)
    assert dot.startswith('digraph "') and dot.rstrip().endswith("}")


def test_docs_quote_todays_counts():
    """The variants table of docs/kinematics.md (CCMs, depth, buffer stages per ``sqrt``) is what
    ``schedule ik --sqrt S`` prints today."""
    import re
    from pathlib import Path
    text = (Path(__file__).resolve().parents[1] / "docs" / "kinematics.md").read_text()
    robot = load_robot("puma560")
    for sqrt in ("normalised", "centred", "direct"):
        row = re.search(rf'^\| `sqrt="{sqrt}"`[^|]*\|([^|]+)\|([^|]+)\|([^|]+)\|', text, re.M)
        assert row, sqrt
        quoted = [int(c.strip().strip("*")) for c in row.groups()]
        s = schedule_ik(robot, sqrt=sqrt)
        assert quoted == [len(s.graph.ccms), s.graph.depth(), s.sched.buffer_stages], sqrt
