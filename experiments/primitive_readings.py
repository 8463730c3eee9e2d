"""Each primitive under each plausible reading, and the sensitivity of every outcome to the falloff.

    python -m experiments.primitive_readings [--trials K] [--falloffs 2 3 4 6] [--quick] [--out DIR]
        [--figures DIR] [--diagram-only] [--workers N] [--resume]

Writes DIR/primitive_readings.json (one summary per primitive x reading x falloff) and
docs-style figure DIR/primitive_readings.png (success and outcome mix per cell). All trials go
through donuts_core.sweep (resumable, one store: DIR/readings.trials.csv).
"""

from __future__ import annotations

from donuts_core.args import positive_float, positive_int
from donuts_core.fileio import atomic_write_json
from donuts_core.sweep import RunnerOptions, Sweep
from donuts_mj.primitives.montecarlo import summarise
from donuts_mj.primitives.outcome import OUTCOMES
from donuts_mj.primitives.schedules import readings_for
from donuts_mj.primitives.trial import trial_params
from experiments.common import base_parser, out_folder, raise_if_errors, run_main, study_settings
from experiments.gear_study import map_trial

PRIMS = (
    ("rotation", "aligned-end"),
    ("rotation", "aligned-start"),
    ("rotation-translation", None),
    ("gear", "sequential"),
    ("gear", "repel"),
)


def cells(falloffs_mm):
    out = []
    for prim, variant in PRIMS:
        for reading in readings_for(prim):
            for f in falloffs_mm:
                out.append({"prim": prim, "variant": variant, "reading": reading, "falloff_mm": f})
    return out


