"""ReFlex hand model: kinematics against hand-computed positions from the reference numbers,
sensor placement on the pads, collision and render geometry, hand-stream helpers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vtbench.errors import VtbenchError
from vtbench.hand import (
    HandState,
    ReflexHand,
    finger_link_index,
    hand_state_from_stream,
    interpolate_states,
)
from vtbench.io.trial import SENSOR_NAMES, HandStream

# reference numbers, typed in again here (independent of the module's constants)
PROX_X = [0.0189, 0.02681, 0.03473, 0.04264, 0.05055]
PROX_Z = 0.0154
DIST_X = [0.0114, 0.01931, 0.02723, 0.0375]
DIST_Z = [0.0129, 0.0129, 0.0129, 0.00727]
TILT = math.radians(30.0)
F1_AXLE = np.array([0.0504 + 0.01, 0.026, 0.0631 + 0.0186])
F2_AXLE = np.array([0.0504 + 0.01, -0.026, 0.0631 + 0.0186])
F3_AXLE = np.array([-0.03, 0.0, 0.0817])


@pytest.fixture(scope="module")
def hand() -> ReflexHand:
    return ReflexHand()


def random_states(n: int, seed: int = 0) -> list[HandState]:
    rng = np.random.default_rng(seed)
    return [
        HandState(rng.uniform(0, 1.75), rng.uniform(0, math.pi, 3), rng.uniform(0, math.pi, 3))
        for _ in range(n)
    ]


def to_link(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    return T[:3, :3].T @ (p - T[:3, 3])


def test_sensor_order_and_links(hand: ReflexHand) -> None:
    f = hand.sensors(HandState.open())
    assert f.positions.shape == (38, 3) and f.normals.shape == (38, 3) and f.link.shape == (38,)
    for s, name in enumerate(SENSOR_NAMES):
        link = hand.LINKS[f.link[s]]
        if name.startswith("palm"):
            assert link == "palm"
        else:
            k, i = int(name[1]), int(name.split("_")[1])
            assert link == f"f{k}_{'proximal' if i < 5 else 'distal'}"
            assert f.link[s] == finger_link_index(k - 1, i)


def test_open_hand_is_flat_with_pads_up(hand: ReflexHand) -> None:
    f = hand.sensors(HandState.open())
    pad = [
        s for s, n in enumerate(SENSOR_NAMES) if not n.startswith("palm") and not n.endswith("_8")
    ]
    # proximal and flat distal pads are all at the height of the proximal pad surface
    np.testing.assert_allclose(f.positions[pad, 2], 0.0817 + PROX_Z, atol=1e-12)
    np.testing.assert_allclose(f.normals[pad], np.tile([0, 0, 1.0], (len(pad), 1)), atol=1e-12)
    # fingers 1, 2 point +x, the thumb -x; finger 1 at +y
    assert np.all(np.diff(f.positions[0:9, 0]) > 0) and np.all(np.diff(f.positions[18:27, 0]) < 0)
    np.testing.assert_allclose(f.positions[0:9, 1], 0.026, atol=1e-12)
    np.testing.assert_allclose(f.positions[9:18, 1], -0.026, atol=1e-12)
    # fingertip normals lean outward (away from the palm) by 30 degrees
    np.testing.assert_allclose(f.normals[8], [math.sin(TILT), 0, math.cos(TILT)], atol=1e-4)
    np.testing.assert_allclose(f.normals[26], [-math.sin(TILT), 0, math.cos(TILT)], atol=1e-4)
    np.testing.assert_allclose(f.positions[27:, 2], 0.063, atol=1e-12)
    np.testing.assert_allclose(f.normals[27:], np.tile([0, 0, 1.0], (11, 1)), atol=1e-12)


def test_positive_angles_curl_toward_plus_z(hand: ReflexHand) -> None:
    f0 = hand.sensors(HandState.open())
    fp = hand.sensors(HandState(0.0, np.full(3, 0.1), np.zeros(3)))
    fd = hand.sensors(HandState(0.0, np.zeros(3), np.full(3, 0.1)))
    for k in range(3):
        tip = 9 * k + 8
        assert fp.positions[tip, 2] > f0.positions[tip, 2] + 0.01  # whole finger lifts
        assert fd.positions[tip, 2] > f0.positions[tip, 2] + 0.002  # distal link lifts
        np.testing.assert_allclose(fd.positions[9 * k : 9 * k + 5], f0.positions[9 * k : 9 * k + 5])
        # pads turn toward the palm centre: f1, f2 normals gain -x, the thumb's +x
        toward = -1.0 if k < 2 else 1.0
        assert toward * fp.normals[9 * k, 0] > 0.09 and toward * fd.normals[9 * k + 5, 0] > 0.09


def test_forward_kinematics_hand_computed(hand: ReflexHand) -> None:
    # finger 1 proximal = pi/2: Ry(-pi/2) maps link x -> +z, link z -> -x
    f = hand.sensors(HandState(0.0, [math.pi / 2, 0, 0], [0, 0, 0]))
    np.testing.assert_allclose(f.positions[0], F1_AXLE + [-PROX_Z, 0, PROX_X[0]], atol=1e-12)
    np.testing.assert_allclose(f.positions[0], [0.0450, 0.026, 0.1006], atol=1e-12)
    np.testing.assert_allclose(f.normals[0], [-1, 0, 0], atol=1e-12)
    # distal flexure at pi/2: origin = centre + 8 mm * (cos, sin) = (0.068, 0, 0.0105)
    f = hand.sensors(HandState(0.0, [0, 0, 0], [math.pi / 2, 0, 0]))
    np.testing.assert_allclose(
        f.positions[5], F1_AXLE + [0.068 - DIST_Z[0], 0, 0.0105 + DIST_X[0]], atol=1e-12
    )
    np.testing.assert_allclose(f.normals[5], [-1, 0, 0], atol=1e-12)
    # distal at 0: origin 76 mm out along the link, 2.5 mm up
    f = hand.sensors(HandState.open())
    np.testing.assert_allclose(
        f.positions[7], F1_AXLE + [0.076 + DIST_X[2], 0, 0.0025 + DIST_Z[2]], atol=1e-12
    )
    # thumb at pi/2 stands up with its pad facing +x (toward fingers 1, 2)
    f = hand.sensors(HandState(0.0, [0, 0, math.pi / 2], [0, 0, 0]))
    np.testing.assert_allclose(f.positions[18], F3_AXLE + [PROX_Z, 0, PROX_X[0]], atol=1e-12)
    np.testing.assert_allclose(f.normals[18], [1, 0, 0], atol=1e-12)
    # preshape pi/2 (+a/-a split): finger 1 points +y, finger 2 -y; closed, their pads face
    f = hand.sensors(HandState(math.pi / 2, [0, 0, 0], [0, 0, 0]))
    np.testing.assert_allclose(
        f.positions[0], [0.0504, 0.026 + 0.01 + PROX_X[0], 0.0817 + PROX_Z], atol=1e-12
    )
    np.testing.assert_allclose(
        f.positions[9], [0.0504, -0.026 - 0.01 - PROX_X[0], 0.0817 + PROX_Z], atol=1e-12
    )
    f = hand.sensors(HandState(math.pi / 2, [math.pi / 2, math.pi / 2, 0], [0, 0, 0]))
    np.testing.assert_allclose(f.normals[0], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(f.normals[9], [0, 1, 0], atol=1e-12)


def test_sensors_on_pad_planes_at_random_states(hand: ReflexHand) -> None:
    tip_n = np.array([math.sin(TILT), 0, math.cos(TILT)])
    for st in random_states(6, seed=1):
        poses = hand.link_poses(st)
        f = hand.sensors(st)
        for s, name in enumerate(SENSOR_NAMES):
            T = poses[hand.LINKS[f.link[s]]]
            p = to_link(T, f.positions[s])
            n_link = T[:3, :3].T @ f.normals[s]
            assert abs(np.linalg.norm(f.normals[s]) - 1) < 1e-12
            if name.startswith("palm"):
                assert (
                    abs(f.positions[s, 2] - 0.063) < 1e-9
                    and abs(f.normals[s] @ T[:3, 2] - 1) < 1e-12
                )
                continue
            i = int(name.split("_")[1])
            assert abs(p[1]) < 1e-9
            if i < 5:
                assert abs(p[2] - PROX_Z) < 1e-9 and abs(p[0] - PROX_X[i]) < 1e-9
                assert abs(f.normals[s] @ T[:3, 2] - 1) < 1e-12
            elif i < 8:
                assert abs(p[2] - DIST_Z[i - 5]) < 1e-9
                assert abs(f.normals[s] @ T[:3, 2] - 1) < 1e-12
            else:  # tilted fingertip face through (0.0375, 0, 0.00727)
                assert abs((p - [DIST_X[3], 0, DIST_Z[3]]) @ tip_n) < 1e-9
                assert abs(f.normals[s] @ T[:3, 2] - math.cos(TILT)) < 1e-4
                np.testing.assert_allclose(n_link, tip_n, atol=1e-4)


def test_link_poses_are_rigid_and_chain(hand: ReflexHand) -> None:
    st = random_states(1, seed=2)[0]
    poses = hand.link_poses(st)
    assert set(poses) == set(hand.LINKS)
    for T in poses.values():
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
        assert abs(np.linalg.det(T[:3, :3]) - 1) < 1e-12
    for k in range(3):
        P, D = poses[f"f{k + 1}_proximal"], poses[f"f{k + 1}_distal"]
        d = st.distal[k]
        rel = np.linalg.inv(P) @ D
        np.testing.assert_allclose(
            rel[:3, 3], [0.068 + 0.008 * math.cos(d), 0, 0.0025 + 0.008 * math.sin(d)], atol=1e-12
        )
        # rotated by -d about y
        np.testing.assert_allclose(rel[:3, 0], [math.cos(d), 0, math.sin(d)], atol=1e-12)
    np.testing.assert_allclose(
        poses["f1_proximal"][:3, 3],
        F1_AXLE + [0.01 * (math.cos(st.preshape) - 1), 0.01 * math.sin(st.preshape), 0],
        atol=1e-12,
    )
    np.testing.assert_allclose(
        poses["f2_proximal"][:3, 3],
        F2_AXLE + [0.01 * (math.cos(st.preshape) - 1), -0.01 * math.sin(st.preshape), 0],
        atol=1e-12,
    )


def test_sensors_batch_matches_single(hand: ReflexHand) -> None:
    states = random_states(7, seed=3)
    pre = np.array([s.preshape for s in states])
    prox = np.stack([s.proximal for s in states])
    dist = np.stack([s.distal for s in states])
    P, N = hand.sensors_batch(pre, prox, dist)
    assert P.shape == (7, 38, 3) and N.shape == (7, 38, 3)
    for i, st in enumerate(states):
        f = hand.sensors(st)
        np.testing.assert_allclose(P[i], f.positions, atol=1e-15)
        np.testing.assert_allclose(N[i], f.normals, atol=1e-15)


def test_bad_input_raises(hand: ReflexHand) -> None:
    with pytest.raises(VtbenchError):
        HandState(0.0, [0, 0], [0, 0, 0])
    with pytest.raises(VtbenchError):
        HandState(float("nan"), [0, 0, 0], [0, 0, 0])
    with pytest.raises(VtbenchError):
        hand.sensors_batch(np.zeros(2), np.zeros((3, 3)), np.zeros((2, 3)))
    with pytest.raises(VtbenchError):
        finger_link_index(3, 0)
    with pytest.raises(VtbenchError):
        hand.link_index("f4_distal")


def test_collision_boxes_hold_sensors_on_a_face(hand: ReflexHand) -> None:
    boxes = hand.collision_boxes()
    assert {b[0] for b in boxes} == set(hand.LINKS)
    for st in random_states(3, seed=4):
        f = hand.sensors(st)
        placed = hand.collision_boxes_wrist(st)
        for s in range(38):
            link = hand.LINKS[f.link[s]]
            on_face = False
            for name, ext, T in placed:
                if name != link:
                    continue
                q = to_link(T, f.positions[s])
                inside = np.all(np.abs(q) <= ext / 2 + 1e-9)
                top = abs(q[2] - ext[2] / 2) < 1e-9 and abs(T[:3, 2] @ f.normals[s] - 1) < 1e-4
                on_face |= bool(inside and top)
            assert on_face, SENSOR_NAMES[s]
    # the palm/base body is a plausible hand: under the palm, spanning thumb to fingers
    body = [b for b in boxes if b[0] == "base"]
    lo = np.min([T[:3, 3] - e / 2 for _, e, T in body], axis=0)
    hi = np.max([T[:3, 3] + e / 2 for _, e, T in body], axis=0)
    assert (
        lo[2] == pytest.approx(0.0) and lo[0] < -0.03 and hi[0] > 0.0504 and hi[1] > 0.026 + 0.011
    )


def test_closing_brings_fingertips_over_the_palm(hand: ReflexHand) -> None:
    f0 = hand.sensors(HandState.open())
    for pro, dis in [(1.6, 1.2), (math.pi, math.pi)]:
        fc = hand.sensors(HandState(0.0, np.full(3, pro), np.full(3, dis)))
        for tip in (8, 17, 26):
            r_open = abs(f0.positions[tip, 0] - 0.02)
            r_closed = abs(fc.positions[tip, 0] - 0.02)
            assert r_closed < 0.3 * r_open
            assert fc.positions[tip, 2] > 0.063 + 0.02  # above the palm pad


def test_fcl_box_between_closed_fingers_collides(hand: ReflexHand) -> None:
    import fcl

    obj = fcl.CollisionObject(
        fcl.Box(0.05, 0.04, 0.05), fcl.Transform(np.eye(3), np.array([0.015, 0.0, 0.125]))
    )

    def hits(st: HandState) -> set[str]:
        out = set()
        for link, o in hand.collision_objects(st):
            if fcl.collide(o, obj, fcl.CollisionRequest(), fcl.CollisionResult()) > 0:
                out.add(link)
        return out

    assert hits(HandState.open()) == set()
    closed = hits(HandState(0.0, np.full(3, 2.0), np.full(3, 1.0)))
    assert {"f1_proximal", "f2_proximal", "f3_proximal"} <= closed
    # a box placed far away never touches the hand
    far = fcl.CollisionObject(
        fcl.Box(0.05, 0.05, 0.05), fcl.Transform(np.eye(3), np.array([0.0, 0.0, 0.5]))
    )
    for _, o in hand.collision_objects(HandState(0.0, np.full(3, 2.0), np.full(3, 1.0))):
        assert fcl.collide(o, far, fcl.CollisionRequest(), fcl.CollisionResult()) == 0


def test_render_meshes_closed_outward_and_coloured(hand: ReflexHand) -> None:
    meshes = hand.render_meshes()
    assert set(meshes) == set(hand.LINKS)
    for name, m in meshes.items():
        v = m.vertices[m.faces]  # (F, 3, 3)
        vol = np.einsum("fi,fi->f", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6
        assert vol > 0, name  # outward (counter-clockwise) faces enclose a positive volume
        assert m.uv.min() >= 0 and m.uv.max() <= 1
    # the pad top of the proximal link is silver (bright), the body dark
    m = meshes["f1_proximal"]
    centres = m.vertices[m.faces].mean(axis=1)
    top = np.flatnonzero(np.abs(centres[:, 2] - PROX_Z) < 1e-9)
    assert len(top) == 2
    H, W = m.texture.shape[:2]
    uv = m.uv[top[0]].mean(axis=0)
    texel = m.texture[int((1 - uv[1]) * H), int(uv[0] * W)]
    assert texel.mean() > 150
    body = meshes["base"]
    uv = body.uv[0].mean(axis=0)
    assert (
        body.texture[
            int((1 - uv[1]) * body.texture.shape[0]), int(uv[0] * body.texture.shape[1])
        ].mean()
        < 80
    )


def test_mount_surfaces_are_outer_faces(hand: ReflexHand) -> None:
    body = [(e, T) for n, e, T in hand.collision_boxes() if n == "base"]
    surfaces = hand.mount_surfaces()
    assert {"side_pos_y", "side_neg_y", "back"} <= set(surfaces)

    def inside(p: np.ndarray) -> bool:
        return any(np.all(np.abs(to_link(T, p)) < e / 2) for e, T in body)

    for name, (T, (w, h)) in surfaces.items():
        R = T[:3, :3]
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert abs(np.linalg.det(R) - 1) < 1e-12
        c, x, y, z = T[:3, 3], R[:, 0], R[:, 1], R[:, 2]
        assert w > 0.03 and h > 0.03, name
        # z points into the body; the usable w x h rectangle lies on the face
        for a in (-0.45, 0.45):
            for b in (-0.45, 0.45):
                p = c + a * w * x + b * h * y
                assert inside(p + 1e-4 * z) and not inside(p - 1e-4 * z), name


def _stream(t: np.ndarray, pre: np.ndarray, prox: np.ndarray, dist: np.ndarray) -> HandStream:
    n = len(t)
    return HandStream(t_ns=t, preshape=pre, proximal=prox, distal=dist,
                      pressure=np.zeros((n, 38)), contact=np.zeros((n, 38), bool))  # fmt: skip


def test_stream_helpers() -> None:
    t0 = 1_700_000_000_000_000_000  # epoch-scale ns: interpolation must keep ns precision
    t = t0 + np.array([0, 25_000_000, 50_000_000], dtype=np.int64)
    pre = np.array([0.0, 0.2, 0.4])
    prox = np.array([[0.0, 0.1, 0.2], [1.0, 1.1, 1.2], [2.0, 2.1, 2.2]])
    dist = prox / 2
    hs = _stream(t, pre, prox, dist)
    st = hand_state_from_stream(hs, 1)
    assert st.preshape == pytest.approx(0.2)
    np.testing.assert_allclose(st.proximal, [1.0, 1.1, 1.2])
    np.testing.assert_allclose(st.distal, [0.5, 0.55, 0.6])
    q = np.array([t0 - 5, t0 + 12_500_000, t0 + 25_000_001, t0 + 10**9], dtype=np.int64)
    p, pr, d = interpolate_states(hs, q)
    np.testing.assert_allclose(p, [0.0, 0.1, 0.2 + 0.2 / 25_000_000, 0.4], rtol=0, atol=1e-12)
    np.testing.assert_allclose(pr[1], [0.5, 0.6, 0.7], atol=1e-12)
    np.testing.assert_allclose(d[3], [1.0, 1.05, 1.1], atol=1e-12)
    with pytest.raises(VtbenchError):
        hand_state_from_stream(hs, 3)
    with pytest.raises(VtbenchError):
        interpolate_states(_stream(t[:0], pre[:0], prox[:0], dist[:0]), q)


def test_collision_boxes_batch_matches_single(hand: ReflexHand) -> None:
    states = random_states(3, seed=5)
    link, ext, T = hand.collision_boxes_batch(
        np.array([s.preshape for s in states]), np.stack([s.proximal for s in states]),
        np.stack([s.distal for s in states]),
    )  # fmt: skip
    for i, st in enumerate(states):
        placed = hand.collision_boxes_wrist(st)
        assert len(placed) == T.shape[1]
        for b, (name, e, Tb) in enumerate(placed):
            assert hand.LINKS[link[b]] == name
            np.testing.assert_allclose(ext[b], e)
            np.testing.assert_allclose(T[i, b], Tb, atol=1e-15)


def test_neighbour_pairs(hand: ReflexHand) -> None:
    pairs = hand.neighbour_pairs()
    names = {(SENSOR_NAMES[i], SENSOR_NAMES[j]) for i, j in pairs}
    assert ("f1_0", "f1_1") in names and ("f3_7", "f3_8") in names
    assert ("f2_4", "f2_5") not in names  # different links (flexure)
    assert ("palm_0", "palm_1") in names and ("palm_0", "palm_4") in names  # row, diagonal
    assert ("palm_0", "palm_2") not in names
    f = hand.sensors(HandState.open())
    assert np.all(f.link[pairs[:, 0]] == f.link[pairs[:, 1]]) and np.all(pairs[:, 0] < pairs[:, 1])
    assert len(pairs) == 3 * 7 + 8 + 12  # palm: 3 + 2 + 3 within rows, 6 + 6 diagonals


def test_hand_as_built_moves_links_pads_and_sensors() -> None:
    """A built hand (HandGeometry) against hand-computed positions from the reference numbers:
    the distal origin at proximal length + 8 mm along the open finger, pad sensors lifted by the
    extra rubber, the fingertip sensor at the distal length; sensors stay on their box faces."""
    from vtbench.hand.reflex import HandGeometry

    nominal = HandGeometry()
    assert nominal.proximal_length_m == (0.068,) * 3 and nominal.distal_length_m == (0.0375,) * 3
    rng = np.random.default_rng(5)
    state = rng.bit_generator.state
    assert HandGeometry.draw(rng, 0.0, 0.0) == nominal and rng.bit_generator.state == state  # nothing drawn
    g = HandGeometry.draw(np.random.default_rng(5), 0.0003, 0.0003)
    dev = g.deviations()
    assert all(0 < abs(x) <= 0.0003 for v in dev.values() for x in v)
    assert g == HandGeometry.draw(np.random.default_rng(5), 0.0003, 0.0003)  # seeded
    built = ReflexHand(g)
    poses = built.link_poses(HandState.open())
    f = built.sensors(HandState.open())
    for k, axle in enumerate((F1_AXLE, F2_AXLE, F3_AXLE)):
        along = np.array([1.0, 0, 0]) if k < 2 else np.array([-1.0, 0, 0])
        L = 0.068 + dev["proximal_length_m"][k]
        np.testing.assert_allclose(poses[f"f{k + 1}_distal"][:3, 3], axle + (L + 0.008) * along + [0, 0, 0.0025],
                                   atol=1e-12)
        T_p, T_d = poses[f"f{k + 1}_proximal"], poses[f"f{k + 1}_distal"]
        for i in range(9):
            s = 9 * k + i
            if i < 5:
                p = to_link(T_p, f.positions[s])
                np.testing.assert_allclose(p, [PROX_X[i], 0, PROX_Z + dev["pad_thickness_m"][2 * k]], atol=1e-12)
            else:
                p = to_link(T_d, f.positions[s])
                x = DIST_X[i - 5] + (dev["distal_length_m"][k] if i == 8 else 0.0)
                z = DIST_Z[i - 5]
                n = np.array([math.sin(TILT), 0, math.cos(TILT)]) if i == 8 else np.array([0, 0, 1.0])
                np.testing.assert_allclose(p, np.array([x, 0, z]) + dev["pad_thickness_m"][2 * k + 1] * n,
                                           atol=1e-4 if i == 8 else 1e-12)
    palm = f.positions[27:]
    np.testing.assert_allclose(palm[:, 2], 0.063 + dev["pad_thickness_m"][6], atol=1e-12)
    for st in random_states(2, seed=9) + [HandState.open()]:
        fs = built.sensors(st)
        for s in range(38):
            link = built.LINKS[fs.link[s]]
            assert any(
                np.all(np.abs(q := to_link(T, fs.positions[s])) <= ext / 2 + 1e-9) and abs(q[2] - ext[2] / 2) < 1e-9
                for name, ext, T in built.collision_boxes_wrist(st) if name == link
            ), SENSOR_NAMES[s]
    m = built.render_meshes()["f1_proximal"]
    tops = m.vertices[m.faces].mean(axis=1)[:, 2]
    assert np.isclose(tops.max(), PROX_Z + dev["pad_thickness_m"][0])
    with pytest.raises(VtbenchError, match="pad_thickness_m"):
        HandGeometry(pad_thickness_m=(0.003,) * 6)
