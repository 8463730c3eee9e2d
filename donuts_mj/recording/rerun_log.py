"""Headless rerun logging of a DONUT simulation, and video (MuJoCo offscreen renderer + H.264).

One :class:`Recording` writes one ``.rrd`` file (a rerun file sink, no viewer needed) and
optionally one MP4. Open the recording with ``rerun out.rrd``; ``docs/recording.md`` lists every
entity, the blueprint and the measured costs.

Timelines: ``sim_time`` (a duration, the simulated seconds) on everything logged from
:meth:`Recording.log_sim` / :meth:`Recording.log_event` / :meth:`Recording.log_frame`, plus
``move`` (a sequence, the plan's move index) once the caller passes ``move_index``. The video
samples carry ``sim_time`` only (a video stream needs strictly increasing timestamps; many frames
share one move index).

Interrupt safety: rerun's file sink writes from a background thread as it goes (its batcher
flushes at least every 200 ms; :class:`Recording` also calls ``flush()`` after every text event and
at most ``flush_every_s`` of wall time apart). A run killed with SIGKILL therefore leaves an
``.rrd`` with everything logged up to a fraction of a second before the kill; it lacks the footer
(the chunk manifest) a clean :meth:`Recording.close` writes, so check it with
``rerun rrd verify --check-footers false FILE``, or give it a footer with :func:`repair_rrd`
(``rerun rrd optimize``). Ctrl-C (``KeyboardInterrupt``) or any exception lands in the caller's
``finally``/``with``, where :meth:`Recording.close` finishes the MP4 and writes the footer. The MP4
is fragmented (``movflags=frag_keyframe+empty_moov``), so even a killed run leaves a playable MP4
up to its last keyframe (one every ``2 * fps`` frames).

Compaction: the file sink writes many small chunks; :meth:`Recording.close` then compacts the
file in place with ``rerun rrd optimize`` (:func:`~donuts_mj.recording.rrd.compact_rrd`, written
beside it and renamed over it) and keeps the chunk counts and sizes in :attr:`Recording.compaction`.
rerun's CLI runs with its analytics off and its files in a private folder, never the user's home
(see :mod:`donuts_mj.recording.rrd`).

Rendering: without a display the renderer uses EGL (``donuts_mj.recording.video.ensure_headless_gl``,
called when the first frame is rendered), which works with or without a GPU; set ``MUJOCO_GL``
yourself to choose another backend (``osmesa``).
"""

from __future__ import annotations

import atexit
import math
import sys
import time as _time
import weakref
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from donuts_mj.model.params import N_CONNECTORS
from donuts_mj.model.readback import module_centres_m, module_orientations_rad
from donuts_mj.recording.rrd import E_VIDEO, compact_rrd
from donuts_mj.recording.video import H264Encoder, ensure_headless_gl

if TYPE_CHECKING:
    from donuts_mj.magnets.bank import SEPBank
    from donuts_mj.sim import Simulation

#: m per R (a DONUT's radius, 23 mm) when no simulation told us its own ``handles.radius_m``.
R_M = 0.023
#: Height (m) at which the planar things are drawn: half the 20 mm board, the SEP plane.
Z_M = 0.01
#: Magnet force arrows: metres of arrow per newton (F_max ~ 1.1 N is drawn ~11 mm, ~0.5 R).
FORCE_SCALE_M_PER_N = 0.01
#: Forces below this (N) are not drawn.
FORCE_MIN_N = 1e-4
#: The actual paths get a new point once a centre moved this far (R) from the path's last point.
PATH_STEP_R = 0.02

# Entity paths (docs/recording.md lists them).
E_WORLD = "world"
E_RINGS = "world/modules/rings"
E_CENTRES = "world/modules/centres"
E_HEADING = "world/modules/orientation"
E_SEPS = "world/seps"
E_FORCES = "world/forces"
E_OBST_WALLS = "world/obstacles/walls"
E_OBST_OUTLINE = "world/obstacles/outlines"
E_LIGHT = "world/light"
E_PLAN_COM = "world/paths/planned/com"
E_PLAN_MODULES = "world/paths/planned/modules"
E_PLAN_STATE = "world/paths/planned/state"
E_ACT_COM = "world/paths/actual/com"
E_ACT_MODULES = "world/paths/actual/modules"
E_COM_DIST = "scalars/com_distance_R"
E_CHARGES = "scalars/charges"
E_CHARGES_TOTAL = "scalars/charges_total"
E_KINETIC = "scalars/kinetic_energy_J"
E_LOG = "log"

_LEVELS = {"TRACE", "DEBUG", "INFO", "WARN", "ERROR", "CRITICAL"}
_PALETTE = np.array(
    [  # tab10, one colour per module (cycled)
        [31, 119, 180],
        [255, 127, 14],
        [44, 160, 44],
        [214, 39, 40],
        [148, 103, 189],
        [140, 86, 75],
        [227, 119, 194],
        [127, 127, 127],
        [188, 189, 34],
        [23, 190, 207],
    ],
    dtype=np.uint8,
)
_GREY = np.array([150, 150, 150], dtype=float)
_RED = np.array([230, 30, 30], dtype=float)
_BLUE = np.array([30, 80, 230], dtype=float)


