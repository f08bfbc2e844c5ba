import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vtbench import pose


def random_T(rng, n=None):
    shape = () if n is None else (n,)
    R = Rotation.random(n, random_state=int(rng.integers(1 << 30)))
    t = rng.normal(size=shape + (3,))
    T = np.zeros(shape + (4, 4))
    T[..., :3, :3] = R.as_matrix()
    T[..., :3, 3] = t
    T[..., 3, 3] = 1
    return T


def test_invert_and_compose(rng):
    T = random_T(rng, 5)
    ident = pose.compose(T, pose.invert(T))
    assert np.allclose(ident, np.eye(4), atol=1e-12)


def test_vec7_roundtrip_and_order(rng):
    # 90 deg about z: quaternion [0, 0, sin45, cos45] in [qx, qy, qz, qw] order (eq. 1)
    T = pose.make(Rotation.from_euler("z", 90, degrees=True), [1, 2, 3])
    v = pose.to_vec7(T)
    assert np.allclose(v, [0, 0, np.sqrt(0.5), np.sqrt(0.5), 1, 2, 3])
    Ts = random_T(rng, 10)
    assert np.allclose(pose.from_vec7(pose.to_vec7(Ts)), Ts, atol=1e-12)
    assert np.all(pose.to_vec7(Ts)[:, 3] >= 0)


def test_boxplus_boxminus_inverse(rng):
    T = random_T(rng, 6)
    d = rng.normal(scale=0.3, size=(6, 6))
    assert np.allclose(pose.boxminus(pose.boxplus(T, d), T), d, atol=1e-9)


def test_boxminus_rotation_in_parent_frame():
    Tg = pose.make(Rotation.from_euler("x", 30, degrees=True), [0, 0, 0])
    Te = pose.make(Rotation.from_euler("z", 2, degrees=True) * Rotation.from_euler("x", 30, degrees=True), [0.01, 0, 0])
    d = pose.boxminus(Te, Tg)
    assert np.allclose(d, [0.01, 0, 0, 0, 0, np.radians(2)], atol=1e-12)


def test_interpolate_midpoint():
    T0 = pose.make(np.eye(3), [0, 0, 0])
    T1 = pose.make(Rotation.from_euler("y", 40, degrees=True), [2, 0, 0])
    Tm = pose.interpolate([0, 1], np.stack([T0, T1]), [0.5])[0]
    assert np.allclose(Tm[:3, 3], [1, 0, 0])
    assert np.isclose(Rotation.from_matrix(Tm[:3, :3]).magnitude(), np.radians(20))


def test_average_of_symmetric_perturbations():
    base = pose.make(Rotation.from_euler("xyz", [10, 20, 30], degrees=True), [1, 1, 1])
    d = np.array([[0, 0, 0, 0.1, 0, 0], [0, 0, 0, -0.1, 0, 0], [0.1, 0, 0, 0, 0.05, 0], [-0.1, 0, 0, 0, -0.05, 0]])
    avg = pose.average(pose.boxplus(np.repeat(base[None], 4, 0), d))
    assert np.allclose(avg, base, atol=2e-3)
    q = pose.quat_average(np.array([[0, 0, 0, 1.0], [0, 0, 0, -1.0]]))  # sign-invariant
    assert np.allclose(q, [0, 0, 0, 1])


@pytest.mark.parametrize("n", [1, 3])
def test_interpolate_clamps(n):
    Ts = np.repeat(np.eye(4)[None], n, 0)
    out = pose.interpolate(np.arange(n, dtype=float), Ts, [-5, 10])
    assert out.shape == (2, 4, 4)


def test_single_pose_paths_give_scipys_bits(rng):
    """One pose goes through scalar maths (pose._rotvec_of, pose._matrix_of), stacks through
    scipy: the same bits on random rotations, angles near 0 (both sides of the 1e-3 rad series),
    near and at pi, and products of rotations (orthogonal to rounding); a NaN pose still raises
    as scipy does."""
    Ts = list(random_T(rng, 400))
    for ang in (0.0, 1e-12, 1e-6, 9.99e-4, 1.001e-3, 0.5, np.pi - 1e-4, np.pi - 1e-9, np.pi):
        for _ in range(8):
            ax = rng.normal(size=3)
            Ts.append(pose.make(Rotation.from_rotvec(ax / np.linalg.norm(ax) * ang), rng.normal(size=3)))
    Ts += [Ts[i] @ pose.invert(Ts[i + 1]) for i in range(100)]
    stack = np.array(Ts)
    ref = pose.boxminus(stack, stack[::-1])  # scipy
    one = np.array([pose.boxminus(a, b) for a, b in zip(stack, stack[::-1])])
    assert np.array_equal(one, ref)
    assert np.array_equal(np.array([pose.log6(T) for T in stack]), pose.log6(stack))
    d = np.concatenate([ref, rng.normal(scale=1e-4, size=(50, 6))])
    base = np.concatenate([stack, stack[:50]])
    assert np.array_equal(np.array([pose.boxplus(T, x) for T, x in zip(base, d)]), pose.boxplus(base, d))
    assert np.array_equal(np.array([pose.exp6(x) for x in d]), pose.exp6(d))
    bad = np.full((4, 4), np.nan)
    with np.errstate(invalid="ignore"), pytest.raises(ValueError):
        pose.boxminus(bad, np.eye(4))


def test_single_pose_path_leaves_non_rotations_to_scipy():
    """A matrix off orthonormal by 1e-6 (a rotation written with 6 decimals) is orthogonalised by
    scipy, as the stacked path does: the single path gives the same numbers, not its own."""
    R = np.round(Rotation.from_rotvec([0.3, -0.2, 0.1]).as_matrix(), 6)
    T = pose.make(R, [0.0, 0.0, 0.0])
    assert pose._rotvec_of(R) is None
    assert np.array_equal(pose.boxminus(T, np.eye(4)), pose.boxminus(T[None], np.eye(4)[None])[0])
