"""The synthetic rig "run live": replay a trial folder's hand stream over the bridge.

``HandReplay(trial, "udp://127.0.0.1:5005")`` sends the trial's ``hand/hand.csv`` (e.g. one
written by ``vtbench sim``) as schema-v1 bridge messages at the recorded rate, so the recorder
can be tried without hardware: ``vtbench record --camera TRIAL/camera/frames --hand
replay://TRIAL ...``. Commands the recorder sends back are collected in ``commands`` (the
replayed data does not change with them: it is a recording).

``SyntheticCamera`` (``--camera synthetic://640x480@30?log=FILE``) and ``SyntheticHand`` are
live sources that log what they sent, for measuring what a recorder keeps when it is killed
(:mod:`vtbench.record.crashtest`).
"""

from __future__ import annotations

import os
import re
import threading
import time
from pathlib import Path
from urllib.parse import parse_qs

import numpy as np
from numpy.typing import NDArray

from vtbench.errors import VtbenchError
from vtbench.io.trial import HAND_FILE, N_SENSORS, HandStream, load_hand, load_meta
from vtbench.record.bridge import BridgeSender, hand_message
from vtbench.record.camera import CameraMode, FrameSource
from vtbench.sim.camera import add_noise


def load_replay_stream(trial_dir: str | Path) -> HandStream:
    """The hand stream of a trial folder (a partial one being written is read up to its last
    complete line)."""
    root = Path(trial_dir)
    partial = True
    try:
        partial = load_meta(root).status == "recording"
    except VtbenchError:
        pass
    hand = load_hand(root / HAND_FILE, allow_partial_tail=partial)
    if len(hand) < 2:
        raise VtbenchError("the trial has fewer than 2 hand samples to replay", root / HAND_FILE)
    return hand


class HandReplay:
    """Replay ``hand`` (or the hand stream of ``trial_dir``) to ``url`` in a thread.

    ``speed`` scales the rate (1 = real time); ``loop`` restarts at the end. ``sent`` counts
    the messages sent; ``finished`` is set when a non-looping replay ends.
    """

    def __init__(self, source: str | Path | HandStream, url: str, *, speed: float = 1.0, loop: bool = False) -> None:
        self.hand = source if isinstance(source, HandStream) else load_replay_stream(source)
        if not speed > 0:
            raise VtbenchError(f"replay speed must be > 0, got {speed}")
        self.url = url
        self.speed = speed
        self.loop = loop
        self.sent = 0
        self.finished = threading.Event()
        self._stop = threading.Event()
        self._sender = BridgeSender(url)
        self._thread = threading.Thread(target=self._run, name="hand-replay", daemon=True)

    @property
    def commands(self) -> list[tuple[int, str]]:
        return self._sender.commands

    def start(self) -> HandReplay:
        self._thread.start()
        return self

    def _run(self) -> None:
        h = self.hand
        t_rel = (h.t_ns - h.t_ns[0]) / self.speed
        seq = 0
        try:
            while not self._stop.is_set():
                t0 = time.monotonic_ns()
                for i in range(len(h)):
                    wait = t0 + t_rel[i] - time.monotonic_ns()
                    if wait > 0 and self._stop.wait(wait / 1e9):
                        return
                    self._sender.send(hand_message(h.proximal[i], h.distal[i], h.pressure[i], h.contact[i],
                                                   preshape=float(h.preshape[i]), seq=seq))
                    seq += 1
                    self.sent += 1
                if not self.loop:
                    return
                # one nominal period between the end and the restart
                if self._stop.wait(float(t_rel[-1] / max(len(h) - 1, 1)) / 1e9):
                    return
        finally:
            self.finished.set()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._sender.close()

    def __enter__(self) -> HandReplay:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


# --------------------------------------------------------------------------------------------
# rig-free live sources that log what they sent (crash-safety measurements, tests)
# --------------------------------------------------------------------------------------------

INDEX_BITS = 20  # frame index in binary, bottom row of a synthetic frame
_BIT_PX = 16


class _SentLog:
    """``index,t_ns`` lines appended with one ``os.write`` each on an ``O_APPEND`` file: a line
    is in the kernel when the call returns, so it survives a SIGKILL of the writing process."""

    def __init__(self, path: str | Path | None) -> None:
        self.fd = None
        if path is not None:
            self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
            if os.fstat(self.fd).st_size == 0:
                os.write(self.fd, b"index,t_ns\n")

    def add(self, index: int, t_ns: int) -> None:
        if self.fd is not None:
            os.write(self.fd, f"{index},{t_ns}\n".encode())

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


def read_sent_log(path: str | Path) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """(index, t_ns) arrays of a sent log (a torn last line is dropped)."""
    lines = Path(path).read_text().split("\n")[1:-1]  # header; the text after the last newline
    a = np.array([[int(v) for v in ln.split(",")] for ln in lines], dtype=np.int64).reshape(-1, 2)
    return a[:, 0], a[:, 1]


def encode_index(img: NDArray[np.uint8], index: int) -> None:
    """Write ``index`` into the bottom 16 px of ``img`` (in place) as INDEX_BITS black/white
    16 px squares."""
    h = img.shape[0]
    for b in range(INDEX_BITS):
        img[h - _BIT_PX:h, b * _BIT_PX:(b + 1) * _BIT_PX] = 255 if (index >> b) & 1 else 0


