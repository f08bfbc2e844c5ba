"""The lock on derived/ (vtbench/io/lock.py): a second writer fails at once, in one line naming
the folder and the holder; a killed holder leaves no stale lock."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from trialfactory import make_trial

from vtbench.cli.main import main
from vtbench.errors import VtbenchError
from vtbench.io.lock import derived_lock, derived_locks

HOLD = """
import sys, time
from vtbench.io.lock import derived_lock
with derived_lock(sys.argv[1], "eval"):
    print("locked", flush=True)
    time.sleep(60)
"""


@pytest.fixture
def holder(tmp_path: Path):
    """A separate process holding the lock on a trial's derived/ (killed at the end)."""
    trial = make_trial(tmp_path / "t", n_frames=3)
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    p = subprocess.Popen([sys.executable, "-c", HOLD, str(trial)], stdout=subprocess.PIPE, text=True, env=env)
    assert p.stdout is not None and p.stdout.readline().strip() == "locked"
    yield trial, p
    p.kill()
    p.wait()


def test_second_writer_fails_naming_the_holder(holder) -> None:
    trial, p = holder
    with pytest.raises(VtbenchError, match=rf"derived: in use by vtbench eval \(pid {p.pid}, since .* UTC\)"):
        with derived_lock(trial, "annotate"):
            pass


def test_killed_holder_leaves_no_stale_lock(holder) -> None:
    trial, p = holder
    p.kill()
    p.wait()
    with derived_lock(trial, "eval") as d:
        assert (d / ".lock").read_text().startswith(f"vtbench eval (pid {os.getpid()}")
    assert (trial / "derived" / ".lock").read_text() == ""  # released: the holder line is cleared


def test_all_or_none(tmp_path: Path, holder) -> None:
    trial, _ = holder
    other = make_trial(tmp_path / "other", n_frames=3)
    with pytest.raises(VtbenchError, match="in use by"):
        with derived_locks([other, trial], "eval"):
            pass
    with derived_lock(other, "eval"):  # the lock taken on `other` before the failure was released
        pass


def test_eval_while_locked_is_one_line_exit_2(holder, capfd: pytest.CaptureFixture[str]) -> None:
    trial, p = holder
    before = sorted(os.listdir(trial / "derived"))
    assert main(["eval", str(trial), "--runs", "1"]) == 2
    out = capfd.readouterr()
    lines = (out.out + out.err).splitlines()
    assert len(lines) == 1 and f"in use by vtbench eval (pid {p.pid}" in lines[0], lines
    assert sorted(os.listdir(trial / "derived")) == before  # nothing computed, nothing written


def test_lock_needs_a_writable_derived(tmp_path: Path) -> None:
    trial = make_trial(tmp_path / "t", n_frames=3)
    (trial / "derived").write_text("in the way")
    with pytest.raises(VtbenchError, match="derived is a regular file, not a folder"):
        with derived_lock(trial, "eval"):
            pass
