"""The particle filter (Algorithm 1) on synthetic contact configurations with known truth."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from vtbench import pose
from vtbench.io.trial import N_SENSORS, HandStream
from vtbench.tactile.contacts import contact_displacements
from vtbench.tactile.estimator import run_tactile, run_tactile_stream
from vtbench.tactile.params import TactileParams
from vtbench.tactile.sdf import make_sdf

BOX = (0.06, 0.158, 0.21)


@pytest.fixture(scope="module")
def box_sdf():
    return make_sdf("grid", trimesh.creation.box(BOX), resolution=0.003, cache=False)


def squeeze(T_true: np.ndarray, shift: np.ndarray | None = None):
    """Sensors on the object's +x and -x faces (in contact), pointing into the object, and
    free sensors 8-12 mm below its bottom face. Returns wrist-frame positions (S, 3), normals,
    link ids, pressures and flags."""
    hx, hz = BOX[0] / 2, BOX[2] / 2
    pos: list[list[float]] = []
    nrm: list[list[float]] = []
    link: list[int] = []

    def add(p: list[float], n: list[float], k: int) -> None:
        pos.append(p)
        nrm.append(n)
        link.append(k)

    for k, (y, z) in enumerate([(-0.03, 0.0), (0.0, 0.04), (0.03, -0.02)]):
        add([hx, y, z], [-1, 0, 0], 2 * k)
        add([-hx, y + 0.01, z + 0.02], [1, 0, 0], 2 * k + 1)
    for x in (-0.02, 0.0, 0.02):
        for y in (-0.05, 0.05):
            add([x, y, -hz - 0.008 - 0.002 * (x > 0)], [0, 0, 1], 9)
    pos = pose.apply(T_true, np.array(pos, float))
    nrm = np.array(nrm, float) @ T_true[:3, :3].T
    flags = np.arange(len(pos)) < 6
    return pos, nrm, np.array(link), np.where(flags, 60.0, 0.0), flags


T_TRUE = pose.make(Rotation.from_rotvec([0.0, 0.0, 0.25]), [0.01, -0.005, 0.14])


def _errors(T_est: np.ndarray, T_true: np.ndarray) -> np.ndarray:
    """Position error in the OBJECT's axes (x = squeeze axis), metres."""
    return T_true[:3, :3].T @ (T_est[:3, 3] - T_true[:3, 3])


def test_converges_on_constrained_axis_unconstrained_stays(box_sdf) -> None:
    """Prior 1 cm off along the squeezed axis x and along y, which the faces do not see: x
    converges, y keeps an error of the prior's size (a random walk of the particle mean, so
    judged over seeds), and the filter's own y spread stays wide."""
    n_steps = 30
    pos, nrm, link, pr, fl = squeeze(T_TRUE)
    R = T_TRUE[:3, :3]
    prior = T_TRUE.copy()
    prior[:3, 3] += R @ np.array([0.01, 0.01, 0.0])
    p = TactileParams(n_particles=500, collision="off")
    ey, sx, sy = [], [], []
    for seed in range(4):
        track = run_tactile_stream(np.arange(n_steps) * 25_000_000, np.repeat(pos[None], n_steps, 0),
                                   np.repeat(nrm[None], n_steps, 0), link, np.repeat(pr[None], n_steps, 0),
                                   np.repeat(fl[None], n_steps, 0), box_sdf, prior, params=p, seed=seed)
        assert track.valid.all() and all(m == "contact" for m in track.mode)
        e = np.array([_errors(T_k, T_TRUE) for T_k in track.T_wrist_object[-10:]]).mean(axis=0)
        assert abs(e[0]) < 0.002, e  # squeezed axis: from 10 mm to < 2 mm
        ang = np.degrees(np.linalg.norm(pose.boxminus(track.T_wrist_object[-1], T_TRUE)[3:]))
        assert ang < 6.0
        Co = R.T @ track.cov[-1][:3, :3] @ R  # covariance in the object's axes
        ey.append(e[1])
        sx.append(np.sqrt(Co[0, 0]))
        sy.append(np.sqrt(Co[1, 1]))
        assert np.all(track.extra["ess"] >= 1) and np.all(track.extra["n_contacts"] == 6)
    rms_y = float(np.sqrt(np.mean(np.square(ey))))
    assert 0.004 < rms_y < 0.02, ey  # of the order of the prior's 1 cm, not converged to 0
    assert min(sy) > 0.003 and min(sy) > 4 * max(sx), (sx, sy)


