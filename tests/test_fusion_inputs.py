"""The prediction input U_t (eq. 7) against hand-computed finger motions."""

import numpy as np
from scipy.spatial.transform import Rotation

from vtbench import pose
from vtbench.estimates import EstimateTrack
from vtbench.fusion.ekf import PoseEKF
from vtbench.fusion.inputs import finger_points, hand_tag_mount_covariance, motion_from_points
from vtbench.io.trial import N_FINGER_SENSORS, N_SENSORS


def _two_samples(moves: dict[int, tuple[np.ndarray, list[np.ndarray]]]) -> tuple[np.ndarray, np.ndarray]:
    """positions (2, 38, 3) and contact (2, 38): finger f's sensors at the given points,
    moved by the function ``moves[f][0]`` (a callable on (M, 3))."""
    pos = np.zeros((2, N_SENSORS, 3))
    con = np.zeros((2, N_SENSORS), bool)
    for f, (move, pts) in moves.items():
        for j, p in enumerate(pts):
            s = f * N_FINGER_SENSORS + j
            pos[0, s] = p
            pos[1, s] = move(np.asarray(p)[None])[0]
            con[:, s] = True
    return pos, con


def test_three_fingers_rotating_about_their_centroid():
    R = Rotation.from_euler("z", 10, degrees=True).as_matrix()
    d = np.array([0.001, 0.002, -0.0005])
    c = np.array([0.10, 0.0, 0.05])
    fingers = {0: c + [0.05, 0.0, 0.0], 1: c + [-0.05, 0.03, 0.0], 2: c + [0.0, -0.03, 0.0]}
    # the centroid of the three finger points is c; finger 0 touches with three pads around its point
    def move(p):
        return (p - c) @ R.T + c + d
    moves = {0: (move, [fingers[0] + [0.004, 0, 0], fingers[0] - [0.004, 0, 0], fingers[0]]),
             1: (move, [fingers[1]]), 2: (move, [fingers[2]])}
    pos, con = _two_samples(moves)
    prev, cur, used = finger_points(pos, con)
    assert used[1].all() and not used[0].any()
    assert np.allclose(prev[1, 0], fingers[0])
    m = motion_from_points(np.array([0, 25_000_000]), prev, cur, used)
    assert np.allclose(m.dT[1, :3, :3], R, atol=1e-9)
    assert np.allclose(m.dt[1], d, atol=1e-12)  # eq. 7's dt: the mean finger displacement
    assert np.allclose(m.dT[1, :3, 3], c + d - R @ c, atol=1e-9)  # rigid motion about c
    assert np.allclose(m.dT[0], np.eye(4))


def test_average_is_per_finger_not_per_sensor():
    a = np.array([0.003, 0.0, 0.0])
    b = np.array([0.0, 0.001, 0.0])
    p1 = [np.array([0.05, 0.02, 0.0]) + [k * 0.004, 0, 0] for k in (-1, 0, 1)]  # three pads of finger 0
    p2 = [np.array([0.05, -0.02, 0.0])]  # one pad of finger 1
    pos, con = _two_samples({0: (lambda p: p + a, p1), 1: (lambda p: p + b, p2)})
    m = motion_from_points(np.array([0, 1]), *finger_points(pos, con))
    assert np.allclose(m.dt[1], (a + b) / 2)  # not (3a + b) / 4
    # two fingers: the smallest rotation turning the segment between them at k-1 into that at k
    u0 = p2[0] - np.mean(p1, axis=0)
    u1 = (p2[0] + b) - (np.mean(p1, axis=0) + a)
    axis = np.cross(u0, u1)
    angle = np.arctan2(np.linalg.norm(axis), u0 @ u1)
    expect = Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix()
    assert np.allclose(m.dT[1, :3, :3], expect, atol=1e-9)


def test_one_finger_translates_only():
    pos, con = _two_samples({2: (lambda p: p + [0, 0, 0.002], [np.array([0.0, 0.0, 0.1])])})
    m = motion_from_points(np.array([0, 1]), *finger_points(pos, con))
    assert np.allclose(m.dT[1, :3, :3], np.eye(3)) and np.allclose(m.dt[1], [0, 0, 0.002])


