"""The particle filter's compiled inner loops (numba): the grid SDF lookup and the assembly of
the log-likelihood (eqs. 2-5 and the penalties) from the signed distances.

:func:`lookup`: one pass per (particle, point): transform the wrist-frame point into the
particle's grid-index coordinates, clamp to the grid, gather the cell's 8 corner values (one
32-byte record), lerp, and for the requested points the normalised gradient of the interpolant.
No temporaries: the numpy version of the same lookup made 8 passes over (N, P) arrays and ran
at 60 ns a point; this one at 24 ns (``vtbench bench --only pf``, ``docs/tactile.md``).

:func:`assemble_log_likelihood`: the sums of eqs. 2-4 over the sensors, the floating penalty
and the per-box collision penalty in one pass over the distances (numpy took 8 passes, with
scipy's ``log_ndtr`` and a ``maximum.reduceat``).

Imported only when first needed (numba compiles on first use and caches the machine code next
to this file, or in ``NUMBA_CACHE_DIR``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray


@njit(cache=True, nogil=True, error_model="numpy")
def lookup(A: NDArray[np.float64], off: NDArray[np.float64], pts: NDArray[np.float64],
           v8: NDArray[np.float32], strides: NDArray[np.int64], top: NDArray[np.float64],
           resolution: float, slot: NDArray[np.int64], d: NDArray[np.float64],
           nrm: NDArray[np.float64]) -> None:  # pragma: no cover (compiled)
    """Signed distances and normals of every point at every pose, written into ``d``, ``nrm``.

    A (N, 3, 3) rows of R_n^T / resolution; off (N, 3) (R_n^T t_n + origin) / resolution, so
    that the grid-index coordinates of point p at pose n are u = A_n p - off_n; pts (P, 3);
    v8 (cells, 8) float32 corner values (corner k = 4 bx + 2 by + bz); strides (3,) cell
    strides; top (3,) last node index per axis; slot (P,) the point's row in ``nrm`` or -1.
    Out (point-major, the caller transposes): d (P, N) [m]; nrm (G, N, 3) outward unit normals.
    Outside the grid the distance to the grid's box is added and the normal points away from
    the box. A NaN coordinate gives a NaN distance."""
    N = A.shape[0]
    P = pts.shape[0]
    tx, ty, tz = top[0], top[1], top[2]
    sx, sy = strides[0], strides[1]
    for p in range(P):  # point-major: one point's particles fall in neighbouring cells (cache)
        px, py, pz = pts[p, 0], pts[p, 1], pts[p, 2]
        g = slot[p]
        for n in range(N):
            x = A[n, 0, 0] * px + A[n, 0, 1] * py + A[n, 0, 2] * pz - off[n, 0]
            y = A[n, 1, 0] * px + A[n, 1, 1] * py + A[n, 1, 2] * pz - off[n, 1]
            z = A[n, 2, 0] * px + A[n, 2, 1] * py + A[n, 2, 2] * pz - off[n, 2]
            x, ox = _clamp(x, tx)  # (ox, oy, oz): how far outside the grid's box, in cells
            y, oy = _clamp(y, ty)
            z, oz = _clamp(z, tz)
            ix = min(int(x), int(tx) - 1)
            iy = min(int(y), int(ty) - 1)
            iz = min(int(z), int(tz) - 1)
            fx, fy, fz = x - ix, y - iy, z - iz
            c = ix * sx + iy * sy + iz
            v0, v1, v2, v3 = np.float64(v8[c, 0]), np.float64(v8[c, 1]), np.float64(v8[c, 2]), np.float64(v8[c, 3])
            v4, v5, v6, v7 = np.float64(v8[c, 4]), np.float64(v8[c, 5]), np.float64(v8[c, 6]), np.float64(v8[c, 7])
            e00 = v0 + (v4 - v0) * fx  # along x: (y, z) = 00, 01, 10, 11
            e01 = v1 + (v5 - v1) * fx
            e10 = v2 + (v6 - v2) * fx
            e11 = v3 + (v7 - v3) * fx
            b0 = e00 + (e10 - e00) * fy  # along y: z = 0, 1
            b1 = e01 + (e11 - e01) * fy
            out = math.sqrt(ox * ox + oy * oy + oz * oz)
            d[p, n] = b0 + (b1 - b0) * fz + out * resolution
            if g < 0:
                continue
            if not out == 0.0:  # outside (or NaN)
                gx, gy, gz = ox, oy, oz
            else:  # gradient of the trilinear interpolant (times the resolution)
                gx = _bilerp(v4 - v0, v5 - v1, v6 - v2, v7 - v3, fy, fz)
                gy = _bilerp(v2 - v0, v3 - v1, v6 - v4, v7 - v5, fx, fz)
                gz = _bilerp(v1 - v0, v3 - v2, v5 - v4, v7 - v6, fx, fy)
            s = math.sqrt(gx * gx + gy * gy + gz * gz)
            s = 1.0 / max(s, 1e-12)
            nrm[g, n, 0] = gx * s
            nrm[g, n, 1] = gy * s
            nrm[g, n, 2] = gz * s


@njit(cache=True, inline="always")
def _clamp(v: float, top: float) -> tuple[float, float]:  # pragma: no cover (compiled)
    """``v`` clamped to [0, top] and how far it was outside. Written so that NaN takes the
    lower branch: a NaN offset (so a NaN distance), never an index outside the table."""
    if v >= 0.0:
        if v > top:
            return top, v - top
        return v, 0.0
    return 0.0, v


@njit(cache=True, inline="always")
def _bilerp(e00: float, e01: float, e10: float, e11: float, s: float, t: float) -> float:  # pragma: no cover
    """Bilinear interpolation of e over (s, t) bits 00, 01, 10, 11."""
    lo = e00 + (e01 - e00) * t
    hi = e10 + (e11 - e10) * t
    return lo + (hi - lo) * s


_SQRT1_2 = 0.7071067811865476
_LOG_SQRT_2PI = 0.9189385332046728


@njit(cache=True, nogil=True)
def log_ndtr(z: float) -> float:  # pragma: no cover (compiled)
    """log of the standard normal CDF, accurate in both tails (as ``scipy.special.log_ndtr``)."""
    if z > 0.0:
        return math.log1p(-0.5 * math.erfc(z * _SQRT1_2))
    if z > -20.0:
        return math.log(0.5 * math.erfc(-z * _SQRT1_2))
    # asymptotic series of the Mills ratio: Phi(z) = phi(z) / -z (1 - 1/z^2 + 3/z^4 - ...)
    r = 1.0 / (z * z)
    series = 1.0 - r * (1.0 - 3.0 * r * (1.0 - 5.0 * r * (1.0 - 7.0 * r * (1.0 - 9.0 * r))))
    return -0.5 * z * z - _LOG_SQRT_2PI - math.log(-z) + math.log(series)


@njit(cache=True, nogil=True)
def assemble_log_likelihood(dT: NDArray[np.float64], M: int, K: int, nobjT: NDArray[np.float64],
                            R: NDArray[np.float64], n_wrist: NDArray[np.float64], rad: NDArray[np.float64],
                            box: NDArray[np.int64], n_boxes: int, sigma_nc: float, sigma_c: float,
                            sigma_a: float, float_tolerance: float, float_log_penalty: float,
                            sigma_collision: float, ll: NDArray[np.float64]) -> None:  # pragma: no cover
    """Add to ``ll`` (N,) the log-likelihood terms of one measurement.

    dT (P, N) signed distances, point-major, rows: M free sensors (eq. 2), K contacts (eq. 3),
    then S collision spheres; nobjT (K, N, 3) the object's outward normals at the contacts
    (object frame); R (N, 3, 3) the particles' rotations; n_wrist (K, 3) the sensors' outward
    normals (wrist frame); rad (S,) sphere radii, box (S,) their box in 0..n_boxes-1.
    Eq. 4's angle is between the object's inward normal and the sensor normal rotated into the
    particle's object frame, R_i^T n. A particle with contacts whose nearest sensor is farther
    than ``float_tolerance`` floats; per box the deepest sphere gives the penetration depth,
    0.5 (depth / sigma_collision)^2 per box."""
    N = ll.shape[0]
    S = dT.shape[0] - M - K
    dmin = np.full(N, np.inf)
    for p in range(M):  # eq. 2
        for i in range(N):
            d = dT[p, i]
            ll[i] += log_ndtr(d / sigma_nc)
            if d < dmin[i]:
                dmin[i] = d
    for k in range(K):
        wx, wy, wz = n_wrist[k, 0], n_wrist[k, 1], n_wrist[k, 2]
        for i in range(N):
            d = dT[M + k, i]
            z = d / sigma_c
            ll[i] -= 0.5 * z * z  # eq. 3
            if d < dmin[i]:
                dmin[i] = d
            # R_i^T n (the sensor normal in the object frame) dotted with the inward normal
            sx = R[i, 0, 0] * wx + R[i, 1, 0] * wy + R[i, 2, 0] * wz
            sy = R[i, 0, 1] * wx + R[i, 1, 1] * wy + R[i, 2, 1] * wz
            sz = R[i, 0, 2] * wx + R[i, 1, 2] * wy + R[i, 2, 2] * wz
            c = -(nobjT[k, i, 0] * sx + nobjT[k, i, 1] * sy + nobjT[k, i, 2] * sz)
            a = math.acos(min(1.0, max(-1.0, c))) / sigma_a
            ll[i] -= 0.5 * a * a  # eq. 4
    if K > 0:
        for i in range(N):
            if dmin[i] > float_tolerance:
                ll[i] -= float_log_penalty
    if S > 0:
        depth = np.zeros((n_boxes, N))  # box-major: the inner loops run along contiguous rows
        for s in range(S):
            b = box[s]
            r = rad[s]
            for i in range(N):
                pen = r - dT[M + K + s, i]
                if pen > depth[b, i]:
                    depth[b, i] = pen
        acc = np.zeros(N)
        for b in range(n_boxes):
            for i in range(N):
                z = depth[b, i] / sigma_collision
                acc[i] += z * z
        for i in range(N):
            ll[i] -= 0.5 * acc[i]
