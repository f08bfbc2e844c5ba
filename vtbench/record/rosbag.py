"""``vtbench import rosbag BAG``: a ROS 1 ``.bag`` or a ROS 2 bag -> a trial folder.

Reads with ``rosbags`` (no ROS install). Topics (auto-selected by message type when there is
exactly one candidate, else chosen with the options):

- camera: ``sensor_msgs/Image`` (bgr8, rgb8, bgra8, rgba8, mono8, mono16, bayer_*8, yuv422)
  or ``sensor_msgs/CompressedImage`` (anything ``cv2.imdecode`` reads);
- hand: ``reflex_msgs/Hand`` (``Finger[3] finger`` + ``Motor[4] motor``); the message
  definitions are registered from their ``.msg`` text (:data:`REFLEX_MSGS`) when the bag
  does not embed them, or from ``--msg-dir`` folders;
- palm: the 11 palm pressures from their own topic (``std_msgs/Float32MultiArray`` or any
  message with a ``data`` array of 11 values), held from the last palm message at each hand
  sample;
- intrinsics: the first ``sensor_msgs/CameraInfo`` (or ``--calibration FILE``).

Timestamps are the bag's receive times (``stamp="bag"``, one clock for all topics), or the
image header stamps (``stamp="header"``; ``reflex_msgs/Hand`` has no header so hand samples
keep the bag time). Grasp events come from ``--events CSV`` or are inferred at evaluation time.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vtbench import __version__
from vtbench.errors import VtbenchError
from vtbench.io.trial import (
    N_FINGER_SENSORS,
    N_PALM_SENSORS,
    N_SENSORS,
    CameraInfo,
    HandInfo,
    Trial,
    TrialMeta,
    TrialWriter,
    decode_image,
)
from vtbench.record.inputs import (
    check_calibration_matches,
    check_contact_threshold,
    check_object,
    load_calibration,
    load_events_file,
    load_imported,
    load_tag_layout,
    write_events,
)

#: reflex_msgs definitions of the ReFlex TakkTile driver (reflex-ros-pkg), as .msg text.
REFLEX_MSGS: dict[str, str] = {
    "reflex_msgs/msg/Finger": (
        "float32 proximal\nfloat32 distal_approx\nbool[9] contact\nfloat32[9] pressure\n"
    ),
    "reflex_msgs/msg/Motor": (
        "float64 joint_angle\nfloat64 raw_angle\nfloat64 velocity\nfloat64 load\nfloat64 voltage\n"
        "int32 temperature\nstring error_state\n"
    ),
    "reflex_msgs/msg/Hand": "reflex_msgs/Finger[3] finger\nreflex_msgs/Motor[4] motor\n",
}
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
INFO_TYPE = "sensor_msgs/msg/CameraInfo"


def reflex_types(msg_dirs: Sequence[str | Path] = ()) -> dict[str, Any]:
    """rosbags type definitions for reflex_msgs (built in) plus every ``PKG/msg/NAME.msg``
    under ``msg_dirs`` (which override the built-in ones)."""
    from rosbags.typesys import get_types_from_msg

    types: dict[str, Any] = {}
    for name, text in REFLEX_MSGS.items():
        types.update(get_types_from_msg(text, name))
    for d in msg_dirs:
        d = Path(d)
        files = sorted(d.rglob("*.msg"))
        if not files:
            raise VtbenchError("no .msg files found under this --msg-dir", d)
        for f in files:
            pkg = f.parent.parent.name if f.parent.name == "msg" else f.parent.name
            try:
                types.update(get_types_from_msg(f.read_text(encoding="utf-8"), f"{pkg}/msg/{f.stem}"))
            except Exception as e:  # rosbags raises its own parse errors
                raise VtbenchError(f"cannot parse message definition: {e}", f) from None
    return types


def _bag_paths(bag: Path) -> list[Path]:
    if not bag.exists():
        raise VtbenchError("bag does not exist", bag)
    if bag.is_file() and bag.suffix in (".db3", ".mcap"):
        return [bag.parent]  # a ROS 2 storage file: the bag is its folder
    if bag.is_dir() and not (bag / "metadata.yaml").is_file():
        raise VtbenchError("folder is not a ROS 2 bag (no metadata.yaml)", bag)
    return [bag]


# --------------------------------------------------------------------------------------------
# message conversion
# --------------------------------------------------------------------------------------------


def _field(msg: Any, *names: str) -> Any:
    for n in names:
        if hasattr(msg, n):
            return getattr(msg, n)
    raise VtbenchError(f"message {type(msg).__name__} has none of the fields {names}")


def image_to_bgr(msg: Any, msgtype: str) -> NDArray[np.uint8]:
    """A sensor_msgs Image/CompressedImage -> (H, W, 3) uint8 BGR."""
    import cv2

    data = np.frombuffer(bytes(msg.data), dtype=np.uint8) if not isinstance(msg.data, np.ndarray) else msg.data.view(np.uint8)
    if msgtype.endswith("CompressedImage"):
        return decode_image(data.tobytes(), f"compressed image (format {msg.format!r})")  # no libpng line
    h, w, step, enc = int(msg.height), int(msg.width), int(msg.step), str(msg.encoding).lower()
    if len(data) < h * step:
        raise VtbenchError(f"image data has {len(data)} bytes, expected height*step = {h * step}")
    rows = data[: h * step].reshape(h, step)
    chans = {"bgr8": 3, "rgb8": 3, "bgra8": 4, "rgba8": 4, "mono8": 1, "8uc1": 1, "8uc3": 3,
             "yuv422": 2, "uyvy": 2, "yuyv": 2, "yuv422_yuy2": 2}
    if enc in ("mono16", "16uc1"):
        if enc == "16uc1":
            raise VtbenchError("image topic has 16UC1 (depth) images; choose the RGB topic with --image-topic")
        px = rows[:, : w * 2].copy().view(">u2" if msg.is_bigendian else "<u2").reshape(h, w)
        return cv2.cvtColor((px >> 8).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    if enc.startswith("bayer_") and enc.endswith("8"):
        # ROS Bayer names -> OpenCV codes (as cv_bridge maps them)
        code = {"bayer_rggb8": cv2.COLOR_BayerBG2BGR, "bayer_bggr8": cv2.COLOR_BayerRG2BGR,
                "bayer_gbrg8": cv2.COLOR_BayerGR2BGR, "bayer_grbg8": cv2.COLOR_BayerGB2BGR}.get(enc)
        if code is None:
            raise VtbenchError(f"unsupported Bayer encoding {msg.encoding!r}")
        return cv2.cvtColor(np.ascontiguousarray(rows[:, :w]), code)
    if enc not in chans:
        raise VtbenchError(f"unsupported image encoding {msg.encoding!r}; supported: {', '.join(sorted(chans))}, mono16, bayer_*8")
    c = chans[enc]
    if h <= 0 or w <= 0 or step < w * c:
        raise VtbenchError(f"image of {w}x{h} pixels in {msg.encoding!r} has a row step of {step} bytes, expected at least"
                           f" width*{c} = {w * c} (a damaged or mislabelled message)")
    px = np.ascontiguousarray(rows[:, : w * c]).reshape(h, w, c) if c > 1 else np.ascontiguousarray(rows[:, :w])
    if enc in ("bgr8", "8uc3"):
        return px
    if enc == "rgb8":
        return cv2.cvtColor(px, cv2.COLOR_RGB2BGR)
    if enc == "bgra8":
        return cv2.cvtColor(px, cv2.COLOR_BGRA2BGR)
    if enc == "rgba8":
        return cv2.cvtColor(px, cv2.COLOR_RGBA2BGR)
    if enc in ("yuv422", "uyvy"):
        return cv2.cvtColor(px, cv2.COLOR_YUV2BGR_UYVY)
    if enc in ("yuyv", "yuv422_yuy2"):
        return cv2.cvtColor(px, cv2.COLOR_YUV2BGR_YUYV)
    return cv2.cvtColor(px, cv2.COLOR_GRAY2BGR)


def camera_info_from_msg(msg: Any, fps: float = 30.0, where: str = "CameraInfo message") -> CameraInfo:
    K = np.asarray(_field(msg, "k", "K"), dtype=float).reshape(3, 3)
    D = np.asarray(_field(msg, "d", "D"), dtype=float).ravel()
    model = str(getattr(msg, "distortion_model", "plumb_bob") or "plumb_bob")
    if model not in ("plumb_bob", "rational_polynomial", ""):
        raise VtbenchError(f"CameraInfo distortion model {model!r} is not supported (plumb_bob or rational_polynomial);"
                           " give --calibration FILE instead")
    if D.size == 0:
        D = np.zeros(5)
    elif D.size not in (4, 5, 8):
        D = np.concatenate([D, np.zeros(5)])[:5] if D.size < 5 else D[:8]
    return CameraInfo.from_json({"width": int(msg.width), "height": int(msg.height), "K": K.tolist(),
                                 "dist": D.tolist(), "fps": fps}, where)


def _stamp_ns(msg: Any) -> int | None:
    h = getattr(msg, "header", None)
    if h is None:
        return None
    st = h.stamp
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def hand_from_msg(msg: Any) -> tuple[float, NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """reflex_msgs/Hand -> (preshape, proximal (3,), distal (3,), finger pressure (27,), finger contact (27,))."""
    fingers = list(msg.finger)
    if len(fingers) != 3:
        raise VtbenchError(f"reflex_msgs/Hand has {len(fingers)} fingers, expected 3")
    prox = np.array([float(f.proximal) for f in fingers])
    dist = np.array([float(f.distal_approx) for f in fingers])
    pres, cont = [], []
    for k, f in enumerate(fingers):
        p = np.asarray(f.pressure, dtype=float).ravel()
        c = np.asarray(f.contact, dtype=bool).ravel()
        if p.size < N_FINGER_SENSORS or c.size < N_FINGER_SENSORS:
            raise VtbenchError(f"finger {k + 1} has {p.size} pressures / {c.size} contacts, expected {N_FINGER_SENSORS}")
        pres.append(p[:N_FINGER_SENSORS])
        cont.append(c[:N_FINGER_SENSORS])
    motors = getattr(msg, "motor", None)
    preshape = float(motors[3].joint_angle) if motors is not None and len(motors) >= 4 else 0.0
    return preshape, prox, dist, np.concatenate(pres), np.concatenate(cont)


def palm_from_msg(msg: Any) -> NDArray[np.float64]:
    for name in ("data", "pressure"):
        if hasattr(msg, name):
            a = np.asarray(getattr(msg, name), dtype=float).ravel()
            if a.size != N_PALM_SENSORS:
                raise VtbenchError(f"palm message has {a.size} values, expected {N_PALM_SENSORS}")
            return a
    raise VtbenchError(f"palm message {type(msg).__name__} has no 'data' or 'pressure' array")


# --------------------------------------------------------------------------------------------
# the import
# --------------------------------------------------------------------------------------------


def _pick(topics: dict[str, str], types: Sequence[str], chosen: str | None, what: str, option: str,
          required: bool, name_hint: str | None = None) -> str | None:
    if chosen is not None:
        if chosen not in topics:
            raise VtbenchError(f"{option} {chosen!r} is not in the bag; topics: {', '.join(sorted(topics))}")
        if topics[chosen] not in types and what != "palm":
            raise VtbenchError(f"{option} {chosen!r} has type {topics[chosen]}, expected {' or '.join(types)}")
        if what == "palm" and (topics[chosen] in (*IMAGE_TYPES, INFO_TYPE) or topics[chosen].endswith("/msg/Hand")):
            raise VtbenchError(f"{option} {chosen!r} has type {topics[chosen]}; the palm topic carries the 11 palm"
                               " pressures (a message with a 'data' array, e.g. std_msgs/Float32MultiArray)")
        return chosen
    cands = sorted(t for t, ty in topics.items() if ty in types and (name_hint is None or name_hint in t.lower()))
    if len(cands) == 1:
        return cands[0]
    if len(cands) > 1:
        raise VtbenchError(f"the bag has several {what} topics ({', '.join(cands)}); choose one with {option}")
    if required:
        raise VtbenchError(f"the bag has no {what} topic ({' or '.join(types)}); topics: "
                           + ", ".join(f"{t} [{ty}]" for t, ty in sorted(topics.items())))
    return None


def import_rosbag(
    bag: str | Path,
    out: str | Path,
    *,
    object_name: str | None,
    tags: str | Path | None = None,
    calibration: str | Path | None = None,
    image_topic: str | None = None,
    hand_topic: str | None = None,
    palm_topic: str | None = None,
    info_topic: str | None = None,
    stamp: str = "bag",
    msg_dirs: Sequence[str | Path] = (),
    contact_threshold: float = 20.0,
    trial_id: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    events: str | Path | None = None,
    object_dir: str | Path | None = None,
) -> Trial:
    """Import a ROS 1/ROS 2 bag into the new trial folder ``out`` (see module docstring);
    ``events``: an optional CSV of grasp events in the trial format; the object is
    ``object_name`` in the registry or the model at ``object_dir`` (:func:`check_object`)."""
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.typesys import Stores, get_typestore

    bag = Path(bag)
    out = Path(out)
    if stamp not in ("bag", "header"):
        raise VtbenchError(f"--stamp must be 'bag' or 'header', got {stamp!r}")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise VtbenchError("refusing to overwrite an existing trial folder; choose a new --out", out)
    contact_threshold = check_contact_threshold(contact_threshold)
    obj = check_object(object_name, object_dir)
    tag_list = load_tag_layout(tags)
    user_events = load_events_file(events)
    calib = load_calibration(calibration) if calibration is not None else None
    paths = _bag_paths(bag)
    rtypes = reflex_types(msg_dirs)
    default_ts = get_typestore(Stores.ROS1_NOETIC if paths[0].suffix == ".bag" else Stores.ROS2_HUMBLE)
    default_ts.register(rtypes)
    try:
        reader = AnyReader(paths, default_typestore=default_ts)
        reader.open()
    except (AnyReaderError, FileNotFoundError, Exception) as e:  # rosbags raises several types
        raise VtbenchError(f"cannot read the bag: {e}", bag) from None
    try:
        missing = {k: v for k, v in rtypes.items() if k not in reader.typestore.fielddefs}
        if missing:
            reader.typestore.register(missing)
        topics = {c.topic: c.msgtype for c in reader.connections}
        img_t = _pick(topics, IMAGE_TYPES, image_topic, "camera image", "--image-topic", True)
        hand_types = tuple(sorted({ty for ty in topics.values() if ty.endswith("/msg/Hand") and "reflex" in ty}
                                  | {"reflex_msgs/msg/Hand"}))
        hand_t = _pick(topics, hand_types, hand_topic, "reflex_msgs/Hand", "--hand-topic", False)
        palm_t = _pick(topics, ("std_msgs/msg/Float32MultiArray",), palm_topic, "palm", "--palm-topic", False, "palm")
        info_t = _pick(topics, (INFO_TYPE,), info_topic, "CameraInfo", "--info-topic", calib is None)
        conns = {t: [c for c in reader.connections if c.topic == t] for t in (img_t, hand_t, palm_t, info_t) if t}

        def at(topic: str, t_ns: int, fn: Callable[..., Any], *args: Any) -> Any:
            """``fn(*args)`` for a message of ``topic``: its problem names the bag, topic and time."""
            try:
                return fn(*args)
            except VtbenchError as e:
                if e.path is not None:
                    raise
                raise VtbenchError(f"{topic} message at t={t_ns} ns: {e.message}", bag) from None
            except Exception as e:  # rosbags' deserializer on a damaged message
                raise VtbenchError(f"{topic} message at t={t_ns} ns cannot be decoded ({type(e).__name__}: {e});"
                                   " the bag is damaged", bag) from None

        def first(topic: str) -> tuple[int, Any]:
            for c, t, raw in reader.messages(connections=conns[topic]):
                return t, at(topic, t, reader.deserialize, raw, c.msgtype)
            raise VtbenchError(f"topic {topic} has no messages", bag)

        assert img_t is not None
        t_img0, img0_msg = first(img_t)
        img0 = at(img_t, t_img0, image_to_bgr, img0_msg, topics[img_t])
        n_img = sum(c.msgcount for c in conns[img_t])
        fps = (n_img - 1) / max((reader.end_time - reader.start_time) / 1e9, 1e-9) if n_img > 1 else 30.0
        if calib is not None:
            cam, cjson = calib
            where: str | Path = Path(str(calibration))
        else:
            assert info_t is not None
            cam, cjson = camera_info_from_msg(first(info_t)[1], where=f"{bag} {info_t}"), {}
            where = f"{bag} {info_t}"
        check_calibration_matches(cam, img0.shape[1], img0.shape[0], where)
        cam = replace(cam, fps=float(round(fps, 3)))
        meta = TrialMeta(
            trial_id=trial_id or out.name, source="import", object=obj, camera=cam,
            hand=HandInfo(contact_threshold=contact_threshold), tags=tag_list,
            extra={"import": {"tool": f"vtbench {__version__} import rosbag", "bag": str(bag), "stamp": stamp,
                              "topics": {"image": img_t, "hand": hand_t, "palm": palm_t, "camera_info": info_t},
                              "calibration": str(calibration) if calibration else "CameraInfo",
                              "events": str(events) if events else None,
                              "calibration_extra": {k: v for k, v in cjson.items() if k not in ("K", "dist", "width", "height", "fps")}}},
        )
        writer = TrialWriter(out, meta, flush_s=5.0)
        palm = np.zeros(N_PALM_SENSORS)
        palm_seen = False
        n_skipped, n_hand_before_palm, done = 0, 0, 0
        total = sum(c.msgcount for cs in conns.values() for c in cs)
        last_hand_t: int | None = None
        last_frame_t: int | None = None
        sel = [c for t in (img_t, hand_t, palm_t) if t for c in conns[t]]
        try:
            for c, t_bag, raw in reader.messages(connections=sel):
                done += 1
                if progress is not None and done % 50 == 0:
                    progress(done, total)
                msg = at(c.topic, t_bag, reader.deserialize, raw, c.msgtype)
                if c.topic == img_t:
                    t = _stamp_ns(msg) if stamp == "header" else None
                    t = int(t_bag) if t is None or t == 0 else t
                    if last_frame_t is not None and t <= last_frame_t:
                        n_skipped += 1
                        continue
                    img = at(c.topic, t_bag, image_to_bgr, msg, c.msgtype)
                    if img.shape != img0.shape:
                        raise VtbenchError(f"image at t={t} ns is {img.shape[1]}x{img.shape[0]}, the first is {img0.shape[1]}x{img0.shape[0]}", bag)
                    writer.add_frame(t, img)
                    last_frame_t = t
                elif c.topic == palm_t:
                    palm, palm_seen = at(c.topic, t_bag, palm_from_msg, msg), True
                else:
                    preshape, prox, dist, p27, c27 = at(c.topic, t_bag, hand_from_msg, msg)
                    if palm_t is not None and not palm_seen:
                        n_hand_before_palm += 1
                    pressure = np.concatenate([p27, palm])
                    contact = np.concatenate([c27, palm > contact_threshold])
                    t = int(t_bag) if last_hand_t is None or t_bag > last_hand_t else last_hand_t + 1
                    writer.add_hand(t, preshape, prox, dist, pressure, contact)
                    last_hand_t = t
            if writer.n_frames == 0:
                raise VtbenchError(f"no frames imported from {img_t}", bag)
            t_all = [x for x in (last_frame_t, last_hand_t) if x is not None]
            t0 = min(int(reader.start_time), *t_all)
            write_events(writer, user_events, t0, max(t_all), events)
            writer.meta.extra["import"].update({
                "frames": writer.n_frames, "hand_samples": writer.n_hand,
                "frames_skipped_nonincreasing": n_skipped, "hand_samples_before_first_palm": n_hand_before_palm,
                "n_sensors": N_SENSORS,
            })
            writer.close()
        except BaseException:
            # a failed import is removed (the bag is still there to import again), so no
            # half-imported folder passes for a complete trial
            writer.close()
            shutil.rmtree(out, ignore_errors=True)
            raise
    except VtbenchError as e:  # a message's or topic's problem: name the bag
        if e.path is not None:
            raise
        raise VtbenchError(e.message, bag) from None
    finally:
        reader.close()
    return load_imported(out, bag)
