"""Model-based optical-flow tracker (SimTrack style, RGB only; paper section 2.1).

Each iteration renders the textured model at the current pose estimate (colour and depth),
composites it over the NEW frame where the model is absent or hidden by the hand, computes
dense optical flow (``cv2.DISOpticalFlow``) from that augmented-reality image to the new frame,
lifts the flow vectors on the object to 3D through the rendered depth, and solves the rigid
motion that best explains the flowed 2D positions (trimmed Levenberg-Marquardt PnP from the
current pose). Because the flow compares the scene hypothesis with the observed image, the
tracker does not drift, and the share of the object's textured silhouette samples (textured in
the model's own rendering) whose flow is forward-backward consistent and agrees with the solved
motion is its reliability. A rendering made at a pose whose image is within ``converged_px`` of
the current estimate's stands for a new one (``VisionParams.reuse_render``).

Occlusion by the hand: the hand's link meshes are rendered at the hand pose known from its
tag; every object pixel whose rendered depth is behind the (slightly dilated) rendered hand is
treated as occluded and neither composited nor used.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vtbench import pose
from vtbench.hand.reflex import LINKS, ReflexHand
from vtbench.io.trial import CameraInfo
from vtbench.render.camera import CameraRays, box_corners
from vtbench.render.mesh import TexturedMesh
from vtbench.render.raycast import Renderer, cast_depth
from vtbench.vision.detector import pnp_covariance, project, projection_jacobian
from vtbench.vision.params import VisionParams

_PRESETS = {"ultrafast": 0, "fast": 1, "medium": 2}


@dataclass
class TrackResult:
    """One tracked frame. ``T_cam_object`` (4, 4); ``cov`` (6, 6) camera-frame tangent
    covariance (m, rad; with ``per_patch_covariance`` one measurement per flow patch,
    :func:`cell_points`, plus the flow error shared by the visible object,
    :func:`flow_field_covariance`); ``reliability`` in [0, 1]: share of the textured silhouette samples with
    consistent inlier flow; ``visible_fraction``: share of those samples not hidden by the
    hand (so ``reliability <= visible_fraction``); counts are samples on the flow grid."""

    T_cam_object: NDArray[np.float64]
    reliability: float
    n_points: int
    n_silhouette: int
    visible_fraction: float
    rmse_px: float
    iterations: int
    cov: NDArray[np.float64]


def scaled_camera(camera: CameraInfo, scale: float) -> CameraInfo:
    """``camera`` resampled by ``scale`` (pixel-centre convention: ``u' = s (u + 0.5) - 0.5``);
    the distortion acts on normalized coordinates and is unchanged."""
    if scale == 1.0:
        return camera
    K = np.asarray(camera.K, float).copy()
    W, H = int(round(camera.width * scale)), int(round(camera.height * scale))
    sx, sy = W / camera.width, H / camera.height
    K[0, 0] *= sx
    K[0, 1] *= sx
    K[1, 1] *= sy
    K[0, 2] = sx * (K[0, 2] + 0.5) - 0.5
    K[1, 2] = sy * (K[1, 2] + 0.5) - 0.5
    return CameraInfo(width=W, height=H, K=K, dist=np.asarray(camera.dist, float), fps=camera.fps)


def fit_shading(albedo: NDArray[np.uint8], normal: NDArray[np.float32], observed: NDArray[np.uint8],
                mask: NDArray[np.bool_], offset: bool = True, max_samples: int = 4000) -> NDArray[np.uint8]:
    """Relight a rendered albedo image (h, w) to look like the observed one (h, w): fit
    ``observed = albedo * (a + n . L) + c`` (ambient ``a``, light vector ``L`` in the camera
    frame from the rendered normals ``n`` (h, w, 3), and the frame's black level ``c``; 5
    unknowns, 4 with ``offset=False``) by least squares over ``mask`` (at most ``max_samples``
    of its pixels, evenly spaced; trimmed once at 2.5 sigma), and return the relit image (h, w)
    uint8. The scene's lighting, the camera's gain and exposure and its black level differ from
    the model's texture in every real recording; unmatched, they bias the flow (a darker or
    washed-out object, a can's rotation about its axis). Falls back to the albedo when the fit
    is ill-posed."""
    idx = np.flatnonzero(mask)
    if len(idx) > max_samples:  # 5 unknowns: an even subset of the pixels fixes them as well
        idx = idx[:: -(-len(idx) // max_samples)]
    a = albedo.ravel()[idx].astype(np.float64)
    o = observed.ravel()[idx].astype(np.float64)
    n = normal.reshape(-1, 3)[idx].astype(np.float64)
    ok = a > 8.0
    if ok.sum() < 50:
        return albedo
    cols = [a, a[:, None] * n] + ([np.ones_like(a)] if offset else [])
    A = np.column_stack(cols)  # (N, 4 or 5): [a, a nx, a ny, a nz, (1)]
    x: NDArray[np.floating[Any]] = np.zeros(A.shape[1])
    sel = ok
    for _ in range(2):
        if sel.sum() < 50:
            return albedo
        x, *_ = np.linalg.lstsq(A[sel], o[sel], rcond=None)
        r = o - A @ x
        s = 1.4826 * np.median(np.abs(r[sel]))
        sel = ok & (np.abs(r) < 2.5 * max(s, 1.0))
    if not np.all(np.isfinite(x)) or x[0] + np.linalg.norm(x[1:4]) <= 0:
        return albedo
    c = float(x[4]) if offset else 0.0
    shade = x[0] + normal[mask].astype(np.float64) @ x[1:4]  # (M,) at the mask's pixels only
    out = albedo.astype(np.uint8, copy=True)
    out[mask] = np.clip(albedo[mask].astype(np.float64) * np.maximum(shade, 0.0) + c + 0.5, 0, 255).astype(np.uint8)
    return out


def cell_points(X_obj: NDArray[np.float64], uv_px: NDArray[np.float64], cell_px: float) -> NDArray[np.float64]:
    """One model point per occupied image cell. The flow samples ``uv_px`` (N, 2, px) lie on a
    dense grid, but a dense flow vector is the motion of a whole patch around it, so the samples
    inside one patch are one measurement (they share its error), not one each. Bins the samples
    into square cells of ``cell_px`` px and returns, per occupied cell, the model point (M, 3,
    object frame, m; rows of ``X_obj`` (N, 3)) of the sample nearest the centroid of the cell's
    samples. The tracker's covariance is that of M independent measurements at these points."""
    X = np.asarray(X_obj, float)
    uv = np.asarray(uv_px, float)
    if len(X) == 0:
        return X.reshape(0, 3)
    cells = np.floor(uv / float(cell_px)).astype(np.int64)
    _, inv = np.unique(cells, axis=0, return_inverse=True)
    inv = inv.ravel()
    m = int(inv.max()) + 1
    cnt = np.bincount(inv, minlength=m).astype(float)
    centroid = np.stack([np.bincount(inv, uv[:, k], minlength=m) for k in range(2)], axis=1) / cnt[:, None]
    d = np.sum((uv - centroid[inv]) ** 2, axis=1)
    order = np.lexsort((d, inv))  # by cell, nearest first
    first = order[np.r_[True, inv[order][1:] != inv[order][:-1]]]
    return X[first]


def flow_field_covariance(T_cam_obj: NDArray[np.float64], X_obj: NDArray[np.float64], K: NDArray[np.float64],
                          dist: NDArray[np.float64], sigma_px: float) -> NDArray[np.float64]:
    """Covariance (6, 6, camera-frame tangent ``T [+] delta``, m and rad) of the pose error that a
    flow error shared by the whole visible object causes: a low-order image field, shift in u
    and in v, expansion about the points' image centroid and rotation about it, each with
    standard deviation ``sigma_px`` (px; for expansion and rotation at the points' RMS distance
    from the centroid), mapped through the least-squares pose solve on the model points
    ``X_obj`` (M, 3, object frame, m): ``G S G^T`` with ``G = (J^T J)^-1 J^T A``, J (2M, 6) the
    projection Jacobian, A (2M, 4) the four fields, ``S = sigma^2 I``. Independent per-sample
    noise averages out over many samples, this error does not: it is what a rendering / lighting
    mismatch, a calibration error or the flow's smoothing across an occluder gives, and it moves
    the pose most along its weakly observed directions (a small or mostly hidden object's
    distance and tilt)."""
    X = np.asarray(X_obj, float)
    if len(X) < 3:
        return np.diag([1.0] * 3 + [np.pi**2] * 3)
    uv = project(T_cam_obj, X, K, dist)
    c = uv - uv.mean(axis=0)
    r = float(np.sqrt(np.mean(np.sum(c**2, axis=1))))
    if r <= 0:
        return np.diag([1.0] * 3 + [np.pi**2] * 3)
    A = np.zeros((2 * len(X), 4))
    A[0::2, 0] = 1.0
    A[1::2, 1] = 1.0
    A[0::2, 2], A[1::2, 2] = c[:, 0] / r, c[:, 1] / r  # expansion
    A[0::2, 3], A[1::2, 3] = -c[:, 1] / r, c[:, 0] / r  # rotation
    J = projection_jacobian(T_cam_obj, X, K, dist)
    try:
        G = np.linalg.solve(J.T @ J, J.T @ A)
    except np.linalg.LinAlgError:
        return np.diag([1.0] * 3 + [np.pi**2] * 3)
    return float(sigma_px) ** 2 * (G @ G.T)


class HandOccluder:
    """Renders the hand's link meshes at a known hand pose: z-depth of the hand (inf where no
    hand), used to mask finger pixels. The links move every frame and have a few hundred
    triangles in all, so each call casts one scene of them posed in the camera frame
    (:func:`~vtbench.render.raycast.cast_depth`); the ray grid of each image scale is built on
    first use."""

    def __init__(self, camera: CameraInfo, params: VisionParams | None = None, hand=None) -> None:
        self.params = params or VisionParams()
        self.hand = hand or ReflexHand()
        self.full_camera = camera
        meshes = self.hand.render_meshes()
        self.links = [n for n in LINKS if n in meshes]
        parts = [meshes[n] for n in self.links]
        offsets = np.cumsum([0] + [len(m.vertices) for m in parts])
        self._vertices = np.concatenate([m.vertices for m in parts]).astype(np.float64)  # (V, 3) link frames
        self._faces = np.concatenate([m.faces + o for m, o in zip(parts, offsets)]).astype(np.uint32)  # (F, 3)
        # the link (index into LINKS, the order of link_poses_batch) of every vertex
        self._link_of = np.repeat([LINKS.index(n) for n in self.links], [len(m.vertices) for m in parts])
        self._grids: dict[float, CameraRays] = {}

    def _grid(self, scale: float) -> CameraRays:
        g = self._grids.get(scale)
        if g is None:
            g = self._grids[scale] = CameraRays.build(scaled_camera(self.full_camera, scale))
        return g

    def vertices_cam(self, T_cam_wrist: NDArray[np.float64], preshape: float, proximal: NDArray[np.float64],
                     distal: NDArray[np.float64]) -> NDArray[np.float64]:
        """The links' vertices (V, 3) in the camera frame (m) for the hand at ``T_cam_wrist``
        (4, 4) with the joint angles (rad)."""
        R, t = self.hand.link_poses_batch([float(preshape)], np.asarray(proximal)[None], np.asarray(distal)[None])
        Rw, tw = np.asarray(T_cam_wrist, float)[:3, :3], np.asarray(T_cam_wrist, float)[:3, 3]
        Rc = Rw @ R[0]  # (8, 3, 3) R_cam_link
        tc = t[0] @ Rw.T + tw  # (8, 3)
        k = self._link_of
        return np.einsum("nij,nj->ni", Rc[k], self._vertices) + tc[k]

    def depth(self, T_cam_wrist: NDArray[np.float64], preshape: float, proximal: NDArray[np.float64],
              distal: NDArray[np.float64], roi: tuple[int, int, int, int] | None = None,
              scale: float = 1.0) -> NDArray[np.float32]:
        """Hand depth image (h, w) float32 at ``scale`` of the camera resolution (m, inf where
        empty; only ``roi`` rendered), dilated by ``hand_margin_px`` (min filter), for the hand
        at ``T_cam_wrist`` (4, 4) with the joint angles (rad)."""
        import cv2

        grid = self._grid(float(scale))
        H, W = grid.shape
        x0, y0, x1, y1 = (0, 0, W, H) if roi is None else (int(v) for v in roi)
        x0, y0, x1, y1 = max(0, x0), max(0, y0), min(W, x1), min(H, y1)
        d = np.full((H, W), np.inf, np.float32)
        if x1 <= x0 or y1 <= y0:
            return d
        V = self.vertices_cam(T_cam_wrist, preshape, proximal, distal)
        crop = cast_depth(grid, V, self._faces, (x0, y0, x1, y1), nthreads=int(self.params.render_threads))
        if not np.isfinite(crop).any():
            return d
        d[y0:y1, x0:x1] = crop
        m = int(self.params.hand_margin_px)
        if m > 0:
            # the dilation reaches m pixels beyond the ROI: erode the ROI grown by m (empty = 1e6)
            gx0, gy0, gx1, gy1 = max(0, x0 - m), max(0, y0 - m), min(W, x1 + m), min(H, y1 + m)
            sub = d[gy0:gy1, gx0:gx1]
            big = np.where(np.isfinite(sub), sub, np.float32(1e6))
            big = cv2.erode(big, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * m + 1, 2 * m + 1)))
            d[gy0:gy1, gx0:gx1] = np.where(big < 1e5, big, np.float32(np.inf))
        return d


