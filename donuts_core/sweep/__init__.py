"""The resumable sweep runner: independent trials on local processes or a Dask cluster, one results
store per sweep, ``--resume`` (docs/sweeps.md)."""

from donuts_core.sweep.runner import *  # noqa: F401,F403  (split into modules in the next step)
from donuts_core.sweep.runner import __all__  # noqa: F401
