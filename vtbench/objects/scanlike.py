"""Scan-like test objects: meshes that behave like decimated scans (YCB google_16k), built by code.

A scan differs from the procedural stand-ins in ways that break code tuned to them: rounded
edges, bulging uneven faces, about 16k irregular-ish triangles, a softer texture (the scanner's
camera), and the defects of decimation and export (a small hole, duplicated faces, faces wound
the other way). :func:`scan_box` and :func:`scan_can` build such models at any size;
:func:`write_scan_folder` writes one in the google_16k layout so that it goes through the same
loader (and repair) as a download::

    python -m vtbench.objects.scanlike OUT_DIR   # 904_sugar_box_scan, 905_short_can_scan, 903_cracker_box_scan

Sizes (of the carton; the bulges add up to 1.2 cm, as the YCB cracker box scan measures 7.2 cm
deep for a 6 cm carton): the sugar box is 5.0 x 9.4 x 17.6 cm (YCB 004), the cracker box
6.0 x 15.8 x 21.0 cm (as the stand-in), the short can 7.0 cm x 8.0 cm with a rolled rim around a recessed
lid (as YCB 005/007/010 cans).
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from vtbench.objects import textures as tx
from vtbench.objects.model import ObjectModel
from vtbench.objects.procedural import (
    TEXTURE_PX_PER_M,
    _Builder,
    _grid_face,
    _rect_uv,
    box_faces,
    packaging_images,
)
from vtbench.objects.ycb import export_obj_folder
from vtbench.render.mesh import TexturedMesh

TARGET_TRIANGLES = 16000  # as the YCB google_16k scans


def _smooth_noise(p: NDArray[np.float64], rng: np.random.Generator, amp: float, wavelength: float) -> NDArray[np.float64]:
    """A smooth scalar field (N,) at points (N, 3): 12 random plane waves, RMS ``amp``."""
    k = rng.normal(size=(12, 3))
    k *= (2 * np.pi / wavelength) / np.linalg.norm(k, axis=1, keepdims=True)
    ph = rng.uniform(0, 2 * np.pi, 12)
    return amp * np.sqrt(2.0 / 12) * np.sin(p @ k.T + ph).sum(axis=1)


def _scan_texture(img: NDArray[np.uint8], blur_px: float) -> NDArray[np.uint8]:
    """A scanner's texture is soft: Gaussian blur of ``blur_px`` (texture pixels)."""
    return cv2.GaussianBlur(img, (0, 0), blur_px) if blur_px > 0 else img


def _scan_defects(mesh: TexturedMesh, rng: np.random.Generator) -> TexturedMesh:
    """A decimated export's defects: two adjacent bottom triangles missing (a small hole),
    20 faces duplicated, 5 % of the faces wound the other way."""
    f, uv = mesh.faces.copy(), mesh.uv.copy()
    c = mesh.vertices[f].mean(axis=1)
    low = np.argsort(c[:, 2])[:50]
    a = int(low[0])
    share = [int(b) for b in low[1:] if len(set(f[a]) & set(f[b])) == 2]
    drop = [a] + share[:1]
    keep = np.setdiff1d(np.arange(len(f)), drop)
    f, uv = f[keep], uv[keep]
    dup = rng.choice(len(f), 20, replace=False)
    f, uv = np.concatenate([f, f[dup]]), np.concatenate([uv, uv[dup]])
    flip = rng.random(len(f)) < 0.05
    f[flip] = f[flip][:, [0, 2, 1]]
    uv[flip] = uv[flip][:, [0, 2, 1]]
    return TexturedMesh(mesh.vertices, f, uv, mesh.texture)


