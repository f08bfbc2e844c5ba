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
metrics were computed with the same configuration, seed, runs and estimators from the same raw
files and ground truth is skipped unless ``force``; otherwise a stored run with this run's provenance is taken instead of computed
(:mod:`vtbench.evaluation.provenance`; not with ``force``).
"""

from __future__ import annotations

import logging
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vtbench import metrics as m
from vtbench.errors import VtbenchError
from vtbench.estimates import EstimateTrack
from vtbench.evaluation import errors as err
from vtbench.evaluation import provenance, registry
from vtbench.evaluation.config import EvalConfig
from vtbench.evaluation.context import TrialContext, cached_context, load_context
from vtbench.evaluation.distributed import Unit, run_units
from vtbench.evaluation.estimator import Estimator
from vtbench.groundtruth.annotate import (
    AnnotateOptions,
    AnnotationResult,
    annotate_and_save,
    annotate_trial,
    is_up_to_date,
    stored_wrist_file,
)
from vtbench.groundtruth.io import GroundTruth, write_groundtruth
from vtbench.hand.events import input_warnings
from vtbench.io.derived import DerivedStore
from vtbench.io.lock import locks_trials
from vtbench.io.trial import Trial, check_frames_readable, check_trial_object, load_trial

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
    annotate_and_save(trial, groundtruth_options(trial, cfg))
    return DerivedStore.of(trial).load_groundtruth(trial)


@dataclass
class TrialEvaluation:
    """Everything an evaluation computes for one trial; written by :func:`write_evaluation`."""

    trial_dir: Path
    tracks: dict[str, list[EstimateTrack]]
    frames: pd.DataFrame
    metrics: dict[str, Any]


def _stamp(cfg: EvalConfig, wanted: list[str], runs: int, seed: int,
           trial_dir: str | Path | None = None) -> dict[str, Any]:
    # the contact and motion rules in full (threshold 0: the trial's own): the report reads the
    # trial's events with the rules its metrics were computed with; ``inputs``: the trial's raw
    # files and ground truth (provenance.trial_files_digest), so that metrics of data since
    # edited, re-imported or re-annotated are not taken as up to date
    stamp = {"config": cfg.digest(), "seed": int(seed), "runs": int(runs), "estimators": wanted,
             "version": METRICS_VERSION, "contact": dict(cfg.contact), "events": dict(cfg.events)}
    if trial_dir is not None:
        stamp["inputs"] = provenance.trial_files_digest(trial_dir)
    return stamp


def up_to_date(store: DerivedStore, cfg: EvalConfig, estimators: list[str], runs: int, seed: int) -> dict[str, Any] | None:
    """The stored metrics if they were computed with exactly this configuration from the
    trial's files as they are now (raw files and ground truth), else None."""
    if not store.has_metrics():
        return None
    try:
        old = store.read_metrics()
    except VtbenchError:  # damaged (a truncated copy): derived data, so it is computed again
        return None
    stamp = _stamp(cfg, needed_estimators(estimators), runs, seed, store.trial_dir)
    return old if old.get("stamp") == stamp else None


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
    use_stored: bool = True,
) -> TrialEvaluation:
    """Run the needed estimators on one trial and compute the errors, here, serially. Reads
    only; see :func:`write_evaluation`. ``reuse_upstream``: estimators marked ``reusable``
    (vision, tactile) take each run's track from ``derived/estimates/`` where an earlier
    evaluation left it (the fusions are cheap; iterate on them without re-running the
    estimators). With ``use_stored`` a stored run whose provenance is this one's is taken
    (:func:`run_estimator`). :func:`evaluate_many` runs the same steps as units on workers."""
    if runs < 1:
        raise VtbenchError(f"--runs must be >= 1, got {runs}")
    ctx = ctx.with_rules(*cfg.grasp_rules(ctx.trial.meta.hand.contact_threshold))
    wanted = registry.resolve(estimators)
    report = progress or (lambda stage, frac: None)
    seconds: dict[str, float] = {}
    cpu: dict[str, float] = {}
    tracks: dict[str, list[EstimateTrack]] = {e.name: [] for e in wanted}
    n_steps = runs * len(wanted)
    step = 0
    for k in range(runs):
        done: dict[str, EstimateTrack] = {}
        for est in wanted:
            report(f"{est.name} run {k + 1}/{runs}", step / n_steps)
            first = tracks[est.name][0] if k > 0 and est.checks_repeat else None
            tr, secs, cpu_s = run_estimator(ctx, est, cfg, k, seed, done, reuse_upstream, first, use_stored)
            seconds[est.name] = seconds.get(est.name, 0.0) + secs
            cpu[est.name] = cpu.get(est.name, 0.0) + cpu_s
            done[est.name] = tr
            tracks[est.name].append(tr)
            step += 1
    report("errors", 1.0)
    return finish_evaluation(ctx, tracks, cfg, runs=runs, seed=seed, stage_seconds=seconds, stage_cpu_seconds=cpu)


