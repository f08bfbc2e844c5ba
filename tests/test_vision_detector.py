"""Vision detector: SIFT feature model + FLANN + RANSAC PnP against known rendered poses."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vtbench import pose
from vtbench.io.trial import CameraInfo
from vtbench.vision.params import VisionParams
from vtbench.vision.synthetic import clutter_image, textured_box

PARAMS = VisionParams(n_views=20, view_size_px=400, features_per_view=300)
K = np.array([[610.0, 0.0, 322.0], [0.0, 605.0, 241.0], [0.0, 0.0, 1.0]])
CAM = CameraInfo(640, 480, K, np.array([0.04, -0.03, 0.0005, -0.0003, 0.0]))


def _obj(seed: int = 3):
    m = textured_box((0.06, 0.158, 0.21), seed=seed, texture_px=768)
    return SimpleNamespace(name="box", mesh=m, content_hash=m.content_hash())


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    from vtbench.render.raycast import Renderer
    from vtbench.vision.detector import Detector
    from vtbench.vision.features import build_feature_model

    obj = _obj()
    fm = build_feature_model(obj, PARAMS)
    r = Renderer(CAM)
    body = r.add_body(obj.mesh, "box")
    return SimpleNamespace(obj=obj, fm=fm, det=Detector(fm, CAM, PARAMS), r=r, body=body)


def _err(T_est, T_true):
    e = pose.boxminus(T_est, T_true)
    return float(np.linalg.norm(e[:3])), float(np.degrees(np.linalg.norm(e[3:])))


def test_feature_points_lie_on_the_model_surface(setup):
    fm = setup.fm
    assert len(fm) > 500 and fm.n_views == PARAMS.n_views
    half = np.array([0.03, 0.079, 0.105])
    # every back-projected point is on the box surface: inside, and on (at least) one face
    gap = np.abs(np.abs(fm.points) - half).min(axis=1)
    assert np.all(np.abs(fm.points) <= half + 1e-4)
    assert np.percentile(gap, 99) < 5e-4
    # normals are unit and point out of the face the point is on
    assert np.allclose(np.linalg.norm(fm.normals, axis=1), 1.0, atol=1e-3)
    assert np.mean(np.einsum("ij,ij->i", fm.normals, fm.points) > 0) > 0.99


@pytest.mark.parametrize(
    "dist_m, rotvec, shift",
    [
        (0.45, (0.3, 0.5, 0.2), (0.03, -0.02)),
        (0.60, (2.6, 0.3, -1.0), (-0.06, 0.03)),  # upside down, other faces
        (0.75, (-0.5, 2.0, 0.1), (0.05, 0.04)),  # far: about 150 px tall
        (0.35, (0.1, -0.6, 1.9), (0.0, 0.0)),  # close, rotated in the image plane
    ],
)
def test_detects_textured_box_over_clutter(setup, dist_m, rotvec, shift):
    T = pose.make(Rotation.from_rotvec(rotvec), [shift[0], shift[1], dist_m])
    bg = clutter_image(480, 640, seed=int(100 * dist_m))
    img = setup.r.render({setup.body: T}, background=bg, light_dir_cam=np.array([0.3, -0.4, -1.0])).color
    rng = np.random.default_rng(1)
    img = np.clip(img + rng.normal(0, 2.0, img.shape), 0, 255).astype(np.uint8)
    d = setup.det.detect(img)
    assert d is not None, setup.det.last_reason
    et, er = _err(d.T_cam_object, T)
    # bounds (a small 20-view test model): 2.5 % of the distance in translation (depth is
    # the weak direction of a monocular pose), 3 deg; the paper's real detections: 1.4-3.7 cm
    assert et < 0.025 * dist_m, (et, er)
    assert er < 3.0, (et, er)
    assert d.n_inliers >= PARAMS.min_inliers and d.rmse_px < PARAMS.max_rmse_px
    assert 0 < d.confidence <= 1
    # the covariance is a proper 6x6 covariance
    assert d.cov.shape == (6, 6) and np.all(np.linalg.eigvalsh(d.cov) > 0)


def test_frames_without_the_object_give_no_pose(setup):
    for seed in (7, 8, 9):
        assert setup.det.detect(clutter_image(480, 640, seed=seed)) is None
    # another textured box (different texture) is not this object either
    other = _obj(seed=11)
    from vtbench.render.raycast import Renderer

    r = Renderer(CAM)
    b = r.add_body(other.mesh, "other")
    T = pose.make(Rotation.from_rotvec((0.3, 0.5, 0.2)), [0.0, 0.0, 0.5])
    img = r.render({b: T}, background=clutter_image(480, 640, seed=12)).color
    assert setup.det.detect(img) is None


def test_mask_and_roi_restrict_the_search(setup):
    T = pose.make(Rotation.from_rotvec((0.3, 0.5, 0.2)), [0.1, 0.0, 0.5])
    img = setup.r.render({setup.body: T}, background=clutter_image(480, 640, seed=3)).color
    roi = setup.r.body_roi(setup.body, T)
    d_roi = setup.det.detect(img, roi=(roi[0] - 10, roi[1] - 10, roi[2] + 10, roi[3] + 10))
    assert d_roi is not None and _err(d_roi.T_cam_object, T)[0] < 0.0125
    # the inliers lie inside the ROI, with image coordinates of the full frame
    assert np.all(d_roi.inlier_uv[:, 0] >= roi[0] - 10) and np.all(d_roi.inlier_uv[:, 0] < roi[2] + 10)
    mask = np.ones((480, 640), bool)
    mask[:, roi[0] - 10 : roi[2] + 10] = False  # hide the object
    assert setup.det.detect(img, mask=mask) is None


def test_detection_is_deterministic(setup):
    T = pose.make(Rotation.from_rotvec((0.3, 0.5, 0.2)), [0.0, 0.0, 0.5])
    img = setup.r.render({setup.body: T}, background=clutter_image(480, 640, seed=5)).color
    a = setup.det.detect(img, seed=4)
    b = setup.det.detect(img, seed=4)
    assert a is not None and np.array_equal(a.T_cam_object, b.T_cam_object)


def test_feature_cache_roundtrip(setup, tmp_path, monkeypatch):
    from vtbench.vision.features import FeatureModel, feature_cache_path, get_feature_model

    monkeypatch.setenv("VTBENCH_HOME", str(tmp_path))
    path = feature_cache_path(setup.obj, PARAMS)
    assert str(path).startswith(str(tmp_path)) and setup.obj.content_hash[:20] in path.name
    setup.fm.save(path)
    fm = get_feature_model(setup.obj, PARAMS)  # read from the cache, not rebuilt
    assert np.array_equal(fm.descriptors, setup.fm.descriptors) and np.array_equal(fm.points, setup.fm.points)
    assert isinstance(FeatureModel.load(path), FeatureModel)
    # another parameter set is another cache entry
    assert feature_cache_path(setup.obj, VisionParams(n_views=21)) != path


def test_bad_settings_are_rejected():
    from vtbench.errors import VtbenchError

    with pytest.raises(VtbenchError, match="flow_preset"):
        VisionParams(flow_preset="slow")
    with pytest.raises(VtbenchError, match="unknown vision setting"):
        VisionParams.from_dict({"n_veiws": 3})
    assert VisionParams.from_dict({"ratio": 0.7}).ratio == 0.7


def test_stated_false_detection_rate(setup):
    """The acceptance test promises at most ``max_false_detections`` (0.01) false poses per call
    under random matches: 40 frames of clutter and of another textured box give none (the
    binomial chance of >= 1 in 40 at the promised rate is 33 %, so 0 does not prove the rate,
    but a detector tuned loosely would fail here)."""
    from vtbench.render.raycast import Renderer

    other = _obj(seed=21)
    r = Renderer(CAM)
    b = r.add_body(other.mesh, "other")
    rng = np.random.default_rng(5)
    found = []
    for i in range(40):
        bg = clutter_image(480, 640, seed=300 + i)
        if i % 2:
            T = pose.make(Rotation.from_rotvec(rng.normal(0, 1.5, 3)), [rng.uniform(-0.05, 0.05), rng.uniform(-0.04, 0.04), rng.uniform(0.4, 0.7)])
            bg = r.render({b: T}, background=bg).color
        if setup.det.detect(bg, seed=i) is not None:
            found.append(i)
    assert found == []


def test_no_detection_says_why(setup, monkeypatch):
    """A track without any pose carries one line saying why (best candidate vs needed)."""
    from vtbench.vision import estimator as est

    monkeypatch.setattr("vtbench.vision.features.get_feature_model", lambda obj, params, **kw: setup.fm)
    frames = [clutter_image(480, 640, seed=400 + i) for i in range(3)]
    tr = est.run_frames(frames, np.arange(3) * 33_000_000, setup.obj, CAM, params=PARAMS,
                        T_cam_wrist=np.repeat(np.eye(4)[None], 3, 0), use_cache=False)
    assert not tr.valid.any()
    w = tr.diagnostics["warning"]
    assert w.startswith("vision: no detection in 3 frames; ") and "\n" not in w
    assert ("needed" in w) or ("most often" in w)


def test_nfa_needs_more_inliers_for_more_matches_and_larger_areas():
    from vtbench.vision.detector import inliers_needed, log10_nfa

    p = VisionParams()
    ks = [inliers_needed(m, 640 * 480, p) for m in (20, 100, 400, 1500)]
    assert ks == sorted(ks) and ks[0] >= p.min_inliers and ks[-1] > ks[0]
    assert inliers_needed(200, 640 * 480, p) < inliers_needed(200, 200 * 200, p)
    # hand-computed: M = 10, k = 6, p0 = 0.01, one candidate:
    # 6 * C(10, 6) * C(6, 4) * 0.01^2 = 6 * 210 * 15 * 1e-4 = 1.89
    assert log10_nfa(10, 6, 0.01) == pytest.approx(np.log10(1.89), abs=1e-9)
