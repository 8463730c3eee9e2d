"""Calibrate the uncertain constants against the paper's bench result, and evaluate findings held out.

Calibration set (the only data fitted): rotation-translation succeeded 48 of 50 times on the bench,
with no external force and the battery's weight on board (paper 3.2). The constants the paper does
not measure (``models/calibration/bench_space.toml``: table and module friction, board damping,
contact softness, each with its physical range and the source of that range) are searched on top
of the already-fitted k_s, bar pull and charges.

Method:

1. **Search**: Bayesian optimisation (optuna's TPE sampler, seeded) in generations: each
   generation asks ``batch`` candidates, runs them as one resumable ``donuts_core.sweep.Sweep``
   (``gen000``, ``gen001``, ...) of ``trials`` rotation-translations each on the SAME seeds (common
   random numbers: every candidate sees the same manufacturing spread and start jitter), and tells
   the optimiser the log-likelihood of the bench count, ``48 log p + 2 log(1 - p)`` with
   ``p = (k + 1/2) / (K + 1)`` for k successes of K.
2. **Confirmation**: the ``confirm`` best distinct candidates are run again with ``confirm_trials``
   trials on fresh seeds (never used by the search), as one sweep ``confirm``.
3. **Plausible set**: every confirmed candidate whose count is consistent with 48/50 at 95 %
   (two-sided Fisher exact test, p > 0.05). The chosen point is the plausible candidate with the
   highest likelihood on the confirmation seeds; which constants the set pins down is read from
   the span of each constant over the plausible set against its range, and from optuna's fANOVA
   importances of the search.
4. ``bench.toml``: the nominal profile with the chosen values, each marked
   ``CALIBRATED: donuts calibrate bench`` with its value and bounds.

Validation (:func:`validate`, never part of the fit): the paper's other findings, each with >= 50
trials on seeds used by neither the search nor the confirmation, at the chosen profile and over
the plausible set.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

from donuts_core.errors import DonutsError, TrialsFailed
from donuts_core.sweep import RunnerOptions, Sweep, trial_seed

#: The bench's calibration result (paper 3.2): rotation-translation 48 of 50.
BENCH_SUCCESSES, BENCH_TRIALS = 48, 50
#: A candidate is plausible when its count is consistent with the bench at this level (Fisher).
PLAUSIBLE_ALPHA = 0.05
#: Seed offsets: the search, the confirmation and the validation never share a trial seed.
CONFIRM_SEED_OFFSET, VALIDATE_SEED_OFFSET = 1000, 2000


@dataclass(frozen=True)
class Bound:
    """One uncertain constant: its profile key, its physical range and where the range comes from."""

    key: str
    low: float
    high: float
    log: bool
    source: str

    def contains(self, value: float) -> bool:
        return self.low <= value <= self.high


def load_space(path: str | Path | None = None) -> tuple[Bound, ...]:
    """The search space (default: the shipped ``models/calibration/bench_space.toml``)."""
    if path is None:
        text = resources.files("donuts_mj.models").joinpath("calibration").joinpath("bench_space.toml").read_text()
        where = "bench_space.toml"
    else:
        where = str(path)
        try:
            text = Path(path).read_text(encoding="utf-8")
        except OSError as exc:
            raise DonutsError(f"cannot read the search space {where}: {exc.strerror}") from None
        except UnicodeDecodeError as exc:
            raise DonutsError(f"search space {where} is not a text file (byte {exc.start} is not UTF-8)") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DonutsError(f"search space {where} is not valid TOML: {exc}") from None
    bounds = []
    for section, table in raw.items():
        for name, entry in table.items():
            key = f"{section}.{name}"
            try:
                lo, hi = float(entry["low"]), float(entry["high"])
                source = str(entry["source"]).strip()
            except (KeyError, TypeError, ValueError):
                raise DonutsError(f'{where}: {key} must be {{ low = ..., high = ..., source = "..." }}') from None
            log = bool(entry.get("log", False))
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi) or (log and lo <= 0) or not source:
                raise DonutsError(f"{where}: {key} needs finite low < high (> 0 when log) and a source")
            bounds.append(Bound(key, lo, hi, log, source))
    if not bounds:
        raise DonutsError(f"search space {where} names no constant")
    _check_keys(bounds)
    return tuple(bounds)


def _check_keys(bounds: Sequence[Bound]) -> None:
    """Every key must be a profile parameter the nominal profile accepts at its bounds."""
    from donuts_mj.model.params import load_profile

    nominal = load_profile("nominal")
    for b in bounds:
        for value in (b.low, b.high):
            nominal.with_overrides({b.key: value})  # ProfileError names a bad key or value


# ------------------------------------------------------------------------------------------------
# Scoring
# ------------------------------------------------------------------------------------------------


def log_likelihood(successes: int, trials: int) -> float:
    """Log-likelihood of the bench count (48/50) at the rate this candidate showed (k of K)."""
    p = (successes + 0.5) / (trials + 1.0)
    return BENCH_SUCCESSES * math.log(p) + (BENCH_TRIALS - BENCH_SUCCESSES) * math.log(1.0 - p)


def consistent_with_bench(successes: int, trials: int) -> float:
    """Two-sided Fisher exact p-value of k/K against the bench's 48/50."""
    from scipy.stats import fisher_exact

    table = [[successes, trials - successes], [BENCH_SUCCESSES, BENCH_TRIALS - BENCH_SUCCESSES]]
    return float(fisher_exact(table).pvalue)