def test_same_seed_same_numbers(box_sdf) -> None:
    pos, nrm, link, pr, fl = squeeze(T_TRUE)
    args = (np.arange(5) * 25_000_000, np.repeat(pos[None], 5, 0), np.repeat(nrm[None], 5, 0), link,
            np.repeat(pr[None], 5, 0), np.repeat(fl[None], 5, 0), box_sdf, T_TRUE)
    p = TactileParams(n_particles=200, collision="off")
    a = run_tactile_stream(*args, params=p, seed=7)
    b = run_tactile_stream(*args, params=p, seed=7)
    c = run_tactile_stream(*args, params=p, seed=8)
    np.testing.assert_array_equal(a.T_wrist_object, b.T_wrist_object)
    assert not np.array_equal(a.T_wrist_object, c.T_wrist_object)


def test_input_follows_moving_fingers(box_sdf) -> None:
    """The fingers carry the object 0.6 mm per sample along the wrist y axis; U_t moves the
    particles with them (the contacts alone cannot see a slide along the faces)."""
    n_steps = 25
    step = np.array([0.0, 0.0006, 0.0])
    frames = [squeeze(pose.compose(pose.make(np.eye(3), k * step), T_TRUE)) for k in range(n_steps)]
    pos = np.stack([f[0] for f in frames])
    nrm = np.stack([f[1] for f in frames])
    link, pr, fl = frames[0][2], frames[0][3], frames[0][4]
    t = np.arange(n_steps) * 25_000_000
    common = (t, pos, nrm, link, np.repeat(pr[None], n_steps, 0), np.repeat(fl[None], n_steps, 0), box_sdf, T_TRUE)
    with_u = run_tactile_stream(*common, params=TactileParams(n_particles=300, collision="off"), seed=2)
    without = run_tactile_stream(*common, params=TactileParams(n_particles=300, collision="off", use_input=False), seed=2)
    moved = (n_steps - 1) * step[1]  # 14.4 mm
    dy_u = with_u.T_wrist_object[-1][1, 3] - with_u.T_wrist_object[0][1, 3]
    dy_no = without.T_wrist_object[-1][1, 3] - without.T_wrist_object[0][1, 3]
    assert abs(dy_u - moved) < 0.005 and abs(dy_no) < 0.006, (dy_u, dy_no, moved)
    # U_t itself: the mean displacement of the sensors in contact at both samples
    u = contact_displacements(pos[:2], np.stack([fl, fl]))
    np.testing.assert_allclose(u[1], step, atol=1e-12)
    np.testing.assert_allclose(u[0], 0.0)  # no previous sample
    assert np.all(contact_displacements(pos[:2], np.stack([fl, np.zeros_like(fl)]))[1] == 0)


def test_start_stop_and_prior(box_sdf) -> None:
    pos, nrm, link, pr, fl = squeeze(T_TRUE)
    n = 12
    flags = np.repeat(fl[None], n, 0)
    flags[:3] = False  # contact from sample 3 on
    t = 1_000 + np.arange(n) * 25_000_000
    asked = []

    def prior(t_ns: int):
        asked.append(t_ns)
        return T_TRUE

    tr = run_tactile_stream(t, np.repeat(pos[None], n, 0), np.repeat(nrm[None], n, 0), link, np.repeat(pr[None], n, 0),
                            flags, box_sdf, prior, params=TactileParams(n_particles=100, collision="off"),
                            stop_t_ns=int(t[9]))
    assert asked == [int(t[3])]
    np.testing.assert_array_equal(tr.valid, [False] * 3 + [True] * 6 + [False] * 3)
    assert tr.mode[:3] == ["before_contact"] * 3 and tr.mode[9:] == ["released"] * 3
    assert np.all(np.isnan(tr.T_wrist_object[~tr.valid])) and np.all(np.isfinite(tr.cov[tr.valid]))
    assert len(tr) == n and tr.estimator == "tactile"
    none = run_tactile_stream(t, np.repeat(pos[None], n, 0), np.repeat(nrm[None], n, 0), link, np.repeat(pr[None], n, 0),
                              flags, box_sdf, lambda t_ns: None, params=TactileParams(n_particles=50))
    assert not none.valid.any() and none.mode[3] == "no_prior"


