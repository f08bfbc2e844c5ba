"""The main job on the embedded default: synthetic trials -> ground truth -> eval -> report.

Full: the ``paper-sim`` dataset (three can and two box trials with the conditions of Table 3),
the paper's offline noise study (``tune``, its own seed) for the fusion's R, all estimators with
5 runs each, and the report. Quick: one short trial per object, one run, default R. Both use
the rig as imperfect as a real one: the realism block of the ``paper-sim`` manifest (the quick
box and can take box_1's and can_1's share of it); ``clean=True`` leaves it off.
No rig and no download are needed.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable, Collection
from dataclasses import dataclass, field
from pathlib import Path

from vtbench.errors import VtbenchError
from vtbench.evaluation.config import ESTIMATORS, load_config, write_config
from vtbench.evaluation.pipeline import evaluate_many
from vtbench.evaluation.tune import noise_study, tuned_config
from vtbench.io.trial import find_trials, load_meta
from vtbench.report.build import build_report
from vtbench.sim.dataset import generate_dataset, load_manifest, resolve_dataset
from vtbench.sim.rig import generate_trial
from vtbench.sim.scenario import load_scenario, with_duration

QUICK_TRIALS = (
    # (trial id, object, scenario, seed, overrides): the real objects a few percent larger than
    # their models, as in the paper-sim manifest
    ("box_quick", "cracker_box", "side-grasp", 7, ["scene.object_scale=[1.05, 1.03, 1.015]"]),
    ("can_quick", "chips_can", "can-grasp", 8, ["scene.object_scale=[1.03, 1.03, 1.02]"]),
)
QUICK_DURATION_S = 6.0
QUICK_LIKE = {"box_quick": "box_1", "can_quick": "can_1"}  # the paper-sim trial whose realism each takes

Say = Callable[[str], None]


@dataclass
class DemoResult:
    report_dir: Path
    dataset_dir: Path
    seconds: dict[str, float] = field(default_factory=dict)
    failures: list[str] = field(default_factory=list)


def run_demo(
    out: Path,
    *,
    quick: bool = False,
    workers: int = 2,
    runs: int | None = None,
    seed: int = 0,
    say: Say = print,
    sim_progress=None,
    clean: bool = False,
) -> DemoResult:
    """Generate, annotate, tune (full only), evaluate and report into ``out``; returns paths
    and the time of each stage. An existing dataset under ``out/dataset`` is reused, but a
    trial of it that is cut short or unclosed (an interrupted demo) is generated again."""
    out = Path(out)
    data = out / "dataset"
    res = DemoResult(report_dir=out, dataset_dir=data)
    runs = runs if runs is not None else (1 if quick else 5)

    t0 = time.perf_counter()
    full_data = (data / "manifest.toml").is_file()  # a full demo's dataset: reused by --quick too
    gen_quick = quick and not full_data
    ids = [t[0] for t in QUICK_TRIALS] if gen_quick else [t.id for t in load_manifest(resolve_dataset("paper-sim")).trials]
    whole = _whole_trials(data, ids, say)  # a cut-short or unclosed one is removed, to be generated again
    if len(whole) == len(ids) and (full_data or gen_quick):
        say(f"1/4 reusing the synthetic trials in {data}")
    else:
        say(f"1/4 generating synthetic trials into {data}"
            + (f" ({len(whole)} of {len(ids)} there already, whole)" if whole else "") + " ...")
        _generate(data, gen_quick, workers, sim_progress, clean, keep=whole)
    res.seconds["sim"] = time.perf_counter() - t0
    trials = find_trials(data)

    cfg = load_config(None)
    if not quick:
        t0 = time.perf_counter()
        say("2/4 noise study (vtbench tune): vision and tactile once per trial with a separate seed ...")

        errs: list[str] = []
        evaluate_many(trials, cfg=cfg, estimators=["vision", "tactile"], runs=1, seed=seed + 1000, force=False,
                      workers=workers, on_done=lambda p, r, e: errs.append(e) if e else None)
        if errs:
            raise VtbenchError(f"tuning failed: {errs[0]}")
        cfg = tuned_config(cfg, noise_study(trials))
        write_config(out / "tuned.toml", cfg, header="# written by vtbench demo (noise study on the demo trials, seed + 1000)")
        res.seconds["tune"] = time.perf_counter() - t0
    else:
        say("2/4 quick mode: default fusion noise (no noise study)")

    t0 = time.perf_counter()
    say(f"3/4 evaluating {len(trials)} trial(s): {', '.join(ESTIMATORS)}, {runs} run(s) each ...")
    done: list[str] = []

    def on_done(p: Path, r, e: str | None) -> None:
        if e:
            res.failures.append(e)
            say(f"    {p.name}: FAILED: {e}")
        else:
            done.append(p.name)
            say(f"    {p.name}: done ({len(done)}/{len(trials)})")

    evaluate_many(trials, cfg=cfg, estimators=list(ESTIMATORS), runs=runs, seed=seed, force=False,
                  workers=workers, on_done=on_done)
    res.seconds["eval"] = time.perf_counter() - t0
    ok = [p for p in trials if p.name in done]
    if not ok:
        raise VtbenchError("no trial could be evaluated; see the messages above")

    t0 = time.perf_counter()
    say("4/4 writing the report ...")
    build_report(ok, out, title="vtbench demo: " + ("quick look" if quick else "paper-sim (Table 3 conditions)"))
    res.seconds["report"] = time.perf_counter() - t0
    return res


def unfinished_reason(trial_dir: Path) -> str | None:
    """Why the synthetic trial at ``trial_dir`` is not whole, or None: still ``recording`` (its
    generation was killed or failed), cut short (:meth:`TrialMeta.interrupted_synthetic`), or
    closed without its truth. VtbenchError if its meta.json cannot be read."""
    meta = load_meta(trial_dir)
    if meta.status == "recording":
        return "unclosed (status 'recording': its generation was stopped or failed)"
    if meta.interrupted_synthetic() is not None:
        k = meta.extra.get("interrupted")
        k = k if isinstance(k, dict) else {}
        return (f"cut short (extra.ended_by: {meta.extra.get('ended_by')}: {k.get('frames', '?')} of"
                f" {k.get('frames_planned', '?')} frames)")
    if meta.rig_written() and not (trial_dir / "truth").is_dir():
        return "closed without its truth/"
    return None


def _whole_trials(data: Path, ids: list[str], say: Say) -> list[str]:
    """The trials of ``ids`` under ``data`` that are whole (reused). One the demo wrote (a
    synthetic trial of that id) that is cut short or unclosed is removed, to be generated
    again, never evaluated as if whole; anything else in the way is refused, naming it."""
    whole = []
    for tid in ids:
        p = data / tid
        if not p.exists() or p.is_dir() and not any(p.iterdir()):
            continue
        fix = "remove it or give vtbench demo a new --out"
        if not (p / "meta.json").is_file():
            raise VtbenchError(f"in the way of the demo's trial {tid!r} and not a trial (no meta.json): {fix}", p)
        try:
            why = unfinished_reason(p)
            meta = load_meta(p)
        except VtbenchError as e:
            raise VtbenchError(f"the demo's trial {tid!r} cannot be reused (meta.json: {e.message}): {fix}", p) from None
        if why is None:
            whole.append(tid)
            continue
        if meta.source != "sim" or meta.trial_id != tid:
            raise VtbenchError(f"{why}, and not a trial the demo wrote (source {meta.source!r}, trial_id"
                               f" {meta.trial_id!r}): {fix}", p)
        say(f"    {p}: {why}: generating it again")
        shutil.rmtree(p)
    return whole


def _generate(data: Path, quick: bool, workers: int, progress, clean: bool = False, keep: Collection[str] = ()) -> None:
    """Generate the demo's trials into ``data`` but those in ``keep`` (whole already)."""
    if not quick:
        generate_dataset(resolve_dataset("paper-sim"), data, workers=workers, progress=progress, clean=clean,
                         keep=keep)
        return
    paper = load_manifest(resolve_dataset("paper-sim"))
    like = {t.id: t for t in paper.trials}

    data.mkdir(parents=True, exist_ok=True)
    for tid, obj, scenario, s, overrides in QUICK_TRIALS:
        if tid in keep:
            continue
        real = paper.realism_of(like[QUICK_LIKE[tid]], clean)
        sc = with_duration(load_scenario(scenario, real + overrides), QUICK_DURATION_S)
        cb = None
        if progress is not None:
            task = progress.add_task(tid, total=None)
            cb = lambda d, t, task=task: progress.update(task, completed=d, total=t)  # noqa: E731
        generate_trial(sc, obj, s, data / tid, cb, workers=workers, trial_id=tid)
