"""Regressions found while type-checking donuts_core and donuts_mj (issue 12).

magnet_laws_vs_gap.csv of ``donuts calibrate magnet``: a header, then one row of numbers per gap.
``law_comparison`` passed the header and the rows to ``write_csv(path, rows, fields)``
the wrong way round, so the file held the rows as one header line of tuples and the column names
split into letters (the calibration test only checked that the file is not empty).
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from donuts_mj.calibrate.magnet import REFERENCE_MODELS, law_comparison
from donuts_mj.execution.report import _figure


def test_law_comparison_csv_has_header_and_numeric_rows(tmp_path):
    gaps_m = np.linspace(0.0, 4e-3, 5)
    law_comparison(tmp_path, gaps_m, {m: np.linspace(1.0, 0.1, 5) for m in REFERENCE_MODELS})
    with open(tmp_path / "magnet_laws_vs_gap.csv", newline="") as fh:
        header, *rows = list(csv.reader(fh))
    assert header[0] == "face_gap_m"
    assert header[-len(REFERENCE_MODELS) :] == [f"magpylib_{m}_NS_N" for m in REFERENCE_MODELS]
    # the gaps, plus the contact and 2 mm gaps the summary reads (unique, sorted)
    assert len(rows) >= len(gaps_m)
    values = np.array(rows, dtype=float)
    assert values.shape[1] == len(header)
    assert np.all(np.diff(values[:, 0]) > 0)
    assert np.all(np.isfinite(values))


def test_report_figure_of_a_plan_without_stored_centres(tmp_path):
    """A plan may store ``"centers": null`` (load_plan replays the moves): the run report's figure
    drew the planned path from it and raised TypeError (hypothesis found it in the CLI contract)."""
    plan = {"scenario": {"modules": [[0.0, 0.0], [2.0, 0.0]], "goal": [5.0, 0.0]}, "centers": None}
    execution = {
        "moves": [],
        "final": {"centres_R": [[0.0, 0.0], [2.0, 0.0]]},
        "plan": {"planner": "faf1", "scenario": "two"},
    }
    path = _figure(execution, plan, tmp_path / "paths.png")
    assert path.stat().st_size > 0


def test_plan_with_centers_not_a_list_is_refused_in_one_line(tmp_path):
    """``"centers": false`` (or a number) reached ``len()`` and raised TypeError instead of the plan
    error (hypothesis found it in the CLI contract, tests/test_cli_contract.py)."""
    from donuts_core.errors import DonutsError
    from planners.plan import load_plan, plan_to_json
    from planners.registry import get_planner
    from planners.scenarios import make_scenario

    sc = make_scenario("ts1", 4, 0)
    doc = plan_to_json(sc, get_planner("faf1")(sc, seed=0, max_moves=2))
    load_plan_ok = tmp_path / "ok.json"
    load_plan_ok.write_text(json.dumps(doc))
    load_plan(load_plan_ok)  # the plan itself is valid
    for value in (False, True, 3, 2.5, "centres", {"x": 1}):
        path = tmp_path / "plan.json"
        path.write_text(json.dumps(doc | {"centers": value}))
        with pytest.raises(DonutsError, match="'centers' must be a list"):
            load_plan(path)
