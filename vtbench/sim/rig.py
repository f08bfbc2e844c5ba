"""The synthetic rig: one scenario + object + seed -> a trial folder and its truth.

:func:`plan_trial` computes everything but the images (world layout, hand path, grasp physics,
hand stream, truth); :func:`generate_trial` renders the frames and writes the folder with
:class:`vtbench.io.trial.TrialWriter` in time order, exactly as a recording would, then the
truth files ``truth/frames.csv``, ``truth/hand.csv`` and ``truth/camera.json``, and marks it
complete. Ctrl-C closes it with the frames written so far and their truth, marked
``extra.ended_by: "interrupt"`` (:class:`SimInterrupted`, docs/sim.md); an error (or a kill)
leaves it unclosed (``status: recording``), which ``vtbench record --repair`` closes with the
truth of its frames, re-planned (:mod:`vtbench.sim.recover`).

World frame: z up, table top z = 0. Every random choice comes from a named sub-stream of the
trial seed (:data:`SEED_STREAMS`, child ``k`` of ``SeedSequence(seed)``): tremor, calibration
error, sensor offsets/noise, image noise, settling, clutter, clocks, appearance, the per-frame
render seeds and the camera noise seed.
"""

from __future__ import annotations

import math
import os
import shutil
import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from vtbench import pose
from vtbench.errors import VtbenchError
from vtbench.hand.reflex import LINKS, HandGeometry, HandState, ReflexHand
from vtbench.io import atomic
from vtbench.io.trial import (
    TRUTH_CAMERA_FILE,
    TRUTH_FRAME_COLUMNS,
    TRUTH_FRAMES_FILE,
    TRUTH_HAND_COLUMNS,
    TRUTH_HAND_FILE,
    CameraInfo,
    HandInfo,
    ObjectRef,
    TagSpec,
    TrialMeta,
    TrialWriter,
    encode_png,
)
from vtbench.objects import get_object
from vtbench.objects.model import ObjectModel
from vtbench.render.mesh import TexturedMesh, box_mesh
from vtbench.render.tags import tag_mesh
from vtbench.sim import sensors as sens
from vtbench.sim.camera import (
    FrameRenderer,
    SceneAssets,
    _worker_init,
    _worker_render,
    clutter_texture,
    degrade_texture,
    light_gains,
    light_in_camera,
    patterned,
    recorded_camera,
    table_texture,
    true_camera,
)
from vtbench.sim.grasp import PAD_LINKS, GraspSolver, ObjectSDF, pad_samples
from vtbench.sim.motion import HandPath, Segment, Tremor, camera_look_at, look_rotation, min_jerk
from vtbench.sim.scenario import Scenario
from vtbench.tactile.sdf import o3d_tensor, raycasting_scene
from vtbench.workers import init_worker

Array = NDArray[np.float64]
Progress = Callable[[int, int], None]  # (done, total) frames

# the trial seed's sub-streams, in spawn order (an index never changes: same seed, same trial)
SEED_STREAMS = ("tremor", "calib", "sensors", "image", "settle", "clutter", "clock", "appearance",
                "frame_render", "camera_noise", "light", "realism", "hand_build", "camera_clock")
_GENERATORS = SEED_STREAMS[:8]  # the streams drawn from as numpy Generators
TAG_LIFT_M = 0.0004  # tag face this far outside the surface it is stuck on
RIG_FPS = 30.0  # the rig's camera rate: the physics steps at its frames at any camera.fps (_clocks)


def seed_stream(seed: int, name: str) -> np.random.SeedSequence:
    """The sub-stream ``name`` of the trial seed: ``SeedSequence(seed).spawn(...)[k]``, by name."""
    return np.random.SeedSequence(int(seed), spawn_key=(SEED_STREAMS.index(name),))


def mounting_error(rng: np.random.Generator, shift_m: float, rot_deg: float) -> Array:
    """``T_tag_tag'``: a tag glued by hand, shifted in its own plane (x, y; 1 sigma ``shift_m``)
    and turned about its normal (z; 1 sigma ``rot_deg``). Identity when both are 0."""
    if shift_m <= 0 and rot_deg <= 0:
        return np.eye(4)
    dx, dy = rng.normal(0.0, shift_m, 2) if shift_m > 0 else (0.0, 0.0)
    a = np.radians(rng.normal(0.0, rot_deg)) if rot_deg > 0 else 0.0
    return pose.make(Rotation.from_euler("z", a).as_matrix(), [dx, dy, 0.0])


def _rngs(seed: int) -> dict[str, np.random.Generator]:
    return {n: np.random.default_rng(seed_stream(seed, n)) for n in _GENERATORS}


@dataclass
class TrialPlan:
    """Everything about a synthetic trial except its images. Shapes: F frames, N hand samples."""

    scenario: Scenario
    seed: int
    object_name: str
    object_model: Any  # ObjectModel
    camera_true: CameraInfo
    camera_recorded: CameraInfo
    T_world_cam: Array  # (4, 4)
    T_world_object0: Array  # (4, 4) resting pose before the grasp
    tags: list[TagSpec]
    frame_t: Array  # (F,) s
    frame_t_ns: NDArray[np.int64]
    frame_T_world_wrist: Array  # (F, 4, 4)
    frame_T_world_object: Array  # (F, 4, 4)
    frame_joints: Array  # (F, 7) preshape, proximal (3), distal (3) (true)
    hand_t: Array  # (N,) s
    hand_t_ns: NDArray[np.int64]
    hand_T_wrist_object: Array  # (N, 4, 4)
    hand_preshape: Array  # (N,)
    hand_proximal: Array  # (N, 3) measured (quantised)
    hand_distal: Array  # (N, 3) driver's distal_approx
    hand_true_proximal: Array  # (N, 3)
    hand_true_distal: Array  # (N, 3)
    pressure: Array  # (N, 38) reported
    contact: NDArray[np.bool_]  # (N, 38) reported flags
    pressure_true: Array  # (N, 38)
    contact_true: NDArray[np.bool_]  # (N, 38)
    events: list[tuple[int, str]]
    info: dict[str, Any] = field(default_factory=dict)
    T_wrist_hand_tag_true: Array | None = None  # (4, 4) the hand tag as glued (meta.json: as declared)
    hand_geometry: HandGeometry = field(default_factory=HandGeometry)  # the hand as built (estimators: nominal)
    # for motion blur: dense physics timeline
    phys_t: Array | None = None
    phys_joints: Array | None = None  # (P, 7)
    path: HandPath | None = None
    object_path: Callable[[Array], Array] | None = None

    @property
    def T_cam_world(self) -> Array:
        return pose.invert(self.T_world_cam)

    def truth_frames(self) -> tuple[Array, Array, Array]:
        """T_cam_wrist, T_cam_object, T_wrist_object at every frame, (F, 4, 4) each."""
        Tcw = self.T_cam_world
        T_cam_wrist = Tcw[None] @ self.frame_T_world_wrist
        T_cam_object = Tcw[None] @ self.frame_T_world_object
        T_wrist_object = pose.invert(self.frame_T_world_wrist) @ self.frame_T_world_object
        return T_cam_wrist, T_cam_object, T_wrist_object


# --------------------------------------------------------------------------------------------
# geometry helpers
# --------------------------------------------------------------------------------------------


def _raycast(trimesh_obj, origins: Array, dirs: Array) -> Array:
    """Distance along each ray (N,) to the first hit on the mesh (inf where none), open3d."""
    scene = raycasting_scene(trimesh_obj.vertices, trimesh_obj.faces, nthreads=1)
    rays = np.concatenate([origins, dirs], axis=1).astype(np.float32)
    return scene.cast_rays(o3d_tensor(rays))["t_hit"].numpy().astype(float)


