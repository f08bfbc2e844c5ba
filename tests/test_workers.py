"""Local worker processes never outlive the command that started them (vtbench/workers.py).

A command killed while its ``--workers`` pool ran used to leave the workers running on, each
holding the ``derived/`` lock it inherited, so the next run was refused naming the dead pid.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from vtbench.io.lock import derived_lock

CHILD = textwrap.dedent("""
    import os, sys, time
    from pathlib import Path
    from vtbench.evaluation.distributed import map_tasks
    from vtbench.io.lock import derived_lock

    def task(i):
        print(os.getpid(), flush=True)
        time.sleep(60)
        return i

    if __name__ == "__main__":
        with derived_lock(Path(sys.argv[1]), "eval"):
            for _ in map_tasks(task, [0, 1], workers=2):
                pass
""")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return Path(f"/proc/{pid}/status").exists() and "zombie" not in Path(f"/proc/{pid}/status").read_text()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the parent-death signal is Linux's")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL, signal.SIGINT])
def test_workers_die_with_their_parent_and_release_the_lock(tmp_path: Path, sig: signal.Signals) -> None:
    trial = tmp_path / "trial"
    trial.mkdir()
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).parents[1]), os.environ.get("PYTHONPATH", "")])}
    p = subprocess.Popen([sys.executable, str(script), str(trial)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, env=env, start_new_session=True)
    assert p.stdout is not None
    pids: list[int] = []
    while len(pids) < 2:  # both workers are in their task
        line = p.stdout.readline()
        assert line, "the child ended early"
        if line.strip().isdigit():
            pids.append(int(line))
    os.killpg(p.pid, sig) if sig == signal.SIGINT else p.send_signal(sig)  # Ctrl-C reaches the whole group
    p.wait(timeout=20)
    deadline = time.monotonic() + 10
    while any(_alive(w) for w in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(w) for w in pids), "a worker outlived its parent"
    with derived_lock(trial, "eval"):  # not held by an orphan any more
        pass
    err = p.stderr.read() if p.stderr else ""
    assert "Traceback" not in err or sig == signal.SIGINT, err


def test_ctrl_c_says_interrupted(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    """typer turned Ctrl-C into a silent exit status 130; the CLI says so, in one line."""
    import threading

    from vtbench.cli.main import main

    t = threading.Timer(1.0, lambda: os.kill(os.getpid(), signal.SIGINT))
    t.start()
    try:
        rc = main(["sim", "--duration", "30", "--set", "camera.fps=10", "--out", str(tmp_path / "t")])
    finally:
        t.cancel()
    lines = [ln for ln in capfd.readouterr().err.splitlines() if ln.strip()]
    assert rc == 130
    assert lines == ["vtbench: error: interrupted"], lines
