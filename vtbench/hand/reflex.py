"""ReFlex TakkTile hand: kinematics, the 38 tactile sensors, collision boxes and render meshes.

Numbers come from the public ReFlex ROS package (the project's ReFlex TakkTile hardware notes);
the model itself and every convention below are ours and are documented in ``docs/hand.md``.

Frames (all right-handed, metres, radians; ``T_a_b`` maps frame-b points to frame a):

- ``base`` = the wrist = ReFlex ``base_link``: z out of the palm (the side the fingers close
  toward), x from the thumb toward fingers 1 and 2, y = z x x. Finger 1 sits at +y, finger 2
  at -y (ASSUMPTION: the public sources disagree on the sign of y for swivel 1).
- swivel k (k = 1, 2): at ``SWIVEL_ORIGINS[k]``, rotated about its z axis by the swivel angle.
  Preshape split (ASSUMPTION, "+a/-a"): swivel 1 = +preshape, swivel 2 = -preshape, so a
  positive preshape turns the fingers' outward x axes toward each other's side (finger 1's
  toward +y): at preshape = pi/2 fingers 1 and 2 point away from each other along +/-y and
  curl toward each other.
- ``fK_proximal``: the proximal-axle frame rotated by the proximal angle t about the link's
  -y axis: ``R = R_base_axle @ Ry(-t)``. With t = 0 the link's x axis points along the finger
  (+x of the wrist for fingers 1, 2; -x for the thumb, whose axle is yawed by pi) and its pads
  face +z; positive t turns x toward +z (the finger curls up, over the palm).
- ``fK_distal``: ``T_proximal @ Trans(0.068 + 0.008 cos d, 0, 0.0025 + 0.008 sin d) @ Ry(-d)``
  with d = distal_approx: the flexure is a revolute joint at (0.068, 0, 0.0025) of the proximal
  frame about -y, the distal origin 8 mm beyond it along the distal link's own x axis.
- ``palm``: translation (0.02, 0, 0.063) of the wrist, no rotation: the centre of the palm pad
  surface, +z out of the pad.

Sensor index order is :data:`vtbench.io.trial.SENSOR_NAMES`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vtbench.errors import VtbenchError
from vtbench.io.trial import (
    N_FINGER_SENSORS,
    N_FINGERS,
    N_PALM_SENSORS,
    N_SENSORS,
    SENSOR_NAMES,
    HandStream,
)
from vtbench.render.mesh import TexturedMesh, box_mesh

Array = NDArray[np.float64]

# --------------------------------------------------------------------------------------------
# reference numbers (reflex-takktile.md)
# --------------------------------------------------------------------------------------------

#: swivel (preshape joint) origins of fingers 1, 2 in the wrist frame; finger 1 at +y (ASSUMPTION)
SWIVEL_ORIGINS: Array = np.array([[0.0504, +0.026, 0.0631], [0.0504, -0.026, 0.0631]])
#: proximal axle of fingers 1, 2 in their swivel frame
PROXIMAL_IN_SWIVEL: Array = np.array([0.01, 0.0, 0.0186])
#: thumb proximal axle in the wrist frame (yawed by pi)
THUMB_PROXIMAL_ORIGIN: Array = np.array([-0.03, 0.0, 0.0817])
THUMB_YAW: float = math.pi
#: flexure centre in the proximal frame and its radius
FLEXURE_CENTRE: Array = np.array([0.068, 0.0, 0.0025])
FLEXURE_RADIUS: float = 0.008

PROXIMAL_SENSOR_X: Array = np.array([0.0189, 0.02681, 0.03473, 0.04264, 0.05055])
PROXIMAL_PAD_Z: float = 0.0154
DISTAL_SENSOR_X: Array = np.array([0.0114, 0.01931, 0.02723, 0.0375])
DISTAL_SENSOR_Z: Array = np.array([0.0129, 0.0129, 0.0129, 0.00727])
DISTAL_PAD_Z: float = 0.0129
FINGERTIP_TILT: float = 0.5236  # rad about +y of the distal frame: the tip normal leans toward +x

#: joint ranges (reference): proximal 0..pi, distal_approx 0..~pi, preshape 0..~1.75 rad
PROXIMAL_RANGE: tuple[float, float] = (0.0, math.pi)
DISTAL_RANGE: tuple[float, float] = (0.0, math.pi)
PRESHAPE_RANGE: tuple[float, float] = (0.0, 1.75)

# --------------------------------------------------------------------------------------------
# our geometry (ASSUMPTIONS, documented in docs/hand.md)
# --------------------------------------------------------------------------------------------

#: palm pad surface centre (reference: "near (0.02, 0, 0.063)")
PALM_ORIGIN: Array = np.array([0.02, 0.0, 0.063])
#: 11 palm sensors in the palm frame: rows of 4, 3, 4 across y (pitch 10 mm), rows 12 mm apart
#: in x, thumb-side row first, y increasing within a row (ASSUMPTION: no public layout)
PALM_SENSORS_LOCAL: Array = np.array(
    [[-0.012, y, 0.0] for y in (-0.015, -0.005, 0.005, 0.015)]
    + [[0.0, y, 0.0] for y in (-0.010, 0.0, 0.010)]
    + [[0.012, y, 0.0] for y in (-0.015, -0.005, 0.005, 0.015)]
)
FINGER_WIDTH: float = 0.022
PAD_THICKNESS: float = 0.003  # rubber over the sensors
PROXIMAL_BOX_X: tuple[float, float] = (-0.010, 0.069)
PROXIMAL_BOX_Z: tuple[float, float] = (-0.010, PROXIMAL_PAD_Z)
DISTAL_BOX_X: tuple[float, float] = (-0.006, 0.0278)  # the flat pad ends where the tip face starts
DISTAL_BOX_Z: tuple[float, float] = (-0.007, DISTAL_PAD_Z)
TIP_BOX_X: tuple[float, float] = (-0.011, 0.006)  # along the tilted tip face, from sensor 8
TIP_BOX_DEPTH: float = 0.012
#: hand body (wrist at z = 0 up to under the palm pad)
BODY_MIN: Array = np.array([-0.045, -0.045, 0.0])
BODY_MAX: Array = np.array([0.068, 0.045, PALM_ORIGIN[2] - PAD_THICKNESS])
PALM_PAD_EXTENTS: Array = np.array([0.040, 0.050, PAD_THICKNESS])
KNUCKLE_SIZE: Array = np.array([0.020, 0.020])  # xy of the finger mounts under the axles
KNUCKLE_TOP: float = 0.072

LINKS: tuple[str, ...] = (
    "base", "palm",
    "f1_proximal", "f1_distal", "f2_proximal", "f2_distal", "f3_proximal", "f3_distal",
)  # fmt: skip
_LINK_INDEX = {n: i for i, n in enumerate(LINKS)}
#: the links that carry a rubber pad, in the order of :attr:`HandGeometry.pad_thickness_m`
PAD_LINKS: tuple[str, ...] = LINKS[2:] + ("palm",)


@dataclass(frozen=True)
class HandGeometry:
    """The hand as built: what a real hand may differ in from the nominal numbers above.

    ``proximal_length_m`` (3,): distance along each proximal link (f1, f2, f3) from its axle to
    the flexure centre (nominal ``FLEXURE_CENTRE[0]``, 68 mm): it carries the whole distal link
    and the proximal box end with it. ``distal_length_m`` (3,): distal-frame x of the fingertip
    sensor (nominal ``DISTAL_SENSOR_X[3]``): the tip face, its sensor and the end of the flat
    distal pad move with it. ``pad_thickness_m`` (7,): the rubber over the sensors of each pad
    link in :data:`PAD_LINKS` order (nominal ``PAD_THICKNESS``): the pad surface and the sensor
    points on it move along the pad normal by the difference; the link cores do not move. The
    default is the nominal hand, exactly (the estimators' model)."""

    proximal_length_m: tuple[float, float, float] = (float(FLEXURE_CENTRE[0]),) * 3
    distal_length_m: tuple[float, float, float] = (float(DISTAL_SENSOR_X[3]),) * 3
    pad_thickness_m: tuple[float, ...] = (PAD_THICKNESS,) * 7

    def __post_init__(self) -> None:
        for name, n in (("proximal_length_m", 3), ("distal_length_m", 3), ("pad_thickness_m", 7)):
            v = tuple(float(x) for x in getattr(self, name))
            if len(v) != n or not all(math.isfinite(x) and x > 0 for x in v):
                raise VtbenchError(f"HandGeometry.{name} needs {n} positive lengths (m), got {list(v)}")
            object.__setattr__(self, name, v)

    @staticmethod
    def draw(rng: np.random.Generator, length_tol_m: float, pad_tol_m: float) -> HandGeometry:
        """A hand as built: every link length and every pad thickness uniform within +-its
        tolerance of the nominal value (a part accepted anywhere in its tolerance band); the
        nominal hand when both tolerances are 0 (and then nothing is drawn)."""
        nom = HandGeometry()
        if length_tol_m <= 0 and pad_tol_m <= 0:
            return nom

        def u(tol: float, n: int) -> NDArray[np.float64]:
            return rng.uniform(-tol, tol, n) if tol > 0 else np.zeros(n)

        dl = u(length_tol_m, 6)
        dp = u(pad_tol_m, 7)
        return HandGeometry(
            proximal_length_m=tuple(np.asarray(nom.proximal_length_m) + dl[:3]),
            distal_length_m=tuple(np.asarray(nom.distal_length_m) + dl[3:]),
            pad_thickness_m=tuple(np.asarray(nom.pad_thickness_m) + dp),
        )

    def pad_offset(self, link: str) -> float:
        """How far the pad surface of ``link`` (a :data:`PAD_LINKS` name) lies above its
        nominal height (m; thicker rubber: positive)."""
        return self.pad_thickness_m[PAD_LINKS.index(link)] - PAD_THICKNESS

    def deviations(self) -> dict[str, list[float]]:
        """Differences from the nominal hand (m), for the trial's record."""
        nom = HandGeometry()
        return {
            k: (np.asarray(getattr(self, k)) - np.asarray(getattr(nom, k))).tolist()
            for k in ("proximal_length_m", "distal_length_m", "pad_thickness_m")
        }


def finger_link_index(finger: int, sensor_in_finger: int) -> int:
    """Index into :data:`LINKS` of finger ``finger`` (0-based: 0, 1, 2 = f1, f2, f3) sensor
    ``sensor_in_finger`` (0-4 proximal, 5-8 distal)."""
    if not 0 <= finger < N_FINGERS or not 0 <= sensor_in_finger < N_FINGER_SENSORS:
        raise VtbenchError(
            f"finger {finger} sensor {sensor_in_finger} does not exist (fingers 0-2, sensors 0-8)"
        )
    return 2 + 2 * finger + (0 if sensor_in_finger < 5 else 1)


def sensor_index(name: str) -> int:
    """Index of a sensor name (``f1_0`` .. ``palm_10``) in :data:`SENSOR_NAMES`."""
    try:
        return SENSOR_NAMES.index(name)
    except ValueError:
        raise VtbenchError(
            f"unknown sensor {name!r}; names are f1_0..f3_8, palm_0..palm_10"
        ) from None


def _ry(a: ArrayLike) -> Array:
    """Rotation matrices about y, (..., 3, 3)."""
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    R[..., 0, 0] = c
    R[..., 0, 2] = s
    R[..., 1, 1] = 1.0
    R[..., 2, 0] = -s
    R[..., 2, 2] = c
    return R


def _rz(a: ArrayLike) -> Array:
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    R[..., 0, 0] = c
    R[..., 0, 1] = -s
    R[..., 1, 0] = s
    R[..., 1, 1] = c
    R[..., 2, 2] = 1.0
    return R


def _T(R: ArrayLike, t: ArrayLike) -> Array:
    R = np.asarray(R, dtype=float)
    t = np.asarray(t, dtype=float)
    T = np.zeros(R.shape[:-2] + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def _sensor_table(geom: HandGeometry) -> tuple[Array, Array, NDArray[np.int64]]:
    """Sensor positions (38, 3) and normals (38, 3) in their link frames, and link indices, of
    the hand ``geom``: each sensor point sits on its pad's surface (moved along the normal by
    the pad's extra thickness), the fingertip sensor at the distal link's length."""
    pos = np.zeros((N_SENSORS, 3))
    nrm = np.zeros((N_SENSORS, 3))
    link = np.zeros(N_SENSORS, dtype=np.int64)
    tip_normal = _ry(FINGERTIP_TILT) @ np.array([0.0, 0.0, 1.0])
    for f in range(N_FINGERS):
        for i in range(N_FINGER_SENSORS):
            s = f * N_FINGER_SENSORS + i
            link[s] = finger_link_index(f, i)
            if i < 5:
                pos[s] = (PROXIMAL_SENSOR_X[i], 0.0, PROXIMAL_PAD_Z)
                nrm[s] = (0.0, 0.0, 1.0)
            else:
                j = i - 5
                x = geom.distal_length_m[f] if j == 3 else DISTAL_SENSOR_X[j]
                pos[s] = (x, 0.0, DISTAL_SENSOR_Z[j])
                nrm[s] = tip_normal if j == 3 else (0.0, 0.0, 1.0)
            d = geom.pad_offset(LINKS[link[s]])
            if d != 0.0:
                pos[s] += d * nrm[s]
    for j in range(N_PALM_SENSORS):
        s = N_FINGERS * N_FINGER_SENSORS + j
        link[s] = _LINK_INDEX["palm"]
        pos[s] = PALM_SENSORS_LOCAL[j]
        nrm[s] = (0.0, 0.0, 1.0)
    return pos, nrm, link


# --------------------------------------------------------------------------------------------
# state
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class HandState:
    """Joint state: ``preshape`` (rad, the driver's preshape joint angle; swivels +a/-a),
    ``proximal`` (3,) rad and ``distal`` (3,) rad (distal_approx, relative to the proximal
    link), fingers f1, f2, f3 in order."""

    preshape: float
    proximal: NDArray[np.float64]
    distal: NDArray[np.float64]

    def __post_init__(self) -> None:
        p = np.asarray(self.proximal, dtype=float).reshape(-1)
        d = np.asarray(self.distal, dtype=float).reshape(-1)
        if p.shape != (3,) or d.shape != (3,):
            raise VtbenchError(
                f"HandState needs 3 proximal and 3 distal angles, got {p.size} and {d.size}"
            )
        pre = float(self.preshape)
        if not (math.isfinite(pre) and np.all(np.isfinite(p)) and np.all(np.isfinite(d))):
            raise VtbenchError(
                f"HandState angles must be finite, got preshape={pre}, proximal={p.tolist()}, distal={d.tolist()}"
            )
        object.__setattr__(self, "preshape", pre)
        object.__setattr__(self, "proximal", p)
        object.__setattr__(self, "distal", d)

    @staticmethod
    def open() -> HandState:
        """All joints at 0: fingers flat, preshape 0."""
        return HandState(0.0, np.zeros(3), np.zeros(3))


@dataclass(frozen=True, eq=False)
class SensorFrames:
    """Sensors in the wrist frame: ``positions`` (38, 3) on the pad surface, ``normals``
    (38, 3) unit, outward from the pad, ``link`` (38,) index into :data:`LINKS`."""

    positions: NDArray[np.float64]
    normals: NDArray[np.float64]
    link: NDArray[np.int64]


def _batch_args(
    preshape: ArrayLike, proximal: ArrayLike, distal: ArrayLike
) -> tuple[Array, Array, Array]:
    pre = np.atleast_1d(np.asarray(preshape, dtype=float))
    prox = np.asarray(proximal, dtype=float)
    dist = np.asarray(distal, dtype=float)
    n = pre.shape[0]
    if pre.ndim != 1 or prox.shape != (n, 3) or dist.shape != (n, 3):
        raise VtbenchError(
            f"hand batch needs preshape (N,), proximal (N, 3), distal (N, 3); got {pre.shape}, "
            f"{prox.shape}, {dist.shape}"
        )
    if not (np.all(np.isfinite(pre)) and np.all(np.isfinite(prox)) and np.all(np.isfinite(dist))):
        raise VtbenchError(
            "hand joint angles must be finite (got NaN or inf); fill gaps before the hand model"
        )
    return pre, prox, dist


class ReflexHand:
    """Kinematic and geometric model of the ReFlex TakkTile hand (see module docstring and
    ``docs/hand.md``). Stateless and cheap to construct; all methods are pure."""

    LINKS: tuple[str, ...] = LINKS
    N_SENSORS: int = N_SENSORS
    SENSOR_NAMES: tuple[str, ...] = SENSOR_NAMES
    pad_thickness: float = PAD_THICKNESS

    def __init__(self, geometry: HandGeometry | None = None) -> None:
        #: the hand as built (default: the nominal hand, the estimators' model)
        self.geometry: HandGeometry = geometry if geometry is not None else HandGeometry()
        g = self.geometry
        self._flexure_x: Array = np.asarray(g.proximal_length_m, dtype=float)  # (3,) per finger
        self._palm_origin: Array = PALM_ORIGIN + np.array([0.0, 0.0, g.pad_offset("palm")])
        pos, nrm, link = _sensor_table(g)
        pos.setflags(write=False)
        nrm.setflags(write=False)
        link.setflags(write=False)
        #: (38, 3) sensor positions / normals in their link frames, (38,) link indices
        self.sensor_positions_local: Array = pos
        self.sensor_normals_local: Array = nrm
        self.sensor_link: NDArray[np.int64] = link

    # -- static link frames -----------------------------------------------------------------
    @staticmethod
    def link_index(name: str) -> int:
        try:
            return _LINK_INDEX[name]
        except KeyError:
            raise VtbenchError(
                f"unknown hand link {name!r}; links are {', '.join(LINKS)}"
            ) from None

    @staticmethod
    def swivel_angles(preshape: ArrayLike) -> Array:
        """Swivel angles (..., 2) of fingers 1, 2 from the preshape angle: +a, -a."""
        a = np.asarray(preshape, dtype=float)
        return np.stack([a, -a], axis=-1)

    # -- kinematics ---------------------------------------------------------------------------
    def link_poses_batch(
        self, preshape: ArrayLike, proximal: ArrayLike, distal: ArrayLike
    ) -> tuple[Array, Array]:
        """Rotations (N, 8, 3, 3) and translations (N, 8, 3) of ``T_wrist_link`` for every link
        in :data:`LINKS` order. Inputs: preshape (N,), proximal (N, 3), distal (N, 3)."""
        pre, prox, dist = _batch_args(preshape, proximal, distal)
        n = pre.shape[0]
        R = np.zeros((n, len(LINKS), 3, 3))
        t = np.zeros((n, len(LINKS), 3))
        R[:, 0] = np.eye(3)
        R[:, 1] = np.eye(3)
        t[:, 1] = self._palm_origin
        # axle frames (before the proximal rotation)
        yaw = np.concatenate([self.swivel_angles(pre), np.full((n, 1), THUMB_YAW)], axis=1)
        R_axle = _rz(yaw)  # (N, 3, 3, 3)
        t_axle = np.zeros((n, 3, 3))
        t_axle[:, :2] = SWIVEL_ORIGINS + np.einsum("nkij,j->nki", R_axle[:, :2], PROXIMAL_IN_SWIVEL)
        t_axle[:, 2] = THUMB_PROXIMAL_ORIGIN
        R_prox = R_axle @ _ry(-prox)  # rotation about the link's -y by +proximal
        R_dist = R_prox @ _ry(-dist)
        off = np.stack(
            [
                self._flexure_x + FLEXURE_RADIUS * np.cos(dist),
                np.zeros_like(dist),
                FLEXURE_CENTRE[2] + FLEXURE_RADIUS * np.sin(dist),
            ],
            axis=-1,
        )  # (N, 3, 3)
        t_dist = t_axle + np.einsum("nkij,nkj->nki", R_prox, off)
        R[:, 2::2] = R_prox
        R[:, 3::2] = R_dist
        t[:, 2::2] = t_axle
        t[:, 3::2] = t_dist
        return R, t

    def link_poses(self, state: HandState) -> dict[str, Array]:
        """``T_wrist_link`` (4, 4) for every link in :data:`LINKS`."""
        R, t = self.link_poses_batch([state.preshape], state.proximal[None], state.distal[None])
        T = _T(R[0], t[0])
        return {name: T[i] for i, name in enumerate(LINKS)}

    def sensors_batch(
        self, preshape: ArrayLike, proximal: ArrayLike, distal: ArrayLike
    ) -> tuple[Array, Array]:
        """Sensor positions (N, 38, 3) and unit outward normals (N, 38, 3) in the wrist frame
        for N states: preshape (N,), proximal (N, 3), distal (N, 3)."""
        R, t = self.link_poses_batch(preshape, proximal, distal)
        Rs = R[:, self.sensor_link]  # (N, 38, 3, 3)
        pos = t[:, self.sensor_link] + np.einsum("nsij,sj->nsi", Rs, self.sensor_positions_local)
        nrm = np.einsum("nsij,sj->nsi", Rs, self.sensor_normals_local)
        return pos, nrm

    def sensors(self, state: HandState) -> SensorFrames:
        """The 38 sensor frames of ``state`` in the wrist frame."""
        pos, nrm = self.sensors_batch([state.preshape], state.proximal[None], state.distal[None])
        return SensorFrames(positions=pos[0], normals=nrm[0], link=np.array(self.sensor_link))

    def neighbour_pairs(self) -> NDArray[np.int64]:
        """(K, 2) sensor index pairs (i < j, :data:`SENSOR_NAMES` order) that one contact can
        press together through the rubber (paper eq. 9): consecutive sensors on the same finger
        link (0-1 .. 3-4 proximal, 5-6 .. 7-8 distal; never across the flexure, as eq. 9 assumes
        one contact per link) and palm sensors less than 14 mm apart (grid neighbours)."""
        pairs = []
        for f in range(N_FINGERS):
            b = f * N_FINGER_SENSORS
            pairs += [(b + i, b + i + 1) for i in (0, 1, 2, 3, 5, 6, 7)]
        b = N_FINGERS * N_FINGER_SENSORS
        for i in range(N_PALM_SENSORS):
            for j in range(i + 1, N_PALM_SENSORS):
                if np.linalg.norm(PALM_SENSORS_LOCAL[i] - PALM_SENSORS_LOCAL[j]) < 0.014:
                    pairs.append((b + i, b + j))
        return np.array(pairs, dtype=np.int64)

    # -- collision geometry ------------------------------------------------------------------
    def collision_boxes(self) -> list[tuple[str, Array, Array]]:
        """Solid boxes approximating the hand: ``(link name, extents (3,), T_link_box (4, 4))``,
        the box centred at the origin of its box frame. Finger and palm boxes reach up to the
        pad surface (rubber included), so pad sensors lie on a box face."""
        out: list[tuple[str, Array, Array]] = []

        def box(
            link: str,
            lo: ArrayLike,
            hi: ArrayLike,
            R: ArrayLike | None = None,
            origin: ArrayLike | None = None,
        ) -> None:
            lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
            if R is None:
                out.append((link, hi - lo, _T(np.eye(3), (lo + hi) / 2)))
            else:
                R = np.asarray(R, dtype=float)
                out.append((link, hi - lo, _T(R, np.asarray(origin) + R @ ((lo + hi) / 2))))

        w = FINGER_WIDTH / 2
        box("base", BODY_MIN, BODY_MAX)
        for c in SWIVEL_ORIGINS:  # finger mounts (swivel housings) of fingers 1 and 2
            box("base", [c[0] - KNUCKLE_SIZE[0] / 2, c[1] - KNUCKLE_SIZE[1] / 2, BODY_MAX[2]],
                [c[0] + KNUCKLE_SIZE[0] / 2, c[1] + KNUCKLE_SIZE[1] / 2, KNUCKLE_TOP])  # fmt: skip
        c = THUMB_PROXIMAL_ORIGIN
        box("base", [c[0] - KNUCKLE_SIZE[0] / 2, c[1] - KNUCKLE_SIZE[1] / 2, BODY_MAX[2]],
            [c[0] + KNUCKLE_SIZE[0] / 2, c[1] + KNUCKLE_SIZE[1] / 2, KNUCKLE_TOP])  # fmt: skip
        dp = self.geometry.pad_offset("palm")  # the palm frame sits on the (moved) pad surface
        box("palm", -PALM_PAD_EXTENTS * [0.5, 0.5, 1.0] - [0.0, 0.0, dp],
            PALM_PAD_EXTENTS * [0.5, 0.5, 0.0])  # fmt: skip
        tip_R = _ry(FINGERTIP_TILT)
        for f in (1, 2, 3):
            g = self._finger_extents(f - 1)
            box(
                f"f{f}_proximal",
                [PROXIMAL_BOX_X[0], -w, PROXIMAL_BOX_Z[0]],
                [g["proximal_end"], w, g["proximal_pad_z"]],
            )
            box(
                f"f{f}_distal",
                [DISTAL_BOX_X[0], -w, DISTAL_BOX_Z[0]],
                [g["distal_end"], w, g["distal_pad_z"]],
            )
            box(
                f"f{f}_distal",
                [TIP_BOX_X[0], -w, -TIP_BOX_DEPTH],
                [TIP_BOX_X[1], w, g["tip_pad"]],
                tip_R,
                g["tip_origin"],
            )
        return out

    def _finger_extents(self, f: int) -> dict[str, Any]:
        """Box limits of finger ``f`` (0-based) as built: the proximal box ends as far beyond
        the flexure centre as nominally, the flat distal pad ends where the (moved) tip face
        starts; pad tops at the pad surfaces; ``tip_pad``: the tip pad's extra thickness."""
        g = self.geometry
        dl_p = g.proximal_length_m[f] - FLEXURE_CENTRE[0]
        dl_d = g.distal_length_m[f] - DISTAL_SENSOR_X[3]
        d_dist = g.pad_offset(f"f{f + 1}_distal")
        return {
            "proximal_end": PROXIMAL_BOX_X[1] + dl_p,
            "proximal_pad_z": PROXIMAL_PAD_Z + g.pad_offset(f"f{f + 1}_proximal"),
            "distal_end": DISTAL_BOX_X[1] + dl_d,
            "distal_pad_z": DISTAL_PAD_Z + d_dist,
            "distal_thickness": g.pad_thickness_m[2 * f + 1],
            "tip_pad": d_dist,
            "tip_origin": np.array([g.distal_length_m[f], 0.0, DISTAL_SENSOR_Z[3]]),
        }

    def collision_boxes_wrist(self, state: HandState) -> list[tuple[str, Array, Array]]:
        """:meth:`collision_boxes` placed at ``state``: ``(link, extents (3,), T_wrist_box)``."""
        poses = self.link_poses(state)
        return [(link, ext, poses[link] @ T) for link, ext, T in self.collision_boxes()]

    def collision_boxes_batch(
        self, preshape: ArrayLike, proximal: ArrayLike, distal: ArrayLike
    ) -> tuple[NDArray[np.int64], Array, Array]:
        """All collision boxes for N states at once: link index (B,) into :data:`LINKS`,
        extents (B, 3) and ``T_wrist_box`` (N, B, 4, 4), boxes in :meth:`collision_boxes` order."""
        boxes = self.collision_boxes()
        link = np.array([_LINK_INDEX[b[0]] for b in boxes], dtype=np.int64)
        ext = np.stack([b[1] for b in boxes])
        T_lb = np.stack([b[2] for b in boxes])  # (B, 4, 4)
        R, t = self.link_poses_batch(preshape, proximal, distal)
        T = np.zeros((R.shape[0], len(boxes), 4, 4))
        T[..., :3, :3] = R[:, link] @ T_lb[:, :3, :3]
        T[..., :3, 3] = t[:, link] + np.einsum("nbij,bj->nbi", R[:, link], T_lb[:, :3, 3])
        T[..., 3, 3] = 1.0
        return link, ext, T

    def collision_objects(self, state: HandState) -> list[tuple[str, Any]]:
        """FCL ``CollisionObject`` boxes placed in the wrist frame at ``state``: ``(link, obj)``."""
        import fcl

        out = []
        for link, ext, T in self.collision_boxes_wrist(state):
            tf = fcl.Transform(np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]))
            out.append((link, fcl.CollisionObject(fcl.Box(*(float(e) for e in ext)), tf)))
        return out

    # -- appearance ----------------------------------------------------------------------------
    def render_meshes(self) -> dict[str, TexturedMesh]:
        """A textured box mesh per link, in the link frame: dark grey plastic bodies, black
        finger mounts, silver raised pads over the sensors. Keys: :data:`LINKS`."""
        atlas = _atlas()
        parts: dict[str, list[tuple[Array, Array, int]]] = {n: [] for n in LINKS}
        w = FINGER_WIDTH / 2
        pad_w = w - 0.002
        for link, ext, T in self.collision_boxes():
            g = self._finger_extents(int(link[1]) - 1) if link.startswith("f") else {}
            if link.endswith("_proximal"):
                # plastic core below the pad, raised silver pad over the sensors (the core's
                # top is the nominal one: only the rubber differs)
                lo = np.array([PROXIMAL_BOX_X[0], -w, PROXIMAL_BOX_Z[0]])
                hi = np.array([g["proximal_end"], w, PROXIMAL_PAD_Z - PAD_THICKNESS])
                parts[link].append(((hi - lo), _T(np.eye(3), (lo + hi) / 2), _PLASTIC))
                lo = np.array(
                    [PROXIMAL_SENSOR_X[0] - 0.006, -pad_w, PROXIMAL_PAD_Z - PAD_THICKNESS]
                )
                hi = np.array([PROXIMAL_SENSOR_X[-1] + 0.006, pad_w, g["proximal_pad_z"]])
                parts[link].append(((hi - lo), _T(np.eye(3), (lo + hi) / 2), _PAD))
            elif link.endswith("_distal") and np.allclose(T[:3, :3], np.eye(3)):
                lo = np.array([DISTAL_BOX_X[0], -w, DISTAL_BOX_Z[0]])
                hi = np.array([g["distal_end"], w, DISTAL_PAD_Z - PAD_THICKNESS])
                parts[link].append(((hi - lo), _T(np.eye(3), (lo + hi) / 2), _PLASTIC))
                lo = np.array([DISTAL_SENSOR_X[0] - 0.006, -pad_w, DISTAL_PAD_Z - PAD_THICKNESS])
                hi = np.array([g["distal_end"], pad_w, g["distal_pad_z"]])
                parts[link].append(((hi - lo), _T(np.eye(3), (lo + hi) / 2), _PAD))
            elif link.endswith("_distal"):  # tilted fingertip: plastic with a silver tip pad
                t_pad = g["distal_thickness"]
                core = ext - [0.0, 0.0, t_pad]
                Tc = T @ _T(np.eye(3), [0.0, 0.0, -t_pad / 2])
                parts[link].append((core, Tc, _PLASTIC))
                pad = np.array([ext[0], 2 * pad_w, t_pad])
                Tp = T @ _T(np.eye(3), [0.0, 0.0, ext[2] / 2 - t_pad / 2])
                parts[link].append((pad, Tp, _PAD))
            elif link == "palm":
                parts[link].append((ext, T, _PAD))
            elif np.allclose(ext, BODY_MAX - BODY_MIN):
                parts[link].append((ext, T, _PLASTIC))
            else:
                parts[link].append((ext, T, _MOUNT))
        out = {}
        for link, boxes in parts.items():
            meshes = [_box_mesh(ext, T, patch) for ext, T, patch in boxes]
            V = np.concatenate([m[0] for m in meshes])
            offs = np.cumsum([0] + [len(m[0]) for m in meshes[:-1]])
            F = np.concatenate([m[1] + o for m, o in zip(meshes, offs, strict=True)])
            UV = np.concatenate([m[2] for m in meshes])
            out[link] = TexturedMesh(V, F.astype(np.int32), UV.astype(np.float32), atlas.copy())
        return out

    # -- tag mounting ---------------------------------------------------------------------------
    def mount_surfaces(self, margin: float = 0.002) -> dict[str, tuple[Array, tuple[float, float]]]:
        """Flat outer faces of the hand body for an AprilTag: name -> (``T_wrist_surface``
        (4, 4), usable (w, h) in metres). Surface frame as pupil-apriltags' tag frame: origin at
        the face centre, z INTO the body, x right and y down as seen from outside. "Down" is
        toward the wrist flange (-z of the wrist) on the side faces; on the back face
        (``back``, the wrist plane z = 0, where an arm flange may sit) y is -x of the wrist."""
        lo, hi = BODY_MIN, BODY_MAX
        mid = (lo + hi) / 2
        size = hi - lo
        faces = {
            # name: (centre, z_in, y_down, (w extent, h extent))
            "side_pos_y": ((mid[0], hi[1], mid[2]), (0, -1, 0), (0, 0, -1), (size[0], size[2])),
            "side_neg_y": ((mid[0], lo[1], mid[2]), (0, 1, 0), (0, 0, -1), (size[0], size[2])),
            "front_pos_x": ((hi[0], mid[1], mid[2]), (-1, 0, 0), (0, 0, -1), (size[1], size[2])),
            "rear_neg_x": ((lo[0], mid[1], mid[2]), (1, 0, 0), (0, 0, -1), (size[1], size[2])),
            "back": ((mid[0], mid[1], lo[2]), (0, 0, 1), (-1, 0, 0), (size[1], size[0])),
        }
        out = {}
        for name, (c, z_axis, y_axis, (w, h)) in faces.items():
            z, y = np.asarray(z_axis, dtype=float), np.asarray(y_axis, dtype=float)
            x = np.cross(y, z)
            out[name] = (
                _T(np.stack([x, y, z], axis=1), c),
                (float(w - 2 * margin), float(h - 2 * margin)),
            )
        return out


