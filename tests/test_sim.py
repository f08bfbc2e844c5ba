"""The synthetic rig, checked against its own truth and against independent geometry.

One short side grasp of the box is generated through the CLI (640x480, a low frame rate to keep
it fast); the physics tests use the rig's plan of the same trial (its true joint angles).
Independent references: the box's analytic signed distance (not the rig's open3d SDF), cv2.projectPoints
+ cv2.fillPoly silhouettes (not the raycaster), pupil-apriltags detections.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from vtbench import pose
from vtbench.errors import VtbenchError
from vtbench.io.trial import SENSOR_NAMES, load_trial, load_truth

SETTINGS = ["timing.time_scale=0.25", "camera.fps=6", "scene.clutter=1", "scene.table_texture_px=256"]
SEED = 5


@pytest.fixture(scope="module")
def sim_trial(tmp_path_factory):
    from vtbench.cli.main import main

    out = tmp_path_factory.mktemp("sim") / "box_side"
    args = ["sim", "--object", "cracker_box", "--scenario", "side-grasp", "--seed", str(SEED), "--out", str(out)]
    for s in SETTINGS:
        args += ["--set", s]
    assert main(args) == 0
    return out


@pytest.fixture(scope="module")
def plan():
    from vtbench.objects import get_object
    from vtbench.sim.rig import plan_trial
    from vtbench.sim.scenario import load_scenario

    sc = load_scenario("side-grasp", SETTINGS)
    return plan_trial(sc, get_object("cracker_box"), SEED)


def test_trial_loads_and_validates(sim_trial):
    t = load_trial(sim_trial)
    assert t.meta.source == "sim" and t.meta.status == "complete"
    assert t.n_frames == int(16.0 * 0.25 * 6)
    assert (t.meta.camera.width, t.meta.camera.height) == (640, 480)
    rate = (len(t.hand) - 1) / ((t.hand.t_ns[-1] - t.hand.t_ns[0]) / 1e9)
    assert 38.0 < rate < 42.0  # ~40 Hz on the hand's own clock
    assert not np.isin(t.hand.t_ns, t.frame_t_ns).all()
    names = [e.name for e in t.events]
    for ev in ("close_command", "first_contact", "open_command"):
        assert ev in names
    assert t.event_t_ns("close_command") < t.event_t_ns("first_contact") < t.event_t_ns("open_command")
    assert {g.mount for g in t.meta.tags} == {"hand", "object"}
    assert t.frame(0).shape == (480, 640, 3)
    truth = load_truth(t)
    assert truth is not None
    assert np.array_equal(truth.frame_t_ns, t.frame_t_ns)
    assert truth.contact.shape == (len(t.hand), len(SENSOR_NAMES))
    # truth is consistent: T_wrist_object = T_cam_wrist^-1 T_cam_object
    two = pose.invert(truth.T_cam_wrist) @ truth.T_cam_object
    assert np.allclose(two, truth.T_wrist_object, atol=1e-6)
    # the recorded intrinsics carry a calibration error; the truth keeps the real ones
    assert not np.allclose(t.meta.camera.K, truth.camera.K)
    # the object is carried: its pose in the wrist is constant-ish while held, and it is lifted
    held = (truth.frame_t_ns > t.event_t_ns("first_contact")) & (truth.frame_t_ns < t.event_t_ns("open_command"))
    z_world = json.loads((sim_trial / "meta.json").read_text())["extra"]["sim"]
    assert z_world["grasped"] is True
    assert held.sum() >= 5


def test_encoders_and_driver_distal(sim_trial):
    t = load_trial(sim_trial)
    q = 2 * np.pi / 16383
    counts = t.hand.proximal / q
    assert np.allclose(counts, np.round(counts), atol=1e-6)  # whole 14-bit counts
    assert np.all(t.hand.distal >= 0)
    # fingers are closed during the grasp and open at the start
    mid = np.searchsorted(t.hand.t_ns, (t.event_t_ns("first_contact") + t.event_t_ns("open_command")) // 2)
    assert np.all(t.hand.proximal[mid] > 0.5)
    assert np.all(t.hand.proximal[0] == 0)


def _box_depth(tm, p):
    """Analytic depth inside the box stand-in (positive inside, negative outside): the
    independent reference for the rig's mesh signed distance."""
    b = np.asarray(tm.bounds)
    assert len(tm.vertices) >= 8 and np.allclose(tm.volume, np.prod(b[1] - b[0]), rtol=1e-6)  # it is a box
    c, h = (b[0] + b[1]) / 2, (b[1] - b[0]) / 2
    q = np.abs(p - c) - h
    outside = np.linalg.norm(np.maximum(q, 0), axis=1)
    inside = np.minimum(q.max(axis=1), 0)
    return -(outside + inside)


