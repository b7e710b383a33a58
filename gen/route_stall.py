"""Stall detection for nextpnr's router2: when its negotiation rounds stop bringing the overused wires down.

router2 routes every net, then re-routes the nets on overused wires round after round with a rising
price on congestion, printing one line per round::

    Info:     iter=7 wires=652232 overused=25093 overuse=26178 archfail=NA

A design that routes brings the overused wires down by a large factor per round until a few remain,
which may then oscillate for several rounds at small counts before reaching 0 (the IK pipelines:
22,556 / 11,317 / 5,460 / ... / 6 / 1 / 1 / 1 / 1 / 1 / 1 / 0).  A placement too congested to route
levels off at thousands of overused wires and keeps negotiating for hours (the dataflow
inverse-dynamics pipeline: 53,856 / 40,319 / 32,756 / 28,638 / 26,383 / 25,182 / 25,093 / 25,866 /
...).  :class:`RouteStall` tells the two apart: a round *progresses* when its count is a new minimum
below :data:`PROGRESS_RATIO` times the best so far; the route has *stalled* when ``patience`` rounds in
a row did not progress while the best count is still above :data:`FLOOR` wires.
"""

import re

from robocordic.hdl.errors import RobocordicError

__all__ = ["RouteStall", "RipupLoop", "round_overused", "round_tmgfail", "check_patience",
           "DEFAULT_PATIENCE", "PROGRESS_RATIO", "FLOOR", "MAX_PATIENCE", "RIPUP_PATIENCE",
           "RIPUP_FLOOR"]

#: Rounds in a row without progress that make a stall (the dataflow pipeline's rounds level off at
#: round 6 and are cut at round 10; the IK pipelines' rounds progress every round while above FLOOR).
DEFAULT_PATIENCE = 4

#: A round progresses when its overused wires fall below this fraction of the best round so far.
PROGRESS_RATIO = 0.98

#: While the best round has at most this many overused wires the route is never declared stalled: the
#: last rounds of a converging route oscillate at small counts.
FLOOR = 100

#: Largest ``patience`` accepted (0 turns the detection off).
MAX_PATIENCE = 1000

#: Rounds in a row of a route within RIPUP_FLOOR overused wires of legal whose arcs still fail the
#: clock that make a timing-driven rip-up loop (the IK seeds' routes that converged had at most 6
#: such rounds in a row; the loops ran for hundreds).
RIPUP_PATIENCE = 20

#: Overused wires up to which a rip-up round counts towards a loop (the loops' last overused wires
#: come and go between 0 and 2).
RIPUP_FLOOR = 10

_ROUND = re.compile(r"^Info:\s+iter=(\d+)\s+wires=\d+\s+overused=(\d+)\s")
_TMGFAIL = re.compile(r"^Info:\s+iter=(\d+)\s+wires=\d+\s+overused=(\d+)\s.*\btmgfail=(\d+)\s")


def round_overused(line):
    """``(round, overused wires)`` of a router2 round line of nextpnr's log, else None."""
    match = _ROUND.match(line)
    return (int(match.group(1)), int(match.group(2))) if match else None


def round_tmgfail(line):
    """``(round, overused wires, failing arcs)`` of a router2 round line with timing-driven
    rip-up (``tmgfail=N``), else None."""
    match = _TMGFAIL.match(line)
    return tuple(int(g) for g in match.groups()) if match else None


def check_patience(patience):
    """``patience`` checked: None gives :data:`DEFAULT_PATIENCE`; 0 (never stop) up to
    :data:`MAX_PATIENCE` rounds; :class:`RobocordicError` naming ``--route-patience`` otherwise."""
    if patience is None:
        return DEFAULT_PATIENCE
    if isinstance(patience, bool) or not isinstance(patience, int) or not 0 <= patience <= MAX_PATIENCE:
        raise RobocordicError(f"--route-patience must be an integer in 0..{MAX_PATIENCE} rounds (0: never "
                              f"stop router2), not {patience!r}")
    return patience


