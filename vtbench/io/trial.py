"""The trial folder: metadata, camera stream, hand stream, events, truth, derived data.

The format is specified in ``docs/trial-format.md``; this module is its reader, validator and
writer. Everything read is validated and every problem raises :class:`VtbenchError` naming the
file and what is wrong. Raw data (``meta.json``, ``events.csv``, ``camera/``, ``hand/``,
``truth/``) is written only by :class:`TrialWriter`; everything computed later goes under
``derived/`` through :mod:`vtbench.io.atomic`.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
import time
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vtbench import pose
from vtbench.config import read_text
from vtbench.errors import VtbenchError
from vtbench.io import atomic
from vtbench.io.timing import median_interval_s
from vtbench.objects.model import ObjectModel
from vtbench.objects.registry import get_object, is_known_name, list_objects
from vtbench.render.tags import FAMILIES

SCHEMA_VERSION = 1
META_FILE = "meta.json"
EVENTS_FILE = "events.csv"
FRAMES_DIR = "camera/frames"
FRAME_TIMES_FILE = "camera/timestamps.csv"
HAND_FILE = "hand/hand.csv"
TRUTH_DIR = "truth"
DERIVED_DIR = "derived"

N_FINGERS = 3
N_FINGER_SENSORS = 9
N_PALM_SENSORS = 11
N_SENSORS = N_FINGERS * N_FINGER_SENSORS + N_PALM_SENSORS  # 38
SENSOR_NAMES: tuple[str, ...] = tuple(
    [f"f{k}_{i}" for k in range(1, N_FINGERS + 1) for i in range(N_FINGER_SENSORS)]
    + [f"palm_{j}" for j in range(N_PALM_SENSORS)]
)
JOINT_COLUMNS: tuple[str, ...] = ("preshape",) + tuple(
    f"f{k}_{j}" for k in range(1, N_FINGERS + 1) for j in ("proximal", "distal_approx")
)
PRESSURE_COLUMNS: tuple[str, ...] = tuple(f"p_{s}" for s in SENSOR_NAMES)
CONTACT_COLUMNS: tuple[str, ...] = tuple(f"c_{s}" for s in SENSOR_NAMES)
HAND_COLUMNS: tuple[str, ...] = ("t_ns",) + JOINT_COLUMNS + PRESSURE_COLUMNS + CONTACT_COLUMNS
FRAME_TIME_COLUMNS: tuple[str, ...] = ("frame", "t_ns", "file")
EVENT_COLUMNS: tuple[str, ...] = ("t_ns", "event")
KNOWN_EVENTS = ("close_command", "first_contact", "open_command", "start", "stop")
VALID_SOURCES = ("sim", "record", "import")
VALID_MOUNTS = ("hand", "object")
VALID_STATUSES = ("complete", "recording")
#: the names a camera's ``distortion_model`` may have (ROS's and Kalibr's for OpenCV's model):
#: optional, any other (``equidistant``, ``fisheye``) is refused
DISTORTION_MODELS = ("plumb_bob", "rational_polynomial", "radtan")
META_FIELDS = ("schema_version", "trial_id", "source", "status", "created_utc", "object", "camera", "hand", "tags",
               "extra")
CAMERA_FIELDS = ("width", "height", "fps", "K", "dist", "distortion_model")
HAND_FIELDS = ("model", "contact_threshold", "rate_hz")
OBJECT_FIELDS = ("name", "model_dir", "model_sha256")
TAG_FIELDS = ("id", "family", "size_m", "mount", "T_mount_tag", "mount_sigma_m", "mount_sigma_deg")
HAND_MODELS = ("reflex_takktile",)
POSE_SUFFIXES = ("qx", "qy", "qz", "qw", "tx", "ty", "tz")


def pose_columns(prefix: str) -> list[str]:
    """Column names of a pose 7-vector in a CSV: ``{prefix}_qx ... {prefix}_tz``."""
    return [f"{prefix}_{s}" for s in POSE_SUFFIXES]


# --------------------------------------------------------------------------------------------
# metadata
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CameraInfo:
    """Pinhole camera with OpenCV distortion ``[k1, k2, p1, p2, k3]``; K in pixels."""

    width: int
    height: int
    K: NDArray[np.float64]  # (3, 3)
    dist: NDArray[np.float64]  # (5,)
    fps: float = 30.0

    def to_json(self) -> dict[str, Any]:
        return {
            "width": self.width,
            "height": self.height,
            "fps": self.fps,
            "K": np.asarray(self.K).tolist(),
            "dist": np.asarray(self.dist).tolist(),
        }

    @staticmethod
    def from_json(d: dict[str, Any], where: str | Path = "camera") -> CameraInfo:
        if not isinstance(d, dict):
            raise VtbenchError(f"camera must be an object with width, height, fps, K, dist; got {d!r}", where)
        model = d.get("distortion_model", "plumb_bob")
        if model not in DISTORTION_MODELS:
            raise VtbenchError(f"camera.distortion_model {model!r} is not supported: vtbench takes OpenCV's pinhole"
                               f" model ({' or '.join(DISTORTION_MODELS)}: dist = [k1, k2, p1, p2, k3, ...]), and would"
                               " read other coefficients (a fisheye's) as its own; calibrate with `vtbench calibrate`",
                               where)
        if "K" not in d:
            other = next((k for k in ("camera_matrix", "k", "intrinsics", "cameraMatrix") if k in d), None)
            if other is not None:
                raise VtbenchError(f"required field 'K' is missing; it has {other!r}: vtbench's camera has width,"
                                   " height, fps, K (3x3, row by row) and dist (OpenCV's order), see"
                                   " docs/trial-format.md", where)
        K = _matrix(_req(d, "K", where), "camera.K", (3, 3), where)
        dist = _matrix(d.get("dist", [0, 0, 0, 0, 0]), "camera.dist", None, where).ravel()
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise VtbenchError(f"camera.K must be a 3x3 matrix with fx, fy > 0, got {K.tolist()}", where)
        if K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
            transposed = K[2, 2] == 1 and K[0, 1] == 0 and K[0, 2] == 0 and K[1, 2] == 0
            raise VtbenchError(f"camera.K must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] (OpenCV), got {K.tolist()}"
                               + (f": it is transposed (column by column); write {K.T.tolist()}" if transposed else ""),
                               where)
        if dist.shape not in ((4,), (5,), (8,), (12,), (14,)):
            raise VtbenchError(f"camera.dist must have 4, 5, 8, 12 or 14 finite values (OpenCV's models),"
                               f" got {len(dist)}: {dist.tolist()}", where)
        w = _number(_req(d, "width", where), "camera.width", where, integer=True)
        h = _number(_req(d, "height", where), "camera.height", where, integer=True)
        fps = _number(d.get("fps", 30.0), "camera.fps", where)
        if w <= 0 or h <= 0 or not fps > 0:
            raise VtbenchError(f"camera width/height/fps must be positive, got {w}x{h} at {fps}", where)
        cx, cy = float(K[0, 2]), float(K[1, 2])
        if not (-0.5 <= cx <= w - 0.5 and -0.5 <= cy <= h - 0.5):
            raise VtbenchError(f"camera.K's principal point (cx, cy) = ({cx:g}, {cy:g}) lies outside the {int(w)}x{int(h)}"
                               " image: K is for another resolution (recalibrate, or scale K with the image)", where)
        for f, size, name, side in ((float(K[0, 0]), w, "fx", "wide"), (float(K[1, 1]), h, "fy", "high")):
            lo, hi = _focal_range(size)
            if not lo <= f <= hi:
                fov = math.degrees(2 * math.atan(size / (2 * f)))
                raise VtbenchError(f"camera.K's {name} = {f:g} px gives a {fov:.3g} deg field of view across the {int(size)}"
                                   f" px {side} image; a pinhole camera's lies within {FOV_RANGE_DEG[0]:g}..{FOV_RANGE_DEG[1]:g}"
                                   f" deg ({name} {lo:.3g}..{hi:.3g} px): K must be in pixels for this resolution"
                                   " (recalibrate)", where)
        return CameraInfo(width=int(w), height=int(h), K=K, dist=dist, fps=float(fps))


@dataclass(frozen=True)
class TagSpec:
    """An AprilTag on the hand or the object. ``T_mount_tag`` maps tag-frame points to the
    mount frame (the wrist frame for ``mount == "hand"``, the object model frame for
    ``"object"``). Tag frame: pupil-apriltags' (x right, y down, z into the tag).

    ``mount_sigma_m`` / ``mount_sigma_deg``: how far the tag may sit off ``T_mount_tag`` (1
    sigma of a shift along each in-plane axis, and of a turn about its normal), as the person
    who mounted it states it; 0 = the declared pose is exact (a machined or measured mount).
    The adaptive fusion carries the hand tags' mount error as a state (``docs/fusion.md``)."""

    id: int
    size_m: float
    mount: str
    T_mount_tag: NDArray[np.float64]  # (4, 4)
    family: str = "tag36h11"
    mount_sigma_m: float = 0.0
    mount_sigma_deg: float = 0.0

    def to_json(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "id": self.id,
            "family": self.family,
            "size_m": self.size_m,
            "mount": self.mount,
            "T_mount_tag": np.asarray(self.T_mount_tag).tolist(),
        }
        if self.mount_sigma_m or self.mount_sigma_deg:  # optional: absent = an exact mount
            d["mount_sigma_m"], d["mount_sigma_deg"] = self.mount_sigma_m, self.mount_sigma_deg
        return d

    @staticmethod
    def from_json(d: dict[str, Any], where: str | Path = "tags") -> TagSpec:
        if not isinstance(d, dict):
            raise VtbenchError(f"each tag must be an object with id, size_m, mount, T_mount_tag; got {d!r}", where)
        tag_id = _req(d, "id", where)
        if not isinstance(tag_id, int) or isinstance(tag_id, bool) or tag_id < 0:
            raise VtbenchError(f"tag id must be a non-negative integer, got {tag_id!r}", where)
        _known_keys(d, TAG_FIELDS, f"tag {tag_id}", where, free_form="remove it")
        family = d.get("family", "tag36h11")
        if not isinstance(family, str) or family not in FAMILIES:
            raise VtbenchError(f"tag {tag_id}: family {family!r} is not supported; use one of {', '.join(FAMILIES)}",
                               where)
        n_codes = FAMILIES[family][2]
        if tag_id >= n_codes:
            raise VtbenchError(f"tag id {tag_id} is outside {family}, which has {n_codes} codes (ids 0..{n_codes - 1})",
                               where)
        size = _number(_req(d, "size_m", where), f"tag {tag_id}: size_m", where)
        if not size > 0 or not math.isfinite(size):
            raise VtbenchError(f"tag {tag_id}: size_m must be > 0 (metres), got {size}", where)
        if size > MAX_TAG_SIZE_M:
            raise VtbenchError(f"tag {tag_id}: size_m = {size:g} is over {MAX_TAG_SIZE_M:g} m: the edge of the black"
                               f" square must be in metres (a size in mm? {size:g} mm is size_m = {size / 1000:g})", where)
        mount = _req(d, "mount", where)
        if mount not in VALID_MOUNTS:
            raise VtbenchError(f"tag {tag_id}: mount must be one of {VALID_MOUNTS}, got {mount!r}", where)
        T = _matrix(_req(d, "T_mount_tag", where), f"tag {tag_id}: T_mount_tag", (4, 4), where)
        _check_rigid(T, f"tag {tag_id}: T_mount_tag", where)
        offset = float(np.max(np.abs(T[:3, 3])))
        if offset > MAX_MOUNT_OFFSET_M:
            raise VtbenchError(f"tag {tag_id}: T_mount_tag puts the tag {offset:.4g} m along an axis of its {mount}'s frame,"
                               f" over {MAX_MOUNT_OFFSET_M:g} m: its translation must be in metres (in mm? divide by 1000)",
                               where)
        sigmas = []
        for key, limit in (("mount_sigma_m", 0.05), ("mount_sigma_deg", 45.0)):
            v = _number(d.get(key, 0.0), f"tag {tag_id}: {key}", where)
            if not 0 <= v <= limit:
                raise VtbenchError(f"tag {tag_id}: {key} must be in [0, {limit:g}] (1 sigma of the mount error), got {v}",
                                   where)
            sigmas.append(float(v))
        return TagSpec(id=tag_id, size_m=float(size), mount=mount, T_mount_tag=T, family=family,
                       mount_sigma_m=sigmas[0], mount_sigma_deg=sigmas[1])


