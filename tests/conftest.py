"""Shared fixtures: the reference data copied into tests/data (see tests/data/README.md)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
#: Reference fixtures inside the repository; a user's clone has nothing beside it.
DATA = REPO / "tests" / "data"


def _load(name: str) -> dict:
    path = DATA / name
    if not path.exists():
        pytest.fail(f"reference fixture {path} is missing (tests/data/README.md lists them)")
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
