"""Tests of the sweep runner (issue 6): local pool vs a real Dask LocalCluster, resume after SIGKILL,
error trials, the folder lock and the resume checks."""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from donuts_core.errors import DonutsError
from donuts_core.sweep import (
    ResultStore,
    RunnerOptions,
    Sweep,
    SweepLock,
    add_runner_arguments,
    load_results,
    synthetic_trial,
    trial_seed,
)
from donuts_core.sweep.store import LOCK_NAME

REPO = Path(__file__).resolve().parents[1]
QUIET = dict(progress=False)


def params_grid(n: int, fail: tuple[int, ...] = ()) -> list[dict]:
    return [{"x": float(i), "n": 50, "fail": i in fail} for i in range(n)]


def store_records(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def dask_address():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", protocol="tcp", dashboard_address=None
    ) as cluster:
        yield cluster.scheduler_address


def test_trial_seed_is_the_spawned_child():
    kids = np.random.SeedSequence(42).spawn(5)
    for i, kid in enumerate(kids):
        assert trial_seed(42, i) == int(kid.generate_state(1, np.uint64)[0]) & (2**63 - 1)
    assert trial_seed(42, 3) == trial_seed(42, 3) != trial_seed(43, 3)
    with pytest.raises(DonutsError):
        trial_seed(-1, 0)


def test_local_pool_and_dask_give_identical_results(tmp_path, dask_address):
    params = params_grid(16, fail=(5,))
    runs, backends = {}, {}
    for tag, opts in (
        ("inline", RunnerOptions(workers=0, **QUIET)),
        ("local", RunnerOptions(workers=2, **QUIET)),
        ("dask", RunnerOptions(scheduler=dask_address, **QUIET)),
    ):
        run = Sweep(synthetic_trial, params, tmp_path / tag, name="same", sweep_seed=7).run(opts)
        assert run.summary.ok == 15 and run.summary.error == 1
        runs[tag] = [r.outcome() for r in run.results]
        backends[tag] = run.summary.backend
        # the store read back gives the same outcomes as the run returned
        assert [r.outcome() for r in load_results(tmp_path / tag, "same")] == runs[tag]
    assert runs["local"] == runs["dask"] == runs["inline"]
    assert backends["dask"].startswith("dask tcp://127.0.0.1") and backends["local"] == "local processes x2"


