"""Local worker processes never outlive the command that started them (vtbench/workers.py).

A command killed while its ``--workers`` pool ran used to leave the workers running on, each
holding the ``derived/`` lock it inherited, so the next run was refused naming the dead pid;
``sim --workers``' workers printed BrokenPipe tracebacks.

The subprocess tests do not depend on timing: the workers' tasks block until killed, each
worker announces itself with a file of its own (named by its pid) once it is inside a task,
and the command is killed only when every worker has; whatever the outcome, every process the
test started is killed before it returns. (The first version of this test read the workers'
pids from their shared stdout pipe: two workers printing at once interleaved into one line,
``"2589225893\\n\\n"``, no pid was parsed, and the test read on until the tasks' 60 s sleep
ended and the child exited: "the child ended early".)
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from trialfactory import make_trial

from vtbench.io.lock import derived_lock
from vtbench.workers import init_worker, parent_death_signal

LINUX = sys.platform.startswith("linux")
linux_only = pytest.mark.skipif(not LINUX, reason="the parent-death signal is Linux's")
START_TIMEOUT_S = 180.0  # a worker's start under load (spawn: a fresh interpreter importing open3d)
EXIT_TIMEOUT_S = 60.0

# Shared by the child scripts: a worker announces itself once it is inside a task, then blocks
# until it is killed (so nothing depends on how long a task takes).
ANNOUNCE = textwrap.dedent("""
    import os, time
    from pathlib import Path

    def announce_and_block():
        ready = Path(os.environ["VTB_TEST_READY"])
        tmp = ready / f".{os.getpid()}.tmp"
        tmp.write_text("")
        os.replace(tmp, ready / str(os.getpid()))  # atomic: a name seen is a worker in its task
        while True:
            time.sleep(1)
""")

# eval --workers 2 on two trials: each trial's first unit (its ground truth) runs on a worker,
# and there blocks; units run in this process (local ones) are left alone.
EVAL_CHILD = ANNOUNCE + textwrap.dedent("""
    import sys
    import vtbench.evaluation.distributed as dist
    from vtbench.cli.main import main

    MAIN_PID = os.getpid()
    real_call_unit = dist.call_unit

    def blocking_call_unit(fn, args):
        if os.getpid() == MAIN_PID:
            return real_call_unit(fn, args)
        announce_and_block()

    if __name__ == "__main__":
        dist.call_unit = blocking_call_unit
        sys.exit(main(sys.argv[1:]))
""")

# map_tasks (tune, sweep, demo) on 2 workers under the trial's lock, as those commands hold it.
MAP_CHILD = ANNOUNCE + textwrap.dedent("""
    import sys
    from vtbench.evaluation.distributed import map_tasks
    from vtbench.io.lock import derived_lock

    def task(i):
        announce_and_block()

    if __name__ == "__main__":
        try:
            with derived_lock(Path(sys.argv[1]), "sweep"):
                for _ in map_tasks(task, [0, 1], workers=2):
                    pass
        except KeyboardInterrupt:
            sys.exit(130)
""")

# sim --workers 2: the real spawn pool and worker set-up; each worker blocks in its first frame
# (a chunk of 2 frames per worker). The function is found by the spawned workers in __main__.
SIM_CHILD = ANNOUNCE + textwrap.dedent("""
    import sys
    import vtbench.sim.rig as rig
    from vtbench.cli.main import main

    def blocking_render(job):
        announce_and_block()

    if __name__ == "__main__":
        rig._worker_render = blocking_render
        sys.exit(main(sys.argv[1:]))
""")


def _stat(pid: int) -> tuple[str, int, int] | None:
    """(state, ppid, start time) of a process from /proc; None when there is none."""
    try:
        s = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    f = s[s.rindex(")") + 2:].split()
    return f[0], int(f[1]), int(f[19])


def _alive(pid: int, start: int) -> bool:
    """That very process (not a later one with its pid) exists and is not a zombie."""
    st = _stat(pid)
    return st is not None and st[2] == start and st[0] not in ("Z", "X")


def _children(pid: int) -> dict[int, int]:
    """The live children of ``pid``: pid -> start time."""
    out = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            st = _stat(int(d.name))
            if st is not None and st[1] == pid and st[0] not in ("Z", "X"):
                out[int(d.name)] = st[2]
    return out


def _wait_until(cond: Callable[[], bool], timeout_s: float, what: str, poll_s: float = 0.05) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout_s:.0f} s waiting for {what}")
        time.sleep(poll_s)


@dataclass
class Command:
    """A child command under test: its process, its workers' ready folder, the processes seen."""

    p: subprocess.Popen[bytes]
    ready: Path
    tmp: Path
    seen: dict[int, int] = field(default_factory=dict)  # pid -> start time

    def stderr(self) -> str:
        return (self.tmp / "stderr.txt").read_text(errors="replace")


