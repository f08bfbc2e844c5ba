"""Signed distance from points to an object, three backends behind one interface.

Sign convention (paper section 2.2): positive outside the object, negative inside (FCL's
"shortest distance or deepest penetration"). ``surface_normal`` is the outward unit normal of
the surface point closest to each query point. All points in the object frame, metres.

- ``fcl``: the paper's library. The object as an ``fcl.Convex`` (its convex hull: exact for
  convex objects; FCL cannot sign a triangle mesh, see ``docs/tactile.md``), each point as a
  tiny sphere, ``DistanceRequest(enable_signed_distance=True)``; one Python call per point.
- ``open3d``: ``RaycastingScene.compute_signed_distance`` / ``compute_closest_points``, exact
  on the watertight mesh.
- ``grid``: the open3d SDF sampled once on a regular grid, trilinear lookup compiled with numba
  (normals: the gradient of the interpolant); built once per object and resolution and cached on disk in
  ``vtbench.config.cache_dir("sdf")``.

``particle_query(R, t, points, normal_cols)`` evaluates wrist-frame points at every particle's
pose in one call (the particle filter's only query per likelihood evaluation); the grid fuses
the transform, the lookup and the normals of the requested points, see ``docs/tactile.md``.
"""

from __future__ import annotations

import hashlib
import os
from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vtbench.config import cache_dir
from vtbench.errors import VtbenchError
from vtbench.objects.repair import is_closed
from vtbench.tactile.kernels import index_frames, lookup

Array = NDArray[np.float64]
GRID_FORMAT_VERSION = 2


def o3d_tensor(a: NDArray[Any]) -> Any:
    """An open3d tensor copy of the array ``a`` (its dtype kept)."""
    import open3d as o3d

    return o3d.core.Tensor(np.ascontiguousarray(a))  # type: ignore[call-overload]  # the stub omits dtype/device defaults


def raycasting_scene(vertices: NDArray[Any], faces: NDArray[Any], nthreads: int = 0) -> Any:
    """An open3d ``RaycastingScene`` holding one triangle mesh: vertices (V, 3), faces (F, 3)
    (float32 / uint32 copies); the one place vtbench builds exact-distance scenes."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene(nthreads=nthreads)
    scene.add_triangles(o3d_tensor(np.asarray(vertices, dtype=np.float32)),
                        o3d_tensor(np.asarray(faces, dtype=np.uint32)))
    return scene


def as_trimesh(object_model: Any) -> Any:
    """A closed ``trimesh.Trimesh`` (every edge used by an even number of faces, see
    ``vtbench.objects.repair``) from an ``ObjectModel`` (``.trimesh()``) or a Trimesh."""
    import trimesh

    if isinstance(object_model, trimesh.Trimesh):
        mesh = object_model
    elif hasattr(object_model, "trimesh"):
        mesh = object_model.trimesh()
    else:
        raise VtbenchError(f"cannot build a signed distance from {type(object_model).__name__}: need an ObjectModel or trimesh.Trimesh")
    if len(mesh.faces) == 0:
        raise VtbenchError("object mesh has no triangles")
    if not is_closed(mesh.faces):
        raise VtbenchError(
            f"object mesh {getattr(object_model, 'name', '')!r} is not closed; signed distances need a closed"
            " surface (load it through vtbench.objects, which repairs small holes and windings)"
        )
    if mesh.volume < 0:  # inward winding: flip so that normals point out
        mesh = mesh.copy()
        mesh.invert()
    return mesh


def content_hash(object_model: Any, mesh: Any) -> str:
    """The object's ``content_hash`` if it has one, else a hash of the mesh arrays."""
    h = getattr(object_model, "content_hash", None)
    if isinstance(h, str) and h:
        return h
    m = hashlib.sha256()
    m.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    m.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    return m.hexdigest()