def _hand_trial(n: int, open_at: int) -> SimpleNamespace:
    """A duck-typed trial: the ReFlex hand closed (proximal pi/2) on the box, six links pressed."""
    from vtbench.hand.reflex import ReflexHand

    hand = ReflexHand()
    T_true = pose.make(np.eye(3), [0.015, 0.0, 0.169])
    pos, _ = hand.sensors_batch([0.0], np.full((1, 3), np.pi / 2), np.zeros((1, 3)))
    sdf = make_sdf("open3d", trimesh.creation.box(BOX))
    d = sdf.signed_distance(pose.apply(pose.invert(T_true), pos[0]))
    contact = np.abs(d) < 0.001
    stream = HandStream(
        t_ns=np.arange(n, dtype=np.int64) * 25_000_000, preshape=np.zeros(n), proximal=np.full((n, 3), np.pi / 2),
        distal=np.zeros((n, 3)), pressure=np.repeat(np.where(contact, 60.0, 0.0)[None], n, 0),
        contact=np.repeat(contact[None], n, 0),
    )
    assert contact.shape == (N_SENSORS,) and contact.sum() >= 12
    ev = {"open_command": int(stream.t_ns[open_at])}
    return SimpleNamespace(hand=stream, event_t_ns=lambda name: ev.get(name), T_true=T_true)


@pytest.mark.parametrize("collision", ["sdf", "fcl"])
def test_run_tactile_with_the_hand_model(tmp_path, monkeypatch, collision: str) -> None:
    monkeypatch.setenv("VTBENCH_HOME", str(tmp_path))
    trial = _hand_trial(20 if collision == "sdf" else 8, open_at=-2)
    prior = trial.T_true.copy()
    prior[:3, 3] += [0.008, 0.01, 0.0]  # x: squeezed between thumb and fingers; y: along the pads' width
    obj = trimesh.creation.box(BOX)
    n = len(trial.hand)
    tr = run_tactile(trial, obj, prior=prior, params={"n_particles": 300, "collision": collision, "grid_resolution": 0.004}, seed=0)
    assert tr.valid.sum() == n - 2 and not tr.valid[-2:].any()
    err = tr.T_wrist_object[n - 3, :3, 3] - trial.T_true[:3, 3]
    assert abs(err[0]) < 0.003, err
    assert abs(err[1]) > 0.004, err  # y is hardly constrained: stays near the prior's 1 cm


def test_progressive_correction_keeps_the_free_axis_wide(box_sdf) -> None:
    """A sharp first update (sigma_c 0.5 mm, prior 1 cm wide): without staging 2-3 particles
    survive and decide y; with it hundreds do, the y mean stays at the prior's (here the
    truth) and the y spread stays near the prior's 1 cm, while x is pinned either way."""
    from vtbench.tactile.contacts import extract_contacts
    from vtbench.tactile.filter import ParticleFilter
    from vtbench.tactile.measurement import Measurement, MeasurementModel

    pos, nrm, link, pr, fl = squeeze(T_TRUE)
    m = Measurement(pos[~fl], extract_contacts(pos, nrm, link, pr, fl))
    R = T_TRUE[:3, :3]
    for seed in (5, 6, 7):
        res = {}
        for anneal in (0.0, 0.3):
            p = TactileParams(n_particles=1000, collision="off", anneal_ess=anneal, sigma_c=0.0005, sigma_a=0.1)
            pf = ParticleFilter(MeasurementModel(box_sdf, p), p, np.random.default_rng(seed))
            pf.initialise(T_TRUE)
            pf.update(m)
            T, cov = pf.estimate()
            C = R.T @ cov[:3, :3] @ R
            res[anneal] = (pf.ess(), pf.stages, _errors(T, T_TRUE), np.sqrt(np.diag(C)))
        ess0, st0, _, _ = res[0.0]
        ess1, st1, e1, sd1 = res[0.3]
        assert st0 == 1 and ess0 < 10, res
        assert st1 > 1 and ess1 >= 250, res
        assert abs(e1[1]) < 0.003 and 0.006 < sd1[1] < 0.014, res  # y: prior's mean and spread
        assert abs(e1[0]) < 0.001 and sd1[0] < 0.001, res  # x: pinned


