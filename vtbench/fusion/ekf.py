"""Extended Kalman filter fusion of the vision and tactile estimates (paper section 2.3).

The state is the object pose ``T_wrist_object`` (eq. 1). It is handled as an error-state EKF on
the 6-D tangent space of ``docs/conventions.md`` (``[tx, ty, tz, rx, ry, rz]``, rotation in the
wrist frame), so the quaternion stays unit: the filter keeps a nominal pose and a 6x6
covariance; a prediction moves the nominal pose by the input ``U_t = [dq_t, dt_t]`` (eq. 7), an
update computes the innovation ``z [-] x`` of each pose measurement and injects ``K y`` back
into the nominal pose (eq. 8). The covariance algebra is filterpy's ``KalmanFilter`` (predict
with F and Q, update with H and R, Joseph form); this module adds only the manifold part.

Both measurements are poses of the same kind as the state, so the measurement Jacobian is the
identity for each, and the two stacked (12x6) when both are fused at once (the paper's "vertical
concatenation of two 6x6 identity matrices").

Two variants (``FusionParams.variant``):

- ``paper``: fixed per-axis R for each modality (from ``vtbench tune``); the filter runs at every
  new reading of either estimator and fuses it together with the last available reading of the
  other (as the paper does), as long as that reading is not older than ``stale_timeout_s``.
- ``adaptive``: R taken from each estimator's own uncertainty (the particle filter's covariance;
  the vision covariance, or the vision R scaled by the tracker's reliability), so the axes the
  contacts cannot observe are left to vision; each reading is fused once (no stale re-use).

Grasp phases drive what is fused (Table 1): tactile readings only between ``first_contact`` and
``open_command``; vision always.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from vtbench import pose
from vtbench.estimates import EstimateTrack

VARIANTS = ("paper", "adaptive")


@dataclass
class FusionParams:
    """Noise model and timing of the fusion. Sigmas per tangent axis ``[tx, ty, tz, rx, ry, rz]``
    in metres and radians, in the wrist frame."""

    variant: str = "paper"
    # measurement noise (standard deviations); `vtbench tune` writes measured values
    r_vision_sigma: list[float] = field(default_factory=lambda: [0.01, 0.01, 0.01, 0.02, 0.02, 0.02])
    r_tactile_sigma: list[float] = field(default_factory=lambda: [0.008, 0.015, 0.008, 0.04, 0.04, 0.04])
    # process noise density while the object is held (grasp phase): sigma of the random walk
    # per sqrt(second) on top of the finger-motion input U_t
    q_sigma_per_sqrt_s: list[float] = field(default_factory=lambda: [0.01, 0.01, 0.01, 0.03, 0.03, 0.03])
    # ... and while it is not (pre-grasp, release): the operator moves the hand freely relative
    # to the object, so the relative pose is nearly unpredictable and the fused estimate follows
    # vision, as the paper's Fig. 5 shows before the first contact
    q_free_sigma_per_sqrt_s: list[float] = field(default_factory=lambda: [0.5, 0.5, 0.5, 2.0, 2.0, 2.0])
    stale_timeout_s: float = 0.5  # a reading older than this is no longer used
    max_coast_s: float = 2.0  # with no reading for this long the fused pose becomes invalid
    # ... and after this long while the object is not held (pre-grasp, release: the operator
    # moves the hand as they like, so an old relative pose says nothing; three camera frames)
    max_coast_free_s: float = 0.1
    # adaptive variant: bounds on the estimators' own covariances
    adaptive_min_sigma: list[float] = field(default_factory=lambda: [0.002, 0.002, 0.002, 0.005, 0.005, 0.005])
    adaptive_max_sigma: list[float] = field(default_factory=lambda: [0.2, 0.2, 0.2, 1.0, 1.0, 1.0])
    adaptive_min_reliability: float = 0.05

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"fusion variant must be one of {VARIANTS}, got {self.variant!r}")
        for name in ("r_vision_sigma", "r_tactile_sigma", "q_sigma_per_sqrt_s", "q_free_sigma_per_sqrt_s"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != (6,) or np.any(v <= 0):
                raise ValueError(f"{name} needs 6 positive values, got {v.tolist()}")
        if not 0 <= self.max_coast_free_s <= self.max_coast_s:
            raise ValueError(f"max_coast_free_s must be in [0, max_coast_s = {self.max_coast_s}] s, got {self.max_coast_free_s}")


class PoseEKF:
    """Error-state EKF over a pose; covariance maths by ``filterpy.kalman.KalmanFilter``."""

    def __init__(self) -> None:
        from filterpy.kalman import KalmanFilter

        self.kf = KalmanFilter(dim_x=6, dim_z=6)
        self.T = np.full((4, 4), np.nan)
        self.initialized = False

    def init(self, T: NDArray[np.float64], P: NDArray[np.float64]) -> None:
        self.T = np.asarray(T, dtype=float).copy()
        self.kf.x = np.zeros((6, 1))
        self.kf.P = np.asarray(P, dtype=float).copy()
        self.initialized = True

    @property
    def P(self) -> NDArray[np.float64]:
        return self.kf.P

    def predict(self, dT: NDArray[np.float64], Q: NDArray[np.float64]) -> None:
        """Eq. 7: ``x <- x [+] U`` with ``U = dT`` (rotation applied on the left, translation
        added) and ``P <- F P F^T + Q``; ``F = blockdiag(I, dR)`` for this parametrisation."""
        dR = dT[:3, :3]
        F = np.eye(6)
        F[3:, 3:] = dR
        self.T = pose.boxplus(self.T, pose.boxminus(dT, np.eye(4)))
        self.kf.predict(F=F, Q=Q)

    def update(self, measurements: list[tuple[NDArray[np.float64], NDArray[np.float64]]]) -> None:
        """Eq. 8 with the stacked identity Jacobian: each measurement is ``(T_meas, R (6,6))``."""
        if not measurements:
            return
        m = len(measurements)
        y = np.concatenate([pose.boxminus(Tm, self.T) for Tm, _ in measurements])[:, None]
        H = np.tile(np.eye(6), (m, 1))
        R = np.zeros((6 * m, 6 * m))
        for i, (_, Ri) in enumerate(measurements):
            R[6 * i : 6 * i + 6, 6 * i : 6 * i + 6] = Ri
        self.kf.x = np.zeros((6, 1))
        self.kf.update(y, R=R, H=H)
        delta = self.kf.x[:, 0].copy()
        self.T = pose.boxplus(self.T, delta)
        self.kf.x = np.zeros((6, 1))


@dataclass(frozen=True)
class FingerMotion:
    """The prediction input ``U_t`` per hand sample (eq. 7): the average motion of the fingers
    in contact between the previous sample and this one, as a transform in the wrist frame.
    Shapes: N hand samples."""

    t_ns: NDArray[np.int64]  # (N,)
    dT: NDArray[np.float64]  # (N, 4, 4); identity where no finger in contact moved


def _clip_cov(P: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64]) -> NDArray[np.float64]:
    """Symmetrise and bound a covariance's per-axis standard deviations to [lo, hi]."""
    P = 0.5 * (P + P.T)
    w, V = np.linalg.eigh(P)
    w = np.clip(w, (lo.min()) ** 2, (hi.max()) ** 2)
    P = (V * w) @ V.T
    s = np.sqrt(np.diag(P))
    scale = np.clip(s, lo, hi) / np.maximum(s, 1e-12)
    return P * np.outer(scale, scale)


