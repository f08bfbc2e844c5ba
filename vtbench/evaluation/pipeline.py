"""The evaluation of a trial: ground truth, vision, tactile, both fusions, errors, metrics.

For each trial: annotate if the ground truth is missing; then, for each run ``k`` of
``--runs`` (the paper ran every sequence 5 times), vision, tactile (started at the first
contact from the last vision pose, as the paper does) and the two fusions, each with a seed
derived from the base seed, the trial id and ``k``. Estimates go to
``derived/estimates/<estimator>/run_<k>.csv``, per-frame errors to ``derived/errors.csv`` and
the summary to ``derived/metrics.json`` (all atomic). Raw data is only read. A trial whose
metrics were computed with the same configuration, seed, runs and estimators is skipped unless
``force``.
"""

from __future__ import annotations

import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vtbench.errors import VtbenchError
from vtbench.estimates import EstimateTrack
from vtbench.evaluation import errors as err
from vtbench.evaluation.config import ESTIMATORS, EvalConfig
from vtbench.io import atomic
from vtbench.io.lock import locks_trials
from vtbench.io.trial import Trial, check_frames_readable, load_trial, load_truth

METRICS_FILE = "metrics.json"
ERRORS_FILE = "errors.csv"
METRICS_VERSION = 1

Progress = Callable[[str, float], None]  # (stage description, fraction done of this trial)


@dataclass
class StageTimes:
    seconds: dict[str, float]

    def add(self, stage: str, dt: float) -> None:
        self.seconds[stage] = self.seconds.get(stage, 0.0) + dt


def run_seed(seed: int, trial_id: str, run: int) -> int:
    """The seed of run ``run`` of a trial: stable across processes and machines."""
    ss = np.random.SeedSequence([int(seed), zlib.crc32(trial_id.encode()), int(run)])
    return int(ss.generate_state(1, dtype=np.uint32)[0])


def estimate_path(trial: Trial, estimator: str, run: int) -> Path:
    return trial.derived_dir / "estimates" / estimator / f"run_{run}.csv"


def needed_estimators(requested: list[str]) -> list[str]:
    """Requested estimators plus what they depend on, in pipeline order."""
    bad = [e for e in requested if e not in ESTIMATORS]
    if bad:
        raise VtbenchError(f"unknown estimator(s) {bad}; choose from {', '.join(ESTIMATORS)}")
    need = set(requested)
    if need & {"fusion", "fusion-adaptive", "fusion-smoothed"}:
        need |= {"vision", "tactile"}
    if "tactile" in need:
        need.add("vision")  # the tactile prior is the last vision pose before contact
    return [e for e in ESTIMATORS if e in need]


def ensure_groundtruth(trial: Trial, cfg: EvalConfig):  # -> GroundTruth
    from vtbench.groundtruth.annotate import AnnotateOptions, annotate_and_save
    from vtbench.groundtruth.io import load_groundtruth

    annotate_and_save(trial, AnnotateOptions(interpolate_gaps=cfg.eval.gt_interpolate_gaps))  # skips if up to date
    return load_groundtruth(trial)


def prior_before_contact(vision: EstimateTrack, t_contact_ns: int) -> np.ndarray | None:
    """The last valid vision pose at or before the first contact (the paper's tactile prior);
    if vision never had a pose before, the first one after; None if vision never had one."""
    v = vision.valid
    before = v & (vision.t_ns <= t_contact_ns)
    if before.any():
        return vision.T_wrist_object[np.flatnonzero(before)[-1]]
    if v.any():
        return vision.T_wrist_object[np.flatnonzero(v)[0]]
    return None


def first_contact_ns(trial: Trial) -> int | None:
    """First hand sample with a contact flag (what the hand reports), else the event."""
    c = trial.hand.contact.any(axis=1)
    if c.any():
        return int(trial.hand.t_ns[np.flatnonzero(c)[0]])
    return trial.event_t_ns("first_contact")


def _load_object(trial: Trial):
    from vtbench.objects import get_object

    return get_object(trial.meta.object.name, model_dir=trial.meta.object.model_dir)


