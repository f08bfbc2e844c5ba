"""Dataset manifests: a list of synthetic trials (object, scenario, seed, overrides) to generate.

A manifest (``datasets/<name>/manifest.toml`` in the current folder, or built in:
``vtbench/datasets/<name>/manifest.toml``, package data)::

    name = "paper-sim"
    description = "..."
    set = ["camera.noise_sigma=2.0"]        # optional overrides for every trial
    realism = ["sensors.drift_max=16"]     # optional realism block: overrides for every trial
                                           # unless generated --clean (docs/sim.md)

    [[trial]]
    id = "can_1"                           # folder name of the trial
    object = "chips_can"                   # registry name (or model_dir = "path")
    scenario = "can-grasp"                 # built-in name or a .toml next to the manifest
    seed = 101
    set = ["hand.palm_gap_m=0.02"]          # optional overrides for this trial
    realism = ["appearance.object_specular=0.3"]  # optional: this trial's part of the realism
    condition = "clean"                    # free text, copied into the output manifest

The generated dataset folder holds one trial folder per entry and a ``manifest.toml`` with
``trials = [...]``, ``realism = true|false`` and each trial's condition (a record; :func:`vtbench.io.trial.find_trials`
finds the trials by path).
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from vtbench.config import read_toml
from vtbench.errors import VtbenchError
from vtbench.io import atomic
from vtbench.sim.rig import generate_trial
from vtbench.sim.scenario import load_scenario, with_duration


@dataclass
class TrialEntry:
    id: str
    object: str
    scenario: str
    seed: int
    set: list[str] = field(default_factory=list)
    condition: str = ""
    model_dir: str | None = None
    realism: list[str] = field(default_factory=list)


@dataclass
class Manifest:
    name: str
    description: str
    trials: list[TrialEntry]
    set: list[str]
    path: Path
    realism: list[str] = field(default_factory=list)

    def realism_of(self, trial: TrialEntry, clean: bool = False) -> list[str]:
        """The realism block of ``trial``: the manifest's and the trial's own (none when ``clean``)."""
        return [] if clean else self.realism + trial.realism

    def overrides(self, trial: TrialEntry, clean: bool = False) -> list[str]:
        """The overrides of ``trial``: the manifest's, its realism block and the trial's
        (without the realism block when ``clean``)."""
        return self.set + self.realism_of(trial, clean) + trial.set


def builtin_datasets() -> list[str]:
    """Names of the dataset manifests shipped in the package (``vtbench/datasets/<name>/``)."""
    root = resources.files("vtbench") / "datasets"
    return sorted(d.name for d in root.iterdir() if d.is_dir() and (d / "manifest.toml").is_file())


def resolve_dataset(name_or_path: str | Path) -> Path:
    """The manifest file of a given folder or ``.toml`` file, of a dataset name under
    ``./datasets/<name>/manifest.toml``, or of a built-in dataset (package data,
    ``vtbench/datasets/<name>/manifest.toml``, found through ``importlib.resources``)."""
    p = Path(name_or_path)
    cands = [p, p / "manifest.toml"] if (p.suffix == ".toml" or p.exists()) else []
    cands.append(Path.cwd() / "datasets" / str(name_or_path) / "manifest.toml")
    for c in cands:
        if c.is_file():
            return c
    if str(name_or_path) in builtin_datasets():
        return Path(str(resources.files("vtbench") / "datasets" / str(name_or_path) / "manifest.toml"))
    raise VtbenchError(f"dataset {str(name_or_path)!r} not found: not a manifest.toml or a folder with one, not "
                       f"./datasets/{name_or_path}/manifest.toml, and not a built-in dataset "
                       f"({', '.join(builtin_datasets()) or 'none'})")


def load_manifest(path: str | Path) -> Manifest:
    path = Path(path)
    d = read_toml(path)
    entries = d.get("trial")
    if not isinstance(entries, list) or not entries:
        raise VtbenchError("the manifest lists no [[trial]] tables", path)
    known = {"id", "object", "scenario", "seed", "set", "condition", "model_dir", "realism"}
    out = []
    for k, e in enumerate(entries):
        extra = set(e) - known
        if extra:
            raise VtbenchError(f"trial {k + 1}: unknown keys {sorted(extra)}; known: {sorted(known)}", path)
        for req in ("id", "object", "scenario", "seed"):
            if req not in e:
                raise VtbenchError(f"trial {k + 1}: {req!r} is missing", path)
        if not isinstance(e["seed"], int) or isinstance(e["seed"], bool) or e["seed"] < 0:
            raise VtbenchError(f"trial {e['id']}: seed must be an integer >= 0, got {e['seed']!r}", path)
        sc = str(e["scenario"])
        local = path.parent / sc
        if sc.endswith(".toml") and local.is_file():
            sc = str(local)
        md = e.get("model_dir")
        out.append(TrialEntry(id=str(e["id"]), object=str(e["object"]), scenario=sc, seed=int(e["seed"]),
                              set=_strings(e, "set", path), condition=str(e.get("condition", "")),
                              model_dir=str((path.parent / md).resolve()) if md else None,
                              realism=_strings(e, "realism", path)))
    ids = [t.id for t in out]
    if len(set(ids)) != len(ids):
        raise VtbenchError(f"trial ids must be unique, got {ids}", path)
    return Manifest(name=str(d.get("name", path.parent.name)), description=str(d.get("description", "")),
                    trials=out, set=_strings(d, "set", path), path=path, realism=_strings(d, "realism", path))


def _strings(d: dict[str, Any], key: str, path: Path) -> list[str]:
    """``d[key]`` as a list of ``section.key=value`` strings (missing: empty)."""
    v = d.get(key, [])
    if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
        raise VtbenchError(f"{key} must be a list of \"section.key=value\" strings, got {v!r}", path)
    return list(v)


def generate_dataset(manifest_path: str | Path, out_dir: str | Path, *, workers: int = 1,
                     extra_overrides: list[str] | None = None, duration: float | None = None,
                     progress: Any = None, clean: bool = False, keep: Collection[str] = ()) -> list[Path]:
    """Generate every trial of the manifest under ``out_dir``; returns the trial folders.
    ``progress``: a ``rich.progress.Progress`` (one task per trial) or None. ``clean``: without
    the manifest's realism block (the clean condition to compare against). ``keep``: ids of
    trials already there, whole (the caller checked), that are not generated again."""
    m = load_manifest(manifest_path)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for t in m.trials:
        if t.id not in keep and (out / t.id).exists() and any((out / t.id).iterdir()):
            raise VtbenchError(f"trial folder {t.id} exists already; choose a new --out", out)
    paths = []
    for t in m.trials:
        if t.id in keep:
            paths.append(out / t.id)
            continue
        sc = load_scenario(t.scenario, m.overrides(t, clean) + list(extra_overrides or []))
        if duration is not None:
            sc = with_duration(sc, duration)
        cb = None
        if progress is not None:
            task = progress.add_task(t.id, total=None)
            cb = lambda done, total, task=task: progress.update(task, completed=done, total=total)  # noqa: E731
        paths.append(generate_trial(sc, t.object, t.seed, out / t.id, cb, workers=workers, trial_id=t.id,
                                    model_dir=t.model_dir))
    lines = [f"name = {_q(m.name)}", f"description = {_q(m.description)}",
             "trials = [" + ", ".join(_q(t.id) for t in m.trials) + "]",
             f"realism = {'true' if any(m.realism_of(t, clean) for t in m.trials) else 'false'}", ""]
    for t in m.trials:
        lines += ["[[trial]]", f"id = {_q(t.id)}", f"object = {_q(t.object)}", f"scenario = {_q(Path(t.scenario).stem)}",
                  f"seed = {t.seed}", f"condition = {_q(t.condition)}", ""]
    atomic.write_text(out / "manifest.toml", "\n".join(lines))
    return paths


def _q(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'
