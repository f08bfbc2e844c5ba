"""The tactile estimator on a trial: contacts -> particle filter -> :class:`EstimateTrack`.

``run_tactile`` runs Algorithm 1 at the hand-sample times. It starts at the first hand sample
whose contact flags show at least ``params.min_contacts`` pressed sensors (the flags, not the
``first_contact`` event), with particles drawn around the prior pose (the evaluation pipeline
passes the last vision pose before that time), and stops at the ``open_command`` event (the
samples at and after it, and before the start, are invalid rows). It never reads ``truth/``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from vtbench.errors import VtbenchError
from vtbench.estimates import EstimateTrack
from vtbench.hand.reflex import ReflexHand
from vtbench.io.trial import HandStream
from vtbench.tactile.contacts import contact_displacements, extract_contacts
from vtbench.tactile.filter import ParticleFilter, sample_generator
from vtbench.tactile.measurement import LinkBoxes, Measurement, MeasurementModel
from vtbench.tactile.params import TactileParams
from vtbench.tactile.sdf import SignedDistance, as_trimesh, make_fcl_convex, make_sdf

Array = NDArray[np.float64]
Prior = Callable[[int], "NDArray[np.float64] | None"] | NDArray[np.float64]

ESTIMATOR_NAME = "tactile"


class HandGeometry:
    """Sensor frames and link boxes of a hand stream (wrist frame), from the hand model.

    ``positions``/``normals`` (T, 38, 3), ``link`` (38,); ``boxes(k)`` the collision boxes of
    sample k."""

    def __init__(self, hand_model: Any, preshape: ArrayLike, proximal: ArrayLike, distal: ArrayLike) -> None:
        self.positions, self.normals = hand_model.sensors_batch(preshape, proximal, distal)
        self.link = np.asarray(hand_model.sensor_link)
        R, t = hand_model.link_poses_batch(preshape, proximal, distal)  # (T, L, 3, 3), (T, L, 3)
        links = list(hand_model.LINKS)
        self._R, self._t = R, t
        self._boxes = [(links.index(name), np.asarray(ext, float), np.asarray(T, float))
                       for name, ext, T in hand_model.collision_boxes()]

    def boxes(self, k: int) -> LinkBoxes:
        Ts, half, names = [], [], []
        for li, ext, T_lb in self._boxes:
            T_wl = np.eye(4)
            T_wl[:3, :3] = self._R[k, li]
            T_wl[:3, 3] = self._t[k, li]
            Ts.append(T_wl @ T_lb)
            half.append(ext / 2)
            names.append(str(li))
        return LinkBoxes(np.array(Ts), np.array(half), tuple(names))


def _prior_at(prior: Prior, t_ns: int) -> Array | None:
    if callable(prior):
        T = prior(int(t_ns))
    else:
        T = prior
    if T is None:
        return None
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise VtbenchError(f"tactile prior must be a finite 4x4 T_wrist_object, got shape {T.shape}")
    return T


def step_intervals_s(t_ns: NDArray[np.int64], single_s: float) -> Array:
    """(T,) time [s] since the previous sample of the hand times ``t_ns`` (T,) [ns]; for the first
    sample the median interval (``single_s`` when there is only one)."""
    dt = np.diff(np.asarray(t_ns, dtype=np.int64)).astype(float) / 1e9
    return np.r_[float(np.median(dt)) if len(dt) else float(single_s), dt]


def measurement_power(t_ns: NDArray[np.int64], correlation_s: float) -> Array:
    """(T,) exponent of each hand sample's likelihood: ``min(1, dt / correlation_s)`` with dt
    the time since the previous sample (the first sample: the median interval); all ones when
    ``correlation_s`` is 0. Measurement errors that persist for ``correlation_s`` make the
    samples within it one measurement, not many (``TactileParams.measurement_correlation_s``)."""
    if correlation_s <= 0 or len(t_ns) == 0:
        return np.ones(len(t_ns))
    return np.minimum(1.0, step_intervals_s(t_ns, correlation_s) / correlation_s)


def process_noise_scale(t_ns: NDArray[np.int64], interval_s: float) -> Array:
    """(T,) factor on the process sigmas of each hand sample's prediction: ``sqrt(dt /
    interval_s)`` with dt the time since the previous sample (the first sample: the median
    interval). The process noise is a random walk in time (``TactileParams.process_interval_s``):
    the same spread per second whatever the hand's rate, more across a gap in the stream."""
    if len(t_ns) == 0:
        return np.ones(0)
    return np.sqrt(np.maximum(step_intervals_s(t_ns, interval_s), 0.0) / float(interval_s))


