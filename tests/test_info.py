"""`vtbench info`: the configuration in force (what `vtbench eval` would use) and unclosed
recordings."""

from __future__ import annotations

import json
import re

from trialfactory import make_trial

from vtbench.cli.main import main
from vtbench.evaluation.config import load_config


def _row(out: str, key: str) -> list[str]:
    line = next(x for x in out.splitlines() if re.search(rf"│\s*{re.escape(key)}\s*│", x))
    return [c.strip() for c in line.split("│")[1:-1]]


def test_info_shows_the_configuration_eval_would_use(tmp_path, capsys):
    cfg_file = tmp_path / "tuned.toml"
    cfg_file.write_text("[eval]\nvision_max_age_s = 0.1\n")
    assert main(["info", "--config", str(cfg_file), "--set", "tactile.n_particles=300"]) == 0
    out = capsys.readouterr().out
    assert _row(out, "n_particles") == ["tactile", "n_particles", "300", "--set"]
    assert _row(out, "vision_max_age_s") == ["eval", "vision_max_age_s", "0.1", "file"]
    assert _row(out, "tactile_max_age_s")[3] == "default"
    cfg = load_config(cfg_file, ["tactile.n_particles=300"])
    assert f"digest {cfg.digest()}" in out  # the digest vtbench eval stamps into metrics.json
    full = cfg.to_dict()
    n_keys = sum(len(v) for v in full.values())
    assert sum(1 for x in out.splitlines() if re.match(r"^│\s*(vision|tactile|fusion|fusion-adaptive|eval|contact|events)\s*│", x)) == n_keys
    assert main(["info"]) == 0
    plain = capsys.readouterr().out
    assert "configuration in force (defaults" in plain and "--set" not in _row(plain, "n_particles")


def test_info_flags_unclosed_recordings(tmp_path, capsys):
    make_trial(tmp_path / "ds" / "sim1", trial_id="sim1")
    rec = make_trial(tmp_path / "ds" / "rec1", trial_id="rec1")
    meta = json.loads((rec / "meta.json").read_text())
    meta["source"] = "record"  # a recording whose recorder never wrote stop / ended_by
    (rec / "meta.json").write_text(json.dumps(meta))
    killed = make_trial(tmp_path / "ds" / "rec2", trial_id="rec2")
    meta = json.loads((killed / "meta.json").read_text())
    meta.update(source="record", status="recording")
    (killed / "meta.json").write_text(json.dumps(meta))
    assert main(["info", str(tmp_path / "ds")]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert any(str(rec) in x and "unclosed recording (no stop event, ended_by is null)" in x for x in lines)
    assert any(str(killed) in x and "record --repair" in x for x in lines)
    assert not any("sim1" in x and "unclosed" in x for x in lines)
    assert lines[-1] == "all trials valid; 2 unclosed recording(s)"


def test_info_checks_every_trial_of_a_dataset(tmp_path, capsys):
    """One broken trial does not hide the others: each invalid trial is named with its problem,
    the valid ones are listed, and the exit status is 2 (as annotate and eval do)."""
    make_trial(tmp_path / "ds" / "good", trial_id="good")
    bad_meta = make_trial(tmp_path / "ds" / "bad_meta", trial_id="bad_meta")
    (bad_meta / "meta.json").write_text("{oops")
    bad_hand = make_trial(tmp_path / "ds" / "bad_hand", trial_id="bad_hand")
    hand = bad_hand / "hand" / "hand.csv"
    hand.write_text(hand.read_text().replace("\n", "\nnot,a,row\n", 1))
    assert main(["info", str(tmp_path / "ds")]) == 2
    cap = capsys.readouterr()
    assert "good" in cap.out and "all trials valid" not in cap.out
    assert re.search(r"invalid .*bad_meta.meta\.json: bad JSON", cap.err.replace("\n", " "))
    assert re.search(r"invalid .*bad_hand.hand.hand\.csv", cap.err.replace("\n", " "))
    assert "2 of 3 trials invalid" in cap.err
