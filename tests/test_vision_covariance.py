"""The tracker's pose covariance on hand-built point sets, against independent computations:
one measurement per flow patch (``cell_points``), the Gauss-Newton covariance of the points
(``pnp_covariance``, against the closed-form pinhole Jacobian) and the shared flow-field error
(``flow_field_covariance``, against the depth change an image expansion means); the covariance
grows along the weakly observed direction when the points cover a small patch or most of the
object is hidden. No rendering: fast."""

from __future__ import annotations

import numpy as np

from vtbench import pose
from vtbench.vision.detector import pnp_covariance, project, projection_jacobian
from vtbench.vision.params import VisionParams
from vtbench.vision.tracker import cell_points, flow_field_covariance

K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
DIST = np.zeros(5)
Z = 0.6  # m, the square's distance from the camera
T = pose.make(np.eye(3), [0.0, 0.0, Z])  # object frame = camera axes, 0.6 m ahead
NOFLOOR = VisionParams(sigma_floor_m=0.0, sigma_floor_rad=0.0)


def _square(half_m: float, n: int, x0: float = 0.0, y0: float = 0.0) -> np.ndarray:
    """An n x n grid of points (n*n, 3, m) on a fronto-parallel square of half-width half_m
    centred at (x0, y0) in the object's z = 0 plane."""
    g = np.linspace(-half_m, half_m, n)
    x, y = np.meshgrid(g + x0, g + y0)
    return np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])


def _analytic_cov(T_cam_obj: np.ndarray, X: np.ndarray, sigma_px: float) -> np.ndarray:
    """sigma^2 (J^T J)^-1 with the closed-form Jacobian of the pinhole projection in the
    ``boxplus`` tangent (``R' = exp(w) R``, ``t' = t + dt``): for p = R X + t, dp/dt = I,
    dp/dw = -[R X]x, du/dp = [[f/z, 0, -f x/z^2], [0, f/z, -f y/z^2]]."""
    J = _analytic_jacobian(T_cam_obj, X)
    return sigma_px**2 * np.linalg.inv(J.T @ J)


def _analytic_jacobian(T_cam_obj: np.ndarray, X: np.ndarray) -> np.ndarray:
    """The closed-form Jacobian (2N, 6) of :func:`_analytic_cov`."""
    R, t = T_cam_obj[:3, :3], T_cam_obj[:3, 3]
    f = K[0, 0]
    rows = []
    for q in np.asarray(X, float) @ R.T:
        x, y, z = q + t
        dudp = np.array([[f / z, 0.0, -f * x / z**2], [0.0, f / z, -f * y / z**2]])
        qx = np.array([[0.0, -q[2], q[1]], [q[2], 0.0, -q[0]], [-q[1], q[0], 0.0]])
        rows.append(dudp @ np.hstack([np.eye(3), -qx]))
    return np.vstack(rows)


def _assert_cov_close(C: np.ndarray, C_ref: np.ndarray, tol: float) -> None:
    """Each entry within ``tol`` of the reference's correlation scale sqrt(C_ii C_jj) (mixed
    units; near-zero off-diagonal entries are compared on that scale, not relatively)."""
    d = np.sqrt(np.diag(C_ref))
    assert np.all(np.abs(C - C_ref) <= tol * np.outer(d, d)), np.max(np.abs(C - C_ref) / np.outer(d, d))


def _sigma_along(C: np.ndarray, u: np.ndarray) -> float:
    u = np.asarray(u, float) / np.linalg.norm(u)
    return float(np.sqrt(u @ C[:3, :3] @ u))


def test_pnp_covariance_matches_the_closed_form_jacobian():
    X = _square(0.05, 9)
    C = pnp_covariance(T, X, K, DIST, 0.7, NOFLOOR, max_points=len(X))
    C_ref = _analytic_cov(T, X, 0.7)
    _assert_cov_close(C, C_ref, 1e-8)
    # the floors are added on the diagonal
    floors = VisionParams(sigma_floor_m=0.002, sigma_floor_rad=0.003)
    C_floor = pnp_covariance(T, X, K, DIST, 0.7, floors, max_points=len(X))
    np.testing.assert_allclose(np.diag(C_floor - C), [0.002**2] * 3 + [0.003**2] * 3, rtol=1e-9)
    np.testing.assert_array_equal(pnp_covariance(T, X, K, DIST, 0.7, VisionParams(), max_points=len(X)), C)


