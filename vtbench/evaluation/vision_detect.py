"""The detection-only vision baseline ("vision-detect"): SIFT + RANSAC re-detection on every
frame, no tracking (what a tracker adds over per-frame detection).

Each frame runs the detector of :mod:`vtbench.vision.detector` (finger pixels masked out, as
in the full vision estimator) with a seed derived from the run seed and the frame index; the
pose is the detection itself (no flow polish) with its PnP covariance, and a frame where the
detector is not confident has no pose. The same ``[vision]`` parameters apply. Slow by nature
(a full SIFT pass per frame), so it is not in the default set: select it with
``vtbench eval --estimators vision-detect`` (or add it to a list, or ``all``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from vtbench.estimates import EstimateTrack
from vtbench.evaluation.builtin import Vision
from vtbench.vision.estimator import FrameEstimate, HandDepthFn, VisionPipeline, run_vision

if TYPE_CHECKING:
    from vtbench.evaluation.context import TrialContext


class DetectOnlyPipeline(VisionPipeline):
    """The vision pipeline with the tracker switched off: the detector on every frame."""

    def step(self, frame: NDArray[np.uint8], hand: HandDepthFn | None = None) -> FrameEstimate:
        try:
            det = self._detect(frame, hand)
            if det is None:
                return FrameEstimate(None, "lost", 0.0, 0.0, None)
            return FrameEstimate(det.T_cam_object, "detected", np.nan, det.confidence, det.cov,
                                 np.nan, det.n_inliers, det)
        finally:
            self.k += 1


class VisionDetect(Vision):
    """SIFT + RANSAC PnP on every frame, no tracking (the vision entry's parameters, error
    window, maximum age and hand-pose covariance)."""

    name = "vision-detect"
    label = "vision (detection only)"
    style: ClassVar[Mapping[str, Any]] = {"color": "#9467bd", "lw": 1.0, "ls": ":"}
    default = False
    nees = True
    cost_per_s = 4.0  # a whole-frame detection (about 120 ms) at every frame

    def run(self, ctx: TrialContext, upstream: Mapping[str, EstimateTrack], params: Any, seed: int) -> EstimateTrack:
        track = run_vision(ctx.trial, ctx.obj, params=params, seed=seed, T_cam_wrist=ctx.groundtruth.T_cam_wrist,
                           pipeline=DetectOnlyPipeline)
        return dataclasses.replace(track, estimator=self.name)
