"""donuts calibrate bench: the search space, the scoring, and the whole pipeline in its quick form."""

from __future__ import annotations

import json

import pytest

from donuts_core.errors import DonutsError
from donuts_mj.calibrate import bench
from donuts_mj.model.params import load_profile


def test_the_shipped_space_has_a_source_and_a_physical_range_for_every_constant():
    space = bench.load_space()
    assert {b.key for b in space} >= {"friction.table", "friction.module"}
    for b in space:
        assert b.low < b.high and len(b.source) > 40
        load_profile("nominal").with_overrides({b.key: b.low})


@pytest.mark.parametrize(
    "text, match",
    [
        ("[friction]\ntable = { low = 0.5, high = 0.2, source = 'x' }\n", "low < high"),
        ("[friction]\ntable = { low = 0.1, high = 0.2 }\n", "source"),
        ("[friction]\nnope = { low = 0.1, high = 0.2, source = 'x' }\n", "nope"),
        (
            "[stiffness]\nhinge_damping_Nms_per_rad = { low = 0.0, high = 1e-4, log = true, source = 'x' }\n",
            "> 0 when log",
        ),
        ("", "names no constant"),
    ],
)
def test_a_bad_space_file_is_refused_with_one_line(tmp_path, text, match):
    path = tmp_path / "space.toml"
    path.write_text(text)
    with pytest.raises(DonutsError, match=match):
        bench.load_space(path)


def test_scoring_prefers_the_bench_rate_and_the_consistency_test_can_reject():
    assert bench.log_likelihood(15, 16) > bench.log_likelihood(8, 16) > bench.log_likelihood(0, 16)
    assert bench.consistent_with_bench(48, 50) == pytest.approx(1.0)
    assert bench.consistent_with_bench(47, 50) > 0.05
    assert bench.consistent_with_bench(30, 50) < 0.05


def test_quick_calibration_writes_a_loadable_bench_profile(tmp_path, monkeypatch):
    from donuts_core.sweep import RunnerOptions
    from donuts_mj.cli.main import main

    out = tmp_path / "cal"
    summary = bench.run(out, True, options=RunnerOptions(workers=0, progress=False))
    doc = json.loads((out / "calibration.json").read_text())
    assert doc["bench"] == {"successes": 48, "trials": 50, "primitive": "rotation-translation"}
    assert len(doc["search"]) == 4 and len(doc["confirmed"]) == 2
    profile = load_profile(out / "bench.toml")
    for b in bench.load_space():
        assert profile.sources[b.key].startswith("CALIBRATED: donuts calibrate bench")
        assert f"[{b.low:g}, {b.high:g}]" in profile.sources[b.key]
    assert summary["confirmed_candidates"] == 2
    assert (out / "calibration.md").read_text().startswith("| constant |")
    if len({e["log_likelihood"] for e in doc["search"]}) == 1:  # a flat objective has no importances
        assert doc["importances"] == {} and "flat objective" in (out / "calibration.md").read_text()
    # a second run into the same folder needs --resume; with it, nothing is run again
    with pytest.raises(DonutsError, match="--resume"):
        bench.run(out, True, options=RunnerOptions(workers=0, progress=False))
    again = bench.run(out, True, options=RunnerOptions(workers=0, progress=False, resume=True))
    assert again["best_confirmed"] == summary["best_confirmed"]
    # --install never replaces a shipped profile without --force
    shipped = tmp_path / "profiles" / "bench.toml"
    shipped.parent.mkdir()
    shipped.write_text("# mine\n")
    import donuts_mj.primitives.tune as tune

    monkeypatch.setattr(tune, "profiles_dir", lambda: shipped.parent)
    assert main(["calibrate", "bench", "--quick", "--workers", "0", "--install", "--out", str(tmp_path / "c2")]) == 2
    assert shipped.read_text() == "# mine\n" and not (tmp_path / "c2").exists()


def test_validation_verdicts_follow_the_wilson_interval():
    from donuts_mj.calibrate.bench import VALIDATION, verdict

    works, fails = VALIDATION[0], VALIDATION[1]
    assert works.works and not fails.works
    assert verdict(works, 45, 50) == "agrees" and verdict(fails, 45, 50) == "disagrees"
    assert verdict(works, 3, 50) == "disagrees" and verdict(fails, 3, 50) == "agrees"
    assert verdict(works, 25, 50) == "undecided" and verdict(fails, 1, 2) == "undecided"


def test_bench_validation_quick_runs_on_the_held_out_seeds(tmp_path):
    import json

    from donuts_core.sweep import trial_seed
    from donuts_mj.calibrate.bench import VALIDATE_SEED_OFFSET, VALIDATION
    from experiments.bench_validation import main

    assert main(["--quick", "--profile", "nominal", "--workers", "0", "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "validation.json").read_text())
    (block,) = doc["blocks"]
    assert [r["finding"] for r in block["findings"]] == [f.name for f in VALIDATION]
    assert all(r["trials"] == 2 and sum(r["counts"].values()) == 2 for r in block["findings"])
    store = (tmp_path / "runs" / "chosen" / "rotation.trials.csv").read_text()
    assert str(trial_seed(VALIDATE_SEED_OFFSET, 0)) in store  # the validation seeds, not the search's
    assert "| nominal | gear_half_mass |" in (tmp_path / "validation.md").read_text()
