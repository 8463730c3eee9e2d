"""donuts run: the main job. Plan TS1 with faf1 and execute the plan physically (tuned profile).

    donuts run [--scenario ts1] [--modules 10] [--planner faf1] [--profile gear-tuned]
        [--runs runs] [--seed S] [--no-rrd] [--hops K|full] [--max-moves N] [--physics PROFILE]

Writes a fresh folder ``runs/<YYYYmmdd-HHMMSS>-<scenario>-<planner>/`` with ``plan.json`` (schema
donuts-plan/1), ``execution.json`` (donuts-execution/1, rewritten after every move) and
``run.rrd`` (open with ``rerun runs/.../run.rrd``), shows a progress bar on stderr and prints a
short summary. Ctrl-C stops after recording the current move; the files cover the moves done.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import sys
from pathlib import Path

from donuts_core.args import MAX_MODULES, module_count
from donuts_core.errors import DonutsError
from donuts_core.fileio import atomic_write_json, check_writable
from donuts_mj.cli.commands.execute import add_execution_arguments, parse_hops
from donuts_mj.cli.common import parse_sets
from donuts_mj.execution.settings import DEFAULT_PROFILE


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="ts1", help="ts1, ts2, ts3, ts4 or a scenario JSON file")
    p.add_argument(
        "--modules", type=module_count, default=None, help=f"modules for ts1/ts2/ts3/ts4 (2-{MAX_MODULES}; default 10)"
    )
    p.add_argument("--planner", default="faf1", help="planner (donuts plan --help lists them)")
    p.add_argument("--runs", type=Path, default=Path("runs"), help="parent folder of the run folders")
    p.add_argument("--no-rrd", action="store_true", help="do not write run.rrd")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--physics",
        metavar="PROFILE",
        help="astar, faf1*: plan (and re-plan) weighing moves by their predicted success under PROFILE "
        "(as donuts plan --physics); default: every move alike",
    )
    add_execution_arguments(p)
    p.set_defaults(profile=DEFAULT_PROFILE)


def fresh_run_dir(parent: Path, label: str) -> Path:
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = parent / f"{stamp}-{label}"
    path, k = base, 1
    while path.exists():
        k += 1
        path = Path(f"{base}-{k}")
    path.mkdir(parents=True)
    return path


def run(args: argparse.Namespace) -> int:
    from planners.plan import plan_indent, plan_to_json
    from planners.registry import PLANNER_NAMES, get_planner
    from planners.scenarios import make_scenario

    if args.planner not in PLANNER_NAMES:
        raise DonutsError(f"unknown planner {args.planner!r}; choose one of {', '.join(PLANNER_NAMES)}")
    overrides = parse_sets(args.overrides)
    hops = parse_hops(args.hops)
    from donuts_mj.model.params import load_profile

    prof = load_profile(args.profile)  # refuse a bad profile before planning
    if overrides:
        prof.with_overrides(overrides)
    planner_kwargs = {}
    if args.physics is not None:
        from donuts_mj.cli.commands.plan import physics_kwargs

        planner_kwargs = physics_kwargs(args.planner, args.physics)
    from donuts_core.progress import Stage
    from donuts_mj.cli.commands.plan import scenario_label

    with Stage("donuts run", f"setting up scenario {scenario_label(args.scenario, args.modules)}"):
        scenario = make_scenario(args.scenario, args.modules, args.seed)
    check_writable(args.runs, "--runs", folder=True)
    label = f"{Path(args.scenario).stem if args.scenario.endswith('.json') else args.scenario}-{args.planner}"
    folder = fresh_run_dir(args.runs, label)
    with Stage("donuts run", f"planning {scenario.name} with {args.planner}"):
        result = get_planner(args.planner)(scenario, seed=args.seed, **planner_kwargs)
    plan_path = folder / "plan.json"
    with Stage("donuts run", f"writing {plan_path}"):
        doc = plan_to_json(scenario, result)
        atomic_write_json(plan_path, doc, indent=plan_indent(doc))
    print(
        f"planned {scenario.name} with {args.planner}: {len(result.moves)} moves "
        f"({'converged' if result.converged else 'not converged'}) -> {plan_path}",
        file=sys.stderr,
    )
    rrd = None
    if not args.no_rrd:
        try:
            import donuts_mj.recording.rerun_log  # noqa: F401

            rrd = folder / "run.rrd"
        except ImportError as exc:
            print(f"donuts run: warning: no recording ({exc}); run.rrd not written", file=sys.stderr)
    out = folder / "execution.json"
    from donuts_mj.cli.commands.execute import closing_bar
    from donuts_mj.execution.run import MoveProgress, StopFlag, execute_plan, print_summary

    bar = None if args.no_progress else MoveProgress(prog="donuts run")
    with StopFlag() as stop, closing_bar(bar):
        doc = execute_plan(
            plan_path,
            out,
            profile_name=args.profile,
            overrides=overrides,
            rrd=rrd,
            seed=args.seed,
            hops=hops,
            max_retries=args.max_retries,
            max_replans=args.max_replans,
            max_moves=args.max_moves,
            repair_moves=args.repair_moves,
            lookahead=args.lookahead,
            progress=bar,
            stop=stop,
            meta={"run_dir": str(folder)},
            open_loop=args.open_loop,
            avoid_failed=not args.repeat_failed,
            primitive=args.primitive,
            report_name="report",
        )
    print_summary(doc, out)
    print(f"run folder: {folder} (report.md)" + (f"  (view: rerun {rrd})" if rrd else ""))
    if doc["summary"]["status"] == "interrupted":
        print("donuts run: interrupted; the files cover the moves done so far", file=sys.stderr)
        return 130
    return 0