def decode_index(img: NDArray[np.uint8]) -> int:
    """The index :func:`encode_index` wrote (read at the square centres)."""
    y = img.shape[0] - _BIT_PX // 2
    return sum(1 << b for b in range(INDEX_BITS) if img[y, b * _BIT_PX + _BIT_PX // 2].mean() > 127)


class SyntheticCamera(FrameSource):
    """A live camera without hardware: ``synthetic://640x480@30?seed=0&log=sent.csv``.

    Frames come at ``fps`` on the monotonic clock (paced like a device: a late read is a
    dropped frame, not a delayed one); each is a smooth scene with the simulated camera's
    sensor noise (read noise 2 grey levels, shot noise 0.02 I: the defaults of
    :class:`vtbench.sim.scenario` cameras, via :func:`vtbench.sim.camera.add_noise`), so a PNG
    of it costs what a real camera frame costs, and carries its frame index in binary along the
    bottom edge (:func:`decode_index`). With ``log`` every delivered frame's ``index,t_ns`` is
    appended to that file the moment it is delivered (:class:`_SentLog`), so what the camera
    sent is known even if the recorder is killed. 16 noisy frames are drawn once (seeded) and
    reused in turn, so the source itself costs little CPU.
    """

    def __init__(self, width: int = 640, height: int = 480, fps: float = 30.0, *, seed: int = 0,
                 log: str | Path | None = None, read_noise: float = 2.0, shot_noise: float = 0.02,
                 n_bank: int = 16) -> None:
        if not (width >= INDEX_BITS * _BIT_PX and height >= 2 * _BIT_PX and fps > 0):
            raise VtbenchError(f"synthetic camera needs width >= {INDEX_BITS * _BIT_PX}, height >= {2 * _BIT_PX},"
                               f" fps > 0; got {width}x{height}@{fps}")
        rng = np.random.default_rng(seed)
        y, x = np.mgrid[0:height, 0:width].astype(np.float32)
        scene = np.stack([60 + 120 * x / width, 40 + 150 * y / height, 90 + 60 * np.sin(x / 37.0) * np.cos(y / 23.0)], -1)
        self.bank = [add_noise(scene, read_noise, shot_noise, rng) for _ in range(n_bank)]
        self.mode = CameraMode(kind="synthetic", source=f"synthetic://{width}x{height}@{fps:g}?seed={seed}",
                               width=width, height=height, fps=float(fps))
        self._period_ns = int(round(1e9 / fps))
        self._t0: int | None = None
        self._i = 0
        self._log = _SentLog(log)

    @classmethod
    def from_url(cls, url: str) -> SyntheticCamera:
        m = re.fullmatch(r"synthetic://(?:(\d+)x(\d+))?(?:@([0-9.]+))?/?(?:\?(.*))?", url)
        if m is None:
            raise VtbenchError("synthetic camera URL must look like synthetic://640x480@30?seed=0&log=FILE", url)
        q = parse_qs(m.group(4) or "")
        try:
            seed = int(q.get("seed", ["0"])[0])
        except ValueError:
            raise VtbenchError("synthetic camera seed must be an integer", url) from None
        return cls(int(m.group(1) or 640), int(m.group(2) or 480), float(m.group(3) or 30.0), seed=seed,
                   log=q.get("log", [None])[0])

    def read(self) -> tuple[int, NDArray[np.uint8]] | None:
        now = time.monotonic_ns()
        if self._t0 is None:
            self._t0 = now
        due = self._t0 + self._i * self._period_ns
        if due > now:
            time.sleep((due - now) / 1e9)
        else:  # late: the frames whose time has passed were never exposed
            self._i = max(self._i, (now - self._t0) // self._period_ns)
        img = self.bank[self._i % len(self.bank)].copy()
        encode_index(img, self._i)
        t = time.monotonic_ns()
        self._log.add(self._i, t)
        self._i += 1
        return t, img

    def close(self) -> None:
        self._log.close()


class SyntheticHand:
    """A hand bridge without hardware: sends schema-v1 messages at ``rate_hz`` (40 Hz, the
    ReFlex firmware's 25 ms poll) to ``url`` from a thread. Pressures are whole numbers, as
    TakkTile raw counts are (at rest -5..+1, as in the ReFlex driver's example recording); the
    first sensor (``p_f1_0``) carries ``seq % 1024`` (the 10-bit ADC range) so that a recorded
    row names the message it came from (:func:`hand_seq`). With ``log`` each sent message's
    ``seq,t_ns`` is appended the moment it is sent (:class:`_SentLog`)."""

    def __init__(self, url: str, *, rate_hz: float = 40.0, seed: int = 0, log: str | Path | None = None) -> None:
        self.url, self.rate_hz = url, rate_hz
        rng = np.random.default_rng(seed)
        self.rest = rng.integers(-5, 2, N_SENSORS)
        self.sent = 0
        self._log = _SentLog(log)
        self._sender = BridgeSender(url)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="synthetic-hand", daemon=True)

    def start(self) -> SyntheticHand:
        self._thread.start()
        return self

    def _run(self) -> None:
        t0 = time.monotonic_ns()
        period = 1e9 / self.rate_hz
        seq = 0
        while not self._stop.is_set():
            p = self.rest.copy()
            p[0] = seq % 1024
            self._sender.send(hand_message([0.0] * 3, [0.0] * 3, p, np.zeros(N_SENSORS, bool), seq=seq))
            self._log.add(seq, time.monotonic_ns())
            seq += 1
            self.sent = seq
            wait = t0 + seq * period - time.monotonic_ns()
            if wait > 0:
                self._stop.wait(wait / 1e9)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._sender.close()
        self._log.close()


def hand_seq(pressure_f1_0: NDArray[np.float64]) -> NDArray[np.int64]:
    """The ``seq`` numbers of recorded :class:`SyntheticHand` rows from their ``p_f1_0``
    column (``seq % 1024``, unwrapped in order)."""
    r = np.asarray(pressure_f1_0).astype(np.int64) % 1024
    step = np.diff(r, prepend=r[:1]) % 1024 if len(r) else r
    step[:1] = r[:1]
    return np.cumsum(step)
