"""Scale-out: ``map_tasks`` gives the same results serially, in local worker processes and as
tasks on a local Dask cluster; ``vtbench eval --dask`` gives the metrics of a serial eval."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from scaleout_factory import local_cluster

from vtbench.errors import VtbenchError
from vtbench.evaluation.distributed import Unit, critical_path, map_tasks, run_units
from vtbench.evaluation.registry import default_names

distributed = pytest.importorskip("distributed")


def seeded_task(item: tuple[int, int]) -> dict[str, float]:
    """A pure, seeded computation: what a trial evaluation is to the task layer."""
    seed, n = item
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 3))
    return {"seed": seed, "sum": float(x.sum()), "norm": float(np.linalg.norm(x)), "pid_free": n * 2}


def failing_task(item: int) -> int:
    if item == 2:
        raise ValueError("task 2 fails")
    return item


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A local Dask cluster of 2 worker processes on 127.0.0.1; functions of this test module
    are shipped by value (the workers cannot import the tests folder). The workers get the
    tests' VTBENCH_HOME (this fixture starts before the per-test home is set) so that they
    share this process's caches."""
    import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        with local_cluster(tmp_path_factory) as cl:
            yield cl
    finally:
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])

ITEMS = [(s, 50 + 10 * s) for s in range(6)]
EXPECTED = {s: seeded_task((s, n)) for s, n in ITEMS}  # computed here, independently of map_tasks


def _collect(pairs) -> dict[int, dict[str, float]]:
    out = {}
    for item, res in pairs:
        assert res["seed"] == item[0]  # results are paired with their own item
        out[item[0]] = res
    return out


def test_serial_in_order():
    pairs = list(map_tasks(seeded_task, ITEMS))
    assert [p[0] for p in pairs] == ITEMS
    assert _collect(pairs) == EXPECTED


def test_local_processes_identical():
    assert _collect(map_tasks(seeded_task, ITEMS, workers=2)) == EXPECTED


def test_local_cluster_identical(cluster):
    got = _collect(map_tasks(seeded_task, ITEMS, dask_address=cluster.scheduler_address))
    assert got == EXPECTED
    assert len(got) == len(ITEMS)


def test_task_error_reaches_the_client(cluster):
    with pytest.raises(ValueError, match="task 2 fails"):
        list(map_tasks(failing_task, [1, 2, 3], dask_address=cluster.scheduler_address))
    with pytest.raises(ValueError, match="task 2 fails"):
        list(map_tasks(failing_task, [1, 2, 3], workers=2))


# --------------------------------------------------------------------------------------------
# run_units: a graph of units, each fed its dependencies' results


def chain_task(seed: int, upstream: float) -> float:
    """A seeded unit that depends on an upstream value (what tactile is to vision)."""
    return float(np.random.default_rng(seed).normal() + 2.0 * upstream)


def failing_unit(x: int) -> int:
    raise VtbenchError(f"unit {x} cannot run")


def _graph(n: int = 4) -> list[Unit]:
    """Per chain i: a -> b -> c, and one sink over every chain's c (a trial's runs and errors)."""
    units = []
    for i in range(n):
        units.append(Unit(("a", i), chain_task, lambda r, i=i: (i, 0.0), cost=3.0 + i))
        units.append(Unit(("b", i), chain_task, lambda r, i=i: (100 + i, r[("a", i)]), deps=(("a", i),)))
        units.append(Unit(("c", i), chain_task, lambda r, i=i: (200 + i, r[("b", i)]), deps=(("b", i),)))
    units.append(Unit("sink", sum_task, lambda r: (sorted(r.values()),), deps=tuple(("c", i) for i in range(n))))
    return units


def sum_task(values: list[float]) -> float:
    return float(sum(values))


def _expected_graph(n: int = 4) -> dict:
    """The same graph's results computed directly, by hand-written chains."""
    out: dict = {}
    for i in range(n):
        out[("a", i)] = chain_task(i, 0.0)
        out[("b", i)] = chain_task(100 + i, out[("a", i)])
        out[("c", i)] = chain_task(200 + i, out[("b", i)])
    out["sink"] = sum(sorted(out[("c", i)] for i in range(n)))
    return out


def _run_graph(**kw) -> tuple[dict, list]:
    got: dict = {}
    order: list = []

    def done(u, value, error):
        assert error is None and u.key not in got
        assert all(d in got for d in u.deps)  # reported after everything it needed
        got[u.key] = value

    run_units(_graph(), done, on_start=lambda u: order.append(u.key), **kw)
    return got, order


def test_units_serial_workers_and_cluster_identical(cluster):
    want = _expected_graph()
    serial, order = _run_graph()
    assert serial == want
    assert _run_graph(workers=2)[0] == want
    assert _run_graph(dask_address=cluster.scheduler_address)[0] == want
    # longest chain first: the costliest root starts first, and each chain runs in order
    assert order[0] == ("a", 3)
    for i in range(4):
        assert order.index(("a", i)) < order.index(("b", i)) < order.index(("c", i)) < order.index("sink")


def test_critical_path_is_cost_plus_the_costliest_chain_after():
    units = [Unit("x", sum_task, lambda r: ([],), cost=1.0), Unit("y", sum_task, lambda r: ([],), deps=("x",), cost=5.0),
             Unit("z", sum_task, lambda r: ([],), deps=("x",), cost=2.0), Unit("w", sum_task, lambda r: ([],), deps=("z",), cost=1.0)]
    assert critical_path(units) == {"x": 6.0, "y": 5.0, "z": 3.0, "w": 1.0}
    with pytest.raises(ValueError, match="cycle"):
        critical_path([Unit("p", sum_task, lambda r: ([],), deps=("q",)), Unit("q", sum_task, lambda r: ([],), deps=("p",))])


