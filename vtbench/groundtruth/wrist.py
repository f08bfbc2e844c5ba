"""The wrist pose from outside the images: robot kinematics, motion capture or a hand-eye
calibration, for tag layouts without a (visible) hand tag.

Two kinds of file (``vtbench annotate --wrist FILE``; examples in ``docs/examples/``):

- a **timed track** (``.csv``): a time column ``t_ns`` (integer ns on the trial clock) or
  ``t_s`` (seconds), then ``T_cam_wrist_qx, _qy, _qz, _qw, _tx, _ty, _tz`` (the pose 7-vector
  of ``docs/conventions.md``, metres). Poses are interpolated to the frame times (slerp and
  linear); the track must cover every frame;
- a **fixed transform** (``.toml`` or ``.json``): ``T_cam_wrist = [[...], ...]`` (4x4), e.g. a
  camera on the wrist whose hand-eye calibration is known.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from vtbench import pose
from vtbench.config import read_toml
from vtbench.errors import VtbenchError
from vtbench.io.trial import int_column, pose_columns, read_csv_table, read_json, rigid_problem

WRIST_COLUMNS = tuple(pose_columns("T_cam_wrist"))
# no AprilTag on an in-hand object resolves from further away (a 5 cm tag is ~4 px at 10 m
# with a 640 px, 60 deg camera): a wrist further out is in other units
MAX_WRIST_DISTANCE_M = 10.0


def _check_distance(T_cam_wrist: NDArray[np.float64], path: Path) -> None:
    """Every translation of ``T_cam_wrist`` (M, 4, 4) within :data:`MAX_WRIST_DISTANCE_M`."""
    d = np.linalg.norm(T_cam_wrist[:, :3, 3], axis=1)
    if len(d) and float(d.max()) > MAX_WRIST_DISTANCE_M:
        k = int(np.argmax(d))
        where = "" if len(d) == 1 else f" (row {k + 2})"
        raise VtbenchError(f"the wrist is {d[k]:.4g} m from the camera{where}, more than {MAX_WRIST_DISTANCE_M:g} m:"
                           " translations must be in metres (millimetres x 0.001)", path)


@dataclass(frozen=True)
class ExternalWrist:
    """``T_cam_wrist`` known without a hand tag: a track (M poses at ``t_ns``) or one pose."""

    path: Path
    sha256: str
    t_ns: NDArray[np.int64] | None  # (M,) or None for a fixed transform
    T_cam_wrist: NDArray[np.float64]  # (M, 4, 4), or (1, 4, 4) for a fixed transform

    def at(self, frame_t_ns: NDArray[np.int64]) -> NDArray[np.float64]:
        """(F, 4, 4) ``T_cam_wrist`` at the frame times; a track must cover them all."""
        q = np.asarray(frame_t_ns, dtype=np.int64)
        if self.t_ns is None:
            return np.repeat(self.T_cam_wrist, len(q), axis=0)
        lo, hi = int(self.t_ns[0]), int(self.t_ns[-1])
        if len(q) and (q[0] < lo or q[-1] > hi):
            raise VtbenchError(
                f"wrist poses span t_ns {lo}..{hi} ({(hi - lo) / 1e9:.3f} s) but the frames span"
                f" {int(q[0])}..{int(q[-1])} ({(q[-1] - q[0]) / 1e9:.3f} s): the track must cover every frame,"
                " on the trial clock in integer nanoseconds (a t_s column for seconds)", self.path)
        return pose.interpolate(self.t_ns.astype(float), self.T_cam_wrist, q.astype(float))


def load_wrist(path: str | Path) -> ExternalWrist:
    """Read a wrist-pose track (``.csv``) or fixed transform (``.toml``/``.json``)."""
    path = Path(path)
    if not path.is_file():
        raise VtbenchError("wrist pose file not found", path)
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    suffix = path.suffix.lower()
    if suffix in (".toml", ".json"):
        d = read_toml(path) if suffix == ".toml" else read_json(path)
        if not isinstance(d, dict) or "T_cam_wrist" not in d:
            raise VtbenchError("a fixed wrist transform needs a 'T_cam_wrist' 4x4 matrix", path)
        try:
            T = np.asarray(d["T_cam_wrist"], dtype=float)
        except (TypeError, ValueError):
            raise VtbenchError(f"T_cam_wrist must be a 4x4 array of numbers, got {d['T_cam_wrist']!r}", path) from None
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise VtbenchError(f"T_cam_wrist must be a finite 4x4 matrix, got shape {T.shape}", path)
        why = rigid_problem(T, atol=1e-6)
        if why:
            raise VtbenchError(f"T_cam_wrist is not a rigid transform: {why}", path)
        _check_distance(T[None], path)
        return ExternalWrist(path, digest, None, T[None])
    if suffix != ".csv":
        raise VtbenchError(f"wrist poses must be a .csv track or a .toml/.json fixed transform, got {suffix!r}", path)
    header = path.read_text(encoding="utf-8-sig", errors="replace").splitlines()[:1]
    time_col = "t_s" if header and "t_s" in header[0].split(",") else "t_ns"
    tab = read_csv_table(path, (time_col, *WRIST_COLUMNS))
    try:
        vals = np.array([[float(v) for v in tab[c]] for c in WRIST_COLUMNS]).T.reshape(-1, 7)
        t = np.array([float(v) for v in tab[time_col]]) if time_col == "t_s" else None
    except ValueError as e:
        raise VtbenchError(f"wrist poses must be numbers: {e}", path) from None
    if len(vals) == 0:
        raise VtbenchError("the wrist pose track has no rows", path)
    if not (np.all(np.isfinite(vals)) and (t is None or np.all(np.isfinite(t)))):
        raise VtbenchError("the wrist pose track has NaN or infinite values", path)
    if t is not None and np.any(np.abs(t) > 9.2e9):
        raise VtbenchError(f"t_s has {t[np.argmax(np.abs(t))]!r}, beyond the int64 nanosecond range", path)
    # t_ns: integer nanoseconds, as in the trial (a float or an out-of-range value is refused)
    t_ns = np.round(t * 1e9).astype(np.int64) if t is not None else int_column(tab["t_ns"], "t_ns", path)
    if t is None:
        t = t_ns
    bad = np.flatnonzero(np.diff(t_ns) <= 0)
    if len(bad):
        raise VtbenchError(f"{time_col} must be strictly increasing: row {bad[0] + 2} is {t[bad[0] + 1]} after {t[bad[0]]}", path)
    qn = np.linalg.norm(vals[:, :4], axis=1)
    if np.any(np.abs(qn - 1.0) > 1e-3):
        k = int(np.argmax(np.abs(qn - 1.0)))
        raise VtbenchError(f"quaternion of row {k + 2} has norm {qn[k]:.4f}, not 1 (order qx,qy,qz,qw)", path)
    T_track = pose.from_vec7(vals)
    _check_distance(T_track, path)
    return ExternalWrist(path, digest, t_ns, T_track)
