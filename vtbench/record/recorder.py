"""The recording loop: camera + hand bridge -> a raw trial folder, crash-safe.

One clock: every frame and hand sample is stamped with ``time.monotonic_ns()`` when it
arrives (camera: right after the grab; hand: when the datagram/line is read). Data is
written as it arrives through :class:`vtbench.io.trial.TrialWriter`: every CSV line with one
``os.write`` (in the kernel at once: a kill loses none), fsynced every ``flush_s`` seconds
(power loss). Frames go first to a raw spool (:class:`vtbench.record.camera.FrameSpool`, a
fraction of a millisecond), then through the PNG encoders in their own thread
(:class:`_FrameWriter`), so the hand path never waits for them and a kill loses no grabbed
frame. Ctrl-C / SIGTERM (the CLI sets ``stop``), the end of a file source, ``duration_s``, a
stalled camera and a full disk all end the trial cleanly: every frame grabbed is written,
the stop event, the metadata records why the recording ended and is marked complete. After
``kill -9`` or a power loss the folder still loads (status ``recording``) and
``vtbench record --repair`` (:mod:`vtbench.record.repair`) closes it.
"""

from __future__ import annotations

import errno
import math
import queue
import shutil
import threading
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from vtbench import __version__
from vtbench.errors import VtbenchError
from vtbench.io.trial import HandInfo, TrialMeta, TrialWriter, encode_png
from vtbench.record.bridge import BRIDGE_VERSION, HAND_SCHEMA, BridgeStats, HandBridge, HandSample
from vtbench.record.camera import SPOOL_DIR, CameraThread, FrameSpool, open_camera
from vtbench.record.inputs import (
    check_calibration_matches,
    check_contact_threshold,
    check_object,
    check_rate,
    load_calibration,
    load_tag_layout,
)
from vtbench.record.live_sim import HandReplay, load_replay_stream
from vtbench.record.protocol import GraspProtocol
from vtbench.record.repair import RepairReport, repair_recording

END_REASONS = ("duration", "end_of_stream", "interrupt", "camera_stalled", "camera_error", "disk_full", "write_error")


@dataclass
class RecordOptions:
    """Everything ``vtbench record`` needs. ``hand`` is ``udp://HOST:PORT``,
    ``tcp://HOST:PORT`` or ``replay://TRIAL_DIR`` (the synthetic rig's hand stream replayed
    over a loopback UDP bridge)."""

    camera: str
    hand: str
    calibration: Path
    object_name: str  # a registry name ("" with object_dir: named by the model folder)
    out: Path
    tags: Path | None = None
    object_dir: Path | None = None  # a model folder or mesh file instead of a registry name
    close_after_s: float | None = None
    open_after_s: float | None = None
    duration_s: float | None = None
    keys: bool = False
    width: int = 640
    height: int = 480
    fps: float = 30.0
    contact_threshold: float = 20.0
    hand_rate_hz: float = 40.0
    stall_warn_s: float = 1.0
    stall_abort_s: float = 5.0
    flush_s: float = 0.5  # fsync period of the CSVs (power loss; a kill loses no written line)
    realtime: bool = True  # play video files/folders at their frame rate
    encode_threads: int = 2  # PNG encoders (a noisy 640x480 frame costs ~45 ms of CPU at level 1)
    png_level: int = 1
    trial_id: str | None = None


@dataclass
class RecordStatus:
    """A snapshot for the live status display."""

    elapsed_s: float
    n_frames: int
    n_hand: int
    frame_hz: float
    hand_hz: float
    n_contacts: int
    dropped_frames: int
    bridge: BridgeStats
    protocol_state: str
    camera_stalled_s: float
    warnings: list[str] = field(default_factory=list)
    backlog: int = 0  # frames grabbed, not yet written as PNG (waiting in the spool)


@dataclass
class RecordResult:
    trial: Path
    ended_by: str
    n_frames: int
    n_hand: int
    duration_s: float
    frame_hz: float
    hand_hz: float
    dropped_frames: int
    bridge: BridgeStats
    events: list[tuple[int, str]]
    warnings: list[str]
    closed: bool  # metadata marked complete (False only if even closing failed, e.g. disk full)


