"""The prediction input ``U_t`` of eq. 7: the average motion of the fingers in contact.

Per hand sample, each finger with sensors in contact at this sample and the previous one gives
one point, the centroid of those sensors (so a finger counts once, however many of its pads
touch: "the average movement of the fingers", not of the sensors). Between the two samples:

- ``dt`` (eq. 7's translation ``dt_t``): the mean displacement of the finger points;
- ``dR`` (eq. 7's rotation ``dq_t``): the rotation that best maps the finger points at the
  previous sample onto the current ones about their centroid (Kabsch, via
  ``scipy.spatial.transform.Rotation.align_vectors``). Two fingers fix it up to the rotation
  about the line between them (the smallest rotation turning one segment into the other is
  taken); one finger gives no rotation.

``FingerMotion.dT`` is the rigid motion ``p -> dR (p - c) + c + dt`` of the finger points
(``c`` their centroid at the previous sample), in the wrist frame.
"""

from __future__ import annotations

import warnings

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from vtbench.fusion.ekf import FingerMotion
from vtbench.io.trial import N_FINGER_SENSORS, N_FINGERS, HandStream


def finger_points(positions: NDArray[np.float64], contact: NDArray[np.bool_]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Per-finger contact centroids at consecutive samples, over the sensors of each finger in
    contact at both. ``positions`` (N, 38, 3) wrist frame, ``contact`` (N, 38). Returns
    ``prev`` (N, 3, 3), ``cur`` (N, 3, 3) (finger points at k-1 and k, NaN where unused) and
    ``used`` (N, 3); row 0 has no previous sample (nothing used)."""
    n = len(positions)
    prev = np.full((n, N_FINGERS, 3), np.nan)
    cur = np.full((n, N_FINGERS, 3), np.nan)
    used = np.zeros((n, N_FINGERS), bool)
    if n < 2:
        return prev, cur, used
    both = contact[1:] & contact[:-1]  # (N-1, 38)
    for f in range(N_FINGERS):
        s = slice(f * N_FINGER_SENSORS, (f + 1) * N_FINGER_SENSORS)
        m = both[:, s]  # (N-1, 9)
        cnt = m.sum(axis=1)
        has = cnt > 0
        w = m[has][..., None] / cnt[has, None, None]
        prev[1:, f][has] = (positions[:-1, s][has] * w).sum(axis=1)
        cur[1:, f][has] = (positions[1:, s][has] * w).sum(axis=1)
        used[1:, f] = has
    return prev, cur, used


def rigid_motion(prev: NDArray[np.float64], cur: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The motion of M >= 1 points ``prev`` (M, 3) -> ``cur`` (M, 3), each point weighted once:
    ``(dR (3, 3), dt (3,) mean displacement, c (3,) centroid of prev)``."""
    c0 = prev.mean(axis=0)
    c1 = cur.mean(axis=0)
    dR = np.eye(3)
    if len(prev) >= 2:
        a = cur - c1
        b = prev - c0
        keep = np.linalg.norm(b, axis=1) > 1e-9
        if keep.sum() >= 1:
            with warnings.catch_warnings():  # two points: the rotation about their line is free
                warnings.simplefilter("ignore", UserWarning)
                if len(prev) == 2:
                    r, _ = Rotation.align_vectors(a[:1], b[:1])
                else:
                    r, _ = Rotation.align_vectors(a[keep], b[keep])
            dR = r.as_matrix()
    return dR, c1 - c0, c0


def motion_from_points(t_ns: NDArray[np.int64], prev: NDArray[np.float64], cur: NDArray[np.float64],
                       used: NDArray[np.bool_]) -> FingerMotion:
    """``U_t`` per sample from per-finger points (see :func:`finger_points`)."""
    n = len(t_ns)
    dT = np.repeat(np.eye(4)[None], n, axis=0)
    dt = np.zeros((n, 3))
    for k in np.flatnonzero(used.any(axis=1)):
        u = used[k]
        dR, d, c0 = rigid_motion(prev[k][u], cur[k][u])
        dT[k, :3, :3] = dR
        dT[k, :3, 3] = c0 + d - dR @ c0
        dt[k] = d
    return FingerMotion(t_ns=np.asarray(t_ns, np.int64).copy(), dT=dT, dt=dt)


def finger_motion(hand_stream: HandStream, hand=None) -> FingerMotion:  # hand: ReflexHand
    """``U_t`` per hand sample of a hand stream: the rigid motion of the fingers in contact
    (eq. 7), averaged per finger."""
    from vtbench.hand.reflex import ReflexHand

    hand = hand or ReflexHand()
    pos, _ = hand.sensors_batch(hand_stream.preshape, hand_stream.proximal, hand_stream.distal)
    prev, cur, used = finger_points(pos, np.asarray(hand_stream.contact, bool))
    return motion_from_points(hand_stream.t_ns, prev, cur, used)
