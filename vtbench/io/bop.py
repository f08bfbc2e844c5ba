"""BOP dataset export of trials and import of BOP-format pose results as an extra estimator.

Export (:func:`export_bop`) writes one BOP scene per trial, following the BOP toolkit's
``docs/bop_datasets_format.md``::

    OUT/
      camera.json               cx, cy, fx, fy, width, height, depth_scale (first trial's camera)
      dataset_info.md           human-readable mapping: scene ids -> trials, objects -> obj ids
      vtbench_bop.json          machine-readable mapping (read back by :func:`import_bop_results`)
      test_targets_bop19.json   one target per exported image (BOP 19 evaluation)
      models/models_info.json   diameter, min_*, size_* (mm), symmetries_continuous
      models/obj_{id:06d}.ply   ASCII PLY in mm with vertex normals and texture_u/v
      models/obj_{id:06d}.png   its texture (TextureFile comment in the PLY)
      <split>/<scene_id:06d>/rgb/<im_id:06d>.png   undistorted frames; im_id == trial frame index
      <split>/<scene_id:06d>/scene_camera.json     {im_id: {cam_K (row-major 9), depth_scale}}
      <split>/<scene_id:06d>/scene_gt.json         {im_id: [{obj_id, cam_R_m2c (9), cam_t_m2c (mm)}]}
      <split>/<scene_id:06d>/scene_gt_info.json    bbox_obj, bbox_visib, px_count_*, visib_fract
      <split>/<scene_id:06d>/mask[_visib]/<im_id:06d>_000000.png  rendered silhouettes
      <split>/<scene_id:06d>/scene_gt_truth.json   the same from the synthetic rig's truth (sim only)
      <split>/<scene_id:06d>/scene_info_vtbench.json  trial, frame times, omitted frames and why

The ground-truth pose is the AprilTag ``T_cam_object`` of ``vtbench annotate`` (model to camera,
BOP's ``m2c``); only frames whose ground-truth quality is ``ok`` are exported unless
``all_frames`` (then frames without a pose have an empty annotation list). BOP assumes
undistorted images: frames of a camera with distortion are undistorted with ``cv2.undistort``
keeping the same K, so ``cam_K`` stays the trial's K and the poses are unchanged.

Import (:func:`import_bop_results`) reads the BOP challenge CSV
``scene_id,im_id,obj_id,score,R,t,time`` (R row-major, t in mm, space-separated), keeps the
highest-scoring pose of the scene's object per image, maps it through ``vtbench_bop.json`` to
the trial frame and converts it to the wrist frame, ``T_wrist_object = inv(T_cam_wrist) @
T_cam_object`` with the ground truth's ``T_cam_wrist`` (frames without a hand pose are invalid).
The track is saved as ``derived/estimates/<name>/run_<k>.csv`` through the trial's
:class:`~vtbench.io.derived.DerivedStore` and, as an
:class:`~vtbench.evaluation.estimator.ImportedEstimator`, its per-frame errors replace its rows
in ``derived/errors.csv`` (:func:`vtbench.evaluation.pipeline.refresh_errors`), so Table 3,
the phase table and Fig. 5 show it like any other estimator.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vtbench import pose
from vtbench.errors import VtbenchError
from vtbench.estimates import EstimateTrack
from vtbench.evaluation import registry
from vtbench.evaluation.context import load_context
from vtbench.evaluation.estimator import ImportedEstimator
from vtbench.evaluation.pipeline import refresh_errors
from vtbench.groundtruth.io import load_groundtruth
from vtbench.hand.reflex import LINKS, HandState, ReflexHand, interpolate_states
from vtbench.io import atomic
from vtbench.io.lock import derived_locks
from vtbench.io.trial import (
    CameraInfo,
    find_trials,
    load_meta,
    load_trial,
    load_truth,
    read_json,
    trial_object,
)
from vtbench.objects.model import weld_vertices
from vtbench.render.raycast import Renderer

MAPPING_FILE = "vtbench_bop.json"
MAPPING_VERSION = 1
SCENE_INFO_FILE = "scene_info_vtbench.json"
RESULTS_HEADER = ("scene_id", "im_id", "obj_id", "score", "R", "t", "time")
DEPTH_SCALE = 1.0  # no depth images are exported; BOP still requires the field
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")

Progress = Callable[[int, int], None]  # (frames done, frames total)


# --------------------------------------------------------------------------------------------
# export
# --------------------------------------------------------------------------------------------


@dataclass
class BopExport:
    """What :func:`export_bop` wrote."""

    out: Path
    split: str
    scenes: dict[int, dict[str, Any]]  # scene_id -> mapping entry
    objects: dict[int, dict[str, Any]]  # obj_id -> {"name", "content_hash", ...}
    n_images: int
    n_omitted: int
    undistorted_scenes: list[int] = field(default_factory=list)


def _rowmajor(R: NDArray[np.float64]) -> list[float]:
    return [float(x) for x in np.asarray(R, dtype=float).reshape(9)]


def _gt_entry(obj_id: int, T_cam_object: NDArray[np.float64]) -> dict[str, Any]:
    """One BOP annotation: model-to-camera rotation (row-major 9) and translation in mm."""
    return {
        "cam_R_m2c": _rowmajor(T_cam_object[:3, :3]),
        "cam_t_m2c": [float(x) * 1000.0 for x in T_cam_object[:3, 3]],
        "obj_id": int(obj_id),
    }


def _has_distortion(dist: NDArray[np.float64]) -> bool:
    return bool(np.any(np.abs(np.asarray(dist, dtype=float)) > 0))


def write_ply_model(model, path: Path, texture_name: str | None) -> dict[str, Any]:  # model: ObjectModel
    """Write ``model`` as an ASCII PLY in millimetres with per-vertex normals and, when
    ``texture_name`` is given, per-vertex ``texture_u/texture_v`` (OBJ convention: v up) and a
    ``TextureFile`` comment, the layout of the BOP toolkit's textured models. Vertices are
    welded by position and split only where a texture seam needs two UVs. Returns the
    ``models_info.json`` entry (mm)."""
    import trimesh

    mesh = model.mesh
    V, F = weld_vertices(mesh.vertices, mesh.faces)
    normals = trimesh.Trimesh(vertices=V, faces=F, process=False).vertex_normals  # (V, 3)
    uv = np.asarray(mesh.uv, dtype=np.float64).reshape(-1, 2)  # (3F, 2) per corner
    corner_v = F.reshape(-1).astype(np.int64)
    if texture_name is not None:
        key = np.column_stack([corner_v, np.round(uv * 1e6).astype(np.int64)])
        _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
        inverse = inverse.reshape(-1)
        order = np.argsort(first, kind="stable")
        rank = np.empty_like(order)
        rank[order] = np.arange(len(order))
        src = first[order]  # corner index of each output vertex
        out_pos = V[corner_v[src]] * 1000.0
        out_n = normals[corner_v[src]]
        out_uv = uv[src]
        faces = rank[inverse].reshape(-1, 3)
    else:
        out_pos, out_n, out_uv, faces = V * 1000.0, normals, None, np.asarray(F, np.int64)
    header = [
        "ply",
        "format ascii 1.0",
        f"comment vtbench export of object {model.name!r}; units: millimetres",
    ]
    if texture_name is not None:
        header.append(f"comment TextureFile {texture_name}")
    header += [f"element vertex {len(out_pos)}", "property float x", "property float y", "property float z",
               "property float nx", "property float ny", "property float nz"]
    cols = [out_pos, out_n]
    fmt = ["%.6f"] * 3 + ["%.6f"] * 3
    if out_uv is not None:
        header += ["property float texture_u", "property float texture_v"]
        cols.append(out_uv)
        fmt += ["%.6f"] * 2
    header += [f"element face {len(faces)}", "property list uchar int vertex_indices", "end_header"]
    buf = io.StringIO()
    buf.write("\n".join(header) + "\n")
    np.savetxt(buf, np.hstack(cols), fmt=" ".join(fmt))
    np.savetxt(buf, np.column_stack([np.full(len(faces), 3), faces]), fmt="%d")
    atomic.write_text(path, buf.getvalue())

    lo = V.min(axis=0) * 1000.0
    size = (V.max(axis=0) - V.min(axis=0)) * 1000.0
    info: dict[str, Any] = {
        "diameter": float(model.diameter * 1000.0),
        "min_x": float(lo[0]), "min_y": float(lo[1]), "min_z": float(lo[2]),
        "size_x": float(size[0]), "size_y": float(size[1]), "size_z": float(size[2]),
    }
    if model.symmetric and model.symmetry_axis is not None:
        # the axis passes through the bounding-box centre (the origin of the stand-ins)
        axis = np.asarray(model.symmetry_axis, dtype=float)
        axis = axis / np.linalg.norm(axis)
        info["symmetries_continuous"] = [{"axis": [float(a) for a in axis],
                                          "offset": [float(c) for c in lo + size / 2.0]}]
    return info


class _Visibility:
    """Silhouettes of the object alone and its visible part with the hand in front, rendered
    with the open3d raycaster on the undistorted pinhole camera (the exported images') for
    ``scene_gt_info.json`` and the ``mask/``, ``mask_visib/`` images."""

    def __init__(self, trial, model) -> None:  # trial: Trial, model: ObjectModel

        cam = trial.meta.camera
        self.renderer = Renderer(CameraInfo(cam.width, cam.height, np.asarray(cam.K, float), np.zeros(5), cam.fps),
                                 nthreads=1)
        self.obj = self.renderer.add_body(model.mesh, "object")
        self.hand = ReflexHand()
        meshes = self.hand.render_meshes()
        self.links = {n: self.renderer.add_body(meshes[n], n) for n in LINKS if n in meshes}
        self.trial = trial

    def masks(self, i: int, T_cam_object: NDArray[np.float64], T_cam_wrist: NDArray[np.float64]
              ) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        """(H, W) silhouette of the object and (H, W) its part not hidden by the hand at frame i."""
        full = self.renderer.render({self.obj: T_cam_object}, shade=False).body == self.obj
        poses = {self.obj: T_cam_object}
        if np.all(np.isfinite(T_cam_wrist)) and len(self.trial.hand):
            pre, prox, dist = interpolate_states(self.trial.hand, [int(self.trial.frame_t_ns[i])])
            T_wl = self.hand.link_poses(HandState(float(pre[0]), prox[0], dist[0]))
            for n, bid in self.links.items():
                poses[bid] = T_cam_wrist @ T_wl[n]
        visib = self.renderer.render(poses, shade=False).body == self.obj
        return full, visib & full


def _bbox(mask: NDArray[np.bool_]) -> list[int]:
    """BOP box ``[x, y, width, height]`` of a mask, ``[-1, -1, -1, -1]`` if empty."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return [-1, -1, -1, -1]
    return [int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1)]


