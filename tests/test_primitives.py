"""Motion primitives: schedules as data, classification, and quick physical runs (few trials)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from donuts_core.errors import DonutsError
from donuts_mj.primitives.montecarlo import summarise, wilson_ci
from donuts_mj.primitives.outcome import OUTCOMES, classify
from donuts_mj.primitives.schedules import MOVER, PIVOT, build, gear, rotation, rotation_translation
from donuts_mj.primitives.trial import run_trial, trial_params


def test_charge_counts_match_the_paper():
    assert rotation_translation().total_charges == 10  # paper 3.2
    assert rotation().total_charges == 11  # paper 3.2: "a total of 11 capacitor bank charges"
    assert gear().total_charges == 11  # paper 3.7: a gear-like move requires 11 charges
    # rotation-translation needs only the mover (paper 3.2); the gear-like move needs the pivot
    assert rotation_translation().charges()[PIVOT] == 0
    assert gear().charges()[PIVOT] > 0


def test_last_switch_stopped_part_way():
    """``with_last_charges`` (the trial parameter ``last_charges``) stops only the latest pulse
    event, and only within its own count; a bad count is one DonutsError line."""
    from donuts_mj.primitives.trial import primitive_of

    rt = rotation_translation()
    cut = rt.with_last_charges(2)
    assert cut.events[:-1] == rt.events[:-1] and cut.events[-1].count == 2
    assert cut.events[-1].seps == (6,) and cut.charges()[MOVER] == 7
    assert primitive_of(trial_params("rotation-translation", last_charges=2)).events == cut.events
    for bad in (0, 6, 1.5, True):
        with pytest.raises(DonutsError):
            rt.with_last_charges(bad)  # type: ignore[arg-type]
    with pytest.raises(DonutsError, match="last_charges"):
        trial_params("rotation-translation", last_charges=0)


def test_free_places_start_in_the_chosen_states():
    """The rotation-translation leaves four places free (X); ``with_free_places`` (the trial
    parameter ``free_places``) starts them in the given states and never switches them, the rest of
    the schedule unchanged; a wrong count or letter is one DonutsError line."""
    from donuts_mj.primitives.trial import primitive_of

    rt = rotation_translation()
    # mover places 1 and 4 = SEPs 7 and 4, pivot places 1 and 4 = SEPs 11 and 2 (reading roll)
    assert rt.free_places == ((MOVER, 7), (MOVER, 4), (PIVOT, 11), (PIVOT, 2))
    assert all(rt.initial_levels()[r][k] == 0.0 for r, k in rt.free_places)
    chosen = rt.with_free_places("nOsS")
    lv = chosen.initial_levels()
    assert (lv[MOVER][7], lv[MOVER][4], lv[PIVOT][11], lv[PIVOT][2]) == (1.0, 0.0, -1.0, -1.0)
    assert lv[MOVER][6] == 1.0 and lv[PIVOT][0] == -1.0  # the bond of place 2 is the paper's
    assert chosen.events == rt.events
    assert chosen.final_levels()[PIVOT][11] == -1.0
    assert primitive_of(trial_params("rotation-translation", free_places="NOSS")).initial == chosen.initial
    for bad in ("NOS", "NOSSO", "NOSX", "1234"):
        with pytest.raises(DonutsError, match="free places"):
            rt.with_free_places(bad)
    with pytest.raises(DonutsError, match="leaves no place free"):
        gear().with_free_places("N")
    with pytest.raises(DonutsError, match="free_places"):
        trial_params("rotation-translation", free_places=3)


def test_energy_and_battery():
    e = rotation_translation().energy_J()
    assert e[MOVER] == pytest.approx(10 * 0.5 * 1e-3 * 26.0**2)
    assert rotation_translation().moves_per_battery() == pytest.approx(600)


def test_paper_sequence_states_are_reached():
    # Rolling reading: rotation-translation switches mover SEP 5 to N, then SEP 6 to S.
    ev = rotation_translation("roll").events
    assert [(e.role, e.seps, e.kind, e.count) for e in ev] == [(MOVER, (5,), 1, 5), (MOVER, (6,), -1, 5)]
    assert rotation_translation("roll").initial[PIVOT] == {0: -1.0, 1: -1.0}
    assert rotation_translation("translate").expected_contact == (1, 7)


def test_expectation_is_the_kinematic_model():
    from planners.world import CCW, Collective, Move

    col = Collective(np.array([[0.0, 0.0], [2.0, 0.0]]))
    c = col.projected_center(Move(1, 0, CCW))
    assert math.degrees(math.atan2(c[1], c[0])) == pytest.approx(gear().expected_orbit_deg)
    assert {gear(r).expected_turn_deg for r in ("roll", "same-sep", "translate")} == {60.0, 30.0, 0.0}


def test_classification():
    g = gear("roll")
    assert classify(g, 29.0, 58.0, 2.0) == "success"
    assert classify(g, 29.0, 30.0, 2.0) == "slid"  # right place, wrong SEP facing
    assert classify(g, 1.0, 28.0, 2.0) == "spun"
    assert classify(g, 1.0, 1.0, 2.0) == "other"
    assert classify(g, 10.0, 0.0, 2.4) == "detached"
    assert classify(g, 30.0, 60.0, 2.0, error=True) == "other"
    r = rotation()
    assert classify(r, 2.0, -31.0, 2.0) == "success" and classify(r, 2.0, 5.0, 2.0) == "other"


def test_connector_classification():
    """With contacts, success is the kinematic connector state, not the rigid-disc centre window."""
    g = gear("roll")
    new, start = [g.expected_contact], [(0, 6)]
    assert classify(g, 23.4, 48.0, 1.91, contacts=new) == "success"  # the bonded rest pose, 6.6 deg short
    assert classify(g, 23.4, 48.0, 1.91) == "success"  # inside +-7.5 deg
    assert classify(g, 21.9, 47.5, 1.91) == "slid"  # the rigid-disc window alone rejects it ...
    assert classify(g, 21.9, 47.5, 1.91, contacts=new) == "success"  # ... the connector test accepts it
    assert classify(g, 21.9, 47.5, 1.91, contacts=new + start) == "slid"  # half-way: both pairs touch
    assert classify(g, 21.9, 47.5, 1.91, contacts=[]) == "slid"  # not bonded to the expected pair
    assert classify(g, 14.0, 28.0, 1.91, contacts=new) == "slid"  # nearer the start site than the target
    assert classify(g, 29.0, 30.0, 2.0, contacts=[(1, 6)]) == "slid"  # reading B's pair, not the roll's
    assert classify(g, 2.0, 28.0, 2.0, contacts=[(0, 5)]) == "spun"
    assert classify(g, 10.0, 0.0, 2.4, contacts=new) == "detached"
    assert classify(g, 22.7, 44.6, 1.86, contacts=new) == "success"  # the pair fixes the orientation
    assert classify(g, 22.7, 44.6, 1.86) == "slid"  # the rigid-disc turn window (60 +- 15) does not
    assert classify(gear("same-sep"), 29.0, 30.0, 2.0, contacts=[(1, 6)]) == "success"


def test_trial_runs_until_the_mover_rests():
    r = run_trial(trial_params("gear", profile="gear-tuned", spread=False), 0)
    assert "error" not in r and r["at_rest"] and r["rest_extra_s"] > 0.0
    assert r["outcome"] == "success" and [tuple(c) for c in r["contacts"]] == [(1, 5)]
    # bonded rings rest at the lattice site (30 deg, 2 R) within the arrival window
    assert abs(r["orbit_deg"] - 30.0) < 7.5 and abs(r["dist_R"] - 2.0) < 0.03
    assert r["outcome_strict"] in OUTCOMES


def test_spread_is_centred_on_the_profile_value():
    """Regression: the F_max draw was clipped to [0.6, 1.6] N whatever the profile's value."""
    from donuts_mj.primitives.trial import trial_profile

    fs = [
        trial_profile({"profile": "gear-tuned"}, np.random.default_rng(s))[1]["pull_at_contact_N"] for s in range(200)
    ]
    assert 1.70 < float(np.mean(fs)) < 1.88 and max(fs) > 1.9
    fs = [trial_profile({"profile": "nominal"}, np.random.default_rng(s))[1]["pull_at_contact_N"] for s in range(200)]
    assert 1.06 < float(np.mean(fs)) < 1.16