def test_projection_jacobian_with_distortion_matches_central_differences():
    from scipy.spatial.transform import Rotation

    dist = np.array([-0.28, 0.09, 0.0012, -0.0008, -0.01])
    T_tilted = pose.make(Rotation.from_rotvec([0.3, -0.5, 0.2]).as_matrix(), [0.05, -0.03, 0.5])
    X = np.random.default_rng(4).uniform(-0.05, 0.05, (40, 3))
    J = projection_jacobian(T_tilted, X, K, dist)
    h, Jn = 1e-6, np.zeros_like(J)
    for k in range(6):
        d = np.zeros(6)
        d[k] = h
        Jn[:, k] = (project(pose.boxplus(T_tilted, d), X, K, dist) - project(pose.boxplus(T_tilted, -d), X, K, dist)
                    ).ravel() / (2 * h)
    assert np.abs(J - Jn).max() < 1e-6 * np.abs(J).max()


def test_covariance_grows_along_the_ray_on_a_small_patch():
    """The same number of points on a 2 cm patch instead of a 10 cm square (on the optical
    axis): the distance comes from the patch's image size, so its sigma grows by the size ratio
    (5), the tilt's by its square (25); the lateral sigma (f/z per point) does not change. The
    largest translation variance is along the ray."""
    full, patch = _square(0.05, 9), _square(0.01, 9)
    C_full = pnp_covariance(T, full, K, DIST, 1.0, NOFLOOR, max_points=100)
    C_patch = pnp_covariance(T, patch, K, DIST, 1.0, NOFLOOR, max_points=100)
    _assert_cov_close(C_patch, _analytic_cov(T, patch, 1.0), 5e-3)
    ray = T[:3, 3]
    g_ray = _sigma_along(C_patch, ray) / _sigma_along(C_full, ray)
    g_lat = _sigma_along(C_patch, [1.0, 0.0, 0.0]) / _sigma_along(C_full, [1.0, 0.0, 0.0])
    assert np.isclose(g_ray, 5.0, rtol=0.02)
    assert np.isclose(g_lat, 1.0, rtol=0.02)
    assert np.allclose(np.sqrt(np.diag(C_patch)[3:5] / np.diag(C_full)[3:5]), 25.0, rtol=0.02)
    # the largest translation variance is along the ray
    w, V = np.linalg.eigh(C_patch[:3, :3])
    assert abs(V[:, -1] @ ray / np.linalg.norm(ray)) > 0.95


