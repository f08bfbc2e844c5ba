"""The vision estimator over a trial: detection to start and restart, flow tracking in between.

``run_vision(trial, obj, params=..., seed=..., T_cam_wrist=...)`` returns an
:class:`~vtbench.estimates.EstimateTrack` at the camera frame times with the pose of the object
in the wrist frame, ``T_wrist_object = inv(T_cam_wrist) @ T_cam_object`` (the hand's pose from
its tag), so frames without a hand pose are invalid. Extra columns: the camera-frame pose
(``T_cam_object_qx .. _tz``), ``cam_valid``, ``reliability``, ``visible_fraction``,
``n_points``, at every frame where the detector produced the pose its raw detection
(``det_T_cam_object_*``, ``det_inliers``, ``det_rmse_px``; NaN elsewhere), and at every frame
where the detector ran a 24-bit fingerprint of its outcome (``det_attempt``, NaN elsewhere;
with ``diagnostics["detection_digest"]`` over all of them, what :func:`repeats_with_seed`
compares). Mode per frame:
``detected`` / ``tracked`` / ``lost``. A frame without a pose says so (valid False, NaN pose),
it never repeats a stale pose as fresh.

The control flow (paper section 2.1, after SimTrack): no pose -> detector on the frame (finger
pixels masked out); pose -> tracker from the previous pose; tracking reliability below
``min_reliability`` -> the pose is dropped and the detector runs on the frame; reliability
below ``doubt_reliability`` -> the detector also runs every ``redetect_interval_s`` (as a count of
frames at the recording's median frame interval: 10 at 30 fps) and a
detection whose confidence beats the reliability by ``takeover_margin`` replaces the tracked
pose. A detection is polished by one tracking pass on the same frame (render-flow-solve on
the detected pose), which keeps its raw pose in the ``det_*`` columns.
"""

from __future__ import annotations

import hashlib
import logging
import re
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vtbench import pose
from vtbench.errors import VtbenchError
from vtbench.estimates import EstimateTrack
from vtbench.groundtruth.io import load_groundtruth
from vtbench.hand.reflex import interpolate_states
from vtbench.io.timing import median_interval_s, samples_in
from vtbench.io.trial import CameraInfo, pose_columns
from vtbench.vision.detector import Detector
from vtbench.vision.features import get_feature_model
from vtbench.vision.params import VisionParams
from vtbench.vision.tracker import HandOccluder, Tracker

log = logging.getLogger(__name__)
ESTIMATOR_NAME = "vision"
HandDepthFn = Callable[[float, tuple[int, int, int, int] | None], NDArray[np.float32]]
CAM_COLS = pose_columns("T_cam_object")
DET_COLS = pose_columns("det_T_cam_object")


@dataclass
class FrameEstimate:
    """The estimator's output for one frame (camera frame)."""

    T_cam_object: NDArray[np.float64] | None  # (4, 4) or None = no pose
    mode: str  # "detected", "tracked" or "lost"
    reliability: float
    confidence: float
    cov_cam: NDArray[np.float64] | None  # (6, 6)
    visible_fraction: float = np.nan
    n_points: int = 0
    detection: Any = None  # vtbench.vision.detector.Detection when the detector gave the pose


