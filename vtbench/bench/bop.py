"""BOP export/import benchmark: a 640x480 trial with known poses, exported with and without
lens distortion, then a BOP results CSV for every frame imported back.

Run ``python -m vtbench.bench.bop``. Figures are wall-clock on a shared machine (noisy);
``export_ms_per_frame_distorted`` against ``..._plain`` is the cost of undistorting,
``..._plain_masks`` against ``..._plain`` that of rendering the two silhouettes.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from vtbench import pose
from vtbench.groundtruth.io import (
    DETECTION_COLUMNS,
    GroundTruth,
    groundtruth_frame,
    write_groundtruth,
)
from vtbench.io.bop import _write_image, export_bop, import_bop_results, write_ply_model
from vtbench.io.trial import (
    N_SENSORS,
    CameraInfo,
    HandInfo,
    ObjectRef,
    TagSpec,
    TrialMeta,
    TrialWriter,
    load_trial,
)
from vtbench.objects import get_object


def _trial(root: Path, n_frames: int, distorted: bool, seed: int) -> Path:
    import pandas as pd
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    K = np.array([[615.0, 0, 322.0], [0, 615.0, 238.0], [0, 0, 1]])
    dist = np.array([-0.12, 0.05, 0.0005, -0.0003, 0.0]) if distorted else np.zeros(5)
    meta = TrialMeta(trial_id=f"bench_{int(distorted)}", source="sim", object=ObjectRef(name="cracker_box"),
                     camera=CameraInfo(640, 480, K, dist), hand=HandInfo(),
                     tags=[TagSpec(0, 0.03, "hand", np.eye(4)), TagSpec(1, 0.03, "object", np.eye(4))])
    t = [int(i * 1e9 / 30) for i in range(n_frames)]
    import cv2

    base = cv2.resize(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8), (640, 480), interpolation=cv2.INTER_CUBIC)
    with TrialWriter(root, meta) as w:
        for i in range(n_frames):
            w.add_frame(t[i], np.roll(base, 3 * i, axis=1))
        p = np.zeros(N_SENSORS)
        for j in range(int(n_frames * 40 / 30) + 1):
            w.add_hand(int(j * 25e6), 0.0, [0.1] * 3, [0.0] * 3, p, p > 20)
    T_cw = np.stack([pose.make(Rotation.from_rotvec(rng.normal(0, 0.3, 3)), [0, 0, 0.5]) for _ in t])
    T_wo = np.repeat(pose.make(Rotation.from_rotvec([0.1, 0.2, 0.3]), [0, 0, 0.12])[None], n_frames, 0)
    gt = GroundTruth(np.asarray(t, np.int64), T_cw, T_cw @ T_wo, T_wo, np.array(["ok"] * n_frames))
    write_groundtruth(load_trial(root), pd.DataFrame(columns=list(DETECTION_COLUMNS)),
                      groundtruth_frame(gt, np.ones(n_frames, np.int64), np.ones(n_frames, np.int64)), {})
    return root


def bench_bop(n_frames: int = 60, seed: int = 0) -> dict[str, Any]:
    """Export ``n_frames`` 640x480 frames (plain and distorted) and import a results CSV."""
    import json

    import open3d  # noqa: F401  (its import, about 5 s, stays outside the timings)

    get_object("cracker_box")  # build the model outside the timings
    out: dict[str, Any] = {"n_frames": n_frames}
    with tempfile.TemporaryDirectory() as tmp:
        td = Path(tmp)
        trials = {d: _trial(td / f"trial_{int(d)}", n_frames, d, seed) for d in (False, True)}
        for label, distorted, masks in (("plain", False, False), ("distorted", True, False),
                                        ("plain_masks", False, True)):
            t0 = time.perf_counter()
            export_bop([trials[distorted]], td / f"bop_{label}", masks=masks)
            out[f"export_s_{label}"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        m = get_object("cracker_box")
        _write_image(td / "models" / "obj_000001.png", np.asarray(m.mesh.texture))
        write_ply_model(m, td / "models" / "obj_000001.ply", "obj_000001.png")
        out["models_s_per_object"] = time.perf_counter() - t1
        sgt = json.loads((td / "bop_plain/test/000001/scene_gt.json").read_text())
        lines = ["scene_id,im_id,obj_id,score,R,t,time"]
        for im, anns in sgt.items():
            a = anns[0]
            lines.append(f"1,{im},1,0.9,{' '.join(map(str, a['cam_R_m2c']))},{' '.join(map(str, a['cam_t_m2c']))},0.1")
        (td / "res.csv").write_text("\n".join(lines) + "\n")
        t2 = time.perf_counter()
        imp = import_bop_results(td / "res.csv", td / "bop_plain", name="bench")
        out["import_s"] = time.perf_counter() - t2
        out["import_valid_frames"] = sum(s["valid"] for s in imp.trials.values())
    for k in ("plain", "distorted", "plain_masks"):  # model writing (models_s_per_object) taken off
        out[f"export_ms_per_frame_{k}"] = 1000 * (out[f"export_s_{k}"] - out["models_s_per_object"]) / n_frames
    return out


if __name__ == "__main__":  # pragma: no cover
    import json

    print(json.dumps(bench_bop(), indent=2))
