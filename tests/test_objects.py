"""Object models: procedural stand-ins, model-folder loaders, registry, CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import objects_factory as of
import pytest

from vtbench.errors import VtbenchError
from vtbench.objects import YCB_CREDIT, get_object, list_objects
from vtbench.objects.model import ObjectModel, max_vertex_distance, weld_vertices
from vtbench.objects.procedural import CHIPS_CAN_DIAMETER, CHIPS_CAN_HEIGHT, CRACKER_BOX_SIZE
from vtbench.objects.ycb import find_mesh_file, load_model_dir
from vtbench.render.mesh import TexturedMesh


def _signed_volume(mesh: TexturedMesh) -> float:
    t = mesh.vertices[mesh.faces]
    return float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6.0)


def _uv_signed_areas(mesh: TexturedMesh) -> np.ndarray:
    uv = mesh.uv.astype(float)
    e1, e2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
    return 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])


def _sample_texture(mesh: TexturedMesh, uv: np.ndarray) -> np.ndarray:
    """Nearest texel (BGR) at OBJ UVs (N, 2)."""
    H, W = mesh.texture.shape[:2]
    col = np.clip(np.round(uv[:, 0] * (W - 1)).astype(int), 0, W - 1)
    row = np.clip(np.round((1 - uv[:, 1]) * (H - 1)).astype(int), 0, H - 1)
    return mesh.texture[row, col]


# ------------------------------------------------------------------ stand-ins
@pytest.fixture(scope="module")
def box() -> ObjectModel:
    return get_object("cracker_box")


@pytest.fixture(scope="module")
def can() -> ObjectModel:
    return get_object("chips_can")


def test_cracker_box_geometry(box):
    assert box.source == "procedural" and box.name == "cracker_box"
    np.testing.assert_allclose(box.extents, CRACKER_BOX_SIZE, atol=1e-12)
    np.testing.assert_allclose(box.mesh.bounds.mean(axis=0), 0, atol=1e-12)  # origin at centre
    assert box.diameter == pytest.approx(math.sqrt(sum(x * x for x in CRACKER_BOX_SIZE)), rel=1e-12)
    tm = box.trimesh()
    assert tm.is_watertight and tm.is_winding_consistent
    assert tm.volume == pytest.approx(np.prod(CRACKER_BOX_SIZE), rel=1e-9)
    assert _signed_volume(box.mesh) == pytest.approx(np.prod(CRACKER_BOX_SIZE), rel=1e-9)  # outward
    assert box.symmetric is False
    assert box.trimesh() is tm  # cached


def test_chips_can_geometry(can):
    R, H = CHIPS_CAN_DIAMETER / 2, CHIPS_CAN_HEIGHT
    np.testing.assert_allclose(can.extents, [2 * R, 2 * R, H], atol=1e-12)
    r = np.hypot(can.mesh.vertices[:, 0], can.mesh.vertices[:, 1])
    assert r.max() == pytest.approx(R, abs=1e-12)
    tm = can.trimesh()
    assert tm.is_watertight
    n = 96  # volume of the inscribed 96-gon prism
    assert _signed_volume(can.mesh) == pytest.approx(0.5 * n * R * R * math.sin(2 * math.pi / n) * H, rel=1e-9)
    assert can.symmetric is True and can.symmetry_axis == (0.0, 0.0, 1.0)
    assert can.diameter == pytest.approx(math.hypot(2 * R, H), rel=1e-9)


@pytest.mark.parametrize("name", ["cracker_box", "chips_can"])
def test_standin_textures_not_mirrored_and_in_range(name):
    m = get_object(name)
    assert m.mesh.texture.shape[0] >= 2000 or m.mesh.texture.shape[1] >= 2000
    # faces are counter-clockwise from outside; a non-mirrored texture keeps UV triangles CCW
    assert np.all(_uv_signed_areas(m.mesh) > 0)
    assert m.mesh.uv.min() >= 0 and m.mesh.uv.max() <= 1
    assert not m.mesh.texture.flags.writeable  # shared model: read-only


def test_cracker_box_front_shows_the_logo_banner(box):
    """The front (+x) face's upper part is the yellow logo banner of the texture generator."""
    mesh = box.mesh
    t = mesh.vertices[mesh.faces]
    cent = t.mean(axis=1)
    front = np.flatnonzero(np.isclose(t[:, :, 0], CRACKER_BOX_SIZE[0] / 2).all(axis=1) & (cent[:, 2] > 0.07))
    colours = _sample_texture(mesh, mesh.uv[front].mean(axis=1)).astype(int)
    yellow = (colours[:, 2] > 200) & (colours[:, 1] > 170) & (colours[:, 0] < 120)  # BGR
    assert yellow.mean() > 0.3
    back = np.flatnonzero(np.isclose(t[:, :, 0], -CRACKER_BOX_SIZE[0] / 2).all(axis=1) & (cent[:, 2] > 0.07))
    colours_b = _sample_texture(mesh, mesh.uv[back].mean(axis=1)).astype(int)
    assert ((colours_b[:, 2] > 200) & (colours_b[:, 1] > 170) & (colours_b[:, 0] < 120)).mean() < yellow.mean()