class VisionPipeline:
    """Stateful detector + tracker over a sequence of frames of one camera."""

    def __init__(self, obj: Any, camera: CameraInfo, params: VisionParams | None = None, *,
                 seed: int = 0, use_cache: bool = True, hand_occluder: Any = None,
                 frame_interval_s: float | None = None) -> None:
        """``frame_interval_s``: the recording's median frame interval [s] (None: ``1 / camera.fps``),
        which turns the settings in seconds into frames (``redetect_interval_s``)."""
        self.params = params or VisionParams()
        self.camera = camera
        interval = float(frame_interval_s) if frame_interval_s is not None else 1.0 / float(camera.fps)
        self.redetect_frames = samples_in(self.params.redetect_interval_s, interval)  # 10 at 30 fps
        self.features = get_feature_model(obj, self.params, use_cache=use_cache, camera=camera)
        self.detector = Detector(self.features, camera, self.params)
        self.tracker = Tracker(obj.mesh, camera, self.params)
        self.hand = hand_occluder
        self.seed = int(seed)
        self.T: NDArray[np.float64] | None = None
        self.k = 0
        self._last_detect = -10**9
        self.n_detect = 0
        self.reasons: Counter[str] = Counter()
        self.best_fail: tuple[int, int, str] | None = None  # (inliers, needed, reason) of the best failure
        self.attempts: dict[int, int] = {}  # frame -> 24-bit fingerprint of its detection's outcome
        self._digest = hashlib.blake2b(digest_size=16)  # over every attempt's frame and outcome, in order

    def reset(self) -> None:
        self.T = None
        self.k = 0
        self._last_detect = -10**9

    def _detect(self, frame: NDArray[np.uint8], hand: HandDepthFn | None):
        import cv2

        self._last_detect = self.k
        mask = None
        hand_depth = hand(1.0, None) if hand is not None else None
        if hand_depth is not None:
            free = ~np.isfinite(hand_depth)
            mask = cv2.resize(free.astype(np.uint8), (int(self.camera.width), int(self.camera.height)),
                              interpolation=cv2.INTER_NEAREST).astype(bool)
        det = self.detector.detect(frame, mask=mask, seed=self.seed + self.k)
        self.n_detect += 1
        self._record_attempt(det)
        if det is None:
            d = self.detector
            self.reasons[re.sub(r"\d+(\.\d+)?", "N", d.last_reason.split(":")[0])] += 1
            if self.best_fail is None or d.last_inliers > self.best_fail[0]:
                self.best_fail = (d.last_inliers, d.last_needed, d.last_reason)
        return det

    def _record_attempt(self, det: Any) -> None:
        """Fingerprint this frame's detection: everything the pipeline reads of it (the pose,
        its covariance, inliers and confidence, or the failure and its reason)."""
        d = self.detector
        h = hashlib.blake2b(repr((self.k, d.last_reason, d.last_inliers, d.last_needed)).encode(), digest_size=16)
        if det is not None:
            for a in (det.T_cam_object, det.cov, det.inlier_uv):
                h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
            h.update(repr((det.n_inliers, det.n_matches, det.n_keypoints, det.rmse_px, det.confidence)).encode())
        b = h.digest()
        self._digest.update(b)
        self.attempts[self.k] = int.from_bytes(b[:3], "big")

    @property
    def detection_digest(self) -> str:
        """Hex digest of every detection attempt so far (frames and outcomes, in order)."""
        return self._digest.hexdigest()

    def no_pose_reason(self, n_frames: int) -> str:
        """One line: why this pipeline gave no pose in ``n_frames`` frames (for warnings)."""
        if self.n_detect == 0:
            return f"vision: no detection in {n_frames} frames (the detector never ran)"
        head = f"vision: no detection in {n_frames} frames"
        if self.best_fail is not None and self.best_fail[1] > 0:
            k, need, _ = self.best_fail
            return f"{head}; best candidate {k} inliers, needed {need}"
        why, n = self.reasons.most_common(1)[0] if self.reasons else ("no reason recorded", 0)
        detail = f" (e.g. {self.best_fail[2]})" if self.best_fail is not None and self.best_fail[2] else ""
        return f"{head}; most often: {why} ({n} of {self.n_detect} attempts){detail}"

    def _track(self, frame: NDArray[np.uint8], T: NDArray[np.float64], hand: HandDepthFn | None):
        return self.tracker.track(frame, T, hand)

    def _from_detection(self, frame: NDArray[np.uint8], det: Any, hand: HandDepthFn | None) -> FrameEstimate:
        res = self._track(frame, det.T_cam_object, hand)
        if res is not None and res.reliability >= self.params.min_reliability:
            T, cov, rel, vis, n = res.T_cam_object, res.cov, res.reliability, res.visible_fraction, res.n_points
        else:
            T, cov, rel, vis, n = det.T_cam_object, det.cov, np.nan, np.nan, det.n_inliers
        self.T = T
        return FrameEstimate(T, "detected", rel, det.confidence, cov, vis, n, det)

    def step(self, frame: NDArray[np.uint8], hand: HandDepthFn | None = None) -> FrameEstimate:
        """Process the next frame (H, W, 3) BGR. ``hand(scale, roi)`` returns the rendered hand
        depth at ``scale`` of the camera resolution inside ``roi`` (x0, y0, x1, y1 in those
        pixels; None = everywhere), or is None when the hand pose is unknown."""
        p = self.params
        try:
            if self.T is not None:
                res = self._track(frame, self.T, hand)
                if res is not None and res.reliability >= p.min_reliability:
                    self.T = res.T_cam_object
                    est = FrameEstimate(res.T_cam_object, "tracked", res.reliability, res.reliability, res.cov,
                                        res.visible_fraction, res.n_points)
                    if res.reliability < p.doubt_reliability and self.k - self._last_detect >= self.redetect_frames:
                        det = self._detect(frame, hand)
                        if det is not None and det.confidence > res.reliability + p.takeover_margin:
                            est = self._from_detection(frame, det, hand)
                    return est
                self.T = None  # tracking lost: never carry the stale pose
            det = self._detect(frame, hand)
            if det is None:
                return FrameEstimate(None, "lost", 0.0, 0.0, None)
            return self._from_detection(frame, det, hand)
        finally:
            self.k += 1