@dataclass(frozen=True)
class ObjectRef:
    """Which object the trial shows: a registry name, optionally a model folder and its hash."""

    name: str
    model_dir: str | None = None
    model_sha256: str | None = None


@dataclass(frozen=True)
class HandInfo:
    model: str = "reflex_takktile"
    contact_threshold: float = 20.0
    rate_hz: float = 40.0


@dataclass
class TrialMeta:
    trial_id: str
    source: str
    object: ObjectRef
    camera: CameraInfo
    hand: HandInfo
    tags: list[TagSpec]
    created_utc: str = ""
    status: str = "complete"  # "recording" while a recorder writes it
    schema_version: int = SCHEMA_VERSION
    extra: dict[str, Any] = field(default_factory=dict)

    def rig_written(self) -> bool:
        """True for a trial the synthetic rig wrote (``vtbench sim``): ``source`` sim with the
        scenario and seed it was planned from (``extra.scenario``, ``extra.sim.seed``); such a
        trial always has ``truth/`` once closed. Other ``sim`` trials (hand-made test scenes)
        may have none."""
        sim, sc = self.extra.get("sim"), self.extra.get("scenario")
        return (self.source == "sim" and isinstance(sim, dict) and isinstance(sim.get("seed"), int)
                and isinstance(sc, dict))

    def interrupted_synthetic(self) -> str | None:
        """For a synthetic trial cut short, what it keeps of its scenario, in words; else None (a
        recording ended by Ctrl-C is whole: its operator stopped it). Cut short: Ctrl-C
        (``vtbench sim`` closed it with the frames written so far: ``extra.ended_by:
        "interrupt"``), or a generation killed or failed half way and closed by ``vtbench record
        --repair`` (``extra.ended_by: "repair"``); counts in ``extra.interrupted``."""
        if self.source != "sim":
            return None
        ended = self.extra.get("ended_by")
        k = self.extra.get("interrupted")
        if ended == "interrupt":
            how = "by Ctrl-C"
        elif ended == "repair" and isinstance(k, dict):
            how = "(its vtbench sim was killed or failed; closed by vtbench record --repair)"
        else:
            return None
        k = k if isinstance(k, dict) else {}

        def of(a: str, b: str) -> str:
            return f"{k.get(a, '?')} of {k.get(b, '?')}"
        return (f"synthetic trial cut short {how}: {of('frames', 'frames_planned')} frames and"
                f" {of('hand_samples', 'hand_samples_planned')} hand samples of its scenario, with their truth;"
                " run vtbench sim again for the whole trial")

    def tag(self, mount: str) -> TagSpec:
        """The (first) tag on ``mount`` ("hand" or "object")."""
        for t in self.tags:
            if t.mount == mount:
                return t
        raise VtbenchError(f"trial {self.trial_id!r} has no tag mounted on the {mount} in its tag layout")

    def to_json(self) -> dict[str, Any]:
        return {
            "schema_version": self.schema_version,
            "trial_id": self.trial_id,
            "source": self.source,
            "status": self.status,
            "created_utc": self.created_utc,
            "object": asdict(self.object),
            "camera": self.camera.to_json(),
            "hand": asdict(self.hand),
            "tags": [t.to_json() for t in self.tags],
            "extra": self.extra,
        }

    @staticmethod
    def from_json(d: dict[str, Any], where: str | Path) -> TrialMeta:
        if not isinstance(d, dict):
            raise VtbenchError("metadata must be a JSON object", where)
        _known_keys(d, META_FIELDS, "the metadata", where)
        version = d.get("schema_version")
        if version != SCHEMA_VERSION or isinstance(version, bool):
            raise VtbenchError(
                f"schema_version {version!r} is not supported (this vtbench reads {SCHEMA_VERSION})", where
            )
        source = _req(d, "source", where)
        if source not in VALID_SOURCES:
            raise VtbenchError(f"source must be one of {VALID_SOURCES}, got {source!r}", where)
        o = _req(d, "object", where)
        if not isinstance(o, dict) or not o.get("name"):
            raise VtbenchError("object.name is missing", where)
        _known_keys(o, OBJECT_FIELDS, "object", where)
        for key in ("name", "model_dir", "model_sha256"):
            if not isinstance(o.get(key), str) and (key == "name" or o.get(key) is not None):
                raise VtbenchError(f"object.{key} must be a string{'' if key == 'name' else ' or null'},"
                                   f" got {o.get(key)!r}", where)
        trial_id = _req(d, "trial_id", where)
        if not isinstance(trial_id, str) or not trial_id.strip():
            raise VtbenchError(f"trial_id must be a non-empty string, got {trial_id!r}", where)
        if trial_id in (".", "..") or any(c in "/\\" or not c.isprintable() for c in trial_id) or len(trial_id) > 200:
            shown = repr(trial_id) if len(trial_id) <= 60 else repr(trial_id[:60]) + f"... ({len(trial_id)} characters)"
            raise VtbenchError(f"trial_id {shown} is not a file name (figures and exports are named after it):"
                               " no '/', '\\' or control characters, not '.' or '..', at most 200 characters;"
                               " use the trial folder's name", where)
        status = d.get("status", "complete")
        if status not in VALID_STATUSES:
            raise VtbenchError(f"status must be one of {VALID_STATUSES}, got {status!r}", where)
        extra = d.get("extra", {})
        if extra is not None and not isinstance(extra, dict):
            raise VtbenchError(f"extra must be an object (or null), got {extra!r}"[:300], where)
        h = d.get("hand", {})
        if not isinstance(h, dict):
            raise VtbenchError(f"hand must be an object (model, contact_threshold, rate_hz), got {h!r}", where)
        _known_keys(h, HAND_FIELDS, "hand", where)
        model = h.get("model", "reflex_takktile")
        if model not in HAND_MODELS:
            raise VtbenchError(f"hand.model {model!r} is not supported; vtbench models {', '.join(HAND_MODELS)}",
                               where)
        hand = HandInfo(
            model=model,
            contact_threshold=_number(h.get("contact_threshold", 20.0), "hand.contact_threshold", where),
            rate_hz=_number(h.get("rate_hz", 40.0), "hand.rate_hz", where),
        )
        if hand.contact_threshold < 0:
            raise VtbenchError(f"hand.contact_threshold must be >= 0 (pressure units), got {hand.contact_threshold:g}",
                               where)
        if not hand.rate_hz > 0:
            raise VtbenchError(f"hand.rate_hz must be > 0, got {hand.rate_hz:g}", where)
        raw_tags = d.get("tags", [])
        if not isinstance(raw_tags, list):
            raise VtbenchError(f"tags must be a list of tags, got {raw_tags!r}", where)
        tags = [TagSpec.from_json(t, where) for t in raw_tags]
        ids = [t.id for t in tags]
        if len(set(ids)) != len(ids):
            raise VtbenchError(f"tag ids in the layout must be unique, got {ids}", where)
        return TrialMeta(
            trial_id=trial_id,
            source=source,
            object=ObjectRef(name=o["name"], model_dir=o.get("model_dir"), model_sha256=o.get("model_sha256")),
            camera=_meta_camera(_req(d, "camera", where), where),
            hand=hand,
            tags=tags,
            created_utc=_created_utc(d.get("created_utc", ""), where),
            status=status,
            schema_version=version,
            extra=extra or {},
        )