def diagram(path) -> None:
    """The readings drawn from the geometry: start, and the end of a 30 deg CCW step in each reading."""
    import math

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from donuts_mj.primitives.schedules import MOVER_PLACES, PIVOT_PLACES

    ang = np.arange(12) * math.pi / 6

    def module(ax, c, th, hl, name, col):
        t = np.linspace(0, 2 * math.pi, 200)
        ax.plot(c[0] + np.cos(t), c[1] + np.sin(t), c=col, lw=1.2)
        for k in range(12):
            p = c + np.array([math.cos(ang[k] + th), math.sin(ang[k] + th)])
            on = k in hl
            ax.plot(*p, "o", ms=7 if on else 3, c=hl.get(k, col) if on else col)
            q = c + 0.78 * np.array([math.cos(ang[k] + th), math.sin(ang[k] + th)])
            ax.text(*q, str(k), fontsize=6, ha="center", va="center", color=col)
        ax.annotate(
            "",
            xy=c + 0.55 * np.array([math.cos(th), math.sin(th)]),
            xytext=c,
            arrowprops=dict(arrowstyle="->", color=col),
        )
        ax.text(c[0], c[1] - 0.2, name, ha="center", fontsize=7, color=col)

    cases = [
        ("start (all readings)", 0.0, 0.0, 6, "bond: pivot 0 - mover 6"),
        ("A roll: orbit 30, turn 60", 30.0, 60.0, 5, "pivot 1 - mover 5 (contact advances on both)"),
        ("B same SEP: orbit 30, turn 30", 30.0, 30.0, 6, "pivot 1 - mover 6 (SPEC 1.4 magnet-ID map)"),
        ("C translate: orbit 30, turn 0", 30.0, 0.0, 7, "pivot 1 - mover 7"),
        ("spun in place: orbit 0, turn 30", 0.0, 30.0, 5, "pivot 0 - mover 5 (the failure)"),
    ]
    fig, axs = plt.subplots(1, len(cases), figsize=(3.3 * len(cases), 3.6))
    for ax, (title, orb, turn, msep, note) in zip(axs, cases, strict=False):
        c = 2.0 * np.array([math.cos(math.radians(orb)), math.sin(math.radians(orb))])
        psep = 0 if orb == 0 else 1
        module(ax, np.zeros(2), 0.0, {psep: "r"}, "pivot", "0.3")
        module(ax, c, math.radians(turn), {msep: "r"}, "mover", "tab:blue")
        if orb:
            t = np.linspace(0, math.radians(orb), 30)
            ax.plot(2 * np.cos(t), 2 * np.sin(t), "k:", lw=0.8)
        ax.set_title(title, fontsize=8)
        ax.text(1.0, -1.45, note, fontsize=6.5, ha="center")
        ax.set_aspect("equal")
        ax.set_xlim(-1.3, 3.3)
        ax.set_ylim(-1.6, 2.9)
        ax.axis("off")
    axs[0].text(
        1.0,
        2.5,
        "paper places 1-4: pivot SEPs "
        + ",".join(map(str, PIVOT_PLACES))
        + "\nmover (A, facing) "
        + ",".join(map(str, MOVER_PLACES["roll"]))
        + "; (C, own CCW order) "
        + ",".join(map(str, MOVER_PLACES["translate"])),
        fontsize=6,
        ha="center",
    )
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def rotation_diagram(path) -> None:
    """The on-axis rotation's place arrays on the SEPs, both alignments (docs/primitives.md 0.2).

    Each panel draws the pivot and the mover with every SEP of the paper's arrays coloured by its
    state (N red, S blue, O grey) and its place number; start = state (1), end = state (4), the end
    drawn where the arrays say the mover turns (aligned-end: one pitch, place 2 onto the pivot's
    place 2; aligned-start: no turn).
    """
    import math

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from donuts_mj.primitives.schedules import PIVOT_PLACES, ROTATION_SEQUENCE, rotation, rotation_mover_places

    colour = {1.0: "tab:red", -1.0: "tab:blue", 0.0: "0.55"}
    letter = {1.0: "N", -1.0: "S", 0.0: "O"}

    def draw(ax, c, th, lv, places, name, col):
        t = np.linspace(0, 2 * math.pi, 200)
        ax.plot(c[0] + np.cos(t), c[1] + np.sin(t), c=col, lw=1.2)
        for k in range(12):
            a = th + k * math.pi / 6
            p = c + np.array([math.cos(a), math.sin(a)])
            if k in places:  # drawn just inside the rim, so the two contact SEPs stay apart
                v = float(lv[k])
                ax.plot(*(c + 0.87 * (p - c)), "o", ms=10, c=colour[v])
                ax.text(*(c + 0.87 * (p - c)), letter[v], fontsize=6, ha="center", va="center", color="w")
                q = c + 0.62 * np.array([math.cos(a), math.sin(a)])
                ax.text(*q, f"{k}\n(p{places.index(k) + 1})", fontsize=5.5, ha="center", va="center", color=col)
            else:
                ax.plot(*p, "o", ms=3, c=col)
        ax.text(c[0], c[1] - 0.15, name, ha="center", fontsize=7, color=col)

    variants = ("aligned-end", "aligned-start")
    fig, axs = plt.subplots(len(variants), 2, figsize=(7.0, 3.4 * len(variants)))
    for row, var in zip(axs, variants, strict=False):
        prim = rotation("roll", var)
        mover_places = list(rotation_mover_places("roll", var))
        for col_i, final in enumerate((False, True)):
            ax = row[col_i]
            lv = prim.final_levels() if final else prim.initial_levels()
            th = math.radians(prim.expected_turn_deg) if final and var == "aligned-end" else 0.0
            draw(ax, np.zeros(2), 0.0, lv["pivot"], list(PIVOT_PLACES), "pivot", "0.3")
            draw(ax, np.array([2.0, 0.0]), th, lv["mover"], mover_places, "mover", "tab:blue")
            state = ROTATION_SEQUENCE[-1 if final else 0]
            where = (
                f"mover SEP {prim.expected_contact[1]} on pivot SEP 0, turn {prim.expected_turn_deg:+.0f} deg"
                if final and var == "aligned-end"
                else "mover SEP 6 on pivot SEP 0"
            )
            ax.set_title(f"{var}: {'end (4)' if final else 'start (1)'}  [{state}]", fontsize=7.5)
            ax.text(1.0, -1.45, where, fontsize=6.5, ha="center")
            ax.set_aspect("equal")
            ax.set_xlim(-1.3, 3.3)
            ax.set_ylim(-1.6, 1.6)
            ax.axis("off")
    fig.suptitle("on-axis rotation [mover; pivot], places p1-p4 on the SEPs (reading A, facing arrays)", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main(argv=None) -> int:
    ap = base_parser(__doc__.splitlines()[0], "primitive_readings", seed=11)
    ap.add_argument("--trials", type=positive_int, default=6, help="trials per cell (--quick: 2)")
    ap.add_argument(
        "--falloffs",
        type=positive_float,
        nargs="+",
        default=[2.0, 3.0, 4.0, 6.0],
        help="SEP falloff depths, mm (--quick: 3 6)",
    )
    ap.add_argument(
        "--figures",
        type=out_folder,
        default=None,
        metavar="DIR",
        help="where the two diagrams go (primitive_readings_diagram.png, rotation_alignment_diagram.png; "
        "default: --out)",
    )
    ap.add_argument("--diagram-only", action="store_true", help="draw the diagrams and stop")
    a = ap.parse_args(argv)
    figures = a.out if a.figures is None else a.figures
    figures.mkdir(parents=True, exist_ok=True)
    diagram(figures / "primitive_readings_diagram.png")
    rotation_diagram(figures / "rotation_alignment_diagram.png")
    if a.diagram_only:
        return 0
    trials, falloffs = (2, [3.0, 6.0]) if a.quick else (a.trials, a.falloffs)
    cs = cells(falloffs)
    plist = []
    for i, c in enumerate(cs):
        p = trial_params(
            c["prim"], reading=c["reading"], variant=c["variant"], overrides={"sep.falloff_m": c["falloff_mm"] * 1e-3}
        )
        plist += [{**p, "cell": i}] * trials
    run = Sweep(
        map_trial,
        plist,
        a.out,
        name="readings",
        sweep_seed=a.seed,
        settings=study_settings(a, trials=trials, falloffs=falloffs),
    ).run(RunnerOptions.from_args(a))
    table = []
    for i, c in enumerate(cs):
        rows = [r.result if r.ok else {"error": r.error} for r in run.results if r.params["cell"] == i]
        table.append({**c, **summarise(rows)})
    atomic_write_json(a.out / "primitive_readings.json", {"trials_per_cell": trials, "cells": table})
    plot(table, a.out / "primitive_readings.png")
    for t in table:
        print(
            f"{t['prim']:22s} {str(t['variant']):10s} {t['reading']:9s} falloff {t['falloff_mm']:.0f} mm: "
            f"success {t['successes']}/{t['trials']}  " + " ".join(f"{k}={v}" for k, v in t["counts"].items())
        )
    bad = [r for r in run.results if not r.ok]
    raise_if_errors(
        "primitive_readings", len(bad), len(run.results), bad[0].error if bad else "", a.out / "primitive_readings.json"
    )
    return 0


def plot(table, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = sorted({(t["prim"], str(t["variant"]), t["reading"]) for t in table}, key=lambda r: [x for x in r])
    fs = sorted({t["falloff_mm"] for t in table})
    colors = {"success": "#2a9d3f", "spun": "#e07b00", "slid": "#3b6fd6", "detached": "#c0392b", "other": "#999999"}
    fig, ax = plt.subplots(figsize=(1.6 * len(fs) + 4, 0.45 * len(rows) + 1.5))
    for yi, r in enumerate(rows):
        for xi, f in enumerate(fs):
            t = next(
                (t for t in table if (t["prim"], str(t["variant"]), t["reading"]) == r and t["falloff_mm"] == f), None
            )
            if t is None:
                continue
            left = xi
            for k in OUTCOMES:
                w = t["counts"][k] / max(1, t["trials"]) * 0.9
                ax.barh(yi, w, left=left, color=colors[k], height=0.7, label=k if (yi, xi) == (0, 0) else None)
                left += w
    ax.set_yticks(range(len(rows)))
    ax.set_yticklabels([f"{p} {'' if v == 'None' else v} / {rd}" for p, v, rd in rows], fontsize=8)
    ax.set_xticks([i + 0.45 for i in range(len(fs))])
    ax.set_xticklabels([f"falloff {f:g} mm" for f in fs])
    ax.legend(ncol=5, fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.08))
    ax.set_title("outcome mix per primitive / reading and falloff length")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(run_main(main))
