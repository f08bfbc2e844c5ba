"""Measurement model of the tactile particle filter (paper eqs. 2-5), in log space.

For a particle (object pose ``T_wrist_object``) and the signed distance ``d`` from a sensor to
the object (positive outside):

- eq. 2, a sensor without contact:  p_nc = 0.5 (1 + erf(d / (sqrt(2) sigma_nc)));
  log p_nc = log(0.5 erfc(-z / sqrt(2))) with z = d / sigma_nc (``scipy.special.log_ndtr``,
  accurate far into the tail where the erf form gives log(0) = -inf);
- eq. 3, a contact:  p_c = exp(-0.5 (d / sigma_c)^2);
- eq. 4, the angle alpha between the object's inward surface normal at the contact and the
  hand's outward sensor normal:  p_a = exp(-0.5 (alpha / sigma_a)^2);
- eq. 5, the particle's weight is the product over all sensors: a sum of logs here.
- a pressed sensor (``TactileParams.pressed_flags``): the complement of eq. 2,
  p_pressed = 1 - p_nc = 0.5 erfc(d / (sqrt(2) sigma_nc)), log = log_ndtr(-d / sigma_nc): the
  flag of every sensor is one Bernoulli observation of the same sensor model, pressed or not.

The paper's second idea (object not in collision with the hand, nor floating while a sensor
reads contact) adds two penalties: ``-0.5 (depth / sigma_collision)^2`` per hand link the
object penetrates (FCL solid collision of the object's ``fcl.Convex`` with the link boxes, or
the same test through the signed distance of points sampled inside the boxes) and
``-float_log_penalty`` when no sensor is within ``float_tolerance`` of the object while some
sensor reads contact.

The weight functions below are the reference numpy forms (tested against hand-computed values);
:meth:`MeasurementModel.log_likelihood` evaluates the same formulas in one compiled pass over
the signed distances (:func:`vtbench.tactile.kernels.assemble_log_likelihood`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import log_ndtr

from vtbench.tactile import kernels
from vtbench.tactile.contacts import Contacts
from vtbench.tactile.params import TactileParams
from vtbench.tactile.sdf import GridSDF, SignedDistance, to_object_frame  # noqa: F401  (re-exported)

Array = NDArray[np.float64]


# -- the weight functions ----------------------------------------------------------------------
def log_p_noncontact(d: ArrayLike, sigma_nc: float) -> Array:
    """Eq. 2 in log space: log(0.5 (1 + erf(d / (sqrt(2) sigma_nc)))) = log(0.5 erfc(-z/sqrt(2)))."""
    return log_ndtr(np.asarray(d, dtype=float) / sigma_nc)  # eq. 2


def log_p_pressed(d: ArrayLike, sigma_nc: float) -> Array:
    """The complement of eq. 2 for a pressed sensor, in log space: log(1 - p_nc) =
    log(0.5 erfc(z / sqrt(2))) = log_ndtr(-z), z = d / sigma_nc; ``d`` (...) signed distances
    [m] of the sensors' pad points, -> (...) log weights (0 deep inside, -z^2/2 - log(z sqrt(2 pi))
    far outside)."""
    return log_ndtr(-np.asarray(d, dtype=float) / sigma_nc)


def log_p_contact(d: ArrayLike, sigma_c: float) -> Array:
    """Eq. 3 in log space: -0.5 (d / sigma_c)^2."""
    z = np.asarray(d, dtype=float) / sigma_c
    return -0.5 * z * z  # eq. 3


def log_p_angle(alpha: ArrayLike, sigma_a: float) -> Array:
    """Eq. 4 in log space: -0.5 (alpha / sigma_a)^2, alpha in rad."""
    z = np.asarray(alpha, dtype=float) / sigma_a
    return -0.5 * z * z  # eq. 4


def normal_angle(object_normal_out: Array, sensor_normal_out: Array) -> Array:
    """Angle (rad) between the object's inward normal (-outward) and the sensor's outward
    normal; (..., 3) each -> (...)."""
    a, b = object_normal_out, sensor_normal_out
    c = -(a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2])
    return np.arccos(np.clip(c, -1.0, 1.0))


# -- the hand's solid shapes ---------------------------------------------------------------------
@dataclass(frozen=True)
class LinkBoxes:
    """The hand's collision boxes in the wrist frame: B boxes."""

    T_wrist_box: Array  # (B, 4, 4) box centre and axes
    half_extents: Array  # (B, 3) [m]
    names: tuple[str, ...] = ()

    def __len__(self) -> int:
        return len(self.half_extents)

    def sample_spheres(self, spacing: float, max_per_axis: int = 3, min_radius: float = 0.0) -> tuple[Array, Array, NDArray[np.int64]]:
        """Spheres inside each box: centres (S, 3) wrist frame, radii (S,), box index (S,),
        sorted by box.

        The radius r is the box's smallest half extent; the centres lie on its mid-plane,
        inset by r from the edges, ``max(spacing, 2 r)`` apart (at most ``max_per_axis`` per
        axis; one when the inset half-length is under r / 2). The spheres are inscribed, so a
        sphere that overlaps the object means the box does: the test never reports a
        collision that is not there, and misses only shallow overlaps between the spheres.
        Boxes thinner than ``2 min_radius`` (pads) get no spheres."""
        key = (np.asarray(self.half_extents, dtype=float).round(9).tobytes(), float(spacing), int(max_per_axis), float(min_radius))
        local, radii, owner = _sphere_template(key)
        if len(local) == 0:
            return np.zeros((0, 3)), radii, owner
        T = self.T_wrist_box[owner]  # (S, 4, 4)
        centres = np.einsum("sij,sj->si", T[:, :3, :3], local) + T[:, :3, 3]
        return centres, radii, owner


