"""The evaluation of a trial: the registered estimators in dependency order, errors, metrics.

For each trial: annotate if the ground truth is missing; load its
:class:`~vtbench.evaluation.context.TrialContext` once; then, for each run ``k`` of ``--runs``
(the paper ran every sequence 5 times), every needed estimator of
:mod:`vtbench.evaluation.registry` in registry order (vision; tactile started at the first
contact from that run's last vision pose, as the paper does; the two fusions of that run's
vision and tactile), each with a seed derived from the base seed, the trial id and ``k``. The
:class:`~vtbench.io.derived.DerivedStore` writes estimates to
``derived/estimates/<estimator>/run_<k>.csv``, per-frame errors to ``derived/errors.csv`` and
the summary to ``derived/metrics.json`` (all atomic). Raw data is only read. A trial whose
metrics were computed with the same configuration, seed, runs and estimators is skipped unless
``force``.
"""

from __future__ import annotations

import logging
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vtbench import metrics as m
from vtbench.errors import VtbenchError
from vtbench.estimates import EstimateTrack
from vtbench.evaluation import errors as err
from vtbench.evaluation import registry
from vtbench.evaluation.config import EvalConfig
from vtbench.evaluation.context import TrialContext, load_context
from vtbench.evaluation.distributed import map_tasks
from vtbench.evaluation.estimator import Estimator
from vtbench.groundtruth.annotate import AnnotateOptions, annotate_and_save, stored_wrist_file
from vtbench.groundtruth.io import GroundTruth
from vtbench.io.derived import DerivedStore
from vtbench.io.lock import locks_trials
from vtbench.io.trial import Trial, check_frames_readable, load_trial

METRICS_VERSION = 1
log = logging.getLogger(__name__)

Progress = Callable[[str, float], None]  # (stage description, fraction done of this trial)


def run_seed(seed: int, trial_id: str, run: int) -> int:
    """The seed of run ``run`` of a trial: stable across processes and machines."""
    ss = np.random.SeedSequence([int(seed), zlib.crc32(trial_id.encode()), int(run)])
    return int(ss.generate_state(1, dtype=np.uint32)[0])


def needed_estimators(requested: list[str]) -> list[str]:
    """Requested estimators plus what they depend on, in pipeline order."""
    return [e.name for e in registry.resolve(requested)]


def ensure_groundtruth(trial: Trial, cfg: EvalConfig) -> GroundTruth:
    """Annotate ``trial`` unless its ground truth is up to date (an external wrist pose given
    to ``vtbench annotate --wrist`` is used again); returns it."""
    annotate_and_save(trial, AnnotateOptions(interpolate_gaps=cfg.eval.gt_interpolate_gaps,
                                             wrist_file=stored_wrist_file(trial)))
    return DerivedStore.of(trial).load_groundtruth(trial)


@dataclass
class TrialEvaluation:
    """Everything an evaluation computes for one trial; written by :func:`write_evaluation`."""

    trial_dir: Path
    tracks: dict[str, list[EstimateTrack]]
    frames: pd.DataFrame
    metrics: dict[str, Any]


def _stamp(cfg: EvalConfig, wanted: list[str], runs: int, seed: int) -> dict[str, Any]:
    # the contact and motion rules in full (threshold 0: the trial's own): the report reads the
    # trial's events with the rules its metrics were computed with
    return {"config": cfg.digest(), "seed": int(seed), "runs": int(runs), "estimators": wanted,
            "version": METRICS_VERSION, "contact": dict(cfg.contact), "events": dict(cfg.events)}


def up_to_date(store: DerivedStore, cfg: EvalConfig, estimators: list[str], runs: int, seed: int) -> dict[str, Any] | None:
    """The stored metrics if they were computed with exactly this configuration, else None."""
    if not store.has_metrics():
        return None
    old = store.read_metrics()
    return old if old.get("stamp") == _stamp(cfg, needed_estimators(estimators), runs, seed) else None


def compute_trial(trial_dir: str | Path, **kw: Any) -> TrialEvaluation:
    """:func:`compute` on the trial at ``trial_dir`` (whose ground truth exists): the CLI and
    worker boundary, where the context is loaded."""
    return compute(load_context(trial_dir), **kw)


