"""`vtbench demo` run again after an interrupted one: a trial of its dataset that is cut short
(Ctrl-C) or unclosed (killed) is generated again, never evaluated as if whole; the whole ones
are kept; a folder in the way that the demo did not write is refused, naming it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from cli_output import printed_lines

from vtbench.cli.main import main
from vtbench.io.trial import load_trial


class _Stage1Done(Exception):
    pass


def _demo_stage1(monkeypatch, out: Path, quick: bool) -> tuple[list[str], list[str]]:
    """Run `run_demo` through its generation stage with a fake rig (a tiny trial of the id);
    returns (the trial ids generated, what it said)."""
    from trialfactory import make_trial

    from vtbench import demo
    from vtbench.sim import dataset

    made: list[str] = []

    def fake_generate(sc, obj, seed, trial_dir, cb=None, **kw):
        made.append(kw["trial_id"])
        return make_trial(Path(trial_dir), trial_id=kw["trial_id"])

    def stop(_path):
        raise _Stage1Done

    monkeypatch.setattr(demo, "generate_trial", fake_generate)
    monkeypatch.setattr(dataset, "generate_trial", fake_generate)
    monkeypatch.setattr(demo, "find_trials", stop)  # right after the generation stage
    said: list[str] = []
    with pytest.raises(_Stage1Done):
        demo.run_demo(out, quick=quick, say=said.append)
    return made, said


def _mark(trial: Path, **changes) -> None:
    p = trial / "meta.json"
    d = json.loads(p.read_text())
    extra = changes.pop("extra", {})
    d.update(changes)
    d["extra"].update(extra)
    p.write_text(json.dumps(d))


CUT = {"ended_by": "interrupt", "interrupted": {"frames": 3, "frames_planned": 180, "hand_samples": 5,
                                                "hand_samples_planned": 240}}


def test_quick_demo_generates_a_cut_short_trial_again(tmp_path, monkeypatch) -> None:
    """The old demo reused any trial with a meta.json: after a Ctrl-C it evaluated the cut-short
    trial as if whole."""
    from trialfactory import make_trial

    data = tmp_path / "demo" / "dataset"
    make_trial(data / "box_quick", trial_id="box_quick")
    _mark(make_trial(data / "can_quick", trial_id="can_quick"), extra=CUT)
    made, said = _demo_stage1(monkeypatch, tmp_path / "demo", quick=True)
    assert made == ["can_quick"]
    assert f"    {data / 'can_quick'}: cut short (extra.ended_by: interrupt: 3 of 180 frames): generating it again" in said
    assert load_trial(data / "can_quick").meta.interrupted_synthetic() is None
    assert _demo_stage1(monkeypatch, tmp_path / "demo", quick=True) == ([], [f"1/4 reusing the synthetic trials in {data}"])


def test_full_demo_generates_unclosed_and_missing_trials_and_keeps_the_whole(tmp_path, monkeypatch) -> None:
    """Stopped while generating paper-sim (no manifest.toml yet): the whole trials are kept, an
    unclosed one is generated again with the missing ones (the old demo stopped: 'trial folder
    can_1 exists already')."""
    from trialfactory import make_trial

    data = tmp_path / "demo" / "dataset"
    make_trial(data / "can_1", trial_id="can_1")
    _mark(make_trial(data / "can_2", trial_id="can_2"), status="recording")
    made, said = _demo_stage1(monkeypatch, tmp_path / "demo", quick=False)
    assert made == ["can_2", "can_3", "box_1", "box_2"]
    assert said[0] == f"    {data / 'can_2'}: unclosed (status 'recording': its generation was stopped or failed):" \
                      " generating it again"
    assert said[1] == f"1/4 generating synthetic trials into {data} (1 of 5 there already, whole) ..."
    assert (data / "manifest.toml").is_file()


def test_demo_refuses_a_cut_short_trial_it_did_not_write(tmp_path, monkeypatch, capsys) -> None:
    from trialfactory import make_trial

    data = tmp_path / "demo" / "dataset"
    _mark(make_trial(data / "box_quick", trial_id="mine"), extra=CUT)
    assert main(["demo", "--quick", "--out", str(tmp_path / "demo")]) == 2
    cap = capsys.readouterr()
    assert printed_lines(cap.out + cap.err)[-1] == (
        f"vtbench: error: {data / 'box_quick'}: cut short (extra.ended_by: interrupt: 3 of 180 frames), and not a"
        " trial the demo wrote (source 'sim', trial_id 'mine'): remove it or give vtbench demo a new --out")
    assert (data / "box_quick" / "meta.json").is_file()
