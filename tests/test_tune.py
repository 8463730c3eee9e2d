"""`donuts tune`: the search plumbing, resume, the racing refinement and the written profile.

The physics of a trial is tested in test_primitives.py; here the trial is replaced by a cheap
deterministic stand-in (monkeypatched into donuts_mj.primitives.tune) so that the optimiser, the stores and
the selection logic can be checked exactly, plus one real trial through the same entry point.
"""

from __future__ import annotations

import json

import pytest

import donuts_mj.primitives.tune as tune
from donuts_core.errors import DonutsError
from donuts_core.sweep import RunnerOptions, trial_seed
from donuts_mj.model.params import load_profile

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
    again = tune.run_tune(
        tmp_path, trials=4, popsize=1, maxiter=1, seed=3, options=RunnerOptions(workers=0, progress=False, resume=True)
    )
    assert len(fake) == n_calls, "a resumed search must not run finished trials again"
    assert [e["success_rate"] for e in again.evaluations] == [e["success_rate"] for e in res.evaluations]


def test_refine_races_the_top_candidates_on_fresh_seeds(tmp_path, fake):
    def ev(f, rate, score):
        return {
            "params": {
                "overrides": {"sep.pull_at_contact_N": f, "friction.module": 0.3, "friction.table": 0.3},
                "variant": "sync",
                "mass_scale": 1.0,
                "time_scale": 1.0,
            },
            "success_rate": rate,
            "score": score,
            "trials": 10,
            "total_charges": 12,
            "x": [f],
        }

    # the search's leader (F 1.2, lucky 10/10) is weak on fresh seeds; the runner-up (F 1.8) is not
    evaluations = [ev(1.2, 1.0, -1.0), ev(1.8, 0.9, -0.9), ev(1.8, 0.9, -0.9), ev(0.9, 0.0, 0.0)]
    res = tune.refine_candidates(
        tmp_path, evaluations, top=2, trials=6, seed=11, options=RunnerOptions(workers=0, progress=False)
    )
    assert len(res.evaluations) == 2  # duplicates skipped, top 2 distinct
    assert {s for _, s in fake} == {trial_seed(11, k) for k in range(6)}
    assert res.best_params["overrides"]["sep.pull_at_contact_N"] == 1.8
    assert res.evaluations[0]["search_success_rate"] == 1.0 and res.evaluations[0]["success_rate"] == 0.0
    with pytest.raises(DonutsError):
        tune.refine_candidates(tmp_path / "x", [], top=2, trials=2)


