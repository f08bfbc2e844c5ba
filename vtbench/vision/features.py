"""Object feature model: SIFT features of the textured model with their 3D model points.

As in SimTrack (paper section 2.1), the textured model is rendered from ``n_views`` viewpoints
spread evenly over the view sphere (a Fibonacci lattice); SIFT keypoints and descriptors are
extracted from every view, and each keypoint is back-projected through the rendered depth to
the 3D point of the model surface it shows (object frame). Keypoints near the silhouette (their
descriptor sees the render background) or on a depth discontinuity are dropped.

The model is built once per object and cached as ``.npz`` in
``vtbench.config.cache_dir("features")``, keyed by the object's ``content_hash`` (mesh + UVs +
texture) and the parameters that shape it.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vtbench import pose
from vtbench.config import cache_dir
from vtbench.errors import VtbenchError
from vtbench.io import atomic
from vtbench.io.trial import CameraInfo
from vtbench.render.raycast import Renderer
from vtbench.vision.params import VisionParams

FORMAT_VERSION = 2


@dataclass(eq=False)
class FeatureModel:
    """SIFT features of one object model.

    Shapes: N features, V views. ``descriptors`` (N, 128) float32 SIFT; ``points`` (N, 3)
    float64 model points in the object frame (m); ``view`` (N,) int32 view index;
    ``scale`` (N,) float32 keypoint size in the view (px); ``normals`` (N, 3) float32 unit
    surface normals at the points (object frame); ``T_view_object`` (V, 4, 4) the
    poses the views were rendered at; ``view_K`` (3, 3) their intrinsics.
    """

    object_hash: str
    params_key: str
    descriptors: NDArray[np.float32]
    points: NDArray[np.float64]
    view: NDArray[np.int32]
    scale: NDArray[np.float32]
    normals: NDArray[np.float32]
    T_view_object: NDArray[np.float64]
    view_K: NDArray[np.float64]
    _index: Any = field(default=None, init=False, repr=False)

    def __len__(self) -> int:
        return len(self.descriptors)

    @property
    def n_views(self) -> int:
        return len(self.T_view_object)

    def index(self, params: VisionParams):  # -> cv2.flann_Index
        """FLANN randomised kd-tree index over the model descriptors (built once, cached).
        OpenCV's RNG is seeded first so the randomised trees, hence every match, are the same
        on every run."""
        import cv2

        if self._index is None:
            cv2.setRNGSeed(0)
            self._index = cv2.flann_Index(self.descriptors, dict(algorithm=1, trees=int(params.flann_trees)))  # type: ignore[attr-defined]  # missing from opencv's type stubs
        return self._index

    # -- storage ---------------------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        """Write atomically as ``.npz``."""
        buf = io.BytesIO()
        np.savez_compressed(
            buf,
            version=np.int64(FORMAT_VERSION),
            object_hash=np.str_(self.object_hash),
            params_key=np.str_(self.params_key),
            descriptors=self.descriptors,
            points=self.points,
            view=self.view,
            scale=self.scale,
            normals=self.normals,
            T_view_object=self.T_view_object,
            view_K=self.view_K,
        )
        atomic.write_bytes(path, buf.getvalue())

    @staticmethod
    def load(path: str | Path) -> FeatureModel:
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                if int(z["version"]) != FORMAT_VERSION:
                    raise VtbenchError(f"feature model format {int(z['version'])} is not {FORMAT_VERSION}; delete it", path)
                return FeatureModel(
                    object_hash=str(z["object_hash"]),
                    params_key=str(z["params_key"]),
                    descriptors=np.ascontiguousarray(z["descriptors"], np.float32),
                    points=np.asarray(z["points"], np.float64),
                    view=np.asarray(z["view"], np.int32),
                    scale=np.asarray(z["scale"], np.float32),
                    normals=np.asarray(z["normals"], np.float32),
                    T_view_object=np.asarray(z["T_view_object"], np.float64),
                    view_K=np.asarray(z["view_K"], np.float64),
                )
        except (OSError, KeyError, ValueError) as e:
            raise VtbenchError(f"cannot read feature model ({e}); delete it to rebuild", path) from None


# ------------------------------------------------------------------------------------------
# viewpoints
# ------------------------------------------------------------------------------------------


def fibonacci_sphere(n: int) -> NDArray[np.float64]:
    """``n`` unit vectors (n, 3) spread evenly over the sphere (Fibonacci lattice)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def look_at(eye: NDArray[np.float64], target: NDArray[np.float64], roll: float = 0.0) -> NDArray[np.float64]:
    """``T_world_cam`` (4, 4) of an OpenCV camera (z forward, y down) at ``eye`` looking at
    ``target``, rotated by ``roll`` (rad) about its optical axis."""
    z = target - eye
    z = z / np.linalg.norm(z)
    up = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=1)
    c, s = np.cos(roll), np.sin(roll)
    R = R @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return pose.make(R, eye)


