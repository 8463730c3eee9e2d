"""Load the SEP plugin library (``donuts_mj/native/_sep_plugin*``) into MuJoCo, once per process.

Kept apart from ``donuts_mj.native`` and free of the package's other imports: MuJoCo calls
:func:`register_with_mujoco` while ``import mujoco`` runs (entry point ``mujoco.plugins`` in
``pyproject.toml``), so that a model saved with the plugin (``donuts_mj.builder.save_xml``) opens
in ``python -m mujoco.viewer`` and any other MuJoCo program of this environment.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from importlib import machinery
from pathlib import Path

import mujoco


@dataclass(frozen=True)
class LoadStatus:
    """Whether the plugin library is loaded in this process, from where, and if not, why."""

    ok: bool
    path: str | None
    reason: str


# A MuJoCo plugin library registers itself once per process (mj_loadPluginLibrary); this records
# the outcome so that every later call returns it instead of loading again.
_status: LoadStatus | None = None


def library_path() -> Path | None:
    """The built plugin library next to this file, or None if the install did not build it."""
    here = Path(__file__).resolve().parent / "native"
    for suffix in machinery.EXTENSION_SUFFIXES:
        p = here / f"_sep_plugin{suffix}"
        if p.is_file():
            return p
    return None


def load() -> LoadStatus:
    """Load and register the plugin library (once per process); never raises."""
    global _status
    if _status is not None:
        return _status
    path = library_path()
    if path is None:
        _status = LoadStatus(False, None, "the plugin library was not built (no C compiler at install?)")
        return _status
    try:
        lib = ctypes.CDLL(str(path))
        built = int(lib.donuts_sep_header_version())
    except (OSError, AttributeError) as exc:
        _status = LoadStatus(False, str(path), f"cannot open {path.name}: {exc}")
        return _status
    # the header version encodes major * 1e6 + minor * 1e3 + patch; the ABI is that of the minor
    running = int(mujoco.mj_version())
    if built // 1000 != _version_code(running) // 1000:
        _status = LoadStatus(
            False, str(path), f"built against MuJoCo {built}, running {mujoco.__version__}: reinstall the package"
        )
        return _status
    try:
        mujoco.mj_loadPluginLibrary(str(path))
    except Exception as exc:  # noqa: BLE001 -- MuJoCo raises its own error types here
        _status = LoadStatus(False, str(path), f"mj_loadPluginLibrary failed: {exc}")
        return _status
    _status = LoadStatus(True, str(path), "")
    return _status


def _version_code(v: int) -> int:
    """mj_version() in the header's encoding (4.1.0: mj_version 4001000 or, older, 410)."""
    return v if v >= 100000 else (v // 100) * 1000000 + (v // 10 % 10) * 1000 + v % 10


def register_with_mujoco() -> None:
    """Entry point for ``import mujoco``: load the plugin if it was built; never raises or prints."""
    load()