@contextlib.contextmanager
def _command(tmp_path: Path, script: str, args: list[str]) -> Iterator[Command]:
    """Start ``script args`` in a session of its own (its process group is then its own and its
    workers'). On the way out, however the test went, the whole group is killed (the command
    and any worker left), then any process of the command seen that is still there."""
    ready = tmp_path / "ready"
    ready.mkdir()
    (tmp_path / "child.py").write_text(script)
    env = {**os.environ, "VTB_TEST_READY": str(ready),
           "PYTHONPATH": os.pathsep.join(p for p in [str(Path(__file__).resolve().parents[1]),
                                                     os.environ.get("PYTHONPATH", "")] if p)}
    with open(tmp_path / "stdout.txt", "wb") as out, open(tmp_path / "stderr.txt", "wb") as err:
        p = subprocess.Popen([sys.executable, str(tmp_path / "child.py"), *args], stdout=out, stderr=err,
                             stdin=subprocess.DEVNULL, env=env, cwd=tmp_path, start_new_session=True)
    cmd = Command(p, ready, tmp_path)
    try:
        yield cmd
    finally:
        # a process group outlives its leader while a member lives: its id is not reused meanwhile
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(p.pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            p.wait(timeout=EXIT_TIMEOUT_S)
        for pid, start in cmd.seen.items():
            if _alive(pid, start):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)


