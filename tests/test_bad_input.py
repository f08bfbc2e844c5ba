"""Bad input, as a new user would give it, to every subcommand.

Every case is built in a temporary folder and must answer with exit status 2 and exactly one
non-blank line on stdout + stderr together (C libraries' own lines included: ``capfd``), with
no traceback, no raw file changed and nothing written but under ``derived/``. The groups
follow issue 19: outputs that cannot be written, wrong types in input files and ``--set``, one
unreadable frame (one rule for every command), accepted-although-wrong values, and more than
one line of output.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest
from trialfactory import make_trial

from vtbench.cli.main import main

W, H = 64, 48
CASES: dict[str, Callable[[Path, Path], tuple[list[str], list[str]]]] = {}


def case(name: str):
    """Register ``fn(tmp, trial) -> (argv, needles)``; needles must all appear in the line."""

    def deco(fn):
        assert name not in CASES, name
        CASES[name] = fn
        return fn

    return deco


# --------------------------------------------------------------------------------------------
# fixtures and helpers
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_trial(tmp_path_factory.mktemp("bad_input_template") / "trial", n_frames=5)


def _snapshot(root: Path) -> dict[str, str]:
    """Every path under ``root`` but ``derived/`` -> content hash ("dir" for folders)."""
    out: dict[str, str] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = [d for d in dirnames if d != "derived"]
        rel = os.path.relpath(dirpath, root)
        out[rel] = "dir"
        for f in filenames:
            p = Path(dirpath) / f
            out[os.path.join(rel, f)] = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "other"
    return out


def _meta(trial: Path, edit: Callable[[dict], None]) -> None:
    p = trial / "meta.json"
    d = json.loads(p.read_text())
    edit(d)
    p.write_text(json.dumps(d))


def _corrupt_frame(trial: Path, i: int = 2) -> Path:
    """Flip bytes in the middle of a frame's compressed data (size unchanged)."""
    p = trial / "camera" / "frames" / f"{i:06d}.png"
    b = bytearray(p.read_bytes())
    mid = len(b) // 2
    b[mid : mid + 64] = bytes(64)
    p.write_bytes(bytes(b))
    return p


