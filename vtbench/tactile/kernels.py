"""The particle filter's compiled inner loops (numba): the grid SDF lookup and the assembly of
the log-likelihood (eqs. 2-5 and the penalties) from the signed distances.

:func:`lookup`: one pass per (particle, point): transform the wrist-frame point into the
particle's grid-index coordinates, clamp to the grid, gather the cell's 8 corner values from
the float32 node table, lerp, and for the requested points the normalised gradient of the
interpolant. No temporaries: the numpy version of the same lookup made 8 passes over (N, P)
arrays and ran at 60 ns a point; :func:`grid_log_likelihood`, the lookup with the likelihood
terms, at about 11 ns (``vtbench bench --only pf``, ``docs/tactile.md``).

:func:`assemble_log_likelihood`: the sums of eqs. 2-4 over the sensors, the floating penalty
and the per-box collision penalty in one pass over the distances (numpy took 8 passes, with
scipy's ``log_ndtr`` and a ``maximum.reduceat``).

Imported only when first needed (numba compiles on first use and caches the machine code next
to this file, or in ``NUMBA_CACHE_DIR``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, uint64
from numpy.typing import NDArray

#: particles per block: a block's frames and work buffers (about 40 kB) stay in L1 while every
#: query point is looked up in it
CHUNK = 128
#: LLVM may fuse multiply-adds and ignore the sign of zero, nothing else (NaN stays NaN)
_FAST = {"contract", "nsz"}
# Work buffers are flat, row k of a block at offset k * CHUNK, and indexed by unsigned
# integers: one base pointer and constant offsets (no register spills, no negative-index
# wrap-around test), so that LLVM vectorises the loops over the particles of a block.
_FX, _FY, _FZ, _OX, _OY, _OZ, _OL = (k * CHUNK for k in range(7))  # rows of the fractions buffer


@njit(cache=True, nogil=True, error_model="numpy")
def lookup(F: NDArray[np.float64], pts: NDArray[np.float64], vals: NDArray[np.float32],
           strides: NDArray[np.int64], top: NDArray[np.float64], resolution: float, slot: NDArray[np.int64],
           d: NDArray[np.float64], nrm: NDArray[np.float64]) -> None:  # pragma: no cover (compiled)
    """Signed distances and normals of every point at every pose, written into ``d``, ``nrm``.

    F (12, N) the poses as grid-index frames (:meth:`GridSDF.index_frames`): rows 0-8 R_n^T /
    resolution (row-major), rows 9-11 (R_n^T t_n + origin) / resolution, so that the grid-index
    coordinates of point p at pose n are u = A_n p - off_n; pts (P, 3); vals (nodes,) float32
    node values, C order; strides (3,) node strides; top (3,) last node index per axis; slot
    (P,) the point's row in ``nrm`` or -1.
    Out (point-major, the caller transposes): d (P, N) [m]; nrm (G, N, 3) outward unit normals.
    Outside the grid the distance to the grid's box is added and the normal points away from
    the box. A NaN coordinate gives a NaN distance."""
    N = F.shape[1]
    Fb, ci, fr, V, out, nb = _workspace()
    for n0 in range(0, N, CHUNK):
        m = min(CHUNK, N - n0)
        _block_frames(F, n0, m, Fb)
        for p in range(pts.shape[0]):
            _block_distances(Fb, m, pts[p, 0], pts[p, 1], pts[p, 2], vals, strides, top, resolution, ci, fr, V, out)
            d[p, n0:n0 + m] = out[:m]
            g = slot[p]
            if g >= 0:
                _block_normals(m, V, fr, nb)
                for j in range(m):
                    nrm[g, n0 + j, 0], nrm[g, n0 + j, 1], nrm[g, n0 + j, 2] = nb[j], nb[CHUNK + j], nb[2 * CHUNK + j]


@njit(cache=True)
def _workspace() -> tuple:  # pragma: no cover (compiled)
    """Flat work buffers of one block: the block's frames (12 CHUNK), first-corner index
    (CHUNK,) as floats, fractions and outside offsets (7 CHUNK), corner values (8 CHUNK), distances
    (CHUNK,), normals (3 CHUNK)."""
    return (np.empty(12 * CHUNK), np.empty(CHUNK), np.empty(7 * CHUNK), np.empty(8 * CHUNK),
            np.empty(CHUNK), np.empty(3 * CHUNK))


@njit(cache=True, nogil=True)
def _block_frames(F: NDArray[np.float64], n0: int, m: int, Fb: NDArray[np.float64]) -> None:  # pragma: no cover
    """Columns n0 .. n0 + m - 1 of F (12, N) into the flat block buffer Fb (row r at r CHUNK)."""
    for r in range(12):
        for j in range(m):
            Fb[r * CHUNK + j] = F[r, n0 + j]


@njit(cache=True, nogil=True, error_model="numpy")
def _block_distances(Fb: NDArray[np.float64], m: int, px: float, py: float, pz: float,
                     vals: NDArray[np.float32], strides: NDArray[np.int64], top: NDArray[np.float64],
                     resolution: float, ci: NDArray[np.float64], fr: NDArray[np.float64], V: NDArray[np.float64],
                     out: NDArray[np.float64]) -> None:  # pragma: no cover (compiled)
    """Trilinear signed distances of wrist point (px, py, pz) at the block's m poses (Fb) into
    ``out[:m]``, keeping each cell (``ci``, ``V``: corner k = 4 bx + 2 by + bz at row k) and
    the fractions and outside offsets (``fr``) for :func:`_block_normals`. Three loops: the
    transform and the lerp run on SIMD lanes; the gather between them is scalar (LLVM does not
    emit gathers for this CPU family)."""
    _block_cells(Fb, m, px, py, pz, top[0], top[1], top[2], strides[0], strides[1], ci, fr)
    _block_gather(vals, m, ci, strides[0], strides[1], V)
    _block_lerp(m, V, fr, resolution, out)


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def _block_cells(Fb: NDArray[np.float64], m: int, px: float, py: float, pz: float, tx: float, ty: float, tz: float,
                 sx: int, sy: int, ci: NDArray[np.float64], fr: NDArray[np.float64]) -> None:  # pragma: no cover
    """Grid-index coordinates, clamped to the grid (NaN to 0: an index inside the table): the
    cell's first node (a float, exact below 2^53: AVX2 has no packed float64 -> int64
    conversion, so three per point stayed scalar; the gather converts once), the fractions (fr
    rows 0-2) and how far outside the box (rows 3-5, in cells; row 6 its length, NaN for a NaN
    coordinate). (tx, ty, tz) the last node index per axis, (sx, sy) the node strides of x and y."""
    C = CHUNK
    sxf, syf = float(sx), float(sy)
    for jj in range(m):
        j = uint64(jj)
        x = Fb[j] * px + Fb[C + j] * py + Fb[2 * C + j] * pz - Fb[9 * C + j]
        y = Fb[3 * C + j] * px + Fb[4 * C + j] * py + Fb[5 * C + j] * pz - Fb[10 * C + j]
        z = Fb[6 * C + j] * px + Fb[7 * C + j] * py + Fb[8 * C + j] * pz - Fb[11 * C + j]
        xc = min(x if x >= 0.0 else 0.0, tx)
        yc = min(y if y >= 0.0 else 0.0, ty)
        zc = min(z if z >= 0.0 else 0.0, tz)
        bx = np.floor(min(xc, tx - 1.0))
        by = np.floor(min(yc, ty - 1.0))
        bz = np.floor(min(zc, tz - 1.0))
        ci[j] = bx * sxf + by * syf + bz
        ox, oy, oz = x - xc, y - yc, z - zc
        fr[_FX + j], fr[_FY + j], fr[_FZ + j] = xc - bx, yc - by, zc - bz
        fr[_OX + j], fr[_OY + j], fr[_OZ + j] = ox, oy, oz
        fr[_OL + j] = math.sqrt(ox * ox + oy * oy + oz * oz)


@njit(cache=True, nogil=True, error_model="numpy")
def _block_gather(vals: NDArray[np.float32], m: int, ci: NDArray[np.float64], sx: int, sy: int,
                  V: NDArray[np.float64]) -> None:  # pragma: no cover (compiled)
    """The 8 corner values of each cell from the node table (4 bytes a node: the nodes around
    one point's particles stay in cache, which a table of 32-byte per-cell records did not)."""
    C = CHUNK
    for jj in range(m):
        j = uint64(jj)
        c = uint64(ci[j])
        c1 = c + uint64(sx)
        cy, c1y = c + uint64(sy), c1 + uint64(sy)
        V[j], V[C + j], V[2 * C + j], V[3 * C + j] = vals[c], vals[c + 1], vals[cy], vals[cy + 1]
        V[4 * C + j], V[5 * C + j], V[6 * C + j], V[7 * C + j] = vals[c1], vals[c1 + 1], vals[c1y], vals[c1y + 1]


@njit(cache=True, nogil=True, error_model="numpy", fastmath=_FAST)
def _block_lerp(m: int, V: NDArray[np.float64], fr: NDArray[np.float64], resolution: float,
                out: NDArray[np.float64]) -> None:  # pragma: no cover (compiled)
    """Trilinear interpolation plus the distance outside the grid's box."""
    C = CHUNK
    for jj in range(m):
        j = uint64(jj)
        fx, fy, fz = fr[_FX + j], fr[_FY + j], fr[_FZ + j]
        e00 = V[j] + (V[4 * C + j] - V[j]) * fx  # along x: (y, z) = 00, 01, 10, 11
        e01 = V[C + j] + (V[5 * C + j] - V[C + j]) * fx
        e10 = V[2 * C + j] + (V[6 * C + j] - V[2 * C + j]) * fx
        e11 = V[3 * C + j] + (V[7 * C + j] - V[3 * C + j]) * fx
        b0 = e00 + (e10 - e00) * fy  # along y: z = 0, 1
        b1 = e01 + (e11 - e01) * fy
        out[j] = b0 + (b1 - b0) * fz + fr[_OL + j] * resolution


@njit(cache=True, nogil=True)
def _block_normals(m: int, V: NDArray[np.float64], fr: NDArray[np.float64],
                   nb: NDArray[np.float64]) -> None:  # pragma: no cover (compiled)
    """Outward unit normals (rows 0-2 of nb) of the block's cells: the normalised gradient of
    the trilinear interpolant, or away from the grid's box outside it (NaN stays NaN)."""
    C = CHUNK
    for jj in range(m):
        j = uint64(jj)
        ox, oy, oz = fr[_OX + j], fr[_OY + j], fr[_OZ + j]
        v0, v1, v2, v3 = V[j], V[C + j], V[2 * C + j], V[3 * C + j]
        v4, v5, v6, v7 = V[4 * C + j], V[5 * C + j], V[6 * C + j], V[7 * C + j]
        if not fr[_OL + j] == 0.0:  # outside (or NaN)
            gx, gy, gz = ox, oy, oz
        else:  # gradient of the trilinear interpolant (times the resolution)
            fx, fy, fz = fr[_FX + j], fr[_FY + j], fr[_FZ + j]
            gx = _bilerp(v4 - v0, v5 - v1, v6 - v2, v7 - v3, fy, fz)
            gy = _bilerp(v2 - v0, v3 - v1, v6 - v4, v7 - v5, fx, fz)
            gz = _bilerp(v1 - v0, v3 - v2, v5 - v4, v7 - v6, fx, fy)
        s = math.sqrt(gx * gx + gy * gy + gz * gz)
        s = 1.0 / max(s, 1e-12)
        nb[j], nb[C + j], nb[2 * C + j] = gx * s, gy * s, gz * s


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


#: eq. 2's table: log Phi on [-20, 8] in steps of 1/64, one cubic per step
_EQ2_LO, _EQ2_HI, _EQ2_PER_UNIT = -20.0, 8.0, 64


def log_ndtr_cubics(lo: float = _EQ2_LO, hi: float = _EQ2_HI, per_unit: int = _EQ2_PER_UNIT) -> NDArray[np.float64]:
    """Piecewise cubic Hermite interpolant of log Phi on [lo, hi], ``per_unit`` pieces per unit
    of z: (pieces, 4) coefficients of c0 + c1 s + c2 s^2 + c3 s^3, s in [0, 1) the position in
    the piece. The nodes take the values of :func:`log_ndtr` and its derivative
    phi / Phi = exp(log phi - log Phi). At 64 per unit the largest error against
    ``scipy.special.log_ndtr`` is 3e-11 (absolute: a log weight is a sum of such terms; near z =
    8 the relative error is larger, on values under 1e-15)."""
    h = 1.0 / per_unit
    z = lo + h * np.arange(int(round((hi - lo) * per_unit)) + 1)
    f = np.array([log_ndtr.py_func(float(x)) for x in z])  # the same formula, uncompiled
    d = h * np.exp(-0.5 * z * z - _LOG_SQRT_2PI - f)  # h dlogPhi/dz
    f0, f1, d0, d1 = f[:-1], f[1:], d[:-1], d[1:]
    c = np.ascontiguousarray(np.stack([f0, d0, 3 * (f1 - f0) - 2 * d0 - d1, 2 * (f0 - f1) + d0 + d1], axis=1))
    c.setflags(write=False)
    return c


#: read-only; numba compiles it into the kernels as a constant
_EQ2_CUBICS = log_ndtr_cubics()


@njit(cache=True, inline="always")
def _log_p_free(d: float, sigma_nc: float) -> float:  # pragma: no cover (compiled)
    """Eq. 2 in log space from :data:`_EQ2_CUBICS` (within 3e-11 of the exact value; the
    exact erfc and log1p cost 40 % of the likelihood pass at 29 ns a term, the table 4 ns).
    Beyond 8 sigma_nc outside the term is > -6.2e-16, under half an ulp of any log weight it is
    added to: 0. Below -20 the exact :func:`log_ndtr`."""
    z = d / sigma_nc
    if z > _EQ2_HI:
        return 0.0
    if not z >= _EQ2_LO:  # (and NaN)
        return log_ndtr(z)
    u = (z - _EQ2_LO) * _EQ2_PER_UNIT
    i = min(int(u), _EQ2_CUBICS.shape[0] - 1)
    s = u - i
    c = _EQ2_CUBICS
    return c[i, 0] + s * (c[i, 1] + s * (c[i, 2] + s * c[i, 3]))


# asin(x) = x + x R(x^2) on [0, 0.5], R = P / Q a rational minimax fit: the coefficients of
# fdlibm's e_asin.c (Sun Microsystems, 1993)
_ASIN_P = (1.66666666666666657415e-01, -3.25565818622400915405e-01, 2.01212532134862925881e-01,
           -4.00555345006794114027e-02, 7.91534994289814532176e-04, 3.47933107596021167570e-05)
_ASIN_Q = (-2.40339491173441421878e+00, 2.02094576023350569471e+00, -6.88283971605453293030e-01,
           7.70381505559019352791e-02)


@njit(cache=True, inline="always")
def acos(x: float) -> float:  # pragma: no cover (compiled)
    """arccos of x in [-1, 1], within 5e-16 of ``math.acos``, in arithmetic that LLVM
    vectorises (libm's acos is a scalar call: 16 ns, 15 % of the likelihood pass). For |x| >
    0.5, acos |x| = 2 asin(sqrt((1 - |x|) / 2)), else pi / 2 - asin |x|; acos(-x) = pi - acos x."""
    y = abs(x)
    big = y > 0.5
    z = 0.5 * (1.0 - y) if big else y * y
    s = math.sqrt(z) if big else y
    P = z * (_ASIN_P[0] + z * (_ASIN_P[1] + z * (_ASIN_P[2] + z * (_ASIN_P[3] + z * (_ASIN_P[4] + z * _ASIN_P[5])))))
    Q = 1.0 + z * (_ASIN_Q[0] + z * (_ASIN_Q[1] + z * (_ASIN_Q[2] + z * _ASIN_Q[3])))
    a = s + s * (P / Q)  # asin(s)
    r = 2.0 * a if big else 0.5 * math.pi - a
    return math.pi - r if x < 0.0 else r


@njit(cache=True, inline="always")
def _log_p_contact(d: float, sx: float, sy: float, sz: float, nx: float, ny: float, nz: float, sigma_c: float,
                   sigma_a: float) -> float:  # pragma: no cover (compiled)
    """Eqs. 3 + 4 in log space: distance d, the sensor normal (sx, sy, sz) rotated into the
    particle's object frame (R_i^T n), the object's outward normal (nx, ny, nz) there. Eq. 4's
    angle is between the object's inward normal and the sensor normal."""
    z = d / sigma_c
    c = -(nx * sx + ny * sy + nz * sz)
    a = acos(min(1.0, max(-1.0, c))) / sigma_a
    return -0.5 * z * z - 0.5 * a * a  # eq. 3, eq. 4


@njit(cache=True)
def _add_penalties(ll: NDArray[np.float64], dmin: NDArray[np.float64], K: int, depth: NDArray[np.float64],
                   float_tolerance: float, float_log_penalty: float,
                   sigma_collision: float) -> None:  # pragma: no cover (compiled)
    """The paper's idea 2: the floating penalty where contacts are read and the nearest sensor
    is farther than ``float_tolerance``, and 0.5 (depth / sigma_collision)^2 per box (depth
    (B, N) the deepest sphere's penetration)."""
    N = ll.shape[0]
    if K > 0:
        for i in range(N):
            if dmin[i] > float_tolerance:
                ll[i] -= float_log_penalty
    if depth.shape[0] > 0:
        acc = np.zeros(N)
        for b in range(depth.shape[0]):
            for i in range(N):
                z = depth[b, i] / sigma_collision
                acc[i] += z * z
        for i in range(N):
            ll[i] -= 0.5 * acc[i]


@njit(cache=True, nogil=True)
def assemble_log_likelihood(dT: NDArray[np.float64], M: int, K: int, nobjT: NDArray[np.float64],
                            R: NDArray[np.float64], n_wrist: NDArray[np.float64], rad: NDArray[np.float64],
                            box: NDArray[np.int64], n_boxes: int, sigma_nc: float, sigma_c: float,
                            sigma_a: float, float_tolerance: float, float_log_penalty: float,
                            sigma_collision: float, ll: NDArray[np.float64]) -> None:  # pragma: no cover
    """Add to ``ll`` (N,) the log-likelihood terms of one measurement from signed distances
    already computed (any backend; the grid fuses both in :func:`grid_log_likelihood`).

    dT (P, N) signed distances, point-major, rows: M free sensors (eq. 2), K contacts (eq. 3),
    then S collision spheres; nobjT (K, N, 3) the object's outward normals at the contacts
    (object frame); R (N, 3, 3) the particles' rotations; n_wrist (K, 3) the sensors' outward
    normals (wrist frame); rad (S,) sphere radii, box (S,) their box in 0..n_boxes-1.
    A particle with contacts whose nearest sensor is farther than ``float_tolerance`` floats;
    per box the deepest sphere gives the penetration depth, 0.5 (depth / sigma_collision)^2
    per box."""
    N = ll.shape[0]
    S = dT.shape[0] - M - K
    dmin = np.full(N, np.inf)
    for p in range(M):  # eq. 2
        for i in range(N):
            d = dT[p, i]
            ll[i] += _log_p_free(d, sigma_nc)
            dmin[i] = min(dmin[i], d)
    for k in range(K):
        wx, wy, wz = n_wrist[k, 0], n_wrist[k, 1], n_wrist[k, 2]
        for i in range(N):
            d = dT[M + k, i]
            sx = R[i, 0, 0] * wx + R[i, 1, 0] * wy + R[i, 2, 0] * wz  # R_i^T n
            sy = R[i, 0, 1] * wx + R[i, 1, 1] * wy + R[i, 2, 1] * wz
            sz = R[i, 0, 2] * wx + R[i, 1, 2] * wy + R[i, 2, 2] * wz
            ll[i] += _log_p_contact(d, sx, sy, sz, nobjT[k, i, 0], nobjT[k, i, 1], nobjT[k, i, 2], sigma_c, sigma_a)
            dmin[i] = min(dmin[i], d)
    depth = np.zeros((n_boxes if S > 0 else 0, N))  # box-major: the inner loops run along contiguous rows
    for s in range(S):
        b = box[s]
        r = rad[s]
        for i in range(N):
            depth[b, i] = max(depth[b, i], r - dT[M + K + s, i])
    _add_penalties(ll, dmin, K, depth, float_tolerance, float_log_penalty, sigma_collision)


@njit(cache=True, nogil=True)
def _block_free(m: int, out: NDArray[np.float64], sigma_nc: float, llb: NDArray[np.float64],
                dminb: NDArray[np.float64]) -> None:  # pragma: no cover (compiled)
    """Eq. 2 of one free sensor at the block's poses (distances ``out``): added to ``llb``, and
    the nearest-sensor distance ``dminb`` updated."""
    for jj in range(m):
        j = uint64(jj)
        dminb[j] = min(dminb[j], out[j])
    for jj in range(m):
        j = uint64(jj)
        llb[j] += _log_p_free(out[j], sigma_nc)


@njit(cache=True, nogil=True, error_model="numpy")
def _block_contact(m: int, out: NDArray[np.float64], nb: NDArray[np.float64], Fb: NDArray[np.float64],
                   resolution: float, wx: float, wy: float, wz: float, sigma_c: float, sigma_a: float,
                   llb: NDArray[np.float64], dminb: NDArray[np.float64]) -> None:  # pragma: no cover (compiled)
    """Eqs. 3, 4 of one contact (sensor normal (wx, wy, wz), wrist frame) at the block's poses
    (distances ``out``, object normals ``nb`` rows 0-2); as :func:`_block_free`. R_i^T n from
    the block's frames (rows 0-8 of Fb are R_i^T / resolution): contiguous rows, so the loop
    runs on SIMD lanes."""
    C = CHUNK
    for jj in range(m):
        j = uint64(jj)
        dminb[j] = min(dminb[j], out[j])
    ux, uy, uz = wx * resolution, wy * resolution, wz * resolution
    for jj in range(m):
        j = uint64(jj)
        sx = Fb[j] * ux + Fb[C + j] * uy + Fb[2 * C + j] * uz
        sy = Fb[3 * C + j] * ux + Fb[4 * C + j] * uy + Fb[5 * C + j] * uz
        sz = Fb[6 * C + j] * ux + Fb[7 * C + j] * uy + Fb[8 * C + j] * uz
        llb[j] += _log_p_contact(out[j], sx, sy, sz, nb[j], nb[C + j], nb[2 * C + j], sigma_c, sigma_a)


@njit(cache=True, nogil=True)
def _block_sphere(m: int, out: NDArray[np.float64], r: float, depthb: NDArray[np.float64]) -> None:  # pragma: no cover
    """The penetration r - d of one collision sphere of radius r kept where it is the box's deepest."""
    for jj in range(m):
        j = uint64(jj)
        depthb[j] = max(depthb[j], r - out[j])


@njit(cache=True, nogil=True, error_model="numpy")
def grid_log_likelihood(F: NDArray[np.float64], pts: NDArray[np.float64], M: int, K: int, vals: NDArray[np.float32],
                        strides: NDArray[np.int64], top: NDArray[np.float64], resolution: float,
                        n_wrist: NDArray[np.float64], rad: NDArray[np.float64],
                        box: NDArray[np.int64], n_boxes: int, sigma_nc: float, sigma_c: float, sigma_a: float,
                        float_tolerance: float, float_log_penalty: float, sigma_collision: float,
                        ll: NDArray[np.float64]) -> None:  # pragma: no cover (compiled)
    """:func:`lookup` and :func:`assemble_log_likelihood` in one pass for the grid SDF: each
    block of distances is used where it is computed (no (P, N) distance or (K, N, 3) normal
    arrays). Arguments as the two (F, pts rows: M free sensors, K contacts, S spheres; the
    particles' rotations come from F)."""
    N = ll.shape[0]
    P = pts.shape[0]
    S = P - M - K
    dmin = np.empty(CHUNK)  # the block's nearest sensor and deepest sphere per box: nothing of size N
    depth = np.empty((n_boxes if S > 0 else 0, CHUNK))
    Fb, ci, fr, V, out, nb = _workspace()
    for n0 in range(0, N, CHUNK):
        m = min(CHUNK, N - n0)
        _block_frames(F, n0, m, Fb)
        llb, dminb, depthb = ll[n0:n0 + m], dmin[:m], depth[:, :m]
        dminb[:] = np.inf
        depthb[:] = 0.0
        for p in range(P):
            _block_distances(Fb, m, pts[p, 0], pts[p, 1], pts[p, 2], vals, strides, top, resolution, ci, fr, V, out)
            if p < M:  # eq. 2
                _block_free(m, out, sigma_nc, llb, dminb)
            elif p < M + K:  # eqs. 3, 4
                _block_normals(m, V, fr, nb)
                k = p - M
                _block_contact(m, out, nb, Fb, resolution, n_wrist[k, 0], n_wrist[k, 1], n_wrist[k, 2], sigma_c, sigma_a, llb, dminb)
            else:  # collision spheres: the deepest per box
                _block_sphere(m, out, rad[p - M - K], depthb[box[p - M - K]])
        _add_penalties(llb, dminb, K, depthb, float_tolerance, float_log_penalty, sigma_collision)


# -- the rest of a filter step (vtbench.tactile.filter); the numpy helpers there are the reference
@njit(cache=True, nogil=True)
def quat_to_matrix(q: NDArray[np.float64], R: NDArray[np.float64]) -> None:  # pragma: no cover (compiled)
    """(N, 4) unit quaternions (scalar last) -> R (N, 3, 3) rotation matrices."""
    for i in range(q.shape[0]):
        x, y, z, w = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
        xx, yy, zz = x * x, y * y, z * z
        xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
        R[i, 0, 0] = 1 - 2 * (yy + zz)
        R[i, 0, 1] = 2 * (xy - wz)
        R[i, 0, 2] = 2 * (xz + wy)
        R[i, 1, 0] = 2 * (xy + wz)
        R[i, 1, 1] = 1 - 2 * (xx + zz)
        R[i, 1, 2] = 2 * (yz - wx)
        R[i, 2, 0] = 2 * (xz - wy)
        R[i, 2, 1] = 2 * (yz + wx)
        R[i, 2, 2] = 1 - 2 * (xx + yy)


@njit(cache=True, nogil=True)
def index_frames(R: NDArray[np.float64], t: NDArray[np.float64], origin: NDArray[np.float64], inv: float,
                 F: NDArray[np.float64]) -> None:  # pragma: no cover (compiled)
    """F (12, N) of :func:`lookup` from R (N, 3, 3), t (N, 3): rows 3 r + c = R_cr / res,
    rows 9 + r = ((R^T t)_r + origin_r) / res."""
    for i in range(R.shape[0]):
        for r in range(3):
            F[3 * r, i] = R[i, 0, r] * inv
            F[3 * r + 1, i] = R[i, 1, r] * inv
            F[3 * r + 2, i] = R[i, 2, r] * inv
            F[9 + r, i] = (R[i, 0, r] * t[i, 0] + R[i, 1, r] * t[i, 1] + R[i, 2, r] * t[i, 2] + origin[r]) * inv


@njit(cache=True, inline="always")
def _rotate_left_one(q: NDArray[np.float64], i: int, vx: float, vy: float, vz: float) -> None:  # pragma: no cover
    """q_i <- normalise(quat(v) * q_i) for the rotation vector v = (vx, vy, vz)."""
    a = math.sqrt(vx * vx + vy * vy + vz * vz)
    s = math.sin(a / 2) / a if a > 1e-12 else 0.5
    ax, ay, az, aw = vx * s, vy * s, vz * s, math.cos(a / 2)
    bx, by, bz, bw = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    w = aw * bw - ax * bx - ay * by - az * bz
    n = math.sqrt(x * x + y * y + z * z + w * w)
    q[i, 0], q[i, 1], q[i, 2], q[i, 3] = x / n, y / n, z / n, w / n


@njit(cache=True, nogil=True)
def system_noise(t: NDArray[np.float64], q: NDArray[np.float64], gt: NDArray[np.float64], sigma_t: float,
                 gr: NDArray[np.float64], sigma_r: float) -> None:  # pragma: no cover (compiled)
    """The system model's noise in place: t_i += sigma_t gt_i, q_i <- quat(sigma_r gr_i) * q_i
    (normalised). gt, gr (N, 3) standard normal draws, or (0, 3) for no noise of that kind.
    The scaled draw is formed as ``0.0 + sigma g``, exactly what ``Generator.normal(0, sigma)``
    returns for the same draw g."""
    if gt.shape[0]:
        for i in range(t.shape[0]):
            for k in range(3):
                t[i, k] = t[i, k] + (0.0 + sigma_t * gt[i, k])
    if gr.shape[0]:
        for i in range(q.shape[0]):
            _rotate_left_one(q, i, 0.0 + sigma_r * gr[i, 0], 0.0 + sigma_r * gr[i, 1], 0.0 + sigma_r * gr[i, 2])


@njit(cache=True, nogil=True)
def weighted_moments(q: NDArray[np.float64], t: NDArray[np.float64], w: NDArray[np.float64],
                     Mq: NDArray[np.float64], t_m: NDArray[np.float64]) -> None:  # pragma: no cover (compiled)
    """Mq (4, 4) = sum_i w_i q_i q_i^T (Markley's quaternion scatter), t_m (3,) = sum_i w_i t_i;
    q (N, 4), t (N, 3), w (N,). One pass, no (N, 4) temporary."""
    Mq[:] = 0.0
    t_m[:] = 0.0
    for i in range(q.shape[0]):
        wi = w[i]
        for r in range(4):
            a = wi * q[i, r]
            for c in range(r, 4):
                Mq[r, c] += a * q[i, c]
        for k in range(3):
            t_m[k] += wi * t[i, k]
    for r in range(4):
        for c in range(r):
            Mq[r, c] = Mq[c, r]


@njit(cache=True, nogil=True)
def tangent_covariance(q: NDArray[np.float64], t: NDArray[np.float64], w: NDArray[np.float64], q_m: NDArray[np.float64],
                       t_m: NDArray[np.float64], cov: NDArray[np.float64]) -> None:  # pragma: no cover (compiled)
    """cov (6, 6) = sum_i w_i D_i D_i^T with D_i = x_i [-] mean = [t_i - t_m, rotvec(q_i q_m^-1)]
    (angle in [0, pi]); q (N, 4), t (N, 3), w (N,) (normalised weights: the weighted
    covariance about the mean). One pass, no (N, 6) temporary."""
    cov[:] = 0.0
    bx, by, bz, bw = -q_m[0], -q_m[1], -q_m[2], q_m[3]
    D = np.empty(6)
    for i in range(q.shape[0]):
        ax, ay, az, aw = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
        x = aw * bx + ax * bw + ay * bz - az * by
        y = aw * by - ax * bz + ay * bw + az * bx
        z = aw * bz + ax * by - ay * bx + az * bw
        c = aw * bw - ax * bx - ay * by - az * bz
        if c < 0:
            x, y, z, c = -x, -y, -z, -c
        s = math.sqrt(x * x + y * y + z * z)
        f = 2 * math.atan2(s, c) / s if s > 1e-12 else 2.0
        D[0], D[1], D[2] = t[i, 0] - t_m[0], t[i, 1] - t_m[1], t[i, 2] - t_m[2]
        D[3], D[4], D[5] = x * f, y * f, z * f
        wi = w[i]
        for r in range(6):
            a = wi * D[r]
            for k in range(r, 6):
                cov[r, k] += a * D[k]
    for r in range(6):
        for k in range(r):
            cov[r, k] = cov[k, r]


@njit(cache=True, nogil=True)
def pose_spread(R: NDArray[np.float64], t: NDArray[np.float64], ref: int) -> tuple[float, float]:  # pragma: no cover
    """How far the poses R (N, 3, 3), t (N, 3) are from pose ``ref``: the largest translation
    distance |t_i - t_ref| [m] and the largest rotation chord |R_i R_ref^T - I|_2 =
    2 sin(theta_i / 2), from trace(R_i R_ref^T) = 1 + 2 cos(theta_i)."""
    dt2, c_min = 0.0, 1.0
    for i in range(t.shape[0]):
        tr = 0.0
        for r in range(3):
            for c in range(3):
                tr += R[i, r, c] * R[ref, r, c]
        c_min = min(c_min, (tr - 1.0) / 2.0)
        dx, dy, dz = t[i, 0] - t[ref, 0], t[i, 1] - t[ref, 1], t[i, 2] - t[ref, 2]
        dt2 = max(dt2, dx * dx + dy * dy + dz * dz)
    c_min = min(max(c_min, -1.0), 1.0)
    return math.sqrt(dt2), math.sqrt(max(2.0 - 2.0 * c_min, 0.0))