def fuse(
    vision: EstimateTrack,
    tactile: EstimateTrack,
    motion: FingerMotion | None,
    *,
    first_contact_ns: int | None,
    open_command_ns: int | None,
    params: FusionParams,
    estimator_name: str | None = None,
) -> EstimateTrack:
    """Run the fusion over a trial; returns the fused track at every input time.

    Vision rows are fused in every phase; tactile rows only in the grasp phase
    ``[first_contact_ns, open_command_ns)``. The filter starts at the first valid reading.
    """
    name = estimator_name or ("fusion" if params.variant == "paper" else "fusion-adaptive")
    adaptive = params.variant == "adaptive"
    Rv = np.diag(np.asarray(params.r_vision_sigma, float) ** 2)
    Rt = np.diag(np.asarray(params.r_tactile_sigma, float) ** 2)
    q2_held = np.asarray(params.q_sigma_per_sqrt_s, float) ** 2
    q2_free = np.asarray(params.q_free_sigma_per_sqrt_s, float) ** 2
    lo = np.asarray(params.adaptive_min_sigma, float)
    hi = np.asarray(params.adaptive_max_sigma, float)
    stale_ns = int(params.stale_timeout_s * 1e9)
    coast_ns = int(params.max_coast_s * 1e9)
    coast_free_ns = int(params.max_coast_free_s * 1e9)
    in_grasp_lo = first_contact_ns if first_contact_ns is not None else np.iinfo(np.int64).max
    in_grasp_hi = open_command_ns if open_command_ns is not None else np.iinfo(np.int64).max

    # one time-ordered event list: (t_ns, kind, index); kind 0 = hand motion, 1 = vision, 2 = tactile
    events: list[tuple[int, int, int]] = []
    if motion is not None:
        events += [(int(t), 0, i) for i, t in enumerate(motion.t_ns)]
    events += [(int(t), 1, i) for i, t in enumerate(vision.t_ns)]
    events += [(int(t), 2, i) for i, t in enumerate(tactile.t_ns)]
    events.sort(key=lambda e: (e[0], e[1]))

    def vision_R(i: int) -> NDArray[np.float64]:
        if not adaptive:
            return Rv
        c = vision.cov[i]
        if np.all(np.isfinite(c)):
            return _clip_cov(c, lo, hi)
        rel = float(vision.confidence[i]) if vision.confidence is not None else 1.0
        rel = max(rel, params.adaptive_min_reliability)
        return Rv / rel**2

    def tactile_R(i: int) -> NDArray[np.float64]:
        if not adaptive:
            return Rt
        c = tactile.cov[i]
        return _clip_cov(c, lo, hi) if np.all(np.isfinite(c)) else Rt

    ekf = PoseEKF()
    last_t: int | None = None
    last_meas_t: int | None = None
    last_vision: tuple[int, int] | None = None  # (t_ns, row)
    last_tactile: tuple[int, int] | None = None
    out_t: list[int] = []
    out_T: list[NDArray[np.float64]] = []
    out_P: list[NDArray[np.float64]] = []
    out_valid: list[bool] = []
    out_mode: list[str] = []

    for t, kind, i in events:
        in_grasp = in_grasp_lo <= t < in_grasp_hi
        # the object counts as held while touch has it: in the grasp phase with a fresh tactile
        # reading (an object that slips out of the hand is free again)
        held = in_grasp and last_tactile is not None and t - last_tactile[0] <= stale_ns
        if ekf.initialized and last_t is not None and t > last_t:
            dt_s = (t - last_t) / 1e9
            dT = np.eye(4)
            if kind == 0 and motion is not None and held:
                dT = motion.dT[i]
            ekf.predict(dT, np.diag((q2_held if held else q2_free) * dt_s))
        if ekf.initialized or kind != 0:
            last_t = t if last_t is None else max(last_t, t)

        meas: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = []
        mode = ""
        if kind == 1 and vision.valid[i]:
            meas.append((vision.T_wrist_object[i], vision_R(i)))
            last_vision = (t, i)
            mode = "vision"
            if not adaptive and in_grasp and last_tactile is not None and t - last_tactile[0] <= stale_ns:
                j = last_tactile[1]
                meas.append((tactile.T_wrist_object[j], Rt))
                mode = "vision+tactile"
        elif kind == 2 and tactile.valid[i] and in_grasp:
            meas.append((tactile.T_wrist_object[i], tactile_R(i)))
            last_tactile = (t, i)
            mode = "tactile"
            if not adaptive and last_vision is not None and t - last_vision[0] <= stale_ns:
                j = last_vision[1]
                meas.append((vision.T_wrist_object[j], Rv))
                mode = "tactile+vision"

        if meas:
            if not ekf.initialized:
                T0, R0 = meas[0]
                ekf.init(T0, R0)
                meas = meas[1:]
            ekf.update(meas)
            last_meas_t = t
        if not ekf.initialized:
            continue
        fresh = last_meas_t is not None and t - last_meas_t <= (coast_ns if held else coast_free_ns)
        out_t.append(t)
        out_T.append(ekf.T.copy() if fresh else np.full((4, 4), np.nan))
        out_P.append(ekf.P.copy() if fresh else np.full((6, 6), np.nan))
        out_valid.append(bool(fresh))
        out_mode.append(mode or ("predicted" if fresh else "lost"))

    if not out_t:
        return EstimateTrack.empty(name)
    # several events can share a timestamp: keep the last state at each time
    t_arr = np.asarray(out_t, dtype=np.int64)
    keep = np.r_[t_arr[1:] != t_arr[:-1], True]
    idx = np.flatnonzero(keep)
    P = np.asarray(out_P)[idx]
    return EstimateTrack(
        estimator=name,
        t_ns=t_arr[idx],
        T_wrist_object=np.asarray(out_T)[idx],
        valid=np.asarray(out_valid)[idx],
        cov=P,
        confidence=np.where(np.asarray(out_valid)[idx], 1.0, 0.0),
        mode=[out_mode[k] for k in idx],
    )
