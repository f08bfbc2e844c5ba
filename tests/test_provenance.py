"""Stored runs taken again (`vtbench.evaluation.provenance`): a run is taken from `derived/`
exactly when everything it read is the same, bit for bit what computing it gives, and computed
again after any change of its inputs, parameters, seed, upstream track or file."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pandas as pd
import pytest
from evalfactory import make_evaluated_trial
from scipy.spatial.transform import Rotation

from vtbench.estimates import EstimateTrack
from vtbench.evaluation.config import EvalConfig
from vtbench.evaluation.context import TrialContext, load_context
from vtbench.evaluation.estimator import Estimator
from vtbench.evaluation.pipeline import run_estimator
from vtbench.io.derived import DerivedStore


@dataclass(frozen=True)
class NoiseParams:
    sigma_m: float = 0.01


class Noisy(Estimator):
    """Random poses around the wrist origin from the seed, covariances, an extra column; counts
    its runs. ``repeats`` says yes for every seed (as vision does when its detections repeat)."""

    name = "noisy"
    label = "noisy"
    style: ClassVar[Mapping[str, Any]] = {}
    checks_repeat = True

    def __init__(self, sigma_m: float = 0.01) -> None:
        self.sigma_m = sigma_m
        self.calls = 0
        self.repeat_checks = 0

    def params(self, cfg: EvalConfig) -> NoiseParams:
        return NoiseParams(self.sigma_m)

    def run(self, ctx: TrialContext, upstream: Mapping[str, EstimateTrack], params: Any, seed: int) -> EstimateTrack:
        self.calls += 1
        rng = np.random.default_rng(seed)
        t = ctx.groundtruth.frame_t_ns
        n = len(t)
        T = np.repeat(np.eye(4)[None], n, axis=0)
        T[:, :3, :3] = Rotation.from_rotvec(rng.normal(0, 0.3, (n, 3))).as_matrix()
        T[:, :3, 3] = rng.normal(0, params.sigma_m, (n, 3))
        valid = np.ones(n, bool)
        valid[5] = False
        T[~valid] = np.nan
        A = rng.normal(size=(n, 6, 6))
        return EstimateTrack(self.name, t, T, valid, cov=A @ A.transpose(0, 2, 1) * 1e-5,
                             extra={"score": rng.random(n)}, diagnostics={"note": "noisy"})

    def repeats(self, ctx: TrialContext, first: EstimateTrack, params: Any, seed: int) -> bool:
        self.repeat_checks += 1
        return True


class NoisyNoRepeat(Noisy):
    def repeats(self, ctx: TrialContext, first: EstimateTrack, params: Any, seed: int) -> bool:
        self.repeat_checks += 1
        return False


def _save(ctx: TrialContext, est: Estimator, run: int, tr: EstimateTrack) -> None:
    ctx.store.save_track(est.name, run, tr)


def _same(a: EstimateTrack, b: EstimateTrack) -> None:
    assert np.array_equal(a.t_ns, b.t_ns) and np.array_equal(a.valid, b.valid)
    assert np.array_equal(a.T_wrist_object, b.T_wrist_object, equal_nan=True)  # bit for bit
    assert np.array_equal(a.cov, b.cov, equal_nan=True) and np.array_equal(a.extra["score"], b.extra["score"])
    assert a.mode == b.mode and a.diagnostics == b.diagnostics


@pytest.fixture
def ctx(tmp_path: Path) -> TrialContext:
    return load_context(make_evaluated_trial(tmp_path / "t", "t", n_frames=20, runs=1))


def test_a_stored_run_is_taken_exactly_when_nothing_it_read_changed(ctx: TrialContext) -> None:
    cfg = EvalConfig()
    est = NoisyNoRepeat()
    first, _, _ = run_estimator(ctx, est, cfg, 0, seed=7, upstream={})
    assert est.calls == 1 and first.provenance["digest"] == first.digest()
    _save(ctx, est, 0, first)
    again, _, _ = run_estimator(load_context(ctx.trial.path), est, cfg, 0, seed=7, upstream={})
    assert est.calls == 1  # taken
    _same(again, first)
    assert again.provenance == first.provenance
    # computed again: another seed, other parameters, --force
    run_estimator(ctx, est, cfg, 0, seed=8, upstream={})
    assert est.calls == 2 and est.repeat_checks == 1  # the seedless match asked, and refused
    run_estimator(ctx, NoisyNoRepeat(sigma_m=0.02), cfg, 0, seed=7, upstream={})
    run_estimator(ctx, est, cfg, 0, seed=7, upstream={}, use_stored=False)
    assert est.calls == 3
    # the stored CSV, which is what the sidecar describes, edited: computed again
    store = DerivedStore(ctx.trial.path)
    p = store.estimate_path(est.name, 0)
    df = pd.read_csv(p)
    df.loc[1, "cov_00"] *= 2.0  # one variance edited by hand
    df.to_csv(p, index=False, float_format="%.17g")
    run_estimator(load_context(ctx.trial.path), est, cfg, 0, seed=7, upstream={})
    assert est.calls == 4


def test_inputs_and_upstream_are_part_of_the_provenance(ctx: TrialContext) -> None:
    cfg = EvalConfig()
    est = NoisyNoRepeat()
    up = {"vision": ctx.store.load_track("vision", 0)}

    class Downstream(NoisyNoRepeat):
        name = "downstream"
        requires = ("vision",)

    d = Downstream()
    tr, _, _ = run_estimator(ctx, d, cfg, 0, seed=1, upstream=up)
    _save(ctx, d, 0, tr)
    run_estimator(load_context(ctx.trial.path), d, cfg, 0, seed=1, upstream=up)
    assert d.calls == 1
    moved = replace(up["vision"], T_wrist_object=up["vision"].T_wrist_object * (1 + 1e-15))
    run_estimator(load_context(ctx.trial.path), d, cfg, 0, seed=1, upstream={"vision": moved})
    assert d.calls == 2  # an upstream track one ulp off
    # a raw file of the trial changed (one event 1 ns later): every run is stale
    tr, _, _ = run_estimator(ctx, est, cfg, 0, seed=7, upstream={})
    _save(ctx, est, 0, tr)
    ev = ctx.trial.path / "events.csv"
    lines = ev.read_text().splitlines()
    t, name = lines[-1].split(",")
    lines[-1] = f"{int(t) + 1},{name}"
    ev.write_text("\n".join(lines) + "\n")
    run_estimator(load_context(ctx.trial.path), est, cfg, 0, seed=7, upstream={})
    assert est.calls == 2


def test_a_repeating_estimator_takes_a_run_made_with_another_seed_once_it_repeats(ctx: TrialContext) -> None:
    cfg = EvalConfig()
    est = Noisy()
    tr, _, _ = run_estimator(ctx, est, cfg, 0, seed=1000, upstream={})  # e.g. the demo's noise study
    _save(ctx, est, 0, tr)
    got, _, _ = run_estimator(load_context(ctx.trial.path), est, cfg, 0, seed=0, upstream={})
    assert est.calls == 1 and est.repeat_checks == 1
    _same(got, tr)
    assert got.provenance["seed"] != tr.provenance["seed"]  # this run's provenance, not the stored one's


def test_reuse_upstream_of_a_track_without_provenance_claims_none(ctx: TrialContext) -> None:
    """A track the fabricated evaluation wrote (no sidecar) taken with --reuse-upstream is
    saved again without a sidecar, so that no later evaluation takes it unasked."""
    from vtbench.evaluation import registry

    vis = registry.get("vision")
    store = DerivedStore(ctx.trial.path)
    assert store.load_stored("vision", 0) is None
    tr, _, _ = run_estimator(ctx, vis, EvalConfig(), 0, seed=0, upstream={}, reuse_upstream=True)
    assert tr.provenance == {}
    store.save_track("vision", 0, tr)
    assert not store.sidecar_path("vision", 0).exists() and store.load_stored("vision", 0) is None


def test_the_trial_digest_ignores_the_annotations_timing_but_not_its_result(tmp_path):
    """Annotating the same trial again rewrites summary.json with another ``ms_per_frame``:
    the inputs digest must not change (no re-evaluation for nothing); any other field must."""
    import json

    from vtbench.evaluation.provenance import trial_files_digest
    from vtbench.groundtruth.io import gt_dir

    g = gt_dir(tmp_path)
    g.mkdir(parents=True)
    (g / "groundtruth.csv").write_text("frame,t_ns\n0,1\n")
    summary = {"trial_id": "t", "ok_frames": 10, "ms_per_frame": 20.5}
    (g / "summary.json").write_text(json.dumps(summary))
    d0 = trial_files_digest(tmp_path)
    (g / "summary.json").write_text(json.dumps({**summary, "ms_per_frame": 47.25}, indent=2))
    assert trial_files_digest(tmp_path) == d0
    (g / "summary.json").write_text(json.dumps({**summary, "ok_frames": 9}))
    assert trial_files_digest(tmp_path) != d0
    (g / "groundtruth.csv").write_text("frame,t_ns\n0,2\n")
    assert trial_files_digest(tmp_path) != d0
    (g / "summary.json").write_text("{not json")  # a damaged file still counts, by its bytes
    assert trial_files_digest(tmp_path) != d0
