"""BOP export and import of BOP results: structure against the BOP format spec, units (mm),
undistortion, and a round trip whose imported errors equal a known injected offset."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from tests.trialfactory import default_meta
from vtbench import pose
from vtbench.cli.main import main
from vtbench.errors import VtbenchError
from vtbench.groundtruth.io import (
    DETECTION_COLUMNS,
    GroundTruth,
    groundtruth_frame,
    write_groundtruth,
)
from vtbench.io import atomic, bop
from vtbench.io.trial import (
    N_SENSORS,
    SENSOR_NAMES,
    TRUTH_FRAME_COLUMNS,
    TRUTH_HAND_COLUMNS,
    CameraInfo,
    ObjectRef,
    TrialWriter,
    load_trial,
    pose_columns,
)

FPS = 30.0


def _poses(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Known T_cam_wrist (n, 4, 4) and T_wrist_object (n, 4, 4)."""
    rng = np.random.default_rng(seed)
    T_cw = np.stack([pose.make(Rotation.from_rotvec(rng.normal(0, 0.4, 3)), [0.02 * rng.normal(), 0.01, 0.45])
                     for _ in range(n)])
    T_wo = np.stack([pose.make(Rotation.from_rotvec([0.1 * i / n, 0.2, -0.3]), [0.0, 0.01 * i / n, 0.12])
                     for i in range(n)])
    return T_cw, T_wo


def _make_trial(root: Path, *, trial_id: str, obj: str, n: int, seed: int, quality: list[str],
                camera: CameraInfo | None = None, images=None, truth: bool = False, poses=None) -> Path:
    meta = default_meta(trial_id)
    meta.object = ObjectRef(name=obj)
    if camera is not None:
        meta.camera = camera
    rng = np.random.default_rng(seed)
    t = [int(round(i * 1e9 / FPS)) for i in range(n)]
    with TrialWriter(root, meta) as w:
        for i in range(n):
            img = images[i] if images is not None else rng.integers(0, 255, (meta.camera.height, meta.camera.width, 3),
                                                                        dtype=np.uint8)
            w.add_frame(t[i], img)
        for j in range(int(n * 40 / FPS) + 1):
            p = np.zeros(N_SENSORS)
            w.add_hand(int(j * 25e6), 0.0, [0.1] * 3, [0.0] * 3, p, p > 20)
        w.add_event(t[1], "first_contact")
        w.add_event(t[n - 2], "open_command")
    T_cw, T_wo = _poses(n, seed) if poses is None else poses
    T_co = T_cw @ T_wo
    q = np.asarray(quality)
    T_cw_s, T_co_s, T_wo_s = T_cw.copy(), T_co.copy(), T_wo.copy()
    T_cw_s[q == "no_hand_tag"] = np.nan
    T_wo_s[q != "ok"] = np.nan
    T_co_s[q == "no_object_tag"] = np.nan
    trial = load_trial(root)
    gt = GroundTruth(np.asarray(t, np.int64), T_cw_s, T_co_s, T_wo_s, q)
    table = groundtruth_frame(gt, np.ones(n, np.int64), np.ones(n, np.int64))
    write_groundtruth(trial, pd.DataFrame(columns=list(DETECTION_COLUMNS)), table, {"frames": n})
    if truth:  # what the synthetic rig writes (raw trial data; the fixture plays the rig here)
        fr = pd.DataFrame({"frame": np.arange(n), "t_ns": t})
        for prefix, T in (("T_cam_wrist", T_cw), ("T_cam_object", T_co), ("T_wrist_object", T_wo)):
            v = pose.to_vec7(T)
            for k, c in enumerate(pose_columns(prefix)):
                fr[c] = v[:, k]
        (root / "truth").mkdir()
        fr[list(TRUTH_FRAME_COLUMNS)].to_csv(root / "truth/frames.csv", index=False, float_format="%.12g")
        hd = pd.DataFrame({"t_ns": t})
        v = pose.to_vec7(T_wo)
        for k, c in enumerate(pose_columns("T_wrist_object")):
            hd[c] = v[:, k]
        for s in SENSOR_NAMES:
            hd[f"tc_{s}"] = 0
        hd[list(TRUTH_HAND_COLUMNS)].to_csv(root / "truth/hand.csv", index=False, float_format="%.12g")
        atomic.write_json(root / "truth/camera.json", meta.camera.to_json())
    return root


