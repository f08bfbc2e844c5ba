"""Benchmarks of the object models: building the stand-ins, loading an OBJ folder, surface
sampling and the SIFT keypoint counts of rendered views (texture quality, not speed)."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

from vtbench.objects.procedural import STANDINS
from vtbench.objects.views import render_views
from vtbench.objects.ycb import export_obj_folder, load_model_dir


def bench_objects(n_points: int = 100_000, seed: int = 0, render: bool = True) -> dict[str, Any]:
    """Figures: seconds to generate each stand-in, to write+load it as an OBJ folder, to sample
    ``n_points`` surface points; SIFT keypoints on 640x480 views at 0.4/0.5/0.6 m (first preview
    viewpoint) when ``render``."""
    import numpy as np

    out: dict[str, Any] = {}
    for name, make in STANDINS.items():
        t0 = time.perf_counter()
        m = make()
        out[f"{name}_generate_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        m.sample_surface_points(n_points, seed)
        out[f"{name}_sample_{n_points}_s"] = time.perf_counter() - t0
        with tempfile.TemporaryDirectory() as tmp:
            d = export_obj_folder(m.mesh, Path(tmp) / name)
            t0 = time.perf_counter()
            loaded = load_model_dir(d)
            out[f"{name}_load_obj_s"] = time.perf_counter() - t0
            out[f"{name}_load_obj_roundtrip_ok"] = bool(np.abs(loaded.extents - m.extents).max() < 1e-6)
        if render:
            for dist in (0.4, 0.5, 0.6):
                rep = render_views(m, distance=dist, views=((25.0, 25.0),))
                out[f"{name}_sift_kp_{dist:.1f}m"] = rep.keypoints[0]
    return out
