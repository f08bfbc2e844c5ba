"""Robust contact detection and grasp events, on hand streams built here with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from vtbench.errors import VtbenchError
from vtbench.hand.contact import ContactRule, _follow, detect_contacts, drop_short_runs, hampel
from vtbench.hand.events import MotionRule, grasp_contacts, grasp_events, infer_commands, phase_of
from vtbench.hand.reflex import sensor_index as sensor_index_of
from vtbench.io.trial import N_SENSORS, Event, HandStream

RATE_HZ = 40.0
CLOSE_S, CONTACT_S, OPEN_S, END_S = 3.0, 3.5, 7.0, 9.0
PALM = sensor_index_of("palm_4")


def _stream(seed: int = 0, drift_sensor: int | None = None, spikes: list[tuple[float, int, float]] = ()) -> HandStream:
    """A grasp: fingers close at CLOSE_S (3 rad/s up to 1.2 rad), two finger sensors pressed
    from CONTACT_S to OPEN_S (60 counts), fingers open at OPEN_S. Integer pressures with
    per-sensor offsets in [-5, 1] and +-1 count noise, as the driver's example recording shows."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, END_S, 1.0 / RATE_HZ)
    a = np.clip((t - CLOSE_S) * 3.0, 0.0, 1.2)
    a = np.where(t >= OPEN_S, np.clip(1.2 - (t - OPEN_S) * 3.0, 0.0, 1.2), a)
    prox = np.repeat(np.minimum(a, 0.9)[:, None], 3, axis=1)
    dist = np.repeat(np.maximum(a - 0.9, 0.0)[:, None], 3, axis=1)
    p = rng.integers(-5, 2, N_SENSORS)[None, :] + rng.integers(-1, 2, (len(t), N_SENSORS))
    p = p.astype(float)
    pressed = (t >= CONTACT_S) & (t < OPEN_S)
    for name in ("f1_3", "f2_3"):
        p[pressed, sensor_index_of(name)] += 60.0
    if drift_sensor is not None:
        p[:, drift_sensor] += np.round(30.0 * t / END_S)
    for at_s, n, value in spikes:
        k = int(round(at_s * RATE_HZ))
        p[k:k + n, PALM] = value
    return HandStream(
        t_ns=np.round(t * 1e9).astype(np.int64), preshape=np.zeros(len(t)), proximal=prox, distal=dist,
        pressure=p, contact=p > 20.0,
    )


def _recorded() -> list[Event]:
    return [Event(0, "start"), Event(int(CLOSE_S * 1e9), "close_command"), Event(int(OPEN_S * 1e9), "open_command")]


def test_hampel_removes_spikes_and_bursts_keeps_steps() -> None:
    x = np.zeros((40, 3))
    x[10, 0] = 5000.0  # a bad I2C read
    x[20:23, 1] = 900.0  # a 3-sample burst
    x[25:, 2] = 60.0  # a press: a step that stays
    y, out = hampel(x, 3, 4.0, 10.0)
    assert np.all(y[:, 0] == 0) and np.all(y[:, 1] == 0)
    np.testing.assert_array_equal(y[:, 2], x[:, 2])
    assert out[:, 0].sum() == 1 and out[:, 1].sum() == 3 and out[:, 2].sum() == 0


def test_drop_short_runs() -> None:
    m = np.array([0, 1, 1, 0, 1, 1, 1, 1, 0, 1], bool)[:, None]
    np.testing.assert_array_equal(drop_short_runs(m, 3)[:, 0], [0, 0, 0, 0, 1, 1, 1, 1, 0, 0])


def test_press_found_drift_and_spikes_not() -> None:
    drift = sensor_index_of("f3_1")
    h = _stream(drift_sensor=drift, spikes=[(CLOSE_S - 0.8, 1, 4000.0), (1.0, 3, 800.0)])
    det = detect_contacts(h.t_ns, h.pressure, ContactRule(), quiet_until_ns=int(CLOSE_S * 1e9))
    t = h.t_ns / 1e9
    inside = (t >= CONTACT_S) & (t < OPEN_S)
    f13, f23 = sensor_index_of("f1_3"), sensor_index_of("f2_3")
    assert det.contact[inside][:, [f13, f23]].all()
    assert not det.contact[~inside][:, [f13, f23]].any()
    assert not det.contact[:, drift].any(), "a +30 thermal drift is not a contact"
    assert h.contact[:, drift].any(), "...although the driver's own flag calls it one"
    assert not det.contact[:, PALM].any() and det.spikes[PALM] == 4
    assert det.touching[inside].all() and not det.touching[t < CONTACT_S].any()


def test_drift_during_a_press_is_taken_out_of_its_force() -> None:
    """+30 counts of linear drift on a pressed cell: the causal baseline, frozen over the press,
    leaves up to 13 counts of it in the force; moved towards the readings after the release, the
    force is the press's 60 counts to the noise (+-1 count, the drift rounded to counts)."""
    s = sensor_index_of("f1_3")
    h = _stream(drift_sensor=s)
    t = h.t_ns / 1e9
    inside = (t >= CONTACT_S + 0.1) & (t < OPEN_S)
    for bridge, tol in ((False, None), (True, 3.0)):
        det = detect_contacts(h.t_ns, h.pressure, ContactRule(bridge_presses=bridge),
                              quiet_until_ns=int(CLOSE_S * 1e9), released_ns=int(OPEN_S * 1e9))
        force = (det.filtered - det.baseline)[inside, s]
        assert det.contact[inside, s].all()
        if tol is None:
            assert force.max() - 60.0 > 10.0
        else:
            err = np.abs(force - 60.0)
            assert err.max() <= tol and err.mean() <= 1.0, (err.max(), err.mean())
    # with no readings after the release there is nothing to bridge to: the causal baseline
    cut = t < OPEN_S + 1.3
    det = detect_contacts(h.t_ns[cut], h.pressure[cut], ContactRule(), quiet_until_ns=int(CLOSE_S * 1e9),
                          released_ns=int(OPEN_S * 1e9))
    ref = detect_contacts(h.t_ns[cut], h.pressure[cut], ContactRule(bridge_presses=False),
                          quiet_until_ns=int(CLOSE_S * 1e9))
    np.testing.assert_array_equal(det.baseline, ref.baseline)