def _truncate_frame(trial: Path, i: int = 2) -> Path:
    p = trial / "camera" / "frames" / f"{i:06d}.png"
    b = p.read_bytes()
    p.write_bytes(b[: len(b) // 2])
    return p


def _intrinsics(path: Path, **changes) -> Path:
    d = {"width": W, "height": H, "fps": 30.0, "K": [[50.0, 0, 32], [0, 50.0, 24], [0, 0, 1]], "dist": [0, 0, 0, 0, 0]}
    d.update(changes)
    path.write_text(json.dumps(d))
    return path


def _tags(path: Path, hand_id: int = 0, object_id: int = 1, family: str = "tag36h11") -> Path:
    T = np.eye(4).tolist()
    path.write_text(json.dumps({"tags": [
        {"id": hand_id, "family": family, "size_m": 0.03, "mount": "hand", "T_mount_tag": T},
        {"id": object_id, "family": family, "size_m": 0.03, "mount": "object", "T_mount_tag": T}]}))
    return path


def _image_folder(path: Path, n: int = 4) -> Path:
    path.mkdir()
    rng = np.random.default_rng(0)
    for i in range(n):
        cv2.imwrite(str(path / f"{i:04d}.png"), rng.integers(0, 256, (H, W, 3), dtype=np.uint8))
    return path


def _video(path: Path, n: int = 60, keep: float = 1.0) -> Path:
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (W, H))
    rng = np.random.default_rng(0)
    for _ in range(n):
        vw.write(rng.integers(0, 256, (H, W, 3), dtype=np.uint8))
    vw.release()
    if keep < 1.0:
        b = path.read_bytes()
        path.write_bytes(b[: int(len(b) * keep)])
    return path


def _file(path: Path, text: str = "x\n") -> Path:
    path.write_text(text)
    return path


def _config(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def _import_args(tmp: Path, src: Path, out: Path | None = None, **kw) -> list[str]:
    args = ["import", "frames", str(src), "--intrinsics", str(kw.get("intrinsics") or _intrinsics(tmp / "K.json")),
            "--out", str(out or tmp / "imported"), "--object", kw.get("object", "cracker_box")]
    return args + kw.get("extra", [])


def _record_args(tmp: Path, **kw) -> list[str]:
    args = ["record", "--camera", str(kw.get("camera") or _image_folder(tmp / "cam")),
            "--hand", kw.get("hand", "udp://127.0.0.1:0"),
            "--calibration", str(kw.get("calibration") or _intrinsics(tmp / "K.json")),
            "--object", kw.get("object", "cracker_box"), "--tags", str(kw.get("tags") or _tags(tmp / "tags.json")),
            "--out", str(kw.get("out") or tmp / "rec"), "--duration", "0.5", "--no-realtime"]
    return args


# --------------------------------------------------------------------------------------------
# outputs that cannot be written (root ignores permission bits: a path under a regular file
# and /proc fail for everyone)
# --------------------------------------------------------------------------------------------


@case("sim --out under a regular file")
def _(tmp, t):
    return ["sim", "--out", str(_file(tmp / "plain") / "trial"), "--duration", "1"], ["plain", "not a folder"]


@case("sim --out under /proc")
def _(tmp, t):
    return ["sim", "--out", "/proc/vtbench-bad/trial", "--duration", "1"], ["/proc/vtbench-bad"]


@case("sim --contact-sheet under a regular file")
def _(tmp, t):
    return ["sim", "--contact-sheet", str(_file(tmp / "plain") / "s.png"), str(t)], ["plain"]


@case("tune --out under a regular file")
def _(tmp, t):
    return ["tune", str(t), "--out", str(_file(tmp / "plain") / "tuned.toml")], ["plain", "not a folder"]


@case("tune --out under /proc")
def _(tmp, t):
    return ["tune", str(t), "--out", "/proc/vtbench-bad/tuned.toml"], ["/proc/vtbench-bad"]


@case("tune --out is a folder")
def _(tmp, t):
    (tmp / "dir").mkdir()
    return ["tune", str(t), "--out", str(tmp / "dir")], ["dir", "folder"]


@case("report --out under a regular file")
def _(tmp, t):
    return ["report", str(t), "--out", str(_file(tmp / "plain") / "rep")], ["plain", "not a folder"]


@case("report --out under /proc")
def _(tmp, t):
    return ["report", str(t), "--out", "/proc/vtbench-bad"], ["/proc/vtbench-bad"]


@case("export bop --out under a regular file")
def _(tmp, t):
    return ["export", "bop", str(t), "--out", str(_file(tmp / "plain") / "bop")], ["plain", "not a folder"]


@case("calibrate --out under a regular file")
def _(tmp, t):
    return ["calibrate", str(_image_folder(tmp / "views")), "--pattern", "checkerboard", "--rows", "7", "--cols", "10",
            "--square-m", "0.02", "--out", str(_file(tmp / "plain") / "K.json")], ["plain", "not a folder"]


@case("import frames --out under a regular file")
def _(tmp, t):
    return _import_args(tmp, _image_folder(tmp / "imgs"), _file(tmp / "plain") / "trial"), ["plain", "not a folder"]


@case("import frames --out under /proc")
def _(tmp, t):
    return _import_args(tmp, _image_folder(tmp / "imgs"), Path("/proc/vtbench-bad/trial")), ["/proc/vtbench-bad"]


@case("record --out under a regular file")
def _(tmp, t):
    return _record_args(tmp, out=_file(tmp / "plain") / "rec"), ["plain", "not a folder"]


@case("demo --out under a regular file")
def _(tmp, t):
    return ["demo", "--quick", "--out", str(_file(tmp / "plain") / "demo")], ["plain", "not a folder"]


@case("bench --json under a regular file")
def _(tmp, t):
    return ["bench", "--quick", "--only", "hand", "--json", str(_file(tmp / "plain") / "b.json")], ["plain"]


@case("sweep --out under a regular file")
def _(tmp, t):
    return ["sweep", str(t), "--param", "tactile.n_particles=10,20", "--out", str(_file(tmp / "plain") / "sw")], \
        ["plain", "not a folder"]


@case("objects show --render under a regular file")
def _(tmp, t):
    return ["objects", "show", "cracker_box", "--render", str(_file(tmp / "plain") / "v.png")], ["plain"]


@case("report --out in a read-only folder")
def _(tmp, t):
    if os.geteuid() == 0:  # root ignores permission bits; sysfs refuses new files even to root
        return ["report", str(t), "--out", "/sys/vtbench-bad"], ["/sys/vtbench-bad", "does not accept new files"]
    ro = tmp / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    return ["report", str(t), "--out", str(ro / "rep")], ["ro", "does not accept new files"]


@case("annotate with derived/ a regular file")
def _(tmp, t):
    _file(t / "derived")
    return ["annotate", str(t)], ["derived", "not a folder"]


@case("eval with derived/ a regular file")
def _(tmp, t):
    _file(t / "derived")
    return ["eval", str(t), "--runs", "1"], ["derived", "not a folder"]


# --------------------------------------------------------------------------------------------
# wrong types in input files and --set: name the file and the key, quote the value
# --------------------------------------------------------------------------------------------


@case("info: meta.json fps is a word")
def _(tmp, t):
    _meta(t, lambda d: d["camera"].update(fps="fast"))
    return ["info", str(t)], ["meta.json", "fps", "'fast'"]


@case("annotate: meta.json fps is a word")
def _(tmp, t):
    _meta(t, lambda d: d["camera"].update(fps="fast"))
    return ["annotate", str(t)], ["meta.json", "fps", "'fast'"]


@case("info: meta.json width is a list")
def _(tmp, t):
    _meta(t, lambda d: d["camera"].update(width=[64]))
    return ["info", str(t)], ["meta.json", "width", "[64]"]


@case("info: meta.json K is a word")
def _(tmp, t):
    _meta(t, lambda d: d["camera"].update(K="identity"))
    return ["info", str(t)], ["meta.json", "K", "'identity'"]


@case("info: meta.json tag size_m is a word")
def _(tmp, t):
    _meta(t, lambda d: d["tags"][0].update(size_m="big"))
    return ["info", str(t)], ["meta.json", "size_m", "'big'"]


@case("info: meta.json contact_threshold is a word")
def _(tmp, t):
    _meta(t, lambda d: d["hand"].update(contact_threshold="high"))
    return ["info", str(t)], ["meta.json", "contact_threshold", "'high'"]


@case("info: meta.json created_utc is a number")
def _(tmp, t):
    _meta(t, lambda d: d.update(created_utc=1766370684))
    return ["info", str(t)], ["meta.json", "created_utc", "1766370684"]


@case("info: meta.json created_utc is not a time")
def _(tmp, t):
    _meta(t, lambda d: d.update(created_utc="yesterday"))
    return ["info", str(t)], ["meta.json", "created_utc", "'yesterday'"]


@case("info: meta.json tags is an object")
def _(tmp, t):
    _meta(t, lambda d: d.update(tags={"id": 0}))
    return ["info", str(t)], ["meta.json", "tags"]


@case("info: meta.json camera is a list")
def _(tmp, t):
    _meta(t, lambda d: d.update(camera=[1, 2]))
    return ["info", str(t)], ["meta.json", "camera"]


@case("info: meta.json dist has a word")
def _(tmp, t):
    _meta(t, lambda d: d["camera"].update(dist=[0, 0, "x", 0, 0]))
    return ["info", str(t)], ["meta.json", "dist"]


@case("import frames: intrinsics K is a word")
def _(tmp, t):
    return _import_args(tmp, _image_folder(tmp / "imgs"), intrinsics=_intrinsics(tmp / "bad.json", K="identity")), \
        ["bad.json", "K", "'identity'"]


@case("import frames: intrinsics fps is a word")
def _(tmp, t):
    return _import_args(tmp, _image_folder(tmp / "imgs"), intrinsics=_intrinsics(tmp / "bad.json", fps="fast")), \
        ["bad.json", "fps", "'fast'"]


@case("import frames: intrinsics width missing")
def _(tmp, t):
    p = _intrinsics(tmp / "bad.json")
    d = json.loads(p.read_text())
    del d["width"]
    p.write_text(json.dumps(d))
    return _import_args(tmp, _image_folder(tmp / "imgs"), intrinsics=p), ["bad.json", "width"]


@case("import frames: timestamps with a word")
def _(tmp, t):
    ts = _file(tmp / "ts.csv", "t_ns\n0\nabc\n2000\n3000\n")
    return _import_args(tmp, _image_folder(tmp / "imgs"), extra=["--timestamps", str(ts)]), ["ts.csv", "t_ns"]


@case("import frames: --fps 0")
def _(tmp, t):
    return _import_args(tmp, _image_folder(tmp / "imgs"), extra=["--fps", "0"]), ["--fps"]


@case("eval --set tactile.n_particles=abc")
def _(tmp, t):
    return ["eval", str(t), "--set", "tactile.n_particles=abc"], ["tactile.n_particles", "'abc'", "integer"]


@case("eval --set tactile.sigma_c=[1,2]")
def _(tmp, t):
    return ["eval", str(t), "--set", "tactile.sigma_c=[1,2]"], ["tactile.sigma_c", "number"]


@case("eval --set tactile=1 (a section, not a setting)")
def _(tmp, t):
    return ["eval", str(t), "--set", "tactile=1"], ["'tactile=1'", "is a section", "tactile.KEY=value"]


@case("eval --sdf-backend with --set tactile.sdf_backend too")
def _(tmp, t):
    return (["eval", str(t), "--sdf-backend", "grid", "--set", "tactile.sdf_backend=bogus"],
            ["--sdf-backend grid", "tactile.sdf_backend=bogus", "give one"])


@case("sweep --set fixing a key that --param sweeps")
def _(tmp, t):
    return (["sweep", str(t), "-p", "tactile.n_particles=10", "--set", "tactile.n_particles=20", "--out",
             str(tmp / "out")], ["--set tactile.n_particles=20", "--param sweeps"])


@case("sim --set timing={duration_s=1} (a whole table)")
def _(tmp, t):
    return (["sim", "--out", str(tmp / "out"), "--set", "timing={duration_s=1}"],
            ["'timing={duration_s=1}'", "is a section"])


@case("eval --set fusion.variant=1")
def _(tmp, t):
    return ["eval", str(t), "--set", "eval.vision_max_age_s=soon"], ["eval.vision_max_age_s", "'soon'", "number"]


@case("eval --set with no section")
def _(tmp, t):
    return ["eval", str(t), "--set", "nosuch.key=1"], ["nosuch"]


@case("eval --set without =")
def _(tmp, t):
    return ["eval", str(t), "--set", "tactile.n_particles"], ["section.key=value"]


@case("eval --config with a wrong type")
def _(tmp, t):
    cfg = _config(tmp / "cfg.toml", '[tactile]\nn_particles = "many"\n')
    return ["eval", str(t), "--config", str(cfg)], ["cfg.toml", "n_particles", "'many'"]


@case("eval --config bad TOML")
def _(tmp, t):
    cfg = _config(tmp / "cfg.toml", "[tactile\nn_particles = 3\n")
    return ["eval", str(t), "--config", str(cfg)], ["cfg.toml", "TOML"]


@case("tune --set tactile.n_particles=abc")
def _(tmp, t):
    return ["tune", str(t), "--out", str(tmp / "o.toml"), "--set", "tactile.n_particles=abc"], \
        ["tactile.n_particles", "'abc'"]


@case("sweep --param tactile.n_particles=abc,def")
def _(tmp, t):
    return ["sweep", str(t), "--param", "tactile.n_particles=abc,def", "--out", str(tmp / "sw")], \
        ["tactile.n_particles", "'abc'"]


@case("sim --set timing.duration_s=abc")
def _(tmp, t):
    return ["sim", "--set", "timing.duration_s=abc", "--out", str(tmp / "s")], ["timing.duration_s", "'abc'"]


@case("sim --scenario file with a wrong type")
def _(tmp, t):
    sc = _config(tmp / "sc.toml", 'name = "x"\nobject = "cracker_box"\n[camera]\nfps = "fast"\n')
    return ["sim", "--scenario", str(sc), "--out", str(tmp / "s")], ["sc.toml", "fps", "'fast'"]


@case("record --hand udp port 99999")
def _(tmp, t):
    return _record_args(tmp, hand="udp://127.0.0.1:99999"), ["udp://127.0.0.1:99999", "port"]


@case("record --hand with a word for a port")
def _(tmp, t):
    return _record_args(tmp, hand="udp://127.0.0.1:abc"), ["udp://127.0.0.1:abc"]


@case("record --calibration K is a word")
def _(tmp, t):
    return _record_args(tmp, calibration=_intrinsics(tmp / "bad.json", K="identity")), ["bad.json", "K", "'identity'"]


@case("record --tags id is a word")
def _(tmp, t):
    p = _tags(tmp / "tags.json")
    d = json.loads(p.read_text())
    d["tags"][0]["id"] = "zero"
    p.write_text(json.dumps(d))
    return _record_args(tmp, tags=p), ["tags.json", "id", "'zero'"]


@case("calibrate --pattern nonsense")
def _(tmp, t):
    return ["calibrate", str(_image_folder(tmp / "views")), "--pattern", "circles", "--rows", "7", "--cols", "10",
            "--square-m", "0.02", "--out", str(tmp / "K.json")], ["circles"]


@case("calibrate --square-m negative")
def _(tmp, t):
    return ["calibrate", str(_image_folder(tmp / "views")), "--pattern", "checkerboard", "--rows", "7", "--cols", "10",
            "--square-m", "-0.02", "--out", str(tmp / "K.json")], ["square"]


# --------------------------------------------------------------------------------------------
# one unreadable frame: the trial is invalid for every command (docs/trial-format.md)
# --------------------------------------------------------------------------------------------

FRAME_NEEDLES = ["000002.png", "frame 2 is unreadable", "1 of 5 frames"]  # truncated: found on loading
CRC_NEEDLES = ["000002.png", "frame 2 is unreadable", "fails its CRC"]  # corrupt (sim: found on reading)


@case("info: corrupt frame")
def _(tmp, t):
    _corrupt_frame(t)
    return ["info", str(t)], FRAME_NEEDLES


@case("info: truncated frame")
def _(tmp, t):
    _truncate_frame(t)
    return ["info", str(t)], FRAME_NEEDLES


@case("annotate: corrupt frame")
def _(tmp, t):
    _corrupt_frame(t)
    return ["annotate", str(t)], FRAME_NEEDLES + ["fails its CRC"]


@case("annotate: truncated frame")
def _(tmp, t):
    _truncate_frame(t)
    return ["annotate", str(t)], FRAME_NEEDLES


@case("eval: corrupt frame")
def _(tmp, t):
    _corrupt_frame(t)
    return ["eval", str(t), "--runs", "1"], FRAME_NEEDLES + ["fails its CRC"]


@case("export bop: corrupt frame")
def _(tmp, t):
    _corrupt_frame(t)
    return ["export", "bop", str(t), "--out", str(tmp / "bop")], FRAME_NEEDLES + ["fails its CRC"]


@case("export bop: truncated frame")
def _(tmp, t):
    _truncate_frame(t)
    return ["export", "bop", str(t), "--out", str(tmp / "bop")], FRAME_NEEDLES


@case("tune: truncated frame")
def _(tmp, t):
    _truncate_frame(t)
    return ["tune", str(t), "--out", str(tmp / "o.toml")], FRAME_NEEDLES


@case("sweep: truncated frame")
def _(tmp, t):
    _truncate_frame(t)
    return ["sweep", str(t), "--param", "tactile.n_particles=10,20", "--out", str(tmp / "sw")], FRAME_NEEDLES


@case("report: truncated frame")
def _(tmp, t):
    _truncate_frame(t)
    return ["report", str(t), "--out", str(tmp / "rep")], FRAME_NEEDLES


@case("sim --contact-sheet: corrupt frame")
def _(tmp, t):
    _corrupt_frame(t)
    return ["sim", "--contact-sheet", str(tmp / "s.png"), str(t)], CRC_NEEDLES


@case("bench --trial: truncated frame")
def _(tmp, t):
    _truncate_frame(t)
    return ["bench", "--quick", "--only", "eval", "--trial", str(t)], FRAME_NEEDLES


@case("info: frame of the wrong size")
def _(tmp, t):
    cv2.imwrite(str(t / "camera" / "frames" / "000002.png"), np.zeros((10, 10, 3), np.uint8))
    return ["info", str(t)], ["000002.png", "10x10"]


@case("import frames: corrupt image in the folder")
def _(tmp, t):
    src = _image_folder(tmp / "imgs")
    p = src / "0002.png"
    p.write_bytes(p.read_bytes()[:60])
    return _import_args(tmp, src), ["0002.png"]


@case("import frames: truncated video")
def _(tmp, t):
    return _import_args(tmp, _video(tmp / "v.avi", keep=0.4)), ["v.avi", "60"]


@case("calibrate: video is not a video")
def _(tmp, t):
    return ["calibrate", str(_file(tmp / "v.avi", "not a video")), "--pattern", "checkerboard", "--rows", "7",
            "--cols", "10", "--square-m", "0.02", "--out", str(tmp / "K.json")], ["v.avi"]


# --------------------------------------------------------------------------------------------
# accepted although wrong
# --------------------------------------------------------------------------------------------


@case("info: unknown object in meta.json")
def _(tmp, t):
    _meta(t, lambda d: d["object"].update(name="no_such_thing"))
    return ["info", str(t)], ["meta.json", "no_such_thing"]


@case("annotate: unknown object in meta.json")
def _(tmp, t):
    _meta(t, lambda d: d["object"].update(name="no_such_thing"))
    return ["annotate", str(t)], ["meta.json", "no_such_thing"]


@case("eval: unknown object in meta.json")
def _(tmp, t):
    _meta(t, lambda d: d["object"].update(name="no_such_thing"))
    return ["eval", str(t), "--runs", "1"], ["meta.json", "no_such_thing", "object.name"]


@case("info: tag id outside tag36h11")
def _(tmp, t):
    _meta(t, lambda d: d["tags"][1].update(id=999999))
    return ["info", str(t)], ["meta.json", "999999", "587"]


@case("info: unknown tag family")
def _(tmp, t):
    _meta(t, lambda d: d["tags"][1].update(family="tag99h1"))
    return ["info", str(t)], ["meta.json", "tag99h1"]


@case("import frames: tag id outside tag36h11")
def _(tmp, t):
    return _import_args(tmp, _image_folder(tmp / "imgs"), extra=["--tags", str(_tags(tmp / "tags.json", object_id=999999))]), \
        ["tags.json", "999999", "587"]


@case("record: tag id outside tag16h5")
def _(tmp, t):
    return _record_args(tmp, tags=_tags(tmp / "tags.json", object_id=30, family="tag16h5")), ["tags.json", "30"]


@case("eval --workers 0")
def _(tmp, t):
    return ["eval", str(t), "--workers", "0"], ["--workers"]


@case("eval --runs 0")
def _(tmp, t):
    return ["eval", str(t), "--runs", "0"], ["--runs"]


@case("eval --seed -1")
def _(tmp, t):
    return ["eval", str(t), "--seed", "-1"], ["--seed"]


@case("sim --set with a bad value")
def _(tmp, t):
    return ["sim", "--set", "scene.object_scale=[1,2]", "--out", str(tmp / "s")], ["--set scene.object_scale=[1,2]", "3 numbers"]


@case("sim --seed -1")
def _(tmp, t):
    return ["sim", "--seed", "-1", "--out", str(tmp / "s")], ["--seed"]


@case("eval --estimators bogus")
def _(tmp, t):
    return ["eval", str(t), "--estimators", "vision,bogus"], ["bogus"]


@case("eval --sdf-backend nope")
def _(tmp, t):
    return ["eval", str(t), "--sdf-backend", "nope"], ["nope"]


@case("tune --workers 0")
def _(tmp, t):
    return ["tune", str(t), "--out", str(tmp / "o.toml"), "--workers", "0"], ["--workers"]


@case("tune --runs 0")
def _(tmp, t):
    return ["tune", str(t), "--out", str(tmp / "o.toml"), "--runs", "0"], ["--runs"]


@case("tune --scale 0")
def _(tmp, t):
    return ["tune", str(t), "--out", str(tmp / "o.toml"), "--scale", "0"], ["--scale"]


@case("tune --scale inf (it wrote R = inf, which eval then failed on internally)")
def _(tmp, t):
    return ["tune", str(t), "--out", str(tmp / "o.toml"), "--scale", "inf"], ["--scale", "finite", "inf"]


@case("eval --config: fusion.r_vision_sigma with inf")
def _(tmp, t):
    c = _file(tmp / "c.toml", "[fusion]\nr_vision_sigma = [inf, 0.01, 0.01, 0.02, 0.02, 0.02]\n")
    return ["eval", str(t), "--config", str(c)], ["c.toml", "r_vision_sigma", "finite", "inf"]


@case("eval --set fusion.r_vision_sigma with nan (passed the > 0 check)")
def _(tmp, t):
    return (["eval", str(t), "--set", "fusion.r_vision_sigma=[nan,0.01,0.01,0.02,0.02,0.02]"],
            ["--set fusion.r_vision_sigma", "finite", "nan"])


@case("eval --set fusion.q_sigma_per_sqrt_s with 1e300 (its square overflows)")
def _(tmp, t):
    return (["eval", str(t), "--set", "fusion.q_sigma_per_sqrt_s=[1e300,0.01,0.01,0.03,0.03,0.03]"],
            ["q_sigma_per_sqrt_s", "finite", "1e+300"])


@case("sweep --workers 0")
def _(tmp, t):
    return ["sweep", str(t), "--param", "tactile.n_particles=10,20", "--out", str(tmp / "sw"), "--workers", "0"], \
        ["--workers"]


@case("sweep --param unknown key")
def _(tmp, t):
    return ["sweep", str(t), "--param", "tactile.no_such=1,2", "--out", str(tmp / "sw")], ["no_such"]


@case("sweep --runs 0")
def _(tmp, t):
    return ["sweep", str(t), "--param", "tactile.n_particles=10,20", "--out", str(tmp / "sw"), "--runs", "0"], \
        ["--runs"]


@case("sim --workers 0")
def _(tmp, t):
    return ["sim", "--workers", "0", "--out", str(tmp / "s")], ["--workers"]


@case("sim --duration -1")
def _(tmp, t):
    return ["sim", "--duration", "-1", "--out", str(tmp / "s")], ["duration"]


@case("sim --object unknown")
def _(tmp, t):
    return ["sim", "--object", "no_such_thing", "--duration", "1", "--out", str(tmp / "s")], ["no_such_thing"]


@case("sim --scenario unknown")
def _(tmp, t):
    return ["sim", "--scenario", "no-such-scenario", "--out", str(tmp / "s")], ["no-such-scenario"]


@case("demo --workers 0")
def _(tmp, t):
    return ["demo", "--quick", "--workers", "0", "--out", str(tmp / "demo")], ["--workers"]


@case("demo --runs 0")
def _(tmp, t):
    return ["demo", "--quick", "--runs", "0", "--out", str(tmp / "demo")], ["--runs"]


@case("bench --only unknown")
def _(tmp, t):
    return ["bench", "--only", "pf,nosuch"], ["nosuch"]


@case("bench --duration inf (the eval section failed after the others ran)")
def _(tmp, t):
    return ["bench", "--only", "eval", "--duration", "inf"], ["--duration", "finite", "inf"]


@case("bench --duration 1e9 (a MemoryError in the eval section)")
def _(tmp, t):
    return ["bench", "--only", "eval", "--duration", "1e9"], ["--duration 1e+09", "3600", "shorter"]


@case("sim --duration 1e9 (an internal MemoryError, 224 GiB)")
def _(tmp, t):
    return ["sim", "--duration", "1e9", "--out", str(tmp / "o")], ["--duration 1e+09", "3600", "shorter"]


@case("bench --duration 0")
def _(tmp, t):
    return ["bench", "--quick", "--only", "eval", "--duration", "0"], ["--duration"]


@case("bench --trial missing")
def _(tmp, t):
    return ["bench", "--quick", "--only", "eval", "--trial", str(tmp / "nope")], ["nope"]


@case("record --object unknown")
def _(tmp, t):
    return _record_args(tmp, object="no_such_thing"), ["no_such_thing"]


@case("record --camera missing file")
def _(tmp, t):
    return _record_args(tmp, camera=tmp / "nope.avi"), ["nope.avi"]


@case("calibrate --every 0")
def _(tmp, t):
    return ["calibrate", str(_image_folder(tmp / "views")), "--pattern", "checkerboard", "--rows", "7", "--cols", "10",
            "--square-m", "0.02", "--out", str(tmp / "K.json"), "--every", "0"], ["--every"]


@case("annotate --interpolate-gaps -1")
def _(tmp, t):
    return ["annotate", str(t), "--interpolate-gaps", "-1"], ["--interpolate-gaps"]


@case("record --repair a missing folder")
def _(tmp, t):
    return ["record", "--repair", str(tmp / "nope")], ["nope"]


@case("record without --hand")
def _(tmp, t):
    args = _record_args(tmp)
    i = args.index("--hand")
    return args[:i] + args[i + 2 :], ["--hand"]


@case("record --hand unknown scheme")
def _(tmp, t):
    return _record_args(tmp, hand="serial:///dev/ttyUSB0"), ["serial:///dev/ttyUSB0"]


@case("import frames: unknown object")
def _(tmp, t):
    return _import_args(tmp, _image_folder(tmp / "imgs"), object="no_such_thing"), ["no_such_thing"]


@case("import frames: source missing")
def _(tmp, t):
    return _import_args(tmp, tmp / "nope"), ["nope"]


@case("import rosbag: bag missing")
def _(tmp, t):
    return ["import", "rosbag", str(tmp / "nope.bag"), "--out", str(tmp / "o"), "--object", "cracker_box"], ["nope.bag"]


@case("import bop: results missing")
def _(tmp, t):
    return ["import", "bop", str(tmp / "nope.csv"), "--dataset", str(tmp)], ["nope.csv"]


@case("calibrate: source missing")
def _(tmp, t):
    return ["calibrate", str(tmp / "nope"), "--pattern", "checkerboard", "--rows", "7", "--cols", "10",
            "--square-m", "0.02", "--out", str(tmp / "K.json")], ["nope"]


@case("objects show unknown")
def _(tmp, t):
    return ["objects", "show", "no_such_thing"], ["no_such_thing"]


@case("objects show --distance 0")
def _(tmp, t):
    return ["objects", "show", "cracker_box", "--distance", "0"], ["--distance"]


@case("objects fetch --resolution bogus")
def _(tmp, t):
    return ["objects", "fetch", "003_cracker_box", "--resolution", "bogus"], ["bogus"]


@case("objects fetch unknown id")
def _(tmp, t):
    return ["objects", "fetch", "no such thing"], ["no such thing"]


@case("info: missing path")
def _(tmp, t):
    return ["info", str(tmp / "nope")], ["nope", "does not exist"]


@case("info: meta.json bad JSON")
def _(tmp, t):
    (t / "meta.json").write_text("{ not json")
    return ["info", str(t)], ["meta.json", "JSON"]


@case("info: hand.csv with a word")
def _(tmp, t):
    p = t / "hand" / "hand.csv"
    lines = p.read_text().splitlines()
    lines[2] = "abc" + lines[2][lines[2].index(","):]
    p.write_text("\n".join(lines) + "\n")
    return ["info", str(t)], ["hand.csv", "t_ns", "'abc'"]


@case("annotate: no hand tag and no --wrist")
def _(tmp, t):
    _meta(t, lambda d: d.update(tags=d["tags"][1:]))
    return ["annotate", str(t)], ["no tag on the hand", "--wrist"]


@case("annotate: missing path")
def _(tmp, t):
    return ["annotate", str(tmp / "nope")], ["nope"]


@case("export bop: unannotated trial")
def _(tmp, t):
    return ["export", "bop", str(t), "--out", str(tmp / "bop")], ["annotate"]


@case("export bop --split with a slash")
def _(tmp, t):
    return ["export", "bop", str(t), "--out", str(tmp / "bop"), "--split", "a/b"], ["a/b"]


@case("report: unevaluated trial")
def _(tmp, t):
    return ["report", str(t), "--out", str(tmp / "rep")], ["eval"]


@case("report --compare missing")
def _(tmp, t):
    return ["report", str(t), "--out", str(tmp / "rep"), "--compare", str(tmp / "earlier")], ["earlier"]


# --------------------------------------------------------------------------------------------
# more than one line: a failing trial in eval, a long message on a narrow console
# --------------------------------------------------------------------------------------------


@case("eval: a trial without a hand tag (no empty table)")
def _(tmp, t):
    _meta(t, lambda d: d.update(tags=d["tags"][1:]))
    return ["eval", str(t), "--runs", "1", "-e", "vision"], ["no tag on the hand", "--wrist"]


@case("eval: long path, no hard wrap")
def _(tmp, t):
    deep = tmp / ("a-rather-long-folder-name-" * 4) / "trial"
    shutil.copytree(t, deep)
    _meta(deep, lambda d: d.update(tags=d["tags"][:1]))
    return ["eval", str(deep), "--runs", "1", "-e", "vision"], [str(deep)]


@case("eval: meta.json fps is a word")
def _(tmp, t):
    _meta(t, lambda d: d["camera"].update(fps="fast"))
    return ["eval", str(t), "--runs", "1"], ["fps"]


@case("sim: bad override prints no progress line first")
def _(tmp, t):
    return ["sim", "--set", "camera.fps=-1", "--out", str(tmp / "s")], ["fps"]


# --------------------------------------------------------------------------------------------
# inputs broken in ways not listed before (sixth session)
# --------------------------------------------------------------------------------------------


def _hand_rows(trial: Path, edit: Callable[[list[list[str]]], None]) -> None:
    """Edit hand.csv as rows of fields (header first)."""
    p = trial / "hand" / "hand.csv"
    rows = [ln.split(",") for ln in p.read_text().splitlines()]
    edit(rows)
    p.write_text("".join(",".join(r) + "\n" for r in rows))


def _shift_hand(trial: Path, fn: Callable[[int], str]) -> None:
    def edit(rows: list[list[str]]) -> None:
        for r in rows[1:]:
            r[0] = fn(int(r[0]))
    _hand_rows(trial, edit)


def _evaluated(tmp: Path) -> Path:
    from evalfactory import make_evaluated_trial

    return make_evaluated_trial(tmp / "evaluated", "ev", n_frames=10, runs=1)


@case("info: hand.csv not UTF-8")
def _(tmp, t):
    p = t / "hand" / "hand.csv"
    p.write_bytes(p.read_bytes() + b"\xff\n")
    return ["info", str(t)], ["hand.csv", "not UTF-8", "0xff"]


@case("info: hand.csv t_ns beyond 64 bits")
def _(tmp, t):
    _hand_rows(t, lambda rows: rows[3].__setitem__(0, "9" * 30))
    return ["info", str(t)], ["hand.csv", "t_ns", "'" + "9" * 30 + "'", "64-bit"]


@case("info: hand.csv t_ns a non-ASCII digit")
def _(tmp, t):
    _hand_rows(t, lambda rows: rows[3].__setitem__(0, "\u00b2"))
    return ["info", str(t)], ["hand.csv", "t_ns", "'\u00b2'", "integers"]


@case("info: hand.csv t_ns in seconds")
def _(tmp, t):
    _shift_hand(t, lambda v: repr(v / 1e9))
    return ["info", str(t)], ["hand.csv", "t_ns", "looks like seconds", "1e9"]


@case("info: hand stream outside the camera's time range")
def _(tmp, t):
    _shift_hand(t, lambda v: str(v + 100_000_000_000))
    return ["info", str(t)], ["hand.csv", "do not overlap", "hand t_ns 100000000000..", "camera t_ns 0..133333333"]


@case("info: hand t_ns in milliseconds")
def _(tmp, t):
    _shift_hand(t, lambda v: str(v // 1_000_000))
    return ["info", str(t)], ["hand.csv", "hand t_ns 0..175 ", "camera t_ns 0..133333333", "not in nanoseconds"]


@case("info: camera t_ns in milliseconds: timestamps.csv named")
def _(tmp, t):
    p = t / "camera" / "timestamps.csv"
    head, *rows = p.read_text().splitlines()
    rows = [",".join([f, str(int(ts) // 1_000_000), name]) for f, ts, name in (r.split(",") for r in rows)]
    p.write_text("\n".join([head, *rows]) + "\n")
    return ["info", str(t)], ["timestamps.csv", "the camera stream is not in nanoseconds", "camera t_ns 0..133 "]


@case("info: complete trial, hand.csv last line cut short")
def _(tmp, t):
    p = t / "hand" / "hand.csv"
    p.write_bytes(p.read_bytes()[:-30])
    return ["info", str(t)], ["hand.csv", "line 9 has", "cut short"]


@case("info: timestamps.csv lists one file twice")
def _(tmp, t):
    p = t / "camera" / "timestamps.csv"
    p.write_text(p.read_text().replace("000002.png", "000001.png"))
    return ["info", str(t)], ["timestamps.csv", "'000001.png' is listed twice", "frames 1 and 2"]


@case("info: a frame on disk not listed in timestamps.csv")
def _(tmp, t):
    p = t / "camera" / "timestamps.csv"
    p.write_text("".join(ln + "\n" for ln in p.read_text().splitlines()[:-1]))
    return ["info", str(t)], ["camera/frames", "4 frames listed", "000004.png"]


@case("info: a folder named like a frame")
def _(tmp, t):
    f = t / "camera" / "frames" / "000002.png"
    f.unlink()
    f.mkdir()
    return ["info", str(t)], ["000002.png", "frame 2 is unreadable", "directory"]


@case("annotate: a dangling link named like a frame")
def _(tmp, t):
    f = t / "camera" / "frames" / "000002.png"
    f.unlink()
    f.symlink_to(tmp / "gone.png")
    return ["annotate", str(t)], ["000002.png", "frame 2 is unreadable", "no such file"]


@case("info: events.csv in seconds on streams that start at 0")
def _(tmp, t):
    for name in ("camera/timestamps.csv", "hand/hand.csv"):  # a clock that starts at 0, as rosbag offsets do
        rows = (t / name).read_text().splitlines()
        i = rows[0].split(",").index("t_ns")
        t0 = int(rows[1].split(",")[i])
        (t / name).write_text("\n".join([rows[0]] + [",".join(str(int(v) - t0 + 1) if k == i else v
                                                                for k, v in enumerate(r.split(",")))
                                                       for r in rows[1:]]) + "\n")
    for f in sorted((t / "camera" / "frames").glob("*.png")):  # frames without their time chunk
        import cv2
        cv2.imwrite(str(f), cv2.imread(str(f)))
    (t / "events.csv").write_text("t_ns,event\n1,start\n2,close_command\n3,open_command\n")
    return ["info", str(t)], ["events.csv", "within 1 ns of each other", "not seconds or milliseconds"]


@case("info: events.csv rows out of time order")
def _(tmp, t):
    (t / "events.csv").write_text("t_ns,event\n100000000,close_command\n50000000,first_contact\n")
    return ["info", str(t)], ["events.csv", "not in time order", "first_contact, t_ns=50000000", "sort the rows"]


@case("info: events.csv opens before it closes")
def _(tmp, t):
    (t / "events.csv").write_text("t_ns,event\n50000000,open_command\n100000000,close_command\n")
    return ["info", str(t)], ["events.csv", "open_command at t_ns=50000000", "close_command at t_ns=100000000"]


@case("import frames --events opens before it closes")
def _(tmp, t):
    ev = _file(tmp / "ev.csv", "t_ns,event\n50000000,open_command\n100000000,close_command\n")
    return _import_args(tmp, _image_folder(tmp / "imgs"), extra=["--events", str(ev)]), ["ev.csv", "open_command"]


def _hand_csv(path: Path, t_ns: list[int]) -> Path:
    from vtbench.io.trial import JOINT_COLUMNS, PRESSURE_COLUMNS

    cols = ["t_ns", *JOINT_COLUMNS, *PRESSURE_COLUMNS]
    path.write_text(",".join(cols) + "\n" + "".join(",".join([str(t)] + ["0"] * (len(cols) - 1)) + "\n" for t in t_ns))
    return path


@case("import frames --hand on another clock: nothing imported")
def _(tmp, t):
    hand = _hand_csv(tmp / "hand.csv", [10**12 + k * 25_000_000 for k in range(6)])
    return _import_args(tmp, _image_folder(tmp / "imgs"), extra=["--hand", str(hand)]), [
        "hand.csv", "do not overlap", "hand t_ns 1000000000000..", "camera t_ns 0..100000000"]


@case("import frames --hand in microseconds: nothing imported")
def _(tmp, t):
    hand = _hand_csv(tmp / "hand.csv", [k * 25_000 for k in range(6)])
    return _import_args(tmp, _image_folder(tmp / "imgs"), extra=["--hand", str(hand)]), [
        "hand.csv", "1e+03 times", "not in nanoseconds"]


@case("info: meta.json object.name a number")
def _(tmp, t):
    _meta(t, lambda d: d["object"].update(name=5))
    return ["info", str(t)], ["meta.json", "object.name", "5"]


@case("info: meta.json object.model_dir a number")
def _(tmp, t):
    _meta(t, lambda d: d["object"].update(model_dir=7))
    return ["info", str(t)], ["meta.json", "object.model_dir", "7"]


@case("info: meta.json trial_id null")
def _(tmp, t):
    _meta(t, lambda d: d.update(trial_id=None))
    return ["info", str(t)], ["meta.json", "trial_id", "None"]


@case("info: meta.json status unknown")
def _(tmp, t):
    _meta(t, lambda d: d.update(status="done"))
    return ["info", str(t)], ["meta.json", "status", "'done'", "'complete'"]


@case("report: meta.json extra a list")
def _(tmp, t):
    _meta(t, lambda d: d.update(extra=[1, 2]))
    return ["report", str(t), "--out", str(tmp / "rep")], ["meta.json", "extra", "[1, 2]"]


@case("info: meta.json schema_version true")
def _(tmp, t):
    _meta(t, lambda d: d.update(schema_version=True))
    return ["info", str(t)], ["meta.json", "schema_version True"]


@case("info: meta.json hand.model unknown")
def _(tmp, t):
    _meta(t, lambda d: d["hand"].update(model="barrett"))
    return ["info", str(t)], ["meta.json", "hand.model 'barrett'", "reflex_takktile"]


@case("info: meta.json contact_threshold negative names the file")
def _(tmp, t):
    _meta(t, lambda d: d["hand"].update(contact_threshold=-1))
    return ["info", str(t)], ["meta.json", "hand.contact_threshold", "-1"]


@case("info: meta.json rate_hz 0")
def _(tmp, t):
    _meta(t, lambda d: d["hand"].update(rate_hz=0))
    return ["info", str(t)], ["meta.json", "hand.rate_hz", "0"]


@case("info: meta.json K last row not 0 0 1")
def _(tmp, t):
    _meta(t, lambda d: d["camera"]["K"].__setitem__(2, [0, 0, 0]))
    return ["info", str(t)], ["meta.json", "camera.K", "[0.0, 0.0, 0.0]"]


@case("info: meta.json principal point outside the image")
def _(tmp, t):
    _meta(t, lambda d: d["camera"]["K"][0].__setitem__(2, 319.5))
    return ["info", str(t)], ["meta.json", "(319.5, 24)", "64x48", "another resolution"]


@case("info: meta.json dist with 3 values")
def _(tmp, t):
    _meta(t, lambda d: d["camera"].update(dist=[0.1, 0, 0]))
    return ["info", str(t)], ["meta.json", "camera.dist", "got 3", "4, 5, 8, 12 or 14"]


@case("info: meta.json nested too deeply")
def _(tmp, t):
    (t / "meta.json").write_text("[" * 100_000 + "]" * 100_000)
    return ["info", str(t)], ["meta.json", "nested too deeply"]


@case("annotate --wrist: t_ns not integers")
def _(tmp, t):
    _meta(t, lambda d: d.update(tags=d["tags"][1:]))
    cols = ",".join(f"T_cam_wrist_{c}" for c in ("qx", "qy", "qz", "qw", "tx", "ty", "tz"))
    w = _file(tmp / "wrist.csv", f"t_ns,{cols}\n0.5,0,0,0,1,0,0,0.5\n1e30,0,0,0,1,0,0,0.5\n")
    return ["annotate", str(t), "--wrist", str(w)], ["wrist.csv", "t_ns", "'0.5'"]


@case("annotate --wrist: file not UTF-8")
def _(tmp, t):
    _meta(t, lambda d: d.update(tags=d["tags"][1:]))
    w = tmp / "wrist.csv"
    w.write_bytes(b"t_ns,x\n\xff\n")
    return ["annotate", str(t), "--wrist", str(w)], ["wrist.csv", "not UTF-8"]


@case("import frames --tags TOML not UTF-8")
def _(tmp, t):
    tags = tmp / "tags.toml"
    tags.write_bytes(b"# \xe9tiquettes\n[[tags]]\nid = 0\n")
    return _import_args(tmp, _image_folder(tmp / "imgs"), extra=["--tags", str(tags)]), ["tags.toml", "not UTF-8"]


@case("sim --set camera.width without camera.cx")
def _(tmp, t):
    return ["sim", "--set", "camera.width=160", "--set", "camera.height=120", "--out", str(tmp / "s")], [
        "camera.cx", "160x120"]


def _damaged_report_case(rel: str, cut: int, needles: list[str]) -> Callable[[Path, Path], tuple[list[str], list[str]]]:
    """`report` on an evaluated trial whose ``derived/<rel>`` lost its last ``cut`` bytes."""
    def make(tmp: Path, t: Path) -> tuple[list[str], list[str]]:
        ev = _evaluated(tmp)
        p = ev / "derived" / rel
        p.write_bytes(p.read_bytes()[:-cut])
        return ["report", str(ev), "--out", str(tmp / "rep")], needles
    return make


for _name, _rel, _cut, _needles in (
    ("a damaged estimate track writes no report", "estimates/fusion/run_0.csv", 20,
     ["fusion/run_0.csv", "cut short", "eval --force"]),
    ("a damaged errors.csv", "errors.csv", 20, ["errors.csv", "cut short", "delete it"]),
    ("a damaged metrics.json", "metrics.json", 20, ["metrics.json", "damaged", "eval --force"]),
    ("a damaged ground-truth summary.json", "groundtruth/summary.json", 2,
     ["summary.json", "damaged", "annotate --force"]),
):
    case(f"report: {_name}")(_damaged_report_case(_rel, _cut, _needles))


@case("report: metrics.json an empty object")
def _(tmp, t):
    ev = _evaluated(tmp)
    (ev / "derived" / "metrics.json").write_text("{}")
    return ["report", str(ev), "--out", str(tmp / "rep")], ["metrics.json", "lacks trial_id", "eval --force"]


@case("report: errors.csv cut at a line end (it still parses)")
def _(tmp, t):
    ev = _evaluated(tmp)
    p = ev / "derived" / "errors.csv"
    lines = p.read_bytes().splitlines(keepends=True)
    p.write_bytes(b"".join(lines[: len(lines) // 2]))
    return ["report", str(ev), "--out", str(tmp / "rep")], ["errors.csv", "was written with", "delete it"]


# --------------------------------------------------------------------------------------------
# found by fuzzing a synthetic trial (seventh session): values of the right type but absurd,
# names that are paths, numbers written as strings, another field separator
# --------------------------------------------------------------------------------------------


@case("eval: meta.json fx 1e300 (no file name too long)")
def _(tmp, t):
    _meta(t, lambda d: d["camera"]["K"][0].__setitem__(0, 1e300))
    return ["eval", str(t), "--runs", "1", "-e", "vision"], ["meta.json", "fx = 1e+300", "field of view", "pixels"]


@case("annotate: meta.json fy 1e-300 (no SVD failure)")
def _(tmp, t):
    _meta(t, lambda d: d["camera"]["K"][1].__setitem__(1, 1e-300))
    return ["annotate", str(t)], ["meta.json", "fy = 1e-300", "field of view", "48 px high"]


@case("import frames: intrinsics fx in metres")
def _(tmp, t):
    K = _intrinsics(tmp / "K.json", K=[[0.004, 0, 32], [0, 0.004, 24], [0, 0, 1]])
    return _import_args(tmp, _image_folder(tmp / "imgs"), intrinsics=K), ["K.json", "fx = 0.004", "pixels"]


@case("info: meta.json K numbers as strings")
def _(tmp, t):
    _meta(t, lambda d: d["camera"].update(K=[[str(x) for x in row] for row in d["camera"]["K"]]))
    return ["info", str(t)], ["meta.json", "camera.K", "finite numbers", "'50.0'"]


@case("info: meta.json K with a boolean")
def _(tmp, t):
    _meta(t, lambda d: d["camera"]["K"][0].__setitem__(0, True))
    return ["info", str(t)], ["meta.json", "camera.K", "True"]


@case("info: meta.json dist a 2x2 matrix")
def _(tmp, t):
    _meta(t, lambda d: d["camera"].update(dist=[[0.1, 0], [0, 0]]))
    return ["info", str(t)], ["meta.json", "camera.dist", "list", "[[0.1, 0], [0, 0]]"]


@case("export tum: meta.json trial_id an absolute path")
def _(tmp, t):
    ev = _evaluated(tmp)
    _meta(ev, lambda d: d.update(trial_id=str(tmp / "elsewhere")))
    return ["export", "tum", str(ev), "--out", str(tmp / "tum")], ["meta.json", "trial_id", "not a file name"]


@case("report: meta.json trial_id climbs out with ../")
def _(tmp, t):
    ev = _evaluated(tmp)
    _meta(ev, lambda d: d.update(trial_id="../../../escape"))
    return ["report", str(ev), "--out", str(tmp / "rep")], ["meta.json", "'../../../escape'", "folder's name"]


@case("info: meta.json trial_id with a newline")
def _(tmp, t):
    _meta(t, lambda d: d.update(trial_id="t\n0"))
    return ["info", str(t)], ["meta.json", "trial_id", "control characters"]


@case("info: meta.json tag size_m in millimetres")
def _(tmp, t):
    _meta(t, lambda d: d["tags"][0].update(size_m=30))
    return ["info", str(t)], ["meta.json", "size_m = 30", "size_m = 0.03"]


@case("annotate: meta.json tag size_m 1e308 (no SVD failure)")
def _(tmp, t):
    _meta(t, lambda d: d["tags"][0].update(size_m=1e308))
    return ["annotate", str(t)], ["meta.json", "size_m = 1e+308", "metres"]


@case("annotate: meta.json T_mount_tag translation 1e300")
def _(tmp, t):
    _meta(t, lambda d: d["tags"][0]["T_mount_tag"][0].__setitem__(3, 1e300))
    return ["annotate", str(t)], ["meta.json", "tag 0", "T_mount_tag", "1e+300 m", "metres"]


@case("import frames --tags: T_mount_tag in millimetres")
def _(tmp, t):
    tags = tmp / "tags.json"
    T = np.eye(4)
    T[:3, 3] = [12.0, -45.0, 30.0]
    tags.write_text(json.dumps({"tags": [{"id": 0, "size_m": 0.03, "mount": "hand", "T_mount_tag": T.tolist()}]}))
    return _import_args(tmp, _image_folder(tmp / "imgs"), extra=["--tags", str(tags)]), [
        "tags.json", "45 m", "divide by 1000"]


@case("info: meta.json tag family a list")
def _(tmp, t):
    _meta(t, lambda d: d["tags"][0].update(family=["tag36h11"]))
    return ["info", str(t)], ["meta.json", "family ['tag36h11'] is not supported"]


@case("info: hand.csv separated by semicolons")
def _(tmp, t):
    p = t / "hand" / "hand.csv"
    p.write_text(p.read_text().replace(",", ";"))
    return ["info", str(t)], ["hand.csv", "semicolons", "','"]


@case("info: events.csv separated by tabs")
def _(tmp, t):
    p = t / "events.csv"
    p.write_text(p.read_text().replace(",", "\t"))
    return ["info", str(t)], ["events.csv", "tabs"]


@case("info: hand.csv joint angles in degrees")
def _(tmp, t):
    def edit(rows: list[list[str]]) -> None:
        j = rows[0].index("f2_proximal")
        for k, r in enumerate(rows[1:]):
            r[j] = str(10.0 * k)  # 0..70 deg
    _hand_rows(t, edit)
    return ["info", str(t)], ["hand.csv", "'f2_proximal'", "70 at data row 8", "radians", "degrees"]


@case("import frames --hand: joint angles in degrees, nothing imported")
def _(tmp, t):
    hand = _hand_csv(tmp / "hand.csv", [k * 25_000_000 for k in range(6)])
    hand.write_text(hand.read_text().replace("\n0,0,0,", "\n0,0,90,", 1))
    return _import_args(tmp, _image_folder(tmp / "imgs"), extra=["--hand", str(hand)]), [
        "hand.csv", "'f1_proximal'", "90", "radians"]


@case("info: two frame files swapped in timestamps.csv")
def _(tmp, t):
    p = t / "camera" / "timestamps.csv"
    p.write_text(p.read_text().replace("000001.png", "x").replace("000002.png", "000001.png").replace("x", "000002.png"))
    return ["info", str(t)], ["000002.png", "frame 1 was taken at t_ns=66666666", "lists it at t_ns=33333333",
                              "2 of 5 frames disagree"]


@case("eval: events.csv commands on another clock (no 'no contact' run)")
def _(tmp, t):
    (t / "events.csv").write_text("t_ns,event\n0,start\n5000000000,close_command\n6000000000,open_command\n")
    return ["eval", str(t), "--runs", "1", "-e", "tactile"], [
        "events.csv", "close_command at t_ns=5000000000", "outside the trial's streams", "t_ns 0..175000000"]


def _edit_derived_csv(trial: Path, rel: str, edit: Callable[[list[list[str]]], None]) -> None:
    """Edit ``derived/<rel>`` as rows of fields (header first), as a user's spreadsheet would."""
    import csv

    p = trial / "derived" / rel
    rows = list(csv.reader(p.read_text().splitlines()))
    edit(rows)
    p.write_text("".join(",".join(r) + "\n" for r in rows))


def _zero_quaternions(rows: list[list[str]]) -> None:
    for j, c in enumerate(rows[0]):
        if c.startswith("T_cam_wrist_q"):
            rows[1][j] = "0"


@case("report: ground-truth groundtruth.csv empty")
def _(tmp, t):
    ev = _evaluated(tmp)
    (ev / "derived" / "groundtruth" / "groundtruth.csv").write_text("")
    return ["report", str(ev), "--out", str(tmp / "rep")], ["groundtruth.csv", "damaged", "annotate --force"]


@case("export tum: ground-truth groundtruth.csv with a zero quaternion")
def _(tmp, t):
    ev = _evaluated(tmp)
    _edit_derived_csv(ev, "groundtruth/groundtruth.csv", _zero_quaternions)
    return ["export", "tum", str(ev), "--out", str(tmp / "tum")], [
        "groundtruth.csv", "T_cam_wrist poses", "annotate --force"]


@case("export bop: ground-truth groundtruth.csv t_ns a word")
def _(tmp, t):
    ev = _evaluated(tmp)
    _edit_derived_csv(ev, "groundtruth/groundtruth.csv", lambda r: r[2].__setitem__(r[0].index("t_ns"), "abc"))
    return ["export", "bop", str(ev), "--out", str(tmp / "bop")], ["groundtruth.csv", "'t_ns'", "annotate --force"]


@case("report: errors.csv with a word for an error")
def _(tmp, t):
    ev = _evaluated(tmp)

    def edit(rows: list[list[str]]) -> None:
        h = rows[0]
        i = next(k for k, r in enumerate(rows) if r[h.index("has_est")] == "True" and r[h.index("has_ref")] == "True")
        rows[i][h.index("pos_err_m")] = "abc"
    _edit_derived_csv(ev, "errors.csv", edit)
    return ["report", str(ev), "--out", str(tmp / "rep")], ["errors.csv", "'pos_err_m' has 'abc'", "eval --force"]


@case("report: errors.csv without its phase column")
def _(tmp, t):
    ev = _evaluated(tmp)

    def edit(rows: list[list[str]]) -> None:
        j = rows[0].index("phase")
        for r in rows:
            del r[j]
    _edit_derived_csv(ev, "errors.csv", edit)
    return ["report", str(ev), "--out", str(tmp / "rep")], ["errors.csv", "['phase']", "eval --force"]


def _with_truth(t: Path) -> None:
    """Give the template trial a synthetic truth (static poses) as the rig writes it."""
    from vtbench import pose
    from vtbench.groundtruth.synth import write_truth
    from vtbench.io.trial import load_trial

    trial = load_trial(t)
    F = trial.n_frames
    T = np.repeat(pose.make(np.eye(3), [0, 0, 0.5])[None], F, 0)
    write_truth(t, trial.frame_t_ns, T, T, trial.meta.camera)


@case("export tum: truth/frames.csv with a zero quaternion")
def _(tmp, t):
    t = _evaluated(tmp)
    _with_truth(t)
    p = t / "truth" / "frames.csv"
    rows = [ln.split(",") for ln in p.read_text().splitlines()]
    _zero_quaternions(rows)
    p.write_text("".join(",".join(r) + "\n" for r in rows))
    return ["export", "tum", str(t), "--out", str(tmp / "tum")], ["truth/frames.csv", "T_cam_wrist at data row 1",
                                                                  "norm 0"]


@case("export bop: truth/frames.csv damaged, nothing written")
def _(tmp, t):
    t = _evaluated(tmp)
    _with_truth(t)
    p = t / "truth" / "frames.csv"
    p.write_text(p.read_text().replace("\n1,", "\n1,x", 1))
    return ["export", "bop", str(t), "--out", str(tmp / "bop")], ["truth/frames.csv", "'t_ns'", "'x"]


@case("tune --out a trial's own meta.json (it was overwritten)")
def _(tmp, t):
    return ["tune", str(t), "--out", str(t / "meta.json"), "--runs", "1"], [
        "meta.json: --out lies in the trial folder", "raw recording", "under its derived/"]


@case("sweep --out the trial folder itself")
def _(tmp, t):
    return ["sweep", str(t), "--param", "tactile.n_particles=10,20", "--out", str(t)], ["--out lies in the trial folder"]


@case("report --out inside the trial's camera folder")
def _(tmp, t):
    ev = _evaluated(tmp)
    return ["report", str(ev), "--out", str(ev / "camera" / "report")], ["camera/report", "raw recording"]


@case("export tum --out the trial folder itself")
def _(tmp, t):
    ev = _evaluated(tmp)
    return ["export", "tum", str(ev), "--out", str(ev)], ["--out lies in the trial folder", "raw recording"]


@case("export bop --out under the trial's hand folder")
def _(tmp, t):
    ev = _evaluated(tmp)
    return ["export", "bop", str(ev), "--out", str(ev / "hand" / "bop")], ["hand/bop", "raw recording"]


@case("sim --contact-sheet into the trial's camera/frames")
def _(tmp, t):
    return ["sim", str(t), "--contact-sheet", str(t / "camera" / "frames" / "sheet.png")], [
        "sheet.png: --contact-sheet lies in the trial folder", "raw recording"]


@case("info: meta.json object.model_dir missing on disk")
def _(tmp, t):
    _meta(t, lambda d: d["object"].update(model_dir=str(tmp / "models" / "gone")))
    return ["info", str(t)], ["meta.json", "object.model_dir", "gone", "does not exist", "null"]


@case("info --set fusion.variant=bogus (would be ignored)")
def _(tmp, t):
    return ["info", "--set", "fusion.variant=bogus"], ["fusion.variant", "bogus", "drop the key"]


@case("eval --set tactile.sigma_c=inf")
def _(tmp, t):
    return ["eval", str(t), "--runs", "1", "-e", "tactile", "--set", "tactile.sigma_c=inf"], [
        "tactile.sigma_c", "finite number", "inf"]


@case("eval --config with nan for a number")
def _(tmp, t):
    cfg = _config(tmp / "c.toml", "[tactile]\nsigma_a = nan\n")
    return ["eval", str(t), "--runs", "1", "--config", str(cfg)], ["c.toml", "tactile.sigma_a", "finite number", "nan"]


# --------------------------------------------------------------------------------------------
# found by fuzzing a synthetic trial (eleventh session): trials changed after their evaluation
# --------------------------------------------------------------------------------------------


@case("eval: a frame truncated after the trial was evaluated (no stale metrics)")
def _(tmp, t):
    ev = _evaluated(tmp)
    p = _truncate_frame(ev, 4)
    return ["eval", str(ev), "--runs", "1", "-e", "vision,tactile,fusion"], [str(p), "frame 4 is unreadable"]


@case("info: meta.json hand.contact_threshold misspelt (was ignored: threshold 20)")
def _(tmp, t):
    _meta(t, lambda d: d["hand"].update(contact_treshold=50))
    return ["info", str(t)], ["meta.json", "hand", "'contact_treshold'", "did you mean 'contact_threshold'"]


@case("info: meta.json camera with a ROS D (was ignored)")
def _(tmp, t):
    _meta(t, lambda d: d["camera"].update(D=[0.1, 0, 0, 0, 0]))
    return ["info", str(t)], ["meta.json", "camera", "'D'", "did you mean 'dist'"]


@case("info: meta.json an unknown top-level field")
def _(tmp, t):
    _meta(t, lambda d: d.update(notes="left hand"))
    return ["info", str(t)], ["meta.json", "'notes'", "extra"]


@case("annotate: meta.json camera.distortion_model equidistant (read as OpenCV's)")
def _(tmp, t):
    _meta(t, lambda d: d["camera"].update(distortion_model="equidistant", dist=[0.1, 0.01, 0.0, 0.0]))
    return ["annotate", str(t)], ["meta.json", "distortion_model 'equidistant'", "plumb_bob"]


@case("import frames: intrinsics with a fisheye distortion_model")
def _(tmp, t):
    K = _intrinsics(tmp / "K.json", dist=[0.1, 0.01, 0.0, 0.0], distortion_model="fisheye")
    return _import_args(tmp, _image_folder(tmp / "imgs"), intrinsics=K), ["K.json", "'fisheye'", "not supported"]


@case("import frames --tags: a tag's field misspelt")
def _(tmp, t):
    tags = tmp / "tags.json"
    tags.write_text(json.dumps({"tags": [{"id": 0, "size_m": 0.03, "mount": "hand", "T_mount_tag": np.eye(4).tolist(),
                                          "mount_sigma": 0.001}]}))
    return _import_args(tmp, _image_folder(tmp / "imgs"), extra=["--tags", str(tags)]), [
        "tags.json", "tag 0", "'mount_sigma'", "mount_sigma_m"]


@case("info: meta.json T_mount_tag a reflection (was called not orthonormal)")
def _(tmp, t):
    _meta(t, lambda d: d["tags"][0]["T_mount_tag"][0].__setitem__(0, -1.0))
    return ["info", str(t)], ["meta.json", "tag 0: T_mount_tag", "determinant -1", "reflection", "negate one axis"]


@case("info: meta.json T_mount_tag rotation written to 3 digits")
def _(tmp, t):
    _meta(t, lambda d: d["tags"][0].update(T_mount_tag=[[1, 0, 0, 0], [0, 0.707, -0.707, 0], [0, 0.707, 0.707, 0],
                                                        [0, 0, 0, 1]]))
    return ["info", str(t)], ["meta.json", "tag 0: T_mount_tag", "0.707", "not orthonormal", "by up to 0.0003",
                              "6 digits"]


@case("annotate --wrist: a fixed T_cam_wrist that is a reflection")
def _(tmp, t):
    w = tmp / "hand_eye.toml"
    w.write_text("T_cam_wrist = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, -1, 0.5], [0, 0, 0, 1]]\n")
    return ["annotate", str(t), "--wrist", str(w)], ["hand_eye.toml", "T_cam_wrist", "reflection"]


def _frames_as(t: Path, ext: str, *, list_them: bool) -> None:
    """Every frame of ``t`` re-encoded (or only renamed, for an uppercase ``.PNG``) as ``ext``."""
    fdir = t / "camera" / "frames"
    for f in sorted(fdir.glob("*.png")):
        if ext.lower() == ".png":
            f.rename(f.with_suffix(ext))
        else:
            cv2.imwrite(str(f.with_suffix(ext)), cv2.imread(str(f)))
            f.unlink()
    if list_them:
        ts = t / "camera" / "timestamps.csv"
        ts.write_text(ts.read_text().replace(".png", ext))


@case("info: every frame a JPEG (not 'restore them from the recording')")
def _(tmp, t):
    _frames_as(t, ".jpg", list_them=True)
    return ["info", str(t)], ["000000.jpg", "a JPEG file, not a PNG", "5 of 5", "vtbench import frames"]


@case("annotate: every frame of another size than meta.json says")
def _(tmp, t):
    _meta(t, lambda d: d["camera"].update(width=2 * W, height=2 * H,
                                          K=[[100.0, 0, 64.0], [0, 100.0, 48.0], [0, 0, 1]]))
    return ["annotate", str(t)], ["000000.png", f"{W}x{H} pixels", f"every frame is {W}x{H}", "meta.json's camera"]


@case("info: frames renamed to .PNG, listed as .png")
def _(tmp, t):
    _frames_as(t, ".PNG", list_them=False)
    return ["info", str(t)], ["frames", "frame count mismatch", "on disk as '000000.PNG'", "case-sensitive"]


@case("info: events.csv event names in upper case")
def _(tmp, t):
    ev = t / "events.csv"
    ev.write_text(ev.read_text().replace("close_command", "CLOSE_COMMAND"))
    return ["info", str(t)], ["events.csv", "'CLOSE_COMMAND'", "did you mean 'close_command'"]


@case("info: hand.csv t_ns in floating-point notation (a pandas float column)")
def _(tmp, t):
    p = t / "hand" / "hand.csv"
    lines = p.read_text().splitlines(keepends=True)
    first, rest = lines[-1].split(",", 1)  # a time over 1e7 ns (one under could be seconds)
    lines[-1] = f"{int(first):.6e},{rest}"
    p.write_text("".join(lines))
    return ["info", str(t)], ["hand.csv", "'t_ns'", "plain integer", "floating-point notation"]


@case("info: hand.csv with a duplicated row")
def _(tmp, t):
    p = t / "hand" / "hand.csv"
    lines = p.read_text().splitlines(keepends=True)
    lines.insert(4, lines[3])
    p.write_text("".join(lines))
    return ["info", str(t)], ["hand.csv", "data row 4", "the same time twice", "duplicated row"]


@case("import frames: intrinsics K as ROS's flat list of 9")
def _(tmp, t):
    K = _intrinsics(tmp / "K.json", K=[50.0, 0, 32, 0, 50.0, 24, 0, 0, 1])
    return _import_args(tmp, _image_folder(tmp / "imgs"), intrinsics=K), [
        "K.json", "list of 9 numbers", "row by row", "[[50.0, 0, 32], [0, 50.0, 24], [0, 0, 1]]"]


@case("info: meta.json K transposed")
def _(tmp, t):
    _meta(t, lambda d: d["camera"].update(K=np.array(d["camera"]["K"]).T.tolist()))
    return ["info", str(t)], ["meta.json", "camera.K", "transposed", "write [["]


def _hand_cell(t: Path, row: int, col: str, value: str) -> None:
    p = t / "hand" / "hand.csv"
    lines = p.read_text().splitlines()
    head = lines[0].split(",")
    cells = lines[row].split(",")
    cells[head.index(col)] = value
    lines[row] = ",".join(cells)
    p.write_text("\n".join(lines) + "\n")


@case("info: hand.csv with an empty pressure field")
def _(tmp, t):
    _hand_cell(t, 3, "p_f1_3", "")
    return ["info", str(t)], ["hand.csv", "'p_f1_3'", "an empty field at data row 3"]


@case("info: hand.csv contact flag 'true'")
def _(tmp, t):
    _hand_cell(t, 2, "c_f2_0", "true")
    return ["info", str(t)], ["hand.csv", "'c_f2_0'", "'true' at data row 2", "0 or 1"]


@case("info: hand.csv contact flag 2 (named, with its row)")
def _(tmp, t):
    _hand_cell(t, 2, "c_palm_3", "2")
    return ["info", str(t)], ["hand.csv", "'c_palm_3' has '2' at data row 2"]


@case("calibrate: no view shows the board (the folder is named)")
def _(tmp, t):
    views = _image_folder(tmp / "views")
    return ["calibrate", str(views), "--pattern", "checkerboard", "--rows", "7", "--cols", "10", "--square-m", "0.025",
            "--out", str(tmp / "cam.json")], [str(views), "found in only 0 of 4 views"]


@case("info: meta.json empty (a copy cut at 0 bytes)")
def _(tmp, t):
    (t / "meta.json").write_text("")
    return ["info", str(t)], ["meta.json", "file is empty"]


@case("import frames --tags: T_mount_tag a flat list of 16")
def _(tmp, t):
    tags = tmp / "tags.toml"
    tags.write_text("[[tags]]\nid = 0\nsize_m = 0.03\nmount = 'hand'\n"
                    "T_mount_tag = [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]\n")
    return _import_args(tmp, _image_folder(tmp / "imgs"), extra=["--tags", str(tags)]), [
        "tags.toml", "tag 0: T_mount_tag", "list of 16 numbers", "row by row"]


@case("report: two trials of the dataset with one trial_id (a copied folder; was an internal error)")
def _(tmp, t):
    ev = _evaluated(tmp)
    shutil.copytree(ev, tmp / "ds" / "a")
    shutil.move(ev, tmp / "ds" / "b")
    return ["report", str(tmp / "ds"), "--out", str(tmp / "rep")], [
        "b/meta.json", "trial_id 'ev' is also that of", "unique within a dataset"]


@case("eval: two trials of the dataset with one trial_id")
def _(tmp, t):
    shutil.copytree(t, tmp / "ds" / "a")
    shutil.copytree(t, tmp / "ds" / "b")
    return ["eval", str(tmp / "ds"), "--runs", "1"], ["b/meta.json", "trial_id 't0' is also that of", "unique within"]


@case("import frames --timestamps: t_ns beyond 64 bits (was wrapped to a negative time)")
def _(tmp, t):
    ts = _file(tmp / "ts.csv", "t_ns\n9223372036854775000\n9223372036887775000\n9223372036920775000\n"
                               "9223372036953775000\n")
    return _import_args(tmp, _image_folder(tmp / "imgs"), extra=["--timestamps", str(ts)]), [
        "ts.csv", "'9223372036887775000' at data row 2", "64-bit"]


@case("import frames --timestamps: t_s beyond the nanosecond range (no numpy warning)")
def _(tmp, t):
    ts = _file(tmp / "ts.csv", "t_s\n1e12\n1.00000000001e12\n1.00000000002e12\n1.00000000003e12\n")
    return _import_args(tmp, _image_folder(tmp / "imgs"), extra=["--timestamps", str(ts)]), [
        "ts.csv", "'t_s' has 1000000000000.0 at data row 1", "64-bit nanosecond range"]


@case("import frames --hand: some of the c_* columns (the others were silently thresholded)")
def _(tmp, t):
    src = (t / "hand" / "hand.csv").read_text().splitlines()
    head = src[0].split(",")
    keep = [i for i, c in enumerate(head) if not c.startswith("c_") or c in ("c_f1_0", "c_f1_1")]
    rows = [",".join(r.split(",")[i] for i in keep) for r in src]
    hand = _file(tmp / "hand_in.csv", "\n".join(rows) + "\n")
    return _import_args(tmp, _image_folder(tmp / "imgs"), extra=["--hand", str(hand)]), [
        "hand_in.csv", "2 of the 38 contact columns", "all of them, or none"]


@case("import frames --hand: separated by semicolons")
def _(tmp, t):
    hand = _file(tmp / "hand_in.csv", (t / "hand" / "hand.csv").read_text().replace(",", ";"))
    return _import_args(tmp, _image_folder(tmp / "imgs"), extra=["--hand", str(hand)]), [
        "hand_in.csv", "separated by semicolons"]


@case("import frames --intrinsics: a ROS camera_info YAML (was 'bad JSON at line 1 column 1')")
def _(tmp, t):
    y = _file(tmp / "camera_info.yaml", "image_width: 64\nimage_height: 48\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
                                        "  data: [50, 0, 32, 0, 50, 24, 0, 0, 1]\ndistortion_model: plumb_bob\n")
    return _import_args(tmp, _image_folder(tmp / "imgs"), intrinsics=y), ["camera_info.yaml", "is YAML", '"K": [[fx']


@case("record --calibration: JSON with ROS's camera_matrix instead of K")
def _(tmp, t):
    c = _file(tmp / "cam.json", json.dumps({"width": W, "height": H, "camera_matrix": [[50, 0, 32], [0, 50, 24],
                                                                                        [0, 0, 1]]}))
    return _record_args(tmp, calibration=c), ["cam.json", "'K' is missing", "'camera_matrix'"]


@case("report --compare: a table3.csv of another tool (was an internal KeyError)")
def _(tmp, t):
    ev = _evaluated(tmp)
    (tmp / "earlier").mkdir()
    _file(tmp / "earlier" / "table3.csv", "object,trial,error\nbox,1,2.0\n")
    return ["report", str(ev), "--out", str(tmp / "rep"), "--compare", str(tmp / "earlier")], [
        "earlier/table3.csv", "lacks the columns ['estimator'"]


@case("report --compare: a table3.csv with a word for a number (was an internal TypeError)")
def _(tmp, t):
    ev = _evaluated(tmp)
    (tmp / "earlier").mkdir()
    _file(tmp / "earlier" / "table3.csv", "object,trial,estimator,pos_mean_cm,pos_std_cm,rot_mean_deg,rot_std_deg,"
                                          "n_frames,n_runs\ncracker_box,ev,vision,abc,0,0,0,1,1\n")
    return ["report", str(ev), "--out", str(tmp / "rep"), "--compare", str(tmp / "earlier")], [
        "earlier/table3.csv", "'pos_mean_cm' has 'abc' at data row 1"]


# --------------------------------------------------------------------------------------------
# fourteenth session: derived files with wrong types or impossible values, read silently or as
# an internal error before; the truth and an events link checked by info; eval settings
# --------------------------------------------------------------------------------------------


def _gt_field(ev: Path, column: str, value: str, quality: str = "ok") -> None:
    """Set ``column`` of the first ground-truth row of quality ``quality`` to ``value``."""
    def edit(rows: list[list[str]]) -> None:
        h = rows[0]
        i = next(k for k, r in enumerate(rows[1:], 1) if r[h.index("quality")] == quality)
        rows[i][h.index(column)] = value
    _edit_derived_csv(ev, "groundtruth/groundtruth.csv", edit)


@case("export tum: groundtruth.csv t_ns nan (was a numpy warning and 'has 10 frames but the trial has 10')")
def _(tmp, t):
    ev = _evaluated(tmp)
    _gt_field(ev, "t_ns", "nan")
    return ["export", "tum", str(ev), "--out", str(tmp / "tum")], [
        "groundtruth.csv", "'t_ns' must hold integers", "annotate --force"]


@case("export tum: groundtruth.csv an ok frame with an infinite quaternion (was read as no ground truth)")
def _(tmp, t):
    ev = _evaluated(tmp)
    _gt_field(ev, "T_wrist_object_qx", "inf")
    return ["export", "tum", str(ev), "--out", str(tmp / "tum")], [
        "groundtruth.csv", "T_wrist_object poses: frame 0", "non-finite or empty", "annotate --force"]


@case("export tum: groundtruth.csv an ok frame without its pose (was read as no ground truth)")
def _(tmp, t):
    ev = _evaluated(tmp)
    for c in ("qx", "qy", "qz", "qw", "tx", "ty", "tz"):
        _gt_field(ev, f"T_wrist_object_{c}", "")
    return ["export", "tum", str(ev), "--out", str(tmp / "tum")], [
        "groundtruth.csv", "T_wrist_object poses: frame 0", "quality 'ok' but no pose"]


@case("export tum: groundtruth.csv a quaternion of norm 2 (was normalised without a word)")
def _(tmp, t):
    ev = _evaluated(tmp)
    _gt_field(ev, "T_cam_object_qw", "2")
    return ["export", "tum", str(ev), "--out", str(tmp / "tum")], [
        "groundtruth.csv", "T_cam_object poses: frame 0", "not a unit one"]


@case("report: ground-truth summary.json a list (was an internal AttributeError)")
def _(tmp, t):
    ev = _evaluated(tmp)
    (ev / "derived" / "groundtruth" / "summary.json").write_text("[1, 2]\n")
    return ["report", str(ev), "--out", str(tmp / "rep")], [
        "summary.json", "must be a JSON object, got list", "annotate --force"]


@case("report: ground-truth summary.json null (was read as no summary)")
def _(tmp, t):
    ev = _evaluated(tmp)
    (ev / "derived" / "groundtruth" / "summary.json").write_text("null\n")
    return ["report", str(ev), "--out", str(tmp / "rep")], ["summary.json", "must be a JSON object"]


def _metrics(ev: Path, key: str, value: object) -> None:
    p = ev / "derived" / "metrics.json"
    d = json.loads(p.read_text())
    d[key] = value
    p.write_text(json.dumps(d))


@case("report: metrics.json stamp null (was an internal TypeError)")
def _(tmp, t):
    ev = _evaluated(tmp)
    _metrics(ev, "stamp", None)
    return ["report", str(ev), "--out", str(tmp / "rep")], [
        "metrics.json", "stamp must be an object, got NoneType null", "eval --force"]


@case("report: metrics.json warnings a string (was a warning per character)")
def _(tmp, t):
    ev = _evaluated(tmp)
    _metrics(ev, "warnings", "gap")
    return ["report", str(ev), "--out", str(tmp / "rep")], [
        "metrics.json", "warnings must be a list of strings, got str \"gap\""]


@case("report: metrics.json initial_detection with a word (was an internal error in Table 2)")
def _(tmp, t):
    ev = _evaluated(tmp)
    _metrics(ev, "initial_detection", [{"run": 0, "frame": 0, "pos_cm": "2.0", "rot_deg": 0.5}])
    return ["report", str(ev), "--out", str(tmp / "rep"), "--no-figures"], [
        "metrics.json", "initial_detection must be a list of objects with numbers"]


def _error_field(ev: Path, column: str, value: str) -> None:
    def edit(rows: list[list[str]]) -> None:
        h = rows[0]
        i = next(k for k, r in enumerate(rows) if r[h.index("has_est")] == "True" and r[h.index("has_ref")] == "True")
        rows[i][h.index(column)] = value
    _edit_derived_csv(ev, "errors.csv", edit)


@case("report: errors.csv an empty estimator name (was an internal AttributeError)")
def _(tmp, t):
    ev = _evaluated(tmp)
    _error_field(ev, "estimator", "")
    return ["report", str(ev), "--out", str(tmp / "rep")], ["errors.csv", "'estimator'", "not an estimator's name"]


@case("report: errors.csv an infinite error (was numpy warnings and a nan table)")
def _(tmp, t):
    ev = _evaluated(tmp)
    _error_field(ev, "pos_err_m", "inf")
    return ["report", str(ev), "--out", str(tmp / "rep")], [
        "errors.csv", "'pos_err_m' has 'inf'", "not a finite non-negative error", "eval --force"]


@case("report: errors.csv a negative error (was averaged into Table 3)")
def _(tmp, t):
    ev = _evaluated(tmp)
    _error_field(ev, "rot_err_deg", "-3")
    return ["report", str(ev), "--out", str(tmp / "rep")], ["errors.csv", "'rot_err_deg' has '-3.0'", "non-negative"]


@case("report: errors.csv an unknown phase (was left out of the phase table)")
def _(tmp, t):
    ev = _evaluated(tmp)
    _error_field(ev, "phase", "Grasp")
    return ["report", str(ev), "--out", str(tmp / "rep")], [
        "errors.csv", "'phase' has 'Grasp'", "'pre-grasp' or 'grasp' or 'release'"]


@case("report: errors.csv an unknown reference (was left out of every table)")
def _(tmp, t):
    ev = _evaluated(tmp)
    _error_field(ev, "reference", "GT")
    return ["report", str(ev), "--out", str(tmp / "rep")], ["errors.csv", "'reference' has 'GT'", "'gt' or 'truth'"]


@case("export bop --results: a damaged estimate track, nothing written (was a scene line, then the error)")
def _(tmp, t):
    ev = _evaluated(tmp)
    (ev / "derived" / "estimates" / "vision" / "run_0.csv").write_text("a,b\n1,2\n")
    return ["export", "bop", str(ev), "--out", str(tmp / "bop"), "--no-masks", "--results"], [
        "estimates/vision/run_0.csv", "wrong columns"]


@case("export tum: derived/estimates a file (was an export without the estimators)")
def _(tmp, t):
    ev = _evaluated(tmp)
    shutil.rmtree(ev / "derived" / "estimates")
    (ev / "derived" / "estimates").write_text("x\n")
    return ["export", "tum", str(ev), "--out", str(tmp / "tum")], [
        "derived/estimates", "is a file, not a folder of estimate runs", "eval --force"]


@case("info: truth/camera.json damaged (was 'all trials valid')")
def _(tmp, t):
    _with_truth(t)
    (t / "truth" / "camera.json").write_text("{")
    return ["info", str(t)], ["truth/camera.json", "bad JSON"]


@case("info: events.csv a dangling link (was read as a trial without events)")
def _(tmp, t):
    (t / "events.csv").unlink()
    (t / "events.csv").symlink_to(tmp / "elsewhere" / "events.csv")
    return ["info", str(t)], ["events.csv", "is a link to", "does not exist"]


@case("eval --config: eval.vision_max_age_s negative (was accepted, then 'no AprilTags')")
def _(tmp, t):
    return ["eval", str(t), "--config", str(_config(tmp / "c.toml", "[eval]\nvision_max_age_s = -1.0\n"))], [
        "eval.vision_max_age_s must be >= 0", "-1.0"]


@case("eval --config: a folder (was 'file is missing')")
def _(tmp, t):
    (tmp / "c.toml").mkdir()
    return ["eval", str(t), "--config", str(tmp / "c.toml")], ["c.toml", "is a folder, not a file"]


@case("info --set tactile.n_particles=1e10 (was accepted; eval then an internal MemoryError)")
def _(tmp, t):
    return ["info", "--set", "tactile.n_particles=10000000000"], ["tactile.n_particles = 10000000000", "over 1_000_000"]


@case("calibrate: a folder of empty image files (was an internal cv2.error)")
def _(tmp, t):
    views = tmp / "views"
    views.mkdir()
    for i in range(3):
        (views / f"{i:04d}.png").write_bytes(b"")
    return ["calibrate", str(views), "--pattern", "checkerboard", "--rows", "7", "--cols", "10", "--square-m", "0.025",
            "--out", str(tmp / "cam.json")], [str(views), "no readable views"]


@case("import frames --fps inf (was an internal error at the metadata)")
def _(tmp, t):
    return _import_args(tmp, _image_folder(tmp / "imgs"), extra=["--fps", "inf"]), ["--fps", "inf", "finite"]


@case("import frames --contact-threshold nan (was an internal error at the metadata)")
def _(tmp, t):
    return (_import_args(tmp, _image_folder(tmp / "imgs"), extra=["--contact-threshold", "nan"]),
            ["--contact-threshold", "nan"])


@case("import frames --timestamps: t_ns and t_s disagree (t_s was ignored unsaid)")
def _(tmp, t):
    ts = _file(tmp / "ts.csv", "t_ns,t_s\n0,0\n1000,1\n2000,2\n3000,3\n")
    return _import_args(tmp, _image_folder(tmp / "imgs"), extra=["--timestamps", str(ts)]), \
        ["ts.csv", "'t_ns'", "'t_s'", "data row 2"]


@case("import frames: a video cut to a tenth (OpenCV's AVI reader printed its own line)")
def _(tmp, t):
    return _import_args(tmp, _video(tmp / "v.avi", n=10, keep=0.1)), ["v.avi", "cannot open"]


@case("import rosbag --contact-threshold nan (was an internal error at the metadata)")
def _(tmp, t):
    return ["import", "rosbag", str(_file(tmp / "b.bag")), "--out", str(tmp / "o"), "--object", "cracker_box",
            "--contact-threshold", "nan"], ["--contact-threshold", "nan"]


@case("import bop --max-age-s inf (was an internal OverflowError)")
def _(tmp, t):
    return ["import", "bop", str(_file(tmp / "r.csv")), "--dataset", str(tmp), "--max-age-s", "inf"], \
        ["--max-age-s", "inf"]


@case("record --fps 0 (was an internal ZeroDivisionError)")
def _(tmp, t):
    return [*_record_args(tmp), "--fps", "0"], ["--fps", "0"]


@case("record --contact-threshold -1 (was recorded into a trial no command loads)")
def _(tmp, t):
    return [*_record_args(tmp), "--contact-threshold", "-1"], ["--contact-threshold", "-1"]


@case("record: a video cut to a tenth (OpenCV's AVI reader printed its own line)")
def _(tmp, t):
    return _record_args(tmp, camera=_video(tmp / "v.avi", n=10, keep=0.1)), ["v.avi"]


@case("calibrate --fps nan (was an internal error at the JSON)")
def _(tmp, t):
    return ["calibrate", str(_image_folder(tmp / "views")), "--pattern", "checkerboard", "--rows", "7", "--cols", "10",
            "--square-m", "0.025", "--fps", "nan", "--out", str(tmp / "cam.json")], ["--fps", "nan"]


@case("calibrate --square-m inf (was an internal cv2.error)")
def _(tmp, t):
    return ["calibrate", str(_image_folder(tmp / "views")), "--pattern", "checkerboard", "--rows", "7", "--cols", "10",
            "--square-m", "inf", "--out", str(tmp / "cam.json")], ["--square-m", "inf"]


@case("calibrate: a video cut to a tenth (OpenCV's AVI reader printed its own lines)")
def _(tmp, t):
    return ["calibrate", str(_video(tmp / "v.avi", n=10, keep=0.1)), "--pattern", "checkerboard", "--rows", "7",
            "--cols", "10", "--square-m", "0.025", "--out", str(tmp / "cam.json")], ["v.avi"]


@case("sim --duration inf (was an internal OverflowError)")
def _(tmp, t):
    return ["sim", "--duration", "inf", "--out", str(tmp / "s")], ["--duration", "inf"]


# --------------------------------------------------------------------------------------------
# the runner
# --------------------------------------------------------------------------------------------


# cases run as a real `vtbench` process: ffmpeg reads its log level when cv2 is imported, which
# in this test process happened long before (the CLI sets it before any command imports cv2)
IN_SUBPROCESS = {"import frames: truncated video"}


def _run(argv: list[str], capfd: pytest.CaptureFixture[str], subprocess: bool = False) -> tuple[int, list[str]]:
    if subprocess:
        import subprocess as sp
        import sys

        code = "import sys; from vtbench.cli.main import main; sys.exit(main(sys.argv[1:]))"
        env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
        r = sp.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, env=env, timeout=120)
        rc, text = r.returncode, r.stdout + r.stderr
    else:
        rc = main(argv)
        out = capfd.readouterr()
        text = out.out + out.err
    lines = text.splitlines()
    assert all(ln.strip() for ln in lines), f"blank line in {lines}"
    return rc, lines


def test_at_least_60_cases_over_every_subcommand() -> None:
    assert len(CASES) >= 60
    commands = {name.split(":")[0].split()[0] for name in CASES}
    assert {"sim", "record", "import", "annotate", "calibrate", "eval", "tune", "report", "export", "demo",
            "bench", "sweep", "objects", "info"} <= commands


@pytest.mark.parametrize("name", list(CASES))
def test_bad_input(name: str, template: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    trial = tmp_path / "trial"
    shutil.copytree(template, trial)
    argv, needles = CASES[name](tmp_path, trial)
    before = _snapshot(tmp_path)
    capfd.readouterr()
    code, lines = _run(argv, capfd, subprocess=name in IN_SUBPROCESS)
    assert code == 2, (code, lines)
    assert len(lines) == 1, lines
    line = lines[0]
    assert line.startswith("vtbench: error: "), line
    assert "Traceback" not in line and "internal error" not in line, line
    for n in needles:
        assert n in line, (n, line)
    assert _snapshot(tmp_path) == before, "raw files or outputs changed"