QUAL_A = ["ok", "ok", "no_object_tag", "ok", "ok", "no_hand_tag", "ok"]
QUAL_B = ["ok", "unreliable", "ok", "ok", "ok"]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("bopdata") / "ds"
    _make_trial(root / "a_box", trial_id="box1", obj="cracker_box", n=len(QUAL_A), seed=1, quality=QUAL_A, truth=True)
    _make_trial(root / "b_can", trial_id="can1", obj="chips_can", n=len(QUAL_B), seed=2, quality=QUAL_B)
    return root


@pytest.fixture(scope="module")
def exported(dataset, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("bopout") / "vtb"
    assert main(["export", "bop", str(dataset), "--out", str(out)]) == 0
    return out


def _load(p: Path):
    return json.loads(p.read_text())


def test_export_structure_follows_bop_spec(dataset, exported):
    from vtbench.groundtruth.io import load_groundtruth
    from vtbench.objects import get_object

    mapping = _load(exported / bop.MAPPING_FILE)
    assert set(mapping["scenes"]) == {"1", "2"}
    assert {v["name"] for v in mapping["objects"].values()} == {"cracker_box", "chips_can"}
    for sid, tdir, qual in (("1", dataset / "a_box", QUAL_A), ("2", dataset / "b_can", QUAL_B)):
        sdir = exported / "test" / f"{int(sid):06d}"
        trial = load_trial(tdir)
        gt = load_groundtruth(trial)
        ok = [i for i, q in enumerate(qual) if q == "ok"]
        cam = _load(sdir / "scene_camera.json")
        sgt = _load(sdir / "scene_gt.json")
        # keys are image ids as strings; only quality-ok frames are exported
        assert sorted(cam, key=int) == [str(i) for i in ok] == sorted(sgt, key=int)
        assert sorted(p.name for p in (sdir / "rgb").iterdir()) == [f"{i:06d}.png" for i in ok]
        for i in ok:
            assert cam[str(i)]["cam_K"] == trial.meta.camera.K.reshape(9).tolist()
            assert cam[str(i)]["depth_scale"] == 1.0
            assert isinstance(sgt[str(i)], list) and len(sgt[str(i)]) == 1
            e = sgt[str(i)][0]
            assert set(e) == {"cam_R_m2c", "cam_t_m2c", "obj_id"}
            assert e["obj_id"] == mapping["scenes"][sid]["obj_id"]
            R = np.array(e["cam_R_m2c"]).reshape(3, 3)  # row-major
            np.testing.assert_allclose(R, gt.T_cam_object[i][:3, :3], atol=1e-9)
            np.testing.assert_allclose(e["cam_t_m2c"], gt.T_cam_object[i][:3, 3] * 1000.0, atol=1e-6)  # mm
            # no distortion: the exported image is the trial frame, pixel for pixel
            import cv2

            np.testing.assert_array_equal(cv2.imread(str(sdir / "rgb" / f"{i:06d}.png")), trial.frame(i))
        ginfo = _load(sdir / "scene_gt_info.json")
        assert sorted(ginfo, key=int) == [str(i) for i in ok]
        assert all(isinstance(v, list) and len(v) == 1 and 0.0 <= v[0]["visib_fract"] <= 1.0 for v in ginfo.values())
        assert sorted(p.name for p in (sdir / "mask_visib").iterdir()) == [f"{i:06d}_000000.png" for i in ok]
        info = _load(sdir / bop.SCENE_INFO_FILE)
        assert info["omitted_frames"]["count"] == len(qual) - len(ok)
        want = {q: qual.count(q) for q in set(qual) if q != "ok"}
        assert info["omitted_frames"]["by_quality"] == want
        assert info["undistorted"] is False
        assert info["frame_t_ns"] == {str(i): int(trial.frame_t_ns[i]) for i in ok}
    # synthetic truth only for the trial that has it
    truth = _load(exported / "test/000001/scene_gt_truth.json")
    T_cw, T_wo = _poses(len(QUAL_A), 1)
    assert sorted(truth, key=int) == [str(i) for i, q in enumerate(QUAL_A) if q == "ok"]
    for k, anns in truth.items():
        np.testing.assert_allclose(anns[0]["cam_t_m2c"], (T_cw @ T_wo)[int(k)][:3, 3] * 1000.0, atol=1e-6)
    assert not (exported / "test/000002/scene_gt_truth.json").exists()
    # models: mm, diameter, symmetries only for the symmetric can
    info = _load(exported / "models/models_info.json")
    assert set(info) == {"1", "2"}
    for oid, o in mapping["objects"].items():
        m = get_object(o["name"])
        e = info[oid]
        assert e["diameter"] == pytest.approx(m.diameter * 1000.0)
        np.testing.assert_allclose([e["size_x"], e["size_y"], e["size_z"]], m.extents * 1000.0, atol=1e-6)
        np.testing.assert_allclose([e["min_x"], e["min_y"], e["min_z"]], m.mesh.bounds[0] * 1000.0, atol=1e-6)
        if m.symmetric:
            assert e["symmetries_continuous"] == [{"axis": [0.0, 0.0, 1.0], "offset": pytest.approx([0.0, 0.0, 0.0], abs=1e-6)}]
        else:
            assert "symmetries_continuous" not in e
        # the PLY reads back (trimesh) in millimetres with the model's geometry
        import trimesh

        tm = trimesh.load(exported / "models" / f"obj_{int(oid):06d}.ply", process=False)
        np.testing.assert_allclose(tm.bounds, m.mesh.bounds * 1000.0, atol=1e-3)
        assert len(tm.faces) == len(m.mesh.faces)
        assert (exported / "models" / f"obj_{int(oid):06d}.png").is_file()
        # every face corner keeps its position (now mm) and texture coordinate; normals point out
        V, N, UV, Fc = _read_ascii_ply(exported / "models" / f"obj_{int(oid):06d}.ply")
        np.testing.assert_allclose(V[Fc] / 1000.0, m.mesh.vertices[m.mesh.faces], atol=1e-8)
        np.testing.assert_allclose(UV[Fc], m.mesh.uv, atol=1e-6)
        np.testing.assert_allclose(np.linalg.norm(N, axis=1), 1.0, atol=1e-5)
        assert np.all(np.einsum("ij,ij->i", N, V - V.mean(axis=0)) > 0)  # convex stand-ins
    cam = _load(exported / "camera.json")
    assert set(cam) == {"cx", "cy", "fx", "fy", "width", "height", "depth_scale"}
    targets = _load(exported / "test_targets_bop19.json")
    assert len(targets) == QUAL_A.count("ok") + QUAL_B.count("ok")
    assert all(set(t) == {"im_id", "inst_count", "obj_id", "scene_id"} for t in targets)
    assert "box1" in (exported / "dataset_info.md").read_text()


def _read_ascii_ply(path: Path):
    """Positions, normals, texture coordinates and faces of an ASCII PLY (x y z nx ny nz u v)."""
    lines = path.read_text().splitlines()
    end = lines.index("end_header")
    head = lines[:end]
    assert head[:2] == ["ply", "format ascii 1.0"]
    assert any(h.startswith("comment TextureFile ") for h in head)
    props = [h.split()[-1] for h in head if h.startswith("property float")]
    assert props == ["x", "y", "z", "nx", "ny", "nz", "texture_u", "texture_v"]
    nv = int(next(h for h in head if h.startswith("element vertex")).split()[-1])
    nf = int(next(h for h in head if h.startswith("element face")).split()[-1])
    vert = np.loadtxt(lines[end + 1:end + 1 + nv], ndmin=2)
    face = np.loadtxt(lines[end + 1 + nv:end + 1 + nv + nf], dtype=np.int64, ndmin=2)
    assert np.all(face[:, 0] == 3)
    return vert[:, :3], vert[:, 3:6], vert[:, 6:8], face[:, 1:]


def _j(x) -> str:
    return " ".join(f"{float(v):.17g}" for v in np.ravel(x))


def _results_from_gt(export: Path, d: np.ndarray, rotvec: np.ndarray, *, scenes=("1", "2")) -> str:
    """A BOP results CSV built from the exported scene_gt: R' = exp(w) R, t' = t + d (camera frame)."""
    lines = ["scene_id,im_id,obj_id,score,R,t,time"]
    dR = Rotation.from_rotvec(rotvec).as_matrix()
    for sid in scenes:
        sgt = _load(export / "test" / f"{int(sid):06d}" / "scene_gt.json")
        for im, anns in sgt.items():
            for a in anns:
                R = dR @ np.array(a["cam_R_m2c"]).reshape(3, 3)
                t = np.array(a["cam_t_m2c"]) + d * 1000.0
                lines.append(f"{sid},{im},{a['obj_id']},0.9,{_j(R.ravel())},"
                             f"{_j(t)},0.05")
                # a worse, lower-scored duplicate must lose to the best one
                lines.append(f"{sid},{im},{a['obj_id']},0.1,{_j(np.eye(3).ravel())},0 0 1000,0.05")
    return "\n".join(lines) + "\n"


def test_round_trip_errors_equal_injected_offset(dataset, exported, tmp_path):
    from vtbench.estimates import EstimateTrack
    from vtbench.evaluation.context import load_context
    from vtbench.groundtruth.io import load_groundtruth
    from vtbench.report.tables import EvaluatedTrial, table3

    d = np.array([0.004, -0.003, 0.012])  # 13 mm in the camera frame
    w = np.array([0.0, 0.05, 0.02])
    # a pre-existing errors.csv of another estimator must survive untouched
    tdir = dataset / "a_box"
    vis_rows = pd.DataFrame({"estimator": "vision", "run": 0, "reference": "gt", "frame": [0, 1], "t_ns": [0, 33333333],
                             "phase": "pre-grasp", "has_ref": True, "has_est": True, "pos_err_m": [0.01, 0.02],
                             "rot_err_deg": [1.0, 2.0], "ex_m": 0.0, "ey_m": 0.0, "ez_m": 0.0, "rx_rad": 0.0,
                             "ry_rad": 0.0, "rz_rad": 0.0})
    vis_rows.to_csv(tdir / "derived/errors.csv", index=False)
    res = tmp_path / "mymethod_vtb-test.csv"
    res.write_text(_results_from_gt(exported, d, w) + "1,0,2,0.99,1 0 0 0 1 0 0 0 1,0 0 500,0.1\n")  # other object
    assert main(["import", "bop", str(res), "--dataset", str(exported)]) == 0
    assert main(["import", "bop", str(res), "--dataset", str(exported)]) == 0  # idempotent: rows replaced

    for tdir, qual in ((dataset / "a_box", QUAL_A), (dataset / "b_can", QUAL_B)):
        trial = load_trial(tdir)
        gt = load_groundtruth(trial)
        tr = EstimateTrack.load(tdir / "derived/estimates/mymethod/run_0.csv")
        ok = np.array([q == "ok" for q in qual])
        np.testing.assert_array_equal(tr.valid, ok)
        np.testing.assert_array_equal(tr.t_ns, trial.frame_t_ns)
        errs = pd.read_csv(tdir / "derived/errors.csv")
        mine = errs[(errs["estimator"] == "mymethod") & (errs["reference"] == "gt")]
        assert len(mine) == trial.n_frames  # one row per frame, not duplicated by the second import
        got = mine[mine["has_est"] & mine["has_ref"]]
        assert len(got) == ok.sum()
        np.testing.assert_allclose(got["pos_err_m"], np.linalg.norm(d), atol=1e-7)
        np.testing.assert_allclose(got["rot_err_deg"], np.degrees(np.linalg.norm(w)), atol=1e-5)
        # per-axis translation error in the wrist frame is R_wc d
        for _, r in got.iterrows():
            R_wc = gt.T_cam_wrist[int(r["frame"])][:3, :3].T
            np.testing.assert_allclose([r["ex_m"], r["ey_m"], r["ez_m"]], R_wc @ d, atol=1e-7)
        if tdir.name == "a_box":
            assert set(errs["reference"][errs["estimator"] == "mymethod"]) == {"gt", "truth"}
            vt = errs[(errs["estimator"] == "mymethod") & (errs["reference"] == "truth") & errs["has_est"]]
            assert len(vt) == ok.sum()
            np.testing.assert_allclose(vt["pos_err_m"], np.linalg.norm(d), atol=1e-7)
            v = errs[errs["estimator"] == "vision"].reset_index(drop=True)
            pd.testing.assert_frame_equal(v[vis_rows.columns], vis_rows, check_dtype=False)  # (+ the nees column)
            t3 = table3([EvaluatedTrial(load_context(trial), {}, errs)])
            row = t3[t3["estimator"] == "mymethod"].iloc[0]
            assert row["pos_mean_cm"] == pytest.approx(np.linalg.norm(d) * 100, abs=1e-5)
            assert row["pos_std_cm"] == pytest.approx(0.0, abs=1e-5)
            assert row["rot_mean_deg"] == pytest.approx(np.degrees(np.linalg.norm(w)), abs=1e-4)
            assert row["n_frames"] == ok.sum() and row["n_runs"] == 1


def test_frames_without_hand_pose_are_invalid(tmp_path):
    q = ["ok", "no_hand_tag", "ok", "ok"]
    tdir = _make_trial(tmp_path / "t", trial_id="h1", obj="cracker_box", n=4, seed=3, quality=q)
    out = tmp_path / "out"
    ex = bop.export_bop([tdir], out, all_frames=True, masks=False)
    assert ex.n_images == 4
    sgt = _load(out / "test/000001/scene_gt.json")
    assert sgt["1"] == [] and len(sgt["0"]) == 1  # no_hand_tag is not quality ok: no annotation
    T_cw, T_wo = _poses(4, 3)
    T_co = T_cw @ T_wo
    lines = ["scene_id,im_id,obj_id,score,R,t,time"]
    for i in range(4):
        lines.append(f"1,{i},1,0.5,{_j(T_co[i][:3, :3].ravel())},"
                     f"{_j(T_co[i][:3, 3] * 1000)},-1")
    (tmp_path / "r.csv").write_text("\n".join(lines) + "\n")
    imp = bop.import_bop_results(tmp_path / "r.csv", out, name="ext")
    s = imp.trials[load_trial(tdir).path]
    assert s == {"frames": 4, "results": 4, "valid": 3, "no_hand_pose": 1}
    from vtbench.estimates import EstimateTrack

    tr = EstimateTrack.load(tdir / "derived/estimates/ext/run_0.csv")
    assert tr.valid.tolist() == [True, False, True, True] and tr.mode[1] == "no_hand_pose"
    np.testing.assert_allclose(tr.T_wrist_object[[0, 2, 3]], T_wo[[0, 2, 3]], atol=1e-9)


def _distorted_camera_and_image():
    """A 160x120 camera with barrel distortion and a frame showing dots at the distorted
    projections of known points; returns the camera, the image and the pinhole projections."""
    import cv2

    K = np.array([[120.0, 0, 80.0], [0, 120.0, 60.0], [0, 0, 1]])
    dist = np.array([-0.35, 0.1, 0.0, 0.0, 0.0])
    pts = np.array([[0.55, 0.4, 1.0], [-0.55, -0.35, 1.0], [0.3, -0.4, 1.0]])
    uv_dist = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K, dist)[0].reshape(-1, 2)
    uv_pin = (pts[:, :2] / pts[:, 2:]) * [K[0, 0], K[1, 1]] + K[:2, 2]
    assert np.abs(uv_dist - uv_pin).max() > 3.0  # the distortion really moves them
    yy, xx = np.mgrid[0:120, 0:160]
    g = np.zeros((120, 160))
    for u, v in uv_dist:
        g = np.maximum(g, np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * 2.0**2)))
    img = np.repeat((255 * g).astype(np.uint8)[..., None], 3, axis=2)
    return CameraInfo(width=160, height=120, K=K, dist=dist), img, uv_pin