def run_estimator(ctx: TrialContext, est: Estimator, cfg: EvalConfig, run: int, seed: int,
                  upstream: dict[str, EstimateTrack], reuse_upstream: bool = False,
                  first: EstimateTrack | None = None, use_stored: bool = True) -> tuple[EstimateTrack, float, float]:
    """Run ``run`` of ``est`` on the trial (its seed from :func:`run_seed`), given the same
    run's tracks of what it requires; returns the completed track with its provenance, its wall
    seconds and the CPU seconds of this process meanwhile.

    Taken instead of computed, in this order: with ``reuse_upstream`` the stored track of a
    ``reusable`` estimator, unchecked; the stored track whose provenance is this run's
    (:mod:`vtbench.evaluation.provenance`: same code, inputs, parameters, upstream tracks and
    seed); for an estimator that ``checks_repeat`` (vision, whose seed only reaches RANSAC),
    ``first`` (run 0's track) or a stored track made with another seed when
    :meth:`Estimator.repeats` says this seed gives it too. ``use_stored=False`` (``eval
    --force``) takes no stored track but with ``reuse_upstream``."""
    ctx = ctx.with_rules(*cfg.grasp_rules(ctx.trial.meta.hand.contact_threshold))  # itself when set already
    params = est.params(cfg)
    s = run_seed(seed, ctx.trial_id, run)
    t0, c0 = time.perf_counter(), time.process_time()
    ups = {r: upstream[r] for r in est.requires}
    if reuse_upstream and est.reusable and ctx.store.has_track(est.name, run):
        # unchecked: the stored run as computed, with the provenance it has, or else the CSV's
        # (older versions) with none, so that it is never taken unasked later
        kept = ctx.store.load_stored(est.name, run)
        tr = est.complete(ctx, kept if kept is not None else ctx.store.load_track(est.name, run))
        return tr, time.perf_counter() - t0, time.process_time() - c0
    prov = provenance.of_run(ctx, est, cfg, params, s, ups)
    stored = ctx.store.load_stored(est.name, run) if use_stored else None
    if stored is not None and stored.provenance["key"] == prov["key"]:
        tr = est.complete(ctx, stored)
        log.info("%s: %s run %d taken from derived/ (same code, inputs, settings and seed)", ctx.trial.path,
                 est.name, run)
    elif first is not None and est.repeats(ctx, first, params, s):
        tr = first
    elif (est.checks_repeat and stored is not None and stored.provenance.get("seedless") == prov["seedless"]
          and est.repeats(ctx, cand := est.complete(ctx, stored), params, s)):
        tr = cand
        log.info("%s: %s run %d taken from derived/ (made with another seed that gives the same)",
                 ctx.trial.path, est.name, run)
    else:
        tr = est.complete(ctx, est.run(ctx, ups, params, s))
    prov["digest"] = tr.digest()
    return replace(tr, provenance=prov), time.perf_counter() - t0, time.process_time() - c0


def finish_evaluation(ctx: TrialContext, tracks: dict[str, list[EstimateTrack]], cfg: EvalConfig, *, runs: int,
                      seed: int, stage_seconds: dict[str, float],
                      stage_cpu_seconds: dict[str, float] | None = None) -> TrialEvaluation:
    """The evaluation of every run's tracks (``tracks[name][k]``, registry order): the first
    detections (Table 2), errors, metrics; a VtbenchError when no estimator gave any pose."""
    ctx = ctx.with_rules(*cfg.grasp_rules(ctx.trial.meta.hand.contact_threshold))
    initial = [_initial_detection(tr, ctx.groundtruth, k) for k, tr in enumerate(tracks.get("vision", []))]
    warnings = no_pose_warnings(tracks)
    if all(not any(tr.valid.any() for tr in runs_) for runs_ in tracks.values()):
        raise VtbenchError("no pose from any estimator: " + "; ".join(warnings), ctx.trial.path)
    return evaluation_from_tracks(ctx, tracks, cfg, runs=runs, seed=seed, initial=initial,
                                  stage_seconds=stage_seconds, stage_cpu_seconds=stage_cpu_seconds)


