"""The paper's estimators: vision (section 2.1), tactile (2.2) and the EKF fusion (2.3) in
its two variants, as :class:`~vtbench.evaluation.estimator.Estimator` entries."""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from vtbench.estimates import EstimateTrack
from vtbench.evaluation.estimator import Estimator
from vtbench.fusion.ekf import FusionParams, fuse
from vtbench.fusion.inputs import (
    adaptive_inputs,
    vision_offset_covariance,
    with_hand_pose_covariance,
)
from vtbench.tactile.estimator import run_tactile
from vtbench.tactile.params import TactileParams
from vtbench.vision.estimator import repeats_with_seed, run_vision
from vtbench.vision.params import VisionParams

if TYPE_CHECKING:
    from vtbench.evaluation.config import EvalConfig
    from vtbench.evaluation.context import TrialContext

log = logging.getLogger(__name__)


def prior_before_contact(vision: EstimateTrack, t_contact_ns: int) -> np.ndarray | None:
    """The last valid vision pose (4, 4) at or before the first contact (the paper's tactile
    prior); if vision never had a pose before, the first one after; None if it never had one."""
    v = vision.valid
    before = v & (vision.t_ns <= t_contact_ns)
    if before.any():
        return vision.T_wrist_object[np.flatnonzero(before)[-1]]
    if v.any():
        return vision.T_wrist_object[np.flatnonzero(v)[0]]
    return None


class Vision(Estimator):
    """SIFT + RANSAC detection to start and restart, model-based optical-flow tracking."""

    name = "vision"
    label = "vision"
    style: ClassVar[Mapping[str, Any]] = {"color": "#1f3b8c", "lw": 1.2}
    max_age_setting = "vision_max_age_s"
    cost_per_s = 1.1  # issue 18: eval real-time factor 1.18, vision 1.09 of it

    reusable = True

    def params(self, cfg: EvalConfig) -> VisionParams:
        return cfg.vision_params()

    checks_repeat = True  # the seed only reaches RANSAC: re-running the detections tells

    def run(self, ctx: TrialContext, upstream: Mapping[str, EstimateTrack], params: Any, seed: int) -> EstimateTrack:
        return run_vision(ctx.trial, ctx.obj, params=params, seed=seed, T_cam_wrist=ctx.groundtruth.T_cam_wrist)

    def repeats(self, ctx: TrialContext, first: EstimateTrack, params: Any, seed: int) -> bool:
        return repeats_with_seed(ctx.trial, ctx.obj, first, params=params, seed=seed,
                                 T_cam_wrist=ctx.groundtruth.T_cam_wrist)

    def complete(self, ctx: TrialContext, track: EstimateTrack) -> EstimateTrack:
        """The wrist-frame covariance plus the hand-tag pose's error (``cov_hand``)."""
        return with_hand_pose_covariance(track, ctx.groundtruth, ctx.hand_tag_covariance)

    def nees_cov(self, ctx: TrialContext, cfg: EvalConfig) -> Callable[[EstimateTrack], NDArray[np.float64]] | None:
        """Vision's NEES tests its covariance plus the offsets the adaptive fusion models for it
        (the model's scale, the hand tags' mount: ``inputs.vision_offset_covariance``), i.e.
        what the fusion assumes of a vision pose's error (the offsets' part is zero where the
        configuration declares none)."""
        fp = cfg.fusion_adaptive
        hand_tags = [t for t in ctx.trial.meta.tags if t.mount == "hand"]
        K = ctx.trial.meta.camera.K
        return lambda track: np.asarray(track.cov, float) + vision_offset_covariance(track, fp, hand_tags, ctx.obj, K)


class Tactile(Estimator):
    """Particle filter on the contacts' signed distances, started at the first contact from the
    last vision pose (as the paper does); errors only while it has a pose (in contact)."""

    name = "tactile"
    label = "tactile"
    style: ClassVar[Mapping[str, Any]] = {"color": "#d62728", "lw": 1.2}
    requires = ("vision",)
    needs_hand = True
    window = "valid"
    max_age_setting = "tactile_max_age_s"
    nees = True
    reusable = True
    cost_per_s = 0.1

    def params(self, cfg: EvalConfig) -> TactileParams:
        return cfg.tactile_params()

    def run(self, ctx: TrialContext, upstream: Mapping[str, EstimateTrack], params: Any, seed: int) -> EstimateTrack:
        t_contact = ctx.first_contact_ns
        prior = prior_before_contact(upstream["vision"], t_contact) if t_contact is not None else None
        if prior is None:
            why = ("no contact in the hand stream" if t_contact is None
                   else "no vision pose to start from (the prior is the last vision pose before contact)")
            log.warning("%s: tactile not run: %s", ctx.trial.path, why)
            return EstimateTrack.empty(self.name, f"tactile: not run: {why}")
        return run_tactile(ctx.trial, ctx.obj, prior=prior, params=params, seed=seed, hand=ctx.hand,
                           stop_t_ns=ctx.open_command_ns)


class Fusion(Estimator):
    """The EKF over vision and tactile with fixed R (variant "paper", eqs. 6-8)."""

    name = "fusion"
    label = "fusion (paper)"
    style: ClassVar[Mapping[str, Any]] = {"color": "#2ca02c", "lw": 1.4}
    requires = ("vision", "tactile")
    needs_hand = True
    max_age_setting = "fusion_max_age_s"
    nees = True

    smooth: ClassVar[bool] = False  # RTS-smoothed back over the trial (offline)

    def params(self, cfg: EvalConfig) -> tuple[FusionParams, TactileParams]:
        return cfg.fusion, cfg.tactile_params()

    def run(self, ctx: TrialContext, upstream: Mapping[str, EstimateTrack], params: Any, seed: int) -> EstimateTrack:
        fp, tp = params
        tactile = upstream["tactile"]
        hand_tags = [t for t in ctx.trial.meta.tags if t.mount == "hand"]
        kw = (adaptive_inputs(upstream["vision"], tactile, fp, tp, hand_tags, ctx.obj, ctx.trial.meta.camera.K)
              if fp.variant == "adaptive" else {})
        return fuse(upstream["vision"], tactile, ctx.finger_motion, first_contact_ns=ctx.first_contact_ns,
                    open_command_ns=ctx.open_command_ns, params=fp, estimator_name=self.name, smooth=self.smooth,
                    **kw)


class FusionAdaptive(Fusion):
    """The EKF with R from each estimator's own covariance (variant "adaptive")."""

    name = "fusion-adaptive"
    label = "fusion (adaptive)"
    style: ClassVar[Mapping[str, Any]] = {"color": "#ff7f0e", "lw": 1.2, "ls": "--"}

    def params(self, cfg: EvalConfig) -> tuple[FusionParams, TactileParams]:
        return cfg.fusion_adaptive, cfg.tactile_params()


class FusionSmoothed(FusionAdaptive):
    """The adaptive fusion's settings, smoothed back over the trial (RTS; an offline estimator)."""

    name = "fusion-smoothed"
    label = "fusion (smoothed)"
    style: ClassVar[Mapping[str, Any]] = {"color": "#17becf", "lw": 1.2, "ls": "-."}
    smooth = True
