"""vtbench calibrate: intrinsics recovered from rendered board views with known intrinsics."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from vtbench.cli.main import main
from vtbench.errors import VtbenchError
from vtbench.groundtruth.calibrate import Pattern, calibrate, load_calibration
from vtbench.groundtruth.synth import board_views
from vtbench.io.trial import CameraInfo

K = np.array([[520.0, 0, 203.0], [0, 517.0, 148.0], [0, 0, 1]])
DIST = np.array([-0.18, 0.05, 0.001, -0.0007, 0.0])
CAM = CameraInfo(400, 300, K, DIST)


def _check(cam: CameraInfo) -> None:
    assert abs(cam.K[0, 0] / K[0, 0] - 1) < 0.005 and abs(cam.K[1, 1] / K[1, 1] - 1) < 0.005
    assert abs(cam.K[0, 2] - K[0, 2]) < 3 and abs(cam.K[1, 2] - K[1, 2]) < 3
    # the fitted distortion moves pixels as the true one does (coefficients trade off) over the
    # central 60% of the image, which the views cover
    pts = np.stack(np.meshgrid(np.linspace(80, 320, 9), np.linspace(60, 240, 7)), -1).reshape(-1, 1, 2)
    a = cv2.undistortPoints(pts, cam.K, cam.dist).reshape(-1, 2) * K[0, 0]
    b = cv2.undistortPoints(pts, K, DIST).reshape(-1, 2) * K[0, 0]
    d = a - b
    assert np.abs(d - d.mean(0)).max() < 0.3  # a common shift trades off with cx, cy and the poses


@pytest.fixture(scope="module")
def checker_dir(tmp_path_factory):
    pat = Pattern("checkerboard", 6, 8, 0.03)
    d = tmp_path_factory.mktemp("checker")
    for name, img in board_views(CAM, pat, 10, seed=2, px_per_square=24):
        cv2.imwrite(str(d / name), img)
    (d / "broken.png").write_bytes(b"not a png")
    cv2.imwrite(str(d / "zz_blank.png"), np.full((300, 400, 3), 128, np.uint8))
    return d


def test_checkerboard_recovers_intrinsics(checker_dir, tmp_path, capsys) -> None:
    out = tmp_path / "cal.json"
    rc = main(["calibrate", str(checker_dir), "--pattern", "checkerboard", "--rows", "6", "--cols", "8",
               "--square-m", "0.03", "--out", str(out), "--json"])
    assert rc == 0
    d = json.loads(out.read_text())
    assert d == json.loads(capsys.readouterr().out)
    assert d["n_views"] == 10 and d["rms_px"] < 0.3 and d["pattern"]["type"] == "checkerboard"
    assert sorted(d["views_rejected"]) == ["broken.png (unreadable)", "zz_blank.png"]
    cam = load_calibration(out)  # what record / import / sim read
    assert (cam.width, cam.height) == (400, 300)
    _check(cam)


def test_charuco_recovers_intrinsics() -> None:
    pat = Pattern("charuco", 6, 8, 0.03, 0.022)
    res = calibrate(board_views(CAM, pat, 10, seed=5, px_per_square=24), pat)
    # sub-pixel corners clear of the markers: RMS 0.05 px (0.21-0.26 px without the refinement)
    assert res.n_views == 10 and res.rms_px < 0.1
    _check(res.camera)
    assert abs(res.camera.K[0, 0] / K[0, 0] - 1) < 0.002 and np.abs(res.camera.K[:2, 2] - K[:2, 2]).max() < 1.0


def test_video_source(tmp_path) -> None:
    pat = Pattern("checkerboard", 6, 8, 0.03)
    path = tmp_path / "board.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 15.0, (400, 300))
    if not w.isOpened():
        pytest.skip("this OpenCV build cannot write MJPG video")
    for _, img in board_views(CAM, pat, 6, seed=9, px_per_square=24):
        w.write(img)
    w.release()
    out = tmp_path / "cal.json"
    assert main(["calibrate", str(path), "--pattern", "checkerboard", "--rows", "6", "--cols", "8",
                 "--square-m", "0.03", "--out", str(out), "--fix-k3"]) == 0
    d = json.loads(out.read_text())
    assert d["n_views"] == 6 and d["fps"] == pytest.approx(15.0)
    assert abs(d["K"][0][0] / K[0, 0] - 1) < 0.01


def test_bad_input(checker_dir, tmp_path, capsys) -> None:
    from vtbench.groundtruth.calibrate import read_views

    with pytest.raises(VtbenchError, match="found in only 0 of 2 views.*squares, not inner corners"):
        calibrate(read_views(checker_dir, max_views=2), Pattern("checkerboard", 7, 9, 0.03))
    with pytest.raises(VtbenchError, match="--marker-m"):
        Pattern("charuco", 6, 8, 0.03, 0.04)
    with pytest.raises(VtbenchError, match="--square-m must be > 0"):
        Pattern("checkerboard", 6, 8, 0.0)
    rc = main(["calibrate", str(tmp_path / "nope"), "--pattern", "checkerboard", "--rows", "6", "--cols", "8",
               "--square-m", "0.03", "--out", str(tmp_path / "c.json")])
    assert rc == 2 and "does not exist" in capsys.readouterr().err
