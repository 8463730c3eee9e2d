"""Plans: what a planner returns, and the plan file, the contract with the physics executor.

Plan file (JSON), schema ``donuts-plan/1`` (documented in docs/plan_schema.md)::

    {"schema": "donuts-plan/1",
     "scenario": {"name", "modules": [[x, y], ...], "goal": [x, y], "obstacles": [...]},
     "planner": "faf1", "params": {...}, "seed": 0,
     "converged": true, "gave_up": null | "reason",
     "moves": [{"module": i, "pivot": j, "direction": "cw" | "ccw"}, ...],
     "centers": [[[x, y], ...] per move],      # module centres after each move
     "evaluated_states": int | null, "effective_branching": float | null,
     "moves_per_module": [int, ...], "final_com_distance_R": float, "stats": {...}}
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import PlanError, ScenarioError
from .geometry import R
from .scenarios import Scenario, scenario_from_json
from .world import Collective, Move

SCHEMA = "donuts-plan/1"
CONVERGENCE_RADIUS: float = 2 * R
"""The paper's convergence test (section 5.1): the collective's COM within 2R of the goal."""


def com_distance(col: Collective, goal: np.ndarray) -> float:
    return float(np.hypot(*(col.com() - goal)))


def converged(col: Collective, goal: np.ndarray, radius: float = CONVERGENCE_RADIUS) -> bool:
    return com_distance(col, goal) <= radius


@dataclass
class PlanResult:
    """A planner's output: the moves, the state after each, and how the search went."""

    planner: str
    params: dict[str, Any]
    seed: int
    converged: bool
    moves: list[Move] = field(default_factory=list)
    centers: list[np.ndarray] = field(default_factory=list)
    evaluated_states: int | None = None
    effective_branching: float | None = None
    gave_up: str | None = None
    stats: dict[str, Any] = field(default_factory=dict)
    timing: dict[str, float] = field(default_factory=dict)
    """Wall times of the run (``wall_s``, ``escape_max_s``, ...): machine-dependent, so kept out of
    ``stats`` and of the plan file, which stay deterministic per seed."""

    def moves_per_module(self, n: int) -> list[int]:
        counts = np.zeros(n, dtype=int)
        for mv in self.moves:
            counts[mv.module] += 1
        return counts.tolist()


class Trace:
    """Applies moves to a collective and records them (used by every planner)."""

    def __init__(self, col: Collective):
        self.col = col
        self.moves: list[Move] = []
        self.centers: list[np.ndarray] = []

    def step(self, move: Move) -> None:
        self.col.apply(move)
        self.moves.append(move)
        self.centers.append(self.col.centers.copy())


def effective_branching_factor(n_states: int, depth: int) -> float | None:
    """b* solving 1 + b + b^2 + ... + b^depth = n_states (paper section 5.1).

    ``depth`` is the number of moves of the solution (the original counts the root too, SPEC 6.8;
    we follow the paper's definition).
    """
    if depth <= 0 or n_states <= depth + 1:
        return 1.0 if depth > 0 and n_states == depth + 1 else None
    from scipy.optimize import brentq

    def total(b: float) -> float:
        return sum(b**k for k in range(depth + 1)) - n_states

    # b^depth < n_states bounds the root from above and keeps b**k finite.
    upper = float(n_states) ** (1.0 / depth) + 1e-9
    return float(brentq(total, 1.0, upper, xtol=1e-12))


#: A plan with more module centres than this (modules x moves) is written on one line
#: (:func:`plan_indent`): indented, 10 000 modules and 150 moves took minutes to write.
INDENT_MAX_CENTRES = 200_000


def plan_indent(doc: dict[str, Any]) -> int | None:
    """The JSON indent to write plan ``doc`` with: 1, or None (one line) for a large plan."""
    n = len(doc.get("scenario", {}).get("modules", []))
    return 1 if n * (len(doc.get("moves", [])) + 1) <= INDENT_MAX_CENTRES else None


def plan_to_json(scenario: Scenario, result: PlanResult) -> dict[str, Any]:
    if result.moves and len(result.centers) == len(result.moves):  # the planner kept the states
        final = float(np.hypot(*(np.asarray(result.centers[-1]).mean(axis=0) - scenario.goal)))
    else:  # replay (10 000 modules: 7 s of rebuilding the collective and its obstacle field)
        col = scenario.collective()
        for mv in result.moves:
            col.apply(mv, check=False)
        final = com_distance(col, scenario.goal)
    ebf = result.effective_branching
    return {
        "schema": SCHEMA,
        "scenario": scenario.to_json(),
        "planner": result.planner,
        "params": result.params,
        "seed": int(result.seed),
        "converged": bool(result.converged),
        "gave_up": result.gave_up,
        "moves": [mv.to_json() for mv in result.moves],
        "centers": [np.round(c, 6).tolist() for c in result.centers],
        "evaluated_states": result.evaluated_states,
        "effective_branching": None if ebf is None or not math.isfinite(ebf) else round(ebf, 6),
        "moves_per_module": result.moves_per_module(scenario.n),
        "final_com_distance_R": round(final, 6),
        "stats": result.stats,
    }