def _hand_depth_fn(occluder: HandOccluder, T_cam_wrist: NDArray[np.float64], preshape: float,
                   proximal: NDArray[np.float64], distal: NDArray[np.float64]) -> HandDepthFn:
    """The hand's depth at one frame (``HandDepthFn``): one render per scale and ROI, a
    full-frame render serving every ROI."""
    cache: dict[tuple[float, Any], NDArray[np.float32]] = {}

    def hand_fn(scale: float, roi: tuple[int, int, int, int] | None) -> NDArray[np.float32]:
        if (scale, None) in cache:
            return cache[(scale, None)]
        if (scale, roi) not in cache:
            cache[(scale, roi)] = occluder.depth(T_cam_wrist, preshape, proximal, distal, roi=roi, scale=scale)
        return cache[(scale, roi)]

    return hand_fn


def _to_wrist_cov(cov_cam: NDArray[np.float64], T_cam_wrist: NDArray[np.float64]) -> NDArray[np.float64]:
    """Camera-frame tangent covariance -> wrist frame: both halves rotate by ``R_wrist_cam``."""
    R = T_cam_wrist[:3, :3].T
    B = np.zeros((6, 6))
    B[:3, :3] = R
    B[3:, 3:] = R
    return B @ cov_cam @ B.T


def run_frames(
    frames: Iterable[NDArray[np.uint8]],
    frame_t_ns: NDArray[np.int64],
    obj: Any,
    camera: CameraInfo,
    *,
    params: VisionParams | None = None,
    seed: int = 0,
    T_cam_wrist: NDArray[np.float64] | None = None,
    hand_joints: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None = None,
    use_cache: bool = True,
    progress: Callable[[int], None] | None = None,
    pipeline: type[VisionPipeline] | None = None,
) -> EstimateTrack:
    """Run the estimator on ``frames`` (F images (H, W, 3) BGR) taken at ``frame_t_ns`` (F,).

    ``T_cam_wrist`` (F, 4, 4), NaN where the hand tag was not seen; None = no hand pose at
    all (the track stays invalid in the wrist frame, the camera-frame columns are filled).
    ``hand_joints`` = (preshape (F,), proximal (F, 3), distal (F, 3)) at the frame times, to
    render the fingers' occlusion mask (needs ``T_cam_wrist``). ``pipeline`` replaces the
    per-frame control flow (a :class:`VisionPipeline` subclass, e.g. detection only)."""
    params = params or VisionParams()
    t = np.asarray(frame_t_ns, np.int64)
    F = len(t)
    if T_cam_wrist is not None:
        T_cam_wrist = np.asarray(T_cam_wrist, float)
        if T_cam_wrist.shape != (F, 4, 4):
            raise VtbenchError(f"T_cam_wrist must be ({F}, 4, 4) for {F} frames, got {T_cam_wrist.shape}")
    occluder = None
    if hand_joints is not None and T_cam_wrist is not None:
        occluder = HandOccluder(camera, params)
    interval = median_interval_s(t, 1.0 / float(camera.fps))
    pipe = (pipeline or VisionPipeline)(obj, camera, params, seed=seed, use_cache=use_cache, frame_interval_s=interval)
    T_cam = np.full((F, 4, 4), np.nan)
    T_wo = np.full((F, 4, 4), np.nan)
    valid = np.zeros(F, bool)
    cam_valid = np.zeros(F, bool)
    cov = np.full((F, 6, 6), np.nan)
    conf = np.zeros(F)
    rel = np.full(F, np.nan)
    vis = np.full(F, np.nan)
    npts = np.zeros(F)
    det_vec = np.full((F, 7), np.nan)
    det_inl = np.full(F, np.nan)
    det_rmse = np.full(F, np.nan)
    modes: list[str] = []
    n = 0
    for i, frame in enumerate(frames):
        if i >= F:
            raise VtbenchError(f"more frames than the {F} frame times given")
        Tw = T_cam_wrist[i] if T_cam_wrist is not None else None
        has_hand = Tw is not None and bool(np.all(np.isfinite(Tw)))
        hand_fn = None
        if occluder is not None and hand_joints is not None and Tw is not None and has_hand:
            pre, prox, dist = hand_joints
            hand_fn = _hand_depth_fn(occluder, Tw, float(pre[i]), prox[i], dist[i])
        est = pipe.step(frame, hand_fn)
        modes.append(est.mode)
        rel[i] = est.reliability
        vis[i] = est.visible_fraction
        npts[i] = est.n_points
        conf[i] = est.confidence
        if est.detection is not None:
            det_vec[i] = pose.to_vec7(est.detection.T_cam_object)
            det_inl[i] = est.detection.n_inliers
            det_rmse[i] = est.detection.rmse_px
        if est.T_cam_object is not None:
            T_cam[i] = est.T_cam_object
            cam_valid[i] = True
            if has_hand and Tw is not None:
                T_wo[i] = pose.invert(Tw) @ est.T_cam_object
                valid[i] = True
                if est.cov_cam is not None:
                    cov[i] = _to_wrist_cov(est.cov_cam, Tw)
        n += 1
        if progress is not None:
            progress(i)
    if n != F:
        raise VtbenchError(f"{F} frame times but {n} frames")
    cam_vec = np.full((F, 7), np.nan)
    if cam_valid.any():
        cam_vec[cam_valid] = pose.to_vec7(T_cam[cam_valid])
    extra = {c: cam_vec[:, k] for k, c in enumerate(CAM_COLS)}
    extra["cam_valid"] = cam_valid.astype(float)
    extra["reliability"] = rel
    extra["visible_fraction"] = vis
    extra["n_points"] = npts
    extra.update({c: det_vec[:, k] for k, c in enumerate(DET_COLS)})
    extra["det_inliers"] = det_inl
    extra["det_rmse_px"] = det_rmse
    extra["det_attempt"] = np.full(F, np.nan)
    extra["det_attempt"][list(pipe.attempts)] = list(pipe.attempts.values())
    diagnostics: dict[str, Any] = {"detector_calls": pipe.n_detect, "detection_digest": pipe.detection_digest}
    if not cam_valid.any():
        diagnostics["warning"] = pipe.no_pose_reason(F)
    elif not valid.any():
        diagnostics["warning"] = (f"vision: {int(cam_valid.sum())} camera-frame poses in {F} frames, but none with a "
                                  "hand pose (T_cam_wrist) to put it in the wrist frame")
    return EstimateTrack(ESTIMATOR_NAME, t, T_wo, valid, cov=cov, confidence=np.where(cam_valid, conf, 0.0),
                         mode=modes, extra=extra, diagnostics=diagnostics)


