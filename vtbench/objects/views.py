"""Looking at an object model: viewpoints on a sphere, rendered views and SIFT keypoint counts.

Used by ``vtbench objects show`` to check that a model is textured enough for the SIFT-based
vision estimator, and to save a tiled preview.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vtbench.io.trial import CameraInfo
from vtbench.objects.model import ObjectModel
from vtbench.render.raycast import Renderer

#: (azimuth_deg, elevation_deg) of the preview viewpoints: azimuth from +x toward +y (object
#: frame), elevation above the xy plane. The first one is the one keypoints are counted on.
PREVIEW_VIEWS: tuple[tuple[float, float], ...] = ((25.0, 25.0), (115.0, 20.0), (205.0, 30.0), (295.0, 55.0))


def default_camera(width: int = 640, height: int = 480, f_px: float = 615.0) -> CameraInfo:
    """A RealSense-like 640x480 pinhole camera without distortion."""
    K = np.array([[f_px, 0, (width - 1) / 2], [0, f_px, (height - 1) / 2], [0, 0, 1]], float)
    return CameraInfo(width=width, height=height, K=K, dist=np.zeros(5))


def look_at(eye: NDArray[np.float64], target: NDArray[np.float64],
            up: NDArray[np.float64] = np.array([0.0, 0.0, 1.0])) -> NDArray[np.float64]:
    """``T_cam_world`` (4, 4) of an OpenCV camera at ``eye`` looking at ``target`` with ``up``
    appearing upward in the image (x right, y down, z forward)."""
    eye, target, up = (np.asarray(a, float) for a in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:  # looking along up: pick any perpendicular
        x = np.cross(z, np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0]))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z])
    T[:3, 3] = -T[:3, :3] @ eye
    return T


def view_pose(distance: float, azimuth_deg: float, elevation_deg: float) -> NDArray[np.float64]:
    """``T_cam_object`` for a camera ``distance`` m from the object origin at the given
    azimuth/elevation, looking at the origin, object z up in the image."""
    a, e = np.radians(azimuth_deg), np.radians(elevation_deg)
    eye = distance * np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    return look_at(eye, np.zeros(3))


def sift_count(image: NDArray[np.uint8], mask: NDArray[np.bool_] | None = None) -> int:
    """Number of OpenCV SIFT keypoints (default parameters) in a BGR image, inside ``mask``."""
    import cv2

    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    m = None if mask is None else (mask.astype(np.uint8) * 255)
    return len(cv2.SIFT_create().detect(gray, m))  # type: ignore[attr-defined]  # missing from opencv's type stubs


@dataclass
class ViewReport:
    """Rendered previews and keypoint counts of one model."""

    images: list[NDArray[np.uint8]]  # each (H, W, 3) BGR
    views: list[tuple[float, float]]
    distance: float
    keypoints: list[int]  # SIFT keypoints on the object's pixels, per view
    coverage: list[int]  # object pixels per view


def render_views(model: ObjectModel, *, distance: float = 0.5,
                 views: tuple[tuple[float, float], ...] = PREVIEW_VIEWS,
                 camera: CameraInfo | None = None, background: tuple[int, int, int] = (90, 90, 90)) -> ViewReport:
    """Render ``model`` from each (azimuth, elevation) at ``distance`` metres and count SIFT
    keypoints on the object pixels (mask eroded by 2 px so silhouette corners do not count)."""
    import cv2

    cam = camera or default_camera()
    r = Renderer(cam, background=background)
    bid = r.add_body(model.mesh, model.name)
    imgs, kps, cov = [], [], []
    for az, el in views:
        out = r.render({bid: view_pose(distance, az, el)}, ssaa=2)
        mask = cv2.erode(out.mask.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        imgs.append(out.color)
        kps.append(sift_count(out.color, mask))
        cov.append(int(out.mask.sum()))
    return ViewReport(imgs, list(views), distance, kps, cov)


def tile(images: list[NDArray[np.uint8]], cols: int = 2, labels: list[str] | None = None) -> NDArray[np.uint8]:
    """Tile equally sized BGR images into a grid (row-major), optional text label on each."""
    import cv2

    h, w = images[0].shape[:2]
    rows = int(np.ceil(len(images) / cols))
    out = np.zeros((rows * h, cols * w, 3), np.uint8)
    for i, im in enumerate(images):
        im = im.copy()
        if labels:
            cv2.putText(im, labels[i], (10, 25), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 2, cv2.LINE_AA)
        r, c = divmod(i, cols)
        out[r * h : (r + 1) * h, c * w : (c + 1) * w] = im
    return out