def test_distorted_frames_are_undistorted(tmp_path):
    import cv2

    cam, img, uv_pin = _distorted_camera_and_image()
    tdir = _make_trial(tmp_path / "t", trial_id="d1", obj="cracker_box", n=3, seed=4, quality=["ok"] * 3,
                       camera=cam, images=[img] * 3)
    out = tmp_path / "out"
    bop.export_bop([tdir], out, masks=False)
    info = _load(out / "test/000001" / bop.SCENE_INFO_FILE)
    assert info["undistorted"] is True
    assert _load(out / "test/000001/scene_camera.json")["0"]["cam_K"] == cam.K.reshape(9).tolist()
    assert "undistorted" in (out / "dataset_info.md").read_text()
    und = cv2.imread(str(out / "test/000001/rgb/000000.png"), cv2.IMREAD_GRAYSCALE).astype(float)
    for u, v in uv_pin:  # each dot now sits at its pinhole projection with the same K
        u0, v0 = int(round(u)), int(round(v))
        win = und[v0 - 6:v0 + 7, u0 - 6:u0 + 7]
        yy, xx = np.mgrid[v0 - 6:v0 + 7, u0 - 6:u0 + 7]
        cu, cv_ = (win * xx).sum() / win.sum(), (win * yy).sum() / win.sum()
        assert abs(cu - u) < 0.3 and abs(cv_ - v) < 0.3


