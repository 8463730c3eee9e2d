"""Command-line argument handling shared by the ``donuts`` command and the experiments.

* :class:`ArgumentParser`: an ``argparse`` parser whose usage errors are one line
  (``PROG: error: MESSAGE (see PROG --help)``, exit status 2) and whose ``--help`` shows every
  option's default (:class:`DefaultsHelpFormatter`).
* Value types that refuse what no option can mean, at parse time, naming the option: NaN and
  infinity (:func:`finite_float`, and every float type below builds on it), negative counts.

Every float option of every command and experiment uses one of these types (``tests/test_cli_contract.py``
checks it).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from typing import Any, NoReturn

#: type -> (lowest, highest) value it accepts (None: no bound on that side); :func:`bounds_of`.
_BOUNDS: dict[Callable[[str], Any], tuple[float | None, float | None]] = {}


def bounds_of(kind: Any) -> tuple[float | None, float | None] | None:
    """The range an option type of this module accepts, ``(low, high)`` with None for an open side;
    None for a type that is not one of them. The contract tests draw values from it, and check that
    every count has an upper bound."""
    return _BOUNDS.get(kind)


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """``ArgumentDefaultsHelpFormatter`` that leaves alone a help text that already names its
    default (``"... (default 10)"``), and says nothing for flags and for a default of None (whose
    help text must then say what happens when the option is not given)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "default" in text.lower() or action.default is None or action.default is argparse.SUPPRESS:
            return text
        if action.nargs == 0:  # a flag (store_true, ...): nothing to show
            return text
        if isinstance(action.default, (list, tuple)) and not action.default:
            return text + " (default: none)"
        return text + " (default: %(default)s)"


class ArgumentParser(argparse.ArgumentParser):
    """An ``argparse.ArgumentParser`` with one-line usage errors and defaults in ``--help``."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", DefaultsHelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: error: {message} (see {self.prog} --help)", file=sys.stderr)
        raise SystemExit(2)


def _number(text: str, kind: Callable[[str], Any], what: str) -> Any:
    try:
        return kind(text)
    except (TypeError, ValueError, OverflowError):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None


def finite_float(text: str) -> float:
    """A float that is not NaN or infinite (``--C nan`` is refused at parse time)."""
    value = _number(text, float, "a number")
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def nonneg_float(text: str) -> float:
    """A finite float >= 0."""
    value = finite_float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return value


def positive_float(text: str) -> float:
    """A finite float > 0."""
    value = finite_float(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return value


def float_at_most(limit: float) -> Callable[[str], float]:
    """A finite float in (0, limit] (a factor that would make a run last for ever beyond ``limit``)."""

    def parse(text: str) -> float:
        value = positive_float(text)
        if value > limit:
            raise argparse.ArgumentTypeError(f"must be <= {limit:g}, got {text!r}")
        return value

    parse.__name__ = f"float_at_most_{limit:g}"
    _BOUNDS[parse] = (0.0, limit)
    return parse


def nonneg_int(text: str) -> int:
    """An integer >= 0 (a count: retries, re-plans, a seed)."""
    value = _number(text, int, "an integer")
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """An integer >= 1 (a number of trials, configurations, moves)."""
    value = _number(text, int, "an integer")
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
    return value


def int_at_most(limit: int) -> Callable[[str], int]:
    """An integer in [1, limit] (a size that would exhaust memory beyond ``limit``)."""
    return int_between(1, limit)


def int_between(low: int, high: int, why_low: str = "") -> Callable[[str], int]:
    """An integer in [low, high]; ``why_low`` is said after a value below ``low``."""

    def parse(text: str) -> int:
        value = _number(text, int, "an integer")
        if value < low:
            reason = f" ({why_low})" if why_low else ""
            raise argparse.ArgumentTypeError(f"must be >= {low}{reason}, got {text!r}")
        if value > high:
            raise argparse.ArgumentTypeError(f"must be <= {high}, got {text!r}")
        return value

    parse.__name__ = f"int_at_most_{high}" if low == 1 else f"int_between_{low}_{high}"
    _BOUNDS[parse] = (low, high)
    return parse


_BOUNDS.update(
    {
        finite_float: (None, None),
        nonneg_float: (0.0, None),
        positive_float: (0.0, None),
        nonneg_int: (0, None),
        positive_int: (1, None),
    }
)


def profile_name(text: str) -> str:
    """A ``--profile``: a shipped profile's name or a TOML file; empty text is refused (it would
    otherwise be read as the current folder, ``.``)."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"expected a profile name or FILE.toml, got {text!r}")
    return text


