"""The optimised measurement model (fused grid lookup, exact culling) against a straightforward
reference: a loop over particles and sensors, float64 trilinear interpolation of the grid's
node values written out corner by corner, no culling."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation
from scipy.special import log_ndtr

from vtbench.tactile.measurement import Measurement, MeasurementModel
from vtbench.tactile.params import TactileParams
from vtbench.tactile.sdf import FclSDF, GridSDF, Open3dSDF, to_object_frame

RTOL = 1e-6  # stated tolerance: |ll - ll_ref| <= RTOL * max(|ll_ref|, 1) for every particle


def ref_distance_normal(g: GridSDF, q: np.ndarray) -> tuple[float, np.ndarray]:
    """Trilinear interpolation of g.values at one object-frame point q (3,), float64, and the
    normalised gradient of the interpolant; outside the grid: d(clamp) + |q - clamp|."""
    hi = g.origin + (np.array(g.values.shape) - 1) * g.resolution
    qc = np.clip(q, g.origin, hi)
    extra = float(np.linalg.norm(q - qc))
    u = (qc - g.origin) / g.resolution
    i = np.minimum(np.floor(u).astype(int), np.array(g.values.shape) - 2)
    f = u - i
    c = g.values[i[0]:i[0] + 2, i[1]:i[1] + 2, i[2]:i[2] + 2].astype(np.float64)
    d, grad = 0.0, np.zeros(3)
    for a in (0, 1):
        for b in (0, 1):
            for e in (0, 1):
                wx, wy, wz = (f[0] if a else 1 - f[0]), (f[1] if b else 1 - f[1]), (f[2] if e else 1 - f[2])
                sx, sy, sz = (1 if a else -1), (1 if b else -1), (1 if e else -1)
                d += wx * wy * wz * c[a, b, e]
                grad += c[a, b, e] * np.array([sx * wy * wz, wx * sy * wz, wx * wy * sz])
    if extra > 0:
        grad = (q - qc) / extra
    return d + extra, grad / max(np.linalg.norm(grad), 1e-12)


def reference_log_likelihood(g: GridSDF, p: TactileParams, R: np.ndarray, t: np.ndarray, m: Measurement) -> np.ndarray:
    """Eqs. 2-5 plus the floating and sphere-collision penalties, particle by particle."""
    c = m.contacts
    cen, rad, owner = m.boxes.sample_spheres(p.collision_spacing, min_radius=p.sigma_collision)
    out = np.zeros(len(t))
    for i in range(len(t)):
        Ri, ti = R[i], t[i]
        ll, dmin = 0.0, np.inf
        for s in m.free_points:
            d, _ = ref_distance_normal(g, Ri.T @ (s - ti))
            ll += float(log_ndtr(d / p.sigma_nc))  # eq. 2
            dmin = min(dmin, d)
        for k in range(len(c)):
            d, n_out = ref_distance_normal(g, Ri.T @ (c.points[k] - ti))
            alpha = np.arccos(np.clip(-(n_out @ (Ri.T @ c.normals[k])), -1, 1))
            ll += -0.5 * (d / p.sigma_c) ** 2 - 0.5 * (alpha / p.sigma_a) ** 2  # eqs. 3, 4
            dmin = min(dmin, d)
        if len(c) and dmin > p.float_tolerance:
            ll -= p.float_log_penalty
        depth = np.zeros(len(m.boxes))
        for s in range(len(cen)):
            d, _ = ref_distance_normal(g, Ri.T @ (cen[s] - ti))
            depth[owner[s]] = max(depth[owner[s]], rad[s] - d)
        ll -= 0.5 * np.sum((depth / p.sigma_collision) ** 2)
        out[i] = ll
    return out


@pytest.fixture(scope="module")
def scene():
    from vtbench.bench.tactile import _scene

    sc = _scene()
    g = GridSDF.build(sc["mesh"], 0.002, 0.04)
    return sc, g


def _particles(T: np.ndarray, n: int, seed: int, sigma_t: float, sigma_r: float) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    R = (Rotation.from_rotvec(rng.normal(0, sigma_r, (n, 3))) * Rotation.from_matrix(T[:3, :3])).as_matrix()
    return R, T[:3, 3] + rng.normal(0, sigma_t, (n, 3))


@pytest.mark.parametrize("spread", [(0.0005, 0.003), (0.004, 0.03), (0.03, 0.3)])
def test_fused_grid_model_matches_reference(scene, spread, monkeypatch) -> None:
    """Random particles tight around the true pose (the exact culling drops 18 of the 57
    points: the reference keeps them all), near it, and far from it (points outside the grid,
    deep penetrations)."""
    sc, g = scene
    from vtbench.tactile import kernels

    queried: list[int] = []
    fused = kernels.grid_log_likelihood
    monkeypatch.setattr(kernels, "grid_log_likelihood", lambda F, pts, *a: (queried.append(len(pts)), fused(F, pts, *a))[1])
    m = sc["measurement"]
    p = TactileParams(collision="sdf")
    R, t = _particles(sc["T_true"], 40, seed=int(spread[0] * 1e4), sigma_t=spread[0], sigma_r=spread[1])
    R[0], t[0] = sc["T_true"][:3, :3], sc["T_true"][:3, 3]
    w = np.full(len(t), 0.1)
    w[0] = 1.0
    got = MeasurementModel(g, p).log_likelihood(R, t, m, w)
    want = reference_log_likelihood(g, p, R, t, m)
    assert np.all(np.isfinite(want))
    if spread[0] > 0.01:
        assert want.min() < -50  # the far particles do collide
    n_all = len(m.free_points) + len(m.contacts) + len(m.boxes.sample_spheres(p.collision_spacing,
                                                                               min_radius=p.sigma_collision)[0])
    assert queried == [n_all - 18] if spread[0] < 0.001 else queried == [n_all]
    err = np.abs(got - want) / np.maximum(np.abs(want), 1.0)
    assert err.max() < RTOL, (err.max(), got[:4], want[:4])


def test_particle_query_backends_agree_with_separate_calls(scene) -> None:
    """particle_query == signed_distance of every transformed point and surface_normal of the
    requested ones, for each backend (the fcl one shares its nearest points)."""
    sc, g = scene
    box = trimesh.creation.box([0.06, 0.158, 0.21])
    R, t = _particles(sc["T_true"], 6, seed=3, sigma_t=0.01, sigma_r=0.1)
    pts = sc["measurement"].free_points[:8]
    for sdf in (g, Open3dSDF(box), FclSDF(box)):
        d, nrm = sdf.particle_query(R, t, pts, slice(2, 5))
        po = to_object_frame(R, t, pts)
        np.testing.assert_allclose(d, sdf.signed_distance(po.reshape(-1, 3)).reshape(6, 8), atol=1e-9, err_msg=sdf.name)
        np.testing.assert_allclose(nrm, sdf.surface_normal(po[:, 2:5].reshape(-1, 3)).reshape(6, 3, 3), atol=1e-6,
                                   err_msg=sdf.name)
        assert d.dtype == np.float64 and nrm.shape == (6, 3, 3)


def test_grid_lookup_matches_reference_pointwise(scene) -> None:
    """GridSDF.signed_distance / surface_normal against the corner-by-corner float64 formula,
    inside and outside the grid: within 1e-8 m and 1e-5 (normals)."""
    _, g = scene
    rng = np.random.default_rng(5)
    P = rng.uniform(-0.2, 0.2, (300, 3))
    ref = [ref_distance_normal(g, q) for q in P]
    np.testing.assert_allclose(g.signed_distance(P), [r[0] for r in ref], atol=1e-8)
    np.testing.assert_allclose(g.surface_normal(P), [r[1] for r in ref], atol=1e-5)


def test_compiled_log_ndtr_matches_scipy() -> None:
    """The kernel's log of the normal CDF (eq. 2) against scipy's, both tails."""
    from vtbench.tactile.kernels import log_ndtr as compiled

    z = np.concatenate([np.linspace(-60, 40, 2001), [-20.0, -19.999, 0.0, 1e-9, -1e-9, 8.0, 38.0]])
    got = np.array([compiled(float(v)) for v in z])
    np.testing.assert_allclose(got, log_ndtr(z), rtol=1e-12, atol=1e-300)


def test_tabulated_eq2_term_matches_scipy() -> None:
    """Eq. 2's term in the likelihood pass (cubic Hermite pieces of log Phi on [-20, 8]) against
    scipy's log_ndtr: within 5e-11 absolute on the table (at the nodes, inside pieces, at both
    ends), 0 beyond 8 sigma_nc, the exact function below -20, NaN for NaN."""
    from vtbench.tactile.kernels import _log_p_free

    sigma = 0.002
    z = np.concatenate([np.random.default_rng(5).uniform(-20, 8, 20_000), np.arange(-20, 8 + 1e-9, 1 / 64),
                        [-20.0, -19.9999999, 0.0, 7.9999999, 8.0]])
    got = np.array([_log_p_free(float(v) * sigma, sigma) for v in z])
    assert np.max(np.abs(got - log_ndtr(z))) < 5e-11
    beyond = np.array([_log_p_free(v * sigma, sigma) for v in (8.0000001, 9.0, 40.0)])
    assert np.all(beyond == 0.0) and np.all(log_ndtr(np.array([8.0000001, 9.0, 40.0])) > -1e-15)
    tail = np.array([-20.0000001, -25.0, -60.0])
    np.testing.assert_allclose([_log_p_free(v * sigma, sigma) for v in tail], log_ndtr(tail), rtol=1e-12)
    assert np.isnan(_log_p_free(float("nan"), sigma))


def test_compiled_acos_matches_numpy() -> None:
    """The likelihood pass's arccos (eq. 4, in arithmetic that vectorises) within 1e-15 of
    numpy's on [-1, 1], exact at the ends and at 0."""
    from vtbench.tactile.kernels import acos

    x = np.concatenate([np.linspace(-1, 1, 200_001), 1 - np.logspace(-16, 0, 500), -1 + np.logspace(-16, 0, 500),
                        [0.5, -0.5, 0.5000000001, np.nextafter(0.5, 0)]])
    got = np.array([acos(float(v)) for v in x])
    assert np.max(np.abs(got - np.arccos(x))) <= 1e-15
    assert acos(1.0) == 0.0 and acos(-1.0) == np.pi and acos(0.0) == np.pi / 2


