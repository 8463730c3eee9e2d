"""Search SEP, friction, mass and schedule parameters for the most reliable gear-like move.

Optimiser: ``scipy.optimize.differential_evolution`` (derivative-free, global, bounded), with
``updating="deferred"`` and a map-like ``workers`` that evaluates one whole generation as one
``donuts_core.sweep.Sweep`` (``NAME = gen000, gen001, ...`` in the run folder). Every candidate is
scored on the SAME K trial seeds (common random numbers: the manufacturing spread and start
jitter are identical across candidates, so differences between candidates are not seed noise).
The objective is ``-(success rate) + 0.01 * total_charges / 11`` (fewer charges break ties).

Resumable: the optimiser is seeded, so a rerun proposes the same candidates; each generation's
store is resumed and finished trials are not run again.

Search space (bounds, and why they are physically plausible; ``docs/primitives.md``):

=================== ============= ================================================================
parameter           range         reason
=================== ============= ================================================================
sep.pull_at_contact 0.8 - 2.0 N   paper Fig. 3A: 0.5-1.1 N for 25-100 turns of 40 AWG; a thicker
                                  rod or more turns with a larger bank reach ~2 N (its own limit:
                                  Alnico 5 saturation)
friction.module     0.1 - 1.2     bare PCB/steel ~0.2-0.4; rubber or silicone friction tape ~1
friction.table      0.1 - 0.6     smooth laminate / glass ~0.1-0.2, PCB on paper or wood ~0.4-0.6
mass_scale          0.5 - 1.0     paper 3.2: "approximately half the weight removed"; no heavier
time_scale          0.5 - 3.0     spacing of the schedule's steps (each pulse stays 75 ms)
variant             4 choices     sequential, sync, repel, sync-repel (donuts_mj.primitives.schedules.gear)
=================== ============= ================================================================
"""

from __future__ import annotations

import json
import math
import re
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from donuts_core.errors import DonutsError
from donuts_mj.primitives.schedules import GEAR_VARIANTS, build

if TYPE_CHECKING:
    from donuts_core.sweep import RunnerOptions

SPACE: tuple[tuple[str, float, float], ...] = (
    ("sep.pull_at_contact_N", 0.8, 2.0),
    ("friction.module", 0.1, 1.2),
    ("friction.table", 0.1, 0.6),
    ("mass_scale", 0.5, 1.0),
    ("time_scale", 0.5, 3.0),
    ("variant", 0.0, len(GEAR_VARIANTS) - 1e-6),
)


def decode(x: Sequence[float], reading: str = "roll", hold: str = "fixed", profile: str = "nominal") -> dict[str, Any]:
    """A decision vector -> trial parameters (see :data:`SPACE`) on top of ``profile``."""
    v = {name: float(val) for (name, _, _), val in zip(SPACE, x, strict=True)}
    variant = GEAR_VARIANTS[int(math.floor(v["variant"]))]
    return {
        "primitive": "gear",
        "reading": reading,
        "variant": variant,
        "overrides": {
            "sep.pull_at_contact_N": round(v["sep.pull_at_contact_N"], 4),
            "friction.module": round(v["friction.module"], 4),
            "friction.table": round(v["friction.table"], 4),
        },
        "mass_scale": round(v["mass_scale"], 4),
        "time_scale": round(v["time_scale"], 4),
        "hold": hold,
        "spread": True,
        "load_N": 0.0,
        "profile": profile,
    }


def tune_trial(params: Mapping[str, Any], seed: int) -> dict[str, Any]:
    """A trial of :func:`donuts_mj.primitives.trial.run_trial` on its common seed ``params['mc_seed']``."""
    from donuts_mj.primitives.trial import run_trial

    p = dict(params)
    s = int(p.pop("mc_seed", seed))
    p.pop("candidate", None)
    out = run_trial(p, s)
    return {k: out[k] for k in ("outcome", "orbit_deg", "turn_deg", "dist_R")}


@dataclass
class TuneResult:
    best_x: list[float]
    best_params: dict[str, Any]
    best_rate: float
    evaluations: list[dict[str, Any]]
    generations: int

    @property
    def errors(self) -> int:
        """Trials that raised (counted as failures of their candidate, and reported)."""
        return sum(int(e.get("errors", 0)) for e in self.evaluations)

    @property
    def first_error(self) -> str:
        return next((e["first_error"] for e in self.evaluations if e.get("first_error")), "")


