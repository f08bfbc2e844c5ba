"""Diagnostics go through `logging`: quiet by default, shown on stderr with `vtbench -v`."""

from __future__ import annotations

from trialfactory import make_trial

from vtbench.cli.main import main


def test_vision_fallback_without_ground_truth_is_logged_only_with_v(tmp_path, capsys):
    from vtbench.cli.main import setup_logging
    from vtbench.io.trial import load_trial
    from vtbench.objects import get_object
    from vtbench.vision.estimator import run_vision
    from vtbench.vision.params import VisionParams

    make_trial(tmp_path / "t", n_frames=2)
    trial = load_trial(tmp_path / "t")
    obj = get_object(trial.meta.object.name)
    params = VisionParams.from_dict({"n_views": 4})
    try:
        setup_logging(0)
        tr = run_vision(trial, obj, params=params)
        assert not tr.valid.any()  # no hand pose: nothing in the wrist frame
        assert "without a hand pose" not in capsys.readouterr().err
        setup_logging(1)
        run_vision(trial, obj, params=params)
        err = capsys.readouterr().err
        assert "without a hand pose" in err and str(trial.path) in err
    finally:
        setup_logging(0)


def test_v_is_a_root_option():
    assert main(["-v", "--version"]) == 0
