"""Measure what ``vtbench record`` keeps when it is killed or interrupted.

The recorder runs as a user runs it (``vtbench record`` in its own process) on the rig-free
live sources of :mod:`vtbench.record.live_sim`: a synthetic 640x480 camera at 30 fps and a
synthetic hand at 40 Hz with whole-number pressures, both logging every frame / message they
sent the moment they sent it. After ``after_s`` seconds the recorder gets ``signal`` (SIGKILL,
SIGINT, SIGTERM); a killed trial is closed with :func:`vtbench.record.repair.repair_recording`;
then what the trial holds is compared with what the sources sent:

- frames: the source's log (index, t_ns) against the trial's frame times (the same clock:
  the recorder stamps a frame with the time the source delivered it) and, for the last frames
  kept, against the index written in the pixels;
- hand: the messages sent before the signal (sender's log) against the ``seq`` each recorded
  row carries (:func:`vtbench.record.live_sim.hand_seq`).

``python -m vtbench.record.crashtest --after 5 6 8 [--signal INT] [--load 5]`` prints the
table of docs/recording.md.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vtbench.errors import VtbenchError
from vtbench.io.trial import (
    EVENTS_FILE,
    FRAME_TIMES_FILE,
    FRAMES_DIR,
    CameraInfo,
    load_meta,
    load_trial,
)
from vtbench.record.camera import SPOOL_DIR
from vtbench.record.live_sim import SyntheticHand, decode_index, hand_seq, read_sent_log
from vtbench.record.repair import png_is_complete, repair_recording

OBJECT = "cracker_box"


@dataclass
class StopMeasurement:
    """What one stopped recording kept, against what its sources sent (seconds on the
    recorder's clock)."""

    signal: str
    after_s: float
    frames_sent: int = 0
    frames_kept: int = 0
    frames_lost: int = 0
    frames_lost_s: float = 0.0  # last frame sent - last frame kept
    frames_missing_inside: int = 0  # lost frames that are not at the tail
    hand_sent: int = 0  # before the signal
    hand_kept: int = 0
    hand_lost: int = 0
    hand_lost_s: float = 0.0  # last message sent before the signal - last one kept
    at_stop: dict[str, int] = field(default_factory=dict)  # listed / unlisted PNGs / spool files left
    repair: dict[str, int] = field(default_factory=dict)
    unlisted_after: int = 0  # complete PNGs on disk the closed trial does not list
    ended_by: str = ""
    events: list[str] = field(default_factory=list)
    recorder_exit: int = 0
    stop_wait_s: float = 0.0  # signal -> recorder exited
    load_avg: float = 0.0

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = int(s.getsockname()[1])
    s.close()
    return port


def write_rig_files(folder: Path) -> tuple[Path, Path]:
    """A 640x480 calibration and a one-tag layout for the synthetic camera."""
    folder.mkdir(parents=True, exist_ok=True)
    cal, tags = folder / "calib.json", folder / "tags.json"
    cam = CameraInfo(640, 480, np.array([[615.0, 0, 319.5], [0, 615.0, 239.5], [0, 0, 1]]), np.zeros(5))
    cal.write_text(json.dumps(cam.to_json()))
    tags.write_text(json.dumps([{"id": 0, "size_m": 0.04, "mount": "hand", "T_mount_tag": np.eye(4).tolist()}]))
    return cal, tags


@contextmanager
def busy_load(n: int, niceness: int = 10) -> Iterator[list[int]]:
    """``n`` busy-loop processes at ``niceness`` (CPU load), stopped (by pid) on exit."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"], preexec_fn=lambda: os.nice(niceness))
             for _ in range(n)]
    try:
        yield [p.pid for p in procs]
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait()


def _start_time(events: Path, proc: subprocess.Popen[bytes], timeout_s: float) -> int:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if events.is_file():
            for line in events.read_text().splitlines()[1:]:
                t, _, name = line.partition(",")
                if name == "start":
                    return int(t)
        if proc.poll() is not None:
            err = proc.stderr.read().decode() if proc.stderr else ""
            raise VtbenchError(f"the recorder exited before starting: {err.strip()[-300:]}")
        time.sleep(0.01)
    raise VtbenchError(f"the recorder did not start within {timeout_s} s")


def measure_stop(work: str | Path, after_s: float, sig: int = signal.SIGKILL, *, png_level: int = 1,
                 encoders: int = 2, timeout_s: float = 300.0, check_last: int = 10) -> StopMeasurement:
    """Record into ``work/trial`` and send ``sig`` ``after_s`` seconds after the ``start``
    event; see the module docstring."""
    work = Path(work)
    cal, tags = write_rig_files(work)
    out, cam_log, hand_log = work / "trial", work / "camera_sent.csv", work / "hand_sent.csv"
    port = _free_udp_port()
    cmd = [sys.executable, "-m", "vtbench.cli.main", "record",
           "--camera", f"synthetic://640x480@30?seed=0&log={cam_log}", "--hand", f"udp://127.0.0.1:{port}",
           "--calibration", str(cal), "--object", OBJECT, "--tags", str(tags), "--out", str(out),
           "--png-level", str(png_level), "--encoders", str(encoders)]
    m = StopMeasurement(signal=signal.Signals(sig).name, after_s=after_s)
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    hand: SyntheticHand | None = None
    try:
        t_start = _start_time(out / EVENTS_FILE, proc, 120.0)
        hand = SyntheticHand(f"udp://127.0.0.1:{port}", log=hand_log).start()
        wait = t_start + after_s * 1e9 - time.monotonic_ns()
        if wait > 0:
            time.sleep(wait / 1e9)
        if proc.poll() is not None:
            raise VtbenchError(f"the recorder ended before the signal (exit {proc.returncode})")
        t_sig = time.monotonic_ns()
        os.kill(proc.pid, sig)
        m.load_avg = os.getloadavg()[0]
        proc.wait(timeout_s)
        m.stop_wait_s = (time.monotonic_ns() - t_sig) / 1e9
        m.recorder_exit = proc.returncode
    finally:
        if hand is not None:
            hand.stop()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if proc.stderr:
            proc.stderr.close()

    fdir = out / FRAMES_DIR
    listed = max(0, len((out / FRAME_TIMES_FILE).read_bytes().split(b"\n")) - 2)  # header, text after the last \n
    pngs = [n for n in os.listdir(fdir) if n.endswith(".png") and not n.startswith(".")]
    spool = out / SPOOL_DIR
    m.at_stop = {"listed": listed, "png_files": len(pngs), "unlisted_png_files": max(0, len(pngs) - listed),
                 "spool_files": len(os.listdir(spool)) if spool.is_dir() else 0}
    if load_meta(out).status == "recording":
        as_is = load_trial(out)  # a killed trial loads as it is, before any repair
        m.at_stop.update({"as_is_frames": as_is.n_frames, "as_is_hand": len(as_is.hand)})
        m.repair = repair_recording(out).to_json()
    trial = load_trial(out)
    m.ended_by = str(trial.meta.extra.get("ended_by"))
    m.events = [e.name for e in trial.events]
    files = set(trial.frame_files)
    m.unlisted_after = sum(1 for n in os.listdir(fdir) if n.endswith(".png") and not n.startswith(".")
                           and n not in files and png_is_complete((fdir / n).read_bytes()))

    # frames: sent (the camera's log) against kept
    idx, t_sent = read_sent_log(cam_log)
    kept = trial.frame_t_ns
    pos = np.searchsorted(t_sent, kept)
    if np.any(pos >= len(t_sent)) or not np.array_equal(t_sent[np.minimum(pos, len(t_sent) - 1)], kept):
        raise VtbenchError("the trial holds frame times the camera never sent", out)
    for i in range(max(0, len(kept) - check_last), len(kept)):
        if decode_index(trial.frame(i)) != idx[pos[i]]:
            raise VtbenchError(f"frame {i} shows source frame {decode_index(trial.frame(i))}, expected {idx[pos[i]]}", out)
    m.frames_sent, m.frames_kept = len(t_sent), len(kept)
    m.frames_lost = m.frames_sent - m.frames_kept
    last = int(pos[-1]) if len(pos) else -1
    m.frames_lost_s = (t_sent[-1] - t_sent[last]) / 1e9 if last >= 0 else after_s
    m.frames_missing_inside = m.frames_lost - (len(t_sent) - 1 - last)

    # hand: sent before the signal against kept
    seq_sent, t_hand = read_sent_log(hand_log)
    before = seq_sent[t_hand < t_sig]
    got = set(hand_seq(trial.hand.pressure[:, 0]).tolist()) if len(trial.hand) else set()
    m.hand_sent = len(before)
    m.hand_kept = len(got & set(before.tolist()))
    m.hand_lost = m.hand_sent - m.hand_kept
    if m.hand_lost and len(before):
        last_kept = max(got & set(before.tolist()), default=None)
        t_last_kept = t_hand[seq_sent == last_kept][0] if last_kept is not None else t_hand[0]
        m.hand_lost_s = (t_hand[t_hand < t_sig][-1] - t_last_kept) / 1e9
    return m


def markdown_table(rows: Sequence[StopMeasurement]) -> str:
    head = ("| signal | after (s) | load avg | frames sent | frames lost | frames lost (s) | hand sent | hand lost"
            " | hand lost (s) | unlisted PNGs at stop | spool frames at stop | listed by repair | unlisted after"
            " | events end | ended_by |")
    lines = [head, "|" + "---|" * 15]
    for m in rows:
        added = sum(m.repair.get(k, 0) for k in ("frames_unlisted_added", "frames_tmp_added", "frames_from_spool"))
        lines.append(
            f"| {m.signal} | {m.after_s:g} | {m.load_avg:.1f} | {m.frames_sent} | {m.frames_lost} | {m.frames_lost_s:.3f}"
            f" | {m.hand_sent} | {m.hand_lost} | {m.hand_lost_s:.3f} | {m.at_stop.get('unlisted_png_files', 0)}"
            f" | {m.at_stop.get('spool_files', 0)} | {added} | {m.unlisted_after} | {m.events[-1] if m.events else '-'}"
            f" | {m.ended_by} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    import argparse
    import tempfile

    ap = argparse.ArgumentParser(prog="python -m vtbench.record.crashtest", description=__doc__.splitlines()[0])
    ap.add_argument("--after", type=float, nargs="+", default=[5.0, 6.0, 8.0])
    ap.add_argument("--signal", default="KILL", help="KILL, INT or TERM")
    ap.add_argument("--load", type=int, default=0, help="busy-loop processes (nice 10) running meanwhile")
    ap.add_argument("--json", type=Path, default=None, help="also write the measurements here")
    a = ap.parse_args(argv)
    sig = signal.Signals["SIG" + a.signal.upper().removeprefix("SIG")]
    rows = []
    with busy_load(a.load), tempfile.TemporaryDirectory() as tmp:
        for k, after in enumerate(a.after):
            rows.append(measure_stop(Path(tmp) / f"run{k}", after, sig))
            print(markdown_table(rows[-1:]).splitlines()[-1], flush=True)
    print(markdown_table(rows))
    if a.json is not None:
        a.json.write_text(json.dumps([r.to_json() for r in rows], indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