def test_rigid_prediction_moves_the_object_with_the_fingers():
    R = Rotation.from_euler("x", 5, degrees=True).as_matrix()
    dT = np.eye(4)
    dT[:3, :3] = R
    dT[:3, 3] = [0.01, 0.0, 0.0]
    T0 = np.eye(4)
    T0[:3, 3] = [0.0, 0.05, 0.1]
    ekf = PoseEKF()
    ekf.init(T0, np.eye(6) * 1e-4)
    ekf.predict(dT, np.zeros((6, 6)), rigid=True)
    assert np.allclose(ekf.T, dT @ T0)
    # eq. 7 as the paper writes it: q_(t-1) * dq, t_(t-1) + dt
    ekf2 = PoseEKF()
    ekf2.init(T0, np.eye(6) * 1e-4)
    ekf2.predict(dT, np.zeros((6, 6)), dt=np.array([0.0, 0.0, 0.002]))
    assert np.allclose(ekf2.T[:3, :3], R) and np.allclose(ekf2.T[:3, 3], T0[:3, 3] + [0, 0, 0.002])


def test_vision_covariance_through_the_hand_pose_matches_finite_differences():
    from vtbench import pose
    from vtbench.estimates import EstimateTrack
    from vtbench.fusion.inputs import vision_wrist_covariance
    from vtbench.vision.estimator import CAM_COLS

    T_cw = pose.make(Rotation.from_euler("xyz", [20, -30, 10], degrees=True), [0.05, -0.02, 0.6])
    T_co = pose.make(Rotation.from_euler("xyz", [-5, 40, 70], degrees=True), [-0.03, 0.04, 0.7])
    T_wo = pose.invert(T_cw) @ T_co
    extra = {c: np.array([v]) for c, v in zip(CAM_COLS, pose.to_vec7(T_co))}
    extra["cam_valid"] = np.array([1.0])
    track = EstimateTrack("vision", np.array([0]), T_wo[None], np.array([True]), cov=np.zeros((1, 6, 6)), extra=extra)
    # numeric Jacobian of T_wrist_object [-] T_wo w.r.t. a camera-frame perturbation of T_cam_wrist
    J = np.zeros((6, 6))
    for k in range(6):
        d = np.zeros(6)
        d[k] = 1e-6
        J[:, k] = pose.boxminus(pose.invert(pose.boxplus(T_cw, d)) @ T_co, T_wo) / 1e-6
    C_w = np.diag([1e-6, 4e-6, 9e-6, 1e-5, 2e-5, 3e-5])
    got = vision_wrist_covariance(track, T_cw[None], C_w[None])[0]
    assert np.allclose(got, J @ C_w @ J.T, rtol=1e-4, atol=1e-12)
    # the model-scale term lies along the camera-to-object ray, in the wrist frame
    s = vision_wrist_covariance(track, T_cw[None], np.zeros((1, 6, 6)), scale_sigma=0.03)[0]
    v = T_cw[:3, :3].T @ T_co[:3, 3]
    assert np.allclose(s[:3, :3], 0.03**2 * np.outer(v, v))


def test_tactile_information_divides_the_prior_out():
    from vtbench.estimates import EstimateTrack
    from vtbench.fusion.inputs import tactile_covariances

    a = np.array([4e-6, 1e-4, 4e-6, 1e-3, 1e-3, 1e-3])  # posterior at k-1
    b = np.array([3e-6, 1e-4, 2e-6, 5e-4, 1e-3, 1e-3])  # posterior at k
    q = np.array([1e-6] * 3 + [4e-6] * 3)
    cov = np.stack([np.diag(a), np.diag(b)])
    tr = EstimateTrack("tactile", np.array([0, 1]), np.repeat(np.eye(4)[None], 2, 0), np.ones(2, bool), cov=cov)
    R = tactile_covariances(tr, "divided", init_sigma=(0.01, 0.05), process_sigma=(1e-3, 2e-3))
    info = 1 / b - 1 / (a + q)
    obs = info > 0
    assert np.allclose(np.diag(R[1])[obs], 1 / info[obs], rtol=1e-6)
    assert np.all(np.diag(R[1])[~obs] > 1e6)  # nothing learnt there: no information, huge variance
    first = 1 / a - 1 / np.array([1e-4] * 3 + [2.5e-3] * 3)  # the initial spread around the vision prior
    seen = first > 0
    assert np.allclose(np.diag(R[0])[seen], 1 / first[seen], rtol=1e-6) and np.diag(R[0])[1] > 1e6
    # with the filter's process_interval_s, Q is per that much hand time, as the filter adds it:
    # rows 25 ms apart at 25 ms give the same, rows 100 ms apart (a 10 Hz hand) 4 Q
    for dt_ns, f in ((25_000_000, 1.0), (100_000_000, 4.0)):
        tr_t = EstimateTrack("tactile", np.array([0, dt_ns]), np.repeat(np.eye(4)[None], 2, 0), np.ones(2, bool), cov=cov)
        Rt = tactile_covariances(tr_t, "divided", init_sigma=(0.01, 0.05), process_sigma=(1e-3, 2e-3),
                                 process_interval_s=0.025)
        info = 1 / b - 1 / (a + f * q)
        obs = info > 0
        assert np.allclose(np.diag(Rt[1])[obs], 1 / info[obs], rtol=1e-6), dt_ns


