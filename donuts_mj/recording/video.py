"""Offscreen video of a simulation: headless OpenGL for MuJoCo's renderer, and H.264 encoding (PyAV's
libx264) for the MP4 and for rerun's video stream."""

from __future__ import annotations

import os
import sys
from fractions import Fraction
from typing import Any

import numpy as np


def ensure_headless_gl() -> None:
    """Let MuJoCo's renderer work without a display (Linux): use EGL, which works with or without a
    GPU, unless the user chose a backend with ``MUJOCO_GL`` or a display is there.

    MuJoCo picks its OpenGL backend when it is imported; without ``MUJOCO_GL`` it picks GLFW, which
    needs a display. Called just before a renderer is made, never at import.
    """
    if not sys.platform.startswith("linux") or os.environ.get("DISPLAY"):
        return
    if os.environ.get("MUJOCO_GL", "egl").lower() != "egl":
        return
    try:
        from mujoco.rendering.classic import gl_context
    except ImportError:  # pragma: no cover - other MuJoCo layouts
        return
    if getattr(gl_context, "_MUJOCO_GL", None) in ("", None, "glfw"):
        from mujoco.egl import GLContext

        gl_context.GLContext = GLContext


class H264Encoder:
    """One libx264 encoder, yuv420p, no B-frames, zero latency: one packet out per frame in."""

    def __init__(self, width: int, height: int, fps: float, container: Any = None) -> None:
        import av

        rate = Fraction(fps).limit_denominator(1000)
        opts = {"preset": "veryfast", "tune": "zerolatency", "crf": "23"}
        if container is not None:
            self.stream = container.add_stream("libx264", rate=rate, options=opts)
            self.ctx = self.stream.codec_context
        else:
            self.stream = None
            self.ctx = av.CodecContext.create("libx264", "w")
            self.ctx.framerate = rate
            self.ctx.time_base = 1 / rate
            self.ctx.options = opts
        self.ctx.width, self.ctx.height = width, height
        self.ctx.pix_fmt = "yuv420p"
        self.ctx.max_b_frames = 0
        self.ctx.gop_size = max(1, int(round(2 * fps)))
        self.n = 0

    def encode(self, rgb: np.ndarray | None, pts: int | None = None) -> list[Any]:
        """Encode one frame at ``pts`` (in frames of 1/fps; default: the next frame); None flushes.
        A gap in ``pts`` holds the previous frame on screen that long."""
        import av

        if rgb is None:
            return list(self.ctx.encode(None))
        frame = av.VideoFrame.from_ndarray(rgb, format="rgb24")
        if pts is not None and pts < self.n:
            raise ValueError(f"frame pts must increase: got {pts} after {self.n - 1}")
        frame.pts = self.n if pts is None else int(pts)
        self.n = frame.pts + 1
        return list(self.ctx.encode(frame))