def test_wilson_and_summary():
    lo, hi = wilson_ci(48, 50)
    assert 0.86 < lo < 0.9 and 0.98 < hi <= 1.0
    s = summarise([{"outcome": "success"}, {"outcome": "spun"}, {"outcome": "success"}])
    assert s["trials"] == 3 and s["counts"]["success"] == 2 and s["success_rate"] == pytest.approx(2 / 3)
    assert set(s["counts"]) == set(OUTCOMES)


def test_unpulsed_bond_stays_put():
    """Control: the bonded pair, before any pulse has ended, does not move (no spurious drift)."""
    r = run_trial(trial_params("gear", spread=False, t_end_s=0.25), 0)
    assert "error" not in r and r["sim_s"] == pytest.approx(0.25, abs=0.011)
    assert abs(r["orbit_deg"]) < 1.0 and abs(r["turn_deg"]) < 1.0 and abs(r["dist_R"] - 2.0) < 0.05
    assert r["pivot_shift_mm"] < 1.0  # the fixed hold holds (default weld impedance let it move 2-3 mm)


def test_gear_nominal_fails_and_repulsion_moves_with_long_falloff():
    """Physics: at the paper's numbers the gear-like move fails; the schedule does move the mover."""
    r = run_trial(trial_params("gear", spread=False), 0)
    assert "error" not in r and r["outcome"] != "success"
    overrides = {"sep.law": "dipole", "sep.falloff_m": 0.006}  # falloff is a constant of the dipole law
    r = run_trial(trial_params("gear", variant="repel", spread=False, overrides=overrides), 0)
    assert "error" not in r and r["orbit_deg"] > 7.5  # travelled along the pivot


