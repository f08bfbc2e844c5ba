"""EKF fusion against hand-computed Kalman cases and synthetic tracks with known truth."""

import numpy as np
from scipy.spatial.transform import Rotation

from vtbench import metrics, pose
from vtbench.estimates import EstimateTrack
from vtbench.fusion.ekf import FusionParams, PoseEKF, fuse


def test_equal_noise_update_is_the_midpoint():
    ekf = PoseEKF()
    ekf.init(pose.make(np.eye(3), [0, 0, 0]), np.eye(6) * 1e-4)
    ekf.update([(pose.make(Rotation.from_euler("z", 2, degrees=True), [0.02, 0, 0]), np.eye(6) * 1e-4)])
    assert np.allclose(ekf.T[:3, 3], [0.01, 0, 0], atol=1e-9)
    assert np.isclose(Rotation.from_matrix(ekf.T[:3, :3]).as_euler("xyz", degrees=True)[2], 1.0, atol=1e-6)
    assert np.allclose(ekf.P, np.eye(6) * 0.5e-4)


def test_stacked_identity_weights_by_inverse_variance():
    # prior very uncertain; two measurements with sigma 1 and 2 -> weights 4:1 (per axis)
    ekf = PoseEKF()
    ekf.init(np.eye(4), np.eye(6) * 1e6)
    za = pose.make(np.eye(3), [0.0, 0, 0])
    zb = pose.make(np.eye(3), [0.05, 0, 0])
    ekf.update([(za, np.eye(6) * 1.0), (zb, np.eye(6) * 4.0)])
    assert np.isclose(ekf.T[0, 3], 0.05 * 1 / 5, atol=1e-6)
    assert np.isclose(ekf.P[0, 0], 1 / (1 + 1 / 4), rtol=1e-5)


def test_predict_moves_pose_and_grows_covariance():
    ekf = PoseEKF()
    ekf.init(np.eye(4), np.eye(6) * 1e-4)
    dT = pose.make(Rotation.from_euler("x", 90, degrees=True), [0.01, 0, 0])
    ekf.predict(dT, np.eye(6) * 1e-6)
    assert np.allclose(ekf.T, dT)
    # the rotational covariance block is rotated, isotropic stays isotropic; trace grows by Q
    assert np.isclose(np.trace(ekf.P), 6e-4 + 6e-6)


def _track(name, t, T_true, rng, bias, sigma, valid=None, cov=None):
    n = len(t)
    noise = rng.normal(size=(n, 6)) * sigma + bias
    T = pose.boxplus(np.repeat(T_true[None], n, 0), noise)
    valid = np.ones(n, bool) if valid is None else valid
    T[~valid] = np.nan
    return EstimateTrack(name, t, T, valid, cov=None if cov is None else np.repeat(cov[None], n, 0))


def test_fusion_beats_each_modality_when_errors_are_complementary():
    rng = np.random.default_rng(0)
    T_true = pose.make(Rotation.from_euler("xyz", [5, 10, 15], degrees=True), [0.0, 0.02, 0.1])
    tv = np.arange(0, 3e9, 1e9 / 30).astype(np.int64)
    tt = np.arange(1e9, 2.5e9, 1e9 / 40).astype(np.int64)
    # vision: biased along y (depth), good in x; tactile: good in y, noisy elsewhere
    vis = _track("vision", tv, T_true, rng, [0, 0.02, 0, 0, 0, 0], [0.002, 0.01, 0.002, 0.005, 0.005, 0.005])
    tac = _track("tactile", tt, T_true, rng, [0, 0, 0, 0, 0, 0], [0.01, 0.002, 0.01, 0.02, 0.02, 0.02],
                 cov=np.diag(np.array([0.01, 0.002, 0.01, 0.02, 0.02, 0.02]) ** 2))
    params = FusionParams(variant="adaptive", r_vision_sigma=[0.002, 0.02, 0.002, 0.005, 0.005, 0.005])
    fused = fuse(vis, tac, None, first_contact_ns=int(1e9), open_command_ns=int(2.5e9), params=params)
    grasp = (fused.t_ns >= 1.2e9) & (fused.t_ns < 2.5e9) & fused.valid
    e_f = metrics.per_axis_errors(fused.T_wrist_object[grasp], T_true)
    gv = (tv >= 1.2e9) & (tv < 2.5e9)
    e_v = metrics.per_axis_errors(vis.T_wrist_object[gv], T_true)
    e_t = metrics.per_axis_errors(tac.T_wrist_object[tac.t_ns >= 1.2e9], T_true)
    pos = lambda e: np.linalg.norm(e[:, :3], axis=1).mean()  # noqa: E731
    assert pos(e_f) < pos(e_v) and pos(e_f) < pos(e_t)
    # outside the grasp the fused track follows vision only
    pre = fused.t_ns < 1e9
    assert np.all(np.array(fused.mode)[pre] == "vision")


