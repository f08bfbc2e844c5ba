"""Camera rays and projection for the raycasting renderer (OpenCV pinhole + distortion).

Conventions (``docs/conventions.md``, ``docs/rendering.md``): camera frame x right, y down,
z forward; pixel ``(u, v)`` has its centre at integer coordinates, ``(0, 0)`` is the centre of
the top-left pixel. The ray of pixel ``(u, v)`` is ``(x, y, 1)`` where ``(x, y)`` are the
normalized (undistorted) coordinates ``cv2.undistortPoints`` returns for ``(u, v)``, refined
until ``cv2.projectPoints`` of the ray lands back on ``(u, v)``. Because the rays have ``z = 1``,
a hit at ray parameter ``t`` lies at depth ``z = t`` (open3d measures ``t`` in units of the
direction vector's length).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from vtbench.errors import VtbenchError
from vtbench.io.trial import CameraInfo

# cv2.undistortPoints runs a fixed 5 iterations unless told otherwise; iterate to convergence.
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-9)
_REFINE_TOL_PX = 1e-4


def check_camera(camera: CameraInfo) -> None:
    """Raise :class:`VtbenchError` if ``camera`` cannot be rendered."""
    K = np.asarray(camera.K, dtype=float)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise VtbenchError(f"camera K must be 3x3 with fx, fy > 0, got {K.tolist()}")
    if int(camera.width) <= 0 or int(camera.height) <= 0:
        raise VtbenchError(f"camera size must be positive, got {camera.width}x{camera.height}")
    d = np.asarray(camera.dist, dtype=float).ravel()
    if d.size not in (0, 4, 5, 8, 12, 14) or not np.all(np.isfinite(d)):
        raise VtbenchError(f"camera dist must have 4, 5, 8, 12 or 14 finite values, got {d.tolist()}")


def _dist(camera: CameraInfo) -> NDArray[np.float64]:
    d = np.asarray(camera.dist, dtype=np.float64).ravel()
    return d if d.size else np.zeros(5)


def has_distortion(camera: CameraInfo) -> bool:
    return bool(np.any(_dist(camera) != 0))


def project_normalized(camera: CameraInfo, xy: ArrayLike) -> NDArray[np.float64]:
    """Pixels of normalized camera-plane points ``(x, y)`` (rays ``(x, y, 1)``): (N, 2) -> (N, 2)."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if not has_distortion(camera):
        K = np.asarray(camera.K, dtype=np.float64)
        return xy @ K[:2, :2].T + K[:2, 2]
    pts = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
    uv, _ = cv2.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                              np.asarray(camera.K, dtype=np.float64), _dist(camera))
    return uv.reshape(-1, 2)


def undistort_pixels(camera: CameraInfo, uv: ArrayLike) -> NDArray[np.float64]:
    """Normalized coordinates ``(x, y)`` of pixels ``uv`` (N, 2) -> (N, 2).

    Without distortion this is exactly ``K^-1 [u v 1]``. With distortion it is
    ``cv2.undistortPoints`` iterated to convergence, then refined by Newton steps (numerical
    Jacobian of ``cv2.projectPoints``) so that the ray reprojects onto the pixel within 1e-4 px.
    """
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    K = np.asarray(camera.K, dtype=np.float64)
    if not has_distortion(camera):
        Kinv = np.linalg.inv(K)
        h = np.concatenate([uv, np.ones((len(uv), 1))], axis=1) @ Kinv.T
        return h[:, :2] / h[:, 2:3]
    xy = cv2.undistortPoints(uv.reshape(-1, 1, 2), K, _dist(camera),
                             criteria=_UNDISTORT_CRITERIA).reshape(-1, 2).astype(np.float64)
    eps = 1e-7
    for _ in range(8):
        r = project_normalized(camera, xy) - uv  # (N, 2) residual in px
        bad = np.abs(r).max(axis=1) > _REFINE_TOL_PX
        if not bad.any():
            break
        xb, rb = xy[bad], r[bad]
        jx = (project_normalized(camera, xb + [eps, 0.0]) - project_normalized(camera, xb)) / eps
        jy = (project_normalized(camera, xb + [0.0, eps]) - project_normalized(camera, xb)) / eps
        # solve the 2x2 system J d = -r per point
        a, b, c, d = jx[:, 0], jy[:, 0], jx[:, 1], jy[:, 1]
        det = a * d - b * c
        ok = np.abs(det) > 1e-12
        dx = np.where(ok, (-d * rb[:, 0] + b * rb[:, 1]) / np.where(ok, det, 1.0), 0.0)
        dy = np.where(ok, (c * rb[:, 0] - a * rb[:, 1]) / np.where(ok, det, 1.0), 0.0)
        xy[bad] = xb + np.stack([dx, dy], axis=1)
    return xy


