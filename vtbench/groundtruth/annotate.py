"""AprilTag ground truth: per-frame ``T_wrist_object`` from a hand tag and an object tag.

Pipeline per trial (see ``docs/groundtruth.md``):

1. Every frame is read; a frame that cannot be decoded fails the trial (docs/trial-format.md).
2. Lens distortion (non-zero ``dist``): the frame is *not* resampled. Tags are detected and
   refined in the raw frame (step 3 and 3b) and only their corner *points* are undistorted
   (``vtbench.render.camera.undistort_pixels``, iterated, to the ideal pinhole K), so every pose
   is solved for K without distortion. (Undistorting the whole grey frame with ``cv2.remap``, as
   before, interpolated each pixel at its own sub-pixel phase, which blurred and shifted the tag
   edges: 1.45 mm against 0.42 mm median on the rig with k1 = -0.1; docs/groundtruth.md.)
3. Detection: pupil-apriltags (tag families of the layout). AprilTag puts pixel centres at
   (0.5, 0.5); corners are shifted by -0.5 px to OpenCV's convention (centre of the top-left
   pixel at (0, 0)) before any pose maths.
3b. ECC corner refinement (:func:`refine_corners_ecc_blur`): the official tag image, blurred as
   the tag is, aligned to the frame by a homography. With distortion the tag in the raw frame is
   a homography of the template followed by the distortion, which over one tag is a homography
   plus a sub-pixel warp; the template (not the image) is warped by that remainder
   (:func:`_warped_template`), and the refined raw corners are undistorted as points.
4. Pose of each tag: ``cv2.solvePnPGeneric(..., SOLVEPNP_IPPE_SQUARE)`` gives both solutions
   of the planar ambiguity, each refined with ``solvePnPRefineLM``. If the second solution's
   RMS reprojection error is within ``ambiguity_ratio`` of the first (or of the tag's median
   error over the trial, a data-driven noise floor, if larger), the detection is ambiguous and the solution whose rotation is closest to the same tag's pose in the nearest
   decided frame (within ``temporal_window_s``, forward then backward) is taken; an
   ambiguous detection with no such reference is kept only if both solutions agree within
   ``max_ambiguity_deg``.
5. Tag -> mount: ``T_cam_wrist = T_cam_tag @ inv(T_wrist_tag)``, ``T_cam_object = T_cam_tag @
   inv(T_object_tag)`` and ``T_wrist_object = inv(T_cam_wrist) @ T_cam_object``. Several
   reliable tags on one mount are fused by one PnP over all their corners.
6. Quality flags (``vtbench.groundtruth.io.QUALITIES``); frames without a reliable pose get
   NaN, never an invented pose, unless ``interpolate_gaps`` (named, off by default) fills
   gaps of at most that many frames between measured frames (slerp), flagged
   ``interpolated``.
7. On synthetic trials, the measured ``T_wrist_object`` is compared with the rig's truth.

The options that count frames (``temporal_window_s``, ``full_search_every_s``,
``blur_reuse_s``) are times, turned into frames with the trial's median frame interval
(:class:`FrameCounts`; 15, 30 and 10 frames at 30 fps), so they mean the same at 15 or 60 fps.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from vtbench import metrics, pose
from vtbench.errors import VtbenchError
from vtbench.groundtruth.detector import AprilTagDetector
from vtbench.groundtruth.io import (
    DETECTION_COLUMNS,
    SUMMARY_FILE,
    GroundTruth,
    groundtruth_frame,
    gt_dir,
    write_groundtruth,
)
from vtbench.groundtruth.wrist import ExternalWrist, load_wrist
from vtbench.io.timing import samples_in
from vtbench.io.trial import (
    FRAME_TIMES_FILE,
    META_FILE,
    CameraInfo,
    TagSpec,
    Trial,
    load_trial,
    load_truth,
    pose_columns,
)
from vtbench.render.tags import bits_per_side, tag_corners, tag_image

APRILTAG_PIXEL_OFFSET = 0.5  # AprilTag's pixel centres are at (0.5, 0.5); OpenCV's at (0, 0)


@dataclass(frozen=True)
class AnnotateOptions:
    """Settings of :func:`annotate_trial` (all thresholds in pixels unless named otherwise)."""

    quad_decimate: float = 1.0  # pupil-apriltags: detect on an image decimated by this factor
    quad_sigma: float = 0.0  # Gaussian blur (px) before quad detection; helps noisy images
    decode_sharpening: float = 0.25
    nthreads: int = 1
    max_hamming: int = 1  # detections with more corrected bits are rejected
    min_decision_margin: float = 15.0  # pupil's decision margin below this -> rejected
    min_side_px: float = 10.0  # tags smaller than this (mean edge, px) -> rejected
    max_reproj_err_px: float = 2.0  # RMS corner reprojection error above this -> rejected
    outlier_ratio: float = 10.0  # best-solution RMS error above this x the tag's median in the trial
    outlier_min_px: float = 0.3  # ... and above this -> rejected ("reprojection_outlier"); ratio 0: off
    ambiguity_ratio: float = 3.0  # alt err < ratio * max(err, noise floor) -> ambiguous
    reproj_floor_px: float = 0.05  # least noise floor; the floor is the tag's median RMS error
    max_ambiguity_deg: float = 5.0  # unresolved ambiguous detection kept only below this
    temporal_window_s: float = 0.5  # time searched for an ambiguity reference [s] (15 frames at 30 fps)
    interpolate_gaps: int = 0  # fill gaps of <= this many frames between measured frames
    refine: str = "ecc"  # "ecc": photometric corner refinement on the known tag image; "none"
    min_ecc: float = 0.8  # ECC correlation below this -> keep AprilTag's corners
    ecc_max_blur_px: float = 2.0  # template blur searched up to this sigma (px); 0: sharp template
    wrist_file: str = ""  # T_cam_wrist from this file (groundtruth.wrist) instead of the hand tags
    # speed (docs/performance.md): tags searched in the regions predicted from the previous frame
    # (full frame when one is missed, when a layout tag was not seen in the previous frame, and
    # every full_search_every_s); tags at least large_tag_px wide searched at twice quad_decimate
    region_search: bool = True
    region_margin: float = 0.5  # the region: the previous corners' box plus this x the side plus 16 px
    full_search_every_s: float = 1.0  # [s] (30 frames at 30 fps; 0: every frame searched whole)
    large_tag_px: float = 60.0  # 0: never decimate further
    # the ECC template's blur searched again only where it can have changed: a tag tracked from
    # the previous frame whose corners moved less than blur_reuse_px keeps the blur found then
    # (one alignment instead of the search) unless that correlates worse by blur_reuse_cc, and
    # for less than blur_reuse_s after a search (10 frames at 30 fps); 0 s: always search
    blur_reuse_s: float = 1 / 3
    blur_reuse_px: float = 1.0
    blur_reuse_cc: float = 0.005
    ecc_iterations: int = 50  # cv2.findTransformECC's termination: at most this many iterations ...
    ecc_eps: float = 1e-4  # ... or an update smaller than this (1e-6, 1e-5 before; docs/performance.md)

    def fingerprint_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def whole_search(cls, **changes: Any) -> AnnotateOptions:
        """The annotation without the speed-ups (the baseline of ``vtbench bench``): every frame
        searched whole at ``quad_decimate``, the template blur searched at every refinement, ECC
        run to an update of 1e-6."""
        return cls(**{"region_search": False, "large_tag_px": 0.0, "blur_reuse_s": 0.0, "ecc_eps": 1e-6, **changes})

    def frame_counts(self, frame_interval_s: float) -> FrameCounts:
        """The options in seconds as frames of a camera with median frame interval
        ``frame_interval_s`` [s] (``vtbench.io.timing.samples_in``)."""
        return FrameCounts(samples_in(self.temporal_window_s, frame_interval_s),
                           samples_in(self.full_search_every_s, frame_interval_s),
                           samples_in(self.blur_reuse_s, frame_interval_s))


@dataclass(frozen=True)
class FrameCounts:
    """:class:`AnnotateOptions`' times as frames of one camera (15, 30, 10 at 30 fps)."""

    temporal_window: int  # frames searched each way for an ambiguity reference
    full_search_every: int  # a frame at least this many after the last whole-frame search is searched whole
    blur_reuse: int  # a blur is reused for fewer than this many frames after its search


