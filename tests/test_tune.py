"""`donuts tune`: the search plumbing, resume, the racing refinement and the written profile.

The physics of a trial is tested in test_primitives.py; here the trial is replaced by a cheap
deterministic stand-in (monkeypatched into donuts_mj.primitives.tune) so that the optimiser, the stores and
the selection logic can be checked exactly, plus one real trial through the same entry point.
"""

from __future__ import annotations

import json

import pytest

import donuts_mj.primitives.tune as tune
from donuts_mj.model.params import load_profile
from donuts_core.sweep import RunnerOptions, trial_seed
from donuts_core.errors import DonutsError

CALLS: list[tuple] = []


def fake_trial(params, seed):
    """Success iff F_max > 1.4 N and the (common) seed is odd: rate depends on the candidate only."""
    s = int(params["mc_seed"])
    CALLS.append((params["candidate"], s))
    ok = params["overrides"]["sep.pull_at_contact_N"] > 1.4 and s % 2 == 1
    return {"outcome": "success" if ok else "other", "orbit_deg": 0.0, "turn_deg": 0.0, "dist_R": 2.0}


@pytest.fixture
def fake(monkeypatch):
    CALLS.clear()
    monkeypatch.setattr(tune, "tune_trial", fake_trial)
    return CALLS


def test_search_scores_candidates_on_common_seeds_and_resumes(tmp_path, fake):
    opts = RunnerOptions(workers=0, progress=False)
    res = tune.run_tune(tmp_path, trials=4, popsize=1, maxiter=1, seed=3, options=opts)
    assert res.generations == 2 and len(res.evaluations) == 12
    seeds = {trial_seed(3, k) for k in range(4)}
    assert {s for _, s in fake} == seeds  # every candidate on the same seeds
    odd = sum(s % 2 for s in seeds) / 4
    for e in res.evaluations:
        strong = e["params"]["overrides"]["sep.pull_at_contact_N"] > 1.4
        assert e["success_rate"] == pytest.approx(odd if strong else 0.0)
    assert res.best_params["overrides"]["sep.pull_at_contact_N"] > 1.4 or odd == 0
    n_calls = len(fake)
    with pytest.raises(DonutsError, match="--resume"):
        tune.run_tune(tmp_path, trials=4, popsize=1, maxiter=1, seed=3, options=opts)
    again = tune.run_tune(tmp_path, trials=4, popsize=1, maxiter=1, seed=3,
                          options=RunnerOptions(workers=0, progress=False, resume=True))
    assert len(fake) == n_calls, "a resumed search must not run finished trials again"
    assert [e["success_rate"] for e in again.evaluations] == [e["success_rate"] for e in res.evaluations]


def test_refine_races_the_top_candidates_on_fresh_seeds(tmp_path, fake):
    def ev(f, rate, score):
        return {"params": {"overrides": {"sep.pull_at_contact_N": f, "friction.module": 0.3, "friction.table": 0.3},
                           "variant": "sync", "mass_scale": 1.0, "time_scale": 1.0},
                "success_rate": rate, "score": score, "trials": 10, "total_charges": 12, "x": [f]}

    # the search's leader (F 1.2, lucky 10/10) is weak on fresh seeds; the runner-up (F 1.8) is not
    evaluations = [ev(1.2, 1.0, -1.0), ev(1.8, 0.9, -0.9), ev(1.8, 0.9, -0.9), ev(0.9, 0.0, 0.0)]
    res = tune.refine_candidates(tmp_path, evaluations, top=2, trials=6, seed=11,
                                 options=RunnerOptions(workers=0, progress=False))
    assert len(res.evaluations) == 2  # duplicates skipped, top 2 distinct
    assert {s for _, s in fake} == {trial_seed(11, k) for k in range(6)}
    assert res.best_params["overrides"]["sep.pull_at_contact_N"] == 1.8
    assert res.evaluations[0]["search_success_rate"] == 1.0 and res.evaluations[0]["success_rate"] == 0.0
    with pytest.raises(DonutsError):
        tune.refine_candidates(tmp_path / "x", [], top=2, trials=2)


def test_refine_command_writes_a_loadable_profile(tmp_path, fake, capsys):
    from donuts_mj.cli.main import main

    search = tmp_path / "search.json"
    p = {"overrides": {"sep.pull_at_contact_N": 1.7, "friction.module": 0.5, "friction.table": 0.2},
         "variant": "sync", "mass_scale": 0.6, "time_scale": 1.1, "reading": "roll"}
    search.write_text(json.dumps({"evaluations": [{"params": p, "success_rate": 0.9, "score": -0.9, "trials": 10}]}))
    prof = tmp_path / "refined.toml"
    rc = main(["tune", "--refine", str(search), "--top", "1", "--trials", "4", "--seed", "5", "--workers", "0",
               "--runs", str(tmp_path / "runs"), "--profile-out", str(prof), "--out", str(tmp_path / "r.json")])
    assert rc == 0
    loaded = load_profile(prof)
    assert loaded.friction.table == pytest.approx(0.2) and loaded.friction.module == pytest.approx(0.5)
    assert json.loads(prof.with_suffix(".schedule.json").read_text())["variant"] == "sync"
    out = json.loads((tmp_path / "r.json").read_text())
    assert out["trials"] == 4 and len(out["evaluations"]) == 1
    bad = tmp_path / "bad.json"
    bad.write_text("[1, 2]")
    assert main(["tune", "--refine", str(bad), "--workers", "0", "--runs", str(tmp_path / "r2")]) == 2
    assert "not a `donuts tune --out` file" in capsys.readouterr().err


def test_tune_trial_runs_a_real_gear_trial():
    p = tune.decode([1.11, 0.3, 0.3, 1.0, 1.0, 1.0])
    out = tune.tune_trial({**p, "candidate": 0, "mc_seed": 1}, 0)
    assert out["outcome"] in ("success", "spun", "slid", "detached", "other") and "error" not in out
