"""Planner registry: CLI names -> planner functions ``f(scenario, seed=..., **params) -> PlanResult``.

Each planner lives in its own module, readable alone; this file only names them. Planner modules
are imported lazily so that a missing or broken one does not break the others.
"""

from __future__ import annotations

import importlib
from typing import Any, Callable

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
