"""Check a report page as a reader gets it: every ``src``/``href`` of ``index.html`` resolves (a
file in the report folder, or an ``#anchor`` on the page), and the page renders in a real
headless browser (Debian's ``chromium``), saved as a screenshot.

``python -m vtbench.report.check REPORT/index.html [--screenshot OUT.png]`` (``make report-check``).
Exit status 0 when everything resolves and the screenshot was taken, 2 otherwise (one line each).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

from vtbench.errors import VtbenchError

BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
INSTALL_HINT = ("no headless browser found (tried chromium, chromium-browser, google-chrome); install Debian's: "
                "sudo apt-get update && sudo apt-get install -y chromium")
WINDOW = (1280, 2000)


class _Links(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.refs: list[tuple[str, str, str]] = []  # (tag, attribute, value)
        self.ids: set[str] = set()

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        for k, v in attrs:
            if k == "id" and v:
                self.ids.add(v)
            if k in ("src", "href") and v is not None:
                self.refs.append((tag, k, v))


def missing_links(index_html: str | Path) -> list[str]:
    """Every ``src``/``href`` of the page that does not resolve: a relative file missing from
    the report folder, or an ``#anchor`` with no element of that id. Remote URLs are not
    followed (the page is meant to work from disk). Returns one description per problem."""
    index_html = Path(index_html)
    if not index_html.is_file():
        raise VtbenchError("report page is missing", index_html)
    p = _Links()
    p.feed(index_html.read_text(encoding="utf-8"))
    root = index_html.parent
    bad = []
    for tag, attr, v in p.refs:
        u = urlsplit(v)
        if u.scheme in ("http", "https", "mailto"):
            continue
        if u.scheme not in ("", "file"):
            bad.append(f"<{tag} {attr}='{v}'>: unexpected scheme")
            continue
        if not u.path:
            if u.fragment and u.fragment not in p.ids:
                bad.append(f"<{tag} {attr}='{v}'>: no element with id {u.fragment!r}")
            continue
        target = Path(unquote(u.path)) if u.scheme == "file" else root / unquote(u.path)
        if not target.is_file():
            bad.append(f"<{tag} {attr}='{v}'>: file {target} is missing")
    return bad


def find_browser() -> str:
    for b in BROWSERS:
        path = shutil.which(b)
        if path:
            return path
    raise VtbenchError(INSTALL_HINT)


def screenshot(index_html: str | Path, out_png: str | Path, *, window: tuple[int, int] = WINDOW,
               timeout_s: float = 180.0) -> Path:
    """Render the page in headless chromium and save a ``window``-sized PNG screenshot. The
    browser runs with a throw-away profile and every background network feature off."""
    index_html = Path(index_html).resolve()
    out_png = Path(out_png).resolve()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    browser = find_browser()
    with tempfile.TemporaryDirectory(prefix="vtbench-chromium-") as profile:
        cmd = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
               "--disable-background-networking", "--disable-component-update", "--disable-sync",
               "--hide-scrollbars", f"--user-data-dir={profile}", f"--screenshot={out_png}",
               f"--window-size={window[0]},{window[1]}", index_html.as_uri()]
        try:
            r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise VtbenchError(f"headless browser did not finish within {timeout_s:.0f} s", index_html) from None
    if r.returncode != 0 or not out_png.is_file():
        tail = " ".join((r.stderr or "").split())[-200:]
        raise VtbenchError(f"headless browser failed (exit {r.returncode}): {tail}", index_html)
    return out_png


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m vtbench.report.check", description=__doc__.splitlines()[0])
    ap.add_argument("index_html", type=Path)
    ap.add_argument("--screenshot", type=Path, default=None, help="PNG to write (default: next to the page)")
    a = ap.parse_args(argv)
    try:
        bad = missing_links(a.index_html)
        for b in bad:
            print(f"{a.index_html}: {b}", file=sys.stderr)
        png = screenshot(a.index_html, a.screenshot or a.index_html.with_name("screenshot.png"))
    except VtbenchError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{a.index_html}: {'no missing image or link' if not bad else f'{len(bad)} missing'}; screenshot {png}")
    return 2 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