@pytest.mark.parametrize("backend", ["open3d", "fcl"])
def test_compiled_assembly_matches_numpy_formulas_on_other_backends(scene, backend) -> None:
    """The compiled likelihood assembly against the numpy weight functions (eqs. 2-4, the
    floating and per-box collision penalties) on the distances of the open3d / fcl backends
    (their (N, P) arrays reach the kernel as transposed, non-contiguous views)."""
    from vtbench.tactile.measurement import (
        log_p_angle,
        log_p_contact,
        log_p_noncontact,
        normal_angle,
    )

    sc, _ = scene
    box = trimesh.creation.box([0.06, 0.158, 0.21])
    sdf = Open3dSDF(box) if backend == "open3d" else FclSDF(box)
    m = sc["measurement"]
    p = TactileParams(collision="sdf")
    R, t = _particles(sc["T_true"], 7, seed=9, sigma_t=0.004, sigma_r=0.03)
    got = MeasurementModel(sdf, p).log_likelihood(R, t, m, np.ones(len(t)))
    # the same without culling, in numpy
    c = m.contacts
    cen, rad, owner = m.boxes.sample_spheres(p.collision_spacing, min_radius=p.sigma_collision)
    M, K = len(m.free_points), len(c)
    d, n_obj = sdf.particle_query(R, t, np.concatenate([m.free_points, c.points, cen]), slice(M, M + K))
    n_sen = np.einsum("nji,kj->nki", R, c.normals)  # R_i^T n
    want = (log_p_noncontact(d[:, :M], p.sigma_nc).sum(1) + log_p_contact(d[:, M:M + K], p.sigma_c).sum(1)
            + log_p_angle(normal_angle(n_obj, n_sen), p.sigma_a).sum(1)
            - p.float_log_penalty * (d[:, :M + K].min(1) > p.float_tolerance))
    depth = np.zeros((len(t), len(m.boxes)))
    for s in range(len(cen)):
        depth[:, owner[s]] = np.maximum(depth[:, owner[s]], rad[s] - d[:, M + K + s])
    want -= 0.5 * np.sum((depth / p.sigma_collision) ** 2, axis=1)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)


