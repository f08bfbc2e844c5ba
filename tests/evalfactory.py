"""An evaluated dataset with known errors, for report tests: tiny trials, fabricated ground
truth, and estimate tracks offset from it by known amounts."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation
from trialfactory import make_trial

from vtbench import pose
from vtbench.estimates import EstimateTrack
from vtbench.evaluation.config import EvalConfig
from vtbench.evaluation.context import load_context
from vtbench.evaluation.pipeline import evaluation_from_tracks, write_evaluation
from vtbench.groundtruth.io import (
    DETECTION_COLUMNS,
    GroundTruth,
    groundtruth_frame,
    load_groundtruth,
    write_groundtruth,
)
from vtbench.io.trial import load_trial

# known offsets of each fabricated estimator from the ground truth (tangent space, wrist frame)
OFFSETS = {
    "vision": np.array([0.02, 0, 0, 0, 0, 0]),
    "tactile": np.array([0, 0.01, 0, 0, 0, np.radians(3)]),
    "fusion": np.array([0.003, 0.004, 0, 0, 0, 0]),
}


def make_evaluated_trial(root: Path, trial_id: str, n_frames: int = 30, runs: int = 2, seed: int = 0) -> Path:
    make_trial(root, n_frames=n_frames, n_hand=int(n_frames * 40 / 30), trial_id=trial_id, seed=seed)
    trial = load_trial(root)
    F = trial.n_frames
    T_cam_wrist = np.repeat(pose.make(np.eye(3), [0, 0, 0.5])[None], F, 0)
    # a static object: sample-and-hold of the estimates then adds no motion error
    T_wo = np.repeat(pose.make(Rotation.from_euler("z", 20, degrees=True), [0.1, 0.01, 0.05])[None], F, 0)
    T_cam_object = T_cam_wrist @ T_wo
    quality = np.array(["ok"] * F, dtype=object)
    quality[3] = "no_object_tag"  # one frame without ground truth
    T_wo[3] = np.nan
    T_cam_object[3] = np.nan
    gt = GroundTruth(trial.frame_t_ns, T_cam_wrist, T_cam_object, T_wo, quality.astype(str))
    table = groundtruth_frame(gt, np.ones(F, np.int64), (quality == "ok").astype(np.int64))
    write_groundtruth(trial, pd.DataFrame(columns=list(DETECTION_COLUMNS)), table, {"frames": F})
    gt = load_groundtruth(trial)
    tracks: dict[str, list[EstimateTrack]] = {}
    t_c, t_o = trial.event_t_ns("first_contact"), trial.event_t_ns("open_command")
    for name, off in OFFSETS.items():
        tracks[name] = []
        for _ in range(runs):
            t = gt.frame_t_ns
            valid = gt.ok.copy()
            if name == "tactile":  # only in contact, like the particle filter
                valid &= (t >= t_c) & (t < t_o)
            ref = np.where(gt.ok[:, None, None], gt.T_wrist_object, np.eye(4))
            T = pose.boxplus(ref, np.broadcast_to(off, (len(t), 6)))
            T[~valid] = np.nan
            tracks[name].append(EstimateTrack(name, t, T, valid))
    initial = [{"run": k, "frame": 0, "pos_cm": 2.0 + k, "rot_deg": 0.5} for k in range(runs)]
    ev = evaluation_from_tracks(load_context(trial), tracks, EvalConfig(), runs=runs, seed=0, initial=initial)
    write_evaluation(ev)
    return root