@pytest.mark.parametrize("name", ["rotation", "rotation-translation"])
def test_paper_primitives_run(name):
    r = run_trial(trial_params(name, spread=True), 3)
    assert r["outcome"] in OUTCOMES and "error" not in r
    assert r["charges_mover"] + r["charges_pivot"] == build(name).total_charges


def test_cli_writes_summary(tmp_path, capsys):
    from donuts_mj.cli.main import main

    out = tmp_path / "r.json"
    assert main(["primitive", "gear", "--trials", "2", "--seed", "4", "--workers", "0", "--out", str(out)]) == 0
    # the default profile's calibrated constants are not a fit, and the summary says so
    note = [line for line in capsys.readouterr().out.splitlines() if "note: profile bench" in line]
    assert len(note) == 1 and "friction.table" in note[0] and "not a fit" in note[0]
    data = json.loads(out.read_text())
    s = data["summary"]
    assert s["trials"] == 2 and len(s["ci95"]) == 2 and sum(s["counts"].values()) == 2
    assert len(data["trials"]) == 2 and data["schedule"]["total_charges"] == 11
    assert main(["primitive", "gear", "--set", "friction.table=-1", "--trials", "1"]) == 2


def test_cli_default_profile_is_bench_and_the_library_default_nominal():
    """Issue 14: ``donuts primitive`` runs the bench calibration's profile unless told otherwise;
    library calls keep ``nominal``, so the targets table names the profile in every command."""
    import argparse

    from donuts_mj.cli.commands.primitive import add_arguments
    from experiments.primitive_targets import CONDITIONS

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    assert parser.parse_args(["rotation-translation"]).profile == "bench"
    assert trial_params("rotation-translation")["profile"] == "nominal"
    from donuts_mj.model.params import load_profile

    assert len(load_profile("bench").not_plausible()) == 4 and load_profile("nominal").not_plausible() == ()
    commands = {c.name: c.command(50, 1) for c in CONDITIONS}
    assert "--profile nominal " in commands["rotation_translation"]
    assert "--profile gear-tuned " in commands["gear_tuned"] and "nominal" not in commands["gear_tuned"]


