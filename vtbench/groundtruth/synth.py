"""Exact images of flat textured targets (tags, calibration boards) through a distorted camera.

Used to build test and benchmark fixtures with known truth: every output pixel is cast as a
ray through the camera model (OpenCV pinhole plus ``[k1, k2, p1, p2, k3]`` distortion,
inverted with ``cv2.undistortPoints`` (iterated to 1e-10)), intersected with each target plane, and the
texture is sampled there (``cv2.remap``, bilinear), with ``supersample x supersample`` rays per
pixel averaged (area anti-aliasing). Planes use the tag-frame convention: the texture lies in
z = 0 of the plane frame, image columns along +x, rows along +y, seen from -z.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from vtbench import pose
from vtbench.io import atomic
from vtbench.io.trial import (
    TRUTH_CAMERA_FILE,
    TRUTH_FRAME_COLUMNS,
    TRUTH_FRAMES_FILE,
    TRUTH_HAND_COLUMNS,
    TRUTH_HAND_FILE,
    CameraInfo,
    HandInfo,
    ObjectRef,
    TagSpec,
    TrialMeta,
    TrialWriter,
)
from vtbench.render.tags import bits_per_side, tag_image


@dataclass(frozen=True)
class Plane:
    """A textured rectangle: ``texture`` (h, w) or (h, w, 3) uint8 spans plane coordinates
    ``extent = (x_left, y_top, x_right, y_bottom)`` metres in z = 0 of the frame ``T_cam_plane``."""

    texture: NDArray[np.uint8]
    extent: tuple[float, float, float, float]
    T_cam_plane: NDArray[np.float64]


def tag_plane(tag_id: int, size_m: float, T_cam_tag: NDArray[np.float64], *, family: str = "tag36h11",
              pixels_per_bit: int = 12) -> Plane:
    """The official tag image (with white border) as a :class:`Plane` in the tag frame."""
    nb = bits_per_side(family)
    h = 0.5 * size_m * nb / (nb - 2)
    return Plane(tag_image(tag_id, family=family, pixels_per_bit=pixels_per_bit, bgr=True),
                 (-h, -h, h, h), np.asarray(T_cam_tag, float))


def pixel_rays(camera: CameraInfo, supersample: int = 1) -> NDArray[np.float64]:
    """(H*s, W*s, 3) unit-z rays ``[x, y, 1]`` of sub-pixel centres through the distorted camera."""
    import cv2

    s = int(supersample)
    u = (np.arange(camera.width * s) + 0.5) / s - 0.5
    v = (np.arange(camera.height * s) + 0.5) / s - 0.5
    uu, vv = np.meshgrid(u, v)
    pts = np.stack([uu.ravel(), vv.ravel()], axis=1).astype(np.float64)
    dist = np.asarray(camera.dist, float)
    if np.any(dist != 0):
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10)
        xy = cv2.undistortPoints(pts.reshape(-1, 1, 2), camera.K, dist, None, None, None, crit).reshape(-1, 2)
    else:
        K = camera.K
        y = (pts[:, 1] - K[1, 2]) / K[1, 1]
        x = (pts[:, 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
        xy = np.stack([x, y], axis=1)
    rays = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
    return rays.reshape(camera.height * s, camera.width * s, 3)


def _plane_roi(camera: CameraInfo, pl: Plane) -> tuple[int, int, int, int]:
    """Pixel box (x0, y0, x1, y1), exclusive ends, that holds the plane's image (padded)."""
    import cv2

    x0, y0, x1, y1 = pl.extent
    g = np.linspace(0.0, 1.0, 9)
    edge = np.concatenate([np.stack([x0 + (x1 - x0) * g, np.full(9, y0)], 1), np.stack([x0 + (x1 - x0) * g, np.full(9, y1)], 1),
                           np.stack([np.full(9, x0), y0 + (y1 - y0) * g], 1), np.stack([np.full(9, x1), y0 + (y1 - y0) * g], 1)])
    P = np.concatenate([edge, np.zeros((len(edge), 1))], 1) @ pl.T_cam_plane[:3, :3].T + pl.T_cam_plane[:3, 3]
    if np.any(P[:, 2] <= 1e-6):
        return 0, 0, camera.width, camera.height
    uv, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), camera.K, np.asarray(camera.dist, float))
    uv = uv.reshape(-1, 2)
    if not np.all(np.isfinite(uv)):
        return 0, 0, camera.width, camera.height
    pad = 3 + 0.05 * float(np.ptp(uv, axis=0).max())
    lo = np.floor(uv.min(0) - pad).astype(int)
    hi = np.ceil(uv.max(0) + pad).astype(int) + 1
    return (int(np.clip(lo[0], 0, camera.width)), int(np.clip(lo[1], 0, camera.height)),
            int(np.clip(hi[0], 0, camera.width)), int(np.clip(hi[1], 0, camera.height)))