@dataclass
class Evaluation:
    """One candidate's result on one set of seeds."""

    stage: str  # "gen003", "confirm"
    candidate: int
    values: dict[str, float]
    successes: int
    trials: int
    counts: dict[str, int] = field(default_factory=dict)

    @property
    def rate(self) -> float:
        return self.successes / self.trials if self.trials else float("nan")

    @property
    def log_likelihood(self) -> float:
        return log_likelihood(self.successes, self.trials)

    @property
    def fisher_p(self) -> float:
        return consistent_with_bench(self.successes, self.trials)

    def to_json(self) -> dict[str, Any]:
        return {
            "stage": self.stage,
            "candidate": self.candidate,
            "values": self.values,
            "successes": self.successes,
            "trials": self.trials,
            "rate": self.rate,
            "log_likelihood": self.log_likelihood,
            "fisher_p": self.fisher_p,
            "counts": self.counts,
        }


# ------------------------------------------------------------------------------------------------
# Running candidates
# ------------------------------------------------------------------------------------------------


def calibration_trial(params: Mapping[str, Any], seed: int) -> dict[str, Any]:
    """One rotation-translation of a candidate on the common seed ``params["mc_seed"]``."""
    from donuts_mj.primitives.trial import run_trial

    p = dict(params)
    s = int(p.pop("mc_seed", seed))
    p.pop("candidate", None)
    out = run_trial(p, s)
    return {k: out[k] for k in ("outcome", "orbit_deg", "turn_deg", "dist_R")}


def _trial_params(values: Mapping[str, float], base: Mapping[str, Any]) -> dict[str, Any]:
    from donuts_mj.primitives.trial import trial_params

    overrides = {**dict(base.get("overrides", {})), **{k: float(v) for k, v in values.items()}}
    return trial_params("rotation-translation", **{**dict(base), "overrides": overrides})