class RouteStall:
    """Follows router2's rounds and says when the route has stalled.

    Parameters
    ----------
    patience : int, optional
        Rounds in a row without progress that make a stall (default :data:`DEFAULT_PATIENCE`; 0: the
        route never stalls).
    ratio : float
        A round progresses when its count is below ``ratio`` times the best so far.
    floor : int
        No stall while the best count is at most ``floor`` wires.

    Attributes
    ----------
    rounds : list of int
        Overused wires of each round seen, in order.
    stalled : bool
        The route has stalled (stays True once set).
    """

    def __init__(self, patience=None, *, ratio=PROGRESS_RATIO, floor=FLOOR):
        self.patience = check_patience(patience)
        if not 0.0 < ratio <= 1.0:
            raise RobocordicError(f"ratio must be in (0, 1], not {ratio!r}")
        self.ratio, self.floor = ratio, floor
        self.rounds = []
        self.stalled = False
        self._best = None
        self._idle = 0

    @property
    def best(self):
        """The fewest overused wires of any round so far (None before the first)."""
        return self._best

    def add(self, overused):
        """One round's overused wires; returns :attr:`stalled`."""
        self.rounds.append(overused)
        if self._best is None or overused < self.ratio * self._best:
            self._best, self._idle = overused, 0
        else:
            self._best = min(self._best, overused)
            self._idle += 1
        if self.patience and self._idle >= self.patience and self._best > self.floor:
            self.stalled = True
        return self.stalled

    def feed(self, line):
        """One line of nextpnr's log (router2 rounds counted, others ignored); returns :attr:`stalled`."""
        parsed = round_overused(line)
        if parsed is not None:
            self.add(parsed[1])
        return self.stalled

    def to_json(self):
        """``{"rounds": [...], "patience": P, "best": B}`` for the report."""
        return {"rounds": list(self.rounds), "patience": self.patience, "best": self._best}


class RipupLoop:
    """Follows router2's rounds with timing-driven rip-up (nextpnr ``--tmg-ripup``) and says when
    they loop.

    With the rip-up router2 goes on re-routing while any arc fails the clock constraint, up to
    round 1500 (nextpnr 0.11's ``router2.cc``), one round a second or more on the IK pipelines: a
    placement whose slowest paths cannot meet the clock keeps a legal route busy for 25 to 35
    minutes (``tmgfail=5`` for 716 rounds).  The loop is ``patience`` rounds in a row with failing
    arcs and at most :data:`RIPUP_FLOOR` overused wires.

    Parameters
    ----------
    patience : int
        Rounds in a row that make a loop (default :data:`RIPUP_PATIENCE`, at least 1).

    Attributes
    ----------
    rounds : int
        Rip-up rounds seen.
    looping : bool
        The rounds loop (stays True once set).
    tmgfail : int or None
        The last round's failing arcs.
    """

    def __init__(self, patience=RIPUP_PATIENCE):
        if isinstance(patience, bool) or not isinstance(patience, int) or patience < 1:
            raise RobocordicError(f"patience must be a positive number of rounds, not {patience!r}")
        self.patience = patience
        self.rounds, self.looping, self.tmgfail = 0, False, None
        self._failing = 0

    def add(self, overused, tmgfail):
        """One round's overused wires and failing arcs; returns :attr:`looping`."""
        self.rounds += 1
        self.tmgfail = tmgfail
        self._failing = self._failing + 1 if overused <= RIPUP_FLOOR and tmgfail > 0 else 0
        if self._failing >= self.patience:
            self.looping = True
        return self.looping

    def feed(self, line):
        """One line of nextpnr's log (rip-up rounds counted, others ignored); returns :attr:`looping`."""
        parsed = round_tmgfail(line)
        if parsed is not None:
            self.add(parsed[1], parsed[2])
        return self.looping

    def to_json(self):
        """``{"rounds": N, "patience": P, "tmgfail": F}`` for the report."""
        return {"rounds": self.rounds, "patience": self.patience, "tmgfail": self.tmgfail}