# --------------------------------------------------------------------------------------------
# meshes
# --------------------------------------------------------------------------------------------

_PLASTIC, _MOUNT, _PAD = 0, 1, 2
_PATCH = 16


def _atlas() -> NDArray[np.uint8]:
    """(16, 48, 3) BGR texture: dark grey plastic, near-black mounts, silver pad with a faint
    brushed pattern (deterministic)."""
    img = np.zeros((_PATCH, 3 * _PATCH, 3), np.uint8)
    img[:, 0:_PATCH] = (58, 56, 54)
    img[:, _PATCH : 2 * _PATCH] = (28, 28, 30)
    rows = 185 + 12 * np.sin(np.arange(_PATCH) * 1.7)
    img[:, 2 * _PATCH :] = np.clip(rows[:, None, None] + np.array([4.0, 0.0, -4.0]), 0, 255).astype(
        np.uint8
    )
    return img


def _box_mesh(extents: ArrayLike, T: Array, patch: int) -> tuple[Array, NDArray[np.int64], Array]:
    """Vertices (24, 3), faces (12, 3) CCW from outside, uv (12, 3, 2) of a box centred in
    frame ``T``; each face maps to the inner part of atlas patch ``patch``."""
    rect = ((patch * _PATCH + 2) / (3 * _PATCH), 2 / _PATCH, ((patch + 1) * _PATCH - 2) / (3 * _PATCH),
            1 - 2 / _PATCH)
    m = box_mesh(np.asarray(extents, dtype=float), np.zeros((1, 1, 3), np.uint8), T, uv_rect=rect)
    return m.vertices, m.faces.astype(np.int64), m.uv.astype(float)