def _meta_camera(d: Any, where: str | Path) -> CameraInfo:
    """The metadata's ``camera``: :meth:`CameraInfo.from_json` with no fields but its own (a
    calibration file given to ``record`` or ``import`` may carry more: ``rms_px``, ...)."""
    if isinstance(d, dict):
        _known_keys(d, CAMERA_FIELDS, "camera", where)
    return CameraInfo.from_json(d, where)


def _created_utc(value: object, where: str | Path) -> str:
    """``created_utc`` as written: empty, or an ISO 8601 time (``2026-12-22T02:31:24Z``)."""
    if not isinstance(value, str):
        raise VtbenchError(f"created_utc must be an ISO 8601 time string such as \"2026-12-22T02:31:24Z\","
                           f" got {value!r}", where)
    if value:
        try:
            datetime.fromisoformat(value)
        except ValueError:
            raise VtbenchError(f"created_utc {value!r} is not an ISO 8601 time (such as \"2026-12-22T02:31:24Z\")",
                               where) from None
    return value


# --------------------------------------------------------------------------------------------
# streams
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class HandStream:
    """The hand's samples. Shapes: N samples; sensors in :data:`SENSOR_NAMES` order."""

    t_ns: NDArray[np.int64]  # (N,)
    preshape: NDArray[np.float64]  # (N,) rad
    proximal: NDArray[np.float64]  # (N, 3) rad
    distal: NDArray[np.float64]  # (N, 3) rad (distal_approx)
    pressure: NDArray[np.float64]  # (N, 38)
    contact: NDArray[np.bool_]  # (N, 38)

    def __len__(self) -> int:
        return len(self.t_ns)


@dataclass(frozen=True)
class Event:
    t_ns: int
    name: str


class Trial:
    """A loaded, validated trial folder. Frames are read on demand."""

    def __init__(
        self,
        path: Path,
        meta: TrialMeta,
        frame_t_ns: NDArray[np.int64],
        frame_files: list[str],
        hand: HandStream,
        events: list[Event],
    ) -> None:
        self.path = path
        self.meta = meta
        self.frame_t_ns = frame_t_ns
        self.frame_files = frame_files
        self.hand = hand
        self.events = events

    # -- convenience ---------------------------------------------------------------------
    @property
    def trial_id(self) -> str:
        return self.meta.trial_id

    @property
    def n_frames(self) -> int:
        return len(self.frame_t_ns)

    @property
    def frame_interval_s(self) -> float:
        """The median interval between the frames [s] (``1 / camera.fps`` with one frame): what
        settings in seconds are counted in (``vtbench.io.timing.samples_in``)."""
        return median_interval_s(self.frame_t_ns, 1.0 / float(self.meta.camera.fps))

    @property
    def derived_dir(self) -> Path:
        return self.path / DERIVED_DIR

    @property
    def truth_dir(self) -> Path:
        return self.path / TRUTH_DIR

    @property
    def has_truth(self) -> bool:
        return (self.path / TRUTH_DIR).is_dir()

    @property
    def model_dir(self) -> Path | None:
        """The object's ``model_dir`` of the metadata as a path: a relative one is relative to
        the trial folder (a dataset carried with its models); when nothing is there, relative
        to the working directory, as trials written by older vtbench versions meant it."""
        return resolve_model_dir(self.path, self.meta.object.model_dir)

    def event_t_ns(self, name: str) -> int | None:
        """Time of the first event called ``name``, or None."""
        for e in self.events:
            if e.name == name:
                return e.t_ns
        return None

    def frame_path(self, i: int) -> Path:
        return self.path / FRAMES_DIR / self.frame_files[i]

    def frame(self, i: int) -> NDArray[np.uint8]:
        """Frame ``i`` as an (H, W, 3) BGR uint8 image; raises VtbenchError if unreadable.

        The PNG's chunks are checked (CRCs included, ~5 % of the decoding cost) before it is
        decoded, so a corrupt file is reported here, in one line, and libpng never prints.
        """
        cam = self.meta.camera
        return read_image(self.frame_path(i), f"frame {i}", size=(cam.width, cam.height))

    def __repr__(self) -> str:
        return f"Trial({self.trial_id!r}, {self.n_frames} frames, {len(self.hand)} hand samples)"


# --------------------------------------------------------------------------------------------
# loading and validation
# --------------------------------------------------------------------------------------------


#: the largest tag edge (m) and tag offset from its mount (m) a hand-held rig has: a larger value is
#: a unit mistake (mm for m), and 1e300 breaks the geometry
MAX_TAG_SIZE_M = 1.0
MAX_MOUNT_OFFSET_M = 1.0
#: the field of view (deg) a camera's focal lengths may give across the image: outside it K is
#: not in pixels of this resolution (and a focal length of 1e-300 or 1e300 px breaks the geometry)
FOV_RANGE_DEG = (0.1, 179.0)


def resolve_model_dir(trial_dir: Path, model_dir: str | None) -> Path | None:
    """``object.model_dir`` of a trial's metadata as a path (:attr:`Trial.model_dir`)."""
    if model_dir is None:
        return None
    p = Path(model_dir).expanduser()
    if p.is_absolute() or not (trial_dir / p).exists() and p.exists():
        return p
    return trial_dir / p


def _focal_range(size_px: float) -> tuple[float, float]:
    """The focal lengths (px) that give a field of view in :data:`FOV_RANGE_DEG` across ``size_px``."""
    lo_deg, hi_deg = FOV_RANGE_DEG
    return (size_px / (2 * math.tan(math.radians(hi_deg) / 2)), size_px / (2 * math.tan(math.radians(lo_deg) / 2)))


def _req(d: dict[str, Any], key: str, where: str | Path) -> Any:
    if not isinstance(d, dict) or key not in d:
        raise VtbenchError(f"required field {key!r} is missing", where)
    return d[key]


#: other tools' names of vtbench's fields (ROS CameraInfo, OpenCV's calibration files)
_FIELD_ALIASES = {"D": "dist", "d": "dist", "distortion": "dist", "distortion_coefficients": "dist", "k": "K",
                  "camera_matrix": "K", "intrinsics": "K", "size": "size_m", "tag_size": "size_m"}


