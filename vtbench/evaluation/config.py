"""The evaluation configuration: one TOML file with a section per stage.

```toml
[vision]           # vtbench.vision.params.VisionParams fields
[tactile]          # vtbench.tactile.params.TactileParams fields
[fusion]           # vtbench.fusion.ekf.FusionParams fields (variant "paper")
[fusion-adaptive]  # FusionParams fields (variant "adaptive")
[eval]             # EvalSettings fields
```

Unknown sections or keys are errors. ``vtbench tune`` writes such a file; ``vtbench eval
--config FILE --set section.key=value`` reads it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomli_w

from vtbench.config import apply_overrides, check_types, read_toml
from vtbench.errors import VtbenchError
from vtbench.evaluation import registry
from vtbench.fusion.ekf import FusionParams
from vtbench.io import atomic
from vtbench.tactile.params import TactileParams
from vtbench.vision.params import VisionParams

ESTIMATORS = tuple(registry.default_names())  # the default set (the demo, `vtbench eval`)
SECTIONS = ("vision", "tactile", "fusion", "fusion-adaptive", "eval")  # the parameter sets


@dataclass
class EvalSettings:
    """How errors are computed."""

    vision_max_age_s: float = 0.05  # an estimate older than this at a ground-truth frame is "no pose"
    tactile_max_age_s: float = 0.05
    fusion_max_age_s: float = 0.05
    gt_interpolate_gaps: int = 0  # passed to annotate when ground truth is missing


def _fusion_defaults(variant: str) -> dict[str, Any]:
    return dataclasses.asdict(FusionParams(variant=variant))


def default_config() -> dict[str, dict[str, Any]]:
    """The full default configuration as a nested dict (every key present, for overrides)."""
    return {
        "vision": dataclasses.asdict(VisionParams()),
        "tactile": dataclasses.asdict(TactileParams()),
        "fusion": _fusion_defaults("paper"),
        "fusion-adaptive": _fusion_defaults("adaptive"),
        "eval": dataclasses.asdict(EvalSettings()),
    }


@dataclass
class EvalConfig:
    vision: dict[str, Any] = field(default_factory=dict)
    tactile: dict[str, Any] = field(default_factory=dict)
    fusion: FusionParams = field(default_factory=FusionParams)
    fusion_adaptive: FusionParams = field(default_factory=lambda: FusionParams(variant="adaptive"))
    eval: EvalSettings = field(default_factory=EvalSettings)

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
        return full

    def digest(self) -> str:
        """Short hash of the full configuration: results computed with another one are stale."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True, default=str).encode()).hexdigest()[:16]

    @staticmethod
    def from_dict(d: dict[str, Any], where: str | Path = "config") -> EvalConfig:
        bad = sorted(set(d) - set(SECTIONS))
        if bad:
            raise VtbenchError(f"unknown config section(s) {bad}; known: {list(SECTIONS)}", where)
        try:
            cfg = EvalConfig(
                vision=dict(d.get("vision", {})),
                tactile=dict(d.get("tactile", {})),
                fusion=FusionParams(**{**_fusion_defaults("paper"), **d.get("fusion", {}), "variant": "paper"}),
                fusion_adaptive=FusionParams(
                    **{**_fusion_defaults("adaptive"), **d.get("fusion-adaptive", {}), "variant": "adaptive"}
                ),
                eval=EvalSettings(**d.get("eval", {})),
            )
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
            unknown = sorted(set(vals) - set(d[sec]))
            if unknown:
                raise VtbenchError(f"[{sec}] has unknown key(s) {unknown}", path)
            check_types(d[sec], vals, path, prefix=f"{sec}.")
            d[sec].update(vals)
        where = path
    if overrides:
        d = apply_overrides(d, overrides)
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
