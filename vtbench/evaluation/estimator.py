"""The estimator protocol: what the pipeline, the error code, the report and the sweep know
about an estimator, in one place.

An estimator declares its name, what it needs (other estimators' tracks of the same run, the
ground truth's hand pose, the hand stream), its error window, the setting that gives its
maximum age when errors are computed, its report label and plot style, and ``run(context,
upstream, params, seed) -> EstimateTrack``. Registered estimators are listed, in pipeline
order, in :mod:`vtbench.evaluation.registry`; adding one is a module with a subclass of
:class:`Estimator` plus one entry there.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any, ClassVar, Literal

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from vtbench.errors import VtbenchError
from vtbench.estimates import EstimateTrack

if TYPE_CHECKING:
    from vtbench.evaluation.config import EvalConfig
    from vtbench.evaluation.context import TrialContext

Window = Literal["all", "valid"]


class Estimator(ABC):
    """One estimator of ``T_wrist_object`` over a trial (see the module docstring)."""

    name: ClassVar[str]
    label: ClassVar[str]  # legend label in the figures
    style: ClassVar[Mapping[str, Any]]  # matplotlib line style (colour, width, dashes)
    requires: ClassVar[tuple[str, ...]] = ()  # estimators whose tracks of the same run it takes
    needs_groundtruth: ClassVar[bool] = True  # the hand pose from the hand tag (T_cam_wrist)
    needs_hand: ClassVar[bool] = False  # the hand stream (joints, pressures)
    window: ClassVar[Window] = "all"  # "all" reference frames, or only where it has a pose
    max_age_setting: ClassVar[str] = "vision_max_age_s"  # the [eval] setting of its max age
    default: ClassVar[bool] = True  # in the default set (`--estimators default`, the demo)
    nees: ClassVar[bool] = False  # its covariance is checked (NEES table)
    reusable: ClassVar[bool] = False  # `--reuse-upstream` may take its stored track instead of running it
    cost_per_s: ClassVar[float] = 0.02  # rough CPU seconds per second of trial (orders the scheduler's units)
    checks_repeat: ClassVar[bool] = False  # runs k > 0 first ask :meth:`repeats` whether run 0's track is theirs

    def params(self, cfg: EvalConfig) -> Any:
        """This estimator's parameters from the evaluation configuration (None if it has none)."""
        return None

    def max_age_s(self, cfg: EvalConfig) -> float:
        """An estimate older than this at a reference frame counts as "no pose"."""
        return float(getattr(cfg.eval, self.max_age_setting))

    def nees_cov(self, ctx: TrialContext, cfg: EvalConfig) -> Callable[[EstimateTrack], NDArray[np.float64]] | None:
        """The covariance the NEES column tests, per track (N, 6, 6); None: the track's own."""
        return None

    def in_window(self, frames: pd.DataFrame) -> pd.DataFrame:
        """The paper's error window of this estimator over its per-frame error rows."""
        return frames[frames["has_est"]] if self.window == "valid" else frames

    def complete(self, ctx: TrialContext, track: EstimateTrack) -> EstimateTrack:
        """What the evaluation adds to a track, computed or reused (e.g. vision: the hand pose's
        covariance); by default nothing."""
        return track

    def repeats(self, ctx: TrialContext, first: EstimateTrack, params: Any, seed: int) -> bool:
        """Whether :meth:`run` with ``seed`` would return ``first`` (run 0's completed track)
        bit for bit, checked at a fraction of a run's cost (``checks_repeat``); by default
        it is not known."""
        return False

    @abstractmethod
    def run(self, ctx: TrialContext, upstream: Mapping[str, EstimateTrack], params: Any, seed: int) -> EstimateTrack:
        """Estimate over the trial of ``ctx``; ``upstream`` holds the tracks of ``requires``
        from the same run; ``params`` is :meth:`params`; every random choice takes ``seed``."""


class ImportedEstimator(Estimator):
    """Poses brought in from outside (e.g. a BOP results CSV, ``vtbench import bop``): errors,
    tables and figures treat it like any other estimator; it cannot be run."""

    label = ""
    style: ClassVar[Mapping[str, Any]] = {"color": "#8c564b", "lw": 1.0, "ls": "-."}
    default = False

    def __init__(self, name: str, max_age_s: float = 0.0) -> None:
        self.name = name  # type: ignore[misc]  # an instance attribute: one object per imported name
        self.label = name  # type: ignore[misc]
        self._max_age_s = float(max_age_s)

    def max_age_s(self, cfg: EvalConfig | None = None) -> float:
        return self._max_age_s

    def run(self, ctx: TrialContext, upstream: Mapping[str, EstimateTrack], params: Any, seed: int) -> EstimateTrack:
        raise VtbenchError(f"estimator {self.name!r} is imported, not computed; re-import it")