def test_standins_are_deterministic():
    from vtbench.objects.procedural import make_chips_can

    a, b = make_chips_can(), make_chips_can()
    assert a.content_hash == b.content_hash == get_object("chips_can").content_hash
    assert make_chips_can(seed=7).content_hash != a.content_hash


def test_sample_surface_points(box):
    p1, p2 = box.sample_surface_points(20000, seed=3), box.sample_surface_points(20000, seed=3)
    np.testing.assert_array_equal(p1, p2)
    assert not np.array_equal(p1, box.sample_surface_points(20000, seed=4))
    half = np.array(CRACKER_BOX_SIZE) / 2
    rel = np.abs(p1) / half
    assert np.all(rel <= 1 + 1e-9)
    assert np.allclose(rel.max(axis=1), 1, atol=1e-9)  # every point lies on a face
    # area weighting: the fraction on the two large x faces is their share of the area
    dx, dy, dz = CRACKER_BOX_SIZE
    expect = dy * dz / (dy * dz + dx * dz + dx * dy)
    on_x = np.isclose(rel[:, 0], 1, atol=1e-9).mean()
    assert on_x == pytest.approx(expect, abs=0.015)


def test_weld_and_diameter_helpers(rng):
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1e-9, 0, 0], [1, 1e-10, 0], [1, 1, 0]], float)
    f = np.array([[0, 1, 2], [3, 5, 4]])
    nv, nf = weld_vertices(v, f)
    assert len(nv) == 4
    np.testing.assert_array_equal(nf, [[0, 1, 2], [0, 3, 1]])
    pts = rng.normal(size=(300, 3))
    brute = np.linalg.norm(pts[:, None] - pts[None], axis=2).max()
    assert max_vertex_distance(pts) == pytest.approx(brute, rel=1e-12)


# ------------------------------------------------------------------ loaders
def test_load_google_layout_keeps_per_corner_uvs(tmp_path):
    obj = of.write_ycb_google(tmp_path, "003_cracker_box", size=0.05)
    for p in (obj, obj / "google_16k", obj / "google_16k" / "textured.obj", tmp_path):
        m = load_model_dir(p)
        assert m.name == "003_cracker_box" and m.source == "ycb" and m.credit == YCB_CREDIT
        assert m.model_dir == obj / "google_16k"
    _check_cube(m)
    assert m.symmetric is False


def _check_cube(m: ObjectModel) -> None:
    """The factory's 5 cm cube: merged, closed, and each triangle's texture colour that of the
    face it lies on (the writers are independent of the loader)."""
    np.testing.assert_allclose(m.extents, [0.05] * 3, atol=1e-6)
    assert len(m.mesh.vertices) == 8 and m.n_triangles == 12  # merged by position across seams
    assert m.trimesh().is_watertight
    t = m.mesh.vertices[m.mesh.faces]
    normals = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    got = _sample_texture(m.mesh, m.mesh.uv.mean(axis=1))
    for n, c in zip(normals, got):
        k = int(np.argmax(np.abs(n)))
        face = ("+" if n[k] > 0 else "-") + "xyz"[k]
        assert tuple(int(x) for x in c) == of.FACE_COLORS[face]
    assert np.all(_uv_signed_areas(m.mesh) > 0)