def evaluation_from_tracks(
    ctx: TrialContext,
    tracks: dict[str, list[EstimateTrack]],
    cfg: EvalConfig,
    *,
    runs: int,
    seed: int,
    initial: list[dict[str, Any]] | None = None,
    stage_seconds: dict[str, float] | None = None,
    stage_cpu_seconds: dict[str, float] | None = None,
) -> TrialEvaluation:
    """Per-frame errors and the metrics summary of given estimate tracks (``tracks[name][k]``
    is run ``k`` of estimator ``name``) against the trial's references."""
    wanted = list(tracks)
    ests = {n: registry.get(n) for n in wanted}
    frames = err.error_frames(ctx, {n: list(enumerate(v)) for n, v in tracks.items()},
                              {n: e.max_age_s(cfg) for n, e in ests.items()},
                              {n: c for n, e in ests.items() if (c := e.nees_cov(ctx, cfg)) is not None})
    duration_s = ctx.duration_s
    times = stage_seconds or {}
    metrics = {
        "trial_id": ctx.trial_id,
        "object": ctx.trial.meta.object.name,
        "stamp": _stamp(cfg, wanted, runs, seed, ctx.trial.path),
        "runs": runs,
        "first_contact_ns": ctx.first_contact_ns,
        "open_command_ns": ctx.open_command_ns,
        "events": ctx.events.to_json(),  # where the grasp events came from, and how
        "duration_s": duration_s,
        "stage_seconds": times,
        "stage_cpu_seconds": stage_cpu_seconds or {},  # CPU seconds of the process that ran each unit
        "realtime_factor": {k: v / runs / duration_s for k, v in times.items()} if duration_s > 0 else {},
        "initial_detection": initial or [],
        "warnings": (recording_warnings(ctx.trial) + input_warnings(ctx.trial) + model_warnings(ctx)
                     + no_pose_warnings(tracks)),
        "diagnostics": {name: [tr.diagnostics for tr in runs_] for name, runs_ in tracks.items()},
        "estimators": {n: estimator_summary(frames, n, runs) for n in wanted},
    }
    return TrialEvaluation(ctx.trial.path, tracks, frames, _finite(metrics))


def recording_warnings(trial: Trial) -> list[str]:
    """A line for a trial still marked ``recording`` (its recorder was killed): it is read up to
    the last complete line of each stream, and ``vtbench record --repair`` closes it (``vtbench
    info`` lists such trials itself); and one for a synthetic trial cut short (Ctrl-C, or a
    killed generation repaired: :meth:`TrialMeta.interrupted_synthetic`), evaluated on the
    frames it has."""
    cut = trial.meta.interrupted_synthetic()
    if cut is not None:
        return [f"meta.json: extra.ended_by {trial.meta.extra.get('ended_by')!r}: a {cut}; evaluated on the frames"
                " it has"]
    if trial.meta.status != "recording":
        return []
    if trial.meta.rig_written():
        return ["meta.json: status 'recording': an unclosed synthetic trial (its vtbench sim was killed or failed),"
                " without truth/, evaluated up to the last complete line of each stream; close it with `vtbench"
                " record --repair` (its truth re-planned from its scenario and seed) or run vtbench sim again"]
    return ["meta.json: status 'recording': an unclosed recording (the recorder was killed?), evaluated up to the"
            " last complete line of each stream; close it with `vtbench record --repair`"]


