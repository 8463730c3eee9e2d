"""The Oracle planner (paper section 5.1): A* toward the global goal with complete knowledge.

All modules may move; the search stops when a generated state has its COM within 2R of the
goal. Heuristic h1 = N D_COM (default) or h0 = N D_min, both in moves (see planners.astar).
The search gives up after ``state_cap`` evaluated states (the paper's ~7,000), and then says so;
``cap_on="expanded"`` counts expanded states instead (the other reading of the paper's text).
"""

from __future__ import annotations

from functools import partial

import numpy as np

from .astar import DEFAULT_STATE_CAP, astar, h_com, h_min
from .plan import CONVERGENCE_RADIUS, PlanResult, Trace, effective_branching_factor
from .scenarios import Scenario

HEURISTICS = {"h1": h_com, "h0": h_min}


def plan_oracle(
    scenario: Scenario,
    seed: int = 0,
    heuristic: str = "h1",
    state_cap: int = DEFAULT_STATE_CAP,
    convergence_radius: float = CONVERGENCE_RADIUS,
    alpha: float = 0.0,
    cap_on: str = "evaluated",
) -> PlanResult:
    """Plan ``scenario`` with the Oracle. Deterministic (the seed is recorded, not used)."""
    if heuristic not in HEURISTICS:
        raise ValueError(f"unknown heuristic {heuristic!r}; choose h0 or h1")
    goal = np.asarray(scenario.goal, dtype=float)
    root = scenario.collective()

    def is_goal(centers: np.ndarray) -> bool:
        return float(np.hypot(*(centers.mean(axis=0) - goal))) <= convergence_radius

    res = astar(root, goal, partial(HEURISTICS[heuristic]), is_goal, alpha=alpha, state_cap=state_cap, cap_on=cap_on)
    trace = Trace(scenario.collective())
    for mv in res.moves:
        trace.step(mv)
    b_star = effective_branching_factor(res.evaluated_states, len(res.moves)) if res.found else None
    return PlanResult(
        planner="oracle" if heuristic == "h1" else "oracle-h0",
        params={"heuristic": heuristic, "state_cap": state_cap, "cap_on": cap_on,
                "convergence_radius": convergence_radius, "alpha": alpha},
        seed=seed,
        converged=res.found,
        moves=trace.moves,
        centers=trace.centers,
        evaluated_states=res.evaluated_states,
        effective_branching=b_star,
        gave_up=None if res.found else res.reason,
        stats={"expansions": res.expansions, "max_open": res.max_open, "open_sizes": res.open_sizes},
    )
