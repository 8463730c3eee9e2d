"""The `donuts plan` command: plan files and the refusal of bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from donuts_mj.cli.main import main
from planners.plan import SCHEMA, load_plan

KEYS = {
    "schema",
    "scenario",
    "planner",
    "params",
    "seed",
    "converged",
    "moves",
    "centers",
    "evaluated_states",
    "effective_branching",
    "moves_per_module",
}


def test_plan_file_schema(tmp_path):
    out = tmp_path / "plan.json"
    assert main(["plan", "--scenario", "ts1", "--planner", "oracle", "--out", str(out)]) == 0  # default budget
    doc = json.loads(out.read_text())
    assert KEYS <= set(doc)
    assert doc["schema"] == SCHEMA and doc["converged"] is True
    assert len(doc["centers"]) == len(doc["moves"]) and len(doc["centers"][0]) == 10
    assert sum(doc["moves_per_module"]) == len(doc["moves"])
    assert set(doc["moves"][0]) == {"module", "pivot", "direction"}
    assert doc["moves"][0]["direction"] in ("cw", "ccw")
    scenario, moves, _ = load_plan(out)  # replays every move, so every move is legal
    assert len(moves) == len(doc["moves"]) and scenario.n == 10


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--scenario", "ts1", "--modules", "1"], "at least 2 modules"),
        (["--scenario", "nope.json"], "cannot read scenario"),
        (["--scenario", "ts1", "--state-cap", "0"], "state-cap"),
        (["--scenario", "ts1", "--C", "0.7"], "does not apply"),
    ],
)
def test_bad_arguments_exit_nonzero_without_output(tmp_path, capsys, argv, words):
    out = tmp_path / "plan.json"
    rc = main(["plan", *argv, "--planner", "oracle", "--out", str(out)])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0]
    assert not out.exists()


def test_console_script_runs(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"modules": [[0, 0], [0.3, 0]], "goal": [5, 5]}))
    out = tmp_path / "plan.json"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "donuts_mj.cli.main",
            "plan",
            "--scenario",
            str(bad),
            "--planner",
            "oracle",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "overlap" in proc.stderr and not out.exists()


def test_tampered_plan_refused(tmp_path):
    from planners.errors import PlanError

    out = tmp_path / "plan.json"
    main(["plan", "--scenario", "ts1", "--planner", "oracle", "--state-cap", "200", "--out", str(out)])
    doc = json.loads(out.read_text())
    doc["schema"] = "donuts-plan/99"
    (tmp_path / "s.json").write_text(json.dumps(doc))
    with pytest.raises(PlanError, match="unknown plan schema"):
        load_plan(tmp_path / "s.json")
    doc["schema"] = SCHEMA
    doc["moves"].insert(0, {"module": 4, "pivot": 0, "direction": "cw"})  # 4 does not touch 0
    (tmp_path / "m.json").write_text(json.dumps(doc))
    with pytest.raises(PlanError, match="move 0 .* illegal"):
        load_plan(tmp_path / "m.json")


def test_unwritable_output_is_one_line_error(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    rc = main(["plan", "--scenario", "ts1", "--planner", "faf1", "--out", str(blocker / "plan.json")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "error" in err[0]


def test_oracle_budget_unit_reaches_the_plan(tmp_path):
    out = tmp_path / "plan.json"
    assert main(["plan", "--scenario", "ts1", "--planner", "oracle", "--cap-on", "evaluated", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["params"]["cap_on"] == "evaluated" and doc["params"]["state_cap"] == 7000
    assert doc["converged"] is False and doc["gave_up"].startswith("state cap: 7000 evaluated")
    bad = tmp_path / "bad.json"
    assert main(["plan", "--scenario", "ts1", "--planner", "faf1", "--cap-on", "expanded", "--out", str(bad)]) == 2
    assert not bad.exists()


@pytest.mark.parametrize("planner", ["oracle", "astar", "faf0", "faf1", "faf1-ii"])
def test_plan_params_replan_the_same_plan(tmp_path, planner):
    """The executor re-plans with a plan file's ``params``: they must be accepted as they are written
    (the watch settings as a JSON object) and give the same plan."""
    from planners.registry import get_planner
    from planners.scenarios import ts2

    sc = ts2(6, 2)
    fn = get_planner(planner)
    small = {"oracle": {"state_cap": 200}, "astar": {"state_cap": 300, "max_moves": 30}}.get(planner, {"max_moves": 40})
    first = fn(sc, seed=3, **small)
    params = json.loads(json.dumps(first.params))
    again = fn(sc, seed=3, **params)
    assert again.moves == first.moves and again.params == first.params