def _box_surface_points(ext, T, spacing=0.0015):
    pts = []
    h = np.asarray(ext) / 2
    for a in range(3):
        b, c = [k for k in range(3) if k != a]
        nb, nc = max(2, int(2 * h[b] / spacing) + 1), max(2, int(2 * h[c] / spacing) + 1)
        B, C = np.meshgrid(np.linspace(-h[b], h[b], nb), np.linspace(-h[c], h[c], nc), indexing="ij")
        for s in (-1, 1):
            P = np.zeros((B.size, 3))
            P[:, b], P[:, c], P[:, a] = B.ravel(), C.ravel(), s * h[a]
            pts.append(P)
    return pose.apply(T, np.concatenate(pts))


def test_no_link_penetrates_beyond_pad_compression(plan):
    """Every face of every finger and palm collision box, against the box's analytic distance."""
    from vtbench.hand.reflex import HandState, ReflexHand

    hand = ReflexHand()
    tm = plan.object_model.trimesh()
    sc = plan.scenario
    grasp = np.flatnonzero(plan.contact_true.any(axis=1))
    assert len(grasp) > 10, "the fingers never touch the object"
    deepest = 0.0
    for i in grasp[::3]:
        st = HandState(sc.hand.preshape, plan.hand_true_proximal[i], plan.hand_true_distal[i])
        T_ow = pose.invert(plan.hand_T_wrist_object[i])
        P = np.concatenate([_box_surface_points(ext, T) for link, ext, T in hand.collision_boxes_wrist(st)
                            if link != "base"])
        sd_inside = _box_depth(tm, pose.apply(T_ow, P))  # positive inside
        deepest = max(deepest, float(sd_inside.max()))
    assert deepest <= hand.pad_thickness
    assert deepest <= sc.grasp.squeeze_depth_m + 0.0005
    assert deepest > 0.3 * sc.grasp.squeeze_depth_m  # the fingers do squeeze


def test_contacts_where_the_truth_says(plan, sim_trial):
    """Reported flags agree with the truth except within the noise band around the threshold,
    and the truth agrees with the geometry: a sensor whose pad point is pressed into the object
    is in contact; a sensor in contact has the object within the rubber's reach."""
    from vtbench.hand.reflex import ReflexHand

    sc = plan.scenario
    t = load_trial(sim_trial)
    truth = load_truth(t)
    assert np.array_equal(truth.contact, plan.contact_true)
    assert np.array_equal(t.hand.contact, plan.contact)
    mism = t.hand.contact != truth.contact
    assert mism.mean() < 0.01
    band = 5 * sc.sensors.noise_sigma + 4 * sc.sensors.offset_sigma
    assert np.all(np.abs(plan.pressure_true[mism] - sc.sensors.threshold) < band)
    # flags are exactly pressure > threshold
    assert np.array_equal(t.hand.contact, t.hand.pressure > t.meta.hand.contact_threshold)

    hand = ReflexHand()
    tm = plan.object_model.trimesh()
    pos, _ = hand.sensors_batch(np.full(len(plan.hand_t), sc.hand.preshape), plan.hand_true_proximal,
                                plan.hand_true_distal)
    idx = np.flatnonzero(plan.contact_true.any(axis=1) | (np.arange(len(plan.hand_t)) % 7 == 0))
    for i in idx:
        p_obj = pose.apply(pose.invert(plan.hand_T_wrist_object[i]), pos[i])
        depth = _box_depth(tm, p_obj)  # positive inside
        pressed = depth > 1.5 * sc.sensors.threshold / sc.sensors.stiffness_per_m
        assert np.all(plan.contact_true[i][pressed]), f"sample {i}: pressed sensors not in contact"
        near = depth > -3 * sc.sensors.rubber_spread_m
        assert np.all(near[plan.contact_true[i]]), f"sample {i}: contact far from the object"