def resting_pose(vertices: Array, xy: Array, rpy_deg: Array) -> Array:
    """``T_world_object`` of an object resting on the table z = 0 with orientation ``rpy_deg``
    (extrinsic x-y-z, degrees) and its bounding-box centre above ``xy``."""
    R = Rotation.from_euler("xyz", rpy_deg, degrees=True).as_matrix()
    v = vertices @ R.T
    c = 0.5 * (v.min(axis=0) + v.max(axis=0))
    t = np.array([xy[0] - c[0], xy[1] - c[1], -v[:, 2].min()])
    return pose.make(R, t)


TAG_BORDER_CELLS = 10  # tag36h11 printed square incl. the white border is size * 10 / 8
TAG_MAX_TILT_DEG = 25.0  # a surface turning more than this under the tag is an edge or a rim
TAG_GRID_M = 0.001  # ray spacing of the flat-region search


def tag_outline_m(size_m: float) -> float:
    """Side of the printed square of a tag of ``size_m`` (black square), white border included."""
    return size_m * TAG_BORDER_CELLS / (TAG_BORDER_CELLS - 2)


def _flat_windows(trimesh_obj, d: Array, a: Array, side_m: float) -> tuple[Array, Array, Array, float, Array]:
    """Flat-region search on the face of the object seen along ``-d`` (object frame, unit):
    rays on a ``TAG_GRID_M`` grid spanned by ``a`` and ``d x a``. A grid point is flat when its
    ray hits the mesh, the surface normal there is within ``TAG_MAX_TILT_DEG`` of ``d`` and the
    height map's slope too (a step's wall is never hit from above). Returns the surface points
    (n, m, 3), the validity (n, m) of a ``side_m`` square window centred at each grid point
    (every grid point under it flat, heights within 10 % of the side), the clearance (n, m) (m)
    of each point from the nearest non-flat one, the side of the largest flat square anywhere on
    the face (m) and the height map (n, m) (m along ``d``, NaN where the ray missed)."""
    from scipy import ndimage

    b = np.cross(d, a)
    V = np.asarray(trimesh_obj.vertices, float)
    pa, pb, pd = V @ a, V @ b, V @ d
    h = min(TAG_GRID_M, side_m / 20)
    ca, cb = 0.5 * (pa.min() + pa.max()), 0.5 * (pb.min() + pb.max())  # a grid point at the centre
    ua = ca + h * np.arange(-np.ceil((ca - pa.min()) / h) - 2, np.ceil((pa.max() - ca) / h) + 3)
    ub = cb + h * np.arange(-np.ceil((cb - pb.min()) / h) - 2, np.ceil((pb.max() - cb) / h) + 3)
    A, B = np.meshgrid(ua, ub, indexing="ij")
    top = pd.max() + 0.05
    origins = A[..., None] * a + B[..., None] * b + top * d
    scene = raycasting_scene(V, trimesh_obj.faces, nthreads=1)
    rays = np.concatenate([origins.reshape(-1, 3), np.broadcast_to(-d, (origins.size // 3, 3))], axis=1)
    ans = scene.cast_rays(o3d_tensor(rays.astype(np.float32)))
    t = ans["t_hit"].numpy().astype(float).reshape(A.shape)
    n = ans["primitive_normals"].numpy().astype(float).reshape(*A.shape, 3)
    hit = np.isfinite(t)
    S = np.where(hit, top - t, np.nan)  # height along d
    cos_n = np.abs(n @ d)  # winding-independent
    gy, gx = np.gradient(np.where(hit, S, -1.0), h)
    slope = np.hypot(gx, gy)
    tilt = np.tan(np.radians(TAG_MAX_TILT_DEG))
    flat = hit & (cos_n >= np.cos(np.radians(TAG_MAX_TILT_DEG))) & (slope <= tilt)
    k = int(np.ceil(side_m / h)) | 1
    rng_h = ndimage.maximum_filter(np.where(flat, S, -np.inf), k) - ndimage.minimum_filter(np.where(flat, S, np.inf), k)
    valid = ndimage.minimum_filter(flat.astype(np.uint8), k, mode="constant", cval=0).astype(bool)
    valid &= rng_h <= 0.1 * side_m
    clearance = ndimage.distance_transform_cdt(flat, metric="chessboard").astype(float) * h
    largest = 2.0 * float(clearance.max())
    P = origins - (np.where(hit, t, 0.0))[..., None] * d
    return P, valid, clearance, largest, S


def object_top_tag(trimesh_obj, T_world_object: Array, size_m: float,
                   cam_world: Array | None = None) -> Array:
    """``T_object_tag`` for the object tag where a person would glue it: on the largest flat
    region of a face the camera sees, never across a rim or an edge (``_flat_windows``). The
    top face (up when the object rests at ``T_world_object``) is used when it holds the tag's
    printed square (white border included), else the camera-facing side with the most room. The
    tag centre is the face's centre if it has (nearly) the most clearance from non-flat
    surface, else the middle of the region of valid centres holding the point of most
    clearance (that point itself if the middle is not valid); tag z points into the object, tag x along the object axis most perpendicular to
    it; the tag sits ``TAG_LIFT_M`` above the highest surface point under it. ``cam_world``
    (3,): camera position (world) deciding which faces it sees (default: any face but the
    bottom). Raises VtbenchError when no visible face is flat enough."""
    from scipy import ndimage

    R = T_world_object[:3, :3]
    c_obj = 0.5 * np.sum(np.asarray(trimesh_obj.bounds), axis=0)
    up = R.T @ np.array([0.0, 0.0, 1.0])
    cands = [up] + [s * e for e in np.eye(3) for s in (1.0, -1.0)]
    to_cam = None
    if cam_world is not None:
        to_cam = R.T @ (np.asarray(cam_world, float) - pose.apply(T_world_object, c_obj[None])[0])
        to_cam /= np.linalg.norm(to_cam)
    seen: list[Any] = []
    for d in cands:
        if to_cam is not None and float(d @ to_cam) < 0.1:
            continue  # the camera does not see this face (or only edge-on)
        if float((R @ d)[2]) < -0.5:
            continue  # faces the table
        if any(float(d @ e) > 0.999 for e in seen):
            continue
        seen.append(d)
    side = tag_outline_m(size_m)
    best = None
    largest = []
    for i, d in enumerate(seen):
        axes = np.eye(3)
        a = axes[int(np.argmin(np.abs(axes @ d)))]
        a = a - d * np.dot(a, d)
        a /= np.linalg.norm(a)
        P, valid, clear, big, S = _flat_windows(trimesh_obj, d, a, side)
        largest.append(big)
        if not valid.any():
            continue
        score = np.where(valid, clear, -1.0)
        ij = tuple(int(x) for x in np.unravel_index(int(np.argmax(score)), score.shape))
        mid = tuple(int(x) // 2 for x in score.shape)  # the grid point at the face's centre
        if score[mid] >= score[ij] - 2 * TAG_GRID_M:
            ij = mid  # the centre of the face, as a person would glue it, when it has the room
        lab, _ = ndimage.label(valid)
        cen = np.rint(np.argwhere(lab == lab[ij]).mean(axis=0)).astype(int)  # middle of its region
        if valid[tuple(cen)] and ij != mid:
            ij = tuple(int(x) for x in cen)
        cand = (float(score[ij]), d, a, P[ij], S, ij)
        if i == 0 and seen[0] is cands[0]:
            best = cand
            break  # the top holds it
        if best is None or cand[0] > best[0]:
            best = cand
    if best is None:
        raise VtbenchError(
            f"no face of the object that the camera sees is flat enough for the {size_m * 100:.1f} cm object tag "
            f"(printed square {tag_outline_m(size_m) * 100:.1f} cm); the largest flat square is "
            f"{max(largest, default=0.0) * 100:.1f} cm (without rims or edges): use a smaller tags.object_size_m")
    _, d, a, p, S, (i, j) = best
    k = int(np.ceil(side / min(TAG_GRID_M, side / 20))) // 2
    win = S[max(0, i - k): i + k + 1, max(0, j - k): j + k + 1]
    p = p + (float(np.nanmax(win)) - float(p @ d)) * d  # above the highest point under the tag
    z = -d
    y = np.cross(z, a)
    return pose.make(np.stack([a, y, z], axis=1), p - TAG_LIFT_M * z)


def hand_top_tag(hand, T_world_wrist: Array, surface: str, size_m: float) -> tuple[Array, str]:
    """``T_wrist_tag`` for the hand tag on mount surface ``surface`` (or, if empty, the face
    whose outward normal points most upward at the grasp pose)."""
    surfs = hand.mount_surfaces()
    if surface:
        if surface not in surfs:
            raise VtbenchError(f"tags.hand_surface {surface!r} is not a hand mount surface; choose from {sorted(surfs)}")
        name = surface
    else:
        def upness(item):
            T = item[1][0]
            out = -(T_world_wrist[:3, :3] @ T[:3, 2])  # outward normal in the world
            return out[2]
        name = max(surfs.items(), key=upness)[0]
    T_ws, (w, h) = surfs[name]
    if tag_outline_m(size_m) > min(w, h) + 1e-9:
        raise VtbenchError(f"hand tag of {size_m} m does not fit on surface {name!r} ({w:.3f} x {h:.3f} m);"
                           " use a smaller tags.hand_size_m")
    return T_ws @ pose.make(np.eye(3), [0.0, 0.0, -TAG_LIFT_M]), name


# --------------------------------------------------------------------------------------------
# planning
# --------------------------------------------------------------------------------------------


@dataclass
class HeldObject:
    """The physics state of the object: resting at ``T_world_rest`` until the grasp holds it
    (``attach``), then carried by the wrist with its settling, until it is let go
    (``let_go``: a fall or a pull-out path ``release(t) -> T_world_object``)."""

    T_world_rest: Array  # (4, 4)
    t_settle_from: float  # settling runs from the lift start (the scenario's attach time)
    settle_fraction: Callable[[float], float]
    settle: Callable[[float], Array]
    attached: bool | None = None  # None: not decided yet; False: the grasp never held it
    t_attach: float | None = None
    T_wrist_object_attach: Array | None = None  # (4, 4)
    t_release: float | None = None
    release: Callable[[float], Array] | None = None

    def attach(self, t: float, T_wrist_object: Array) -> None:
        self.attached, self.t_attach, self.T_wrist_object_attach = True, t, T_wrist_object

    def let_go(self, t: float, path: Callable[[float], Array]) -> None:
        self.t_release, self.release = t, path

    def world(self, t: float, T_world_wrist: Array) -> Array:
        """``T_world_object`` at time ``t`` (once the physics loop has run up to it)."""
        if not self.attached or self.t_attach is None or self.T_wrist_object_attach is None or t < self.t_attach:
            return self.T_world_rest
        if self.release is not None and self.t_release is not None and t >= self.t_release:
            return self.release(t)
        return T_world_wrist @ self.settle(self.settle_fraction(t - self.t_settle_from)) @ self.T_wrist_object_attach


def plan_trial(scenario: Scenario, obj, seed: int, object_name: str | None = None) -> TrialPlan:
    """Compute the trial (everything but the images). ``obj`` is an ``ObjectModel``."""
    import dataclasses

    ts = scenario.timing.time_scale
    # time_scale compresses the whole trial: the grasp's speeds scale with it
    g = scenario.grasp
    sc = dataclasses.replace(scenario, grasp=dataclasses.replace(
        g, close_velocity=g.close_velocity / ts, open_velocity=g.open_velocity / ts,
        squeeze_rate_m_s=g.squeeze_rate_m_s / ts, settle_tau_s=g.settle_tau_s * ts))
    rng = _rngs(seed)
    # the hand as built: link lengths and pad rubber within their tolerances (docs/sim.md); its
    # own stream, drawn only when a tolerance is set, so clean trials keep their numbers
    geometry = HandGeometry.draw(np.random.default_rng(seed_stream(seed, "hand_build")),
                                 sc.hand.link_length_tol_m, sc.hand.pad_thickness_tol_m)
    hand = ReflexHand(geometry)
    tm = obj.trimesh()
    sdf = ObjectSDF(obj.trimesh())  # its exact-distance grid fills lazily where the contacts search
    verts = np.asarray(tm.vertices, dtype=float)

    # ---- world layout
    T_wo0 = resting_pose(verts, np.asarray(sc.scene.object_xy), np.asarray(sc.scene.object_rpy_deg))
    vw = pose.apply(T_wo0, verts)
    centre = 0.5 * (vw.min(axis=0) + vw.max(axis=0))
    T_world_cam = camera_look_at(sc.camera.eye, sc.camera.target)
    cam_true = true_camera(sc.camera)
    cam_rec = recorded_camera(cam_true, sc.camera, rng["calib"])

    # ---- grasp pose of the wrist
    az = math.radians(sc.hand.approach_azimuth_deg)
    came_from = np.array([math.cos(az), math.sin(az), 0.0])
    forward = -came_from
    roll = Rotation.from_rotvec(forward * math.radians(sc.hand.roll_deg))
    R_grasp = look_rotation(forward, roll.apply([0.0, 0.0, 1.0]))
    links0 = hand.link_poses(_state(sc.hand.preshape, np.zeros(3), np.zeros(3)))
    palm_z = float(links0["palm"][2, 3])
    if sc.hand.center_x_auto:  # midway between the thumb's and the fingers' proximal axles
        fingers_x = 0.5 * (links0["f1_proximal"][0, 3] + links0["f2_proximal"][0, 3])
        cx = float(0.5 * (fingers_x + links0["f3_proximal"][0, 3]))
    else:
        cx = float(sc.hand.center_x_m)
    h = centre[2] if sc.hand.grasp_height_m < 0 else float(sc.hand.grasp_height_m)
    q = np.array([centre[0], centre[1], h])
    xw, yw, zw = R_grasp[:, 0], R_grasp[:, 1], R_grasp[:, 2]
    L = float(np.linalg.norm(vw.max(axis=0) - vw.min(axis=0))) + 0.3
    offs = [(dx, dy) for dx in (-0.015, 0.0, 0.015) for dy in (-0.02, 0.0, 0.02)]
    origins = np.array([q - L * zw + dx * xw + dy * yw for dx, dy in offs])
    dist = _raycast(tm, pose.apply(pose.invert(T_wo0), origins),
                    np.repeat((T_wo0[:3, :3].T @ zw)[None], len(offs), axis=0))
    if not np.any(np.isfinite(dist)):
        raise VtbenchError("the hand's approach line misses the object; check scene.object_xy and hand.grasp_height_m")
    s_hit = float(np.nanmin(np.where(np.isfinite(dist), dist, np.nan)))
    p_wrist = q - L * zw + (s_hit - sc.hand.palm_gap_m - palm_z) * zw - cx * xw
    T_grasp = pose.make(R_grasp, p_wrist)

    # ---- key poses of the operator's path
    tilt = Rotation.from_rotvec(xw * math.radians(sc.hand.start_tilt_deg)).as_matrix()
    T_start = pose.make(tilt @ R_grasp, p_wrist - sc.hand.start_distance_m * zw + [0, 0, sc.hand.start_height_m])
    T_lift = T_grasp.copy()
    T_lift[2, 3] += sc.hand.lift_height_m
    pivot = pose.make(np.eye(3), [centre[0], centre[1], 0.0])
    Rz = pose.make(Rotation.from_euler("z", sc.hand.move_yaw_deg, degrees=True).as_matrix(), [0, 0, 0])
    T_move = pose.make(np.eye(3), [sc.hand.move_m[0], sc.hand.move_m[1], 0.0]) @ pivot @ Rz @ pose.invert(pivot) @ T_lift
    tr = Tremor(rng["tremor"], sc.hand.tremor_amp_m, math.radians(sc.hand.tremor_rot_deg),
                (float(sc.hand.tremor_freq_hz[0]), float(sc.hand.tremor_freq_hz[1])), sc.hand.drift_amp_m, sc.hand.drift_freq_hz)
    T = sc.t
    t_attach = T("lift_start")
    t_open = T("open")

    # ---- settling of the object in the hand (drawn now, applied from the attach time)
    xi = np.concatenate([rng["settle"].normal(0, sc.grasp.settle_shift_m, 3),
                         rng["settle"].normal(0, math.radians(sc.grasp.settle_rot_deg), 3)])
    bc = 0.5 * (verts.min(axis=0) + verts.max(axis=0))

    def settle_fraction(dt: float) -> float:
        """Settling progress 0..1: exponential with time constant tau, exactly 1 after 6 tau."""
        tau = max(sc.grasp.settle_tau_s, 1e-6)
        if dt <= 0:
            return 0.0
        return min(1.0, (1.0 - math.exp(-dt / tau)) / (1.0 - math.exp(-6.0)))

    def settle(s: float) -> Array:
        return (pose.make(np.eye(3), s * xi[:3])
                @ pose.make(np.eye(3), bc) @ pose.exp6(np.r_[0, 0, 0, s * xi[3:]]) @ pose.make(np.eye(3), -bc))

    # ---- the hand path without set-down first (set-down height depends on the settled object)
    segs = [Segment(T("approach_start"), T("approach_end"), T_start, T_grasp),
            Segment(T("lift_start"), T("lift_end"), T_grasp, T_lift),
            Segment(T("lift_end"), T("move_end"), T_lift, T_move)]
    T_wrist_obj_attach_nominal = pose.invert(T_grasp) @ T_wo0
    # palm must not be pressed deeper than the squeeze allowance by the settling shift
    samples = pad_samples(hand)
    palm_pts = pose.apply(links0["palm"], samples["palm"])
    for _ in range(12):
        T_rel = settle(1.0) @ T_wrist_obj_attach_nominal
        pen = -sdf(pose.apply(pose.invert(T_rel), palm_pts))
        if pen.max() <= sc.grasp.squeeze_depth_m:
            break
        xi *= 0.6
    T_down = T_move.copy()
    if sc.hand.set_down:
        T_rel = settle(1.0) @ T_wrist_obj_attach_nominal
        low = pose.apply(T_move @ T_rel, verts)[:, 2].min()
        clearance = 1.5 * (sc.hand.drift_amp_m + sc.hand.tremor_amp_m) + 0.001
        T_down[2, 3] -= low - clearance
        segs.append(Segment(T("lower_start"), T("lower_end"), T_move, T_down))
    T_retract = T_down @ pose.make(np.eye(3), [0.0, 0.0, -sc.hand.retract_distance_m])
    T_retract[2, 3] += 0.5 * sc.hand.retract_distance_m
    T_retract[:3, 3] += sc.hand.retract_side_m * np.cross([0.0, 0.0, 1.0], came_from)
    segs.append(Segment(T("retract_start"), T("retract_end"), T_down, T_retract))
    path = HandPath(T_start, segs, tr)

    # ---- clocks
    duration = sc.timing.duration_s * sc.timing.time_scale
    frame_t, hand_t, rig_t = _clocks(sc, duration, seed)
    t0_ns = int(sc.timing.clock_start_ns)
    frame_t_ns = t0_ns + np.round(frame_t * 1e9).astype(np.int64)
    hand_t_ns = t0_ns + np.round(hand_t * 1e9).astype(np.int64)

    # ---- physics at the hand samples and the frames of the rig's 30 fps camera (plus a regular
    # grid while the fingers move): the grasp solver's result depends on its steps, so they do
    # not follow camera.fps (the hand stream stays the same at any frame rate); frames of another
    # rate are interpolated between the steps (frame_states)
    rate_p = sc.grasp.physics_rate_hz
    grid = (np.arange(T("close"), min(duration, t_open), 1.0 / rate_p) if rate_p > 0 else np.zeros(0))
    phys_t = np.unique(np.concatenate([rig_t, hand_t, grid, [t_attach]]))
    W_world_wrist = path(phys_t)

    held = HeldObject(T_wo0, t_attach, settle_fraction, settle)

    # grasp solve
    solver = GraspSolver(hand, sdf, sc.grasp, sc.hand.preshape)
    joints = np.zeros((len(phys_t), 7))
    joints[:, 0] = sc.hand.preshape
    motor = np.zeros((len(phys_t), 3))
    v, vo, mmax = sc.grasp.close_velocity, sc.grasp.open_velocity, sc.grasp.max_motor
    m_open = min(mmax, v * max(0.0, t_open - T("close")))
    T_world_obj_phys = np.repeat(T_wo0[None], len(phys_t), axis=0)
    for i, ti in enumerate(phys_t):
        if ti < T("close"):
            cmd = 0.0
        elif ti < t_open:
            cmd = min(mmax, v * (ti - T("close")))
        else:
            cmd = max(0.0, m_open - vo * (ti - t_open))
        if held.attached is None and ti < t_open:
            # the object is held (and slides with the hand) once all three fingers touch it;
            # at the lift it is carried if at least two do
            n_touch = sum(any(c is not None for c in f.contact_t) for f in solver.fingers)
            if n_touch == 3 or (ti >= t_attach and n_touch >= 2):
                held.attach(float(ti), pose.invert(W_world_wrist[i]) @ T_wo0)
            elif ti >= t_attach:
                held.attached = False
        if (held.attached and sc.timing.slip_s >= 0 and ti >= T("slip") and ti < t_open
                and held.release is None):
            # the object is pulled up out of the closed hand (the scene makes touch lose it)
            held.let_go(float(phys_t[i - 1]), _pull_up(T_world_obj_phys[i - 1], float(phys_t[i - 1]), 0.22, 0.5 * ts))
        if held.attached and ti >= t_open and held.release is None:
            # the hand opens; the object drops once no pad touches it any more
            c = solver.compression(pose.invert(pose.invert(W_world_wrist[i - 1]) @ T_world_obj_phys[i - 1]),
                                   joints[i - 1, 1:4][None], joints[i - 1, 4:7][None], exact=False)
            if max(float(v.max()) for v in c.values()) < 0.0:
                held.let_go(float(phys_t[i - 1]), _fall(T_world_obj_phys[i - 1], verts, float(phys_t[i - 1])))
        T_world_obj_phys[i] = held.world(float(ti), W_world_wrist[i])
        T_rel = pose.invert(W_world_wrist[i]) @ T_world_obj_phys[i]
        prox, dist_, mot = solver.step(float(ti), T_rel, np.full(3, cmd))
        joints[i, 1:4], joints[i, 4:7], motor[i] = prox, dist_, mot
    if held.release is None:  # still in the hand at the end: it stays where the physics left it
        held.release = (lambda t: T_world_obj_phys[-1])

    def interp_at(ts: Array) -> tuple[Array, Array, Array]:
        idx = np.searchsorted(phys_t, ts)
        idx = np.clip(idx, 0, len(phys_t) - 1)
        exact = np.isclose(phys_t[idx], ts, atol=1e-12)
        if not np.all(exact):
            raise RuntimeError("sample time missing from the physics timeline")
        return joints[idx], motor[idx], T_world_obj_phys[idx]

    def frame_states(ts: Array) -> tuple[Array, Array, Array]:
        """Joints (F, 7), T_world_object and T_world_wrist (F, 4, 4) at the frame times ``ts``:
        the physics steps' where every frame is one (the rig's 30 fps), else the joints
        interpolated linearly between the steps and the poses at the frame times themselves."""
        idx = np.clip(np.searchsorted(phys_t, ts), 0, len(phys_t) - 1)
        if np.all(np.isclose(phys_t[idx], ts, atol=1e-12)):
            j, _, To = interp_at(ts)
            return j, To, W_world_wrist[idx]
        Tw = path(ts)
        j = np.stack([np.interp(ts, phys_t, joints[:, k]) for k in range(joints.shape[1])], axis=1)
        return j, np.stack([held.world(float(ti), Tw[i]) for i, ti in enumerate(ts)]), Tw

    fj, fTo, fTw = frame_states(frame_t)
    hj, hm, hTo = interp_at(hand_t)
    hTw = W_world_wrist[np.searchsorted(phys_t, hand_t)]
    hand_T_wo = pose.invert(hTw) @ hTo

    # ---- hand stream: pressures from pad compression (spring + rubber spreading)
    comp = solver.compression
    pen_rows = []
    for i in range(len(hand_t)):
        c = comp(pose.invert(hand_T_wo[i]), hj[i, 1:4][None], hj[i, 4:7][None])
        pen_rows.append(np.concatenate([c[n][0] for n in PAD_LINKS]))
    pen_all = np.array(pen_rows)
    sample_xyz = np.concatenate([samples[n] for n in PAD_LINKS])
    link_ids = [hand.link_index(n) for n in PAD_LINKS]
    sample_group = np.concatenate([np.full(len(samples[n]), li) for n, li in zip(PAD_LINKS, link_ids)])
    p_true = sens.spring_pressures(pen_all, sample_xyz, sample_group, np.asarray(hand.sensor_positions_local),
                                   np.asarray(hand.sensor_link), sc.sensors.stiffness_per_m, sc.sensors.rubber_spread_m)
    noise = sens.SensorNoise.draw(sc.sensors, rng["sensors"])
    pressure, contact = noise.measure(p_true, rng["sensors"], hand_t, np.asarray(hand.sensor_link))
    contact_true = noise.truth(p_true)
    realism = np.random.default_rng(seed_stream(seed, "realism"))  # its own stream: clean trials keep their numbers
    enc_offset = realism.normal(0.0, sc.sensors.encoder_offset_rad, 3) if sc.sensors.encoder_offset_rad > 0 else 0.0
    prox_meas = sens.quantise(hj[:, 1:4] + enc_offset, sc.sensors.encoder_bits)
    motor_meas = sens.quantise(hm, sc.sensors.encoder_bits)
    dist_meas = sens.distal_approx(motor_meas, prox_meas)

    # ---- events as the driver/recorder logs them
    events = _events(frame_t_ns, hand_t_ns, contact, t0_ns, T("close"), t_open, duration)

    # ---- tags
    T_object_tag = object_top_tag(tm, T_wo0, sc.tags.object_size_m, cam_world=T_world_cam[:3, 3])
    T_wrist_tag, surf = hand_top_tag(hand, T_grasp, sc.tags.hand_surface, sc.tags.hand_size_m)
    T_wrist_tag_true = T_wrist_tag @ mounting_error(realism, sc.tags.hand_mount_error_m, sc.tags.hand_mount_error_deg)
    # the layout declares how the hand tag was glued (its mount's 1 sigma), as its builder would
    tags = [TagSpec(sc.tags.hand_id, sc.tags.hand_size_m, "hand", T_wrist_tag, sc.tags.family,
                    mount_sigma_m=sc.tags.hand_mount_error_m, mount_sigma_deg=sc.tags.hand_mount_error_deg),
            TagSpec(sc.tags.object_id, sc.tags.object_size_m, "object", T_object_tag, sc.tags.family)]
    if sc.tags.hand_id == sc.tags.object_id:
        raise VtbenchError(f"tags.hand_id and tags.object_id must differ, both are {sc.tags.hand_id}")

    def object_path(ts: Array) -> Array:
        Tww = path(ts)
        return np.stack([held.world(float(ti), Tww[i]) for i, ti in enumerate(np.atleast_1d(ts))])

    info = {
        "grasped": bool(held.attached),
        "t_attach_s": held.t_attach,
        "t_release_s": held.t_release,
        "hand_tag_surface": surf,
        "encoder_offset_rad": np.broadcast_to(enc_offset, (3,)).tolist(),
        "hand_geometry_error_m": geometry.deviations(),
        "T_world_cam": T_world_cam.tolist(),
        "T_world_object_rest": T_wo0.tolist(),
        "T_world_wrist_grasp": T_grasp.tolist(),
        "settle_xi": xi.tolist(),
        "physics_steps": int(len(phys_t)),
        "sdf_evaluations": int(solver.n_evals),
        "contact_times_s": [[c for c in f.contact_t] for f in solver.fingers],
    }
    return TrialPlan(
        scenario=scenario, seed=int(seed), object_name=object_name or obj.name, object_model=obj,
        camera_true=cam_true, camera_recorded=cam_rec, T_world_cam=T_world_cam,
        T_world_object0=T_wo0, tags=tags, frame_t=frame_t, frame_t_ns=frame_t_ns,
        frame_T_world_wrist=fTw, frame_T_world_object=fTo, frame_joints=fj,
        hand_t=hand_t, hand_t_ns=hand_t_ns, hand_T_wrist_object=hand_T_wo,
        hand_preshape=np.full(len(hand_t), sens.quantise(sc.hand.preshape, sc.sensors.encoder_bits)),
        hand_proximal=prox_meas, hand_distal=dist_meas, hand_true_proximal=hj[:, 1:4],
        hand_true_distal=hj[:, 4:7], pressure=pressure, contact=contact, pressure_true=p_true,
        contact_true=contact_true, events=events, info=info, phys_t=phys_t, phys_joints=joints,
        T_wrist_hand_tag_true=T_wrist_tag_true, hand_geometry=geometry,
        path=path, object_path=object_path,
    )


def _clocks(sc: Scenario, duration: float, seed: int) -> tuple[Array, Array, Array]:
    """Sample times (s) of the camera frames (F,), the hand stream (N,) and the frames of the
    rig's 30 fps camera (R,; the physics steps at them, whatever ``camera.fps`` is): nominal
    rates with the scenario's jitter, each from its own draws of the trial seed, so that
    changing ``camera.fps`` leaves the hand stream as it was (and ``sensors.rate_hz`` the frames).

    The "clock" stream draws the jitter of the R = ``floor(duration * RIG_FPS)`` rig frames,
    then the hand's phase and jitter, at any ``camera.fps``; the camera's frames take the rig
    frames' jitter, the ones beyond the R-th (a camera faster than 30 fps) from "camera_clock".
    A 30 fps trial thus keeps the numbers of the one stream the camera and the hand shared."""
    fps = sc.camera.fps
    n_frames = max(1, int(math.floor(duration * fps)))
    n_rig = max(1, int(math.floor(duration * RIG_FPS)))
    sigma_f = sc.camera.frame_jitter_ms * 1e-3
    clock = np.random.default_rng(seed_stream(seed, "clock"))
    rig_jitter = clock.normal(0, sigma_f, n_rig)
    jitter = rig_jitter[:n_frames]
    if n_frames > n_rig:
        extra = np.random.default_rng(seed_stream(seed, "camera_clock")).normal(0, sigma_f, n_frames - n_rig)
        jitter = np.concatenate([jitter, extra])
    frame_t = _monotone(np.maximum(np.arange(n_frames) / fps + jitter, 0.0))
    rig_t = _monotone(np.maximum(np.arange(n_rig) / RIG_FPS + rig_jitter, 0.0))
    rate = sc.sensors.rate_hz
    n_hand = max(1, int(math.floor(duration * rate)))
    h0 = clock.uniform(0, 1.0 / rate)
    ht = h0 + np.arange(n_hand) / rate + clock.normal(0, sc.sensors.jitter_ms * 1e-3, n_hand)
    return frame_t, _monotone(np.clip(ht, 0.0, None)), rig_t


def _events(frame_t_ns: NDArray[np.int64], hand_t_ns: NDArray[np.int64], contact: NDArray[np.bool_], t0_ns: int,
            t_close: float, t_open: float, duration: float) -> list[tuple[int, str]]:
    """The events as the driver/recorder logs them, in time order: start, close_command,
    first_contact (the first hand sample reporting contact after the close), open_command
    (if within the trial), stop."""
    events = [(int(hand_t_ns[0] if hand_t_ns[0] < frame_t_ns[0] else frame_t_ns[0]), "start")]
    t_close_ns = t0_ns + int(round(t_close * 1e9))
    events.append((t_close_ns, "close_command"))
    hits = np.flatnonzero(contact.any(axis=1) & (hand_t_ns >= t_close_ns))
    if len(hits):
        events.append((int(hand_t_ns[hits[0]]), "first_contact"))
    if t_open < duration:
        events.append((t0_ns + int(round(t_open * 1e9)), "open_command"))
    events.append((int(max(hand_t_ns[-1], frame_t_ns[-1])), "stop"))
    events.sort(key=lambda e: e[0])
    return events


def _state(pre: float, prox: Array, dist: Array):
    return HandState(float(pre), np.asarray(prox, float), np.asarray(dist, float))


def _monotone(t: Array) -> Array:
    """Force strictly increasing times (jitter must not reorder samples)."""
    t = np.array(t, dtype=float)
    for i in range(1, len(t)):
        if t[i] <= t[i - 1] + 1e-6:
            t[i] = t[i - 1] + 1e-6
    return t


def _pull_up(T_start: Array, t0: float, distance_m: float, duration_s: float) -> Callable[[float], Array]:
    """The object lifted straight up by ``distance_m`` (world z) along a minimum-jerk profile
    in ``duration_s``, then held still."""

    def at(t: float) -> Array:
        s = float(min_jerk(np.array([np.clip((t - t0) / max(duration_s, 1e-6), 0.0, 1.0)]))[0])
        out = T_start.copy()
        out[2, 3] += s * distance_m
        return out

    return at


def _fall(T_release: Array, verts: Array, t_open: float) -> Callable[[float], Array]:
    """After release the object drops straight down (gravity) until its lowest point reaches
    the table, keeping its orientation."""
    low = pose.apply(T_release, verts)[:, 2].min()
    h = max(0.0, float(low))

    def at(t: float) -> Array:
        dt = max(0.0, t - t_open)
        dz = min(h, 0.5 * 9.81 * dt * dt)
        out = T_release.copy()
        out[2, 3] -= dz
        return out

    return at


# --------------------------------------------------------------------------------------------
# scene assets and frame poses
# --------------------------------------------------------------------------------------------


def scene_assets(plan: TrialPlan) -> SceneAssets:
    """Meshes of the scene (moving bodies and the static table/clutter) for the renderer."""
    sc = plan.scenario
    rng = _rngs(plan.seed)
    hand = _hand(plan.hand_geometry)
    obj = plan.object_model
    m = obj.mesh

    obj_mesh = TexturedMesh(m.vertices, m.faces, m.uv, degrade_texture(np.array(m.texture), sc.appearance))
    bodies: list[tuple[str, TexturedMesh]] = [("object", obj_mesh)]
    for tag in plan.tags:
        bodies.append((f"tag_{tag.mount}", tag_mesh(tag.id, tag.size_m, family=tag.family, thickness_m=TAG_LIFT_M)))
    for name, mesh in hand.render_meshes().items():
        if sc.appearance.finger_pattern and name.startswith("f"):
            mesh = patterned(mesh, rng["appearance"])
        if sc.appearance.hand_gain != 1.0:
            tex = np.clip(mesh.texture.astype(np.float32) * sc.appearance.hand_gain, 0, 255).astype(np.uint8)
            mesh = TexturedMesh(mesh.vertices, mesh.faces, mesh.uv, tex)
        bodies.append((f"hand_{name}", mesh))
    # static scene
    Tcw = plan.T_cam_world
    static = []
    tw, td = sc.scene.table_size_m
    table = box_mesh(np.array([tw, td, 0.03]), table_texture(rng["clutter"], sc.scene.table_texture_px))
    static.append(("table", table, Tcw @ pose.make(np.eye(3), [0.0, 0.0, -0.015])))
    cam_xy = np.asarray(sc.camera.eye[:2], float)
    obj_xy = np.asarray(sc.scene.object_xy, float)
    away = obj_xy - cam_xy
    away /= max(np.linalg.norm(away), 1e-9)
    placed = 0
    tries = 0
    while placed < sc.scene.clutter and tries < 200:
        tries += 1
        ang = rng["clutter"].uniform(-1.2, 1.2)
        rad = rng["clutter"].uniform(0.6, 1.0) * sc.scene.clutter_radius_m
        dirv = Rotation.from_euler("z", ang).apply(np.r_[away, 0.0])[:2]
        xy = obj_xy + rad * dirv
        if abs(xy[0]) > tw / 2 - 0.08 or abs(xy[1]) > td / 2 - 0.08:
            continue
        ext = rng["clutter"].uniform([0.05, 0.05, 0.04], [0.14, 0.12, 0.22])
        yaw = rng["clutter"].uniform(0, np.pi)
        Tb = pose.make(Rotation.from_euler("z", yaw).as_matrix(), [xy[0], xy[1], ext[2] / 2])
        static.append((f"clutter{placed}", box_mesh(ext, clutter_texture(rng["clutter"])), Tcw @ Tb))
        placed += 1
    return SceneAssets(
        camera=plan.camera_true, bodies=bodies, static=static,
        light_cam=light_in_camera(sc.scene, plan.T_world_cam), ambient=sc.scene.ambient,
        diffuse=sc.scene.diffuse, background=(int(sc.scene.background[0]), int(sc.scene.background[1]), int(sc.scene.background[2])),
        noise_sigma=sc.camera.noise_sigma, shot_noise=sc.camera.shot_noise, ssaa=sc.camera.ssaa,
        noise_seed=int(seed_stream(plan.seed, "camera_noise").generate_state(1)[0]),
        specular=sc.appearance.object_specular, shininess=sc.appearance.object_shininess, glossy=("object",),
    )


def frame_poses(plan: TrialPlan, i: int) -> list[dict[str, Array]]:
    """Camera-frame poses of the moving bodies at frame ``i``: one dict per motion-blur
    sub-sample (one dict without motion blur). With ``camera.motion_blur_samples`` = n > 1 the
    exposure is sampled so that no point of a moving body moves more than about a pixel
    between sub-samples: 1 sample when the fastest point moves less than a pixel during the
    exposure, else ``ceil(d) + 1`` for a motion of d pixels, at most n (:func:`blur_samples`)."""
    sc = plan.scenario
    n = sc.camera.motion_blur_samples
    if plan.path is None or plan.object_path is None or plan.phys_t is None or plan.phys_joints is None:
        raise ValueError("frame_poses needs a plan from plan_trial (with its paths and physics samples)")
    hand = _hand(plan.hand_geometry)
    if n <= 1:
        return [_body_poses(plan, hand, plan.frame_T_world_wrist[i], plan.frame_T_world_object[i],
                            plan.frame_joints[i])]
    exp = sc.camera.exposure_ms * 1e-3
    ends = [_body_poses(plan, hand, *pose_) for pose_ in _timeline_poses(plan, plan.frame_t[i] + np.array([-exp / 2, exp / 2]))]
    k = blur_samples(plan, ends, n)
    if k == 1:
        return [_body_poses(plan, hand, *_timeline_poses(plan, plan.frame_t[i] + np.zeros(1))[0])]
    inner = plan.frame_t[i] + np.linspace(-exp / 2, exp / 2, k)[1:-1]  # the ends are computed already
    return [ends[0], *(_body_poses(plan, hand, *pose_) for pose_ in _timeline_poses(plan, inner)), ends[1]]


def _timeline_poses(plan: TrialPlan, ts: Array) -> list[tuple[Array, Array, Array]]:
    """(T_world_wrist, T_world_object, joints (7,)) at times ``ts`` (K,) of the physics timeline."""
    assert plan.path is not None and plan.object_path is not None and plan.phys_t is not None
    assert plan.phys_joints is not None
    J = np.stack([np.interp(ts, plan.phys_t, plan.phys_joints[:, k]) for k in range(7)], axis=1)
    return list(zip(plan.path(ts), plan.object_path(ts), J))


def _body_poses(plan: TrialPlan, hand: ReflexHand, T_world_wrist: Array, T_world_object: Array,
                joints: Array) -> dict[str, Array]:
    """Camera-frame pose (4, 4) of every rendered moving body for one hand and object pose."""
    R, t = hand.link_poses_batch([joints[0]], joints[1:4][None], joints[4:7][None])
    Tcw = plan.T_cam_world
    Tcam_w = Tcw @ T_world_wrist
    Tcam_o = Tcw @ T_world_object
    tag_of = {t.mount: t for t in plan.tags}
    d = {"object": Tcam_o,
         "tag_object": Tcam_o @ tag_of["object"].T_mount_tag,
         "tag_hand": Tcam_w @ (tag_of["hand"].T_mount_tag if plan.T_wrist_hand_tag_true is None
                               else plan.T_wrist_hand_tag_true)}
    for k, name in enumerate(LINKS):
        d[f"hand_{name}"] = Tcam_w @ pose.make(R[0, k], t[0, k])
    return d


def blur_samples(plan: TrialPlan, ends: list[dict[str, Array]], n_max: int) -> int:
    """Sub-samples the exposure between the body poses ``ends`` (its start and end) needs:
    d = the largest image motion (pixels, the true camera) of a probe point of a moving body
    (each body's origin and the ends of its axes at the body's reach: the object's bounding
    radius, or the longest finger for the hand's bodies); 1 when d < 1 px, else
    ``min(n_max, ceil(d) + 1)``."""
    r_obj = float(np.max(np.linalg.norm(np.asarray(plan.object_model.mesh.vertices), axis=1)))
    g = plan.hand_geometry
    r_hand = float(max(g.proximal_length_m) + max(g.distal_length_m))
    K = plan.camera_true.K
    d = 0.0
    for name, T0 in ends[0].items():
        r = r_obj if name in ("object", "tag_object") else r_hand
        probe = np.vstack([np.zeros(3), r * np.eye(3)])
        uv = []
        for T in (T0, ends[-1][name]):
            p = probe @ T[:3, :3].T + T[:3, 3]
            z = np.maximum(p[:, 2], 1e-3)
            uv.append(np.stack([K[0, 0] * p[:, 0] / z, K[1, 1] * p[:, 1] / z], axis=1))
        d = max(d, float(np.max(np.linalg.norm(uv[1] - uv[0], axis=1))))
    return 1 if d < 1.0 else int(min(n_max, math.ceil(d) + 1))


@lru_cache(maxsize=4)
def _hand(geometry: HandGeometry) -> ReflexHand:
    """The true hand of a trial (cached: every frame needs its link poses)."""
    return ReflexHand(geometry)


# --------------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------------


def scaled_object(obj, scale: list[float]):  # -> ObjectModel
    """The real object of the scene: the model scaled by ``scale`` (3,) about its origin (the
    model itself when the scale is 1)."""
    s = np.asarray(scale, dtype=float)
    if s.shape != (3,) or np.any(s <= 0):
        raise VtbenchError(f"scene.object_scale needs 3 positive factors, got {list(scale)}")
    if np.allclose(s, 1.0):
        return obj
    m = obj.mesh
    mesh = TexturedMesh(m.vertices * s, m.faces.copy(), m.uv.copy(), m.texture.copy())
    return ObjectModel(name=obj.name, mesh=mesh, source=obj.source, symmetric=obj.symmetric,
                       symmetry_axis=obj.symmetry_axis, model_dir=obj.model_dir,
                       description=f"{obj.description} (scene object scaled {s.tolist()})", credit=obj.credit)


def build_meta(plan: TrialPlan, trial_id: str, model_dir: str | None, model_sha256: str | None = None) -> TrialMeta:
    """The trial's metadata; ``model_sha256``: the hash of the model the estimators are given
    (default: the simulated object's own)."""
    sc = plan.scenario
    obj = plan.object_model
    return TrialMeta(
        trial_id=trial_id,
        source="sim",
        object=ObjectRef(name=plan.object_name, model_dir=model_dir, model_sha256=model_sha256 or obj.content_hash),
        camera=plan.camera_recorded,
        hand=HandInfo(contact_threshold=sc.sensors.threshold, rate_hz=sc.sensors.rate_hz),
        tags=plan.tags,
        extra={
            "sim": {
                "scenario": sc.name,
                "seed": plan.seed,
                "object_source": obj.source,
                **plan.info,
            },
            "scenario": sc.to_dict(),
        },
    )


def _fmt(v: float) -> str:
    return repr(float(v))


def write_truth(plan: TrialPlan, root: Path, n_frames: int | None = None, n_hand: int | None = None) -> None:
    """``truth/frames.csv``, ``truth/hand.csv``, ``truth/camera.json`` (atomic writes), for the
    first ``n_frames`` frames and ``n_hand`` hand samples (default: all; fewer for a trial cut
    short by Ctrl-C)."""
    nf = len(plan.frame_t_ns) if n_frames is None else int(n_frames)
    nh = len(plan.hand_t_ns) if n_hand is None else int(n_hand)
    Tcw, Tco, Two = plan.truth_frames()
    v1, v2, v3 = pose.to_vec7(Tcw), pose.to_vec7(Tco), pose.to_vec7(Two)
    lines = [",".join(TRUTH_FRAME_COLUMNS)]
    for i in range(nf):
        vals = [_fmt(x) for x in np.concatenate([v1[i], v2[i], v3[i]])]
        lines.append(",".join([str(i), str(int(plan.frame_t_ns[i]))] + vals))
    atomic.write_text(root / TRUTH_FRAMES_FILE, "\n".join(lines) + "\n")
    vh = pose.to_vec7(plan.hand_T_wrist_object)
    lines = [",".join(TRUTH_HAND_COLUMNS)]
    for i in range(nh):
        lines.append(",".join([str(int(plan.hand_t_ns[i]))] + [_fmt(x) for x in vh[i]]
                              + ["1" if c else "0" for c in plan.contact_true[i]]))
    atomic.write_text(root / TRUTH_HAND_FILE, "\n".join(lines) + "\n")
    atomic.write_json(root / TRUTH_CAMERA_FILE, plan.camera_true.to_json())


class SimInterrupted(KeyboardInterrupt):
    """Ctrl-C (SIGINT) stopped :func:`generate_trial` writing the trial at ``path``: it was
    closed with its first ``frames`` of ``frames_planned`` frames (``extra.ended_by:
    "interrupt"``, the truth of those frames); ``frames`` 0: nothing had been written, and what
    the writer made was removed; ``whole``: the signal came as the whole trial was being closed
    (it is complete, not marked interrupted)."""

    def __init__(self, path: Path, frames: int, frames_planned: int, whole: bool = False) -> None:
        super().__init__(f"{path}: interrupted after {frames} of {frames_planned} frames")
        self.path = path
        self.frames = frames
        self.frames_planned = frames_planned
        self.whole = whole


class _SigintDeferral:
    """While installed (``with d:``, main thread only), a SIGINT that arrives inside ``with
    d.held():`` is kept until that block ends and then delivered (the previous handler runs:
    KeyboardInterrupt), so a write is never cut in half: no frame PNG on disk is left unlisted,
    no CSV line torn. Outside a held block SIGINT acts at once (a render is interrupted). A
    no-op where Python does not handle SIGINT (ignored, default action, another thread)."""

    def __init__(self) -> None:
        self._prev: Any = None
        self._held = False
        self._pending: tuple[int, Any] | None = None

    def __enter__(self) -> _SigintDeferral:
        if threading.current_thread() is threading.main_thread():
            prev = signal.getsignal(signal.SIGINT)
            if callable(prev):
                self._prev = prev
                signal.signal(signal.SIGINT, self._on_sigint)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._prev is not None:
            signal.signal(signal.SIGINT, self._prev)
            self._prev = None

    def _on_sigint(self, signum: int, frame: Any) -> None:
        if self._held:
            self._pending = (signum, frame)
        elif self._prev is not None:
            self._prev(signum, frame)

    @contextmanager
    def held(self, deliver: bool = True) -> Iterator[None]:
        """The block runs to its end; a SIGINT within it is delivered after (dropped with
        ``deliver=False``: the caller is already handling one)."""
        outer = self._held
        self._held = True
        try:
            yield
        finally:
            self._held = outer
            pending, self._pending = (self._pending, None) if not outer else (None, self._pending)
            if pending is not None and deliver and self._prev is not None:
                self._prev(*pending)


def _close_interrupted(plan: TrialPlan, w: TrialWriter, last_event: tuple[int, str] | None) -> None:
    """Close a trial Ctrl-C stopped after ``w.n_frames`` frames as a recorder closes one it was
    asked to stop (docs/recording.md): everything written stays, a ``stop`` event at the last
    data time, ``extra.ended_by: "interrupt"``, ``extra.interrupted`` (what was kept of the plan),
    the truth of the frames and hand samples written, ``status: complete``."""
    times = [plan.frame_t_ns[w.n_frames - 1]] + ([plan.hand_t_ns[w.n_hand - 1]] if w.n_hand else [])
    if last_event is not None:
        times.append(last_event[0])
    if last_event is None or last_event[1] != "stop":
        w.add_event(int(max(times)), "stop")
    w.meta.extra = {**w.meta.extra, "ended_by": "interrupt",
                    "interrupted": {"frames": w.n_frames, "frames_planned": len(plan.frame_t_ns),
                                    "hand_samples": w.n_hand, "hand_samples_planned": len(plan.hand_t_ns)}}
    write_truth(plan, w.root, w.n_frames, w.n_hand)
    w.close()


def _remove_written(out: Path, existed: bool) -> None:
    """Remove what an interrupted generation wrote into ``out`` (all of it if it made ``out``)."""
    if not existed:
        shutil.rmtree(out, ignore_errors=True)
        return
    for p in out.iterdir():
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)


def generate_trial(
    scenario: Scenario,
    obj,
    seed: int,
    out_dir: str | Path,
    progress: Progress | None = None,
    *,
    workers: int = 1,
    trial_id: str | None = None,
    object_name: str | None = None,
    model_dir: str | Path | None = None,
) -> Path:
    """Generate one trial folder at ``out_dir`` (must not exist or be empty); returns its path.

    ``obj``: an ``ObjectModel`` or a registry name (``model_dir`` for a YCB/OBJ folder).
    ``progress(done, total)`` is called after every frame. ``workers > 1`` renders frames in
    that many processes (the writing stays in this process, in time order).
    """
    if isinstance(obj, str):
        object_name = object_name or obj
        obj = get_object(obj, model_dir=model_dir)
    out = Path(out_dir)
    model_hash = obj.content_hash
    real = scaled_object(obj, scenario.scene.object_scale)
    plan = plan_trial(scenario, real, seed, object_name or obj.name)
    # absolute: the trial reads its model from wherever it is copied or evaluated from
    meta = build_meta(plan, trial_id or out.name, str(Path(model_dir).resolve()) if model_dir else None, model_hash)
    assets = scene_assets(plan)
    n = len(plan.frame_t_ns)
    seeds = seed_stream(seed, "frame_render").generate_state(n)
    gains = light_gains(plan.frame_t, scenario.camera.light_change, np.random.default_rng(seed_stream(seed, "light")))
    jobs = ((i, frame_poses(plan, i), int(seeds[i]), float(gains[i])) for i in range(n))
    # merged timeline: frames, hand samples, events in time order
    timeline = ([(int(t), 0, i) for i, t in enumerate(plan.frame_t_ns)]
                + [(int(t), 1, i) for i, t in enumerate(plan.hand_t_ns)]
                + [(int(t), 2, i) for i, (t, _) in enumerate(plan.events)])
    timeline.sort()
    pool = None
    frames: Iterator[tuple[int, bytes]]
    existed = out.exists()
    interrupted: SimInterrupted | None = None
    finished = False
    # Ctrl-C: a write in progress is finished first, then the trial is closed with what it has
    # (_close_interrupted) and SimInterrupted raised; an error leaves it unclosed (TrialWriter)
    with _SigintDeferral() as sigint:
        try:
            if workers > 1:
                import multiprocessing as mp

                # from the command's thread: the workers' parent-death signal is tied to the thread
                # that starts them (vtbench.workers); a worker the pool replaces is started by its
                # handler thread, which lives as long as the pool
                ctx = mp.get_context("spawn")
                pool = ctx.Pool(int(workers), initializer=init_worker, initargs=(os.getpid(), _worker_init, assets))
                frames = pool.imap(_worker_render, jobs, chunksize=2)
            else:
                fr = FrameRenderer(assets, nthreads=1)
                frames = ((i, encode_png(fr.render(p, s, g))) for i, p, s, g in jobs)
            w: TrialWriter | None = None
            last_event: tuple[int, str] | None = None
            try:
                with sigint.held():
                    w = TrialWriter(out, meta)
                for t_ns, kind, i in timeline:
                    if kind == 0:
                        j, png = next(frames)  # rendering: interrupted at once
                        if j != i:
                            raise RuntimeError(f"frame {j} rendered where frame {i} was due")
                        with sigint.held():
                            w.add_frame_png(t_ns, png)
                        if progress is not None:
                            progress(w.n_frames, n)
                    elif kind == 1:
                        with sigint.held():
                            w.add_hand(t_ns, float(plan.hand_preshape[i]), plan.hand_proximal[i],
                                       plan.hand_distal[i], plan.pressure[i], plan.contact[i])
                    else:
                        with sigint.held():
                            w.add_event(t_ns, plan.events[i][1])
                            last_event = (int(t_ns), plan.events[i][1])
                with sigint.held():
                    write_truth(plan, out)  # before the trial is marked complete
                    w.close()
            except KeyboardInterrupt:
                with sigint.held(deliver=False):  # a second Ctrl-C does not cut the closing short
                    whole = w is not None and w.closed  # it came as the whole trial was being closed
                    if w is not None and w.n_frames and not whole:
                        _close_interrupted(plan, w, last_event)
                    elif not whole and w is not None:
                        w.abandon()
                        _remove_written(out, existed)
                    interrupted = SimInterrupted(out, w.n_frames if w is not None else 0, n, whole)
            except BaseException:
                if w is not None:
                    w.abandon()  # a failure leaves the trial unclosed (status recording), never complete
                raise
            finished = interrupted is None
        finally:
            if pool is not None:
                if finished:
                    pool.close()
                else:
                    pool.terminate()  # interrupted or failed: the frames still queued are not wanted
                pool.join()
    if interrupted is not None:
        raise interrupted
    return out