@dataclass
class TrialEvaluation:
    """Everything an evaluation computes for one trial; written by :func:`write_evaluation`."""

    trial_dir: Path
    tracks: dict[str, list[EstimateTrack]]
    frames: pd.DataFrame
    metrics: dict[str, Any]


def _stamp(cfg: EvalConfig, wanted: list[str], runs: int, seed: int) -> dict[str, Any]:
    return {"config": cfg.digest(), "seed": int(seed), "runs": int(runs), "estimators": wanted,
            "version": METRICS_VERSION}


def up_to_date(trial_dir: str | Path, cfg: EvalConfig, estimators: list[str], runs: int, seed: int) -> dict[str, Any] | None:
    """The stored metrics if they were computed with exactly this configuration, else None."""
    from vtbench.io.trial import read_json

    mpath = Path(trial_dir) / "derived" / METRICS_FILE
    if not mpath.is_file():
        return None
    old = read_json(mpath)
    return old if old.get("stamp") == _stamp(cfg, needed_estimators(estimators), runs, seed) else None


def compute_trial(
    trial_dir: str | Path,
    *,
    cfg: EvalConfig,
    estimators: list[str],
    runs: int = 5,
    seed: int = 0,
    progress: Progress | None = None,
    reuse_upstream: bool = False,
) -> TrialEvaluation:
    """Run the estimators on one trial (whose ground truth exists) and compute the errors.
    Reads only; see :func:`write_evaluation`. ``reuse_upstream``: take the vision and tactile
    tracks of each run from ``derived/estimates/`` where an earlier evaluation left them
    (the fusions are cheap; iterate on them without re-running the estimators)."""
    from vtbench.groundtruth.io import load_groundtruth

    trial = load_trial(trial_dir)
    if runs < 1:
        raise VtbenchError(f"--runs must be >= 1, got {runs}")
    wanted = needed_estimators(estimators)
    report = progress or (lambda stage, frac: None)
    times = StageTimes({})
    gt = load_groundtruth(trial)
    obj = _load_object(trial)
    t_contact = first_contact_ns(trial)
    t_open = trial.event_t_ns("open_command")

    tracks: dict[str, list[EstimateTrack]] = {e: [] for e in wanted}
    vp = cfg.vision_params() if "vision" in wanted else None
    tp = cfg.tactile_params() if "tactile" in wanted else None
    motion = None
    n_steps = runs * len(wanted)
    step = 0
    initial: list[dict[str, Any]] = []
    hand_cov = None

    def stored(name: str, k: int) -> EstimateTrack | None:
        path = estimate_path(trial, name, k)
        return EstimateTrack.load(path, name) if reuse_upstream and path.is_file() else None

    for k in range(runs):
        s = run_seed(seed, trial.trial_id, k)
        if "vision" in wanted:
            from vtbench.vision.estimator import run_vision

            report(f"vision run {k + 1}/{runs}", step / n_steps)
            t0 = time.perf_counter()
            vis = stored("vision", k)
            if vis is None:
                vis = run_vision(trial, obj, params=vp, seed=s, T_cam_wrist=gt.T_cam_wrist)
            from vtbench.fusion.inputs import hand_tag_covariance, with_hand_pose_covariance

            if hand_cov is None:
                hand_cov = hand_tag_covariance(trial, gt)
            vis = with_hand_pose_covariance(vis, gt, hand_cov)
            times.add("vision", time.perf_counter() - t0)
            tracks["vision"].append(vis)
            initial.append(_initial_detection(vis, gt, k))
            step += 1
        if "tactile" in wanted:
            from vtbench.tactile.estimator import run_tactile

            report(f"tactile run {k + 1}/{runs}", step / n_steps)
            t0 = time.perf_counter()
            prior = prior_before_contact(tracks["vision"][k], t_contact) if t_contact is not None else None
            tac = stored("tactile", k)
            if tac is None and prior is None:
                why = ("no contact in the hand stream" if t_contact is None
                       else "no vision pose to start from (the prior is the last vision pose before contact)")
                tac = EstimateTrack.empty("tactile", f"tactile: not run: {why}")
            elif tac is None:
                tac = run_tactile(trial, obj, prior=prior, params=tp, seed=s)
            times.add("tactile", time.perf_counter() - t0)
            tracks["tactile"].append(tac)
            step += 1
        # fusion-smoothed: the adaptive fusion's settings, smoothed back over the trial (offline)
        for name, fp in (("fusion", cfg.fusion), ("fusion-adaptive", cfg.fusion_adaptive),
                         ("fusion-smoothed", cfg.fusion_adaptive)):
            if name not in wanted:
                continue
            from vtbench.fusion.ekf import fuse
            from vtbench.fusion.inputs import finger_motion

            report(f"{name} run {k + 1}/{runs}", step / n_steps)
            t0 = time.perf_counter()
            if motion is None:
                motion = finger_motion(trial.hand)
            from vtbench.fusion.inputs import adaptive_inputs

            kw = adaptive_inputs(tracks["tactile"][k], fp, tp or cfg.tactile_params()) if fp.variant == "adaptive" else {}
            fused = fuse(tracks["vision"][k], tracks["tactile"][k], motion, first_contact_ns=t_contact,
                         open_command_ns=t_open, params=fp, estimator_name=name,
                         smooth=name == "fusion-smoothed", **kw)
            times.add(name, time.perf_counter() - t0)
            tracks[name].append(fused)
            step += 1

    report("errors", 1.0)
    warnings = no_pose_warnings(tracks)
    if all(not any(tr.valid.any() for tr in runs_) for runs_ in tracks.values()):
        raise VtbenchError("no pose from any estimator: " + "; ".join(warnings), trial.path)
    ev = evaluation_from_tracks(trial, tracks, gt, cfg, runs=runs, seed=seed, initial=initial,
                                stage_seconds=times.seconds)
    return ev


