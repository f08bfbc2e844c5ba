"""Headless renderer: textured meshes raycast with open3d ``RaycastingScene`` (no OpenGL).

Each body has its own ``RaycastingScene`` built once in the body frame. A frame is rendered by
moving the camera rays into each body's frame with the inverse pose (instead of moving the
mesh), casting only the rays inside the body's projected bounding box (screen-space culling),
and merging the bodies with a z-buffer. Texture colours are bilinear (``cv2.remap``) at the
barycentric-interpolated per-corner UVs; shading is Lambertian. See ``docs/rendering.md``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from vtbench.errors import VtbenchError
from vtbench.io.trial import CameraInfo
from vtbench.render.camera import CameraRays, box_corners, check_camera
from vtbench.render.mesh import TexturedMesh

_REMAP_COLS = 4096  # cv2.remap needs map sides < SHRT_MAX: sample lists are reshaped to rows


@dataclass
class RenderOutput:
    """One rendered frame; H, W = camera height, width (or the ROI's, when rendered with
    ``crop=True``: then every image covers only the ROI and ``origin`` is its top-left pixel).

    ``color`` (H, W, 3) uint8 BGR: texture x Lambertian shading, background where empty.
    ``depth`` (H, W) float32: z of the hit point in the camera frame (m), ``inf`` where empty.
    ``body`` (H, W) int32: body id, -1 where empty.
    ``normal`` (H, W, 3) float32: unit geometric (face) normal in the camera frame, oriented
    toward the camera (``normal . ray < 0``), 0 where empty.
    ``face`` (H, W) int32: triangle index within the body's mesh, -1 where empty.
    ``bary`` (H, W, 2) float32: barycentric ``(b1, b2)`` of the hit in that triangle
    (hit = (1 - b1 - b2) A + b1 B + b2 C), 0 where empty.
    ``rays`` (H, W, 3) float32: the camera ray ``(x, y, 1)`` of every pixel (shared, read-only).
    ``rois``: body id -> ``(x0, y0, x1, y1)`` pixel box (x1, y1 exclusive) that was cast, in
    camera pixels (not shifted by ``origin``).
    ``origin``: camera pixel ``(x, y)`` of the images' pixel (0, 0).
    """

    color: NDArray[np.uint8]
    depth: NDArray[np.float32]
    body: NDArray[np.int32]
    normal: NDArray[np.float32]
    face: NDArray[np.int32]
    bary: NDArray[np.float32]
    rays: NDArray[np.float32] = field(repr=False)
    rois: dict[int, tuple[int, int, int, int]] = field(default_factory=dict)
    origin: tuple[int, int] = (0, 0)

    @property
    def mask(self) -> NDArray[np.bool_]:
        """(H, W) bool: pixels where some body was hit."""
        return self.body >= 0

    @property
    def points_cam(self) -> NDArray[np.float32]:
        """(H, W, 3) float32 hit points in the camera frame (m), NaN where empty."""
        p = self.rays * self.depth[..., None]
        p[~np.isfinite(self.depth)] = np.nan
        return p


@dataclass
class _Body:
    name: str
    mesh: TexturedMesh
    scene: object  # o3d.t.geometry.RaycastingScene
    corners: NDArray[np.float64]  # (M, 3) bounding points (convex hull vertices or box corners)
    face_normals: NDArray[np.float32]  # (F, 3) unit, body frame
    first_vertex: NDArray[np.float32]  # (F, 3) corner A of every face, body frame
    corner_normals: NDArray[np.float32]  # (F, 3, 3) smoothed shading normals per face corner
    gram: NDArray[np.float32]  # (F, 6) corner-normal dot products 00 11 22 01 02 12
    tex_a: NDArray[np.float32]  # (F, 2) texture pixel coords (col, row) of corner A
    tex_e1: NDArray[np.float32]  # (F, 2) B - A in texture pixels
    tex_e2: NDArray[np.float32]  # (F, 2) C - A in texture pixels
    planar: _Planar | None = None  # analytic ray casting for flat meshes with few triangles
    pyramid: list[NDArray[np.uint8]] = field(default_factory=list)  # mip levels 0, 1, ... (cv2.pyrDown)
    tex_area: NDArray[np.float32] | None = None  # (F,) face area in level-0 texels^2


@dataclass
class _Planar:
    """A flat mesh (tag, table top) of few triangles, cast analytically in numpy: the hit of
    ray o + t d with the plane n . p = c is t = (c - n . o) / (n . d); its barycentrics in
    face i are b1 = (p - A_i) . g1_i, b2 = (p - A_i) . g2_i with (g1, g2) the dual basis of the
    face's edges (B - A, C - A) in the plane."""

    n: NDArray[np.float32]  # (3,) plane normal
    c: float  # plane offset n . p
    A: NDArray[np.float32]  # (F, 3)
    G: NDArray[np.float32]  # (3, 2F): columns g1_0, g2_0, g1_1, g2_1, ...