def _gt_info(full: NDArray[np.bool_], visib: NDArray[np.bool_]) -> dict[str, Any]:
    n_all, n_vis = int(full.sum()), int(visib.sum())
    return {"bbox_obj": _bbox(full), "bbox_visib": _bbox(visib), "px_count_all": n_all,
            "px_count_valid": 0,  # no depth images: no pixel has a depth measurement
            "px_count_visib": n_vis, "visib_fract": float(n_vis / n_all) if n_all else 0.0}


def _write_image(path: Path, img: NDArray[np.uint8]) -> None:
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name("." + path.name + ".tmp.png")
    if not cv2.imwrite(str(tmp), img, [cv2.IMWRITE_PNG_COMPRESSION, 1]):
        raise VtbenchError("could not write image (disk full or not writable?)", tmp)
    os.replace(tmp, path)


def _prepare_out(out: Path, split: str, force: bool) -> None:
    if out.exists() and not out.is_dir():
        raise VtbenchError("--out must be a folder", out)
    if out.is_dir() and any(out.iterdir()):
        if not force:
            raise VtbenchError("output folder is not empty; choose a new --out or pass --force", out)
        if not (out / MAPPING_FILE).is_file():
            raise VtbenchError(f"--force only replaces an earlier BOP export (with {MAPPING_FILE});"
                               " this folder holds something else", out)
        for sub in (split, "models"):
            if (out / sub).is_dir():
                shutil.rmtree(out / sub)
    out.mkdir(parents=True, exist_ok=True)


