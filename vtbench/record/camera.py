"""Camera sources for the recorder and the frame importer.

``open_camera(src)`` accepts an OpenCV capture device (``0``, ``/dev/video2``), a video file,
a stream URL (``rtsp://``, ``http://``, ...) or a folder of images. Live sources are asked for
640x480 at 30 fps and the mode the device actually delivers is recorded (:attr:`mode`).
Files and folders are "played" as a camera (paced at their frame rate when ``realtime``).
A file that cannot be opened or decoded is a :class:`VtbenchError`; a video truncated
mid-way ends the stream at its last decodable frame (reported in :attr:`mode` as
``ended_early`` when OpenCV knew the frame count).
"""

from __future__ import annotations

import os
import queue
import re
import struct
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vtbench.errors import VtbenchError
from vtbench.io.trial import open_video_file, read_image

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".pgm", ".webp")
SYNTHETIC_SCHEME = "synthetic://"  # a rig-free live camera (vtbench.record.live_sim.SyntheticCamera)
URL_RE = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*://")


def _natural_key(name: str) -> list[Any]:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name)]


def list_images(folder: Path) -> list[Path]:
    """Image files of ``folder`` in natural order (``2.png`` before ``10.png``)."""
    files = [p for p in folder.iterdir() if p.suffix.lower() in IMAGE_EXTENSIONS and not p.name.startswith(".")]
    if not files:
        raise VtbenchError(f"no image files ({', '.join(IMAGE_EXTENSIONS)}) in the folder", folder)
    return sorted(files, key=lambda p: _natural_key(p.name))


def _to_bgr(img: NDArray[Any], where: str) -> NDArray[np.uint8]:
    """Any 8/16-bit gray/BGR/BGRA image -> (H, W, 3) uint8 BGR."""
    import cv2

    if img.dtype == np.uint16:
        img = (img >> 8).astype(np.uint8)
    if img.dtype != np.uint8:
        raise VtbenchError(f"unsupported image type {img.dtype}; expected 8-bit images", where)
    if img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    if img.shape[2] == 1:
        return cv2.cvtColor(img[:, :, 0], cv2.COLOR_GRAY2BGR)
    return np.ascontiguousarray(img)


@dataclass
class CameraMode:
    """What a source really delivers."""

    kind: str  # "device", "video", "stream", "folder", "synthetic"
    source: str
    width: int
    height: int
    fps: float
    requested: str = ""
    backend: str = ""
    fourcc: str = ""
    n_frames: int | None = None  # known length of a file/folder

    def to_json(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items()}


class FrameSource:
    """A camera: :meth:`read` returns ``(t_ns, frame)`` or None at the end of the stream.

    ``t_ns`` is ``time.monotonic_ns()`` right after the frame was grabbed (live sources) or
    when it was delivered (files, paced at ``fps`` if ``realtime``)."""

    mode: CameraMode
    _period_ns: int = 0
    _next_ns: int | None = None

    def read(self) -> tuple[int, NDArray[np.uint8]] | None:  # pragma: no cover - interface
        raise NotImplementedError

    def _pace(self) -> None:
        """Replay at the source's rate: wait for this frame's slot, then book the next one."""
        now = time.monotonic_ns()
        if self._next_ns is None:
            self._next_ns = now
        if self._next_ns > now:
            time.sleep((self._next_ns - now) / 1e9)
        self._next_ns += self._period_ns

    def close(self) -> None:
        pass

    def __enter__(self) -> FrameSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class CaptureSource(FrameSource):
    """cv2.VideoCapture over a device, a video file or a stream URL."""

    def __init__(self, src: str, kind: str, *, width: int, height: int, fps: float, realtime: bool) -> None:
        import cv2

        self._cv2 = cv2
        if kind == "device":
            dev: int | str = int(src) if src.isdigit() else src
            cap = cv2.VideoCapture(dev)
            if cap.isOpened():
                cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
                cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
                cap.set(cv2.CAP_PROP_FPS, fps)
        elif kind == "video":
            cap = open_video_file(src)
        else:
            cap = cv2.VideoCapture(src)
        if not cap.isOpened():
            what = {"device": "camera device", "video": "video file", "stream": "stream"}[kind]
            raise VtbenchError(f"cannot open the {what} with OpenCV (wrong index/path/URL, or no codec for it)", src)
        self._cap = cap
        self._kind = kind
        self._realtime = realtime and kind == "video"
        fr = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0) if kind == "video" else 0
        cc = int(cap.get(cv2.CAP_PROP_FOURCC) or 0)
        fourcc = "".join(chr((cc >> (8 * i)) & 0xFF) for i in range(4)) if cc > 0 else ""
        self._first: NDArray[np.uint8] | None = None
        self._t_first = 0
        ok, img = self._grab()
        if not ok or img is None:
            cap.release()
            raise VtbenchError(f"the {kind} opened but delivered no decodable frame (truncated or unsupported codec?)", src)
        self._first = img
        h, w = img.shape[:2]
        self.mode = CameraMode(
            kind=kind, source=src, width=int(w), height=int(h), fps=fr if fr > 0 else fps,
            requested=f"{width}x{height}@{fps:g}" if kind == "device" else "",
            backend=str(cap.getBackendName()) if hasattr(cap, "getBackendName") else "",
            fourcc=fourcc.strip("\x00"), n_frames=n if n > 0 else None,
        )
        self._period_ns = int(round(1e9 / self.mode.fps))
        self._next_ns: int | None = None
        self.delivered = 0
        if kind != "video":
            self._first = None  # a live frame grabbed while opening is stale by the time we record

    def _grab(self) -> tuple[bool, NDArray[np.uint8] | None]:
        if not self._cap.grab():
            return False, None
        self._t_grab = time.monotonic_ns()
        ok, img = self._cap.retrieve()
        if not ok or img is None:
            return False, None
        return True, _to_bgr(img, self.mode.source if hasattr(self, "mode") else "camera")

    def read(self) -> tuple[int, NDArray[np.uint8]] | None:
        if self._first is not None:
            img, self._first = self._first, None
            t = self._t_grab
        else:
            ok, grabbed = self._grab()
            if not ok or grabbed is None:
                return None
            img = grabbed
            t = self._t_grab
        if self._realtime:
            self._pace()
            t = time.monotonic_ns()
        self.delivered += 1
        return t, img

    @property
    def ended_early(self) -> bool:
        """True if the file promised more frames than it delivered (truncated file)."""
        n = self.mode.n_frames
        return n is not None and self.delivered < n - 1

    def close(self) -> None:
        self._cap.release()


