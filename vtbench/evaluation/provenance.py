"""Where a stored estimate came from, so that an evaluation takes it again instead of
computing it (as make does with a target newer than its sources).

Every estimate track an evaluation writes (``derived/estimates/<estimator>/run_<k>.csv``) gets a
sidecar ``run_<k>.json`` with its *provenance*: digests of everything the run read

- ``code``: the vtbench package's own source and data files and the versions of the numerical
  libraries it calls (any change of vtbench, an upgrade or an edit, or of OpenCV, open3d, ...
  makes every stored estimate stale);
- ``inputs``: the trial's raw files the estimators read (``meta.json``,
  ``camera/timestamps.csv`` (each frame is listed with its time), ``hand/hand.csv``,
  ``events.csv``), its ground truth (every file of ``derived/groundtruth/``: the hand pose
  vision reaches the wrist frame through) and the object model's content hash;
- ``params``: the estimator's own parameters (:meth:`Estimator.params`, as JSON) and
  ``rules``: the contact and motion rules the grasp phases come from;
- ``upstream``: the content of the same run's tracks it took (vision's for tactile, both for
  the fusions);
- ``seed``: the run's seed.

A later run with the same ``key`` (the digest of all of them) takes the stored track, bit for
bit what the computation gave (the CSV's floats read back exactly, the poses from the exact
copy beside it, the content checked against the sidecar's ``digest``:
:meth:`DerivedStore.load_stored`); an estimator that ``checks_repeat`` (vision) also takes a
stored track whose provenance differs only in the seed once :meth:`Estimator.repeats` confirms
it (``seedless``): the demo's noise study and its evaluation then track each trial once. A
track without a sidecar (older versions) is computed again, and so is every track with
``vtbench eval --force``. ``vtbench eval --reuse-upstream`` still takes stored vision and
tactile tracks without these checks (for iterating on the fusions' code, which changes
``code``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

import vtbench
from vtbench.estimates import EstimateTrack
from vtbench.groundtruth.io import gt_dir
from vtbench.io.trial import EVENTS_FILE, FRAME_TIMES_FILE, HAND_FILE, META_FILE

if TYPE_CHECKING:
    from vtbench.evaluation.config import EvalConfig
    from vtbench.evaluation.context import TrialContext
    from vtbench.evaluation.estimator import Estimator

PROVENANCE_VERSION = 1
_CODE_SUFFIXES = (".py", ".toml", ".json")


#: the libraries whose results the estimators take as they come (SIFT, flow, PnP, raycasting,
#: collision, linear algebra): another version may give other numbers
_LIBRARIES = ("numpy", "scipy", "opencv-contrib-python-headless", "open3d", "python-fcl", "filterpy", "trimesh")


@lru_cache(maxsize=1)
def code_digest() -> str:
    """Digest of the vtbench package's source and data files (names and bytes) and of the
    versions of :data:`_LIBRARIES`, once per process."""
    root = Path(vtbench.__file__).parent
    h = hashlib.sha256()
    for lib in _LIBRARIES:
        try:
            h.update(f"{lib}={metadata.version(lib)}\0".encode())
        except metadata.PackageNotFoundError:
            h.update(f"{lib}=none\0".encode())
    for p in sorted(q for q in root.rglob("*") if q.suffix in _CODE_SUFFIXES and q.is_file()):
        h.update(p.relative_to(root).as_posix().encode() + b"\0")
        h.update(p.read_bytes())
    return h.hexdigest()[:24]


def inputs_digest(ctx: TrialContext) -> str:
    """Digest of what an evaluation reads of the trial of ``ctx`` (see the module docstring)."""
    h = _hash_trial_files(hashlib.sha256(), ctx.trial.path)
    h.update(ctx.obj.content_hash.encode())
    return h.hexdigest()[:24]


def trial_files_digest(root: str | Path) -> str:
    """Digest of the files of the trial at ``root`` an evaluation reads (``meta.json``,
    ``camera/timestamps.csv``, ``hand/hand.csv``, ``events.csv``, every file of its ground truth):
    :func:`inputs_digest` without the object model, for which no model is loaded (the metrics
    stamp: a trial whose raw data or ground truth changed is evaluated again)."""
    return _hash_trial_files(hashlib.sha256(), Path(root)).hexdigest()[:24]


def _hash_trial_files(h: Any, root: Path) -> Any:
    for rel in (META_FILE, FRAME_TIMES_FILE, HAND_FILE, EVENTS_FILE):
        p = root / rel
        h.update(rel.encode() + b"\0")
        h.update(p.read_bytes() if p.is_file() else b"<none>")
    g = gt_dir(root)
    for p in sorted(g.iterdir()) if g.is_dir() else []:
        if p.is_file():
            h.update(b"groundtruth/" + p.name.encode() + b"\0")
            h.update(_gt_bytes(p))
    return h


GT_VOLATILE = ("ms_per_frame",)  # summary.json fields that time the annotation, not its result


def _gt_bytes(p: Path) -> bytes:
    """A ground-truth file's bytes for the digests, without the annotation's timing
    (:data:`GT_VOLATILE` of ``summary.json``): annotating the same trial again gives the same
    digest, so its evaluation is not repeated for nothing."""
    data = p.read_bytes()
    if p.name != "summary.json":
        return data
    try:
        d = json.loads(data)
    except (ValueError, UnicodeDecodeError):
        return data
    if not isinstance(d, dict):
        return data
    return json.dumps({k: v for k, v in d.items() if k not in GT_VOLATILE}, sort_keys=True).encode()


def _jsonable(x: Any) -> Any:
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {f.name: _jsonable(getattr(x, f.name)) for f in dataclasses.fields(x)}
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    return x


def _digest(obj: Any) -> str:
    return hashlib.sha256(json.dumps(_jsonable(obj), sort_keys=True, default=str).encode()).hexdigest()[:24]


def of_run(ctx: TrialContext, est: Estimator, cfg: EvalConfig, params: Any, seed: int,
           upstream: dict[str, EstimateTrack]) -> dict[str, Any]:
    """The provenance of one run of ``est`` (its ``seed`` the run's own, ``upstream`` the tracks
    of ``est.requires`` it takes), with its ``key`` and ``seedless`` digests; the pipeline adds
    ``digest``, the content of the track it gave (:meth:`EstimateTrack.digest`)."""
    rules = cfg.grasp_rules(ctx.trial.meta.hand.contact_threshold)
    rec: dict[str, Any] = {
        "version": PROVENANCE_VERSION,
        "estimator": est.name,
        "code": code_digest(),
        "inputs": ctx.inputs_digest,
        "params": _digest(params),
        "rules": _digest(rules),
        "upstream": {r: upstream[r].digest() for r in sorted(upstream)},
    }
    seedless = _digest(rec)
    rec["seed"] = int(seed)
    rec["seedless"] = seedless
    rec["key"] = _digest({**rec, "seedless": None})
    return rec