def export_bop(
    trial_dirs: list[Path],
    out: str | Path,
    *,
    split: str = "test",
    all_frames: bool = False,
    masks: bool = True,
    force: bool = False,
    progress: Progress | None = None,
) -> BopExport:
    """Export trials (each with ``vtbench annotate`` ground truth) as a BOP dataset in ``out``.

    Scene ids are 1, 2, ... in the order of ``trial_dirs``; ``im_id`` is the trial's frame
    index; obj ids are 1, 2, ... per distinct object model (by content hash) in order of
    appearance. With ``masks`` the object's silhouette and its part not hidden by the hand
    model are rendered per annotated image (``mask/``, ``mask_visib/``, ``scene_gt_info.json``).
    Raises :class:`VtbenchError` for a trial without ground truth.
    """
    import cv2

    out = Path(out)
    if not re.fullmatch(r"[A-Za-z0-9_]+", split):
        raise VtbenchError(f"--split must be a BOP split name like 'test' or 'val', got {split!r}")
    if not trial_dirs:
        raise VtbenchError("no trials to export")
    trials = [load_trial(p) for p in trial_dirs]
    gts = []
    for t in trials:
        gts.append(load_groundtruth(t))  # raises "run vtbench annotate" when missing
    truths = [load_truth(t) for t in trials]  # a damaged truth refused before anything is written
    _prepare_out(out, split, force)

    objects: dict[int, dict[str, Any]] = {}
    obj_by_hash: dict[str, int] = {}
    models: dict[int, Any] = {}
    scene_obj: list[int] = []
    for t in trials:
        m = trial_object(t)
        if m.content_hash not in obj_by_hash:
            oid = len(obj_by_hash) + 1
            obj_by_hash[m.content_hash] = oid
            models[oid] = m
            objects[oid] = {"name": m.name, "trial_object": t.meta.object.name,
                            "model_dir": None if t.model_dir is None else str(t.model_dir), "content_hash": m.content_hash,
                            "symmetric": bool(m.symmetric), "credit": m.credit}
        scene_obj.append(obj_by_hash[m.content_hash])

    models_info: dict[str, Any] = {}
    for oid, m in models.items():
        tex = f"obj_{oid:06d}.png"
        _write_image(out / "models" / tex, np.asarray(m.mesh.texture))
        models_info[str(oid)] = write_ply_model(m, out / "models" / f"obj_{oid:06d}.ply", tex)
    atomic.write_json(out / "models" / "models_info.json", models_info)

    keeps = [(np.ones(g.n_frames, bool) if all_frames else g.measured) for g in gts]
    total = int(sum(int(k.sum()) for k in keeps))
    done = 0
    scenes: dict[int, dict[str, Any]] = {}
    targets: list[dict[str, int]] = []
    undistorted: list[int] = []
    n_omitted = 0
    for si, (t, gt, keep, oid, truth) in enumerate(zip(trials, gts, keeps, scene_obj, truths), start=1):
        sdir = out / split / f"{si:06d}"
        cam = t.meta.camera
        K = np.asarray(cam.K, dtype=float)
        dist = np.asarray(cam.dist, dtype=float)
        undistort = _has_distortion(dist)
        if undistort:
            undistorted.append(si)
            m1, m2 = cv2.initUndistortRectifyMap(K, dist, None, K, (cam.width, cam.height), cv2.CV_32FC1)
        pose_ok = gt.measured & np.all(np.isfinite(gt.T_cam_object.reshape(gt.n_frames, -1)), axis=1)
        vis = _Visibility(t, models[oid]) if masks and bool(pose_ok[keep].any()) else None
        scene_gt_info: dict[str, Any] = {}
        scene_camera: dict[str, Any] = {}
        scene_gt: dict[str, Any] = {}
        scene_truth: dict[str, Any] = {}
        frames: dict[str, int] = {}
        for i in (int(k) for k in np.flatnonzero(keep)):
            if undistort:
                _write_image(sdir / "rgb" / f"{i:06d}.png", cv2.remap(t.frame(i), m1, m2, cv2.INTER_LINEAR))
            elif t.frame_path(i).suffix.lower() == ".png":  # already what BOP wants: copy the bytes
                (sdir / "rgb").mkdir(parents=True, exist_ok=True)
                with atomic.atomic_path(sdir / "rgb" / f"{i:06d}.png") as tmp:
                    shutil.copyfile(t.frame_path(i), tmp)
            else:
                _write_image(sdir / "rgb" / f"{i:06d}.png", t.frame(i))
            key = str(i)
            scene_camera[key] = {"cam_K": _rowmajor(K), "depth_scale": DEPTH_SCALE}
            scene_gt[key] = [_gt_entry(oid, gt.T_cam_object[i])] if pose_ok[i] else []
            if vis is not None:
                if pose_ok[i]:
                    full, visib = vis.masks(i, gt.T_cam_object[i], gt.T_cam_wrist[i])
                    _write_image(sdir / "mask" / f"{i:06d}_000000.png", full.astype(np.uint8) * 255)
                    _write_image(sdir / "mask_visib" / f"{i:06d}_000000.png", visib.astype(np.uint8) * 255)
                    scene_gt_info[key] = [_gt_info(full, visib)]
                else:
                    scene_gt_info[key] = []
            if truth is not None:
                scene_truth[key] = [_gt_entry(oid, truth.T_cam_object[i])]
            if pose_ok[i]:
                targets.append({"im_id": i, "inst_count": 1, "obj_id": oid, "scene_id": si})
            frames[key] = int(t.frame_t_ns[i])
            done += 1
            if progress:
                progress(done, total)
        (sdir / "rgb").mkdir(parents=True, exist_ok=True)
        atomic.write_json(sdir / "scene_camera.json", scene_camera)
        atomic.write_json(sdir / "scene_gt.json", scene_gt)
        if vis is not None:
            atomic.write_json(sdir / "scene_gt_info.json", scene_gt_info)
        if truth is not None:
            atomic.write_json(sdir / "scene_gt_truth.json", scene_truth)
        omitted = {str(q): int(n) for q, n in zip(*np.unique(gt.quality[~keep], return_counts=True))}
        n_omitted += int((~keep).sum())
        entry = {
            "scene_id": si,
            "trial_id": t.trial_id,
            "trial_path": str(t.path.resolve()),
            "trial_relpath": os.path.relpath(t.path.resolve(), out.resolve()),
            "object": t.meta.object.name,
            "obj_id": oid,
            "n_trial_frames": t.n_frames,
            "n_images": len(frames),
            "n_images_with_gt": int(pose_ok[keep].sum()),
            "omitted_frames": {"count": int((~keep).sum()), "by_quality": omitted,
                               "rule": "all frames exported" if all_frames else
                               "only frames whose ground-truth quality is 'ok' are exported"},
            "undistorted": undistort,
            "masks": vis is not None,
            "camera": {"K": K.tolist(), "dist": dist.tolist(), "width": cam.width, "height": cam.height},
            "has_truth": truth is not None,
            "frame_t_ns": frames,
        }
        atomic.write_json(sdir / SCENE_INFO_FILE, entry)
        scenes[si] = entry

    cam0 = trials[0].meta.camera
    K0 = np.asarray(cam0.K, dtype=float)
    atomic.write_json(out / "camera.json", {
        "cx": float(K0[0, 2]), "cy": float(K0[1, 2]), "depth_scale": DEPTH_SCALE,
        "fx": float(K0[0, 0]), "fy": float(K0[1, 1]), "height": cam0.height, "width": cam0.width,
    })
    atomic.write_json(out / f"{split}_targets_bop19.json", targets)
    mapping = {
        "format": "vtbench-bop", "version": MAPPING_VERSION, "split": split, "all_frames": all_frames,
        "units": {"cam_t_m2c": "mm", "models": "mm"},
        "scenes": {str(k): {kk: vv for kk, vv in v.items() if kk != "frame_t_ns"} for k, v in scenes.items()},
        "objects": {str(k): v for k, v in objects.items()},
    }
    atomic.write_json(out / MAPPING_FILE, mapping)
    atomic.write_text(out / "dataset_info.md", _dataset_info_md(mapping, len(set(
        (c.width, c.height, tuple(np.asarray(c.K).ravel()), tuple(np.asarray(c.dist).ravel()))
        for c in (t.meta.camera for t in trials))), undistorted))
    return BopExport(out, split, scenes, objects, total, n_omitted, undistorted)