class _Rate:
    """Rate over the last ``window_s`` seconds."""

    def __init__(self, window_s: float = 2.0) -> None:
        self.t: deque[int] = deque()
        self.window = int(window_s * 1e9)

    def add(self, t_ns: int) -> None:
        self.t.append(t_ns)

    def hz(self, now: int) -> float:
        while self.t and self.t[0] < now - self.window:
            self.t.popleft()
        if len(self.t) < 2:
            return 0.0
        return (len(self.t) - 1) / max((self.t[-1] - self.t[0]) / 1e9, 1e-9)


def _is_disk_full(e: BaseException) -> bool:
    if isinstance(e, OSError) and e.errno in (errno.ENOSPC, errno.EDQUOT):
        return True
    return isinstance(e, VtbenchError) and "disk full" in str(e)


def _as_write_error(e: BaseException, where: Path) -> OSError | VtbenchError:
    """An exception of a writing thread as what the loop handles (OSError / VtbenchError)."""
    return e if isinstance(e, (OSError, VtbenchError)) else VtbenchError(f"writing failed: {e!r}", where)


class Recorder:
    """Prepare everything (inputs checked, camera opened, bridge bound) in the constructor,
    before any file is created; :meth:`run` records. ``protocol.key()`` may be called from
    another thread (key presses); setting ``stop`` ends the recording cleanly."""

    def __init__(self, opts: RecordOptions) -> None:
        self.opts = opts
        out = Path(opts.out)
        if out.exists() and (not out.is_dir() or any(out.iterdir())):
            raise VtbenchError("refusing to overwrite an existing trial folder; choose a new --out", out)
        if not 0 <= opts.png_level <= 9 or opts.encode_threads < 1:
            raise VtbenchError(f"--png-level must be 0-9 and --encoders >= 1, got {opts.png_level}, {opts.encode_threads}")
        for name in ("duration_s", "stall_abort_s", "stall_warn_s", "flush_s"):
            v = getattr(opts, name)
            if v is not None and not v > 0:
                raise VtbenchError(f"{name} must be > 0, got {v}")
        check_rate(opts.fps)
        if opts.width <= 0 or opts.height <= 0:
            raise VtbenchError(f"--width and --height must be > 0 pixels, got {opts.width}x{opts.height}")
        check_contact_threshold(opts.contact_threshold)
        self.protocol = GraspProtocol(opts.close_after_s, opts.open_after_s, keys=opts.keys)
        self.stop = threading.Event()
        self.object_ref = check_object(opts.object_name or None, opts.object_dir)
        self.calib, self.calib_json = load_calibration(opts.calibration)
        self.tags = load_tag_layout(opts.tags)
        self._replay = None
        self.source = open_camera(opts.camera, width=opts.width, height=opts.height, fps=opts.fps,
                                  realtime=opts.realtime)
        try:
            m = self.source.mode
            check_calibration_matches(self.calib, m.width, m.height, opts.calibration)
            if opts.hand.startswith("replay://"):
                stream = load_replay_stream(opts.hand[len("replay://"):])
                self.bridge = HandBridge("udp://127.0.0.1:0", contact_threshold=opts.contact_threshold)
                self._replay = HandReplay(stream, f"udp://127.0.0.1:{self.bridge.port}", loop=True)
            else:
                self.bridge = HandBridge(opts.hand, contact_threshold=opts.contact_threshold)
        except BaseException:
            self.source.close()
            raise

    def _meta(self) -> TrialMeta:
        o, m = self.opts, self.source.mode
        cam = replace(self.calib, fps=float(m.fps))
        extra: dict[str, Any] = {
            "recorder": {"vtbench": __version__, "clock": "time.monotonic_ns"},
            "camera_mode": m.to_json(),
            "calibration": {k: v for k, v in self.calib_json.items() if k not in ("K", "dist", "width", "height", "fps")},
            "calibration_file": str(o.calibration),
            "bridge": {"url": o.hand, "schema": HAND_SCHEMA, "version": BRIDGE_VERSION},
            "protocol": {"close_after_s": o.close_after_s, "open_after_s": o.open_after_s, "keys": o.keys},
        }
        return TrialMeta(
            trial_id=o.trial_id or Path(o.out).name, source="record", object=self.object_ref, camera=cam,
            hand=HandInfo(contact_threshold=o.contact_threshold, rate_hz=o.hand_rate_hz), tags=self.tags, extra=extra,
        )

    def run(self, on_status: Callable[[RecordStatus], None] | None = None, status_period_s: float = 0.25) -> RecordResult:
        o = self.opts
        # fsync on the loop's timer (below), never in the threads writing hand samples and frames
        writer = TrialWriter(o.out, self._meta(), flush_s=math.inf)
        spool = FrameSpool(Path(o.out) / SPOOL_DIR)
        cam = CameraThread(self.source, spool=spool)
        events: list[tuple[int, str]] = []
        warnings: list[str] = []
        last_event_t = [0]

        def event(t_ns: int, name: str) -> None:
            t = max(int(t_ns), last_event_t[0])  # events.csv must stay in time order
            writer.add_event(t, name)
            last_event_t[0] = t
            events.append((t, name))

        fr, hr = _Rate(), _Rate()
        last_hand_t = 0
        n_contacts = 0
        ended_by = "interrupt"
        error: BaseException | None = None
        start = time.monotonic_ns()
        last_flush = start
        last_status = 0
        stall_warned = False
        backlog_warned = False

        hand_lock = threading.Lock()
        hand_written: queue.Queue[tuple[int, np.ndarray]] = queue.Queue()
        hand_error: list[BaseException] = []

        def on_sample(s: HandSample) -> None:
            """In the bridge's receiving thread: the sample is written the moment it is parsed."""
            nonlocal last_hand_t
            with hand_lock:
                if hand_error:
                    return
                t = max(s.recv_ns, last_hand_t + 1)
                try:
                    writer.add_hand(t, s.preshape, s.proximal, s.distal, s.pressure, s.contact)
                except BaseException as e:  # reported by the loop
                    hand_error.append(e)
                    return
                last_hand_t = t
            hand_written.put((t, s.contact))

        def book_hand(timeout: float = 0.0) -> None:
            """In the loop: rates, contacts and the first-contact event of the written samples."""
            nonlocal n_contacts
            while True:
                try:
                    t, contact = hand_written.get(timeout=timeout) if timeout else hand_written.get_nowait()
                except queue.Empty:
                    return
                timeout = 0.0
                hr.add(t)
                n_contacts = int(np.count_nonzero(contact))
                if self.protocol.on_hand(t, contact):
                    event(t, "first_contact")

        frames = _FrameWriter(writer, cam, spool, int(o.png_level), max(1, int(o.encode_threads)), fr)

        def status(now: int) -> RecordStatus:
            stalled = (now - (cam.last_grab_ns or start)) / 1e9
            return RecordStatus(
                elapsed_s=(now - start) / 1e9, n_frames=writer.n_frames, n_hand=writer.n_hand,
                frame_hz=fr.hz(now), hand_hz=hr.hz(now), n_contacts=n_contacts,
                dropped_frames=cam.dropped_queue + cam.dropped_gap, bridge=self.bridge.snapshot(),
                protocol_state=self.protocol.state if self.protocol.active else "-",
                camera_stalled_s=stalled if stalled > o.stall_warn_s else 0.0, warnings=list(warnings[-3:]),
                backlog=frames.backlog,
            )

        try:
            event(start, "start")
            self.bridge.on_sample = on_sample
            self.bridge.start()
            if self._replay is not None:
                self._replay.start()
            cam.start()
            frames.start()
            while True:
                if self.stop.is_set():
                    ended_by = "interrupt"
                    break
                book_hand(timeout=0.01)
                if hand_error:
                    raise _as_write_error(hand_error[0], o.out)
                now = time.monotonic_ns()
                for cmd in self.protocol.tick(now, start):
                    if not self.bridge.send_command(cmd):
                        warnings.append(f"'{cmd}' command not delivered: no hand bridge has connected yet")
                    event(now, f"{cmd}_command")
                if now - last_flush >= o.flush_s * 1e9:
                    writer.flush()  # fsync, also when nothing arrived since the last write
                    last_flush = now
                if frames.error is not None:
                    raise _as_write_error(frames.error, o.out)
                if cam.spool_error is not None:
                    raise cam.spool_error
                if cam.ended.is_set():
                    if cam.error is not None:
                        ended_by, error = "camera_error", cam.error
                    else:
                        ended_by = "end_of_stream"
                        if getattr(self.source, "ended_early", False):
                            warnings.append("the video file ended before its stated frame count (truncated?)")
                    break
                if o.duration_s is not None and now - start >= o.duration_s * 1e9:
                    ended_by = "duration"
                    break
                stalled = (now - (cam.last_grab_ns or start)) / 1e9
                if stalled > o.stall_warn_s and not stall_warned:
                    warnings.append(f"camera delivered no frame for {stalled:.1f} s")
                    stall_warned = True
                elif stalled <= o.stall_warn_s:
                    stall_warned = False
                if stalled > o.stall_abort_s:
                    ended_by = "camera_stalled"
                    warnings.append(f"camera stalled for {stalled:.1f} s: recording stopped")
                    break
                if not backlog_warned and frames.backlog > 2 * o.fps:
                    warnings.append(f"PNG encoders are {frames.backlog} frames behind (frames wait in the spool;"
                                    " --png-level 0 or more --encoders)")
                    backlog_warned = True
                if on_status is not None and now - last_status >= status_period_s * 1e9:
                    on_status(status(now))
                    last_status = now
        except KeyboardInterrupt:
            ended_by = "interrupt"
        except (OSError, VtbenchError) as e:
            ended_by = "disk_full" if _is_disk_full(e) else "write_error"
            error = e
        finally:
            cam.stop()  # no new frames; every frame grabbed so far is queued or written
            # a graceful stop writes every frame it was given, however far behind the encoders are
            frames.finish(drain=ended_by not in ("disk_full", "write_error"))
            if frames.error is not None and error is None:
                ended_by = "disk_full" if _is_disk_full(frames.error) else "write_error"
                error = frames.error
            if self._replay is not None:
                self._replay.stop()
            closed = False
            try:
                self.bridge.stop()  # every sample received is written when its thread ends
                book_hand()
                if hand_error and error is None:
                    error = _as_write_error(hand_error[0], o.out)
                    ended_by = "disk_full" if _is_disk_full(error) else "write_error"
                end = time.monotonic_ns()
                event(end, "stop")
                writer.meta.extra.update({
                    "ended_by": ended_by,
                    "error": str(error) if error is not None else None,
                    "dropped_frames": {"queue": cam.dropped_queue, "camera_gaps": cam.dropped_gap},
                    "bridge_stats": self.bridge.snapshot().to_json(),
                    "bridge_bad_examples": list(self.bridge.bad_log[:5]),
                    "warnings": warnings,
                })
                writer.close()
                if not spool.entries():
                    shutil.rmtree(spool.folder, ignore_errors=True)
                closed = True
            except (OSError, VtbenchError) as e2:
                if error is None:
                    error, ended_by = e2, ("disk_full" if _is_disk_full(e2) else "write_error")
                warnings.append(f"could not close the trial cleanly ({e2}); run 'vtbench record --repair {o.out}'")
                self.bridge.stop()
        end = time.monotonic_ns()
        dur = (end - start) / 1e9
        result = RecordResult(
            trial=Path(o.out), ended_by=ended_by, n_frames=writer.n_frames, n_hand=writer.n_hand, duration_s=dur,
            frame_hz=writer.n_frames / dur if dur > 0 else 0.0, hand_hz=writer.n_hand / dur if dur > 0 else 0.0,
            dropped_frames=cam.dropped_queue + cam.dropped_gap, bridge=self.bridge.snapshot(), events=events,
            warnings=warnings, closed=closed,
        )
        if ended_by in ("disk_full", "write_error", "camera_error"):
            what = {"disk_full": "disk full", "write_error": "write failed", "camera_error": "camera failed"}[ended_by]
            raise RecordingFailed(f"{what} after {writer.n_frames} frames ({error}); the data up to here is kept"
                                  + ("" if closed else f"; run 'vtbench record --repair {o.out}'"), result)
        return result


