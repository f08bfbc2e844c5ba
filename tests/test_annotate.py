"""vtbench annotate: AprilTag ground truth against known poses, flags, files and bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vtbench import pose
from vtbench.cli.main import main
from vtbench.errors import VtbenchError
from vtbench.groundtruth.annotate import (
    AnnotateOptions,
    _Det,
    _reject_reprojection_outliers,
    _resolve_ambiguity,
    annotate_and_save,
    annotate_trial,
    tag_pose_candidates,
)
from vtbench.groundtruth.io import DETECTION_COLUMNS, load_detections, load_groundtruth
from vtbench.groundtruth.synth import make_tag_trial
from vtbench.io.trial import CameraInfo, TagSpec, load_meta, load_trial
from vtbench.render.tags import tag_corners

K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])


def _errors(T_est: np.ndarray, T_true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    mm = np.linalg.norm(T_est[:, :3, 3] - T_true[:, :3, 3], axis=1) * 1000
    deg = np.degrees(Rotation.from_matrix(T_est[:, :3, :3] @ np.swapaxes(T_true[:, :3, :3], 1, 2)).magnitude())
    return mm, deg


@pytest.fixture(scope="module")
def scene_trial(tmp_path_factory):
    root = tmp_path_factory.mktemp("gt") / "trial_a"
    scene = make_tag_trial(root, n_frames=12, hide_object=(4, 5), seed=1)
    return root, scene


def test_ground_truth_matches_known_poses(scene_trial) -> None:
    root, scene = scene_trial
    res = annotate_trial(load_trial(root))
    gt = res.groundtruth
    q = list(gt.quality)
    assert q[4] == q[5] == "no_object_tag"
    assert all(x == "ok" for i, x in enumerate(q) if i not in (4, 5))
    assert np.all(np.isnan(gt.T_wrist_object[[4, 5]])) and np.all(np.isnan(gt.T_cam_object[[4, 5]]))
    assert np.all(np.isfinite(gt.T_cam_wrist))  # the hand tag is seen everywhere
    ok = gt.ok
    assert ok.sum() == 10
    T_wo_true = pose.invert(scene.T_cam_wrist) @ scene.T_cam_object
    mm, deg = _errors(gt.T_wrist_object[ok], T_wo_true[ok])
    assert np.median(mm) < 2.0 and np.median(deg) < 0.5
    assert mm.max() < 6.0 and deg.max() < 1.5
    mm_w, deg_w = _errors(gt.T_cam_wrist, scene.T_cam_wrist)
    assert np.median(mm_w) < 2.0 and np.median(deg_w) < 0.5
    te = res.summary["truth_error"]
    assert te["frames"] == 10 and np.isclose(te["median_mm"], np.median(mm))
    assert np.isclose(te["max_deg"], deg.max())


def test_region_search_gives_the_whole_frame_answer(scene_trial, monkeypatch) -> None:
    """Tags searched in the regions predicted from the previous frame (the whole frame after
    the object tag disappears in frames 4-5, until it is back): the same ground truth as
    searching every whole frame, with most frames searched in regions only."""
    from vtbench.groundtruth.annotate import TagDetector

    root, _ = scene_trial
    trial = load_trial(root)
    regions: list[bool] = []
    orig = TagDetector._search_regions
    monkeypatch.setattr(TagDetector, "_search_regions", lambda self, g: (lambda r: (regions.append(r is not None), r)[1])(orig(self, g)))
    a = annotate_trial(trial, AnnotateOptions())
    b = annotate_trial(trial, AnnotateOptions(region_search=False))
    assert regions.count(True) >= 6 and regions.count(False) >= 1  # frame 4 falls back
    assert list(a.groundtruth.quality) == list(b.groundtruth.quality)
    ok = a.groundtruth.ok
    np.testing.assert_allclose(a.groundtruth.T_wrist_object[ok], b.groundtruth.T_wrist_object[ok], atol=2e-4)


def test_blur_reuse_keeps_the_truth_with_fewer_alignments(tmp_path, monkeypatch) -> None:
    """Tags moving slowly (60 frames of the smooth path): the template blur found in one frame
    is reused in the next while the tag moves under blur_reuse_px, with far fewer ECC
    alignments and the same accuracy against the known poses as searching it every frame."""
    import cv2

    root = tmp_path / "slow"
    scene = make_tag_trial(root, n_frames=60, seed=2, supersample=2)
    trial = load_trial(root)
    calls = [0]
    ecc = cv2.findTransformECC
    monkeypatch.setattr(cv2, "findTransformECC", lambda *a: (calls.__setitem__(0, calls[0] + 1), ecc(*a))[1])
    errs, n_calls = {}, {}
    for name, o in (("reuse", AnnotateOptions(blur_reuse_px=3.0)), ("search", AnnotateOptions(blur_reuse_s=0.0))):
        calls[0] = 0
        gt = annotate_trial(trial, o).groundtruth
        n_calls[name] = calls[0]
        T_wo_true = pose.invert(scene.T_cam_wrist) @ scene.T_cam_object
        errs[name] = _errors(gt.T_wrist_object[gt.ok], T_wo_true[gt.ok])
        assert gt.ok.sum() == 60
    assert n_calls["reuse"] < 0.6 * n_calls["search"], n_calls
    for k in (0, 1):  # mm, deg: the medians within 10 % (or 0.05 mm / 0.01 deg) of the full search's
        a, b = np.median(errs["reuse"][k]), np.median(errs["search"][k])
        assert a <= max(1.1 * b, b + (0.05, 0.01)[k]), (k, a, b)


def test_files_roundtrip_and_up_to_date(scene_trial, tmp_path) -> None:
    src, _ = scene_trial
    root = tmp_path / "t"
    shutil.copytree(src, root)
    s1, computed = annotate_and_save(root)
    assert computed
    s2, computed2 = annotate_and_save(root)
    assert not computed2 and s2["fingerprint"] == s1["fingerprint"]
    _, computed3 = annotate_and_save(root, force=True)
    assert computed3
    gt = load_groundtruth(root)
    res = annotate_trial(load_trial(root))
    assert np.array_equal(gt.quality, res.groundtruth.quality)
    ok = gt.ok
    assert np.allclose(gt.T_wrist_object[ok], res.groundtruth.T_wrist_object[ok], atol=1e-8)
    assert np.all(np.isnan(gt.T_wrist_object[~ok]))
    det = load_detections(root)
    assert list(det.columns) == list(DETECTION_COLUMNS)
    assert set(det["tag_id"]) == {3, 7} and len(det) == 12 + 10
    assert det["reliable"].all() and (det["reproj_err_px"] < 0.5).all()
    summary = json.loads((root / "derived/groundtruth/summary.json").read_text())
    assert summary["quality"] == {"no_object_tag": 2, "ok": 10}
    # raw data untouched
    assert not (root / "camera" / "derived").exists()


def test_gap_interpolation_is_named_and_marked(scene_trial) -> None:
    root, scene = scene_trial
    trial = load_trial(root)
    short = annotate_trial(trial, AnnotateOptions(interpolate_gaps=1)).groundtruth
    assert list(short.quality[[4, 5]]) == ["no_object_tag"] * 2  # gap of 2 > 1: left alone
    gt = annotate_trial(trial, AnnotateOptions(interpolate_gaps=2)).groundtruth
    assert list(gt.quality[[4, 5]]) == ["interpolated"] * 2
    assert gt.ok[[4, 5]].all() and not gt.measured[[4, 5]].any()
    T_true = pose.invert(scene.T_cam_wrist) @ scene.T_cam_object
    # equals the slerp of the true poses of the bounding frames 3 and 6 (up to measurement error)
    t = scene.frame_t_ns.astype(float)
    expect = pose.interpolate(t[[3, 6]], T_true[[3, 6]], t[[4, 5]])
    mm, deg = _errors(gt.T_wrist_object[[4, 5]], expect)
    assert mm.max() < 5 and deg.max() < 1.0


def test_distorted_camera_is_undistorted(tmp_path) -> None:
    cam = CameraInfo(640, 480, K, np.array([-0.28, 0.09, 0.0008, -0.0005, 0.0]), 30.0)
    root = tmp_path / "dist"
    scene = make_tag_trial(root, n_frames=6, camera=cam, seed=3)
    res = annotate_trial(load_trial(root))
    assert res.summary["undistortion"].startswith("corner points")
    gt = res.groundtruth
    assert gt.ok.all()
    mm, deg = _errors(gt.T_wrist_object, pose.invert(scene.T_cam_wrist) @ scene.T_cam_object)
    assert np.median(mm) < 2.0 and np.median(deg) < 0.5
    # raw-image corners in detections.csv lie on the distorted projection of the true corners
    import cv2

    d = res.detections[res.detections.tag_id == 3].iloc[0]
    T = scene.T_cam_wrist[int(d.frame)] @ scene.T_wrist_tag
    uv, _ = cv2.projectPoints(tag_corners(0.04), cv2.Rodrigues(T[:3, :3])[0], T[:3, 3], K, cam.dist)
    got = np.array([[d[f"c{k}_u"], d[f"c{k}_v"]] for k in range(4)])
    assert np.abs(got - uv.reshape(4, 2)).max() < 0.5


def test_distorted_tags_are_as_accurate_as_undistorted() -> None:
    """Tags near the edge of a wide-angle lens (k1 = -0.25, k2 = 0.05), rendered exactly, Gaussian
    blur 0.7 px, noise 1: detected and refined in the raw frame, their corners undistorted as
    points, they have no depth bias. Undistorting the whole frame (cv2.remap) before the
    refinement resampled the tags' edges: corners 0.01 px outward, tags 0.15 mm too near."""
    import cv2

    from vtbench.groundtruth.annotate import TagDetector
    from vtbench.groundtruth.synth import add_noise, pixel_rays, render_planes, tag_plane

    cam = CameraInfo(640, 480, K, np.array([-0.25, 0.05, 0.0, 0.0, 0.0]))
    rays = pixel_rays(cam, 3)
    tags = [TagSpec(k, 0.04, "object", np.eye(4)) for k in range(8)]
    det = TagDetector(cam, tags, AnnotateOptions())
    rng = np.random.default_rng(0)
    depth, radial = [], []
    for k in range(8):
        ang = 2 * np.pi * (k + rng.uniform(0, 0.5)) / 8
        z = rng.uniform(0.4, 0.5)
        T = pose.make(Rotation.from_rotvec(rng.normal(0, 0.35, 3)), [0.42 * z * np.cos(ang), 0.32 * z * np.sin(ang), z])
        img = add_noise(cv2.GaussianBlur(render_planes(cam, [tag_plane(k, 0.04, T)], rays=rays), (0, 0), 0.7), 1.0, k)
        d = det.detect(10 * k, img)
        assert len(d) == 1 and d[0].refined and d[0].sols
        ray = T[:3, 3] / np.linalg.norm(T[:3, 3])
        depth.append(1e3 * float((d[0].T[:3, 3] - T[:3, 3]) @ ray))
        rvec = cv2.Rodrigues(T[:3, :3])[0]
        uv = cv2.projectPoints(tag_corners(0.04), rvec, T[:3, 3], K, None)[0].reshape(4, 2)
        out = (uv - uv.mean(0)) / np.linalg.norm(uv - uv.mean(0), axis=1, keepdims=True)
        radial.append(float(np.sum((d[0].corners_ud - uv) * out, axis=1).mean()))
        # the raw-frame corners lie on the distorted projection
        raw = cv2.projectPoints(tag_corners(0.04), rvec, T[:3, 3], K, cam.dist)[0].reshape(4, 2)
        assert np.abs(d[0].corners_raw - raw).max() < 0.1
    assert abs(np.mean(radial)) < 0.005, radial  # whole-frame remap: +0.012
    assert np.median(np.abs(depth)) < 0.1, depth  # whole-frame remap: 0.15 mm