def _dataset_info_md(mapping: dict[str, Any], n_cameras: int, undistorted: list[int]) -> str:
    split = mapping["split"]
    lines = [
        "# vtbench BOP export",
        "",
        "In-hand object pose sequences exported by `vtbench export bop` in the BOP dataset format",
        "(https://github.com/thodan/bop_toolkit/blob/master/docs/bop_datasets_format.md).",
        "",
        f"- One scene per trial in `{split}/`; `im_id` is the trial's camera frame index.",
        "- Ground truth (`scene_gt.json`) is the AprilTag annotation of `vtbench annotate`:",
        "  `cam_R_m2c` row-major, `cam_t_m2c` in millimetres.",
        "- " + ("All frames are exported; frames without a ground-truth pose have an empty list."
                if mapping["all_frames"] else
                "Only frames whose ground-truth quality is `ok` are exported; the others are omitted"
                " (counted per quality in each scene's `scene_info_vtbench.json`)."),
        "- Models in `models/` are in millimetres (ASCII PLY with normals and texture coordinates,"
        " texture PNG beside).",
        "- No depth images: `depth_scale` is written as 1.0 only because BOP requires the field.",
        "- `mask/`, `mask_visib/` and `scene_gt_info.json` (where present) are rendered from the object"
        " model and the hand model at the ground-truth poses; only the hand is modelled as an occluder.",
        "- " + (f"Scenes {undistorted} came from a camera with lens distortion: their frames were"
                " undistorted with cv2 (same K), so `cam_K` is exact for the exported images."
                if undistorted else "No frame needed undistortion (all cameras distortion-free)."),
        f"- `camera.json` holds the first scene's intrinsics; {'all scenes share them' if n_cameras == 1 else 'scenes differ, use each scene_camera.json'}.",
        "- Synthetic trials also carry `scene_gt_truth.json`, the simulator's exact poses.",
        "- Results in the BOP challenge CSV (`scene_id,im_id,obj_id,score,R,t,time`) can be brought",
        "  back as an estimator in Table 3 with `vtbench import bop RESULTS --dataset THIS_FOLDER`.",
        "",
        "## Scenes",
        "",
        "| scene_id | trial | object | obj_id | images | with gt | omitted | path |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for k, s in mapping["scenes"].items():
        lines.append(f"| {int(k):06d} | {s['trial_id']} | {s['object']} | {s['obj_id']} | {s['n_images']} |"
                     f" {s['n_images_with_gt']} | {s['omitted_frames']['count']} | `{s['trial_path']}` |")
    lines += ["", "## Objects", "", "| obj_id | name | symmetric | model | credit |", "|---|---|---|---|---|"]
    for k, o in mapping["objects"].items():
        lines.append(f"| {k} | {o['name']} | {o['symmetric']} | `models/obj_{int(k):06d}.ply` |"
                     f" {o['credit'] or ''} |")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------------
# import of BOP results
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BopResult:
    """One row of a BOP results CSV; ``T_cam_object`` in metres."""

    scene_id: int
    im_id: int
    obj_id: int
    score: float
    T_cam_object: NDArray[np.float64]  # (4, 4)
    time_s: float
    line: int


def read_bop_results(path: str | Path, *, rot_tol: float = 1e-3) -> list[BopResult]:
    """Parse a BOP challenge results CSV (header optional, as in the BOP toolkit). Rotations
    must be orthonormal with det +1 to ``rot_tol`` and are re-orthonormalised (SVD); every
    malformed row raises :class:`VtbenchError` naming the file and line."""
    path = Path(path)
    if not path.is_file():
        raise VtbenchError("results file is missing", path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise VtbenchError("not UTF-8 text", path) from None
    out: list[BopResult] = []
    for lineno, row in enumerate(csv.reader(text.splitlines()), start=1):
        if not row or all(not c.strip() for c in row):
            continue
        if lineno == 1 and [c.strip() for c in row] == list(RESULTS_HEADER):
            continue
        if len(row) != 7:
            raise VtbenchError(f"line {lineno} has {len(row)} fields, expected 7 ({','.join(RESULTS_HEADER)})", path)
        try:
            sid, iid, oid = int(row[0]), int(row[1]), int(row[2])
        except ValueError:
            raise VtbenchError(f"line {lineno}: scene_id, im_id and obj_id must be integers, got "
                               f"{row[0]!r}, {row[1]!r}, {row[2]!r}", path) from None
        try:
            score = float(row[3])
            R = np.array([float(x) for x in row[4].split()], dtype=float)
            t = np.array([float(x) for x in row[5].split()], dtype=float)
            tm = float(row[6]) if row[6].strip() else -1.0
        except ValueError as e:
            raise VtbenchError(f"line {lineno}: non-number in score, R, t or time ({e})", path) from None
        if R.size != 9:
            raise VtbenchError(f"line {lineno}: R must have 9 space-separated values (row-major), got {R.size}", path)
        if t.size != 3:
            raise VtbenchError(f"line {lineno}: t must have 3 space-separated values (mm), got {t.size}", path)
        if not (math.isfinite(score) and np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
            raise VtbenchError(f"line {lineno}: NaN or infinite value in score, R or t", path)
        R = R.reshape(3, 3)
        if not np.allclose(R @ R.T, np.eye(3), atol=rot_tol) or not abs(np.linalg.det(R) - 1.0) < rot_tol:
            raise VtbenchError(f"line {lineno}: R is not a rotation matrix (orthonormal, det +1)", path)
        U, _, Vt = np.linalg.svd(R)
        R = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
        out.append(BopResult(sid, iid, oid, score, pose.make(R, t / 1000.0),
                             tm if math.isfinite(tm) else -1.0, lineno))
    return out


def load_mapping(export_dir: str | Path) -> dict[str, Any]:
    """The ``vtbench_bop.json`` of a BOP export folder."""
    export_dir = Path(export_dir)
    p = export_dir / MAPPING_FILE
    if not p.is_file():
        raise VtbenchError(f"not a vtbench BOP export (no {MAPPING_FILE}); pass the folder written by"
                           " `vtbench export bop`", export_dir)
    m = read_json(p)
    if not isinstance(m, dict) or m.get("format") != "vtbench-bop" or m.get("version") != MAPPING_VERSION:
        raise VtbenchError(f"unsupported mapping file (expected format vtbench-bop version {MAPPING_VERSION})", p)
    _check_mapping(m, p)
    return m


def _check_mapping(m: dict[str, Any], p: Path) -> None:
    """The parts of ``vtbench_bop.json`` the import reads: ``scenes`` (scene id -> trial_id,
    trial_path, trial_relpath, obj_id) and ``objects`` (obj id -> ...); a damaged or hand-edited
    file is a VtbenchError naming the field (it was an internal KeyError)."""
    fix = "re-export with `vtbench export bop`"
    for key in ("scenes", "objects"):
        if not isinstance(m.get(key), dict) or not m[key]:
            raise VtbenchError(f"mapping {key!r} must be a non-empty object of ids, got {m.get(key)!r}; {fix}", p)
        bad = [k for k in m[key] if not (isinstance(k, str) and k.isdigit())]
        if bad:
            raise VtbenchError(f"mapping {key!r} has the id {bad[0]!r}, expected positive integers; {fix}", p)
    for sid, s in m["scenes"].items():
        if not isinstance(s, dict):
            raise VtbenchError(f"mapping scene {sid} must be an object, got {s!r}; {fix}", p)
        for key, kind in (("trial_id", str), ("trial_path", str), ("trial_relpath", str), ("obj_id", int)):
            v = s.get(key)
            if not isinstance(v, kind) or isinstance(v, bool):
                what = "a string" if kind is str else "an integer"
                raise VtbenchError(f"mapping scene {sid}: {key} must be {what}, got {v!r}; {fix}", p)


def _resolve_trial(entry: dict[str, Any], export_dir: Path, trials_root: Path | None) -> Path:
    cands = [Path(entry["trial_path"]), (export_dir / entry["trial_relpath"])]
    for c in cands:
        if (c / "meta.json").is_file() and load_meta(c).trial_id == entry["trial_id"]:
            return c
    if trials_root is not None:
        for c in find_trials(trials_root):
            if load_meta(c).trial_id == entry["trial_id"]:
                return c
    raise VtbenchError(f"trial {entry['trial_id']!r} of scene {entry['scene_id']} is not at {cands[0]}; "
                       "pass --trials FOLDER where the trials now are")


@dataclass
class BopImport:
    """What :func:`import_bop_results` did, per trial."""

    name: str
    run: int
    trials: dict[Path, dict[str, int]]  # trial dir -> {"frames", "results", "valid", "no_hand_pose"}
    n_rows: int
    n_other_objects: int  # rows for an object that is not in that scene (ignored)


def check_estimator_name(name: str) -> str:
    if not _NAME_RE.match(name):
        raise VtbenchError(f"estimator name {name!r} must be letters, digits, '_', '.', '-' (a folder name)")
    if registry.is_registered(name):
        raise VtbenchError(f"estimator name {name!r} is a built-in estimator; choose another --name")
    return name


def default_name(results: str | Path) -> str:
    """BOP result files are named ``METHOD_DATASET-SPLIT.csv``: the method part, else the stem."""
    stem = Path(results).stem
    name = stem.split("_", 1)[0] if "_" in stem else stem
    name = re.sub(r"[^A-Za-z0-9_.-]", "-", name).lstrip("._-") or "bop"
    return name if not registry.is_registered(name) else f"bop-{name}"


def import_bop_results(
    results: str | Path,
    export_dir: str | Path,
    *,
    name: str | None = None,
    run: int = 0,
    trials_root: str | Path | None = None,
    max_age_s: float = 0.0,
) -> BopImport:
    """Import a BOP results CSV for the scenes of the export in ``export_dir`` as estimator
    ``name`` (run ``run``) of each trial, then refresh that estimator's rows in each trial's
    ``derived/errors.csv``. Only scenes that appear in the results are touched."""
    results = Path(results)
    export_dir = Path(export_dir)
    name = check_estimator_name(name if name is not None else default_name(results))
    if run < 0:
        raise VtbenchError(f"--run must be >= 0, got {run}")
    if not (math.isfinite(max_age_s) and max_age_s >= 0):
        raise VtbenchError(f"--max-age-s must be a finite number of seconds >= 0, got {max_age_s}")
    mapping = load_mapping(export_dir)
    rows = read_bop_results(results)
    if not rows:
        raise VtbenchError("results file has no pose rows", results)
    scenes = mapping["scenes"]
    known_objs = {int(k) for k in mapping["objects"]}
    by_scene: dict[int, list[BopResult]] = {}
    n_other = 0
    for r in rows:
        s = scenes.get(str(r.scene_id))
        if s is None:
            raise VtbenchError(f"line {r.line}: unknown scene_id {r.scene_id}; the export has scenes "
                               f"{sorted(int(k) for k in scenes)}", results)
        if r.obj_id not in known_objs:
            raise VtbenchError(f"line {r.line}: unknown obj_id {r.obj_id}; the export has {sorted(known_objs)}",
                               results)
        if r.obj_id != s["obj_id"]:
            n_other += 1  # a detection of another object in this in-hand scene: not ours
            continue
        by_scene.setdefault(r.scene_id, []).append(r)

    tdirs = {sid: _resolve_trial(scenes[str(sid)], export_dir, Path(trials_root) if trials_root else None)
             for sid in sorted(by_scene)}
    for sid in sorted(by_scene):  # every row checked before any trial is written
        trial = load_trial(tdirs[sid], check_frames=False)
        _check_im_ids(by_scene[sid], sid, trial.n_frames, trial.trial_id, results)
    with derived_locks(tdirs.values(), "import bop"):  # every trial or none, before any work
        done = dict(_import_scene(tdirs[sid], by_scene[sid], sid, name, run, max_age_s, results)
                    for sid in sorted(by_scene))
    return BopImport(name, run, done, len(rows), n_other)


def _check_im_ids(scene_rows: list[BopResult], sid: int, n: int, trial_id: str, results: Path) -> None:
    for r in scene_rows:
        if not 0 <= r.im_id < n:
            raise VtbenchError(f"line {r.line}: im_id {r.im_id} is not a frame of scene {sid} "
                               f"(trial {trial_id!r} has frames 0..{n - 1})", results)


def _import_scene(tdir: Path, scene_rows: list[BopResult], sid: int, name: str, run: int, max_age_s: float,
                  results: Path) -> tuple[Path, dict[str, int]]:
    """Store one scene's results as track ``name`` run ``run`` of trial ``tdir`` and refresh its
    errors; returns the trial's folder and its counts."""
    ctx = load_context(tdir, check_frames=False)
    trial, gt = ctx.trial, ctx.groundtruth
    n = trial.n_frames
    _check_im_ids(scene_rows, sid, n, trial.trial_id, results)
    best: dict[int, BopResult] = {}
    for r in scene_rows:
        if r.im_id not in best or r.score > best[r.im_id].score:
            best[r.im_id] = r
    T = np.full((n, 4, 4), np.nan)
    valid = np.zeros(n, bool)
    conf = np.zeros(n)
    tsec = np.full(n, np.nan)
    has = np.zeros(n, bool)
    hand_ok = np.all(np.isfinite(gt.T_cam_wrist.reshape(n, -1)), axis=1)
    for i, r in best.items():
        has[i] = True
        tsec[i] = r.time_s
        conf[i] = r.score
        if hand_ok[i]:
            T[i] = pose.invert(gt.T_cam_wrist[i]) @ r.T_cam_object  # T_wrist_object
            valid[i] = True
    mode = ["detected" if v else ("no_hand_pose" if h else "lost") for v, h in zip(valid, has)]
    track = EstimateTrack(name, trial.frame_t_ns.copy(), T, valid, confidence=np.where(valid, conf, 0.0),
                          mode=mode, extra={"bop_score": np.where(has, conf, np.nan), "bop_time_s": tsec})
    ctx.store.save_track(name, run, track)
    refresh_errors(ctx, ImportedEstimator(name, max_age_s))
    return trial.path, {"frames": n, "results": len(scene_rows), "valid": int(valid.sum()),
                        "no_hand_pose": int((has & ~valid).sum())}
