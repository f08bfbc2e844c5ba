"""Loading textured model folders: YCB google/berkeley layouts and any folder with one textured OBJ.

Supported layouts (``docs/objects.md``), searched in this order inside the given folder:

- YCB google scans: ``google_16k/``, ``google_64k/``, ``google_512k/`` holding ``textured.obj``,
  ``textured.mtl`` and ``texture_map.png``;
- YCB berkeley meshes: ``poisson/`` then ``tsdf/`` holding ``textured.obj``, ``textured.mtl``,
  ``textured.png``;
- the folder itself holding ``textured.obj`` or exactly one ``*.obj`` (with its MTL and image);
  else exactly one glTF (``*.glb``, ``*.gltf``) or PLY (``*.ply``: a texture named by a
  ``comment TextureFile`` line, or colours per vertex or face, baked by
  :mod:`vtbench.objects.bake`).

The folder may be the object folder (``003_cracker_box/``), the layout folder
(``003_cracker_box/google_16k/``), an extraction root holding exactly one object folder, or the
mesh file itself.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vtbench.errors import VtbenchError
from vtbench.objects.bake import bake_corner_colors
from vtbench.objects.model import YCB_CREDIT, ObjectModel, weld_vertices
from vtbench.objects.repair import repair_mesh
from vtbench.render.mesh import TexturedMesh

LAYOUTS = ("google_16k", "google_64k", "google_512k", "poisson", "tsdf")
#: mesh files a folder is searched for, in this order (one format wins before the next is asked)
MESH_SUFFIXES = (".obj", ".glb", ".gltf", ".ply")
YCB_LAYOUTS = frozenset(LAYOUTS)
MAX_EXTENT_M = 2.0
log = logging.getLogger(__name__)

#: YCB ids scored with ADD-S: the BOP/PoseCNN symmetric objects, plus the chips can
#: (rotationally symmetric shape, see docs/objects.md), with their symmetry axis if continuous.
YCB_SYMMETRIC: dict[str, tuple[float, float, float] | None] = {
    "001_chips_can": (0.0, 0.0, 1.0),
    "024_bowl": (0.0, 0.0, 1.0),
    "036_wood_block": None,
    "051_large_clamp": None,
    "052_extra_large_clamp": None,
    "061_foam_brick": None,
}
_YCB_ID = re.compile(r"^\d{3}-?[a-z]?_[A-Za-z0-9_\-]+$")


def find_mesh_file(path: str | Path) -> tuple[Path, str]:
    """The mesh file to load for ``path`` and the layout name ("google_16k", ..., "poisson",
    "tsdf", or "obj" for any other file). Raises :class:`VtbenchError` when the folder holds no
    mesh."""
    p = Path(path).expanduser()
    if p.is_file():
        if p.suffix.lower() not in MESH_SUFFIXES:
            raise VtbenchError(f"not a mesh file ({p.suffix or 'no suffix'}); give a model folder or a textured "
                               f"{', '.join(MESH_SUFFIXES)} file", p)
        layout = p.parent.name if p.parent.name in YCB_LAYOUTS else "obj"
        return p, layout
    if not p.is_dir():
        raise VtbenchError("model folder does not exist", p)
    for lay in LAYOUTS:
        f = p / lay / "textured.obj"
        if f.is_file():
            return f, lay
    if (p / "textured.obj").is_file():
        return p / "textured.obj", (p.name if p.name in YCB_LAYOUTS else "obj")
    files = sorted(f for f in p.iterdir() if f.is_file())
    for suffix in MESH_SUFFIXES:
        found = [f for f in files if f.suffix.lower() == suffix]
        if len(found) == 1:
            return found[0], (p.name if p.name in YCB_LAYOUTS else "obj")
        if len(found) > 1:
            names = ", ".join(o.name for o in found[:5])
            raise VtbenchError(f"folder holds {len(found)} {suffix} files ({names}); give the mesh file itself", p)
    subdirs = [d for d in p.iterdir() if d.is_dir() and not d.name.startswith(".")]
    if len(subdirs) == 1:  # an extraction root holding one object folder
        try:
            return find_mesh_file(subdirs[0])
        except VtbenchError:
            pass
    raise VtbenchError(
        "no mesh found: expected google_16k/textured.obj, poisson/textured.obj, tsdf/textured.obj "
        "or one textured .obj, .glb, .gltf or .ply file",
        p,
    )


def object_name_for(mesh_file: Path, layout: str) -> str:
    """Registry name of a model: the YCB object folder's name for YCB layouts, else the folder
    (or, for a loose OBJ, the file stem)."""
    if layout in YCB_LAYOUTS:
        return mesh_file.parent.parent.name if mesh_file.parent.name == layout else mesh_file.parent.name
    parent = mesh_file.parent.name
    return parent if mesh_file.stem == "textured" else mesh_file.stem


def _texture_bgr(visual, where: Path) -> np.ndarray:
    """The material's texture image as (H, W, 3) uint8 BGR: an OBJ's ``map_Kd`` image, or a
    glTF base-colour texture times its ``baseColorFactor`` (as the glTF spec defines it)."""
    mat = getattr(visual, "material", None)
    img, factor = None, None
    if mat is not None:
        img = getattr(mat, "image", None)
        if img is None:
            img = getattr(mat, "baseColorTexture", None)
            factor = getattr(mat, "baseColorFactor", None)
    if img is None:
        if where.suffix.lower() in (".glb", ".gltf"):
            factor = getattr(mat, "baseColorFactor", None) if mat is not None else None
            colour = f" (only a baseColorFactor {np.asarray(factor).ravel().tolist()})" if factor is not None else ""
            raise VtbenchError(f"untextured: the glTF material has no baseColorTexture image{colour}, and one colour"
                               " gives vision nothing to detect; export the model with its texture", where)
        raise VtbenchError("untextured: the material has no texture image (check map_Kd in the .mtl and that the image file exists)", where)
    arr = np.asarray(img.convert("RGB"), dtype=np.uint8)
    if factor is not None:
        f = np.asarray(factor, dtype=np.float64).ravel()[:3] / 255.0  # trimesh keeps it as uint8 RGBA
        if f.shape == (3,) and not np.all(f == 1.0):
            arr = np.clip(np.rint(arr * f), 0, 255).astype(np.uint8)
    return np.ascontiguousarray(arr[..., ::-1])


def _referenced_file(line: str, base: Path) -> Path:
    """The file a ``mtllib`` / ``map_Kd`` statement names, relative to ``base``: the whole
    argument if that exists (names with spaces), else its last word (after options such as
    ``-s 1 1 1``), else the file of that name in ``base`` (a path of the machine that exported
    the model, ``C:\\Users\\...\\texture.png``, as :class:`_ModelFolderResolver` finds it)."""
    arg = line.split(None, 1)[1].strip() if len(line.split(None, 1)) > 1 else ""
    whole = base / arg
    if whole.is_file() or not arg:
        return whole
    last = base / arg.split()[-1]
    if last.is_file():
        return last
    named = base / _file_name(arg)
    return named if named.is_file() else last


def _file_name(path: str) -> str:
    """The last component of ``path``, whichever separator it was written with (``\\`` or ``/``)."""
    return re.split(r"[\\/]", path.strip())[-1]


@contextmanager
def quiet_logger(logger: logging.Logger, level: int) -> Iterator[None]:
    """A library's ``logger`` shows only records of ``level`` and above while the block runs
    (trimesh logs an image it could not load with its traceback, pooch each download; pooch's
    logger is its own object, not in logging's registry: pass ``pooch.get_logger()``), and
    vtbench says what matters in its own one line."""
    old = logger.level
    logger.setLevel(level)
    try:
        yield
    finally:
        logger.setLevel(old)


def _model_folder_resolver(mesh_file: Path) -> Any:
    """A trimesh resolver for the files a mesh names (MTL, textures) relative to its folder,
    which also finds one named by a path of another machine (``C:\\scans\\tex.png``, an
    absolute path from the exporting computer) by its file name in the folder, as the
    material check (:func:`check_obj_materials`) does."""
    from trimesh.resolvers import FilePathResolver

    class _ModelFolderResolver(FilePathResolver):
        def get(self, name: str) -> bytes:
            try:
                return bytes(super().get(name))
            except (OSError, ValueError):
                return bytes(super().get(_file_name(name)))

    return _ModelFolderResolver(str(mesh_file))


def check_obj_materials(obj_file: Path) -> None:
    """Every material library an OBJ names (``mtllib``) exists, and every diffuse texture those
    libraries name (``map_Kd``) exists and is a readable image. trimesh fills a missing library
    with a 2 x 2 placeholder texture and drops an unreadable image without a word, and the
    vision estimator then has nothing to detect; VtbenchError naming the file instead."""
    with open(obj_file, encoding="utf-8", errors="replace") as f:
        libs = [ln for ln in f if ln.startswith("mtllib")]
    for ln in libs:
        mtl = _referenced_file(ln, obj_file.parent)
        if not mtl.is_file():
            raise VtbenchError(f"the material library {mtl.name!r} it names (mtllib) does not exist next to it; copy"
                               " the .mtl with its texture image into the model folder", obj_file)
        with open(mtl, encoding="utf-8", errors="replace") as f:
            maps = [ln.strip() for ln in f if ln.strip().startswith("map_Kd")]
        for m in maps:
            _check_texture_image(_referenced_file(m, mtl.parent), "map_Kd", mtl)


def check_ply_texture(ply_file: Path) -> None:
    """The texture image a PLY names in its header (``comment TextureFile NAME``, as BOP's models
    do) exists and is a readable image: trimesh puts a 2 x 2 placeholder texture in its place
    (and logs a traceback), and the model then loads with nothing for SIFT to find; VtbenchError
    naming the file instead. A name with a path of another machine is looked up in the folder."""
    names = []
    with open(ply_file, "rb") as f:
        for _ in range(200):  # the header: ASCII lines up to end_header, even in a binary PLY
            line = f.readline()
            if not line or line.strip() == b"end_header":
                break
            if line.startswith(b"comment TextureFile"):
                names.append(line.decode("utf-8", errors="replace"))
    for ln in names:
        _check_texture_image(_referenced_file(ln.replace("comment ", "", 1), ply_file.parent), "comment TextureFile",
                             ply_file, " next to it; copy the image into the model folder")


def _check_texture_image(img: Path, named_by: str, source: Path, missing_hint: str = "") -> None:
    """The texture image ``img`` that ``source`` names (by ``named_by``) exists and can be read;
    VtbenchError naming ``source`` otherwise."""
    from PIL import Image, UnidentifiedImageError

    if not img.is_file():
        raise VtbenchError(f"the texture image {img.name!r} it names ({named_by}) does not exist{missing_hint}", source)
    try:
        with Image.open(img) as im:
            im.load()
    except (OSError, UnidentifiedImageError, ValueError) as e:
        detail = " ".join(str(e).split())[:120]
        raise VtbenchError(f"the texture image {img.name!r} it names ({named_by}) cannot be read: {detail}",
                           source) from None


def load_mesh_file(mesh_file: Path) -> TexturedMesh:
    """Parse one mesh file (OBJ with its MTL and image, glTF/GLB, PLY) into a
    :class:`TexturedMesh` with per-corner UVs and vertices merged by position (so the mesh can
    be watertight across texture seams). Colours per vertex or per face (no UVs) are baked into
    a texture (:mod:`vtbench.objects.bake`)."""
    import trimesh

    kind = mesh_file.suffix.lower().lstrip(".")
    what = kind.upper()
    if kind == "obj":
        check_obj_materials(mesh_file)
    elif kind == "ply":
        check_ply_texture(mesh_file)
    # process=False keeps the per-(v, vt) vertex split trimesh makes, so visual.uv[faces] are the
    # per-corner UVs. Do NOT pass maintain_order=True: with it, trimesh 4.x keeps one UV per
    # position vertex and the UVs of shared corners come out wrong (measured on a cube).
    try:
        resolver = _model_folder_resolver(mesh_file) if kind in ("obj", "gltf", "ply") else None
        with quiet_logger(logging.getLogger("trimesh"), logging.CRITICAL):  # vtbench says what is wrong in one line
            tm = trimesh.load(mesh_file, file_type=kind, process=False, force="mesh", resolver=resolver)
    except Exception as e:  # trimesh raises many types on malformed files
        detail = " ".join(str(e).split())[:160]  # one line
        raise VtbenchError(f"cannot parse {what}: {type(e).__name__}: {detail}", mesh_file) from None
    if not isinstance(tm, trimesh.Trimesh) or len(tm.faces) == 0:
        raise VtbenchError(f"{what} holds no triangles", mesh_file)
    faces = np.asarray(tm.faces, dtype=np.int64)
    verts = np.asarray(tm.vertices, dtype=np.float64)
    visual = tm.visual
    kind_of_colour = getattr(visual, "kind", None)
    uv = getattr(visual, "uv", None)
    corner_uv: NDArray[np.floating]
    if kind_of_colour == "texture" and uv is not None and len(uv) == len(tm.vertices):
        texture = _texture_bgr(visual, mesh_file)
        corner_uv = np.asarray(uv, dtype=np.float64)[faces]  # (F, 3, 2)
    elif isinstance(visual, trimesh.visual.ColorVisuals) and kind_of_colour in ("vertex", "face"):
        if kind_of_colour == "vertex":
            rgb = np.asarray(visual.vertex_colors, dtype=np.float64)[:, :3][faces]  # (F, 3, 3)
        else:
            rgb = np.repeat(np.asarray(visual.face_colors, dtype=np.float64)[:, None, :3], 3, axis=1)
        if not np.all(np.isfinite(rgb)):
            raise VtbenchError("mesh has non-finite colours", mesh_file)
        corner_uv, texture = bake_corner_colors(rgb)
        log.info("%s: colours per %s baked into a %d x %d texture", mesh_file, kind_of_colour,
                 texture.shape[1], texture.shape[0])
    else:
        raise VtbenchError("untextured: the mesh has neither texture coordinates with an image (vt lines and "
                           "a material for OBJ) nor colours per vertex or face; give a textured model", mesh_file)
    for what_, a in (("vertex", verts), ("texture coordinate (face corner)", corner_uv.reshape(-1, 2))):
        bad = ~np.all(np.isfinite(a), axis=1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise VtbenchError(f"mesh has non-finite values: a {what_} is {a[i].tolist()} ({int(bad.sum())} of"
                               f" {len(a)} non-finite); repair or re-export the model", mesh_file)
    v, f = weld_vertices(verts, faces)
    return TexturedMesh(v, f, np.asarray(corner_uv, np.float32), texture)


def check_geometry(mesh: TexturedMesh, where: Path, layout: str) -> TexturedMesh:
    """Units checks shared by every loader, then :func:`vtbench.objects.repair.repair_mesh`
    (degenerate/duplicated faces, winding, small holes; a one-line warning says what was done).
    Returns the (repaired) mesh; raises VtbenchError for what no repair makes usable."""
    ext = mesh.extents
    if float(ext.max()) > MAX_EXTENT_M:
        longest = float(ext.max())
        # in millimetres (BOP, most CAD) or centimetres (some scanners' exports): say how long either makes it
        unit = "probably in millimetres" if longest > 30 else "in millimetres or centimetres"
        cm = "" if longest > 30 else f"; in centimetres it is {longest:.3g} cm long: --scale 0.01"
        raise VtbenchError(
            f"model extents {np.round(ext, 3).tolist()} exceed {MAX_EXTENT_M} m: the file is "
            f"{unit} (vtbench works in metres); convert it with "
            f"'vtbench objects convert MODEL OUT_FOLDER --scale 0.001' (in millimetres it is {longest / 10:.3g} cm"
            f" long){cm}",
            where,
        )
    if not float(ext.min()) > 0:
        raise VtbenchError(f"model is flat or empty (extents {ext.tolist()} m)", where)
    try:
        rep = repair_mesh(mesh.vertices, mesh.faces, mesh.uv, where=where)
    except VtbenchError as e:
        hint = {
            "tsdf": "; try the poisson layout of the YCB berkeley meshes (watertight)",
            "poisson": "; try the google_16k scan",
        }.get(layout, "")
        raise VtbenchError(f"{e.args[0]} ({layout} layout){hint}", where) from None
    if rep.changed or rep.non_manifold_edges or rep.pinched_vertices:
        log.warning("%s: mesh repaired: %s", where, rep.summary())
    tex = np.asarray(mesh.texture)  # (H, W, 3) uint8 BGR
    if tex.size and int((tex.max(axis=(0, 1)).astype(int) - tex.min(axis=(0, 1))).max()) <= 2:  # one colour
        log.warning("%s: the model is one colour (BGR %s): vision finds nothing to detect or track on it; only touch"
                    " can estimate its pose (give it its texture to use vision)", where, tex[0, 0].tolist())
    if not rep.changed:
        return mesh
    if rep.uv is None:  # repair keeps the per-corner uv it is given
        raise RuntimeError("mesh repair dropped the texture coordinates")
    return TexturedMesh(rep.vertices, rep.faces, rep.uv, mesh.texture)


def load_model_dir(
    path: str | Path, *, name: str | None = None, symmetric: bool | None = None
) -> ObjectModel:
    """Load a model folder (see module docstring) into an :class:`ObjectModel`.

    ``name`` defaults to the object folder's name; ``symmetric`` (ADD-S) defaults to True only
    for the YCB ids in :data:`YCB_SYMMETRIC`.
    """
    mesh_file, layout = find_mesh_file(path)
    mesh = check_geometry(load_mesh_file(mesh_file), mesh_file, layout)
    obj_name = name or object_name_for(mesh_file, layout)
    is_ycb = layout in YCB_LAYOUTS or bool(_YCB_ID.match(obj_name))
    axis = YCB_SYMMETRIC.get(obj_name)
    sym = (obj_name in YCB_SYMMETRIC) if symmetric is None else bool(symmetric)
    return ObjectModel(
        name=obj_name,
        mesh=mesh,
        source="ycb" if is_ycb else "obj",
        symmetric=sym,
        symmetry_axis=axis,
        model_dir=mesh_file.parent,
        description=f"{layout} model from {mesh_file}",
        credit=YCB_CREDIT if is_ycb else None,
    )


def export_obj_folder(mesh: TexturedMesh, folder: str | Path) -> Path:
    """Write ``mesh`` as ``folder/textured.obj`` + ``textured.mtl`` + a PNG texture (via
    trimesh's OBJ exporter; vertices are split per face corner). Returns ``folder``."""
    import cv2
    import trimesh
    from PIL import Image

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    n = mesh.n_faces
    image = Image.fromarray(cv2.cvtColor(np.ascontiguousarray(mesh.texture), cv2.COLOR_BGR2RGB))
    mat = trimesh.visual.material.SimpleMaterial(image=image, name="material_0")
    vis = trimesh.visual.TextureVisuals(uv=mesh.uv.reshape(-1, 2).astype(np.float64), material=mat)
    tm = trimesh.Trimesh(mesh.vertices[mesh.faces].reshape(-1, 3), np.arange(3 * n).reshape(-1, 3),
                         visual=vis, process=False)
    obj_text, files = trimesh.exchange.obj.export_obj(tm, include_texture=True, return_texture=True,
                                                      mtl_name="textured.mtl")
    (folder / "textured.obj").write_text(obj_text)
    for fname, data in files.items():
        (folder / fname).write_bytes(data)
    return folder


def convert_model(src: str | Path, out: str | Path, *, scale: float = 1.0) -> ObjectModel:
    """Load the model at ``src`` (any layout or format :func:`find_mesh_file` accepts), scale
    its vertices by ``scale`` (0.001: millimetres to metres), repair it as every loader does and
    write it as a textured OBJ folder ``out`` (which must not exist or be empty; written in a
    temporary sibling and renamed, so a failed conversion leaves nothing). Returns the model
    loaded back from ``out``."""
    import shutil
    import tempfile

    if not (np.isfinite(scale) and scale > 0):
        raise VtbenchError(f"--scale must be a positive number, got {scale}")
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise VtbenchError("output exists and is not an empty folder; give a new folder", out)
    mesh_file, layout = find_mesh_file(src)
    mesh = load_mesh_file(mesh_file)
    if scale != 1.0:
        mesh = TexturedMesh(mesh.vertices * float(scale), mesh.faces, mesh.uv, mesh.texture)
    mesh = check_geometry(mesh, mesh_file, layout)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        export_obj_folder(mesh, tmp)
        if out.exists():
            out.rmdir()
        tmp.rename(out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    return load_model_dir(out)
