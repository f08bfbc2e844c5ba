"""Valid but unusual input is accepted and read exactly as its usual form.

A file saved by a spreadsheet or a Windows editor (UTF-8 byte-order mark, CRLF line ends, an
empty last line), a CSV whose columns come in another order, OpenCV's 8-, 12- and 14-
coefficient distortion models, frames saved as grayscale, RGBA or 16-bit PNG: each is read as
the file vtbench itself would have written. The broken counterparts are in
``tests/test_bad_input.py`` (sixth session).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from trialfactory import make_trial

from vtbench.estimates import EstimateTrack
from vtbench.evaluation.errors import frame_errors
from vtbench.io.trial import FRAME_TIMES_FILE, HAND_FILE, CameraInfo, load_trial, read_csv_table


@pytest.fixture(scope="module")
def template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_trial(tmp_path_factory.mktemp("unusual_template") / "trial", n_frames=5)


@pytest.fixture
def trial(template: Path, tmp_path: Path) -> Path:
    t = tmp_path / "trial"
    shutil.copytree(template, t)
    return t


def _same_streams(a: Path, b: Path) -> None:
    ta, tb = load_trial(a), load_trial(b)
    assert np.array_equal(ta.frame_t_ns, tb.frame_t_ns) and ta.frame_files == tb.frame_files
    for f in ("t_ns", "preshape", "proximal", "distal", "pressure", "contact"):
        assert np.array_equal(getattr(ta.hand, f), getattr(tb.hand, f)), f
    assert ta.events == tb.events
    assert ta.meta.to_json() == tb.meta.to_json()


def _rewrite(path: Path, fn) -> None:
    path.write_bytes(fn(path.read_bytes()))


@pytest.mark.parametrize("rel", [HAND_FILE, FRAME_TIMES_FILE, "events.csv", "meta.json"])
def test_byte_order_mark_is_accepted(template: Path, trial: Path, rel: str) -> None:
    _rewrite(trial / rel, lambda b: b"\xef\xbb\xbf" + b)
    _same_streams(template, trial)


@pytest.mark.parametrize("rel", [HAND_FILE, FRAME_TIMES_FILE, "events.csv"])
def test_crlf_and_empty_last_lines_are_accepted(template: Path, trial: Path, rel: str) -> None:
    _rewrite(trial / rel, lambda b: b.replace(b"\n", b"\r\n") + b"\r\n\n")
    _same_streams(template, trial)


@pytest.mark.parametrize("rel", [HAND_FILE, FRAME_TIMES_FILE, "events.csv"])
def test_spaces_after_the_commas_are_accepted(template: Path, trial: Path, rel: str) -> None:
    _rewrite(trial / rel, lambda b: b.replace(b",", b", "))
    _same_streams(template, trial)


def test_hand_columns_in_another_order_are_read_by_name(template: Path, trial: Path) -> None:
    p = trial / HAND_FILE
    rows = [ln.split(",") for ln in p.read_text().splitlines()]
    order = list(reversed(range(len(rows[0]))))
    p.write_text("".join(",".join(r[i] for i in order) + "\n" for r in rows))
    _same_streams(template, trial)


def test_timestamps_columns_in_another_order(template: Path, trial: Path) -> None:
    p = trial / FRAME_TIMES_FILE
    rows = [ln.split(",") for ln in p.read_text().splitlines()]
    p.write_text("".join(f"{r[2]},{r[0]},{r[1]}\n" for r in rows))
    _same_streams(template, trial)


def test_duplicated_column_is_still_refused(tmp_path: Path) -> None:
    from vtbench.errors import VtbenchError

    p = tmp_path / "e.csv"
    p.write_text("t_ns,t_ns\n1,2\n")
    with pytest.raises(VtbenchError, match="missing"):
        read_csv_table(p, ("t_ns", "event"))


@pytest.mark.parametrize("n", [4, 8, 12, 14])
def test_every_opencv_distortion_model_is_accepted(template: Path, trial: Path, n: int) -> None:
    """[k1, k2, p1, p2, k3] padded with zeros to 8, 12 or 14 (or without k3 = 0) is the same
    camera: it loads, and OpenCV projects exactly as with the 5 coefficients."""
    d5 = [0.1, -0.05, 0.001, 0.002, 0.0]
    dn = (d5 + [0.0] * 9)[:n]
    p = trial / "meta.json"
    meta = json.loads(p.read_text())
    meta["camera"]["dist"] = dn
    p.write_text(json.dumps(meta))
    cam = load_trial(trial).meta.camera
    assert cam.dist.tolist() == dn
    pts = np.array([[0.05, -0.02, 0.5], [-0.1, 0.04, 0.7]])
    ref, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), cam.K, np.array(d5))
    got, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), cam.K, cam.dist)
    assert np.allclose(got, ref, atol=1e-9)


def test_distortion_as_a_nested_row_is_flattened() -> None:
    K = [[50.0, 0, 32], [0, 50.0, 24], [0, 0, 1]]
    cam = CameraInfo.from_json({"width": 64, "height": 48, "K": K, "dist": [[0.1, 0, 0, 0, 0]]})
    assert cam.dist.tolist() == [0.1, 0, 0, 0, 0]


@pytest.mark.parametrize("kind", ["gray", "rgba", "16bit"])
def test_frames_in_other_png_formats_read_as_8bit_bgr(trial: Path, kind: str) -> None:
    t = load_trial(trial)
    bgr = t.frame(2)
    gray = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    if kind == "gray":
        image, want = gray, cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
    elif kind == "rgba":
        image, want = np.dstack([bgr, np.full(gray.shape, 255, np.uint8)]), bgr
    else:
        image, want = bgr.astype(np.uint16) * 257, bgr  # v * 257 >> 8 == v
    assert cv2.imwrite(str(t.frame_path(2)), image)
    t = load_trial(trial)
    got = t.frame(2)
    assert got.dtype == np.uint8 and got.shape == bgr.shape
    assert np.array_equal(got, want)


def test_tag_layout_and_wrist_track_with_a_byte_order_mark(tmp_path: Path) -> None:
    from vtbench.groundtruth.wrist import load_wrist
    from vtbench.record.inputs import load_tag_layout

    example = Path(__file__).resolve().parents[1] / "docs" / "examples"
    for name in ("tags.toml", "wrist_poses.csv"):
        (tmp_path / name).write_bytes(b"\xef\xbb\xbf" + (example / name).read_bytes())
    plain = load_tag_layout(example / "tags.toml")
    assert [t.to_json() for t in load_tag_layout(tmp_path / "tags.toml")] == [t.to_json() for t in plain]
    w0, w1 = load_wrist(example / "wrist_poses.csv"), load_wrist(tmp_path / "wrist_poses.csv")
    assert np.array_equal(w0.t_ns, w1.t_ns) and np.array_equal(w0.T_cam_wrist, w1.T_cam_wrist)


def test_wrist_track_in_integer_nanoseconds_matches_seconds(tmp_path: Path) -> None:
    from vtbench.groundtruth.wrist import load_wrist

    example = Path(__file__).resolve().parents[1] / "docs" / "examples" / "wrist_poses.csv"
    lines = example.read_text().splitlines()
    rows = [ln.split(",") for ln in lines[1:]]
    ns = tmp_path / "wrist_ns.csv"
    ns.write_text("t_ns" + lines[0][3:] + "\n" + "".join(
        ",".join([str(round(float(r[0]) * 1e9))] + r[1:]) + "\n" for r in rows))
    a, b = load_wrist(example), load_wrist(ns)
    assert np.array_equal(a.t_ns, b.t_ns) and np.allclose(a.T_cam_wrist, b.T_cam_wrist)


def test_an_estimator_without_any_sample_has_no_error_rows_and_no_crash() -> None:
    """The tactile estimator on a trial whose hand stream has no samples (or none in contact)
    gives an empty track: every frame is counted without an estimate."""
    t = np.arange(4, dtype=np.int64) * 33_000_000
    ref = np.repeat(np.eye(4)[None], 4, axis=0)
    df = frame_errors(EstimateTrack.empty("tactile"), t, ref, np.ones(4, bool), max_age_ns=10**8,
                      phases=np.array(["grasp"] * 4))
    assert len(df) == 4 and not df["has_est"].any() and df["pos_err_m"].isna().all()


def test_a_trial_without_hand_samples_loads(trial: Path) -> None:
    p = trial / HAND_FILE
    p.write_text(p.read_text().splitlines()[0] + "\n")
    assert len(load_trial(trial).hand) == 0


def test_damaged_metrics_are_recomputed_not_fatal(tmp_path: Path) -> None:
    """eval's up-to-date check treats a truncated metrics.json (derived data) as stale."""
    from evalfactory import make_evaluated_trial

    from vtbench.evaluation.config import EvalConfig
    from vtbench.evaluation.pipeline import up_to_date
    from vtbench.io.derived import DerivedStore

    ev = make_evaluated_trial(tmp_path / "ev", "ev", n_frames=10, runs=1)
    store = DerivedStore(ev)
    store.metrics_path.write_bytes(store.metrics_path.read_bytes()[:-20])
    assert up_to_date(store, EvalConfig(), ["vision"], 1, 0) is None


