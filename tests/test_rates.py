"""Rates and cameras other than the synthetic rig's (640x480 at 30 fps, a 40 Hz hand): what
is scored must not depend on the rig's habits (docs/fusion.md, "Evaluation")."""

from __future__ import annotations

import numpy as np

from vtbench.estimates import EstimateTrack
from vtbench.evaluation.errors import frame_errors


def _track(rate_hz: float, t0_s: float, t1_s: float, jitter_ms: float = 0.4, seed: int = 0) -> EstimateTrack:
    rng = np.random.default_rng(seed)
    t = np.arange(t0_s, t1_s, 1.0 / rate_hz) + rng.normal(0.0, jitter_ms * 1e-3, int(np.ceil((t1_s - t0_s) * rate_hz - 1e-9)))
    n = len(t)
    T = np.repeat(np.eye(4)[None], n, axis=0)
    return EstimateTrack("tactile", np.round(t * 1e9).astype(np.int64), T, np.ones(n, bool))


def _frames(fps: float, duration_s: float) -> np.ndarray:
    return np.round(np.arange(0.0, duration_s, 1.0 / fps) * 1e9).astype(np.int64)


def _coverage(track: EstimateTrack, frames: np.ndarray, max_age_s: float = 0.05) -> float:
    ref = np.repeat(np.eye(4)[None], len(frames), axis=0)
    df = frame_errors(track, frames, ref, np.ones(len(frames), bool), max_age_ns=int(max_age_s * 1e9),
                      phases=np.array(["grasp"] * len(frames)))
    inside = (frames >= track.t_ns[0]) & (frames <= track.t_ns[-1])
    return float(df["has_est"].to_numpy()[inside].mean())


def test_a_slow_hand_stream_has_a_pose_at_every_frame_between_its_samples() -> None:
    """A 10 or 15 Hz hand stream (samples 67-100 ms apart) scored against 0.05 s of max age:
    every frame between two samples has the newest one in force (it lost about half the frames
    before, the tactile estimate at 10 Hz looked absent where it was only slower)."""
    frames = _frames(30.0, 4.0)
    for rate in (10.0, 15.0, 20.0, 40.0, 100.0):
        assert _coverage(_track(rate, 0.5, 3.5), frames) == 1.0, rate


def test_a_missing_sample_is_still_a_gap() -> None:
    """The hold covers the stream's own interval, not a lost pose: an invalid sample (the filter
    gave none) leaves the frames after it without an estimate once ``max_age`` has passed."""
    tr = _track(10.0, 0.5, 3.5, jitter_ms=0.0)
    k = 12  # the sample at 1.7 s
    tr.valid[k] = False
    tr.T_wrist_object[k] = np.nan
    frames = _frames(30.0, 4.0)
    idx, ok = tr.index_at(frames, max_age_ns=int(0.05e9))
    t = frames / 1e9
    gap = (t >= tr.t_ns[k] / 1e9) & (t < tr.t_ns[k + 1] / 1e9)  # sample k was due: none in force
    assert gap.any() and not ok[gap].any()
    assert ok[(t >= 0.5) & (t < 3.5) & ~gap].all()  # before it, sample k - 1 holds until k is due
    # and after the stream's end the last sample holds one and a half intervals, no more
    assert not ok[t > tr.t_ns[-1] / 1e9 + 0.151].any()


def test_the_rigs_rates_score_as_before() -> None:
    """At 40 Hz against 30 fps frames (the rig) the newest sample is never older than the
    0.05 s max age: the hold changes nothing there, nor for a track at the frame times."""
    frames = _frames(30.0, 4.0)
    tr = _track(40.0, 0.5, 3.5)
    tr.valid[[20, 21, 22, 50]] = False
    tr.T_wrist_object[[20, 21, 22, 50]] = np.nan
    q = np.asarray(frames)
    rows = np.flatnonzero(tr.valid)
    vt = tr.t_ns[rows]
    i = np.searchsorted(vt, q, side="right") - 1
    old = (i >= 0) & ((q - vt[np.clip(i, 0, None)]) <= int(0.05e9))
    idx, ok = tr.index_at(q, max_age_ns=int(0.05e9))
    assert np.array_equal(ok, old) and np.array_equal(idx[ok], rows[np.clip(i, 0, None)][ok])
    at_frames = EstimateTrack("vision", frames, np.repeat(np.eye(4)[None], len(frames), axis=0),
                              np.arange(len(frames)) % 7 != 3)
    _, ok0 = at_frames.index_at(frames, max_age_ns=0)
    assert np.array_equal(ok0, at_frames.valid)