@dataclass
class _Det:
    frame: int
    tag_id: int
    family: str
    mount: str
    corners_ud: NDArray[np.float64]  # (4, 2) undistorted image, OpenCV convention
    corners_raw: NDArray[np.float64]  # (4, 2) raw image
    decision_margin: float
    hamming: int
    side_px: float
    refined: bool = False
    sols: list[NDArray[np.float64]] = field(default_factory=list)  # T_cam_tag candidates, best first
    errs: list[float] = field(default_factory=list)
    chosen: int = 0
    ambiguous: bool = False
    reliable: bool = False
    reason: str = ""

    @property
    def T(self) -> NDArray[np.float64]:
        return self.sols[self.chosen] if self.sols else np.full((4, 4), np.nan)

    @property
    def err(self) -> float:
        return self.errs[self.chosen] if self.errs else float("nan")

    @property
    def alt_err(self) -> float:
        return self.errs[1 - self.chosen] if len(self.errs) > 1 else float("nan")


@dataclass
class AnnotationResult:
    """What :func:`annotate_trial` computed: ground truth, detections table and summary."""

    groundtruth: GroundTruth
    detections: pd.DataFrame  # columns vtbench.groundtruth.io.DETECTION_COLUMNS
    table: pd.DataFrame  # groundtruth.csv
    summary: dict[str, Any]


# --------------------------------------------------------------------------------------------
# geometry helpers
# --------------------------------------------------------------------------------------------


def _rt_to_T(rvec: NDArray[np.float64], tvec: NDArray[np.float64]) -> NDArray[np.float64]:
    import cv2

    return pose.make(cv2.Rodrigues(np.asarray(rvec, float).reshape(3))[0], np.asarray(tvec, float).reshape(3))


def _rms_reproj(obj: NDArray[np.float64], img: NDArray[np.float64], T: NDArray[np.float64],
                K: NDArray[np.float64]) -> float:
    p = pose.apply(T, obj)
    uv = (p @ K.T)[:, :2] / p[:, 2:3]
    return float(np.sqrt(np.mean(np.sum((uv - img) ** 2, axis=1))))


def tag_pose_candidates(corners: NDArray[np.float64], size_m: float, K: NDArray[np.float64]
                        ) -> tuple[list[NDArray[np.float64]], list[float]]:
    """Both planar-pose solutions ``T_cam_tag`` (best first) of one square tag of edge
    ``size_m`` from its 4 corners (4, 2) (undistorted pixels, OpenCV convention, pupil order)
    and their RMS reprojection errors (px). IPPE-square, each refined by Levenberg-Marquardt."""
    import cv2

    obj = tag_corners(size_m)
    img = np.ascontiguousarray(corners, dtype=np.float64).reshape(4, 1, 2)
    n, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, img, K, None, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    sols, errs = [], []
    for r, t in zip(rvecs[:n], tvecs[:n]):
        r, t = r.copy(), t.copy()
        r, t = cv2.solvePnPRefineLM(obj, img, K, None, r, t)
        T = _rt_to_T(r, t)
        if T[2, 3] <= 0:
            continue
        sols.append(T)
        errs.append(_rms_reproj(obj, corners, T, K))
    order = np.argsort(errs)
    return [sols[i] for i in order], [errs[i] for i in order]


def _rot_deg(Ra: NDArray[np.float64], Rb: NDArray[np.float64]) -> float:
    return float(np.degrees(Rotation.from_matrix(Ra @ Rb.T).magnitude()))


