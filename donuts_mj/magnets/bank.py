"""The capacitor bank of each module as a pulse scheduler: queued pulses change SEP levels
(ramped over each 75 ms charge, or as steps) through the charge response of ``law``."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np

from donuts_core.constants import BANK_VOLTAGE_V, CAPACITANCE_F, N_CONNECTORS
from donuts_core.errors import DonutsError
from donuts_mj.magnets.law import PULSE_KINDS, SEPParams, _response

_TIME_EPS_S = 1e-9  # s, tolerance when comparing pulse end times with the current time


@dataclass(frozen=True)
class Discharge:
    """One capacitor-bank discharge of one module into one or several of its SEPs (queued by the bank)."""

    start_s: float  # s
    end_s: float  # s, when the level change has happened
    module: int
    seps: tuple[int, ...]
    kind: int  # NORTH, SOUTH or OFF


class SEPBank:
    """Magnetisation levels of a whole collective and the pulses that change them (no MuJoCo).

    Each module has one capacitor bank, so its pulses run one after another (a pulse asked for
    while the bank is busy starts when it frees up); one pulse may discharge into several SEPs of
    the module at once (paper 3.1, Fig. 2B) and costs one bank charge.

    Timing: the bank charges for ``pulse_s`` and then discharges in a few ms (RC ~ 1 mF x a few
    ohm), so by default (``ramp=False``) a pulse changes the level as a step at its end. With
    ``ramp=True`` the level moves linearly from its old to its new value over the pulse instead
    (continuous in time; gentler on the dynamics).
    """

    def __init__(
        self,
        n_modules: int,
        params: SEPParams,
        initial_levels: np.ndarray | None = None,
        *,
        ramp: bool = False,
    ) -> None:
        if int(n_modules) != n_modules or n_modules < 1:
            raise DonutsError(f"SEPBank: n_modules must be an integer >= 1, got {n_modules!r}")
        self.n_modules = int(n_modules)
        self.params = params
        self.ramp = bool(ramp)
        shape = (self.n_modules, N_CONNECTORS)
        if initial_levels is None:
            base = np.zeros(shape)
        else:
            base = np.array(initial_levels, dtype=float)
            if base.shape != shape:
                raise DonutsError(f"SEPBank: initial_levels must have shape {shape}, got {base.shape}")
            if not np.all(np.isfinite(base)) or np.any(np.abs(base) > 1.0):
                raise DonutsError("SEPBank: initial levels must be finite numbers in [-1, 1]")
        self._base = base  # levels after every completed pulse
        self._levels = base.copy()  # levels at the current time (ramps included)
        self._t = 0.0  # s, time of the last advance
        self._busy_until = np.zeros(self.n_modules)  # s
        self._queues: dict[int, deque[Discharge]] = {}
        self._charges = np.zeros(self.n_modules, dtype=np.int64)
        self._next_end = math.inf  # s, earliest end of a pending pulse
        self._ramp_cache: dict[int, tuple[Discharge, np.ndarray, np.ndarray]] = {}  # per module
        self._version = 0  # incremented whenever a level changes

    @property
    def version(self) -> int:
        """A counter that changes whenever any level changes (lets a stepper skip re-reading)."""
        return self._version

    # -- state ---------------------------------------------------------------------------------
    @property
    def levels(self) -> np.ndarray:
        """1, (n_modules, 12) magnetisation levels at the current time (a copy)."""
        return self._levels.copy()

    @property
    def time_s(self) -> float:
        """s, the time the bank was last advanced to."""
        return self._t

    @property
    def charges_per_module(self) -> np.ndarray:
        """(n_modules,) int, capacitor-bank charges spent so far (completed pulses)."""
        return self._charges.copy()

    def energy_J(self, C: float = CAPACITANCE_F, V: float = BANK_VOLTAGE_V) -> np.ndarray:
        """J, (n_modules,) energy drawn so far: 0.5 C V^2 per bank charge (paper 3.7).

        C in F, V in V (defaults: the paper's 1 mF bank at 26 V, 0.338 J per charge).
        """
        if not (C > 0 and V > 0):
            raise DonutsError("energy_J: C and V must be > 0")
        return 0.5 * C * V**2 * self._charges.astype(float)

    def busy_until(self, module: int) -> float:
        """s, when the module's capacitor bank has finished every pulse scheduled so far."""
        self._check_module(module)
        return max(float(self._busy_until[module]), self._t)

    @property
    def pending(self) -> int:
        """Number of scheduled pulses that have not completed yet."""
        return sum(len(q) for q in self._queues.values())

    # -- commands ------------------------------------------------------------------------------
    def schedule(self, t_start: float, module: int, sep: int | Sequence[int], kind: int, count: int = 1) -> None:
        """Queue ``count`` pulses of ``kind`` into ``sep`` (one index or several) of ``module``.

        The pulses run back to back, ``pulse_s`` each, starting at ``t_start`` (s) or when the
        module's bank frees up, whichever is later.
        """
        self._check_module(module)
        # np.isscalar: a float index is refused below by name, not by tuple()
        seps = (cast(int, sep),) if np.isscalar(sep) else tuple(cast(Sequence[int], sep))
        if not seps or len(set(seps)) != len(seps):
            raise DonutsError(f"schedule: give one or more distinct SEP indices, got {sep!r}")
        for s in seps:
            if isinstance(s, bool) or int(s) != s or not 0 <= s < N_CONNECTORS:
                raise DonutsError(f"schedule: SEP index must be an integer in 0..{N_CONNECTORS - 1}, got {s!r}")
        if kind not in PULSE_KINDS:
            raise DonutsError(f"schedule: pulse kind must be NORTH (+1), SOUTH (-1) or OFF (0), got {kind!r}")
        if isinstance(count, bool) or int(count) != count or count < 1:
            raise DonutsError(f"schedule: count must be an integer >= 1, got {count!r}")
        if not math.isfinite(t_start) or t_start < self._t - _TIME_EPS_S:
            raise DonutsError(f"schedule: a pulse cannot start at {t_start} s, before the bank's time {self._t} s")
        start = max(float(t_start), float(self._busy_until[module]))
        queue = self._queues.setdefault(int(module), deque())
        seps_int = tuple(int(s) for s in seps)
        for _ in range(int(count)):
            end = start + self.params.pulse_s
            queue.append(Discharge(start, end, int(module), seps_int, int(kind)))
            start = end
        self._busy_until[module] = start
        self._next_end = min(self._next_end, queue[0].end_s)

    def advance(self, t: float) -> None:
        """Apply every pulse that has completed by time ``t`` (s); ``t`` never goes back."""
        if not math.isfinite(t) or t < self._t - _TIME_EPS_S:
            raise DonutsError(f"advance: time must not go back (at {self._t} s, asked {t} s)")
        self._t = max(self._t, float(t))
        if not self.ramp and self._t + _TIME_EPS_S < self._next_end:
            return  # nothing completes before the earliest pulse end
        done = []
        next_end = math.inf
        for module, queue in self._queues.items():
            while queue and queue[0].end_s <= self._t + _TIME_EPS_S:
                self._apply(queue.popleft())
            if not queue:
                done.append(module)
                continue
            next_end = min(next_end, queue[0].end_s)
            p = queue[0]
            if self.ramp and p.start_s < self._t:
                idx = list(p.seps)
                old, new = self._ramp_ends(p)
                frac = (self._t - p.start_s) / (p.end_s - p.start_s)
                self._levels[module, idx] = old + frac * (new - old)
                self._version += 1
        for module in done:
            del self._queues[module]
        self._next_end = next_end

    # -- internals -----------------------------------------------------------------------------
    def _ramp_ends(self, pulse: Discharge) -> tuple[np.ndarray, np.ndarray]:
        """Levels of the pulse's SEPs before and after it (computed once per pulse)."""
        cached = self._ramp_cache.get(pulse.module)
        if cached is None or cached[0] is not pulse:
            old = self._base[pulse.module, list(pulse.seps)]
            cached = (pulse, old, _response(old, pulse.kind, self.params.pulse_gain))
            self._ramp_cache[pulse.module] = cached
        return cached[1], cached[2]

    def _apply(self, pulse: Discharge) -> None:
        idx = list(pulse.seps)
        new = _response(self._base[pulse.module, idx], pulse.kind, self.params.pulse_gain)
        self._base[pulse.module, idx] = new
        self._levels[pulse.module, idx] = new
        self._charges[pulse.module] += 1
        self._version += 1

    def _check_module(self, module: int) -> None:
        if isinstance(module, bool) or int(module) != module or not 0 <= module < self.n_modules:
            raise DonutsError(f"module index must be an integer in 0..{self.n_modules - 1}, got {module!r}")
