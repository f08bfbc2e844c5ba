"""`vtbench import rosbag` / `import frames`: bags and folders written here, imported, checked
frame by frame and sample by sample against what was written."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from vtbench.cli.main import main
from vtbench.errors import VtbenchError
from vtbench.io.trial import HAND_COLUMNS, SENSOR_NAMES, load_trial
from vtbench.record.frames import import_frames
from vtbench.record.rosbag import REFLEX_MSGS, import_rosbag, reflex_types

W, H = 64, 48
OBJECT = "cracker_box"


def _calib(path: Path, w: int = W, h: int = H) -> Path:
    path.write_text(json.dumps({"width": w, "height": h, "K": [[80.0, 0, 31.5], [0, 80.0, 23.5], [0, 0, 1]],
                                "dist": [0.01, -0.02, 0, 0, 0], "rms_px": 0.21}))
    return path


def _tags(path: Path) -> Path:
    T = np.eye(4).tolist()
    path.write_text(json.dumps({"tags": [{"id": 0, "size_m": 0.03, "mount": "hand", "T_mount_tag": T},
                                         {"id": 1, "size_m": 0.03, "mount": "object", "T_mount_tag": T}]}))
    return path


def _images(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, (H, W, 3), dtype=np.uint8) for _ in range(n)]


def _hand_values(n: int, seed: int = 1) -> list[dict]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        pres = rng.normal(0, 10, 27).astype(np.float32)
        cont = pres > 15
        out.append({"prox": rng.uniform(0, 1, 3).astype(np.float32), "dist": rng.uniform(0, 1, 3).astype(np.float32),
                    "pres": pres, "cont": cont, "preshape": float(rng.uniform(0, 1.5))})
    return out


def _write_bag(path: Path, ros: int, imgs: list[np.ndarray], hands: list[dict], palms: list[np.ndarray], *,
               compressed: bool = False, rgb: bool = False, second_image_topic: bool = False) -> dict:
    """A bag with camera (30 Hz), hand (40 Hz), palm (20 Hz) and one CameraInfo."""
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)
    ts.register(reflex_types())
    T = ts.types
    t0 = 1_700_000_000_000_000_000

    def header(t: int):
        kw = {"stamp": T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9), "frame_id": "cam"}
        if ros == 1:
            kw["seq"] = 0
        return T["std_msgs/msg/Header"](**kw)

    ser = ts.serialize_ros1 if ros == 1 else ts.serialize_cdr
    if ros == 1:
        from rosbags.rosbag1 import Writer

        writer = Writer(path)
    else:
        from rosbags.rosbag2 import Writer

        writer = Writer(path, version=8)
    img_times = [t0 + int(i * 1e9 / 30) + 5_000_000 for i in range(len(imgs))]
    hand_times = [t0 + int(i * 1e9 / 40) + 1_000_000 for i in range(len(hands))]
    palm_times = [t0 + int(i * 1e9 / 20) for i in range(len(palms))]
    msgs: list[tuple[int, str, object]] = []
    itype = "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image"
    for t, img in zip(img_times, imgs):
        if compressed:
            ok, buf = cv2.imencode(".png", img)
            m = T[itype](header=header(t - 3_000_000), format="png", data=buf.ravel())
        else:
            data = cv2.cvtColor(img, cv2.COLOR_BGR2RGB) if rgb else img
            m = T[itype](header=header(t - 3_000_000), height=H, width=W, encoding="rgb8" if rgb else "bgr8",
                         is_bigendian=0, step=W * 3, data=data.ravel().copy())
        msgs.append((t, "/camera/image", m))
        if second_image_topic:
            msgs.append((t + 1, "/camera2/image", m))
    Finger, Motor, Hand = (T[f"reflex_msgs/msg/{n}"] for n in ("Finger", "Motor", "Hand"))
    for t, h in zip(hand_times, hands):
        fingers = [Finger(proximal=float(h["prox"][k]), distal_approx=float(h["dist"][k]),
                          contact=h["cont"][9 * k:9 * k + 9].copy(), pressure=h["pres"][9 * k:9 * k + 9].copy()) for k in range(3)]
        motors = [Motor(joint_angle=float(j), raw_angle=0.0, velocity=0.0, load=0.0, voltage=12.0, temperature=30,
                        error_state="") for j in (0.1, 0.2, 0.3, h["preshape"])]
        msgs.append((t, "/reflex_takktile/hand_state", Hand(finger=fingers, motor=motors)))
    MAL = T["std_msgs/msg/MultiArrayLayout"]
    for t, p in zip(palm_times, palms):
        msgs.append((t, "/reflex_takktile/palm", T["std_msgs/msg/Float32MultiArray"](
            layout=MAL(dim=[], data_offset=0), data=p.astype(np.float32))))
    ci_kw = dict(header=header(t0), height=H, width=W, distortion_model="plumb_bob")
    K = np.array([90.0, 0, 32, 0, 91.0, 24, 0, 0, 1])
    if ros == 1:
        ci_kw.update(D=np.array([0.1, 0, 0, 0, 0.0]), K=K, R=np.eye(3).ravel(), P=np.zeros(12))
    else:
        ci_kw.update(d=np.array([0.1, 0, 0, 0, 0.0]), k=K, r=np.eye(3).ravel(), p=np.zeros(12))
    ROI = T["sensor_msgs/msg/RegionOfInterest"]
    ci = T["sensor_msgs/msg/CameraInfo"](**ci_kw, binning_x=0, binning_y=0,
                                           roi=ROI(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
    msgs.append((t0, "/camera/camera_info", ci))
    msgs.sort(key=lambda x: x[0])
    types = {"/camera/image": itype, "/camera2/image": itype, "/reflex_takktile/hand_state": "reflex_msgs/msg/Hand",
             "/reflex_takktile/palm": "std_msgs/msg/Float32MultiArray", "/camera/camera_info": "sensor_msgs/msg/CameraInfo"}
    with writer:
        conns = {}
        for _, topic, _ in msgs:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, types[topic], typestore=ts)
        for t, topic, m in msgs:
            writer.write(conns[topic], t, ser(m, types[topic]))
    return {"img_t": img_times, "hand_t": hand_times, "palm_t": palm_times, "t0": t0}


def _check_imported(trial, imgs, hands, palms, times) -> None:
    assert trial.n_frames == len(imgs)
    assert trial.frame_t_ns.tolist() == times["img_t"]
    for i, img in enumerate(imgs):
        assert np.array_equal(trial.frame(i), img), f"frame {i} differs"
    h = trial.hand
    assert h.t_ns.tolist() == times["hand_t"]
    palm_t = np.array(times["palm_t"])
    for i, src in enumerate(hands):
        np.testing.assert_array_equal(h.proximal[i], src["prox"].astype(float))
        np.testing.assert_array_equal(h.distal[i], src["dist"].astype(float))
        np.testing.assert_array_equal(h.pressure[i, :27], src["pres"].astype(float))
        np.testing.assert_array_equal(h.contact[i, :27], src["cont"])
        assert h.preshape[i] == pytest.approx(src["preshape"])
        # palm: the last palm message at or before this hand sample (bag time order)
        j = int(np.searchsorted(palm_t, times["hand_t"][i], side="right")) - 1
        expect = palms[j].astype(np.float32).astype(float) if j >= 0 else np.zeros(11)
        np.testing.assert_array_equal(h.pressure[i, 27:], expect)
        np.testing.assert_array_equal(h.contact[i, 27:], expect > 20.0)


@pytest.mark.parametrize("ros", [1, 2])
def test_rosbag_import_frame_by_frame(tmp_path: Path, ros: int) -> None:
    imgs, hands = _images(12), _hand_values(16)
    rng = np.random.default_rng(3)
    palms = [rng.normal(15, 10, 11) for _ in range(8)]
    bag = tmp_path / ("run.bag" if ros == 1 else "run_ros2")
    times = _write_bag(bag, ros, imgs, hands, palms, rgb=(ros == 2))
    out = tmp_path / "trial"
    trial = import_rosbag(bag, out, object_name=OBJECT, tags=_tags(tmp_path / "tags.json"))
    _check_imported(trial, imgs, hands, palms, times)
    m = trial.meta
    assert m.source == "import" and m.status == "complete"
    # intrinsics from the bag's CameraInfo
    assert m.camera.K[0, 0] == 90.0 and m.camera.K[1, 1] == 91.0 and m.camera.dist[0] == pytest.approx(0.1)
    assert m.extra["import"]["topics"]["palm"] == "/reflex_takktile/palm"
    assert [t.mount for t in m.tags] == ["hand", "object"]
    # no grasp event is made up from the raw flags: without --events they are inferred at eval
    assert [e.name for e in trial.events] == ["start", "stop"]
    # the loaded trial is a normal trial: never overwritten
    with pytest.raises(VtbenchError, match="overwrite"):
        import_rosbag(bag, out, object_name=OBJECT)


def test_rosbag_compressed_header_stamps_and_calibration_file(tmp_path: Path) -> None:
    imgs, hands = _images(6, seed=5), _hand_values(8, seed=6)
    palms = [np.full(11, 30.0)]
    bag = tmp_path / "c.bag"
    times = _write_bag(bag, 1, imgs, hands, palms, compressed=True)
    trial = import_rosbag(bag, tmp_path / "t", object_name=OBJECT, calibration=_calib(tmp_path / "cal.json"),
                          stamp="header")
    assert trial.n_frames == 6
    for i, img in enumerate(imgs):
        assert np.array_equal(trial.frame(i), img)  # PNG-compressed: lossless
    assert trial.frame_t_ns.tolist() == [t - 3_000_000 for t in times["img_t"]]  # header stamps
    assert trial.meta.camera.K[0, 0] == 80.0  # the file wins over CameraInfo
    assert trial.meta.extra["import"]["calibration_extra"] == {"rms_px": 0.21}


def test_rosbag_topic_selection_and_errors(tmp_path: Path) -> None:
    imgs, hands = _images(4, seed=7), _hand_values(4, seed=8)
    bag = tmp_path / "two.bag"
    _write_bag(bag, 1, imgs, hands, [np.zeros(11)], second_image_topic=True)
    with pytest.raises(VtbenchError, match="--image-topic"):
        import_rosbag(bag, tmp_path / "a", object_name=OBJECT)
    assert not (tmp_path / "a").exists()
    trial = import_rosbag(bag, tmp_path / "b", object_name=OBJECT, image_topic="/camera2/image")
    assert trial.n_frames == 4 and trial.meta.extra["import"]["topics"]["image"] == "/camera2/image"
    with pytest.raises(VtbenchError, match="not in the bag"):
        import_rosbag(bag, tmp_path / "c", object_name=OBJECT, image_topic="/nope")
    with pytest.raises(VtbenchError, match="unknown object"):
        import_rosbag(bag, tmp_path / "d", object_name="no_such_object")
    with pytest.raises(VtbenchError, match="calibration is for 640x480"):
        import_rosbag(bag, tmp_path / "e", object_name=OBJECT, image_topic="/camera/image",
                      calibration=_calib(tmp_path / "big.json", 640, 480))
    # the CLI: the same failure is one line and exit status 2
    assert main(["import", "rosbag", str(bag), "--out", str(tmp_path / "f"), "--object", OBJECT]) == 2
    assert main(["import", "rosbag", str(bag), "--out", str(tmp_path / "g"), "--object", OBJECT,
                 "--image-topic", "/camera/image"]) == 0
    assert load_trial(tmp_path / "g").n_frames == 4


def test_reflex_definitions_parse() -> None:
    types = reflex_types()
    assert set(REFLEX_MSGS) <= set(types)
    fields = [f[0] for f in types["reflex_msgs/msg/Finger"][1]]
    assert fields == ["proximal", "distal_approx", "contact", "pressure"]


def _hand_csv(path: Path, t_s: np.ndarray, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    n = len(t_s)
    pres = rng.normal(10, 15, (n, 38))
    joints = rng.uniform(0, 1, (n, 7))
    cols = ["t_s"] + list(HAND_COLUMNS[1:8]) + [f"p_{s}" for s in SENSOR_NAMES]
    rows = [",".join(cols)] + [",".join(repr(float(v)) for v in [t, *joints[i], *pres[i]]) for i, t in enumerate(t_s)]
    path.write_text("\n".join(rows) + "\n")
    return np.concatenate([joints, pres], axis=1)


def test_import_frames_folder_with_hand_csv(tmp_path: Path) -> None:
    imgs = _images(7, seed=11)
    folder = tmp_path / "imgs"
    folder.mkdir()
    for i, img in enumerate(imgs):  # natural order: 2.png before 10.png
        cv2.imwrite(str(folder / f"{i * 5}.png"), img)
    vals = _hand_csv(tmp_path / "hand.csv", np.arange(10) * 0.025 + 0.01)
    trial = import_frames(folder, tmp_path / "t", intrinsics=_calib(tmp_path / "cal.json"), object_name=OBJECT,
                          hand_csv=tmp_path / "hand.csv", fps=20.0, t0_ns=0)
    assert trial.n_frames == 7
    for i, img in enumerate(imgs):
        assert np.array_equal(trial.frame(i), img)
    assert trial.frame_t_ns.tolist() == [i * 50_000_000 for i in range(7)]
    h = trial.hand
    assert h.t_ns.tolist() == [int(round((i * 0.025 + 0.01) * 1e9)) for i in range(10)]
    np.testing.assert_allclose(h.preshape, vals[:, 0])
    np.testing.assert_allclose(h.proximal, vals[:, 1:7:2])
    np.testing.assert_allclose(h.pressure, vals[:, 7:])
    np.testing.assert_array_equal(h.contact, vals[:, 7:] > 20.0)
    assert trial.meta.camera.fps == 20.0


def test_import_frames_video_and_bad_inputs(tmp_path: Path) -> None:
    video = tmp_path / "v.avi"
    vw = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (W, H))
    imgs = _images(9, seed=12)
    for img in imgs:
        vw.write(img)
    vw.release()
    cal = _calib(tmp_path / "cal.json")
    assert main(["import", "frames", str(video), "--intrinsics", str(cal), "--out", str(tmp_path / "t"),
                 "--object", OBJECT]) == 0
    trial = load_trial(tmp_path / "t")
    cap = cv2.VideoCapture(str(video))
    for i in range(9):
        ok, ref = cap.read()
        assert ok and np.array_equal(trial.frame(i), ref)
    assert trial.n_frames == 9 and trial.frame_t_ns[1] == 40_000_000  # the video's 25 fps
    assert len(trial.hand) == 0
    # a hand CSV with NaN / missing columns: one-line errors naming the file
    bad = tmp_path / "bad.csv"
    _hand_csv(bad, np.arange(3) * 0.1)
    text = bad.read_text().splitlines()
    text[2] = text[2].rsplit(",", 1)[0] + ",nan"
    bad.write_text("\n".join(text) + "\n")
    with pytest.raises(VtbenchError, match="p_palm_10"):
        import_frames(video, tmp_path / "u", intrinsics=cal, object_name=OBJECT, hand_csv=bad)
    assert not (tmp_path / "u").exists()
    (tmp_path / "short.csv").write_text("t_s,preshape\n0.0,0.1\n")
    with pytest.raises(VtbenchError, match="lacks columns"):
        import_frames(video, tmp_path / "u", intrinsics=cal, object_name=OBJECT, hand_csv=tmp_path / "short.csv")
    with pytest.raises(VtbenchError, match="calibration is for"):
        import_frames(video, tmp_path / "u", intrinsics=_calib(tmp_path / "c2.json", 640, 480), object_name=OBJECT)


def test_rosbag_import_with_events_file(tmp_path: Path) -> None:
    imgs, hands = _images(6, seed=11), _hand_values(8, seed=12)
    bag = tmp_path / "e.bag"
    times = _write_bag(bag, 1, imgs, hands, [np.zeros(11)])
    t0, t1 = times["hand_t"][1], times["hand_t"][5]
    ev = tmp_path / "events.csv"
    ev.write_text(f"t_ns,event\n{t0},close_command\n{t1},open_command\n")
    trial = import_rosbag(bag, tmp_path / "t", object_name=OBJECT, events=ev)
    assert [(e.name, e.t_ns) for e in trial.events][1:3] == [("close_command", t0), ("open_command", t1)]
    assert [e.name for e in trial.events][0] == "start" and trial.events[-1].name == "stop"
    # events in seconds instead of ns: refused with both ranges and the units hint
    ev.write_text("t_ns,event\n2,close_command\n3,open_command\n")
    with pytest.raises(VtbenchError, match=r"outside the imported streams' time range.*nanoseconds"):
        import_rosbag(bag, tmp_path / "u", object_name=OBJECT, events=ev)
    assert not (tmp_path / "u").exists()


def test_import_frames_with_a_model_folder_of_ones_own(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A lab's own scan (`--object-dir`): the trial names it by its YCB id, keeps its absolute
    path and content hash, and reads it from any working folder; no object at all is refused."""
    import objects_factory as of

    from vtbench.io.trial import check_trial_object
    from vtbench.objects import get_object

    models = tmp_path / "models"
    of.write_ycb_google(models, "077_rubiks_cube", size=0.057)
    folder = tmp_path / "imgs"
    folder.mkdir()
    for i, img in enumerate(_images(3, seed=3)):
        cv2.imwrite(str(folder / f"{i}.png"), img)
    monkeypatch.chdir(tmp_path)
    assert main(["import", "frames", "imgs", "--intrinsics", str(_calib(tmp_path / "cal.json")), "--out", "t",
                 "--object-dir", "models/077_rubiks_cube"]) == 0
    monkeypatch.chdir(models)  # evaluated from elsewhere
    trial = load_trial(tmp_path / "t")
    check_trial_object(trial)
    o = trial.meta.object
    assert o.name == "077_rubiks_cube" and Path(str(o.model_dir)).is_absolute()
    assert o.model_sha256 == get_object(o.name, model_dir=trial.model_dir).content_hash
    assert main(["import", "frames", str(folder), "--intrinsics", str(tmp_path / "cal.json"),
                 "--out", str(tmp_path / "u")]) == 2
    assert not (tmp_path / "u").exists()