@lru_cache(maxsize=64)
def _sphere_template(key: tuple[bytes, float, int, float]) -> tuple[Array, Array, NDArray[np.int64]]:
    """Box-frame sphere centres (S, 3), radii (S,), owners (S,) of :meth:`LinkBoxes.sample_spheres`
    (the hand's boxes are the same at every sample: computed once)."""
    raw, spacing, max_per_axis, min_radius = key
    half = np.frombuffer(raw, dtype=float).reshape(-1, 3)
    centres, radii, owner = [], [], []
    for b, h in enumerate(half):
        thin = int(np.argmin(h))
        r = float(h[thin])
        if r < min_radius:
            continue
        axes = []
        for a in range(3):
            L = max(h[a] - r, 0.0)
            if a == thin or L < 0.5 * r:
                axes.append(np.zeros(1))
                continue
            n = min(max_per_axis, int(np.ceil(2 * L / max(spacing, 2 * r))) + 1)
            axes.append(np.linspace(-L, L, n))
        g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        centres.append(g)
        radii.append(np.full(len(g), r))
        owner.append(np.full(len(g), b))
    if not centres:
        return np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.int64)
    out = (np.concatenate(centres), np.concatenate(radii), np.concatenate(owner).astype(np.int64))
    for x in out:
        x.setflags(write=False)
    return out


# -- the per-step measurement ------------------------------------------------------------------
@dataclass
class Measurement:
    """What one hand sample tells the filter (wrist frame): the sensors without contact,
    the contacts (eq. 9) and the hand's boxes."""

    free_points: Array  # (M, 3) positions of the sensors not in contact
    contacts: Contacts
    boxes: LinkBoxes | None = None
    pressed_points: Array | None = None  # (P, 3) positions of the pressed sensors (None: none given)

    @property
    def any_contact(self) -> bool:
        return len(self.contacts) > 0


