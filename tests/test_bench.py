"""`vtbench bench`: the aggregator's figures, unavailable sections, one-core pinning and the JSON
file. Tests check keys and that figures are positive numbers, never timing thresholds."""

from __future__ import annotations

import json
import math
import os

import pytest

from vtbench.bench import run as bench_run
from vtbench.cli.main import main
from vtbench.errors import VtbenchError


def test_flatten_nested_numbers_only():
    import numpy as np

    got = bench_run.flatten("x", {"a": 1, "b": {"c": 2.5, "d": np.float32(0.5), "e": "text"}, "f": True,
                                  "g": [1, 2], "h": np.bool_(False)})
    assert got == {"x.a": 1.0, "x.b.c": 2.5, "x.b.d": 0.5, "x.f": 1.0, "x.h": 0.0}


def test_parse_sections():
    assert bench_run.parse_sections(None) == list(bench_run.SECTIONS)
    assert bench_run.parse_sections("all") == list(bench_run.SECTIONS)
    assert bench_run.parse_sections("render, pf") == ["pf", "render"]  # canonical order
    with pytest.raises(VtbenchError, match="nope"):
        bench_run.parse_sections("pf,nope")
    assert "memory" not in bench_run.parse_sections(None)  # tens of minutes: only when named
    assert bench_run.parse_sections("memory,pf") == ["pf", "memory"]


@pytest.mark.skipif(not os.path.isfile("/proc/self/status"), reason="VmHWM of /proc (Linux)")
def test_child_peak_rss_is_the_childs_own(tmp_path):
    """`vtbench --help` in a child reads tens of MB although this process holds 400 MB more
    (Linux carries the parent's high-water mark into a child's ru_maxrss); a failing child is a
    one-line error."""
    import numpy as np

    big = np.ones(400 * 2**20 // 8)  # this process: +400 MB resident
    small = bench_run.child_peak_rss_mb(["--help"])
    assert 10.0 < small < 350.0 and big.sum() > 0
    with pytest.raises(VtbenchError, match="exited with 2"):
        bench_run.child_peak_rss_mb(["eval", str(tmp_path / "missing")])


def test_target_met():
    assert bench_run.target_met({"eval_rtf": 0.5}, "eval_rtf") is True
    assert bench_run.target_met({"eval_rtf": 1.5}, "eval_rtf") is False
    assert bench_run.target_met({"vision.track_fps": 31.0}, "vision.track_fps") is True
    assert bench_run.target_met({}, "pf.grid.1000") is None


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="Linux CPU affinity")
def test_one_core_pins_every_thread_and_restores():
    import threading

    before = os.sched_getaffinity(0)
    seen: dict[str, set[int]] = {}
    stop = threading.Event()

    def worker() -> None:  # a thread started before pinning (like a library's thread pool)
        while not stop.wait(0.01):
            seen["worker"] = os.sched_getaffinity(0)

    t = threading.Thread(target=worker)
    t.start()
    try:
        with bench_run.one_core(True) as cpu:
            assert cpu in before
            assert os.sched_getaffinity(0) == {cpu}
            stop.wait(0.1)
            assert seen["worker"] == {cpu}
        stop.wait(0.1)
        assert os.sched_getaffinity(0) == before
        assert seen["worker"] == before
    finally:
        stop.set()
        t.join()


def test_broken_or_missing_section_is_unavailable_not_faked(monkeypatch):
    def broken(ctx):
        raise RuntimeError("backend exploded\nsecond line")

    monkeypatch.setitem(bench_run.SECTION_FUNCS, "hand", broken)
    monkeypatch.setitem(bench_run.SECTION_FUNCS, "objects", bench_run._generic("no_such_area_module"))
    res = bench_run.run_bench(quick=True, sections=["hand", "objects"], pin=False)
    assert res.unavailable["hand"] == "RuntimeError: backend exploded"
    assert res.unavailable["objects"].startswith("ModuleNotFoundError") and "no_such_area_module" in res.unavailable["objects"]
    assert not any(k.startswith(("hand.", "objects.", "mem.hand")) for k in res.figures)
    assert res.figures["peak_rss_mb"] > 0
    out = res.to_json()
    assert out["unavailable"] == res.unavailable
    assert out["targets"]["eval_rtf"]["met"] is None


def test_cli_json_machine_info_and_figures(tmp_path, capsys):
    p = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--only", "hand", "--json", str(p)]) == 0
    d = json.loads(p.read_text())
    for k in ("hand.sensors_batch_states_per_s", "hand.collision_boxes_batch_states_per_s", "peak_rss_mb",
              "mem.hand.peak_rss_mb"):
        assert isinstance(d[k], float) and d[k] > 0 and math.isfinite(d[k]), k
    m = d["machine"]
    for k in ("cpu_model", "cpu_count", "numpy", "open3d", "cv2", "git_commit", "thread_env"):
        assert k in m
    assert m["cpu_count"] >= 1
    assert d["settings"]["quick"] is True and d["settings"]["sections"] == ["hand"]
    assert set(d["targets"]) == {"pf.grid.1000", "vision.track_fps", "eval_rtf", "pf.grid.1000.cpu", "pf.grid.10000.cpu",
                                 "eval_rtf_cpu", "eval_rtf_cpu.annotate"}
    assert "hand.sensors_batch_states_per_s" in capsys.readouterr().out


def test_cli_rejects_bad_options(tmp_path, capsys):
    assert main(["bench", "--only", "gpu"]) == 2
    assert "gpu" in capsys.readouterr().err
    assert main(["bench", "--quick", "--only", "hand", "--duration", "0"]) == 2


REQUIRED = ["vision.detect_ms", "vision.track_fps", "render_fps", "eval_rtf", "peak_rss_mb"]


@pytest.mark.slow
def test_quick_run_has_every_headline_figure(tmp_path):
    """The whole quick smoke run: every required key present, a positive finite number."""
    p = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--only", "pf,vision,render,eval", "--json", str(p)]) == 0
    d = json.loads(p.read_text())
    assert d["unavailable"] == {}, d["unavailable"]
    keys = REQUIRED + [f"pf.{b}.{n}" for b in bench_run.BACKENDS for n in bench_run.PF_N_QUICK]
    keys += [f"pf.{b}.{n}.ratio_to_fcl" for b in bench_run.BACKENDS for n in bench_run.PF_N_QUICK]
    for k in keys:
        assert isinstance(d.get(k), float) and d[k] > 0 and math.isfinite(d[k]), (k, d.get(k))
    assert d["pf.fcl.100.ratio_to_fcl"] == pytest.approx(1.0)
    stages = [k for k in d if k.startswith("eval_rtf.")]
    assert {"eval_rtf.vision", "eval_rtf.tactile", "eval_rtf.fusion", "eval_rtf.fusion-adaptive"} <= set(stages)
    # the per-stage factors add up to the total (the remainder is loading and errors)
    parts = sum(d[f"eval_rtf.{s}"] for s in (*bench_run.ESTIMATORS, "other"))
    assert parts == pytest.approx(d["eval_rtf"], rel=1e-6)