def run_candidates(
    out: Path,
    stage: str,
    candidates: Sequence[Mapping[str, float]],
    seeds: Sequence[int],
    base: Mapping[str, Any],
    options: RunnerOptions,
    sweep_seed: int,
    settings: Mapping[str, Any] | None = None,
) -> list[Evaluation]:
    """Every candidate on every seed, as one resumable sweep named ``stage`` (``settings``: recorded
    in its manifest, so that ``--resume`` with other search settings is refused, naming the setting).

    Raises :class:`TrialsFailed` (exit status 1) if a trial raised: an error, never an outcome."""
    plist: list[dict[str, Any]] = []
    for c, values in enumerate(candidates):
        p = _trial_params(values, base)
        plist.extend({**p, "candidate": c, "mc_seed": int(s)} for s in seeds)
    run = Sweep(calibration_trial, plist, out, name=stage, sweep_seed=sweep_seed, settings=dict(settings or {})).run(
        options, label=f"calibrate {stage}"
    )
    evaluations = []
    for c, values in enumerate(candidates):
        rows = [r for r in run.results if r.params.get("candidate") == c]
        bad = [r for r in rows if not r.ok]
        if bad:
            raise TrialsFailed(
                f"calibrate {stage}: {len(bad)} trial(s) of candidate {c} failed (first: {bad[0].error}); "
                f"they are recorded in {out}: fix the cause and rerun with --resume"
            )
        counts: dict[str, int] = {}
        for r in rows:
            oc = (r.result or {}).get("outcome", "other")
            counts[oc] = counts.get(oc, 0) + 1
        evaluations.append(Evaluation(stage, c, dict(values), counts.get("success", 0), len(rows), counts))
    return evaluations


# ------------------------------------------------------------------------------------------------
# The search
# ------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SearchSettings:
    """Everything that changes the calibration's result (all of it goes into the run's manifest)."""

    trials: int = 16  # per candidate and generation, common seeds
    batch: int = 4  # candidates per generation
    generations: int = 12
    confirm: int = 6  # best distinct candidates re-run on fresh seeds
    confirm_trials: int = 50
    seed: int = 0
    profile: str = "nominal"
    space: str = ""  # a search-space file, "" = the shipped one

    def check(self) -> None:
        for name in ("trials", "batch", "generations", "confirm", "confirm_trials"):
            if getattr(self, name) < 1:
                raise DonutsError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(self, name)}")
        if self.seed < 0:
            raise DonutsError(f"--seed must be >= 0, got {self.seed}")
        from donuts_core.args import check_sweep_size

        check_sweep_size(f"--batch {self.batch} x --trials {self.trials}", self.batch * self.trials)
        check_sweep_size(
            f"--confirm {self.confirm} x --confirm-trials {self.confirm_trials}", self.confirm * self.confirm_trials
        )


@dataclass
class Calibration:
    """The result: every evaluation, the plausible set, the chosen point, importances."""

    settings: SearchSettings
    space: tuple[Bound, ...]
    search: list[Evaluation]
    confirmed: list[Evaluation]
    importances: dict[str, float]

    @property
    def plausible(self) -> list[Evaluation]:
        return [e for e in self.confirmed if e.fisher_p > PLAUSIBLE_ALPHA]

    @property
    def chosen(self) -> Evaluation | None:
        pool = self.plausible or []
        return max(pool, key=lambda e: (e.log_likelihood, -e.candidate)) if pool else None

    @property
    def best_confirmed(self) -> Evaluation:
        return max(self.confirmed, key=lambda e: (e.log_likelihood, -e.candidate))

    def spans(self) -> dict[str, dict[str, float | None]]:
        """Per constant: its range and the part of it the plausible set covers (fraction of the
        range, on a log scale for log constants): small = pinned down, near 1 = left free."""
        out = {}
        for b in self.space:
            vals = [e.values[b.key] for e in self.plausible]
            if not vals:
                out[b.key] = {
                    "low": b.low,
                    "high": b.high,
                    "plausible_min": None,
                    "plausible_max": None,
                    "covered_fraction": None,
                }
                continue
            lo, hi = min(vals), max(vals)
            if b.log:
                frac = (math.log(hi) - math.log(lo)) / (math.log(b.high) - math.log(b.low))
            else:
                frac = (hi - lo) / (b.high - b.low)
            out[b.key] = {
                "low": b.low,
                "high": b.high,
                "plausible_min": lo,
                "plausible_max": hi,
                "covered_fraction": frac,
            }
        return out

    def to_json(self) -> dict[str, Any]:
        chosen = self.chosen
        return {
            "bench": {"successes": BENCH_SUCCESSES, "trials": BENCH_TRIALS, "primitive": "rotation-translation"},
            "settings": self.settings.__dict__,
            "space": [b.__dict__ for b in self.space],
            "search": [e.to_json() for e in self.search],
            "confirmed": [e.to_json() for e in self.confirmed],
            "plausible": [e.to_json() for e in self.plausible],
            "chosen": None if chosen is None else chosen.to_json(),
            "best_confirmed": self.best_confirmed.to_json(),
            "spans": self.spans(),
            "importances": self.importances,
        }