def scan_box(name: str, size: tuple[float, float, float], *, seed: int = 0, title: str = "SWEET",
             round_frac: float = 0.08, bulge_frac: float = 0.04, noise_m: float = 0.0004,
             blur_px: float = 1.5, defects: bool = True) -> ObjectModel:
    """A packaging box of ``size`` (x depth, y width, z height; m) as a scan sees it: edges rounded
    with a radius of ``round_frac`` of the smallest side (at most 6 mm), each face bulging by up to
    ``bulge_frac`` of its smaller side (cardboard panels bulge with their span: the YCB cracker
    box's 16 x 21 cm faces by about 6 mm), smooth surface noise of RMS ``noise_m``, about 16k
    triangles, the stand-in's packaging print blurred by ``blur_px``."""
    rng = np.random.default_rng(seed)
    round_m = min(0.006, round_frac * min(size))
    # ``size`` is the carton's; the bulges add to it as they do to a scan's bounding box
    dx, dy, dz = size
    faces = box_faces(size)
    images = {k: _scan_texture(v, blur_px)
              for k, v in packaging_images(faces, rng, TEXTURE_PX_PER_M, title=title).items()}
    atlas, rects = tx.pack_atlas(images)
    H, W = atlas.shape[:2]
    area = 2 * (dx * dy + dx * dz + dy * dz)
    cell = float(np.sqrt(2 * area / TARGET_TRIANGLES))
    b = _Builder()
    for fname, c, r_, u_, w, h in faces:
        n, m = max(2, int(np.ceil(w / cell))), max(2, int(np.ceil(h / cell)))
        _grid_face(b, c, r_, u_, w / 2, h / 2, n, m, rects[fname], W, H)
    mesh = b.build(atlas)
    v = mesh.vertices.copy()
    half = np.array(size) / 2
    # bulge of each face (cardboard), zero along the edges
    on = np.abs(np.abs(v) - half) < 1e-9
    bulge = np.zeros(len(v))
    normal_axis = np.argmax(np.abs(v) / half, axis=1)
    for k in range(3):
        sel = on[:, k] & (normal_axis == k)
        o = [j for j in range(3) if j != k]
        a, bb = v[sel, o[0]] / half[o[0]], v[sel, o[1]] / half[o[1]]
        amp = bulge_frac * 2 * min(half[o[0]], half[o[1]])
        bulge[sel] = amp * (1 - a**2) * (1 - bb**2) * rng.uniform(0.5, 1.0)
    # rounded edges: project onto the box shrunk by the radius, then out by the radius
    q = np.clip(v, -(half - round_m), half - round_m)
    d = v - q
    nrm = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    v = q + round_m * nrm
    v = v + (bulge + _smooth_noise(v, rng, noise_m, 0.03))[:, None] * nrm
    v -= 0.5 * (v.min(axis=0) + v.max(axis=0))  # origin at the bounding-box centre
    mesh = TexturedMesh(v, mesh.faces, mesh.uv, mesh.texture)
    if defects:
        mesh = _scan_defects(mesh, rng)
    return ObjectModel(name=name, mesh=mesh, source="obj",
                       description=f"scan-like box {[round(s * 100, 1) for s in size]} cm")


