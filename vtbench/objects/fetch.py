"""Downloading YCB models into the cache (``vtbench.config.cache_dir("objects")/<id>/``).

Archives: ``{base}google/{obj}_{resolution}.tgz``; when that is missing (HTTP 404, e.g. the chips
can has no google scan) ``{base}berkeley/{obj}/{obj}_berkeley_meshes.tgz``. The download goes
through pooch (``pooch.retrieve``: SHA256 of every archive, checked against a known hash when one
is given, and the archive moved into ``cache_dir("downloads")/ycb/`` only when it matches) with
:class:`ResumableDownloader`, an HTTP downloader for pooch that resumes an interrupted transfer
with a ``Range`` request (pooch's own ``HTTPDownloader`` restarts from zero). The archive is
then extracted into a temporary folder inside the cache (tar members that would escape it are
refused), loaded with the model loader to prove it is usable, and only then moved into place with
one ``os.replace``; ``fetch.json`` beside the model records the URL, size and SHA256. YCB models
are CC BY 4.0 (``YCB_CREDIT``).
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import tarfile
import tempfile
import time
from collections.abc import Callable
from pathlib import Path, PurePosixPath
from urllib.parse import urlsplit

from vtbench.config import cache_dir
from vtbench.errors import VtbenchError
from vtbench.objects.ycb import load_model_dir, quiet_logger

DEFAULT_YCB_BASE = "http://ycb-benchmarks.s3-website-us-east-1.amazonaws.com/data/"
RESOLUTIONS = ("google_16k", "google_64k", "google_512k")
CHUNK = 1 << 16
FETCH_RECORD = "fetch.json"
PART_SUFFIX = ".part"

#: progress(done_bytes, total_bytes_or_None, url)
Progress = Callable[[int, "int | None", str], None]


def archive_urls(name: str, base_url: str = DEFAULT_YCB_BASE, resolution: str = "google_16k") -> list[str]:
    """Candidate archive URLs in the order they are tried."""
    base = base_url if base_url.endswith("/") else base_url + "/"
    return [f"{base}google/{name}_{resolution}.tgz", f"{base}berkeley/{name}/{name}_berkeley_meshes.tgz"]


class NotFound(Exception):
    """The server has no such archive (HTTP 404, or 403 from an S3 website endpoint)."""


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split())[:200]


class ResumableDownloader:
    """A pooch downloader (``downloader(url, output_file, pooch)``) over HTTP(S) with requests
    that keeps the bytes received so far in ``part`` and, when called again after an
    interruption, asks only for the rest (``Range: bytes=N-``; a server answering 200 instead
    of 206 sends the whole file again, which then replaces the partial one)."""

    def __init__(self, part: Path, progress: Progress | None = None, timeout: float = 60.0) -> None:
        self.part = Path(part)
        self.progress = progress
        self.timeout = timeout

    def __call__(self, url: str, output_file: str, pooch: object, check_only: bool = False) -> None:
        import requests

        have = self.part.stat().st_size if self.part.is_file() else 0
        headers = {"Range": f"bytes={have}-"} if have else {}
        try:
            resp = requests.get(url, headers=headers, stream=True, timeout=self.timeout)
        except requests.RequestException as e:
            host = urlsplit(url).netloc or url
            raise VtbenchError(f"download failed: cannot reach {host} ({type(e).__name__}); offline? check the "
                               f"network or --base-url ({url})") from None
        with resp:
            if resp.status_code in (403, 404):
                raise NotFound(url)
            if resp.status_code == 416 and have:  # our partial file is not a prefix of this one: start again
                self.part.unlink()
                return self(url, output_file, pooch)
            if resp.status_code not in (200, 206):
                raise VtbenchError(f"download failed: HTTP {resp.status_code} {resp.reason} for {url}")
            resumed = resp.status_code == 206 and resp.headers.get("Content-Range", "").startswith(f"bytes {have}-")
            if resp.status_code == 206 and not resumed:  # another range than asked for: start again
                self.part.unlink(missing_ok=True)
                return self(url, output_file, pooch)
            if not resumed:
                have = 0
            length = resp.headers.get("Content-Length")
            total = have + int(length) if length and length.isdigit() else None
            done = have
            self.part.parent.mkdir(parents=True, exist_ok=True)
            if self.progress:
                self.progress(done, total, url)
            with open(self.part, "ab" if resumed else "wb") as fh:
                try:
                    for chunk in resp.iter_content(CHUNK):
                        fh.write(chunk)
                        done += len(chunk)
                        if self.progress:
                            self.progress(done, total, url)
                except (requests.RequestException, OSError) as e:
                    raise VtbenchError(f"download interrupted after {done} bytes ({_one_line(e)}) from {url}; "
                                       "run the same command again to resume") from None
        if total is not None and done != total:
            raise VtbenchError(f"download interrupted: got {done} of {total} bytes from {url}; run the same "
                               "command again to resume")
        os.replace(self.part, output_file)  # pooch checks the hash, then moves it into the cache


def download_archive(url: str, downloads: Path, *, known_hash: str | None = None,
                     progress: Progress | None = None, timeout: float = 60.0) -> Path:
    """``url`` into ``downloads/<file name>`` with pooch (checksum, resume): kept there, and not
    fetched again while its hash matches ``known_hash`` (any file if None). Raises
    :class:`NotFound` on HTTP 404/403, a one-line VtbenchError otherwise."""
    import pooch

    fname = url.rstrip("/").rsplit("/", 1)[-1]
    part = downloads / (fname + PART_SUFFIX)
    try:
        with quiet_logger(pooch.get_logger(), logging.WARNING):  # pooch logs each download at INFO
            return Path(pooch.retrieve(url, known_hash=known_hash, fname=fname, path=downloads,
                                       downloader=ResumableDownloader(part, progress, timeout)))
    except ValueError as e:  # pooch: hash mismatch (the bad file is deleted, nothing is resumed from it)
        raise VtbenchError(f"checksum mismatch for {url}: {_one_line(e)}") from None


def safe_extract(archive: Path, dest: Path, url: str) -> None:
    """Extract a .tgz into ``dest``, refusing absolute paths, ``..``, links and devices."""
    try:
        with tarfile.open(archive, "r:*") as tf:
            members = tf.getmembers()
            for m in members:
                parts = PurePosixPath(m.name).parts
                if m.name.startswith(("/", "\\")) or ".." in parts or (parts and ":" in parts[0]):
                    raise VtbenchError(f"archive member {m.name!r} would escape the extraction folder: refusing {url}")
                if not (m.isfile() or m.isdir()):
                    raise VtbenchError(f"archive member {m.name!r} is a link or device: refusing {url}")
            for m in members:
                target = dest / m.name
                if m.isdir():
                    target.mkdir(parents=True, exist_ok=True)
                    continue
                target.parent.mkdir(parents=True, exist_ok=True)
                src = tf.extractfile(m)
                if src is None:
                    continue
                with src, open(target, "wb") as out:
                    shutil.copyfileobj(src, out, CHUNK)
    except (tarfile.TarError, EOFError, OSError, ValueError) as e:
        detail = " ".join(str(e).split())[:160]  # one line
        raise VtbenchError(f"broken archive ({type(e).__name__}: {detail}) from {url}") from None


def _object_root(extracted: Path, name: str) -> Path:
    """The object folder inside an extracted archive: ``{name}/`` or the single top folder."""
    if (extracted / name).is_dir():
        return extracted / name
    tops = [d for d in extracted.iterdir() if d.is_dir()]
    return tops[0] if len(tops) == 1 else extracted


def fetch_object(
    name: str,
    *,
    base_url: str = DEFAULT_YCB_BASE,
    dest: str | Path | None = None,
    resolution: str = "google_16k",
    force: bool = False,
    progress: Progress | None = None,
    timeout: float = 60.0,
    sha256: str | None = None,
) -> Path:
    """Download the YCB model ``name`` (e.g. ``"003_cracker_box"``) and return its folder
    ``dest/name`` (default ``dest``: ``cache_dir("objects")``). An existing folder is kept
    unless ``force``. ``sha256``: the archive's known SHA256 (pooch refuses a file that does not
    match); without it the hash is computed and recorded in ``fetch.json``. An interrupted
    download resumes where it stopped on the next call. Raises a one-line
    :class:`VtbenchError` naming the URL on failure."""
    import pooch

    if not name or "/" in name or "\\" in name or name.startswith("."):
        raise VtbenchError(f"bad object name {name!r}: give a YCB id such as 003_cracker_box")
    if resolution not in RESOLUTIONS:
        raise VtbenchError(f"resolution must be one of {RESOLUTIONS}, got {resolution!r}")
    if sha256 is not None and not (len(sha256) == 64 and all(c in "0123456789abcdefABCDEF" for c in sha256)):
        raise VtbenchError(f"--sha256 must be 64 hexadecimal digits, got {sha256!r}")
    root = Path(dest).expanduser() if dest is not None else cache_dir("objects")
    root.mkdir(parents=True, exist_ok=True)
    final = root / name
    if final.is_dir() and not force:
        return final
    downloads = cache_dir("downloads") / "ycb"
    urls = archive_urls(name, base_url, resolution)
    archive, used = None, None
    for url in urls:
        if force:
            (downloads / url.rsplit("/", 1)[-1]).unlink(missing_ok=True)
        try:
            archive = download_archive(url, downloads, known_hash=sha256.lower() if sha256 else None,
                                       progress=progress, timeout=timeout)
        except NotFound:
            continue
        used = url
        break
    if archive is None or used is None:
        raise VtbenchError(f"no model archive for {name!r}: not found (HTTP 404) at {' and '.join(urls)}")
    with tempfile.TemporaryDirectory(prefix=f".fetch-{name}-", dir=root) as tmp:
        tmp_p = Path(tmp)
        extracted = tmp_p / "x"
        extracted.mkdir()
        try:
            safe_extract(archive, extracted, used)
            obj_root = _object_root(extracted, name)
            try:
                load_model_dir(obj_root, name=name)
            except VtbenchError as e:
                raise VtbenchError(f"archive from {used} holds no loadable model: {e}") from None
        except VtbenchError:
            archive.unlink(missing_ok=True)  # never reuse an archive that does not give a model
            raise
        record = {"url": used, "bytes": archive.stat().st_size, "sha256": pooch.file_hash(str(archive)),
                  "sha256_checked": sha256 is not None, "resolution": resolution,
                  "fetched_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
        (obj_root / FETCH_RECORD).write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
        staged = tmp_p / "staged"
        os.replace(obj_root, staged)
        if final.exists():  # force: move the old one aside, then swap in
            old = tmp_p / "old"
            os.replace(final, old)
        os.replace(staged, final)
    return final


def fetch_record(model_dir: str | Path) -> dict | None:
    """The ``fetch.json`` of a fetched model folder (URL, bytes, sha256), or None."""
    p = Path(model_dir) / FETCH_RECORD
    try:
        return json.loads(p.read_text(encoding="utf-8")) if p.is_file() else None
    except (OSError, json.JSONDecodeError):
        return None
