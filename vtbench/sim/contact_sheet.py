"""A contact sheet of a trial: a few frames across pre-grasp, grasp, lift and release."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from vtbench.errors import VtbenchError
from vtbench.evaluation.config import grasp_rules
from vtbench.hand.events import grasp_events
from vtbench.io import atomic
from vtbench.io.trial import load_trial


def sheet_frames(trial) -> list[tuple[int, str]]:
    """(frame index, label) of the sheet's frames, chosen from the trial's grasp events as the
    evaluation finds them (:func:`vtbench.hand.events.grasp_events` with the default rules: the
    first robust contact, not a raw flag): start, pre-grasp (just before the close command),
    first contact, held (midway through the grasp), release (after the open command), end."""
    t = trial.frame_t_ns
    t0, t1 = int(t[0]), int(t[-1])
    ev, _ = grasp_events(trial.hand, trial.events, *grasp_rules({}, {}, trial.meta.hand.contact_threshold))
    close, contact, opened = ev.close_command_ns, ev.first_contact_ns, ev.open_command_ns
    span = t1 - t0
    marks = [(t0 + span // 20, "start")]
    if close is not None:
        marks.append((close - span // 30, "pre-grasp"))
    if contact is not None:
        marks.append((contact + span // 40, "first contact"))
    if contact is not None and opened is not None:
        marks.append(((contact + opened) // 2, "grasp: lifted"))
        marks.append((opened - span // 40, "grasp: set down"))
    if opened is not None:
        marks.append((opened + (t1 - opened) // 2, "release"))
    while len(marks) < 6:
        marks.append((t0 + span * len(marks) // 6, f"t{len(marks)}"))
    out = []
    for tm, label in marks[:6]:
        i = int(np.clip(np.searchsorted(t, tm), 0, len(t) - 1))
        out.append((i, label))
    return out


def contact_sheet(trial, cols: int = 3, width: int = 640) -> NDArray[np.uint8]:
    """The sheet image (BGR) of a loaded trial: tiles of ``width`` pixels, labelled."""
    import cv2

    tiles = []
    for i, label in sheet_frames(trial):
        img = trial.frame(i)
        h = int(round(img.shape[0] * width / img.shape[1]))
        img = cv2.resize(img, (width, h), interpolation=cv2.INTER_AREA)
        tsec = (trial.frame_t_ns[i] - trial.frame_t_ns[0]) / 1e9
        text = f"{label}  frame {i}  t={tsec:.2f}s"
        cv2.rectangle(img, (0, 0), (width, 26), (0, 0, 0), -1)
        cv2.putText(img, text, (8, 19), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(img)
    rows = []
    for r in range(0, len(tiles), cols):
        row = tiles[r : r + cols]
        while len(row) < cols:
            row.append(np.zeros_like(tiles[0]))
        rows.append(np.hstack(row))
    return np.vstack(rows)


def save_contact_sheet(trial_dir: str | Path, out_png: str | Path) -> Path:
    """Write the contact sheet PNG of the trial at ``trial_dir`` to ``out_png``."""
    import cv2

    out_png = Path(out_png)
    if out_png.suffix.lower() != ".png":
        raise VtbenchError("the contact sheet is a PNG: give a file name ending in .png", out_png)
    trial = load_trial(trial_dir)
    img = contact_sheet(trial)
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise VtbenchError("could not encode the contact sheet", out_png)
    atomic.write_bytes(out_png, buf.tobytes())
    return out_png
