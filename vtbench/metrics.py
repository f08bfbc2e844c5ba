"""Pose error metrics, with the BOP toolkit's definitions.

- rotation error ``e_R = arccos((trace(R_e R_g^T) - 1) / 2)`` (BOP ``re``), reported in degrees;
- translation error ``e_t = ||t_e - t_g||`` (BOP ``te``), metres;
- ADD: mean distance between model points under the two poses (Hinterstoisser et al.);
- ADD-S (ADI): mean distance from each estimated point to the closest ground-truth point;
- per-axis signed errors in the wrist frame for Fig.-5 style plots: ``t_e - t_g`` along x, y, z
  and the rotation vector of ``R_e R_g^T`` about x, y, z (see ``docs/conventions.md``).

Shapes: single poses (4, 4) or stacks (N, 4, 4); NaN poses give NaN errors.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from vtbench import pose

Array = NDArray[np.float64]


def rotation_error_rad(T_est: ArrayLike, T_gt: ArrayLike) -> Array:
    """BOP ``re``: angle of ``R_e R_g^T`` in radians; (…,) for (…, 4, 4) inputs."""
    T_est = np.asarray(T_est, dtype=float)
    T_gt = np.asarray(T_gt, dtype=float)
    R = T_est[..., :3, :3] @ np.swapaxes(T_gt[..., :3, :3], -1, -2)
    cos = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.arccos(np.clip(cos, -1.0, 1.0))


def rotation_error_deg(T_est: ArrayLike, T_gt: ArrayLike) -> Array:
    return np.degrees(rotation_error_rad(T_est, T_gt))


def translation_error(T_est: ArrayLike, T_gt: ArrayLike) -> Array:
    """BOP ``te``: ``||t_e - t_g||`` in metres."""
    T_est = np.asarray(T_est, dtype=float)
    T_gt = np.asarray(T_gt, dtype=float)
    return np.linalg.norm(T_est[..., :3, 3] - T_gt[..., :3, 3], axis=-1)


def add(T_est: ArrayLike, T_gt: ArrayLike, points: ArrayLike) -> Array:
    """ADD: mean ``||(R_e p + t_e) - (R_g p + t_g)||`` over model points (M, 3); metres."""
    single = np.ndim(T_est) == 2
    T_est = np.asarray(T_est, dtype=float).reshape(-1, 4, 4)
    T_gt = np.asarray(T_gt, dtype=float).reshape(-1, 4, 4)
    p = np.asarray(points, dtype=float)
    pe = np.einsum("nij,mj->nmi", T_est[:, :3, :3], p) + T_est[:, None, :3, 3]
    pg = np.einsum("nij,mj->nmi", T_gt[:, :3, :3], p) + T_gt[:, None, :3, 3]
    out = np.linalg.norm(pe - pg, axis=-1).mean(axis=1)
    return out[0] if single else out


def add_s(T_est: ArrayLike, T_gt: ArrayLike, points: ArrayLike) -> Array:
    """ADD-S (ADI): mean over estimated model points of the distance to the closest
    ground-truth model point; for symmetric objects. Metres, one value per pose pair."""
    T_est = np.asarray(T_est, dtype=float).reshape(-1, 4, 4)
    T_gt = np.asarray(T_gt, dtype=float).reshape(-1, 4, 4)
    p = np.asarray(points, dtype=float)
    out = np.full(len(T_est), np.nan)
    for i, (Te, Tg) in enumerate(zip(T_est, T_gt)):
        if not (np.all(np.isfinite(Te)) and np.all(np.isfinite(Tg))):
            continue
        pe = pose.apply(Te, p)
        pg = pose.apply(Tg, p)
        d, _ = cKDTree(pg).query(pe, k=1)
        out[i] = d.mean()
    return out


def per_axis_errors(T_est: ArrayLike, T_gt: ArrayLike) -> Array:
    """Signed per-axis errors (…, 6): ``[dx, dy, dz]`` metres and ``[rx, ry, rz]`` radians,
    the rotation vector of ``R_e R_g^T`` in the parent (wrist) frame."""
    return pose.boxminus(T_est, T_gt)


def nees(T_est: ArrayLike, cov: ArrayLike, T_gt: ArrayLike) -> Array:
    """Normalised estimation error squared ``e^T P^-1 e`` of the 6-D tangent error
    ``e = T_est [-] T_gt`` for covariances (…, 6, 6); NaN where the covariance is unusable.
    A consistent filter has mean NEES close to 6."""
    e = per_axis_errors(T_est, T_gt).reshape(-1, 6)
    P = np.asarray(cov, dtype=float).reshape(-1, 6, 6)
    out = np.full(len(e), np.nan)
    for i in range(len(e)):
        if np.all(np.isfinite(e[i])) and np.all(np.isfinite(P[i])):
            try:
                out[i] = float(e[i] @ np.linalg.solve(P[i], e[i]))
            except np.linalg.LinAlgError:
                pass
    return out
