"""The evaluation configuration: one TOML file with a section per stage.

```toml
[vision]           # vtbench.vision.params.VisionParams fields
[tactile]          # vtbench.tactile.params.TactileParams fields
[fusion]           # vtbench.fusion.ekf.FusionParams fields (variant "paper")
[fusion-adaptive]  # FusionParams fields (variant "adaptive")
[eval]             # EvalSettings fields
[contact]          # vtbench.hand.contact.ContactRule fields (threshold 0: the trial's own)
[events]           # vtbench.hand.events.MotionRule fields (grasp commands from joint motion)
```

Unknown sections or keys are errors; a key renamed when its unit became seconds (``RENAMED``:
``contact.spike_half_window``, ``vision.redetect_interval``) is refused with its new name.
``vtbench tune`` writes such a file; ``vtbench eval
--config FILE --set section.key=value`` reads it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
import tomli_w
from numpy.typing import NDArray

from vtbench.config import Renamed, apply_overrides, check_renamed, check_types, read_toml
from vtbench.errors import VtbenchError
from vtbench.evaluation import registry
from vtbench.fusion.ekf import FusionParams
from vtbench.hand import contact as contact_rule
from vtbench.hand.contact import ContactRule
from vtbench.hand.events import MotionRule
from vtbench.io import atomic
from vtbench.io.timing import median_interval_s
from vtbench.tactile.params import TactileParams
from vtbench.vision import params as vision_params
from vtbench.vision.params import VisionParams

ESTIMATORS = tuple(registry.default_names())  # the default set (the demo, `vtbench eval`)
SECTIONS = ("vision", "tactile", "fusion", "fusion-adaptive", "eval", "contact", "events")  # the parameter sets
# per section, the keys renamed when a count of samples or frames became seconds
RENAMED: Mapping[str, tuple[Renamed, ...]] = MappingProxyType(
    {"contact": contact_rule.RENAMED, "vision": vision_params.RENAMED})


@dataclass
class EvalSettings:
    """How errors are computed."""

    # an estimate older than this at a ground-truth frame is "no pose", except the estimator's
    # newest sample, in force for 1.5 of its own sample intervals (EstimateTrack.index_at)
    vision_max_age_s: float = 0.05
    tactile_max_age_s: float = 0.05
    fusion_max_age_s: float = 0.05
    gt_interpolate_gaps: int = 0  # passed to annotate when ground truth is missing

    def __post_init__(self) -> None:
        for name in ("vision_max_age_s", "tactile_max_age_s", "fusion_max_age_s"):
            if not getattr(self, name) >= 0:  # a negative age would leave every frame without a pose
                raise VtbenchError(f"eval.{name} must be >= 0 (seconds), got {getattr(self, name)}")
        if self.gt_interpolate_gaps < 0:
            raise VtbenchError(f"eval.gt_interpolate_gaps must be >= 0 (frames), got {self.gt_interpolate_gaps}")


def _fusion_defaults(variant: str) -> dict[str, Any]:
    return dataclasses.asdict(FusionParams(variant=variant))


def _contact_defaults() -> dict[str, Any]:
    """ContactRule's fields; ``threshold`` 0 = the trial's own (meta.json ``hand.contact_threshold``)."""
    return {**dataclasses.asdict(ContactRule()), "threshold": 0.0}


def grasp_rules(contact: dict[str, Any], events: dict[str, Any], trial_threshold: float) -> tuple[ContactRule, MotionRule]:
    """The contact and motion rules of a trial from the ``[contact]`` / ``[events]`` settings
    (``contact.threshold`` 0: the trial's recorded ``trial_threshold``)."""
    c = {**_contact_defaults(), **contact}
    if not c["threshold"]:
        c["threshold"] = float(trial_threshold)
    return ContactRule.from_dict(c), MotionRule(**{**dataclasses.asdict(MotionRule()), **events})


def stamped_rules(contact: dict[str, Any], events: dict[str, Any], trial_threshold: float,
                  hand_t_ns: NDArray[np.int64]) -> tuple[ContactRule, MotionRule]:
    """The rules a ``metrics.json`` stamp records (:func:`grasp_rules`). A stamp written before
    the spike window was a time has ``spike_half_window`` in hand samples: it is read as that
    many of the trial's own samples (``hand_t_ns`` (N,) [ns], at their median interval), the
    window the metrics were computed with."""
    c = dict(contact)
    if "spike_half_window" in c and "spike_half_window_s" not in c:
        n = c.pop("spike_half_window")
        if isinstance(n, (int, float)) and not isinstance(n, bool):
            c["spike_half_window_s"] = float(n) * median_interval_s(hand_t_ns, contact_rule.RIG_INTERVAL_S)
    return grasp_rules(c, events, trial_threshold)


def default_config() -> dict[str, dict[str, Any]]:
    """The full default configuration as a nested dict (every key present, for overrides)."""
    return {
        "vision": dataclasses.asdict(VisionParams()),
        "tactile": dataclasses.asdict(TactileParams()),
        "fusion": _fusion_defaults("paper"),
        "fusion-adaptive": _fusion_defaults("adaptive"),
        "eval": dataclasses.asdict(EvalSettings()),
        "contact": _contact_defaults(),
        "events": dataclasses.asdict(MotionRule()),
    }


@dataclass
class EvalConfig:
    vision: dict[str, Any] = field(default_factory=dict)
    tactile: dict[str, Any] = field(default_factory=dict)
    fusion: FusionParams = field(default_factory=FusionParams)
    fusion_adaptive: FusionParams = field(default_factory=lambda: FusionParams(variant="adaptive"))
    eval: EvalSettings = field(default_factory=EvalSettings)
    contact: dict[str, Any] = field(default_factory=_contact_defaults)
    events: dict[str, Any] = field(default_factory=lambda: dataclasses.asdict(MotionRule()))

    def grasp_rules(self, trial_threshold: float) -> tuple[ContactRule, MotionRule]:
        """The trial's :class:`ContactRule` and :class:`MotionRule` (:func:`grasp_rules`)."""
        return grasp_rules(self.contact, self.events, trial_threshold)

    def vision_params(self) -> VisionParams:
        return VisionParams.from_dict(self.vision)

    def tactile_params(self) -> TactileParams:
        return TactileParams.from_dict(self.tactile)

    def to_dict(self) -> dict[str, dict[str, Any]]:
        full = default_config()
        full["vision"].update(self.vision)
        full["tactile"].update(self.tactile)
        full["fusion"] = dataclasses.asdict(self.fusion)
        full["fusion-adaptive"] = dataclasses.asdict(self.fusion_adaptive)
        full["eval"] = dataclasses.asdict(self.eval)
        full["contact"].update(self.contact)
        full["events"].update(self.events)
        return full

    def digest(self) -> str:
        """Short hash of the full configuration: results computed with another one are stale."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True, default=str).encode()).hexdigest()[:16]

    @staticmethod
    def from_dict(d: dict[str, Any], where: str | Path = "config") -> EvalConfig:
        bad = sorted(set(d) - set(SECTIONS))
        if bad:
            raise VtbenchError(f"unknown config section(s) {bad}; known: {list(SECTIONS)}", where)
        for sec, variant in (("fusion", "paper"), ("fusion-adaptive", "adaptive")):
            given = d.get(sec, {}).get("variant", variant)
            if given != variant:  # the section names the variant; another value would be ignored
                raise VtbenchError(f"{sec}.variant is {variant!r} (the section says which fusion it configures),"
                                   f" got {given!r}; drop the key", where)
        try:
            cfg = EvalConfig(
                vision=dict(d.get("vision", {})),
                tactile=dict(d.get("tactile", {})),
                fusion=FusionParams(**{**_fusion_defaults("paper"), **d.get("fusion", {}), "variant": "paper"}),
                fusion_adaptive=FusionParams(
                    **{**_fusion_defaults("adaptive"), **d.get("fusion-adaptive", {}), "variant": "adaptive"}
                ),
                eval=EvalSettings(**d.get("eval", {})),
                contact={**_contact_defaults(), **d.get("contact", {})},
                events={**dataclasses.asdict(MotionRule()), **d.get("events", {})},
            )
            cfg.grasp_rules(ContactRule().threshold)  # the rules' own checks, now
        except (TypeError, ValueError) as e:
            raise VtbenchError(f"bad config value: {e}", where) from None
        for est in registry.REGISTRY:  # validate every estimator's parameters now, not mid-run
            est.params(cfg)
            est.max_age_s(cfg)
        return cfg


def load_config(path: str | Path | None, overrides: list[str] | None = None) -> EvalConfig:
    """Defaults, updated by the TOML file at ``path`` (if any), then by ``section.key=value``."""
    d = default_config()
    where: str | Path = "defaults"
    if path is not None:
        user = read_toml(path)
        bad = sorted(set(user) - set(SECTIONS))
        if bad:
            raise VtbenchError(f"unknown config section(s) {bad}; known: {list(SECTIONS)}", path)
        for sec, vals in user.items():
            if not isinstance(vals, dict):
                raise VtbenchError(f"[{sec}] must be a table of settings, got {vals!r}", path)
            check_renamed(sec, vals, RENAMED.get(sec, ()), path)
            unknown = sorted(set(vals) - set(d[sec]))
            if unknown:
                raise VtbenchError(f"[{sec}] has unknown key(s) {unknown}", path)
            check_types(d[sec], vals, path, prefix=f"{sec}.")
            d[sec].update(vals)
        where = path
    if overrides:
        if path is not None:
            EvalConfig.from_dict(d, where)  # the file alone, so that its own errors name it
        d = apply_overrides(d, overrides, RENAMED)
        where = "--set " + " ".join(overrides)  # a value only the overrides brought: name them, not "defaults"
    return EvalConfig.from_dict(d, where)


def write_config(path: str | Path, cfg: EvalConfig, header: str = "") -> None:
    def clean(v: Any) -> Any:
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items() if x is not None}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        return v

    text = tomli_w.dumps(clean(cfg.to_dict()))
    atomic.write_text(path, (header + "\n" if header else "") + text)