def _known_keys(d: dict[str, Any], known: Sequence[str], what: str, where: str | Path,
                free_form: str = "free-form information goes in meta.json's extra") -> None:
    """Every key of ``d`` (the object ``what`` of a metadata or tag file) is one of ``known``: a
    misspelt optional field (``contact_treshold``) or one vtbench does not model (a camera's
    ``distortion_model: equidistant``) would be ignored without a word; VtbenchError naming it."""
    unknown = [k for k in d if k not in known]
    if unknown:
        import difflib

        k = unknown[0]
        close = [_FIELD_ALIASES[k]] if _FIELD_ALIASES.get(k) in known else difflib.get_close_matches(str(k), known, n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise VtbenchError(f"{what} has an unknown field {k!r} ({hint}its fields: {', '.join(known)}); {free_form}",
                           where)


def _number(v: Any, what: str, where: str | Path, *, integer: bool = False) -> float:
    """``v`` as a finite number (an integer if ``integer``); else a VtbenchError quoting it."""
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    if not ok or (integer and float(v) != int(v)):
        raise VtbenchError(f"{what} must be {'an integer' if integer else 'a number'}, got {v!r}", where)
    return float(v)


def _matrix(v: Any, what: str, shape: tuple[int, ...] | None, where: str | Path) -> NDArray[np.float64]:
    """``v`` (nested lists of numbers) as a finite float array of ``shape``; else a VtbenchError.
    A None ``shape`` takes a list, or a row or column of one (OpenCV's 1xN ``dist``). Strings and
    booleans are not numbers ("611", true)."""
    try:
        a = np.asarray(v, dtype=float) if _all_numbers(v) else None
    except (TypeError, ValueError, RecursionError):
        a = None
    if a is not None and shape is not None and len(shape) == 2 and a.shape == (shape[0] * shape[1],) \
            and np.all(np.isfinite(a)):
        rows = [v[i : i + shape[1]] for i in range(0, len(v), shape[1])]
        raise VtbenchError(f"{what} must be a {shape[0]}x{shape[1]} matrix, got a list of {a.size} numbers {v}: write"
                           f" it row by row, {rows} (a flat list is row-major, as ROS's CameraInfo K)"[:400], where)
    if a is None or a.ndim == 0 or (shape is None and sum(n > 1 for n in a.shape) > 1) \
            or (shape is not None and a.shape != shape) or not np.all(np.isfinite(a)):
        want = "x".join(map(str, shape)) + " matrix" if shape else "list"
        raise VtbenchError(f"{what} must be a {want} of finite numbers, got {v!r}"[:300], where)
    return a


def _all_numbers(v: Any) -> bool:
    """Whether ``v`` is a number or a (nested) list of numbers, booleans and strings excluded."""
    if isinstance(v, np.ndarray):
        return v.dtype.kind in "iuf"
    if isinstance(v, (list, tuple)):
        return all(_all_numbers(x) for x in v)
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def _check_rigid(T: NDArray[np.float64], what: str, where: str | Path) -> None:
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise VtbenchError(f"{what} must be a finite 4x4 matrix, got shape {T.shape}", where)
    why = rigid_problem(T)
    if why:
        raise VtbenchError(f"{what} is not a rigid transform: {why}", where)


def rigid_problem(T: NDArray[np.float64], atol: float = 1e-5) -> str | None:
    """Why the finite 4x4 ``T`` is not a rigid transform (its rotation part orthonormal within
    ``atol`` with determinant +1, its last row 0 0 0 1), quoting the numbers; None if it is."""
    R = np.asarray(T, dtype=float)[:3, :3]
    orthonormal = bool(np.allclose(R @ R.T, np.eye(3), atol=atol))
    det = float(np.linalg.det(R))
    if orthonormal and det < 0:
        return (f"its rotation part has determinant {det:.3g}, a reflection (one axis flipped: a left-handed frame);"
                " negate one axis (column) so that the axes follow the right-hand rule")
    if not orthonormal or not np.isclose(det, 1.0, atol=atol):
        dev = float(np.max(np.abs(R @ R.T - np.eye(3))))
        rows = [[round(x, 6) for x in r] for r in R.tolist()]
        return (f"its rotation part {rows} is not orthonormal (R R^T differs from the identity by up to {dev:.2g}):"
                " write each entry to 6 digits or more, with unit-length, mutually perpendicular rows")
    if not np.allclose(T[3], [0, 0, 0, 1]):
        return f"its last row must be [0, 0, 0, 1], got {np.asarray(T)[3].tolist()}"
    return None


def read_json(path: Path, *, damaged: str = "") -> Any:
    """The JSON value in ``path``. ``damaged``: for a derived file, the command that writes it
    again, named when the file is there but cannot be read ("...: the file is damaged; <it>")."""
    if not path.is_file():
        raise VtbenchError("is a folder, not a file" if path.is_dir() else "file is missing", path)
    try:
        text = read_text(path)
        if not text.strip():
            raise VtbenchError("file is empty (JSON expected)")
        return json.loads(text)
    except VtbenchError as e:
        why = e.message
    except json.JSONDecodeError as e:
        why = f"bad JSON at line {e.lineno} column {e.colno}: {e.msg}"
    except RecursionError:
        why = "bad JSON: nested too deeply"
    raise VtbenchError(f"{why}: the file is damaged; {damaged}" if damaged else why, path)


def read_csv_table(
    path: Path, columns: Sequence[str], *, allow_partial_tail: bool = False, numeric: Iterable[str] = ()
) -> dict[str, list[str]]:
    """Read a CSV whose header has exactly ``columns`` (in any order; vtbench writes them in
    this order), as column -> list of strings. A UTF-8 byte-order mark, CRLF line ends, spaces
    after the commas and empty lines at the end are accepted. With ``allow_partial_tail`` a
    last line cut short (a crash mid-write) is dropped."""
    text = read_text(path, newline="")
    partial = bool(text) and not text.endswith("\n")
    try:
        rows = list(csv.reader(text.splitlines(), skipinitialspace=True))  # "a, b" as spreadsheets write it
    except csv.Error as e:
        raise VtbenchError(f"not a CSV file ({e})", path) from None
    while rows and not rows[-1]:
        rows.pop()  # empty lines at the end
    if not rows:
        raise VtbenchError(f"file is empty; expected header {','.join(columns)}", path)
    header = [h.strip() for h in rows[0]]
    if len(columns) > 1:
        check_field_separator(header, path, len(columns) - 1, f" (header {','.join(columns)[:80]}...)")
    if sorted(header) != sorted(columns):
        missing = [c for c in columns if c not in header]
        extra = [c for c in header if c not in columns]
        detail = []
        if missing:
            detail.append(f"missing {missing[:5]}{'...' if len(missing) > 5 else ''}")
        if extra:
            detail.append(f"unexpected {extra[:5]}{'...' if len(extra) > 5 else ''}")
        if not detail:
            dup = sorted({c for c in header if header.count(c) > 1})
            detail.append(f"duplicated {dup[:5]}")
        raise VtbenchError(f"wrong columns: {'; '.join(detail)}", path)
    body = rows[1:]
    if partial and allow_partial_tail and body:
        # a line without its newline was cut mid-write (even if its field count looks right)
        body = body[:-1]
    cols = [(header.index(c), c) for c in columns]
    out: dict[str, list[str]] = {c: [] for c in columns}
    for lineno, row in enumerate(body, start=2):
        if len(row) != len(columns):
            torn = partial and lineno == len(body) + 1
            raise VtbenchError(f"line {lineno} has {len(row)} fields, expected {len(columns)}"
                               + (" (the last line is cut short, no newline at its end: an interrupted write?)"
                                  if torn else ""), path)
        for j, c in cols:
            out[c].append(row[j])
    return out


def check_field_separator(header: Sequence[str], path: Path, min_count: int = 1, detail: str = "") -> None:
    """A CSV header read as one field (``header``, the parsed header row) that holds at least
    ``min_count`` semicolons, tabs or bars was written with that separator (a spreadsheet's
    locale): VtbenchError saying so (``detail`` appended to the message), else nothing."""
    if len(header) != 1:
        return
    for sep, name in ((";", "semicolons"), ("\t", "tabs"), ("|", "bars")):
        if header[0].count(sep) >= min_count:
            raise VtbenchError(f"the fields are separated by {name} ({sep!r}), not commas: save the file as CSV with"
                               f" ',' between fields and '.' as the decimal point{detail}", path)


def ends_with_newline(path: Path) -> bool:
    """Whether the file ``path`` is empty or ends with a newline, as every CSV vtbench writes
    does: one that does not was cut short (a truncated copy, a full disk)."""
    try:
        with open(path, "rb") as fh:
            if fh.seek(0, os.SEEK_END) == 0:
                return True
            fh.seek(-1, os.SEEK_END)
            return fh.read(1) == b"\n"
    except OSError:
        return True  # not readable: the reader that follows says so


def _floats(values: list[str], col: str, path: Path) -> NDArray[np.float64]:
    try:
        a = np.array(values, dtype=float)
    except ValueError:
        i, bad = next((i, v) for i, v in enumerate(values) if not _is_float(v))
        what = "an empty field" if not bad.strip() else f"a non-number {bad!r}"
        hint = "; contact flags are 0 or 1" if bad.strip().lower() in ("true", "false") and "c_" in col else ""
        raise VtbenchError(f"column {col!r} has {what} at data row {i + 1}{hint}", path) from None
    if not np.all(np.isfinite(a)):
        i = int(np.flatnonzero(~np.isfinite(a))[0])
        raise VtbenchError(f"column {col!r} has {values[i]!r} (NaN or infinite) at data row {i + 1}", path)
    return a


_INT_RE = re.compile(r"[+-]?[0-9]+")


def int_column(values: list[str], col: str, path: Path) -> NDArray[np.int64]:
    """``values`` as int64: plain decimal integers (optional sign, ASCII digits) in range; else a
    VtbenchError quoting the first bad one (with a hint when it looks like seconds)."""
    unit = " (nanoseconds)" if col == "t_ns" else ""
    out = np.empty(len(values), dtype=np.int64)
    for i, v in enumerate(values):
        if not _INT_RE.fullmatch(v.strip()):
            hint = ""
            if col.startswith("t_") and _is_float(v) and any(ch in v for ch in ".eE") and abs(float(v)) < 1e7:
                hint = f"; {v.strip()!r} looks like seconds: write integer nanoseconds (seconds x 1e9)"
            elif _is_float(v) and math.isfinite(float(v)) and any(ch in v for ch in ".eE"):
                hint = (f"; write it as a plain integer ({int(float(v))}?), not in floating-point notation, which"
                        " rounds nanoseconds (a spreadsheet's or pandas' float column?)")
            raise VtbenchError(f"column {col!r} must hold integers{unit}, got {v!r} at data row {i + 1}{hint}", path)
        x = int(v)
        if not -(2**63) <= x < 2**63:
            raise VtbenchError(f"column {col!r} has {v!r} at data row {i + 1}, out of the 64-bit integer range{unit}",
                               path)
        out[i] = x
    return out


def _is_float(v: str) -> bool:
    try:
        float(v)
        return True
    except ValueError:
        return False


def _check_increasing(t: NDArray[np.int64], path: Path, what: str = "t_ns") -> None:
    if len(t) > 1:
        d = np.diff(t)
        if np.any(d <= 0):
            i = int(np.flatnonzero(d <= 0)[0])
            why = ("the same time twice: a duplicated row? remove it" if t[i + 1] == t[i]
                   else "an earlier time: rows out of order? sort them by time")
            raise VtbenchError(
                f"{what} is not strictly increasing: data row {i + 2} has {t[i + 1]} after {t[i]} ({why};"
                " timestamps must be integer nanoseconds on one clock)",
                path,
            )


def open_video_file(path: str | Path) -> Any:
    """``cv2.VideoCapture`` of a video file, with FFmpeg alone when this OpenCV has it. After
    FFmpeg fails on a damaged file OpenCV tries its own AVI reader, which prints lines such as
    "Unexpected element. Expected: LIST" on stderr beside vtbench's one-line error (FFmpeg's
    own lines are silenced by the CLI, ``OPENCV_FFMPEG_LOGLEVEL``); OpenCV's log, which warns
    that FFmpeg "can't be used to capture by name" when it fails, is silenced while opening.
    The caller reports a file that did not open (``isOpened()``)."""
    import cv2

    if not cv2.videoio_registry.hasBackend(cv2.CAP_FFMPEG):  # pragma: no cover - OpenCV built without FFmpeg
        return cv2.VideoCapture(str(path))
    log = cv2.utils.logging
    level = log.getLogLevel()
    log.setLogLevel(log.LOG_LEVEL_SILENT)
    try:
        return cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    finally:
        log.setLogLevel(level)


def read_image(path: Path, what: str = "image", *, size: tuple[int, int] | None = None,
               flags: int | None = None) -> NDArray[Any]:
    """The image file ``path`` decoded with OpenCV (default: (H, W, 3) 8-bit BGR; ``flags`` as
    for ``cv2.imdecode``). A PNG is checked first (:func:`png_problem`, CRCs included: ~5 % of
    the decoding cost), so a corrupt one is a one-line VtbenchError naming the file and libpng
    never prints its own line."""
    try:
        data = path.read_bytes()
    except OSError as e:
        raise VtbenchError(f"{what} is unreadable ({e.strerror})", path) from None
    return decode_image(data, what, path, size=size, flags=flags)


def decode_image(data: bytes, what: str = "image", path: Path | None = None, *,
                 size: tuple[int, int] | None = None, flags: int | None = None) -> NDArray[Any]:
    """:func:`read_image` of bytes already in memory (``path``, if any, is named in errors)."""
    import cv2

    why = None
    if not data:  # OpenCV asserts on an empty buffer (an internal cv2.error)
        raise VtbenchError(f"{what} is unreadable (the file is empty, 0 bytes)", path)
    if data[:8] == PNG_SIGNATURE or size is not None:
        why = png_problem(data, *(size or (None, None)))
    img = None if why else cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR if flags is None else flags)
    if img is None:
        raise VtbenchError(f"{what} is unreadable ({why or 'not an image OpenCV can decode'})", path)
    return img