class SignedDistance(ABC):
    """Signed distance field of one object (object frame)."""

    name: str = ""

    @abstractmethod
    def signed_distance(self, points: Array) -> Array:
        """points (N, 3) [m] -> (N,) signed distance [m], > 0 outside, < 0 inside."""

    @abstractmethod
    def surface_normal(self, points: Array) -> Array:
        """points (N, 3) -> (N, 3) outward unit normal of the closest surface point."""

    def __call__(self, points: Array) -> Array:
        return self.signed_distance(points)

    def particle_query(self, R: Array, t: Array, points: Array, normal_cols: slice = slice(0, 0)) -> tuple[Array, Array]:
        """Every point at every particle's pose: ``R`` (N, 3, 3), ``t`` (N, 3) the particles'
        ``T_wrist_object``, ``points`` (P, 3) in the wrist frame. Returns the signed distances
        (N, P) float64 and the outward object normals (N, G, 3) (object frame) of the points
        ``points[normal_cols]`` only. Backends override it to share work between the two."""
        n = len(t)
        po = to_object_frame(R, t, points)
        d = self.signed_distance(po.reshape(-1, 3)).reshape(n, len(points)).astype(np.float64, copy=False)
        sub = np.ascontiguousarray(po[:, normal_cols])
        if sub.shape[1] == 0:
            return d, np.zeros((n, 0, 3))
        return d, self.surface_normal(sub.reshape(-1, 3)).reshape(n, sub.shape[1], 3)


def to_object_frame(R: Array, t: Array, points: Array) -> Array:
    """Points (M, 3) in the wrist frame -> (N, M, 3) in each particle's object frame
    (particle i: T_wrist_object = [R_i, t_i]; p_o = R_i^T (p_w - t_i))."""
    d = np.asarray(points)[None, :, :] - np.asarray(t)[:, None, :]
    return d @ R  # row vectors: (p - t)^T R = (R^T (p - t))^T


# ------------------------------------------------------------------------------------------
class Open3dSDF(SignedDistance):
    """Exact signed distance on a watertight mesh with open3d's RaycastingScene."""

    name = "open3d"

    def __init__(self, mesh: Any, nthreads: int = 0) -> None:
        self.scene = raycasting_scene(mesh.vertices, mesh.faces, nthreads=nthreads)
        self.face_normals = np.asarray(mesh.face_normals, dtype=np.float64)

    def _q(self, points: Array) -> Any:
        return o3d_tensor(np.asarray(points, dtype=np.float32).reshape(-1, 3))

    def signed_distance(self, points: Array) -> Array:
        if len(points) == 0:
            return np.zeros(0)
        return self.scene.compute_signed_distance(self._q(points)).numpy().astype(np.float64)

    def surface_normal(self, points: Array) -> Array:
        if len(points) == 0:
            return np.zeros((0, 3))
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        q = self._q(p)
        ans = self.scene.compute_closest_points(q)
        near = ans["points"].numpy().astype(np.float64)
        out = self.face_normals[ans["primitive_ids"].numpy().astype(np.int64)]
        # the gradient direction (also right at edges and corners); the face normal on the surface
        d = self.scene.compute_signed_distance(q).numpy().astype(np.float64)
        v = (p - near) * np.sign(d)[:, None]
        n = np.linalg.norm(v, axis=1)
        ok = n > 1e-6
        out[ok] = v[ok] / n[ok, None]
        return out


# ------------------------------------------------------------------------------------------
class FclSDF(SignedDistance):
    """The paper's FCL: object as ``fcl.Convex`` (convex hull), signed point distances."""

    name = "fcl"
    _R = 1e-9  # radius of the query sphere (FCL has no point primitive)

    def __init__(self, mesh: Any) -> None:
        import fcl

        self._fcl = fcl
        hull = mesh if mesh.is_convex else mesh.convex_hull
        self.hull = hull
        self.convex = make_fcl_convex(hull)
        self.obj = fcl.CollisionObject(self.convex, fcl.Transform())
        self.point = fcl.CollisionObject(fcl.Sphere(self._R), fcl.Transform())
        self.request = fcl.DistanceRequest(enable_nearest_points=True, enable_signed_distance=True)
        self.face_normals = np.asarray(hull.face_normals, dtype=np.float64)

    def _query(self, points: Array) -> tuple[Array, Array]:
        fcl = self._fcl
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        d = np.empty(len(p))
        near = np.empty((len(p), 3))
        for i in range(len(p)):
            self.point.setTranslation(p[i])
            res = fcl.DistanceResult()
            d[i] = fcl.distance(self.obj, self.point, self.request, res) + self._R
            near[i] = res.nearest_points[0]
        return d, near

    def signed_distance(self, points: Array) -> Array:
        return self._query(points)[0]

    def surface_normal(self, points: Array) -> Array:
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        d, near = self._query(p)
        return self._normals(p, d, near)

    def particle_query(self, R: Array, t: Array, points: Array, normal_cols: slice = slice(0, 0)) -> tuple[Array, Array]:
        """One FCL distance call per point and particle; the normals of ``points[normal_cols]``
        come from the same calls' nearest points."""
        n, P = len(t), len(points)
        po = to_object_frame(np.asarray(R, dtype=np.float64), np.asarray(t, dtype=np.float64), points)
        d, near = self._query(po.reshape(-1, 3))
        cols = np.arange(P)[normal_cols]
        sel = (np.arange(n)[:, None] * P + cols[None, :]).ravel()
        nrm = self._normals(po.reshape(-1, 3)[sel], d[sel], near[sel]) if len(sel) else np.zeros((0, 3))
        return d.reshape(n, P), nrm.reshape(n, len(cols), 3)

    def _normals(self, p: Array, d: Array, near: Array) -> Array:
        """Outward normals (M, 3) from query points, their signed distances and nearest points."""
        v = (p - near) * np.sign(d)[:, None]
        n = np.linalg.norm(v, axis=1)
        out = np.empty_like(p)
        ok = n > 1e-7
        out[ok] = v[ok] / n[ok, None]
        if (~ok).any():  # on the surface: the hull face whose plane is nearest
            q = p[~ok]
            planes = np.abs(q @ self.face_normals.T - np.sum(self.hull.triangles[:, 0] * self.face_normals, axis=1))
            out[~ok] = self.face_normals[np.argmin(planes, axis=1)]
        return out


