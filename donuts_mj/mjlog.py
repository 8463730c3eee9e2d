"""Where MuJoCo's own log goes: never into the working directory.

MuJoCo appends every warning ("Nan, Inf or huge value in QACC ...") to ``MUJOCO_LOG.TXT`` in the
current folder, which litters a user's (or the repository's) folder. :func:`route_mujoco_log`,
called when ``donuts_mj.model.collective`` is imported (every model is built there), points the
file at ``$TMPDIR/donuts-mujoco/MUJOCO_LOG.TXT`` (or ``$DONUTS_MUJOCO_LOG``); the warnings still
reach the console, and the simulator's blow-up guard still reports an unstable run itself.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import mujoco


def mujoco_log_path() -> Path:
    """The file MuJoCo's warnings are appended to (``$DONUTS_MUJOCO_LOG`` if set)."""
    env = os.environ.get("DONUTS_MUJOCO_LOG")
    return Path(env) if env else Path(tempfile.gettempdir()) / "donuts-mujoco" / "MUJOCO_LOG.TXT"


def route_mujoco_log() -> Path | None:
    """Point MuJoCo's log file away from the working directory; returns the new path (None when no
    temporary folder can be made: then the warnings go to the console only)."""
    path = mujoco_log_path()
    config = mujoco.MjLogConfig.get()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError:
        config.logto_file = False
        mujoco.MjLogConfig.set(config)
        return None
    config.logfile = str(path)
    mujoco.MjLogConfig.set(config)
    return path
