"""A fabricated evaluated trial with a moving object and noisy estimates (vision at the frame
times, tactile at the hand times), for the export tests (TUM, BOP results)."""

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


def make_moving_trial(root: Path, seed: int = 3, trial_id: str = "moving-1") -> Path:
    """60 frames at 30 fps, hand at 40 Hz; the object turns and slides in the hand; vision has
    per-frame noise at the frame times, tactile noise at the hand times while in contact."""
    rng = np.random.default_rng(seed)
    n = 60
    make_trial(root, n_frames=n, n_hand=80, trial_id=trial_id, seed=seed)
    trial = load_trial(root)
    t = trial.frame_t_ns
    s = (t - t[0]) / 1e9
    T_cw = np.repeat(pose.make(np.eye(3), [0.0, 0.0, 0.5])[None], n, 0)
    R = Rotation.from_euler("zx", np.c_[20 + 30 * s, 5 * np.sin(3 * s)], degrees=True)
    T_wo = np.repeat(np.eye(4)[None], n, 0)
    T_wo[:, :3, :3] = R.as_matrix()
    T_wo[:, :3, 3] = np.c_[0.10 + 0.02 * s, 0.01 * np.cos(4 * s), np.full(n, 0.05)]
    quality = np.array(["ok"] * n, dtype=object)
    quality[[4, 17]] = "no_object_tag"
    T_wo[[4, 17]] = np.nan
    T_co = T_cw @ T_wo
    gt = GroundTruth(t, T_cw, T_co, T_wo, quality.astype(str))
    write_groundtruth(trial, pd.DataFrame(columns=list(DETECTION_COLUMNS)),
                      groundtruth_frame(gt, np.ones(n, np.int64), (quality == "ok").astype(np.int64)), {"frames": n})
    gt = load_groundtruth(trial)
    ref = np.where(gt.ok[:, None, None], gt.T_wrist_object, np.eye(4))
    noise = np.c_[rng.normal(0, 0.006, (n, 3)), rng.normal(0, 0.03, (n, 3))]
    vis_valid = gt.ok & (rng.random(n) > 0.1)
    T_vis = np.where(vis_valid[:, None, None], pose.boxplus(ref, noise), np.nan)
    vision = EstimateTrack("vision", t, T_vis, vis_valid)
    # tactile at the hand samples while in contact (first contact 0.1 s .. open 0.15 s is short:
    # use the whole trial's hand stream here, every sample valid)
    th = trial.hand.t_ns
    Tgt_h, ok_h = EstimateTrack("gt", t, ref, gt.ok).at(th)
    Tgt_h[~ok_h] = np.eye(4)
    nh = np.c_[rng.normal(0, 0.004, (len(th), 3)), rng.normal(0, 0.02, (len(th), 3))]
    tactile = EstimateTrack("tactile", th, pose.boxplus(Tgt_h, nh), np.ones(len(th), bool))
    ev = evaluation_from_tracks(load_context(trial), {"vision": [vision], "tactile": [tactile]}, EvalConfig(), runs=1,
                                seed=0)
    write_evaluation(ev)
    return root