def test_a_load_left_after_the_release_is_not_taken_for_drift() -> None:
    """The object rests on a finger cell after the release (+35 counts to the end of the
    stream): that is not drift, so the cell keeps its frozen baseline and stays in contact for
    the whole press; a bridge to the loaded reading would end the contact half way."""
    h = _stream()
    p = h.pressure.copy()
    s = sensor_index_of("f3_3")
    t = h.t_ns / 1e9
    p[t >= CONTACT_S, s] += 35.0
    inside = (t >= CONTACT_S + 0.1) & (t < OPEN_S)
    det = detect_contacts(h.t_ns, p, ContactRule(), quiet_until_ns=int(CLOSE_S * 1e9), released_ns=int(OPEN_S * 1e9))
    assert det.contact[inside, s].all()
    # a cell that unloads at the release keeps its force
    f13 = sensor_index_of("f1_3")
    assert np.abs((det.filtered - det.baseline)[inside, f13] - 60.0).max() <= 3.0
    # what a bridge to the loaded reading would do
    last = t >= t[-1] - 0.5
    quiet = (t >= CLOSE_S - 0.5) & (t < CLOSE_S)
    base, _ = _follow(t - t[0], det.filtered, np.median(det.filtered[quiet], axis=0), 20.0, 10.0, 5.0,
                      (np.median(det.filtered[last], axis=0), float(np.mean(t[last] - t[0]))))
    assert not ((det.filtered - base)[inside, s] > 20.0).all()


def test_saturated_press_is_contact_and_constant_cell_reported() -> None:
    h = _stream()
    p = h.pressure.copy()
    s = sensor_index_of("f1_3")
    p[:, s] = np.minimum(p[:, s], 40.0)  # the ADC clips the press
    dead = sensor_index_of("palm_0")
    p[:, dead] = -3.0
    det = detect_contacts(h.t_ns, p, ContactRule(), quiet_until_ns=int(CLOSE_S * 1e9))
    t = h.t_ns / 1e9
    assert det.contact[(t >= CONTACT_S) & (t < OPEN_S), s].all()
    assert det.constant[dead] and not det.contact[:, dead].any()


def test_commands_inferred_from_finger_motion() -> None:
    h = _stream()
    t_close, t_open, how = infer_commands(h, MotionRule())
    assert t_close is not None and t_open is not None
    assert abs(t_close / 1e9 - CLOSE_S) <= 1.0 / RATE_HZ + 1e-9, how
    assert abs(t_open / 1e9 - OPEN_S) <= 1.0 / RATE_HZ + 1e-9, how


def test_no_motion_no_commands() -> None:
    h = _stream()
    still = HandStream(h.t_ns, h.preshape, np.zeros_like(h.proximal), np.zeros_like(h.distal), h.pressure, h.contact)
    assert infer_commands(still, MotionRule())[:2] == (None, None)


@pytest.mark.parametrize("burst", [1, 3])
def test_spurious_palm_contact_before_closing_changes_nothing(burst: int) -> None:
    clean, _ = grasp_events(_stream(), _recorded(), ContactRule(), MotionRule())
    noisy_stream = _stream(spikes=[(CLOSE_S - 0.8, burst, 120.0)])
    assert noisy_stream.contact.any(axis=1).argmax() < clean.first_contact_ns / 1e9 * RATE_HZ - 20
    for recorded in (_recorded(), []):
        noisy, det = grasp_events(noisy_stream, recorded, ContactRule(), MotionRule())
        assert noisy.first_contact_ns == clean.first_contact_ns
        assert not grasp_contacts(noisy_stream.t_ns, det, noisy)[:, PALM].any()


def test_recorded_and_inferred_agree() -> None:
    h = _stream()
    rec, _ = grasp_events(h, _recorded(), ContactRule(), MotionRule())
    inf, _ = grasp_events(h, [Event(0, "start")], ContactRule(), MotionRule())
    assert (rec.source, inf.source) == ("recorded", "inferred")
    assert rec.first_contact_ns == inf.first_contact_ns == int(round(CONTACT_S * 1e9))
    assert abs(inf.open_command_ns - rec.open_command_ns) <= 25_000_000
    assert rec.contact_lost_ns is not None and rec.contact_lost_ns >= rec.open_command_ns


def test_phase_of() -> None:
    h = _stream()
    ev, _ = grasp_events(h, _recorded(), ContactRule(), MotionRule())
    ph = phase_of(np.array([0, int(3.6e9), int(8e9)]), ev)
    assert list(ph) == ["pre-grasp", "grasp", "release"]


def test_bad_rule_values() -> None:
    with pytest.raises(VtbenchError, match="contact.threshold"):
        ContactRule(threshold=0.0)
    with pytest.raises(VtbenchError, match="unknown contact setting"):
        ContactRule.from_dict({"treshold": 20})
    with pytest.raises(VtbenchError, match="start_rad"):
        MotionRule(start_rad=0.1, move_rad=0.05)