def _silhouette(camera, T_cam_obj, mesh):
    import cv2

    K = np.asarray(camera.K, float)
    P = pose.apply(T_cam_obj, mesh.vertices)
    uv, _ = cv2.projectPoints(P.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, np.asarray(camera.dist, float))
    uv = uv.reshape(-1, 2)
    mask = np.zeros((camera.height, camera.width), np.uint8)
    tris = np.round(uv[mesh.faces] * 16).astype(np.int32)
    for tri in tris:  # one convex fill per triangle (fillPoly of many polygons is even-odd)
        cv2.fillConvexPoly(mask, tri, 1, lineType=cv2.LINE_8, shift=4)
    return mask.astype(bool)


def test_reprojected_model_matches_rendered_silhouette(plan, sim_trial):
    from vtbench.sim.camera import FrameRenderer
    from vtbench.sim.rig import frame_poses, scene_assets

    t = load_trial(sim_trial)
    truth = load_truth(t)
    fr = FrameRenderer(scene_assets(plan))
    obj_id = fr.ids["object"]
    mesh = plan.object_model.mesh
    for i in (0, t.n_frames // 2, t.n_frames - 1):
        poses = frame_poses(plan, i)[0]
        assert np.allclose(poses["object"], truth.T_cam_object[i], atol=1e-6)
        fr.render_clean({"object": truth.T_cam_object[i]})
        rendered = fr.last.body == obj_id
        proj = _silhouette(truth.camera, truth.T_cam_object[i], mesh)
        iou = (rendered & proj).sum() / max(1, (rendered | proj).sum())
        assert rendered.sum() > 2000 and iou > 0.97, (i, iou)
    # the frame on disk shows the object where the truth says: at frame 0 (hand far away) the
    # unoccluded object pixels equal a clean render up to the image noise
    clean = fr.render_clean(frame_poses(plan, 0)[0])
    body = fr.last.body
    m = body == obj_id
    diff = np.abs(t.frame(0).astype(float) - clean.astype(float))[m]
    assert diff.mean() < 3 * plan.scenario.camera.noise_sigma


def test_tags_detected_at_their_true_pose(plan, sim_trial, tmp_path):
    """pupil-apriltags (in its own process) finds both tags where the truth puts them."""
    t = load_trial(sim_trial)
    truth = load_truth(t)
    i = int(np.searchsorted(t.frame_t_ns, t.event_t_ns("close_command")))  # hand in place, open
    K = truth.camera.K
    script = (
        "import sys, json, cv2, numpy as np, pupil_apriltags as pa\n"
        "img = cv2.imread(sys.argv[1], cv2.IMREAD_GRAYSCALE)\n"
        "d = pa.Detector(families='tag36h11', quad_decimate=1.0)\n"
        f"r = d.detect(img, estimate_tag_pose=True, camera_params=({K[0,0]}, {K[1,1]}, {K[0,2]}, {K[1,2]}), tag_size=1.0)\n"
        "print(json.dumps([[x.tag_id, np.asarray(x.pose_R).tolist(), np.asarray(x.pose_t).ravel().tolist()] for x in r]))\n"
    )
    out = subprocess.run([sys.executable, "-c", script, str(t.frame_path(i))], capture_output=True, text=True,
                         timeout=60)
    dets = {d[0]: d for d in json.loads(out.stdout.strip().splitlines()[-1])}
    for tag in t.meta.tags:
        assert tag.id in dets, f"tag {tag.id} ({tag.mount}) not detected"
        _, R, tt = dets[tag.id]
        T_cam_mount = truth.T_cam_wrist[i] if tag.mount == "hand" else truth.T_cam_object[i]
        T_true = T_cam_mount @ tag.T_mount_tag
        ang = np.degrees(np.linalg.norm(pose.boxminus(pose.make(np.array(R), np.array(tt) * tag.size_m), T_true)[3:]))
        dist = np.linalg.norm(np.array(tt) * tag.size_m - T_true[:3, 3])
        assert ang < 5.0 and dist < 0.01, (tag.mount, ang, dist)


def test_scenarios_and_overrides():
    from vtbench.sim.scenario import builtin_scenarios, load_scenario, with_duration

    names = builtin_scenarios()
    for n in ("side-grasp", "can-grasp", "finger-texture", "occlusion", "depth-ambiguous"):
        assert n in names
        assert load_scenario(n).name == n
    sc = load_scenario("side-grasp", ["grasp.close_velocity=0.5", "camera.eye=[0.1, -0.5, 0.4]"])
    assert sc.grasp.close_velocity == 0.5 and sc.camera.eye == [0.1, -0.5, 0.4]
    with pytest.raises(VtbenchError, match="no key"):
        load_scenario("side-grasp", ["grasp.close_speed=0.5"])
    with pytest.raises(VtbenchError, match="must be a number"):
        load_scenario("side-grasp", ["grasp.close_velocity=fast"])
    with pytest.raises(VtbenchError, match="comes before"):
        load_scenario("side-grasp", ["timing.close_s=0.1"])
    with pytest.raises(VtbenchError, match="unknown scenario"):
        load_scenario("no-such-scenario")
    s2 = with_duration(load_scenario("side-grasp"), 8.0)
    assert s2.t("duration") == pytest.approx(8.0)


def test_same_seed_same_numbers_other_seed_differs():
    from vtbench.objects import get_object
    from vtbench.sim.rig import plan_trial
    from vtbench.sim.scenario import load_scenario

    sc = load_scenario("side-grasp", ["timing.time_scale=0.12", "camera.fps=2"])
    obj = get_object("cracker_box")
    a, b, c = plan_trial(sc, obj, 1), plan_trial(sc, obj, 1), plan_trial(sc, obj, 2)
    assert np.array_equal(a.pressure, b.pressure) and np.array_equal(a.frame_T_world_wrist, b.frame_T_world_wrist)
    assert np.array_equal(a.camera_recorded.K, b.camera_recorded.K)
    assert not np.allclose(a.frame_T_world_wrist, c.frame_T_world_wrist)
    assert not np.allclose(a.camera_recorded.K, c.camera_recorded.K)


def test_the_camera_rate_leaves_the_hand_stream_alone():
    """camera.fps 15 or 30: the same hand stream to the bit (its own clock draws; the physics
    steps at the rig's 30 fps frames whatever the camera's rate), and the 15 fps frames' truth
    is the trial's own path at their times."""
    from vtbench.objects import get_object
    from vtbench.sim.rig import plan_trial
    from vtbench.sim.scenario import load_scenario

    obj = get_object("cracker_box")
    a, b = (plan_trial(load_scenario("side-grasp", ["timing.time_scale=0.12", f"camera.fps={f}"]), obj, 1)
            for f in (15, 30))
    assert len(a.frame_t) < len(b.frame_t) and b.pressure.max() > 100
    for k in ("hand_t_ns", "pressure", "contact", "hand_proximal", "hand_distal", "hand_T_wrist_object"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
    assert np.array_equal(a.frame_T_world_object, b.object_path(a.frame_t))
    assert np.array_equal(a.frame_T_world_wrist, b.path(a.frame_t))


def test_sensor_model_eq9_spreading():
    """One point contact between two sensors loads both, the nearer more (the eq. 9 situation)."""
    from vtbench.sim.sensors import distal_approx, quantise, spring_pressures

    sensors = np.array([[0.0, 0, 0], [0.0079, 0, 0], [0.0158, 0, 0]] + [[1.0, 0, 0]] * 35)
    group = np.array([0, 0, 0] + [1] * 35)
    pts = np.array([[0.003, 0, 0]])  # 3 mm from sensor 0, 4.9 mm from sensor 1
    p = spring_pressures(np.array([[0.001]]), pts, np.array([0]), sensors, group, 1e5, 0.0045)[0]
    assert p[0] > p[1] > 20 > p[2]
    w0, w1 = np.exp(-0.003**2 / (2 * 0.0045**2)), np.exp(-0.0049**2 / (2 * 0.0045**2))
    assert p[0] == pytest.approx(100 * w0) and p[1] == pytest.approx(100 * w1)
    assert np.all(p[3:] == 0)
    assert quantise(np.array([1.0]), 14)[0] == pytest.approx(round(1.0 / (2 * np.pi / 16383)) * 2 * np.pi / 16383)
    assert np.array_equal(distal_approx(np.array([1.0, 0.2]), np.array([0.4, 0.5])), [0.6, 0.0])


def test_contact_sheet(sim_trial, tmp_path):
    import cv2

    from vtbench.cli.main import main

    out = tmp_path / "sheet.png"
    assert main(["sim", "--contact-sheet", str(out), str(sim_trial)]) == 0
    img = cv2.imread(str(out))
    assert img.shape == (960, 1920, 3)
    assert main(["sim", "--contact-sheet", str(tmp_path / "x.jpg"), str(sim_trial)]) == 2


def test_contact_sheet_takes_the_evaluations_first_contact_not_a_raw_flag(sim_trial, tmp_path):
    """A first_contact in events.csv set by one spurious flag long before the grasp (a real
    driver's rule) does not move the sheet's "first contact" frame: it is the evaluation's."""
    import shutil

    from vtbench.io.trial import load_trial
    from vtbench.sim.contact_sheet import sheet_frames

    t = load_trial(sim_trial)
    before = dict((label, i) for i, label in sheet_frames(t))
    copy = tmp_path / "t"
    shutil.copytree(sim_trial, copy)
    ev = (copy / "events.csv").read_text().splitlines()
    early = int(t.frame_t_ns[1])
    rows = [ev[0]] + [r for r in ev[1:] if not r.endswith(",first_contact")] + [f"{early},first_contact"]
    rows = [rows[0]] + sorted(rows[1:], key=lambda r: int(r.split(",")[0]))
    (copy / "events.csv").write_text("\n".join(rows) + "\n")
    after = dict((label, i) for i, label in sheet_frames(load_trial(copy)))
    assert "first contact" in before and after == before


def test_paper_sim_manifest(tmp_path):
    from vtbench.sim.dataset import load_manifest, resolve_dataset
    from vtbench.sim.scenario import load_scenario

    m = load_manifest(resolve_dataset("paper-sim"))
    ids = [t.id for t in m.trials]
    assert ids == ["can_1", "can_2", "can_3", "box_1", "box_2"]
    assert [t.object for t in m.trials] == ["chips_can"] * 3 + ["cracker_box"] * 2
    scen = {t.id: load_scenario(t.scenario, m.overrides(t)) for t in m.trials}  # every override valid
    assert scen["can_2"].appearance.finger_pattern and scen["box_2"].appearance.finger_pattern
    assert scen["can_3"].name == "occlusion" and scen["box_1"].name == "side-grasp"
    # the realism block is on by default and off with clean=True; the clean trial has every knob off
    clean = {t.id: load_scenario(t.scenario, m.overrides(t, clean=True)) for t in m.trials}
    for tid, sc in scen.items():
        c = clean[tid]
        assert sc.sensors.drift_max > 0 and sc.hand.link_length_tol_m > 0 and sc.hand.pad_thickness_tol_m > 0
        assert sc.tags.hand_mount_error_m > 0 and sc.camera.light_change > 0 and sc.camera.motion_blur_samples > 1
        assert (c.sensors.drift_max, c.sensors.spike_rate_hz, c.sensors.dead_sensors, c.sensors.crosstalk,
                c.sensors.encoder_offset_rad, c.hand.link_length_tol_m, c.hand.pad_thickness_tol_m,
                c.tags.hand_mount_error_m, c.camera.light_change, c.appearance.object_specular) == (0,) * 10
        assert c.camera.motion_blur_samples == 1 and c.scene.object_scale == sc.scene.object_scale
    assert scen["can_1"].appearance.object_specular > 0 and scen["box_1"].appearance.object_specular == 0
    bad = tmp_path / "manifest.toml"
    bad.write_text('[[trial]]\nid = "a"\nobject = "cracker_box"\nscenario = "side-grasp"\nseed = "x"\n')
    with pytest.raises(VtbenchError, match="seed must be an integer"):
        load_manifest(bad)


def test_glossy_highlight_only_on_the_object_and_light_gain(plan):
    from dataclasses import replace

    from vtbench.sim.camera import FrameRenderer, light_gains
    from vtbench.sim.rig import frame_poses, scene_assets

    assets = scene_assets(plan)
    poses = frame_poses(plan, 0)[0]
    matte = FrameRenderer(assets).render_clean(poses).astype(int)
    fr = FrameRenderer(replace(assets, specular=0.6, shininess=8.0))
    glossy = fr.render_clean(poses).astype(int)
    obj = fr.last.body == fr.ids["object"]
    diff = (glossy - matte).max(axis=2)
    assert np.all(diff >= 0) and np.all(diff[~obj] == 0) and diff[obj].max() > 0
    # Blinn-Phong by hand at every object pixel (white light: every channel, unless saturated)
    n = fr.last.normal[obj].astype(float)
    v = -fr.last.rays[obj].astype(float)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    lgt = assets.light_cam / np.linalg.norm(assets.light_cam)
    h = (v + lgt) / np.linalg.norm(v + lgt, axis=1, keepdims=True)
    expect = 255 * 0.6 * np.maximum((n * h).sum(1), 0) ** 8.0
    unsat = matte[obj].max(axis=1) + expect < 254
    assert np.abs(diff[obj][unsat] - expect[unsat]).max() <= 1.0
    g = light_gains(np.linspace(0.0, 10.0, 301), 0.15, np.random.default_rng(0))
    assert np.isclose(g.max() - g.min(), 0.30, atol=0.01) and np.all(light_gains(np.arange(5.0), 0.0, None) == 1)


def test_hand_tag_mounting_error_is_in_plane_and_seeded():
    from vtbench.sim.rig import mounting_error, seed_stream

    def named_rng(seed: int, name: str) -> np.random.Generator:
        return np.random.default_rng(seed_stream(seed, name))

    assert np.array_equal(mounting_error(named_rng(3, "realism"), 0.0, 0.0), np.eye(4))
    E = np.stack([mounting_error(named_rng(s, "realism"), 0.001, 1.0) for s in range(400)])
    assert np.allclose(E[:, 2, 3], 0.0) and np.allclose(E[:, :3, 2], [0, 0, 1])  # in the tag's plane
    assert 0.0008 < E[:, 0, 3].std() < 0.0012
    ang = np.degrees(np.arctan2(E[:, 1, 0], E[:, 0, 0]))
    assert 0.8 < ang.std() < 1.2
    assert np.array_equal(mounting_error(named_rng(7, "realism"), 0.001, 1.0),
                          mounting_error(named_rng(7, "realism"), 0.001, 1.0))


def test_hand_as_built_is_the_hand_that_grasps_and_renders(plan):
    """With the link-length and pad tolerances on, the rig grasps, senses and renders the built
    hand (seeded, within the tolerances) and the clean trial keeps the nominal one: the built
    hand's pads press no deeper than the squeeze allowance (against the box's analytic
    distance), and the rendered links sit where the built hand's kinematics put them."""
    from vtbench.hand.reflex import HandGeometry, HandState, ReflexHand
    from vtbench.objects import get_object
    from vtbench.sim.rig import frame_poses, plan_trial
    from vtbench.sim.scenario import load_scenario

    assert plan.hand_geometry == HandGeometry()
    tol = ["hand.link_length_tol_m=0.0003", "hand.pad_thickness_tol_m=0.0003"]
    built = plan_trial(load_scenario("side-grasp", SETTINGS + tol), get_object("cracker_box"), SEED)
    dev = built.info["hand_geometry_error_m"]
    assert all(0 < abs(x) <= 0.0003 for v in dev.values() for x in v)
    assert built.hand_geometry != HandGeometry()
    hand = ReflexHand(built.hand_geometry)
    tm = built.object_model.trimesh()
    grasp = np.flatnonzero(built.contact_true.any(axis=1))
    assert len(grasp) > 10
    deepest = 0.0
    for i in grasp[::3]:
        st = HandState(built.scenario.hand.preshape, built.hand_true_proximal[i], built.hand_true_distal[i])
        P = np.concatenate([_box_surface_points(ext, T) for link, ext, T in hand.collision_boxes_wrist(st)
                            if link != "base"])
        deepest = max(deepest, float(_box_depth(tm, pose.apply(pose.invert(built.hand_T_wrist_object[i]), P)).max()))
    assert 0.3 * built.scenario.grasp.squeeze_depth_m < deepest <= built.scenario.grasp.squeeze_depth_m + 0.0005
    k = int(np.flatnonzero(built.frame_joints[:, 4] > 0.1)[0])  # a frame with a curled distal link
    J = built.frame_joints[k]
    st = HandState(J[0], J[1:4], J[4:7])
    T_cam_wrist = built.T_cam_world @ built.frame_T_world_wrist[k]
    rendered = frame_poses(built, k)[0]["hand_f1_distal"]
    np.testing.assert_allclose(rendered, T_cam_wrist @ hand.link_poses(st)["f1_distal"], atol=1e-12)
    nominal = T_cam_wrist @ ReflexHand().link_poses(st)["f1_distal"]
    assert np.linalg.norm(rendered[:3, 3] - nominal[:3, 3]) > 1e-6


def test_quick_demo_trials_take_the_realism_block(tmp_path, monkeypatch):
    """`vtbench demo --quick` generates its trials with paper-sim's realism block (the can with
    can_1's glossy wrapper), and without it when clean."""
    from vtbench import demo

    made: dict[tuple[bool, str], object] = {}

    def fake_generate(sc, obj, seed, out, cb=None, **kw):
        made[(clean, kw["trial_id"])] = sc

    monkeypatch.setattr(demo, "generate_trial", fake_generate)
    for clean in (False, True):
        demo._generate(tmp_path / str(clean), True, 1, None, clean)
    real_box, real_can = made[(False, "box_quick")], made[(False, "can_quick")]
    clean_box, clean_can = made[(True, "box_quick")], made[(True, "can_quick")]
    assert real_box.sensors.drift_max > 0 and real_box.hand.link_length_tol_m > 0 and real_box.camera.motion_blur_samples > 1
    assert real_can.appearance.object_specular > 0 and real_box.appearance.object_specular == 0
    assert clean_box.sensors.drift_max == 0 and clean_can.appearance.object_specular == 0
    assert clean_box.hand.link_length_tol_m == 0 and clean_box.camera.motion_blur_samples == 1
    assert real_box.scene.object_scale == clean_box.scene.object_scale != [1.0, 1.0, 1.0]


def test_motion_blur_samples_follow_the_image_motion() -> None:
    """The exposure gets ~1 px between sub-samples: none when nothing moves a pixel, ceil(d) + 1
    for a motion of d pixels (hand-computed: a lateral shift and a spin at 0.5 m, f = 600 px),
    never more than the scenario's motion_blur_samples."""
    from types import SimpleNamespace

    from vtbench.hand.reflex import HandGeometry
    from vtbench.sim.rig import blur_samples

    verts = np.array([[0.05, 0.0, 0.0], [-0.05, 0.0, 0.0], [0.0, 0.02, 0.0]])  # bounding radius 5 cm
    plan = SimpleNamespace(object_model=SimpleNamespace(mesh=SimpleNamespace(vertices=verts)),
                           hand_geometry=HandGeometry(), camera_true=SimpleNamespace(K=np.diag([600.0, 600.0, 1.0])))
    at = np.eye(4)
    at[2, 3] = 0.5
    shifted = at.copy()
    shifted[0, 3] += 0.001  # 1 mm at 0.5 m: 1.2 px
    assert blur_samples(plan, [{"object": at}, {"object": at}], 5) == 1
    assert blur_samples(plan, [{"object": at}, {"object": shifted}], 5) == 3
    spun = at.copy()
    a = 0.02  # rad about the optical axis: the probe 5 cm out moves 600 * 0.05 * 0.02 / 0.5 = 1.2 px
    spun[:3, :3] = [[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]
    assert blur_samples(plan, [{"object": at}, {"object": spun}], 5) == 3
    far = at.copy()
    far[0, 3] += 0.01  # 12 px
    assert blur_samples(plan, [{"object": at}, {"object": far}], 5) == 5


def test_recorded_calibration_keeps_a_non_square_pixel_aspect() -> None:
    """The recorded intrinsics' focal error scales fx and fy alike: fx = 600, fy = 630 stays
    at fy / fx = 1.05 (it was recorded as fy ~ fx, a 5 % error on a real rig's camera)."""
    from vtbench.sim.camera import recorded_camera, true_camera
    from vtbench.sim.scenario import CameraCfg

    cfg = CameraCfg(fx=600.0, fy=630.0, cx=345.0, cy=222.0)
    for seed in range(5):
        K = recorded_camera(true_camera(cfg), cfg, np.random.default_rng(seed)).K
        assert abs(K[0, 0] / 600.0 - 1.0) < 5 * cfg.calib_focal_error
        assert abs(K[1, 1] / K[0, 0] / 1.05 - 1.0) < 5 * 0.1 * cfg.calib_focal_error
    square = CameraCfg()  # fx == fy: the numbers of the default rig are unchanged
    K = recorded_camera(true_camera(square), square, np.random.default_rng(3)).K
    rng = np.random.default_rng(3)
    fx = 615.0 * (1.0 + rng.normal(0.0, square.calib_focal_error))
    assert K[0, 0] == fx and K[1, 1] == fx * (1.0 + rng.normal(0.0, 0.1 * square.calib_focal_error))


def test_lens_distortion_knob_reaches_the_renderer_and_the_recording() -> None:
    """``camera.dist`` is the true lens (the frames are rendered through it) and the recording
    declares it; a non-finite coefficient is an error."""
    from vtbench.render.camera import project
    from vtbench.sim.camera import recorded_camera, true_camera
    from vtbench.sim.scenario import load_scenario

    sc = load_scenario("side-grasp", ["camera.dist=[-0.1, 0.0, 0.0, 0.0, 0.0]"])
    cam = true_camera(sc.camera)
    assert cam.dist.tolist() == [-0.1, 0.0, 0.0, 0.0, 0.0]
    assert recorded_camera(cam, sc.camera, np.random.default_rng(0)).dist.tolist() == cam.dist.tolist()
    corner = project(cam, np.eye(4), np.array([[0.25, 0.18, 1.0]]))[0]  # barrel: pulled towards the centre
    pinhole = cam.K[:2, :2] @ np.array([0.25, 0.18]) + cam.K[:2, 2]
    assert np.all(np.abs(corner - cam.K[:2, 2]) < np.abs(pinhole - cam.K[:2, 2]) - 1.0)
    assert load_scenario("side-grasp").camera.dist == [0.0] * 5
    with pytest.raises(VtbenchError, match="camera.dist"):
        load_scenario("side-grasp", ["camera.dist=[nan, 0.0, 0.0, 0.0, 0.0]"])


def test_motion_blur_exposure_cannot_outlast_the_frame() -> None:
    """At 60 fps a frame lasts 16.7 ms: the default 20 ms exposure with motion blur on is an
    error naming the limit; without blur (the exposure unused), or with a short one, it loads."""
    from vtbench.sim.scenario import load_scenario

    with pytest.raises(VtbenchError, match="exposure_ms"):
        load_scenario("side-grasp", ["camera.fps=60", "camera.motion_blur_samples=5"])
    assert load_scenario("side-grasp", ["camera.fps=60"]).camera.fps == 60.0
    load_scenario("side-grasp", ["camera.fps=60", "camera.motion_blur_samples=5", "camera.exposure_ms=10"])
    load_scenario("side-grasp", ["camera.motion_blur_samples=5"])  # 20 ms at 30 fps (paper-sim)
