"""`vtbench export bop --results`: vtbench's estimators as BOP challenge result CSVs.

The format is checked against the BOP toolkit's documented results format
(docs/bop_challenge_2019.md: header ``scene_id,im_id,obj_id,score,R,t,time``; R row-major, 9
space-separated values; t in mm, 3 values; time in seconds per image, -1 if unknown, equal for
all estimates of an image; file ``METHOD_DATASET-SPLIT.csv`` with no ``_`` in the three parts),
parsed here independently of vtbench's own reader; then the BOP translation error of each line
against the exported scene_gt.json must equal vtbench's own per-frame position error, and
importing the file back must reproduce vtbench's per-frame errors."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from interopfactory import make_moving_trial

from vtbench.cli.main import main
from vtbench.groundtruth.io import load_groundtruth
from vtbench.io.lock import derived_lock
from vtbench.io.trial import load_trial

HEADER = "scene_id,im_id,obj_id,score,R,t,time"
NAME = re.compile(r"^(?P<method>[^_]+)_(?P<dataset>[^_-]+)-(?P<split>[^_-]+)\.csv$")


@pytest.fixture(scope="module")
def export(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("bopres")
    trial = make_moving_trial(root / "ds" / "obj" / "moving-1")
    out = root / "vtb"
    assert main(["export", "bop", str(trial), "--out", str(out), "--no-masks", "--results"]) == 0
    return trial, out


def _spec_parse(path: Path) -> list[dict]:
    """The documented format, read as the spec says (comma-separated, 7 fields)."""
    lines = path.read_text().splitlines()
    assert lines[0] == HEADER
    rows = []
    for line in lines[1:]:
        f = line.split(",")
        assert len(f) == 7, line
        R = np.array([float(x) for x in f[4].split(" ")])
        t = np.array([float(x) for x in f[5].split(" ")])
        assert R.size == 9 and t.size == 3
        rows.append({"scene_id": int(f[0]), "im_id": int(f[1]), "obj_id": int(f[2]), "score": float(f[3]),
                     "R": R.reshape(3, 3), "t_mm": t, "time": float(f[6])})
    return rows


def _vtbench_errors(trial: Path, est: str) -> pd.DataFrame:
    e = pd.read_csv(trial / "derived" / "errors.csv")
    return e[(e.estimator == est) & (e.reference == "gt") & (e.run == 0)].set_index("frame")


def test_results_follow_the_bop_spec_and_bop_te_is_vtbench_error(export):
    trial, out = export
    files = sorted((out / "results").iterdir())
    assert [p.name for p in files] == ["tactile-run0_vtb-test.csv", "vision-run0_vtb-test.csv"]
    mapping = json.loads((out / "vtbench_bop.json").read_text())
    scene_gt = json.loads((out / "test" / "000001" / "scene_gt.json").read_text())
    gt = load_groundtruth(load_trial(trial))
    for p in files:
        m = NAME.match(p.name)
        assert m and m["dataset"] == out.name and m["split"] == "test"
        est = m["method"].removesuffix("-run0")
        rows = _spec_parse(p)
        errs = _vtbench_errors(trial, est)
        scored = errs[errs.has_ref & errs.has_est]
        assert len(rows) == len(scored) > 0  # one estimate per target vtbench scored, none elsewhere
        keys = {(r["scene_id"], r["im_id"], r["obj_id"]) for r in rows}
        assert len(keys) == len(rows)  # a single estimate per target
        times: dict[tuple[int, int], float] = {}
        for r in rows:
            assert r["scene_id"] == 1 and r["obj_id"] == mapping["scenes"]["1"]["obj_id"]
            assert str(r["im_id"]) in scene_gt and scene_gt[str(r["im_id"])]  # an exported image with a target
            R = r["R"]
            assert np.allclose(R @ R.T, np.eye(3), atol=1e-9) and np.linalg.det(R) == pytest.approx(1.0)
            assert r["time"] == -1 or r["time"] >= 0
            assert times.setdefault((r["scene_id"], r["im_id"]), r["time"]) == r["time"]
            g = scene_gt[str(r["im_id"])][0]
            # camera frame and millimetres: BOP's te against scene_gt is vtbench's error x 1000
            te_mm = np.linalg.norm(r["t_mm"] - np.array(g["cam_t_m2c"]))
            assert te_mm == pytest.approx(scored.loc[r["im_id"], "pos_err_m"] * 1000.0, abs=1e-6)
            # and the pose is the estimate taken to the camera by the frame's hand pose
            i = r["im_id"]
            T_wo_est = np.linalg.inv(gt.T_cam_wrist[i]) @ np.block([[R, r["t_mm"][:, None] / 1000], [0, 0, 0, 1]])
            re_deg = np.degrees(np.arccos(np.clip((np.trace(T_wo_est[:3, :3] @ gt.T_wrist_object[i, :3, :3].T) - 1) / 2,
                                                  -1, 1)))
            assert re_deg == pytest.approx(scored.loc[i, "rot_err_deg"], abs=1e-4)


def test_import_of_the_results_reproduces_vtbench_errors(export):
    trial, out = export
    for est in ("vision", "tactile"):
        res = out / "results" / f"{est}-run0_vtb-test.csv"
        assert main(["import", "bop", str(res), "--dataset", str(out), "--name", f"{est}bop", "--max-age-s", "0"]) == 0
        a = _vtbench_errors(trial, est)
        b = _vtbench_errors(trial, f"{est}bop")
        both = a.has_ref & a.has_est
        assert (b.has_est[both]).all() and not (b.has_est[~both]).any()
        np.testing.assert_allclose(b.pos_err_m[both], a.pos_err_m[both], atol=1e-8)
        np.testing.assert_allclose(b.rot_err_deg[both], a.rot_err_deg[both], atol=1e-5)


def test_a_dataset_name_bop_cannot_parse_is_refused_first(tmp_path, capsys, export):
    trial, _ = export
    out = tmp_path / "my_export"
    assert main(["export", "bop", str(trial), "--out", str(out), "--no-masks", "--results"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "BOP dataset name" in err[0]
    assert not out.exists()
    assert main(["export", "bop", str(trial), "--out", str(out), "--no-masks", "--results", "--bop-name", "vtb2"]) == 0
    assert (out / "results" / "vision-run0_vtb2-test.csv").is_file()


def test_rewriting_results_drops_our_stale_files_and_keeps_others(export):
    from vtbench.io.bop_results import write_estimator_results

    _, out = export
    (out / "results" / "vision-run7_vtb-test.csv").write_text(HEADER + "\n")  # a run that no longer exists
    (out / "results" / "mymethod_vtb-test.csv").write_text(HEADER + "\n")  # someone else's results
    res = write_estimator_results(out)
    names = sorted(p.name for p in (out / "results").iterdir())
    ours = sorted(p.name for p in res.files)
    assert {"tactile-run0_vtb-test.csv", "vision-run0_vtb-test.csv"} <= set(ours)  # (+ imported estimators)
    assert names == sorted([*ours, "mymethod_vtb-test.csv"])  # the stale run 7 is gone


def test_import_fails_at_once_while_a_trial_is_locked(export, capfd: pytest.CaptureFixture[str]) -> None:
    """import bop writes derived/ like eval: a trial locked by another writer fails the import
    at once, in one line, before anything is stored."""
    trial, out = export
    res = out / "results" / "vision-run0_vtb-test.csv"
    before = sorted(p.name for p in (trial / "derived").rglob("*") if p.name != ".lock")
    with derived_lock(trial, "eval"):
        assert main(["import", "bop", str(res), "--dataset", str(out), "--name", "lockedbop"]) == 2
    cap = capfd.readouterr()
    lines = (cap.out + cap.err).splitlines()
    assert len(lines) == 1 and "in use by vtbench eval" in lines[0], lines
    assert sorted(p.name for p in (trial / "derived").rglob("*") if p.name != ".lock") == before


def test_import_checks_every_scene_before_writing_any(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    """A bad im_id in the second scene failed the import after the first scene's track had been
    stored (exit status 2 with derived files written); now nothing is written."""
    ds = tmp_path / "ds"
    make_moving_trial(ds / "obj" / "moving-1")
    make_moving_trial(ds / "obj" / "moving-2", seed=4, trial_id="moving-2")
    out = tmp_path / "vtb"
    assert main(["export", "bop", str(ds), "--out", str(out), "--no-masks", "--results"]) == 0
    res = out / "results" / "vision-run0_vtb-test.csv"
    lines = res.read_text().splitlines()
    last = lines[-1].split(",")
    assert last[0] == "2"
    last[1] = "999"
    res.write_text("\n".join([*lines[:-1], ",".join(last)]) + "\n")
    capfd.readouterr()
    assert main(["import", "bop", str(res), "--dataset", str(out), "--name", "mybop"]) == 2
    cap = capfd.readouterr()
    err = (cap.out + cap.err).splitlines()
    assert len(err) == 1 and "im_id 999 is not a frame of scene 2" in err[0], err
    assert not list(ds.rglob("mybop"))


@pytest.mark.parametrize("edit, needle", [
    (lambda m: m.pop("scenes"), "mapping 'scenes' must be a non-empty object"),
    (lambda m: m["scenes"]["1"].pop("obj_id"), "mapping scene 1: obj_id must be an integer"),
    (lambda m: m.__setitem__("objects", {"a": {}}), "mapping 'objects' has the id 'a'"),
    (lambda m: m["scenes"]["1"].__setitem__("trial_id", 5), "mapping scene 1: trial_id must be a string"),
])
def test_a_damaged_mapping_is_one_line(export, tmp_path: Path, capfd: pytest.CaptureFixture[str], edit,
                                       needle: str) -> None:
    """vtbench_bop.json without a key the import reads was an internal KeyError/AttributeError."""
    _, out = export
    m = json.loads((out / "vtbench_bop.json").read_text())
    edit(m)
    ds = tmp_path / "vtb"
    ds.mkdir()
    (ds / "vtbench_bop.json").write_text(json.dumps(m))
    capfd.readouterr()
    assert main(["import", "bop", str(out / "results" / "vision-run0_vtb-test.csv"), "--dataset", str(ds),
                 "--name", "mapbop"]) == 2
    cap = capfd.readouterr()
    err = (cap.out + cap.err).splitlines()
    assert len(err) == 1 and needle in err[0] and "vtbench_bop.json" in err[0], err
