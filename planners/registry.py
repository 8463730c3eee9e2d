"""Planner registry: CLI names -> planner functions ``f(scenario, seed=..., **params) -> PlanResult``.

Each planner lives in its own module, readable alone; this file only names them. Planner modules
are imported lazily so that a missing or broken one does not break the others.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from .plan import PlanResult
from .scenarios import Scenario

# name -> (module, function, fixed keyword arguments)
_PLANNERS: dict[str, tuple[str, str, dict[str, Any]]] = {
    "oracle": ("planners.oracle", "plan_oracle", {"heuristic": "h1"}),
    "oracle-h0": ("planners.oracle", "plan_oracle", {"heuristic": "h0"}),
    "astar": ("planners.astar_controller", "plan_astar_controller", {}),
    "faf0": ("planners.faf", "plan_faf0", {}),
    "faf1": ("planners.faf", "plan_faf1", {"variant": "stochastic"}),
    "faf1-i": ("planners.faf", "plan_faf1", {"variant": "i"}),
    "faf1-ii": ("planners.faf", "plan_faf1", {"variant": "ii"}),
}

PLANNER_NAMES = tuple(_PLANNERS)


def published_kwargs(name: str) -> dict[str, Any]:
    """Keyword arguments that run planner ``name`` by the paper's rules only (section 5).

    Our additions are switched off: live-lock escapes and the stall stop (:mod:`planners.progress`),
    faf1's clutter recovery and the A* controller's run state budget. The paper-figure studies use
    these so that their numbers reproduce the published planners; the Oracle has no additions.
    """
    from .progress import PUBLISHED

    if name not in _PLANNERS:
        raise KeyError(f"unknown planner {name!r}; choose one of {', '.join(PLANNER_NAMES)}")
    module = _PLANNERS[name][0]
    if module == "planners.astar_controller":
        return {"watch": PUBLISHED, "run_state_budget": None}
    if module == "planners.faf":
        return {"watch": PUBLISHED, "recover": False}
    return {}


def get_planner(name: str) -> Callable[..., PlanResult]:
    if name not in _PLANNERS:
        raise KeyError(f"unknown planner {name!r}; choose one of {', '.join(PLANNER_NAMES)}")
    module, func, fixed = _PLANNERS[name]
    fn = getattr(importlib.import_module(module), func)

    def run(scenario: Scenario, seed: int = 0, **params: Any) -> PlanResult:
        result = fn(scenario, seed=seed, **{**params, **fixed})
        result.planner = name
        return result

    run.__doc__ = fn.__doc__
    return run


def plan(scenario: Scenario, planner: str, seed: int = 0, **params: Any) -> PlanResult:
    """Plan ``scenario`` with the named planner."""
    return get_planner(planner)(scenario, seed=seed, **params)