def test_report_may_be_written_under_the_trials_derived_folder(tmp_path: Path) -> None:
    """Only the raw part of a trial is off limits to --out: its derived/ takes a report."""
    from evalfactory import make_evaluated_trial

    from vtbench.cli.main import main

    ev = make_evaluated_trial(tmp_path / "ev", "ev", n_frames=10, runs=1)
    assert main(["report", str(ev), "--out", str(ev / "derived" / "report"), "--no-figures"]) == 0
    assert (ev / "derived" / "report" / "table3.csv").is_file()


def test_metrics_of_data_changed_since_are_not_up_to_date(tmp_path: Path) -> None:
    """eval skips a trial evaluated with these settings only while its raw files and ground
    truth are those it was evaluated from: an edited or re-imported hand.csv is evaluated again."""
    from evalfactory import make_evaluated_trial

    from vtbench.evaluation.config import EvalConfig
    from vtbench.evaluation.pipeline import up_to_date
    from vtbench.io.derived import DerivedStore

    ev = make_evaluated_trial(tmp_path / "ev", "ev", n_frames=10, runs=1)
    store = DerivedStore(ev)
    wanted = ["vision", "tactile", "fusion"]
    assert up_to_date(store, EvalConfig(), wanted, 1, 0) is not None
    p = ev / HAND_FILE
    lines = p.read_text().splitlines(keepends=True)
    p.write_text("".join(lines[:-1]))  # one sample fewer
    assert up_to_date(store, EvalConfig(), wanted, 1, 0) is None


