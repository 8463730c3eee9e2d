"""Quick variants of the study commands in experiments/: each runs end to end into a temporary folder
and writes its raw results and figure (the full studies, with their numbers, are in docs/)."""

from __future__ import annotations

import importlib
import json
import math
from pathlib import Path

import pytest


def _run(module: str, *args: str) -> int:
    return importlib.import_module(f"experiments.{module}").main(list(args))


def _png(path: Path) -> None:
    assert path.stat().st_size > 1000 and path.read_bytes()[:4] == b"\x89PNG"


def _trial_profiles(store: Path) -> set[str]:
    """The ``profile`` of every trial in a sweep's results store."""
    import csv

    with open(store, newline="", encoding="utf-8") as fh:
        return {json.loads(row["params"])["profile"] for row in csv.DictReader(fh)}


@pytest.mark.slow
def test_gear_study_quick(tmp_path: Path) -> None:
    """--profile bench reaches every trial and the sweep settings; resuming with another profile is refused."""
    from donuts_core.errors import DonutsError

    args = ("--quick", "--workers", "0", "--out", str(tmp_path))
    assert _run("gear_study", *args, "--profile", "bench", "--figures", str(tmp_path)) == 0
    m = json.loads((tmp_path / "map_friction.json").read_text())
    assert m["profile"] == "bench"
    assert len(m["rate"]) == len(m["ys"]) and all(len(row) == len(m["xs"]) for row in m["rate"])
    assert all(0.0 <= v <= 1.0 for row in m["rate"] for v in row)
    assert sum(sum(c["counts"].values()) for c in m["cells"]) == 8
    _png(tmp_path / "gear_map_friction.png")
    assert _trial_profiles(tmp_path / "friction.trials.csv") == {"bench"}
    assert json.loads((tmp_path / "friction.manifest.json").read_text())["settings"]["profile"] == "bench"
    with pytest.raises(DonutsError, match='profile "bench" -> "nominal"'):
        _run("gear_study", *args, "--resume")  # the default profile is nominal


@pytest.mark.parametrize("module", ["gear_study", "primitive_sensitivity"])
def test_unknown_profile_is_one_line_and_writes_nothing(
    tmp_path: Path, module: str, capsys: pytest.CaptureFixture[str]
) -> None:
    from experiments.common import run_main

    main = importlib.import_module(f"experiments.{module}").main
    out = tmp_path / "out"
    assert run_main(lambda: main(["--quick", "--profile", "no-such", "--out", str(out)])) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "unknown profile 'no-such'; available: " in err and "bench" in err
    assert run_main(lambda: main(["--quick", "--profile", str(tmp_path / "none.toml"), "--out", str(out)])) == 2
    assert "not found" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.slow
def test_primitive_readings_quick(tmp_path: Path) -> None:
    """Every primitive under every reading it can be expressed in, at two falloffs, plus the diagrams."""
    from donuts_mj.primitives.schedules import readings_for
    from experiments.primitive_readings import PRIMS

    assert (
        _run("primitive_readings", "--quick", "--workers", "0", "--out", str(tmp_path), "--figures", str(tmp_path)) == 0
    )
    doc = json.loads((tmp_path / "primitive_readings.json").read_text())
    expected = {(p, str(v), r, f) for p, v in PRIMS for r in readings_for(p) for f in (3.0, 6.0)}
    assert {(c["prim"], str(c["variant"]), c["reading"], c["falloff_mm"]) for c in doc["cells"]} == expected
    assert all(c["trials"] == 2 and sum(c["counts"].values()) == 2 for c in doc["cells"])
    for name in ("primitive_readings.png", "primitive_readings_diagram.png", "rotation_alignment_diagram.png"):
        _png(tmp_path / name)


