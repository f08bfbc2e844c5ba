"""Everything an evaluation reads about one trial, loaded once and passed as one object.

The CLI (or a worker process) turns a trial folder into a :class:`TrialContext` with
:func:`load_context`; below that boundary estimators, errors, tables and figures take the
context, never a path. The object model and the fingers' motion are loaded on first use and
kept.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vtbench.evaluation.errors import phase_of
from vtbench.fusion.ekf import FingerMotion
from vtbench.fusion.inputs import finger_motion, hand_tag_covariance
from vtbench.groundtruth.io import GroundTruth, load_groundtruth
from vtbench.io.derived import DerivedStore
from vtbench.io.trial import Trial, Truth, load_trial, load_truth
from vtbench.objects import ObjectModel, get_object


def first_contact_ns(trial: Trial) -> int | None:
    """First hand sample with a contact flag (what the hand reports), else the event."""
    c = trial.hand.contact.any(axis=1)
    if c.any():
        return int(trial.hand.t_ns[np.flatnonzero(c)[0]])
    return trial.event_t_ns("first_contact")


@dataclass
class Reference:
    """A reference trajectory at the camera frames: the AprilTag ground truth ("gt") or the
    synthetic rig's truth ("truth"). Shapes: F frames."""

    name: str
    frame_t_ns: NDArray[np.int64]  # (F,)
    T_wrist_object: NDArray[np.float64]  # (F, 4, 4)
    ok: NDArray[np.bool_]  # (F,)


@dataclass
class TrialContext:
    """One trial with its ground truth, truth (synthetic trials), events and derived store."""

    trial: Trial
    groundtruth: GroundTruth
    truth: Truth | None
    store: DerivedStore

    @property
    def trial_id(self) -> str:
        return self.trial.trial_id

    @cached_property
    def obj(self) -> ObjectModel:
        """The trial's object model (loaded on first use)."""
        return get_object(self.trial.meta.object.name, model_dir=self.trial.meta.object.model_dir)

    @cached_property
    def first_contact_ns(self) -> int | None:
        return first_contact_ns(self.trial)

    @cached_property
    def open_command_ns(self) -> int | None:
        return self.trial.event_t_ns("open_command")

    @cached_property
    def finger_motion(self) -> FingerMotion:
        """The fusion's input ``U_t`` per hand sample (eq. 7)."""
        return finger_motion(self.trial.hand)

    @cached_property
    def hand_tag_covariance(self) -> Any:
        """The hand-tag pose's error covariance of this trial (``fusion.inputs``), once."""
        return hand_tag_covariance(self.trial, self.groundtruth)

    @cached_property
    def phases(self) -> NDArray[np.str_]:
        """Grasp phase at each ground-truth frame (F,)."""
        return phase_of(self.groundtruth.frame_t_ns, self.first_contact_ns, self.open_command_ns)

    @cached_property
    def references(self) -> list[Reference]:
        """The ground truth, then the synthetic truth when the trial has one."""
        gt = self.groundtruth
        refs = [Reference("gt", gt.frame_t_ns, gt.T_wrist_object, gt.ok)]
        if self.truth is not None:
            t = self.truth
            refs.append(Reference("truth", t.frame_t_ns, t.T_wrist_object, np.ones(len(t.frame_t_ns), bool)))
        return refs

    @property
    def duration_s(self) -> float:
        t = self.trial.frame_t_ns
        return float((t[-1] - t[0]) / 1e9)


def load_context(trial: Trial | str | Path, *, check_frames: bool = True) -> TrialContext:
    """Load a trial, its ground truth (``vtbench annotate``; missing -> VtbenchError naming it)
    and its truth, once."""
    if not isinstance(trial, Trial):
        trial = load_trial(trial, check_frames=check_frames)
    return TrialContext(trial, load_groundtruth(trial), load_truth(trial), DerivedStore.of(trial))