def planar_model(vertices: NDArray[np.float64], faces: NDArray[np.int32], max_faces: int = 32,
                 tol: float = 1e-9) -> _Planar | None:
    """The analytic model of a flat mesh with at most ``max_faces`` triangles, else None."""
    F = len(faces)
    if F == 0 or F > max_faces:
        return None
    fn, area = _face_normals(vertices, faces)
    if np.any(area <= 0):
        return None
    n = fn[0]
    scale = max(float(np.ptp(vertices, axis=0).max()), 1e-12)
    used = vertices[np.unique(faces)]
    if np.any(np.abs(fn @ n) < 1 - 1e-9) or np.any(np.abs((used - used[0]) @ n) > tol * scale):
        return None
    A = vertices[faces[:, 0]]
    E1 = vertices[faces[:, 1]] - A
    E2 = vertices[faces[:, 2]] - A
    cols = []
    for e1, e2 in zip(E1, E2):
        E = np.stack([e1, e2], axis=1)  # (3, 2)
        cols.append(E @ np.linalg.inv(E.T @ E))  # (3, 2) dual basis: g_j . e_k = delta_jk
    return _Planar(n=n.astype(np.float32), c=float(n @ used[0]), A=A.astype(np.float32),
                   G=np.concatenate(cols, axis=1).astype(np.float32))


def _cast_planar(pl: _Planar, rays_cam: NDArray[np.float32], T: NDArray[np.float64]
                 ) -> tuple[NDArray[np.float32], NDArray[np.int32], NDArray[np.float32]]:
    """``RaycastingScene.cast_rays``'s t_hit (h, w), primitive_ids (h, w) and primitive_uvs
    (h, w, 2) for camera rays ``rays_cam`` (h, w, 3) from the camera centre against the planar
    body at pose ``T`` (T_cam_body); the first face claiming a ray wins.

    In the camera frame the plane is ``(R n) . p = c + (R n) . t`` and the barycentrics of
    ``p = s d`` are ``b = s d . (R g) - (t . (R g) + A . g)``: one small matmul for all faces.
    """
    R = T[:3, :3].astype(np.float32)
    tr = T[:3, 3].astype(np.float32)
    n_c = R @ pl.n
    Gc = R @ pl.G  # (3, 2F)
    M = np.concatenate([n_c[:, None], Gc], axis=1)  # (3, 1 + 2F)
    k = tr @ Gc + np.einsum("fd,fdk->fk", pl.A, pl.G.reshape(3, -1, 2).transpose(1, 0, 2)).ravel()
    P = rays_cam @ M  # (h, w, 1 + 2F)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.float32(pl.c + n_c @ tr) / P[..., 0]
    ok = s > 0  # in front of the camera (False for NaN / parallel rays)
    h, w = rays_cam.shape[:2]
    t_hit = np.full((h, w), np.inf, np.float32)
    prim = np.full((h, w), -1, np.int32)
    uvs = np.zeros((h, w, 2), np.float32)
    free = ok
    for i in range(pl.A.shape[0]):
        b1 = s * P[..., 1 + 2 * i] - k[2 * i]
        b2 = s * P[..., 2 + 2 * i] - k[2 * i + 1]
        inside = free & (b1 >= 0) & (b2 >= 0) & (b1 + b2 <= 1)
        if not inside.any():
            continue
        np.copyto(t_hit, s, where=inside)
        prim[inside] = i
        np.copyto(uvs[..., 0], b1, where=inside)
        np.copyto(uvs[..., 1], b2, where=inside)
        free = free & ~inside
    return t_hit, prim, uvs


def _face_normals(v: NDArray[np.float64], f: NDArray[np.int32]) -> tuple[NDArray, NDArray]:
    """Unit face normals (F, 3) and face areas (F,)."""
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    a = np.linalg.norm(n, axis=1)
    return n / np.maximum(a, 1e-30)[:, None], 0.5 * a


def smooth_corner_normals(vertices: NDArray[np.float64], faces: NDArray[np.int32],
                          crease_deg: float = 40.0) -> NDArray[np.float32]:
    """Shading normal per face corner (F, 3, 3): the area-weighted mean of the normals of the
    faces around that corner's vertex position whose normal is within ``crease_deg`` of the
    corner's own face (so cylinders look round and box edges stay sharp). Vertices at the same
    position (UV seams) are merged first."""
    fn, area = _face_normals(vertices, faces)
    F = len(faces)
    if F == 0:
        return np.zeros((0, 3, 3), np.float32)
    scale = max(float(np.ptp(vertices, axis=0).max()), 1e-12)
    key = np.round(vertices / (scale * 1e-7)).astype(np.int64)
    _, vid = np.unique(key, axis=0, return_inverse=True)
    vid = vid.ravel()
    corner_v = vid[faces].ravel()  # (3F,) merged vertex per corner
    corner_f = np.repeat(np.arange(F), 3)
    order = np.argsort(corner_v, kind="stable")
    cv_sorted, cf_sorted = corner_v[order], corner_f[order]
    starts = np.flatnonzero(np.r_[True, cv_sorted[1:] != cv_sorted[:-1]])
    counts = np.diff(np.r_[starts, len(cv_sorted)])
    cos_crease = np.cos(np.radians(crease_deg))
    out = np.zeros((3 * F, 3))
    # process vertices grouped by valence so every group is one padded numpy operation
    for val in np.unique(counts):
        g = np.flatnonzero(counts == val)
        inc = cf_sorted[starts[g][:, None] + np.arange(val)]  # (G, val) incident faces
        nrm = fn[inc]  # (G, val, 3)
        w = area[inc]  # (G, val)
        dots = np.einsum("gid,gjd->gij", nrm, nrm)  # (G, val, val)
        m = (dots >= cos_crease) * w[:, None, :]
        acc = np.einsum("gij,gjd->gid", m, nrm)  # (G, val, 3): corner i of face inc[:, i]
        corner_idx = order[starts[g][:, None] + np.arange(val)]  # positions in the 3F list
        out[corner_idx.ravel()] = acc.reshape(-1, 3)
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    own = np.repeat(fn, 3, axis=0)
    out = np.where(norm > 1e-30, out / np.maximum(norm, 1e-30), own)
    return out.reshape(F, 3, 3).astype(np.float32)


