"""Parameter sweeps: evaluate a grid of settings over a dataset and tabulate error against cost.

``--param tactile.n_particles=100,300,1000 --param fusion.stale_timeout_s=0.2,0.5`` spans the
Cartesian product of the listed values. Each (setting, trial) pair is one task; tasks only read
the trials (ground truth is made first, once), so settings never overwrite each other's results.
The error table is deterministic (seeds derive from trial and run); run times go to their own
table because they vary from run to run.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vtbench.config import parse_override
from vtbench.errors import VtbenchError
from vtbench.evaluation import errors as err
from vtbench.evaluation import registry
from vtbench.evaluation.config import EvalConfig, load_config
from vtbench.evaluation.distributed import map_tasks
from vtbench.evaluation.pipeline import compute_trial, ensure_groundtruth
from vtbench.io import atomic
from vtbench.io.trial import check_frames_readable, load_trial

MAX_SETTINGS = 10_000  # settings of one sweep: each is validated (and held) up front, then evaluated on every trial
SWEEP_COLUMNS = ["setting", "estimator", "pos_mean_cm", "pos_std_cm", "rot_mean_deg", "rot_std_deg", "n_frames",
                 "coverage"]


def parse_grid(params: list[str]) -> list[dict[str, Any]]:
    """``["a.b=1,2", "c.d=x"]`` -> the list of override dicts of the Cartesian product."""
    if not params:
        raise VtbenchError("give at least one --param section.key=v1,v2,...")
    axes: list[tuple[str, list[Any]]] = []
    given: dict[str, str] = {}
    for p in params:
        if "=" not in p:
            raise VtbenchError(f"--param {p!r} must look like section.key=v1,v2,...")
        key, values = p.split("=", 1)
        vals = [parse_override(f"{key}={v.strip()}")[1] for v in values.split(",") if v.strip()]
        if not vals:
            raise VtbenchError(f"--param {p!r} lists no values")
        if key.strip() in given:  # the later axis would replace the earlier one in every setting
            raise VtbenchError(f"--param {given[key.strip()]!r} and --param {p!r} sweep the same key; give its values"
                               " in one --param")
        for i, v in enumerate(vals):  # a setting twice would be evaluated and tabulated twice
            if any(v == w and isinstance(v, bool) == isinstance(w, bool) for w in vals[:i]):
                raise VtbenchError(f"--param {p!r} lists the value {v!r} twice; give each value once")
        given[key.strip()] = p
        axes.append((key.strip(), vals))
    n = 1
    for _, v in axes:
        n *= len(v)
    if n > MAX_SETTINGS:
        raise VtbenchError(f"--param: the grid has {n:,} settings ({' x '.join(str(len(v)) for _, v in axes)}), over"
                           f" {MAX_SETTINGS:,}; sweep fewer values (or split the grid into several sweeps)")
    return [dict(zip([k for k, _ in axes], combo)) for combo in itertools.product(*[v for _, v in axes])]


def setting_name(setting: dict[str, Any]) -> str:
    return ",".join(f"{k}={v}" for k, v in setting.items())


def _overrides(setting: dict[str, Any]) -> list[str]:
    def lit(v: Any) -> str:
        if isinstance(v, str):
            return f'"{v}"'
        if isinstance(v, bool):
            return "true" if v else "false"
        return repr(v) if not isinstance(v, list) else "[" + ", ".join(lit(x) for x in v) + "]"

    return [f"{k}={lit(v)}" for k, v in setting.items()]


@dataclass(frozen=True)
class SweepTask:
    setting: tuple[tuple[str, Any], ...]
    trial_dir: Path
    config_path: Path | None
    base_overrides: tuple[str, ...]
    estimators: tuple[str, ...]
    runs: int
    seed: int


def run_task(task: SweepTask) -> dict[str, Any]:
    """Evaluate one trial under one setting; returns per-frame errors and run time."""
    cfg = load_config(task.config_path, list(task.base_overrides) + _overrides(dict(task.setting)))
    t0 = time.perf_counter()
    ev = compute_trial(task.trial_dir, cfg=cfg, estimators=list(task.estimators), runs=task.runs, seed=task.seed)
    return {"frames": ev.frames, "seconds": time.perf_counter() - t0, "stage_seconds": ev.metrics["stage_seconds"],
            "duration_s": ev.metrics["duration_s"]}


def sweep(
    trial_dirs: list[Path],
    params: list[str],
    *,
    config_path: Path | None = None,
    overrides: list[str] | None = None,
    estimators: list[str],
    runs: int = 1,
    seed: int = 0,
    workers: int = 1,
    dask_address: str | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Returns (errors table, cost table): one row per setting and estimator."""
    grid = parse_grid(params)
    base = list(overrides or [])
    for o in base:  # a fixed override of a swept key would be replaced in every setting
        if o.split("=", 1)[0].strip() in grid[0]:
            raise VtbenchError(f"--set {o} fixes a key that --param sweeps ({o.split('=', 1)[0].strip()}); drop one of"
                               " them")
    cfgs: list[EvalConfig] = [load_config(config_path, base + _overrides(s)) for s in grid]  # validate all first
    for p in trial_dirs:
        ensure_groundtruth(check_frames_readable(load_trial(p), crc=True), cfgs[0])
    tasks = [SweepTask(tuple(s.items()), Path(p), config_path, tuple(base), tuple(estimators), runs, seed)
             for s in grid for p in trial_dirs]
    results: dict[SweepTask, dict[str, Any]] = {}
    for task, res in map_tasks(run_task, tasks, workers=workers, dask_address=dask_address):
        results[task] = res
    rows, cost = [], []
    for s in grid:
        name = setting_name(s)
        mine = [t for t in tasks if dict(t.setting) == s]
        frames = pd.concat([results[t]["frames"].assign(trial=str(t.trial_dir)) for t in mine], ignore_index=True)
        gt = frames[frames["reference"] == "gt"]
        for est in registry.ordered(gt["estimator"].unique()):
            sm = err.summarize(registry.get(est).in_window(gt[gt["estimator"] == est]))
            rows.append({"setting": name, **s, "estimator": est,
                         **{k: sm[k] for k in SWEEP_COLUMNS[2:]}})
        secs = sum(results[t]["seconds"] for t in mine)
        dur = sum(results[t]["duration_s"] for t in mine)
        stages: dict[str, float] = {}
        for t in mine:
            for k, v in results[t]["stage_seconds"].items():
                stages[k] = stages.get(k, 0.0) + v
        cost.append({"setting": name, **s, "seconds_per_trial_run": secs / len(mine) / runs,
                     "realtime_factor": secs / runs / dur if dur > 0 else np.nan,
                     **{f"{k}_s": v / len(mine) / runs for k, v in stages.items()}})
    return pd.DataFrame(rows), pd.DataFrame(cost)


def plot_error_vs_cost(table: pd.DataFrame, cost: pd.DataFrame, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = table.merge(cost[["setting", "seconds_per_trial_run"]], on="setting")
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for est, g in m.groupby("estimator"):
        for ax, col, lab in ((axes[0], "pos_mean_cm", "position error (cm)"), (axes[1], "rot_mean_deg",
                                                                                 "orientation error (deg)")):
            ax.plot(g["seconds_per_trial_run"], g[col], "o-", label=est)
            for _, r in g.iterrows():
                ax.annotate(r["setting"], (r["seconds_per_trial_run"], r[col]), fontsize=6, alpha=0.7)
            ax.set_xlabel("evaluation time per trial and run (s)")
            ax.set_ylabel(lab)
            ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    atomic.write_with(out, lambda tmp: fig.savefig(tmp, dpi=150, format=out.suffix.lstrip(".") or "png"))
    plt.close(fig)



