"""`vtbench sim` stopped by Ctrl-C (SIGINT), or failing half way.

An interrupted synthetic trial is closed as `vtbench record` closes a recording it was asked to
stop (docs/recording.md): every frame and hand sample written so far stays, a `stop` event,
`extra.ended_by: "interrupt"` (with `extra.interrupted`, what was kept of the scenario) and the
truth of the frames written; `info` says it was cut short, `eval` evaluates the frames it has
(or refuses in one line), and the command exits 130 with one line. A generation that fails
leaves its trial unclosed (`status: recording`), never `complete`.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from cli_output import info_lines, printed_lines, set_args

from vtbench.cli.main import main
from vtbench.io.trial import FRAMES_DIR, load_trial, load_truth

REPO = Path(__file__).resolve().parents[1]
# a small, short trial (24 frames at 160x120) for the in-process cases
SMALL = ["timing.time_scale=0.25", "camera.fps=6", "scene.clutter=0", "scene.table_texture_px=64",
         "camera.width=160", "camera.height=120", "camera.fx=154", "camera.fy=154", "camera.cx=79.5",
         "camera.cy=59.5"]
# the subprocess case: 96 frames at 640x480, so that Ctrl-C lands well before the last one
LONG = ["camera.fps=6", "scene.clutter=0", "scene.table_texture_px=64"]
# Python ignores SIGINT in a process started with SIGINT ignored (a background job): handle it
RUN_CLI = ("import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
           "from vtbench.cli.main import main; sys.exit(main(sys.argv[1:]))")


@pytest.fixture
def python_sigint():
    """SIGINT raises KeyboardInterrupt in this process (whatever started pytest); restored after."""
    prev = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, prev)


def _check_closed_interrupted(out: Path, k: int, n: int) -> None:
    meta = json.loads((out / "meta.json").read_text())
    assert meta["status"] == "complete"
    assert meta["extra"]["ended_by"] == "interrupt"
    assert meta["extra"]["interrupted"]["frames"] == k and meta["extra"]["interrupted"]["frames_planned"] == n
    t = load_trial(out)  # every frame listed and readable
    assert t.n_frames == k
    assert sorted(os.listdir(out / FRAMES_DIR)) == [f"{i:06d}.png" for i in range(k)]  # no temporary file left
    assert t.events[-1].name == "stop" and t.events[-1].t_ns >= t.frame_t_ns[-1]
    truth = load_truth(t)  # the truth of the frames written (it checks their times)
    assert truth is not None and len(truth.frame_t_ns) == k
    assert len(truth.hand_t_ns) == len(t.hand) == meta["extra"]["interrupted"]["hand_samples"]


def test_sigint_closes_the_trial_with_its_frames_and_their_truth(tmp_path: Path, capsys, monkeypatch) -> None:
    """A real SIGINT to a running `vtbench sim` once its first frames exist."""
    out = tmp_path / "cut"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    cmd = [sys.executable, "-c", RUN_CLI, "sim", "--object", "cracker_box", "--scenario", "side-grasp",
           "--seed", "5", "--out", str(out), *set_args(LONG)]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                         start_new_session=True)
    try:
        deadline = time.monotonic() + 600  # a loaded machine: planning and the first render are slow
        while not (out / FRAMES_DIR / "000001.png").exists():
            if p.poll() is not None:
                pytest.fail(f"sim ended (status {p.returncode}) before its first frames: {p.communicate()[1]}")
            if time.monotonic() > deadline:
                pytest.fail("sim wrote no frame in 600 s")
            time.sleep(0.05)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=600)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.communicate()
    assert p.returncode == 130, err
    (line,) = printed_lines(err)
    m = re.fullmatch(rf"vtbench: error: interrupted: {re.escape(str(out))} keeps its first (\d+) of (\d+) frames and"
                     r" their truth \(meta.json extra.ended_by: interrupt\); run vtbench sim again into a new --out"
                     r" for the whole trial", line)
    assert m, line
    k, n = int(m.group(1)), int(m.group(2))
    assert 2 <= k < n == 96
    _check_closed_interrupted(out, k, n)

    capsys.readouterr()
    lines = info_lines(out, capsys, monkeypatch)
    assert any(x.startswith(f"{out}: synthetic trial cut short by Ctrl-C: {k} of {n} frames and ") for x in lines)
    assert any(re.search(r"│\s*interrupted\s*│$", x) for x in lines)  # the closed column
    assert lines[-1] == "all trials valid; 1 interrupted synthetic trial(s), cut short"

    # eval: the frames it has, or one line saying why not (its first frames may not show the hand tag yet)
    code = main(["eval", str(out), "-e", "vision", "--runs", "1"])
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err and "internal error" not in cap.err
    assert code in (0, 2), cap.err
    if code == 2:
        (line,) = printed_lines(cap.err)
        assert line.startswith("vtbench: error: ") and "cut short by Ctrl-C" in line
    else:
        assert "cut short by Ctrl-C" in cap.err.replace("\n", " ")
        metrics = json.loads((out / "derived" / "metrics.json").read_text())
        assert any("extra.ended_by 'interrupt'" in w for w in metrics["warnings"])


def test_sigint_during_a_write_lands_after_it(tmp_path: Path, monkeypatch, python_sigint) -> None:
    """SIGINT right after a frame's PNG is renamed, before its line is written: the frame is still
    listed (the old code left an unlisted PNG in a 'complete' trial: a frame count mismatch)."""
    import vtbench.io.trial as trial_io
    from vtbench.sim.rig import SimInterrupted, generate_trial
    from vtbench.sim.scenario import load_scenario

    real = trial_io.write_frame_file
    written: list[str] = []

    def write_then_sigint(path, png, t_ns):
        real(path, png, t_ns)
        written.append(path.name)
        if len(written) == 3:
            os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(trial_io, "write_frame_file", write_then_sigint)
    out = tmp_path / "t"
    with pytest.raises(SimInterrupted) as e:
        generate_trial(load_scenario("side-grasp", SMALL), "cracker_box", 5, out)
    assert (e.value.path, e.value.frames, e.value.frames_planned, e.value.whole) == (out, 3, 24, False)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored
    _check_closed_interrupted(out, 3, 24)


def test_sigint_before_the_first_frame_keeps_nothing(tmp_path: Path, monkeypatch, capsys) -> None:
    from vtbench.sim.camera import FrameRenderer

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(FrameRenderer, "render", interrupted)
    out = tmp_path / "t"
    assert main(["sim", "--object", "cracker_box", "--seed", "5", "--out", str(out), *set_args(SMALL)]) == 130
    cap = capsys.readouterr()
    assert printed_lines(cap.out + cap.err) == [f"vtbench: error: interrupted before the first frame of {out} was written;"
                                         " nothing was kept"]
    assert not out.exists()


def test_a_failed_generation_leaves_the_trial_unclosed(tmp_path: Path, monkeypatch, capsys) -> None:
    """An error half way: the trial stays `recording` (as a killed writer leaves it) with no truth,
    never `complete` with part of its frames."""
    from vtbench.sim.camera import FrameRenderer
    from vtbench.sim.rig import generate_trial
    from vtbench.sim.scenario import load_scenario

    real = FrameRenderer.render
    calls: list[int] = []

    def fails_at_the_third(self, *a, **k):
        calls.append(1)
        if len(calls) == 3:
            raise RuntimeError("renderer failed")
        return real(self, *a, **k)

    monkeypatch.setattr(FrameRenderer, "render", fails_at_the_third)
    out = tmp_path / "t"
    with pytest.raises(RuntimeError, match="renderer failed"):
        generate_trial(load_scenario("side-grasp", SMALL), "cracker_box", 5, out)
    assert json.loads((out / "meta.json").read_text())["status"] == "recording"
    assert not (out / "truth").exists()
    assert load_trial(out).n_frames == 2
    assert main(["info", str(out)]) == 0
    assert f"{out}: unclosed synthetic trial (status 'recording', no truth/" in capsys.readouterr().out
    monkeypatch.undo()
    assert main(["record", "--repair", str(out)]) == 0  # closed with the truth of its frames (tests/test_sim_kill.py)
    assert load_truth(load_trial(out)) is not None


def test_trial_writer_left_by_an_exception_is_not_complete(tmp_path: Path) -> None:
    import numpy as np

    from vtbench.io.trial import CameraInfo, HandInfo, ObjectRef, TrialMeta, TrialWriter

    cam = CameraInfo(32, 24, np.array([[30.0, 0, 15.5], [0, 30.0, 11.5], [0, 0, 1]]), np.zeros(5))
    meta = TrialMeta("w", "record", ObjectRef("cracker_box"), cam, HandInfo(), [])
    with pytest.raises(RuntimeError), TrialWriter(tmp_path / "w", meta) as w:
        w.add_frame(1000, np.zeros((24, 32, 3), np.uint8))
        raise RuntimeError("the source failed")
    assert w.closed and json.loads((tmp_path / "w" / "meta.json").read_text())["status"] == "recording"
    with TrialWriter(tmp_path / "ok", TrialMeta("ok", "record", ObjectRef("cracker_box"), cam, HandInfo(), [])) as w2:
        w2.add_frame(1000, np.zeros((24, 32, 3), np.uint8))
    assert json.loads((tmp_path / "ok" / "meta.json").read_text())["status"] == "complete"
