"""The report page in the paper's layout: Table 3 with trials as rows and estimators as columns
(mean ± std, best cell marked), the phase table pivoted the same way, the summary figure first,
Fig. 5 linked from each row; no missing image or link; and (slow) the page in headless chromium."""

from __future__ import annotations

from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from evalfactory import OFFSETS, make_evaluated_trial

from vtbench.errors import VtbenchError
from vtbench.evaluation import errors as err
from vtbench.evaluation import registry
from vtbench.io.trial import find_trials
from vtbench.report.build import build_report
from vtbench.report.check import missing_links


class _Page(HTMLParser):
    """Tables as lists of rows of (text, class) cells, images and links in document order."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: dict[str, list[list[tuple[str, str]]]] = {}
        self.order: list[str] = []  # "img:<src>" and "table:<class>" in document order
        self.ids: dict[str, str] = {}  # id -> the next img src after it
        self._t: str | None = None
        self._cell: list[str] | None = None
        self._cls = ""
        self._pending_id: str | None = None
        self.links: list[tuple[str, str]] = []  # (href, text) inside tables
        self._a: str | None = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if a.get("id"):
            self._pending_id = a["id"]
        if tag == "table":
            self._t = (a.get("class") or "").replace("t ", "").strip() or "plain"
            self.tables.setdefault(self._t, [])
            self.order.append(f"table:{self._t}")
        elif tag == "tr" and self._t is not None:
            self.tables[self._t].append([])
        elif tag in ("td", "th") and self._t is not None:
            self._cell, self._cls = [], a.get("class") or ""
        elif tag == "img":
            self.order.append(f"img:{a['src']}")
            if self._pending_id:
                self.ids[self._pending_id] = a["src"]
                self._pending_id = None
        elif tag == "a" and self._t is not None:
            self._a = a.get("href")

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None and self._t is not None:
            self.tables[self._t][-1].append(("".join(self._cell).strip(), self._cls))
            self._cell = None
        elif tag == "table":
            self._t = None
        elif tag == "a":
            self._a = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)
            if self._a:
                self.links.append((self._a, data))


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("page")
    ds = root / "ds"
    make_evaluated_trial(ds / "cracker_box" / "box-1", "box-1", seed=0)
    make_evaluated_trial(ds / "cracker_box" / "box-2", "box-2", seed=1)
    out = root / "rep"
    build_report(find_trials(ds), out, figures=True)
    return ds, out


def _page(out: Path) -> _Page:
    p = _Page()
    p.feed((out / "index.html").read_text(encoding="utf-8"))
    return p


def test_table3_has_trials_as_rows_estimators_as_columns_and_best_marked(report):
    ds, out = report
    p = _page(out)
    rows = p.tables["table3"]
    head = [c for c, _ in rows[0]]
    ests = [e for e in ("vision", "tactile", "fusion") if e in OFFSETS]
    assert head == ["object", "trial", *ests, "plot"]
    body = rows[2:]
    assert [r[1][0] for r in body] == ["box-1", "box-2"]  # one row per trial
    for r in body:
        e = pd.read_csv(ds / "cracker_box" / r[1][0] / "derived" / "errors.csv")
        means = {}
        for k, est in enumerate(ests):
            s = err.summarize(registry.get(est).in_window(e[(e.estimator == est) & (e.reference == "gt")]))
            pos_txt, pos_cls = r[2 + 2 * k]
            rot_txt, _ = r[3 + 2 * k]
            assert pos_txt == f"{s['pos_mean_cm']:.2f} ± {s['pos_std_cm']:.2f}"
            assert rot_txt == f"{s['rot_mean_deg']:.2f} ± {s['rot_std_deg']:.2f}"
            means[est] = (s["pos_mean_cm"], pos_cls)
        best = min(means, key=lambda k: means[k][0])
        assert best == "fusion"  # the fabricated offsets: fusion 5 mm, tactile 10 mm, vision 20 mm
        assert [k for k, (_, c) in means.items() if c == "best"] == ["fusion"]


def test_phase_table_pivoted_and_fig5_linked_from_each_row(report):
    _, out = report
    p = _page(out)
    ph = p.tables["phases"]
    assert [c for c, _ in ph[0]] == ["object", "trial", "phase", "vision", "tactile", "fusion"]
    assert [r[2][0] for r in ph[1:]] == ["pre-grasp", "grasp", "release"] * 2
    links = {text: href for href, text in p.links if text == "Fig. 5"}
    assert links  # a link per row
    for href, text in p.links:
        if text == "Fig. 5":
            anchor = href.removeprefix("#")
            trial = anchor.removeprefix("fig5-")
            assert p.ids[anchor] == f"figures/fig5_{trial}.png"


def test_summary_figure_comes_first_and_nothing_is_missing(report):
    _, out = report
    p = _page(out)
    assert p.order[0] == "img:figures/summary.png"  # before any table
    assert p.order.index("img:figures/summary.png") < p.order.index("table:table3")
    assert (out / "figures" / "summary.png").stat().st_size > 10_000
    assert missing_links(out / "index.html") == []


def test_missing_link_is_found(tmp_path, report):
    _, out = report
    page = tmp_path / "index.html"
    page.write_text((out / "index.html").read_text().replace("#fig5-box-2", "#fig5-nope"), encoding="utf-8")
    (tmp_path / "figures").mkdir()
    bad = missing_links(page)
    assert any("figures/summary.png" in b and "missing" in b for b in bad)  # files not copied here
    assert any("no element with id 'fig5-nope'" in b for b in bad)
    with pytest.raises(VtbenchError, match="missing"):
        missing_links(tmp_path / "none.html")


@pytest.mark.slow
def test_page_renders_in_headless_chromium(report, tmp_path):
    """`make report-check` does the same on the demo report."""
    import cv2

    from vtbench.report.check import INSTALL_HINT, screenshot

    try:
        png = screenshot(report[1] / "index.html", tmp_path / "shot.png")
    except VtbenchError as e:
        if "no headless browser" in str(e):
            pytest.skip(INSTALL_HINT)
        raise
    img = cv2.imread(str(png))
    assert img.shape[:2] == (2000, 1280)
    top = img[:700]
    assert (top.std(axis=(0, 1)) > 20).all()  # not a blank page: text, tables and the figure
    # the summary figure's bars in the paper's colours are on screen near the top
    vision_blue = np.array([0x8C, 0x3B, 0x1F])  # BGR of #1f3b8c
    assert (np.abs(top.astype(int) - vision_blue).sum(axis=2) < 40).sum() > 500


def test_eval_warnings_are_listed_before_the_tables(tmp_path):
    """What eval said of a trial (its inputs' gaps, an estimator without a pose) is on the page."""
    import json

    trial = make_evaluated_trial(tmp_path / "ds" / "t1", "t1", seed=2)
    mfile = trial / "derived" / "metrics.json"
    m = json.loads(mfile.read_text())
    m["warnings"] = ["hand/hand.csv: 1 gap(s) longer than 5 x its 25 ms period <here>"]
    mfile.write_text(json.dumps(m))
    out = tmp_path / "rep"
    build_report(find_trials(tmp_path / "ds"), out, figures=False)
    text = (out / "index.html").read_text(encoding="utf-8")
    assert "<h2 id='warnings'>Warnings</h2>" in text
    assert "<li><b>t1</b>: hand/hand.csv: 1 gap(s) longer than 5 x its 25 ms period &lt;here&gt;</li>" in text
    assert text.index("id='warnings'") < text.index("id='table3'")
