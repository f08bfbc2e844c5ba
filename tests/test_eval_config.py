"""The contact and motion rules as eval settings: ``[contact]`` / ``[events]`` in the config and
``--set``, type-checked, in the digest and the metrics stamp, and read by the trial context."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.trialfactory import default_meta
from vtbench.errors import VtbenchError
from vtbench.evaluation.config import load_config
from vtbench.evaluation.context import TrialContext
from vtbench.evaluation.pipeline import _stamp
from vtbench.io.derived import DerivedStore
from vtbench.io.trial import N_SENSORS, SENSOR_NAMES, TrialWriter, load_trial


def _pressed_trial(root: Path, counts: float) -> Path:
    """3 s at 40 Hz, close command at 0.5 s, sensor f1_2 pressed by ``counts`` from 1 to 2 s."""
    rng = np.random.default_rng(0)
    meta = default_meta()
    k = SENSOR_NAMES.index("f1_2")
    with TrialWriter(root, meta) as w:
        for i in range(3):
            w.add_frame(int(i * 1e9), rng.integers(0, 255, (meta.camera.height, meta.camera.width, 3), dtype=np.uint8))
        for j in range(120):
            t = j / 40
            p = rng.normal(0, 1.0, N_SENSORS)
            p[k] += counts if 1.0 <= t < 2.0 else 0.0
            w.add_hand(int(t * 1e9), 0.0, [0.1, 0.2, 0.3], [0.0, 0.1, 0.0], p, p > 20)
        w.add_event(int(0.5e9), "close_command")
        w.add_event(int(2.5e9), "open_command")
    return root


def test_rules_are_settings_checked_stamped_and_used(tmp_path):
    base = load_config(None)
    c0, m0 = base.grasp_rules(20.0)
    assert c0.threshold == 20.0 and c0.spike_half_window_s == 0.075 and m0.move_rad == 0.05  # threshold 0: the trial's
    cfg = load_config(None, ["contact.threshold=50", "contact.spike_half_window_s=0.05", "events.move_rad=0.08"])
    c, m = cfg.grasp_rules(20.0)
    assert (c.threshold, c.spike_half_window_s, m.move_rad) == (50.0, 0.05, 0.08)
    assert cfg.digest() != base.digest() and cfg.to_dict()["contact"]["spike_half_window_s"] == 0.05
    stamp = _stamp(cfg, ["tactile"], 1, 0)
    assert stamp["contact"]["threshold"] == 50 and stamp["events"]["move_rad"] == 0.08
    for bad, needle in [("contact.min_sensors=1.5", "contact.min_sensors must be an integer"),
                        ("contact.spike_k=-1", "contact.spike_k must be a non-negative"),
                        ("events.start_rad=0.1", "below events.move_rad"),
                        ("contact.hampel=3", "no key 'hampel'")]:
        with pytest.raises(VtbenchError, match=needle):
            load_config(None, [bad])
    f = tmp_path / "c.toml"
    f.write_text('[contact]\nspike_k = "four"\n')
    with pytest.raises(VtbenchError, match=r"c.toml.*contact.spike_k must be a number"):
        load_config(f)
    # the trial context reads its events with the configured rules: 30 counts is a contact at
    # the trial's threshold 20, none at 50
    trial = load_trial(_pressed_trial(tmp_path / "t", 30.0))
    ctx = TrialContext(trial, None, None, DerivedStore.of(trial))  # type: ignore[arg-type]
    t1 = ctx.with_rules(*base.grasp_rules(trial.meta.hand.contact_threshold)).first_contact_ns
    assert t1 is not None and abs(t1 - 1e9) <= 25e6
    assert ctx.with_rules(*cfg.grasp_rules(trial.meta.hand.contact_threshold)).first_contact_ns is None


def test_a_sample_count_key_is_refused_with_its_new_name_and_unit(tmp_path, capsys):
    """The settings that were counts of samples or frames are times now: an old key, in a
    config file or ``--set`` or a table given to the rule itself, fails in one line naming the
    key in seconds and what the old default is in it (exit 2 on the CLI)."""
    from vtbench.cli.main import main
    from vtbench.hand.contact import ContactRule
    from vtbench.vision.params import VisionParams

    f = tmp_path / "old.toml"
    f.write_text("[contact]\nspike_half_window = 3\n")
    with pytest.raises(VtbenchError, match=r"old.toml: contact.spike_half_window \(hand samples\) is now"
                                           r" contact.spike_half_window_s, in seconds \(3 samples at 40 Hz = 0.075 s\)"):
        load_config(f)
    f.write_text("[vision]\nredetect_interval = 10\n")
    with pytest.raises(VtbenchError, match=r"vision.redetect_interval \(camera frames\) is now vision.redetect_interval_s"):
        load_config(f)
    with pytest.raises(VtbenchError, match=r"--set vision.redetect_interval=5: .*redetect_interval_s, in seconds"):
        load_config(None, ["vision.redetect_interval=5"])
    with pytest.raises(VtbenchError, match="is now contact.spike_half_window_s"):
        ContactRule.from_dict({"spike_half_window": 3})
    with pytest.raises(VtbenchError, match="is now vision.redetect_interval_s"):
        VisionParams.from_dict({"redetect_interval": 10})
    assert main(["info", "--set", "contact.spike_half_window=3"]) == 2
    out = capsys.readouterr()
    lines = [ln for ln in (out.out + out.err).splitlines() if ln.strip()]
    assert lines == ["vtbench: error: --set contact.spike_half_window=3: contact.spike_half_window (hand samples) is"
                     " now contact.spike_half_window_s, in seconds (3 samples at 40 Hz = 0.075 s): rename the key and"
                     " give the time"]


def test_a_stamp_from_before_the_seconds_reads_its_window_at_the_trials_rate():
    """``metrics.json`` written before the change stamps ``spike_half_window`` in samples: the
    report reads it as that many of the trial's own samples (3 at 40 Hz, 3 at 10 Hz too)."""
    from vtbench.evaluation.config import stamped_rules
    from vtbench.hand.contact import spike_samples

    for rate in (40.0, 10.0):
        t = np.round(np.arange(200) / rate * 1e9).astype(np.int64)
        c, _ = stamped_rules({"threshold": 0.0, "spike_half_window": 3}, {}, 20.0, t)
        assert spike_samples(c, 1.0 / rate) == 3 and c.threshold == 20.0
    c, _ = stamped_rules({"spike_half_window_s": 0.075}, {}, 20.0, t)
    assert c.spike_half_window_s == 0.075
