"""The Oracle planner (paper section 5.1): A* toward the global goal with complete knowledge.

All modules may move; the search stops when a generated state has its COM within 2R of the
goal. Heuristic h1 = N D_COM (default) or h0 = N D_min, both in moves (see planners.astar).
The search gives up after ``state_cap`` states counted in ``cap_on`` units, and then says so. The
default budget is the paper's ~7,000 states counted as *expanded* states (:data:`planners.astar.
ORACLE_CAP_ON`, argued there from the paper's text); ``cap_on="evaluated"`` counts generated
states instead, the other reading.
"""

from __future__ import annotations

from functools import partial

import numpy as np

from .astar import CAP_UNITS, ORACLE_CAP_ON, ORACLE_STATE_CAP, astar, h_com, h_min
from .plan import CONVERGENCE_RADIUS, PlanResult, Trace, effective_branching_factor
from .scenarios import Scenario

HEURISTICS = {"h1": h_com, "h0": h_min}


def plan_oracle(
    scenario: Scenario,
    seed: int = 0,
    heuristic: str = "h1",
    state_cap: int = ORACLE_STATE_CAP,
    convergence_radius: float = CONVERGENCE_RADIUS,
    alpha: float = 0.0,
    cap_on: str = ORACLE_CAP_ON,
) -> PlanResult:
    """Plan ``scenario`` with the Oracle. Deterministic (the seed is recorded, not used)."""
    if heuristic not in HEURISTICS:
        raise ValueError(f"unknown heuristic {heuristic!r}; choose h0 or h1")
    if cap_on not in CAP_UNITS:
        raise ValueError(f"cap_on must be one of {', '.join(CAP_UNITS)}, not {cap_on!r}")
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
        params={
            "heuristic": heuristic,
            "state_cap": state_cap,
            "cap_on": cap_on,
            "convergence_radius": convergence_radius,
            "alpha": alpha,
        },
        seed=seed,
        converged=res.found,
        moves=trace.moves,
        centers=trace.centers,
        evaluated_states=res.evaluated_states,
        effective_branching=b_star,
        gave_up=None if res.found else res.reason,
        stats={"expansions": res.expansions, "max_open": res.max_open, "open_sizes": res.open_sizes},
    )