def test_hand_tag_mount_covariance_matches_sampled_glue_errors():
    """A tag glued off its declared T_wrist_tag by M (shift in its plane, turn about its normal):
    the hand pose from it is T_cam_wrist T_wrist_tag M T_tag_wrist, so the vision pose in the
    wrist frame is inv(T_wrist_tag M T_tag_wrist) T_wrist_object; the first-order covariance
    matches the sampled one, and the hand-computed lever-arm term for a tag at the origin."""
    T_wt = pose.make(Rotation.from_euler("xyz", [20, -30, 40], degrees=True).as_matrix(), [0.02, -0.01, 0.05])
    T_wo = pose.make(Rotation.from_euler("xyz", [5, 10, 15], degrees=True).as_matrix(), [0.05, 0.08, 0.12])
    vis = EstimateTrack("vision", np.array([0]), T_wo[None], np.array([True]))
    s, a = 0.001, np.radians(1.0)
    C = hand_tag_mount_covariance(vis, T_wt[None], np.array([[s, a]]))[0]
    rng = np.random.default_rng(0)
    d = []
    for _ in range(4000):
        dx, dy = rng.normal(0, s, 2)
        M = pose.make(Rotation.from_euler("z", rng.normal(0, a)).as_matrix(), [dx, dy, 0.0])
        E = T_wt @ M @ np.linalg.inv(T_wt)
        d.append(pose.boxminus(np.linalg.inv(E) @ T_wo, T_wo))
    C_mc = np.cov(np.array(d).T)
    assert np.allclose(C, C_mc, atol=0.06 * np.abs(C).max())
    # hand-computed: tag at the origin, normal z, object 10 cm along x: var(ty) = 0.01 a^2,
    # var(rz) = a^2, cov(ty, rz) = 0.1 a^2, var(tx) = var(ty from the shift) = s^2
    vis0 = EstimateTrack("vision", np.array([0]), pose.make(np.eye(3), [0.1, 0, 0])[None], np.array([True]))
    C0 = hand_tag_mount_covariance(vis0, np.eye(4)[None], np.array([[s, a]]))[0]
    assert np.isclose(C0[0, 0], s**2) and np.isclose(C0[1, 1], s**2 + 0.01 * a**2)
    assert np.isclose(C0[5, 5], a**2) and np.isclose(C0[1, 5], 0.1 * a**2) and np.isclose(C0[2, 2], 0.0)


