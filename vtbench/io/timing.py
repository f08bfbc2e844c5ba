"""Stream timing diagnostics: gaps in a stream and how much of the camera the hand covers.

A recording made elsewhere drops samples (a USB hiccup on the hand, frames the camera driver
discarded) and may start its hand clock late. None of it is invalid — the estimators predict
across a gap, the phases come from the streams as they are — but the user should hear of it,
once per trial, before reading a table: ``vtbench info`` and ``vtbench eval`` print these lines
and ``metrics.json`` keeps them under ``warnings``. The rule (``docs/trial-format.md``):

- a **gap** is an interval between successive samples longer than ``gap_factor`` (5) times the
  stream's median interval (its nominal period, read off the data: no rate is assumed);
- the hand **covers** the camera from its first to its last sample; under ``min_coverage``
  (90 %) of the camera's time range is reported with both ranges (a clock offset, or a hand
  log that started late or stopped early; its gaps are the line above).

Settings that act on a number of samples or frames (a filter's window, a search every so many
frames) are given in seconds and turned into that number where they are applied, with the
stream's own median interval (:func:`median_interval_s`, :func:`samples_in`; the rule is in
``docs/conventions.md``), so they mean the same at 10 or 100 Hz, 15 or 60 fps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

GAP_FACTOR = 5.0
MIN_COVERAGE = 0.9


@dataclass(frozen=True)
class Gaps:
    """Gaps of one stream: start times (t_ns of the sample before each gap) and lengths."""

    period_ns: float  # the median interval between samples
    start_ns: NDArray[np.int64]  # (G,)
    length_ns: NDArray[np.int64]  # (G,)

    def __len__(self) -> int:
        return len(self.start_ns)

    @property
    def total_ns(self) -> int:
        return int(self.length_ns.sum())


def stream_gaps(t_ns: NDArray[np.int64], gap_factor: float = GAP_FACTOR) -> Gaps:
    """The intervals of the increasing times ``t_ns`` (N,) longer than ``gap_factor`` times
    their median. Fewer than 3 samples: no period, no gaps."""
    t = np.asarray(t_ns, np.int64)
    if len(t) < 3:
        return Gaps(float("nan"), np.zeros(0, np.int64), np.zeros(0, np.int64))
    dt = np.diff(t)
    period = float(np.median(dt))
    big = np.flatnonzero(dt > gap_factor * period)
    return Gaps(period, t[big], dt[big])


def median_interval_s(t_ns: NDArray[np.int64], default_s: float) -> float:
    """The median interval [s] between successive times ``t_ns`` (N,) [ns]: the stream's nominal
    period read off the data (no rate is assumed). ``default_s`` when there are fewer than 2
    samples or the median is not a positive interval."""
    t = np.asarray(t_ns, np.int64)
    if len(t) < 2:
        return float(default_s)
    dt = float(np.median(np.diff(t))) / 1e9
    return dt if math.isfinite(dt) and dt > 0 else float(default_s)


TIE_SLACK = 0.01  # samples: a count within this of a half rounds up


def samples_in(duration_s: float, interval_s: float) -> int:
    """The whole number of samples of period ``interval_s`` [s] nearest to ``duration_s`` [s]:
    how a setting in seconds becomes the count it acts on. Halves round up, and so does a count
    within ``TIE_SLACK`` (1 %) of a sample below a half, so that a tie (0.5 s at 15 fps is 7.5
    frames) does not go either way with the jitter of a measured median interval. 0 s is 0."""
    if duration_s <= 0:
        return 0
    return int(math.floor(duration_s / interval_s + 0.5 + TIE_SLACK))


def _describe(name: str, gaps: Gaps, t0_ns: int) -> str:
    k = int(np.argmax(gaps.length_ns))
    return (f"{name}: {len(gaps)} gap(s) longer than {GAP_FACTOR:g} x its {gaps.period_ns / 1e6:.3g} ms period,"
            f" {gaps.total_ns / 1e9:.3g} s in all; the longest {gaps.length_ns[k] / 1e9:.3g} s from"
            f" t = {(gaps.start_ns[k] - t0_ns) / 1e9:.3f} s (after the first frame)")


def timing_warnings(frame_t_ns: NDArray[np.int64], hand_t_ns: NDArray[np.int64], *,
                    camera: str = "camera/timestamps.csv", hand: str = "hand/hand.csv",
                    gap_factor: float = GAP_FACTOR, min_coverage: float = MIN_COVERAGE) -> list[str]:
    """One line per timing problem of a trial's camera times (F,) and hand times (N,):
    gaps of either stream, and a hand stream covering less than ``min_coverage`` of the
    camera's time range. Both streams on one nanosecond clock (``check_same_clock``)."""
    f = np.asarray(frame_t_ns, np.int64)
    h = np.asarray(hand_t_ns, np.int64)
    if len(f) == 0:
        return []
    t0 = int(f[0])
    out = []
    for name, t in ((camera, f), (hand, h)):
        g = stream_gaps(t, gap_factor)
        if len(g):
            out.append(_describe(name, g, t0))
    c0, c1 = int(f[0]), int(f[-1])
    if not len(h):
        out.append(f"{hand}: no hand samples (the file holds its header only): there is no touch, so the tactile"
                   " estimator does not run and the fusions are vision alone (a hand log that was not recorded or"
                   " not exported?)")
    elif c1 > c0:
        covered = max(min(int(h[-1]), c1) - max(int(h[0]), c0), 0) / (c1 - c0)
        if covered < min_coverage:
            out.append(f"{hand}: the hand samples cover {100 * covered:.0f} % of the camera's time range"
                       f" (hand {(h[0] - t0) / 1e9:.3f}..{(h[-1] - t0) / 1e9:.3f} s, camera 0..{(c1 - t0) / 1e9:.3f} s"
                       f" after the first frame); touch and the grasp events exist only where both do"
                       f" (a clock offset between the two, or a hand log that started late or stopped early?)")
    return out