def test_measurement_power() -> None:
    from vtbench.tactile.estimator import measurement_power

    t = np.array([0, 25, 50, 75, 175, 1175]) * 1_000_000
    np.testing.assert_allclose(measurement_power(t, 0.25), [0.1, 0.1, 0.1, 0.1, 0.4, 1.0])  # first: median dt
    np.testing.assert_array_equal(measurement_power(t, 0.0), np.ones(6))  # the paper's filter
    assert len(measurement_power(np.zeros(0, np.int64), 0.25)) == 0
    with pytest.raises(Exception, match="measurement_correlation_s"):
        TactileParams(measurement_correlation_s=-1.0)


def test_tempering_slows_a_persistent_bias_along_the_free_axis() -> None:
    """A wedge 6 cm wide at y = 0 narrowing by 1 cm per 10 cm of y, squeezed at y = 0 by
    sensors that all read 1 mm inside it (a persistent model error, as the driver's distal
    estimate gives): the poses that best explain the contacts have the object 2 cm along +y
    (the sensors at its narrower part). Counting 20 samples at 40 Hz as 20 independent
    measurements walks the estimate most of the way there; with a 0.25 s correlation time (2
    measurements) it moves less than half as far."""
    hx, hy, hz = BOX[0] / 2, BOX[1] / 2, BOX[2] / 2
    v = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float) * [hx, hy, hz]
    v[:, 0] *= 1 + v[:, 1] * (0.1 / BOX[0])  # width 6 cm + 0.1 * y
    wedge = trimesh.convex.convex_hull(v)
    sdf = make_sdf("grid", wedge, resolution=0.002, cache=False)
    pos, nrm, link, pr, fl = squeeze(np.eye(4))
    pos = pos.copy()
    pos[fl] -= 0.001 * np.sign(pos[fl, 0])[:, None] * [1.0, 0.0, 0.0]  # contacts 1 mm inside
    pos[fl, 1] *= 0.0  # all at y = 0 (the wedge's nominal width)
    n = 20
    args = (np.arange(n) * 25_000_000, np.repeat(pos[None], n, 0), np.repeat(nrm[None], n, 0), link,
            np.repeat(pr[None], n, 0), np.repeat(fl[None], n, 0), sdf, np.eye(4))
    dy = {}
    for tau in (0.0, 0.25):
        p = TactileParams(n_particles=300, collision="off", measurement_correlation_s=tau)
        dy[tau] = np.mean([track.T_wrist_object[-1][1, 3]
                           for track in (run_tactile_stream(*args, params=p, seed=s) for s in range(3))])
    assert dy[0.0] > 0.01, dy  # walked toward the narrow part
    assert abs(dy[0.25]) < 0.5 * dy[0.0], dy


@pytest.mark.slow
def test_seed_spread_on_a_planned_grasp() -> None:
    """The seed-spread harness on the procedural box (side grasp, 6 s): every run corrects the
    prior (7.1 mm off) to a smaller mean error over the grasp, and the summary is of its runs."""
    from vtbench.bench.tactile import seed_spread

    r = seed_spread("cracker_box", trial_seed=41, duration_s=6.0, filter_seeds=(0, 1), prior_seeds=(1,))
    v = [x["pos_cm"] for x in r["runs"]]
    assert len(v) == 2 and all(0.0 < x < 0.71 for x in v), r
    assert r["mean_cm"] == pytest.approx(np.mean(v)) and r["sd_cm"] == pytest.approx(np.std(v, ddof=1))


