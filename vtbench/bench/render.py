"""Renderer benchmarks: one 16k-triangle textured object and a 12-body simulator-like scene.

Every function returns a dict of figures (milliseconds are medians over the frames) and runs a
baseline in the same process so the ratios are meaningful on a shared machine:
``cull=False`` (every body casts the full frame) and "rebuild" (one RaycastingScene rebuilt per
frame from the transformed vertices, one full-frame cast). Run ``python -m vtbench.bench.render``.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from vtbench.io.trial import CameraInfo
from vtbench.render.mesh import TexturedMesh, box_mesh
from vtbench.render.raycast import Renderer, RenderOutput
from vtbench.tactile.sdf import o3d_tensor


def bench_camera(width: int = 640, height: int = 480, distorted: bool = True) -> CameraInfo:
    """A 640x480 camera like a webcam (fx = fy = 615 px, mild barrel distortion)."""
    K = np.array([[615.0, 0, width / 2 - 0.5 + 3.1], [0, 615.0, height / 2 - 0.5 - 2.4], [0, 0, 1]])
    dist = np.array([-0.12, 0.05, 0.0005, -0.0003, 0.0]) if distorted else np.zeros(5)
    return CameraInfo(width=width, height=height, K=K, dist=dist)


def noise_texture(size: tuple[int, int], seed: int, cells: int = 24) -> NDArray[np.uint8]:
    """A seeded colourful texture: smooth random colour blobs plus a fine checker (BGR)."""
    import cv2

    rng = np.random.default_rng(seed)
    h, w = size
    low = rng.integers(0, 256, (cells, cells, 3), dtype=np.uint8)
    img = cv2.resize(low, (w, h), interpolation=cv2.INTER_CUBIC).astype(np.int16)
    yy, xx = np.mgrid[0:h, 0:w]
    checker = (((yy // max(1, h // 64)) + (xx // max(1, w // 64))) % 2) * 40 - 20
    return np.clip(img + checker[..., None], 0, 255).astype(np.uint8)


def textured_sphere(radius: float, n_faces: int = 16000, seed: int = 0,
                    tex_size: int = 1024) -> TexturedMesh:
    """UV sphere with about ``n_faces`` triangles and equirectangular per-corner UVs (seam-safe)."""
    import trimesh

    n_lat = max(4, int(round(np.sqrt(n_faces / 8))))  # trimesh: 4 * n_lat * 2 n_lat faces
    m = trimesh.creation.uv_sphere(radius=radius, count=[n_lat, 2 * n_lat])
    v, f = np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int32)
    d = v / np.linalg.norm(v, axis=1, keepdims=True)
    lon = np.arctan2(d[:, 1], d[:, 0]) / (2 * np.pi) + 0.5
    lat = np.arcsin(np.clip(d[:, 2], -1, 1)) / np.pi + 0.5
    uv = np.stack([lon, lat], axis=1)[f]  # (F, 3, 2)
    # faces straddling the longitude seam: lift the small u's by 1, then wrap the face back
    span = uv[..., 0].max(axis=1) - uv[..., 0].min(axis=1)
    seam = span > 0.5
    u = uv[seam, :, 0]
    u[u < 0.5] += 1.0
    uv[seam, :, 0] = u - np.where(u.mean(axis=1, keepdims=True) > 1.0, 1.0, 0.0)
    uv[..., 0] = np.clip(uv[..., 0], 0.0, 1.0)
    return TexturedMesh(v, f, uv.astype(np.float32), noise_texture((tex_size, tex_size), seed))


def textured_box(extents: NDArray[np.float64] | tuple[float, float, float], seed: int = 0,
                 tex_size: int = 128) -> TexturedMesh:
    """Box (12 triangles) with each face mapping the whole texture."""
    return box_mesh(np.asarray(extents, dtype=float), noise_texture((tex_size, tex_size), seed, cells=4))


def textured_quad(width: float, height: float, texture: NDArray[np.uint8]) -> TexturedMesh:
    """Rectangle in the z = 0 plane, normal +z, texture upright when seen from +z."""
    w, h = width / 2, height / 2
    v = np.array([[-w, -h, 0], [w, -h, 0], [w, h, 0], [-w, h, 0]], float)
    f = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32)[f]
    return TexturedMesh(v, f, uv, texture)


def _T(rotvec, t) -> NDArray[np.float64]:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = t
    return T


def sim_like_scene(seed: int = 0) -> tuple[list[tuple[str, TexturedMesh]], list[NDArray[np.float64]]]:
    """12 bodies like a simulator frame: a 16k-triangle object at 0.5 m (about 1/10 of the
    image), 7 finger links and a palm around it, 2 AprilTag-sized quads, and a table plane
    covering the lower part of the image. Returns [(name, mesh)], [T_cam_body]."""
    rng = np.random.default_rng(seed)
    bodies: list[tuple[str, TexturedMesh]] = [("object", textured_sphere(0.085, 16000, seed))]
    poses = [_T(rng.normal(size=3), [0.0, 0.0, 0.5])]
    for i in range(7):
        import trimesh

        c = trimesh.creation.capsule(height=0.045, radius=0.011, count=[16, 16])
        bodies.append((f"link{i}", TexturedMesh(c.vertices, c.faces,
                                                np.full((len(c.faces), 3, 2), 0.5, np.float32),
                                                noise_texture((64, 64), seed + 1 + i, cells=4))))
        ang = 2 * np.pi * i / 7
        poses.append(_T(rng.normal(size=3) * 0.5, [0.1 * np.cos(ang), 0.09 * np.sin(ang), 0.47]))
    bodies.append(("palm", textured_box((0.11, 0.09, 0.03), seed + 10)))
    poses.append(_T([0.2, 0.1, 0.0], [0.0, -0.02, 0.6]))
    for j in range(2):
        tex = (rng.integers(0, 2, (10, 10)) * 255).astype(np.uint8)
        tex = np.repeat(np.repeat(tex, 16, axis=0), 16, axis=1)
        bodies.append((f"tag{j}", textured_quad(0.04, 0.04, np.dstack([tex] * 3))))
        poses.append(_T([np.pi, 0.3 * (j - 0.5), 0.0], [-0.09 + 0.18 * j, 0.1, 0.55]))
    bodies.append(("table", textured_quad(2.0, 2.0, noise_texture((512, 512), seed + 20))))
    poses.append(_T([np.pi / 2 + 0.35, 0.0, 0.0], [0.0, 0.2, 0.7]))  # floor tilted toward the camera
    return bodies, poses


def _median_ms(fn: Callable[[], object], n: int, wall: list[float] | None = None) -> float:
    """Median CPU time (ms) of ``fn`` over ``n`` calls after a warm-up. CPU (process) time is the
    cost on one core when everything runs single-threaded, and is much less disturbed by other
    processes on a shared machine than wall time; the wall-clock median is appended to
    ``wall`` if given."""
    fn()  # warm-up
    cpu, ts = [], []
    for _ in range(n):
        t, c = time.perf_counter(), time.process_time()
        fn()
        cpu.append(time.process_time() - c)
        ts.append(time.perf_counter() - t)
    if wall is not None:
        wall.append(float(np.median(ts) * 1e3))
    return float(np.median(cpu) * 1e3)


def _rebuild_frame(renderer, meshes: list[TexturedMesh], poses: dict[int, NDArray[np.float64]]):
    """Baseline strategy (b): rebuild one RaycastingScene from the transformed vertices, cast
    the full frame once, then shade with the renderer's own shading code."""
    import open3d as o3d

    nt = renderer.nthreads
    scene = o3d.t.geometry.RaycastingScene(nthreads=nt)
    gid_to_body = []
    for bid, T in poses.items():
        v = (meshes[bid].vertices @ T[:3, :3].T + T[:3, 3]).astype(np.float32)
        scene.add_triangles(o3d_tensor(v), o3d_tensor(meshes[bid].faces.astype(np.uint32)))
        gid_to_body.append(bid)
    g = renderer.grid(1)
    H, W = g.shape
    rays = np.zeros((H, W, 6), np.float32)
    rays[..., 3:] = g.rays
    res = scene.cast_rays(o3d.core.Tensor.from_numpy(rays), nthreads=nt)
    depth = res["t_hit"].numpy().astype(np.float32)
    hit = np.isfinite(depth)
    gid = res["geometry_ids"].numpy().astype(np.int64)
    body = np.full((H, W), -1, np.int32)
    body[hit] = np.asarray(gid_to_body, np.int32)[gid[hit]]
    face = np.where(hit, res["primitive_ids"].numpy().astype(np.int64), -1).astype(np.int32)
    bary = np.where(hit[..., None], res["primitive_uvs"].numpy(), 0).astype(np.float32)
    normal = np.zeros((H, W, 3), np.float32)
    color = renderer._background_image(None, H, W)
    light = renderer._light(None)
    for bid, T in poses.items():
        renderer._fill(bid, T, (0, 0, W, H), 1, g.rays, body, face, bary, normal, color, light, 0.35, 0.65)
    return RenderOutput(color, depth, body, normal, face, bary, g.rays)