def load_plan(path: str | Path, check_moves: bool = True) -> tuple[Scenario, list[Move], dict[str, Any]]:
    """Read a plan file; refuse a malformed plan, an unknown schema or an illegal move (PlanError)."""
    path = Path(path)
    try:
        obj = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise PlanError(f"cannot read plan {path}: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise PlanError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    except UnicodeDecodeError as exc:  # a binary file (a recording given as the plan)
        raise PlanError(f"{path}: not a text file (byte {exc.start} is not UTF-8)") from None
    return parse_plan(obj, str(path), check_moves)


def parse_plan(obj: Any, source: str = "plan", check_moves: bool = True) -> tuple[Scenario, list[Move], dict[str, Any]]:
    if not isinstance(obj, dict):
        raise PlanError(f"{source}: a plan must be a JSON object")
    schema = obj.get("schema")
    if schema != SCHEMA:
        raise PlanError(f"{source}: unknown plan schema {schema!r} (expected {SCHEMA!r})")
    for key in ("scenario", "moves"):
        if key not in obj:
            raise PlanError(f"{source}: missing {key!r}")
    _check_header(obj, source)
    try:
        scenario = scenario_from_json(obj["scenario"], f"{source}: scenario")
    except ScenarioError as exc:  # names the source already
        raise PlanError(str(exc)) from None
    try:
        scenario.validate()
    except ScenarioError as exc:  # a NaN, an overlap, a split collective: name the file too
        raise PlanError(f"{source}: scenario: {exc}") from None
    if not isinstance(obj["moves"], list):
        raise PlanError(f"{source}: 'moves' must be a list")
    moves: list[Move] = []
    for i, raw in enumerate(obj["moves"]):
        if isinstance(raw, dict) and any(k in raw and not _is_id(raw[k]) for k in ("module", "pivot")):
            raise PlanError(f"{source}: move {i} is malformed (module and pivot must be integer ids)")
        try:
            mv = Move.from_json(raw)
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise PlanError(f"{source}: move {i} is malformed ({exc})") from None
        for role, k in (("module", mv.module), ("pivot", mv.pivot)):
            if not 0 <= k < scenario.n:
                raise PlanError(
                    f"{source}: move {i} {mv.to_json()} is illegal: {role} {k} is not a module id (0..{scenario.n - 1})"
                )
        if mv.module == mv.pivot:
            raise PlanError(
                f"{source}: move {i} {mv.to_json()} is illegal: module {mv.module} cannot pivot about itself"
            )
        moves.append(mv)
    stored = obj.get("centers") is not None
    replayed = []
    if check_moves or stored:
        col = scenario.collective()
        for i, mv in enumerate(moves):
            if check_moves:
                reason = col.block_reason(mv)
                if reason is not None:
                    raise PlanError(f"{source}: move {i} {mv.to_json()} is illegal: {reason}")
            col.apply(mv, check=False)
            replayed.append(col.centers.copy())
    centers = _stored_centers(obj, len(moves), scenario.n, source)
    if centers is not None:
        for i, state in enumerate(replayed):
            err = float(np.max(np.abs(state - centers[i])))
            if not err <= CENTERS_TOLERANCE_R:
                raise PlanError(
                    f"{source}: 'centers' after move {i} contradict the moves (off by {err:.3g} R): "
                    "the file was edited or is corrupt"
                )
    return scenario, moves, obj


def _check_header(obj: dict[str, Any], source: str) -> None:
    """The fields a reader (the executor, when it re-plans) takes from a plan: of their types."""
    if "planner" in obj and not isinstance(obj["planner"], str):
        raise PlanError(f"{source}: 'planner' must be a planner name, got {obj['planner']!r}")
    if not isinstance(obj.get("params", {}), dict):
        raise PlanError(f"{source}: 'params' must be an object of the planner's parameters")
    seed = obj.get("seed", 0)
    if not _is_id(seed) or seed < 0:
        raise PlanError(f"{source}: 'seed' must be an integer >= 0, got {seed!r}")
    radius = obj.get("params", {}).get("convergence_radius", CONVERGENCE_RADIUS)
    if isinstance(radius, bool) or not isinstance(radius, (int, float)) or not 0 < radius < math.inf:
        raise PlanError(f"{source}: params.convergence_radius must be a positive number, got {radius!r}")


def _is_id(value: Any) -> bool:
    """An integer module id as JSON can write it (``3`` or ``3.0``; not ``true``, ``3.5`` or ``"3"``)."""
    if isinstance(value, bool):
        return False
    return isinstance(value, int) or (isinstance(value, float) and value.is_integer())


#: How far (R) a plan's stored module centres may lie from the replayed moves: they are written
#: rounded to 6 decimals, so anything beyond rounding means the file does not match its moves.
CENTERS_TOLERANCE_R = 1e-4


def _stored_centers(obj: dict[str, Any], n_moves: int, n_modules: int, source: str) -> np.ndarray | None:
    """The plan's ``centers`` (module centres after each move) as an array, or None if absent."""
    raw = obj.get("centers")
    if raw is None:
        return None
    bad = PlanError(f"{source}: 'centers' must be a list of [x, y] lists per move")
    if not isinstance(raw, list):  # numpy would take true, 3 or 2.5 as a 0-d array
        raise bad
    try:
        arr = np.asarray(raw, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise bad from None
    if len(raw) == 0 and n_moves == 0:
        return None
    if arr.shape != (n_moves, n_modules, 2):
        raise PlanError(
            f"{source}: 'centers' must hold {n_modules} [x, y] centres after each of the {n_moves} "
            f"moves, got shape {list(arr.shape)}"
        )
    return arr
