"""Benchmark of the tactile particle filter: steps per second per signed-distance backend.

The scene: the ReFlex hand (38 sensors) closed on a 0.06 x 0.158 x 0.21 m box (the cracker
box stand-in) between the thumb and fingers 1, 2, six links in contact; particles around
the true pose. One filter step = system model + eqs. 2-5 (+ collision penalty) + estimate +
resampling. Each cell reports wall-clock steps/s (``steps_per_s``, the headline figure) and
CPU-time steps/s of this process (``cpu_steps_per_s``, ``time.process_time``: what one core
delivers, less sensitive to other processes on a shared machine; run with
``OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1`` so that it is one thread). Ratios count.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from vtbench import pose
from vtbench.hand.reflex import ReflexHand
from vtbench.io.trial import HandStream
from vtbench.objects import get_object
from vtbench.sim import load_scenario, plan_trial
from vtbench.tactile.contacts import extract_contacts
from vtbench.tactile.estimator import HandGeometry, run_tactile
from vtbench.tactile.filter import ParticleFilter, sample_generator
from vtbench.tactile.measurement import Measurement, MeasurementModel
from vtbench.tactile.params import TactileParams
from vtbench.tactile.sdf import GridSDF, Open3dSDF, SignedDistance, make_fcl_convex, make_sdf

#: the grid's distances through the generic path (lookup, then assembly; what the grid did before
#: the fused kernel): the baseline of the grid rows in the same run
GENERIC_GRID = "grid-generic"


class GenericPath(SignedDistance):
    """A signed distance seen only through the generic interface (not a ``GridSDF``), so that
    the measurement model takes the separate lookup and assembly instead of the fused pass."""

    def __init__(self, sdf: SignedDistance) -> None:
        self.sdf = sdf
        self.name = f"{sdf.name}-generic"

    def signed_distance(self, points):
        return self.sdf.signed_distance(points)

    def surface_normal(self, points):
        return self.sdf.surface_normal(points)

    def particle_query(self, R, t, points, normal_cols=slice(0, 0)):
        return self.sdf.particle_query(R, t, points, normal_cols)


def _scene() -> dict[str, Any]:
    import trimesh

    hand = ReflexHand()
    mesh = trimesh.creation.box([0.06, 0.158, 0.21])
    g = HandGeometry(hand, [0.0], np.full((1, 3), np.pi / 2), np.zeros((1, 3)))
    T_true = pose.make(np.eye(3), [0.015, 0.0, 0.169])
    pos, nrm = g.positions[0], g.normals[0]
    d = Open3dSDF(mesh).signed_distance(pose.apply(pose.invert(T_true), pos))
    flags = np.abs(d) < 0.001
    pressure = np.where(flags, 60.0, 0.0)
    c = extract_contacts(pos, nrm, g.link, pressure, flags)
    return {"mesh": mesh, "T_true": T_true, "boxes": g.boxes(0), "measurement": Measurement(pos[~flags], c, g.boxes(0), pos[flags]),
            "n_contacts": len(c), "n_sensors": len(pos)}


def bench_tactile(
    particles: tuple[int, ...] = (100, 1000, 10000),
    backends: tuple[str, ...] = ("grid", GENERIC_GRID, "open3d", "fcl"),
    *,
    collision: str = "sdf",
    steps: int = 30,
    max_seconds: float = 2.0,
    seed: int = 0,
) -> dict[str, Any]:
    """Filter steps/s for each backend and particle count (one process run), the ratio to the
    ``fcl`` backend, and the collision variants at N=1000 with the fastest backend.
    Each cell runs up to ``steps`` steps or ``max_seconds`` (at least one step).

    Returns ``rows`` (dicts: backend, n_particles, collision, steps_per_s (wall),
    cpu_steps_per_s, wall_ms_per_step, cpu_ms_per_step, steps, ratio_to_fcl, cpu_ratio_to_fcl),
    ``collision_variants`` (same fields), ``build_s``, ``scene``, ``fastest_at_1000`` and the flat
    figures ``pf.<backend>.<N>`` (wall steps/s), ``pf.<backend>.<N>.cpu`` (CPU steps/s),
    ``pf.<backend>.<N>.ratio_to_fcl``."""
    sc = _scene()
    convex = make_fcl_convex(sc["mesh"])
    sdfs = {}
    build_s = {}
    for b in backends:
        if b == GENERIC_GRID:
            continue
        t0 = time.perf_counter()
        sdfs[b] = make_sdf(b, sc["mesh"], cache=False)
        build_s[b] = time.perf_counter() - t0
    if GENERIC_GRID in backends:
        sdfs[GENERIC_GRID] = GenericPath(sdfs.get("grid") or make_sdf("grid", sc["mesh"], cache=False))

    def run(backend: str, n: int, coll: str) -> dict[str, Any]:
        p = TactileParams(n_particles=n, sdf_backend="grid" if backend == GENERIC_GRID else backend, collision=coll)
        pf = ParticleFilter(MeasurementModel(sdfs[backend], p, convex), p, np.random.default_rng(seed))
        pf.initialise(sc["T_true"])
        if backend != "fcl" or n <= 1000:
            pf.step(sc["measurement"], rng=sample_generator(seed, 0))  # warm-up (skipped where one step takes seconds)
        k, t0, c0 = 0, time.perf_counter(), time.process_time()
        while k < steps and (k == 0 or time.perf_counter() - t0 < max_seconds):
            pf.step(sc["measurement"], rng=sample_generator(seed, k + 1))  # as the estimator steps
            k += 1
        wall, cpu = time.perf_counter() - t0, max(time.process_time() - c0, 1e-9)
        return {"backend": backend, "n_particles": n, "collision": coll, "steps_per_s": k / wall,
                "cpu_steps_per_s": k / cpu, "wall_ms_per_step": 1e3 * wall / k, "cpu_ms_per_step": 1e3 * cpu / k,
                "steps": k}

    rows = [run(b, n, collision) for n in particles for b in backends]
    for r in rows:
        ref = next((q for q in rows if q["backend"] == "fcl" and q["n_particles"] == r["n_particles"]), None)
        r["ratio_to_fcl"] = r["steps_per_s"] / ref["steps_per_s"] if ref else float("nan")
        r["cpu_ratio_to_fcl"] = r["cpu_steps_per_s"] / ref["cpu_steps_per_s"] if ref else float("nan")
    at_1000 = [r for r in rows if r["n_particles"] == 1000 and r["backend"] != GENERIC_GRID] or rows  # (quick runs have no N = 1000 row)
    fastest = max(at_1000, key=lambda r: r["steps_per_s"])["backend"]
    variants = [run(fastest, 1000, c) for c in ("off", "sdf", "fcl")]
    if "fcl" in backends:
        variants.append(run("fcl", 1000, "fcl"))
    # a fixed reference op (CPU ms) to compare the machine's state between runs: scipy's
    # trilinear map_coordinates at 38k uniform random points of the box's grid
    from scipy.ndimage import map_coordinates

    g = sdfs.get("grid") or make_sdf("grid", sc["mesh"], cache=False)
    if not isinstance(g, GridSDF):
        raise TypeError(f"the grid backend gave a {type(g).__name__}")
    coords = np.random.default_rng(seed).uniform(0, 1, (3, 38_000)) * (np.array(g.values.shape)[:, None] - 1)
    c0 = time.process_time()
    for _ in range(5):
        map_coordinates(g.values, coords, order=1)
    ref_op_ms = 1e3 * (time.process_time() - c0) / 5
    flat: dict[str, float] = {}
    for r in rows:
        key = f"pf.{r['backend']}.{r['n_particles']}"
        flat[key] = float(r["steps_per_s"])
        flat[f"{key}.cpu"] = float(r["cpu_steps_per_s"])
        flat[f"{key}.ratio_to_fcl"] = float(r["ratio_to_fcl"])
    return {
        "scene": f"box 0.06x0.158x0.21 m, {sc['n_sensors']} sensors, {sc['n_contacts']} contacts, {len(sc['boxes'])} link boxes",
        "build_s": build_s,
        "rows": rows,
        "collision_variants": variants,
        "fastest_at_1000": fastest,
        "reference_op_cpu_ms": ref_op_ms,
        **flat,
    }


if __name__ == "__main__":  # pragma: no cover
    import json

    print(json.dumps(bench_tactile(), indent=1))


def sim_accuracy(
    runs: tuple[tuple[str, int], ...] = (("cracker_box", 0), ("chips_can", 1), ("cracker_box", 2)),
    *,
    scenario: str = "side-grasp",
    n_particles: int = 500,
    prior_error_m: float = 0.02,
    prior_error_deg: float = 3.0,
    seed: int = 0,
    params: dict[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """Accuracy on synthetic grasps (the simulator's plan: hand stream and truth, no images).

    The prior is the true ``T_wrist_object`` at the first contact sample moved by
    ``prior_error_m`` in a random direction and ``prior_error_deg`` about a random axis (a
    stand-in for the vision estimate). Returns, per run, the mean absolute error per wrist axis
    while in contact (cm, deg) of the tactile estimate and of the prior held fixed."""
    from types import SimpleNamespace

    out = []
    for obj_name, trial_seed in runs:
        obj = get_object(obj_name)
        plan = plan_trial(load_scenario(scenario), obj, trial_seed, obj_name)
        hs = HandStream(plan.hand_t_ns, plan.hand_preshape, plan.hand_proximal, plan.hand_distal, plan.pressure,
                        plan.contact)
        ev: dict[str, int] = {}
        for t, name in plan.events:
            ev.setdefault(name, int(t))
        trial = SimpleNamespace(hand=hs, event_t_ns=lambda n, ev=ev: ev.get(n))
        first = int(np.flatnonzero(plan.contact.any(axis=1))[0])
        rng = np.random.default_rng(100 + trial_seed)
        d = rng.normal(size=3)
        w = rng.normal(size=3)
        delta = np.r_[d * prior_error_m / np.linalg.norm(d), w * np.radians(prior_error_deg) / np.linalg.norm(w)]
        prior = pose.boxplus(plan.hand_T_wrist_object[first], delta)
        t0 = time.perf_counter()
        p = TactileParams.from_dict({"n_particles": n_particles, **(params or {})})
        tr = run_tactile(trial, obj, prior=prior, params=p, seed=seed)
        run_s = time.perf_counter() - t0
        inc = tr.valid & np.array([m == "contact" for m in tr.mode])
        gt = plan.hand_T_wrist_object[inc]
        e = np.abs(pose.boxminus(tr.T_wrist_object[inc], gt))
        ep = np.abs(pose.boxminus(np.repeat(prior[None], len(gt), 0), gt))
        out.append({
            "object": obj_name, "trial_seed": trial_seed, "samples_in_contact": int(inc.sum()),
            "tactile_cm": (e[:, :3].mean(0) * 100).round(2).tolist(),
            "prior_cm": (ep[:, :3].mean(0) * 100).round(2).tolist(),
            "tactile_deg": np.degrees(e[:, 3:].mean(0)).round(2).tolist(),
            "prior_deg": np.degrees(ep[:, 3:].mean(0)).round(2).tolist(),
            "mean_contacts": float(np.mean(tr.extra["n_contacts"][inc])),
            "steps_per_s": float(tr.valid.sum() / run_s),
        })
    return out


def seed_spread(
    obj_name: str = "cracker_box",
    *,
    scenario: str = "side-grasp",
    trial_seed: int = 0,
    duration_s: float | None = None,
    overrides: tuple[str, ...] = (),
    model_dir: str | None = None,
    filter_seeds: tuple[int, ...] = (0, 1, 2),
    prior_seeds: tuple[int, ...] = (0, 1),
    prior_error_m: float = 0.0071,
    prior_error_deg: float = 1.9,
    params: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Seed-to-seed spread of the tactile error on one synthetic grasp (no images).

    The scenario is planned (``plan_trial``); the filter sees what the evaluation gives it: the
    robust contacts of the grasp and the pressures from each sensor's baseline
    (``vtbench.hand.events``), up to the open command. The prior is the true ``T_wrist_object``
    at the first contact moved by ``prior_error_m`` in a random direction and
    ``prior_error_deg`` about a random axis (one direction per prior seed; the defaults are the
    bench trial's vision error). Returns the per-run mean position error over the contact
    samples (cm) and the mean, standard error and standard deviation over all
    ``len(filter_seeds) * len(prior_seeds)`` runs (``docs/tactile.md``, *Correlated measurement
    errors*)."""
    from dataclasses import replace

    from vtbench.hand.contact import ContactRule
    from vtbench.hand.events import MotionRule, grasp_contacts, grasp_events
    from vtbench.io.trial import Event
    from vtbench.sim.scenario import with_duration

    sc = load_scenario(scenario, list(overrides))
    if duration_s is not None:
        sc = with_duration(sc, duration_s)
    obj = get_object(obj_name, model_dir=model_dir)
    plan = plan_trial(sc, obj, trial_seed, obj_name)
    hs = HandStream(plan.hand_t_ns, plan.hand_preshape, plan.hand_proximal, plan.hand_distal, plan.pressure,
                    plan.contact)
    ev, det = grasp_events(hs, [Event(int(t), n) for t, n in plan.events], ContactRule(), MotionRule())
    hand = replace(hs, contact=grasp_contacts(hs.t_ns, det, ev), pressure=det.filtered - det.baseline)
    first = int(np.flatnonzero(hand.contact.any(axis=1))[0])
    p = TactileParams.from_dict(params or {})
    runs = []
    for ps in prior_seeds:
        rng = np.random.default_rng(100 + ps)
        d, w = rng.normal(size=3), rng.normal(size=3)
        delta = np.r_[d * prior_error_m / np.linalg.norm(d), w * np.radians(prior_error_deg) / np.linalg.norm(w)]
        prior = pose.boxplus(plan.hand_T_wrist_object[first], delta)
        for s in filter_seeds:
            tr = run_tactile(None, obj, prior=prior, params=p, seed=s, hand=hand, stop_t_ns=ev.open_command_ns)
            inc = tr.valid & np.array([m == "contact" for m in tr.mode])
            err = np.linalg.norm(tr.T_wrist_object[inc][:, :3, 3] - plan.hand_T_wrist_object[inc][:, :3, 3], axis=1)
            runs.append({"prior_seed": ps, "seed": s, "pos_cm": float(err.mean() * 100)})
    v = np.array([r["pos_cm"] for r in runs])
    sd = float(v.std(ddof=1)) if len(v) > 1 else float("nan")
    return {"object": obj_name, "trial_seed": trial_seed, "runs": runs, "mean_cm": float(v.mean()),
            "se_cm": float(sd / np.sqrt(len(v))), "sd_cm": sd}
