"""planners: the grid-free kinematic DONUT world and the planners of Wilson et al. (2020), section 5.

Pure numpy/scipy/shapely: this package never imports MuJoCo.
"""

from .errors import DonutsError, PlanError, ScenarioError
from .plan import SCHEMA, PlanResult, load_plan, plan_to_json
from .registry import PLANNER_NAMES, get_planner, plan
from .scenarios import Scenario, load_scenario, make_scenario, ts1, ts2, ts3
from .world import CCW, CW, Collective, Move

__all__ = [
    "CCW",
    "CW",
    "Collective",
    "DonutsError",
    "Move",
    "PLANNER_NAMES",
    "PlanError",
    "PlanResult",
    "SCHEMA",
    "Scenario",
    "ScenarioError",
    "get_planner",
    "load_plan",
    "load_scenario",
    "make_scenario",
    "plan",
    "plan_to_json",
    "ts1",
    "ts2",
    "ts3",
]