def run_tactile_stream(
    t_ns: ArrayLike,
    positions: Array,
    normals: Array,
    link: ArrayLike,
    pressure: Array,
    contact: NDArray[np.bool_],
    sdf: SignedDistance,
    prior: Prior,
    *,
    params: TactileParams | None = None,
    seed: int = 0,
    stop_t_ns: int | None = None,
    boxes: Callable[[int], LinkBoxes | None] | None = None,
    convex: Any | None = None,
) -> EstimateTrack:
    """The filter over a stream of T hand samples: ``positions``/``normals`` (T, 38, 3) wrist
    frame, ``pressure`` (T, 38), ``contact`` (T, 38) flags, ``link`` (38,). Rows before the
    first contact and from ``stop_t_ns`` on are invalid. ``boxes(k)`` gives the hand's boxes
    at sample k (collision penalty), ``convex`` the object's fcl.Convex (collision="fcl")."""
    p = params or TactileParams()
    t = np.asarray(t_ns, dtype=np.int64)
    n = len(t)
    flags = np.asarray(contact, dtype=bool)
    T_out = np.full((n, 4, 4), np.nan)
    valid = np.zeros(n, bool)
    cov = np.full((n, 6, 6), np.nan)
    ess = np.full(n, np.nan)
    n_contacts = np.zeros(n)
    mode = ["before_contact"] * n
    started = np.flatnonzero(flags.sum(axis=1) >= p.min_contacts)
    stop = n if stop_t_ns is None else int(np.searchsorted(t, stop_t_ns, side="left"))
    for k in range(stop, n):
        mode[k] = "released"
    extra = {"ess": ess, "n_contacts": n_contacts}
    if len(started) == 0 or started[0] >= stop:
        return EstimateTrack(ESTIMATOR_NAME, t, T_out, valid, cov, np.zeros(n), mode, extra)
    k0 = int(started[0])
    T_prior = _prior_at(prior, int(t[k0]))
    if T_prior is None:
        for k in range(k0, stop):
            mode[k] = "no_prior"
        return EstimateTrack(ESTIMATOR_NAME, t, T_out, valid, cov, np.zeros(n), mode, extra)
    if p.collision == "fcl" and convex is None and boxes is not None:
        raise VtbenchError("tactile.collision = 'fcl' needs the object's FCL shape; pass convex= or use 'sdf'")
    model = MeasurementModel(sdf, p, convex)
    pf = ParticleFilter(model, p, np.random.default_rng(seed))
    pf.initialise(T_prior)
    pf2 = None
    if p.model_spread_cov:  # the other sensor model, same seed: the spread between the two
        pf2 = ParticleFilter(MeasurementModel(sdf, p.replace(pressed_flags=not p.pressed_flags), convex), p,
                             np.random.default_rng(seed))
        pf2.initialise(T_prior)
    U = contact_displacements(positions, flags)  # U_t: mean motion of the sensors in contact at t-1 and t
    power = measurement_power(t, p.measurement_correlation_s)
    noise = process_noise_scale(t, p.process_interval_s)
    for k in range(k0, stop):
        c = extract_contacts(positions[k], normals[k], link, pressure[k], flags[k], interpolate=p.interpolate_contacts)
        m = Measurement(positions[k][~flags[k]], c, boxes(k) if (boxes is not None and p.collision != "off") else None,
                        positions[k][flags[k]])
        u = U[k] if p.use_input and k > k0 else None
        T_k, cov_k, ess_k = pf.step(m, u, float(power[k]), float(noise[k]), sample_generator(seed, k))
        if pf2 is not None:
            T_2, _, _ = pf2.step(m, u, float(power[k]), float(noise[k]), sample_generator(seed, k))
            delta = np.r_[T_2[:3, 3] - T_k[:3, 3], Rotation.from_matrix(T_2[:3, :3] @ T_k[:3, :3].T).as_rotvec()]
            cov_k = cov_k + np.outer(delta, delta)
        T_out[k], cov[k], ess[k] = T_k, cov_k, ess_k
        valid[k] = len(c) > 0  # no contact: touch has no pose (the filter still runs)
        n_contacts[k] = len(c)
        mode[k] = "contact" if len(c) else "no_contact"
    conf = np.where(valid, np.nan_to_num(ess) / p.n_particles, 0.0)
    return EstimateTrack(ESTIMATOR_NAME, t, T_out, valid, cov, conf, mode, extra)