@pytest.mark.parametrize("model", ["plumb_bob", "rational_polynomial", "radtan"])
def test_an_opencv_distortion_model_named_as_ros_or_kalibr_does_is_accepted(trial: Path, model: str) -> None:
    p = trial / "meta.json"
    d = json.loads(p.read_text())
    d["camera"]["distortion_model"] = model
    p.write_text(json.dumps(d))
    assert load_trial(trial).meta.camera.dist.shape == (5,)


def test_frames_named_with_an_uppercase_png_suffix_load(trial: Path) -> None:
    """Frames saved as ``000000.PNG`` (a Windows tool) and listed so are a valid trial."""
    for f in sorted((trial / "camera" / "frames").glob("*.png")):
        f.rename(f.with_suffix(".PNG"))
    ts = trial / FRAME_TIMES_FILE
    ts.write_text(ts.read_text().replace(".png", ".PNG"))
    t = load_trial(trial)
    assert t.frame_files[0].endswith(".PNG") and t.frame(0).shape[2] == 3


def test_event_names_with_trailing_spaces_are_accepted(trial: Path) -> None:
    ev = trial / "events.csv"
    ev.write_text(ev.read_text().replace("close_command", "close_command  "))
    assert "close_command" in [e.name for e in load_trial(trial).events]


def test_an_object_model_changed_since_the_recording_is_reported(tmp_path: Path) -> None:
    """meta.json's object.model_sha256 is the model the trial was recorded with: evaluated with
    another (a model folder edited or replaced since), eval says so in metrics.json's warnings."""
    from evalfactory import make_evaluated_trial

    from vtbench.evaluation.context import load_context
    from vtbench.evaluation.pipeline import model_warnings

    ev = make_evaluated_trial(tmp_path / "ev", "ev", n_frames=10, runs=1)
    ctx = load_context(ev)
    assert model_warnings(ctx) == []  # no hash recorded
    p = ev / "meta.json"
    for sha, n in ((ctx.obj.content_hash, 0), ("0" * 64, 1)):
        d = json.loads(p.read_text())
        d["object"]["model_sha256"] = sha
        p.write_text(json.dumps(d))
        w = model_warnings(load_context(ev))
        assert len(w) == n
    assert "not the one the trial was recorded with" in w[0] and "000000000000..." in w[0]


def test_an_unclosed_recording_is_evaluated_with_a_warning(tmp_path: Path) -> None:
    from evalfactory import make_evaluated_trial

    from vtbench.evaluation.pipeline import recording_warnings

    ev = make_evaluated_trial(tmp_path / "ev", "ev", n_frames=10, runs=1)
    assert recording_warnings(load_trial(ev)) == []
    p = ev / "meta.json"
    d = json.loads(p.read_text())
    d["status"] = "recording"
    p.write_text(json.dumps(d))
    (w,) = recording_warnings(load_trial(ev))
    assert "unclosed recording" in w and "record --repair" in w


def test_a_dataset_of_links_to_trials_is_found(trial: Path, tmp_path: Path) -> None:
    """A dataset assembled from symbolic links to the recordings: its trials are found (it had
    'no trial folders'), and a link back up the tree is not followed round."""
    from vtbench.io.trial import find_trials

    ds = tmp_path / "ds"
    ds.mkdir()
    (ds / "box-1").symlink_to(trial, target_is_directory=True)
    (ds / "loop").symlink_to(ds, target_is_directory=True)
    assert find_trials(ds) == [ds / "box-1"]
    assert load_trial(find_trials(ds)[0]).n_frames > 0
