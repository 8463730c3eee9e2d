"""Physics-aware planning: the neighbourhood class of a planned move and its measured success rate.

Not in the paper (issue 15, section 2). The paper's planners (sections 5.1-5.3) count every move
as one, whatever its surroundings; physically a 30-degree move (paper Eq. 2) realised by the
gear-like primitive succeeds more or less often depending on what holds the mover and the pivot.
This module is the planners' side of that knowledge, kinematic only (no MuJoCo):

* :func:`move_class`: the *neighbourhood class* of a move in a :class:`~planners.world.Collective`
  (:class:`MoveClass`: bonds of the mover, bonds of the pivot, contacts at the arrival site,
  direction), small enough that the classes plans meet get 25-30 physical trials each (44 occur;
  11 rare ones have fewer moves in the pool and are predicted with their mirror or the pool);
* :class:`SuccessTable`: per class, the trials, successes and 95 % Wilson interval measured by
  ``python -m experiments.move_success`` through the executor's own single-move physics, shipped
  as ``planners/data/move_success_<profile>.csv`` (:func:`load_table`; README there);
* the planners' use of it: the A* step cost :func:`expected_attempts` (``planners.astar.astar``'s
  ``step_cost``) and faf1's choice between its CW and CCW sequences (:class:`LegWeigher`, used by
  ``planners.faf.shorter`` / ``choose``).

Why the expected number of attempts 1/p as the A* step cost, not -log p: the executor retries a
move whose mover stayed at its start, so a move of success probability p costs on average 1/p
physical attempts (geometric distribution), each with the time and charges of a move; the cost
stays in the unit of the paper's heuristics (moves, h2 = C * 4 N D_COM / botDiam), and every p = 1
gives cost 1, today's A*. -log p measures the probability that a whole plan runs without a single
failure; for p near 1 it is near 0, so it would have to be added to the move count with a weight
that has no physical meaning, and it ignores that a failed attempt is usually retried.
"""

from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from importlib import resources

from .errors import PlanError
from .world import Collective, Move, direction_name

MOVER_CAP: int = 3
"""Mover bond counts of 3 or more are one class (property 2 leaves at most 3 trailing neighbours)."""
PIVOT_CAP: int = 4
"""Pivot bond counts of 4 or more are one class."""
ARRIVAL_CAP: int = 3
"""Arrival contact counts of 3 or more are one class."""

MIN_TRIALS: int = 20
"""A class with fewer trials than this is predicted together with its mirror class, or by the
table's pooled rate (:meth:`SuccessTable.class_success`)."""

P_FLOOR: float = 0.05
"""Predicted success probabilities are clipped to at least this, so that no move costs more than
20 expected attempts (a measured 0/20 does not make a move impossible, and an A* search with
infinite edge costs could find no plan at all)."""

SKIP_BELOW: float = 0.5
"""faf1 with physics: a leg whose first move is predicted to succeed less often than this is
replaced by the other direction's leg when that one's first move is predicted at least this."""

TABLE_COLUMNS = (
    "class",
    "mover_bonds",
    "pivot_bonds",
    "arrival_contacts",
    "direction",
    "trials",
    "successes",
    "rate",
    "ci95_low",
    "ci95_high",
)
POOLED = "all"
"""The ``class`` value of the table row pooling every trial."""

_PROFILE_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")


@dataclass(frozen=True, order=True)
class MoveClass:
    """The neighbourhood class of a planned move (see :func:`move_class`)."""

    mover_bonds: int
    pivot_bonds: int
    arrival_contacts: int
    direction: str  # "cw" or "ccw"

    @property
    def label(self) -> str:
        """``m<mover>-p<pivot>-a<arrival>-<direction>``, e.g. ``m1-p2-a2-ccw`` (the top bin is ``N+``
        in words only: ``m3`` means 3 or more)."""
        return f"m{self.mover_bonds}-p{self.pivot_bonds}-a{self.arrival_contacts}-{self.direction}"

    @staticmethod
    def parse(label: str) -> MoveClass:
        m = re.fullmatch(r"m(\d+)-p(\d+)-a(\d+)-(cw|ccw)", label)
        if m is None:
            raise PlanError(f"not a move class label: {label!r} (expected e.g. m1-p2-a2-ccw)")
        return MoveClass(int(m.group(1)), int(m.group(2)), int(m.group(3)), m.group(4))


