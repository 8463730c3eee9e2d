"""experiments.feet_equivalence: the paired exact McNemar test, the comparison of feet folders, and the quick run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from experiments import feet_equivalence as fe


def test_mcnemar_exact_counts_and_p() -> None:
    ref = [True] * 42 + [False] * 8
    other = [True] * 24 + [False] * 18 + [False] * 8  # 18 succeed with the reference only
    t = fe.mcnemar_exact(ref, other)
    assert (t["both_success"], t["ref_only"], t["other_only"], t["both_failed"]) == (24, 18, 0, 8)
    assert t["p_value"] == pytest.approx(2 * 0.5**18, rel=1e-12)
    same = fe.mcnemar_exact(ref, ref)
    assert same["p_value"] == 1.0 and same["ref_only"] == same["other_only"] == 0
    balanced = fe.mcnemar_exact([True, False] * 5, [False, True] * 5)  # 5 and 5 discordant: no difference
    assert balanced["p_value"] == pytest.approx(1.0)


def _write(folder: Path, condition: str, outcomes: list[str], seeds: list[int]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    rows = [{"trial": k, "seed": s, "outcome": o} for k, (o, s) in enumerate(zip(outcomes, seeds, strict=False))]
    (folder / f"{condition}.json").write_text(json.dumps({"condition": condition, "command": "x", "trials": rows}))


def test_compare_only_reads_folders_and_pairs_by_seed(tmp_path: Path, capsys) -> None:
    seeds = list(range(100, 120))
    _write(tmp_path / "feet12", "rotation", ["success"] * 18 + ["slid"] * 2, seeds)
    _write(tmp_path / "feet3", "rotation", ["success"] * 6 + ["slid"] * 12 + ["detached", "slid"], seeds)
    assert fe.main(["--compare-only", "--out", str(tmp_path), "--feet", "12", "3", "--only", "rotation"]) == 0
    doc = json.loads((tmp_path / "equivalence.json").read_text())
    (row,) = doc["rows"]
    assert (row["success_ref"], row["success_other"], row["ref_only"], row["other_only"]) == (18, 6, 12, 0)
    assert row["p_value"] == pytest.approx(2 * 0.5**12) and row["different"]
    assert row["counts_other"]["slid"] == 13 and row["counts_other"]["detached"] == 1
    assert row["same_class"] == 6 + 1  # the successes kept, and trial 19 slid both times
    assert doc["verdict"]["3"]["different_conditions"] == ["rotation"]
    assert "| rotation | 3 | 18/20 | 6/20 |" in (tmp_path / "equivalence.md").read_text()

    # other seeds with 3 feet: not the same draws, refused in one line (exit 2 through run_main)
    _write(tmp_path / "feet3", "rotation", ["success"] * 20, [s + 1 for s in seeds])
    from experiments.common import run_main

    assert (
        run_main(lambda: fe.main(["--compare-only", "--out", str(tmp_path), "--feet", "12", "3", "--only", "rotation"]))
        == 2
    )
    assert "not the same draws" in capsys.readouterr().err
    # a feet count that was not run
    assert (
        run_main(lambda: fe.main(["--compare-only", "--out", str(tmp_path), "--feet", "12", "6", "--only", "rotation"]))
        == 2
    )
    assert "feet6/rotation.json is missing" in capsys.readouterr().err


def test_committed_study_verdict() -> None:
    """The committed study (docs/results/feet_equivalence) read again gives the committed verdict."""
    folder = Path(__file__).resolve().parents[1] / "docs" / "results" / "feet_equivalence"
    result = fe.compare(folder, fe.DEFAULT_CONDITIONS, fe.DEFAULT_FEET)
    assert result == json.loads((folder / "equivalence.json").read_text())
    assert result["verdict"]["6"]["different_conditions"] == []
    assert "rotation" in result["verdict"]["3"]["different_conditions"]


@pytest.mark.slow
def test_feet_equivalence_quick(tmp_path: Path) -> None:
    """Two rotation trials with 12 and with 6 feet, on the same seeds, then compared."""
    assert fe.main(["--quick", "--workers", "0", "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "equivalence.json").read_text())
    (row,) = doc["rows"]
    assert row["feet"] == 6 and row["pairs"] == 2 and row["errors"] == 0
    a = json.loads((tmp_path / "feet12" / "rotation.json").read_text())
    b = json.loads((tmp_path / "feet6" / "rotation.json").read_text())
    assert [r["seed"] for r in a["trials"]] == [r["seed"] for r in b["trials"]]
    assert "geometry.feet=6" in b["command"]
    assert row["success_ref"] == sum(r["outcome"] == "success" for r in a["trials"])
