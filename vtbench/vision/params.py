"""Settings of the vision estimator (paper section 2.1): feature model, detector and tracker.

One dataclass, :class:`VisionParams`; every field has a documented default. ``[vision]`` in a
TOML settings file (or ``vision.key=value`` overrides) maps onto it through
:meth:`VisionParams.from_dict`.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, fields
from typing import Any

from vtbench.config import Renamed, check_renamed
from vtbench.errors import VtbenchError

RENAMED = (Renamed("redetect_interval", "redetect_interval_s", "camera frames", "10 frames at 30 fps = 1/3 s"),)


@dataclass(frozen=True)
class VisionParams:
    """Parameters of the SimTrack-style RGB estimator. Detector pixels are frame pixels;
    tracker pixels (``converged_px``, ``grid_step_px``, ``fb_max_px``, ``pnp_reproj_px``,
    ``roi_margin_px``, ``hand_margin_px``, ``min_visible_px``) are pixels of the tracker's
    images, i.e. of the frame scaled by ``track_scale``."""

    # -- object feature model (built once per object and cached) ------------------------------
    n_views: int = 48
    """Viewpoints spread over the whole view sphere (Fibonacci lattice) to render the model from."""
    view_size_px: int = 640
    """Width and height of the square virtual camera the model views are rendered with."""
    view_fill: float = 0.6
    """Without a camera: the model's bounding-sphere diameter covers this share of the view
    image. With the recording's camera (the estimator's case) the views show the object at
    the scale that camera sees it at ``view_distance_m`` instead (``features.view_poses``)."""
    view_distance_m: float = 0.6
    """Typical camera-object distance of the recordings (the paper's camera looked at the hand
    from 0.5-0.75 m): the feature views render the object at the pixel scale the camera gives
    it there, so small and large objects are both described at the scale they are seen."""
    view_in_plane_deg: float = 0.0
    """Extra in-plane rotation of the view camera per view, golden-angle stepped (SIFT is
    rotation invariant, so 0 is fine; a non-zero value decorrelates the views)."""
    features_per_view: int = 400
    """Most SIFT keypoints kept per view (strongest first)."""
    silhouette_margin_px: float = 3.0
    """Keypoints closer than this to the rendered silhouette are dropped: their descriptors
    see the render background, not the scene's."""
    max_depth_step: float = 0.01
    """A keypoint is back-projected only if its 2x2 depth neighbours agree within this (m)."""
    sift_contrast_threshold: float = 0.03
    """OpenCV SIFT ``contrastThreshold`` for model views and frames."""

    render_threads: int = 0
    """open3d threads of the renderer (0 = automatic, 1 = one core)."""

    # -- detector -----------------------------------------------------------------------------
    frame_max_features: int = 1500
    """Most SIFT keypoints extracted from a frame (0 = all)."""
    ratio: float = 0.8
    """Lowe's ratio test: best distance < ratio * distance to the best match of a *different*
    model point (neighbours on the same 3D point, seen in other views, do not count)."""
    knn: int = 5
    """Neighbours fetched per frame descriptor to find the first one of a distinct model point."""
    same_point_m: float = 0.004
    """Model points closer than this count as the same physical point for the ratio test."""
    flann_trees: int = 4
    """Randomised kd-trees of the FLANN index."""
    flann_checks: int = 32
    """Leaves FLANN visits per query (speed/recall trade-off)."""
    ransac_reproj_px: float = 4.0
    """RANSAC inlier threshold on the reprojection error (px)."""
    ransac_iterations: int = 2000
    ransac_confidence: float = 0.999
    max_false_detections: float = 0.01
    """Acceptance by an a-contrario test (Moisan & Stival's ORSA): a pose is accepted only if
    the expected number of poses as well supported by *random* matches, the NFA, is at most
    this (per detector call). The inliers needed thus follow from the matches, the search
    area and the RANSAC threshold (``Detector.inliers_needed``), not from one object."""
    min_inliers: int = 6
    """Absolute floor on the distinct inlier model points (the LM refinement and the
    covariance need a few more than the minimal sample of 4)."""
    min_inlier_ratio: float = 0.0
    """Optional floor on the inliers as a share of the ratio-test matches (0: the a-contrario
    test already weighs the inliers against the matches)."""
    max_rmse_px: float = 2.5
    """Largest inlier RMS reprojection error after refinement for a detection."""
    min_spread_fraction: float = 0.5
    """Inliers must spread (RMS distance from their centroid) at least this share of the spread
    of the model features the detected pose shows facing the camera inside the searched
    pixels: a true detection's inliers are scattered over the visible object, matches of a
    word or logo repeated in the clutter sit on a small patch of it."""
    min_spread_px: float = 8.0
    """Floor of the spread (px), twice the RANSAC threshold: below it the spread is noise."""
    max_view_angle_deg: float = 80.0
    min_view_consistent: float = 0.8
    """At least ``min_view_consistent`` of the inliers must be seen at less than
    ``max_view_angle_deg`` from their surface normal (a pose that would see its matched
    points from behind or edge-on is wrong)."""
    full_inliers_share: float = 0.2
    """The inlier part of the detection confidence saturates at 1 when the distinct inliers
    reach this share of the feature model's features per view (its median over the views):
    the confidence is relative to what the object's own texture can give."""

    # -- tracker ------------------------------------------------------------------------------
    flow_preset: str = "fast"
    """cv2.DISOpticalFlow preset: "ultrafast", "fast" or "medium"."""
    track_scale: float = 0.5
    """Reduced image scale of the tracker (0.5: 320x240 for a 640x480 camera), used when the
    object's projected box exceeds ``max_track_pixels``; the pose is solved with the
    correspondingly scaled intrinsics."""
    max_track_pixels: int = 40000
    """Objects whose projected box (full-resolution pixels) is at most this are tracked at
    full resolution (small objects need the detail; the cost stays bounded)."""
    flow_finest_scale: int = 1
    """DIS finest pyramid level (0 = full resolution of the tracker's images; -1 = the
    preset's: 2 for fast, 1 for medium)."""
    iterations: int = 3
    """Render-flow-solve iterations per frame (stops earlier when the flow is below
    ``converged_px``)."""
    converged_px: float = 0.15
    """Median flow (px) below which the iterations stop."""
    reuse_render: bool = True
    """A frame's first iteration takes the tracker's last rendering (made at the pose it was
    made for) instead of rendering again when the model's bounding-box corners at the current
    estimate project within ``converged_px`` of where they do at that pose: the same image to
    the tracker's own tolerance (an object at rest, or one whose last iteration converged)."""
    grid_step_px: int = 2
    """Flow vectors are sampled on this pixel grid inside the rendered object region."""
    max_points: int = 600
    """Most flow correspondences used per PnP solve (evenly subsampled)."""
    min_texture: float = 1e-4
    """Flow is sampled only where the rendering has texture: smallest structure-tensor
    eigenvalue (``cv2.cornerMinEigenVal``, block 5, 8-bit image) above this. Uniform regions
    give zero flow whatever the motion and would drag the pose."""
    fit_shading: bool = True
    """Relight the rendered albedo to the frame before the flow (a Lambertian fit of ambient,
    light vector and black level on the rendered normals, :func:`vtbench.vision.tracker.fit_shading`);
    without it the model's fixed lighting meets the scene's light and the camera's gain and
    exposure unmatched, which biases the flow (docs/vision.md, "The tracker's photometric
    model"). False: the texture shaded by a fixed light (0, -0.5, -1), as before."""
    shading_offset: bool = True
    """With ``fit_shading``: fit the frame's black level too (an additive offset: camera
    black level, haze, a washed-out exposure)."""
    fb_max_px: float = 1.0
    """Forward-backward consistency threshold of a flow vector (px)."""
    pnp_reproj_px: float = 2.0
    """Inlier threshold of the robust rigid-motion solve (px)."""
    roi_margin_px: int = 16
    """Margin around the projected object box for the render/flow region of interest."""
    hand_margin_px: int = 3
    """Rendered hand mask is dilated by this (px) to absorb hand-pose error."""
    min_reliability: float = 0.3
    """Tracking reliability (share of the object's rendered silhouette with consistent,
    inlier flow) below which the tracker hands over to the detector."""
    doubt_reliability: float = 0.6
    """Below this reliability the detector is also run (every ``redetect_interval_s``) and a
    clearly better detection replaces the tracked pose."""
    redetect_interval_s: float = 1 / 3
    """Time between detector runs while the tracker is in doubt [s], as a count of the
    recording's frames (nearest, at its median frame interval): 10 frames at 30 fps, 5 at
    15 fps, 20 at 60 fps (0: every frame)."""
    takeover_margin: float = 0.25
    """A detection replaces a doubtful tracked pose if its confidence exceeds the tracking
    reliability by this margin."""
    min_visible_px: int = 150
    """Fewest visible (not hand-occluded) rendered object pixels to track at all."""

    # -- uncertainty reported with each pose --------------------------------------------------
    per_patch_covariance: bool = False
    """The tracked pose's covariance from one measurement per flow patch (``flow_cell_px``)
    plus the flow error shared by the visible object (``flow_field_sigma_px``), instead of 120
    evenly picked flow samples as independent ones. Measured and not the default
    (``docs/vision.md``, ``docs/results.md``): on the short scan-like can behind the fingers
    vision's NEES falls from 1000-2100 to 150-370, but on paper-sim the adaptive fusion's mean
    NEES falls from 2.7-5.0 to 1.8-4.3 (further below 6) with fewer frames inside the 95 % bound
    on four of five trials, and the scan-like boxes' vision NEES to 0.2-0.4."""
    flow_cell_px: float = 0.0
    """Side (px of the tracker's images) of the cells within which the tracker's flow samples
    count as one measurement in its covariance (samples inside one optical-flow patch share its
    error). 0: the DIS patch footprint, patch size x 2**``flow_finest_scale`` (16 px with the
    defaults)."""
    flow_field_sigma_px: float = 0.5
    """Standard deviation (px of the tracker's images) of a flow error shared by the whole
    visible object: a shift in u and in v, an expansion and a rotation about the samples'
    centroid (the last two at their RMS distance from it), added to the tracker's covariance
    through the pose solve (``tracker.flow_field_covariance``). Independent noise averages out
    over many samples, this does not, and it moves the pose along its weakly observed
    directions: the distance and tilt of a small or mostly hidden object. 0.5 px: the median
    flow measured at the true pose (true intrinsics and hand pose) on the short scan-like can
    (0.2-0.8 px, docs/vision.md). 0 = none."""
    pixel_sigma_px: float = 1.0
    """Floor of the image-noise standard deviation used for the PnP covariance (px)."""
    cov_inflation: float = 1.0
    """Variance inflation of the PnP covariance. 1: the Gauss-Newton covariance with the measured
    residual as it is (measured on paper-sim against the exact truth, it is consistent off the
    camera ray without a factor, see docs/fusion.md; the error along the ray is the model's scale,
    which the adaptive fusion models itself). Was a hand-set 4."""
    sigma_floor_m: float = 0.0
    sigma_floor_rad: float = 0.0
    """Standard deviations added to the covariance diagonal in the camera frame (m, rad). 0:
    none. Were 2 mm and 0.003 rad, a noise model in a guard's clothes: on paper-sim (demo, 5
    runs, exact truth) they kept the adaptive fusion's NEES at 1.9-4.2 with the same errors
    (docs/results.md, fifteenth session). Image noise has its own floor (``pixel_sigma_px``);
    a degenerate covariance is bounded by the fusion (``adaptive_min_sigma``, whitened)."""

    def __post_init__(self) -> None:
        if self.flow_preset not in ("ultrafast", "fast", "medium"):
            raise VtbenchError(
                f"vision.flow_preset must be ultrafast, fast or medium, got {self.flow_preset!r}"
            )
        for name in ("n_views", "view_size_px", "features_per_view", "iterations", "grid_step_px",
                     "max_points", "min_inliers", "knn"):
            if int(getattr(self, name)) < 1:
                raise VtbenchError(f"vision.{name} must be >= 1, got {getattr(self, name)!r}")
        if not 0.0 < self.ratio <= 1.0:
            raise VtbenchError(f"vision.ratio must be in (0, 1], got {self.ratio!r}")
        if not 0.1 <= self.track_scale <= 1.0:
            raise VtbenchError(f"vision.track_scale must be in [0.1, 1], got {self.track_scale!r}")
        if not self.redetect_interval_s >= 0:
            raise VtbenchError(f"vision.redetect_interval_s must be >= 0 s, got {self.redetect_interval_s!r}")
        if not 0.0 < self.view_fill <= 1.0:
            raise VtbenchError(f"vision.view_fill must be in (0, 1], got {self.view_fill!r}")

    @staticmethod
    def from_dict(d: dict[str, Any] | None) -> VisionParams:
        """Build from a ``[vision]`` table; unknown keys are an error (a typo must not pass)."""
        d = dict(d or {})
        known = {f.name for f in fields(VisionParams)}
        check_renamed("vision", d, RENAMED)
        bad = sorted(set(d) - known)
        if bad:
            raise VtbenchError(f"unknown vision setting(s) {bad}; known: {sorted(known)}")
        return VisionParams(**d)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def feature_key(self) -> str:
        """Short hash of the fields that shape the feature model (part of its cache key)."""
        keys = ("n_views", "view_size_px", "view_fill", "view_distance_m", "view_in_plane_deg", "features_per_view",
                "silhouette_margin_px", "max_depth_step", "sift_contrast_threshold")
        blob = json.dumps({k: getattr(self, k) for k in keys}, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:12]