def test_fused_filter_estimates_unchanged_in_distribution(scene) -> None:
    """20 seeds of the filter on the bench scene (prior 1 cm / 3 deg off): the mean error of
    the fused path's estimates agrees with the generic path's within its standard error."""
    from vtbench import pose
    from vtbench.bench.tactile import GenericPath
    from vtbench.tactile.filter import ParticleFilter

    sc, g = scene
    p = TactileParams(n_particles=300)
    errs: dict[str, list[float]] = {"fused": [], "generic": []}
    axis_err: dict[str, list[np.ndarray]] = {"fused": [], "prior": []}
    for seed in range(20):
        rng = np.random.default_rng(1000 + seed)
        prior = pose.boxplus(sc["T_true"], np.r_[rng.normal(0, 0.01, 3), rng.normal(0, np.radians(3), 3)])
        for name, sdf in (("fused", g), ("generic", GenericPath(g))):
            pf = ParticleFilter(MeasurementModel(sdf, p), p, np.random.default_rng(seed))
            pf.initialise(prior)
            for _ in range(8):
                T, _, _ = pf.step(sc["measurement"])
            errs[name].append(float(np.linalg.norm(pose.boxminus(T, sc["T_true"])[:3])))
            if name == "fused":
                axis_err["fused"].append(np.abs(pose.boxminus(T, sc["T_true"])[:3]))
        axis_err["prior"].append(np.abs(pose.boxminus(prior, sc["T_true"])[:3]))
    a, b = np.array(errs["fused"]), np.array(errs["generic"])
    se = a.std(ddof=1) / np.sqrt(len(a))
    assert abs(a.mean() - b.mean()) <= se, (a.mean(), b.mean(), se)
    # and the filter does improve on the prior along the squeezed axis (x)
    assert np.mean(axis_err["fused"], axis=0)[0] < 0.5 * np.mean(axis_err["prior"], axis=0)[0]


