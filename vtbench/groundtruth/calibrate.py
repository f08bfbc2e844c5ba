"""Camera intrinsics and distortion from views of a checkerboard or a ChArUco board (OpenCV).

Board size convention (both patterns): ``rows`` x ``cols`` **squares**; a checkerboard of
``rows x cols`` squares has ``(rows - 1) x (cols - 1)`` inner corners (OpenCV's "pattern size"
is ``(cols - 1, rows - 1)``). Checkerboard corners come from ``cv2.findChessboardCorners`` + ``cv2.cornerSubPix``
(falling back to ``cv2.findChessboardCornersSB``; both need a white margin around the board;
on rendered views the classic detector + cornerSubPix was 3-4x more accurate than SB: 0.045
vs 0.15-0.20 px RMS); ChArUco corners from
``cv2.aruco.CharucoDetector.detectBoard`` (partial views are fine). The model is OpenCV's
pinhole with ``[k1, k2, p1, p2, k3]`` fitted by ``cv2.calibrateCamera``; the RMS reprojection
error is over all corners of the views used.

The calibration file is ``CameraInfo.to_json()`` plus ``rms_px``, ``n_views``, ``pattern`` and
per-view details; ``vtbench record/import/sim`` read it with :func:`load_calibration`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vtbench.errors import VtbenchError
from vtbench.io import atomic
from vtbench.io.trial import CameraInfo, open_video_file, read_image, read_json

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
PATTERNS = ("checkerboard", "charuco")
MIN_VIEWS = 3
MIN_CHARUCO_CORNERS = 6


@dataclass(frozen=True)
class Pattern:
    """A calibration board: ``rows`` x ``cols`` squares of ``square_m``; ChArUco markers of
    ``marker_m`` from the OpenCV dictionary ``dictionary``."""

    kind: str
    rows: int
    cols: int
    square_m: float
    marker_m: float | None = None
    dictionary: str = "DICT_5X5_100"

    def __post_init__(self) -> None:
        if self.kind not in PATTERNS:
            raise VtbenchError(f"--pattern must be one of {', '.join(PATTERNS)}, got {self.kind!r}")
        if self.rows < 3 or self.cols < 3:
            raise VtbenchError(f"the board needs at least 3 x 3 squares, got --rows {self.rows} --cols {self.cols}")
        if not 0 < self.square_m < float("inf"):
            raise VtbenchError(f"--square-m must be > 0 (metres) and finite, got {self.square_m}")
        if self.kind == "charuco":
            if self.marker_m is None or not 0 < self.marker_m < self.square_m:
                raise VtbenchError(f"ChArUco needs 0 < --marker-m < --square-m ({self.square_m}), got {self.marker_m}")

    def to_json(self) -> dict[str, Any]:
        d: dict[str, Any] = {"type": self.kind, "rows": self.rows, "cols": self.cols, "square_m": self.square_m}
        if self.kind == "charuco":
            d.update(marker_m=self.marker_m, dictionary=self.dictionary)
        return d

    def charuco_board(self):  # -> cv2.aruco.CharucoBoard
        import cv2

        if not hasattr(cv2.aruco, self.dictionary):
            raise VtbenchError(f"unknown ArUco dictionary {self.dictionary!r} (e.g. DICT_4X4_50, DICT_5X5_100)")
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.cols, self.rows), self.square_m, float(self.marker_m), d)

    def checkerboard_points(self) -> NDArray[np.float64]:
        """(N, 3) inner corners in the board frame, in findChessboardCornersSB's row-major order."""
        nx, ny = self.cols - 1, self.rows - 1
        g = np.mgrid[0:nx, 0:ny].T.reshape(-1, 2) * self.square_m
        return np.concatenate([g, np.zeros((len(g), 1))], axis=1)


@dataclass
class CalibrationResult:
    camera: CameraInfo
    rms_px: float
    pattern: Pattern
    views_used: list[str]
    per_view_rms_px: list[float]
    views_rejected: list[str] = field(default_factory=list)

    @property
    def n_views(self) -> int:
        return len(self.views_used)

    def to_json(self) -> dict[str, Any]:
        return {
            **self.camera.to_json(),
            "rms_px": self.rms_px,
            "n_views": self.n_views,
            "pattern": self.pattern.to_json(),
            "views": [{"name": n, "rms_px": r} for n, r in zip(self.views_used, self.per_view_rms_px)],
            "views_rejected": self.views_rejected,
        }