def test_fusion_keeps_vision_pose_when_tactile_is_lost():
    rng = np.random.default_rng(1)
    T_true = pose.make(np.eye(3), [0, 0, 0.1])
    tv = np.arange(0, 3e9, 1e9 / 30).astype(np.int64)
    tt = np.arange(1e9, 2.5e9, 1e9 / 40).astype(np.int64)
    lost = tt > 1.5e9
    vis = _track("vision", tv, T_true, rng, 0, 0.003)
    tac = _track("tactile", tt, T_true, rng, 0, 0.003, valid=~lost)
    for variant in ("paper", "adaptive"):
        fused = fuse(vis, tac, None, first_contact_ns=int(1e9), open_command_ns=int(2.5e9),
                     params=FusionParams(variant=variant))
        late = (fused.t_ns > 1.5e9 + 0.6e9) & (fused.t_ns < 2.5e9)
        assert fused.valid[late].all()
        assert set(np.array(fused.mode)[late]) <= {"vision", "predicted"}
        assert metrics.translation_error(fused.T_wrist_object[late], T_true).max() < 0.01


def test_no_readings_for_long_makes_fusion_invalid():
    T_true = np.eye(4)
    tv = np.array([0, int(1e8), int(5e9)], dtype=np.int64)
    vis = EstimateTrack("vision", tv, np.repeat(T_true[None], 3, 0), np.array([True, True, True]))
    from vtbench.fusion.ekf import FingerMotion

    tm = np.arange(0, int(5e9), int(25e6), dtype=np.int64)
    motion = FingerMotion(tm, np.repeat(np.eye(4)[None], len(tm), 0))
    fused = fuse(vis, EstimateTrack.empty("tactile"), motion, first_contact_ns=None, open_command_ns=None,
                 params=FusionParams(max_coast_s=1.0))
    gap = (fused.t_ns > 1.2e9) & (fused.t_ns < 5e9)
    assert gap.any() and not fused.valid[gap].any()
    assert fused.valid[-1]


def test_coasting_is_short_in_free_motion_and_long_while_held():
    """Vision stops at 1 s. Before the grasp (free motion) the fused pose is lost after
    max_coast_free_s; while the object is held (grasp phase, fresh touch) it coasts on."""
    from vtbench.fusion.ekf import FingerMotion

    T = np.eye(4)
    tv = np.arange(0, int(1e9) + 1, int(33e6), dtype=np.int64)
    vis = EstimateTrack("vision", tv, np.repeat(T[None], len(tv), 0), np.ones(len(tv), bool))
    tm = np.arange(0, int(3e9), int(25e6), dtype=np.int64)
    motion = FingerMotion(tm, np.repeat(np.eye(4)[None], len(tm), 0))
    p = FusionParams(max_coast_s=2.0, max_coast_free_s=0.1)
    free = fuse(vis, EstimateTrack.empty("tactile"), motion, first_contact_ns=None, open_command_ns=None, params=p)
    after = free.t_ns - tv[-1]
    assert free.valid[(after > 0) & (after <= int(0.1e9))].all()
    assert not free.valid[after > int(0.1e9)].any()
    # held: touch keeps reading from 0.5 s on (grasp phase), vision ends at 1 s as before
    tt = np.arange(int(0.5e9), int(3e9), int(25e6), dtype=np.int64)
    tac = EstimateTrack("tactile", tt, np.repeat(T[None], len(tt), 0), np.ones(len(tt), bool))
    held = fuse(vis, tac, motion, first_contact_ns=int(0.5e9), open_command_ns=None, params=p)
    assert held.valid[held.t_ns > tv[-1]].all()


