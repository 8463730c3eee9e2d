"""Monte Carlo over the manufacturing spread: many trials of one primitive through the sweep runner,
summarised with 95 % Wilson intervals (``scipy.stats.binomtest``).

Batched (``threads``): the trials run on threads of this process, each on its own ``MjData``; the
SEP plugin's stepping loop releases the GIL, so the threads step at the same time, and trials whose
draws give the same model (``trial.SceneCache``) compile it once. Every trial is the same
computation as in a worker process, so the rows are identical (except the timing ``sim_wall_s``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from donuts_core.sweep import RunnerOptions
from donuts_mj.primitives.outcome import OUTCOMES
from donuts_mj.primitives.trial import SceneCache, run_trial


def wilson_ci(k: int, n: int) -> tuple[float, float]:
    """95 % Wilson score interval of k successes in n trials (scipy.stats.binomtest)."""
    if n <= 0:
        return (0.0, 1.0)
    from scipy.stats import binomtest

    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=0.95, method="wilson")
    return (float(ci.low), float(ci.high))


def summarise(results: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Summary of per-trial outcome dicts: trials, success_rate, ci95, counts per class, means.

    Rows with an ``error`` (a trial whose simulation failed) are not outcomes: they are counted
    in ``errors`` and left out of ``trials`` and every rate (``success_rate`` is None when no
    trial gave an outcome).
    """
    errors = [r for r in results if r.get("error")]
    results = [r for r in results if not r.get("error")]
    n = len(results)
    counts = {c: 0 for c in OUTCOMES}
    for r in results:
        counts[r.get("outcome", "other") if r.get("outcome") in counts else "other"] += 1
    k = counts["success"]
    lo, hi = wilson_ci(k, n)
    out: dict[str, Any] = {
        "trials": n,
        "successes": k,
        "success_rate": (k / n) if n else None,
        "ci95": [lo, hi],
        "counts": counts,
        "errors": len(errors),
    }
    if n and all("outcome_strict" in r for r in results):  # the rigid-disc +-7.5 deg window, for comparison
        ks = sum(1 for r in results if r["outcome_strict"] == "success")
        out.update({"successes_strict": ks, "success_rate_strict": ks / n, "ci95_strict": list(wilson_ci(ks, n))})
    if n and any("at_rest" in r for r in results):
        out["at_rest"] = sum(1 for r in results if r.get("at_rest"))
    for key in ("orbit_deg", "turn_deg", "dist_R", "sim_wall_s"):
        vals = [float(r[key]) for r in results if key in r and r[key] is not None]
        if vals:
            out[f"mean_{key}"] = float(np.mean(vals))
    return out


class BatchedTrial:
    """:func:`run_trial` with one :class:`SceneCache` shared by every call (the trial function of a
    batched Monte Carlo run; for threads or this process, not for worker processes)."""

    __module__ = "donuts_mj.primitives.montecarlo"
    __qualname__ = "BatchedTrial"

    def __init__(self, scenes: SceneCache | None = None) -> None:
        self.scenes = scenes if scenes is not None else SceneCache()

    def __call__(self, params: Mapping[str, Any], seed: int) -> dict[str, Any]:
        return run_trial(params, seed, scenes=self.scenes)


def monte_carlo(
    params: Mapping[str, Any],
    trials: int,
    seed: int,
    out_dir: str | Path,
    *,
    name: str = "trials",
    options: RunnerOptions | None = None,
    label: str | None = None,
    ephemeral: bool = False,
    settings: Mapping[str, Any] | None = None,
    threads: int | None = None,
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """``trials`` runs of :func:`run_trial` through ``donuts_core.sweep.Sweep`` (resumable store in out_dir;
    ``ephemeral``: out_dir is a temporary folder the caller removes, not named in messages;
    ``settings``: recorded in the manifest, a ``--resume`` with others is refused).

    ``threads``: batched, on this many threads of this process (module docstring) instead of the
    options' worker processes. A trial that raised is a row with ``error`` (and no outcome);
    ``summary["errors"]`` counts them.
    """
    from donuts_core.sweep import Sweep

    fn: Callable[..., dict[str, Any]] = run_trial
    if threads is not None:
        options = dataclasses.replace(options or RunnerOptions(), threads=int(threads), scheduler=None)
        fn = BatchedTrial()
    sweep = Sweep(
        fn,
        [dict(params)] * int(trials),  # one dict: the sweep checks and hashes it once
        Path(out_dir),
        name=name,
        sweep_seed=int(seed),
        ephemeral=ephemeral,
        settings=settings or {},
    )
    run = sweep.run(options, label=label)
    rows = []
    for r in run.results:
        if r.ok:
            rows.append({"trial": r.index, "seed": r.seed, **(r.result or {})})
        else:
            rows.append({"trial": r.index, "seed": r.seed, "error": r.error})
    return rows, summarise(rows)