def test_resume_after_sigkill_loses_and_repeats_nothing(tmp_path):
    out = tmp_path / "killed"
    n = 40
    script = (
        "from donuts_core.sweep import Sweep, RunnerOptions, synthetic_trial\n"
        f"p = [{{'x': float(i), 'sleep_s': 0.1}} for i in range({n})]\n"
        f"Sweep(synthetic_trial, p, {str(out)!r}, name='k', sweep_seed=3).run(RunnerOptions(workers=2))\n"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", script],
        cwd=REPO,
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    store = out / "k.trials.csv"
    deadline = time.monotonic() + 40
    try:
        while time.monotonic() < deadline:
            if store.exists() and len(store.read_text().splitlines()) - 1 >= 8:
                break
            assert proc.poll() is None, "the sweep ended before it could be killed"
            time.sleep(0.02)
        else:
            pytest.fail("the sweep did not record 8 trials in 40 s")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the driver and its worker processes, mid-sweep
        proc.wait()
    before = ResultStore(store).load()
    assert 8 <= len(before) < n
    assert (out / LOCK_NAME).exists()  # left behind by the killed driver

    err = io.StringIO()
    params = [{"x": float(i), "sleep_s": 0.1} for i in range(n)]
    run = Sweep(synthetic_trial, params, out, name="k", sweep_seed=3).run(
        RunnerOptions(workers=2, resume=True), stream=err
    )
    assert "stale lock" in err.getvalue()
    assert run.summary.skipped == len(before) and run.summary.ok == n - len(before)
    recs = store_records(store)
    idx = [int(r["trial"]) for r in recs]
    assert sorted(idx) == list(range(n)), "lost or duplicated trials"
    after = ResultStore(store).load()
    for i, r in before.items():  # finished trials were not run again
        assert after[i] == r
    assert [r.index for r in run.results] == list(range(n))
    assert not (out / LOCK_NAME).exists()
    assert (out / "k.results.parquet").exists()


def test_error_trials_are_recorded_and_the_sweep_goes_on(tmp_path):
    err = io.StringIO()
    run = Sweep(synthetic_trial, params_grid(8, fail=(2, 5)), tmp_path, name="e").run(
        RunnerOptions(workers=0), stream=err
    )
    s = run.summary
    assert (s.ok, s.error, s.skipped, s.missing) == (6, 2, 0, 0)
    assert "error" in s.table() and "trial 2: ValueError" in err.getvalue()
    recs = {int(r["trial"]): r for r in store_records(tmp_path / "e.trials.csv")}
    assert len(recs) == 8
    for i in (2, 5):
        assert recs[i]["status"] == "error" and recs[i]["result"] == ""
        assert recs[i]["error"] == f"ValueError: trial asked to fail (x = {float(i)}) second line"
    assert all(recs[i]["status"] == "ok" for i in recs if i not in (2, 5))
    pq = pytest.importorskip("pyarrow.parquet")
    table = pq.read_table(tmp_path / "e.results.parquet").to_pylist()
    assert [r["status"] for r in table].count("error") == 2 and table[0]["x"] == 0.0
    # --resume skips the error trials too (they are finished); retry_errors runs them again
    again = Sweep(synthetic_trial, params_grid(8, fail=()), tmp_path / "r", name="e")
    again.run(RunnerOptions(workers=0, **QUIET))
    assert again.run(RunnerOptions(workers=0, resume=True, **QUIET)).summary.skipped == 8


def test_retry_errors_on_resume(tmp_path):
    sw = Sweep(synthetic_trial, params_grid(4, fail=(1,)), tmp_path, name="r")
    sw.run(RunnerOptions(workers=0, **QUIET))
    run = sw.run(RunnerOptions(workers=0, resume=True, retry_errors=True, **QUIET))
    assert (run.summary.skipped, run.summary.error) == (3, 1)
    assert sorted(load_results(tmp_path, "r"), key=lambda r: r.index)[1].status == "error"


def test_second_sweep_in_the_same_folder_is_refused(tmp_path):
    with SweepLock(tmp_path, "first"):
        with pytest.raises(DonutsError, match="another sweep .'first'"):
            Sweep(synthetic_trial, params_grid(2), tmp_path, name="second").run(RunnerOptions(workers=0, **QUIET))
    # a live process on this host holds the lock: refused
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        (tmp_path / LOCK_NAME).write_text(
            json.dumps({"pid": sleeper.pid, "host": socket.gethostname(), "sweep": "other"})
        )
        with pytest.raises(DonutsError, match="another sweep"):
            Sweep(synthetic_trial, params_grid(2), tmp_path, name="x").run(RunnerOptions(workers=0, **QUIET))
        # another host: refused, naming it
        (tmp_path / LOCK_NAME).write_text(json.dumps({"pid": 1, "host": "elsewhere", "sweep": "other"}))
        with pytest.raises(DonutsError, match="elsewhere"):
            Sweep(synthetic_trial, params_grid(2), tmp_path, name="x").run(RunnerOptions(workers=0, **QUIET))
    finally:
        sleeper.kill()
        sleeper.wait()
    # the same pid, now dead: taken over
    (tmp_path / LOCK_NAME).write_text(json.dumps({"pid": sleeper.pid, "host": socket.gethostname(), "sweep": "other"}))
    err = io.StringIO()
    Sweep(synthetic_trial, params_grid(2), tmp_path, name="x").run(RunnerOptions(workers=0, **QUIET), stream=err)
    assert "stale lock" in err.getvalue() and not (tmp_path / LOCK_NAME).exists()


def test_resume_rules(tmp_path):
    Sweep(synthetic_trial, params_grid(5), tmp_path, name="m", sweep_seed=1).run(RunnerOptions(workers=0, **QUIET))
    with pytest.raises(DonutsError, match="--resume"):
        Sweep(synthetic_trial, params_grid(5), tmp_path, name="m", sweep_seed=1).run(RunnerOptions(workers=0, **QUIET))
    for other in (
        Sweep(synthetic_trial, params_grid(6), tmp_path, name="m", sweep_seed=1),
        Sweep(synthetic_trial, params_grid(5), tmp_path, name="m", sweep_seed=2),
    ):
        with pytest.raises(DonutsError, match="trial list differs"):
            other.run(RunnerOptions(workers=0, resume=True, **QUIET))
    run = Sweep(synthetic_trial, params_grid(5), tmp_path, name="m", sweep_seed=1).run(
        RunnerOptions(workers=0, resume=True, **QUIET)
    )
    assert run.summary.skipped == 5 and run.summary.ran == 0


def test_resume_with_other_settings_is_refused_naming_the_setting(tmp_path):
    def sweep(**settings):
        return Sweep(synthetic_trial, params_grid(3), tmp_path, name="s", settings=settings)

    sweep(max_moves=200, state_cap=7000).run(RunnerOptions(workers=0, **QUIET))
    manifest = json.loads(sweep().manifest_path.read_text())
    assert manifest["settings"] == {"max_moves": 200, "state_cap": 7000}
    with pytest.raises(DonutsError, match=r"max_moves 200 -> 20") as info:
        sweep(max_moves=20, state_cap=7000).run(RunnerOptions(workers=0, resume=True, **QUIET))
    assert "state_cap" not in str(info.value)
    with pytest.raises(DonutsError, match=r"quick \(not set\) -> true"):
        sweep(max_moves=200, state_cap=7000, quick=True).run(RunnerOptions(workers=0, resume=True, **QUIET))
    run = sweep(max_moves=200, state_cap=7000).run(RunnerOptions(workers=0, resume=True, **QUIET))
    assert run.summary.skipped == 3


def test_torn_last_line_is_dropped(tmp_path):
    sw = Sweep(synthetic_trial, params_grid(6), tmp_path, name="t")
    sw.run(RunnerOptions(workers=0, **QUIET))
    text = sw.store_path.read_text().splitlines(keepends=True)
    sw.store_path.write_text("".join(text[:4]) + text[4][: len(text[4]) // 2])  # 3 records + half of one
    assert len(ResultStore(sw.store_path).load()) == 3
    run = sw.run(RunnerOptions(workers=0, resume=True, **QUIET))
    assert run.summary.skipped == 3 and run.summary.ok == 3
    assert sorted(int(r["trial"]) for r in store_records(sw.store_path)) == list(range(6))


def test_runner_arguments():
    p = add_runner_arguments(argparse.ArgumentParser())
    a = p.parse_args(["--workers", "3", "--scheduler", "tcp://h:8786", "--resume"])
    assert RunnerOptions.from_args(a) == RunnerOptions(workers=3, scheduler="tcp://h:8786", resume=True)
    assert p.parse_args([]).workers is None
    with pytest.raises(SystemExit):
        p.parse_args(["--workers", "-1"])


def _square(params: dict) -> dict:
    return {"y": params["x"] ** 2, "vec": [params["x"], np.float64(1.5)]}


def test_run_trials_seam(tmp_path):
    from experiments.common import base_parser, run_trials

    args = base_parser("t", "sq").parse_args(["--out", str(tmp_path), "--workers", "0"])
    trials = [{"x": i} for i in range(5)]
    rows = run_trials(_square, trials, "sq", args=args)
    assert [r["x"] for r in rows] == list(range(5)) and rows[3]["y"] == 9 and rows[3]["vec"] == [3, 1.5]
    assert all("wall_time_s" in r for r in rows)
    assert (tmp_path / "sq.trials.csv").exists()
    args = base_parser("t", "sq").parse_args(["--out", str(tmp_path), "--resume", "--workers", "0"])
    again = run_trials(_square, trials, "sq", args=args)
    assert [{k: v for k, v in r.items() if k != "wall_time_s"} for r in again] == [
        {k: v for k, v in r.items() if k != "wall_time_s"} for r in rows
    ]
    # a failing trial: the others are kept, and the study stops with a one-line DonutsError
    with pytest.raises(DonutsError, match="1 of 2 trials failed"):
        run_trials(
            _square, [{"x": 1}, {"x": "a"}], "bad", out_dir=tmp_path / "b", options=RunnerOptions(workers=0, **QUIET)
        )
    assert len(load_results(tmp_path / "b", "bad")) == 2


def test_threads_give_the_inline_results(tmp_path):
    """RunnerOptions(threads=N): the trials on threads of this process, the same outcomes as inline."""
    params = params_grid(8, fail=(3,))
    inline = Sweep(synthetic_trial, params, tmp_path / "inline", name="t", sweep_seed=3).run(
        RunnerOptions(workers=0, **QUIET)
    )
    threaded = Sweep(synthetic_trial, params, tmp_path / "threads", name="t", sweep_seed=3).run(
        RunnerOptions(threads=2, **QUIET)
    )
    assert [r.outcome() for r in threaded.results] == [r.outcome() for r in inline.results]
    assert threaded.summary.ok == 7 and threaded.summary.error == 1
    assert threaded.summary.backend == "threads x2 in this process"
    with pytest.raises(DonutsError, match="threads must be >= 1"):
        Sweep(synthetic_trial, params, tmp_path / "zero", name="t", sweep_seed=3).run(RunnerOptions(threads=0, **QUIET))


def test_the_manifest_names_the_trial_function_never_an_object_address(tmp_path):
    """Issue 34: a callable object (the batched Monte Carlo's trial) was recorded as
    ``<... object at 0x...>``; a partial likewise."""
    import functools
    import re as _re

    from donuts_core.sweep.runner import function_name
    from donuts_mj.primitives.montecarlo import BatchedTrial

    assert function_name(synthetic_trial) == "donuts_core.sweep.runner.synthetic_trial"
    assert function_name(BatchedTrial()) == "donuts_mj.primitives.montecarlo.BatchedTrial"
    assert function_name(functools.partial(synthetic_trial)) == (
        "functools.partial(donuts_core.sweep.runner.synthetic_trial)"
    )
    Sweep(BatchedTrial(), [], tmp_path, name="b").run(RunnerOptions(workers=0, **QUIET))
    recorded = json.loads((tmp_path / "b.manifest.json").read_text())["function"]
    assert recorded == "donuts_mj.primitives.montecarlo.BatchedTrial"
    assert not _re.search(r"0x[0-9a-f]+|object at", recorded)