def _write(p: Path, text: str) -> Path:
    p.write_text(text)
    return p


GOOD_R = "1 0 0 0 1 0 0 0 1"


@pytest.mark.parametrize("line, needle", [
    (f"9,0,1,0.5,{GOOD_R},0 0 400,0.1", "unknown scene_id 9"),
    (f"1,0,1,0.5,{GOOD_R},0 0 400", "has 6 fields"),
    ("1,0,1,0.5,1 0 0 0 1 0 0 0,0 0 400,0.1", "R must have 9"),
    (f"1,0,1,0.5,{GOOD_R},0 0,0.1", "t must have 3"),
    (f"1,0,1,nan,{GOOD_R},0 0 400,0.1", "NaN"),
    ("1,0,1,0.5,1 0 0 0 1 0 0 0 nan,0 0 400,0.1", "NaN"),
    ("1,0,1,0.5,2 0 0 0 1 0 0 0 1,0 0 400,0.1", "not a rotation"),
    (f"1,x,1,0.5,{GOOD_R},0 0 400,0.1", "must be integers"),
    (f"1,0,7,0.5,{GOOD_R},0 0 400,0.1", "unknown obj_id 7"),
    (f"1,99,1,0.5,{GOOD_R},0 0 400,0.1", "im_id 99"),
])
def test_bad_results_name_file_and_line(exported, tmp_path, line, needle, capsys):
    good = f"1,0,1,0.5,{GOOD_R},0 0 400,0.1"
    p = _write(tmp_path / "res.csv", f"scene_id,im_id,obj_id,score,R,t,time\n{good}\n{line}\n")
    with pytest.raises(VtbenchError) as ei:
        bop.import_bop_results(p, exported, name="bad")
    msg = str(ei.value)
    assert needle in msg and "res.csv" in msg and "line 3" in msg and "\n" not in msg
    assert main(["import", "bop", str(p), "--dataset", str(exported), "--name", "bad"]) == 2
    assert "line 3" in capsys.readouterr().err


