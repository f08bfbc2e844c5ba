"""Pressed sensors as the complement of eq. 2 (``TactileParams.pressed_flags``): hand values,
the flag model's expected log-likelihood on curved faces (analytic signed distances), and the
measurement model's sum against the hand-computed terms."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation
from scipy.stats import norm

from vtbench.tactile.contacts import extract_contacts
from vtbench.tactile.measurement import (
    Measurement,
    MeasurementModel,
    log_p_noncontact,
    log_p_pressed,
)
from vtbench.tactile.params import TactileParams
from vtbench.tactile.sdf import GridSDF, Open3dSDF

SIGMA_NC = 0.002  # the default sigma_nc [m]
PITCH = 0.007913  # ReFlex proximal sensor pitch [m] (../shared/reference)


def test_pressed_flags_default_is_the_paper() -> None:
    assert TactileParams().pressed_flags is False


def test_pressed_term_hand_values() -> None:
    s = SIGMA_NC
    # 0.5 erfc(z / sqrt 2) at z = d / s: d = 0 -> 0.5; d = -s (1 sigma inside) -> 0.8413447461
    got = log_p_pressed(np.array([0.0, -s, s, -2 * s]), s)
    want = np.log([0.5, 0.8413447460685429, 0.15865525393145707, 0.9772498680518208])
    np.testing.assert_allclose(got, want, rtol=1e-12)
    # pressed and not pressed are the two outcomes of one sensor: probabilities sum to 1
    d = np.linspace(-8 * s, 8 * s, 33)
    np.testing.assert_allclose(np.exp(log_p_pressed(d, s)) + np.exp(log_p_noncontact(d, s)), 1.0, rtol=1e-12)
    # far outside the object a pressed sensor stays finite (the erf form gives log 0)
    assert np.isfinite(log_p_pressed(1.0, s))
    assert log_p_pressed(-1.0, s) == 0.0


def _pad_on_sphere(radius: float, depth: float, shift: float, n: int = 5) -> np.ndarray:
    """Signed distances (n,) [m] of a straight pad of ``n`` sensors (pitch ``PITCH``, along x,
    facing +z, centred at the origin) to a sphere of ``radius`` above it whose surface is
    ``depth`` into the pad at the middle sensor, moved ``shift`` along +z (away from the pad)."""
    x = (np.arange(n) - (n - 1) / 2) * PITCH
    centre_z = radius - depth + shift
    return np.sqrt(x**2 + centre_z**2) - radius  # exact signed distance to a sphere


@pytest.mark.parametrize("radius", [0.02, 0.05, 0.2, 10.0])
def test_flag_model_expected_loglik_peaks_at_truth(radius: float) -> None:
    """Flags drawn from the sensor model at the true pose (P(pressed) = Phi(-d / sigma_nc)):
    the expected log-likelihood of the flags is largest at the true pose when both outcomes
    are scored (Gibbs' inequality), whatever the curvature; with eq. 2 alone (the paper:
    unpressed sensors only, pressed ones only through eq. 9's contact) it grows without bound
    as the object moves away from the pad (every d grows), a pull the contact's eq. 3 must
    hold alone."""
    s = SIGMA_NC
    shifts = np.linspace(-0.004, 0.004, 161)  # 0.05 mm steps
    p_true = norm.cdf(-_pad_on_sphere(radius, 0.001, 0.0) / s)  # (n,) probability of "pressed"
    both, eq2 = [], []
    for dz in shifts:
        d = _pad_on_sphere(radius, 0.001, dz)
        both.append(np.sum(p_true * log_p_pressed(d, s) + (1 - p_true) * log_p_noncontact(d, s)))
        eq2.append(np.sum((1 - p_true) * log_p_noncontact(d, s)))
    assert abs(shifts[int(np.argmax(both))]) < 1e-9  # the maximum is at the truth (grid 0.05 mm)
    assert np.all(np.diff(eq2) > 0)  # eq. 2 alone: always better farther out


def _sphere_measurement(radius: float, depth: float) -> tuple[trimesh.Trimesh, np.ndarray, Measurement]:
    """A 5-sensor pad pressed ``depth`` into an icosphere (object frame = wrist frame at the
    true pose): the pressed sensors are those inside the sphere."""
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    x = (np.arange(5) - 2) * PITCH
    pos = np.c_[x, np.zeros(5), np.full(5, -(radius - depth))]  # the sphere's centre at the origin
    nrm = np.tile([0.0, 0.0, 1.0], (5, 1))
    d = np.sqrt(x**2 + (radius - depth) ** 2) - radius
    flags = d < 0
    c = extract_contacts(pos, nrm, np.zeros(5, np.int64), np.where(flags, 50.0, 0.0), flags)
    return mesh, pos, Measurement(pos[~flags], c, None, pos[flags])


@pytest.mark.parametrize("backend", ["open3d", "grid"])
def test_measurement_adds_pressed_terms(backend: str) -> None:
    mesh, pos, m = _sphere_measurement(0.03, 0.001)
    sdf = Open3dSDF(mesh) if backend == "open3d" else GridSDF.build(mesh, 0.002, 0.01)
    on = MeasurementModel(sdf, TactileParams(collision="off", pressed_flags=True))
    off = MeasurementModel(sdf, TactileParams(collision="off", pressed_flags=False))
    rng = np.random.default_rng(3)
    R = Rotation.from_rotvec(rng.normal(0, 0.02, (6, 3))).as_matrix()
    t = rng.normal(0, 0.002, (6, 3))
    diff = on.log_likelihood(R, t, m) - off.log_likelihood(R, t, m)
    d, _ = sdf.particle_query(R, t, m.pressed_points)  # type: ignore[arg-type]
    np.testing.assert_allclose(diff, log_p_pressed(d, SIGMA_NC).sum(axis=1), rtol=1e-9, atol=1e-9)
    # without pressed points (or with the flag off) the paper's sum is unchanged
    m0 = Measurement(m.free_points, m.contacts)
    np.testing.assert_array_equal(on.log_likelihood(R, t, m0), off.log_likelihood(R, t, m))


def test_pressed_flags_hold_a_pad_on_a_sphere() -> None:
    """The measurement model along the pad's normal on a sphere of radius 3 cm pressed 1 mm
    at the middle sensor (the neighbours 0.06 mm outside, unpressed: a pad lying on a curved
    face): with the paper's terms the most likely offset is beyond the compression (the
    unpressed neighbours want the object away); the pressed sensors' term pulls it back
    toward the truth."""
    mesh, _, m = _sphere_measurement(0.03, 0.001)
    sdf = Open3dSDF(mesh)
    shifts = np.linspace(-0.003, 0.006, 181)
    R = np.repeat(np.eye(3)[None], len(shifts), axis=0)
    t = np.c_[np.zeros(len(shifts)), np.zeros(len(shifts)), shifts]  # object moved away from the pad (+z)
    best = {}
    for flag in (False, True):
        ll = MeasurementModel(sdf, TactileParams(collision="off", pressed_flags=flag)).log_likelihood(R, t, m)
        best[flag] = shifts[int(np.argmax(ll))]
    assert best[False] > 0.001  # the paper's terms: beyond the 1 mm compression
    assert abs(best[True]) < abs(best[False]) - 0.0005


def test_model_spread_cov_adds_the_two_models_difference() -> None:
    """``model_spread_cov``: the estimate is the filter's own (same seed, same numbers), the
    covariance grows by the outer product of [dt, rotvec] between the two sensor models'
    estimates (a pad pressed into a sphere, 8 samples at 40 Hz)."""
    from vtbench.tactile.estimator import run_tactile_stream

    mesh, pos, m = _sphere_measurement(0.03, 0.001)
    sdf = GridSDF.build(mesh, 0.002, 0.01)
    n = 8
    flags = np.zeros(5, bool)
    flags[[len(pos) // 2]] = True  # the middle sensor pressed (1 mm), its neighbours not
    args = (np.arange(n) * 25_000_000, np.repeat(pos[None], n, 0), np.repeat(np.tile([0.0, 0, 1], (5, 1))[None], n, 0),
            np.zeros(5, np.int64), np.repeat(np.where(flags, 50.0, 0.0)[None], n, 0), np.repeat(flags[None], n, 0),
            sdf, np.eye(4))
    base = TactileParams(n_particles=200, collision="off")
    plain = run_tactile_stream(*args, params=base, seed=4)
    other = run_tactile_stream(*args, params=base.replace(pressed_flags=True), seed=4)
    spread = run_tactile_stream(*args, params=base.replace(model_spread_cov=True), seed=4)
    np.testing.assert_array_equal(spread.T_wrist_object, plain.T_wrist_object)
    for k in range(n):
        T1, T2 = plain.T_wrist_object[k], other.T_wrist_object[k]
        d = np.r_[T2[:3, 3] - T1[:3, 3], Rotation.from_matrix(T2[:3, :3] @ T1[:3, :3].T).as_rotvec()]
        np.testing.assert_allclose(spread.cov[k] - plain.cov[k], np.outer(d, d), atol=1e-12)
    assert np.all(np.linalg.eigvalsh(spread.cov[-1] - plain.cov[-1]) > -1e-12)