def _distort_pixels(uv: NDArray[np.float64], camera: CameraInfo) -> NDArray[np.float64]:
    """Map undistorted pixel positions (N, 2) (ideal pinhole K) to raw (distorted) pixels."""
    import cv2

    K = camera.K
    y = (uv[:, 1] - K[1, 2]) / K[1, 1]
    x = (uv[:, 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
    pts = np.stack([x, y, np.ones_like(x)], axis=1)
    out, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K, np.asarray(camera.dist, float))
    return out.reshape(-1, 2)


def _ideal_pixels(uv: NDArray[np.float64], camera: CameraInfo) -> NDArray[np.float64]:
    """Map raw (distorted) pixel positions (N, 2) to undistorted pixels of the ideal pinhole K
    (``vtbench.render.camera.undistort_pixels``: iterated, within 1e-4 px)."""
    from vtbench.render.camera import undistort_pixels

    xy = undistort_pixels(camera, uv)
    K = camera.K
    return np.stack([K[0, 0] * xy[:, 0] + K[0, 1] * xy[:, 1] + K[0, 2], K[1, 1] * xy[:, 1] + K[1, 2]], axis=1)


def _warped_template(full: NDArray[np.float32], tc: NDArray[np.float32], corners: NDArray[np.float64],
                     camera: CameraInfo, x0: int, y0: int
                     ) -> tuple[NDArray[np.float32], NDArray[np.float64], NDArray[np.float64]]:
    """The tag template for ECC in a raw (distorted) frame's window at (x0, y0).

    A tag is an exact homography of the template only in the undistorted image; in the raw frame
    it is ``distort(H0 x)`` (H0: template -> undistorted px, from the corners ``corners`` (raw
    px)). That map is ``Hp R``: Hp the homography that best fits it over the template and R a
    warp of the template within a fraction of a pixel of the identity. ECC fits a homography to
    the template warped by R^-1 (``full`` sampled at ``H0^-1 undistort(Hp z)``, bilinearly: the
    exact pixel-area average of the template, whose cells are whole pixels), so the raw image is
    never resampled. Returns (the warped template, Hp (template -> window px), R of the
    template's corners ``tc`` (where the fitted homography maps them onto the raw corners))."""
    import cv2

    n = full.shape[0]
    H0 = cv2.getPerspectiveTransform(tc, _ideal_pixels(corners, camera).astype(np.float32)).astype(np.float64)
    m = min(max(n // 4, 16), 48) + 1  # grid nodes per side over the template (edges at -0.5 and n - 0.5)
    g = np.linspace(-0.5, n - 0.5, m)
    G = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    M = _distort_pixels(cv2.perspectiveTransform(G.reshape(-1, 1, 2), H0).reshape(-1, 2), camera) - [x0, y0]
    Hp = cv2.findHomography(G, M, 0)[0]
    # S(z) = H0^-1 undistort(Hp z) exactly on the grid; its offset from z (a smooth field, under
    # a pixel) interpolated bilinearly to every template pixel (within 0.002 px of exact at k1 -0.25)
    S = cv2.perspectiveTransform(
        _ideal_pixels(cv2.perspectiveTransform(G.reshape(-1, 1, 2), Hp).reshape(-1, 2) + [x0, y0], camera)
        .reshape(-1, 1, 2), np.linalg.inv(H0)).reshape(-1, 2)
    off = (S - G).reshape(m, m, 2).astype(np.float32)
    q = (np.arange(n, dtype=np.float64) + 0.5) * (m - 1) / n  # template pixel centres in grid units
    qx, qy = np.meshgrid(q, q)
    zx, zy = np.meshgrid(np.arange(n, dtype=np.float64), np.arange(n, dtype=np.float64))
    warped = _bilinear(full, zx + _bilinear(off[..., 0], qx, qy), zy + _bilinear(off[..., 1], qx, qy))
    raw_tc = _distort_pixels(cv2.perspectiveTransform(tc.reshape(-1, 1, 2).astype(np.float64), H0).reshape(-1, 2),
                             camera) - [x0, y0]
    R_tc = cv2.perspectiveTransform(raw_tc.reshape(-1, 1, 2), np.linalg.inv(Hp)).reshape(-1, 2)
    return warped, Hp, R_tc


def _bilinear(img: NDArray[np.float32], x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float32]:
    """``img`` at positions (x, y) (pixel centres at integers, edge pixels repeated), bilinearly
    and in double precision (``cv2.remap`` rounds positions to 1/32 px)."""
    h, w = img.shape
    x = np.clip(x, 0.0, w - 1.0)
    y = np.clip(y, 0.0, h - 1.0)
    ix = np.minimum(np.floor(x).astype(np.int64), w - 2)
    iy = np.minimum(np.floor(y).astype(np.int64), h - 2)
    fx, fy = x - ix, y - iy
    top = img[iy, ix] * (1 - fx) + img[iy, ix + 1] * fx
    bot = img[iy + 1, ix] * (1 - fx) + img[iy + 1, ix + 1] * fx
    return np.ascontiguousarray(top * (1 - fy) + bot * fy, dtype=np.float32)


def _gaussian_kernel(cov: NDArray[np.float64], max_half: int = 24, sub: int = 4) -> NDArray[np.float32]:
    """Normalised 2-D Gaussian kernel of covariance ``cov`` (2, 2) [px^2] (x = column), each tap
    the Gaussian's mean over its pixel (``sub`` x ``sub`` samples: exact also below 1 px)."""
    a, b, d = float(cov[0, 0]), float(cov[0, 1]), float(cov[1, 1])
    top = 0.5 * (a + d) + math.sqrt(0.25 * (a - d) ** 2 + b * b)  # the larger eigenvalue
    half = min(max(math.ceil(3.0 * math.sqrt(top) + 0.5), 1), max_half)
    det = a * d - b * b  # the inverse covariance in closed form: (d, -b; -b, a) / det
    xx, xy, yy = _kernel_grid(half, sub)
    w = np.exp((-0.5 / det) * (d * xx - 2.0 * b * xy + a * yy))
    w = w.reshape(2 * half + 1, sub, 2 * half + 1, sub).sum(axis=(1, 3))
    return (w / w.sum()).astype(np.float32)


@lru_cache(maxsize=64)
def _kernel_grid(half: int, sub: int) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """x^2 (1, M), x y (M, M), y^2 (M, 1) [px^2] at the ``sub`` x ``sub`` samples of every
    tap of a kernel of half-width ``half`` (x = column; M = (2 half + 1) sub), read-only."""
    g = (np.arange((2 * half + 1) * sub) + 0.5) / sub - half - 0.5
    x, y = g[None, :], g[:, None]
    out = (x * x, x * y, y * y)
    for m in out:
        m.flags.writeable = False
    return out


@lru_cache(maxsize=256)
def _tag_template(tag_id: int, family: str, pixels_per_bit: int) -> NDArray[np.float32]:
    """The tag image as ECC's float template, read-only (a few sizes per tag over a trial)."""
    t = tag_image(tag_id, family=family, pixels_per_bit=pixels_per_bit).astype(np.float32)
    t.flags.writeable = False
    return t


def refine_corners_ecc(grey: NDArray[np.uint8], corners: NDArray[np.float64], tag_id: int, family: str,
                      min_cc: float = 0.8, max_blur_px: float = 2.0,
                      blur_step_px: float = 0.4) -> NDArray[np.float64] | None:
    """See :func:`refine_corners_ecc_blur`; the refined corners (4, 2) or None."""
    return refine_corners_ecc_blur(grey, corners, tag_id, family, min_cc, max_blur_px, blur_step_px)[0]


def refine_corners_ecc_blur(grey: NDArray[np.uint8], corners: NDArray[np.float64], tag_id: int, family: str,
                            min_cc: float = 0.8, max_blur_px: float = 2.0, blur_step_px: float = 0.4,
                            blur: tuple[str, float] | None = None, iterations: int = 50, eps: float = 1e-6,
                            camera: CameraInfo | None = None
                            ) -> tuple[NDArray[np.float64] | None, tuple[str, float] | None, float]:
    """Refine a tag's 4 corners (OpenCV px, pupil order) by aligning the official tag image to
    the grey image with a homography (``cv2.findTransformECC``, zero-mean normalised correlation,
    so robust to gain and offset).

    The template is the tag image blurred as the tag is in the frame. The image's blur (optics,
    defocus, motion, pixel area) is unknown: a Gaussian of sigma (image pixels, isotropic in the
    image, so anisotropic on a tilted tag: mapped into the template through the homography's
    Jacobian at the tag centre) is searched on a grid of ``blur_step_px`` from 0 up to
    ``max_blur_px`` (stopping once the correlation falls), refined by a parabola through the best
    three, and the alignment with the best correlation is kept. The white border is cut to what
    the blur leaves unmixed with the unknown background around the tag (at least its outer half).
    A sharp template against a blurred tag pulls the fitted corners inward: by 0.13 px at sigma
    1 px on a 25 px tag, a 0.5 % depth bias (3 mm at 0.6 m), more on steep views
    (``tests/test_annotate.py``). Returns None when ECC fails, correlates below ``min_cc`` or
    moves a corner by more than max(1 px, 10 % of the tag side). ``max_blur_px`` 0: a sharp
    template only. ``blur`` (shape, sigma), the blur found for this tag before (the second
    value returned; shape "" for the sharp template): one alignment with that template instead
    of the search. Returns (corners (4, 2) or None, the blur (shape, sigma) of the kept
    alignment or None, its correlation).

    ``camera`` with non-zero distortion: ``corners`` and ``grey`` are the raw (distorted) frame's
    and the returned corners are *undistorted* pixels (ideal pinhole ``camera.K``). The image is
    never resampled: the template is warped instead (:func:`_warped_template`) by the part of the
    distortion over the tag that a homography does not capture, so that the fitted homography
    plus that warp is the exact image of the tag (a homography in the undistorted image)."""
    import cv2

    nb = bits_per_side(family)
    side = float(np.mean(np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1)))
    ppb = min(max(round(side / (nb - 2)), 3), 16)
    full = _tag_template(int(tag_id), family, ppb)
    n_full = full.shape[0]
    a, b = ppb - 0.5, (nb - 1) * ppb - 0.5  # black-square corners in full-template pixels
    tc = np.array([[a, b], [b, b], [b, a], [a, a]], np.float32)  # BL, BR, TR, TL
    m = int(3 + 0.3 * side)
    x0, y0 = np.maximum(np.floor(corners.min(0)).astype(int) - m, 0)
    x1, y1 = np.ceil(corners.max(0)).astype(int) + m
    roi = np.ascontiguousarray(grey[y0:y1, x0:x1], dtype=np.float32)
    H_start, tc_raw = None, None
    if camera is not None and np.any(np.asarray(camera.dist) != 0) and min(roi.shape) >= 8:
        # the template warped by the distortion's non-projective part (_warped_template)
        full, H_start, tc_raw = _warped_template(full, tc, corners, camera, int(x0), int(y0))
    if roi.shape[0] < 8 or roi.shape[1] < 8:
        return None, None, -1.0
    H_full0 = cv2.getPerspectiveTransform(tc, (corners - [x0, y0]).astype(np.float32)).astype(np.float64) \
        if H_start is None else H_start
    # Jacobian (roi px per template px) of the homography at the template centre
    c = 0.5 * (n_full - 1)
    h = H_full0 @ np.array([c, c, 1.0])
    J = (H_full0[:2, :2] * h[2] - np.outer(h[:2], H_full0[2, :2])) / h[2] ** 2
    scale = np.linalg.norm(J, axis=0)  # image px per template px along template x, y
    # blur shapes per unit sigma (template px^2): isotropic in the image (optics, pixel area)
    # or isotropic on the tag (a renderer's texture filtering, which the simulator has)
    shapes = {"image": np.linalg.inv(J.T @ J), "tag": np.eye(2) / float(np.prod(scale))}
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, int(iterations), float(eps))
    fits: dict[tuple[str, float], tuple[float, NDArray[np.float64]]] = {}

    def fit(shape: str, sigma: float) -> float:
        key = (shape if sigma > 0 else "", round(float(sigma), 3))
        if key in fits:
            return fits[key][0]
        sigma = key[1]
        t = cv2.filter2D(full, -1, _gaussian_kernel(sigma**2 * shapes[shape]), borderType=cv2.BORDER_REPLICATE) \
            if sigma > 0 else full
        # cut the white border where it is within 2 sigma of the background (at least its outer half)
        cut = np.clip(np.ceil(np.maximum(0.5 * ppb, ppb - (ppb * scale - 2.0 * sigma) / scale)), 0, ppb).astype(int)
        t = np.ascontiguousarray(t[cut[1]: n_full - cut[1], cut[0]: n_full - cut[0]])
        shift = np.array([[1.0, 0.0, cut[0]], [0.0, 1.0, cut[1]], [0.0, 0.0, 1.0]])
        unshift = np.array([[1.0, 0.0, -cut[0]], [0.0, 1.0, -cut[1]], [0.0, 0.0, 1.0]])
        start = max(fits.values(), key=lambda f: f[0])[1] if fits else H_full0  # warm start
        try:
            cc, H = cv2.findTransformECC(t, roi, (start @ shift).astype(np.float32), cv2.MOTION_HOMOGRAPHY, crit, None, 1)
            H_full = H.astype(np.float64) @ unshift
        except cv2.error:
            cc, H_full = -1.0, start
        fits[key] = (float(cc) if np.isfinite(cc) else -1.0, H_full)
        return fits[key][0]

    step = float(blur_step_px)
    if blur is not None:
        fit(blur[0], blur[1])
    for shape in shapes if blur is None and max_blur_px > 0 and step > 0 else ():
        sig = [0.0]
        while sig[-1] + step <= max_blur_px + 1e-9:
            sig.append(sig[-1] + step)
            if fit(shape, sig[-1]) < fit(shape, sig[-2]):  # past the peak (the correlation is unimodal in sigma)
                break
        k = int(np.argmax([fit(shape, x) for x in sig]))
        if 0 < k < len(sig) - 1:  # parabola through the best three
            y0_, y1_, y2_ = (fit(shape, sig[k + j]) for j in (-1, 0, 1))
            den = y0_ - 2 * y1_ + y2_
            if den < 0:
                fit(shape, sig[k] + 0.5 * step * (y0_ - y2_) / den)
    if blur is None:
        fit("", 0.0)
    key, (cc, H) = max(fits.items(), key=lambda f: f[1][0])
    if cc < min_cc:
        return None, None, cc
    out = cv2.perspectiveTransform((tc if tc_raw is None else tc_raw).reshape(-1, 1, 2).astype(np.float64),
                                   H).reshape(-1, 2) + [x0, y0]
    if not np.all(np.isfinite(out)) or np.max(np.linalg.norm(out - corners, axis=1)) > max(1.0, 0.1 * side):
        return None, None, cc
    if tc_raw is not None and camera is not None:
        out = _ideal_pixels(out, camera)
    return out, key, cc


# --------------------------------------------------------------------------------------------
# the detector over frames
# --------------------------------------------------------------------------------------------


class TagDetector:
    """pupil-apriltags over frames of one camera, with undistortion and tag-pose candidates."""

    def __init__(self, camera: CameraInfo, tags: list[TagSpec], options: AnnotateOptions,
                 frame_interval_s: float | None = None) -> None:
        """``frame_interval_s``: the trial's median frame interval [s] (None: ``1 / camera.fps``),
        which turns the options in seconds into frames (:meth:`AnnotateOptions.frame_counts`)."""
        self.camera = camera
        self.options = options
        interval = float(frame_interval_s) if frame_interval_s is not None else 1.0 / float(camera.fps)
        self.counts = options.frame_counts(interval)
        self.specs = {t.id: t for t in tags}
        self.families = sorted({t.family for t in tags}) or ["tag36h11"]
        self.detector = self._make_detector(float(options.quad_decimate))
        self._coarse: Any = None  # at twice quad_decimate, for large tags (built on first use)
        # the previous frame, for the region search: its index, the layout tags' corners, the
        # last frame searched whole
        self._last_frame = -2
        self._last_full = -10**9
        self._prev: dict[int, NDArray[np.float64]] = {}
        # per layout tag, for the blur reuse: (frame, AprilTag's corners, blur, correlation, frame of the search)
        self._blur: dict[int, tuple[int, NDArray[np.float64], tuple[str, float], float, int]] = {}
        # with distortion, tags are detected and refined in the raw frame and their corner points
        # undistorted (the frame itself is never resampled as a whole)
        self.distorted = bool(np.any(np.asarray(camera.dist) != 0))

    def _make_detector(self, quad_decimate: float) -> Any:
        o = self.options
        return AprilTagDetector(families=" ".join(self.families), nthreads=int(o.nthreads), quad_decimate=quad_decimate,
                                quad_sigma=float(o.quad_sigma), refine_edges=1, decode_sharpening=float(o.decode_sharpening))

    def _search(self, grey: NDArray[np.uint8], detector: Any, x0: int = 0, y0: int = 0) -> list[tuple]:
        """AprilTags in ``grey`` (a crop at (x0, y0) of the raw frame): (family, id,
        corners (4, 2) OpenCV px in the frame, decision margin, hamming) each."""
        out = []
        for d in detector.detect(np.ascontiguousarray(grey)):
            fam = d.tag_family.decode() if isinstance(d.tag_family, bytes) else str(d.tag_family)
            c = np.asarray(d.corners, dtype=np.float64) - APRILTAG_PIXEL_OFFSET + [x0, y0]
            out.append((fam, int(d.tag_id), c, float(d.decision_margin), int(d.hamming)))
        return out

    def _search_regions(self, grey: NDArray[np.uint8]) -> list[tuple] | None:
        """Each layout tag of the previous frame searched in its region (the previous corners'
        box plus ``region_margin`` x its side plus 16 px, origin on the 8 px grid so that the
        detector's threshold tiles fall as on the whole frame), at twice ``quad_decimate`` when
        the tag is at least ``large_tag_px`` wide. None when a tag is not found once in its
        region (the caller searches the whole frame)."""
        o = self.options
        H, W = grey.shape
        out = []
        for tid, c in self._prev.items():
            side = float(np.mean(np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)))
            m = 16.0 + o.region_margin * side
            x0 = max(int(np.floor((c[:, 0].min() - m) / 8.0)) * 8, 0)
            y0 = max(int(np.floor((c[:, 1].min() - m) / 8.0)) * 8, 0)
            x1 = min(int(np.ceil(c[:, 0].max() + m)), W)
            y1 = min(int(np.ceil(c[:, 1].max() + m)), H)
            if x1 - x0 < 16 or y1 - y0 < 16:
                return None
            if o.large_tag_px > 0 and side >= o.large_tag_px:
                if self._coarse is None:
                    self._coarse = self._make_detector(2.0 * float(o.quad_decimate))
                det = self._coarse
            else:
                det = self.detector
            hits = [r for r in self._search(grey[y0:y1, x0:x1], det, x0, y0)
                    if r[1] == tid and r[0] == self.specs[tid].family]
            if len(hits) != 1:
                return None
            out.extend(hits)
        return out

    def _refine(self, frame: int, grey: NDArray[np.uint8], c: NDArray[np.float64], tid: int, fam: str
                ) -> NDArray[np.float64] | None:
        """ECC corners of one layout tag (:func:`refine_corners_ecc_blur`), with the blur of the
        previous frame where the tag barely moved (``AnnotateOptions.blur_reuse_s``)."""
        o = self.options
        reuse = self.counts.blur_reuse
        prev = self._blur.get(tid)
        blur = None
        if prev is not None and reuse > 0 and prev[0] == frame - 1 and \
                frame - prev[4] < reuse and np.max(np.linalg.norm(c - prev[1], axis=1)) < o.blur_reuse_px:
            blur = prev[2]
            r, key, cc = refine_corners_ecc_blur(grey, c, tid, fam, o.min_ecc, o.ecc_max_blur_px, blur=blur,
                                                 iterations=o.ecc_iterations, eps=o.ecc_eps, camera=self.camera)
            if r is not None and key is not None and cc >= prev[3] - o.blur_reuse_cc:
                self._blur[tid] = (frame, c, key, cc, prev[4])
                return r
        r, key, cc = refine_corners_ecc_blur(grey, c, tid, fam, o.min_ecc, o.ecc_max_blur_px,
                                             iterations=o.ecc_iterations, eps=o.ecc_eps, camera=self.camera)
        if r is not None and key is not None:
            self._blur[tid] = (frame, c, key, cc, frame)
        else:
            self._blur.pop(tid, None)
        return r

    def detect(self, frame: int, image: NDArray[np.uint8]) -> list[_Det]:
        """Detections in one (H, W, 3) BGR or (H, W) grey image, with pose candidates for tags
        in the layout (others get none). With ``region_search``, a frame that follows the
        previous call's frame is searched in the layout tags' predicted regions (see
        :class:`AnnotateOptions`); tags outside the layout are then not looked for."""
        import cv2

        o = self.options
        grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        grey = np.ascontiguousarray(grey)
        follows = frame == self._last_frame + 1 and frame - self._last_full < self.counts.full_search_every
        raws = None
        if o.region_search and follows and self._prev and set(self._prev) == set(self.specs):
            raws = self._search_regions(grey)
        if raws is None:
            raws = self._search(grey, self.detector)
            self._last_full = frame
        self._last_frame = frame
        out = []
        for fam, tid, c, margin, hamming in raws:
            side = float(np.mean(np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)))
            spec = self.specs.get(tid)
            mount = spec.mount if spec and spec.family == fam else ""
            refined = False
            doomed = hamming > o.max_hamming or margin < o.min_decision_margin or side < o.min_side_px  # see _judge
            r = None
            if mount and o.refine == "ecc" and not doomed:  # the refinement cannot change a rejection
                r = self._refine(frame, grey, c, tid, fam)  # undistorted corners
            if not self.distorted:
                if r is not None:
                    c, refined = r, True
                raw = c.copy()
            elif r is not None:  # refined (undistorted) corners, and where they are in the raw frame
                c, raw, refined = r, _distort_pixels(r, self.camera), True
            else:  # AprilTag's raw corners, undistorted as points
                c, raw = _ideal_pixels(c, self.camera), c
            det = _Det(frame, tid, fam, mount, c, raw, margin, hamming, side, refined)
            if det.mount and spec is not None:
                det.sols, det.errs = tag_pose_candidates(c, spec.size_m, self.camera.K)
            out.append(det)
        ids = [d.tag_id for d in out if d.mount]
        self._prev = {d.tag_id: d.corners_raw for d in out if d.mount} if len(ids) == len(set(ids)) else {}
        return out


