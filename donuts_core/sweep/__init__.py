"""The resumable sweep runner: independent trials on local processes or a Dask cluster, one results
store per sweep, ``--resume`` (docs/sweeps.md).

Modules: ``trials`` (seeds, results, running one trial), ``backends`` (options, executors),
``store`` (results store, lock), ``runner`` (:class:`Sweep`).
"""

from donuts_core.sweep.backends import RunnerOptions, add_runner_arguments, default_workers, open_executor
from donuts_core.sweep.runner import Sweep, SweepRun, SweepSummary, synthetic_trial
from donuts_core.sweep.store import ResultStore, SweepLock, load_results
from donuts_core.sweep.trials import Trial, TrialResult, trial_seed

__all__ = [
    "Trial",
    "TrialResult",
    "RunnerOptions",
    "SweepSummary",
    "SweepRun",
    "Sweep",
    "SweepLock",
    "ResultStore",
    "trial_seed",
    "add_runner_arguments",
    "open_executor",
    "load_results",
    "synthetic_trial",
    "default_workers",
]