#: the first bytes of the image files a frame may be instead of a PNG (named in the message)
_IMAGE_MAGIC = ((b"\xff\xd8\xff", "JPEG"), (b"BM", "BMP"), (b"II*\x00", "TIFF"), (b"MM\x00*", "TIFF"),
                (b"GIF8", "GIF"), (b"RIFF", "RIFF (WebP?)"))

PngChunk = tuple[bytes, int, int]  # (type, start, end) of a chunk's data in the file's bytes


def png_chunks(data: bytes, *, crc: bool = True) -> tuple[list[PngChunk], str | None]:
    """Walk a PNG's chunks: (the chunks read, None) if ``data`` is a whole PNG (signature,
    IHDR first, an IDAT, every chunk complete, IEND last at the very end and, with ``crc``,
    every CRC-32 right), else (the chunks read so far, why not). The one PNG check of vtbench
    (frames on loading and reading, ``record --repair``)."""
    import zlib

    if not data.startswith(PNG_SIGNATURE):
        kind = next((name for magic, name in _IMAGE_MAGIC if data.startswith(magic)), None)
        return [], f"a {kind} file, not a PNG" if kind else "not a PNG file"
    view = memoryview(data)  # CRCs over slices without copying them
    out: list[PngChunk] = []
    i, n = len(PNG_SIGNATURE), len(data)
    while i + 12 <= n:
        end = i + 8 + int.from_bytes(data[i : i + 4], "big")
        if end + 4 > n:
            break
        ctype = bytes(data[i + 4 : i + 8])
        if crc and zlib.crc32(view[i + 4 : end]) != int.from_bytes(data[end : end + 4], "big"):
            return out, f"chunk {ctype.decode('latin-1')!r} fails its CRC: the file is corrupt"
        out.append((ctype, i + 8, end))
        i = end + 4
        if ctype == b"IEND":
            break
    types = [c for c, _, _ in out]
    if not types or types[0] != b"IHDR":
        return out, "not a PNG file (no IHDR chunk first)"
    if types[-1] != b"IEND":
        return out, f"truncated at {n} bytes (no IEND chunk)"
    if b"IDAT" not in types:
        return out, "no image data (no IDAT chunk)"
    if i != n:
        return out, f"{n - i} stray bytes after the IEND chunk"
    return out, None


def png_problem(data: bytes | Path, width: int | None, height: int | None, *, crc: bool = True) -> str | None:
    """Why the PNG ``data`` (bytes or a file) is not a readable ``width x height`` image, or
    None (:func:`png_chunks`; a None size is not checked)."""
    if isinstance(data, Path):
        try:
            data = data.read_bytes()
        except OSError as e:  # a folder or a dangling link named like a frame
            return f"cannot read it: {e.strerror.lower() if e.strerror else type(e).__name__}"
    return _png_check(data, width, height, crc)[1]


def _png_check(data: bytes, width: int | None, height: int | None, crc: bool) -> tuple[list[PngChunk], str | None]:
    """:func:`png_chunks` of ``data`` and why it is not a readable ``width x height`` PNG (None: it is)."""
    chunks, why = png_chunks(data, crc=crc)
    if why is None and width is not None:
        a = chunks[0][1]
        w, h = int.from_bytes(data[a : a + 4], "big"), int.from_bytes(data[a + 4 : a + 8], "big")
        if (w, h) != (width, height):
            why = f"{w}x{h} pixels, metadata says {width}x{height}"
    return chunks, why


def png_frame_time(data: bytes, chunks: list[PngChunk] | None = None) -> int | None:
    """The trial-clock time in a frame PNG's ``vtbench.t_ns`` chunk (:func:`write_frame_file`),
    or None (a frame written by other means, or not a complete PNG; ``chunks``: those of
    :func:`png_chunks`, if already known)."""
    if chunks is None:
        chunks, why = png_chunks(data)
        if why is not None:
            return None
    for ctype, a, b in chunks:
        if ctype == b"tEXt":
            key, _, value = data[a:b].partition(b"\x00")
            if key == PNG_TIME_KEY and value.isdigit():
                return int(value)
    return None


def _scan_frames(trial: Trial, crc: bool) -> tuple[list[tuple[int, str]], list[tuple[int, int]]]:
    """One read of every frame file: (index, why) of those that are not a readable PNG of the
    metadata's size, and (index, t_ns) of the readable ones whose own ``vtbench.t_ns`` chunk
    differs from their row in ``camera/timestamps.csv``."""
    cam = trial.meta.camera
    bad: list[tuple[int, str]] = []
    moved: list[tuple[int, int]] = []
    for i in range(trial.n_frames):
        try:
            data = trial.frame_path(i).read_bytes()
        except OSError as e:  # a folder or a dangling link named like a frame
            bad.append((i, f"cannot read it: {e.strerror.lower() if e.strerror else type(e).__name__}"))
            continue
        chunks, why = _png_check(data, cam.width, cam.height, crc)
        if why:
            bad.append((i, why))
        elif (t := png_frame_time(data, chunks)) is not None and t != int(trial.frame_t_ns[i]):
            moved.append((i, t))
    return bad, moved


def _unreadable_fix(trial: Trial, bad: list[tuple[int, str]]) -> str:
    """What to do about the unreadable frames ``bad`` ((index, why), from :func:`_scan_frames`):
    restore them, unless every frame is another image format (convert them) or every frame has
    the same other size (the metadata's camera is for another resolution)."""
    whys = {why for _, why in bad}
    if len(bad) == trial.n_frames and len(whys) == 1:
        why = next(iter(whys))
        if why.endswith(", not a PNG"):
            return ("frames are lossless PNG files: make the trial from these images with `vtbench import frames"
                    " FOLDER`, which converts them")
        if ", metadata says " in why:
            return (f"every frame is {why.split(' ')[0]}: {META_FILE}'s camera width, height and K are for another"
                    " resolution; give the calibration of this one")
    return "restore them from the recording"


def frame_problems(trial: Trial, *, crc: bool = False) -> list[tuple[int, str]]:
    """(index, why) of every frame of ``trial`` that is not a readable PNG of the metadata's
    size (:func:`png_problem`; without ``crc`` only the structure)."""
    return _scan_frames(trial, crc)[0]


def check_frames_readable(trial: Trial, *, crc: bool = False) -> Trial:
    """The one unreadable-frame rule (docs/trial-format.md): a trial with a frame that is not
    a readable PNG is invalid; VtbenchError naming the first such file and the count. In the
    same read, each frame file that carries its time (``vtbench.t_ns``, written with it) must
    be listed in ``camera/timestamps.csv`` at that time: rows edited, or files swapped or
    renamed, would pair every frame with another's time and pose."""
    bad, moved = _scan_frames(trial, crc)
    if bad:
        i, why = bad[0]
        raise VtbenchError(f"frame {i} is unreadable ({why}); {len(bad)} of {trial.n_frames} frames unreadable"
                           f" ({_unreadable_fix(trial, bad)}, see docs/trial-format.md)", trial.frame_path(i))
    if moved:
        i, t = moved[0]
        raise VtbenchError(f"frame {i} was taken at t_ns={t} (its vtbench.t_ns chunk) but {FRAME_TIMES_FILE} lists it at"
                           f" t_ns={int(trial.frame_t_ns[i])}; {len(moved)} of {trial.n_frames} frames disagree (rows"
                           f" edited, or files swapped or renamed): restore {FRAME_TIMES_FILE} and the frames from the"
                           " recording", trial.frame_path(i))
    return trial


def check_trial_object(trial: Trial) -> None:
    """The object of ``trial``'s metadata must be one the registry knows (``vtbench objects
    list``) or have its ``model_dir``; a VtbenchError naming meta.json otherwise."""
    o = trial.meta.object
    md = trial.model_dir
    if md is not None and not md.exists():
        raise VtbenchError(f"object.model_dir {o.model_dir!r} does not exist (a model folder or mesh file, relative"
                           " to the trial folder or absolute): fix the path, or set it to null to use the registry's"
                           f" {o.name!r}", trial.path / META_FILE)
    if not is_known_name(o.name, md):
        known = ", ".join(i.name for i in list_objects())
        raise VtbenchError(f"object.name {o.name!r} is not in the object registry (known: {known});"
                           " fix the name or add object.model_dir", trial.path / META_FILE)