def render_planes(
    camera: CameraInfo,
    planes: list[Plane],
    *,
    background: NDArray[np.uint8] | int = 128,
    supersample: int = 3,
    rays: NDArray[np.float64] | None = None,
) -> NDArray[np.uint8]:
    """Render ``planes`` (nearest wins) over ``background`` -> (H, W, 3) BGR uint8.
    Only the pixel box around the planes is cast. ``rays`` may be passed from
    :func:`pixel_rays` (same ``supersample``) to save time."""
    import cv2

    s = int(supersample)
    if rays is None:
        rays = pixel_rays(camera, s)
    H, W = camera.height, camera.width
    if isinstance(background, np.ndarray):
        bg = background if background.ndim == 3 else np.repeat(background[:, :, None], 3, axis=2)
        if bg.shape[:2] != (H, W):
            bg = cv2.resize(bg, (W, H), interpolation=cv2.INTER_AREA)
        img = bg.astype(np.uint8).copy()
    else:
        img = np.full((H, W, 3), int(background), np.uint8)
    rois = [_plane_roi(camera, pl) for pl in planes]
    rois = [r for r in rois if r[2] > r[0] and r[3] > r[1]]
    if not rois:
        return img
    X0, Y0 = min(r[0] for r in rois), min(r[1] for r in rois)
    X1, Y1 = max(r[2] for r in rois), max(r[3] for r in rois)
    sub = rays[Y0 * s : Y1 * s, X0 * s : X1 * s]
    out = np.repeat(np.repeat(img[Y0:Y1, X0:X1].astype(np.float32), s, axis=0), s, axis=1)
    zbuf = np.full(sub.shape[:2], np.inf)
    for pl in planes:
        R, t = pl.T_cam_plane[:3, :3], pl.T_cam_plane[:3, 3]
        n = R[:, 2]
        den = sub @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = np.where(np.abs(den) > 1e-12, (n @ t) / den, np.inf)  # depth z along the ray
            p = (sub * lam[..., None] - t) @ R  # plane-frame coordinates: R^T (x - t)
        x0, y0, x1, y1 = pl.extent
        tex = pl.texture if pl.texture.ndim == 3 else np.repeat(pl.texture[:, :, None], 3, axis=2)
        th, tw = tex.shape[:2]
        col = (p[..., 0] - x0) / (x1 - x0) * tw - 0.5
        row = (p[..., 1] - y0) / (y1 - y0) * th - 0.5
        inside = (lam > 0) & (lam < zbuf) & (col >= -0.5) & (col <= tw - 0.5) & (row >= -0.5) & (row <= th - 0.5)
        if not inside.any():
            continue
        col = np.where(inside, col, -1).astype(np.float32)
        row = np.where(inside, row, -1).astype(np.float32)
        sampled = cv2.remap(tex, col, row, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        out[inside] = sampled[inside]
        zbuf[inside] = lam[inside]
    if s > 1:
        out = out.reshape(Y1 - Y0, s, X1 - X0, s, 3).mean(axis=(1, 3))
    img[Y0:Y1, X0:X1] = np.clip(np.rint(out), 0, 255).astype(np.uint8)
    return img


def add_noise(img: NDArray[np.uint8], sigma: float, seed: int) -> NDArray[np.uint8]:
    """Add Gaussian pixel noise of std ``sigma`` (grey levels), seeded."""
    rng = np.random.default_rng(seed)
    return np.clip(img.astype(np.float32) + rng.normal(0, sigma, img.shape), 0, 255).astype(np.uint8)


def write_truth(trial_dir, frame_t_ns, T_cam_wrist, T_cam_object, camera: CameraInfo) -> None:
    """Write ``truth/frames.csv``, ``truth/hand.csv`` (no samples) and ``truth/camera.json``
    for a fixture trial (the columns of :mod:`vtbench.io.trial`)."""
    from pathlib import Path

    root = Path(trial_dir)
    T_wo = pose.invert(T_cam_wrist) @ T_cam_object
    lines = [",".join(TRUTH_FRAME_COLUMNS)]
    for i, t in enumerate(frame_t_ns):
        vals = np.concatenate([pose.to_vec7(T_cam_wrist[i]), pose.to_vec7(T_cam_object[i]), pose.to_vec7(T_wo[i])])
        lines.append(",".join([str(i), str(int(t))] + [repr(float(v)) for v in vals]))
    atomic.write_text(root / TRUTH_FRAMES_FILE, "\n".join(lines) + "\n")
    atomic.write_text(root / TRUTH_HAND_FILE, ",".join(TRUTH_HAND_COLUMNS) + "\n")
    atomic.write_json(root / TRUTH_CAMERA_FILE, camera.to_json())


@dataclass
class TagScene:
    """Known poses of a synthetic two-tag trial. Shapes: F frames."""

    frame_t_ns: NDArray[np.int64]  # (F,)
    T_cam_wrist: NDArray[np.float64]  # (F, 4, 4)
    T_cam_object: NDArray[np.float64]  # (F, 4, 4)
    T_wrist_tag: NDArray[np.float64]  # (4, 4)
    T_object_tag: NDArray[np.float64]  # (4, 4)


def make_tag_trial(
    trial_dir,
    *,
    n_frames: int = 12,
    camera: CameraInfo | None = None,
    hand_tag: tuple[int, float] = (3, 0.04),
    object_tag: tuple[int, float] = (7, 0.03),
    layout_ids: tuple[int, int] | None = None,
    noise_sigma: float = 2.0,
    hide_object: tuple[int, ...] = (),
    seed: int = 0,
    supersample: int = 3,
    truth: bool = True,
) -> TagScene:
    """Write a trial folder with a hand tag and an object tag moving at known, smooth poses
    (tilted 15-45 degrees to the camera), rendered exactly (:func:`render_planes`) over a
    textured background with Gaussian noise; optional truth files. ``layout_ids`` writes other
    ids into the metadata than the ones drawn (a wrong layout); ``hide_object`` lists frames
    without the object tag. Returns the true poses."""
    import cv2

    rng = np.random.default_rng(seed)
    if camera is None:
        camera = CameraInfo(640, 480, np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]]), np.zeros(5), 30.0)
    # mounting: hand tag on the wrist's top surface, object tag on the object's top face
    T_wrist_tag = pose.make(Rotation.from_euler("x", 180, degrees=True), [0.0, 0.0, -0.045])
    T_object_tag = pose.make(Rotation.from_euler("y", 90, degrees=True), [-0.03, 0.0, 0.02])
    F = int(n_frames)
    s = np.linspace(0.0, 1.0, F)
    ph = rng.uniform(0, 2 * np.pi, 6)
    T_cam_htag = np.zeros((F, 4, 4))
    T_cam_otag = np.zeros((F, 4, 4))
    for i in range(F):
        a = 2 * np.pi * s[i]
        Rh = Rotation.from_euler("xyz", [25 + 12 * np.sin(a + ph[0]), -20 + 15 * np.sin(a + ph[1]),
                                         40 * np.sin(0.5 * a + ph[2])], degrees=True)
        T_cam_htag[i] = pose.make(Rh, [-0.07 + 0.02 * np.sin(a), 0.01 * np.cos(a), 0.45 + 0.05 * np.sin(a + ph[3])])
        Ro = Rotation.from_euler("xyz", [-30 + 10 * np.sin(a + ph[4]), 25 + 10 * np.cos(a), 150 + 30 * np.sin(a + ph[5])],
                                 degrees=True)
        T_cam_otag[i] = pose.make(Ro, [0.07 + 0.015 * np.cos(a), -0.01 + 0.01 * np.sin(a), 0.5 + 0.04 * np.cos(a)])
    T_cam_wrist = T_cam_htag @ pose.invert(T_wrist_tag)
    T_cam_object = T_cam_otag @ pose.invert(T_object_tag)
    t_ns = (np.arange(F, dtype=np.int64) * int(round(1e9 / camera.fps))) + 1_000_000_000

    ids = layout_ids or (hand_tag[0], object_tag[0])
    meta = TrialMeta(
        trial_id=str(trial_dir).rstrip("/").split("/")[-1], source="sim", object=ObjectRef("cracker_box"),
        camera=camera, hand=HandInfo(),
        tags=[TagSpec(ids[0], hand_tag[1], "hand", T_wrist_tag), TagSpec(ids[1], object_tag[1], "object", T_object_tag)],
    )
    bg = cv2.GaussianBlur(rng.uniform(40, 220, (camera.height, camera.width)).astype(np.uint8), (0, 0), 6)
    bg = cv2.normalize(bg, None, 30, 220, cv2.NORM_MINMAX)
    rays = pixel_rays(camera, supersample)
    with TrialWriter(trial_dir, meta) as w:
        for i in range(F):
            planes = [tag_plane(hand_tag[0], hand_tag[1], T_cam_htag[i])]
            if i not in hide_object:
                planes.append(tag_plane(object_tag[0], object_tag[1], T_cam_otag[i]))
            img = render_planes(camera, planes, background=bg, supersample=supersample, rays=rays)
            if noise_sigma > 0:
                img = add_noise(img, noise_sigma, seed * 100003 + i)
            w.add_frame(int(t_ns[i]), img)
    if truth:
        write_truth(trial_dir, t_ns, T_cam_wrist, T_cam_object, camera)
    return TagScene(t_ns, T_cam_wrist, T_cam_object, T_wrist_tag, T_object_tag)