def camera_poses(track: EstimateTrack) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Camera-frame poses (N, 4, 4) (NaN where none) and their validity (N,) from a vision track."""
    n = len(track)
    ok = np.asarray(track.extra.get("cam_valid", np.zeros(n)), float) > 0.5
    T = np.full((n, 4, 4), np.nan)
    if ok.any():
        vec = np.stack([track.extra[c] for c in CAM_COLS], axis=1)
        T[ok] = pose.from_vec7(vec[ok])
    return T, ok


def run_vision(
    trial: Any,
    obj: Any,
    *,
    params: VisionParams | None = None,
    seed: int = 0,
    T_cam_wrist: NDArray[np.float64] | None = None,
    use_cache: bool = True,
    progress: Callable[[int], None] | None = None,
    pipeline: type[VisionPipeline] | None = None,
) -> EstimateTrack:
    """Run the vision estimator over a loaded :class:`~vtbench.io.trial.Trial` showing ``obj``
    (an ``ObjectModel``). ``T_cam_wrist`` (F, 4, 4) is the hand's pose per camera frame (NaN
    where unknown), from the hand tag; by default it is read from the trial's ground truth
    (``vtbench annotate``), and without one the wrist-frame track is all invalid. Joint angles
    for the finger mask are interpolated from the hand stream at the frame times."""
    F = trial.n_frames
    if T_cam_wrist is None:
        try:
            T_cam_wrist = load_groundtruth(trial).T_cam_wrist
        except VtbenchError as e:
            log.warning("%s: vision without a hand pose (%s): the wrist-frame track is all invalid, only the "
                        "camera-frame columns are filled", trial.path, e)
            T_cam_wrist = None
    joints = _frame_joints(trial, T_cam_wrist)
    frames = (trial.frame(i) for i in range(F))
    return run_frames(frames, trial.frame_t_ns, obj, trial.meta.camera, params=params, seed=seed,
                      T_cam_wrist=T_cam_wrist, hand_joints=joints, use_cache=use_cache, progress=progress,
                      pipeline=pipeline)


def _frame_joints(trial: Any, T_cam_wrist: NDArray[np.float64] | None
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None:
    """The joint angles at the frame times, for the finger mask (None without a hand pose or stream)."""
    if T_cam_wrist is None or len(trial.hand) == 0:
        return None
    return interpolate_states(trial.hand, trial.frame_t_ns)


def repeats_with_seed(trial: Any, obj: Any, track: EstimateTrack, *, params: VisionParams | None = None,
                      seed: int, T_cam_wrist: NDArray[np.float64]) -> bool:
    """Whether :func:`run_vision` with ``seed`` (same trial, object, parameters and hand poses)
    would return ``track``, a track of that call with another seed, bit for bit.

    The seed reaches vision only through the detector's RANSAC (the tracker draws nothing), so
    two runs are equal when every detection attempt of ``track`` (its ``det_attempt`` frames)
    has the same outcome with ``seed``: by induction the same frames are then tried, the same
    poses tracked. Costs the detections only; stops at the first attempt that differs."""
    params = params or VisionParams()
    digest = track.diagnostics.get("detection_digest")
    tried = track.extra.get("det_attempt")
    if digest is None or tried is None or len(tried) != trial.n_frames:
        return False
    tried = np.asarray(tried, dtype=float)
    joints = _frame_joints(trial, T_cam_wrist)
    occluder = HandOccluder(trial.meta.camera, params) if joints is not None else None
    pipe = VisionPipeline(obj, trial.meta.camera, params, seed=seed, frame_interval_s=trial.frame_interval_s)
    for i in np.flatnonzero(np.isfinite(tried)):
        Tw = T_cam_wrist[i]
        hand_fn = None
        if occluder is not None and joints is not None and bool(np.all(np.isfinite(Tw))):
            hand_fn = _hand_depth_fn(occluder, Tw, float(joints[0][i]), joints[1][i], joints[2][i])
        pipe.k = int(i)
        pipe._detect(trial.frame(int(i)), hand_fn)
        if pipe.attempts[int(i)] != int(tried[i]):
            return False
    return pipe.detection_digest == digest
