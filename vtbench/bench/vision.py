"""Benchmark of the vision estimator on one core: detection time per 640x480 frame and
tracking frames per second, each with a baseline measured in the same run.

- detection: the whole frame (no mask) vs a region of interest around the object (what a
  re-detection near the last pose costs);
- tracking: the default settings (DIS "fast" preset at the tracker's resolution) vs the DIS
  "medium" preset, with the tracking error of each against the rendered truth.

Frames are rendered: a textured object (``cracker_box`` from the registry, or the synthetic
textured box) over a procedural clutter background, moving smoothly.
"""

from __future__ import annotations

import time
from dataclasses import replace
from types import SimpleNamespace
from typing import Any

import numpy as np

from vtbench import pose
from vtbench.io.trial import CameraInfo
from vtbench.objects import get_object
from vtbench.render.raycast import Renderer
from vtbench.vision.detector import Detector
from vtbench.vision.features import get_feature_model
from vtbench.vision.params import VisionParams
from vtbench.vision.synthetic import clutter_image, textured_box
from vtbench.vision.tracker import Tracker


def _object(name: str | None):
    if name:
        return get_object(name)

    m = textured_box(seed=3)
    return SimpleNamespace(name="synthetic_box", mesh=m, content_hash=m.content_hash())


def bench_vision(n_frames: int = 40, repeats: int = 3, object_name: str | None = "cracker_box",
                 seed: int = 0) -> dict[str, Any]:
    """Measure detection (ms/frame) and tracking (frames/s) on one core. Returns a dict of
    figures: medians over frames (best of ``repeats``), with baselines; errors in mm and deg
    against the truth. Times are CPU seconds of this process with one OpenCV/open3d thread
    (robust to other processes sharing the machine), wall-clock figures alongside."""
    import cv2
    from scipy.spatial.transform import Rotation

    prev_threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        try:
            obj = _object(object_name)
        except Exception:  # registry not available: the synthetic box
            obj = _object(None)
        params = VisionParams(render_threads=1)
        K = np.array([[615.0, 0.0, 319.5], [0.0, 615.0, 239.5], [0.0, 0.0, 1.0]])
        cam = CameraInfo(640, 480, K, np.zeros(5))
        t0 = time.perf_counter()
        fm = get_feature_model(obj, params)
        t_model = time.perf_counter() - t0
        r = Renderer(cam, nthreads=1)
        body = r.add_body(obj.mesh, obj.name)
        rng = np.random.default_rng(seed)
        bg = clutter_image(480, 640, seed)
        R0 = Rotation.from_rotvec([0.35, 0.6, 0.2])
        Ts = np.stack([pose.make(Rotation.from_rotvec([0.01 * k, -0.008 * k, 0.012 * k]) * R0,
                                 [0.02 - 0.0015 * k, -0.01 + 0.001 * k, 0.6 + 0.002 * k]) for k in range(n_frames)])
        frames = []
        for T in Ts:
            img = r.render({body: T}, background=bg, light_dir_cam=np.array([0.3, -0.5, -1.0])).color
            frames.append(np.clip(img + rng.normal(0, 2.0, img.shape), 0, 255).astype(np.uint8))

        det = Detector(fm, cam, params)
        det.detect(frames[0])  # warm-up
        n_det = min(len(frames), 10)

        def time_detect(use_roi: bool) -> tuple[float, float, float, float]:
            times, walls, errs = [], [], []
            for k in range(n_det):
                roi = None
                box = r.body_roi(body, Ts[k]) if use_roi else None
                if box is not None:
                    x0, y0, x1, y1 = box
                    roi = (x0 - 20, y0 - 20, x1 + 20, y1 + 20)
                best, best_wall = np.inf, np.inf
                d = None
                for _ in range(repeats):
                    t, tw = time.process_time(), time.perf_counter()
                    d = det.detect(frames[k], roi=roi, seed=k)
                    best = min(best, time.process_time() - t)
                    best_wall = min(best_wall, time.perf_counter() - tw)
                times.append(best)
                walls.append(best_wall)
                if d is not None:
                    errs.append(np.linalg.norm(pose.boxminus(d.T_cam_object, Ts[k])[:3]))
            return (1e3 * float(np.median(times)), 1e3 * float(np.min(times)), 1e3 * float(np.median(walls)),
                    (len(errs) / n_det))

        det_full_ms, det_full_min, det_full_wall, det_full_rate = time_detect(False)
        det_roi_ms, det_roi_min, det_roi_wall, det_roi_rate = time_detect(True)

        def time_track(p: VisionParams) -> tuple[float, float, float, float]:
            best_fps = best_wall_fps = 0.0
            et, er = [], []
            for rep in range(repeats):
                tk = Tracker(obj.mesh, cam, p)
                T = Ts[0]
                t, tw = time.process_time(), time.perf_counter()
                for k in range(1, len(frames)):
                    res = tk.track(frames[k], T)
                    if res is None:
                        break
                    T = res.T_cam_object
                    if rep == 0:
                        e = pose.boxminus(T, Ts[k])
                        et.append(np.linalg.norm(e[:3]))
                        er.append(np.linalg.norm(e[3:]))
                best_fps = max(best_fps, (len(frames) - 1) / max(time.process_time() - t, 1e-9))
                best_wall_fps = max(best_wall_fps, (len(frames) - 1) / (time.perf_counter() - tw))
            return (best_fps, best_wall_fps, 1e3 * float(np.mean(et)) if et else np.nan,
                    float(np.degrees(np.mean(er))) if er else np.nan)

        fps_fast, wfps_fast, et_fast, er_fast = time_track(params)
        fps_med, wfps_med, et_med, er_med = time_track(replace(params, flow_preset="medium", flow_finest_scale=-1))
        import os

        return {
            "object": obj.name,
            "frame_size": "640x480",
            "threads": 1,
            "load_average_1min": float(os.getloadavg()[0]),
            "feature_model_features": len(fm),
            "feature_model_seconds": round(t_model, 2),
            "timing": "CPU time of this process (one thread); *_wall are wall-clock under the current load",
            "detect_full_frame_ms": round(det_full_ms, 1),
            "detect_full_frame_min_ms": round(det_full_min, 1),
            "detect_full_frame_wall_ms": round(det_full_wall, 1),
            "detect_full_frame_success": det_full_rate,
            "detect_roi_ms": round(det_roi_ms, 1),
            "detect_roi_min_ms": round(det_roi_min, 1),
            "detect_roi_wall_ms": round(det_roi_wall, 1),
            "detect_roi_success": det_roi_rate,
            "track_scale_used": Tracker(obj.mesh, cam, params).select_scale(Ts[0]),
            "track_fps": round(fps_fast, 1),
            "track_wall_fps": round(wfps_fast, 1),
            "track_err_mm": round(et_fast, 2),
            "track_err_deg": round(er_fast, 3),
            "track_medium_fps": round(fps_med, 1),
            "track_medium_wall_fps": round(wfps_med, 1),
            "track_medium_err_mm": round(et_med, 2),
            "track_medium_err_deg": round(er_med, 3),
        }
    finally:
        cv2.setNumThreads(prev_threads)


if __name__ == "__main__":  # pragma: no cover
    import json

    print(json.dumps(bench_vision(), indent=2))