def _distributions(space: Sequence[Bound]) -> dict[str, Any]:
    import optuna

    return {b.key: optuna.distributions.FloatDistribution(b.low, b.high, log=b.log) for b in space}


def calibrate(
    out_dir: str | Path,
    settings: SearchSettings,
    options: RunnerOptions | None = None,
    log: Callable[[str], None] | None = None,
) -> Calibration:
    """Search, confirm, and return the :class:`Calibration` (each stage a resumable sweep in ``out_dir``)."""
    import optuna

    settings.check()
    space = load_space(settings.space or None)
    recorded = {**asdict(settings), "space_bounds": [asdict(b) for b in space]}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    log = log or (lambda s: print(s, file=sys.stderr, flush=True))
    base_opts = options or RunnerOptions()
    if not base_opts.resume and any(out.glob("gen*.trials.csv")):
        raise DonutsError(f"{out} already holds a calibration run: pass --resume to continue it, or use another --out")
    opts = RunnerOptions(
        workers=base_opts.workers, scheduler=base_opts.scheduler, resume=True, progress=base_opts.progress
    )
    base = {"profile": settings.profile}
    seeds = [trial_seed(settings.seed, k) for k in range(settings.trials)]
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.TPESampler(
        seed=settings.seed, n_startup_trials=settings.batch, multivariate=True, constant_liar=True
    )
    study = optuna.create_study(direction="maximize", sampler=sampler)
    dists = _distributions(space)
    search: list[Evaluation] = []
    for g in range(settings.generations):
        asked = [study.ask(dists) for _ in range(settings.batch)]
        candidates = [{k: float(t.params[k]) for k in dists} for t in asked]
        evals = run_candidates(out, f"gen{g:03d}", candidates, seeds, base, opts, settings.seed, recorded)
        for t, e in zip(asked, evals, strict=True):
            study.tell(t, e.log_likelihood)
        search.extend(evals)
        best = max(search, key=lambda e: e.log_likelihood)
        log(
            f"calibrate: generation {g}: best so far {best.successes}/{best.trials} "
            + ", ".join(f"{k} {v:.4g}" for k, v in best.values.items())
        )
    ranked, seen = [], set()
    for e in sorted(search, key=lambda e: -e.log_likelihood):
        key = json.dumps(e.values, sort_keys=True)
        if key not in seen:
            seen.add(key)
            ranked.append(e)
    top = ranked[: settings.confirm]
    confirm_seeds = [trial_seed(settings.seed + CONFIRM_SEED_OFFSET, k) for k in range(settings.confirm_trials)]
    confirmed = run_candidates(
        out,
        "confirm",
        [e.values for e in top],
        confirm_seeds,
        base,
        opts,
        settings.seed + CONFIRM_SEED_OFFSET,
        recorded,
    )
    importances: dict[str, float] = {}
    flat = len({e.log_likelihood for e in search}) == 1  # every candidate alike: importances say nothing
    if len(space) > 1 and len(study.trials) > len(space) and not flat:
        try:
            importances = {k: float(v) for k, v in optuna.importance.get_param_importances(study).items()}
        except (RuntimeError, ValueError, ImportError):  # a flat objective (every candidate equal)
            importances = {}
    return Calibration(settings, space, search, confirmed, importances)


# ------------------------------------------------------------------------------------------------
# Outputs
# ------------------------------------------------------------------------------------------------


