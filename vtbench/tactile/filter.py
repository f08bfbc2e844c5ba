"""Bootstrap particle filter over object poses in the wrist frame (paper Algorithm 1).

Each particle is a pose x = [q, t] (eq. 1) of the object in the wrist frame: a unit
quaternion ``q`` (scalar last) and a translation ``t``. One step (a hand sample):

3. system model: x_i(t) = U_t [+] x_i(t-1) [+] v_i, with U_t the mean displacement of the
   fingers in contact and v_i ~ N(0, s^2 diag(process_sigma_t^2 I, process_sigma_r^2 I)) in the
   tangent space of ``docs/conventions.md`` (rotation noise applied in the wrist frame;
   s = sqrt(dt / process_interval_s), dt the time since the previous sample);
5. weight update: log W_i += log measurement(y(t) | x_i(t)) (eqs. 2-5), applied in stages
   when it is so sharp that few particles would survive (progressive correction);
6. normalisation (log-sum-exp);
7. systematic resampling when N_eff = 1 / sum W_i^2 <= resample_threshold * N_p.

The estimate is the weighted mean pose (arithmetic mean of translations, Markley's
eigenvector mean of the quaternions, sign-invariant) with the weighted 6x6 covariance of
``x_i [-] mean``.

Random numbers: each hand sample k draws from a generator of its own, seeded by (seed, k)
(:func:`sample_generator`), so two runs with one seed whose inputs differ at a few samples draw
the same process noise and resampling uniforms at every sample, however many draws the other
samples took (common random numbers); their particle sets still part once a resampling decision
differs (measured in ``docs/tactile.md``, Filter, point 7)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vtbench import pose
from vtbench.tactile import kernels
from vtbench.tactile.measurement import Measurement, MeasurementModel
from vtbench.tactile.params import TactileParams

Array = NDArray[np.float64]


# -- vectorised quaternion helpers (scalar last, [x, y, z, w]) ---------------------------------
def quat_to_matrix(q: Array) -> Array:
    """(N, 4) unit quaternions -> (N, 3, 3) rotation matrices."""
    x, y, z, w = q.T
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    R = np.empty((len(q), 3, 3))
    R[:, 0, 0] = 1 - 2 * (yy + zz)
    R[:, 0, 1] = 2 * (xy - wz)
    R[:, 0, 2] = 2 * (xz + wy)
    R[:, 1, 0] = 2 * (xy + wz)
    R[:, 1, 1] = 1 - 2 * (xx + zz)
    R[:, 1, 2] = 2 * (yz - wx)
    R[:, 2, 0] = 2 * (xz - wy)
    R[:, 2, 1] = 2 * (yz + wx)
    R[:, 2, 2] = 1 - 2 * (xx + yy)
    return R


def quat_mul(a: Array, b: Array) -> Array:
    """Hamilton product a * b of (N, 4) or (4,) quaternions (rotation b first, then a)."""
    ax, ay, az, aw = np.moveaxis(np.asarray(a, dtype=float), -1, 0)
    bx, by, bz, bw = np.moveaxis(np.asarray(b, dtype=float), -1, 0)
    return np.stack(
        [aw * bx + ax * bw + ay * bz - az * by,
         aw * by - ax * bz + ay * bw + az * bx,
         aw * bz + ax * by - ay * bx + az * bw,
         aw * bw - ax * bx - ay * by - az * bz], axis=-1)  # fmt: skip


def rotvec_to_quat(v: Array) -> Array:
    """(N, 3) rotation vectors -> (N, 4) quaternions."""
    v = np.asarray(v, dtype=float)
    a = np.linalg.norm(v, axis=-1, keepdims=True)
    s = np.where(a > 1e-12, np.sin(a / 2) / np.maximum(a, 1e-300), 0.5)
    return np.concatenate([v * s, np.cos(a / 2)], axis=-1)


def quat_to_rotvec(q: Array) -> Array:
    """(N, 4) unit quaternions -> (N, 3) rotation vectors (angle in [0, pi])."""
    q = np.where(q[..., 3:4] < 0, -q, q)
    v = q[..., :3]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    ang = 2 * np.arctan2(s, q[..., 3:4])
    return v * np.where(s > 1e-12, ang / np.maximum(s, 1e-300), 2.0)


def markley_mean(q: Array, w: Array) -> Array:
    """Weighted quaternion mean (Markley et al. 2007): the top eigenvector of sum w q q^T."""
    return _top_eigenvector((q * w[:, None]).T @ q)


def _top_eigenvector(M: Array) -> Array:
    """The unit eigenvector of the largest eigenvalue of the symmetric 4x4 ``M``, scalar part >= 0."""
    vals, vecs = np.linalg.eigh(M)
    m = vecs[:, -1]
    return -m if m[3] < 0 else m


def sample_generator(seed: int, k: int) -> np.random.Generator:
    """The generator of hand sample ``k`` (>= 0) of a filter seeded ``seed`` (>= 0): independent
    streams for every (seed, k), the same stream whatever happened at other samples."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(k)]))


