"""Argument helpers shared by the ``donuts`` sub-commands (no MuJoCo: ``donuts plan`` never loads it)."""

from __future__ import annotations

from donuts_core.errors import DonutsError


def parse_sets(items: list[str]) -> dict[str, str]:
    """``["friction.table=0.2", ...]`` from repeated ``--set NAME=VALUE`` -> ``{name: value}``."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise DonutsError(f"--set expects NAME=VALUE, got {item!r}")
        out[key.strip()] = value.strip()
    return out