# -- settings in seconds: the same meaning at any hand or camera rate (docs/conventions.md) ----


def _presses(rate_hz: float, events: list[tuple[float, int, float]], duration_s: float = 4.0,
             seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A hand stream of one sensor at ``rate_hz`` (0.4 ms jitter, +-1 count noise): (t_ns (N,),
    pressure (N, 1)) with ``value`` counts added over ``n`` samples from ``at_s`` for each
    (at_s, n, value) of ``events``."""
    rng = np.random.default_rng(seed)
    n = int(round(duration_s * rate_hz))
    t = np.arange(n) / rate_hz + rng.normal(0.0, 0.4e-3, n)
    p = rng.integers(-1, 2, (n, 1)).astype(float)
    for at_s, k, value in events:
        i = int(round(at_s * rate_hz))
        p[i:i + k, 0] += value
    return np.round(t * 1e9).astype(np.int64), p


def test_a_short_real_press_survives_the_spike_filter_at_10_hz() -> None:
    """At 10 Hz the 0.075 s half window is 1 sample: a one-sample bad read is removed, a 0.3 s
    press (3 samples) is kept whole (the old 3-sample window, 0.3 s there, removed it)."""
    from vtbench.hand.contact import ContactRule, detect_contacts, hampel

    t, p = _presses(10.0, [(1.0, 1, 4000.0), (2.5, 3, 60.0)])
    det = detect_contacts(t, p, ContactRule())
    s = t / 1e9 - t[0] / 1e9
    press = (s >= 2.45) & (s < 2.75)
    assert det.contact[press, 0].all() and press.sum() == 3
    assert not det.contact[~press, 0].any(), "the bad read at 1 s is no contact"
    assert det.spikes[0] == 1
    old, _ = hampel(p, 3, ContactRule().spike_k, 0.5 * ContactRule().threshold)  # 3 samples: 0.3 s at 10 Hz
    assert (old[press, 0] < 20).all(), "the window in samples took the press for a burst"


def test_a_30_ms_burst_is_removed_at_100_hz() -> None:
    """At 100 Hz the half window is 8 samples: bursts of 3 and 7 samples (30, 70 ms) go, a 0.3 s
    press stays."""
    from vtbench.hand.contact import ContactRule, detect_contacts, spike_samples

    assert spike_samples(ContactRule(), 0.01) == 8
    t, p = _presses(100.0, [(1.0, 3, 900.0), (1.6, 7, 900.0), (2.5, 30, 60.0)])
    det = detect_contacts(t, p, ContactRule())
    s = t / 1e9 - t[0] / 1e9
    press = (s >= 2.495) & (s < 2.795)
    assert det.contact[press, 0].all() and not det.contact[~press, 0].any()
    assert det.spikes[0] == 10


def test_the_rigs_rates_give_the_old_counts() -> None:
    """At 40 Hz and 30 fps (and with the rig's jitter in the median interval) the defaults in
    seconds are exactly the old counts: 3 hand samples, 10 frames between redetections; at
    other rates they scale with it."""
    from vtbench.hand.contact import ContactRule, spike_samples
    from vtbench.io.timing import median_interval_s, samples_in
    from vtbench.vision.params import VisionParams

    hand = median_interval_s(_track(40.0, 0.0, 10.0).t_ns, 0.0)
    cam = median_interval_s(_track(30.0, 0.0, 10.0, jitter_ms=0.3).t_ns, 0.0)
    assert abs(hand - 0.025) < 1e-4 and abs(cam - 1 / 30) < 1e-4
    for h in (0.025, hand):
        assert spike_samples(ContactRule(), h) == 3
    assert spike_samples(ContactRule(), 0.1) == 1 and spike_samples(ContactRule(spike_half_window_s=0.0), 0.025) == 0
    for c in (1 / 30, cam):
        assert samples_in(VisionParams().redetect_interval_s, c) == 10
    assert samples_in(VisionParams().redetect_interval_s, 1 / 15) == 5
    assert samples_in(VisionParams().redetect_interval_s, 1 / 60) == 20
    assert median_interval_s(np.array([5], np.int64), 0.025) == 0.025
