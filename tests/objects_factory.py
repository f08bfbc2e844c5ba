"""Writes small textured OBJ model folders for the object tests (built in tmp_path, no binaries).

The cube is written by hand (not through trimesh) so the loader is checked against an
independent writer: 8 shared vertices, 6 faces of 2 triangles, one UV rectangle per face in a
3 x 2 grid of solid colours (FACE_COLORS, BGR), OBJ convention (v up).
"""

from __future__ import annotations

import io
import tarfile
from pathlib import Path

import cv2
import numpy as np

# face name -> (outward axis, BGR colour); texture cell (col, row) = index % 3, index // 3
FACES = ("+x", "-x", "+y", "-y", "+z", "-z")
FACE_COLORS = {
    "+x": (0, 0, 255), "-x": (0, 255, 0), "+y": (255, 0, 0),
    "-y": (0, 255, 255), "+z": (255, 0, 255), "-z": (255, 255, 0),
}
CELL = 32  # texture cell size in px (texture is 96 x 64)

# corners of each face, counter-clockwise seen from outside (unit cube [-1, 1]^3)
_QUADS = {
    "+x": [(1, -1, -1), (1, 1, -1), (1, 1, 1), (1, -1, 1)],
    "-x": [(-1, 1, -1), (-1, -1, -1), (-1, -1, 1), (-1, 1, 1)],
    "+y": [(1, 1, -1), (-1, 1, -1), (-1, 1, 1), (1, 1, 1)],
    "-y": [(-1, -1, -1), (1, -1, -1), (1, -1, 1), (-1, -1, 1)],
    "+z": [(-1, -1, 1), (1, -1, 1), (1, 1, 1), (-1, 1, 1)],
    "-z": [(-1, 1, -1), (1, 1, -1), (1, -1, -1), (-1, -1, -1)],
}


def cube_texture() -> np.ndarray:
    img = np.zeros((2 * CELL, 3 * CELL, 3), np.uint8)
    for i, f in enumerate(FACES):
        c, r = i % 3, i // 3
        img[r * CELL : (r + 1) * CELL, c * CELL : (c + 1) * CELL] = FACE_COLORS[f]
    return img


def face_uv_rect(i: int) -> tuple[float, float, float, float]:
    """(u0, v0, u1, v1) of face i's cell, shrunk by 4 px so bilinear lookups stay inside."""
    c, r = i % 3, i // 3
    W, H = 3 * CELL, 2 * CELL
    x0, x1 = c * CELL + 4, (c + 1) * CELL - 4
    y0, y1 = r * CELL + 4, (r + 1) * CELL - 4  # rows from the top
    return x0 / W, 1 - y1 / H, x1 / W, 1 - y0 / H


def cube_obj_text(size: float = 0.05, drop_face: str | None = None, with_vt: bool = True,
                  mtl_name: str = "textured.mtl") -> str:
    verts: list[tuple[int, int, int]] = []
    lines = [f"mtllib {mtl_name}", "o cube"]
    vid: dict[tuple[int, int, int], int] = {}
    for f in FACES:
        for p in _QUADS[f]:
            if p not in vid:
                vid[p] = len(verts) + 1
                verts.append(p)
    for p in verts:
        lines.append("v " + " ".join(f"{size / 2 * c:.6f}" for c in p))
    for i in range(len(FACES)):
        u0, v0, u1, v1 = face_uv_rect(i)
        for uv in ((u0, v0), (u1, v0), (u1, v1), (u0, v1)):
            lines.append(f"vt {uv[0]:.6f} {uv[1]:.6f}")
    lines.append("usemtl material_0")
    for i, f in enumerate(FACES):
        if f == drop_face:
            continue
        q = [vid[p] for p in _QUADS[f]]
        t = [4 * i + k + 1 for k in range(4)]
        for a, b, c in ((0, 1, 2), (0, 2, 3)):
            if with_vt:
                lines.append(f"f {q[a]}/{t[a]} {q[b]}/{t[b]} {q[c]}/{t[c]}")
            else:
                lines.append(f"f {q[a]} {q[b]} {q[c]}")
    return "\n".join(lines) + "\n"


