"""donuts model: export the compiled MJCF of a collective, to open in MuJoCo's viewer or other tools.

    donuts model (--modules N | --scenario ts1|ts2|ts3|ts4|FILE.json) [--modules N] [--seed S] \
        [--profile P] [--set NAME=VALUE ...] --out model.xml [--force]

``--modules N`` alone builds N modules in the paper's double row (TS1's start layout, no goal);
with ``--scenario`` the scenario's modules, obstacles and goal (``--modules`` then sets N for
ts1/ts2/ts3/ts4). The file is the model the simulator steps (every module, the table, obstacles),
written by ``MjSpec.to_xml`` after a successful compile; view it with
``python -m mujoco.viewer --mjcf model.xml``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from donuts_core.args import MAX_MODEL_MODULES, model_module_count, nonneg_int, profile_name
from donuts_core.errors import DonutsError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default=None, help="ts1, ts2, ts3, ts4 or a scenario JSON file (default: none)")
    p.add_argument(
        "--modules",
        type=model_module_count,
        default=None,
        metavar="N",
        help=f"number of modules (2-{MAX_MODEL_MODULES}, more compiles for minutes): alone, "
        "N modules in a double row; with --scenario ts1|ts2|ts3|ts4, its size (default 10)",
    )
    p.add_argument("--seed", type=nonneg_int, default=0, metavar="S", help="seed of the ts2/ts3/ts4 generator")
    p.add_argument("--profile", type=profile_name, default="nominal", help="nominal | a shipped profile | FILE.toml")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a profile parameter, e.g. friction.table=0.2 (repeatable; default none)",
    )
    p.add_argument("--out", required=True, type=Path, metavar="model.xml", help="MJCF file to write")
    p.add_argument("--force", action="store_true", help="overwrite --out if it exists (default: refuse)")


def run(args: argparse.Namespace) -> int:
    from donuts_core.fileio import atomic_write_text, check_writable
    from donuts_core.progress import Stage
    from donuts_mj.cli.commands.plan import scenario_label
    from donuts_mj.cli.common import parse_sets
    from donuts_mj.model.collective import Layout, build_collective, layout_from_state
    from donuts_mj.model.params import load_profile
    from planners.scenarios import double_row, make_scenario

    if args.scenario is None and args.modules is None:
        raise DonutsError("give --modules N or --scenario ts1|ts2|ts3|ts4|FILE.json")
    check_writable(args.out, "--out", force=bool(args.force))
    profile = load_profile(args.profile)
    sets = parse_sets(args.set)
    if sets:
        profile = profile.with_overrides(sets)
    if args.scenario is None:
        layout = Layout.of(double_row(args.modules))
        what = f"{args.modules} modules in a double row"
    else:
        with Stage("donuts model", f"setting up scenario {scenario_label(args.scenario, args.modules)}"):
            scenario = make_scenario(args.scenario, args.modules, seed=args.seed)
        if scenario.n > MAX_MODEL_MODULES:
            raise DonutsError(
                f"scenario {args.scenario}: {scenario.n} modules is more than the {MAX_MODEL_MODULES} "
                "one MuJoCo model may have"
            )
        layout = layout_from_state(scenario)
        what = f"scenario {scenario.name} ({scenario.n} modules, {len(scenario.obstacles)} obstacles)"
    with Stage("donuts model", f"building and compiling the model of {len(layout.centres_R)} modules"):
        collective = build_collective(layout, profile)
        xml = collective.spec.to_xml()
    atomic_write_text(args.out, xml)
    m = collective.model
    print(
        f"wrote {args.out}: {what}, profile {profile.name}; {m.nbody} bodies, {m.njnt} joints, "
        f"{m.ngeom} geoms; view with: python -m mujoco.viewer --mjcf {args.out}"
    )
    return 0