def test_ambiguity_resolved_by_temporal_consistency() -> None:
    """The wrong IPPE solution made 'best' by noise is rejected in favour of the one that
    agrees with the neighbouring frames."""
    size = 0.03
    dets = []
    for f in range(5):
        T = pose.make(Rotation.from_euler("xyz", [30 + f, -6, 30], degrees=True), [0.02, 0.0, 0.4])
        uv = (pose.apply(T, tag_corners(size)) @ K.T)
        uv = uv[:, :2] / uv[:, 2:]
        sols, errs = tag_pose_candidates(uv, size, K)
        assert len(sols) == 2
        d = _Det(f, 7, "tag36h11", "object", uv, uv, 100.0, 0, 40.0, sols=sols, errs=errs)
        if f == 2:  # noise made the flipped solution look (slightly) better
            d.sols, d.errs = [sols[1], sols[0]], [0.10, 0.12]
        dets.append(d)
    o = AnnotateOptions()
    window = o.frame_counts(1 / 30).temporal_window
    _resolve_ambiguity(dets, o, window)
    d = dets[2]
    assert d.ambiguous
    Ttrue = pose.make(Rotation.from_euler("xyz", [32, -6, 30], degrees=True), [0.02, 0.0, 0.4])
    ang = np.degrees(Rotation.from_matrix(d.T[:3, :3] @ Ttrue[:3, :3].T).magnitude())
    assert ang < 0.1
    # without neighbours, an ambiguous detection whose solutions disagree is rejected
    lone = [dets[2]]
    lone[0].reason = ""
    _resolve_ambiguity(lone, o, window)
    assert lone[0].reason == "ambiguous"