def test_load_bop_ply_and_glb(tmp_path):
    """A BOP-style textured PLY (written by hand: per-vertex texture_u/v, ``comment
    TextureFile``) and the cube re-exported as GLB by trimesh load as the OBJ does."""
    ply = of.write_ply_bop(tmp_path / "bop" / "models")
    for p in (ply, ply.parent):  # the file, or a folder holding one PLY
        m = load_model_dir(p)
        assert m.name == "obj_000001" and m.source == "obj"
        _check_cube(m)
    cube = load_model_dir(of.write_cube_folder(tmp_path / "cube"))
    import trimesh
    from PIL import Image

    def glb(factor: list[int], folder: str) -> ObjectModel:
        mat = trimesh.visual.material.PBRMaterial(baseColorTexture=Image.fromarray(of.cube_texture()[..., ::-1]),
                                                  baseColorFactor=factor)
        tm = trimesh.Trimesh(cube.mesh.vertices[cube.mesh.faces].reshape(-1, 3), np.arange(36).reshape(-1, 3),
                             visual=trimesh.visual.TextureVisuals(uv=cube.mesh.uv.reshape(-1, 2), material=mat),
                             process=False)
        (tmp_path / folder).mkdir()
        tm.export(tmp_path / folder / "cube.glb")
        return load_model_dir(tmp_path / folder)

    _check_cube(glb([255, 255, 255, 255], "glb"))
    half = glb([255, 128, 0, 255], "glb_factor")  # glTF: the colour is the texture times the factor (RGB)
    want = np.rint(of.cube_texture() * (np.array([0, 128, 255]) / 255.0))  # BGR
    np.testing.assert_array_equal(half.mesh.texture, want.astype(np.uint8))


def test_vertex_colours_are_baked_into_a_texture(tmp_path):
    """Colours per vertex (a hand-written PLY): at every face corner the texture holds the
    vertex's colour exactly, and at a face's centroid the mean of its corners' (bilinear lookup,
    as the renderer does; +-1 for rounding)."""
    m = load_model_dir(of.write_ply_vertex_colors(tmp_path / "scan"))
    assert m.trimesh().is_watertight and m.n_triangles == 12
    H, W = m.mesh.texture.shape[:2]

    def bilinear(uv: np.ndarray) -> np.ndarray:
        x, y = uv[:, 0] * W - 0.5, (1 - uv[:, 1]) * H - 0.5
        x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
        fx, fy = (x - x0)[:, None], (y - y0)[:, None]
        t = m.mesh.texture.astype(float)
        return ((1 - fx) * (1 - fy) * t[y0, x0] + fx * (1 - fy) * t[y0, x0 + 1]
                + (1 - fx) * fy * t[y0 + 1, x0] + fx * fy * t[y0 + 1, x0 + 1])

    corners = m.mesh.vertices[m.mesh.faces] / 0.025  # (F, 3, 3) in {-1, 1}
    want = np.array([[of.vertex_rgb(tuple(int(round(c)) for c in p))[::-1] for p in f] for f in corners], float)
    got = bilinear(m.mesh.uv.reshape(-1, 2).astype(float)).reshape(-1, 3, 3)
    np.testing.assert_allclose(got, want, atol=1e-3)  # UVs are float32
    np.testing.assert_allclose(bilinear(m.mesh.uv.mean(axis=1).astype(float)), want.mean(axis=1), atol=1.0)
    assert np.all(_uv_signed_areas(m.mesh) != 0)


def test_a_one_colour_model_loads_with_a_warning_that_vision_cannot_use_it(tmp_path, caplog):
    """A scan exported with one colour per vertex, all the same (no texture captured): it loads
    (touch can use it) with a one-line warning naming the file and the colour; a coloured one
    gives none."""
    import logging

    ply = of.write_ply_vertex_colors(tmp_path / "plain")
    lines = ply.read_text().splitlines()
    start = lines.index("end_header") + 1
    for i in range(start, start + 8):  # the 8 vertices: x y z r g b
        lines[i] = " ".join(lines[i].split()[:3] + ["128", "128", "128"])
    ply.write_text("\n".join(lines) + "\n")
    with caplog.at_level(logging.WARNING):
        m = load_model_dir(ply)
    assert m.n_triangles == 12
    warned = [r.getMessage() for r in caplog.records if "one colour" in r.getMessage()]
    assert len(warned) == 1 and "scan.ply" in warned[0] and "[128, 128, 128]" in warned[0]
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        load_model_dir(of.write_ply_vertex_colors(tmp_path / "coloured"))
    assert not [r for r in caplog.records if "one colour" in r.getMessage()]


def test_mesh_file_of_another_kind_is_refused(tmp_path):
    (tmp_path / "m.stl").write_text("solid x\nendsolid x\n")
    with pytest.raises(VtbenchError, match=r"not a mesh file \(\.stl\)"):
        find_mesh_file(tmp_path / "m.stl")