class MeasurementModel:
    """Log-likelihood of particles given a :class:`Measurement` (eqs. 2-5 plus penalties).

    All query points of one update (the free sensors and collision spheres that survive the
    exact culling, and the contacts) go to the signed distance in ONE fused call
    (``SignedDistance.particle_query``: one transform of every point into every particle's
    frame, one lookup; normals only for the contacts, the only points eq. 4 needs)."""

    def __init__(self, sdf: SignedDistance, params: TactileParams, convex: Any | None = None) -> None:
        self.sdf = sdf
        self.p = params
        self._convex = convex  # fcl.Convex of the object, for collision == "fcl"
        if params.collision == "fcl" and convex is None:
            raise ValueError("collision='fcl' needs the object's fcl.Convex")
        self._frames = np.empty((12, 0))  # the grid-index frames of the last call's particles, reused

    #: a free sensor whose every particle puts it more than CULL_Z sigma_nc outside the object
    #: contributes log p_nc > log_ndtr(8) = -6e-16 to every weight: it is skipped (exact culling)
    CULL_Z = 8.0

    def log_likelihood(self, R: Array, t: Array, m: Measurement, weights: Array | None = None) -> Array:
        """R (N, 3, 3), t (N, 3) particle poses -> (N,) log weights (up to a constant).
        ``weights`` (N,) only choose the reference particle of the culling bound."""
        p = self.p
        n = len(t)
        c = m.contacts
        K = len(c)
        ref = int(np.argmax(weights)) if weights is not None else 0
        free = m.free_points
        use_spheres = m.boxes is not None and len(m.boxes) and p.collision == "sdf"
        if use_spheres and m.boxes is not None:
            # a box thinner than 2 sigma_collision adds at most 0.5 nat: skipped (the pads'
            # sensors see penetration through them, eq. 2)
            cen, rad, owner = m.boxes.sample_spheres(p.collision_spacing, min_radius=p.sigma_collision)
        else:
            cen, rad, owner = np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.int64)
        # exact culling against the reference particle, free sensors and spheres in one lookup
        cand = np.concatenate([free, cen], axis=0)
        if len(cand):
            margin = self._margin(R, t, ref, cand)
            low = self.sdf.signed_distance((cand - t[ref]) @ R[ref]) - margin  # bound on d, every particle
            F = len(free)
            keep_free = low[:F] <= self.CULL_Z * p.sigma_nc
            keep_sph = low[F:] < rad
            free = free[keep_free]
            cen, rad, owner = cen[keep_sph], rad[keep_sph], owner[keep_sph]
        M = len(free)
        ll = np.zeros(n)
        pts = np.concatenate([free, c.points, cen], axis=0)  # (M + K + S, 3)
        if len(pts):
            # eqs. 2-4 summed over the sensors (eq. 5), and the paper's idea 2: the floating
            # penalty (a culled free sensor is farther than 8 sigma_nc for every particle, so it
            # cannot be the nearest one within float_tolerance unless float_tolerance > 8
            # sigma_nc) and the collision penalty per box from its deepest sphere; one compiled
            # pass (the numpy formulas above are the reference: tests/test_tactile_fast.py)
            Rc = np.ascontiguousarray(R, dtype=np.float64)
            terms = (np.ascontiguousarray(c.normals, dtype=np.float64).reshape(K, 3),
                     np.asarray(rad, dtype=np.float64), np.asarray(owner, dtype=np.int64),
                     len(m.boxes) if m.boxes is not None else 0, p.sigma_nc, p.sigma_c, p.sigma_a,
                     p.float_tolerance, p.float_log_penalty, p.sigma_collision, ll)
            if isinstance(self.sdf, GridSDF):  # lookup and assembly fused: no distance arrays
                if self._frames.shape[1] != n:
                    self._frames = np.empty((12, n))
                frames = self.sdf.index_frames(Rc, t, out=self._frames)
                kernels.grid_log_likelihood(frames, np.ascontiguousarray(pts, dtype=np.float64), M, K,
                                            *self.sdf.table, *terms)  # type: ignore[arg-type]  # numba Dispatcher's stub
            else:
                d, n_obj = self.sdf.particle_query(R, t, pts, slice(M, M + K))  # (N, M+K+S), (N, K, 3)
                kernels.assemble_log_likelihood(d.T, M, K, n_obj.transpose(1, 0, 2), Rc, *terms)
        pressed = m.pressed_points
        if p.pressed_flags and pressed is not None and len(pressed):
            # each pressed sensor: the complement of eq. 2 (its flag under the same sensor model)
            d_p, _ = self.sdf.particle_query(R, t, np.ascontiguousarray(pressed, dtype=np.float64))  # (N, P)
            ll += np.sum(log_p_pressed(d_p, p.sigma_nc), axis=1)
        if m.boxes is not None and len(m.boxes) and p.collision == "fcl":
            depth = self.penetration(R, t, m.boxes, ref)  # (N, B)
            ll -= 0.5 * np.sum((depth / p.sigma_collision) ** 2, axis=1)  # idea 2: no collision
        return ll

    @staticmethod
    def _box_depth(d: Array, rad: Array, owner: NDArray[np.int64]) -> tuple[NDArray[np.int64], Array]:
        """Boxes hit (G,) and penetration depth per particle and box (N, G) from the spheres'
        signed distances ``d`` (N, S) (``owner`` sorted)."""
        pen = np.clip(rad[None, :] - d, 0.0, None)
        starts = np.flatnonzero(np.r_[True, owner[1:] != owner[:-1]])
        return owner[starts], np.maximum.reduceat(pen, starts, axis=1)

    # -- hand-object collision ------------------------------------------------------------------
    @staticmethod
    def _margin(R: Array, t: Array, ref: int, pts: Array) -> Array:
        """Per point (M,): a bound on how far any particle moves the point, in the object
        frame, relative to particle ``ref``: |t_i - t_ref| + |R_i R_ref^T - I| |p - t_ref|.
        The SDF is 1-Lipschitz, so sdf_i(p) >= sdf_ref(p) - margin(p)."""
        dt_max, chord_max = kernels.pose_spread(np.ascontiguousarray(R, dtype=np.float64),
                                                np.ascontiguousarray(t, dtype=np.float64), int(ref))
        dp = pts - t[ref]
        return dt_max + chord_max * np.sqrt(np.einsum("mi,mi->m", dp, dp))

    def penetration(self, R: Array, t: Array, boxes: LinkBoxes, ref: int = 0) -> Array:
        """Penetration depth [m] of the object into each hand box, per particle: (N, B).
        Boxes (or sample spheres) that no particle can reach are skipped (exact culling
        against particle ``ref``)."""
        n, B = len(t), len(boxes)
        depth = np.zeros((n, B))
        if self.p.collision == "sdf":
            cen, rad, owner = boxes.sample_spheres(self.p.collision_spacing, min_radius=self.p.sigma_collision)
            if len(cen) == 0:
                return depth
            margin = self._margin(R, t, ref, cen)
            d_ref = self.sdf.signed_distance((cen - t[ref]) @ R[ref])
            keep = d_ref - margin < rad
            if not keep.any():
                return depth
            cen, rad, owner = cen[keep], rad[keep], owner[keep]
            d, _ = self.sdf.particle_query(R, t, cen)
            hit, dep = self._box_depth(d, rad, owner)
            depth[:, hit] = dep
            return depth
        # FCL solid collision: object Convex at each particle's pose vs each link box
        import fcl

        centres = boxes.T_wrist_box[:, :3, 3]
        circ = np.linalg.norm(boxes.half_extents, axis=1)
        margin = self._margin(R, t, ref, centres)
        d_ref = self.sdf.signed_distance((centres - t[ref]) @ R[ref])
        live = np.flatnonzero(d_ref - margin < circ)
        if len(live) == 0:
            return depth
        objs = [fcl.CollisionObject(fcl.Box(*(2 * boxes.half_extents[b])),
                                    fcl.Transform(boxes.T_wrist_box[b, :3, :3], boxes.T_wrist_box[b, :3, 3]))
                for b in live]
        body = fcl.CollisionObject(self._convex, fcl.Transform())
        req = fcl.CollisionRequest(num_max_contacts=1, enable_contact=True)
        for i in range(n):
            body.setTransform(fcl.Transform(R[i], t[i]))
            for j, b in enumerate(live):
                res = fcl.CollisionResult()
                if fcl.collide(body, objs[j], req, res):
                    depth[i, b] = max((ct.penetration_depth for ct in res.contacts), default=0.0)
        return depth
