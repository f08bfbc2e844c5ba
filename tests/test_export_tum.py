"""`vtbench export tum`: TUM trajectories that evo reads, and whose APE is vtbench's own error.

The evo checks need the optional ``interop`` extra (``pip install -e '.[interop]'``); they are
skipped only when evo is not installed."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from interopfactory import make_moving_trial
from trialfactory import make_trial

from vtbench.cli.main import main
from vtbench.groundtruth.io import load_groundtruth
from vtbench.io.trial import load_trial
from vtbench.io.tum import export_tum, read_tum, stamp_s


@pytest.fixture(scope="module")
def trial_dir(tmp_path_factory) -> Path:
    return make_moving_trial(tmp_path_factory.mktemp("tum") / "obj" / "moving-1")


def _vtbench_pos_errors(trial_dir: Path, estimator: str) -> pd.DataFrame:
    e = pd.read_csv(trial_dir / "derived" / "errors.csv")
    e = e[(e.estimator == estimator) & (e.reference == "gt") & (e.run == 0) & e.has_ref & e.has_est]
    return e


def test_stamps_are_exact_decimal_seconds():
    assert stamp_s(0) == "0.000000000"
    assert stamp_s(1_234_567_890_123) == "1234.567890123"
    assert stamp_s(-5) == "-0.000000005"


def test_export_round_trip_and_gt_sampling_reproduces_vtbench_errors(trial_dir, tmp_path, capsys):
    out = tmp_path / "tum"
    assert main(["export", "tum", str(trial_dir), "--out", str(out), "--sampling", "gt"]) == 0
    assert "TUM files" in capsys.readouterr().out
    d = out / "moving-1"
    assert sorted(p.name for p in d.iterdir()) == ["groundtruth.tum", "tactile_run0.tum", "vision_run0.tum"]
    gt = load_groundtruth(load_trial(trial_dir))
    t_gt, T_gt = read_tum(d / "groundtruth.tum")
    assert np.array_equal(t_gt, gt.frame_t_ns[gt.ok])  # exact nanoseconds survive the seconds text
    assert np.allclose(T_gt, gt.T_wrist_object[gt.ok], atol=2e-9)
    first = next(line for line in (d / "groundtruth.tum").read_text().splitlines() if not line.startswith("#"))
    vals = first.split()
    assert len(vals) == 8 and float(vals[7]) >= 0  # tx ty tz qx qy qz qw, qw last and >= 0
    assert np.isclose(np.linalg.norm([float(v) for v in vals[4:]]), 1.0)
    for est in ("vision", "tactile"):
        e = _vtbench_pos_errors(trial_dir, est)
        t_e, T_e = read_tum(d / f"{est}_run0.tum")
        assert np.array_equal(t_e, e.t_ns.to_numpy())  # exactly the frames vtbench scored
        idx = np.searchsorted(gt.frame_t_ns, t_e)
        err = np.linalg.norm(T_e[:, :3, 3] - gt.T_wrist_object[idx, :3, 3], axis=1)
        assert np.allclose(err, e.pos_err_m.to_numpy(), atol=1e-8)


def test_native_sampling_keeps_the_estimator_rate(trial_dir, tmp_path):
    (tmp_path / "n" / "moving-1").mkdir(parents=True)
    (tmp_path / "n" / "moving-1" / "vision_run9.tum").write_text("# an earlier export's run\n")
    (tmp_path / "n" / "moving-1" / "notes.txt").write_text("mine")
    res = export_tum([trial_dir], tmp_path / "n", sampling="native")
    assert not (tmp_path / "n" / "moving-1" / "vision_run9.tum").exists()  # stale: removed
    assert (tmp_path / "n" / "moving-1" / "notes.txt").is_file()  # not ours: kept
    trial = load_trial(trial_dir)
    t_tac, _ = read_tum(tmp_path / "n" / "moving-1" / "tactile_run0.tum")
    assert np.array_equal(t_tac, trial.hand.t_ns)  # 40 Hz hand samples, not the 30 fps frames
    assert res.files["moving-1"]["tactile_run0.tum"] == len(trial.hand.t_ns)


def test_bad_sampling_and_unannotated_trial_are_one_line(tmp_path, capsys):
    make_trial(tmp_path / "bare", trial_id="bare")
    assert main(["export", "tum", str(tmp_path / "bare"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "annotate" in err[0]
    assert main(["export", "tum", str(tmp_path / "bare"), "--out", str(tmp_path / "o"), "--sampling", "x"]) == 2
    assert "--sampling" in capsys.readouterr().err


# -- evo (optional extra "interop") ----------------------------------------------------------


def _evo_rmse_cli(ref: Path, est: Path) -> float:
    """`evo_ape tum REF EST` as a user runs it: no -a (alignment), no -s (scale); association
    within 1 us (the timestamps are equal); the printed translation RMSE in metres."""
    evo_bin = Path(sys.executable).with_name("evo_ape")
    p = subprocess.run([str(evo_bin), "tum", str(ref), str(est), "--t_max_diff", "0.000001", "--no_warnings"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    m = re.search(r"^\s*rmse\s+([0-9.eE+-]+)", p.stdout, re.M)
    assert m, p.stdout
    return float(m.group(1))


def test_evo_reads_the_export_and_its_ape_equals_vtbench(trial_dir, tmp_path):
    """evo's own reader and APE (translation part, no alignment, no scale correction, exact
    association) on the gt-sampled export: RMSE and mean equal vtbench's per-frame errors."""
    pytest.importorskip("evo")
    from evo.core import metrics, sync
    from evo.main_ape import ape
    from evo.tools import file_interface

    out = tmp_path / "tum"
    export_tum([trial_dir], out, sampling="gt")
    d = out / "moving-1"
    ref = file_interface.read_tum_trajectory_file(str(d / "groundtruth.tum"))
    gt = load_groundtruth(load_trial(trial_dir))
    assert ref.num_poses == int(gt.ok.sum())
    assert np.allclose(ref.timestamps, gt.frame_t_ns[gt.ok] / 1e9, rtol=0, atol=1e-9)
    assert np.allclose(ref.positions_xyz, gt.T_wrist_object[gt.ok, :3, 3], atol=2e-9)
    for est in ("vision", "tactile"):
        e = _vtbench_pos_errors(trial_dir, est)
        est_traj = file_interface.read_tum_trajectory_file(str(d / f"{est}_run0.tum"))
        r, s = sync.associate_trajectories(ref, est_traj, max_diff=1e-6)
        assert s.num_poses == len(e)
        res = ape(r, s, metrics.PoseRelation.translation_part, align=False, correct_scale=False)
        assert res.stats["rmse"] == pytest.approx(float(np.sqrt(np.mean(e.pos_err_m ** 2))), abs=1e-8)
        assert res.stats["mean"] == pytest.approx(float(e.pos_err_m.mean()), abs=1e-8)
        # the quaternions too (order qx qy qz qw, scalar last): evo's rotation angle is vtbench's
        rot = ape(r, s, metrics.PoseRelation.rotation_angle_deg, align=False, correct_scale=False)
        np.testing.assert_allclose(rot.np_arrays["error_array"], e.rot_err_deg.to_numpy(), atol=1e-5)