#: The largest collective a command plans (``donuts plan``, ``donuts run``, a scenario file):
#: ten times the paper's scaling study (1000 modules). Setting up the largest TS1-TS4 takes 3-7 s
#: (2026-12-25, 2 cores at load 6-8; every step linear in N), shown as a progress Stage; beyond
#: this the planners' searches, not the set-up, run for hours (``planners.scenarios.validate_scenario``
#: refuses a larger scenario file the same way).
MAX_MODULES = 10_000
#: ``--modules``: 2 .. MAX_MODULES (a collective needs two modules to move at all).
module_count = int_between(2, MAX_MODULES, "a collective needs at least 2 modules")
#: The largest collective ``donuts model`` compiles into one MuJoCo model (every module dynamic):
#: its compile time and memory grow faster than linearly (100 modules: 3 s, 0.24 GB; 200: 14 s,
#: 0.49 GB; 400: 60 s, 1.3 GB on one core); the executor simulates only a mover's neighbourhood,
#: so plans are not bound by it.
MAX_MODEL_MODULES = 200
#: ``donuts model --modules``: 2 .. MAX_MODEL_MODULES.
model_module_count = int_between(2, MAX_MODEL_MODULES, "a collective needs at least 2 modules")

#: Trials of one Monte Carlo run (``primitive --trials``, ``tune --trials``, ``calibrate bench
#: --trials`` / ``--confirm-trials``): a trial is 0.3-2 s of one core, so 100 000 is a day or more
#: of a workstation. Beyond it the run never ends in practice, and setting it up alone fills memory
#: (10^12 trials: 2.7 GB after 25 s, nothing printed).
MAX_TRIALS = 100_000
trial_count = int_between(1, MAX_TRIALS)


def check_sweep_size(what: str, total: int) -> None:
    """Refuse a product of options (candidates x trials) beyond MAX_TRIALS trials in one sweep, in
    one line naming the options (``tune --popsize 100000 --trials 100000`` sat silent setting up
    6 x 10^10 trials)."""
    if total > MAX_TRIALS:
        from donuts_core.errors import DonutsError

        raise DonutsError(f"{what} = {total} trials in one sweep; at most {MAX_TRIALS} (donuts_core.args.MAX_TRIALS)")


#: Sizes of a search (``tune --popsize / --generations / --top``, ``calibrate bench --batch /
#: --generations / --confirm``): each unit is at least one trial, so MAX_TRIALS bounds them too.
search_size = int_between(1, MAX_TRIALS)
#: ``tune --generations``: 0 (the initial population only) .. MAX_TRIALS.
generation_count = int_between(0, MAX_TRIALS)
#: Moves of one plan or execution (``plan --max-moves``, ``execute --max-moves``): the largest
#: plans of the scaling study (1000 modules) have tens of thousands of moves.
MAX_MOVES = 1_000_000
move_count = int_between(1, MAX_MOVES)
#: ``plan --state-cap``: states of one search; each is kept in memory (tens of bytes a module),
#: so 10^7 states of a 100-module collective is already several GB.
MAX_STATE_CAP = 10_000_000
state_cap = int_between(1, MAX_STATE_CAP)
#: Retries, re-plans and repair moves of one execution (``execute --max-retries / --max-replans /
#: --repair-moves``): each retry or re-plan is a simulated move or a planner run, so a run that
#: needs more than this is a run that does not work.
MAX_RECOVERIES = 10_000
recovery_count = int_between(0, MAX_RECOVERIES)
#: Threads of one process (``primitive --threads``, ``execute --lookahead``): as ``--workers``.
MAX_THREADS = 1024
thread_count = int_between(1, MAX_THREADS)

#: ``donuts primitive --time-scale``: the schedule stretched at most 100 x (the tuner searches 0.5-3).
time_scale_factor = float_at_most(100.0)

#: The float types: a float option of a command or experiment uses one of these.
FLOAT_TYPES = (finite_float, nonneg_float, positive_float, time_scale_factor)
#: The integer types (``int`` itself is allowed where any integer makes sense).
INT_TYPES = (
    nonneg_int,
    positive_int,
    module_count,
    model_module_count,
    trial_count,
    search_size,
    generation_count,
    move_count,
    state_cap,
    recovery_count,
    thread_count,
)