def board_plane(pattern, T_cam_board: NDArray[np.float64], *, px_per_square: int = 40) -> Plane:
    """A calibration board (``vtbench.groundtruth.calibrate.Pattern``) as a :class:`Plane`
    in its board frame (origin at the board's first inner corner for a checkerboard, at the
    board's top-left corner for ChArUco, as OpenCV's object points put them; x along the
    columns, y down the rows). A checkerboard gets a one-square white margin."""
    sq = pattern.square_m
    if pattern.kind == "checkerboard":
        r, c = pattern.rows, pattern.cols
        cells = (np.add.outer(np.arange(r), np.arange(c)) % 2 == 1).astype(np.uint8) * 255  # top-left black
        grid = np.full((r + 2, c + 2), 255, np.uint8)
        grid[1:-1, 1:-1] = cells
        tex = np.kron(grid, np.ones((px_per_square, px_per_square), np.uint8))
        # the first inner corner is one square in from the board's top-left corner
        extent = (-2 * sq, -2 * sq, c * sq, r * sq)
    else:
        board = pattern.charuco_board()
        tex = board.generateImage((pattern.cols * px_per_square, pattern.rows * px_per_square), marginSize=0,
                                  borderBits=1)
        extent = (0.0, 0.0, pattern.cols * sq, pattern.rows * sq)
    return Plane(np.asarray(tex, np.uint8), extent, np.asarray(T_cam_board, float))


