"""The evaluation pipeline end to end on synthetic trials (slow: sim + annotate + estimators)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vtbench.cli.main import main

FAST = ["timing.time_scale=0.3", "camera.fps=10", "scene.clutter=1", "scene.table_texture_px=256"]
EVAL_FAST = ["--set", "tactile.n_particles=300", "--set", "vision.n_views=24"]


def _sim(out, overrides, seed=5):
    from vtbench.sim.rig import generate_trial
    from vtbench.sim.scenario import load_scenario

    return generate_trial(load_scenario("side-grasp", FAST + overrides), "cracker_box", seed, out)


@pytest.mark.slow
def test_fusion_keeps_the_vision_pose_when_the_object_slips_out_of_the_hand(tmp_path):
    """Touch loses the object through the scene (it slips out of the closed hand at 6 s of the
    scenario's timeline, before the open command): the fusion must carry on with vision."""
    from vtbench.estimates import EstimateTrack
    from vtbench.io.trial import load_trial

    # the hand does not lift afterwards, so its curled fingers cannot reach the object again
    trial = _sim(tmp_path / "slip", ["timing.slip_s=6.0", "hand.lift_height_m=0.0", "camera.target=[0.03, 0.0, 0.2]"])
    assert main(["eval", str(trial), "--runs", "1", *EVAL_FAST]) == 0
    t = load_trial(trial)
    t_slip = t.frame_t_ns[0] + int(6.0 * 0.3 * 1e9)
    t_open = t.event_t_ns("open_command")
    est = {n: EstimateTrack.load(trial / "derived" / "estimates" / n / "run_0.csv")
           for n in ("vision", "tactile", "fusion", "fusion-adaptive")}
    tac = est["tactile"]
    assert tac.valid[(tac.t_ns > t.event_t_ns("first_contact")) & (tac.t_ns < t_slip)].mean() > 0.9
    after = (tac.t_ns > t_slip + int(0.3e9)) & (tac.t_ns < t_open)
    assert after.any() and not tac.valid[after].any()
    for name in ("fusion", "fusion-adaptive"):
        fu = est[name]
        v = est["vision"]
        q = v.t_ns[(v.t_ns > t_slip + int(0.8e9)) & (v.t_ns < t_open) & v.valid]
        assert len(q) >= 3
        Tf, okf = fu.at(q, max_age_ns=int(0.05e9))
        Tv, _ = v.at(q, max_age_ns=0)
        assert okf.all(), name
        gap = np.linalg.norm(Tf[:, :3, 3] - Tv[:, :3, 3], axis=1)
        assert np.median(gap) < 0.01, (name, gap)


@pytest.mark.slow
def test_eval_twice_gives_identical_numbers(tmp_path):
    trial = _sim(tmp_path / "t", [])
    assert main(["eval", str(trial), "--runs", "2", *EVAL_FAST]) == 0
    first = json.loads((trial / "derived" / "metrics.json").read_text())["estimators"]
    errors1 = (trial / "derived" / "errors.csv").read_text()
    assert main(["eval", str(trial), "--runs", "2", "--force", *EVAL_FAST]) == 0
    second = json.loads((trial / "derived" / "metrics.json").read_text())["estimators"]
    assert first == second
    assert errors1 == (trial / "derived" / "errors.csv").read_text()
    # raw data untouched, derived data present
    assert sorted(p.name for p in trial.iterdir()) == ["camera", "derived", "events.csv", "hand", "meta.json", "truth"]


@pytest.mark.slow
def test_no_pose_from_any_estimator_fails_the_trial_and_says_why(tmp_path, capsys):
    """Issue 15: an estimator without a pose says why; a trial without any pose fails (exit 2)."""
    trial = _sim(tmp_path / "t", [])
    # an acceptance no frame can pass (more inliers than SIFT gives keypoints): vision never
    # detects, so nothing else can start
    code = main(["eval", str(trial), "--runs", "1", *EVAL_FAST, "--set", "vision.min_inliers=5000"])
    err = " ".join(capsys.readouterr().err.split())  # rich wraps long lines
    assert code == 2
    assert "no pose from any estimator" in err and "vision: no detection in" in err
    assert "most often: too few keypoints" in err
    assert "tactile: not run" in err


def test_vision_run_repeats_exactly_when_its_detections_do(tmp_path):
    """Runs k > 0 of vision take run 0's track when every detection attempt has the same
    outcome with their seed (the seed reaches vision only through RANSAC): the check agrees
    with a full second run, and any changed attempt makes it run in full."""
    from vtbench.evaluation.config import EvalConfig
    from vtbench.evaluation.context import load_context
    from vtbench.evaluation.pipeline import ensure_groundtruth
    from vtbench.io.trial import load_trial
    from vtbench.vision.estimator import repeats_with_seed, run_vision

    trial = _sim(tmp_path / "t", [])
    cfg = EvalConfig()
    ensure_groundtruth(load_trial(trial), cfg)
    ctx = load_context(trial)
    p, T = cfg.vision_params(), ctx.groundtruth.T_cam_wrist
    a = run_vision(ctx.trial, ctx.obj, params=p, seed=1, T_cam_wrist=T)
    b = run_vision(ctx.trial, ctx.obj, params=p, seed=2, T_cam_wrist=T)
    tried = np.isfinite(a.extra["det_attempt"])
    assert tried[0] and a.diagnostics["detector_calls"] == tried.sum()
    same = (np.array_equal(a.T_wrist_object, b.T_wrist_object, equal_nan=True) and a.mode == b.mode
            and a.diagnostics == b.diagnostics)
    assert repeats_with_seed(ctx.trial, ctx.obj, a, params=p, seed=2, T_cam_wrist=T) == same
    assert repeats_with_seed(ctx.trial, ctx.obj, a, params=p, seed=1, T_cam_wrist=T)
    changed = a.extra["det_attempt"].copy()
    changed[0] = (changed[0] + 1) % 2**24
    a.extra["det_attempt"] = changed
    assert not repeats_with_seed(ctx.trial, ctx.obj, a, params=p, seed=1, T_cam_wrist=T)
