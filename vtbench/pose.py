"""Rigid transforms: 4x4 matrices, 7-vectors ``[qx, qy, qz, qw, tx, ty, tz]`` (paper eq. 1).

All rotation maths goes through :class:`scipy.spatial.transform.Rotation` (scalar-last
quaternions, the order of eq. 1). Naming: ``T_a_b`` maps points in frame ``b`` to frame ``a``
(``p_a = T_a_b @ p_b``), so ``T_a_c = T_a_b @ T_b_c``. See ``docs/conventions.md``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation, Slerp

Array = NDArray[np.float64]


def make(R: ArrayLike | Rotation, t: ArrayLike) -> Array:
    """4x4 transform from a rotation (3x3 matrix or ``Rotation``) and a translation (3,)."""
    T = np.eye(4)
    T[:3, :3] = R.as_matrix() if isinstance(R, Rotation) else np.asarray(R, dtype=float)
    T[:3, 3] = np.asarray(t, dtype=float)
    return T


def invert(T: ArrayLike) -> Array:
    """Inverse of one (4, 4) or a stack (N, 4, 4) of rigid transforms."""
    T = np.asarray(T, dtype=float)
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    Rt = np.swapaxes(R, -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def compose(*Ts: ArrayLike) -> Array:
    """Product ``T1 @ T2 @ ...`` of transforms; broadcasts over leading stack dimensions."""
    out = np.asarray(Ts[0], dtype=float)
    for T in Ts[1:]:
        out = out @ np.asarray(T, dtype=float)
    return out


def apply(T: ArrayLike, points: ArrayLike) -> Array:
    """Transform points (N, 3) by one transform (4, 4); returns (N, 3)."""
    T = np.asarray(T, dtype=float)
    p = np.asarray(points, dtype=float)
    return p @ T[:3, :3].T + T[:3, 3]


def to_vec7(T: ArrayLike) -> Array:
    """(4, 4) or (N, 4, 4) -> (7,) or (N, 7) as ``[qx, qy, qz, qw, tx, ty, tz]``, ``qw >= 0``."""
    T = np.asarray(T, dtype=float)
    q = Rotation.from_matrix(T[..., :3, :3]).as_quat()
    q = np.where(q[..., 3:4] < 0, -q, q)
    return np.concatenate([q, T[..., :3, 3]], axis=-1)


def from_vec7(x: ArrayLike) -> Array:
    """(7,) or (N, 7) ``[qx, qy, qz, qw, tx, ty, tz]`` -> (4, 4) or (N, 4, 4); q is normalised."""
    x = np.asarray(x, dtype=float)
    R = Rotation.from_quat(x[..., :4]).as_matrix()
    T = np.zeros(x.shape[:-1] + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = x[..., 4:7]
    T[..., 3, 3] = 1.0
    return T


def from_rotvec(rotvec: ArrayLike, t: ArrayLike) -> Array:
    """Transform from an axis-angle vector (3,) [rad] and a translation (3,) [m]."""
    return make(Rotation.from_rotvec(np.asarray(rotvec, dtype=float)), t)


def log6(T: ArrayLike) -> Array:
    """Tangent 6-vector ``[tx, ty, tz, rx, ry, rz]`` of (4, 4) or (N, 4, 4): translation and
    rotation vector (rad). Decoupled (not the SE(3) log): translation stays in metres."""
    T = np.asarray(T, dtype=float)
    rv = Rotation.from_matrix(T[..., :3, :3]).as_rotvec()
    return np.concatenate([T[..., :3, 3], rv], axis=-1)


def exp6(xi: ArrayLike) -> Array:
    """Inverse of :func:`log6`: (6,) or (N, 6) ``[tx, ty, tz, rx, ry, rz]`` -> transforms."""
    xi = np.asarray(xi, dtype=float)
    T = np.zeros(xi.shape[:-1] + (4, 4))
    T[..., :3, :3] = Rotation.from_rotvec(xi[..., 3:6]).as_matrix()
    T[..., :3, 3] = xi[..., :3]
    T[..., 3, 3] = 1.0
    return T


def boxminus(T_a: ArrayLike, T_b: ArrayLike) -> Array:
    """Difference ``T_a [-] T_b`` as a 6-vector ``[dt (3), drotvec (3)]`` with
    ``dt = t_a - t_b`` and ``drotvec = log(R_a R_b^T)`` (rotation in the parent frame).
    Inverse of :func:`boxplus`. Broadcasts over stacks."""
    T_a = np.asarray(T_a, dtype=float)
    T_b = np.asarray(T_b, dtype=float)
    dR = T_a[..., :3, :3] @ np.swapaxes(T_b[..., :3, :3], -1, -2)
    return np.concatenate(
        [T_a[..., :3, 3] - T_b[..., :3, 3], Rotation.from_matrix(dR).as_rotvec()], axis=-1
    )


def boxplus(T: ArrayLike, delta: ArrayLike) -> Array:
    """``T [+] delta``: translate by ``delta[:3]`` and rotate by ``exp(delta[3:])`` applied on the
    left (parent frame): ``R' = exp(w) R``, ``t' = t + dt``. Broadcasts over stacks."""
    T = np.asarray(T, dtype=float)
    delta = np.array(delta, dtype=float)  # a copy: scipy rejects read-only (broadcast) views
    out = np.array(np.broadcast_to(T, np.broadcast_shapes(T.shape, delta.shape[:-1] + (4, 4))))
    dR = Rotation.from_rotvec(delta[..., 3:6].reshape(-1, 3)).as_matrix()
    dR = dR.reshape(delta.shape[:-1] + (3, 3))
    out[..., :3, :3] = dR @ out[..., :3, :3]
    out[..., :3, 3] = out[..., :3, 3] + delta[..., :3]
    return out


def frame_motion_jacobian(t: ArrayLike) -> Array:
    """``H`` (N, 6, 6): how a small rigid motion ``beta = [v, w]`` of the parent frame (``x -> x
    + w x x + v``) moves poses at positions ``t`` (N, 3) in the tangent of :func:`boxplus`:
    ``delta = H beta = [v - [t]x w; w]``."""
    t = np.asarray(t, float).reshape(-1, 3)
    H = np.zeros((len(t), 6, 6))
    H[:, :3, :3] = np.eye(3)
    H[:, 3:, 3:] = np.eye(3)
    tx = np.zeros((len(t), 3, 3))
    tx[:, 0, 1], tx[:, 0, 2], tx[:, 1, 2] = -t[:, 2], t[:, 1], -t[:, 0]
    tx[:, 1, 0], tx[:, 2, 0], tx[:, 2, 1] = t[:, 2], -t[:, 1], t[:, 0]
    H[:, :3, 3:] = -tx
    return H


def interpolate(times: ArrayLike, Ts: ArrayLike, query: ArrayLike) -> Array:
    """Interpolate poses (N, 4, 4) known at increasing ``times`` (N,) at ``query`` (M,):
    slerp for rotation, linear for translation. Queries outside the range are clamped."""
    times = np.asarray(times, dtype=float)
    Ts = np.asarray(Ts, dtype=float)
    q = np.clip(np.asarray(query, dtype=float), times[0], times[-1])
    if len(times) == 1:
        return np.repeat(Ts[:1], len(q), axis=0)
    slerp = Slerp(times, Rotation.from_matrix(Ts[:, :3, :3]))
    out = np.zeros((len(q), 4, 4))
    out[:, :3, :3] = slerp(q).as_matrix()
    for k in range(3):
        out[:, k, 3] = np.interp(q, times, Ts[:, k, 3])
    out[:, 3, 3] = 1.0
    return out


def average(Ts: ArrayLike, weights: ArrayLike | None = None) -> Array:
    """Weighted mean pose of (N, 4, 4): arithmetic mean of translations and the
    eigenvector quaternion mean of Markley et al. (scipy ``Rotation.mean``)."""
    Ts = np.asarray(Ts, dtype=float)
    w = None if weights is None else np.asarray(weights, dtype=float)
    R = Rotation.from_matrix(Ts[:, :3, :3]).mean(weights=w)
    t = np.average(Ts[:, :3, 3], axis=0, weights=w)
    return make(R, t)


def quat_average(q: ArrayLike, weights: ArrayLike | None = None) -> Array:
    """Weighted mean of unit quaternions (N, 4) ``[qx, qy, qz, qw]``; sign-invariant. -> (4,)"""
    r = Rotation.from_quat(np.asarray(q, dtype=float)).mean(
        weights=None if weights is None else np.asarray(weights, dtype=float)
    )
    out = r.as_quat()
    return -out if out[3] < 0 else out
