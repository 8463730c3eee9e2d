"""DONUTs in MuJoCo: the physical model of compliant planar modular robots (Wilson et al. 2020).

The public API, importable from here (``import donuts_mj as dm``); each name is loaded from its
subpackage on first use, so ``import donuts_mj`` alone (and ``donuts plan``) loads no MuJoCo.
The map of the subpackages is ``docs/architecture.md``; a worked example is ``docs/tutorial.md``.
"""

from __future__ import annotations

from importlib import import_module
from importlib.metadata import PackageNotFoundError, version
from typing import Any

try:
    __version__ = version("donuts-sim")
except PackageNotFoundError:  # pragma: no cover - a source tree that is not installed
    __version__ = "0+unknown"

#: public name -> the module that defines it
_API: dict[str, str] = {
    # model
    "Profile": "donuts_mj.model.params",
    "load_profile": "donuts_mj.model.params",
    "Layout": "donuts_mj.model.collective",
    "CompiledCollective": "donuts_mj.model.collective",
    "build_collective": "donuts_mj.model.collective",
    "collective_spec": "donuts_mj.model.collective",
    "module_spec": "donuts_mj.model.module",
    "ContactProbe": "donuts_mj.model.readback",
    "module_centres_m": "donuts_mj.model.readback",
    "module_orientations_rad": "donuts_mj.model.readback",
    "touching_connectors": "donuts_mj.model.readback",
    # magnets
    "SEPParams": "donuts_mj.magnets.law",
    "sep_forces": "donuts_mj.magnets.law",
    "NORTH": "donuts_mj.magnets.law",
    "SOUTH": "donuts_mj.magnets.law",
    "OFF": "donuts_mj.magnets.law",
    "SEPBank": "donuts_mj.magnets.bank",
    # stepping
    "Simulation": "donuts_mj.sim",
    "PhysicsInstability": "donuts_mj.sim",
    # primitives
    "Primitive": "donuts_mj.primitives.schedules",
    "build_primitive": "donuts_mj.primitives.schedules",
    "TrialParams": "donuts_mj.primitives.trial",
    "trial_params": "donuts_mj.primitives.trial",
    "run_trial": "donuts_mj.primitives.trial",
    "classify": "donuts_mj.primitives.outcome",
    "monte_carlo": "donuts_mj.primitives.montecarlo",
    "summarise": "donuts_mj.primitives.montecarlo",
    # execution
    "Executor": "donuts_mj.execution.executor",
    "ExecutorSettings": "donuts_mj.execution.settings",
    "execute_plan": "donuts_mj.execution.run",
    # recording
    "Recording": "donuts_mj.recording.rerun_log",
}
_ALIASES = {"build_primitive": "build"}

__all__ = sorted(_API) + ["__version__"]


def __getattr__(name: str) -> Any:
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'donuts_mj' has no attribute {name!r}")
    value = getattr(import_module(module), _ALIASES.get(name, name))
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