def _reject_reprojection_outliers(dets: list[_Det], o: AnnotateOptions) -> None:
    """Reject detections of ONE tag id whose best pose fits their corners far worse than the
    tag usually does in this trial: RMS error above ``outlier_ratio`` times the tag's median
    and above ``outlier_min_px`` (a partly hidden, smeared or misdecoded tag; its pose is
    wrong by centimetres although the error passes the absolute ``max_reproj_err_px``)."""
    best = [d.errs[0] for d in dets if d.errs]
    if len(best) < 5 or o.outlier_ratio <= 0:
        return
    limit = max(o.outlier_min_px, o.outlier_ratio * float(np.median(best)))
    for d in dets:
        if d.errs and d.errs[0] > limit:
            d.reason = "reprojection_outlier"


def _resolve_ambiguity(dets: list[_Det], o: AnnotateOptions, window: int) -> None:
    """Pick one pose per detection of ONE tag id (``dets`` in frame order), an ambiguous one by
    the nearest decided frame within ``window`` frames (``FrameCounts.temporal_window``)."""
    decided: dict[int, NDArray[np.float64]] = {}
    pending: list[_Det] = []
    # the corner noise of this tag in this trial: the median RMS error of its best solutions
    best = [d.errs[0] for d in dets if d.errs]
    floor = max(o.reproj_floor_px, float(np.median(best))) if best else o.reproj_floor_px
    for d in dets:
        if not d.sols:
            continue
        d.chosen = 0
        if len(d.sols) > 1 and d.errs[1] < o.ambiguity_ratio * max(d.errs[0], floor):
            d.ambiguous = True
            pending.append(d)
        else:
            decided[d.frame] = d.sols[0][:3, :3]

    def reference(frame: int, direction: int) -> NDArray[np.float64] | None:
        for k in range(1, window + 1):
            R = decided.get(frame + direction * k)
            if R is not None:
                return R
        return None

    still = []
    for d in pending:  # forward in time: reference from earlier frames (resolved ones chain on)
        R = reference(d.frame, -1)
        if R is None:
            still.append(d)
            continue
        d.chosen = int(np.argmin([_rot_deg(T[:3, :3], R) for T in d.sols[:2]]))
        decided[d.frame] = d.sols[d.chosen][:3, :3]
    unresolved = []
    for d in reversed(still):  # backward: reference from later frames
        R = reference(d.frame, +1)
        if R is None:
            unresolved.append(d)
            continue
        d.chosen = int(np.argmin([_rot_deg(T[:3, :3], R) for T in d.sols[:2]]))
        decided[d.frame] = d.sols[d.chosen][:3, :3]
    for d in unresolved:
        if _rot_deg(d.sols[0][:3, :3], d.sols[1][:3, :3]) > o.max_ambiguity_deg:
            d.reason = "ambiguous"


