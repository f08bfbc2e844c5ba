"""Mesh repair of scan-like defects (pinched vertices, non-manifold edges, a small hole,
duplicated and inconsistently wound faces) and signed distances on the repaired mesh."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from vtbench.errors import VtbenchError
from vtbench.objects.model import weld_vertices
from vtbench.objects.repair import edge_counts, is_closed, repair_mesh

# three boxes (m): A and B share one edge (edges shared by four faces), C touches B at a
# single corner (a pinched vertex); the union is the analytic solid
BOXES = (((0.0, 0.0, 0.0), (0.04, 0.04, 0.04)),
         ((0.04, 0.04, 0.0), (0.08, 0.08, 0.04)),
         ((0.08, 0.08, 0.04), (0.11, 0.11, 0.07)))


def _grid_box(lo, hi, n: int = 3) -> np.ndarray:
    """Triangles (T, 3, 3) of a box, each face an n x n grid of quads, counter-clockwise."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    tris = []
    for ax in range(3):
        for side in (0, 1):
            u, w = [k for k in range(3) if k != ax]
            s = np.linspace(0, 1, n + 1)
            for i in range(n):
                for j in range(n):
                    quad = []
                    for a, b in ((i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)):
                        p = np.empty(3)
                        p[ax] = hi[ax] if side else lo[ax]
                        p[u] = lo[u] + s[a] * (hi[u] - lo[u])
                        p[w] = lo[w] + s[b] * (hi[w] - lo[w])
                        quad.append(p)
                    q = np.array(quad)
                    outward = np.zeros(3)
                    outward[ax] = 1 if side else -1
                    if np.dot(np.cross(q[1] - q[0], q[2] - q[0]), outward) < 0:
                        q = q[::-1]
                    tris += [q[[0, 1, 2]], q[[0, 2, 3]]]
    return np.array(tris)


def scan_like_mesh(seed: int = 0):
    """The three boxes welded, with two triangles of A's top removed (a small hole), 40 faces
    duplicated and a third of the faces wound the other way. Returns (V, F)."""
    rng = np.random.default_rng(seed)
    tris = np.concatenate([_grid_box(lo, hi) for lo, hi in BOXES])
    v, f = weld_vertices(tris.reshape(-1, 3), np.arange(len(tris) * 3).reshape(-1, 3))
    f = f.astype(np.int64)
    c = v[f].mean(axis=1)
    top_a = np.flatnonzero((np.abs(c[:, 2] - 0.04) < 1e-9) & (c[:, 0] < 0.04) & (c[:, 1] < 0.04))
    hole = top_a[:2]  # the two triangles of one quad
    f = np.delete(f, hole, axis=0)
    f = np.concatenate([f, f[rng.choice(len(f), 40, replace=False)]])
    flip = rng.random(len(f)) < 1 / 3
    f[flip] = f[flip][:, ::-1]
    return v, f


def inside_solid(p: np.ndarray) -> np.ndarray:
    inside = np.zeros(len(p), bool)
    for lo, hi in BOXES:
        inside |= np.all((p > lo) & (p < hi), axis=1)
    return inside


def test_scan_like_mesh_has_the_defects():
    v, f = scan_like_mesh()
    _, cnt, _ = edge_counts(f)
    assert np.any(cnt == 1)  # the hole
    assert np.any(cnt > 2)  # shared edge and duplicates
    assert not is_closed(f)


def test_repair_closes_and_orients():
    v, f = scan_like_mesh()
    r = repair_mesh(v, f)
    assert is_closed(r.faces)
    assert r.non_manifold_edges == 3  # the A-B edge, 3 grid segments
    assert r.pinched_vertices >= 1  # B-C corner (and the A-B edge's end points)
    text = r.summary()
    assert "duplicated" in text and "re-wound" in text and "filled 1 holes" in text
    tri = r.vertices[r.faces]
    vol = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6
    want = sum(np.prod(np.subtract(hi, lo)) for lo, hi in BOXES)
    assert vol == pytest.approx(want, rel=1e-9)  # outward, hole filled flat


def test_signed_distance_sign_matches_the_solid(tmp_path, caplog):
    """Must-show of issue 15: the scan-like mesh loads through the model folder loader (one
    warning line) and the signed distance's sign agrees with the analytic solid at 10k points."""
    import objects_factory as of

    from vtbench.objects.ycb import export_obj_folder, load_model_dir
    from vtbench.render.mesh import TexturedMesh
    from vtbench.sim.grasp import ObjectSDF
    from vtbench.tactile.sdf import make_sdf

    v, f = scan_like_mesh()
    uv = np.full((len(f), 3, 2), 0.5, np.float32)
    mesh = TexturedMesh(v, f.astype(np.int32), uv, of.cube_texture())
    export_obj_folder(mesh, tmp_path / "004_scan" / "google_16k")
    with caplog.at_level(logging.WARNING):
        m = load_model_dir(tmp_path / "004_scan" / "google_16k")
    lines = [r.getMessage() for r in caplog.records if "repaired" in r.getMessage()]
    assert len(lines) == 1 and "\n" not in lines[0] and "filled 1 holes" in lines[0]
    assert m.name == "004_scan"
    tm = m.trimesh()
    rng = np.random.default_rng(7)
    P = rng.uniform(-0.01, 0.12, (10_000, 3))
    truth = inside_solid(P)
    for sdf in (ObjectSDF(tm), make_sdf("open3d", m)):
        d = np.asarray(sdf(P))
        agree = np.mean((d < 0) == truth)
        assert agree >= 0.999, f"{type(sdf).__name__}: {agree:.4%}"


def test_refuses_a_missing_side():
    v, f = scan_like_mesh()
    c = v[f].mean(axis=1)
    f = f[~(np.abs(c[:, 2]) < 1e-9)]  # the whole bottom of A and B (16 cm around each)
    repair_mesh(v, f)  # within the object's 17 cm diagonal: filled
    with pytest.raises(VtbenchError, match="open edges that no repair closes") as e:
        repair_mesh(v, f, max_hole_fraction=0.5, where="scan.obj")
    assert "scan.obj" in str(e.value) and "16.0 cm around" in str(e.value)


def test_scan_like_box_loads_like_a_scan(tmp_path, caplog):
    """The scan-like test objects: about 16k triangles, rounded and bulging, with export defects
    that the loader repairs (one warning line)."""
    from vtbench.objects.scanlike import scan_box, write_scan_folder
    from vtbench.objects.ycb import load_model_dir

    m = scan_box("901_small_box_scan", (0.03, 0.04, 0.05), seed=1)
    assert 14_000 < m.n_triangles < 19_000
    assert not is_closed(m.mesh.faces)  # the hole and the duplicates are there
    folder = write_scan_folder(m, tmp_path)
    with caplog.at_level(logging.WARNING):
        back = load_model_dir(folder)
    assert back.name == "901_small_box_scan"
    assert is_closed(back.mesh.faces)
    msg = " ".join(r.getMessage() for r in caplog.records)
    assert "duplicated" in msg and "filled 1 holes" in msg and "re-wound" in msg
    # rounded edges: no vertex at the carton's sharp corner
    v = back.mesh.vertices
    corner = 0.5 * (v.max(axis=0) - v.min(axis=0))
    assert np.min(np.linalg.norm(np.abs(v) - corner, axis=1)) > 0.0005
