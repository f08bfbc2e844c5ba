"""The paper's offline noise study (section 2.3): run vision and tactile on training trials,
measure their per-axis errors against the ground truth, and derive the fusion's R.

The paper chose the noise values "1/100 of the average noise in each axis": we take the
per-axis standard deviation of R as ``scale * mean |error|`` on that axis (``scale = 0.01`` by
default), in the wrist frame, for each modality. Only the ratio between the modalities and to
the process noise Q matters to the filter.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vtbench.errors import VtbenchError
from vtbench.evaluation import registry
from vtbench.evaluation.config import EvalConfig
from vtbench.fusion.ekf import FusionParams
from vtbench.io.derived import DerivedStore

AXES = ("ex_m", "ey_m", "ez_m", "rx_rad", "ry_rad", "rz_rad")


def noise_study(trial_dirs: list[Path]) -> dict[str, dict[str, list[float]]]:
    """Per-axis mean absolute error and standard deviation of vision and tactile against the
    ground truth, pooled over the evaluated trials (their ``derived/errors.csv``), SI units."""
    df = pd.concat([DerivedStore(p).read_errors() for p in trial_dirs], ignore_index=True)
    out: dict[str, dict[str, list[float]]] = {}
    for est in ("vision", "tactile"):
        sub = registry.get(est).in_window(df[(df["estimator"] == est) & (df["reference"] == "gt")])
        sub = sub[sub["has_ref"] & sub["has_est"]]
        if len(sub) == 0:
            raise VtbenchError(f"no {est} errors in the training trials: nothing to tune from")
        e = sub[list(AXES)].to_numpy(float)
        out[est] = {
            "mean_abs": np.abs(e).mean(axis=0).tolist(),
            "std": e.std(axis=0).tolist(),
            "n_frames": [int(len(e))],
        }
    return out


def check_scale(scale: float) -> float:
    """``--scale`` of the noise study: a finite number > 0; else VtbenchError."""
    if not 0 < scale < float("inf"):
        raise VtbenchError(f"--scale must be a finite number > 0, got {scale}")
    return float(scale)


def tuned_config(cfg: EvalConfig, study: dict[str, Any], scale: float = 0.01) -> EvalConfig:
    """``cfg`` with the fusion's R sigmas set from the noise study (both variants)."""
    check_scale(scale)
    floor = 1e-6
    rv = [max(scale * v, floor) for v in study["vision"]["mean_abs"]]
    rt = [max(scale * v, floor) for v in study["tactile"]["mean_abs"]]
    q = [max(scale * v, floor) for v in cfg.fusion.q_sigma_per_sqrt_s or ()]  # resolved by FusionParams
    qf = [max(scale * v, floor) for v in cfg.fusion.q_free_sigma_per_sqrt_s]
    fusion = dataclasses.replace(cfg.fusion, r_vision_sigma=rv, r_tactile_sigma=rt, q_sigma_per_sqrt_s=q,
                                 q_free_sigma_per_sqrt_s=qf)
    # the adaptive variant takes its own covariances; its vision fallback R follows the study
    adaptive = dataclasses.replace(cfg.fusion_adaptive, r_vision_sigma=[v / scale for v in rv],
                                   r_tactile_sigma=[v / scale for v in rt])
    return dataclasses.replace(cfg, fusion=FusionParams(**dataclasses.asdict(fusion)),
                               fusion_adaptive=FusionParams(**dataclasses.asdict(adaptive)))