def _rgb(colour: np.ndarray) -> tuple[int, int, int]:
    """An (r, g, b) tuple of ints from a colour row."""
    r, g, b = (int(x) for x in colour[:3])
    return r, g, b


def module_colours(n: int) -> np.ndarray:
    """(n, 3) uint8, the colour of each module (tab10, cycled)."""
    return _PALETTE[np.arange(n) % len(_PALETTE)]


def sep_colours(levels: np.ndarray) -> np.ndarray:
    """(M, 3) uint8 colour per SEP: grey when off, towards red for N (+), blue for S (-) by |level|."""
    lv = np.clip(np.asarray(levels, dtype=float).reshape(-1), -1.0, 1.0)
    a = np.abs(lv)[:, None]
    target = np.where(lv[:, None] >= 0.0, _RED, _BLUE)
    return np.rint((1.0 - a) * _GREY + a * target).astype(np.uint8)


def kinetic_energy_J(model: mujoco.MjModel, data: mujoco.MjData) -> float:
    """0.5 qvel^T M qvel (J) with the joint-space inertia ``data.qM`` of the last step.

    Needs no model flag (``mjENBL_ENERGY`` would make every step compute it). Includes the ring
    hinges' motion and the armature of every dof.
    """
    v = np.asarray(data.qvel, dtype=float)
    mv = np.empty_like(v)
    mujoco.mj_mulM(model, data, mv, v)
    return 0.5 * float(v @ mv)


def _xyz(xy: np.ndarray, z: float = Z_M) -> np.ndarray:
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    return np.column_stack([xy, np.full(len(xy), z)])


def _close_if_alive(ref: weakref.ref[Recording]) -> None:
    """Close the referenced recording if it still exists (the atexit hook)."""
    r = ref()
    if r is not None:
        r.close()


class _Path:
    """A growing path as consecutive strips of at most ``SEG`` points, ``{entity}/{k:04d}``.

    Only the last strip is relogged when a point is added (once the path moved ``step_m`` from
    its last point), so the data per addition stays bounded however long the path gets; the
    finished strips stay visible (latest-at) from their time on.
    """

    SEG = 100

    def __init__(
        self, rec: rr.RecordingStream, entity: str, step_m: float, z: float, radius: float, colour: tuple[int, int, int]
    ) -> None:
        self.rec, self.entity, self.step, self.z = rec, entity, float(step_m), z
        self.radius, self.colour = radius, colour
        self.pts: list[np.ndarray] = []
        self.k = 0

    def add(self, xy: np.ndarray) -> None:
        xy = np.asarray(xy, dtype=float)
        if self.pts and not np.hypot(*(xy - self.pts[-1])) > self.step:
            return
        if len(self.pts) >= self.SEG:  # start the next strip where this one ends
            self.pts = [self.pts[-1]]
            self.k += 1
        self.pts.append(xy.copy())
        # (a first lone point too: the entity exists from the start)
        self.rec.log(
            f"{self.entity}/{self.k:04d}",
            rr.LineStrips3D([_xyz(np.array(self.pts), self.z)], radii=self.radius, colors=[self.colour]),
        )


