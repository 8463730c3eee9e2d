"""donuts plan: plan a scenario with one of the paper's planners and write a plan JSON.

    donuts plan --scenario ts1|ts2|ts3|ts4|FILE.json [--modules N] [--seed S] \
        --planner oracle|oracle-h0|astar|faf0|faf1|faf1-i|faf1-ii [planner options] \
        [--physics PROFILE] --out plan.json [--force]

The plan file is the contract with the physics executor (schema in docs/plan_schema.md). Nothing is
written when the input is bad or the run is interrupted.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from donuts_core.args import (
    MAX_MODULES,
    module_count,
    move_count,
    nonneg_float,
    nonneg_int,
    positive_float,
    state_cap,
)
from donuts_core.errors import DonutsError
from donuts_core.fileio import atomic_write_json, check_writable
from donuts_core.progress import Stage
from planners.plan import plan_indent, plan_to_json
from planners.registry import PLANNER_NAMES, get_planner
from planners.scenarios import make_scenario

# planner option -> (planners that take it, keyword)
_OPTIONS = {
    "state_cap": ({"oracle", "oracle-h0", "astar"}, "state_cap"),
    "cap_on": ({"oracle", "oracle-h0", "astar"}, "cap_on"),
    "C": ({"astar"}, "C"),
    "alpha": ({"oracle", "oracle-h0", "astar"}, "alpha"),
    "convergence_radius": (set(PLANNER_NAMES), "convergence_radius"),
    "light_noise": ({"astar", "faf0", "faf1", "faf1-i", "faf1-ii"}, "light_noise"),
    "max_moves": ({"astar", "faf0", "faf1", "faf1-i", "faf1-ii"}, "max_moves"),
    "physics": ({"astar", "faf1", "faf1-i", "faf1-ii"}, "physics"),
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--scenario", required=True, help="ts1, ts2, ts3, ts4 (clutter, density 0.05) or a scenario JSON file"
    )
    p.add_argument(
        "--modules",
        type=module_count,
        default=None,
        help=f"number of modules for ts1/ts2/ts3/ts4 (2-{MAX_MODULES}; beyond some thousands the planners run "
        "to their 30 s time limit, the Oracle for days; default 10)",
    )
    p.add_argument("--seed", type=nonneg_int, default=0, help="seed of the scenario generator and the planner")
    p.add_argument("--planner", required=True, choices=PLANNER_NAMES, help="which planner")
    p.add_argument("--out", required=True, type=Path, help="plan JSON to write")
    p.add_argument("--force", action="store_true", help="overwrite --out if it exists (default: refuse)")
    g = p.add_argument_group("planner options (each applies to the planners named; default: the planner's own)")
    g.add_argument(
        "--state-cap",
        dest="state_cap",
        type=state_cap,
        help="oracle, astar: state budget of one search, in --cap-on units (default 7000)",
    )
    g.add_argument(
        "--cap-on",
        dest="cap_on",
        choices=("evaluated", "expanded"),
        help="oracle, astar: what --state-cap counts (default oracle: expanded, astar: evaluated per call)",
    )
    g.add_argument("--C", dest="C", type=nonneg_float, help="astar: h2 = C N D_COM scaling (default 0.7)")
    g.add_argument("--alpha", type=nonneg_float, help="oracle, astar: redundancy penalty alpha of Eq. 4-5 (default 0)")
    g.add_argument(
        "--convergence-radius",
        dest="convergence_radius",
        type=positive_float,
        help="COM distance to the goal that counts as converged, R units (default 2; the controller's variant: 4)",
    )
    g.add_argument(
        "--light-noise",
        dest="light_noise",
        type=nonneg_float,
        help="on-board planners: std of Gaussian noise on light readings, relative (default 0)",
    )
    g.add_argument(
        "--max-moves",
        dest="max_moves",
        type=move_count,
        help="on-board planners: give up after this many moves (default: the planner's budget)",
    )
    g.add_argument(
        "--physics",
        metavar="PROFILE",
        help="astar, faf1*: weigh moves by their predicted physical success under PROFILE (its "
        "move-success table, planners/data/move_success_PROFILE.csv; docs/executor.md); default: "
        "every move alike, the paper's planners",
    )


def scenario_label(scenario: str, modules: int | None) -> str:
    """How a stage names the scenario being set up: ``ts2 (10000 modules)`` or the file."""
    return f"{scenario} ({modules or 10} modules)" if not str(scenario).endswith(".json") else str(scenario)


def _planner_kwargs(args: argparse.Namespace) -> dict:
    kwargs = {}
    for name, (allowed, key) in _OPTIONS.items():
        value = getattr(args, name)
        if value is None:
            continue
        if args.planner not in allowed:
            raise DonutsError(f"--{name.replace('_', '-')} does not apply to planner {args.planner}")
        kwargs[key] = value  # the ranges are checked by the argument types
    return kwargs


def physics_table(profile: str):
    """The move-success table of ``--physics PROFILE``: an unknown profile or one without a table
    is one line (DonutsError)."""
    from donuts_mj.model.params import load_profile
    from planners.move_success import load_table

    load_profile(profile)  # unknown profile: "unknown profile ...; available: ..."
    return load_table(profile)  # no table for it: one line naming the tables there are


def physics_kwargs(planner: str, profile: str) -> dict:
    """``--physics PROFILE`` for ``planner`` as planner keyword arguments (``donuts run`` too)."""
    if planner not in _OPTIONS["physics"][0]:
        raise DonutsError(f"--physics does not apply to planner {planner}")
    return {"physics": physics_table(profile)}


def run(args: argparse.Namespace) -> int:
    kwargs = _planner_kwargs(args)
    if "physics" in kwargs:
        kwargs["physics"] = physics_table(kwargs["physics"])
    check_writable(args.out, "--out", force=bool(args.force))
    with Stage("donuts plan", f"setting up scenario {scenario_label(args.scenario, args.modules)}"):
        scenario = make_scenario(args.scenario, args.modules, args.seed)
    planner = get_planner(args.planner)
    t0 = time.monotonic()
    with Stage("donuts plan", f"planning {scenario.name} with {args.planner}"):
        result = planner(scenario, seed=args.seed, **kwargs)
    wall = time.monotonic() - t0
    result.stats["wall_time_s"] = round(wall, 4)
    with Stage("donuts plan", f"writing {args.out}"):  # 10000 modules: 8 s
        doc = plan_to_json(scenario, result)
        atomic_write_json(args.out, doc, indent=plan_indent(doc))
    status = "converged" if result.converged else f"did not converge ({result.gave_up})"
    print(
        f"{args.planner} on {scenario.name}: {len(result.moves)} moves, {status}, "
        f"final COM distance {doc['final_com_distance_R']:.2f} R, {wall:.2f} s -> {args.out}"
    )  # on stdout, as every command's summary
    return 0
