"""Batched primitive Monte Carlo (monte_carlo(..., threads=N), donuts primitive --threads): every trial row equals
the unbatched run's for the same seeds, with and without a shared compiled model."""

from __future__ import annotations

from pathlib import Path

import pytest

from donuts_core.sweep import RunnerOptions
from donuts_mj.primitives import montecarlo
from donuts_mj.primitives.montecarlo import monte_carlo
from donuts_mj.primitives.trial import SceneCache, run_trial, trial_params, trial_setup

TIMING = ("sim_wall_s",)  # wall-clock time: the one column that may differ


def _strip(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rows]


def _both(tmp_path: Path, params: dict, trials: int, seed: int) -> tuple[list[dict], list[dict]]:
    ref, _ = monte_carlo(params, trials, seed, tmp_path / "ref", options=RunnerOptions(workers=0, progress=False))
    got, _ = monte_carlo(params, trials, seed, tmp_path / "batch", options=RunnerOptions(progress=False), threads=2)
    return ref, got


def test_batched_rows_equal_unbatched_with_spread(tmp_path: Path) -> None:
    """Spread on: every trial its own model, the trials on two threads; rows identical to one by one."""
    params = trial_params("rotation", t_end_s=0.25, load_N=0.2)
    ref, got = _both(tmp_path, params, 3, 5)
    assert len({r["pull_at_contact_N"] for r in ref}) == 3  # the spread was drawn per trial
    assert all("error" not in r for r in ref)
    assert _strip(got) == _strip(ref)


def test_batched_shared_model_equals_unbatched(tmp_path: Path, monkeypatch) -> None:
    """No spread: one compiled model for every trial (each its own MjData and bank), rows identical."""
    caches: list[SceneCache] = []
    original = montecarlo.BatchedTrial.__init__

    def spy(self, scenes=None):  # keep the batched run's cache to check that the model was shared
        original(self, scenes)
        caches.append(self.scenes)

    monkeypatch.setattr(montecarlo.BatchedTrial, "__init__", spy)
    params = trial_params("gear", spread=False, t_end_s=0.3, load_N=0.3)
    ref, got = _both(tmp_path, params, 3, 2)
    assert _strip(got) == _strip(ref)
    (cache,) = caches
    assert (cache.compiled, cache.reused) == (1, 2)


def test_scene_cache_reuses_only_equal_models() -> None:
    spread = trial_params("rotation")
    a, b = trial_setup(spread, 1), trial_setup(spread, 2)
    assert a.model_key != b.model_key  # the spread changes the model (stiffness, friction, masses, start)
    still = trial_params("rotation", spread=False)
    assert trial_setup(still, 1).model_key == trial_setup(still, 2).model_key
    cache = SceneCache(maxsize=1)
    s1 = cache.scene(trial_setup(still, 1))
    s2 = cache.scene(trial_setup(still, 2))
    assert s2.sim.model is s1.sim.model and s2.sim.data is not s1.sim.data
    assert s2.sim.sep_bank is not s1.sim.sep_bank
    cache.scene(a)  # evicts the shared one (maxsize 1)
    cache.scene(trial_setup(still, 3))
    assert (cache.compiled, cache.reused) == (3, 1)


@pytest.mark.parametrize("seed", [3])
def test_run_trial_with_cache_equals_without(seed: int) -> None:
    """A reused model gives the trial the unbatched run gives (the second call uses the cached model)."""
    params = trial_params("rotation-translation", spread=False, t_end_s=0.25)
    cache = SceneCache()
    run_trial(params, seed, scenes=cache)
    again = run_trial(params, seed, scenes=cache)
    assert cache.reused == 1
    ref = run_trial(params, seed)
    assert _strip([again]) == _strip([ref])


def test_cli_batches_by_default_with_the_plugin(monkeypatch) -> None:
    """donuts primitive: threads by default with the native plugin; --workers / --scheduler / the python path
    keep worker processes; --threads wins."""
    import argparse

    from donuts_core.sweep.backends import default_workers
    from donuts_mj.cli.commands.primitive import add_arguments, batch_threads

    parser = argparse.ArgumentParser()
    add_arguments(parser)

    def threads(*argv: str) -> int | None:
        return batch_threads(parser.parse_args(["rotation", *argv]))

    monkeypatch.setenv("DONUTS_SEP_BACKEND", "native")
    assert threads() == default_workers()
    assert threads("--workers", "2") is None and threads("--workers", "0") is None
    assert threads("--scheduler", "tcp://x:1") is None
    assert threads("--workers", "2", "--threads", "3") == 3
    monkeypatch.setenv("DONUTS_SEP_BACKEND", "python")  # the numba path holds the GIL: processes
    assert threads() is None