class FolderSource(FrameSource):
    """A folder of images, in natural file order; an unreadable image is an error."""

    def __init__(self, folder: Path, *, fps: float, realtime: bool) -> None:
        self.files = list_images(folder)
        first = self._load(0)
        h, w = first.shape[:2]
        self.mode = CameraMode(kind="folder", source=str(folder), width=w, height=h, fps=fps, n_frames=len(self.files))
        self._i = 0
        self._first: NDArray[np.uint8] | None = first
        self._realtime = realtime
        self._period_ns = int(round(1e9 / fps))
        self._next_ns: int | None = None

    def _load(self, i: int) -> NDArray[np.uint8]:
        import cv2

        p = self.files[i]
        out = _to_bgr(read_image(p, f"image {i}", flags=cv2.IMREAD_UNCHANGED), str(p))
        if hasattr(self, "mode") and out.shape[:2] != (self.mode.height, self.mode.width):
            raise VtbenchError(
                f"image is {out.shape[1]}x{out.shape[0]}, the first image is {self.mode.width}x{self.mode.height}", p
            )
        return out

    def read(self) -> tuple[int, NDArray[np.uint8]] | None:
        if self._i >= len(self.files):
            return None
        img = self._first if self._first is not None else self._load(self._i)
        self._first = None
        self._i += 1
        if self._realtime:
            self._pace()
        return time.monotonic_ns(), img


def camera_kind(src: str) -> str:
    if src.isdigit() or re.fullmatch(r"/dev/video\d+", src):
        return "device"
    if URL_RE.match(src) and not src.startswith("file://"):
        return "stream"
    p = Path(src[7:] if src.startswith("file://") else src)
    if p.is_dir():
        return "folder"
    if p.is_file():
        return "video"
    raise VtbenchError("camera source not found: give a device index (0), /dev/videoN, a video file,"
                       " a stream URL or an image folder", src)


def open_camera(src: str | Path, *, width: int = 640, height: int = 480, fps: float = 30.0,
                realtime: bool = True) -> FrameSource:
    """Open a camera source (see module docstring). ``fps`` is requested from devices and is
    the playback rate of image folders; video files play at their own rate.
    ``synthetic://WxH@FPS?seed=S&log=FILE`` is a rig-free live camera
    (:class:`vtbench.record.live_sim.SyntheticCamera`)."""
    src = str(src)
    if src.startswith(SYNTHETIC_SCHEME):
        from vtbench.record.live_sim import SyntheticCamera  # cycle: live_sim imports us

        return SyntheticCamera.from_url(src)
    kind = camera_kind(src)
    if kind == "folder":
        return FolderSource(Path(src), fps=fps, realtime=realtime)
    if src.startswith("file://"):
        src = src[7:]
    if kind == "device" and src.startswith("/dev/") and not os.path.exists(src):
        raise VtbenchError("camera device does not exist", src)
    return CaptureSource(src, kind, width=width, height=height, fps=fps, realtime=realtime)


SPOOL_DIR = "camera/.spool"  # under a trial folder: raw frames not yet written as PNG