def test_compiled_step_helpers_match_numpy_reference() -> None:
    from vtbench.tactile import kernels
    from vtbench.tactile.filter import quat_mul, quat_to_matrix, quat_to_rotvec, rotvec_to_quat

    rng = np.random.default_rng(3)
    q = Rotation.random(50, random_state=4).as_quat()
    t = rng.normal(size=(50, 3))
    R = np.empty((50, 3, 3))
    kernels.quat_to_matrix(q, R)
    np.testing.assert_allclose(R, quat_to_matrix(q), atol=1e-14)
    rv = rng.normal(0, 0.3, (50, 3))
    rv[0] = 0.0
    q2 = q.copy()  # the rotation of the system model alone (sigma_r 1: the draws themselves)
    kernels.system_noise(t.copy(), q2, np.empty((0, 3)), 0.0, rv, 1.0)
    want = quat_mul(rotvec_to_quat(rv), q)
    np.testing.assert_allclose(q2, want / np.linalg.norm(want, axis=1, keepdims=True), atol=1e-14)
    q_m, t_m = q[7], t[7]
    w = rng.uniform(0, 1, 50)
    w /= w.sum()
    cov, Mq, t_w = np.empty((6, 6)), np.empty((4, 4)), np.empty(3)
    kernels.tangent_covariance(q, t, w, q_m, t_m, cov)
    D = np.concatenate([t - t_m, quat_to_rotvec(quat_mul(q, q_m * np.array([-1.0, -1, -1, 1])))], axis=1)
    np.testing.assert_allclose(cov, (D * w[:, None]).T @ D, atol=1e-12)
    kernels.weighted_moments(q, t, w, Mq, t_w)
    np.testing.assert_allclose(Mq, (q * w[:, None]).T @ q, atol=1e-14)
    np.testing.assert_allclose(t_w, w @ t, atol=1e-14)


def test_system_noise_is_the_generators_normal_draws() -> None:
    """The compiled system model (standard normal draws into a buffer, scaled in the kernel)
    moves the particles exactly as ``rng.normal(0, sigma, (N, 3))`` added in numpy does."""
    from vtbench.tactile import kernels
    from vtbench.tactile.filter import quat_mul, rotvec_to_quat

    n = 64
    q = Rotation.random(n, random_state=5).as_quat()
    t = np.random.default_rng(6).normal(size=(n, 3))
    ref = np.random.default_rng(7)
    t_want = t + ref.normal(0.0, 0.0005, (n, 3))
    q_want = quat_mul(rotvec_to_quat(ref.normal(0.0, 0.003, (n, 3))), q)
    q_want /= np.linalg.norm(q_want, axis=1, keepdims=True)
    g = np.random.default_rng(7).standard_normal((2, n, 3))
    t_got, q_got = t.copy(), q.copy()
    kernels.system_noise(t_got, q_got, g[0], 0.0005, g[1], 0.003)
    np.testing.assert_array_equal(t_got, t_want)
    np.testing.assert_allclose(q_got, q_want, atol=1e-15)


def test_pose_spread_matches_numpy() -> None:
    from vtbench.tactile import kernels

    rng = np.random.default_rng(8)
    R = Rotation.from_rotvec(rng.normal(0, 0.2, (40, 3))).as_matrix()
    t = rng.normal(0, 0.01, (40, 3))
    dt, chord = kernels.pose_spread(R, t, 3)
    theta = Rotation.from_matrix(R @ R[3].T).magnitude()
    assert np.isclose(dt, np.linalg.norm(t - t[3], axis=1).max(), rtol=1e-12)
    assert np.isclose(chord, (2 * np.sin(theta / 2)).max(), rtol=1e-9)
