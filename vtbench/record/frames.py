"""``vtbench import frames DIR|VIDEO --intrinsics FILE [--hand CSV]``: data recorded by other
tools -> a trial folder.

Frames come from an image folder (natural file order) or a video file. Frame times are, in
order of preference: a ``--timestamps`` CSV (one row per frame, a ``t_ns`` integer or ``t_s``
seconds column), or ``t0 + i / fps`` with ``--fps`` (default: the video's own rate, 30 for
folders). The optional hand CSV has a ``t_ns`` (or ``t_s``) column on the same clock, the joint
columns ``preshape, f1_proximal, f1_distal_approx, ...`` and the 38 pressure columns
``p_f1_0 ... p_palm_10``; contact columns ``c_*`` (0/1) are optional (else pressure >
contact threshold). This is the layout of a trial's own ``hand/hand.csv``. The optional
``--events`` CSV gives the grasp events (``t_ns,event``, as a trial's ``events.csv``); without it
the events are inferred from the hand stream at evaluation time (``vtbench.hand.events``).
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from vtbench import __version__
from vtbench.errors import VtbenchError
from vtbench.io.trial import (
    CONTACT_COLUMNS,
    JOINT_COLUMNS,
    PRESSURE_COLUMNS,
    HandInfo,
    Trial,
    TrialMeta,
    TrialWriter,
    check_field_separator,
    check_joint_angles,
    check_same_clock,
    int_column,
)
from vtbench.record.camera import camera_kind, open_camera
from vtbench.record.inputs import (
    check_calibration_matches,
    check_contact_threshold,
    check_object,
    check_rate,
    load_calibration,
    load_events_file,
    load_imported,
    load_tag_layout,
    write_events,
)

#: the largest time in seconds whose nanoseconds fit in 64 bits (2**63 ns is 292 years)
MAX_T_S = 9.2e9


def _time_column(df: object, path: Path) -> NDArray[np.int64]:
    import pandas as pd

    assert isinstance(df, pd.DataFrame)
    if "t_ns" in df.columns and "t_s" in df.columns:
        _check_both_times(df, path)
    if "t_ns" in df.columns:
        # read as text (_read_csv), checked as a trial's: beyond 64 bits it was wrapped to a negative time
        t = int_column(["" if isinstance(v, float) else str(v) for v in df["t_ns"]], "t_ns", path)
    elif "t_s" in df.columns:
        v = pd.to_numeric(df["t_s"], errors="coerce").to_numpy(dtype=float)
        if not np.all(np.isfinite(v)):
            raise VtbenchError(f"column 't_s' has a non-number at data row {int(np.flatnonzero(~np.isfinite(v))[0]) + 1}", path)
        big = np.flatnonzero(np.abs(v) >= MAX_T_S)
        if len(big):
            raise VtbenchError(f"column 't_s' has {float(v[big[0]])!r} at data row {int(big[0]) + 1}: beyond the 64-bit"
                               f" nanosecond range (|t| < {MAX_T_S:.3g} s); seconds on the recording's clock", path)
        t = np.round(v * 1e9).astype(np.int64)
    else:
        raise VtbenchError("needs a 't_ns' (integer nanoseconds) or 't_s' (seconds) column", path)
    if len(t) > 1 and np.any(np.diff(t) <= 0):
        i = int(np.flatnonzero(np.diff(t) <= 0)[0])
        raise VtbenchError(f"times are not strictly increasing at data row {i + 2}", path)
    return t


def _check_both_times(df: object, path: Path) -> None:
    """A CSV with both ``t_ns`` and ``t_s``: ``t_ns`` is used, so the two must agree (to 1 ms);
    else which clock is meant is unknown (``t_s`` relative to the start, say) and the file is
    refused with the first row where they differ."""
    import pandas as pd

    assert isinstance(df, pd.DataFrame)
    ns = pd.to_numeric(df["t_ns"], errors="coerce").to_numpy(dtype=float)
    s = pd.to_numeric(df["t_s"], errors="coerce").to_numpy(dtype=float)
    with np.errstate(invalid="ignore", over="ignore"):
        bad = ~(np.abs(ns - s * 1e9) <= 1e6)
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise VtbenchError(f"has both a 't_ns' and a 't_s' column and they disagree at data row {i + 1}"
                           f" (t_ns {df['t_ns'].iloc[i]}, t_s {df['t_s'].iloc[i]}): keep one of them (t_ns: integer"
                           " nanoseconds, t_s: seconds, on the same clock as the other streams)", path)


def _read_csv(path: Path):  # -> pandas.DataFrame
    """The CSV at ``path``; a missing or unparsable file is a VtbenchError naming it."""
    import pandas as pd

    if not path.is_file():
        raise VtbenchError("file is missing", path)
    try:
        df = pd.read_csv(path, dtype={"t_ns": str})  # integer nanoseconds as text: checked by int_column
    except Exception as e:
        raise VtbenchError(f"cannot read CSV: {e}", path) from None
    check_field_separator([str(c) for c in df.columns], path)
    return df


def read_timestamps(path: str | Path) -> NDArray[np.int64]:
    """Per-frame times (N,) int ns from a CSV with ``t_ns`` or ``t_s``."""
    path = Path(path)
    df = _read_csv(path)
    return _time_column(df, path)


def read_hand_csv(path: str | Path, contact_threshold: float = 20.0) -> dict[str, NDArray]:
    """A hand CSV (see module docstring) -> dict with t_ns (N,), joints (N, 7), pressure (N, 38),
    contact (N, 38)."""
    import pandas as pd

    path = Path(path)
    df = _read_csv(path)
    t = _time_column(df, path)
    missing = [c for c in (*JOINT_COLUMNS, *PRESSURE_COLUMNS) if c not in df.columns]
    if missing:
        raise VtbenchError(f"hand CSV lacks columns {missing[:6]}{'...' if len(missing) > 6 else ''}"
                           " (expected the layout of a trial's hand/hand.csv)", path)

    def block(cols: tuple[str, ...]) -> NDArray[np.float64]:
        a = df[list(cols)].apply(pd.to_numeric, errors="coerce").to_numpy(dtype=float)
        if not np.all(np.isfinite(a)):
            r, c = np.argwhere(~np.isfinite(a))[0]
            raise VtbenchError(f"column {cols[c]!r} has a non-number or NaN at data row {r + 1}", path)
        return a

    joints, pressure = block(JOINT_COLUMNS), block(PRESSURE_COLUMNS)
    check_joint_angles(joints, path)
    given = [c for c in CONTACT_COLUMNS if c in df.columns]
    if given and len(given) < len(CONTACT_COLUMNS):  # the others would be replaced by thresholded pressures unsaid
        lacking = [c for c in CONTACT_COLUMNS if c not in df.columns]
        raise VtbenchError(f"hand CSV has {len(given)} of the {len(CONTACT_COLUMNS)} contact columns c_* (lacks"
                           f" {lacking[:4]}{'...' if len(lacking) > 4 else ''}): give all of them, or none (contact is"
                           " then pressure > --contact-threshold)", path)
    if given:
        contact = block(CONTACT_COLUMNS)
        if not np.all(np.isin(contact, (0.0, 1.0))):
            r, c = (int(x[0]) for x in np.nonzero(~np.isin(contact, (0.0, 1.0))))
            raise VtbenchError(f"contact columns c_* must hold 0 or 1: {CONTACT_COLUMNS[c]!r} has {contact[r, c]:g} at"
                               f" data row {r + 1}", path)
        flags = contact.astype(bool)
    else:
        flags = pressure > contact_threshold
    return {"t_ns": t, "joints": joints, "pressure": pressure, "contact": flags}


def import_frames(
    src: str | Path,
    out: str | Path,
    *,
    intrinsics: str | Path,
    object_name: str | None,
    tags: str | Path | None = None,
    hand_csv: str | Path | None = None,
    timestamps: str | Path | None = None,
    fps: float | None = None,
    t0_ns: int = 0,
    contact_threshold: float = 20.0,
    trial_id: str | None = None,
    progress: Callable[[int, int | None], None] | None = None,
    events: str | Path | None = None,
    object_dir: str | Path | None = None,
) -> Trial:
    """Import frames (folder or video), an optional hand CSV and an optional events CSV
    (``--events``: grasp events in the trial format) into the new trial ``out``; the object is
    ``object_name`` in the registry or the model at ``object_dir`` (:func:`check_object`)."""
    src, out = Path(src), Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise VtbenchError("refusing to overwrite an existing trial folder; choose a new --out", out)
    if fps is not None:
        check_rate(fps)
    contact_threshold = check_contact_threshold(contact_threshold)
    kind = camera_kind(str(src))
    if kind not in ("folder", "video"):
        raise VtbenchError("import frames takes an image folder or a video file", src)
    obj = check_object(object_name, object_dir)
    tag_list = load_tag_layout(tags)
    cam, cjson = load_calibration(intrinsics)
    times = read_timestamps(timestamps) if timestamps is not None else None
    hand = read_hand_csv(hand_csv, contact_threshold) if hand_csv is not None else None
    user_events = load_events_file(events)
    source = open_camera(src, fps=fps or 30.0, realtime=False)
    try:
        m = source.mode
        check_calibration_matches(cam, m.width, m.height, intrinsics)
        rate = float(fps or m.fps or 30.0)
        n_known = m.n_frames
        if times is not None and n_known is not None and kind == "folder" and len(times) != n_known:
            raise VtbenchError(f"{len(times)} timestamps for {n_known} images", timestamps)
        meta = TrialMeta(
            trial_id=trial_id or out.name, source="import", object=obj, camera=replace(cam, fps=rate),
            hand=HandInfo(contact_threshold=contact_threshold), tags=tag_list,
            extra={"import": {"tool": f"vtbench {__version__} import frames", "frames": str(src), "kind": kind,
                              "intrinsics": str(intrinsics), "hand_csv": str(hand_csv) if hand_csv else None,
                              "timestamps": str(timestamps) if timestamps else f"t0 + i/{rate:g} s",
                              "events": str(events) if events else None,
                              "calibration_extra": {k: v for k, v in cjson.items() if k not in ("K", "dist", "width", "height", "fps")}}},
        )
        writer = TrialWriter(out, meta, flush_s=5.0)
        try:
            i = 0
            t = 0
            frame_ts: list[int] = []
            while True:
                got = source.read()
                if got is None:
                    break
                if times is not None:
                    if i >= len(times):
                        raise VtbenchError(f"more frames than the {len(times)} timestamps", timestamps)
                    t = int(times[i])
                else:
                    t = int(t0_ns) + int(round(i * 1e9 / rate))
                writer.add_frame(t, got[1])
                frame_ts.append(t)
                i += 1
                if progress is not None and i % 25 == 0:
                    progress(i, n_known)
            if i == 0:
                raise VtbenchError("no frames could be read", src)
            if getattr(source, "ended_early", False):  # the one unreadable-frame rule (trial-format.md)
                raise VtbenchError(f"the video's header says {n_known} frames but only {i} could be decoded"
                                   " (truncated or corrupt file); nothing imported", src)
            if times is not None and i != len(times):
                raise VtbenchError(f"{len(times)} timestamps for {i} frames", timestamps)
            if hand is not None:  # one clock: refused before anything of it is written
                check_same_clock(hand["t_ns"], np.asarray(frame_ts, np.int64), hand_csv or "--hand",
                                 camera=f"{timestamps}" if timestamps is not None else f"frames of {src} at {rate:g} fps")
                j = hand["joints"]
                for k in range(len(hand["t_ns"])):
                    writer.add_hand(int(hand["t_ns"][k]), j[k, 0], j[k, 1::2], j[k, 2::2], hand["pressure"][k], hand["contact"][k])
            t_end = [t] + ([int(hand["t_ns"][-1])] if hand is not None and len(hand["t_ns"]) else [])
            t_start = [int(times[0]) if times is not None else int(t0_ns)] + (
                [int(hand["t_ns"][0])] if hand is not None and len(hand["t_ns"]) else [])
            write_events(writer, user_events, min(t_start), max(t_end), events)
            writer.meta.extra["import"].update({"n_frames": i, "n_hand": writer.n_hand,
                                                "ended_early": bool(getattr(source, "ended_early", False))})
            writer.close()
        except BaseException:
            writer.close()
            shutil.rmtree(out, ignore_errors=True)
            raise
    finally:
        source.close()
    return load_imported(out, src)