def evaluation_from_tracks(
    trial: Trial,
    tracks: dict[str, list[EstimateTrack]],
    gt: Any,
    cfg: EvalConfig,
    *,
    runs: int,
    seed: int,
    initial: list[dict[str, Any]] | None = None,
    stage_seconds: dict[str, float] | None = None,
) -> TrialEvaluation:
    """Per-frame errors and the metrics summary of given estimate tracks (``tracks[name][k]``
    is run ``k`` of estimator ``name``) against the ground truth ``gt`` (and the truth of a
    synthetic trial)."""
    truth = load_truth(trial)
    t_contact = first_contact_ns(trial)
    t_open = trial.event_t_ns("open_command")
    wanted = list(tracks)
    frames = _error_frames(tracks, gt, truth, cfg, t_contact, t_open)
    duration_s = (trial.frame_t_ns[-1] - trial.frame_t_ns[0]) / 1e9
    times = stage_seconds or {}
    metrics = {
        "trial_id": trial.trial_id,
        "object": trial.meta.object.name,
        "stamp": _stamp(cfg, wanted, runs, seed),
        "runs": runs,
        "first_contact_ns": t_contact,
        "open_command_ns": t_open,
        "duration_s": duration_s,
        "stage_seconds": times,
        "realtime_factor": {k: v / runs / duration_s for k, v in times.items()} if duration_s > 0 else {},
        "initial_detection": initial or [],
        "estimators": _summaries(frames, wanted, runs),
        "warnings": no_pose_warnings(tracks),
        "diagnostics": {name: [tr.diagnostics for tr in runs_] for name, runs_ in tracks.items()},
    }
    return TrialEvaluation(trial.path, tracks, frames, _finite(metrics))


