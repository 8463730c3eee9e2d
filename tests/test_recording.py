"""Headless rerun logging and video (donuts_mj.recording.rerun_log): read back with rerun's own reader.

Rendering uses MuJoCo's offscreen renderer with MUJOCO_GL=egl (works without a GPU); frames are
small to keep the file fast.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

av = pytest.importorskip("av")

from donuts_mj.magnets.bank import SEPBank  # noqa: E402 (after the importorskip of av)
from donuts_mj.model.collective import Layout, build_collective  # noqa: E402
from donuts_mj.model.params import load_profile  # noqa: E402
from donuts_mj.recording import rerun_log as recmod  # noqa: E402
from donuts_mj.recording.rerun_log import Recording  # noqa: E402
from donuts_mj.recording.rrd import repair_rrd, rrd_summary, rrd_video_samples, run_rerun  # noqa: E402
from donuts_mj.sim import Simulation  # noqa: E402
from planners.scenarios import Scenario  # noqa: E402

W, H = 128, 96
OBSTACLE = np.array([[4.0, -3.0], [6.0, -3.0], [6.0, -1.5], [4.0, -1.5]])
GOAL = np.array([6.0, 3.0])
PLAN = [
    np.array([[0.0, 0.0], [2.0, 0.0], [4.0, 0.0]]),
    np.array([[0.0, 0.0], [2.0, 0.0], [3.732, 1.0]]),
    np.array([[0.0, 0.0], [2.0, 0.0], [3.0, 1.732]]),
]

EXPECTED = [
    "/world/modules/rings",
    "/world/modules/centres",
    "/world/modules/orientation",
    "/world/seps",
    "/world/forces",
    "/world/obstacles/walls",
    "/world/obstacles/outlines",
    "/world/light",
    "/world/paths/planned/com",
    "/world/paths/planned/modules",
    "/world/paths/planned/state",
    "/world/paths/actual/com",
    "/scalars/com_distance_R",
    "/scalars/charges",
    "/scalars/charges_total",
    "/scalars/kinetic_energy_J",
    "/log",
    "/video",
]


def _make_sim() -> Simulation:
    prof = load_profile("nominal")
    col = build_collective(Layout.of(PLAN[0], obstacles_R=[OBSTACLE], goal_R=GOAL), prof)
    levels = np.zeros((3, 12))
    levels[1, 0], levels[2, 6] = 1.0, -1.0  # module 1's SEP 0 (N) faces module 2's SEP 6 (S)
    return Simulation(col.model, col.make_data(), prof, SEPBank(3, prof.sep_params(), levels), col.handles)


def _scenario() -> Scenario:
    return Scenario(modules=PLAN[0], goal=GOAL, obstacles=[OBSTACLE], name="t")


def _decode_count(samples: list[bytes]) -> int:
    ctx = av.CodecContext.create("h264", "r")
    n = 0
    for s in samples:
        n += len(ctx.decode(av.Packet(s)))
    n += len(ctx.decode(None))
    return n


def _mp4_frames(path: Path) -> int:
    with av.open(str(path)) as c:
        return sum(1 for _ in c.decode(video=0))


def _rerun(*args: str) -> subprocess.CompletedProcess:
    return run_rerun(*args, capture_output=True, text=True, timeout=60)  # analytics off, not in HOME


def test_recording_round_trip(tmp_path: Path) -> None:
    sim = _make_sim()
    rrd, mp4 = tmp_path / "run.rrd", tmp_path / "run.mp4"
    n_frames = 6
    with Recording(rrd, video_path=mp4, render=True, width=W, height=H, fps=50) as rec:  # a frame per 20 ms
        rec.log_scene(_scenario(), PLAN)
        rec.log_event("start")
        for k in range(n_frames):
            sim.step(20)
            rec.log_sim(sim, move_index=k // 3)
            rec.log_frame(sim)
        rec.log_event("move 1 failed: mover detached", "WARNING", time_s=sim.time, move_index=1)
    rec.close()  # idempotent
    assert rec.closed and rec.frames == n_frames

    rows = rrd_summary(rrd)
    missing = [e for e in EXPECTED if not any(r == e or r.startswith(e + "/") for r in rows)]
    assert not missing, f"entities missing from the .rrd: {missing}"
    for e in ("/world/modules/rings", "/world/seps", "/world/forces", "/scalars/kinetic_energy_J"):
        assert rows[e] == n_frames, (e, rows[e])
    assert rows["/log"] == 2
    assert rows["/world/paths/planned/state"] == len(PLAN) - 1  # PLAN[0] is the start state

    samples = rrd_video_samples(rrd)
    assert len(samples) == n_frames  # one video sample per log_frame
    times = [t for t, _ in samples]
    assert times == sorted(times) and len(set(times)) == n_frames
    assert _decode_count([s for _, s in samples]) == n_frames  # a decodable H.264 stream
    assert _mp4_frames(mp4) == n_frames

    # The blueprint went into the same file; the clean close wrote the footer.
    from rerun.chunk import RrdReader

    assert RrdReader(str(rrd)).blueprints()
    res = _rerun("rrd", "verify", str(rrd))
    assert res.returncode == 0, res.stdout + res.stderr


def test_magnet_forces_and_sep_colours(tmp_path: Path) -> None:
    sim = _make_sim()
    sim.step(5)
    assert np.abs(sim.last_sep_force_N).max() > 0.1  # the facing N/S pair attracts
    cols = recmod.sep_colours(np.array([1.0, -1.0, 0.0, 0.5]))
    assert tuple(cols[0]) == (230, 30, 30) and tuple(cols[1]) == (30, 80, 230)
    assert tuple(cols[2]) == (150, 150, 150)
    assert recmod.kinetic_energy_J(sim.model, sim.data) >= 0.0


def test_video_without_rrd(tmp_path: Path) -> None:
    sim = _make_sim()
    mp4 = tmp_path / "only.mp4"
    rec = Recording(None, video_path=mp4, width=W, height=H, fps=100)  # a frame per 10 ms
    for _ in range(3):
        sim.step(10)
        rec.log_sim(sim, move_index=0)  # no rerun output: a no-op apart from bookkeeping
        rec.log_frame(sim)
    rec.log_frame(sim)  # same simulated instant: no second frame (timestamps must increase)
    assert rec.frames == 3
    rec.close()
    rec.log_frame(sim)  # after close: ignored
    assert _mp4_frames(mp4) == 3


def _mp4_times(path: Path) -> list[float]:
    with av.open(str(path)) as c:
        return [float(f.time) for f in c.decode(video=0)]


def test_mp4_plays_at_real_time(tmp_path: Path) -> None:
    """One second of MP4 per simulated second, whatever rate log_frame is called at (the executor
    calls it every 50 ms of simulated time; the MP4 runs at 10 fps)."""
    sim = _make_sim()
    mp4 = tmp_path / "rt.mp4"
    fps = 10.0
    rec = Recording(None, video_path=mp4, width=W, height=H, fps=fps)
    t_first = None
    for _ in range(40):  # 2 s simulated, a call every 50 ms
        sim.step(50)
        rec.log_frame(sim)
        t_first = sim.time if t_first is None else t_first
    span = sim.time - t_first
    assert rec.frames == int(span * fps + 1e-6) + 1  # one frame per 1/fps of simulated time
    sim.data.time += 3.0  # simulated time with no frames (a long move without rendering): held
    sim.step(1)
    rec.log_frame(sim)
    span = sim.time - t_first
    rec.close()
    times = _mp4_times(mp4)
    assert len(times) == rec.frames and times == sorted(times)
    duration = times[-1] + 1.0 / fps
    assert abs(duration - span) <= 1.0 / fps + 1e-6, (duration, span)
    # each frame is shown at its simulated time (relative to the first frame)
    assert times[-1] == pytest.approx(span, abs=1.0 / fps)


_LOOP = textwrap.dedent("""
    import signal, sys, time
    from pathlib import Path
    # a shell's background job starts with SIGINT ignored, and Python then installs no
    # KeyboardInterrupt handler: restore it, so the test does not depend on how pytest was started
    signal.signal(signal.SIGINT, signal.default_int_handler)
    sys.path.insert(0, {tests!r})
    from test_recording import _make_sim, _scenario, PLAN, W, H
    from donuts_mj.recording.rerun_log import Recording

    sim = _make_sim()
    rec = Recording(Path({rrd!r}), video_path=Path({mp4!r}), render={render}, width=W, height=H,
                    flush_every_s=0.2, fps=200)  # a frame per 5 ms, the loop's step
    try:
        rec.log_scene(_scenario(), PLAN)
        k = 0
        while True:
            sim.step(5)
            rec.log_sim(sim, move_index=k // 5)
            rec.log_frame(sim)
            if k % 5 == 0:
                rec.log_event(f"move {{k // 5}} started")
            k += 1
            print(k, flush=True)
            time.sleep(0.01)
    finally:
        rec.close()
        print("closed", rec.frames, flush=True)
""")


def _start_loop(tmp_path: Path, render: bool) -> tuple[subprocess.Popen, Path, Path]:
    rrd, mp4 = tmp_path / "loop.rrd", tmp_path / "loop.mp4"
    script = tmp_path / "loop.py"
    script.write_text(_LOOP.format(tests=str(Path(__file__).parent), rrd=str(rrd), mp4=str(mp4), render=render))
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    proc = subprocess.Popen(
        [sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    )
    return proc, rrd, mp4


def _wait_for(proc: subprocess.Popen, count: int, timeout: float = 40.0) -> int:
    """Read the loop's progress lines until it logged ``count`` states."""
    t0 = time.monotonic()
    last = 0
    while time.monotonic() - t0 < timeout:
        line = proc.stdout.readline()
        if not line:
            break
        if line.strip().isdigit():
            last = int(line)
            if last >= count:
                return last
    proc.kill()
    raise AssertionError(f"logging loop stalled at {last}: {proc.stderr.read()[-2000:]}")


def test_sigkill_leaves_a_readable_rrd(tmp_path: Path) -> None:
    proc, rrd, _ = _start_loop(tmp_path, render=False)
    done = _wait_for(proc, 40)
    time.sleep(0.5)  # > flush_every_s and the batcher's 200 ms tick: what was logged is on disk
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    # No footer (no clean close): rerun accepts the stream when footers are not required.
    res = _rerun("rrd", "verify", "--check-footers", "false", str(rrd))
    assert res.returncode == 0, res.stdout + res.stderr
    printed = _rerun("rrd", "print", str(rrd)).stdout
    for e in ("/world/modules/rings", "/world/seps", "/scalars/kinetic_energy_J", "/log"):
        assert e in printed
    fixed = repair_rrd(rrd)  # rewrite with a footer: full verification and the Python reader
    assert _rerun("rrd", "verify", str(fixed)).returncode == 0
    rows = rrd_summary(fixed)
    assert rows["/world/modules/rings"] >= done  # every state logged before the pause survived
    assert rows["/log"] >= done // 5


def test_sigint_closes_cleanly(tmp_path: Path) -> None:
    proc, rrd, mp4 = _start_loop(tmp_path, render=True)
    _wait_for(proc, 8)
    proc.send_signal(signal.SIGINT)  # KeyboardInterrupt -> finally -> close()
    out, err = proc.communicate(timeout=30)
    closed = [ln for ln in out.splitlines() if ln.startswith("closed")]
    assert closed, err[-2000:]
    frames = int(closed[0].split()[1])
    assert frames >= 8
    assert _rerun("rrd", "verify", str(rrd)).returncode == 0  # footer written
    assert len(rrd_video_samples(rrd)) == frames
    assert _mp4_frames(mp4) == frames


def _part_sim(centres_R: np.ndarray, ids: list[int]) -> Simulation:
    prof = load_profile("nominal")
    col = build_collective(Layout.of(centres_R), prof)
    return Simulation(col.model, col.make_data(), prof, SEPBank(len(ids), prof.sep_params()), col.handles)


def _last_scalars(rrd: Path, entity: str) -> list[float]:
    from donuts_mj.recording.rrd import _rrd_chunks

    best, val = -1, None
    for c in _rrd_chunks(rrd):
        if c.entity_path != entity or c.is_static:
            continue
        rb = c.to_record_batch()
        times = rb.column("sim_time").cast("int64").to_pylist()
        for t, v in zip(times, rb.column("Scalars:scalars").to_pylist(), strict=False):
            if t >= best:
                best, val = t, v
    return val


def test_partial_simulations_map_onto_the_collective(tmp_path: Path) -> None:
    """Successive simulations of parts of the collective (module_ids): one picture, charges add up."""
    rrd = tmp_path / "parts.rrd"
    rec = Recording(rrd)
    rec.log_scene(_scenario(), PLAN)  # 3 modules
    a = _part_sim(PLAN[0][[1, 2]], [1, 2])
    a.sep_bank.schedule(0.0, 0, 0, +1)  # a pulse on collective module 1
    a.step(200)
    rec.log_sim(a, move_index=0, module_ids=[1, 2])
    b = _part_sim(PLAN[0][[0, 1]], [0, 1])
    b.data.time = a.time + 0.01
    b.sep_bank.schedule(b.time, 1, 3, -1)  # another on collective module 1
    b.step(200)
    rec.log_sim(b, move_index=1, module_ids=[0, 1])
    rec.close()
    assert _last_scalars(rrd, "/scalars/charges") == [0.0, 2.0, 0.0]
    assert _last_scalars(rrd, "/scalars/charges_total") == [2.0]
    rows = rrd_summary(rrd)
    assert rows["/world/modules/rings"] == 2
    assert any(e.startswith("/world/paths/actual/modules/m02") for e in rows)


# ------------------------------------------------------------------- issue 34: compaction, analytics
def _record(rrd: Path, calls: int = 100, compact: bool = True) -> Recording:
    """A recording with a text event (an explicit flush: many small chunks) every 4 states."""
    sim = _make_sim()
    with Recording(rrd, compact=compact) as rec:
        rec.log_scene(_scenario(), PLAN)
        for k in range(calls):
            sim.step(5)
            rec.log_sim(sim, move_index=k // 4)
            if k % 4 == 0:
                rec.log_event(f"move {k // 4} started")
    return rec


def test_close_compacts_the_rrd(tmp_path: Path) -> None:
    raw = _record(tmp_path / "raw.rrd", compact=False)
    assert raw.compaction is None
    stats = _rerun("rrd", "stats", str(tmp_path / "raw.rrd"))
    assert stats.returncode == 0 and "unoptimized" in stats.stdout + stats.stderr  # the file sink's own

    rec = _record(tmp_path / "run.rrd")
    c = rec.compaction
    assert c is not None and c["chunks_after"] * 4 <= c["chunks_before"], c
    assert c["bytes_after"] < c["bytes_before"], c
    assert c["bytes_after"] == (tmp_path / "run.rrd").stat().st_size
    stats = _rerun("rrd", "stats", str(tmp_path / "run.rrd"))
    assert stats.returncode == 0 and "unoptimized" not in stats.stdout + stats.stderr
    assert _rerun("rrd", "verify", str(tmp_path / "run.rrd")).returncode == 0
    assert rrd_summary(tmp_path / "run.rrd") == rrd_summary(tmp_path / "raw.rrd")  # the same rows
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left


_NO_HOME = textwrap.dedent("""
    import sys
    from pathlib import Path
    sys.path.insert(0, {tests!r})
    from test_recording import _record
    from donuts_mj.recording.rrd import repair_rrd, run_rerun

    rrd = Path({rrd!r})
    assert _record(rrd, calls=8).compaction is not None  # the close ran rerun's CLI
    repair_rrd(rrd)
    assert run_rerun("rrd", "verify", str(rrd), capture_output=True).returncode == 0
""")


def test_recording_writes_no_analytics_into_home(tmp_path: Path) -> None:
    """rerun's CLI (compaction, repair, verify) keeps its analytics files out of the user's home."""
    import json

    home, tmp = tmp_path / "home", tmp_path / "tmp"
    home.mkdir()
    tmp.mkdir()
    script = tmp_path / "no_home.py"
    script.write_text(_NO_HOME.format(tests=str(Path(__file__).parent), rrd=str(tmp_path / "r.rrd")))
    env = {k: v for k, v in os.environ.items() if not k.startswith("XDG_") and k != "DONUTS_RERUN_ANALYTICS"}
    env.update(HOME=str(home), TMPDIR=str(tmp))
    res = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, env=env, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    assert [str(p.relative_to(home)) for p in home.rglob("*")] == []
    config = list(tmp.glob("donuts-rerun-*/config/rerun/analytics.json"))  # rerun's, in our own folder
    assert len(config) == 1 and json.loads(config[0].read_text())["analytics_enabled"] is False


def test_analytics_opt_in_gives_rerun_the_users_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    from donuts_mj.recording import rrd as rrdmod

    monkeypatch.setenv("HOME", "/home/someone")
    monkeypatch.setenv("DONUTS_RERUN_ANALYTICS", "1")
    assert rrdmod.analytics_opted_in() and rrdmod.rerun_env()["HOME"] == "/home/someone"
    monkeypatch.setenv("DONUTS_RERUN_ANALYTICS", "0")
    env = rrdmod.rerun_env()
    assert not rrdmod.analytics_opted_in() and env["HOME"] == str(rrdmod.rerun_private_home())
    assert env["XDG_CONFIG_HOME"].startswith(env["HOME"]) and env["XDG_DATA_HOME"].startswith(env["HOME"])