def test_bad_names_and_folders(dataset, exported, tmp_path):
    p = _write(tmp_path / "res.csv", f"1,0,1,0.5,{GOOD_R},0 0 400,0.1\n")
    with pytest.raises(VtbenchError, match="built-in"):
        bop.import_bop_results(p, exported, name="fusion")
    with pytest.raises(VtbenchError, match="folder name"):
        bop.import_bop_results(p, exported, name="../x")
    with pytest.raises(VtbenchError, match="not a vtbench BOP export"):
        bop.import_bop_results(p, tmp_path, name="x")
    with pytest.raises(VtbenchError, match="not empty"):
        bop.export_bop([dataset / "a_box"], exported)
    assert bop.default_name("gdrnpp_vtb-test.csv") == "gdrnpp"
    assert bop.default_name("vision.csv") == "bop-vision"


def test_export_needs_groundtruth_and_force_replaces(tmp_path):
    from tests.trialfactory import make_trial

    raw = make_trial(tmp_path / "raw")
    with pytest.raises(VtbenchError, match="vtbench annotate"):
        bop.export_bop([raw], tmp_path / "o1")
    t = _make_trial(tmp_path / "t", trial_id="f1", obj="cracker_box", n=3, seed=5, quality=["ok", "ok", "unreadable"])
    out = tmp_path / "o2"
    bop.export_bop([t], out, masks=False)
    (out / "test/000001/rgb/stale.png").write_bytes(b"x")
    ex = bop.export_bop([t], out, force=True, masks=False)
    assert ex.n_images == 2 and ex.n_omitted == 1
    assert not (out / "test/000001/rgb/stale.png").exists()
    (tmp_path / "other").mkdir()
    (tmp_path / "other/keep.txt").write_text("mine")
    with pytest.raises(VtbenchError, match="only replaces an earlier BOP export"):
        bop.export_bop([t], tmp_path / "other", force=True)
    assert (tmp_path / "other/keep.txt").read_text() == "mine"


