"""`vtbench sim` killed (SIGKILL; SIGTERM and a failure half way leave the same): the trial stays
`status: recording` without truth/; `info` says so and what to do; `record --repair` closes it
with the truth of the frames it keeps, re-planned from the scenario and seed in its meta.json
and checked against everything on disk (refused, one line, exit 2, when the plan differs); a
closed synthetic trial without truth/ is not called valid silently. Also `vtbench demo`, which
must never reuse such a trial as if whole."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from cli_output import info_lines, printed_lines, set_args

from vtbench.cli.main import main
from vtbench.io.trial import FRAMES_DIR, TRUTH_FRAMES_FILE, TRUTH_HAND_FILE, load_trial, load_truth

REPO = Path(__file__).resolve().parents[1]
# 48 frames at 160x120: killed once its first few frames exist
SMALL = ["timing.time_scale=0.25", "camera.fps=12", "scene.clutter=0", "scene.table_texture_px=64",
         "camera.width=160", "camera.height=120", "camera.fx=154", "camera.fy=154", "camera.cx=79.5",
         "camera.cy=59.5"]
SIM = ["sim", "--object", "cracker_box", "--scenario", "side-grasp", "--seed", "5"]


@pytest.fixture(scope="module")
def killed(tmp_path_factory) -> tuple[Path, Path]:
    """(a trial whose `vtbench sim` was SIGKILLed after its first frames, the same trial generated
    whole): both read-only for the tests (copy before changing)."""
    root = tmp_path_factory.mktemp("kill")
    out = root / "killed"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    cmd = [sys.executable, "-c", "import sys; from vtbench.cli.main import main; sys.exit(main(sys.argv[1:]))",
           *SIM, "--out", str(out), *set_args(SMALL)]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                         start_new_session=True)
    try:
        deadline = time.monotonic() + 600
        while not (out / FRAMES_DIR / "000003.png").exists():
            if p.poll() is not None:
                pytest.fail(f"sim ended (status {p.returncode}) before its first frames: {p.communicate()[1]}")
            if time.monotonic() > deadline:
                pytest.fail("sim wrote no frame in 600 s")
            time.sleep(0.01)
        os.killpg(p.pid, signal.SIGKILL)
        p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.communicate()
    assert p.returncode == -signal.SIGKILL
    whole = root / "whole"
    assert main([*SIM, "--out", str(whole), *set_args(SMALL)]) == 0
    return out, whole


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def test_a_killed_sim_is_unclosed_and_info_says_what_to_do(killed, tmp_path, capsys, monkeypatch) -> None:
    out = _copy(killed[0], tmp_path / "t")
    assert json.loads((out / "meta.json").read_text())["status"] == "recording"
    assert not (out / "truth").exists()
    lines = info_lines(out, capsys, monkeypatch)
    assert f"{out}: unclosed synthetic trial (status 'recording', no truth/: its vtbench sim was killed or failed);" \
           " run vtbench record --repair to close it with the truth of its frames (re-planned from its scenario" \
           " and seed), or vtbench sim again for the whole trial" in lines


def test_repair_closes_a_killed_sim_with_the_exact_truth_of_its_frames(killed, tmp_path, capsys,
                                                                       monkeypatch) -> None:
    """The truth repair writes is, byte for byte, the first lines of the whole trial's (the old
    repair closed it `complete` without truth, and info called it valid)."""
    out, whole = _copy(killed[0], tmp_path / "t"), killed[1]
    assert main(["record", "--repair", str(out)]) == 0
    (line,) = printed_lines(capsys.readouterr().err)
    t = load_trial(out)
    k, n, nh = t.n_frames, load_trial(whole).n_frames, len(t.hand)
    assert 4 <= k < n == 48
    assert line == (f"{out}: repaired and closed (0 frames listed from disk, 0 half-written dropped, stop event added):"
                    f" {k} frames, {nh} hand samples, {len(t.events)} events; the truth of its frames and hand samples"
                    f" re-planned from its scenario and seed (cut short: {k} of {n} frames; run vtbench sim again"
                    " for the whole trial)")
    meta = t.meta
    assert meta.status == "complete" and meta.extra["ended_by"] == "repair"
    assert meta.extra["interrupted"] == {"frames": k, "frames_planned": n, "hand_samples": nh,
                                         "hand_samples_planned": len(load_trial(whole).hand)}
    assert meta.extra["repair"]["truth_frames"] == k and meta.extra["repair"]["truth_hand_samples"] == nh
    for f, rows in ((TRUTH_FRAMES_FILE, k), (TRUTH_HAND_FILE, nh)):
        assert (out / f).read_text().splitlines() == (whole / f).read_text().splitlines()[:rows + 1]
    assert (out / "truth/camera.json").read_bytes() == (whole / "truth/camera.json").read_bytes()
    truth = load_truth(t)
    assert truth is not None and len(truth.frame_t_ns) == k

    lines = info_lines(out, capsys, monkeypatch)
    assert f"{out}: synthetic trial cut short (its vtbench sim was killed or failed; closed by vtbench record" \
           f" --repair): {k} of {n} frames and {nh} of {meta.extra['interrupted']['hand_samples_planned']} hand" \
           " samples of its scenario, with their truth; run vtbench sim again for the whole trial" in lines
    assert any(re.search(r"│\s*interrupted\s*│$", x) for x in lines)
    assert lines[-1] == "all trials valid; 1 interrupted synthetic trial(s), cut short"
    assert main(["record", "--repair", str(out)]) == 0  # closed: unchanged
    assert "was already complete" in capsys.readouterr().err


def test_repair_refuses_a_sim_trial_whose_plan_is_not_what_it_holds(killed, tmp_path, capsys) -> None:
    """A scenario that no longer gives the trial (here edited; a changed rig alike): refused in
    one line, exit 2, the trial left unclosed without truth (never `complete` without it)."""
    out = _copy(killed[0], tmp_path / "t")
    p = out / "meta.json"
    d = json.loads(p.read_text())
    d["extra"]["scenario"]["sensors"]["noise_sigma"] += 0.5  # other pressures: the hand stream differs
    p.write_text(json.dumps(d))
    assert main(["record", "--repair", str(out)]) == 2
    cap = capsys.readouterr()
    assert printed_lines(cap.out + cap.err) == [
        f"vtbench: error: {p}: synthetic trial whose truth cannot be re-planned exactly (its hand samples are not the"
        " first ones of the plan); it is left unclosed: run vtbench sim again (its scenario, --set and --seed 5)"
        " into a new --out"]
    assert json.loads(p.read_text())["status"] == "recording" and not (out / "truth").exists()

    d["extra"]["scenario"]["camera"]["calib_focal_error"] += 0.01  # another recorded camera: refused up front
    p.write_text(json.dumps(d))
    hand_before = (out / "hand" / "hand.csv").read_bytes()
    assert main(["record", "--repair", str(out)]) == 2
    assert "(the plan gives another camera: vtbench's rig changed since?)" in capsys.readouterr().err
    assert (out / "hand" / "hand.csv").read_bytes() == hand_before


def test_info_warns_of_a_closed_sim_trial_without_truth(killed, tmp_path, capsys, monkeypatch) -> None:
    """Closed by an older vtbench (Ctrl-C or --repair) or with truth/ removed: still a valid trial
    (truth is optional), but named in a warning and in the last line, never valid silently."""
    out = _copy(killed[1], tmp_path / "ds" / "t")
    shutil.rmtree(out / "truth")
    lines = info_lines(out, capsys, monkeypatch)
    assert f"{out}: warning: synthetic trial without truth/ (every trial vtbench sim closes has one): eval and" \
           " report score it against its tag ground truth only; run vtbench sim again for a trial with its" \
           " truth" in lines
    assert lines[-1] == "all trials valid; 1 synthetic trial(s) without their truth"


def test_repair_of_a_sim_killed_as_it_closed_gives_the_whole_truth(killed, tmp_path, capsys) -> None:
    """Killed after its last frame (writing the truth, say): repair gives the whole truth and
    the trial is whole (no extra.interrupted)."""
    out = _copy(killed[1], tmp_path / "t")
    p = out / "meta.json"
    d = json.loads(p.read_text())
    d["status"] = "recording"
    p.write_text(json.dumps(d))
    shutil.rmtree(out / "truth")
    assert main(["record", "--repair", str(out)]) == 0
    assert printed_lines(capsys.readouterr().err)[0].endswith("re-planned from its scenario and seed (whole)")
    t = load_trial(out)
    assert "interrupted" not in t.meta.extra and t.meta.interrupted_synthetic() is None
    for f in (TRUTH_FRAMES_FILE, TRUTH_HAND_FILE, "truth/camera.json"):
        assert (out / f).read_bytes() == (killed[1] / f).read_bytes()
