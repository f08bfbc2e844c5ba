"""The camera stream of the synthetic rig: scene assets, frame rendering, image realism.

The scene: a textured table (with optional background clutter) that never moves, and the
moving bodies: the textured object, an AprilTag on its top surface, the hand's links and palm,
and an AprilTag on the hand's top surface. The static part is rendered once (colour and depth);
each frame raycasts only the moving bodies (:class:`vtbench.render.raycast.Renderer`,
Lambertian shading from the surface normal) and composites them with the static part by depth.

Realism knobs (``CameraCfg``, ``AppearanceCfg``): the object's texture in the scene differs
from its model (gain, colour shift, blur, JPEG-like compression), sensor noise (read noise plus
shot noise), optional motion blur (the average of renders across the exposure).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vtbench.io.trial import CameraInfo, encode_png
from vtbench.render.mesh import TexturedMesh
from vtbench.render.raycast import Renderer, RenderOutput
from vtbench.sim.scenario import AppearanceCfg, CameraCfg, SceneCfg

Array = NDArray[np.float64]


# --------------------------------------------------------------------------------------------
# assets
# --------------------------------------------------------------------------------------------


def table_texture(rng: np.random.Generator, px: int) -> NDArray[np.uint8]:
    """A wood-like table top: low-frequency stain, grain streaks and fine noise (BGR)."""
    import cv2

    px = int(max(64, px))
    base = np.array([95.0, 125.0, 165.0])[None, None, :] * rng.uniform(0.85, 1.1)
    low = cv2.resize(rng.normal(0, 1, (8, 8)), (px, px), interpolation=cv2.INTER_CUBIC)
    rows = np.cumsum(rng.normal(0, 1, px))
    rows = (rows - rows.mean()) / (rows.std() + 1e-9)
    grain = np.sin(np.linspace(0, 60 * np.pi, px)[:, None] + 0.6 * rows[:, None]
                   + cv2.resize(rng.normal(0, 2, (16, 4)), (px, px), interpolation=cv2.INTER_CUBIC))
    fine = cv2.GaussianBlur(rng.normal(0, 1, (px, px)), (0, 0), 1.2)
    v = 1.0 + 0.10 * low + 0.07 * grain + 0.08 * fine
    return np.clip(base * v[..., None], 0, 255).astype(np.uint8)


def clutter_texture(rng: np.random.Generator, px: int = 128) -> NDArray[np.uint8]:
    """A colourful blotchy texture for background boxes (BGR)."""
    import cv2

    base = rng.uniform(40, 200, size=3)
    c = base[None, None, :] * rng.uniform(0.75, 1.25, size=(6, 6, 1))
    img = cv2.resize(c, (px, px), interpolation=cv2.INTER_CUBIC)
    # a few printed stripes, and paper grain
    stripes = (np.sin(np.linspace(0, rng.uniform(4, 14) * np.pi, px)) > 0.6)[:, None]
    img = np.where(stripes[..., None], img * 0.55, img)
    img += cv2.GaussianBlur(rng.normal(0, 10, (px, px, 3)), (0, 0), 1.0)
    return np.clip(img, 0, 255).astype(np.uint8)


def degrade_texture(tex: NDArray[np.uint8], cfg: AppearanceCfg) -> NDArray[np.uint8]:
    """The object's texture as the camera sees the real print: gain, colour shift, blur and
    JPEG compression applied to the model's texture. (H, W, 3) -> (H, W, 3) uint8."""
    import cv2

    img = tex.astype(np.float32) * float(cfg.texture_gain) + np.asarray(cfg.texture_color_shift, np.float32)
    img = np.clip(img, 0, 255).astype(np.uint8)
    if cfg.texture_blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), float(cfg.texture_blur_px))
    if cfg.texture_jpeg_quality < 100:
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(cfg.texture_jpeg_quality)])
        dec = cv2.imdecode(buf, cv2.IMREAD_COLOR) if ok else None
        if dec is not None:
            img = dec
    return np.ascontiguousarray(img)