def _judge(d: _Det, o: AnnotateOptions) -> None:
    if not d.mount:
        d.reason = "not_in_layout"
    elif not d.sols:
        d.reason = "no_pose"
    elif d.reason:
        pass  # already rejected (ambiguous, duplicate)
    elif d.hamming > o.max_hamming:
        d.reason = "hamming"
    elif d.decision_margin < o.min_decision_margin:
        d.reason = "low_margin"
    elif d.side_px < o.min_side_px:
        d.reason = "too_small"
    elif d.err > o.max_reproj_err_px:
        d.reason = "reprojection"
    d.reliable = d.reason == ""


def _mount_pose(dets: list[_Det], specs: dict[int, TagSpec], K: NDArray[np.float64]) -> NDArray[np.float64]:
    """T_cam_mount from the reliable detections of one mount in one frame."""
    import cv2

    best = min(dets, key=lambda d: d.err)
    T0 = best.T @ pose.invert(specs[best.tag_id].T_mount_tag)
    if len(dets) == 1:
        return T0
    obj = np.concatenate([pose.apply(specs[d.tag_id].T_mount_tag, tag_corners(specs[d.tag_id].size_m)) for d in dets])
    img = np.concatenate([d.corners_ud for d in dets]).reshape(-1, 1, 2)
    r0 = cv2.Rodrigues(T0[:3, :3])[0]
    t0 = T0[:3, 3].reshape(3, 1).copy()
    r, t = cv2.solvePnPRefineLM(obj, img, K, None, r0, t0)
    return _rt_to_T(r, t)


