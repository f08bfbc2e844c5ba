"""Benchmarks of the hand model: batched sensor kinematics (the simulator and the tactile
filter call it at 40 Hz for thousands of states) and FCL box placement."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from vtbench.hand import HandState, ReflexHand


def bench_hand(n_states: int = 5000, repeats: int = 5, seed: int = 0) -> dict[str, Any]:
    """Figures: states/s of ``sensors_batch`` and ``collision_boxes_batch`` for ``n_states``
    random states (best of ``repeats``), and ms per single ``sensors`` and ``collision_objects``."""
    hand = ReflexHand()
    rng = np.random.default_rng(seed)
    pre = rng.uniform(0, 1.75, n_states)
    prox = rng.uniform(0, np.pi, (n_states, 3))
    dist = rng.uniform(0, np.pi, (n_states, 3))

    def best(fn, k: int = repeats) -> float:
        ts = []
        for _ in range(k):
            t0 = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t0)
        return min(ts)

    t_batch = best(lambda: hand.sensors_batch(pre, prox, dist))
    t_boxes = best(lambda: hand.collision_boxes_batch(pre, prox, dist))
    st = HandState(float(pre[0]), prox[0], dist[0])
    t_single = best(lambda: [hand.sensors(st) for _ in range(100)]) / 100
    t_fcl = best(lambda: [hand.collision_objects(st) for _ in range(20)]) / 20
    return {
        "n_states": n_states,
        "sensors_batch_states_per_s": n_states / t_batch,
        "sensors_batch_ms": 1e3 * t_batch,
        "collision_boxes_batch_states_per_s": n_states / t_boxes,
        "sensors_single_ms": 1e3 * t_single,
        "collision_objects_ms": 1e3 * t_fcl,
    }
