"""Wall-time cost of recording: one ``Recording.log_sim`` per module count, one ``log_frame`` (render
+ encode) per frame size.

Usage: python benchmarks/bench_recording.py [--modules 2 10 100] [--frames 30]
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from donuts_mj.recording.rerun_log import Recording


def benchmark(
    module_counts: Sequence[int] = (2, 10, 100),
    calls: int = 200,
    frames: int = 30,
    sizes: Sequence[tuple[int, int]] = ((480, 360), (640, 480)),
    out_dir: str | None = None,
) -> dict:
    """Wall-time cost (ms) of one log_sim per module count, and of one log_frame (render + encode)."""
    import tempfile

    from donuts_mj.magnets.bank import SEPBank
    from donuts_mj.model.collective import Layout, build_collective
    from donuts_mj.model.params import load_profile
    from donuts_mj.sim import Simulation

    prof = load_profile("nominal")
    tmp = Path(out_dir or tempfile.mkdtemp(prefix="donuts_rec_bench_"))
    res: dict[str, Any] = {"log_sim_ms": {}, "frame_ms": {}}

    def sim_of(n: int) -> Simulation:
        k = int(math.ceil(math.sqrt(n)))
        cent = [[2.0 * (i % k), 2.0 * (i // k)] for i in range(n)]
        col = build_collective(Layout.of(cent, goal_R=[2.0 * k + 4, 2.0 * k]), prof)
        lv = np.zeros((n, 12))
        lv[:, 0], lv[:, 6] = 1.0, -1.0  # neighbours along x bond: forces to draw
        return Simulation(col.model, col.make_data(), prof, SEPBank(n, prof.sep_params(), lv), col.handles)

    for n in module_counts:
        sim = sim_of(n)
        with Recording(tmp / f"bench_{n}.rrd") as rec:
            for _ in range(10):
                sim.step(1)
                rec.log_sim(sim, move_index=0)
            spent = 0.0
            for i in range(calls):
                sim.step(1)
                t0 = _time.perf_counter()
                rec.log_sim(sim, move_index=i // 20)
                spent += _time.perf_counter() - t0
        res["log_sim_ms"][n] = 1e3 * spent / calls
    sim = sim_of(2)
    for w, h in sizes:
        with Recording(tmp / f"bench_frames_{w}.rrd", video_path=tmp / f"bench_{w}.mp4", width=w, height=h) as rec:
            rec.log_frame(sim)  # context creation
            t_render = t_total = 0.0
            for _ in range(frames):
                sim.step(5)
                t0 = _time.perf_counter()
                rec.render_frame(sim)
                t1 = _time.perf_counter()
                rec.log_frame(sim)  # render again + both encoders + log
                t2 = _time.perf_counter()
                t_render += t1 - t0
                t_total += t2 - t1
        res["frame_ms"][f"{w}x{h}"] = {"render": 1e3 * t_render / frames, "log_frame": 1e3 * t_total / frames}
    res["out_dir"] = str(tmp)
    return res


if __name__ == "__main__":
    import argparse
    import json

    ap = argparse.ArgumentParser(description="measure the cost of Recording.log_sim and log_frame")
    ap.add_argument("--modules", type=int, nargs="*", default=[2, 10, 100])
    ap.add_argument("--frames", type=int, default=30)
    args = ap.parse_args()
    print(json.dumps(benchmark(args.modules, frames=args.frames), indent=2))