@pytest.mark.slow
def test_evo_ape_command_prints_vtbench_rmse(trial_dir, tmp_path):
    pytest.importorskip("evo")
    out = tmp_path / "tum"
    export_tum([trial_dir], out, sampling="gt")
    d = out / "moving-1"
    for est in ("vision", "tactile"):
        e = _vtbench_pos_errors(trial_dir, est)
        mine = float(np.sqrt(np.mean(e.pos_err_m.to_numpy() ** 2)))
        theirs = _evo_rmse_cli(d / "groundtruth.tum", d / f"{est}_run0.tum")
        print(f"{est}: evo_ape rmse {theirs:.6f} m, vtbench rmse {mine:.6f} m ({len(e)} frames)")
        assert theirs == pytest.approx(mine, abs=1e-6)  # evo prints 6 decimals
        for tool, extra in (("evo_rpe", ["--t_max_diff", "0.000001"]), ("evo_traj", ["--ref", str(d / "groundtruth.tum")])):
            args = [str(d / "groundtruth.tum")] if tool == "evo_rpe" else []
            p = subprocess.run([str(Path(sys.executable).with_name(tool)), "tum", *args, str(d / f"{est}_run0.tum"),
                                *extra, "--no_warnings"], capture_output=True, text=True, timeout=300)
            assert p.returncode == 0, (tool, p.stderr)