def test_load_berkeley_and_plain_layouts(tmp_path):
    obj = of.write_ycb_berkeley(tmp_path, "001_chips_can")
    m = load_model_dir(obj)
    assert m.model_dir == obj / "poisson"  # poisson preferred over tsdf
    assert m.symmetric is True and m.symmetry_axis == (0.0, 0.0, 1.0)
    with pytest.raises(VtbenchError, match="no repair closes.*poisson"):
        load_model_dir(obj / "tsdf")
    plain = of.write_cube_folder(tmp_path / "mug", image_name="wood.png", obj_name="mug.obj")
    m2 = load_model_dir(plain)
    assert m2.name == "mug" and m2.source == "obj" and m2.credit is None
    np.testing.assert_allclose(m2.extents, [0.05] * 3, atol=1e-9)


@pytest.mark.parametrize(
    "kwargs, match, named",
    [
        ({"with_vt": False}, "untextured", "textured.obj"),
        ({"with_image": False}, "texture image 'texture_map.png' it names .map_Kd. does not exist", "textured.mtl"),
        ({"drop_face": "+x"}, "open edges that no repair closes", "textured.obj"),
        ({"size": 50.0}, "millimetres", "textured.obj"),
    ],
)
def test_loader_defects(tmp_path, kwargs, match, named):
    of.write_cube_folder(tmp_path / "bad", **kwargs)
    with pytest.raises(VtbenchError, match=match) as e:
        load_model_dir(tmp_path / "bad")
    assert named in str(e.value)  # names the file


def test_missing_or_unreadable_material_files_are_named(tmp_path):
    """trimesh puts a 2 x 2 placeholder texture in place of a missing .mtl (the model then
    loads with 3 SIFT keypoints and vision never detects it) and drops an unreadable image."""
    no_mtl = of.write_cube_folder(tmp_path / "no_mtl")
    (no_mtl / "textured.mtl").unlink()
    with pytest.raises(VtbenchError, match="material library 'textured.mtl' it names .mtllib. does not exist"):
        load_model_dir(no_mtl)
    bad_png = of.write_cube_folder(tmp_path / "bad_png")
    (bad_png / "texture_map.png").write_bytes(b"not a png")
    with pytest.raises(VtbenchError, match="'texture_map.png' it names .map_Kd. cannot be read") as e:
        load_model_dir(bad_png)
    assert "textured.mtl" in str(e.value)


def test_export_then_load_roundtrip(tmp_path):
    from vtbench.objects.ycb import export_obj_folder

    m = load_model_dir(of.write_cube_folder(tmp_path / "cube"))
    back = load_model_dir(export_obj_folder(m.mesh, tmp_path / "exported"))
    assert back.n_triangles == m.n_triangles and len(back.mesh.vertices) == 8
    np.testing.assert_allclose(back.mesh.vertices[back.mesh.faces], m.mesh.vertices[m.mesh.faces], atol=1e-6)
    np.testing.assert_allclose(back.mesh.uv, m.mesh.uv, atol=1e-6)
    np.testing.assert_array_equal(back.mesh.texture, m.mesh.texture)
    assert back.content_hash != "" and back.trimesh().is_watertight