def make_fcl_convex(mesh: Any) -> Any:
    """``fcl.Convex`` of a convex trimesh (vertices, faces as [3, a, b, c, ...])."""
    import fcl

    faces = np.asarray(mesh.faces, dtype=np.int64)
    flat = np.hstack([np.full((len(faces), 1), 3, dtype=np.int64), faces]).ravel()
    return fcl.Convex(np.asarray(mesh.vertices, dtype=np.float64), len(faces), flat)


# ------------------------------------------------------------------------------------------
class GridSDF(SignedDistance):
    """Precomputed SDF on a regular grid with trilinear lookup.

    ``values`` (nx, ny, nz) float32 are the exact signed distances at the grid nodes
    ``origin + resolution * (i, j, k)``. The lookup is a compiled loop
    (:mod:`vtbench.tactile.kernels`, numba) reading the 8 corners of a cell from the node
    table (4 bytes a node: the nodes around one point's particles stay in cache), in float64: the result is the trilinear
    interpolant of the stored values. ``surface_normal`` is the normalised gradient of the
    interpolant. Outside the grid the distance is extended by the distance to the grid's box
    (never an underestimate of how far outside a point is) and the normal points away from it.

    :meth:`particle_query` is the fused path of the particle filter: every query point of every
    particle transformed straight into grid-index coordinates and looked up in one pass,
    distances for all and normals only for the requested points.
    """

    name = "grid"

    def __init__(self, origin: Array, resolution: float, values: NDArray[np.float32]) -> None:
        self.origin = np.asarray(origin, dtype=np.float64)
        self.resolution = float(resolution)
        self.values = np.ascontiguousarray(values, dtype=np.float32)
        nx, ny, nz = self.values.shape
        if min(nx, ny, nz) < 2:
            raise VtbenchError(f"SDF grid needs at least 2 nodes per axis, got {self.values.shape}")
        self.shape = np.array(self.values.shape, dtype=np.int64)
        #: the compiled kernels' view of the table: node values (nodes,) float32 in C order,
        #: node strides (3,), last node index per axis (3,), resolution
        self.table = (self.values.reshape(-1), np.array([ny * nz, nz, 1], dtype=np.int64),
                      (self.shape - 1).astype(np.float64), self.resolution)

    @staticmethod
    def build(mesh: Any, resolution: float, padding: float) -> GridSDF:
        """Sample the exact (open3d) signed distance on a grid covering the mesh bounds + padding."""
        lo = mesh.bounds[0] - padding
        hi = mesh.bounds[1] + padding
        n = np.ceil((hi - lo) / resolution).astype(int) + 1
        if np.prod(n) > 30_000_000:
            raise VtbenchError(
                f"SDF grid of {n.tolist()} nodes is too large; raise tactile.grid_resolution (now {resolution} m)"
            )
        axes = [lo[k] + resolution * np.arange(n[k]) for k in range(3)]
        exact = Open3dSDF(mesh)
        values = np.empty(tuple(n), dtype=np.float32)
        gx, gy = np.meshgrid(axes[0], axes[1], indexing="ij")
        for k in range(n[2]):  # slab by slab: bounded memory
            pts = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, axes[2][k])], axis=1)
            values[:, :, k] = exact.signed_distance(pts).reshape(gx.shape)
        return GridSDF(lo, resolution, values)

    # -- lookups -----------------------------------------------------------------------
    def index_frames(self, R: Array, t: Array, out: Array | None = None) -> Array:
        """Poses ``R`` (N, 3, 3), ``t`` (N, 3) as the kernels take them: F (12, N), rows 0-8
        A_n = R_n^T / resolution (row-major), rows 9-11 off_n = (R_n^T t_n + origin) / resolution,
        so that wrist point p lies at grid-index coordinates A_n p - off_n. Written into ``out``
        (12, N) float64 when given (a caller's reused buffer: at N = 10000 a fresh 1 MB array
        costs its page faults at every step)."""
        R = np.ascontiguousarray(R, dtype=np.float64)
        F = np.empty((12, len(R))) if out is None else out
        index_frames(R, np.ascontiguousarray(t, dtype=np.float64).reshape(-1, 3), self.origin, 1.0 / self.resolution, F)
        return F

    def _lookup(self, R: Array, t: Array, points: Array, cols: NDArray[np.int64]) -> tuple[Array, Array]:
        """The compiled lookup (:func:`vtbench.tactile.kernels.lookup`) of ``points`` (P, 3)
        at poses ``R`` (N, 3, 3), ``t`` (N, 3): distances (N, P), normals (N, len(cols), 3)."""
        n, P = len(t), len(points)
        slot = np.full(P, -1, dtype=np.int64)
        slot[cols] = np.arange(len(cols))
        d = np.empty((P, n))
        nrm = np.empty((len(cols), n, 3))
        if n and P:
            lookup(self.index_frames(R, t), np.ascontiguousarray(points, dtype=np.float64), *self.table, slot, d, nrm)
        return d.T, nrm.transpose(1, 0, 2)

    _IDENTITY = (np.eye(3)[None], np.zeros((1, 3)))

    def signed_distance(self, points: Array) -> Array:
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return self._lookup(*self._IDENTITY, p, np.zeros(0, np.int64))[0][0]

    def surface_normal(self, points: Array) -> Array:
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return self._lookup(*self._IDENTITY, p, np.arange(len(p)))[1][0]

    def particle_query(self, R: Array, t: Array, points: Array, normal_cols: slice = slice(0, 0)) -> tuple[Array, Array]:
        """Fused lookup; see :meth:`SignedDistance.particle_query`: one compiled pass over every
        point of every particle, normals only for ``points[normal_cols]``."""
        return self._lookup(R, t, points, np.arange(len(points))[normal_cols])

    # -- cache -------------------------------------------------------------------------
    def save(self, path: Path) -> None:
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.npz")
        np.savez(tmp, version=GRID_FORMAT_VERSION, origin=self.origin, resolution=self.resolution, values=self.values)
        os.replace(tmp, path)

    @staticmethod
    def load(path: Path) -> GridSDF | None:
        try:
            with np.load(path) as z:
                if int(z["version"]) != GRID_FORMAT_VERSION:
                    return None
                return GridSDF(z["origin"], float(z["resolution"]), z["values"])
        except (OSError, KeyError, ValueError):
            return None