def run_tune(
    out_dir: str | Path,
    *,
    trials: int = 6,
    popsize: int = 1,
    maxiter: int = 2,
    seed: int = 0,
    reading: str = "roll",
    hold: str = "fixed",
    profile: str = "nominal",
    options: RunnerOptions | None = None,
    log: Callable[[str], None] | None = None,
) -> TuneResult:
    """Run the search from ``profile`` (a shipped profile's name); every generation is one
    resumable Sweep in ``out_dir``."""
    from scipy.optimize import differential_evolution

    from donuts_core.sweep import RunnerOptions, Sweep, trial_seed

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    log = log or (lambda s: print(s, file=sys.stderr, flush=True))
    base = options or RunnerOptions()
    existing = sorted(out.glob("gen*.trials.csv"))
    if existing and not base.resume:
        raise DonutsError(
            f"{out} already holds {len(existing)} tuning generation(s): pass --resume to continue, "
            "or choose another --runs folder"
        )
    opts = RunnerOptions(workers=base.workers, scheduler=base.scheduler, resume=True, progress=base.progress)
    seeds = [trial_seed(seed, k) for k in range(trials)]
    # what makes the candidates (a resume with other values is refused, naming them)
    settings = {"trials": trials, "popsize": popsize, "seed": seed, "reading": reading, "hold": hold}
    if profile != "nominal":  # (searches from nominal stay resumable as they were stored)
        settings["profile"] = profile
    evaluations: list[dict[str, Any]] = []
    gen = [0]

    def evaluate_generation(_func: Any, xs: Any) -> list[float]:
        xs = [np.asarray(x, dtype=float) for x in xs]
        plist = []
        for c, x in enumerate(xs):
            p = decode(x, reading, hold, profile)
            for s in seeds:
                plist.append({**p, "candidate": c, "mc_seed": s})
        name = f"gen{gen[0]:03d}"
        run = Sweep(tune_trial, plist, out, name=name, sweep_seed=seed, settings=settings).run(
            opts, label=f"tune {name}"
        )
        scores = []
        for c, x in enumerate(xs):
            rows = [r for r in run.results if r.params.get("candidate") == c]
            ok = sum(1 for r in rows if r.ok and (r.result or {}).get("outcome") == "success")
            rate = ok / max(1, len(rows))
            p = decode(x, reading, hold, profile)
            charges = build("gear", reading, p["variant"]).total_charges
            score = -rate + 0.01 * charges / 11.0
            evaluations.append(
                {
                    "generation": gen[0],
                    "candidate": c,
                    "x": [float(v) for v in x],
                    "params": p,
                    "success_rate": rate,
                    "successes": ok,
                    "trials": len(rows),
                    "score": score,
                    "total_charges": charges,
                    **_errors(rows),
                }
            )
            scores.append(score)
        best = min(evaluations, key=lambda e: e["score"])
        log(
            f"tune: generation {gen[0]}: best so far {best['success_rate']:.0%} "
            f"({best['params']['variant']}, F {best['params']['overrides']['sep.pull_at_contact_N']:.2f} N, "
            f"mu_mod {best['params']['overrides']['friction.module']:.2f}, "
            f"mu_tab {best['params']['overrides']['friction.table']:.2f}, mass x{best['params']['mass_scale']:.2f})"
        )
        gen[0] += 1
        return scores

    refused: list[DonutsError] = []

    def generation(func: Any, xs: Any) -> list[float]:
        try:
            return evaluate_generation(func, xs)
        except DonutsError as exc:  # scipy turns a ValueError in its map into a RuntimeError: keep ours
            refused.append(exc)
            raise

    bounds = [(lo, hi) for _, lo, hi in SPACE]
    try:
        differential_evolution(
            lambda x: 0.0,
            bounds,
            popsize=popsize,
            maxiter=maxiter,
            seed=seed,
            polish=False,
            updating="deferred",
            workers=generation,
            init="latinhypercube",
            tol=0.0,
        )
    except RuntimeError:
        if refused:
            raise refused[0] from None
        raise
    best = min(evaluations, key=lambda e: e["score"])
    return TuneResult(best["x"], best["params"], best["success_rate"], evaluations, gen[0])


