"""Contact detection that survives real TakkTile sensors: drift, spikes, saturation, dead cells.

The driver's own flag is ``pressure > threshold`` on the offset-subtracted reading. A real
TakkTile cell (an MPL115A2 barometer under rubber, see ``docs/hand.md``) breaks that rule in
four ways, and each has its own remedy here (``docs/tactile.md`` states the rule):

- **spikes** (a bad I2C read: one absurd sample, sometimes a short burst) -> a Hampel filter
  over ``2 * h + 1`` samples, ``h`` the samples of the stream in ``spike_half_window_s``
  (``vtbench.io.timing.samples_in`` at its median interval: 3 at 40 Hz, 1 at 10 Hz, 8 at
  100 Hz): a sample further than ``spike_k`` robust standard deviations (1.4826 MAD) *and*
  more than half the threshold from the window's median is replaced by that median. Bursts of
  up to ``h`` samples are removed; a real press, which lasts longer, keeps its step edges.
- **drift** (temperature moves the zero offset during a trial) -> a per-sensor baseline taken
  before the grasp and then following the reading at most ``drift_rate_per_s`` while the sensor
  is not in contact (frozen while it is). A press rises by tens of counts within a few samples,
  far faster than any thermal drift, so it is never absorbed.
- **chatter** -> a sensor is in contact while its filtered reading is more than ``threshold``
  above its baseline, and contacts shorter than ``min_duration_s`` are dropped; the baseline
  stays frozen until the reading falls below ``baseline + release_fraction * threshold``
  (hysteresis), so the tail of a press never leaks into the baseline. Offline, a drift during a
  press is seen after it: when the stream goes on past the open command and the fingers are off
  the object for its last ``baseline_s``, those readings give the baseline after the grasp, and
  during each press the baseline moves linearly from its value at the press's start to that one
  (``bridge_presses``), so the forces eq. 9 weighs are not off by the drift accumulated while
  the cell was pressed. The anchors are the data's own (a press's start, the stream's end), not
  the command times, so a command dated a few ms differently changes nothing.
- **saturation and dead cells** -> a saturated cell reads a constant high value while pressed,
  which the rule above keeps as contact; a cell that reads the same value for the whole stream
  (stuck, or never touched) can never rise above its own baseline and is reported in
  :attr:`ContactDetection.constant`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vtbench.config import Renamed, check_renamed
from vtbench.errors import VtbenchError
from vtbench.io.timing import median_interval_s, samples_in

MAD_TO_SIGMA = 1.4826  # MAD of a normal distribution times this = its standard deviation
RIG_INTERVAL_S = 0.025  # the rig's 40 Hz hand stream: the interval of a stream of one sample
RENAMED = (Renamed("spike_half_window", "spike_half_window_s", "hand samples", "3 samples at 40 Hz = 0.075 s"),)


@dataclass(frozen=True)
class ContactRule:
    """Parameters of :func:`detect_contacts` (pressure in the driver's counts, time in s)."""

    threshold: float = 20.0
    """Counts above the baseline that enter contact (the ReFlex driver's default threshold)."""
    release_fraction: float = 0.5
    """The baseline resumes following below ``baseline + release_fraction * threshold``."""
    spike_half_window_s: float = 0.075
    """Hampel filter half window [s], as a count of the stream's samples (nearest, at its median
    interval): bursts up to this long are removed (3 samples at 40 Hz, 1 at 10 Hz; 0: no filter)."""
    spike_k: float = 4.0
    """Hampel filter: robust standard deviations beyond which a sample is an outlier."""
    drift_rate_per_s: float = 5.0
    """Fastest baseline change followed while not in contact [counts/s]."""
    baseline_s: float = 0.5
    """Length of the quiet stretch (before the grasp) whose median is the initial baseline [s]."""
    min_duration_s: float = 0.1
    """Contacts shorter than this are dropped [s] (4 samples at 40 Hz)."""
    min_sensors: int = 1
    """The hand touches something while at least this many sensors are pressed."""
    bridge_presses: bool = True
    """During each press the baseline moves towards the one after the release (offline drift)."""
    release_s: float = 1.2
    """Time from the open command until the fingers are off the object [s]: the motors' whole
    3.6 rad of travel at the driver's default 3.0 rad/s. The readings after it give the
    after-grasp baseline of ``bridge_presses``."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.type in (bool, "bool"):
                if not isinstance(v, bool):
                    raise VtbenchError(f"contact.{f.name} must be true or false, got {v!r}")
                continue
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v < 0:
                raise VtbenchError(f"contact.{f.name} must be a non-negative number, got {v!r}")
        if not 0.0 < self.release_fraction <= 1.0:
            raise VtbenchError(f"contact.release_fraction must be in (0, 1], got {self.release_fraction}")
        if self.threshold <= 0:
            raise VtbenchError(f"contact.threshold must be > 0, got {self.threshold}")

    @staticmethod
    def from_dict(d: dict[str, Any]) -> ContactRule:
        known = {f.name for f in fields(ContactRule)}
        check_renamed("contact", d, RENAMED)
        bad = sorted(set(d) - known)
        if bad:
            raise VtbenchError(f"unknown contact setting(s) {bad}; known: {sorted(known)}")
        return ContactRule(**d)


@dataclass(frozen=True)
class ContactDetection:
    """Result of :func:`detect_contacts` for N samples of S sensors."""

    contact: NDArray[np.bool_]  # (N, S) robust per-sensor contact
    touching: NDArray[np.bool_]  # (N,) the hand touches something: at least min_sensors pressed
    filtered: NDArray[np.float64]  # (N, S) pressures after the spike filter
    baseline: NDArray[np.float64]  # (N, S) baseline in force at each sample
    spikes: NDArray[np.int64]  # (S,) samples replaced by the spike filter
    constant: NDArray[np.bool_]  # (S,) the reading never changes over the stream


def spike_samples(rule: ContactRule, interval_s: float) -> int:
    """The Hampel half window in samples of a stream with median interval ``interval_s`` [s]:
    ``rule.spike_half_window_s`` to the nearest sample (3 at the rig's 40 Hz)."""
    return samples_in(rule.spike_half_window_s, interval_s)


def hampel(x: NDArray[np.float64], half_window: int, k: float, floor: float) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Hampel filter along axis 0 of ``x`` (N, S): outliers replaced by the window median.

    A sample is an outlier when ``|x - median| > max(k * 1.4826 * MAD, floor)`` over the
    centred window of ``2 * half_window + 1`` samples (clipped at the ends). Returns the
    filtered array and the (N, S) outlier mask.
    """
    x = np.asarray(x, dtype=float)
    n = len(x)
    if half_window == 0 or n == 0:
        return x.copy(), np.zeros(x.shape, dtype=bool)
    w = 2 * half_window + 1
    pad = np.pad(x, ((half_window, half_window), (0, 0)), mode="edge")
    win = np.lib.stride_tricks.sliding_window_view(pad, w, axis=0)  # (N, S, w)
    med = np.median(win, axis=2)
    mad = np.median(np.abs(win - med[..., None]), axis=2)
    out = np.abs(x - med) > np.maximum(k * MAD_TO_SIGMA * mad, floor)
    return np.where(out, med, x), out


def drop_short_runs(mask: NDArray[np.bool_], min_len: int) -> NDArray[np.bool_]:
    """``mask`` (N, S) with every run of True shorter than ``min_len`` samples set False."""
    m = np.asarray(mask, dtype=bool)
    if min_len <= 1 or m.size == 0:
        return m.copy()
    out = m.copy()
    edges = np.diff(np.vstack([np.zeros((1, m.shape[1]), bool), m, np.zeros((1, m.shape[1]), bool)]).astype(np.int8), axis=0)
    for s in range(m.shape[1]):
        starts = np.flatnonzero(edges[:, s] == 1)
        ends = np.flatnonzero(edges[:, s] == -1)
        for a, b in zip(starts, ends):
            if b - a < min_len:
                out[a:b, s] = False
    return out


def _follow(t_s: NDArray[np.float64], filt: NDArray[np.float64], b0: NDArray[np.float64], on: float, off: float,
            max_rate: float, after: tuple[NDArray[np.float64], float] | None = None,
            ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """The baseline of ``filt`` (N, S) at times ``t_s`` (N,) [s] from ``b0`` (S,): following the
    reading at most ``max_rate`` counts/s while not pressed (hysteresis between ``on`` and
    ``off`` counts above it); while pressed, frozen at its value at the press's start, or with
    ``after = (b1 (S,), t1)`` (the baseline after the grasp, at time t1; NaN: none) moved
    linearly from that value towards b1, reached at t1 (the drift during the press). Returns (baseline, pressed) (N, S)."""
    n, s = filt.shape
    baseline = np.empty((n, s))
    pressed = np.zeros((n, s), dtype=bool)
    state = np.zeros(s, dtype=bool)
    b = np.array(b0, dtype=float)
    b_start, t_start = b.copy(), np.zeros(s)
    dt = np.diff(t_s, prepend=t_s[0])
    for k in range(n):
        if after is not None:
            b1, t1 = after
            span = t1 - t_start
            moving = state & (span > 0) & np.isfinite(b1)
            w = np.clip((t_s[k] - t_start) / np.where(moving, span, 1.0), 0.0, 1.0)
            b = np.where(moving, b_start + w * (b1 - b_start), b)
        rise = filt[k] - b
        new = np.where(state, rise > off, rise > on)
        start = new & ~state
        b_start, t_start = np.where(start, b, b_start), np.where(start, t_s[k], t_start)
        state = new
        pressed[k] = state
        baseline[k] = b
        step = max_rate * dt[k]
        b = np.where(state, b, b + np.clip(rise, -step, step))
    return baseline, pressed


def detect_contacts(
    t_ns: NDArray[np.int64], pressure: NDArray[np.float64], rule: ContactRule,
    quiet_until_ns: int | None = None, released_ns: int | None = None,
) -> ContactDetection:
    """Robust per-sensor contact from a pressure stream.

    ``t_ns`` (N,) strictly increasing; ``pressure`` (N, S) offset-subtracted counts. The initial
    baseline is the median of the filtered readings in the ``rule.baseline_s`` before
    ``quiet_until_ns`` (the close command when known: nothing should touch the hand before it),
    else in the first ``rule.baseline_s`` of the stream. ``released_ns`` is the open command when
    known: with ``rule.bridge_presses``, if the last ``rule.baseline_s`` of the stream start at
    least ``rule.release_s`` after it, their median is the baseline after the grasp, which each
    press's baseline moves towards (:func:`_follow`), except on cells pressed at the open command
    that still read ``rule.threshold`` above their before-grasp baseline at the end without
    having fallen by as much (a load left on them).
    """
    t = np.asarray(t_ns, dtype=np.int64)
    p = np.asarray(pressure, dtype=float)
    if p.ndim != 2 or len(p) != len(t):
        raise VtbenchError(f"pressure must be (N, S) with N = {len(t)} samples, got shape {p.shape}")
    n, s = p.shape
    if n == 0:
        z = np.zeros((0, s))
        return ContactDetection(z.astype(bool), np.zeros(0, bool), z, z, np.zeros(s, np.int64), np.zeros(s, bool))
    interval = median_interval_s(t, RIG_INTERVAL_S)
    rate = 1.0 / interval  # [Hz]
    filt, spikes = hampel(p, spike_samples(rule, interval), rule.spike_k, 0.5 * rule.threshold)
    win_ns = int(rule.baseline_s * 1e9)
    quiet_end = int(t[0] + win_ns) if quiet_until_ns is None else int(quiet_until_ns)
    quiet = (t >= quiet_end - win_ns) & (t < quiet_end)
    if not quiet.any():
        quiet = t <= t[0] + win_ns
    on, off = rule.threshold, rule.release_fraction * rule.threshold
    t_s = (t - t[0]) / 1e9
    b0 = np.median(filt[quiet], axis=0)
    after: tuple[NDArray[np.float64], float] | None = None
    if rule.bridge_presses and released_ns is not None:
        # offline: the last baseline_s of the stream, if the fingers are off the object by then,
        # give the baseline after the grasp; each press's baseline moves towards it
        last = t >= t[-1] - win_ns
        if t[last][0] >= int(released_ns) + int(rule.release_s * 1e9) and last.sum() >= max(2, 0.5 * rule.baseline_s * rate):
            b1 = np.median(filt[last], axis=0)
            # a cell pressed at the open command that still reads a contact's worth above its
            # before-grasp baseline at the end, having not fallen by one, carries the object
            # (left resting on the palm): not drift
            at_open = (t >= int(released_ns) - win_ns) & (t < int(released_ns))
            r_open = np.median(filt[at_open], axis=0) if at_open.any() else b0
            left_on = (r_open - b0 > on) & (b1 - b0 > on) & (r_open - b1 <= on)
            after = (np.where(left_on, np.nan, b1), float(np.mean(t_s[last])))
    baseline, pressed = _follow(t_s, filt, b0, on, off, rule.drift_rate_per_s, after)
    min_len = int(math.ceil(rule.min_duration_s * rate - 1e-9))
    contact = drop_short_runs(filt - baseline > on, min_len)
    touching = drop_short_runs((pressed.sum(axis=1) >= max(1, rule.min_sensors))[:, None], min_len)[:, 0]
    constant = np.all(p == p[:1], axis=0)
    return ContactDetection(contact, touching, filt, baseline, spikes.sum(axis=0).astype(np.int64), constant)