def bench_profile_text(cal: Calibration, command: str) -> str:
    """``bench.toml``: the nominal profile with the chosen values, marked CALIBRATED with bounds."""
    from donuts_mj.model.params import NOT_PLAUSIBLE, render_profile

    chosen = cal.chosen or cal.best_confirmed
    status = (
        "plausible (Fisher p > 0.05 against 48/50)"
        if cal.chosen is not None
        else f"{NOT_PLAUSIBLE}: no candidate was consistent with 48/50; this is the best found"
    )
    by_key = {b.key: b for b in cal.space}

    def source(key: str, old: str) -> str:
        b = by_key[key]
        return (
            f"CALIBRATED: {command} (value {chosen.values[key]:.6g} within [{b.low:g}, {b.high:g}]; "
            f"{chosen.successes}/{chosen.trials} rotation-translations on the confirmation seeds, {status}; "
            f"nominal {old}; range: {b.source})"
        )

    header = (
        "# bench: the nominal profile with the constants the paper does not measure calibrated against\n"
        "# the bench's rotation-translation result (48/50, paper 3.2) by `donuts calibrate bench`\n"
        "# (donuts_mj/calibrate/bench.py, docs/calibration.md). Every other value is nominal.\n"
    )
    return render_profile("nominal", {k: round(v, 6) for k, v in chosen.values.items()}, source, header)


def report_markdown(cal: Calibration) -> str:
    """The calibration tables of docs/calibration.md (bounds, confirmed candidates, spans)."""
    lines = ["| constant | low | high | log | source of the range |", "|---|---|---|---|---|"]
    for b in cal.space:
        lines.append(f"| `{b.key}` | {b.low:g} | {b.high:g} | {'yes' if b.log else 'no'} | {b.source} |")
    lines += [
        "",
        "| candidate (confirmation, fresh seeds) | "
        + " | ".join(f"`{b.key}`" for b in cal.space)
        + " | successes | Fisher p vs 48/50 | plausible |",
        "|---|" + "---|" * len(cal.space) + "---|---|---|",
    ]
    for e in cal.confirmed:
        lines.append(
            f"| {e.candidate} | "
            + " | ".join(f"{e.values[b.key]:.4g}" for b in cal.space)
            + f" | {e.successes}/{e.trials} | {e.fisher_p:.3g} | {'yes' if e.fisher_p > PLAUSIBLE_ALPHA else 'no'} |"
        )
    lines += [
        "",
        "| constant | plausible set spans | fraction of its range | fANOVA importance (search) |",
        "|---|---|---|---|",
    ]
    for key, s in cal.spans().items():
        imp = cal.importances.get(key)
        span = "-" if s["plausible_min"] is None else f"{s['plausible_min']:.4g} - {s['plausible_max']:.4g}"
        frac = "-" if s["covered_fraction"] is None else f"{s['covered_fraction']:.2f}"
        lines.append(f"| `{key}` | {span} | {frac} | {'-' if imp is None else f'{imp:.2f}'} |")
    if not cal.importances:
        lines += [
            "",
            "No importances: every searched candidate gave the same count (a flat objective), or too few candidates.",
        ]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------------
# Validation (held out: run after the calibration is committed)
# ------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Finding:
    """One of the paper's findings the fit never sees (paper 3.2), as a primitive run.

    ``works``: the paper reports the move working (True) or failing (False); ``outcome``: for a
    failure, the failure the paper describes (the verdict also reports how often it occurs).
    """

    name: str
    primitive: str
    paper: str
    works: bool
    options: Mapping[str, Any] = field(default_factory=dict)  # trial_params keywords
    outcome: str | None = None


#: The held-out findings (paper 3.2). The load of "works under a compressive load" is not stated
#: in the paper; 0.3 N with synchronised switching is the smallest condition docs/primitives.md uses.
VALIDATION: tuple[Finding, ...] = (
    Finding("rotation", "rotation", "on-axis rotation works with the 4-step sequence", True),
    Finding(
        "gear_nominal",
        "gear",
        "gear-like motion fails at nominal weight, the module spinning on its own axis",
        False,
        outcome="spun",
    ),
    Finding(
        "gear_load",
        "gear",
        "gear-like motion works under an external compressive load",
        True,
        {"load_N": 0.3, "variant": "sync"},
    ),
    Finding("gear_half_mass", "gear", "gear-like motion works at about half the weight", True, {"mass_scale": 0.5}),
)