def project(camera: CameraInfo, T_cam_body: ArrayLike, points: ArrayLike) -> NDArray[np.float64]:
    """Pixels of body-frame points: ``points`` (N, 3) m -> (N, 2) ``(u, v)`` px.

    ``cv2.projectPoints`` with the camera's distortion, so it agrees with the renderer (whose
    rays are the inverse of this map). Points at or behind the camera plane (z <= 0) give NaN.
    """
    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    T = np.asarray(T_cam_body, dtype=np.float64)
    if T.shape != (4, 4):
        raise VtbenchError(f"T_cam_body must be 4x4, got {T.shape}")
    pc = P @ T[:3, :3].T + T[:3, 3]
    out = np.full((len(P), 2), np.nan)
    front = pc[:, 2] > 0
    if front.any():
        out[front] = project_normalized(camera, pc[front, :2] / pc[front, 2:3])
    return out


def pixel_grid(width: int, height: int, ssaa: int = 1) -> NDArray[np.float64]:
    """Sample positions in pixel coordinates, (H*k, W*k, 2) ``(u, v)``.

    With ``ssaa = k`` each pixel is split into k x k sub-pixels whose centres are at
    ``u + (i + 0.5) / k - 0.5``, i = 0..k-1; with k = 1 these are the integer pixel centres.
    """
    k = int(ssaa)
    us = (np.arange(width * k) + 0.5) / k - 0.5
    vs = (np.arange(height * k) + 0.5) / k - 0.5
    uu, vv = np.meshgrid(us, vs)
    return np.stack([uu, vv], axis=-1)


def ray_grid(camera: CameraInfo, ssaa: int = 1) -> NDArray[np.float32]:
    """Camera-frame ray directions ``(x, y, 1)`` of every (sub-)pixel: (H*k, W*k, 3) float32."""
    check_camera(camera)
    if int(ssaa) < 1:
        raise VtbenchError(f"ssaa must be an integer >= 1, got {ssaa}")
    g = pixel_grid(int(camera.width), int(camera.height), ssaa)
    xy = undistort_pixels(camera, g.reshape(-1, 2)).reshape(g.shape)
    rays = np.ones(g.shape[:2] + (3,), np.float32)
    rays[..., :2] = xy
    return rays