class _FrameWriter:
    """The frame path in its own thread: takes grabbed frames from the camera queue in order,
    encodes them as PNG in ``n_encoders`` worker threads (OpenCV releases the GIL), writes
    them in arrival order and removes their spool copies. The recorder's loop (hand samples,
    protocol, status) never waits for it. :meth:`finish` with ``drain`` writes every queued
    frame before returning."""

    def __init__(self, writer: TrialWriter, cam: CameraThread, spool: FrameSpool, png_level: int, n_encoders: int,
                 rate: _Rate) -> None:
        self.writer, self.cam, self.spool, self.level, self.rate = writer, cam, spool, png_level, rate
        self.pool = ThreadPoolExecutor(max_workers=n_encoders, thread_name_prefix="png")
        self.max_pending = 2 * n_encoders + 2
        self.pending: deque[tuple[int, Future[bytes]]] = deque()
        self.error: BaseException | None = None
        self._drain = threading.Event()
        self._abort = threading.Event()
        self._thread = threading.Thread(target=self._run, name="frame-writer", daemon=True)

    @property
    def backlog(self) -> int:
        """Frames grabbed but not yet written."""
        return self.cam.frames.qsize() + len(self.pending)

    def start(self) -> None:
        self._thread.start()

    def _encode(self, t_ns: int, img: np.ndarray | None) -> bytes:
        return encode_png(self.spool.load(t_ns) if img is None else img, self.level)

    def _write_oldest(self) -> None:
        t, fut = self.pending.popleft()
        self.writer.add_frame_png(t, fut.result())
        self.spool.remove(t)
        self.rate.add(t)

    def _run(self) -> None:
        try:
            while not self._abort.is_set():
                try:
                    t, img = self.cam.frames.get(timeout=0.01)
                except queue.Empty:
                    if self.pending and self.pending[0][1].done():
                        self._write_oldest()
                    elif self._drain.is_set() and not self.pending:
                        return  # the camera is stopped and everything is written
                    elif self._drain.is_set():
                        self._write_oldest()
                    continue
                self.pending.append((t, self.pool.submit(self._encode, t, img)))
                while self.pending and (self.pending[0][1].done() or len(self.pending) > self.max_pending):
                    self._write_oldest()
        except BaseException as e:  # reported by the recorder's loop
            self.error = e

    def finish(self, drain: bool = True) -> None:
        """After the camera stopped: write everything queued (``drain``) or stop at once
        (after a write error; the spool keeps the rest for ``--repair``)."""
        (self._drain if drain else self._abort).set()
        self._thread.join()
        self.pool.shutdown(wait=True, cancel_futures=True)


class RecordingFailed(VtbenchError):
    """The recording stopped on an error (disk full, camera failure); ``result`` describes
    what was kept."""

    def __init__(self, message: str, result: RecordResult) -> None:
        super().__init__(message, result.trial)
        self.result = result


def record(opts: RecordOptions, on_status: Callable[[RecordStatus], None] | None = None) -> RecordResult:
    """Record one trial (see :class:`Recorder`)."""
    return Recorder(opts).run(on_status)


def repair(trial_dir: str | Path) -> RepairReport:
    """Close a trial left by a killed recorder (:func:`vtbench.record.repair.repair_recording`)."""
    return repair_recording(trial_dir)
