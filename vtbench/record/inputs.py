"""Inputs shared by the recorder and the importers: calibration, tag layout, object name, events."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path
from typing import Any

from vtbench.config import read_toml
from vtbench.errors import VtbenchError
from vtbench.io.trial import (
    GRASP_EVENTS,
    CameraInfo,
    Event,
    ObjectRef,
    TagSpec,
    Trial,
    TrialWriter,
    load_events,
    load_trial,
    read_json,
)
from vtbench.objects import get_object


def load_calibration(path: str | Path) -> tuple[CameraInfo, dict[str, Any]]:
    """The intrinsics file of ``vtbench calibrate`` (``CameraInfo.to_json()`` plus extras such
    as ``rms_px``) -> (CameraInfo, the whole JSON for the trial's metadata)."""
    path = Path(path)
    _refuse_yaml(path)
    d = read_json(path)
    if not isinstance(d, dict):
        raise VtbenchError("calibration must be a JSON object with width, height, K, dist", path)
    return CameraInfo.from_json(d, path), d


def _refuse_yaml(path: Path) -> None:
    """A calibration in YAML (OpenCV's FileStorage, a ROS camera_info file, Kalibr's camchain) is
    refused with what to write instead (it read as 'bad JSON at line 1 column 1')."""
    try:
        with open(path, encoding="utf-8-sig", errors="replace") as f:
            head = f.read(4096)
    except OSError:
        return  # read_json names the problem
    first = next((ln.strip() for ln in head.splitlines() if ln.strip() and not ln.lstrip().startswith("#")), "")
    if path.suffix.lower() in (".yaml", ".yml") or first.startswith("%YAML") or first == "---" \
            or (first[:1].isalpha() and ":" in first and not first.startswith("{")):
        raise VtbenchError("is YAML (OpenCV's FileStorage, a ROS camera_info or Kalibr file?); the calibration is"
                           " vtbench's JSON: {\"width\": W, \"height\": H, \"K\": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]],"
                           " \"dist\": [k1, k2, p1, p2, k3]} (what `vtbench calibrate` writes; docs/trial-format.md)",
                           path)


def load_tag_layout(path: str | Path | None) -> list[TagSpec]:
    """Tags from a JSON (``[...]`` or ``{"tags": [...]}``) or TOML (``[[tags]]``) file listing
    :class:`TagSpec` fields (``id``, ``size_m``, ``mount``, ``T_mount_tag``, ``family``)."""
    if path is None:
        return []
    path = Path(path)
    if path.suffix.lower() == ".toml":
        d: Any = read_toml(path)
    else:
        d = read_json(path)
    items = d.get("tags") if isinstance(d, dict) else d
    if not isinstance(items, list):
        raise VtbenchError("tag layout must be a list of tags or have a 'tags' list", path)
    tags = [TagSpec.from_json(t, path) for t in items]
    ids = [t.id for t in tags]
    if len(set(ids)) != len(ids):
        raise VtbenchError(f"tag ids must be unique, got {ids}", path)
    return tags


def check_object(name: str | None, model_dir: str | Path | None = None) -> ObjectRef:
    """The trial's object: ``name`` in the object registry, or the model at ``model_dir`` (a
    model folder or mesh file, ``--object-dir``: loaded and checked now, named by its YCB id or
    folder unless ``name`` is given, stored with its absolute path so the trial evaluates from
    anywhere). Unknown or unusable -> VtbenchError (from the registry or the loader)."""
    if model_dir is None:
        if not name:
            raise VtbenchError("give the object: --object NAME (see `vtbench objects list`) or --object-dir MODEL"
                               " (a model folder or mesh file)")
        obj = get_object(name)
        sha = getattr(obj, "content_hash", None)
        return ObjectRef(name=str(getattr(obj, "name", name)), model_sha256=str(sha) if sha else None)
    obj = get_object(name or "", model_dir=model_dir)
    return ObjectRef(name=obj.name, model_dir=str(Path(model_dir).resolve()), model_sha256=obj.content_hash)


def check_contact_threshold(value: float) -> float:
    """``--contact-threshold``: a finite pressure >= 0 (what a trial's ``hand.contact_threshold``
    must be); else VtbenchError, before anything is written (NaN was an internal error at the
    metadata, a negative value a trial that no command then loads)."""
    if not (math.isfinite(value) and value >= 0):
        raise VtbenchError(f"--contact-threshold must be a finite pressure >= 0, got {value}")
    return float(value)


def check_rate(value: float, option: str = "--fps") -> float:
    """A frame rate option: finite and > 0, with a frame period of at least 1 ns (times are
    integer nanoseconds); else VtbenchError (inf was an internal error at the metadata)."""
    if not (math.isfinite(value) and value > 0):
        raise VtbenchError(f"{option} must be a finite number of frames per second > 0, got {value}")
    if value > 1e9:
        raise VtbenchError(f"{option} {value:g} gives frames less than 1 ns apart (times are integer nanoseconds);"
                           " give the camera's frame rate in frames per second")
    return float(value)


def check_calibration_matches(cam: CameraInfo, width: int, height: int, where: str | Path) -> None:
    if (cam.width, cam.height) != (width, height):
        raise VtbenchError(
            f"calibration is for {cam.width}x{cam.height} but the camera delivers {width}x{height};"
            " calibrate at this resolution (vtbench calibrate) or set the camera mode", where
        )


def dumps(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True)


def load_events_file(path: str | Path | None) -> list[Event]:
    """A user's grasp events (``--events CSV``, the trial format's ``t_ns,event`` columns).

    Only the grasp events (``close_command``, ``first_contact``, ``open_command``) are kept:
    ``start`` and ``stop`` are the imported streams' own. None -> no events.
    """
    if path is None:
        return []
    events = [e for e in load_events(Path(path)) if e.name in GRASP_EVENTS]
    if not events:
        raise VtbenchError(f"no grasp event ({', '.join(GRASP_EVENTS)}) in the events file", path)
    return events


def load_imported(out: Path, src: str | Path) -> Trial:
    """The trial an importer just wrote to ``out`` from ``src``, validated; if it is not a valid
    trial (e.g. its streams on two clocks) it is removed and the error names ``src``."""
    try:
        return load_trial(out)
    except VtbenchError as e:
        shutil.rmtree(out, ignore_errors=True)
        raise VtbenchError(f"nothing imported, the result is not a valid trial: {e}", src) from None


def write_events(writer: TrialWriter, user: list[Event], t_start_ns: int, t_end_ns: int, where: str | Path | None) -> None:
    """``start``, the user's grasp events, ``stop`` into ``writer``, in time order.

    A user event outside ``[t_start_ns, t_end_ns]`` is refused with both time ranges (a file
    in seconds or milliseconds instead of nanoseconds is the usual cause).
    """
    for e in user:
        if not t_start_ns <= e.t_ns <= t_end_ns:
            raise VtbenchError(
                f"event {e.name} at t_ns={e.t_ns} is outside the imported streams' time range"
                f" [{t_start_ns}, {t_end_ns}] ns (events span {user[0].t_ns}..{user[-1].t_ns});"
                " times must be integer nanoseconds on the streams' clock", where)
    writer.add_event(t_start_ns, "start")
    for e in user:
        writer.add_event(e.t_ns, e.name)
    writer.add_event(t_end_ns, "stop")