@dataclass
class CameraRays:
    """A camera's precomputed ray grid and the screen-space culling that uses it.

    ``rays`` (H*k, W*k, 3) float32 with z = 1; ``ssaa`` = k.
    """

    camera: CameraInfo
    rays: NDArray[np.float32]
    ssaa: int
    _coarse: NDArray[np.float32]  # (h', w', 2) every `_step`-th ray's (x, y)
    _step: int
    _pad: NDArray[np.float64]  # (2,) normalized-coordinate padding for the coarse test
    _ys: NDArray[np.intp]  # grid rows of the coarse samples
    _xs: NDArray[np.intp]  # grid columns of the coarse samples
    _rays4: NDArray[np.float32] | None = None
    #: per coarse row the range of its y, per coarse column the range of its x: the rows and
    #: columns that can hold a coarse sample inside a box, before the exact test on that block
    _row_y: NDArray[np.float32] | None = None  # (h', 2) min, max
    _col_x: NDArray[np.float32] | None = None  # (w', 2) min, max

    @staticmethod
    def build(camera: CameraInfo, ssaa: int = 1, step: int = 4) -> CameraRays:
        rays = ray_grid(camera, ssaa)
        H, W = rays.shape[:2]
        s = max(1, int(step) * int(ssaa))
        # coarse samples at every s-th sub-pixel, always including the last row/column
        ys = np.unique(np.r_[np.arange(0, H, s), H - 1])
        xs = np.unique(np.r_[np.arange(0, W, s), W - 1])
        coarse = rays[np.ix_(ys, xs)][..., :2].copy()
        # largest normalized spacing between neighbouring coarse samples: any ray inside a box
        # grown by this pad has a coarse sample inside the grown box within one coarse cell.
        dx = np.abs(np.diff(coarse[..., 0], axis=1)).max() if coarse.shape[1] > 1 else 0.0
        dy = np.abs(np.diff(coarse[..., 1], axis=0)).max() if coarse.shape[0] > 1 else 0.0
        # distortion also moves x along columns and y along rows: include the cross terms
        dxy = np.abs(np.diff(coarse[..., 0], axis=0)).max() if coarse.shape[0] > 1 else 0.0
        dyx = np.abs(np.diff(coarse[..., 1], axis=1)).max() if coarse.shape[1] > 1 else 0.0
        pad = np.array([dx + dxy, dy + dyx], dtype=np.float64)
        row_y = np.stack([coarse[..., 1].min(axis=1), coarse[..., 1].max(axis=1)], axis=1)
        col_x = np.stack([coarse[..., 0].min(axis=0), coarse[..., 0].max(axis=0)], axis=1)
        return CameraRays(camera, rays, int(ssaa), coarse, s, pad, ys, xs, None, row_y, col_x)

    @property
    def rays4(self) -> NDArray[np.float32]:
        """(H*k, W*k, 4) float32 ``(x, y, 1, 1)``: homogeneous rays for one-matmul transforms."""
        r4 = self._rays4
        if r4 is None:
            r4 = np.ones(self.rays.shape[:2] + (4,), np.float32)
            r4[..., :3] = self.rays
            self._rays4 = r4
        return r4

    @property
    def shape(self) -> tuple[int, int]:
        return self.rays.shape[0], self.rays.shape[1]

    def roi_of_points(self, pts_cam: NDArray[np.float64], near: float = 1e-6
                      ) -> tuple[int, int, int, int] | None:
        """Grid-index ROI ``(x0, y0, x1, y1)`` (x1, y1 exclusive) of rays that can hit the convex
        hull of camera-frame points ``pts_cam`` (N, 3); None if no ray can.

        All points behind the camera -> None; points on both sides of the camera plane -> the
        whole grid. Otherwise the hull projects (perspective keeps convexity) into the
        normalized-plane box of the points' ``(x/z, y/z)``; the ROI is the bounding box of the
        grid rays in that box, found on a coarse sub-grid with a safety pad (conservative).
        """
        H, W = self.shape
        z = pts_cam[:, 2]
        if np.all(z <= near):
            return None
        if np.any(z <= near):
            return (0, 0, W, H)
        xn = pts_cam[:, 0] / z
        yn = pts_cam[:, 1] / z
        lo = np.array([xn.min(), yn.min()]) - self._pad
        hi = np.array([xn.max(), yn.max()]) + self._pad
        c = self._coarse
        r0 = c0 = 0
        if self._row_y is not None and self._col_x is not None:
            # only the block of rows and columns whose ranges meet the box can hold a sample in it
            rr = np.flatnonzero((self._row_y[:, 1] >= lo[1]) & (self._row_y[:, 0] <= hi[1]))
            cc = np.flatnonzero((self._col_x[:, 1] >= lo[0]) & (self._col_x[:, 0] <= hi[0]))
            if rr.size == 0 or cc.size == 0:
                return None
            r0, c0 = int(rr[0]), int(cc[0])
            c = c[r0:int(rr[-1]) + 1, c0:int(cc[-1]) + 1]
        inside = (c[..., 0] >= lo[0]) & (c[..., 0] <= hi[0]) & (c[..., 1] >= lo[1]) & (c[..., 1] <= hi[1])
        rows = np.flatnonzero(inside.any(axis=1))
        if rows.size == 0:
            return None
        cols = np.flatnonzero(inside.any(axis=0))
        rows, cols = rows + r0, cols + c0
        ys, xs, s = self._ys, self._xs, self._step
        y0 = max(0, int(ys[rows[0]]) - s)
        y1 = min(H, int(ys[rows[-1]]) + s + 1)
        x0 = max(0, int(xs[cols[0]]) - s)
        x1 = min(W, int(xs[cols[-1]]) + s + 1)
        return (x0, y0, x1, y1)


def box_corners(bounds: ArrayLike) -> NDArray[np.float64]:
    """The 8 corners (8, 3) of an axis-aligned box given as (2, 3) min/max."""
    b = np.asarray(bounds, dtype=np.float64)
    idx = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    return np.stack([b[idx[:, 0], 0], b[idx[:, 1], 1], b[idx[:, 2], 2]], axis=1)
