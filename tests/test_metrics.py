import numpy as np
from scipy.spatial.transform import Rotation

from vtbench import metrics, pose


def test_rotation_and_translation_error_hand_computed():
    Tg = pose.make(np.eye(3), [0.1, 0.2, 0.3])
    Te = pose.make(Rotation.from_euler("x", 10, degrees=True), [0.13, 0.2, 0.34])
    assert np.isclose(metrics.rotation_error_deg(Te, Tg), 10.0)
    assert np.isclose(metrics.translation_error(Te, Tg), 0.05)  # 3-4-5 triangle, cm


def test_rotation_error_matches_bop_formula_on_random(rng):
    Rs = Rotation.random(20, random_state=1).as_matrix()
    Rg = Rotation.random(20, random_state=2).as_matrix()
    Te = np.tile(np.eye(4), (20, 1, 1))
    Te[:, :3, :3] = Rs
    Tg = np.tile(np.eye(4), (20, 1, 1))
    Tg[:, :3, :3] = Rg
    expect = [np.degrees(np.arccos(np.clip((np.trace(a @ b.T) - 1) / 2, -1, 1))) for a, b in zip(Rs, Rg)]
    assert np.allclose(metrics.rotation_error_deg(Te, Tg), expect)


def test_add_pure_translation_equals_offset():
    pts = np.random.default_rng(0).normal(size=(100, 3))
    Tg = np.eye(4)
    Te = pose.make(np.eye(3), [0.0, 0.02, 0.0])
    assert np.isclose(metrics.add(Te, Tg, pts), 0.02)


def test_add_rotation_about_symmetry_axis_vs_add_s():
    # points on a ring about z: rotating about z by one ring step leaves the set unchanged
    ang = np.linspace(0, 2 * np.pi, 72, endpoint=False)
    pts = np.stack([0.05 * np.cos(ang), 0.05 * np.sin(ang), np.zeros_like(ang)], 1)
    Te = pose.make(Rotation.from_euler("z", 5, degrees=True), [0, 0, 0])
    add_v = metrics.add(Te, np.eye(4), pts)
    assert np.isclose(add_v, 2 * 0.05 * np.sin(np.radians(2.5)))  # chord length
    assert metrics.add_s(Te, np.eye(4), pts)[0] < 1e-9


def test_per_axis_errors_signs():
    Tg = pose.make(np.eye(3), [0, 0, 0])
    Te = pose.make(Rotation.from_euler("y", -3, degrees=True), [0, -0.01, 0.02])
    e = metrics.per_axis_errors(Te, Tg)
    assert np.allclose(e, [0, -0.01, 0.02, 0, np.radians(-3), 0])


def test_nees_of_unit_covariance():
    Te = pose.make(np.eye(3), [0.1, 0, 0])
    P = np.eye(6) * 0.01
    assert np.isclose(metrics.nees(Te, P, np.eye(4))[0], 1.0)