@pytest.mark.slow
def test_primitive_sensitivity_quick(tmp_path: Path) -> None:
    """--profile bench --quick: the rt_hold map, every trial on bench, the profile in the settings."""
    args = ("--quick", "--profile", "bench", "--workers", "0", "--out", str(tmp_path))
    assert _run("primitive_sensitivity", *args, "--figures", str(tmp_path)) == 0
    m = json.loads((tmp_path / "map_rt_hold.json").read_text())
    assert m["profile"] == "bench" and m["ys"] == ["fixed", "cluster"] and len(m["cells"]) == 10
    assert all(sum(c["counts"].values()) == 2 for c in m["cells"])
    _png(tmp_path / "sensitivity_rt_hold.png")
    assert _trial_profiles(tmp_path / "rt_hold.trials.csv") == {"bench"}
    assert json.loads((tmp_path / "rt_hold.manifest.json").read_text())["settings"]["profile"] == "bench"


def test_primitive_sensitivity_refuses_a_map_the_profiles_law_ignores(tmp_path: Path) -> None:
    """bench has the table SEP law, which does not read the falloff: the map is refused, nothing written;
    on a dipole-law profile the same map is built, its rows differing in the falloff."""
    from donuts_core.errors import DonutsError
    from donuts_mj.model.params import load_profile
    from experiments.primitive_sensitivity import grids, inert_maps

    out = tmp_path / "out"
    with pytest.raises(DonutsError, match="map rt_falloff varies sep.falloff_m, which the table SEP law"):
        _run("primitive_sensitivity", "--profile", "bench", "--maps", "rt_falloff", "--out", str(out))
    assert not out.exists()
    assert set(inert_maps(load_profile("bench"))) == {"rt_falloff", "rt_ferrous", "rot_falloff", "rot_ferrous"}
    assert inert_maps(load_profile("bench").with_overrides({"sep.law": "dipole"})) == {}
    spec = grids("bench")["rt_pull"]
    assert spec[2] == "sep.pull_at_contact_N" and spec[4](0.1, 1.26)["overrides"]["sep.pull_at_contact_N"] == 1.26


@pytest.mark.parametrize(
    "module, figure, keys",
    [
        ("fig9a_heuristics", "fig9a.png", ("b_star_h1_runs", "paper_b_star_h1")),
        ("fig9b_oracle_ts2", "fig9b.png", ("runs", "paper_converged")),
        ("fig10b_13a_planners", "fig10b_13a.png", ("oracle", "faf1", "paper")),
        ("fig13d_moves_per_module", "fig13d.png", ("astar", "faf1")),
    ],
)
def test_paper_figure_scripts_quick(tmp_path: Path, module: str, figure: str, keys: tuple[str, ...]) -> None:
    assert _run(module, "--quick", "--workers", "0", "--out", str(tmp_path)) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert all(k in summary for k in keys)
    _png(tmp_path / figure)


@pytest.mark.parametrize(
    "module, figure, keys",
    [
        ("ts4_clutter", "ts4_clutter.png", ("all", "where_astar_converges", "density_0.02")),
        ("ts2_livelock", "ts2_livelock.png", ("planners", "where_astar_converges")),
    ],
)
def test_robustness_studies_quick(tmp_path: Path, module: str, figure: str, keys: tuple[str, ...]) -> None:
    """Issue 16's studies end to end: every planner (and the published variants) has a summary row
    with its convergence, outcomes and live-lock counts."""
    assert _run(module, "--quick", "--workers", "0", "--out", str(tmp_path)) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert all(k in summary for k in keys)
    groups = summary["all"] if "all" in summary else summary["planners"]
    expected = {"astar", "faf0", "faf1", "faf1-i", "faf1-ii", "faf1 (published)"}
    assert expected <= set(groups)
    for g in groups.values():
        assert g["runs"] == 2 and sum(g["outcomes"].values()) == 2 and 0 <= g["ended_livelocked"] <= g["cycled"] + 2
    _png(tmp_path / figure)
    assert (tmp_path / "summary.md").read_text().count("| faf1 |") >= 1
    if module == "ts2_livelock":
        # --fig9b adds the Oracle's rows from a Fig. 9B run to the summary, running no new trial
        assert _run("fig9b_oracle_ts2", "--quick", "--workers", "0", "--out", str(tmp_path / "f9b")) == 0
        args = ("--quick", "--workers", "0", "--resume", "--fig9b", str(tmp_path / "f9b"), "--out", str(tmp_path))
        assert _run(module, *args) == 0
        with_oracle = json.loads((tmp_path / "summary.json").read_text())
        assert with_oracle["planners"]["oracle"]["runs"] == 2
        assert with_oracle["planners"]["faf1"] == groups["faf1"]
    if module == "ts4_clutter":
        # --combine summarises the stores just written to the same numbers, running nothing
        stores = [str(tmp_path / f"ts4_{k}.trials.csv") for k in ("faf", "astar", "oracle")]
        assert _run(module, "--combine", *stores, "--out", str(tmp_path / "combined")) == 0
        again = json.loads((tmp_path / "combined" / "summary.json").read_text())
        assert again["all"] == summary["all"]
        assert again["where_astar_converges"] == summary["where_astar_converges"]