def test_process_noise_is_a_random_walk_in_time_not_in_samples(box_sdf) -> None:
    """Over one second the particles spread along the axis the contacts do not see (y, the
    faces' sliding direction) by the same amount at 20 and at 100 Hz: the process sigmas are
    per ``process_interval_s`` of hand time (they were per sample: sqrt(5) = 2.2 times wider at
    100 Hz than at 20 Hz). At the rig's 40 Hz one step is one ``process_interval_s``."""
    from vtbench.tactile.estimator import process_noise_scale

    pos, nrm, link, pr, fl = squeeze(T_TRUE)
    R = T_TRUE[:3, :3]
    p = TactileParams(n_particles=400, collision="off", init_sigma_t=1e-4, init_sigma_r=1e-3)
    spread = {}
    for rate in (20, 100):
        n = rate  # one second
        t = np.arange(n) * int(1e9 / rate)
        sy = []
        for seed in range(3):
            tr = run_tactile_stream(t, np.repeat(pos[None], n, 0), np.repeat(nrm[None], n, 0), link,
                                    np.repeat(pr[None], n, 0), np.repeat(fl[None], n, 0), box_sdf, T_TRUE,
                                    params=p, seed=seed)
            sy.append(np.sqrt((R.T @ tr.cov[-1][:3, :3] @ R)[1, 1]))
        spread[rate] = float(np.mean(sy))
    expected = p.process_sigma_t * np.sqrt(1.0 / p.process_interval_s)  # 3.2 mm after 1 s
    for rate, s in spread.items():
        assert 0.6 * expected < s < 1.5 * expected, (rate, spread, expected)
    assert 0.7 < spread[100] / spread[20] < 1.4, spread
    # the step factor: 1 at 40 Hz, sqrt(dt / 0.025 s) otherwise, the first sample the median's
    np.testing.assert_allclose(process_noise_scale(np.arange(5) * 25_000_000, 0.025), 1.0)
    np.testing.assert_allclose(process_noise_scale(np.array([0, 10_000_000, 20_000_000, 120_000_000]), 0.025),
                               np.sqrt(np.array([10, 10, 10, 100]) / 25.0))


def test_each_sample_draws_from_its_own_stream(box_sdf) -> None:
    """Common random numbers: a step given ``sample_generator(seed, k)`` draws the same numbers
    whatever the filter drew before. Two filters in one state, one of which used more
    progressive-correction stages (more draws) at an earlier sample, take identical steps; with
    one stream for the whole run the extra draws shift every later number."""
    from vtbench.tactile.contacts import extract_contacts
    from vtbench.tactile.filter import ParticleFilter, sample_generator
    from vtbench.tactile.measurement import Measurement, MeasurementModel

    pos, nrm, link, pr, fl = squeeze(T_TRUE)
    m = Measurement(pos[~fl], extract_contacts(pos, nrm, link, pr, fl))
    p = TactileParams(n_particles=300, collision="off")
    sharp = p.replace(sigma_c=0.0005, sigma_a=0.1)  # many stages at sample 0

    def two_filters() -> tuple[ParticleFilter, ParticleFilter]:
        a = ParticleFilter(MeasurementModel(box_sdf, p), p, np.random.default_rng(4))
        b = ParticleFilter(MeasurementModel(box_sdf, sharp), sharp, np.random.default_rng(4))
        for f in (a, b):
            f.initialise(T_TRUE)
            f.step(m, rng=sample_generator(4, 0))
        assert b.stages > a.stages  # b drew more numbers at sample 0
        b.model, b.p = a.model, a.p  # ... and is now put into a's state
        b.q, b.t, b.logw = a.q.copy(), a.t.copy(), a.logw.copy()
        return a, b

    a, b = two_filters()
    for k in (1, 2, 3):
        Ta, ca, _ = a.step(m, rng=sample_generator(4, k))
        Tb, cb, _ = b.step(m, rng=sample_generator(4, k))
        np.testing.assert_array_equal(Ta, Tb)
        np.testing.assert_array_equal(ca, cb)
    a, b = two_filters()
    a.rng, b.rng = sample_generator(4, 1), sample_generator(4, 1)
    a.rng.random(3)  # one stream: the extra draws of sample 0 shift what sample 1 draws
    assert not np.array_equal(a.step(m)[0], b.step(m)[0])
    assert not np.array_equal(sample_generator(4, 1).random(4), sample_generator(4, 2).random(4))
    assert not np.array_equal(sample_generator(4, 1).random(4), sample_generator(5, 1).random(4))
