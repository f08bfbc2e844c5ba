"""`vtbench record` with real components: a video file as the camera, a hand bridge over UDP/TCP
on 127.0.0.1, the timed protocol, bad bridge input, SIGKILL + --repair, stalls, disk full."""

from __future__ import annotations

import errno
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from vtbench.cli.main import main
from vtbench.errors import VtbenchError
from vtbench.io.trial import (
    HAND_FILE,
    CameraInfo,
    HandInfo,
    ObjectRef,
    TrialMeta,
    TrialWriter,
    load_meta,
    load_trial,
)
from vtbench.record import recorder as recorder_mod
from vtbench.record.bridge import (
    BadMessage,
    BridgeSender,
    HandBridge,
    hand_message,
    parse_hand_message,
)
from vtbench.record.camera import SPOOL_DIR, CameraMode, FrameSource, open_camera
from vtbench.record.crashtest import StopMeasurement, busy_load, measure_stop
from vtbench.record.live_sim import decode_index as synthetic_index
from vtbench.record.live_sim import read_sent_log
from vtbench.record.protocol import GraspProtocol
from vtbench.record.recorder import Recorder, RecordingFailed, RecordOptions

OBJECT = "cracker_box"
W, H = 640, 480
BITS = 10


def frame_image(k: int) -> np.ndarray:
    """Frame k: a gradient plus k in binary as BITS black/white 48 px squares (survives MJPG)."""
    img = np.zeros((H, W, 3), np.uint8)
    img[:, :, 1] = np.linspace(0, 255, W, dtype=np.uint8)[None, :]
    img[:, :, 2] = (k * 7) % 256
    for b in range(BITS):
        v = 255 if (k >> b) & 1 else 0
        img[400:448, 16 + b * 60: 64 + b * 60] = v
    return img


def decode_index(img: np.ndarray) -> int:
    return sum(1 << b for b in range(BITS) if img[424, 40 + b * 60].mean() > 127)


def write_video(path: Path, n: int, fps: float = 30.0) -> Path:
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (W, H))
    assert vw.isOpened()
    for k in range(n):
        vw.write(frame_image(k))
    vw.release()
    return path


def write_inputs(tmp: Path) -> tuple[Path, Path]:
    cal = tmp / "calib.json"
    cam = CameraInfo(W, H, np.array([[600.0, 0, 319.5], [0, 600.0, 239.5], [0, 0, 1]]), np.zeros(5))
    cal.write_text(json.dumps({**cam.to_json(), "rms_px": 0.31}))
    tags = tmp / "tags.json"
    T = np.eye(4).tolist()
    tags.write_text(json.dumps([{"id": 0, "size_m": 0.04, "mount": "hand", "T_mount_tag": T},
                                {"id": 1, "size_m": 0.03, "mount": "object", "T_mount_tag": T}]))
    return cal, tags


class HandSim(threading.Thread):
    """A bridge on the hand's side: sends seq-numbered samples (pressure[0] = seq) at `rate`
    Hz; after a 'close' command fingers 1-2 touch the object (contacts on), after 'open' off.
    `bad` maps a seq number to raw bytes sent instead of that sample."""

    def __init__(self, url: str, rate: float = 50.0, bad: dict[int, bytes] | None = None) -> None:
        super().__init__(daemon=True)
        self.sender = BridgeSender(url)
        self.rate, self.bad = rate, bad or {}
        self.sent: list[tuple[int, int]] = []  # (seq, monotonic ns) of good samples
        self.stop_ev = threading.Event()

    def run(self) -> None:
        seq = 0
        t0 = time.monotonic()
        while not self.stop_ev.is_set():
            cmds = [c for _, c in self.sender.commands]
            closed = "close" in cmds and "open" not in cmds
            if seq in self.bad:
                self.sender.send_raw(self.bad[seq])
            else:
                p = np.zeros(38)
                p[0] = seq
                c = np.zeros(38, bool)
                if closed:
                    p[3], p[12] = 60.0, 45.0
                    c[3] = c[12] = True
                self.sent.append((seq, time.monotonic_ns()))
                self.sender.send(hand_message([0.1 * closed] * 3, [0.05] * 3, p, c, preshape=0.2, seq=seq))
            seq += 1
            time.sleep(max(0.0, t0 + seq / self.rate - time.monotonic()))

    def finish(self) -> None:
        self.stop_ev.set()
        self.join(2.0)
        self.sender.close()


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