def verdict(finding: Finding, successes: int, trials: int) -> str:
    """ "agrees", "disagrees" or "undecided": the success rate's 95 % Wilson interval against 1/2
    (a move that "works" succeeds more often than not; one that "fails" less often than not)."""
    from donuts_mj.primitives.montecarlo import wilson_ci

    lo, hi = wilson_ci(successes, trials)
    if lo > 0.5:
        return "agrees" if finding.works else "disagrees"
    if hi < 0.5:
        return "disagrees" if finding.works else "agrees"
    return "undecided"


def validate(
    profile: str,
    out_dir: str | Path,
    trials: int = 50,
    seed: int = 0,
    options: RunnerOptions | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """Every held-out finding at ``profile`` with ``trials`` trials on the validation seeds
    (``seed + VALIDATE_SEED_OFFSET``: used by neither the search nor the confirmation). One
    resumable sweep per finding in ``out_dir``; returns one row per finding."""
    from donuts_mj.primitives.montecarlo import monte_carlo
    from donuts_mj.primitives.trial import trial_params

    rows = []
    for f in VALIDATION:
        params = trial_params(f.primitive, profile=profile, **{**dict(f.options), "overrides": dict(overrides or {})})
        _, summary = monte_carlo(
            params,
            trials,
            seed + VALIDATE_SEED_OFFSET,
            out_dir,
            name=f.name,
            options=options,
            label=f"validate {f.name}",
        )
        if summary.get("errors"):
            raise DonutsError(
                f"validate {f.name}: {summary['errors']} trial(s) raised; they are recorded in "
                f"{out_dir}: fix the cause and rerun with --resume"
            )
        k, n = summary["successes"], summary["trials"]
        row = {
            "finding": f.name,
            "paper": f.paper,
            "paper_works": f.works,
            "successes": k,
            "trials": n,
            "ci95": summary["ci95"],
            "counts": summary["counts"],
            "verdict": verdict(f, k, n),
        }
        if f.outcome is not None:
            row[f"{f.outcome}_fraction"] = summary["counts"].get(f.outcome, 0) / n
        rows.append(row)
    return rows


#: Settings of ``--quick``: the whole pipeline on a handful of short trials (a test, not a fit).
QUICK = SearchSettings(trials=2, batch=2, generations=2, confirm=2, confirm_trials=2)


def run(
    out_dir: Path,
    quick: bool,
    settings: SearchSettings | None = None,
    options: RunnerOptions | None = None,
    command: str = "donuts calibrate bench",
) -> dict[str, Any]:
    """Run the calibration into ``out_dir``: sweeps, ``calibration.json``, ``calibration.md`` and
    ``bench.toml``; returns the summary (``donuts calibrate bench``)."""
    from donuts_core.fileio import atomic_write_json, atomic_write_text
    from donuts_mj.calibrate import write_summary
    from donuts_mj.model.params import load_profile

    settings = QUICK if quick else (settings or SearchSettings())
    cal = calibrate(out_dir, settings, options)
    out = Path(out_dir)
    doc = cal.to_json()
    atomic_write_json(out / "calibration.json", doc)
    atomic_write_text(out / "calibration.md", report_markdown(cal))
    profile_path = out / "bench.toml"
    atomic_write_text(profile_path, bench_profile_text(cal, command))
    load_profile(profile_path)  # the written profile loads and validates
    chosen = cal.chosen
    summary = {
        "plausible_candidates": len(cal.plausible),
        "confirmed_candidates": len(cal.confirmed),
        "chosen": None if chosen is None else chosen.values,
        "chosen_successes": None if chosen is None else f"{chosen.successes}/{chosen.trials}",
        "best_confirmed": cal.best_confirmed.values,
        "best_confirmed_successes": f"{cal.best_confirmed.successes}/{cal.best_confirmed.trials}",
        "profile": str(profile_path),
        "report": str(out / "calibration.md"),
    }
    write_summary(out, summary)
    return summary
