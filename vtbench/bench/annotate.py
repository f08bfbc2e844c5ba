"""Benchmark of the AprilTag ground truth (``vtbench annotate``): ms per frame and accuracy.

A synthetic two-tag trial (``vtbench.groundtruth.synth.make_tag_trial``: exact area-sampled
renders, 640x480, noise sigma 2) is built in a temporary folder; the figures are the
annotation time per frame (whole pipeline: read PNG, undistort, detect, both IPPE solutions +
LM refinement, ambiguity resolution, mount mapping) at quad_decimate 1 and 2, the detector
alone, and the truth error of ``T_wrist_object``; and the corner refinement against its
baselines in the same run: none (AprilTag's corners), ECC with a sharp template, ECC with the
blur-matched template (the default); and the tag search in the regions predicted from the
previous frame (the default) against searching every whole frame.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from vtbench.groundtruth.annotate import AnnotateOptions, TagDetector, annotate_trial
from vtbench.groundtruth.synth import make_tag_trial
from vtbench.io.trial import CameraInfo, load_trial


def bench_annotate(n_frames: int = 30, seed: int = 0, quick: bool = False, distorted: bool = True) -> dict[str, Any]:
    n = 8 if quick else int(n_frames)
    K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
    dist = np.array([-0.25, 0.08, 0.0, 0.0, 0.0]) if distorted else np.zeros(5)
    cam = CameraInfo(640, 480, K, dist, 30.0)
    out: dict[str, Any] = {"frames": n, "distorted": distorted}
    with tempfile.TemporaryDirectory(prefix="vtbench_bench_annotate_") as tmp:
        root = Path(tmp) / "trial"
        make_tag_trial(root, n_frames=n, camera=cam, seed=seed)
        trial = load_trial(root)
        for dec in (1.0, 2.0):
            o = AnnotateOptions(quad_decimate=dec)
            t0 = time.perf_counter()
            res = annotate_trial(trial, o)
            out[f"decimate_{int(dec)}"] = {
                "ms_per_frame": 1000.0 * (time.perf_counter() - t0) / n,
                "ok_frames": res.summary["ok_frames"],
                "truth_median_mm": res.summary["truth_error"]["median_mm"],
                "truth_median_deg": res.summary["truth_error"]["median_deg"],
                "truth_max_mm": res.summary["truth_error"]["max_mm"],
            }
        # the corner refinement against its baselines in the same run (decimate 1)
        for name, o in (("whole_frame_search", AnnotateOptions.whole_search()),
                        ("refine_none", AnnotateOptions(refine="none")),
                        ("refine_ecc_sharp", AnnotateOptions(ecc_max_blur_px=0.0)),
                        ("refine_ecc_blur_matched", AnnotateOptions())):
            t0 = time.perf_counter()
            res = annotate_trial(trial, o)
            out[name] = {"ms_per_frame": 1000.0 * (time.perf_counter() - t0) / n,
                         "truth_median_mm": res.summary["truth_error"]["median_mm"],
                         "truth_median_deg": res.summary["truth_error"]["median_deg"]}
        frames = [trial.frame(i) for i in range(n)]
        det = TagDetector(cam, trial.meta.tags, AnnotateOptions(), trial.frame_interval_s)
        t0 = time.perf_counter()
        for i, f in enumerate(frames):
            det.detect(i, f)
        out["detect_only_ms_per_frame"] = 1000.0 * (time.perf_counter() - t0) / n
    return out
