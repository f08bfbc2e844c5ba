"""The main job end to end through the CLI, fast: a tiny synthetic trial (2 s, 10 fps, few
particles, one run) through sim -> annotate -> eval -> report, checked against the rig's truth."""

from __future__ import annotations

import numpy as np
import pandas as pd

from vtbench.cli.main import main
from vtbench.evaluation import registry

SIM_FAST = ["--set", "camera.fps=10", "--set", "scene.clutter=1", "--set", "scene.table_texture_px=256"]
EVAL_FAST = ["--set", "tactile.n_particles=200", "--set", "vision.n_views=16"]


def test_sim_annotate_eval_report_via_the_cli(tmp_path):
    trial = tmp_path / "tiny"
    rep = tmp_path / "report"
    assert main(["sim", "--scenario", "side-grasp", "--object", "cracker_box", "--duration", "2", "--seed", "3",
                 "--out", str(trial), *SIM_FAST]) == 0
    assert main(["annotate", str(trial)]) == 0
    assert main(["eval", str(trial), "--runs", "1", *EVAL_FAST]) == 0
    assert main(["report", str(trial), "--out", str(rep)]) == 0

    t3 = pd.read_csv(rep / "table3.csv")
    default = registry.default_names()  # vision, tactile, the fusions, in registry order
    assert list(t3["estimator"]) == default and {"vision", "tactile", "fusion"} <= set(default)
    assert set(t3["n_runs"]) == {1}
    truth = pd.read_csv(rep / "table3_vs_truth.csv").set_index("estimator")
    for est in [e for e in default if e != "tactile"]:
        row = truth.loc[est]
        assert row["n_frames"] >= 10, est
        # the rig's errors are a few cm / degrees (tag noise, model scale); a broken frame
        # convention or a lost track is tens of cm
        assert 0 < row["pos_mean_cm"] < 5.0, (est, row["pos_mean_cm"])
        assert 0 < row["rot_mean_deg"] < 10.0, (est, row["rot_mean_deg"])
    assert truth.loc["tactile", "n_frames"] > 0  # the hand touches the object within the 2 s
    ph = pd.read_csv(rep / "phases.csv")
    assert len(ph) == len(default) * 3 and set(ph["phase"]) == {"pre-grasp", "grasp", "release"}
    ne = pd.read_csv(rep / "nees.csv")
    assert set(ne["estimator"]) == {e for e in default if registry.get(e).nees}
    assert np.isfinite(ne["mean_nees"]).all()
    assert (rep / "figures" / "fig5_tiny.png").is_file() and (rep / "index.html").is_file()
