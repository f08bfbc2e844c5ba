"""`ObjectModel`: one object's textured mesh in its own frame, plus what metrics and caches need."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vtbench.errors import VtbenchError
from vtbench.objects.repair import is_closed, repair_mesh
from vtbench.render.mesh import TexturedMesh

VALID_SOURCES = ("procedural", "ycb", "obj")

#: Credit line shown wherever a YCB model is used (the YCB models are CC BY 4.0).
YCB_CREDIT = (
    "YCB Object and Model Set (Calli et al., 2015), http://www.ycbbenchmarks.com, "
    "licensed CC BY 4.0"
)


def weld_vertices(
    vertices: NDArray[np.float64], faces: NDArray[np.int64], tol: float = 1e-7
) -> tuple[NDArray[np.float64], NDArray[np.int32]]:
    """Merge vertices whose positions agree to ``tol`` metres (grid rounding).

    ``vertices`` (V, 3), ``faces`` (F, 3) -> (V', 3) first-occurrence positions, (F, 3) remapped
    faces. Per-corner UVs are untouched, so texture seams need no vertex split.
    """
    v = np.asarray(vertices, dtype=np.float64)
    key = np.round(v / tol).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    # keep the original order of first occurrences (stable, deterministic)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    new_v = v[first[order]]
    new_f = rank[inverse][np.asarray(faces)].astype(np.int32)
    return new_v, new_f


def max_vertex_distance(vertices: NDArray[np.float64]) -> float:
    """Largest distance between two vertices (the BOP "diameter"), exact: the pair lies on
    the convex hull, so only hull vertices are compared (chunked, O(H^2))."""
    v = np.asarray(vertices, dtype=np.float64)
    if len(v) < 2:
        return 0.0
    try:
        from scipy.spatial import ConvexHull

        h = v[ConvexHull(v).vertices]
    except Exception:  # degenerate (flat) point sets: fall back to all vertices
        h = v
    best = 0.0
    for i in range(0, len(h), 1024):
        d = np.linalg.norm(h[i : i + 1024, None, :] - h[None, :, :], axis=2)
        best = max(best, float(d.max()))
    return best


@dataclass(frozen=True, eq=False)
class ObjectModel:
    """An object model in its own frame (metres).

    ``symmetric`` means "score with ADD-S rather than ADD": true only when both the shape and
    the appearance used by the estimators are symmetric enough that a symmetric pose is
    indistinguishable. ``symmetry_axis`` records a continuous rotational symmetry of the shape
    (object frame, unit (3,)) even when ``symmetric`` is False. ``extents`` (3,) is the axis-aligned
    bounding box size, ``diameter`` the largest vertex-vertex distance, ``content_hash`` the
    SHA-256 of mesh geometry, UVs and texture (caches are keyed on it).
    """

    name: str
    mesh: TexturedMesh
    source: str
    symmetric: bool = False
    symmetry_axis: tuple[float, float, float] | None = None
    model_dir: Path | None = None
    description: str = ""
    credit: str | None = None
    extents: NDArray[np.float64] = field(init=False, repr=False)
    diameter: float = field(init=False)
    content_hash: str = field(init=False, repr=False)
    _cache: dict[str, Any] = field(init=False, repr=False, default_factory=dict)

    def __post_init__(self) -> None:
        if self.source not in VALID_SOURCES:
            raise ValueError(f"source must be one of {VALID_SOURCES}, got {self.source!r}")
        for a in (self.mesh.vertices, self.mesh.faces, self.mesh.uv, self.mesh.texture):
            a.setflags(write=False)  # models are shared between users: copy before editing
        ext = self.mesh.extents.copy()
        ext.setflags(write=False)
        object.__setattr__(self, "extents", ext)
        object.__setattr__(self, "diameter", max_vertex_distance(self.mesh.vertices))
        object.__setattr__(self, "content_hash", self.mesh.content_hash())
        if self.model_dir is not None:
            object.__setattr__(self, "model_dir", Path(self.model_dir))

    # ------------------------------------------------------------------------------------
    @property
    def n_triangles(self) -> int:
        return self.mesh.n_faces

    @property
    def texture_size(self) -> tuple[int, int]:
        """(width, height) of the texture image in pixels."""
        h, w = self.mesh.texture.shape[:2]
        return int(w), int(h)

    def trimesh(self):  # -> trimesh.Trimesh
        """Closed ``trimesh.Trimesh`` (geometry only, vertices merged by position), cached.

        Closed means every edge is used by an even number of faces (``repair.is_closed``): a
        scan's pinched vertices and edges shared by four faces are allowed, signed distances
        take their sign by ray parity. Loaders repair meshes (``vtbench.objects.repair``), so
        this repairs only what a mesh built in code left (with a one-line warning).
        The same object is returned on every call: do not modify it in place (``.copy()`` first).
        Raises :class:`VtbenchError` if no repair closes the mesh.
        """
        tm = self._cache.get("trimesh")
        if tm is None:
            import trimesh

            v, f = weld_vertices(self.mesh.vertices, self.mesh.faces)
            if not is_closed(f):
                where = self.model_dir if self.model_dir is not None else self.name
                rep = repair_mesh(v, f, where=where)
                logging.getLogger(__name__).warning("%s: mesh repaired: %s", where, rep.summary())
                v, f = rep.vertices, rep.faces
            tm = trimesh.Trimesh(vertices=v, faces=f, process=True, validate=False)
            self._cache["trimesh"] = tm
        return tm

    def sample_surface_points(self, n: int, seed: int = 0) -> NDArray[np.float64]:
        """``n`` points uniformly distributed over the surface (area-weighted), (n, 3), metres.

        Deterministic for a given ``seed`` (used by ADD/ADD-S metrics)."""
        return self.sample_surface(n, seed)[0]

    def sample_surface(self, n: int, seed: int = 0) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`sample_surface_points` and the unit normal (by the face's winding) of the
        triangle each point lies on: ``(points (n, 3), normals (n, 3))``."""
        if n <= 0:
            return np.zeros((0, 3)), np.zeros((0, 3))
        rng = np.random.default_rng(seed)
        tri = self.mesh.vertices[self.mesh.faces]  # (F, 3, 3)
        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        area = 0.5 * np.linalg.norm(cross, axis=1)
        total = area.sum()
        if not total > 0:
            raise VtbenchError("mesh has zero surface area", self.model_dir or self.name)
        idx = rng.choice(len(tri), size=n, p=area / total)
        r1 = np.sqrt(rng.random(n))
        r2 = rng.random(n)
        a, b, c = tri[idx, 0], tri[idx, 1], tri[idx, 2]
        pts = (1 - r1)[:, None] * a + (r1 * (1 - r2))[:, None] * b + (r1 * r2)[:, None] * c
        return pts, cross[idx] / (2 * area[idx, None])

    def info(self) -> dict[str, Any]:
        """JSON-ready summary (what ``vtbench objects show --json`` prints)."""
        return {
            "name": self.name,
            "source": self.source,
            "model_dir": str(self.model_dir) if self.model_dir is not None else None,
            "extents_cm": [round(float(x) * 100, 2) for x in self.extents],
            "diameter_cm": round(self.diameter * 100, 2),
            "triangles": self.n_triangles,
            "vertices": int(len(self.mesh.vertices)),
            "texture_size": list(self.texture_size),
            "symmetric": self.symmetric,
            "symmetry_axis": list(self.symmetry_axis) if self.symmetry_axis else None,
            "content_hash": self.content_hash,
            "credit": self.credit,
        }