def test_reprojection_outlier_is_rejected() -> None:
    """A detection whose best pose fits its corners 100x worse than the tag's usual (a partly
    hidden tag) is rejected although it passes the absolute 2 px limit; the others are kept."""
    eye = np.eye(4)
    errs = [0.02, 0.015, 0.012, 1.5, 0.018, 0.02, 0.25]
    dets = [_Det(f, 0, "tag36h11", "hand", np.zeros((4, 2)), np.zeros((4, 2)), 80.0, 0, 28.0,
                 sols=[eye, eye], errs=[e, 1.0]) for f, e in enumerate(errs)]
    _reject_reprojection_outliers(dets, AnnotateOptions())
    assert [d.reason for d in dets] == ["", "", "", "reprojection_outlier", "", "", ""]  # 0.25 px: under the 0.3 px floor


def test_unreadable_frame_fails_the_trial(scene_trial, tmp_path) -> None:
    """The one unreadable-frame rule (docs/trial-format.md): truncated -> the load fails; a
    corrupt byte run (CRC mismatch) -> the read fails; both name the file."""
    src, _ = scene_trial
    root = tmp_path / "t"
    shutil.copytree(src, root)
    f = root / "camera/frames/000002.png"
    good = f.read_bytes()
    f.write_bytes(good[:200])  # truncated file
    with pytest.raises(VtbenchError, match=r"000002.png: frame 2 is unreadable \(truncated.*1 of"):
        load_trial(root)
    bad = bytearray(good)
    bad[len(bad) // 2] ^= 0xFF
    f.write_bytes(bytes(bad))
    with pytest.raises(VtbenchError, match=r"000002.png: frame 2 is unreadable \(chunk 'IDAT' fails its CRC"):
        annotate_trial(load_trial(root))


def test_wrong_tag_id_names_the_ids_seen(tmp_path) -> None:
    root = tmp_path / "wrong"
    make_tag_trial(root, n_frames=2, layout_ids=(3, 9), truth=False)
    with pytest.raises(VtbenchError, match=r"tag id 9 .*ids \[3, 7\] were"):
        annotate_trial(load_trial(root))


def test_no_tags_anywhere(tmp_path) -> None:
    from vtbench.io.trial import HandInfo, ObjectRef, TagSpec, TrialMeta, TrialWriter

    cam = CameraInfo(320, 240, K / [[2], [2], [1]], np.zeros(5))
    meta = TrialMeta("blank", "record", ObjectRef("cracker_box"), cam, HandInfo(),
                     [TagSpec(1, 0.04, "hand", np.eye(4)), TagSpec(2, 0.04, "object", np.eye(4))])
    with TrialWriter(tmp_path / "blank", meta) as w:
        for i in range(3):
            w.add_frame(1000 + i, np.full((240, 320, 3), 90 + 10 * i, np.uint8))
    with pytest.raises(VtbenchError, match="no AprilTags"):
        annotate_trial(load_trial(tmp_path / "blank"))


def test_zero_tag_size_is_refused_by_the_loader(scene_trial, tmp_path) -> None:
    src, _ = scene_trial
    root = tmp_path / "t"
    shutil.copytree(src, root)
    meta = json.loads((root / "meta.json").read_text())
    meta["tags"][1]["size_m"] = 0
    (root / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(VtbenchError, match=r"tag 7: size_m must be > 0"):
        load_meta(root)
    assert main(["annotate", str(root)]) == 2


def test_cli_json_and_overlay(scene_trial, tmp_path, capsys) -> None:
    src, _ = scene_trial
    root = tmp_path / "ds" / "t1"
    shutil.copytree(src, root)
    assert main(["annotate", str(root), "--json", "--overlay"]) == 0
    out = json.loads(capsys.readouterr().out)
    te = out["truth_error"]
    assert set(te) == {"median_mm", "max_mm", "median_deg", "max_deg", "frames"} and te["frames"] == 10
    assert len(list((root / "derived/groundtruth/overlay").glob("*.jpg"))) == 12
    # a dataset folder: pooled truth error, one entry per trial
    assert main(["annotate", str(tmp_path / "ds"), "--json"]) == 0
    ds = json.loads(capsys.readouterr().out)
    assert len(ds["trials"]) == 1 and ds["truth_error"]["frames"] == 10
    # a real recording (no truth/) has no truth_error
    shutil.rmtree(root / "truth")
    assert main(["annotate", str(root), "--json", "--force"]) == 0
    assert "truth_error" not in json.loads(capsys.readouterr().out)


def test_cli_wrong_id_one_line_error(tmp_path, capsys) -> None:
    root = tmp_path / "wrong"
    make_tag_trial(root, n_frames=2, layout_ids=(11, 7), truth=False)
    assert main(["annotate", str(root)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "tag id 11" in err and "[3, 7]" in err


def test_ecc_refinement_is_unbiased_and_sharper() -> None:
    """Refined corners of small tilted tags sit on the true projections (no shrink bias)."""
    import cv2

    from vtbench.groundtruth.annotate import TagDetector
    from vtbench.groundtruth.synth import add_noise, pixel_rays, render_planes, tag_plane
    from vtbench.io.trial import TagSpec

    cam = CameraInfo(640, 480, K, np.zeros(5))
    rays = pixel_rays(cam, 3)
    rng = np.random.default_rng(11)
    tags = [TagSpec(k, 0.03, "object", np.eye(4)) for k in range(8)]
    det_ecc = TagDetector(cam, tags, AnnotateOptions(refine="ecc"))
    det_raw = TagDetector(cam, tags, AnnotateOptions(refine="none"))
    radial, err_ecc, err_raw = [], [], []
    for k in range(8):
        T = pose.make(Rotation.from_rotvec(rng.normal(0, 0.5, 3)), [rng.uniform(-0.08, 0.08), rng.uniform(-0.05, 0.05), 0.5])
        img = add_noise(render_planes(cam, [tag_plane(k, 0.03, T)], rays=rays), 2.0, k)
        de, dr = det_ecc.detect(0, img), det_raw.detect(0, img)
        assert len(de) == len(dr) == 1 and de[0].refined
        uv, _ = cv2.projectPoints(tag_corners(0.03), cv2.Rodrigues(T[:3, :3])[0], T[:3, 3], K, None)
        uv = uv.reshape(4, 2)
        out = (uv - uv.mean(0)) / np.linalg.norm(uv - uv.mean(0), axis=1, keepdims=True)
        radial.append(np.sum((de[0].corners_ud - uv) * out, axis=1).mean())
        for d, acc in ((de[0], err_ecc), (dr[0], err_raw)):
            acc.append(np.degrees(Rotation.from_matrix(d.T[:3, :3] @ T[:3, :3].T).magnitude()))
    assert abs(np.mean(radial)) < 0.05
    assert np.median(err_ecc) < 0.2 and np.median(err_ecc) < np.median(err_raw)


def test_ecc_refinement_is_unbiased_on_blurred_tags() -> None:
    """A blurred tag (Gaussian sigma 1 px: optics, defocus, a renderer's texture filtering)
    pulls corners fitted with a sharp template inward (a depth bias); the template blur search
    removes it. Radial corner offset against the true projections, mean over tilted tags."""
    import cv2

    from vtbench.groundtruth.annotate import refine_corners_ecc
    from vtbench.groundtruth.synth import add_noise, pixel_rays, render_planes, tag_plane

    cam = CameraInfo(640, 480, K, np.zeros(5))
    rays = pixel_rays(cam, 3)
    rng = np.random.default_rng(4)
    radial: dict[float, list[float]] = {0.0: [], 2.0: []}
    for k in range(8):
        T = pose.make(Rotation.from_rotvec(rng.normal(0, 0.5, 3)), [rng.uniform(-0.08, 0.08), rng.uniform(-0.05, 0.05), 0.85])
        img = render_planes(cam, [tag_plane(k, 0.036, T)], rays=rays)
        grey = cv2.cvtColor(add_noise(cv2.GaussianBlur(img, (0, 0), 1.0), 2.0, k), cv2.COLOR_BGR2GRAY)
        uv, _ = cv2.projectPoints(tag_corners(0.036), cv2.Rodrigues(T[:3, :3])[0], T[:3, 3], K, None)
        uv = uv.reshape(4, 2)
        out = (uv - uv.mean(0)) / np.linalg.norm(uv - uv.mean(0), axis=1, keepdims=True)
        if np.linalg.norm(uv[0] - uv[1]) < 16:  # too small and steep to measure a bias on
            continue
        start = uv + rng.normal(0, 0.3, uv.shape)  # a detector's corners
        for max_blur, acc in radial.items():
            c = refine_corners_ecc(grey, start, k, "tag36h11", min_cc=0.5, max_blur_px=max_blur)
            assert c is not None
            acc.append(float(np.sum((c - uv) * out, axis=1).mean()))
    assert len(radial[0.0]) >= 6
    assert np.mean(radial[0.0]) < -0.06  # the sharp template's shrink (about -0.1 px on these 24 px tags)
    assert abs(np.mean(radial[2.0])) < 0.03, radial


def test_steep_blurred_tags_have_no_depth_bias() -> None:
    """Tags tilted 60 deg to the optical axis, Gaussian blur 1 px, on a grey surface: the depth
    of the tag (along the viewing ray) against the known pose. A sharp template puts the tag
    about 6 mm too far at 0.55-0.75 m; the blur-matched one within 1 mm."""
    import cv2

    from vtbench.groundtruth.annotate import TagDetector
    from vtbench.groundtruth.synth import Plane, add_noise, pixel_rays, render_planes, tag_plane
    from vtbench.io.trial import TagSpec

    cam = CameraInfo(640, 480, np.array([[615.0, 0, 319.5], [0, 615.0, 239.5], [0, 0, 1]]), np.zeros(5))
    rays = pixel_rays(cam, 3)
    tags = [TagSpec(k, 0.036, "object", np.eye(4)) for k in range(8)]
    dets = {b: TagDetector(cam, tags, AnnotateOptions(ecc_max_blur_px=b)) for b in (0.0, 2.0)}
    rng = np.random.default_rng(0)
    depth: dict[float, list[float]] = {0.0: [], 2.0: []}
    for k in range(12):
        az = rng.uniform(0, 2 * np.pi)
        T = pose.make(Rotation.from_rotvec(np.radians(60) * np.array([np.cos(az), np.sin(az), 0])),
                      [rng.uniform(-0.05, 0.05), rng.uniform(-0.04, 0.04), rng.uniform(0.55, 0.75)])
        surface = Plane(np.full((8, 8, 3), 110, np.uint8), (-0.1, -0.1, 0.1, 0.1),
                        pose.make(T[:3, :3], T[:3, 3] + 0.001 * T[:3, 2]))
        img = add_noise(cv2.GaussianBlur(render_planes(cam, [tag_plane(k % 8, 0.036, T), surface], rays=rays),
                                         (0, 0), 1.0), 2.0, k)
        ray = T[:3, 3] / np.linalg.norm(T[:3, 3])
        for b, det in dets.items():
            d = det.detect(0, img)
            if d and d[0].sols:
                depth[b].append(1e3 * float((d[0].T[:3, 3] - T[:3, 3]) @ ray))
    assert len(depth[2.0]) >= 9
    assert np.mean(depth[0.0]) > 3.0
    assert abs(np.mean(depth[2.0])) < 1.0, depth


# --- any tag layout: object tags with an external wrist pose, hand tags only, unseen tags -----

EXAMPLES = Path(__file__).resolve().parents[1] / "docs" / "examples"


def _drop_mount(src, root, mount: str) -> None:
    shutil.copytree(src, root)
    meta = json.loads((root / "meta.json").read_text())
    meta["tags"] = [t for t in meta["tags"] if t["mount"] != mount]
    (root / "meta.json").write_text(json.dumps(meta))


def _write_wrist_csv(path, t_ns: np.ndarray, T: np.ndarray, seconds: bool = False) -> None:
    cols = ",".join(f"T_cam_wrist_{c}" for c in ("qx", "qy", "qz", "qw", "tx", "ty", "tz"))
    rows = [f"{'t_s' if seconds else 't_ns'},{cols}"]
    for t, v in zip(t_ns, pose.to_vec7(T)):
        rows.append(f"{t / 1e9:.9f}" if seconds else str(int(t)))
        rows[-1] += "," + ",".join(f"{x:.12g}" for x in v)
    path.write_text("\n".join(rows) + "\n")


def test_object_tags_with_external_wrist_track(scene_trial, tmp_path) -> None:
    src, scene = scene_trial
    root = tmp_path / "obj_only"
    _drop_mount(src, root, "hand")
    trial = load_trial(root)
    with pytest.raises(VtbenchError, match=r"no tag on the hand.*--wrist"):
        annotate_trial(trial)
    # the wrist from "motion capture": its own clock rate (twice the frames, slerped midpoints)
    t = trial.frame_t_ns
    t_mid = (t[:-1] + t[1:]) // 2
    T_mid = np.array([pose.interpolate([0, 1], scene.T_cam_wrist[i:i + 2], [0.5])[0] for i in range(len(t) - 1)])
    order = np.argsort(np.concatenate([t, t_mid]))
    wrist = tmp_path / "wrist.csv"
    _write_wrist_csv(wrist, np.concatenate([t, t_mid])[order], np.concatenate([scene.T_cam_wrist, T_mid])[order],
                     seconds=True)
    res = annotate_trial(trial, AnnotateOptions(wrist_file=str(wrist)))
    gt = res.groundtruth
    ok = gt.ok
    assert list(np.flatnonzero(~ok)) == [4, 5]  # the frames without the object tag
    T_wo_true = pose.invert(scene.T_cam_wrist) @ scene.T_cam_object
    mm, deg = _errors(gt.T_wrist_object[ok], T_wo_true[ok])
    assert np.median(mm) < 2.0 and np.median(deg) < 0.5
    assert res.summary["wrist_source"]["kind"] == "track"
    # the files' round trip and the up-to-date check include the wrist file
    summary, computed = annotate_and_save(trial, AnnotateOptions(wrist_file=str(wrist)))
    assert computed
    assert annotate_and_save(trial, AnnotateOptions(wrist_file=str(wrist)))[1] is False


def test_wrist_track_not_covering_the_frames_names_both_ranges(scene_trial, tmp_path, capsys) -> None:
    src, scene = scene_trial
    root = tmp_path / "obj_only"
    _drop_mount(src, root, "hand")
    t = load_trial(root).frame_t_ns
    wrist = tmp_path / "wrist_ms.csv"
    _write_wrist_csv(wrist, t // 1_000_000, scene.T_cam_wrist)  # milliseconds written as t_ns
    assert main(["annotate", str(root), "--wrist", str(wrist)]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1
    assert f"{t[0] // 1_000_000}..{t[-1] // 1_000_000}" in err[0] and f"{t[0]}..{t[-1]}" in err[0]
    assert "nanoseconds" in err[0] and "wrist_ms.csv" in err[0]


def test_wrist_interpolation_hand_computed(tmp_path) -> None:
    from vtbench.groundtruth.wrist import load_wrist

    T0 = pose.make(Rotation.identity(), [0.0, 0.0, 0.5])
    T1 = pose.make(Rotation.from_euler("z", 90, degrees=True), [0.1, 0.0, 0.5])
    p = tmp_path / "w.csv"
    _write_wrist_csv(p, np.array([0, 1_000_000_000]), np.stack([T0, T1]))
    T = load_wrist(p).at(np.array([250_000_000]))[0]
    np.testing.assert_allclose(T[:3, 3], [0.025, 0.0, 0.5], atol=1e-12)
    assert np.isclose(Rotation.from_matrix(T[:3, :3]).as_euler("xyz", degrees=True)[2], 22.5)


def test_wrist_in_millimetres_is_refused(tmp_path) -> None:
    from vtbench.groundtruth.wrist import load_wrist

    T0 = pose.make(Rotation.identity(), [0.0, 0.0, 500.0])  # 0.5 m written in mm
    p = tmp_path / "w.csv"
    _write_wrist_csv(p, np.array([0, 1_000_000_000]), np.stack([T0, T0]))
    with pytest.raises(VtbenchError, match=r"500 m from the camera \(row 2\), more than 10 m: translations must be in metres"):
        load_wrist(p)
    q = tmp_path / "hand_eye.toml"
    q.write_text("T_cam_wrist = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 600], [0, 0, 0, 1]]\n")
    with pytest.raises(VtbenchError, match="600 m from the camera, more than 10 m"):
        load_wrist(q)


def test_examples_load(tmp_path) -> None:
    from vtbench.groundtruth.wrist import load_wrist
    from vtbench.record.inputs import load_tag_layout

    tags = load_tag_layout(EXAMPLES / "tags.toml")
    assert [(t.id, t.mount) for t in tags] == [(0, "hand"), (1, "object")]
    assert (tags[0].mount_sigma_m, tags[0].mount_sigma_deg) == (0.001, 1.0)
    assert (tags[1].mount_sigma_m, tags[1].mount_sigma_deg) == (0.0, 0.0)  # absent: an exact mount
    assert TagSpec.from_json(tags[0].to_json()).to_json() == tags[0].to_json()  # written as read
    with pytest.raises(VtbenchError, match="mount_sigma_deg must be in"):
        TagSpec.from_json({**tags[0].to_json(), "mount_sigma_deg": -1.0})
    assert load_wrist(EXAMPLES / "wrist_poses.csv").T_cam_wrist.shape == (3, 4, 4)
    fixed = load_wrist(EXAMPLES / "hand_eye.toml")
    assert fixed.t_ns is None and fixed.at(np.arange(4)).shape == (4, 4, 4)


def test_hand_tags_only_give_the_wrist_track(scene_trial, tmp_path) -> None:
    src, scene = scene_trial
    root = tmp_path / "hand_only"
    _drop_mount(src, root, "object")
    res = annotate_trial(load_trial(root))
    gt = res.groundtruth
    assert not res.summary["object_groundtruth"] and res.summary["truth_error"] is None
    assert any("no object tag" in w for w in res.summary["warnings"])
    assert np.all(np.isnan(gt.T_wrist_object)) and np.all(np.isfinite(gt.T_cam_wrist))
    mm, _ = _errors(gt.T_cam_wrist, scene.T_cam_wrist)
    assert np.median(mm) < 2.0


def test_declared_tag_never_seen_is_a_warning(scene_trial, tmp_path) -> None:
    src, _ = scene_trial
    root = tmp_path / "extra_tag"
    shutil.copytree(src, root)
    meta = json.loads((root / "meta.json").read_text())
    extra = dict(meta["tags"][1], id=20)  # a second object tag, out of view all trial
    meta["tags"].append(extra)
    (root / "meta.json").write_text(json.dumps(meta))
    res = annotate_trial(load_trial(root))
    assert res.groundtruth.ok.sum() == 10
    assert any(w.startswith("tag id 20 ") for w in res.summary["warnings"])


def test_the_frame_options_are_times_counted_at_the_trials_frame_rate() -> None:
    """``temporal_window_s``, ``full_search_every_s``, ``blur_reuse_s`` are the old 15, 30 and 10
    frames at 30 fps (also at its jittered median interval), half and twice that at 15 and 60 fps;
    the detector counts at the interval it is given, else at the camera's nominal fps."""
    from vtbench.groundtruth.annotate import FrameCounts, TagDetector
    from vtbench.io.timing import median_interval_s

    rng = np.random.default_rng(0)
    t = np.round((np.arange(300) / 30 + rng.normal(0, 0.3e-3, 300)) * 1e9).astype(np.int64)
    for c in (1 / 30, median_interval_s(t, 0.0)):
        assert AnnotateOptions().frame_counts(c) == FrameCounts(temporal_window=15, full_search_every=30, blur_reuse=10)
    for c in (1 / 15, 1.0005 / 15, 0.9995 / 15):  # a tie (7.5 frames) does not follow the median's jitter
        assert AnnotateOptions().frame_counts(c) == FrameCounts(8, 15, 5), c
    assert AnnotateOptions().frame_counts(1 / 60) == FrameCounts(30, 60, 20)
    assert AnnotateOptions.whole_search().frame_counts(1 / 30).blur_reuse == 0
    cam15 = CameraInfo(64, 48, K, np.zeros(5), 15.0)
    assert TagDetector(cam15, [], AnnotateOptions()).counts == FrameCounts(8, 15, 5)
    assert TagDetector(cam15, [], AnnotateOptions(), frame_interval_s=1 / 30).counts == FrameCounts(15, 30, 10)