def systematic_resample(weights: ArrayLike, rng: np.random.Generator) -> NDArray[np.int64]:
    """Systematic resampling: indices (N,) of normalised ``weights`` (N,), one uniform draw."""
    w = np.asarray(weights, dtype=float)
    n = len(w)
    c = np.cumsum(w)
    c[-1] = 1.0
    u = (rng.random() + np.arange(n)) / n
    return np.minimum(np.searchsorted(c, u, side="right"), n - 1)


def effective_sample_size(weights: ArrayLike) -> float:
    """N_eff = 1 / sum(w^2) of normalised weights."""
    w = np.asarray(weights, dtype=float)
    return float(1.0 / np.sum(w * w))


class ParticleFilter:
    """Algorithm 1. Particles: quaternions ``q`` (N, 4), translations ``t`` (N, 3) of
    ``T_wrist_object``; normalised log weights ``logw`` (N,)."""

    def __init__(self, model: MeasurementModel, params: TactileParams, rng: np.random.Generator) -> None:
        self.model = model
        self.p = params
        self.rng = rng
        n = params.n_particles
        self.q = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
        self.t = np.zeros((n, 3))
        self.logw = np.full(n, -np.log(n))
        self.resampled = False
        self.stages = 0  # likelihood stages used by the last update (progressive correction)
        self._w: Array | None = None  # exp(logw), computed once per assignment of logw
        self._w_of: Array | None = None
        self._noise = np.empty((2, n, 3))  # the system model's standard normal draws
        self._R = np.empty((n, 3, 3))  # the rotations of the update's likelihood (at N = 10000 a fresh
        # array a step costs about 0.2 ms of page faults)

    @property
    def n(self) -> int:
        return len(self.t)

    @property
    def R(self) -> Array:
        """(N, 3, 3) particle rotations (compiled :func:`quat_to_matrix`), a new array."""
        return self._rotations(np.empty((self.n, 3, 3)))

    def _rotations(self, out: Array) -> Array:
        """The particles' rotations written into ``out`` (N, 3, 3)."""
        kernels.quat_to_matrix(np.ascontiguousarray(self.q, dtype=np.float64), out)
        return out

    @property
    def weights(self) -> Array:
        """(N,) normalised weights exp(logw), computed once for each new ``logw`` array (the
        filter always assigns a new array, never changes one in place)."""
        if self._w is None or self._w_of is not self.logw:
            self._w, self._w_of = np.exp(self.logw), self.logw
        return self._w

    def initialise(self, T_prior: ArrayLike) -> None:
        """Line 2: x_i(0) = prior [+] N(0, diag(init_sigma_t^2 I, init_sigma_r^2 I)), W_i = 1/N_p."""
        x = pose.to_vec7(np.asarray(T_prior, dtype=float))
        n = self.n
        rv = self.rng.normal(0.0, self.p.init_sigma_r, (n, 3))
        dt = self.rng.normal(0.0, self.p.init_sigma_t, (n, 3))
        self.q = quat_mul(rotvec_to_quat(rv), x[:4])
        self.t = x[4:] + dt
        self.logw = np.full(n, -np.log(n))

    def predict(self, u_t: ArrayLike | None = None, noise_scale: float = 1.0) -> None:
        """Line 3, the system model: translate by the input U_t (3,) [m], add process noise
        (the sigmas times ``noise_scale``: ``sqrt(dt / process_interval_s)`` for a step of dt s,
        :func:`vtbench.tactile.estimator.process_noise_scale`).
        The noise is the generator's standard normal draws scaled, translation first, and
        applied in one compiled pass (the same numbers as ``rng.normal(0, sigma, (N, 3))``)."""
        n, p = self.n, self.p
        if u_t is not None:
            self.t = self.t + np.asarray(u_t, dtype=float)
        st, sr = p.process_sigma_t * noise_scale, p.process_sigma_r * noise_scale
        if not (st > 0 or sr > 0):
            return
        if self._noise.shape[1] != n:
            self._noise = np.empty((2, n, 3))
        g = self._noise[:2 if st > 0 and sr > 0 else 1]
        self.rng.standard_normal(out=g)
        self.t = np.ascontiguousarray(self.t, dtype=np.float64)
        self.q = np.ascontiguousarray(self.q, dtype=np.float64)  # boxplus: rotation on the left (wrist frame)
        kernels.system_noise(self.t, self.q, g[0] if st > 0 else g[:0].reshape(0, 3), st,
                             g[-1] if sr > 0 else g[:0].reshape(0, 3), sr)

    def update(self, m: Measurement, power: float = 1.0) -> None:
        """Lines 5-6: weight update in log space and normalisation; the likelihood raised to
        ``power`` in (0, 1] (tempering for measurement errors correlated between samples,
        ``TactileParams.measurement_correlation_s``; 1 = Algorithm 1).

        With ``anneal_ess > 0`` a likelihood so sharp that it would leave fewer than
        ``anneal_ess * N_p`` effective particles (typically the first contact, the prior being
        much wider than sigma_c) is applied in stages (progressive correction, Oudjane & Musso
        2000): the largest exponent b that keeps N_eff at that level, then systematic
        resampling with a regularisation kernel (:meth:`_regularise`), then the rest of the
        exponent on the moved particles. The product of the stages is the full likelihood; only the Monte Carlo
        degeneracy (a handful of survivors deciding the unconstrained axes) is avoided."""
        p = self.p
        remaining = 1.0
        stages = p.anneal_stages if p.anneal_ess > 0 else 1
        self.stages = 0
        for stage in range(stages):
            if self._R.shape[0] != self.n:
                self._R = np.empty((self.n, 3, 3))
            ll = self.model.log_likelihood(self._rotations(self._R), self.t, m, self.weights)
            if power != 1.0:
                ll = power * ll
            lw = self.logw + remaining * ll  # the whole rest of the exponent: taken unless too sharp
            mx = np.max(lw)
            w = np.exp(lw - mx)
            beta = remaining if stage == stages - 1 else self._largest_exponent(ll, remaining, w)
            if beta != remaining:
                lw = self.logw + beta * ll
                mx = np.max(lw)
                w = np.exp(lw - mx)
            self.stages += 1
            if not np.isfinite(mx):  # every particle impossible: keep the previous weights
                return
            self.logw = lw - (mx + np.log(np.sum(w)))
            remaining -= beta
            if remaining <= 1e-9:
                return
            q_m, t_m, cov = self._mean_cov()
            idx = systematic_resample(self.weights, self.rng)
            self.q, self.t = self.q[idx], self.t[idx]
            self.logw = np.full(self.n, -np.log(self.n))
            self._regularise(q_m, t_m, cov)

    def _largest_exponent(self, ll: Array, remaining: float, w_rest: Array) -> float:
        """Largest b in (0, remaining] with N_eff(logw + b ll) >= anneal_ess * N_p (bisection);
        ``w_rest`` (N,) the unnormalised weights exp(lw - max lw) at b = remaining."""
        target = self.p.anneal_ess * self.n

        def ess(w: Array) -> float:
            return float(w.sum() ** 2 / np.sum(w * w))

        def ess_at(b: float) -> float:
            lw = self.logw + b * ll
            return ess(np.exp(lw - np.max(lw)))

        if not np.all(np.isfinite(ll)) or ess(w_rest) >= target:
            return remaining
        lo, hi = 0.0, remaining
        for _ in range(20):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if ess_at(mid) >= target else (lo, mid)
        return max(lo, remaining * 1e-3)

    def _regularise(self, q_m: Array, t_m: Array, cov: Array) -> None:
        """Regularised resampling with shrinkage (Liu & West 2001): in the tangent space around
        the weighted mean (quaternion ``q_m`` (4,), translation ``t_m`` (3,)),
        ``delta' = a delta + h eps``, eps ~ N(0, cov),
        ``a = sqrt(1 - h^2)``, h = (4 / (N (d + 2)))^(1 / (d + 4)), d = 6 (Silverman's rule).
        Mean and covariance of the set are kept; duplicates spread along the axes the
        likelihood left wide (the unconstrained ones) and barely along the pinned ones."""
        n, d = self.n, 6
        h = (4.0 / (n * (d + 2))) ** (1.0 / (d + 4))
        a = np.sqrt(1.0 - h * h)
        q_inv = q_m * np.array([-1.0, -1.0, -1.0, 1.0])
        delta = np.concatenate([self.t - t_m, quat_to_rotvec(quat_mul(self.q, q_inv))], axis=1)
        vals, vecs = np.linalg.eigh(0.5 * (cov + cov.T))
        L = vecs * np.sqrt(np.clip(vals, 0.0, None))
        delta = a * delta + h * (self.rng.standard_normal((n, d)) @ L.T)
        self.t = t_m + delta[:, :3]
        self.q = quat_mul(rotvec_to_quat(delta[:, 3:]), q_m)
        self.q /= np.linalg.norm(self.q, axis=1, keepdims=True)

    def ess(self) -> float:
        return effective_sample_size(self.weights)

    def resample_if_needed(self) -> bool:
        """Line 7: systematic resampling when N_eff <= threshold * N_p."""
        self.resampled = False
        if self.ess() <= self.p.resample_threshold * self.n:
            idx = systematic_resample(self.weights, self.rng)
            self.q = self.q[idx]
            self.t = self.t[idx]
            self.logw = np.full(self.n, -np.log(self.n))
            self.resampled = True
        return self.resampled

    def _mean_cov(self) -> tuple[Array, Array, Array]:
        """Weighted mean quaternion (4,) (``qw >= 0``), translation (3,) and the 6x6 covariance
        in ``[t, rotvec]`` tangent space."""
        w = self.weights
        q = np.ascontiguousarray(self.q, dtype=np.float64)
        t = np.ascontiguousarray(self.t, dtype=np.float64)
        Mq, t_m, cov = np.empty((4, 4)), np.empty(3), np.empty((6, 6))
        kernels.weighted_moments(q, t, w, Mq, t_m)
        q_m = _top_eigenvector(Mq)  # markley_mean
        kernels.tangent_covariance(q, t, w, q_m, t_m, cov)  # of x_i [-] mean
        return q_m, t_m, cov

    def estimate(self) -> tuple[Array, Array]:
        """Weighted mean pose (4, 4) and its 6x6 covariance in ``[t, rotvec]`` tangent space."""
        q_m, t_m, cov = self._mean_cov()
        T = np.eye(4)
        R = np.empty((1, 3, 3))
        kernels.quat_to_matrix(q_m[None], R)
        T[:3, :3] = R[0]
        T[:3, 3] = t_m
        return T, cov

    def step(self, m: Measurement, u_t: ArrayLike | None = None, power: float = 1.0,
             noise_scale: float = 1.0, rng: np.random.Generator | None = None) -> tuple[Array, Array, float]:
        """One hand sample: predict (process noise times ``noise_scale``), update (likelihood
        to ``power``), estimate, resample. Returns (T_mean, cov, ESS); the estimate and ESS are
        those of the weighted set before resampling. ``rng``: this sample's generator
        (:func:`sample_generator`; it then stays the filter's), else the filter's own."""
        if rng is not None:
            self.rng = rng
        self.predict(u_t, noise_scale)
        self.update(m, power)
        T, cov = self.estimate()
        e = self.ess()
        self.resample_if_needed()
        return T, cov, e