def test_samples_inside_one_flow_patch_count_once():
    """A dense 2 px grid of samples counts as one measurement per cell: its covariance is
    that of one point per cell, not of every sample (which would be 64 times too small)."""
    X = _square(0.05, 101)  # 1 mm apart: ~1 px at 0.6 m
    uv = project(T, X, K, DIST)
    cell = 16.0
    Xc = cell_points(X, uv, cell)
    n_cells = len(np.unique(np.floor(uv / cell), axis=0))
    assert len(Xc) == n_cells
    # each cell's point is one of its samples, nearest the cell's sample centroid
    cells = np.floor(uv / cell).astype(int)
    for p in Xc[:: max(1, len(Xc) // 10)]:
        i = int(np.flatnonzero(np.all(X == p, axis=1))[0])
        same = np.all(cells == cells[i], axis=1)
        d = np.linalg.norm(uv[same] - uv[same].mean(axis=0), axis=1)
        assert np.isclose(np.linalg.norm(uv[i] - uv[same].mean(axis=0)), d.min())
    C_cells = pnp_covariance(T, Xc, K, DIST, 1.0, NOFLOOR, max_points=len(Xc))
    C_all = pnp_covariance(T, X, K, DIST, 1.0, NOFLOOR, max_points=len(X))
    ratio = np.diag(C_cells) / np.diag(C_all)
    assert np.all(ratio > 0.5 * len(X) / len(Xc)) and np.all(ratio < 2.0 * len(X) / len(Xc))


def test_covariance_grows_when_most_of_the_object_is_hidden():
    """Hide all but an L-shaped strip along two edges of the square (flow cells only where it
    is visible): every variance grows, along the ray by more than the lost share of cells
    explains (the visible cells are also lopsided)."""
    X = _square(0.05, 101)
    uv = project(T, X, K, DIST)
    visible = (X[:, 0] > 0.03) | (X[:, 1] > 0.03)  # 36 % of the area, 61 % of the 16 px cells
    C_all = pnp_covariance(T, cell_points(X, uv, 16.0), K, DIST, 1.0, NOFLOOR, max_points=10**6)
    Xv = cell_points(X[visible], uv[visible], 16.0)
    C_vis = pnp_covariance(T, Xv, K, DIST, 1.0, NOFLOOR, max_points=10**6)
    _assert_cov_close(C_vis, _analytic_cov(T, Xv, 1.0), 5e-3)
    share = len(Xv) / len(cell_points(X, uv, 16.0))
    g_ray = (_sigma_along(C_vis, T[:3, 3]) / _sigma_along(C_all, T[:3, 3])) ** 2
    assert g_ray > 1.25 / share
    assert np.all(np.diag(C_vis) > np.diag(C_all))


def test_flow_field_covariance_is_the_depth_an_expansion_means():
    """A fronto-parallel square on the optical axis: an image expansion of e px at the points'
    RMS radius r is a change of distance z e / r (to first order; shifts and rotation move it
    sideways and about the ray). So the field's sigma along the ray is z sigma / r, for the
    whole square and, larger, for a small patch of it."""
    sigma = 0.5
    for half in (0.05, 0.015):
        X = _square(half, 7)
        uv = project(T, X, K, DIST)
        r = float(np.sqrt(np.mean(np.sum((uv - uv.mean(axis=0)) ** 2, axis=1))))
        C = flow_field_covariance(T, X, K, DIST, sigma)
        assert np.isclose(np.sqrt(C[2, 2]), Z * sigma / r, rtol=0.02)
        # a shift of sigma px is a lateral move of z sigma / f, a rotation of sigma / r rad
        assert np.isclose(np.sqrt(C[0, 0]), Z * sigma / K[0, 0], rtol=0.02)
        assert np.isclose(np.sqrt(C[5, 5]), sigma / r, rtol=0.02)
    small = flow_field_covariance(T, _square(0.015, 7), K, DIST, sigma)
    big = flow_field_covariance(T, _square(0.05, 7), K, DIST, sigma)
    assert np.sqrt(small[2, 2]) > 3.0 * np.sqrt(big[2, 2])


def test_flow_field_covariance_against_an_explicit_solve():
    """Off-axis, tilted patch: apply each unit field to the exact projections, solve the pose
    change by least squares with the closed-form Jacobian, and compare sigma^2 G G^T."""
    from scipy.spatial.transform import Rotation

    Tt = pose.make(Rotation.from_rotvec([0.3, -0.4, 0.1]).as_matrix(), [0.05, -0.03, 0.7])
    X = _square(0.02, 6, x0=0.01)
    uv = project(Tt, X, K, DIST)
    c = uv - uv.mean(axis=0)
    r = np.sqrt(np.mean(np.sum(c**2, axis=1)))
    fields = [np.tile([1.0, 0.0], len(X)), np.tile([0.0, 1.0], len(X)), (c / r).ravel(),
              (np.column_stack([-c[:, 1], c[:, 0]]) / r).ravel()]
    J = _analytic_jacobian(Tt, X)
    G = np.column_stack([np.linalg.solve(J.T @ J, J.T @ a) for a in fields])
    _assert_cov_close(flow_field_covariance(Tt, X, K, DIST, 0.8), 0.8**2 * G @ G.T, 5e-3)