def test_smoother_gives_every_step_the_batch_estimate():
    """Two equal readings of a still object, 0 and 2 cm apart in x: the filter starts at the
    first, the smoother puts both steps at their mean (the batch least-squares estimate)."""
    t = np.array([0, int(1e9)], dtype=np.int64)
    T = np.repeat(np.eye(4)[None], 2, 0)
    T[1, 0, 3] = 0.02
    vis = EstimateTrack("vision", t, T, np.ones(2, bool))
    p = FusionParams(variant="adaptive", r_vision_sigma=[0.01] * 6, q_free_sigma_per_sqrt_s=[1e-6] * 6,
                     max_coast_free_s=2.0, model_scale_sigma=0.0)
    kw = dict(first_contact_ns=None, open_command_ns=None, params=p)
    fwd = fuse(vis, EstimateTrack.empty("tactile"), None, **kw)
    sm = fuse(vis, EstimateTrack.empty("tactile"), None, smooth=True, **kw)
    assert abs(fwd.T_wrist_object[0, 0, 3]) < 1e-4 and np.isclose(fwd.T_wrist_object[1, 0, 3], 0.01, atol=1e-4)
    assert np.allclose(sm.T_wrist_object[:, 0, 3], 0.01, atol=1e-4)
    assert np.isclose(sm.cov[0][0, 0], 0.5e-4, rtol=0.02)  # both readings' information at step 0


def test_tactile_gate_rejects_touch_that_contradicts_vision_beyond_both_covariances():
    """Touch jumps 3 cm off with a 2 mm posterior sigma at 1.5 s: gated, those readings are not
    fused and the fused pose stays with vision; without the gate it follows touch."""
    rng = np.random.default_rng(2)
    T_true = pose.make(np.eye(3), [0, 0, 0.1])
    tv = np.arange(0, 3e9, 1e9 / 30).astype(np.int64)
    tt = np.arange(1e9, 2.5e9, 1e9 / 40).astype(np.int64)
    vis = _track("vision", tv, T_true, rng, 0, 0.002, cov=np.diag([0.002**2] * 3 + [0.004**2] * 3))
    bad = tt >= 1.5e9
    tac = _track("tactile", tt, T_true, rng, 0, 0.001, cov=np.diag([0.002**2] * 3 + [0.004**2] * 3))
    T_bad = tac.T_wrist_object.copy()
    T_bad[bad, 0, 3] += 0.03
    tac = EstimateTrack("tactile", tt, T_bad, np.ones(len(tt), bool), cov=tac.cov)
    late = lambda f: (f.t_ns > 2.0e9) & (f.t_ns < 2.5e9) & f.valid  # noqa: E731
    gated = fuse(vis, tac, None, first_contact_ns=int(1e9), open_command_ns=int(2.5e9),
                 params=FusionParams(variant="adaptive"), tactile_cov=tac.cov)
    assert "tactile-rejected" in set(np.array(gated.mode)[gated.t_ns >= 1.5e9])
    assert metrics.translation_error(gated.T_wrist_object[late(gated)], T_true).max() < 0.01
    open_ = fuse(vis, tac, None, first_contact_ns=int(1e9), open_command_ns=int(2.5e9),
                 params=FusionParams(variant="adaptive", tactile_gate_prob=0.0), tactile_cov=tac.cov)
    assert metrics.translation_error(open_.T_wrist_object[late(open_)], T_true).mean() > 0.01


