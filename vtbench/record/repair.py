"""Close a trial left open by a killed recorder (``vtbench record --repair TRIAL``).

What a killed (or power-cut) recorder can leave, and what repair does with it:

- ``camera/timestamps.csv``, ``hand/hand.csv``, ``events.csv`` with a torn last line: the
  partial line is cut off (hand and events files are truncated in place, never rewritten).
- frame PNGs on disk but not listed (killed between the rename and the CSV line), complete
  PNGs still under their temporary name (killed between the write and the rename) and raw
  frames in the spool (``camera/.spool``, grabbed but not yet encoded): every one that is
  complete is listed, with its time from the PNG's ``vtbench.t_ns`` chunk or the spool file's
  name (spool frames are encoded as PNG first).
- half-written or corrupt PNGs (a kill mid-write; after a power loss, files whose data never
  reached the disk): every chunk's CRC is checked, ``IHDR`` first and ``IEND`` last; a file
  that fails is deleted and counted, never listed. The same check is applied to the listed
  frames (repair reads every frame file once: about 0.5 ms of CPU per 640x480 frame).
- then ``camera/timestamps.csv`` is rewritten atomically (the frames in time order,
  numbered 0, 1, ...), a ``stop`` event is appended at the last data time (the latest frame,
  hand sample or event), and ``meta.json`` gets ``status: complete``, ``extra.ended_by:
  "repair"``, ``extra.repaired: true`` and ``extra.repair`` (the counts below).

A synthetic trial its ``vtbench sim`` never closed (killed, or failed half way) also gets the
truth of the frames and hand samples it keeps: the trial is planned again from the scenario and
seed in its ``meta.json`` and must match it exactly (:mod:`vtbench.sim.recover`; before anything
is changed), else repair refuses it; one cut short gets ``extra.interrupted`` (what it kept of
its plan), as a synthetic trial stopped by Ctrl-C does.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vtbench.errors import VtbenchError
from vtbench.io import atomic
from vtbench.io.trial import (
    EVENT_COLUMNS,
    EVENTS_FILE,
    FRAME_TIME_COLUMNS,
    FRAME_TIMES_FILE,
    FRAMES_DIR,
    HAND_FILE,
    META_FILE,
    PngChunk,
    Trial,
    encode_png,
    load_events,
    load_hand,
    load_meta,
    load_trial,
    png_chunks,
    png_frame_time,
    read_csv_table,
    write_frame_file,
)
from vtbench.record.camera import SPOOL_DIR, FrameSpool

REPAIR_END = "repair"  # extra.ended_by of a repaired trial


@dataclass
class RepairReport:
    """What :func:`repair_recording` did. ``trial`` is the loaded, closed trial."""

    trial: Trial
    was_open: bool
    frames_listed: int = 0  # listed in timestamps.csv and complete on disk
    frames_unlisted_added: int = 0  # complete PNGs on disk that were not listed
    frames_tmp_added: int = 0  # complete PNGs still under their temporary name
    frames_from_spool: int = 0  # raw spool frames encoded as PNG
    frames_dropped: int = 0  # half-written / corrupt PNGs and spool files (deleted), listed files not on disk
    frames_untimed: int = 0  # complete PNGs without a time chunk, left unlisted
    hand_samples: int = 0
    torn_lines: int = 0  # partial last lines cut off the CSVs
    stop_t_ns: int = 0
    # a synthetic trial: the truth written, of how many frames and hand samples (-1: not one)
    truth_frames: int = -1
    truth_hand_samples: int = -1

    def to_json(self) -> dict[str, int]:
        d = asdict(self)
        d.pop("trial")
        d.pop("was_open")
        for k in ("truth_frames", "truth_hand_samples"):
            if d[k] < 0:
                d.pop(k)  # not a synthetic trial
        return d


def _png_chunks(data: bytes) -> list[PngChunk] | None:
    """(type, start, end) of every chunk's data if ``data`` is a complete PNG
    (:func:`vtbench.io.trial.png_chunks`: every CRC right), else None."""
    chunks, why = png_chunks(data)
    return chunks if why is None else None


def png_is_complete(data: bytes) -> bool:
    """True if ``data`` is a whole PNG whose chunks all check (see :func:`_png_chunks`)."""
    return _png_chunks(data) is not None


def _cut_torn_tail(path: Path) -> int:
    """Truncate ``path`` after its last newline; 1 if a partial line was cut, else 0."""
    if not path.is_file():
        return 0
    data = path.read_bytes()
    keep = data.rfind(b"\n") + 1
    if keep == len(data):
        return 0
    os.truncate(path, keep)
    return 1


def repair_recording(trial_dir: str | Path) -> RepairReport:
    """Close a trial whose ``meta.json`` still says ``status: recording`` (see the module
    docstring); a complete trial is only loaded (``was_open`` False)."""
    root = Path(trial_dir)
    meta = load_meta(root)
    if meta.status != "recording":
        return RepairReport(trial=load_trial(root), was_open=False)
    sim = None
    if meta.rig_written():  # re-planned and checked before anything is changed
        from vtbench.sim.recover import replan  # cycle: the rig imports io.trial

        sim = replan(root, meta)
    rep = RepairReport(trial=None, was_open=True)  # type: ignore[arg-type]
    fdir = root / FRAMES_DIR
    fdir.mkdir(parents=True, exist_ok=True)

    # -- frames: every complete one on disk, with its time -----------------------------------------
    ft_path = root / FRAME_TIMES_FILE
    rep.torn_lines += _cut_torn_tail(ft_path)
    listed: dict[str, int] = {}
    if ft_path.is_file():
        tab = read_csv_table(ft_path, FRAME_TIME_COLUMNS)
        listed = {f: int(t) for f, t in zip(tab["file"], tab["t_ns"])}
    names = sorted(os.listdir(fdir))
    renamed: set[str] = set()
    for tmp in [n for n in names if n.startswith(".") and n.endswith(".tmp.png")]:
        final = tmp[1:-len(".tmp.png")]
        data = (fdir / tmp).read_bytes()
        if final not in names and png_is_complete(data):
            os.replace(fdir / tmp, fdir / final)  # the rename the recorder did not get to
            names.append(final)
            renamed.add(final)
            rep.frames_tmp_added += 1
        else:
            os.unlink(fdir / tmp)
            rep.frames_dropped += 1
    frames: dict[int, str] = {}  # t_ns -> file
    for name in sorted(n for n in names if n.endswith(".png") and not n.startswith(".")):
        data = (fdir / name).read_bytes()
        chunks = _png_chunks(data)
        if chunks is None:
            os.unlink(fdir / name)  # half-written: not a frame
            rep.frames_dropped += 1
            continue
        t = listed[name] if name in listed else png_frame_time(data, chunks)
        if t is None:
            rep.frames_untimed += 1
            continue
        if name in listed:
            rep.frames_listed += 1
        elif name not in renamed:
            rep.frames_unlisted_added += 1
        frames.setdefault(int(t), name)
    rep.frames_dropped += sum(1 for n in listed if n not in names)
    spool = FrameSpool(root / SPOOL_DIR)
    next_index = 1 + max((int(n[:-4]) for n in os.listdir(fdir) if n[:-4].isdigit() and n.endswith(".png")),
                         default=-1)
    for path in spool.entries():
        got = FrameSpool.read_file(path)
        if got is not None and got[0] not in frames:
            t, img = got
            name = f"{next_index:06d}.png"
            write_frame_file(fdir / name, encode_png(img), t)
            frames[t] = name
            next_index += 1
            rep.frames_from_spool += 1
        elif got is None:
            rep.frames_dropped += 1  # cut short by the kill
        path.unlink()
    shutil.rmtree(spool.folder, ignore_errors=True)
    if not frames:
        raise VtbenchError("the recording has no complete frame to keep", root)
    order = sorted(frames)
    lines = [",".join(FRAME_TIME_COLUMNS)] + [f"{i},{t},{frames[t]}" for i, t in enumerate(order)]
    atomic.write_text(ft_path, "\n".join(lines) + "\n")

    # -- hand and events: cut torn tails, append the stop event ----------------------------------
    hand_path, ev_path = root / HAND_FILE, root / EVENTS_FILE
    rep.torn_lines += _cut_torn_tail(hand_path)
    hand = load_hand(hand_path)
    rep.hand_samples = len(hand)
    if not ev_path.is_file():
        ev_path.write_text(",".join(EVENT_COLUMNS) + "\n")
    rep.torn_lines += _cut_torn_tail(ev_path)
    events = load_events(ev_path)
    extra_sim: dict[str, Any] = {}
    if sim is not None:
        extra_sim = sim.write_truth(np.asarray(order, dtype=np.int64), hand, events)
        rep.truth_frames, rep.truth_hand_samples = len(order), len(hand)
    rep.stop_t_ns = max([order[-1]] + ([int(hand.t_ns[-1])] if len(hand) else []) + [e.t_ns for e in events])
    if not events or events[-1].name != "stop":
        with open(ev_path, "a", encoding="utf-8") as fh:
            fh.write(f"{rep.stop_t_ns},stop\n")
            fh.flush()
            os.fsync(fh.fileno())

    meta.status = "complete"
    meta.extra = {**meta.extra, "repaired": True, "ended_by": REPAIR_END, "repair": rep.to_json(), **extra_sim}
    atomic.write_json(root / META_FILE, meta.to_json())
    rep.trial = load_trial(root)
    return rep