# --------------------------------------------------------------------------------------------
# the trial
# --------------------------------------------------------------------------------------------


def _fingerprint(trial: Trial, options: AnnotateOptions) -> str:
    h = hashlib.sha256()
    h.update((trial.path / META_FILE).read_bytes())
    h.update((trial.path / FRAME_TIMES_FILE).read_bytes())
    h.update(json.dumps(options.fingerprint_dict(), sort_keys=True).encode())
    if options.wrist_file:
        p = Path(options.wrist_file)
        h.update(p.read_bytes() if p.is_file() else b"missing")
    if np.any(np.asarray(trial.meta.camera.dist) != 0):
        # ground truth of distorted trials made before the raw-frame refinement (the frame was
        # undistorted whole) is out of date; distortion-free trials keep their fingerprint
        h.update(b"distortion: raw-frame detection, warped template, undistorted corner points")
    return h.hexdigest()


def _check_layout(trial: Trial, wrist: ExternalWrist | None) -> None:
    """Any layout with at least one tag; without a hand tag the wrist pose must come from a file."""
    tags = trial.meta.tags
    where = trial.path / META_FILE
    if not tags:
        raise VtbenchError("the trial has no tag layout ('tags' is empty): add the hand and/or object tags", where)
    if wrist is None and not any(t.mount == "hand" for t in tags):
        raise VtbenchError("the tag layout has no tag on the hand: give the wrist pose with"
                           " `vtbench annotate --wrist FILE` (a T_cam_wrist track or a fixed transform;"
                           " see docs/groundtruth.md)", where)


