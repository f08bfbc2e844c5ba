"""Grasp scenarios: every knob of the synthetic rig, as data.

A scenario is a TOML file (built-in ones live in ``vtbench/scenarios/*.toml``) whose sections
and keys are exactly the fields of the dataclasses below; any key left out keeps its default.
Every knob can be overridden from the command line with ``--set section.key=value``
(:func:`vtbench.config.apply_overrides`: an unknown key is an error). All random choices are
drawn from the trial's seed, never from the scenario.

World frame of a scenario: z up, the table top is the plane z = 0, the object rests on it at
``scene.object_xy``. Angles in the files carry ``_deg``; inside the rig everything is SI.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import asdict, dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

from vtbench.config import apply_overrides, read_toml
from vtbench.errors import VtbenchError


@dataclass
class Timing:
    """The grasp timeline (seconds from the start of the trial; paper section 3).

    The operator approaches, waits, the fingers close at ``close_s`` (the paper waits 10 s; the
    default is shorter), the hand lifts and moves the object, sets it down, opens at ``open_s``
    and retracts. ``time_scale`` multiplies every time (0.25 gives a 4x shorter trial for tests).
    """

    duration_s: float = 16.0
    approach_start_s: float = 0.5
    approach_end_s: float = 3.0
    close_s: float = 4.0
    lift_start_s: float = 6.5
    lift_end_s: float = 8.5
    move_end_s: float = 10.0
    lower_start_s: float = 10.5
    lower_end_s: float = 12.0
    open_s: float = 12.5
    retract_start_s: float = 13.5
    retract_end_s: float = 15.0
    # < 0: never. Otherwise, at this time (before the open command), somebody pulls the object
    # up out of the closed hand (0.22 m in 0.5 s of the unscaled timeline) and holds it there
    # while the hand carries on: touch loses it, the camera still sees it
    slip_s: float = -1.0
    time_scale: float = 1.0
    clock_start_ns: int = 1_000_000_000


@dataclass
class CameraCfg:
    """The camera: true intrinsics, where it stands, and how far the recorded calibration is off.

    ``eye``/``target`` are world points (m); the recorded intrinsics differ from the true ones by
    ``calib_focal_error`` (relative, 1 sigma) and ``calib_center_error_px`` (1 sigma, pixels).
    ``dist`` is the lens's OpenCV distortion ``[k1, k2, p1, p2, k3]`` (the frames are rendered
    through it and the recording declares it; all zero: a pinhole camera).
    """

    width: int = 640
    height: int = 480
    fps: float = 30.0
    fx: float = 615.0
    fy: float = 615.0
    cx: float = 319.5
    cy: float = 239.5
    dist: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0, 0.0])
    eye: list[float] = field(default_factory=lambda: [0.06, -0.55, 0.50])
    target: list[float] = field(default_factory=lambda: [0.03, 0.0, 0.12])
    calib_focal_error: float = 0.005
    calib_center_error_px: float = 2.0
    frame_jitter_ms: float = 0.3
    noise_sigma: float = 2.0
    shot_noise: float = 0.02
    motion_blur_samples: int = 1
    exposure_ms: float = 20.0  # the motion blur's exposure (docs/sim.md: at most the frame interval, 33 ms at 30 fps; anti-flicker 10 ms steps)
    ssaa: int = 1
    light_change: float = 0.0  # relative change of the light over the trial (0.15: +-15 %, slow); 0: steady


@dataclass
class SceneCfg:
    """Table, object placement, light and background clutter."""

    object_xy: list[float] = field(default_factory=lambda: [0.0, 0.0])
    # size of the real object relative to its model along the model's x, y, z: scanned meshes
    # and real (bulging) boxes differ by a few percent, and only the model is known to the
    # estimators; a monocular estimator turns this into a depth error, as on a real rig
    object_scale: list[float] = field(default_factory=lambda: [1.0, 1.0, 1.0])
    object_rpy_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    table_size_m: list[float] = field(default_factory=lambda: [1.6, 1.2])
    table_texture_px: int = 1024
    light_dir: list[float] = field(default_factory=lambda: [0.4, -0.6, 1.0])
    ambient: float = 0.45
    diffuse: float = 0.65
    clutter: int = 3
    clutter_radius_m: float = 0.45
    background: list[int] = field(default_factory=lambda: [70, 64, 60])


@dataclass
class HandCfg:
    """Where the hand grasps the object and how the operator moves it (metres, degrees)."""

    approach_azimuth_deg: float = 0.0  # world direction the hand comes FROM (0 = +x side)
    roll_deg: float = 0.0  # rotation of the hand about its approach axis (0: wrist y = world up)
    grasp_height_m: float = -1.0  # height of the wrist axis above the table; < 0: object centre
    palm_gap_m: float = 0.012  # gap between palm pad and object along the approach at grasp time
    center_x_auto: bool = True  # centre the object between the thumb and the fingers
    center_x_m: float = 0.0  # wrist-x of the object's centre line when not automatic
    preshape: float = 0.0
    start_distance_m: float = 0.22  # hand start point, back along the approach
    start_height_m: float = 0.10  # ... and above the grasp pose
    start_tilt_deg: float = 12.0
    lift_height_m: float = 0.10
    move_m: list[float] = field(default_factory=lambda: [0.0, 0.06])  # world xy shift while lifted
    move_yaw_deg: float = 10.0
    set_down: bool = True  # lower the object back onto the table before opening
    retract_distance_m: float = 0.18
    retract_side_m: float = 0.0  # sideways (world, left of the approach) shift while retracting
    tremor_amp_m: float = 0.0006
    tremor_rot_deg: float = 0.25
    tremor_freq_hz: list[float] = field(default_factory=lambda: [7.0, 11.0])
    drift_amp_m: float = 0.002
    drift_freq_hz: float = 0.35
    # the hand as built differs from the nominal model the estimators use (docs/sim.md, "The
    # hand the estimators do not know"); each link length and pad thickness is drawn uniform
    # within +-tolerance from the trial seed's "hand_build" stream; 0: the nominal hand
    link_length_tol_m: float = 0.0  # ISO 2768-m for 30-120 mm: 0.0003
    pad_thickness_tol_m: float = 0.0  # cast rubber over the sensors (assumption: 0.0003)


@dataclass
class GraspCfg:
    """Finger closing, squeeze and in-hand settling (paper section 3: constant closing velocity)."""

    close_velocity: float = 1.4  # motor rad/s
    open_velocity: float = 2.5
    max_motor: float = 3.0
    squeeze_depth_m: float = 0.0012  # steady pad compression once in contact (< pad thickness)
    squeeze_rate_m_s: float = 0.006
    tendon_stretch: float = 0.06  # rad added to the motor angle at full squeeze (distal_approx bias)
    settle_shift_m: float = 0.003  # 1 sigma shift of the object in the hand while the grasp settles
    settle_rot_deg: float = 2.0  # 1 sigma rotation while settling
    settle_tau_s: float = 0.35
    physics_rate_hz: float = 0.0  # extra contact-search steps per second while closing (0: only at samples)
    angle_tol: float = 3e-4  # rad, contact search tolerance (about 20 um at the fingertip)


@dataclass
class SensorCfg:
    """The TakkTile pads: spring model, rubber spreading (eq. 9), offsets, noise, encoders."""

    rate_hz: float = 40.0
    jitter_ms: float = 0.4
    stiffness_per_m: float = 1.2e5  # pressure units per metre of pad compression
    rubber_spread_m: float = 0.0045  # Gaussian reach of one contact to neighbouring sensors
    offset_sigma: float = 3.0
    noise_sigma: float = 1.5
    threshold: float = 20.0
    encoder_bits: int = 14
    pad_samples_per_m: float = 1000.0  # pad surface sampling density along a link
    # TakkTile imperfections (docs/sim.md, "Sensor imperfections"); 0 / false turns each off
    drift_max: float = 0.0  # largest zero-offset drift over a trial per sensor [counts] (datasheet: 16 = 1 kPa)
    spike_rate_hz: float = 0.0  # bad I2C reads per sensor per second (absurd values, one sample)
    saturation: float = 0.0  # offset-subtracted reading at which the 10-bit ADC clips [counts]; 0: never
    dead_sensors: int = 0  # sensors that read a constant (stuck) value for the whole trial
    crosstalk: float = 0.0  # fraction of each neighbour's pressure (same link) added to a sensor
    encoder_offset_rad: float = 0.0  # 1-sigma zero error of each proximal encoder's calibration


@dataclass
class AppearanceCfg:
    """How the real object looks different from its model, and how the hand is painted."""

    texture_gain: float = 0.92
    texture_color_shift: list[float] = field(default_factory=lambda: [6.0, -4.0, 3.0])  # BGR
    texture_blur_px: float = 0.8
    texture_jpeg_quality: int = 75
    finger_pattern: bool = False  # print a high-contrast pattern on the finger links
    hand_gain: float = 1.0
    object_specular: float = 0.0  # glossy wrapper: Blinn-Phong highlight strength on the object (0: matte)
    object_shininess: float = 40.0  # Blinn-Phong exponent of the highlight (larger: smaller, sharper)


@dataclass
class TagsCfg:
    hand_id: int = 0
    hand_size_m: float = 0.036
    hand_surface: str = ""  # a name from ReflexHand.mount_surfaces(); "" = the one facing up
    object_id: int = 1
    object_size_m: float = 0.036
    family: str = "tag36h11"
    # the hand tag as glued by hand: its true pose differs from the declared T_mount_tag by a
    # shift in the tag plane (1 sigma per axis, m) and a rotation about its normal (1 sigma, deg)
    hand_mount_error_m: float = 0.0
    hand_mount_error_deg: float = 0.0


@dataclass
class Scenario:
    """One grasp scenario (see the module docstring)."""

    name: str = "custom"
    description: str = ""
    object: str = "cracker_box"
    timing: Timing = field(default_factory=Timing)
    camera: CameraCfg = field(default_factory=CameraCfg)
    scene: SceneCfg = field(default_factory=SceneCfg)
    hand: HandCfg = field(default_factory=HandCfg)
    grasp: GraspCfg = field(default_factory=GraspCfg)
    sensors: SensorCfg = field(default_factory=SensorCfg)
    appearance: AppearanceCfg = field(default_factory=AppearanceCfg)
    tags: TagsCfg = field(default_factory=TagsCfg)

    # ---------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict[str, Any], where: str | Path = "scenario") -> Scenario:
        """Build from a nested dict; unknown sections/keys and wrong types are errors."""
        base = Scenario()
        kw: dict[str, Any] = {}
        known = {f.name: f for f in fields(Scenario)}
        for key, value in d.items():
            if key not in known:
                raise VtbenchError(f"unknown scenario key {key!r}; known: {sorted(known)}", where)
            cur = getattr(base, key)
            if dataclasses.is_dataclass(cur):
                if not isinstance(value, dict):
                    raise VtbenchError(f"[{key}] must be a table of settings, got {value!r}", where)
                kw[key] = _section(type(cur), value, key, where)
            else:
                kw[key] = _coerce(value, cur, key, where)
        sc = dataclasses.replace(base, **kw)
        sc.validate(where)
        return sc

    def validate(self, where: str | Path = "scenario") -> None:
        t = self.timing
        seq = [
            ("approach_start_s", t.approach_start_s), ("approach_end_s", t.approach_end_s),
            ("close_s", t.close_s), ("lift_start_s", t.lift_start_s), ("lift_end_s", t.lift_end_s),
            ("move_end_s", t.move_end_s), ("lower_start_s", t.lower_start_s),
            ("lower_end_s", t.lower_end_s), ("open_s", t.open_s),
            ("retract_start_s", t.retract_start_s), ("retract_end_s", t.retract_end_s),
        ]
        prev_n, prev = "start", 0.0
        for n, v in seq:
            if v < prev:
                raise VtbenchError(f"timing.{n} = {v} comes before timing.{prev_n} = {prev}; the"
                                   " timeline must be in order", where)
            prev_n, prev = n, v
        if t.duration_s <= 0 or t.time_scale <= 0:
            raise VtbenchError("timing.duration_s and timing.time_scale must be > 0", where)
        c = self.camera
        if c.width <= 0 or c.height <= 0 or c.fps <= 0 or c.fx <= 0 or c.fy <= 0:
            raise VtbenchError("camera width, height, fps, fx, fy must be > 0", where)
        if not (0 <= c.cx <= c.width - 1 and 0 <= c.cy <= c.height - 1):
            raise VtbenchError(f"camera.cx, camera.cy = ({c.cx:g}, {c.cy:g}) lie outside the {c.width}x{c.height} image;"
                               " set them with the size (e.g. camera.cx = (width - 1) / 2)", where)
        if not all(math.isfinite(v) for v in c.dist):
            raise VtbenchError(f"camera.dist must be 5 finite numbers [k1, k2, p1, p2, k3], got {c.dist}", where)
        if c.motion_blur_samples < 1 or c.ssaa < 1:
            raise VtbenchError("camera.motion_blur_samples and camera.ssaa must be >= 1", where)
        if c.motion_blur_samples > 1 and not 0 < c.exposure_ms <= 1000.0 / c.fps + 1e-9:
            raise VtbenchError(f"camera.exposure_ms = {c.exposure_ms:g} must be in (0, {1000.0 / c.fps:.4g}] ms, the frame"
                               f" interval at {c.fps:g} fps: a frame cannot be exposed longer than it lasts", where)
        if self.sensors.rate_hz <= 0 or self.grasp.close_velocity <= 0:
            raise VtbenchError("sensors.rate_hz and grasp.close_velocity must be > 0", where)
        if not 1 <= self.sensors.encoder_bits <= 32:
            raise VtbenchError(f"sensors.encoder_bits must be 1..32, got {self.sensors.encoder_bits}", where)
        if not 1 <= self.appearance.texture_jpeg_quality <= 100:
            raise VtbenchError("appearance.texture_jpeg_quality must be 1..100", where)

    # timeline helpers (scaled) -------------------------------------------------------------
    def t(self, name: str) -> float:
        """A timeline instant in seconds with ``time_scale`` applied (``name`` without ``_s``)."""
        return float(getattr(self.timing, name + "_s")) * self.timing.time_scale


def _coerce(value: Any, default: Any, key: str, where: str | Path) -> Any:
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise VtbenchError(f"{key} must be true or false, got {value!r}", where)
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise VtbenchError(f"{key} must be an integer, got {value!r}", where)
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise VtbenchError(f"{key} must be a number, got {value!r}", where)
        return float(value)
    if isinstance(default, list):
        if not isinstance(value, list) or len(value) != len(default):
            raise VtbenchError(f"{key} must be a list of {len(default)} numbers, got {value!r}", where)
        try:
            return [type(default[0])(v) for v in value]
        except (TypeError, ValueError):
            raise VtbenchError(f"{key} must be a list of numbers, got {value!r}", where) from None
    if isinstance(default, str):
        if not isinstance(value, str):
            raise VtbenchError(f"{key} must be a string, got {value!r}", where)
        return value
    return value


def _section(cls: type, values: dict[str, Any], section: str, where: str | Path) -> Any:
    obj = cls()
    known = {f.name for f in fields(cls)}
    kw = {}
    for k, v in values.items():
        if k not in known:
            raise VtbenchError(f"unknown key {section}.{k}; known: {sorted(known)}", where)
        kw[k] = _coerce(v, getattr(obj, k), f"{section}.{k}", where)
    return dataclasses.replace(obj, **kw)


def _deep_merge(base: dict[str, Any], over: dict[str, Any], where: str | Path, prefix: str = "") -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        if k not in out:
            raise VtbenchError(f"unknown scenario key {prefix}{k}; known: {sorted(out)}", where)
        if isinstance(out[k], dict):
            if not isinstance(v, dict):
                raise VtbenchError(f"[{prefix}{k}] must be a table, got {v!r}", where)
            out[k] = _deep_merge(out[k], v, where, prefix + k + ".")
        else:
            out[k] = v
    return out


def builtin_scenarios() -> list[str]:
    """Names of the scenarios shipped in ``vtbench/scenarios/``."""
    root = resources.files("vtbench") / "scenarios"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def scenario_path(name_or_path: str | Path) -> Path:
    """The TOML file of a built-in scenario name, or the given path."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise VtbenchError("scenario file is missing", p)
        return p
    root = resources.files("vtbench") / "scenarios"
    f = root / f"{name_or_path}.toml"
    if not f.is_file():
        raise VtbenchError(
            f"unknown scenario {str(name_or_path)!r}; built-in: {', '.join(builtin_scenarios())}"
            " (or give a path to a .toml file)"
        )
    return Path(str(f))