def test_masks_and_gt_info_from_rendered_silhouettes(tmp_path):
    """Frame 0: camera on the fingers' side, the object in front of the hand (fully visible);
    frame 1: camera behind the palm, the hand hides part of the object."""
    import cv2
    from matplotlib.path import Path as MplPath
    from scipy.spatial import ConvexHull

    from vtbench.objects import get_object

    cam = CameraInfo(width=160, height=120, K=np.array([[120.0, 0, 80.0], [0, 120.0, 60.0], [0, 0, 1]]),
                     dist=np.zeros(5))
    T_cw = np.stack([pose.make(Rotation.from_rotvec([np.pi, 0, 0]), [0.0, 0.0, 0.7]),
                     pose.make(np.eye(3), [0.0, 0.0, 0.4]), pose.make(np.eye(3), [0.0, 0.0, 0.4])])
    T_wo = np.repeat(pose.make(Rotation.from_rotvec([0, 0, 0.3]), [0.0, 0.0, 0.14])[None], 3, axis=0)
    tdir = _make_trial(tmp_path / "t", trial_id="m1", obj="cracker_box", n=3, seed=6, quality=["ok", "ok", "ok"],
                       camera=cam, poses=(T_cw, T_wo))
    out = tmp_path / "out"
    bop.export_bop([tdir], out)
    info = _load(out / "test/000001/scene_gt_info.json")
    assert sorted(info) == ["0", "1", "2"]
    box = get_object("cracker_box")
    lo, hi = box.mesh.bounds
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    for i in range(2):
        e = info[str(i)][0]
        assert set(e) == {"bbox_obj", "bbox_visib", "px_count_all", "px_count_valid", "px_count_visib", "visib_fract"}
        full = cv2.imread(str(out / f"test/000001/mask/{i:06d}_000000.png"), cv2.IMREAD_GRAYSCALE) > 127
        vis = cv2.imread(str(out / f"test/000001/mask_visib/{i:06d}_000000.png"), cv2.IMREAD_GRAYSCALE) > 127
        assert full.sum() == e["px_count_all"] and vis.sum() == e["px_count_visib"]
        assert not np.any(vis & ~full)
        # independent silhouette of a convex box: the hull of its projected corners
        T = T_cw[i] @ T_wo[i]
        uv = cv2.projectPoints(corners, cv2.Rodrigues(T[:3, :3])[0], T[:3, 3], cam.K, None)[0].reshape(-1, 2)
        hull = uv[ConvexHull(uv).vertices]
        yy, xx = np.mgrid[0:120, 0:160]  # pixel centres at integer coordinates
        ref = MplPath(hull).contains_points(np.column_stack([xx.ravel(), yy.ravel()])).reshape(120, 160)
        assert (ref ^ full).sum() <= 0.01 * ref.sum(), ((ref ^ full).sum(), ref.sum())
        assert abs(e["bbox_obj"][0] - uv[:, 0].min()) <= 1.0 and abs(e["bbox_obj"][1] - uv[:, 1].min()) <= 1.0
    assert info["0"][0]["visib_fract"] == pytest.approx(1.0)
    assert info["1"][0]["visib_fract"] < 0.9
    assert info["1"][0]["px_count_all"] > 200