BAD = {
    10: b"{not json\n",
    11: b'{"schema": "vtbench.hand", "v": 1, "finger": [1, 2\n',
    12: b"[1, 2, 3]\n",
    20: json.dumps({**hand_message([0] * 3, [0] * 3, np.zeros(38), np.zeros(38, bool)), "palm_pressure": [0.0] * 10}).encode() + b"\n",
    21: json.dumps(hand_message([0] * 3, [0] * 3, np.zeros(38), np.zeros(38, bool)))
    .replace('"proximal": 0.0', '"proximal": NaN', 1).encode() + b"\n",
    30: json.dumps({**hand_message([0] * 3, [0] * 3, np.zeros(38), np.zeros(38, bool)), "motor": [{"joint_angle": 0}] * 3}).encode() + b"\n",
}
BAD_EXPECT = {"malformed_json": 2, "not_an_object": 1, "wrong_length": 2, "non_finite": 1}


def test_record_video_and_udp_bridge_with_protocol_and_bad_input(tmp_path: Path) -> None:
    n_video = 60  # 2 s at 30 fps
    video = write_video(tmp_path / "cam.avi", n_video)
    cal, tags = write_inputs(tmp_path)
    out = tmp_path / "trial"
    opts = RecordOptions(camera=str(video), hand="udp://127.0.0.1:0", calibration=cal, object_name=OBJECT,
                         out=out, tags=tags, close_after_s=0.5, open_after_s=0.8)
    rec = Recorder(opts)
    sim = HandSim(f"udp://127.0.0.1:{rec.bridge.port}", rate=50.0, bad=BAD)
    sim.start()
    statuses = []
    try:
        result = rec.run(on_status=statuses.append)
    finally:
        sim.finish()
    assert result.ended_by == "end_of_stream" and result.closed
    trial = load_trial(out)
    meta = trial.meta
    assert meta.status == "complete" and meta.source == "record"
    assert meta.extra["camera_mode"]["width"] == W and meta.extra["camera_mode"]["fps"] == pytest.approx(30.0)
    assert meta.extra["calibration"] == {"rms_px": 0.31}
    assert meta.camera.K[0, 0] == 600.0 and [t.id for t in meta.tags] == [0, 1]

    # frames: every video frame, in order, pixel-identical to an independent decode
    assert trial.n_frames + result.dropped_frames == n_video
    idx = [decode_index(trial.frame(i)) for i in range(trial.n_frames)]
    assert idx == sorted(idx) and len(set(idx)) == len(idx)
    cap = cv2.VideoCapture(str(video))
    ref = [cap.read()[1] for _ in range(n_video)]
    for i in (0, trial.n_frames // 2, trial.n_frames - 1):
        assert np.array_equal(trial.frame(i), ref[idx[i]])
    # played at the file's rate on the recorder clock
    assert np.median(np.diff(trial.frame_t_ns)) / 1e6 == pytest.approx(33.3, abs=6.0)

    # hand: every good sample that arrived, none of the bad ones, in order
    h = trial.hand
    seqs = h.pressure[:, 0].astype(int).tolist()
    assert seqs == sorted(seqs) and not set(seqs) & set(BAD)
    b = result.bridge
    for reason, n in BAD_EXPECT.items():
        assert b.bad[reason] == n, (reason, b.bad)
    assert b.n_bad == sum(BAD_EXPECT.values())  # 3 motors count as wrong_length
    assert b.accepted == len(h) and meta.extra["bridge_stats"]["n_bad"] == b.n_bad
    assert any(s.bridge.n_bad > 0 for s in statuses) and max(s.n_hand for s in statuses) > 0
    assert all(seqs[-1] >= k for k in BAD)  # recording went on after the bad input
    # the sender's samples: none lost on loopback except the bad ones
    assert set(range(seqs[0], seqs[-1] + 1)) - set(seqs) <= set(BAD)

    # protocol: events in order, commands delivered, first contact after closing
    names = [e.name for e in trial.events]
    assert names == ["start", "close_command", "first_contact", "open_command", "stop"]
    t = {e.name: e.t_ns for e in trial.events}
    assert (t["close_command"] - t["start"]) / 1e9 == pytest.approx(0.5, abs=0.15)
    assert (t["open_command"] - t["close_command"]) / 1e9 == pytest.approx(0.8, abs=0.15)
    assert [c for _, c in sim.sender.commands] == ["close", "open"]
    i_fc = int(np.searchsorted(h.t_ns, t["first_contact"]))
    assert h.contact[i_fc, 3] and h.contact[i_fc, 12] and not h.contact[:i_fc].any()
    assert (t["first_contact"] - t["close_command"]) / 1e9 < 0.3

    # the recorder never overwrites
    with pytest.raises(VtbenchError, match="overwrite"):
        Recorder(opts)
    assert load_meta(out).status == "complete"


def test_recorded_trial_annotates(tmp_path: Path) -> None:
    """A recording of a video showing a hand tag and an object tag, fronto-parallel at known
    pixels, annotates to the T_wrist_object the pinhole model gives."""
    from vtbench.groundtruth.io import load_groundtruth
    from vtbench.render.tags import tag_image
    f, size_m, ppb = 600.0, 0.04, 10  # black square 8 bits = 80 px -> depth f * size / 80 px = 0.3 m
    pos = {0: (120, 150), 1: (380, 210)}  # top-left pixel of each 100 px tag image
    base = np.full((H, W, 3), 128, np.uint8)
    for tid, (x, y) in pos.items():
        base[y:y + 100, x:x + 100] = tag_image(tid, pixels_per_bit=ppb, bgr=True)
    video = tmp_path / "tags.avi"
    vw = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (W, H))
    for _ in range(20):
        vw.write(base)
    vw.release()
    cal, _ = write_inputs(tmp_path)
    tags = tmp_path / "tags2.json"
    T = np.eye(4).tolist()
    tags.write_text(json.dumps([{"id": 0, "size_m": size_m, "mount": "hand", "T_mount_tag": T},
                                {"id": 1, "size_m": size_m, "mount": "object", "T_mount_tag": T}]))
    rec = Recorder(RecordOptions(camera=str(video), hand="udp://127.0.0.1:0", calibration=cal, object_name=OBJECT,
                                 out=tmp_path / "t", tags=tags))
    sim = HandSim(f"udp://127.0.0.1:{rec.bridge.port}")
    sim.start()
    try:
        rec.run()
    finally:
        sim.finish()
    load_trial(tmp_path / "t")
    # `vtbench annotate` in its own process, as a user runs it (pupil-apriltags' detector has a
    # known intermittent heap corruption, pupil-labs/apriltags#39, seen here when it runs in a
    # process that just ran the recorder's threads)
    run = subprocess.run([sys.executable, "-m", "vtbench.cli.main", "annotate", str(tmp_path / "t")],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    gt = load_groundtruth(tmp_path / "t")
    assert gt.ok.mean() > 0.9
    z = f * size_m / (8 * ppb)
    du, dv = pos[1][0] - pos[0][0], pos[1][1] - pos[0][1]
    expect = np.array([du * z / f, dv * z / f, 0.0])
    t_est = gt.T_wrist_object[gt.ok][:, :3, 3]
    assert np.abs(t_est - expect).max() < 0.003
    R = gt.T_wrist_object[gt.ok][:, :3, :3]
    assert np.abs(R - np.eye(3)).max() < 0.05


QUARTER_S = 0.25  # issue 19: a kill may lose at most this much of each stream


def _check_killed(m: StopMeasurement) -> None:
    """A SIGKILLed recording, repaired: at most QUARTER_S of frames and hand samples lost (tail
    only), every complete frame on disk listed, the stop event and ended_by written."""
    assert m.recorder_exit == -signal.SIGKILL
    assert m.frames_sent > 20 and m.hand_sent > 20
    assert m.frames_lost_s <= QUARTER_S and m.frames_missing_inside == 0, m
    assert m.hand_lost_s <= QUARTER_S, m
    assert m.hand_kept == m.hand_sent - m.hand_lost and m.hand_lost <= QUARTER_S * 40 + 1
    assert m.at_stop["as_is_frames"] >= 1 and m.at_stop["as_is_hand"] >= 1  # it loaded before the repair
    assert m.unlisted_after == 0
    assert m.events[0] == "start" and m.events[-1] == "stop" and m.ended_by == "repair"
    added = m.repair["frames_unlisted_added"] + m.repair["frames_tmp_added"] + m.repair["frames_from_spool"]
    assert m.repair["frames_listed"] + added == m.frames_kept


def test_sigkill_loses_at_most_a_quarter_second_and_repair_lists_everything(tmp_path: Path) -> None:
    """`vtbench record` on the synthetic live camera + hand, SIGKILLed 1.5 s after its start;
    loss measured against what the two sources logged as sent."""
    m = measure_stop(tmp_path, 1.5, signal.SIGKILL)
    _check_killed(m)
    fixed = load_trial(tmp_path / "trial")
    assert fixed.meta.status == "complete" and fixed.meta.extra["repaired"] is True
    assert not (tmp_path / "trial" / SPOOL_DIR).exists()
    assert main(["record", "--repair", str(tmp_path / "trial")]) == 0  # already complete: unchanged
    again = load_trial(tmp_path / "trial")
    assert again.n_frames == fixed.n_frames and [e.name for e in again.events] == [e.name for e in fixed.events]


@pytest.mark.slow
@pytest.mark.parametrize("after_s", [5.0, 6.0, 8.0])
def test_sigkill_at_5_6_8_s(tmp_path: Path, after_s: float) -> None:
    _check_killed(measure_stop(tmp_path, after_s, signal.SIGKILL))


@pytest.mark.slow
def test_sigint_under_load_loses_nothing(tmp_path: Path) -> None:
    """Ctrl-C with 5 busy loops (nice 10) on the cores: every frame the camera delivered and
    every hand message sent before the signal is in the closed trial."""
    with busy_load(5):
        m = measure_stop(tmp_path, 4.0, signal.SIGINT)
    assert m.recorder_exit == 0 and m.ended_by == "interrupt" and not m.repair
    assert m.frames_lost == 0 and m.hand_lost == 0 and m.frames_sent > 30, m
    assert m.events[-1] == "stop" and m.unlisted_after == 0
    assert not (tmp_path / "trial" / SPOOL_DIR).exists()


def _png_with_time(t_ns: int, k: int) -> bytes:
    from vtbench.io.trial import encode_png, png_time_chunk

    png = encode_png(frame_image(k))
    return png[:33] + png_time_chunk(t_ns) + png[33:]


def test_repair_lists_every_complete_frame_and_drops_half_written(tmp_path: Path) -> None:
    """Hand-made leftovers of a killed recorder, each kind once, with known times."""
    from vtbench.io.trial import FRAME_TIMES_FILE, FRAMES_DIR
    from vtbench.record.camera import FrameSpool
    from vtbench.record.repair import png_frame_time, png_is_complete, repair_recording

    meta = TrialMeta(trial_id="k", source="record", object=ObjectRef(OBJECT),
                     camera=CameraInfo(W, H, np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]]), np.zeros(5)),
                     hand=HandInfo(), tags=[])
    root = tmp_path / "t"
    w = TrialWriter(root, meta)
    w.add_event(1000, "start")
    for k in range(4):
        w.add_frame(10_000 + k, frame_image(k))
        w.add_hand(10_003 + 2 * k, 0.0, [0.0] * 3, [0.0] * 3, [float(k)] * 38, [False] * 38)  # same clock
    fdir = root / FRAMES_DIR
    assert png_frame_time((fdir / "000002.png").read_bytes()) == 10_002
    (fdir / "000003.png").write_bytes((fdir / "000003.png").read_bytes()[:5000])  # power loss: listed, torn
    (fdir / "000004.png").write_bytes(_png_with_time(10_004, 4))  # renamed, line never written
    (fdir / ".000005.png.tmp.png").write_bytes(_png_with_time(10_005, 5))  # written, never renamed
    (fdir / ".000006.png.tmp.png").write_bytes(_png_with_time(10_006, 6)[:-7])  # killed mid-write
    spool = FrameSpool(root / "camera" / ".spool")
    spool.put(10_007, frame_image(7))
    spool.put(10_008, frame_image(8))
    p8 = spool.path(10_008)
    p8.write_bytes(p8.read_bytes()[:-100])  # killed mid-write
    spool.put(10_002, frame_image(2))  # written as PNG, its spool copy not yet removed
    with open(root / HAND_FILE, "a") as fh:
        fh.write("10011,0.0,0.1")  # torn line
    with open(root / FRAME_TIMES_FILE, "a") as fh:
        fh.write("4,10004,0000")  # torn line
    # not closed: the "killed" writer leaves status recording
    rep = repair_recording(root)
    t = rep.trial
    assert t.meta.status == "complete" and t.meta.extra["ended_by"] == "repair"
    assert t.frame_t_ns.tolist() == [10_000, 10_001, 10_002, 10_004, 10_005, 10_007]
    assert [decode_index(t.frame(i)) for i in range(t.n_frames)] == [0, 1, 2, 4, 5, 7]
    assert np.array_equal(t.frame(5), frame_image(7))  # the spool frame, losslessly
    assert (rep.frames_listed, rep.frames_unlisted_added, rep.frames_tmp_added, rep.frames_from_spool) == (3, 1, 1, 1)
    assert rep.frames_dropped == 3 and rep.torn_lines == 2  # torn PNG, torn tmp, torn spool file
    assert len(t.hand) == 4 and [e.name for e in t.events] == ["start", "stop"]
    assert t.events[-1].t_ns == 10_009  # the last data time (a hand sample)
    on_disk = sorted(n for n in os.listdir(fdir))
    assert on_disk == sorted(t.frame_files) and all(png_is_complete((fdir / n).read_bytes()) for n in on_disk)
    assert not spool.folder.exists()