def test_law_mechanism_quick(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Both force laws on the same traced trial: numbers from the switching window, table written,
    a rerun without --resume refused, with --resume the finished cases kept."""
    from experiments.law_mechanism import LAWS

    assert _run("law_mechanism", "--quick", "--out", str(tmp_path)) == 0
    cases = {law: json.loads((tmp_path / "cases" / f"rotation-translation_{law}.json").read_text()) for law in LAWS}
    for case in cases.values():
        (trial,) = case["trials"]
        assert trial["samples"] > 10 and 0.0 <= trial["unloaded_frac"] <= 1.0
        assert trial["max_radial_N"] >= trial["mean_radial_N"]
    # the laws differ, so the same seed gives different forces
    assert cases["dipole"]["trials"][0]["mean_radial_N"] != cases["table"]["trials"][0]["mean_radial_N"]
    assert (tmp_path / "mechanism.md").read_text().count("| rotation-translation |") == 2
    before = (tmp_path / "cases" / "rotation-translation_table.json").stat().st_mtime_ns
    from experiments.law_mechanism import main

    with pytest.raises(Exception, match="--resume"):
        main(["--quick", "--out", str(tmp_path)])
    assert main(["--quick", "--resume", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "cases" / "rotation-translation_table.json").stat().st_mtime_ns == before


def test_roll_energy_quick(tmp_path: Path) -> None:
    """The rotation-translation's energy budget: the files, and three checks of the integrals.

    * At step 2 (both pairs N-S) the roll's end pose mirrors its start (the new pair bonded, the
      old one a pitch apart), so the magnets' work along it vanishes; a wrong torque arm or sign
      breaks that symmetry.
    * A spin in place moves every foot along an arc: the friction work per unit mu is exactly
      m g / n x sum(r_foot) x 30 deg.
    * Flipping the old bond (step 3) is what pays for the roll: positive work, more than at step 2.
    """
    import math

    from donuts_core.constants import GRAVITY_M_PER_S2
    from donuts_mj.model.params import load_profile
    from experiments import roll_energy as re

    assert _run("roll_energy", "--quick", "--out", str(tmp_path)) == 0
    doc = json.loads((tmp_path / "roll_energy.json").read_text())
    assert "| table | roll |" in (tmp_path / "roll_energy.md").read_text()
    table = next(b for b in doc["budgets"] if b["law"] == "table" and b["case"] == "rotation-translation")
    roll, spin = table["paths"]["roll"], table["paths"]["spin"]
    assert abs(roll["W_mag_before_mJ"]) < 0.01 * roll["W_mag_after_mJ"]
    assert roll["W_mag_after_mJ"] > 0.5 and roll["W_mag_max_mJ"] >= roll["W_mag_after_mJ"] - 1e-9
    feet, mass = re.module_feet_and_mass(load_profile("bench"))
    arc = float(sum(math.hypot(*f) for f in feet)) * math.pi / 6
    expected = 1e3 * mass * GRAVITY_M_PER_S2 / len(feet) * arc
    assert spin["table_friction_mJ_per_mu"] == pytest.approx(expected, rel=2e-3)
    assert roll["mu_star_after"] == pytest.approx(roll["W_mag_after_mJ"] / roll["table_friction_mJ_per_mu"])
    assert {b["case"] for b in doc["budgets"]} == {
        "rotation-translation",
        "gear (sequential)",
        "gear (sync)",
        "gear (repel, sync-repel)",
    }


def test_roll_energy_switch_timing_keeps_the_levels_in_order() -> None:
    """The best timing of a switch takes its levels in the order the charges reach them: a later
    level cannot come back to an earlier one (here the unordered best would be 2 + 2 = 4)."""
    import numpy as np

    from experiments.roll_energy import best_ordered_work

    q = np.array([[0.0, 2.0], [2.0, 0.0]])  # level 0 pays on step 1, level 1 on step 0
    assert best_ordered_work(q) == 2.0
    assert best_ordered_work(q[::-1]) == 4.0  # the same levels in the other order
    assert best_ordered_work(np.array([[1.0, 1.0, -5.0], [0.0, 0.0, 3.0]])) == 5.0


def test_roll_energy_contact_candidates() -> None:
    """The candidate "a contact that follows the pivot": a measured closure of zero is the rigid
    roll exactly (the displaced face sits where the undeformed ring has it); the wrap puts the pair
    at contact from the start, which raises the generalised force at the start but not the work
    (capped at the rigid roll's); the wrap's band energy is the hinge's 0.5 k theta^2 for two
    pitches plus the eleven zones that close the loop."""
    import math

    from donuts_mj.model.params import load_profile
    from experiments import roll_energy as re

    profile = load_profile("bench")
    feet, mass = re.module_feet_and_mass(profile)
    case = re.cases(profile.sep_params())[0]
    rigid = re.budget(profile, "table", case, 11, feet, mass)["paths"]["roll"]
    zero = re.Closure((0.0, 30.0), (0.0, 0.0))
    out = re.contact_budget(profile, "table", case, 11, feet, mass, rigid, zero)["contacts"]
    assert out["measured"]["Q_after_mJ"] == pytest.approx(rigid["Q_after_mJ"], abs=1e-9)
    assert out["measured"]["gap_mm_start"] == pytest.approx(6.16, abs=0.01)
    wrap = out["wrap"]
    assert wrap["gap_mm_start"] == 0.0
    assert wrap["mu_start_after"] > 2 * rigid["mu_start_after"]
    assert wrap["W_mag_after_mJ"] <= rigid["W_mag_after_mJ"] + 1e-12
    assert wrap["W_transmitted_after_mJ"] > wrap["W_mag_after_mJ"]
    k = profile.stiffness.hinge_Nm_per_rad
    assert wrap["wrap_band_energy_mJ"] == pytest.approx(1e3 * 0.5 * k * (math.pi / 3) ** 2 * 12 / 11)
    # the pair attracts, so closing it releases energy; no more than its contact pull over the gap
    pull = profile.sep_params().pull_at_contact_N
    assert 0.0 < wrap["pair_closing_work_mJ"] < pull * wrap_gap_mm(re, profile)


def test_roll_energy_contact_bad_input_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A --contact file without the named point, or one that is not JSON: one line, exit 2, nothing written."""
    from experiments.common import run_main
    from experiments.roll_energy import main

    good = tmp_path / "contact.json"
    good.write_text(json.dumps({"points": {"bench": {}}, "closures": {"bench": {"orbit_deg": [0], "closure_mm": [0]}}}))
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    out = tmp_path / "out"
    for args in (["--contact", str(good), "--point", "f9999"], ["--contact", str(bad)]):
        assert run_main(lambda a=args: main(["--quick", *a, "--out", str(out)])) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "--contact" in err
    assert not out.exists()


def wrap_gap_mm(re: object, profile: object) -> float:
    radius = profile.geometry.radius_m  # type: ignore[attr-defined]
    return 1e3 * re.rigid_gap_m(re.roll_path(radius), 0.0, radius)  # type: ignore[attr-defined]


def test_ring_shape_and_zone_bends() -> None:
    """An undeformed module, turned and moved, fits its own ring (no radial offset, no turn); bending
    one flexible zone inwards shows there and in the closing zone, and moves the faces off the ring."""
    import math

    import mujoco
    import numpy as np

    from donuts_mj.model.params import load_profile
    from donuts_mj.model.probes import joint_qpos, single_module
    from donuts_mj.model.readback import ring_shape, zone_bends_rad

    col, data = single_module(load_profile("bench"), theta_rad=0.4)
    mujoco.mj_forward(col.model, data)
    shape = ring_shape(data, col.handles)
    assert np.abs(shape.radial_m).max() < 1e-6 and np.abs(shape.turn_rad).max() < 1e-5  # m, rad
    assert np.allclose(shape.faces_m, shape.rigid_faces_m, atol=1e-6)
    assert np.allclose(zone_bends_rad(data, col.handles)[0], 0.0, atol=1e-5)  # rad: the MJCF's 6 digits
    data.qpos[joint_qpos(col.model, "m00_hinge_03")] = 0.2
    mujoco.mj_forward(col.model, data)
    bends = zone_bends_rad(data, col.handles)[0]
    assert bends[3] == pytest.approx(0.2, abs=1e-5) and bends[0] == pytest.approx(-0.2, abs=1e-5)
    shape = ring_shape(data, col.handles)
    assert np.abs(shape.radial_m).max() > 1e-3 and math.degrees(np.abs(shape.turn_rad).max()) > 0.5


def test_pivot_contact_quick(tmp_path: Path) -> None:
    """The next pair's gap with deformable rings: at the start of a trial without spread the rings
    are undeformed, so the measured gap, the gap of the rings fitted to the poses and the rigid
    roll's are the same 6.16 mm (docs/primitives.md); the static trial with the mover's root held
    keeps the mover at its site; the closure handed to roll_energy starts at orbit 0; roll_energy
    reads it back."""
    from experiments import roll_energy as re

    assert _run("pivot_contact", "--quick", "--workers", "0", "--out", str(tmp_path)) == 0
    doc = json.loads((tmp_path / "pivot_contact.json").read_text())
    roll = next(r for r in doc["trials"] if r["kind"] == "roll")
    static = next(r for r in doc["trials"] if r["kind"] == "static")
    s = roll["series"]
    assert s["target_pair_face_distance_mm"][0] == pytest.approx(6.16, abs=0.02)
    assert s["target_pair_rigid_gap_mm"][0] == pytest.approx(s["target_pair_face_distance_mm"][0], abs=0.01)
    assert s["rigid_roll_gap_mm"][0] == pytest.approx(6.16, abs=0.02)
    assert len(s["t_s"]) == len(s["mover_target_face_radial_mm"]) > 50
    assert static["held"] and abs(static["series"]["dist_R"][-1] - 2.0) < 0.02
    assert doc["closures"]["bench"]["orbit_deg"][0] == 0.0
    assert "| bench | fixed |" in (tmp_path / "pivot_contact.md").read_text()
    constants, closure, name = re.load_contact(tmp_path / "pivot_contact.json", "bench")
    assert name == "bench" and closure is not None and closure.orbit_deg[0] == 0.0
    assert constants["mass_scale"] == 1.0


def test_free_places_quick(tmp_path: Path) -> None:
    """The rotation-translation with its free places set: both states ran, the split by place
    counts each trial once per place, and the pivot's place 1 really enters the scene (S there
    repels the mover's flipped SEP 6 as it spins, so the two states end differently)."""
    assert _run("free_places", "--quick", "--workers", "0", "--out", str(tmp_path)) == 0
    doc = json.loads((tmp_path / "free_places.json").read_text())
    (cell,) = doc["cells"]
    assert cell["states"] == 2 and cell["trials"] == 2
    for split in cell["by_place"].values():
        assert sum(sum(c.values()) for c in split.values()) == 2
    rows = {r["free_places"]: r for r in doc["trials"]}
    assert abs(rows["OOOO"]["turn_deg"] - rows["OOSO"]["turn_deg"]) > 5.0
    assert "| 0.2 | 2 | 2 |" in (tmp_path / "free_places.md").read_text()


def test_wide_box_quick(tmp_path: Path) -> None:
    """The rotation-translation over the wide box: the Sobol points lie in the box and are seeded,
    the bench profile has softness 1, every trial lands in exactly one (drive, softness) bin, the
    profile overrides reach the trial (two points end differently), and the report lists each
    success with its constants."""
    from experiments.wide_box import BOX, drive_N, points, reference, softness

    pts = points(8, 6000)
    assert pts == points(8, 6000) and pts != points(8, 6001)
    ref = reference("bench")
    bench = {"set.sep.pull_at_contact_N": ref[0], "set.stiffness.hinge_Nm_per_rad": ref[1]}
    assert softness(bench, ref) == pytest.approx(1.0) and ref == pytest.approx((1.1235, 4.356e-3), rel=1e-3)
    assert softness(bench | {"set.stiffness.hinge_Nm_per_rad": ref[1] / 4}, ref) == pytest.approx(4.0)
    for key, lo, hi, _ in BOX:
        assert all(lo <= p[key] <= hi for p in pts)
    assert _run("wide_box", "--quick", "--workers", "0", "--out", str(tmp_path)) == 0
    doc = json.loads((tmp_path / "wide_box.json").read_text())
    *bins, total = doc["cells"]
    assert sum(c["trials"] for c in bins) == total["trials"] == 2
    a, b = doc["trials"]
    assert drive_N(a) != drive_N(b) and (a["outcome"], a["turn_deg"]) != (b["outcome"], b["turn_deg"])
    won = total["successes"]
    text = (tmp_path / "wide_box.md").read_text()
    assert text.startswith("# rotation-translation (paper) over a wide box")
    # the gear-like move through the same study: its variant reaches the trials; a variant without
    # the gear-like move is refused before any trial
    assert _run("wide_box", "--quick", "--primitive", "gear", "--workers", "0", "--out", str(tmp_path / "g")) == 0
    gear = json.loads((tmp_path / "g" / "wide_box.json").read_text())
    assert {(r["primitive"], r["variant"]) for r in gear["trials"]} == {("gear", "sequential")}
    assert (tmp_path / "g" / "wide_box.md").read_text().startswith("# gear (sequential) over a wide box")
    with pytest.raises(SystemExit) as refused:
        _run("wide_box", "--quick", "--variant", "sync", "--out", str(tmp_path / "bad"))
    assert refused.value.code == 2 and not (tmp_path / "bad").exists()
    assert f"Successes: {sum(w['successes'] for w in won)}, at {len(won)} points" in text


def test_flip_cap_quick(tmp_path: Path) -> None:
    """The rotation-translation with its last flip stopped after 1 or 5 charges: every cell ran its
    trials, and one charge really changes the move (the levels differ, so do the outcomes' angles)."""
    assert _run("flip_cap", "--quick", "--workers", "0", "--out", str(tmp_path)) == 0
    doc = json.loads((tmp_path / "flip_cap.json").read_text())
    cells = {c["last_charges"]: c for c in doc["cells"]}
    assert set(cells) == {1, 5} and all(c["trials"] == 2 for c in cells.values())
    assert "| 1 | 0.15 | 2 |" in (tmp_path / "flip_cap.md").read_text()
    assert abs(cells[1]["mean_turn_deg"] - cells[5]["mean_turn_deg"]) > 1.0


def test_seed_robustness_quick(tmp_path: Path) -> None:
    """Issue 33's study, quick: faf1 and the A* controller on TS1 and TS4, two planner seeds each."""
    import csv

    assert _run("seed_robustness", "--quick", "--workers", "0", "--out", str(tmp_path)) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert set(summary["table"]) == {"ts1", "ts4"}
    for cells in summary["table"].values():
        assert set(cells) == {"faf1", "astar"} and all(c["runs"] == 2 for c in cells.values())
    rows = list(csv.DictReader(open(tmp_path / "runs.csv", encoding="utf-8")))
    assert len(rows) == 8 and all(float(r["wall_s"]) < 35 for r in rows)
    assert all(r["outcome"] == "converged" or r["gave_up"] for r in rows)
    assert all(r["illegal"] == "" for r in rows) and summary["illegal_plans"] == 0
    assert "| ts1 |" in (tmp_path / "summary.md").read_text()


def test_seed_robustness_bad_input_is_one_line(tmp_path: Path, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        _run("seed_robustness", "--seeds", "0", "--out", str(tmp_path))
    assert exc.value.code == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_bench_joint_quick(tmp_path: Path) -> None:
    """The joint check (issue 29 section 1): every finding at every point on the same seeds, the
    half weight and the load reach the trials, the thresholds decide, and a confirmation stage runs
    on fresh seeds."""
    from experiments.bench_joint import CONFIRM_SEED_OFFSET, GEAR_VARIANT, LOAD_N, meets, reproduces, trial_list

    pt = {
        "mu_table": 0.1,
        "set.friction.module": 0.3,
        "set.sep.pull_at_contact_N": 1.1,
        "mass_scale": 0.8,
        "set.stiffness.hinge_Nm_per_rad": 4e-3,
    }
    plist = trial_list("bench", [("p", pt)], 2, 7)
    by = {(t["finding"], t["mc_seed"]): t for t in plist}
    assert {s for _, s in by} == {7, 8}
    assert by[("d_half", 7)]["mass_scale"] == pytest.approx(0.4) and by[("c", 7)]["mass_scale"] == 0.8
    assert by[("d_load", 7)]["load_N"] == LOAD_N and by[("c", 7)]["variant"] == GEAR_VARIANT
    assert by[("c@sync", 7)]["variant"] == "sync" and by[("a", 7)]["primitive"] == "rotation-translation"
    good = {
        "findings": {k: {"rate": r} for k, r in {"a": 0.9, "b": 0.8, "c": 0.2, "d_load": 0.6, "d_half": 0.6}.items()}
    }
    assert reproduces(good)
    assert not meets({"findings": {"c": {"rate": 0.22}}}, "c") and not meets({"findings": {}}, "a")
    assert _run("bench_joint", "--quick", "--workers", "0", "--out", str(tmp_path)) == 0
    doc = json.loads((tmp_path / "bench_joint.json").read_text())
    assert len(doc["screen"]) == 2 and len(doc["confirm"]) == 1
    confirm = [t for t in doc["trials"] if t.get("stage") == "confirm"]
    assert confirm and min(t["mc_seed"] for t in confirm) >= 6000 + CONFIRM_SEED_OFFSET
    assert "Points that reproduce the bench" in (tmp_path / "bench_joint.md").read_text()
    stepped = trial_list("bench", [("p", pt)], 1, 7, step=True)
    assert all(t["ramp"] is False for t in stepped) and all("ramp" not in t for t in plist)


def test_bench_joint_candidate_quick(tmp_path: Path) -> None:
    """A structural candidate reaches every trial as its profile keys, and the study runs on it:
    the free modules (pitch and roll) tilt, the planar ones never do."""
    from experiments.bench_joint import CANDIDATES, trial_list

    pt = {"mu_table": 0.1, "mass_scale": 0.8}
    free = trial_list("bench", [("p", pt)], 1, 7, candidate="free")
    assert all(t["set.numerics.module_dofs"] == "free" and t["set.numerics.table_contact"] == "shared" for t in free)
    plain = trial_list("bench", [("p", pt)], 1, 7)
    assert all("set.numerics.module_dofs" not in t and "set.numerics.table_contact" not in t for t in plain)
    assert CANDIDATES["shared"] == {"numerics.table_contact": "shared"}
    assert _run("bench_joint", "--quick", "--candidate", "free", "--workers", "0", "--out", str(tmp_path)) == 0
    doc = json.loads((tmp_path / "bench_joint.json").read_text())
    assert doc["candidate"]["name"] == "free"
    assert max(t["max_tilt_deg"] for t in doc["trials"]) > 0.0
    assert "Tilt off upright" in (tmp_path / "bench_joint.md").read_text()
    tips = doc["tipping_screen"]  # 6 feet at 22 mm: the nearest edge is 22 cos 30 deg from the centre
    assert tips["tipping_edge_m"] == pytest.approx(0.022 * math.cos(math.radians(30.0)), rel=1e-3)
    assert tips["com_height_m"] > tips["sep_plane_m"] and tips["mu_tip"] > 3.0


def _store(folder: Path, outcomes: dict[tuple[str, str, int], str], tilt: float) -> None:
    """A runner store of bench_joint trials with the given outcomes (one row each)."""
    import csv

    folder.mkdir()
    with open(folder / "bench_joint_screen.trials.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["trial", "seed", "status", "wall_time_s", "worker", "finished_at", "error", "params", "result"])
        for i, ((point, finding, seed), outcome) in enumerate(outcomes.items()):
            params = {"point": point, "finding": finding, "mc_seed": seed}
            w.writerow(
                [
                    i,
                    0,
                    "ok",
                    0.1,
                    "w",
                    "",
                    "",
                    json.dumps(params),
                    json.dumps({"outcome": outcome, "max_tilt_deg": tilt}),
                ]
            )


def test_candidate_compare_pairs_trials(tmp_path: Path) -> None:
    """Trials are paired by point, condition and seed; discordant pairs decide the McNemar test."""
    ref = {("p", "a", s): "success" for s in range(10)} | {("q", "a", 0): "spun", ("p", "b", 0): "slid"}
    other = {k: ("spun" if k[1] == "a" else v) for k, v in ref.items()} | {("p", "a", 99): "success"}
    _store(tmp_path / "ref", ref, 0.0)
    _store(tmp_path / "other", other, 0.5)
    assert (
        _run(
            "candidate_compare",
            "--ref",
            str(tmp_path / "ref"),
            "--other",
            str(tmp_path / "other"),
            "--out",
            str(tmp_path / "o"),
        )
        == 0
    )
    doc = json.loads((tmp_path / "o" / "candidate_compare.json").read_text())
    a = doc["conditions"]["a"]
    assert a["mcnemar"]["pairs"] == 11 and a["ref_successes"] == 10 and a["other_successes"] == 0
    assert a["mcnemar"]["ref_only"] == 10 and a["mcnemar"]["p_value"] < 0.01 and a["same_class"] == 1
    assert a["other_tilt_deg"] == [0.5, 0.5] and doc["conditions"]["b"]["same_class"] == 1
    from experiments.common import run_main

    rc = run_main(
        lambda: _run(
            "candidate_compare",
            "--ref",
            str(tmp_path / "none"),
            "--other",
            str(tmp_path / "other"),
            "--out",
            str(tmp_path / "x"),
        )
    )
    assert rc == 2 and not (tmp_path / "x").exists()


def test_seed_robustness_flags_an_illegal_plan() -> None:
    """The study's legality column is the rule checker's complaint: "" for a planner's plan, the
    reason for a plan with a move that breaks a rule (here: a move the collective forbids)."""
    from experiments.seed_robustness import illegal_move, layout
    from planners.registry import get_planner
    from planners.world import CCW, CW, FREE, Move

    sc = layout("ts1", 0)
    res = get_planner("faf1")(sc, seed=0, max_moves=5)
    assert illegal_move(sc, res) == ""
    col = sc.collective()
    bad = next(
        Move(i, int(j), d)
        for i in range(col.n)
        for j in set(col.nb[i].tolist()) - {FREE}
        for d in (CW, CCW)
        if col.block_reason(Move(i, int(j), d)) is not None
    )
    res.moves = [bad]
    res.centers = [col.after(bad, check=False).centers]
    assert illegal_move(sc, res) != ""


def test_plot_outcomes_draws_every_stop_kind(tmp_path: Path) -> None:
    """planner_study.plot_outcomes has a colour for every outcome (a "time limit" stop, issue 33,
    made ts4_clutter fail after its sweep)."""
    from experiments.planner_study import OUTCOMES, plot_outcomes

    groups = {"p": {"runs": len(OUTCOMES), "outcomes": dict.fromkeys(OUTCOMES, 1)}}
    rows = [{"planner": "p", "converged": True, "moves": 10, "outcome": "converged"}]
    plot_outcomes({"panel": groups}, {"panel": rows}, tmp_path / "out.png", "T")
    assert (tmp_path / "out.png").exists()