def bounding_points(vertices: NDArray[np.float64], max_points: int = 20000) -> NDArray[np.float64]:
    """Points (M, 3) whose convex hull contains the mesh: its convex-hull vertices (tightest
    screen-space culling), or the bounding-box corners if the hull has more than ``max_points``."""
    from scipy.spatial import ConvexHull, QhullError

    v = np.unique(np.asarray(vertices, dtype=np.float64), axis=0)
    if len(v) <= 8:
        return v
    try:
        pts = v[ConvexHull(v).vertices]
    except (QhullError, ValueError):  # flat or degenerate mesh: its vertices bound it
        pts = v
    return pts if len(pts) <= max_points else box_corners(np.stack([v.min(0), v.max(0)]))


def _sample(img: NDArray[np.uint8], xy: NDArray[np.float32]) -> NDArray[np.uint8]:
    """Bilinear samples (N, 3) of ``img`` at pixel coordinates ``xy`` (N, 2) (col, row);
    cv2.remap on the list reshaped to rows (map sides must stay below SHRT_MAX)."""
    n = len(xy)
    rows = max(1, -(-n // _REMAP_COLS))
    mp = np.zeros((rows * _REMAP_COLS, 2), np.float32)
    mp[:n] = xy
    return cv2.remap(img, mp.reshape(rows, _REMAP_COLS, 2), None, cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE).reshape(-1, 3)[:n]


def _sample_mip(pyr: list[NDArray[np.uint8]], xy: NDArray[np.float32], lod: NDArray[np.float32]
                ) -> NDArray[np.float32]:
    """Trilinear samples (N, 3) float32: bilinear in the two pyramid levels around ``lod`` (N,)
    and blended; level l+1 pixel j sits on level l pixel 2 j (cv2.pyrDown), so x_l = x_0 / 2^l."""
    out = np.empty((len(xy), 3), np.float32)
    lev = lod.astype(np.int32)  # lod >= 0: truncation is floor
    top = len(pyr) - 1
    counts = np.bincount(lev, minlength=top + 1)
    for lv in np.flatnonzero(counts):
        sel = np.flatnonzero(lev == lv) if counts[lv] < len(lev) else np.arange(len(lev))
        pts = xy[sel] * np.float32(0.5**lv)
        c0 = _sample(pyr[lv], pts).astype(np.float32)
        fr = lod[sel] - np.float32(lv)
        if lv < top and fr.max() > 1e-3:
            c1 = _sample(pyr[lv + 1], pts * np.float32(0.5)).astype(np.float32)
            c1 -= c0
            c1 *= fr[:, None]
            c0 += c1
        out[sel] = c0
    return out


def _scatter_rows(dst: NDArray, idx: NDArray[np.intp], rows: NDArray) -> None:
    """``dst.reshape(-1, C)[idx] = rows`` through a void view (one fancy copy per row)."""
    C = dst.shape[-1]
    vt = np.dtype((np.void, C * dst.dtype.itemsize))
    dst.reshape(-1, C).view(vt).reshape(-1)[idx] = np.ascontiguousarray(rows, dst.dtype).view(vt).reshape(-1)


def cast_depth(rays: CameraRays, vertices_cam: NDArray[np.float64], faces: NDArray[np.integer],
               roi: tuple[int, int, int, int] | None = None, nthreads: int = 0) -> NDArray[np.float32]:
    """Camera z-depth (h, w) float32 (m, ``inf`` where no triangle is hit) of a triangle mesh
    given in the camera frame (``vertices_cam`` (V, 3) m, ``faces`` (F, 3)), over the pixel box
    ``roi`` (x0, y0, x1, y1, exclusive ends, clipped to the grid; None = the whole grid) of the
    ray grid ``rays``. One ``RaycastingScene`` is built for the call and only the rays in the
    mesh's projected box are cast: for a few hundred triangles that move every frame (an
    articulated hand's links) this costs less than one cast per rigid part in its own frame."""
    import open3d as o3d

    H, W = rays.shape
    x0, y0, x1, y1 = (0, 0, W, H) if roi is None else (int(v) for v in roi)
    x0, y0, x1, y1 = max(0, x0), max(0, y0), min(W, x1), min(H, y1)
    out = np.full((max(0, y1 - y0), max(0, x1 - x0)), np.inf, np.float32)
    V = np.asarray(vertices_cam, np.float64)
    r = rays.roi_of_points(V) if out.size and len(V) else None
    if r is None:
        return out
    bx0, by0, bx1, by1 = max(x0, r[0]), max(y0, r[1]), min(x1, r[2]), min(y1, r[3])
    if bx1 <= bx0 or by1 <= by0:
        return out
    scene = o3d.t.geometry.RaycastingScene(nthreads=nthreads)
    scene.add_triangles(o3d.core.Tensor.from_numpy(np.ascontiguousarray(V, np.float32)),
                        o3d.core.Tensor.from_numpy(np.ascontiguousarray(faces, np.uint32)))
    sub = rays.rays[by0:by1, bx0:bx1]
    buf = np.zeros(sub.shape[:2] + (6,), np.float32)  # origin at the camera centre, direction (x, y, 1)
    buf[..., 3:] = sub
    out[by0 - y0:by1 - y0, bx0 - x0:bx1 - x0] = scene.cast_rays(o3d.core.Tensor.from_numpy(buf),
                                                                nthreads=nthreads)["t_hit"].numpy()
    return out


def _check_pose(T: object, bid: int) -> NDArray[np.float64]:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise VtbenchError(f"pose of body {bid} must be a finite 4x4 T_cam_body, got shape {T.shape}")
    return T


class Renderer:
    """Raycasting renderer for one camera and a fixed set of textured bodies.

    ``nthreads``: open3d threads for scene building and ray casting (0 = automatic; 1 = one
    core). ``smooth``: shade with crease-angle smoothed normals (True) or flat face normals.
    ``fast_planar``: cast flat meshes of at most 32 triangles (tags, table tops) analytically in
    numpy instead of through open3d (same results to float precision, several times faster for
    bodies that cover much of the frame). ``mipmap``: when a texture is seen minified (more than
    one texel per pixel), sample a Gaussian pyramid of it at the face's level of detail
    (trilinear), as a real camera's optics and sensor would average it, instead of aliasing.
    """

    def __init__(self, camera: CameraInfo, *, background: tuple[int, int, int] = (0, 0, 0),
                 nthreads: int = 0, smooth: bool = True, crease_deg: float = 40.0,
                 fast_planar: bool = True, mipmap: bool = True) -> None:
        import open3d as o3d

        check_camera(camera)
        self._o3d = o3d
        self.camera = camera
        self.width, self.height = int(camera.width), int(camera.height)
        bg = np.asarray(background, dtype=np.float64).ravel()
        if bg.shape != (3,) or np.any(bg < 0) or np.any(bg > 255):
            raise VtbenchError(f"background must be a BGR triple in 0..255, got {background!r}")
        self.background = tuple(int(x) for x in bg)
        self.nthreads = int(nthreads)
        self.smooth = bool(smooth)
        self.crease_deg = float(crease_deg)
        self.fast_planar = bool(fast_planar)
        self.mipmap = bool(mipmap)
        self._bodies: list[_Body] = []
        self._grids: dict[int, CameraRays] = {}
        self._roi_memo: dict[tuple[int, bytes], tuple[int, int, int, int] | None] = {}
        self._bg_img: NDArray[np.uint8] | None = None

    # ---------------------------------------------------------------- bodies
    def add_body(self, mesh: TexturedMesh, name: str = "") -> int:
        """Add a body (mesh in its own frame); returns its id 0, 1, 2, ..."""
        o3d = self._o3d
        if not isinstance(mesh, TexturedMesh):
            raise VtbenchError(f"add_body needs a TexturedMesh, got {type(mesh).__name__}")
        if mesh.n_faces == 0:
            raise VtbenchError(f"body {name!r} has no triangles")
        if not np.all(np.isfinite(mesh.vertices)):
            raise VtbenchError(f"body {name!r} has non-finite vertices")
        if mesh.faces.min() < 0 or mesh.faces.max() >= len(mesh.vertices):
            raise VtbenchError(f"body {name!r}: face indices out of range 0..{len(mesh.vertices) - 1}")
        scene = o3d.t.geometry.RaycastingScene(nthreads=self.nthreads)
        scene.add_triangles(
            o3d.core.Tensor(mesh.vertices.astype(np.float32)),
            o3d.core.Tensor(mesh.faces.astype(np.uint32)),
        )
        # open3d builds the BVH lazily on the first query: do it now so frame times are steady
        scene.cast_rays(o3d.core.Tensor(np.array([[0, 0, 0, 0, 0, 1]], np.float32)), nthreads=self.nthreads)
        fn, _ = _face_normals(mesh.vertices, mesh.faces)
        cn = (smooth_corner_normals(mesh.vertices, mesh.faces, self.crease_deg) if self.smooth
              else np.repeat(fn[:, None, :], 3, axis=1).astype(np.float32))
        th, tw = mesh.texture.shape[:2]
        tex_xy = np.empty_like(mesh.uv)
        # OBJ/OpenGL convention: u = 0 and u = 1 are the outer edges of the first and last
        # texel, so texel centre k sits at u = (k + 0.5) / W; v up -> row from the top
        tex_xy[..., 0] = mesh.uv[..., 0] * tw - 0.5
        tex_xy[..., 1] = (1.0 - mesh.uv[..., 1]) * th - 0.5
        gram = np.stack([np.einsum("fd,fd->f", cn[:, i], cn[:, j])
                         for i, j in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))], axis=1)
        body = _Body(name=name or f"body{len(self._bodies)}", mesh=mesh, scene=scene,
                     corners=bounding_points(mesh.vertices), face_normals=fn.astype(np.float32),
                     first_vertex=mesh.vertices[mesh.faces[:, 0]].astype(np.float32),
                     corner_normals=cn, gram=gram.astype(np.float32),
                     tex_a=np.ascontiguousarray(tex_xy[:, 0]),
                     tex_e1=np.ascontiguousarray(tex_xy[:, 1] - tex_xy[:, 0]),
                     tex_e2=np.ascontiguousarray(tex_xy[:, 2] - tex_xy[:, 0]),
                     planar=planar_model(mesh.vertices, mesh.faces) if self.fast_planar else None)
        if self.mipmap:
            pyr = [mesh.texture]
            while min(pyr[-1].shape[:2]) >= 2:
                pyr.append(cv2.pyrDown(pyr[-1]))
            body.pyramid = pyr
            e1, e2 = body.tex_e1, body.tex_e2
            body.tex_area = (0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])).astype(np.float32)
        self._bodies.append(body)
        return len(self._bodies) - 1

    @property
    def n_bodies(self) -> int:
        return len(self._bodies)

    def body_name(self, body_id: int) -> str:
        return self._bodies[body_id].name

    def body_mesh(self, body_id: int) -> TexturedMesh:
        return self._bodies[body_id].mesh

    def surface_points(self, out: RenderOutput, body_id: int) -> NDArray[np.float64]:
        """(H, W, 3) body-frame hit points of ``body_id``'s pixels in ``out`` (NaN elsewhere),
        exact from ``face`` and ``bary`` (hit = (1 - b1 - b2) A + b1 B + b2 C), independent of
        depth precision: the model points behind rendered pixels."""
        m = out.body == body_id
        pts = np.full(out.body.shape + (3,), np.nan)
        if m.any():
            mesh = self._bodies[body_id].mesh
            tri = mesh.vertices[mesh.faces[out.face[m]]]  # (N, 3, 3)
            b = out.bary[m].astype(np.float64)
            pts[m] = tri[:, 0] + b[:, :1] * (tri[:, 1] - tri[:, 0]) + b[:, 1:] * (tri[:, 2] - tri[:, 0])
        return pts

    def surface_uv(self, out: RenderOutput, body_id: int) -> NDArray[np.float64]:
        """(H, W, 2) texture coordinates (OBJ u, v) of ``body_id``'s pixels, NaN elsewhere."""
        m = out.body == body_id
        uv = np.full(out.body.shape + (2,), np.nan)
        if m.any():
            c = self._bodies[body_id].mesh.uv[out.face[m]].astype(np.float64)  # (N, 3, 2)
            b = out.bary[m].astype(np.float64)
            uv[m] = c[:, 0] + b[:, :1] * (c[:, 1] - c[:, 0]) + b[:, 1:] * (c[:, 2] - c[:, 0])
        return uv

    def grid(self, ssaa: int = 1) -> CameraRays:
        """The (cached) ray grid of this camera at ``ssaa`` sub-samples per pixel side."""
        g = self._grids.get(int(ssaa))
        if g is None:
            g = self._grids[int(ssaa)] = CameraRays.build(self.camera, int(ssaa))
        return g

    def body_roi(self, body_id: int, T_cam_body: NDArray[np.float64]) -> tuple[int, int, int, int] | None:
        """Pixel box ``(x0, y0, x1, y1)`` (exclusive ends) that can contain the body, or None.
        The boxes of the last few poses are remembered (a tracker asks for the same pose's box
        several times: to choose its scale, its ROI and again inside :meth:`render`)."""
        b = self._bodies[body_id]
        T = _check_pose(T_cam_body, body_id)
        key = (int(body_id), T.tobytes())
        if key in self._roi_memo:
            return self._roi_memo[key]
        r = self.grid(1).roi_of_points(b.corners @ T[:3, :3].T + T[:3, 3])
        if len(self._roi_memo) >= 64:
            self._roi_memo.pop(next(iter(self._roi_memo)))  # the oldest
        self._roi_memo[key] = r
        return r

    # ---------------------------------------------------------------- rendering
    def render(self, poses: Mapping[int, NDArray[np.float64]], *,
               light_dir_cam: NDArray[np.float64] | None = None, ambient: float = 0.35,
               diffuse: float = 0.65, background: NDArray[np.uint8] | None = None,
               roi: tuple[int, int, int, int] | None = None, ssaa: int = 1,
               cull: bool = True, shade: bool = True, depth_only: bool = False,
               crop: bool = False) -> RenderOutput:
        """Render the bodies in ``poses`` (body id -> T_cam_body (4, 4)); others are not drawn.

        ``light_dir_cam`` (3,): direction from the surface toward the light, camera frame
        (default: from above and behind the camera, ``(0, -0.5, -1)``, normalized); intensity =
        ``ambient + diffuse * max(0, n . l)``. ``background``: optional (H, W, 3) uint8 BGR image
        shown where no body is hit. ``roi`` ``(x0, y0, x1, y1)``, exclusive ends: only pixels in
        it are rendered (the rest is empty). ``ssaa = k``: colour is rendered with k x k rays per
        pixel and area-averaged (anti-aliased); depth/body/normal/face/bary always come from the
        pixel-centre rays. ``cull = False`` casts every ray for every body (the naive baseline).
        ``shade = False`` skips texturing and shading (``color`` is then just the background):
        for callers that need only depth, ids, normals or faces. ``depth_only = True`` also
        skips the faces, barycentrics and normals (left empty): only ``depth`` and ``body``.
        ``crop = True`` (with ``roi``) returns images of the ROI's size (``origin`` = its
        top-left pixel) instead of the whole frame, the same pixels as the full-frame render.
        """
        H, W = self.height, self.width
        k = int(ssaa)
        if k < 1:
            raise VtbenchError(f"ssaa must be an integer >= 1, got {ssaa}")
        if background is not None:
            background = np.asarray(background)
            if background.shape != (H, W, 3) or background.dtype != np.uint8:
                raise VtbenchError(f"background image must be ({H}, {W}, 3) uint8 BGR, got "
                                   f"{background.shape} {background.dtype}")
        if roi is not None:
            x0, y0, x1, y1 = (int(r) for r in roi)
            roi = (max(0, x0), max(0, y0), min(W, x1), min(H, y1))
        if crop and roi is None:
            raise VtbenchError("crop=True needs a roi")
        if depth_only:
            shade = False
        # the images' box in camera pixels: the ROI (crop) or the whole frame
        box = roi if crop and roi is not None else (0, 0, W, H)
        if box[2] <= box[0] or box[3] <= box[1]:
            box = (box[0], box[1], box[0], box[1])
        oh, ow = box[3] - box[1], box[2] - box[0]
        if background is not None and crop:
            background = background[box[1]:box[3], box[0]:box[2]]
        light = self._light(light_dir_cam)
        if not (np.isfinite(ambient) and np.isfinite(diffuse)):
            raise VtbenchError(f"ambient and diffuse must be finite, got {ambient}, {diffuse}")
        if not isinstance(poses, Mapping):
            raise VtbenchError(f"poses must map body id -> 4x4 T_cam_body, got {type(poses).__name__}")
        # which bodies, where
        jobs: list[tuple[int, NDArray[np.float64], tuple[int, int, int, int]]] = []
        for bid, T in poses.items():
            bid = int(bid)
            if not 0 <= bid < len(self._bodies):
                raise VtbenchError(f"unknown body id {bid}: the renderer has {len(self._bodies)} bodies")
            T = _check_pose(T, bid)
            r = self.body_roi(bid, T) if cull else (0, 0, W, H)
            if r is not None and roi is not None:
                r = (max(r[0], roi[0]), max(r[1], roi[1]), min(r[2], roi[2]), min(r[3], roi[3]))
            if r is None or r[2] <= r[0] or r[3] <= r[1]:
                continue
            jobs.append((bid, T, r))

        g1 = self.grid(1)
        depth, body, face, bary, pix = self._cast(g1, jobs, 1, box, surface=not depth_only)
        normal = np.zeros((oh, ow, 3), np.float32)
        shade_buf = None
        if k == 1 or not shade:
            color = self._background_image(background, oh, ow)
            shade_buf = color if shade else None
        if not depth_only:
            for bid, T, r in jobs:
                if bid in pix:
                    self._fill(bid, T, r, 1, g1.rays, body, face, bary, normal, shade_buf, light,
                               ambient, diffuse, pix[bid])
        if k > 1 and shade:
            gk = self.grid(k)
            d_k, b_k, f_k, y_k, pix_k = self._cast(gk, jobs, k, box)
            big = self._background_image(background, oh, ow)
            big = np.repeat(np.repeat(big, k, axis=0), k, axis=1)
            for bid, T, r in jobs:
                if bid in pix_k:
                    self._fill(bid, T, r, k, gk.rays, b_k, f_k, y_k, None, big, light, ambient,
                               diffuse, pix_k[bid])
            color = cv2.resize(big, (ow, oh), interpolation=cv2.INTER_AREA)
        rays = g1.rays if box == (0, 0, W, H) else g1.rays[box[1]:box[3], box[0]:box[2]]
        return RenderOutput(color=color, depth=depth, body=body, normal=normal, face=face,
                            bary=bary, rays=rays, rois={bid: r for bid, _, r in jobs},
                            origin=(box[0], box[1]))

    # ---------------------------------------------------------------- internals
    def _face_lod(self, b: _Body, T: NDArray[np.float64], k: int) -> NDArray[np.float32] | None:
        """(F,) mip level of every face: ``0.5 log2(texel area / pixel area)`` of the face
        (pixel area from the pinhole projection, sub-pixels for ssaa k), clipped to the
        pyramid; None if no face is minified (then level 0 is sampled directly)."""
        if b.tex_area is None:
            return None
        v = b.mesh.vertices @ T[:3, :3].T + T[:3, 3]
        z = v[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = v[:, :2] / z[:, None]
        fc = b.mesh.faces
        p0, p1, p2 = xy[fc[:, 0]], xy[fc[:, 1]], xy[fc[:, 2]]
        e1, e2 = p1 - p0, p2 - p0
        K = np.asarray(self.camera.K, dtype=np.float64)
        area_px = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]) * abs(K[0, 0] * K[1, 1]) * k * k
        with np.errstate(divide="ignore", invalid="ignore"):
            lod = 0.5 * np.log2(b.tex_area / area_px)
        lod[~np.isfinite(lod) | (z[fc].min(axis=1) <= 0)] = 0.0  # degenerate / behind: level 0
        np.clip(lod, 0.0, len(b.pyramid) - 1, out=lod)
        return lod.astype(np.float32) if lod.max() > 0 else None

    def _background_image(self, background: NDArray[np.uint8] | None, H: int, W: int) -> NDArray[np.uint8]:
        if background is not None:
            return background.copy()
        if self._bg_img is None or self._bg_img.shape[:2] != (H, W):
            self._bg_img = np.empty((H, W, 3), np.uint8)
            self._bg_img[:] = self.background
        return self._bg_img.copy()

    @staticmethod
    def _light(light_dir_cam: NDArray[np.float64] | None) -> NDArray[np.float32]:
        v = np.array([0.0, -0.5, -1.0]) if light_dir_cam is None else np.asarray(light_dir_cam, float).ravel()
        n = np.linalg.norm(v) if v.shape == (3,) else 0.0
        if not n > 0 or not np.isfinite(n):
            raise VtbenchError(f"light_dir_cam must be a non-zero 3-vector, got {light_dir_cam!r}")
        return (v / n).astype(np.float32)

    def _cast(self, g: CameraRays, jobs: list, k: int, box: tuple[int, int, int, int],
              surface: bool = True):
        """Z-buffered cast of every job's ROI (pixel box scaled by k) on the ray grid ``g``,
        into images covering the pixel box ``box`` (x0, y0, x1, y1; the jobs' ROIs lie in it).

        Returns depth, body, face, bary (of ``box``, scaled by k) and body id -> flat indices
        of its pixels in them. Only depth and body are merged per body; face and barycentrics
        are copied once at the end for the winning pixels (``surface=False``: not at all, they
        stay empty)."""
        o3d = self._o3d
        rays, rays4 = g.rays, g.rays4
        bx, by = box[0] * k, box[1] * k
        Hk, Wk = (box[3] - box[1]) * k, (box[2] - box[0]) * k
        depth = np.full((Hk, Wk), np.inf, np.float32)
        body = np.full((Hk, Wk), -1, np.int32)
        hits = {}
        for bid, T, (x0, y0, x1, y1) in jobs:
            sl = (slice(y0 * k, y1 * k), slice(x0 * k, x1 * k))  # of the ray grid
            ol = (slice(y0 * k - by, y1 * k - by), slice(x0 * k - bx, x1 * k - bx))  # of the images
            bd = self._bodies[bid]
            if bd.planar is not None:
                t, prim, uvs = _cast_planar(bd.planar, rays[sl], T)
            else:
                # rays moved into the body frame: origin R^T (0 - t), direction R^T d (length
                # kept, so t_hit stays the camera z of the hit); one matmul [x y 1 1] @ M
                R = T[:3, :3].astype(np.float32)
                M = np.zeros((4, 6), np.float32)
                M[:3, 3:] = R
                M[3, :3] = -(R.T @ T[:3, 3].astype(np.float32))
                buf = rays4[sl] @ M  # (h, w, 6)
                res = bd.scene.cast_rays(o3d.core.Tensor.from_numpy(buf), nthreads=self.nthreads)
                t = res["t_hit"].numpy()
                prim, uvs = res["primitive_ids"].numpy(), res["primitive_uvs"].numpy()
            dsub = depth[ol]
            closer = t < dsub
            if not closer.any():
                continue
            np.minimum(dsub, t, out=dsub)
            np.copyto(body[ol], bid, where=closer)
            hits[bid] = (prim, uvs)
        face = np.full((Hk, Wk), -1, np.int32)
        bary = np.zeros((Hk, Wk, 2), np.float32)
        pix: dict[int, NDArray[np.intp]] = {}
        if not surface:
            return depth, body, face, bary, pix
        for bid, _T, (x0, y0, x1, y1) in jobs:
            if bid not in hits:
                continue
            ol = (slice(y0 * k - by, y1 * k - by), slice(x0 * k - bx, x1 * k - bx))
            local = np.flatnonzero(body[ol] == bid)
            if local.size == 0:
                continue
            wk = (x1 - x0) * k
            idx = (local // wk + y0 * k - by) * Wk + (local % wk + x0 * k - bx)
            prim, uvs = hits[bid]
            face.ravel()[idx] = np.take(prim.ravel(), local)
            _scatter_rows(bary, idx, np.take(uvs.reshape(-1, 2), local, axis=0))
            pix[bid] = idx
        return depth, body, face, bary, pix

    def _fill(self, bid: int, T: NDArray[np.float64], r: tuple[int, int, int, int], k: int,
              rays: NDArray[np.float32], body: NDArray[np.int32], face: NDArray[np.int32],
              bary: NDArray[np.float32], normal_out: NDArray[np.float32] | None,
              color_out: NDArray[np.uint8] | None, light: NDArray[np.float32],
              ambient: float, diffuse: float, idx: NDArray[np.intp] | None = None) -> None:
        """Normals and shaded texture colour of the pixels body ``bid`` won inside its ROI.

        Pose-dependent quantities are computed per face (F), then gathered per pixel (N):
        a face is seen from its front iff the camera centre o is on its positive side,
        ``(o - A) . n > 0`` (then ``n . ray < 0``); the shading normal's dot with the light is
        linear in the barycentrics and its length is ``sqrt(w^T G w)`` with G the corners' Gram
        matrix, so per pixel only scalars are interpolated.
        """
        if idx is None:
            x0, y0, x1, y1 = r
            Hk, Wk = body.shape
            sl = (slice(y0 * k, y1 * k), slice(x0 * k, x1 * k))
            local = np.flatnonzero(body[sl] == bid)
            wk = (x1 - x0) * k
            idx = (local // wk + y0 * k) * Wk + (local % wk + x0 * k)  # flat pixel indices
        if idx.size == 0:
            return
        b = self._bodies[bid]
        f = np.take(face.ravel(), idx)
        b12 = np.take(bary.reshape(-1, 2), idx, axis=0)
        b1, b2 = b12[:, 0], b12[:, 1]
        b0 = 1.0 - b1 - b2
        R = T[:3, :3].astype(np.float32)
        o_body = -(R.T @ T[:3, 3].astype(np.float32))
        front = np.einsum("fd,fd->f", o_body - b.first_vertex, b.face_normals) >= 0
        sign = np.where(front, 1.0, -1.0).astype(np.float32)  # (F,)
        if normal_out is not None:
            n_cam = (b.face_normals @ R.T) * sign[:, None]  # (F, 3) camera frame, toward camera
            _scatter_rows(normal_out, idx, np.take(n_cam, f, axis=0))
        if color_out is None:
            return
        if diffuse == 0.0:  # unshaded (albedo): the same value as the formula below, without the per-pixel work
            intensity = np.full(len(idx), ambient, np.float32)
        else:
            l_body = R.T @ light
            s = (b.corner_normals.reshape(-1, 3) @ l_body).reshape(-1, 3) * sign[:, None]  # (F, 3)
            sf = np.take(s, f, axis=0)  # corner normal . light
            dot = b0 * sf[:, 0] + b1 * sf[:, 1] + b2 * sf[:, 2]
            g = np.take(b.gram, f, axis=0)  # (N, 6): g00 g11 g22 g01 g02 g12
            n2 = (b0 * b0 * g[:, 0] + b1 * b1 * g[:, 1] + b2 * b2 * g[:, 2]
                  + 2 * (b0 * b1 * g[:, 3] + b0 * b2 * g[:, 4] + b1 * b2 * g[:, 5]))
            intensity = ambient + diffuse * np.maximum(dot, 0.0) / np.sqrt(np.maximum(n2, 1e-12))
        mp = np.take(b.tex_a, f, axis=0)  # (N, 2) texture px: A + b1 (B - A) + b2 (C - A)
        mp += b1[:, None] * np.take(b.tex_e1, f, axis=0)
        mp += b2[:, None] * np.take(b.tex_e2, f, axis=0)
        lod = self._face_lod(b, T, k) if len(b.pyramid) > 1 else None
        if lod is None:
            texel = _sample(b.mesh.texture, mp).astype(np.float32)
        else:
            texel = _sample_mip(b.pyramid, mp, np.take(lod, f))
        rgb = texel * intensity[:, None].astype(np.float32)
        np.clip(rgb + 0.5, 0, 255, out=rgb)
        _scatter_rows(color_out, idx, rgb.astype(np.uint8))