def grid_sdf(object_model: Any, resolution: float = 0.002, padding: float = 0.04, *, cache: bool = True) -> GridSDF:
    """The grid SDF of an object, from the cache (keyed by content hash, resolution, padding)
    or built with open3d and cached."""
    mesh = as_trimesh(object_model)
    if not cache:
        return GridSDF.build(mesh, resolution, padding)

    key = f"{content_hash(object_model, mesh)[:32]}_r{resolution * 1e3:.3f}mm_p{padding * 1e3:.1f}mm_v{GRID_FORMAT_VERSION}.npz"
    path = cache_dir("sdf") / key
    if path.is_file():
        g = GridSDF.load(path)
        if g is not None:
            return g
    g = GridSDF.build(mesh, resolution, padding)
    g.save(path)
    return g


def make_sdf(backend: str, object_model: Any, *, resolution: float = 0.002, padding: float = 0.04,
             cache: bool = True) -> SignedDistance:
    """Signed-distance backend ``"grid"`` | ``"open3d"`` | ``"fcl"`` for an object
    (``ObjectModel`` or watertight ``trimesh.Trimesh``), in the object frame."""
    if backend == "grid":
        return grid_sdf(object_model, resolution, padding, cache=cache)
    if backend == "open3d":
        return Open3dSDF(as_trimesh(object_model))
    if backend == "fcl":
        return FclSDF(as_trimesh(object_model))
    raise VtbenchError(f"unknown signed-distance backend {backend!r}; choose grid, open3d or fcl")