def scan_can(name: str, diameter: float, height: float, *, seed: int = 0, segments: int = 128,
             rim_w_m: float = 0.003, rim_h_m: float = 0.0025, noise_m: float = 0.0003,
             blur_px: float = 1.5, defects: bool = True) -> ObjectModel:
    """A short food can as a scan sees it: a surface of revolution with a rolled rim
    (``rim_w_m`` wide, standing ``rim_h_m`` above the recessed lid) at top and bottom, a label
    on the side, metal lids; radial noise of RMS ``noise_m``; about 16k triangles."""
    R, Hh = diameter / 2, height / 2
    rng = np.random.default_rng(seed)
    s_label, s_top, s_bot = (np.random.default_rng(s) for s in np.random.SeedSequence(int(rng.integers(2**31))).spawn(3))
    lw, lh = int(round(2 * np.pi * R * TEXTURE_PX_PER_M)), int(round(height * TEXTURE_PX_PER_M))
    dpx = int(round(diameter * TEXTURE_PX_PER_M))
    images = {"label": _scan_texture(tx.chips_label(lh, lw, s_label), blur_px),
              "top": _scan_texture(tx.metal_lid(dpx, s_top, top=True), blur_px),
              "bottom": _scan_texture(tx.metal_lid(dpx, s_bot, top=False), blur_px)}
    atlas, rects = tx.pack_atlas(images)
    Ha, Wa = atlas.shape[:2]
    # profile (r, z) from the bottom centre to the top centre; the rim is a rounded bead
    inner = R - rim_w_m
    bead = [(inner + rim_w_m * (0.5 - 0.5 * np.cos(t)), rim_h_m * np.sin(t)) for t in np.linspace(0, np.pi, 9)]
    lid_n = 14
    bottom = [(inner * s, -Hh + rim_h_m) for s in np.linspace(0, 1, lid_n)]
    bottom_bead = [(r, -Hh + rim_h_m - z) for r, z in bead[1:]]
    side_n = int(np.ceil(TARGET_TRIANGLES / (2 * segments))) - 2 * (lid_n + len(bead))
    side = [(R, z) for z in np.linspace(-Hh + rim_h_m, Hh - rim_h_m, max(side_n, 4))[1:-1]]
    top_bead = [(r, Hh - rim_h_m + z) for r, z in bead[::-1][:-1]]
    top = [(inner * s, Hh - rim_h_m) for s in np.linspace(1, 0, lid_n)]
    prof = np.array(bottom + bottom_bead + side + top_bead + top)
    # part of each profile point: 0 bottom lid (planar UVs), 1 side (label), 2 top lid
    part = np.array([0] * (len(bottom) + len(bottom_bead)) + [1] * len(side) + [2] * (len(top_bead) + len(top)))
    k = np.arange(segments + 1)
    th = 2 * np.pi * (k % segments) / segments
    P = np.zeros((len(prof), segments + 1, 3))
    P[..., 0] = prof[:, :1] * np.cos(th)[None]
    P[..., 1] = prof[:, :1] * np.sin(th)[None]
    P[..., 2] = prof[:, 1:2]
    b = _Builder()
    zs = (prof[:, 1] + Hh) / height
    for i in range(len(prof) - 1):
        for j in range(segments):
            quad = [(i, j), (i, j + 1), (i + 1, j + 1), (i + 1, j)]
            pi = part[i] if part[i] == part[i + 1] else 1  # a lid-to-side quad shows the label
            uvq = []
            for a, c in quad:
                if pi == 1:
                    uvq.append(_rect_uv(np.array(c / segments), np.array(zs[a]), rects["label"], Wa, Ha))
                else:
                    top_ = pi == 2
                    s_par = 0.5 + P[a, c, 1] / (2 * R)
                    t_par = 0.5 + (-P[a, c, 0] if top_ else P[a, c, 0]) / (2 * R)
                    uvq.append(_rect_uv(np.array(s_par), np.array(t_par), rects["top" if top_ else "bottom"], Wa, Ha))
            pts = [P[a, c] for a, c in quad]
            for tri in ((0, 1, 2), (0, 2, 3)):
                t3 = np.array([pts[x] for x in tri])
                if np.linalg.norm(np.cross(t3[1] - t3[0], t3[2] - t3[0])) < 1e-14:
                    continue  # the fan at the axis
                b.add(t3[None], np.array([[uvq[x] for x in tri]]))
    mesh = b.build(atlas)
    v = mesh.vertices.copy()
    rr = np.hypot(v[:, 0], v[:, 1])
    radial = np.where(rr > 1e-9, 1.0, 0.0)[:, None] * np.c_[v[:, :2] / np.maximum(rr, 1e-9)[:, None], np.zeros(len(v))]
    v = v + _smooth_noise(v, rng, noise_m, 0.02)[:, None] * radial
    # outward orientation check: the profile runs bottom -> top, so faces wind outward when
    # (d/dtheta) x (d/dprofile) points out; flip all if the volume came out negative
    tri = v[mesh.faces]
    f, uv = mesh.faces, mesh.uv
    if np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() < 0:
        f, uv = f[:, [0, 2, 1]], uv[:, [0, 2, 1]]
    v -= 0.5 * (v.min(axis=0) + v.max(axis=0))
    mesh = TexturedMesh(v, f, uv, mesh.texture)
    if defects:
        mesh = _scan_defects(mesh, rng)
    return ObjectModel(name=name, mesh=mesh, source="obj", symmetry_axis=(0.0, 0.0, 1.0),
                       description=f"scan-like can {diameter * 100:.1f} x {height * 100:.1f} cm with rims")


def write_scan_folder(model: ObjectModel, root: str | Path) -> Path:
    """``root/<model.name>/google_16k/textured.obj`` (+ .mtl, texture) as a YCB download;
    returns the object folder."""
    folder = Path(root) / model.name
    export_obj_folder(model.mesh, folder / "google_16k")
    return folder


def scan_set() -> list[ObjectModel]:
    """The three scan-like objects of issue 15: sugar box, short can, cracker box."""
    return [scan_box("904_sugar_box_scan", (0.050, 0.094, 0.176), seed=4, title="SUGAR", blur_px=5.0),
            scan_can("905_short_can_scan", 0.070, 0.080, seed=5),
            scan_box("903_cracker_box_scan", (0.060, 0.158, 0.210), seed=3, title="CRAK-ITS")]


if __name__ == "__main__":  # pragma: no cover - a generator script
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "scans")
    for m in scan_set():
        print(write_scan_folder(m, out), m.n_triangles, "triangles")