def test_refine_command_writes_a_loadable_profile(tmp_path, fake, capsys):
    from donuts_mj.cli.main import main

    search = tmp_path / "search.json"
    p = {
        "overrides": {"sep.pull_at_contact_N": 1.7, "friction.module": 0.5, "friction.table": 0.2},
        "variant": "sync",
        "mass_scale": 0.6,
        "time_scale": 1.1,
        "reading": "roll",
    }
    search.write_text(json.dumps({"evaluations": [{"params": p, "success_rate": 0.9, "score": -0.9, "trials": 10}]}))
    out = tmp_path / "refined"
    rc = main(
        [
            "tune",
            "--refine",
            str(search),
            "--top",
            "1",
            "--trials",
            "4",
            "--seed",
            "5",
            "--workers",
            "0",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    loaded = load_profile(out / "tuned.toml")
    assert loaded.friction.table == pytest.approx(0.2) and loaded.friction.module == pytest.approx(0.5)
    assert json.loads((out / "tuned.schedule.json").read_text())["variant"] == "sync"
    doc = json.loads((out / "refine.json").read_text())
    assert doc["trials"] == 4 and len(doc["evaluations"]) == 1 and doc["errors"] == 0
    assert (out / "runs" / "refine.trials.csv").exists()
    bad = tmp_path / "bad.json"
    bad.write_text("[1, 2]")
    assert main(["tune", "--refine", str(bad), "--workers", "0", "--out", str(tmp_path / "r2")]) == 2
    assert "not a `donuts tune` search.json file" in capsys.readouterr().err
    bad.write_text(
        json.dumps({"evaluations": [{"params": {"overrides": {"sep.nope": 1}}, "success_rate": 1, "score": -1}]})
    )
    assert main(["tune", "--refine", str(bad), "--workers", "0", "--out", str(tmp_path / "r3")]) == 2
    assert "sep.nope" in capsys.readouterr().err and not (tmp_path / "r3" / "runs").exists()


@pytest.fixture
def profiles(tmp_path, monkeypatch):
    """A copy of the shipped profiles folder, so that --install never writes into the repository."""
    import shutil

    folder = tmp_path / "profiles"
    shutil.copytree(tune.profiles_dir(), folder)
    monkeypatch.setattr(tune, "profiles_dir", lambda: folder)
    return folder


def _tune(tmp_path, *extra):
    from donuts_mj.cli.main import main

    return main(["tune", "--trials", "2", "--generations", "0", "--seed", "1", "--workers", "0", *extra])


def test_tune_writes_to_out_and_never_over_a_shipped_profile(tmp_path, fake, profiles, capsys):
    shipped = {p.name: p.read_bytes() for p in profiles.iterdir()}
    out = tmp_path / "search"
    assert _tune(tmp_path, "--out", str(out)) == 0
    assert load_profile(out / "tuned.toml").name == "tuned"
    assert json.loads((out / "search.json").read_text())["errors"] == 0
    assert {p.name: p.read_bytes() for p in profiles.iterdir()} == shipped  # nothing shipped touched
    # the same --out again: refused (its files are the user's), --resume continues it
    calls = len(fake)
    assert _tune(tmp_path, "--out", str(out)) == 2
    assert "--force" in capsys.readouterr().err
    assert _tune(tmp_path, "--out", str(out), "--resume") == 0 and len(fake) == calls
    # --install NAME: an existing shipped profile only with --force (checked before any trial)
    assert _tune(tmp_path, "--out", str(tmp_path / "b"), "--install", "gear-tuned") == 2
    assert "pass --force" in capsys.readouterr().err and len(fake) == calls
    assert not (tmp_path / "b").exists()
    assert (profiles / "gear-tuned.toml").read_bytes() == shipped["gear-tuned.toml"]
    assert _tune(tmp_path, "--out", str(tmp_path / "c"), "--install", "gear-new") == 0
    assert load_profile(profiles / "gear-new.toml").name == "gear-new"
    assert (profiles / "gear-new.schedule.json").exists()
    assert _tune(tmp_path, "--out", str(tmp_path / "d"), "--install", "gear-tuned", "--force") == 0
    assert (profiles / "gear-tuned.toml").read_bytes() != shipped["gear-tuned.toml"]
    assert _tune(tmp_path, "--out", str(tmp_path / "e"), "--install", "nominal", "--force") == 2
    assert "never replaced" in capsys.readouterr().err
    assert (profiles / "nominal.toml").read_bytes() == shipped["nominal.toml"]


def test_tune_exits_1_when_trials_raise_and_installs_nothing(tmp_path, monkeypatch, profiles, capsys):
    def flaky(params, seed):
        if int(params["mc_seed"]) % 2:
            raise RuntimeError("simulation blew up")
        return fake_trial(params, seed)

    monkeypatch.setattr(tune, "tune_trial", flaky)
    out = tmp_path / "t"
    assert _tune(tmp_path, "--out", str(out), "--install", "gear-flaky") == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) >= 1 and "trials raised" in err[-1] and "blew up" in err[-1]
    doc = json.loads((out / "search.json").read_text())
    assert doc["errors"] > 0 and all("errors" in e for e in doc["evaluations"])
    assert not (profiles / "gear-flaky.toml").exists()


def test_resume_with_other_settings_names_them(tmp_path, fake):
    opts = RunnerOptions(workers=0, progress=False)
    tune.run_tune(tmp_path, trials=2, popsize=1, maxiter=0, seed=3, options=opts)
    with pytest.raises(DonutsError, match="trials 2 -> 3"):
        tune.run_tune(
            tmp_path,
            trials=3,
            popsize=1,
            maxiter=0,
            seed=3,
            options=RunnerOptions(workers=0, progress=False, resume=True),
        )


def test_tune_trial_runs_a_real_gear_trial():
    p = tune.decode([1.11, 0.3, 0.3, 1.0, 1.0, 1.0])
    out = tune.tune_trial({**p, "candidate": 0, "mc_seed": 1}, 0)
    assert out["outcome"] in ("success", "spun", "slid", "detached", "other") and "error" not in out


def test_tune_searches_from_the_bench_profile_by_default(tmp_path, fake, capsys):
    from donuts_mj.cli.main import main

    seen: list[str] = []
    orig = tune.tune_trial

    def spy(params, seed):
        seen.append(params["profile"])
        return orig(params, seed)

    tune.tune_trial = spy
    try:
        assert _tune(tmp_path, "--out", str(tmp_path / "s")) == 0
    finally:
        tune.tune_trial = orig
    assert set(seen) == {"bench"}
    text = (tmp_path / "s" / "tuned.toml").read_text()
    assert "Searched from the bench profile" in text and "; bench " in text
    assert load_profile(tmp_path / "s" / "tuned.toml").sep_params().law == load_profile("bench").sep_params().law
    capsys.readouterr()
    assert main(["tune", "--profile", "nosuch", "--out", str(tmp_path / "x"), "--workers", "0"]) == 2
    err = capsys.readouterr().err
    assert "not a shipped profile" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()
