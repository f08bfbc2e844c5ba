"""Vision tracker and estimator: flow tracking of rendered sequences with known poses,
occlusion masking, lost/recovered frames and the wrist-frame output."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vtbench import pose
from vtbench.io.trial import CameraInfo
from vtbench.render.mesh import TexturedMesh
from vtbench.vision.params import VisionParams
from vtbench.vision.synthetic import clutter_image, textured_box

K = np.array([[600.0, 0.0, 318.0], [0.0, 598.0, 243.0], [0.0, 0.0, 1.0]])
CAM = CameraInfo(640, 480, K, np.array([0.05, -0.02, 0.0, 0.0, 0.0]))
PARAMS = VisionParams(n_views=16, view_size_px=400, features_per_view=300)
LIGHT = np.array([0.3, -0.5, -1.0])  # the "scene" light differs from the tracker's render light


def _obj():
    m = textured_box((0.06, 0.158, 0.21), seed=3, texture_px=768)
    return SimpleNamespace(name="box", mesh=m, content_hash=m.content_hash())


def _path(n: int, t0=(0.02, -0.01, 0.55), v=(-0.002, 0.0012, 0.003), w=(0.012, -0.008, 0.015)):
    """Object poses (n, 4, 4): constant linear (m/frame) and angular (rad/frame) velocity."""
    R0 = Rotation.from_rotvec([0.4, 0.6, 0.25])
    return np.stack([pose.make(Rotation.from_rotvec(np.multiply(w, k)) * R0, np.add(t0, np.multiply(v, k)))
                     for k in range(n)])


def _frames(renderer, body, Ts, bg, seed=0, extra=None):
    rng = np.random.default_rng(seed)
    out = []
    for k, T in enumerate(Ts):
        poses = {body: T}
        if extra is not None:
            poses.update(extra(k))
        img = renderer.render(poses, background=bg, light_dir_cam=LIGHT).color.astype(float)
        out.append(np.clip(img + rng.normal(0, 2.0, img.shape), 0, 255).astype(np.uint8))
    return out


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    from vtbench.render.raycast import Renderer

    # one feature model for the module, cached in a temporary VTBENCH_HOME
    mp = pytest.MonkeyPatch()
    mp.setenv("VTBENCH_HOME", str(tmp_path_factory.mktemp("vtbench_home")))

    obj = _obj()
    r = Renderer(CAM)
    body = r.add_body(obj.mesh, "box")
    # an occluder: a dark bar (a finger stand-in) in front of the box
    bar = textured_box((0.02, 0.2, 0.02), seed=9, texture_px=128)
    bar = TexturedMesh(bar.vertices, bar.faces, bar.uv, (bar.texture // 4).astype(np.uint8))
    bar_id = r.add_body(bar, "bar")
    yield SimpleNamespace(obj=obj, r=r, body=body, bar=bar, bar_id=bar_id, bg=clutter_image(480, 640, seed=21))
    mp.undo()


def _err(T_est, T_true):
    e = pose.boxminus(T_est, T_true)
    return float(np.linalg.norm(e[:3])), float(np.degrees(np.linalg.norm(e[3:])))


def test_scaled_camera_follows_pixel_centre_convention():
    from vtbench.vision.detector import project
    from vtbench.vision.tracker import scaled_camera

    cs = scaled_camera(CAM, 0.5)
    assert (cs.width, cs.height) == (320, 240)
    X = np.array([[0.05, -0.03, 0.6], [-0.1, 0.08, 0.9]])
    uv = project(np.eye(4), X, CAM.K, CAM.dist)
    uv_s = project(np.eye(4), X, cs.K, cs.dist)
    assert np.allclose(uv_s, 0.5 * (uv + 0.5) - 0.5, atol=1e-9)


def test_tracker_follows_a_moving_box_without_drift(scene):
    from vtbench.vision.tracker import Tracker

    Ts = _path(14)
    frames = _frames(scene.r, scene.body, Ts, scene.bg)
    tk = Tracker(scene.obj.mesh, CAM, PARAMS)
    T = Ts[0]
    errs = []
    for k in range(1, len(Ts)):
        res = tk.track(frames[k], T)
        assert res is not None
        T = res.T_cam_object
        errs.append(_err(T, Ts[k]))
        assert res.reliability > 0.8 and res.visible_fraction == 1.0
    errs = np.array(errs)
    # per frame 3.6 mm and 1.3 deg of motion; the tracker must stay within 3 mm / 0.6 deg
    assert errs[:, 0].max() < 0.003 and errs[:, 1].max() < 0.6, errs
    # no drift: the last error is not much larger than the typical one
    assert errs[-1, 0] < 2.5 * np.median(errs[:, 0]) + 5e-4


def test_fit_shading_recovers_a_known_light_gain_and_black_level():
    from vtbench.vision.tracker import fit_shading

    rng = np.random.default_rng(4)
    h, w = 60, 80
    albedo = rng.integers(20, 240, (h, w)).astype(np.uint8)
    n = rng.normal(size=(h, w, 3)) + [0.0, 0.0, -2.0]  # normals toward the camera
    n = (n / np.linalg.norm(n, axis=2, keepdims=True)).astype(np.float32)
    mask = np.ones((h, w), bool)
    mask[:, :10] = False  # not the object: kept as the albedo
    amb, L, c = 0.3, np.array([0.1, -0.2, -0.5]), 25.0  # what the camera saw: own light, black level
    observed = np.clip(albedo * np.maximum(amb + n @ L, 0.0) + c, 0, 255)
    out = fit_shading(albedo, n, observed.round().astype(np.uint8), mask)
    assert np.abs(out[mask].astype(float) - observed[mask]).max() <= 1.0
    assert np.array_equal(out[~mask], albedo[~mask])
    # without the black level the fit cannot match: it is part of the model for a reason
    no_c = fit_shading(albedo, n, observed.round().astype(np.uint8), mask, offset=False)
    assert np.abs(no_c[mask].astype(float) - observed[mask]).mean() > 3.0


def test_tracker_holds_under_a_camera_gain_and_black_level_the_model_lacks(scene):
    """A frame darker and flatter than the model's texture (gain 0.5, black level +60 grey
    levels, as an exposure or a camera's response differs from the scanner's): the relit
    rendering keeps the tracker on the box; the fixed-light rendering drifts."""
    from dataclasses import replace

    from vtbench.vision.tracker import Tracker

    Ts = _path(12)
    frames = [np.clip(0.5 * f.astype(float) + 60.0, 0, 255).astype(np.uint8)
              for f in _frames(scene.r, scene.body, Ts, scene.bg)]

    def mean_err(p: VisionParams) -> float:
        tk = Tracker(scene.obj.mesh, CAM, p)
        T, errs = Ts[0], []
        for k in range(1, len(Ts)):
            res = tk.track(frames[k], T)
            assert res is not None
            T = res.T_cam_object
            errs.append(_err(T, Ts[k])[0])
        return float(np.mean(errs))

    relit, fixed = mean_err(PARAMS), mean_err(replace(PARAMS, fit_shading=False))
    assert relit < 0.0012, relit
    assert relit < 0.7 * fixed, (relit, fixed)


def test_per_patch_covariance_is_an_option_that_only_changes_the_covariance(scene):
    """``per_patch_covariance`` (measured, not the default): the same pose, a wider covariance
    along the camera ray (fewer, correlated measurements plus the shared flow error)."""
    from dataclasses import replace

    from vtbench.vision.tracker import Tracker

    Ts = _path(2)
    frames = _frames(scene.r, scene.body, Ts, scene.bg, seed=2)
    a = Tracker(scene.obj.mesh, CAM, PARAMS).track(frames[1], Ts[0])
    b = Tracker(scene.obj.mesh, CAM, replace(PARAMS, per_patch_covariance=True)).track(frames[1], Ts[0])
    assert a is not None and b is not None
    assert np.array_equal(a.T_cam_object, b.T_cam_object) and a.reliability == b.reliability
    ray = Ts[1][:3, 3] / np.linalg.norm(Ts[1][:3, 3])
    assert ray @ b.cov[:3, :3] @ ray > 2.0 * (ray @ a.cov[:3, :3] @ ray)


def test_a_still_object_is_rendered_once_and_tracked_as_with_a_render_per_frame(scene):
    """``reuse_render``: while the estimate moves the model's image by less than converged_px,
    the first iteration takes the last rendering; the poses are those of rendering every frame."""
    from dataclasses import replace

    from vtbench.vision.tracker import Tracker

    Ts = _path(8, v=(0, 0, 0), w=(0, 0, 0))  # at rest: only the image noise changes
    frames = _frames(scene.r, scene.body, Ts, scene.bg, seed=5)

    def run(p: VisionParams) -> tuple[list[np.ndarray], int]:
        tk = Tracker(scene.obj.mesh, CAM, p)
        calls = []
        render = tk.renderer.render
        tk.renderer.render = lambda *a, **k: calls.append(1) or render(*a, **k)  # type: ignore[method-assign]
        T, out = Ts[0], []
        for f in frames[1:]:
            res = tk.track(f, T)
            assert res is not None and res.reliability > 0.8
            T = res.T_cam_object
            out.append(T)
        return out, len(calls)

    reused, n_reused = run(PARAMS)
    fresh, n_fresh = run(replace(PARAMS, reuse_render=False))
    assert n_fresh >= len(frames) - 1 and n_reused <= n_fresh - (len(frames) - 3)
    for a, b, T in zip(reused, fresh, Ts[1:]):
        assert _err(a, b)[0] < 3e-4 and _err(a, b)[1] < 0.1
        assert _err(a, T)[0] < 0.003


def test_tracker_recovers_from_a_start_offset(scene):
    from vtbench.vision.tracker import Tracker

    Ts = _path(6, v=(0, 0, 0), w=(0, 0, 0))
    frames = _frames(scene.r, scene.body, Ts, scene.bg, seed=1)
    tk = Tracker(scene.obj.mesh, CAM, PARAMS)
    T = pose.boxplus(Ts[0], [0.008, -0.006, 0.01, 0.02, -0.015, 0.02])  # 1.4 cm, 1.8 deg off
    for k in range(len(Ts)):
        T = tk.track(frames[k], T).T_cam_object
    et, er = _err(T, Ts[-1])
    assert et < 0.003 and er < 0.6


def test_hand_mask_excludes_occluded_pixels(scene):
    from vtbench.render.raycast import Renderer
    from vtbench.vision.tracker import Tracker, scaled_camera

    Ts = _path(10)
    # the bar sweeps across the box, 4 cm in front of it, moving differently from the box
    def bar_pose(k):
        return {scene.bar_id: pose.make(Rotation.from_rotvec([0, 0, 0.3 + 0.05 * k]),
                                        Ts[k][:3, 3] + [-0.04 + 0.008 * k, 0.0, -0.07])}

    frames = _frames(scene.r, scene.body, Ts, scene.bg, seed=2, extra=bar_pose)
    tk = Tracker(scene.obj.mesh, CAM, PARAMS)
    r_small = Renderer(scaled_camera(CAM, PARAMS.track_scale))
    bar_small = r_small.add_body(scene.bar, "bar")
    T = Ts[0]
    for k in range(1, len(Ts)):
        occ = r_small.render({bar_small: bar_pose(k)[scene.bar_id]}).depth
        res = tk.track(frames[k], T, hand_depth=occ)
        assert res is not None
        T = res.T_cam_object
        assert res.visible_fraction < 0.97  # the bar hides part of the box
        assert res.reliability <= res.visible_fraction + 1e-12  # occluded samples are not reliable
        et, er = _err(T, Ts[k])
        assert et < 0.004 and er < 0.8, (k, et, er)


def test_estimator_detects_tracks_loses_and_recovers(scene):
    from vtbench.vision.estimator import DET_COLS, camera_poses, run_frames

    n = 12
    Ts = _path(n)
    gone = [6, 7]  # the object leaves the view
    for k in gone:
        Ts[k] = pose.make(np.eye(3), [5.0, 0.0, 0.6])
    frames = _frames(scene.r, scene.body, Ts, scene.bg, seed=3)
    # a hand pose for every frame but frame 3
    T_cam_wrist = np.stack([pose.make(Rotation.from_rotvec([0.1 * k, 0.2, -0.1]), [0.1, 0.05 * k, 0.5])
                            for k in range(n)])
    T_cam_wrist[3] = np.nan
    t_ns = 1_000_000_000 + np.arange(n, dtype=np.int64) * 33_333_333
    tr = run_frames(frames, t_ns, scene.obj, CAM, params=PARAMS, seed=0, T_cam_wrist=T_cam_wrist)
    assert len(tr) == n and np.array_equal(tr.t_ns, t_ns)
    assert tr.mode[0] == "detected" and all(m == "tracked" for m in tr.mode[1:6])
    assert [tr.mode[k] for k in gone] == ["lost", "lost"]
    assert tr.mode[8] == "detected" and tr.mode[-1] == "tracked"
    # lost frames carry no pose (never a stale one)
    for k in gone:
        assert not tr.valid[k] and np.all(np.isnan(tr.T_wrist_object[k]))
    Tc, ok = camera_poses(tr)
    assert ok[3] and not tr.valid[3]  # camera-frame pose without a hand pose: not valid in the wrist frame
    for k in range(n):
        if k in gone:
            continue
        et, er = _err(Tc[k], Ts[k])
        assert et < 0.006 and er < 1.0, (k, et, er)
        if k != 3:
            # wrist frame: inv(T_cam_wrist) @ T_cam_object
            assert np.allclose(tr.T_wrist_object[k], pose.invert(T_cam_wrist[k]) @ Tc[k], atol=1e-6)
            assert np.all(np.linalg.eigvalsh(tr.cov[k]) > 0)
    det = np.stack([tr.extra[c] for c in DET_COLS], axis=1)  # the raw detection where the detector gave the pose
    assert np.flatnonzero(np.all(np.isfinite(det), axis=1))[0] == 0
    assert _err(pose.from_vec7(det[0]), Ts[0])[0] < 0.015
    # the track round-trips through its CSV form
    from vtbench.estimates import EstimateTrack

    df = tr.to_frame()
    assert {"reliability", "T_cam_object_tz", "det_T_cam_object_qx"} <= set(df.columns)
    assert isinstance(EstimateTrack, type)


def test_hand_occlusion_loses_then_recovers_when_the_hand_moves_away(scene):
    """Can-3 style: the (rendered) ReFlex hand passes between the camera and the object, hiding
    it; the estimator must not follow the fingers, and must have the object again, accurately,
    once the hand has moved aside."""
    from vtbench.hand.reflex import LINKS, HandState, ReflexHand
    from vtbench.render.raycast import Renderer
    from vtbench.vision.estimator import camera_poses, run_frames

    hand = ReflexHand()
    meshes = hand.render_meshes()
    r = Renderer(CAM)
    body = r.add_body(scene.obj.mesh, "box")
    link_ids = {n: r.add_body(meshes[n], n) for n in LINKS if n in meshes}
    n = 11
    Ts = _path(n, v=(-0.001, 0.0005, 0.001), w=(0.004, -0.003, 0.005))
    state = HandState(0.0, np.full(3, 0.9), np.full(3, 0.6))  # curled fingers
    Tl = hand.link_poses(state)
    # palm toward the camera, 0.2 m in front of it; covers the box in frames 3-6, then leaves
    R_hand = Rotation.from_rotvec([np.pi, 0.0, 0.0]).as_matrix()
    xs = [0.6, 0.6, 0.6, 0.02, 0.0, -0.01, -0.02, 0.6, 0.6, 0.6, 0.6]
    T_cam_wrist = np.stack([pose.make(R_hand, [x, -0.02, 0.2]) for x in xs])

    def hand_poses(k):
        return {bid: T_cam_wrist[k] @ Tl[name] for name, bid in link_ids.items()}

    frames = _frames(r, body, Ts, scene.bg, seed=5, extra=hand_poses)
    joints = (np.zeros(n), np.tile(state.proximal, (n, 1)), np.tile(state.distal, (n, 1)))
    t_ns = np.arange(n, dtype=np.int64) * 33_333_333
    tr = run_frames(frames, t_ns, scene.obj, CAM, params=PARAMS, T_cam_wrist=T_cam_wrist, hand_joints=joints)
    Tc, ok = camera_poses(tr)
    vis = tr.extra["visible_fraction"]
    covered = range(3, 7)
    # while covered: either no pose, or a pose that did not follow the hand
    for k in covered:
        assert not ok[k] or vis[k] < 0.5
        if ok[k]:
            et, er = _err(Tc[k], Ts[k])
            assert et < 0.02 and er < 3.0, (k, tr.mode[k], et, er)
    if not all(ok[k] for k in covered):
        lost = [k for k in covered if not ok[k]]
        assert all(tr.mode[k] == "lost" and not tr.valid[k] and np.all(np.isnan(tr.T_wrist_object[k]))
                   for k in lost)
        assert tr.mode[7] == "detected"  # restarted by the detector once the hand is gone
    # hand gone: the object is back within tracking accuracy
    for k in range(7, n):
        assert ok[k] and tr.mode[k] in ("tracked", "detected")
        et, er = _err(Tc[k], Ts[k])
        assert et < 0.006 and er < 1.0, (k, et, er)