def run_tactile(
    trial: Any,
    obj: Any,
    *,
    prior: Prior,
    params: TactileParams | dict[str, Any] | None = None,
    seed: int = 0,
    sdf: SignedDistance | None = None,
    hand_model: Any | None = None,
    hand: HandStream | None = None,
    stop_t_ns: int | None = None,
) -> EstimateTrack:
    """Tactile estimate of ``T_wrist_object`` at every hand sample of ``trial``.

    ``obj`` is the trial's ``ObjectModel`` (or a watertight trimesh); ``prior`` a fixed
    (4, 4) ``T_wrist_object`` or a callable ``t_ns -> T_wrist_object | None`` asked once, at the
    first contact sample (None -> the track is all invalid with mode "no_prior"). ``params``
    a :class:`TactileParams` or a dict of overrides (the ``[tactile]`` config section).
    ``sdf`` overrides the backend built from ``params.sdf_backend``. Returns an
    :class:`EstimateTrack` named "tactile" with extra columns ``ess`` and ``n_contacts``.
    ``hand`` replaces the trial's hand stream (the evaluation passes the one with robust grasp
    contacts, ``TrialContext.hand``) and then ``stop_t_ns`` is the open command; without it the
    trial's own stream and its recorded ``open_command`` are used."""
    p = params if isinstance(params, TactileParams) else TactileParams.from_dict(params or {})
    if hand_model is None:
        hand_model = ReflexHand()
    if hand is None:
        h, stop_t_ns = trial.hand, trial.event_t_ns("open_command")
    else:
        h = hand
    if len(h) == 0:
        return EstimateTrack.empty(ESTIMATOR_NAME)
    if sdf is None:
        sdf = make_sdf(p.sdf_backend, obj, resolution=p.grid_resolution, padding=p.grid_padding)
    geom = HandGeometry(hand_model, h.preshape, h.proximal, h.distal)
    flags = h.contact
    if p.contact_threshold is not None:
        # a plain threshold instead; with the evaluation's stream (``hand``: contacts only in the
        # grasp, pressures from each sensor's baseline) kept to the grasp: from its first contact
        flags = h.pressure > p.contact_threshold
        if hand is not None:
            flags &= np.logical_or.accumulate(h.contact.any(axis=1))[:, None]
    convex = None
    if p.collision == "fcl":
        mesh = as_trimesh(obj)
        convex = make_fcl_convex(mesh if mesh.is_convex else mesh.convex_hull)
    return run_tactile_stream(
        h.t_ns, geom.positions, geom.normals, geom.link, h.pressure, flags, sdf, prior,
        params=p, seed=seed, stop_t_ns=stop_t_ns,
        boxes=geom.boxes, convex=convex,
    )