# --------------------------------------------------------------------------------------------
# input
# --------------------------------------------------------------------------------------------


def read_views(src: str | Path, *, every: int = 1, max_views: int | None = None) -> Iterator[tuple[str, NDArray[np.uint8]]]:
    """(name, BGR image) of every image in a folder (sorted by name) or every ``every``-th
    frame of a video file. Unreadable images are skipped with name suffix ' (unreadable)' and an
    empty array."""

    src = Path(src)
    if not src.exists():
        raise VtbenchError("calibration source does not exist", src)
    every = max(1, int(every))
    n = 0
    if src.is_dir():
        files = sorted(p for p in src.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not files:
            raise VtbenchError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in this folder", src)
        for p in files[::every]:
            try:
                img = read_image(p)  # a corrupt PNG: no libpng line on the console
            except VtbenchError:
                img = np.zeros((0, 0, 3), np.uint8)  # rejected as "(unreadable)" by calibrate()
            yield (p.name, img)
            n += 1
            if max_views and n >= max_views:
                return
        return
    cap = open_video_file(src)
    if not cap.isOpened():
        raise VtbenchError("cannot open as a video (and it is not a folder of images)", src)
    try:
        k = 0
        while True:
            ok, img = cap.read()
            if not ok:
                break
            if k % every == 0:
                yield (f"frame_{k:06d}", img)
                n += 1
                if max_views and n >= max_views:
                    return
            k += 1
    finally:
        cap.release()
    if n == 0:
        raise VtbenchError("the video has no readable frames", src)


def video_fps(src: str | Path) -> float | None:
    import cv2

    src = Path(src)
    if src.is_dir():
        return None
    cap = open_video_file(src)
    fps = cap.get(cv2.CAP_PROP_FPS) if cap.isOpened() else 0.0
    cap.release()
    return float(fps) if fps and fps > 0 else None


# --------------------------------------------------------------------------------------------
# detection and calibration
# --------------------------------------------------------------------------------------------


def detect_pattern(grey: NDArray[np.uint8], pattern: Pattern, board=None
                   ) -> tuple[NDArray[np.float32], NDArray[np.float32]] | None:
    """Board corners in one grey image: (object points (N, 3), image points (N, 2)), or None."""
    import cv2

    if pattern.kind == "checkerboard":
        size = (pattern.cols - 1, pattern.rows - 1)
        found, corners = cv2.findChessboardCorners(grey, size, flags=cv2.CALIB_CB_ADAPTIVE_THRESH
                                                   | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if found and corners is not None:
            # sub-pixel saddle refinement in a window a quarter of the corner spacing
            c = corners.reshape(-1, 2)
            spacing = float(np.median(np.linalg.norm(np.diff(c.reshape(size[1], size[0], 2), axis=1), axis=2)))
            win = int(np.clip(spacing / 4, 2, 11))
            crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 60, 1e-4)
            corners = cv2.cornerSubPix(grey, corners, (win, win), (-1, -1), crit)
        else:  # the sector-based detector finds boards the classic one misses (blur, clutter)
            found, corners = cv2.findChessboardCornersSB(grey, size, flags=cv2.CALIB_CB_NORMALIZE_IMAGE
                                                         | cv2.CALIB_CB_ACCURACY)
        if not found or corners is None:
            return None
        return pattern.checkerboard_points().astype(np.float32), corners.reshape(-1, 2).astype(np.float32)
    board = board if board is not None else pattern.charuco_board()
    detector = cv2.aruco.CharucoDetector(board)
    ch_corners, ch_ids, _, _ = detector.detectBoard(grey)
    if ch_ids is None or len(ch_ids) < MIN_CHARUCO_CORNERS:
        return None
    obj, img = board.matchImagePoints(ch_corners, ch_ids)
    obj = obj.reshape(-1, 3).astype(np.float32)
    # collinear corners (one row of the board) give no homography
    if np.linalg.matrix_rank(obj[:, :2] - obj[:, :2].mean(0), tol=1e-9) < 2:
        return None
    # sub-pixel saddle refinement in a window that stays clear of the markers: the white margin
    # between a square's corner and its marker, (square - marker) / 2, in pixels (the board's
    # mean scale in the image); a wider window reaches the marker edges, which bias the saddle
    # (15 views 640x480, 40 px squares: RMS 0.21-0.26 px -> 0.05-0.06, fx error 0.13-0.16 % ->
    # under 0.03 %, centre error up to 3.0 px -> under 0.4 px)
    img = img.reshape(-1, 2).astype(np.float32)
    hull_obj = cv2.contourArea(cv2.convexHull(np.ascontiguousarray(obj[:, :2])))
    hull_img = cv2.contourArea(cv2.convexHull(img))
    if hull_obj > 0 and hull_img > 0:
        margin_px = np.sqrt(hull_img / hull_obj) * 0.5 * (pattern.square_m - float(pattern.marker_m or 0.0))
        win = int(np.clip(np.floor(0.6 * margin_px), 2, 11))
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 60, 1e-4)
        img = cv2.cornerSubPix(grey, img.reshape(-1, 1, 2), (win, win), (-1, -1), crit).reshape(-1, 2)
    return obj, img


