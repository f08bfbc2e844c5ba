"""Synthetic-rig benchmarks: planning (grasp physics + sensors) and frame rendering speed.

``bench_sim()`` returns a dict of figures for `vtbench bench`: seconds to plan the default
side grasp, and frames per second of the default 640x480 scene (moving bodies raycast and
composited over the static table, plus image noise), single process, CPU time and wall time;
``png_ms`` is the frame encoding the trial writer adds. ``bench_generate(workers=2)`` times a
whole trial written to a temporary folder (wall clock, all stages).
Run ``python -m vtbench.bench.sim``.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from vtbench.io.trial import encode_png
from vtbench.objects import get_object
from vtbench.sim.camera import FrameRenderer
from vtbench.sim.rig import frame_poses, generate_trial, plan_trial, scene_assets
from vtbench.sim.scenario import load_scenario, with_duration


def bench_sim(quick: bool = False, seed: int = 0, n_frames: int = 60) -> dict[str, float]:
    sc = load_scenario("side-grasp", ["timing.time_scale=0.5"] if quick else [])
    obj = get_object(sc.object)
    obj.trimesh()
    t0 = time.perf_counter()
    plan = plan_trial(sc, obj, seed)
    plan_s = time.perf_counter() - t0
    assets = scene_assets(plan)
    t0 = time.perf_counter()
    fr = FrameRenderer(assets, nthreads=1)
    setup_s = time.perf_counter() - t0
    n = 15 if quick else n_frames
    idx = np.linspace(0, len(plan.frame_t) - 1, n).astype(int)
    jobs = [frame_poses(plan, int(i)) for i in idx]
    fr.render(jobs[0], 0)  # warm-up
    c0, w0 = time.process_time(), time.perf_counter()
    imgs = [fr.render(p, k) for k, p in enumerate(jobs)]
    cpu = (time.process_time() - c0) / n
    wall = (time.perf_counter() - w0) / n
    c0 = time.process_time()
    for img in imgs[:10]:
        encode_png(img)
    png = (time.process_time() - c0) / min(10, len(imgs))
    return {
        "plan_s": plan_s,
        "plan_trial_s": float(sc.t("duration")),
        "renderer_setup_s": setup_s,
        "render_fps": 1.0 / cpu,
        "render_fps_wall": 1.0 / wall,
        "render_ms": cpu * 1e3,
        "png_ms": png * 1e3,
        "frames": float(n),
    }


def bench_generate(workers: int = 2, duration_s: float = 16.0, seed: int = 0) -> dict[str, float]:
    """Wall-clock time of a whole default trial (plan, render, write, truth)."""
    sc = with_duration(load_scenario("side-grasp"), duration_s)
    with tempfile.TemporaryDirectory(prefix="vtbench-simbench-") as tmp:
        t0 = time.perf_counter()
        out = generate_trial(sc, sc.object, seed, Path(tmp) / "t", workers=workers)
        total = time.perf_counter() - t0
        n = len(list((out / "camera" / "frames").iterdir()))
    return {"generate_s": total, "frames": float(n), "generate_fps": n / total, "workers": float(workers)}


if __name__ == "__main__":  # pragma: no cover
    import json

    print(json.dumps(bench_sim(), indent=2))
