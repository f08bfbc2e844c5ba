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