def bench_render(n_frames: int = 20, nthreads: int = 1, seed: int = 0) -> dict[str, float]:
    """640x480 frame of one 16k-triangle textured object at 0.5 m, ``nthreads`` open3d threads
    (and OpenCV limited to the same). Figures in ms (medians) and the speed-up ratios."""
    import cv2

    prev = cv2.getNumThreads()
    cv2.setNumThreads(max(1, nthreads) if nthreads > 0 else prev)
    try:
        cam = bench_camera()
        mesh = textured_sphere(0.085, 16000, seed)
        r = Renderer(cam, nthreads=nthreads)
        t0 = time.perf_counter()
        b = r.add_body(mesh, "object")
        add_ms = (time.perf_counter() - t0) * 1e3
        rng = np.random.default_rng(seed)
        Ts = [_T(rng.normal(size=3), [rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03), 0.5])
              for _ in range(n_frames)]
        it = iter(range(10**9))
        wall: list[float] = []
        culled = _median_ms(lambda: r.render({b: Ts[next(it) % n_frames]}), n_frames, wall)
        it = iter(range(10**9))
        full = _median_ms(lambda: r.render({b: Ts[next(it) % n_frames]}, cull=False), n_frames)
        it = iter(range(10**9))
        rebuild = _median_ms(lambda: _rebuild_frame(r, [mesh], {b: Ts[next(it) % n_frames]}),
                             max(3, n_frames // 2))
        r_nomip = Renderer(cam, nthreads=nthreads, mipmap=False)
        b_nomip = r_nomip.add_body(mesh, "object")
        it = iter(range(10**9))
        nomip = _median_ms(lambda: r_nomip.render({b_nomip: Ts[next(it) % n_frames]}), n_frames)
        it = iter(range(10**9))
        depth_only = _median_ms(lambda: r.render({b: Ts[next(it) % n_frames]}, shade=False), n_frames)
        out = r.render({b: Ts[0]})
        frac = float(out.mask.mean())
        roi = out.rois[b]
        roi_frac = (roi[2] - roi[0]) * (roi[3] - roi[1]) / (cam.width * cam.height)
        return {
            "n_faces": float(mesh.n_faces),
            "nthreads": float(nthreads),
            "add_body_ms": add_ms,
            "render_ms_16k": culled,
            "render_wall_ms_16k": wall[0],
            "render_fps": 1e3 / culled,
            "render_ms_16k_nomipmap": nomip,
            "render_ms_16k_shade_off": depth_only,
            "baseline_full_frame_ms": full,
            "baseline_rebuild_ms": rebuild,
            "speedup_vs_full_frame": full / culled,
            "speedup_vs_rebuild": rebuild / culled,
            "object_pixel_fraction": frac,
            "roi_pixel_fraction": roi_frac,
        }
    finally:
        cv2.setNumThreads(prev)


def bench_scene(n_frames: int = 10, nthreads: int = 1, seed: int = 0, ssaa: int = 2) -> dict[str, float]:
    """The 12-body simulator-like scene (:func:`sim_like_scene`): culled render vs no culling vs
    rebuild-per-frame, plus an anti-aliased (``ssaa``) frame. Checks that all three agree."""
    import cv2

    prev = cv2.getNumThreads()
    cv2.setNumThreads(max(1, nthreads) if nthreads > 0 else prev)
    try:
        cam = bench_camera()
        bodies, Ts = sim_like_scene(seed)
        r = Renderer(cam, nthreads=nthreads)
        ids = [r.add_body(m, n) for n, m in bodies]
        poses = dict(zip(ids, Ts))
        meshes = [m for _, m in bodies]
        wall: list[float] = []
        culled = _median_ms(lambda: r.render(poses), n_frames, wall)
        full = _median_ms(lambda: r.render(poses, cull=False), max(3, n_frames // 2))
        rebuild = _median_ms(lambda: _rebuild_frame(r, meshes, poses), max(3, n_frames // 2))
        aa = _median_ms(lambda: r.render(poses, ssaa=ssaa), max(3, n_frames // 3))
        a, b, c = r.render(poses), r.render(poses, cull=False), _rebuild_frame(r, meshes, poses)
        agree_full = float(np.array_equal(a.body, b.body) and np.array_equal(a.color, b.color))
        agree_rebuild = float((a.body == c.body).mean())
        rays_cast = sum((x1 - x0) * (y1 - y0) for x0, y0, x1, y1 in a.rois.values())
        return {
            "n_bodies": float(len(ids)),
            "n_faces_total": float(sum(m.n_faces for m in meshes)),
            "nthreads": float(nthreads),
            "scene12_ms": culled,
            "scene12_wall_ms": wall[0],
            "scene12_fps": 1e3 / culled,
            "scene12_nocull_ms": full,
            "scene12_rebuild_ms": rebuild,
            f"scene12_ssaa{ssaa}_ms": aa,
            "speedup_vs_nocull": full / culled,
            "speedup_vs_rebuild": rebuild / culled,
            "rays_cast_per_pixel": rays_cast / (cam.width * cam.height),
            "covered_fraction": float(a.mask.mean()),
            "culled_equals_nocull": agree_full,
            "rebuild_body_agreement": agree_rebuild,
        }
    finally:
        cv2.setNumThreads(prev)


def main() -> None:
    from rich.console import Console
    from rich.table import Table

    con = Console()
    for name, fn in (("one 16k-triangle object", bench_render), ("12-body scene", bench_scene)):
        res = fn()
        t = Table(title=f"render: {name} (640x480, one core)")
        t.add_column("figure")
        t.add_column("value", justify="right")
        for k, v in res.items():
            t.add_row(k, f"{v:.3f}" if abs(v) < 100 else f"{v:.1f}")
        con.print(t)


if __name__ == "__main__":
    main()
