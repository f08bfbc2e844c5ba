"""Grasp events from every source, and the grasp phases they define (Table 1 of the paper).

A trial's events come from one of three sources, in this order of precedence:

- ``recorded``: ``events.csv`` holds ``close_command`` (and ``open_command``): the recorder
  sent those commands, or the user gave them with ``vtbench import ... --events CSV``;
- ``inferred``: no commands were recorded, so they are found in the hand stream: closing and
  opening from the fingers' motion (proximal + distal_approx, i.e. the motor angle the driver
  reports), see :func:`infer_commands`.

``first_contact`` is a measurement, not a command: it is always the first *robust* contact
(:mod:`vtbench.hand.contact`) at or after the close command, so a spurious flag before closing
or one noisy sample never starts the grasp. ``contact_lost`` is the last robust contact after
the open command. Everything that needs a phase (the tactile filter, both fusions, the error
tables, the report) calls :func:`grasp_events` and :func:`phase_of`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vtbench.errors import VtbenchError
from vtbench.hand.contact import ContactDetection, ContactRule, detect_contacts
from vtbench.io.timing import timing_warnings
from vtbench.io.trial import Event, HandStream, Trial

PHASES = ("pre-grasp", "grasp", "release")


@dataclass(frozen=True)
class MotionRule:
    """Parameters of :func:`infer_commands` (angles in rad, time in s)."""

    rest_s: float = 0.5
    """The first ``rest_s`` of the stream give the open hand's rest angle."""
    move_rad: float = 0.05
    """A close (open) is a rise above the rest (a fall below the running maximum) of this much."""
    start_rad: float = 0.01
    """The command time is backdated to where the angle left its level by less than this
    (26 counts of the 14-bit encoder)."""
    min_speed_rad_s: float = 0.2
    """...while moving at least this fast (the driver's default finger speed is 3 rad/s)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v <= 0:
                raise VtbenchError(f"events.{f.name} must be a positive number, got {v!r}")
        if self.start_rad >= self.move_rad:
            raise VtbenchError(f"events.start_rad ({self.start_rad}) must be below events.move_rad ({self.move_rad})")


@dataclass(frozen=True)
class GraspEvents:
    """The grasp events of one trial (ns on the trial clock; None where there is none)."""

    close_command_ns: int | None
    first_contact_ns: int | None
    open_command_ns: int | None
    contact_lost_ns: int | None
    source: str
    """``recorded`` or ``inferred`` (the commands); see the module docstring."""
    how: dict[str, str] = field(default_factory=dict)
    """Per event, one line on how it was found."""

    def to_json(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "close_command_ns": self.close_command_ns,
            "first_contact_ns": self.first_contact_ns,
            "open_command_ns": self.open_command_ns,
            "contact_lost_ns": self.contact_lost_ns,
            "how": dict(self.how),
        }


def finger_angle(hand: HandStream) -> NDArray[np.float64]:
    """(N,) mean over the three fingers of ``proximal + distal_approx`` [rad]: the motor angle
    the driver reports (``distal_approx = max(0, motor - proximal)``)."""
    return np.mean(hand.proximal + hand.distal, axis=1)


def _speed(t_ns: NDArray[np.int64], a: NDArray[np.float64]) -> NDArray[np.float64]:
    if len(a) < 2:
        return np.zeros_like(a)
    return np.gradient(a, t_ns.astype(float) / 1e9)


def infer_commands(hand: HandStream, rule: MotionRule) -> tuple[int | None, int | None, dict[str, str]]:
    """``(close_ns, open_ns, how)`` from the fingers' motion alone.

    Closing: the mean finger angle rises ``move_rad`` above its rest level (median of the
    first ``rest_s``) while moving faster than ``min_speed_rad_s``; the close time is the last
    sample before that within ``start_rad`` of the rest level. Opening: after closing, the
    angle falls ``move_rad`` below its running maximum while moving faster than
    ``min_speed_rad_s``; the open time is the last sample before that within ``start_rad`` of
    the running maximum.
    """
    t = hand.t_ns
    if len(t) < 3:
        return None, None, {"close_command": "hand stream too short to infer"}
    a = finger_angle(hand)
    v = _speed(t, a)
    rest = float(np.median(a[t <= t[0] + int(rule.rest_s * 1e9)]))
    up = np.flatnonzero((a - rest > rule.move_rad) & (v > rule.min_speed_rad_s))
    how: dict[str, str] = {}
    if not len(up):
        how["close_command"] = f"fingers never closed by {rule.move_rad} rad from rest {rest:.3f} rad"
        return None, None, how
    k = int(up[0])
    quiet = np.flatnonzero(a[:k] - rest <= rule.start_rad)
    k_close = int(quiet[-1]) if len(quiet) else 0
    how["close_command"] = (f"inferred: mean finger angle left its rest {rest:.3f} rad at sample {k_close}"
                            f" (+{rule.move_rad} rad by sample {k})")
    peak = np.maximum.accumulate(a[k_close:])
    down = np.flatnonzero((peak - a[k_close:] > rule.move_rad) & (v[k_close:] < -rule.min_speed_rad_s))
    if not len(down):
        how["open_command"] = "fingers never opened after closing"
        return int(t[k_close]), None, how
    j = int(down[0])
    level = np.flatnonzero(peak[:j] - a[k_close:k_close + j] <= rule.start_rad)
    k_open = k_close + (int(level[-1]) if len(level) else 0)
    how["open_command"] = (f"inferred: mean finger angle left its maximum {peak[j]:.3f} rad at sample {k_open}")
    return int(t[k_close]), int(t[k_open]), how


def grasp_events(
    hand: HandStream, recorded: list[Event], contact_rule: ContactRule, motion_rule: MotionRule,
) -> tuple[GraspEvents, ContactDetection]:
    """The trial's grasp events and the robust contacts they were found from.

    ``recorded`` is the trial's ``events.csv``. Returns the events and the
    :class:`~vtbench.hand.contact.ContactDetection` of the whole stream.
    """
    rec = {e.name: e.t_ns for e in reversed(recorded)}  # first of each name wins
    how: dict[str, str] = {}
    if "close_command" in rec:
        source = "recorded"
        t_close: int | None = int(rec["close_command"])
        t_open = rec.get("open_command")
        how["close_command"] = "recorded in events.csv"
        how["open_command"] = "recorded in events.csv" if t_open is not None else "none recorded"
    else:
        source = "inferred"
        t_close, t_open, how = infer_commands(hand, motion_rule)
    det = detect_contacts(hand.t_ns, hand.pressure, contact_rule, quiet_until_ns=t_close,
                          released_ns=None if t_open is None else int(t_open))
    any_c = det.touching
    after = any_c & (hand.t_ns >= (t_close if t_close is not None else np.iinfo(np.int64).min))
    if t_open is not None:
        after &= hand.t_ns < t_open
    hits = np.flatnonzero(after)
    t_first = int(hand.t_ns[hits[0]]) if len(hits) else None
    how["first_contact"] = ("first robust contact after the close command" if t_first is not None
                            else "no robust contact while the hand was closed")
    t_lost = None
    if t_first is not None:
        last = np.flatnonzero(any_c & (hand.t_ns >= t_first))
        if len(last) and last[-1] + 1 < len(hand.t_ns):
            t_lost = int(hand.t_ns[last[-1] + 1])
            how["contact_lost"] = "first sample after the last robust contact"
    return GraspEvents(t_close, t_first, None if t_open is None else int(t_open), t_lost, source, how), det


def repeated_grasp_warnings(recorded: list[Event]) -> list[str]:
    """One line when ``events.csv`` holds more than one ``close_command`` or ``open_command``
    (a regrasp within one trial): the phases use the first of each (:func:`grasp_events`), so a
    second grasp is scored as the release; empty otherwise."""
    closes = [e.t_ns for e in recorded if e.name == "close_command"]
    opens = [e.t_ns for e in recorded if e.name == "open_command"]
    if len(closes) <= 1 and len(opens) <= 1:
        return []
    first = f"close_command at t_ns={closes[0]}" if closes else "no close_command"
    if opens:
        first += f", open_command at t_ns={opens[0]}"
    return [f"events.csv holds {len(closes)} close_command and {len(opens)} open_command events: only the first"
            f" grasp ({first}) is evaluated as the grasp, and what follows its open command counts as the"
            " release; to evaluate each grasp, split the recording into one trial per grasp"]


def input_warnings(trial: Trial) -> list[str]:
    """What ``vtbench info`` and ``eval`` (``metrics.json`` ``warnings``) say of a trial's inputs
    before any table: gaps and partial overlap of its streams (``vtbench.io.timing``) and a
    second grasp in one trial (:func:`repeated_grasp_warnings`)."""
    return timing_warnings(trial.frame_t_ns, trial.hand.t_ns) + repeated_grasp_warnings(trial.events)


def phase_of(t_ns: NDArray[np.int64], events: GraspEvents) -> NDArray[np.str_]:
    """(N,) grasp phase at each time: ``pre-grasp`` before the first contact, ``grasp`` from
    it, ``release`` from the open command (Table 1)."""
    t = np.asarray(t_ns, dtype=np.int64)
    out = np.full(t.shape, PHASES[0], dtype=object)
    if events.first_contact_ns is not None:
        out[t >= events.first_contact_ns] = PHASES[1]
    if events.open_command_ns is not None:
        out[t >= events.open_command_ns] = PHASES[2]
    return out.astype(str)


def grasp_contacts(hand_t_ns: NDArray[np.int64], det: ContactDetection, events: GraspEvents) -> NDArray[np.bool_]:
    """(N, S) robust contacts restricted to ``[first_contact, open_command)``: what the tactile
    filter and the fusion treat as touch."""
    lo = events.first_contact_ns if events.first_contact_ns is not None else np.iinfo(np.int64).max
    hi = events.open_command_ns if events.open_command_ns is not None else np.iinfo(np.int64).max
    inside = (hand_t_ns >= lo) & (hand_t_ns < hi)
    return det.contact & inside[:, None]