# --------------------------------------------------------------------------------------------
# hand streams
# --------------------------------------------------------------------------------------------


def hand_state_from_stream(hand: HandStream, i: int) -> HandState:
    """The :class:`HandState` of sample ``i`` of a hand stream."""
    n = len(hand.t_ns)
    if not -n <= i < n:
        raise VtbenchError(f"hand sample {i} does not exist (the stream has {n} samples)")
    return HandState(float(hand.preshape[i]), np.array(hand.proximal[i]), np.array(hand.distal[i]))


def interpolate_states(hand: HandStream, t_ns: ArrayLike) -> tuple[Array, Array, Array]:
    """Joint angles at times ``t_ns`` (M,) int ns, linearly interpolated between hand samples
    and clamped to the first/last sample outside the stream. Returns preshape (M,),
    proximal (M, 3), distal (M, 3)."""
    t = np.asarray(hand.t_ns, dtype=np.int64)
    if len(t) == 0:
        raise VtbenchError(
            "the hand stream is empty: no joint angles to interpolate (check hand/hand.csv)"
        )
    if len(t) > 1 and np.any(np.diff(t) <= 0):
        raise VtbenchError("hand t_ns must be strictly increasing to interpolate joint angles")
    q = np.atleast_1d(np.asarray(t_ns)).astype(np.int64)
    # integer offsets from the first sample keep nanosecond precision in float64
    tf = (t - t[0]).astype(float)
    qf = (q - t[0]).astype(float)
    joints = np.column_stack([hand.preshape, hand.proximal, hand.distal]).astype(float)
    out = (
        np.column_stack([np.interp(qf, tf, joints[:, k]) for k in range(7)])
        if len(q)
        else np.zeros((0, 7))
    )
    return out[:, 0], out[:, 1:4], out[:, 4:7]