def trial_object(trial: Trial) -> ObjectModel:
    """The object model of ``trial``'s metadata, loaded once per process (:func:`get_object`),
    after :func:`check_trial_object`: an unknown object is refused naming meta.json."""
    check_trial_object(trial)
    return get_object(trial.meta.object.name, model_dir=trial.model_dir)


def load_meta(trial_dir: str | Path) -> TrialMeta:
    path = Path(trial_dir) / META_FILE
    return TrialMeta.from_json(read_json(path), path)


def load_hand(path: Path, *, allow_partial_tail: bool = False) -> HandStream:
    tab = read_csv_table(path, HAND_COLUMNS, allow_partial_tail=allow_partial_tail)
    t = int_column(tab["t_ns"], "t_ns", path)
    _check_increasing(t, path)
    n = len(t)

    def block(cols: Sequence[str]) -> NDArray[np.float64]:
        return np.stack([_floats(tab[c], c, path) for c in cols], axis=1) if n else np.zeros((0, len(cols)))

    joints = block(JOINT_COLUMNS)
    check_joint_angles(joints, path)
    contact = block(CONTACT_COLUMNS)
    if n and not np.all(np.isin(contact, (0.0, 1.0))):
        r, c = (int(x[0]) for x in np.nonzero(~np.isin(contact, (0.0, 1.0))))
        raise VtbenchError(f"contact columns c_* must hold 0 or 1: {CONTACT_COLUMNS[c]!r} has"
                           f" {tab[CONTACT_COLUMNS[c]][r]!r} at data row {r + 1}", path)
    return HandStream(
        t_ns=t,
        preshape=joints[:, 0],
        proximal=joints[:, 1::2],
        distal=joints[:, 2::2],
        pressure=block(PRESSURE_COLUMNS),
        contact=contact.astype(bool),
    )


#: no ReFlex joint turns further than this (rad; the fingers' range is about 0..3): a larger angle is
#: in degrees (or another unit), which the hand model would read as turns past a full circle
MAX_JOINT_RAD = 2 * math.pi


def check_joint_angles(joints: NDArray[np.float64], path: str | Path) -> None:
    """``joints`` (N, 7) in :data:`JOINT_COLUMNS` order must be radians within +-2 pi; else a
    VtbenchError quoting the largest, with the hint that it looks like degrees."""
    if joints.size == 0:
        return
    r, c = np.unravel_index(int(np.argmax(np.abs(joints))), joints.shape)
    v = float(joints[r, c])
    if abs(v) > MAX_JOINT_RAD:
        raise VtbenchError(f"column {JOINT_COLUMNS[c]!r} has {v:g} at data row {r + 1}: joint angles are radians, within"
                           f" +-{MAX_JOINT_RAD:.4g}{' (it looks like degrees: divide by 57.3)' if abs(v) <= 360 else ''}",
                           path)


def load_events(path: Path, *, allow_partial_tail: bool = False) -> list[Event]:
    tab = read_csv_table(path, EVENT_COLUMNS, allow_partial_tail=allow_partial_tail)
    t = int_column(tab["t_ns"], "t_ns", path)
    if len(t) > 1 and np.any(np.diff(t) < 0):
        i = int(np.flatnonzero(np.diff(t) < 0)[0])
        names = list(tab["event"])
        raise VtbenchError(f"events are not in time order: data row {i + 2} ({names[i + 1]}, t_ns={t[i + 1]}) comes"
                           f" after row {i + 1} ({names[i]}, t_ns={t[i]}); sort the rows by t_ns", path)
    names = [n.strip() for n in tab["event"]]  # "close_command " as a spreadsheet may save it
    for i, name in enumerate(names):
        if name not in KNOWN_EVENTS:
            import difflib

            close = difflib.get_close_matches(name.lower(), KNOWN_EVENTS, n=1, cutoff=0.5)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise VtbenchError(f"unknown event {tab['event'][i]!r} at data row {i + 1} ({hint}known events, lower case:"
                               f" {', '.join(KNOWN_EVENTS)})", path)
    events = [Event(int(a), b) for a, b in zip(t, names)]
    first = {e.name: e.t_ns for e in reversed(events)}
    if "open_command" in first and "close_command" in first and first["open_command"] < first["close_command"]:
        raise VtbenchError(f"open_command at t_ns={first['open_command']} comes before close_command at"
                           f" t_ns={first['close_command']}: the hand must close before it opens", path)
    return events


GRASP_EVENTS = ("close_command", "first_contact", "open_command")
#: how far (ns) a grasp event may lie outside the streams (a command sent just before the first
#: frame arrived, or as the camera stopped)
EVENT_SLACK_NS = 1_000_000_000


def check_events_in_streams(events: Sequence[Event], frame_t: NDArray[np.int64], hand_t: NDArray[np.int64],
                            where: str | Path) -> None:
    """The grasp events (commands, first contact) of a complete trial lie within the time its
    streams span, give or take :data:`EVENT_SLACK_NS`: one further out (an events file on
    another clock or in other units) would leave the grasp without samples; VtbenchError with
    both ranges. ``start`` and ``stop`` may lie anywhere."""
    spans = [(int(a[0]), int(a[-1])) for a in (frame_t, hand_t) if len(a)]
    if not spans:
        return
    t0, t1 = min(a for a, _ in spans), max(b for _, b in spans)
    grasp = sorted(e.t_ns for e in events if e.name in GRASP_EVENTS)
    # commands and contacts of a grasp lie tens of ms apart at least; within 1 us of each other
    # over streams of a tenth of a second or more they were written in seconds or milliseconds
    if len(grasp) >= 2 and grasp[-1] - grasp[0] < 1_000 and t1 - t0 > 100_000_000:
        raise VtbenchError(f"the grasp events lie within {grasp[-1] - grasp[0]} ns of each other (t_ns {grasp[0]}.."
                           f"{grasp[-1]}) in streams of {(t1 - t0) / 1e9:.3g} s: event times must be integer nanoseconds"
                           " (seconds x 1e9), not seconds or milliseconds", where)
    for e in events:
        if e.name in GRASP_EVENTS and not t0 - EVENT_SLACK_NS <= e.t_ns <= t1 + EVENT_SLACK_NS:
            raise VtbenchError(f"{e.name} at t_ns={e.t_ns} is more than {EVENT_SLACK_NS / 1e9:g} s outside the trial's"
                               f" streams, t_ns {t0}..{t1} ({(t1 - t0) / 1e9:.3g} s, camera and hand): event times"
                               " must be integer nanoseconds on the streams' clock", where)


def load_trial(trial_dir: str | Path, *, check_frames: bool = True) -> Trial:
    """Load and validate a trial folder (see ``docs/trial-format.md``). With ``check_frames``
    every listed frame must exist and be a complete PNG of the metadata's size
    (:func:`check_frames_readable`, structure only; CRCs are checked when a frame is read).

    A trial whose metadata says ``status: recording`` (a recorder that was killed) is read up
    to its last complete line; frames listed but missing on disk at the end are dropped.
    """
    root = Path(trial_dir)
    if not root.is_dir():
        raise VtbenchError("trial folder does not exist", root)
    meta = load_meta(root)
    partial = meta.status == "recording"

    ft_path = root / FRAME_TIMES_FILE
    tab = read_csv_table(ft_path, FRAME_TIME_COLUMNS, allow_partial_tail=partial)
    frames = int_column(tab["frame"], "frame", ft_path)
    t_frames = int_column(tab["t_ns"], "t_ns", ft_path)
    files = list(tab["file"])
    if len(frames) and not np.array_equal(frames, np.arange(len(frames))):
        i = int(np.flatnonzero(frames != np.arange(len(frames)))[0])
        raise VtbenchError(f"frame numbers must run 0, 1, 2, ...; data row {i + 1} has {frames[i]}", ft_path)
    _check_increasing(t_frames, ft_path)
    seen: dict[str, int] = {}
    for i, f in enumerate(files):
        if f in seen:
            raise VtbenchError(f"file {f!r} is listed twice (frames {seen[f]} and {i}); every frame has its own file",
                               ft_path)
        seen[f] = i
    if check_frames:
        fdir = root / FRAMES_DIR
        present = set(os.listdir(fdir)) if fdir.is_dir() else set()
        missing = [f for f in files if f not in present]
        if partial:
            # drop a tail of listed-but-absent frames (crash between the two writes)
            while files and files[-1] not in present:
                files.pop()
            t_frames = t_frames[: len(files)]
            missing = [f for f in files if f not in present]
        if missing:
            folded = {f.lower(): f for f in present}
            other = folded.get(missing[0].lower())
            hint = (f"; on disk as {other!r}: file names are case-sensitive, list them as they are named"
                    if other else "")
            raise VtbenchError(
                f"frame count mismatch: {len(files)} frames listed, {len(missing)} missing on disk"
                f" (first: {missing[0]}){hint}",
                fdir,
            )
        unlisted = sorted(f for f in present - seen.keys() if f.lower().endswith(".png") and not f.startswith("."))
        if unlisted and not partial:
            raise VtbenchError(
                f"frame count mismatch: {len(files)} frames listed in {FRAME_TIMES_FILE}, {len(unlisted)} more PNG"
                f" file(s) on disk (first: {unlisted[0]}); restore the missing rows of {FRAME_TIMES_FILE}"
                " or remove the files", fdir)
    if len(files) == 0:
        raise VtbenchError("the camera stream has no frames", ft_path)

    hand = load_hand(root / HAND_FILE, allow_partial_tail=partial)
    check_same_clock(hand.t_ns, t_frames, root / HAND_FILE, camera_where=ft_path)
    ev_path = root / EVENTS_FILE
    if ev_path.is_symlink() and not ev_path.exists():  # not "no events file": a link to a file not there
        raise VtbenchError(f"is a link to {os.readlink(ev_path)!r}, which does not exist: restore the file it points"
                           " to, or remove the link if the trial has no events", ev_path)
    events = load_events(ev_path, allow_partial_tail=partial) if ev_path.exists() else []
    if not partial:
        check_events_in_streams(events, t_frames, hand.t_ns, ev_path)
    trial = Trial(root, meta, t_frames, files, hand, events)
    if check_frames:
        check_frames_readable(trial)
    return trial