def move_class(col: Collective, move: Move) -> MoveClass:
    """The neighbourhood class of ``move`` in ``col``, from the kinematic state alone.

    * ``mover_bonds``: distinct modules touching the mover before the move (its pivot included;
      each touching pair is bonded in the executor), capped at :data:`MOVER_CAP`;
    * ``pivot_bonds``: distinct modules touching the pivot (the mover included): what holds the
      pivot still while the mover rolls on it, capped at :data:`PIVOT_CAP`;
    * ``arrival_contacts``: distinct modules the mover touches at its arrival site (paper Eq. 2's
      new centre; the pivot included), capped at :data:`ARRIVAL_CAP`: a mover arriving next to a
      third module meets its ring and magnets;
    * ``direction``: ``"cw"`` or ``"ccw"``. The executor mirrors the CCW schedule for a CW move and
      the DONUT is mirror-symmetric, so the physics should not prefer a direction; the field is kept
      so that the table measures it (``experiments.move_success`` tests it).

    Raises ValueError when the mover does not touch the pivot (the move is not a move of ``col``).
    The move need not be legal otherwise (the class is what it would meet).
    """
    m, p = move.module, move.pivot
    if col.pivot_connector(m, p) is None:
        raise ValueError(f"module {m} does not touch pivot {p}")
    arrival = col.after(move, check=False).neighbours(m)
    return MoveClass(
        min(len(col.neighbours(m)), MOVER_CAP),
        min(len(col.neighbours(p)), PIVOT_CAP),
        min(len(arrival), ARRIVAL_CAP),
        direction_name(move.direction),
    )


def all_classes() -> list[MoveClass]:
    """Every class :func:`move_class` can return (many never occur: a lone mover cannot arrive
    among three modules without a pivot that has several bonds, and so on)."""
    return [
        MoveClass(a, b, c, d)
        for a in range(1, MOVER_CAP + 1)
        for b in range(1, PIVOT_CAP + 1)
        for c in range(1, ARRIVAL_CAP + 1)
        for d in ("cw", "ccw")
    ]


@dataclass(frozen=True)
class ClassRate:
    """Trials and successes of one class, the rate and its 95 % Wilson interval."""

    trials: int
    successes: int
    ci95_low: float
    ci95_high: float

    @property
    def rate(self) -> float:
        return self.successes / self.trials if self.trials else math.nan


@dataclass(frozen=True)
class SuccessTable:
    """Measured per-class success of one profile's moves (one attempt, the executor's test).

    ``rates``: class -> :class:`ClassRate`; ``pooled``: every trial together. :meth:`class_success`
    says what a class with fewer than ``min_trials`` trials (or none) is predicted by.
    """

    profile: str
    rates: Mapping[MoveClass, ClassRate]
    pooled: ClassRate
    min_trials: int = MIN_TRIALS

    def class_success(self, cls: MoveClass) -> float:
        """Predicted success probability of a move of class ``cls`` (not clipped): the class's rate
        when it has ``min_trials`` trials; else the rate of the class and its mirror (the other
        direction) together when they have (the physics is mirror-symmetric, docs/executor.md);
        else the pooled rate of every trial."""
        r = self.rates.get(cls)
        if r is not None and r.trials >= self.min_trials:
            return r.rate
        mirror = self.rates.get(replace(cls, direction="ccw" if cls.direction == "cw" else "cw"))
        both = [x for x in (r, mirror) if x is not None]
        n = sum(x.trials for x in both)
        if n >= self.min_trials:
            return sum(x.successes for x in both) / n
        return self.pooled.rate

    def success(self, col: Collective, move: Move) -> float:
        """Predicted success probability of ``move`` in ``col``."""
        return self.class_success(move_class(col, move))

    def step_cost(self) -> Callable[[Collective, Move], float]:
        """The A* step cost: expected attempts of a move (:func:`expected_attempts`)."""
        return lambda col, move: expected_attempts(self.success(col, move))


def expected_attempts(p: float) -> float:
    """Expected physical attempts of a move of success probability ``p`` (1/p, p >= :data:`P_FLOOR`)."""
    return 1.0 / max(float(p), P_FLOOR)


def table_from_rows(profile: str, rows: Sequence[Mapping[str, str]], min_trials: int = MIN_TRIALS) -> SuccessTable:
    """A table from CSV rows (:data:`TABLE_COLUMNS`; one row ``class = all``)."""
    rates: dict[MoveClass, ClassRate] = {}
    pooled = None
    try:
        for row in rows:
            rate = ClassRate(int(row["trials"]), int(row["successes"]), float(row["ci95_low"]), float(row["ci95_high"]))
            if not 0 <= rate.successes <= rate.trials:
                raise ValueError(f"successes {rate.successes} of {rate.trials} trials")
            if row["class"] == POOLED:
                pooled = rate
            else:
                rates[MoveClass.parse(row["class"])] = rate
    except (KeyError, ValueError) as exc:
        raise PlanError(f"move-success table of profile {profile!r} is malformed: {exc}") from None
    if pooled is None or pooled.trials == 0:
        raise PlanError(f"move-success table of profile {profile!r} has no pooled row ('{POOLED}') with trials")
    return SuccessTable(profile, rates, pooled, min_trials)