@dataclass
class _Level:
    scale: float
    camera: CameraInfo
    K: NDArray[np.float64]
    dist: NDArray[np.float64]
    renderer: Renderer
    body: int
    W: int
    H: int


class Tracker:
    """Optical-flow tracker of one textured model in frames of one camera."""

    def __init__(self, mesh: TexturedMesh, camera: CameraInfo, params: VisionParams | None = None) -> None:
        import cv2

        self.params = params or VisionParams()
        self.mesh = mesh
        self.full_camera = camera
        self.flow = cv2.DISOpticalFlow_create(_PRESETS[self.params.flow_preset])  # type: ignore[attr-defined]  # missing from opencv's type stubs
        if self.params.flow_finest_scale >= 0:
            self.flow.setFinestScale(int(self.params.flow_finest_scale))
        self._levels: dict[float, _Level] = {}
        self._set(self._level(float(self.params.track_scale)))
        self._box = box_corners(mesh.bounds)  # (8, 3) object frame: how far a pose moves the model's image
        # the last rendering: (scale, the pose it was made for (4, 4), its ROI, the RenderOutput)
        self._last: tuple[float, NDArray[np.float64], tuple[int, int, int, int], Any] | None = None

    def _level(self, scale: float) -> _Level:
        lv = self._levels.get(scale)
        if lv is None:
            cam = scaled_camera(self.full_camera, scale)
            r = Renderer(cam, nthreads=int(self.params.render_threads))
            body = r.add_body(self.mesh, "object")
            lv = self._levels[scale] = _Level(scale, cam, np.asarray(cam.K, float), np.asarray(cam.dist, float),
                                              r, body, int(cam.width), int(cam.height))
        return lv

    def _set(self, lv: _Level) -> None:
        self.scale, self.camera, self.K, self.dist = lv.scale, lv.camera, lv.K, lv.dist
        self.renderer, self.body, self.W, self.H = lv.renderer, lv.body, lv.W, lv.H

    def select_scale(self, T_cam_object: NDArray[np.float64]) -> float:
        """The image scale to track at: full resolution while the object's projected box is at
        most ``max_track_pixels``, else ``track_scale`` (bounded cost, full detail on small
        objects)."""
        lo = self._level(float(self.params.track_scale))
        r = lo.renderer.body_roi(lo.body, T_cam_object)
        if r is None:
            return lo.scale
        area_full = (r[2] - r[0]) * (r[3] - r[1]) / lo.scale**2
        return 1.0 if area_full <= self.params.max_track_pixels else lo.scale

    def roi(self, T_cam_object: NDArray[np.float64]) -> tuple[int, int, int, int] | None:
        """Pixel box (x0, y0, x1, y1) at the current tracking scale of the projected model
        plus ``roi_margin_px``, or None."""
        r = self.renderer.body_roi(self.body, T_cam_object)
        if r is None:
            return None
        m = int(self.params.roi_margin_px)
        x0, y0, x1, y1 = max(0, r[0] - m), max(0, r[1] - m), min(self.W, r[2] + m), min(self.H, r[3] + m)
        if x1 - x0 < 16 or y1 - y0 < 16:
            return None
        return x0, y0, x1, y1

    def track(self, frame: NDArray[np.uint8], T_init: NDArray[np.float64],
              hand_depth: NDArray[np.float32] | Callable | None = None) -> TrackResult | None:
        """Move the pose ``T_init`` (4, 4, camera frame; the previous frame's estimate) onto
        ``frame`` (H, W, 3) BGR at the full camera resolution. ``hand_depth``: rendered hand
        depth (any resolution, resampled; inf = no hand) or a callable ``(scale, roi) -> depth``
        giving it at the chosen tracking scale. Returns None when the object is out of view or
        too little of it is visible."""
        import cv2

        p = self.params
        T = np.asarray(T_init, float).copy()
        self._set(self._level(self.select_scale(T)))
        depth_hand: NDArray[np.float32] | None
        if callable(hand_depth):
            r0 = self.roi(T)
            m = int(p.roi_margin_px)
            depth_hand = None if r0 is None else hand_depth(
                self.scale, (r0[0] - m, r0[1] - m, r0[2] + m, r0[3] + m))
        else:
            depth_hand = hand_depth
        gray_full = frame if frame.ndim == 2 else cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        if gray_full.shape != (self.H, self.W):
            gray_full = cv2.resize(gray_full, (self.W, self.H), interpolation=cv2.INTER_AREA)
        if depth_hand is not None and depth_hand.shape != (self.H, self.W):
            depth_hand = cv2.resize(depth_hand, (self.W, self.H), interpolation=cv2.INTER_NEAREST)
        last = None
        n_iter = 0
        for it in range(int(p.iterations)):
            reused = self._reusable(T) if it == 0 else None
            if reused is not None:
                T_r, roi, out = reused  # rendered at T_r, within converged_px of T in the image
            else:
                T_r, box = T, self.roi(T)
                if box is None:
                    return None
                roi = box
                # images of the ROI's size (the same pixels as a full-frame render)
                if p.fit_shading:
                    out = self.renderer.render({self.body: T}, roi=roi, ambient=1.0, diffuse=0.0, crop=True)  # albedo
                else:
                    out = self.renderer.render({self.body: T}, roi=roi, crop=True)
                self._last = (self.scale, T.copy(), roi, out)
            x0, y0, x1, y1 = roi
            sl = (slice(y0, y1), slice(x0, x1))
            depth = np.asarray(out.depth, np.float64)
            sil = np.asarray(out.body) == self.body
            if depth_hand is not None:
                occl = sil & (np.asarray(depth_hand[sl]) < depth)
            else:
                occl = np.zeros_like(sil)
            visible = sil & ~occl
            if visible.sum() < p.min_visible_px:
                return None
            g_new = gray_full[sl]
            g_model = cv2.cvtColor(out.color, cv2.COLOR_BGR2GRAY)  # the model's own rendering
            g_ren = fit_shading(g_model, np.asarray(out.normal), g_new, visible, p.shading_offset) if p.fit_shading \
                else g_model
            comp = g_new.copy()
            comp[visible] = g_ren[visible]
            comp = np.ascontiguousarray(comp)
            g_new = np.ascontiguousarray(g_new)
            fwd = self.flow.calc(comp, g_new, None)
            # sampling grid: pixels where the model is textured, away from the silhouette edge. The
            # texture is the model's own rendering's, not the relit one's: which samples can be
            # tracked is the model's property, and a frame without the object (relit to a flat
            # image) must not shrink the silhouette that the reliability is a share of (garbage
            # flow then stays "reliable")
            step = int(p.grid_step_px)
            inner = cv2.erode(sil.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
            gy, gx = np.mgrid[step // 2:y1 - y0:step, step // 2:x1 - x0:step]
            gy, gx = gy.ravel(), gx.ravel()
            on_sil = inner[gy, gx] & (cv2.cornerMinEigenVal(g_model, 5)[gy, gx] > p.min_texture)
            n_sil = int(on_sil.sum())
            use = on_sil & visible[gy, gx]
            gy, gx = gy[use], gx[use]
            if len(gx) < 12:
                return None
            f = fwd[gy, gx].astype(np.float64)
            tx, ty = gx + f[:, 0], gy + f[:, 1]
            # 3D model points of the samples (camera frame via the rendered rays and depth)
            rays = np.asarray(out.rays[gy, gx], np.float64)
            X_cam = rays * depth[gy, gx][:, None]
            X_obj = pose.apply(pose.invert(T_r), X_cam)
            uv_target = np.stack([tx + x0, ty + y0], axis=1)
            med_flow = float(np.median(np.hypot(f[:, 0], f[:, 1])))
            T_new, inl, rmse = self._solve(T_r, X_obj, uv_target)
            if T_new is None:
                return None
            n_iter = it + 1
            last = (T_new, comp, g_new, f, tx, ty, inl, n_sil, float(use.sum()) / max(float(n_sil), 1.0), rmse,
                    X_obj, np.stack([gx, gy], axis=1).astype(np.float64))
            T = T_new
            if med_flow < p.converged_px:
                break
        if last is None:
            return None
        # reliability of the final iteration: forward-backward consistent inlier flow
        T_new, comp, g_new, f, tx, ty, inl, n_sil, vis, rmse, X_obj, uv_grid = last
        bwd = self.flow.calc(g_new, comp, None)
        b = cv2.remap(bwd, tx.astype(np.float32).reshape(1, -1), ty.astype(np.float32).reshape(1, -1),
                      cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=(1e3, 1e3)).reshape(-1, 2)
        good = inl & (np.hypot(f[:, 0] + b[:, 0], f[:, 1] + b[:, 1]) < p.fb_max_px)
        n_good = int(good.sum())
        if n_good < 6:
            return None
        rel = n_good / max(n_sil, 1)
        if p.per_patch_covariance:
            X_cells = cell_points(X_obj[good], uv_grid[good], self.flow_cell_px())
            cov = pnp_covariance(T_new, X_cells, self.K, self.dist, max(rmse, p.pixel_sigma_px), p,
                                 max_points=len(X_cells))
            if p.flow_field_sigma_px > 0:
                cov = cov + flow_field_covariance(T_new, X_cells, self.K, self.dist, p.flow_field_sigma_px)
        else:  # 120 evenly picked flow samples, each an independent measurement
            cov = pnp_covariance(T_new, X_obj[good], self.K, self.dist, max(rmse, p.pixel_sigma_px), p)
        return TrackResult(T_cam_object=T_new, reliability=float(min(1.0, rel)), n_points=n_good, n_silhouette=n_sil,
                           visible_fraction=vis, rmse_px=rmse, iterations=n_iter, cov=cov)

    def _reusable(self, T: NDArray[np.float64]) -> tuple[NDArray[np.float64], tuple[int, int, int, int], Any] | None:
        """(pose, ROI, RenderOutput) of the last rendering if it can stand for a rendering at
        ``T`` (4, 4) (``VisionParams.reuse_render``): made at the current scale, and the model's
        box corners at ``T`` project within ``converged_px`` (px of this scale) of where they do
        at its pose. None otherwise."""
        last = self._last
        if not self.params.reuse_render or last is None or last[0] != self.scale:
            return None
        _, T_r, roi, out = last
        d = project(T, self._box, self.K, self.dist) - project(T_r, self._box, self.K, self.dist)
        if not float(np.max(np.hypot(d[:, 0], d[:, 1]))) < self.params.converged_px:
            return None
        return T_r, roi, out

    def flow_cell_px(self) -> float:
        """Side (px of the tracker's images) of the cells whose flow samples count as one
        measurement in the covariance: ``flow_cell_px``, or by default the footprint of one DIS
        patch at the finest level it computes, ``patch size * 2**finest scale`` (16 px with the
        defaults): a dense flow vector is the motion of that patch, and the samples inside one
        patch share its error."""
        if self.params.flow_cell_px > 0:
            return float(self.params.flow_cell_px)
        return float(self.flow.getPatchSize() * 2 ** self.flow.getFinestScale())

    def _solve(self, T0: NDArray[np.float64], X_obj: NDArray[np.float64], uv: NDArray[np.float64]
               ) -> tuple[NDArray[np.float64] | None, NDArray[np.bool_], float]:
        """Robust rigid motion: LM PnP from ``T0`` on all points, then on the points whose
        residual is below ``max(pnp_reproj_px, 3 * robust sigma)``, then on those below
        ``pnp_reproj_px`` (the inliers). Returns (pose, inlier mask (N,), inlier RMS px)."""
        import cv2

        p = self.params
        n = len(X_obj)
        sel = np.arange(n)
        if n > p.max_points:
            sel = np.linspace(0, n - 1, int(p.max_points)).astype(int)
        Xs, us = X_obj[sel], uv[sel]
        rvec, _ = cv2.Rodrigues(T0[:3, :3])
        tvec = T0[:3, 3].reshape(3, 1).copy()
        mask = np.ones(len(sel), bool)
        for rnd in range(3):
            if mask.sum() < 6:
                return None, np.zeros(n, bool), np.inf
            rvec, tvec = cv2.solvePnPRefineLM(Xs[mask].reshape(-1, 1, 3), us[mask].reshape(-1, 1, 2), self.K,
                                              self.dist, rvec, tvec)
            T = pose.make(cv2.Rodrigues(rvec)[0], tvec.ravel())
            if rnd == 2:
                break
            err = np.linalg.norm(project(T, Xs, self.K, self.dist) - us, axis=1)
            if rnd == 0:
                sigma = 1.4826 * float(np.median(err))
                mask = err < max(p.pnp_reproj_px, 3.0 * sigma)
            else:
                mask = err < p.pnp_reproj_px
        if not np.all(np.isfinite(T)) or T[2, 3] <= 0:
            return None, np.zeros(n, bool), np.inf
        err_all = np.linalg.norm(project(T, X_obj, self.K, self.dist) - uv, axis=1)
        inl = err_all < p.pnp_reproj_px
        rmse = float(np.sqrt(np.mean(err_all[inl] ** 2))) if inl.any() else np.inf
        return T, inl, rmse
