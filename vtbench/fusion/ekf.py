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
  contacts cannot observe are left to vision; each reading is fused once (no stale re-use); a
  tactile reading that contradicts the state beyond both covariances is not fused (a chi-square
  validation gate, ``tactile_gate_prob``); the offsets every vision reading shares are states
  beside the pose (the model's scale error per axis, the hand tags' mount errors).

Grasp phases drive what is fused (Table 1): tactile readings only between ``first_contact`` and
``open_command``; vision always.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from vtbench import pose
from vtbench.estimates import EstimateTrack
from vtbench.tactile.params import TactileParams
from vtbench.vision.estimator import camera_poses

VARIANTS = ("paper", "adaptive")
TACTILE_COVS = ("posterior", "divided", "inflated")


@dataclass
class FusionParams:
    """Noise model and timing of the fusion. Sigmas per tangent axis ``[tx, ty, tz, rx, ry, rz]``
    in metres and radians, in the wrist frame."""

    variant: str = "paper"
    # measurement noise (standard deviations); `vtbench tune` writes measured values
    r_vision_sigma: list[float] = field(default_factory=lambda: [0.01, 0.01, 0.01, 0.02, 0.02, 0.02])
    r_tactile_sigma: list[float] = field(default_factory=lambda: [0.008, 0.015, 0.008, 0.04, 0.04, 0.04])
    # process noise density while the object is held (grasp phase): sigma of the random walk
    # per sqrt(second) on top of the finger-motion input U_t. None: for "paper" 1 cm and 0.03 rad
    # per sqrt(s); for "adaptive" the particle filter's own system model (held_process_sigma)
    q_sigma_per_sqrt_s: list[float] | None = None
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
    # (whitened, see bound_cov); the floor is half a pixel at the camera's working distance
    # (0.7 m at f = 615 px: 1 px = 1.1 mm), a guard against degenerate covariances, not a noise model
    adaptive_min_sigma: list[float] = field(default_factory=lambda: [0.0005, 0.0005, 0.0005, 0.001, 0.001, 0.001])
    adaptive_max_sigma: list[float] = field(default_factory=lambda: [0.2, 0.2, 0.2, 1.0, 1.0, 1.0])
    adaptive_min_reliability: float = 0.05
    # adaptive variant: how a tactile reading enters the filter: "kalman" (a Kalman update with
    # the tactile covariance given to fuse(), see vtbench.fusion.inputs.tactile_covariances) or
    # "ci" (covariance intersection with the particle filter's posterior: no assumption on its
    # correlation with the state)
    tactile_update: str = "kalman"
    # ... and which tactile covariance the pipeline computes for it: "posterior" (the particle
    # filter's), "divided" (its measurement information, the prior divided out), "inflated" (the
    # posterior inflated by the measured autocorrelation time of the tactile error)
    tactile_cov: str = "divided"
    tactile_inflation: float = 1.0  # "inflated": the factor (the tactile error's autocorrelation time in samples)
    # adaptive variant: the object's true size differs from its model by a few percent (scans
    # and printed boxes do), which moves every vision pose along the camera ray by that share of
    # the distance: relative sigma of that scale error (0 = ignored); with depth_bias_state it is
    # a state of the filter (observed through touch in the grasp, kept after it), else it is
    # added to each vision R along the ray
    model_scale_sigma: float = 0.03
    depth_bias_state: bool = True
    # ... per model axis (3 states: an anisotropic error also turns the pose; needs the object's
    # model and the camera, inputs.model_scale_jacobians) or, False, one isotropic state along the ray
    model_scale_per_axis: bool = True
    depth_bias_q_per_sqrt_s: float = 1e-4
    # adaptive variant: how far the hand tags may sit off their declared mounts (shift in the
    # tag plane [m], turn about its normal [rad], 1 sigma): the error moves every vision pose in
    # the wrist frame by one rigid offset (inputs.hand_tag_mount_jacobian). None = each tag's
    # declared `mount_sigma_m` / `mount_sigma_deg` (trial format; 0 = an exact mount); a value
    # here overrides them for every hand tag
    hand_tag_mount_sigma: list[float] | None = None
    # ... carried as a state of the filter (the offset, observed through touch in the grasp and
    # kept after it), or, False, added to each vision R as if it were independent per frame
    hand_tag_bias_state: bool = True
    # adaptive variant: validation gate on touch (Bar-Shalom): a tactile reading whose normalised
    # innovation squared y^T (P- + P_k)^-1 y (P_k the particle filter's posterior) exceeds the
    # chi-square(6) quantile `tactile_gate_prob` is not fused; 1 - 1e-4: a false rejection
    # in about 5 % of trials of ~500 tactile readings; 0 = no gate
    tactile_gate_prob: float = 0.9999
    # adaptive variant: a vision reading whose NIS against the state exceeds the chi-square(6)
    # quantile `offset_hold_prob` updates the pose but not the states of vision's offsets (scale,
    # mount): what the model cannot explain (a slip, vision wrong) must not be learnt as an
    # offset; a false alarm only leaves one reading out of that learning; 0 = never
    offset_hold_prob: float = 0.99

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"fusion variant must be one of {VARIANTS}, got {self.variant!r}")
        if self.q_sigma_per_sqrt_s is None:
            self.q_sigma_per_sqrt_s = ([0.01] * 3 + [0.03] * 3 if self.variant == "paper"
                                       else held_process_sigma(TactileParams()))
        for name in ("r_vision_sigma", "r_tactile_sigma", "q_sigma_per_sqrt_s", "q_free_sigma_per_sqrt_s"):
            v = np.asarray(getattr(self, name), dtype=float)
            with np.errstate(over="ignore"):  # NaN passed v <= 0; inf (or a square that is) broke the filter
                bad = v.shape != (6,) or not np.all(np.isfinite(v * v)) or np.any(~(v > 0))
            if bad:
                raise ValueError(f"{name} needs 6 positive finite values, got {v.tolist()}")
        if self.tactile_update not in ("kalman", "ci"):
            raise ValueError(f"tactile_update must be 'kalman' or 'ci', got {self.tactile_update!r}")
        if self.tactile_cov not in TACTILE_COVS:
            raise ValueError(f"tactile_cov must be one of {TACTILE_COVS}, got {self.tactile_cov!r}")
        if self.model_scale_sigma < 0 or self.depth_bias_q_per_sqrt_s < 0:
            raise ValueError("model_scale_sigma and depth_bias_q_per_sqrt_s must be >= 0")
        if self.hand_tag_mount_sigma is not None and (len(self.hand_tag_mount_sigma) != 2
                                                      or min(self.hand_tag_mount_sigma) < 0):
            raise ValueError(f"hand_tag_mount_sigma needs 2 values >= 0 (m, rad), got {self.hand_tag_mount_sigma}")
        for name in ("tactile_gate_prob", "offset_hold_prob"):
            if not 0 <= getattr(self, name) < 1:
                raise ValueError(f"{name} must be in [0, 1), got {getattr(self, name)}")
        if not 0 <= self.max_coast_free_s <= self.max_coast_s:
            raise ValueError(f"max_coast_free_s must be in [0, max_coast_s = {self.max_coast_s}] s, got {self.max_coast_free_s}")


