"""Whether the magnet path's compiled (numba) kernels are used, and a lazy loader for them.

The kernels (``donuts_mj.magnets._numba``) repeat, one pair or one row at a time, the arithmetic of
the numpy code they replace (``donuts_mj.magnets.law.SEPForceField._pairs_numpy``, the wrench and the
guard in ``donuts_mj.sim.Simulation``): same formulas, same order of the sums, so they agree with
the numpy path to rounding (a few 1e-15 relative; ``tests/test_sep_numba.py``).

They are used unless numba cannot be imported or the environment variable ``DONUTS_NO_NUMBA`` is
set to anything but "" or "0" (read at the first :func:`kernels` call); the callers then run
their numpy code. numba is imported only when a magnet field or a simulation is first made.

Compile cost: ``cache=True`` keeps the machine code in ``donuts_mj/__pycache__``, so only the
first process after a change of ``_numba.py`` (or of numba) compiles (about 3 s on the 2-core
machine); later processes import numba and load the cache (about 0.9 s, once per process, paid
when the first ``SEPForceField`` or ``Simulation`` is made).
"""

from __future__ import annotations

import os
from types import ModuleType

_UNSET = object()
_kernels: object = _UNSET
_why = ""


def kernels() -> ModuleType | None:
    """The kernel module, or None when the numpy code must be used (see :func:`why_disabled`)."""
    global _kernels, _why
    if _kernels is _UNSET:
        if os.environ.get("DONUTS_NO_NUMBA", "").strip() not in ("", "0"):
            _kernels, _why = None, "DONUTS_NO_NUMBA is set"
        else:
            try:
                from donuts_mj.magnets import _numba
            except ImportError as exc:
                _kernels, _why = None, f"numba is not importable ({exc})"
            else:
                _kernels = _numba
    return _kernels  # type: ignore[return-value]


def enabled() -> bool:
    """True when the compiled kernels are used."""
    return kernels() is not None


def why_disabled() -> str:
    """Empty when the kernels are used, else why not."""
    kernels()
    return _why


def warm_up() -> float:
    """Compile or load every kernel now; returns the seconds it took (0.0 when they are off)."""
    k = kernels()
    return 0.0 if k is None else k.warm_up()
