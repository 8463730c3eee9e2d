"""The command-line contract (issue 11): bad input gets one line naming the problem, exit status 2,
no traceback and no output file; a run whose trials raise exits 1 with its results kept; outputs
are checked before the work; --help shows every default; --resume names the setting that differs.

Every command runs in-process through ``donuts_mj.cli.main.main``. Where a case is about argument
handling only, the expensive part (the Monte Carlo, the executor's physics, the tuner) is replaced
by a stand-in, so that the whole file takes seconds.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import re
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import donuts_mj
from donuts_core.args import FLOAT_TYPES, INT_TYPES, ArgumentParser, DefaultsHelpFormatter
from donuts_core.errors import DonutsError
from donuts_mj.cli.main import COMMANDS, command_parser, main

REPO = Path(__file__).resolve().parents[1]
NOT_EXPERIMENTS = ("__init__", "common", "planner_study")
"""Modules of experiments/ that are no study: shared code (planner_study: ts2_livelock, ts4_clutter)."""
EXPERIMENTS = sorted(p.stem for p in (REPO / "experiments").glob("*.py") if p.stem not in NOT_EXPERIMENTS)
#: Examples per property test (DONUTS_PROPERTY_EXAMPLES=500 for a longer hunt).
PROPERTY = settings(
    max_examples=int(os.environ.get("DONUTS_PROPERTY_EXAMPLES", "25")),
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


# ------------------------------------------------------------------------------------------ fixtures
def _plan_doc(modules: int = 4) -> dict:
    from planners.plan import plan_to_json
    from planners.registry import get_planner
    from planners.scenarios import make_scenario

    sc = make_scenario("ts1", modules, 0)
    return plan_to_json(sc, get_planner("faf1")(sc, seed=0, max_moves=6))


@pytest.fixture(scope="module")
def plan_doc() -> dict:
    return _plan_doc()


def _make_files(root: Path, plan_doc: dict) -> dict[str, Path]:
    """A valid plan, a plan whose centres contradict its moves, one with a self-pivot, an empty
    profile, a folder, a plain file (as a parent that is not a folder) and a binary file."""
    f = {
        "dir": root / "adir",
        "file": root / "afile",
        "plan": root / "plan.json",
        "empty": root / "empty.toml",
        "centers": root / "centers.json",
        "self": root / "self.json",
        "out": root / "out.json",
        "badlaw": root / "badlaw.toml",
        "xml": root / "model.xml",
        "binary": root / "binary.json",
    }
    f["dir"].mkdir()
    f["file"].write_text("not a folder")
    f["plan"].write_text(json.dumps(plan_doc))
    f["empty"].write_text("")
    nominal = (REPO / "models" / "profiles" / "nominal.toml").read_text()
    f["badlaw"].write_text(re.sub(r'^law = \{ value = "\w+"', 'law = { value = "magic"', nominal, flags=re.M))
    assert f["badlaw"].read_text() != nominal
    f["xml"].write_text("<mujoco/>")  # a user's file
    f["binary"].write_bytes(b"\x83\xba\xff RRF2 not text")  # a recording given as a plan, a profile
    bad = json.loads(json.dumps(plan_doc))
    bad["centers"][1][0] = [bad["centers"][1][0][0] + 0.5, bad["centers"][1][0][1]]
    f["centers"].write_text(json.dumps(bad))
    bad = json.loads(json.dumps(plan_doc))
    bad["moves"][0]["pivot"] = bad["moves"][0]["module"]
    f["self"].write_text(json.dumps(bad))
    return f


@pytest.fixture
def files(tmp_path, plan_doc):
    return _make_files(tmp_path, plan_doc)


class _Stop(Exception):
    pass


@pytest.fixture
def no_work(monkeypatch):
    """Stand-ins for the expensive parts; ``calls`` counts how often the work was reached."""
    import donuts_mj.primitives.montecarlo as mc
    from donuts_mj.calibrate import bench
    from donuts_mj.execution import executor
    from donuts_mj.primitives import tune

    calls: list[str] = []

    def bench_run(out_dir, quick, settings=None, options=None, command=""):
        calls.append("bench")
        raise _Stop  # the argument handling passed; the search itself is not this file's business

    def monte_carlo(params, trials, seed, out_dir, **kw):
        calls.append("primitive")
        rows = [{"trial": k, "seed": k, "outcome": "success"} for k in range(trials)]
        return rows, mc.summarise(rows)

    def run(self, progress=None):
        calls.append("execute")
        self.status = "done"
        return self.document()

    def run_tune(out_dir, **kw):
        calls.append("tune")
        p = tune.decode([1.5, 0.3, 0.3, 1.0, 1.0, 1.0])
        ev = {"params": p, "success_rate": 1.0, "successes": 1, "trials": 1, "score": -1.0, "errors": 0}
        return tune.TuneResult([1.5], p, 1.0, [ev], 0)

    monkeypatch.setattr(mc, "monte_carlo", monte_carlo)
    monkeypatch.setattr(executor.Executor, "run", run)
    monkeypatch.setattr(tune, "run_tune", run_tune)
    monkeypatch.setattr(bench, "run", bench_run)
    return calls


def _error_lines(err: str) -> list[str]:
    """stderr without the lines of a long step (donuts_core.progress.Stage; in a log they may come
    before the error when a refusal took longer than STAGE_AFTER_S, e.g. on a loaded machine)."""
    from donuts_core.progress import STAGE_LINE

    return [line for line in err.strip().splitlines() if not STAGE_LINE.match(line)]


def _contract(capsys, rc: int, outputs: list[Path], words: str | None = None) -> str:
    """rc 0 or 2; on 2 exactly one line on stderr naming the problem, and no output file."""
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert rc in (0, 2), err
    if rc == 2:
        lines = _error_lines(err)
        assert len(lines) == 1 and "error" in lines[0], err
        if words is not None:
            assert words in lines[0], lines[0]
        for p in outputs:
            assert not Path(p).exists(), f"{p} was written although the input was refused"
    return err


# ------------------------------------------------------------------------------------- part 4: help
def test_version():
    assert main(["--version"]) == 0


def test_version_prints_the_package_version(capsys):
    main(["--version"])
    assert capsys.readouterr().out.strip() == f"donuts {donuts_mj.__version__}"


def _experiment_parser(name: str, monkeypatch) -> ArgumentParser:
    """The parser an experiment builds, captured at parse_args (the study itself never runs)."""
    captured = []

    def capture(self, args=None, namespace=None):
        captured.append(self)
        raise _Stop

    monkeypatch.setattr(ArgumentParser, "parse_args", capture)
    module = importlib.import_module(f"experiments.{name}")
    if hasattr(module, "main"):
        entry = module.main
    else:  # calibrate_magnet / calibrate_charges
        from experiments.common import calibrate_command

        def entry(argv):
            return calibrate_command(name.removeprefix("calibrate_"), argv)

    with pytest.raises(_Stop):
        entry(["--help"])  # a plain argparse parser would print help and exit instead: not captured
    return captured[0]


def _option_problems(parser: ArgumentParser) -> list[str]:
    problems = []
    assert parser.formatter_class is DefaultsHelpFormatter
    fmt = parser._get_formatter()
    for a in parser._actions:
        opt = "/".join(a.option_strings) or a.dest
        if a.type is float:
            problems.append(f"{opt}: type {a.type.__name__} (use donuts_core.args types)")
        if isinstance(a.default, float) and a.type not in FLOAT_TYPES:
            problems.append(f"{opt}: a float option without a finite_float type")
        if not a.option_strings or a.nargs == 0 or a.required or a.dest in ("help", "version"):
            continue
        if not a.help or "default" not in fmt._get_help_string(a).lower():
            problems.append(f"{opt}: --help shows no default")
    return problems


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_command_option_is_typed_and_shows_its_default(name):
    assert _option_problems(command_parser(name)) == []


@pytest.mark.parametrize("name", EXPERIMENTS)
def test_every_experiment_option_is_typed_and_shows_its_default(name, monkeypatch):
    parser = _experiment_parser(name, monkeypatch)
    assert _option_problems(parser) == []
    out = [a for a in parser._actions if "--out" in a.option_strings]
    if out:  # the one convention: out/<module name>
        assert out[0].default == Path("out") / name


def test_calibrates_one_line_help_names_every_calibration():
    from donuts_mj.calibrate import NAMES

    assert [n for n in NAMES if n not in COMMANDS["calibrate"][1]] == []  # issue 34: bench was missing


_KINDS_LISTED = re.compile(r"ts1\W{1,2}ts2\W{1,2}ts3(\W{1,2}ts4)?")


def _scenario_lists_without_ts4(text: str) -> list[str]:
    return [m.group(0) for m in _KINDS_LISTED.finditer(text) if not m.group(1)]


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_scenario_list_in_the_help_names_ts4(name):
    """A list of the generated scenarios names all of them (SCENARIO_KINDS; issue 34)."""
    from planners.scenarios import SCENARIO_KINDS

    assert SCENARIO_KINDS == ("ts1", "ts2", "ts3", "ts4")
    helps = " ".join(a.help or "" for a in command_parser(name)._actions)
    assert _scenario_lists_without_ts4(helps) == []


def test_every_scenario_list_in_the_readme_names_ts4():
    assert _scenario_lists_without_ts4((REPO / "README.md").read_text()) == []


# --------------------------------------------------------------------------- part 3: one clear line
BAD = [
    # NaN / inf / out-of-range numbers on the command line
    (["plan", "--scenario", "ts1", "--planner", "astar", "--C", "nan", "--out", "{out}"], "--C"),
    (["plan", "--scenario", "ts1", "--planner", "astar", "--C", "inf", "--out", "{out}"], "--C"),
    (
        ["plan", "--scenario", "ts1", "--planner", "faf1", "--convergence-radius", "nan", "--out", "{out}"],
        "--convergence-radius",
    ),
    (["plan", "--scenario", "ts1", "--planner", "faf1", "--light-noise", "inf", "--out", "{out}"], "--light-noise"),
    (["plan", "--scenario", "ts1", "--planner", "oracle", "--alpha", "-1", "--out", "{out}"], "--alpha"),
    (["primitive", "gear", "--load", "nan", "--out", "{out}"], "--load"),
    (["primitive", "gear", "--trials", "0", "--out", "{out}"], "--trials"),
    (["primitive", "gear", "--time-scale", "1e300", "--out", "{out}"], "--time-scale"),
    (["primitive", "gear", "--workers", "100000", "--out", "{out}"], "--workers"),
    # profile overrides, validated exactly as a profile file
    (["primitive", "gear", "--set", "sep.pull_at_contact_N=inf", "--out", "{out}"], "sep.pull_at_contact_N"),
    (["primitive", "gear", "--set", "sep.pull_at_contact_N=1e308", "--out", "{out}"], "sep.pull_at_contact_N"),
    # issue 34: 1e308 kg ran every trial into a blow-up
    (
        ["primitive", "gear", "--set", "mass.module_without_battery_kg=1e308", "--out", "{out}"],
        "mass.module_without_battery_kg",
    ),
    (["primitive", "gear", "--set", "mass.battery_size_m=3", "--out", "{out}"], "mass.battery_size_m"),
    (["primitive", "gear", "--profile", "{empty}", "--out", "{out}"], "empty"),
    (["execute", "{plan}", "--set", "sep.nope=1", "--out", "{out}"], "sep.nope"),
    (["execute", "{plan}", "--set", "sep.pull_at_contact_N=nan", "--out", "{out}"], "sep.pull_at_contact_N"),
    (["execute", "{plan}", "--profile", "{empty}", "--out", "{out}"], "empty"),
    (["execute", "{plan}", "--max-retries", "-1", "--out", "{out}"], "--max-retries"),
    (["execute", "{plan}", "--max-replans", "-2", "--out", "{out}"], "--max-replans"),
    (["execute", "{plan}", "--hops", "-1", "--out", "{out}"], "--hops"),
    # plans
    (["execute", "{centers}", "--out", "{out}"], "contradict"),
    (["execute", "{self}", "--out", "{out}"], "cannot pivot about itself"),
    # outputs: a directory where a file goes, a file where a folder goes, a parent that is a file
    (["execute", "{plan}", "--rrd", "{dir}", "--out", "{out}"], "--rrd"),
    (["execute", "{plan}", "--video", "{dir}", "--out", "{out}"], "--video"),
    (["execute", "{plan}", "--out", "{file}/execution.json"], "afile/execution.json"),
    (["execute", "{plan}", "--out", "{file}"], "--force"),  # an earlier execution log is kept
    (["primitive", "gear", "--rrd", "{dir}", "--out", "{out}"], "--rrd"),
    (["primitive", "gear", "--out", "{dir}"], "is a directory"),
    (["primitive", "gear", "--out", "{file}/r.json"], "afile/r.json"),
    (["primitive", "gear", "--resume"], "--resume needs --out"),
    (["plan", "--scenario", "ts1", "--planner", "faf1", "--out", "{file}/plan.json"], "afile/plan.json"),
    (["tune", "--out", "{file}"], "--out"),
    (["tune", "--trials", "0", "--out", "{dir}/t"], "--trials"),
    (["tune", "--install", "../evil", "--out", "{dir}/t"], "--install"),
    (["calibrate", "magnet", "--out", "{file}"], "--out"),
    (["model", "--modules", "0", "--out", "{out}"], "--modules"),
    (["plan", "--scenario", "ts2", "--modules", "100001", "--planner", "faf1", "--out", "{out}"], "--modules"),
    (["run", "--set", "sep.nope=1", "--runs", "{dir}/runs"], "sep.nope"),
    # the FEM table law: text fields law / mounting, validated as the numbers are
    (["primitive", "gear", "--set", "sep.law=magic", "--out", "{out}"], "sep.law"),
    (["primitive", "gear", "--set", "sep.mounting=sideways", "--out", "{out}"], "sep.mounting"),
    (["primitive", "gear", "--profile", "{badlaw}", "--out", "{out}"], "sep.law"),
    (["execute", "{plan}", "--set", "sep.law=magic", "--out", "{out}"], "sep.law"),
    (["primitive", "gear", "--set", "geometry.feet=5", "--out", "{out}"], "geometry.feet"),
    (["primitive", "gear", "--set", "geometry.feet=nan", "--out", "{out}"], "geometry.feet"),
    # primitive --trace
    (["primitive", "gear", "--trace", "{dir}", "--out", "{out}"], "--trace"),
    (["primitive", "gear", "--trace", "{out}", "--out", "{out}"], "same file"),
    (["primitive", "gear", "--trace", "{file}/t.csv", "--out", "{out}"], "afile/t.csv"),
    # execute / run --primitive
    (["execute", "{plan}", "--primitive", "roll", "--out", "{out}"], "--primitive"),
    (["run", "--primitive", "spin", "--runs", "{dir}/runs"], "--primitive"),
    # an output onto the plan itself (found by the every-option test: the plan was replaced)
    (["execute", "{plan}", "--rrd", "{plan}", "--out", "{out}"], "--rrd names the plan file"),
    (["execute", "{plan}", "--video", "{plan}", "--out", "{out}"], "--video names the plan file"),
    # execute's run report beside --out
    (["execute", "{plan}", "--out", "{dir}/x.json", "--rrd", "{dir}/x_report.md"], "same file"),
    # donuts model
    (["model", "--modules", "4", "--set", "sep.law=magic", "--out", "{out}"], "sep.law"),
    (["model", "--modules", "4", "--out", "{xml}"], "--force"),
    (["model", "--modules", "4", "--out", "{dir}"], "is a directory"),
    # donuts calibrate bench
    (["calibrate", "bench", "--trials", "0", "--out", "{dir}/c"], "--trials"),
    (["calibrate", "bench", "--batch", "nan", "--out", "{dir}/c"], "--batch"),
    (["calibrate", "bench", "--generations", "-1", "--out", "{dir}/c"], "--generations"),
    (["calibrate", "bench", "--confirm-trials", "1.5", "--out", "{dir}/c"], "--confirm-trials"),
    (["calibrate", "bench", "--seed", "-3", "--out", "{dir}/c"], "--seed"),
    (["calibrate", "bench", "--profile", "{empty}", "--out", "{dir}/c"], "empty"),
    (["calibrate", "bench", "--profile", "{badlaw}", "--out", "{dir}/c"], "sep.law"),
    (["calibrate", "bench", "--space", "{empty}", "--out", "{dir}/c"], "search space"),
    (["calibrate", "bench", "--space", "{dir}/none.toml", "--out", "{dir}/c"], "none.toml"),
    (["calibrate", "bench", "--force", "--out", "{dir}/c"], "--force"),
    (["calibrate", "bench", "--out", "{file}"], "--out"),
    (["calibrate", "magnet", "--trials", "3", "--out", "{dir}/c"], "calibrate bench"),
    (["magnetics", "--out", "{file}"], "--out"),
    # issue 34: no silent overwrite, no silent new folder, messages that do not mislead
    (["plan", "--scenario", "ts1", "--planner", "faf1", "--out", "{xml}"], "--force"),
    (["plan", "--scenario", "ts1", "--planner", "faf1", "--out", "{dir}/nope/plan.json"], "does not exist"),
    (["primitive", "gear", "--out", "{dir}/nope/r.json"], "does not exist"),
    (["primitive", "gear", "--rrd", "{dir}/nope/r.rrd", "--out", "{out}"], "does not exist"),
    (["primitive", "gear", "--trace", "{dir}/nope/t.csv", "--out", "{out}"], "does not exist"),
    (["execute", "{plan}", "--rrd", "{dir}/nope/x.rrd", "--out", "{out}"], "does not exist"),
    (["execute", "{plan}", "--out", "{dir}/nope/x.json"], "does not exist"),
    (["execute", "{plan}", "--out", "{dir}", "--force"], "is a directory"),
    (["model", "--modules", "4", "--out", "{dir}/nope/m.xml"], "does not exist"),
    (["model", "--modules", "4", "--profile", "", "--out", "{out}"], "--profile"),
    (["primitive", "gear", "--profile", " ", "--out", "{out}"], "--profile"),
    (["execute", "{plan}", "--profile", "", "--out", "{out}"], "--profile"),
    (["model", "--modules", "1", "--out", "{out}"], "at least 2 modules"),
    (["plan", "--scenario", "ts2", "--modules", "100000", "--planner", "faf1", "--out", "{out}"], "--modules"),
    (["model", "--modules", "100000", "--out", "{out}"], "--modules"),
    # a product of bounded counts beyond one sweep's bound (issue 34: sat silent setting up 6e10 trials)
    (["tune", "--popsize", "100000", "--trials", "100000", "--out", "{dir}/t"], "--popsize 100000 x 6 parameters"),
    (["tune", "--refine", "{plan}", "--top", "1000", "--trials", "1000", "--out", "{dir}/t"], "--top 1000 x"),
    (["calibrate", "bench", "--batch", "1000", "--trials", "1000", "--out", "{dir}/c"], "--batch 1000 x"),
    (["calibrate", "bench", "--confirm", "1000", "--confirm-trials", "101", "--out", "{dir}/c"], "at most 100000"),
    # a binary file where a text input goes (found by the every-option test): one line, not a traceback
    (["execute", "{binary}", "--out", "{out}"], "binary.json: not a text file"),
    (["plan", "--scenario", "{binary}", "--planner", "faf1", "--out", "{out}"], "binary.json: not a text file"),
    (["model", "--modules", "4", "--profile", "{binary}", "--out", "{out}"], "not a text file"),
    (["primitive", "gear", "--profile", "{binary}", "--out", "{out}"], "not a text file"),
    (["calibrate", "bench", "--space", "{binary}", "--out", "{dir}/c"], "not a text file"),
    (["tune", "--refine", "{binary}", "--out", "{dir}/t"], "--refine"),
]


@pytest.mark.parametrize("argv, words", BAD, ids=[" ".join(a[:4]) for a, _ in BAD])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(argv, words, files, no_work, capsys):
    argv = [a.format(**files) for a in argv]
    before = sorted(p.name for p in files["dir"].iterdir())
    rc = main(argv)
    _contract(capsys, rc, [files["out"]], words)
    assert rc == 2 and no_work == [], "refused only after the work started"
    assert sorted(p.name for p in files["dir"].iterdir()) == before


EXPERIMENT_BAD = [
    (["primitive_targets", "--set", "sep.nope=1", "--out", "{dir}/pt"], "sep.nope"),
    (["primitive_targets", "--set", "geometry.feet=5", "--out", "{dir}/pt"], "geometry.feet"),
    (["primitive_targets", "--set", "sep.law=magic", "--out", "{dir}/pt"], "sep.law"),
    (["primitive_targets", "--set", "friction.table", "--out", "{dir}/pt"], "--set expects NAME=VALUE"),
    (["primitive_targets", "--trials", "nan", "--out", "{dir}/pt"], "--trials"),
    (["primitive_targets", "--out", "{file}"], "--out"),
    (["magnetics_verify", "--out", "{file}"], "--out"),
    (["fig10a_c_sweep", "--C", "nan", "--out", "{dir}/f"], "--C"),
    (["fig10a_c_sweep", "--configs", "0", "--out", "{dir}/f"], "--configs"),
    (["bench_validation", "--profile", "{empty}", "--out", "{dir}/bv"], "empty"),
    (["bench_validation", "--trials", "0", "--out", "{dir}/bv"], "--trials"),
    (["law_mechanism", "--trials", "-1", "--out", "{dir}/lm"], "--trials"),
]


@pytest.mark.parametrize("argv, words", EXPERIMENT_BAD, ids=[" ".join(a[:3]) for a, _ in EXPERIMENT_BAD])
def test_bad_experiment_input_is_one_line_exit_2_and_writes_nothing(argv, words, files, no_work, capsys):
    from experiments.common import run_main

    module = importlib.import_module(f"experiments.{argv[0]}")
    rest = [a.format(**files) for a in argv[1:]]
    before = sorted(p.name for p in files["dir"].iterdir())

    def entry():
        try:
            return module.main(rest)
        except SystemExit as exc:  # argparse's one-line usage error
            return exc.code

    rc = run_main(entry)
    _contract(capsys, rc, [], words)
    assert rc == 2 and no_work == []
    assert sorted(p.name for p in files["dir"].iterdir()) == before


def test_write_errors_name_the_users_path_not_the_temp_file(tmp_path, monkeypatch, capsys):
    import tempfile as tf

    from donuts_core.fileio import atomic_write_json

    def denied(*a, **kw):
        raise PermissionError(13, "Permission denied", str(tmp_path / ".plan.json.x1y2.tmp"))

    monkeypatch.setattr(tf, "mkstemp", denied)
    with pytest.raises(PermissionError) as info:
        atomic_write_json(tmp_path / "plan.json", {})
    assert info.value.filename == str(tmp_path / "plan.json")


def test_video_alone_writes_no_rrd(tmp_path):
    from donuts_mj.execution.run import open_recording

    rec = open_recording(None, tmp_path / "v.mp4")
    assert rec.rrd_path is None and rec.video_path == tmp_path / "v.mp4"
    rec.close()
    assert not list(tmp_path.glob("*.rrd"))


# --------------------------------------------------- trials that raise: results kept, exit status 1
def _flaky_trial(params, seed=0):
    from donuts_mj.sim import PhysicsInstability

    if seed % 2:
        raise PhysicsInstability("simulation blew up at t = 0.4 s", 0.4, 1)
    return {"outcome": "success", "orbit_deg": 30.0, "turn_deg": 60.0, "dist_R": 2.0}


def test_a_mover_without_charges_writes_its_result(tmp_path, monkeypatch, capsys):
    """reading same-sep: the mover switches nothing, moves per battery unlimited; --out was a
    ValueError traceback (infinity in JSON), found by the every-option test (issue 34)."""
    import donuts_mj.primitives.montecarlo as mc

    monkeypatch.setattr(mc, "run_trial", _flaky_trial)
    out = tmp_path / "r.json"
    argv = ["primitive", "gear", "--reading", "same-sep", "--trials", "2", "--workers", "0", "--out", str(out)]
    assert main(argv) in (0, 1)
    assert json.loads(out.read_text())["summary"]["moves_per_battery_mover"] is None


def test_primitive_exits_1_when_trials_raise(tmp_path, monkeypatch, capsys):
    import donuts_mj.primitives.montecarlo as mc

    monkeypatch.setattr(mc, "run_trial", _flaky_trial)
    out = tmp_path / "r.json"
    assert main(["primitive", "gear", "--trials", "6", "--workers", "0", "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert "Traceback" not in "\n".join(err) and "trials raised" in err[-1] and "blew up" in err[-1]
    s = json.loads(out.read_text())["summary"]
    assert s["errors"] > 0 and s["trials"] == 6 - s["errors"]  # errors are not outcomes
    assert sum(s["counts"].values()) == s["trials"]


def test_experiment_exits_1_when_trials_raise(tmp_path, monkeypatch, capsys):
    import experiments.fig10a_c_sweep as fig10a
    from experiments.common import run_main

    def boom(params, max_moves, state_cap):
        raise RuntimeError("planner bug")

    monkeypatch.setattr(fig10a, "run_one", boom)
    rc = run_main(lambda: fig10a.main(["--configs", "1", "--C", "0.7", "--workers", "0", "--out", str(tmp_path)]))
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and "1 of 1 trials failed" in err[-1] and "planner bug" in err[-1]
    assert (tmp_path / "fig10a.trials.csv").exists()


# ------------------------------------------------------- part 2: stores, resume and their settings
def test_fig10a_resume_with_another_move_budget_names_it(tmp_path, capsys):
    import experiments.fig10a_c_sweep as fig10a
    from experiments.common import run_main

    base = ["--configs", "1", "--C", "0.7", "--state-cap", "50", "--workers", "0", "--out", str(tmp_path)]
    assert fig10a.main([*base, "--max-moves", "3"]) == 0
    runs = (tmp_path / "fig10a_runs.csv").read_text()
    rc = run_main(lambda: fig10a.main([*base, "--max-moves", "2", "--resume"]))
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and "max_moves 3 -> 2" in err[-1]
    assert (tmp_path / "fig10a_runs.csv").read_text() == runs  # nothing mixed in
    assert fig10a.main([*base, "--max-moves", "3", "--resume"]) == 0


def test_primitive_store_sits_next_to_out_and_resumes(tmp_path, monkeypatch, capsys):
    import donuts_mj.primitives.montecarlo as mc

    calls = []

    def trial(params, seed=0):
        calls.append(seed)
        return {"outcome": "success", "orbit_deg": 30.0, "turn_deg": 60.0, "dist_R": 2.0}

    monkeypatch.setattr(mc, "run_trial", trial)
    out = tmp_path / "r.json"
    cmd = ["primitive", "gear", "--trials", "4", "--workers", "0", "--out", str(out)]
    assert main(cmd) == 0
    store = tmp_path / "r.runs" / "gear.trials.csv"
    assert store.exists() and len(calls) == 4
    printed = capsys.readouterr().out
    assert str(tmp_path / "r.runs") in printed
    # the same command again: refused, the user's result is kept; with --resume: continued
    before = out.read_text()
    assert main(cmd) == 2 and out.read_text() == before
    assert "--force" in capsys.readouterr().err
    lines = store.read_text().splitlines(keepends=True)
    store.write_text("".join(lines[:-1]))  # as if interrupted before the last trial finished
    out.unlink()
    assert main([*cmd, "--resume"]) == 0 and len(calls) == 5  # only the missing trial ran
    assert json.loads(out.read_text())["summary"]["trials"] == 4
    # without --out: nothing kept, and no message names a folder that is gone
    assert main(["primitive", "gear", "--trials", "2", "--workers", "0"]) == 0
    both = capsys.readouterr()
    assert "donuts-primitive-" not in both.out + both.err


# ------------------------------------------------------------------- part 3: property-based tests
def _json_values():
    leaf = st.one_of(
        st.none(),
        st.booleans(),
        st.integers(-(10**6), 10**6),
        st.floats(allow_nan=False, allow_infinity=False),
        st.sampled_from([1e308, -1e308, 1e-300]),
        st.text(max_size=6),
    )
    return st.recursive(
        leaf,
        lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=4), inner, max_size=3),
        max_leaves=6,
    )


def _mutate(data, doc):
    """Replace or delete one value somewhere in ``doc`` (drawn with ``data``)."""
    doc = json.loads(json.dumps(doc))
    node = doc
    for _ in range(data.draw(st.integers(0, 4), label="depth")):
        keys = list(node) if isinstance(node, dict) else list(range(len(node))) if isinstance(node, list) else []
        if not keys:
            break
        key = data.draw(st.sampled_from(keys))
        if not isinstance(node[key], (dict, list)) or not node[key]:
            break
        node = node[key]
    keys = list(node) if isinstance(node, dict) else list(range(len(node))) if isinstance(node, list) else []
    if not keys:
        return data.draw(_json_values(), label="whole")
    key = data.draw(st.sampled_from(keys), label="key")
    if data.draw(st.booleans(), label="delete"):
        del node[key]
    else:
        node[key] = data.draw(_json_values(), label="value")
    return doc


def _fresh(tmp_path) -> Path:
    return Path(tempfile.mkdtemp(dir=tmp_path))


@PROPERTY
@given(data=st.data())
def test_malformed_plans_are_refused_in_one_line(data, tmp_path, plan_doc, no_work, capsys):
    from planners.plan import load_plan

    folder = _fresh(tmp_path)
    doc = _mutate(data, plan_doc)
    path = folder / "plan.json"
    path.write_text(json.dumps(doc, allow_nan=True))
    try:
        load_plan(path)
    except DonutsError:
        pass
    out = folder / "execution.json"
    rc = main(["execute", str(path), "--out", str(out)])
    _contract(capsys, rc, [out])


@PROPERTY
@given(data=st.data())
def test_malformed_scenarios_are_refused_in_one_line(data, tmp_path, plan_doc, capsys):
    from planners.scenarios import load_scenario

    folder = _fresh(tmp_path)
    path = folder / "scenario.json"
    path.write_text(json.dumps(_mutate(data, plan_doc["scenario"]), allow_nan=True))
    try:
        load_scenario(path)
    except DonutsError:
        pass
    out = folder / "plan.json"
    rc = main(["plan", "--scenario", str(path), "--planner", "faf1", "--max-moves", "5", "--out", str(out)])
    _contract(capsys, rc, [out])


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return json.dumps(v) if isinstance(v, str) else str(v)


def _toml(raw: dict) -> str:
    lines = []
    for section, table in raw.items():
        lines.append(f"[{section}]")
        for key, entry in table.items():
            if isinstance(entry, dict):
                lines.append(f'{key} = {{ value = {_toml_value(entry.get("value"))}, source = "s" }}')
            else:
                lines.append(f"{key} = {_toml_value(entry)}")
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def nominal_raw() -> dict:
    import tomllib

    return tomllib.loads((REPO / "models" / "profiles" / "nominal.toml").read_text())


PROFILE_VALUES = st.one_of(
    st.floats(),
    st.integers(-(10**9), 10**9),
    st.booleans(),
    st.text(max_size=5),
    st.lists(st.floats(), max_size=4),
    st.sampled_from([0.0, -1.0, 1e308, 3, "3,3,3"]),
)


@PROPERTY
@given(data=st.data())
def test_malformed_profiles_are_refused_in_one_line(data, tmp_path, nominal_raw, no_work, capsys):
    from donuts_mj.model.params import load_profile

    folder = _fresh(tmp_path)
    raw = json.loads(json.dumps({s: {k: dict(v) for k, v in t.items()} for s, t in nominal_raw.items()}))
    for _ in range(data.draw(st.integers(1, 3), label="edits")):
        section = data.draw(st.sampled_from(sorted(raw)), label="section")
        what = data.draw(st.sampled_from(["value", "delete", "unknown", "drop table"]), label="edit")
        if what == "drop table":
            raw.pop(section)
            if not raw:
                break
            continue
        if what == "unknown":
            raw[section][data.draw(st.text("abcxyz_", min_size=1, max_size=6))] = {"value": 1.0}
            continue
        if not raw[section]:
            continue
        key = data.draw(st.sampled_from(sorted(raw[section])), label="key")
        if what == "delete":
            del raw[section][key]
        else:
            raw[section][key]["value"] = data.draw(PROFILE_VALUES, label="value")
    path = folder / "p.toml"
    path.write_text(_toml(raw))
    try:
        load_profile(path)
    except DonutsError:
        pass
    out = folder / "r.json"
    rc = main(["primitive", "gear", "--profile", str(path), "--out", str(out)])
    _contract(capsys, rc, [out])


NUMBERS = st.one_of(
    st.sampled_from(["nan", "inf", "-inf", "1e308", "-1e308", "-1", "0", "1", "2.5", "", "x", "1,2", "0x10"]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**12), 10**12).map(str),
)
SET_NAMES = [
    "sep.pull_at_contact_N",
    "sep.falloff_m",
    "sep.pulses_to_saturation",
    "friction.table",
    "mass.battery_size_m",
    "mass.sep_kg",
    "numerics.timestep_s",
    "numerics.iterations",
    "sep.nope",
    "geometry.radius_m",
    "stiffness.stop_dmin",
    "mass.with_battery",
    "sep.law",
    "sep.mounting",
    "geometry.feet",
]


# ---------------------------------------- issue 34: every option of every command, drawn at random
#: Seconds one drawn command may take (asserted, and enforced by an alarm so that the test cannot
#: hang): work is bounded by the stand-ins and by drawing only small valid counts.
EXAMPLE_BOUND_S = 20.0
#: Examples of the every-option test; with EXAMPLE_BOUND_S its budget in CI (2 cores) is about 60 s
#: (measured: 120 examples in 35-45 s; DONUTS_OPTION_EXAMPLES=2000 for a longer hunt).
OPTION_EXAMPLES = int(os.environ.get("DONUTS_OPTION_EXAMPLES", "120"))
#: Valid counts are drawn from [low, low + SMALL]: a count's upper edge starts work that is
#: allowed but long (``--modules 10000``); the edge above it is drawn instead.
SMALL = 10
EDGES = ["0", "-1", "nan", "inf", "-inf", "1e308", "-1e308", "", " ", "x", "1,2", "0x10", str(10**12), str(10**30)]
#: Random text as a command-line word: any character but NUL, which no argv can hold (a C string).
ARG_TEXT = st.text(st.characters(blacklist_characters="\x00"), max_size=6)
#: Well-formed values of options whose type says nothing (a name, a path); other options, and a new
#: one, get the generic draws only (EDGES, the fixture paths, text).
HINTS: dict[str, list[str]] = {
    "scenario": ["ts1", "ts2", "ts3", "ts4", "ts5", "{scenario}", "{plan}", "{dir}/none.json"],
    "planner": ["faf1", "faf0", "astar", "oracle", "faf1-ii", "magic"],
    "physics": ["nominal", "gear-tuned", "bench", "nope"],
    "profile": ["nominal", "gear-tuned", "bench", "{empty}", "{badlaw}", "{binary}", "{dir}/none.toml"],
    "hops": ["0", "1", "2", "full", "all", "-1"],
    "free_places": ["OOSO", "OO", "NSNS", "XYZ"],
    "install": ["contract-test", "../evil", "nominal", "bench"],
    "refine": ["{plan}", "{dir}/none.json"],
    "space": ["{empty}", "{dir}/none.toml"],
    "scheduler": ["{dir}/none.json"],
}
PATHS = [
    "{new}",
    "{new}.json",
    "{new}.rrd",
    "{new}.csv",
    "{dir}",
    "{file}",
    "{xml}",
    "{dir}/nope/x.json",
    "{plan}",
    "{binary}",
]
#: A cheap valid command line per command (positionals, options), that the drawn options replace
#: or extend.
BASE: dict[str, tuple[list[str], dict[str, list[str]]]] = {
    "plan": ([], {"--scenario": ["ts1"], "--modules": ["4"], "--planner": ["faf1"], "--out": ["{new}.json"]}),
    "calibrate": (["bench"], {"--out": ["{new}"]}),
    "model": ([], {"--modules": ["4"], "--out": ["{new}.xml"]}),
    "primitive": (["gear"], {"--workers": ["0"], "--out": ["{new}.json"]}),
    "tune": ([], {"--out": ["{new}"]}),
    "execute": (["{plan}"], {"--no-progress": [], "--out": ["{new}.json"]}),
    "run": ([], {"--modules": ["4"], "--no-rrd": [], "--no-progress": [], "--runs": ["{new}"]}),
    "magnetics": ([], {"--quick": [], "--out": ["{new}"]}),
}
#: The planners' budgets while this test runs (a planner runs to its 30 s time limit otherwise).
PLANNER_BUDGET = {"max_moves": 6, "state_cap": 150}


def _int_values(low, high, wild: bool):
    """Small valid counts; ``wild``: also the integers just outside the bounds."""
    start = -SMALL if low is None else int(low)
    valid = st.integers(start, start + SMALL if high is None else min(int(high), start + SMALL)).map(str)
    if not wild:
        return valid
    edges = [v for v in (low - 1 if low is not None else None, high + 1 if high is not None else None) if v is not None]
    if high is not None and high <= start + SMALL:
        edges.append(high)
    return st.one_of(valid, st.sampled_from(edges or [0]).map(str))


def _float_values(low, high, wild: bool):
    lo = -1e6 if low is None else low
    hi = 1e6 if high is None else high
    valid = st.floats(lo, hi, allow_nan=False).map(repr)
    if not wild:
        return valid
    return st.one_of(valid, st.sampled_from([lo, hi, hi * 2 + 1, lo - 1, 1e-300]).map(repr))


#: Well-formed --set values (from the help texts); the wild draws combine SET_NAMES with NUMBERS.
GOOD_SETS = ["friction.table=0.2", "sep.pull_at_contact_N=0.05", "friction.module=1.0"]


def _values(action, wild: bool = True):
    """A strategy of command-line values for ``action``: from its choices, or its type and bounds,
    or (untyped) its hints and the fixture paths; ``wild``: with the edges and random text too."""
    from donuts_core.args import bounds_of

    if action.dest in ("set", "overrides"):
        good = st.sampled_from(GOOD_SETS)
        wild_sets = st.builds(lambda n, v: f"{n}={v}", st.sampled_from(SET_NAMES), NUMBERS) | st.sampled_from(["x", ""])
        return good | wild_sets if wild else good
    drawn = [st.sampled_from(EDGES), ARG_TEXT] if wild else []
    bounds = bounds_of(action.type)
    if action.choices:
        drawn.append(st.sampled_from([str(c) for c in action.choices]))
    elif bounds is not None and action.type in INT_TYPES:
        drawn.append(_int_values(*bounds, wild))
    elif bounds is not None:
        drawn.append(_float_values(*bounds, wild))
    elif action.type is not None and action.type not in (str, Path):  # e.g. --workers
        drawn.append(st.integers(-2 if wild else 0, SMALL).map(str))
    else:
        drawn.append(st.sampled_from(HINTS.get(action.dest, []) + PATHS))
    return st.one_of(*drawn)


def _draw_argv(data, name: str) -> list[str]:
    """BASE[name] with up to four of the command's options drawn (each replacing the base's value,
    a flag set or unset, a required option sometimes left out) and its positionals drawn or not."""
    parser = command_parser(name)
    actions = [a for a in parser._actions if a.dest not in ("help", "version")]
    positionals = [a for a in actions if not a.option_strings]
    options = [a for a in actions if a.option_strings]
    pos, base = BASE[name]
    pos = list(pos)
    wild = data.draw(st.booleans(), label="wild")  # else only well-formed values, in their bounds
    given = {opt: [[v] for v in values] if values else [[]] for opt, values in base.items()}
    for k, a in enumerate(positionals):
        if data.draw(st.booleans(), label=f"draw {a.dest}"):
            pos[k] = data.draw(_values(a, wild), label=a.dest)
    for a in data.draw(st.lists(st.sampled_from(options), max_size=4, unique_by=id), label="options"):
        opt = a.option_strings[-1]
        for o in a.option_strings:
            given.pop(o, None)
        if wild and data.draw(st.integers(0, 7), label=f"leave out {opt}") == 0:
            continue  # unset: a flag off, a required option missing
        if a.nargs == 0:
            given[opt] = [[]]
        elif isinstance(a, argparse._AppendAction):
            given[opt] = [[v] for v in data.draw(st.lists(_values(a, wild), min_size=1, max_size=2), label=opt)]
        else:
            given[opt] = [[data.draw(_values(a, wild), label=opt)]]
    argv = [name, *pos]
    for opt, uses in given.items():
        for values in uses:
            argv += [opt, *values]
    return argv


class _TooLong(BaseException):
    """Raised by the alarm: a drawn command ran past EXAMPLE_BOUND_S."""


@pytest.fixture
def planners_bounded(monkeypatch, no_work):
    """The real planners, with PLANNER_BUDGET as their move and state budgets."""
    import donuts_mj.cli.commands.plan as plan_cmd
    import planners.registry as registry
    from donuts_mj.cli.commands.plan import _OPTIONS

    real = registry.get_planner

    def bounded(name):
        fn = real(name)

        def run(scenario, seed=0, **kw):
            no_work.append("planner")
            for key, cap in PLANNER_BUDGET.items():
                if name in _OPTIONS[key][0]:
                    kw[key] = min(kw.get(key, cap), cap)
            return fn(scenario, seed=seed, **kw)

        return run

    monkeypatch.setattr(registry, "get_planner", bounded)
    monkeypatch.setattr(plan_cmd, "get_planner", bounded)


@pytest.fixture
def no_studies(monkeypatch, no_work, tmp_path):
    """Stand-ins for the calibrations other than bench and the FEM; ``--install`` writes into a copy
    of the shipped profiles, never into the repository."""
    import shutil

    from donuts_mj.calibrate import NAMES
    from donuts_mj.primitives import tune

    def reached(what):
        def stop(*a, **kw):
            no_work.append(what)
            raise _Stop

        return stop

    for name in NAMES:
        if name != "bench":
            module = importlib.import_module(f"donuts_mj.calibrate.{name}")
            monkeypatch.setattr(module, "run", reached(name))
    studies = importlib.import_module("donuts_mj.magnetics.studies")
    monkeypatch.setattr(studies, "calibrate_J", reached("magnetics"))
    # primitive --trace / --rrd re-run trial 0 for real: the stand-in Monte Carlo said it succeeded,
    # which the real trial need not repeat (a blow-up there would be the stand-in's, not the command's)
    from donuts_mj.primitives import trial

    monkeypatch.setattr(trial, "run_trial", reached("trace"))
    profiles = tmp_path / "shipped-profiles"
    shutil.copytree(tune.profiles_dir(), profiles)
    monkeypatch.setattr(tune, "profiles_dir", lambda: profiles)


def _fill(text: str, names: dict[str, str]) -> str:
    """``text`` with ``{name}`` replaced by the fixture path ``names[name]`` (other braces kept)."""
    for key, value in names.items():
        text = text.replace(f"{{{key}}}", value)
    return text


def _snapshot(root: Path) -> dict[str, tuple[int, int] | None]:
    """Every path under ``root``: a file's size and time, a folder's existence."""
    return {str(p): None if p.is_dir() else (p.stat().st_size, p.stat().st_mtime_ns) for p in root.rglob("*")}


@settings(
    max_examples=OPTION_EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(data=st.data(), name=st.sampled_from(sorted(COMMANDS)))
def test_every_option_of_every_command_keeps_the_contract(
    data, name, tmp_path, plan_doc, no_work, planners_bounded, no_studies, capsys
):
    """Any command with any of its options (introspected from its parser, so a new option is drawn
    too), each from its type and bounds or the edges: exit 0, 1 or 2; on 2 one line and nothing
    written; no traceback; done within EXAMPLE_BOUND_S."""
    import signal
    import time

    root = _fresh(tmp_path)  # fresh inputs each example: an accepted --force may replace them
    files = _make_files(root, plan_doc)
    folder = root / "cwd"
    folder.mkdir()
    scenario = root / "scenario.json"
    scenario.write_text(json.dumps(plan_doc["scenario"]))
    names = {k: str(v) for k, v in files.items()} | {"new": str(folder / "o"), "scenario": str(scenario)}
    argv = [_fill(a, names) for a in _draw_argv(data, name)]
    no_work.clear()  # one list for all the examples of this test
    before = _snapshot(root)
    repo_profiles = _snapshot(REPO / "models" / "profiles")
    capsys.readouterr()

    def alarm(signum, frame):
        raise _TooLong

    old = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, EXAMPLE_BOUND_S)
    cwd = os.getcwd()
    t0 = time.monotonic()
    try:
        os.chdir(folder)  # defaults such as execution.json and runs/ land here
        rc = main(argv)
    except _Stop:  # the work was reached (a stand-in): the arguments were accepted
        rc = 0
    except _TooLong:
        pytest.fail(f"{argv} did not end within {EXAMPLE_BOUND_S:g} s")
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
        os.chdir(cwd)
    elapsed = time.monotonic() - t0
    event(f"{name} exit {rc}")
    event(f"{name} exit {rc} {'work' if no_work else 'no work'}")
    assert elapsed < EXAMPLE_BOUND_S, (argv, elapsed)
    err = capsys.readouterr().err
    assert "Traceback" not in err, (argv, err)
    assert rc in (0, 1, 2), (argv, rc, err)
    if rc == 2:
        lines = _error_lines(err)
        assert len(lines) == 1 and "error" in lines[0], (argv, err)
        assert err.strip().splitlines()[-1] == lines[0], (argv, err)  # the error is the last line
        assert _snapshot(root) == before, f"{argv} wrote files although refused: {lines[0]}"
    assert _snapshot(REPO / "models" / "profiles") == repo_profiles, argv


def test_every_count_option_has_an_upper_bound():
    """A count without an upper bound accepts 10^12 (primitive --trials 10^12 filled 2.7 GB in 25 s
    before its first line; issue 34): every integer option but a seed names its bound."""
    from donuts_core.args import bounds_of

    unbounded = []
    for name in COMMANDS:
        for a in command_parser(name)._actions:
            b = bounds_of(a.type)
            if b is not None and a.type in INT_TYPES and b[1] is None and a.dest != "seed":
                unbounded.append(f"donuts {name} {'/'.join(a.option_strings)}")
    assert unbounded == []


@pytest.mark.parametrize(
    "argv",
    [
        ["primitive", "gear", "--trials", str(10**12)],
        ["tune", "--trials", str(10**12)],
        ["tune", "--popsize", str(10**12)],
        ["calibrate", "bench", "--confirm-trials", str(10**12), "--out", "{dir}/c"],
        ["plan", "--scenario", "ts1", "--planner", "astar", "--state-cap", str(10**12), "--out", "{out}"],
        ["execute", "{plan}", "--max-replans", str(10**12)],
        ["execute", "{plan}", "--lookahead", str(10**12)],
    ],
    ids=lambda a: " ".join(a[:2] + a[-4:-2]),
)
def test_huge_counts_are_refused_with_their_bound(argv, files, no_work, capsys):
    rc = main([a.format(**files) for a in argv])
    err = _contract(capsys, rc, [files["out"]], "must be <=")
    assert rc == 2 and no_work == []
    assert err.count("\n") == 1
