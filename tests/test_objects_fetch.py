"""Downloading YCB models from a local HTTP server that serves archives built by the test."""

from __future__ import annotations

import http.server
import io
import json
import tarfile
import threading
from pathlib import Path

import numpy as np
import objects_factory as of
import pytest

from vtbench.errors import VtbenchError
from vtbench.objects import get_object
from vtbench.objects.fetch import CHUNK, archive_urls, fetch_object


class _Server:
    """Serves ``files`` (url path -> bytes) on 127.0.0.1 at a random port; records requests."""

    def __init__(self, files: dict[str, bytes]) -> None:
        self.files = files
        self.requests: list[str] = []
        self.ranges: list[str | None] = []  # the Range header of each request
        self.cut: dict[str, int] = {}  # url path -> drop the connection after this many body bytes (once)
        self.sent = 0  # body bytes sent in total
        outer = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self):  # noqa: N802
                outer.requests.append(self.path)
                rng = self.headers.get("Range")
                outer.ranges.append(rng)
                body = outer.files.get(self.path)
                if body is None:
                    self.send_error(404)
                    return
                start = int(rng.removeprefix("bytes=").split("-")[0]) if rng else 0
                if start >= len(body) and start:
                    self.send_error(416)
                    return
                self.send_response(206 if start else 200)
                if start:
                    self.send_header("Content-Range", f"bytes {start}-{len(body) - 1}/{len(body)}")
                self.send_header("Content-Length", str(len(body) - start))
                self.end_headers()
                part = body[start:]
                n = outer.cut.pop(self.path, None)
                if n is not None:  # a dropped connection mid-transfer
                    part = part[:n]
                    self.close_connection = True
                self.wfile.write(part)
                outer.sent += len(part)

            def log_message(self, *args):
                pass

        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.base = f"http://127.0.0.1:{self.httpd.server_address[1]}/data/"
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture
def home(tmp_path, monkeypatch) -> Path:
    monkeypatch.setenv("VTBENCH_HOME", str(tmp_path / "home"))
    return tmp_path / "home"


@pytest.fixture
def server():
    s = _Server({})
    yield s
    s.close()


def _google_tgz(tmp_path: Path, name: str, size: float = 0.05) -> bytes:
    of.write_ycb_google(tmp_path / "src", name, size=size)
    return of.tgz_of(tmp_path / "src" / name, name)


def test_fetch_google_then_use_by_name(tmp_path, home, server):
    name = "003_cracker_box"
    server.files["/data/google/003_cracker_box_google_16k.tgz"] = _google_tgz(tmp_path, name, 0.07)
    seen = []
    path = fetch_object(name, base_url=server.base, progress=lambda d, t, u: seen.append((d, t)))
    assert path == home / "objects" / name
    assert (path / "google_16k" / "textured.obj").is_file()
    assert seen[-1][0] == seen[-1][1] > 0  # progress reached the Content-Length
    assert [p for p in (home / "objects").iterdir() if p.name.startswith(".")] == []  # no temp left
    m = get_object(name)
    assert m.source == "ycb" and m.extents[0] == pytest.approx(0.07)
    # cached: no second download
    n = len(server.requests)
    assert fetch_object(name, base_url=server.base) == path
    assert len(server.requests) == n


def test_fetch_falls_back_to_berkeley(tmp_path, home, server):
    name = "001_chips_can"
    of.write_ycb_berkeley(tmp_path / "src", name)
    server.files[f"/data/berkeley/{name}/{name}_berkeley_meshes.tgz"] = of.tgz_of(tmp_path / "src" / name, name)
    path = fetch_object(name, base_url=server.base.rstrip("/"))
    assert server.requests == [f"/data/google/{name}_google_16k.tgz", f"/data/berkeley/{name}/{name}_berkeley_meshes.tgz"]
    assert (path / "poisson" / "textured.obj").is_file()
    assert get_object(name).model_dir == path / "poisson"


def test_fetch_missing_everywhere(home, server):
    with pytest.raises(VtbenchError, match="not found.*999_nothing_google_16k.tgz.*berkeley_meshes.tgz"):
        fetch_object("999_nothing", base_url=server.base)
    assert not (home / "objects" / "999_nothing").exists()


def test_fetch_broken_and_empty_archives(tmp_path, home, server):
    server.files["/data/google/010_broken_google_16k.tgz"] = b"\x1f\x8b\x08 this is not a tar.gz at all" * 50
    with pytest.raises(VtbenchError, match="broken archive.*010_broken_google_16k.tgz"):
        fetch_object("010_broken", base_url=server.base)
    (tmp_path / "junk" / "011_junk").mkdir(parents=True)
    (tmp_path / "junk" / "011_junk" / "readme.txt").write_text("no mesh here")
    server.files["/data/google/011_junk_google_16k.tgz"] = of.tgz_of(tmp_path / "junk" / "011_junk", "011_junk")
    with pytest.raises(VtbenchError, match="holds no loadable model.*no mesh found") as e:
        fetch_object("011_junk", base_url=server.base)
    assert "011_junk_google_16k.tgz" in str(e.value)
    assert sorted(p.name for p in (home / "objects").iterdir()) == []


