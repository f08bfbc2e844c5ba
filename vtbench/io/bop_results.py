"""vtbench's own estimators as BOP challenge result files, next to a BOP export of the trials.

The BOP toolkit's results format (``docs/bop_challenge_2019.md`` of the toolkit; its
``inout.load_bop_results`` / ``save_bop_results``): one CSV per method and dataset, named
``METHOD_DATASET-SPLIT.csv`` (none of the three may contain ``_``; the toolkit splits the name on
``_`` and ``-``), header ``scene_id,im_id,obj_id,score,R,t,time`` and one pose estimate per line:
``R`` the 3x3 model-to-camera rotation row-major as 9 space-separated values, ``t`` the
translation in **millimetres** as 3 space-separated values (camera frame, OpenCV axes), ``score`` a
confidence (any range), ``time`` the wall time in seconds the method took for the image, the same
for every estimate of an image, ``-1`` if not available.

:func:`write_estimator_results` writes ``<export>/results/<estimator>-run<k>_<dataset>-<split>.csv``
for every stored run of every estimator (``derived/estimates/<estimator>/run_<k>.csv``) of the
exported trials. For each exported image the pose is the estimate in force at the frame time
(the last valid one not older than ``max_age_s``, as ``vtbench eval`` scores it), taken to the
camera frame with the frame's ground-truth hand pose, ``T_cam_object = T_cam_wrist @
T_wrist_object`` (the inverse of what ``vtbench import bop`` does, so the round trip is exact);
images without an estimate or without a hand pose get no line (BOP counts them as misses).
``score`` is the track's confidence (1 where it has none). ``time`` is ``-1``: vtbench's estimators
are sequence trackers and are not timed per image (``metrics.json`` has their total time).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vtbench.errors import VtbenchError
from vtbench.estimates import EstimateTrack
from vtbench.groundtruth.io import load_groundtruth
from vtbench.io import atomic
from vtbench.io.bop import RESULTS_HEADER, load_mapping
from vtbench.io.trial import load_trial, read_json
from vtbench.io.tum import stored_runs

RESULTS_DIR = "results"
_BOP_NAME = re.compile(r"^[A-Za-z0-9]+$")  # no "_" (name separator) nor "-" (dataset-split separator)


def bop_method_name(estimator: str, run: int) -> str:
    """``fusion-adaptive``, 0 -> ``fusion-adaptive-run0``: a BOP method name (no ``_``)."""
    return f"{re.sub(r'[^A-Za-z0-9-]', '-', estimator)}-run{int(run)}"


def check_dataset_name(name: str) -> str:
    if not _BOP_NAME.match(name):
        raise VtbenchError(f"BOP dataset name {name!r} must be letters and digits only (the BOP toolkit splits "
                           "result file names on '_' and '-'); name the --out folder like 'vtb' or pass --bop-name")
    return name


def _fmt(x: np.ndarray) -> str:
    return " ".join(f"{float(v):.12g}" for v in np.ravel(x))


def results_lines(rows: list[tuple[int, int, int, float, np.ndarray, float]]) -> str:
    """CSV text of ``(scene_id, im_id, obj_id, score, T_cam_object (4x4, metres), time_s)`` rows."""
    lines = [",".join(RESULTS_HEADER)]
    for sid, iid, oid, score, T, tm in rows:
        lines.append(f"{int(sid)},{int(iid)},{int(oid)},{float(score):.6g},{_fmt(T[:3, :3])},"
                     f"{_fmt(np.asarray(T[:3, 3]) * 1000.0)},{float(tm):g}")
    return "\n".join(lines) + "\n"


@dataclass
class BopResultsExport:
    """Per results file written: its path -> number of pose lines."""

    files: dict[Path, int] = field(default_factory=dict)


def write_estimator_results(export_dir: str | Path, *, dataset_name: str | None = None,
                            max_age_s: float = 0.05) -> BopResultsExport:
    """Write the BOP result CSVs of every estimator run of the trials in the BOP export
    ``export_dir`` (written by :func:`vtbench.io.bop.export_bop`)."""
    export_dir = Path(export_dir)
    name = check_dataset_name(dataset_name if dataset_name is not None else export_dir.resolve().name)
    if not (max_age_s >= 0 and np.isfinite(max_age_s)):
        raise VtbenchError(f"--max-age-s must be >= 0, got {max_age_s}")
    mapping = load_mapping(export_dir)
    split = mapping["split"]
    rows: dict[str, list] = {}
    for sid_s, entry in sorted(mapping["scenes"].items(), key=lambda kv: int(kv[0])):
        sid = int(sid_s)
        trial = load_trial(entry["trial_path"], check_frames=False)
        gt = load_groundtruth(trial)
        sgt = read_json(export_dir / split / f"{sid:06d}" / "scene_gt.json")
        im_ids = np.array(sorted(int(k) for k in sgt), dtype=np.int64)
        hand_ok = np.all(np.isfinite(gt.T_cam_wrist.reshape(gt.n_frames, -1)), axis=1)
        for est, k, f in stored_runs(trial):
            method = bop_method_name(est, k)
            tr = EstimateTrack.load(f, est)
            rows.setdefault(method, [])
            vi = np.flatnonzero(tr.valid)
            if len(im_ids) == 0 or len(vi) == 0:
                continue
            q = trial.frame_t_ns[im_ids]
            T, has = tr.at(q, max_age_ns=int(round(max_age_s * 1e9)))
            idx = vi[np.clip(np.searchsorted(tr.t_ns[vi], q, side="right") - 1, 0, None)]  # the sample in force
            conf = np.asarray(tr.confidence, dtype=float)
            for j, i in enumerate(im_ids):
                if not (has[j] and hand_ok[i]):
                    continue
                c = conf[idx[j]]
                rows[method].append((sid, int(i), int(entry["obj_id"]), c if np.isfinite(c) else 1.0,
                                     gt.T_cam_wrist[i] @ T[j], -1.0))
    out = BopResultsExport()
    stale = re.compile(rf"^.+-run\d+_{re.escape(name)}-{re.escape(split)}\.csv$")  # ours from an earlier export
    if (export_dir / RESULTS_DIR).is_dir():
        for f in (export_dir / RESULTS_DIR).iterdir():
            if stale.match(f.name) and f.stem.split("_", 1)[0] not in rows:
                f.unlink()
    for method, rs in rows.items():
        p = export_dir / RESULTS_DIR / f"{method}_{name}-{split}.csv"
        atomic.write_text(p, results_lines(rs))
        out.files[p] = len(rs)
    return out