def check_same_clock(hand_t: NDArray[np.int64], frame_t: NDArray[np.int64], where: str | Path,
                     camera: str = FRAME_TIMES_FILE, camera_where: str | Path | None = None) -> None:
    """The hand and the camera share one nanosecond clock: a hand stream wholly outside the
    camera's time range, or spanning a time a thousand (or million, billion) times longer or
    shorter, is a clock or unit mistake; VtbenchError naming ``where`` with both ranges
    (``camera`` says where the frame times come from). For a unit mistake, the file named is
    the stream whose median interval no camera or hand has (under 0.1 ms or over 10 s between
    samples): ``camera_where`` when it is the camera's (and given), else ``where``."""
    if len(hand_t) == 0 or len(frame_t) == 0:
        return
    h0, h1, c0, c1 = int(hand_t[0]), int(hand_t[-1]), int(frame_t[0]), int(frame_t[-1])
    ranges = (f"hand t_ns {h0}..{h1} ({(h1 - h0) / 1e9:.3g} s), camera t_ns {c0}..{c1} ({(c1 - c0) / 1e9:.3g} s,"
              f" {camera})")
    fix = "both must be integer nanoseconds on the trial's one clock"
    if h1 < c0 or h0 > c1:
        raise VtbenchError(f"the hand samples do not overlap the camera frames in time: {ranges}; {fix}", where)
    if len(hand_t) >= 3 and len(frame_t) >= 3 and h1 > h0 and c1 > c0:
        ratio = (c1 - c0) / (h1 - h0)
        for factor in (1e3, 1e6, 1e9):
            for r, longer in ((ratio, "camera"), (1 / ratio, "hand")):
                if factor / 3 <= r <= factor * 3:
                    odd = [name for name, t in (("camera", frame_t), ("hand", hand_t))
                           if not 1e5 <= float(np.median(np.diff(t))) <= 1e10]
                    which = f"the {odd[0]} stream is not" if len(odd) == 1 else "one of them is not"
                    blame = camera_where if odd == ["camera"] and camera_where is not None else where
                    raise VtbenchError(f"the {longer} stream spans ~{factor:.0e} times as long as the other: {ranges};"
                                       f" {which} in nanoseconds; {fix}", blame)


def check_out_not_raw(out: str | Path, trial_dirs: Iterable[str | Path], what: str = "--out") -> None:
    """An output path of a command that reads ``trial_dirs`` must not lie in one of them outside
    its ``derived/`` (the trial folder itself, ``camera/``, ``hand/``, ``meta.json``, ...): raw
    recordings are never written. A VtbenchError naming ``out`` and the trial otherwise."""
    o = Path(out).absolute().resolve()
    for t in trial_dirs:
        r = Path(t).absolute().resolve()
        if o != r and r not in o.parents:
            continue
        d = r / DERIVED_DIR
        if o == d or d in o.parents:
            continue
        raise VtbenchError(f"{what} lies in the trial folder {t}, whose files outside derived/ are its raw recording"
                           " (never written by vtbench): choose a path outside the trial, or under its derived/", out)


def is_trial_dir(path: str | Path) -> bool:
    """A folder with ``meta.json``, or with the raw streams of a trial (whose metadata may be lost)."""
    p = Path(path)
    return (p / META_FILE).is_file() or (p / "camera").is_dir() or (p / "hand").is_dir()


def find_trials(root: str | Path) -> list[Path]:
    """Trial folders at or below ``root`` (a trial, a dataset folder, or a manifest's folder),
    sorted by path (a dataset's ``manifest.toml`` is not read here)."""
    root = Path(root)
    if not root.exists():
        raise VtbenchError("path does not exist", root)
    if is_trial_dir(root):
        return [root]
    out = sorted(_meta_folders(root))
    if not out:
        raise VtbenchError("no trial folders (with meta.json) found here", root)
    check_unique_trial_ids(out)
    return out


def _meta_folders(root: Path) -> set[Path]:
    """The folders at or below ``root`` holding a ``meta.json``, outside ``derived/``, through
    symbolic links too (a dataset assembled from links to the recordings), each real folder once
    (a link back up is not followed round)."""
    out: set[Path] = set()
    seen: set[str] = set()
    for dirpath, dirnames, filenames in os.walk(root, followlinks=True):
        real = os.path.realpath(dirpath)
        if real in seen:
            dirnames[:] = []
            continue
        seen.add(real)
        dirnames[:] = sorted(d for d in dirnames if d != DERIVED_DIR)
        if META_FILE in filenames:
            out.add(Path(dirpath))
    return out


def check_unique_trial_ids(trial_dirs: Sequence[Path]) -> None:
    """The trials of one dataset have distinct ``trial_id`` s (reports, figures and exports are
    keyed and named by them: a folder copied without editing its meta.json would merge two trials'
    rows); VtbenchError naming the second one's meta.json. A meta.json that does not read is
    left to the command, which names its problem with that trial's."""
    seen: dict[str, Path] = {}
    for t in trial_dirs:
        try:
            tid = json.loads(read_text(t / META_FILE)).get("trial_id")
        except (VtbenchError, OSError, ValueError, AttributeError, RecursionError):
            continue
        if not isinstance(tid, str):
            continue
        if tid in seen:
            raise VtbenchError(f"trial_id {tid!r} is also that of {seen[tid]}: trial ids are unique within a dataset"
                               " (rows, figures and exports are named after them; a copied folder?); set each"
                               " trial_id to its folder's name", t / META_FILE)
        seen[tid] = t


# --------------------------------------------------------------------------------------------
# writing raw recordings
# --------------------------------------------------------------------------------------------


def _fmt(v: float) -> str:
    return repr(float(v))


def encode_png(image_bgr: NDArray[np.uint8], level: int = 1) -> bytes:
    """Lossless PNG bytes of an (H, W, 3) BGR image (for :meth:`TrialWriter.add_frame_png`;
    encoding can then happen in another thread or process).

    ``level`` 1 (the default): zlib's run-length strategy with every row filtered "Up". Camera
    frames carry sensor noise that LZ77 matching and libpng's adaptive filter choice spend time
    on for nothing: against level 1 with zlib's and libpng's defaults, 6 % smaller, encoded in
    half the time and decoded in 0.73 of it (docs/performance.md, sixth session). ``level`` 0:
    stored, unfiltered (1.8x larger, the fastest to write and read); 2-9: zlib's full search at
    that level with libpng's adaptive filters (slower, smaller on smooth images). The image data
    goes in IDAT chunks of up to 1 MiB (3 for a 640 x 480 frame instead of 66)."""
    import cv2

    level = int(level)
    params = [cv2.IMWRITE_PNG_COMPRESSION, level, cv2.IMWRITE_PNG_ZLIBBUFFER_SIZE, 1 << 20]
    if level == 0:
        params += [cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_NONE]
    elif level == 1:
        params += [cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_UP]
    ok, buf = cv2.imencode(".png", image_bgr, params)
    if not ok:
        raise VtbenchError(f"cannot encode a frame of shape {np.shape(image_bgr)} as PNG")
    return buf.tobytes()


PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PNG_TIME_KEY = b"vtbench.t_ns"  # tEXt keyword of the frame's trial-clock time in every written PNG


def png_time_chunk(t_ns: int) -> bytes:
    """A PNG ``tEXt`` chunk ``vtbench.t_ns=<t_ns>``: written after ``IHDR`` in every frame, so a
    frame file names its own time and a killed recording's unlisted frames can be listed."""
    import zlib

    body = b"tEXt" + PNG_TIME_KEY + b"\x00" + str(int(t_ns)).encode()
    return (len(body) - 4).to_bytes(4, "big") + body + zlib.crc32(body).to_bytes(4, "big")


def frame_tmp_name(name: str) -> str:
    """The temporary name a frame file is written under before it is renamed to ``name``."""
    return "." + name + ".tmp.png"


def write_frame_file(path: Path, png: bytes, t_ns: int) -> None:
    """Write PNG bytes as frame file ``path``, with its time chunk after ``IHDR``, under a
    temporary name first: ``path`` only ever holds a complete PNG."""
    tmp = path.with_name(frame_tmp_name(path.name))
    view = memoryview(png)
    with open(tmp, "wb") as fh:  # signature + IHDR (33 bytes), the time, the rest
        fh.write(view[:33])
        fh.write(png_time_chunk(t_ns))
        fh.write(view[33:])
    os.replace(tmp, path)


def _open_append(path: Path, header: str) -> int:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_APPEND, 0o644)
    _write_all(fd, header.encode())
    return fd


def _write_all(fd: int, data: bytes | memoryview) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