def truth_errors(T_est: NDArray[np.float64], T_true: NDArray[np.float64]) -> dict[str, Any]:
    """Position (mm) and orientation (deg) errors of (N, 4, 4) estimates against truth."""
    n = len(T_est)
    if n == 0:
        return {"median_mm": None, "max_mm": None, "median_deg": None, "max_deg": None, "frames": 0}
    dt = metrics.translation_error(T_est, T_true) * 1000.0
    dd = metrics.rotation_error_deg(T_est, T_true)
    return {"median_mm": float(np.median(dt)), "max_mm": float(np.max(dt)), "median_deg": float(np.median(dd)),
            "max_deg": float(np.max(dd)), "frames": int(n)}


def annotate_trial(
    trial: Trial,
    options: AnnotateOptions | None = None,
    *,
    progress: Callable[[int, int], None] | None = None,
) -> AnnotationResult:
    """Detect tags in every frame of ``trial`` and compute its ground truth (nothing written).

    ``progress(done, total)`` is called after each frame. Raises :class:`VtbenchError` when
    no tag is found in any frame, when a tag id of the layout is never seen while other ids
    are (a wrong id), or when no frame can be read.
    """
    o = options or AnnotateOptions()
    if o.refine not in ("ecc", "none"):
        raise VtbenchError(f"refine must be 'ecc' or 'none', got {o.refine!r}")
    if o.interpolate_gaps < 0:
        raise VtbenchError(f"--interpolate-gaps must be >= 0 frames, got {o.interpolate_gaps}")
    wrist = load_wrist(o.wrist_file) if o.wrist_file else None
    _check_layout(trial, wrist)
    T_file = wrist.at(trial.frame_t_ns) if wrist is not None else None  # fails before any detection
    meta = trial.meta
    cam = meta.camera
    specs = {t.id: t for t in meta.tags}
    detector = TagDetector(cam, meta.tags, o, trial.frame_interval_s)
    F = trial.n_frames
    dets: list[_Det] = []
    t0 = time.perf_counter()
    for i in range(F):
        dets.extend(detector.detect(i, trial.frame(i)))  # an unreadable frame fails the trial (trial-format.md)
        if progress is not None:
            progress(i + 1, F)
    elapsed = time.perf_counter() - t0

    seen = sorted({d.tag_id for d in dets})
    fams = ", ".join(detector.families)
    if not seen:
        raise VtbenchError(
            f"no AprilTags ({fams}) found in any of {F} frames of trial {meta.trial_id!r}: check that the tags are"
            " in view, in focus and of the layout's family", trial.path)
    warnings: list[str] = []
    for t in meta.tags:
        if not any(d.tag_id == t.id and d.family == t.family for d in dets):
            warnings.append(f"tag id {t.id} ({t.family}, on the {t.mount}) was not detected in any of {F} frames"
                            f" (ids seen: {seen})")
    for mount in ("hand", "object"):
        declared = [t.id for t in meta.tags if t.mount == mount]
        needed = mount == "object" or wrist is None
        if declared and needed and not any(d.tag_id in declared and d.mount == mount for d in dets):
            raise VtbenchError(
                f"no tag on the {mount} was detected in any of {F} frames (tag id {', '.join(map(str, declared))} of the"
                f" layout), but ids {seen} were: fix the id in the 'tags' of meta.json, or check that the tag faces"
                " the camera", trial.path / META_FILE)
    has_object = any(t.mount == "object" for t in meta.tags)
    if not has_object:
        warnings.append("the tag layout has no object tag: no object ground truth, only the wrist track")

    # duplicates of one id in one frame cannot be told apart: reject them
    counts: dict[tuple[int, int], int] = {}
    for d in dets:
        counts[(d.frame, d.tag_id)] = counts.get((d.frame, d.tag_id), 0) + 1
    for d in dets:
        if d.mount and counts[(d.frame, d.tag_id)] > 1:
            d.reason = "duplicate_id"
    for tid in specs:
        _reject_reprojection_outliers([d for d in dets if d.tag_id == tid and d.mount and not d.reason], o)
        _resolve_ambiguity([d for d in dets if d.tag_id == tid and d.mount and not d.reason], o,
                           detector.counts.temporal_window)
    for d in dets:
        _judge(d, o)

    # per frame, per mount
    nan44 = np.full((4, 4), np.nan)
    T_cam = {m: np.tile(nan44, (F, 1, 1)) for m in ("hand", "object")}
    n_rel = {m: np.zeros(F, np.int64) for m in ("hand", "object")}
    status = {m: np.full(F, "missing", dtype=object) for m in ("hand", "object")}
    by_frame: dict[int, list[_Det]] = {}
    for d in dets:
        if d.mount:
            by_frame.setdefault(d.frame, []).append(d)
    for i, fd in by_frame.items():
        for m in ("hand", "object"):
            md = [d for d in fd if d.mount == m]
            if not md:
                continue
            good = [d for d in md if d.reliable]
            if not good:
                status[m][i] = "unreliable"
                continue
            status[m][i] = "ok"
            n_rel[m][i] = len(good)
            T_cam[m][i] = _mount_pose(good, specs, cam.K)

    wrist_check: dict[str, Any] | None = None
    if T_file is not None:  # the wrist from the file at every frame; hand tags only cross-check it
        tagged = status["hand"] == "ok"
        if tagged.any():
            wrist_check = truth_errors(T_cam["hand"][tagged], T_file[tagged])
        T_cam["hand"] = T_file
        status["hand"][:] = "ok"

    quality = np.full(F, "ok", dtype=object)
    for i in range(F):
        for m in ("hand", "object"):
            if status[m][i] == "missing":
                quality[i] = f"no_{m}_tag"
                break
            if status[m][i] == "unreliable":
                quality[i] = "unreliable"
                break
    T_cam_wrist, T_cam_object = T_cam["hand"], T_cam["object"]
    T_wrist_object = np.tile(nan44, (F, 1, 1))
    measured = quality == "ok"
    if measured.any():
        T_wrist_object[measured] = pose.invert(T_cam_wrist[measured]) @ T_cam_object[measured]

    # optional, named gap interpolation (slerp between the measured frames around a gap)
    n_interp = 0
    if o.interpolate_gaps > 0:
        idx = np.flatnonzero(measured)
        tf = trial.frame_t_ns.astype(np.float64)
        for a, b in zip(idx[:-1], idx[1:]):
            if 1 < b - a <= o.interpolate_gaps + 1:
                gap = np.arange(a + 1, b)
                for Ts in (T_wrist_object, T_cam_wrist, T_cam_object):
                    fill = gap[~np.all(np.isfinite(Ts[gap].reshape(len(gap), -1)), axis=1)]
                    if len(fill):
                        Ts[fill] = pose.interpolate(tf[[a, b]], Ts[[a, b]], tf[fill])
                quality[gap] = "interpolated"
                n_interp += len(gap)

    gt = GroundTruth(trial.frame_t_ns.copy(), T_cam_wrist, T_cam_object, T_wrist_object, quality.astype(str))

    # detections table
    rows = []
    vec7 = np.full((len(dets), 7), np.nan)
    solved = [i for i, d in enumerate(dets) if d.sols]
    if solved:
        vec7[solved] = pose.to_vec7(np.stack([dets[i].T for i in solved]))
    for d, v in zip(dets, vec7):
        row: dict[str, Any] = {"frame": d.frame, "t_ns": int(trial.frame_t_ns[d.frame]), "tag_id": d.tag_id,
                               "family": d.family, "mount": d.mount}
        for k in range(4):
            row[f"c{k}_u"], row[f"c{k}_v"] = float(d.corners_raw[k, 0]), float(d.corners_raw[k, 1])
        row.update(dict(zip(pose_columns("T_cam_tag"), v)))
        row.update({"reproj_err_px": d.err, "alt_reproj_err_px": d.alt_err, "decision_margin": d.decision_margin,
                    "hamming": d.hamming, "side_px": d.side_px, "ambiguous": int(d.ambiguous),
                    "reliable": int(d.reliable), "reason": d.reason, "refined": int(d.refined)})
        rows.append(row)
    det_df = pd.DataFrame(rows, columns=list(DETECTION_COLUMNS))
    table = groundtruth_frame(gt, n_rel["hand"], n_rel["object"])

    qcounts = {q: int(np.sum(quality == q)) for q in sorted(set(quality))}
    per_tag = []
    for t in meta.tags:
        td = [d for d in dets if d.tag_id == t.id and d.family == t.family]
        rel = [d for d in td if d.reliable]
        per_tag.append({
            "id": t.id, "family": t.family, "mount": t.mount, "size_m": t.size_m,
            "frames_detected": len({d.frame for d in td}), "frames_reliable": len({d.frame for d in rel}),
            "ambiguous": int(sum(d.ambiguous for d in td)),
            "ecc_refined": int(sum(d.refined for d in td)),
            "rejected": {r: int(sum(d.reason == r for d in td)) for r in sorted({d.reason for d in td} - {""})},
            "median_reproj_err_px": float(np.median([d.err for d in rel])) if rel else None,
            "median_decision_margin": float(np.median([d.decision_margin for d in rel])) if rel else None,
        })
    summary: dict[str, Any] = {
        "trial_id": meta.trial_id,
        "n_frames": F,
        "ok_frames": int(np.sum(measured)),
        "interpolated_frames": n_interp,
        "quality": qcounts,
        "tags": per_tag,
        "ids_seen": seen,
        "warnings": warnings,
        "wrist_source": ({"file": str(wrist.path), "sha256": wrist.sha256,
                          "kind": "fixed" if wrist.t_ns is None else "track",
                          "hand_tag_vs_file": wrist_check} if wrist is not None else "hand tags"),
        "object_groundtruth": has_object,
        "undistortion": ("corner points (detected and refined in the raw frame)" if detector.distorted
                         else "none (zero distortion)"),
        "options": o.fingerprint_dict(),
        "frame_counts": asdict(detector.counts),  # the options in seconds as frames of this camera
        "ms_per_frame": 1000.0 * elapsed / F,
        "fingerprint": _fingerprint(trial, o),
    }
    truth = load_truth(trial)
    if truth is not None:
        m = measured
        summary["truth_error"] = truth_errors(T_wrist_object[m], truth.T_wrist_object[m])
        hm = status["hand"] == "ok"
        om = status["object"] == "ok"
        if not has_object:
            summary["truth_error"] = None
        summary["truth_error_cam_wrist"] = truth_errors(T_cam_wrist[hm], truth.T_cam_wrist[hm])
        summary["truth_error_cam_object"] = truth_errors(T_cam_object[om], truth.T_cam_object[om])
        if n_interp:
            im = quality == "interpolated"
            summary["truth_error_interpolated"] = truth_errors(T_wrist_object[im], truth.T_wrist_object[im])
    gt.summary = summary
    return AnnotationResult(gt, det_df, table, summary)