class PoseEKF:
    """Error-state EKF over a pose, optionally with ``n_extra`` further scalar states after the
    six pose axes (the adaptive fusion's depth-scale bias); covariance maths by
    ``filterpy.kalman.KalmanFilter``. ``T`` is the nominal pose, ``extra`` (n_extra,) the
    nominal values of the further states."""

    def __init__(self, n_extra: int = 0) -> None:
        from filterpy.kalman import KalmanFilter

        self.n = 6 + n_extra
        self.kf = KalmanFilter(dim_x=self.n, dim_z=6)
        self.T = np.full((4, 4), np.nan)
        self.extra = np.zeros(n_extra)
        self.n_extra = n_extra
        self.initialized = False

    def init(self, T: NDArray[np.float64], P: NDArray[np.float64]) -> None:
        """``P`` (6+n_extra, 6+n_extra), or (6, 6) with the extra states' block left as set."""
        self.T = np.asarray(T, dtype=float).copy()
        self.kf.x = np.zeros((self.n, 1))
        P = np.asarray(P, dtype=float)
        if P.shape == (6, 6) and self.n > 6:
            full = np.array(self.kf.P, dtype=float)
            full[:6, :] = 0.0
            full[:, :6] = 0.0
            full[:6, :6] = P
            P = full
        self.kf.P = P.copy()
        self.initialized = True

    @property
    def P(self) -> NDArray[np.float64]:
        return self.kf.P

    def predict(self, dT: NDArray[np.float64], Q: NDArray[np.float64], *, rigid: bool = False,
                dt: NDArray[np.float64] | None = None) -> None:
        """Eq. 7 with ``U_t = (dq_t, dt_t)`` the fingers' motion (``dT`` (4, 4), wrist frame):
        ``R <- R_(t-1) dq`` with ``dq`` the fingers' rotation expressed in the object frame
        (``R_(t-1)^T dR R_(t-1)``, the same as ``dR R_(t-1)``), and ``t <- t_(t-1) + dt_t``
        (``dt`` (3,), default ``dT``'s translation). ``rigid``: instead move the pose with the
        fingers' rigid motion, ``T <- dT T`` (the rotation about the fingers' centroid moves the
        object's origin too). ``F = blockdiag(I, dR)``, or ``blockdiag(dR, dR)`` when rigid;
        ``Q`` (n, n) or (6, 6)."""
        dR = dT[:3, :3]
        F = np.eye(self.n)
        F[3:6, 3:6] = dR
        if rigid:
            F[:3, :3] = dR
            self.T = dT @ self.T
        else:
            T = self.T.copy()
            T[:3, :3] = dR @ T[:3, :3]
            T[:3, 3] = T[:3, 3] + (dT[:3, 3] if dt is None else np.asarray(dt, float))
            self.T = T
        Qn = np.zeros((self.n, self.n))
        Qn[: Q.shape[0], : Q.shape[1]] = Q
        self.kf.predict(F=F, Q=Qn)
        self.last_F = F

    def nis(self, T_meas: NDArray[np.float64], C: NDArray[np.float64], h: NDArray[np.float64] | None = None) -> float:
        """The normalised innovation squared ``y^T (H P H^T + C)^-1 y`` of one pose reading with
        covariance ``C`` (6, 6), ``y = z [-] h(x)``, ``H = [I6 | h]`` (``h`` as in :meth:`update`)."""
        H, y = self._innovation(T_meas, h)
        S = H @ np.asarray(self.kf.P, float) @ H.T + C
        return float(y @ np.linalg.solve(S, y))

    def _innovation(self, T_meas: NDArray[np.float64], h: NDArray[np.float64] | None
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """One pose reading's Jacobian ``H = [I6 | h]`` (6, n) and innovation ``y = z [-] h(x)``
        (6,); ``h`` (6, n_extra) how it moves with the extra states (None: independent)."""
        H = np.zeros((6, self.n))
        H[:, :6] = np.eye(6)
        pred = self.T
        if h is not None and self.n > 6:
            H[:, 6:] = h
            pred = pose.boxplus(self.T, h @ self.extra)
        return H, pose.boxminus(T_meas, pred)

    def update(self, measurements: list[tuple[NDArray[np.float64], NDArray[np.float64]]],
               sensitivities: list[NDArray[np.float64] | None] | None = None, *, hold_extra: bool = False) -> None:
        """Eq. 8 with the stacked identity Jacobian: each measurement is ``(T_meas, R (6,6))``.
        ``sensitivities[i]`` (6, n_extra): how measurement i moves with the extra states
        (its Jacobian block beside the identity; None = independent of them). ``hold_extra``:
        the extra states are not updated (their gain rows zero, Schmidt's "consider" update,
        Joseph form, valid for any gain): the reading moves the pose only, with the extra
        states' uncertainty still counted."""
        if not measurements:
            return
        m = len(measurements)
        sens = sensitivities or [None] * m
        Hy = [self._innovation(Tm, hi) for (Tm, _), hi in zip(measurements, sens)]
        H = np.vstack([H_i for H_i, _ in Hy])
        y = np.concatenate([y_i for _, y_i in Hy])[:, None]
        R = np.zeros((6 * m, 6 * m))
        for i, (_, Ri) in enumerate(measurements):
            R[6 * i : 6 * i + 6, 6 * i : 6 * i + 6] = Ri
        self.kf.x = np.zeros((self.n, 1))
        if hold_extra and self.n > 6:
            P = np.asarray(self.kf.P, float)
            Kg = np.linalg.solve(H @ P @ H.T + R, H @ P).T
            Kg[6:] = 0.0
            IKH = np.eye(self.n) - Kg @ H
            self.kf.P = IKH @ P @ IKH.T + Kg @ R @ Kg.T
            self.kf.x = Kg @ y
        else:
            self.kf.update(y, R=R, H=H)
        delta = self.kf.x[:, 0].copy()
        self.T = pose.boxplus(self.T, delta[:6])
        self.extra = self.extra + delta[6:]
        self.kf.x = np.zeros((self.n, 1))

    def update_ci(self, T_meas: NDArray[np.float64], R: NDArray[np.float64]) -> float:
        """Covariance intersection (Julier & Uhlmann 1997) of the state with a pose measurement
        whose correlation with the state is unknown: ``P+^-1 = w P^-1 + (1 - w) H^T R^-1 H``,
        ``w`` minimising ``det P+`` (unit-free). Done as a Kalman update of the prior ``P / w``
        with ``R / (1 - w)``. Returns ``w``."""
        from scipy.optimize import minimize_scalar

        P = np.asarray(self.kf.P, float)
        Pi = np.linalg.inv(P)
        Ri = np.zeros((self.n, self.n))
        Ri[:6, :6] = np.linalg.inv(R)

        def neg_logdet_info(w: float) -> float:
            s, ld = np.linalg.slogdet(w * Pi + (1 - w) * Ri)
            return -ld if s > 0 else np.inf

        w = float(minimize_scalar(neg_logdet_info, bounds=(1e-3, 1 - 1e-3), method="bounded",
                                  options={"xatol": 1e-3}).x)
        self.kf.P = P / w
        self.update([(T_meas, R / (1 - w))])
        return w


@dataclass(frozen=True)
class FingerMotion:
    """The prediction input ``U_t`` per hand sample (eq. 7): the motion of the fingers in
    contact between the previous sample and this one (``vtbench.fusion.inputs``). Shapes: N
    hand samples.

    ``dT`` is the fingers' rigid motion in the wrist frame (a point ``p`` moves to ``dT p``:
    the rotation ``dq_t`` about the fingers' centroid and their mean displacement); ``dt`` is
    eq. 7's translation ``dt_t``, the mean displacement of the fingers (default: the
    translation of ``dT``, the same when there is no rotation)."""

    t_ns: NDArray[np.int64]  # (N,)
    dT: NDArray[np.float64]  # (N, 4, 4); identity where no finger in contact moved
    dt: NDArray[np.float64] = None  # type: ignore[assignment]  # (N, 3); None -> the translation of dT

    def __post_init__(self) -> None:
        if self.dt is None:
            object.__setattr__(self, "dt", np.asarray(self.dT)[:, :3, 3].copy())


def held_process_sigma(tp: TactileParams) -> list[float]:
    """The particle filter's system model as a process-noise density (6,): its random walk of
    ``process_sigma_t`` m and ``process_sigma_r`` rad per ``process_interval_s``, per sqrt(s)
    (defaults: 0.5 mm and 0.003 rad per 25 ms = 3.2 mm and 0.019 rad per sqrt(s)). The
    adaptive fusion's default while the object is held: the tactile information it fuses has
    the filter's prior divided out with this very process noise (``inputs.tactile_covariances``),
    so one model of the object's motion in the hand serves both."""
    k = 1.0 / float(np.sqrt(tp.process_interval_s))
    return [float(tp.process_sigma_t) * k] * 3 + [float(tp.process_sigma_r) * k] * 3


def bound_cov(P: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64]) -> NDArray[np.float64]:
    """Bound a covariance (6, 6) between ``diag(lo^2)`` and ``diag(hi^2)`` in the Loewner order,
    in whitened coordinates: ``W = D^-1 P D^-1`` with ``D = diag(lo)`` (then ``diag(hi)``) is
    unit-free, and its eigenvalues are raised to >= 1 (lowered to <= 1). No direction ends up
    surer than ``lo`` or vaguer than ``hi``, whatever mix of metres and radians it is."""
    P = 0.5 * (P + P.T)
    for d, floor in ((hi, False), (lo, True)):
        W = P / np.outer(d, d)
        w, V = np.linalg.eigh(0.5 * (W + W.T))
        w = np.maximum(w, 1.0) if floor else np.minimum(np.maximum(w, 0.0), 1.0)
        P = ((V * w) @ V.T) * np.outer(d, d)
    return 0.5 * (P + P.T)