def test_folder_without_mesh(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(VtbenchError, match="no mesh found"):
        find_mesh_file(tmp_path / "empty")
    with pytest.raises(VtbenchError, match="does not exist"):
        find_mesh_file(tmp_path / "missing")


# ------------------------------------------------------------------ registry
def test_registry_names_paths_and_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("VTBENCH_HOME", str(tmp_path / "home"))
    with pytest.raises(VtbenchError, match="unknown object 'nope'.*cracker_box, chips_can"):
        get_object("nope")
    with pytest.raises(VtbenchError, match="objects fetch 003_cracker_box"):
        get_object("003_cracker_box")
    infos = {i.name: i for i in list_objects()}
    assert infos["cracker_box"].available and not infos["003_cracker_box"].available
    of.write_ycb_google(tmp_path / "home" / "objects", "003_cracker_box", size=0.04)
    m = get_object("003_cracker_box")
    assert m.source == "ycb" and m.extents[0] == pytest.approx(0.04)
    assert get_object("003_cracker_box") is m  # parsed once
    infos = {i.name: i for i in list_objects()}
    assert infos["003_cracker_box"].cached and infos["003_cracker_box"].paper_name == "Cheez-it box"
    # a path, and an explicit model_dir with a name
    p = of.write_cube_folder(tmp_path / "thing")
    assert get_object(str(p)).name == "thing"
    assert get_object("my_thing", model_dir=p).name == "my_thing"


def test_a_trials_model_dir_is_found_from_any_working_directory(tmp_path, monkeypatch):
    """meta.json's relative object.model_dir is relative to the trial folder (a dataset moved
    with its models); where nothing is there, relative to the working directory (older trials)."""
    from trialfactory import make_trial

    from vtbench.io.trial import check_trial_object, load_trial

    of.write_cube_folder(tmp_path / "ds" / "models" / "cube")
    trial = make_trial(tmp_path / "ds" / "t1")
    meta = json.loads((trial / "meta.json").read_text())
    meta["object"] = {"name": "my_cube", "model_dir": "../models/cube"}
    (trial / "meta.json").write_text(json.dumps(meta))
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")
    t = load_trial(trial)
    assert t.model_dir == trial / "../models/cube"
    check_trial_object(t)
    assert get_object(t.meta.object.name, model_dir=t.model_dir).name == "my_cube"  # as TrialContext.obj loads it
    meta["object"]["model_dir"] = "models/cube"  # as an older `sim --object-dir models/cube` wrote it
    (trial / "meta.json").write_text(json.dumps(meta))
    monkeypatch.chdir(tmp_path / "ds")
    assert load_trial(trial).model_dir.resolve() == (tmp_path / "ds" / "models" / "cube").resolve()


# ------------------------------------------------------------------ views and CLI
def test_view_pose_looks_at_the_object():
    from vtbench.objects.views import default_camera, view_pose
    from vtbench.render.camera import project

    cam = default_camera()
    T = view_pose(0.5, 30.0, 20.0)
    uv = project(cam, T, np.array([[0, 0, 0], [0, 0, 0.05]]))
    np.testing.assert_allclose(uv[0], [cam.K[0, 2], cam.K[1, 2]], atol=1e-9)
    assert uv[1, 1] < uv[0, 1]  # object +z is up in the image
    assert np.linalg.norm(np.linalg.inv(T)[:3, 3]) == pytest.approx(0.5)


def test_cli_list_and_show(tmp_path, monkeypatch, capsys):
    from vtbench.cli.main import main

    monkeypatch.setenv("VTBENCH_HOME", str(tmp_path / "home"))
    of.write_ycb_google(tmp_path / "home" / "objects", "003_cracker_box", size=0.06)
    assert main(["objects", "list"]) == 0
    out = capsys.readouterr().out
    assert "cracker_box" in out and "003_cracker_box" in out and "6.0 x 6.0 x 6.0" in out
    png = tmp_path / "v.png"
    assert main(["objects", "show", "003_cracker_box", "--json", "--render", str(png)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["extents_cm"] == [6.0, 6.0, 6.0] and info["triangles"] == 12 and info["watertight"]
    assert info["credit"] == YCB_CREDIT and png.is_file()
    import cv2

    img = cv2.imread(str(png))
    assert img.shape == (960, 1280, 3) and img.reshape(-1, 3).std(axis=0).max() > 10
    assert main(["objects", "show", "nope"]) == 2
    assert "unknown object" in capsys.readouterr().err


@pytest.mark.slow
def test_standin_sift_keypoints():
    from vtbench.objects.views import render_views

    for name in ("cracker_box", "chips_can"):
        rep = render_views(get_object(name), distance=0.5)
        assert min(rep.keypoints[:3]) > 150, (name, rep.keypoints)


def test_top_tag_mount_lies_on_the_top_face():
    from vtbench.objects.procedural import top_tag_mount

    T = top_tag_mount("cracker_box", 0.05)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)
    np.testing.assert_allclose(T[:3, 2], [0, 0, -1])  # tag z points into the box
    s = 0.025  # tag corners (tag frame) land on the top face, inside it
    corners = np.array([[-s, -s, 0, 1], [s, -s, 0, 1], [s, s, 0, 1], [-s, s, 0, 1]]) @ T.T
    np.testing.assert_allclose(corners[:, 2], CRACKER_BOX_SIZE[2] / 2)
    assert np.all(np.abs(corners[:, 0]) < CRACKER_BOX_SIZE[0] / 2)
    with pytest.raises(VtbenchError, match="does not fit"):
        top_tag_mount("chips_can", 0.07)


def test_convert_a_model_in_millimetres(tmp_path, capsys):
    """A BOP model in millimetres is refused with the command that converts it, and that
    command writes a textured OBJ folder in metres that loads as the original cube."""
    from vtbench.cli.main import main

    ply = of.write_ply_bop(tmp_path / "models", size=50.0)
    with pytest.raises(VtbenchError, match="millimetres.*objects convert"):
        load_model_dir(ply)
    assert main(["objects", "convert", str(ply), str(tmp_path / "cube_m"), "--scale", "0.001"]) == 0
    m = load_model_dir(tmp_path / "cube_m")
    assert m.name == "cube_m"
    _check_cube(m)
    capsys.readouterr()
    assert main(["objects", "convert", str(ply), str(tmp_path / "cube_m"), "--scale", "0.001"]) == 2  # exists
    assert main(["objects", "convert", str(ply), str(tmp_path / "other"), "--scale", "-1"]) == 2
    assert "--scale must be a positive number" in capsys.readouterr().err
    assert not (tmp_path / "other").exists()


def test_a_texture_named_by_the_exporting_machines_path_is_found_in_the_folder(tmp_path):
    """Scans exported on Windows name their texture ``C:\\Users\\...\\texture_map.png`` (map_Kd):
    the file of that name beside the MTL is the texture (it was refused as missing, and
    trimesh alone left the model without it)."""
    folder = of.write_cube_folder(tmp_path / "scan")
    mtl = folder / "textured.mtl"
    mtl.write_text(mtl.read_text().replace("map_Kd texture_map.png", "map_Kd C:\\Users\\lab\\scans\\texture_map.png"))
    m = load_model_dir(folder)
    ref = load_model_dir(of.write_cube_folder(tmp_path / "ref"))
    assert m.texture_size == ref.texture_size and np.array_equal(m.mesh.texture, ref.mesh.texture)


def test_a_nan_vertex_is_quoted(tmp_path):
    folder = of.write_cube_folder(tmp_path / "nan")
    obj = folder / "textured.obj"
    lines = obj.read_text().splitlines()
    i = next(k for k, ln in enumerate(lines) if ln.startswith("v "))
    lines[i] = "v nan 0.025 0.025"
    obj.write_text("\n".join(lines) + "\n")
    with pytest.raises(VtbenchError, match=r"non-finite values: a vertex is \[nan, 0.025, 0.025\]") as e:
        load_model_dir(folder)
    assert "textured.obj" in str(e.value)


def test_a_gltf_with_one_colour_and_no_texture_is_refused_as_gltf(tmp_path):
    """The message spoke of map_Kd and the .mtl, which a glTF has not."""
    import trimesh

    cube = load_model_dir(of.write_cube_folder(tmp_path / "cube"))
    mat = trimesh.visual.material.PBRMaterial(baseColorFactor=[200, 30, 30, 255])
    tm = trimesh.Trimesh(cube.mesh.vertices[cube.mesh.faces].reshape(-1, 3), np.arange(36).reshape(-1, 3),
                         visual=trimesh.visual.TextureVisuals(uv=cube.mesh.uv.reshape(-1, 2), material=mat),
                         process=False)
    (tmp_path / "red").mkdir()
    tm.export(tmp_path / "red" / "cube.glb")
    with pytest.raises(VtbenchError, match=r"glTF material has no baseColorTexture image \(only a baseColorFactor"
                                           r" \[200, 30, 30, 255\]\)") as e:
        load_model_dir(tmp_path / "red")
    assert "cube.glb" in str(e.value) and "map_Kd" not in str(e.value)


def test_a_model_in_centimetres_is_told_both_scales(tmp_path):
    """A 21-unit model is 2.1 cm in millimetres or 21 cm in centimetres: the message gave only
    --scale 0.001, which made an in-hand object two centimetres long."""
    folder = of.write_cube_folder(tmp_path / "cm", size=21.0)
    with pytest.raises(VtbenchError, match=r"in millimetres it is 2.1 cm long\); in centimetres it is 21 cm long:"
                                           r" --scale 0.01"):
        load_model_dir(folder)


def test_a_ply_without_its_texture_image_is_refused(tmp_path):
    """A BOP PLY copied without its PNG loaded with trimesh's 2 x 2 placeholder texture (and a
    traceback in the log); a TextureFile with another machine's path is found in the folder."""
    missing = of.write_ply_bop(tmp_path / "missing")
    (missing.parent / "obj_000001.png").unlink()
    with pytest.raises(VtbenchError, match="texture image 'obj_000001.png' it names .comment TextureFile. does not"
                                           " exist") as e:
        load_model_dir(missing)
    assert "obj_000001.ply" in str(e.value)
    win = of.write_ply_bop(tmp_path / "win")
    win.write_text(win.read_text().replace("TextureFile obj_000001.png", "TextureFile D:\\bop\\models\\obj_000001.png"))
    _check_cube(load_model_dir(win))