def test_png_integrity_check() -> None:
    from vtbench.record.repair import png_is_complete

    png = _png_with_time(5, 1)
    assert png_is_complete(png)
    for cut in (8, 33, len(png) // 2, len(png) - 12, len(png) - 1):
        assert not png_is_complete(png[:cut])
    flipped = bytearray(png)
    flipped[len(png) // 2] ^= 0x40
    assert not png_is_complete(bytes(flipped)) and not png_is_complete(png + b"x")


def test_graceful_stop_writes_every_frame_behind_slow_encoders(tmp_path: Path) -> None:
    """One encoder at PNG level 6 cannot keep up with 30 fps: frames wait in the spool; a stop
    request still writes every frame the camera delivered."""
    cal, tags = write_inputs(tmp_path)
    log = tmp_path / "sent.csv"
    rec = Recorder(RecordOptions(camera=f"synthetic://640x480@30?log={log}", hand="udp://127.0.0.1:0",
                                 calibration=cal, object_name=OBJECT, out=tmp_path / "t", tags=tags,
                                 png_level=6, encode_threads=1))
    statuses: list = []
    threading.Timer(0.6, rec.stop.set).start()
    result = rec.run(on_status=statuses.append, status_period_s=0.1)
    idx, t_sent = read_sent_log(log)
    trial = load_trial(tmp_path / "t")
    assert result.ended_by == "interrupt" and max(s.backlog for s in statuses) > 5
    assert np.array_equal(trial.frame_t_ns, t_sent) and len(t_sent) > 10
    assert [synthetic_index(trial.frame(i)) for i in (0, trial.n_frames - 1)] == [idx[0], idx[-1]]
    assert not (tmp_path / "t" / SPOOL_DIR).exists()


def test_tcp_bridge_bad_lines_and_image_folder(tmp_path: Path) -> None:
    folder = tmp_path / "imgs"
    folder.mkdir()
    for k in range(24):
        cv2.imwrite(str(folder / f"f{k}.png"), frame_image(k))
    cal, tags = write_inputs(tmp_path)
    rec = Recorder(RecordOptions(camera=str(folder), hand="tcp://127.0.0.1:0", calibration=cal, object_name=OBJECT,
                                 out=tmp_path / "t", tags=tags, fps=30.0))
    sim = HandSim(f"tcp://127.0.0.1:{rec.bridge.port}", rate=60.0, bad={5: b"{oops\n", 6: b'{"finger": []}\n'})
    sim.start()
    try:
        result = rec.run()
    finally:
        sim.finish()
    trial = load_trial(tmp_path / "t")
    assert [decode_index(trial.frame(i)) for i in range(trial.n_frames)] == list(range(24))  # PNG: exact
    assert np.array_equal(trial.frame(3), frame_image(3))
    assert result.bridge.bad["malformed_json"] == 1 and result.bridge.bad["wrong_length"] == 1
    assert len(trial.hand) > 10 and result.ended_by == "end_of_stream"


def test_parse_hand_message_reasons() -> None:
    good = hand_message([0.1, 0.2, 0.3], [0.0] * 3, np.arange(38.0), np.arange(38) % 2 == 0, preshape=0.5, seq=3)
    s = parse_hand_message(json.dumps(good), 123)
    assert s.recv_ns == 123 and s.seq == 3 and s.preshape == 0.5
    np.testing.assert_array_equal(s.pressure, np.arange(38.0))
    np.testing.assert_array_equal(s.contact, np.arange(38) % 2 == 0)
    # palm contact from the threshold when the sender gives none
    d = dict(good)
    del d["palm_contact"]
    np.testing.assert_array_equal(parse_hand_message(json.dumps(d), 0, 30.0).contact[27:], np.arange(27, 38) > 30)
    cases = {
        "malformed_json": "{",
        "not_an_object": "3",
        "wrong_schema": json.dumps({**good, "v": 2}),
        "missing_field": json.dumps({k: v for k, v in good.items() if k != "palm_pressure"}),
        "wrong_length": json.dumps({**good, "finger": good["finger"][:2]}),
        "bad_type": json.dumps({**good, "palm_pressure": ["x"] * 11}),
        "non_finite": json.dumps({**good, "preshape": float("inf")}),
    }
    for reason, line in cases.items():
        with pytest.raises(BadMessage) as e:
            parse_hand_message(line, 0)
        assert e.value.reason == reason


def test_protocol_timing_and_keys() -> None:
    p = GraspProtocol(close_after_s=10.0, open_after_s=5.0)
    s = 0
    assert p.tick(int(9.9e9), s) == [] and p.tick(int(10.0e9), s) == ["close"]
    assert not p.on_hand(int(9.95e9), np.ones(38, bool))  # before the close command
    assert p.on_hand(int(10.2e9), np.ones(38, bool)) and not p.on_hand(int(10.3e9), np.ones(38, bool))
    assert p.tick(int(14.9e9), s) == [] and p.tick(int(15.0e9), s) == ["open"] and p.tick(int(99e9), s) == []
    k = GraspProtocol(keys=True)
    assert k.tick(1, 0) == []
    k.key()
    assert k.tick(2, 0) == ["close"]
    k.key()
    assert k.tick(3, 0) == ["open"]
    with pytest.raises(VtbenchError):
        GraspProtocol(open_after_s=3.0)


class _StallingSource(FrameSource):
    def __init__(self, n: int) -> None:
        self.mode = CameraMode(kind="device", source="fake", width=W, height=H, fps=30.0)
        self.n, self.i = n, 0
        self.closed = threading.Event()

    def read(self):  # noqa: ANN201
        if self.i >= self.n:
            self.closed.wait(30)  # a camera that stops delivering
            return None
        self.i += 1
        time.sleep(1 / 30)
        return time.monotonic_ns(), frame_image(self.i - 1)

    def close(self) -> None:
        self.closed.set()


def test_stalled_camera_and_disk_full_are_reported(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    cal, tags = write_inputs(tmp_path)
    monkeypatch.setattr(recorder_mod, "open_camera", lambda *a, **k: _StallingSource(5))
    opts = RecordOptions(camera="0", hand="udp://127.0.0.1:0", calibration=cal, object_name=OBJECT,
                         out=tmp_path / "stall", tags=tags, stall_warn_s=0.2, stall_abort_s=0.6)
    result = Recorder(opts).run()
    assert result.ended_by == "camera_stalled" and result.n_frames == 5
    assert any("no frame" in w for w in result.warnings)
    meta = load_meta(tmp_path / "stall")
    assert meta.status == "complete" and meta.extra["ended_by"] == "camera_stalled"

    real_add = TrialWriter.add_frame_png

    def add_frame(self, t_ns, png):  # noqa: ANN001, ANN202
        if self.n_frames >= 3:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_add(self, t_ns, png)

    monkeypatch.setattr(recorder_mod, "open_camera", lambda *a, **k: _StallingSource(100))
    monkeypatch.setattr(TrialWriter, "add_frame_png", add_frame)
    with pytest.raises(RecordingFailed, match="disk full after 3 frames") as e:
        Recorder(RecordOptions(camera="0", hand="udp://127.0.0.1:0", calibration=cal, object_name=OBJECT,
                               out=tmp_path / "full", tags=tags)).run()
    assert e.value.result.ended_by == "disk_full"
    assert load_trial(tmp_path / "full").n_frames == 3

    # the hand path (written in the bridge's thread) reports a full disk the same way
    monkeypatch.setattr(TrialWriter, "add_frame_png", real_add)
    real_hand = TrialWriter.add_hand

    def add_hand(self, *a):  # noqa: ANN001, ANN002, ANN202
        if self.n_hand >= 3:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_hand(self, *a)

    monkeypatch.setattr(TrialWriter, "add_hand", add_hand)
    rec = Recorder(RecordOptions(camera="0", hand="udp://127.0.0.1:0", calibration=cal, object_name=OBJECT,
                                 out=tmp_path / "full_hand", tags=tags))
    sim = HandSim(f"udp://127.0.0.1:{rec.bridge.port}", rate=100.0)
    sim.start()
    try:
        with pytest.raises(RecordingFailed, match="disk full") as e:
            rec.run()
    finally:
        sim.finish()
    assert e.value.result.ended_by == "disk_full" and e.value.result.n_hand == 3
    assert len((tmp_path / "full_hand" / HAND_FILE).read_text().splitlines()) == 1 + 3


def test_bad_recorder_inputs(tmp_path: Path) -> None:
    cal, tags = write_inputs(tmp_path)
    video = write_video(tmp_path / "v.avi", 3)
    base = dict(camera=str(video), hand="udp://127.0.0.1:0", calibration=cal, object_name=OBJECT, tags=tags)
    with pytest.raises(VtbenchError, match="unknown object"):
        Recorder(RecordOptions(**{**base, "object_name": "nope"}, out=tmp_path / "a"))
    small = tmp_path / "small.json"
    small.write_text(json.dumps({"width": 320, "height": 240, "K": [[300, 0, 160], [0, 300, 120], [0, 0, 1]], "dist": [0] * 5}))
    with pytest.raises(VtbenchError, match="calibration is for 320x240"):
        Recorder(RecordOptions(**{**base, "calibration": small}, out=tmp_path / "b"))
    with pytest.raises(VtbenchError, match="udp://"):
        Recorder(RecordOptions(**{**base, "hand": "127.0.0.1:5000"}, out=tmp_path / "c"))
    with pytest.raises(VtbenchError, match="not found"):
        Recorder(RecordOptions(**{**base, "camera": str(tmp_path / "missing.avi")}, out=tmp_path / "d"))
    assert not any((tmp_path / x).exists() for x in "abcd")
    # a truncated video: clear error (nothing decodable) or a shorter stream, never a crash
    data = video.read_bytes()
    trunc = tmp_path / "trunc.avi"
    trunc.write_bytes(data[: len(data) // 2])
    try:
        src = open_camera(trunc, realtime=False)
    except VtbenchError:
        pass
    else:
        frames = []
        while (got := src.read()) is not None:
            frames.append(got)
        assert len(frames) <= 3
    junk = tmp_path / "junk.avi"
    junk.write_bytes(b"\x00" * 1000)
    with pytest.raises(VtbenchError, match="cannot open|no decodable"):
        open_camera(junk)
    # CLI: missing options -> one line, status 2
    assert main(["record", "--camera", str(video)]) == 2


def test_replay_live_sim_as_hand_source(tmp_path: Path) -> None:
    """The synthetic rig run live: a trial's hand stream replayed over UDP into the recorder."""
    src = tmp_path / "sim_trial"
    meta = TrialMeta(trial_id="sim", source="sim", object=ObjectRef(OBJECT),
                     camera=CameraInfo(W, H, np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]]), np.zeros(5)),
                     hand=HandInfo(), tags=[])
    rng = np.random.default_rng(0)
    rows = rng.normal(0, 20, (40, 38))
    with TrialWriter(src, meta) as w:
        w.add_frame(0, frame_image(0))
        for i in range(40):
            w.add_hand(i * 25_000_000, 0.1, [0.01 * i] * 3, [0.0] * 3, rows[i], rows[i] > 20)
    folder = tmp_path / "imgs"
    folder.mkdir()
    for k in range(30):
        cv2.imwrite(str(folder / f"{k:03d}.png"), frame_image(k))
    cal, tags = write_inputs(tmp_path)
    result = Recorder(RecordOptions(camera=str(folder), hand=f"replay://{src}", calibration=cal, object_name=OBJECT,
                                    out=tmp_path / "rec", tags=tags)).run()
    trial = load_trial(tmp_path / "rec")
    h = trial.hand
    assert len(h) >= 20 and result.bridge.n_bad == 0
    # each recorded sample is a source row it replays, in order (looping at the end); a UDP
    # datagram dropped on a loaded machine shows as a step of more than one row, and the
    # bridge counts exactly those steps as sequence gaps
    src_row = [int(np.argmin(np.abs(rows - p).sum(axis=1))) for p in h.pressure]
    for i, r in enumerate(src_row):
        np.testing.assert_allclose(h.pressure[i], rows[r])
    steps = np.diff(src_row) % 40
    assert np.all(steps >= 1)
    assert int(np.sum(steps - 1)) <= result.bridge.seq_gaps + result.bridge.overflow
    # at the recorded rate (40 Hz) on the recorder clock
    assert np.median(np.diff(h.t_ns)) / 1e6 == pytest.approx(25.0, abs=6.0)


def test_bridge_counts_seq_gaps_and_commands_without_peer() -> None:
    with HandBridge("udp://127.0.0.1:0") as br:
        assert br.send_command("close") is False and br.snapshot().commands_unsent == 1
        with BridgeSender(f"udp://127.0.0.1:{br.port}") as s:
            for seq in (0, 1, 5):
                s.send(hand_message([0] * 3, [0] * 3, np.zeros(38), np.zeros(38, bool), seq=seq))
            deadline = time.monotonic() + 5
            while br.snapshot().accepted < 3 and time.monotonic() < deadline:
                time.sleep(0.01)
            assert br.snapshot().seq_gaps == 3
            assert br.send_command("open") is True
            while not s.commands and time.monotonic() < deadline:
                time.sleep(0.01)
            assert [c for _, c in s.commands] == ["open"]


def test_stop_request_finishes_the_trial_cleanly(tmp_path: Path) -> None:
    """SIGTERM in the CLI sets `stop` (Ctrl-C raises KeyboardInterrupt in the same loop)."""
    folder = tmp_path / "imgs"
    folder.mkdir()
    for k in range(30):
        cv2.imwrite(str(folder / f"{k:03d}.png"), frame_image(k))
    cal, tags = write_inputs(tmp_path)
    rec = Recorder(RecordOptions(camera=str(folder), hand="udp://127.0.0.1:0", calibration=cal, object_name=OBJECT,
                                 out=tmp_path / "t", tags=tags))
    threading.Timer(0.4, rec.stop.set).start()
    result = rec.run()
    assert result.ended_by == "interrupt" and result.closed
    trial = load_trial(tmp_path / "t")
    assert 3 < trial.n_frames < 30 and trial.meta.extra["ended_by"] == "interrupt"
    assert [decode_index(trial.frame(i)) for i in range(trial.n_frames)] == list(range(trial.n_frames))
    assert [e.name for e in trial.events] == ["start", "stop"]