def model_warnings(ctx: TrialContext) -> list[str]:
    """A line if the object model the trial is evaluated with is not the one it was recorded
    with (``object.model_sha256`` of ``meta.json``, written by ``sim``, ``record`` and ``import``):
    the model was edited, converted or replaced since, and the object tags' mounts (in its frame)
    and what the estimators match against may no longer be the object in the frames."""
    o = ctx.trial.meta.object
    if not o.model_sha256 or o.model_sha256 == ctx.obj.content_hash:
        return []
    where = o.model_dir if o.model_dir is not None else f"the registry's {o.name!r}"
    return [f"meta.json: the object model ({where}) is not the one the trial was recorded with: its content hash is"
            f" {ctx.obj.content_hash[:12]}..., object.model_sha256 says {o.model_sha256[:12]}... (the model was edited,"
            " converted or replaced since; restore it, or import the trial again with this model)"]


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
    cfg = cfg or EvalConfig()
    cov = est.nees_cov(ctx, cfg)
    new = err.error_frames(ctx, {est.name: runs}, {est.name: est.max_age_s(cfg)}, {est.name: cov} if cov else None)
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
    """Evaluate trials serially, in ``workers`` local processes, or on a Dask cluster.

    The work is cut into units (:func:`trial_units`): per trial its ground truth (the frames'
    check and the annotation where missing), then per run each estimator once what it
    requires of that run is done, then the errors. Every unit runs on a worker
    (:func:`~vtbench.evaluation.distributed.run_units`, the costliest chain first), loading the
    trial's context from the path; results come back to this process, which writes them (the
    ground truth before the trial's estimators start, the evaluation when the trial is done).
    Results are identical whichever way (each unit's seed derives from the trial id and run
    index). A trial that fails with a VtbenchError is reported through ``on_done`` and
    skipped. Every trial's ``derived/`` is locked first (:mod:`vtbench.io.lock`): one already
    locked by another run fails the call before anything is computed.
    """
    if runs < 1:
        raise VtbenchError(f"--runs must be >= 1, got {runs}")
    wanted = needed_estimators(estimators)
    results: dict[Path, dict[str, Any]] = {}
    units: list[Unit] = []
    trials: dict[Path, Trial] = {}
    for p in trial_dirs:
        try:
            old = None if force else up_to_date(DerivedStore(p), cfg, estimators, runs, seed)
            if old is not None:  # its frames are still checked: one unreadable frame fails every command
                check_frames_readable(load_trial(p), crc=True)
        except VtbenchError as e:
            if on_done:
                on_done(p, None, str(e))
            continue
        if old is not None:
            log.info("%s: evaluated with these settings already; skipped (--force re-evaluates)", p)
            results[p] = old
            if on_done:
                on_done(p, old, None)
            continue
        try:
            trials[p] = load_trial(p, check_frames=False)
            check_trial_object(trials[p])  # before any annotation or estimator runs
            units += trial_units(trials[p], cfg, wanted, runs, seed, reuse_upstream, use_stored=not force)
        except VtbenchError as e:
            if on_done:
                on_done(p, None, str(e))

    n_units = {p: sum(1 for u in units if u.key[0] == p) for p in trial_dirs}
    n_done = dict.fromkeys(trial_dirs, 0)
    reports = {p: progress(p) for p in n_units if n_units[p]} if progress else {}

    def started(u: Unit) -> None:
        p, kind, *rest = u.key
        if p in reports:
            what = f"{rest[1]} run {rest[0] + 1}/{runs}" if kind == "estimate" else kind
            reports[p](what, n_done[p] / n_units[p])

    def finished(u: Unit, value: Any, error: str | None) -> None:
        p, kind = u.key[0], u.key[1]
        n_done[p] += 1
        if kind == "groundtruth" and value is not None:
            write_groundtruth(trials[p], value.detections, value.table, value.summary)
        elif kind == "errors":
            if value is not None:
                write_evaluation(value)
                results[p] = value.metrics
            cut = trials[p].meta.interrupted_synthetic()
            if error is not None and cut is not None:  # e.g. no hand tag yet in its first frames
                error = f"{error} (a {cut})"
            if on_done:
                on_done(p, results.get(p), error)

    # trials in batches, the longest first (so batches finish one after another and a stopped
    # eval keeps the finished trials); within a batch the costliest chain first (a batch of a
    # few trials per worker, so that its tail is short against its length)
    batch = max(8, 4 * workers)
    rank = {p: i for i, p in enumerate(sorted(trials, key=lambda p: -trials[p].n_frames))}
    for u in units:
        u.group = rank[u.key[0]] // batch
    run_units(units, finished, workers=workers, dask_address=dask_address, on_start=started)
    return results