def view_focal(camera: CameraInfo | None) -> float | None:
    """The camera's focal length (px) the feature views are scaled for, on a 5 % log grid so
    that recordings of one camera (whose calibrations differ by a percent) share one model."""
    if camera is None:
        return None
    K = np.asarray(camera.K, float)
    f = 0.5 * (K[0, 0] + K[1, 1])
    return float(1.05 ** np.round(np.log(f) / np.log(1.05)))


def view_poses(mesh_bounds: NDArray[np.float64], params: VisionParams,
               f_cam: float | None = None) -> tuple[NDArray[np.float64], CameraInfo]:
    """Poses ``T_view_object`` (V, 4, 4) of the feature views and their square camera.

    With ``f_cam`` (the recording camera's focal length, px) the views are at the distance
    where the object has the pixel size that camera gives it at ``params.view_distance_m``
    (``d = view_distance_m * f_view / f_cam``), moved back only as far as needed for the
    bounding sphere to fit 90 % of the view; without it the sphere fills ``view_fill``."""
    size = int(params.view_size_px)
    f = float(size)  # 53 deg field of view
    K = np.array([[f, 0.0, (size - 1) / 2.0], [0.0, f, (size - 1) / 2.0], [0.0, 0.0, 1.0]])
    cam = CameraInfo(width=size, height=size, K=K, dist=np.zeros(5))
    lo, hi = mesh_bounds
    centre = 0.5 * (lo + hi)
    diameter = float(np.linalg.norm(hi - lo))
    if f_cam is not None and f_cam > 0:
        dist = max(float(params.view_distance_m) * f / float(f_cam), f * diameter / (0.9 * size))
    else:
        dist = f * diameter / (params.view_fill * size)
    golden = np.pi * (3.0 - np.sqrt(5.0))
    Ts = []
    for k, d in enumerate(fibonacci_sphere(params.n_views)):
        roll = np.deg2rad(params.view_in_plane_deg) * ((k * golden) % (2 * np.pi)) / (2 * np.pi)
        T_obj_view = look_at(centre + dist * d, centre, roll)
        Ts.append(pose.invert(T_obj_view))
    return np.stack(Ts), cam


def feature_params_key(params: VisionParams, f_cam: float | None) -> str:
    """What a feature model's content depends on besides the object: the feature parameters
    and, when the views are scaled for a camera, its (gridded) focal length."""
    return params.feature_key() + ("" if f_cam is None else f"_f{f_cam:.0f}")


# ------------------------------------------------------------------------------------------
# building
# ------------------------------------------------------------------------------------------


def make_sift(params: VisionParams, n_features: int):  # -> cv2.SIFT
    import cv2

    return cv2.SIFT_create(nfeatures=int(n_features), contrastThreshold=float(params.sift_contrast_threshold))  # type: ignore[attr-defined]  # missing from opencv's type stubs


