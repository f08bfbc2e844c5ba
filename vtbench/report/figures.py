"""Fig.-5 style plots: displacement along the wrist axes over time for the ground truth and
each estimator, and the orientation error about each axis, grasp phases shaded and the first
contact marked. PNG and PDF, sized for a paper column pair. Every estimator of the trial's
per-frame errors is drawn, in registry order, with its registered label and style (the paper's
colours: GT light blue, tactile red, vision dark blue, fusion green)."""

from __future__ import annotations

from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from vtbench.evaluation import registry
from vtbench.io import atomic
from vtbench.report.tables import EvaluatedTrial

GT_STYLE = dict(color="#7ec8e3", lw=2.4, label="GT")
PHASE_COLOURS = {"pre-grasp": "#ffffff", "grasp": "#f2f2f2", "release": "#e6f0e6"}


def _savefig(fig: Any, ext: str, path: Path, dpi: int = 200) -> None:
    fig.savefig(path, dpi=dpi, format=ext)


def style(name: str) -> dict[str, Any]:
    """Line style and legend label of estimator ``name``."""
    est = registry.get(name)
    return {**est.style, "label": est.label}


def fig5(et: EvaluatedTrial, out_dir: Path, run: int = 0) -> list[Path]:
    """Write ``fig5_<trial>.png`` and ``.pdf`` for one evaluated trial; returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    trial = et.trial
    gt = et.ctx.groundtruth
    store = et.ctx.store
    estimators = registry.ordered(et.errors["estimator"].unique())
    t0 = trial.frame_t_ns[0]
    tsec = lambda t: (np.asarray(t) - t0) / 1e9  # noqa: E731
    ok = gt.ok
    origin = gt.T_wrist_object[ok][0, :3, 3] if ok.any() else np.zeros(3)
    t_contact = et.metrics.get("first_contact_ns")
    t_open = et.metrics.get("open_command_ns")
    t_end = tsec(trial.frame_t_ns[-1])

    fig, axes = plt.subplots(2, 3, figsize=(10.5, 5.2), sharex=True, constrained_layout=True)
    for ax in axes.ravel():
        edges = [0.0, tsec(t_contact) if t_contact else t_end, tsec(t_open) if t_open else t_end, t_end]
        for (a, b), ph in zip(zip(edges[:-1], edges[1:]), PHASE_COLOURS):
            if b > a:
                ax.axvspan(a, b, color=PHASE_COLOURS[ph], zorder=0, lw=0)
        if t_contact:
            ax.axvline(tsec(t_contact), color="k", lw=0.8, ls=":", zorder=1)
        ax.grid(alpha=0.3, lw=0.5)

    # displacement (cm) relative to the first ground-truth position
    for k, axis in enumerate("xyz"):
        ax = axes[0, k]
        gtp = np.where(ok, gt.T_wrist_object[:, k, 3] - origin[k], np.nan) * 100
        ax.plot(tsec(gt.frame_t_ns), gtp, **GT_STYLE, zorder=2)
        for est in estimators:
            if not store.has_track(est, run):
                continue
            tr = store.load_track(est, run)
            y = np.where(tr.valid, tr.T_wrist_object[:, k, 3] - origin[k], np.nan) * 100
            ax.plot(tsec(tr.t_ns), y, **style(est), zorder=3)
        ax.set_title(f"displacement {axis} (wrist frame)", fontsize=9)
        ax.set_ylabel("cm", fontsize=8)

    # orientation error (deg) about each wrist axis, at the ground-truth frames
    df = et.errors[(et.errors["reference"] == "gt") & (et.errors["run"] == run)]
    for k, (col, axis) in enumerate(zip(("rx_rad", "ry_rad", "rz_rad"), "xyz")):
        ax = axes[1, k]
        ax.axhline(0, color=GT_STYLE["color"], lw=2.0, zorder=2)
        for est in estimators:
            sub = df[df["estimator"] == est]
            if len(sub) == 0:
                continue
            ax.plot(tsec(sub["t_ns"].to_numpy()), np.degrees(sub[col].to_numpy(float)), **style(est), zorder=3)
        ax.set_title(f"orientation error about {axis}", fontsize=9)
        ax.set_ylabel("deg", fontsize=8)
        ax.set_xlabel("time (s)", fontsize=8)
    for ax in axes.ravel():
        ax.tick_params(labelsize=7)
    handles, labels = axes[0, 0].get_legend_handles_labels()

    handles += [Patch(color=PHASE_COLOURS["grasp"], label="grasp phase"),
                Patch(color=PHASE_COLOURS["release"], label="release phase"),
                Line2D([], [], color="k", ls=":", lw=0.8, label="first contact")]
    fig.legend(handles=handles, loc="outside lower center", ncol=8, fontsize=7, frameon=False)
    fig.suptitle(f"{trial.meta.object.name} / {trial.trial_id}: estimates vs AprilTag ground truth (run {run})",
                 fontsize=10)
    paths = save_figure(fig, out_dir, f"fig5_{trial.trial_id}", dpi=200)
    plt.close(fig)
    return paths


def save_figure(fig: Any, out_dir: Path, stem: str, dpi: int) -> list[Path]:
    """Write ``out_dir/stem.png`` and ``.pdf`` of a matplotlib figure atomically; returns the
    two paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for ext in ("png", "pdf"):
        p = out_dir / f"{stem}.{ext}"
        atomic.write_with(p, partial(_savefig, fig, ext, dpi=dpi))
        paths.append(p)
    return paths
