"""Renderer and camera helpers against hand-computed truth (pinhole maths, known textures)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from matplotlib.path import Path as MplPath
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from vtbench.errors import VtbenchError
from vtbench.io.trial import CameraInfo
from vtbench.render.camera import CameraRays, project, ray_grid, undistort_pixels
from vtbench.render.mesh import TexturedMesh
from vtbench.render.raycast import Renderer, cast_depth

W, H = 640, 480
FX, FY, CX, CY = 600.0, 610.0, 320.3, 240.7
K = np.array([[FX, 0, CX], [0, FY, CY], [0, 0, 1.0]])
DIST = np.array([-0.28, 0.09, 0.0012, -0.0008, -0.01])


def cam(dist=None) -> CameraInfo:
    return CameraInfo(width=W, height=H, K=K, dist=np.zeros(5) if dist is None else np.asarray(dist, float))


def small_cam(dist=None) -> CameraInfo:
    """Half-size camera (320 x 240, same field of view) for the costlier tests."""
    Ks = np.diag([0.5, 0.5, 1.0]) @ K
    return CameraInfo(width=W // 2, height=H // 2, K=Ks,
                      dist=np.zeros(5) if dist is None else np.asarray(dist, float))


def pose(rotvec=(0, 0, 0), t=(0, 0, 0.5)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = t
    return T


# the plane's +z (its front, CCW winding) turned toward the camera: body y -> camera -y
FACING = (np.pi, 0, 0)


def plane(half: float, texture: np.ndarray) -> TexturedMesh:
    """Square in the body z = 0 plane, +z normal; u along +x, v along +y (full texture)."""
    v = np.array([[-half, -half, 0], [half, -half, 0], [half, half, 0], [-half, half, 0]], float)
    f = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    uv_v = (v[:, :2] + half) / (2 * half)
    return TexturedMesh(v, f, uv_v[f].astype(np.float32), texture)


def box(ext, color=(200, 200, 200)) -> TexturedMesh:
    import trimesh

    m = trimesh.creation.box(extents=ext)
    tex = np.full((4, 4, 3), color, np.uint8)
    return TexturedMesh(m.vertices, m.faces, np.full((len(m.faces), 3, 2), 0.5, np.float32), tex)


def sphere(radius: float, count=(40, 40)) -> TexturedMesh:
    import trimesh

    m = trimesh.creation.uv_sphere(radius=radius, count=list(count))
    tex = np.full((4, 4, 3), 255, np.uint8)
    return TexturedMesh(m.vertices, m.faces, np.full((len(m.faces), 3, 2), 0.5, np.float32), tex)


def pixel_centres() -> np.ndarray:
    uu, vv = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    return np.stack([uu, vv], axis=-1)


# ------------------------------------------------------------------------------------ camera


def test_ray_grid_is_K_inverse_without_distortion():
    g = ray_grid(cam())
    uv = pixel_centres()
    assert g.shape == (H, W, 3)
    np.testing.assert_allclose(g[..., 0], (uv[..., 0] - CX) / FX, atol=1e-6)
    np.testing.assert_allclose(g[..., 1], (uv[..., 1] - CY) / FY, atol=1e-6)
    assert np.all(g[..., 2] == 1)


def test_distorted_rays_reproject_onto_their_pixels():
    c = cam(DIST)
    g = ray_grid(c)
    uv = project(c, np.eye(4), g.reshape(-1, 3).astype(np.float64)).reshape(H, W, 2)
    assert np.abs(uv - pixel_centres()).max() < 2e-3
    # the distortion is strong enough to matter: the plain K^-1 ray is far off at the corner
    xy = undistort_pixels(c, [[0.0, 0.0]])
    assert np.hypot(*(xy[0] - [(0 - CX) / FX, (0 - CY) / FY])) * FX > 20


def test_project_matches_K_and_rejects_points_behind():
    T = pose((0.1, -0.2, 0.3), (0.01, -0.02, 0.4))
    P = np.array([[0.01, 0.02, 0.03], [0.0, 0.0, -1.0]])
    uv = project(cam(), T, P)
    pc = P[0] @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(uv[0], [FX * pc[0] / pc[2] + CX, FY * pc[1] / pc[2] + CY], atol=1e-9)
    assert np.all(np.isnan(uv[1]))


# ------------------------------------------------------------------------------------ plane


@pytest.mark.parametrize("fast_planar", [True, False])
def test_plane_depth_normals_and_corners(fast_planar):
    r = Renderer(cam(), fast_planar=fast_planar)
    b = r.add_body(plane(0.1, np.full((8, 8, 3), 128, np.uint8)))
    out = r.render({b: pose(FACING, (0, 0, 0.5))})
    # corners at x, y = +-0.1 m, z = 0.5: u = CX +- 120, v = CY +- 122 (pixel centres inside)
    u0, u1 = CX - FX * 0.2, CX + FX * 0.2
    v0, v1 = CY - FY * 0.2, CY + FY * 0.2
    uv = pixel_centres()
    expect = (uv[..., 0] > u0) & (uv[..., 0] < u1) & (uv[..., 1] > v0) & (uv[..., 1] < v1)
    assert np.array_equal(out.mask, expect)
    np.testing.assert_allclose(out.depth[expect], 0.5, atol=1e-5)
    assert np.all(np.isinf(out.depth[~expect]))
    np.testing.assert_allclose(out.normal[expect], np.broadcast_to([0, 0, -1], (expect.sum(), 3)), atol=1e-6)
    assert np.all(out.normal[~expect] == 0)
    assert set(np.unique(out.face[expect])) == {0, 1} and np.all(out.face[~expect] == -1)
    assert np.all(out.body[expect] == b) and np.all(out.body[~expect] == -1)
    p = out.points_cam
    np.testing.assert_allclose(p[expect][:, 2], 0.5, atol=1e-5)
    assert np.abs(p[expect][:, :2]).max() <= 0.1 + 1e-6
    assert np.all(np.isnan(p[~expect]))


def test_texture_halves_and_uv_convention():
    tex = np.zeros((32, 64, 3), np.uint8)
    tex[:, :32] = (0, 0, 255)  # left half red (BGR)
    tex[:, 32:] = (255, 0, 0)  # right half blue
    r = Renderer(cam())
    b = r.add_body(plane(0.1, tex))
    out = r.render({b: pose(FACING, (0, 0, 0.5))}, light_dir_cam=np.array([0, 0, -1.0]),
                   ambient=0.0, diffuse=1.0)
    uv = pixel_centres()
    inside = out.mask
    left = inside & (uv[..., 0] < CX - 5)
    right = inside & (uv[..., 0] > CX + 5)
    assert left.sum() > 10000 and right.sum() > 10000
    assert np.all(out.color[left] == (0, 0, 255))
    assert np.all(out.color[right] == (255, 0, 0))


@pytest.mark.parametrize("fast_planar", [True, False])
def test_texture_lookup_is_bilinear_at_predicted_texel(fast_planar):
    th, tw = 50, 64
    tex = np.zeros((th, tw, 3), np.uint8)
    tex[..., 0] = (np.arange(tw) * 4)[None, :]  # blue = 4 * column
    tex[..., 1] = (np.arange(th) * 5)[:, None]  # green = 5 * row (row 0 = top = v 1)
    r = Renderer(cam(), fast_planar=fast_planar)
    b = r.add_body(plane(0.1, tex))
    out = r.render({b: pose(FACING, (0, 0, 0.5))}, light_dir_cam=np.array([0, 0, -1.0]),
                   ambient=0.0, diffuse=1.0)
    m = out.mask
    uv = pixel_centres()[m]
    x = (uv[:, 0] - CX) / FX * 0.5  # camera x = body x
    y = -(uv[:, 1] - CY) / FY * 0.5  # camera y = -body y
    # texel centres at u = (k + 0.5) / W (OBJ convention); clamped at the texture border
    col = np.clip((x + 0.1) / 0.2 * tw - 0.5, 0, tw - 1)
    row = np.clip((1 - (y + 0.1) / 0.2) * th - 0.5, 0, th - 1)
    assert np.abs(out.color[m][:, 0] - 4 * col).max() <= 1.0
    assert np.abs(out.color[m][:, 1] - 5 * row).max() <= 1.0


def test_lambert_shading_value():
    r = Renderer(cam())
    b = r.add_body(plane(0.1, np.full((4, 4, 3), 200, np.uint8)))
    light = np.array([0.0, -1.0, -1.0])  # 45 deg to the plane normal (0, 0, -1)
    out = r.render({b: pose(FACING, (0, 0, 0.5))}, light_dir_cam=light, ambient=0.2, diffuse=0.8)
    expect = round(200 * (0.2 + 0.8 * np.cos(np.pi / 4)))
    assert np.all(np.abs(out.color[out.mask].astype(int) - expect) <= 1)


def test_unshaded_render_is_the_texture_times_ambient():
    tex = np.full((4, 4, 3), (40, 120, 200), np.uint8)
    r = Renderer(cam())
    b = r.add_body(plane(0.1, tex))
    out = r.render({b: pose(FACING, (0, 0, 0.5))}, ambient=1.0, diffuse=0.0)
    assert np.array_equal(np.unique(out.color[out.mask], axis=0), [[40, 120, 200]])
    half = r.render({b: pose(FACING, (0, 0, 0.5))}, ambient=0.5, diffuse=0.0)
    assert np.array_equal(np.unique(half.color[half.mask], axis=0), [[20, 60, 100]])


def test_cast_depth_of_a_posed_mesh_matches_the_renderer_and_a_plane(rng):
    # a tilted plane in the camera frame: depth along ray (x, y, 1) solves n . (z d) = n . p0
    c = cam(DIST)
    grid = CameraRays.build(c)
    T = pose((0.4, -0.3, 0.2), (0.02, -0.01, 0.45))
    m = plane(0.08, np.zeros((4, 4, 3), np.uint8))
    V = m.vertices @ T[:3, :3].T + T[:3, 3]
    roi = (200, 150, 460, 330)
    d = cast_depth(grid, V, m.faces, roi)
    assert d.shape == (180, 260)
    rays = grid.rays[150:330, 200:460].astype(np.float64)
    n, p0 = T[:3, 2], T[:3, 3]
    z = (n @ p0) / (rays @ n)
    hit = np.isfinite(d)
    assert 0.3 * d.size < hit.sum() < d.size
    assert np.abs(d[hit] - z[hit]).max() < 1e-5
    # several bodies at once equal the per-body renderer's z-buffered depth, pixel for pixel
    meshes = [box((0.03, 0.05, 0.02)), sphere(0.02), box((0.06, 0.01, 0.01))]
    poses = [pose(rng.normal(0, 0.5, 3), (x, y, zz)) for x, y, zz in ((-0.02, 0, 0.4), (0.01, 0.01, 0.38), (0, 0.02, 0.42))]
    r = Renderer(c)
    ids = [r.add_body(mm) for mm in meshes]
    ref = r.render(dict(zip(ids, poses)), roi=roi, crop=True, depth_only=True).depth
    offs = np.cumsum([0] + [len(mm.vertices) for mm in meshes])
    Vall = np.concatenate([mm.vertices @ P[:3, :3].T + P[:3, 3] for mm, P in zip(meshes, poses)])
    Fall = np.concatenate([mm.faces + o for mm, o in zip(meshes, offs)])
    got = cast_depth(grid, Vall, Fall, roi)
    assert np.array_equal(np.isfinite(got), np.isfinite(ref)) and np.isfinite(got).sum() > 1000
    assert np.abs(got[np.isfinite(got)] - ref[np.isfinite(ref)]).max() < 1e-5
    # out of view, behind the camera: all empty
    assert not np.isfinite(cast_depth(grid, V - [0, 0, 1.0], m.faces, roi)).any()


# ------------------------------------------------------------------------------------ geometry


def test_box_silhouette_is_hull_of_projected_corners():
    ext = np.array([0.06, 0.158, 0.21])
    T = pose((0.4, -0.7, 0.25), (0.02, -0.01, 0.55))
    r = Renderer(cam())
    b = r.add_body(box(ext))
    out = r.render({b: T})
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * ext / 2
    uv = project(cam(), T, corners)
    hull = uv[ConvexHull(uv).vertices]
    expect = MplPath(hull).contains_points(pixel_centres().reshape(-1, 2)).reshape(H, W)
    iou = (expect & out.mask).sum() / (expect | out.mask).sum()
    assert iou > 0.98
    # normals are unit, face the camera, and there are 3 visible box faces at most
    n = out.normal[out.mask]
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1, atol=1e-5)
    assert np.all(np.einsum("nd,nd->n", n, out.rays[out.mask]) < 0)
    assert len(np.unique(np.round(n, 4), axis=0)) <= 3


def test_distorted_silhouette_of_small_sphere_matches_projectPoints():
    c = cam(DIST)
    centre = np.array([0.17, -0.12, 0.45])  # near the top-right corner where distortion is large
    r = Renderer(c)
    b = r.add_body(sphere(0.002))
    out = r.render({b: pose((0, 0, 0), centre)})
    ys, xs = np.nonzero(out.mask)
    assert len(xs) > 10
    got = np.array([xs.mean(), ys.mean()])
    want = project(c, np.eye(4), centre[None])[0]
    undistorted = project(cam(), np.eye(4), centre[None])[0]
    assert np.hypot(*(want - undistorted)) > 10  # the test is sensitive to distortion
    assert np.hypot(*(got - want)) < 0.5
    # every hit point reprojects onto its own pixel
    uv = project(c, np.eye(4), out.points_cam[out.mask].astype(np.float64))
    assert np.abs(uv - np.stack([xs, ys], axis=1)).max() < 0.02


def test_sphere_depth_and_normals_match_analytic():
    rad, centre = 0.05, np.array([0.01, 0.02, 0.4])
    r = Renderer(cam())
    b = r.add_body(sphere(rad, (64, 64)))
    out = r.render({b: pose((0.3, 0.2, 0.1), centre)})
    m = out.mask
    d = out.rays[m].astype(np.float64)  # rays with z = 1
    # analytic first intersection of t*d with the sphere: |t d - c|^2 = r^2
    a, bb, cc = (d * d).sum(1), -2 * d @ centre, centre @ centre - rad**2
    disc = bb**2 - 4 * a * cc
    ok = disc > 0
    t = (-bb[ok] - np.sqrt(disc[ok])) / (2 * a[ok])
    sag = rad * (1 - np.cos(2 * np.pi / 64))  # facet depth below the sphere, bound
    p = out.points_cam[m][ok]
    dist = np.linalg.norm(p - centre, axis=1)
    assert dist.max() < rad + 1e-5 and dist.min() > rad - 2 * sag
    # along the ray the facet error grows as 1/cos(incidence): check rays that meet the surface
    # within 60 degrees of its normal
    hit_true = t[:, None] * d[ok]
    cos_inc = -np.einsum("nd,nd->n", (hit_true - centre) / rad, d[ok] / np.linalg.norm(d[ok], axis=1, keepdims=True))
    steep = cos_inc > 0.5
    assert steep.sum() > 0.5 * len(t)
    assert np.abs(out.depth[m][ok][steep] - t[steep]).max() < 2 * sag / 0.5 + 1e-5
    n_true = (p - centre) / np.linalg.norm(p - centre, axis=1, keepdims=True)
    cosang = np.einsum("nd,nd->n", out.normal[m][ok], n_true)
    assert np.percentile(cosang, 5) > np.cos(np.radians(6))


# ------------------------------------------------------------------------------------ scenes


def test_two_bodies_zbuffer_order_and_ids():
    r = Renderer(cam())
    near = r.add_body(plane(0.05, np.full((4, 4, 3), 50, np.uint8)), "near")
    far = r.add_body(plane(0.1, np.full((4, 4, 3), 250, np.uint8)), "far")
    poses = {far: pose(FACING, (0.02, 0, 0.6)), near: pose(FACING, (0, 0, 0.5))}
    out = r.render(poses)
    out2 = r.render(dict(reversed(list(poses.items()))))
    assert np.array_equal(out.body, out2.body) and np.array_equal(out.depth, out2.depth)
    c = (int(round(CY)), int(round(CX)))
    assert out.body[c] == near and abs(out.depth[c] - 0.5) < 1e-5
    # a pixel covered only by the far plane (0.075 m right of centre at z 0.6)
    u = int(round(CX + FX * 0.09 / 0.6))
    assert out.body[c[0], u] == far and abs(out.depth[c[0], u] - 0.6) < 1e-5
    assert (out.body == near).sum() > 0 and (out.body == far).sum() > 0
    assert r.body_name(near) == "near"
    # colours follow the ids (uniform textures)
    assert np.all(out.color[out.body == near].max(axis=1) < 60)
    assert np.all(out.color[out.body == far].min(axis=1) > 150)
    # only the listed bodies are drawn
    only_far = r.render({far: poses[far]})
    assert set(np.unique(only_far.body)) == {-1, far}


def test_empty_scene_and_bodies_out_of_view():
    bg = np.random.default_rng(0).integers(0, 255, (H, W, 3), dtype=np.uint8)
    r = Renderer(cam(), background=(10, 20, 30))
    b = r.add_body(box([0.1, 0.1, 0.1]))
    for poses in ({}, {b: pose((0, 0, 0), (0, 0, -0.5))}, {b: pose((0, 0, 0), (3.0, 0, 0.5))}):
        out = r.render(poses)
        assert np.all(out.body == -1) and np.all(np.isinf(out.depth)) and np.all(out.face == -1)
        assert np.all(out.normal == 0) and np.all(out.color == (10, 20, 30))
        assert out.rois == {}
        out = r.render(poses, background=bg)
        assert np.array_equal(out.color, bg)


def test_camera_inside_bounds_straddling_body():
    """A large table plane passing beside the camera (corners on both sides of z = 0)."""
    r = Renderer(cam())
    b = r.add_body(plane(1.0, np.full((4, 4, 3), 90, np.uint8)))
    T = pose((np.pi / 2, 0, 0), (0, 0.15, 0.0))  # horizontal plane 0.15 m below the camera
    out = r.render({b: T})
    assert out.rois[b] == (0, 0, W, H)
    m = out.mask
    assert m[-1].all() and not m[0].any()  # floor fills the bottom rows, not the top
    y = out.points_cam[m][:, 1]
    np.testing.assert_allclose(y, 0.15, atol=1e-5)


def _random_scene(r: Renderer, rng: np.random.Generator):
    ids = [r.add_body(box(rng.uniform(0.02, 0.12, 3), tuple(int(c) for c in rng.integers(0, 255, 3))))
           for _ in range(5)]
    ids.append(r.add_body(sphere(0.04)))
    poses = {i: pose(rng.normal(size=3), [rng.uniform(-0.15, 0.15), rng.uniform(-0.1, 0.1), rng.uniform(0.3, 0.7)])
             for i in ids}
    return poses


@pytest.mark.parametrize("dist", [None, DIST])
def test_culled_render_equals_full_cast(dist, rng):
    r = Renderer(cam(dist))
    poses = _random_scene(r, rng)
    a = r.render(poses)
    b = r.render(poses, cull=False)
    for name in ("color", "depth", "body", "normal", "face", "bary"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    # the culled rois are much smaller than the frame
    assert sum((x1 - x0) * (y1 - y0) for x0, y0, x1, y1 in a.rois.values()) < 0.6 * 6 * W * H


def test_roi_render_equals_full_inside_roi(rng):
    r = Renderer(cam())
    poses = _random_scene(r, rng)
    full = r.render(poses)
    roi = (200, 150, 420, 330)
    part = r.render(poses, roi=roi)
    sl = (slice(roi[1], roi[3]), slice(roi[0], roi[2]))
    for name in ("color", "depth", "body", "normal", "face"):
        assert np.array_equal(getattr(part, name)[sl], getattr(full, name)[sl]), name
    outside = np.ones((H, W), bool)
    outside[sl] = False
    assert np.all(part.body[outside] == -1)


@pytest.mark.parametrize("ssaa", [1, 2])
def test_cropped_render_is_the_full_render_inside_its_roi(rng, ssaa):
    r = Renderer(cam(DIST))
    poses = _random_scene(r, rng)
    bg = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
    full = r.render(poses, background=bg, ssaa=ssaa)
    roi = (190, 140, 431, 333)
    crop = r.render(poses, roi=roi, crop=True, background=bg, ssaa=ssaa)
    sl = (slice(roi[1], roi[3]), slice(roi[0], roi[2]))
    assert crop.origin == (roi[0], roi[1]) and crop.depth.shape == (roi[3] - roi[1], roi[2] - roi[0])
    for name in ("color", "depth", "body", "normal", "face", "bary", "rays"):
        assert np.array_equal(getattr(crop, name), getattr(full, name)[sl]), name
    assert (crop.body >= 0).sum() > 1000  # bodies are in the roi
    # depth only: the same depth and ids, nothing else filled in
    d = r.render(poses, roi=roi, crop=True, depth_only=True)
    assert np.array_equal(d.depth, full.depth[sl]) and np.array_equal(d.body, full.body[sl])
    assert np.all(d.face == -1) and not d.normal.any()
    # a roi reaching out of the frame is clipped; crop without a roi is refused
    edge = r.render(poses, roi=(-20, -10, 100, 90), crop=True)
    assert edge.origin == (0, 0) and edge.depth.shape == (90, 100)
    assert np.array_equal(edge.depth, full.depth[:90, :100])
    with pytest.raises(VtbenchError, match="roi"):
        r.render(poses, crop=True)


def test_ssaa_antialiases_edges_and_keeps_labels():
    half = 0.0731
    r = Renderer(small_cam())
    b = r.add_body(plane(half, np.full((4, 4, 3), 255, np.uint8)))
    T = pose(FACING, (0, 0, 0.5))
    kw = dict(light_dir_cam=np.array([0, 0, -1.0]), ambient=0.0, diffuse=1.0)
    o1 = r.render({b: T}, **kw)
    o4 = r.render({b: T}, ssaa=4, **kw)
    assert np.array_equal(o1.body, o4.body) and np.array_equal(o1.depth, o4.depth)
    area = (2 * half * FX / 2 / 0.5) * (2 * half * FY / 2 / 0.5)  # projected area in px^2
    cover = o4.color[..., 1].astype(float).sum() / 255
    assert abs(cover - area) < 0.002 * area
    edge = (o4.color[..., 1] > 0) & (o4.color[..., 1] < 255)
    assert edge.sum() > 100  # partially covered border pixels got intermediate values


def test_bad_input_raises():
    r = Renderer(cam())
    b = r.add_body(box([0.1, 0.1, 0.1]))
    with pytest.raises(VtbenchError):
        r.render({b + 5: np.eye(4)})
    with pytest.raises(VtbenchError):
        r.render({b: np.eye(3)})
    with pytest.raises(VtbenchError):
        r.render({b: pose()}, background=np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(VtbenchError):
        Renderer(CameraInfo(width=W, height=H, K=np.zeros((3, 3)), dist=np.zeros(5)))


def test_smooth_shading_is_continuous_on_a_sphere():
    r = Renderer(cam())
    b = r.add_body(sphere(0.05, (24, 24)))
    rf = Renderer(cam(), smooth=False)
    bf = rf.add_body(sphere(0.05, (24, 24)))
    T = pose((0, 0, 0), (0, 0, 0.4))
    gs = r.render({b: T}).color[..., 0].astype(float)
    gf = rf.render({bf: T}).color[..., 0].astype(float)
    m = r.render({b: T}).mask
    inner = cv2.erode(m.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    jump = lambda g: np.abs(np.diff(g, axis=1))[inner[:, 1:] & inner[:, :-1]].max()  # noqa: E731
    assert jump(gs) < jump(gf)  # facets show as steps only with flat shading


def test_analytic_planar_path_matches_open3d(rng):
    """Flat few-triangle bodies (tags, tables) are cast in numpy; open3d must agree."""
    tex = rng.integers(0, 255, (32, 32, 3), dtype=np.uint8)
    hexagon = np.array([[np.cos(a), np.sin(a), 0] for a in np.linspace(0, 2 * np.pi, 7)[:-1]]) * 0.05
    v = np.vstack([[0, 0, 0], hexagon])
    f = np.array([[0, i, i % 6 + 1] for i in range(1, 7)], np.int32)
    hexa = TexturedMesh(v, f, rng.uniform(0, 1, (6, 3, 2)).astype(np.float32), tex)
    meshes = [plane(0.04, tex), plane(1.0, tex), hexa, box([0.05, 0.05, 0.05])]
    poses = {0: pose((np.pi + 0.3, 0.2, 0), (0.05, 0, 0.45)),
             1: pose((np.pi / 2 + 0.4, 0, 0), (0, 0.2, 0.7)),
             2: pose((0.1, 2.8, 0.2), (-0.1, -0.05, 0.5)),  # seen from its back
             3: pose((0.3, 0.1, 0), (0.0, -0.1, 0.6))}
    outs = []
    for fast in (True, False):
        r = Renderer(cam(DIST), fast_planar=fast)
        for m in meshes:
            r.add_body(m)
        outs.append(r.render(poses))
    a, b = outs
    assert np.mean(a.body != b.body) < 1e-3
    same = (a.body == b.body) & a.mask
    assert same.sum() > 0.3 * H * W
    np.testing.assert_allclose(a.depth[same], b.depth[same], rtol=1e-5)
    assert np.mean(a.face[same] != b.face[same]) < 1e-3
    np.testing.assert_allclose(a.normal[same], b.normal[same], atol=1e-5)
    assert np.abs(a.color[same].astype(int) - b.color[same]).max() <= 2
    assert (a.body == 2).sum() > 100 and np.all(a.normal[a.body == 2] @ [0, 0, 1] < 0)


def test_ssaa_culled_equals_full_and_shade_off(rng):
    r = Renderer(small_cam(DIST))
    poses = _random_scene(r, rng)
    a = r.render(poses, ssaa=2)
    b = r.render(poses, ssaa=2, cull=False)
    assert np.array_equal(a.color, b.color)
    plain = r.render(poses, shade=False)
    assert np.array_equal(plain.body, a.body) and np.array_equal(plain.depth, a.depth)
    assert np.all(plain.color == 0)


def test_culling_is_conservative_at_distorted_image_corners():
    """Bodies cut by the image border where the distortion is strongest: culling loses nothing."""
    c = cam([-0.35, 0.12, 0.002, -0.001, -0.02])
    r = Renderer(c)
    ids = [r.add_body(sphere(0.03)) for _ in range(4)] + [r.add_body(box([0.04, 0.03, 0.05]))]
    # normalized coordinates of the four image corners, pushed slightly outward
    uv = np.array([[0, 0], [W - 1, 0], [0, H - 1], [W - 1, H - 1]], float)
    xy = undistort_pixels(c, uv) * 1.02
    z = 0.45
    poses = {i: pose((0.2 * i, 0.1, 0.3), (xy[i, 0] * z, xy[i, 1] * z, z)) for i in range(4)}
    bottom = undistort_pixels(c, [[W / 2, H - 1]])[0]
    poses[ids[4]] = pose((0.5, 0.4, 0.1), (bottom[0] * 0.5, bottom[1] * 0.5, 0.5))  # bottom edge
    a, b = r.render(poses), r.render(poses, cull=False)
    for i in ids:
        assert (b.body == i).sum() > 50  # every body is partly in view
        assert a.rois[i] != (0, 0, W, H)
    for name in ("depth", "body", "face", "color"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def test_surface_points_and_uv_follow_face_and_bary():
    r = Renderer(cam())
    b = r.add_body(plane(0.1, np.full((4, 4, 3), 100, np.uint8)))
    s = r.add_body(sphere(0.05, (32, 32)))
    T = pose((0.4, -0.3, 0.2), (0.03, 0.01, 0.45))
    out = r.render({s: T, b: pose(FACING, (0, 0, 0.6))})
    p = r.surface_points(out, s)
    m = out.body == s
    assert np.all(np.isnan(p[~m]))
    pc = p[m] @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(pc, out.points_cam[m], atol=2e-5)
    # the plane's UVs are an affine function of the body point: u = (x + 0.1) / 0.2
    uv = r.surface_uv(out, b)
    mb = out.body == b
    pb = r.surface_points(out, b)[mb]
    np.testing.assert_allclose(uv[mb], (pb[:, :2] + 0.1) / 0.2, atol=1e-5)


def test_mipmap_averages_minified_texture_instead_of_aliasing():
    yy, xx = np.mgrid[0:256, 0:256]
    checker = (((yy + xx) % 2) * 255).astype(np.uint8)  # 1-texel checker, mean 127.5
    tex = np.dstack([checker] * 3)
    kw = dict(light_dir_cam=np.array([0, 0, -1.0]), ambient=0.0, diffuse=1.0)
    T = pose(FACING + np.array([0.0, 0.3, 0.0]), (0.01, 0.0, 0.5))  # ~50 px wide: ~5 texels/px
    vals = {}
    for mip in (True, False):
        r = Renderer(cam(), mipmap=mip)
        b = r.add_body(plane(0.02, tex))
        out = r.render({b: T}, **kw)
        inner = cv2.erode(out.mask.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
        vals[mip] = out.color[inner][:, 0].astype(float)
    assert abs(vals[True].mean() - 127.5) < 6 and vals[True].std() < 12
    assert vals[False].std() > 40  # point-sampling a minified checker aliases