class Recording:
    """Rerun ``.rrd`` (file sink) and MP4 output of a DONUT simulation run.

    Args:
        rrd_path: the ``.rrd`` to write (opened now, the blueprint sent); None for no rerun output.
        app_id: rerun application id.
        video_path: MP4 to write (H.264, yuv420p); implies ``render``.
        render: render a frame with MuJoCo's offscreen renderer at every :meth:`log_frame`
            (into the rerun video stream ``video`` and the MP4).
        width, height: frame size (pixels; even numbers, at most the model's offscreen buffer,
            1280 x 960 for ``build_collective``).
        fps: frames per second of *simulated* time, and the MP4's frame rate, so that the MP4 plays
            at real time: :meth:`log_frame` renders a frame only when the simulated time has reached
            the next 1/fps slot (calls in between are skipped), and each frame's timestamp is its
            slot (a stretch of simulated time with no call shows the last frame that long). The
            rerun video stream uses ``sim_time`` as its timestamps.
        force_scale_m_per_N: length of the magnet force arrows (m per N).
        flush_every_s: wall-time seconds between explicit flushes of the file sink.
        compact: compact the ``.rrd`` when it is closed (:func:`~donuts_mj.recording.rrd.compact_rrd`,
            ``rerun rrd optimize``); :attr:`compaction` then holds the chunk counts and sizes before
            and after. A compaction that fails leaves the file as written, with a warning.
    """

    def __init__(
        self,
        rrd_path: Path | None,
        *,
        app_id: str = "donuts",
        video_path: Path | None = None,
        render: bool = False,
        width: int = 480,
        height: int = 360,
        fps: float = 10.0,
        force_scale_m_per_N: float = FORCE_SCALE_M_PER_N,
        flush_every_s: float = 1.0,
        compact: bool = True,
    ) -> None:
        self.rrd_path = Path(rrd_path) if rrd_path is not None else None
        self.video_path = Path(video_path) if video_path is not None else None
        self.render = bool(render or self.video_path is not None)
        if width % 2 or height % 2 or width < 16 or height < 16:
            raise ValueError(f"frame size must be even numbers >= 16 pixels, got {width} x {height}")
        if not fps > 0:
            raise ValueError(f"fps must be > 0, got {fps}")
        self.width, self.height, self.fps = int(width), int(height), float(fps)
        self.force_scale = float(force_scale_m_per_N)
        self.flush_every_s = float(flush_every_s)
        self.compact = bool(compact)
        self.compaction: dict[str, int] | None = None  # set by close() when the .rrd was compacted
        self.frames = 0  # frames rendered (= video samples logged = MP4 frames)
        self.calls = 0  # log_sim calls
        self._closed = False
        self._closing = False
        self._radius_m = R_M
        self._goal_R: np.ndarray | None = None
        self._extent_pts_R: list[np.ndarray] = []  # what the video camera keeps in frame
        self._move: int | None = None
        self._com_path: _Path | None = None
        self._mod_paths: list[_Path] = []
        self._last_flush = _time.monotonic()
        self._renderer: Any = None
        self._camera: Any = None
        self._cam_box: np.ndarray | None = None
        self._renderer_model: Any = None
        self._last_frame_t: float | None = None
        self._first_frame_t: float | None = None  # simulated time of frame 0 (slot 0)
        self._last_slot = -1  # the frame slot (1/fps of simulated time) of the last frame
        self._obstacle_pts_R = np.zeros((0, 2))
        self._enc_rr: H264Encoder | None = None
        self._mp4: Any = None
        self._enc_mp4: H264Encoder | None = None
        self._styled = -1  # module count the static styles were logged for
        self._cols = module_colours(0)
        self._last_pt = np.zeros((0, 2))
        # Per-module cache, indexed by collective id (a simulation may hold only some modules).
        self._c = np.zeros((0, 2))  # centres, m
        self._th = np.zeros(0)  # orientations, rad
        self._ring = np.zeros((0, N_CONNECTORS + 1, 3))  # closed ring strips, m
        self._sep = np.zeros((0, N_CONNECTORS, 3))  # SEP faces, m
        self._lv = np.zeros((0, N_CONNECTORS))  # SEP levels
        self._lv_logged: np.ndarray | None = None
        self._charges_base = np.zeros(0)  # charges of the banks seen before the current one
        self._charges_now = np.zeros(0)
        self._bank: SEPBank | None = None
        self._bank_ids = np.zeros(0, dtype=int)
        self._bank_last = np.zeros(0)
        self._sep_angle = (2 * math.pi / N_CONNECTORS) * np.arange(N_CONNECTORS)

        self.rec: rr.RecordingStream | None = None
        if self.rrd_path is not None:
            self.rrd_path.parent.mkdir(parents=True, exist_ok=True)
            self.rec = rr.RecordingStream(app_id)
            self.rec.save(str(self.rrd_path))
            self.rec.send_blueprint(self.blueprint())
            self.rec.log(E_WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
            self.rec.log(E_COM_DIST, rr.SeriesLines(names="COM distance to goal (R)"), static=True)
            self.rec.log(E_KINETIC, rr.SeriesLines(names="kinetic energy (J)"), static=True)
            self.rec.log(E_CHARGES_TOTAL, rr.SeriesLines(names="bank charges, all modules"), static=True)
            if self.render:
                self.rec.log(E_VIDEO, rr.VideoStream(codec=rr.VideoCodec.H264), static=True)
        if self.video_path is not None:
            self.video_path.parent.mkdir(parents=True, exist_ok=True)
        # close() at interpreter exit too (weakly: the Recording may be collected before).
        ref = weakref.ref(self)
        self._atexit = lambda: _close_if_alive(ref)
        atexit.register(self._atexit)

    # -- blueprint -----------------------------------------------------------------------------
    def blueprint(self) -> rrb.Blueprint:
        """The layout: 3D world (top-down) and video on the left, plots and the text log right."""
        target, dist = np.zeros(2), 0.4
        if self._extent_pts_R:  # look down at the scenario (log_scene re-sends the blueprint)
            pts = np.vstack(self._extent_pts_R) * self._radius_m
            lo, hi = pts.min(axis=0) - 2 * self._radius_m, pts.max(axis=0) + 2 * self._radius_m
            target, dist = 0.5 * (lo + hi), 1.1 * float(np.max(hi - lo)) + 0.05
        world = rrb.Spatial3DView(
            origin=E_WORLD,
            name="collective",
            eye_controls=rrb.EyeControls3D(
                position=[target[0], target[1] - 0.1 * dist, dist],
                look_target=[target[0], target[1], 0.0],
                eye_up=[0.0, 0.0, 1.0],
            ),
        )
        left: list[Any] = [world]
        if self.render:
            left.append(rrb.Spatial2DView(origin=E_VIDEO, name="MuJoCo render"))
        plots = rrb.Vertical(
            rrb.TimeSeriesView(origin=E_COM_DIST, name="COM distance to goal (R)"),
            rrb.TimeSeriesView(
                origin="scalars", contents=[f"{E_CHARGES}/**", f"{E_CHARGES_TOTAL}/**"], name="bank charges"
            ),
            rrb.TimeSeriesView(origin=E_KINETIC, name="kinetic energy (J)"),
            rrb.TextLogView(origin=E_LOG, name="moves and failures"),
        )
        return rrb.Blueprint(
            rrb.Horizontal(rrb.Vertical(*left, row_shares=[3, 2][: len(left)]), plots, column_shares=[3, 2]),
            rrb.TimePanel(timeline="sim_time"),
            collapse_panels=False,
        )

    # -- scene ---------------------------------------------------------------------------------
    def log_scene(
        self, scenario: Any, planned_centers: Sequence[np.ndarray] | None = None, *, radius_m: float | None = None
    ) -> None:
        """Static things: obstacles (walls and outlines), the light source, the planned paths.

        Args:
            scenario: ``planners.scenarios.Scenario`` (``modules`` (N, 2), ``goal`` (2,),
                ``obstacles`` [(V, 2)], all in R) or anything with those attributes.
            planned_centers: the plan's module centres after each move, one (N, 2) array (R) per
                move (the plan file's ``centers``; a leading copy of the start state is recognised
                and dropped). Gives the planned COM path and per-module planned paths (from the
                start state on) and, at ``move`` = k, the planned state after move k.
            radius_m: metres per R (default: the last simulation's ``handles.radius_m``, else 23 mm).
        """
        if self._closed:
            return
        if radius_m is not None:
            self._radius_m = float(radius_m)
        R = self._radius_m
        goal = getattr(scenario, "goal", None)
        if goal is not None:
            self._goal_R = np.asarray(goal, dtype=float).reshape(2)
            self._extent_pts_R.append(self._goal_R[None, :])
        mods = getattr(scenario, "modules", None)
        if mods is not None:
            start_R = np.asarray(mods, dtype=float).reshape(-1, 2)
            self._extent_pts_R.append(start_R)
            fresh = len(self._c)
            self._grow(len(start_R))
            self._ideal(np.arange(fresh, len(start_R)), start_R[fresh:], np.zeros(len(start_R) - fresh))
        if planned_centers is not None and len(planned_centers):
            self._extent_pts_R.append(np.concatenate([np.asarray(p, float).reshape(-1, 2) for p in planned_centers]))
        obstacles = [
            np.asarray(getattr(o, "vertices", o), dtype=float).reshape(-1, 2)
            for o in (getattr(scenario, "obstacles", None) or [])
        ]
        if obstacles:
            self._obstacle_pts_R = np.vstack(obstacles)
        rec = self.rec
        if rec is None:
            return
        if self._extent_pts_R:
            rec.send_blueprint(self.blueprint(), make_active=True, make_default=True)
        H = 2 * Z_M
        if obstacles:
            verts: list[np.ndarray] = []
            tris: list[list[int]] = []
            outlines: list[np.ndarray] = []
            for poly in obstacles:
                p = poly * R
                k = len(p)
                base = sum(len(v) for v in verts)
                verts.append(np.vstack([_xyz(p, 0.0), _xyz(p, H)]))
                for e in range(k):
                    a, b = e, (e + 1) % k
                    tris.append([base + a, base + b, base + k + b])
                    tris.append([base + a, base + k + b, base + k + a])
                loop = np.vstack([p, p[:1]])
                outlines.append(_xyz(loop, H))
                outlines.append(_xyz(loop, 0.0))
            rec.log(
                E_OBST_WALLS,
                rr.Mesh3D(
                    vertex_positions=np.vstack(verts), triangle_indices=np.array(tris), albedo_factor=[115, 90, 75, 200]
                ),
                static=True,
            )
            rec.log(E_OBST_OUTLINE, rr.LineStrips3D(outlines, radii=0.0006, colors=[90, 60, 40]), static=True)
        if self._goal_R is not None:
            g = self._goal_R * R
            rec.log(
                E_LIGHT,
                rr.Points3D(_xyz(g, 2 * H), radii=0.25 * R, colors=[255, 215, 0], labels="light", show_labels=True),
                static=True,
            )
            beam = np.array([[g[0], g[1], 0.0], [g[0], g[1], 2 * H]])
            rec.log(f"{E_LIGHT}/beam", rr.LineStrips3D([beam], radii=0.0005, colors=[255, 215, 0]), static=True)
        if planned_centers is not None and len(planned_centers):
            targets = np.stack([np.asarray(p, dtype=float).reshape(-1, 2) for p in planned_centers])  # (S, N, 2)
            start = None if mods is None else np.asarray(mods, dtype=float).reshape(-1, 2)
            if start is not None and start.shape == targets.shape[1:] and np.allclose(targets[0], start):
                targets = targets[1:]  # the caller included the start state: keep only the targets
            states = (
                targets if start is None or start.shape != targets.shape[1:] else np.concatenate([start[None], targets])
            )  # the paths begin at the start
            com = states.mean(axis=1)
            rec.log(
                E_PLAN_COM,
                rr.LineStrips3D([_xyz(com * R, Z_M + 0.002)], radii=0.0008, colors=[255, 140, 0], labels="planned COM"),
                static=True,
            )
            n = states.shape[1]
            cols = module_colours(n)
            strips = [_xyz(states[:, i] * R, Z_M + 0.001) for i in range(n)]
            rec.log(
                E_PLAN_MODULES,
                rr.LineStrips3D(strips, radii=0.0003, colors=np.column_stack([cols, np.full(n, 140)])),
                static=True,
            )
            # The planned state after move k (its target) at move = k: discs of radius R.
            S = targets.shape[0]
            if S:
                rec.send_columns(
                    E_PLAN_STATE,
                    indexes=[rr.TimeColumn("move", sequence=np.arange(S))],
                    columns=rr.Points3D.columns(
                        positions=np.concatenate([_xyz(t * R, 0.0) for t in targets])
                    ).partition(np.full(S, n)),
                )
            rec.log(E_PLAN_STATE, rr.Points3D.from_fields(radii=[R], colors=[[200, 200, 200, 70]]), static=True)

    # -- state ---------------------------------------------------------------------------------
    def _set_time(self, sim: Simulation, move_index: int | None) -> None:
        rec = self._stream
        rec.set_time("sim_time", duration=float(sim.data.time))
        if move_index is not None:
            self._move = int(move_index)
            rec.set_time("move", sequence=self._move)

    def _grow(self, n: int) -> None:
        """Make the per-module cache (collective ids) hold ``n`` modules (new ones: ideal rings)."""
        old = len(self._c)
        if n <= old:
            return
        add = n - old
        self._c = np.vstack([self._c, np.zeros((add, 2))])
        self._th = np.concatenate([self._th, np.zeros(add)])
        self._ring = np.concatenate([self._ring, np.zeros((add, N_CONNECTORS + 1, 3))])
        self._sep = np.concatenate([self._sep, np.zeros((add, N_CONNECTORS, 3))])
        self._lv = np.vstack([self._lv, np.zeros((add, N_CONNECTORS))])
        self._charges_base = np.concatenate([self._charges_base, np.zeros(add)])
        self._charges_now = np.concatenate([self._charges_now, np.zeros(add)])
        self._ideal(np.arange(old, n), np.zeros((add, 2)), np.zeros(add))

    def _ideal(self, ids: np.ndarray, centres_R: np.ndarray, thetas: np.ndarray) -> None:
        """Undeformed rings of modules ``ids`` at ``centres_R`` (R) and ``thetas`` (rad)."""
        R = self._radius_m
        c = np.asarray(centres_R, dtype=float).reshape(-1, 2) * R
        th = np.asarray(thetas, dtype=float).reshape(-1)
        ang = th[:, None] + self._sep_angle[None, :]  # SEP p at theta + p * 30 deg, at R
        self._sep[ids, :, 0] = c[:, None, 0] + R * np.cos(ang)
        self._sep[ids, :, 1] = c[:, None, 1] + R * np.sin(ang)
        self._sep[ids, :, 2] = Z_M
        rv = R / math.cos(math.pi / N_CONNECTORS)  # flexible zones: the 12-gon's vertices
        va = ang - math.pi / N_CONNECTORS
        va = np.concatenate([va, va[:, :1]], axis=1)
        self._ring[ids, :, 0] = c[:, None, 0] + rv * np.cos(va)
        self._ring[ids, :, 1] = c[:, None, 1] + rv * np.sin(va)
        self._ring[ids, :, 2] = Z_M
        self._c[ids] = c
        self._th[ids] = th

    def set_layout(
        self, centres_R: np.ndarray, thetas_rad: np.ndarray | None = None, ids: Sequence[int] | None = None
    ) -> None:
        """Place modules kinematically (undeformed rings), e.g. those no simulation holds now.

        ``ids``: their collective ids (default 0..N-1). Shown from the next :meth:`log_sim` on,
        until a simulation that holds them is logged.
        """
        c = np.asarray(centres_R, dtype=float).reshape(-1, 2)
        idx = np.arange(len(c)) if ids is None else np.asarray(ids, dtype=int)
        self._grow(int(idx.max()) + 1 if len(idx) else 0)
        th = np.zeros(len(c)) if thetas_rad is None else np.asarray(thetas_rad, dtype=float)
        self._ideal(idx, c, th)

    def log_sim(
        self,
        sim: Simulation,
        move_index: int | None = None,
        goal_R: np.ndarray | None = None,
        module_ids: Sequence[int] | None = None,
    ) -> None:
        """Log the collective's state at ``sim.time`` (and ``move_index``, kept until changed).

        Modules (ring strips through the flexible zones, centres, orientation arrows), SEPs
        coloured by level, magnet force arrows, the actual paths so far, and the scalars: COM
        distance to ``goal_R`` (default the scenario's goal), bank charges per module, kinetic energy.

        ``module_ids`` (optional: the collective id of each of the simulation's modules, for a
        simulation of part of the collective) maps the simulation's modules onto the collective's;
        modules it does not hold are drawn where they were last seen (or as :meth:`set_layout` /
        the scenario placed them). Charges add up over successive simulations (SEP banks).
        """
        if self._closed:
            return
        h = sim.handles
        self._radius_m = float(h.radius_m)
        if goal_R is not None:
            self._goal_R = np.asarray(goal_R, dtype=float).reshape(2)
        rec = self.rec
        self.calls += 1
        if rec is None:
            return
        m, d = sim.model, sim.data
        R = self._radius_m
        n_local = h.n_modules
        ids = np.arange(n_local) if module_ids is None else np.asarray(module_ids, dtype=int).reshape(-1)
        self._grow(int(ids.max()) + 1)
        n = len(self._c)
        if self._styled != n:
            self._log_styles(n)
        self._set_time(sim, move_index)
        # The simulation's modules, into the cache.
        sep = d.site_xpos[h.sep_site]  # (n_local, 12, 3) SEP faces
        centres = module_centres_m(d, h)
        self._th[ids] = module_orientations_rad(d, h)
        self._c[ids] = centres
        # Rings: the 12 rigid segments are the chords between consecutive flexible zones (the
        # segment bodies' frames), closed. Colours, radii, labels are static (_log_styles).
        verts = d.xpos[h.sep_body]  # (n_local, 12, 3)
        self._ring[ids, :N_CONNECTORS] = verts
        self._ring[ids, N_CONNECTORS] = verts[:, 0]
        self._ring[ids, :, 2] = Z_M
        self._sep[ids] = sep
        self._sep[ids, :, 2] = Z_M
        bank = sim.sep_bank
        if bank is not None:
            self._lv[ids] = np.asarray(bank.levels, dtype=float).reshape(n_local, N_CONNECTORS)
            if bank is not self._bank:  # a new bank: fold the last one's charges into the base
                if self._bank is not None:
                    self._charges_base[self._bank_ids] += self._bank_last
                self._bank, self._bank_ids = bank, ids.copy()
            self._bank_last = np.asarray(bank.charges_per_module, dtype=float)
            self._charges_now = self._charges_base.copy()
            self._charges_now[ids] += self._bank_last
        # rerun's annotation has no (N, P, 3) array of strips, which it accepts (one strip per row)
        rec.log(E_RINGS, rr.LineStrips3D.from_fields(strips=self._ring))  # type: ignore[arg-type]
        c3 = _xyz(self._c)
        rec.log(E_CENTRES, rr.Points3D.from_fields(positions=c3))
        heading = np.column_stack([np.cos(self._th), np.sin(self._th), np.zeros(n)]) * (0.7 * R)
        rec.log(E_HEADING, rr.Arrows3D.from_fields(origins=c3, vectors=heading))
        sep_flat = self._sep.reshape(-1, 3)
        lv = self._lv.reshape(-1)
        if self._lv_logged is None or self._lv_logged.shape != lv.shape or not np.array_equal(lv, self._lv_logged):
            rec.log(E_SEPS, rr.Points3D.from_fields(positions=sep_flat, colors=sep_colours(lv)))
            self._lv_logged = lv.copy()
        else:
            rec.log(E_SEPS, rr.Points3D.from_fields(positions=sep_flat))
        f = np.asarray(sim.last_sep_force_N, dtype=float).reshape(-1, 2)
        on = np.nonzero(np.abs(f).sum(axis=1) > FORCE_MIN_N)[0]
        vec = np.zeros((len(on), 3))
        vec[:, :2] = f[on] * self.force_scale
        org = sep.reshape(-1, 3)[on].copy()
        org[:, 2] = Z_M
        rec.log(E_FORCES, rr.Arrows3D.from_fields(origins=org, vectors=vec))
        # Scalars.
        com = self._c.mean(axis=0)
        if self._goal_R is not None:
            rec.log(E_COM_DIST, rr.Scalars(float(np.hypot(*(com / R - self._goal_R)))))
        if self._bank is not None:
            rec.log(E_CHARGES, rr.Scalars(self._charges_now))
            rec.log(E_CHARGES_TOTAL, rr.Scalars(float(self._charges_now.sum())))
        rec.log(E_KINETIC, rr.Scalars(kinetic_energy_J(m, d)))
        # Actual paths: a new point once a centre moved PATH_STEP_R (see _Path).
        if self._com_path is None:
            self._com_path = _Path(rec, E_ACT_COM, PATH_STEP_R * R, Z_M + 0.002, 0.0008, (220, 20, 60))
        self._com_path.add(com)
        while len(self._mod_paths) < n:
            i = len(self._mod_paths)
            self._mod_paths.append(
                _Path(
                    rec,
                    f"{E_ACT_MODULES}/m{i:02d}",
                    PATH_STEP_R * R,
                    Z_M + 0.001,
                    0.0003,
                    _rgb(module_colours(i + 1)[i]),
                )
            )
            self._last_pt = np.vstack([self._last_pt, np.full((1, 2), np.inf)])
        moved = ids[~(np.hypot(*(self._c[ids] - self._last_pt[ids]).T) <= PATH_STEP_R * R)]
        for i in moved:
            self._mod_paths[i].add(self._c[i])
            self._last_pt[i] = self._c[i]
        self._maybe_flush()

    def _log_styles(self, n: int) -> None:
        """Static colours, radii and labels of the per-call entities (logged once per module count)."""
        rec = self._stream
        cols = module_colours(n)
        self._cols = cols
        names = [f"m{i:02d}" for i in range(n)]
        rec.log(E_RINGS, rr.LineStrips3D.from_fields(radii=[0.0006], colors=cols), static=True)
        rec.log(E_CENTRES, rr.Points3D.from_fields(radii=[0.0015], colors=cols, labels=names), static=True)
        rec.log(E_HEADING, rr.Arrows3D.from_fields(radii=[0.0005], colors=cols), static=True)
        rec.log(E_SEPS, rr.Points3D.from_fields(radii=[0.0012]), static=True)
        rec.log(E_FORCES, rr.Arrows3D.from_fields(radii=[0.0004], colors=[[255, 0, 255]]), static=True)
        rec.log(E_CHARGES, rr.SeriesLines(names=names, colors=cols, widths=1.0), static=True)
        self._styled = n
        self._lv_logged = None

    def log_event(
        self, text: str, level: str = "INFO", *, time_s: float | None = None, move_index: int | None = None
    ) -> None:
        """A line in the text log ``log`` (flushed to disk at once).

        At the current times (those of the last ``log_sim``), or at ``time_s`` / ``move_index``
        when given (which then become the current times). Levels: TRACE, DEBUG, INFO, WARN
        (or WARNING), ERROR, CRITICAL.
        """
        if self._closed or self.rec is None:
            return
        if time_s is not None:
            self.rec.set_time("sim_time", duration=float(time_s))
        if move_index is not None:
            self._move = int(move_index)
            self.rec.set_time("move", sequence=self._move)
        lv = str(level).upper()
        lv = "WARN" if lv == "WARNING" else lv
        self.rec.log(E_LOG, rr.TextLog(str(text), level=lv if lv in _LEVELS else "INFO"))
        self._flush()

    # -- video ---------------------------------------------------------------------------------
    def _fit_camera(self, centres_R: np.ndarray) -> None:
        """Top-down camera over the scenario's extent; refitted when a module leaves the frame."""
        R = self._radius_m
        pts = np.vstack([centres_R] + self._extent_pts_R)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        if len(self._obstacle_pts_R):  # obstacles near the action (clipped to 6 R around it)
            ob = np.clip(self._obstacle_pts_R, lo - 6.0, hi + 6.0)
            lo, hi = np.minimum(lo, ob.min(axis=0)), np.maximum(hi, ob.max(axis=0))
        lo, hi = lo - 1.6, hi + 1.6
        if self._cam_box is not None:
            blo, bhi = self._cam_box
            if np.all(centres_R.min(axis=0) - 1.0 >= blo) and np.all(centres_R.max(axis=0) + 1.0 <= bhi):
                return
            lo, hi = np.minimum(lo, blo), np.maximum(hi, bhi)
        self._cam_box = np.array([lo, hi])
        size = (hi - lo) * R
        aspect = self.width / self.height
        fovy = math.radians(float(self._renderer_model.vis.global_.fovy))
        half = 0.5 * max(size[0] / aspect, size[1])
        cam = self._camera
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = [*(0.5 * (lo + hi) * R), 0.0]
        cam.distance = half / math.tan(0.5 * fovy) * 1.05
        cam.azimuth = 90.0  # screen up = +y, screen right = +x
        cam.elevation = -90.0

    def _open_video(self, sim: Simulation) -> None:
        ensure_headless_gl()
        m = sim.model
        self._renderer_model = m
        self._renderer = mujoco.Renderer(m, self.height, self.width)
        flags = self._renderer.scene.flags
        for f in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION, mujoco.mjtRndFlag.mjRND_SKYBOX):
            flags[f] = 0
        self._camera = mujoco.MjvCamera()
        if self.rec is not None:
            self._enc_rr = H264Encoder(self.width, self.height, self.fps)
        if self.video_path is not None:
            import av

            self._mp4 = av.open(
                str(self.video_path),
                "w",
                format="mp4",
                options={"movflags": "frag_keyframe+empty_moov+default_base_moof"},
            )
            self._enc_mp4 = H264Encoder(self.width, self.height, self.fps, container=self._mp4)

    def render_frame(self, sim: Simulation) -> np.ndarray:
        """(height, width, 3) uint8 offscreen render of the current state (top-down camera)."""
        if self._renderer is None:
            self._open_video(sim)
        h = sim.handles
        centres_R = sim.data.site_xpos[h.sep_site][..., :2].mean(axis=1) / h.radius_m
        self._fit_camera(centres_R)
        self._renderer.update_scene(sim.data, camera=self._camera)
        self._add_sep_markers(sim)
        return self._renderer.render()

    def _add_sep_markers(self, sim: Simulation) -> None:
        """SEP state in the render: a small sphere per SEP that is on (red N, blue S)."""
        bank = sim.sep_bank
        if bank is None:
            return
        levels = np.asarray(bank.levels, dtype=float).reshape(-1)
        on = np.nonzero(np.abs(levels) > 0.05)[0]
        scn = self._renderer.scene
        pos = sim.data.site_xpos[sim.handles.sep_site.reshape(-1)]
        cols = sep_colours(levels) / 255.0
        size = np.array([0.0025, 0.0, 0.0])
        eye = np.eye(3).reshape(-1)
        for k in on:
            if scn.ngeom >= scn.maxgeom:
                break
            rgba = np.array([*cols[k], 1.0], dtype=np.float32)
            p = pos[k].copy()
            p[2] += 0.011  # on top of the board
            mujoco.mjv_initGeom(scn.geoms[scn.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE, size, p, eye, rgba)
            scn.ngeom += 1

    def log_frame(self, sim: Simulation) -> None:
        """Render a frame (if ``render``), into the MP4 and the rerun stream ``video`` at sim_time."""
        if self._closed or not self.render:
            return
        t = float(sim.data.time)
        slot = 0 if self._first_frame_t is None else self.frame_slot(t)
        if self._last_frame_t is not None and (t <= self._last_frame_t or slot <= self._last_slot):
            return  # not yet the next 1/fps of simulated time (timestamps must increase)
        rgb = self.render_frame(sim)
        if self._closed or self._closing:  # close() ran meanwhile (a signal handler)
            return
        if self._first_frame_t is None:
            self._first_frame_t = t
        self._last_frame_t, self._last_slot = t, slot
        self.frames += 1
        if self._enc_mp4 is not None:
            for pkt in self._enc_mp4.encode(rgb, pts=slot):
                self._mp4.mux(pkt)
        if self._enc_rr is not None:
            packets = self._enc_rr.encode(rgb, pts=slot)
            data = b"".join(bytes(p) for p in packets)
            if data:
                rec = self._stream
                rec.set_time("sim_time", duration=float(sim.data.time))
                if self._move is not None:  # many frames share a move index: keep it off the video
                    rec.disable_timeline("move")
                try:
                    rec.log(E_VIDEO, rr.VideoStream.from_fields(sample=np.frombuffer(data, dtype=np.uint8)))
                finally:
                    if self._move is not None:
                        rec.set_time("move", sequence=self._move)
        self._maybe_flush()

    def frame_slot(self, t: float) -> int:
        """The frame slot of simulated time ``t``: whole 1/fps periods since the first frame."""
        t0 = t if self._first_frame_t is None else self._first_frame_t
        return math.floor((t - t0) * self.fps + 1e-6)

    # -- flushing and closing --------------------------------------------------------------------
    def _maybe_flush(self) -> None:
        if _time.monotonic() - self._last_flush >= self.flush_every_s:
            self._flush()

    def _flush(self) -> None:
        if self.rec is not None:
            self.rec.flush(timeout_sec=5.0)
        self._last_flush = _time.monotonic()

    @property
    def _stream(self) -> rr.RecordingStream:
        """The open rerun stream (for the methods that run only while there is one)."""
        if self.rec is None:
            raise RuntimeError("Recording: no rerun stream is open")
        return self.rec

    def close(self) -> None:
        """Finish the MP4, flush and close the rerun file (with its footer). Idempotent."""
        if self._closed or self._closing:
            return
        self._closing = True
        try:
            errors: list[BaseException] = []
            if self._enc_mp4 is not None:
                try:
                    for pkt in self._enc_mp4.encode(None):
                        self._mp4.mux(pkt)
                except Exception as e:  # noqa: BLE001 - keep closing the rest
                    errors.append(e)
                try:
                    self._mp4.close()
                except Exception as e:  # noqa: BLE001
                    errors.append(e)
                self._enc_mp4 = None
                self._mp4 = None
            self._enc_rr = None  # zero latency: every frame's packet is already logged
            if self._renderer is not None:
                try:
                    self._renderer.close()
                except Exception as e:  # noqa: BLE001
                    errors.append(e)
                self._renderer = None
            if self.rec is not None:
                try:
                    self.rec.flush(timeout_sec=10.0)
                    self.rec.disconnect()  # finishes the file sink: writes the footer
                except Exception as e:  # noqa: BLE001
                    errors.append(e)
                if self.compact and not errors and self.rrd_path is not None:
                    try:
                        self.compaction = compact_rrd(self.rrd_path)
                    except Exception as e:  # noqa: BLE001 - the file as written is still a recording
                        why = getattr(e, "stderr", None) or e
                        why = " ".join(str(why.decode() if isinstance(why, bytes) else why).split())[-300:]
                        print(f"warning: {self.rrd_path} was not compacted ({why})", file=sys.stderr)
            self._closed = True
            try:
                atexit.unregister(self._atexit)
            except Exception:  # noqa: BLE001
                pass
            if errors:
                raise errors[0]
        finally:
            self._closed = True
            self._closing = False

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