def trial_units(trial: Trial, cfg: EvalConfig, wanted: list[str], runs: int, seed: int,
                reuse_upstream: bool = False, use_stored: bool = True) -> list[Unit]:
    """The units of one trial's evaluation, keyed ``(trial path, kind, ...)``: its
    ``groundtruth``; ``(path, "estimate", run, name)`` for every run and needed estimator,
    after the ground truth and the same run's required estimators; ``errors`` after all."""
    p = trial.path
    dur_s = max(float((trial.frame_t_ns[-1] - trial.frame_t_ns[0]) / 1e9) if trial.n_frames else 0.0, 1.0)
    gt_key = (p, "groundtruth")
    opts = groundtruth_options(trial, cfg)
    gt_cost = 0.0 if is_up_to_date(trial, opts) is not None else ANNOTATE_COST_PER_S * dur_s
    units = [Unit(gt_key, groundtruth_unit, lambda _r: (p, opts), cost=gt_cost, keep_result=False)]
    est_keys = []
    for k in range(runs):
        for name in wanted:
            est = registry.get(name)
            key = (p, "estimate", k, name)
            deps = (gt_key, *((p, "estimate", k, r) for r in est.requires))
            cost = est.cost_per_s * dur_s
            if k > 0 and est.checks_repeat:  # after run 0, which it is probably equal to
                deps, cost = (*deps, (p, "estimate", 0, name)), REPEAT_CHECK_COST * cost
            units.append(Unit(key, estimate_unit, partial(_estimate_args, p, name, cfg, k, seed, reuse_upstream, use_stored),
                              deps=deps, cost=cost))
            est_keys.append(key)
    units.append(Unit((p, "errors"), errors_unit, partial(_errors_args, p, wanted, cfg, runs, seed),
                      deps=tuple(est_keys), cost=0.02 * runs * dur_s))
    return units


ANNOTATE_COST_PER_S = 1.4  # rough CPU seconds of the AprilTag annotation per second of trial (issue 18)
REPEAT_CHECK_COST = 0.1  # rough share of a run that checking a repeat of run 0 costs (vision: its detections)


def groundtruth_options(trial: Trial, cfg: EvalConfig) -> AnnotateOptions:
    """How the evaluation annotates a trial (an external wrist pose given to ``vtbench
    annotate --wrist`` is used again)."""
    return AnnotateOptions(interpolate_gaps=cfg.eval.gt_interpolate_gaps, wrist_file=stored_wrist_file(trial))


def groundtruth_unit(trial_dir: Path, opts: AnnotateOptions) -> AnnotationResult | None:
    """Worker unit: check that every frame is readable (CRCs too: before any estimator runs)
    and annotate the trial unless its ground truth is up to date; nothing written."""
    trial = check_frames_readable(load_trial(trial_dir), crc=True)
    if is_up_to_date(trial, opts) is not None:
        return None
    return annotate_trial(trial, opts)


def estimate_unit(trial_dir: Path, name: str, cfg: EvalConfig, run: int, seed: int,
                  upstream: dict[str, EstimateTrack], reuse_upstream: bool,
                  first: EstimateTrack | None, use_stored: bool = True) -> tuple[EstimateTrack, float, float]:
    """Worker unit: :func:`run_estimator` on the trial at ``trial_dir``."""
    return run_estimator(cached_context(trial_dir, cfg.grasp_rules), registry.get(name), cfg, run, seed, upstream,
                         reuse_upstream, first, use_stored)


def _estimate_args(p: Path, name: str, cfg: EvalConfig, k: int, seed: int, reuse: bool, use_stored: bool,
                   done: dict[Any, Any]) -> tuple[Any, ...]:
    upstream = {key[3]: v[0] for key, v in done.items() if key[1] == "estimate" and key[2] == k}
    first = done[(p, "estimate", 0, name)][0] if k > 0 and (p, "estimate", 0, name) in done else None
    return p, name, cfg, k, seed, upstream, reuse, first, use_stored


def errors_unit(trial_dir: Path, tracks: dict[str, list[EstimateTrack]], cfg: EvalConfig, runs: int, seed: int,
                seconds: dict[str, float], cpu: dict[str, float]) -> TrialEvaluation:
    """Worker unit: :func:`finish_evaluation` of the trial at ``trial_dir``."""
    return finish_evaluation(cached_context(trial_dir, cfg.grasp_rules), tracks, cfg, runs=runs, seed=seed, stage_seconds=seconds,
                             stage_cpu_seconds=cpu)


def _errors_args(p: Path, wanted: list[str], cfg: EvalConfig, runs: int, seed: int,
                 done: dict[Any, Any]) -> tuple[Any, ...]:
    tracks = {n: [done[(p, "estimate", k, n)][0] for k in range(runs)] for n in wanted}
    seconds = {n: sum(done[(p, "estimate", k, n)][1] for k in range(runs)) for n in wanted}
    cpu = {n: sum(done[(p, "estimate", k, n)][2] for k in range(runs)) for n in wanted}
    return p, tracks, cfg, runs, seed, seconds, cpu