def is_up_to_date(trial: Trial, options: AnnotateOptions) -> dict[str, Any] | None:
    """The stored summary if ``trial`` was annotated with the same inputs and options."""
    p = gt_dir(trial) / SUMMARY_FILE
    if not p.is_file():
        return None
    try:
        s = json.loads(p.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError):
        return None
    return s if isinstance(s, dict) and s.get("fingerprint") == _fingerprint(trial, options) else None


def stored_wrist_file(trial: Trial) -> str:
    """The ``--wrist`` file the stored ground truth of ``trial`` was made with ("" if none)."""
    p = gt_dir(trial) / SUMMARY_FILE
    try:
        s = json.loads(p.read_text(encoding="utf-8")) if p.is_file() else {}
    except (json.JSONDecodeError, UnicodeDecodeError):
        return ""
    w = s.get("options", {}).get("wrist_file", "") if isinstance(s, dict) else ""
    return w if isinstance(w, str) else ""


def annotate_and_save(
    trial_dir: str | Path | Trial,
    options: AnnotateOptions | None = None,
    *,
    force: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[dict[str, Any], bool]:
    """Annotate one trial and write ``derived/groundtruth/``; returns (summary, computed).
    Skips the work (computed False) when the stored result is up to date, unless ``force``."""
    o = options or AnnotateOptions()
    trial = trial_dir if isinstance(trial_dir, Trial) else load_trial(trial_dir)
    if not force:
        s = is_up_to_date(trial, o)
        if s is not None:
            return s, False
    res = annotate_trial(trial, o, progress=progress)
    write_groundtruth(trial, res.detections, res.table, res.summary)
    return res.summary, True