def test_model_scale_jacobians_predict_the_pnp_pose_of_a_model_off_in_scale():
    """The real box is 4 % / 1 % / -2 % off its model along x, y, z: cv2.solvePnP of the model
    on the exact image points of the real box moves the pose as S s predicts (first order), the
    anisotropy turning it, and an isotropic error moves it along the camera ray by -s t."""
    import cv2

    from vtbench.fusion.inputs import model_scale_jacobians
    from vtbench.vision.estimator import CAM_COLS

    rng = np.random.default_rng(3)
    ext = np.array([0.16, 0.06, 0.21])
    n = rng.integers(0, 3, 600)
    X = rng.uniform(-0.5, 0.5, (600, 3)) * ext
    sign = rng.choice([-1.0, 1.0], 600)
    X[np.arange(600), n] = sign * ext[n] / 2  # points on the box's faces
    nrm = np.zeros((600, 3))
    nrm[np.arange(600), n] = sign
    K = np.array([[615.0, 0, 320], [0, 615.0, 240], [0, 0, 1]])
    T_co = pose.make(Rotation.from_euler("xyz", [160, 25, -30], degrees=True).as_matrix(), [0.02, -0.03, 0.55])
    T_wc = pose.make(Rotation.from_euler("xyz", [10, -70, 5], degrees=True).as_matrix(), [0.1, 0.0, 0.3])
    T_wo = T_wc @ T_co
    vec = pose.to_vec7(T_co)
    vis = EstimateTrack("vision", np.array([0]), T_wo[None], np.array([True]),
                        extra={**{c: np.array([vec[j]]) for j, c in enumerate(CAM_COLS)}, "cam_valid": np.ones(1)})
    S = model_scale_jacobians(vis, X, nrm, K)[0]
    facing = np.einsum("mj,mj->m", nrm @ T_co[:3, :3].T, -(X @ T_co[:3, :3].T + T_co[:3, 3])) > 0
    for s in (np.array([0.04, 0.01, -0.02]), np.array([0.03, 0.03, 0.03])):
        img = pose.apply(T_co, X[facing] * (1 + s)) @ K.T
        img = img[:, :2] / img[:, 2:]
        rv, tv = cv2.Rodrigues(T_co[:3, :3])[0], T_co[:3, 3].copy()
        _, rv, tv = cv2.solvePnP(X[facing], img, K, None, rv, tv, useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE)
        T_fit = T_wc @ pose.make(cv2.Rodrigues(rv)[0], tv.ravel())
        d = pose.boxminus(T_fit, T_wo)
        assert np.allclose(d, S @ s, atol=0.06 * np.abs(d).max()), (d, S @ s)
    ray = T_wc[:3, :3] @ T_co[:3, 3]
    assert np.allclose(S @ np.full(3, 0.03), np.r_[-0.03 * ray, 0, 0, 0], atol=2e-4)


def test_vision_offset_covariance_is_the_scale_and_mount_priors_per_row():
    """What the report's vision NEES adds to vision's covariance: model_scale_sigma^2 S S^T plus
    the declared mount covariance, zero without either, and zero on a row without a camera pose."""
    from vtbench.fusion.ekf import FusionParams
    from vtbench.fusion.inputs import model_scale_jacobians, vision_offset_covariance
    from vtbench.io.trial import TagSpec
    from vtbench.objects.registry import get_object
    from vtbench.vision.estimator import CAM_COLS

    obj = get_object("cracker_box")
    K = np.array([[615.0, 0, 320], [0, 615.0, 240], [0, 0, 1]])
    T_co = pose.make(Rotation.from_euler("xyz", [160, 25, -30], degrees=True).as_matrix(), [0.02, -0.03, 0.55])
    T_wc = pose.make(Rotation.from_euler("xyz", [10, -70, 5], degrees=True).as_matrix(), [0.1, 0.0, 0.3])
    vec = pose.to_vec7(T_co)
    vis = EstimateTrack("vision", np.array([0, 1]), np.stack([T_wc @ T_co] * 2), np.array([True, True]),
                        extra={**{c: np.array([vec[j]] * 2) for j, c in enumerate(CAM_COLS)},
                               "cam_valid": np.array([1.0, 0.0])})
    tag = TagSpec(0, 0.03, "hand", pose.make(np.eye(3), [0.0, 0.05, 0.0]), mount_sigma_m=0.001, mount_sigma_deg=1.0)
    none = vision_offset_covariance(vis, FusionParams(variant="adaptive", model_scale_sigma=0.0), [], obj, K)
    assert np.all(none == 0)
    C = vision_offset_covariance(vis, FusionParams(variant="adaptive"), [tag], obj, K)
    pts, nrm = obj.sample_surface(400, seed=0)
    S = model_scale_jacobians(vis, pts, nrm, K)[0]
    mount = hand_tag_mount_covariance(vis, tag.T_mount_tag[None], np.array([[0.001, np.radians(1.0)]]))
    assert np.allclose(C[0], 0.03**2 * S @ S.T + mount[0])
    assert np.allclose(C[1], mount[1])  # no camera pose: no scale term