def ray_sensitivity(vision: EstimateTrack) -> NDArray[np.float64]:
    """How each vision pose moves per isotropic relative error of the model's scale (N, 6, 1):
    along the vector from the camera to the object, in the wrist frame (``R_wrist_cam
    t_cam_object``; NaN where unknown; no rotation)."""
    out = np.full((len(vision), 6, 1), np.nan)
    try:
        T_co, ok = camera_poses(vision)
    except (KeyError, ValueError):
        return out
    ok = ok & vision.valid
    if ok.any():
        R_wo = vision.T_wrist_object[ok, :3, :3]
        R_co = T_co[ok, :3, :3]
        out[ok, :3, 0] = np.einsum("nij,nkj,nk->ni", R_wo, R_co, T_co[ok, :3, 3])
        out[ok, 3:, 0] = 0.0
    return out


def _rts(prior: StepStates, F: NDArray[np.float64], post: StepStates) -> StepStates:
    """Rauch-Tung-Striebel smoothing of an error-state filter's K steps: ``prior`` the states
    predicted at each step, ``F`` (K, n, n) the Jacobian of that prediction, ``post`` the states
    after its update. Backwards, ``G = P_k F_(k+1)^T P_(k+1|k)^-1``,
    ``x_k^s = x_k [+] G (x_(k+1)^s [-] x_(k+1|k))``, ``P_k^s = P_k + G (P_(k+1)^s - P_(k+1|k)) G^T``.
    Returns the smoothed states."""
    K = len(F)
    out = StepStates(post.T.copy(), post.extra.copy(), post.P.copy())
    for k in range(K - 2, -1, -1):
        G = np.linalg.solve(prior.P[k + 1].T, (post.P[k] @ F[k + 1].T).T).T
        d = np.concatenate([pose.boxminus(out.T[k + 1], prior.T[k + 1]), out.extra[k + 1] - prior.extra[k + 1]])
        g = G @ d
        P_s = post.P[k] + G @ (out.P[k + 1] - prior.P[k + 1]) @ G.T
        out.T[k], out.extra[k], out.P[k] = pose.boxplus(post.T[k], g[:6]), post.extra[k] + g[6:], 0.5 * (P_s + P_s.T)
    return out


