"""router2's stall detection (robocordic.gen.route_stall) on round sequences from real nextpnr logs."""

import pytest

from robocordic.gen.route_stall import (DEFAULT_PATIENCE, FLOOR, MAX_PATIENCE, RIPUP_FLOOR, RIPUP_PATIENCE,
                                        RipupLoop, RouteStall, check_patience, round_overused,
                                        round_tmgfail)
from robocordic.hdl.errors import RobocordicError

# Overused wires per router2 round of placed designs (nextpnr.log, ``grep "iter=.*overused"``).
# The IK pipelines: each routed (the last round 0).
IK_DIGIT_P46_SEED5 = [22556, 11317, 5460, 2511, 1242, 603, 299, 187, 105, 81, 35, 18, 10, 7, 6, 1, 1, 1,
                      1, 1, 1, 0]
IK_UNROLLED = [66472, 36227, 19750, 10756, 6213, 3649, 2166, 1346, 786, 484, 313, 201, 125, 84, 76, 50,
               36, 23, 21, 14, 10, 6, 3, 4, 2, 2, 2, 2, 2] + [1] * 16 + [0]
IK_DIGIT_P36_SEED3 = [24598, 13065, 6510, 3054, 1383, 730, 403, 218, 149, 89, 54, 35, 26, 19, 17, 12, 7,
                      5, 3, 2, 2, 1, 1, 1, 3] + [1] * 28 + [0]
IK_SERIAL = [30852, 17646, 9220, 4682, 2300, 1255, 736, 467, 299, 187, 132, 97, 74, 45, 30, 22, 22, 13,
             11, 6, 4, 2, 2, 1, 1, 1, 1, 1, 1, 1, 0]
# The dataflow inverse-dynamics pipeline (24 multipliers, 26-bit words, static placement, seed 2):
# the eight rounds of its log, then the plateau continued (router2 kept negotiating for hours).
DATAFLOW = [53856, 40319, 32756, 28638, 26383, 25182, 25093, 25866, 25400, 25300, 25250, 25200]
# The same pipeline with one cycle more (HeAP placement): six logged rounds, the plateau continued.
DATAFLOW_HEAP = [60680, 49235, 43598, 41238, 40905, 41455, 41000, 40950, 40990, 40900]


def _stall_round(rounds, patience=None, **kw):
    """The round (1-based) at which the detector declares a stall, or None."""
    det = RouteStall(patience, **kw)
    for k, n in enumerate(rounds):
        if det.add(n):
            return k + 1
    return None


