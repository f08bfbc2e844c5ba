"""`vtbench sweep`: the grid of settings, and the same small sweep giving identical error tables
serially, in 2 local worker processes and on a local Dask cluster."""

from __future__ import annotations

import pytest
from scaleout_factory import local_cluster

from vtbench.errors import VtbenchError
from vtbench.evaluation.config import load_config
from vtbench.evaluation.sweep import _overrides, parse_grid, setting_name


def test_parse_grid_cartesian_product_in_order():
    g = parse_grid(["tactile.n_particles=100, 300,1000", "tactile.sdf_backend=grid,open3d"])
    assert len(g) == 6
    assert g[0] == {"tactile.n_particles": 100, "tactile.sdf_backend": "grid"}
    assert g[1] == {"tactile.n_particles": 100, "tactile.sdf_backend": "open3d"}
    assert g[-1] == {"tactile.n_particles": 1000, "tactile.sdf_backend": "open3d"}
    assert [type(s["tactile.n_particles"]) for s in g] == [int] * 6
    assert parse_grid(["fusion.stale_timeout_s=0.2"]) == [{"fusion.stale_timeout_s": 0.2}]
    assert setting_name(g[0]) == "tactile.n_particles=100,tactile.sdf_backend=grid"


@pytest.mark.parametrize("bad", [[], ["tactile.n_particles"], ["tactile.n_particles= , "]])
def test_parse_grid_rejects(bad):
    with pytest.raises(VtbenchError):
        parse_grid(bad)


@pytest.mark.parametrize(("bad", "needles"), [
    # a setting twice was evaluated twice and tabulated twice (its frames counted double)
    (["vision.ransac_reproj_px=2.0,2.0"], ["'vision.ransac_reproj_px=2.0,2.0'", "2.0 twice"]),
    (["tactile.n_particles=10,10.0"], ["10.0 twice"]),
    # the second axis replaced the first in every setting: two identical settings
    (["tactile.n_particles=10,20", "tactile.n_particles=30"], ["'tactile.n_particles=30'", "same key"]),
    # a grid too large to validate and hold up front (10^6 configs)
    ([f"tactile.n_particles={','.join(map(str, range(1, 1001)))}",
      f"tactile.sigma_c={','.join(str(0.001 * i) for i in range(1, 1001))}"], ["1,000,000 settings", "1000 x 1000"]),
])
def test_parse_grid_refuses_repeats_and_huge_grids(bad, needles):
    with pytest.raises(VtbenchError) as e:
        parse_grid(bad)
    for n in needles:
        assert n in str(e.value), (n, str(e.value))
    assert parse_grid(["tactile.use_input=true,false"]) == [{"tactile.use_input": True}, {"tactile.use_input": False}]


def test_setting_overrides_reach_the_config_with_their_types():
    s = {"tactile.n_particles": 300, "tactile.sdf_backend": "open3d", "tactile.use_input": False,
         "tactile.sigma_c": 0.004}
    cfg = load_config(None, _overrides(s))
    p = cfg.tactile_params()
    assert (p.n_particles, p.sdf_backend, p.use_input, p.sigma_c) == (300, "open3d", False, 0.004)
    with pytest.raises(VtbenchError, match="no_such_key"):
        load_config(None, _overrides({"tactile.no_such_key": 1}))


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    with local_cluster(tmp_path_factory) as cl:
        yield cl


@pytest.mark.slow
def test_same_sweep_serial_workers_dask(tmp_path_factory, tmp_path, cluster):
    import pandas as pd
    from scaleout_factory import EVAL_OVERRIDES, copy_trial, master_trial

    from vtbench.evaluation.sweep import SWEEP_COLUMNS, sweep

    trial = copy_trial(master_trial(tmp_path_factory), tmp_path / "ds" / "trial_a")
    fixed = [o for o in EVAL_OVERRIDES if not o.startswith("tactile.n_particles=")]  # the swept key is not --set
    kw = dict(params=["tactile.n_particles=40,80"], overrides=fixed,
              estimators=["vision", "tactile", "fusion"], runs=1, seed=5)
    serial, cost_s = sweep([trial], **kw)
    workers, cost_w = sweep([trial], workers=2, **kw)
    dask, cost_d = sweep([trial], dask_address=cluster.scheduler_address, **kw)
    assert list(serial["setting"].unique()) == ["tactile.n_particles=40", "tactile.n_particles=80"]
    assert set(serial["estimator"]) == {"vision", "tactile", "fusion"}
    assert set(SWEEP_COLUMNS) <= set(serial.columns)
    assert (serial["n_frames"] > 0).all()
    pd.testing.assert_frame_equal(serial, workers, check_exact=True)
    pd.testing.assert_frame_equal(serial, dask, check_exact=True)
    # the particle count changes the tactile result (the settings really reach the tasks)
    tac = serial[serial["estimator"] == "tactile"]
    assert tac["pos_mean_cm"].iloc[0] != tac["pos_mean_cm"].iloc[1]
    for c in (cost_s, cost_w, cost_d):
        assert list(c["setting"]) == list(serial["setting"].unique())
        assert (c["seconds_per_trial_run"] > 0).all()
    # raw data untouched, nothing written by the sweep into the trial except ground truth
    assert not (trial / "derived" / "metrics.json").exists()


@pytest.mark.slow
def test_sweep_cli_writes_tables_and_plot(tmp_path_factory, tmp_path, capsys):
    import pandas as pd
    from scaleout_factory import EVAL_OVERRIDES, copy_trial, master_trial

    from vtbench.cli.main import main

    copy_trial(master_trial(tmp_path_factory), tmp_path / "ds" / "trial_a")
    out = tmp_path / "sweep"
    sets = [x for o in EVAL_OVERRIDES if not o.startswith("tactile.n_particles=") for x in ("--set", o)]
    assert main(["sweep", str(tmp_path / "ds"), "--param", "tactile.n_particles=40,80", "-e", "vision,tactile",
                 "--out", str(out), "--workers", "2", *sets]) == 0
    t = pd.read_csv(out / "sweep.csv")
    c = pd.read_csv(out / "costs.csv")
    assert len(t) == 4 and len(c) == 2
    assert list(c["setting"]) == ["tactile.n_particles=40", "tactile.n_particles=80"]
    assert list(c["tactile.n_particles"]) == [40, 80]
    assert (out / "error_vs_cost.png").stat().st_size > 1000
    assert f"wrote {out / 'sweep.csv'}" in capsys.readouterr().out.replace("\n", "")