def board_views(camera: CameraInfo, pattern, n_views: int, *, seed: int = 0, noise_sigma: float = 1.0,
                supersample: int = 2, px_per_square: int = 40) -> list[tuple[str, NDArray[np.uint8]]]:
    """``n_views`` images of a board at random poses (tilted up to ~40 degrees, fully inside
    the image) through ``camera`` with its distortion; seeded."""
    import cv2

    rng = np.random.default_rng(seed)
    sq = pattern.square_m
    W, H = pattern.cols * sq, pattern.rows * sq
    centre = np.array([W / 2 - (sq if pattern.kind == "checkerboard" else 0), H / 2 - (sq if pattern.kind == "checkerboard" else 0), 0])
    if pattern.kind == "checkerboard":
        outline = np.array([[-sq, -sq, 0], [W - sq, -sq, 0], [W - sq, H - sq, 0], [-sq, H - sq, 0]])
    else:
        outline = np.array([[0, 0, 0], [W, 0, 0], [W, H, 0], [0, H, 0]], float)
    f = camera.K[0, 0]
    views: list[Any] = []
    rays = pixel_rays(camera, supersample)
    tries = 0
    while len(views) < n_views:
        tries += 1
        if tries > 200 * n_views:
            raise RuntimeError("could not place the board inside the image")
        R = Rotation.from_euler("xyz", [rng.uniform(-40, 40), rng.uniform(-40, 40), rng.uniform(-30, 30)], degrees=True)
        z = rng.uniform(0.8, 1.6) * f * max(W, H) / max(camera.width, camera.height)
        c = np.array([rng.uniform(-0.25, 0.25) * z * camera.width / f, rng.uniform(-0.25, 0.25) * z * camera.height / f, z])
        T = pose.make(R, c - R.apply(centre))
        P = pose.apply(T, outline)
        if np.any(P[:, 2] <= 0):
            continue
        uv, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), camera.K, np.asarray(camera.dist, float))
        uv = uv.reshape(-1, 2)
        if uv.min() < 5 or np.any(uv[:, 0] > camera.width - 6) or np.any(uv[:, 1] > camera.height - 6):
            continue
        img = render_planes(camera, [board_plane(pattern, T, px_per_square=px_per_square)], background=128,
                            supersample=supersample, rays=rays)
        if noise_sigma > 0:
            img = add_noise(img, noise_sigma, seed * 7919 + len(views))
        views.append((f"view_{len(views):03d}.png", img))
    return views
