"""Shared fixtures: paths to the reference data in ../shared (tests may read it; the product may not)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "reference"


def _load(name: str) -> dict:
    path = SHARED / name
    if not path.exists():
        pytest.fail(f"reference data {path} is missing: the tests need ../shared beside the repository")
    return json.loads(path.read_text())


@pytest.fixture(scope="session")
def config1() -> dict:
    return _load("configuration_1.json")


@pytest.fixture(scope="session")
def config1_centers(config1) -> np.ndarray:
    return np.array([m["center"] for m in config1["modules"]])


@pytest.fixture(scope="session")
def fixed_configs() -> dict:
    return _load("fixed_configs.json")["layouts"]
