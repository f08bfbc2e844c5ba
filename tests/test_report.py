"""The report's tables summarise exactly the per-frame errors of the evaluated trials."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from evalfactory import make_evaluated_trial

from vtbench.cli.main import main
from vtbench.report.build import build_report
from vtbench.report.tables import TABLE2_COLUMNS, TABLE3_COLUMNS


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds")
    make_evaluated_trial(root / "cracker_box" / "box-1", "box-1", seed=0)
    make_evaluated_trial(root / "cracker_box" / "box-2", "box-2", seed=1)
    return root


def test_table3_matches_per_frame_errors_and_known_offsets(dataset, tmp_path):
    from vtbench.io.trial import find_trials

    rep = build_report(find_trials(dataset), tmp_path / "rep", figures=False)
    t3 = pd.read_csv(tmp_path / "rep" / "table3.csv")
    assert list(t3.columns) == TABLE3_COLUMNS
    for r in t3.itertuples():
        e = pd.read_csv(dataset / "cracker_box" / r.trial / "derived" / "errors.csv")
        e = e[(e.estimator == r.estimator) & (e.reference == "gt") & e.has_ref & e.has_est]
        assert r.n_frames == len(e) and r.n_runs == 2
        assert np.isclose(r.pos_mean_cm, e.pos_err_m.mean() * 100, atol=1e-4)
        assert np.isclose(r.pos_std_cm, e.pos_err_m.std(ddof=0) * 100, atol=1e-4)
        assert np.isclose(r.rot_mean_deg, e.rot_err_deg.mean(), atol=1e-4)
    by = {(r.trial, r.estimator): r for r in t3.itertuples()}
    # independent truth: the fabricated offsets (vision 2 cm along x; tactile 1 cm and 3 deg; fusion 5 mm)
    assert np.isclose(by["box-1", "vision"].pos_mean_cm, 2.0, atol=1e-4)
    assert np.isclose(by["box-1", "tactile"].pos_mean_cm, 1.0, atol=1e-3)
    assert np.isclose(by["box-1", "tactile"].rot_mean_deg, 3.0, atol=1e-3)
    assert np.isclose(by["box-2", "fusion"].pos_mean_cm, 0.5, atol=1e-4)
    # 30 frames, one without ground truth, 2 runs
    assert by["box-1", "vision"].n_frames == 2 * 29
    assert 0 < by["box-1", "tactile"].n_frames < by["box-1", "vision"].n_frames
    t2 = pd.read_csv(tmp_path / "rep" / "table2.csv")
    assert list(t2.columns) == TABLE2_COLUMNS and np.allclose(t2.pos_cm, 2.5)
    for f in ("table3.md", "table3.tex", "table2.md", "table2.tex", "phases.csv", "nees.csv", "index.html"):
        assert (tmp_path / "rep" / f).is_file()
    assert "\\toprule" in (tmp_path / "rep" / "table3.tex").read_text()
    assert rep.nees is not None


def test_report_cli_with_figures_and_compare(dataset, tmp_path, capsys):
    out = tmp_path / "r1"
    assert main(["report", str(dataset), "--out", str(out)]) == 0
    assert (out / "figures" / "fig5_box-1.png").stat().st_size > 10_000
    assert (out / "figures" / "fig5_box-1.pdf").is_file()
    html = (out / "index.html").read_text()
    assert "fig5_box-1.png" in html and "Table 3" in html
    assert main(["report", str(dataset), "--out", str(tmp_path / "r2"), "--no-figures", "--compare", str(out)]) == 0
    assert "+0.00" in capsys.readouterr().out


def test_report_on_unevaluated_trial_is_one_line(tmp_path, capsys):
    from trialfactory import make_trial

    make_trial(tmp_path / "t")
    assert main(["report", str(tmp_path / "t"), "--out", str(tmp_path / "r")]) == 2
    assert "has not been evaluated" in capsys.readouterr().err


def test_a_failure_late_in_the_report_leaves_the_folder_as_it_was(dataset, tmp_path, monkeypatch):
    """The Fig. 5 writer fails after every table is written: the earlier report in the folder
    (and a file of the user's there) stays byte for byte, and no staging folder is left."""
    import vtbench.report.build as build

    out = tmp_path / "rep"
    build_report(_trials(dataset), out, figures=False)
    (out / "notes.txt").write_text("mine")
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}

    def broken(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(build, "fig5", broken)
    with pytest.raises(OSError, match="disk full"):
        build_report(_trials(dataset), out, figures=True)
    assert {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert [p.name for p in tmp_path.iterdir()] == ["rep"]


def _trials(dataset):
    from vtbench.io.trial import find_trials

    return find_trials(dataset)


def test_a_trial_id_with_url_and_latex_syntax_keeps_its_links_and_tables(tmp_path):
    """A trial id may hold '#', '%', '&', "'" or '|' (a file name): the page's links to its
    Fig. 5 are percent-encoded (a '#' began a fragment: the image was missing) and the LaTeX and
    Markdown tables escape them (an '&' added a column, a '%' commented out the rest of the row)."""
    from evalfactory import make_evaluated_trial

    from vtbench.report.check import missing_links

    tid = "box #3 & 50%'s | {a}"
    ev = make_evaluated_trial(tmp_path / "ds" / "t", tid, n_frames=10, runs=1)
    out = tmp_path / "rep"
    assert main(["report", str(ev), "--out", str(out)]) == 0
    assert (out / "figures" / f"fig5_{tid}.png").is_file()
    assert missing_links(out / "index.html") == []
    tex = (out / "table3.tex").read_text().splitlines()
    row = next(ln for ln in tex if "box" in ln)
    columns = next(ln for ln in tex if r"$\mu$" in ln).count("&")  # the cells of a row
    assert r"box \#3 \& 50\%'s | \{a\} & " in row and row.count("&") - row.count(r"\&") == columns
    assert r"| box #3 & 50%'s \| {a} |" in (out / "table3.md").read_text()