@pytest.mark.parametrize("rounds", [IK_DIGIT_P46_SEED5, IK_UNROLLED, IK_DIGIT_P36_SEED3, IK_SERIAL])
def test_converging_routes_never_stall(rounds):
    """The IK pipelines' rounds: never cut, with the default patience and with half of it (a margin:
    above the floor every round is a new minimum by far more than 2 %)."""
    assert _stall_round(rounds) is None
    assert _stall_round(rounds, patience=DEFAULT_PATIENCE // 2) is None


def test_dataflow_plateau_stalls_at_the_right_round():
    """Round 6 (25,182) is the last new minimum below 0.98x the best: rounds 7 (25,093: lower, but by
    0.4 %), 8, 9, ... do not progress; the default patience of 4 stops after round 10."""
    assert DEFAULT_PATIENCE == 4
    assert _stall_round(DATAFLOW) == 10
    assert _stall_round(DATAFLOW, patience=2) == 8
    # round 4 (41,238) is its last progress: round 5's 40,905 is only 0.8 % lower
    assert _stall_round(DATAFLOW_HEAP) == 8
    det = RouteStall()
    for n in DATAFLOW[:10]:
        det.add(n)
    assert det.stalled and det.best == 25093
    assert det.to_json() == {"rounds": DATAFLOW[:10], "patience": 4, "best": 25093}
    assert det.add(1000) and det.stalled           # (stays stalled)


def test_small_count_oscillation_and_slow_progress_do_not_stall():
    """Oscillation at or below the floor never stops the route, however long; above it a route that
    keeps finding new minima 3 % lower is not cut either; patience 0 never stops."""
    assert _stall_round([5000, 900, 300, 120, 100] + [100, 80, 100, 90, 100] * 20) is None
    assert _stall_round([5000, 2000] + [1, 3, 2, 1] * 30 + [0]) is None
    assert _stall_round([40000 * 0.97 ** k for k in range(100)]) is None
    assert _stall_round(DATAFLOW, patience=0) is None
    # above the floor the same oscillation is a stall: patience rounds after its last new minimum
    assert _stall_round([5000, 900, 300, 150] + [160, 155, 150, 158] * 5) == 8
    assert _stall_round([5000, 150, 160], floor=FLOOR, patience=1) == 3


def test_round_lines_parsed_others_ignored():
    line = "Info:     iter=7 wires=652232 overused=25093 overuse=26178 archfail=NA\n"
    assert round_overused(line) == (7, 25093)
    assert round_overused("Info:     iter=22 wires=460723 overused=0 overuse=0 archfail=0") == (22, 0)
    for other in ("Info: iter=513 steplen=1.794991 a=258.885529 penalty=[15.44]",    # static placer
                  "Info:   at iteration #5: temp = 0.000000, timing cost = 1543, wirelen = 297851",
                  "Info: Running router2...", ""):
        assert round_overused(other) is None
    det = RouteStall(2)
    lines = [f"Info:     iter={k + 1} wires=600000 overused={n} overuse={n} archfail=NA\n"
             for k, n in enumerate(DATAFLOW)]
    fed = [det.feed(ln) for ln in ["Info: Running router2...\n"] + lines]
    assert fed.index(True) == 8 and det.rounds == DATAFLOW        # (round 8 after one other line)


def test_patience_checked():
    assert check_patience(None) == DEFAULT_PATIENCE
    assert check_patience(0) == 0 and check_patience(MAX_PATIENCE) == MAX_PATIENCE
    for bad in (-1, MAX_PATIENCE + 1, 2.5, "3", True):
        with pytest.raises(ValueError, match=rf"--route-patience must be an integer in 0\.\.{MAX_PATIENCE}"):
            check_patience(bad)
    with pytest.raises(ValueError, match="ratio"):
        RouteStall(ratio=1.5)


# Rip-up rounds (overused wires, failing arcs) of the shared digit IK pipeline (period 46):
# default flow, seed 3 (routed, 153.7 MHz; its last ten rounds at 1 wire, no failing arc) ...
RIPUP_CONVERGES = [(24440, 6), (12492, 0), (6589, 3), (3183, 0), (1687, 0), (943, 0), (513, 0), (328, 0),
                   (200, 0), (131, 11), (77, 0), (46, 0), (40, 0), (35, 0), (33, 0), (25, 0), (19, 0),
                   (11, 0), (9, 0), (4, 0)] + [(1, 0)] * 10 + [(0, 0)]
# ... and a seed whose slowest paths cannot meet the clock: the last wires come and go, six arcs
# keep failing (the log went on like this to round 184)
RIPUP_LOOPS = [(24024, 87), (12339, 133), (6397, 100), (2947, 67), (1352, 26), (688, 11), (356, 26),
               (225, 17), (130, 57), (83, 37), (57, 57), (45, 6), (28, 173), (37, 19), (21, 70), (17, 6),
               (8, 68), (14, 6), (4, 6), (1, 6), (2, 6), (2, 6), (1, 6), (1, 6), (1, 6), (2, 6), (1, 6),
               (1, 6), (1, 6), (1, 6), (1, 6), (1, 6), (1, 6), (1, 6), (0, 6), (2, 6), (2, 6), (2, 6),
               (2, 6), (2, 6), (2, 6), (2, 6), (0, 6), (0, 6), (0, 6)]


def _loop_round(rounds, patience=RIPUP_PATIENCE):
    det = RipupLoop(patience)
    for k, (overused, tmgfail) in enumerate(rounds):
        if det.add(overused, tmgfail):
            return k + 1
    return None


def test_ripup_loop_only_where_failing_arcs_stay():
    """A converging rip-up route never loops (its failing arcs all come with more than
    RIPUP_FLOOR overused wires: not even a patience of 1 declares it); the looping one is
    declared RIPUP_PATIENCE rounds after its failing arcs stay with RIPUP_FLOOR overused wires or
    fewer (round 18 on), and a shorter patience declares it sooner."""
    assert _loop_round(RIPUP_CONVERGES) is None and _loop_round(RIPUP_CONVERGES, 1) is None
    first = next(k for k, (o, t) in enumerate(RIPUP_LOOPS) if o <= RIPUP_FLOOR and t > 0
                 and all(t2 > 0 and o2 <= RIPUP_FLOOR for o2, t2 in RIPUP_LOOPS[k:]))
    assert first == 18
    assert _loop_round(RIPUP_LOOPS) == first + RIPUP_PATIENCE
    assert _loop_round(RIPUP_LOOPS, 5) == first + 5
    # (round 17's 8 wires and 68 arcs start no run: round 18 has 14 wires)
    assert RipupLoop().feed("Info:     iter=3 wires=5 overused=0 overuse=0 tmgfail=4 archfail=NA") is False
    assert round_tmgfail("Info:     iter=7 wires=600 overused=2 overuse=2 tmgfail=6 archfail=NA") == (7, 2, 6)
    assert round_tmgfail("Info:     iter=7 wires=600 overused=2 overuse=2 archfail=NA") is None
    with pytest.raises(RobocordicError, match="patience"):
        RipupLoop(0)
