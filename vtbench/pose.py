"""Rigid transforms: 4x4 matrices, 7-vectors ``[qx, qy, qz, qw, tx, ty, tz]`` (paper eq. 1).

All rotation maths goes through :class:`scipy.spatial.transform.Rotation` (scalar-last
quaternions, the order of eq. 1); for ONE pose, :func:`boxminus`, :func:`boxplus`, :func:`log6`
and :func:`exp6` run scipy's own algorithms written out in scalar maths (:func:`_rotvec_of`,
:func:`_matrix_of`: the same bits, 5 us instead of 60-170 us a call, which the trackers and
filters pay per frame and reading). Naming: ``T_a_b`` maps points in frame ``b`` to frame ``a``
(``p_a = T_a_b @ p_b``), so ``T_a_c = T_a_b @ T_b_c``. See ``docs/conventions.md``.
"""

from __future__ import annotations

import math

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


def _rotvec_of(R: Array) -> Array | None:
    """Rotation vector (3,) of ONE rotation matrix (3, 3) by the algorithm of scipy's
    ``Rotation.from_matrix(R).as_rotvec()`` (Markley's quaternion from the largest of the trace
    and the diagonal, normalised, w >= 0, the angle by atan2, its series below 1e-3 rad), in
    scalar maths: the same bits for a rotation matrix. None where scipy does more or refuses: a
    matrix whose rows are not orthonormal to 1e-12 (scipy orthogonalises it first), a reflection,
    or one that is not finite."""
    r00, r01, r02 = float(R[0, 0]), float(R[0, 1]), float(R[0, 2])
    r10, r11, r12 = float(R[1, 0]), float(R[1, 1]), float(R[1, 2])
    r20, r21, r22 = float(R[2, 0]), float(R[2, 1]), float(R[2, 2])
    gram = (r00 * r00 + r01 * r01 + r02 * r02 - 1.0, r10 * r10 + r11 * r11 + r12 * r12 - 1.0,
            r20 * r20 + r21 * r21 + r22 * r22 - 1.0, r00 * r10 + r01 * r11 + r02 * r12,
            r00 * r20 + r01 * r21 + r02 * r22, r10 * r20 + r11 * r21 + r12 * r22)  # R R^T - I
    det = r00 * (r11 * r22 - r12 * r21) - r01 * (r10 * r22 - r12 * r20) + r02 * (r10 * r21 - r11 * r20)
    if not (det > 0.0 and all(abs(g) < 1e-12 for g in gram)):
        return None
    tr = r00 + r11 + r22
    m = max(r00, r11, r22, tr)
    if m == tr:
        x, y, z, w = r21 - r12, r02 - r20, r10 - r01, 1.0 + tr
    elif m == r00:
        x, y, z, w = 1.0 - tr + 2.0 * r00, r10 + r01, r20 + r02, r21 - r12
    elif m == r11:
        x, y, z, w = r01 + r10, 1.0 - tr + 2.0 * r11, r21 + r12, r02 - r20
    else:
        x, y, z, w = r02 + r20, r12 + r21, 1.0 - tr + 2.0 * r22, r10 - r01
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    if w < 0:
        x, y, z, w = -x, -y, -z, -w
    a = 2.0 * math.atan2(math.sqrt(x * x + y * y + z * z), w)
    f = 2.0 + a * a / 12.0 + 7.0 * a**4 / 2880.0 if a <= 1e-3 else a / math.sin(a / 2.0)
    return np.array([f * x, f * y, f * z])


def _matrix_of(v: Array) -> Array:
    """Rotation matrix (3, 3) of ONE rotation vector (3,) [rad] by the algorithm of scipy's
    ``Rotation.from_rotvec(v).as_matrix()`` (the quaternion with the series of sin(a/2)/a below
    1e-3 rad), in scalar maths: the same bits; NaN in, NaN out."""
    vx, vy, vz = float(v[0]), float(v[1]), float(v[2])
    a = math.sqrt(vx * vx + vy * vy + vz * vz)
    s = 0.5 - a * a / 48.0 + a**4 / 3840.0 if a <= 1e-3 else math.sin(a / 2.0) / a
    x, y, z, w = s * vx, s * vy, s * vz, math.cos(a / 2.0)
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    return np.array([[x2 - y2 - z2 + w2, 2 * (xy - zw), 2 * (xz + yw)],
                     [2 * (xy + zw), -x2 + y2 - z2 + w2, 2 * (yz - xw)],
                     [2 * (xz - yw), 2 * (yz + xw), -x2 - y2 + z2 + w2]])


def _rotvec(R: Array) -> Array:
    """Rotation vectors (..., 3) of rotation matrices (..., 3, 3): one through :func:`_rotvec_of`."""
    rv = _rotvec_of(R) if R.shape == (3, 3) else None
    return Rotation.from_matrix(R).as_rotvec() if rv is None else rv


def log6(T: ArrayLike) -> Array:
    """Tangent 6-vector ``[tx, ty, tz, rx, ry, rz]`` of (4, 4) or (N, 4, 4): translation and
    rotation vector (rad). Decoupled (not the SE(3) log): translation stays in metres."""
    T = np.asarray(T, dtype=float)
    return np.concatenate([T[..., :3, 3], _rotvec(T[..., :3, :3])], axis=-1)


def exp6(xi: ArrayLike) -> Array:
    """Inverse of :func:`log6`: (6,) or (N, 6) ``[tx, ty, tz, rx, ry, rz]`` -> transforms."""
    xi = np.asarray(xi, dtype=float)
    T = np.zeros(xi.shape[:-1] + (4, 4))
    T[..., :3, :3] = _matrix_of(xi[3:6]) if xi.shape == (6,) else Rotation.from_rotvec(xi[..., 3:6]).as_matrix()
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
    return np.concatenate([T_a[..., :3, 3] - T_b[..., :3, 3], _rotvec(dR)], axis=-1)


def boxplus(T: ArrayLike, delta: ArrayLike) -> Array:
    """``T [+] delta``: translate by ``delta[:3]`` and rotate by ``exp(delta[3:])`` applied on the
    left (parent frame): ``R' = exp(w) R``, ``t' = t + dt``. Broadcasts over stacks."""
    T = np.asarray(T, dtype=float)
    delta = np.array(delta, dtype=float)  # a copy: scipy rejects read-only (broadcast) views
    out = np.array(np.broadcast_to(T, np.broadcast_shapes(T.shape, delta.shape[:-1] + (4, 4))))
    if delta.shape == (6,):
        dR = _matrix_of(delta[3:6])
    else:
        dR = Rotation.from_rotvec(delta[..., 3:6].reshape(-1, 3)).as_matrix().reshape(delta.shape[:-1] + (3, 3))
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