def available_tables() -> list[str]:
    """Profiles with a shipped table (``planners/data/move_success_<profile>.csv``)."""
    folder = resources.files("planners").joinpath("data")
    return sorted(
        p.name[len("move_success_") : -len(".csv")]
        for p in folder.iterdir()
        if p.name.startswith("move_success_") and p.name.endswith(".csv")
    )


def load_table(profile: str) -> SuccessTable:
    """The shipped table of ``profile``; one-line :class:`PlanError` when there is none."""
    name = str(profile)
    res = resources.files("planners").joinpath("data").joinpath(f"move_success_{name}.csv")
    if not _PROFILE_NAME.match(name) or not res.is_file():
        have = ", ".join(available_tables()) or "none"
        raise PlanError(
            f"no move-success table for profile {name!r} (tables: {have}); make one with "
            f"python -m experiments.move_success --profile {name}"
        )
    rows = list(csv.DictReader(io.StringIO(res.read_text(encoding="utf-8"))))
    return table_from_rows(name, rows)


def as_table(physics: str | SuccessTable | None) -> SuccessTable | None:
    """A planner's ``physics`` argument: a profile name (its shipped table), a table, or None."""
    if physics is None or isinstance(physics, SuccessTable):
        return physics
    return load_table(physics)


# ------------------------------------------------------------------------------- faf1
@dataclass
class LegWeigher:
    """faf1's step 4 with physics, for one mover in one configuration.

    The paper takes the shorter of the CW and CCW perimeter sequences (fewest moves to the closest
    approach). With a table, "shorter" becomes "fewer expected attempts": the sum of 1/p over the
    sequence's moves up to its closest approach, p predicted from each move's class in the state
    the mover would be in (the rest of the collective held still, as the projection does). With
    every p equal this orders the sequences exactly as the paper. ``planners.faf.shorter`` ranks by
    (obstructed, untenable, closest approach, expected attempts, moves); ``planners.faf.choose``
    then replaces a leg whose first move is predicted below :data:`SKIP_BELOW` by the other
    direction's, when that one's first move is predicted at least that.
    """

    table: SuccessTable
    col: Collective
    mover: int
    skip_below: float = SKIP_BELOW
    _cache: dict[int, list[float]] = field(default_factory=dict)

    def successes(self, proj) -> list[float]:  # proj: planners.perimeter.Projection
        """Predicted success of each projected move up to the closest approach (``best_step``)."""
        key = id(proj)
        if key not in self._cache:
            c = self.col.copy()
            out: list[float] = []
            for pivot in proj.pivots[: proj.best_step]:
                mv = Move(self.mover, int(pivot), proj.direction)
                if c.pivot_connector(self.mover, mv.pivot) is None:  # the projection left the lattice
                    out.append(self.table.pooled.rate)
                    continue
                out.append(self.table.success(c, mv))
                c.apply(mv, check=False)
            self._cache[key] = out
        return self._cache[key]

    def expected(self, proj) -> float:
        """Expected attempts of the sequence up to its closest approach."""
        return float(sum(expected_attempts(p) for p in self.successes(proj)))

    def rank_key(self, proj, key: tuple) -> tuple:
        """``planners.faf.shorter``'s sort key with the expected attempts before the move count."""
        obstructed, untenable, dist, steps = key
        return (obstructed, untenable, dist, round(self.expected(proj), 9), steps)

    def first_success(self, proj) -> float:
        s = self.successes(proj)
        return s[0] if s else 1.0

    def avoid_bad_first(self, win, other):
        """``win``, or ``other`` (a tenable sequence of the other direction) when ``win``'s first move
        is predicted below ``skip_below`` and ``other``'s is not."""
        if other is None or other.untenable or other.best_step <= 0:
            return win
        if self.first_success(win) < self.skip_below <= self.first_success(other):
            return other
        return win


__all__ = [
    "ClassRate",
    "LegWeigher",
    "MoveClass",
    "SuccessTable",
    "all_classes",
    "as_table",
    "available_tables",
    "expected_attempts",
    "load_table",
    "move_class",
    "table_from_rows",
]