def _kill_while_workers_run(cmd: Command, sig: int, n_workers: int = 2) -> int:
    """Wait until ``n_workers`` workers of the command are inside their tasks, send ``sig``
    (SIGINT as Ctrl-C does: to the whole process group), and check that the command and every
    process it had started end. Returns the command's exit status."""
    p = cmd.p

    def announced() -> list[int]:
        if p.poll() is not None:
            pytest.fail(f"the command ended (status {p.returncode}) before {n_workers} workers were"
                        f" in their tasks; stderr:\n{cmd.stderr()}")
        return [int(f.name) for f in cmd.ready.iterdir() if f.name.isdigit()]

    _wait_until(lambda: len(announced()) >= n_workers, START_TIMEOUT_S, f"{n_workers} workers in their tasks")
    workers = announced()
    kids = _children(p.pid)
    cmd.seen.update(kids)
    assert set(workers) <= set(kids), f"workers {workers} are not all children of the command {p.pid}: {kids}"

    if sig == signal.SIGINT:
        os.killpg(p.pid, sig)
    else:
        p.send_signal(sig)
    try:
        rc = p.wait(timeout=EXIT_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        pytest.fail(f"the command did not end within {EXIT_TIMEOUT_S:.0f} s of {signal.Signals(sig).name};"
                    f" stderr:\n{cmd.stderr()}")
    _wait_until(lambda: not any(_alive(w, s) for w, s in kids.items()), EXIT_TIMEOUT_S,
                f"the command's processes {sorted(kids)} to end after its {signal.Signals(sig).name}")
    return rc


SIGNALS = [pytest.param(signal.SIGTERM, id="SIGTERM"), pytest.param(signal.SIGKILL, id="SIGKILL"),
           pytest.param(signal.SIGINT, id="SIGINT")]


@linux_only
@pytest.mark.parametrize("sig", SIGNALS)
def test_eval_workers_die_with_the_command_and_release_the_lock(tmp_path: Path, sig: int) -> None:
    data = tmp_path / "data"
    trials = [make_trial(data / name, n_frames=3, trial_id=name) for name in ("a", "b")]
    with _command(tmp_path, EVAL_CHILD, ["eval", str(data), "--workers", "2", "--runs", "1"]) as cmd:
        rc = _kill_while_workers_run(cmd, sig)
        err = cmd.stderr()
    for t in trials:  # not held by an orphan any more: the next eval may run
        with derived_lock(t, "eval"):
            pass
    assert "Traceback" not in err, err
    if sig == signal.SIGINT:
        assert rc == 130
        assert [ln for ln in err.splitlines() if ln.strip()] == ["vtbench: error: interrupted"], err
    else:
        assert rc == -sig


@linux_only
@pytest.mark.parametrize("sig", [pytest.param(signal.SIGKILL, id="SIGKILL"), pytest.param(signal.SIGINT, id="SIGINT")])
def test_map_tasks_workers_die_with_the_command_and_release_the_lock(tmp_path: Path, sig: int) -> None:
    trial = tmp_path / "trial"
    trial.mkdir()
    with _command(tmp_path, MAP_CHILD, [str(trial)]) as cmd:
        rc = _kill_while_workers_run(cmd, sig)
        err = cmd.stderr()
    with derived_lock(trial, "eval"):
        pass
    assert "Traceback" not in err, err
    assert rc == (130 if sig == signal.SIGINT else -sig)


@linux_only
@pytest.mark.parametrize("sig", [pytest.param(signal.SIGKILL, id="SIGKILL"), pytest.param(signal.SIGINT, id="SIGINT")])
def test_sim_workers_die_with_the_command_quietly(tmp_path: Path, sig: int) -> None:
    args = ["sim", "--duration", "2", "--set", "camera.fps=6", "--set", "scene.table_texture_px=256",
            "--workers", "2", "--out", str(tmp_path / "t")]
    with _command(tmp_path, SIM_CHILD, args) as cmd:
        rc = _kill_while_workers_run(cmd, sig)
        err = cmd.stderr()
    assert "Traceback" not in err and "BrokenPipe" not in err, err
    if sig == signal.SIGINT:
        assert rc == 130  # one line saying what sim kept (tests/test_sim_interrupt.py has its words)
        lines = err.splitlines()
        assert len(lines) == 1 and lines[0].startswith("vtbench: error: interrupted"), err
    else:
        assert rc == -sig


def _report_pdeathsig(parent_pid: int, q: multiprocessing.Queue) -> None:  # type: ignore[type-arg]
    init_worker(parent_pid)
    q.put((parent_death_signal(), signal.getsignal(signal.SIGINT) == signal.SIG_IGN))


def _run_then(path: str) -> None:
    Path(path).write_text("ran")


@linux_only
def test_init_worker_arms_the_parent_death_signal_and_ignores_sigint() -> None:
    ctx = multiprocessing.get_context("fork")
    q = ctx.Queue()
    w = ctx.Process(target=_report_pdeathsig, args=(os.getpid(), q))
    w.start()
    try:
        assert q.get(timeout=EXIT_TIMEOUT_S) == (signal.SIGKILL, True)
    finally:
        w.join(EXIT_TIMEOUT_S)
        if w.is_alive():
            w.kill()
            w.join()
    assert w.exitcode == 0


@linux_only
def test_init_worker_leaves_at_once_if_its_parent_is_already_gone(tmp_path: Path) -> None:
    """The parent died between the fork and the prctl (the death signal is then never sent):
    the worker sees another parent (init or a subreaper) and exits without running its
    initializer or any task. Forked by hand: a parent that forks the worker and exits at once,
    a worker that calls init_worker only once it is orphaned."""
    ran, worker_pid = tmp_path / "ran", tmp_path / "worker.pid"
    mid = os.fork()
    if mid == 0:  # the parent to die
        try:
            me = os.getpid()
            w = os.fork()
            if w == 0:  # the worker
                try:
                    while os.getppid() == me:
                        time.sleep(0.01)
                    init_worker(me, _run_then, str(ran))
                finally:
                    os._exit(0)
            worker_pid.write_text(str(w))
        finally:
            os._exit(0)
    os.waitpid(mid, 0)
    w = int(worker_pid.read_text())
    st = _stat(w)
    try:
        if st is not None:
            _wait_until(lambda: not _alive(w, st[2]), EXIT_TIMEOUT_S, "the orphaned worker to exit")
        assert not ran.exists(), "the orphaned worker went on to its initializer"
    finally:
        if st is not None and _alive(w, st[2]):
            os.kill(w, signal.SIGKILL)


@linux_only
def test_init_worker_with_its_parent_goes_on_to_the_initializer(tmp_path: Path) -> None:
    ran = tmp_path / "ran"
    w = multiprocessing.get_context("fork").Process(target=init_worker, args=(os.getpid(), _run_then, str(ran)))
    w.start()
    w.join(EXIT_TIMEOUT_S)
    if w.is_alive():
        w.kill()
        w.join()
    assert w.exitcode == 0 and ran.read_text() == "ran"


def test_ctrl_c_says_interrupted(tmp_path: Path, capfd: pytest.CaptureFixture[str],
                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """typer turned Ctrl-C into a silent exit status 130; the CLI says so, in one line. The
    Ctrl-C comes as the eval's first unit starts (not after a delay the command may outrun)."""
    import vtbench.evaluation.distributed as dist
    from vtbench.cli.main import main

    trial = make_trial(tmp_path / "t", n_frames=3)
    real = dist.call_unit

    def ctrl_c_then_call_unit(fn, args):  # type: ignore[no-untyped-def]
        signal.raise_signal(signal.SIGINT)
        return real(fn, args)

    monkeypatch.setattr(dist, "call_unit", ctrl_c_then_call_unit)
    rc = main(["eval", str(trial), "--runs", "1"])
    lines = [ln for ln in capfd.readouterr().err.splitlines() if ln.strip()]
    assert rc == 130
    assert lines == ["vtbench: error: interrupted"], lines
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the CLI's handler is undone