def calibrate(
    views: Iterator[tuple[str, NDArray[np.uint8]]] | list[tuple[str, NDArray[np.uint8]]],
    pattern: Pattern,
    *,
    fps: float = 30.0,
    fix_k3: bool = False,
    progress: Callable[[int], None] | None = None,
) -> CalibrationResult:
    """Calibrate from ``views`` (name, BGR or grey image); all images must share one size."""
    import cv2

    board = pattern.charuco_board() if pattern.kind == "charuco" else None
    obj_pts, img_pts, used, rejected = [], [], [], []
    size: tuple[int, int] | None = None
    for k, (name, img) in enumerate(views):
        if progress is not None:
            progress(k + 1)
        if img is None or img.size == 0:
            rejected.append(f"{name} (unreadable)")
            continue
        h, w = img.shape[:2]
        if size is None:
            size = (w, h)
        elif size != (w, h):
            raise VtbenchError(f"view {name} is {w}x{h} but earlier views are {size[0]}x{size[1]}: one camera, one size")
        grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
        found = detect_pattern(grey, pattern, board)
        if found is None:
            rejected.append(name)
            continue
        obj_pts.append(found[0])
        img_pts.append(found[1])
        used.append(name)
    if size is None:
        raise VtbenchError("no readable views to calibrate from")
    if len(used) < MIN_VIEWS:
        hint = " (--rows/--cols count squares, not inner corners)" if pattern.kind == "checkerboard" else ""
        raise VtbenchError(
            f"the {pattern.kind} ({pattern.rows} x {pattern.cols} squares) was found in only {len(used)} of"
            f" {len(used) + len(rejected)} views; need at least {MIN_VIEWS}{hint}")
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(obj_pts, img_pts, size, None, None, flags=flags, criteria=crit)
    per_view = []
    for o, i, r, t in zip(obj_pts, img_pts, rvecs, tvecs):
        p, _ = cv2.projectPoints(o, r, t, K, dist)
        per_view.append(float(np.sqrt(np.mean(np.sum((p.reshape(-1, 2) - i) ** 2, axis=1)))))
    cam = CameraInfo(width=size[0], height=size[1], K=np.asarray(K, float), dist=np.asarray(dist, float).ravel()[:5],
                     fps=float(fps))
    return CalibrationResult(cam, float(rms), pattern, used, per_view, rejected)


def save_calibration(result: CalibrationResult, path: str | Path) -> Path:
    path = Path(path)
    atomic.write_json(path, result.to_json())
    return path


def load_calibration(path: str | Path) -> CameraInfo:
    """The camera of a calibration file written by ``vtbench calibrate`` (or any JSON with the
    ``CameraInfo`` fields)."""
    path = Path(path)
    return CameraInfo.from_json(read_json(path), path)