def write_cube_folder(folder: Path, *, size: float = 0.05, image_name: str = "texture_map.png",
                      drop_face: str | None = None, with_vt: bool = True, with_image: bool = True,
                      obj_name: str = "textured.obj") -> Path:
    """Write ``folder/{obj_name}``, ``textured.mtl`` and the image; returns ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / obj_name).write_text(cube_obj_text(size, drop_face, with_vt))
    (folder / "textured.mtl").write_text(
        "newmtl material_0\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nillum 1\n" + f"map_Kd {image_name}\n")
    if with_image:
        assert cv2.imwrite(str(folder / image_name), cube_texture())
    return folder


def write_ycb_google(root: Path, name: str, size: float = 0.05, resolution: str = "google_16k") -> Path:
    """``root/name/google_16k/{textured.obj, textured.mtl, texture_map.png}``; returns root/name."""
    write_cube_folder(root / name / resolution, size=size, image_name="texture_map.png")
    return root / name


def write_ycb_berkeley(root: Path, name: str, size: float = 0.05, tsdf_open: bool = True) -> Path:
    """``root/name/{poisson,tsdf}/{textured.obj, textured.mtl, textured.png}``; the tsdf mesh
    has a hole (as real tsdf scans often do) unless ``tsdf_open`` is False."""
    write_cube_folder(root / name / "poisson", size=size, image_name="textured.png")
    write_cube_folder(root / name / "tsdf", size=size, image_name="textured.png",
                      drop_face="-z" if tsdf_open else None)
    return root / name


def tgz_of(folder: Path, arcroot: str) -> bytes:
    """A .tgz (bytes) of ``folder`` with members under ``arcroot/``."""
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tf:
        tf.add(folder, arcname=arcroot)
    return buf.getvalue()


def _cube_corners(size: float) -> tuple[np.ndarray, np.ndarray]:
    """(24, 3) vertices (4 per face, in FACES order, corners of _QUADS) and (12, 3) faces."""
    v = np.array([[size / 2 * c for c in p] for f in FACES for p in _QUADS[f]], float)
    faces = np.array([[4 * i + a, 4 * i + b, 4 * i + c] for i in range(6) for a, b, c in ((0, 1, 2), (0, 2, 3))])
    return v, faces


def write_ply_bop(folder: Path, *, size: float = 0.05, name: str = "obj_000001.ply",
                  image_name: str = "obj_000001.png") -> Path:
    """A textured PLY as the BOP models are: vertices split per face, ``texture_u``/``texture_v``
    per vertex, the image named by ``comment TextureFile`` (written by hand); returns the file."""
    folder.mkdir(parents=True, exist_ok=True)
    v, faces = _cube_corners(size)
    uv = []
    for i in range(6):
        u0, v0, u1, v1 = face_uv_rect(i)
        uv += [(u0, v0), (u1, v0), (u1, v1), (u0, v1)]
    lines = ["ply", "format ascii 1.0", f"comment TextureFile {image_name}", f"element vertex {len(v)}",
             "property float x", "property float y", "property float z",
             "property float texture_u", "property float texture_v",
             f"element face {len(faces)}", "property list uchar int vertex_indices", "end_header"]
    lines += [f"{p[0]:.6f} {p[1]:.6f} {p[2]:.6f} {t[0]:.6f} {t[1]:.6f}" for p, t in zip(v, uv)]
    lines += ["3 " + " ".join(str(int(k)) for k in f) for f in faces]
    (folder / name).write_text("\n".join(lines) + "\n")
    assert cv2.imwrite(str(folder / image_name), cube_texture())
    return folder / name


def write_ply_vertex_colors(folder: Path, *, size: float = 0.05, name: str = "scan.ply") -> Path:
    """A PLY with colours per vertex (8 shared vertices, colour FACE_COLORS-free: each vertex
    its own RGB from its coordinates), written by hand; returns the file."""
    folder.mkdir(parents=True, exist_ok=True)
    corners = sorted({p for f in FACES for p in _QUADS[f]})
    idx = {p: i for i, p in enumerate(corners)}
    lines = ["ply", "format ascii 1.0", f"element vertex {len(corners)}",
             "property float x", "property float y", "property float z",
             "property uchar red", "property uchar green", "property uchar blue",
             "element face 12", "property list uchar int vertex_indices", "end_header"]
    lines += [f"{size / 2 * p[0]:.6f} {size / 2 * p[1]:.6f} {size / 2 * p[2]:.6f} "
              + " ".join(str(c) for c in vertex_rgb(p)) for p in corners]
    for f in FACES:
        q = [idx[p] for p in _QUADS[f]]
        lines += [f"3 {q[0]} {q[1]} {q[2]}", f"3 {q[0]} {q[2]} {q[3]}"]
    (folder / name).write_text("\n".join(lines) + "\n")
    return folder / name


def vertex_rgb(p: tuple[int, int, int]) -> tuple[int, int, int]:
    """The colour (RGB) of the vertex-coloured cube's corner ``p`` (coordinates in {-1, 1})."""
    return (40 + 200 * (p[0] > 0), 30 + 180 * (p[1] > 0), 20 + 220 * (p[2] > 0))