def compute(
    ctx: TrialContext,
    *,
    cfg: EvalConfig,
    estimators: list[str],
    runs: int = 5,
    seed: int = 0,
    progress: Progress | None = None,
    reuse_upstream: bool = False,
) -> TrialEvaluation:
    """Run the needed estimators on one trial and compute the errors. Reads only; see
    :func:`write_evaluation`. ``reuse_upstream``: estimators marked ``reusable`` (vision,
    tactile) take each run's track from ``derived/estimates/`` where an earlier evaluation left
    it (the fusions are cheap; iterate on them without re-running the estimators)."""
    if runs < 1:
        raise VtbenchError(f"--runs must be >= 1, got {runs}")
    ctx = ctx.with_rules(*cfg.grasp_rules(ctx.trial.meta.hand.contact_threshold))
    wanted = registry.resolve(estimators)
    report = progress or (lambda stage, frac: None)
    seconds: dict[str, float] = {}
    params = {e.name: e.params(cfg) for e in wanted}
    tracks: dict[str, list[EstimateTrack]] = {e.name: [] for e in wanted}
    n_steps = runs * len(wanted)
    step = 0
    initial: list[dict[str, Any]] = []
    for k in range(runs):
        s = run_seed(seed, ctx.trial_id, k)
        done: dict[str, EstimateTrack] = {}
        for est in wanted:
            report(f"{est.name} run {k + 1}/{runs}", step / n_steps)
            t0 = time.perf_counter()
            if reuse_upstream and est.reusable and ctx.store.has_track(est.name, k):
                tr = est.complete(ctx, ctx.store.load_track(est.name, k))
            else:
                tr = est.complete(ctx, est.run(ctx, {r: done[r] for r in est.requires}, params[est.name], s))
            seconds[est.name] = seconds.get(est.name, 0.0) + time.perf_counter() - t0
            done[est.name] = tr
            tracks[est.name].append(tr)
            step += 1
        if "vision" in done:
            initial.append(_initial_detection(done["vision"], ctx.groundtruth, k))

    warnings = no_pose_warnings(tracks)
    if all(not any(tr.valid.any() for tr in runs_) for runs_ in tracks.values()):
        raise VtbenchError("no pose from any estimator: " + "; ".join(warnings), ctx.trial.path)
    report("errors", 1.0)
    return evaluation_from_tracks(ctx, tracks, cfg, runs=runs, seed=seed, initial=initial, stage_seconds=seconds)


def evaluation_from_tracks(
    ctx: TrialContext,
    tracks: dict[str, list[EstimateTrack]],
    cfg: EvalConfig,
    *,
    runs: int,
    seed: int,
    initial: list[dict[str, Any]] | None = None,
    stage_seconds: dict[str, float] | None = None,
) -> TrialEvaluation:
    """Per-frame errors and the metrics summary of given estimate tracks (``tracks[name][k]``
    is run ``k`` of estimator ``name``) against the trial's references."""
    wanted = list(tracks)
    ests = {n: registry.get(n) for n in wanted}
    frames = err.error_frames(ctx, {n: list(enumerate(v)) for n, v in tracks.items()},
                              {n: e.max_age_s(cfg) for n, e in ests.items()})
    duration_s = ctx.duration_s
    times = stage_seconds or {}
    metrics = {
        "trial_id": ctx.trial_id,
        "object": ctx.trial.meta.object.name,
        "stamp": _stamp(cfg, wanted, runs, seed),
        "runs": runs,
        "first_contact_ns": ctx.first_contact_ns,
        "open_command_ns": ctx.open_command_ns,
        "events": ctx.events.to_json(),  # where the grasp events came from, and how
        "duration_s": duration_s,
        "stage_seconds": times,
        "realtime_factor": {k: v / runs / duration_s for k, v in times.items()} if duration_s > 0 else {},
        "initial_detection": initial or [],
        "warnings": no_pose_warnings(tracks),
        "diagnostics": {name: [tr.diagnostics for tr in runs_] for name, runs_ in tracks.items()},
        "estimators": {n: estimator_summary(frames, n, runs) for n in wanted},
    }
    return TrialEvaluation(ctx.trial.path, tracks, frames, _finite(metrics))


def no_pose_warnings(tracks: dict[str, list[EstimateTrack]]) -> list[str]:
    """One line per estimator that gave no pose in some run: its own reason
    (``diagnostics["warning"]``) or "no pose in N samples", with the runs it applies to."""
    out = []
    for name, runs_ in tracks.items():
        lines: dict[str, list[int]] = {}
        for k, tr in enumerate(runs_):
            if tr.valid.any():
                continue
            line = tr.diagnostics.get("warning") or f"{name}: no pose in {len(tr)} samples"
            lines.setdefault(str(line), []).append(k)
        for line, ks in lines.items():
            out.append(line if len(runs_) == 1 else f"{line} (runs {', '.join(map(str, ks))})")
    return out


def write_evaluation(ev: TrialEvaluation) -> None:
    """Write estimates, per-frame errors and metrics under the trial's ``derived/``, atomically;
    metrics last, so a trial with metrics.json is complete."""
    store = DerivedStore(ev.trial_dir)
    for name, runs in ev.tracks.items():
        for k, tr in enumerate(runs):
            store.save_track(name, k, tr)
    store.replace_errors(ev.frames, list(ev.tracks))  # other estimators' rows (imported) kept
    store.write_metrics(ev.metrics)