def test_rosbag_bad_messages_and_topics_are_one_line_naming_the_bag(tmp_path: Path,
                                                                   capfd: pytest.CaptureFixture[str]) -> None:
    """A palm topic that is the image topic was accepted (palms all zero); an image whose row
    step is shorter than its width was an internal ValueError; a message's problem now names
    the bag, the topic and the time."""
    imgs, hands = _images(3, seed=2), _hand_values(3, seed=3)
    bag = tmp_path / "b.bag"
    _write_bag(bag, 1, imgs, hands, [np.zeros(11)])
    with pytest.raises(VtbenchError, match="--palm-topic '/camera/image' has type sensor_msgs/msg/Image"):
        import_rosbag(bag, tmp_path / "a", object_name=OBJECT, palm_topic="/camera/image")
    # a damaged step: one Image (and CameraInfo) written by hand
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    T = ts.types
    hdr = T["std_msgs/msg/Header"](seq=0, stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id="c")
    img = T["sensor_msgs/msg/Image"](header=hdr, height=H, width=W, encoding="bgr8", is_bigendian=0, step=10,
                                     data=imgs[0].ravel().copy())
    bad = tmp_path / "step.bag"
    with Writer(bad) as w:
        c = w.add_connection("/camera/image", "sensor_msgs/msg/Image", typestore=ts)
        w.write(c, 1_000_000_000, ts.serialize_ros1(img, "sensor_msgs/msg/Image"))
    capfd.readouterr()
    assert main(["import", "rosbag", str(bad), "--out", str(tmp_path / "o"), "--object", OBJECT,
                 "--calibration", str(_calib(tmp_path / "cal.json"))]) == 2
    cap = capfd.readouterr()
    lines = (cap.out + cap.err).splitlines()
    assert len(lines) == 1 and str(bad) in lines[0] and "/camera/image message at t=1000000000 ns" in lines[0] \
        and "row step of 10 bytes" in lines[0], lines
    assert not (tmp_path / "o").exists()
