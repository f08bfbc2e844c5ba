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
from vtbench.record.camera import CameraMode, FrameSource, open_camera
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


def test_sigkill_mid_recording_loads_and_repairs(tmp_path: Path) -> None:
    video = write_video(tmp_path / "cam.avi", 240)  # 8 s: the recorder is killed before the end
    cal, tags = write_inputs(tmp_path)
    out = tmp_path / "trial"
    port = _free_port()
    sim = HandSim(f"udp://127.0.0.1:{port}", rate=100.0)
    sim.start()
    cmd = [sys.executable, "-m", "vtbench.cli.main", "record", "--camera", str(video), "--hand",
           f"udp://127.0.0.1:{port}", "--calibration", str(cal), "--object", OBJECT, "--tags", str(tags),
           "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:  # wait until data is landing on disk
            p = out / HAND_FILE
            if p.is_file() and p.stat().st_size > 10000:
                break
            assert proc.poll() is None, proc.stderr.read().decode()
            time.sleep(0.05)
        time.sleep(1.2)
        t_kill = time.monotonic_ns()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        sim.finish()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    assert load_meta(out).status == "recording"
    trial = load_trial(out)  # loads as it is
    one_s = 1_000_000_000
    # hand: every sample sent more than 1 s before the kill is there
    got = set(trial.hand.pressure[:, 0].astype(int).tolist())
    due = {s for s, t in sim.sent if t < t_kill - one_s and s >= min(got)}
    assert due and due <= got
    # frames: consecutive video frames up to within 1 s of the kill
    assert trial.frame_t_ns[-1] > t_kill - one_s
    idx = [decode_index(trial.frame(i)) for i in range(trial.n_frames)]
    assert idx == list(range(idx[0], idx[0] + len(idx)))
    assert [e.name for e in trial.events][:1] == ["start"]
    n_frames, n_hand = trial.n_frames, len(trial.hand)

    assert main(["record", "--repair", str(out)]) == 0
    meta = load_meta(out)
    assert meta.status == "complete" and meta.extra.get("repaired") is True
    fixed = load_trial(out)
    assert fixed.n_frames == n_frames and len(fixed.hand) == n_hand
    assert main(["record", "--repair", str(out)]) == 0  # already complete: unchanged
    assert load_trial(out).n_frames == n_frames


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
    # each recorded sample is the source row it replays, in order (looping at the end)
    k = int(np.argmin(np.abs(rows[:, 0] - h.pressure[0, 0])))
    for i in range(len(h)):
        np.testing.assert_allclose(h.pressure[i], rows[(k + i) % 40])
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