def test_rotation_end_state_keeps_the_place2_bond():
    """Verification (docs/primitives.md 0.1): the paper's on-axis rotation sequence, read with facing
    arrays, ends with mover SEP 6 (N) bonded to pivot SEP 0 (S), and both mover SEPs that a one-pitch
    spin would bring onto pivot SEP 0 (5 and 7) are S: a full-pitch spin would end like pole on
    like pole. The schedule's static end state is the same bond, twisted, not a 30 deg turn."""
    prim = rotation("roll", "aligned-start")
    lv = prim.final_levels()
    mover, pivot = lv[MOVER], lv[PIVOT]
    assert prim.expected_contact == (0, 6)
    assert mover[6] == 1.0 and pivot[0] == -1.0  # the bond at place 2
    assert mover[5] == pivot[0] and mover[7] == pivot[0]  # +-30 deg spin: S against S


def test_rotation_aligned_end_commands_a_one_pitch_spin():
    """Variant aligned-end (docs/primitives.md 0.2): the arrays face place to place at the end, so the
    start holds an N-S bond on mover place 3 (SEP 6), the end state is the rotation-translation's
    step (1) with mover place 2 (SEP 7) on the pivot's place 2, and a one-pitch spin either way ends
    north on the pivot's south SEP 0."""
    prim = rotation("roll", "aligned-end")
    lv = prim.initial_levels()
    assert lv[MOVER][6] == 1.0 and lv[PIVOT][0] == -1.0  # the start bond: N on S
    mover = prim.final_levels()[MOVER]
    assert [mover[k] for k in (8, 7, 6, 5)] == [-1.0, 1.0, -1.0, 1.0]  # S-N-S-N on places 1..4
    assert prim.expected_contact == (0, 7) and prim.expected_turn_deg == -30.0
    assert mover[7] == mover[5] == 1.0 and prim.total_charges == 11
    assert rotation("translate", "aligned-end").expected_contact == (0, 5)
    with pytest.raises(DonutsError):
        rotation("roll", "sync")


def test_rotation_connector_classification():
    r = rotation()  # aligned-end: the centre stays and the next mover SEP holds pivot SEP 0
    assert classify(r, -5.1, 21.1, 1.94, contacts=[(0, 5)]) == "success"  # either sense counts
    assert classify(r, -5.1, -21.1, 1.94, contacts=[(0, 7)]) == "success"
    assert classify(r, -5.1, 21.1, 1.94, contacts=[(0, 5), (0, 6)]) == "spun"  # start pair still held
    assert classify(r, -2.0, 3.0, 1.98, contacts=[(0, 6)]) == "other"  # no motion
    assert classify(r, -14.3, 0.7, 1.93, contacts=[(0, 5), (11, 6)]) == "slid"  # rolled back
    assert classify(r, 2.0, -31.0, 2.0) == "success"  # without contacts: the turn window


def test_trace_carries_the_start_pose():
    r = run_trial(trial_params("gear", spread=True, t_end_s=0.05, trace=True), 2)
    assert "start_orbit_deg" in r and abs(r["start_orbit_deg"]) < 3.0 and len(r["trace"]) >= 4


def test_trace_gives_the_gap_of_the_pair_the_move_ends_on():
    """The rotation-translation's next pair (pivot 1 - mover 5) starts 2R (1 - cos 30 deg) = 6.16 mm
    apart between undeformed rings; its distance is a trace column (docs/calibration.md 5)."""
    from donuts_mj.primitives.trial import TRACE_COLUMNS

    r = run_trial(trial_params("rotation-translation", spread=False, t_end_s=0.05, trace=True), 0)
    gaps = [row["target_pair_face_distance_mm"] for row in r["trace"]]
    undeformed = 2 * 23.0 * (1 - math.cos(math.radians(30)))
    assert "target_pair_face_distance_mm" in TRACE_COLUMNS
    assert abs(gaps[0] - undeformed) < 0.1 and all(5.0 < g < 7.0 for g in gaps)


def test_calibration_note_leaves_out_what_the_run_overrides(capsys):
    from donuts_mj.cli.commands.primitive import print_calibration_caveat

    print_calibration_caveat(trial_params("gear", profile="bench", overrides={"friction.table": 0.2}))
    note = capsys.readouterr().out
    assert "friction.module" in note and "friction.table" not in note
    print_calibration_caveat(trial_params("gear", profile="nominal"))
    assert capsys.readouterr().out == ""
