"""Stream timing diagnostics (`vtbench.io.timing`): gaps and the hand's coverage of the camera,
hand-computed cases, and the warning `vtbench info` prints for them."""

from __future__ import annotations

import numpy as np
from trialfactory import make_trial

from vtbench.cli.main import main
from vtbench.io.timing import stream_gaps, timing_warnings


def test_a_gap_is_longer_than_five_median_periods():
    t = np.array([0, 25, 50, 75, 200, 225, 250, 275, 300]) * 1_000_000  # 25 ms; 125 ms is exactly 5x
    assert len(stream_gaps(t)) == 0
    t = np.array([0, 25, 50, 75, 300, 325, 350, 375, 400]) * 1_000_000
    g = stream_gaps(t)
    assert g.period_ns == 25e6
    assert g.start_ns.tolist() == [75_000_000] and g.length_ns.tolist() == [225_000_000]
    assert len(stream_gaps(t[:2])) == 0  # no period from two samples


def test_timing_warnings_name_the_file_the_gap_and_the_coverage():
    frames = np.arange(0, 301) * 33_333_333  # 10 s at 30 fps
    hand = np.arange(0, 401) * 25_000_000  # 10 s at 40 Hz
    assert timing_warnings(frames, hand) == []
    gapped = np.delete(hand, np.arange(100, 180))  # 2.025 s without a sample from t = 2.475 s
    (w,) = timing_warnings(frames, gapped)
    assert w.startswith("hand/hand.csv: 1 gap(s)") and "longest 2.02 s from t = 2.475 s" in w
    late = hand[hand >= 6_000_000_000]  # the hand log starts 6 s late
    (w,) = timing_warnings(frames, late)
    assert "cover 40 % of the camera's time range" in w and "hand 6.000..10.000 s" in w
    dropped = np.delete(frames, np.arange(150, 160))  # 10 frames the driver dropped
    (w,) = timing_warnings(dropped, hand)
    assert w.startswith("camera/timestamps.csv: 1 gap(s)") and "0.367 s" in w


def test_info_warns_of_a_gap_in_the_hand_stream(tmp_path, capsys):
    trial = make_trial(tmp_path / "t", n_hand=40)
    hand = trial / "hand" / "hand.csv"
    lines = hand.read_text().splitlines(keepends=True)
    hand.write_text("".join(lines[:11] + lines[31:]))  # samples 10..29 lost: 0.525 s
    assert main(["info", str(trial)]) == 0
    out = capsys.readouterr().out
    assert "t0: warning: hand/hand.csv: 1 gap(s) longer than 5 x its 25 ms period" in out
    assert out.splitlines()[-1] == "all trials valid"


def test_a_second_grasp_in_one_trial_is_named():
    from vtbench.hand.events import repeated_grasp_warnings
    from vtbench.io.trial import Event

    one = [Event(1_000, "start"), Event(2_000, "close_command"), Event(5_000, "open_command")]
    assert repeated_grasp_warnings(one) == [] and repeated_grasp_warnings([]) == []
    two = one + [Event(7_000, "close_command"), Event(9_000, "open_command")]
    (w,) = repeated_grasp_warnings(two)
    assert w.startswith("events.csv holds 2 close_command and 2 open_command events")
    assert "close_command at t_ns=2000, open_command at t_ns=5000" in w and "one trial per grasp" in w


def test_a_hand_stream_without_samples_is_reported() -> None:
    frames = np.arange(30, dtype=np.int64) * 33_000_000
    (w,) = timing_warnings(frames, np.zeros(0, np.int64))
    assert w.startswith("hand/hand.csv: no hand samples") and "tactile" in w