def refine_candidates(
    out_dir: str | Path,
    evaluations: Sequence[Mapping[str, Any]],
    *,
    top: int = 20,
    trials: int = 40,
    seed: int = 7,
    hold: str | None = None,
    options: RunnerOptions | None = None,
    log: Callable[[str], None] | None = None,
) -> TuneResult:
    """Race the ``top`` best candidates of a finished search on ``trials`` FRESH common seeds.

    The search's best score is biased upwards (best of many noisy K-trial estimates, the winner's
    curse; ``docs/primitives.md`` section 5). Re-scoring the leading candidates on seeds the search
    never saw, with more trials each, and taking the best on those seeds only, removes the selection
    from the search seeds. The chosen candidate's re-scored rate is still a best-of-``top`` and
    therefore still optimistic; an independent check on other seeds is needed for the reported rate.
    One resumable sweep ``refine`` in ``out_dir``; ties go to the better search score.
    """
    from donuts_core.sweep import RunnerOptions, Sweep, trial_seed

    if top < 1 or trials < 1:
        raise DonutsError("--top and --trials must be >= 1")
    for i, e in enumerate(evaluations):
        if not (
            isinstance(e, Mapping)
            and isinstance(e.get("params"), Mapping)
            and "success_rate" in e
            and isinstance(e.get("score"), (int, float))
            and math.isfinite(e["score"])
        ):
            raise DonutsError(
                f"evaluation {i} of the search is malformed: it needs params, success_rate and a finite score"
            )
    ranked = sorted(evaluations, key=lambda e: e["score"])
    chosen: list[Mapping[str, Any]] = []
    seen: set[str] = set()
    for e in ranked:  # the same parameters can be proposed twice by the optimiser
        key = json.dumps(e["params"], sort_keys=True)
        if key not in seen:
            seen.add(key)
            chosen.append(e)
        if len(chosen) == top:
            break
    if not chosen:
        raise DonutsError("no candidates to refine (empty evaluations)")
    from donuts_mj.primitives.trial import primitive_of, trial_profile

    extra = {} if hold is None else {"hold": hold}  # race them under another pivot hold
    for c, e in enumerate(chosen):  # refuse a bad candidate before any trial runs
        try:
            p = {**e["params"], **extra}
            trial_profile(p, None)
            primitive_of(p)
        except (TypeError, AttributeError) as exc:
            raise DonutsError(f"candidate {c} of the search: parameters are malformed ({exc})") from None
        except DonutsError as exc:
            raise DonutsError(f"candidate {c} of the search: {exc}") from None
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    log = log or (lambda s: print(s, file=sys.stderr, flush=True))
    base = options or RunnerOptions()
    opts = RunnerOptions(workers=base.workers, scheduler=base.scheduler, resume=base.resume, progress=base.progress)
    seeds = [trial_seed(seed, k) for k in range(trials)]
    plist = [{**e["params"], **extra, "candidate": c, "mc_seed": s} for c, e in enumerate(chosen) for s in seeds]
    settings = {"top": top, "trials": trials, "seed": seed, "hold": hold}
    run = Sweep(tune_trial, plist, out, name="refine", sweep_seed=seed, settings=settings).run(
        opts, label="tune refine"
    )
    evals = []
    for c, e in enumerate(chosen):
        rows = [r for r in run.results if r.params.get("candidate") == c]
        ok = sum(1 for r in rows if r.ok and (r.result or {}).get("outcome") == "success")
        rate = ok / max(1, len(rows))
        evals.append(
            {
                "generation": "refine",
                "candidate": c,
                "x": e.get("x"),
                "params": {**e["params"], **extra},
                "success_rate": rate,
                "successes": ok,
                "trials": len(rows),
                "search_success_rate": e["success_rate"],
                "search_trials": e.get("trials"),
                "score": -rate + 0.01 * e.get("total_charges", 11) / 11.0,
                "total_charges": e.get("total_charges"),
                **_errors(rows),
            }
        )
        log(
            f"tune refine: candidate {c}: {ok}/{len(rows)} on the fresh seeds "
            f"(search {e['success_rate']:.0%} on {e.get('trials')})"
        )
    order = sorted(range(len(evals)), key=lambda i: (evals[i]["score"], i))
    best = evals[order[0]]
    return TuneResult(best["x"], best["params"], best["success_rate"], evals, 0)


