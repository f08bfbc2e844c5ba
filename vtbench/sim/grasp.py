"""The grasp: fingers closing at constant motor velocity, stopping at contact, squeezing.

Model (paper section 3: "once they are in contact, a constant closing velocity is maintained"):

- The motor of each finger is commanded at ``close_velocity`` from the close command on. The
  tendon drives the proximal joint first (the distal flexure stays straight while the finger is
  free); when the proximal link is blocked, the remaining travel curls the distal link.
- A link is blocked when its pad touches the object: the pad surface is the pad-side face of the
  link's collision boxes (``ReflexHand.collision_boxes``), sampled densely, and its compression
  is ``-sdf(point)`` from the object's signed distance (open3d
  ``RaycastingScene.compute_signed_distance`` on the watertight model; negative inside).
- Once a link has touched, the motor keeps squeezing: the allowed compression of that link's
  pad grows at ``squeeze_rate_m_s`` up to ``squeeze_depth_m`` (less than the pad thickness).
  At every step each joint angle is the largest angle the motor allows whose pad compression
  stays within the allowance (a bracketed root search), so a link also gives way when the object
  moves into it and follows it when it moves away.
- On the open command the motor runs back at ``open_velocity``: the distal link unbends first.

Everything is kinematic (no dynamics): the object's pose relative to the wrist comes from the
rig (resting on the table, then carried by the hand with a settling drift).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vtbench.hand.reflex import LINKS, ReflexHand
from vtbench.sim.scenario import GraspCfg
from vtbench.tactile.sdf import Open3dSDF

Array = NDArray[np.float64]

FINGER_LINKS = (("f1_proximal", "f1_distal"), ("f2_proximal", "f2_distal"), ("f3_proximal", "f3_distal"))
PAD_LINKS = ("f1_proximal", "f1_distal", "f2_proximal", "f2_distal", "f3_proximal", "f3_distal", "palm")


class ObjectSDF:
    """Signed distance to a watertight object mesh (object frame, metres, negative inside).

    ``__call__`` is exact (open3d ``RaycastingScene.compute_signed_distance``). :meth:`fast` is
    a trilinear lookup in a grid of exact values (``grid_m`` spacing over the bounding box plus
    ``margin_m``, computed block by block where queries land), for the many small queries of
    the contact search; outside the grid it returns the (smaller, still positive) distance to
    the grid box.
    """

    def __init__(self, trimesh_obj: Any, grid_m: float = 0.0015, margin_m: float = 0.02) -> None:
        self.exact = Open3dSDF(trimesh_obj, nthreads=1)  # the tactile filter's exact backend
        b = np.asarray(trimesh_obj.bounds, dtype=float)
        self.lo = b[0] - margin_m
        self.step = float(grid_m)
        self.shape = tuple(
            int(np.ceil((b[1, k] - b[0, k] + 2 * margin_m) / grid_m)) + 1 for k in range(3)
        )
        self.hi = self.lo + (np.array(self.shape) - 1) * self.step
        self._grid: NDArray[np.float32] | None = None

    def __call__(self, points: Array) -> Array:
        """(..., 3) points in the object frame -> (...) exact signed distances."""
        p = np.asarray(points, dtype=np.float64)  # the exact backend queries in float32
        shp = p.shape[:-1]
        if p.size == 0:
            return np.zeros(shp)
        return self.exact.signed_distance(p.reshape(-1, 3)).reshape(shp)

    BLOCK = 8  # grid cells per block side; blocks are computed when a query first needs them

    def _ensure_blocks(self, i0: NDArray[np.int64]) -> None:
        """Compute the exact SDF at the grid points of every block containing a cell in ``i0``
        (N, 3) that has not been computed yet (a lazy, sparse grid near the queried points)."""
        B = self.BLOCK
        if self._grid is None:
            self._grid = np.full(self.shape, np.nan, np.float32)
            nb = tuple(-(-(s - 1) // B) for s in self.shape)
            self._done = np.zeros(nb, bool)
        b = i0 // B
        need = ~self._done[b[:, 0], b[:, 1], b[:, 2]]
        if not need.any():
            return
        lin = np.unique(np.ravel_multi_index(tuple(b[need].T), self._done.shape))
        blk = np.stack(np.unravel_index(lin, self._done.shape), axis=1)
        k = np.arange(B + 1)
        offs = np.stack(np.meshgrid(k, k, k, indexing="ij"), axis=-1).reshape(-1, 3)
        idx = (blk[:, None, :] * B + offs[None]).reshape(-1, 3)
        idx = np.minimum(idx, np.array(self.shape) - 1)
        idx = np.unique(idx, axis=0)
        vals = self(self.lo + idx * self.step)
        self._grid[idx[:, 0], idx[:, 1], idx[:, 2]] = vals
        self._done[blk[:, 0], blk[:, 1], blk[:, 2]] = True

    def fast(self, points: Array) -> Array:
        """(..., 3) -> (...) signed distances by trilinear interpolation in the exact grid."""
        p = np.asarray(points, dtype=np.float64)
        shp = p.shape[:-1]
        p = p.reshape(-1, 3)
        u = (p - self.lo) / self.step
        n = np.array(self.shape) - 1
        inside = np.all((u >= 0) & (u <= n), axis=1)
        out = np.empty(len(p))
        if not inside.all():
            q = np.clip(p[~inside], self.lo, self.hi)
            out[~inside] = np.linalg.norm(p[~inside] - q, axis=1) + 0.5 * self.step
        if inside.any():
            from scipy.ndimage import map_coordinates

            ui = u[inside]
            self._ensure_blocks(np.minimum(np.floor(ui).astype(np.int64), n - 1))
            out[inside] = map_coordinates(self._grid, ui.T, order=1, mode="nearest", prefilter=False)
        return out.reshape(shp)


def pad_samples(hand: ReflexHand, spacing_m: float = 0.002, across: int = 3) -> dict[str, Array]:
    """Points on the pad-side face of each pad link's collision boxes, in the link frame.

    Returns link name -> (S, 3). The pad-side face of a box is the face whose outward normal is
    closest to the link's +z (the side the sensors face).
    """
    out: dict[str, list[Array]] = {n: [] for n in PAD_LINKS}
    for link, ext, T in hand.collision_boxes():
        if link not in out:
            continue
        R = T[:3, :3]
        # the box axis (and sign) most aligned with link +z
        a = int(np.argmax(np.abs(R[2, :])))
        sign = np.sign(R[2, a])
        others = [k for k in range(3) if k != a]
        h = np.asarray(ext, float) / 2
        # along the longer in-face axis at `spacing_m`, `across` points across the other
        la, lb = (others if h[others[0]] >= h[others[1]] else others[::-1])
        na = max(2, int(np.ceil(2 * h[la] / spacing_m)) + 1)
        nb = max(2, int(across)) if h[lb] > 0.004 else max(2, int(np.ceil(2 * h[lb] / spacing_m)) + 1)
        A, B = np.meshgrid(np.linspace(-h[la], h[la], na), np.linspace(-h[lb], h[lb], nb), indexing="ij")
        P = np.zeros((A.size, 3))
        P[:, la] = A.ravel()
        P[:, lb] = B.ravel()
        P[:, a] = sign * h[a]
        out[link].append(P @ R.T + T[:3, 3])
    return {k: np.concatenate(v) for k, v in out.items() if v}


@dataclass
class FingerState:
    proximal: float = 0.0
    distal: float = 0.0
    motor_cmd: float = 0.0
    contact_t: list[float | None] = field(default_factory=lambda: [None, None])  # per link
    key: tuple | None = None  # inputs of the last solve that ended blocked (to skip repeats)


class GraspSolver:
    """Steps the three fingers through time against an object that moves relative to the wrist.

    ``step(t, T_wrist_object, motor_cmd)`` advances to time ``t`` with the commanded motor angles
    (3,) and returns the joint state ``(proximal (3,), distal (3,), motor (3,))`` where ``motor``
    is the motor's actual angle (proximal + distal + tendon stretch under load).
    """

    def __init__(self, hand: ReflexHand, sdf: ObjectSDF, cfg: GraspCfg, preshape: float = 0.0):
        self.hand = hand
        self.sdf = sdf
        self.cfg = cfg
        self.preshape = float(preshape)
        self.samples = pad_samples(hand)
        self._li = {n: LINKS.index(n) for n in PAD_LINKS}
        self.fingers = [FingerState() for _ in range(3)]
        self.t_prev: float | None = None
        self.n_evals = 0

    # -- pad compression -----------------------------------------------------------------------
    def _link_T(self, prox: Array, dist: Array) -> tuple[Array, Array]:
        """Link rotations/translations for states (M,) per finger arrays (M, 3)."""
        M = prox.shape[0]
        return self.hand.link_poses_batch(np.full(M, self.preshape), prox, dist)

    def compression(self, T_object_wrist: Array, prox: Array, dist: Array,
                    links: tuple[str, ...] = PAD_LINKS, exact: bool = True) -> dict[str, Array]:
        """Pad compressions ``-sdf`` per link: link -> (M, S) for M states (prox/dist (M, 3)).
        ``exact=False`` uses the SDF grid (the contact search)."""
        R, t = self._link_T(np.atleast_2d(prox), np.atleast_2d(dist))
        pts = []
        for n in links:
            i = self._li[n]
            P = self.samples[n]
            pw = np.einsum("mij,sj->msi", R[:, i], P) + t[:, i, None, :]  # wrist frame
            pts.append(pw @ T_object_wrist[:3, :3].T + T_object_wrist[:3, 3])
        sizes = [p.shape[1] for p in pts]
        P = np.concatenate(pts, axis=1)
        d = self.sdf(P) if exact else self.sdf.fast(P)
        self.n_evals += 1
        out, o = {}, 0
        for n, s in zip(links, sizes):
            out[n] = -d[:, o : o + s]
            o += s
        return out

    # -- stepping -----------------------------------------------------------------------------
    def _allow(self, f: FingerState, j: int, t: float) -> float:
        tc = f.contact_t[j]
        if tc is None:
            return 0.0
        return min(self.cfg.squeeze_depth_m, self.cfg.squeeze_rate_m_s * max(0.0, t - tc))

    def step(self, t: float, T_wrist_object: Array, motor_cmd: Array) -> tuple[Array, Array, Array]:
        T_ow: Array = np.asarray(np.linalg.inv(T_wrist_object), dtype=np.float64)
        cmd = np.asarray(motor_cmd, dtype=float)
        dt = 0.0 if self.t_prev is None else max(0.0, t - self.t_prev)
        # the fingers cannot outrun the motor: at most this far per step (no tunnelling)
        self._max_step = max(0.01, 2.0 * self.cfg.close_velocity * dt)
        pose_key = tuple(np.round(T_ow[:3].ravel(), 7))
        for k, f in enumerate(self.fingers):
            m = float(cmd[k])
            opening = m < f.motor_cmd - 1e-12
            f.motor_cmd = m
            if opening or (m <= f.proximal + f.distal + 1e-12 and all(c is None for c in f.contact_t)):
                # opening (or not yet moving): distal unbends first, then the proximal
                f.distal = min(f.distal, max(0.0, m - min(f.proximal, m)))
                f.proximal = min(f.proximal, max(0.0, m - f.distal))
                if opening:
                    f.contact_t = [None, None]
                    f.key = None
                continue
            key = (pose_key, self._allow(f, 0, t), self._allow(f, 1, t))
            if f.key is not None and key == f.key:
                continue  # same object pose, same squeeze allowance, motor still pushing
            self._solve_finger(k, f, t, T_ow, m)
            blocked = f.proximal + f.distal < m - 1e-6
            f.key = (pose_key, self._allow(f, 0, t), self._allow(f, 1, t)) if blocked else None
        self.t_prev = t
        return self.state()

    def state(self) -> tuple[Array, Array, Array]:
        prox = np.array([f.proximal for f in self.fingers])
        dist = np.array([f.distal for f in self.fingers])
        motor = np.zeros(3)
        for k, f in enumerate(self.fingers):
            load = 0.0
            if any(c is not None for c in f.contact_t):
                load = 1.0
            motor[k] = min(f.motor_cmd, f.proximal + f.distal + self.cfg.tendon_stretch * load)
        return prox, dist, motor

    def _solve_finger(self, k: int, f: FingerState, t: float, T_ow: Array, m: float) -> None:
        lp, ld = FINGER_LINKS[k]
        full_p = np.array([x.proximal for x in self.fingers])
        full_d = np.array([x.distal for x in self.fingers])

        def comp(a: ArrayLike, b: ArrayLike) -> tuple[Array, Array]:
            """Max pad compression of the finger's two links for candidate angles (M,)."""
            a, b = np.broadcast_arrays(np.atleast_1d(a), np.atleast_1d(b))
            P = np.repeat(full_p[None], len(a), axis=0)
            D = np.repeat(full_d[None], len(a), axis=0)
            P[:, k], D[:, k] = a, b
            c = self.compression(T_ow, P, D, (lp, ld), exact=False)
            return c[lp].max(axis=1), c[ld].max(axis=1)

        # proximal joint: the motor drives it first
        allow_p, allow_d = self._allow(f, 0, t), self._allow(f, 1, t)

        def g_prox(a: Array) -> Array:
            cp, cd = comp(a, f.distal)
            return np.maximum(cp - allow_p, cd - allow_d)

        a_hi = max(0.0, m - f.distal)
        f.proximal, _ = self._largest_feasible(g_prox, f.proximal, a_hi)
        # distal joint: the remaining travel (only moves once the proximal link is held)
        b_hi = max(0.0, m - f.proximal)
        if b_hi > f.distal + 1e-12 or f.contact_t[1] is not None:
            def g_dist(b: Array) -> Array:
                return comp(f.proximal, b)[1] - allow_d

            f.distal, _ = self._largest_feasible(g_dist, f.distal, max(b_hi, f.distal))
        # a link whose pad touches the object (within 20 um) is in contact from now on
        cp, cd = comp(f.proximal, f.distal)
        for j, c in enumerate((float(cp[0]), float(cd[0]))):
            if f.contact_t[j] is None and c > -2e-5:
                f.contact_t[j] = t

    def _largest_feasible(self, g, x0: float, hi: float, k: int = 10) -> tuple[float, bool]:
        """Largest x in [lo, hi] with g(x) <= 0 (g increasing), starting near ``x0``; ``g``
        maps candidate angles (M,) to (M,) in one batched evaluation. Returns (x, limited)
        where limited means g bounds x below ``hi``."""
        tol_x = self.cfg.angle_tol
        hi = min(hi, x0 + getattr(self, "_max_step", np.inf))
        lo = min(x0, hi)
        g_lo, g_hi = (float(v) for v in g(np.array([lo, hi])))
        if g_hi <= 0:
            return hi, False
        step = 0.05
        while g_lo > 0 and lo > 0.0:
            hi, g_hi = lo, g_lo
            lo = max(0.0, lo - step)
            step *= 2
            g_lo = float(g(np.array([lo]))[0])
        if g_lo > 0:  # pressed even fully open: stay open
            return 0.0, True
        # batched bracketing: k candidates per evaluation shrink [lo, hi] by k + 1
        while hi - lo > tol_x:
            xs = np.linspace(lo, hi, k + 2)[1:-1]
            gs = g(xs)
            bad = np.flatnonzero(gs > 0)
            j = int(bad[0]) if len(bad) else k
            if j > 0:
                lo, g_lo = float(xs[j - 1]), float(gs[j - 1])
            if j < k:
                hi, g_hi = float(xs[j]), float(gs[j])
            if g_lo > -2e-5:  # within 20 um of the allowance
                break
        # one regula-falsi step inside the final bracket
        if g_hi > g_lo and hi - lo > 1e-9:
            x = lo - g_lo * (hi - lo) / (g_hi - g_lo)
            if lo < x < hi and float(g(np.array([x]))[0]) <= 0:
                lo = x
        return lo, True