def refresh_errors(ctx: TrialContext, est: Estimator, cfg: EvalConfig | None = None) -> pd.DataFrame:
    """Recompute the per-frame errors of every stored run of ``est`` (e.g. an imported BOP
    result) and replace its rows in ``derived/errors.csv``, keeping every other estimator's;
    returns the new rows."""
    runs = ctx.store.load_tracks(est.name)
    new = err.error_frames(ctx, {est.name: runs}, {est.name: est.max_age_s(cfg or EvalConfig())})
    ctx.store.replace_errors(new, [est.name])
    return new


def _initial_detection(vis: EstimateTrack, gt: GroundTruth, run: int) -> dict[str, Any]:
    """Table 2: the error of the first vision pose against the ground truth of its frame."""
    idx = np.flatnonzero(vis.valid)
    out: dict[str, Any] = {"run": run, "frame": None, "pos_cm": None, "rot_deg": None}
    for i in idx:
        j = int(np.searchsorted(gt.frame_t_ns, vis.t_ns[i]))
        if j < len(gt.frame_t_ns) and gt.frame_t_ns[j] == vis.t_ns[i] and gt.ok[j]:
            out.update(
                frame=int(j),
                pos_cm=float(m.translation_error(vis.T_wrist_object[i], gt.T_wrist_object[j]) * 100),
                rot_deg=float(m.rotation_error_deg(vis.T_wrist_object[i], gt.T_wrist_object[j])),
            )
            break
    return out


def estimator_summary(frames: pd.DataFrame, name: str, runs: int) -> dict[str, Any]:
    """The metrics entry of one estimator: per reference, the Table-3 cell over its error
    window, per run and per phase."""
    est = registry.get(name)
    rows = frames[frames["estimator"] == name]
    entry: dict[str, Any] = {}
    for ref in sorted(rows["reference"].unique()):
        sub = est.in_window(rows[rows["reference"] == ref])
        cell: dict[str, Any] = dict(err.summarize(sub))
        cell["n_runs"] = runs
        cell["per_run"] = [err.summarize(g) for _, g in sub.groupby("run")]
        cell["phases"] = {ph: err.summarize(g) for ph, g in sub.groupby("phase")}
        entry[f"vs_{ref}"] = cell
    return entry


def _finite(obj: Any) -> Any:
    """JSON-safe copy: NaN/inf -> None, numpy scalars -> Python."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return float(obj) if np.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


@locks_trials("eval")
def evaluate_many(
    trial_dirs: list[Path],
    *,
    cfg: EvalConfig,
    estimators: list[str],
    runs: int,
    seed: int,
    force: bool,
    workers: int = 1,
    dask_address: str | None = None,
    on_done: Callable[[Path, dict[str, Any] | None, str | None], None] | None = None,
    progress: Callable[[Path], Progress] | None = None,
    reuse_upstream: bool = False,
) -> dict[Path, dict[str, Any]]:
    """Evaluate trials serially, in ``workers`` local processes, or as tasks on a Dask cluster.

    Ground truth is made first where missing (here, in this process); the estimators then run
    wherever asked, each task loading its trial's context from the path, and their results come
    back to this process, which writes them. Results are identical whichever way (seeds derive
    from the trial id and run index). A trial that fails with a VtbenchError is reported
    through ``on_done`` and skipped.
    Every trial's ``derived/`` is locked first (:mod:`vtbench.io.lock`): one already locked by
    another run fails the call before anything is computed.
    """
    results: dict[Path, dict[str, Any]] = {}

    def done(p: Path, ev: TrialEvaluation | None, error: str | None) -> None:
        if ev is not None:
            write_evaluation(ev)
            results[p] = ev.metrics
        if on_done:
            on_done(p, results.get(p), error)

    todo: list[Path] = []
    for p in trial_dirs:
        old = None if force else up_to_date(DerivedStore(p), cfg, estimators, runs, seed)
        if old is not None:
            log.info("%s: evaluated with these settings already; skipped (--force re-evaluates)", p)
            results[p] = old
            if on_done:
                on_done(p, old, None)
            continue
        try:
            ensure_groundtruth(check_frames_readable(load_trial(p), crc=True), cfg)  # unreadable frame: before any work
            todo.append(p)
        except VtbenchError as e:
            if on_done:
                on_done(p, None, str(e))

    kw = dict(cfg=cfg, estimators=estimators, runs=runs, seed=seed, reuse_upstream=reuse_upstream)
    if dask_address or (workers > 1 and len(todo) > 1):
        for p, (ev, error) in map_tasks(partial(compute_safe, kw=kw), todo, workers=workers,
                                        dask_address=dask_address):
            done(p, ev, error)
    else:
        for p in todo:
            ev, error = compute_safe(p, kw, progress(p) if progress else None)
            done(p, ev, error)
    return results


def compute_safe(p: Path, kw: dict[str, Any], progress: Progress | None = None) -> tuple[TrialEvaluation | None, str | None]:
    """:func:`compute_trial` that returns a VtbenchError as a message (for worker processes)."""
    try:
        return compute_trial(p, progress=progress, **kw), None
    except VtbenchError as e:
        return None, str(e)
