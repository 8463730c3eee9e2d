"""A user's clone has no ../shared: the package and the tests carry the data they need."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: Source trees that ship or test the product (the reference material is for developers only).
CODE_DIRS = ("donuts_mj", "planners", "experiments", "benchmarks", "tests", "models")
SHARED_REF = re.compile(r"\.\./shared|[\"']shared[\"']\s*/|parent\s*/\s*[\"']shared[\"']")


def _tracked_files() -> list[Path]:
    out = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        pytest.skip("not a git checkout")  # an sdist: nothing to copy from
    return [REPO / line for line in out.stdout.splitlines() if line]


def test_no_code_reads_the_reference_folder():
    offenders = []
    for path in _tracked_files():
        rel = path.relative_to(REPO)
        if rel.parts[0] not in CODE_DIRS or path.suffix not in (".py", ".toml", ".json", ".cfg"):
            continue
        if path.resolve() == Path(__file__).resolve():
            continue
        if SHARED_REF.search(path.read_text(encoding="utf-8", errors="replace")):
            offenders.append(str(rel))
    assert not offenders, f"these files point at ../shared, which a user's clone lacks: {offenders}"


def test_reference_data_tests_pass_in_a_copy_without_shared(tmp_path):
    """Copy the tracked tree into an empty folder (no ../shared beside it) and run the tests that
    use the reference fixtures there, importing the copy's packages."""
    copy = tmp_path / "clone"
    for path in _tracked_files():
        if not path.is_file():
            continue
        dest = copy / path.relative_to(REPO)
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(path, dest)
    assert not (tmp_path / "shared").exists()
    tests = ["tests/test_world.py", "tests/test_scenarios.py", "tests/test_sensing.py"]
    run = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *tests],
        cwd=copy,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-2000:]
    assert " passed" in run.stdout