def _errors(rows: Sequence[Any]) -> dict[str, Any]:
    """How many of a candidate's trials raised, and the first message (a failure, not an outcome)."""
    bad = [r for r in rows if not r.ok]
    return {"errors": len(bad), "first_error": bad[0].error if bad else ""}


def noise_band(rate: float, n: int) -> tuple[float, float]:
    """The binomial 95 % interval of a rate measured on n trials (how much is noise)."""
    from donuts_mj.primitives.montecarlo import wilson_ci

    return wilson_ci(int(round(rate * n)), n)


#: Profiles that are never replaced, not even with ``--force``: nominal keeps the paper's numbers.
PROTECTED_PROFILES = ("nominal",)


def profiles_dir() -> Path:
    """The folder of the shipped profiles (``models/profiles``, installed as ``donuts_mj.models``)."""
    from importlib import resources

    folder = Path(str(resources.files("donuts_mj.models").joinpath("profiles")))
    if not folder.is_dir():  # pragma: no cover - a zipped install
        raise DonutsError(
            f"the shipped profiles are not a folder here ({folder}); --install needs a source or editable install"
        )
    return folder


def install_target(name: str, force: bool, *, option: str | None = None, schedule: bool = True) -> Path:
    """``models/profiles/NAME.toml`` for ``donuts tune --install NAME`` (and ``donuts calibrate bench
    --install``), checked before any work: a plain name, not a protected profile, and an existing
    profile only with ``force``. ``option``: how the user asked (default ``--install NAME``);
    ``schedule``: the profile comes with its ``NAME.schedule.json`` (tune's)."""
    option = option or f"--install {name}"
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_-]*", name or ""):
        raise DonutsError(f"{option}: a profile name is letters, digits, '-' and '_' (e.g. gear-tuned)")
    if name in PROTECTED_PROFILES:
        raise DonutsError(f"{option}: the {name} profile keeps the paper's numbers and is never replaced")
    dest = profiles_dir() / f"{name}.toml"
    if dest.exists() and not force:
        also = f" (and {dest.with_suffix('.schedule.json').name})" if schedule else ""
        raise DonutsError(f"{option}: {dest} is a shipped profile; pass --force to replace it{also}")
    from donuts_core.fileio import check_writable

    check_writable(dest, option)
    return dest


def write_profile(path: str | Path, params: Mapping[str, Any], note: str) -> Path:
    """Write a profile TOML: the searched profile (``params['profile']``, a shipped one) with the
    tuned values substituted (sources say TUNED)."""
    from donuts_core.fileio import atomic_write_text
    from donuts_mj.model.params import load_profile, render_profile

    base_name = str(params.get("profile", "nominal"))
    base = load_profile(base_name)
    ms = float(params.get("mass_scale", 1.0))
    m = base.mass
    values = dict(params.get("overrides", {}))
    values.update(
        {
            "mass.module_without_battery_kg": round(m.module_without_battery_kg * ms, 6),
            "mass.sep_kg": round(m.sep_kg * ms, 7),
            "mass.battery_kg": round(m.battery_kg * ms, 6),
        }
    )
    name = Path(path).stem
    header = (
        f"# {name}: written by `donuts tune` (donuts_mj/primitives/tune.py). The physical values found for\n"
        f"# the most reliable gear-like move; the schedule (variant, time_scale) is in {name}.schedule.json.\n"
        f"# Searched from the {base_name} profile; the nominal profile (nominal.toml) keeps the paper's numbers.\n"
    )

    def source(key: str, old: str) -> str:
        return f"TUNED by donuts tune ({note}); {base_name} {old}"

    text = render_profile(base_name, values, source, header)
    path = Path(path)
    atomic_write_text(path, text)
    sched = {
        "primitive": "gear",
        "reading": params.get("reading", "roll"),
        "variant": params.get("variant"),
        "time_scale": params.get("time_scale", 1.0),
        "note": note,
    }
    atomic_write_text(path.with_suffix(".schedule.json"), json.dumps(sched, indent=2) + "\n")
    load_profile(path)  # must load
    return path