def test_fetch_refuses_path_traversal(tmp_path, home, server):
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tf:
        data = b"owned"
        info = tarfile.TarInfo("../../evil.txt")
        info.size = len(data)
        tf.addfile(info, io.BytesIO(data))
    server.files["/data/google/012_evil_google_16k.tgz"] = buf.getvalue()
    with pytest.raises(VtbenchError, match="escape"):
        fetch_object("012_evil", base_url=server.base)
    assert not (home / "evil.txt").exists() and not (tmp_path / "evil.txt").exists()


def test_archive_urls_and_bad_names():
    assert archive_urls("003_cracker_box", "http://x/data/") == [
        "http://x/data/google/003_cracker_box_google_16k.tgz",
        "http://x/data/berkeley/003_cracker_box/003_cracker_box_berkeley_meshes.tgz",
    ]
    with pytest.raises(VtbenchError, match="bad object name"):
        fetch_object("../etc")


def test_cli_fetch(tmp_path, home, server, capsys):
    from vtbench.cli.main import main

    server.files["/data/google/003_cracker_box_google_16k.tgz"] = _google_tgz(tmp_path, "003_cracker_box")
    assert main(["objects", "fetch", "003_cracker_box", "--base-url", server.base]) == 0
    out = capsys.readouterr().out
    assert "--object 003_cracker_box" in out and "CC BY 4.0" in out
    assert main(["objects", "fetch", "004_sugar_box", "--base-url", server.base]) == 2
    assert "not found" in capsys.readouterr().err


def test_interrupted_download_resumes_with_a_range_request(tmp_path, home, server):
    import hashlib

    name = "003_cracker_box"
    url_path = "/data/google/003_cracker_box_google_16k.tgz"
    of.write_ycb_google(tmp_path / "src", name, size=0.07)
    # incompressible padding: an archive of ~1 MB, many read chunks
    (tmp_path / "src" / name / "padding.bin").write_bytes(np.random.default_rng(0).bytes(1 << 20))
    body = of.tgz_of(tmp_path / "src" / name, name)
    server.files[url_path] = body
    server.cut[url_path] = len(body) // 3
    with pytest.raises(VtbenchError, match="interrupted.*run the same command again to resume"):
        fetch_object(name, base_url=server.base)
    part = home / "downloads" / "ycb" / "003_cracker_box_google_16k.tgz.part"
    have = part.stat().st_size  # what arrived is kept (less the last unfinished read chunk)
    assert len(body) // 3 - CHUNK <= have <= len(body) // 3 and have > 0
    assert not (home / "objects" / name).exists()
    seen = []
    path = fetch_object(name, base_url=server.base, progress=lambda d, t, u: seen.append((d, t)))
    assert server.ranges[-1] == f"bytes={have}-"  # asked only for the rest
    assert server.sent == len(body) // 3 + len(body) - have  # the rest, not the whole file again
    assert seen[0] == (have, len(body)) and seen[-1] == (len(body), len(body))
    assert not part.exists()
    rec = json.loads((path / "fetch.json").read_text())
    assert rec["sha256"] == hashlib.sha256(body).hexdigest() and rec["bytes"] == len(body)
    assert get_object(name).extents[0] == pytest.approx(0.07)


def test_checksum_is_checked_when_known(tmp_path, home, server):
    import hashlib

    name = "003_cracker_box"
    body = _google_tgz(tmp_path, name)
    server.files["/data/google/003_cracker_box_google_16k.tgz"] = body
    with pytest.raises(VtbenchError, match="checksum mismatch.*003_cracker_box_google_16k.tgz"):
        fetch_object(name, base_url=server.base, sha256="0" * 64)
    assert not (home / "objects" / name).exists()
    assert list((home / "downloads" / "ycb").iterdir()) == []  # the bad file is not kept
    good = hashlib.sha256(body).hexdigest()
    path = fetch_object(name, base_url=server.base, sha256=good.upper())
    assert json.loads((path / "fetch.json").read_text())["sha256_checked"] is True
    with pytest.raises(VtbenchError, match="64 hexadecimal"):
        fetch_object("004_sugar_box", base_url=server.base, sha256="abc")


def test_offline_is_one_clear_line(home, capsys):
    import socket

    from vtbench.cli.main import main

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    assert main(["objects", "fetch", "003_cracker_box", "--base-url", f"http://127.0.0.1:{port}/data/"]) == 2
    cap = capsys.readouterr()
    lines = (cap.out + cap.err).splitlines()
    assert len(lines) == 1 and "cannot reach 127.0.0.1" in lines[0] and "offline" in lines[0], lines  # no blank line
