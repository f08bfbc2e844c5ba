"""The three signed-distance backends agree (box and cylinder, near and away from the surface),
have the right sign, and the grid is cached by content hash + resolution."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from vtbench.errors import VtbenchError
from vtbench.tactile.sdf import GridSDF, make_sdf

# stated tolerances (docs/tactile.md): grid (2 mm) vs open3d: max 1 mm, p99 0.3 mm;
# fcl (convex hull) vs open3d on convex objects: max 1 mm (GJK/EPA tolerance), median 1 um
GRID_MAX, GRID_P99, FCL_MAX = 1e-3, 3e-4, 1e-3


def _box_sdf(p: np.ndarray, half: np.ndarray) -> np.ndarray:
    q = np.abs(p) - half
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)


def _cyl_sdf(p: np.ndarray, r: float, h: float) -> np.ndarray:
    d = np.stack([np.linalg.norm(p[:, :2], axis=1) - r, np.abs(p[:, 2]) - h], axis=1)
    return np.linalg.norm(np.maximum(d, 0), axis=1) + np.minimum(d.max(axis=1), 0)


def _points(mesh: trimesh.Trimesh, rng: np.random.Generator) -> dict[str, np.ndarray]:
    s, _ = trimesh.sample.sample_surface(mesh, 600, seed=int(rng.integers(1 << 30)))
    near = s + rng.normal(0, 0.003, s.shape)
    away = rng.uniform(mesh.bounds[0] - 0.035, mesh.bounds[1] + 0.035, (600, 3))
    return {"near": near, "away": away}


@pytest.fixture(scope="module")
def shapes() -> dict[str, tuple[trimesh.Trimesh, object]]:
    box = trimesh.creation.box([0.06, 0.158, 0.21])
    cyl = trimesh.creation.cylinder(radius=0.0375, height=0.25, sections=96)
    half = np.array([0.03, 0.079, 0.105])
    return {"box": (box, lambda p: _box_sdf(p, half)), "cylinder": (cyl, lambda p: _cyl_sdf(p, 0.0375, 0.125))}


@pytest.mark.parametrize("shape", ["box", "cylinder"])
def test_backends_agree(shape: str, shapes: dict, tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("VTBENCH_HOME", str(tmp_path))
    mesh, exact = shapes[shape]
    rng = np.random.default_rng(0)
    b = {name: make_sdf(name, mesh) for name in ("open3d", "grid", "fcl")}
    for where, P in _points(mesh, rng).items():
        d = {name: s.signed_distance(P) for name, s in b.items()}
        # open3d vs the analytic shape (the 96-gon cylinder is within 0.02 mm of the circle)
        assert np.abs(d["open3d"] - exact(P)).max() < (1e-5 if shape == "box" else 1e-4), where
        eg = np.abs(d["grid"] - d["open3d"])
        assert eg.max() < GRID_MAX and np.percentile(eg, 99) < GRID_P99, (where, eg.max())
        ef = np.abs(d["fcl"] - d["open3d"])
        assert ef.max() < FCL_MAX and np.median(ef) < 1e-5, (where, ef.max())
        # signs: the points clearly inside / outside
        clear = np.abs(exact(P)) > 0.001
        for name in b:
            np.testing.assert_array_equal(np.sign(d[name][clear]), np.sign(exact(P)[clear]), err_msg=name)
        # normals of the closest surface point: same direction (medial-axis points excluded)
        n = {name: s.surface_normal(P) for name, s in b.items()}
        for name in ("grid", "fcl"):
            ang = np.degrees(np.arccos(np.clip(np.sum(n[name] * n["open3d"], axis=1), -1, 1)))
            assert np.median(ang) < 1.0 and np.percentile(ang, 75) < 3.0, (name, where, np.percentile(ang, [50, 75]))
        np.testing.assert_allclose(np.linalg.norm(n["grid"], axis=1), 1.0, atol=1e-9)


def test_normals_point_outward_on_box_faces(shapes: dict) -> None:
    mesh, _ = shapes["box"]
    P = np.array([[0.035, 0.0, 0.0], [0.025, 0.01, 0.02], [0.0, -0.09, 0.0], [0.0, 0.0, 0.1]])
    want = np.array([[1.0, 0, 0], [1.0, 0, 0], [0, -1.0, 0], [0, 0, 1.0]])
    for name in ("open3d", "grid", "fcl"):
        s = make_sdf(name, mesh, resolution=0.004, cache=False)
        np.testing.assert_allclose(s.surface_normal(P), want, atol=1e-3, err_msg=name)


def test_grid_cache(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("VTBENCH_HOME", str(tmp_path))
    mesh = trimesh.creation.box([0.05, 0.05, 0.05])
    g1 = make_sdf("grid", mesh, resolution=0.004)
    files = list((tmp_path / "sdf").glob("*.npz"))
    assert len(files) == 1 and "r4.000mm" in files[0].name
    g2 = make_sdf("grid", mesh, resolution=0.004)
    np.testing.assert_array_equal(g1.values, g2.values)
    make_sdf("grid", mesh, resolution=0.003)
    assert len(list((tmp_path / "sdf").glob("*.npz"))) == 2
    other = trimesh.creation.box([0.05, 0.05, 0.06])
    make_sdf("grid", other, resolution=0.004)
    assert len(list((tmp_path / "sdf").glob("*.npz"))) == 3
    # a corrupt cache file is rebuilt, not trusted
    files[0].write_bytes(b"not an npz")
    g3 = make_sdf("grid", mesh, resolution=0.004)
    np.testing.assert_array_equal(g3.values, g1.values)
    assert GridSDF.load(tmp_path / "missing.npz") is None


def test_grid_outside_is_an_upper_bound(shapes: dict) -> None:
    mesh, exact = shapes["box"]
    g = make_sdf("grid", mesh, padding=0.01, cache=False)
    P = np.random.default_rng(1).uniform(-0.3, 0.3, (500, 3))
    d = g.signed_distance(P)
    assert np.all(d >= exact(P) - 5e-4)
    assert np.all(np.isfinite(g.surface_normal(P)))


def test_bad_inputs() -> None:
    open_mesh = trimesh.creation.box([0.05, 0.05, 0.05])
    open_mesh = trimesh.Trimesh(open_mesh.vertices, open_mesh.faces[:-2], process=False)
    with pytest.raises(VtbenchError, match="not closed"):
        make_sdf("open3d", open_mesh)
    with pytest.raises(VtbenchError, match="unknown signed-distance backend"):
        make_sdf("bvh", trimesh.creation.box([0.05, 0.05, 0.05]))


def test_grid_nan_points_give_nan_not_a_stray_read(shapes: dict) -> None:
    """The compiled lookup has no bounds checks: a NaN or infinite coordinate must stay inside
    the table and come back non-finite (distance and normal), far points as finite upper bounds."""
    mesh, _ = shapes["box"]
    g = make_sdf("grid", mesh, cache=False)
    P = np.array([[np.nan, 0.0, 0.0], [0.0, np.inf, 0.0], [0.0, 0.0, -np.inf], [1e6, -1e6, 1e6], [0.0, 0.0, 0.0]])
    d = g.signed_distance(P)
    assert not np.isfinite(d[:3]).any() and d[3] > 1e6 and d[4] < 0
    n = g.surface_normal(P)
    assert not np.isfinite(n[:3]).any() and np.all(np.isfinite(n[3:]))