class FrameSpool:
    """Write-ahead copies of raw frames: each grabbed frame is written at once, uncompressed,
    as ``<folder>/<t_ns>.bgr`` (a 20-byte header ``VTBSPOOL``, height, width, channels as
    little-endian uint32, then the BGR bytes), and removed once its PNG is written and listed.
    A frame still waiting for the PNG encoders when the recorder is killed is therefore on
    disk, and ``vtbench record --repair`` encodes it. Writing one 640x480 frame and removing
    it costs about 0.2 ms of CPU (a PNG costs 30-45 ms); the file usually lives less than a
    second, in the page cache. A file cut short (killed mid-write) is recognised by its size
    and ignored (:meth:`read_file` returns None)."""

    MAGIC = b"VTBSPOOL"
    HEADER = struct.Struct("<8sIII")

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)

    def path(self, t_ns: int) -> Path:
        return self.folder / f"{int(t_ns):020d}.bgr"

    def put(self, t_ns: int, img: NDArray[np.uint8]) -> None:
        """Write one (H, W, 3) uint8 frame (one ``os.writev``: no copy of the pixels)."""
        img = np.ascontiguousarray(img)
        h, w = img.shape[:2]
        c = img.shape[2] if img.ndim == 3 else 1
        header = self.HEADER.pack(self.MAGIC, h, w, c)
        fd = os.open(self.path(t_ns), os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        try:
            bufs: list[memoryview] = [memoryview(header), img.data.cast("B")]
            while bufs:
                n = os.writev(fd, bufs)
                while bufs and n >= len(bufs[0]):
                    n -= len(bufs[0])
                    bufs.pop(0)
                if bufs and n:
                    bufs[0] = bufs[0][n:]
        finally:
            os.close(fd)

    def load(self, t_ns: int) -> NDArray[np.uint8]:
        got = self.read_file(self.path(t_ns))
        if got is None:
            raise VtbenchError("spooled frame is missing or incomplete", self.path(t_ns))
        return got[1]

    def remove(self, t_ns: int) -> None:
        try:
            os.unlink(self.path(t_ns))
        except FileNotFoundError:
            pass

    @classmethod
    def read_file(cls, path: Path) -> tuple[int, NDArray[np.uint8]] | None:
        """(t_ns, (H, W, C) image) of a spool file, or None if it is incomplete or not one."""
        try:
            t_ns = int(path.stem)
            data = path.read_bytes()
        except (ValueError, OSError):
            return None
        if len(data) < cls.HEADER.size:
            return None
        magic, h, w, c = cls.HEADER.unpack_from(data)
        if magic != cls.MAGIC or len(data) != cls.HEADER.size + h * w * c:
            return None
        img = np.frombuffer(data, np.uint8, offset=cls.HEADER.size).reshape(h, w, c)
        return t_ns, img

    def entries(self) -> list[Path]:
        """Spool files, oldest first."""
        if not self.folder.is_dir():
            return []
        return sorted(p for p in self.folder.iterdir() if p.suffix == ".bgr")


class CameraThread:
    """Reads a :class:`FrameSource` in a background thread into a queue of ``(t_ns, image)``.

    With a ``spool`` (:class:`FrameSpool`) every frame is first written there, the queue is
    unbounded and nothing is dropped: past ``max_queue`` frames waiting, new items carry
    ``None`` instead of the image (the consumer reads it back from the spool), so memory stays
    bounded while a slow consumer catches up. Without a spool the queue holds ``max_queue``
    frames and, if the consumer falls behind, the oldest is dropped and counted
    (``dropped_queue``). Gaps between grab times longer than 1.5 frame periods of a live
    source are counted as frames the camera dropped (``dropped_gap``). ``ended`` is set at the
    end of the stream; ``error`` holds an exception raised by the source, ``spool_error`` an
    OSError writing the spool (disk full).
    """

    def __init__(self, source: FrameSource, *, max_queue: int = 30, spool: FrameSpool | None = None) -> None:
        self.source = source
        self.spool = spool
        self.max_queue = max_queue
        self.frames: queue.Queue[tuple[int, NDArray[np.uint8] | None]] = queue.Queue(0 if spool else max_queue)
        self.dropped_queue = 0
        self.dropped_gap = 0
        self.grabbed = 0
        self.last_grab_ns: int | None = None
        self.ended = threading.Event()
        self.error: BaseException | None = None
        self.spool_error: OSError | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="camera", daemon=True)

    def start(self) -> CameraThread:
        self._thread.start()
        return self

    def _run(self) -> None:
        period = 1e9 / max(self.source.mode.fps, 1e-3)
        live = self.source.mode.kind in ("device", "stream", "synthetic")  # files are paced, not dropped
        try:
            while not self._stop.is_set():
                got = self.source.read()
                if got is None:
                    break
                t, img = got
                if self.last_grab_ns is not None and live:
                    gap = (t - self.last_grab_ns) / period
                    if gap > 1.5:
                        self.dropped_gap += int(round(gap)) - 1
                self.last_grab_ns = t
                self.grabbed += 1
                if self.spool is not None:
                    try:
                        self.spool.put(t, img)
                    except OSError as e:
                        self.spool_error = e
                        break
                    self.frames.put((t, img if self.frames.qsize() < self.max_queue else None))
                    continue
                while True:
                    try:
                        self.frames.put_nowait((t, img))
                        break
                    except queue.Full:
                        try:
                            self.frames.get_nowait()
                            self.dropped_queue += 1
                        except queue.Empty:
                            pass
        except BaseException as e:  # reported by the recorder
            self.error = e
        finally:
            self.ended.set()

    def stop(self) -> None:
        """Stop grabbing (the frame being grabbed is still queued) and close the source."""
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.source.close()