@dataclass
class StepStates:
    """The filter's state at each of K steps: poses ``T`` (K, 4, 4), extra states ``extra``
    (K, n_extra), error-state covariances ``P`` (K, n, n)."""

    T: NDArray[np.float64]
    extra: NDArray[np.float64]
    P: NDArray[np.float64]

    @staticmethod
    def empty(K: int, n: int, n_extra: int) -> StepStates:
        return StepStates(np.full((K, 4, 4), np.nan), np.zeros((K, n_extra)), np.full((K, n, n), np.nan))

    def set(self, k: int, T: NDArray[np.float64], extra: NDArray[np.float64], P: NDArray[np.float64]) -> None:
        self.T[k], self.extra[k], self.P[k] = T, extra, P


def fuse(
    vision: EstimateTrack,
    tactile: EstimateTrack,
    motion: FingerMotion | None,
    *,
    first_contact_ns: int | None,
    open_command_ns: int | None,
    params: FusionParams,
    estimator_name: str | None = None,
    vision_cov: NDArray[np.float64] | None = None,
    tactile_cov: NDArray[np.float64] | None = None,
    hand_mount: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
    scale_sens: NDArray[np.float64] | None = None,
    smooth: bool = False,
) -> EstimateTrack:
    """Run the fusion over a trial; returns the fused track at every input time.

    Vision rows are fused in every phase; tactile rows only in the grasp phase
    ``[first_contact_ns, open_command_ns)``. The filter starts at the first valid reading.
    Adaptive variant: ``vision_cov`` (Nv, 6, 6) and ``tactile_cov`` (Nt, 6, 6) replace the
    tracks' own covariances as the measurement noise (``vtbench.fusion.inputs``: the vision
    covariance through the hand-tag pose, the tactile measurement information).
    ``scale_sens`` (Nv, 6, k): how each vision pose moves per relative error of the model's
    scale (:func:`vtbench.fusion.inputs.model_scale_jacobians`, k = 3 per model axis; default
    k = 1, isotropic, along the camera ray); with ``model_scale_sigma > 0`` and
    ``depth_bias_state`` those errors are k states (extra columns ``model_scale_x/y/z``, or
    ``depth_bias`` for k = 1). ``hand_mount`` = ``(J (6, M), var (M,))`` of
    :func:`vtbench.fusion.inputs.hand_tag_mount_jacobian`: the hand tags' mount errors, M more
    states (prior variances ``var``, constant over the trial) through which every vision
    reading moves by ``H_beta(t) J m``. ``smooth``: an offline estimate, the
    Rauch-Tung-Striebel smoother run back over the filter (:func:`_rts`): every pose uses every
    reading, so what touch reveals of those states in the grasp corrects the pre-grasp too.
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
    use_scale = adaptive and params.model_scale_sigma > 0
    use_bias = use_scale and params.depth_bias_state
    if use_scale and scale_sens is None:
        scale_sens = ray_sensitivity(vision)
    J_mount, var_mount = hand_mount if adaptive and hand_mount is not None else (np.zeros((6, 0)), np.zeros(0))
    n_depth = scale_sens.shape[2] if use_bias and scale_sens is not None else 0
    n_mount = len(var_mount)
    v_cov = vision.cov if vision_cov is None else np.asarray(vision_cov, float)
    t_cov = tactile.cov if tactile_cov is None else np.asarray(tactile_cov, float)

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
        c = v_cov[i]
        if np.all(np.isfinite(c)):
            if use_scale and not use_bias and scale_sens is not None and np.all(np.isfinite(scale_sens[i])):
                c = c + params.model_scale_sigma**2 * scale_sens[i] @ scale_sens[i].T
            return bound_cov(c, lo, hi)
        rel = float(vision.confidence[i]) if vision.confidence is not None else 1.0
        rel = max(rel, params.adaptive_min_reliability)
        return Rv / rel**2

    def tactile_R(i: int) -> NDArray[np.float64]:
        if not adaptive:
            return Rt
        c = t_cov[i]
        return bound_cov(c, lo, hi) if np.all(np.isfinite(c)) else Rt

    def vision_sens(i: int) -> NDArray[np.float64] | None:
        """How vision reading i moves with the extra states (6, n_extra): with the model's scale
        errors (``scale_sens``), rigidly with the hand tags' mount errors."""
        if ekf.n_extra == 0:
            return None
        h = np.zeros((6, ekf.n_extra))
        if n_depth and scale_sens is not None and np.all(np.isfinite(scale_sens[i])):
            h[:, :n_depth] = scale_sens[i]
        if n_mount:
            h[:, n_depth:n_depth + n_mount] = pose.frame_motion_jacobian(vision.T_wrist_object[i][:3, 3])[0] @ J_mount
        return h

    from scipy.stats import chi2

    gate = float(chi2.ppf(params.tactile_gate_prob, 6)) if adaptive and params.tactile_gate_prob > 0 else 0.0
    hold_gate = float(chi2.ppf(params.offset_hold_prob, 6)) if adaptive and params.offset_hold_prob > 0 else 0.0

    def rejected(T_meas: NDArray[np.float64], C: NDArray[np.float64]) -> bool:
        """The tactile validation gate: touch disagrees with the state beyond both covariances."""
        return gate > 0 and ekf.initialized and bool(np.all(np.isfinite(C))) and ekf.nis(T_meas, C) > gate

    ekf = PoseEKF(n_depth + n_mount)
    ekf.kf.P[6:6 + n_depth, 6:6 + n_depth] = np.eye(n_depth) * params.model_scale_sigma**2
    ekf.kf.P[6 + n_depth:, 6 + n_depth:] = np.diag(var_mount)  # the glue's error: no process noise
    q2_extra = np.r_[[params.depth_bias_q_per_sqrt_s**2] * n_depth, np.zeros(n_mount)]
    last_t: int | None = None
    last_meas_t: int | None = None
    last_vision: tuple[int, int] | None = None  # (t_ns, row)
    last_tactile: tuple[int, int] | None = None
    # one row per output step (at most one per event), preallocated: memory flat in trial length
    K = len(events)
    out_t = np.zeros(K, np.int64)
    out_T = np.full((K, 4, 4), np.nan)
    out_P = np.full((K, 6, 6), np.nan)
    out_valid = np.zeros(K, bool)
    out_mode: list[str] = []
    out_bias = np.full((K, n_depth), np.nan)
    if smooth:  # the backward pass needs each step's predicted and updated state and its F
        prior, post = StepStates.empty(K, ekf.n, ekf.extra.size), StepStates.empty(K, ekf.n, ekf.extra.size)
        F_hist = np.zeros((K, ekf.n, ekf.n))
    k_out = 0

    for t, kind, i in events:
        in_grasp = in_grasp_lo <= t < in_grasp_hi
        # the object counts as held while touch has it: in the grasp phase with a fresh tactile
        # reading (an object that slips out of the hand is free again)
        held = in_grasp and last_tactile is not None and t - last_tactile[0] <= stale_ns
        if ekf.initialized and last_t is not None and t > last_t:
            dt_s = (t - last_t) / 1e9
            dT, dt = np.eye(4), np.zeros(3)
            if kind == 0 and motion is not None and held:
                dT, dt = motion.dT[i], motion.dt[i]
            Q = np.diag(np.r_[(q2_held if held else q2_free), q2_extra] * dt_s)
            ekf.predict(dT, Q, rigid=adaptive, dt=dt)
            F_k = ekf.last_F
        else:
            F_k = np.eye(ekf.n)
        before = (ekf.T.copy(), ekf.extra.copy(), np.array(ekf.P, copy=True)) if smooth and ekf.initialized else None
        if ekf.initialized or kind != 0:
            last_t = t if last_t is None else max(last_t, t)

        meas: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = []
        sens: list[NDArray[np.float64] | None] = []
        ci = hold = False
        mode = ""
        if kind == 2 and tactile.valid[i] and in_grasp and rejected(tactile.T_wrist_object[i], tactile.cov[i]):
            last_tactile = (t, i)
            mode = "tactile-rejected"
        elif kind == 1 and vision.valid[i]:
            meas.append((vision.T_wrist_object[i], vision_R(i)))
            sens.append(vision_sens(i))
            last_vision = (t, i)
            mode = "vision"
            # a reading the model of vision's offsets cannot explain (touch and vision disagree
            # beyond both covariances: the object slips, or vision is wrong) moves the pose but
            # says nothing about those offsets, which would otherwise absorb the disagreement
            if hold_gate > 0 and ekf.initialized and ekf.n_extra and ekf.nis(meas[0][0], meas[0][1], sens[0]) > hold_gate:
                hold = True
                mode = "vision-unexplained"
            if not adaptive and in_grasp and last_tactile is not None and t - last_tactile[0] <= stale_ns:
                j = last_tactile[1]
                meas.append((tactile.T_wrist_object[j], Rt))
                sens.append(None)
                mode = "vision+tactile"
        elif kind == 2 and tactile.valid[i] and in_grasp:
            meas.append((tactile.T_wrist_object[i], tactile_R(i)))
            sens.append(None)
            ci = adaptive and params.tactile_update == "ci"
            last_tactile = (t, i)
            mode = "tactile"
            if not adaptive and last_vision is not None and t - last_vision[0] <= stale_ns:
                j = last_vision[1]
                meas.append((vision.T_wrist_object[j], Rv))
                sens.append(None)
                mode = "tactile+vision"

        if meas:
            if not ekf.initialized and not adaptive:
                T0, R0 = meas[0]
                ekf.init(T0, R0)  # the paper's filter starts at its first reading
                meas, sens = meas[1:], sens[1:]
            elif not ekf.initialized:
                ekf.init(meas[0][0], np.diag(hi**2))  # a vague prior there, then the update
            if ci and ekf.initialized:
                ekf.update_ci(*meas[0])
                meas, sens = [], []
            ekf.update(meas, sens, hold_extra=hold)
            last_meas_t = t
        if not ekf.initialized:
            continue
        fresh = last_meas_t is not None and t - last_meas_t <= (coast_ns if held else coast_free_ns)
        out_t[k_out] = t
        if fresh:
            out_T[k_out], out_P[k_out] = ekf.T, ekf.P[:6, :6]
        out_valid[k_out] = fresh
        out_mode.append(mode or ("predicted" if fresh else "lost"))
        out_bias[k_out] = ekf.extra[:n_depth]
        if smooth:
            post.set(k_out, ekf.T, ekf.extra, ekf.P)
            prior.set(k_out, *(before or (ekf.T, ekf.extra, ekf.P)))
            F_hist[k_out] = F_k
        k_out += 1

    if k_out == 0:
        return EstimateTrack.empty(name)
    if smooth:
        sm = _rts(StepStates(prior.T[:k_out], prior.extra[:k_out], prior.P[:k_out]), F_hist[:k_out],
                  StepStates(post.T[:k_out], post.extra[:k_out], post.P[:k_out]))
        ok = out_valid[:k_out]
        out_T[:k_out][ok], out_P[:k_out][ok] = sm.T[ok], sm.P[ok][:, :6, :6]
        out_bias[:k_out][ok] = sm.extra[ok][:, :n_depth]
    # several events can share a timestamp: keep the last state at each time
    t_arr = out_t[:k_out]
    keep = np.r_[t_arr[1:] != t_arr[:-1], True]
    idx = np.flatnonzero(keep)
    # the model-scale states: along the ray ("depth_bias"), or per model axis (real / model - 1)
    names = ["depth_bias"] if n_depth == 1 else [f"model_scale_{a}" for a in "xyz"][:n_depth]
    extra = {nm: out_bias[idx, j] for j, nm in enumerate(names)}
    return EstimateTrack(
        estimator=name,
        t_ns=t_arr[idx],
        T_wrist_object=out_T[idx],
        valid=out_valid[idx],
        cov=out_P[idx],
        confidence=np.where(out_valid[idx], 1.0, 0.0),
        mode=[out_mode[k] for k in idx],
        extra=extra,
    )