class TrialWriter:
    """Writes a raw trial folder as data arrives; crash-safe and never overwriting.

    Frames are written as complete PNG files (temporary name, then rename; each carries its
    time in a ``tEXt`` chunk, :func:`png_time_chunk`), then listed in
    ``camera/timestamps.csv``. Every CSV line (frames, hand samples, events) is handed to the
    kernel with one ``os.write`` on an ``O_APPEND`` descriptor as it is added, so a killed
    process loses no line it wrote; the CSVs are fsynced every ``flush_s`` seconds and at each
    event (what survives a power loss). While writing, ``meta.json`` says ``status:
    recording``; :meth:`close` marks it complete. A folder left by a killed writer loads (see
    :func:`load_trial`) and :func:`repair_trial` closes it. Frames and hand samples may be
    added from two different threads. As a context manager it closes the trial when its block
    ends normally; a block left by an exception leaves it ``recording`` (:meth:`abandon`), as a
    killed writer would: a writer that failed half way never marks its trial complete.
    """

    def __init__(self, trial_dir: str | Path, meta: TrialMeta, *, flush_s: float = 0.5, png_level: int = 1):
        self.root = Path(trial_dir)
        if self.root.exists() and any(self.root.iterdir()):
            raise VtbenchError("refusing to overwrite an existing trial folder; choose a new --out", self.root)
        (self.root / FRAMES_DIR).mkdir(parents=True, exist_ok=True)
        (self.root / "hand").mkdir(parents=True, exist_ok=True)
        self.meta = meta
        self.meta.status = "recording"
        if not self.meta.created_utc:
            self.meta.created_utc = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        atomic.write_json(self.root / META_FILE, meta.to_json())
        self._frames = _open_append(self.root / FRAME_TIMES_FILE, ",".join(FRAME_TIME_COLUMNS) + "\n")
        self._hand = _open_append(self.root / HAND_FILE, ",".join(HAND_COLUMNS) + "\n")
        self._events = _open_append(self.root / EVENTS_FILE, ",".join(EVENT_COLUMNS) + "\n")
        self._flush_s = flush_s
        self._last_flush = time.monotonic()
        self._png_level = png_level
        self.n_frames = 0
        self.n_hand = 0
        self._last_frame_t: int | None = None
        self._last_hand_t: int | None = None
        self._closed = False

    def add_frame(self, t_ns: int, image_bgr: NDArray[np.uint8]) -> int:
        """Write one (H, W, 3) BGR frame taken at ``t_ns``; returns its index."""
        return self.add_frame_png(t_ns, encode_png(image_bgr, self._png_level))

    def add_frame_png(self, t_ns: int, png: bytes) -> int:
        """Write one frame already encoded as PNG bytes (e.g. encoded in a worker thread with
        ``cv2.imencode``), taken at ``t_ns``; returns its index. Same guarantees as
        :meth:`add_frame`."""
        t_ns = int(t_ns)
        if self._last_frame_t is not None and t_ns <= self._last_frame_t:
            raise VtbenchError(f"frame time {t_ns} ns is not after the previous {self._last_frame_t} ns", self.root)
        if not bytes(png[:8]) == PNG_SIGNATURE:
            raise VtbenchError("add_frame_png needs PNG-encoded bytes")
        name = f"{self.n_frames:06d}.png"
        write_frame_file(self.root / FRAMES_DIR / name, png, t_ns)
        _write_all(self._frames, f"{self.n_frames},{t_ns},{name}\n".encode())
        self._last_frame_t = t_ns
        self.n_frames += 1
        self._maybe_flush()
        return self.n_frames - 1

    def add_hand(
        self,
        t_ns: int,
        preshape: float,
        proximal: Sequence[float] | NDArray[Any],
        distal: Sequence[float] | NDArray[Any],
        pressure: Sequence[float] | NDArray[Any],
        contact: Sequence[bool] | NDArray[Any],
    ) -> None:
        """Append one hand sample: proximal/distal (3,) rad, pressure/contact (38,)."""
        t_ns = int(t_ns)
        if self._last_hand_t is not None and t_ns <= self._last_hand_t:
            raise VtbenchError(f"hand time {t_ns} ns is not after the previous {self._last_hand_t} ns", self.root)
        if len(proximal) != 3 or len(distal) != 3 or len(pressure) != N_SENSORS or len(contact) != N_SENSORS:
            raise VtbenchError("hand sample needs 3 proximal, 3 distal, 38 pressures and 38 contacts")
        vals = [preshape]
        for k in range(3):
            vals += [proximal[k], distal[k]]
        row = [str(t_ns)] + [_fmt(v) for v in vals] + [_fmt(p) for p in pressure] + ["1" if c else "0" for c in contact]
        _write_all(self._hand, (",".join(row) + "\n").encode())
        self._last_hand_t = t_ns
        self.n_hand += 1
        self._maybe_flush()

    def add_event(self, t_ns: int, name: str) -> None:
        if name not in KNOWN_EVENTS:
            raise VtbenchError(f"unknown event {name!r}; known events: {', '.join(KNOWN_EVENTS)}")
        _write_all(self._events, f"{int(t_ns)},{name}\n".encode())
        self._maybe_flush(force=True)

    def _maybe_flush(self, force: bool = False) -> None:
        now = time.monotonic()
        if force or now - self._last_flush >= self._flush_s:
            self._last_flush = now
            self.flush()

    def flush(self) -> None:
        """fsync the CSVs (lines are in the kernel already; this is for power loss)."""
        for fd in (self._frames, self._hand, self._events):
            os.fsync(fd)

    def close(self) -> None:
        """Flush everything and mark the trial complete."""
        if self._closed:
            return
        self.flush()
        for fd in (self._frames, self._hand, self._events):
            os.close(fd)
        self.meta.status = "complete"
        atomic.write_json(self.root / META_FILE, self.meta.to_json())
        self._closed = True

    @property
    def closed(self) -> bool:
        """True once :meth:`close` or :meth:`abandon` ran."""
        return self._closed

    def abandon(self) -> None:
        """Close the files without marking the trial complete: ``meta.json`` keeps ``status:
        recording``, and the folder is what a killed writer leaves (it loads up to its last
        line; ``vtbench info`` lists it as unclosed)."""
        if self._closed:
            return
        self._closed = True
        for fd in (self._frames, self._hand, self._events):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self) -> TrialWriter:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abandon()


def repair_trial(trial_dir: str | Path) -> Trial:
    """Close a trial left by a killed recorder (:func:`vtbench.record.repair.repair_recording`:
    every complete frame on disk listed, torn lines dropped, a ``stop`` event, ``ended_by:
    repair``). Returns the loaded trial."""
    from vtbench.record.repair import repair_recording  # cycle: record.repair imports io.trial

    return repair_recording(trial_dir).trial


# --------------------------------------------------------------------------------------------
# truth (synthetic trials only; estimators never read it)
# --------------------------------------------------------------------------------------------

TRUTH_FRAMES_FILE = "truth/frames.csv"
TRUTH_HAND_FILE = "truth/hand.csv"
TRUTH_CAMERA_FILE = "truth/camera.json"
TRUTH_FRAME_COLUMNS: tuple[str, ...] = (
    ("frame", "t_ns")
    + tuple(pose_columns("T_cam_wrist"))
    + tuple(pose_columns("T_cam_object"))
    + tuple(pose_columns("T_wrist_object"))
)
TRUTH_HAND_COLUMNS: tuple[str, ...] = (
    ("t_ns",) + tuple(pose_columns("T_wrist_object")) + tuple(f"tc_{s}" for s in SENSOR_NAMES)
)


@dataclass(frozen=True)
class Truth:
    """Exact truth of a synthetic trial. Shapes: F frames, N hand samples."""

    frame_t_ns: NDArray[np.int64]  # (F,)
    T_cam_wrist: NDArray[np.float64]  # (F, 4, 4)
    T_cam_object: NDArray[np.float64]  # (F, 4, 4)
    T_wrist_object: NDArray[np.float64]  # (F, 4, 4)
    hand_t_ns: NDArray[np.int64]  # (N,)
    hand_T_wrist_object: NDArray[np.float64]  # (N, 4, 4)
    contact: NDArray[np.bool_]  # (N, 38) true contact per sensor
    camera: CameraInfo  # the true intrinsics (the recorded ones may carry a calibration error)


def load_truth(trial: Trial) -> Truth | None:
    """The synthetic rig's truth for ``trial``, or None for a real recording."""
    if not trial.has_truth:
        return None
    root = trial.path
    fpath = root / TRUTH_FRAMES_FILE
    tab = read_csv_table(fpath, TRUTH_FRAME_COLUMNS)
    ft = int_column(tab["t_ns"], "t_ns", fpath)
    if not np.array_equal(ft, trial.frame_t_ns[: len(ft)]) or len(ft) != trial.n_frames:
        raise VtbenchError("truth frame times do not match camera/timestamps.csv", fpath)

    def poses(tab: dict[str, list[str]], prefix: str, path: Path) -> NDArray[np.float64]:
        cols = pose_columns(prefix)
        vec = np.stack([_floats(tab[c], c, path) for c in cols], axis=1)
        norm = np.linalg.norm(vec[:, :4], axis=1)
        if len(vec) and not np.all(np.abs(norm - 1) < 1e-3):
            i = int(np.flatnonzero(~(np.abs(norm - 1) < 1e-3))[0])
            raise VtbenchError(f"{prefix} at data row {i + 1} has a quaternion of norm {norm[i]:.6g}, not a unit"
                               " one: the truth is damaged (regenerate the trial with `vtbench sim`)", path)
        return pose.from_vec7(vec)

    hpath = root / TRUTH_HAND_FILE
    htab = read_csv_table(hpath, TRUTH_HAND_COLUMNS)
    ht = int_column(htab["t_ns"], "t_ns", hpath)
    contact = np.stack([_floats(htab[f"tc_{s}"], f"tc_{s}", hpath) for s in SENSOR_NAMES], axis=1) > 0.5
    cam_path = root / TRUTH_CAMERA_FILE
    return Truth(
        frame_t_ns=ft,
        T_cam_wrist=poses(tab, "T_cam_wrist", fpath),
        T_cam_object=poses(tab, "T_cam_object", fpath),
        T_wrist_object=poses(tab, "T_wrist_object", fpath),
        hand_t_ns=ht,
        hand_T_wrist_object=poses(htab, "T_wrist_object", hpath),
        contact=contact,
        camera=CameraInfo.from_json(read_json(cam_path), cam_path),
    )