def load_scenario(name_or_path: str | Path, overrides: list[str] | None = None) -> Scenario:
    """Load a scenario (built-in name or TOML path), then apply ``section.key=value`` overrides."""
    path = scenario_path(name_or_path)
    data = read_toml(path)
    merged = _deep_merge(Scenario().to_dict(), data, path)
    if "name" not in data:
        merged["name"] = path.stem
    if not overrides:
        return Scenario.from_dict(merged, path)
    Scenario.from_dict(merged, path)  # the file alone, so that its own errors name it
    merged = apply_overrides(merged, list(overrides))
    try:
        return Scenario.from_dict(merged, path)
    except VtbenchError as e:  # a value that only the overrides brought: name them, not the file
        raise VtbenchError(f"with --set {' '.join(overrides)}: {e.message}") from None


MAX_DURATION_S = 3600  # longest synthetic trial: its streams are planned in memory up front


def check_duration(duration_s: float) -> float:
    """A synthetic trial's ``--duration``: finite, > 0 and at most :data:`MAX_DURATION_S`; else
    VtbenchError (1e9 s ended in an internal MemoryError, 224 GiB of samples)."""
    if not 0 < duration_s < float("inf"):
        raise VtbenchError(f"--duration must be > 0 seconds and finite, got {duration_s}")
    if duration_s > MAX_DURATION_S:
        raise VtbenchError(f"--duration {duration_s:g} s is over {MAX_DURATION_S} s (an hour): a synthetic trial"
                           " this long does not fit in memory; give a shorter one")
    return float(duration_s)


def with_duration(sc: Scenario, duration_s: float) -> Scenario:
    """The scenario with its whole timeline scaled so the trial lasts ``duration_s`` seconds."""
    check_duration(duration_s)
    t = dataclasses.replace(sc.timing, time_scale=float(duration_s) / sc.timing.duration_s)
    return dataclasses.replace(sc, timing=t)
