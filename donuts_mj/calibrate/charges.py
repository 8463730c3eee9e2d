"""Pull force against the number of capacitor-bank charges (paper Fig. 3B), from the SEP model.

Protocol of Fig. 3B, run through :class:`donuts_mj.magnets.law.SEPBank`: orient an SEP with 11 SOUTH
charges, then deposit n NORTH charges (n = 0..11) and measure

* the pull on a steel bar at contact (goes as level^2: the bar is magnetised by the SEP itself,
  so it vanishes where the level crosses zero and the curve dips before it rises), and
* the force on a fully north partner SEP of another module at contact (goes as level: repulsion
  turns into attraction; the ferrous term adds attraction while the level is small).

``charges_to_saturation`` = the smallest n whose level has the new polarity and whose steel
pull is at least 95 % of the saturated pull. Writes charges_response.csv, charges_timeline.csv,
calibrate_charges.png and summary.json.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from donuts_mj.calibrate import prepare_out_dir, save_figure, write_csv, write_summary
from donuts_mj.magnets.bank import SEPBank
from donuts_mj.magnets.law import NORTH, OFF, SOUTH, SEPParams, sep_forces, steel_pull

ORIENT_CHARGES = 11  # paper Fig. 3B: "first orienting all dipoles in one direction (using 11 charges)"
MAX_OPPOSITE_CHARGES = 11
SATURATION_FRACTION = 0.95


def level_after(n_opposite: int, params: SEPParams, *, off_after: bool = False) -> tuple[float, SEPBank]:
    """Level of SEP 0 after ORIENT_CHARGES south and n_opposite north charges (bank returned)."""
    bank = SEPBank(1, params)
    bank.schedule(0.0, 0, 0, SOUTH, ORIENT_CHARGES)
    if n_opposite:
        bank.schedule(0.0, 0, 0, NORTH, n_opposite)
    if off_after:
        bank.schedule(0.0, 0, 0, OFF)
    bank.advance(bank.busy_until(0))
    return float(bank.levels[0, 0]), bank


def partner_force(level: float, params: SEPParams) -> float:
    """N, attraction (positive) of a facing fully north SEP at contact on an SEP at ``level``."""
    pos = np.zeros((2, 2))
    normal = np.array([[1.0, 0.0], [-1.0, 0.0]])
    force, _ = sep_forces(pos, normal, np.array([level, -1.0]), np.array([0, 1]), params)
    # partner: normal -x, level -1 -> moment +x, i.e. "north" seen from the SEP under test
    return float(force[0, 0])


def timeline(params: SEPParams, ramp: bool, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Level of one SEP over a south-to-north flip of 5 charges, then one OFF charge."""
    bank = SEPBank(1, params, initial_levels=np.full((1, 12), -1.0), ramp=ramp)
    bank.schedule(0.0, 0, 0, NORTH, params.pulses_to_saturation)
    bank.schedule(0.0, 0, 0, OFF)
    t_end = bank.busy_until(0) + 2 * params.pulse_s
    times = np.arange(0.0, t_end + dt_s / 2, dt_s)
    levels = np.empty(len(times))
    for k, t in enumerate(times):
        bank.advance(float(t))
        levels[k] = bank.levels[0, 0]
    return times, levels


def run(out_dir: Path, quick: bool) -> dict:
    """Run the charge-count calibration; write CSVs, calibrate_charges.png and summary.json."""
    out_dir = prepare_out_dir(out_dir)
    params = SEPParams()
    n = np.arange(MAX_OPPOSITE_CHARGES + 1)
    levels = np.empty(len(n))
    energy = np.empty(len(n))
    for k, count in enumerate(n):
        levels[k], bank = level_after(int(count), params)
        energy[k] = float(bank.energy_J()[0])
    steel = steel_pull(0.0, levels, params)
    partner = np.array([partner_force(lv, params) for lv in levels])
    saturated = float(steel_pull(0.0, 1.0, params))
    reached = np.flatnonzero((levels > 0) & (steel >= SATURATION_FRACTION * saturated))
    to_saturation = int(n[reached[0]]) if len(reached) else -1
    off_level, _ = level_after(MAX_OPPOSITE_CHARGES, params, off_after=True)

    dt = 0.005 if quick else 0.001
    t_step, lv_step = timeline(params, False, dt)
    t_ramp, lv_ramp = timeline(params, True, dt)

    write_csv(
        out_dir / "charges_response.csv",
        zip(n.tolist(), levels, steel, partner, energy, strict=True),
        ["opposite_charges", "level", "steel_pull_N", "partner_force_N", "energy_J"],
    )
    write_csv(
        out_dir / "charges_timeline.csv",
        zip(t_step, lv_step, lv_ramp, strict=True),
        ["time_s", "level_step", "level_ramp"],
    )
    summary = {
        "charges_to_saturation": to_saturation,
        "saturation_fraction": SATURATION_FRACTION,
        "orient_charges": ORIENT_CHARGES,
        "pulse_gain": params.pulse_gain,
        "pulse_s": params.pulse_s,
        "flip_time_s": to_saturation * params.pulse_s,
        "energy_per_charge_J": float(energy[0] / ORIENT_CHARGES),  # 0.5 C V^2, paper 3.7
        "energy_per_flip_J": float(energy[0] / ORIENT_CHARGES * to_saturation),
        "level_after_opposite_charges": levels.tolist(),
        "steel_pull_N": steel.tolist(),
        "partner_force_N": partner.tolist(),
        "level_after_one_off_pulse": off_level,
        "steel_pull_saturated_N": saturated,
        "steel_pull_min_N": float(steel.min()),
        "steel_pull_min_at_charges": int(n[np.argmin(steel)]),
        "quick": bool(quick),
    }
    save_figure(
        _figure(n, levels, steel, partner, t_step, lv_step, t_ramp, lv_ramp, summary), out_dir / "calibrate_charges.png"
    )
    write_summary(out_dir, summary)
    return summary


def _figure(n, levels, steel, partner, t_step, lv_step, t_ramp, lv_ramp, summary):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 4.5), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    ax1.plot(n, steel, "C0o-", label="pull on steel bar at contact (~ level$^2$)")
    ax1.plot(n, partner, "C2s-", label="force from a north partner SEP at contact (+ = attraction)")
    ax1.axhline(0, color="0.5", lw=0.8)
    ax1.axhline(
        SATURATION_FRACTION * summary["steel_pull_saturated_N"],
        color="C0",
        ls=":",
        lw=0.8,
        label="95 % of saturated steel pull",
    )
    ax1.axvline(
        summary["charges_to_saturation"],
        color="k",
        ls="--",
        lw=0.8,
        label=f"charges to saturation = {summary['charges_to_saturation']}",
    )
    ax1.set_xlabel(f"north charges after {ORIENT_CHARGES} south charges")
    ax1.set_ylabel("force [N]")
    ax1.set_title("Fig. 3B protocol through the SEP model")
    ax1.legend(fontsize=8)
    ax1b = ax1.twinx()
    ax1b.plot(n, levels, "k.", ms=4)
    ax1b.set_ylabel("level (dots)")
    ax1b.set_ylim(-1.1, 1.1)

    ax2.plot(t_step, lv_step, "C0-", label="step at the end of each pulse (default)")
    ax2.plot(t_ramp, lv_ramp, "C1--", label="ramp over each pulse (ramp=True)")
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("level")
    ax2.set_title(
        f"{summary['charges_to_saturation']} north pulses of {summary['pulse_s'] * 1e3:.0f} ms from south, then OFF"
    )
    ax2.legend(fontsize=8)
    return fig