def backproject(
    uv: NDArray[np.float64], depth: NDArray[np.float64], K: NDArray[np.float64], max_step: float
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Lift pixels (N, 2) to camera-frame points (N, 3) through a z-depth image (H, W)
    (bilinear over the 2x2 neighbours; pixel centres at integer coordinates). A pixel is valid
    only where all four neighbours are finite and agree within ``max_step`` metres."""
    H, W = depth.shape
    u, v = uv[:, 0], uv[:, 1]
    u0 = np.floor(u).astype(int)
    v0 = np.floor(v).astype(int)
    ok = (u0 >= 0) & (v0 >= 0) & (u0 + 1 < W) & (v0 + 1 < H)
    u0c, v0c = np.clip(u0, 0, W - 2), np.clip(v0, 0, H - 2)
    d00 = depth[v0c, u0c]
    d01 = depth[v0c, u0c + 1]
    d10 = depth[v0c + 1, u0c]
    d11 = depth[v0c + 1, u0c + 1]
    quad = np.stack([d00, d01, d10, d11], axis=1)
    ok &= np.all(np.isfinite(quad), axis=1)
    quad = np.where(np.isfinite(quad), quad, 0.0)
    ok &= (quad.max(axis=1) - quad.min(axis=1)) < max_step
    a, b = u - u0c, v - v0c
    z = (1 - a) * (1 - b) * quad[:, 0] + a * (1 - b) * quad[:, 1] + (1 - a) * b * quad[:, 2] + a * b * quad[:, 3]
    x = (u - K[0, 2]) / K[0, 0] * z
    y = (v - K[1, 2]) / K[1, 1] * z
    return np.stack([x, y, z], axis=1), ok


def build_feature_model(obj: Any, params: VisionParams | None = None,
                        camera: CameraInfo | None = None) -> FeatureModel:
    """Render ``obj`` (an ``ObjectModel``) from ``params.n_views`` viewpoints and collect its
    SIFT features with their 3D model points; ``camera``: the recording camera the views are
    scaled for (:func:`view_poses`). Deterministic (no random choices)."""
    import cv2

    params = params or VisionParams()
    f_cam = view_focal(camera)
    T_views, cam = view_poses(obj.mesh.bounds, params, f_cam)
    renderer = Renderer(cam, background=(128, 128, 128), nthreads=int(params.render_threads))
    body = renderer.add_body(obj.mesh, "object")
    sift = make_sift(params, params.features_per_view)
    descs, pts, views, scales, normals = [], [], [], [], []
    for k, T_view_obj in enumerate(T_views):
        out = renderer.render({body: T_view_obj})
        mask = (np.asarray(out.body) == body).astype(np.uint8)
        if mask.sum() < 16:
            continue
        inner = cv2.distanceTransform(mask, cv2.DIST_L2, 3) > params.silhouette_margin_px
        gray = cv2.cvtColor(np.asarray(out.color), cv2.COLOR_BGR2GRAY)
        kps, d = sift.detectAndCompute(gray, inner.astype(np.uint8) * 255)
        if d is None or len(kps) == 0:
            continue
        uv = np.array([kp.pt for kp in kps], dtype=float)
        X_view, ok = backproject(uv, np.asarray(out.depth, dtype=float), cam.K, params.max_depth_step)
        if not ok.any():
            continue
        X_obj = pose.apply(pose.invert(T_view_obj), X_view[ok])
        px = np.clip(np.rint(uv[ok]).astype(int), 0, [cam.width - 1, cam.height - 1])
        n_view = np.asarray(out.normal, dtype=float)[px[:, 1], px[:, 0]]
        normals.append((n_view @ T_view_obj[:3, :3]).astype(np.float32))  # R^T n: object frame
        descs.append(d[ok].astype(np.float32))
        pts.append(X_obj)
        views.append(np.full(int(ok.sum()), k, np.int32))
        scales.append(np.array([kp.size for kp in kps], np.float32)[ok])
    if not descs:
        raise VtbenchError(
            "the object model gave no SIFT features in any view: it needs a texture with detail", obj.name
        )
    return FeatureModel(
        object_hash=obj.content_hash,
        params_key=feature_params_key(params, f_cam),
        descriptors=np.ascontiguousarray(np.concatenate(descs)),
        points=np.concatenate(pts),
        view=np.concatenate(views),
        scale=np.concatenate(scales),
        normals=np.concatenate(normals),
        T_view_object=T_views,
        view_K=cam.K,
    )


#: bump when the way feature models are built changes: older cache files are then not used
FEATURE_MODEL_VERSION = 1


def feature_cache_path(obj: Any, params: VisionParams, camera: CameraInfo | None = None) -> Path:
    """Cache file of a feature model: keyed by the object's content, the feature parameters
    (and the camera's gridded focal length), this code's format version and the OpenCV
    version (whose SIFT builds the descriptors)."""
    import cv2

    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in str(obj.name))[:40]
    code = f"v{FEATURE_MODEL_VERSION}_cv{cv2.__version__.replace('.', '')}"
    key = feature_params_key(params, view_focal(camera))
    return cache_dir("features") / f"{safe}_{obj.content_hash[:20]}_{key}_{code}.npz"


def get_feature_model(obj: Any, params: VisionParams | None = None, *, use_cache: bool = True,
                      camera: CameraInfo | None = None) -> FeatureModel:
    """The cached feature model of ``obj`` (views scaled for ``camera`` if given), built (and
    stored) on first use."""
    params = params or VisionParams()
    if not use_cache:
        return build_feature_model(obj, params, camera)
    path = feature_cache_path(obj, params, camera)
    if path.is_file():
        try:
            fm = FeatureModel.load(path)
            if fm.object_hash == obj.content_hash and fm.params_key == feature_params_key(params, view_focal(camera)):
                return fm
        except VtbenchError:
            pass  # stale or broken cache: rebuild below
    fm = build_feature_model(obj, params, camera)
    fm.save(path)
    return fm