def test_hand_tag_mount_error_is_one_offset_that_touch_reveals_and_vision_keeps_after_the_release():
    """Every vision pose is off by the same rigid motion (the hand tag glued 1 mm / 1 deg off its
    declared mount, applied as the hand pose would carry it); touch is right in the grasp.
    Carried as a state, the offset is learnt in the grasp and kept after the release (vision
    only), and the fused covariance holds the error before the grasp (NEES as chi-square(6));
    added to each frame's R instead, nothing carries it over: the release error stays vision's."""
    from vtbench.fusion.inputs import hand_tag_mount_jacobian

    rng = np.random.default_rng(5)
    T_true = pose.make(Rotation.from_euler("xyz", [5, 10, 15], degrees=True), [0.0, 0.02, 0.12])
    T_wt = pose.make(Rotation.from_euler("x", 90, degrees=True), [0.01, -0.045, 0.03])
    sig = np.array([[0.001, np.radians(1.0)]])
    J, var = hand_tag_mount_jacobian(T_wt[None], sig)
    m = np.array([0.0012, -0.0008, np.radians(1.3)])  # this trial's glue error, about 1 sigma
    offset = pose.frame_motion_jacobian(T_true[:3, 3])[0] @ J @ m
    tv = np.arange(0, 6e9, 1e9 / 30).astype(np.int64)
    tt = np.arange(2e9, 4e9, 1e9 / 40).astype(np.int64)
    cv = np.diag([0.0005**2] * 3 + [0.002**2] * 3)
    vis = _track("vision", tv, T_true, rng, offset, np.sqrt(np.diag(cv)), cov=cv)
    ct = np.diag([0.0003**2] * 3 + [0.001**2] * 3)
    tac = _track("tactile", tt, T_true, rng, 0, np.sqrt(np.diag(ct)) * 0.3, cov=ct)
    kw = dict(first_contact_ns=int(2e9), open_command_ns=int(4e9), tactile_cov=tac.cov)
    p = FusionParams(variant="adaptive", model_scale_sigma=0.0)
    state = fuse(vis, tac, None, params=p, hand_mount=(J, var), **kw)
    per_frame = fuse(vis, tac, None, params=p, vision_cov=vis.cov + (pose.frame_motion_jacobian(
        vis.T_wrist_object[:, :3, 3]) @ J * var) @ np.swapaxes(pose.frame_motion_jacobian(
            vis.T_wrist_object[:, :3, 3]) @ J, 1, 2), **kw)
    after = lambda f: f.valid & (f.t_ns > 4.5e9)  # noqa: E731
    before = lambda f: f.valid & (f.t_ns < 1.9e9) & (f.t_ns > 0.5e9)  # noqa: E731
    def bias(f: EstimateTrack) -> float:  # the release's mean position offset (noise averaged out)
        return float(np.linalg.norm(pose.boxminus(f.T_wrist_object[after(f)], T_true)[:, :3].mean(axis=0)))

    assert bias(vis) > 0.001 and bias(state) < 0.2 * bias(vis) and bias(per_frame) > 0.8 * bias(vis)
    # before the grasp the state's covariance contains the offset: NEES near its 6 dof
    e = pose.boxminus(state.T_wrist_object[before(state)], T_true)
    nees = np.einsum("ni,nij,nj->n", e, np.linalg.inv(state.cov[before(state)]), e)
    assert 3.5 < np.median(nees) < 7.5  # chi-square(6) median 5.35


def test_a_held_offset_is_not_learnt_but_still_counted():
    """One extra state b (prior variance 1) that moves the reading along x: a normal update
    splits the 2 cm innovation between pose and b by their variances; with hold_extra b and its
    variance stay, the pose takes the share of a Kalman gain that knows b is uncertain
    (P_xx / (P_xx + P_bb + R) of it), and the covariance is the Joseph form of that gain."""
    def ekf() -> PoseEKF:
        f = PoseEKF(1)
        P = np.eye(7) * 1e-4
        P[6, 6] = 1e-4
        f.init(np.eye(4), P)
        return f

    z = pose.make(np.eye(3), [0.02, 0, 0])
    h = np.zeros((6, 1))
    h[0, 0] = 1.0
    R = np.eye(6) * 1e-4
    free, held = ekf(), ekf()
    free.update([(z, R)], [h])
    held.update([(z, R)], [h], hold_extra=True)
    assert np.isclose(free.T[0, 3], 0.02 / 3) and np.isclose(free.extra[0], 0.02 / 3)
    assert held.extra[0] == 0.0 and held.P[6, 6] == 1e-4
    assert np.isclose(held.T[0, 3], 0.02 / 3)  # same gain on the pose, 1e-4 / 3e-4
    k = 1 / 3  # Joseph form with K = [1/3, 0] on (x, b): P_xx = (1-k)^2 P + k^2 (P_bb + R)
    assert np.isclose(held.P[0, 0], (1 - k) ** 2 * 1e-4 + k**2 * 2e-4)
    assert np.isclose(held.P[0, 6], (1 - k) * 0 - k * 1e-4)


def test_the_adaptive_fusions_held_random_walk_is_the_particle_filters_system_model():
    """0.5 mm and 0.003 rad per 25 ms of hand time = 0.5 mm / sqrt(0.025 s) = 3.162 mm and
    0.01897 rad per sqrt(s); the paper's variant keeps its 1 cm / 0.03 rad; a given value wins."""
    from vtbench.fusion.ekf import held_process_sigma
    from vtbench.tactile.params import TactileParams

    q = FusionParams(variant="adaptive").q_sigma_per_sqrt_s
    np.testing.assert_allclose(q, [0.0031623] * 3 + [0.0189737] * 3, rtol=1e-4)
    assert FusionParams(variant="paper").q_sigma_per_sqrt_s == [0.01] * 3 + [0.03] * 3
    tp = TactileParams(process_sigma_t=0.001, process_interval_s=0.01)
    np.testing.assert_allclose(held_process_sigma(tp)[:3], [0.01] * 3)
    assert FusionParams(variant="adaptive", q_sigma_per_sqrt_s=[0.02] * 6).q_sigma_per_sqrt_s == [0.02] * 6