def patterned(mesh: TexturedMesh, rng: np.random.Generator, px: int = 192) -> TexturedMesh:
    """``mesh`` with its texture replaced by a high-contrast random pattern at ``px`` pixels
    (the same UVs): printed finger links whose motion produces strong optical flow."""
    import cv2

    h, w = mesh.texture.shape[:2]
    scale = max(1, px // max(h, 1))
    big = cv2.resize(mesh.texture, (w * scale, h * scale), interpolation=cv2.INTER_NEAREST).astype(np.float32)
    blobs = cv2.resize(rng.uniform(0, 1, (h * scale // 4 + 1, w * scale // 4 + 1)),
                       (w * scale, h * scale), interpolation=cv2.INTER_NEAREST)
    pat = np.where(blobs[..., None] > 0.5, 235.0, 25.0) * np.array([1.0, 0.9, 0.8])
    out = np.clip(0.25 * big + 0.75 * pat, 0, 255).astype(np.uint8)
    return TexturedMesh(mesh.vertices, mesh.faces, mesh.uv, out)


def true_camera(cfg: CameraCfg) -> CameraInfo:
    K = np.array([[cfg.fx, 0.0, cfg.cx], [0.0, cfg.fy, cfg.cy], [0.0, 0.0, 1.0]])
    return CameraInfo(width=cfg.width, height=cfg.height, K=K, dist=np.array(cfg.dist, float), fps=cfg.fps)


def recorded_camera(cam: CameraInfo, cfg: CameraCfg, rng: np.random.Generator) -> CameraInfo:
    """The intrinsics the recording claims: the true ones with a calibration error
    (relative focal error and principal-point offset drawn from ``rng``). The focal error
    scales both focal lengths (plus a tenth of it on fy alone): a camera whose pixels are not
    square (fx != fy) keeps its aspect ratio in the recorded calibration."""
    K = np.array(cam.K, dtype=float)
    scale = 1.0 + rng.normal(0.0, cfg.calib_focal_error)
    K[0, 0] *= scale
    K[1, 1] = K[1, 1] * scale * (1.0 + rng.normal(0.0, 0.1 * cfg.calib_focal_error))
    K[0, 2] += rng.normal(0.0, cfg.calib_center_error_px)
    K[1, 2] += rng.normal(0.0, cfg.calib_center_error_px)
    return CameraInfo(width=cam.width, height=cam.height, K=K, dist=np.array(cam.dist, float), fps=cam.fps)


# --------------------------------------------------------------------------------------------
# frame rendering
# --------------------------------------------------------------------------------------------


@dataclass
class SceneAssets:
    """Everything a frame renderer needs (picklable, sent once to each worker process).

    ``bodies``: moving bodies (name, mesh in body frame); ``static``: (mesh, T_cam_body) pairs
    rendered once; ``light_cam`` (3,) toward the light in the camera frame.
    """

    camera: CameraInfo
    bodies: list[tuple[str, TexturedMesh]]
    static: list[tuple[str, TexturedMesh, Array]]
    light_cam: Array
    ambient: float
    diffuse: float
    background: tuple[int, int, int]
    noise_sigma: float
    shot_noise: float
    ssaa: int = 1
    noise_seed: int = 0
    specular: float = 0.0  # Blinn-Phong highlight strength on the bodies in ``glossy``
    shininess: float = 40.0
    glossy: tuple[str, ...] = ()


class FrameRenderer:
    """Renders frames of one scene: ``render(poses_list, noise_seed) -> (H, W, 3) uint8``.

    ``poses_list`` is a list (one per motion-blur sub-sample, usually one) of
    ``{body name: T_cam_body}``; bodies left out are not drawn.
    """

    def __init__(self, assets: SceneAssets, nthreads: int = 1) -> None:
        self.assets = assets
        self.r = Renderer(assets.camera, background=assets.background, nthreads=nthreads)
        self.ids: dict[str, int] = {}
        for name, mesh in assets.bodies:
            self.ids[name] = self.r.add_body(mesh, name)
        # the static scene, once
        st = Renderer(assets.camera, background=assets.background, nthreads=nthreads)
        poses = {}
        for name, mesh, T in assets.static:
            poses[st.add_body(mesh, name)] = T
        out = st.render(poses, light_dir_cam=assets.light_cam, ambient=assets.ambient,
                        diffuse=assets.diffuse, ssaa=assets.ssaa)
        self.static_color = out.color
        self.static_depth = out.depth
        self.last: RenderOutput | None = None  # the last RenderOutput (of the last blur sub-sample)
        # a bank of standard normal noise (two frames' worth), drawn once: each frame takes a
        # window at a random offset, so frames get independent-looking noise at little cost
        H, W = assets.camera.height, assets.camera.width
        self._bank = np.random.default_rng(assets.noise_seed).standard_normal(2 * H * W * 3, dtype=np.float32)

    def render_clean(self, poses: dict[str, Array]) -> NDArray[np.uint8]:
        """Noise-free frame for one set of poses (also keeps :attr:`last`)."""
        a = self.assets
        jobs = {self.ids[n]: T for n, T in poses.items() if n in self.ids}
        out = self.r.render(jobs, light_dir_cam=a.light_cam, ambient=a.ambient, diffuse=a.diffuse,
                            background=self.static_color, ssaa=a.ssaa)
        img = out.color
        # a moving body behind static clutter (or below the table top) is hidden by it
        for x0, y0, x1, y1 in out.rois.values():
            sl = (slice(y0, y1), slice(x0, x1))
            behind = (out.body[sl] >= 0) & (out.depth[sl] > self.static_depth[sl])
            if behind.any():
                img[sl][behind] = self.static_color[sl][behind]
                out.body[sl][behind] = -1
                out.depth[sl][behind] = self.static_depth[sl][behind]
        if a.specular > 0:
            for name in a.glossy:
                bid = self.ids.get(name)
                if bid is not None and bid in out.rois:
                    specular_highlight(img, out, bid, a.light_cam, a.specular, a.shininess)
        self.last = out
        return img

    def render(self, poses_list: list[dict[str, Array]], noise_seed: int, gain: float = 1.0) -> NDArray[np.uint8]:
        """The noisy frame; ``gain`` scales the light of the whole frame (a changing light)."""
        if len(poses_list) == 1:
            img = self.render_clean(poses_list[0])
        else:
            acc = np.zeros(0, np.float32)
            for k, poses in enumerate(poses_list):
                sub = self.render_clean(poses).astype(np.float32)
                acc = sub if k == 0 else acc + sub
            img = acc / len(poses_list)  # type: ignore[assignment]  # float until quantised below
        if gain != 1.0:
            img = np.clip(np.asarray(img, np.float32) * np.float32(gain), 0, 255)
        rng = np.random.default_rng(noise_seed)
        n = img.size
        off = int(rng.integers(0, len(self._bank) - n + 1))
        return add_noise(img, self.assets.noise_sigma, self.assets.shot_noise, rng,
                         normal=self._bank[off : off + n].reshape(img.shape))


def specular_highlight(img: NDArray[np.uint8], out: RenderOutput, body: int, light_cam: Array,
                       strength: float, shininess: float) -> None:
    """Add a Blinn-Phong highlight ``255 * strength * max(0, n . h)^shininess`` (white light) to
    the pixels of ``body`` in ``img`` (H, W, 3), in place; ``h`` halves the light direction
    ``light_cam`` (3,) and the direction to the camera of each pixel."""
    x0, y0, x1, y1 = out.rois[body]
    sl = (slice(y0, y1), slice(x0, x1))
    mask = out.body[sl] == body
    if not mask.any():
        return
    n = out.normal[sl][mask].astype(np.float64)  # (M, 3), toward the camera
    v = -out.rays[sl][mask].astype(np.float64)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    lgt = np.asarray(light_cam, float) / np.linalg.norm(light_cam)
    h = v + lgt
    h /= np.maximum(np.linalg.norm(h, axis=1, keepdims=True), 1e-12)
    spec = 255.0 * strength * np.maximum((n * h).sum(axis=1), 0.0) ** shininess
    region = img[sl]
    region[mask] = np.clip(region[mask].astype(np.float64) + spec[:, None], 0, 255).astype(np.uint8)


def light_gains(frame_t: Array, change: float, rng: np.random.Generator) -> Array:
    """(F,) light gain per frame: ``1 + change * sin(2 pi t / T + phase)`` over the trial's
    length T (one slow swing, e.g. daylight through a window or an operator's shadow)."""
    t = np.asarray(frame_t, float)
    if change <= 0 or len(t) == 0:
        return np.ones(len(t))
    span = max(float(t[-1] - t[0]), 1e-9)
    return 1.0 + change * np.sin(2.0 * np.pi * (t - t[0]) / span + rng.uniform(0, 2 * np.pi))


def add_noise(img: NDArray, sigma: float, shot: float, rng: np.random.Generator,
              normal: NDArray[np.float32] | None = None) -> NDArray[np.uint8]:
    """Read noise ``sigma`` (grey levels) plus shot noise of variance ``shot * I``:
    (H, W, 3) -> (H, W, 3) uint8. ``normal``: standard normal samples of the image's shape to
    use (default: drawn from ``rng``)."""
    if img.dtype != np.uint8:
        img = np.clip(np.asarray(img, dtype=np.float32) + 0.5, 0, 255).astype(np.uint8)
    if not (sigma > 0 or shot > 0):
        return img
    lut = np.sqrt(sigma**2 + shot * np.arange(256, dtype=np.float32)).astype(np.float32)
    std = lut[img]
    noisy = img.astype(np.float32) + 0.5
    if normal is None:
        normal = rng.standard_normal(img.shape, dtype=np.float32)
    noisy += std * normal
    np.clip(noisy, 0, 255, out=noisy)
    return noisy.astype(np.uint8)


# worker-process state for multiprocessing (one renderer per process)
_WORKER: FrameRenderer | None = None


def _worker_init(assets: SceneAssets) -> None:
    global _WORKER
    _WORKER = FrameRenderer(assets, nthreads=1)


def _worker_render(job: tuple[int, list[dict[str, Array]], int, float]) -> tuple[int, bytes]:
    """Render frame ``i`` and encode it as PNG in the worker (encoding is a third of the cost)."""
    i, poses_list, seed, gain = job
    assert _WORKER is not None
    return i, encode_png(_WORKER.render(poses_list, seed, gain))


def light_in_camera(scene: SceneCfg, T_world_cam: Array) -> Array:
    """The world light direction (toward the light) in the camera frame."""
    light = np.asarray(scene.light_dir, dtype=float)
    light = light / np.linalg.norm(light)
    return T_world_cam[:3, :3].T @ light
