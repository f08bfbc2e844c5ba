"""Everything an evaluation reads about one trial, loaded once and passed as one object.

The CLI (or a worker process) turns a trial folder into a :class:`TrialContext` with
:func:`load_context`; below that boundary estimators, errors, tables and figures take the
context, never a path. The object model and the fingers' motion are loaded on first use and
kept.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import cached_property, lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vtbench.evaluation import provenance
from vtbench.fusion.ekf import FingerMotion
from vtbench.fusion.inputs import finger_motion, hand_tag_covariance
from vtbench.groundtruth.io import (
    GROUNDTRUTH_FILE,
    SUMMARY_FILE,
    GroundTruth,
    gt_dir,
    load_groundtruth,
)
from vtbench.hand.contact import ContactDetection, ContactRule
from vtbench.hand.events import GraspEvents, MotionRule, grasp_contacts, grasp_events, phase_of
from vtbench.io.derived import DerivedStore
from vtbench.io.trial import HandStream, Trial, Truth, load_trial, load_truth, trial_object
from vtbench.objects import ObjectModel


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
    contact_rule: ContactRule | None = None  # None: the default rule at the trial's own threshold
    motion_rule: MotionRule = field(default_factory=MotionRule)

    @property
    def trial_id(self) -> str:
        return self.trial.trial_id

    @cached_property
    def obj(self) -> ObjectModel:
        """The trial's object model (loaded on first use; an unknown one is refused naming meta.json)."""
        return trial_object(self.trial)

    @cached_property
    def _grasp(self) -> tuple[GraspEvents, ContactDetection]:
        rule = self.contact_rule or ContactRule(threshold=float(self.trial.meta.hand.contact_threshold))
        return grasp_events(self.trial.hand, self.trial.events, rule, self.motion_rule)

    def with_rules(self, contact_rule: ContactRule, motion_rule: MotionRule) -> TrialContext:
        """The same trial read with other contact / motion rules (the eval config's
        ``[contact]`` / ``[events]``): events, contacts and phases follow them. The context
        itself (and what it has loaded) when the rules are already these."""
        if contact_rule == self.contact_rule and motion_rule == self.motion_rule:
            return self
        return replace(self, contact_rule=contact_rule, motion_rule=motion_rule)

    @property
    def events(self) -> GraspEvents:
        """The grasp events: recorded commands or inferred from the hand stream, and the first
        robust contact after the close command (``vtbench.hand.events``)."""
        return self._grasp[0]

    @property
    def contacts(self) -> ContactDetection:
        """Robust per-sensor contacts of the whole hand stream (``vtbench.hand.contact``)."""
        return self._grasp[1]

    @property
    def first_contact_ns(self) -> int | None:
        return self.events.first_contact_ns

    @property
    def open_command_ns(self) -> int | None:
        return self.events.open_command_ns

    @cached_property
    def hand(self) -> HandStream:
        """What the tactile filter and the fusion see: the hand stream with the robust contacts
        of the grasp (``[first_contact, open_command)``) as its contact flags and the pressures
        spike-filtered and measured from each sensor's baseline (the forces of eq. 9)."""
        h = self.trial.hand
        c = self.contacts
        return replace(h, contact=grasp_contacts(h.t_ns, c, self.events), pressure=c.filtered - c.baseline)

    @cached_property
    def finger_motion(self) -> FingerMotion:
        """The fusion's input ``U_t`` per hand sample (eq. 7)."""
        return finger_motion(self.hand)

    @cached_property
    def hand_tag_covariance(self) -> Any:
        """The hand-tag pose's error covariance of this trial (``fusion.inputs``), once."""
        return hand_tag_covariance(self.trial, self.groundtruth)

    @cached_property
    def inputs_digest(self) -> str:
        """Digest of the trial's files the estimators read (``evaluation.provenance``), once."""
        return provenance.inputs_digest(self)

    @cached_property
    def phases(self) -> NDArray[np.str_]:
        """Grasp phase at each ground-truth frame (F,)."""
        return phase_of(self.groundtruth.frame_t_ns, self.events)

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


def cached_context(trial_dir: str | Path,
                   rules: Callable[[float], tuple[ContactRule, MotionRule]] | None = None) -> TrialContext:
    """:func:`load_context` of ``trial_dir``, kept for the next call in this process (a worker
    running several units of one trial loads it once) while its ground truth files are the
    same files (re-annotating replaces them, which loads the context again). ``rules``: the
    contact and motion rules for the trial's contact threshold (``EvalConfig.grasp_rules``)."""
    key = (str(trial_dir), _gt_stamp(Path(trial_dir)))
    ctx = _cached_context(*key)
    if rules is None:
        return ctx
    return _cached_with_rules(*key, *rules(ctx.trial.meta.hand.contact_threshold))


@lru_cache(maxsize=6)
def _cached_with_rules(trial_dir: str, gt_stamp: tuple[tuple[int, int, int], ...], contact_rule: ContactRule,
                       motion_rule: MotionRule) -> TrialContext:
    return _cached_context(trial_dir, gt_stamp).with_rules(contact_rule, motion_rule)


def _gt_stamp(trial_dir: Path) -> tuple[tuple[int, int, int], ...]:
    out = []
    for name in (GROUNDTRUTH_FILE, SUMMARY_FILE):
        try:
            st = (gt_dir(trial_dir) / name).stat()
        except OSError:
            out.append((0, 0, 0))
        else:
            out.append((st.st_ino, st.st_mtime_ns, st.st_size))
    return tuple(out)


@lru_cache(maxsize=6)
def _cached_context(trial_dir: str, gt_stamp: tuple[tuple[int, int, int], ...]) -> TrialContext:
    return load_context(trial_dir)