def write_evaluation(ev: TrialEvaluation) -> None:
    """Write estimates, per-frame errors and metrics under the trial's ``derived/``, atomically;
    metrics last, so a trial with metrics.json is complete."""
    trial = load_trial(ev.trial_dir)
    for name, runs in ev.tracks.items():
        for k, tr in enumerate(runs):
            tr.save(estimate_path(trial, name, k))
    frames = ev.frames
    old_path = trial.derived_dir / ERRORS_FILE
    if old_path.is_file():  # keep the rows of other estimators (e.g. imported BOP results)
        old = pd.read_csv(old_path)
        keep = old[~old["estimator"].isin(list(ev.tracks))]
        if len(keep):
            frames = pd.concat([frames, keep], ignore_index=True)
    atomic.write_with(old_path, lambda p: frames.to_csv(p, index=False, float_format="%.9g"))
    atomic.write_json(trial.derived_dir / METRICS_FILE, ev.metrics)


def evaluate_trial(
    trial_dir: str | Path,
    *,
    cfg: EvalConfig,
    estimators: list[str],
    runs: int = 5,
    seed: int = 0,
    force: bool = False,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Annotate if needed, compute and write one trial; returns its metrics. Skipped (stored
    metrics returned) when already evaluated with the same settings, unless ``force``."""
    if not force:
        old = up_to_date(trial_dir, cfg, estimators, runs, seed)
        if old is not None:
            return old
    trial = load_trial(trial_dir)
    t0 = time.perf_counter()
    (progress or (lambda s, f: None))("ground truth", 0.0)
    ensure_groundtruth(trial, cfg)
    t_gt = time.perf_counter() - t0
    ev = compute_trial(trial_dir, cfg=cfg, estimators=estimators, runs=runs, seed=seed, progress=progress)
    ev.metrics["stage_seconds"]["annotate"] = t_gt
    write_evaluation(ev)
    return ev.metrics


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


def _initial_detection(vis: EstimateTrack, gt, run: int) -> dict[str, Any]:
    """Table 2: the error of the first vision pose against the ground truth of its frame."""
    from vtbench import metrics as m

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


def _error_frames(tracks, gt, truth, cfg: EvalConfig, t_contact, t_open) -> pd.DataFrame:
    phases = err.phase_of(gt.frame_t_ns, t_contact, t_open)
    ages = {
        "vision": cfg.eval.vision_max_age_s,
        "tactile": cfg.eval.tactile_max_age_s,
        "fusion": cfg.eval.fusion_max_age_s,
        "fusion-adaptive": cfg.eval.fusion_max_age_s,
        "fusion-smoothed": cfg.eval.fusion_max_age_s,
    }
    refs = [("gt", gt.frame_t_ns, gt.T_wrist_object, gt.ok)]
    if truth is not None:
        refs.append(("truth", truth.frame_t_ns, truth.T_wrist_object, np.ones(len(truth.frame_t_ns), bool)))
    parts = []
    for name, runs in tracks.items():
        for k, tr in enumerate(runs):
            for ref_name, rt, rT, rok in refs:
                df = err.frame_errors(tr, rt, rT, rok, max_age_ns=int(ages[name] * 1e9), phases=phases)
                df.insert(0, "reference", ref_name)
                df.insert(0, "run", k)
                df.insert(0, "estimator", name)
                parts.append(df)
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=err.ERROR_COLUMNS)


def _summaries(frames: pd.DataFrame, wanted: list[str], runs: int) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name in wanted:
        est = frames[frames["estimator"] == name]
        entry: dict[str, Any] = {}
        for ref in sorted(est["reference"].unique()):
            sub = err.window(est[est["reference"] == ref], name)
            cell = err.summarize(sub)
            cell["n_runs"] = runs
            cell["per_run"] = [err.summarize(err.window(g, name)) for _, g in sub.groupby("run")]
            cell["phases"] = {ph: err.summarize(g) for ph, g in sub.groupby("phase")}
            entry[f"vs_{ref}"] = cell
        out[name] = entry
    return out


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
    wherever asked, reading trials by path, and their results come back to this process, which
    writes them. Results are identical whichever way (seeds derive from the trial id and run
    index). A trial that fails with a VtbenchError is reported through ``on_done`` and skipped.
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
        old = None if force else up_to_date(p, cfg, estimators, runs, seed)
        if old is not None:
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
        from functools import partial

        from vtbench.evaluation.distributed import map_tasks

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