def test_lower_group_first_then_costliest_chain():
    """Two chains per group: group 0's units start before group 1's whenever both are ready."""
    units = []
    for g in (1, 0):
        units.append(Unit(("a", g), sum_task, lambda r: ([],), cost=1.0 + 10 * g, group=g))
        units.append(Unit(("b", g), sum_task, lambda r: ([],), cost=5.0, group=g))
        units.append(Unit(("c", g), sum_task, lambda r, g=g: ([],), deps=(("a", g),), cost=1.0, group=g))
    order: list = []
    run_units(units, lambda u, v, e: None, on_start=lambda u: order.append(u.key))
    assert order == [("b", 0), ("a", 0), ("c", 0), ("a", 1), ("b", 1), ("c", 1)]


@pytest.mark.parametrize("workers", [1, 2])
def test_a_failed_unit_fails_its_dependents_only(workers):
    units = [Unit("bad", failing_unit, lambda r: (7,)), Unit("after", sum_task, lambda r: ([1.0],), deps=("bad",)),
             Unit("other", sum_task, lambda r: ([2.0],))]
    seen: dict = {}
    run_units(units, lambda u, v, e: seen.__setitem__(u.key, (v, e)), workers=workers)
    assert seen == {"bad": (None, "unit 7 cannot run"), "after": (None, "unit 7 cannot run"), "other": (2.0, None)}


def test_bad_arguments():
    with pytest.raises(VtbenchError, match="--workers"):
        list(map_tasks(seeded_task, ITEMS, workers=0))
    with pytest.raises(VtbenchError, match="127.0.0.1:9"):
        list(map_tasks(seeded_task, ITEMS, dask_address="tcp://127.0.0.1:9", connect_timeout_s=1.0))
    assert list(map_tasks(seeded_task, [], workers=2)) == []


# --------------------------------------------------------------------------------------------
# vtbench eval --dask on a real synthetic trial


def _comparable(metrics: dict) -> dict:
    """Metrics without the run times (which differ between runs by nature)."""
    return {k: v for k, v in metrics.items() if k not in ("stage_seconds", "stage_cpu_seconds", "realtime_factor")}


@pytest.mark.slow
def test_eval_on_dask_equals_serial(tmp_path_factory, tmp_path, cluster, capsys):
    import json

    from scaleout_factory import EVAL_OVERRIDES, copy_trial, master_trial

    from vtbench.cli.main import main

    src = master_trial(tmp_path_factory)
    a = copy_trial(src, tmp_path / "serial" / "trial_a")
    b = copy_trial(src, tmp_path / "dask" / "trial_a")
    sets = [x for o in EVAL_OVERRIDES for x in ("--set", o)]
    assert main(["eval", str(a), "--runs", "2", "--json", *sets]) == 0
    serial = json.loads(capsys.readouterr().out)
    assert main(["eval", str(b), "--runs", "2", "--json", "--dask", cluster.scheduler_address, *sets]) == 0
    dask = json.loads(capsys.readouterr().out)
    (ms,), (md,) = serial.values(), dask.values()
    assert set(ms["estimators"]) == set(default_names())
    assert ms["estimators"]["vision"]["vs_gt"]["n_frames"] > 0
    assert _comparable(ms) == _comparable(md)
    _same_derived_files(a, b, runs=2)  # the files the client wrote are the same too


def _same_derived_files(a, b, runs: int) -> None:
    """Per-frame errors, every run's estimates and the ground truth of trials ``a`` and ``b``."""
    import pandas as pd

    pd.testing.assert_frame_equal(pd.read_csv(a / "derived/errors.csv"), pd.read_csv(b / "derived/errors.csv"))
    rels = [f"derived/estimates/{est}/run_{k}.csv" for est in default_names() for k in range(runs)]
    for rel in [*rels, "derived/groundtruth/groundtruth.csv"]:
        assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel


@pytest.mark.slow
def test_eval_units_on_workers_equal_serial(tmp_path_factory, tmp_path):
    """Two trials x 2 runs as units on 2 worker processes (ground truth made there too) write
    the same errors, metrics and estimates as a serial eval."""
    import json
    import shutil

    from scaleout_factory import EVAL_OVERRIDES, copy_trial, master_trial

    from vtbench.cli.main import main

    src = master_trial(tmp_path_factory)
    sets = [x for o in EVAL_OVERRIDES for x in ("--set", o)]
    for mode in ("serial", "workers"):
        for name in ("trial_a", "trial_b"):
            t = copy_trial(src, tmp_path / mode / name)
            if name == "trial_b":
                shutil.rmtree(t / "derived")  # annotated by the evaluation (a unit of its own)
                meta = json.loads((t / "meta.json").read_text())  # trial ids are unique in a dataset
                (t / "meta.json").write_text(json.dumps({**meta, "trial_id": name}))
        extra = ["--workers", "2"] if mode == "workers" else []
        assert main(["eval", str(tmp_path / mode), "--runs", "2", *extra, *sets]) == 0
    for name in ("trial_a", "trial_b"):
        a, b = tmp_path / "serial" / name, tmp_path / "workers" / name
        ma, mb = (json.loads((t / "derived/metrics.json").read_text()) for t in (a, b))
        assert ma["estimators"]["vision"]["vs_gt"]["n_frames"] > 0
        assert _comparable(ma) == _comparable(mb)
        _same_derived_files(a, b, runs=2)
